#![allow(dead_code)]
//! Helpers shared by the integration tests.

use std::path::PathBuf;

pub fn scenario_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/scenarios")
        .join(name)
}

pub fn load(name: &str) -> sim::Scenario {
    let text = std::fs::read_to_string(scenario_path(name)).expect("scenario file");
    sim::Scenario::from_toml_str(&text).expect("valid scenario")
}
