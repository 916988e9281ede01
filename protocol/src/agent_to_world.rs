//! Messages from a robot agent to the simulated world.

use serde::{Deserialize, Serialize};

use crate::{RobotId, SlotId};

/// What an agent wants from the world at this tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Intent {
    /// Mid-evaluation: drive with the command's wheel speeds.
    Drive,
    /// Ready to start this slot: place the robots at random for it. The world
    /// starts the lowest slot asked for once no agent is driving and no waiting
    /// agent could still ask for that slot or an earlier one.
    Place(SlotId),
    /// Waiting (for neighbours' bests); the first slot it will ask for next.
    Wait {
        /// That slot.
        next: SlotId,
    },
    /// Finished the run: the robot stands still from now on.
    Done,
}

/// The command of one robot for one control tick.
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
    /// What the agent wants.
    pub intent: Intent,
}
