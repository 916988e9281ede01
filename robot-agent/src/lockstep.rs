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

use protocol::{
    Command, Intent, Leaving, Observation, ParticleBest, ParticleState, RobotId, ScheduleStats,
    SlotId,
};

use crate::config::{AgentConfig, ExperimentError};
use crate::evaluation::Evaluation;
use crate::learner::{Assignment, Learner, Next, Outgoing};
use crate::swarm::{Schedule, Topology};

#[derive(Debug, Clone)]
struct Running {
    epoch: u64,
    assignment: Assignment,
    eval: Evaluation,
    ticks: u64,
}

/// A numbered record of the asynchronous schedule from another agent.
#[derive(Debug, Clone)]
pub enum Record {
    /// A personal best.
    Best(ParticleBest),
    /// A particle's state (for adoption, or handed back).
    State(ParticleState),
    /// A planned leave.
    Leaving(Leaving),
}

impl Record {
    /// Its publisher and number.
    fn key(&self) -> (RobotId, u32) {
        match self {
            Record::Best(b) => (b.from, b.seq),
            Record::State(s) => (s.from, s.seq),
            Record::Leaving(l) => (l.robot, l.seq),
        }
    }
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
    pending: BTreeMap<(RobotId, u32), Record>,
    /// Per robot, the number of its records taken so far; `None` until the
    /// first observation of an agent that came back into a run in progress
    /// (it takes the records counted from then on).
    taken: Option<Vec<u32>>,
    /// An observation that counts records not arrived yet.
    deferred: Option<Observation>,
    /// Whom this robot's radio heard at the last tick answered
    /// ([`Observation::hears`]), when the run's neighbours are by radio
    /// range: the records counted at this tick were published at that one,
    /// and only the bests of these robots reach this one.
    hears: Option<Vec<RobotId>>,
}

/// One agent in the lockstep of `sim-world`: the body adapter that maps a
/// [`Learner`] onto the world's vocabulary (Place, Start, Wait, Drive, Done,
/// Leave).
#[derive(Debug, Clone)]
pub struct LockstepAgent {
    learner: Learner,
    current: Option<Running>,
    /// The last intent sent, to know that a placement was ours.
    asked: Option<SlotId>,
    /// The last command sent and the (epoch, tick) it answered.
    last: Option<((u64, u64), Command)>,
    /// The newest (epoch, tick) answered since the world was last seen to go:
    /// an observation from before it (a late copy, or a forgery) is dropped.
    newest: Option<(u64, u64)>,
    /// Observations dropped for being older than `newest`.
    stale: u64,
    gate: Gate,
    /// How the schedule goes, counted in the ticks this agent answered.
    stats: ScheduleStats,
    /// Ticks answered (over every world), for `stats`.
    ticks: u64,
    /// A planned leave asked for (SIGTERM): at the next observation.
    leave_asked: bool,
    /// The agent has left the run: it answers nothing any more.
    left: bool,
}

impl LockstepAgent {
    /// The agent of `cfg.robot`, with the jobs of iteration 1 queued.
    pub fn new(cfg: AgentConfig) -> (LockstepAgent, Vec<Outgoing>) {
        let robots = cfg.max_robots() as usize;
        let (learner, out) = Learner::new(cfg);
        let mut agent = LockstepAgent::around(learner);
        agent.gate.taken = Some(vec![0; robots]);
        (agent, out)
    }

    /// A new agent of `cfg.robot` bringing its robot back into a run in
    /// progress (SPEC §9.3, in either schedule), with its notice
    /// (`process` tells this process from the one before it). The world puts
    /// the robot back; the agents holding its particles hand them back.
    pub fn rejoining(
        cfg: AgentConfig,
        process: u64,
    ) -> Result<(LockstepAgent, Vec<Outgoing>), ExperimentError> {
        let learner = Learner::rejoining(cfg)?;
        let joining = learner.joining(process);
        Ok((
            LockstepAgent::around(learner),
            vec![Outgoing::Joining(joining)],
        ))
    }

    fn around(learner: Learner) -> LockstepAgent {
        LockstepAgent {
            learner,
            current: None,
            asked: None,
            last: None,
            newest: None,
            stale: 0,
            gate: Gate::default(),
            stats: ScheduleStats::default(),
            ticks: 0,
            leave_asked: false,
            left: false,
        }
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

    /// Leave the run at the next observation (a planned leave: SIGTERM, or
    /// the operator's).
    pub fn ask_to_leave(&mut self) {
        self.leave_asked = true;
    }

    /// Leaves the run now, with no world to answer (it is gone, or silent):
    /// the notice, at the last tick seen.
    pub fn leave_now(&mut self) -> Vec<Outgoing> {
        if self.left {
            return Vec::new();
        }
        if let Some(run) = self.current.take() {
            self.learner.abandon(run.assignment);
        }
        self.left = true;
        let tick = self.last.as_ref().map_or(0, |((_, t), _)| *t);
        vec![self.learner.leave(tick)]
    }

    /// The world's liveliness went: the next world may be any epoch (its clock
    /// need not be ahead of the last one's), so observations are no longer
    /// held to the newest one answered until one of it is.
    pub fn world_gone(&mut self) {
        self.newest = None;
    }

    /// Observations dropped because they were older than the newest one
    /// answered (a late copy, or a forgery in a run that is not secured).
    pub fn stale_observations(&self) -> u64 {
        self.stale
    }

    /// Whether an observation waits for records that have not arrived
    /// ([`LockstepAgent::missing`] lists them).
    pub fn is_waiting(&self) -> bool {
        self.gate.deferred.is_some() && !self.left
    }

    /// Whether the agent has left the run (its last command was `Leave`).
    pub fn has_left(&self) -> bool {
        self.left
    }

    /// The records the observation waiting for its answer counts and that have
    /// not arrived, by (publisher, number), of live agents only; empty when no
    /// observation waits. The bus can lose one (a new process whose
    /// subscriptions a publisher did not know yet): the edge then asks its
    /// publisher for it again ([`crate::node::AgentEvent::Fetch`]).
    pub fn missing(&self) -> Vec<(RobotId, u32)> {
        let Some(obs) = self.gate.deferred.as_ref().filter(|_| !self.left) else {
            return Vec::new();
        };
        let me = self.learner.config().robot as usize;
        let taken = self.gate.taken.clone().unwrap_or_default();
        let mut out = Vec::new();
        for (r, count) in obs.records.iter().enumerate() {
            if r == me || !self.learner.is_live(r as RobotId) {
                continue;
            }
            let done = taken.get(r).copied().unwrap_or(0);
            out.extend(
                (done + 1..=*count)
                    .filter(|seq| !self.gate.pending.contains_key(&(r as RobotId, *seq)))
                    .map(|seq| (r as RobotId, seq)),
            );
        }
        out
    }

    /// A personal best from another agent ([`LockstepAgent::on_record`]).
    pub fn on_best(&mut self, best: ParticleBest) -> Vec<Outgoing> {
        self.on_record(Record::Best(best))
    }

    /// A particle state from another agent ([`LockstepAgent::on_record`]).
    pub fn on_state(&mut self, state: ParticleState) -> Vec<Outgoing> {
        self.on_record(Record::State(state))
    }

    /// Another agent's notice of a planned leave ([`LockstepAgent::on_record`]).
    pub fn on_leaving(&mut self, leaving: Leaving) -> Vec<Outgoing> {
        self.on_record(Record::Leaving(leaving))
    }

    /// A record from another agent. One of the asynchronous schedule waits
    /// until the world says it counts; if an observation was waiting for it,
    /// that observation is answered now. One of the synchronous schedule
    /// (number 0) goes to the learner at once.
    pub fn on_record(&mut self, record: Record) -> Vec<Outgoing> {
        let (from, seq) = record.key();
        if seq == 0 {
            return self.take(record);
        }
        let me = self.learner.config().robot;
        let taken = match &self.gate.taken {
            Some(t) => t.get(from as usize).copied(),
            None => Some(0),
        };
        if from == me || taken.is_none_or(|t| seq <= t) {
            // Our own, from no robot of the run, or one taken already.
            return Vec::new();
        }
        self.gate.pending.insert((from, seq), record);
        match self.gate.deferred.take() {
            Some(obs) if !self.left => self.on_observation(&obs),
            _ => Vec::new(),
        }
    }

    /// Hands one record to the learner.
    fn take(&mut self, record: Record) -> Vec<Outgoing> {
        match record {
            Record::Best(b) => self.learner.on_best(b),
            Record::State(s) => self.learner.on_state(s),
            Record::Leaving(l) => self.learner.on_leaving(&l),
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
    /// they are in ([`LockstepAgent::on_record`] answers it). An agent that has
    /// left answers nothing.
    pub fn on_observation(&mut self, obs: &Observation) -> Vec<Outgoing> {
        if self.left {
            return Vec::new();
        }
        if let Some((seen, cmd)) = &self.last {
            if *seen == (obs.epoch, obs.tick) {
                return vec![Outgoing::Command(cmd.clone())];
            }
        }
        if self.newest.is_some_and(|n| (obs.epoch, obs.tick) < n) {
            // A world's ticks only go forward, and a new world (a restart) takes
            // a newer epoch after the old one's liveliness went
            // ([`LockstepAgent::world_gone`]): this one is a late copy or forged.
            self.stale += 1;
            return Vec::new();
        }
        let me = self.learner.config().robot as usize;
        if self.gate.taken.is_none() {
            // Back in a run in progress: the records counted so far are the
            // past; this process numbers its own after its predecessor's.
            let mut taken = obs.records.clone();
            taken.resize(self.learner.config().max_robots() as usize, 0);
            self.learner
                .continue_numbering(taken.get(me).copied().unwrap_or(0));
            // Records heard before this process came in are of that past too:
            // a process started at its return has none of them, and what it
            // needs of them the holders publish again when it is back.
            self.gate
                .pending
                .retain(|(from, seq), _| taken.get(*from as usize).is_none_or(|t| seq > t));
            self.gate.taken = Some(taken);
        }
        // A robot back in the run: what its earlier process published and
        // nobody took is void, and its new process numbers its records from
        // the world's count (as it does, above). A world restarted after the
        // earlier process died never had its count: it says fewer than were
        // taken here, and the new process's records start from there.
        for r in &obs.joined {
            let counted = obs.records.get(*r as usize).copied().unwrap_or(0);
            self.gate
                .pending
                .retain(|(from, seq), _| from != r || *seq <= counted);
            if let Some(t) = self
                .gate
                .taken
                .as_mut()
                .and_then(|t| t.get_mut(*r as usize))
            {
                *t = (*t).min(counted);
            }
        }
        // Records taken now are heard now; moves now drop those heard more
        // than the time to live before (`topology = "range"`).
        let period = self.learner.config().control_period_s;
        self.learner.set_clock(obs.tick as f64 * period);
        let mut out = match self.take_records(obs) {
            Some(out) => out,
            None => {
                self.gate.deferred = Some(obs.clone());
                return Vec::new();
            }
        };
        self.gate.hears = Some(obs.hears.clone());
        for r in obs.joined.clone() {
            out.extend(self.learner.on_joined(r, obs.tick));
        }
        let learning = !self.learner.learning_done();
        if self.leaving_now(obs.tick) {
            out.extend(self.leave(obs));
        } else {
            out.extend(self.answer(obs));
        }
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
            self.newest = Some((obs.epoch, obs.tick));
        }
        out
    }

    /// Whether this agent leaves at world tick `tick`: asked to, or by its
    /// script (`at ≤ tick < back` of one of its leaves), before its run is over.
    fn leaving_now(&self, tick: u64) -> bool {
        let scripted = self
            .learner
            .config()
            .leaves
            .iter()
            .any(|(at, back)| *at <= tick && tick < *back);
        (self.leave_asked || scripted) && !self.learner.is_done()
    }

    /// Leaves the run at this observation: the evaluation in flight is dropped
    /// (it counts nowhere; its particle's step is redone by its adopter from
    /// the state published before), the notice goes after every record
    /// published so far, and the world takes the robot out.
    fn leave(&mut self, obs: &Observation) -> Vec<Outgoing> {
        if let Some(run) = self.current.take() {
            self.learner.abandon(run.assignment);
        }
        self.left = true;
        self.asked = None;
        let notice = self.learner.leave(obs.tick);
        vec![self.command(obs, 0.0, 0.0, Intent::Leave), notice]
    }

    /// The records `obs` counts, handed to the learner in (publisher, number)
    /// order; `None` if one of a live agent's has not arrived yet.
    fn take_records(&mut self, obs: &Observation) -> Option<Vec<Outgoing>> {
        let me = self.learner.config().robot as usize;
        let taken = self.gate.taken.clone().unwrap_or_default();
        let complete = obs.records.iter().enumerate().all(|(r, count)| {
            let done = taken.get(r).copied().unwrap_or(0);
            r == me
                || !self.learner.is_live(r as RobotId)
                || (done + 1..=*count)
                    .all(|seq| self.gate.pending.contains_key(&(r as RobotId, seq)))
        });
        if !complete {
            return None;
        }
        let mut out = Vec::new();
        let radio = self.learner.config().pso.topology == Topology::Range;
        for (r, count) in obs.records.iter().enumerate() {
            if r == me || r >= taken.len() {
                continue;
            }
            let heard = !radio
                || self
                    .gate
                    .hears
                    .as_ref()
                    .is_some_and(|h| h.contains(&(r as RobotId)));
            let upto = (*count).max(taken[r]);
            let ready: Vec<(RobotId, u32)> = self
                .gate
                .pending
                .range((r as RobotId, 0)..=(r as RobotId, upto))
                .map(|(k, _)| *k)
                .collect();
            for key in ready {
                let record = self.gate.pending.remove(&key).expect("listed");
                if let Some(t) = self.gate.taken.as_mut() {
                    t[r] = t[r].max(key.1);
                }
                if let Record::Best(best) = &record {
                    // The radio's rule (SPEC §9.2): a best reaches the swarms
                    // of the robots that heard its sender when it was
                    // published; the run's books (the final test's best)
                    // take every one.
                    self.stats.records_counted += 1;
                    if !heard {
                        self.learner.on_unheard_best(best.clone());
                        continue;
                    }
                    self.stats.records_heard += 1;
                }
                out.extend(self.take(record));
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
        if self.learner.learning_done() {
            self.stats.learning_ticks = self.ticks;
        }
    }

    /// How the schedule went so far.
    pub fn schedule_stats(&self) -> ScheduleStats {
        let mut s = self.stats.clone();
        if !self.learner.learning_done() {
            s.learning_ticks = self.ticks;
        }
        s.staleness = self.learner.swarm().staleness().to_vec();
        (s.moves, s.neighbourhood_sum) = self.learner.swarm().neighbourhoods();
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
            joiners: 0,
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
            leaves: Vec::new(),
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
            joined: Vec::new(),
            hears: Vec::new(),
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
        play_from(core, epoch, 0, None)
    }

    /// [`play`] from tick `from` of epoch `epoch`, the slot `slot` placed.
    fn play_from(
        core: &mut LockstepAgent,
        epoch: u64,
        from: u64,
        mut slot: Option<SlotId>,
    ) -> (u64, Vec<Outgoing>) {
        let (mut driven, mut all) = (0, Vec::new());
        for tick in from..10_000 {
            let out = core.on_observation(&obs(tick, epoch, slot));
            let c = command(&out);
            assert_eq!(c.tick, tick);
            all.extend(out);
            match c.intent {
                Intent::Place(s) | Intent::Start(s) => slot = Some(s),
                Intent::Drive => driven += 1,
                Intent::Done => return (driven, all),
                Intent::Wait { .. } | Intent::Leave => {}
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
    fn an_observation_older_than_the_newest_answered_is_dropped_until_the_world_goes() {
        // The stall a plain swarm showed under forgery: a forged tick-0
        // observation between the world's made the agent drop its evaluation
        // each time, so it never finished one.
        let (mut a, _) = LockstepAgent::new(config(0, 1));
        let (mut b, _) = LockstepAgent::new(config(0, 1));
        let Intent::Place(s) = command(&a.on_observation(&obs(0, 9, None))).intent else {
            panic!()
        };
        b.on_observation(&obs(0, 9, None));
        for tick in 1..4 {
            let driven = command(&a.on_observation(&obs(tick, 9, Some(s))));
            assert_eq!(driven.intent, Intent::Drive);
            b.on_observation(&obs(tick, 9, Some(s)));
            // An older tick of this epoch, and an older epoch: no answer.
            assert!(a.on_observation(&obs(0, 9, None)).is_empty());
            assert!(a.on_observation(&obs(0, 1, None)).is_empty());
        }
        assert_eq!(a.stale_observations(), 6);
        assert_eq!(a.assignment(), b.assignment(), "the evaluation went on");
        let (_, out_a) = play_from(&mut a, 9, 4, Some(s));
        let (_, out_b) = play_from(&mut b, 9, 4, Some(s));
        assert_eq!(out_a, out_b, "the forgeries changed nothing");
        // Once the world's liveliness went, a new world of any epoch is heard.
        let (mut c, _) = LockstepAgent::new(config(0, 1));
        c.on_observation(&obs(0, 9, None));
        assert!(c.on_observation(&obs(0, 1, None)).is_empty());
        c.world_gone();
        assert_eq!(command(&c.on_observation(&obs(0, 1, None))).tick, 0);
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

    #[test]
    fn over_the_radio_only_the_bests_of_robots_heard_at_their_tick_reach_the_swarm() {
        let mut cfg = config(0, 3);
        cfg.pso.schedule = Schedule::Asynchronous;
        cfg.pso.topology = Topology::Range;
        cfg.pso.radio_range_m = Some(0.3);
        let (mut agent, _) = LockstepAgent::new(cfg);
        let best = |from: RobotId, particle| ParticleBest {
            iteration: 1,
            from,
            seq: 1,
            epoch: 0,
            particle,
            position: vec![1.0; 24],
            fitness: 5.0,
            evaluations: 1,
        };
        // At tick 0 the world says robot 0 hears robot 1 only; robots 1 and 2
        // each publish a best (robot 2's could as well be a forgery in its
        // name: it is judged by where robot 2 was).
        let mut o = obs(0, 1, None);
        o.hears = vec![1];
        agent.on_observation(&o);
        agent.on_best(best(1, 2));
        agent.on_best(best(2, 4));
        // At tick 1 the world counts both: both are taken, one reaches the
        // swarm, the other only the run's books.
        let mut o = obs(1, 1, None);
        o.records = vec![0, 1, 1];
        o.hears = vec![2];
        agent.on_observation(&o);
        let s = agent.schedule_stats();
        assert_eq!((s.records_counted, s.records_heard), (2, 1));
        assert_eq!(agent.learner().swarm().bests_used(), 1);
        assert!(agent.missing().is_empty());
        // At tick 2, robot 2's next best is heard (robot 0 heard it at tick 1).
        let mut b = best(2, 4);
        b.seq = 2;
        agent.on_best(b);
        let mut o = obs(2, 1, None);
        o.records = vec![0, 1, 2];
        agent.on_observation(&o);
        let s = agent.schedule_stats();
        assert_eq!((s.records_counted, s.records_heard), (3, 2));
        assert_eq!(agent.learner().swarm().bests_used(), 2);
    }
}
