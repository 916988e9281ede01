//! What every fuzz target checks, shared by the targets of this crate
//! (`fuzz_targets/*.rs`, one per decoder and one for the whole receive path)
//! and by the corpus replay test of the main workspace
//! (`tests/tests/fuzz_corpus.rs` includes this file), which runs on stable.
//!
//! Each check feeds arbitrary bytes to the code a peer's message goes through
//! and panics only on a real fault: a decoded message that does not encode back
//! to a message that decodes the same, or an accepted message that breaks the
//! limits or came on another robot's or particle's key.

use protocol::keys;
use protocol::telemetry;
use protocol::{
    decode, encode, receive, receive_experiment, Collected, Command, Experiment, FinalReport,
    History, IterationReport, Joining, LeaveRequest, Leaving, Limits, Message, Observation,
    ParticleBest, ParticleState, Validate,
};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// The run every key of the checks belongs to.
pub const RUN: &str = "fuzz";

/// The limits messages are checked against (the limited-time experiment's).
pub fn limits() -> Limits {
    Limits {
        robots: 8,
        population: 24,
        dim: 24,
        iterations: 30,
        max_wheel_speed: 0.25,
    }
}

/// A check of arbitrary bytes: it panics only on a real fault.
pub type Check = fn(&[u8]);

/// Every target: its name (the folder of its corpus) and its check.
pub const TARGETS: &[(&str, Check)] = &[
    ("decode_observation", |b| roundtrip::<Observation>(b)),
    ("decode_command", |b| roundtrip::<Command>(b)),
    ("decode_best", |b| roundtrip::<ParticleBest>(b)),
    ("decode_state", |b| roundtrip::<ParticleState>(b)),
    ("decode_report", |b| roundtrip::<IterationReport>(b)),
    ("decode_final", |b| roundtrip::<FinalReport>(b)),
    ("decode_history", |b| roundtrip::<History>(b)),
    ("decode_collected", |b| roundtrip::<Collected>(b)),
    ("decode_experiment", |b| roundtrip::<Experiment>(b)),
    ("telemetry_json", telemetry_json),
    ("receive", receive_path),
];

/// The check of target `name`.
pub fn check(name: &str) -> Check {
    TARGETS
        .iter()
        .find(|(n, _)| *n == name)
        .unwrap_or_else(|| panic!("no fuzz target {name}"))
        .1
}

/// Decodes `bytes` as a `T`; a message that decodes must encode to bytes that
/// decode to a message encoding the same again (bytes are compared, so that a
/// NaN, which the validation refuses later, compares equal to itself).
pub fn roundtrip<T: Serialize + DeserializeOwned>(bytes: &[u8]) {
    if let Ok(m) = decode::<T>(bytes) {
        let once = encode(&m);
        let again: T = decode(&once).expect("an encoded message decodes");
        assert_eq!(
            encode(&again),
            once,
            "a message does not survive a round trip"
        );
    }
}

/// The telemetry decoders of `coordinator view` and of outside clients: JSON of
/// any shape, refused or accepted, never a panic; an accepted one re-encodes.
pub fn telemetry_json(bytes: &[u8]) {
    fn one<T: Serialize + DeserializeOwned>(bytes: &[u8]) {
        if let Ok(m) = telemetry::from_json::<T>(bytes) {
            let again: T =
                telemetry::from_json(&telemetry::to_json(&m)).expect("encoded telemetry decodes");
            assert_eq!(telemetry::to_json(&again), telemetry::to_json(&m));
        }
    }
    one::<telemetry::Arena>(bytes);
    one::<telemetry::AgentStatus>(bytes);
    one::<telemetry::CurveRow>(bytes);
    one::<telemetry::FaultEvent>(bytes);
}

/// The whole receive path of a process: the first two bytes pick the key a
/// peer put the rest on (its kind and an id, in range or not), the rest is the
/// payload. What `receive` accepts must be valid and be that key's own.
pub fn receive_path(data: &[u8]) {
    let [kind, id, payload @ ..] = data else {
        return;
    };
    let robot = (*id % 12) as u16; // 8 robots: some ids out of range
    let particle = (*id % 30) as u32; // 24 particles
    let key = match kind % 12 {
        0 => keys::observation(RUN, robot),
        1 => keys::command(RUN, robot),
        2 => keys::best(RUN, particle),
        3 => keys::state(RUN, particle),
        4 => keys::report(RUN, robot),
        5 => keys::final_report(RUN, robot),
        6 => keys::history(RUN, robot),
        7 => keys::collected(RUN),
        9 => keys::leave(RUN, robot),
        10 => keys::join(RUN, robot),
        11 => keys::leave_request(RUN, robot),
        _ => keys::config(RUN),
    };
    let limits = limits();
    match kind % 12 {
        0 => accepted::<Observation>(&key, payload, &limits),
        1 => accepted::<Command>(&key, payload, &limits),
        2 => accepted::<ParticleBest>(&key, payload, &limits),
        3 => accepted::<ParticleState>(&key, payload, &limits),
        4 => accepted::<IterationReport>(&key, payload, &limits),
        5 => accepted::<FinalReport>(&key, payload, &limits),
        6 => accepted::<History>(&key, payload, &limits),
        7 => accepted::<Collected>(&key, payload, &limits),
        9 => accepted::<Leaving>(&key, payload, &limits),
        10 => accepted::<Joining>(&key, payload, &limits),
        11 => accepted::<LeaveRequest>(&key, payload, &limits),
        _ => {
            if let Ok(e) = receive_experiment(RUN, &key, payload) {
                assert!(e.validate(&e.limits).is_ok());
                assert_eq!(e.run, RUN);
            }
        }
    }
}

fn accepted<T: Message>(key: &str, payload: &[u8], limits: &Limits) {
    if let Ok(m) = receive::<T>(RUN, key, payload, limits) {
        assert!(
            m.validate(limits).is_ok(),
            "an accepted message breaks the limits"
        );
        assert_eq!(
            Some(m.key()),
            keys::parse(RUN, key),
            "an accepted message came on another's key"
        );
    }
}
