//! The Khepera IV over I2C (`../shared/HARDWARE.md`, from K-Team's libkhepera 2.1;
//! not yet tried on a robot): one dsPIC, default 0x30, a plain register map read
//! in one write-then-read transfer; 16-bit values little-endian.

use embedded_hal::i2c::I2c;

use super::{to_units, Body, BodyError, Reading};

/// Sensors of the ring: 8, not 9; the controller has 22 weights.
pub const SENSORS: usize = 8;

/// dsPIC registers.
pub mod reg {
    /// Control type.
    pub const CONTROL: u8 = 0x17;
    /// Left speed set point, i16 (0x1A is the right one).
    pub const SET_POINT: u8 = 0x18;
    /// Measured left speed, i16 (0x2A is the right one).
    pub const SPEED: u8 = 0x28;
    /// IR: 12 × u16, the 8 ring sensors then 4 floor sensors.
    pub const IR: u8 = 0x58;
}

/// Speed units per mm/s: 1 unit is 0.6781 mm/s.
pub const UNITS_PER_MM_S: f64 = 1.0 / 0.6781;

/// The address and the unverified choices of a Khepera IV.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// dsPIC address.
    pub dspic: u8,
    /// The control-type value for speed control (**unverified**).
    pub speed_control: u8,
    /// Raw IR value × this = the SPEC scale (**unverified**).
    pub ir_scale: f64,
    /// Top wheel speed, m/s.
    pub max_wheel_speed: f64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            dspic: 0x30,
            speed_control: 1,
            ir_scale: 1.0,
            max_wheel_speed: 0.25,
        }
    }
}

/// The write `[register, low, high]` that sets both speed set points from
/// `SET_POINT`: left then right, i16 little-endian.
pub fn set_points(left: i16, right: i16) -> [u8; 5] {
    let (l, r) = (left.to_le_bytes(), right.to_le_bytes());
    [reg::SET_POINT, l[0], l[1], r[0], r[1]]
}

/// The 12 u16 values of an IR read of 24 bytes.
pub fn decode_ir(bytes: &[u8; 24]) -> [u16; 12] {
    let mut v = [0u16; 12];
    for (k, x) in v.iter_mut().enumerate() {
        *x = u16::from_le_bytes([bytes[2 * k], bytes[2 * k + 1]]);
    }
    v
}

/// The two i16 speeds of a 4-byte read from `SPEED`.
pub fn decode_speeds(bytes: &[u8; 4]) -> [i16; 2] {
    [
        i16::from_le_bytes([bytes[0], bytes[1]]),
        i16::from_le_bytes([bytes[2], bytes[3]]),
    ]
}

/// A Khepera IV on bus `B`.
pub struct Khepera4<B> {
    bus: B,
    config: Config,
}

impl<B: I2c> Khepera4<B> {
    /// Starts the robot: speed control, wheels stopped.
    pub fn start(bus: B, config: Config) -> Result<Khepera4<B>, BodyError> {
        let mut k = Khepera4 { bus, config };
        let a = k.config.dspic;
        k.bus
            .write(a, &[reg::CONTROL, k.config.speed_control])
            .map_err(|e| BodyError::bus(a, e))?;
        k.stop()?;
        Ok(k)
    }

    /// The bus, for tests.
    pub fn bus(&self) -> &B {
        &self.bus
    }
}

impl<B: I2c> Body for Khepera4<B> {
    type Error = BodyError;

    fn sensors(&self) -> usize {
        SENSORS
    }

    fn read(&mut self) -> Result<Reading, BodyError> {
        let a = self.config.dspic;
        let mut ir = [0u8; 24];
        self.bus
            .write_read(a, &[reg::IR], &mut ir)
            .map_err(|e| BodyError::bus(a, e))?;
        let mut speeds = [0u8; 4];
        self.bus
            .write_read(a, &[reg::SPEED], &mut speeds)
            .map_err(|e| BodyError::bus(a, e))?;
        let scale = self.config.ir_scale;
        Ok(Reading {
            ir: decode_ir(&ir)[..SENSORS]
                .iter()
                .map(|v| (*v as f64 * scale).min(4095.0))
                .collect(),
            wheel_speeds: decode_speeds(&speeds).map(|u| u as f64 / UNITS_PER_MM_S / 1000.0),
        })
    }

    fn drive(&mut self, left: f64, right: f64) -> Result<(), BodyError> {
        let max = self.config.max_wheel_speed;
        let units = |v| to_units(v, max, UNITS_PER_MM_S) as i16;
        let a = self.config.dspic;
        self.bus
            .write(a, &set_points(units(left), units(right)))
            .map_err(|e| BodyError::bus(a, e))
    }
}

#[cfg(test)]
mod tests {
    use super::super::fake::{Bus, Device, Op};
    use super::*;
    use std::sync::{Arc, Mutex};

    /// The dsPIC's register map: a write sets the address and any bytes after it;
    /// a read returns bytes from the address on.
    struct Dspic {
        regs: Arc<Mutex<[u8; 256]>>,
        at: usize,
    }

    impl Default for Dspic {
        fn default() -> Self {
            Dspic {
                regs: Arc::new(Mutex::new([0; 256])),
                at: 0,
            }
        }
    }

    impl Device for Dspic {
        fn write(&mut self, bytes: &[u8]) {
            self.at = bytes[0] as usize;
            let mut regs = self.regs.lock().unwrap();
            for (i, b) in bytes[1..].iter().enumerate() {
                regs[self.at + i] = *b;
            }
        }
        fn read(&mut self, buf: &mut [u8]) {
            let regs = self.regs.lock().unwrap();
            buf.copy_from_slice(&regs[self.at..self.at + buf.len()]);
        }
    }

    fn robot() -> (Bus, Arc<Mutex<[u8; 256]>>) {
        let d = Dspic::default();
        let regs = d.regs.clone();
        let mut bus = Bus::default();
        bus.devices.insert(0x30, Box::new(d));
        (bus, regs)
    }

    #[test]
    fn set_points_and_replies_encode_as_worked_out_by_hand() {
        // 0.1 m/s = 100 mm/s / 0.6781 = 147.47 → 147 = 0x0093; −147 = 0xFF6D.
        assert_eq!(to_units(0.1, 0.25, UNITS_PER_MM_S), 147.0);
        assert_eq!(set_points(147, -147), [0x18, 0x93, 0x00, 0x6D, 0xFF]);
        assert_eq!(decode_speeds(&[0x93, 0x00, 0x6D, 0xFF]), [147, -147]);
        let mut ir = [0u8; 24];
        ir[0] = 0x10;
        ir[1] = 0x02; // 0x0210 = 528
        ir[22] = 0xFF;
        let v = decode_ir(&ir);
        assert_eq!((v[0], v[1], v[11]), (528, 0, 255));
    }

    #[test]
    fn start_up_ticks_and_stop_go_through_the_register_map() {
        let (bus, regs) = robot();
        let mut k = Khepera4::start(bus, Config::default()).unwrap();
        assert_eq!(regs.lock().unwrap()[reg::CONTROL as usize], 1);
        assert_eq!(k.bus().log[0], (0x30, Op::Write(vec![0x17, 1])));
        k.drive(0.1, -0.25).unwrap();
        {
            let r = regs.lock().unwrap();
            // −0.25 m/s = −250 / 0.6781 = −368.7 → −369 = 0xFE8F.
            assert_eq!(&r[0x18..0x1C], &[0x93, 0x00, 0x8F, 0xFE]);
        }
        // The encoders report what was set.
        {
            let mut r = regs.lock().unwrap();
            r[0x28..0x2C].copy_from_slice(&[0x93, 0x00, 0x6D, 0xFF]);
            r[0x58] = 7;
        }
        let reading = k.read().unwrap();
        assert_eq!(reading.ir.len(), 8);
        assert_eq!(reading.ir[0], 7.0);
        let v = 147.0 * 0.6781 / 1000.0;
        assert!((reading.wheel_speeds[0] - v).abs() < 1e-12, "{reading:?}");
        assert!((reading.wheel_speeds[1] + v).abs() < 1e-12, "{reading:?}");
        k.stop().unwrap();
        assert_eq!(&regs.lock().unwrap()[0x18..0x1C], &[0, 0, 0, 0]);
    }

    #[test]
    fn a_dspic_that_does_not_answer_is_a_bus_error() {
        let (mut bus, _) = robot();
        bus.nack.push(0x30);
        assert!(matches!(
            Khepera4::start(bus, Config::default()),
            Err(BodyError::Bus { address: 0x30, .. })
        ));
    }
}
