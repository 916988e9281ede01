//! The zenoh edge of `sim-world`: gets the experiment from the coordinator, then
//! runs the [`Lockstep`] over the bus: per tick it publishes every live robot's
//! observation and waits for every live robot's command, sending a missing
//! robot's observation again every 200 ms; an agent whose liveliness token goes
//! is no longer waited for and its robot stays as an obstacle.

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
    /// Zenoh session flags (the world listens on tcp/127.0.0.1:7447 by default).
    #[command(flatten)]
    pub zenoh: bus::ZenohArgs,
}

/// Runs the world until every live agent is done.
pub async fn run(args: Args) -> anyhow::Result<()> {
    let session = bus::open(&args.zenoh, &[bus::WORLD_ENDPOINT], &[]).await?;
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
    tracing::info!(run = %args.run, robots, "world ready; waiting for the agents");
    // Start once every agent is there.
    let mut seen = vec![false; robots];
    while !seen.iter().all(|s| *s) {
        let (key, up) = alive.recv().await.context("liveliness stream closed")?;
        if let Some(r) = bus::last_id(&key).filter(|r| (*r as usize) < robots) {
            seen[r as usize] = up;
            lockstep.set_live(r as usize, up);
        }
    }
    tracing::info!("all {robots} agents alive: starting");
    let mut last_intents: Vec<Option<Intent>> = vec![None; robots];
    loop {
        for obs in lockstep.observations() {
            let _ = publishers[obs.robot as usize].put(encode(&obs)).await;
        }
        let mut resend = tokio::time::interval(Duration::from_millis(200));
        resend.tick().await;
        while !lockstep.ready() {
            tokio::select! {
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
                        if !up && lockstep.is_live(r as usize) {
                            tracing::warn!(robot = r, tick = lockstep.tick(), "agent lost: its robot stays as an obstacle");
                            lockstep.set_live(r as usize, false);
                            last_intents[r as usize] = None;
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
            tracing::info!(
                ticks = lockstep.tick(),
                steps,
                slots,
                dropped = drops.total(),
                "every agent is done"
            );
            return Ok(());
        }
        lockstep.advance();
    }
}
