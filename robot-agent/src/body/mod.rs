//! Robot bodies: what an agent reads and drives in one control tick, whatever
//! carries it out. A [`Body`] reads the IR ring (raw values on the scale of
//! SPEC §1, 0..4095) and the wheel encoders' speeds (m/s), sets the two wheel
//! speeds, and stops.
//!
//! - [`khepera3`]: the Khepera III over I2C (dsPIC 0x31, KoreMotor controllers
//!   0x29 / 0x2a), every frame and register encoding as a pure function.
//! - [`khepera4`]: the Khepera IV over I2C (one dsPIC, 0x30, a register map).
//!
//! Both drivers take any `embedded_hal::i2c::I2c`: the Linux bus of the robot,
//! a bus reached through a relay, or a fake in tests. Nothing here has run on a
//! real robot yet; every value that `../shared/HARDWARE.md` marks unverified is
//! a configuration value, documented where it is used.

pub mod khepera3;
pub mod khepera4;
pub mod linux;
pub mod relay;

use serde::{Deserialize, Serialize};

/// What carries the agents' controllers out in a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// A robot of `sim-world`, in its lockstep (the study).
    #[default]
    Sim,
    /// A Khepera III over I2C, in real time.
    Khepera3,
    /// A Khepera IV over I2C, in real time.
    Khepera4,
}

impl Kind {
    /// IR sensors of the body's ring.
    pub fn sensors(self) -> usize {
        match self {
            Kind::Sim | Kind::Khepera3 => khepera3::SENSORS,
            Kind::Khepera4 => khepera4::SENSORS,
        }
    }

    /// Its name in configurations and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Sim => "sim",
            Kind::Khepera3 => "khepera3",
            Kind::Khepera4 => "khepera4",
        }
    }

    /// Whether a run of such bodies needs a `sim-world` process.
    pub fn needs_world(self) -> bool {
        self == Kind::Sim
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Kind {
    type Err = String;
    fn from_str(s: &str) -> Result<Kind, String> {
        match s {
            "sim" => Ok(Kind::Sim),
            "khepera3" => Ok(Kind::Khepera3),
            "khepera4" => Ok(Kind::Khepera4),
            _ => Err(format!(
                "unknown body `{s}`: expected sim, khepera3 or khepera4"
            )),
        }
    }
}

/// The run's bodies: the `[body]` table of a run configuration, handed to the
/// agents in the experiment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BodyConfig {
    /// What the robots are: `sim` (a `sim-world` process, in lockstep),
    /// `khepera3` or `khepera4` (real bodies in real time, no world).
    pub kind: Kind,
    /// Seconds of a fixed obstacle avoider before each evaluation on a real
    /// body, so that a new controller does not start pressed against a wall
    /// (real robots are not placed); 0 disables it. Not used in simulation,
    /// where every evaluation starts from a placement.
    pub recovery_s: f64,
}

impl Default for BodyConfig {
    fn default() -> Self {
        BodyConfig {
            kind: Kind::Sim,
            recovery_s: 3.0,
        }
    }
}

/// One tick's reading of a body.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    /// Raw IR proximity values of the ring, in the body's sensor order, on the
    /// scale of SPEC §1 (0..4095).
    pub ir: Vec<f64>,
    /// Measured wheel speeds `[left, right]`, m/s.
    pub wheel_speeds: [f64; 2],
}

/// A robot body, one control tick at a time.
pub trait Body {
    /// Why a tick failed.
    type Error: std::error::Error + Send + Sync + 'static;
    /// Sensors of the IR ring: 9 on a Khepera III, 8 on a Khepera IV. The
    /// controller has 2·(n + 3) weights ([`weights_for`]).
    fn sensors(&self) -> usize;
    /// Reads the IR ring and the wheel encoders.
    fn read(&mut self) -> Result<Reading, Self::Error>;
    /// Sets the wheel speeds, m/s (clamped to the body's top speed).
    fn drive(&mut self, left: f64, right: f64) -> Result<(), Self::Error>;
    /// Stops both wheels.
    fn stop(&mut self) -> Result<(), Self::Error> {
        self.drive(0.0, 0.0)
    }
}

/// The controller's weight count for a body of `sensors` IR sensors: two
/// neurons of `sensors` + bias + recurrent + lateral inputs (SPEC §3).
pub fn weights_for(sensors: usize) -> usize {
    2 * (sensors + 3)
}

/// Why a driver could not use the bus.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BodyError {
    /// The bus failed (a NACK, a lost arbitration, a relay gone): the transaction
    /// and the address it was for.
    #[error("I2C bus error at address {address:#04x}: {kind}")]
    Bus {
        /// The 7-bit address.
        address: u8,
        /// What the bus said.
        kind: String,
    },
    /// A device answered something that is not the expected reply.
    #[error("unexpected reply from {address:#04x}: {what}")]
    Reply {
        /// The 7-bit address.
        address: u8,
        /// What was wrong.
        what: String,
    },
}

impl BodyError {
    fn bus<E: embedded_hal::i2c::Error>(address: u8, e: E) -> BodyError {
        BodyError::Bus {
            address,
            kind: format!("{:?}", e.kind()),
        }
    }
}

/// m/s to device speed units at `units_per_mm_s`, clamped to ±`max` m/s first.
fn to_units(v: f64, max: f64, units_per_mm_s: f64) -> f64 {
    let v = if v.is_nan() { 0.0 } else { v.clamp(-max, max) };
    (v * 1000.0 * units_per_mm_s).round()
}

#[cfg(test)]
pub(crate) mod fake {
    //! A register-level fake I2C bus for the drivers' unit tests: devices keyed
    //! by address, a log of every transaction, and NACKs on demand.

    use std::collections::BTreeMap;

    use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};

    /// One device on the fake bus.
    pub trait Device {
        /// A write of `bytes`.
        fn write(&mut self, bytes: &[u8]);
        /// A read into `buf`.
        fn read(&mut self, buf: &mut [u8]);
    }

    /// The fake bus.
    #[derive(Default)]
    pub struct Bus {
        pub devices: BTreeMap<u8, Box<dyn Device>>,
        /// Every operation: (address, written bytes or read length).
        pub log: Vec<(u8, Op)>,
        /// Addresses that do not acknowledge.
        pub nack: Vec<u8>,
    }

    #[derive(Debug, Clone, PartialEq, Eq)]
    pub enum Op {
        Write(Vec<u8>),
        Read(usize),
    }

    impl ErrorType for Bus {
        type Error = ErrorKind;
    }

    impl I2c for Bus {
        fn transaction(&mut self, address: u8, ops: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
            if self.nack.contains(&address) {
                return Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address));
            }
            let dev = self
                .devices
                .get_mut(&address)
                .ok_or(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address))?;
            for op in ops {
                match op {
                    Operation::Write(b) => {
                        self.log.push((address, Op::Write(b.to_vec())));
                        dev.write(b);
                    }
                    Operation::Read(b) => {
                        self.log.push((address, Op::Read(b.len())));
                        dev.read(b);
                    }
                }
            }
            Ok(())
        }
    }
}
