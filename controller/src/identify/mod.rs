//! Identification of the rig over the bus the loop will use: what `controller identify`
//! commands cycle by cycle ([`experiment`]), how it fits the record ([`fit`]) and what follows
//! for the rig ([`analysis`]) and for its configuration ([`outcome`]). All of it pure.

pub mod analysis;
pub mod experiment;
pub mod fit;
pub mod outcome;

#[cfg(test)]
mod test;
