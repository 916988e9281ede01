//! The zenoh edge shared by the three binaries (sim-world, robot-agent,
//! coordinator): the common session flags, the session configuration of
//! ZENOH.md (peer mode, no multicast, gossip mesh, short lease), and decoding
//! of received messages with validation and drop counters.
//!
//! This is the only crate besides the binaries' own edges that names zenoh; the
//! logic crates stay free of it, and `protocol` of any async runtime.
#![warn(missing_docs)]

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::Context;
use protocol::{decode, Limits, Validate};
use serde::de::DeserializeOwned;
/// The zenoh crate, so edges name one version of it.
pub use zenoh;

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
}

impl ZenohArgs {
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

/// Notices that this process was stopped (SIGSTOP, a frozen machine) for longer
/// than twice the liveliness lease: by then the others have declared it dead
/// and gone on without it, so it must not carry on as if nothing happened.
/// (Twice, because a busy machine can hold a process's runtime for about one
/// lease without anyone declaring it dead.) Poll [`PauseGuard::tick`] from the
/// event loop it guards, first in a biased `select!`.
pub struct PauseGuard {
    interval: tokio::time::Interval,
    last: Option<tokio::time::Instant>,
    limit: std::time::Duration,
}

impl PauseGuard {
    /// A guard for a process announcing `lease_ms`.
    pub fn new(lease_ms: u64) -> PauseGuard {
        let mut interval = tokio::time::interval(std::time::Duration::from_millis(100));
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        PauseGuard {
            interval,
            last: None,
            limit: std::time::Duration::from_millis(2 * lease_ms.max(100)),
        }
    }

    /// Completes every 100 ms: `Err(gap)` if the process was away for longer than
    /// the limit since the last tick. The first call only starts the clock.
    pub async fn tick(&mut self) -> Result<(), std::time::Duration> {
        self.interval.tick().await;
        let now = tokio::time::Instant::now();
        let gap = self.last.map(|l| now.saturating_duration_since(l));
        self.last = Some(now);
        match gap {
            Some(g) if g > self.limit => Err(g),
            _ => Ok(()),
        }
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
    set(&mut c, "mode", "\"peer\"".into())?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "scouting/gossip/enabled", "true".into())?;
    set(
        &mut c,
        "scouting/gossip/autoconnect_strategy",
        r#"{ peer: { to_router: "always", to_peer: "greater-zid" } }"#.into(),
    )?;
    set(&mut c, "transport/link/tx/lease", args.lease_ms.to_string())?;
    // Reconnect quickly to a restarted world (zenoh's default backs off to 4 s).
    set(
        &mut c,
        "connect/retry",
        "{ period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2 }".into(),
    )?;
    let list = |given: &[String], default: &[&str]| -> String {
        let v: Vec<String> = if given.is_empty() {
            default.iter().map(|s| s.to_string()).collect()
        } else {
            given.to_vec()
        };
        serde_json::to_string(&v).expect("strings encode")
    };
    set(
        &mut c,
        "listen/endpoints",
        list(&args.listen, default_listen),
    )?;
    set(
        &mut c,
        "connect/endpoints",
        list(&args.connect, default_connect),
    )?;
    Ok(c)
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

/// Counts of dropped messages by kind; each kind is logged once.
#[derive(Debug, Default)]
pub struct Drops {
    counts: Mutex<BTreeMap<String, u64>>,
}

impl Drops {
    /// Counts one drop of `kind` on `key`, logging the first of each kind.
    pub fn count(&self, kind: &str, key: &str, why: &str) {
        let mut c = self.counts.lock().expect("not poisoned");
        let n = c.entry(kind.to_string()).or_insert(0);
        *n += 1;
        if *n == 1 {
            tracing::warn!(
                kind,
                key,
                why,
                "dropped an invalid message (logged once per kind)"
            );
        }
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

/// Decodes and validates a payload; an invalid one is counted and `None`.
pub fn receive<T: DeserializeOwned + Validate>(
    payload: &[u8],
    key: &str,
    limits: &Limits,
    drops: &Drops,
) -> Option<T> {
    match decode::<T>(payload) {
        Ok(m) => match m.validate(limits) {
            Ok(()) => Some(m),
            Err(e) => {
                drops.count(e.kind(), key, &e.to_string());
                None
            }
        },
        Err(e) => {
            let kind = match e {
                protocol::DecodeError::Version { .. } => "version",
                protocol::DecodeError::TrailingBytes(_) => "trailing-bytes",
                _ => "malformed",
            };
            drops.count(kind, key, &e.to_string());
            None
        }
    }
}

/// Decodes a payload that needs no run limits (the experiment itself).
pub fn receive_unchecked<T: DeserializeOwned>(
    payload: &[u8],
    key: &str,
    drops: &Drops,
) -> Option<T> {
    match decode::<T>(payload) {
        Ok(m) => Some(m),
        Err(e) => {
            drops.count("malformed", key, &e.to_string());
            None
        }
    }
}

/// Logs to stderr at the level of `RUST_LOG` (default `default_level`); call once
/// from `main`.
pub fn init_tracing(default_level: &str) {
    tracing_subscriber::fmt()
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

/// The last chunk of a key as a number (`swarm/r/alive/agent/3` → 3).
pub fn last_id(key: &str) -> Option<u32> {
    key.rsplit('/').next()?.parse().ok()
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
    let key = protocol::keys::config(run);
    let deadline = tokio::time::Instant::now() + patience;
    let drops = Drops::default();
    loop {
        let replies = session
            .get(&key)
            .timeout(std::time::Duration::from_millis(500))
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                let bytes = sample.payload().to_bytes();
                if let Some(e) = receive_unchecked::<protocol::Experiment>(&bytes, &key, &drops) {
                    return Ok(e);
                }
            }
        }
        if tokio::time::Instant::now() > deadline {
            anyhow::bail!(
                "nobody answered on {key} within {} s: start `coordinator run --transport zenoh --run {run}` (or launch/spawn.sh); \
                 once a run has started its agents answer too",
                patience.as_secs()
            );
        }
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    }
}
