//! Errors of the scenario and agent files.

use protocol::AgentId;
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

/// Why one drone's configuration could not be built.
#[derive(Debug, Error)]
pub enum SetupError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("variant {variant} does not exist (the scenario has {count})")]
    NoSuchVariant { variant: usize, count: usize },
    #[error("agent {0} is not in the scenario's agents")]
    NoSuchAgent(AgentId),
    #[error("agent {0} is in no team")]
    NoTeam(AgentId),
}
