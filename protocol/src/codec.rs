//! The one encode/decode pair. Call sites never name the codec, so bincode can be
//! swapped here alone.
//!
//! Wire format: a little-endian `u16` protocol version, then the bincode (standard
//! configuration) encoding of the message. Decoding rejects another version, a
//! message larger than [`MAX_MESSAGE_BYTES`], and trailing bytes.

use serde::{de::DeserializeOwned, Serialize};

/// Version of the wire format; bump it on any change of a message type.
pub const PROTOCOL_VERSION: u16 = 6;

/// Upper bound on a decoded message, so hostile input cannot make us allocate much.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

/// Why bytes could not be turned into a message.
#[derive(Debug, Clone, thiserror::Error, PartialEq, Eq)]
pub enum DecodeError {
    /// Fewer than the two version bytes.
    #[error("message too short to hold a version ({0} bytes)")]
    TooShort(usize),
    /// Another protocol version.
    #[error("protocol version {found}, expected {expected}")]
    Version {
        /// Version in the message.
        found: u16,
        /// Version this build speaks.
        expected: u16,
    },
    /// The body is not a valid encoding of the expected type.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// The body decoded but bytes were left over.
    #[error("{0} trailing bytes after the message")]
    TrailingBytes(usize),
}

/// Encodes a message with the version header.
pub fn encode<T: Serialize>(message: &T) -> Vec<u8> {
    let mut out = PROTOCOL_VERSION.to_le_bytes().to_vec();
    let body = bincode::serde::encode_to_vec(message, config())
        .expect("protocol messages are plain data and always encode");
    out.extend_from_slice(&body);
    out
}

/// Decodes a message, checking version, size and trailing bytes.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    if bytes.len() < 2 {
        return Err(DecodeError::TooShort(bytes.len()));
    }
    let found = u16::from_le_bytes([bytes[0], bytes[1]]);
    if found != PROTOCOL_VERSION {
        return Err(DecodeError::Version {
            found,
            expected: PROTOCOL_VERSION,
        });
    }
    let body = &bytes[2..];
    let (message, used) = bincode::serde::decode_from_slice(body, config())
        .map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if used != body.len() {
        return Err(DecodeError::TrailingBytes(body.len() - used));
    }
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::*;
    use proptest::prelude::*;

    fn finite() -> impl Strategy<Value = f64> {
        prop::num::f64::ANY
    }

    fn vec24() -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec(finite(), 0..30)
    }

    fn round_trips<T>(m: T)
    where
        T: Serialize + DeserializeOwned + std::fmt::Debug + PartialEq,
    {
        let bytes = encode(&m);
        let back: T = decode(&bytes).expect("decodes");
        // Compare the re-encoding: NaN != NaN, but bytes are equal.
        assert_eq!(encode(&back), bytes);
    }

    proptest! {
        #[test]
        fn observations_round_trip(tick: u64, robot: u16, epoch: u64, r in prop::array::uniform9(finite()),
                                   w in prop::array::uniform2(finite()),
                                   slot in prop::option::of((any::<u32>(), any::<u32>())),
                                   pausing: bool, records in prop::collection::vec(any::<u32>(), 0..9)) {
            round_trips(Observation { tick, robot, epoch, readings: r, wheel_speeds: w,
                slot: slot.map(|(iteration, slot)| SlotId { iteration, slot }), pausing, records , joined: Vec::new(), hears: Vec::new()});
        }

        #[test]
        fn commands_round_trip(tick: u64, robot: u16, left in finite(), right in finite(),
                               which in 0u8..5, iteration: u32, slot: u32, records: u32) {
            let s = SlotId { iteration, slot };
            let intent = match which {
                0 => Intent::Drive,
                1 => Intent::Place(s),
                2 => Intent::Wait { next: s },
                3 => Intent::Start(s),
                _ => Intent::Done,
            };
            round_trips(Command { tick, robot, left, right, intent, records });
        }

        #[test]
        fn final_reports_round_trip(robot: u16, best_particle: u32, best_fitness in finite(),
                                    best_evaluations: u32, best_weights in vec24(), final_fitness in vec24(),
                                    particles in prop::collection::vec(any::<u32>(), 0..10),
                                    evaluations: u64, bests_used: u64, dropped: u64, timed: bool,
                                    late in finite(), ticks: u64,
                                    staleness in prop::collection::vec(any::<u64>(), 0..5)) {
            let timing = timed.then_some(crate::TickTiming { period_s: 0.032, ticks, mean_late_s: late,
                max_late_s: late, over_period: ticks / 2, skipped: 1, bus_errors: 2, recovery_ticks: 3 });
            let schedule = crate::ScheduleStats { learning_ticks: ticks, idle_ticks: ticks / 3,
                pause_ticks: ticks / 5, staleness, moves: ticks / 7, neighbourhood_sum: ticks / 2,
                records_counted: ticks / 11, records_heard: ticks / 13 };
            round_trips(FinalReport { robot, best_particle, best_fitness, best_evaluations, best_weights,
                final_fitness, particles, evaluations, bests_used, dropped, timing, schedule , rejoined: None});
        }

        #[test]
        fn experiments_round_trip(run in ".{0,20}", seed: u64, robots: u16, population: u32, dim: usize,
                                  iterations: u32, speed in finite(), eval_ticks: u64, final_evaluations: u32,
                                  final_ticks: u64, world in ".{0,100}", agent in ".{0,100}",
                                  coordinator in ".{0,100}") {
            let limits = Limits { robots, population, dim, iterations, max_wheel_speed: speed };
            round_trips(Experiment { run, seed, robots, limits, eval_ticks, final_evaluations,
                                     final_ticks, world, agent, coordinator, radio_range_m: None });
        }

        #[test]
        fn histories_round_trip(robot: u16, its in prop::collection::vec((any::<u16>(), any::<u32>(), any::<u64>()), 0..5),
                                outages in prop::collection::vec((any::<u32>(), finite()), 0..4),
                                with_final: bool, best in vec24()) {
            let reports = its.into_iter().map(|(robot, iteration, evaluations)| IterationReport {
                robot, iteration, evaluations, since: 0,
                particles: vec![ParticleSummary { particle: iteration, best_fitness: 0.5, best_evaluations: 2, evaluations: 3, handed_back: false }],
            }).collect();
            let final_report = with_final.then(|| FinalReport { robot, best_particle: 3, best_fitness: 0.7,
                best_evaluations: 4, best_weights: best.clone(), final_fitness: best, particles: vec![1, 2],
                evaluations: 9, bests_used: 4, dropped: 1, timing: None,
                schedule: Default::default() ,
                rejoined: None});
            let outages = outages.into_iter().map(|(iteration, seconds)| Outage { iteration, seconds }).collect();
            round_trips(History { robot, reports, final_report, outages });
        }

        #[test]
        fn collected_round_trips(robots in prop::collection::vec(any::<u16>(), 0..20)) {
            round_trips(Collected { robots });
        }

        #[test]
        fn bests_round_trip(iteration: u32, particle: u32, position in vec24(),
                            fitness in finite(), evaluations: u32, from: u16, seq: u32) {
            round_trips(ParticleBest { iteration, from, seq, epoch: 0, particle, position, fitness, evaluations });
        }

        #[test]
        fn states_round_trip(iteration: u32, particle: u32, position in vec24(), velocity in vec24(),
                             best_position in vec24(), best_fitness in finite(), best_evaluations: u32, evaluations: u32) {
            round_trips(ParticleState { iteration, from: 0, seq: 0, holder: 0, epoch: 0, particle, position, velocity, best_position,
                                        best_fitness, best_evaluations, evaluations });
        }

        #[test]
        fn reports_round_trip(robot: u16, iteration: u32, evaluations: u64,
                              ps in prop::collection::vec((any::<u32>(), finite(), any::<u32>(), any::<u32>(), any::<bool>()), 0..10)) {
            round_trips(IterationReport { robot, iteration, evaluations, since: 0,
                particles: ps.into_iter().map(|(particle, best_fitness, best_evaluations, evaluations, handed_back)|
                    ParticleSummary { particle, best_fitness, best_evaluations, evaluations, handed_back }).collect() });
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
            let _ = decode::<ParticleState>(&bytes);
            let _ = decode::<Observation>(&bytes);
            let _ = decode::<Command>(&bytes);
        }
    }

    #[test]
    fn wrong_version_is_rejected() {
        let mut bytes = encode(&Observation {
            tick: 1,
            robot: 0,
            epoch: 0,
            slot: None,
            readings: [0.0; 9],
            wheel_speeds: [0.0; 2],
            pausing: false,
            records: Vec::new(),
            joined: Vec::new(),
            hears: Vec::new(),
        });
        bytes[0] ^= 0xff;
        assert!(matches!(
            decode::<Observation>(&bytes),
            Err(DecodeError::Version { .. })
        ));
    }

    #[test]
    fn trailing_bytes_are_rejected() {
        let mut bytes = encode(&Observation {
            tick: 1,
            robot: 0,
            epoch: 0,
            slot: None,
            readings: [0.0; 9],
            wheel_speeds: [0.0; 2],
            pausing: false,
            records: Vec::new(),
            joined: Vec::new(),
            hears: Vec::new(),
        });
        bytes.push(0);
        assert_eq!(
            decode::<Observation>(&bytes),
            Err(DecodeError::TrailingBytes(1))
        );
    }

    #[test]
    fn truncated_bytes_are_rejected() {
        let bytes = encode(&Observation {
            tick: 1,
            robot: 0,
            epoch: 0,
            slot: None,
            readings: [1.0; 9],
            wheel_speeds: [0.1, -0.1],
            pausing: false,
            records: Vec::new(),
            joined: Vec::new(),
            hears: Vec::new(),
        });
        assert!(matches!(
            decode::<Observation>(&bytes[..bytes.len() - 3]),
            Err(DecodeError::Malformed(_))
        ));
        assert_eq!(
            decode::<Observation>(&bytes[..1]),
            Err(DecodeError::TooShort(1))
        );
    }
}
