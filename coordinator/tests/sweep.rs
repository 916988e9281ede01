//! Sweeps as a user runs them: killed and resumed, sharded and merged, reported.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use coordinator::run::result::Silent;
use coordinator::study::exec::{run_sweep, Shard, SweepOutcome};
use coordinator::study::spec::SweepSpec;
use coordinator::study::store::{merge, read_rows, Row};

/// Runs the experiment `text` into `dir` as `coordinator sweep` does: parsed
/// once, `runs` per point if given.
fn sweep(
    text: &str,
    origin: &str,
    dir: &Path,
    runs: Option<u32>,
    jobs: usize,
    shard: Shard,
) -> anyhow::Result<SweepOutcome> {
    let mut spec = SweepSpec::from_toml_str(text, origin)?;
    if let Some(r) = runs {
        spec.runs = r;
    }
    run_sweep(&spec, text, dir, jobs, shard, &Silent)
}

const TINY: &str = r#"
name = "tiny"
title = "A tiny sweep"
runs = 3
robots = [1, 2]
behaviour = true
behaviour_interval_s = 0.5

[base]
eval_span_s = 2.0
final_evaluations = 2
final_span_s = 3.0
[base.pso]
population = 4
iterations = 2

[[series]]
name = "population"
vary = "population"
values = [4, 2]
compare_to_first = true

[[series]]
name = "standard"
set = { reevals = 0, iterations = 4 }

[[compare]]
a = "standard"
b = "population"

[plot]
x = "robots"
kind = "bar"
"#;

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("coordinator-sweep-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The table without wall times, which differ between runs of the same seed.
fn comparable(rows: Vec<Row>) -> Vec<Row> {
    rows.into_iter()
        .map(|mut r| {
            r.wall_seconds = 0.0;
            r
        })
        .collect()
}

fn find(dir: &Path, name: &str, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            find(&p, name, out);
        } else if p.file_name().unwrap() == name {
            out.push(p);
        }
    }
}

#[test]
fn a_resumed_sweep_redoes_only_the_missing_runs() {
    let dir = temp("resume");
    let first = sweep(TINY, "tiny", &dir, None, 2, Shard::ALL).unwrap();
    // 2 robot counts × (2 + 1) points × 3 runs.
    assert_eq!((first.done, first.skipped), (18, 0));
    let full = comparable(read_rows(&dir).unwrap());
    assert_eq!(full.len(), 18);
    // As if killed: two runs lost their completion mark, one left a temporary file.
    let mut marks = Vec::new();
    find(&dir.join("points"), "row.json", &mut marks);
    marks.sort();
    std::fs::remove_file(&marks[0]).unwrap();
    std::fs::remove_file(&marks[7]).unwrap();
    std::fs::write(marks[7].with_extension("tmp"), b"half a fi").unwrap();
    let again = sweep(TINY, "tiny", &dir, None, 2, Shard::ALL).unwrap();
    assert_eq!((again.done, again.skipped), (2, 16));
    assert_eq!(comparable(read_rows(&dir).unwrap()), full);
    // More runs per point only adds the new ones.
    let more = sweep(TINY, "tiny", &dir, Some(4), 2, Shard::ALL).unwrap();
    assert_eq!((more.done, more.skipped), (6, 18));
    let rows = read_rows(&dir).unwrap();
    assert_eq!(rows.len(), 24);
    let mut keys: Vec<(String, u32)> = rows.iter().map(|r| (r.point.clone(), r.run)).collect();
    keys.dedup();
    assert_eq!(keys.len(), 24, "a run was done twice");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn any_single_run_can_be_redone_alone_from_its_folder() {
    let dir = temp("alone");
    sweep(TINY, "tiny", &dir, Some(2), 2, Shard::ALL).unwrap();
    let rows = read_rows(&dir).unwrap();
    let row = rows
        .iter()
        .find(|r| r.robots == Some(2) && r.run == 1)
        .unwrap();
    let folder = coordinator::study::store::run_dir(&dir, &row.point, row.run);
    let mut config = coordinator::RunConfig::from_toml_file(&folder.join("config.toml")).unwrap();
    config.validate().unwrap();
    assert_eq!(config.seed, row.seed);
    let options = coordinator::run::local::LocalOptions::default();
    let again = coordinator::run::local::run_learning(&config, &options, &Silent);
    let summary = coordinator::run::output::Summary::of(&again, "local", Vec::new());
    assert_eq!(Some(summary.final_fitness_mean), row.final_fitness_mean);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn shards_merge_to_the_table_of_one_sweep() {
    let whole = temp("whole");
    sweep(TINY, "tiny", &whole, None, 2, Shard::ALL).unwrap();
    let mut shards = Vec::new();
    for k in 1..=3 {
        let d = temp(&format!("shard{k}"));
        let s = sweep(TINY, "tiny", &d, None, 1, Shard { index: k, count: 3 }).unwrap();
        assert_eq!(s.done, 6);
        shards.push(d);
    }
    let merged = temp("merged");
    assert_eq!(merge(&merged, &shards).unwrap(), 18);
    assert_eq!(
        comparable(read_rows(&merged).unwrap()),
        comparable(read_rows(&whole).unwrap())
    );
    // Merging again changes nothing.
    assert_eq!(merge(&merged, &shards).unwrap(), 18);
    for d in shards.iter().chain([&whole, &merged]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn another_experiment_in_the_same_folder_is_refused() {
    let dir = temp("clash");
    sweep(TINY, "tiny", &dir, Some(1), 2, Shard::ALL).unwrap();
    let other = TINY.replace("name = \"tiny\"", "name = \"other\"");
    let err = sweep(&other, "other", &dir, Some(1), 2, Shard::ALL).unwrap_err();
    assert!(err.to_string().contains("another experiment"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_report_contains_every_figure_it_lists() {
    let dir = temp("report");
    sweep(TINY, "tiny", &dir, None, 2, Shard::ALL).unwrap();
    let md =
        coordinator::study::report::report(&dir, coordinator::study::report::Format::Png).unwrap();
    let text = std::fs::read_to_string(&md).unwrap();
    let images: Vec<&str> = text
        .lines()
        .filter_map(|l| l.strip_prefix("![")?.split("](").nth(1)?.strip_suffix(')'))
        .collect();
    // Main figure, 2 distributions × 2 robot counts, 2 arena pictures × 2 robot counts.
    assert_eq!(images.len(), 1 + 4 + 4, "{text}");
    for img in images {
        let bytes = std::fs::read(md.parent().unwrap().join(img)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{img} is not a PNG");
        assert!(bytes.len() > 2000, "{img} is nearly empty");
    }
    assert!(text.contains("Mann-Whitney U"));
    assert!(text.contains("Kolmogorov-Smirnov"));
    assert!(text.contains("| standard | 2 robots |"), "{text}");
    // SVG as well.
    let md =
        coordinator::study::report::report(&dir, coordinator::study::report::Format::Svg).unwrap();
    let svg = md.parent().unwrap().join("tiny.svg");
    assert!(std::fs::read_to_string(svg).unwrap().contains("<svg"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_sweep_process_resumes_without_losing_or_repeating_runs() {
    let dir = temp("kill");
    std::fs::create_dir_all(&dir).unwrap();
    // Slower runs, so the kill lands mid-sweep.
    let exp = dir.join("slow.toml");
    let slow = TINY
        .replace("eval_span_s = 2.0", "eval_span_s = 60.0")
        .replace("runs = 3", "runs = 6");
    std::fs::write(&exp, slow).unwrap();
    let out = dir.join("out");
    let mut child = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["sweep", "-q", "--jobs", "1", "--out"])
        .arg(&out)
        .arg(&exp)
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let mut marks = Vec::new();
        if out.join("points").exists() {
            find(&out.join("points"), "row.json", &mut marks);
        }
        if marks.len() >= 3 || Instant::now() > deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = read_rows(&out).unwrap().len();
    assert!(
        (3..36).contains(&before),
        "{before} runs complete when killed"
    );
    let o = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(["sweep", "-q", "--jobs", "2", "--out"])
        .arg(&out)
        .arg(&exp)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(&format!(
            "{} runs done, {before} already complete",
            36 - before
        )),
        "{stdout}"
    );
    let rows = read_rows(&out).unwrap();
    assert_eq!(rows.len(), 36);
    let table = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    assert_eq!(table.lines().count(), 37);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_sweep_folder_of_another_model_is_refused_not_resumed() {
    let dir = temp("model");
    sweep(TINY, "tiny", &dir, Some(1), 2, Shard::ALL).unwrap();
    assert_eq!(
        std::fs::read_to_string(dir.join("model-version")).unwrap(),
        protocol::MODEL_VERSION.to_string()
    );
    // A folder of model 3 (white robots, wheels that never stall).
    std::fs::write(dir.join("model-version"), "3").unwrap();
    let e = sweep(TINY, "tiny", &dir, Some(2), 2, Shard::ALL).unwrap_err();
    let text = format!("{e:#}");
    assert!(text.contains("another model (version 3"), "{text}");
    assert!(text.contains("choose another --out"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
