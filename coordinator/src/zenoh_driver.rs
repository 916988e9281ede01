//! The zenoh transport of `coordinator run`: hands out the experiment through a
//! queryable, waits for the world and the agents, follows their reports and
//! liveliness, and builds the same result as the local driver from the agents'
//! final reports. It never moves a particle.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use protocol::{encode, keys, FinalReport, IterationReport, Limits, RobotId};
use robot_agent::swarm::block;

use crate::experiment::RunConfig;
use crate::local::{Progress, RunResult};
use crate::lockstep_driver::rows_from_reports;
use crate::output::Fault;

/// What the distributed run gave, beyond the result.
pub struct ZenohOutcome {
    /// The result, shaped as the local driver's.
    pub result: RunResult,
    /// Deaths seen, with who adopted what.
    pub faults: Vec<Fault>,
    /// Invalid messages dropped, by the coordinator and (in total) by the agents.
    pub dropped: u64,
}

/// Runs `config` (validated) over zenoh as run `run`.
pub async fn run_zenoh(
    config: &RunConfig,
    run: &str,
    zargs: &bus::ZenohArgs,
    patience: Duration,
    progress: &dyn Progress,
) -> anyhow::Result<ZenohOutcome> {
    let started = Instant::now();
    let session = bus::open(zargs, &["tcp/127.0.0.1:0"], &[bus::WORLD_ENDPOINT]).await?;
    let experiment = encode(&config.experiment());
    let config_key = keys::config(run);
    let reply_key = config_key.clone();
    let _queryable = session
        .declare_queryable(&config_key)
        .callback(move |query| {
            use bus::zenoh::Wait;
            let _ = query.reply(reply_key.clone(), experiment.clone()).wait();
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("declaring the experiment queryable")?;
    let _token = session
        .liveliness()
        .declare_token(keys::alive(run, "coordinator", 0))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (_r, mut reports) = bus::subscribe(&session, &format!("swarm/{run}/report/*")).await?;
    let (_f, mut finals_rx) = bus::subscribe(&session, &format!("swarm/{run}/final/*")).await?;
    let (_a, mut alive) = bus::watch(&session, &format!("swarm/{run}/alive/**")).await?;
    let robots = config.robots;
    let limits = Limits {
        robots: robots as u16,
        population: config.pso.population,
        dim: config.pso.dim,
        iterations: config.pso.iterations,
    };
    let drops = bus::Drops::default();
    let mut agents = vec![false; robots];
    let mut ever = vec![false; robots];
    let mut world = false;
    let deadline = Instant::now() + patience;
    let mut tick = tokio::time::interval(Duration::from_millis(500));
    // Wait for the world and every agent.
    while !(world && agents.iter().all(|a| *a)) {
        tokio::select! {
            Some((key, up)) = alive.recv() => {
                if key.contains("/alive/world/") { world = up; }
                if key.contains("/alive/agent/") {
                    if let Some(r) = bus::last_id(&key).filter(|r| (*r as usize) < robots) {
                        agents[r as usize] = up;
                        ever[r as usize] |= up;
                    }
                }
            }
            _ = tick.tick() => {
                if Instant::now() > deadline {
                    let missing: Vec<usize> = (0..robots).filter(|r| !agents[*r]).collect();
                    bail!(
                        "after {} s: world {}, agents missing {:?}; start `sim-world --run {run}` and \
                         `robot-agent --run {run} --id K` for each robot (launch/spawn.sh does it)",
                        patience.as_secs(), if world { "up" } else { "missing" }, missing
                    );
                }
            }
        }
    }
    let slots =
        config.pso.population.div_ceil(robots as u32) as u64 * (config.pso.reevals as u64 + 1);
    progress.start(
        slots * config.pso.iterations as u64 + config.final_evaluations as u64,
        "slots",
    );
    let mut all_reports: Vec<IterationReport> = Vec::new();
    let mut finals: BTreeMap<RobotId, FinalReport> = BTreeMap::new();
    let mut faults = Vec::new();
    let mut rows_seen = 0;
    let mut last_iteration = vec![0u32; robots];
    loop {
        let live: Vec<usize> = (0..robots).filter(|r| agents[*r]).collect();
        if !finals.is_empty() && live.iter().all(|r| finals.contains_key(&(*r as RobotId))) {
            break;
        }
        if live.is_empty() {
            bail!("every agent is gone before the end of the run");
        }
        tokio::select! {
            Some((key, bytes)) = reports.recv() => {
                if let Some(r) = bus::receive::<IterationReport>(&bytes, &key, &limits, &drops) {
                    last_iteration[r.robot as usize] = last_iteration[r.robot as usize].max(r.iteration);
                    all_reports.push(r);
                    let rows = rows_from_reports(&all_reports, config.pso.population);
                    for row in rows.iter().skip(rows_seen) {
                        progress.advance(slots);
                        progress.iteration(row);
                    }
                    rows_seen = rows.len();
                }
            }
            Some((key, bytes)) = finals_rx.recv() => {
                if let Some(f) = bus::receive::<FinalReport>(&bytes, &key, &limits, &drops) {
                    finals.insert(f.robot, f);
                }
            }
            Some((key, up)) = alive.recv() => {
                if key.contains("/alive/agent/") {
                    if let Some(r) = bus::last_id(&key).filter(|r| (*r as usize) < robots) {
                        let r = r as usize;
                        if !up && agents[r] && !finals.contains_key(&(r as RobotId)) {
                            tracing::warn!(robot = r, "agent lost");
                            faults.push(Fault {
                                who: format!("agent/{r}"),
                                what: "died".into(),
                                iteration: last_iteration[r] + 1,
                                at_s: started.elapsed().as_secs_f64(),
                            });
                        }
                        agents[r] = up;
                    }
                }
                if key.contains("/alive/world/") && !up {
                    tracing::warn!("world lost: the agents pause until it is back");
                    faults.push(Fault { who: "world/0".into(), what: "lost".into(), iteration: 0, at_s: started.elapsed().as_secs_f64() });
                }
            }
        }
    }
    progress.finish();
    // Who adopted what: where each dead agent's first block ended up.
    for f in faults.iter_mut().filter(|f| f.who.starts_with("agent/")) {
        let r: u32 = f.who[6..].parse().expect("we wrote it");
        let own = block(config.pso.population, robots as u32, r);
        let mut by: BTreeMap<RobotId, Vec<u32>> = BTreeMap::new();
        for (holder, fin) in &finals {
            let taken: Vec<u32> = fin
                .particles
                .iter()
                .copied()
                .filter(|p| own.contains(p))
                .collect();
            if !taken.is_empty() {
                by.insert(*holder, taken);
            }
        }
        let text: Vec<String> = by
            .iter()
            .map(|(h, ps)| format!("particles {ps:?} adopted by agent {h}"))
            .collect();
        f.what = format!(
            "died; {}",
            if text.is_empty() {
                "held no particle".into()
            } else {
                text.join(", ")
            }
        );
    }
    let first = finals.values().next().expect("at least one final report");
    let mut final_fitness = Vec::new();
    for e in 0..config.final_evaluations as usize {
        for f in finals.values() {
            if let Some(v) = f.final_fitness.get(e) {
                final_fitness.push(*v);
            }
        }
    }
    let iterations = rows_from_reports(&all_reports, config.pso.population);
    let dropped = drops.total() + finals.values().map(|f| f.dropped).sum::<u64>();
    let result = RunResult {
        config: config.clone(),
        best_particle: first.best_particle,
        best_weights: first.best_weights.clone(),
        best_fitness: first.best_fitness,
        best_evaluations: first.best_evaluations,
        final_fitness,
        evaluations: iterations.last().map_or(0, |r| r.evaluations),
        iterations,
        // The arena time of the schedule (SPEC §7), not counted tick by tick here.
        simulated_seconds: config.wall_clock_evaluation_time_s()
            + config.final_evaluations as f64 * config.final_span_s,
        wall_seconds: started.elapsed().as_secs_f64(),
        messages: all_reports.len() as u64,
        trajectories: Vec::new(),
    };
    Ok(ZenohOutcome {
        result,
        faults,
        dropped,
    })
}
