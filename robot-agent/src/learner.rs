//! [`Learner`]: the learning of one agent, with no notion of how its ticks
//! happen. It holds this robot's share of the swarm and walks its evaluation
//! slots, keeps the latest personal best and state of every particle, adopts the
//! particles of a dead agent (the next live agent in ring order takes them from
//! their last published state), and at the end picks the best personal best of
//! the whole population for the final test.
//!
//! A body adapter asks it what to do next ([`Learner::what_next`]), starts the
//! evaluation of a slot ([`Learner::start`]), runs it tick by tick in whatever
//! body it drives, and hands the fitness back ([`Learner::finish`]):
//! - [`crate::lockstep::LockstepAgent`] maps it onto the lockstep of `sim-world`;
//! - [`crate::realtime::RealtimeAgent`] runs it on a [`crate::body::Body`] at the
//!   control period of the wall clock.

use std::collections::{BTreeMap, BTreeSet};

use protocol::{
    Command, FinalReport, IterationReport, ParticleBest, ParticleId, ParticleState, RobotId,
    ScheduleStats, SlotId,
};

use crate::config::AgentConfig;
use crate::evaluation::Evaluation;
use crate::swarm::Swarm;
use crate::swarm::{block, home, slots_per_phase, Input, Job, Output, Schedule};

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
    /// To every agent, the world and the coordinator: this agent leaves the
    /// run (a planned leave).
    Leaving(protocol::Leaving),
    /// To every agent, the world and the coordinator: this new agent process
    /// brings its robot back into the run.
    Joining(protocol::Joining),
    /// To the operator: something went wrong that loses work (an adoption
    /// refused); the edge logs it as an error.
    Alarm(String),
}

/// What the learner wants done when no evaluation is in progress.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// Evaluate this slot (a learning job or a final-test evaluation).
    Evaluate(SlotId),
    /// Nothing to evaluate until the neighbours' bests of this slot's iteration
    /// (or the whole population's, for the final test) arrive.
    Wait {
        /// The slot that comes next.
        next: SlotId,
    },
    /// Every evaluation is done.
    Done,
}

/// One evaluation handed to a body adapter.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    /// Its slot.
    pub slot: SlotId,
    /// The weights under test.
    pub weights: Vec<f64>,
    /// Ticks it lasts.
    pub ticks: u64,
    /// The learning job, or `None` for a final-test evaluation.
    job: Option<Job>,
}

impl Assignment {
    /// The particle under evaluation (`None` in the final test).
    pub fn particle(&self) -> Option<ParticleId> {
        self.job.as_ref().map(|j| j.particle)
    }
}

/// The learning of one agent.
#[derive(Debug, Clone)]
pub struct Learner {
    cfg: AgentConfig,
    swarm: Swarm,
    queue: BTreeMap<(u32, u32), Job>,
    /// Latest personal best of every particle, own and peers'.
    bests: BTreeMap<ParticleId, ParticleBest>,
    /// Latest state of every particle, own and peers'.
    states: BTreeMap<ParticleId, ParticleState>,
    /// Which robot holds each particle.
    holder: Vec<RobotId>,
    /// Particles on their way back to a robot that came back, in this agent's
    /// view: (the holder that is to hand each back at the end of its step, the
    /// robot it goes to). `holder` already names the robot it goes to; this
    /// says who has it until the hand-back is heard, for when either dies
    /// first.
    handing: BTreeMap<ParticleId, (RobotId, RobotId)>,
    live: Vec<bool>,
    /// Robots that came back into the run (SPEC §9.3), this one included if
    /// it did: they adopt only when no other live agent can.
    back: Vec<bool>,
    best: Option<ParticleBest>,
    final_values: Vec<f64>,
    reported: bool,
    /// The particles the last final report listed: after it, this agent can
    /// still hand particles back to a robot that came back, or adopt those of
    /// one that leaves again, and then sends the report again.
    reported_particles: Vec<ParticleId>,
    rejected: u64,
    /// Records published in the asynchronous schedule, to number them.
    published: u32,
    /// A robot that came back (SPEC §9.3): the particles of its block not yet
    /// handed back, and when it came back and what it took.
    rejoin: Option<Rejoin>,
}

/// The coming back of a robot that left or died, as its new agent sees it.
#[derive(Debug, Clone, Default)]
struct Rejoin {
    /// The particles of its block still held elsewhere.
    awaiting: Vec<ParticleId>,
    /// The world tick its robot came back at.
    at_tick: Option<u64>,
    /// The particles it took back.
    taken: Vec<ParticleId>,
}

impl Learner {
    /// The learner of `cfg.robot`, with the jobs of iteration 1 queued and what
    /// it publishes first.
    pub fn new(cfg: AgentConfig) -> (Learner, Vec<Outgoing>) {
        let mine = block(cfg.pso.population, cfg.robots as u32, cfg.robot as u32);
        let mut learner = Learner::holding(cfg, mine, None);
        let start = learner.swarm.start();
        let out = learner.process(start);
        (learner, out)
    }

    /// The learner of `cfg.robot` coming back into a run in progress (SPEC
    /// §9.3): it holds nothing until the agents holding the particles of its
    /// block hand them back, once the world has put its robot back. In the
    /// synchronous schedule its swarm is in no iteration until the first of
    /// them comes ([`Swarm::come_back`]). (Infallible today; a `Result` for
    /// the checks a return may need.)
    pub fn rejoining(cfg: AgentConfig) -> Result<Learner, crate::config::ExperimentError> {
        let rejoin = Rejoin {
            awaiting: home_of(&cfg, cfg.robot),
            ..Rejoin::default()
        };
        let mut learner = Learner::holding(cfg, 0..0, Some(rejoin));
        learner.swarm.start();
        Ok(learner)
    }

    /// The notice of this process coming back (`process` tells it from the one
    /// before it), for its body kind and controller.
    pub fn joining(&self, process: u64) -> protocol::Joining {
        protocol::Joining {
            robot: self.cfg.robot,
            epoch: process,
            at_tick: 0,
            body: self.cfg.body.kind.name().into(),
            dim: self.cfg.pso.dim as u32,
        }
    }

    /// A learner whose swarm holds `held`, every particle's holder by the
    /// blocks of the run.
    fn holding(cfg: AgentConfig, held: std::ops::Range<u32>, rejoin: Option<Rejoin>) -> Learner {
        let np = cfg.pso.population;
        let k = slots_per_phase(np, cfg.robots as u32);
        let swarm =
            Swarm::new(cfg.pso.clone(), cfg.seed, held, k).with_record_ttl(cfg.record_ttl_s());
        let swarm = if rejoin.is_some() {
            swarm.come_back()
        } else {
            swarm
        };
        Learner {
            // Robots that may join are out of the run until they do.
            live: (0..cfg.max_robots()).map(|r| r < cfg.robots).collect(),
            swarm,
            holder: (0..np).map(|p| (p / k) as RobotId).collect(),
            back: (0..cfg.max_robots())
                .map(|r| rejoin.is_some() && r == cfg.robot)
                .collect(),
            handing: BTreeMap::new(),
            cfg,
            queue: BTreeMap::new(),
            bests: BTreeMap::new(),
            states: BTreeMap::new(),
            best: None,
            final_values: Vec::new(),
            reported: false,
            reported_particles: Vec::new(),
            rejected: 0,
            published: 0,
            rejoin,
        }
    }

    /// Whether this agent came back into a run in progress.
    pub fn is_rejoining(&self) -> bool {
        self.rejoin.is_some()
    }

    /// The world tick this agent process came into the run at (0: from the
    /// start): its reports count its evaluations apart.
    pub fn since(&self) -> u64 {
        self.rejoin.as_ref().and_then(|r| r.at_tick).unwrap_or(0)
    }

    /// Numbers this agent's records from `n` on (a process that came back
    /// goes on from its predecessor's count, as the world tells it).
    pub fn continue_numbering(&mut self, n: u32) {
        self.published = self.published.max(n);
    }

    /// Whether the learning is over for this agent: its swarm has done every
    /// step and nothing is still to be handed back to it.
    pub fn learning_done(&self) -> bool {
        self.swarm.is_finished() && self.rejoin.as_ref().is_none_or(|r| r.awaiting.is_empty())
    }

    /// The next number of a record this agent publishes (the asynchronous
    /// schedule; 0 in the synchronous one).
    fn next_seq(&mut self) -> u32 {
        if self.cfg.pso.schedule == Schedule::Asynchronous {
            self.published += 1;
            self.published
        } else {
            0
        }
    }

    /// The run as this agent sees it.
    pub fn config(&self) -> &AgentConfig {
        &self.cfg
    }

    /// The swarm share this agent holds.
    pub fn swarm(&self) -> &Swarm {
        &self.swarm
    }

    /// Tells the swarm the simulated time, s ([`Swarm::set_clock`]).
    pub fn set_clock(&mut self, now_s: f64) {
        self.swarm.set_clock(now_s);
    }

    /// Whether the agent has finished the run and sent its final report.
    pub fn is_done(&self) -> bool {
        self.reported
    }

    /// What this learner is doing, for telemetry: `doing` and the evaluation
    /// in progress come from its body adapter.
    pub fn status(
        &self,
        doing: Option<&Assignment>,
        recovering: bool,
    ) -> protocol::telemetry::AgentStatus {
        use protocol::telemetry::{AgentState, AgentStatus, TELEMETRY_VERSION};
        let state = match doing {
            _ if self.reported => AgentState::Done,
            Some(_) if recovering => AgentState::Recovering,
            Some(a) if a.job.is_some() => AgentState::Evaluating,
            Some(_) => AgentState::Testing,
            None => AgentState::Waiting,
        };
        let mut particles: Vec<ParticleId> = self.swarm.particles().map(|p| p.id).collect();
        particles.sort_unstable();
        let best_fitness = self
            .swarm
            .particles()
            .filter(|p| p.best_evaluations > 0 && p.best_fitness.is_finite())
            .map(|p| p.best_fitness)
            .reduce(f64::max);
        AgentStatus {
            v: TELEMETRY_VERSION,
            robot: self.cfg.robot,
            state,
            iteration: doing.map_or(self.swarm.iteration_under_way(), |a| a.slot.iteration),
            slot: doing.map(|a| a.slot.slot),
            particle: doing.and_then(Assignment::particle),
            particles,
            evaluations: self.swarm.evaluations(),
            best_fitness,
            timing: None,
            neighbourhoods: self.swarm.neighbourhood_sizes().clone(),
        }
    }

    /// Inputs the swarm refused (counted, never applied).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Records this agent has published in the asynchronous schedule (0 in the
    /// synchronous one): the count its commands carry.
    pub fn published(&self) -> u32 {
        self.published
    }

    /// Whether this agent believes robot `r`'s agent alive.
    pub fn is_live(&self, r: RobotId) -> bool {
        self.live.get(r as usize).copied().unwrap_or(false)
    }

    fn process(&mut self, outputs: Vec<Output>) -> Vec<Outgoing> {
        let mut out = Vec::new();
        for o in outputs {
            match o {
                Output::StartEvaluation(job) => {
                    self.queue.insert((job.iteration, job.slot), job);
                }
                Output::PublishBest(mut b) => {
                    b.from = self.cfg.robot;
                    b.seq = self.next_seq();
                    // Not over a newer one heard (an adopter's redo of a step
                    // the particle's new holder has long gone past).
                    self.keep_best(&b);
                    out.push(Outgoing::Best(b));
                }
                Output::PublishState(mut s) => {
                    s.from = self.cfg.robot;
                    s.seq = self.next_seq();
                    s.holder = self.cfg.robot;
                    self.states.insert(s.particle, s.clone());
                    out.push(Outgoing::State(s));
                }
                Output::HandBack(mut s) => {
                    s.from = self.cfg.robot;
                    s.seq = self.next_seq();
                    self.holder[s.particle as usize] = s.holder;
                    self.handing.remove(&s.particle);
                    self.queue.retain(|_, j| j.particle != s.particle);
                    self.states.insert(s.particle, s.clone());
                    out.push(Outgoing::State(s));
                }
                Output::IterationDone(sum) => out.push(Outgoing::Report(IterationReport {
                    robot: self.cfg.robot,
                    iteration: sum.iteration,
                    evaluations: sum.evaluations,
                    since: self.since(),
                    particles: sum.particles,
                })),
                Output::Finished => {}
                Output::AdoptedStale {
                    particle,
                    iteration,
                    now,
                } if iteration + 1 < now => out.push(Outgoing::Alarm(format!(
                    "adopted particle {particle} from its state after iteration {iteration} \
                     while this agent is in iteration {now}: it catches up here, its iterations \
                     since moved on the bests still known, so this run differs from an \
                     undisturbed one"
                ))),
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
        self.keep_best(&best);
        self.feed(Input::PeerBest(best))
    }

    /// A personal best from another agent that this robot's radio did not
    /// hear (`topology = "range"`): the run's books take it (the final test
    /// runs the best of the whole population, whoever heard it), the swarm's
    /// moves do not.
    pub fn on_unheard_best(&mut self, best: ParticleBest) {
        self.keep_best(&best);
    }

    fn keep_best(&mut self, best: &ParticleBest) {
        let newer = self
            .bests
            .get(&best.particle)
            .is_none_or(|b| (b.iteration, b.epoch) < (best.iteration, best.epoch));
        if newer {
            self.bests.insert(best.particle, best.clone());
            // Its publisher holds it (or held it when it published).
            self.heard_holder(best.particle, best.from);
        }
    }

    /// The other robot that came back (and is live) whose home `p` is, if any.
    fn back_home(&self, p: ParticleId) -> Option<RobotId> {
        let me = self.cfg.robot as usize;
        (0..self.live.len())
            .filter(|b| *b != me && self.back[*b] && self.live[*b])
            .map(|b| b as RobotId)
            .find(|b| home_of(&self.cfg, *b).contains(&p))
    }

    /// A process that came back knows who holds a particle only from its
    /// newest record, the holders' own or those they publish again for it
    /// (it heard none of the adoptions before it started); the others follow
    /// every change of holder as it happens. Not for a particle on its way
    /// to another robot, nor one this agent holds. One of its own block it
    /// waits for is held by the agent that is to hand it back: if that agent
    /// dies first, this one knows whose particles they were.
    fn heard_holder(&mut self, p: ParticleId, holder: RobotId) {
        let me = self.cfg.robot;
        let Some(rejoin) = self.rejoin.as_ref() else {
            return;
        };
        if holder == me || (holder as usize) >= self.live.len() {
            return;
        }
        if rejoin.awaiting.contains(&p) {
            // On its way back here, as the others count it.
            self.handing.insert(p, (holder, me));
            return;
        }
        if let Some(b) = self.back_home(p) {
            // Of another robot that came back: the others count it as that
            // robot's from its return, and on its way there until it is.
            self.holder[p as usize] = b;
            if holder == b {
                self.handing.remove(&p);
            } else {
                self.handing.insert(p, (holder, b));
            }
            return;
        }
        let Some(h) = self.holder.get_mut(p as usize) else {
            return;
        };
        if *h != me && !self.handing.contains_key(&p) {
            *h = holder;
        }
    }

    /// A particle state from another agent: kept if it is the newest (by
    /// ownership epoch, then step, then evaluations), for an adoption; one
    /// handed back to this agent is taken.
    pub fn on_state(&mut self, state: ParticleState) -> Vec<Outgoing> {
        let newer = self.states.get(&state.particle).is_none_or(|s| {
            // At the same step, the one with more evaluations: a rejoiner's
            // re-evaluated state after the hand-back that preceded it.
            (s.epoch, s.iteration, s.evaluations)
                < (state.epoch, state.iteration, state.evaluations)
        });
        if newer {
            self.states.insert(state.particle, state.clone());
            self.heard_holder(state.particle, state.holder);
        }
        if self
            .handing
            .get(&state.particle)
            .is_some_and(|(_, to)| *to == state.holder)
        {
            // Handed back (or already carried on by the robot it went to).
            self.handing.remove(&state.particle);
        }
        let me = self.cfg.robot;
        let Some(rejoin) = self.rejoin.as_mut() else {
            return Vec::new();
        };
        let Some(i) = rejoin.awaiting.iter().position(|p| *p == state.particle) else {
            return Vec::new();
        };
        if state.holder != me {
            return Vec::new();
        }
        rejoin.awaiting.remove(i);
        rejoin.taken.push(state.particle);
        self.holder[state.particle as usize] = me;
        self.feed(Input::TakeBack(vec![state]))
    }

    /// The run this process comes back into, as far as liveliness tells it
    /// (SPEC §9.3): the agents in `present` (those whose liveliness token it
    /// holds at its return) are live, the other robots are out, and those of
    /// `back` (whose `back` token it holds) came back before it, as the others
    /// count them: passed over as adopters while another can adopt. It heard none
    /// of the deaths and leaves before it started, nor the joins: left as
    /// they were at the start, a dead agent would count as live here and, when
    /// the last live holder dies, this agent would name it the adopter while
    /// the others name this one, and the particles would be held by nobody
    /// (found by the chaos of the in-process mesh). Only the liveness is
    /// taken here: who holds what it learns from the records the holders
    /// publish (again, for it, at its return).
    pub fn take_view(&mut self, present: &[RobotId], back: &BTreeSet<RobotId>) {
        if self.rejoin.is_none() {
            return;
        }
        let me = self.cfg.robot as usize;
        for r in (0..self.live.len()).filter(|r| *r != me) {
            let there = present.contains(&(r as RobotId));
            self.live[r] = there;
            self.back[r] = there && back.contains(&(r as RobotId));
        }
        // The particles of those that came back are theirs (or on their way).
        for b in (0..self.live.len()).filter(|b| *b != me && self.back[*b]) {
            for p in home_of(&self.cfg, b as RobotId) {
                let from = self.holder[p as usize];
                self.holder[p as usize] = b as RobotId;
                if from != b as RobotId {
                    self.handing.insert(p, (from, b as RobotId));
                }
            }
        }
        // A joiner is in the run from now on.
        self.live[me] = true;
    }

    /// Another agent leaves the run (a planned leave): its particles are adopted
    /// at once, as for one that died, from the states it published before.
    pub fn on_leaving(&mut self, l: &protocol::Leaving) -> Vec<Outgoing> {
        self.on_agent_lost(l.robot)
    }

    /// This agent leaves the run (a planned leave) at world tick `tick`: the
    /// notice, after every state it has published (the evaluation in flight,
    /// if any, is discarded by its body adapter and counts nowhere).
    pub fn leave(&mut self, tick: u64) -> Outgoing {
        let seq = self.next_seq();
        let mut particles: Vec<ParticleId> = self.swarm.particles().map(|p| p.id).collect();
        particles.sort_unstable();
        Outgoing::Leaving(protocol::Leaving {
            robot: self.cfg.robot,
            seq,
            tick,
            particles,
        })
    }

    /// Robot `r` came back into the arena at world tick `tick` (SPEC §9.3). If
    /// it is this agent's, it waits for its particles; otherwise the particles
    /// of `r`'s block go back to it, those this agent holds at the end of their
    /// step, and this agent's records are published again for it.
    pub fn on_joined(&mut self, r: RobotId, tick: u64) -> Vec<Outgoing> {
        if r == self.cfg.robot {
            if let Some(rejoin) = self.rejoin.as_mut() {
                rejoin.at_tick.get_or_insert(tick);
            }
            return Vec::new();
        }
        if (r as usize) >= self.live.len() {
            return Vec::new();
        }
        self.live[r as usize] = true;
        self.back[r as usize] = true;
        let theirs = home_of(&self.cfg, r);
        let mine: Vec<ParticleId> = theirs
            .iter()
            .copied()
            .filter(|p| self.holder[*p as usize] == self.cfg.robot)
            .collect();
        for p in &theirs {
            let from = self.holder[*p as usize];
            if from != r {
                self.handing.insert(*p, (from, r));
            }
            if from != self.cfg.robot {
                self.holder[*p as usize] = r;
            }
        }
        let mut out = self.feed(Input::Release {
            particles: mine,
            to: r,
        });
        let mut again = self.swarm.republish();
        if self.cfg.pso.schedule == Schedule::Synchronous {
            // And the newest best heard of each particle held whose own this
            // swarm has not published (one adopted after its holder
            // published it: the synchronous chaos, seed 275, where the
            // process that came back waited for ever for the best its
            // neighbour's last holder had published before it started).
            let published: BTreeSet<(u32, ParticleId)> = (again.iter())
                .filter_map(|o| match o {
                    Output::PublishBest(b) => Some((b.iteration, b.particle)),
                    _ => None,
                })
                .collect();
            let held: Vec<ParticleId> = self.swarm.particles().map(|p| p.id).collect();
            again.extend(
                (held.iter().filter_map(|p| self.bests.get(p)))
                    .filter(|b| !published.contains(&(b.iteration, b.particle)))
                    .map(|b| Output::PublishBest(b.clone())),
            );
        }
        out.extend(self.process(again));
        // And the newest state of each: a process that came back heard none
        // of them, and would adopt a particle from an older one (losing the
        // evaluations since) if its holder died before handing it on.
        let held: Vec<ParticleId> = self.swarm.particles().map(|p| p.id).collect();
        out.extend(self.publish_states(&held));
        out
    }

    /// The newest state this agent knows of each of `particles` (that it
    /// holds), published again as its own: what a process that came back
    /// adopts them from if their holder dies. (It heard none of the states
    /// published before its return, and an adopter publishes its own only
    /// at the end of its redo.)
    fn publish_states(&mut self, particles: &[ParticleId]) -> Vec<Outgoing> {
        let states: Vec<Output> = particles
            .iter()
            .filter_map(|p| self.states.get(p))
            .map(|s| Output::PublishState(s.clone()))
            .collect();
        self.process(states)
    }

    /// Another agent died: its particles go to the next live agent in ring order;
    /// if that is this one, it adopts them.
    pub fn on_agent_lost(&mut self, robot: RobotId) -> Vec<Outgoing> {
        let r = robot as usize;
        if r >= self.live.len() || !self.live[r] || robot == self.cfg.robot {
            return Vec::new();
        }
        self.live[r] = false;
        self.back[r] = false;
        // Particles this agent was about to hand back to it (at the end of
        // their step) stay here: it never had them, so nobody would adopt them.
        self.swarm.cancel_releases(robot);
        // Particles on their way to it stay with the holder that was to hand
        // them back (that holder cancelled the hand-back just above).
        let to_dead: Vec<(ParticleId, RobotId)> = self
            .handing
            .iter()
            .filter(|(_, (_, to))| *to == robot)
            .map(|(p, (from, _))| (*p, *from))
            .collect();
        for (p, from) in to_dead {
            self.handing.remove(&p);
            self.holder[p as usize] = if self.live[from as usize] {
                from
            } else {
                robot
            };
        }
        let n = self.live.len();
        // The next live agent in ring order that holds particles: its block is the
        // ring neighbour of the dead one's, so it is at most one iteration apart.
        // (An agent holding none has raced through its empty iterations.) One
        // that came back is passed over while another can adopt: its view of
        // the run is taken at its return (who is in it and who came back,
        // from liveliness: [`Learner::take_view`]; who holds what, from the
        // holders' records), and where it is still behind the others' (a
        // hand-back or a death it has not heard yet), its choice could
        // differ from theirs.
        let holds = |a: usize| self.holder.iter().any(|h| *h as usize == a);
        let ring = (1..n).map(|i| (r + i) % n).filter(|a| self.live[*a]);
        let settled = ring.clone().filter(|a| !self.back[*a]);
        let Some(adopter) = settled
            .clone()
            .find(|a| holds(*a))
            .or_else(|| settled.clone().next())
            .or_else(|| ring.clone().find(|a| holds(*a)))
            .or_else(|| ring.clone().next())
        else {
            return Vec::new();
        };
        let me = self.cfg.robot;
        if (0..n).all(|a| a == me as usize || !self.live[a]) {
            // The last agent of the run: every particle it does not hold is
            // its own now. A process that came back may not have heard who
            // holds some (they were adopted before it started, by agents
            // dead since), and one of its own block may still be on its way
            // from a holder that died (seed 572 of the chaos).
            let held: Vec<ParticleId> = self.swarm.particles().map(|p| p.id).collect();
            let orphans: Vec<ParticleId> = (0..self.holder.len() as u32)
                .filter(|p| !held.contains(p))
                .collect();
            self.holder.iter_mut().for_each(|h| *h = me);
            self.handing.clear();
            if let Some(rejoin) = self.rejoin.as_mut() {
                rejoin.awaiting.clear();
            }
            return self.adopt(robot, orphans, Vec::new());
        }
        let orphans: Vec<ParticleId> = (0..self.holder.len() as u32)
            .filter(|p| self.holder[*p as usize] == robot)
            .collect();
        for p in &orphans {
            self.holder[*p as usize] = adopter as RobotId;
        }
        // Particles the dead agent was to hand back to a robot that came back
        // (at the end of their step), and died first: every agent counts them
        // as that robot's already, and the robot waits for them, so nobody
        // would take them (found by the chaos of the in-process mesh: the run
        // could never end). The adopter takes them, from the dead agent's last
        // published state if any, and hands them on; if the adopter is the
        // robot they go to, it simply adopts them.
        let in_transit: Vec<(ParticleId, RobotId)> = self
            .handing
            .iter()
            .filter(|(_, (from, to))| *from == robot && self.live[*to as usize])
            .map(|(p, (_, to))| (*p, *to))
            .collect();
        let adopter = adopter as RobotId;
        let mut release: Vec<(ParticleId, RobotId)> = Vec::new();
        let mut adopt = orphans.clone();
        for (p, to) in in_transit {
            if to == adopter {
                self.handing.remove(&p);
                self.holder[p as usize] = to;
                if to == me {
                    if let Some(rejoin) = self.rejoin.as_mut() {
                        rejoin.awaiting.retain(|a| *a != p);
                    }
                }
            } else {
                self.handing.insert(p, (adopter, to));
                release.push((p, to));
            }
            if adopter == me {
                adopt.push(p);
            }
        }
        if adopter != me {
            return Vec::new();
        }
        self.adopt(robot, adopt, release)
    }

    /// Takes `adopt`, the particles of dead agent `robot` (and those it was to
    /// hand on), from their newest states heard; then hands on `release`
    /// (particle, robot it goes to) at the end of their step.
    fn adopt(
        &mut self,
        robot: RobotId,
        adopt: Vec<ParticleId>,
        release: Vec<(ParticleId, RobotId)>,
    ) -> Vec<Outgoing> {
        if adopt.is_empty() {
            return Vec::new();
        }
        let states = adopt
            .iter()
            .map(|p| (*p, self.states.get(p).cloned()))
            .collect();
        let mut out = match self.swarm.handle(Input::Adopt(states)) {
            Ok(outputs) => {
                let mut out = self.process(outputs);
                if self.back.iter().any(|b| *b) {
                    // A process that came back heard neither the states nor
                    // the bests published before it started: an adopted
                    // particle already at its last step has no best to come
                    // (seed 572 of the chaos: the rejoiner's final test
                    // waited for ever for two of them).
                    let bests: Vec<Output> = adopt
                        .iter()
                        .filter_map(|p| self.bests.get(p))
                        .map(|b| Output::PublishBest(b.clone()))
                        .collect();
                    out.extend(self.process(bests));
                    out.extend(self.publish_states(&adopt));
                }
                out
            }
            Err(e) => {
                self.rejected += 1;
                return vec![Outgoing::Alarm(format!(
                    "could not adopt particles {adopt:?} of agent {robot}: {e}; they are lost to \
                     the run"
                ))];
            }
        };
        let mut to_robots: Vec<RobotId> = release.iter().map(|(_, to)| *to).collect();
        to_robots.sort_unstable();
        to_robots.dedup();
        for to in to_robots {
            let particles = release
                .iter()
                .filter(|(_, t)| *t == to)
                .map(|(p, _)| *p)
                .collect();
            out.extend(self.feed(Input::Release { particles, to }));
        }
        out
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

    /// What to do next, when no evaluation is in progress. Asking twice gives
    /// the same answer until something arrives or an evaluation starts.
    pub fn what_next(&mut self) -> Next {
        if let Some(((iteration, slot), _)) = self.queue.first_key_value() {
            return Next::Evaluate(SlotId {
                iteration: *iteration,
                slot: *slot,
            });
        }
        let last = self.cfg.pso.iterations;
        if self.swarm.is_awaiting() {
            // Back in the run, holding nothing yet (the synchronous
            // schedule): it holds none of the others' slots back.
            return Next::Wait {
                next: SlotId::final_test(last, u32::MAX),
            };
        }
        if !self.learning_done() {
            return Next::Wait {
                next: SlotId {
                    iteration: self.swarm.iteration() + 1,
                    slot: 0,
                },
            };
        }
        let next_final = SlotId::final_test(last, self.final_values.len() as u32);
        if self.final_best().is_none() {
            return Next::Wait { next: next_final };
        }
        if (self.final_values.len() as u32) < self.cfg.final_evaluations {
            return Next::Evaluate(next_final);
        }
        Next::Done
    }

    /// Takes slot `slot` (the one [`Learner::what_next`] named) out of the queue for
    /// evaluation; `None` if it is not to be evaluated (any more).
    pub fn start(&mut self, slot: SlotId) -> Option<Assignment> {
        if let Some(job) = self.queue.remove(&(slot.iteration, slot.slot)) {
            return Some(Assignment {
                slot,
                weights: job.weights.clone(),
                ticks: self.cfg.eval_ticks,
                job: Some(job),
            });
        }
        let next_final =
            SlotId::final_test(self.cfg.pso.iterations, self.final_values.len() as u32);
        let best = self.best.as_ref()?;
        (slot == next_final && (self.final_values.len() as u32) < self.cfg.final_evaluations).then(
            || Assignment {
                slot,
                weights: best.position.clone(),
                ticks: self.cfg.final_ticks,
                job: None,
            },
        )
    }

    /// A fresh evaluation of `a`'s weights on this agent's body.
    pub fn evaluation(&self, a: &Assignment) -> Evaluation {
        Evaluation::for_sensors(
            self.cfg.sensors,
            &a.weights,
            self.cfg.max_wheel_speed,
            self.cfg.fitness,
        )
    }

    /// An evaluation that could not finish (its world restarted, its body
    /// failed): it goes back into the queue, to be done again.
    pub fn abandon(&mut self, a: Assignment) {
        if let Some(job) = a.job {
            self.queue.insert((job.iteration, job.slot), job);
        }
    }

    /// The fitness of a finished evaluation.
    pub fn finish(&mut self, a: Assignment, fitness: f64) -> Vec<Outgoing> {
        match a.job {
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

    /// The final report, once, when [`Learner::what_next`] says [`Next::Done`],
    /// with how the schedule went as the body adapter counted it; again when
    /// the particles it holds have changed since (handed back to a robot that
    /// came back after the report, or adopted from one that left again): the
    /// last report taken replaces the one before.
    pub fn report(&mut self, schedule: ScheduleStats) -> Option<Outgoing> {
        let particles: Vec<ParticleId> = self.swarm.particles().map(|p| p.id).collect();
        if (self.reported && particles == self.reported_particles) || self.what_next() != Next::Done
        {
            return None;
        }
        self.reported = true;
        self.reported_particles = particles.clone();
        let best = self.best.clone().expect("the final test ran with a best");
        Some(Outgoing::Final(FinalReport {
            robot: self.cfg.robot,
            best_particle: best.particle,
            best_fitness: best.fitness,
            best_evaluations: best.evaluations,
            best_weights: best.position,
            final_fitness: self.final_values.clone(),
            particles,
            evaluations: self.swarm.evaluations(),
            bests_used: self.swarm.bests_used(),
            dropped: self.rejected,
            timing: None,
            schedule,
            rejoined: self
                .rejoin
                .as_ref()
                .and_then(|r| Some((r.at_tick?, r.taken.clone()))),
        }))
    }
}

/// The particles robot `r` holds once every robot of the run is in it: its
/// block, but for those of the robots that may join; for one of those, its
/// share ([`home`]). Handed to it when it joins or comes back.
fn home_of(cfg: &AgentConfig, r: RobotId) -> Vec<ParticleId> {
    home(
        cfg.pso.population,
        cfg.robots as u32,
        cfg.max_robots() as u32,
        r as u32,
    )
}
