//! The distributed protocol in one process: the world's [`Lockstep`] and one
//! [`LockstepAgent`] per robot exchange the very messages of the zenoh transport,
//! each encoded and decoded with the protocol codec, in a fixed order.
//!
//! It is the reference that the multi-process run must match, and a test bed for
//! faults: agents can be killed at chosen ticks, and the run must still finish
//! with every particle held by a live agent.

use std::collections::{BTreeMap, VecDeque};

use anyhow::bail;
use protocol::{decode, encode, FinalReport, IterationReport, RobotId};
use robot_agent::config::AgentConfig;
use robot_agent::learner::Outgoing;
use robot_agent::lockstep::LockstepAgent;
use sim_world::lockstep::{world_from_experiment, Lockstep};
use sim_world::World;

use crate::run::config::RunConfig;
use crate::run::rows::{rows_from_reports, IterationRow};

/// An agent to kill: at the start of world tick `tick`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kill {
    /// Its robot.
    pub robot: RobotId,
    /// The world tick.
    pub tick: u64,
}

/// What a lockstep run produced.
#[derive(Debug, Clone)]
pub struct LockstepResult {
    /// The final reports of the agents alive at the end, by robot.
    pub finals: BTreeMap<RobotId, FinalReport>,
    /// One row per iteration, from the agents' reports.
    pub iterations: Vec<IterationRow>,
    /// World ticks, physics steps and slots.
    pub ticks: u64,
    /// Physics steps.
    pub steps: u64,
    /// Slots started.
    pub slots: u64,
    /// What the agents raised as alarms (refused adoptions), in order.
    pub alarms: Vec<String>,
}

fn roundtrip<T: serde::Serialize + serde::de::DeserializeOwned>(m: &T) -> T {
    decode(&encode(m)).expect("what we encode decodes")
}

/// Runs `config` (validated) through the lockstep protocol in one process.
pub fn run_lockstep(config: &RunConfig, kills: &[Kill]) -> anyhow::Result<LockstepResult> {
    let experiment = roundtrip(&config.experiment(&config.name));
    let (world_config, seed) =
        world_from_experiment(&experiment).map_err(|e| anyhow::anyhow!(e))?;
    let n = world_config.robots;
    let mut lockstep = Lockstep::new(World::new(world_config, seed)?, 1);
    let mut agents: Vec<Option<LockstepAgent>> = Vec::with_capacity(n);
    let mut mail = Mail::default();
    for r in 0..n as RobotId {
        let cfg = AgentConfig::from_experiment(r, &experiment).map_err(|e| anyhow::anyhow!(e))?;
        let (core, out) = LockstepAgent::new(cfg);
        agents.push(Some(core));
        mail.queue.extend(out.into_iter().map(|o| (r, o)));
        lockstep.set_live(r as usize, true);
    }
    // A run needs at most every slot of every iteration plus waits; this bound only
    // turns a protocol bug into an error instead of a hang.
    let limit = 50
        * (config.pso.evaluations() + config.final_evaluations as u64 + 10)
        * (config.eval_ticks().max(config.final_ticks()) + 2);
    loop {
        deliver(&mut agents, &mut lockstep, &mut mail);
        let tick = lockstep.tick();
        for k in kills.iter().filter(|k| k.tick == tick) {
            if agents.get(k.robot as usize).is_some_and(Option::is_some) {
                agents[k.robot as usize] = None;
                lockstep.set_live(k.robot as usize, false);
                for (r, a) in others(&mut agents, k.robot) {
                    let out = a.learner_mut().on_agent_lost(k.robot);
                    mail.queue.extend(out.into_iter().map(|o| (r, o)));
                }
                deliver(&mut agents, &mut lockstep, &mut mail);
            }
        }
        if agents.iter().flatten().all(|a| a.learner().is_done()) {
            break;
        }
        if agents.iter().all(Option::is_none) {
            bail!("every agent is dead");
        }
        for obs in lockstep.observations() {
            let obs = roundtrip(&obs);
            if let Some(a) = agents[obs.robot as usize].as_mut() {
                let out = a.on_observation(&obs);
                mail.queue.extend(out.into_iter().map(|o| (obs.robot, o)));
            }
        }
        deliver(&mut agents, &mut lockstep, &mut mail);
        if !lockstep.ready() {
            bail!(
                "tick {tick}: robots {:?} did not answer",
                lockstep.missing()
            );
        }
        lockstep.advance();
        if lockstep.tick() > limit {
            bail!("no end after {limit} ticks: the lockstep protocol is stuck");
        }
    }
    let (steps, slots) = lockstep.counts();
    Ok(LockstepResult {
        iterations: rows_from_reports(&mail.reports, config.pso.population),
        finals: mail.finals,
        alarms: mail.alarms,
        ticks: lockstep.tick(),
        steps,
        slots,
    })
}

/// The live agents other than `from`, in id order.
fn others(
    agents: &mut [Option<LockstepAgent>],
    from: RobotId,
) -> impl Iterator<Item = (RobotId, &mut LockstepAgent)> {
    agents
        .iter_mut()
        .enumerate()
        .filter(move |(r, _)| *r != from as usize)
        .filter_map(|(r, a)| a.as_mut().map(|a| (r as RobotId, a)))
}

/// Messages on their way, and what reached the coordinator.
#[derive(Default)]
struct Mail {
    queue: VecDeque<(RobotId, Outgoing)>,
    reports: Vec<IterationReport>,
    finals: BTreeMap<RobotId, FinalReport>,
    alarms: Vec<String>,
}

/// Delivers every queued message (and those it causes), in order.
fn deliver(agents: &mut [Option<LockstepAgent>], lockstep: &mut Lockstep, mail: &mut Mail) {
    let Mail {
        queue,
        reports,
        finals,
        alarms,
    } = mail;
    while let Some((from, o)) = queue.pop_front() {
        match o {
            Outgoing::Command(c) => {
                lockstep.on_command(roundtrip(&c));
            }
            Outgoing::Best(b) => {
                for (r, a) in others(agents, from) {
                    let out = a.learner_mut().on_best(roundtrip(&b));
                    queue.extend(out.into_iter().map(|o| (r, o)));
                }
            }
            Outgoing::State(s) => {
                for (_, a) in others(agents, from) {
                    a.learner_mut().on_state(roundtrip(&s));
                }
            }
            Outgoing::Report(r) => reports.push(roundtrip(&r)),
            Outgoing::Final(f) => {
                finals.insert(from, roundtrip(&f));
            }
            Outgoing::Alarm(a) => alarms.push(a),
        }
    }
}
