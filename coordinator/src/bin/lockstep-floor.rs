//! `lockstep-floor`: the bare zenoh lockstep, to compare the real world against.
//!
//! `lockstep-floor hub --robots N` plays the world without physics: per tick it
//! publishes an observation to each of N robots and waits for each one's
//! command. `lockstep-floor echo --id K` plays an agent without a controller:
//! it answers every observation with a command for the same tick. Both use the
//! session, keys, publishers, codec and validation of the real binaries, so the
//! messages and their sizes are the same; only the simulation and the learning
//! are missing. The hub prints one JSON line: robots, ticks, seconds, ticks_per_s.
//! `coordinator bench-lockstep` runs it for several N next to the real system.

use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use protocol::keys::{self, pattern, Role as KeyRole};
use protocol::{encode, Command, Intent, Limits, Observation};

#[derive(Debug, Parser)]
#[command(name = "lockstep-floor", version)]
struct Cli {
    #[command(subcommand)]
    role: Role,
}

#[derive(Debug, clap::Subcommand)]
enum Role {
    /// The world's side: publishes observations, waits for every command.
    Hub {
        /// Robots (echo processes) to wait for.
        #[arg(long)]
        robots: u16,
        /// Ticks to measure.
        #[arg(long, default_value_t = 5000)]
        ticks: u64,
        /// Ticks before the measurement starts.
        #[arg(long, default_value_t = 200)]
        warmup: u64,
        /// Run name: the key prefix `swarm/<run>/`.
        #[arg(long, default_value = "floor")]
        run: String,
        #[command(flatten)]
        zenoh: bus::ZenohArgs,
    },
    /// An agent's side: answers every observation.
    Echo {
        /// Robot id.
        #[arg(long)]
        id: u16,
        /// Run name: the key prefix `swarm/<run>/`.
        #[arg(long, default_value = "floor")]
        run: String,
        #[command(flatten)]
        zenoh: bus::ZenohArgs,
    },
}

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> std::process::ExitCode {
    bus::init_tracing("warn");
    let result = match Cli::parse().role {
        Role::Hub {
            robots,
            ticks,
            warmup,
            run,
            zenoh,
        } => hub(robots, ticks, warmup, &run, &zenoh).await,
        Role::Echo { id, run, zenoh } => echo(id, &run, &zenoh).await,
    };
    bus::exit_code(result)
}

fn limits(robots: u16) -> Limits {
    Limits {
        robots,
        population: u32::MAX,
        dim: 0,
        iterations: u32::MAX - 1,
        max_wheel_speed: f64::MAX,
    }
}

async fn hub(
    robots: u16,
    ticks: u64,
    warmup: u64,
    run: &str,
    zargs: &bus::ZenohArgs,
) -> anyhow::Result<()> {
    anyhow::ensure!(robots >= 1, "--robots must be at least 1");
    let session = bus::open(zargs, &[bus::WORLD_ENDPOINT], &[]).await?;
    let _token = session
        .liveliness()
        .declare_token(keys::alive(run, KeyRole::World, 0))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (_c, mut commands) = bus::subscribe(&session, &pattern::commands(run)).await?;
    let (_a, mut alive) = bus::watch(&session, &pattern::alive_of(run, KeyRole::Agent)).await?;
    let mut publishers = Vec::new();
    for r in 0..robots {
        publishers.push(bus::fast_publisher(&session, keys::observation(run, r)).await?);
    }
    let inbox = bus::Inbox::new(run, limits(robots));
    let mut seen = vec![false; robots as usize];
    while !seen.iter().all(|s| *s) {
        let (key, up) = alive.recv().await.context("liveliness stream closed")?;
        if let Some((KeyRole::Agent, r)) = inbox.alive(&key) {
            seen[r as usize] = up;
        }
    }
    let mut started = Instant::now();
    for tick in 0..warmup + ticks {
        if tick == warmup {
            started = Instant::now();
        }
        for (r, p) in publishers.iter().enumerate() {
            let obs = Observation {
                tick,
                robot: r as u16,
                epoch: 1,
                slot: None,
                readings: [100.0; protocol::NUM_SENSORS],
                wheel_speeds: [0.0; 2],
                pausing: false,
                records: Vec::new(),
                joined: Vec::new(),
                hears: Vec::new(),
            };
            let _ = p.put(encode(&obs)).await;
        }
        let mut answered = vec![false; robots as usize];
        let mut left = robots as usize;
        while left > 0 {
            let sample = tokio::time::timeout(Duration::from_secs(5), commands.recv())
                .await
                .context("an echo stopped answering")?
                .context("command stream closed")?;
            if let Some(c) = inbox.take::<Command>(&sample) {
                if c.tick == tick && !answered[c.robot as usize] {
                    answered[c.robot as usize] = true;
                    left -= 1;
                }
            }
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "{}",
        serde_json::json!({
            "robots": robots,
            "ticks": ticks,
            "seconds": seconds,
            "ticks_per_s": ticks as f64 / seconds,
        })
    );
    Ok(())
}

async fn echo(id: u16, run: &str, zargs: &bus::ZenohArgs) -> anyhow::Result<()> {
    let session = bus::open(zargs, &["tcp/127.0.0.1:0"], &[bus::WORLD_ENDPOINT]).await?;
    let (_o, mut observations) = bus::subscribe(&session, &keys::observation(run, id)).await?;
    let (_a, mut alive) = bus::watch(&session, &pattern::alive_of(run, KeyRole::World)).await?;
    let publisher = bus::fast_publisher(&session, keys::command(run, id)).await?;
    let _token = session
        .liveliness()
        .declare_token(keys::alive(run, KeyRole::Agent, id as u32))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let inbox = bus::Inbox::new(run, limits(id + 1));
    let mut hub_seen = false;
    loop {
        tokio::select! {
            Some(sample) = observations.recv() => {
                if let Some(o) = inbox.take::<Observation>(&sample) {
                    let c = Command { tick: o.tick, robot: id, left: 0.01, right: 0.01, intent: Intent::Drive , records: 0,};
                    let _ = publisher.put(encode(&c)).await;
                }
            }
            Some((_, up)) = alive.recv() => {
                if up { hub_seen = true; } else if hub_seen { return Ok(()); }
            }
            else => return Ok(()),
        }
    }
}
