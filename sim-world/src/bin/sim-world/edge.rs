//! The zenoh edge of `sim-world`: gets the experiment (from the coordinator, or
//! from the agents when this world restarts a run in progress), then moves
//! commands, liveliness changes and the clock into the [`WorldNode`] and its
//! observations out. Every decision is the node's.
//!
//! On stdout it prints one JSON line when the run starts (`"event": "started"`)
//! and one when it is over (`"event": "finished"`, with the ticks per second);
//! tests and `coordinator bench-lockstep` read them.

use std::time::Duration;

use anyhow::Context;
use protocol::keys::{self, pattern, Role};
use protocol::{encode, Command};
use serde_json::json;
use sim_world::lockstep::{world_from_experiment, Lockstep};
use sim_world::node::{NodeConfig, WorldEvent, WorldNode};
use sim_world::World;

/// The simulated arena of a distributed run: Rapier 2-D physics for every
/// robot, stepped in lockstep with the robot agents over zenoh.
#[derive(Debug, clap::Parser)]
#[command(name = "sim-world", version)]
pub struct Args {
    /// Run name: the key prefix `swarm/<run>/` shared with the agents and coordinator.
    #[arg(long, default_value = "swarm")]
    pub run: String,
    /// Seconds to wait for the coordinator's experiment.
    #[arg(long, default_value_t = 60)]
    pub patience: u64,
    /// When restarting a run in progress: start once no agent has reconnected for
    /// this long (or all are back).
    #[arg(long, default_value_t = 2000, value_name = "MS")]
    pub settle_ms: u64,
    /// Zenoh session flags (the world listens on tcp/127.0.0.1:7447 by default).
    #[command(flatten)]
    pub zenoh: bus::ZenohArgs,
    /// A zenoh configuration file (JSON5): the same as `--zenoh-config`.
    #[arg(long, value_name = "FILE", conflicts_with = "zenoh_config")]
    pub config: Option<std::path::PathBuf>,
    /// Pace the world to the wall clock: a tick no faster than the control
    /// period (32 ms by default), so the whole distributed system runs at
    /// robot pace, as a rehearsal of a run on real robots.
    #[arg(long)]
    pub realtime: bool,
    /// Most arena telemetry messages per wall-clock second
    /// (`swarm/<run>/telemetry/arena`: poses, wheel speeds, readings; sent only
    /// while someone subscribes); 0 sends none.
    #[arg(long, default_value_t = 10.0, value_name = "HZ")]
    pub telemetry_hz: f64,
}

/// Holds each new tick's observations back until its deadline on the wall
/// clock; a world that falls behind by more than a period starts again from
/// now instead of rushing to catch up.
struct Pace {
    period: Duration,
    last_tick: Option<u64>,
    deadline: tokio::time::Instant,
}

impl Pace {
    fn new(period: Duration) -> Pace {
        Pace {
            period,
            last_tick: None,
            deadline: tokio::time::Instant::now(),
        }
    }

    async fn wait(&mut self, tick: u64) {
        let now = tokio::time::Instant::now();
        match self.last_tick {
            Some(last) if tick > last => {
                self.deadline += self.period * (tick - last).min(u32::MAX as u64) as u32;
                if self.deadline + self.period < now {
                    self.deadline = now;
                }
            }
            Some(_) => return, // a resend, or an older tick
            None => self.deadline = now,
        }
        self.last_tick = Some(tick);
        tokio::time::sleep_until(self.deadline).await;
    }
}

/// Runs the world until every live agent is done and has left.
pub async fn run(args: Args) -> anyhow::Result<()> {
    if !(args.telemetry_hz.is_finite() && args.telemetry_hz >= 0.0) {
        anyhow::bail!(
            "--telemetry-hz must be a number ≥ 0 (0 sends no arena telemetry), got {}",
            args.telemetry_hz
        );
    }
    let session = bus::open(
        &args
            .zenoh
            .with_config(args.config.as_deref())
            .member(&args.run, bus::secure::Identity::World),
        &[bus::WORLD_ENDPOINT],
        &[],
    )
    .await?;
    let run = args.run.clone();
    let _token = session
        .liveliness()
        .declare_token(keys::alive(&run, Role::World, 0))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let experiment =
        bus::fetch_experiment(&session, &run, Duration::from_secs(args.patience)).await?;
    let (config, seed) = world_from_experiment(&experiment)
        .with_context(|| format!("the experiment of run `{run}`"))?;
    let robots = config.robots;
    let period = Duration::from_secs_f64(config.control_period);
    let inbox = bus::Inbox::new(&run, experiment.limits);
    // A new epoch for every start, so agents notice a restarted world.
    let epoch = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_nanos() as u64);
    let clock = tokio::time::Instant::now();
    let node_config = NodeConfig {
        settle: Duration::from_millis(args.settle_ms),
        ..NodeConfig::default()
    };
    let mut node = WorldNode::new(
        Lockstep::new(World::new(config, seed)?, epoch),
        node_config,
        clock.elapsed(),
    )
    .expecting_dim(experiment.limits.dim);
    let (_cmd_sub, mut commands) = bus::subscribe(&session, &pattern::commands(&run)).await?;
    let (_alive_sub, mut alive) =
        bus::watch(&session, &pattern::alive_of(&run, Role::Agent)).await?;
    let (_started_sub, mut started) = bus::watch(&session, &pattern::started(&run)).await?;
    let (_join_sub, mut joins) = bus::subscribe(&session, &pattern::joins(&run)).await?;
    let mut pace = args.realtime.then(|| Pace::new(period));
    let mut publishers = Vec::with_capacity(robots);
    for r in 0..robots {
        publishers.push(bus::fast_publisher(&session, keys::observation(&run, r as u16)).await?);
    }
    let arena = bus::Telemetry::declare(&session, keys::telemetry::arena(&run)).await?;
    let faults = bus::Telemetry::declare(&session, keys::telemetry::fault(&run)).await?;
    let telemetry_every =
        (args.telemetry_hz > 0.0).then(|| Duration::from_secs_f64(1.0 / args.telemetry_hz));
    let mut telemetry_at = tokio::time::Instant::now();
    tracing::info!(run = %run, robots, "world ready; waiting for the agents");
    let mut pause = bus::PauseGuard::new(args.zenoh.lease_ms);
    loop {
        // The node's next deadline (a resend, the end of a settle time): sleep
        // until then unless something comes in.
        let deadline = node.poll_timeout();
        let timer = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(clock + d).await,
                None => std::future::pending().await,
            }
        };
        let events = tokio::select! {
            // The pause check first: after a stop, nothing else may run before it.
            biased;
            Err(gap) = pause.tick(), if node.is_running() => {
                anyhow::bail!(
                    "the world was stopped for {:.1} s, longer than its lease: the agents have paused; \
                     start it again (sim-world --run {run} ...) and it resumes the run",
                    gap.as_secs_f64()
                );
            }
            Some(sample) = commands.recv() => match inbox.take::<Command>(&sample) {
                Some(cmd) => node.on_command(cmd, clock.elapsed()),
                None => Vec::new(),
            },
            Some((key, up)) = alive.recv() => match inbox.alive(&key) {
                Some((Role::Agent, r)) => node.on_agent(r as usize, up, clock.elapsed()),
                _ => Vec::new(),
            },
            Some(sample) = joins.recv() => match inbox.take::<protocol::Joining>(&sample) {
                Some(j) => node.on_joining(&j, clock.elapsed()),
                None => Vec::new(),
            },
            Some((key, up)) = started.recv() => match inbox.alive(&key) {
                Some((Role::Agent, r)) => node.on_started_token(r as usize, up, clock.elapsed()),
                _ => Vec::new(),
            },
            _ = timer => node.on_timer(clock.elapsed()),
            else => anyhow::bail!("the subscriptions closed"),
        };
        for event in events {
            match event {
                WorldEvent::Publish(obs) => {
                    if let Some(p) = pace.as_mut() {
                        p.wait(obs.tick).await;
                    }
                    let _ = publishers[obs.robot as usize].put(encode(&obs)).await;
                }
                WorldEvent::Started { live, restart } => {
                    if restart {
                        tracing::info!(
                            back = ?live,
                            "a run in progress: resuming with the agents that are alive (the other robots stand as obstacles)"
                        );
                    }
                    tracing::info!(live = live.len(), restart, "agents alive: starting");
                    signal(
                        &json!({"event": "started", "run": run, "live": live, "restart": restart}),
                    );
                }
                WorldEvent::AgentLost { robot, tick } => {
                    tracing::warn!(robot, tick, "agent lost: its robot stays as an obstacle");
                    faults
                        .send_always(&fault(
                            "agent_lost",
                            robot,
                            format!(
                                "agent {robot} lost at tick {tick}: its robot stays as an obstacle"
                            ),
                        ))
                        .await;
                }
                WorldEvent::AgentLeft { robot, tick } => {
                    tracing::info!(robot, tick, "agent left: its robot is out of the arena");
                    faults
                        .send_always(&fault(
                            "agent_left",
                            robot,
                            format!("agent {robot} left at tick {tick}: its robot is away"),
                        ))
                        .await;
                }
                WorldEvent::AgentJoined { robot, tick } => {
                    tracing::info!(robot, tick, "robot back in the arena");
                    faults
                        .send_always(&fault(
                            "agent_joined",
                            robot,
                            format!("agent {robot} came back at tick {tick}"),
                        ))
                        .await;
                }
                WorldEvent::JoinRefused { robot, why } => {
                    tracing::error!(robot, "coming back refused: {why}");
                    faults.send_always(&fault("join_refused", robot, why)).await;
                }
                WorldEvent::ReturnMissed { robot, tick } => {
                    let why = format!(
                        "robot {robot} was due back at tick {tick} by the script, but no agent brought it \
                         back within {} s: going on without it",
                        node_config.return_patience.as_secs()
                    );
                    tracing::warn!(robot, tick, "{why}");
                    faults
                        .send_always(&fault("return_missed", robot, why))
                        .await;
                }
                WorldEvent::AgentBack { robot, tick } => {
                    tracing::info!(robot, tick, "agent back");
                    faults
                        .send_always(&fault(
                            "agent_back",
                            robot,
                            format!("agent {robot} back at tick {tick}"),
                        ))
                        .await;
                }
                WorldEvent::Finished(stats) => {
                    let dropped = inbox.drops().total();
                    tracing::info!(
                        ticks = stats.ticks,
                        steps = stats.steps,
                        slots = stats.slots,
                        dropped,
                        "every agent is done; waiting for them to leave"
                    );
                    // `coordinator bench-lockstep` and the tests read this line.
                    let mut line = serde_json::to_value(&stats).expect("stats encode");
                    line["event"] = json!("finished");
                    line["run"] = json!(run);
                    line["dropped"] = json!(dropped);
                    signal(&line);
                }
                WorldEvent::Exit(result) => return result.map_err(anyhow::Error::from),
            }
        }
        if let Some(every) = telemetry_every {
            if arena.wanted() && telemetry_at.elapsed() >= every {
                telemetry_at = tokio::time::Instant::now();
                arena.send(&node.lockstep().world().telemetry()).await;
            }
        }
    }
}

/// A fault as the world's telemetry tells it.
fn fault(kind: &str, robot: usize, detail: String) -> protocol::telemetry::FaultEvent {
    protocol::telemetry::FaultEvent {
        v: protocol::telemetry::TELEMETRY_VERSION,
        source: "world".into(),
        kind: kind.into(),
        robot: Some(robot as protocol::RobotId),
        detail,
    }
}

/// One machine-readable line on stdout.
fn signal(v: &serde_json::Value) {
    println!("{v}");
}
