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
//!
//! A scripted leave (`[[leave]]`) is carried out as the processes do it: the
//! agent leaves at its tick (its notice goes to the others, the world takes its
//! robot out), and when the world waits for the robot at its return, a new
//! agent for it comes back ([`LockstepAgent::rejoining`]).

use std::collections::{BTreeMap, VecDeque};
use std::time::Instant;

use protocol::{FinalReport, IterationReport, RobotId};
use robot_agent::config::AgentConfig;
use robot_agent::learner::Outgoing;
use robot_agent::lockstep::{LockstepAgent, Record};
use sim_world::lockstep::{world_from_experiment, Advance, Lockstep};
use sim_world::World;

use crate::run::config::RunConfig;
use crate::run::result::{Membership, Progress, RunResult, Trajectory};
use crate::run::rows::rows_from_reports;

/// Runs `config` (validated, asynchronous schedule) and its final test; with
/// `record`, every tick's poses of the final test.
pub fn run_stepped(config: &RunConfig, record: bool, progress: &dyn Progress) -> RunResult {
    let started = Instant::now();
    let experiment = config.experiment(&config.name);
    let (world_config, seed) =
        world_from_experiment(&experiment).expect("the world config was validated");
    // The robots of the start; those that may join come in by the script.
    let n = world_config.starters();
    let max = world_config.robots;
    let world = World::new(world_config, seed).expect("the world config was validated");
    let mut s = Stepped {
        agents: Vec::with_capacity(max),
        lockstep: Lockstep::new(world, 1),
        mail: VecDeque::new(),
        books: Books::default(),
        config,
        progress,
        started,
    };
    for r in 0..n as RobotId {
        let cfg =
            AgentConfig::from_experiment(r, &experiment).expect("the experiment was validated");
        let (agent, out) = LockstepAgent::new(cfg);
        s.agents.push(Some(agent));
        s.mail.extend(out.into_iter().map(|o| (r, o)));
        s.lockstep.set_live(r as usize, true);
    }
    s.agents.resize_with(max, || None);
    let total = config.pso.evaluations() + config.final_evaluations as u64;
    progress.start(total, "evaluations");
    let last = config.pso.iterations;
    let mut trajectories: Vec<Trajectory> = Vec::new();
    let mut counted = 0;
    // Evaluations of agent processes that left and were replaced.
    let mut retired = 0;
    loop {
        s.deliver();
        if s.agents
            .iter()
            .flatten()
            .all(|a| a.has_left() || a.learner().is_done())
        {
            break;
        }
        if let Some(r) = s.lockstep.awaited() {
            // The robot that left is due back, or one joins by the script: a
            // new agent brings it.
            let cfg = AgentConfig::from_experiment(r as RobotId, &experiment)
                .expect("the experiment was validated");
            let (agent, out) =
                LockstepAgent::rejoining(cfg, 1).expect("a rejoining learner is infallible");
            if let Some(old) = &s.agents[r] {
                retired += old.learner().swarm().evaluations();
            }
            s.agents[r] = Some(agent);
            s.mail.extend(out.into_iter().map(|o| (r as RobotId, o)));
            s.deliver();
        }
        for obs in s.lockstep.observations() {
            for r in &obs.joined {
                s.books.joined(*r, obs.tick, config, started);
            }
            let Some(agent) = s.agents[obs.robot as usize].as_mut() else {
                continue;
            };
            let out = agent.on_observation(&obs);
            s.mail.extend(out.into_iter().map(|o| (obs.robot, o)));
        }
        s.deliver();
        assert!(
            s.lockstep.ready(),
            "tick {}: robots {:?} did not answer, though every record was delivered",
            s.lockstep.tick(),
            s.lockstep.missing()
        );
        let final_slot = s.lockstep.slot().filter(|slot| slot.iteration > last);
        if let Some(slot) = final_slot.filter(|_| record && driving(&s.agents)) {
            if trajectories
                .last()
                .is_none_or(|t| t.evaluation != slot.slot)
            {
                trajectories.push(Trajectory {
                    evaluation: slot.slot,
                    poses: Vec::new(),
                });
            }
            let t = trajectories.last_mut().expect("just pushed");
            t.poses.push(s.lockstep.world().poses().to_vec());
        }
        if let Advance::Placed(slot) = s.lockstep.advance() {
            if slot.iteration > last {
                progress.advance(1);
            }
        }
        let evaluations: u64 = retired
            + s.agents
                .iter()
                .flatten()
                .map(|a| a.learner().swarm().evaluations())
                .sum::<u64>();
        progress.advance(evaluations.saturating_sub(counted));
        counted = evaluations;
        if let Some(slot) = s.lockstep.slot() {
            progress.world(slot, s.lockstep.world());
        }
    }
    progress.finish();
    let ticks = s.lockstep.tick();
    s.books.result(config, ticks, started, trajectories)
}

/// The world, the agents and the messages between them.
struct Stepped<'a> {
    /// By robot; `None` for a robot that may join and has not.
    agents: Vec<Option<LockstepAgent>>,
    lockstep: Lockstep,
    mail: VecDeque<(RobotId, Outgoing)>,
    books: Books,
    config: &'a RunConfig,
    progress: &'a dyn Progress,
    started: Instant,
}

impl Stepped<'_> {
    /// Delivers every queued message (and those it causes), in order.
    fn deliver(&mut self) {
        while let Some((from, o)) = self.mail.pop_front() {
            let record = match o {
                Outgoing::Command(c) => {
                    self.lockstep.on_command(c);
                    continue;
                }
                Outgoing::Best(b) => Record::Best(b),
                Outgoing::State(st) => Record::State(st),
                Outgoing::Leaving(l) => {
                    let entry = left(&l, self.config, self.started);
                    self.books.membership.push(entry);
                    Record::Leaving(l)
                }
                Outgoing::Joining(j) => {
                    self.lockstep.take_back(j.robot as usize, j.at_tick);
                    continue;
                }
                Outgoing::Report(r) => {
                    let books = &mut self.books;
                    books.reports.push(r);
                    let rows = rows_from_reports(&books.reports, self.config.pso.population);
                    for row in &rows[books.rows_seen.min(rows.len())..] {
                        self.progress.iteration(row);
                    }
                    books.rows_seen = rows.len();
                    continue;
                }
                Outgoing::Final(f) => {
                    self.books.finals.insert(from, f);
                    continue;
                }
                Outgoing::Alarm(a) => {
                    panic!("an agent raised an alarm in a run without faults: {a}")
                }
            };
            // A record goes to every other agent.
            for (r, a) in self.agents.iter_mut().enumerate() {
                let Some(a) = a else { continue };
                if r != from as usize {
                    let out = a.on_record(record.clone());
                    self.mail.extend(out.into_iter().map(|o| (r as RobotId, o)));
                }
            }
        }
    }
}

/// The membership entry of a leave.
fn left(l: &protocol::Leaving, config: &RunConfig, started: Instant) -> Membership {
    Membership {
        event: "leave".into(),
        robot: l.robot,
        tick: l.tick,
        sim_s: l.tick as f64 * config.world.control_period,
        wall_s: Some(started.elapsed().as_secs_f64()),
        particles: l.particles.clone(),
        particles_from: "leave notice".into(),
    }
}

/// Whether any agent is in an evaluation (its robot drives this tick).
fn driving(agents: &[Option<LockstepAgent>]) -> bool {
    agents.iter().flatten().any(|a| a.assignment().is_some())
}

/// What reached the coordinator's side.
#[derive(Default)]
struct Books {
    reports: Vec<IterationReport>,
    finals: BTreeMap<RobotId, FinalReport>,
    rows_seen: usize,
    membership: Vec<Membership>,
}

impl Books {
    /// Robot `r` came back at `tick` (its particles are known at the end).
    fn joined(&mut self, r: RobotId, tick: u64, config: &RunConfig, started: Instant) {
        let seen = self
            .membership
            .iter()
            .any(|m| m.event != "leave" && m.robot == r && m.tick == tick);
        let event = Membership::coming_in(r, config.robots, &self.membership);
        if !seen {
            self.membership.push(Membership {
                event: event.into(),
                robot: r,
                tick,
                sim_s: tick as f64 * config.world.control_period,
                wall_s: Some(started.elapsed().as_secs_f64()),
                particles: Vec::new(),
                particles_from: "none".into(),
            });
        }
    }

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
        let mut membership = self.membership;
        fill_rejoined(&mut membership, &self.finals);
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
            membership,
        }
    }
}

/// Each rejoin's particles, from the final report of the agent that came back.
pub fn fill_rejoined(membership: &mut [Membership], finals: &BTreeMap<RobotId, FinalReport>) {
    for m in membership.iter_mut().filter(|m| m.event != "leave") {
        let back = finals
            .get(&m.robot)
            .and_then(|f| f.rejoined.as_ref())
            .filter(|(tick, _)| *tick == m.tick);
        if let Some((_, ps)) = back {
            m.particles.clone_from(ps);
            m.particles_from = "final report".into();
        }
    }
}
