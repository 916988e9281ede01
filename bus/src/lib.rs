//! The zenoh edge shared by the three binaries (sim-world, robot-agent,
//! coordinator): the common session flags, the session configuration of
//! ZENOH.md (peer mode, no multicast, gossip mesh, short lease), and the
//! [`Inbox`] every received message goes through ([`protocol::receive()`]: decode,
//! validate, check the key) with its drop counters.
//!
//! The pure parts ([`Drops`], [`Inbox`], [`PauseDetector`], [`config`]) are unit
//! tested here; the rest only moves bytes between zenoh and channels.
//!
//! This is the only crate besides the binaries' own edges that names zenoh; the
//! logic crates stay free of it, and `protocol` of any async runtime.
#![warn(missing_docs)]

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::Context;
use protocol::keys::{self, Key, Role};
use protocol::{Limits, Message};
/// The zenoh crate, so edges name one version of it.
pub use zenoh;

pub mod secure;

/// Session flags every binary takes, as zenoh's own examples do.
#[derive(Debug, Clone, clap::Args)]
pub struct ZenohArgs {
    /// Endpoints to connect to, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. tcp/0.0.0.0:0 on a robot (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// A zenoh configuration file (JSON5); the flags above are applied on top.
    #[arg(long = "zenoh-config", id = "zenoh_config", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Liveliness lease in ms: how fast others notice that this process hung.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    pub lease_ms: u64,
    /// `peer`: a full mesh of direct links (the world, or the coordinator of a
    /// run of real robots, is the meeting point); `client`: every message goes
    /// through the router given with `--connect` (`coordinator router`, or
    /// zenoh's `zenohd`), for networks where peers cannot reach each other.
    #[arg(long, value_enum, default_value = "peer")]
    pub mode: Mode,
    /// A run's certificate folder from `coordinator certs`: QUIC links only (TLS 1.3), both
    /// ends showing a certificate of the run's CA, and the run's access control
    /// (each process may put only what its role says; anyone else gets nothing).
    /// Endpoints are then quic/HOST:PORT.
    #[arg(long, value_name = "DIR")]
    pub secure: Option<PathBuf>,
    /// Who this process is in a secured run (set by the binary, not a flag).
    #[arg(skip)]
    pub identity: Option<(String, secure::Identity)>,
}

/// How a process joins the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Mode {
    /// A peer of the mesh.
    #[default]
    Peer,
    /// A client of a router.
    Client,
}

impl ZenohArgs {
    /// These flags for process `identity` of run `run` (what `--secure` needs to
    /// pick its certificate and check the folder is the run's).
    pub fn member(&self, run: &str, identity: secure::Identity) -> ZenohArgs {
        let mut z = self.clone();
        z.identity = Some((run.to_string(), identity));
        z
    }

    /// The secured member these flags make, if `--secure` is given.
    pub fn secured(&self) -> anyhow::Result<Option<secure::Member>> {
        let Some(dir) = &self.secure else {
            return Ok(None);
        };
        let Some((run, identity)) = &self.identity else {
            anyhow::bail!("--secure is not supported by this command");
        };
        Ok(Some(secure::Member {
            dir: dir.clone(),
            run: run.clone(),
            identity: *identity,
        }))
    }

    /// These flags with `file` as the zenoh configuration, if given (for binaries
    /// whose `--config` names the zenoh file).
    pub fn with_config(&self, file: Option<&std::path::Path>) -> ZenohArgs {
        let mut z = self.clone();
        if let Some(f) = file {
            z.config = Some(f.to_path_buf());
        }
        z
    }
}

pub use protocol::lease::PauseDetector;

/// A [`PauseDetector`] on a 100 ms timer. Poll [`PauseGuard::tick`] from the
/// event loop it guards, first in a biased `select!`.
///
/// The loop's own gaps are not enough: a loop held in a blocking send (zenoh
/// blocks a `CongestionControl::Block` put while a peer's queue is full) looks
/// just like a stopped process, though the process kept its lease. So a
/// thread of its own beats every 100 ms too, and a gap of the loop counts as a
/// pause only if that thread was held as long: only a stopped (or starved)
/// process holds every thread.
pub struct PauseGuard {
    interval: tokio::time::Interval,
    detector: PauseDetector,
    beat: std::sync::Arc<Heartbeat>,
}

/// What [`PauseGuard`]'s thread shares with it: milliseconds since `start`.
struct Heartbeat {
    start: std::time::Instant,
    /// The thread's last beat.
    last_ms: std::sync::atomic::AtomicU64,
    /// The longest gap between its beats since the loop last looked.
    worst_ms: std::sync::atomic::AtomicU64,
    stop: std::sync::atomic::AtomicBool,
}

impl Heartbeat {
    fn now_ms(&self) -> u64 {
        self.start.elapsed().as_millis() as u64
    }
}

impl PauseGuard {
    /// A guard for a process announcing `lease_ms`.
    pub fn new(lease_ms: u64) -> PauseGuard {
        use std::sync::atomic::Ordering::Relaxed;
        let mut interval = tokio::time::interval(std::time::Duration::from_millis(100));
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let beat = std::sync::Arc::new(Heartbeat {
            start: std::time::Instant::now(),
            last_ms: 0.into(),
            worst_ms: 0.into(),
            stop: false.into(),
        });
        let b = beat.clone();
        let spawned = std::thread::Builder::new()
            .name("pause-guard".into())
            .spawn(move || {
                while !b.stop.load(Relaxed) {
                    std::thread::sleep(std::time::Duration::from_millis(100));
                    let now = b.now_ms();
                    let gap = now.saturating_sub(b.last_ms.swap(now, Relaxed));
                    b.worst_ms.fetch_max(gap, Relaxed);
                }
            });
        if let Err(e) = spawned {
            // Without the thread every long gap of the loop counts, as before.
            tracing::warn!("no pause-guard thread ({e}): a blocked send may look like a pause");
            beat.stop.store(true, Relaxed);
        }
        PauseGuard {
            interval,
            detector: PauseDetector::new(lease_ms),
            beat,
        }
    }

    /// Completes every 100 ms: `Err(gap)` if the process was away for longer than
    /// the limit since the last tick.
    pub async fn tick(&mut self) -> Result<(), std::time::Duration> {
        use std::sync::atomic::Ordering::Relaxed;
        self.interval.tick().await;
        let b = &self.beat;
        let now = b.now_ms();
        let worst = b.worst_ms.swap(0, Relaxed);
        let Err(gap) = self.detector.tick(std::time::Duration::from_millis(now)) else {
            return Ok(());
        };
        let limit = self.detector.limit().as_millis() as u64;
        // The thread was held too (it has not beaten since, or it saw the gap):
        // the whole process was stopped. Without a thread, the loop decides.
        let held = b.stop.load(Relaxed)
            || now.saturating_sub(b.last_ms.load(Relaxed)) > limit
            || worst > limit;
        if held {
            Err(gap)
        } else {
            tracing::warn!(
                held_ms = gap.as_millis() as u64,
                "the event loop was held (a blocked send?) while the process ran: not a pause"
            );
            Ok(())
        }
    }
}

impl Drop for PauseGuard {
    fn drop(&mut self) {
        self.beat
            .stop
            .store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

/// The default endpoint of the world.
pub const WORLD_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Builds the session configuration: peer mode, multicast scouting off, gossip
/// on with `greater-zid` between peers (one link per pair), the lease, and the
/// endpoints (`default_listen` / `default_connect` when the flags give none).
pub fn config(
    args: &ZenohArgs,
    default_listen: &[&str],
    default_connect: &[&str],
) -> anyhow::Result<zenoh::Config> {
    let mut c = match &args.config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("reading zenoh configuration {}", path.display()))?,
        None => zenoh::Config::default(),
    };
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("zenoh configuration `{key}` = {value}: {e}"))
    };
    let client = args.mode == Mode::Client;
    let member = args.secured()?;
    if member.is_some() && client {
        anyhow::bail!(
            "--secure works in peer mode only: every peer checks what its direct neighbours send, \
             and a router would speak for everyone"
        );
    }
    if client && args.connect.is_empty() {
        anyhow::bail!(
            "`--mode client` needs `--connect ENDPOINT`: the router every message goes through"
        );
    }
    set(
        &mut c,
        "mode",
        if client { "\"client\"" } else { "\"peer\"" }.into(),
    )?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "scouting/gossip/enabled", "true".into())?;
    set(
        &mut c,
        "scouting/gossip/autoconnect_strategy",
        r#"{ peer: { to_router: "always", to_peer: "greater-zid" } }"#.into(),
    )?;
    set(&mut c, "transport/link/tx/lease", args.lease_ms.to_string())?;
    set(
        &mut c,
        "transport/link/tx/queue/congestion_control/block/wait_before_close",
        block_wait_us(args.lease_ms).to_string(),
    )?;
    // Reconnect quickly to a restarted world (zenoh's default backs off to 4 s).
    set(
        &mut c,
        "connect/retry",
        "{ period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2 }".into(),
    )?;
    let secured = member.is_some();
    let list = |given: &[String], default: &[&str]| -> anyhow::Result<String> {
        let v: Vec<String> = if given.is_empty() {
            default.iter().map(|s| s.to_string()).collect()
        } else {
            given.to_vec()
        };
        let v = if secured {
            v.iter()
                .map(|e| secure::endpoint(e, given.is_empty()))
                .collect::<anyhow::Result<_>>()?
        } else {
            v
        };
        Ok(serde_json::to_string(&v).expect("strings encode"))
    };
    // A client listens nowhere unless told to: it reaches everyone through its router.
    let default_listen: &[&str] = if client { &[] } else { default_listen };
    set(
        &mut c,
        "listen/endpoints",
        list(&args.listen, default_listen)?,
    )?;
    set(
        &mut c,
        "connect/endpoints",
        list(&args.connect, default_connect)?,
    )?;
    if let Some(m) = &member {
        let manifest = secure::check(m)?;
        secure::apply(&mut c, m, &manifest)?;
    }
    Ok(c)
}

/// How long (µs) a blocking put waits for room in a peer's queue before zenoh
/// closes the link to it: twice the lease. A peer that takes nothing for that
/// long is as good as gone (it has sent no keep-alive for a lease, or cannot
/// keep up); zenoh's default (5 s)
/// held the world's loop, and with it the whole swarm, for 5 s behind one
/// process that was starting up or stopped.
fn block_wait_us(lease_ms: u64) -> u64 {
    2 * lease_ms.max(100) * 1000
}

/// Opens a zenoh router listening on `listen`: the process every client of a
/// run connects to (`--mode client`), relaying between them. Multicast
/// scouting stays off; `lease_ms` as for every process.
pub async fn open_router(listen: &[String], lease_ms: u64) -> anyhow::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("zenoh configuration `{key}` = {value}: {e}"))
    };
    set(&mut c, "mode", "\"router\"".into())?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "transport/link/tx/lease", lease_ms.to_string())?;
    set(
        &mut c,
        "transport/link/tx/queue/congestion_control/block/wait_before_close",
        block_wait_us(lease_ms).to_string(),
    )?;
    set(
        &mut c,
        "listen/endpoints",
        serde_json::to_string(listen).expect("strings encode"),
    )?;
    zenoh::open(c)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("opening the zenoh router (is the endpoint free?)")
}

/// Opens a session with [`config`].
pub async fn open(
    args: &ZenohArgs,
    default_listen: &[&str],
    default_connect: &[&str],
) -> anyhow::Result<zenoh::Session> {
    let c = config(args, default_listen, default_connect)?;
    zenoh::open(c)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("opening the zenoh session (is the endpoint free / reachable?)")
}

/// Counts of dropped messages by kind; the first of each kind is logged as a
/// warning, every one at debug level, with why.
#[derive(Debug, Default)]
pub struct Drops {
    counts: Mutex<BTreeMap<String, u64>>,
}

impl Drops {
    /// Counts one drop of `kind` on `key`; returns whether it is the first of its
    /// kind.
    pub fn count(&self, kind: &str, key: &str, why: &str) -> bool {
        let mut c = self.counts.lock().expect("not poisoned");
        let n = c.entry(kind.to_string()).or_insert(0);
        *n += 1;
        tracing::debug!(kind, key, why, "dropped a message");
        if *n == 1 {
            tracing::warn!(
                kind,
                key,
                why,
                "dropped an invalid message (logged once per kind; RUST_LOG=debug logs all)"
            );
        }
        *n == 1
    }

    /// The counts so far.
    pub fn snapshot(&self) -> BTreeMap<String, u64> {
        self.counts.lock().expect("not poisoned").clone()
    }

    /// Total drops.
    pub fn total(&self) -> u64 {
        self.snapshot().values().sum()
    }
}

/// Where every received message of a run enters a process: through
/// [`protocol::receive()`] (decode, validate against the run's limits, check the
/// key's id against the payload's), refused ones counted in [`Drops`].
#[derive(Debug)]
pub struct Inbox {
    run: String,
    limits: Limits,
    drops: Drops,
}

impl Inbox {
    /// The inbox of run `run`, checking against `limits`.
    pub fn new(run: &str, limits: Limits) -> Inbox {
        Inbox {
            run: run.to_string(),
            limits,
            drops: Drops::default(),
        }
    }

    /// The run's limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The message in a received sample, or `None` (counted) if it is refused.
    pub fn take<T: Message>(&self, (key, bytes): &Received) -> Option<T> {
        match protocol::receive::<T>(&self.run, key, bytes, &self.limits) {
            Ok(m) => Some(m),
            Err(e) => {
                self.drops.count(e.kind(), key, &e.to_string());
                None
            }
        }
    }

    /// The robot whose agent process came into the run in progress, if `key`
    /// is its `back` token ([`keys::back`]) and the robot is of this run.
    pub fn back(&self, key: &str) -> Option<protocol::RobotId> {
        match keys::parse(&self.run, key) {
            Some(Key::Back(r)) if r < self.limits.robots => Some(r),
            _ => None,
        }
    }

    /// Who a liveliness token of this run belongs to: its role and id, the id
    /// within the run (robots below the robot count), or `None` (counted).
    pub fn alive(&self, key: &str) -> Option<(Role, u32)> {
        let parsed = match keys::parse(&self.run, key) {
            Some(Key::Alive(role, id)) => Some((role, id)),
            Some(Key::Started(r)) => Some((Role::Agent, r as u32)),
            // A process that came back says so beside its `alive` token: for
            // the agents ([`Inbox::back`]), no liveliness of its own.
            Some(Key::Back(_)) => return None,
            _ => None,
        };
        match parsed {
            Some((Role::Agent, id)) if id >= self.limits.robots as u32 => {
                self.drops
                    .count("robot-id", key, "no such robot in this run");
                None
            }
            Some(p) => Some(p),
            None => {
                self.drops
                    .count("foreign-key", key, "not a liveliness key of this run");
                None
            }
        }
    }

    /// The drop counters.
    pub fn drops(&self) -> &Drops {
        &self.drops
    }
}

/// Logs to stderr at the level of `RUST_LOG` (default `default_level`); call once
/// from `main`. Colour only on a terminal: a log file that a person reads after a
/// long run (`launch/spawn.sh` writes one per process) carries no escape codes.
pub fn init_tracing(default_level: &str) {
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_ansi(std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none())
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_level)),
        )
        .with_writer(std::io::stderr)
        .init();
}

/// The exit code of a binary's `main`: success, or the error printed with its
/// causes and failure.
pub fn exit_code(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// A received sample: its key and payload bytes.
pub type Received = (String, Vec<u8>);

/// Subscribes to `key`, forwarding every sample into a channel (the callback only
/// copies bytes, so zenoh's receive thread never blocks on us).
pub async fn subscribe(
    session: &zenoh::Session,
    key: &str,
) -> anyhow::Result<(
    zenoh::pubsub::Subscriber<()>,
    tokio::sync::mpsc::UnboundedReceiver<Received>,
)> {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let sub = session
        .declare_subscriber(key)
        .callback(move |s| {
            let _ = tx.send((
                s.key_expr().as_str().to_string(),
                s.payload().to_bytes().into_owned(),
            ));
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("subscribing to {key}"))?;
    Ok((sub, rx))
}

/// A liveliness change: the token's key and whether it appeared (`true`) or went.
pub type Alive = (String, bool);

/// Watches the liveliness tokens under `key` (with the ones already there).
pub async fn watch(
    session: &zenoh::Session,
    key: &str,
) -> anyhow::Result<(
    zenoh::pubsub::Subscriber<()>,
    tokio::sync::mpsc::UnboundedReceiver<Alive>,
)> {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let sub = session
        .liveliness()
        .declare_subscriber(key)
        .history(true)
        .callback(move |s| {
            let put = s.kind() == zenoh::sample::SampleKind::Put;
            let _ = tx.send((s.key_expr().as_str().to_string(), put));
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("watching liveliness of {key}"))?;
    Ok((sub, rx))
}

/// A publisher for lockstep traffic: express, blocking, high priority (ZENOH.md).
pub async fn fast_publisher(
    session: &zenoh::Session,
    key: String,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    session
        .declare_publisher(key.clone())
        .express(true)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::InteractiveHigh)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("declaring a publisher on {key}"))
}

/// A publisher of telemetry ([`protocol::telemetry`]): JSON, congestion control
/// *drop*, low priority, and nothing encoded or sent while no subscriber
/// matches its key, so that a run nobody watches pays almost nothing.
pub struct Telemetry {
    // Dropped first: the publisher takes its matching listeners with it.
    _listener: zenoh::matching::MatchingListener<()>,
    publisher: zenoh::pubsub::Publisher<'static>,
    matching: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Telemetry {
    /// Declares a telemetry publisher on `key`.
    pub async fn declare(session: &zenoh::Session, key: String) -> anyhow::Result<Telemetry> {
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .priority(zenoh::qos::Priority::DataLow)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("declaring a telemetry publisher on {key}"))?;
        let matching = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = matching.clone();
        let listener = publisher
            .matching_listener()
            .callback(move |status| {
                flag.store(status.matching(), std::sync::atomic::Ordering::Relaxed)
            })
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("watching the subscribers of {key}"))?;
        Ok(Telemetry {
            publisher,
            matching,
            _listener: listener,
        })
    }

    /// Whether anyone subscribes to this key now.
    pub fn wanted(&self) -> bool {
        self.matching.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Sends `message` as JSON if anyone subscribes; a failure is only logged
    /// (telemetry never stops a process).
    pub async fn send<T: serde::Serialize>(&self, message: &T) {
        if self.wanted() {
            self.send_always(message).await;
        }
    }

    /// Sends `message` as JSON whether or not a subscriber is known yet (for
    /// the rare messages a late subscriber must not miss, such as faults).
    pub async fn send_always<T: serde::Serialize>(&self, message: &T) {
        let bytes = protocol::telemetry::to_json(message);
        if let Err(e) = self.publisher.put(bytes).await {
            tracing::debug!("telemetry not sent: {e}");
        }
    }
}

/// Puts `bytes` on `key` (reliable, blocking when congested).
pub async fn put(session: &zenoh::Session, key: String, bytes: Vec<u8>) -> anyhow::Result<()> {
    session
        .put(key.clone(), bytes)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("publishing on {key}"))
}

/// Serves `replies()` on `key`: every query gets each payload as one reply.
pub async fn serve(
    session: &zenoh::Session,
    key: String,
    replies: impl Fn() -> Vec<Vec<u8>> + Send + Sync + 'static,
) -> anyhow::Result<zenoh::query::Queryable<()>> {
    let reply_key = key.clone();
    session
        .declare_queryable(&key)
        .callback(move |query| {
            use zenoh::Wait;
            for payload in replies() {
                let _ = query.reply(reply_key.clone(), payload).wait();
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("declaring the queryable {key}"))
}

/// Serves queries on `key` (which may hold wildcards) by their parameters:
/// `answer` gets a query's parameters (`a=1;b=2`) and gives the replies, each
/// on its own key (one that the query's key expression includes).
pub async fn serve_by(
    session: &zenoh::Session,
    key: String,
    answer: impl Fn(&str) -> Vec<Received> + Send + Sync + 'static,
) -> anyhow::Result<zenoh::query::Queryable<()>> {
    session
        .declare_queryable(&key)
        .callback(move |query| {
            use zenoh::Wait;
            for (reply_key, payload) in answer(query.parameters().as_str()) {
                let _ = query.reply(reply_key, payload).wait();
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("declaring the queryable {key}"))
}

/// Every reply to a query on `key` (which may hold wildcards) within `timeout`:
/// (key of the reply, payload).
pub async fn query_all(
    session: &zenoh::Session,
    key: &str,
    timeout: std::time::Duration,
) -> anyhow::Result<Vec<Received>> {
    let replies = session
        .get(key)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(timeout)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("querying {key}"))?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            out.push((
                sample.key_expr().as_str().to_string(),
                sample.payload().to_bytes().into_owned(),
            ));
        }
    }
    Ok(out)
}

/// The liveliness tokens alive now under `key`.
pub async fn tokens(
    session: &zenoh::Session,
    key: &str,
    timeout: std::time::Duration,
) -> anyhow::Result<Vec<String>> {
    let replies = session
        .liveliness()
        .get(key)
        .timeout(timeout)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("asking for the liveliness tokens {key}"))?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            out.push(sample.key_expr().as_str().to_string());
        }
    }
    Ok(out)
}

/// Asks the coordinator for the experiment of `run`, again every 300 ms, until
/// one answers or `patience` runs out.
pub async fn fetch_experiment(
    session: &zenoh::Session,
    run: &str,
    patience: std::time::Duration,
) -> anyhow::Result<protocol::Experiment> {
    if !protocol::is_run_name(run) {
        anyhow::bail!(
            "run name `{run}`: use 1 to 64 letters, digits, `-` or `_` (it is a chunk of every key)"
        );
    }
    let key = protocol::keys::config(run);
    let deadline = tokio::time::Instant::now() + patience;
    let drops = Drops::default();
    let mut refused: Option<String> = None;
    loop {
        let replies = session
            .get(&key)
            .timeout(std::time::Duration::from_millis(500))
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                let bytes = sample.payload().to_bytes();
                let from = sample.key_expr().as_str();
                match protocol::receive_experiment(run, from, &bytes) {
                    Ok(e) => return Ok(e),
                    Err(e) => {
                        drops.count(e.kind(), from, &e.to_string());
                        refused = Some(e.to_string());
                    }
                }
            }
        }
        if tokio::time::Instant::now() > deadline {
            if let Some(why) = refused {
                anyhow::bail!("the experiment served on {key} was refused: {why}");
            }
            anyhow::bail!(
                "nobody answered on {key} within {} s: start `coordinator run --transport zenoh --run {run}` (or launch/spawn.sh); \
                 once a run has started its agents answer too",
                patience.as_secs()
            );
        }
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "current_thread")]
    async fn a_loop_held_while_the_process_runs_is_no_pause_and_without_the_thread_it_is() {
        // The loop held 1.5 s (as by a blocked send) with a 1 s limit: the
        // guard's thread kept beating, so the process was not stopped.
        let mut guard = PauseGuard::new(500);
        assert_eq!(guard.tick().await, Ok(()));
        tokio::time::sleep(std::time::Duration::from_millis(1500)).await;
        assert_eq!(guard.tick().await, Ok(()));
        // The same gap with no thread to ask (as if it could not start) is a
        // pause: the loop alone decides.
        let mut alone = PauseGuard::new(500);
        alone
            .beat
            .stop
            .store(true, std::sync::atomic::Ordering::Relaxed);
        assert_eq!(alone.tick().await, Ok(()));
        tokio::time::sleep(std::time::Duration::from_millis(1500)).await;
        let gap = alone.tick().await.unwrap_err();
        assert!(gap >= std::time::Duration::from_millis(1400), "{gap:?}");
    }
    use protocol::{encode, Command, Intent};

    const LIMITS: Limits = Limits {
        robots: 4,
        population: 8,
        dim: 24,
        iterations: 5,
        max_wheel_speed: 0.25,
    };

    #[test]
    fn the_inbox_takes_good_messages_and_counts_every_refusal_by_kind() {
        let inbox = Inbox::new("r", LIMITS);
        let cmd = |robot| Command {
            tick: 1,
            robot,
            left: 0.0,
            right: 0.0,
            intent: Intent::Drive,
            records: 0,
        };
        let sample = |key: &str, c: &Command| (key.to_string(), encode(c));
        let ok: Option<Command> = inbox.take(&sample("swarm/r/robot/2/cmd", &cmd(2)));
        assert_eq!(ok, Some(cmd(2)));
        assert_eq!(
            inbox.take::<Command>(&sample("swarm/r/robot/2/cmd", &cmd(3))),
            None
        );
        assert_eq!(
            inbox.take::<Command>(&sample("swarm/r/robot/7/cmd", &cmd(7))),
            None
        );
        assert_eq!(
            inbox.take::<Command>(&("swarm/r/robot/1/cmd".into(), vec![9])),
            None
        );
        let counts = inbox.drops().snapshot();
        assert_eq!(counts["key-mismatch"], 1);
        assert_eq!(counts["robot-id"], 1);
        assert_eq!(counts["malformed"], 1);
        assert_eq!(inbox.drops().total(), 3);
    }

    #[test]
    fn liveliness_keys_are_parsed_not_searched() {
        let inbox = Inbox::new("r", LIMITS);
        assert_eq!(inbox.alive("swarm/r/alive/world/0"), Some((Role::World, 0)));
        assert_eq!(inbox.alive("swarm/r/alive/agent/3"), Some((Role::Agent, 3)));
        assert_eq!(inbox.alive("swarm/r/started/1"), Some((Role::Agent, 1)));
        // Out of the run's range, of another run, or a key that only looks like one.
        assert_eq!(inbox.alive("swarm/r/alive/agent/4"), None);
        assert_eq!(inbox.alive("swarm/q/alive/agent/1"), None);
        assert_eq!(inbox.alive("swarm/r/alive/agent/world/0"), None);
        assert_eq!(inbox.drops().total(), 3);
    }

    #[test]
    fn the_drop_counter_says_which_drop_was_the_first_of_its_kind() {
        let d = Drops::default();
        assert!(d.count("a", "k", "why"));
        assert!(!d.count("a", "k", "why"));
        assert!(d.count("b", "k", "why"));
        assert_eq!(d.total(), 3);
    }

    #[test]
    fn the_session_configuration_is_peer_mode_without_multicast_with_the_lease() {
        let args = ZenohArgs {
            connect: vec![],
            listen: vec!["tcp/127.0.0.1:0".into()],
            config: None,
            lease_ms: 700,
            mode: Mode::Peer,
            secure: None,
            identity: None,
        };
        let c = config(&args, &["tcp/127.0.0.1:9"], &[WORLD_ENDPOINT]).unwrap();
        let get = |k: &str| c.get_json(k).unwrap();
        assert_eq!(get("mode"), "\"peer\"");
        assert_eq!(get("scouting/multicast/enabled"), "false");
        assert_eq!(get("transport/link/tx/lease"), "700");
        assert_eq!(
            get("transport/link/tx/queue/congestion_control/block/wait_before_close"),
            "1400000"
        );
        assert!(get("listen/endpoints").contains("tcp/127.0.0.1:0"));
        assert!(get("connect/endpoints").contains("7447"));
        // A client goes through its router, and must be told where it is.
        let client = ZenohArgs {
            mode: Mode::Client,
            listen: vec![],
            ..args.clone()
        };
        let err = config(&client, &["tcp/127.0.0.1:9"], &[WORLD_ENDPOINT]).unwrap_err();
        assert!(err.to_string().contains("--connect"), "{err}");
        let client = ZenohArgs {
            connect: vec!["tcp/127.0.0.1:7000".into()],
            ..client
        };
        let c = config(&client, &["tcp/127.0.0.1:9"], &[WORLD_ENDPOINT]).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(c.get_json("listen/endpoints").unwrap(), "[]");
        assert!(c.get_json("connect/endpoints").unwrap().contains("7000"));
    }
}
