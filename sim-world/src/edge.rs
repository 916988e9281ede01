//! The zenoh edge of `sim-world`: gets the experiment from the coordinator, then
//! runs the [`Lockstep`] over the bus: per tick it publishes every live robot's
//! observation and waits for every live robot's command, sending a missing
//! robot's observation again every 200 ms; an agent whose liveliness token goes
//! is no longer waited for and its robot stays as an obstacle.
//!
//! A world started while agents of the run hold their `started` token is a
//! restart: it takes the experiment from the agents, starts with the agents
//! that are there (the others' robots stand as obstacles), and the agents redo
//! the evaluations that were in flight. When every agent is done the world stays
//! up, as the meeting point of the mesh, until the agents have left.

use std::time::Duration;

use anyhow::Context;
use protocol::{encode, keys, Command, Intent, Limits};
use sim_world::lockstep::{world_from_experiment, Lockstep};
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
}

/// Runs the world until every live agent is done and has left.
pub async fn run(args: Args) -> anyhow::Result<()> {
    let session = bus::open(
        &args.zenoh.with_config(args.config.as_deref()),
        &[bus::WORLD_ENDPOINT],
        &[],
    )
    .await?;
    let _token = session
        .liveliness()
        .declare_token(keys::alive(&args.run, "world", 0))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let experiment =
        bus::fetch_experiment(&session, &args.run, Duration::from_secs(args.patience)).await?;
    let (config, seed) = world_from_experiment(&experiment).map_err(|e| anyhow::anyhow!(e))?;
    let robots = config.robots;
    let iterations: u32 = toml::from_str::<toml::Table>(&experiment.toml)
        .ok()
        .and_then(|t| t.get("pso")?.get("iterations")?.as_integer())
        .unwrap_or(0) as u32;
    let limits = Limits {
        robots: robots as u16,
        population: u32::MAX,
        dim: 0, // commands carry no vectors
        iterations,
        max_wheel_speed: config.robot.max_wheel_speed,
    };
    // A new epoch for every start, so agents notice a restarted world.
    let epoch = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_nanos() as u64);
    let mut lockstep = Lockstep::new(World::new(config, seed)?, epoch);
    let (_cmd_sub, mut commands) =
        bus::subscribe(&session, &format!("swarm/{}/robot/*/cmd", args.run)).await?;
    let (_alive_sub, mut alive) =
        bus::watch(&session, &format!("swarm/{}/alive/agent/*", args.run)).await?;
    let mut publishers = Vec::with_capacity(robots);
    for r in 0..robots {
        publishers
            .push(bus::fast_publisher(&session, keys::observation(&args.run, r as u16)).await?);
    }
    let drops = bus::Drops::default();
    // Robots whose agent left while this world ran: they never come back.
    let mut gone = vec![false; robots];
    let restart = wait_for_agents(&args, &mut alive, &session, &mut lockstep).await?;
    tracing::info!(
        live = lockstep.live_count(),
        restart,
        "{} agents alive: starting",
        lockstep.live_count()
    );
    let mut last_intents: Vec<Option<Intent>> = vec![None; robots];
    let started = std::time::Instant::now();
    let mut pause = bus::PauseGuard::new(args.zenoh.lease_ms);
    let resend_every = Duration::from_millis(200);
    let mut resend =
        tokio::time::interval_at(tokio::time::Instant::now() + resend_every, resend_every);
    loop {
        for obs in lockstep.observations() {
            let _ = publishers[obs.robot as usize].put(encode(&obs)).await;
        }
        // Reset, not re-created: a new interval's first tick waits for the
        // timer's next millisecond, which capped the lockstep near 1 000 ticks/s.
        resend.reset();
        while !lockstep.ready() {
            tokio::select! {
                // The pause check first: after a stop, nothing else may run before it.
                biased;
                Err(gap) = pause.tick() => {
                    anyhow::bail!(
                        "the world was stopped for {:.1} s, longer than its lease: the agents have paused; \
                         start it again (sim-world --run {} ...) and it resumes the run",
                        gap.as_secs_f64(), args.run
                    );
                }
                Some((key, bytes)) = commands.recv() => {
                    if let Some(cmd) = bus::receive::<Command>(&bytes, &key, &limits, &drops) {
                        let (r, intent) = (cmd.robot as usize, cmd.intent);
                        if lockstep.on_command(cmd) {
                            last_intents[r] = Some(intent);
                        }
                    }
                }
                Some((key, up)) = alive.recv() => {
                    if let Some(r) = bus::last_id(&key).filter(|r| (*r as usize) < robots) {
                        let r = r as usize;
                        if !up && lockstep.is_live(r) {
                            tracing::warn!(robot = r, tick = lockstep.tick(), "agent lost: its robot stays as an obstacle");
                            lockstep.set_live(r, false);
                            last_intents[r] = None;
                            gone[r] = true;
                        } else if up && !lockstep.is_live(r) && !gone[r] {
                            // Reconnected after a restart of this world had begun.
                            tracing::info!(robot = r, tick = lockstep.tick(), "agent back");
                            lockstep.set_live(r, true);
                        }
                    }
                }
                _ = resend.tick() => {
                    for r in lockstep.missing() {
                        if let Some(obs) = lockstep.observation(r) {
                            let _ = publishers[r].put(encode(&obs)).await;
                        }
                    }
                }
            }
            if lockstep.live_count() == 0 {
                anyhow::bail!("every agent is gone");
            }
        }
        let all_done = (0..robots)
            .filter(|r| lockstep.is_live(*r))
            .all(|r| last_intents[r] == Some(Intent::Done));
        if all_done {
            let (steps, slots) = lockstep.counts();
            let seconds = started.elapsed().as_secs_f64();
            // One machine-readable line on stdout (coordinator bench-lockstep reads it).
            println!(
                "{}",
                serde_json::json!({
                    "run": args.run, "robots": robots, "live": lockstep.live_count(),
                    "ticks": lockstep.tick(), "steps": steps, "slots": slots,
                    "seconds": seconds, "ticks_per_s": lockstep.tick() as f64 / seconds,
                    "dropped": drops.total(), "restart": restart,
                })
            );
            tracing::info!(
                ticks = lockstep.tick(),
                steps,
                slots,
                dropped = drops.total(),
                "every agent is done; waiting for them to leave"
            );
            // Stay the meeting point of the mesh while the agents wait for a
            // coordinator to collect their results.
            while lockstep.live_count() > 0 {
                let (key, up) = alive.recv().await.context("liveliness stream closed")?;
                if let Some(r) = bus::last_id(&key).filter(|r| (*r as usize) < robots) {
                    if !up {
                        lockstep.set_live(r as usize, false);
                    }
                }
            }
            return Ok(());
        }
        lockstep.advance();
    }
}

/// Waits for the agents: all of them for a new run; for a run in progress (an
/// agent holds its `started` token) those that reconnect, until none has come
/// for `--settle-ms`. Returns whether this is a restart.
async fn wait_for_agents(
    args: &Args,
    alive: &mut tokio::sync::mpsc::UnboundedReceiver<bus::Alive>,
    session: &bus::zenoh::Session,
    lockstep: &mut Lockstep,
) -> anyhow::Result<bool> {
    let robots = lockstep.world().config().robots;
    let (_started_sub, mut started) =
        bus::watch(session, &format!("swarm/{}/started/*", args.run)).await?;
    tracing::info!(run = %args.run, robots, "world ready; waiting for the agents");
    let settle = Duration::from_millis(args.settle_ms);
    let mut restart = false;
    let mut seen = vec![false; robots];
    while !seen.iter().all(|s| *s) {
        let event = tokio::time::timeout(settle, async {
            tokio::select! {
                a = alive.recv() => a.map(|a| (false, a)),
                s = started.recv() => s.map(|s| (true, s)),
            }
        })
        .await;
        match event {
            Ok(Some((false, (key, up)))) => {
                if let Some(r) = bus::last_id(&key).filter(|r| (*r as usize) < robots) {
                    seen[r as usize] = up;
                    lockstep.set_live(r as usize, up);
                }
            }
            Ok(Some((true, (_, up)))) => restart |= up,
            Ok(None) => anyhow::bail!("liveliness stream closed"),
            Err(_) if restart && seen.iter().any(|s| *s) => break,
            Err(_) => {}
        }
    }
    if !restart {
        // Every agent may be back before their `started` tokens reached us.
        let key = format!("swarm/{}/started/*", args.run);
        restart = !bus::tokens(session, &key, Duration::from_millis(500))
            .await?
            .is_empty();
    }
    if restart {
        let back: Vec<usize> = (0..robots).filter(|r| seen[*r]).collect();
        tracing::info!(
            ?back,
            "a run in progress: resuming with the agents that are alive (the other robots stand as obstacles)"
        );
    }
    Ok(restart)
}
