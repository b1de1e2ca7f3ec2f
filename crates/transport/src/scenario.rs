//! One agent's configuration from a scenario file, as the embedded simulator builds it.
//!
//! The [`AgentConfig`] comes from [`sim::agent_config`], the same function the embedded
//! simulation uses, so a peer runs exactly the agent of the embedded run; this adds the
//! planner settings the driver needs.

use planner::PlannerParams;
use protocol::{AgentConfig, AgentId, Reference};
use sim::{Scenario, Variant};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum SetupError {
    #[error("scenario: {0}")]
    Scenario(#[from] sim::ScenarioError),
    #[error("variant {variant} does not exist (the scenario has {count})")]
    NoSuchVariant { variant: usize, count: usize },
    #[error("agent {0} is not in the scenario's agents")]
    NoSuchAgent(AgentId),
    #[error("agent {0} is in no team")]
    NoTeam(AgentId),
}

/// Everything one agent's driver needs from the scenario.
#[derive(Debug, Clone)]
pub struct AgentSetup {
    pub config: AgentConfig,
    /// The reference of its initial team.
    pub reference: Reference,
    pub variant: Variant,
    pub planner: PlannerParams,
    /// Planner rate (Hz): observations and setpoints.
    pub planner_rate: f64,
    /// Distance within which the planner slows down to the target (m).
    pub slow_radius: f64,
}

/// The setup of agent `id` in variant `variant` of `scenario`.
pub fn agent_setup(
    scenario: &Scenario,
    variant: usize,
    id: AgentId,
) -> Result<AgentSetup, SetupError> {
    scenario.validate()?;
    let variants = scenario.variants();
    let v = *variants.get(variant).ok_or(SetupError::NoSuchVariant {
        variant,
        count: variants.len(),
    })?;
    if !scenario.agents.iter().any(|a| a.id == id) {
        return Err(SetupError::NoSuchAgent(id));
    }
    let team = scenario
        .teams
        .iter()
        .find(|t| t.members.contains(&id))
        .ok_or(SetupError::NoTeam(id))?;
    let mut members = team.members.clone();
    members.sort_unstable();
    let config = sim::agent_config(scenario, v, id, members, scenario.template_library()?);
    let planner = scenario.planner_params();
    Ok(AgentSetup {
        config,
        reference: team.reference.clone(),
        variant: v,
        planner,
        planner_rate: scenario.planner.rate,
        slow_radius: scenario.planner.slow_radius,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quick() -> Scenario {
        let text = include_str!("../../../configs/scenarios/quick.toml");
        Scenario::from_toml_str(text).unwrap()
    }

    #[test]
    fn setup_matches_the_scenario_and_rejects_unknown_agents() {
        let s = quick();
        let setup = agent_setup(&s, 0, 1).unwrap();
        assert_eq!(setup.config.id, 1);
        assert_eq!(setup.config.initial_team, vec![0, 1, 2]);
        assert_eq!(setup.config.swarm_id, s.swarm_id);
        assert_eq!(setup.planner_rate, s.planner.rate);
        assert!(protocol::Agent::new(setup.config, setup.reference).is_ok());
        assert!(matches!(
            agent_setup(&s, 0, 99),
            Err(SetupError::NoSuchAgent(99))
        ));
        assert!(matches!(
            agent_setup(&s, 1000, 0),
            Err(SetupError::NoSuchVariant { .. })
        ));
    }
}
