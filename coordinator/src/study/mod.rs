//! The parameter study of SPEC §8.
//!
//! - [`sweep`]: experiments of many runs: grids, seeds, resume, shards, merge.
//! - [`report`]: figures, tables and tests of a sweep, as markdown with images.
//! - [`stats`]: mean/std, Mann-Whitney U and Kolmogorov-Smirnov tests.
//! - [`functions`]: benchmark-function runs with the same swarm.
//! - [`plan`]: the time-budget guidelines of SPEC §7.

pub mod functions;
pub mod plan;
pub mod report;
pub mod stats;
pub mod sweep;
