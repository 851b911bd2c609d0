//! Each way a description can fall short of what the controller maps is reported by name.

use eds::DataType;
use eds::Eds;
use eds::check::{self, Direction, Expected, ExpectedType, Mismatch};

const DRIVE: &str = "\
[6040]
ParameterName=Controlword
DataType=0x0006
AccessType=rww
PDOMapping=1

[6041]
ParameterName=Statusword
DataType=0x0006
AccessType=ro
PDOMapping=1

[60FF]
ParameterName=Target velocity
DataType=0x0003
AccessType=rw
PDOMapping=0
";

fn rpdo(index: u16, data_type: DataType, name: &str) -> Expected {
    Expected::new(index, 0, ExpectedType::Exact(data_type), Direction::Rpdo).named(name)
}

#[test]
fn every_mismatch_names_the_object() {
    let eds = Eds::parse(DRIVE).unwrap();
    let needed = [
        rpdo(0x6040, DataType::Unsigned16, "controlword"),
        rpdo(0x60FF, DataType::Integer32, "target velocity"),
        rpdo(0x6041, DataType::Unsigned16, "statusword"),
        Expected::new(0x6064, 0, ExpectedType::Bits(32), Direction::Tpdo)
            .named("position actual value"),
        Expected::new(0x6040, 1, ExpectedType::Bits(16), Direction::Tpdo),
    ];
    let messages: Vec<String> = check::mappable(&eds, &needed)
        .unwrap_err()
        .iter()
        .map(ToString::to_string)
        .collect();
    assert_eq!(
        messages,
        vec![
            "0x60FF:00 target velocity: the description says INTEGER16 (\"Target velocity\"), expected INTEGER32",
            "0x60FF:00 target velocity: PDOMapping=0 (\"Target velocity\"), expected 1 to map it to an RPDO (received by the device)",
            "0x6041:00 statusword: AccessType=ro (\"Statusword\") forbids mapping to an RPDO (received by the device); expected wo, rw or rww",
            "0x6064:00 position actual value: not in the description; expected a 32-bit type mappable to a TPDO (sent by the device)",
            "0x6040:01: not in the description; expected a 16-bit type mappable to a TPDO (sent by the device)",
        ]
    );
}

#[test]
fn rww_is_not_sent_and_bits_accept_any_type_of_that_size() {
    let eds = Eds::parse(DRIVE).unwrap();
    let needed = [Expected::new(
        0x6040,
        0,
        ExpectedType::Bits(16),
        Direction::Tpdo,
    )];
    let mismatches = check::mappable(&eds, &needed).unwrap_err();
    assert!(matches!(
        mismatches.as_slice(),
        [Mismatch::WrongDirection {
            access: eds::Access::ReadWriteOutput,
            ..
        }]
    ));
    let needed = [Expected::new(
        0x6041,
        0,
        ExpectedType::Bits(16),
        Direction::Tpdo,
    )];
    assert_eq!(check::mappable(&eds, &needed), Ok(()));
    assert_eq!(check::mappable(&eds, &[]), Ok(()));
}
