//! The zenoh edge of `robot-agent`: moves the [`AgentCore`]'s messages on and off
//! the bus. Observations come from the world, bests and states from the other
//! agents, deaths from liveliness; every received message is decoded, validated,
//! and dropped and counted if invalid.
//!
//! The agent also serves the experiment and its own history (every report it
//! sent), so a restarted world or a coordinator that attaches later can pick the
//! run up; once finished it stays until a coordinator says it has collected its
//! final report, or `--linger` runs out.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::{
    encode, keys, Collected, History, IterationReport, Limits, Observation, Outage, ParticleBest,
    ParticleState, RobotId,
};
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
}

/// Runs the agent until its run is over.
pub async fn run(args: Args) -> anyhow::Result<()> {
    let session = bus::open(
        &args.zenoh.with_config(args.config.as_deref()),
        &["tcp/127.0.0.1:0"],
        &[bus::WORLD_ENDPOINT],
    )
    .await?;
    let run = args.run.clone();
    let experiment =
        bus::fetch_experiment(&session, &run, Duration::from_secs(args.patience)).await?;
    let cfg = AgentConfig::from_experiment(args.id, &experiment).map_err(|e| anyhow::anyhow!(e))?;
    let limits = Limits {
        robots: cfg.robots,
        population: cfg.pso.population,
        dim: cfg.pso.dim,
        iterations: cfg.pso.iterations,
        max_wheel_speed: cfg.max_wheel_speed,
    };
    let (_obs_sub, mut observations) =
        bus::subscribe(&session, &keys::observation(&run, args.id)).await?;
    let (_best_sub, mut bests) =
        bus::subscribe(&session, &format!("swarm/{run}/pso/best/*")).await?;
    let (_state_sub, mut states) =
        bus::subscribe(&session, &format!("swarm/{run}/pso/state/*")).await?;
    let (_alive_sub, mut alive) = bus::watch(&session, &format!("swarm/{run}/alive/**")).await?;
    let (_collected_sub, mut collected) = bus::subscribe(&session, &keys::collected(&run)).await?;
    // Every agent keeps every report, so a coordinator that attaches later gets
    // those of agents that have died since.
    let (_report_sub, mut reports) =
        bus::subscribe(&session, &format!("swarm/{run}/report/*")).await?;
    let commands = bus::fast_publisher(&session, keys::command(&run, args.id)).await?;
    // Serve the experiment (for a restarted world or coordinator) and our history.
    let experiment_bytes = encode(&experiment);
    let _config_q = bus::serve(&session, keys::config(&run), move || {
        vec![experiment_bytes.clone()]
    })
    .await?;
    let history = Arc::new(Mutex::new(History {
        robot: args.id,
        ..History::default()
    }));
    let served = history.clone();
    let _history_q = bus::serve(&session, keys::history(&run, args.id), move || {
        history_chunks(&served.lock().expect("not poisoned"))
    })
    .await?;
    // The token last: when others see it, our subscribers are in place.
    let _token = session
        .liveliness()
        .declare_token(keys::alive(&run, "agent", args.id as u32))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let drops = bus::Drops::default();
    let (mut core, first) = AgentCore::new(cfg);
    let edge = Edge {
        session: &session,
        run: &run,
        commands: &commands,
        drops: &drops,
        history: &history,
    };
    edge.publish(first).await?;
    tracing::info!(robot = args.id, run = %run, "agent ready");
    let mut started = None;
    let mut pause = bus::PauseGuard::new(args.zenoh.lease_ms);
    // A live world sends a live agent an observation at least every 200 ms.
    const ABANDONED: Duration = Duration::from_secs(10);
    let mut last_observation = tokio::time::Instant::now();
    let mut world_up = false;
    // Since when, and in which iteration, the world has been gone.
    let mut outage: Option<(tokio::time::Instant, u32)> = None;
    // Armed once the run is over for us.
    let mut lingering = false;
    let linger = tokio::time::sleep(Duration::from_secs(365 * 24 * 3600));
    tokio::pin!(linger);
    loop {
        if core.is_done() && !lingering {
            tracing::info!(
                robot = args.id,
                "run over; waiting up to {} s for a coordinator to collect the results",
                args.linger
            );
            lingering = true;
            linger
                .as_mut()
                .reset(tokio::time::Instant::now() + Duration::from_secs(args.linger));
        }
        let out = tokio::select! {
            // The pause check first: after a stop, nothing else may run before it.
            biased;
            tick = pause.tick() => {
                if let Err(gap) = tick {
                    anyhow::bail!(
                        "this agent was stopped for {:.1} s, longer than its lease: the others have declared it \
                         dead and adopted its particles; leaving",
                        gap.as_secs_f64()
                    );
                }
                let silent = last_observation.elapsed();
                if world_up && started.is_some() && !core.is_done() && silent > ABANDONED {
                    anyhow::bail!(
                        "the world has sent this agent nothing for {:.0} s although it is alive: it has \
                         declared this agent dead (and the others adopted its particles); leaving",
                        silent.as_secs_f64()
                    );
                }
                Vec::new()
            }
            Some((key, bytes)) = observations.recv() => {
                match bus::receive::<Observation>(&bytes, &key, &limits, &drops) {
                    Some(obs) if obs.robot == args.id => {
                        last_observation = tokio::time::Instant::now();
                        if started.is_none() {
                            // Tells a restarted world that this run is in progress.
                            started = Some(session.liveliness().declare_token(keys::started(&run, args.id)).await
                                .map_err(|e| anyhow::anyhow!("{e}"))?);
                        }
                        core.on_observation(&obs)
                    }
                    _ => Vec::new(),
                }
            }
            Some((key, bytes)) = reports.recv() => {
                if let Some(r) = bus::receive::<IterationReport>(&bytes, &key, &limits, &drops) {
                    if r.robot != args.id && bus::last_id(&key) == Some(r.robot as u32) {
                        history.lock().expect("not poisoned").reports.push(r);
                    }
                }
                Vec::new()
            }
            Some((key, bytes)) = collected.recv() => {
                if let Some(c) = bus::receive::<Collected>(&bytes, &key, &limits, &drops) {
                    if core.is_done() && c.robots.contains(&args.id) {
                        tracing::info!(robot = args.id, "the coordinator has our results; leaving");
                        break;
                    }
                }
                Vec::new()
            }
            _ = &mut linger, if lingering => {
                tracing::warn!(robot = args.id, "no coordinator collected the results within {} s; leaving", args.linger);
                break;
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
                if key.contains("/alive/world/") {
                    if !up && world_up && started.is_some() && !core.is_done() {
                        outage = Some((tokio::time::Instant::now(), core.swarm().iteration() + 1));
                    }
                    if let Some((since, iteration)) = outage.filter(|_| up) {
                        outage = None;
                        tracing::info!(robot = args.id, "world back after {:.1} s", since.elapsed().as_secs_f64());
                        history.lock().expect("not poisoned").outages.push(Outage {
                            iteration: iteration.min(limits.iterations + 1),
                            seconds: since.elapsed().as_secs_f64(),
                        });
                    }
                    world_up = up;
                    last_observation = tokio::time::Instant::now();
                    if !up && !core.is_done() {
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
        edge.publish(out).await?;
    }
    tracing::info!(robot = args.id, dropped = drops.total(), kinds = ?drops.snapshot(), "agent done");
    Ok(())
}

/// Where an agent's messages go.
struct Edge<'a> {
    session: &'a bus::zenoh::Session,
    run: &'a str,
    commands: &'a bus::zenoh::pubsub::Publisher<'static>,
    drops: &'a bus::Drops,
    history: &'a Mutex<History>,
}

impl Edge<'_> {
    async fn publish(&self, out: Vec<Outgoing>) -> anyhow::Result<()> {
        let (session, run) = (self.session, self.run);
        for o in out {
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
                    let bytes = encode(&r);
                    self.history
                        .lock()
                        .expect("not poisoned")
                        .reports
                        .push(r.clone());
                    bus::put(session, keys::report(run, r.robot), bytes).await?
                }
                Outgoing::Final(mut f) => {
                    f.dropped += self.drops.total();
                    let bytes = encode(&f);
                    self.history.lock().expect("not poisoned").final_report = Some(f.clone());
                    bus::put(session, keys::final_report(run, f.robot), bytes).await?
                }
            }
        }
        Ok(())
    }
}

/// The history as replies that each stay well under the codec's size limit: the
/// reports in order, a few per reply, and the final report and the outages in
/// the last one.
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
