//! The files a run writes: `summary.json`, `iterations.csv` and, when recorded,
//! `trajectories.csv` (ARCHITECTURE.md, Files a run writes).

use std::fs;
use std::io::Write;
use std::path::Path;

use anyhow::Context;
use protocol::keys::Who;
use protocol::RobotId;
use serde::Serialize;

use crate::run::config::RunConfig;
use crate::run::result::{Membership, RunResult};
use crate::run::rows::IterationRow;
use crate::stats::mean_std;

/// A fault seen during a run (none in the local driver), kept typed and
/// rendered to words only when `summary.json` is written: `who` (`agent/3`,
/// `world/0`, `coordinator/0`, or `swarm`), `kind`, `what` (a sentence),
/// `iteration` and `at_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// The process at fault; `None`: the swarm as a whole.
    pub who: Option<Who>,
    /// What happened.
    pub kind: FaultKind,
    /// Iteration under way.
    pub iteration: u32,
    /// Seconds since the run started (0 when a re-attached coordinator cannot
    /// know).
    pub at_s: f64,
}

/// What a [`Fault`] was.
#[derive(Debug, Clone, PartialEq)]
pub enum FaultKind {
    /// An agent died before its final report.
    AgentLost {
        /// Before a re-attached coordinator was there to see it.
        before_attach: bool,
        /// Once the run is over: who holds the particles of its first block
        /// (holder, particles); empty when it held none.
        adopted: Option<Vec<(RobotId, Vec<u32>)>>,
    },
    /// The world went during the run and did not come back.
    WorldLost,
    /// The world went and came back after `seconds`.
    WorldBack {
        /// How long it was away.
        seconds: f64,
    },
    /// A coordinator re-attached after the run's first one was lost.
    Reattached,
    /// Particles that no agent held at the end: lost to the run.
    ParticlesLost {
        /// Which.
        particles: Vec<u32>,
    },
}

impl FaultKind {
    /// Its stable name in `summary.json` (`agent_lost`, `world_lost`,
    /// `world_back`, `reattached`, `particles_lost`).
    pub fn name(&self) -> &'static str {
        match self {
            FaultKind::AgentLost { .. } => "agent_lost",
            FaultKind::WorldLost => "world_lost",
            FaultKind::WorldBack { .. } => "world_back",
            FaultKind::Reattached => "reattached",
            FaultKind::ParticlesLost { .. } => "particles_lost",
        }
    }
}

impl Fault {
    /// What happened, in words, as `summary.json`'s `what` says it.
    pub fn what(&self) -> String {
        match &self.kind {
            FaultKind::AgentLost {
                before_attach,
                adopted,
            } => {
                let mut text = if *before_attach {
                    "died before the coordinator re-attached".to_string()
                } else {
                    "died".to_string()
                };
                match adopted.as_deref() {
                    None => {}
                    Some([]) => text.push_str("; held no particle"),
                    Some(adopted) => {
                        let parts: Vec<String> = adopted
                            .iter()
                            .map(|(holder, ps)| {
                                format!("particles {ps:?} adopted by agent {holder}")
                            })
                            .collect();
                        text.push_str("; ");
                        text.push_str(&parts.join(", "));
                    }
                }
                text
            }
            FaultKind::WorldLost => "lost; not back".into(),
            FaultKind::WorldBack { seconds } => format!("lost; back after {seconds:.1} s"),
            FaultKind::Reattached => "re-attached after the coordinator was lost".into(),
            FaultKind::ParticlesLost { particles } => {
                format!("particles {particles:?} were held by no agent at the end: lost to the run")
            }
        }
    }
}

impl Serialize for Fault {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut f = s.serialize_struct("Fault", 5)?;
        let who = self.who.map_or("swarm".to_string(), |w| w.to_string());
        f.serialize_field("who", &who)?;
        f.serialize_field("kind", self.kind.name())?;
        f.serialize_field("what", &self.what())?;
        f.serialize_field("iteration", &self.iteration)?;
        f.serialize_field("at_s", &self.at_s)?;
        f.end()
    }
}

/// The contents of `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Run name.
    pub run: String,
    /// `finished`: the run ended with its final test (a run over zenoh that
    /// stalled writes a [`StalledSummary`] instead, `stalled`).
    pub outcome: &'static str,
    /// Run seed.
    pub seed: u64,
    /// `local` or `zenoh`.
    pub transport: String,
    /// The model the run simulated ([`protocol::MODEL_VERSION`]).
    pub model_version: u16,
    /// Robots learning at once.
    pub robots: usize,
    /// Np.
    pub population: u32,
    /// Ni.
    pub iterations: u32,
    /// te, s.
    pub eval_span_s: f64,
    /// Nre.
    pub reevals: u32,
    /// Arena side, m.
    pub arena_m: f64,
    /// Evaluations performed in learning: Np · Ni · (Nre + 1).
    pub evaluations: u64,
    /// t_tot by SPEC §7, s.
    pub total_evaluation_time_s: f64,
    /// t_wc by SPEC §7, s.
    pub wall_clock_evaluation_time_s: f64,
    /// Particle of the best personal best.
    pub best_particle: u32,
    /// Its mean fitness during learning.
    pub best_fitness: f64,
    /// Evaluations behind that mean.
    pub best_evaluations: u32,
    /// The learned controller (24 weights, layout of `robot_agent::controller`).
    pub best_weights: Vec<f64>,
    /// Mean fitness of the final test.
    pub final_fitness_mean: f64,
    /// Sample standard deviation of the final test.
    pub final_fitness_std: f64,
    /// Final-test evaluations per robot.
    pub final_evaluations: u32,
    /// Final-test values (evaluations × robots).
    pub final_values: usize,
    /// Span of each final-test evaluation, s.
    pub final_span_s: f64,
    /// Arena time simulated, s.
    pub simulated_seconds: f64,
    /// Wall time, s.
    pub wall_seconds: f64,
    /// Swarm messages: personal bests that reached an agent holding a particle
    /// that needed them (each iteration's best of a particle once per agent),
    /// counted the same way by every driver.
    pub messages: u64,
    /// What the robots did in the final test (local runs; over zenoh the poses
    /// stay in the world).
    pub behaviour: Option<crate::run::behaviour::Measures>,
    /// Faults seen.
    pub faults: Vec<Fault>,
    /// Invalid messages dropped (zenoh transport).
    pub dropped_messages: u64,
    /// The particles each agent held at the end, its own and adopted ones (zenoh
    /// transport): together they are the whole population, each once.
    pub holders: std::collections::BTreeMap<String, Vec<u32>>,
    /// How each agent on a real body kept time, by robot (real bodies only):
    /// its control period, ticks run, mean and largest lateness of a tick's
    /// start, ticks started more than a period late, deadlines skipped, failed
    /// body ticks and recovery ticks.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub tick_timing: std::collections::BTreeMap<String, protocol::TickTiming>,
    /// How the schedule went (SPEC §9.1): its length as run, each robot's idle
    /// and pause shares, the staleness of the moves.
    pub schedule: ScheduleSummary,
    /// Who was whose neighbour (SPEC §9.2): the topology, the mean
    /// neighbourhood size of the moves, the records the radio delivered.
    pub neighbourhood: NeighbourhoodSummary,
    /// Every leave and rejoin, in order (SPEC §9.3).
    pub membership: Vec<Membership>,
    /// The whole configuration, to rerun it.
    pub config: RunConfig,
}

/// Who was whose neighbour in a run, over the robots whose agent finished it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NeighbourhoodSummary {
    /// `ring`, `range` or `global`.
    pub topology: String,
    /// The radio's range, m (`range`).
    pub radio_range_m: Option<f64>,
    /// How long a heard record stayed in a neighbourhood, s (`range`).
    pub record_ttl_s: Option<f64>,
    /// Moves of the particles.
    pub moves: u64,
    /// Their mean neighbourhood size, the moving particle counted (a ring: 3;
    /// global: Np; `range`: the particles of its own robot and those heard
    /// within the time to live). `null` before any move.
    pub mean_size: Option<f64>,
    /// Personal-best records the world counted for another robot (one per
    /// record and receiver), in the asynchronous schedule; `null` in the
    /// synchronous one, whose bests are not counted by the world.
    pub records_sent: Option<u64>,
    /// Of those, the ones the receiver's radio heard (all of them unless
    /// `range`).
    pub records_delivered: Option<u64>,
}

impl NeighbourhoodSummary {
    /// The summary of `result`'s neighbourhoods.
    pub fn of(result: &RunResult) -> NeighbourhoodSummary {
        let c = &result.config;
        let stats = result.schedule.values();
        let moves: u64 = stats.clone().map(|s| s.moves).sum();
        let sum: u64 = stats.clone().map(|s| s.neighbourhood_sum).sum();
        let counted = c.pso.schedule == robot_agent::Schedule::Asynchronous;
        let range = c.pso.topology == robot_agent::swarm::Topology::Range;
        NeighbourhoodSummary {
            topology: c.pso.topology.to_string(),
            radio_range_m: c.pso.radio_range_m,
            record_ttl_s: range.then(|| c.record_ttl_s()),
            moves,
            mean_size: (moves > 0).then(|| sum as f64 / moves as f64),
            records_sent: counted.then(|| stats.clone().map(|s| s.records_counted).sum()),
            records_delivered: counted.then(|| stats.map(|s| s.records_heard).sum()),
        }
    }
}

/// How a run's schedule went, over the robots whose agent finished it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScheduleSummary {
    /// `synchronous` or `asynchronous`.
    pub kind: String,
    /// The staleness bound s: 0 in the synchronous schedule, `null` for ∞.
    pub max_lag: Option<u32>,
    /// Simulated seconds until the last learning evaluation ended (t_wc as the
    /// run went, pauses and waits included; SPEC §7's formula is
    /// `wall_clock_evaluation_time_s`).
    pub learning_s: f64,
    /// Per robot, the share of its learning its robot stood still with nothing
    /// to evaluate (waiting for its neighbours' records or for its slot).
    pub idle_share: std::collections::BTreeMap<String, f64>,
    /// Per robot, the share of its learning it paused before evaluations.
    pub pause_share: std::collections::BTreeMap<String, f64>,
    /// `staleness[d]`: moves that used a neighbour's record `d` steps behind
    /// the moving particle, over every robot (0: of its own step or newer).
    pub staleness: Vec<u64>,
}

impl ScheduleSummary {
    /// The summary of `result`'s schedule.
    pub fn of(result: &RunResult) -> ScheduleSummary {
        let c = &result.config;
        let share = |part: fn(&protocol::ScheduleStats) -> u64| {
            result
                .schedule
                .iter()
                .filter(|(_, s)| s.learning_ticks > 0)
                .map(|(r, s)| (r.to_string(), part(s) as f64 / s.learning_ticks as f64))
                .collect()
        };
        let mut staleness: Vec<u64> = Vec::new();
        for s in result.schedule.values() {
            if staleness.len() < s.staleness.len() {
                staleness.resize(s.staleness.len(), 0);
            }
            for (d, n) in s.staleness.iter().enumerate() {
                staleness[d] += n;
            }
        }
        let ticks = result
            .schedule
            .values()
            .map(|s| s.learning_ticks)
            .max()
            .unwrap_or(0);
        ScheduleSummary {
            kind: c.pso.schedule.to_string(),
            max_lag: c.pso.staleness_bound(),
            learning_s: ticks as f64 * c.world.control_period,
            idle_share: share(|s| s.idle_ticks),
            pause_share: share(|s| s.pause_ticks),
            staleness,
        }
    }

    /// The mean idle share over the robots.
    pub fn mean_idle_share(&self) -> f64 {
        let n = self.idle_share.len().max(1) as f64;
        self.idle_share.values().sum::<f64>() / n
    }
}

impl Summary {
    /// The summary of a local run.
    pub fn of(result: &RunResult, transport: &str, faults: Vec<Fault>) -> Summary {
        let c = &result.config;
        let (mean, std) = mean_std(&result.final_fitness);
        Summary {
            run: c.name.clone(),
            outcome: "finished",
            seed: c.seed,
            transport: transport.into(),
            model_version: protocol::MODEL_VERSION,
            robots: c.robots,
            population: c.pso.population,
            iterations: c.pso.iterations,
            eval_span_s: c.eval_span_s,
            reevals: c.pso.reevals,
            arena_m: c.world.arena_side,
            evaluations: result.evaluations,
            total_evaluation_time_s: c.total_evaluation_time_s(),
            wall_clock_evaluation_time_s: c.wall_clock_evaluation_time_s(),
            best_particle: result.best_particle,
            best_fitness: result.best_fitness,
            best_evaluations: result.best_evaluations,
            best_weights: result.best_weights.clone(),
            final_fitness_mean: mean,
            final_fitness_std: std,
            final_evaluations: c.final_evaluations,
            final_values: result.final_fitness.len(),
            final_span_s: c.final_span_s,
            simulated_seconds: result.simulated_seconds,
            wall_seconds: result.wall_seconds,
            messages: result.messages,
            behaviour: None,
            faults,
            dropped_messages: 0,
            holders: Default::default(),
            tick_timing: Default::default(),
            schedule: ScheduleSummary::of(result),
            neighbourhood: NeighbourhoodSummary::of(result),
            membership: result.membership.clone(),
            config: c.clone(),
        }
    }
}

/// The `summary.json` of a run over zenoh that stalled: no final test ran, so
/// it has none of a finished run's results; it says what the run waited for
/// (also in `stalled.json`), and how far learning came (`iterations.csv` holds
/// the iterations every agent reported).
#[derive(Debug, Clone, Serialize)]
pub struct StalledSummary {
    /// Run name.
    pub run: String,
    /// `stalled`.
    pub outcome: &'static str,
    /// The error the run ended with, as printed.
    pub error: String,
    /// What it waited for.
    pub stall: crate::run::follower::Stall,
    /// Run seed.
    pub seed: u64,
    /// `zenoh`.
    pub transport: String,
    /// The model the run simulated ([`protocol::MODEL_VERSION`]).
    pub model_version: u16,
    /// Iterations every agent had reported.
    pub iterations_completed: u32,
    /// Evaluations by then, all agents together.
    pub evaluations: u64,
    /// The best personal-best fitness by then (`null` before the first
    /// iteration).
    pub best_fitness_so_far: Option<f64>,
    /// The configuration.
    pub config: RunConfig,
}

impl StalledSummary {
    /// The summary of `config`'s run, stalled with `stall` after `rows`.
    pub fn of(
        config: &RunConfig,
        stall: &crate::run::follower::Stall,
        rows: &[IterationRow],
    ) -> StalledSummary {
        let last = rows.last();
        StalledSummary {
            run: config.name.clone(),
            outcome: "stalled",
            error: stall.to_string(),
            stall: stall.clone(),
            seed: config.seed,
            transport: "zenoh".into(),
            model_version: protocol::MODEL_VERSION,
            iterations_completed: last.map_or(0, |r| r.iteration),
            evaluations: last.map_or(0, |r| r.evaluations),
            best_fitness_so_far: rows
                .iter()
                .map(|r| r.best_fitness)
                .filter(|f| f.is_finite())
                .reduce(f64::max),
            config: config.clone(),
        }
    }
}

/// Writes a stalled run's `stalled.json` (the stall alone, with its `error`:
/// what scripts test for), `iterations.csv` (the iterations completed) and
/// `summary.json` (a [`StalledSummary`]) into `dir`, the summary last.
pub fn write_stalled(
    dir: &Path,
    rows: &[IterationRow],
    summary: &StalledSummary,
) -> anyhow::Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut csv = csv::Writer::from_writer(Vec::new());
    if rows.is_empty() {
        // The header alone (serde writes it with the first row).
        csv.write_record(IterationRow::COLUMNS)?;
    }
    for row in rows {
        csv.serialize(row).context("encoding iterations.csv")?;
    }
    let csv = csv.into_inner().context("encoding iterations.csv")?;
    let mut stall = serde_json::to_value(&summary.stall).context("encoding stalled.json")?;
    stall["error"] = serde_json::Value::String(summary.error.clone());
    write_atomic(
        &dir.join("stalled.json"),
        &serde_json::to_vec_pretty(&stall).context("encoding stalled.json")?,
    )?;
    write_atomic(&dir.join("iterations.csv"), &csv)?;
    let json = serde_json::to_vec_pretty(summary).context("encoding summary.json")?;
    write_atomic(&dir.join("summary.json"), &json)
}

/// Writes `summary.json`, `iterations.csv` and, if recorded, `trajectories.csv`
/// into `dir` (created if needed). Each file is written whole, then renamed, so a
/// reader never sees half a file.
pub fn write_run(dir: &Path, result: &RunResult, summary: &Summary) -> anyhow::Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut csv = csv::Writer::from_writer(Vec::new());
    for row in &result.iterations {
        csv.serialize(row).context("encoding iterations.csv")?;
    }
    let csv = csv.into_inner().context("encoding iterations.csv")?;
    write_atomic(&dir.join("iterations.csv"), &csv)?;
    if !result.trajectories.is_empty() {
        let mut t = csv::Writer::from_writer(Vec::new());
        t.write_record(["evaluation", "tick", "robot", "x", "y", "theta"])?;
        for traj in &result.trajectories {
            for (tick, poses) in traj.poses.iter().enumerate() {
                for (robot, p) in poses.iter().enumerate() {
                    t.write_record([
                        traj.evaluation.to_string(),
                        tick.to_string(),
                        robot.to_string(),
                        p.x.to_string(),
                        p.y.to_string(),
                        p.theta.to_string(),
                    ])?;
                }
            }
        }
        let t = t.into_inner().context("encoding trajectories.csv")?;
        write_atomic(&dir.join("trajectories.csv"), &t)?;
    }
    // The summary last: its presence means the run is complete.
    let json = serde_json::to_vec_pretty(summary).context("encoding summary.json")?;
    write_atomic(&dir.join("summary.json"), &json)?;
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    let mut f = fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .with_context(|| format!("writing {}", tmp.display()))?;
    fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::follower::Stall;

    fn stall() -> Stall {
        Stall {
            waited_s: 70.0,
            bound_s: 60.0,
            iteration: Some(3),
            waiting_for: vec![1, 2],
            world_up: Some(false),
            gone: vec![],
        }
    }

    #[test]
    fn a_stalled_run_writes_a_summary_that_says_so_and_the_iterations_it_completed() {
        let dir = std::env::temp_dir().join(format!("stalled-{}", std::process::id()));
        let config = RunConfig::default();
        let rows = [
            IterationRow::of(1, 24, &[-1.0, 0.5, 0.25]),
            IterationRow::of(2, 48, &[0.75, 0.5, 0.25]),
        ];
        let summary = StalledSummary::of(&config, &stall(), &rows);
        write_stalled(&dir, &rows, &summary).unwrap();
        let z: serde_json::Value =
            serde_json::from_slice(&fs::read(dir.join("summary.json")).unwrap()).unwrap();
        assert_eq!(z["outcome"], "stalled");
        assert_eq!(z["iterations_completed"], 2);
        assert_eq!(z["evaluations"], 48);
        assert_eq!(z["best_fitness_so_far"], 0.75);
        assert_eq!(z["stall"]["waiting_for"], serde_json::json!([1, 2]));
        assert!(
            z["error"]
                .as_str()
                .unwrap()
                .contains("no progress for 70 s"),
            "{z}"
        );
        assert_eq!(z["config"]["robots"], config.robots);
        let alone: serde_json::Value =
            serde_json::from_slice(&fs::read(dir.join("stalled.json")).unwrap()).unwrap();
        assert_eq!(alone["waiting_for"], z["stall"]["waiting_for"]);
        assert_eq!(alone["error"], z["error"]);
        let csv = fs::read_to_string(dir.join("iterations.csv")).unwrap();
        assert_eq!(csv.lines().count(), 3, "{csv}");
        // Before any iteration: the header alone, the same as serde's.
        let none = StalledSummary::of(&config, &stall(), &[]);
        assert_eq!(none.iterations_completed, 0);
        assert_eq!(none.best_fitness_so_far, None);
        write_stalled(&dir, &[], &none).unwrap();
        let empty = fs::read_to_string(dir.join("iterations.csv")).unwrap();
        assert_eq!(
            empty.lines().collect::<Vec<_>>(),
            [csv.lines().next().unwrap()]
        );
        let _ = fs::remove_dir_all(&dir);
    }
}
