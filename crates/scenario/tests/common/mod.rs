#![allow(dead_code)]
//! Helpers shared by the integration tests.

use std::path::PathBuf;

pub fn scenario_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs/scenarios")
        .join(name)
}

pub fn load(name: &str) -> scenario::Scenario {
    let text = std::fs::read_to_string(scenario_path(name)).expect("scenario file");
    scenario::Scenario::from_toml_str(&text).expect("valid scenario")
}

/// A minimal valid scenario to mutate in the tests.
pub const MINIMAL: &str = r#"
name = "minimal"
duration = 2.0

[[agents]]
id = 0
position = [0.0, 0.0, 1.0]

[[agents]]
id = 1
position = [0.0, 1.0, 1.0]

[[agents]]
id = 2
position = [0.0, 2.0, 1.0]

[[teams]]
members = [0, 1, 2]
reference = { kind = "fixed", position = [3.0, 1.0, 1.0] }
"#;
