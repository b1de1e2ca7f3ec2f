//! Every file of every target's corpus (`fuzz/corpus/<target>/`) and regressions
//! (`fuzz/regressions/<target>/`) through its function: how the fuzz targets run on
//! stable, in every test run. A corpus must not be empty; the seeds in it must be those
//! the project's encoders make today (but for the time in a MAVLink signature).

use std::path::{Path, PathBuf};

fn files(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    paths.sort();
    paths
}

fn run_dir(target: &str, f: fuzzing::Target, dir: &Path) -> usize {
    let paths = files(dir);
    for path in &paths {
        let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let result = std::panic::catch_unwind(|| f(&bytes));
        assert!(result.is_ok(), "{target}: {} panics", path.display());
    }
    paths.len()
}

#[test]
fn every_corpus_and_regression_file_runs_through_its_target() {
    let root = fuzzing::seeds::repo_root().join("fuzz");
    for &(target, f) in fuzzing::TARGETS {
        let corpus = run_dir(target, f, &root.join("corpus").join(target));
        assert!(corpus > 0, "fuzz/corpus/{target} is empty");
        run_dir(target, f, &root.join("regressions").join(target));
    }
}

#[test]
fn the_committed_seeds_are_those_the_encoders_make() {
    let root = fuzzing::seeds::repo_root().join("fuzz/corpus");
    for seed in fuzzing::seeds::all() {
        let path = root.join(seed.target).join(format!("seed-{}", seed.name));
        let committed = std::fs::read(&path).unwrap_or_else(|e| {
            panic!(
                "{}: {e} (cargo run --release -p fuzzing --example seeds)",
                path.display()
            )
        });
        assert!(
            committed == seed.bytes || !seed.stable,
            "{} differs from what the encoders make now (cargo run --release -p fuzzing --example seeds)",
            path.display()
        );
    }
}

#[test]
fn every_seed_runs_through_its_target() {
    for seed in fuzzing::seeds::all() {
        let f = fuzzing::TARGETS
            .iter()
            .find(|(t, _)| *t == seed.target)
            .map(|(_, f)| *f)
            .unwrap_or_else(|| panic!("no target {}", seed.target));
        f(&seed.bytes);
        if seed.target == "world_messages" {
            assert!(
                fuzzing::world_message_decodes(&seed.bytes),
                "seed {} does not decode: its target never gets past the decoder",
                seed.name
            );
        }
    }
}
