use serde::{Deserialize, Serialize};

use crate::PlannerError;

/// Parameters of the local planner. Units: metres, seconds, metres per second.
///
/// Missing keys take their [`Default`] value; unknown keys are an error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerParams {
    /// ORCA time horizon `tau` for other agents: the chosen velocities of two agents are
    /// collision-free for this long.
    pub time_horizon: f64,
    /// Time horizon `tau_O` of the velocity obstacles of static and moving obstacles.
    pub obstacle_time_horizon: f64,
    /// Radius of the speed-limit sphere of the linear program.
    pub max_speed: f64,
    /// Radius of the agent's bounding sphere, safety margin included.
    pub radius: f64,
    /// Neighbours farther away (centre to centre) are ignored.
    pub neighbour_distance: f64,
    /// Period of the planner, also the time within which an existing overlap is to be
    /// resolved (ORCA's collision case). Must not exceed either time horizon.
    pub time_step: f64,
    /// The most [`Planner::set_margin`](crate::Planner::set_margin) may add to `radius`
    /// for the drone's measured tracking error (0: the radius is fixed).
    pub max_margin: f64,
    /// The drones' acceleration limit (m/s^2): it bounds how far a drone can have strayed
    /// from where its last pose's velocity carries it, by which a planner working from
    /// late poses must keep more distance (`onboard`'s `Pose::uncertainty_at`).
    pub max_acceleration: f64,
}

impl Default for PlannerParams {
    /// Values for 0.25 m quadrotors at 2 m/s, planning at 5 Hz.
    fn default() -> Self {
        Self {
            time_horizon: 2.0,
            obstacle_time_horizon: 1.0,
            max_speed: 2.0,
            radius: 0.3,
            neighbour_distance: 5.0,
            time_step: 0.2,
            max_margin: 0.0,
            max_acceleration: 4.0,
        }
    }
}

impl PlannerParams {
    /// Every field finite and positive, and `time_step` at most both horizons (the
    /// safety arguments hold a velocity for one step and need it inside the horizon).
    pub fn validate(&self) -> Result<(), PlannerError> {
        let fields = [
            ("time_horizon", self.time_horizon),
            ("obstacle_time_horizon", self.obstacle_time_horizon),
            ("max_speed", self.max_speed),
            ("radius", self.radius),
            ("neighbour_distance", self.neighbour_distance),
            ("time_step", self.time_step),
            ("max_acceleration", self.max_acceleration),
        ];
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(PlannerError::InvalidParameter {
                    field,
                    value,
                    reason: "is not finite",
                });
            }
            if value <= 0.0 {
                return Err(PlannerError::InvalidParameter {
                    field,
                    value,
                    reason: "must be positive",
                });
            }
        }
        if !(self.max_margin.is_finite() && self.max_margin >= 0.0) {
            return Err(PlannerError::InvalidParameter {
                field: "max_margin",
                value: self.max_margin,
                reason: "must be finite and not negative",
            });
        }
        if self.time_step > self.time_horizon.min(self.obstacle_time_horizon) {
            return Err(PlannerError::InvalidParameter {
                field: "time_step",
                value: self.time_step,
                reason: "must not exceed time_horizon or obstacle_time_horizon",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::de::IntoDeserializer;
    use serde::de::value::{Error as ValueError, MapDeserializer};

    fn from_pairs(pairs: Vec<(&'static str, f64)>) -> Result<PlannerParams, ValueError> {
        let de: MapDeserializer<'_, _, ValueError> =
            MapDeserializer::new(pairs.into_iter().map(|(k, v)| (k, v.into_deserializer())));
        PlannerParams::deserialize(de)
    }

    #[test]
    fn defaults_are_valid() {
        assert_eq!(PlannerParams::default().validate(), Ok(()));
    }

    #[test]
    fn missing_keys_take_defaults_and_unknown_keys_are_refused() {
        let p = from_pairs(vec![("max_speed", 3.0)]).expect("partial config parses");
        assert_eq!(p.max_speed, 3.0);
        assert_eq!(p.radius, PlannerParams::default().radius);
        let err = from_pairs(vec![("max_sped", 3.0)]).expect_err("typo must be refused");
        assert!(err.to_string().contains("max_sped"), "{err}");
    }

    #[test]
    fn validate_names_the_field() {
        let p = PlannerParams {
            radius: f64::NAN,
            ..PlannerParams::default()
        };
        let err = p.validate().expect_err("NaN radius");
        assert!(err.to_string().starts_with("planner.radius:"), "{err}");
        let p = PlannerParams {
            max_speed: -1.0,
            ..PlannerParams::default()
        };
        assert!(matches!(
            p.validate(),
            Err(PlannerError::InvalidParameter {
                field: "max_speed",
                ..
            })
        ));
        let p = PlannerParams {
            time_step: 1.5,
            ..PlannerParams::default()
        };
        assert!(matches!(
            p.validate(),
            Err(PlannerError::InvalidParameter {
                field: "time_step",
                ..
            })
        ));
    }
}
