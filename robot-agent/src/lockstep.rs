//! [`LockstepAgent`]: the body adapter of a [`Learner`] in the lockstep of a
//! simulated world, sans-IO: it runs the controller of the evaluation in
//! progress on each observation, and answers every observation with exactly one
//! [`Command`] whose [`Intent`] drives the world's lockstep (see
//! `sim_world::lockstep`). [`crate::realtime::RealtimeAgent`] is the other
//! adapter, for a real body on the wall clock.
//!
//! The zenoh edge of the `robot-agent` binary only moves these values on and off
//! the bus; a driver in one process can run the same agents and must get the
//! local driver's result bit for bit.

use std::collections::BTreeMap;

use protocol::{Command, Intent, Observation, ParticleBest, RobotId, ScheduleStats, SlotId};

use crate::config::AgentConfig;
use crate::evaluation::Evaluation;
use crate::learner::{Assignment, Learner, Next, Outgoing};
use crate::swarm::Schedule;

#[derive(Debug, Clone)]
struct Running {
    epoch: u64,
    assignment: Assignment,
    eval: Evaluation,
    ticks: u64,
}

/// The records of the asynchronous schedule on their way into the learner: a
/// peer's record counts from the world tick after the one it was published at
/// (SPEC §9.1), which the world tells in each observation
/// ([`Observation::records`]). Records that arrive early wait here; an
/// observation that counts a record not yet arrived waits for it. So every
/// agent takes the same records at the same tick whatever the bus does.
#[derive(Debug, Clone, Default)]
struct Gate {
    /// Records received and not yet taken, by (publisher, number).
    pending: BTreeMap<(RobotId, u32), ParticleBest>,
    /// Per robot, the number of its records taken so far.
    taken: Vec<u32>,
    /// An observation that counts records not arrived yet.
    deferred: Option<Observation>,
}

/// One agent in the lockstep of `sim-world`: the body adapter that maps a
/// [`Learner`] onto the world's vocabulary (Place, Start, Wait, Drive, Done).
#[derive(Debug, Clone)]
pub struct LockstepAgent {
    learner: Learner,
    current: Option<Running>,
    /// The last intent sent, to know that a placement was ours.
    asked: Option<SlotId>,
    /// The last command sent and the (epoch, tick) it answered.
    last: Option<((u64, u64), Command)>,
    gate: Gate,
    /// How the schedule goes, counted in the ticks this agent answered.
    stats: ScheduleStats,
    /// Ticks answered (over every world), for `stats`.
    ticks: u64,
}

impl LockstepAgent {
    /// The agent of `cfg.robot`, with the jobs of iteration 1 queued.
    pub fn new(cfg: AgentConfig) -> (LockstepAgent, Vec<Outgoing>) {
        let robots = cfg.robots as usize;
        let (learner, out) = Learner::new(cfg);
        let agent = LockstepAgent {
            learner,
            current: None,
            asked: None,
            last: None,
            gate: Gate {
                taken: vec![0; robots],
                ..Gate::default()
            },
            stats: ScheduleStats::default(),
            ticks: 0,
        };
        (agent, out)
    }

    /// The learning inside.
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// The learning inside, for the messages of the other agents.
    pub fn learner_mut(&mut self) -> &mut Learner {
        &mut self.learner
    }

    /// The evaluation in progress.
    pub fn assignment(&self) -> Option<&Assignment> {
        self.current.as_ref().map(|r| &r.assignment)
    }

    /// A personal best from another agent. A record of the asynchronous
    /// schedule waits until the world says it counts; if an observation was
    /// waiting for it, that observation is answered now.
    pub fn on_best(&mut self, best: ParticleBest) -> Vec<Outgoing> {
        let me = self.learner.config().robot;
        if best.seq == 0 {
            return self.learner.on_best(best);
        }
        let from = best.from as usize;
        if best.from == me || self.gate.taken.get(from).is_none_or(|t| best.seq <= *t) {
            // Our own, or one taken already.
            return Vec::new();
        }
        self.gate
            .pending
            .entry((best.from, best.seq))
            .or_insert(best);
        match self.gate.deferred.take() {
            Some(obs) => self.on_observation(&obs),
            None => Vec::new(),
        }
    }

    /// What to ask of the world when no evaluation is in progress: the next
    /// evaluation's slot, placed for every robot at once (the synchronous
    /// schedule and every final test) or for this robot alone (a learning
    /// evaluation in the asynchronous schedule).
    fn intent(&mut self) -> Intent {
        let asynchronous = self.learner.config().pso.schedule == Schedule::Asynchronous;
        let last = self.learner.config().pso.iterations;
        match self.learner.what_next() {
            Next::Evaluate(s) if asynchronous && s.iteration <= last => Intent::Start(s),
            Next::Evaluate(s) => Intent::Place(s),
            Next::Wait { next } => Intent::Wait { next },
            Next::Done => Intent::Done,
        }
    }

    /// Answers one observation: exactly one command, plus what to publish. An
    /// observation seen before (the world sends it again when an answer is late)
    /// gets the same command again and changes nothing. One that counts
    /// records of the asynchronous schedule not arrived yet gets no answer until
    /// they are in ([`LockstepAgent::on_best`] answers it).
    pub fn on_observation(&mut self, obs: &Observation) -> Vec<Outgoing> {
        if let Some((seen, cmd)) = &self.last {
            if *seen == (obs.epoch, obs.tick) {
                return vec![Outgoing::Command(cmd.clone())];
            }
        }
        let mut out = match self.take_records(obs) {
            Some(out) => out,
            None => {
                self.gate.deferred = Some(obs.clone());
                return Vec::new();
            }
        };
        let learning = !self.learner.swarm().is_finished();
        out.extend(self.answer(obs));
        let records = self.learner.published();
        let mut command = None;
        for o in out.iter_mut() {
            if let Outgoing::Command(c) = o {
                c.records = records;
                command = Some(c.clone());
            }
        }
        if let Some(c) = command {
            if learning {
                self.count_tick(obs, &c);
            }
            self.last = Some(((obs.epoch, obs.tick), c));
        }
        out
    }

    /// The records `obs` counts, handed to the learner in (publisher, number)
    /// order; `None` if one of a live agent's has not arrived yet.
    fn take_records(&mut self, obs: &Observation) -> Option<Vec<Outgoing>> {
        let me = self.learner.config().robot as usize;
        let complete = obs.records.iter().enumerate().all(|(r, count)| {
            let taken = self.gate.taken.get(r).copied().unwrap_or(0);
            r == me
                || !self.learner.is_live(r as RobotId)
                || (taken + 1..=*count)
                    .all(|seq| self.gate.pending.contains_key(&(r as RobotId, seq)))
        });
        if !complete {
            return None;
        }
        let mut out = Vec::new();
        for (r, count) in obs.records.iter().enumerate() {
            if r == me || r >= self.gate.taken.len() {
                continue;
            }
            let upto = (*count).max(self.gate.taken[r]);
            let ready: Vec<(RobotId, u32)> = self
                .gate
                .pending
                .range((r as RobotId, 0)..=(r as RobotId, upto))
                .map(|(k, _)| *k)
                .collect();
            for key in ready {
                let best = self.gate.pending.remove(&key).expect("listed");
                self.gate.taken[r] = self.gate.taken[r].max(key.1);
                out.extend(self.learner.on_best(best));
            }
        }
        Some(out)
    }

    /// Counts one learning tick: driving, pausing before an evaluation, or
    /// standing still with nothing to do (idle); when the last learning
    /// evaluation ends, the learning's length.
    fn count_tick(&mut self, obs: &Observation, c: &Command) {
        self.ticks += 1;
        if c.intent != Intent::Drive {
            if obs.pausing {
                self.stats.pause_ticks += 1;
            } else {
                self.stats.idle_ticks += 1;
            }
        }
        if self.learner.swarm().is_finished() {
            self.stats.learning_ticks = self.ticks;
        }
    }

    /// How the schedule went so far.
    pub fn schedule_stats(&self) -> ScheduleStats {
        let mut s = self.stats.clone();
        if !self.learner.swarm().is_finished() {
            s.learning_ticks = self.ticks;
        }
        s.staleness = self.learner.swarm().staleness().to_vec();
        s
    }

    fn answer(&mut self, obs: &Observation) -> Vec<Outgoing> {
        let mut out = Vec::new();
        if let Some(run) = &mut self.current {
            if obs.slot == Some(run.assignment.slot) && obs.epoch == run.epoch {
                let (left, right) = run.eval.tick(&obs.readings, obs.wheel_speeds);
                run.ticks += 1;
                let finished = run.ticks >= run.assignment.ticks;
                out.push(self.command(obs, left, right, Intent::Drive));
                if finished {
                    out.extend(self.finish_evaluation());
                }
                return out;
            }
            // The world restarted or moved on under us: redo this evaluation.
            let run = self.current.take().expect("checked above");
            self.learner.abandon(run.assignment);
        }
        // The slot asked for has just been placed: start it with these readings
        // (even if something came in since that would come first: the robot is
        // placed for this one).
        let placed = self
            .asked
            .filter(|s| obs.slot == Some(*s))
            .and_then(|s| self.learner.start(s));
        if let Some(assignment) = placed {
            let mut eval = self.learner.evaluation(&assignment);
            let (left, right) = eval.tick(&obs.readings, obs.wheel_speeds);
            let total = assignment.ticks;
            self.current = Some(Running {
                epoch: obs.epoch,
                assignment,
                eval,
                ticks: 1,
            });
            self.asked = None;
            out.push(self.command(obs, left, right, Intent::Drive));
            if total <= 1 {
                out.extend(self.finish_evaluation());
            }
            return out;
        }
        let intent = self.intent();
        self.asked = match intent {
            Intent::Place(s) | Intent::Start(s) => Some(s),
            _ => None,
        };
        if intent == Intent::Done {
            let stats = self.schedule_stats();
            out.extend(self.learner.report(stats));
        }
        out.insert(0, self.command(obs, 0.0, 0.0, intent));
        out
    }

    fn command(&self, obs: &Observation, left: f64, right: f64, intent: Intent) -> Outgoing {
        Outgoing::Command(Command {
            tick: obs.tick,
            robot: self.learner.config().robot,
            left,
            right,
            intent,
            records: 0,
        })
    }

    fn finish_evaluation(&mut self) -> Vec<Outgoing> {
        let run = self.current.take().expect("an evaluation is in progress");
        let fitness = run.eval.fitness();
        self.learner.finish(run.assignment, fitness)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{FitnessConfig, PsoParams};
    use protocol::RobotId;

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
            sensors: 9,
            control_period_s: 0.032,
            body: Default::default(),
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
            pausing: false,
            records: Vec::new(),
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
    fn play(core: &mut LockstepAgent, epoch: u64) -> (u64, Vec<Outgoing>) {
        let (mut slot, mut driven, mut all) = (None, 0, Vec::new());
        for tick in 0..10_000 {
            let out = core.on_observation(&obs(tick, epoch, slot));
            let c = command(&out);
            assert_eq!(c.tick, tick);
            all.extend(out);
            match c.intent {
                Intent::Place(s) | Intent::Start(s) => slot = Some(s),
                Intent::Drive => driven += 1,
                Intent::Done => return (driven, all),
                Intent::Wait { .. } => {}
            }
        }
        panic!("no end");
    }

    #[test]
    fn a_lone_agent_runs_every_evaluation_then_the_final_test_then_is_done() {
        let (mut core, _) = LockstepAgent::new(config(0, 1));
        let (driven, out) = play(&mut core, 1);
        // Np 2 × Ni 2 × (Nre + 1) evaluations of 4 ticks, then 2 of 3 ticks.
        assert_eq!(driven, 2 * 2 * 2 * 4 + 2 * 3);
        assert!(core.learner().is_done());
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
        let (mut core, _) = LockstepAgent::new(config(0, 1));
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
        let (mut a, _) = LockstepAgent::new(config(0, 1));
        let (mut b, _) = LockstepAgent::new(config(0, 1));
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
        // From there it does what an undisturbed agent does (in three more
        // ticks: the ones of the evaluation redone).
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
        let (mut fa, fb) = (finals(&out_a), finals(&out_b));
        assert_eq!(
            fa[0].schedule.learning_ticks,
            fb[0].schedule.learning_ticks + 3
        );
        fa[0].schedule = fb[0].schedule.clone();
        assert_eq!(fa, fb);
    }

    #[test]
    fn the_next_live_agent_in_ring_order_adopts_a_dead_agents_particles() {
        let (mut a0, _) = LockstepAgent::new(config(0, 3));
        let (mut a2, _) = LockstepAgent::new(config(2, 3));
        // Agent 1 dies: agent 2 is next in ring order and adopts particles 2 and 3.
        assert!(a0.learner_mut().on_agent_lost(1).is_empty());
        a2.learner_mut().on_agent_lost(1);
        let held = |c: &LockstepAgent| {
            c.learner()
                .swarm()
                .particles()
                .map(|p| p.id)
                .collect::<Vec<_>>()
        };
        assert_eq!(held(&a0), vec![0, 1]);
        assert_eq!(held(&a2), vec![2, 3, 4, 5]);
        // Then agent 2 dies: agent 0 takes every particle agent 2 held.
        a0.learner_mut().on_agent_lost(2);
        assert_eq!(held(&a0), (0..6).collect::<Vec<_>>());
        // A death heard twice changes nothing.
        assert!(a0.learner_mut().on_agent_lost(2).is_empty());
    }
}
