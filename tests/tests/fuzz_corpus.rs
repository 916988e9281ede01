//! The fuzz corpus (`fuzz/corpus/<target>/`, found by libFuzzer and minimised
//! with `cargo fuzz cmin`), replayed on stable: every input of every target
//! through the same checks the fuzz targets run (`fuzz/src/checks.rs`,
//! included here), plus the valid messages the corpus grew from.

#[path = "../../fuzz/src/checks.rs"]
#[allow(dead_code)]
mod checks;

use std::path::PathBuf;

fn corpus() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus")
}

#[test]
fn every_input_of_the_fuzz_corpus_is_refused_or_accepted_without_a_panic() {
    for (name, check) in checks::TARGETS {
        let dir = corpus().join(name);
        let mut inputs = 0;
        for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let path = entry.unwrap().path();
            let bytes = std::fs::read(&path).unwrap();
            let outcome = std::panic::catch_unwind(|| check(&bytes));
            assert!(
                outcome.is_ok(),
                "{name}: {} fails its check",
                path.display()
            );
            inputs += 1;
        }
        assert!(inputs > 0, "the corpus of {name} is empty");
    }
}

#[test]
fn a_hostile_length_prefix_is_refused_not_allocated() {
    // A frame that claims a 2^45-byte string: without the codec's size limit
    // the decoder would try to allocate it and abort the process.
    let mut frame = protocol::PROTOCOL_VERSION.to_le_bytes().to_vec();
    frame.push(253); // the run name's length: a u64 varint follows
    frame.extend_from_slice(&(1u64 << 45).to_le_bytes());
    assert!(protocol::decode::<protocol::Experiment>(&frame).is_err());
    for (_, check) in checks::TARGETS {
        check(&frame);
    }
}

/// The valid messages the corpus grows from (`cargo test -p e2e --test
/// fuzz_corpus -- --ignored` writes them into `fuzz/corpus/`).
fn seeds() -> Vec<(&'static str, Vec<u8>)> {
    use protocol::telemetry::*;
    use protocol::*;
    let slot = Some(SlotId {
        iteration: 2,
        slot: 1,
    });
    let obs = Observation {
        tick: 42,
        robot: 3,
        epoch: 7,
        slot,
        readings: [0.0, 10.0, 4095.0, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5],
        wheel_speeds: [0.1, -0.2],
        pausing: false,
        records: Vec::new(),
        joined: Vec::new(),
        hears: Vec::new(),
    };
    let cmd = Command {
        tick: 42,
        robot: 3,
        left: 0.25,
        right: -0.25,
        intent: Intent::Drive,
        records: 0,
    };
    let best = ParticleBest {
        iteration: 2,
        from: 0,
        seq: 0,
        epoch: 0,
        particle: 5,
        position: vec![0.5; 24],
        fitness: 0.25,
        evaluations: 2,
    };
    let state = ParticleState {
        iteration: 2,
        from: 0,
        seq: 0,
        holder: 0,
        epoch: 0,
        particle: 5,
        position: vec![0.5; 24],
        velocity: vec![-0.1; 24],
        best_position: vec![0.25; 24],
        best_fitness: 0.5,
        best_evaluations: 1,
        evaluations: 4,
    };
    let report = IterationReport {
        robot: 1,
        iteration: 2,
        evaluations: 6,
        since: 0,
        particles: vec![ParticleSummary {
            particle: 3,
            best_fitness: 0.5,
            best_evaluations: 2,
            evaluations: 6,
            handed_back: false,
        }],
    };
    let fin = FinalReport {
        robot: 1,
        best_particle: 3,
        best_fitness: 0.5,
        best_evaluations: 2,
        best_weights: vec![0.1; 24],
        final_fitness: vec![0.4, 0.6],
        particles: vec![3, 4, 5],
        evaluations: 12,
        bests_used: 4,
        dropped: 0,
        timing: Some(TickTiming {
            period_s: 0.032,
            ticks: 100,
            ..TickTiming::default()
        }),
        schedule: Default::default(),
        rejoined: None,
    };
    let history = History {
        robot: 1,
        reports: vec![report.clone()],
        final_report: Some(fin.clone()),
        outages: vec![Outage {
            iteration: 2,
            seconds: 1.5,
        }],
    };
    let experiment = Experiment {
        run: checks::RUN.into(),
        seed: 1,
        robots: 8,
        limits: checks::limits(),
        eval_ticks: 625,
        final_evaluations: 40,
        final_ticks: 938,
        world: "arena_side = 1.0\n".into(),
        agent: "max_wheel_speed = 0.25\n".into(),
        coordinator: String::new(),
        radio_range_m: None,
    };
    let arena = Arena {
        v: TELEMETRY_VERSION,
        tick: 3,
        sim_time_s: 0.096,
        arena_side_m: 1.0,
        robot_radius_m: 0.064,
        sensor_range_m: 0.25,
        sensors: vec![SensorMount {
            x: 0.05,
            y: 0.01,
            direction_deg: 13.3,
        }],
        robots: vec![RobotView {
            id: 0,
            x: 0.1,
            y: -0.1,
            heading: 1.0,
            wheels: [0.1, 0.1],
            ir: vec![0.0; 9],
            alive: true,
            away: false,
            hears: Vec::new(),
        }],
        radio_range_m: None,
    };
    // The receive target: a kind byte, an id byte, then the payload.
    let on = |kind: u8, id: u8, bytes: Vec<u8>| [vec![kind, id], bytes].concat();
    vec![
        ("decode_observation", encode(&obs)),
        ("decode_command", encode(&cmd)),
        ("decode_best", encode(&best)),
        ("decode_state", encode(&state)),
        ("decode_report", encode(&report)),
        ("decode_final", encode(&fin)),
        ("decode_history", encode(&history)),
        (
            "decode_collected",
            encode(&Collected {
                robots: vec![0, 2, 5],
            }),
        ),
        ("decode_experiment", encode(&experiment)),
        ("telemetry_json", to_json(&arena)),
        (
            "telemetry_json",
            to_json(&FaultEvent {
                v: TELEMETRY_VERSION,
                source: "world".into(),
                kind: "agent_lost".into(),
                robot: Some(2),
                detail: "agent 2 lost".into(),
            }),
        ),
        ("receive", on(0, 3, encode(&obs))),
        ("receive", on(1, 3, encode(&cmd))),
        ("receive", on(2, 5, encode(&best))),
        ("receive", on(3, 5, encode(&state))),
        ("receive", on(4, 1, encode(&report))),
        ("receive", on(5, 1, encode(&fin))),
        ("receive", on(6, 1, encode(&history))),
        ("receive", on(8, 0, encode(&experiment))),
        (
            "receive",
            on(
                9,
                2,
                encode(&Leaving {
                    robot: 2,
                    seq: 40,
                    tick: 37_500,
                    particles: vec![6, 7, 8],
                }),
            ),
        ),
        (
            "receive",
            on(
                10,
                2,
                encode(&Joining {
                    robot: 2,
                    epoch: 17,
                    at_tick: 0,
                    body: "sim".into(),
                    dim: 24,
                }),
            ),
        ),
    ]
}

#[test]
fn the_seeds_are_accepted_where_they_belong() {
    let limits = checks::limits();
    for (name, bytes) in seeds() {
        checks::check(name)(&bytes);
        if name == "receive" {
            // A valid message on its own key is accepted (the check would pass
            // on a refusal too, so this says the seeds reach the deep paths).
            let key = match bytes[0] {
                0 => protocol::keys::observation(checks::RUN, 3),
                1 => protocol::keys::command(checks::RUN, 3),
                _ => continue,
            };
            let ok = match bytes[0] {
                0 => protocol::receive::<protocol::Observation>(
                    checks::RUN,
                    &key,
                    &bytes[2..],
                    &limits,
                )
                .is_ok(),
                _ => {
                    protocol::receive::<protocol::Command>(checks::RUN, &key, &bytes[2..], &limits)
                        .is_ok()
                }
            };
            assert!(ok, "a valid seed was refused");
        }
    }
}

#[test]
#[ignore = "writes the seed inputs into fuzz/corpus/ (run once before fuzzing)"]
fn write_the_seed_corpus() {
    for (i, (name, bytes)) in seeds().into_iter().enumerate() {
        let dir = corpus().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(format!("seed-{i}")), bytes).unwrap();
    }
}
