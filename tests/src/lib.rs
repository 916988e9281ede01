//! The harness of the multi-process tests in `tests/tests/`: it starts the real
//! `sim-world`, `robot-agent` and `coordinator` binaries (those `cargo build
//! --workspace` puts next to the test executables) on ephemeral loopback ports,
//! bounds every wait, waits on the processes' machine-readable JSON lines on
//! stdout (never on log text), checks every process's exit status, and kills
//! every child at the end.

pub mod browser;
pub mod khepera;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The path of a workspace binary, checked to exist: next to the test
/// executables, or in `$E2E_BIN_DIR` (for measurements with release binaries).
pub fn bin(name: &str) -> PathBuf {
    let dir = match std::env::var_os("E2E_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => std::env::current_exe()
            .expect("the test knows where it is")
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps/<test>")
            .to_path_buf(),
    };
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run `cargo build --workspace` before the tests",
        path.display()
    );
    path
}

/// A free port on loopback (TCP and UDP, for QUIC), below Linux's ephemeral
/// range (32768-60999): a port the kernel hands out for a bind to port 0 (as
/// every zenoh session's own listener asks) could be taken by another test's
/// process between this check and the world's bind, which then fails with
/// "address already in use" (seen once here in a full run of the tests).
pub fn free_port() -> u16 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos() as u64);
    let mut x = (std::process::id() as u64) << 32 ^ now ^ NEXT.fetch_add(1, Ordering::Relaxed);
    for _ in 0..1000 {
        // splitmix64: spread the tries over the range.
        x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = x;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        let port = 20_000 + ((z ^ (z >> 31)) % 12_000) as u16;
        let free = std::net::TcpListener::bind(("127.0.0.1", port)).is_ok()
            && std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok();
        if free {
            return port;
        }
    }
    panic!("no free port in 20000..32000 on loopback")
}

/// A fresh folder for one test.
pub fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// How a process of a test is expected to end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    /// With status 0.
    Success,
    /// The test killed it or expects an error: its status is not checked.
    Anything,
}

/// One child process with its log files.
pub struct Proc {
    /// What it is, for messages (`world`, `agent-3`).
    pub name: String,
    /// The process.
    pub child: Child,
    /// Its stderr (the log).
    pub log: PathBuf,
    /// Its stdout (the JSON lines).
    pub out: PathBuf,
    /// How it should end.
    pub expect: Expect,
}

impl Proc {
    /// Kills it (SIGKILL); its exit is no longer checked.
    pub fn kill(&mut self) {
        self.expect = Expect::Anything;
        self.child.kill().expect("the child can be killed");
        let _ = self.child.wait();
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits for it to end within `limit`.
    pub fn wait(&mut self, limit: Duration) -> ExitStatus {
        wait(&mut self.child, limit)
            .unwrap_or_else(|| panic!("{} did not end within {limit:?}", self.name))
    }

    /// Every JSON line it printed on stdout so far.
    pub fn events(&self) -> Vec<serde_json::Value> {
        events(&self.out)
    }
}

/// Children killed when dropped, so a failing test leaves no process behind.
#[derive(Default)]
pub struct Procs(pub Vec<Proc>);

impl Procs {
    /// The process named `name`.
    pub fn get(&mut self, name: &str) -> &mut Proc {
        self.0
            .iter_mut()
            .find(|p| p.name == name)
            .unwrap_or_else(|| panic!("no process {name}"))
    }

    /// Waits for every process to end by itself within `limit` and checks that
    /// each one expected to succeed did, printing its log if not.
    pub fn finish(&mut self, limit: Duration) {
        for p in &mut self.0 {
            let status = p.wait(limit);
            if p.expect == Expect::Success {
                let log = std::fs::read_to_string(&p.log).unwrap_or_default();
                assert!(status.success(), "{} exited with {status}:\n{log}", p.name);
            }
        }
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        for p in &mut self.0 {
            let _ = p.child.kill();
            let _ = p.child.wait();
        }
    }
}

/// Starts binary `binary` as `name` with its stderr in `dir/NAME.log` and its
/// stdout in `dir/NAME.out`, with few zenoh threads (many processes share the
/// cores). For debugging: `E2E_ZENOH_RUNTIME` replaces the `ZENOH_RUNTIME` given
/// (`zenoh` for zenoh's own thread pools), `E2E_RUST_LOG` the log filter.
pub fn spawn(binary: &str, name: &str, args: &[String], dir: &Path) -> Proc {
    spawn_in(None, binary, name, args, dir)
}

/// [`spawn`] inside network namespace `netns` if given (`ip netns exec`, which
/// execs the binary: the child's pid is the binary's).
pub fn spawn_in(
    netns: Option<&str>,
    binary: &str,
    name: &str,
    args: &[String],
    dir: &Path,
) -> Proc {
    let log = dir.join(format!("{name}.log"));
    let out = dir.join(format!("{name}.out"));
    let mut command = match netns {
        Some(ns) => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", ns]).arg(bin(binary));
            c
        }
        None => Command::new(bin(binary)),
    };
    match std::env::var("E2E_ZENOH_RUNTIME") {
        Ok(v) if v == "zenoh" => command.env_remove("ZENOH_RUNTIME"),
        Ok(v) => command.env("ZENOH_RUNTIME", v),
        Err(_) => command.env(
            "ZENOH_RUNTIME",
            "(rx: (handover: app), acc: (handover: app), tx: (handover: app))",
        ),
    };
    let child = command
        .args(args)
        .env(
            "RUST_LOG",
            std::env::var("E2E_RUST_LOG").unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {binary}: {e}"));
    Proc {
        name: name.to_string(),
        child,
        log,
        out,
        expect: Expect::Success,
    }
}

/// Strings from string slices.
pub fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// Starts a world (`world`) and `robots` agents (`agent-K`) for run `run` on a
/// fresh port; returns them and the world's endpoint.
pub fn swarm(run: &str, robots: usize, dir: &Path) -> (Procs, String) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut procs = vec![world(run, &endpoint, "world", dir)];
    for i in 0..robots {
        let id = i.to_string();
        procs.push(spawn(
            "robot-agent",
            &format!("agent-{i}"),
            &strings(&[
                "--run",
                run,
                "--id",
                &id,
                "--connect",
                &endpoint,
                "--patience",
                "60",
            ]),
            dir,
        ));
    }
    (Procs(procs), endpoint)
}

/// Starts a world for run `run` listening on `endpoint`, named `name`.
pub fn world(run: &str, endpoint: &str, name: &str, dir: &Path) -> Proc {
    spawn(
        "sim-world",
        name,
        &strings(&["--run", run, "--listen", endpoint, "--patience", "60"]),
        dir,
    )
}

/// The arguments of a small `coordinator run` (final test of 3 × 2 s, seed 11).
pub fn run_args(
    robots: usize,
    population: u32,
    iterations: u32,
    span: f64,
    out: &Path,
) -> Vec<String> {
    let mut v = strings(&["run", "-q"]);
    for (flag, value) in [
        ("--robots", robots.to_string()),
        ("--population", population.to_string()),
        ("--iterations", iterations.to_string()),
        ("--eval-span", span.to_string()),
        ("--final-evals", "3".into()),
        ("--final-span", "2".into()),
        ("--seed", "11".into()),
        ("--out", out.display().to_string()),
    ] {
        v.push(flag.into());
        v.push(value);
    }
    v
}

/// The flags that make `coordinator run` hand run `run` to the swarm at `endpoint`.
pub fn zenoh_args(run: &str, endpoint: &str) -> Vec<String> {
    strings(&[
        "--transport",
        "zenoh",
        "--run",
        run,
        "--connect",
        endpoint,
        "--patience",
        "60",
    ])
}

/// Waits for `child` to end within `limit`.
pub fn wait(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        if Instant::now() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The JSON lines of a process's stdout file (other lines skipped).
pub fn events(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// Waits until the process whose stdout is `out` has printed the JSON event
/// `event`; returns it.
pub fn wait_for_event(out: &Path, event: &str, limit: Duration) -> serde_json::Value {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(e) = events(out).into_iter().find(|e| e["event"] == event) {
            return e;
        }
        assert!(
            Instant::now() < deadline,
            "no `{event}` event in {} within {limit:?}",
            out.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The `summary.json` of a run folder.
pub fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    serde_json::from_str(&text).unwrap()
}

/// The same small run with the local driver, into `out`.
pub fn local(
    robots: usize,
    population: u32,
    iterations: u32,
    span: f64,
    out: &Path,
) -> serde_json::Value {
    local_with(robots, population, iterations, span, out, &[])
}

/// Two summaries learned the same, bit for bit: the weights, the final
/// fitness, the evaluation count and the schedule's statistics.
pub fn assert_same_learning(a: &serde_json::Value, b: &serde_json::Value) {
    for key in [
        "best_weights",
        "final_fitness_mean",
        "evaluations",
        "schedule",
    ] {
        assert_eq!(a[key], b[key], "{key}");
    }
}

/// [`local`] with more `coordinator run` flags (`extra`).
pub fn local_with(
    robots: usize,
    population: u32,
    iterations: u32,
    span: f64,
    out: &Path,
    extra: &[String],
) -> serde_json::Value {
    let status = Command::new(bin("coordinator"))
        .args(run_args(robots, population, iterations, span, out))
        .args(extra)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    summary(out)
}

/// A small distributed run: the swarm, then `coordinator run --transport zenoh`
/// (named `coordinator`); `during` is called once it is started, with the
/// processes and the endpoint. Checks every process's exit; returns the summary.
pub fn distributed(
    run: &str,
    robots: usize,
    population: u32,
    iterations: u32,
    span: f64,
    dir: &Path,
    during: impl FnOnce(&mut Procs, &str),
) -> serde_json::Value {
    let (mut procs, endpoint) = swarm(run, robots, dir);
    let out = dir.join("out");
    let mut args = run_args(robots, population, iterations, span, &out);
    args.extend(zenoh_args(run, &endpoint));
    procs
        .0
        .push(spawn("coordinator", "coordinator", &args, dir));
    during(&mut procs, &endpoint);
    // The world and the agents end by themselves once the run is over.
    procs.finish(Duration::from_secs(240));
    summary(&out)
}

/// Every particle the agents held at the end, sorted.
pub fn held(z: &serde_json::Value) -> Vec<u64> {
    let mut held: Vec<u64> = z["holders"]
        .as_object()
        .expect("holders")
        .values()
        .flat_map(|ps| ps.as_array().unwrap().iter().map(|p| p.as_u64().unwrap()))
        .collect();
    held.sort();
    held
}

/// The summary's membership events: (event, robot, tick, particles), in its order.
pub fn membership(z: &serde_json::Value) -> Vec<(String, u64, u64, serde_json::Value)> {
    z["membership"]
        .as_array()
        .expect("membership")
        .iter()
        .map(|m| {
            (
                m["event"].as_str().unwrap().to_string(),
                m["robot"].as_u64().unwrap(),
                m["tick"].as_u64().unwrap(),
                m["particles"].clone(),
            )
        })
        .collect()
}
