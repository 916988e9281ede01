//! Messages from the simulated world to a robot agent.

use serde::{Deserialize, Serialize};

use crate::ids::{RobotId, SlotId, NUM_SENSORS};

/// The sensor readings of one robot at one control tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Control tick the readings belong to (counted by the world since it started).
    pub tick: u64,
    /// Robot the readings belong to.
    pub robot: RobotId,
    /// Which incarnation of the world sent it: changes when a world restarts, so
    /// agents redo the evaluations in flight.
    pub epoch: u64,
    /// The evaluation slot in progress (placed at its start), if any.
    pub slot: Option<SlotId>,
    /// Raw IR readings, in [0, 4095], sensors ir0..ir8 (SPEC §1).
    pub readings: [f64; NUM_SENSORS],
    /// Measured wheel speeds `[left, right]`, m/s: what the wheels turned at during
    /// the period that ended with these readings (0 in the first observation after
    /// a placement). The world's motor model gives them in simulation, the wheel
    /// encoders on a robot (SPEC §1, Motors and wheel encoders).
    pub wheel_speeds: [f64; 2],
    /// The world holds this robot for its pause before the evaluation it asked
    /// to start (`world.robot.pause_s`): it stands still, recovering.
    pub pausing: bool,
    /// Per robot, by id: the records it had published by the previous tick
    /// ([`crate::Command::records`]); empty when no agent runs the asynchronous
    /// schedule.
    pub records: Vec<u32>,
    /// Robots the world took back into the arena at this tick (a robot that
    /// came back, SPEC §9.3): their particles go back to them now.
    pub joined: Vec<RobotId>,
    /// The robots this robot's radio hears at this tick (SPEC §9.2: their
    /// centres within the run's radio range of its own), by id; empty when the
    /// run has no radio (`pso.topology` other than `range`). A record a robot
    /// published at this tick reaches exactly these robots.
    pub hears: Vec<RobotId>,
}
