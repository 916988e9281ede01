//! The simulated arena of SPEC §1-2: a square walled arena, Khepera III bodies with
//! differential drive on Rapier 2-D dynamic bodies, and 9 IR sensors each.
//!
//! Modules:
//! - [`config`]: the robot and arena parameters, every SPEC number as a default.
//! - [`sensors`]: the IR model: analytic rays against walls and discs, the
//!   calibrated lookup table and its relative Gaussian noise.
//! - [`world`]: [`World`], the deterministic arena stepped by wheel commands.
//! - [`lockstep`]: [`lockstep::Lockstep`], the world side of the distributed schedule.
//! - [`node`]: [`node::WorldNode`], every decision of the `sim-world` process
//!   (start, restart, resend, end), with time passed in.
//!
//! The world is sans-IO: it takes seeds and commands and returns readings. The
//! `sim-world` binary (`src/bin/sim-world/`, behind the default `edge` feature)
//! puts a zenoh edge around the node; the library uses no zenoh, tokio or clap.
#![warn(missing_docs)]

pub mod config;
mod grid;
pub mod lockstep;
pub mod node;
pub mod sensors;
pub mod world;

pub use config::{ConfigError, KheperaConfig, SensorLayout, WorldConfig};
pub use world::{FreeMotionAudit, Pose, Wheels, World};
