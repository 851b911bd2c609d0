//! The hand-written fixtures read to the exact values they hold.

use std::path::{Path, PathBuf};

use eds::{Access, DataType, Eds, ObjectType, Value};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn read(name: &str) -> Eds {
    Eds::from_path(fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn vendor_drive_header_sections() {
    let eds = read("vendor-drive.eds");
    assert!(!eds.is_dcf());
    assert_eq!(eds.warnings(), &[]);
    let file = eds.file_info();
    assert_eq!(file.file_name.as_deref(), Some("vendor-drive.eds"));
    assert_eq!(file.file_version, Some(3));
    assert_eq!(file.eds_version.as_deref(), Some("4.0"));
    assert_eq!(file.created_by.as_deref(), Some("Test Vendor"));
    let info = eds.device_info();
    assert_eq!(info.vendor_name.as_deref(), Some("Test Vendor GmbH"));
    assert_eq!(info.vendor_number, Some(0x1A2));
    assert_eq!(info.product_number, Some(4021));
    assert_eq!(info.revision_number, Some(0x0001_0002));
    assert_eq!(info.baud_rates_kbit_s, vec![125, 250, 500, 1000]);
    assert_eq!(info.granularity_bits, Some(8));
    assert_eq!((info.nr_of_rxpdo, info.nr_of_txpdo), (Some(4), Some(4)));
    assert!(info.simple_boot_up_slave && !info.simple_boot_up_master && info.lss_supported);
    assert_eq!(eds.dummy_usage(), &[0x2, 0x3, 0x5]);
    assert_eq!(eds.mandatory_objects(), &[0x1000, 0x1001, 0x1018]);
    assert_eq!(eds.optional_objects().len(), 10);
    assert_eq!(
        eds.manufacturer_objects(),
        &[0x2000, 0x2001, 0x2002, 0x2010, 0x2100]
    );
    assert_eq!(eds.comments().len(), 2);
    assert_eq!(eds.comments()[1], "Velocity mode only.");
    assert_eq!(eds.objects().count(), 18);
    assert_eq!(eds.entries().count(), 33);
    assert!(eds.commissioning().is_none());
}

#[test]
fn vendor_drive_variables_and_values() {
    let eds = read("vendor-drive.eds");
    let device_type = eds.entry(0x1000, 0).unwrap();
    assert_eq!(device_type.access, Access::Const);
    assert_eq!(device_type.data_type, DataType::Unsigned32);
    assert_eq!(
        device_type.default_value.as_ref().map(|l| &l.value),
        Some(&Value::Integer(0x0002_0192))
    );
    // Octal: 0764 is 500 ms.
    let heartbeat = eds.entry(0x1017, 0).unwrap();
    let default = heartbeat.default_value.as_ref().unwrap();
    assert_eq!(
        (default.raw.as_str(), &default.value),
        ("0764", &Value::Integer(500))
    );
    assert_eq!(
        heartbeat.high_limit.as_ref().unwrap().value,
        Value::Integer(65535)
    );

    let target = eds.entry(0x60FF, 0).unwrap();
    assert_eq!(target.name, "Target velocity");
    assert_eq!(target.line, 352);
    assert_eq!(
        target.default_value.as_ref().unwrap().value,
        Value::Integer(-1000)
    );
    assert_eq!(
        target.low_limit.as_ref().unwrap().value,
        Value::Integer(-2_147_483_648)
    );
    assert_eq!(
        target.high_limit.as_ref().unwrap().value,
        Value::Integer(0x7FFF_FFFF)
    );
    assert!(target.may_map_to_rpdo() && !target.may_map_to_tpdo());

    let controlword = eds.entry(0x6040, 0).unwrap();
    assert_eq!(controlword.access, Access::ReadWriteOutput);
    assert!(controlword.may_map_to_rpdo() && !controlword.may_map_to_tpdo());
    let velocity = eds.entry(0x606C, 0).unwrap();
    assert_eq!(velocity.access, Access::ReadWriteInput);
    assert_eq!(
        velocity.default_value, None,
        "an empty DefaultValue is no value"
    );
    assert!(velocity.may_map_to_tpdo() && !velocity.may_map_to_rpdo());
    assert!(eds.entry(0x6041, 0).unwrap().may_map_to_tpdo());
    assert_eq!(eds.entry(0x6060, 0).unwrap().data_type, DataType::Integer8);
    assert!(
        !eds.entry(0x1000, 0).unwrap().may_map_to_tpdo(),
        "PDOMapping=0"
    );

    let label = eds.entry(0x2001, 0).unwrap();
    assert_eq!(
        label.default_value.as_ref().unwrap().value,
        Value::Text("Axis 1 ; cart".into())
    );
    assert_eq!(label.default_value.as_ref().unwrap().line, 262);
    let gain = eds.entry(0x2002, 0).unwrap();
    assert_eq!(gain.default_value.as_ref().unwrap().value, Value::Real(1.5));

    let firmware = eds.object(0x2000).unwrap();
    assert_eq!(firmware.object_type, ObjectType::Domain);
    assert_eq!(firmware.download_file.as_deref(), Some("firmware.bin"));
    let image = firmware.entry(0).unwrap();
    assert_eq!(
        (image.data_type, image.access),
        (DataType::Domain, Access::WriteOnly)
    );
}

#[test]
fn vendor_drive_records_arrays_and_node_id() {
    let eds = read("vendor-drive.eds");
    let identity = eds.object(0x1018).unwrap();
    assert_eq!(identity.object_type, ObjectType::Record);
    assert_eq!(identity.sub_number, Some(4));
    let subs: Vec<u8> = identity.entries().map(|e| e.sub).collect();
    assert_eq!(subs, vec![0, 1, 2, 3]);
    assert_eq!(
        eds.entry(0x1018, 2)
            .unwrap()
            .default_value
            .as_ref()
            .unwrap()
            .value,
        Value::Integer(4021)
    );
    assert!(eds.entry(0x1018, 4).is_none());

    let rpdo_cob = eds.entry(0x1400, 1).unwrap();
    let cob = rpdo_cob.default_value.as_ref().unwrap();
    assert_eq!(cob.raw, "$NODEID+0x200");
    assert_eq!(cob.value, Value::NodeRelative(0x200));
    assert_eq!(cob.value_for_node(3), Value::Integer(0x203));
    assert_eq!(
        eds.entry(0x1800, 1).unwrap().value_for_node(0x7F),
        Some(Value::Integer(0x1FF))
    );
    assert_eq!(
        eds.entry(0x1800, 5).unwrap().value_for_node(1),
        Some(Value::Integer(10))
    );
    assert_eq!(eds.object(0x1800).unwrap().entries().count(), 3);
    assert_eq!(
        eds.entry(0x1400, 2)
            .unwrap()
            .default_value
            .as_ref()
            .unwrap()
            .value,
        Value::Integer(255)
    );

    let inputs = eds.object(0x2010).unwrap();
    assert_eq!(inputs.object_type, ObjectType::Array);
    assert_eq!(
        inputs
            .entry(1)
            .unwrap()
            .default_value
            .as_ref()
            .unwrap()
            .value,
        Value::Integer(-12)
    );
    assert_eq!(
        inputs
            .entry(2)
            .unwrap()
            .default_value
            .as_ref()
            .unwrap()
            .value,
        Value::Integer(10)
    );
    assert!(inputs.entry(2).unwrap().may_map_to_tpdo());
}

#[test]
fn compact_sub_objects_take_names_and_values_from_their_sections() {
    let eds = read("vendor-drive.eds");
    let limits = eds.object(0x2100).unwrap();
    assert_eq!(limits.compact_sub_obj, Some(3));
    let entries: Vec<(u8, &str, DataType, Access)> = limits
        .entries()
        .map(|e| (e.sub, e.name.as_str(), e.data_type, e.access))
        .collect();
    assert_eq!(
        entries,
        vec![
            (
                0,
                "Number of entries",
                DataType::Unsigned8,
                Access::ReadOnly
            ),
            (1, "Lower limit", DataType::Integer32, Access::ReadWrite),
            (2, "Limit set2", DataType::Integer32, Access::ReadWrite),
            (3, "Upper limit", DataType::Integer32, Access::ReadWrite),
        ]
    );
    let value = |sub| {
        limits
            .entry(sub)
            .unwrap()
            .default_value
            .as_ref()
            .unwrap()
            .value
            .clone()
    };
    assert_eq!(value(0), Value::Integer(3));
    assert_eq!(value(1), Value::Integer(-5000));
    assert_eq!(value(2), Value::Integer(0), "the object's DefaultValue");
    assert_eq!(value(3), Value::Integer(5000));
    assert_eq!(
        limits
            .entry(3)
            .unwrap()
            .default_value
            .as_ref()
            .unwrap()
            .line,
        319
    );
}

#[test]
fn dcf_carries_parameter_values_and_commissioning() {
    let dcf = read("vendor-drive.dcf");
    assert!(dcf.is_dcf());
    assert_eq!(dcf.warnings(), &[]);
    let c = dcf.commissioning().unwrap();
    assert_eq!(c.node_id, Some(5));
    assert_eq!(dcf.node_id(), Some(5));
    assert_eq!(c.node_name.as_deref(), Some("Cart drive"));
    assert_eq!(c.baudrate_kbit_s, Some(500));
    assert_eq!(c.net_number, Some(1));
    assert_eq!(c.network_name.as_deref(), Some("Pendulum rig"));
    assert!(!c.canopen_manager);
    assert_eq!(c.lss_serial_number, Some(123_456));

    let cob = dcf.entry(0x1400, 1).unwrap();
    assert_eq!(cob.parameter_value.as_ref().unwrap().raw, "$NODEID+0x300");
    assert_eq!(cob.value_for_node(5), Some(Value::Integer(0x305)));
    assert_eq!(
        cob.default_value.as_ref().unwrap().value_for_node(5),
        Value::Integer(0x205)
    );
    assert_eq!(cob.denotation.as_deref(), Some("RPDO1 of axis 1"));
    let heartbeat = dcf.entry(0x1017, 0).unwrap();
    assert_eq!(heartbeat.value().unwrap().value, Value::Integer(100));
    // In a DCF the [xxxxValue] section holds the configured values.
    let lower = dcf.entry(0x2100, 1).unwrap();
    assert_eq!(
        lower.parameter_value.as_ref().unwrap().value,
        Value::Integer(-4000)
    );
    assert_eq!(
        lower.default_value.as_ref().unwrap().value,
        Value::Integer(0)
    );
    // An entry without ParameterValue falls back to its default.
    assert_eq!(
        dcf.entry(0x60FF, 0).unwrap().value_for_node(5),
        Some(Value::Integer(-1000))
    );
}

#[test]
fn messy_file_is_read_with_warnings() {
    let eds = read("messy.eds");
    let lines: Vec<usize> = eds.warnings().iter().map(|w| w.line).collect();
    assert_eq!(lines, vec![10, 16, 48, 50, 61, 62], "{:#?}", eds.warnings());
    assert_eq!(
        eds.warnings()[0].to_string(),
        "line 10: not UTF-8 from here on; the file was read as Latin-1"
    );
    assert_eq!(
        eds.warnings()[2].to_string(),
        "line 48: [1018SUB1] DefaultValue repeated (first on line 47); the later value \"0x0000ABCE\" wins"
    );
    assert_eq!(
        eds.warnings()[3].to_string(),
        "line 50: [1a00] SubNumber=2 but 3 sub-object sections were found"
    );
    let info = eds.device_info();
    assert_eq!(eds.file_info().file_name.as_deref(), Some("messy.eds"));
    assert_eq!(eds.file_info().file_version, Some(2));
    assert_eq!(info.vendor_name.as_deref(), Some("Acme Antriebe"));
    assert_eq!(info.vendor_number, Some(0xABCD));
    assert_eq!(
        info.product_name.as_deref(),
        Some("M\u{e4}rklin-style drive")
    );
    assert_eq!(
        info.product_number,
        Some(0x10),
        "from the repeated [deviceinfo]"
    );
    assert_eq!((info.nr_of_rxpdo, info.nr_of_txpdo), (Some(2), Some(2)));
    assert_eq!(info.baud_rates_kbit_s, vec![500]);
    assert_eq!(eds.mandatory_objects(), &[0x1000, 0x1018]);

    let device_type = eds.entry(0x1000, 0).unwrap();
    assert_eq!(device_type.access, Access::Const);
    assert_eq!(
        device_type.default_value.as_ref().unwrap().value,
        Value::Integer(0x0002_0192)
    );
    assert_eq!(
        eds.entry(0x1018, 1)
            .unwrap()
            .default_value
            .as_ref()
            .unwrap()
            .value,
        Value::Integer(0xABCE)
    );
    let count = eds.entry(0x1A00, 0).unwrap();
    assert_eq!(
        (count.name.as_str(), count.access),
        ("Number of mapped objects", Access::ReadWrite)
    );
    assert_eq!(
        count.default_value.as_ref().unwrap().value,
        Value::Integer(2)
    );
    assert_eq!(eds.object(0x1A00).unwrap().entries().count(), 3);

    let velocity = eds.entry(0x606C, 0).unwrap();
    assert_eq!(velocity.name, "Geschwindigkeit Istwert [\u{b5}m/s]");
    assert_eq!(velocity.access, Access::ReadOnly);
    assert!(velocity.may_map_to_tpdo());
    assert_eq!(
        velocity.low_limit.as_ref().unwrap().value,
        Value::Integer(-100_000)
    );
    assert_eq!(
        velocity.high_limit.as_ref().unwrap().value,
        Value::Integer(100_000)
    );
    assert_eq!(
        eds.section("DEVICEINFO")
            .unwrap()
            .get("productnumber")
            .unwrap()
            .line,
        17
    );
}

#[test]
fn broken_fixtures_name_the_line() {
    let err = Eds::from_path(fixture("truncated.eds")).unwrap_err();
    assert_eq!(
        err.to_string(),
        "line 329: section header `[604` is not closed: expected `]`"
    );
    let err = Eds::from_path(fixture("garbled.eds")).unwrap_err();
    assert_eq!(
        err.to_string(),
        "line 90: control character U+0000: expected text"
    );
    let err = Eds::from_path(fixture("no-such-file.eds")).unwrap_err();
    assert!(
        err.to_string()
            .ends_with("no-such-file.eds: No such file or directory (os error 2)"),
        "{err}"
    );
}
