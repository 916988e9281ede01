//! `coordinator sweep`: every point × run of an experiment file, resumable, or
//! its size and projected time (`--dry-run`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use crate::cli::progress::{duration_text, SweepProgressBar};
use crate::study::exec::{plan_sweep, run_sweep, Shard};
use crate::study::spec::SweepSpec;

/// Flags of `coordinator sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// The experiment file, e.g. experiments/fig6.toml.
    #[arg(value_name = "EXPERIMENT.toml")]
    pub experiment: PathBuf,
    /// Runs per point [default: the file's, 100 as in the study].
    #[arg(long)]
    pub runs: Option<u32>,
    /// Runs at once [default: all cores].
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Only the K-th of M parts (1-based), to spread a sweep over machines.
    #[arg(long, value_name = "K/M")]
    pub shard: Option<Shard>,
    /// Output folder [default: runs/sweep-NAME]; rerun with the same folder to resume.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the size of the sweep (points, runs, simulated time) and run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// No progress display.
    #[arg(long, short)]
    pub quiet: bool,
}

impl SweepArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        let text = std::fs::read_to_string(&self.experiment)
            .with_context(|| format!("reading {}", self.experiment.display()))?;
        let mut spec = SweepSpec::from_toml_str(&text, &self.experiment.display().to_string())?;
        if let Some(r) = self.runs {
            spec.runs = r;
        }
        let out = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("runs/sweep-{}", spec.name)));
        let jobs = self.jobs.unwrap_or_else(super::cores).max(1);
        if self.dry_run {
            return dry_run(&spec, jobs);
        }
        let progress = SweepProgressBar::new(self.quiet);
        let outcome = run_sweep(
            &spec,
            &text,
            &out,
            jobs,
            self.shard.unwrap_or(Shard::ALL),
            &progress,
        )?;
        println!(
            "{}: {} runs done, {} already complete, in {:.1} s with {jobs} job(s); table {}",
            spec.name,
            outcome.done,
            outcome.skipped,
            progress.elapsed(),
            out.join("runs.csv").display()
        );
        Ok(())
    }
}

fn dry_run(spec: &SweepSpec, jobs: usize) -> anyhow::Result<()> {
    let size = plan_sweep(spec)?;
    println!("{}: {} points, {} runs", spec.name, size.points, size.runs);
    let period = spec.base.world.control_period;
    for (robots, s) in &size.simulated_s_by_robots {
        let ticks = s / period;
        println!("  {robots} robot(s): {s:.3e} simulated arena seconds ({ticks:.3e} ticks)");
    }
    if size.function_evaluations > 0 {
        println!(
            "  {:.3e} function evaluations",
            size.function_evaluations as f64
        );
    }
    if !size.simulated_s_by_robots.is_empty() {
        let counts: Vec<usize> = size.simulated_s_by_robots.keys().copied().collect();
        eprintln!("measuring the cost of a robot-tick at {counts:?} robot(s)...");
        let (table, s) = crate::bench::study::dry_run(&size, period, jobs);
        for b in &table {
            println!(
                "  {} robot(s): {:.3} µs per robot-tick (one core)",
                b.robots, b.us_per_robot_tick
            );
        }
        println!(
            "  projected wall time: {} with {jobs} job(s) (function evaluations not counted)",
            duration_text(s)
        );
    }
    Ok(())
}
