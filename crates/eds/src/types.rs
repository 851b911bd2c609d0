//! Object types, data types, access types and values as CiA 306 writes them.

use std::fmt;

/// The `ObjectType=` of an object (CiA 301 object codes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjectType {
    /// NULL, 0x0.
    Null,
    /// DOMAIN, 0x2.
    Domain,
    /// DEFTYPE, 0x5.
    DefType,
    /// DEFSTRUCT, 0x6.
    DefStruct,
    /// VAR, 0x7 (also what an absent `ObjectType=` means).
    Var,
    /// ARRAY, 0x8.
    Array,
    /// RECORD, 0x9.
    Record,
}

impl ObjectType {
    /// Decode an object code; `None` for codes CiA 301 does not define.
    pub const fn from_code(code: u32) -> Option<ObjectType> {
        Some(match code {
            0x0 => ObjectType::Null,
            0x2 => ObjectType::Domain,
            0x5 => ObjectType::DefType,
            0x6 => ObjectType::DefStruct,
            0x7 => ObjectType::Var,
            0x8 => ObjectType::Array,
            0x9 => ObjectType::Record,
            _ => return None,
        })
    }

    /// The object code.
    pub const fn code(self) -> u8 {
        match self {
            ObjectType::Null => 0x0,
            ObjectType::Domain => 0x2,
            ObjectType::DefType => 0x5,
            ObjectType::DefStruct => 0x6,
            ObjectType::Var => 0x7,
            ObjectType::Array => 0x8,
            ObjectType::Record => 0x9,
        }
    }

    /// True for the types whose values live in sub-objects (ARRAY, RECORD, DEFSTRUCT).
    pub const fn has_sub_objects(self) -> bool {
        matches!(
            self,
            ObjectType::Array | ObjectType::Record | ObjectType::DefStruct
        )
    }
}

impl fmt::Display for ObjectType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ObjectType::Null => "NULL",
            ObjectType::Domain => "DOMAIN",
            ObjectType::DefType => "DEFTYPE",
            ObjectType::DefStruct => "DEFSTRUCT",
            ObjectType::Var => "VAR",
            ObjectType::Array => "ARRAY",
            ObjectType::Record => "RECORD",
        })
    }
}

/// The `DataType=` of an entry (CiA 301 data type indices).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[allow(missing_docs)]
pub enum DataType {
    Boolean,
    Integer8,
    Integer16,
    Integer32,
    Unsigned8,
    Unsigned16,
    Unsigned32,
    Real32,
    VisibleString,
    OctetString,
    UnicodeString,
    TimeOfDay,
    TimeDifference,
    Domain,
    Integer24,
    Real64,
    Integer40,
    Integer48,
    Integer56,
    Integer64,
    Unsigned24,
    Unsigned40,
    Unsigned48,
    Unsigned56,
    Unsigned64,
    /// Any other code, kept as written (complex types, vendor types).
    Unknown(u16),
}

impl DataType {
    /// Decode a data type index.
    pub const fn from_code(code: u16) -> DataType {
        match code {
            0x01 => DataType::Boolean,
            0x02 => DataType::Integer8,
            0x03 => DataType::Integer16,
            0x04 => DataType::Integer32,
            0x05 => DataType::Unsigned8,
            0x06 => DataType::Unsigned16,
            0x07 => DataType::Unsigned32,
            0x08 => DataType::Real32,
            0x09 => DataType::VisibleString,
            0x0A => DataType::OctetString,
            0x0B => DataType::UnicodeString,
            0x0C => DataType::TimeOfDay,
            0x0D => DataType::TimeDifference,
            0x0F => DataType::Domain,
            0x10 => DataType::Integer24,
            0x11 => DataType::Real64,
            0x12 => DataType::Integer40,
            0x13 => DataType::Integer48,
            0x14 => DataType::Integer56,
            0x15 => DataType::Integer64,
            0x16 => DataType::Unsigned24,
            0x18 => DataType::Unsigned40,
            0x19 => DataType::Unsigned48,
            0x1A => DataType::Unsigned56,
            0x1B => DataType::Unsigned64,
            other => DataType::Unknown(other),
        }
    }

    /// The data type index.
    pub const fn code(self) -> u16 {
        match self {
            DataType::Boolean => 0x01,
            DataType::Integer8 => 0x02,
            DataType::Integer16 => 0x03,
            DataType::Integer32 => 0x04,
            DataType::Unsigned8 => 0x05,
            DataType::Unsigned16 => 0x06,
            DataType::Unsigned32 => 0x07,
            DataType::Real32 => 0x08,
            DataType::VisibleString => 0x09,
            DataType::OctetString => 0x0A,
            DataType::UnicodeString => 0x0B,
            DataType::TimeOfDay => 0x0C,
            DataType::TimeDifference => 0x0D,
            DataType::Domain => 0x0F,
            DataType::Integer24 => 0x10,
            DataType::Real64 => 0x11,
            DataType::Integer40 => 0x12,
            DataType::Integer48 => 0x13,
            DataType::Integer56 => 0x14,
            DataType::Integer64 => 0x15,
            DataType::Unsigned24 => 0x16,
            DataType::Unsigned40 => 0x18,
            DataType::Unsigned48 => 0x19,
            DataType::Unsigned56 => 0x1A,
            DataType::Unsigned64 => 0x1B,
            DataType::Unknown(code) => code,
        }
    }

    /// The size in bits of a fixed-size type; `None` for strings, domains and unknown types.
    pub const fn bits(self) -> Option<u8> {
        Some(match self {
            DataType::Boolean => 1,
            DataType::Integer8 | DataType::Unsigned8 => 8,
            DataType::Integer16 | DataType::Unsigned16 => 16,
            DataType::Integer24 | DataType::Unsigned24 => 24,
            DataType::Integer32 | DataType::Unsigned32 | DataType::Real32 => 32,
            DataType::Integer40 | DataType::Unsigned40 => 40,
            DataType::Integer48 | DataType::Unsigned48 | DataType::TimeOfDay => 48,
            DataType::TimeDifference => 48,
            DataType::Integer56 | DataType::Unsigned56 => 56,
            DataType::Integer64 | DataType::Unsigned64 | DataType::Real64 => 64,
            _ => return None,
        })
    }

    /// True for the signed integer types.
    pub const fn is_signed_integer(self) -> bool {
        matches!(
            self,
            DataType::Integer8
                | DataType::Integer16
                | DataType::Integer24
                | DataType::Integer32
                | DataType::Integer40
                | DataType::Integer48
                | DataType::Integer56
                | DataType::Integer64
        )
    }

    /// True for BOOLEAN and the integer types (whose values are integers).
    pub const fn is_integer(self) -> bool {
        self.is_signed_integer()
            || matches!(
                self,
                DataType::Boolean
                    | DataType::Unsigned8
                    | DataType::Unsigned16
                    | DataType::Unsigned24
                    | DataType::Unsigned32
                    | DataType::Unsigned40
                    | DataType::Unsigned48
                    | DataType::Unsigned56
                    | DataType::Unsigned64
            )
    }

    /// True for REAL32 and REAL64.
    pub const fn is_real(self) -> bool {
        matches!(self, DataType::Real32 | DataType::Real64)
    }
}

impl fmt::Display for DataType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = match self {
            DataType::Boolean => "BOOLEAN",
            DataType::Integer8 => "INTEGER8",
            DataType::Integer16 => "INTEGER16",
            DataType::Integer32 => "INTEGER32",
            DataType::Unsigned8 => "UNSIGNED8",
            DataType::Unsigned16 => "UNSIGNED16",
            DataType::Unsigned32 => "UNSIGNED32",
            DataType::Real32 => "REAL32",
            DataType::VisibleString => "VISIBLE_STRING",
            DataType::OctetString => "OCTET_STRING",
            DataType::UnicodeString => "UNICODE_STRING",
            DataType::TimeOfDay => "TIME_OF_DAY",
            DataType::TimeDifference => "TIME_DIFFERENCE",
            DataType::Domain => "DOMAIN",
            DataType::Integer24 => "INTEGER24",
            DataType::Real64 => "REAL64",
            DataType::Integer40 => "INTEGER40",
            DataType::Integer48 => "INTEGER48",
            DataType::Integer56 => "INTEGER56",
            DataType::Integer64 => "INTEGER64",
            DataType::Unsigned24 => "UNSIGNED24",
            DataType::Unsigned40 => "UNSIGNED40",
            DataType::Unsigned48 => "UNSIGNED48",
            DataType::Unsigned56 => "UNSIGNED56",
            DataType::Unsigned64 => "UNSIGNED64",
            DataType::Unknown(code) => return write!(f, "data type 0x{code:04X}"),
        };
        f.write_str(name)
    }
}

/// The `AccessType=` of an entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Access {
    /// `ro`: read only.
    ReadOnly,
    /// `wo`: write only.
    WriteOnly,
    /// `rw`: read and write.
    ReadWrite,
    /// `rwr`: read and write, a process input (the device sends it in a TPDO).
    ReadWriteInput,
    /// `rww`: read and write, a process output (the device receives it in an RPDO).
    ReadWriteOutput,
    /// `const`: read only, never changes.
    Const,
}

impl Access {
    /// Decode a CiA 306 access name, ignoring ASCII case and surrounding whitespace.
    pub fn from_eds(text: &str) -> Option<Access> {
        Some(match text.trim().to_ascii_lowercase().as_str() {
            "ro" => Access::ReadOnly,
            "wo" => Access::WriteOnly,
            "rw" => Access::ReadWrite,
            "rwr" => Access::ReadWriteInput,
            "rww" => Access::ReadWriteOutput,
            "const" => Access::Const,
            _ => return None,
        })
    }

    /// The CiA 306 spelling.
    pub const fn eds_name(self) -> &'static str {
        match self {
            Access::ReadOnly => "ro",
            Access::WriteOnly => "wo",
            Access::ReadWrite => "rw",
            Access::ReadWriteInput => "rwr",
            Access::ReadWriteOutput => "rww",
            Access::Const => "const",
        }
    }

    /// True if an SDO upload may read the entry (all but `wo`).
    pub const fn readable(self) -> bool {
        !matches!(self, Access::WriteOnly)
    }

    /// True if an SDO download may write the entry (`wo`, `rw`, `rwr`, `rww`).
    pub const fn writable(self) -> bool {
        !matches!(self, Access::ReadOnly | Access::Const)
    }

    /// True if the device may receive the entry in an RPDO (`wo`, `rw`, `rww`).
    pub const fn receivable(self) -> bool {
        matches!(
            self,
            Access::WriteOnly | Access::ReadWrite | Access::ReadWriteOutput
        )
    }

    /// True if the device may send the entry in a TPDO (`ro`, `rw`, `rwr`, `const`).
    pub const fn transmittable(self) -> bool {
        matches!(
            self,
            Access::ReadOnly | Access::ReadWrite | Access::ReadWriteInput | Access::Const
        )
    }
}

impl fmt::Display for Access {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.eds_name())
    }
}

/// A value as typed by its entry's data type.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// An integer (BOOLEAN and the integer types).
    Integer(i128),
    /// `$NODEID` plus this offset, an integer once the node ID is known.
    NodeRelative(i128),
    /// REAL32 or REAL64.
    Real(f64),
    /// Strings, octet strings, domains and unknown types: the text as written.
    Text(String),
}

impl Value {
    /// Resolve `$NODEID` with `node_id`; other values are returned as they are.
    pub fn for_node(&self, node_id: u8) -> Value {
        match self {
            Value::NodeRelative(offset) => Value::Integer(offset + i128::from(node_id)),
            other => other.clone(),
        }
    }

    /// The integer for `node_id` (`$NODEID` resolved); `None` for reals and text.
    pub fn integer_for_node(&self, node_id: u8) -> Option<i128> {
        match self {
            Value::Integer(v) => Some(*v),
            Value::NodeRelative(offset) => Some(offset + i128::from(node_id)),
            _ => None,
        }
    }

    /// The integer, if it does not depend on the node ID.
    pub fn as_integer(&self) -> Option<i128> {
        match self {
            Value::Integer(v) => Some(*v),
            _ => None,
        }
    }

    /// The real number, if this is one.
    pub fn as_real(&self) -> Option<f64> {
        match self {
            Value::Real(v) => Some(*v),
            _ => None,
        }
    }

    /// The text, if this is one.
    pub fn as_text(&self) -> Option<&str> {
        match self {
            Value::Text(t) => Some(t),
            _ => None,
        }
    }
}

/// A value key (`DefaultValue=`, `ParameterValue=`, limits): the text as written and its typed value.
#[derive(Debug, Clone, PartialEq)]
pub struct Literal {
    /// The value as written (trimmed).
    pub raw: String,
    /// The value typed by the entry's data type.
    pub value: Value,
    /// The 1-based line the value is on.
    pub line: usize,
}

impl Literal {
    /// The typed value with `$NODEID` resolved for `node_id`.
    pub fn value_for_node(&self, node_id: u8) -> Value {
        self.value.for_node(node_id)
    }
}

/// Parse one CiA 306 unsigned number: `0x` hex, leading-`0` octal, or decimal.
pub fn parse_number(text: &str) -> Result<i128, String> {
    let t = text.trim();
    if t.is_empty() {
        return Err("empty number".to_string());
    }
    let (digits, radix, what) = if let Some(h) = t.strip_prefix("0x").or(t.strip_prefix("0X")) {
        (h, 16, "a hex number after 0x")
    } else if t.len() > 1 && t.starts_with('0') {
        (
            &t[1..],
            8,
            "an octal number (CiA 306 reads a leading 0 as octal)",
        )
    } else {
        (t, 10, "a number")
    };
    if digits.is_empty() || !digits.chars().all(|c| c.is_digit(radix)) {
        return Err(format!("not {what}"));
    }
    // At most 32 hex digits fit an i128 only when the top bit is clear; reject longer.
    i128::from_str_radix(digits, radix).map_err(|_| format!("{what} too large"))
}

/// Evaluate an integer expression: numbers and at most one `$NODEID`, joined by `+` or `-`.
pub fn parse_integer_expression(text: &str) -> Result<Value, String> {
    let t = text.trim();
    let mut total: i128 = 0;
    let mut node_terms = 0u32;
    let mut rest = t;
    let mut sign: i128 = 1;
    let mut expect_term = true;
    if let Some(r) = rest.strip_prefix('-') {
        sign = -1;
        rest = r;
    } else if let Some(r) = rest.strip_prefix('+') {
        rest = r;
    }
    while expect_term {
        rest = rest.trim_start();
        let end = rest.find(['+', '-']).unwrap_or(rest.len());
        let (term, tail) = rest.split_at(end);
        let term = term.trim();
        if term.eq_ignore_ascii_case("$nodeid") {
            if sign < 0 {
                return Err("$NODEID may only be added".to_string());
            }
            node_terms += 1;
            if node_terms > 1 {
                return Err("$NODEID more than once".to_string());
            }
        } else if term.starts_with('$') {
            return Err(format!("unknown variable {term} (only $NODEID is defined)"));
        } else {
            let n = parse_number(term)?;
            total = n
                .checked_mul(sign)
                .and_then(|n| total.checked_add(n))
                .ok_or_else(|| "number too large".to_string())?;
        }
        match tail.chars().next() {
            Some('+') => sign = 1,
            Some('-') => sign = -1,
            _ => expect_term = false,
        }
        rest = tail.get(1..).unwrap_or("");
    }
    Ok(if node_terms == 1 {
        Value::NodeRelative(total)
    } else {
        Value::Integer(total)
    })
}

/// The value range of an integer data type as written in a file (hex may spell a negative number).
fn integer_range(data_type: DataType) -> Option<(i128, i128)> {
    let bits = i128::from(data_type.bits()?);
    if data_type.is_signed_integer() {
        Some((-(1i128 << (bits - 1)), (1i128 << bits) - 1))
    } else {
        Some((0, (1i128 << bits) - 1))
    }
}

/// Type `text` by `data_type`; `Ok(None)` for an empty value, `Err` names the problem.
pub fn parse_value(text: &str, data_type: DataType) -> Result<Option<Value>, String> {
    let t = text.trim();
    if t.is_empty() {
        return Ok(None);
    }
    if data_type.is_integer() {
        let numeric = strip_inline_comment(t);
        let value = parse_integer_expression(numeric)
            .map_err(|p| format!("{p}: expected an integer for {data_type}"))?;
        if let (Value::Integer(v), Some((low, high))) = (&value, integer_range(data_type)) {
            if *v < low || *v > high {
                return Err(format!(
                    "{v} is out of range for {data_type} ({low}..={high})"
                ));
            }
        }
        return Ok(Some(value));
    }
    if data_type.is_real() {
        let numeric = strip_inline_comment(t);
        if let Some(hex) = numeric.strip_prefix("0x").or(numeric.strip_prefix("0X")) {
            let bits = u64::from_str_radix(hex, 16)
                .map_err(|_| format!("not a hex bit pattern: expected a {data_type}"))?;
            let real = match data_type {
                DataType::Real32 => u32::try_from(bits)
                    .map(|b| f64::from(f32::from_bits(b)))
                    .map_err(|_| {
                        format!("bit pattern wider than 32 bits: expected a {data_type}")
                    })?,
                _ => f64::from_bits(bits),
            };
            return Ok(Some(Value::Real(real)));
        }
        return numeric
            .parse::<f64>()
            .map(|v| Some(Value::Real(v)))
            .map_err(|_| format!("not a number: expected a {data_type}"));
    }
    Ok(Some(Value::Text(t.to_string())))
}

/// Cut a trailing `;` comment from a numeric value.
pub fn strip_inline_comment(text: &str) -> &str {
    text.split_once(';').map_or(text, |(v, _)| v).trim()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_in_three_bases() {
        assert_eq!(parse_number("0x1A"), Ok(26));
        assert_eq!(parse_number("0X1a"), Ok(26));
        assert_eq!(parse_number("017"), Ok(15));
        assert_eq!(parse_number("0"), Ok(0));
        assert_eq!(parse_number("42"), Ok(42));
        assert_eq!(
            parse_number("0xZZ"),
            Err("not a hex number after 0x".to_string())
        );
        assert!(parse_number("09").is_err());
        assert!(parse_number("0x").is_err());
        assert!(parse_number("1ffffffffffffffffffffffffffffffffffff").is_err());
    }

    #[test]
    fn node_id_expressions() {
        assert_eq!(
            parse_integer_expression("$NODEID+0x180"),
            Ok(Value::NodeRelative(0x180))
        );
        assert_eq!(
            parse_integer_expression("0x180 + $nodeid"),
            Ok(Value::NodeRelative(0x180))
        );
        assert_eq!(
            parse_integer_expression("$NodeId"),
            Ok(Value::NodeRelative(0))
        );
        assert_eq!(parse_integer_expression("-5"), Ok(Value::Integer(-5)));
        assert_eq!(parse_integer_expression("0x100-1"), Ok(Value::Integer(255)));
        assert!(parse_integer_expression("$NODEID+$NODEID").is_err());
        assert!(parse_integer_expression("-$NODEID").is_err());
        assert!(parse_integer_expression("$FOO+1").is_err());
        assert!(parse_integer_expression("1+").is_err());
        assert_eq!(Value::NodeRelative(0x180).integer_for_node(5), Some(0x185));
    }

    #[test]
    fn values_typed_by_data_type() {
        assert_eq!(parse_value("", DataType::Unsigned8), Ok(None));
        assert_eq!(
            parse_value("0xFFFFFFFF", DataType::Integer32),
            Ok(Some(Value::Integer(0xFFFF_FFFF)))
        );
        assert_eq!(
            parse_value("-1", DataType::Integer32),
            Ok(Some(Value::Integer(-1)))
        );
        assert_eq!(
            parse_value("256", DataType::Unsigned8),
            Err("256 is out of range for UNSIGNED8 (0..=255)".to_string())
        );
        assert_eq!(
            parse_value("1.5", DataType::Real32),
            Ok(Some(Value::Real(1.5)))
        );
        assert_eq!(
            parse_value("0x3F800000", DataType::Real32),
            Ok(Some(Value::Real(1.0)))
        );
        assert_eq!(
            parse_value(" a ; b ", DataType::VisibleString),
            Ok(Some(Value::Text("a ; b".into())))
        );
        assert_eq!(
            parse_value("10 ; ten", DataType::Unsigned16),
            Ok(Some(Value::Integer(10)))
        );
    }

    #[test]
    fn access_directions() {
        let a = |s| Access::from_eds(s).unwrap();
        assert!(a("RWW").receivable() && !a("rww").transmittable());
        assert!(a("rwr").transmittable() && !a("rwr").receivable());
        assert!(a("const").transmittable() && !a("const").writable());
        assert!(a("wo").receivable() && !a("wo").readable());
        assert_eq!(Access::from_eds("rx"), None);
    }
}
