//! The zenoh edge of `robot-agent`: moves observations, bests, states, reports,
//! liveliness changes and the clock into the [`AgentNode`] and its messages out.
//! Every received message goes through the [`bus::Inbox`] (decoded, validated,
//! its key checked; refused ones counted); every decision is the node's.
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
use robot_agent::agent::{AgentConfig, Outgoing};
use robot_agent::node::{AgentEvent, AgentNode, Leaving, NodeConfig};
use serde_json::json;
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
    let id = args.id;
    let result = learn(args).await;
    let line = match &result {
        Ok(reason) => json!({"event": "left", "robot": id, "ok": true, "reason": reason}),
        Err(e) => json!({"event": "left", "robot": id, "ok": false, "reason": format!("{e:#}")}),
    };
    println!("{line}");
    result.map(|_| ())
}

async fn learn(args: Args) -> anyhow::Result<&'static str> {
    let session = bus::open(
        &args.zenoh.with_config(args.config.as_deref()),
        &["tcp/127.0.0.1:0"],
        &[bus::WORLD_ENDPOINT],
    )
    .await?;
    let run = args.run.clone();
    let experiment =
        bus::fetch_experiment(&session, &run, Duration::from_secs(args.patience)).await?;
    let cfg = AgentConfig::from_experiment(args.id, &experiment)?;
    let inbox = bus::Inbox::new(&run, experiment.limits);
    let (_obs_sub, mut observations) =
        bus::subscribe(&session, &keys::observation(&run, args.id)).await?;
    let (_best_sub, mut bests) = bus::subscribe(&session, &pattern::bests(&run)).await?;
    let (_state_sub, mut states) = bus::subscribe(&session, &pattern::states(&run)).await?;
    let (_alive_sub, mut alive) = bus::watch(&session, &pattern::alive(&run)).await?;
    let (_collected_sub, mut collected) = bus::subscribe(&session, &keys::collected(&run)).await?;
    // Every agent keeps every report, so a coordinator that attaches later gets
    // those of agents that have died since.
    let (_report_sub, mut reports) = bus::subscribe(&session, &pattern::reports(&run)).await?;
    let commands = bus::fast_publisher(&session, keys::command(&run, args.id)).await?;
    let clock = tokio::time::Instant::now();
    let node_config = NodeConfig {
        linger: Duration::from_secs(args.linger),
        ..NodeConfig::default()
    };
    let (node, first) = AgentNode::new(cfg, node_config, clock.elapsed());
    let node = Arc::new(Mutex::new(node));
    // Serve the experiment (for a restarted world or coordinator) and our history.
    let experiment_bytes = encode(&experiment);
    let _config_q = bus::serve(&session, keys::config(&run), move || {
        vec![experiment_bytes.clone()]
    })
    .await?;
    let served = node.clone();
    let _history_q = bus::serve(&session, keys::history(&run, args.id), move || {
        served.lock().expect("not poisoned").history_chunks()
    })
    .await?;
    // The token last: when others see it, our subscribers are in place.
    let _token = session
        .liveliness()
        .declare_token(keys::alive(&run, Role::Agent, args.id as u32))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut started_token = None;
    let edge = Edge {
        session: &session,
        run: &run,
        commands: &commands,
    };
    for e in first {
        if let AgentEvent::Send(o) = e {
            edge.send(o).await?;
        }
    }
    tracing::info!(robot = args.id, run = %run, "agent ready");
    println!(
        "{}",
        json!({"event": "ready", "robot": args.id, "run": run})
    );
    let mut pause = bus::PauseGuard::new(args.zenoh.lease_ms);
    loop {
        let events = tokio::select! {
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
                node.lock().expect("not poisoned").on_timer(clock.elapsed())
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
                Some(b) => node.lock().expect("not poisoned").on_best(b, clock.elapsed()),
                None => Vec::new(),
            },
            Some(sample) = states.recv() => {
                if let Some(s) = inbox.take::<ParticleState>(&sample) {
                    node.lock().expect("not poisoned").on_state(s);
                }
                Vec::new()
            }
            Some((key, up)) = alive.recv() => {
                let mut n = node.lock().expect("not poisoned");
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
        for event in events {
            match event {
                AgentEvent::Send(o) => edge.send(o).await?,
                AgentEvent::DeclareStarted => {
                    started_token = Some(
                        session
                            .liveliness()
                            .declare_token(keys::started(&run, args.id))
                            .await
                            .map_err(|e| anyhow::anyhow!("{e}"))?,
                    );
                }
                AgentEvent::AgentLost(r) => tracing::warn!(robot = args.id, lost = r, "agent lost"),
                AgentEvent::WorldLost => {
                    tracing::warn!(robot = args.id, "world lost: pausing until it is back")
                }
                AgentEvent::WorldBack(s) => {
                    tracing::info!(robot = args.id, "world back after {s:.1} s")
                }
                AgentEvent::RunOver => tracing::info!(
                    robot = args.id,
                    "run over; waiting up to {} s for a coordinator to collect the results",
                    args.linger
                ),
                AgentEvent::Leave(Ok(why)) => {
                    let drops = inbox.drops();
                    tracing::info!(robot = args.id, dropped = drops.total(), kinds = ?drops.snapshot(), "agent done");
                    drop(started_token);
                    return Ok(match why {
                        Leaving::Collected => {
                            tracing::info!(
                                robot = args.id,
                                "the coordinator has our results; leaving"
                            );
                            "collected"
                        }
                        Leaving::LingerOver => {
                            tracing::warn!(
                                robot = args.id,
                                "no coordinator collected the results within {} s; leaving",
                                args.linger
                            );
                            "linger-over"
                        }
                    });
                }
                AgentEvent::Leave(Err(e)) => return Err(e.into()),
            }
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
                Outgoing::Alarm(text) => tracing::error!(run, "{text}"),
            }
        }
        Ok(())
    }
}
