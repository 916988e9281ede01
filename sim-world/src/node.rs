//! [`WorldNode`]: every decision of the `sim-world` process, sans-IO, around the
//! [`Lockstep`]: when to start (all agents of a new run, or those that reconnect
//! to a restarted world), which robots are live, when to send an observation
//! again, when the run is over, and when the world may leave. Time comes in as
//! `now` (time since the process started); the zenoh edge only moves messages
//! and liveliness changes in and the node's [`WorldEvent`]s out.
//!
//! A world started while agents of the run hold their `started` token is a
//! restart: it starts with the agents that are there once none has reconnected
//! for [`NodeConfig::settle`] (the others' robots stand as obstacles), and the
//! agents redo the evaluations that were in flight. When every live agent is
//! done the world stays up, as the meeting point of the mesh, until the agents
//! have left.

use std::time::Duration;

use protocol::{Command, Intent, Observation};
use serde::Serialize;

use crate::lockstep::Lockstep;

/// The timings of a world node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeConfig {
    /// A restarted world starts once no agent has reconnected for this long.
    pub settle: Duration,
    /// A live robot's observation is sent again when its command is this late.
    pub resend: Duration,
    /// With every agent of a new run there, how long to wait for a `started`
    /// token that would make this a restart (the agents' tokens arrive
    /// together, within milliseconds, when their links come up).
    pub grace: Duration,
    /// How long the world waits, at a scripted return, for the new agent of
    /// the robot that left; then the run goes on without it.
    pub return_patience: Duration,
}

impl Default for NodeConfig {
    fn default() -> Self {
        NodeConfig {
            settle: Duration::from_millis(2000),
            resend: Duration::from_millis(200),
            grace: Duration::from_millis(300),
            return_patience: Duration::from_secs(60),
        }
    }
}

/// What a finished run did, printed by the edge as one JSON line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stats {
    /// Robots of the run.
    pub robots: usize,
    /// Robots whose agent was live at the end.
    pub live: usize,
    /// Control ticks.
    pub ticks: u64,
    /// Physics steps.
    pub steps: u64,
    /// Evaluation slots started.
    pub slots: u64,
    /// Seconds from the start of the run to its end.
    pub seconds: f64,
    /// Ticks per second over the run.
    pub ticks_per_s: f64,
    /// Whether this world resumed a run in progress.
    pub restart: bool,
}

/// Why a world gives up.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WorldFailure {
    /// Every agent left before the end of the run.
    #[error("every agent is gone before the end of the run")]
    EveryAgentGone,
}

/// What the node asks the edge to do or to tell.
#[derive(Debug, Clone, PartialEq)]
pub enum WorldEvent {
    /// Send this observation to its robot's agent.
    Publish(Observation),
    /// The run starts (or resumes, `restart`) with these robots' agents.
    Started {
        /// Robots whose agent is live.
        live: Vec<usize>,
        /// Whether this is a run in progress.
        restart: bool,
    },
    /// A robot's agent went: its robot stays where it is as an obstacle.
    AgentLost {
        /// The robot.
        robot: usize,
        /// The tick.
        tick: u64,
    },
    /// A robot's agent left the run (a planned leave): its robot is out of
    /// the arena.
    AgentLeft {
        /// The robot.
        robot: usize,
        /// The tick.
        tick: u64,
    },
    /// A robot came back into the run (SPEC §9.3): placed back in the arena.
    AgentJoined {
        /// The robot.
        robot: usize,
        /// The tick.
        tick: u64,
    },
    /// A robot's coming back was refused (it names the robot and why).
    JoinRefused {
        /// The robot.
        robot: usize,
        /// Why, for the log.
        why: String,
    },
    /// A robot due back by the script did not come back within
    /// [`NodeConfig::return_patience`]: the run goes on without it.
    ReturnMissed {
        /// The robot.
        robot: usize,
        /// The tick.
        tick: u64,
    },
    /// A robot's agent reconnected to a restarted world after it had started.
    AgentBack {
        /// The robot.
        robot: usize,
        /// The tick.
        tick: u64,
    },
    /// Every live agent is done: the run is over; the world waits for the agents
    /// to leave.
    Finished(Stats),
    /// The world may leave: with `Ok` once every agent has left after the end.
    Exit(Result<(), WorldFailure>),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Waiting for the agents.
    Waiting {
        /// When the last agent appeared (for the restart's settle time).
        last_arrival: Duration,
        /// When every agent was there (for the grace before a new run).
        all_seen: Option<Duration>,
    },
    Running,
    /// The run is over; waiting for the agents to leave.
    Lingering,
    Over,
}

/// The world process's state machine.
pub struct WorldNode {
    lockstep: Lockstep,
    config: NodeConfig,
    phase: Phase,
    restart: bool,
    /// Robots whose agent left while this world ran: they come back only
    /// through a rejoin ([`WorldNode::on_joining`]).
    gone: Vec<bool>,
    /// Robots whose agent's liveliness token is up.
    alive: Vec<bool>,
    /// Robots whose agent holds its `started` token: it has had an
    /// observation of this run, from this world or one before.
    started: Vec<bool>,
    /// The intent of each robot's last accepted command.
    last_intents: Vec<Option<Intent>>,
    /// Robots whose agent finished the run (said `Done`), alive or not since:
    /// a process that comes back for one of them has nothing to come back to.
    finished: Vec<bool>,
    last_publish: Duration,
    started_at: Duration,
    /// Since when the world waits for a robot due back, and which.
    awaiting: Option<(usize, Duration)>,
    /// The dimension of the run's controllers, for a robot coming back.
    dim: Option<usize>,
    /// Notices of robots coming back heard while this restarted world
    /// waited: taken when it starts.
    early_joins: Vec<protocol::Joining>,
}

impl WorldNode {
    /// A node around `lockstep` (every robot not live yet), started at `now`.
    pub fn new(lockstep: Lockstep, config: NodeConfig, now: Duration) -> WorldNode {
        let n = lockstep.world().config().robots;
        WorldNode {
            lockstep,
            config,
            phase: Phase::Waiting {
                last_arrival: now,
                all_seen: None,
            },
            restart: false,
            gone: vec![false; n],
            alive: vec![false; n],
            started: vec![false; n],
            last_intents: vec![None; n],
            finished: vec![false; n],
            last_publish: now,
            started_at: now,
            awaiting: None,
            dim: None,
            early_joins: Vec::new(),
        }
    }

    /// The same node, checking that a robot coming back runs a controller of
    /// dimension `dim` (the run's, [`protocol::Limits::dim`]).
    pub fn expecting_dim(mut self, dim: usize) -> WorldNode {
        self.dim = Some(dim);
        self
    }

    /// The lockstep inside.
    pub fn lockstep(&self) -> &Lockstep {
        &self.lockstep
    }

    /// Whether the run is under way (started, not over): only then does a pause
    /// of this process matter to the agents.
    pub fn is_running(&self) -> bool {
        self.phase == Phase::Running
    }

    /// Whether this world resumes a run in progress.
    pub fn is_restart(&self) -> bool {
        self.restart
    }

    fn robots(&self) -> usize {
        self.gone.len()
    }

    /// Robots of the run's start (the others may join it later): the first
    /// start waits for these.
    fn starters(&self) -> usize {
        self.lockstep.world().config().starters()
    }

    /// A robot's agent appeared (`up`) or went.
    pub fn on_agent(&mut self, robot: usize, up: bool, now: Duration) -> Vec<WorldEvent> {
        if robot >= self.robots() {
            return Vec::new();
        }
        self.alive[robot] = up;
        let tick = self.lockstep.tick();
        match self.phase {
            Phase::Waiting { .. } => {
                self.sync_waiting(robot);
                if up {
                    self.phase = Phase::Waiting {
                        last_arrival: now,
                        all_seen: None,
                    };
                }
                self.try_start(now)
            }
            Phase::Running => {
                let live = self.lockstep.is_live(robot);
                if !up && live {
                    self.lockstep.set_live(robot, false);
                    self.last_intents[robot] = None;
                    self.gone[robot] = true;
                    let mut out = vec![WorldEvent::AgentLost { robot, tick }];
                    if self.lockstep.live_count() == 0 {
                        self.phase = Phase::Over;
                        out.push(WorldEvent::Exit(Err(WorldFailure::EveryAgentGone)));
                    } else {
                        out.extend(self.advance_while_ready(now));
                    }
                    out
                } else if up {
                    self.reconnected(robot)
                } else {
                    Vec::new()
                }
            }
            Phase::Lingering => {
                if !up {
                    self.lockstep.set_live(robot, false);
                    if self.lockstep.live_count() == 0 {
                        self.phase = Phase::Over;
                        return vec![WorldEvent::Exit(Ok(()))];
                    }
                }
                Vec::new()
            }
            Phase::Over => Vec::new(),
        }
    }

    /// Robot `robot`'s agent's `started` token appeared (`up`) or went. One
    /// while this world waits makes it a restart: it resumes the run with the
    /// robots whose agents hold both their tokens. A new process of a robot
    /// (`--rejoin`) holds only its liveliness token until a world takes it
    /// back: it is not an agent of the run reconnecting, and comes back
    /// through its notice ([`WorldNode::on_joining`]).
    pub fn on_started_token(&mut self, robot: usize, up: bool, now: Duration) -> Vec<WorldEvent> {
        if robot >= self.robots() {
            return Vec::new();
        }
        self.started[robot] = up;
        match self.phase {
            Phase::Waiting { last_arrival, .. } if up => {
                self.restart = true;
                for r in 0..self.robots() {
                    self.sync_waiting(r);
                }
                // The restart settles from the last agent that counts.
                self.phase = Phase::Waiting {
                    last_arrival: last_arrival.max(now),
                    all_seen: None,
                };
                self.try_start(now)
            }
            Phase::Waiting { .. } => {
                self.sync_waiting(robot);
                self.try_start(now)
            }
            Phase::Running if up && self.alive[robot] => self.reconnected(robot),
            _ => Vec::new(),
        }
    }

    /// Before the start: a robot is live when its agent is there, and, in a
    /// restart, has had an observation of the run.
    fn sync_waiting(&mut self, robot: usize) {
        // One that may join is not of the start: it comes in by its notice.
        let starter = robot < self.starters();
        let live = self.alive[robot]
            && (starter || self.restart)
            && (!self.restart || self.started[robot]);
        self.lockstep.set_live(robot, live);
    }

    /// An agent of the run reconnected to this restarted world after it had
    /// started (both its tokens are up): live again, with its observation.
    fn reconnected(&mut self, robot: usize) -> Vec<WorldEvent> {
        let back = self.alive[robot]
            && self.started[robot]
            && !self.gone[robot]
            && !self.lockstep.is_live(robot);
        if !back {
            return Vec::new();
        }
        self.lockstep.set_live(robot, true);
        let tick = self.lockstep.tick();
        let mut out = vec![WorldEvent::AgentBack { robot, tick }];
        out.extend(self.lockstep.observation(robot).map(WorldEvent::Publish));
        out
    }

    /// A robot's command (already checked against its key and the limits).
    pub fn on_command(&mut self, cmd: Command, now: Duration) -> Vec<WorldEvent> {
        if self.phase != Phase::Running {
            return Vec::new();
        }
        let (r, intent) = (cmd.robot as usize, cmd.intent);
        if self.lockstep.on_command(cmd) {
            self.last_intents[r] = Some(intent);
            self.finished[r] |= intent == Intent::Done;
        }
        self.advance_while_ready(now)
    }

    /// The clock: starts a waiting world when it is time, and sends the
    /// observations of late robots again.
    pub fn on_timer(&mut self, now: Duration) -> Vec<WorldEvent> {
        if let Some((robot, since)) = self.awaiting {
            if self.phase == Phase::Running
                && now.saturating_sub(since) >= self.config.return_patience
            {
                self.awaiting = None;
                self.lockstep.give_up_return(robot);
                let tick = self.lockstep.tick();
                let mut out = vec![WorldEvent::ReturnMissed { robot, tick }];
                out.extend(self.advance_while_ready(now));
                return out;
            }
        }
        match self.phase {
            Phase::Waiting { .. } => self.try_start(now),
            Phase::Running if now.saturating_sub(self.last_publish) >= self.config.resend => {
                self.last_publish = now;
                self.lockstep
                    .missing()
                    .into_iter()
                    .filter_map(|r| self.lockstep.observation(r))
                    .map(WorldEvent::Publish)
                    .collect()
            }
            _ => Vec::new(),
        }
    }

    /// The next moment [`WorldNode::on_timer`] has something to do, if any:
    /// the end of a restart's settle time or of a new run's grace, or the
    /// resend of a late robot's observation. Nothing changes before it unless
    /// a command or a liveliness change comes in.
    pub fn poll_timeout(&self) -> Option<Duration> {
        match self.phase {
            Phase::Waiting {
                last_arrival,
                all_seen,
            } => {
                let live = self.lockstep.live_count();
                if self.restart {
                    (live > 0).then(|| last_arrival + self.config.settle)
                } else {
                    all_seen.map(|since| since + self.config.grace)
                }
            }
            Phase::Running if !self.lockstep.missing().is_empty() => {
                Some(self.last_publish + self.config.resend)
            }
            Phase::Running => self
                .awaiting
                .map(|(_, since)| since + self.config.return_patience),
            _ => None,
        }
    }

    fn try_start(&mut self, now: Duration) -> Vec<WorldEvent> {
        let Phase::Waiting {
            last_arrival,
            all_seen,
        } = self.phase
        else {
            return Vec::new();
        };
        let live = self.lockstep.live_count();
        let everyone = live >= self.starters();
        let go = if self.restart {
            everyone || (live > 0 && now.saturating_sub(last_arrival) >= self.config.settle)
        } else if everyone {
            let since = all_seen.unwrap_or(now);
            self.phase = Phase::Waiting {
                last_arrival,
                all_seen: Some(since),
            };
            now.saturating_sub(since) >= self.config.grace
        } else {
            false
        };
        if !go {
            return Vec::new();
        }
        self.phase = Phase::Running;
        self.started_at = now;
        let live = (0..self.robots())
            .filter(|r| self.lockstep.is_live(*r))
            .collect();
        let mut out = vec![WorldEvent::Started {
            live,
            restart: self.restart,
        }];
        for j in std::mem::take(&mut self.early_joins) {
            if let Err(why) = self.join(&j) {
                let robot = j.robot as usize;
                out.push(WorldEvent::JoinRefused { robot, why });
            }
        }
        out.extend(self.publish_all(now));
        out
    }

    fn publish_all(&mut self, now: Duration) -> Vec<WorldEvent> {
        self.last_publish = now;
        self.lockstep
            .observations()
            .into_iter()
            .map(WorldEvent::Publish)
            .collect()
    }

    /// Once every live robot has answered: ends the run if they are all done,
    /// otherwise applies the tick and sends the next observations.
    fn advance_while_ready(&mut self, now: Duration) -> Vec<WorldEvent> {
        if !self.lockstep.ready() {
            // Waiting for a robot due back: since when.
            let awaited = self.lockstep.awaited();
            if self.awaiting.map(|(r, _)| r) != awaited {
                self.awaiting = awaited.map(|r| (r, now));
            }
            return Vec::new();
        }
        self.awaiting = None;
        let all_done = (0..self.robots())
            .filter(|r| self.lockstep.is_live(*r))
            .all(|r| self.last_intents[r] == Some(Intent::Done));
        if all_done {
            self.phase = Phase::Lingering;
            let (steps, slots) = self.lockstep.counts();
            let seconds = now.saturating_sub(self.started_at).as_secs_f64();
            let ticks = self.lockstep.tick();
            return vec![WorldEvent::Finished(Stats {
                robots: self.robots(),
                live: self.lockstep.live_count(),
                ticks,
                steps,
                slots,
                seconds,
                ticks_per_s: if seconds > 0.0 {
                    ticks as f64 / seconds
                } else {
                    0.0
                },
                restart: self.restart,
            })];
        }
        let before: Vec<bool> = (0..self.robots())
            .map(|r| self.lockstep.is_live(r))
            .collect();
        self.lockstep.advance();
        let tick = self.lockstep.tick();
        let mut out = Vec::new();
        for robot in self.lockstep.take_left() {
            self.gone[robot] = true;
            self.last_intents[robot] = None;
            out.push(WorldEvent::AgentLeft { robot, tick });
        }
        for (robot, was) in before.into_iter().enumerate() {
            if !was && self.lockstep.is_live(robot) {
                self.gone[robot] = false;
                self.last_intents[robot] = None;
                out.push(WorldEvent::AgentJoined { robot, tick });
            }
        }
        if self.lockstep.live_count() == 0 {
            self.phase = Phase::Over;
            out.push(WorldEvent::Exit(Err(WorldFailure::EveryAgentGone)));
            return out;
        }
        out.extend(self.publish_all(now));
        out
    }

    /// A robot's agent comes back into the run (SPEC §9.3): a new process with
    /// the id of one that left or died. Its robot is put back into the arena at
    /// tick `at_tick` (or at the next), and gets observations from then on.
    /// A robot coming back with another body kind (a real robot into a
    /// simulated world) or another controller's dimension is refused.
    /// A notice heard while this world waits to start (a restart settling: a
    /// robot whose new process was coming back when the world before went) is
    /// taken when it starts.
    pub fn on_joining(&mut self, j: &protocol::Joining, now: Duration) -> Vec<WorldEvent> {
        if let Phase::Waiting { .. } = self.phase {
            if (j.robot as usize) < self.robots() {
                self.early_joins.retain(|e| e.robot != j.robot);
                self.early_joins.push(j.clone());
            }
            return Vec::new();
        }
        if self.phase != Phase::Running {
            return Vec::new();
        }
        match self.join(j) {
            Ok(true) => self.advance_while_ready(now),
            Ok(false) => Vec::new(),
            Err(why) => vec![WorldEvent::JoinRefused {
                robot: j.robot as usize,
                why,
            }],
        }
    }

    /// Takes robot `j.robot` back at its tick, if it is out of the arena and
    /// of this run (`Ok(false)`: nothing to do; `Err`: why it is refused).
    fn join(&mut self, j: &protocol::Joining) -> Result<bool, String> {
        let robot = j.robot as usize;
        if robot >= self.robots() || self.lockstep.is_live(robot) {
            return Ok(false);
        }
        if self.finished[robot] {
            // Its agent sent its final report before it went: the run's
            // books hold that robot's results, and its particles are done.
            // The coordinator tells the new process so, and it leaves.
            return Ok(false);
        }
        let refuse = Err;
        if j.body != "sim" {
            return refuse(format!(
                "agent {robot} came back with body `{}`, but this world simulates its robots: \
                 start it with `--body sim`",
                j.body
            ));
        }
        if let Some(dim) = self.dim.filter(|d| *d != j.dim as usize) {
            return refuse(format!(
                "agent {robot} came back with a controller of dimension {}, but the run's is {dim}: \
                 it is not an agent of this run",
                j.dim
            ));
        }
        Ok(self.lockstep.take_back(robot, j.at_tick))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{World, WorldConfig};
    use protocol::SlotId;

    fn node(robots: usize) -> WorldNode {
        let c = WorldConfig {
            robots,
            ..WorldConfig::default()
        };
        WorldNode::new(
            Lockstep::new(World::new(c, 1).unwrap(), 9),
            NodeConfig::default(),
            Duration::ZERO,
        )
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn published(out: &[WorldEvent]) -> Vec<u16> {
        out.iter()
            .filter_map(|e| match e {
                WorldEvent::Publish(o) => Some(o.robot),
                _ => None,
            })
            .collect()
    }

    fn answer(n: &mut WorldNode, robot: u16, intent: Intent, now: Duration) -> Vec<WorldEvent> {
        let tick = n.lockstep().tick();
        n.on_command(
            Command {
                tick,
                robot,
                left: 0.1,
                right: 0.1,
                intent,
                records: 0,
            },
            now,
        )
    }

    const S0: SlotId = SlotId {
        iteration: 1,
        slot: 0,
    };

    fn running(robots: usize) -> WorldNode {
        let mut n = node(robots);
        for r in 0..robots {
            n.on_agent(r, true, ms(10));
        }
        let out = n.on_timer(ms(400));
        assert!(matches!(out[0], WorldEvent::Started { .. }), "{out:?}");
        n
    }

    #[test]
    fn a_new_run_starts_once_every_agent_is_there_and_no_started_token_came() {
        let mut n = node(2);
        assert!(n.on_agent(0, true, ms(10)).is_empty());
        assert!(n.on_agent(1, true, ms(20)).is_empty());
        // Within the grace a `started` token could still make it a restart.
        assert!(n.on_timer(ms(200)).is_empty());
        let out = n.on_timer(ms(330));
        assert_eq!(
            out[0],
            WorldEvent::Started {
                live: vec![0, 1],
                restart: false
            }
        );
        assert_eq!(published(&out), vec![0, 1]);
        assert!(!n.is_restart());
    }

    #[test]
    fn a_restart_starts_with_the_agents_that_came_back_once_they_settle() {
        let mut n = node(3);
        n.on_agent(0, true, ms(10));
        assert!(n.on_started_token(0, true, ms(15)).is_empty());
        n.on_agent(2, true, ms(500));
        assert!(n.on_started_token(2, true, ms(510)).is_empty());
        // The next deadline is the settle time from the last arrival.
        assert_eq!(n.poll_timeout(), Some(ms(2510)));
        assert!(n.on_timer(ms(2400)).is_empty(), "settling from 510 ms");
        let out = n.on_timer(ms(2510));
        assert_eq!(
            out[0],
            WorldEvent::Started {
                live: vec![0, 2],
                restart: true
            }
        );
        assert_eq!(published(&out), vec![0, 2]);
        // Robot 1's agent reconnects late (its liveliness token, then its
        // `started` one): it is live again and gets its observation.
        assert!(n.on_agent(1, true, ms(2600)).is_empty());
        let out = n.on_started_token(1, true, ms(2601));
        assert_eq!(out[0], WorldEvent::AgentBack { robot: 1, tick: 0 });
        assert_eq!(published(&out), vec![1]);
    }

    #[test]
    fn a_restart_leaves_out_a_new_process_coming_back_and_takes_it_back_by_its_notice() {
        // Robot 1's new process (`--rejoin`) is up but was never taken back:
        // it holds no `started` token, so it is not an agent of the run
        // reconnecting, before the start or after it.
        let mut n = node(3).expecting_dim(3);
        for r in [0, 1, 2] {
            n.on_agent(r, true, ms(10));
        }
        n.on_started_token(0, true, ms(20));
        n.on_started_token(2, true, ms(20));
        assert_eq!(n.poll_timeout(), Some(ms(2020)));
        let out = n.on_timer(ms(2020));
        assert_eq!(
            out[0],
            WorldEvent::Started {
                live: vec![0, 2],
                restart: true
            }
        );
        assert!(!n.lockstep().is_live(1));
        // Its token going and coming changes nothing: it is not back.
        assert!(n.on_agent(1, false, ms(2100)).is_empty());
        assert!(n.on_agent(1, true, ms(2200)).is_empty());
        assert!(!n.lockstep().is_live(1));
        // Its notice takes it back at the next tick.
        assert!(n.on_joining(&joining(1, "sim", 3), ms(2300)).is_empty());
        answer(&mut n, 0, Intent::Drive, ms(2310));
        let out = answer(&mut n, 2, Intent::Drive, ms(2320));
        assert!(
            out.contains(&WorldEvent::AgentJoined { robot: 1, tick: 1 }),
            "{out:?}"
        );
        assert_eq!(published(&out), vec![0, 1, 2]);
        // Then its first observation makes it declare `started`: nothing more.
        assert!(n.on_started_token(1, true, ms(2330)).is_empty());
    }

    #[test]
    fn a_notice_heard_while_a_restart_settles_is_taken_when_it_starts() {
        let mut n = node(2).expecting_dim(3);
        n.on_agent(0, true, ms(10));
        n.on_started_token(0, true, ms(10));
        n.on_agent(1, true, ms(20));
        assert!(n.on_joining(&joining(1, "sim", 3), ms(30)).is_empty());
        // It settles from the last arrival, robot 1's process at 20 ms.
        let out = n.on_timer(ms(2020));
        assert_eq!(
            out[0],
            WorldEvent::Started {
                live: vec![0],
                restart: true
            }
        );
        let out = answer(&mut n, 0, Intent::Drive, ms(2020));
        assert!(
            out.contains(&WorldEvent::AgentJoined { robot: 1, tick: 1 }),
            "{out:?}"
        );
        // One refused while it settles is refused when it starts.
        let mut n = node(2).expecting_dim(3);
        n.on_agent(0, true, ms(10));
        n.on_started_token(0, true, ms(10));
        n.on_joining(&joining(1, "khepera4", 3), ms(30));
        let out = n.on_timer(ms(2010));
        assert!(
            matches!(out[1], WorldEvent::JoinRefused { robot: 1, .. }),
            "{out:?}"
        );
    }

    #[test]
    fn a_tick_advances_when_every_live_robot_has_answered_and_late_ones_get_their_observation_again(
    ) {
        let mut n = running(2);
        assert!(answer(&mut n, 0, Intent::Place(S0), ms(410)).is_empty());
        // Robot 1 is missing: its resend is due 200 ms after the last publish.
        let due = n.poll_timeout().expect("a robot is missing");
        assert!(n.on_timer(due - ms(1)).is_empty(), "not late yet");
        assert!(n.on_timer(ms(500)).is_empty(), "not late yet");
        assert_eq!(published(&n.on_timer(ms(610))), vec![1], "robot 1 is late");
        assert_eq!(n.poll_timeout(), Some(ms(810)));
        let out = answer(&mut n, 1, Intent::Place(S0), ms(620));
        assert_eq!(published(&out), vec![0, 1]);
        assert_eq!(n.lockstep().tick(), 1);
        assert_eq!(n.lockstep().slot(), Some(S0));
    }

    #[test]
    fn a_lost_agent_is_not_waited_for_and_never_comes_back() {
        let mut n = running(2);
        answer(&mut n, 0, Intent::Drive, ms(410));
        let out = n.on_agent(1, false, ms(420));
        assert_eq!(out[0], WorldEvent::AgentLost { robot: 1, tick: 0 });
        // Robot 0 had answered: the tick goes on without robot 1.
        assert_eq!(published(&out), vec![0]);
        assert!(
            n.on_agent(1, true, ms(430)).is_empty(),
            "a dead agent reappearing"
        );
        assert!(!n.lockstep().is_live(1));
    }

    #[test]
    fn the_run_ends_when_every_live_agent_is_done_and_the_world_leaves_after_them() {
        let mut n = running(2);
        answer(&mut n, 0, Intent::Done, ms(410));
        let out = answer(&mut n, 1, Intent::Done, ms(1410));
        let WorldEvent::Finished(stats) = &out[0] else {
            panic!("{out:?}")
        };
        assert_eq!((stats.robots, stats.live, stats.ticks), (2, 2, 0));
        assert!((stats.seconds - 1.01).abs() < 1e-9, "{stats:?}");
        assert!(n.on_agent(0, false, ms(1500)).is_empty());
        assert_eq!(
            n.on_agent(1, false, ms(1600)),
            vec![WorldEvent::Exit(Ok(()))]
        );
    }

    #[test]
    fn a_world_whose_agents_all_die_gives_up() {
        let mut n = running(1);
        let out = n.on_agent(0, false, ms(500));
        assert_eq!(
            out.last(),
            Some(&WorldEvent::Exit(Err(WorldFailure::EveryAgentGone)))
        );
    }

    fn joining(robot: u16, body: &str, dim: u32) -> protocol::Joining {
        protocol::Joining {
            robot,
            epoch: 2,
            at_tick: 0,
            body: body.into(),
            dim,
        }
    }

    /// A running world of 2 robots whose robot 1 leaves by the script at tick 1
    /// for `away` ticks; the ticks before the leave answered.
    fn scripted(away: u64) -> WorldNode {
        let c = WorldConfig {
            robots: 2,
            leaves: vec![protocol::ScriptedLeave {
                robot: 1,
                at_s: 0.032,
                for_s: 0.032 * away as f64,
            }],
            ..WorldConfig::default()
        };
        let mut n = WorldNode::new(
            Lockstep::new(World::new(c, 1).unwrap(), 9),
            NodeConfig::default(),
            Duration::ZERO,
        )
        .expecting_dim(24);
        for r in 0..2 {
            n.on_agent(r, true, ms(10));
        }
        n.on_timer(ms(400));
        let wait = Intent::Wait { next: S0 };
        // Tick 0: both wait. Tick 1: robot 0 waits (robot 1 answers next).
        answer(&mut n, 0, wait, ms(401));
        answer(&mut n, 1, wait, ms(401));
        answer(&mut n, 0, wait, ms(402));
        n
    }

    #[test]
    fn a_robot_that_leaves_by_the_script_is_waited_for_at_its_return_and_put_back() {
        let mut n = scripted(2);
        let wait = Intent::Wait { next: S0 };
        // Robot 1 leaves at tick 1, its script's tick.
        let out = answer(&mut n, 1, Intent::Leave, ms(402));
        assert!(
            out.contains(&WorldEvent::AgentLeft { robot: 1, tick: 2 }),
            "{out:?}"
        );
        assert_eq!(published(&out), vec![0], "no observation for a robot away");
        assert!(n.lockstep().world().is_away(1));
        // Its agent's token going is no news now.
        assert!(n.on_agent(1, false, ms(403)).is_empty());
        // Tick 2 passes; at tick 3, its return, the world waits for it.
        answer(&mut n, 0, wait, ms(404));
        let out = answer(&mut n, 0, wait, ms(405));
        assert!(published(&out).is_empty(), "waiting for robot 1: {out:?}");
        assert_eq!(n.lockstep().awaited(), Some(1));
        assert_eq!(n.poll_timeout(), Some(ms(405) + Duration::from_secs(60)));
        // A real robot, or another controller, cannot come back here.
        let refused = n.on_joining(&joining(1, "khepera3", 24), ms(406));
        assert!(
            matches!(&refused[..], [WorldEvent::JoinRefused { robot: 1, why }] if why.contains("--body sim")),
            "{refused:?}"
        );
        let refused = n.on_joining(&joining(1, "sim", 22), ms(406));
        assert!(
            matches!(&refused[..], [WorldEvent::JoinRefused { robot: 1, why }] if why.contains("dimension 22")),
            "{refused:?}"
        );
        // Its new agent comes: the tick goes on and the robot is back at its end.
        let out = n.on_joining(&joining(1, "sim", 24), ms(407));
        assert!(
            out.contains(&WorldEvent::AgentJoined { robot: 1, tick: 4 }),
            "{out:?}"
        );
        assert_eq!(published(&out), vec![0, 1]);
        let obs: Vec<&Observation> = out
            .iter()
            .filter_map(|e| match e {
                WorldEvent::Publish(o) => Some(o),
                _ => None,
            })
            .collect();
        assert!(
            obs.iter().all(|o| o.joined == vec![1]),
            "every robot hears of it"
        );
        assert!(!n.lockstep().world().is_away(1));
    }

    #[test]
    fn a_robot_due_back_that_does_not_come_is_given_up_after_the_patience() {
        let mut n = scripted(1);
        let wait = Intent::Wait { next: S0 };
        answer(&mut n, 1, Intent::Leave, ms(402));
        assert!(published(&answer(&mut n, 0, wait, ms(403))).is_empty());
        assert_eq!(n.lockstep().awaited(), Some(1));
        assert!(n.on_timer(ms(403) + Duration::from_secs(59)).is_empty());
        let out = n.on_timer(ms(403) + Duration::from_secs(60));
        assert_eq!(out[0], WorldEvent::ReturnMissed { robot: 1, tick: 2 });
        assert_eq!(published(&out), vec![0], "the run goes on without it");
    }
}
