//! Every key expression of the swarm, in one place. All keys live under
//! `swarm/<swarm-id>/`:
//!
//! | key | publisher | payload | meaning |
//! | --- | --- | --- | --- |
//! | `radio/<agent>/out` | agent | protocol envelope (bytes) | what the agent broadcasts on its radio |
//! | `radio/<agent>/in` | emulator | protocol envelope (bytes) | what the emulated radio delivers to the agent |
//! | `world/pose/<agent>` | sim (or mocap gateway) | [`Pose`](crate::messages::Pose) | the drone's true pose |
//! | `world/sensed/<agent>` | sim (or perception) | [`Sensed`](crate::messages::Sensed) | obstacles within `r_B` |
//! | `world/clock` | sim | [`Clock`](crate::messages::Clock) | the shared simulated clock |
//! | `cmd/<agent>/setpoint` | agent | [`Setpoint`](crate::messages::Setpoint) | velocity setpoint at the planner rate |
//! | `ref/<team-or-all>` | operator | [`ReferenceUpdate`](crate::messages::ReferenceUpdate) | a team's (or every team's) reference |
//! | `telemetry/<agent>` | agent | [`Telemetry`](crate::messages::Telemetry) | team, target, events, counters |
//! | `alive/<agent>` | agent | liveliness token | the agent is running |
//! | `cmd/<agent>/emergency`, `cmd/all/emergency` | operator | gateway's `Emergency` | land or cut the motors: one drone, or all |
//! | `gateway/<agent>/state` | gateway | gateway's `GatewayState` | the vehicle link, phase, watchdog, counters |
//! | `mocap/<agent>` | motion capture | gateway's `MocapPose` | the drone's measured pose and attitude |
//! | `emulator/fault` | emulator (queryable) | [`FaultCommand`](crate::messages::FaultCommand) | live fault injection |
//! | `emulator/counters` | emulator (queryable) | JSON | the fate of every message so far |
//! | `sync/step` | sim, in lockstep | [`StepGrant`](crate::messages::StepGrant) | the emulator may run one motion step |
//! | `sync/stepped` | emulator, in lockstep | [`StepDone`](crate::messages::StepDone) | every window of the step has run |
//! | `sync/window` | emulator, in lockstep | [`WindowGrant`](crate::messages::WindowGrant) | every agent may run one window of time |
//! | `sync/<agent>/done` | agent, in lockstep | [`WindowDone`](crate::messages::WindowDone) | the agent has run its window |
//!
//! Agents are numbered by their `protocol::AgentId`.

use protocol::AgentId;

/// The key expressions of one swarm.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    prefix: String,
}

impl Keys {
    /// Keys under `swarm/<swarm_id>/`.
    pub fn new(swarm_id: u32) -> Self {
        Self {
            prefix: format!("swarm/{swarm_id}"),
        }
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn radio_out(&self, agent: AgentId) -> String {
        format!("{}/radio/{agent}/out", self.prefix)
    }

    /// Every agent's `out`, for the emulator and for agents in direct mode.
    pub fn radio_out_all(&self) -> String {
        format!("{}/radio/*/out", self.prefix)
    }

    pub fn radio_in(&self, agent: AgentId) -> String {
        format!("{}/radio/{agent}/in", self.prefix)
    }

    /// Every agent's `in`, for observers of the emulated radio.
    pub fn radio_in_all(&self) -> String {
        format!("{}/radio/*/in", self.prefix)
    }

    pub fn pose(&self, agent: AgentId) -> String {
        format!("{}/world/pose/{agent}", self.prefix)
    }

    pub fn pose_all(&self) -> String {
        format!("{}/world/pose/*", self.prefix)
    }

    pub fn sensed(&self, agent: AgentId) -> String {
        format!("{}/world/sensed/{agent}", self.prefix)
    }

    pub fn clock(&self) -> String {
        format!("{}/world/clock", self.prefix)
    }

    pub fn setpoint(&self, agent: AgentId) -> String {
        format!("{}/cmd/{agent}/setpoint", self.prefix)
    }

    pub fn setpoint_all(&self) -> String {
        format!("{}/cmd/*/setpoint", self.prefix)
    }

    /// `ref/<team>` for a team id, or `ref/all`.
    pub fn reference(&self, team: Option<u64>) -> String {
        match team {
            Some(t) => format!("{}/ref/{t}", self.prefix),
            None => format!("{}/ref/all", self.prefix),
        }
    }

    pub fn reference_all(&self) -> String {
        format!("{}/ref/*", self.prefix)
    }

    pub fn telemetry(&self, agent: AgentId) -> String {
        format!("{}/telemetry/{agent}", self.prefix)
    }

    pub fn telemetry_all(&self) -> String {
        format!("{}/telemetry/*", self.prefix)
    }

    pub fn alive(&self, agent: AgentId) -> String {
        format!("{}/alive/{agent}", self.prefix)
    }

    pub fn alive_all(&self) -> String {
        format!("{}/alive/*", self.prefix)
    }

    /// An operator's emergency command for one drone's gateway.
    pub fn emergency(&self, agent: AgentId) -> String {
        format!("{}/cmd/{agent}/emergency", self.prefix)
    }

    /// An operator's emergency command for every gateway (land-all).
    pub fn emergency_all(&self) -> String {
        format!("{}/cmd/all/emergency", self.prefix)
    }

    pub fn gateway_state(&self, agent: AgentId) -> String {
        format!("{}/gateway/{agent}/state", self.prefix)
    }

    pub fn gateway_state_all(&self) -> String {
        format!("{}/gateway/*/state", self.prefix)
    }

    /// A motion-capture pose of one drone.
    pub fn mocap(&self, agent: AgentId) -> String {
        format!("{}/mocap/{agent}", self.prefix)
    }

    pub fn emulator_fault(&self) -> String {
        format!("{}/emulator/fault", self.prefix)
    }

    pub fn emulator_counters(&self) -> String {
        format!("{}/emulator/counters", self.prefix)
    }

    /// Lockstep: the world's grant of a motion step to the emulator.
    pub fn sync_step(&self) -> String {
        format!("{}/sync/step", self.prefix)
    }

    /// Lockstep: the emulator has run the granted step.
    pub fn sync_step_done(&self) -> String {
        format!("{}/sync/stepped", self.prefix)
    }

    /// Lockstep: the emulator's grant of a window of time to every agent.
    pub fn sync_window(&self) -> String {
        format!("{}/sync/window", self.prefix)
    }

    /// Lockstep: one agent has run its window.
    pub fn sync_done(&self, agent: AgentId) -> String {
        format!("{}/sync/{agent}/done", self.prefix)
    }

    pub fn sync_done_all(&self) -> String {
        format!("{}/sync/*/done", self.prefix)
    }

    /// The agent id in a key of the form `<prefix>/<kind>/<agent>/...` or
    /// `<prefix>/world/<kind>/<agent>`, e.g. of a `radio/*/out` sample.
    pub fn agent_of(&self, key: &str) -> Option<AgentId> {
        let rest = key.strip_prefix(&self.prefix)?.strip_prefix('/')?;
        let mut parts = rest.split('/');
        let first = parts.next()?;
        let id = if first == "world" {
            parts.nth(1)?
        } else {
            parts.next()?
        };
        id.parse().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_design_and_agents_parse_back() {
        let k = Keys::new(7);
        assert_eq!(k.radio_out(3), "swarm/7/radio/3/out");
        assert_eq!(k.radio_in(3), "swarm/7/radio/3/in");
        assert_eq!(k.pose(12), "swarm/7/world/pose/12");
        assert_eq!(k.clock(), "swarm/7/world/clock");
        assert_eq!(k.setpoint(1), "swarm/7/cmd/1/setpoint");
        assert_eq!(k.reference(None), "swarm/7/ref/all");
        assert_eq!(k.alive(2), "swarm/7/alive/2");
        assert_eq!(k.agent_of(&k.radio_out(42)), Some(42));
        assert_eq!(k.agent_of(&k.pose(5)), Some(5));
        assert_eq!(k.agent_of(&k.sensed(6)), Some(6));
        assert_eq!(k.agent_of(&k.alive(9)), Some(9));
        assert_eq!(k.emergency(4), "swarm/7/cmd/4/emergency");
        assert_eq!(k.emergency_all(), "swarm/7/cmd/all/emergency");
        assert_eq!(k.gateway_state(4), "swarm/7/gateway/4/state");
        assert_eq!(k.mocap(4), "swarm/7/mocap/4");
        assert_eq!(k.agent_of(&k.emergency(4)), Some(4));
        assert_eq!(k.agent_of(&k.gateway_state(4)), Some(4));
        assert_eq!(k.agent_of(&k.emergency_all()), None);
        assert_eq!(k.agent_of(&k.sync_done(11)), Some(11));
        assert_eq!(k.agent_of(&k.sync_step_done()), None);
        assert_eq!(k.agent_of("swarm/8/radio/1/out"), None);
        assert_eq!(k.agent_of("swarm/7/radio/x/out"), None);
    }
}
