//! Identification of the rig over the bus the loop will use: what `controller identify`
//! measures and how it fits it.

pub mod fit;
