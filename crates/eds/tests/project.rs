//! The project's own device descriptions read cleanly and offer what the controller maps.

use std::path::Path;

use eds::check::{self, Direction, Expected, ExpectedType, Mismatch};
use eds::{Access, DataType, Eds, Value};

fn project(name: &str) -> Eds {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../protocol/eds")
        .join(name);
    let eds = Eds::from_path(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(eds.warnings(), &[], "{name}");
    eds
}

#[test]
fn drive_offers_the_velocity_mode_pdos() {
    let eds = project("drive.eds");
    assert_eq!(eds.objects().count(), 36);
    assert_eq!(eds.device_info().vendor_number, Some(0xE7D));
    assert_eq!(
        (eds.device_info().nr_of_rxpdo, eds.device_info().nr_of_txpdo),
        (Some(1), Some(2))
    );
    let controlword = eds.entry(0x6040, 0).unwrap();
    assert_eq!(
        (controlword.data_type, controlword.access),
        (DataType::Unsigned16, Access::ReadWrite)
    );
    assert!(controlword.may_map_to_rpdo());
    assert!(eds.entry(0x60FF, 0).unwrap().may_map_to_rpdo());
    assert!(!eds.entry(0x6041, 0).unwrap().may_map_to_rpdo());
    assert_eq!(
        eds.entry(0x1400, 1).unwrap().value_for_node(1),
        Some(Value::Integer(0x201))
    );
    let needed = [
        Expected::new(
            0x6040,
            0,
            ExpectedType::Exact(DataType::Unsigned16),
            Direction::Rpdo,
        )
        .named("controlword"),
        Expected::new(
            0x60FF,
            0,
            ExpectedType::Exact(DataType::Integer32),
            Direction::Rpdo,
        )
        .named("target velocity"),
        Expected::new(0x6041, 0, ExpectedType::Bits(16), Direction::Tpdo).named("statusword"),
        Expected::new(
            0x6064,
            0,
            ExpectedType::Exact(DataType::Integer32),
            Direction::Tpdo,
        ),
        Expected::new(
            0x606C,
            0,
            ExpectedType::Exact(DataType::Integer32),
            Direction::Tpdo,
        ),
    ];
    assert_eq!(check::mappable(&eds, &needed), Ok(()));
}

#[test]
fn encoders_send_their_position() {
    for (name, data_type) in [
        ("encoder.eds", DataType::Unsigned32),
        ("linear-encoder.eds", DataType::Integer32),
    ] {
        let eds = project(name);
        assert_eq!(eds.objects().count(), 19, "{name}");
        let position = eds.entry(0x6004, 0).unwrap();
        assert_eq!(position.data_type, data_type, "{name}");
        assert!(
            position.may_map_to_tpdo() && !position.may_map_to_rpdo(),
            "{name}"
        );
        assert_eq!(
            eds.entry(0x1800, 1).unwrap().value_for_node(0x21),
            Some(Value::Integer(0x4000_01A1)),
            "{name}"
        );
        let needed = [Expected::new(
            0x6004,
            0,
            ExpectedType::Exact(data_type),
            Direction::Tpdo,
        )];
        assert_eq!(check::mappable(&eds, &needed), Ok(()), "{name}");
        let wrong = [
            Expected::new(0x6004, 0, ExpectedType::Bits(32), Direction::Rpdo)
                .named("position value"),
        ];
        let mismatches = check::mappable(&eds, &wrong).unwrap_err();
        assert!(matches!(
            mismatches.as_slice(),
            [Mismatch::WrongDirection {
                access: Access::ReadOnly,
                ..
            }]
        ));
    }
}
