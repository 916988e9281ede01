//! The real-body edge of `robot-agent`: opening a Khepera over the Linux I2C
//! bus or a TCP relay, the wall-clock deadlines of the control ticks, the
//! signals that stop the wheels, `replay` and `relay`. The decisions (what to
//! drive, when a failing bus ends the run) are [`robot_agent::realtime`]'s.

use std::net::ToSocketAddrs;
use std::time::Duration;

use anyhow::{bail, Context};
use robot_agent::body::{khepera3, khepera4, relay, Body, BodyError, Kind, Reading};
use serde_json::json;
use tokio::time::Instant;

/// How to reach the robot's body.
#[derive(Debug, Clone, clap::Args)]
pub struct BodyArgs {
    /// The body: `sim` (a robot of a sim-world, in lockstep), `khepera3` or
    /// `khepera4` (a real robot over I2C, in real time, no world).
    #[arg(long, default_value = "sim", value_name = "KIND")]
    pub body: Kind,
    /// The robot's I2C bus: a Linux device such as /dev/i2c-0 (Khepera III) or
    /// /dev/i2c-3 (Khepera IV, unverified), or `tcp:HOST:PORT` for a relay on
    /// the robot (`robot-agent relay` there).
    #[arg(long, value_name = "BUS")]
    pub i2c: Option<String>,
    /// I2C addresses, hex: `DSPIC,LEFT,RIGHT` on a Khepera III (default
    /// 0x31,0x29,0x2a), `DSPIC` on a Khepera IV (default 0x30).
    #[arg(long, value_name = "LIST")]
    pub addresses: Option<String>,
    /// Khepera III: read the dsPIC's replies in one combined transfer with one
    /// extra byte (the EPFL toolbox's way) instead of size-then-body
    /// (libkorebot's). Unverified which one a robot needs.
    #[arg(long)]
    pub combined_reads: bool,
    /// Raw IR value × this = the 0..4095 scale of the controller (unverified: 1
    /// for 12-bit readings, 4 for 10-bit ones).
    #[arg(long, default_value_t = 1.0, value_name = "X")]
    pub ir_scale: f64,
    /// Top wheel speed of the body, m/s (set points are clamped to it).
    #[arg(long, default_value_t = 0.25, value_name = "M_S")]
    pub max_wheel_speed: f64,
    /// Failed body ticks in a row after which the agent stops the wheels and
    /// leaves (one failed tick reuses the last readings).
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub max_bus_failures: u32,
    /// The wheels' watchdog. Nothing on a Khepera stops its wheels when the
    /// program driving them dies: with the watchdog the agent reaches the bus
    /// through a child process (`robot-agent relay --once` on 127.0.0.1, in
    /// its own process group) that stops the wheels when the agent is
    /// SIGKILLed, hangs or goes silent for `--watchdog-ms`, and then exits.
    /// `auto`: for a local bus (/dev/i2c-N); a `tcp:` relay has its own
    /// watchdog. `on`: for a `tcp:` bus too. `off`: the agent drives the bus
    /// itself (a SIGKILLed agent then leaves the wheels turning).
    #[arg(long, value_enum, default_value_t = Watchdog::Auto, value_name = "WHEN")]
    pub watchdog: Watchdog,
    /// Milliseconds without a bus transaction after which the watchdog stops
    /// the wheels (the agent reads its body every control period: 32 ms on a
    /// Khepera III, 8 ms on a Khepera IV).
    #[arg(long, default_value_t = 250, value_name = "MS")]
    pub watchdog_ms: u64,
}

/// When the agent reaches its bus through a watchdog child (`--watchdog`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Watchdog {
    /// For a local bus, not for a `tcp:` relay (which has its own).
    Auto,
    /// Always.
    On,
    /// Never: the agent drives the bus itself.
    Off,
}

/// A body, whichever bus it is on.
pub type DynBody = Box<dyn Body<Error = BodyError> + Send>;

fn hex(s: &str) -> anyhow::Result<u8> {
    let t = s.trim();
    let t = t
        .strip_prefix("0x")
        .or_else(|| t.strip_prefix("0X"))
        .unwrap_or(t);
    u8::from_str_radix(t, 16)
        .ok()
        .filter(|a| *a <= 0x7f)
        .with_context(|| format!("`{s}` is not a 7-bit I2C address in hex (such as 0x31)"))
}

/// `--addresses`: a comma-separated list of 7-bit hex addresses (none if absent).
fn addresses(list: Option<&str>) -> anyhow::Result<Vec<u8>> {
    list.map_or(Ok(Vec::new()), |l| l.split(',').map(hex).collect())
}

/// Opens and starts the body `args` names (a real one).
pub fn open(args: &BodyArgs) -> anyhow::Result<DynBody> {
    let Some(bus) = args.i2c.as_deref() else {
        bail!(
            "`--body {}` needs `--i2c BUS`: the robot's /dev/i2c-N, or tcp:HOST:PORT of a relay",
            args.body
        );
    };
    if !(args.ir_scale.is_finite() && args.ir_scale > 0.0) {
        bail!(
            "`--ir-scale` must be a positive number, got {}",
            args.ir_scale
        );
    }
    if !(args.max_wheel_speed.is_finite() && args.max_wheel_speed > 0.0) {
        bail!(
            "`--max-wheel-speed` must be a positive number, got {}",
            args.max_wheel_speed
        );
    }
    let addresses = addresses(args.addresses.as_deref())?;
    let guarded = match args.watchdog {
        Watchdog::Auto => !bus.starts_with("tcp:"),
        Watchdog::On => true,
        Watchdog::Off => false,
    };
    if guarded {
        let at = watchdog(args, bus)?;
        let b = relay::RelayBus::connect(at, Duration::from_millis(500))
            .with_context(|| format!("connecting to the wheels' watchdog at {at}"))?;
        return start(args, b, &addresses);
    }
    if let Some(addr) = bus.strip_prefix("tcp:") {
        let at = addr
            .to_socket_addrs()
            .with_context(|| format!("`--i2c {bus}`: not a HOST:PORT"))?
            .next()
            .with_context(|| format!("`--i2c {bus}`: no address"))?;
        let b = relay::RelayBus::connect(at, Duration::from_millis(500))
            .with_context(|| format!("connecting to the I2C relay at {at}"))?;
        start(args, b, &addresses)
    } else {
        open_linux(args, bus, &addresses)
    }
}

/// Starts the wheels' watchdog for `bus`: this binary's `relay --once` on a
/// free port of 127.0.0.1, in its own process group (a Ctrl-C for the agent
/// must not kill it first: the agent stops the wheels through it). Returns
/// where it listens. It ends after the agent's connection does, wheels stopped.
fn watchdog(args: &BodyArgs, bus: &str) -> anyhow::Result<std::net::SocketAddr> {
    use std::io::BufRead;
    use std::os::unix::process::CommandExt;
    if args.watchdog_ms == 0 {
        bail!("`--watchdog-ms` must be at least 1");
    }
    let exe = std::env::current_exe().context("finding this binary to start the watchdog")?;
    let mut command = std::process::Command::new(exe);
    command.args([
        "relay",
        "--once",
        "--body",
        args.body.name(),
        "--i2c",
        bus,
        "--listen",
        "127.0.0.1:0",
        "--silence-ms",
        &args.watchdog_ms.to_string(),
    ]);
    if let Some(list) = &args.addresses {
        command.args(["--addresses", list]);
    }
    let mut child = command
        .process_group(0)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .context("starting the wheels' watchdog (robot-agent relay --once)")?;
    let stdout = child.stdout.take().expect("piped");
    let mut line = String::new();
    std::io::BufReader::new(stdout)
        .read_line(&mut line)
        .context("reading the watchdog's first line")?;
    let listen = serde_json::from_str::<serde_json::Value>(&line)
        .ok()
        .and_then(|v| v["listen"].as_str().map(str::to_string));
    let Some(listen) = listen else {
        let status = child.wait().ok();
        bail!(
            "the wheels' watchdog did not start (its status: {status:?}; its error is above);              `--watchdog off` drives the bus without it"
        );
    };
    tracing::info!(%listen, pid = child.id(), "wheels' watchdog started");
    // Reaped when it ends.
    std::thread::spawn(move || child.wait());
    listen
        .parse()
        .with_context(|| format!("the watchdog's address `{listen}`"))
}

#[cfg(target_os = "linux")]
fn open_linux(args: &BodyArgs, bus: &str, addresses: &[u8]) -> anyhow::Result<DynBody> {
    let b = robot_agent::body::linux::LinuxBus::open(std::path::Path::new(bus))?;
    start(args, b, addresses)
}

#[cfg(not(target_os = "linux"))]
fn open_linux(_: &BodyArgs, bus: &str, _: &[u8]) -> anyhow::Result<DynBody> {
    bail!("`--i2c {bus}`: a local I2C bus needs Linux; use a relay (tcp:HOST:PORT)")
}

fn start<B>(args: &BodyArgs, bus: B, addresses: &[u8]) -> anyhow::Result<DynBody>
where
    B: embedded_hal::i2c::I2c + Send + 'static,
{
    Ok(match args.body {
        Kind::Sim => bail!("`--body sim` has no I2C bus: it is a robot of sim-world"),
        Kind::Khepera3 => {
            let mut c = khepera3::Config {
                ir_scale: args.ir_scale,
                max_wheel_speed: args.max_wheel_speed,
                ..khepera3::Config::default()
            };
            if args.combined_reads {
                c.framing = khepera3::Framing::Combined;
            }
            match addresses {
                [] => {}
                [d, l, r] => (c.dspic, c.left, c.right) = (*d, *l, *r),
                _ => bail!("`--addresses`: a Khepera III takes three, DSPIC,LEFT,RIGHT"),
            }
            let k = khepera3::Khepera3::start(bus, c).context("starting the Khepera III")?;
            tracing::info!(firmware = k.firmware(), "Khepera III started");
            Box::new(k)
        }
        Kind::Khepera4 => {
            let mut c = khepera4::Config {
                ir_scale: args.ir_scale,
                max_wheel_speed: args.max_wheel_speed,
                ..khepera4::Config::default()
            };
            match addresses {
                [] => {}
                [d] => c.dspic = *d,
                _ => bail!("`--addresses`: a Khepera IV takes one, DSPIC"),
            }
            Box::new(khepera4::Khepera4::start(bus, c).context("starting the Khepera IV")?)
        }
    })
}

/// The body, whose wheels are stopped when this is dropped: at the end of the
/// run, on an error, and while a panic unwinds.
pub struct Wheels {
    body: DynBody,
}

impl Wheels {
    /// Takes charge of `body`.
    pub fn new(body: DynBody) -> Wheels {
        Wheels { body }
    }

    /// The body's sensors.
    pub fn sensors(&self) -> usize {
        self.body.sensors()
    }

    /// One reading (the error as text, for the learner's counters).
    pub fn read(&mut self) -> Result<Reading, String> {
        self.body.read().map_err(|e| e.to_string())
    }

    /// Sets the wheel speeds.
    pub fn drive(&mut self, left: f64, right: f64) -> Result<(), String> {
        self.body.drive(left, right).map_err(|e| e.to_string())
    }

    /// Stops the wheels, trying three times; a failure is logged.
    pub fn stop(&mut self) {
        for attempt in 1..=3 {
            match self.body.stop() {
                Ok(()) => return,
                Err(e) => tracing::error!(attempt, "could not stop the wheels: {e}"),
            }
        }
    }
}

impl Drop for Wheels {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The control ticks' deadlines start + k·period on the wall clock: no drift,
/// and a tick that runs past later deadlines skips them (counted).
pub struct Deadlines {
    period: Duration,
    start: Instant,
    k: u64,
}

impl Deadlines {
    /// Deadlines every `period`, the first one now.
    pub fn new(period: Duration) -> Deadlines {
        Deadlines {
            period,
            start: Instant::now(),
            k: 0,
        }
    }

    /// Waits for the next deadline: how late it was met, and how many deadlines
    /// were skipped before it.
    pub async fn next(&mut self) -> (Duration, u64) {
        let deadline = self.start + self.period * self.k as u32;
        tokio::time::sleep_until(deadline).await;
        let late = Instant::now().saturating_duration_since(deadline);
        let skipped = (late.as_nanos() / self.period.as_nanos().max(1)) as u64;
        // The tick runs for this deadline; later ones it is already past go by.
        self.k += 1 + skipped;
        (late, skipped)
    }
}

/// SIGINT and SIGTERM, which stop the wheels before the process leaves.
pub struct Signals {
    #[cfg(unix)]
    term: tokio::signal::unix::Signal,
    #[cfg(unix)]
    int: tokio::signal::unix::Signal,
}

impl Signals {
    /// Starts listening.
    pub fn new() -> anyhow::Result<Signals> {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{signal, SignalKind};
            Ok(Signals {
                term: signal(SignalKind::terminate()).context("listening for SIGTERM")?,
                int: signal(SignalKind::interrupt()).context("listening for SIGINT")?,
            })
        }
        #[cfg(not(unix))]
        Ok(Signals {})
    }

    /// The next signal's name.
    pub async fn recv(&mut self) -> &'static str {
        #[cfg(unix)]
        {
            tokio::select! {
                _ = self.term.recv() => "SIGTERM",
                _ = self.int.recv() => "SIGINT",
            }
        }
        #[cfg(not(unix))]
        {
            let _ = tokio::signal::ctrl_c().await;
            "Ctrl-C"
        }
    }
}

/// Flags of `robot-agent replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The learned controller: a run's summary.json (its `best_weights`) or a
    /// TOML file with `weights = [...]`, learned for this kind of body.
    #[arg(long, value_name = "FILE")]
    pub weights: std::path::PathBuf,
    /// Seconds to run (0: until SIGINT or SIGTERM).
    #[arg(long, default_value_t = 0.0)]
    pub seconds: f64,
    /// Control period, ms.
    #[arg(long, default_value_t = 32.0, value_name = "MS")]
    pub period_ms: f64,
    /// The body.
    #[command(flatten)]
    pub body: BodyArgs,
}

/// Runs a learned controller on a body without learning.
pub async fn replay(a: ReplayArgs) -> anyhow::Result<()> {
    if a.body.body == Kind::Sim {
        bail!(
            "`replay --body sim`: a simulated robot replays in `coordinator bench-sim --controller FILE`; \
             here give --body khepera3 or khepera4"
        );
    }
    let valid =
        a.period_ms.is_finite() && a.period_ms > 0.0 && a.seconds.is_finite() && a.seconds >= 0.0;
    if !valid {
        bail!("`--period-ms` must be positive and `--seconds` 0 or positive");
    }
    let sensors = a.body.body.sensors();
    let text = std::fs::read_to_string(&a.weights)
        .with_context(|| format!("reading {}", a.weights.display()))?;
    let weights = robot_agent::parse_weights_for(sensors, &text, &a.weights.display().to_string())?;
    let mut wheels = Wheels::new(open(&a.body)?);
    let mut controller =
        robot_agent::Controller::for_sensors(wheels.sensors(), &weights, a.body.max_wheel_speed);
    let period = Duration::from_secs_f64(a.period_ms / 1e3);
    let total = (a.seconds * 1e3 / a.period_ms).round() as u64;
    let mut deadlines = Deadlines::new(period);
    let mut signals = Signals::new()?;
    let (mut ticks, mut errors, mut skipped) = (0u64, 0u64, 0u64);
    let (mut late_sum, mut late_max, mut speed_sum) = (0.0f64, 0.0f64, 0.0f64);
    let mut last: Option<Reading> = None;
    let why = loop {
        if total > 0 && ticks >= total {
            break "done";
        }
        tokio::select! {
            biased;
            s = signals.recv() => break s,
            (late, skip) = deadlines.next() => {
                ticks += 1;
                skipped += skip;
                late_sum += late.as_secs_f64();
                late_max = late_max.max(late.as_secs_f64());
                let reading = match wheels.read() {
                    Ok(r) => Some(r),
                    Err(e) => {
                        errors += 1;
                        tracing::warn!("body read failed: {e}");
                        last.take()
                    }
                };
                let (l, r) = match &reading {
                    Some(r) => {
                        speed_sum += (r.wheel_speeds[0] + r.wheel_speeds[1]) / 2.0;
                        controller.step(&r.ir)
                    }
                    None => (0.0, 0.0),
                };
                if reading.is_some() {
                    last = reading;
                }
                if let Err(e) = wheels.drive(l, r) {
                    errors += 1;
                    tracing::warn!("body drive failed: {e}");
                }
                if errors > a.body.max_bus_failures as u64 && ticks == errors {
                    break "the body never answered";
                }
            }
        }
    };
    wheels.stop();
    let n = ticks.max(1) as f64;
    println!(
        "{}",
        json!({
            "event": "replayed", "why": why, "ticks": ticks, "period_ms": a.period_ms,
            "mean_late_ms": late_sum / n * 1e3, "max_late_ms": late_max * 1e3,
            "skipped": skipped, "body_errors": errors,
            "mean_measured_speed_m_s": speed_sum / n,
        })
    );
    Ok(())
}

/// Flags of `robot-agent relay`.
#[derive(Debug, clap::Args)]
pub struct RelayArgs {
    /// The robot's I2C bus, such as /dev/i2c-0 (or `tcp:HOST:PORT` of another
    /// relay).
    #[arg(long, value_name = "BUS")]
    pub i2c: String,
    /// Address to listen on (one agent at a time).
    #[arg(long, default_value = "0.0.0.0:7700", value_name = "HOST:PORT")]
    pub listen: String,
    /// The robot, whose wheels the relay stops when its agent goes silent or
    /// away: khepera3 or khepera4.
    #[arg(long, value_name = "KIND")]
    pub body: Kind,
    /// Its I2C addresses, as for learning (`DSPIC,LEFT,RIGHT` on a Khepera III,
    /// `DSPIC` on a Khepera IV).
    #[arg(long, value_name = "LIST")]
    pub addresses: Option<String>,
    /// Milliseconds without a request after which the wheels are stopped (the
    /// agent ticks every 32 ms while it learns).
    #[arg(long, default_value_t = 500, value_name = "MS")]
    pub silence_ms: u64,
    /// Serve one agent, then exit (the wheels' watchdog that an agent starts
    /// for itself, `robot-agent --watchdog`).
    #[arg(long)]
    pub once: bool,
}

/// The writes (address, bytes) that stop a body's wheels.
fn stop_writes(body: Kind, addresses: &[u8]) -> anyhow::Result<Vec<(u8, Vec<u8>)>> {
    let k3 = |l, r| {
        khepera3::stop_writes(l, r)
            .into_iter()
            .map(|(a, w)| (a, w.to_vec()))
            .collect()
    };
    let k4 = |d| vec![(d, khepera4::set_points(0, 0).to_vec())];
    Ok(match (body, addresses) {
        (Kind::Khepera3, []) => k3(0x29, 0x2a),
        (Kind::Khepera3, [_, l, r]) => k3(*l, *r),
        (Kind::Khepera4, []) => k4(0x30),
        (Kind::Khepera4, [d]) => k4(*d),
        (Kind::Sim, _) => bail!("`relay --body sim`: a relay serves a real robot's bus"),
        _ => bail!("`--addresses`: DSPIC,LEFT,RIGHT on a Khepera III, DSPIC on a Khepera IV"),
    })
}

/// Serves the robot's I2C bus over TCP, one connection at a time (one only
/// with `--once`), stopping the wheels whenever the agent goes silent or away.
pub async fn relay(a: RelayArgs) -> anyhow::Result<()> {
    let addresses = addresses(a.addresses.as_deref())?;
    let stops = stop_writes(a.body, &addresses)?;
    if a.silence_ms == 0 {
        bail!("`--silence-ms` must be at least 1");
    }
    if let Some(addr) = a.i2c.strip_prefix("tcp:") {
        let at = addr
            .to_socket_addrs()
            .with_context(|| format!("`--i2c {}`: not a HOST:PORT", a.i2c))?
            .next()
            .with_context(|| format!("`--i2c {}`: no address", a.i2c))?;
        let bus = relay::RelayBus::connect(at, Duration::from_millis(500))
            .with_context(|| format!("connecting to the I2C relay at {at}"))?;
        return relay_on(&a, bus, &stops);
    }
    #[cfg(target_os = "linux")]
    {
        let bus = robot_agent::body::linux::LinuxBus::open(std::path::Path::new(&a.i2c))?;
        relay_on(&a, bus, &stops)
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = stops;
        bail!("`relay --i2c {}`: a local I2C bus needs Linux", a.i2c)
    }
}

/// The first connection to `listener` within `limit`.
fn accept_within(
    listener: &std::net::TcpListener,
    limit: Duration,
) -> anyhow::Result<(std::net::TcpStream, std::net::SocketAddr)> {
    listener.set_nonblocking(true)?;
    let deadline = std::time::Instant::now() + limit;
    loop {
        match listener.accept() {
            Ok((stream, peer)) => {
                stream.set_nonblocking(false)?;
                return Ok((stream, peer));
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if std::time::Instant::now() >= deadline {
                    bail!("no agent connected within {} s", limit.as_secs());
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => return Err(e.into()),
        }
    }
}

fn relay_on<B: embedded_hal::i2c::I2c>(
    a: &RelayArgs,
    mut bus: B,
    stops: &[(u8, Vec<u8>)],
) -> anyhow::Result<()> {
    let listener = std::net::TcpListener::bind(&a.listen)
        .with_context(|| format!("listening on {}", a.listen))?;
    println!(
        "{}",
        json!({"event": "relaying", "i2c": a.i2c, "listen": listener.local_addr()?.to_string()})
    );
    let silence = Duration::from_millis(a.silence_ms);
    let mut stop = |b: &mut B| {
        for (address, bytes) in stops {
            if let Err(e) = b.write(*address, bytes) {
                tracing::error!("could not stop the wheels at {address:#04x}: {e:?}");
            }
        }
    };
    tokio::task::block_in_place(|| loop {
        let (mut stream, peer) = match a.once {
            // The agent that started it connects at once, or is gone.
            true => accept_within(&listener, Duration::from_secs(10))?,
            false => listener.accept()?,
        };
        stream.set_nodelay(true)?;
        tracing::info!(%peer, "agent connected");
        match relay::serve_guarded(&mut stream, &mut bus, silence, &mut stop) {
            Ok(n) => tracing::info!(%peer, transactions = n, "agent left; wheels stopped"),
            Err(e) => tracing::warn!(%peer, "connection closed: {e}; wheels stopped"),
        }
        if a.once {
            return Ok(());
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A body that records what it was told (no bus).
    struct Recorder(Arc<Mutex<Vec<(f64, f64)>>>);

    impl Body for Recorder {
        type Error = BodyError;
        fn sensors(&self) -> usize {
            9
        }
        fn read(&mut self) -> Result<Reading, BodyError> {
            Ok(Reading {
                ir: vec![0.0; 9],
                wheel_speeds: [0.0; 2],
            })
        }
        fn drive(&mut self, left: f64, right: f64) -> Result<(), BodyError> {
            self.0.lock().unwrap().push((left, right));
            Ok(())
        }
    }

    #[test]
    fn a_panic_while_driving_stops_the_wheels() {
        let log = Arc::new(Mutex::new(Vec::new()));
        let body: DynBody = Box::new(Recorder(log.clone()));
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
            let mut w = Wheels::new(body);
            w.drive(0.2, 0.1).unwrap();
            panic!("a bug mid-tick");
        }));
        assert!(r.is_err());
        assert_eq!(*log.lock().unwrap(), vec![(0.2, 0.1), (0.0, 0.0)]);
    }

    #[test]
    fn a_relay_knows_how_to_stop_each_body() {
        let k3 = stop_writes(Kind::Khepera3, &[]).unwrap();
        assert_eq!(k3.len(), 8);
        assert_eq!(k3[3], (0x29, vec![0x2F, 0]));
        assert_eq!(k3[7], (0x2a, vec![0x2F, 0]));
        assert_eq!(
            stop_writes(Kind::Khepera4, &[0x30]).unwrap(),
            vec![(0x30, vec![0x18, 0, 0, 0, 0])]
        );
        assert!(stop_writes(Kind::Sim, &[]).is_err());
        assert!(stop_writes(Kind::Khepera3, &[0x31]).is_err());
    }

    #[test]
    fn addresses_are_7_bit_hex() {
        assert_eq!(hex("0x31").unwrap(), 0x31);
        assert_eq!(hex("2a").unwrap(), 0x2a);
        assert!(hex("0x80").is_err());
        assert!(hex("zz").is_err());
    }
}
