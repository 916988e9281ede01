//! What the coordinator hands out: the experiment.

use serde::{Deserialize, Serialize};

/// The experiment of a run, served by the coordinator's queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Experiment {
    /// Run name.
    pub run: String,
    /// The whole run configuration as TOML (the coordinator's `RunConfig`); each
    /// process reads the parts it needs.
    pub toml: String,
    /// Control ticks of one learning evaluation.
    pub eval_ticks: u64,
    /// Control ticks of one final-test evaluation.
    pub final_ticks: u64,
}

/// The coordinator has the final reports of these robots (and written the
/// results): a finished agent that is listed may leave.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Collected {
    /// Robots whose final report the coordinator holds.
    pub robots: Vec<crate::RobotId>,
}
