//! Identifiers of robots, particles and evaluation slots.

use serde::{Deserialize, Serialize};

/// A robot (and the agent process that drives it), numbered from 0.
pub type RobotId = u16;

/// A particle of the swarm, numbered 0..Np; the ring topology is by this index.
pub type ParticleId = u32;

/// One evaluation slot of the synchronous schedule: every robot starts the job of
/// slot `slot` of iteration `iteration` at the same tick.
///
/// Iterations count from 1 as in SPEC §5. The final test of the best controller
/// uses `iteration = Ni + 1` (see [`SlotId::final_test`]), so its random streams never
/// collide with the learning ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct SlotId {
    /// Iteration (1-based); `Ni + 1` for the final test.
    pub iteration: u32,
    /// Slot within the iteration, 0-based.
    pub slot: u32,
}

impl SlotId {
    /// The slot of the final test number `evaluation` for a run of `iterations` iterations.
    pub fn final_test(iterations: u32, evaluation: u32) -> Self {
        SlotId {
            iteration: iterations + 1,
            slot: evaluation,
        }
    }
}

/// Number of infrared proximity sensors on a Khepera III (SPEC §1).
pub const NUM_SENSORS: usize = 9;
