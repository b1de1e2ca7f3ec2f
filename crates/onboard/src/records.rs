//! What the onboard core takes from and gives to the world around it: the drone's pose,
//! the planner's setpoint and the agent's telemetry. The Zenoh binding carries these
//! very types on its keys (`world/pose/<id>`, `cmd/<id>/setpoint`, `telemetry/<id>`).

use std::collections::BTreeMap;

use geom::Vec3;
use protocol::{AgentId, Time};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A record held a NaN or an infinity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("non-finite value in {0}")]
pub struct NonFinite(pub &'static str);

/// A drone's pose at `time`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub time: Time,
    pub position: Vec3,
    pub velocity: Vec3,
}

/// A pose is carried forward by its velocity at most this long (s), so that a stale one
/// is not flown off to infinity.
pub const MAX_POSE_EXTRAPOLATION: f64 = 0.5;

impl Pose {
    /// The drone's position at `t`: carried forward by the pose's velocity from its time
    /// (at most [`MAX_POSE_EXTRAPOLATION`]); a pose from after `t` is taken as it is.
    pub fn position_at(&self, t: f64) -> Vec3 {
        let ahead = (t - self.time).clamp(0.0, MAX_POSE_EXTRAPOLATION);
        self.position + self.velocity * ahead
    }

    pub fn check(&self) -> Result<(), NonFinite> {
        if self.time.is_finite() && finite(&self.position) && finite(&self.velocity) {
            Ok(())
        } else {
            Err(NonFinite("pose"))
        }
    }
}

/// A velocity setpoint from the local planner, with the target it steers to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Setpoint {
    pub time: Time,
    pub velocity: Vec3,
    pub target: Option<Vec3>,
}

impl Setpoint {
    pub fn check(&self) -> Result<(), NonFinite> {
        if self.time.is_finite()
            && finite(&self.velocity)
            && self.target.as_ref().is_none_or(finite)
        {
            Ok(())
        } else {
            Err(NonFinite("setpoint"))
        }
    }
}

/// What an agent reports about itself, once per planner step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    pub time: Time,
    pub agent: AgentId,
    pub team: u64,
    pub members: Vec<AgentId>,
    pub target: Option<Vec3>,
    pub in_region: bool,
    /// Events since the last telemetry, as the protocol reports them.
    pub events: Vec<protocol::Event>,
    /// Compute time of the agent's last complete iteration (µs).
    pub compute_us: f64,
    /// Shared-clock seconds from the start of the last decided epoch to its decision
    /// (the latency of one iteration: three floods and the computations).
    pub decision_delay: Option<f64>,
    pub messages_sent: u64,
    pub bytes_sent: u64,
    /// Iterations the agent has run.
    pub iterations: u64,
    /// Radio messages handed to the agent.
    pub messages_received: u64,
    /// Dropped inputs by `<channel>/<reason>`: the shell's (`pose/malformed`, ...), the
    /// core's (`radio/out_of_range`, ...) and the agent's own radio drops
    /// (`radio/Malformed`, ...).
    pub dropped: BTreeMap<String, u64>,
}

pub(crate) fn finite(v: &Vec3) -> bool {
    v.iter().all(|x| x.is_finite())
}
