//! Messages from a robot agent to the simulated world.

use serde::{Deserialize, Serialize};

use crate::ids::{RobotId, SlotId};

/// What an agent wants from the world at this tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Intent {
    /// Mid-evaluation: drive with the command's wheel speeds.
    Drive,
    /// Ready to start this slot: place the robots at random for it. The world
    /// starts the lowest slot asked for once no agent is driving and no waiting
    /// agent could still ask for that slot or an earlier one.
    Place(SlotId),
    /// Ready to start this evaluation on its own (the asynchronous schedule): the
    /// world places this robot alone, from the evaluation's own stream, as soon
    /// as its pause before an evaluation is over; the others carry on.
    Start(SlotId),
    /// Waiting (for neighbours' bests); the first slot it will ask for next.
    Wait {
        /// That slot.
        next: SlotId,
    },
    /// Finished the run: the robot stands still from now on.
    Done,
    /// Leaves the run (a planned leave, SPEC §9.3): the world takes the robot
    /// out of the arena; it is no obstacle any more.
    Leave,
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
    /// Records (personal bests) this agent has published so far in the
    /// asynchronous schedule, those sent with this command included: the world
    /// hands the count on in the next tick's observations, so that every agent
    /// takes a record from the next tick on, however the bus delivers it (SPEC
    /// §9.1). 0 in the synchronous schedule.
    pub records: u32,
}
