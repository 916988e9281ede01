//! The local driver: every agent's [`Swarm`] and the [`World`] in one process, run
//! on the synchronous schedule of ARCHITECTURE.md, with the swarm messages passed
//! between agents through an in-memory queue.
//!
//! The slots of one iteration are independent (each starts from a fresh placement
//! and fresh controllers), so they may run on several threads; results are applied
//! in slot order, so any thread count gives the same run, bit for bit.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::Instant;

use protocol::{ParticleId, SlotId};
use robot_agent::swarm::{block, slots_per_phase, IterationSummary};
use robot_agent::{Evaluation, Input, Job, Output, PsoParams, Swarm};
use sim_world::{Pose, Wheels, World};

use crate::run::config::RunConfig;
pub use crate::run::result::{Progress, RunResult, Silent, Trajectory};
use crate::run::rows::IterationRow;

/// Every agent's swarm, with the message passing between them.
pub struct LocalSwarms {
    swarms: Vec<Swarm>,
    /// Particles each agent needs the bests of from other agents.
    needs: Vec<BTreeSet<ParticleId>>,
    jobs: Vec<Vec<Job>>,
    summaries: BTreeMap<u32, Vec<IterationSummary>>,
    rows: Vec<IterationRow>,
}

impl LocalSwarms {
    /// The population of `params` split among `agents` in contiguous blocks.
    pub fn new(params: &PsoParams, seed: u64, agents: u32) -> LocalSwarms {
        let k = slots_per_phase(params.population, agents);
        let swarms: Vec<Swarm> = (0..agents)
            .map(|a| {
                Swarm::new(params.clone(), seed, block(params.population, agents, a), k)
                    .without_adoption()
            })
            .collect();
        let needs = swarms
            .iter()
            .map(|s| s.remote_neighbours().into_iter().collect())
            .collect();
        let mut local = LocalSwarms {
            jobs: vec![Vec::new(); swarms.len()],
            swarms,
            needs,
            summaries: BTreeMap::new(),
            rows: Vec::new(),
        };
        let started: Vec<(usize, Vec<Output>)> = local
            .swarms
            .iter_mut()
            .enumerate()
            .map(|(a, s)| (a, s.start()))
            .collect();
        let mut queue = VecDeque::new();
        for (a, out) in started {
            local.route(a, out, &mut queue);
        }
        local.drain(queue);
        local
    }

    /// Whether every swarm has done its last iteration.
    pub fn is_finished(&self) -> bool {
        self.swarms.iter().all(Swarm::is_finished)
    }

    /// The jobs of the current iteration, per agent, in slot order.
    pub fn jobs(&self) -> &[Vec<Job>] {
        &self.jobs
    }

    /// Slots in each iteration: k · (Nre + 1).
    pub fn slots_per_iteration(&self) -> u32 {
        let p = self.swarms[0].params();
        slots_per_phase(p.population, self.swarms.len() as u32) * (p.reevals + 1)
    }

    /// Feeds the fitness of every current job (same shape as [`Self::jobs`]) and
    /// passes the resulting messages until every agent waits for its next jobs.
    pub fn complete(&mut self, fitness: &[Vec<f64>]) {
        let jobs = std::mem::replace(&mut self.jobs, vec![Vec::new(); self.swarms.len()]);
        let mut queue = VecDeque::new();
        for (a, (jobs, values)) in jobs.iter().zip(fitness).enumerate() {
            for (job, f) in jobs.iter().zip(values) {
                queue.push_back((
                    a,
                    Input::EvaluationDone {
                        iteration: job.iteration,
                        slot: job.slot,
                        fitness: *f,
                    },
                ));
            }
        }
        self.drain(queue);
        assert!(
            self.is_finished() || self.jobs.iter().any(|j| !j.is_empty()),
            "every swarm waits and none has work: the message routing lost a best"
        );
    }

    fn drain(&mut self, mut queue: VecDeque<(usize, Input)>) {
        while let Some((a, input)) = queue.pop_front() {
            // The driver only sends what the swarm asked for; a refusal is a bug here.
            let out = self.swarms[a]
                .handle(input)
                .expect("the local driver feeds only pending jobs and current bests");
            self.route(a, out, &mut queue);
        }
    }

    fn route(&mut self, from: usize, out: Vec<Output>, queue: &mut VecDeque<(usize, Input)>) {
        for o in out {
            match o {
                Output::StartEvaluation(job) => self.jobs[from].push(job),
                Output::PublishBest(best) => {
                    for (b, needs) in self.needs.iter().enumerate() {
                        if b != from && needs.contains(&best.particle) {
                            queue.push_back((b, Input::PeerBest(best.clone())));
                        }
                    }
                }
                // Kept for adopters after a fault; nobody dies in one process.
                Output::PublishState(_) => {}
                Output::IterationDone(summary) => self.add_summary(summary),
                // Nobody dies or comes back in one process: no adoption, no
                // hand-back here (and the synchronous schedule has none).
                Output::Finished | Output::AdoptedStale { .. } | Output::HandBack(_) => {}
            }
        }
    }

    fn add_summary(&mut self, summary: IterationSummary) {
        let it = summary.iteration;
        let all = self.summaries.entry(it).or_default();
        all.push(summary);
        if all.len() < self.swarms.len() {
            return;
        }
        let all = self.summaries.remove(&it).expect("just filled");
        let fitness: Vec<f64> = all
            .iter()
            .flat_map(|s| s.particles.iter().map(|p| p.best_fitness))
            .collect();
        let evaluations = all.iter().map(|s| s.evaluations).sum();
        self.rows.push(IterationRow::of(it, evaluations, &fitness));
    }

    /// Per agent, its moves and the sum of their neighbourhoods' sizes.
    pub fn neighbourhoods(&self) -> Vec<(u64, u64)> {
        self.swarms.iter().map(Swarm::neighbourhoods).collect()
    }

    /// One row per finished iteration.
    pub fn rows(&self) -> &[IterationRow] {
        &self.rows
    }

    /// The swarm messages of the run so far: personal bests that reached an agent
    /// holding a particle that needed them (each iteration's best of a particle
    /// once per agent), counted by the swarms as every driver counts them.
    pub fn messages(&self) -> u64 {
        self.swarms.iter().map(Swarm::bests_used).sum()
    }

    /// The best personal best of the whole population: (particle, position, mean
    /// fitness, evaluations); ties go to the lowest particle id.
    pub fn best(&self) -> (ParticleId, Vec<f64>, f64, u32) {
        let mut best: Option<&robot_agent::swarm::Particle> = None;
        for p in self.swarms.iter().flat_map(|s| s.particles()) {
            if best.is_none_or(|b| p.best_fitness > b.best_fitness) {
                best = Some(p);
            }
        }
        let b = best.expect("the population has at least one particle");
        (
            b.id,
            b.best_position.clone(),
            b.best_fitness,
            b.best_evaluations,
        )
    }
}

/// Options of the local driver that do not change the result.
#[derive(Debug, Clone)]
pub struct LocalOptions {
    /// Threads that simulate slots at once (1 = in order on this thread).
    pub threads: usize,
    /// Record every tick's poses during the final test.
    pub record_final_trajectories: bool,
}

impl Default for LocalOptions {
    fn default() -> Self {
        LocalOptions {
            threads: 1,
            record_final_trajectories: false,
        }
    }
}

/// One slot to simulate: who runs which weights.
struct SlotWork {
    id: SlotId,
    /// Weights per robot; `None`: the robot stands still.
    jobs: Vec<Option<Vec<f64>>>,
}

/// Simulates one slot in `world`; returns each robot's fitness (`None` if idle).
fn run_slot(
    world: &mut World,
    config: &RunConfig,
    work: &SlotWork,
    ticks: u64,
    mut record: Option<&mut Vec<Vec<Pose>>>,
    mut commands: Option<&mut Vec<Wheels>>,
    progress: &dyn Progress,
) -> Vec<Option<f64>> {
    let max = config.world.robot.max_wheel_speed;
    let mut evals: Vec<Option<Evaluation>> = work
        .jobs
        .iter()
        .map(|w| w.as_ref().map(|w| Evaluation::new(w, max, config.fitness)))
        .collect();
    let mut wheels = vec![Wheels::default(); evals.len()];
    world.begin_slot(work.id);
    for _ in 0..ticks {
        if let Some(rec) = record.as_deref_mut() {
            rec.push(world.poses().to_vec());
        }
        let readings = world.readings();
        let measured = world.wheel_speeds();
        for (r, e) in evals.iter_mut().enumerate() {
            wheels[r] = match e {
                Some(e) => {
                    let m = measured[r];
                    let (left, right) = e.tick(&readings[r], [m.left, m.right]);
                    Wheels { left, right }
                }
                None => Wheels::default(),
            };
        }
        world.step(&wheels);
        progress.world(work.id, world);
        if let Some(c) = commands.as_deref_mut() {
            c.extend_from_slice(&wheels);
        }
    }
    evals
        .iter()
        .map(|e| e.as_ref().map(|e| e.fitness()))
        .collect()
}

/// What one simulated slot gave: each robot's fitness (`None` if idle) and, if
/// recorded, the poses of every tick and the wheel commands of every tick
/// (`ticks × robots`, robot by robot within a tick).
type SlotOutcome = (Vec<Option<f64>>, Vec<Vec<Pose>>, Vec<Wheels>);

/// The wheel commands of one simulated slot, every tick's robot by robot: what
/// `bench-study` replays with bare Rapier steps.
#[derive(Debug, Clone)]
pub struct SlotCommands {
    /// The slot.
    pub id: SlotId,
    /// `ticks × robots` commands.
    pub wheels: Vec<Wheels>,
}

/// Simulates `work` on `threads` threads, each with its own world; results in order.
fn run_slots(
    config: &RunConfig,
    work: &[SlotWork],
    ticks: u64,
    threads: usize,
    record: bool,
    commands: bool,
    progress: &dyn Progress,
) -> Vec<SlotOutcome> {
    crate::pool::map(
        work,
        threads,
        || World::new(config.world.clone(), config.seed).expect("the world config was validated"),
        |world, w| {
            let (mut poses, mut wheels) = (Vec::new(), Vec::new());
            let fitness = run_slot(
                world,
                config,
                w,
                ticks,
                record.then_some(&mut poses),
                commands.then_some(&mut wheels),
                progress,
            );
            progress.advance(1);
            (fitness, poses, wheels)
        },
    )
}

/// Runs one learning run and its final test. `config` must have been validated.
pub fn run_learning(
    config: &RunConfig,
    options: &LocalOptions,
    progress: &dyn Progress,
) -> RunResult {
    // The asynchronous schedule, and robots that leave and come back or may
    // join in either schedule, run the real nodes stepped in one thread.
    let scripted = !config.leave.is_empty()
        || !config.join.is_empty()
        || config.max_robots.is_some_and(|m| m > config.robots);
    if config.pso.schedule == robot_agent::Schedule::Asynchronous || scripted {
        return crate::run::stepped::run_stepped(
            config,
            options.record_final_trajectories,
            progress,
        );
    }
    learn(config, options, progress, None)
}

/// [`run_learning`], also keeping every slot's wheel commands, in slot order.
pub fn run_learning_with_commands(
    config: &RunConfig,
    options: &LocalOptions,
    progress: &dyn Progress,
) -> (RunResult, Vec<SlotCommands>) {
    let mut commands = Vec::new();
    let result = learn(config, options, progress, Some(&mut commands));
    (result, commands)
}

fn learn(
    config: &RunConfig,
    options: &LocalOptions,
    progress: &dyn Progress,
    mut commands: Option<&mut Vec<SlotCommands>>,
) -> RunResult {
    let started = Instant::now();
    let robots = config.robots;
    let mut swarms = LocalSwarms::new(&config.pso, config.seed, robots as u32);
    let slots = swarms.slots_per_iteration();
    let total = slots as u64 * config.pso.iterations as u64 + config.final_evaluations as u64;
    progress.start(total, "slots");
    let mut world_ticks: u64 = 0;
    let mut clock = SyncClock::new(robots);
    while !swarms.is_finished() {
        let jobs = swarms.jobs();
        let iteration = jobs
            .iter()
            .flatten()
            .map(|j| j.iteration)
            .next()
            .unwrap_or(0);
        let mut by_slot: BTreeMap<u32, Vec<Option<Vec<f64>>>> =
            (0..slots).map(|s| (s, vec![None; robots])).collect();
        for (robot, agent_jobs) in jobs.iter().enumerate() {
            for job in agent_jobs {
                by_slot
                    .get_mut(&job.slot)
                    .expect("slots are within the iteration")[robot] = Some(job.weights.clone());
            }
        }
        let work: Vec<SlotWork> = by_slot
            .into_iter()
            .map(|(slot, jobs)| SlotWork {
                id: SlotId { iteration, slot },
                jobs,
            })
            .collect();
        let ticks = config.eval_ticks();
        for w in &work {
            world_ticks += clock.slot(config, w, true);
        }
        let keep = commands.is_some();
        let results = run_slots(config, &work, ticks, options.threads, false, keep, progress);
        world_ticks += ticks * work.len() as u64;
        if let Some(c) = commands.as_deref_mut() {
            c.extend(work.iter().zip(&results).map(|(w, r)| SlotCommands {
                id: w.id,
                wheels: r.2.clone(),
            }));
        }
        let fitness: Vec<Vec<f64>> = jobs
            .iter()
            .enumerate()
            .map(|(robot, agent_jobs)| {
                agent_jobs
                    .iter()
                    .map(|j| results[j.slot as usize].0[robot].expect("the job ran in its slot"))
                    .collect()
            })
            .collect();
        let before = swarms.rows().len();
        swarms.complete(&fitness);
        for row in &swarms.rows()[before..] {
            progress.iteration(row);
        }
    }
    let (best_particle, best_weights, best_fitness, best_evaluations) = swarms.best();

    // Final test (SPEC §5): every robot runs the best controller at once.
    let work: Vec<SlotWork> = (0..config.final_evaluations)
        .map(|e| SlotWork {
            id: SlotId::final_test(config.pso.iterations, e),
            jobs: vec![Some(best_weights.clone()); robots],
        })
        .collect();
    let ticks = config.final_ticks();
    for w in &work {
        world_ticks += clock.slot(config, w, false);
    }
    let record = options.record_final_trajectories;
    let keep = commands.is_some();
    let results = run_slots(
        config,
        &work,
        ticks,
        options.threads,
        record,
        keep,
        progress,
    );
    world_ticks += ticks * work.len() as u64;
    let mut final_fitness = Vec::new();
    let mut trajectories = Vec::new();
    for (w, (fitness, poses, wheels)) in work.iter().zip(results) {
        if let Some(c) = commands.as_deref_mut() {
            c.push(SlotCommands { id: w.id, wheels });
        }
        final_fitness.extend(fitness.into_iter().flatten());
        if record {
            trajectories.push(Trajectory {
                evaluation: w.id.slot,
                poses,
            });
        }
    }
    progress.finish();
    RunResult {
        config: config.clone(),
        best_particle,
        best_weights,
        best_fitness,
        best_evaluations,
        final_fitness,
        iterations: swarms.rows().to_vec(),
        evaluations: swarms.rows().last().map_or(0, |r| r.evaluations),
        simulated_seconds: world_ticks as f64 * config.world.control_period,
        wall_seconds: started.elapsed().as_secs_f64(),
        messages: swarms.messages(),
        trajectories,
        schedule: {
            let mut stats = clock.stats();
            for (r, (moves, sum)) in swarms.neighbourhoods().into_iter().enumerate() {
                if let Some(s) = stats.get_mut(&(r as protocol::RobotId)) {
                    (s.moves, s.neighbourhood_sum) = (moves, sum);
                }
            }
            stats
        },
        membership: Vec::new(),
    }
}

/// The ticks of the synchronous schedule as the world's lockstep runs them, so
/// that this driver tells the same schedule as the distributed one: each slot
/// a tick to place it, the pauses of the robots that evaluate in it (it starts
/// once the longest is over), then the evaluation's ticks.
struct SyncClock {
    ticks: u64,
    stats: Vec<protocol::ScheduleStats>,
    driving: Vec<u64>,
}

impl SyncClock {
    fn new(robots: usize) -> SyncClock {
        SyncClock {
            ticks: 0,
            stats: vec![protocol::ScheduleStats::default(); robots],
            driving: vec![0; robots],
        }
    }

    /// Counts slot `w` (of learning, or of the final test); returns the pause
    /// ticks by which it started late.
    fn slot(&mut self, config: &RunConfig, w: &SlotWork, learning: bool) -> u64 {
        let pauses: Vec<u64> = w
            .jobs
            .iter()
            .enumerate()
            .map(|(r, job)| match job {
                Some(_) => sim_world::world::pause_ticks(&config.world, config.seed, r, w.id),
                None => 0,
            })
            .collect();
        let delay = pauses.iter().copied().max().unwrap_or(0);
        let eval = if learning {
            config.eval_ticks()
        } else {
            config.final_ticks()
        };
        self.ticks += 1 + delay + eval;
        if learning {
            for (r, job) in w.jobs.iter().enumerate() {
                if job.is_some() {
                    self.stats[r].pause_ticks += pauses[r];
                    self.driving[r] += eval;
                    self.stats[r].learning_ticks = self.ticks;
                }
            }
        }
        delay
    }

    /// Every robot's schedule, by robot.
    fn stats(mut self) -> BTreeMap<protocol::RobotId, protocol::ScheduleStats> {
        for (s, driving) in self.stats.iter_mut().zip(&self.driving) {
            s.idle_ticks = s.learning_ticks - driving - s.pause_ticks;
        }
        self.stats
            .into_iter()
            .enumerate()
            .map(|(r, s)| (r as protocol::RobotId, s))
            .collect()
    }
}
