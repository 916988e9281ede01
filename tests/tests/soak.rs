//! The chaos soak, short: `launch/soak.sh` (the same script a user runs for
//! hours) for 3 minutes on a secured 8-robot swarm of the debug binaries, with
//! every kind of fault it knows. It must end with status 0: no crash, no
//! unexpected exit, every run's invariants, no stall, no RSS growth over the
//! bound; and it must really have run runs and injected faults of several
//! kinds, each survived.

use std::path::Path;
use std::process::Command;

use e2e::*;

#[test]
fn a_three_minute_soak_of_a_secured_swarm_survives_every_fault_it_injects() {
    let dir = temp("soak");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let bins = bin("coordinator").parent().unwrap().to_path_buf();
    let out = dir.join("soak");
    let status = Command::new(root.join("launch/soak.sh"))
        .env("SWARM_BIN", &bins)
        .args(["--seconds", "180", "--seed", "5", "--out"])
        .arg(&out)
        .status()
        .expect("launch/soak.sh starts");
    let table = std::fs::read_to_string(out.join("soak.txt")).unwrap_or_default();
    assert!(status.success(), "the soak failed ({status}):\n{table}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("soak.json")).unwrap()).unwrap();
    assert_eq!(record["crashes"], 0, "{table}");
    assert!(record["secure"].as_bool().unwrap());
    let runs = record["runs"].as_array().unwrap();
    assert!(!runs.is_empty(), "{table}");
    for r in runs {
        assert_eq!(r["outcome"], "ok", "{table}");
        assert!(r["summary"]["evaluations"].as_u64().unwrap() >= 24 * 6 * 2);
    }
    let faults = record["faults"].as_object().unwrap();
    let kinds: Vec<&String> = faults
        .iter()
        .filter(|(_, v)| v["injected"].as_u64().unwrap() > 0)
        .map(|(k, _)| k)
        .collect();
    assert!(
        kinds.len() >= 3,
        "too few kinds of fault injected: {kinds:?}\n{table}"
    );
    for (kind, v) in faults {
        assert_eq!(v["injected"], v["survived"], "{kind}\n{table}");
    }
    // Every process's RSS was sampled.
    for kind in ["world", "agent", "coordinator"] {
        assert!(
            record["processes"][kind]["peak_rss_mib"].as_f64().unwrap() > 1.0,
            "{kind}\n{table}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
