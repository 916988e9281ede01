//! Messages, ids, key expressions and the one codec shared by every process of the swarm.
//!
//! Modules:
//! - [`ids`]: robot, particle and evaluation-slot identifiers.
//! - [`world_to_agent`], [`agent_to_world`], [`agent_to_agent`], [`agent_to_coordinator`],
//!   [`coordinator_to_all`]:
//!   the message types, grouped by direction.
//! - [`keys`]: one documented function per zenoh key expression.
//! - [`lease`]: the liveliness lease's rules (default lease, pause detector).
//! - [`codec`]: the one `encode` / `decode` pair (versioned, rejects trailing bytes).
//! - [`validate`]: checks every decoded message against the run's limits.
//! - [`mod@receive`]: decode, validate and check the key, the one way in for every message.
//! - [`telemetry`]: the JSON for outside clients and the live view.
//! - [`seed`]: how every random stream is derived from the run seed and a stable name.
//!
//! This crate depends on no async runtime, so the robot binary and the pure
//! libraries can share it.
#![warn(missing_docs)]

pub mod agent_to_agent;
pub mod agent_to_coordinator;
pub mod agent_to_world;
pub mod codec;
pub mod coordinator_to_all;
pub mod ids;
pub mod keys;
pub mod lease;
pub mod receive;
pub mod seed;
pub mod telemetry;
pub mod validate;
pub mod world_to_agent;

pub use agent_to_agent::{
    Joining, Leaving, ParticleBest, ParticleState, ScriptedJoin, ScriptedLeave,
};
pub use agent_to_coordinator::{
    FinalReport, History, IterationReport, Outage, ParticleSummary, ScheduleStats, TickTiming,
};
pub use agent_to_world::{Command, Intent};
pub use codec::{decode, encode, DecodeError, MAX_MESSAGE_BYTES, PROTOCOL_VERSION};
pub use coordinator_to_all::{Collected, Experiment, LeaveRequest, Limits};
pub use ids::{ParticleId, RobotId, SlotId, NUM_SENSORS};
pub use receive::{receive, receive_experiment, Dropped, Message};
pub use validate::{is_run_name, Invalid, Validate};
pub use world_to_agent::Observation;

/// Version of the model a run simulates and learns with: bumped with every change
/// that changes results, so that a sweep folder never mixes two models (it refuses
/// to resume under another) and every `summary.json` says which model made it.
/// 1: the first model; 2: the motor model and the measured-speed fitness; 3: the
/// real-body agent (the wire format of the same version); 4: other robots reflect
/// infra-red as a grey body (0.632) and wheels stall against what stops them
/// (SPEC §1).
pub const MODEL_VERSION: u16 = 4;
