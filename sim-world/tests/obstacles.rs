//! Other robots as the study's simulator sees them (SPEC §1): a grey body reflects
//! less infra-red than the white wall the table was calibrated on, and wheels stall
//! against whatever stops the body.

use protocol::SlotId;
use sim_world::config::default_table;
use sim_world::{Pose, Wheels, World, WorldConfig};

/// The SPEC §1 table at `d`, interpolated linearly (last row beyond it): written
/// out here rather than taken from the sensor model, so that the test checks it.
fn table(d: f64) -> f64 {
    let rows = default_table();
    let last = rows[rows.len() - 1];
    if d >= last.distance {
        return last.value;
    }
    let i = rows
        .iter()
        .position(|r| r.distance > d)
        .expect("inside the table");
    let (a, b) = (rows[i - 1], rows[i]);
    a.value + (d - a.distance) / (b.distance - a.distance) * (b.value - a.value)
}

fn quiet(robots: usize) -> WorldConfig {
    let mut c = WorldConfig {
        robots,
        arena_side: 2.0,
        ..WorldConfig::default()
    };
    c.robot.sensor_noise = false;
    c
}

/// The back sensor ir8 (at x = −0.055 on the body, looking straight back) of a
/// robot facing +x in a 2 m arena, with the obstacle `gap` metres behind it: the
/// wall at x = −1 (`robot` false), or a second robot's disc with the robot at
/// the centre, where the walls are out of range (`robot` true).
fn back_reading(c: &WorldConfig, gap: f64, robot: bool) -> f64 {
    let mut c = c.clone();
    c.robots = if robot { 2 } else { 1 };
    let mut w = World::new(c, 5).unwrap();
    let at = |x| Pose {
        x,
        y: 0.0,
        theta: 0.0,
    };
    if robot {
        w.set_pose(0, at(0.0));
        w.set_pose(1, at(-0.055 - gap - 0.064));
    } else {
        w.set_pose(0, at(-1.0 + 0.055 + gap));
    }
    w.readings()[0][8]
}

fn grey(reflectance: f64) -> WorldConfig {
    let mut c = quiet(1);
    c.robot.ir_reflectance = reflectance;
    c
}

#[test]
fn another_robot_reads_as_the_white_wall_at_its_distance_over_0_632() {
    assert_eq!(WorldConfig::default().robot.ir_reflectance, 0.632);
    assert_eq!(WorldConfig::default().wall_ir_reflectance, 1.0);
    for gap in [0.005, 0.012, 0.02, 0.03, 0.045, 0.07, 0.1, 0.2, 0.3] {
        let wall = back_reading(&grey(0.632), gap, false);
        let robot = back_reading(&grey(0.632), gap, true);
        // The wall reads the table at the gap, the grey robot at gap / 0.632.
        assert!((wall - table(gap)).abs() < 1e-6, "wall at {gap}: {wall}");
        assert!(
            (robot - table(gap / 0.632)).abs() < 1e-6,
            "robot at {gap}: {robot}, expected {}",
            table(gap / 0.632)
        );
        // So the robot at `gap` reads as the wall at gap / 0.632 ...
        let far_wall = back_reading(&grey(0.632), gap / 0.632, false);
        assert!((robot - far_wall).abs() < 1e-6, "{gap}: {robot} {far_wall}");
        // ... and reads less than a wall at the same distance.
        if gap < 0.3 {
            assert!(robot < wall, "{gap}: {robot} ≥ {wall}");
        }
        // A white robot (the model before) reads as the wall at the same gap.
        let white = back_reading(&grey(1.0), gap, true);
        assert!((white - wall).abs() < 1e-6, "{gap}: {white} {wall}");
    }
    // Beyond 0.4455 · 0.632 = 0.28 m a grey robot is out of range altogether.
    assert_eq!(back_reading(&grey(0.632), 0.29, true), 7.0);
    assert!(back_reading(&grey(1.0), 0.29, true) > 7.0);
}

#[test]
fn a_darker_wall_reads_farther_too() {
    let c = WorldConfig {
        wall_ir_reflectance: 0.5,
        ..quiet(1)
    };
    assert!((back_reading(&c, 0.02, false) - table(0.04)).abs() < 1e-6);
    // The robots keep their own reflectance.
    assert!((back_reading(&c, 0.02, true) - table(0.02 / 0.632)).abs() < 1e-6);
}

/// Both ways of moving: the free-motion shortcut and Rapier on every step.
fn both(c: WorldConfig) -> [WorldConfig; 2] {
    let mut rapier_only = c.clone();
    rapier_only.free_motion_shortcut = false;
    [c, rapier_only]
}

const FULL: Wheels = Wheels {
    left: 0.25,
    right: 0.25,
};
const BACK: Wheels = Wheels {
    left: -0.25,
    right: -0.25,
};

/// A robot 0.3 m from the wall at x = +1, facing it.
fn facing_the_wall(c: WorldConfig) -> World {
    let mut w = World::new(c, 1).unwrap();
    w.begin_slot(SlotId {
        iteration: 1,
        slot: 0,
    });
    w.set_pose(
        0,
        Pose {
            x: 1.0 - 0.064 - 0.3,
            y: 0.0,
            theta: 0.0,
        },
    );
    w
}

/// The tick on which the robot first touches the wall (within 0.5 mm of it).
fn touches(w: &World) -> bool {
    w.poses()[0].x > 1.0 - 0.064 - 0.0005
}

#[test]
fn a_robot_driven_into_a_wall_has_wheels_that_stall_and_spin_up_again_when_it_backs_away() {
    for c in both(quiet(1)) {
        let shortcut = c.free_motion_shortcut;
        let mut w = facing_the_wall(c);
        // Free driving: the wheels reach full speed and read it.
        let mut contact = None;
        for k in 0..200 {
            w.step(&[FULL]);
            let m = w.wheel_speeds()[0];
            if touches(&w) {
                contact = Some(k);
                break;
            }
            if k >= 1 {
                assert_eq!((m.left, m.right), (0.25, 0.25), "tick {k}, free");
            }
        }
        let contact = contact.expect("the robot reaches the wall");
        // Within two ticks of touching, the wheels read (near) zero while the
        // command stays at full speed, and they stay there.
        for k in 0..50 {
            w.step(&[FULL]);
            let m = w.wheel_speeds()[0];
            if k >= 1 {
                assert!(
                    m.left.abs() < 0.02 && m.right.abs() < 0.02,
                    "shortcut {shortcut}: {k} ticks after the contact at tick {contact}: {m:?}"
                );
            }
        }
        // Backing away: from the stalled state the wheels accelerate at the motor's
        // limit, 7.8 m/s² × 32 ms = 0.2496 m/s a tick, so they are at −0.25 within
        // two ticks, and the robot leaves the wall.
        let stalled = w.wheel_speeds()[0].left;
        w.step(&[BACK]);
        let m = w.wheel_speeds()[0];
        let expected = (stalled - 7.8 * 0.032).max(-0.25);
        assert!(
            (m.left - expected).abs() < 1e-9 && (m.right - expected).abs() < 1e-9,
            "first tick back: {m:?}, expected {expected}"
        );
        w.step(&[BACK]);
        let m = w.wheel_speeds()[0];
        assert_eq!((m.left, m.right), (-0.25, -0.25), "second tick back");
        for _ in 0..20 {
            w.step(&[BACK]);
        }
        assert!(!touches(&w), "backed away: {:?}", w.poses()[0]);
        assert_eq!(w.wheel_speeds()[0].left, -0.25);
    }
}

#[test]
fn wheels_that_do_not_stall_keep_reading_their_state_against_the_wall() {
    // The model before SPEC §1's stalling wheels, kept as an ablation.
    let mut c = quiet(1);
    c.robot.wheels_stall = false;
    for c in both(c) {
        let mut w = facing_the_wall(c);
        for _ in 0..100 {
            w.step(&[FULL]);
        }
        assert!(touches(&w));
        assert_eq!(w.wheel_speeds()[0], FULL);
    }
}

#[test]
fn a_robot_sliding_along_a_wall_measures_the_part_of_its_motion_the_wall_leaves() {
    // Driving at 45° into the wall at x = +1: the wall stops the motion across it
    // and leaves the motion along it (the bodies have no friction), 0.25 · cos 45°
    // along the wall, of which the wheels roll the part along the heading:
    // 0.25 · cos² 45° = 0.125 m/s on both wheels.
    for c in both(quiet(1)) {
        let mut w = World::new(c, 1).unwrap();
        w.set_pose(
            0,
            Pose {
                x: 1.0 - 0.064 - 0.05,
                y: 0.0,
                theta: std::f64::consts::FRAC_PI_4,
            },
        );
        for _ in 0..60 {
            w.step(&[FULL]);
        }
        assert!(touches(&w), "{:?}", w.poses()[0]);
        let m = w.wheel_speeds()[0];
        let along = 0.25 * 0.5;
        assert!(
            (m.left - along).abs() < 0.01 && (m.right - along).abs() < 0.01,
            "{m:?}, expected about {along}"
        );
    }
}

#[test]
fn two_robots_pushing_head_on_stall_each_other() {
    for c in both(quiet(2)) {
        let mut w = World::new(c, 1).unwrap();
        let at = |x, theta| Pose { x, y: 0.0, theta };
        w.set_pose(0, at(-0.2, 0.0));
        w.set_pose(1, at(0.2, std::f64::consts::PI));
        for _ in 0..60 {
            w.step(&[FULL, FULL]);
        }
        let gap = w.poses()[1].x - w.poses()[0].x;
        assert!(gap < 2.0 * 0.064 + 0.002, "they met: {gap}");
        for m in w.wheel_speeds() {
            assert!(m.left.abs() < 0.02 && m.right.abs() < 0.02, "{m:?}");
        }
    }
}

#[test]
fn wheels_measured_where_nothing_touches_are_the_wheel_state_bit_for_bit() {
    // Rapier on every step, in free space: its velocities come back untouched,
    // so the encoders read exactly what the motors of SPEC §1 give.
    let mut c = quiet(1);
    c.free_motion_shortcut = false;
    let mut w = World::new(c, 1).unwrap();
    w.set_pose(
        0,
        Pose {
            x: -0.5,
            y: 0.0,
            theta: 0.0,
        },
    );
    let commands = [
        Wheels {
            left: 0.25,
            right: 0.1,
        },
        Wheels {
            left: -0.2,
            right: 0.25,
        },
        Wheels {
            left: 0.05,
            right: -0.05,
        },
    ];
    let mut state = Wheels::default();
    let dv = 7.8 * 0.032;
    let approach = |c: f64, t: f64| {
        if (t - c).abs() <= dv {
            t
        } else {
            c + dv.copysign(t - c)
        }
    };
    for k in 0..60 {
        let u = commands[(k / 7) % commands.len()];
        w.step(&[u]);
        state = Wheels {
            left: approach(state.left, u.left),
            right: approach(state.right, u.right),
        };
        assert_eq!(w.wheel_speeds()[0], state, "tick {k}");
    }
}

/// Sensing with the grid of a large arena gives the readings of a scan of every
/// robot, bit for bit, tick after tick: crowded swarms in large arenas (the grid
/// pays there), with dead robots still obstacles and robots taken out of the
/// arena, noise on.
#[test]
fn the_grid_of_a_large_arena_changes_no_reading() {
    use rand::{Rng, SeedableRng};
    for (robots, arena) in [(64, 4.0), (40, 3.0), (100, 6.0)] {
        let config = WorldConfig {
            robots,
            arena_side: arena,
            ..WorldConfig::default()
        };
        let mut worlds = [
            World::new(config.clone(), 9).unwrap(),
            World::new(config, 9).unwrap(),
        ];
        assert_eq!(
            worlds[0].uses_near_grid(),
            robots >= sim_world::world::NEAR_GRID_ROBOTS
        );
        worlds[0].set_near_grid(true);
        assert!(worlds[0].uses_near_grid(), "{robots} robots in {arena} m");
        worlds[1].set_near_grid(false);
        assert!(!worlds[1].uses_near_grid());
        let max = worlds[0].config().robot.max_wheel_speed;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(robots as u64);
        let mut wheels = vec![Wheels::default(); robots];
        let mut near_readings = 0u64;
        for slot in 0..2 {
            for w in &mut worlds {
                w.begin_slot(SlotId { iteration: 0, slot });
                w.set_alive(3, false);
                w.take_out(5);
            }
            for tick in 0..1500 {
                if tick % 40 == 0 {
                    for w in wheels.iter_mut() {
                        let forward = rng.random_range(-0.3..1.0) * max;
                        let turn = rng.random_range(-0.5..0.5) * max;
                        *w = Wheels {
                            left: forward - turn,
                            right: forward + turn,
                        };
                    }
                }
                let a = worlds[0].step(&wheels).to_vec();
                let b = worlds[1].step(&wheels).to_vec();
                assert_eq!(a, b, "{robots} robots, slot {slot}, tick {tick}");
                near_readings += a.iter().flatten().filter(|v| **v > 100.0).count() as u64;
            }
            assert_eq!(worlds[0].poses(), worlds[1].poses());
        }
        // The test must see robots near each other and near walls.
        assert!(near_readings > 10_000, "{robots} robots: {near_readings}");
    }
}
