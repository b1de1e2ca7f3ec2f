//! Errors of the simulator.

use thiserror::Error;

/// Why a scenario was refused. `key` is the path of the offending value, e.g.
/// `scenario.agents[2].position`.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ScenarioError {
    /// The TOML did not parse or named a key that does not exist.
    #[error("scenario: {0}")]
    Parse(String),
    /// A value is out of range or inconsistent with another.
    #[error("{key}: {reason}")]
    Invalid { key: String, reason: String },
}

impl ScenarioError {
    pub(crate) fn invalid(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Invalid {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

/// Why a run could not be set up or carried out.
#[derive(Debug, Error)]
pub enum SimError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("variant {variant} does not exist: the scenario has {count}")]
    NoSuchVariant { variant: usize, count: usize },
    #[error("obstacle {index}: {source}")]
    Obstacle {
        index: usize,
        #[source]
        source: geom::GeomError,
    },
    #[error("agent {id}: {reason}")]
    Agent { id: u32, reason: String },
    #[error("planner: {0}")]
    Planner(String),
    #[error("radio: {0}")]
    Radio(String),
    #[error("templates: {0}")]
    Templates(#[from] formation::FormationError),
    #[error("a simulation worker panicked")]
    WorkerPanicked,
}
