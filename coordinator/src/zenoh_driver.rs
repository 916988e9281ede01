//! The zenoh transport of `coordinator run` and `coordinator attach`: hands out
//! the experiment through a queryable, waits for the world and the agents,
//! follows their reports and liveliness, and builds the same result as the local
//! driver from the agents' final reports. It never moves a particle, so learning
//! goes on without it; `attach` picks a run up from the agents' histories.

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use protocol::{encode, keys, Collected, FinalReport, History, IterationReport, Limits, RobotId};
use robot_agent::swarm::block;
use tokio::sync::mpsc::UnboundedReceiver;

use crate::experiment::RunConfig;
use crate::local::{Progress, RunResult};
use crate::lockstep_driver::rows_from_reports;
use crate::output::Fault;

/// What the distributed run gave, beyond the result.
pub struct ZenohOutcome {
    /// The result, shaped as the local driver's.
    pub result: RunResult,
    /// Faults seen: deaths with who adopted what, world losses, re-attachment.
    pub faults: Vec<Fault>,
    /// Invalid messages dropped, by the coordinator and (in total) by the agents.
    pub dropped: u64,
    /// The particles each agent held at the end.
    pub holders: BTreeMap<RobotId, Vec<u32>>,
}

/// Writes a finished run's results. It is called before the agents are told
/// their results are collected (after which they leave), so a coordinator that
/// dies before it has written anything leaves the agents waiting for `attach`.
pub type Save<'a> = &'a dyn Fn(&RunConfig, &ZenohOutcome) -> anyhow::Result<()>;

/// Runs `config` (validated) over zenoh as run `run`; `save` writes the results.
pub async fn run_zenoh(
    config: &RunConfig,
    run: &str,
    zargs: &bus::ZenohArgs,
    patience: Duration,
    progress: &dyn Progress,
    save: Save<'_>,
) -> anyhow::Result<ZenohOutcome> {
    let session = bus::open(zargs, &["tcp/127.0.0.1:0"], &[bus::WORLD_ENDPOINT]).await?;
    let mut bus = Channels::open(&session, run).await?;
    let experiment = encode(&config.experiment());
    let _queryable = bus::serve(
        &session,
        keys::config(run),
        move || vec![experiment.clone()],
    )
    .await?;
    let _token = coordinator_token(&session, run).await?;
    let mut f = Follower::new(config, run);
    let deadline = Instant::now() + patience;
    let mut tick = tokio::time::interval(Duration::from_millis(500));
    // Wait for the world and every agent.
    while !(f.world && f.agents.iter().all(|a| *a)) {
        tokio::select! {
            Some((key, up)) = bus.alive.recv() => f.on_alive(&key, up),
            _ = tick.tick() => {
                if Instant::now() > deadline {
                    let missing: Vec<usize> = (0..f.robots).filter(|r| !f.agents[*r]).collect();
                    bail!(
                        "after {} s: world {}, agents missing {:?}; start `sim-world --run {run}` and \
                         `robot-agent --run {run} --id K` for each robot (launch/spawn.sh does it)",
                        patience.as_secs(), if f.world { "up" } else { "missing" }, missing
                    );
                }
            }
        }
    }
    f.follow(&mut bus, progress).await?;
    let outcome = f.outcome(config)?;
    save(config, &outcome)?;
    f.release(&session, &mut bus).await;
    Ok(outcome)
}

/// Re-attaches to run `run`, whose coordinator died: takes the experiment and
/// every report so far from the agents, follows the run to its end and builds
/// the result as [`run_zenoh`] would have; `save` writes it. Returns the run's
/// configuration too.
pub async fn attach_zenoh(
    run: &str,
    zargs: &bus::ZenohArgs,
    patience: Duration,
    progress: &dyn Progress,
    save: Save<'_>,
) -> anyhow::Result<(RunConfig, ZenohOutcome)> {
    let session = bus::open(zargs, &["tcp/127.0.0.1:0"], &[bus::WORLD_ENDPOINT]).await?;
    let mut bus = Channels::open(&session, run).await?;
    let experiment = bus::fetch_experiment(&session, run, patience)
        .await
        .map_err(|_| {
            anyhow::anyhow!(
                "no agent of run `{run}` answered within {} s: is the run still going (finished agents \
                 wait `--linger` s for a coordinator), and does --connect reach its world?",
                patience.as_secs()
            )
        })?;
    let mut config = RunConfig::from_toml_str(&experiment.toml, &format!("run {run} on the bus"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    config.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let bytes = encode(&experiment);
    let _queryable = bus::serve(&session, keys::config(run), move || vec![bytes.clone()]).await?;
    let _token = coordinator_token(&session, run).await?;
    let mut f = Follower::new(&config, run);
    // Let the mesh form (peers do not relay: we hear an agent only over a direct
    // link), so that every live agent's token and history reach us.
    let settle = Duration::from_millis(1500);
    while let Ok(Some((key, up))) = tokio::time::timeout(settle, bus.alive.recv()).await {
        f.on_alive(&key, up);
    }
    let mut histories = 0;
    // Every agent saw the same world outages: take the longest list.
    let mut outages: Vec<protocol::Outage> = Vec::new();
    for (key, bytes) in bus::query_all(
        &session,
        &format!("swarm/{run}/history/*"),
        Duration::from_secs(2),
    )
    .await?
    {
        if let Some(h) = bus::receive::<History>(&bytes, &key, &f.limits, &f.drops) {
            histories += 1;
            if h.outages.len() > outages.len() {
                outages = h.outages;
            }
            for r in h.reports {
                f.add_report(r);
            }
            if let Some(fin) = h.final_report {
                f.finals.insert(fin.robot, fin);
            }
        }
    }
    let live = f.agents.iter().filter(|a| **a).count();
    if live == 0 && f.finals.is_empty() {
        bail!("no agent of run `{run}` answered: is it still running, and is --connect right?");
    }
    tracing::info!(live, histories, reports = f.reports.len(), "attached");
    for o in outages {
        f.faults.push(Fault {
            who: "world/0".into(),
            what: format!("lost; back after {:.1} s", o.seconds),
            iteration: o.iteration,
            at_s: 0.0,
        });
    }
    f.faults.push(Fault {
        who: "coordinator/0".into(),
        what: "re-attached after the coordinator was lost".into(),
        iteration: f.iteration_under_way(),
        at_s: 0.0,
    });
    for r in 0..f.robots {
        if !f.agents[r] && !f.finals.contains_key(&(r as RobotId)) {
            // Its last report, heard by the others, says when.
            let last = f.reports.iter().filter(|x| x.robot as usize == r);
            f.faults.push(Fault {
                who: format!("agent/{r}"),
                what: "died before the coordinator re-attached".into(),
                iteration: last.map(|x| x.iteration).max().unwrap_or(0) + 1,
                at_s: 0.0,
            });
            f.dead[r] = true;
        }
    }
    f.follow(&mut bus, progress).await?;
    let outcome = f.outcome(&config)?;
    save(&config, &outcome)?;
    f.release(&session, &mut bus).await;
    Ok((config, outcome))
}

async fn coordinator_token(
    session: &bus::zenoh::Session,
    run: &str,
) -> anyhow::Result<bus::zenoh::liveliness::LivelinessToken> {
    session
        .liveliness()
        .declare_token(keys::alive(run, "coordinator", 0))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
}

/// The subscriptions the coordinator follows a run by.
struct Channels {
    _subscribers: Vec<bus::zenoh::pubsub::Subscriber<()>>,
    reports: UnboundedReceiver<bus::Received>,
    finals: UnboundedReceiver<bus::Received>,
    alive: UnboundedReceiver<bus::Alive>,
}

impl Channels {
    async fn open(session: &bus::zenoh::Session, run: &str) -> anyhow::Result<Channels> {
        let (r, reports) = bus::subscribe(session, &format!("swarm/{run}/report/*")).await?;
        let (f, finals) = bus::subscribe(session, &format!("swarm/{run}/final/*")).await?;
        let (a, alive) = bus::watch(session, &format!("swarm/{run}/alive/**")).await?;
        Ok(Channels {
            _subscribers: vec![r, f, a],
            reports,
            finals,
            alive,
        })
    }
}

/// The coordinator's bookkeeping of one run.
struct Follower {
    run: String,
    robots: usize,
    population: u32,
    limits: Limits,
    drops: bus::Drops,
    started: Instant,
    slots_per_iteration: u64,
    agents: Vec<bool>,
    world: bool,
    world_lost: Option<(usize, Instant)>,
    final_evaluations: u64,
    reports: Vec<IterationReport>,
    seen: BTreeSet<Vec<u8>>,
    finals: BTreeMap<RobotId, FinalReport>,
    faults: Vec<Fault>,
    rows_seen: usize,
    /// Agents declared dead: they are not waited for again, even if they reappear.
    dead: Vec<bool>,
}

impl Follower {
    fn new(config: &RunConfig, run: &str) -> Follower {
        let robots = config.robots;
        Follower {
            run: run.to_string(),
            robots,
            population: config.pso.population,
            limits: Limits {
                robots: robots as u16,
                population: config.pso.population,
                dim: config.pso.dim,
                iterations: config.pso.iterations,
                max_wheel_speed: config.world.robot.max_wheel_speed,
            },
            drops: bus::Drops::default(),
            started: Instant::now(),
            slots_per_iteration: config.pso.population.div_ceil(robots as u32) as u64
                * (config.pso.reevals as u64 + 1),
            agents: vec![false; robots],
            world: false,
            world_lost: None,
            final_evaluations: config.final_evaluations as u64,
            reports: Vec::new(),
            seen: BTreeSet::new(),
            finals: BTreeMap::new(),
            faults: Vec::new(),
            rows_seen: 0,
            dead: vec![false; robots],
        }
    }

    /// Takes a report, once (a history and the live stream may both bring it).
    fn add_report(&mut self, r: IterationReport) {
        if self.seen.insert(encode(&r)) {
            self.reports.push(r);
        }
    }

    /// The first iteration not yet reported by everybody.
    fn iteration_under_way(&self) -> u32 {
        rows_from_reports(&self.reports, self.population)
            .last()
            .map_or(1, |r| r.iteration + 1)
    }

    fn on_alive(&mut self, key: &str, up: bool) {
        if key.contains("/alive/world/") {
            if up && !self.world {
                if let Some((i, since)) = self.world_lost.take() {
                    tracing::info!("world back");
                    self.faults[i].what =
                        format!("lost; back after {:.1} s", since.elapsed().as_secs_f64());
                }
            } else if !up && self.world && !self.is_over() {
                tracing::warn!("world lost: the agents pause until it is back");
                self.faults.push(Fault {
                    who: "world/0".into(),
                    what: "lost; not back".into(),
                    iteration: self.iteration_under_way(),
                    at_s: self.started.elapsed().as_secs_f64(),
                });
                self.world_lost = Some((self.faults.len() - 1, Instant::now()));
            }
            self.world = up;
        }
        if key.contains("/alive/agent/") {
            if let Some(r) = bus::last_id(key).filter(|r| (*r as usize) < self.robots) {
                let r = r as usize;
                if !up && self.agents[r] && !self.finals.contains_key(&(r as RobotId)) {
                    tracing::warn!(robot = r, "agent lost");
                    self.faults.push(Fault {
                        who: format!("agent/{r}"),
                        what: "died".into(),
                        iteration: self.iteration_under_way(),
                        at_s: self.started.elapsed().as_secs_f64(),
                    });
                    self.dead[r] = true;
                }
                if up && self.dead[r] {
                    tracing::warn!(
                        robot = r,
                        "a dead agent reappeared: its particles are adopted; ignored"
                    );
                    return;
                }
                self.agents[r] = up;
            }
        }
    }

    /// Every live agent has sent its final report.
    fn is_over(&self) -> bool {
        !self.finals.is_empty()
            && (0..self.robots)
                .filter(|r| self.agents[*r])
                .all(|r| self.finals.contains_key(&(r as RobotId)))
    }

    /// Shows the iterations completed since the last call.
    fn catch_up(&mut self, progress: &dyn Progress) {
        let rows = rows_from_reports(&self.reports, self.population);
        for row in rows.iter().skip(self.rows_seen) {
            progress.advance(self.slots_per_iteration);
            progress.iteration(row);
        }
        self.rows_seen = rows.len();
    }

    /// Follows reports and liveliness until every live agent has reported its end.
    async fn follow(&mut self, bus: &mut Channels, progress: &dyn Progress) -> anyhow::Result<()> {
        progress.start(
            self.slots_per_iteration * self.limits.iterations as u64 + self.final_evaluations,
            "slots",
        );
        self.catch_up(progress);
        while !self.is_over() {
            if self.agents.iter().all(|a| !*a) {
                bail!("every agent is gone before the end of the run");
            }
            tokio::select! {
                Some((key, bytes)) = bus.reports.recv() => {
                    if let Some(r) = bus::receive::<IterationReport>(&bytes, &key, &self.limits, &self.drops) {
                        self.add_report(r);
                        self.catch_up(progress);
                    }
                }
                Some((key, bytes)) = bus.finals.recv() => {
                    if let Some(f) = bus::receive::<FinalReport>(&bytes, &key, &self.limits, &self.drops) {
                        self.finals.insert(f.robot, f);
                    }
                }
                Some((key, up)) = bus.alive.recv() => self.on_alive(&key, up),
            }
        }
        progress.finish();
        Ok(())
    }

    /// Tells the agents their results are collected, again every 300 ms until
    /// they have left (at most 5 s: a finished agent leaves on its own later).
    async fn release(&mut self, session: &bus::zenoh::Session, bus: &mut Channels) {
        let done = encode(&Collected {
            robots: self.finals.keys().copied().collect(),
        });
        let key = keys::collected(&self.run);
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut again = tokio::time::interval(Duration::from_millis(300));
        while self.agents.iter().any(|a| *a) && Instant::now() < deadline {
            tokio::select! {
                _ = again.tick() => { let _ = bus::put(session, key.clone(), done.clone()).await; }
                Some((k, up)) = bus.alive.recv() => self.on_alive(&k, up),
            }
        }
    }

    fn outcome(&mut self, config: &RunConfig) -> anyhow::Result<ZenohOutcome> {
        let mut faults = std::mem::take(&mut self.faults);
        // Who adopted what: where each dead agent's first block ended up.
        for f in faults.iter_mut().filter(|f| f.who.starts_with("agent/")) {
            let r: u32 = f.who[6..].parse().expect("we wrote it");
            let own = block(config.pso.population, self.robots as u32, r);
            let text: Vec<String> = self
                .finals
                .iter()
                .filter_map(|(holder, fin)| {
                    let taken: Vec<u32> = fin
                        .particles
                        .iter()
                        .copied()
                        .filter(|p| own.contains(p))
                        .collect();
                    (!taken.is_empty())
                        .then(|| format!("particles {taken:?} adopted by agent {holder}"))
                })
                .collect();
            f.what = format!(
                "{}; {}",
                f.what,
                if text.is_empty() {
                    "held no particle".into()
                } else {
                    text.join(", ")
                }
            );
        }
        let first = self
            .finals
            .values()
            .next()
            .context("no final report: the run did not end")?;
        let mut final_fitness = Vec::new();
        for e in 0..config.final_evaluations as usize {
            for f in self.finals.values() {
                if let Some(v) = f.final_fitness.get(e) {
                    final_fitness.push(*v);
                }
            }
        }
        let iterations = rows_from_reports(&self.reports, config.pso.population);
        let dropped = self.drops.total() + self.finals.values().map(|f| f.dropped).sum::<u64>();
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
            wall_seconds: self.started.elapsed().as_secs_f64(),
            messages: self.reports.len() as u64,
            trajectories: Vec::new(),
        };
        let holders = self
            .finals
            .iter()
            .map(|(r, f)| (*r, f.particles.clone()))
            .collect();
        Ok(ZenohOutcome {
            result,
            faults,
            dropped,
            holders,
        })
    }
}
