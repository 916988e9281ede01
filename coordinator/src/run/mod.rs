//! One learning run.
//!
//! - [`config`]: [`RunConfig`](config::RunConfig), one run as TOML and flags,
//!   validated once, and the experiment contract it hands out.
//! - [`result`]: [`RunResult`](result::RunResult), what a run produced, and
//!   [`Progress`](result::Progress), what it tells as it goes.
//! - [`local`]: the local driver: every swarm and the world in one process.
//! - [`stepped`]: the local driver of the asynchronous schedule, tick by tick.
//! - [`lockstep`]: the in-process test bed: the world, agent and coordinator
//!   nodes on an in-memory bus under a virtual clock, with scripted faults.
//! - [`zenoh`]: the zenoh transport of `coordinator run` and `attach` (the edge).
//! - [`follower`]: the coordinator's books of a distributed run, sans-IO.
//! - [`rows`]: the rows of `iterations.csv`, built one way for every driver.
//! - [`output`]: `summary.json`, `iterations.csv`, `trajectories.csv`.
//! - [`record`]: one local run recorded: run, behaviour measured, folder written
//!   (for `coordinator run` and each run of a sweep).
//! - [`behaviour`]: what the robots did in the final test.

pub mod behaviour;
pub mod config;
pub mod follower;
pub mod local;
pub mod lockstep;
pub mod output;
pub mod record;
pub mod result;
pub mod rows;
pub mod stepped;
pub mod zenoh;
