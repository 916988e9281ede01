//! An outside client, for real: `examples/watch.py` (the `eclipse-zenoh`
//! package from PyPI, nothing of ours but the key names) watches a short
//! `launch/spawn.sh` run and sees every iteration of the learning curve, equal
//! to the run's own `iterations.csv`, and every process's liveliness token.
//!
//! The Python comes from `$SWARM_PYTHON` (`.ci/run` makes a virtual environment
//! with eclipse-zenoh and sets it), else `python3`. Without the zenoh package
//! the test says so and passes, unless `SWARM_REQUIRE_PYTHON_ZENOH=1` (set by
//! `.ci/run`).

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use e2e::*;

fn python() -> Option<String> {
    let python = std::env::var("SWARM_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&python)
        .args(["-c", "import zenoh"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        return Some(python);
    }
    let why = format!("`{python}` cannot import zenoh (pip install eclipse-zenoh==1.10.2)");
    assert!(
        std::env::var_os("SWARM_REQUIRE_PYTHON_ZENOH").is_none(),
        "SWARM_REQUIRE_PYTHON_ZENOH is set but {why}"
    );
    eprintln!("skipped: {why}");
    None
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

#[test]
fn watch_py_sees_every_iteration_and_every_token_of_a_spawned_run() {
    watch_a_spawned_run("watch1", false);
}

/// The same through a secured run (`launch/spawn.sh 4 --secure DIR`):
/// `watch.py --secure DIR` joins with the viewer's certificate, which the
/// run's access control lets hear the telemetry and the tokens.
#[test]
fn watch_py_secure_sees_every_iteration_and_every_token_of_a_secured_run() {
    watch_a_spawned_run("watch2", true);
}

fn watch_a_spawned_run(run: &str, secured: bool) {
    let Some(python) = python() else {
        return;
    };
    let dir = temp(run);
    let port = free_port().to_string();
    let scheme = if secured { "quic" } else { "tcp" };
    let endpoint = format!("{scheme}/127.0.0.1:{port}");
    let watch_out = dir.join("watch.out");
    let certs = dir.join("certs");
    let watcher = || {
        let mut c = Command::new(&python);
        c.arg(repo().join("examples/watch.py")).args([
            "--run",
            run,
            "--connect",
            &endpoint,
            "--until-done",
            "--json",
            "--seconds",
            "300",
        ]);
        if secured {
            c.arg("--secure").arg(&certs);
        }
        c.stdout(std::fs::File::create(&watch_out).unwrap())
            .stderr(std::fs::File::create(dir.join("watch.log")).unwrap())
            .spawn()
            .unwrap()
    };
    // The watcher first (it waits for the swarm: zenoh retries the
    // connection), unless it needs the certificates spawn.sh makes.
    let mut watch = (!secured).then(&watcher);
    std::thread::sleep(Duration::from_millis(500));
    let out = dir.join("out");
    let bin_dir = bin("coordinator").parent().unwrap().to_path_buf();
    let mut spawn = Command::new(repo().join("launch/spawn.sh"));
    spawn
        .args(["4", "--run", run, "--port", &port])
        .arg("--out")
        .arg(&out);
    if secured {
        spawn.arg("--secure").arg(&certs);
    }
    let mut spawned = spawn
        .args([
            "--population",
            "8",
            "--iterations",
            "6",
            "--eval-span",
            "20",
            "--seed",
            "5",
            "-q",
        ])
        .env("SWARM_BIN", &bin_dir)
        .stdout(std::fs::File::create(dir.join("spawn.out")).unwrap())
        .stderr(std::fs::File::create(dir.join("spawn.log")).unwrap())
        .spawn()
        .unwrap();
    if secured {
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while !certs.join("swarm.json").exists() {
            assert!(std::time::Instant::now() < deadline, "no certificates");
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(100));
        watch = Some(watcher());
    }
    let mut watch = watch.unwrap();
    let status = wait(&mut spawned, Duration::from_secs(240)).expect("spawn.sh ended");
    let log = std::fs::read_to_string(dir.join("spawn.log")).unwrap_or_default();
    assert!(status.success(), "spawn.sh: {status}\n{log}");
    let status = wait(&mut watch, Duration::from_secs(30)).unwrap_or_else(|| {
        let _ = watch.kill();
        panic!("watch.py did not stop when the coordinator left")
    });
    let log = std::fs::read_to_string(dir.join("watch.log")).unwrap_or_default();
    assert!(status.success(), "watch.py: {status}\n{log}");

    let lines = events(&watch_out);
    // Every iteration, once each, equal to the run's own curve.
    let rows: Vec<&serde_json::Value> = lines.iter().filter(|l| l["kind"] == "iteration").collect();
    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    let expected: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(expected.len(), 6);
    assert_eq!(rows.len(), expected.len(), "rows seen: {rows:?}");
    for (row, want) in rows.iter().zip(&expected) {
        let got = [
            row["iteration"].as_f64().unwrap(),
            row["evaluations"].as_f64().unwrap(),
            row["best"].as_f64().unwrap(),
            row["mean"].as_f64().unwrap(),
            row["worst"].as_f64().unwrap(),
        ];
        assert_eq!(
            got.to_vec(),
            *want,
            "a row of the curve differs from iterations.csv"
        );
    }
    // Every process's token, seen alive.
    let alive = |role: &str, id: u64| {
        lines.iter().any(|l| {
            l["kind"] == "alive" && l["role"] == role && l["id"] == id && l["alive"] == true
        })
    };
    for r in 0..4 {
        assert!(alive("agent", r), "agent {r}'s token not seen");
    }
    assert!(alive("world", 0) && alive("coordinator", 0));
}
