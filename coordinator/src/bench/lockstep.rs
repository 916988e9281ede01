//! `coordinator bench-lockstep`: control ticks per second of the distributed
//! lockstep, the real system against its floor, for several robot counts.
//!
//! - floor: `lockstep-floor hub` and N `lockstep-floor echo` processes exchange the
//!   same observations and commands per tick as the world and the agents, with no
//!   physics and no learning;
//! - real: `sim-world`, N `robot-agent` processes and a `coordinator run
//!   --transport zenoh`, a short learning run; the world reports its own ticks
//!   per second from the start of the run to its end.
//!
//! Every process is a child of this one, on a fresh loopback port, and is killed
//! if the bench fails. The binaries are those next to the running `coordinator`.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde::Serialize;

/// One robot count measured.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Robots (agent or echo processes).
    pub robots: usize,
    /// Ticks per second of the bare lockstep.
    pub floor_ticks_per_s: f64,
    /// Ticks per second of the real world with its agents.
    pub real_ticks_per_s: f64,
    /// real / floor.
    pub ratio: f64,
    /// Ticks of the real run.
    pub real_ticks: u64,
    /// Ticks per second of the same real run secured (`--secure`: QUIC with TLS 1.3, mutual
    /// authentication, access control), measured right after the plain one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub secured_ticks_per_s: Option<f64>,
}

/// What the real run learns (small, so the bench is about the lockstep).
#[derive(Debug, Clone)]
pub struct RealRun {
    /// Particles per robot.
    pub particles_per_robot: u32,
    /// Iterations.
    pub iterations: u32,
    /// Evaluation span, s.
    pub eval_span_s: f64,
    /// The telemetry of the run.
    pub telemetry: Telemetry,
    /// Also measure the run secured (certificates made in the logs folder).
    pub secure: bool,
}

/// The telemetry of the real run, to measure what it costs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Telemetry {
    /// None at all (`--telemetry-hz 0` on the world and the agents).
    Off,
    /// As a run has it by default, with nobody subscribed.
    Idle,
    /// With a `coordinator view` subscribed to all of it.
    Watched,
}

/// The binaries the bench starts, from `dir`.
pub struct Binaries {
    dir: PathBuf,
}

impl Binaries {
    /// The binaries next to the running executable.
    pub fn next_to_me() -> anyhow::Result<Binaries> {
        let me = std::env::current_exe().context("finding this executable")?;
        let dir = me
            .parent()
            .context("the executable's folder")?
            .to_path_buf();
        let b = Binaries { dir };
        for name in ["sim-world", "robot-agent", "lockstep-floor"] {
            let p = b.path(name);
            if !p.exists() {
                bail!(
                    "{} is missing: build every binary first (`cargo build --release --workspace`)",
                    p.display()
                );
            }
        }
        Ok(b)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

/// Children killed on drop, so a failing bench leaves nothing behind.
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn free_endpoint() -> anyhow::Result<String> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .context("finding a free port")?
        .port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

fn start(bin: &Path, args: &[String], log: &Path, stdout: bool) -> anyhow::Result<Child> {
    let err = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    Command::new(bin)
        .args(args)
        .env(
            "ZENOH_RUNTIME",
            std::env::var("ZENOH_RUNTIME").unwrap_or_else(|_| {
                "(rx: (handover: app), acc: (handover: app), tx: (handover: app))".into()
            }),
        )
        .stdin(Stdio::null())
        .stdout(if stdout {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting {}", bin.display()))
}

fn wait(child: &mut Child, limit: Duration, what: &str, log: &Path) -> anyhow::Result<()> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(s) = child.try_wait()? {
            if s.success() {
                return Ok(());
            }
            bail!("{what} failed ({s}); see {}", log.display());
        }
        if Instant::now() > deadline {
            bail!("{what} did not end within {limit:?}; see {}", log.display());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The `ticks_per_s` (and `ticks`) of the last JSON line a child printed.
fn stats(child: &mut Child) -> anyhow::Result<(f64, u64)> {
    let mut text = String::new();
    child
        .stdout
        .take()
        .context("stdout was piped")?
        .read_to_string(&mut text)?;
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .context("no statistics line")?;
    let v: serde_json::Value = serde_json::from_str(line)?;
    Ok((
        v["ticks_per_s"].as_f64().context("ticks_per_s")?,
        v["ticks"].as_u64().context("ticks")?,
    ))
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// The floor for `n` robots: ticks per second over `ticks` ticks.
pub fn floor(b: &Binaries, n: usize, ticks: u64, logs: &Path) -> anyhow::Result<f64> {
    let ep = free_endpoint()?;
    let run = format!("floor-{}-{n}", std::process::id());
    let hub_log = logs.join(format!("floor-{n}-hub.log"));
    let mut hub = start(
        &b.path("lockstep-floor"),
        &strings(&[
            "hub",
            "--robots",
            &n.to_string(),
            "--ticks",
            &ticks.to_string(),
            "--run",
            &run,
            "--listen",
            &ep,
        ]),
        &hub_log,
        true,
    )?;
    let mut echoes = Children(Vec::new());
    for k in 0..n {
        echoes.0.push(start(
            &b.path("lockstep-floor"),
            &strings(&[
                "echo",
                "--id",
                &k.to_string(),
                "--run",
                &run,
                "--connect",
                &ep,
            ]),
            &logs.join(format!("floor-{n}-echo-{k}.log")),
            false,
        )?);
    }
    let result = wait(
        &mut hub,
        Duration::from_secs(300),
        "the floor hub",
        &hub_log,
    )
    .and_then(|()| stats(&mut hub));
    let _ = hub.kill();
    let _ = hub.wait();
    Ok(result?.0)
}

/// The real system for `n` robots: (ticks per second, ticks) of the world.
pub fn real(
    b: &Binaries,
    n: usize,
    r: &RealRun,
    secure: bool,
    logs: &Path,
) -> anyhow::Result<(f64, u64)> {
    let mut ep = free_endpoint()?;
    let tag = if secure { "secured" } else { "real" };
    let run = format!("bench-{}-{n}-{tag}", std::process::id());
    let world_log = logs.join(format!("{tag}-{n}-world.log"));
    let mut secure_flags = Vec::new();
    if secure {
        let dir = logs.join(format!("certs-{n}"));
        let plan = crate::certs::Issue {
            run: run.clone(),
            robots: n as u16,
            valid_for: Duration::from_secs(3600),
            sans: Vec::new(),
            sans_of: Default::default(),
        };
        crate::certs::write(&plan, &dir)?;
        secure_flags = strings(&["--secure", &dir.display().to_string()]);
        ep = ep.replace("tcp/", "quic/");
    }
    let telemetry_flags = match r.telemetry {
        Telemetry::Off => strings(&["--telemetry-hz", "0"]),
        _ => Vec::new(),
    };
    // Every process takes the secure flags; the world and the agents the
    // telemetry ones too.
    let secured = |mut args: Vec<String>| {
        args.extend(secure_flags.iter().cloned());
        args
    };
    let with = |args: Vec<String>| {
        let mut args = secured(args);
        args.extend(telemetry_flags.iter().cloned());
        args
    };
    let mut world = start(
        &b.path("sim-world"),
        &with(strings(&["--run", &run, "--listen", &ep])),
        &world_log,
        true,
    )?;
    let mut others = Children(Vec::new());
    let me = std::env::current_exe()?;
    if r.telemetry == Telemetry::Watched {
        others.0.push(start(
            &me,
            &secured(strings(&[
                "view",
                "--run",
                &run,
                "--connect",
                &ep,
                "--listen",
                "127.0.0.1:0",
            ])),
            &logs.join(format!("{tag}-{n}-view.log")),
            false,
        )?);
    }
    for k in 0..n {
        others.0.push(start(
            &b.path("robot-agent"),
            &with(strings(&[
                "--run",
                &run,
                "--id",
                &k.to_string(),
                "--connect",
                &ep,
            ])),
            &logs.join(format!("{tag}-{n}-agent-{k}.log")),
            false,
        )?);
    }
    let coordinator_log = logs.join(format!("{tag}-{n}-coordinator.log"));
    let out = logs.join(format!("{tag}-{n}-run"));
    others.0.push(start(
        &me,
        &secured(strings(&[
            "run",
            "-q",
            "--transport",
            "zenoh",
            "--run",
            &run,
            "--connect",
            &ep,
            "--robots",
            &n.to_string(),
            "--population",
            &(r.particles_per_robot as usize * n).to_string(),
            "--iterations",
            &r.iterations.to_string(),
            "--eval-span",
            &r.eval_span_s.to_string(),
            "--final-evals",
            "1",
            "--final-span",
            "2",
            "--out",
            &out.display().to_string(),
        ])),
        &coordinator_log,
        false,
    )?);
    let result = wait(
        &mut world,
        Duration::from_secs(600),
        "the world",
        &world_log,
    )
    .and_then(|()| stats(&mut world));
    let _ = world.kill();
    let _ = world.wait();
    result
}

/// Floor and real for each robot count.
pub fn bench(
    b: &Binaries,
    counts: &[usize],
    floor_ticks: u64,
    r: &RealRun,
    logs: &Path,
    mut each: impl FnMut(&Row),
) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    for &n in counts {
        let floor_tps =
            floor(b, n, floor_ticks, logs).with_context(|| format!("floor, {n} robots"))?;
        let (real_tps, real_ticks) =
            real(b, n, r, false, logs).with_context(|| format!("real system, {n} robots"))?;
        let secured_ticks_per_s = if r.secure {
            // The same run (a few ticks more or less: slot starts wait on the agents).
            let (tps, _) = real(b, n, r, true, logs)
                .with_context(|| format!("secured real system, {n} robots"))?;
            Some(tps)
        } else {
            None
        };
        let row = Row {
            robots: n,
            floor_ticks_per_s: floor_tps,
            real_ticks_per_s: real_tps,
            ratio: real_tps / floor_tps,
            real_ticks,
            secured_ticks_per_s,
        };
        each(&row);
        rows.push(row);
    }
    Ok(rows)
}
