//! `coordinator bench-sim`: the simulation's own speed against bare Rapier.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;

/// Flags of `coordinator bench-sim`.
#[derive(Debug, Args)]
pub struct BenchSimArgs {
    /// Robot counts to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub robots: Vec<usize>,
    /// Arena side in metres.
    #[arg(long, default_value_t = 1.0)]
    pub arena: f64,
    /// Simulated seconds per measurement.
    #[arg(long, default_value_t = 3600.0)]
    pub seconds: f64,
    /// Seed of the scene.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The controller every robot runs: a TOML file with `weights = [...]` or a
    /// run's summary.json [default: the learned avoider of
    /// experiments/controllers/avoider.toml, built in].
    #[arg(long, value_name = "FILE")]
    pub controller: Option<PathBuf>,
    /// Print a JSON array.
    #[arg(long)]
    pub json: bool,
}

impl BenchSimArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        let a = self;
        if a.robots.is_empty() || a.robots.contains(&0) {
            bail!("`--robots` needs robot counts of at least 1, e.g. 1,2,4,8");
        }
        if !(a.seconds.is_finite() && a.seconds > 0.0) {
            bail!("`--seconds` must be positive");
        }
        let weights = match &a.controller {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                robot_agent::parse_weights(&text, &path.display().to_string())?
            }
            None => robot_agent::learned_avoider(),
        };
        if !a.json {
            eprintln!(
                "every robot runs {}",
                a.controller.as_ref().map_or(
                    "the learned avoider of experiments/controllers/avoider.toml".to_string(),
                    |p| p.display().to_string()
                )
            );
        }
        let mut rows = Vec::new();
        for &n in &a.robots {
            let row = crate::bench::sim::bench(n, a.arena, a.seconds, a.seed, &weights)
                .with_context(|| format!("{n} robots in a {} m arena", a.arena))?;
            if !a.json {
                if rows.is_empty() {
                    println!(
                        "{:>6} {:>12} {:>12} {:>8} {:>14} {:>18} {:>14}",
                        "robots",
                        "full µs/tick",
                        "bare µs/tick",
                        "ratio",
                        "real-time ×",
                        "Rapier-every-step",
                        "Rapier steps"
                    );
                }
                println!(
                    "{:>6} {:>12.3} {:>12.3} {:>8.2} {:>14.0} {:>18.3} {:>13.1}%",
                    row.robots,
                    row.full_us_per_tick,
                    row.bare_us_per_tick,
                    row.ratio,
                    row.real_time_factor,
                    row.full_rapier_every_step_us_per_tick,
                    100.0 * row.rapier_step_fraction
                );
            }
            rows.push(row);
        }
        if a.json {
            println!("{}", serde_json::to_string_pretty(&rows)?);
        }
        Ok(())
    }
}
