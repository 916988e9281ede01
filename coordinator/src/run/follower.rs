//! [`Follower`]: the coordinator's books of a distributed run, sans-IO. It takes
//! the agents' reports, final reports and histories and the liveliness of every
//! process, with the time passed in, and keeps the faults (deaths with who
//! adopted what, world outages, a re-attachment), the learning curve and the
//! end of the run; [`Follower::outcome`] shapes the result as the local driver's.
//! The coordinator never moves a particle: this is bookkeeping only.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use protocol::keys::{Role, Who};
use protocol::{encode, Collected, FinalReport, History, IterationReport, RobotId};
use robot_agent::swarm::block;

use crate::run::config::RunConfig;
use crate::run::output::{Fault, FaultKind};
use crate::run::result::RunResult;
use crate::run::rows::{rows_from_reports, IterationRow};

/// What the distributed run gave, beyond the result.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The result, shaped as the local driver's.
    pub result: RunResult,
    /// Faults seen: deaths with who adopted what, world losses, re-attachment,
    /// particles lost to a failed adoption.
    pub faults: Vec<Fault>,
    /// Invalid messages dropped, by the coordinator and (in total) by the agents.
    pub dropped: u64,
    /// The particles each agent held at the end.
    pub holders: BTreeMap<RobotId, Vec<u32>>,
    /// How each real-time agent's control ticks kept time (real bodies only).
    pub timing: BTreeMap<RobotId, protocol::TickTiming>,
}

/// Something worth telling the operator.
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// The world went before the end: the agents pause.
    WorldLost,
    /// The world is back after this many seconds.
    WorldBack(f64),
    /// An agent died before its final report.
    AgentLost(usize),
    /// An agent declared dead appeared again; it is ignored unless it comes
    /// back into the run (`--rejoin`).
    DeadReappeared(usize),
    /// An agent left the run (a planned leave) at this world tick; the others
    /// adopt these particles.
    Left(usize, u64, Vec<u32>),
    /// A new process of this robot's agent comes back into the run.
    Rejoining(usize),
    /// A robot that was not in the run's start joins it (`max_robots`).
    Joining(usize),
    /// A process of a robot of another body or controller tried to come back.
    RejoinRefused(usize, String),
}

/// A run that has made no progress for too long: no agent reported an
/// iteration or its end ([`Follower::stall`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, thiserror::Error)]
#[error("{}", self.describe())]
pub struct Stall {
    /// Wall seconds since the last report.
    pub waited_s: f64,
    /// The bound it passed (`--stall-after`).
    pub bound_s: f64,
    /// The iteration waited for; `None`: the final reports.
    pub iteration: Option<u32>,
    /// The live agents it waited for.
    pub waiting_for: Vec<usize>,
    /// Whether the world was up (`None`: real bodies, no world).
    pub world_up: Option<bool>,
    /// Agents declared dead or gone so far.
    pub gone: Vec<usize>,
}

impl Stall {
    fn describe(&self) -> String {
        let what = match self.iteration {
            Some(k) => format!("the reports of iteration {k}"),
            None => "the final reports".into(),
        };
        let world = match self.world_up {
            Some(true) => "; the world is up",
            Some(false) => {
                "; the world is gone (restart it: sim-world --run NAME picks the run up)"
            }
            None => "",
        };
        format!(
            "no progress for {:.0} s (the bound is {:.0} s, `--stall-after`): waiting for {what}              from agents {:?}{world}; agents gone: {:?}",
            self.waited_s, self.bound_s, self.waiting_for, self.gone
        )
    }
}

/// How long a run may go without a report before it is a stall
/// (`--stall-after`): ten times the simulated time one iteration takes an
/// agent (its slots, each an evaluation and the largest pause before it; or the
/// final test, if longer), and at least a minute. A simulation runs at least as
/// fast as real time unless the machine is overloaded; real bodies run at it.
pub fn default_stall_after(config: &RunConfig) -> Duration {
    let slots = config.pso.population.div_ceil(config.robots as u32) as f64
        * (config.pso.reevals as f64 + 1.0);
    let pause = config.world.robot.pause_s[1].max(0.0);
    let iteration = slots * (config.eval_span_s + pause);
    let finals = config.final_evaluations as f64 * (config.final_span_s + pause);
    Duration::from_secs_f64((10.0 * iteration.max(finals)).max(60.0))
}

/// The books of one run.
#[derive(Debug, Clone)]
pub struct Follower {
    /// Robots of the run's start.
    robots: usize,
    /// Robots the run may hold: ids from `robots` on may join it.
    max_robots: usize,
    population: u32,
    started: Duration,
    slots_per_iteration: u64,
    iterations: u32,
    final_evaluations: u64,
    agents: Vec<bool>,
    world: bool,
    /// The robots are real bodies: no world takes part.
    worldless: bool,
    world_lost: Option<(usize, Duration)>,
    reports: Vec<IterationReport>,
    seen: BTreeSet<Vec<u8>>,
    finals: BTreeMap<RobotId, FinalReport>,
    faults: Vec<Fault>,
    rows_seen: usize,
    /// Agents declared dead: they are not waited for again, even if they
    /// reappear, unless they come back into the run.
    dead: Vec<bool>,
    /// Agents that left (a planned leave): their token going is no death.
    left: Vec<bool>,
    /// Agents whose process went (died or left) after its final report: the
    /// others adopt its particles, and a later report that lists them holds
    /// them, not this one.
    gone_after_final: Vec<bool>,
    /// Every leave and rejoin so far (a rejoin's tick and particles are filled
    /// in from its process's final report, or from its first iteration report
    /// if it died before its end).
    membership: Vec<crate::run::result::Membership>,
    /// For each entry of `membership`: the world tick the rejoining process
    /// came in at (the `since` of its reports), once one of them is heard.
    rejoin_since: Vec<Option<u64>>,
    control_period: f64,
    dim: usize,
    /// How long to wait for the world and every agent to be there.
    patience: Option<Duration>,
}

/// The world or some agents were not there in time.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "after {} s: world {}, agents missing {missing:?}",
    .waited.as_secs(),
    if *.world { "up" } else { "missing" }
)]
pub struct NotThere {
    /// How long it waited.
    pub waited: Duration,
    /// Whether the world was up.
    pub world: bool,
    /// The robots whose agent had not appeared.
    pub missing: Vec<usize>,
}

impl Follower {
    /// The books of `config` (validated), opened at `now`.
    pub fn new(config: &RunConfig, now: Duration) -> Follower {
        let robots = config.robots;
        let max_robots = config.max_robots();
        Follower {
            robots,
            max_robots,
            population: config.pso.population,
            started: now,
            slots_per_iteration: config.pso.population.div_ceil(robots as u32) as u64
                * (config.pso.reevals as u64 + 1),
            iterations: config.pso.iterations,
            final_evaluations: config.final_evaluations as u64,
            agents: vec![false; max_robots],
            // Real bodies need no world: it is never waited for.
            world: !config.body.kind.needs_world(),
            worldless: !config.body.kind.needs_world(),
            world_lost: None,
            reports: Vec::new(),
            seen: BTreeSet::new(),
            finals: BTreeMap::new(),
            faults: Vec::new(),
            rows_seen: 0,
            dead: vec![false; max_robots],
            // A robot that may join is out of the run until it does, as one
            // that left: its process appearing, or going, is no fault.
            left: (0..max_robots).map(|r| r >= robots).collect(),
            gone_after_final: vec![false; max_robots],
            membership: Vec::new(),
            rejoin_since: Vec::new(),
            control_period: config.world.control_period,
            dim: config.pso.dim,
            patience: None,
        }
    }

    /// These books, waiting at most `patience` from their opening for the world
    /// and every agent ([`Follower::poll_timeout`], [`Follower::on_timer`]).
    pub fn patient(mut self, patience: Duration) -> Follower {
        self.patience = Some(patience);
        self
    }

    /// The next moment [`Follower::on_timer`] has something to decide: the end
    /// of the patience while the world or an agent is still missing.
    pub fn poll_timeout(&self) -> Option<Duration> {
        let patience = self.patience?;
        (!self.everyone_is_there()).then(|| self.started + patience)
    }

    /// The clock: an error once the patience is over with someone missing.
    pub fn on_timer(&self, now: Duration) -> Result<(), NotThere> {
        match self.poll_timeout() {
            Some(deadline) if now >= deadline => {
                let (world, missing) = self.missing();
                Err(NotThere {
                    waited: now.saturating_sub(self.started),
                    world,
                    missing,
                })
            }
            _ => Ok(()),
        }
    }

    /// Slots of the whole run, for a progress bar.
    pub fn total_slots(&self) -> u64 {
        self.slots_per_iteration * self.iterations as u64 + self.final_evaluations
    }

    /// Slots in each iteration.
    pub fn slots_per_iteration(&self) -> u64 {
        self.slots_per_iteration
    }

    /// Whether the world and every agent are there (to start following).
    pub fn everyone_is_there(&self) -> bool {
        self.world && self.agents[..self.robots].iter().all(|a| *a)
    }

    /// Whether the world is up, and the robots whose agent has not appeared.
    pub fn missing(&self) -> (bool, Vec<usize>) {
        let agents = (0..self.robots).filter(|r| !self.agents[*r]).collect();
        (self.world, agents)
    }

    /// Live agents.
    pub fn live(&self) -> usize {
        self.agents.iter().filter(|a| **a).count()
    }

    /// Reports taken so far.
    pub fn reports(&self) -> &[IterationReport] {
        &self.reports
    }

    /// Takes a report, once (a history and the live stream may both bring it).
    /// A report of a process that came back, whose notice this coordinator
    /// never had, brings it back too.
    pub fn on_report(&mut self, r: IterationReport) -> Vec<Note> {
        let mut notes = Vec::new();
        if self.seen.insert(encode(&r)) {
            notes.extend(self.came_in_at(r.robot, r.since));
            self.reports.push(r);
        }
        notes
    }

    /// A process of `robot` that came into the run at world tick `since` was
    /// heard from: the newest rejoin of that robot not yet matched to a process
    /// is its (a process is heard only after its return was). Without one, its
    /// notice did not reach this coordinator (zenoh had no link to it yet when
    /// it was sent, or it came before this coordinator attached): its reports
    /// say it came back, and it is waited for again.
    fn came_in_at(&mut self, robot: RobotId, since: u64) -> Option<Note> {
        let r = robot as usize;
        if since == 0 || r >= self.max_robots {
            return None;
        }
        let of_robot = |i: &usize| {
            let e = &self.membership[*i];
            (e.event == "rejoin" || e.event == "join") && e.robot == robot
        };
        let known = (0..self.membership.len())
            .filter(of_robot)
            .any(|i| self.rejoin_since[i] == Some(since));
        if known {
            return None;
        }
        if let Some(i) = (0..self.membership.len())
            .filter(of_robot)
            .rfind(|i| self.rejoin_since[*i].is_none())
        {
            self.rejoin_since[i] = Some(since);
            return None;
        }
        let (event, note) = self.coming_in(r);
        self.dead[r] = false;
        self.left[r] = false;
        self.agents[r] = true;
        self.rejoin_since.push(Some(since));
        self.membership.push(crate::run::result::Membership {
            event: event.into(),
            robot,
            tick: since,
            sim_s: since as f64 * self.control_period,
            wall_s: None,
            particles: Vec::new(),
            particles_from: "none".into(),
        });
        Some(note)
    }

    /// What robot `r` coming into the run is ([`Membership::coming_in`]), and
    /// its note.
    fn coming_in(&self, r: usize) -> (&'static str, Note) {
        let event =
            crate::run::result::Membership::coming_in(r as RobotId, self.robots, &self.membership);
        let note = if event == "join" {
            Note::Joining(r)
        } else {
            Note::Rejoining(r)
        };
        (event, note)
    }

    /// The final reports taken so far, by robot.
    pub fn finals(&self) -> &BTreeMap<RobotId, FinalReport> {
        &self.finals
    }

    /// Takes an agent's final report.
    pub fn on_final(&mut self, f: FinalReport) {
        if let Some((tick, _)) = &f.rejoined {
            self.came_in_at(f.robot, *tick);
        }
        // Particles adopted from an agent gone after its own final report:
        // the report that lists them now holds them (an agent sends its
        // report again when what it holds changes after it).
        for (r, g) in self.finals.iter_mut() {
            if *r != f.robot && self.gone_after_final[*r as usize] {
                g.particles.retain(|p| !f.particles.contains(p));
            }
        }
        if let Some(gone) = self.gone_after_final.get_mut(f.robot as usize) {
            *gone = false;
        }
        self.finals.insert(f.robot, f);
    }

    /// How far the run has come, in reports taken (iterations and ends): a
    /// number that grows while the run makes progress.
    pub fn progress(&self) -> usize {
        self.reports.len() + self.finals.len()
    }

    /// What a run that has made no progress for `waited` (over the bound
    /// `bound`) waits for: the live agents that have not reported the
    /// iteration under way, or their end once every iteration is in.
    pub fn stall(&self, waited: Duration, bound: Duration) -> Stall {
        let k = self.iteration_under_way();
        let live = (0..self.max_robots).filter(|r| self.agents[*r] && !self.dead[*r]);
        let (iteration, waiting_for) = if k > self.iterations {
            let w = live
                .filter(|r| !self.finals.contains_key(&(*r as RobotId)))
                .collect();
            (None, w)
        } else {
            let w = live
                .filter(|r| {
                    !self
                        .reports
                        .iter()
                        .any(|p| p.robot as usize == *r && p.iteration >= k)
                })
                .collect();
            (Some(k), w)
        };
        Stall {
            waited_s: waited.as_secs_f64(),
            bound_s: bound.as_secs_f64(),
            iteration,
            waiting_for,
            world_up: (!self.worldless).then_some(self.world),
            // A robot that may join and has not is not gone.
            gone: (0..self.max_robots)
                .filter(|r| self.dead[*r] || (self.left[*r] && !self.agents[*r]))
                .filter(|r| {
                    *r < self.robots || self.membership.iter().any(|e| e.robot as usize == *r)
                })
                .collect(),
        }
    }

    /// The rows of every iteration every agent has reported, so far.
    pub fn rows(&self) -> Vec<IterationRow> {
        rows_from_reports(&self.reports, self.population)
    }

    /// The first iteration not yet reported by everybody.
    pub fn iteration_under_way(&self) -> u32 {
        rows_from_reports(&self.reports, self.population)
            .last()
            .map_or(1, |r| r.iteration + 1)
    }

    /// A process's liveliness changed at `now`.
    pub fn on_alive(&mut self, role: Role, id: u32, up: bool, now: Duration) -> Vec<Note> {
        let at_s = now.saturating_sub(self.started).as_secs_f64();
        let mut notes = Vec::new();
        match role {
            Role::World if self.worldless => {}
            Role::World => {
                if up && !self.world {
                    if let Some((i, since)) = self.world_lost.take() {
                        let seconds = now.saturating_sub(since).as_secs_f64();
                        self.faults[i].kind = FaultKind::WorldBack { seconds };
                        notes.push(Note::WorldBack(seconds));
                    }
                } else if !up && self.world && !self.is_over() {
                    self.faults.push(Fault {
                        who: Some(Who::WORLD),
                        kind: FaultKind::WorldLost,
                        iteration: self.iteration_under_way(),
                        at_s,
                    });
                    self.world_lost = Some((self.faults.len() - 1, now));
                    notes.push(Note::WorldLost);
                }
                self.world = up;
            }
            Role::Agent => {
                let r = id as usize;
                if r >= self.max_robots {
                    return notes;
                }
                if !up && self.finals.contains_key(&(r as RobotId)) {
                    self.gone_after_final[r] = true;
                }
                if !up && self.left[r] {
                    self.agents[r] = false;
                    return notes;
                }
                if up && self.left[r] {
                    // A process of a robot out of the run (it left, or may
                    // join): in the run once its notice or its reports say
                    // it came in, not before, so that the run's end never
                    // waits for one that was not taken in.
                    return notes;
                }
                if !up && self.agents[r] && !self.finals.contains_key(&(r as RobotId)) {
                    self.faults.push(Fault {
                        who: Some(Who::agent(r as RobotId)),
                        kind: FaultKind::AgentLost {
                            before_attach: false,
                            adopted: None,
                        },
                        iteration: self.iteration_under_way(),
                        at_s,
                    });
                    self.dead[r] = true;
                    notes.push(Note::AgentLost(r));
                }
                if up && self.dead[r] {
                    notes.push(Note::DeadReappeared(r));
                    return notes;
                }
                self.agents[r] = up;
            }
            Role::Coordinator => {}
        }
        notes
    }

    /// An agent's notice of a planned leave, at `now`.
    pub fn on_leaving(&mut self, l: &protocol::Leaving, now: Duration) -> Vec<Note> {
        let r = l.robot as usize;
        if r >= self.max_robots || self.left[r] {
            return Vec::new();
        }
        self.left[r] = true;
        self.rejoin_since.push(None);
        self.membership.push(crate::run::result::Membership {
            event: "leave".into(),
            robot: l.robot,
            tick: l.tick,
            sim_s: l.tick as f64 * self.control_period,
            wall_s: Some(now.saturating_sub(self.started).as_secs_f64()),
            particles: l.particles.clone(),
            particles_from: "leave notice".into(),
        });
        vec![Note::Left(r, l.tick, l.particles.clone())]
    }

    /// A new process of robot `j.robot`'s agent comes back into the run at
    /// `now` (after a leave or a death): it is waited for again. One with
    /// another body kind than the run's, or another controller's dimension,
    /// is refused (the world and the agents refuse it too).
    pub fn on_joining(&mut self, j: &protocol::Joining, now: Duration) -> Vec<Note> {
        let r = j.robot as usize;
        if r >= self.max_robots {
            return Vec::new();
        }
        let kind = if self.worldless { None } else { Some("sim") };
        if kind.is_some_and(|k| k != j.body) || j.dim as usize != self.dim {
            return vec![Note::RejoinRefused(
                r,
                format!(
                    "agent {r} tried to come back with a `{}` body and a controller of dimension {}: \
                     not this run's ({} weights); refused",
                    j.body, j.dim, self.dim
                ),
            )];
        }
        if self.finals.contains_key(&(r as RobotId)) {
            // Its process before this one finished the run: the world takes
            // nobody back for it, and its results are in (the new process
            // leaves when they are collected). Waiting for this one's final
            // report would hold the run's end until it gave up. A robot whose
            // agent died before its final report is taken back even while the
            // others run their final test, and waited for: the holders hand
            // its particles back, and send their own reports again.
            return vec![Note::RejoinRefused(
                r,
                format!(
                    "agent {r} came back after its results were in (its process before this one \
                     finished the run): nothing to rejoin; ignored"
                ),
            )];
        }
        if self.agents[r] && !self.left[r] && !self.dead[r] {
            return Vec::new();
        }
        let (event, note) = self.coming_in(r);
        self.dead[r] = false;
        self.left[r] = false;
        self.agents[r] = true;
        self.finals.remove(&(r as RobotId));
        self.rejoin_since.push(None);
        self.membership.push(crate::run::result::Membership {
            event: event.into(),
            robot: j.robot,
            tick: 0,
            sim_s: 0.0,
            wall_s: Some(now.saturating_sub(self.started).as_secs_f64()),
            particles: Vec::new(),
            particles_from: "none".into(),
        });
        vec![note]
    }

    /// Catches up on a run in progress from the agents' histories, for a
    /// coordinator that attaches after the first one died: every report so far,
    /// the final reports, the world outages the agents saw, the re-attachment,
    /// and the agents that died before it (their `at_s` is 0: nobody here knows
    /// when). Call once the live agents' liveliness has been taken.
    pub fn attach(&mut self, histories: Vec<History>) {
        // Every agent saw the same world outages: take the longest list.
        let mut outages = Vec::new();
        for h in histories {
            if h.outages.len() > outages.len() {
                outages = h.outages;
            }
            for r in h.reports {
                let _ = self.on_report(r);
            }
            if let Some(fin) = h.final_report {
                self.on_final(fin);
            }
        }
        for o in outages {
            self.faults.push(Fault {
                who: Some(Who::WORLD),
                kind: FaultKind::WorldBack { seconds: o.seconds },
                iteration: o.iteration,
                at_s: 0.0,
            });
        }
        self.faults.push(Fault {
            who: Some(Who::COORDINATOR),
            kind: FaultKind::Reattached,
            iteration: self.iteration_under_way(),
            at_s: 0.0,
        });
        for r in 0..self.robots {
            if !self.agents[r] && !self.finals.contains_key(&(r as RobotId)) {
                // Its last report, heard by the others, says when.
                let last = self.reports.iter().filter(|x| x.robot as usize == r);
                self.faults.push(Fault {
                    who: Some(Who::agent(r as RobotId)),
                    kind: FaultKind::AgentLost {
                        before_attach: true,
                        adopted: None,
                    },
                    iteration: last.map(|x| x.iteration).max().unwrap_or(0) + 1,
                    at_s: 0.0,
                });
                self.dead[r] = true;
            }
        }
    }

    /// Whether there is nothing left to follow: some final report came and every
    /// live agent has sent its own.
    pub fn is_over(&self) -> bool {
        !self.finals.is_empty()
            && (0..self.max_robots)
                .filter(|r| self.agents[*r])
                .all(|r| self.finals.contains_key(&(r as RobotId)))
    }

    /// Whether every agent is gone.
    pub fn all_gone(&self) -> bool {
        self.agents.iter().all(|a| !*a)
    }

    /// Whether nothing has been heard of any agent of the run.
    pub fn nobody(&self) -> bool {
        self.all_gone() && self.finals.is_empty()
    }

    /// The rows of the iterations completed since the last call.
    pub fn new_rows(&mut self) -> Vec<IterationRow> {
        let rows = rows_from_reports(&self.reports, self.population);
        let new = rows[self.rows_seen.min(rows.len())..].to_vec();
        self.rows_seen = rows.len();
        new
    }

    /// What tells the agents that their results are collected.
    pub fn collected(&self) -> Collected {
        Collected {
            robots: self.finals.keys().copied().collect(),
        }
    }

    /// Every leave and rejoin, each rejoin with the tick and particles of the
    /// final report of the process that came back.
    fn membership_now(&self) -> Vec<crate::run::result::Membership> {
        let mut m = self.membership.clone();
        for (e, since) in m.iter_mut().zip(&self.rejoin_since) {
            let Some(since) = *since else {
                // A process never heard from: it came back, and died before
                // it reported anything (tick 0, particles unknown).
                continue;
            };
            e.tick = since;
            e.sim_s = since as f64 * self.control_period;
            // Its final report says what it took back; for a process that
            // died before it, its reports say which personal bests it
            // re-evaluated as handed back (those count in the evaluations).
            let fin = self
                .finals
                .get(&e.robot)
                .and_then(|f| f.rejoined.clone())
                .filter(|(tick, _)| *tick == since);
            let reported = || {
                let mut ps: Vec<u32> = self
                    .reports
                    .iter()
                    .filter(|r| r.robot == e.robot && r.since == since)
                    .flat_map(|r| r.particles.iter().filter(|p| p.handed_back))
                    .map(|p| p.particle)
                    .collect();
                ps.sort_unstable();
                ps.dedup();
                ps
            };
            let heard = self
                .reports
                .iter()
                .any(|r| r.robot == e.robot && r.since == since);
            let (particles, from) = match (fin, heard) {
                (Some((_, particles)), _) => (particles, "final report"),
                (None, true) => (reported(), "reports"),
                // Known from a final report a later process of the robot
                // replaced, and no iteration report of its own.
                (None, false) => (Vec::new(), "none"),
            };
            e.particles = particles;
            e.particles_from = from.into();
        }
        m
    }

    /// The result of the run at `now`, as the local driver shapes it.
    pub fn outcome(&self, config: &RunConfig, now: Duration) -> anyhow::Result<Outcome> {
        let mut faults = self.faults.clone();
        // Who adopted what: where each dead agent's first block ended up.
        for f in faults.iter_mut() {
            let (Some(who), FaultKind::AgentLost { adopted, .. }) = (f.who, &mut f.kind) else {
                continue;
            };
            // Its first particles: its block, or a joiner's share.
            let own: Vec<u32> = if (who.id as usize) < self.robots {
                block(config.pso.population, self.robots as u32, who.id).collect()
            } else {
                robot_agent::swarm::home(
                    config.pso.population,
                    self.robots as u32,
                    self.max_robots as u32,
                    who.id,
                )
            };
            *adopted = Some(
                self.finals
                    .iter()
                    .filter_map(|(holder, fin)| {
                        let taken: Vec<u32> = fin
                            .particles
                            .iter()
                            .copied()
                            .filter(|p| own.contains(p))
                            .collect();
                        (!taken.is_empty()).then_some((*holder, taken))
                    })
                    .collect(),
            );
        }
        // Every particle must be held by someone at the end; say so loudly if not.
        let held: BTreeSet<u32> = self
            .finals
            .values()
            .flat_map(|f| f.particles.iter().copied())
            .collect();
        let lost: Vec<u32> = (0..config.pso.population)
            .filter(|p| !held.contains(p))
            .collect();
        if !lost.is_empty() {
            faults.push(Fault {
                who: None,
                kind: FaultKind::ParticlesLost { particles: lost },
                iteration: config.pso.iterations,
                at_s: now.saturating_sub(self.started).as_secs_f64(),
            });
        }
        let first = self
            .finals
            .values()
            .next()
            .ok_or_else(|| anyhow::anyhow!("no final report: the run did not end"))?;
        let mut final_fitness = Vec::new();
        for e in 0..config.final_evaluations as usize {
            for f in self.finals.values() {
                if let Some(v) = f.final_fitness.get(e) {
                    final_fitness.push(*v);
                }
            }
        }
        let iterations = rows_from_reports(&self.reports, config.pso.population);
        let dropped = self.finals.values().map(|f| f.dropped).sum::<u64>();
        let result = RunResult {
            config: config.clone(),
            best_particle: first.best_particle,
            best_weights: first.best_weights.clone(),
            best_fitness: first.best_fitness,
            best_evaluations: first.best_evaluations,
            final_fitness,
            evaluations: iterations.last().map_or(0, |r| r.evaluations),
            iterations,
            // The arena time of the schedule (SPEC §7), not counted tick by tick here.
            simulated_seconds: config.wall_clock_evaluation_time_s()
                + config.final_evaluations as f64 * config.final_span_s,
            wall_seconds: now.saturating_sub(self.started).as_secs_f64(),
            messages: self.finals.values().map(|f| f.bests_used).sum(),
            trajectories: Vec::new(),
            schedule: self
                .finals
                .iter()
                .map(|(r, f)| (*r, f.schedule.clone()))
                .collect(),
            membership: self.membership_now(),
        };
        let holders = self
            .finals
            .iter()
            .map(|(r, f)| (*r, f.particles.clone()))
            .collect();
        let timing = self
            .finals
            .iter()
            .filter_map(|(r, f)| Some((*r, f.timing.clone()?)))
            .collect();
        Ok(Outcome {
            result,
            faults,
            dropped,
            holders,
            timing,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{Outage, ParticleSummary};

    fn config() -> RunConfig {
        let mut c = RunConfig {
            robots: 3,
            final_evaluations: 2,
            ..RunConfig::default()
        };
        c.pso.population = 6;
        c.pso.iterations = 2;
        c.validate().unwrap();
        c
    }

    fn s(v: f64) -> Duration {
        Duration::from_secs_f64(v)
    }

    fn report(robot: RobotId, iteration: u32, particles: &[u32]) -> IterationReport {
        IterationReport {
            robot,
            iteration,
            evaluations: 4 * iteration as u64,
            since: 0,
            particles: particles
                .iter()
                .map(|&particle| ParticleSummary {
                    particle,
                    best_fitness: 0.1 * particle as f64,
                    best_evaluations: 2,
                    evaluations: 2 * iteration,
                    handed_back: false,
                })
                .collect(),
        }
    }

    fn fin(robot: RobotId, particles: Vec<u32>) -> FinalReport {
        FinalReport {
            robot,
            best_particle: 5,
            best_fitness: 0.5,
            best_evaluations: 4,
            best_weights: vec![0.0; 24],
            final_fitness: vec![0.4, 0.6],
            particles,
            evaluations: 8,
            bests_used: 3,
            dropped: 1,
            timing: None,
            schedule: Default::default(),
            rejoined: None,
        }
    }

    #[test]
    fn each_rejoin_is_told_by_its_own_process_even_one_that_died_before_its_end() {
        let mut f = Follower::new(&config(), s(0.0));
        everyone(&mut f);
        let leave = protocol::Leaving {
            robot: 1,
            seq: 0,
            tick: 40,
            particles: vec![2, 3],
        };
        let join = |epoch| protocol::Joining {
            robot: 1,
            epoch,
            at_tick: 0,
            body: "sim".into(),
            dim: 24,
        };
        f.on_leaving(&leave, s(1.0));
        f.on_joining(&join(1), s(2.0));
        // The first process back re-evaluates the personal bests of 2 and 3
        // handed back to it, from tick 100, reports once more, then dies.
        let mut back = IterationReport {
            since: 100,
            ..report(1, 1, &[2, 3])
        };
        for p in &mut back.particles {
            p.handed_back = true;
        }
        f.on_report(back);
        f.on_report(IterationReport {
            since: 100,
            ..report(1, 2, &[2, 3, 4])
        });
        f.on_leaving(&leave, s(3.0));
        f.on_joining(&join(2), s(4.0));
        // The second comes in at tick 500 and ends the run.
        f.on_report(IterationReport {
            since: 500,
            ..report(1, 2, &[2, 3])
        });
        f.on_final(FinalReport {
            rejoined: Some((500, vec![3])),
            ..fin(1, vec![2, 3])
        });
        let m = f.membership_now();
        let rejoins: Vec<(u64, Vec<u32>)> = m
            .iter()
            .filter(|e| e.event == "rejoin")
            .map(|e| (e.tick, e.particles.clone()))
            .collect();
        assert_eq!(rejoins, [(100, vec![2, 3]), (500, vec![3])], "{m:?}");
        let from: Vec<&str> = m.iter().map(|e| e.particles_from.as_str()).collect();
        assert_eq!(
            from,
            ["leave notice", "reports", "leave notice", "final report"]
        );
        assert_eq!(m.iter().filter(|e| e.event == "leave").count(), 2);
        let first = m.iter().find(|e| e.event == "rejoin").unwrap();
        assert_eq!(first.sim_s, 100.0 * f.control_period);
        // A third process, after the final report: nothing to come back to.
        f.on_leaving(&leave, s(5.0));
        let notes = f.on_joining(&join(3), s(6.0));
        assert!(
            matches!(notes[..], [Note::RejoinRefused(1, _)]),
            "{notes:?}"
        );
        let m = f.membership_now();
        assert_eq!(m.iter().filter(|e| e.event == "rejoin").count(), 2);
        // In another run, a process that dies before it reports is listed,
        // with nothing known of it.
        let mut f = Follower::new(&config(), s(0.0));
        everyone(&mut f);
        f.on_leaving(&leave, s(1.0));
        f.on_joining(&join(1), s(2.0));
        let m = f.membership_now();
        let last = m.iter().rfind(|e| e.event == "rejoin").unwrap();
        assert_eq!((last.tick, last.particles.len()), (0, 0), "{m:?}");
        assert_eq!(last.particles_from, "none");
    }

    fn everyone(f: &mut Follower) {
        f.on_alive(Role::World, 0, true, s(0.0));
        for r in 0..3 {
            f.on_alive(Role::Agent, r, true, s(0.0));
        }
    }

    #[test]
    fn a_stall_names_the_iteration_the_agents_it_waits_for_and_the_world() {
        let c = config();
        let mut f = Follower::new(&c, s(0.0));
        everyone(&mut f);
        let p0 = f.progress();
        f.on_report(report(0, 1, &[0, 1]));
        f.on_report(report(2, 1, &[4, 5]));
        assert_eq!(f.progress(), p0 + 2);
        f.on_alive(Role::World, 0, false, s(5.0));
        let st = f.stall(s(70.0), s(60.0));
        assert_eq!(st.iteration, Some(1));
        assert_eq!(st.waiting_for, vec![1]);
        assert_eq!(st.world_up, Some(false));
        let text = st.to_string();
        assert!(
            text.contains("iteration 1") && text.contains("[1]"),
            "{text}"
        );
        assert!(text.contains("the world is gone"), "{text}");
        // Every iteration in: it waits for the final reports of those without one.
        f.on_report(report(1, 1, &[2, 3]));
        for r in 0..3u16 {
            let own = [2 * r as u32, 2 * r as u32 + 1];
            f.on_report(report(r, 2, &own));
        }
        f.on_final(fin(1, vec![2, 3]));
        f.on_alive(Role::Agent, 2, false, s(80.0));
        let st = f.stall(s(70.0), s(60.0));
        assert_eq!(st.iteration, None);
        assert_eq!(st.waiting_for, vec![0]);
        assert_eq!(st.gone, vec![2]);
        assert!(st.to_string().contains("the final reports"), "{st}");
    }

    #[test]
    fn the_default_stall_bound_is_ten_iterations_of_simulated_time_and_at_least_a_minute() {
        let mut c = config();
        // 6 particles on 3 robots, 2 slots each with a re-evaluation: 4 of 30 s.
        c.eval_span_s = 30.0;
        assert_eq!(default_stall_after(&c), s(10.0 * 4.0 * 30.0));
        c.eval_span_s = 0.5;
        c.final_span_s = 0.5;
        assert_eq!(default_stall_after(&c), s(60.0));
        c.world.robot.pause_s = [0.0, 10.0];
        assert_eq!(default_stall_after(&c), s(10.0 * 4.0 * 10.5));
    }

    #[test]
    fn a_notice_after_the_first_final_report_is_refused_only_for_a_robot_whose_results_are_in() {
        let late = |robot| protocol::Joining {
            robot,
            epoch: 2,
            at_tick: 0,
            body: "sim".into(),
            dim: 24,
        };
        // Agent 1 died before its final report; agent 2 after its own.
        let mut f = Follower::new(&config(), s(10.0));
        everyone(&mut f);
        f.on_alive(Role::Agent, 1, false, s(12.5));
        f.on_final(fin(0, vec![0, 1, 2, 3]));
        f.on_final(fin(2, vec![4, 5]));
        f.on_alive(Role::Agent, 2, false, s(13.0));
        assert!(f.is_over());
        // A process for robot 2 comes too late: its results are in.
        f.on_alive(Role::Agent, 2, true, s(13.5));
        let notes = f.on_joining(&late(2), s(14.0));
        assert!(
            matches!(&notes[..], [Note::RejoinRefused(2, why)] if why.contains("results were in")),
            "{notes:?}"
        );
        assert!(f.is_over(), "nobody to wait for");
        assert!(f.membership_now().is_empty());
        // One for robot 1 is taken back while the final test runs: waited for.
        f.on_alive(Role::Agent, 1, true, s(14.5));
        let notes = f.on_joining(&late(1), s(15.0));
        assert!(
            !notes.iter().any(|n| matches!(n, Note::RejoinRefused(..))),
            "{notes:?}"
        );
        assert!(!f.is_over(), "agent 1 is back and waited for");
        assert_eq!(f.membership_now().len(), 1);
        f.on_final(FinalReport {
            rejoined: Some((300, vec![2, 3])),
            ..fin(1, vec![2, 3])
        });
        assert!(f.is_over());
    }

    #[test]
    fn a_rejoin_whose_notice_never_came_is_heard_from_its_reports() {
        // The soak saw it: zenoh had no link from the new process to the
        // coordinator when it sent its notice; the world took it back.
        let mut f = Follower::new(&config(), s(10.0));
        everyone(&mut f);
        f.on_alive(Role::Agent, 1, false, s(12.5));
        assert_eq!(
            f.on_alive(Role::Agent, 1, true, s(13.0)),
            vec![Note::DeadReappeared(1)]
        );
        f.on_final(fin(0, vec![0, 1]));
        f.on_final(fin(2, vec![4, 5]));
        assert!(f.is_over(), "agent 1 is dead, its robot not back");
        assert!(f.membership_now().is_empty());
        // Its reports say it came back before the end: it did.
        let mut back = IterationReport {
            since: 300,
            ..report(1, 2, &[2])
        };
        back.particles[0].handed_back = true;
        assert_eq!(f.on_report(back.clone()), vec![Note::Rejoining(1)]);
        assert!(f.on_report(back).is_empty(), "once");
        assert!(!f.is_over(), "agent 1 is back and waited for");
        let m = f.membership_now();
        assert_eq!(m.len(), 1, "{m:?}");
        assert_eq!(
            (m[0].event.as_str(), m[0].robot, m[0].tick),
            ("rejoin", 1, 300)
        );
        assert_eq!(
            (m[0].particles.clone(), m[0].particles_from.as_str()),
            (vec![2], "reports")
        );
        assert_eq!(m[0].wall_s, None, "not known: its notice never came");
        f.on_final(FinalReport {
            rejoined: Some((300, vec![2, 3])),
            ..fin(1, vec![2, 3])
        });
        assert!(f.is_over());
        assert_eq!(f.membership_now().len(), 1);
    }

    #[test]
    fn a_death_is_a_fault_with_its_time_iteration_and_adopter() {
        let mut f = Follower::new(&config(), s(10.0));
        everyone(&mut f);
        assert!(f.everyone_is_there());
        for r in 0..3u16 {
            f.on_report(report(r, 1, &[2 * r as u32, 2 * r as u32 + 1]));
        }
        assert_eq!(f.new_rows().len(), 1);
        assert!(f.new_rows().is_empty(), "each row once");
        assert_eq!(
            f.on_alive(Role::Agent, 1, false, s(12.5)),
            vec![Note::AgentLost(1)]
        );
        assert_eq!(
            f.on_alive(Role::Agent, 1, true, s(13.0)),
            vec![Note::DeadReappeared(1)]
        );
        f.on_final(fin(0, vec![0, 1]));
        assert!(!f.is_over(), "agent 2 is live and has not finished");
        f.on_final(fin(2, vec![4, 5, 2, 3]));
        assert!(f.is_over());
        let o = f.outcome(&config(), s(20.0)).unwrap();
        assert_eq!(o.faults.len(), 1);
        let fault = &o.faults[0];
        assert_eq!(
            (fault.who, fault.iteration, fault.at_s),
            (Some(Who::agent(1)), 2, 2.5)
        );
        assert_eq!(
            fault.kind,
            FaultKind::AgentLost {
                before_attach: false,
                adopted: Some(vec![(2, vec![2, 3])])
            }
        );
        assert_eq!(fault.what(), "died; particles [2, 3] adopted by agent 2");
        assert_eq!(o.result.final_fitness, vec![0.4, 0.4, 0.6, 0.6]);
        assert_eq!(o.result.messages, 6);
        assert_eq!(o.dropped, 2);
        assert_eq!(o.result.wall_seconds, 10.0);
        assert_eq!(f.collected().robots, vec![0, 2]);
    }

    #[test]
    fn waiting_for_the_world_and_the_agents_ends_with_who_was_missing() {
        let mut f = Follower::new(&config(), s(10.0)).patient(s(60.0));
        assert_eq!(f.poll_timeout(), Some(s(70.0)));
        f.on_alive(Role::World, 0, true, s(11.0));
        f.on_alive(Role::Agent, 1, true, s(12.0));
        assert_eq!(f.on_timer(s(69.0)), Ok(()));
        let e = f.on_timer(s(70.0)).unwrap_err();
        assert_eq!((e.world, e.missing.clone()), (true, vec![0, 2]));
        assert_eq!(e.to_string(), "after 60 s: world up, agents missing [0, 2]");
        f.on_alive(Role::Agent, 0, true, s(13.0));
        f.on_alive(Role::Agent, 2, true, s(14.0));
        assert_eq!(f.poll_timeout(), None, "everyone is there");
        assert_eq!(f.on_timer(s(100.0)), Ok(()));
    }

    #[test]
    fn a_world_outage_is_timed_and_particles_held_by_nobody_are_a_fault() {
        let mut f = Follower::new(&config(), s(0.0));
        everyone(&mut f);
        assert_eq!(
            f.on_alive(Role::World, 0, false, s(3.0)),
            vec![Note::WorldLost]
        );
        assert_eq!(
            f.on_alive(Role::World, 0, true, s(4.5)),
            vec![Note::WorldBack(1.5)]
        );
        for r in 0..3 {
            f.on_final(fin(r, vec![r as u32]));
        }
        let o = f.outcome(&config(), s(9.0)).unwrap();
        assert_eq!(o.faults[0].kind, FaultKind::WorldBack { seconds: 1.5 });
        assert_eq!(o.faults[0].what(), "lost; back after 1.5 s");
        assert_eq!(o.faults[0].at_s, 3.0);
        assert_eq!(o.faults[1].who, None);
        assert_eq!(
            o.faults[1].kind,
            FaultKind::ParticlesLost {
                particles: vec![3, 4, 5]
            }
        );
    }

    #[test]
    fn attaching_takes_the_histories_once_and_lists_what_happened_before() {
        let mut f = Follower::new(&config(), s(0.0));
        f.on_alive(Role::World, 0, true, s(0.0));
        f.on_alive(Role::Agent, 0, true, s(0.0));
        f.on_alive(Role::Agent, 2, true, s(0.0));
        let reports = vec![
            report(0, 1, &[0, 1]),
            report(1, 1, &[2, 3]),
            report(2, 1, &[4, 5]),
        ];
        let history = |robot, outages: Vec<Outage>| History {
            robot,
            reports: reports.clone(),
            final_report: None,
            outages,
        };
        let outage = Outage {
            iteration: 1,
            seconds: 2.0,
        };
        f.attach(vec![history(0, vec![]), history(2, vec![outage])]);
        assert_eq!(f.reports().len(), 3, "each report once");
        let o = {
            f.on_final(fin(0, vec![0, 1, 2, 3]));
            f.on_final(fin(2, vec![4, 5]));
            f.outcome(&config(), s(1.0)).unwrap()
        };
        let who: Vec<String> = o
            .faults
            .iter()
            .map(|x| x.who.unwrap().to_string())
            .collect();
        assert_eq!(who, ["world/0", "coordinator/0", "agent/1"]);
        assert_eq!(o.faults[2].iteration, 2, "after its last report");
        assert_eq!(
            o.faults[2].what(),
            "died before the coordinator re-attached; particles [2, 3] adopted by agent 0"
        );
        assert_eq!(o.result.iterations.len(), 1);
    }
}
