//! What the emulator takes from the rig configuration, validated.

use std::time::Duration;

use protocol::catalogue::{EncoderScaling, PdoSettings};
use protocol::cia406::EncoderType;
use protocol::id::{CobId, NodeId};
use protocol::od::POSITION_VALUE;
use protocol::pdo::PdoMapping;
use rig::{Config, ConfigError, EncoderRole, SensorFault};

use crate::counter::Scale;
use crate::faults;

/// Default total measuring range of the rotary encoders (0x6002): 0 stands for the full
/// 32-bit range, so the UNSIGNED32 position value is bit for bit the signed count the
/// catalogue decodes as INTEGER32. A master that wants a single-turn reading writes 0x6002
/// (e.g. 4096) in pre-operational.
pub const ROTARY_TOTAL_RANGE: u32 = 0;

/// One encoder node.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderSetup {
    /// Cart (or arm) or pendulum.
    pub role: EncoderRole,
    /// Its node ID.
    pub node: NodeId,
    /// Its TPDO1 (position value 0x6004): COB-ID, mapping, transmission type, event timer.
    pub tpdo_cob_id: CobId,
    /// TPDO1 mapping.
    pub tpdo_mapping: PdoMapping,
    /// TPDO1 transmission type (1 = every SYNC).
    pub tpdo_transmission_type: u8,
    /// TPDO1 event timer in ms (0 = off).
    pub tpdo_event_timer_ms: u16,
    /// Its measuring scale.
    pub scale: Scale,
    /// How it is mounted: +1 counts up as the coordinate rises, −1 down (`[truth]`).
    pub direction: f64,
    /// Gaussian noise, standard deviation in counts (0 = none).
    pub noise_counts: f64,
    /// The device type (0x1000).
    pub device_type: u32,
}

/// Everything the emulator needs, from [`Config`].
#[derive(Debug, Clone, PartialEq)]
pub struct Setup {
    /// The cart encoder (the arm encoder for the rotary plant).
    pub cart: EncoderSetup,
    /// The pendulum encoder.
    pub pendulum: EncoderSetup,
    /// Heartbeat producer period (0x1017), in ms.
    pub heartbeat_period_ms: u16,
    /// Where on that period the heartbeats fall (the catalogue's `heartbeat.phase_ms`).
    pub heartbeat_phase: Option<Duration>,
    /// How long before the SYNC (or timer) the position is sampled.
    pub sample_latency: Duration,
    /// Seed of the noise generators.
    pub seed: u64,
    /// Scripted sensor faults (times since start-up).
    pub faults: Vec<SensorFault>,
    /// SYNC period, for the log only.
    pub sample_period: Duration,
}

impl Setup {
    /// Derive and check the encoder setup from `[catalogue]` (nodes, TPDO1s, scaling),
    /// `[timing]` (heartbeat), `[encoders]` (noise, latency, faults) and `[truth]` (how the
    /// encoders are mounted).
    ///
    /// # Errors
    /// A value out of range, named by its TOML key.
    pub fn from_config(config: &Config) -> Result<Setup, ConfigError> {
        config.validate()?;
        faults::validate(&config.encoders.faults).map_err(ConfigError)?;
        let catalogue = &config.catalogue;
        let encoders = &config.encoders;
        let scale = |scaling: EncoderScaling| match scaling {
            EncoderScaling::Linear { metres_per_count } => Scale::Linear {
                step_m: metres_per_count,
            },
            EncoderScaling::Rotary {
                counts_per_revolution,
            } => Scale::Rotary {
                counts_per_rev: counts_per_revolution,
                total_range: ROTARY_TOTAL_RANGE,
            },
        };
        let device_type = |scale: Scale| {
            if scale.is_rotary() {
                EncoderType::IncrementalRotary.device_type()
            } else {
                EncoderType::IncrementalLinear.device_type()
            }
        };
        let encoder = |role, node, cob, tpdo: &PdoSettings, scaling, noise_counts| {
            let scale = scale(scaling);
            let direction = match role {
                EncoderRole::Cart => config.truth.cart_encoder_direction,
                EncoderRole::Pendulum => config.truth.pendulum_encoder_direction,
            };
            EncoderSetup {
                role,
                node,
                tpdo_cob_id: cob,
                tpdo_mapping: tpdo.mapping,
                tpdo_transmission_type: tpdo.transmission_type,
                tpdo_event_timer_ms: tpdo.event_timer_ms,
                scale,
                direction: f64::from(direction),
                noise_counts,
                device_type: device_type(scale),
            }
        };
        let setup = Setup {
            cart: encoder(
                EncoderRole::Cart,
                catalogue.nodes.cart_encoder,
                catalogue.cart_encoder_tpdo1_cob_id(),
                &catalogue.cart_encoder_tpdo1,
                catalogue.scaling.cart_encoder,
                encoders.cart_noise_counts,
            ),
            pendulum: encoder(
                EncoderRole::Pendulum,
                catalogue.nodes.pendulum_encoder,
                catalogue.pendulum_encoder_tpdo1_cob_id(),
                &catalogue.pendulum_encoder_tpdo1,
                catalogue.scaling.pendulum_encoder,
                encoders.pendulum_noise_counts,
            ),
            heartbeat_period_ms: config.timing.heartbeat_period_ms,
            heartbeat_phase: catalogue
                .heartbeat
                .phase_ms
                .map(|ms| Duration::from_millis(ms.into())),
            sample_latency: Duration::from_micros(u64::from(encoders.sample_latency_us)),
            seed: encoders.seed,
            faults: encoders.faults.clone(),
            sample_period: Duration::from_secs_f64(config.timing.sample_period_s),
        };
        setup.check()?;
        Ok(setup)
    }

    fn check(&self) -> Result<(), ConfigError> {
        if self.cart.node == self.pendulum.node {
            return Err(ConfigError(format!(
                "catalogue.nodes.pendulum_encoder = {}: must differ from catalogue.nodes.cart_encoder",
                self.pendulum.node
            )));
        }
        if self.sample_latency >= self.sample_period {
            return Err(ConfigError(format!(
                "encoders.sample_latency_us = {}: must be less than one sample period ({} µs)",
                self.sample_latency.as_micros(),
                self.sample_period.as_micros()
            )));
        }
        for e in [&self.cart, &self.pendulum] {
            if e.tpdo_mapping.position(POSITION_VALUE.var()).is_none() {
                return Err(ConfigError(format!(
                    "catalogue.{}_encoder_tpdo1.mapping = {:?}: must map the position value 0x6004",
                    role_key(e.role),
                    e.tpdo_mapping
                )));
            }
            match e.scale {
                Scale::Linear { step_m } if !(step_m.is_finite() && step_m > 0.0) => {
                    return Err(ConfigError(format!(
                        "catalogue.scaling.{}_encoder.metres_per_count = {step_m}: must be > 0",
                        role_key(e.role)
                    )));
                }
                Scale::Rotary {
                    counts_per_rev: 0, ..
                } => {
                    return Err(ConfigError(format!(
                        "catalogue.scaling.{}_encoder.counts_per_revolution = 0: must be > 0",
                        role_key(e.role)
                    )));
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Both encoders.
    pub fn encoders(&self) -> [&EncoderSetup; 2] {
        [&self.cart, &self.pendulum]
    }
}

fn role_key(role: EncoderRole) -> &'static str {
    match role {
        EncoderRole::Cart => "cart",
        EncoderRole::Pendulum => "pendulum",
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn defaults_are_the_catalogue() {
        let setup = Setup::from_config(&Config::default()).unwrap();
        assert_eq!(setup.cart.node.get(), 2);
        assert_eq!(setup.pendulum.node.get(), 3);
        assert_eq!(setup.cart.tpdo_cob_id.raw(), 0x182);
        assert_eq!(setup.pendulum.tpdo_cob_id.raw(), 0x183);
        assert_eq!(setup.cart.scale, Scale::Linear { step_m: 10e-6 });
        assert_eq!(
            setup.pendulum.scale,
            Scale::Rotary {
                counts_per_rev: 4096,
                total_range: 0
            }
        );
        assert_eq!(setup.cart.device_type, 0x0006_0196);
        assert_eq!(setup.pendulum.device_type, 0x0004_0196);
        assert_eq!(setup.heartbeat_period_ms, 100);
    }

    #[test]
    fn rotary_plant_has_a_rotary_arm_encoder() {
        let config =
            Config::from_toml_str("[plant]\nkind = \"rotary\"\n[drive]\nmode = \"voltage\"\n")
                .unwrap();
        let setup = Setup::from_config(&config).unwrap();
        assert!(setup.cart.scale.is_rotary());
        assert_eq!(setup.cart.device_type, 0x0004_0196);
    }

    #[test]
    fn counting_directions_are_the_truths() {
        let setup = Setup::from_config(&Config::default()).unwrap();
        assert_eq!((setup.cart.direction, setup.pendulum.direction), (1.0, 1.0));
        let config = Config::from_toml_str("[truth]\ncart_encoder_direction = -1\n").unwrap();
        let setup = Setup::from_config(&config).unwrap();
        assert_eq!(
            (setup.cart.direction, setup.pendulum.direction),
            (-1.0, 1.0)
        );
        let config = Config::from_toml_str("[truth]\npendulum_encoder_direction = -1\n").unwrap();
        let setup = Setup::from_config(&config).unwrap();
        assert_eq!(
            (setup.cart.direction, setup.pendulum.direction),
            (1.0, -1.0)
        );
    }

    #[test]
    fn bad_values_are_named() {
        let config = Config::from_toml_str("[encoders]\nsample_latency_us = 20000\n").unwrap();
        let err = Setup::from_config(&config).unwrap_err();
        assert!(
            err.0.contains("encoders.sample_latency_us = 20000"),
            "{err}"
        );
        let config = Config::from_toml_str(
            "[[encoders.faults]]\nkind = \"stuck\"\nencoder = \"cart\"\nat_s = -1\nduration_s = 1\n",
        )
        .unwrap();
        let err = Setup::from_config(&config).unwrap_err();
        assert!(err.0.contains("encoders.faults[0].at_s = -1"), "{err}");
    }
}
