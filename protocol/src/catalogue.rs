//! The default message catalogue of the rig as data, and the classifier that turns any
//! received frame into a typed [`Message`].
//!
//! The defaults reproduce the architecture's table (node IDs: drive 1, cart encoder 2,
//! pendulum encoder 3, controller 127):
//!
//! | what | COB-ID | payload |
//! |---|---|---|
//! | NMT | 0x000 | command, node |
//! | SYNC | 0x080 | counter 1..=240, every 10 ms |
//! | EMCY | 0x080 + node | error code, register, 5 vendor bytes |
//! | drive TPDO1 | 0x181 | statusword u16 (0x6041), velocity actual i32 (0x606C) |
//! | drive TPDO2 | 0x281 | position actual i32 (0x6064) |
//! | cart encoder TPDO1 | 0x182 | position value i32 (0x6004) |
//! | pendulum encoder TPDO1 | 0x183 | position value i32 (0x6004) |
//! | drive RPDO1 | 0x201 | controlword u16 (0x6040), target i32 (0x60FF, or 0x2010 rotary) |
//! | SDO | 0x600 + node / 0x580 + node | expedited |
//! | heartbeat | 0x700 + node | NMT state, every 100 ms |
//!
//! With the `serde` feature the catalogue loads from a TOML section such as `[catalogue]`;
//! every field has a default, so a file names only what it changes. PDO COB-IDs left out
//! follow the node IDs (predefined connection set).

use core::f64::consts::TAU;
use core::fmt;

use embedded_can::{Frame, Id};

use crate::cia402::{Controlword, Statusword};
use crate::emcy::EmcyRepr;
use crate::error::Error;
use crate::frame;
use crate::heartbeat::HeartbeatRepr;
use crate::id::{CobId, FunctionCode, NodeId};
use crate::nmt::NmtRepr;
use crate::od::{self, ObjectAddr};
use crate::pdo::{MappingEntry, PdoMapping, sign_extend};
use crate::sdo::{SdoRequest, SdoResponse};
use crate::sync::SyncRepr;

const fn node(raw: u8) -> NodeId {
    match NodeId::new(raw) {
        Some(n) => n,
        None => NodeId::MIN,
    }
}

const fn mapping(entries: &[MappingEntry]) -> PdoMapping {
    match PdoMapping::new(entries) {
        Ok(m) => m,
        Err(_) => PdoMapping::EMPTY,
    }
}

/// The statusword entry of the drive TPDO1 (0x6041, 16 bits).
pub const STATUSWORD_ENTRY: MappingEntry = MappingEntry::new(od::STATUSWORD.var(), 16);
/// The velocity actual entry of the drive TPDO1 (0x606C, 32 bits).
pub const VELOCITY_ACTUAL_ENTRY: MappingEntry = MappingEntry::new(od::VELOCITY_ACTUAL.var(), 32);
/// The position actual entry of the drive TPDO2 (0x6064, 32 bits).
pub const POSITION_ACTUAL_ENTRY: MappingEntry = MappingEntry::new(od::POSITION_ACTUAL.var(), 32);
/// The controlword entry of the drive RPDO1 (0x6040, 16 bits).
pub const CONTROLWORD_ENTRY: MappingEntry = MappingEntry::new(od::CONTROLWORD.var(), 16);
/// The target velocity entry of the cart drive RPDO1 (0x60FF, 32 bits).
pub const TARGET_VELOCITY_ENTRY: MappingEntry = MappingEntry::new(od::TARGET_VELOCITY.var(), 32);
/// The target voltage entry of the rotary drive RPDO1 (0x2010, 32 bits).
pub const TARGET_VOLTAGE_ENTRY: MappingEntry = MappingEntry::new(od::TARGET_VOLTAGE.var(), 32);
/// The position value entry of an encoder TPDO1 (0x6004, 32 bits).
pub const POSITION_VALUE_ENTRY: MappingEntry = MappingEntry::new(od::POSITION_VALUE.var(), 32);

/// The node IDs of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct Nodes {
    /// The CiA 402 drive (default 1).
    pub drive: NodeId,
    /// The cart encoder (CiA 406 linear; the arm encoder on the rotary plant; default 2).
    pub cart_encoder: NodeId,
    /// The pendulum encoder (CiA 406 rotary; default 3).
    pub pendulum_encoder: NodeId,
    /// The controller: NMT master, SYNC producer, heartbeat producer (default 127).
    pub master: NodeId,
}

impl Default for Nodes {
    fn default() -> Self {
        Nodes {
            drive: node(1),
            cart_encoder: node(2),
            pendulum_encoder: node(3),
            master: node(127),
        }
    }
}

/// SYNC production.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct SyncSettings {
    /// The SYNC COB-ID (0x1005, default 0x080).
    pub cob_id: CobId,
    /// The communication cycle period (0x1006) in µs: the control sample time (default 10 ms).
    pub period_us: u32,
    /// The synchronous counter overflow value (0x1019): 0 = SYNC without counter, 2..=240 =
    /// counter 1..=overflow (default 240).
    pub counter_overflow: u8,
}

impl Default for SyncSettings {
    fn default() -> Self {
        SyncSettings {
            cob_id: CobId::SYNC,
            period_us: 10_000,
            counter_overflow: 240,
        }
    }
}

/// Heartbeat production and consumption.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct HeartbeatSettings {
    /// Producer heartbeat time of every node (0x1017) in ms (default 100).
    pub period_ms: u16,
    /// Consumer heartbeat time (0x1016) in ms: a heartbeat older than this is lost
    /// (default 350: three missed beats and some margin).
    pub timeout_ms: u16,
    /// Where on its period every node of the rig produces its heartbeats, ms on the node's
    /// clock: the beats fall on `phase_ms + j·period`
    /// ([`crate::heartbeat::next_on_grid`]). `None` (the default): one period after the
    /// producer starts. Rigs sharing a bus spread their beats over the period with it
    /// (CiA 301 lets a producer's first heartbeat come any time after its boot-up).
    #[cfg_attr(feature = "serde", serde(skip_serializing_if = "Option::is_none"))]
    pub phase_ms: Option<u16>,
}

impl Default for HeartbeatSettings {
    fn default() -> Self {
        HeartbeatSettings {
            period_ms: 100,
            timeout_ms: 350,
            phase_ms: None,
        }
    }
}

/// One PDO of the catalogue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct PdoSettings {
    /// The COB-ID; `None` (left out) = the predefined connection set for the node.
    #[cfg_attr(
        feature = "serde",
        serde(default, skip_serializing_if = "Option::is_none")
    )]
    pub cob_id: Option<CobId>,
    /// The mapped objects, as entries `index << 16 | sub << 8 | bits`.
    pub mapping: PdoMapping,
    /// The transmission type (0x1800.. / 0x1400.. sub 2): 1 = every SYNC, 255 = on event.
    #[cfg_attr(feature = "serde", serde(default = "default_transmission_type"))]
    pub transmission_type: u8,
    /// The event timer (sub 5) in ms: a TPDO's send period, an RPDO's deadline (0 = off).
    #[cfg_attr(feature = "serde", serde(default))]
    pub event_timer_ms: u16,
}

#[cfg(feature = "serde")]
fn default_transmission_type() -> u8 {
    1
}

impl PdoSettings {
    const fn sync(mapping: PdoMapping) -> PdoSettings {
        PdoSettings {
            cob_id: None,
            mapping,
            transmission_type: 1,
            event_timer_ms: 0,
        }
    }
}

/// How an encoder's counts relate to SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(rename_all = "snake_case", deny_unknown_fields)
)]
pub enum EncoderScaling {
    /// A linear encoder: metres per count.
    Linear {
        /// The length of one count (m) (default cart encoder: 10 µm).
        metres_per_count: f64,
    },
    /// A rotary encoder: counts per revolution.
    Rotary {
        /// Counts per revolution (default pendulum encoder: 4096).
        counts_per_revolution: u32,
    },
}

impl EncoderScaling {
    /// The SI value of one count: metres, or radians.
    pub fn si_per_count(self) -> f64 {
        match self {
            EncoderScaling::Linear { metres_per_count } => metres_per_count,
            EncoderScaling::Rotary {
                counts_per_revolution,
            } => TAU / f64::from(counts_per_revolution.max(1)),
        }
    }

    /// Convert counts to SI units (m or rad).
    pub fn to_si(self, counts: i64) -> f64 {
        counts as f64 * self.si_per_count()
    }

    /// Quantise an SI value to the count grid by floor, saturating at the i64 range (NaN
    /// gives 0).
    pub fn floor_counts(self, si: f64) -> i64 {
        // `as` from f64 saturates and maps NaN to 0: exactly what a bounded counter needs.
        libm_floor(si / self.si_per_count()) as i64
    }
}

/// `floor` for `no_std` builds, where `f64::floor` is not available; exact up to 2^53.
fn libm_floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if !x.is_finite() || x.abs() >= 9.007_199_254_740_992e15 {
        x
    } else if t > x {
        t - 1.0
    } else {
        t
    }
}

/// Wire units of the drive objects.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct Scaling {
    /// SI position (m or rad) per unit of 0x6064 (default 1e-6: µm).
    pub drive_position_per_unit: f64,
    /// SI velocity (m/s or rad/s) per unit of 0x606C and 0x60FF (default 1e-6: µm/s).
    pub drive_velocity_per_unit: f64,
    /// SI target per unit of the RPDO1 target object: m/s per µm/s (1e-6, default) for 0x60FF,
    /// V per mV (1e-3) for 0x2010.
    pub drive_target_per_unit: f64,
    /// The cart (or arm) encoder.
    pub cart_encoder: EncoderScaling,
    /// The pendulum encoder.
    pub pendulum_encoder: EncoderScaling,
}

impl Default for Scaling {
    fn default() -> Self {
        Scaling {
            drive_position_per_unit: 1e-6,
            drive_velocity_per_unit: 1e-6,
            drive_target_per_unit: 1e-6,
            cart_encoder: EncoderScaling::Linear {
                metres_per_count: 10e-6,
            },
            pendulum_encoder: EncoderScaling::Rotary {
                counts_per_revolution: 4096,
            },
        }
    }
}

/// How far each rig block moves the slaves' node IDs (see [`Catalogue::rig_block`]).
pub const RIG_BLOCK_STRIDE: u8 = 3;

/// The whole message catalogue: nodes, COB-IDs, PDO mappings, timing and scaling.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct Catalogue {
    /// Node IDs.
    pub nodes: Nodes,
    /// SYNC.
    pub sync: SyncSettings,
    /// Heartbeats.
    pub heartbeat: HeartbeatSettings,
    /// Drive TPDO1: statusword and velocity actual.
    pub drive_tpdo1: PdoSettings,
    /// Drive TPDO2: position actual.
    pub drive_tpdo2: PdoSettings,
    /// Drive RPDO1: controlword and the target (velocity or voltage).
    pub drive_rpdo1: PdoSettings,
    /// Cart encoder TPDO1: position value.
    pub cart_encoder_tpdo1: PdoSettings,
    /// Pendulum encoder TPDO1: position value.
    pub pendulum_encoder_tpdo1: PdoSettings,
    /// Wire units.
    pub scaling: Scaling,
}

impl Default for Catalogue {
    fn default() -> Self {
        Catalogue::cart()
    }
}

/// A typed message, as [`Catalogue::classify`] returns it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// NMT node control.
    Nmt(NmtRepr),
    /// SYNC.
    Sync(SyncRepr),
    /// An emergency from `node`.
    Emcy {
        /// The producer.
        node: NodeId,
        /// The emergency.
        emcy: EmcyRepr,
    },
    /// A heartbeat or boot-up message.
    Heartbeat(HeartbeatRepr),
    /// An SDO request to server `node`.
    SdoRequest {
        /// The server addressed.
        node: NodeId,
        /// The request.
        request: SdoRequest,
    },
    /// An SDO response from server `node`.
    SdoResponse {
        /// The responding server.
        node: NodeId,
        /// The response.
        response: SdoResponse,
    },
    /// Drive TPDO1.
    DriveStatus {
        /// 0x6041.
        statusword: Statusword,
        /// 0x606C in velocity units.
        velocity_actual: i32,
    },
    /// Drive TPDO2.
    DrivePosition {
        /// 0x6064 in position units.
        position_actual: i32,
    },
    /// Cart encoder TPDO1: 0x6004 in counts.
    CartEncoder {
        /// The position value.
        position: i32,
    },
    /// Pendulum encoder TPDO1: 0x6004 in counts.
    PendulumEncoder {
        /// The position value.
        position: i32,
    },
    /// Drive RPDO1.
    DriveCommand {
        /// 0x6040.
        controlword: Controlword,
        /// The RPDO1 target object (0x60FF or 0x2010) in its units.
        target: i32,
    },
    /// A frame the catalogue does not describe.
    Unknown {
        /// Its identifier.
        id: Id,
    },
    /// A frame on a catalogue COB-ID that does not decode.
    Malformed {
        /// Its COB-ID.
        id: CobId,
        /// Why.
        error: Error,
    },
}

/// Why a catalogue is unusable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CatalogueError {
    /// A PDO lacks an object its message needs.
    MissingObject {
        /// The PDO, by its field name (e.g. `drive_tpdo1`).
        pdo: &'static str,
        /// The object.
        object: ObjectAddr,
    },
    /// The drive RPDO1 must map the controlword and exactly one target object.
    TargetObjects {
        /// The number of non-controlword entries found.
        count: u8,
    },
    /// Two messages share a COB-ID.
    DuplicateCobId {
        /// The COB-ID.
        cob_id: CobId,
        /// The first message's field name.
        first: &'static str,
        /// The second message's field name.
        second: &'static str,
    },
    /// Two roles share a node ID.
    DuplicateNodeId(NodeId),
    /// A SYNC counter overflow of 1 or above 240.
    SyncCounterOverflow(u8),
    /// A zero sample period.
    ZeroSyncPeriod,
    /// A non-positive or non-finite scale factor.
    Scale(&'static str),
    /// Rig block `block` would take a node ID outside 1..=127 or a SYNC COB-ID below 0x001.
    RigBlock {
        /// The block asked for.
        block: u8,
        /// The role whose node ID (or the SYNC, whose COB-ID) leaves its range.
        role: &'static str,
    },
}

impl fmt::Display for CatalogueError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            CatalogueError::MissingObject { pdo, object } => {
                write!(f, "catalogue.{pdo}.mapping lacks object {object}")
            }
            CatalogueError::TargetObjects { count } => write!(
                f,
                "catalogue.drive_rpdo1.mapping: expected the controlword and one target object, found {count} target objects"
            ),
            CatalogueError::DuplicateCobId {
                cob_id,
                first,
                second,
            } => write!(
                f,
                "catalogue: COB-ID {cob_id} used by both {first} and {second}"
            ),
            CatalogueError::DuplicateNodeId(n) => {
                write!(f, "catalogue.nodes: node ID {n} used twice")
            }
            CatalogueError::SyncCounterOverflow(v) => write!(
                f,
                "catalogue.sync.counter_overflow = {v}: expected 0 (no counter) or 2..=240"
            ),
            CatalogueError::ZeroSyncPeriod => {
                f.write_str("catalogue.sync.period_us = 0: the SYNC period must be > 0 µs")
            }
            CatalogueError::Scale(name) => {
                write!(f, "catalogue.scaling.{name}: must be finite and > 0")
            }
            CatalogueError::RigBlock { block, role } => write!(
                f,
                "rig block {block}: the {role} leaves its range (node IDs 1..=127, SYNC COB-ID \
                 from 0x001): expected fewer rigs on the bus"
            ),
        }
    }
}

impl core::error::Error for CatalogueError {}

impl Catalogue {
    /// The cart plant of document 000: velocity command 0x60FF in µm/s.
    pub const fn cart() -> Catalogue {
        Catalogue {
            nodes: Nodes {
                drive: node(1),
                cart_encoder: node(2),
                pendulum_encoder: node(3),
                master: node(127),
            },
            sync: SyncSettings {
                cob_id: CobId::SYNC,
                period_us: 10_000,
                counter_overflow: 240,
            },
            heartbeat: HeartbeatSettings {
                period_ms: 100,
                timeout_ms: 350,
                phase_ms: None,
            },
            drive_tpdo1: PdoSettings::sync(mapping(&[STATUSWORD_ENTRY, VELOCITY_ACTUAL_ENTRY])),
            drive_tpdo2: PdoSettings::sync(mapping(&[POSITION_ACTUAL_ENTRY])),
            drive_rpdo1: PdoSettings {
                cob_id: None,
                mapping: mapping(&[CONTROLWORD_ENTRY, TARGET_VELOCITY_ENTRY]),
                transmission_type: 255,
                event_timer_ms: 30,
            },
            cart_encoder_tpdo1: PdoSettings::sync(mapping(&[POSITION_VALUE_ENTRY])),
            pendulum_encoder_tpdo1: PdoSettings::sync(mapping(&[POSITION_VALUE_ENTRY])),
            scaling: Scaling {
                drive_position_per_unit: 1e-6,
                drive_velocity_per_unit: 1e-6,
                drive_target_per_unit: 1e-6,
                cart_encoder: EncoderScaling::Linear {
                    metres_per_count: 10e-6,
                },
                pendulum_encoder: EncoderScaling::Rotary {
                    counts_per_revolution: 4096,
                },
            },
        }
    }

    /// The rotary plant of document 001: voltage command 0x2010 in mV (vendor voltage mode),
    /// arm and pendulum encoders both rotary at 4096 counts/rev, drive position in µrad.
    pub const fn rotary() -> Catalogue {
        let mut c = Catalogue::cart();
        c.drive_rpdo1.mapping = mapping(&[CONTROLWORD_ENTRY, TARGET_VOLTAGE_ENTRY]);
        c.scaling.drive_target_per_unit = 1e-3;
        c.scaling.cart_encoder = EncoderScaling::Rotary {
            counts_per_revolution: 4096,
        };
        c
    }

    /// The catalogue of rig block `block` when several rigs share one bus; block 0 is this
    /// catalogue itself.
    ///
    /// Block `k` moves the three slaves' node IDs up by [`RIG_BLOCK_STRIDE`]`·k` (the PDOs of
    /// the predefined connection set follow them, and a PDO with its own COB-ID moves by as
    /// much), the master's node ID down by `k` and the SYNC COB-ID down by `k`. On the wire
    /// this orders the rigs on purpose: every rig's SYNC (0x080, 0x07F, ...) beats every
    /// other message, so all loops sample at once; in each PDO band (TPDO1 0x18x, RPDO1 0x20x,
    /// TPDO2 0x28x) a lower block wins, so the encoders of every rig go before any command and
    /// the commands before the drives' position TPDOs. SYNC COB-IDs below 0x080 lie outside
    /// CiA 301's predefined connection set, which assigns none there. With the default node
    /// IDs (1, 2, 3 and 127) 31 blocks fit (slaves up to 93, masters down to 97).
    ///
    /// # Errors
    /// [`CatalogueError::RigBlock`] when a node ID or the SYNC COB-ID leaves its range; the
    /// caller validates the result (duplicates with other blocks included).
    pub fn rig_block(&self, block: u8) -> Result<Catalogue, CatalogueError> {
        let up = u16::from(block) * u16::from(RIG_BLOCK_STRIDE);
        let down = u16::from(block);
        let moved = |node: NodeId, role, upwards: bool| {
            let raw = u16::from(node.get());
            let raw = if upwards {
                Some(raw + up)
            } else {
                raw.checked_sub(down)
            };
            raw.and_then(|raw| u8::try_from(raw).ok())
                .and_then(NodeId::new)
                .ok_or(CatalogueError::RigBlock { block, role })
        };
        let mut c = *self;
        c.nodes.drive = moved(self.nodes.drive, "drive", true)?;
        c.nodes.cart_encoder = moved(self.nodes.cart_encoder, "cart encoder", true)?;
        c.nodes.pendulum_encoder = moved(self.nodes.pendulum_encoder, "pendulum encoder", true)?;
        c.nodes.master = moved(self.nodes.master, "master", false)?;
        c.sync.cob_id = self
            .sync
            .cob_id
            .raw()
            .checked_sub(down)
            .filter(|&raw| raw > 0)
            .and_then(CobId::new)
            .ok_or(CatalogueError::RigBlock {
                block,
                role: "SYNC",
            })?;
        for pdo in [
            &mut c.drive_tpdo1,
            &mut c.drive_tpdo2,
            &mut c.drive_rpdo1,
            &mut c.cart_encoder_tpdo1,
            &mut c.pendulum_encoder_tpdo1,
        ] {
            if let Some(cob) = pdo.cob_id {
                pdo.cob_id = Some(
                    CobId::new(cob.raw() + up)
                        .ok_or(CatalogueError::RigBlock { block, role: "PDO" })?,
                );
            }
        }
        Ok(c)
    }

    /// Every COB-ID this catalogue's rig sends on: NMT, SYNC, the PDOs, and each node's EMCY,
    /// SDO pair and heartbeat; for checking that rigs sharing a bus stay apart.
    pub fn cob_ids_in_use(&self) -> impl Iterator<Item = CobId> + '_ {
        let n = self.nodes;
        let per_node = [n.drive, n.cart_encoder, n.pendulum_encoder, n.master]
            .into_iter()
            .flat_map(|node| {
                [
                    CobId::emcy(node),
                    CobId::sdo_tx(node),
                    CobId::sdo_rx(node),
                    CobId::heartbeat(node),
                ]
            });
        self.fixed_cob_ids()
            .into_iter()
            .map(|(cob, _)| cob)
            .filter(|&cob| cob != CobId::NMT)
            .chain(per_node)
    }

    /// The COB-ID of the drive TPDO1.
    pub fn drive_tpdo1_cob_id(&self) -> CobId {
        pdo_cob(&self.drive_tpdo1, CobId::tpdo(1, self.nodes.drive))
    }

    /// The COB-ID of the drive TPDO2.
    pub fn drive_tpdo2_cob_id(&self) -> CobId {
        pdo_cob(&self.drive_tpdo2, CobId::tpdo(2, self.nodes.drive))
    }

    /// The COB-ID of the drive RPDO1.
    pub fn drive_rpdo1_cob_id(&self) -> CobId {
        pdo_cob(&self.drive_rpdo1, CobId::rpdo(1, self.nodes.drive))
    }

    /// The COB-ID of the cart encoder TPDO1.
    pub fn cart_encoder_tpdo1_cob_id(&self) -> CobId {
        pdo_cob(
            &self.cart_encoder_tpdo1,
            CobId::tpdo(1, self.nodes.cart_encoder),
        )
    }

    /// The COB-ID of the pendulum encoder TPDO1.
    pub fn pendulum_encoder_tpdo1_cob_id(&self) -> CobId {
        pdo_cob(
            &self.pendulum_encoder_tpdo1,
            CobId::tpdo(1, self.nodes.pendulum_encoder),
        )
    }

    /// The object the drive RPDO1 carries besides the controlword (0x60FF or 0x2010).
    pub fn drive_target_object(&self) -> Option<ObjectAddr> {
        self.drive_rpdo1
            .mapping
            .entries()
            .iter()
            .map(|e| e.addr())
            .find(|&a| a != od::CONTROLWORD.var())
    }

    /// Check that the catalogue can be used: the PDOs map the objects their messages need,
    /// COB-IDs and node IDs are distinct, timing and scaling are sane.
    ///
    /// # Errors
    /// The first problem found, naming the offending field.
    pub fn validate(&self) -> Result<(), CatalogueError> {
        let needs: [(&'static str, &PdoSettings, &[ObjectAddr]); 5] = [
            (
                "drive_tpdo1",
                &self.drive_tpdo1,
                &[od::STATUSWORD.var(), od::VELOCITY_ACTUAL.var()],
            ),
            (
                "drive_tpdo2",
                &self.drive_tpdo2,
                &[od::POSITION_ACTUAL.var()],
            ),
            ("drive_rpdo1", &self.drive_rpdo1, &[od::CONTROLWORD.var()]),
            (
                "cart_encoder_tpdo1",
                &self.cart_encoder_tpdo1,
                &[od::POSITION_VALUE.var()],
            ),
            (
                "pendulum_encoder_tpdo1",
                &self.pendulum_encoder_tpdo1,
                &[od::POSITION_VALUE.var()],
            ),
        ];
        for (pdo, settings, objects) in needs {
            for &object in objects {
                if settings.mapping.position(object).is_none() {
                    return Err(CatalogueError::MissingObject { pdo, object });
                }
            }
        }
        let targets = self
            .drive_rpdo1
            .mapping
            .entries()
            .iter()
            .filter(|e| e.addr() != od::CONTROLWORD.var())
            .count();
        if targets != 1 {
            return Err(CatalogueError::TargetObjects {
                count: targets as u8,
            });
        }
        let n = self.nodes;
        let ids = [n.drive, n.cart_encoder, n.pendulum_encoder, n.master];
        for (i, a) in ids.iter().enumerate() {
            if ids[i + 1..].contains(a) {
                return Err(CatalogueError::DuplicateNodeId(*a));
            }
        }
        let cobs = self.fixed_cob_ids();
        for (i, (a, first)) in cobs.iter().enumerate() {
            if let Some((_, second)) = cobs[i + 1..].iter().find(|(b, _)| b == a) {
                return Err(CatalogueError::DuplicateCobId {
                    cob_id: *a,
                    first,
                    second,
                });
            }
        }
        match self.sync.counter_overflow {
            0 | 2..=240 => {}
            v => return Err(CatalogueError::SyncCounterOverflow(v)),
        }
        if self.sync.period_us == 0 {
            return Err(CatalogueError::ZeroSyncPeriod);
        }
        let s = self.scaling;
        let scales = [
            ("drive_position_per_unit", s.drive_position_per_unit),
            ("drive_velocity_per_unit", s.drive_velocity_per_unit),
            ("drive_target_per_unit", s.drive_target_per_unit),
            ("cart_encoder", s.cart_encoder.si_per_count()),
            ("pendulum_encoder", s.pendulum_encoder.si_per_count()),
        ];
        for (name, v) in scales {
            if !(v.is_finite() && v > 0.0) {
                return Err(CatalogueError::Scale(name));
            }
        }
        if let EncoderScaling::Rotary {
            counts_per_revolution: 0,
        } = s.pendulum_encoder
        {
            return Err(CatalogueError::Scale("pendulum_encoder"));
        }
        if let EncoderScaling::Rotary {
            counts_per_revolution: 0,
        } = s.cart_encoder
        {
            return Err(CatalogueError::Scale("cart_encoder"));
        }
        Ok(())
    }

    /// Every COB-ID the catalogue's PDOs, SYNC and the NMT use, with the field names.
    fn fixed_cob_ids(&self) -> [(CobId, &'static str); 7] {
        [
            (CobId::NMT, "nmt"),
            (self.sync.cob_id, "sync"),
            (self.drive_tpdo1_cob_id(), "drive_tpdo1"),
            (self.drive_tpdo2_cob_id(), "drive_tpdo2"),
            (self.drive_rpdo1_cob_id(), "drive_rpdo1"),
            (self.cart_encoder_tpdo1_cob_id(), "cart_encoder_tpdo1"),
            (
                self.pendulum_encoder_tpdo1_cob_id(),
                "pendulum_encoder_tpdo1",
            ),
        ]
    }

    /// Classify any received frame. Never fails: a frame the catalogue does not describe is
    /// [`Message::Unknown`], one on a known COB-ID that does not decode is
    /// [`Message::Malformed`].
    pub fn classify<F: Frame>(&self, frame: &F) -> Message {
        let id = frame.id();
        let Ok(cob) = frame::frame_cob_id(frame) else {
            return Message::Unknown { id };
        };
        let malformed = |error| Message::Malformed { id: cob, error };
        let data = if frame.is_remote_frame() {
            return if self.describes(cob) {
                malformed(Error::RemoteFrame)
            } else {
                Message::Unknown { id }
            };
        } else {
            frame.data()
        };
        let result = if cob == CobId::NMT {
            NmtRepr::from_bytes(data).map(Message::Nmt)
        } else if cob == self.sync.cob_id {
            crate::sync::Packet::new_checked(data)
                .and_then(|p| SyncRepr::parse(&p))
                .map(Message::Sync)
        } else if cob == self.drive_tpdo1_cob_id() {
            self.decode_drive_status(data)
        } else if cob == self.drive_tpdo2_cob_id() {
            pdo_i32(&self.drive_tpdo2, data, od::POSITION_ACTUAL.var())
                .map(|position_actual| Message::DrivePosition { position_actual })
        } else if cob == self.drive_rpdo1_cob_id() {
            self.decode_drive_command(data)
        } else if cob == self.cart_encoder_tpdo1_cob_id() {
            pdo_i32(&self.cart_encoder_tpdo1, data, od::POSITION_VALUE.var())
                .map(|position| Message::CartEncoder { position })
        } else if cob == self.pendulum_encoder_tpdo1_cob_id() {
            pdo_i32(&self.pendulum_encoder_tpdo1, data, od::POSITION_VALUE.var())
                .map(|position| Message::PendulumEncoder { position })
        } else {
            match cob.function() {
                (FunctionCode::Emcy, Some(node)) => crate::emcy::Packet::new_checked(data)
                    .and_then(|p| EmcyRepr::parse(&p))
                    .map(|emcy| Message::Emcy { node, emcy }),
                (FunctionCode::Heartbeat, Some(node)) => {
                    crate::heartbeat::Packet::new_checked(data)
                        .and_then(|p| HeartbeatRepr::parse(node, &p))
                        .map(Message::Heartbeat)
                }
                (FunctionCode::SdoRx, Some(node)) => SdoRequest::from_bytes(data)
                    .map(|request| Message::SdoRequest { node, request }),
                (FunctionCode::SdoTx, Some(node)) => SdoResponse::from_bytes(data)
                    .map(|response| Message::SdoResponse { node, response }),
                _ => return Message::Unknown { id },
            }
        };
        result.unwrap_or_else(malformed)
    }

    /// True if `cob` carries a message of the catalogue (or of the predefined connection set
    /// for EMCY, SDO and heartbeat).
    pub fn describes(&self, cob: CobId) -> bool {
        self.fixed_cob_ids().iter().any(|(c, _)| *c == cob)
            || matches!(
                cob.function(),
                (
                    FunctionCode::Emcy
                        | FunctionCode::Heartbeat
                        | FunctionCode::SdoRx
                        | FunctionCode::SdoTx,
                    Some(_)
                )
            )
    }

    fn decode_drive_status(&self, data: &[u8]) -> Result<Message, Error> {
        let m = &self.drive_tpdo1;
        if let Some((statusword, velocity_actual)) = word_and_i32(
            &m.mapping,
            STATUSWORD_ENTRY,
            Some(od::VELOCITY_ACTUAL.var()),
            data,
        ) {
            return Ok(Message::DriveStatus {
                statusword: Statusword(statusword),
                velocity_actual,
            });
        }
        self.drive_status_unpacked(data)
    }

    /// [`Message::DriveStatus`] through the generic mapping.
    fn drive_status_unpacked(&self, data: &[u8]) -> Result<Message, Error> {
        let m = &self.drive_tpdo1;
        let values = m.mapping.unpack(data)?;
        let statusword = lookup(m, &values, od::STATUSWORD.var())?;
        let velocity = lookup(m, &values, od::VELOCITY_ACTUAL.var())?;
        Ok(Message::DriveStatus {
            statusword: Statusword(statusword.0 as u16),
            velocity_actual: velocity.signed_i32(),
        })
    }

    fn decode_drive_command(&self, data: &[u8]) -> Result<Message, Error> {
        let m = &self.drive_rpdo1;
        // The target is the entry after the controlword, whichever object it is.
        if let Some((controlword, target)) = word_and_i32(&m.mapping, CONTROLWORD_ENTRY, None, data)
        {
            return Ok(Message::DriveCommand {
                controlword: Controlword(controlword),
                target,
            });
        }
        self.drive_command_unpacked(data)
    }

    /// [`Message::DriveCommand`] through the generic mapping.
    fn drive_command_unpacked(&self, data: &[u8]) -> Result<Message, Error> {
        let m = &self.drive_rpdo1;
        let values = m.mapping.unpack(data)?;
        let controlword = lookup(m, &values, od::CONTROLWORD.var())?;
        let target_addr = self
            .drive_target_object()
            .ok_or(Error::MissingObject(od::TARGET_VELOCITY.var()))?;
        let target = lookup(m, &values, target_addr)?;
        Ok(Message::DriveCommand {
            controlword: Controlword(controlword.0 as u16),
            target: target.signed_i32(),
        })
    }

    /// Build the frame of a message.
    ///
    /// PDO objects the mapping holds besides the message's own are sent as 0.
    ///
    /// # Errors
    /// [`Error::MissingObject`] if a PDO mapping lacks an object of the message, and
    /// [`Error::UnexpectedCobId`] for [`Message::Unknown`] and [`Message::Malformed`], which
    /// carry no payload.
    pub fn encode<F: Frame>(&self, message: &Message) -> Result<F, Error> {
        match *message {
            Message::Nmt(repr) => Ok(repr.to_frame()),
            Message::Sync(repr) => Ok(repr.to_frame_on(self.sync.cob_id)),
            Message::Emcy { node, emcy } => Ok(emcy.to_frame(node)),
            Message::Heartbeat(repr) => Ok(repr.to_frame()),
            Message::SdoRequest { node, request } => Ok(request.to_frame(node)),
            Message::SdoResponse { node, response } => Ok(response.to_frame(node)),
            Message::DriveStatus {
                statusword,
                velocity_actual,
            } => pdo_frame(
                self.drive_tpdo1_cob_id(),
                &self.drive_tpdo1,
                &[
                    (od::STATUSWORD.var(), u64::from(statusword.0)),
                    (od::VELOCITY_ACTUAL.var(), velocity_actual as i64 as u64),
                ],
            ),
            Message::DrivePosition { position_actual } => pdo_frame(
                self.drive_tpdo2_cob_id(),
                &self.drive_tpdo2,
                &[(od::POSITION_ACTUAL.var(), position_actual as i64 as u64)],
            ),
            Message::CartEncoder { position } => pdo_frame(
                self.cart_encoder_tpdo1_cob_id(),
                &self.cart_encoder_tpdo1,
                &[(od::POSITION_VALUE.var(), position as i64 as u64)],
            ),
            Message::PendulumEncoder { position } => pdo_frame(
                self.pendulum_encoder_tpdo1_cob_id(),
                &self.pendulum_encoder_tpdo1,
                &[(od::POSITION_VALUE.var(), position as i64 as u64)],
            ),
            Message::DriveCommand {
                controlword,
                target,
            } => {
                let target_addr = self
                    .drive_target_object()
                    .ok_or(Error::MissingObject(od::TARGET_VELOCITY.var()))?;
                pdo_frame(
                    self.drive_rpdo1_cob_id(),
                    &self.drive_rpdo1,
                    &[
                        (od::CONTROLWORD.var(), u64::from(controlword.0)),
                        (target_addr, target as i64 as u64),
                    ],
                )
            }
            Message::Unknown { id } => Err(Error::UnexpectedCobId(match id {
                Id::Standard(s) => s.as_raw(),
                Id::Extended(e) => e.standard_id().as_raw(),
            })),
            Message::Malformed { id, .. } => Err(Error::UnexpectedCobId(id.raw())),
        }
    }
}

fn pdo_cob(settings: &PdoSettings, predefined: Option<CobId>) -> CobId {
    settings.cob_id.or(predefined).unwrap_or(CobId::MAX)
}

/// One unpacked PDO value with the bit length of its entry.
struct Raw(u64, u8);

impl Raw {
    fn signed_i32(&self) -> i32 {
        let v = sign_extend(self.0, self.1);
        v.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
    }
}

fn lookup(settings: &PdoSettings, values: &[u64], addr: ObjectAddr) -> Result<Raw, Error> {
    let i = settings
        .mapping
        .position(addr)
        .ok_or(Error::MissingObject(addr))?;
    let bits = settings.mapping.entries()[i].bits();
    values
        .get(i)
        .map(|&v| Raw(v, bits))
        .ok_or(Error::MissingObject(addr))
}

/// The fast path of a PDO of the form `word` (16 bits) then a 32-bit `value` object (`None`:
/// any object other than the word's), as the catalogue's drive PDOs are by default: both
/// little-endian at fixed offsets. `None` for any other mapping or length, which the generic
/// unpacking decides.
#[inline]
fn word_and_i32(
    mapping: &PdoMapping,
    word: MappingEntry,
    value: Option<ObjectAddr>,
    data: &[u8],
) -> Option<(u16, i32)> {
    match (mapping.entries(), data) {
        ([first, second], &[w0, w1, v0, v1, v2, v3])
            if *first == word
                && second.bits() == 32
                && value.map_or(second.addr() != word.addr(), |v| second.addr() == v) =>
        {
            Some((
                u16::from_le_bytes([w0, w1]),
                i32::from_le_bytes([v0, v1, v2, v3]),
            ))
        }
        _ => None,
    }
}

fn pdo_i32(settings: &PdoSettings, data: &[u8], addr: ObjectAddr) -> Result<i32, Error> {
    // The fast path of a PDO of one 32-bit object, as the catalogue's position PDOs are by
    // default.
    if let ([entry], &[b0, b1, b2, b3]) = (settings.mapping.entries(), data) {
        if entry.addr() == addr && entry.bits() == 32 {
            return Ok(i32::from_le_bytes([b0, b1, b2, b3]));
        }
    }
    pdo_i32_unpacked(settings, data, addr)
}

/// A PDO's 32-bit signed object through the generic mapping.
fn pdo_i32_unpacked(settings: &PdoSettings, data: &[u8], addr: ObjectAddr) -> Result<i32, Error> {
    let values = settings.mapping.unpack(data)?;
    Ok(lookup(settings, &values, addr)?.signed_i32())
}

fn pdo_frame<F: Frame>(
    cob: CobId,
    settings: &PdoSettings,
    objects: &[(ObjectAddr, u64)],
) -> Result<F, Error> {
    for (addr, _) in objects {
        if settings.mapping.position(*addr).is_none() {
            return Err(Error::MissingObject(*addr));
        }
    }
    let mut values = [0u64; crate::pdo::MAX_ENTRIES];
    for (slot, entry) in values.iter_mut().zip(settings.mapping.entries()) {
        if let Some((_, v)) = objects.iter().find(|(a, _)| *a == entry.addr()) {
            *slot = *v;
        }
    }
    let mut out = [0; 8];
    let len = settings
        .mapping
        .pack(&values[..settings.mapping.len()], &mut out)?;
    Ok(frame::classic(cob, &out[..len]))
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::cia402::State;
    use crate::frame::TestFrame;
    use crate::heartbeat::NmtState;
    use crate::nmt::NmtCommand;
    use proptest::prelude::*;

    fn frame(id: u16, data: &[u8]) -> TestFrame {
        frame::classic(CobId::new(id).unwrap(), data)
    }

    /// The fast paths of the default layouts give exactly what the generic unpacking gives,
    /// for every PDO message of the catalogue, on the default mappings and on others, for
    /// every length and many payloads.
    #[test]
    fn pdo_fast_paths_agree_with_the_generic_mapping() {
        let velocity = MappingEntry::new(od::VELOCITY_ACTUAL.var(), 32);
        let word_then_byte = MappingEntry::new(od::VELOCITY_ACTUAL.var(), 8);
        let mut catalogues = vec![Catalogue::cart(), Catalogue::rotary()];
        let mut swapped = Catalogue::cart();
        swapped.drive_tpdo1.mapping = mapping(&[velocity, STATUSWORD_ENTRY]);
        swapped.drive_tpdo2.mapping = mapping(&[MappingEntry::new(od::POSITION_ACTUAL.var(), 16)]);
        swapped.drive_rpdo1.mapping = mapping(&[TARGET_VELOCITY_ENTRY, CONTROLWORD_ENTRY]);
        swapped.cart_encoder_tpdo1.mapping = mapping(&[POSITION_VALUE_ENTRY, STATUSWORD_ENTRY]);
        catalogues.push(swapped);
        let mut other_objects = Catalogue::cart();
        other_objects.drive_tpdo1.mapping = mapping(&[
            STATUSWORD_ENTRY,
            MappingEntry::new(od::POSITION_ACTUAL.var(), 32),
        ]);
        other_objects.drive_rpdo1.mapping = mapping(&[
            CONTROLWORD_ENTRY,
            MappingEntry::new(od::CONTROLWORD.var(), 32),
        ]);
        other_objects.pendulum_encoder_tpdo1.mapping = mapping(&[POSITION_ACTUAL_ENTRY]);
        catalogues.push(other_objects);
        let mut narrow = Catalogue::cart();
        narrow.drive_tpdo1.mapping = mapping(&[STATUSWORD_ENTRY, word_then_byte]);
        narrow.drive_rpdo1.mapping = mapping(&[CONTROLWORD_ENTRY]);
        catalogues.push(narrow);
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut payloads: Vec<Vec<u8>> = Vec::new();
        for len in 0..=8 {
            for fill in [0x00, 0xFF, 0x80, 0x7F] {
                payloads.push(vec![fill; len]);
            }
            for _ in 0..50 {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                payloads.push(seed.to_le_bytes()[..len].to_vec());
            }
        }
        let mut fast = 0;
        for c in &catalogues {
            for data in &payloads {
                assert_eq!(
                    c.decode_drive_status(data),
                    c.drive_status_unpacked(data),
                    "drive status {data:02X?}"
                );
                assert_eq!(
                    c.decode_drive_command(data),
                    c.drive_command_unpacked(data),
                    "drive command {data:02X?}"
                );
                for (settings, addr) in [
                    (&c.drive_tpdo2, od::POSITION_ACTUAL.var()),
                    (&c.cart_encoder_tpdo1, od::POSITION_VALUE.var()),
                    (&c.pendulum_encoder_tpdo1, od::POSITION_VALUE.var()),
                ] {
                    assert_eq!(
                        pdo_i32(settings, data, addr),
                        pdo_i32_unpacked(settings, data, addr),
                        "{addr} {data:02X?}"
                    );
                }
                fast += usize::from(
                    word_and_i32(
                        &c.drive_tpdo1.mapping,
                        STATUSWORD_ENTRY,
                        Some(velocity.addr()),
                        data,
                    )
                    .is_some(),
                );
            }
        }
        // The default layouts did take the fast path (cart and rotary, 6-byte payloads).
        assert_eq!(fast, 2 * 54);
    }

    #[test]
    fn default_cob_ids() {
        let c = Catalogue::default();
        c.validate().unwrap();
        assert_eq!(c.drive_tpdo1_cob_id().raw(), 0x181);
        assert_eq!(c.drive_tpdo2_cob_id().raw(), 0x281);
        assert_eq!(c.cart_encoder_tpdo1_cob_id().raw(), 0x182);
        assert_eq!(c.pendulum_encoder_tpdo1_cob_id().raw(), 0x183);
        assert_eq!(c.drive_rpdo1_cob_id().raw(), 0x201);
        assert_eq!(c.drive_target_object(), Some(od::TARGET_VELOCITY.var()));
        assert_eq!(c.drive_tpdo1.mapping.byte_len(), 6);
        assert_eq!(c.drive_rpdo1.mapping.byte_len(), 6);
        assert_eq!(c.drive_rpdo1.event_timer_ms, 30, "3 sample periods");
        let r = Catalogue::rotary();
        r.validate().unwrap();
        assert_eq!(r.drive_target_object(), Some(od::TARGET_VOLTAGE.var()));
    }

    #[test]
    fn cob_ids_follow_node_ids() {
        let mut c = Catalogue::default();
        c.nodes.drive = node(5);
        assert_eq!(c.drive_tpdo1_cob_id().raw(), 0x185);
        assert_eq!(c.drive_rpdo1_cob_id().raw(), 0x205);
        c.drive_tpdo2.cob_id = CobId::new(0x1A0);
        assert_eq!(c.drive_tpdo2_cob_id().raw(), 0x1A0);
    }

    #[test]
    fn classify_fixtures() {
        let c = Catalogue::default();
        // Operation enabled + remote + target reached, −1000 µm/s.
        assert_eq!(
            c.classify(&frame(0x181, &[0x37, 0x06, 0x18, 0xFC, 0xFF, 0xFF])),
            Message::DriveStatus {
                statusword: Statusword(0x0637),
                velocity_actual: -1000
            }
        );
        assert_eq!(
            c.classify(&frame(0x281, &[0x40, 0x42, 0x0F, 0x00])),
            Message::DrivePosition {
                position_actual: 1_000_000
            }
        );
        assert_eq!(
            c.classify(&frame(0x182, &[0xFF, 0xFF, 0xFF, 0xFF])),
            Message::CartEncoder { position: -1 }
        );
        assert_eq!(
            c.classify(&frame(0x183, &[0x00, 0x08, 0x00, 0x00])),
            Message::PendulumEncoder { position: 2048 }
        );
        assert_eq!(
            c.classify(&frame(0x201, &[0x0F, 0x00, 0xA0, 0x86, 0x01, 0x00])),
            Message::DriveCommand {
                controlword: Controlword::enable_operation(),
                target: 100_000
            }
        );
        assert_eq!(
            c.classify(&frame(0x000, &[0x01, 0x00])),
            Message::Nmt(NmtRepr {
                command: NmtCommand::Start,
                target: None
            })
        );
        assert_eq!(
            c.classify(&frame(0x080, &[7])),
            Message::Sync(SyncRepr { counter: Some(7) })
        );
        assert_eq!(
            c.classify(&frame(0x77F, &[0x05])),
            Message::Heartbeat(HeartbeatRepr {
                node: node(127),
                state: NmtState::Operational
            })
        );
        assert!(matches!(
            c.classify(&frame(0x081, &[0x30, 0x81, 0x11, 0, 0, 0, 0, 0])),
            Message::Emcy {
                emcy: EmcyRepr {
                    code: crate::emcy::ErrorCode::HEARTBEAT,
                    ..
                },
                ..
            }
        ));
        assert!(matches!(
            c.classify(&frame(0x601, &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0])),
            Message::SdoRequest {
                request: SdoRequest::Upload { .. },
                ..
            }
        ));
        assert!(matches!(
            c.classify(&frame(0x581, &[0x60, 0x40, 0x60, 0, 0, 0, 0, 0])),
            Message::SdoResponse {
                response: SdoResponse::DownloadAck { .. },
                ..
            }
        ));
        assert_eq!(
            Statusword(0x0637).state(),
            Some(State::OperationEnabled),
            "fixture sanity"
        );
    }

    #[test]
    fn classify_never_fails() {
        let c = Catalogue::default();
        let unknown = frame(0x184, &[1, 2, 3, 4]);
        assert!(matches!(c.classify(&unknown), Message::Unknown { .. }));
        assert!(matches!(
            c.classify(&frame(0x100, &[])),
            Message::Unknown { .. }
        ));
        let ext = TestFrame::extended(0x181, &[0; 6]).unwrap();
        assert!(matches!(c.classify(&ext), Message::Unknown { .. }));
        assert_eq!(
            c.classify(&frame(0x181, &[0x37, 0x06])),
            Message::Malformed {
                id: CobId::new(0x181).unwrap(),
                error: Error::WrongLength {
                    expected: 6,
                    actual: 2
                }
            }
        );
        assert_eq!(
            c.classify(&frame(0x080, &[0])),
            Message::Malformed {
                id: CobId::SYNC,
                error: Error::InvalidSyncCounter(0)
            }
        );
        let rtr = TestFrame::new_remote(embedded_can::StandardId::new(0x181).unwrap(), 6).unwrap();
        assert_eq!(
            c.classify(&rtr),
            Message::Malformed {
                id: CobId::new(0x181).unwrap(),
                error: Error::RemoteFrame
            }
        );
    }

    #[test]
    fn encode_matches_classify() {
        let c = Catalogue::default();
        let f: TestFrame = c
            .encode(&Message::DriveCommand {
                controlword: Controlword::enable_operation(),
                target: -250_000,
            })
            .unwrap();
        assert_eq!(frame::frame_cob_id(&f).unwrap().raw(), 0x201);
        assert_eq!(f.data(), &[0x0F, 0x00, 0x70, 0x2F, 0xFC, 0xFF]);
        let r = Catalogue::rotary();
        let f: TestFrame = r
            .encode(&Message::DriveCommand {
                controlword: Controlword::enable_operation(),
                target: 1500,
            })
            .unwrap();
        assert_eq!(
            r.classify(&f),
            Message::DriveCommand {
                controlword: Controlword::enable_operation(),
                target: 1500
            }
        );
        assert!(
            c.encode::<TestFrame>(&Message::Unknown { id: f.id() })
                .is_err()
        );
    }

    #[test]
    fn validation_names_the_problem() {
        let mut c = Catalogue::default();
        c.drive_tpdo1.mapping = PdoMapping::new(&[STATUSWORD_ENTRY]).unwrap();
        assert_eq!(
            c.validate(),
            Err(CatalogueError::MissingObject {
                pdo: "drive_tpdo1",
                object: od::VELOCITY_ACTUAL.var()
            })
        );
        let mut c = Catalogue::default();
        c.nodes.pendulum_encoder = node(2);
        assert_eq!(c.validate(), Err(CatalogueError::DuplicateNodeId(node(2))));
        let mut c = Catalogue::default();
        c.drive_tpdo2.cob_id = CobId::new(0x181);
        assert!(matches!(
            c.validate(),
            Err(CatalogueError::DuplicateCobId {
                first: "drive_tpdo1",
                second: "drive_tpdo2",
                ..
            })
        ));
        let mut c = Catalogue::default();
        c.sync.counter_overflow = 1;
        assert_eq!(c.validate(), Err(CatalogueError::SyncCounterOverflow(1)));
        let mut c = Catalogue::default();
        c.drive_rpdo1.mapping = PdoMapping::new(&[CONTROLWORD_ENTRY]).unwrap();
        assert_eq!(
            c.validate(),
            Err(CatalogueError::TargetObjects { count: 0 })
        );
        let mut c = Catalogue::default();
        c.scaling.drive_velocity_per_unit = 0.0;
        assert_eq!(
            c.validate(),
            Err(CatalogueError::Scale("drive_velocity_per_unit"))
        );
        extern crate std;
        use std::string::ToString;
        assert_eq!(
            CatalogueError::SyncCounterOverflow(1).to_string(),
            "catalogue.sync.counter_overflow = 1: expected 0 (no counter) or 2..=240"
        );
    }

    #[test]
    fn scaling() {
        let s = Scaling::default();
        assert_eq!(s.cart_encoder.to_si(100), 100.0 * 10e-6);
        assert!((s.pendulum_encoder.to_si(1024) - core::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert_eq!(s.cart_encoder.floor_counts(0.000_015), 1);
        assert_eq!(s.cart_encoder.floor_counts(-0.000_005), -1);
        assert_eq!(s.pendulum_encoder.floor_counts(-1e-9), -1);
        assert_eq!(s.pendulum_encoder.floor_counts(f64::NAN), 0);
        assert_eq!(libm_floor(-2.0), -2.0);
        assert_eq!(libm_floor(2.7), 2.0);
        assert_eq!(libm_floor(-2.7), -3.0);
    }

    #[cfg(feature = "serde")]
    #[test]
    fn toml_overrides_any_part() {
        extern crate std;
        #[derive(Debug, serde::Deserialize)]
        struct Config {
            catalogue: Catalogue,
        }
        let text = r#"
            [catalogue.nodes]
            drive = 5

            [catalogue.sync]
            period_us = 5000

            [catalogue.drive_rpdo1]
            mapping = ["0x60400010", 0x20100020]
            event_timer_ms = 15

            [catalogue.scaling]
            drive_target_per_unit = 1e-3
            cart_encoder = { rotary = { counts_per_revolution = 2048 } }
        "#;
        let c = toml::from_str::<Config>(text).unwrap().catalogue;
        c.validate().unwrap();
        assert_eq!(c.nodes.drive.get(), 5);
        assert_eq!(
            c.nodes.cart_encoder.get(),
            2,
            "untouched fields keep defaults"
        );
        assert_eq!(c.drive_tpdo1_cob_id().raw(), 0x185);
        assert_eq!(c.sync.period_us, 5000);
        assert_eq!(c.sync.counter_overflow, 240);
        assert_eq!(c.drive_target_object(), Some(od::TARGET_VOLTAGE.var()));
        assert_eq!(
            c.drive_rpdo1.transmission_type, 1,
            "serde default for a given PDO"
        );
        assert_eq!(
            c.scaling.cart_encoder,
            EncoderScaling::Rotary {
                counts_per_revolution: 2048
            }
        );
        let bad = |text: &str| toml::from_str::<Config>(text).unwrap_err().to_string();
        assert!(bad("[catalogue]\nspeed = 1").contains("unknown field `speed`"));
        assert!(bad("[catalogue.nodes]\ndrive = 0").contains("node ID 0: expected 1..=127"));
        assert!(bad("[catalogue.nodes]\ndrive = 300").contains("300"));
        assert!(
            bad("[catalogue.drive_tpdo1]\nmapping = [0x60410010, 0x606C0020, 0x60640020]")
                .contains("PDO mapping of 80 bits")
        );
        assert!(bad("[catalogue.sync]\ncob_id = 0x800").contains("COB-ID 0x800"));
        assert!(bad("[catalogue.sync]\ncob_id = \"0x8g0\"").contains("hex string"));
        assert!(bad("[catalogue.sync]\ncob_id = -1").contains("hex string"));
        // The default prints and loads back unchanged.
        let printed = toml::to_string(&Catalogue::rotary()).unwrap();
        assert!(
            printed.contains(r#"mapping = ["0x60400010", "0x20100020"]"#),
            "{printed}"
        );
        assert_eq!(
            toml::from_str::<Catalogue>(&printed).unwrap(),
            Catalogue::rotary()
        );
    }

    fn message_strategy() -> impl Strategy<Value = Message> {
        prop_oneof![
            (any::<u16>(), any::<i32>()).prop_map(|(s, v)| Message::DriveStatus {
                statusword: Statusword(s),
                velocity_actual: v
            }),
            any::<i32>().prop_map(|p| Message::DrivePosition { position_actual: p }),
            any::<i32>().prop_map(|p| Message::CartEncoder { position: p }),
            any::<i32>().prop_map(|p| Message::PendulumEncoder { position: p }),
            (any::<u16>(), any::<i32>()).prop_map(|(c, t)| Message::DriveCommand {
                controlword: Controlword(c),
                target: t
            }),
            (1u8..=240).prop_map(|c| Message::Sync(SyncRepr { counter: Some(c) })),
            (1u8..=127, 0u8..=0x7F).prop_map(|(n, s)| Message::Heartbeat(HeartbeatRepr {
                node: node(n),
                state: NmtState::from(s)
            })),
            (1u8..=127, any::<[u8; 8]>()).prop_map(|(n, b)| Message::Emcy {
                node: node(n),
                emcy: EmcyRepr::from_frame(&frame(0x81, &b)).unwrap().1
            }),
        ]
    }

    proptest! {
        #[test]
        fn encode_classify_round_trip(message in message_strategy()) {
            let c = Catalogue::default();
            let f: TestFrame = c.encode(&message).unwrap();
            prop_assert_eq!(c.classify(&f), message);
        }

        #[test]
        fn classify_is_total(id in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let _ = Catalogue::default().classify(&frame(id, &data));
            let _ = Catalogue::rotary().classify(&frame(id, &data));
        }
    }

    #[test]
    fn rig_block_zero_is_the_catalogue_itself() {
        assert_eq!(Catalogue::default().rig_block(0), Ok(Catalogue::default()));
    }

    /// Block 1 of the default catalogue: slaves 4, 5, 6, master 126, SYNC 0x07F; the PDOs of
    /// the predefined connection set follow the nodes, a PDO with its own COB-ID moves by 3.
    #[test]
    fn rig_block_moves_nodes_and_cob_ids() {
        let mut base = Catalogue::default();
        base.drive_tpdo2.cob_id = CobId::new(0x290);
        let c = base.rig_block(1).unwrap();
        let raw = |n: NodeId| n.get();
        assert_eq!(
            (
                raw(c.nodes.drive),
                raw(c.nodes.cart_encoder),
                raw(c.nodes.pendulum_encoder),
                raw(c.nodes.master)
            ),
            (4, 5, 6, 126)
        );
        assert_eq!(c.sync.cob_id.raw(), 0x07F);
        assert_eq!(c.drive_tpdo1_cob_id().raw(), 0x184);
        assert_eq!(c.cart_encoder_tpdo1_cob_id().raw(), 0x185);
        assert_eq!(c.pendulum_encoder_tpdo1_cob_id().raw(), 0x186);
        assert_eq!(c.drive_rpdo1_cob_id().raw(), 0x204);
        assert_eq!(c.drive_tpdo2_cob_id().raw(), 0x293);
        assert_eq!(c.validate(), Ok(()));
    }

    /// 31 blocks of the default catalogue share a bus without a shared COB-ID; the 32nd block's
    /// master (127 − 31 = 96) is its own pendulum encoder (31·3 + 3 = 96); block 128 would put
    /// the drive at 385.
    #[test]
    fn thirty_one_rig_blocks_fit() {
        let base = Catalogue::default();
        let mut seen = std::collections::HashSet::new();
        for block in 0..31 {
            let c = base.rig_block(block).unwrap();
            assert_eq!(c.validate(), Ok(()), "block {block}");
            for cob in c.cob_ids_in_use() {
                assert!(seen.insert(cob), "block {block}: {cob} twice");
            }
        }
        let last = base.rig_block(31).unwrap();
        assert_eq!(
            last.validate(),
            Err(CatalogueError::DuplicateNodeId(NodeId::new(96).unwrap()))
        );
        assert_eq!(
            base.rig_block(128),
            Err(CatalogueError::RigBlock {
                block: 128,
                role: "drive"
            })
        );
    }
}
