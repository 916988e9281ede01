//! Fake Khepera robots for the body tests, at register level, written from
//! `../shared/HARDWARE.md` (not from the drivers): they implement
//! `embedded_hal::i2c::I2c`, and each is served on a TCP port by the relay of
//! `robot_agent::body::relay`, so a real `robot-agent --body khepera3 --i2c
//! tcp:…` process drives it. Mocks stand in for the robots' I2C buses only.
//!
//! - [`Arena`]: Khepera IIIs (dsPIC 0x31 answering `'B'` and `'N'`, KoreMotor
//!   register files 0x29 / 0x2a) whose wheels and IR readings are those of a
//!   `sim-world` [`World`], stepped at the control period on the wall clock.
//! - [`Khepera4`]: a Khepera IV register map (dsPIC 0x30) whose encoders echo the
//!   set points and whose ring reads constant values.

use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};
use sim_world::{Pose, Wheels, World, WorldConfig};

/// Speed units per mm/s of a Khepera III with dsPIC firmware < 3 (HARDWARE.md).
pub const K3_UNITS_PER_MM_S: f64 = 144.01;
/// The dsPIC firmware the fake Khepera IIIs report.
pub const K3_FIRMWARE: u8 = 2;

const NACK: ErrorKind = ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address);

/// One Khepera III's devices.
#[derive(Debug, Clone)]
pub struct K3 {
    /// KoreMotor register files, left and right.
    pub motors: [[u8; 64]; 2],
    /// The register each motor's next read is from.
    at: [usize; 2],
    /// The dsPIC's reply waiting to be read.
    pending: Vec<u8>,
    /// The latest ring readings, 0..4095.
    pub ir: [u16; 9],
    /// `'N'` requests served.
    pub ir_requests: u64,
}

impl K3 {
    fn new() -> K3 {
        K3 {
            motors: [[0; 64]; 2],
            at: [0; 2],
            pending: Vec::new(),
            ir: [0; 9],
            ir_requests: 0,
        }
    }

    /// The set point of a motor (registers 0x2F..0x32, little-endian i32).
    pub fn set_point(&self, motor: usize) -> i32 {
        let r = &self.motors[motor];
        i32::from_le_bytes([r[0x2F], r[0x30], r[0x31], r[0x32]])
    }

    /// The wheel speeds the set points ask for, m/s, forward positive (the left
    /// motor is mounted the other way round).
    pub fn commanded(&self) -> Wheels {
        let v = |m: usize| self.set_point(m) as f64 / K3_UNITS_PER_MM_S / 1000.0;
        Wheels {
            left: -v(0),
            right: v(1),
        }
    }

    fn set_measured(&mut self, w: Wheels) {
        for (m, v) in [(0, -w.left), (1, w.right)] {
            let units = (v * 1000.0 * K3_UNITS_PER_MM_S).round() as i32;
            self.motors[m][0x38..0x3C].copy_from_slice(&units.to_le_bytes());
        }
    }

    fn transaction(&mut self, address: u8, ops: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        match address {
            0x31 => {
                for op in ops {
                    match op {
                        Operation::Write(b) => {
                            self.pending = match *b {
                                [2, b'B'] => vec![3, b'b', K3_FIRMWARE, 0],
                                [2, b'N'] => {
                                    self.ir_requests += 1;
                                    let mut r = vec![27, b'n'];
                                    for v in self.ir.iter().chain(&[0, 0]) {
                                        r.extend_from_slice(&v.to_le_bytes());
                                    }
                                    r.extend_from_slice(&(self.ir_requests as u32).to_le_bytes());
                                    r
                                }
                                _ => {
                                    return Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data))
                                }
                            }
                        }
                        Operation::Read(buf) => {
                            // A short reply reads as zeros past its end.
                            let n = buf.len().min(self.pending.len());
                            buf[..n].copy_from_slice(&self.pending[..n]);
                            buf[n..].fill(0);
                            self.pending.drain(..n);
                        }
                    }
                }
                Ok(())
            }
            0x29 | 0x2a => {
                let m = (address - 0x29) as usize;
                for op in ops {
                    match op {
                        Operation::Write([r]) => self.at[m] = *r as usize % 64,
                        Operation::Write([r, v]) => self.motors[m][*r as usize % 64] = *v,
                        Operation::Write(_) => {
                            return Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data))
                        }
                        Operation::Read(buf) => {
                            for b in buf.iter_mut() {
                                *b = self.motors[m][self.at[m]];
                            }
                        }
                    }
                }
                Ok(())
            }
            _ => Err(NACK),
        }
    }
}

struct Shared {
    world: World,
    robots: Vec<K3>,
    /// Poses of every robot after every step.
    poses: Vec<Vec<Pose>>,
}

/// Khepera IIIs in a simulated arena, each behind a relay port.
pub struct Arena {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    ports: Vec<u16>,
    period: Duration,
}

/// One robot's bus: its devices, in the shared arena.
struct RobotBus {
    shared: Arc<Mutex<Shared>>,
    robot: usize,
}

impl ErrorType for RobotBus {
    type Error = ErrorKind;
}

impl I2c for RobotBus {
    fn transaction(&mut self, address: u8, ops: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        self.shared.lock().unwrap().robots[self.robot].transaction(address, ops)
    }
}

/// Serves `bus` to one agent after another on `listener` until `stop`.
fn serve_forever<B: I2c + Send + 'static>(
    listener: TcpListener,
    mut bus: B,
    stop: Arc<AtomicBool>,
) {
    std::thread::spawn(move || {
        listener.set_nonblocking(true).unwrap();
        while !stop.load(Ordering::Relaxed) {
            match listener.accept() {
                Ok((mut s, _)) => {
                    s.set_nonblocking(false).unwrap();
                    s.set_read_timeout(Some(Duration::from_millis(200)))
                        .unwrap();
                    loop {
                        match robot_agent::body::relay::serve(&mut s, &mut bus) {
                            Ok(_) => break,
                            Err(e)
                                if matches!(
                                    e.kind(),
                                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                                ) && !stop.load(Ordering::Relaxed) =>
                            {
                                continue
                            }
                            Err(_) => break,
                        }
                    }
                }
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    });
}

impl Arena {
    /// `robots` Khepera IIIs in a square arena of side `side` m (the robot
    /// model of `sim-world`) with control period `period`, placed at random from
    /// `seed`, stepped on the wall clock.
    pub fn new(robots: usize, side: f64, period: Duration, seed: u64) -> Arena {
        let config = WorldConfig {
            robots,
            arena_side: side,
            control_period: period.as_secs_f64(),
            ..WorldConfig::default()
        };
        let mut world = World::new(config, seed).expect("a valid world");
        world.begin_slot(protocol::SlotId {
            iteration: 1,
            slot: 0,
        });
        let mut k3s: Vec<K3> = (0..robots).map(|_| K3::new()).collect();
        for (k, r) in k3s.iter_mut().zip(world.readings()) {
            for (dst, v) in k.ir.iter_mut().zip(r) {
                *dst = v.round().clamp(0.0, 4095.0) as u16;
            }
        }
        let shared = Arc::new(Mutex::new(Shared {
            world,
            robots: k3s,
            poses: Vec::new(),
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let mut ports = Vec::new();
        for robot in 0..robots {
            let l = TcpListener::bind("127.0.0.1:0").unwrap();
            ports.push(l.local_addr().unwrap().port());
            let bus = RobotBus {
                shared: shared.clone(),
                robot,
            };
            serve_forever(l, bus, stop.clone());
        }
        let (sh, st) = (shared.clone(), stop.clone());
        std::thread::spawn(move || {
            let start = Instant::now();
            let mut k = 1u32;
            while !st.load(Ordering::Relaxed) {
                let deadline = start + period * k;
                if let Some(d) = deadline.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
                k += 1;
                let mut s = sh.lock().unwrap();
                let wheels: Vec<Wheels> = s.robots.iter().map(K3::commanded).collect();
                s.world.step(&wheels);
                let measured = s.world.wheel_speeds().to_vec();
                let readings = s.world.readings().to_vec();
                let poses = s.world.poses().to_vec();
                for ((robot, w), r) in s.robots.iter_mut().zip(measured).zip(readings) {
                    robot.set_measured(w);
                    for (dst, v) in robot.ir.iter_mut().zip(r) {
                        *dst = v.round().clamp(0.0, 4095.0) as u16;
                    }
                }
                s.poses.push(poses);
            }
        });
        Arena {
            shared,
            stop,
            ports,
            period,
        }
    }

    /// The `--i2c` of robot `r`.
    pub fn i2c(&self, r: usize) -> String {
        format!("tcp:127.0.0.1:{}", self.ports[r])
    }

    /// A copy of robot `r`'s devices.
    pub fn robot(&self, r: usize) -> K3 {
        self.shared.lock().unwrap().robots[r].clone()
    }

    /// Puts robot `r` down at random, away from the walls and the other robots
    /// (the world's own placement for slot `k` of a final test).
    pub fn place_randomly(&self, r: usize, k: u32) {
        self.shared
            .lock()
            .unwrap()
            .world
            .place_randomly(r, protocol::SlotId::final_test(1000, k));
    }

    /// Steps so far.
    pub fn steps(&self) -> usize {
        self.shared.lock().unwrap().poses.len()
    }

    /// Robot `r`'s mean displacement over 1 s windows (non-overlapping) of the
    /// steps from `from` on, m.
    pub fn displacement_1s(&self, r: usize, from: usize) -> f64 {
        let s = self.shared.lock().unwrap();
        let window = (1.0 / self.period.as_secs_f64()).round() as usize;
        let poses: Vec<&Pose> = s.poses[from.min(s.poses.len())..]
            .iter()
            .map(|p| &p[r])
            .collect();
        let d: Vec<f64> = poses
            .chunks_exact(window + 1)
            .map(|w| ((w[window].x - w[0].x).powi(2) + (w[window].y - w[0].y).powi(2)).sqrt())
            .collect();
        assert!(!d.is_empty(), "fewer than 1 s of steps from {from}");
        d.iter().sum::<f64>() / d.len() as f64
    }
}

impl Drop for Arena {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// A Khepera IV at register level (dsPIC 0x30, HARDWARE.md): writes
/// `[register, bytes…]` store from `register` on, reads come from the register
/// of the last write. The encoders (0x28, 0x2A) echo the set points (0x18,
/// 0x1A); the ring (0x58, 12 × u16) reads `ir`.
#[derive(Clone)]
pub struct Khepera4 {
    regs: Arc<Mutex<([u8; 256], usize, u64)>>,
}

impl Khepera4 {
    /// A robot whose 8 ring sensors read `ir`, behind a relay port.
    pub fn serve(ir: [u16; 8]) -> (Khepera4, String, Arc<AtomicBool>) {
        let mut regs = [0u8; 256];
        for (i, v) in ir.iter().enumerate() {
            regs[0x58 + 2 * i..0x5A + 2 * i].copy_from_slice(&v.to_le_bytes());
        }
        let k = Khepera4 {
            regs: Arc::new(Mutex::new((regs, 0, 0))),
        };
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = l.local_addr().unwrap().port();
        let stop = Arc::new(AtomicBool::new(false));
        serve_forever(l, k.clone(), stop.clone());
        (k, format!("tcp:127.0.0.1:{port}"), stop)
    }

    /// The i16 at `register`.
    pub fn i16_at(&self, register: usize) -> i16 {
        let r = self.regs.lock().unwrap();
        i16::from_le_bytes([r.0[register], r.0[register + 1]])
    }

    /// The byte at `register`.
    pub fn u8_at(&self, register: usize) -> u8 {
        self.regs.lock().unwrap().0[register]
    }

    /// Reads of the ring so far.
    pub fn ir_reads(&self) -> u64 {
        self.regs.lock().unwrap().2
    }
}

impl ErrorType for Khepera4 {
    type Error = ErrorKind;
}

impl I2c for Khepera4 {
    fn transaction(&mut self, address: u8, ops: &mut [Operation<'_>]) -> Result<(), ErrorKind> {
        if address != 0x30 {
            return Err(NACK);
        }
        let mut g = self.regs.lock().unwrap();
        let (regs, at, reads) = &mut *g;
        for op in ops {
            match op {
                Operation::Write(b) => {
                    *at = b[0] as usize;
                    for (i, v) in b[1..].iter().enumerate() {
                        regs[(*at + i) % 256] = *v;
                    }
                    // The encoders follow the set points at once.
                    let sp = [regs[0x18], regs[0x19], regs[0x1A], regs[0x1B]];
                    regs[0x28..0x2C].copy_from_slice(&sp);
                }
                Operation::Read(buf) => {
                    if *at == 0x58 {
                        *reads += 1;
                    }
                    for (i, b) in buf.iter_mut().enumerate() {
                        *b = regs[(*at + i) % 256];
                    }
                }
            }
        }
        Ok(())
    }
}
