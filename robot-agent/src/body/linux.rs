//! The robot's own I2C bus, `/dev/i2c-N`, through `linux-embedded-hal`: one
//! `I2cdev` per 7-bit address (an `I2cdev` reopens its device file whenever the
//! address changes, and a Khepera III tick talks to three devices), opened the
//! first time the address is used.

#![cfg(target_os = "linux")]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, Operation};
use linux_embedded_hal::I2cdev;

/// A Linux I2C bus, one open device per address.
pub struct LinuxBus {
    path: PathBuf,
    devices: BTreeMap<u8, I2cdev>,
}

impl LinuxBus {
    /// The bus at `path` (for example `/dev/i2c-0`); checks that it can be opened.
    pub fn open(path: &Path) -> std::io::Result<LinuxBus> {
        I2cdev::new(path).map_err(|e| {
            std::io::Error::other(format!("cannot open the I2C bus {}: {e}", path.display()))
        })?;
        Ok(LinuxBus {
            path: path.to_path_buf(),
            devices: BTreeMap::new(),
        })
    }
}

/// A bus error of the Linux driver, with what the kernel said.
#[derive(Debug)]
pub struct LinuxError(String, ErrorKind);

impl std::fmt::Display for LinuxError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for LinuxError {}

impl embedded_hal::i2c::Error for LinuxError {
    fn kind(&self) -> ErrorKind {
        self.1
    }
}

impl ErrorType for LinuxBus {
    type Error = LinuxError;
}

impl I2c for LinuxBus {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), LinuxError> {
        if !self.devices.contains_key(&address) {
            let dev = I2cdev::new(&self.path).map_err(|e| {
                LinuxError(format!("{}: {e}", self.path.display()), ErrorKind::Other)
            })?;
            self.devices.insert(address, dev);
        }
        let dev = self.devices.get_mut(&address).expect("inserted above");
        dev.transaction(address, operations).map_err(|e| {
            let kind = embedded_hal::i2c::Error::kind(&e);
            LinuxError(format!("{}: {e}", self.path.display()), kind)
        })
    }
}
