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
        // The reference of the goal: Rapier's bare step of one robot, in this
        // run (measured apart when 1 is not among the counts).
        let bare_one = match table.iter().find(|b| b.robots == 1) {
            Some(b) => b.bare_us_per_robot_tick,
            None => {
                if !a.json {
                    eprintln!("measuring the bare Rapier step of 1 robot...");
                }
                study::bench(1, a.seconds.min(2.0), a.iterations).bare_us_per_robot_tick
            }
        };
        let mean_vs_bare_one = study::mean_vs_bare_one(&table, bare_one);
        let projections = study::project_files(&a.experiments, &table, jobs)?;
        if a.json {
            println!(
                "{}",
                serde_json::json!({
                    "robots": table,
                    "bare_one_robot_us": bare_one,
                    "mean_vs_bare_one_robot": mean_vs_bare_one,
                    "jobs": jobs,
                    "projections": projections,
                })
            );
            return Ok(());
        }
        println!(
            "robots  runs  robot-ticks   µs/robot-tick  bare Rapier µs  learning/bare  /bare of 1 robot  contact steps"
        );
        for b in &table {
            println!(
                "{:>6}  {:>4}  {:>11}  {:>14.3}  {:>14.3}  {:>13.2}  {:>16.2}  {:>12.1}%",
                b.robots,
                b.runs,
                b.robot_ticks,
                b.us_per_robot_tick,
                b.bare_us_per_robot_tick,
                b.ratio,
                b.us_per_robot_tick / bare_one,
                100.0 * b.contact_share
            );
        }
        println!(
            "\nthe bare Rapier step of 1 robot: {bare_one:.3} µs; learning's µs per robot-tick \
             against it, mean over the counts: {mean_vs_bare_one:.2}"
        );
        println!("\nprojected wall time of each sweep, hours (function sweeps not counted):");
        let head: Vec<String> = study::PROJECTED
            .iter()
            .map(|(r, c)| format!("{r:>3} runs {c} cores"))
            .collect();
        println!(
            "{:<28} {:>6}  {:>16}  {}",
            "experiment",
            "points",
            format!("as asked, {jobs} core(s)"),
            head.join("  ")
        );
        let mut totals = [0.0; study::PROJECTED.len()];
        for p in &projections {
            let cells: Vec<String> = study::PROJECTED
                .iter()
                .zip(&mut totals)
                .map(|(&(r, c), t)| {
                    let h = p.hours(r, c).unwrap_or(f64::NAN);
                    *t += h;
                    format!("{h:>16.2}")
                })
                .collect();
            println!(
                "{:<28} {:>6}  {:>16.2}  {}",
                p.experiment,
                p.points,
                p.hours_on_jobs,
                cells.join("  ")
            );
        }
        let cells: Vec<String> = totals.iter().map(|t| format!("{t:>16.2}")).collect();
        println!("{:<28} {:>6}  {:>16}  {}", "all", "", "", cells.join("  "));
        Ok(())
    }
}
