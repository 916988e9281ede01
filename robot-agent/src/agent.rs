//! [`AgentCore`]: one robot agent of the distributed swarm, sans-IO.
//!
//! It holds this robot's share of the swarm, walks its evaluation slots, runs the
//! controller of the evaluation in progress on each observation, and answers every
//! observation with exactly one [`Command`] whose [`Intent`] drives the world's
//! lockstep (see `sim_world::lockstep`). It trades personal bests and particle
//! states with the other agents, adopts the particles of a dead agent (the next
//! live agent in ring order takes them from their last published state), and at
//! the end runs the final test of the best personal best of the whole population.
//!
//! The zenoh edge of the `robot-agent` binary only moves these values on and off
//! the bus; a driver in one process can run the same cores and must get the local
//! driver's result bit for bit.

use std::collections::BTreeMap;

use protocol::{
    Command, FinalReport, Intent, IterationReport, Observation, ParticleBest, ParticleId,
    ParticleState, RobotId, SlotId,
};
use serde::{Deserialize, Serialize};

use crate::swarm::{block, slots_per_phase, Input, Job, Output};
use crate::{Evaluation, FitnessConfig, PsoParams, Swarm};

/// What an agent needs to know of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    /// This robot.
    pub robot: RobotId,
    /// Robots in the run.
    pub robots: u16,
    /// Run seed.
    pub seed: u64,
    /// Optimiser parameters (validated).
    pub pso: PsoParams,
    /// Ticks of one learning evaluation.
    pub eval_ticks: u64,
    /// Final-test evaluations.
    pub final_evaluations: u32,
    /// Ticks of one final-test evaluation.
    pub final_ticks: u64,
    /// Top wheel speed, m/s.
    pub max_wheel_speed: f64,
    /// How the fitness is computed.
    pub fitness: FitnessConfig,
}

/// The agents' section of an experiment ([`protocol::Experiment::agent`]): what
/// learning needs beyond the typed fields of the contract.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningConfig {
    /// Optimiser parameters.
    pub pso: PsoParams,
    /// How the fitness is computed.
    #[serde(default)]
    pub fitness: FitnessConfig,
    /// Top wheel speed of the robots, m/s: the controller's output scale.
    pub max_wheel_speed: f64,
}

impl LearningConfig {
    /// The section as handed out (TOML).
    pub fn to_section(&self) -> String {
        toml::to_string(self).expect("a learning configuration encodes as TOML")
    }

    /// Parses a section (unknown fields refused).
    pub fn from_section(text: &str) -> Result<LearningConfig, ExperimentError> {
        toml::from_str(text).map_err(|e| ExperimentError {
            field: "agent".into(),
            problem: format!("cannot be read: {}", e.message()),
        })
    }
}

/// An experiment this agent cannot run, naming the field at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("experiment: `{field}` {problem}")]
pub struct ExperimentError {
    /// The field, dotted (`agent.pso.population`, `robots`).
    pub field: String,
    /// What is wrong with it.
    pub problem: String,
}

impl AgentConfig {
    /// The configuration of robot `robot` in the experiment handed out by the
    /// coordinator: its own section, checked against the typed fields.
    pub fn from_experiment(
        robot: RobotId,
        e: &protocol::Experiment,
    ) -> Result<AgentConfig, ExperimentError> {
        let bad = |field: &str, problem: String| {
            Err(ExperimentError {
                field: field.into(),
                problem,
            })
        };
        let v = LearningConfig::from_section(&e.agent)?;
        if let Err(err) = v.pso.validate() {
            return bad(&format!("agent.pso.{}", err.field), err.problem);
        }
        let l = &e.limits;
        for (field, ours, theirs) in [
            ("population", v.pso.population as u64, l.population as u64),
            ("iterations", v.pso.iterations as u64, l.iterations as u64),
            ("dim", v.pso.dim as u64, l.dim as u64),
        ] {
            if ours != theirs {
                return bad(
                    &format!("agent.pso.{field}"),
                    format!("is {ours} but the experiment's limits say {theirs}"),
                );
            }
        }
        if robot >= e.robots {
            return bad(
                "robots",
                format!(
                    "is {}, so there is no robot {robot} (ids 0..{})",
                    e.robots,
                    e.robots.saturating_sub(1)
                ),
            );
        }
        if v.max_wheel_speed != l.max_wheel_speed {
            return bad(
                "agent.max_wheel_speed",
                format!(
                    "is {} but the experiment's limits say {}",
                    v.max_wheel_speed, l.max_wheel_speed
                ),
            );
        }
        Ok(AgentConfig {
            robot,
            robots: e.robots,
            seed: e.seed,
            pso: v.pso,
            eval_ticks: e.eval_ticks,
            final_evaluations: e.final_evaluations,
            final_ticks: e.final_ticks,
            max_wheel_speed: v.max_wheel_speed,
            fitness: v.fitness,
        })
    }
}

/// What the agent sends.
#[derive(Debug, Clone, PartialEq)]
pub enum Outgoing {
    /// To the world: the answer to an observation.
    Command(Command),
    /// To every agent: a personal best.
    Best(ParticleBest),
    /// To every agent: a particle state, for adoption.
    State(ParticleState),
    /// To the coordinator: an iteration finished.
    Report(IterationReport),
    /// To the coordinator: the run is over for this agent.
    Final(FinalReport),
    /// To the operator: something went wrong that loses work (an adoption
    /// refused); the edge logs it as an error.
    Alarm(String),
}

#[derive(Debug, Clone)]
struct Running {
    slot: SlotId,
    epoch: u64,
    /// The learning job, or `None` for a final-test evaluation.
    job: Option<Job>,
    eval: Evaluation,
    ticks: u64,
    total: u64,
}

/// One agent.
#[derive(Debug, Clone)]
pub struct AgentCore {
    cfg: AgentConfig,
    swarm: Swarm,
    queue: BTreeMap<(u32, u32), Job>,
    current: Option<Running>,
    /// The last intent sent, to know that a placement was ours.
    asked: Option<SlotId>,
    /// Latest personal best of every particle, own and peers'.
    bests: BTreeMap<ParticleId, ParticleBest>,
    /// Latest state of every particle, own and peers'.
    states: BTreeMap<ParticleId, ParticleState>,
    /// Which robot holds each particle.
    holder: Vec<RobotId>,
    live: Vec<bool>,
    best: Option<ParticleBest>,
    final_values: Vec<f64>,
    reported: bool,
    rejected: u64,
    /// The last command sent and the (epoch, tick) it answered.
    last: Option<((u64, u64), Command)>,
}

impl AgentCore {
    /// The agent of `cfg.robot`, with the jobs of iteration 1 queued.
    pub fn new(cfg: AgentConfig) -> (AgentCore, Vec<Outgoing>) {
        let n = cfg.robots as u32;
        let np = cfg.pso.population;
        let k = slots_per_phase(np, n);
        let swarm = Swarm::new(cfg.pso.clone(), cfg.seed, block(np, n, cfg.robot as u32), k);
        let holder = (0..np).map(|p| (p / k) as RobotId).collect();
        let mut core = AgentCore {
            live: vec![true; cfg.robots as usize],
            cfg,
            swarm,
            queue: BTreeMap::new(),
            current: None,
            asked: None,
            bests: BTreeMap::new(),
            states: BTreeMap::new(),
            holder,
            best: None,
            final_values: Vec::new(),
            reported: false,
            rejected: 0,
            last: None,
        };
        let start = core.swarm.start();
        let out = core.process(start);
        (core, out)
    }

    /// The swarm share this agent holds.
    pub fn swarm(&self) -> &Swarm {
        &self.swarm
    }

    /// Whether the agent has finished the run and sent its final report.
    pub fn is_done(&self) -> bool {
        self.reported
    }

    /// Inputs the swarm refused (counted, never applied).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    fn process(&mut self, outputs: Vec<Output>) -> Vec<Outgoing> {
        let mut out = Vec::new();
        for o in outputs {
            match o {
                Output::StartEvaluation(job) => {
                    self.queue.insert((job.iteration, job.slot), job);
                }
                Output::PublishBest(b) => {
                    self.bests.insert(b.particle, b.clone());
                    out.push(Outgoing::Best(b));
                }
                Output::PublishState(s) => {
                    self.states.insert(s.particle, s.clone());
                    out.push(Outgoing::State(s));
                }
                Output::IterationDone(sum) => out.push(Outgoing::Report(IterationReport {
                    robot: self.cfg.robot,
                    iteration: sum.iteration,
                    evaluations: sum.evaluations,
                    particles: sum.particles,
                })),
                Output::Finished => {}
                Output::AdoptedStale {
                    particle,
                    iteration,
                    now,
                } => out.push(Outgoing::Alarm(format!(
                    "adopted particle {particle} from its state after iteration {iteration} \
                     while this agent is in iteration {now}: carried on from there, so this run \
                     differs from an undisturbed one"
                ))),
            }
        }
        out
    }

    fn feed(&mut self, input: Input) -> Vec<Outgoing> {
        match self.swarm.handle(input) {
            Ok(outputs) => self.process(outputs),
            Err(_) => {
                self.rejected += 1;
                Vec::new()
            }
        }
    }

    /// A personal best from another agent.
    pub fn on_best(&mut self, best: ParticleBest) -> Vec<Outgoing> {
        let newer = self
            .bests
            .get(&best.particle)
            .is_none_or(|b| b.iteration < best.iteration);
        if newer {
            self.bests.insert(best.particle, best.clone());
        }
        self.feed(Input::PeerBest(best))
    }

    /// A particle state from another agent.
    pub fn on_state(&mut self, state: ParticleState) {
        let newer = self
            .states
            .get(&state.particle)
            .is_none_or(|s| s.iteration < state.iteration);
        if newer {
            self.states.insert(state.particle, state);
        }
    }

    /// Another agent died: its particles go to the next live agent in ring order;
    /// if that is this one, it adopts them.
    pub fn on_agent_lost(&mut self, robot: RobotId) -> Vec<Outgoing> {
        let r = robot as usize;
        if r >= self.live.len() || !self.live[r] || robot == self.cfg.robot {
            return Vec::new();
        }
        self.live[r] = false;
        let n = self.live.len();
        // The next live agent in ring order that holds particles: its block is the
        // ring neighbour of the dead one's, so it is at most one iteration apart.
        // (An agent holding none has raced through its empty iterations.)
        let holds = |a: usize| self.holder.iter().any(|h| *h as usize == a);
        let ring = (1..n).map(|i| (r + i) % n).filter(|a| self.live[*a]);
        let Some(adopter) = ring
            .clone()
            .find(|a| holds(*a))
            .or_else(|| ring.clone().next())
        else {
            return Vec::new();
        };
        let orphans: Vec<ParticleId> = (0..self.holder.len() as u32)
            .filter(|p| self.holder[*p as usize] == robot)
            .collect();
        for p in &orphans {
            self.holder[*p as usize] = adopter as RobotId;
        }
        if adopter != self.cfg.robot as usize || orphans.is_empty() {
            return Vec::new();
        }
        let states = orphans
            .iter()
            .map(|p| (*p, self.states.get(p).cloned()))
            .collect();
        match self.swarm.handle(Input::Adopt(states)) {
            Ok(outputs) => self.process(outputs),
            Err(e) => {
                self.rejected += 1;
                vec![Outgoing::Alarm(format!(
                    "could not adopt particles {orphans:?} of agent {robot}: {e}; they are lost to the run"
                ))]
            }
        }
    }

    /// The best personal best of the whole population after the last iteration,
    /// once every particle's is known; ties go to the lowest id.
    fn final_best(&mut self) -> Option<ParticleBest> {
        if self.best.is_none() {
            let last = self.cfg.pso.iterations;
            let complete = self.bests.len() == self.cfg.pso.population as usize
                && self.bests.values().all(|b| b.iteration == last);
            if complete {
                let mut best: Option<&ParticleBest> = None;
                for b in self.bests.values() {
                    if best.is_none_or(|x| b.fitness > x.fitness) {
                        best = Some(b);
                    }
                }
                self.best = best.cloned();
            }
        }
        self.best.clone()
    }

    /// What to ask of the world when no evaluation is in progress.
    fn intent(&mut self) -> Intent {
        if let Some(((iteration, slot), _)) = self.queue.first_key_value() {
            return Intent::Place(SlotId {
                iteration: *iteration,
                slot: *slot,
            });
        }
        let last = self.cfg.pso.iterations;
        if !self.swarm.is_finished() {
            return Intent::Wait {
                next: SlotId {
                    iteration: self.swarm.iteration() + 1,
                    slot: 0,
                },
            };
        }
        let next_final = SlotId::final_test(last, self.final_values.len() as u32);
        if self.final_best().is_none() {
            return Intent::Wait { next: next_final };
        }
        if (self.final_values.len() as u32) < self.cfg.final_evaluations {
            return Intent::Place(next_final);
        }
        Intent::Done
    }

    /// Answers one observation: exactly one command, plus what to publish. An
    /// observation seen before (the world sends it again when an answer is late)
    /// gets the same command again and changes nothing.
    pub fn on_observation(&mut self, obs: &Observation) -> Vec<Outgoing> {
        if let Some((seen, cmd)) = &self.last {
            if *seen == (obs.epoch, obs.tick) {
                return vec![Outgoing::Command(cmd.clone())];
            }
        }
        let out = self.answer(obs);
        if let Some(Outgoing::Command(c)) = out.iter().find(|o| matches!(o, Outgoing::Command(_))) {
            self.last = Some(((obs.epoch, obs.tick), c.clone()));
        }
        out
    }

    fn answer(&mut self, obs: &Observation) -> Vec<Outgoing> {
        let mut out = Vec::new();
        if let Some(run) = &mut self.current {
            if obs.slot == Some(run.slot) && obs.epoch == run.epoch {
                let (left, right) = run.eval.tick(&obs.readings, obs.wheel_speeds);
                run.ticks += 1;
                let finished = run.ticks >= run.total;
                out.push(self.command(obs, left, right, Intent::Drive));
                if finished {
                    out.extend(self.finish_evaluation());
                }
                return out;
            }
            // The world restarted or moved on under us: redo this evaluation.
            let run = self.current.take().expect("checked above");
            if let Some(job) = run.job {
                self.queue.insert((job.iteration, job.slot), job);
            }
        }
        let intent = self.intent();
        if let Intent::Place(s) = intent {
            if obs.slot == Some(s) && self.asked == Some(s) {
                // Our slot has just been placed: start it with these readings.
                let (weights, job, total) = match self.queue.remove(&(s.iteration, s.slot)) {
                    Some(job) => (job.weights.clone(), Some(job), self.cfg.eval_ticks),
                    None => (
                        self.best
                            .as_ref()
                            .expect("final slots need the best")
                            .position
                            .clone(),
                        None,
                        self.cfg.final_ticks,
                    ),
                };
                let mut eval =
                    Evaluation::new(&weights, self.cfg.max_wheel_speed, self.cfg.fitness);
                let (left, right) = eval.tick(&obs.readings, obs.wheel_speeds);
                self.current = Some(Running {
                    slot: s,
                    epoch: obs.epoch,
                    job,
                    eval,
                    ticks: 1,
                    total,
                });
                self.asked = None;
                out.push(self.command(obs, left, right, Intent::Drive));
                if total <= 1 {
                    out.extend(self.finish_evaluation());
                }
                return out;
            }
        }
        self.asked = match intent {
            Intent::Place(s) => Some(s),
            _ => None,
        };
        if intent == Intent::Done && !self.reported {
            self.reported = true;
            out.push(Outgoing::Final(self.final_report()));
        }
        out.insert(0, self.command(obs, 0.0, 0.0, intent));
        out
    }

    fn command(&self, obs: &Observation, left: f64, right: f64, intent: Intent) -> Outgoing {
        Outgoing::Command(Command {
            tick: obs.tick,
            robot: self.cfg.robot,
            left,
            right,
            intent,
        })
    }

    fn finish_evaluation(&mut self) -> Vec<Outgoing> {
        let run = self.current.take().expect("an evaluation is in progress");
        let fitness = run.eval.fitness();
        match run.job {
            Some(job) => self.feed(Input::EvaluationDone {
                iteration: job.iteration,
                slot: job.slot,
                fitness,
            }),
            None => {
                self.final_values.push(fitness);
                Vec::new()
            }
        }
    }

    fn final_report(&self) -> FinalReport {
        let best = self.best.clone().expect("the final test ran with a best");
        FinalReport {
            robot: self.cfg.robot,
            best_particle: best.particle,
            best_fitness: best.fitness,
            best_evaluations: best.evaluations,
            best_weights: best.position,
            final_fitness: self.final_values.clone(),
            particles: self.swarm.particles().map(|p| p.id).collect(),
            evaluations: self.swarm.evaluations(),
            bests_used: self.swarm.bests_used(),
            dropped: self.rejected,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(robot: RobotId, robots: u16) -> AgentConfig {
        AgentConfig {
            robot,
            robots,
            seed: 3,
            pso: PsoParams {
                population: 2 * robots as u32,
                iterations: 2,
                reevals: 1,
                ..PsoParams::obstacle_avoidance()
            },
            eval_ticks: 4,
            final_evaluations: 2,
            final_ticks: 3,
            max_wheel_speed: 0.25,
            fitness: FitnessConfig::default(),
        }
    }

    fn obs(tick: u64, epoch: u64, slot: Option<SlotId>) -> Observation {
        Observation {
            tick,
            robot: 0,
            epoch,
            slot,
            readings: [50.0; 9],
            wheel_speeds: [0.1, 0.1],
        }
    }

    fn command(out: &[Outgoing]) -> Command {
        out.iter()
            .find_map(|o| match o {
                Outgoing::Command(c) => Some(c.clone()),
                _ => None,
            })
            .expect("every observation gets a command")
    }

    /// Plays a world for a lone agent: places each slot it asks for, counts the
    /// ticks it drives, until it says Done.
    fn play(core: &mut AgentCore, epoch: u64) -> (u64, Vec<Outgoing>) {
        let (mut slot, mut driven, mut all) = (None, 0, Vec::new());
        for tick in 0..10_000 {
            let out = core.on_observation(&obs(tick, epoch, slot));
            let c = command(&out);
            assert_eq!(c.tick, tick);
            all.extend(out);
            match c.intent {
                Intent::Place(s) => slot = Some(s),
                Intent::Drive => driven += 1,
                Intent::Done => return (driven, all),
                Intent::Wait { .. } => {}
            }
        }
        panic!("no end");
    }

    #[test]
    fn a_lone_agent_runs_every_evaluation_then_the_final_test_then_is_done() {
        let (mut core, _) = AgentCore::new(config(0, 1));
        let (driven, out) = play(&mut core, 1);
        // Np 2 × Ni 2 × (Nre + 1) evaluations of 4 ticks, then 2 of 3 ticks.
        assert_eq!(driven, 2 * 2 * 2 * 4 + 2 * 3);
        assert!(core.is_done());
        let fin = out
            .iter()
            .find_map(|o| match o {
                Outgoing::Final(f) => Some(f.clone()),
                _ => None,
            })
            .expect("a final report");
        assert_eq!(fin.final_fitness.len(), 2);
        assert_eq!(fin.evaluations, 8);
        assert_eq!(fin.particles, vec![0, 1]);
        let reports = out
            .iter()
            .filter(|o| matches!(o, Outgoing::Report(_)))
            .count();
        assert_eq!(reports, 2);
    }

    #[test]
    fn an_observation_seen_before_gets_the_same_command_and_changes_nothing() {
        let (mut core, _) = AgentCore::new(config(0, 1));
        let first = command(&core.on_observation(&obs(0, 1, None)));
        let Intent::Place(s) = first.intent else {
            panic!("{first:?}")
        };
        let drive = command(&core.on_observation(&obs(1, 1, Some(s))));
        assert_eq!(drive.intent, Intent::Drive);
        let again = core.on_observation(&obs(1, 1, Some(s)));
        assert_eq!(again, vec![Outgoing::Command(drive)]);
    }

    #[test]
    fn a_new_epoch_redoes_the_evaluation_in_flight() {
        let (mut a, _) = AgentCore::new(config(0, 1));
        let (mut b, _) = AgentCore::new(config(0, 1));
        // `a` starts its first evaluation, then its world restarts (epoch 2).
        let Intent::Place(s) = command(&a.on_observation(&obs(0, 1, None))).intent else {
            panic!()
        };
        a.on_observation(&obs(1, 1, Some(s)));
        a.on_observation(&obs(2, 1, Some(s)));
        assert_eq!(
            command(&a.on_observation(&obs(0, 2, None))).intent,
            Intent::Place(s)
        );
        // From there it does what an undisturbed agent does.
        let (_, out_a) = play(&mut a, 2);
        let (_, out_b) = play(&mut b, 1);
        let finals = |out: &[Outgoing]| {
            out.iter()
                .filter_map(|o| match o {
                    Outgoing::Final(f) => Some(f.clone()),
                    _ => None,
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(finals(&out_a), finals(&out_b));
    }

    #[test]
    fn the_next_live_agent_in_ring_order_adopts_a_dead_agents_particles() {
        let (mut a0, _) = AgentCore::new(config(0, 3));
        let (mut a2, _) = AgentCore::new(config(2, 3));
        // Agent 1 dies: agent 2 is next in ring order and adopts particles 2 and 3.
        assert!(a0.on_agent_lost(1).is_empty());
        a2.on_agent_lost(1);
        let held = |c: &AgentCore| c.swarm().particles().map(|p| p.id).collect::<Vec<_>>();
        assert_eq!(held(&a0), vec![0, 1]);
        assert_eq!(held(&a2), vec![2, 3, 4, 5]);
        // Then agent 2 dies: agent 0 takes every particle agent 2 held.
        a0.on_agent_lost(2);
        assert_eq!(held(&a0), (0..6).collect::<Vec<_>>());
        // A death heard twice changes nothing.
        assert!(a0.on_agent_lost(2).is_empty());
    }
}
