//! Messages from a robot agent to the simulated world.

use serde::{Deserialize, Serialize};

use crate::{RobotId, SlotId};

/// The wheel command of one robot for one control tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Tick this command answers (the tick of the observation it was computed from).
    pub tick: u64,
    /// Robot that sends it.
    pub robot: RobotId,
    /// Left wheel speed, m/s (the world clamps it to the maximum).
    pub left: f64,
    /// Right wheel speed, m/s.
    pub right: f64,
    /// Set at the first tick of an evaluation slot: asks the world to place the robots
    /// at random for this slot before applying the command.
    pub place: Option<SlotId>,
}
