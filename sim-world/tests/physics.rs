//! The world against closed forms: straight lines, spinning in place, walls, contacts,
//! and the sensor model seen through the whole world.

use protocol::SlotId;
use sim_world::{Pose, Wheels, World, WorldConfig};

fn quiet(robots: usize) -> WorldConfig {
    let mut c = WorldConfig {
        robots,
        arena_side: 2.0,
        ..WorldConfig::default()
    };
    c.robot.sensor_noise = false;
    c
}

/// Both ways of moving: with the free-motion shortcut and with Rapier on every step.
fn both(robots: usize) -> [WorldConfig; 2] {
    let mut rapier_only = quiet(robots);
    rapier_only.free_motion_shortcut = false;
    [quiet(robots), rapier_only]
}

fn run(world: &mut World, wheels: &[Wheels], ticks: usize) {
    for _ in 0..ticks {
        world.step(wheels);
    }
}

#[test]
fn equal_wheel_speeds_drive_a_straight_line_of_length_v_t() {
    for config in both(1) {
        let mut w = World::new(config, 1).unwrap();
        let start = Pose {
            x: -0.5,
            y: 0.1,
            theta: 0.3,
        };
        w.set_pose(0, start);
        let v = 0.2;
        let ticks = 100; // 3.2 s, 0.64 m
        run(&mut w, &[Wheels { left: v, right: v }], ticks);
        let p = w.poses()[0];
        let t = ticks as f64 * 0.032;
        let expected = (
            start.x + v * t * start.theta.cos(),
            start.y + v * t * start.theta.sin(),
        );
        assert!(
            (p.x - expected.0).abs() < 1e-4,
            "x {} vs {}",
            p.x,
            expected.0
        );
        assert!(
            (p.y - expected.1).abs() < 1e-4,
            "y {} vs {}",
            p.y,
            expected.1
        );
        assert!((p.theta - start.theta).abs() < 1e-5);
    }
}

#[test]
fn opposite_wheel_speeds_spin_in_place_at_two_v_over_l() {
    for config in both(1) {
        let mut w = World::new(config, 1).unwrap();
        w.set_pose(
            0,
            Pose {
                x: 0.0,
                y: 0.0,
                theta: 0.0,
            },
        );
        let v = 0.05;
        let ticks = 20;
        run(&mut w, &[Wheels { left: -v, right: v }], ticks);
        let p = w.poses()[0];
        let omega = 2.0 * v / 0.0916;
        let expected = omega * ticks as f64 * 0.032; // 0.698 rad, no wrap
        assert!(
            (p.theta - expected).abs() < 1e-4,
            "θ {} vs {}",
            p.theta,
            expected
        );
        assert!(p.x.abs() < 1e-5 && p.y.abs() < 1e-5, "moved to {:?}", p);
    }
}

#[test]
fn a_robot_driven_into_a_wall_stops_at_it() {
    for config in both(1) {
        let mut w = World::new(config, 1).unwrap();
        w.set_pose(
            0,
            Pose {
                x: 0.5,
                y: 0.0,
                theta: 0.0,
            },
        );
        // 20 s at full speed towards the wall at x = 1.0: 5 m of travel if nothing stopped it.
        let mut max_x: f64 = 0.0;
        for _ in 0..625 {
            w.step(&[Wheels {
                left: 0.25,
                right: 0.25,
            }]);
            max_x = max_x.max(w.poses()[0].x);
        }
        let limit = 1.0 - 0.064;
        assert!(max_x < limit + 0.002, "passed into the wall: x = {max_x}");
        assert!(
            w.poses()[0].x > limit - 0.005,
            "stopped short: {:?}",
            w.poses()[0]
        );
    }
}

#[test]
fn two_robots_driven_at_each_other_never_overlap() {
    for config in both(2) {
        let mut w = World::new(config, 1).unwrap();
        w.set_pose(
            0,
            Pose {
                x: -0.3,
                y: 0.0,
                theta: 0.0,
            },
        );
        w.set_pose(
            1,
            Pose {
                x: 0.3,
                y: 0.01,
                theta: std::f64::consts::PI,
            },
        );
        let full = Wheels {
            left: 0.25,
            right: 0.25,
        };
        let mut min_gap = f64::INFINITY;
        for _ in 0..400 {
            w.step(&[full, full]);
            let (a, b) = (w.poses()[0], w.poses()[1]);
            min_gap = min_gap.min(((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt());
        }
        assert!(
            min_gap > 2.0 * 0.064 - 0.003,
            "bodies overlapped: centre gap {min_gap}"
        );
    }
}

#[test]
fn random_placement_never_overlaps_walls_or_robots() {
    let c = WorldConfig {
        robots: 8,
        ..WorldConfig::default()
    };
    let mut w = World::new(c, 5).unwrap();
    for slot in 0..200 {
        w.begin_slot(SlotId { iteration: 1, slot });
        let p = w.poses();
        for (i, a) in p.iter().enumerate() {
            assert!(
                a.x.abs() <= 0.5 - 0.064 && a.y.abs() <= 0.5 - 0.064,
                "in a wall: {a:?}"
            );
            for b in &p[i + 1..] {
                assert!(((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt() >= 0.128);
            }
        }
    }
}

#[test]
fn the_same_slot_gives_the_same_placement_and_readings() {
    let c = WorldConfig {
        robots: 4,
        ..WorldConfig::default()
    };
    let mut a = World::new(c.clone(), 9).unwrap();
    let mut b = World::new(c, 9).unwrap();
    // b sees other slots first: a slot must not depend on what came before it.
    b.begin_slot(SlotId {
        iteration: 3,
        slot: 1,
    });
    run(
        &mut b,
        &[Wheels {
            left: 0.1,
            right: 0.2,
        }; 4],
        50,
    );
    let slot = SlotId {
        iteration: 2,
        slot: 7,
    };
    let ra = a.begin_slot(slot).to_vec();
    let rb = b.begin_slot(slot).to_vec();
    assert_eq!(ra, rb);
    let cmd = [Wheels {
        left: 0.2,
        right: 0.25,
    }; 4];
    for _ in 0..200 {
        assert_eq!(a.step(&cmd), b.step(&cmd));
    }
    assert_eq!(a.poses(), b.poses());
}

/// Robot facing a wall at a known gap along ir3's ray... simplest: use the back sensor
/// ir8 (direction 180°, on the axis) with the robot facing away from the wall.
fn back_reading_at_gap(gap: f64, samples: usize, noise: bool) -> Vec<f64> {
    let mut c = WorldConfig {
        robots: 1,
        ..WorldConfig::default()
    };
    c.robot.sensor_noise = noise;
    let mut w = World::new(c, 3).unwrap();
    // ir8 is at x = −0.055 on the body; the wall is at x = −0.5.
    let x = -0.5 + gap + 0.055;
    let mut out = Vec::new();
    for s in 0..samples {
        w.begin_slot(SlotId {
            iteration: 1,
            slot: s as u32,
        });
        w.set_pose(
            0,
            Pose {
                x,
                y: 0.0,
                theta: 0.0,
            },
        );
        out.push(w.readings()[0][8]);
    }
    out
}

#[test]
fn a_wall_at_a_known_distance_reads_the_table_on_average_with_its_spread() {
    // 0.0360 m → 841 with rel σ 0.2403.
    let r = back_reading_at_gap(0.0360, 4000, true);
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    let sd = (r.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / r.len() as f64).sqrt();
    assert!((mean - 841.0).abs() < 841.0 * 0.02, "mean {mean}");
    let expected_sd = 841.0 * 0.2403;
    assert!(
        (sd - expected_sd).abs() < expected_sd * 0.06,
        "sd {sd} vs {expected_sd}"
    );
    let exact = back_reading_at_gap(0.0360, 1, false);
    assert!((exact[0] - 841.0).abs() < 0.5, "noise-free {}", exact[0]);
}

#[test]
fn nothing_in_range_reads_the_last_row() {
    let mut w = World::new(quiet(1), 3).unwrap();
    // Centre of a 2 m arena: every wall is ~0.93 m away, beyond the 0.4455 m range.
    w.set_pose(
        0,
        Pose {
            x: 0.0,
            y: 0.0,
            theta: 0.4,
        },
    );
    assert_eq!(w.readings()[0], [7.0; 9]);
}

#[test]
fn a_robot_never_sees_itself_but_sees_another() {
    let mut w = World::new(quiet(2), 3).unwrap();
    w.set_pose(
        0,
        Pose {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        },
    );
    w.set_pose(
        1,
        Pose {
            x: 0.7,
            y: 0.7,
            theta: 0.0,
        },
    );
    assert_eq!(
        w.readings()[0],
        [7.0; 9],
        "saw its own body or something else"
    );
    // Robot 1 straight ahead of robot 0, 3 cm from the front of ir3/ir4.
    w.set_pose(
        1,
        Pose {
            x: 0.064 + 0.064 + 0.03,
            y: 0.0,
            theta: 0.0,
        },
    );
    let r = w.readings()[0];
    // About 3 cm along the rays, read as a white wall at 3 / 0.632 ≈ 4.6 cm (the
    // grey body's reflectance): about 500, where nothing would read 7.
    assert!(
        r[3] > 300.0 && r[4] > 300.0,
        "front sensors did not see the robot: {r:?}"
    );
    assert_eq!(r[8], 7.0);
}

#[test]
fn a_dead_robot_stands_still_as_an_obstacle() {
    for config in both(2) {
        let mut w = World::new(config, 3).unwrap();
        w.set_pose(
            0,
            Pose {
                x: -0.3,
                y: 0.0,
                theta: 0.0,
            },
        );
        w.set_pose(
            1,
            Pose {
                x: 0.3,
                y: 0.0,
                theta: 0.0,
            },
        );
        w.set_alive(1, false);
        let go = Wheels {
            left: 0.25,
            right: 0.25,
        };
        run(&mut w, &[go, go], 300);
        let (a, b) = (w.poses()[0], w.poses()[1]);
        assert!((b.x - 0.3).abs() < 1e-6, "dead robot was pushed: {b:?}");
        assert!(
            a.x < 0.3 - 0.128 + 0.003,
            "passed through the dead robot: {a:?}"
        );
    }
}

#[test]
fn the_shortcut_moves_bodies_as_rapier_does_in_free_space() {
    let [fast, slow] = both(1);
    let mut a = World::new(fast, 2).unwrap();
    let mut b = World::new(slow, 2).unwrap();
    let start = Pose {
        x: -0.4,
        y: -0.2,
        theta: 0.1,
    };
    a.set_pose(0, start);
    b.set_pose(0, start);
    let arc = [Wheels {
        left: 0.15,
        right: 0.2,
    }];
    for _ in 0..60 {
        a.step(&arc);
        b.step(&arc);
    }
    let (p, q) = (a.poses()[0], b.poses()[0]);
    assert!(
        (p.x - q.x).abs() < 1e-4 && (p.y - q.y).abs() < 1e-4,
        "{p:?} vs {q:?}"
    );
    assert!((p.theta - q.theta).abs() < 1e-4);
    let (contact, free) = a.step_counts();
    assert!(
        free >= 60 && contact == 0,
        "shortcut not taken: {contact} {free}"
    );
}

#[test]
fn near_a_wall_the_shortcut_hands_over_to_rapier() {
    let mut w = World::new(quiet(1), 1).unwrap();
    w.set_pose(
        0,
        Pose {
            x: 0.93,
            y: 0.0,
            theta: 0.0,
        },
    );
    w.step(&[Wheels {
        left: 0.25,
        right: 0.25,
    }]);
    assert_eq!(w.step_counts(), (1, 0));
}

#[test]
fn the_arena_telemetry_is_the_world_as_it_stands() {
    let mut w = World::new(quiet(3), 4).unwrap();
    w.begin_slot(SlotId {
        iteration: 1,
        slot: 0,
    });
    let wheels = [Wheels {
        left: 0.1,
        right: 0.05,
    }; 3];
    run(&mut w, &wheels, 5);
    w.set_alive(1, false);
    let t = w.telemetry();
    assert_eq!(t.tick, w.tick());
    assert!((t.sim_time_s - 5.0 * w.config().control_period).abs() < 1e-12);
    assert_eq!(t.arena_side_m, 2.0);
    assert_eq!(t.sensors.len(), protocol::NUM_SENSORS);
    assert_eq!(t.robots.len(), 3);
    for (r, view) in t.robots.iter().enumerate() {
        assert_eq!(view.id as usize, r);
        assert_eq!([view.x, view.y, view.heading], {
            let p = w.poses()[r];
            [p.x, p.y, p.theta]
        });
        assert_eq!(
            view.wheels,
            [w.wheel_speeds()[r].left, w.wheel_speeds()[r].right]
        );
        assert_eq!(view.ir, w.readings()[r].to_vec());
        assert_eq!(view.alive, r != 1);
    }
    // The wheels spin up, so the telemetry shows them turning.
    assert!(t.robots[0].wheels[0] > 0.0);
}

/// [`random_drive`] of `robots` robots in an arena of side `arena` m for `slots`
/// slots, with the free-motion audit on; returns the world and the robot-ticks
/// in which a robot moved.
fn audited_run(robots: usize, arena: f64, slots: u32) -> (World, u64) {
    let mut world = World::new(study_arena(robots, arena), 11).unwrap();
    world.audit_free_motion();
    let mut moved = 0;
    random_drive(&mut world, slots, |before, world| {
        moved += before
            .iter()
            .zip(world.poses())
            .filter(|(a, b)| (a.x - b.x).hypot(a.y - b.y) > 1e-4)
            .count() as u64;
    });
    (world, moved)
}

fn study_arena(robots: usize, arena: f64) -> WorldConfig {
    WorldConfig {
        robots,
        arena_side: arena,
        ..WorldConfig::default()
    }
}

/// Drives every robot of `world` for `slots` slots of a 20 s evaluation, each
/// holding a random command (mostly forwards, at up to the top speed) for 1-2 s,
/// so robots run into walls and into each other all the time and cross open
/// floor between; calls `after(poses before, world)` after every tick.
fn random_drive(world: &mut World, slots: u32, mut after: impl FnMut(&[Pose], &World)) {
    use rand::{Rng, SeedableRng};
    let robots = world.config().robots;
    let max = world.config().robot.max_wheel_speed;
    let ticks = world.config().ticks_for(20.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut wheels = vec![Wheels::default(); robots];
    let mut hold = vec![0u32; robots];
    for slot in 0..slots {
        world.begin_slot(SlotId { iteration: 0, slot });
        for _ in 0..ticks {
            for r in 0..robots {
                if hold[r] == 0 {
                    let forward = rng.random_range(-0.3..1.0) * max;
                    let turn = rng.random_range(-0.5..0.5) * max;
                    wheels[r] = Wheels {
                        left: forward - turn,
                        right: forward + turn,
                    };
                    hold[r] = rng.random_range(31..62);
                }
                hold[r] -= 1;
            }
            let before = world.poses().to_vec();
            world.step_bare(&wheels);
            after(&before, world);
        }
    }
}

/// The world leaves Rapier's incremental broad-phase optimisation off (it would
/// rebuild the tree every step): the same runs with it on give the same poses
/// at every tick, bit for bit, through thousands of contact steps.
#[test]
fn the_broad_phase_optimiser_changes_no_pose() {
    for robots in [8, 4, 2] {
        let mut poses = Vec::new();
        let mut counts = Vec::new();
        for optimiser in [false, true] {
            let mut world = World::new(study_arena(robots, 1.0), 3).unwrap();
            world.set_broad_phase_optimiser(optimiser);
            let mut trace = Vec::new();
            random_drive(&mut world, 10, |_, world| {
                trace.extend(world.poses().iter().map(|p| [p.x, p.y, p.theta]));
            });
            poses.push(trace);
            counts.push(world.step_counts());
        }
        assert_eq!(counts[0], counts[1]);
        let (contact, _) = counts[0];
        assert!(contact > 1000, "{robots} robots: {contact} contact steps");
        let first_difference = poses[0].iter().zip(&poses[1]).position(|(a, b)| a != b);
        assert_eq!(first_difference, None, "{robots} robots");
    }
}

/// The shortcut against plain Rapier, over long runs with many contacts: every
/// free step is also stepped by Rapier from the same state (the audit).
///
/// Positions: both move the centre by v·dt along the heading the step starts
/// from, Rapier in f32. At |x| < 1 m half an ulp is 6e-8 m and a step moves at
/// most 1 cm, computed in f32 to about 1e-9 m: they agree to about 1e-7 m, and
/// the bound of 1e-6 m leaves a factor of ten.
///
/// Headings: the shortcut turns by exactly ω·dt. Rapier's integrator linearises
/// the rotation over its 4 solver substeps: each turns by atan(ω·dt/4), so its
/// heading lags by ω·dt − 4·atan(ω·dt/4) ≤ (ω·dt)³/48 per step: 2.2e-4 rad when a
/// robot spins at full speed (ω = 2·vmax/L). That is Rapier's truncation error,
/// not the shortcut's (the kinematics turn by ω·dt); the bound is it, at the top
/// speed, plus 1e-6 rad for f32.
///
/// Velocities: an impulse, which the shortcut must never skip, changes a
/// velocity by mm/s to tenths of m/s; the commanded velocity in f32 is exact to
/// about 1e-7 m/s, hence the bound of 1e-5 m/s. On contact steps both paths are
/// the same Rapier step.
///
/// Over a whole run the two paths do not stay within such a bound: robots that
/// collide are a chaotic billiard, where any difference grows at every
/// collision. The bound that holds is the one per step.
#[test]
fn the_shortcut_agrees_with_plain_rapier_on_every_free_step_of_long_runs_with_contacts() {
    let robot = sim_world::KheperaConfig::default();
    let dt = WorldConfig::default().control_period;
    let x = 2.0 * robot.max_wheel_speed / robot.axle_length * dt;
    let heading_bound = x - 4.0 * (x / 4.0).atan() + 1e-6;
    // The study's arena crowded (nearly every step a contact step), half as
    // crowded, and one robot alone with its walls.
    for (robots, arena, slots, min_free) in
        [(8, 1.0, 20, 200), (4, 1.0, 20, 1000), (1, 1.0, 20, 4000)]
    {
        let (world, moved) = audited_run(robots, arena, slots);
        let (contact, free) = world.step_counts();
        let audit = world.free_motion_audit().unwrap();
        eprintln!("{robots} robot(s): {contact} contact steps, {free} free; {audit:?}");
        assert_eq!(audit.steps, free);
        // Long runs with both kinds of step in numbers, and robots that move.
        assert!(contact >= 2000 && free >= min_free, "{contact} {free}");
        assert!(moved > (contact + free) * robots as u64 / 2, "{moved}");
        assert!(audit.max_position_error < 1e-6, "{audit:?}");
        assert!(
            audit.max_heading_error < heading_bound,
            "{audit:?} against {heading_bound}"
        );
        assert!(audit.max_velocity_change < 1e-5, "{audit:?}");
        // The audit compares something: the two paths are not the same numbers.
        assert!(audit.max_position_error > 0.0, "{audit:?}");
    }
}
