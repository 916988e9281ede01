//! The `coordinator` binary as a user runs it: files written, errors shown.

use std::path::PathBuf;
use std::process::Command;

fn coordinator() -> Command {
    Command::new(env!("CARGO_BIN_EXE_coordinator"))
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("coordinator-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn run_writes_a_summary_and_an_iteration_curve() {
    let out = temp_dir("run");
    let status = coordinator()
        .args([
            "run",
            "--robots",
            "2",
            "--population",
            "6",
            "--iterations",
            "3",
        ])
        .args([
            "--eval-span",
            "4",
            "--final-evals",
            "3",
            "--final-span",
            "4",
            "--seed",
            "7",
            "-q",
        ])
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "run",
        "seed",
        "transport",
        "robots",
        "population",
        "iterations",
        "eval_span_s",
        "reevals",
        "arena_m",
        "evaluations",
        "total_evaluation_time_s",
        "wall_clock_evaluation_time_s",
        "best_fitness",
        "best_weights",
        "final_fitness_mean",
        "final_fitness_std",
        "final_evaluations",
        "final_span_s",
        "simulated_seconds",
        "wall_seconds",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["best_weights"].as_array().unwrap().len(), 24);
    assert_eq!(summary["evaluations"], 36);
    assert_eq!(summary["total_evaluation_time_s"], 4.0 * 6.0 * 3.0 * 2.0);
    assert_eq!(
        summary["wall_clock_evaluation_time_s"],
        4.0 * 3.0 * 3.0 * 2.0
    );
    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "iteration,evaluations,best_fitness,mean_fitness,worst_fitness"
    );
    assert_eq!(lines.count(), 3);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_experiment_files_parse_and_flags_override_them() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../experiments");
    for name in ["baseline.toml", "limited-time.toml"] {
        let mut c = coordinator::RunConfig::from_toml_file(&root.join(name)).unwrap();
        c.validate().unwrap();
    }
    let c = coordinator::RunConfig::from_toml_file(&root.join("limited-time.toml")).unwrap();
    assert_eq!(
        (
            c.pso.population,
            c.pso.iterations,
            c.eval_span_s,
            c.pso.reevals
        ),
        (24, 30, 20.0, 1)
    );
}

#[test]
fn bad_values_get_a_message_naming_the_field() {
    let cases: [(&[&str], &str); 4] = [
        (&["run", "--population", "0"], "pso.population"),
        (&["run", "--eval-span", "-5"], "eval_span_s"),
        (&["benchmark", "--function", "cube"], "unknown function"),
        (
            &[
                "plan",
                "--budget",
                "8x",
                "--robots",
                "8",
                "--eval-span",
                "20",
            ],
            "unknown unit",
        ),
    ];
    for (args, expected) in cases {
        let out = coordinator().args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
    let dir = temp_dir("typo");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("typo.toml");
    std::fs::write(&file, "[pso]\npopulaton = 10\n").unwrap();
    let out = coordinator()
        .args(["run", "--config"])
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("populaton"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plan_prints_the_guideline_values_as_json() {
    let out = coordinator()
        .args([
            "plan",
            "--budget",
            "8h",
            "--robots",
            "8",
            "--eval-span",
            "20",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["population"], 24);
    assert_eq!(v["iterations"], 30);
    assert_eq!(v["total_evaluation_time_s"], 28800.0);
    assert_eq!(v["wall_clock_evaluation_time_s"], 3600.0);
}

#[test]
fn benchmark_writes_one_row_per_run() {
    let out = temp_dir("bench");
    let o = coordinator()
        .args([
            "benchmark",
            "--function",
            "rastrigin",
            "--population",
            "10",
            "--iterations",
            "20",
        ])
        .args(["--runs", "5", "--seed", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("median"));
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "function,run,seed,population,iterations,best_value"
    );
    assert_eq!(lines.len(), 6);
    assert!(lines[1].starts_with("rastrigin,0,3,10,20,"));
    let _ = std::fs::remove_dir_all(&out);
}

/// `compare` of two tables: runs of one configuration from other seeds are not
/// told apart; runs of a much shorter search are, and `--fail-on-difference`
/// then exits with 1; tables that cannot be compared say why.
#[test]
fn compare_tells_a_changed_configuration_from_other_seeds_of_the_same() {
    let dir = temp_dir("compare");
    let bench = |name: &str, iterations: &str, seed: &str| {
        let out = dir.join(name);
        let o = coordinator()
            .args(["benchmark", "--function", "sphere", "--population", "10"])
            .args(["--iterations", iterations, "--runs", "20", "--seed", seed])
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        out
    };
    let (a, b, c) = (
        bench("a", "40", "1"),
        bench("b", "40", "101"),
        bench("c", "2", "1"),
    );
    let json = |x: &PathBuf, y: &PathBuf| -> serde_json::Value {
        let o = coordinator()
            .arg("compare")
            .arg(x)
            .arg(y.join("runs.csv"))
            .arg("--json")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let same = json(&a, &b);
    let row = &same["rows"][0];
    assert_eq!(
        (row["point"].as_str(), row["n_a"].as_u64()),
        (Some("sphere"), Some(20))
    );
    assert_eq!(row["measure"], "best_value");
    // Samples of one distribution: a p this low would come one time in a thousand.
    assert!(row["mann_whitney_p"].as_f64().unwrap() > 1e-3, "{same}");
    let changed = json(&a, &c);
    assert_eq!(changed["differ"], 1, "{changed}");
    assert!(changed["rows"][0]["mann_whitney_p"].as_f64().unwrap() < 1e-6);
    let o = coordinator()
        .arg("compare")
        .arg(&a)
        .arg(&c)
        .arg("--fail-on-difference")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("differs"));
    // A folder with no table, and a sweep's table against a benchmark's.
    let o = coordinator()
        .arg("compare")
        .arg(&a)
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("runs.csv"));
    let sweep = dir.join("sweep.csv");
    std::fs::write(&sweep, "experiment,point,final_fitness_mean\nx,p,0.5\n").unwrap();
    let o = coordinator()
        .arg("compare")
        .arg(&a)
        .arg(&sweep)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("`function`") && e.contains("`point`"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A smoke test: the benchmark runs and prints its shape; speed is never asserted.
#[test]
fn smoke_bench_sim_prints_one_json_object_per_robot_count() {
    let o = coordinator()
        .args(["bench-sim", "--robots", "1,8", "--seconds", "20", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    // The learned avoider drives: eight robots in 1 m come close enough to each
    // other within 20 s for Rapier's contact pipeline (it keeps clear of the
    // walls, so fewer robots may never need it).
    assert!(
        rows[1]["rapier_step_fraction"].as_f64().unwrap() > 0.0,
        "{v}"
    );
    for (row, n) in rows.iter().zip([1, 8]) {
        assert_eq!(row["robots"], n);
        for key in [
            "full_us_per_tick",
            "bare_us_per_tick",
            "ratio",
            "real_time_factor",
        ] {
            assert!(row[key].as_f64().unwrap() > 0.0, "{key}");
        }
    }
}
