//! Settings of the optimal formation state (thesis 4-4 and 5-1-1), with the thesis's
//! values as defaults.

use geom::RobotShape;
use nalgebra::{Quaternion, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::FormationError;

/// Default of [`FormationSettings::min_slot_clearance`]: none beyond the bodies
/// themselves (README, decisions, *Slot clearance*: a positive default makes the crowded
/// end of the sixteen-robot run infeasible).
pub const DEFAULT_MIN_SLOT_CLEARANCE: f64 = 0.0;

/// The weights `w_t, w_s, w_q` of the cost (4-19). Thesis 5-1-1: 0.5, 1, 2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Weights {
    /// `w_t`, on the squared distance of the translation to the reference.
    pub translation: f64,
    /// `w_s`, on the squared deviation of the scale from the preferred scale.
    pub scale: f64,
    /// `w_q`, on the squared quaternion distance to the preferred orientation.
    pub rotation: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Self {
            translation: 0.5,
            scale: 1.0,
            rotation: 2.0,
        }
    }
}

/// Which rotations the formation may take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RotationMode {
    /// Rotation about the vertical axis only, as in the thesis's simulations (5-1-1):
    /// globally optimal over yaw to [`YawSearch::tolerance`].
    #[default]
    Yaw,
    /// Any rotation: the best yaw solution refined by sequential convex programming
    /// on the quaternion (a local optimum never worse than the yaw-only one).
    Full,
}

/// The global search over yaw: coarse intervals, then best-first bisection with
/// certified lower bounds (see [`crate::FormationSolver`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct YawSearch {
    /// Number of equal yaw intervals of the coarse grid over `[-pi, pi)`.
    pub coarse_intervals: usize,
    /// Absolute cost tolerance: the search stops when no interval's lower bound is more
    /// than this below the best cost found.
    pub tolerance: f64,
    /// Bound on the intervals examined per template (beyond the coarse grid).
    pub max_nodes: usize,
    /// Intervals narrower than this (rad) are not split further.
    pub min_width: f64,
}

impl Default for YawSearch {
    fn default() -> Self {
        Self {
            coarse_intervals: 16,
            tolerance: 1e-6,
            max_nodes: 2000,
            min_width: 1e-9,
        }
    }
}

/// The point the translation term of (4-19) pulls towards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TranslationGoal {
    /// `p_r(t_0 + tau)` itself, as (4-19) is written. With a reference farther than the
    /// team can fly in `tau`, the pull `2 w_t |t - p_r|` grows with the distance and
    /// outweighs `w_s (s - s~)^2`: the formation shrinks to its smallest scale to gain
    /// centimetres at the edge of the reachable region.
    Reference,
    /// The progress point: the point closest to `p_r(t_0 + tau)` at which a formation of
    /// the preferred scale fits in the slice of `P^k` (the slice eroded by the team's
    /// template envelope at `s~`), or, where none fits, the point of the slice closest to
    /// the reference. The formation keeps its preferred scale wherever the region admits
    /// it and shrinks only as far as the free space requires.
    #[default]
    ProgressPoint,
}

/// The sequential convex program of [`RotationMode::Full`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScpSettings {
    pub max_iterations: usize,
    /// Initial trust region on each component of the rotation step (rad).
    pub initial_trust: f64,
    /// The SCP stops when the trust region shrinks below this (rad).
    pub min_trust: f64,
}

impl Default for ScpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            initial_trust: 0.3,
            min_trust: 1e-7,
        }
    }
}

/// Everything the optimal formation state (4-18)-(4-20) needs besides the region, the
/// reference and the templates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FormationSettings {
    pub weights: Weights,
    /// The preferred scale `s~` of (4-19); 1.5 in the thesis.
    pub preferred_scale: f64,
    /// The preferred orientation `q~` as a yaw angle (rad), used unless
    /// `preferred_quaternion` is given.
    pub preferred_yaw: f64,
    /// The preferred orientation `q~` as a quaternion `[w, x, y, z]` (normalised).
    pub preferred_quaternion: Option<[f64; 4]>,
    pub rotation: RotationMode,
    pub robot: RobotShape,
    /// Clearance (m) that every pair of slots keeps between the robots' bodies on top of
    /// `2 max(r, h)`: the scale never goes below `(2 max(r, h) + clearance) / d_0`.
    pub min_slot_clearance: f64,
    pub translation_goal: TranslationGoal,
    pub yaw_search: YawSearch,
    pub scp: ScpSettings,
}

impl Default for FormationSettings {
    fn default() -> Self {
        Self {
            weights: Weights::default(),
            preferred_scale: 1.5,
            preferred_yaw: 0.0,
            preferred_quaternion: None,
            rotation: RotationMode::Yaw,
            robot: RobotShape::default(),
            min_slot_clearance: DEFAULT_MIN_SLOT_CLEARANCE,
            translation_goal: TranslationGoal::default(),
            yaw_search: YawSearch::default(),
            scp: ScpSettings::default(),
        }
    }
}

fn config_error(path: &str, message: impl Into<String>) -> FormationError {
    FormationError::Config {
        path: path.to_string(),
        message: message.into(),
    }
}

fn positive(path: &str, v: f64) -> Result<(), FormationError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(config_error(
            path,
            format!("must be finite and > 0, got {v}"),
        ))
    }
}

fn non_negative(path: &str, v: f64) -> Result<(), FormationError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(config_error(
            path,
            format!("must be finite and >= 0, got {v}"),
        ))
    }
}

impl FormationSettings {
    /// Checks every value; the error names the key path relative to `prefix`
    /// (e.g. `settings.weights.scale`).
    pub fn validate(&self, prefix: &str) -> Result<(), FormationError> {
        let key = |k: &str| {
            if prefix.is_empty() {
                k.to_string()
            } else {
                format!("{prefix}.{k}")
            }
        };
        positive(&key("weights.translation"), self.weights.translation)?;
        positive(&key("weights.scale"), self.weights.scale)?;
        positive(&key("weights.rotation"), self.weights.rotation)?;
        positive(&key("preferred_scale"), self.preferred_scale)?;
        if !self.preferred_yaw.is_finite() {
            return Err(config_error(
                &key("preferred_yaw"),
                format!("not finite: {}", self.preferred_yaw),
            ));
        }
        if let Some(q) = self.preferred_quaternion {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !q.iter().all(|v| v.is_finite()) || n < 1e-9 {
                return Err(config_error(
                    &key("preferred_quaternion"),
                    format!("must be a finite non-zero quaternion, got {q:?}"),
                ));
            }
        }
        non_negative(&key("robot.radius"), self.robot.radius)?;
        non_negative(&key("robot.half_height"), self.robot.half_height)?;
        non_negative(&key("min_slot_clearance"), self.min_slot_clearance)?;
        let ys = &self.yaw_search;
        if ys.coarse_intervals < 2 || ys.coarse_intervals > 4096 {
            return Err(config_error(
                &key("yaw_search.coarse_intervals"),
                format!("must be in 2..=4096, got {}", ys.coarse_intervals),
            ));
        }
        positive(&key("yaw_search.tolerance"), ys.tolerance)?;
        positive(&key("yaw_search.min_width"), ys.min_width)?;
        let scp = &self.scp;
        positive(&key("scp.initial_trust"), scp.initial_trust)?;
        positive(&key("scp.min_trust"), scp.min_trust)?;
        if scp.initial_trust > std::f64::consts::PI {
            return Err(config_error(
                &key("scp.initial_trust"),
                format!("must be <= pi, got {}", scp.initial_trust),
            ));
        }
        Ok(())
    }

    /// The preferred orientation `q~` as a unit quaternion.
    pub fn preferred_rotation(&self) -> UnitQuaternion<f64> {
        match self.preferred_quaternion {
            Some([w, x, y, z]) => UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
            None => yaw_quaternion(self.preferred_yaw),
        }
    }
}

/// `q(yaw) = [cos(yaw/2), 0, 0, sin(yaw/2)]`, the rotation by `yaw` about `z`.
pub fn yaw_quaternion(yaw: f64) -> UnitQuaternion<f64> {
    let (s, c) = (0.5 * yaw).sin_cos();
    UnitQuaternion::new_unchecked(Quaternion::new(c, 0.0, 0.0, s))
}

/// The rotation term of (4-19), `w_q min(||q - q~||^2, ||q + q~||^2) = w_q (2 - 2|q.q~|)`:
/// `q` and `-q` are the same rotation, so the distance is taken to the nearer of the
/// two representatives of `q~`.
pub fn rotation_cost(w_q: f64, q: &UnitQuaternion<f64>, q_pref: &UnitQuaternion<f64>) -> f64 {
    let dot = q.coords.dot(&q_pref.coords).abs().min(1.0);
    w_q * (2.0 - 2.0 * dot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_table_with_one_dimension_keeps_the_default_of_the_other() {
        let s: FormationSettings = toml::from_str("[robot]\nradius = 0.3\n").unwrap();
        assert_eq!(
            s.robot,
            RobotShape {
                radius: 0.3,
                half_height: 0.1
            }
        );
        let s: FormationSettings = toml::from_str("preferred_scale = 2.0\n").unwrap();
        assert_eq!(s.robot, RobotShape::default());
        assert_eq!(s.robot.clearance(), 0.5);
        assert!(toml::from_str::<FormationSettings>("[robot]\nradius = 0.3\nwidth = 1\n").is_err());
    }
}
