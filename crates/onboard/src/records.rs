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

    /// How far the drone can be from [`position_at`](Self::position_at)`(t)` (m), flying
    /// at most `max_speed` with at most `max_acceleration`: within the extrapolation its
    /// velocity can have changed by `a s` after `s` seconds (`a s^2 / 2` off the straight
    /// line, and never more than `2 v_max s`), beyond it the drone flies on at up to
    /// `v_max` from where the extrapolation stops. Zero for a pose of `t` or later.
    pub fn uncertainty_at(&self, t: f64, max_speed: f64, max_acceleration: f64) -> f64 {
        let age = t - self.time;
        if age.is_nan() || age <= 0.0 {
            return 0.0;
        }
        let carried = age.min(MAX_POSE_EXTRAPOLATION);
        let bent = (0.5 * max_acceleration * carried * carried).min(2.0 * max_speed * carried);
        bent + max_speed * (age - carried)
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const V_MAX: f64 = 2.0;
    const A_MAX: f64 = 4.0;

    /// Flies a drone from `pose` for `age` seconds in 1 ms steps under piecewise constant
    /// accelerations (each at most `A_MAX`, the speed clamped to `V_MAX`) and returns
    /// where it ends up.
    fn fly(pose: &Pose, age: f64, accelerations: &[Vec3]) -> Vec3 {
        let dt = 1e-3;
        let steps = (age / dt).round() as usize;
        let (mut p, mut v) = (pose.position, pose.velocity);
        for k in 0..steps {
            let a = accelerations[k * accelerations.len() / steps.max(1)];
            let a = if a.norm() > A_MAX {
                a * (A_MAX / a.norm())
            } else {
                a
            };
            let next = v + a * dt;
            // A speed limit takes away acceleration, never adds any.
            v = if next.norm() > V_MAX {
                next * (V_MAX / next.norm())
            } else {
                next
            };
            p += v * dt;
        }
        p
    }

    fn vec3() -> impl Strategy<Value = Vec3> {
        (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_map(|(x, y, z)| Vec3::new(x, y, z))
    }

    proptest! {
        /// However the drone flies within its limits, it is no farther from the late
        /// pose's extrapolation than the uncertainty says.
        #[test]
        fn a_drone_within_its_limits_stays_within_the_uncertainty(
            v in vec3(),
            accelerations in prop::collection::vec(vec3(), 1..6),
            scale in 0.0..4.0f64,
            age in 0.0..1.5f64,
        ) {
            let speed = v.norm();
            let velocity = if speed > 1e-9 { v * (V_MAX * speed.min(1.0) / speed) } else { v };
            let pose = Pose { time: 0.0, position: Vec3::new(1.0, 2.0, 3.0), velocity };
            let accelerations: Vec<Vec3> = accelerations.iter().map(|a| a * scale * A_MAX).collect();
            let flown = fly(&pose, age, &accelerations);
            let off = (flown - pose.position_at(age)).norm();
            // 1 ms steps of the integration: a few millimetres of slack at most.
            prop_assert!(off <= pose.uncertainty_at(age, V_MAX, A_MAX) + 5e-3,
                "off {off}, bound {}", pose.uncertainty_at(age, V_MAX, A_MAX));
        }
    }

    #[test]
    fn the_uncertainty_is_that_of_the_hardest_turn_and_then_of_flying_on() {
        let pose = Pose {
            time: 1.0,
            position: Vec3::zeros(),
            velocity: Vec3::new(1.0, 0.0, 0.0),
        };
        // No age, or a pose from the future: nothing to miss.
        assert_eq!(pose.uncertainty_at(1.0, V_MAX, A_MAX), 0.0);
        assert_eq!(pose.uncertainty_at(0.5, V_MAX, A_MAX), 0.0);
        assert_eq!(pose.uncertainty_at(f64::NAN, V_MAX, A_MAX), 0.0);
        // 0.2 s: a sideways push at A_MAX bends the path by a t^2 / 2 = 8 cm.
        assert!((pose.uncertainty_at(1.2, V_MAX, A_MAX) - 0.08).abs() < 1e-12);
        // A drone that can barely accelerate is bounded by the turn, one that can
        // accelerate hard by reversing its velocity (2 v_max t).
        assert!((pose.uncertainty_at(1.2, V_MAX, 1e3) - 0.8).abs() < 1e-12);
        // 0.8 s: extrapolated for 0.5 s (0.5 m off at most), then flown on at up to
        // v_max for 0.3 s.
        assert!((pose.uncertainty_at(1.8, V_MAX, A_MAX) - (0.5 + 0.6)).abs() < 1e-12);
    }
}
