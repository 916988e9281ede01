//! The parameter study of SPEC §8.
//!
//! - [`spec`]: the experiment-file schema of a sweep (series, parameters, plot).
//! - [`grid`]: the points an experiment expands to, validated, and run seeds.
//! - [`store`]: a sweep folder on disk: run folders, rows, the table, the
//!   model check, resume and merge.
//! - [`exec`]: running a sweep (several runs at once, shards, resume) and its
//!   size beforehand.
//! - [`report`]: figures, tables and tests of a sweep, as markdown with images.
//! - [`functions`]: the benchmark functions of SPEC §6 and their runs with the
//!   same swarm.
//! - [`plan`]: the time-budget guidelines of SPEC §7.
//! - [`compare`]: two tables of runs compared point by point (before and
//!   after a change).

pub mod compare;
pub mod exec;
pub mod functions;
pub mod grid;
pub mod plan;
pub mod report;
pub mod spec;
pub mod store;
