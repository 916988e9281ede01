//! The user's entry point, in three parts and the command line:
//!
//! - [`run`]: one learning run: its configuration ([`RunConfig`]), the drivers
//!   that run it (local, lockstep in one process, zenoh across processes), the
//!   follower that keeps a distributed run's books, and the files it writes.
//! - [`study`]: the parameter study: sweeps of many runs, statistics, reports
//!   and plots, the benchmark-function runs, and the time-budget planner.
//! - [`mod@bench`]: the benchmarks of the simulation and of the distributed lockstep.
//! - [`cli`]: the command line (the binary's `main` only calls [`cli::run`]).
//! - [`view`]: `coordinator view`, the live arena in a browser, from the telemetry.
//! - [`pool`]: the one ordered worker pool that runs slots, runs and sweeps.
//! - [`duration`]: the one grammar of a duration on the command line.
//! - [`stats`]: mean/std, percentiles, Mann-Whitney U and Kolmogorov-Smirnov tests.
//!
//! The coordinator never moves a particle: the swarms do.
#![warn(missing_docs)]

pub mod bench;
pub mod certs;
pub mod cli;
pub mod duration;
pub mod pool;
pub mod run;
pub mod stats;
pub mod study;
pub mod view;

pub use run::config::RunConfig;
