//! The in-process test bed of a distributed run (quinn-proto's `Pair`): the very
//! nodes the binaries run, one [`WorldNode`], one [`AgentNode`] per robot and the
//! coordinator's [`Follower`], on an in-memory bus under a virtual clock.
//!
//! Every message is encoded, routed by its key ([`protocol::keys`]) to the
//! processes that subscribe to it, and received through [`protocol::receive()`],
//! as `bus::Inbox` does; refused ones are counted. Liveliness tokens are events,
//! given to a process that starts later as history. While messages are in
//! flight the clock stands still (the bus has no latency); when none is, it
//! jumps to the earliest deadline any node names (`poll_timeout`) or the script
//! holds, and that node's timer runs.
//!
//! Faults are scripted ([`Scripted`]) on that clock and on the world's ticks: an
//! agent killed, an agent hung past its lease (and woken), the world killed and a
//! new one started, the coordinator lost and a new one attached. Each scenario of
//! the multi-process tests has a twin here that runs in milliseconds; where the
//! run must not change, the twin asserts it equal to the local driver.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::Duration;

use anyhow::{anyhow, bail};
use protocol::keys::{self, Key, Role};
use protocol::lease::{PauseDetector, DEFAULT_LEASE};
use protocol::receive::{receive, Message};
use protocol::{encode, Experiment, FinalReport, History, Limits, RobotId};
use robot_agent::config::AgentConfig;
use robot_agent::learner::Outgoing;
use robot_agent::node::{AgentEvent, AgentNode, Leaving};
use sim_world::lockstep::{world_from_experiment, Lockstep};
use sim_world::node::{Stats, WorldEvent, WorldNode};
use sim_world::World;

use crate::run::config::RunConfig;
use crate::run::follower::{Follower, Outcome};

/// The run name every mesh uses on its bus.
const RUN: &str = "mesh";

/// Messages in a row (the bus never quiet) with no robot moving, after which
/// the virtual clock moves on to the next timer: about ten seconds of a
/// world's idle ticks between real processes.
const SPIN: u64 = 200_000;

/// How often a coordinator tells the agents that their results are collected,
/// and for how long at most (as `coordinator run` does).
const RELEASE_EVERY: Duration = Duration::from_millis(300);
const RELEASE_FOR: Duration = Duration::from_secs(5);

/// A fault to cause, at a tick of the world that is up (ticks count from 0 in
/// each world), or after it on the virtual clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scripted {
    /// SIGKILL the agent of `robot` at the start of tick `tick`.
    Kill {
        /// The robot.
        robot: RobotId,
        /// The world tick.
        tick: u64,
    },
    /// SIGSTOP the agent of `robot` at tick `tick`, and SIGCONT it `duration`
    /// later: its lease runs out after one lease; woken after one or more,
    /// it notices and leaves (as `bus::PauseGuard` makes the binary do).
    Hang {
        /// The robot.
        robot: RobotId,
        /// The world tick.
        tick: u64,
        /// How long it is stopped.
        duration: Duration,
    },
    /// Kill the world at tick `tick`, and start a new one (a new epoch, the same
    /// experiment from the agents) `down` later.
    WorldRestart {
        /// The world tick.
        tick: u64,
        /// How long no world is up.
        down: Duration,
    },
    /// Kill the coordinator at tick `tick`, and attach a new one `after` later.
    Attach {
        /// The world tick.
        tick: u64,
        /// How long no coordinator is up.
        after: Duration,
    },
    /// SIGTERM the agent of `robot` at tick `tick`: a planned leave. As
    /// launch/spawn.sh does, a new process with `--rejoin` is started when it
    /// has left.
    Leave {
        /// The robot.
        robot: RobotId,
        /// The world tick.
        tick: u64,
    },
    /// Start a new agent process of `robot` with `--rejoin` at tick `tick` (after
    /// a kill: the same id brought back by hand).
    Rejoin {
        /// The robot.
        robot: RobotId,
        /// The world tick.
        tick: u64,
    },
    /// From tick `tick` on, the next record of the asynchronous schedule (a
    /// best or a state) that `from` publishes never reaches `to`, as zenoh
    /// loses one for a process whose subscriptions the publisher did not
    /// know yet. `to` asks `from` for it again ([`AgentEvent::Fetch`]).
    Lose {
        /// The publisher.
        from: RobotId,
        /// The agent that never gets it.
        to: RobotId,
        /// The world tick.
        tick: u64,
    },
    /// From tick `tick` on, `from` cannot reach `to` at all (no link between
    /// them, as zenoh showed for two peers whose connection failed: peers do
    /// not relay): none of the records `from` publishes reaches `to`, and
    /// `from` answers none of `to`'s requests for them.
    Unreachable {
        /// The publisher.
        from: RobotId,
        /// The agent it cannot reach.
        to: RobotId,
        /// The world tick.
        tick: u64,
    },
}

impl Scripted {
    fn tick(&self) -> u64 {
        match *self {
            Scripted::Kill { tick, .. }
            | Scripted::Hang { tick, .. }
            | Scripted::WorldRestart { tick, .. }
            | Scripted::Attach { tick, .. }
            | Scripted::Leave { tick, .. }
            | Scripted::Rejoin { tick, .. }
            | Scripted::Lose { tick, .. }
            | Scripted::Unreachable { tick, .. } => tick,
        }
    }
}

/// What a mesh run produced.
#[derive(Debug, Clone)]
pub struct MeshResult {
    /// The coordinator's outcome, as `coordinator run --transport zenoh` saves it.
    pub outcome: Outcome,
    /// The final reports the coordinator took, by robot.
    pub finals: BTreeMap<RobotId, FinalReport>,
    /// The iteration reports it had then, in arrival order.
    pub reports: Vec<protocol::IterationReport>,
    /// The statistics of each world that finished a run (the last one's last).
    pub worlds: Vec<Stats>,
    /// Why each agent process ended (`Ok`: it left as it should; `Err`: with
    /// an error, as its `left` line would say), by robot.
    pub left: BTreeMap<RobotId, Result<Leaving, String>>,
    /// What the agents raised as alarms (refused adoptions), in order.
    pub alarms: Vec<String>,
    /// Messages the processes refused (decoding, validation, keys).
    pub dropped: u64,
    /// Records the bus lost ([`Scripted::Lose`]).
    pub lost: u64,
    /// Records an agent asked their publisher for again, and the answers it got.
    pub fetched: (u64, u64),
    /// The virtual time at the end.
    pub seconds: f64,
}

impl MeshResult {
    /// Every particle the surviving agents held at the end, sorted.
    pub fn held(&self) -> Vec<u32> {
        let mut held: Vec<u32> = self
            .finals
            .values()
            .flat_map(|f| f.particles.clone())
            .collect();
        held.sort_unstable();
        held
    }
}

/// One message on the bus, with the process that sent it.
#[derive(Debug, Clone)]
enum Msg {
    /// A publication.
    Put { key: String, bytes: Vec<u8> },
    /// A liveliness token declared (`up`) or gone.
    Token { key: String, up: bool },
}

/// Who gets a message besides what its key says.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Route {
    /// Every process that subscribes to its key.
    All,
    /// Every one but this agent: the bus lost it on the way ([`Scripted::Lose`]).
    AllBut(RobotId),
    /// This agent alone: a reply to its query.
    Only(RobotId),
}

struct WorldProc {
    node: WorldNode,
}

struct AgentProc {
    node: AgentNode,
    /// Stopped since, and until.
    hung: Option<(Duration, Duration)>,
    /// What reached it while it was stopped, in order.
    inbox: VecDeque<Msg>,
    /// Its lease ran out while it was stopped: the others think it dead.
    lapsed: bool,
    started_token: bool,
    pause: PauseDetector,
}

struct CoordinatorProc {
    follower: Follower,
    /// The world and every agent have been there (or it attached): from then
    /// on, every agent gone means the run is lost.
    following: bool,
    /// Once the run is over: its outcome, and when the release began.
    over: Option<(Outcome, Duration)>,
    next_release: Duration,
}

/// The mesh: the processes of one run and their bus.
pub struct Mesh {
    config: RunConfig,
    experiment: Experiment,
    limits: Limits,
    now: Duration,
    queue: VecDeque<(Msg, Route)>,
    /// Tokens declared now (their declaration may still be in flight).
    declared: BTreeSet<String>,
    /// Tokens whose declaration every process has seen: the liveliness history
    /// a process that starts now is given.
    tokens: BTreeSet<String>,
    world: Option<WorldProc>,
    epoch: u64,
    agents: Vec<Option<AgentProc>>,
    coordinator: Option<CoordinatorProc>,
    script: Vec<Scripted>,
    /// Timed events of the script in progress: (when, what).
    timed: Vec<(Duration, Timed)>,
    result_outcome: Option<Outcome>,
    finals: BTreeMap<RobotId, FinalReport>,
    reports: Vec<protocol::IterationReport>,
    worlds: Vec<Stats>,
    left: BTreeMap<RobotId, Result<Leaving, String>>,
    alarms: Vec<String>,
    dropped: u64,
    /// Armed losses: (publisher, the agent that will not get its next record).
    losing: Vec<(RobotId, RobotId)>,
    /// (publisher, agent) pairs with no link ([`Scripted::Unreachable`]).
    unlinked: Vec<(RobotId, RobotId)>,
    lost: u64,
    fetched: (u64, u64),
    /// Agent processes started with `--rejoin` so far (each one's number).
    processes: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Timed {
    /// A stopped agent's lease runs out, for its stop that began then.
    Lapse(RobotId, Duration),
    /// A stopped agent is woken.
    Wake(RobotId),
    /// A new world starts.
    WorldUp,
    /// A new coordinator attaches.
    Attach,
    /// A new process of this robot's agent starts with `--rejoin`.
    Rejoin(RobotId),
}

impl Mesh {
    /// The mesh of `config` (validated) with faults `script`.
    pub fn new(config: &RunConfig, script: &[Scripted]) -> anyhow::Result<Mesh> {
        let experiment: Experiment = roundtrip(&config.experiment(RUN));
        let limits = experiment.limits;
        let mut script = script.to_vec();
        script.sort_by_key(Scripted::tick);
        Ok(Mesh {
            config: config.clone(),
            experiment,
            limits,
            now: Duration::ZERO,
            queue: VecDeque::new(),
            declared: BTreeSet::new(),
            tokens: BTreeSet::new(),
            world: None,
            epoch: 0,
            agents: (0..config.max_robots()).map(|_| None).collect(),
            coordinator: None,
            script,
            timed: Vec::new(),
            result_outcome: None,
            finals: BTreeMap::new(),
            reports: Vec::new(),
            worlds: Vec::new(),
            left: BTreeMap::new(),
            alarms: Vec::new(),
            dropped: 0,
            losing: Vec::new(),
            unlinked: Vec::new(),
            lost: 0,
            fetched: (0, 0),
            processes: 0,
        })
    }

    /// Runs it to the end: every agent gone, the coordinator's outcome taken.
    pub fn run(mut self) -> anyhow::Result<MeshResult> {
        // As launch/spawn.sh starts them: the coordinator (serving the
        // experiment), the world, the agents; each declares its token last.
        self.coordinator = Some(self.new_coordinator());
        self.declare(keys::alive(RUN, Role::Coordinator, 0));
        self.start_world()?;
        for r in 0..self.config.robots as RobotId {
            self.start_agent(r)?;
        }
        // As launch/spawn.sh --join: the agents of the robots that join by the
        // script start with the others (the world takes them in at their time).
        for j in self.config.join.clone() {
            self.start_rejoiner(j.robot)?;
        }
        // A run needs at most every slot of every iteration plus waits; this bound
        // only turns a protocol bug into an error instead of a hang.
        let c = &self.config;
        let limit = 50
            * (c.pso.evaluations() + c.final_evaluations as u64 + 10)
            * (c.eval_ticks().max(c.final_ticks()) + 2)
            * c.robots as u64;
        let mut steps = 0u64;
        loop {
            let mut spinning = (0u64, self.world_counts());
            while let Some((msg, route)) = self.queue.pop_front() {
                self.deliver(msg, route)?;
                self.apply_script()?;
                steps += 1;
                spinning.0 += 1;
                if spinning.0 >= SPIN {
                    // The bus never fell quiet, and no robot moved: a world
                    // ticking for robots that all wait (for a process whose
                    // timer would end the wait). Real processes spend wall
                    // time on those ticks; the timers due first fire. (A
                    // run whose robots move goes on under a still clock.)
                    let idle = self.world_counts() == spinning.1;
                    spinning = (0, self.world_counts());
                    if let Some(next) = self.next_deadline().filter(|_| idle) {
                        self.now = self.now.max(next);
                        self.fire_timers()?;
                    }
                }
                if steps > limit {
                    bail!(
                        "no end after {limit} messages: the protocol is stuck\n{}",
                        self.describe()
                    );
                }
            }
            if self.finished() {
                break;
            }
            let Some(next) = self.next_deadline() else {
                bail!(
                    "nothing in flight and nothing due at {:.3} s: the run is stuck\n{}",
                    self.now.as_secs_f64(),
                    self.describe()
                );
            };
            self.now = self.now.max(next);
            self.fire_timers()?;
        }
        let outcome = self
            .result_outcome
            .ok_or_else(|| anyhow!("the run ended without a coordinator's outcome"))?;
        Ok(MeshResult {
            outcome,
            finals: self.finals,
            reports: self.reports,
            worlds: self.worlds,
            left: self.left,
            alarms: self.alarms,
            dropped: self.dropped,
            lost: self.lost,
            fetched: self.fetched,
            seconds: self.now.as_secs_f64(),
        })
    }

    /// Where every process stands, for the error of a stuck run.
    fn describe(&self) -> String {
        let mut out = Vec::new();
        match &self.world {
            Some(w) => {
                let l = w.node.lockstep();
                let live: Vec<usize> = (0..self.config.max_robots())
                    .filter(|&r| l.is_live(r))
                    .collect();
                out.push(format!(
                    "world: tick {}, running {}, live {live:?}, next timer {:?}",
                    l.tick(),
                    w.node.is_running(),
                    w.node.poll_timeout()
                ));
            }
            None => out.push("world: down".into()),
        }
        for (r, a) in self.agents.iter().enumerate() {
            let Some(a) = a else {
                out.push(format!(
                    "agent {r}: gone ({:?})",
                    self.left.get(&(r as RobotId))
                ));
                continue;
            };
            let st = a.node.status();
            out.push(format!(
                "agent {r}: {:?} iteration {} particles {:?} evaluations {} done {} left {} \
                 hung {} lapsed {} next timer {:?}",
                st.state,
                st.iteration,
                st.particles,
                st.evaluations,
                a.node.is_done(),
                a.node.has_left(),
                a.hung.is_some(),
                a.lapsed,
                a.node.poll_timeout()
            ));
        }
        out.push(format!(
            "coordinator: {}",
            match &self.coordinator {
                Some(c) => format!("up, following {}, over {}", c.following, c.over.is_some()),
                None => "down".into(),
            }
        ));
        out.join("\n")
    }

    fn finished(&self) -> bool {
        self.result_outcome.is_some()
            && self.coordinator.is_none()
            && self.agents.iter().all(Option::is_none)
    }

    fn new_coordinator(&self) -> CoordinatorProc {
        CoordinatorProc {
            follower: Follower::new(&self.config, self.now),
            following: false,
            over: None,
            next_release: Duration::ZERO,
        }
    }

    fn start_world(&mut self) -> anyhow::Result<()> {
        self.epoch += 1;
        let (world_config, seed) = world_from_experiment(&self.experiment)?;
        let node = WorldNode::new(
            Lockstep::new(World::new(world_config, seed)?, self.epoch),
            sim_world::node::NodeConfig::default(),
            self.now,
        )
        .expecting_dim(self.limits.dim);
        self.world = Some(WorldProc { node });
        // The world declares its token first, then takes the agents' tokens and
        // their `started` tokens as history (sim-world's edge).
        self.declare(keys::alive(RUN, Role::World, 0));
        let history: Vec<String> = self.tokens.iter().cloned().collect();
        let (alive, started): (Vec<String>, Vec<String>) = history
            .into_iter()
            .partition(|k| matches!(keys::parse(RUN, k), Some(Key::Alive(..))));
        for key in alive.into_iter().chain(started) {
            self.hand_world(&Msg::Token { key, up: true })?;
        }
        Ok(())
    }

    fn start_agent(&mut self, robot: RobotId) -> anyhow::Result<()> {
        let cfg = AgentConfig::from_experiment(robot, &self.experiment)?;
        let (node, first) = AgentNode::new(cfg, robot_agent::node::NodeConfig::default(), self.now);
        self.launch_agent(robot, node, first)
    }

    /// A new process of `robot`'s agent, started with `--rejoin`.
    fn start_rejoiner(&mut self, robot: RobotId) -> anyhow::Result<()> {
        match &self.agents[robot as usize] {
            // The process that left is on its way out (the bus has no latency
            // here, so the world may be at the new one's tick already).
            Some(a) if a.node.has_left() => self.end_agent(robot, Ok(Leaving::Planned)),
            Some(_) => return Ok(()),
            None => {}
        }
        let cfg = AgentConfig::from_experiment(robot, &self.experiment)?;
        self.processes += 1;
        let (node, first) = AgentNode::rejoining(
            cfg,
            None,
            self.processes,
            robot_agent::node::NodeConfig::default(),
            self.now,
        )?;
        // The binary declares its token, then waits to be linked to the
        // others before its notice goes out: a world sees the new process
        // before its notice.
        self.launch_agent(robot, node, Vec::new())?;
        self.declare(keys::back(RUN, robot));
        self.agent_events(robot, first);
        Ok(())
    }

    fn launch_agent(
        &mut self,
        robot: RobotId,
        node: AgentNode,
        first: Vec<AgentEvent>,
    ) -> anyhow::Result<()> {
        self.agents[robot as usize] = Some(AgentProc {
            node,
            hung: None,
            inbox: VecDeque::new(),
            lapsed: false,
            started_token: false,
            pause: PauseDetector::new(DEFAULT_LEASE.as_millis() as u64),
        });
        let history: Vec<String> = self.tokens.iter().cloned().collect();
        for key in history {
            self.hand_agent(robot, Msg::Token { key, up: true })?;
        }
        self.agent_events(robot, first);
        self.declare(keys::alive(RUN, Role::Agent, robot as u32));
        Ok(())
    }

    fn declare(&mut self, key: String) {
        if self.declared.insert(key.clone()) {
            self.queue
                .push_back((Msg::Token { key, up: true }, Route::All));
        }
    }

    fn undeclare(&mut self, key: String) {
        if self.declared.remove(&key) {
            self.queue
                .push_back((Msg::Token { key, up: false }, Route::All));
        }
    }

    fn put(&mut self, key: String, bytes: Vec<u8>) {
        self.queue.push_back((Msg::Put { key, bytes }, Route::All));
    }

    /// A message to every process that subscribes to its key, in a fixed
    /// order: the world, the agents by id, the coordinator.
    fn deliver(&mut self, msg: Msg, route: Route) -> anyhow::Result<()> {
        let deaf = match route {
            Route::Only(to) => return self.hand_agent(to, msg),
            Route::AllBut(r) => Some(r),
            Route::All => None,
        };
        let key = match &msg {
            Msg::Put { key, .. } => key,
            Msg::Token { key, up } => {
                if *up {
                    self.tokens.insert(key.clone());
                } else {
                    self.tokens.remove(key);
                }
                key
            }
        };
        // Who subscribes to it (the binaries' subscriptions): the world, which
        // agents, the coordinator.
        let agents = 0..self.agents.len() as RobotId;
        let (world, agents, coordinator) = match keys::parse(RUN, key) {
            Some(Key::Observation(r)) => (false, r..r + 1, false),
            Some(Key::Command(_) | Key::Started(_)) => (true, 0..0, false),
            Some(Key::Best(_) | Key::State(_) | Key::Collected) => (false, agents, false),
            Some(Key::Report(_) | Key::Leave(_)) => (false, agents, true),
            Some(Key::Join(_)) => (true, agents, true),
            Some(Key::Final(_)) => (false, 0..0, true),
            Some(Key::Alive(Role::Agent, _)) => (true, agents, true),
            Some(Key::Alive(Role::World, _)) => (false, agents, true),
            Some(Key::Alive(Role::Coordinator, _)) => (false, 0..0, true),
            Some(Key::Back(_)) => (false, agents, false),
            _ => (false, 0..0, false),
        };
        if world {
            self.hand_world(&msg)?;
        }
        for r in agents.filter(|r| Some(*r) != deaf) {
            self.hand_agent(r, msg.clone())?;
        }
        if coordinator {
            self.hand_coordinator(&msg)?;
        }
        Ok(())
    }

    /// Decodes, validates and checks a message against its key, as every
    /// process's inbox does; counts a refusal.
    fn take<T: Message>(&mut self, key: &str, bytes: &[u8]) -> Option<T> {
        match receive::<T>(RUN, key, bytes, &self.limits) {
            Ok(m) => Some(m),
            Err(_) => {
                self.dropped += 1;
                None
            }
        }
    }

    fn hand_world(&mut self, msg: &Msg) -> anyhow::Result<()> {
        if self.world.is_none() {
            return Ok(());
        }
        let now = self.now;
        let events = match msg {
            Msg::Put { key, bytes } => match keys::parse(RUN, key) {
                Some(Key::Command(_)) => match self.take(key, bytes) {
                    Some(cmd) => self.world_mut().on_command(cmd, now),
                    None => Vec::new(),
                },
                Some(Key::Join(_)) => match self.take::<protocol::Joining>(key, bytes) {
                    Some(j) => self.world_mut().on_joining(&j, now),
                    None => Vec::new(),
                },
                _ => Vec::new(),
            },
            Msg::Token { key, up } => match keys::parse(RUN, key) {
                Some(Key::Alive(Role::Agent, r)) => self.world_mut().on_agent(r as usize, *up, now),
                Some(Key::Started(r)) => self.world_mut().on_started_token(r as usize, *up, now),
                _ => Vec::new(),
            },
        };
        self.world_events(events)
    }

    fn world_mut(&mut self) -> &mut WorldNode {
        &mut self.world.as_mut().expect("checked by the caller").node
    }

    fn world_events(&mut self, events: Vec<WorldEvent>) -> anyhow::Result<()> {
        for e in events {
            match e {
                WorldEvent::Publish(obs) => {
                    self.put(keys::observation(RUN, obs.robot), encode(&obs));
                }
                WorldEvent::Finished(stats) => self.worlds.push(stats),
                WorldEvent::Exit(result) => {
                    self.world = None;
                    self.undeclare(keys::alive(RUN, Role::World, 0));
                    result?;
                    return Ok(());
                }
                WorldEvent::JoinRefused { why, .. } => self.alarms.push(why),
                WorldEvent::Started { .. }
                | WorldEvent::AgentLost { .. }
                | WorldEvent::AgentLeft { .. }
                | WorldEvent::AgentJoined { .. }
                | WorldEvent::ReturnMissed { .. }
                | WorldEvent::AgentBack { .. } => {}
            }
        }
        Ok(())
    }

    fn hand_agent(&mut self, robot: RobotId, msg: Msg) -> anyhow::Result<()> {
        let Some(agent) = self.agents[robot as usize].as_mut() else {
            return Ok(());
        };
        if agent.hung.is_some() {
            agent.inbox.push_back(msg);
            return Ok(());
        }
        let now = self.now;
        let events = match &msg {
            Msg::Put { key, bytes } => match keys::parse(RUN, key) {
                Some(Key::Observation(r)) if r == robot => match self.take(key, bytes) {
                    Some(obs) => self.agent_mut(robot).on_observation(&obs, now),
                    None => Vec::new(),
                },
                Some(Key::Best(_)) => match self.take(key, bytes) {
                    Some(b) => self.agent_mut(robot).on_best(b, now),
                    None => Vec::new(),
                },
                Some(Key::State(_)) => match self.take(key, bytes) {
                    Some(s) => self.agent_mut(robot).on_state(s, now),
                    None => Vec::new(),
                },
                Some(Key::Leave(_)) => match self.take(key, bytes) {
                    Some(l) => self.agent_mut(robot).on_leaving(l, now),
                    None => Vec::new(),
                },
                Some(Key::Join(_)) => match self.take::<protocol::Joining>(key, bytes) {
                    Some(j) => self.agent_mut(robot).on_joining(&j, now),
                    None => Vec::new(),
                },
                Some(Key::Report(_)) => {
                    if let Some(r) = self.take(key, bytes) {
                        self.agent_mut(robot).on_report(r);
                    }
                    Vec::new()
                }
                Some(Key::Collected) => match self.take(key, bytes) {
                    Some(c) => self.agent_mut(robot).on_collected(&c),
                    None => Vec::new(),
                },
                _ => Vec::new(),
            },
            Msg::Token { key, up } => match keys::parse(RUN, key) {
                Some(Key::Alive(Role::World, _)) => self.agent_mut(robot).on_world(*up, now),
                Some(Key::Alive(Role::Agent, r)) => {
                    self.agent_mut(robot).on_agent(r as RobotId, *up, now)
                }
                Some(Key::Back(r)) => {
                    self.agent_mut(robot).on_back(r, *up);
                    Vec::new()
                }
                _ => Vec::new(),
            },
        };
        let dropped = self.dropped;
        self.agent_mut(robot).set_edge_drops(dropped);
        self.agent_events(robot, events);
        Ok(())
    }

    fn agent_mut(&mut self, robot: RobotId) -> &mut AgentNode {
        &mut self.agents[robot as usize]
            .as_mut()
            .expect("checked by the caller")
            .node
    }

    fn agent_events(&mut self, robot: RobotId, events: Vec<AgentEvent>) {
        for e in events {
            match e {
                AgentEvent::Send(o) => match o {
                    Outgoing::Command(c) => self.put(keys::command(RUN, c.robot), encode(&c)),
                    Outgoing::Best(b) => {
                        let route = self.route(robot, b.seq);
                        let msg = Msg::Put {
                            key: keys::best(RUN, b.particle),
                            bytes: encode(&b),
                        };
                        self.queue.push_back((msg, route));
                    }
                    Outgoing::State(s) => {
                        let route = self.route(robot, s.seq);
                        let msg = Msg::Put {
                            key: keys::state(RUN, s.particle),
                            bytes: encode(&s),
                        };
                        self.queue.push_back((msg, route));
                    }
                    Outgoing::Report(r) => self.put(keys::report(RUN, r.robot), encode(&r)),
                    Outgoing::Final(f) => self.put(keys::final_report(RUN, f.robot), encode(&f)),
                    Outgoing::Leaving(l) => self.put(keys::leave(RUN, l.robot), encode(&l)),
                    Outgoing::Joining(j) => self.put(keys::join(RUN, j.robot), encode(&j)),
                    Outgoing::Alarm(a) => self.alarms.push(a),
                },
                AgentEvent::DeclareStarted => {
                    if let Some(a) = self.agents[robot as usize].as_mut() {
                        a.started_token = true;
                    }
                    self.declare(keys::started(RUN, robot));
                }
                AgentEvent::Leave(why) => {
                    let due_back = self
                        .world
                        .as_ref()
                        .is_some_and(|w| w.node.lockstep().is_due_back(robot as usize));
                    if why == Ok(Leaving::Planned) && due_back {
                        // As launch/spawn.sh: a new process brings the robot
                        // back, which the world waits for.
                        self.timed.push((self.now, Timed::Rejoin(robot)));
                    }
                    self.end_agent(robot, why.map_err(|e| e.to_string()));
                    return;
                }
                AgentEvent::Fetch(missing) => self.fetch(robot, &missing),
                AgentEvent::AgentLost(_)
                | AgentEvent::WorldLost
                | AgentEvent::WorldBack(_)
                | AgentEvent::RunOver => {}
            }
        }
    }

    /// How record `seq` that `from` publishes travels: lost on the way to an
    /// agent if the script armed a loss (records of the asynchronous schedule
    /// only, numbered from 1).
    fn route(&mut self, from: RobotId, seq: u32) -> Route {
        if let Some(&(_, to)) = self.unlinked.iter().find(|(f, _)| *f == from) {
            if seq > 0 {
                self.lost += 1;
                return Route::AllBut(to);
            }
        }
        let armed = self.losing.iter().position(|(f, _)| *f == from);
        match armed {
            Some(i) if seq > 0 => {
                let (_, to) = self.losing.remove(i);
                self.lost += 1;
                Route::AllBut(to)
            }
            _ => Route::All,
        }
    }

    /// Agent `to` asks for records again (`keys::record_request`): each
    /// publisher alive and not stopped answers from what it keeps, to `to`
    /// alone.
    fn fetch(&mut self, to: RobotId, missing: &[(RobotId, u32)]) {
        for &(from, seq) in missing {
            self.fetched.0 += 1;
            if self.unlinked.contains(&(from, to)) {
                continue;
            }
            let Some(a) = self.agents[from as usize]
                .as_ref()
                .filter(|a| a.hung.is_none())
            else {
                continue;
            };
            let (key, bytes) = match a.node.record(seq) {
                Some(Outgoing::Best(b)) => (keys::best(RUN, b.particle), encode(b)),
                Some(Outgoing::State(s)) => (keys::state(RUN, s.particle), encode(s)),
                _ => continue,
            };
            self.fetched.1 += 1;
            self.queue
                .push_back((Msg::Put { key, bytes }, Route::Only(to)));
        }
    }

    /// The agent process of `robot` ends: its tokens go with its session.
    fn end_agent(&mut self, robot: RobotId, why: Result<Leaving, String>) {
        self.agents[robot as usize] = None;
        self.left.insert(robot, why);
        self.undeclare(keys::alive(RUN, Role::Agent, robot as u32));
        self.undeclare(keys::started(RUN, robot));
        self.undeclare(keys::back(RUN, robot));
    }

    fn hand_coordinator(&mut self, msg: &Msg) -> anyhow::Result<()> {
        if self.coordinator.is_none() {
            return Ok(());
        }
        let now = self.now;
        match msg {
            Msg::Put { key, bytes } => match keys::parse(RUN, key) {
                Some(Key::Report(_)) => {
                    if let Some(r) = self.take(key, bytes) {
                        self.follower_mut().on_report(r);
                    }
                }
                Some(Key::Final(_)) => {
                    if let Some(f) = self.take::<FinalReport>(key, bytes) {
                        self.follower_mut().on_final(f);
                    }
                }
                Some(Key::Leave(_)) => {
                    if let Some(l) = self.take::<protocol::Leaving>(key, bytes) {
                        self.follower_mut().on_leaving(&l, now);
                    }
                }
                Some(Key::Join(_)) => {
                    if let Some(j) = self.take::<protocol::Joining>(key, bytes) {
                        self.follower_mut().on_joining(&j, now);
                    }
                }
                _ => {}
            },
            Msg::Token { key, up } => {
                if let Some(Key::Alive(role, id)) = keys::parse(RUN, key) {
                    self.follower_mut().on_alive(role, id, *up, now);
                }
            }
        }
        self.coordinator_step()
    }

    fn follower_mut(&mut self) -> &mut Follower {
        &mut self.coordinator.as_mut().expect("checked").follower
    }

    /// What `coordinator run` does after each message: once the run is over,
    /// the outcome, then the release of the agents.
    fn coordinator_step(&mut self) -> anyhow::Result<()> {
        let now = self.now;
        let Some(c) = self.coordinator.as_mut() else {
            return Ok(());
        };
        c.follower.new_rows();
        c.following |= c.follower.everyone_is_there();
        if c.over.is_none() && c.following {
            if c.follower.is_over() {
                let outcome = c.follower.outcome(&self.config, now)?;
                self.finals = c.follower.finals().clone();
                self.reports = c.follower.reports().to_vec();
                c.over = Some((outcome, now));
                c.next_release = now;
            } else if c.follower.all_gone() {
                bail!("every agent is gone before the end of the run");
            }
        }
        self.release()
    }

    fn release(&mut self) -> anyhow::Result<()> {
        let now = self.now;
        let Some(c) = self.coordinator.as_mut() else {
            return Ok(());
        };
        let Some((outcome, since)) = &c.over else {
            return Ok(());
        };
        if c.follower.live() == 0 || now >= *since + RELEASE_FOR {
            self.result_outcome = Some(outcome.clone());
            self.coordinator = None;
            self.undeclare(keys::alive(RUN, Role::Coordinator, 0));
            return Ok(());
        }
        if now >= c.next_release {
            c.next_release = now + RELEASE_EVERY;
            let collected = encode(&c.follower.collected());
            self.put(keys::collected(RUN), collected);
        }
        Ok(())
    }

    /// The faults due at the world's tick.
    fn apply_script(&mut self) -> anyhow::Result<()> {
        let Some(tick) = self
            .world
            .as_ref()
            .filter(|w| w.node.is_running())
            .map(|w| w.node.lockstep().tick())
        else {
            return Ok(());
        };
        while self.script.first().is_some_and(|s| s.tick() <= tick) {
            let s = self.script.remove(0);
            match s {
                Scripted::Kill { robot, .. } => {
                    if self.agents[robot as usize].is_some() {
                        self.end_agent(robot, Err("killed".into()));
                    }
                }
                Scripted::Hang {
                    robot, duration, ..
                } => {
                    if let Some(a) = self.agents[robot as usize].as_mut() {
                        if a.hung.is_some() {
                            // SIGSTOP of a stopped process does nothing (the
                            // ticks of a run can pass faster than the script
                            // meant, while the others go on without it).
                            continue;
                        }
                        let _ = a.pause.tick(self.now);
                        a.hung = Some((self.now, self.now + duration));
                        self.timed
                            .push((self.now + DEFAULT_LEASE, Timed::Lapse(robot, self.now)));
                        self.timed.push((self.now + duration, Timed::Wake(robot)));
                    }
                }
                Scripted::WorldRestart { down, .. } => {
                    self.world = None;
                    self.undeclare(keys::alive(RUN, Role::World, 0));
                    self.timed.push((self.now + down, Timed::WorldUp));
                }
                Scripted::Attach { after, .. } => {
                    self.coordinator = None;
                    self.undeclare(keys::alive(RUN, Role::Coordinator, 0));
                    self.timed.push((self.now + after, Timed::Attach));
                }
                Scripted::Leave { robot, .. } => {
                    let now = self.now;
                    if let Some(a) = self.agents[robot as usize].as_mut() {
                        let events = a.node.leave(now);
                        self.agent_events(robot, events);
                    }
                }
                Scripted::Rejoin { robot, .. } => self.start_rejoiner(robot)?,
                Scripted::Lose { from, to, .. } => self.losing.push((from, to)),
                Scripted::Unreachable { from, to, .. } => self.unlinked.push((from, to)),
            }
        }
        Ok(())
    }

    /// The physics steps and slots of the world up (none: no world).
    fn world_counts(&self) -> Option<(u64, u64)> {
        self.world.as_ref().map(|w| w.node.lockstep().counts())
    }

    fn next_deadline(&self) -> Option<Duration> {
        let world = self.world.as_ref().and_then(|w| w.node.poll_timeout());
        let agents = self
            .agents
            .iter()
            .flatten()
            .filter(|a| a.hung.is_none())
            .filter_map(|a| a.node.poll_timeout());
        let coordinator = self.coordinator.as_ref().and_then(|c| {
            if c.over.is_some() {
                Some(c.next_release)
            } else {
                c.follower.poll_timeout()
            }
        });
        let timed = self.timed.iter().map(|(t, _)| *t);
        world
            .into_iter()
            .chain(agents)
            .chain(coordinator)
            .chain(timed)
            .min()
    }

    /// Every timer due now, in a fixed order: the script's, the world's, the
    /// agents' by id, the coordinator's.
    fn fire_timers(&mut self) -> anyhow::Result<()> {
        let now = self.now;
        let (due, later): (Vec<_>, Vec<_>) = self.timed.drain(..).partition(|(t, _)| *t <= now);
        self.timed = later;
        for (_, t) in due {
            self.timed_event(t)?;
        }
        if let Some(w) = self.world.as_mut() {
            if w.node.poll_timeout().is_some_and(|d| d <= now) {
                let events = w.node.on_timer(now);
                self.world_events(events)?;
            }
        }
        for r in 0..self.agents.len() as RobotId {
            let due = self.agents[r as usize]
                .as_ref()
                .filter(|a| a.hung.is_none())
                .and_then(|a| a.node.poll_timeout())
                .is_some_and(|d| d <= now);
            if due {
                let events = self.agent_mut(r).on_timer(now);
                self.agent_events(r, events);
            }
        }
        if let Some(c) = self.coordinator.as_ref() {
            if c.over.is_some() {
                self.release()?;
            } else if let Err(e) = c.follower.on_timer(now) {
                bail!("{e}");
            }
        }
        Ok(())
    }

    fn timed_event(&mut self, t: Timed) -> anyhow::Result<()> {
        match t {
            Timed::Lapse(robot, since) => {
                // Still in the stop that armed it (not in a later one, shorter
                // than the lease so far).
                let still_hung = self.agents[robot as usize]
                    .as_ref()
                    .is_some_and(|a| a.hung.is_some_and(|(from, _)| from == since));
                if still_hung {
                    // Its session is gone for the others: its tokens with it.
                    let started = {
                        let a = self.agents[robot as usize].as_mut().expect("checked");
                        a.lapsed = true;
                        a.started_token
                    };
                    self.undeclare(keys::alive(RUN, Role::Agent, robot as u32));
                    self.undeclare(keys::back(RUN, robot));
                    if started {
                        self.undeclare(keys::started(RUN, robot));
                    }
                }
            }
            Timed::Wake(robot) => {
                let now = self.now;
                let Some(a) = self.agents[robot as usize].as_mut() else {
                    return Ok(());
                };
                a.hung = None;
                if let Err(gap) = a.pause.tick(now) {
                    // As the binary's pause guard: the others have gone on without it.
                    self.end_agent(
                        robot,
                        Err(format!(
                            "this agent was stopped for {:.1} s, longer than its lease: the others \
                             have declared it dead and adopted its particles; leaving",
                            gap.as_secs_f64()
                        )),
                    );
                    return Ok(());
                }
                let (lapsed, started, inbox) =
                    (a.lapsed, a.started_token, std::mem::take(&mut a.inbox));
                a.lapsed = false;
                if lapsed {
                    // Its session comes back, and its tokens with it.
                    self.declare(keys::alive(RUN, Role::Agent, robot as u32));
                    if started {
                        self.declare(keys::started(RUN, robot));
                    }
                }
                for msg in inbox {
                    self.hand_agent(robot, msg)?;
                }
            }
            Timed::WorldUp => self.start_world()?,
            Timed::Attach => self.attach()?,
            Timed::Rejoin(robot) => self.start_rejoiner(robot)?,
        }
        Ok(())
    }

    /// A new coordinator attaches (`coordinator attach`): the live tokens as
    /// history, then every live agent's history through its queryable.
    fn attach(&mut self) -> anyhow::Result<()> {
        let mut c = self.new_coordinator();
        let now = self.now;
        for key in &self.tokens {
            if let Some(Key::Alive(role, id)) = keys::parse(RUN, key) {
                c.follower.on_alive(role, id, true, now);
            }
        }
        let mut histories = Vec::new();
        let chunks: Vec<(RobotId, Vec<u8>)> = self
            .agents
            .iter()
            .enumerate()
            .filter_map(|(r, a)| a.as_ref().filter(|a| a.hung.is_none()).map(|a| (r, a)))
            .flat_map(|(r, a)| {
                a.node
                    .history_chunks()
                    .into_iter()
                    .map(move |b| (r as RobotId, b))
            })
            .collect();
        for (r, bytes) in chunks {
            if let Some(h) = self.take::<History>(&keys::history(RUN, r), &bytes) {
                histories.push(h);
            }
        }
        c.follower.attach(histories);
        c.following = true;
        if c.follower.nobody() {
            bail!("no agent of the run answered the attached coordinator");
        }
        self.coordinator = Some(c);
        self.declare(keys::alive(RUN, Role::Coordinator, 0));
        self.coordinator_step()
    }
}

fn roundtrip<T: serde::Serialize + serde::de::DeserializeOwned>(m: &T) -> T {
    protocol::decode(&encode(m)).expect("what we encode decodes")
}

/// Runs `config` (validated) through the mesh with faults `script`.
pub fn run_mesh(config: &RunConfig, script: &[Scripted]) -> anyhow::Result<MeshResult> {
    Mesh::new(config, script)?.run()
}
