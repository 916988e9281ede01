//! What runs on a robot: the neural controller, the fitness, and the agent's share
//! of the particle swarm. No physics here: this crate must build for a robot
//! computer, so it never depends on `rapier2d` or `sim-world`.
//!
//! Modules, from the ground up (each uses only those above it):
//! - [`config`]: [`config::AgentConfig`], what an agent knows of the run, and
//!   [`config::LearningConfig`], the agents' section of the experiment.
//! - [`controller`]: the two-neuron recurrent controller of SPEC §3 (24 weights
//!   for 9 sensors, 22 for a Khepera IV's 8).
//! - [`fitness`]: Floreano & Mondada's obstacle-avoidance fitness of SPEC §4.
//! - [`evaluation`]: one evaluation in progress: controller plus fitness, tick by tick.
//! - [`swarm`]: [`Swarm`], the noise-resistant ring PSO of SPEC §5 for the particles
//!   one agent holds, as a sans-IO state machine (a folder: parameters, the
//!   PSO itself, the schedule, held particles, adoption).
//! - [`learner`]: [`learner::Learner`], the learning of one agent of the
//!   distributed swarm, sans-IO, with no notion of how its ticks happen.
//! - [`body`]: robot bodies: the [`body::Body`] trait, the Khepera III / IV
//!   drivers over `embedded_hal` I2C, the Linux bus and a TCP relay.
//! - [`lockstep`] and [`realtime`]: the learner's two body adapters,
//!   [`lockstep::LockstepAgent`] in the lockstep of `sim-world` and
//!   [`realtime::RealtimeAgent`] on a real body at the control period of the
//!   wall clock.
//! - [`node`]: [`node::AgentNode`], every decision of the `robot-agent` process
//!   (history, outages, linger, abandonment) around the one body it drives,
//!   with time passed in.
//!
//! The binary (`src/bin/robot-agent/`, behind the default `edge` feature) is the
//! zenoh edge around the node; the library uses no zenoh, tokio or clap.
#![warn(missing_docs)]

pub mod body;
pub mod config;
pub mod controller;
pub mod evaluation;
pub mod fitness;
pub mod learner;
pub mod lockstep;
pub mod node;
pub mod realtime;
pub mod swarm;

pub use controller::{
    braitenberg_for, braitenberg_weights, learned_avoider, parse_weights, parse_weights_for,
    Controller, WEIGHTS,
};
pub use evaluation::Evaluation;
pub use fitness::{Fitness, FitnessConfig, FitnessVariant, SpeedSource};
pub use swarm::{Input, Job, JobKind, Output, PsoParams, Schedule, Swarm};
