//! One local run, recorded: the local driver runs it, the final test's
//! behaviour is measured, and its folder is written (`summary.json`,
//! `iterations.csv`, `behaviour.json`, `config.toml`, and `trajectories.csv` when
//! kept). `coordinator run` and every run of a sweep go through [`record_local`],
//! so both write the same files the same way.

use std::path::Path;

use anyhow::Context;

use crate::run::behaviour::{behaviour_of, Behaviour};
use crate::run::config::RunConfig;
use crate::run::local::{run_learning, LocalOptions};
use crate::run::output::{write_atomic, write_run, Summary};
use crate::run::result::{Progress, RunResult};

/// Which final-test trajectories a recorded run keeps in `trajectories.csv`
/// (every one is recorded, to measure the behaviour).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Keep {
    /// None: no `trajectories.csv`.
    None,
    /// The first evaluation's, one picture's worth (a sweep's run 0).
    First,
    /// Every evaluation's (`coordinator run --trajectories`).
    All,
}

/// How a run is recorded; none of it changes the result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordOptions {
    /// Threads simulating slots at once.
    pub threads: usize,
    /// The sampling interval of the step-length and turning-angle distributions, s.
    pub behaviour_interval_s: f64,
    /// The trajectories written out.
    pub keep: Keep,
}

/// What a recorded run gave.
#[derive(Debug, Clone)]
pub struct Recorded {
    /// The run itself (its trajectories cut down to the kept ones).
    pub result: RunResult,
    /// Its `summary.json`.
    pub summary: Summary,
    /// Its `behaviour.json`.
    pub behaviour: Behaviour,
}

/// Runs `config` (validated) with the local driver and writes its folder `out`.
pub fn record_local(
    config: &RunConfig,
    options: &RecordOptions,
    progress: &dyn Progress,
    out: &Path,
) -> anyhow::Result<Recorded> {
    let local = LocalOptions {
        threads: options.threads,
        record_final_trajectories: true,
    };
    let mut result = run_learning(config, &local, progress);
    let behaviour = behaviour_of(&result, options.behaviour_interval_s);
    match options.keep {
        Keep::None => result.trajectories.clear(),
        Keep::First => result.trajectories.truncate(1),
        Keep::All => {}
    }
    let mut summary = Summary::of(&result, "local", Vec::new());
    summary.behaviour = Some(behaviour.measures);
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // `coordinator run --config <this file>` redoes this very run.
    let toml = toml::to_string(config).context("encoding config.toml")?;
    write_atomic(&out.join("config.toml"), toml.as_bytes())?;
    write_atomic(
        &out.join("behaviour.json"),
        &serde_json::to_vec(&behaviour)?,
    )?;
    // Last: summary.json marks the folder complete.
    write_run(out, &result, &summary)?;
    Ok(Recorded {
        result,
        summary,
        behaviour,
    })
}
