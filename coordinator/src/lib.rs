//! The user's entry point: experiments, the local driver, benchmarks and planning.
//!
//! Modules:
//! - [`experiment`]: [`RunConfig`], one learning run as TOML and flags, validated once.
//! - [`local`]: the local driver: every swarm and the world in one process.
//! - [`lockstep_driver`]: the distributed protocol (world lockstep and agent cores) in one process.
//! - [`functions`]: benchmark-function runs with the same swarm.
//! - [`plan`]: the time-budget guidelines of SPEC §7.
//! - [`bench_sim`]: the simulation benchmark.
//! - [`output`]: `summary.json`, `iterations.csv`, `trajectories.csv`.
//! - [`sweep`]: experiments of many runs: grids, seeds, resume, shards, merge.
//! - [`behaviour`]: step lengths and turning angles of trajectories.
//! - [`report`]: figures, tables and tests of a sweep, as markdown with images.
//! - [`stats`]: mean/std, Mann-Whitney U and Kolmogorov-Smirnov tests.
//! - [`zenoh_driver`]: the zenoh transport of `coordinator run`.
//! - [`cli`]: the command line (the binary's `main` only calls [`cli::run`]).
//!
//! The coordinator never moves a particle: the swarms do.
#![warn(missing_docs)]

pub mod behaviour;
pub mod bench_lockstep;
pub mod bench_sim;
pub mod cli;
pub mod experiment;
pub mod functions;
pub mod local;
pub mod lockstep_driver;
pub mod output;
pub mod plan;
pub mod report;
pub mod stats;
pub mod sweep;
pub mod zenoh_driver;

pub use experiment::RunConfig;
