//! The one way a received message enters a process: decoded with the version
//! check, validated against the run's [`Limits`], and checked against the key it
//! came on, so that no peer can speak for another robot or particle on its key.
//! Pure: the zenoh edge (`bus::Inbox`) only counts and logs what this refuses.

use serde::de::DeserializeOwned;

use crate::agent_to_agent::{Joining, Leaving, ParticleBest, ParticleState};
use crate::agent_to_coordinator::{FinalReport, History, IterationReport};
use crate::agent_to_world::Command;
use crate::codec::{decode, DecodeError};
use crate::coordinator_to_all::Limits;
use crate::coordinator_to_all::{Collected, Experiment, LeaveRequest};
use crate::keys::{self, Key};
use crate::validate::{Invalid, Validate};
use crate::world_to_agent::Observation;

/// A message kind of the protocol: what it is decoded as and which key carries it.
pub trait Message: DeserializeOwned + Validate {
    /// The key this very message must arrive on (its id is the payload's).
    fn key(&self) -> Key;
}

impl Message for Observation {
    fn key(&self) -> Key {
        Key::Observation(self.robot)
    }
}

impl Message for Command {
    fn key(&self) -> Key {
        Key::Command(self.robot)
    }
}

impl Message for ParticleBest {
    fn key(&self) -> Key {
        Key::Best(self.particle)
    }
}

impl Message for ParticleState {
    fn key(&self) -> Key {
        Key::State(self.particle)
    }
}

impl Message for Leaving {
    fn key(&self) -> Key {
        Key::Leave(self.robot)
    }
}

impl Message for Joining {
    fn key(&self) -> Key {
        Key::Join(self.robot)
    }
}

impl Message for LeaveRequest {
    fn key(&self) -> Key {
        Key::LeaveRequest(self.robot)
    }
}

impl Message for IterationReport {
    fn key(&self) -> Key {
        Key::Report(self.robot)
    }
}

impl Message for FinalReport {
    fn key(&self) -> Key {
        Key::Final(self.robot)
    }
}

impl Message for History {
    fn key(&self) -> Key {
        Key::History(self.robot)
    }
}

impl Message for Collected {
    fn key(&self) -> Key {
        Key::Collected
    }
}

impl Message for Experiment {
    fn key(&self) -> Key {
        Key::Config
    }
}

/// Why a received message was dropped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Dropped {
    /// The bytes are not a message of this version.
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// The message decoded but breaks the run's limits.
    #[error(transparent)]
    Invalid(#[from] Invalid),
    /// The key is not a key of this run for this kind of message.
    #[error("`{0}` is not a key of this run for this message")]
    ForeignKey(String),
    /// The payload's id is not the key's: one peer speaking for another.
    #[error("the payload is for {payload:?} but came on {key:?}")]
    KeyMismatch {
        /// What the key says.
        key: Key,
        /// What the payload says.
        payload: Key,
    },
}

impl Dropped {
    /// A short stable name of the reason, for drop counters.
    pub fn kind(&self) -> &'static str {
        match self {
            Dropped::Decode(DecodeError::Version { .. }) => "version",
            Dropped::Decode(DecodeError::TrailingBytes(_)) => "trailing-bytes",
            Dropped::Decode(_) => "malformed",
            Dropped::Invalid(i) => i.kind(),
            Dropped::ForeignKey(_) => "foreign-key",
            Dropped::KeyMismatch { .. } => "key-mismatch",
        }
    }
}

/// Decodes `bytes` received on `key` in run `run`, validates the message against
/// `limits` and checks that the key is the message's own.
pub fn receive<T: Message>(
    run: &str,
    key: &str,
    bytes: &[u8],
    limits: &Limits,
) -> Result<T, Dropped> {
    let on = keys::parse(run, key).ok_or_else(|| Dropped::ForeignKey(key.to_string()))?;
    let message: T = decode(bytes)?;
    message.validate(limits)?;
    let own = message.key();
    if own != on {
        return Err(Dropped::KeyMismatch {
            key: on,
            payload: own,
        });
    }
    Ok(message)
}

/// [`receive`] for the experiment, which carries the limits everything else is
/// checked against: it is checked against its own, and its run must be `run`.
pub fn receive_experiment(run: &str, key: &str, bytes: &[u8]) -> Result<Experiment, Dropped> {
    if keys::parse(run, key) != Some(Key::Config) {
        return Err(Dropped::ForeignKey(key.to_string()));
    }
    let e: Experiment = decode(bytes)?;
    e.validate(&e.limits)?;
    if e.run != run {
        return Err(Dropped::Invalid(Invalid::Range("run name")));
    }
    Ok(e)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{encode, Intent};

    const LIMITS: Limits = Limits {
        robots: 8,
        population: 24,
        dim: 24,
        iterations: 30,
        max_wheel_speed: 0.25,
    };

    fn command(robot: u16) -> Command {
        Command {
            tick: 5,
            robot,
            left: 0.1,
            right: 0.2,
            intent: Intent::Done,
            records: 0,
        }
    }

    #[test]
    fn a_message_on_its_own_key_is_received() {
        let bytes = encode(&command(3));
        let c: Command = receive("r", "swarm/r/robot/3/cmd", &bytes, &LIMITS).unwrap();
        assert_eq!(c, command(3));
    }

    #[test]
    fn a_command_for_one_robot_on_another_robots_key_is_dropped() {
        // Agent 3 (or anyone) saying Done for robot 5 on robot 3's key.
        let bytes = encode(&command(5));
        let e = receive::<Command>("r", "swarm/r/robot/3/cmd", &bytes, &LIMITS).unwrap_err();
        assert_eq!(
            e,
            Dropped::KeyMismatch {
                key: Key::Command(3),
                payload: Key::Command(5)
            }
        );
        assert_eq!(e.kind(), "key-mismatch");
    }

    #[test]
    fn a_request_to_leave_is_for_the_robot_its_key_names() {
        use crate::coordinator_to_all::LeaveRequest;
        let bytes = encode(&LeaveRequest { robot: 3 });
        let e = receive::<LeaveRequest>("r", "swarm/r/robot/2/leave", &bytes, &LIMITS).unwrap_err();
        assert_eq!(
            e,
            Dropped::KeyMismatch {
                key: Key::LeaveRequest(2),
                payload: Key::LeaveRequest(3)
            }
        );
        let ok: LeaveRequest = receive("r", "swarm/r/robot/3/leave", &bytes, &LIMITS).unwrap();
        assert_eq!(ok.robot, 3);
        // A robot the run does not have.
        let far = encode(&LeaveRequest { robot: 60 });
        assert!(receive::<LeaveRequest>("r", "swarm/r/robot/60/leave", &far, &LIMITS).is_err());
    }

    #[test]
    fn a_leaving_notice_for_another_robot_is_dropped() {
        // Agent 2 forging robot 3's leave on its own key (the ACL of a secured
        // run refuses robot 2 the key of robot 3's notices).
        let forged = crate::agent_to_agent::Leaving {
            robot: 3,
            seq: 9,
            tick: 100,
            particles: vec![6, 7],
        };
        let bytes = encode(&forged);
        let e = receive::<crate::agent_to_agent::Leaving>("r", "swarm/r/leave/2", &bytes, &LIMITS)
            .unwrap_err();
        assert_eq!(
            e,
            Dropped::KeyMismatch {
                key: Key::Leave(2),
                payload: Key::Leave(3)
            }
        );
        let own: crate::agent_to_agent::Leaving =
            receive("r", "swarm/r/leave/3", &bytes, &LIMITS).unwrap();
        assert_eq!(own, forged);
        // A coming back names its robot the same way.
        let j = crate::agent_to_agent::Joining {
            robot: 1,
            epoch: 5,
            at_tick: 0,
            body: "sim".into(),
            dim: 24,
        };
        let bytes = encode(&j);
        assert!(
            receive::<crate::agent_to_agent::Joining>("r", "swarm/r/join/4", &bytes, &LIMITS)
                .is_err()
        );
        assert!(
            receive::<crate::agent_to_agent::Joining>("r", "swarm/r/join/1", &bytes, &LIMITS)
                .is_ok()
        );
    }

    #[test]
    fn a_message_on_a_key_of_another_kind_or_run_is_dropped() {
        let bytes = encode(&command(3));
        let e = receive::<Command>("r", "swarm/r/robot/3/obs", &bytes, &LIMITS).unwrap_err();
        assert_eq!(e.kind(), "key-mismatch");
        let e = receive::<Command>("r", "swarm/other/robot/3/cmd", &bytes, &LIMITS).unwrap_err();
        assert_eq!(e.kind(), "foreign-key");
    }

    #[test]
    fn bad_bytes_and_invalid_messages_name_their_kind() {
        let key = "swarm/r/robot/3/cmd";
        let kind = |bytes: &[u8]| {
            receive::<Command>("r", key, bytes, &LIMITS)
                .unwrap_err()
                .kind()
        };
        assert_eq!(kind(&[1]), "malformed");
        let mut v = encode(&command(3));
        v[0] ^= 0x40;
        assert_eq!(kind(&v), "version");
        let mut v = encode(&command(3));
        v.push(0);
        assert_eq!(kind(&v), "trailing-bytes");
        let mut c = command(3);
        c.left = f64::NAN;
        assert_eq!(kind(&encode(&c)), "not-finite");
        assert_eq!(
            receive::<Command>("r", "swarm/r/robot/9/cmd", &encode(&command(9)), &LIMITS)
                .unwrap_err()
                .kind(),
            "robot-id"
        );
    }

    #[test]
    fn every_id_carrying_kind_checks_its_key() {
        let best = ParticleBest {
            iteration: 1,
            from: 0,
            seq: 0,
            epoch: 0,
            particle: 4,
            position: vec![0.0; 24],
            fitness: 0.5,
            evaluations: 1,
        };
        let bytes = encode(&best);
        assert!(receive::<ParticleBest>("r", "swarm/r/pso/best/4", &bytes, &LIMITS).is_ok());
        assert_eq!(
            receive::<ParticleBest>("r", "swarm/r/pso/best/5", &bytes, &LIMITS)
                .unwrap_err()
                .kind(),
            "key-mismatch"
        );
        let report = IterationReport {
            robot: 2,
            iteration: 1,
            evaluations: 3,
            since: 0,
            particles: vec![],
        };
        let bytes = encode(&report);
        assert!(receive::<IterationReport>("r", "swarm/r/report/2", &bytes, &LIMITS).is_ok());
        assert!(receive::<IterationReport>("r", "swarm/r/report/1", &bytes, &LIMITS).is_err());
        let h = History {
            robot: 1,
            ..History::default()
        };
        assert!(receive::<History>("r", "swarm/r/history/1", &encode(&h), &LIMITS).is_ok());
        assert!(receive::<History>("r", "swarm/r/history/0", &encode(&h), &LIMITS).is_err());
        let c = Collected { robots: vec![1] };
        assert!(receive::<Collected>("r", "swarm/r/collected", &encode(&c), &LIMITS).is_ok());
    }
}
