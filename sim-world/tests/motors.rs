//! The motor model of SPEC §1 (Motors and wheel encoders) against closed forms:
//! each wheel follows its command with a bounded acceleration, the robot moves
//! with its wheels' speeds, and the wheels are at rest after every placement.

use protocol::SlotId;
use sim_world::{Pose, Wheels, World, WorldConfig};

const DT: f64 = 0.032;

fn config(acceleration: f64, shortcut: bool) -> WorldConfig {
    let mut c = WorldConfig {
        arena_side: 4.0,
        free_motion_shortcut: shortcut,
        ..WorldConfig::default()
    };
    c.robot.sensor_noise = false;
    c.robot.max_wheel_acceleration = acceleration;
    c
}

fn at_centre(c: WorldConfig) -> World {
    let mut w = World::new(c, 1).unwrap();
    w.set_pose(
        0,
        Pose {
            x: -1.0,
            y: 0.0,
            theta: 0.0,
        },
    );
    w
}

fn both_paths(acceleration: f64) -> [World; 2] {
    [
        at_centre(config(acceleration, true)),
        at_centre(config(acceleration, false)),
    ]
}

#[test]
fn a_step_command_reaches_top_speed_after_ceil_max_over_a_dt_ticks() {
    // a · dt = 0.032 m/s per tick: 0.25 m/s after ⌈0.25 / 0.032⌉ = 8 ticks; the
    // default 7.8 m/s² gets there in ⌈0.25 / 0.2496⌉ = 2.
    for (a, ticks) in [(1.0, 8usize), (7.8, 2), (2.5, 4)] {
        let expected = (0.25 / (a * DT)).ceil() as usize;
        assert_eq!(expected, ticks, "closed form for a = {a}");
        for mut w in both_paths(a) {
            let full = [Wheels {
                left: 0.25,
                right: 0.25,
            }];
            let mut travelled = 0.0;
            for k in 1..=ticks + 3 {
                w.step(&full);
                let m = w.wheel_speeds()[0];
                let want = (k as f64 * a * DT).min(0.25);
                assert!(
                    (m.left - want).abs() < 1e-12 && (m.right - want).abs() < 1e-12,
                    "a = {a}, tick {k}: {m:?}, expected {want}"
                );
                if k < ticks {
                    assert!(m.left < 0.25, "top speed before tick {ticks}");
                }
                travelled += want * DT;
            }
            // The robot moved with the wheels, not with the command.
            let x = w.poses()[0].x + 1.0;
            assert!(
                (x - travelled).abs() < 1e-5,
                "a = {a}: moved {x}, wheels integrate to {travelled}"
            );
            if a < 5.0 {
                // Slow motors lag well behind an instant wheel (27 mm at 1 m/s²).
                assert!(x < (ticks + 3) as f64 * 0.25 * DT - 0.005, "a = {a}: {x}");
            }
        }
    }
}

#[test]
fn a_period_two_full_speed_command_keeps_each_wheel_between_zero_and_max() {
    for mut w in both_paths(7.8) {
        let mut lowest = f64::INFINITY;
        let mut highest = f64::NEG_INFINITY;
        for k in 0..400 {
            let s = if k % 2 == 0 { 0.25 } else { -0.25 };
            w.step(&[Wheels { left: s, right: s }]);
            let m = w.wheel_speeds()[0];
            assert_eq!(m.left, m.right);
            lowest = lowest.min(m.left);
            highest = highest.max(m.left);
            assert!(m.left >= 0.0 && m.left <= 0.25, "tick {k}: {m:?}");
        }
        // From rest the wheels swing between 0 and a · dt = 0.2496 m/s, so the robot
        // creeps forward at half speed instead of standing still.
        assert_eq!(lowest, 0.0);
        assert!((highest - 7.8 * DT).abs() < 1e-12, "{highest}");
        let x = w.poses()[0].x + 1.0;
        assert!(
            (x - 200.0 * 7.8 * DT * DT).abs() < 1e-4,
            "moved {x} m in 400 ticks"
        );
    }
}

#[test]
fn the_wheels_turn_the_robot_as_they_spin_up() {
    // Opposite commands: the heading follows ω = (r − l)/L of the wheel speeds.
    for mut w in both_paths(1.0) {
        let spin = [Wheels {
            left: -0.1,
            right: 0.1,
        }];
        let mut theta = 0.0;
        for k in 1..=10 {
            w.step(&spin);
            let v = (k as f64 * 1.0 * DT).min(0.1);
            theta += 2.0 * v / 0.0916 * DT;
        }
        let p = w.poses()[0];
        assert!((p.theta - theta).abs() < 1e-4, "{} vs {theta}", p.theta);
    }
}

#[test]
fn every_placement_stops_the_wheels() {
    let mut w = World::new(
        WorldConfig {
            robots: 2,
            ..config(7.8, true)
        },
        4,
    )
    .unwrap();
    let go = Wheels {
        left: 0.2,
        right: 0.25,
    };
    let moving = |w: &World, r: usize| w.wheel_speeds()[r] != Wheels::default();
    w.step(&[go, go]);
    assert!(moving(&w, 0) && moving(&w, 1));
    w.begin_slot(SlotId {
        iteration: 1,
        slot: 0,
    });
    assert!(!moving(&w, 0) && !moving(&w, 1), "begin_slot");
    w.step(&[go, go]);
    w.place_randomly(
        1,
        SlotId {
            iteration: 1,
            slot: 1,
        },
    );
    assert!(moving(&w, 0) && !moving(&w, 1), "place_randomly");
    w.set_pose(0, Pose::default());
    assert!(!moving(&w, 0), "set_pose");
    // A dead robot's wheels stop too.
    w.step(&[go, go]);
    w.set_alive(1, false);
    assert!(!moving(&w, 1));
    w.step(&[go, go]);
    assert!(!moving(&w, 1), "a dead robot does not drive");
}

#[test]
fn a_very_large_acceleration_gives_back_instant_wheels() {
    let mut w = at_centre(config(1e12, true));
    for (l, r) in [
        (0.25, -0.25),
        (0.1, 0.2),
        (-0.25, 0.25),
        (0.3, -0.4),
        (0.0, 0.0),
    ] {
        w.step(&[Wheels { left: l, right: r }]);
        let m = w.wheel_speeds()[0];
        assert_eq!(
            (m.left, m.right),
            (f64::clamp(l, -0.25, 0.25), f64::clamp(r, -0.25, 0.25))
        );
    }
}

#[test]
fn the_first_readings_after_a_placement_come_with_wheels_at_rest() {
    let mut w = World::new(config(7.8, true), 9).unwrap();
    w.step(&[Wheels {
        left: 0.25,
        right: 0.25,
    }]);
    w.begin_slot(SlotId {
        iteration: 2,
        slot: 0,
    });
    assert_eq!(w.wheel_speeds(), &[Wheels::default()]);
}
