//! Every file under `experiments/` parses and expands: the run files into
//! validated run configurations, the sweep files into their points, the
//! controller files into 24 weights. A typo in any of them fails here, not in
//! the middle of a night's sweep.

use std::path::{Path, PathBuf};

use coordinator::study::spec::SweepSpec;
use coordinator::RunConfig;

fn experiments() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments")
}

fn toml_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_experiment_file_parses_validates_and_expands() {
    let (mut runs, mut sweeps) = (0, 0);
    for path in toml_files(&experiments()) {
        let text = std::fs::read_to_string(&path).unwrap();
        let name = path.display().to_string();
        if text.contains("[[series]]") {
            let spec = SweepSpec::from_toml_str(&text, &name).unwrap_or_else(|e| panic!("{e:#}"));
            let points = spec.points().unwrap_or_else(|e| panic!("{name}: {e:#}"));
            assert!(!points.is_empty(), "{name} has no point");
            // The file's name is its experiment's name (report links rely on it).
            assert_eq!(
                path.file_stem().unwrap().to_str().unwrap(),
                spec.name,
                "{name}"
            );
            sweeps += 1;
        } else {
            let mut c = RunConfig::from_toml_file(&path).unwrap_or_else(|e| panic!("{e}"));
            c.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            runs += 1;
        }
    }
    assert!(sweeps >= 8 && runs >= 3, "{sweeps} sweeps, {runs} runs");
}

#[test]
fn every_controller_file_holds_24_finite_weights() {
    let files = toml_files(&experiments().join("controllers"));
    assert!(!files.is_empty());
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let w = robot_agent::parse_weights(&text, &path.display().to_string()).unwrap();
        assert_eq!(w.len(), robot_agent::WEIGHTS);
    }
}

#[test]
fn a_misspelled_plot_setting_is_refused_with_its_name() {
    let text = std::fs::read_to_string(experiments().join("fig6.toml")).unwrap();
    let bad = text.replace("kind = \"bar\"", "kind = \"bars\"");
    let e = SweepSpec::from_toml_str(&bad, "fig6.toml").unwrap_err();
    assert!(format!("{e:#}").contains("bars"), "{e:#}");
    let bad = text.replace("x = \"robots\"", "x = \"robot\"");
    assert!(SweepSpec::from_toml_str(&bad, "fig6.toml").is_err());
}
