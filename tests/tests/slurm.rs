//! A sweep on a real Slurm: `launch/slurm-sweep.sh` as a job array over
//! `--shard K/M` on the one-node cluster of `launch/slurm-local.sh` (which
//! `.ci/run` starts when Slurm can be installed), then `coordinator merge`,
//! against the same sweep run in one piece. Skipped, saying why, when no Slurm
//! answers here.

use std::path::Path;
use std::process::Command;

use e2e::{bin, temp};

const TINY: &str = r#"
name = "slurm-tiny"
title = "A tiny sweep on Slurm"
runs = 2
robots = [1, 2]

[base]
eval_span_s = 1.0
final_evaluations = 1
final_span_s = 1.0
[base.pso]
population = 4
iterations = 2

[[series]]
name = "population"
vary = "population"
values = [4, 2]

[plot]
x = "robots"
kind = "bar"
"#;

/// Why Slurm cannot be used here, if it cannot.
fn no_slurm() -> Option<String> {
    match Command::new("sinfo").args(["-h", "-o", "%t"]).output() {
        Err(e) => Some(format!("no `sinfo` ({e}): Slurm is not installed")),
        Ok(o) if !o.status.success() => Some(format!(
            "`sinfo` fails: {} (start one with `sudo launch/slurm-local.sh start`)",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(o) => {
            let states = String::from_utf8_lossy(&o.stdout).to_string();
            (!states
                .lines()
                .any(|s| ["idle", "mix", "alloc"].contains(&s.trim())))
            .then(|| format!("no node is up (sinfo says {:?})", states.trim()))
        }
    }
}

/// `runs.csv` without its wall-time column, which differs between runs of one seed.
fn table(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("runs.csv"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let wall = header
        .iter()
        .position(|h| *h == "wall_seconds")
        .expect("wall_seconds");
    let mut rows: Vec<String> = lines
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != wall)
                .map(|(_, f)| f)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect();
    rows.sort();
    rows
}

#[test]
fn a_sweep_runs_as_a_slurm_job_array_and_merges_to_the_table_of_one_sweep() {
    if let Some(why) = no_slurm() {
        eprintln!("skipped: {why}");
        return;
    }
    let dir = temp("slurm");
    let exp = dir.join("tiny.toml");
    std::fs::write(&exp, TINY).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let coordinator = bin("coordinator");
    let prefix = dir.join("tiny");
    let status = Command::new("sbatch")
        .arg("--wait")
        .arg("--array=1-3")
        .arg("--cpus-per-task=1")
        .arg("--time=10:00")
        .arg(format!("--chdir={}", dir.display()))
        .arg(format!("--output={}/slurm-%A_%a.out", dir.display()))
        .arg(format!(
            "--export=ALL,COORDINATOR={}",
            coordinator.display()
        ))
        .arg(root.join("launch/slurm-sweep.sh"))
        .arg(&exp)
        .arg(&prefix)
        .status()
        .expect("sbatch runs");
    let logs: String = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "out"))
        .map(|p| std::fs::read_to_string(p).unwrap_or_default())
        .collect();
    assert!(status.success(), "the job array failed:\n{logs}");
    let shards: Vec<String> = (1..=3)
        .map(|k| format!("{}-shard-{k}", prefix.display()))
        .collect();
    let merged = dir.join("merged");
    let out = Command::new(&coordinator)
        .arg("merge")
        .arg("--out")
        .arg(&merged)
        .args(&shards)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The same sweep in one piece, here.
    let whole = dir.join("whole");
    let out = Command::new(&coordinator)
        .arg("sweep")
        .arg(&exp)
        .args(["--jobs", "2", "--quiet", "--out"])
        .arg(&whole)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (a, b) = (table(&merged), table(&whole));
    // 2 robot counts × 2 population values × 2 runs.
    assert_eq!(a.len(), 8, "{a:?}");
    assert_eq!(a, b);
}
