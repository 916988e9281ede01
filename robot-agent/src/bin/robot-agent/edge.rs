//! The zenoh edge of `robot-agent`: moves observations, bests, states, reports,
//! liveliness changes and the clock into the [`AgentNode`] and its messages out.
//! Every received message goes through the [`bus::Inbox`] (decoded, validated,
//! its key checked; refused ones counted); every decision is the node's.
//!
//! With a simulated body the clock of the run is the world's observations; with
//! a real body (`--body khepera3|khepera4`) it is the control period on the wall
//! clock: each deadline reads the body, ticks the node and drives the wheels
//! (the body itself and the deadlines are in `drive.rs`).
//!
//! The agent also serves the experiment and its own history, so a restarted
//! world or a coordinator that attaches later can pick the run up. On stdout it
//! prints one JSON line when it is ready (`"event": "ready"`) and one when it
//! leaves (`"event": "left"`, with `ok` and the reason); tests read them.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::keys::{self, pattern, Role};
use protocol::{
    encode, Collected, IterationReport, Observation, ParticleBest, ParticleState, RobotId,
};
use robot_agent::body::Kind;
use robot_agent::config::AgentConfig;
use robot_agent::learner::Outgoing;
use robot_agent::node::{AgentEvent, AgentNode, Leaving, NodeConfig};
use robot_agent::realtime::RealtimeConfig;
use serde_json::json;
/// One robot of the distributed swarm: runs its controller in its own body,
/// evaluates the particles it holds and trades bests with its ring neighbours.
///
/// With `--body sim` (the default) the body is a robot of a `sim-world`, in
/// lockstep; with `--body khepera3|khepera4` it is a real robot over I2C (the
/// Linux bus, or a relay on the robot), ticking at the control period of the
/// wall clock, with no world.
#[derive(Debug, clap::Parser)]
#[command(
    name = "robot-agent",
    version,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
pub struct Cli {
    /// Learn (no subcommand), or another task.
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Learning flags.
    #[command(flatten)]
    pub learn: Args,
}

/// What else the binary does.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Runs a learned controller on a real body without learning, for a
    /// demonstration; prints one JSON line of statistics at the end.
    Replay(crate::drive::ReplayArgs),
    /// Serves a robot's I2C bus over TCP, for an agent that runs on another
    /// computer (`--i2c tcp:HOST:PORT` there). Runs on the robot.
    Relay(crate::drive::RelayArgs),
}

/// Flags of learning.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// This robot's id, 0..N.
    #[arg(long, required = true)]
    pub id: Option<RobotId>,
    /// Run name: the key prefix `swarm/<run>/`.
    #[arg(long, default_value = "swarm")]
    pub run: String,
    /// Seconds to wait for the coordinator's experiment, and with `--rejoin`
    /// for the world's first observation (none: the run is over, or its world
    /// is down).
    #[arg(long, default_value_t = 60)]
    pub patience: u64,
    /// Seconds a finished agent waits for a coordinator to collect its final
    /// report (`coordinator attach` can do it if the coordinator died) before it
    /// leaves anyway.
    #[arg(long, default_value_t = 600, value_name = "SECONDS")]
    pub linger: u64,
    /// Zenoh session flags (by default: connect to the world at
    /// tcp/127.0.0.1:7447, listen on tcp/127.0.0.1:0).
    #[command(flatten)]
    pub zenoh: bus::ZenohArgs,
    /// A zenoh configuration file (JSON5): the same as `--zenoh-config`.
    #[arg(long, value_name = "FILE", conflicts_with = "zenoh_config")]
    pub config: Option<std::path::PathBuf>,
    /// Most status telemetry messages per wall-clock second
    /// (`swarm/<run>/telemetry/agent/<id>`, sent when the state changes and
    /// only while someone subscribes); 0 sends none.
    #[arg(long, default_value_t = 10.0, value_name = "HZ")]
    pub telemetry_hz: f64,
    /// Bring this robot back into a run in progress (SPEC §9.3): this process
    /// replaces an agent of the same id that left (SIGTERM, or the experiment's
    /// `[[leave]]`) or died. The world puts the robot back, the agents that
    /// hold its particles hand them back, it re-evaluates each personal best
    /// once and goes on. Needs `pso.schedule = "asynchronous"`.
    #[arg(long)]
    pub rejoin: bool,
    /// Fault injection for the tests: `R:N` drops the N-th record of the
    /// asynchronous schedule (a best or a state) this process receives from
    /// robot R, as the bus can lose one; the agent then asks R for it again.
    #[arg(long, hide = true, value_name = "R:N", value_parser = lose_record)]
    pub lose_record: Option<(RobotId, u32)>,
    /// The body.
    #[command(flatten)]
    pub body: crate::drive::BodyArgs,
}

fn lose_record(s: &str) -> Result<(RobotId, u32), String> {
    let (r, n) = s.split_once(':').ok_or("expected R:N")?;
    let r = r.parse().map_err(|e| format!("robot `{r}`: {e}"))?;
    let n = n.parse().map_err(|e| format!("N `{n}`: {e}"))?;
    Ok((r, n))
}

/// Drops the record `--lose-record` names, once.
struct Loser {
    target: Option<(RobotId, u32)>,
    seen: u32,
}

impl Loser {
    /// Whether to drop this record of `from` (numbered `seq`).
    fn drops(&mut self, from: RobotId, seq: u32) -> bool {
        match self.target {
            Some((r, n)) if r == from && seq > 0 => {
                self.seen += 1;
                if self.seen == n {
                    tracing::warn!(from, seq, "--lose-record: dropped this record");
                    self.target = None;
                    return true;
                }
                false
            }
            _ => false,
        }
    }
}

/// The exit status of an agent after a planned leave: a new process started
/// with `--rejoin` brings its robot back (launch/spawn.sh does it).
pub const PLANNED_LEAVE: u8 = 3;

/// Runs the command line: `Ok(true)` after a planned leave.
pub async fn main(cli: Cli) -> anyhow::Result<bool> {
    match cli.command {
        Some(Command::Replay(a)) => crate::drive::replay(a).await.map(|()| false),
        Some(Command::Relay(a)) => crate::drive::relay(a).await.map(|()| false),
        None => run(cli.learn).await,
    }
}

/// Runs the agent until its run is over, or it leaves: `Ok(true)` after a
/// planned leave (exit status [`PLANNED_LEAVE`]).
pub async fn run(args: Args) -> anyhow::Result<bool> {
    let id = args.id.expect("clap requires --id");
    let result = learn(args, id).await;
    let line = match &result {
        Ok(reason) => json!({"event": "left", "robot": id, "ok": true, "reason": reason}),
        Err(e) => json!({"event": "left", "robot": id, "ok": false, "reason": format!("{e:#}")}),
    };
    println!("{line}");
    result.map(|reason| reason == "planned-leave")
}

/// The error of a process that was stopped past its lease.
fn stopped(gap: Duration) -> anyhow::Error {
    anyhow::anyhow!(
        "this agent was stopped for {:.1} s, longer than its lease: the others have declared it \
         dead and adopted its particles; leaving",
        gap.as_secs_f64()
    )
}

/// Watches, from a task of its own, for a stop past the lease while the agent
/// joins (the waits on the bus before its loop, which has its own guard). A
/// process stopped meanwhile finds its links gone, and every token with them,
/// when it wakes: it must leave, not take that for the deaths of all the others.
struct JoinWatch {
    detector: std::sync::Arc<std::sync::Mutex<(bus::PauseDetector, Option<Duration>)>>,
    start: std::time::Instant,
    task: tokio::task::JoinHandle<()>,
}

impl JoinWatch {
    fn start(lease_ms: u64) -> JoinWatch {
        let start = std::time::Instant::now();
        let detector = std::sync::Arc::new(std::sync::Mutex::new((
            bus::PauseDetector::new(lease_ms),
            None,
        )));
        let shared = detector.clone();
        let task = tokio::spawn(async move {
            let mut every = tokio::time::interval(Duration::from_millis(100));
            every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                every.tick().await;
                let mut d = shared.lock().expect("not poisoned");
                if let Err(gap) = d.0.tick(start.elapsed()) {
                    d.1.get_or_insert(gap);
                }
            }
        });
        JoinWatch {
            detector,
            start,
            task,
        }
    }

    /// Whether the process was stopped past its lease since [`JoinWatch::start`]
    /// (the last stretch too: the task may not have run since a wake).
    fn check(self) -> anyhow::Result<()> {
        self.task.abort();
        let mut d = self.detector.lock().expect("not poisoned");
        let now = d.0.tick(self.start.elapsed());
        match d.1.or(now.err()) {
            Some(gap) => Err(stopped(gap)),
            None => Ok(()),
        }
    }
}

async fn learn(args: Args, id: RobotId) -> anyhow::Result<&'static str> {
    if !(args.telemetry_hz.is_finite() && args.telemetry_hz >= 0.0) {
        anyhow::bail!(
            "--telemetry-hz must be a number ≥ 0 (0 sends no status telemetry), got {}",
            args.telemetry_hz
        );
    }
    let kind = args.body.body;
    // A real body is opened (and checked) before anything else.
    let body = match kind {
        Kind::Sim => None,
        _ => Some(crate::drive::open(&args.body)?),
    };
    // Watched from here to the loop (which has its own guard): see JoinWatch.
    let watch = JoinWatch::start(args.zenoh.lease_ms);
    let session = bus::open(
        &args
            .zenoh
            .with_config(args.config.as_deref())
            .member(&args.run, bus::secure::Identity::Agent(id)),
        &["tcp/127.0.0.1:0"],
        &[bus::WORLD_ENDPOINT],
    )
    .await?;
    let result = learn_on(&args, id, kind, body, watch, &session).await;
    // Closed here, not left to the end of the process: closing writes out what
    // is still queued (a planned leave's notice and last records, a final
    // report), while a process that just exits drops them with its sockets.
    // Bounded: a soak saw a close that never returned (after a world and a
    // coordinator were killed), and the process then held its token for ever.
    match tokio::time::timeout(SESSION_CLOSE, session.close()).await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::warn!(robot = id, "closing the bus session: {e}"),
        Err(_) => tracing::warn!(
            robot = id,
            "the bus session did not close within {} s; leaving without it",
            SESSION_CLOSE.as_secs()
        ),
    }
    result
}

/// How long an agent's exit waits for its bus session to close (and write
/// out what is queued).
const SESSION_CLOSE: Duration = Duration::from_secs(3);

/// [`learn`] on its open session.
async fn learn_on(
    args: &Args,
    id: RobotId,
    kind: Kind,
    body: Option<crate::drive::DynBody>,
    watch: JoinWatch,
    session: &bus::zenoh::Session,
) -> anyhow::Result<&'static str> {
    let run = args.run.clone();
    let experiment =
        bus::fetch_experiment(session, &run, Duration::from_secs(args.patience)).await?;
    let cfg = AgentConfig::for_body(id, &experiment, kind)?;
    let period = Duration::from_secs_f64(cfg.control_period_s);
    let inbox = bus::Inbox::new(&run, experiment.limits);
    // Only a simulated body hears the world.
    let (_obs_sub, mut observations) = match kind {
        Kind::Sim => {
            let (s, r) = bus::subscribe(session, &keys::observation(&run, id)).await?;
            (Some(s), r)
        }
        _ => (None, tokio::sync::mpsc::unbounded_channel().1),
    };
    let (_best_sub, mut bests) = bus::subscribe(session, &pattern::bests(&run)).await?;
    let (_leave_sub, mut leaves) = bus::subscribe(session, &pattern::leaves(&run)).await?;
    let (_join_sub, mut joins) = bus::subscribe(session, &pattern::joins(&run)).await?;
    // `coordinator leave --robot <id>`: a planned leave asked over the bus.
    let (_asked_sub, mut asked) = bus::subscribe(session, &keys::leave_request(&run, id)).await?;
    let (_state_sub, mut states) = bus::subscribe(session, &pattern::states(&run)).await?;
    let (_alive_sub, mut alive) = bus::watch(session, &pattern::alive(&run)).await?;
    let (_collected_sub, mut collected) = bus::subscribe(session, &keys::collected(&run)).await?;
    // Every agent keeps every report, so a coordinator that attaches later gets
    // those of agents that have died since.
    let (_report_sub, mut reports) = bus::subscribe(session, &pattern::reports(&run)).await?;
    let commands = bus::fast_publisher(session, keys::command(&run, id)).await?;
    let clock = tokio::time::Instant::now();
    let node_config = NodeConfig {
        linger: Duration::from_secs(args.linger),
        rejoin_patience: Duration::from_secs(args.patience),
        ..NodeConfig::default()
    };
    let rt = body.as_ref().map(|_| RealtimeConfig {
        recovery_ticks: (cfg.body.recovery_s / cfg.control_period_s).round() as u64,
        max_bus_failures: args.body.max_bus_failures,
    });
    // A robot that may join (an id from the run's `robots` up to its
    // `max_robots`) comes into the run in progress as a rejoiner does: it
    // holds nothing until its share of the particles is handed to it.
    let rejoin = args.rejoin || cfg.is_joiner();
    if cfg.is_joiner() {
        tracing::info!(
            robot = id,
            robots = cfg.robots,
            max_robots = cfg.max_robots(),
            "joining the run in progress"
        );
    }
    let (node, first) = match (rejoin, rt) {
        (true, rt) => {
            // This process's own number, to tell it from the one before.
            let process = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64);
            AgentNode::rejoining(cfg, rt, process, node_config, clock.elapsed())?
        }
        (false, None) => AgentNode::new(cfg, node_config, clock.elapsed()),
        (false, Some(rt)) => AgentNode::realtime(cfg, rt, node_config, clock.elapsed()),
    };
    // Stops the wheels when dropped: at the end, on an error, and on a panic.
    let mut wheels = body.map(crate::drive::Wheels::new);
    let node = Arc::new(Mutex::new(node));
    // Serve the experiment (for a restarted world or coordinator) and our history.
    let experiment_bytes = encode(&experiment);
    let _config_q = bus::serve(session, keys::config(&run), move || {
        vec![experiment_bytes.clone()]
    })
    .await?;
    let served = node.clone();
    let _history_q = bus::serve(session, keys::history(&run, id), move || {
        served.lock().expect("not poisoned").history_chunks()
    })
    .await?;
    // Our records of the asynchronous schedule, for a peer whose bus lost one
    // and asks again (`keys::record_request`): answered on their own keys.
    let mut record_qs = Vec::new();
    for (pattern, bests) in [(pattern::bests(&run), true), (pattern::states(&run), false)] {
        let served = node.clone();
        let (run, me) = (run.clone(), id);
        record_qs.push(
            bus::serve_by(session, pattern, move |params| {
                let Some((from, seq)) = keys::parse_record_request(params) else {
                    return Vec::new();
                };
                if from != me {
                    return Vec::new();
                }
                tracing::info!(robot = me, seq, "a peer asks for our record again");
                match served.lock().expect("not poisoned").record(seq) {
                    Some(Outgoing::Best(b)) if bests => {
                        vec![(keys::best(&run, b.particle), encode(b))]
                    }
                    Some(Outgoing::State(s)) if !bests => {
                        vec![(keys::state(&run, s.particle), encode(s))]
                    }
                    _ => Vec::new(),
                }
            })
            .await?,
        );
    }
    // Records asked for again come back here.
    let (refetch, mut fetched) = tokio::sync::mpsc::unbounded_channel::<bus::Received>();
    // The token last: when others see it, our subscribers are in place.
    let _token = session
        .liveliness()
        .declare_token(keys::alive(&run, Role::Agent, id as u32))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    // A process coming into the run in progress says so to those that come
    // later (`keys::back`).
    let _back_token = match rejoin {
        true => Some(
            session
                .liveliness()
                .declare_token(keys::back(&run, id))
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?,
        ),
        false => None,
    };
    let mut started_token = None;
    if rejoin {
        linked_to_the_others(session, &run, id, experiment.robots).await?;
    }
    let edge = Edge {
        session,
        run: &run,
        commands: &commands,
    };
    for e in first {
        if let AgentEvent::Send(o) = e {
            edge.send(o).await?;
        }
    }
    tracing::info!(robot = id, run = %run, body = %kind, "agent ready");
    println!(
        "{}",
        json!({"event": "ready", "robot": id, "run": run, "body": kind.name()})
    );
    let mut feed = StatusFeed::declare(session, &run, id, args.telemetry_hz).await?;
    feed.held = node.lock().expect("not poisoned").status().particles;
    watch.check()?;
    let mut pause = bus::PauseGuard::new(args.zenoh.lease_ms);
    let mut loser = Loser {
        target: args.lose_record,
        seen: 0,
    };
    let mut ticks = crate::drive::Deadlines::new(period);
    let mut signals = crate::drive::Signals::new()?;
    loop {
        let ticking = wheels.is_some() && !node.lock().expect("not poisoned").is_done();
        let events = tokio::select! {
            // The pause check first: after a stop, nothing else may run before it.
            biased;
            why = signals.recv() => {
                if let Some(w) = wheels.as_mut() {
                    w.stop();
                }
                let mut n = node.lock().expect("not poisoned");
                if why != "SIGTERM" || n.has_left() {
                    anyhow::bail!("{why}: wheels stopped; leaving");
                }
                // SIGTERM: a planned leave (a battery swap). The notice goes
                // out; a new process with --rejoin brings the robot back.
                tracing::info!(robot = id, "SIGTERM: a planned leave; start this agent again with --rejoin to bring the robot back");
                n.leave(clock.elapsed())
            }
            Some(sample) = asked.recv() => match inbox.take::<protocol::LeaveRequest>(&sample) {
                // The same planned leave as SIGTERM's, once: a request repeated
                // while the notice is on its way changes nothing.
                Some(_) if !node.lock().expect("not poisoned").has_left() => {
                    if let Some(w) = wheels.as_mut() {
                        w.stop();
                    }
                    tracing::info!(robot = id, "asked to leave (coordinator leave): a planned leave; start this agent again with --rejoin to bring the robot back");
                    node.lock().expect("not poisoned").leave(clock.elapsed())
                }
                _ => Vec::new(),
            },
            tick = pause.tick() => {
                if let Err(gap) = tick {
                    return Err(stopped(gap));
                }
                node.lock().expect("not poisoned").on_timer(clock.elapsed())
            }
            (late, skipped) = ticks.next(), if ticking => {
                let w = wheels.as_mut().expect("ticking needs a body");
                let reading = w.read();
                let mut n = node.lock().expect("not poisoned");
                let ((left, right), mut events) = n.on_tick(reading, late, skipped, clock.elapsed());
                if let Err(e) = w.drive(left, right) {
                    events.extend(n.on_drive_failed(&e));
                }
                if n.is_done() {
                    w.stop();
                }
                events
            }
            Some(sample) = observations.recv() => match inbox.take::<Observation>(&sample) {
                Some(obs) => node.lock().expect("not poisoned").on_observation(&obs, clock.elapsed()),
                None => Vec::new(),
            },
            Some(sample) = reports.recv() => {
                if let Some(r) = inbox.take::<IterationReport>(&sample) {
                    node.lock().expect("not poisoned").on_report(r);
                }
                Vec::new()
            }
            Some(sample) = collected.recv() => match inbox.take::<Collected>(&sample) {
                Some(c) => node.lock().expect("not poisoned").on_collected(&c),
                None => Vec::new(),
            },
            Some(sample) = bests.recv() => match inbox.take::<ParticleBest>(&sample) {
                Some(b) if loser.drops(b.from, b.seq) => Vec::new(),
                Some(b) => node.lock().expect("not poisoned").on_best(b, clock.elapsed()),
                None => Vec::new(),
            },
            Some(sample) = states.recv() => match inbox.take::<ParticleState>(&sample) {
                Some(s) if loser.drops(s.from, s.seq) => Vec::new(),
                Some(s) => node.lock().expect("not poisoned").on_state(s, clock.elapsed()),
                None => Vec::new(),
            },
            Some(sample) = fetched.recv() => match keys::parse(&run, &sample.0) {
                Some(keys::Key::Best(_)) => match inbox.take::<ParticleBest>(&sample) {
                    Some(b) => node.lock().expect("not poisoned").on_best(b, clock.elapsed()),
                    None => Vec::new(),
                },
                Some(keys::Key::State(_)) => match inbox.take::<ParticleState>(&sample) {
                    Some(s) => node.lock().expect("not poisoned").on_state(s, clock.elapsed()),
                    None => Vec::new(),
                },
                _ => Vec::new(),
            },
            Some(sample) = leaves.recv() => match inbox.take::<protocol::Leaving>(&sample) {
                Some(l) => node.lock().expect("not poisoned").on_leaving(l, clock.elapsed()),
                None => Vec::new(),
            },
            Some(sample) = joins.recv() => match inbox.take::<protocol::Joining>(&sample) {
                Some(j) => node.lock().expect("not poisoned").on_joining(&j, clock.elapsed()),
                None => Vec::new(),
            },
            Some((key, up)) = alive.recv() => {
                let mut n = node.lock().expect("not poisoned");
                if let Some(r) = inbox.back(&key) {
                    n.on_back(r, up);
                    continue;
                }
                match inbox.alive(&key) {
                    Some((Role::World, _)) => n.on_world(up, clock.elapsed()),
                    Some((Role::Agent, r)) => n.on_agent(r as RobotId, up, clock.elapsed()),
                    _ => Vec::new(),
                }
            }
            else => anyhow::bail!("the subscriptions closed"),
        };
        node.lock()
            .expect("not poisoned")
            .set_edge_drops(inbox.drops().total());
        let lost = events
            .iter()
            .filter_map(|e| match e {
                AgentEvent::AgentLost(r) => Some(*r),
                _ => None,
            })
            .collect::<Vec<_>>();
        let over = events.iter().any(|e| matches!(e, AgentEvent::RunOver));
        feed.update(&node, &lost, over).await;
        for event in events {
            match event {
                AgentEvent::Send(o) => edge.send(o).await?,
                AgentEvent::DeclareStarted => {
                    started_token = Some(
                        session
                            .liveliness()
                            .declare_token(keys::started(&run, id))
                            .await
                            .map_err(|e| anyhow::anyhow!("{e}"))?,
                    );
                }
                AgentEvent::AgentLost(r) => tracing::warn!(robot = id, lost = r, "agent lost"),
                AgentEvent::Fetch(missing) => {
                    tracing::warn!(
                        robot = id,
                        ?missing,
                        "records the world counts have not arrived: asking their publishers again"
                    );
                    let (session, run, back) = (session.clone(), run.clone(), refetch.clone());
                    tokio::spawn(async move {
                        for (from, seq) in missing {
                            let request = keys::record_request(&run, from, seq);
                            match bus::query_all(&session, &request, Duration::from_secs(1)).await {
                                Ok(replies) => replies.into_iter().for_each(|r| {
                                    let _ = back.send(r);
                                }),
                                Err(e) => tracing::warn!("{e:#}"),
                            }
                        }
                    });
                }
                AgentEvent::WorldLost => {
                    tracing::warn!(robot = id, "world lost: pausing until it is back")
                }
                AgentEvent::WorldBack(s) => {
                    tracing::info!(robot = id, "world back after {s:.1} s")
                }
                AgentEvent::RunOver => tracing::info!(
                    robot = id,
                    "run over; waiting up to {} s for a coordinator to collect the results",
                    args.linger
                ),
                AgentEvent::Leave(Ok(why)) => {
                    let drops = inbox.drops();
                    let stale = match node.lock().expect("not poisoned").body() {
                        robot_agent::node::Body::Lockstep(a) => a.stale_observations(),
                        robot_agent::node::Body::Realtime(_) => 0,
                    };
                    tracing::info!(
                        robot = id,
                        dropped = drops.total(),
                        kinds = ?drops.snapshot(),
                        stale_observations = stale,
                        "agent done"
                    );
                    drop(started_token);
                    return Ok(match why {
                        Leaving::Collected => {
                            tracing::info!(robot = id, "the coordinator has our results; leaving");
                            "collected"
                        }
                        Leaving::TooLate => {
                            tracing::warn!(
                                robot = id,
                                "came back too late: robot {id}'s process before this one finished \
                                 the run and the coordinator has its results; nothing to rejoin, leaving"
                            );
                            "too-late"
                        }
                        Leaving::LingerOver => {
                            tracing::warn!(
                                robot = id,
                                "no coordinator collected the results within {} s; leaving",
                                args.linger
                            );
                            "linger-over"
                        }
                        Leaving::Planned => {
                            if let Some(w) = wheels.as_mut() {
                                w.stop();
                            }
                            tracing::info!(
                                robot = id,
                                "left the run (a planned leave): wheels stopped"
                            );
                            "planned-leave"
                        }
                    });
                }
                AgentEvent::Leave(Err(e)) => return Err(e.into()),
            }
        }
    }
}

/// How long a rejoining agent waits to be linked to the other agents before its
/// notice goes out (an agent that died never shows up).
const REJOIN_LINKS_WAIT: Duration = Duration::from_secs(5);

/// How long after it sees the others a rejoining agent gives them to take in its
/// subscriptions (they cross the same new links the other way).
const REJOIN_SETTLE: Duration = Duration::from_secs(1);

/// Waits until this new process of robot `me` sees the liveliness token of
/// every other agent of the run's start, ids `0..robots` (or [`REJOIN_LINKS_WAIT`]), then
/// [`REJOIN_SETTLE`]. Peers do not relay and this process reaches the others
/// through gossip after it reaches the world: a record another agent publishes
/// before it knows this process's subscriptions never arrives, and once the
/// notice is out the world counts the others' records for it, so it would wait
/// for that record for ever, and the world with it. Seeing a peer's token
/// proves our end of the link, not theirs; the settle time covers theirs. It
/// is a heuristic that makes a lost record rarer; one lost all the same is
/// asked for again from its publisher ([`AgentEvent::Fetch`]).
async fn linked_to_the_others(
    session: &bus::zenoh::Session,
    run: &str,
    me: RobotId,
    robots: RobotId,
) -> anyhow::Result<()> {
    let deadline = tokio::time::Instant::now() + REJOIN_LINKS_WAIT;
    loop {
        let seen: std::collections::BTreeSet<u32> = bus::tokens(
            session,
            &pattern::alive_of(run, Role::Agent),
            Duration::from_millis(300),
        )
        .await?
        .iter()
        .filter_map(|k| match keys::parse(run, k) {
            Some(keys::Key::Alive(Role::Agent, r)) if r != me as u32 => Some(r),
            _ => None,
        })
        .collect();
        if (0..robots as u32).all(|r| r == me as u32 || seen.contains(&r)) {
            tokio::time::sleep(REJOIN_SETTLE).await;
            return Ok(());
        }
        if tokio::time::Instant::now() >= deadline {
            let missing: Vec<u32> = (0..robots as u32)
                .filter(|r| *r != me as u32 && !seen.contains(r))
                .collect();
            tracing::warn!(
                robot = me,
                ?missing,
                "rejoining without a link to these agents (dead, or not reachable)"
            );
            tokio::time::sleep(REJOIN_SETTLE).await;
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// The agent's telemetry: its status (`telemetry/agent/<id>`) when it changes,
/// at most `--telemetry-hz` times a second and at least once a second while
/// someone watches, and
/// the particles it adopts (`telemetry/fault`).
struct StatusFeed {
    robot: RobotId,
    status: bus::Telemetry,
    faults: bus::Telemetry,
    /// The last status sent, without its timing (which changes every tick).
    last: Option<protocol::telemetry::AgentStatus>,
    sent_at: tokio::time::Instant,
    /// The particles held, to tell the adopted ones.
    held: Vec<protocol::ParticleId>,
    /// The shortest time between two statuses; `None`: no telemetry at all.
    every: Option<Duration>,
}

impl StatusFeed {
    const HEARTBEAT: Duration = Duration::from_secs(1);

    async fn declare(
        session: &bus::zenoh::Session,
        run: &str,
        robot: RobotId,
        hz: f64,
    ) -> anyhow::Result<StatusFeed> {
        Ok(StatusFeed {
            every: (hz > 0.0).then(|| Duration::from_secs_f64(1.0 / hz)),
            robot,
            status: bus::Telemetry::declare(session, keys::telemetry::agent(run, robot)).await?,
            faults: bus::Telemetry::declare(session, keys::telemetry::fault(run)).await?,
            last: None,
            sent_at: tokio::time::Instant::now(),
            held: Vec::new(),
        })
    }

    /// After the node has handled an input: `lost`, the agents it has just seen
    /// die; `over`, whether its run has just ended (that status always goes).
    async fn update(&mut self, node: &Mutex<AgentNode>, lost: &[RobotId], over: bool) {
        use protocol::telemetry::{FaultEvent, TELEMETRY_VERSION};
        let Some(every) = self.every else {
            return;
        };
        if !lost.is_empty() {
            let held = node.lock().expect("not poisoned").status().particles;
            let adopted: Vec<_> = held
                .iter()
                .filter(|p| !self.held.contains(p))
                .copied()
                .collect();
            if !adopted.is_empty() {
                let fault = FaultEvent {
                    v: TELEMETRY_VERSION,
                    source: format!("agent/{}", self.robot),
                    kind: "adopted".into(),
                    robot: lost.first().copied(),
                    detail: format!(
                        "agent {} adopted particles {adopted:?} of agent(s) {lost:?}",
                        self.robot
                    ),
                };
                self.faults.send_always(&fault).await;
            }
            self.held = held;
        }
        let due = self.sent_at.elapsed() >= every;
        if !(self.status.wanted() && (due || over)) {
            return;
        }
        let status = node.lock().expect("not poisoned").status();
        let bare = protocol::telemetry::AgentStatus {
            timing: None,
            ..status.clone()
        };
        if over || self.last.as_ref() != Some(&bare) || self.sent_at.elapsed() >= Self::HEARTBEAT {
            self.status.send(&status).await;
            self.last = Some(bare);
            self.sent_at = tokio::time::Instant::now();
        }
    }
}

/// Where an agent's messages go.
struct Edge<'a> {
    session: &'a bus::zenoh::Session,
    run: &'a str,
    commands: &'a bus::zenoh::pubsub::Publisher<'static>,
}

impl Edge<'_> {
    async fn send(&self, o: Outgoing) -> anyhow::Result<()> {
        let (session, run) = (self.session, self.run);
        {
            match o {
                Outgoing::Command(c) => {
                    let _ = self.commands.put(encode(&c)).await;
                }
                Outgoing::Best(b) => {
                    bus::put(session, keys::best(run, b.particle), encode(&b)).await?
                }
                Outgoing::State(s) => {
                    bus::put(session, keys::state(run, s.particle), encode(&s)).await?
                }
                Outgoing::Report(r) => {
                    bus::put(session, keys::report(run, r.robot), encode(&r)).await?
                }
                Outgoing::Final(f) => {
                    bus::put(session, keys::final_report(run, f.robot), encode(&f)).await?
                }
                Outgoing::Leaving(l) => {
                    bus::put(session, keys::leave(run, l.robot), encode(&l)).await?
                }
                Outgoing::Joining(j) => {
                    bus::put(session, keys::join(run, j.robot), encode(&j)).await?
                }
                Outgoing::Alarm(text) => tracing::error!(run, "{text}"),
            }
        }
        Ok(())
    }
}
