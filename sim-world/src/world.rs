//! [`World`]: the arena with its robots, stepped one control period at a time.
//!
//! Sans-IO and deterministic: the same configuration, seed and commands give the
//! same readings, bit for bit. Every evaluation slot starts with [`World::begin_slot`],
//! which rebuilds the physics from scratch and places every live robot at random
//! from the slot's own stream, so slots are independent of each other
//! (ARCHITECTURE.md, Determinism) and may be simulated in any order or in parallel.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier2d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, WorldConfig};
use crate::grid::NearGrid;
use crate::sensors::SensorModel;
use protocol::seed::{self, Stream};
use protocol::{SlotId, NUM_SENSORS};

/// A wheel command in m/s (the world clamps it to the robot's maximum).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wheels {
    /// Left wheel speed, m/s.
    pub left: f64,
    /// Right wheel speed, m/s.
    pub right: f64,
}

/// Where a robot is: position (m) and heading (rad, counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Heading, rad.
    pub theta: f64,
}

/// What [`World::audit_free_motion`] found: every free-motion step also stepped
/// by Rapier from the same state, and the largest differences between the two.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FreeMotionAudit {
    /// Free-motion steps audited.
    pub steps: u64,
    /// Largest distance between a robot's closed-form position and Rapier's, m.
    pub max_position_error: f64,
    /// Largest difference between the two headings, rad.
    pub max_heading_error: f64,
    /// Largest change Rapier made to a robot's commanded velocity in such a step
    /// (|Δv| m/s + |Δω| rad/s × radius): an impulse, which the shortcut must
    /// never skip.
    pub max_velocity_change: f64,
}

/// Gap kept between a placed robot and the walls or other robots, m.
const PLACEMENT_MARGIN: f64 = 0.001;

/// The simulated arena.
pub struct World {
    config: WorldConfig,
    seed: u64,
    model: SensorModel,
    physics: PhysicsWorld,
    bodies: Vec<RigidBodyHandle>,
    alive: Vec<bool>,
    /// Robots away from the arena (they left; SPEC §9.3): parked far outside
    /// it, fixed, no obstacle, never sensed.
    away: Vec<bool>,
    poses: Vec<Pose>,
    noise: Vec<ChaCha8Rng>,
    readings: Vec<[f64; NUM_SENSORS]>,
    /// Each robot's measured wheel speeds: what its wheels turned at during the
    /// last step (SPEC §1, Motors and wheel encoders); 0 at placement. With
    /// stalling wheels this is also the wheel state the next step accelerates from.
    wheels: Vec<Wheels>,
    /// Per robot, for the Rapier step under way: the pose and the velocity set
    /// before it, in Rapier's f32 (reused, not reallocated, every step).
    before_step: Vec<(Pose2, Vector, f32)>,
    /// (v, ω) of each robot for the current step, from its wheel speeds.
    velocity: Vec<(f64, f64)>,
    /// Poses moved by free motion that the Rapier bodies do not have yet.
    physics_stale: bool,
    contact_steps: u64,
    free_steps: u64,
    /// Set by [`World::audit_free_motion`].
    audit: Option<FreeMotionAudit>,
    /// Set by [`World::set_broad_phase_optimiser`].
    broad_phase_optimiser: bool,
    /// Where sensing looks for the discs within a robot's reach, in an arena
    /// large enough for it to pay (`None`: every robot is scanned).
    grid: Option<NearGrid>,
    tick: u64,
}

/// Robots from which sensing finds each robot's near discs through a grid
/// instead of scanning every robot (in an arena large enough for a grid). The
/// sensors reach 0.57 m from a robot's centre, so a grid pays only in large
/// swarms: measured here in one process, world ticks with the grid against the
/// scan took 1.09 × at 32 robots in 4 m, 1.01 × at 64 in 4 m, 0.96 × at 96 in
/// 8 m and 100 in 6 m, 0.92 × at 200 in 6 m, 0.87 × at 256 in 8 m.
pub const NEAR_GRID_ROBOTS: usize = 96;

impl World {
    /// A world of `config.robots` robots, placed at random as for slot (0, 0).
    pub fn new(config: WorldConfig, seed: u64) -> Result<World, ConfigError> {
        config.validate()?;
        let n = config.robots;
        let model = SensorModel::new(&config);
        let grid = if n >= NEAR_GRID_ROBOTS {
            NearGrid::new(config.arena_side, model.reach_of(config.robot.radius))
        } else {
            None
        };
        let mut world = World {
            model,
            grid,
            physics: PhysicsWorld::new(),
            bodies: Vec::with_capacity(n),
            alive: vec![true; n],
            away: vec![false; n],
            poses: vec![Pose::default(); n],
            noise: (0..n)
                .map(|r| seed::rng(seed, Stream::SensorNoise, &[0, 0, r as u64]))
                .collect(),
            readings: vec![[0.0; NUM_SENSORS]; n],
            wheels: vec![Wheels::default(); n],
            before_step: Vec::with_capacity(n),
            velocity: vec![(0.0, 0.0); n],
            physics_stale: false,
            contact_steps: 0,
            free_steps: 0,
            audit: None,
            broad_phase_optimiser: false,
            tick: 0,
            config,
            seed,
        };
        // Robots that may join are out of the arena until they do: not placed.
        let starters = world.config.starters();
        for r in starters..n {
            world.alive[r] = false;
        }
        world.begin_slot(SlotId {
            iteration: 0,
            slot: 0,
        });
        for r in starters..n {
            world.take_out(r);
        }
        Ok(world)
    }

    /// The configuration the world was built with.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// Control ticks stepped since the world was created.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Current poses, in robot id order.
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// The readings of the last step (or of the last placement), in robot id order.
    pub fn readings(&self) -> &[[f64; NUM_SENSORS]] {
        &self.readings
    }

    /// The measured wheel speeds of the last step (0 after a placement), in robot
    /// id order: what a robot's wheel encoders would read. The readings of
    /// [`World::readings`] and these belong to the same period.
    pub fn wheel_speeds(&self) -> &[Wheels] {
        &self.wheels
    }

    /// The arena as telemetry ([`protocol::telemetry::Arena`]): every robot's
    /// pose, measured wheel speeds, readings and whether its agent is alive.
    pub fn telemetry(&self) -> protocol::telemetry::Arena {
        use protocol::telemetry::{Arena, RobotView, SensorMount, TELEMETRY_VERSION};
        let robot = &self.config.robot;
        Arena {
            v: TELEMETRY_VERSION,
            tick: self.tick,
            sim_time_s: self.tick as f64 * self.config.control_period,
            arena_side_m: self.config.arena_side,
            robot_radius_m: robot.radius,
            sensor_range_m: robot.sensor_range,
            sensors: crate::config::sensor_specs(robot.sensor_layout)
                .iter()
                .map(|s| SensorMount {
                    x: s.x,
                    y: s.y,
                    direction_deg: s.direction_deg,
                })
                .collect(),
            robots: (0..self.poses.len())
                .map(|r| RobotView {
                    id: r as protocol::RobotId,
                    x: self.poses[r].x,
                    y: self.poses[r].y,
                    heading: self.poses[r].theta,
                    wheels: [self.wheels[r].left, self.wheels[r].right],
                    ir: self.readings[r].to_vec(),
                    alive: self.alive[r],
                    away: self.away[r],
                    hears: self.hears(r),
                })
                .collect(),
            radio_range_m: self.config.radio_range_m,
        }
    }

    /// The robots robot `r`'s radio hears now (SPEC §9.2): every other robot in
    /// the arena whose centre is within the radio range of its own; none
    /// without a radio (`radio_range_m` unset) or while `r` is away.
    pub fn hears(&self, r: usize) -> Vec<protocol::RobotId> {
        let Some(range) = self.config.radio_range_m else {
            return Vec::new();
        };
        let Some(me) = self.poses.get(r).filter(|_| !self.away[r]) else {
            return Vec::new();
        };
        (0..self.poses.len())
            .filter(|&q| q != r && !self.away[q])
            .filter(|&q| {
                let (dx, dy) = (self.poses[q].x - me.x, self.poses[q].y - me.y);
                dx * dx + dy * dy <= range * range
            })
            .map(|q| q as protocol::RobotId)
            .collect()
    }

    /// Marks a robot dead (its body stays where it is, fixed, as an obstacle) or alive.
    pub fn set_alive(&mut self, r: usize, alive: bool) {
        if r >= self.alive.len() || self.alive[r] == alive {
            return;
        }
        self.alive[r] = alive;
        self.wheels[r] = Wheels::default();
        let body_type = if alive {
            RigidBodyType::Dynamic
        } else {
            RigidBodyType::Fixed
        };
        if let Some(body) = self.physics.bodies.get_mut(self.bodies[r]) {
            body.set_linvel(Vector::ZERO, false);
            body.set_angvel(0.0, false);
            body.set_body_type(body_type, true);
        }
    }

    /// Takes robot `r` out of the arena (it left the run, SPEC §9.3): parked
    /// far outside it, fixed, so that it is no obstacle and nobody senses it.
    pub fn take_out(&mut self, r: usize) {
        if r >= self.config.robots || self.away[r] {
            return;
        }
        self.set_alive(r, false);
        self.away[r] = true;
        let far = Pose {
            x: 1000.0 * self.config.arena_side.max(1.0) + 10.0 * r as f64,
            y: 0.0,
            theta: 0.0,
        };
        self.set_pose(r, far);
    }

    /// Puts robot `r`, away or dead, back into the arena, alive, at a free
    /// random place from the stream of `slot` and the robot (a robot that came
    /// back, SPEC §9.3).
    pub fn put_back(&mut self, r: usize, slot: SlotId) {
        if r >= self.config.robots {
            return;
        }
        self.away[r] = false;
        self.place_randomly(r, slot);
        self.set_alive(r, true);
        self.sense();
    }

    /// Whether robot `r` is away from the arena.
    pub fn is_away(&self, r: usize) -> bool {
        self.away.get(r).copied().unwrap_or(false)
    }

    /// Starts an evaluation slot: fresh physics, every live robot placed at random
    /// (uniform position and heading, overlapping no wall and no robot) from the
    /// slot's stream, every wheel at rest, fresh sensor-noise streams; returns the
    /// first readings.
    pub fn begin_slot(&mut self, slot: SlotId) -> &[[f64; NUM_SENSORS]] {
        let mut rng = seed::rng(
            self.seed,
            Stream::Placement,
            &[slot.iteration as u64, slot.slot as u64],
        );
        for r in 0..self.config.robots {
            if self.alive[r] {
                self.poses[r] = self.free_pose(r, &mut rng);
            }
        }
        self.wheels.iter_mut().for_each(|w| *w = Wheels::default());
        for (r, noise) in self.noise.iter_mut().enumerate() {
            *noise = seed::rng(
                self.seed,
                Stream::SensorNoise,
                &[slot.iteration as u64, slot.slot as u64, r as u64],
            );
        }
        self.rebuild_physics();
        self.sense();
        &self.readings
    }

    /// Places one robot at random, away from the walls and every other robot,
    /// from a stream named by the slot and the robot; the others stay where they
    /// are.
    pub fn place_randomly(&mut self, robot: usize, slot: SlotId) {
        if robot >= self.config.robots {
            return;
        }
        let mut rng = seed::rng(
            self.seed,
            Stream::Placement,
            &[slot.iteration as u64, slot.slot as u64, 1 + robot as u64],
        );
        let others: Vec<[f64; 2]> = (0..self.config.robots)
            .filter(|&j| j != robot)
            .map(|j| [self.poses[j].x, self.poses[j].y])
            .collect();
        let pose = self.sample_free(&mut rng, &others);
        self.set_pose(robot, pose);
    }

    /// Starts an evaluation of robot `robot` alone (the asynchronous schedule):
    /// placed at random away from the walls and every other robot, from the
    /// stream of `slot` and the robot, at rest, with the sensor-noise stream of
    /// `slot` and the robot; the others carry on where they are.
    pub fn start_alone(&mut self, robot: usize, slot: SlotId) {
        if robot >= self.config.robots {
            return;
        }
        self.noise[robot] = seed::rng(
            self.seed,
            Stream::SensorNoise,
            &[slot.iteration as u64, slot.slot as u64, robot as u64],
        );
        self.place_randomly(robot, slot);
    }

    /// The pause of robot `robot` before the evaluation of `slot`, in control
    /// ticks ([`pause_ticks`]).
    pub fn pause_ticks(&self, robot: usize, slot: SlotId) -> u64 {
        pause_ticks(&self.config, self.seed, robot, slot)
    }

    /// Puts robot `r` at `pose` (for scenarios and tests), at rest with its wheels
    /// stopped; re-reads the sensors.
    pub fn set_pose(&mut self, r: usize, pose: Pose) {
        if r >= self.config.robots {
            return;
        }
        self.poses[r] = pose;
        self.wheels[r] = Wheels::default();
        self.physics_stale = true;
        if let Some(body) = self.physics.bodies.get_mut(self.bodies[r]) {
            body.set_position(
                Pose2::new(Vec2::new(pose.x as f32, pose.y as f32), pose.theta as f32),
                true,
            );
            body.set_linvel(Vector::ZERO, true);
            body.set_angvel(0.0, true);
        }
        self.sense();
    }

    /// Applies one wheel command per robot (dead robots' are ignored), steps the
    /// physics one control period and returns the new readings. Each wheel moves
    /// towards its command by at most `max_wheel_acceleration` × period (SPEC §1),
    /// and the robot moves with its wheels' speeds, read back by
    /// [`World::wheel_speeds`].
    pub fn step(&mut self, wheels: &[Wheels]) -> &[[f64; NUM_SENSORS]] {
        self.step_bare(wheels);
        self.sense();
        &self.readings
    }

    /// [`World::step`] without reading the sensors: the motion alone.
    pub fn step_bare(&mut self, wheels: &[Wheels]) {
        let max = self.config.robot.max_wheel_speed;
        let axle = self.config.robot.axle_length;
        let dt = self.config.control_period / self.config.substeps as f64;
        // The most a wheel's speed changes in one control period.
        let dv = self.config.robot.max_wheel_acceleration * self.config.control_period;
        let n = self.config.robots;
        for r in 0..n {
            if !self.alive[r] {
                self.wheels[r] = Wheels::default();
                self.velocity[r] = (0.0, 0.0);
                continue;
            }
            let u = wheels.get(r).copied().unwrap_or_default();
            let w = &mut self.wheels[r];
            w.left = approach(w.left, sanitise(u.left, max), dv);
            w.right = approach(w.right, sanitise(u.right, max), dv);
            // Differential drive (SPEC §1): v along the heading, ω = (r − l)/L.
            self.velocity[r] = ((w.left + w.right) / 2.0, (w.right - w.left) / axle);
        }
        for _ in 0..self.config.substeps {
            if self.config.free_motion_shortcut && self.no_contact_possible(dt) {
                // Nothing can touch during this step: the body moves as Rapier's
                // integrator would move it (to f32 rounding, and for the heading
                // to Rapier's linearised rotation, at most (ω·dt)³/48 behind; the
                // audit test bounds both), so skip the contact pipeline.
                let before = self.audit.is_some().then(|| self.poses.clone());
                for r in 0..n {
                    let (v, omega) = self.velocity[r];
                    let p = &mut self.poses[r];
                    p.x += v * p.theta.cos() * dt;
                    p.y += v * p.theta.sin() * dt;
                    p.theta = wrap_angle(p.theta + omega * dt);
                }
                if let Some(before) = before {
                    self.audit_step(before);
                }
                self.physics_stale = true;
                self.free_steps += 1;
            } else {
                self.rapier_step();
                self.contact_steps += 1;
            }
        }
        self.tick += 1;
    }

    /// Audits the free-motion shortcut from now on (tests and diagnostics; it
    /// costs a Rapier step per free step): each free step is also stepped by
    /// Rapier from the same poses and velocities, the differences are recorded
    /// in [`World::free_motion_audit`], and the closed-form poses are kept.
    /// Rapier's contact memory (its warm-start impulses) does see the extra
    /// steps, so later contact steps may differ in the last bits from a run
    /// without the audit: an audited run is for measuring, not for results.
    pub fn audit_free_motion(&mut self) {
        self.audit.get_or_insert_with(FreeMotionAudit::default);
    }

    /// Turns Rapier's incremental broad-phase tree optimisation on or off from
    /// the next slot on (tests and diagnostics). It is off in this world: it would
    /// rebuild the tree on every step and changes only the tree's shape, never a
    /// pose; a test runs worlds both ways and compares them bit for bit.
    pub fn set_broad_phase_optimiser(&mut self, on: bool) {
        self.broad_phase_optimiser = on;
    }

    /// Turns the grid that sensing finds near robots with on or off (tests and
    /// diagnostics; by default it is on from [`NEAR_GRID_ROBOTS`] robots in an
    /// arena at least 4 reaches wide): off, every robot is scanned. Readings are
    /// the same bit for bit either way (a test in tests/obstacles.rs).
    pub fn set_near_grid(&mut self, on: bool) {
        self.grid = if on {
            NearGrid::new(
                self.config.arena_side,
                self.model.reach_of(self.config.robot.radius),
            )
        } else {
            None
        };
    }

    /// Whether sensing uses the grid (see [`World::set_near_grid`]).
    pub fn uses_near_grid(&self) -> bool {
        self.grid.is_some()
    }

    /// What the audit found so far; `None` unless [`World::audit_free_motion`]
    /// was called.
    pub fn free_motion_audit(&self) -> Option<FreeMotionAudit> {
        self.audit
    }

    /// Rapier's step from `before` (the poses the closed form started from),
    /// against the closed form now in `self.poses`.
    fn audit_step(&mut self, before: Vec<Pose>) {
        let headings: Vec<f64> = before.iter().map(|p| p.theta).collect();
        let free = std::mem::replace(&mut self.poses, before);
        self.physics_stale = true;
        self.rapier_step();
        let radius = self.config.robot.radius;
        let mut audit = self.audit.unwrap_or_default();
        audit.steps += 1;
        for (r, (a, b)) in free.iter().zip(&self.poses).enumerate() {
            let dp = ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt();
            let dtheta = wrap_angle(a.theta - b.theta).abs();
            audit.max_position_error = audit.max_position_error.max(dp);
            audit.max_heading_error = audit.max_heading_error.max(dtheta);
            if let Some(body) = self.physics.bodies.get(self.bodies[r]) {
                let (v, omega) = self.velocity[r];
                // Set along the heading the step started from.
                let theta = headings[r] as f32;
                let commanded = Vec2::new(theta.cos(), theta.sin()) * v as f32;
                let dv = (body.linvel() - commanded).length() as f64
                    + (body.angvel() as f64 - omega).abs() * radius;
                audit.max_velocity_change = audit.max_velocity_change.max(dv);
            }
        }
        self.audit = Some(audit);
        self.poses = free;
    }

    /// How many physics steps went through Rapier's contact pipeline, and how many
    /// were free motion with no contact possible.
    pub fn step_counts(&self) -> (u64, u64) {
        (self.contact_steps, self.free_steps)
    }

    /// One Rapier step with the current velocities, poses read back. With
    /// stalling wheels, a robot whose motion a contact changed has its wheels
    /// measured from that motion (SPEC §1): a blocked wheel turns no faster
    /// than the ground under it.
    fn rapier_step(&mut self) {
        if self.physics_stale {
            for (r, pose) in self.poses.iter().enumerate() {
                if let Some(body) = self.physics.bodies.get_mut(self.bodies[r]) {
                    body.set_position(
                        Pose2::new(Vec2::new(pose.x as f32, pose.y as f32), pose.theta as f32),
                        true,
                    );
                }
            }
            self.physics_stale = false;
        }
        self.before_step.clear();
        for (r, handle) in self.bodies.iter().enumerate() {
            let Some(body) = self.physics.bodies.get_mut(*handle) else {
                continue;
            };
            if self.alive[r] {
                let (v, omega) = self.velocity[r];
                let theta = body.rotation().angle();
                let dir = Vec2::new(theta.cos(), theta.sin());
                body.set_linvel(dir * v as f32, true);
                body.set_angvel(omega as f32, true);
            }
            self.before_step
                .push((*body.position(), body.linvel(), body.angvel()));
        }
        self.physics.step();
        let stall = self.config.robot.wheels_stall;
        for (r, handle) in self.bodies.iter().enumerate() {
            if let Some(body) = self.physics.bodies.get(*handle) {
                let t = body.translation();
                self.poses[r] = Pose {
                    x: t.x as f64,
                    y: t.y as f64,
                    theta: body.rotation().angle() as f64,
                };
                let (start, linvel, angvel) = self.before_step[r];
                // Rapier changes a body's velocity only through a contact: where
                // none acted, the wheels turned as they were driven, bit for bit.
                if stall && self.alive[r] && (body.linvel() != linvel || body.angvel() != angvel) {
                    self.wheels[r] = self.ground_speeds(start, *body.position());
                    let w = self.wheels[r];
                    let axle = self.config.robot.axle_length;
                    self.velocity[r] = ((w.left + w.right) / 2.0, (w.right - w.left) / axle);
                }
            }
        }
    }

    /// What the wheels of a robot that moved from `start` to `end` in one physics
    /// step turned at: the ground speed of each wheel's contact point, v ∓ ω·L/2
    /// with v the displacement along the starting heading and ω the turn, per
    /// second, each clamped to ±max (SPEC §1, Motors and wheel encoders).
    fn ground_speeds(&self, start: Pose2, end: Pose2) -> Wheels {
        let c = &self.config;
        let dt = c.control_period / c.substeps as f64;
        let theta = start.rotation.angle() as f64;
        let dx = end.translation.x as f64 - start.translation.x as f64;
        let dy = end.translation.y as f64 - start.translation.y as f64;
        let v = (dx * theta.cos() + dy * theta.sin()) / dt;
        let turn = wrap_angle(end.rotation.angle() as f64 - theta);
        let half_axle_omega = turn / dt * c.robot.axle_length / 2.0;
        let max = c.robot.max_wheel_speed;
        Wheels {
            left: (v - half_axle_omega).clamp(-max, max),
            right: (v + half_axle_omega).clamp(-max, max),
        }
    }

    /// True when no robot can reach a wall or another robot within one step of `dt`:
    /// a robot moves at most `vmax · dt`, two close in at most twice that. Rapier may
    /// still predict a contact at that gap, but it applies no impulse to a contact
    /// that stays open, so skipping it changes nothing.
    fn no_contact_possible(&self, dt: f64) -> bool {
        let c = &self.config;
        let reach = c.robot.max_wheel_speed * dt + PLACEMENT_MARGIN;
        let lim = c.arena_side / 2.0 - c.robot.radius - reach;
        let gap = 2.0 * c.robot.radius + 2.0 * reach;
        let gap2 = gap * gap;
        for (i, a) in self.poses.iter().enumerate() {
            if self.away[i] {
                continue;
            }
            if a.x.abs() > lim || a.y.abs() > lim {
                return false;
            }
            for (j, b) in self.poses.iter().enumerate().skip(i + 1) {
                if !self.away[j] && (a.x - b.x).powi(2) + (a.y - b.y).powi(2) < gap2 {
                    return false;
                }
            }
        }
        true
    }

    fn sense(&mut self) {
        /// Discs gathered on the stack per robot; more (robots squeezed together
        /// beyond what non-overlapping discs allow) take the slower path.
        const NEAR: usize = 16;
        let half = self.config.arena_side / 2.0;
        let radius = self.config.robot.radius;
        if let Some(grid) = &mut self.grid {
            grid.build(self.poses.iter().map(|p| [p.x, p.y]));
        }
        for r in 0..self.config.robots {
            if !self.alive[r] {
                self.readings[r] = [0.0; NUM_SENSORS];
                continue;
            }
            let p = self.poses[r];
            // Only the discs within the sensors' reach can change a reading: they
            // are gathered once per robot (a handful at most, as discs cannot
            // overlap), so sensing costs what the near neighbours cost. In a
            // large arena the grid gives the robots of the cells around (a
            // superset of those within reach, tested the same way); the order
            // they come in does not matter, as a ray keeps the nearest hit.
            let mut near = [[0.0; 2]; NEAR];
            let mut n = 0;
            let mut take = |j: usize| {
                let q = self.poses[j];
                if j != r && self.model.within_reach([p.x, p.y], [q.x, q.y], radius) {
                    if n < NEAR {
                        near[n] = [q.x, q.y];
                    }
                    n += 1;
                }
            };
            match &self.grid {
                Some(grid) => grid.candidates([p.x, p.y]).for_each(&mut take),
                None => (0..self.poses.len()).for_each(&mut take),
            }
            let pose = [p.x, p.y, p.theta.cos(), p.theta.sin()];
            let distances = if n <= NEAR {
                self.model
                    .distances(pose, half, near[..n].iter().copied(), radius)
            } else {
                let model = &self.model;
                let others = self
                    .poses
                    .iter()
                    .enumerate()
                    .filter(move |(j, q)| {
                        *j != r && model.within_reach([p.x, p.y], [q.x, q.y], radius)
                    })
                    .map(|(_, q)| [q.x, q.y]);
                self.model.distances(pose, half, others, radius)
            };
            let rng = &mut self.noise[r];
            for (k, d) in distances.iter().enumerate() {
                self.readings[r][k] = self.model.reading(*d, rng);
            }
        }
    }

    /// Robots that count as obstacles when placing robot `r` in id order: the dead
    /// ones and the live ones before it.
    fn placed_before(&self, r: usize) -> Vec<[f64; 2]> {
        (0..self.config.robots)
            .filter(|&j| j != r && (j < r || !self.alive[j]))
            .map(|j| [self.poses[j].x, self.poses[j].y])
            .filter(|p| p[0].is_finite())
            .collect()
    }

    fn free_pose(&self, r: usize, rng: &mut ChaCha8Rng) -> Pose {
        let placed = self.placed_before(r);
        self.sample_free(rng, &placed)
    }

    fn sample_free(&self, rng: &mut ChaCha8Rng, placed: &[[f64; 2]]) -> Pose {
        let radius = self.config.robot.radius;
        let lim = self.config.arena_side / 2.0 - radius - PLACEMENT_MARGIN;
        let min_gap = (2.0 * radius + PLACEMENT_MARGIN).powi(2);
        // The configuration keeps bodies under a third of the free area, so this
        // ends within a few draws (8 robots in 1 m: about 2 at worst); the bound only guards against a pathological seed.
        let mut pose = Pose::default();
        for _ in 0..100_000 {
            pose = Pose {
                x: rng.random_range(-lim..=lim),
                y: rng.random_range(-lim..=lim),
                theta: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            };
            let free = placed
                .iter()
                .all(|q| (q[0] - pose.x).powi(2) + (q[1] - pose.y).powi(2) >= min_gap);
            if free {
                break;
            }
        }
        pose
    }

    fn rebuild_physics(&mut self) {
        let c = &self.config;
        let mut physics = PhysicsWorld::new();
        // Rapier re-optimises its broad-phase tree on any step where a sixteenth of
        // the colliders moved, which here (a dozen colliders, every robot moving)
        // is every step: a tree rebuild per step, 6 % of a learning tick with 8
        // robots. Only the tree's shape depends on it, not the pairs it finds,
        // and the physics is rebuilt every slot, so the tree never ages long.
        // Runs with and without it are the same bit for bit (a test in
        // tests/physics.rs, through `set_broad_phase_optimiser`).
        if !self.broad_phase_optimiser {
            physics.broad_phase =
                BroadPhaseBvh::with_optimization_strategy(BvhOptimizationStrategy::None);
        }
        physics.gravity = Vector::ZERO;
        physics.integration_parameters.dt = (c.control_period / c.substeps as f64) as f32;
        // Rapier's tolerances (allowed penetration, prediction distance) scale with
        // this; at the default 1 m a robot would sink 5 mm into a wall.
        physics.integration_parameters.length_unit = c.physics_length_unit as f32;
        // Contacts must be predicted before bodies meet: two robots close in at up
        // to twice the top speed, so predict a little more than that per step.
        let closing = 2.5 * c.robot.max_wheel_speed * c.control_period / c.substeps as f64;
        physics
            .integration_parameters
            .normalized_prediction_distance = (closing / c.physics_length_unit) as f32;
        let half = (c.arena_side / 2.0) as f32;
        let t = (c.wall_thickness / 2.0) as f32;
        let walls = [
            (half + t, 0.0, t, half + 2.0 * t),
            (-half - t, 0.0, t, half + 2.0 * t),
            (0.0, half + t, half + 2.0 * t, t),
            (0.0, -half - t, half + 2.0 * t, t),
        ];
        for (x, y, hx, hy) in walls {
            physics.insert(
                RigidBodyBuilder::fixed().translation(Vec2::new(x, y)),
                ColliderBuilder::cuboid(hx, hy).friction(0.0),
            );
        }
        self.bodies.clear();
        for (r, pose) in self.poses.iter().enumerate() {
            let builder = if self.alive[r] {
                RigidBodyBuilder::dynamic()
            } else {
                RigidBodyBuilder::fixed()
            };
            let (handle, _) = physics.insert(
                builder
                    .translation(Vec2::new(pose.x as f32, pose.y as f32))
                    .rotation(pose.theta as f32)
                    .can_sleep(false),
                ColliderBuilder::ball(c.robot.radius as f32)
                    .mass(c.robot.mass as f32)
                    .friction(0.0),
            );
            self.bodies.push(handle);
        }
        self.physics = physics;
        self.physics_stale = false;
    }
}

/// The pause of robot `robot` before the evaluation of `slot` in a world of
/// `config` and `seed`, in control ticks: `robot.pause_s` drawn uniformly from
/// the robot's own stream for that evaluation (0 when the range is `[0, 0]`).
pub fn pause_ticks(config: &WorldConfig, seed: u64, robot: usize, slot: SlotId) -> u64 {
    let [lo, hi] = config.robot.pause_s;
    if hi <= 0.0 {
        return 0;
    }
    let mut rng = seed::rng(
        seed,
        Stream::Pause,
        &[robot as u64, slot.iteration as u64, slot.slot as u64],
    );
    let s = if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    };
    (s / config.control_period).round() as u64
}

/// An angle brought back to [−π, π), as Rapier keeps its rotations.
fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    if (-PI..PI).contains(&a) {
        a
    } else {
        (a + PI).rem_euclid(2.0 * PI) - PI
    }
}

/// `current` moved towards `target` by at most `step`: exactly `target` when it is
/// within reach, so that a large acceleration gives back instant wheels bit for bit.
fn approach(current: f64, target: f64, step: f64) -> f64 {
    let d = target - current;
    if d.abs() <= step {
        target
    } else {
        current + step.copysign(d)
    }
}

/// A wheel speed clamped to ±max; a NaN commands nothing.
fn sanitise(speed: f64, max: f64) -> f64 {
    if speed.is_nan() {
        0.0
    } else {
        speed.clamp(-max, max)
    }
}
