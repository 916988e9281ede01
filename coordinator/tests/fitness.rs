//! The fitness of SPEC §4 through the whole model: a controller in the world, its
//! wheels under the motor model, the fitness from the measured speeds, and the
//! learning test that the learned robot really moves.

use coordinator::run::behaviour::behaviour_of;
use coordinator::run::local::{run_learning, LocalOptions, Silent};
use coordinator::RunConfig;
use protocol::SlotId;
use robot_agent::{Evaluation, FitnessConfig, SpeedSource, WEIGHTS};
use sim_world::{Pose, Wheels, World, WorldConfig};

/// A real controller that flips between ±max every tick: a strong negative
/// recurrent weight on each neuron, a bias that starts it forward.
fn oscillator() -> [f64; WEIGHTS] {
    let mut w = [0.0; WEIGHTS];
    for neuron in 0..2 {
        w[neuron * 12 + 9] = 60.0; // bias
        w[neuron * 12 + 10] = -100.0; // recurrent
    }
    w
}

/// Both neurons saturated forward: straight at top speed.
fn straight() -> [f64; WEIGHTS] {
    let mut w = [0.0; WEIGHTS];
    w[9] = 50.0;
    w[12 + 9] = 50.0;
    w
}

/// One robot alone in the middle of an 8 m arena (nothing within sensor range for
/// the whole evaluation) runs `weights` for `seconds`; returns the fitness and
/// the commands sent.
fn evaluate(weights: &[f64], source: SpeedSource, seconds: f64) -> (f64, Vec<(f64, f64)>) {
    let config = WorldConfig {
        arena_side: 8.0,
        ..WorldConfig::default()
    };
    let ticks = config.ticks_for(seconds);
    let mut world = World::new(config, 3).unwrap();
    world.begin_slot(SlotId {
        iteration: 1,
        slot: 0,
    });
    world.set_pose(
        0,
        Pose {
            x: -1.0,
            y: 0.0,
            theta: 0.0,
        },
    );
    let fitness = FitnessConfig {
        speed_source: source,
        ..FitnessConfig::default()
    };
    let mut e = Evaluation::new(weights, 0.25, fitness);
    let mut sent = Vec::new();
    for _ in 0..ticks {
        let m = world.wheel_speeds()[0];
        let readings = world.readings()[0];
        let (left, right) = e.tick(&readings, [m.left, m.right]);
        sent.push((left, right));
        world.step(&[Wheels { left, right }]);
    }
    (e.fitness(), sent)
}

#[test]
fn an_oscillation_in_place_scores_about_half_measured_and_nearly_one_commanded() {
    let (measured, sent) = evaluate(&oscillator(), SpeedSource::Measured, 10.0);
    // It is the period-2 ±max sequence.
    for (k, (l, r)) in sent.iter().enumerate() {
        let want = if k % 2 == 0 { 0.25 } else { -0.25 };
        assert!(
            (l - want).abs() < 1e-3 && (r - want).abs() < 1e-3,
            "tick {k}: {l} {r}"
        );
    }
    let (commanded, _) = evaluate(&oscillator(), SpeedSource::Commanded, 10.0);
    assert!(measured <= 0.55, "measured {measured}");
    assert!(commanded > 0.85, "commanded {commanded}");
}

#[test]
fn straight_full_speed_driving_far_from_walls_scores_the_same_under_both() {
    let (measured, _) = evaluate(&straight(), SpeedSource::Measured, 10.0);
    let (commanded, _) = evaluate(&straight(), SpeedSource::Commanded, 10.0);
    assert!(commanded > 0.98, "{commanded}");
    // Only the first tick differs: the wheels start at rest.
    assert!(
        (measured - commanded).abs() < 2.0 / 312.0,
        "{measured} vs {commanded}"
    );
}

/// The CI-sized learning run of the issue on motors: 1 robot, Np 10, Ni 8, te 20 s.
fn small_learning_run(seed: u64, fitness: FitnessConfig, acceleration: f64) -> RunConfig {
    let mut c = RunConfig {
        seed,
        robots: 1,
        eval_span_s: 20.0,
        final_evaluations: 10,
        final_span_s: 30.0,
        fitness,
        ..RunConfig::default()
    };
    c.pso.population = 10;
    c.pso.iterations = 8;
    c.world.robot.max_wheel_acceleration = acceleration;
    c.validate().unwrap();
    c
}

fn learned_displacement(config: &RunConfig) -> (f64, f64) {
    let options = LocalOptions {
        threads: 2,
        record_final_trajectories: true,
    };
    let result = run_learning(config, &options, &Silent);
    let m = behaviour_of(&result, 1.0).measures;
    let mean = result.final_fitness.iter().sum::<f64>() / result.final_fitness.len() as f64;
    (m.displacement_1s_m, mean)
}

#[test]
fn a_small_learning_run_learns_a_controller_that_moves() {
    for seed in [1, 2, 3] {
        let c = small_learning_run(seed, FitnessConfig::default(), 7.8);
        let (displacement, fitness) = learned_displacement(&c);
        eprintln!(
            "seed {seed}: displacement {displacement:.4} m over 1 s, final fitness {fitness:.4}"
        );
        assert!(
            displacement > 0.05,
            "seed {seed}: the learned robot moves {displacement} m per second (final fitness {fitness})"
        );
    }
}

/// Not a check: what the same small run learns with the old model (commanded
/// speeds, instant wheels), for comparison. `cargo test -p coordinator --test
/// fitness -- --ignored --nocapture` prints it.
#[test]
#[ignore]
fn print_the_small_learning_run_under_the_old_model() {
    let old = FitnessConfig {
        speed_source: SpeedSource::Commanded,
        ..FitnessConfig::default()
    };
    for seed in [1, 2, 3] {
        let (d, f) = learned_displacement(&small_learning_run(seed, old, 1e12));
        eprintln!("old model, seed {seed}: displacement {d:.4} m over 1 s, final fitness {f:.4}");
    }
}

#[test]
fn the_old_model_learns_to_jitter_in_place_and_the_measures_catch_it() {
    // The limited-time experiment with one robot (Np 24, Ni 30, te 20 s, Nre 1).
    let limited = |fitness: FitnessConfig, acceleration: f64| {
        let mut c = RunConfig {
            robots: 1,
            eval_span_s: 20.0,
            final_evaluations: 10,
            fitness,
            ..RunConfig::default()
        };
        c.pso.population = 24;
        c.pso.iterations = 30;
        c.world.robot.max_wheel_acceleration = acceleration;
        c.validate().unwrap();
        c
    };
    let old = FitnessConfig {
        speed_source: SpeedSource::Commanded,
        ..FitnessConfig::default()
    };
    let (still, faked) = learned_displacement(&limited(old, 1e12));
    assert!(
        still < 0.02 && faked > 0.7,
        "commanded speeds and instant wheels: {still} m per second, fitness {faked}"
    );
    let (moving, fitness) = learned_displacement(&limited(FitnessConfig::default(), 7.8));
    assert!(
        moving > 0.1,
        "measured speeds and motors: {moving} m per second, fitness {fitness}"
    );
}
