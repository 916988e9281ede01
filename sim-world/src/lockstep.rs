//! [`Lockstep`]: the world's side of the distributed schedule, sans-IO.
//!
//! Per control tick the world sends each live robot its readings and waits for
//! each live robot's command for that tick. Commands carry an [`Intent`]:
//! - if any agent is `Drive`-ing, the physics steps one period (the others' robots
//!   stand still);
//! - a robot whose agent asks to `Start` an evaluation on its own (the
//!   asynchronous schedule) is placed alone ([`World::start_alone`]) once its
//!   pause before the evaluation is over, while the others carry on;
//! - when nobody drives, the lowest slot asked for with `Place` starts (every
//!   live robot is placed at random for it, [`World::begin_slot`]) once no
//!   `Wait`-ing or `Start`-ing agent could still ask for that slot or an earlier
//!   one, and every asking robot's pause before it is over;
//! - otherwise nothing moves: the tick only passes, so agents can keep answering
//!   while they wait for each other.
//!
//! Each command carries the records its agent has published so far
//! ([`Command::records`]); the next tick's observations hand those counts on, so
//! that in the asynchronous schedule every agent takes a record at the same
//! tick whatever the bus does.
//!
//! Without faults every agent asks for the same slots at the same ticks, so the
//! world runs exactly the steps of the local driver; after a fault, an agent that
//! has more to do (an adopter) gets its slots while the others wait.

use protocol::{Command, Intent, Observation, RobotId, SlotId};

use crate::config::{ConfigError, WorldConfig};
use crate::world::{Wheels, World};

/// The world of the experiment handed out by the coordinator: its own section
/// ([`protocol::Experiment::world`]) with the experiment's robot count, checked
/// against the experiment's limits; and the run seed.
pub fn world_from_experiment(e: &protocol::Experiment) -> Result<(WorldConfig, u64), ConfigError> {
    let mut c = WorldConfig::from_section(&e.world)?;
    // Ids up to the limits' are of robots that may join (`max_robots`).
    let max_robots = e.limits.robots.max(e.robots) as usize;
    c.robots = max_robots;
    c.joiners = max_robots - e.robots as usize;
    c.radio_range_m = e.radio_range_m;
    c.validate()?;
    if c.robot.max_wheel_speed != e.limits.max_wheel_speed {
        return Err(ConfigError {
            field: "robot.max_wheel_speed",
            problem: format!(
                "is {} but the experiment's limits say {}",
                c.robot.max_wheel_speed, e.limits.max_wheel_speed
            ),
        });
    }
    Ok((c, e.seed))
}

/// What one tick did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Advance {
    /// The physics stepped.
    Stepped,
    /// A slot started.
    Placed(SlotId),
    /// Robots started an evaluation on their own (and the physics may have
    /// stepped for the others).
    Started,
    /// Nothing moved.
    Idle,
}

/// The world and the lockstep bookkeeping around it.
pub struct Lockstep {
    world: World,
    epoch: u64,
    tick: u64,
    live: Vec<bool>,
    commands: Vec<Option<Command>>,
    /// The slot each robot is in (placed at its start).
    slot: Vec<Option<SlotId>>,
    /// The last slot started for every robot at once.
    shared: Option<SlotId>,
    /// Per robot, the records its agent had published by its last command.
    records: Vec<u32>,
    /// Per robot, the evaluation it asked to start alone and the tick its pause
    /// ends.
    starting: Vec<Option<(SlotId, u64)>>,
    /// The slot to start for every robot, the tick it starts, and the tick each
    /// robot's pause before it ends.
    opening: Option<(SlotId, u64, Vec<u64>)>,
    /// Robots to take back into the arena (SPEC §9.3), each from a tick on.
    coming_back: Vec<(usize, u64)>,
    /// Robots taken back at the last tick: the observations of this one say so.
    joined: Vec<RobotId>,
    /// Robots whose agent left at the last tick (`Intent::Leave`).
    left: Vec<usize>,
    /// Robots that left by the script, and the tick they are due back at: the
    /// world waits for them there.
    due_back: Vec<(usize, u64)>,
    steps: u64,
    slots: u64,
}

impl Lockstep {
    /// Lockstep around `world`; `epoch` names this incarnation of the world.
    pub fn new(world: World, epoch: u64) -> Lockstep {
        let n = world.config().robots;
        // A robot that joins by the script is waited for at its time.
        let period = world.config().control_period;
        let due_back = (world.config().joins.iter())
            .map(|j| (j.robot as usize, j.at_tick(period)))
            .collect();
        Lockstep {
            world,
            epoch,
            tick: 0,
            live: vec![false; n],
            commands: vec![None; n],
            slot: vec![None; n],
            shared: None,
            records: vec![0; n],
            starting: vec![None; n],
            opening: None,
            coming_back: Vec::new(),
            joined: Vec::new(),
            left: Vec::new(),
            due_back,
            steps: 0,
            slots: 0,
        }
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The current tick.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// The last slot started for every robot at once.
    pub fn slot(&self) -> Option<SlotId> {
        self.shared
    }

    /// Physics steps and slots started so far (an evaluation started alone
    /// counts as a slot).
    pub fn counts(&self) -> (u64, u64) {
        (self.steps, self.slots)
    }

    /// Whether robot `r`'s agent is alive.
    pub fn is_live(&self, r: usize) -> bool {
        self.live.get(r).copied().unwrap_or(false)
    }

    /// Robots whose agent is alive.
    pub fn live_count(&self) -> usize {
        self.live.iter().filter(|l| **l).count()
    }

    /// An agent appeared (`true`) or died (`false`). A dead agent's robot stays
    /// where it is as an obstacle and is no longer waited for.
    pub fn set_live(&mut self, r: usize, live: bool) {
        if r >= self.live.len() {
            return;
        }
        self.live[r] = live;
        self.world.set_alive(r, live);
        if !live {
            self.commands[r] = None;
        } else {
            // An agent of the run (one that joined by the script, reconnecting
            // to a restarted world) is not waited for again.
            self.due_back.retain(|(q, _)| *q != r);
        }
    }

    /// The observations of the current tick, for every live robot.
    pub fn observations(&self) -> Vec<Observation> {
        let readings = self.world.readings();
        let wheels = self.world.wheel_speeds();
        let records = if self.records.iter().any(|r| *r > 0) {
            self.records.clone()
        } else {
            Vec::new()
        };
        (0..self.live.len())
            .filter(|r| self.live[*r])
            .map(|r| Observation {
                tick: self.tick,
                robot: r as RobotId,
                epoch: self.epoch,
                slot: self.slot[r],
                readings: readings[r],
                wheel_speeds: [wheels[r].left, wheels[r].right],
                pausing: self.pausing(r),
                records: records.clone(),
                joined: self.joined.clone(),
                hears: self.hears(r),
            })
            .collect()
    }

    /// The robots robot `r`'s radio hears now (SPEC §9.2): every other robot in
    /// the arena whose centre is within the radio range of its own; none
    /// without a radio.
    pub fn hears(&self, r: usize) -> Vec<RobotId> {
        self.world.hears(r)
    }

    /// Takes robot `r` back into the arena from tick `at_tick` on (a robot that
    /// came back, SPEC §9.3; a robot that left by the script comes back at its
    /// scripted return, not before), if it is not live now. `false` if it is
    /// live or already coming back.
    pub fn take_back(&mut self, r: usize, at_tick: u64) -> bool {
        if r >= self.live.len() || self.live[r] || self.coming_back.iter().any(|(q, _)| *q == r) {
            return false;
        }
        let scripted = self.due_back.iter().find(|(q, _)| *q == r).map(|(_, b)| *b);
        self.due_back.retain(|(q, _)| *q != r);
        self.coming_back
            .push((r, at_tick.max(scripted.unwrap_or(0))));
        true
    }

    /// The robot the world waits for at this tick: one that left by the script
    /// and is due back by now, whose new agent has not announced itself yet.
    pub fn awaited(&self) -> Option<usize> {
        self.due_back
            .iter()
            .find(|(_, b)| self.tick >= *b)
            .map(|(r, _)| *r)
    }

    /// Whether robot `r` left by the script and is expected back.
    pub fn is_due_back(&self, r: usize) -> bool {
        self.due_back.iter().any(|(q, _)| *q == r)
    }

    /// Stops waiting for robot `r` to come back (nobody brought it back in
    /// time): the run goes on without it.
    pub fn give_up_return(&mut self, r: usize) {
        self.due_back.retain(|(q, _)| *q != r);
    }

    /// The robots whose agent left at the last tick (`Intent::Leave`): taken out
    /// of the arena, not live.
    pub fn take_left(&mut self) -> Vec<usize> {
        std::mem::take(&mut self.left)
    }

    /// Whether robot `r` is in its pause before an evaluation.
    fn pausing(&self, r: usize) -> bool {
        // A pause of p ticks decided at tick t covers the observations of
        // ticks t + 1 ..= t + p; the robot is placed at the end of tick t + p.
        let alone = self.starting[r].is_some_and(|(_, end)| self.tick <= end);
        let shared = self
            .opening
            .as_ref()
            .is_some_and(|(_, _, ends)| self.tick <= ends[r]);
        alone || shared
    }

    /// The observation of one robot for the current tick (to send it again).
    pub fn observation(&self, r: usize) -> Option<Observation> {
        self.observations()
            .into_iter()
            .find(|o| o.robot as usize == r)
    }

    /// Takes a command; `false` if it is not for the current tick or its robot is
    /// not live (it is then ignored).
    pub fn on_command(&mut self, cmd: Command) -> bool {
        let r = cmd.robot as usize;
        if cmd.tick != self.tick || !self.is_live(r) {
            return false;
        }
        self.records[r] = self.records[r].max(cmd.records);
        self.commands[r] = Some(cmd);
        true
    }

    /// Live robots whose command for this tick is missing.
    pub fn missing(&self) -> Vec<usize> {
        (0..self.live.len())
            .filter(|r| self.live[*r] && self.commands[*r].is_none())
            .collect()
    }

    /// Whether every live robot has answered this tick (and one at least is
    /// live), and no robot is awaited back ([`Lockstep::awaited`]).
    pub fn ready(&self) -> bool {
        self.live_count() > 0 && self.missing().is_empty() && self.awaited().is_none()
    }

    /// Applies the tick's commands (call when [`Lockstep::ready`]) and moves to the
    /// next tick.
    pub fn advance(&mut self) -> Advance {
        let cmds: Vec<Command> = self.commands.iter().flatten().cloned().collect();
        let driving = cmds.iter().any(|c| c.intent == Intent::Drive);
        let mut result = Advance::Idle;
        if driving {
            let wheels: Vec<Wheels> = self
                .commands
                .iter()
                .map(|c| match c {
                    Some(c) if c.intent == Intent::Drive => Wheels {
                        left: c.left,
                        right: c.right,
                    },
                    _ => Wheels::default(),
                })
                .collect();
            self.world.step(&wheels);
            self.steps += 1;
            result = Advance::Stepped;
        }
        // Robots starting an evaluation on their own: placed once their pause
        // is over, after the others' step.
        for c in &cmds {
            let r = c.robot as usize;
            let Intent::Start(s) = c.intent else {
                self.starting[r] = None;
                continue;
            };
            let end = match self.starting[r] {
                Some((asked, end)) if asked == s => end,
                _ => self.tick + self.world.pause_ticks(r, s),
            };
            self.starting[r] = Some((s, end));
            if self.tick >= end {
                self.world.start_alone(r, s);
                self.slot[r] = Some(s);
                self.starting[r] = None;
                self.slots += 1;
                result = Advance::Started;
            }
        }
        if !driving && result == Advance::Idle {
            if let Some(placed) = self.open_shared_slot(&cmds) {
                result = Advance::Placed(placed);
            }
        }
        // A planned leave: the robot goes out of the arena.
        let period = self.world.config().control_period;
        for c in cmds.iter().filter(|c| c.intent == Intent::Leave) {
            let r = c.robot as usize;
            self.set_live(r, false);
            self.world.take_out(r);
            self.left.push(r);
            let tick = self.tick;
            let back = self.world.config().leaves.iter().find(|l| {
                l.robot as usize == r && l.at_tick(period) <= tick && tick < l.back_tick(period)
            });
            if let Some(l) = back {
                self.due_back.push((r, l.back_tick(period)));
            }
        }
        // Robots coming back, placed at random among the others.
        self.joined.clear();
        let tick = self.tick;
        let (due, later): (Vec<_>, Vec<_>) =
            self.coming_back.drain(..).partition(|(_, at)| tick >= *at);
        self.coming_back = later;
        for (r, _) in due {
            self.world.put_back(
                r,
                SlotId {
                    iteration: u32::MAX,
                    slot: tick as u32,
                },
            );
            self.live[r] = true;
            self.commands[r] = None;
            self.slot[r] = None;
            self.starting[r] = None;
            self.joined.push(r as RobotId);
        }
        self.tick += 1;
        self.commands.iter_mut().for_each(|c| *c = None);
        result
    }

    /// The synchronous schedule's slots: the lowest slot asked for with `Place`
    /// is chosen once no waiting or starting agent could still ask for it or an
    /// earlier one, and starts once every asking robot's pause before it is over.
    fn open_shared_slot(&mut self, cmds: &[Command]) -> Option<SlotId> {
        let asked = cmds
            .iter()
            .filter_map(|c| match c.intent {
                Intent::Place(s) => Some(s),
                _ => None,
            })
            .min();
        let earliest_other = cmds
            .iter()
            .filter_map(|c| match c.intent {
                Intent::Wait { next } | Intent::Start(next) => Some(next),
                _ => None,
            })
            .min();
        if self
            .opening
            .as_ref()
            .is_none_or(|(s, _, _)| Some(*s) != asked)
        {
            self.opening = None;
            match asked {
                Some(s) if earliest_other.is_none_or(|w| s < w) => {
                    let mut ends = vec![self.tick; self.live.len()];
                    for c in cmds {
                        if c.intent == Intent::Place(s) {
                            let r = c.robot as usize;
                            ends[r] = self.tick + self.world.pause_ticks(r, s);
                        }
                    }
                    let start = ends.iter().copied().max().unwrap_or(self.tick);
                    self.opening = Some((s, start, ends));
                }
                _ => return None,
            }
        }
        let (s, start, _) = self.opening.as_ref().expect("set above");
        if self.tick < *start {
            return None;
        }
        let s = *s;
        self.opening = None;
        self.world.begin_slot(s);
        for r in 0..self.live.len() {
            if self.live[r] {
                self.slot[r] = Some(s);
            }
        }
        self.shared = Some(s);
        self.slots += 1;
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::WorldConfig;

    fn lockstep(n: usize) -> Lockstep {
        let c = WorldConfig {
            robots: n,
            ..WorldConfig::default()
        };
        let mut l = Lockstep::new(World::new(c, 1).unwrap(), 7);
        for r in 0..n {
            l.set_live(r, true);
        }
        l
    }

    fn cmd(l: &Lockstep, robot: u16, intent: Intent) -> Command {
        Command {
            tick: l.tick(),
            robot,
            left: 0.1,
            right: 0.1,
            intent,
            records: 0,
        }
    }

    const S0: SlotId = SlotId {
        iteration: 1,
        slot: 0,
    };
    const S1: SlotId = SlotId {
        iteration: 1,
        slot: 1,
    };
    const NEXT: SlotId = SlotId {
        iteration: 2,
        slot: 0,
    };

    #[test]
    fn the_world_waits_for_every_live_robot() {
        let mut l = lockstep(2);
        assert!(l.on_command(cmd(&l, 0, Intent::Place(S0))));
        assert!(!l.ready());
        assert_eq!(l.missing(), vec![1]);
        // A command for another tick is ignored.
        let mut late = cmd(&l, 1, Intent::Place(S0));
        late.tick += 3;
        assert!(!l.on_command(late));
        assert!(l.on_command(cmd(&l, 1, Intent::Place(S0))));
        assert!(l.ready());
        assert_eq!(l.advance(), Advance::Placed(S0));
        assert_eq!(l.observations()[0].slot, Some(S0));
        assert_eq!(l.tick(), 1);
    }

    #[test]
    fn the_lowest_slot_starts_and_a_waiting_agent_holds_back_its_own() {
        let mut l = lockstep(3);
        // Agent 0 lags (adopted work) in iteration 1; agent 1 is ahead; 2 waits for 2.0.
        l.on_command(cmd(&l, 0, Intent::Place(S1)));
        l.on_command(cmd(&l, 1, Intent::Place(NEXT)));
        l.on_command(cmd(&l, 2, Intent::Wait { next: NEXT }));
        assert_eq!(l.advance(), Advance::Placed(S1));
        // Now two ask for the next iteration but one still waits for it: hold.
        l.on_command(cmd(&l, 0, Intent::Place(NEXT)));
        l.on_command(cmd(&l, 1, Intent::Place(NEXT)));
        l.on_command(cmd(&l, 2, Intent::Wait { next: NEXT }));
        assert_eq!(l.advance(), Advance::Idle);
        for r in 0..3 {
            l.on_command(cmd(&l, r, Intent::Place(NEXT)));
        }
        assert_eq!(l.advance(), Advance::Placed(NEXT));
    }

    #[test]
    fn driving_steps_the_physics_and_a_dead_robot_is_not_waited_for() {
        let mut l = lockstep(2);
        l.on_command(cmd(&l, 0, Intent::Drive));
        l.on_command(cmd(&l, 1, Intent::Place(S1)));
        assert_eq!(l.advance(), Advance::Stepped);
        l.set_live(1, false);
        l.on_command(cmd(&l, 0, Intent::Drive));
        assert!(l.ready());
        assert_eq!(l.advance(), Advance::Stepped);
        assert_eq!(l.observations().len(), 1);
    }

    #[test]
    fn the_world_tells_each_robot_the_robots_within_its_radio_range() {
        use crate::world::Pose;
        // Four robots posed (0-1: 0.2 m; 0-2: 0.4 m; 1-2: 0.45 m; 3 far from
        // all, 2-3: 0.63 m), a radio of `range`: whom each observation says
        // each robot hears.
        let hears = |range: f64| -> Vec<Vec<RobotId>> {
            let config = WorldConfig {
                robots: 4,
                radio_range_m: Some(range),
                ..WorldConfig::default()
            };
            let mut world = World::new(config, 1).unwrap();
            let at = |x, y| Pose { x, y, theta: 0.0 };
            for (r, p) in [at(0.2, 0.2), at(0.4, 0.2), at(0.2, 0.6), at(0.8, 0.8)]
                .into_iter()
                .enumerate()
            {
                world.set_pose(r, p);
            }
            let mut lockstep = Lockstep::new(world, 1);
            for r in 0..4 {
                lockstep.set_live(r, true);
            }
            lockstep
                .observations()
                .into_iter()
                .map(|o| o.hears)
                .collect()
        };
        assert_eq!(hears(0.3), vec![vec![1], vec![0], vec![], vec![]]);
        // A range between 0-2 (0.4 m) and 1-2 (0.45 m).
        assert_eq!(hears(0.42), vec![vec![1, 2], vec![0], vec![0], vec![]]);
        // Without a radio nobody is told anything.
        let world = World::new(
            WorldConfig {
                robots: 4,
                ..WorldConfig::default()
            },
            1,
        )
        .unwrap();
        let mut lockstep = Lockstep::new(world, 1);
        lockstep.set_live(0, true);
        assert!(lockstep.observations()[0].hears.is_empty());
    }
}
