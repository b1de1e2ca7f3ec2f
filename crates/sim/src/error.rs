//! Errors of the simulator.

use protocol::AgentId;
use thiserror::Error;

/// Why a run could not be set up or carried out.
#[derive(Debug, Error)]
pub enum SimError {
    #[error(transparent)]
    Scenario(#[from] scenario::ScenarioError),
    #[error(transparent)]
    Setup(#[from] scenario::SetupError),
    #[error("variant {variant} does not exist: the scenario has {count}")]
    NoSuchVariant { variant: usize, count: usize },
    #[error("world")]
    World(#[from] world::WorldError),
    #[error("agent {id}")]
    Agent {
        id: AgentId,
        #[source]
        source: protocol::ConfigError,
    },
    #[error("onboard software of agent {id}")]
    Onboard {
        id: AgentId,
        #[source]
        source: onboard::OnboardError,
    },
    #[error("radio")]
    Radio(#[source] net_emulator::RadioError),
    #[error("a simulation worker panicked")]
    WorkerPanicked,
}
