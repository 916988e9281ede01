//! The previous model stays reproducible: `experiments/limited-time-model-3.toml`
//! (white robots, encoders that report the wheel state) gives the README's run of
//! model 3 bit for bit, as recorded from the binary of b69db38 in `golden/`.

use std::path::Path;

use coordinator::run::local::{run_learning, LocalOptions, Silent};
use coordinator::run::output::Summary;
use coordinator::RunConfig;

fn repo(path: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn run(file: &str) -> coordinator::run::result::RunResult {
    let mut c = RunConfig::from_toml_file(&repo(file)).unwrap();
    c.validate().unwrap();
    let options = LocalOptions {
        threads: 2,
        ..LocalOptions::default()
    };
    run_learning(&c, &options, &Silent)
}

fn csv_of(rows: &[coordinator::run::rows::IterationRow]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r).unwrap();
    }
    String::from_utf8(w.into_inner().unwrap()).unwrap()
}

#[test]
fn the_model_3_ablation_gives_the_model_3_run_bit_for_bit_and_model_4_does_not() {
    let golden: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo("tests/golden/limited-time-model-3.json")).unwrap(),
    )
    .unwrap();
    let curve =
        std::fs::read_to_string(repo("tests/golden/limited-time-model-3.iterations.csv")).unwrap();
    let old = run("../experiments/limited-time-model-3.toml");
    let summary = serde_json::to_value(Summary::of(&old, "local", Vec::new())).unwrap();
    for key in [
        "best_particle",
        "best_fitness",
        "best_evaluations",
        "best_weights",
        "final_fitness_mean",
        "final_fitness_std",
        "final_values",
        "messages",
    ] {
        assert_eq!(summary[key], golden[key], "{key}");
    }
    assert_eq!(csv_of(&old.iterations), curve);

    // The model that stays learns something else from the same seed.
    let new = run("../experiments/limited-time.toml");
    assert_ne!(new.best_weights, old.best_weights);
    assert_ne!(csv_of(&new.iterations), curve);
}
