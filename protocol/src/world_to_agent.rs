//! Messages from the simulated world to a robot agent.

use serde::{Deserialize, Serialize};

use crate::{RobotId, NUM_SENSORS};

/// The sensor readings of one robot at one control tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Control tick the readings belong to (counted by the world since it started).
    pub tick: u64,
    /// Robot the readings belong to.
    pub robot: RobotId,
    /// Raw IR readings, in [0, 4095], sensors ir0..ir8 (SPEC §1).
    pub readings: [f64; NUM_SENSORS],
}
