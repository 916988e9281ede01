//! [`AgentNode`]: every decision of the `robot-agent` process, sans-IO, around
//! its [`Body`]'s learner: the history it serves (every iteration report it sent or
//! heard, its final report, the world outages it saw), when it declares that the
//! run has started, when the world is gone and for how long, when a live world
//! has abandoned it, and when it may leave (its results collected, or `linger`
//! run out). Time comes in as `now` (time since the process started); the zenoh
//! edge only moves messages in and the node's [`AgentEvent`]s out.

use std::time::Duration;

use std::collections::{BTreeMap, BTreeSet};

use protocol::{
    encode, Collected, History, IterationReport, Joining, Observation, Outage, ParticleBest,
    ParticleState, RobotId,
};

use crate::config::AgentConfig;
use crate::learner::{Learner, Outgoing};
use crate::lockstep::LockstepAgent;
use crate::realtime::{RealtimeAgent, RealtimeConfig};

/// The body an agent drives, chosen once when the node is made: a robot of a
/// simulated world in lockstep, or a real body on the wall clock.
#[derive(Debug, Clone)]
pub enum Body {
    /// A robot of `sim-world` ([`LockstepAgent`]).
    Lockstep(Box<LockstepAgent>),
    /// A real body in real time ([`RealtimeAgent`]).
    Realtime(Box<RealtimeAgent>),
}

impl Body {
    /// The learning inside.
    pub fn learner(&self) -> &Learner {
        match self {
            Body::Lockstep(a) => a.learner(),
            Body::Realtime(a) => a.learner(),
        }
    }

    fn learner_mut(&mut self) -> &mut Learner {
        match self {
            Body::Lockstep(a) => a.learner_mut(),
            Body::Realtime(a) => a.learner_mut(),
        }
    }

    /// What it is doing, for telemetry ([`Learner::status`]).
    fn status(&self) -> protocol::telemetry::AgentStatus {
        match self {
            Body::Lockstep(a) => a.learner().status(a.assignment(), false),
            Body::Realtime(a) => {
                let (doing, recovering) = a.assignment();
                let mut status = a.learner().status(doing, recovering);
                status.timing = Some(a.timing());
                status
            }
        }
    }
}

/// The timings of an agent node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeConfig {
    /// How long a finished agent waits for a coordinator to collect its results.
    pub linger: Duration,
    /// A live world sends a live agent an observation at least every 200 ms: one
    /// that has sent nothing for this long has declared this agent dead.
    pub abandoned: Duration,
    /// How long a process started to bring its robot back (`--rejoin`) waits
    /// for the world's first observation before it gives up: the run is over,
    /// or its world is down.
    pub rejoin_patience: Duration,
    /// How long an observation may wait for records the world counts (asked
    /// for again every [`FETCH_AFTER`]) before this agent gives up on them:
    /// their publisher cannot reach it (no link between the two; peers do not
    /// relay). It then leaves with an error, and the others adopt its
    /// particles, before its wait stops the run: the world waits for this
    /// agent's command, and the other agents give up on a silent world after
    /// `abandoned`, so this must be shorter.
    pub unreachable: Duration,
}

impl Default for NodeConfig {
    fn default() -> Self {
        NodeConfig {
            linger: Duration::from_secs(600),
            abandoned: Duration::from_secs(10),
            rejoin_patience: Duration::from_secs(60),
            unreachable: Duration::from_secs(6),
        }
    }
}

/// Why an agent leaves.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Leaving {
    /// A coordinator has its results.
    Collected,
    /// Nobody collected them within the linger time.
    LingerOver,
    /// A planned leave (SIGTERM, or the script's): its notice is out, and a
    /// new process started with `--rejoin` brings the robot back.
    Planned,
    /// It came back (`--rejoin`) for a robot whose results a coordinator had
    /// already collected from the process before it: nothing to rejoin.
    TooLate,
}

/// How long an agent that leaves stays on the bus after its notice, so that
/// the notice reaches every peer before its liveliness token goes (a peer
/// that saw the token go first would take the leave for a death).
pub const LEAVE_GRACE: Duration = Duration::from_millis(500);

/// How long a simulated robot's agent asked to leave waits for the world's next
/// observation (to leave at a tick of the world) before it leaves anyway.
pub const LEAVE_WAIT: Duration = Duration::from_secs(2);

/// Why an agent gives up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AgentFailure {
    /// The live world sent nothing for too long: it declared this agent dead.
    #[error(
        "the world has sent this agent nothing for {0:.0} s although it is alive: it has declared \
         this agent dead (and the others adopted its particles); leaving"
    )]
    Abandoned(f64),
    /// A process started to bring its robot back heard from no world.
    #[error(
        "this agent came back to its run, but no world has sent it anything for {0:.0} s: the run \
         is over, or its world is down; leaving (start it again with --rejoin once the world is up)"
    )]
    NothingToRejoin(f64),
    /// Records the world counts for this agent never came, from publishers
    /// it cannot reach.
    #[error(
        "records of agent(s) {0:?} that the world counts for this agent have not reached it in \
         {1:.0} s of asking for them again: there is no link to them (peers do not relay); leaving \
         so that the run goes on without this robot (the others adopt its particles; start it \
         again with --rejoin)"
    )]
    Unreachable(Vec<RobotId>, f64),
    /// The coordinator collected the run's results while this agent was
    /// still learning.
    #[error(
        "the run is over and its results collected while this agent was still learning: the \
         others declared it dead while it was away (stopped or cut off for its lease or longer) \
         and finished the run without it; leaving"
    )]
    RunOverWithout,
    /// The body failed too many ticks in a row.
    #[error("{0}; leaving (the others adopt this agent's particles)")]
    Body(#[from] crate::realtime::BodyFailure),
}

/// What the node asks the edge to do or to tell. (An event lives only until
/// the edge has acted on it, so its size does not matter.)
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum AgentEvent {
    /// Publish this message.
    Send(Outgoing),
    /// Declare the `started` token: this agent has seen the world.
    DeclareStarted,
    /// Another agent died.
    AgentLost(RobotId),
    /// The world went while this agent was learning: it pauses.
    WorldLost,
    /// The world is back after this many seconds.
    WorldBack(f64),
    /// The run is over for this agent: it waits for a coordinator.
    RunOver,
    /// The process may leave.
    Leave(Result<Leaving, AgentFailure>),
    /// Ask the publishers of these records, by (publisher, number), for them
    /// again: an observation has waited [`FETCH_AFTER`] for them (the bus lost
    /// them). Their publishers answer from [`AgentNode::record`]; what comes
    /// back goes in as [`AgentNode::on_best`] and [`AgentNode::on_state`].
    Fetch(Vec<(RobotId, u32)>),
}

/// How long an observation waits for a record it counts before the agent asks
/// the record's publisher for it again, and then how often it asks.
pub const FETCH_AFTER: Duration = Duration::from_secs(1);

/// How many of its own records of the asynchronous schedule an agent keeps to
/// answer such a request (the oldest go first; a record is asked for seconds
/// after it was published, so a few hundred would do).
pub const RECORDS_KEPT: usize = 4096;

/// How long a robot the world says is back may go without this agent hearing
/// its process's liveliness token before it counts as lost again: its
/// process died before this agent heard of it, and the particles handed back
/// to it would otherwise be lost to the run. Well over a lease (1 s).
pub const JOIN_CONFIRM: Duration = Duration::from_secs(3);

/// The agent process's state machine, around its body.
#[derive(Debug, Clone)]
pub struct AgentNode {
    body: Body,
    config: NodeConfig,
    history: History,
    started: bool,
    world_up: bool,
    last_observation: Duration,
    /// Since when, and in which iteration, the world has been gone.
    outage: Option<(Duration, u32)>,
    linger_until: Option<Duration>,
    /// Messages the edge refused (decoding, validation, keys), for the final report.
    edge_drops: u64,
    iterations: u32,
    /// Robots whose notice of a planned leave this agent heard: their
    /// liveliness token going is no death.
    leaving: BTreeSet<RobotId>,
    /// This agent left (a planned leave) at this time: it goes after
    /// [`LEAVE_GRACE`].
    left_at: Option<Duration>,
    /// Its notice, sent again to a process of a robot out of the run that
    /// comes up meanwhile: one coming back would otherwise count it in from
    /// its token.
    left_notice: Option<protocol::Leaving>,
    /// Asked to leave at this time, waiting for the world's next observation.
    leave_asked_at: Option<Duration>,
    /// This agent's own records of the asynchronous schedule (bests and
    /// states), by number, the last [`RECORDS_KEPT`].
    own_records: BTreeMap<u32, Outgoing>,
    /// While an observation waits for records: when to ask for them again.
    next_fetch: Option<Duration>,
    /// Since when an observation has waited for records.
    waiting_since: Option<Duration>,
    /// The last liveliness seen of each other agent's token (up or down).
    tokens: BTreeMap<RobotId, bool>,
    /// Robots back in the run (or about to be) whose process this agent has
    /// not heard alive since: by when it must be, or they count as lost again
    /// once their return counts here (see [`JOIN_CONFIRM`]).
    doubtful: BTreeMap<RobotId, Duration>,
    /// A rejoiner's notice, and whether a world it may have gone to has gone
    /// since (before taking the robot back): the next world gets it again.
    notice: Option<(Joining, bool)>,
    /// A rejoiner on a real body (no world to say when it is back): when it
    /// takes the run's liveliness as its view of who is in it
    /// ([`Learner::take_view`]), [`JOIN_CONFIRM`] after it started, once the
    /// tokens of the others have come in.
    view_due: Option<Duration>,
    /// The other agents whose process came into the run in progress, by
    /// their `back` token ([`protocol::keys::back`]).
    backs: BTreeSet<RobotId>,
}

impl AgentNode {
    /// The agent of `cfg.robot` in the lockstep of a simulated world at `now`,
    /// with what it publishes first.
    pub fn new(
        cfg: AgentConfig,
        config: NodeConfig,
        now: Duration,
    ) -> (AgentNode, Vec<AgentEvent>) {
        let (agent, first) = LockstepAgent::new(cfg);
        AgentNode::around(Body::Lockstep(Box::new(agent)), first, config, now)
    }

    /// The agent of `cfg.robot` on a real body at `now`, with what it
    /// publishes first.
    pub fn realtime(
        cfg: AgentConfig,
        rt: RealtimeConfig,
        config: NodeConfig,
        now: Duration,
    ) -> (AgentNode, Vec<AgentEvent>) {
        let (agent, first) = RealtimeAgent::new(cfg, rt);
        AgentNode::around(Body::Realtime(Box::new(agent)), first, config, now)
    }

    /// A new agent of `cfg.robot` bringing its robot back into a run in
    /// progress (SPEC §9.3), on the body of `realtime` (`None`: a robot of the
    /// simulated world); `process` tells this process from the one before.
    pub fn rejoining(
        cfg: AgentConfig,
        realtime: Option<RealtimeConfig>,
        process: u64,
        config: NodeConfig,
        now: Duration,
    ) -> Result<(AgentNode, Vec<AgentEvent>), crate::config::ExperimentError> {
        let (body, first) = match realtime {
            None => {
                let (a, first) = LockstepAgent::rejoining(cfg, process)?;
                (Body::Lockstep(Box::new(a)), first)
            }
            Some(rt) => {
                let (a, first) = RealtimeAgent::rejoining(cfg, rt, process)?;
                (Body::Realtime(Box::new(a)), first)
            }
        };
        Ok(AgentNode::around(body, first, config, now))
    }

    fn around(
        body: Body,
        first: Vec<Outgoing>,
        config: NodeConfig,
        now: Duration,
    ) -> (AgentNode, Vec<AgentEvent>) {
        let cfg = body.learner().config();
        let (robot, iterations) = (cfg.robot, cfg.pso.iterations);
        let mut node = AgentNode {
            body,
            config,
            history: History {
                robot,
                ..History::default()
            },
            started: false,
            world_up: false,
            last_observation: now,
            outage: None,
            linger_until: None,
            edge_drops: 0,
            iterations,
            leaving: BTreeSet::new(),
            left_at: None,
            left_notice: None,
            leave_asked_at: None,
            own_records: BTreeMap::new(),
            next_fetch: None,
            waiting_since: None,
            tokens: BTreeMap::new(),
            doubtful: BTreeMap::new(),
            notice: None,
            view_due: None,
            backs: BTreeSet::new(),
        };
        if matches!(node.body, Body::Realtime(_)) && node.body.learner().is_rejoining() {
            node.view_due = Some(now + JOIN_CONFIRM);
        }
        let out = node.emit(first, now);
        (node, out)
    }

    /// An observation for this robot (checked against its key and the limits);
    /// a real body hears no world, and ignores it.
    pub fn on_observation(&mut self, obs: &Observation, now: Duration) -> Vec<AgentEvent> {
        let me = self.robot();
        let Body::Lockstep(agent) = &mut self.body else {
            return Vec::new();
        };
        if agent.learner().is_rejoining() && !self.started && !obs.joined.contains(&me) {
            // Not taken back yet: an observation for the process before this
            // one (the world sends a late agent's again until it declares it
            // lost), or from a world that has gone. Ours starts at our return.
            return Vec::new();
        }
        self.last_observation = now;
        let mut events = Vec::new();
        if agent.has_left() {
            return events;
        }
        if !self.started {
            // Tells a restarted world that this run is in progress.
            self.started = true;
            events.push(AgentEvent::DeclareStarted);
            // Back in a run in progress: who is in it now, by liveliness.
            self.take_view();
        }
        let Body::Lockstep(agent) = &mut self.body else {
            return events;
        };
        for r in &obs.joined {
            self.leaving.remove(r);
            if *r != me && self.tokens.get(r) != Some(&true) {
                self.doubtful.entry(*r).or_insert(now + JOIN_CONFIRM);
            }
        }
        let out = agent.on_observation(obs);
        events.extend(self.emit(out, now));
        events
    }

    /// Leave the run (a planned leave: SIGTERM before a battery swap, or the
    /// operator's): a simulated robot leaves at its next observation (the world
    /// takes it out), a real body at once (its wheels drive 0 from now on). The
    /// node then publishes the notice and, [`LEAVE_GRACE`] later, says
    /// `Leave(Ok(Planned))`. An agent whose run is over just leaves.
    pub fn leave(&mut self, now: Duration) -> Vec<AgentEvent> {
        if self.learner().is_done() {
            return vec![AgentEvent::Leave(Ok(Leaving::Planned))];
        }
        if self.learner().is_rejoining() && !self.started {
            // Not back yet: it holds nothing and has published nothing that
            // counts, and a notice numbered before its predecessor's records
            // would be void. Its token going tells the others.
            return vec![AgentEvent::Leave(Ok(Leaving::Planned))];
        }
        match &mut self.body {
            Body::Lockstep(a) if self.world_up => {
                a.ask_to_leave();
                self.leave_asked_at.get_or_insert(now);
                Vec::new()
            }
            Body::Lockstep(a) => {
                let out = a.leave_now();
                self.emit(out, now)
            }
            Body::Realtime(a) => {
                let out = a.leave();
                self.emit(out, now)
            }
        }
    }

    /// One control tick of a real body (see [`RealtimeAgent::tick`]): the wheel
    /// speeds to set, and the events. A body that failed too often gives
    /// `Leave(Err(..))` and wheels at 0; a simulated body has no ticks of its own.
    pub fn on_tick(
        &mut self,
        reading: Result<crate::body::Reading, String>,
        late: Duration,
        skipped: u64,
        now: Duration,
    ) -> ((f64, f64), Vec<AgentEvent>) {
        if !matches!(self.body, Body::Realtime(_)) {
            return ((0.0, 0.0), Vec::new());
        }
        self.last_observation = now;
        if self.view_due.is_some_and(|due| due <= now) {
            self.view_due = None;
            self.take_view();
        }
        let Body::Realtime(agent) = &mut self.body else {
            return ((0.0, 0.0), Vec::new());
        };
        match agent.tick(reading, late, skipped) {
            Ok(t) => (t.drive, self.emit(t.out, now)),
            Err(e) => ((0.0, 0.0), vec![AgentEvent::Leave(Err(e.into()))]),
        }
    }

    /// The wheels of a real body could not be set this tick.
    pub fn on_drive_failed(&mut self, why: &str) -> Vec<AgentEvent> {
        let Body::Realtime(agent) = &mut self.body else {
            return Vec::new();
        };
        match agent.drive_failed(why) {
            Ok(()) => Vec::new(),
            Err(e) => vec![AgentEvent::Leave(Err(e.into()))],
        }
    }

    /// The body and its learner.
    pub fn body(&self) -> &Body {
        &self.body
    }

    /// The learning inside.
    pub fn learner(&self) -> &Learner {
        self.body.learner()
    }

    /// Whether the run is over for this agent (its final report sent).
    pub fn is_done(&self) -> bool {
        self.learner().is_done()
    }

    /// What this agent is doing, for its telemetry.
    pub fn status(&self) -> protocol::telemetry::AgentStatus {
        self.body.status()
    }

    /// What this agent knows of the run's bookkeeping, for its history queryable.
    pub fn history(&self) -> &History {
        &self.history
    }

    /// The number of messages the edge has refused so far (it goes into the
    /// final report).
    pub fn set_edge_drops(&mut self, dropped: u64) {
        self.edge_drops = dropped;
    }

    fn robot(&self) -> RobotId {
        self.history.robot
    }

    /// The learner's messages as events, recording what the history keeps; marks
    /// the end of the run.
    fn emit(&mut self, out: Vec<Outgoing>, now: Duration) -> Vec<AgentEvent> {
        let mut events = Vec::with_capacity(out.len());
        for o in out {
            let o = match o {
                Outgoing::Leaving(l) => {
                    self.left_at.get_or_insert(now);
                    self.left_notice = Some(l.clone());
                    Outgoing::Leaving(l)
                }
                Outgoing::Joining(j) => {
                    self.notice = Some((j.clone(), false));
                    Outgoing::Joining(j)
                }
                Outgoing::Report(r) => {
                    self.history.reports.push(r.clone());
                    Outgoing::Report(r)
                }
                Outgoing::Final(mut f) => {
                    f.dropped += self.edge_drops;
                    self.history.final_report = Some(f.clone());
                    Outgoing::Final(f)
                }
                Outgoing::Best(b) if b.seq > 0 => {
                    self.keep(b.seq, Outgoing::Best(b.clone()));
                    Outgoing::Best(b)
                }
                Outgoing::State(s) if s.seq > 0 => {
                    self.keep(s.seq, Outgoing::State(s.clone()));
                    Outgoing::State(s)
                }
                o => o,
            };
            events.push(AgentEvent::Send(o));
        }
        if self.body.learner().is_done() && self.linger_until.is_none() {
            self.linger_until = Some(now + self.config.linger);
            events.push(AgentEvent::RunOver);
        }
        let waiting = matches!(&self.body, Body::Lockstep(a) if a.is_waiting());
        match (waiting, self.next_fetch) {
            (true, None) => {
                self.next_fetch = Some(now + FETCH_AFTER);
                self.waiting_since = Some(now);
            }
            (false, Some(_)) => {
                self.next_fetch = None;
                self.waiting_since = None;
            }
            _ => {}
        }
        events.extend(self.settle_doubts(now));
        events
    }

    /// Hands the learner of a process that came back who is in the run (the
    /// other agents whose liveliness token is up, but for those whose leaving
    /// notice it heard) and who came back before it
    /// ([`Learner::take_view`]).
    fn take_view(&mut self) {
        // Not one whose leaving notice it heard: its token stays up for a
        // grace after the notice.
        let present: Vec<RobotId> = self
            .tokens
            .iter()
            .filter(|(r, up)| **up && !self.leaving.contains(r))
            .map(|(r, _)| *r)
            .collect();
        self.body.learner_mut().take_view(&present, &self.backs);
    }

    /// A robot back in the run whose process this agent has not heard alive
    /// by its [`JOIN_CONFIRM`] deadline (or heard go before its return
    /// counted here) is lost again, once its return counts here.
    fn settle_doubts(&mut self, now: Duration) -> Vec<AgentEvent> {
        let due: Vec<RobotId> = self
            .doubtful
            .iter()
            .filter(|(r, by)| {
                **by <= now && self.tokens.get(r) != Some(&true) && self.body.learner().is_live(**r)
            })
            .map(|(r, _)| *r)
            .collect();
        let mut events = Vec::new();
        for r in due {
            self.doubtful.remove(&r);
            if self.leaving.contains(&r) {
                continue;
            }
            events.push(AgentEvent::AgentLost(r));
            let out = self.body.learner_mut().on_agent_lost(r);
            events.extend(self.emit(out, now));
        }
        events
    }

    /// Keeps one of this agent's records, for a peer that asks for it again.
    fn keep(&mut self, seq: u32, record: Outgoing) {
        self.own_records.insert(seq, record);
        while self.own_records.len() > RECORDS_KEPT {
            self.own_records.pop_first();
        }
    }

    /// This agent's record number `seq` of the asynchronous schedule (a
    /// `Best` or a `State`), if it is among the last [`RECORDS_KEPT`]: the
    /// answer to a peer that asks for it again ([`AgentEvent::Fetch`]).
    pub fn record(&self, seq: u32) -> Option<&Outgoing> {
        self.own_records.get(&seq)
    }

    /// The records to ask for again, when an observation has waited for them
    /// long enough: once after [`FETCH_AFTER`], then every [`FETCH_AFTER`].
    fn fetch_if_due(&mut self, now: Duration) -> Vec<AgentEvent> {
        if self.next_fetch.is_none_or(|t| now < t) {
            return Vec::new();
        }
        let missing = match &self.body {
            Body::Lockstep(a) => a.missing(),
            Body::Realtime(_) => Vec::new(),
        };
        if missing.is_empty() {
            self.next_fetch = None;
            self.waiting_since = None;
            return Vec::new();
        }
        let waited = now.saturating_sub(self.waiting_since.unwrap_or(now));
        if waited >= self.config.unreachable {
            let mut from: Vec<RobotId> = missing.iter().map(|(r, _)| *r).collect();
            from.dedup();
            return vec![AgentEvent::Leave(Err(AgentFailure::Unreachable(
                from,
                waited.as_secs_f64(),
            )))];
        }
        self.next_fetch = Some(now + FETCH_AFTER);
        vec![AgentEvent::Fetch(missing)]
    }

    /// Another agent's personal best.
    pub fn on_best(&mut self, best: ParticleBest, now: Duration) -> Vec<AgentEvent> {
        // In the lockstep a record waits until the world says it counts (and may
        // let a waiting observation be answered); a real body takes it now.
        let out = match &mut self.body {
            Body::Lockstep(a) => a.on_best(best),
            Body::Realtime(a) => a.learner_mut().on_best(best),
        };
        self.emit(out, now)
    }

    /// Another agent's particle state.
    pub fn on_state(&mut self, state: ParticleState, now: Duration) -> Vec<AgentEvent> {
        let out = match &mut self.body {
            Body::Lockstep(a) => a.on_state(state),
            Body::Realtime(a) => a.learner_mut().on_state(state),
        };
        self.emit(out, now)
    }

    /// Another agent's notice of a planned leave: its particles are adopted
    /// (in the lockstep, at the tick the world says it counts), and its
    /// liveliness token going is no death.
    pub fn on_leaving(&mut self, leaving: protocol::Leaving, now: Duration) -> Vec<AgentEvent> {
        if leaving.robot == self.robot() {
            return Vec::new();
        }
        self.leaving.insert(leaving.robot);
        let out = match &mut self.body {
            Body::Lockstep(a) => a.on_leaving(leaving),
            Body::Realtime(a) => a.learner_mut().on_leaving(&leaving),
        };
        self.emit(out, now)
    }

    /// A new process of another robot's agent comes back into the run. In
    /// the lockstep the world says when its robot is back (and this agent
    /// hands its particles back then); on a real body, with no world, now.
    pub fn on_joining(&mut self, j: &Joining, now: Duration) -> Vec<AgentEvent> {
        if j.robot == self.robot() {
            return Vec::new();
        }
        let Body::Realtime(a) = &mut self.body else {
            return Vec::new();
        };
        let dim = a.learner().config().pso.dim as u32;
        if j.dim != dim || j.body != a.learner().config().body.kind.name() {
            let alarm = format!(
                "agent {} came back with a `{}` body and a controller of dimension {}, but this run's \
                 are `{}` and {dim}: ignored",
                j.robot,
                j.body,
                j.dim,
                a.learner().config().body.kind
            );
            return self.emit(vec![Outgoing::Alarm(alarm)], now);
        }
        self.leaving.remove(&j.robot);
        if self.tokens.get(&j.robot) != Some(&true) {
            self.doubtful.entry(j.robot).or_insert(now + JOIN_CONFIRM);
        }
        let out = a.learner_mut().on_joined(j.robot, 0);
        self.emit(out, now)
    }

    /// An iteration report heard on the bus: kept for a coordinator that attaches
    /// later (ours are kept when we send them).
    pub fn on_report(&mut self, report: IterationReport) {
        if report.robot != self.robot() {
            self.history.reports.push(report);
        }
    }

    /// Another agent's liveliness changed.
    pub fn on_agent(&mut self, robot: RobotId, up: bool, now: Duration) -> Vec<AgentEvent> {
        if robot == self.robot() {
            return Vec::new();
        }
        self.tokens.insert(robot, up);
        if up {
            self.doubtful.remove(&robot);
            // A process of a robot out of the run that comes up while this
            // one leaves (one coming back) heard none of its notice: it would
            // take this agent for one of the run from its token until that
            // goes, and then for a death (the others took the leave at its
            // tick).
            if let Some(l) = self.left_notice.clone() {
                if !self.body.learner().is_live(robot) {
                    return vec![AgentEvent::Send(Outgoing::Leaving(l))];
                }
            }
            return Vec::new();
        }
        if self.leaving.contains(&robot) {
            return Vec::new();
        }
        if !self.body.learner().is_live(robot) {
            // A process of a robot out of the run went: a rejoiner, gone
            // before its return counts here. Lost again once it does (a
            // second loss of one already out changes nothing).
            self.doubtful.insert(robot, now);
            return Vec::new();
        }
        let out = self.body.learner_mut().on_agent_lost(robot);
        let mut events = vec![AgentEvent::AgentLost(robot)];
        events.extend(self.emit(out, now));
        events
    }

    /// Another agent's `back` token changed: its process came into the run
    /// in progress (up), or went (down). What a process that comes back later
    /// takes as who came back before it ([`Learner::take_view`]).
    pub fn on_back(&mut self, robot: RobotId, up: bool) {
        if up {
            self.backs.insert(robot);
        } else {
            self.backs.remove(&robot);
        }
    }

    /// The world's liveliness changed. A real body has no world: a stray world
    /// process changes nothing for it.
    pub fn on_world(&mut self, up: bool, now: Duration) -> Vec<AgentEvent> {
        if let Body::Realtime(_) = self.body {
            return Vec::new();
        }
        let mut events = Vec::new();
        if !up {
            if let Body::Lockstep(a) = &mut self.body {
                a.world_gone();
            }
        }
        let coming_back = self.body.learner().is_rejoining() && !self.started;
        if let Some((notice, world_went)) = self.notice.as_mut().filter(|_| coming_back) {
            if !up && self.world_up {
                // It may have had the notice, and taken it with it.
                *world_went = true;
            } else if up && *world_went {
                // A restarted world has not heard it: it would never take the
                // robot back (it does not count this process as an agent of
                // the run, having had no observation).
                *world_went = false;
                events.push(AgentEvent::Send(Outgoing::Joining(notice.clone())));
            }
        }
        let learning = self.started && !self.body.learner().is_done();
        if !up && self.world_up && learning {
            self.outage = Some((now, self.body.learner().swarm().iteration_under_way()));
            events.push(AgentEvent::WorldLost);
        }
        if up {
            if let Some((since, iteration)) = self.outage.take() {
                let seconds = now.saturating_sub(since).as_secs_f64();
                self.history.outages.push(Outage {
                    iteration: iteration.min(self.iterations + 1),
                    seconds,
                });
                events.push(AgentEvent::WorldBack(seconds));
            }
        }
        self.world_up = up;
        self.last_observation = now;
        events
    }

    /// A coordinator says whose results it has: it says so only once the run
    /// is over. An agent still learning then was declared dead while it was
    /// away (stopped, or cut off, for about a lease) and the others finished
    /// the run without it: it leaves, saying so, instead of waiting for a world
    /// that has gone for good.
    pub fn on_collected(&mut self, c: &Collected) -> Vec<AgentEvent> {
        if self.body.learner().is_done() {
            if c.robots.contains(&self.robot()) {
                return vec![AgentEvent::Leave(Ok(Leaving::Collected))];
            }
            return Vec::new();
        }
        if self.waits_to_rejoin() {
            // Back for a robot whose results were collected (its process
            // before this one finished the run): the world takes nobody back
            // for it, and there is nothing left to do.
            if c.robots.contains(&self.robot()) {
                return vec![AgentEvent::Leave(Ok(Leaving::TooLate))];
            }
            return Vec::new();
        }
        if self.left_at.is_none() {
            return vec![AgentEvent::Leave(Err(AgentFailure::RunOverWithout))];
        }
        Vec::new()
    }

    /// The clock: records to ask for again, abandonment by a live world, and
    /// the end of the linger time.
    pub fn on_timer(&mut self, now: Duration) -> Vec<AgentEvent> {
        if let Some(at) = self.left_at {
            if now >= at + LEAVE_GRACE {
                return vec![AgentEvent::Leave(Ok(Leaving::Planned))];
            }
            return Vec::new();
        }
        let mut events = self.fetch_if_due(now);
        events.extend(self.settle_doubts(now));
        if let Some(asked) = self.leave_asked_at {
            if now >= asked + LEAVE_WAIT {
                if let Body::Lockstep(a) = &mut self.body {
                    let out = a.leave_now();
                    events.extend(self.emit(out, now));
                    return events;
                }
            }
        }
        let silent = now.saturating_sub(self.last_observation);
        if self.waits_to_rejoin() && silent > self.config.rejoin_patience {
            events.push(AgentEvent::Leave(Err(AgentFailure::NothingToRejoin(
                silent.as_secs_f64(),
            ))));
            return events;
        }
        if self.may_be_abandoned() && silent > self.config.abandoned {
            events.push(AgentEvent::Leave(Err(AgentFailure::Abandoned(
                silent.as_secs_f64(),
            ))));
            return events;
        }
        match self.linger_until {
            Some(until) if now >= until => events.push(AgentEvent::Leave(Ok(Leaving::LingerOver))),
            _ => {}
        }
        events
    }

    /// The next moment [`AgentNode::on_timer`] has something to decide, if any:
    /// the end of the linger time, when a live world's silence would mean
    /// that it has abandoned this agent, or when to ask again for records an
    /// observation waits for. Nothing changes before it unless a
    /// message or a liveliness change comes in.
    pub fn poll_timeout(&self) -> Option<Duration> {
        if let Some(at) = self.left_at {
            return Some(at + LEAVE_GRACE);
        }
        let asked = self.leave_asked_at.map(|t| t + LEAVE_WAIT);
        let abandoned = self
            .may_be_abandoned()
            .then(|| self.last_observation + self.config.abandoned + Duration::from_nanos(1));
        // A doubt about a robot whose return does not count here yet is
        // settled when it does (an observation or a record), not by the clock.
        let doubt = self
            .doubtful
            .iter()
            .filter(|(r, _)| self.body.learner().is_live(**r) && self.tokens.get(r) != Some(&true))
            .map(|(_, by)| *by)
            .min();
        let rejoin = self
            .waits_to_rejoin()
            .then(|| self.last_observation + self.config.rejoin_patience + Duration::from_nanos(1));
        [
            abandoned,
            self.linger_until,
            asked,
            self.next_fetch,
            doubt,
            rejoin,
        ]
        .into_iter()
        .flatten()
        .min()
    }

    /// Whether a silent world would mean that it declared this agent dead: it
    /// is up, the run has started and this agent is still learning.
    fn may_be_abandoned(&self) -> bool {
        self.world_up && self.started && !self.body.learner().is_done() && self.left_at.is_none()
    }

    /// Whether this is a process of a simulated robot coming back that no
    /// world has sent anything yet.
    fn waits_to_rejoin(&self) -> bool {
        matches!(self.body, Body::Lockstep(_))
            && !self.started
            && self.body.learner().is_rejoining()
            && self.left_at.is_none()
    }

    /// Whether this agent has left the run (a planned leave) and waits out
    /// [`LEAVE_GRACE`].
    pub fn has_left(&self) -> bool {
        self.left_at.is_some()
    }

    /// The history as replies that each stay well under the codec's size limit:
    /// the reports in order, a few per reply, and the final report and the
    /// outages in the last one.
    pub fn history_chunks(&self) -> Vec<Vec<u8>> {
        history_chunks(&self.history)
    }
}

fn history_chunks(h: &History) -> Vec<Vec<u8>> {
    const BUDGET: usize = protocol::codec::MAX_MESSAGE_BYTES / 2;
    let mut chunks = Vec::new();
    let mut chunk = History {
        robot: h.robot,
        ..History::default()
    };
    let mut size = 0;
    for r in &h.reports {
        let n = encode(r).len();
        if !chunk.reports.is_empty() && size + n > BUDGET {
            chunks.push(encode(&chunk));
            chunk.reports.clear();
            size = 0;
        }
        chunk.reports.push(r.clone());
        size += n;
    }
    chunk.final_report = h.final_report.clone();
    chunk.outages = h.outages.clone();
    chunks.push(encode(&chunk));
    chunks
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PsoParams;
    use protocol::{decode, Intent, ParticleSummary, SlotId};

    fn config(robot: RobotId, robots: u16) -> AgentConfig {
        AgentConfig {
            robot,
            robots,
            joiners: 0,
            seed: 1,
            pso: PsoParams {
                population: 2 * robots as u32,
                iterations: 2,
                reevals: 0,
                ..PsoParams::obstacle_avoidance()
            },
            eval_ticks: 3,
            final_evaluations: 1,
            final_ticks: 2,
            max_wheel_speed: 0.25,
            fitness: Default::default(),
            sensors: 9,
            control_period_s: 0.032,
            body: Default::default(),
            leaves: Vec::new(),
        }
    }

    fn s(v: u64) -> Duration {
        Duration::from_secs(v)
    }

    fn obs(tick: u64, slot: Option<SlotId>) -> Observation {
        Observation {
            tick,
            robot: 0,
            epoch: 1,
            slot,
            readings: [7.0; 9],
            wheel_speeds: [0.0; 2],
            pausing: false,
            records: Vec::new(),
            joined: Vec::new(),
            hears: Vec::new(),
        }
    }

    fn commands(events: &[AgentEvent]) -> Vec<Intent> {
        events
            .iter()
            .filter_map(|e| match e {
                AgentEvent::Send(Outgoing::Command(c)) => Some(c.intent),
                _ => None,
            })
            .collect()
    }

    /// Plays the world for a lone agent until it says Done.
    fn run_alone(node: &mut AgentNode, now: Duration) -> Vec<AgentEvent> {
        let mut all = Vec::new();
        let mut slot = None;
        for tick in 0..1000 {
            let events = node.on_observation(&obs(tick, slot), now);
            let intent = commands(&events)[0];
            all.extend(events);
            match intent {
                Intent::Place(s) => slot = Some(s),
                Intent::Done => return all,
                _ => {}
            }
        }
        panic!("no end");
    }

    #[test]
    fn the_first_observation_declares_the_started_token_once() {
        let (mut n, _) = AgentNode::new(config(0, 1), NodeConfig::default(), s(0));
        let first = n.on_observation(&obs(0, None), s(1));
        assert_eq!(first[0], AgentEvent::DeclareStarted);
        let second = n.on_observation(&obs(1, None), s(1));
        assert!(!second.contains(&AgentEvent::DeclareStarted));
    }

    #[test]
    fn a_finished_agent_waits_for_its_collection_or_the_end_of_the_linger_time() {
        let cfg = NodeConfig {
            linger: s(30),
            ..NodeConfig::default()
        };
        let (mut n, _) = AgentNode::new(config(0, 1), cfg, s(0));
        let events = run_alone(&mut n, s(5));
        assert!(events.contains(&AgentEvent::RunOver));
        assert_eq!(n.poll_timeout(), Some(s(35)), "the end of the linger time");
        assert!(n.history().final_report.is_some());
        // Our own reports are in the history, each iteration once.
        let its: Vec<u32> = n.history().reports.iter().map(|r| r.iteration).collect();
        assert_eq!(its, vec![1, 2]);
        // Collected for someone else: stay.
        assert!(n.on_collected(&Collected { robots: vec![1] }).is_empty());
        assert!(n.on_timer(s(34)).is_empty());
        assert_eq!(
            n.on_timer(s(35)),
            vec![AgentEvent::Leave(Ok(Leaving::LingerOver))]
        );
        assert_eq!(
            n.on_collected(&Collected { robots: vec![0] }),
            vec![AgentEvent::Leave(Ok(Leaving::Collected))]
        );
    }

    #[test]
    fn an_agent_still_learning_when_the_run_is_collected_was_left_behind_and_leaves() {
        // The others declared it dead while it was away and finished the run:
        // the coordinator collected it. It must not wait for a world that has
        // gone for good.
        let (mut n, _) = AgentNode::new(config(0, 2), NodeConfig::default(), s(0));
        n.on_observation(&obs(0, None), s(1));
        assert!(!n.is_done());
        assert_eq!(
            n.on_collected(&Collected { robots: vec![1] }),
            vec![AgentEvent::Leave(Err(AgentFailure::RunOverWithout))]
        );
        // A process that has come back and waits for its first observation
        // knows its own ways of giving up (its patience).
        let mut cfg = config(0, 2);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        let (mut r, _) = AgentNode::rejoining(cfg, None, 7, NodeConfig::default(), s(0)).unwrap();
        assert!(r.on_collected(&Collected { robots: vec![1] }).is_empty());
    }

    #[test]
    fn a_world_outage_is_timed_and_kept_in_the_history() {
        let (mut n, _) = AgentNode::new(config(0, 1), NodeConfig::default(), s(0));
        n.on_world(true, s(0));
        n.on_observation(&obs(0, None), s(1));
        assert_eq!(n.on_world(false, s(2)), vec![AgentEvent::WorldLost]);
        assert_eq!(n.on_world(true, s(5)), vec![AgentEvent::WorldBack(3.0)]);
        assert_eq!(
            n.history().outages,
            vec![Outage {
                iteration: 1,
                seconds: 3.0
            }]
        );
        // A world that goes before the run started is no outage.
        let (mut m, _) = AgentNode::new(config(0, 1), NodeConfig::default(), s(0));
        m.on_world(true, s(0));
        assert!(m.on_world(false, s(1)).is_empty());
        assert!(m.on_world(true, s(2)).is_empty());
    }

    #[test]
    fn a_live_world_that_sends_nothing_for_too_long_has_abandoned_the_agent() {
        let (mut n, _) = AgentNode::new(config(0, 1), NodeConfig::default(), s(0));
        n.on_world(true, s(0));
        assert_eq!(n.poll_timeout(), None, "the run has not started");
        n.on_observation(&obs(0, None), s(1));
        // Abandoned once the world has been silent for more than 10 s.
        assert_eq!(n.poll_timeout(), Some(s(11) + Duration::from_nanos(1)));
        assert!(n.on_timer(s(11)).is_empty());
        assert_eq!(
            n.on_timer(s(12)),
            vec![AgentEvent::Leave(Err(AgentFailure::Abandoned(11.0)))]
        );
        // While the world is gone, silence is expected.
        n.on_world(false, s(12));
        assert_eq!(n.poll_timeout(), None);
        assert!(n.on_timer(s(60)).is_empty());
    }

    #[test]
    fn heard_reports_are_kept_and_the_history_comes_back_whole_from_its_chunks() {
        let (mut n, _) = AgentNode::new(config(1, 3), NodeConfig::default(), s(0));
        for it in 1..=40u32 {
            n.on_report(IterationReport {
                robot: 0,
                iteration: it.min(2),
                evaluations: it as u64,
                since: 0,
                particles: (0..200)
                    .map(|p| ParticleSummary {
                        particle: p % 6,
                        best_fitness: 0.1,
                        best_evaluations: 1,
                        evaluations: 2,
                        handed_back: false,
                    })
                    .collect(),
            });
        }
        let chunks = n.history_chunks();
        assert!(chunks.len() > 1, "40 big reports need several replies");
        let mut back = Vec::new();
        for c in &chunks {
            assert!(c.len() < protocol::codec::MAX_MESSAGE_BYTES);
            let h: History = decode(c).unwrap();
            assert_eq!(h.robot, 1);
            back.extend(h.reports);
        }
        assert_eq!(back, n.history().reports);
    }

    #[test]
    fn another_agents_death_is_passed_to_the_learner() {
        let (mut n, _) = AgentNode::new(config(0, 2), NodeConfig::default(), s(0));
        let events = n.on_agent(1, false, s(1));
        assert_eq!(events[0], AgentEvent::AgentLost(1));
        // It adopted robot 1's two particles and queued their evaluations.
        assert_eq!(n.learner().swarm().particles().count(), 4);
        assert!(n.on_agent(1, true, s(2)).is_empty());
    }

    /// The soak's finding: a rejoiner killed (or gone) before its return
    /// counts here. Its token went while its robot was out of the run; when
    /// the world's word that it is back counts, it is lost again, and its
    /// particles stay with the living instead of being handed to the dead.
    #[test]
    fn a_rejoiner_gone_before_its_return_counts_is_lost_again_and_keeps_nothing() {
        let mut cfg = config(0, 2);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        let (mut n, _) = AgentNode::new(cfg, NodeConfig::default(), s(0));
        n.on_agent(1, true, s(0));
        assert_eq!(n.on_agent(1, false, s(1))[0], AgentEvent::AgentLost(1));
        assert_eq!(
            n.learner().swarm().particles().count(),
            4,
            "adopted 2 and 3"
        );
        // Its rejoiner comes up and goes before the world's word arrives.
        assert!(n.on_agent(1, true, s(2)).is_empty());
        assert!(
            n.on_agent(1, false, s(3)).is_empty(),
            "out already: no loss yet"
        );
        let mut back = obs(0, None);
        back.joined = vec![1];
        let events = n.on_observation(&back, s(4));
        assert!(events.contains(&AgentEvent::AgentLost(1)), "{events:?}");
        // Its own return is no doubt to an agent.
        let mut me_back = obs(1, None);
        me_back.joined = vec![0];
        n.on_observation(&me_back, s(5));
        assert!(!n
            .on_timer(s(5) + JOIN_CONFIRM)
            .contains(&AgentEvent::AgentLost(0)));
        assert!(!n.learner().is_live(1));
        assert_eq!(
            n.learner().swarm().particles().count(),
            4,
            "nothing handed to the dead"
        );
        assert_eq!(n.poll_timeout().filter(|t| *t <= s(4)), None, "no spin");
    }

    /// A process back in a run in progress heard none of its past: at its
    /// return it takes who is in the run from the liveliness tokens it holds
    /// (and who came back before it from their `back` tokens), so that it
    /// names the adopter the others name. Robot 2 comes back; then one agent
    /// dies, and it adopts exactly when the rule names it.
    #[test]
    fn a_rejoiner_takes_who_is_in_the_run_from_liveliness_at_its_return() {
        for (tokens, back, dies, adopts) in [
            // 0 and 1 died before it started: when 3 dies too, it is the last
            // agent and takes every particle (those it never heard adopted,
            // and its own, still on their way from 3).
            (vec![3], vec![], 3, (0..8).collect()),
            (vec![0, 3], vec![], 3, vec![]),
            // 0 and 3 came back before it: passed over, as it is, while an
            // agent of the start can adopt; none can, and it comes first.
            (vec![0, 1, 3], vec![0, 3], 1, vec![2, 3]),
            (vec![0, 1, 3], vec![0], 1, vec![]),
        ] {
            let what = format!("tokens {tokens:?}, back {back:?}, {dies} dies");
            let mut cfg = config(2, 4);
            cfg.pso.schedule = crate::Schedule::Asynchronous;
            let (mut n, _) =
                AgentNode::rejoining(cfg, None, 7, NodeConfig::default(), s(0)).unwrap();
            n.on_world(true, s(0));
            for r in &tokens {
                n.on_agent(*r, true, s(0));
            }
            for r in &back {
                n.on_back(*r, true);
            }
            let mut me_back = obs(10, None);
            me_back.robot = 2;
            me_back.joined = vec![2];
            n.on_observation(&me_back, s(1));
            for r in 0..4 {
                assert_eq!(
                    n.learner().is_live(r),
                    r == 2 || tokens.contains(&r),
                    "{what}: robot {r}"
                );
            }
            n.on_agent(dies, false, s(2));
            let mut held: Vec<u32> = n.learner().swarm().particles().map(|p| p.id).collect();
            held.sort_unstable();
            assert_eq!(held, adopts, "{what}");
        }
    }

    /// A robot the world says is back whose process this agent never hears:
    /// lost again after [`JOIN_CONFIRM`]; one heard in time stays.
    #[test]
    fn a_return_whose_process_is_never_heard_is_a_loss_after_the_confirmation_time() {
        for heard in [false, true] {
            let mut cfg = config(0, 2);
            cfg.pso.schedule = crate::Schedule::Asynchronous;
            let (mut n, _) = AgentNode::new(cfg, NodeConfig::default(), s(0));
            n.on_agent(1, true, s(0));
            n.on_agent(1, false, s(1));
            let mut back = obs(0, None);
            back.joined = vec![1];
            let events = n.on_observation(&back, s(2));
            assert!(!events.contains(&AgentEvent::AgentLost(1)), "{events:?}");
            assert!(n.learner().is_live(1));
            assert!(n.poll_timeout().unwrap() <= s(2) + JOIN_CONFIRM);
            if heard {
                n.on_agent(1, true, s(3));
            }
            let events = n.on_timer(s(2) + JOIN_CONFIRM);
            assert_eq!(
                events.contains(&AgentEvent::AgentLost(1)),
                !heard,
                "{events:?}"
            );
            assert_eq!(n.learner().is_live(1), heard);
        }
    }

    /// A rejoiner asked to leave before the world has sent it anything leaves
    /// at once and sends no notice: it holds nothing, and its notice would be
    /// numbered before its predecessor's records (void).
    #[test]
    fn a_rejoiner_asked_to_leave_before_its_first_observation_just_goes() {
        let mut cfg = config(1, 2);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        let (mut n, _) = AgentNode::rejoining(cfg, None, 7, NodeConfig::default(), s(0)).unwrap();
        n.on_world(true, s(0));
        assert_eq!(n.leave(s(1)), vec![AgentEvent::Leave(Ok(Leaving::Planned))]);
    }

    /// A rejoiner whose world went before taking the robot back sends its
    /// notice again to the next world (which would not count it otherwise),
    /// once per world gone, and not once it is back.
    #[test]
    fn a_rejoiner_sends_its_notice_again_to_a_restarted_world_until_it_is_back() {
        let mut cfg = config(1, 2);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        let (mut n, first) =
            AgentNode::rejoining(cfg, None, 7, NodeConfig::default(), s(0)).unwrap();
        let notice = first
            .iter()
            .find_map(|e| match e {
                AgentEvent::Send(Outgoing::Joining(j)) => Some(j.clone()),
                _ => None,
            })
            .expect("a notice");
        let again = |events: &[AgentEvent]| {
            events
                .iter()
                .filter(|e| **e == AgentEvent::Send(Outgoing::Joining(notice.clone())))
                .count()
        };
        assert_eq!(again(&n.on_world(true, s(0))), 0, "the first world has it");
        assert_eq!(again(&n.on_world(false, s(1))), 0);
        assert_eq!(again(&n.on_world(true, s(2))), 1, "a new world");
        assert_eq!(again(&n.on_world(true, s(3))), 0, "once");
        // Taken back: its first observation; a world restarting now resumes
        // it by its `started` token, with no notice.
        let obs = Observation {
            tick: 5,
            robot: 1,
            epoch: 2,
            slot: None,
            readings: [0.0; protocol::NUM_SENSORS],
            wheel_speeds: [0.0; 2],
            pausing: false,
            records: vec![0, 0],
            joined: vec![1],
            hears: Vec::new(),
        };
        n.on_observation(&obs, s(4));
        assert_eq!(again(&n.on_world(false, s(5))), 0);
        assert_eq!(again(&n.on_world(true, s(6))), 0);
    }

    /// A process that comes back after its run ended (or while its world is
    /// down for good) does not wait for ever.
    #[test]
    fn a_rejoiner_that_no_world_ever_answers_gives_up_after_its_patience() {
        let mut cfg = config(1, 2);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        let config = NodeConfig {
            rejoin_patience: s(20),
            ..NodeConfig::default()
        };
        let (mut n, _) = AgentNode::rejoining(cfg, None, 7, config, s(0)).unwrap();
        assert_eq!(n.poll_timeout(), Some(s(20) + Duration::from_nanos(1)));
        assert!(n.on_timer(s(20)).is_empty());
        let events = n.on_timer(s(21));
        assert!(
            matches!(
                &events[..],
                [AgentEvent::Leave(Err(AgentFailure::NothingToRejoin(_)))]
            ),
            "{events:?}"
        );
    }

    #[test]
    fn a_robot_that_left_by_notice_is_no_death_when_its_token_goes() {
        let mut cfg = config(0, 2);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        let (mut n, _) = AgentNode::new(cfg, NodeConfig::default(), s(0));
        let notice = protocol::Leaving {
            robot: 1,
            seq: 3,
            tick: 10,
            particles: vec![2, 3],
        };
        n.on_leaving(notice, s(1));
        assert!(n.on_agent(1, false, s(2)).is_empty(), "not a death");
        // It adopts them when the world says the notice counts, not before.
        assert_eq!(n.learner().swarm().particles().count(), 2);
    }

    #[test]
    fn a_leaver_tells_a_process_that_comes_up_in_its_grace_and_a_rejoiner_that_heard_counts_it_out()
    {
        // Found by the chaos (seed 686): a process that came back while agents
        // that had left were still in their grace counted them in from their
        // tokens, and took their going for deaths the others never saw.
        let mut cfg = config(0, 3);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        let (mut n, _) = AgentNode::new(cfg, NodeConfig::default(), s(0));
        n.on_world(true, s(0));
        for r in [1, 2] {
            n.on_agent(r, true, s(0));
        }
        n.on_agent(1, false, s(0));
        n.on_observation(&obs(0, None), s(1));
        n.leave(s(1));
        let events = n.on_observation(&obs(1, None), s(1));
        let notice = events.iter().find_map(|e| match e {
            AgentEvent::Send(Outgoing::Leaving(l)) => Some(l.clone()),
            _ => None,
        });
        let notice = notice.expect("its notice");
        assert_eq!(
            n.on_agent(1, true, s(1)),
            vec![AgentEvent::Send(Outgoing::Leaving(notice.clone()))],
            "a process of a robot out of the run that comes up hears it again"
        );
        assert!(
            n.on_agent(2, true, s(1)).is_empty(),
            "one of the run heard it"
        );
        // The rejoiner of robot 1 hears it before the world takes it back:
        // agent 0 is not in the run for it, though its token is still up.
        let mut cfg = config(1, 3);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        for heard in [false, true] {
            let (mut r, _) =
                AgentNode::rejoining(cfg.clone(), None, 7, NodeConfig::default(), s(0)).unwrap();
            r.on_world(true, s(0));
            r.on_agent(0, true, s(0));
            if heard {
                r.on_leaving(notice.clone(), s(0));
            }
            let mut back = obs(10, None);
            back.robot = 1;
            back.joined = vec![1];
            r.on_observation(&back, s(1));
            assert_eq!(r.learner().is_live(0), !heard, "heard {heard}");
        }
    }

    #[test]
    fn an_agent_asked_to_leave_leaves_at_the_next_observation_or_after_a_wait() {
        let mut cfg = config(0, 1);
        cfg.pso.schedule = crate::Schedule::Asynchronous;
        let (mut n, _) = AgentNode::new(cfg.clone(), NodeConfig::default(), s(0));
        n.on_world(true, s(0));
        n.on_observation(&obs(0, None), s(1));
        assert!(
            n.leave(s(2)).is_empty(),
            "it leaves at the next tick of the world"
        );
        let events = n.on_observation(&obs(1, None), s(2));
        assert_eq!(commands(&events), vec![Intent::Leave]);
        assert!(events
            .iter()
            .any(|e| matches!(e, AgentEvent::Send(Outgoing::Leaving(l)) if l.tick == 1)));
        assert!(n.has_left());
        assert!(n.on_observation(&obs(2, None), s(2)).is_empty(), "gone");
        assert_eq!(n.poll_timeout(), Some(s(2) + LEAVE_GRACE));
        assert_eq!(
            n.on_timer(s(3)),
            vec![AgentEvent::Leave(Ok(Leaving::Planned))]
        );
        // With a world that says nothing, it leaves anyway after LEAVE_WAIT.
        let (mut m, _) = AgentNode::new(cfg, NodeConfig::default(), s(0));
        m.on_world(true, s(0));
        m.on_observation(&obs(0, None), s(1));
        m.leave(s(2));
        assert_eq!(m.poll_timeout(), Some(s(2) + LEAVE_WAIT));
        let events = m.on_timer(s(2) + LEAVE_WAIT);
        assert!(events
            .iter()
            .any(|e| matches!(e, AgentEvent::Send(Outgoing::Leaving(_)))));
        assert!(m.has_left());
    }
}
