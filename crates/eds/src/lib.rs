//! CiA 306 device descriptions: one reader for EDS and DCF files, and a check of a description
//! against the PDO entries a controller needs ([`check`]).
//!
//! This crate owns the text format: sections and keys (case-insensitive, with line numbers),
//! the typed object dictionary they describe ([`Object`], [`Entry`]), values with `$NODEID`
//! ([`Value`]), and the file-level sections (`[FileInfo]`, `[DeviceInfo]`, object lists,
//! `[DeviceComissioning]`). It never talks to a bus, never reads a clock, does I/O only in
//! [`Eds::from_path`], and never panics on bad input: a file it cannot read is an [`EdsError`]
//! naming the line, what was found and what was expected; what real files do that it tolerates
//! (repeated sections or keys, Latin-1 text, list counts that do not add up) is a [`Warning`].
//!
//! The INI layer is written here rather than taken from a generic INI crate, because those drop
//! the line number of each key (so a bad value cannot be reported by line) and silently merge or
//! reject repeated keys; the CANopen crates that read EDS files skip string and domain objects
//! and report no lines.
//!
//! A plain EDS describes what a device can do; a DCF is the same format with `ParameterValue=`
//! keys and a `[DeviceComissioning]` section for one configured node ([`Eds::is_dcf`]).

#![warn(missing_docs)]

pub mod check;
mod error;
mod ini;
mod types;

use std::collections::BTreeMap;
use std::path::Path;

pub use error::{EdsError, Warning};
pub use ini::{Key, Section};
pub use types::{Access, DataType, Literal, ObjectType, Value, parse_integer_expression};

use ini::Sections;

/// `[FileInfo]`: who wrote the file and when, as written.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FileInfo {
    /// `FileName=`.
    pub file_name: Option<String>,
    /// `FileVersion=`.
    pub file_version: Option<u32>,
    /// `FileRevision=`.
    pub file_revision: Option<u32>,
    /// `EDSVersion=`, as written (`4.0`; some tools write other things).
    pub eds_version: Option<String>,
    /// `Description=`.
    pub description: Option<String>,
    /// `CreationTime=`.
    pub creation_time: Option<String>,
    /// `CreationDate=`.
    pub creation_date: Option<String>,
    /// `CreatedBy=`.
    pub created_by: Option<String>,
    /// `ModificationTime=`.
    pub modification_time: Option<String>,
    /// `ModificationDate=`.
    pub modification_date: Option<String>,
    /// `ModifiedBy=`.
    pub modified_by: Option<String>,
}

/// `[DeviceInfo]`: the identity and communication capabilities of the device.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DeviceInfo {
    /// `VendorName=`.
    pub vendor_name: Option<String>,
    /// `VendorNumber=` (the CiA vendor ID, as in 0x1018 sub 1).
    pub vendor_number: Option<u32>,
    /// `ProductName=`.
    pub product_name: Option<String>,
    /// `ProductNumber=` (as in 0x1018 sub 2).
    pub product_number: Option<u32>,
    /// `RevisionNumber=` (as in 0x1018 sub 3).
    pub revision_number: Option<u32>,
    /// `OrderCode=`.
    pub order_code: Option<String>,
    /// The bit rates in kbit/s whose `BaudRate_N=` is 1, ascending.
    pub baud_rates_kbit_s: Vec<u32>,
    /// `SimpleBootUpMaster=`.
    pub simple_boot_up_master: bool,
    /// `SimpleBootUpSlave=`.
    pub simple_boot_up_slave: bool,
    /// `Granularity=`: the mapping granularity in bits (0: no mapping, 8: bytes, 1: bits).
    pub granularity_bits: Option<u8>,
    /// `DynamicChannelsSupported=`.
    pub dynamic_channels_supported: Option<u8>,
    /// `GroupMessaging=`.
    pub group_messaging: bool,
    /// `NrOfRXPDO=`.
    pub nr_of_rxpdo: Option<u16>,
    /// `NrOfTXPDO=`.
    pub nr_of_txpdo: Option<u16>,
    /// `LSS_Supported=`.
    pub lss_supported: bool,
    /// `CompactPDO=`.
    pub compact_pdo: Option<u8>,
}

/// `[DeviceComissioning]` of a DCF: how one node is configured in its network.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Commissioning {
    /// `NodeID=`.
    pub node_id: Option<u8>,
    /// `NodeName=`.
    pub node_name: Option<String>,
    /// `Baudrate=` in kbit/s.
    pub baudrate_kbit_s: Option<u32>,
    /// `NetNumber=`.
    pub net_number: Option<u32>,
    /// `NetworkName=`.
    pub network_name: Option<String>,
    /// `CANopenManager=`.
    pub canopen_manager: bool,
    /// `LSS_SerialNumber=`.
    pub lss_serial_number: Option<u32>,
}

/// One value of the dictionary: a VAR's value (sub 0) or one sub-object of an ARRAY or RECORD.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// The object index.
    pub index: u16,
    /// The sub-index.
    pub sub: u8,
    /// `ParameterName=`.
    pub name: String,
    /// `DataType=`.
    pub data_type: DataType,
    /// `AccessType=`.
    pub access: Access,
    /// `PDOMapping=1`.
    pub pdo_mapping: bool,
    /// `DefaultValue=` (`None` when absent or empty).
    pub default_value: Option<Literal>,
    /// `ParameterValue=` of a DCF (`None` when absent or empty).
    pub parameter_value: Option<Literal>,
    /// `LowLimit=`.
    pub low_limit: Option<Literal>,
    /// `HighLimit=`.
    pub high_limit: Option<Literal>,
    /// `ObjFlags=`.
    pub obj_flags: Option<u32>,
    /// `Denotation=` of a DCF.
    pub denotation: Option<String>,
    /// The 1-based line of the section that describes the entry.
    pub line: usize,
}

impl Entry {
    /// The configured value if the file has one, else the default.
    pub fn value(&self) -> Option<&Literal> {
        self.parameter_value
            .as_ref()
            .or(self.default_value.as_ref())
    }

    /// The entry's value for `node_id` (configured, else default; `$NODEID` resolved).
    pub fn value_for_node(&self, node_id: u8) -> Option<Value> {
        self.value().map(|l| l.value_for_node(node_id))
    }

    /// True if the device may receive this entry in an RPDO: `PDOMapping=1` and `wo`/`rw`/`rww`.
    pub fn may_map_to_rpdo(&self) -> bool {
        self.pdo_mapping && self.access.receivable()
    }

    /// True if the device may send this entry in a TPDO: `PDOMapping=1` and `ro`/`rw`/`rwr`/`const`.
    pub fn may_map_to_tpdo(&self) -> bool {
        self.pdo_mapping && self.access.transmittable()
    }
}

/// One object section `[xxxx]` with its entries.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// The index.
    pub index: u16,
    /// `ParameterName=`.
    pub name: String,
    /// `ObjectType=` (VAR when absent).
    pub object_type: ObjectType,
    /// `SubNumber=`, for ARRAY and RECORD objects written out in full.
    pub sub_number: Option<u8>,
    /// `CompactSubObj=`, for objects whose sub-objects are written in compact form.
    pub compact_sub_obj: Option<u8>,
    /// `ObjFlags=`.
    pub obj_flags: Option<u32>,
    /// `UploadFile=` of a DOMAIN.
    pub upload_file: Option<String>,
    /// `DownloadFile=` of a DOMAIN.
    pub download_file: Option<String>,
    /// The 1-based line of the section header.
    pub line: usize,
    entries: BTreeMap<u8, Entry>,
}

impl Object {
    /// Look up sub-index `sub` (0 for a VAR's value).
    pub fn entry(&self, sub: u8) -> Option<&Entry> {
        self.entries.get(&sub)
    }

    /// The entries in sub-index order.
    pub fn entries(&self) -> impl Iterator<Item = &Entry> {
        self.entries.values()
    }
}

/// A parsed EDS or DCF.
#[derive(Debug, Clone, PartialEq)]
pub struct Eds {
    file_info: FileInfo,
    device_info: DeviceInfo,
    dummy_usage: Vec<u16>,
    mandatory_objects: Vec<u16>,
    optional_objects: Vec<u16>,
    manufacturer_objects: Vec<u16>,
    comments: Vec<String>,
    commissioning: Option<Commissioning>,
    objects: BTreeMap<u16, Object>,
    sections: Sections,
    has_parameter_values: bool,
    warnings: Vec<Warning>,
}

impl Eds {
    /// Read a description from text.
    pub fn parse(text: &str) -> Result<Eds, EdsError> {
        build(text, Vec::new())
    }

    /// Read a description from bytes: UTF-8 (with or without BOM), else Latin-1.
    pub fn parse_bytes(bytes: &[u8]) -> Result<Eds, EdsError> {
        let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
        match std::str::from_utf8(bytes) {
            Ok(text) => build(text, Vec::new()),
            Err(e) => {
                let before = bytes.get(..e.valid_up_to()).unwrap_or_default();
                let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
                let text: String = bytes.iter().map(|&b| char::from(b)).collect();
                let warning = Warning {
                    line,
                    message: "not UTF-8 from here on; the file was read as Latin-1".to_string(),
                };
                build(&text, vec![warning])
            }
        }
    }

    /// Read a description file.
    pub fn from_path(path: impl AsRef<Path>) -> Result<Eds, EdsError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| EdsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Eds::parse_bytes(&bytes)
    }

    /// Look up object `index`.
    pub fn object(&self, index: u16) -> Option<&Object> {
        self.objects.get(&index)
    }

    /// Look up entry `index`:`sub` (sub 0 for a VAR).
    pub fn entry(&self, index: u16, sub: u8) -> Option<&Entry> {
        self.objects.get(&index).and_then(|o| o.entry(sub))
    }

    /// The objects in index order.
    pub fn objects(&self) -> impl Iterator<Item = &Object> {
        self.objects.values()
    }

    /// Every entry of every object, in index and sub-index order.
    pub fn entries(&self) -> impl Iterator<Item = &Entry> {
        self.objects.values().flat_map(Object::entries)
    }

    /// `[FileInfo]`.
    pub fn file_info(&self) -> &FileInfo {
        &self.file_info
    }

    /// `[DeviceInfo]`.
    pub fn device_info(&self) -> &DeviceInfo {
        &self.device_info
    }

    /// The data type codes whose `DummyNNNN=` is 1 (usable as dummy mapping entries).
    pub fn dummy_usage(&self) -> &[u16] {
        &self.dummy_usage
    }

    /// The indices listed in `[MandatoryObjects]`.
    pub fn mandatory_objects(&self) -> &[u16] {
        &self.mandatory_objects
    }

    /// The indices listed in `[OptionalObjects]`.
    pub fn optional_objects(&self) -> &[u16] {
        &self.optional_objects
    }

    /// The indices listed in `[ManufacturerObjects]`.
    pub fn manufacturer_objects(&self) -> &[u16] {
        &self.manufacturer_objects
    }

    /// The `[Comments]` lines in order.
    pub fn comments(&self) -> &[String] {
        &self.comments
    }

    /// `[DeviceComissioning]` (or `[DeviceCommissioning]`), present in a DCF.
    pub fn commissioning(&self) -> Option<&Commissioning> {
        self.commissioning.as_ref()
    }

    /// The node ID from `[DeviceComissioning]`, if the file is configured for one.
    pub fn node_id(&self) -> Option<u8> {
        self.commissioning.as_ref().and_then(|c| c.node_id)
    }

    /// True for a DCF: the file has `[DeviceComissioning]` or any `ParameterValue=`.
    pub fn is_dcf(&self) -> bool {
        self.commissioning.is_some() || self.has_parameter_values
    }

    /// Look up any section by name, ignoring case (for sections this crate does not type).
    pub fn section(&self, name: &str) -> Option<&Section> {
        self.sections.get(name)
    }

    /// What the reader tolerated, in file order.
    pub fn warnings(&self) -> &[Warning] {
        &self.warnings
    }
}

/// What a section name says it is.
enum SectionKind {
    Object(u16),
    Sub(u16, u8),
    CompactNames(u16),
    CompactValues(u16),
    Other,
}

fn hex_u16(text: &str) -> Option<u16> {
    if (1..=4).contains(&text.len()) && text.chars().all(|c| c.is_ascii_hexdigit()) {
        u16::from_str_radix(text, 16).ok()
    } else {
        None
    }
}

fn classify(name: &str) -> SectionKind {
    let lower = name.to_ascii_lowercase();
    if let Some(index) = hex_u16(&lower) {
        return SectionKind::Object(index);
    }
    if let Some((index, sub)) = lower.split_once("sub") {
        if let (Some(index), true) = (hex_u16(index), (1..=2).contains(&sub.len())) {
            if let Ok(sub) = u8::from_str_radix(sub, 16) {
                return SectionKind::Sub(index, sub);
            }
        }
    }
    if let Some(index) = lower.strip_suffix("name").and_then(hex_u16) {
        return SectionKind::CompactNames(index);
    }
    if let Some(index) = lower.strip_suffix("value").and_then(hex_u16) {
        return SectionKind::CompactValues(index);
    }
    SectionKind::Other
}

/// Typed reads of one section's keys, each error naming the key's line.
struct Reader<'a> {
    section: &'a Section,
}

impl<'a> Reader<'a> {
    fn invalid(&self, key: &Key, problem: impl Into<String>) -> EdsError {
        EdsError::InvalidValue {
            line: key.line,
            section: self.section.name.clone(),
            key: key.name.clone(),
            value: key.value.clone(),
            problem: problem.into(),
        }
    }

    fn text(&self, key: &str) -> Option<String> {
        self.section.get(key).map(|k| k.value.clone())
    }

    fn number(&self, key: &str) -> Result<Option<(&'a Key, i128)>, EdsError> {
        let Some(k) = self.section.get(key) else {
            return Ok(None);
        };
        let v = types::strip_inline_comment(&k.value);
        if v.is_empty() {
            return Ok(None);
        }
        types::parse_number(v)
            .map(|n| Some((k, n)))
            .map_err(|p| self.invalid(k, p))
    }

    fn unsigned<T: TryFrom<i128>>(&self, key: &str, what: &str) -> Result<Option<T>, EdsError> {
        match self.number(key)? {
            None => Ok(None),
            Some((k, n)) => T::try_from(n)
                .map(Some)
                .map_err(|_| self.invalid(k, format!("{n} is out of range: expected {what}"))),
        }
    }

    fn flag(&self, key: &str) -> Result<bool, EdsError> {
        match self.number(key)? {
            None | Some((_, 0)) => Ok(false),
            Some((_, 1)) => Ok(true),
            Some((k, _)) => Err(self.invalid(k, "expected 0 or 1")),
        }
    }

    fn required(&self, key: &'static str, why: &'static str) -> Result<&'a Key, EdsError> {
        self.section.get(key).ok_or_else(|| EdsError::MissingKey {
            line: self.section.line,
            section: self.section.name.clone(),
            key,
            why,
        })
    }

    fn data_type(&self, key: &Key) -> Result<DataType, EdsError> {
        let n = types::parse_number(types::strip_inline_comment(&key.value))
            .map_err(|p| self.invalid(key, format!("{p}: expected a data type index")))?;
        u16::try_from(n)
            .map(DataType::from_code)
            .map_err(|_| self.invalid(key, "expected a data type index 0x0000..=0xFFFF"))
    }

    fn access(&self, key: &Key) -> Result<Access, EdsError> {
        Access::from_eds(types::strip_inline_comment(&key.value))
            .ok_or_else(|| self.invalid(key, "expected ro, wo, rw, rwr, rww or const"))
    }

    fn object_type(&self) -> Result<ObjectType, EdsError> {
        let Some(k) = self.section.get("ObjectType") else {
            return Ok(ObjectType::Var);
        };
        let v = types::strip_inline_comment(&k.value);
        if v.is_empty() {
            return Ok(ObjectType::Var);
        }
        let n = types::parse_number(v).map_err(|p| self.invalid(k, p))?;
        u32::try_from(n)
            .ok()
            .and_then(ObjectType::from_code)
            .ok_or_else(|| {
                self.invalid(
                    k,
                    "unknown object type: expected 0x7 VAR, 0x8 ARRAY, 0x9 RECORD, 0x2 DOMAIN, 0x5 DEFTYPE, 0x6 DEFSTRUCT or 0x0 NULL",
                )
            })
    }

    fn literal(&self, key: &str, data_type: DataType) -> Result<Option<Literal>, EdsError> {
        let Some(k) = self.section.get(key) else {
            return Ok(None);
        };
        let value = types::parse_value(&k.value, data_type).map_err(|p| self.invalid(k, p))?;
        Ok(value.map(|value| Literal {
            raw: k.value.clone(),
            value,
            line: k.line,
        }))
    }
}

/// The keys of an entry that CompactSubObj objects share among their sub-objects.
struct Shape {
    data_type: DataType,
    access: Access,
    pdo_mapping: bool,
}

fn entry_from(
    index: u16,
    sub: u8,
    r: &Reader<'_>,
    shape: Shape,
    name: String,
) -> Result<Entry, EdsError> {
    let data_type = shape.data_type;
    Ok(Entry {
        index,
        sub,
        name,
        data_type,
        access: shape.access,
        pdo_mapping: shape.pdo_mapping,
        default_value: r.literal("DefaultValue", data_type)?,
        parameter_value: r.literal("ParameterValue", data_type)?,
        low_limit: r.literal("LowLimit", data_type)?,
        high_limit: r.literal("HighLimit", data_type)?,
        obj_flags: r.unsigned("ObjFlags", "a 32-bit flag set")?,
        denotation: r.text("Denotation"),
        line: r.section.line,
    })
}

/// Read an entry whose section carries its own ParameterName, DataType and AccessType.
fn full_entry(index: u16, sub: u8, r: &Reader<'_>, why: &'static str) -> Result<Entry, EdsError> {
    let name = r.required("ParameterName", why)?.value.clone();
    let data_type = r.data_type(r.required("DataType", why)?)?;
    let access = r.access(r.required("AccessType", why)?)?;
    let pdo_mapping = r.flag("PDOMapping")?;
    entry_from(
        index,
        sub,
        r,
        Shape {
            data_type,
            access,
            pdo_mapping,
        },
        name,
    )
}

/// Read `[…Objects]`: `SupportedObjects=N` and `1=0x1000` … `N=…`.
fn object_list(
    sections: &Sections,
    name: &str,
    warnings: &mut Vec<Warning>,
) -> Result<Vec<(u16, usize)>, EdsError> {
    let Some(section) = sections.get(name) else {
        return Ok(Vec::new());
    };
    let r = Reader { section };
    let count: Option<u16> = r.unsigned("SupportedObjects", "a 16-bit count")?;
    let mut listed = BTreeMap::new();
    for key in section.keys() {
        if key.name.eq_ignore_ascii_case("SupportedObjects") {
            continue;
        }
        let Ok(position) = types::parse_number(&key.name) else {
            warnings.push(Warning {
                line: key.line,
                message: format!(
                    "[{}] {}: not a list position; ignored",
                    section.name, key.name
                ),
            });
            continue;
        };
        let index = types::parse_number(types::strip_inline_comment(&key.value))
            .ok()
            .and_then(|n| u16::try_from(n).ok())
            .ok_or_else(|| r.invalid(key, "expected an object index 0x0000..=0xFFFF"))?;
        listed.insert(position, (index, key.line));
    }
    let list: Vec<(u16, usize)> = listed.into_values().collect();
    let count = count.unwrap_or(0);
    if usize::from(count) != list.len() {
        warnings.push(Warning {
            line: section.line,
            message: format!(
                "[{}] SupportedObjects={count} but {} objects are listed; the listed ones are kept",
                section.name,
                list.len()
            ),
        });
    }
    Ok(list)
}

fn file_info(sections: &Sections) -> Result<FileInfo, EdsError> {
    let Some(section) = sections.get("FileInfo") else {
        return Ok(FileInfo::default());
    };
    let r = Reader { section };
    Ok(FileInfo {
        file_name: r.text("FileName"),
        file_version: r.unsigned("FileVersion", "a version 0..=4294967295")?,
        file_revision: r.unsigned("FileRevision", "a revision 0..=4294967295")?,
        eds_version: r.text("EDSVersion"),
        description: r.text("Description"),
        creation_time: r.text("CreationTime"),
        creation_date: r.text("CreationDate"),
        created_by: r.text("CreatedBy"),
        modification_time: r.text("ModificationTime"),
        modification_date: r.text("ModificationDate"),
        modified_by: r.text("ModifiedBy"),
    })
}

fn device_info(sections: &Sections) -> Result<DeviceInfo, EdsError> {
    let Some(section) = sections.get("DeviceInfo") else {
        return Ok(DeviceInfo::default());
    };
    let r = Reader { section };
    let mut baud_rates_kbit_s = Vec::new();
    for key in section.keys() {
        let lower = key.name.to_ascii_lowercase();
        if let Some(rate) = lower.strip_prefix("baudrate_") {
            let rate: u32 = rate
                .parse()
                .map_err(|_| r.invalid(key, "expected BaudRate_<kbit/s> such as BaudRate_500"))?;
            if r.flag(&key.name)? {
                baud_rates_kbit_s.push(rate);
            }
        }
    }
    baud_rates_kbit_s.sort_unstable();
    Ok(DeviceInfo {
        vendor_name: r.text("VendorName"),
        vendor_number: r.unsigned("VendorNumber", "a 32-bit vendor ID")?,
        product_name: r.text("ProductName"),
        product_number: r.unsigned("ProductNumber", "a 32-bit product code")?,
        revision_number: r.unsigned("RevisionNumber", "a 32-bit revision number")?,
        order_code: r.text("OrderCode"),
        baud_rates_kbit_s,
        simple_boot_up_master: r.flag("SimpleBootUpMaster")?,
        simple_boot_up_slave: r.flag("SimpleBootUpSlave")?,
        granularity_bits: r.unsigned("Granularity", "an 8-bit bit count")?,
        dynamic_channels_supported: r.unsigned("DynamicChannelsSupported", "0..=255")?,
        group_messaging: r.flag("GroupMessaging")?,
        nr_of_rxpdo: r.unsigned("NrOfRXPDO", "a 16-bit count")?,
        nr_of_txpdo: r.unsigned("NrOfTXPDO", "a 16-bit count")?,
        lss_supported: r.flag("LSS_Supported")?,
        compact_pdo: r.unsigned("CompactPDO", "0..=255")?,
    })
}

fn commissioning(sections: &Sections) -> Result<Option<Commissioning>, EdsError> {
    let Some(section) = sections
        .get("DeviceComissioning")
        .or_else(|| sections.get("DeviceCommissioning"))
    else {
        return Ok(None);
    };
    let r = Reader { section };
    Ok(Some(Commissioning {
        node_id: r.unsigned("NodeID", "an 8-bit node ID")?,
        node_name: r.text("NodeName"),
        baudrate_kbit_s: r.unsigned("Baudrate", "a bit rate in kbit/s")?,
        net_number: r.unsigned("NetNumber", "a 32-bit network number")?,
        network_name: r.text("NetworkName"),
        canopen_manager: r.flag("CANopenManager")?,
        lss_serial_number: r.unsigned("LSS_SerialNumber", "a 32-bit serial number")?,
    }))
}

fn dummy_usage(sections: &Sections) -> Result<Vec<u16>, EdsError> {
    let Some(section) = sections.get("DummyUsage") else {
        return Ok(Vec::new());
    };
    let r = Reader { section };
    let mut used = Vec::new();
    for key in section.keys() {
        let lower = key.name.to_ascii_lowercase();
        let Some(code) = lower.strip_prefix("dummy") else {
            continue;
        };
        let code = u16::from_str_radix(code, 16)
            .map_err(|_| r.invalid(key, "expected DummyNNNN with a hex data type index"))?;
        if r.flag(&key.name)? {
            used.push(code);
        }
    }
    used.sort_unstable();
    Ok(used)
}

fn comments(sections: &Sections) -> Vec<String> {
    let Some(section) = sections.get("Comments") else {
        return Vec::new();
    };
    let mut lines: BTreeMap<u32, String> = BTreeMap::new();
    for key in section.keys() {
        let lower = key.name.to_ascii_lowercase();
        if let Some(n) = lower.strip_prefix("line").and_then(|n| n.parse().ok()) {
            lines.insert(n, key.value.clone());
        }
    }
    lines.into_values().collect()
}

/// Read `[xxxxName]` or `[xxxxValue]`: sub-index → text.
fn compact_list(section: Option<&Section>) -> BTreeMap<u8, &Key> {
    let mut map = BTreeMap::new();
    if let Some(section) = section {
        for key in section.keys() {
            if let Some(sub) = types::parse_number(&key.name)
                .ok()
                .and_then(|n| u8::try_from(n).ok())
            {
                map.insert(sub, key);
            }
        }
    }
    map
}

fn indices(list: &[(u16, usize)]) -> Vec<u16> {
    list.iter().map(|&(index, _)| index).collect()
}

fn build(text: &str, mut warnings: Vec<Warning>) -> Result<Eds, EdsError> {
    let sections = ini::parse(text, &mut warnings)?;

    let mut object_sections: BTreeMap<u16, &Section> = BTreeMap::new();
    let mut sub_sections: BTreeMap<u16, BTreeMap<u8, &Section>> = BTreeMap::new();
    let mut names: BTreeMap<u16, &Section> = BTreeMap::new();
    let mut values: BTreeMap<u16, &Section> = BTreeMap::new();
    for section in sections.iter() {
        match classify(&section.name) {
            SectionKind::Object(index) => {
                if let Some(first) = object_sections.insert(index, section) {
                    warnings.push(Warning {
                        line: section.line,
                        message: format!(
                            "[{}] describes object 0x{index:04X} again (first [{}] on line {}); the later section wins",
                            section.name, first.name, first.line
                        ),
                    });
                }
            }
            SectionKind::Sub(index, sub) => {
                if let Some(first) = sub_sections.entry(index).or_default().insert(sub, section) {
                    warnings.push(Warning {
                        line: section.line,
                        message: format!(
                            "[{}] describes 0x{index:04X} sub {sub} again (first [{}] on line {}); the later section wins",
                            section.name, first.name, first.line
                        ),
                    });
                }
            }
            SectionKind::CompactNames(index) => {
                names.insert(index, section);
            }
            SectionKind::CompactValues(index) => {
                values.insert(index, section);
            }
            SectionKind::Other => {}
        }
    }
    if object_sections.is_empty() && sub_sections.is_empty() {
        return Err(EdsError::NoObjects);
    }
    for (index, subs) in &sub_sections {
        if !object_sections.contains_key(index) {
            if let Some(section) = subs.values().next() {
                return Err(EdsError::OrphanSubObject {
                    line: section.line,
                    section: section.name.clone(),
                    index: *index,
                });
            }
        }
    }

    let commissioning = commissioning(&sections)?;
    let is_dcf_file = commissioning.is_some();
    let mut objects = BTreeMap::new();
    for (&index, &section) in &object_sections {
        let r = Reader { section };
        let name = r
            .required("ParameterName", "every object needs a name")?
            .value
            .clone();
        let object_type = r.object_type()?;
        let subs = sub_sections.get(&index);
        let mut object = Object {
            index,
            name,
            object_type,
            sub_number: r.unsigned("SubNumber", "an 8-bit count")?,
            compact_sub_obj: r.unsigned("CompactSubObj", "an 8-bit count")?,
            obj_flags: r.unsigned("ObjFlags", "a 32-bit flag set")?,
            upload_file: r.text("UploadFile"),
            download_file: r.text("DownloadFile"),
            line: section.line,
            entries: BTreeMap::new(),
        };
        if !object_type.has_sub_objects() {
            if let Some(sub) = subs.and_then(|s| s.values().next()) {
                return Err(EdsError::SubObjectOfVariable {
                    line: sub.line,
                    section: sub.name.clone(),
                    index,
                    object_type,
                });
            }
            let entry = match object_type {
                ObjectType::Var => full_entry(index, 0, &r, "a VAR object needs it")?,
                _ => {
                    let data_type = match section.get("DataType") {
                        Some(k) => r.data_type(k)?,
                        None if object_type == ObjectType::Domain => DataType::Domain,
                        None => DataType::Unsigned32,
                    };
                    let access = match section.get("AccessType") {
                        Some(k) => r.access(k)?,
                        None => Access::ReadOnly,
                    };
                    let shape = Shape {
                        data_type,
                        access,
                        pdo_mapping: r.flag("PDOMapping")?,
                    };
                    entry_from(index, 0, &r, shape, object.name.clone())?
                }
            };
            object.entries.insert(0, entry);
            objects.insert(index, object);
            continue;
        }

        if let Some(count) = object.compact_sub_obj.filter(|&n| n > 0) {
            let why = "a CompactSubObj object gives its sub-objects' type here";
            let shape = || -> Result<Shape, EdsError> {
                Ok(Shape {
                    data_type: r.data_type(r.required("DataType", why)?)?,
                    access: r.access(r.required("AccessType", why)?)?,
                    pdo_mapping: r.flag("PDOMapping")?,
                })
            };
            let sub_names = compact_list(names.get(&index).copied());
            let sub_values = compact_list(values.get(&index).copied());
            object.entries.insert(
                0,
                Entry {
                    index,
                    sub: 0,
                    name: "Number of entries".to_string(),
                    data_type: DataType::Unsigned8,
                    access: Access::ReadOnly,
                    pdo_mapping: false,
                    default_value: Some(Literal {
                        raw: count.to_string(),
                        value: Value::Integer(i128::from(count)),
                        line: section
                            .get("CompactSubObj")
                            .map_or(section.line, |k| k.line),
                    }),
                    parameter_value: None,
                    low_limit: None,
                    high_limit: None,
                    obj_flags: None,
                    denotation: None,
                    line: section.line,
                },
            );
            for sub in 1..=count {
                let name = sub_names
                    .get(&sub)
                    .map_or_else(|| format!("{}{sub}", object.name), |k| k.value.clone());
                let mut entry = entry_from(index, sub, &r, shape()?, name)?;
                if let (Some(key), Some(values_section)) =
                    (sub_values.get(&sub), values.get(&index))
                {
                    let vr = Reader {
                        section: values_section,
                    };
                    let value = types::parse_value(&key.value, entry.data_type)
                        .map_err(|p| vr.invalid(key, p))?;
                    let literal = value.map(|value| Literal {
                        raw: key.value.clone(),
                        value,
                        line: key.line,
                    });
                    if is_dcf_file {
                        entry.parameter_value = literal;
                    } else {
                        entry.default_value = literal;
                    }
                }
                object.entries.insert(sub, entry);
            }
        } else {
            let Some(sub_number) = object.sub_number else {
                return Err(EdsError::MissingKey {
                    line: section.line,
                    section: section.name.clone(),
                    key: "SubNumber",
                    why: "an ARRAY or RECORD needs SubNumber= (or CompactSubObj=)",
                });
            };
            let found = subs.map_or(0, BTreeMap::len);
            if found != usize::from(sub_number) {
                warnings.push(Warning {
                    line: section.line,
                    message: format!(
                        "[{}] SubNumber={sub_number} but {found} sub-object sections were found",
                        section.name
                    ),
                });
            }
        }
        for (&sub, &sub_section) in subs.into_iter().flatten() {
            let sr = Reader {
                section: sub_section,
            };
            let entry = full_entry(index, sub, &sr, "every sub-object needs it")?;
            object.entries.insert(sub, entry);
        }
        if !object.entries.contains_key(&0) {
            return Err(EdsError::MissingSubZero {
                line: section.line,
                section: section.name.clone(),
                object_type,
            });
        }
        objects.insert(index, object);
    }

    let has_parameter_values = objects
        .values()
        .flat_map(Object::entries)
        .any(|e| e.parameter_value.is_some());
    let mandatory_objects = object_list(&sections, "MandatoryObjects", &mut warnings)?;
    let optional_objects = object_list(&sections, "OptionalObjects", &mut warnings)?;
    let manufacturer_objects = object_list(&sections, "ManufacturerObjects", &mut warnings)?;
    for (list, name) in [
        (&mandatory_objects, "MandatoryObjects"),
        (&optional_objects, "OptionalObjects"),
        (&manufacturer_objects, "ManufacturerObjects"),
    ] {
        for &(index, line) in list {
            if !objects.contains_key(&index) {
                warnings.push(Warning {
                    line,
                    message: format!(
                        "[{name}] lists 0x{index:04X} but the file has no [{index:04X}] section"
                    ),
                });
            }
        }
    }
    warnings.sort_by_key(|w| w.line);

    Ok(Eds {
        file_info: file_info(&sections)?,
        device_info: device_info(&sections)?,
        dummy_usage: dummy_usage(&sections)?,
        mandatory_objects: indices(&mandatory_objects),
        optional_objects: indices(&optional_objects),
        manufacturer_objects: indices(&manufacturer_objects),
        comments: comments(&sections),
        commissioning,
        objects,
        sections,
        has_parameter_values,
        warnings,
    })
}
