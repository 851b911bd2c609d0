//! A node's device description (CiA 306 EDS or DCF) against what the catalogue maps (pure).
//!
//! Before the master touches the bus it checks, for every node that names its description,
//! that every object the catalogue maps into that node's PDOs exists, has the size the catalogue
//! encodes, and may be mapped in that direction. It also learns from the description how many
//! PDOs of each direction the device has, so that commissioning disables exactly those it does
//! not use.

use std::fmt;

use eds::Eds;
use eds::check::{Direction, Expected, ExpectedType, Mismatch};
use protocol::catalogue::{Catalogue, PdoSettings};
use protocol::devices;

/// Which node of the rig a description is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Drive,
    CartEncoder,
    PendulumEncoder,
}

impl Role {
    /// The role's name in messages and the configuration.
    pub fn name(self) -> &'static str {
        match self {
            Role::Drive => "drive",
            Role::CartEncoder => "cart encoder",
            Role::PendulumEncoder => "pendulum encoder",
        }
    }
}

/// The PDOs of `role` in the catalogue, with the way each goes.
fn pdos(catalogue: &Catalogue, role: Role) -> Vec<(&PdoSettings, Direction)> {
    match role {
        Role::Drive => vec![
            (&catalogue.drive_rpdo1, Direction::Rpdo),
            (&catalogue.drive_tpdo1, Direction::Tpdo),
            (&catalogue.drive_tpdo2, Direction::Tpdo),
        ],
        Role::CartEncoder => vec![(&catalogue.cart_encoder_tpdo1, Direction::Tpdo)],
        Role::PendulumEncoder => vec![(&catalogue.pendulum_encoder_tpdo1, Direction::Tpdo)],
    }
}

/// Every entry the catalogue maps into `role`'s PDOs, as the description must offer it.
pub fn expectations(catalogue: &Catalogue, role: Role) -> Vec<Expected> {
    let mut out = Vec::new();
    for (pdo, direction) in pdos(catalogue, role) {
        for entry in pdo.mapping.entries() {
            let addr = entry.addr();
            let name = [
                devices::DRIVE,
                devices::LINEAR_ENCODER,
                devices::ROTARY_ENCODER,
            ]
            .iter()
            .find_map(|table| devices::find(table, addr))
            .map_or("", |d| d.name);
            out.push(
                Expected::new(
                    addr.index.0,
                    addr.sub,
                    ExpectedType::Bits(entry.bits()),
                    direction,
                )
                .named(name),
            );
        }
    }
    out
}

/// A description that does not offer what the catalogue maps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DescriptionError {
    pub role: Role,
    pub mismatches: Vec<Mismatch>,
}

impl fmt::Display for DescriptionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "the {}'s device description: ", self.role.name())?;
        for (i, m) in self.mismatches.iter().enumerate() {
            if i > 0 {
                f.write_str("; ")?;
            }
            write!(f, "{m}")?;
        }
        Ok(())
    }
}

impl std::error::Error for DescriptionError {}

/// Check `description` against everything the catalogue maps into `role`'s PDOs.
///
/// # Errors
/// Every entry that is missing, of another size, not mappable, or mappable only the other way.
pub fn check(description: &Eds, catalogue: &Catalogue, role: Role) -> Result<(), DescriptionError> {
    eds::check::mappable(description, &expectations(catalogue, role))
        .map_err(|mismatches| DescriptionError { role, mismatches })
}

/// How many RPDOs and TPDOs the device has: its `[DeviceInfo]` counts, else the communication
/// parameter records it lists, else CiA 301's predefined connection set (4 each way).
pub fn pdo_counts(description: Option<&Eds>) -> (u16, u16) {
    let Some(d) = description else {
        return (4, 4);
    };
    let listed = |base: u16| {
        (0..512)
            .take_while(|n| d.object(base + n).is_some())
            .count() as u16
    };
    let info = d.device_info();
    (
        info.nr_of_rxpdo.unwrap_or_else(|| listed(0x1400)),
        info.nr_of_txpdo.unwrap_or_else(|| listed(0x1800)),
    )
}

#[cfg(test)]
mod test {
    use super::*;

    fn eds(name: &str) -> Eds {
        let path = format!("{}/../protocol/eds/{name}", env!("CARGO_MANIFEST_DIR"));
        Eds::from_path(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    #[test]
    fn the_projects_descriptions_offer_what_the_catalogues_map() {
        for catalogue in [Catalogue::cart(), Catalogue::rotary()] {
            check(&eds("drive.eds"), &catalogue, Role::Drive).unwrap();
            check(&eds("linear-encoder.eds"), &catalogue, Role::CartEncoder).unwrap();
            check(&eds("encoder.eds"), &catalogue, Role::PendulumEncoder).unwrap();
        }
    }

    #[test]
    fn an_object_not_in_the_description_is_named() {
        let text = std::fs::read_to_string(format!(
            "{}/../protocol/eds/drive.eds",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        // The same description without the target velocity.
        let without = text.replace("[60FF]", "[60FE]");
        let error = check(
            &Eds::parse(&without).unwrap(),
            &Catalogue::cart(),
            Role::Drive,
        )
        .unwrap_err();
        assert_eq!(error.mismatches.len(), 1, "{error}");
        assert!(
            error
                .to_string()
                .starts_with("the drive's device description: 0x60FF:00"),
            "{error}"
        );
    }

    #[test]
    fn a_description_that_maps_an_entry_only_the_other_way_is_refused() {
        // The statusword as something the drive receives: its description says it sends it.
        let mut catalogue = Catalogue::cart();
        catalogue.drive_rpdo1.mapping = catalogue.drive_tpdo1.mapping;
        let error = check(&eds("drive.eds"), &catalogue, Role::Drive).unwrap_err();
        assert!(
            error
                .mismatches
                .iter()
                .any(|m| matches!(m, Mismatch::WrongDirection { .. })),
            "{error}"
        );
    }

    #[test]
    fn pdo_counts_come_from_the_description() {
        assert_eq!(pdo_counts(None), (4, 4));
        let (rx, tx) = pdo_counts(Some(&eds("drive.eds")));
        assert!(rx >= 1 && tx >= 2, "{rx} {tx}");
    }
}
