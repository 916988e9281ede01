//! The Khepera III over I2C (`../shared/HARDWARE.md`, from K-Team's libkorebot and
//! EPFL's toolbox; not yet tried on a robot).
//!
//! - dsPIC (sensors), default 0x31: command frames `[size, 'CMD', args…]` with the
//!   size counting itself; the IR reply is read as one size byte then that many
//!   bytes: the echo `'n'`, 11 × u16 little-endian (the 9 ring sensors in SPEC §1
//!   order, then floor right and floor left), a u32 timestamp.
//! - KoreMotor controllers, default left 0x29 and right 0x2a: 8-bit registers, one
//!   byte per transaction; 32-bit values little-endian, written and read highest
//!   byte first.

use embedded_hal::i2c::I2c;

use super::{to_units, Body, BodyError, Reading};

/// Sensors of the ring.
pub const SENSORS: usize = 9;

/// KoreMotor registers.
pub mod reg {
    /// Firmware version.
    pub const FIRMWARE: u8 = 0x00;
    /// Mode (1 = normal).
    pub const MODE: u8 = 0x28;
    /// Set-point source (0 = I2C).
    pub const SOURCE: u8 = 0x29;
    /// Control type (3 = speed PID).
    pub const CONTROL: u8 = 0x2C;
    /// Set point, i32 at 0x2F..=0x32.
    pub const SET_POINT: u8 = 0x2F;
    /// Encoder position, i32 at 0x34..=0x37.
    pub const POSITION: u8 = 0x34;
    /// Measured speed, i32 at 0x38..=0x3B (motor firmware ≥ 6.0).
    pub const SPEED: u8 = 0x38;
}

/// Length of the IR reply after its size byte: echo, 11 × u16, u32 timestamp.
pub const IR_REPLY_LEN: usize = 1 + 11 * 2 + 4;

/// How the dsPIC's reply is read (**unverified**: libkorebot reads the size byte
/// then the rest; the EPFL toolbox reads it in one combined transfer and sees
/// one extra byte before the echo).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Framing {
    /// Read one size byte, then that many bytes.
    #[default]
    SizeThenBody,
    /// Read one extra byte and the reply in one transfer.
    Combined,
}

/// The addresses and the unverified choices of a Khepera III.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// dsPIC address.
    pub dspic: u8,
    /// Left motor controller address.
    pub left: u8,
    /// Right motor controller address.
    pub right: u8,
    /// How the dsPIC's replies are read.
    pub framing: Framing,
    /// K-Team's kh3server inverts the left motor's direction (**unverified**
    /// whether in software, as here, or by a register).
    pub invert_left: bool,
    /// Raw IR value × this = the SPEC scale (**unverified**: 1 if the dsPIC gives
    /// 12-bit values like the calibration table, 4 if 10-bit).
    pub ir_scale: f64,
    /// Top wheel speed, m/s.
    pub max_wheel_speed: f64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            dspic: 0x31,
            left: 0x29,
            right: 0x2a,
            framing: Framing::SizeThenBody,
            invert_left: true,
            ir_scale: 1.0,
            max_wheel_speed: 0.25,
        }
    }
}

/// The writes that stop both wheels of a Khepera III whose motor controllers are
/// at `left` and `right`: a zero set point, highest byte first, on each (what a
/// relay sends when its agent has gone silent).
pub fn stop_writes(left: u8, right: u8) -> Vec<(u8, [u8; 2])> {
    [left, right]
        .into_iter()
        .flat_map(|m| write32(reg::SET_POINT, 0).map(|w| (m, w)))
        .collect()
}

/// The IR proximity request `[size, 'N']`.
pub fn ir_request() -> [u8; 2] {
    [0x02, b'N']
}

/// The firmware version request `[size, 'B']`.
pub fn firmware_request() -> [u8; 2] {
    [0x02, b'B']
}

/// The 11 values of an IR reply (`reply` starts with the echo `'n'`): the 9 ring
/// sensors in SPEC §1 order, then floor right, floor left.
pub fn decode_ir(reply: &[u8]) -> Result<[u16; 11], String> {
    if reply.len() < IR_REPLY_LEN {
        return Err(format!(
            "IR reply of {} bytes, expected {IR_REPLY_LEN}",
            reply.len()
        ));
    }
    if reply[0] != b'n' {
        return Err(format!("IR reply echo {:#04x}, expected 'n'", reply[0]));
    }
    let mut v = [0u16; 11];
    for (k, x) in v.iter_mut().enumerate() {
        *x = u16::from_le_bytes([reply[1 + 2 * k], reply[2 + 2 * k]]);
    }
    Ok(v)
}

/// The four single-byte register writes `[register, byte]` that set the i32 at
/// `first..=first + 3` to `value`, highest byte first.
pub fn write32(first: u8, value: i32) -> [[u8; 2]; 4] {
    let b = value.to_le_bytes();
    [
        [first + 3, b[3]],
        [first + 2, b[2]],
        [first + 1, b[1]],
        [first, b[0]],
    ]
}

/// The registers to read, highest byte first, for the i32 at `first..=first + 3`.
pub fn read32_registers(first: u8) -> [u8; 4] {
    [first + 3, first + 2, first + 1, first]
}

/// The i32 from its bytes read highest first.
pub fn assemble32(highest_first: [u8; 4]) -> i32 {
    let [b3, b2, b1, b0] = highest_first;
    i32::from_le_bytes([b0, b1, b2, b3])
}

/// Motor speed units per mm/s for a dsPIC firmware version: 144.01 before 3,
/// 218.72 from 3 on.
pub fn speed_units_per_mm_s(dspic_firmware: u8) -> f64 {
    if dspic_firmware < 3 {
        144.01
    } else {
        218.72
    }
}

/// A Khepera III on bus `B`.
pub struct Khepera3<B> {
    bus: B,
    config: Config,
    units_per_mm_s: f64,
    firmware: u8,
}

impl<B: I2c> Khepera3<B> {
    /// Starts the robot: reads the dsPIC firmware (which sets the units), puts
    /// both motor controllers in normal mode with speed control from I2C, and
    /// stops the wheels.
    pub fn start(bus: B, config: Config) -> Result<Khepera3<B>, BodyError> {
        let mut k = Khepera3 {
            bus,
            units_per_mm_s: 0.0,
            firmware: 0,
            config,
        };
        let reply = k.dspic(&firmware_request(), 3)?;
        if reply[0] != b'b' {
            return Err(BodyError::Reply {
                address: k.config.dspic,
                what: format!("firmware reply echo {:#04x}, expected 'b'", reply[0]),
            });
        }
        k.firmware = reply[1];
        k.units_per_mm_s = speed_units_per_mm_s(k.firmware);
        for motor in [k.config.left, k.config.right] {
            for (register, value) in [(reg::MODE, 1), (reg::CONTROL, 3), (reg::SOURCE, 0)] {
                k.bus
                    .write(motor, &[register, value])
                    .map_err(|e| BodyError::bus(motor, e))?;
            }
        }
        k.stop()?;
        Ok(k)
    }

    /// The dsPIC firmware version read at start-up.
    pub fn firmware(&self) -> u8 {
        self.firmware
    }

    /// The bus, for tests.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// Sends a command frame to the dsPIC and reads its reply (`len` bytes after
    /// the size byte, starting with the echo).
    fn dspic(&mut self, frame: &[u8], len: usize) -> Result<Vec<u8>, BodyError> {
        let a = self.config.dspic;
        self.bus.write(a, frame).map_err(|e| BodyError::bus(a, e))?;
        match self.config.framing {
            Framing::SizeThenBody => {
                let mut size = [0u8];
                self.bus
                    .read(a, &mut size)
                    .map_err(|e| BodyError::bus(a, e))?;
                let n = size[0] as usize;
                if n < len {
                    return Err(BodyError::Reply {
                        address: a,
                        what: format!("reply of {n} bytes, expected {len}"),
                    });
                }
                let mut body = vec![0u8; n];
                self.bus
                    .read(a, &mut body)
                    .map_err(|e| BodyError::bus(a, e))?;
                Ok(body)
            }
            Framing::Combined => {
                let mut all = vec![0u8; 1 + len];
                self.bus
                    .read(a, &mut all)
                    .map_err(|e| BodyError::bus(a, e))?;
                Ok(all.split_off(1))
            }
        }
    }

    fn read_i32(&mut self, motor: u8, first: u8) -> Result<i32, BodyError> {
        let mut bytes = [0u8; 4];
        for (b, r) in bytes.iter_mut().zip(read32_registers(first)) {
            let mut one = [0u8];
            self.bus
                .write_read(motor, &[r], &mut one)
                .map_err(|e| BodyError::bus(motor, e))?;
            *b = one[0];
        }
        Ok(assemble32(bytes))
    }

    fn set_point(&mut self, motor: u8, units: i32) -> Result<(), BodyError> {
        for w in write32(reg::SET_POINT, units) {
            self.bus
                .write(motor, &w)
                .map_err(|e| BodyError::bus(motor, e))?;
        }
        Ok(())
    }

    fn sign(&self, motor: u8) -> f64 {
        if motor == self.config.left && self.config.invert_left {
            -1.0
        } else {
            1.0
        }
    }
}

impl<B: I2c> Body for Khepera3<B> {
    type Error = BodyError;

    fn sensors(&self) -> usize {
        SENSORS
    }

    fn read(&mut self) -> Result<Reading, BodyError> {
        let reply = self.dspic(&ir_request(), IR_REPLY_LEN)?;
        let values = decode_ir(&reply).map_err(|what| BodyError::Reply {
            address: self.config.dspic,
            what,
        })?;
        let scale = self.config.ir_scale;
        let ir = values[..SENSORS]
            .iter()
            .map(|v| (*v as f64 * scale).min(4095.0))
            .collect();
        let mut wheel_speeds = [0.0; 2];
        for (w, motor) in wheel_speeds
            .iter_mut()
            .zip([self.config.left, self.config.right])
        {
            let units = self.read_i32(motor, reg::SPEED)? as f64;
            *w = self.sign(motor) * units / self.units_per_mm_s / 1000.0;
        }
        Ok(Reading { ir, wheel_speeds })
    }

    fn drive(&mut self, left: f64, right: f64) -> Result<(), BodyError> {
        let max = self.config.max_wheel_speed;
        for (v, motor) in [(left, self.config.left), (right, self.config.right)] {
            let units = self.sign(motor) * to_units(v, max, self.units_per_mm_s);
            self.set_point(motor, units as i32)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::fake::{Bus, Device, Op};
    use super::*;
    use std::sync::{Arc, Mutex};

    #[test]
    fn a_set_point_of_5760_units_on_the_left_motor_is_four_bytes_highest_first() {
        // 5760 = 0x0000_1680.
        assert_eq!(
            write32(reg::SET_POINT, 5760),
            [[0x32, 0x00], [0x31, 0x00], [0x30, 0x16], [0x2F, 0x80]]
        );
        // −1 is all ones; the measured speed is read from 0x3B down to 0x38.
        assert_eq!(write32(reg::SET_POINT, -1)[3], [0x2F, 0xFF]);
        assert_eq!(read32_registers(reg::SPEED), [0x3B, 0x3A, 0x39, 0x38]);
        assert_eq!(assemble32([0x00, 0x00, 0x16, 0x80]), 5760);
        assert_eq!(assemble32([0xFF, 0xFF, 0xE9, 0x80]), -5760);
        // 40 mm/s at the old firmware's 144.01 units per mm/s.
        assert_eq!(to_units(0.04, 0.25, speed_units_per_mm_s(2)), 5760.0);
    }

    #[test]
    fn the_n_reply_decodes_into_nine_ring_readings_and_two_floor_ones() {
        let mut reply = vec![b'n'];
        for v in [3983u16, 7, 10, 11, 23, 60, 78, 101, 138, 500, 600] {
            reply.extend_from_slice(&v.to_le_bytes());
        }
        reply.extend_from_slice(&0x1234_5678u32.to_le_bytes());
        assert_eq!(reply.len(), IR_REPLY_LEN);
        let v = decode_ir(&reply).unwrap();
        assert_eq!(&v[..9], &[3983, 7, 10, 11, 23, 60, 78, 101, 138]);
        assert_eq!(&v[9..], &[500, 600]);
        assert!(decode_ir(&reply[..20]).is_err());
        reply[0] = b'x';
        assert!(decode_ir(&reply).unwrap_err().contains("echo"));
    }

    /// A dsPIC that answers 'B' and 'N' in the size-then-body framing.
    struct Dspic {
        firmware: u8,
        pending: Vec<u8>,
        ir: [u16; 11],
    }

    impl Device for Dspic {
        fn write(&mut self, bytes: &[u8]) {
            self.pending = match bytes {
                [2, b'B'] => vec![3, b'b', self.firmware, 0],
                [2, b'N'] => {
                    let mut r = vec![IR_REPLY_LEN as u8, b'n'];
                    for v in self.ir {
                        r.extend_from_slice(&v.to_le_bytes());
                    }
                    r.extend_from_slice(&[0; 4]);
                    r
                }
                _ => vec![0],
            };
        }
        fn read(&mut self, buf: &mut [u8]) {
            let n = buf.len().min(self.pending.len());
            buf[..n].copy_from_slice(&self.pending[..n]);
            self.pending.drain(..n);
        }
    }

    /// A KoreMotor register file: single-byte writes `[reg, value]`, reads after
    /// a one-byte register write.
    struct Motor {
        regs: Registers,
        at: usize,
    }

    impl Default for Motor {
        fn default() -> Self {
            Motor {
                regs: Arc::new(Mutex::new([0; 64])),
                at: 0,
            }
        }
    }

    impl Device for Motor {
        fn write(&mut self, bytes: &[u8]) {
            self.at = bytes[0] as usize;
            if let [r, v] = bytes {
                self.regs.lock().unwrap()[*r as usize] = *v;
            }
        }
        fn read(&mut self, buf: &mut [u8]) {
            buf[0] = self.regs.lock().unwrap()[self.at];
        }
    }

    type Registers = Arc<Mutex<[u8; 64]>>;

    fn robot(firmware: u8) -> (Bus, Registers, Registers) {
        let (left, right) = (Motor::default(), Motor::default());
        let (l, r) = (left.regs.clone(), right.regs.clone());
        let mut bus = Bus::default();
        let ir = [3983, 7, 10, 11, 23, 60, 78, 101, 138, 0, 0];
        bus.devices.insert(
            0x31,
            Box::new(Dspic {
                firmware,
                pending: vec![],
                ir,
            }),
        );
        bus.devices.insert(0x29, Box::new(left));
        bus.devices.insert(0x2a, Box::new(right));
        (bus, l, r)
    }

    fn i32_at(regs: &[u8; 64], first: u8) -> i32 {
        let f = first as usize;
        i32::from_le_bytes([regs[f], regs[f + 1], regs[f + 2], regs[f + 3]])
    }

    #[test]
    fn start_up_reads_the_firmware_sets_speed_control_and_stops() {
        let (bus, l, r) = robot(3);
        let k = Khepera3::start(bus, Config::default()).unwrap();
        assert_eq!(k.firmware(), 3);
        for regs in [l, r] {
            let regs = regs.lock().unwrap();
            assert_eq!((regs[0x28], regs[0x2C], regs[0x29]), (1, 3, 0));
            assert_eq!(i32_at(&regs, reg::SET_POINT), 0);
        }
        assert_eq!(k.bus().log[0], (0x31, Op::Write(vec![2, b'B'])));
    }

    #[test]
    fn a_tick_reads_the_ring_and_the_encoders_and_sets_both_wheels() {
        let (bus, l, r) = robot(2);
        let mut k = Khepera3::start(bus, Config::default()).unwrap();
        // The left motor turns the other way: +0.1 m/s forward is −14 401 units.
        k.drive(0.1, 0.2).unwrap();
        assert_eq!(i32_at(&l.lock().unwrap(), reg::SET_POINT), -14401);
        assert_eq!(i32_at(&r.lock().unwrap(), reg::SET_POINT), 28802);
        // The encoders report those speeds back.
        for (regs, v) in [(&l, -14401i32), (&r, 28802)] {
            regs.lock().unwrap()[0x38..0x3C].copy_from_slice(&v.to_le_bytes());
        }
        let reading = k.read().unwrap();
        assert_eq!(
            reading.ir,
            vec![3983.0, 7.0, 10.0, 11.0, 23.0, 60.0, 78.0, 101.0, 138.0]
        );
        assert!((reading.wheel_speeds[0] - 0.1).abs() < 1e-9, "{reading:?}");
        assert!((reading.wheel_speeds[1] - 0.2).abs() < 1e-9, "{reading:?}");
        // Commands beyond the top speed are clamped; stop sets both to zero.
        k.drive(9.0, f64::NAN).unwrap();
        assert_eq!(i32_at(&r.lock().unwrap(), reg::SET_POINT), 0);
        assert_eq!(i32_at(&l.lock().unwrap(), reg::SET_POINT), -36003);
        k.stop().unwrap();
        assert_eq!(i32_at(&l.lock().unwrap(), reg::SET_POINT), 0);
    }

    #[test]
    fn a_motor_that_does_not_answer_is_a_bus_error_naming_its_address() {
        let (mut bus, _, _) = robot(3);
        bus.nack.push(0x2a);
        let e = Khepera3::start(bus, Config::default()).err().unwrap();
        assert!(matches!(e, BodyError::Bus { address: 0x2a, .. }), "{e}");
    }
}
