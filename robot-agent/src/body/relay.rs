//! An I2C bus reached over TCP: the agent runs next to a robot that cannot host
//! it (a stock Khepera III, see `../shared/HARDWARE.md`), and a thin relay on
//! the robot carries out its transactions on the robot's bus.
//!
//! The framing is small enough to write again in C on the robot:
//!
//! - request: `address` (u8, 7-bit), `count` (u8, 1..=16 operations), then per
//!   operation `kind` (u8: 0 write, 1 read) and `length` (u16 little-endian,
//!   1..=256), followed by the bytes for a write;
//! - reply: `status` (u8: 0 done, 1 no acknowledge of the address, 2 no
//!   acknowledge of a data byte, 3 arbitration lost, 4 another bus error), then
//!   on 0 the bytes of every read in order.
//!
//! [`RelayBus`] is the agent's side (an `embedded_hal::i2c::I2c`); [`serve`] is
//! the relay's, over any `I2c` (the robot's Linux bus in
//! `robot-agent relay`, a simulated Khepera in tests). A malformed request
//! closes the connection; a lost connection is an error of that transaction,
//! and the next one dials again.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use embedded_hal::i2c::{ErrorKind, ErrorType, I2c, NoAcknowledgeSource, Operation};

/// Most operations in one transaction.
pub const MAX_OPERATIONS: usize = 16;
/// Most bytes in one operation.
pub const MAX_LENGTH: usize = 256;

const WRITE: u8 = 0;
const READ: u8 = 1;

/// The status byte of a reply for a bus result.
pub fn status_of(result: &Result<(), ErrorKind>) -> u8 {
    match result {
        Ok(()) => 0,
        Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data)) => 2,
        Err(ErrorKind::NoAcknowledge(_)) => 1,
        Err(ErrorKind::ArbitrationLoss) => 3,
        Err(_) => 4,
    }
}

/// The bus result of a reply's status byte (`None` for an unknown status).
pub fn result_of(status: u8) -> Option<Result<(), ErrorKind>> {
    Some(match status {
        0 => Ok(()),
        1 => Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)),
        2 => Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data)),
        3 => Err(ErrorKind::ArbitrationLoss),
        4 => Err(ErrorKind::Other),
        _ => return None,
    })
}

/// The request frame of a transaction (writes carry their bytes, reads their
/// length); `None` if it is out of the framing's limits.
pub fn request(address: u8, operations: &[Operation<'_>]) -> Option<Vec<u8>> {
    if address > 0x7f || operations.is_empty() || operations.len() > MAX_OPERATIONS {
        return None;
    }
    let mut out = vec![address, operations.len() as u8];
    for op in operations {
        let (kind, len) = match op {
            Operation::Write(b) => (WRITE, b.len()),
            Operation::Read(b) => (READ, b.len()),
        };
        if len == 0 || len > MAX_LENGTH {
            return None;
        }
        out.push(kind);
        out.extend_from_slice(&(len as u16).to_le_bytes());
        if let Operation::Write(b) = op {
            out.extend_from_slice(b);
        }
    }
    Some(out)
}

/// One operation of a decoded request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RequestOp {
    /// Write these bytes.
    Write(Vec<u8>),
    /// Read this many bytes.
    Read(usize),
}

/// Reads one request from `r`: `Ok(None)` at a clean end of the stream, an
/// `InvalidData` error for a frame out of the limits.
pub fn read_request(r: &mut impl Read) -> std::io::Result<Option<(u8, Vec<RequestOp>)>> {
    let mut head = [0u8; 2];
    match r.read_exact(&mut head[..1]) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    r.read_exact(&mut head[1..])?;
    let (address, count) = (head[0], head[1] as usize);
    let bad = |what: String| std::io::Error::new(std::io::ErrorKind::InvalidData, what);
    if address > 0x7f {
        return Err(bad(format!(
            "address {address:#04x} is not a 7-bit address"
        )));
    }
    if count == 0 || count > MAX_OPERATIONS {
        return Err(bad(format!("{count} operations (1..={MAX_OPERATIONS})")));
    }
    let mut ops = Vec::with_capacity(count);
    for _ in 0..count {
        let mut op = [0u8; 3];
        r.read_exact(&mut op)?;
        let len = u16::from_le_bytes([op[1], op[2]]) as usize;
        if len == 0 || len > MAX_LENGTH {
            return Err(bad(format!(
                "an operation of {len} bytes (1..={MAX_LENGTH})"
            )));
        }
        ops.push(match op[0] {
            WRITE => {
                let mut bytes = vec![0u8; len];
                r.read_exact(&mut bytes)?;
                RequestOp::Write(bytes)
            }
            READ => RequestOp::Read(len),
            k => return Err(bad(format!("operation kind {k}"))),
        });
    }
    Ok(Some((address, ops)))
}

/// Serves requests on `stream` with `bus` until the peer closes it or sends a
/// malformed frame (an error). Each request is carried out as one transaction.
pub fn serve<B: I2c>(stream: &mut (impl Read + Write), bus: &mut B) -> std::io::Result<u64> {
    let mut served = 0;
    while let Some(request) = read_request(stream)? {
        stream.write_all(&carry_out(bus, request))?;
        served += 1;
    }
    Ok(served)
}

/// [`serve`] on a TCP connection, with a watchdog: when the agent has sent
/// nothing for `silence` (a hung or killed agent, a cut link) or when the
/// connection ends, `stop` is called once on the bus (it stops the wheels), and
/// again after every later silence. Returns the transactions served.
pub fn serve_guarded<B: I2c>(
    stream: &mut TcpStream,
    bus: &mut B,
    silence: Duration,
    stop: &mut dyn FnMut(&mut B),
) -> std::io::Result<u64> {
    stream.set_read_timeout(Some(silence))?;
    let mut served = 0;
    let mut stopped = false;
    loop {
        // Wait for the first byte of a request, the watchdog running.
        let mut first = [0u8; 1];
        match stream.read(&mut first) {
            Ok(0) => break,
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                if !stopped {
                    stop(bus);
                    stopped = true;
                }
                continue;
            }
            Err(e) => {
                stop(bus);
                return Err(e);
            }
        }
        stopped = false;
        // The rest of the request is read as one.
        let mut chained = std::io::Read::chain(&first[..], &mut *stream);
        let request = read_request(&mut chained);
        let request = match request {
            Ok(Some(r)) => r,
            Ok(None) => break,
            Err(e) => {
                stop(bus);
                return Err(e);
            }
        };
        let reply = carry_out(bus, request);
        if let Err(e) = stream.write_all(&reply) {
            stop(bus);
            return Err(e);
        }
        served += 1;
    }
    stop(bus);
    Ok(served)
}

/// One request carried out on `bus` as one transaction: the reply frame.
fn carry_out<B: I2c>(bus: &mut B, (address, ops): (u8, Vec<RequestOp>)) -> Vec<u8> {
    let mut buffers: Vec<Vec<u8>> = ops
        .iter()
        .map(|op| match op {
            RequestOp::Write(b) => b.clone(),
            RequestOp::Read(n) => vec![0u8; *n],
        })
        .collect();
    let result = {
        let mut operations: Vec<Operation<'_>> = ops
            .iter()
            .zip(buffers.iter_mut())
            .map(|(op, buf)| match op {
                RequestOp::Write(_) => Operation::Write(buf),
                RequestOp::Read(_) => Operation::Read(buf),
            })
            .collect();
        bus.transaction(address, &mut operations)
            .map_err(|e| embedded_hal::i2c::Error::kind(&e))
    };
    let mut reply = vec![status_of(&result)];
    if result.is_ok() {
        for (op, buf) in ops.iter().zip(&buffers) {
            if matches!(op, RequestOp::Read(_)) {
                reply.extend_from_slice(buf);
            }
        }
    }
    reply
}

/// Why a relayed transaction failed.
#[derive(Debug)]
pub enum RelayError {
    /// The robot's bus said so.
    Bus(ErrorKind),
    /// The connection to the relay failed or the reply was malformed.
    Link(String),
    /// The transaction does not fit the framing.
    TooLarge,
}

impl std::fmt::Display for RelayError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RelayError::Bus(k) => write!(f, "the robot's bus: {k:?}"),
            RelayError::Link(why) => write!(f, "the relay: {why}"),
            RelayError::TooLarge => write!(
                f,
                "a transaction beyond the relay's limits ({MAX_OPERATIONS} operations of {MAX_LENGTH} bytes)"
            ),
        }
    }
}

impl std::error::Error for RelayError {}

impl embedded_hal::i2c::Error for RelayError {
    fn kind(&self) -> ErrorKind {
        match self {
            RelayError::Bus(k) => *k,
            _ => ErrorKind::Other,
        }
    }
}

/// The agent's side of a relay: an I2C bus at a TCP address.
pub struct RelayBus {
    addr: SocketAddr,
    timeout: Duration,
    stream: Option<TcpStream>,
}

impl RelayBus {
    /// A bus at the relay `addr`; dials at once, so a wrong address is an error
    /// here. `timeout` bounds each connect, read and write.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> std::io::Result<RelayBus> {
        let mut bus = RelayBus {
            addr,
            timeout,
            stream: None,
        };
        bus.dial()?;
        Ok(bus)
    }

    fn dial(&mut self) -> std::io::Result<&mut TcpStream> {
        if self.stream.is_none() {
            let s = TcpStream::connect_timeout(&self.addr, self.timeout)?;
            s.set_nodelay(true)?;
            s.set_read_timeout(Some(self.timeout))?;
            s.set_write_timeout(Some(self.timeout))?;
            self.stream = Some(s);
        }
        Ok(self.stream.as_mut().expect("set above"))
    }

    fn exchange(&mut self, frame: &[u8], reads: usize) -> Result<Vec<u8>, RelayError> {
        let link = |e: std::io::Error| RelayError::Link(e.to_string());
        let stream = self.dial().map_err(link)?;
        stream.write_all(frame).map_err(link)?;
        let mut status = [0u8; 1];
        stream.read_exact(&mut status).map_err(link)?;
        match result_of(status[0]) {
            None => Err(RelayError::Link(format!("unknown status {}", status[0]))),
            Some(Err(kind)) => Err(RelayError::Bus(kind)),
            Some(Ok(())) => {
                let mut data = vec![0u8; reads];
                stream.read_exact(&mut data).map_err(link)?;
                Ok(data)
            }
        }
    }
}

impl ErrorType for RelayBus {
    type Error = RelayError;
}

impl I2c for RelayBus {
    fn transaction(
        &mut self,
        address: u8,
        operations: &mut [Operation<'_>],
    ) -> Result<(), RelayError> {
        let frame = request(address, operations).ok_or(RelayError::TooLarge)?;
        let reads: usize = operations
            .iter()
            .map(|op| match op {
                Operation::Read(b) => b.len(),
                Operation::Write(_) => 0,
            })
            .sum();
        let data = match self.exchange(&frame, reads) {
            Ok(d) => d,
            Err(e) => {
                if matches!(e, RelayError::Link(_)) {
                    // Out of step with the relay: dial again next time.
                    self.stream = None;
                }
                return Err(e);
            }
        };
        let mut at = 0;
        for op in operations.iter_mut() {
            if let Operation::Read(b) = op {
                b.copy_from_slice(&data[at..at + b.len()]);
                at += b.len();
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::fake;

    #[test]
    fn a_request_frame_is_worked_out_by_hand() {
        // Khepera III: read register 0x38 of the left motor (write 1, read 1).
        let mut buf = [0u8; 1];
        let frame = request(
            0x29,
            &[Operation::Write(&[0x38]), Operation::Read(&mut buf)],
        )
        .unwrap();
        assert_eq!(frame, vec![0x29, 2, 0, 1, 0, 0x38, 1, 1, 0]);
        let mut r = &frame[..];
        assert_eq!(
            read_request(&mut r).unwrap(),
            Some((0x29, vec![RequestOp::Write(vec![0x38]), RequestOp::Read(1)]))
        );
        assert!(request(0x80, &[Operation::Write(&[1])]).is_none());
        assert!(request(0x29, &[]).is_none());
    }

    #[test]
    fn malformed_requests_are_refused_not_obeyed() {
        for bad in [
            vec![0x29, 0],             // no operation
            vec![0x29, 17],            // too many
            vec![0xff, 1, 0, 1, 0, 0], // not 7-bit
            vec![0x29, 1, 7, 1, 0],    // unknown kind
            vec![0x29, 1, 1, 0, 2],    // 512 bytes
            vec![0x29, 1, 0, 4, 0, 1], // a write cut short
        ] {
            let mut r = &bad[..];
            assert!(read_request(&mut r).is_err(), "{bad:?}");
        }
        let mut empty: &[u8] = &[];
        assert_eq!(read_request(&mut empty).unwrap(), None);
    }

    #[test]
    fn statuses_round_trip() {
        for k in [
            Ok(()),
            Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)),
            Err(ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data)),
            Err(ErrorKind::ArbitrationLoss),
            Err(ErrorKind::Other),
        ] {
            assert_eq!(result_of(status_of(&k)), Some(k));
        }
        assert_eq!(result_of(9), None);
    }

    struct Echo(Vec<u8>);
    impl fake::Device for Echo {
        fn write(&mut self, bytes: &[u8]) {
            self.0 = bytes.to_vec();
        }
        fn read(&mut self, buf: &mut [u8]) {
            for (i, b) in buf.iter_mut().enumerate() {
                *b = self.0.get(i).copied().unwrap_or(0xee);
            }
        }
    }

    /// A motor register file that records writes `[register, value]`.
    struct Motor(std::sync::Arc<std::sync::Mutex<[u8; 64]>>);
    impl fake::Device for Motor {
        fn write(&mut self, bytes: &[u8]) {
            if let [r, v] = bytes {
                self.0.lock().unwrap()[*r as usize] = *v;
            }
        }
        fn read(&mut self, _: &mut [u8]) {}
    }

    #[test]
    fn a_silent_or_gone_agent_has_its_wheels_stopped_by_the_relay() {
        use std::sync::{Arc, Mutex};
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let regs = Arc::new(Mutex::new([0u8; 64]));
        let r = regs.clone();
        let server = std::thread::spawn(move || {
            let mut bus = fake::Bus::default();
            bus.devices.insert(0x29, Box::new(Motor(r)));
            let (mut s, _) = listener.accept().unwrap();
            let stops = std::cell::Cell::new(0);
            let mut stop = |b: &mut fake::Bus| {
                stops.set(stops.get() + 1);
                for (m, w) in crate::body::khepera3::stop_writes(0x29, 0x29) {
                    let _ = b.write(m, &w);
                }
            };
            let served = serve_guarded(&mut s, &mut bus, Duration::from_millis(100), &mut stop);
            (served.unwrap(), stops.get())
        });
        let set_point = |regs: &Mutex<[u8; 64]>| {
            let g = regs.lock().unwrap();
            i32::from_le_bytes([g[0x2F], g[0x30], g[0x31], g[0x32]])
        };
        let mut relay = RelayBus::connect(addr, Duration::from_secs(2)).unwrap();
        for w in crate::body::khepera3::write32(0x2F, 5760) {
            relay.write(0x29, &w).unwrap();
        }
        assert_eq!(set_point(&regs), 5760);
        // The agent goes silent: within the watchdog's time the wheel stops.
        std::thread::sleep(Duration::from_millis(300));
        assert_eq!(set_point(&regs), 0);
        // It speaks again: the set point holds while it does.
        for w in crate::body::khepera3::write32(0x2F, -3000) {
            relay.write(0x29, &w).unwrap();
        }
        assert_eq!(set_point(&regs), -3000);
        // It goes away: stopped again.
        drop(relay);
        let (served, stops) = server.join().unwrap();
        assert_eq!(set_point(&regs), 0);
        assert_eq!(served, 8);
        assert!(stops >= 2, "{stops}");
    }

    #[test]
    fn a_transaction_goes_through_a_real_tcp_relay_and_back() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let server = std::thread::spawn(move || {
            let mut bus = fake::Bus::default();
            bus.devices.insert(0x31, Box::new(Echo(Vec::new())));
            let (mut s, _) = listener.accept().unwrap();
            serve(&mut s, &mut bus).unwrap()
        });
        let mut relay = RelayBus::connect(addr, Duration::from_secs(2)).unwrap();
        let mut buf = [0u8; 3];
        relay.write_read(0x31, &[1, 2, 3], &mut buf).unwrap();
        assert_eq!(buf, [1, 2, 3]);
        // An absent device is a NACK of the address, carried over the link.
        let err = relay.write(0x2a, &[0x28, 1]).unwrap_err();
        assert_eq!(
            embedded_hal::i2c::Error::kind(&err),
            ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address)
        );
        drop(relay);
        assert_eq!(server.join().unwrap(), 2);
    }
}
