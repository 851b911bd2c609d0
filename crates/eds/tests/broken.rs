//! Broken descriptions are errors naming the line, the value and what was expected.

use eds::Eds;

fn error(text: &str) -> String {
    match Eds::parse(text) {
        Ok(_) => panic!("read without error:\n{text}"),
        Err(e) => e.to_string(),
    }
}

const VAR: &str = "[1000]\nParameterName=Device type\nDataType=0x0007\nAccessType=ro\n";

#[test]
fn bad_values_name_line_key_and_expectation() {
    assert_eq!(
        error("[6041]\nParameterName=Statusword\nDataType=0xZZ\nAccessType=ro\n"),
        "line 3: [6041] DataType=0xZZ: not a hex number after 0x: expected a data type index"
    );
    assert_eq!(
        error("[6041]\nParameterName=Statusword\nDataType=0x6\nAccessType=read\n"),
        "line 4: [6041] AccessType=read: expected ro, wo, rw, rwr, rww or const"
    );
    assert_eq!(
        error("[6041]\nParameterName=S\nDataType=0x6\nAccessType=ro\nDefaultValue=0x10000\n"),
        "line 5: [6041] DefaultValue=0x10000: 65536 is out of range for UNSIGNED16 (0..=65535)"
    );
    assert_eq!(
        error("[6041]\nParameterName=S\nDataType=0x6\nAccessType=ro\nDefaultValue=$NODE+1\n"),
        "line 5: [6041] DefaultValue=$NODE+1: unknown variable $NODE (only $NODEID is defined): expected an integer for UNSIGNED16"
    );
    assert_eq!(
        error("[6041]\nParameterName=S\nDataType=0x6\nAccessType=ro\nPDOMapping=2\n"),
        "line 5: [6041] PDOMapping=2: expected 0 or 1"
    );
    assert_eq!(
        error("[6041]\nParameterName=S\nObjectType=0x3\nDataType=0x6\nAccessType=ro\n"),
        "line 3: [6041] ObjectType=0x3: unknown object type: expected 0x7 VAR, 0x8 ARRAY, 0x9 RECORD, 0x2 DOMAIN, 0x5 DEFTYPE, 0x6 DEFSTRUCT or 0x0 NULL"
    );
    assert_eq!(
        error(&format!("{VAR}[DeviceInfo]\nVendorNumber=0x1FFFFFFFF\n")),
        "line 6: [DeviceInfo] VendorNumber=0x1FFFFFFFF: 8589934591 is out of range: expected a 32-bit vendor ID"
    );
    assert_eq!(
        error(&format!("{VAR}[DeviceComissioning]\nNodeID=300\n")),
        "line 6: [DeviceComissioning] NodeID=300: 300 is out of range: expected an 8-bit node ID"
    );
    assert_eq!(
        error(&format!(
            "{VAR}[OptionalObjects]\nSupportedObjects=1\n1=0x10000\n"
        )),
        "line 7: [OptionalObjects] 1=0x10000: expected an object index 0x0000..=0xFFFF"
    );
}

#[test]
fn missing_keys_and_sections_are_named() {
    assert_eq!(
        error("[1000]\nParameterName=Device type\nAccessType=ro\n"),
        "line 1: [1000] has no DataType=: a VAR object needs it"
    );
    assert_eq!(
        error("[1000]\nDataType=0x7\nAccessType=ro\n"),
        "line 1: [1000] has no ParameterName=: every object needs a name"
    );
    assert_eq!(
        error(&format!(
            "{VAR}[1018sub1]\nParameterName=Vendor-ID\nDataType=0x7\nAccessType=ro\n"
        )),
        "line 5: [1018sub1] has no object section [1018]: expected one for its sub-objects"
    );
    assert_eq!(
        error(&format!(
            "{VAR}[1000sub1]\nParameterName=x\nDataType=0x7\nAccessType=ro\n"
        )),
        "line 5: [1000sub1] is a sub-object of VAR object 0x1000: expected an ARRAY or RECORD"
    );
    assert_eq!(
        error(
            "[1018]\nParameterName=Identity\nObjectType=0x9\n[1018sub1]\nParameterName=Vendor-ID\nDataType=0x7\nAccessType=ro\n"
        ),
        "line 1: [1018] has no SubNumber=: an ARRAY or RECORD needs SubNumber= (or CompactSubObj=)"
    );
    assert_eq!(
        error(
            "[1018]\nParameterName=Identity\nObjectType=0x9\nSubNumber=1\n[1018sub1]\nParameterName=Vendor-ID\nDataType=0x7\nAccessType=ro\n"
        ),
        "line 1: [1018] is RECORD but has no [1018sub0]: expected sub 0 to hold the number of entries"
    );
    assert_eq!(
        error("[1003]\nParameterName=Errors\nObjectType=0x8\nCompactSubObj=4\nAccessType=ro\n"),
        "line 1: [1003] has no DataType=: a CompactSubObj object gives its sub-objects' type here"
    );
    assert_eq!(
        error("[FileInfo]\nFileName=x.eds\n"),
        "no object sections ([1000], [1018sub1], ...): expected a CiA 306 description"
    );
    assert_eq!(
        error(""),
        "no object sections ([1000], [1018sub1], ...): expected a CiA 306 description"
    );
}

#[test]
fn truncated_lines_are_errors() {
    assert_eq!(
        error(&format!("{VAR}[1001")),
        "line 5: section header `[1001` is not closed: expected `]`"
    );
    assert_eq!(
        error(&format!("{VAR}PDOMapp")),
        "line 5: `PDOMapp` is neither `[section]` nor `key=value`"
    );
    assert_eq!(
        error(&format!("{VAR}[1001] x")),
        "line 5: `[1001] x` has text after `]`: expected nothing or a `;` comment"
    );
    assert_eq!(
        error(&format!("{VAR}=1")),
        "line 5: `=1` has no key before `=`"
    );
    assert_eq!(error("[]\n"), "line 1: empty section name `[]`");
}

#[test]
fn bom_crlf_and_comments_are_accepted() {
    let text = "\u{feff}; header comment\r\n[1000] ; device type\r\n  ParameterName = Device type  \r\n\tDataType\t=\t0x0007\r\nAccessType = RO\r\n";
    let eds = Eds::parse(text).unwrap();
    let entry = eds.entry(0x1000, 0).unwrap();
    assert_eq!(entry.name, "Device type");
    assert_eq!(entry.line, 2);
    assert_eq!(entry.access, eds::Access::ReadOnly);
    let bytes = [
        b"\xEF\xBB\xBF".as_slice(),
        text.trim_start_matches('\u{feff}').as_bytes(),
    ]
    .concat();
    assert_eq!(Eds::parse_bytes(&bytes).unwrap(), eds);
}

#[test]
fn dcf_spelt_commissioning_and_node_id_only_entries() {
    let text = format!("{VAR}DefaultValue=$NODEID\n[DeviceCommissioning]\nNodeID=7\n");
    let eds = Eds::parse(&text).unwrap();
    assert!(eds.is_dcf());
    assert_eq!(eds.node_id(), Some(7));
    assert_eq!(
        eds.entry(0x1000, 0).unwrap().value_for_node(7),
        Some(eds::Value::Integer(7))
    );
}
