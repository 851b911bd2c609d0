//! The CiA 301 communication objects every slave of the rig has.

use protocol::id::{CobId, NodeId};
use protocol::od::{
    Access, COB_ID_EMCY, COB_ID_SYNC, CONSUMER_HEARTBEAT_TIME, DEVICE_NAME, DEVICE_TYPE,
    ERROR_REGISTER, HARDWARE_VERSION, IDENTITY, Index, PRODUCER_HEARTBEAT_TIME, SOFTWARE_VERSION,
};

use crate::heartbeat::ConsumerEntry;
use crate::od::{Dictionary, Entry, Value};

/// 0x1200: SDO server parameter (sub 1 COB-ID client → server, sub 2 server → client).
pub const SDO_SERVER_PARAMETER: Index = Index(0x1200);

/// The identity object 0x1018, the device type 0x1000 and the manufacturer's strings
/// 0x1008..=0x100A.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Identity {
    /// 0x1000: device profile number in the low 16 bits, additional information above.
    pub device_type: u32,
    /// 0x1018 sub 1.
    pub vendor_id: u32,
    /// 0x1018 sub 2.
    pub product_code: u32,
    /// 0x1018 sub 3.
    pub revision: u32,
    /// 0x1018 sub 4.
    pub serial: u32,
    /// 0x1008 manufacturer device name (left out of the dictionary when empty).
    pub device_name: &'static str,
    /// 0x1009 manufacturer hardware version (left out when empty).
    pub hardware_version: &'static str,
    /// 0x100A manufacturer software version (left out when empty).
    pub software_version: &'static str,
}

/// What [`insert_communication_objects`] writes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CommunicationConfig {
    /// The node (default EMCY and SDO COB-IDs).
    pub node: NodeId,
    /// Device type and identity.
    pub identity: Identity,
    /// 0x1017 power-on value, in ms (0 = no heartbeat).
    pub heartbeat_period_ms: u16,
    /// 0x1016 power-on entries.
    pub consumers: Vec<ConsumerEntry>,
    /// Number of 0x1016 sub-entries (at least the number of `consumers`).
    pub consumer_slots: u8,
}

/// Add 0x1000, 0x1001, 0x1005, the strings 0x1008..=0x100A, 0x1014, 0x1016, 0x1017, 0x1018
/// and 0x1200 to a dictionary.
pub fn insert_communication_objects(od: &mut Dictionary, config: &CommunicationConfig) {
    let node = config.node;
    od.insert(
        DEVICE_TYPE.var(),
        Entry::constant(Value::U32(config.identity.device_type)),
    )
    .insert(ERROR_REGISTER.var(), Entry::ro(Value::U8(0)).mappable())
    .insert(
        COB_ID_SYNC.var(),
        Entry::rw(Value::U32(u32::from(CobId::SYNC.raw()))),
    )
    .insert(
        COB_ID_EMCY.var(),
        Entry::ro(Value::U32(u32::from(CobId::emcy(node).raw()))),
    )
    .insert(
        PRODUCER_HEARTBEAT_TIME.var(),
        Entry::rw(Value::U16(config.heartbeat_period_ms)),
    );
    let slots = config
        .consumer_slots
        .max(u8::try_from(config.consumers.len()).unwrap_or(u8::MAX))
        .max(1);
    od.insert_record(
        CONSUMER_HEARTBEAT_TIME,
        (1..=slots).map(|sub| {
            let raw = config
                .consumers
                .get(usize::from(sub - 1))
                .map_or(0, |e| e.raw());
            (sub, Entry::rw(Value::U32(raw)))
        }),
    );
    let id = config.identity;
    for (index, text) in [
        (DEVICE_NAME, id.device_name),
        (HARDWARE_VERSION, id.hardware_version),
        (SOFTWARE_VERSION, id.software_version),
    ] {
        if !text.is_empty() {
            od.insert(index.var(), Entry::visible_string(Access::Const, text));
        }
    }
    od.insert_record(
        IDENTITY,
        [
            (1, Entry::ro(Value::U32(id.vendor_id))),
            (2, Entry::ro(Value::U32(id.product_code))),
            (3, Entry::ro(Value::U32(id.revision))),
            (4, Entry::ro(Value::U32(id.serial))),
        ],
    );
    od.insert_record(
        SDO_SERVER_PARAMETER,
        [
            (
                1,
                Entry::ro(Value::U32(u32::from(CobId::sdo_rx(node).raw()))),
            ),
            (
                2,
                Entry::ro(Value::U32(u32::from(CobId::sdo_tx(node).raw()))),
            ),
        ],
    );
}

#[cfg(test)]
mod test {
    use super::*;
    use protocol::od::ObjectAddr;

    #[test]
    fn objects_present_with_their_values() {
        let mut od = Dictionary::new();
        let node = NodeId::new(2).unwrap();
        insert_communication_objects(
            &mut od,
            &CommunicationConfig {
                node,
                identity: Identity {
                    device_type: 0x0001_0196,
                    vendor_id: 0x1234,
                    device_name: "test node",
                    ..Identity::default()
                },
                heartbeat_period_ms: 100,
                consumers: vec![ConsumerEntry {
                    node: NodeId::new(127).unwrap(),
                    timeout_ms: 350,
                }],
                consumer_slots: 2,
            },
        );
        assert_eq!(od.get(DEVICE_TYPE.var()), Some(Value::U32(0x0001_0196)));
        assert_eq!(od.get_bytes(DEVICE_NAME.var()), Some(&b"test node"[..]));
        assert_eq!(
            od.get_bytes(HARDWARE_VERSION.var()),
            None,
            "empty: left out"
        );
        assert_eq!(od.get(ObjectAddr::new(0x1014, 0)), Some(Value::U32(0x82)));
        assert_eq!(od.get(ObjectAddr::new(0x1016, 0)), Some(Value::U8(2)));
        assert_eq!(
            od.get(ObjectAddr::new(0x1016, 1)),
            Some(Value::U32(0x007F_015E))
        );
        assert_eq!(od.get(ObjectAddr::new(0x1016, 2)), Some(Value::U32(0)));
        assert_eq!(od.get(ObjectAddr::new(0x1017, 0)), Some(Value::U16(100)));
        assert_eq!(od.get(ObjectAddr::new(0x1018, 0)), Some(Value::U8(4)));
        assert_eq!(od.get(ObjectAddr::new(0x1018, 1)), Some(Value::U32(0x1234)));
        assert_eq!(od.get(ObjectAddr::new(0x1200, 1)), Some(Value::U32(0x602)));
        assert_eq!(od.get(ObjectAddr::new(0x1200, 2)), Some(Value::U32(0x582)));
    }
}
