//! The local driver of the asynchronous schedule (SPEC §9.1): the world's
//! [`Lockstep`] and one [`LockstepAgent`] per robot, in one process, tick by
//! tick, the agents' messages passed in order through an in-memory queue.
//!
//! Robots evaluate at their own pace, so no two slots are independent any more
//! (the local driver of the synchronous schedule simulates its slots apart,
//! even on several threads); here the one world runs every robot at once, as
//! `sim-world` does. The agents are the very ones the `robot-agent` binary
//! runs, and a record counts from the tick after it was published (the world
//! passes the counts on), so this driver, the in-process mesh of the nodes and
//! the processes over zenoh give the same run, bit for bit.

use std::collections::{BTreeMap, VecDeque};
use std::time::Instant;

use protocol::{FinalReport, IterationReport, RobotId};
use robot_agent::config::AgentConfig;
use robot_agent::learner::Outgoing;
use robot_agent::lockstep::LockstepAgent;
use sim_world::lockstep::{world_from_experiment, Advance, Lockstep};
use sim_world::World;

use crate::run::config::RunConfig;
use crate::run::result::{Progress, RunResult, Trajectory};
use crate::run::rows::rows_from_reports;

/// Runs `config` (validated, asynchronous schedule) and its final test; with
/// `record`, every tick's poses of the final test.
pub fn run_stepped(config: &RunConfig, record: bool, progress: &dyn Progress) -> RunResult {
    let started = Instant::now();
    let experiment = config.experiment(&config.name);
    let (world_config, seed) =
        world_from_experiment(&experiment).expect("the world config was validated");
    let n = world_config.robots;
    let world = World::new(world_config, seed).expect("the world config was validated");
    let mut lockstep = Lockstep::new(world, 1);
    let mut agents = Vec::with_capacity(n);
    let mut mail: VecDeque<(RobotId, Outgoing)> = VecDeque::new();
    for r in 0..n as RobotId {
        let cfg =
            AgentConfig::from_experiment(r, &experiment).expect("the experiment was validated");
        let (agent, out) = LockstepAgent::new(cfg);
        agents.push(agent);
        mail.extend(out.into_iter().map(|o| (r, o)));
        lockstep.set_live(r as usize, true);
    }
    let mut books = Books::default();
    let total = config.pso.evaluations() + config.final_evaluations as u64;
    progress.start(total, "evaluations");
    let last = config.pso.iterations;
    let mut trajectories: Vec<Trajectory> = Vec::new();
    let mut counted = 0;
    loop {
        deliver(
            &mut agents,
            &mut lockstep,
            &mut mail,
            &mut books,
            config,
            progress,
        );
        if agents.iter().all(|a| a.learner().is_done()) {
            break;
        }
        for obs in lockstep.observations() {
            let out = agents[obs.robot as usize].on_observation(&obs);
            mail.extend(out.into_iter().map(|o| (obs.robot, o)));
        }
        deliver(
            &mut agents,
            &mut lockstep,
            &mut mail,
            &mut books,
            config,
            progress,
        );
        assert!(
            lockstep.ready(),
            "tick {}: robots {:?} did not answer, though every record was delivered",
            lockstep.tick(),
            lockstep.missing()
        );
        let final_slot = lockstep.slot().filter(|s| s.iteration > last);
        if let Some(s) = final_slot.filter(|_| record && driving(&agents)) {
            if trajectories.last().is_none_or(|t| t.evaluation != s.slot) {
                trajectories.push(Trajectory {
                    evaluation: s.slot,
                    poses: Vec::new(),
                });
            }
            let t = trajectories.last_mut().expect("just pushed");
            t.poses.push(lockstep.world().poses().to_vec());
        }
        if let Advance::Placed(s) = lockstep.advance() {
            if s.iteration > last {
                progress.advance(1);
            }
        }
        let evaluations: u64 = agents
            .iter()
            .map(|a| a.learner().swarm().evaluations())
            .sum();
        progress.advance(evaluations - counted);
        counted = evaluations;
        if let Some(s) = lockstep.slot() {
            progress.world(s, lockstep.world());
        }
    }
    progress.finish();
    books.result(config, lockstep.tick(), started, trajectories)
}

/// Whether any agent is in an evaluation (its robot drives this tick).
fn driving(agents: &[LockstepAgent]) -> bool {
    agents.iter().any(|a| a.assignment().is_some())
}

/// What reached the coordinator's side.
#[derive(Default)]
struct Books {
    reports: Vec<IterationReport>,
    finals: BTreeMap<RobotId, FinalReport>,
    rows_seen: usize,
}

impl Books {
    fn result(
        self,
        config: &RunConfig,
        ticks: u64,
        started: Instant,
        trajectories: Vec<Trajectory>,
    ) -> RunResult {
        let first = self
            .finals
            .values()
            .next()
            .expect("every agent sent its final report");
        let mut final_fitness = Vec::new();
        for e in 0..config.final_evaluations as usize {
            for f in self.finals.values() {
                if let Some(v) = f.final_fitness.get(e) {
                    final_fitness.push(*v);
                }
            }
        }
        let iterations = rows_from_reports(&self.reports, config.pso.population);
        RunResult {
            config: config.clone(),
            best_particle: first.best_particle,
            best_weights: first.best_weights.clone(),
            best_fitness: first.best_fitness,
            best_evaluations: first.best_evaluations,
            final_fitness,
            evaluations: iterations.last().map_or(0, |r| r.evaluations),
            iterations,
            simulated_seconds: ticks as f64 * config.world.control_period,
            wall_seconds: started.elapsed().as_secs_f64(),
            messages: self.finals.values().map(|f| f.bests_used).sum(),
            trajectories,
            schedule: self
                .finals
                .iter()
                .map(|(r, f)| (*r, f.schedule.clone()))
                .collect(),
        }
    }
}

/// Delivers every queued message (and those it causes), in order.
fn deliver(
    agents: &mut [LockstepAgent],
    lockstep: &mut Lockstep,
    mail: &mut VecDeque<(RobotId, Outgoing)>,
    books: &mut Books,
    config: &RunConfig,
    progress: &dyn Progress,
) {
    while let Some((from, o)) = mail.pop_front() {
        match o {
            Outgoing::Command(c) => {
                lockstep.on_command(c);
            }
            Outgoing::Best(b) => {
                for (r, a) in agents.iter_mut().enumerate() {
                    if r != from as usize {
                        let out = a.on_best(b.clone());
                        mail.extend(out.into_iter().map(|o| (r as RobotId, o)));
                    }
                }
            }
            // Kept for adopters after a fault; nobody dies in one process.
            Outgoing::State(_) => {}
            Outgoing::Report(r) => {
                books.reports.push(r);
                let rows = rows_from_reports(&books.reports, config.pso.population);
                for row in &rows[books.rows_seen.min(rows.len())..] {
                    progress.iteration(row);
                }
                books.rows_seen = rows.len();
            }
            Outgoing::Final(f) => {
                books.finals.insert(from, f);
            }
            Outgoing::Alarm(a) => panic!("an agent raised an alarm in a run without faults: {a}"),
        }
    }
}
