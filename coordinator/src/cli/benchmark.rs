//! `coordinator benchmark`: independent runs of the swarm on a benchmark
//! function of SPEC §6.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;
use robot_agent::PsoParams;

use crate::stats::percentile;
use crate::study::functions::{run_benchmarks, write_runs_csv, Function};

/// Flags of `coordinator benchmark`.
#[derive(Debug, Args)]
pub struct BenchmarkArgs {
    /// sphere, rosenbrock, rastrigin or griewank.
    #[arg(long)]
    pub function: Function,
    /// Population size Np.
    #[arg(long, default_value_t = 100)]
    pub population: u32,
    /// Iterations Ni.
    #[arg(long, default_value_t = 500)]
    pub iterations: u32,
    /// Independent runs (seeds seed, seed+1, …).
    #[arg(long, default_value_t = 30)]
    pub runs: u32,
    /// Seed of the first run.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Agents the population is split among (does not change the result).
    #[arg(long, default_value_t = 1)]
    pub agents: u32,
    /// Runs at once [default: all cores].
    #[arg(long, value_name = "J")]
    pub jobs: Option<usize>,
    /// Output folder [default: runs/benchmark-FUNCTION].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

impl BenchmarkArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        let params = PsoParams {
            population: self.population,
            iterations: self.iterations,
            ..PsoParams::benchmark()
        };
        params
            .validate()
            .map_err(|e| anyhow::anyhow!("{e} (use --{})", e.field))?;
        if self.runs == 0 {
            bail!("`--runs` must be at least 1");
        }
        if self.agents == 0 {
            bail!("`--agents` must be at least 1");
        }
        let f = self.function;
        let out = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("runs/benchmark-{}", f.name())));
        let jobs = self.jobs.unwrap_or_else(super::cores);
        let runs = run_benchmarks(f, &params, self.seed, self.runs, self.agents, jobs);
        write_runs_csv(&out, &runs)?;
        let values: Vec<f64> = runs.iter().map(|r| r.best_value).collect();
        println!(
            "{}: {} runs, Np {}, Ni {}: median {:.6e}, 10th percentile {:.6e}, 90th percentile {:.6e}",
            f.name(),
            runs.len(),
            self.population,
            self.iterations,
            percentile(&values, 0.5),
            percentile(&values, 0.1),
            percentile(&values, 0.9)
        );
        println!("wrote {}", out.join("runs.csv").display());
        Ok(())
    }
}
