//! `coordinator plan`: the study's guidelines (SPEC §7) for a time budget.

use clap::Args;

use crate::study::plan::{plan, Plan};

/// Flags of `coordinator plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Time budget: total evaluation time over all robots (or wall-clock time
    /// with --wall-clock), e.g. 8h, 90m, 3600s, 1d12h.
    #[arg(long)]
    pub budget: String,
    /// The budget is wall-clock time, not total evaluation time.
    #[arg(long)]
    pub wall_clock: bool,
    /// Robots learning at once.
    #[arg(long)]
    pub robots: u32,
    /// Dimension of the search (controller weights).
    #[arg(long, default_value_t = 24)]
    pub dim: u32,
    /// Evaluation span te in seconds.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub eval_span: f64,
    /// Re-evaluations Nre (the study advises 1 when robots share the arena).
    #[arg(long, default_value_t = 1)]
    pub reevals: u32,
    /// Arena side in metres, to check te against the time to cross the arena.
    #[arg(long, default_value_t = 1.0)]
    pub arena: f64,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

impl PlanArgs {
    /// Runs it.
    pub fn execute(self) -> anyhow::Result<()> {
        let a = self;
        let budget = crate::duration::parse_seconds(&a.budget)
            .map_err(|e| anyhow::anyhow!("--budget {e}"))?;
        let p = plan(
            budget,
            a.wall_clock,
            a.robots,
            a.dim,
            a.eval_span,
            a.reevals,
        )?;
        if a.json {
            println!("{}", serde_json::to_string(&p)?);
            return Ok(());
        }
        println!("population Np       {}", p.population);
        println!("iterations Ni       {}", p.iterations);
        println!(
            "total evaluation    {:.0} s ({:.2} h over all robots)",
            p.total_evaluation_time_s,
            p.total_evaluation_time_s / 3600.0
        );
        println!(
            "wall-clock          {:.0} s ({:.2} h)",
            p.wall_clock_evaluation_time_s,
            p.wall_clock_evaluation_time_s / 3600.0
        );
        println!(
            "run it with         coordinator run --robots {} --population {} --iterations {} \
             --eval-span {} --reevals {} --arena {}",
            a.robots, p.population, p.iterations, a.eval_span, a.reevals, a.arena
        );
        let speed = sim_world::KheperaConfig::default().max_wheel_speed;
        for line in Plan::advice(a.arena, speed, a.eval_span, a.robots, a.reevals) {
            println!("{line}");
        }
        Ok(())
    }
}
