//! The zenoh edge of `robot-agent`: moves the [`AgentCore`]'s messages on and off
//! the bus. Observations come from the world, bests and states from the other
//! agents, deaths from liveliness; every received message is decoded, validated,
//! and dropped and counted if invalid.

use std::time::Duration;

use protocol::{encode, keys, Limits, Observation, ParticleBest, ParticleState, RobotId};
use robot_agent::agent::{AgentConfig, AgentCore, Outgoing};

/// One robot of the distributed swarm: runs its controller in its own body,
/// evaluates the particles it holds and trades bests with its ring neighbours.
#[derive(Debug, clap::Parser)]
#[command(name = "robot-agent", version)]
pub struct Args {
    /// This robot's id, 0..N.
    #[arg(long)]
    pub id: RobotId,
    /// Run name: the key prefix `swarm/<run>/`.
    #[arg(long, default_value = "swarm")]
    pub run: String,
    /// Seconds to wait for the coordinator's experiment.
    #[arg(long, default_value_t = 60)]
    pub patience: u64,
    /// Zenoh session flags (by default: connect to the world at
    /// tcp/127.0.0.1:7447, listen on tcp/127.0.0.1:0).
    #[command(flatten)]
    pub zenoh: bus::ZenohArgs,
}

/// Runs the agent until its run is over.
pub async fn run(args: Args) -> anyhow::Result<()> {
    let session = bus::open(&args.zenoh, &["tcp/127.0.0.1:0"], &[bus::WORLD_ENDPOINT]).await?;
    let run = args.run.clone();
    let experiment =
        bus::fetch_experiment(&session, &run, Duration::from_secs(args.patience)).await?;
    let cfg = AgentConfig::from_experiment(args.id, &experiment).map_err(|e| anyhow::anyhow!(e))?;
    let limits = Limits {
        robots: cfg.robots,
        population: cfg.pso.population,
        dim: cfg.pso.dim,
        iterations: cfg.pso.iterations,
    };
    let (_obs_sub, mut observations) =
        bus::subscribe(&session, &keys::observation(&run, args.id)).await?;
    let (_best_sub, mut bests) =
        bus::subscribe(&session, &format!("swarm/{run}/pso/best/*")).await?;
    let (_state_sub, mut states) =
        bus::subscribe(&session, &format!("swarm/{run}/pso/state/*")).await?;
    let (_alive_sub, mut alive) = bus::watch(&session, &format!("swarm/{run}/alive/**")).await?;
    let commands = bus::fast_publisher(&session, keys::command(&run, args.id)).await?;
    // The token last: when others see it, our subscribers are in place.
    let _token = session
        .liveliness()
        .declare_token(keys::alive(&run, "agent", args.id as u32))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let drops = bus::Drops::default();
    let (mut core, first) = AgentCore::new(cfg);
    publish(&session, &run, &commands, first, &drops).await?;
    tracing::info!(robot = args.id, run = %run, "agent ready");
    let mut world_seen = false;
    loop {
        let out = tokio::select! {
            Some((key, bytes)) = observations.recv() => {
                match bus::receive::<Observation>(&bytes, &key, &limits, &drops) {
                    Some(obs) if obs.robot == args.id => core.on_observation(&obs),
                    _ => Vec::new(),
                }
            }
            Some((key, bytes)) = bests.recv() => {
                match bus::receive::<ParticleBest>(&bytes, &key, &limits, &drops) {
                    Some(b) if bus::last_id(&key) == Some(b.particle) => core.on_best(b),
                    Some(_) => { drops.count("key-mismatch", &key, "particle id differs from the key"); Vec::new() }
                    None => Vec::new(),
                }
            }
            Some((key, bytes)) = states.recv() => {
                match bus::receive::<ParticleState>(&bytes, &key, &limits, &drops) {
                    Some(s) if bus::last_id(&key) == Some(s.particle) => core.on_state(s),
                    Some(_) => drops.count("key-mismatch", &key, "particle id differs from the key"),
                    None => {}
                }
                Vec::new()
            }
            Some((key, up)) = alive.recv() => {
                let world = key.contains("/alive/world/");
                if world {
                    if up { world_seen = true; } else if world_seen && core.is_done() {
                        tracing::info!(robot = args.id, "the world has finished; leaving");
                        break;
                    } else {
                        tracing::warn!(robot = args.id, "world lost: pausing until it is back");
                    }
                    Vec::new()
                } else if key.contains("/alive/agent/") && !up {
                    match bus::last_id(&key).filter(|id| *id < limits.robots as u32) {
                        Some(r) => {
                            tracing::warn!(robot = args.id, lost = r, "agent lost");
                            core.on_agent_lost(r as RobotId)
                        }
                        None => Vec::new(),
                    }
                } else {
                    Vec::new()
                }
            }
            else => break,
        };
        publish(&session, &run, &commands, out, &drops).await?;
    }
    tracing::info!(robot = args.id, dropped = drops.total(), kinds = ?drops.snapshot(), "agent done");
    Ok(())
}

async fn publish(
    session: &bus::zenoh::Session,
    run: &str,
    commands: &bus::zenoh::pubsub::Publisher<'static>,
    out: Vec<Outgoing>,
    drops: &bus::Drops,
) -> anyhow::Result<()> {
    for o in out {
        match o {
            Outgoing::Command(c) => {
                let _ = commands.put(encode(&c)).await;
            }
            Outgoing::Best(b) => bus::put(session, keys::best(run, b.particle), encode(&b)).await?,
            Outgoing::State(s) => {
                bus::put(session, keys::state(run, s.particle), encode(&s)).await?
            }
            Outgoing::Report(r) => {
                bus::put(session, keys::report(run, r.robot), encode(&r)).await?
            }
            Outgoing::Final(mut f) => {
                f.dropped += drops.total();
                bus::put(session, keys::final_report(run, f.robot), encode(&f)).await?
            }
        }
    }
    Ok(())
}
