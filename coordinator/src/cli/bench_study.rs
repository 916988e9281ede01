//! `coordinator bench-study`: what a robot-tick of learning costs, and how long
//! every figure of the study takes at that cost.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;

use crate::bench::study;

/// Flags of `coordinator bench-study`.
#[derive(Debug, Args)]
pub struct BenchStudyArgs {
    /// Robot counts to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub robots: Vec<usize>,
    /// Wall seconds of learning measured per robot count, at least (runs of
    /// successive seeds are added until then).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Iterations of each measured learning run.
    #[arg(long, default_value_t = 5)]
    pub iterations: u32,
    /// The sweeps to project: their folder (every fig*.toml in it).
    #[arg(long, default_value = "experiments", value_name = "DIR")]
    pub experiments: PathBuf,
    /// Cores of the projection [default: all of this machine's; 8 is also shown].
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

impl BenchStudyArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        let a = self;
        if a.robots.is_empty()
            || a.robots.contains(&0)
            || !(a.seconds.is_finite() && a.seconds >= 0.0)
        {
            bail!("`--robots` must list counts ≥ 1 and `--seconds` must be 0 or more");
        }
        if a.iterations == 0 {
            bail!("`--iterations` must be at least 1");
        }
        let jobs = a.jobs.unwrap_or_else(super::cores).max(1);
        let mut table = Vec::new();
        for &n in &a.robots {
            if !a.json {
                eprintln!("measuring {n} robot(s) for {} s...", a.seconds);
            }
            table.push(study::bench(n, a.seconds, a.iterations));
        }
        let projections = study::project_files(&a.experiments, &table, jobs)?;
        if a.json {
            println!(
                "{}",
                serde_json::json!({"robots": table, "jobs": jobs, "projections": projections})
            );
            return Ok(());
        }
        println!(
            "robots  runs  robot-ticks   µs/robot-tick  bare Rapier µs  learning/bare  contact steps"
        );
        for b in &table {
            println!(
                "{:>6}  {:>4}  {:>11}  {:>14.3}  {:>14.3}  {:>13.2}  {:>12.1}%",
                b.robots,
                b.runs,
                b.robot_ticks,
                b.us_per_robot_tick,
                b.bare_us_per_robot_tick,
                b.ratio,
                100.0 * b.contact_share
            );
        }
        println!(
            "\nprojected wall time of each sweep (100 runs per point; function sweeps not counted):"
        );
        println!(
            "experiment                       runs   robot-ticks  hours on {jobs:>2} core(s)  hours on 8"
        );
        for p in &projections {
            println!(
                "{:<32} {:>5}  {:>12.3e}  {:>19.1}  {:>10.1}",
                p.experiment, p.runs, p.robot_ticks, p.hours_on_jobs, p.hours_on_8
            );
        }
        Ok(())
    }
}
