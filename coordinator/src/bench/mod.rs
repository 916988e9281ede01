//! Benchmarks: speed is measured here, never asserted in tests.
//!
//! - [`sim`]: `bench-sim`, the simulation's µs per tick against bare Rapier.
//! - [`study`]: `bench-study`, µs per robot-tick of real learning against bare
//!   Rapier, and the study's projected wall time.
//! - [`lockstep`]: `bench-lockstep`, the distributed lockstep's ticks per second
//!   against a bare zenoh echo floor.

pub mod lockstep;
pub mod sim;
pub mod study;
