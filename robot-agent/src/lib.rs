//! What runs on a robot: the neural controller, the fitness, and the agent's share
//! of the particle swarm. No physics here: this crate must build for a robot
//! computer, so it never depends on `rapier2d` or `sim-world`.
//!
//! Modules:
//! - [`learner`]: [`learner::Learner`], the learning of one agent of the
//!   distributed swarm, sans-IO, with no notion of how its ticks happen.
//! - [`agent`]: [`agent::AgentCore`], the learner in the lockstep of `sim-world`.
//! - [`body`]: robot bodies: the [`body::Body`] trait, the Khepera III / IV
//!   drivers over `embedded_hal` I2C, the Linux bus and a TCP relay.
//! - [`realtime`]: [`realtime::RealtimeAgent`], the learner on a real body at
//!   the control period of the wall clock.
//! - [`node`]: [`node::AgentNode`], every decision of the `robot-agent` process
//!   (history, outages, linger, abandonment), with time passed in.
//! - [`controller`]: the two-neuron recurrent controller of SPEC §3 (24 weights
//!   for 9 sensors, 22 for a Khepera IV's 8).
//! - [`fitness`]: Floreano & Mondada's obstacle-avoidance fitness of SPEC §4.
//! - [`evaluation`]: one evaluation in progress: controller plus fitness, tick by tick.
//! - [`swarm`]: [`Swarm`], the noise-resistant ring PSO of SPEC §5 for the particles
//!   one agent holds, as a sans-IO state machine.
//! - [`benchmark`]: the benchmark functions of SPEC §6.
#![warn(missing_docs)]

pub mod agent;
pub mod benchmark;
pub mod body;
pub mod controller;
pub mod evaluation;
pub mod fitness;
pub mod learner;
pub mod node;
pub mod realtime;
pub mod swarm;

pub use benchmark::Function;
pub use controller::{
    braitenberg_for, braitenberg_weights, learned_avoider, parse_weights, parse_weights_for,
    Controller, WEIGHTS,
};
pub use evaluation::Evaluation;
pub use fitness::{Fitness, FitnessConfig, FitnessVariant, SpeedSource};
pub use swarm::{Input, Job, JobKind, Output, PsoParams, Swarm};
