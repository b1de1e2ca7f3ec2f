//! The intermediate goal of thesis 4-2-1 and 4-2-2, and the translated goal and seed
//! points of 4-2-3 that initialise the goal-directed region.
//!
//! One call, [`intermediate_goal`], runs the steps in the thesis's order:
//!
//! 1. collision check of the direct path `p -> p_r` against the consensus obstacles
//!    ([`collision_check`], 4-2-1); a free path gives [`AvoidanceAction::Direct`];
//! 2. for the closest obstacle hit, the avoidance action and `p_int`: by projection onto
//!    the avoidance planes of the body frame `S_b` for a static obstacle
//!    ([`intermediate_goal_static`], (4-1)-(4-4)), by the linearised velocity obstacle
//!    and the closest-approach time for a dynamic one ([`intermediate_goal_dynamic`],
//!    (4-5)-(4-9));
//! 3. the translated goal `p~_int` ([`translated_intermediate_goal`], (4-10), Appendix A)
//!    and the seed time `tau` or `t_min`, from which [`seed_points`] gives the two
//!    position-time points (4-11), (4-12) of the initial ellipsoid.
//!
//! Everything is deterministic for the same inputs (ties are broken by fixed rules
//! documented at each step), so the agents of a team that agree on the obstacle set
//! agree on the avoidance action. The obstacles are taken as given: already dilated by
//! the robot shape, in the order of the consensus set. Clipping `p~_int` to a reachable
//! or bounded region is the caller's job.

mod collision;
mod frame;
mod projection;
mod translate;
mod velocity_obstacle;

#[cfg(test)]
mod tests;

use geom::{GeomError, LiftedObstacle, Vec3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use collision::{Collision, TOUCH_TOL, collision_check, collision_distance};
pub use frame::{BodyFrame, VERTICAL_SINE_TOL};
pub use projection::{
    ANGLE_TIE_TOL, AvoidancePlane, PlaneExtremes, ProjectedVertex, Side, StaticChoice,
    intermediate_goal_static, plane_extremes, projected_intermediate_goal,
};
pub use translate::{
    body_rotation, intermediate_goal_rotation, seed_points, translated_intermediate_goal,
};
pub use velocity_obstacle::{
    DynamicChoice, LinearisedVelocityObstacle, closest_approach_time, closest_obstacle_position,
    intermediate_goal_dynamic,
};

/// A robot closer than this (m) to its reference is at the reference.
pub const AT_REFERENCE_TOL: f64 = 1e-9;
/// A point is inside an obstacle only if it is deeper than this (m) behind every face;
/// a point on the boundary of the dilated obstacle touches it without colliding.
pub const INSIDE_TOL: f64 = 1e-9;
/// Relative tolerance on an obstacle's horizon against the input horizon.
const TAU_REL_TOL: f64 = 1e-9;

/// The avoidance action implied by the intermediate goal. Left and right are seen along
/// the direction of travel `x_b` (left = `+y_b`), above and below along `z_b`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AvoidanceAction {
    /// No collision on the direct path: the reference is the intermediate goal.
    Direct,
    Left,
    Right,
    Above,
    Below,
}

impl AvoidanceAction {
    /// The order of the four constraints of the linearised velocity obstacle (4-5), which
    /// is also the tie order of (4-6).
    pub const DYNAMIC_ORDER: [Self; 4] = [Self::Left, Self::Right, Self::Above, Self::Below];

    /// The action of extreme `side` in `plane`: max => left / above, min => right / below.
    pub fn from_plane_side(plane: AvoidancePlane, side: Side) -> Self {
        match (plane, side) {
            (AvoidancePlane::Horizontal, Side::Positive) => Self::Left,
            (AvoidancePlane::Horizontal, Side::Negative) => Self::Right,
            (AvoidancePlane::Vertical, Side::Positive) => Self::Above,
            (AvoidancePlane::Vertical, Side::Negative) => Self::Below,
        }
    }

    /// The plane and extreme of an avoiding action; `None` for [`Self::Direct`].
    pub fn plane_side(self) -> Option<(AvoidancePlane, Side)> {
        match self {
            Self::Direct => None,
            Self::Left => Some((AvoidancePlane::Horizontal, Side::Positive)),
            Self::Right => Some((AvoidancePlane::Horizontal, Side::Negative)),
            Self::Above => Some((AvoidancePlane::Vertical, Side::Positive)),
            Self::Below => Some((AvoidancePlane::Vertical, Side::Negative)),
        }
    }
}

/// Whether the obstacle the goal accounts for was static or dynamic; it decides the
/// seed time (4-12).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObstacleKind {
    Static,
    Dynamic,
}

/// Why no intermediate goal was computed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GoalError {
    #[error("non-finite value in {what}")]
    NonFinite { what: &'static str },
    #[error("{what} out of range: {value} (expected {expected})")]
    OutOfRange {
        what: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("obstacle {obstacle} is lifted over tau = {obstacle_tau}, the goal uses tau = {tau}")]
    HorizonMismatch {
        obstacle: usize,
        obstacle_tau: f64,
        tau: f64,
    },
    #[error("the robot at {position:?} is inside obstacle {obstacle} at t = 0")]
    RobotInsideObstacle { obstacle: usize, position: Vec3 },
    #[error("the reference {reference:?} is inside static obstacle {obstacle}")]
    ReferenceInsideObstacle { obstacle: usize, reference: Vec3 },
    /// The robot lies on the projection of the obstacle onto every avoidance plane the
    /// rule may use (both planes for a static obstacle, the plane of the action for a
    /// dynamic one), so no tangent vertex exists. The thesis's fallback applies: the
    /// original, not goal-directed, region.
    #[error("no avoidance plane past obstacle {obstacle} (the robot lies on its projections)")]
    NoAvoidancePlane { obstacle: usize },
    #[error(transparent)]
    Geom(#[from] GeomError),
}

/// The parameters of the translated goal (4-10).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalParams {
    /// Translation `f_int` (m) of the intermediate goal along `p_dir`, (4-10); the
    /// thesis's default is 1 (5-2-1). Must be finite and `>= 0`.
    pub f_int: f64,
    /// Rotation `alpha_R` (rad) of Appendix A, away from the obstacle. The thesis gives
    /// no value; the default is 10 degrees. Must be in `[0, pi/2)`: beyond that the
    /// rotated goal would lose its progress toward the reference.
    pub alpha_r: f64,
    /// How much larger (rad) the deviation of the previous iteration's avoidance side may
    /// be than the best before the agent switches sides (see [`GoalInput::previous_action`]).
    pub hysteresis: f64,
}

impl Default for GoalParams {
    fn default() -> Self {
        Self {
            f_int: 1.0,
            alpha_r: 10f64.to_radians(),
            hysteresis: 0.1,
        }
    }
}

impl GoalParams {
    pub fn validate(&self) -> Result<(), GoalError> {
        if !self.f_int.is_finite() {
            return Err(GoalError::NonFinite { what: "f_int" });
        }
        if self.f_int < 0.0 {
            return Err(GoalError::OutOfRange {
                what: "f_int",
                value: self.f_int,
                expected: ">= 0",
            });
        }
        if !(self.hysteresis.is_finite() && self.hysteresis >= 0.0) {
            return Err(GoalError::OutOfRange {
                what: "hysteresis",
                value: self.hysteresis,
                expected: ">= 0",
            });
        }
        if !self.alpha_r.is_finite() {
            return Err(GoalError::NonFinite { what: "alpha_r" });
        }
        if !(0.0..std::f64::consts::FRAC_PI_2).contains(&self.alpha_r) {
            return Err(GoalError::OutOfRange {
                what: "alpha_r",
                value: self.alpha_r,
                expected: "[0, pi/2)",
            });
        }
        Ok(())
    }
}

/// One agent's view for the intermediate goal.
#[derive(Debug, Clone, Copy)]
pub struct GoalInput<'a> {
    /// The robot position `p`.
    pub position: Vec3,
    /// The team's reference `p_r`.
    pub reference: Vec3,
    /// The consensus obstacle set, dilated by the robot shape, each lifted over `tau`.
    pub obstacles: &'a [LiftedObstacle],
    /// The team's preferred velocity `q_pref` (2-1), see [`preferred_velocity`].
    pub q_pref: Vec3,
    /// The horizon `tau` (s); every obstacle must be lifted over the same horizon.
    pub tau: f64,
    pub params: GoalParams,
    /// The agent's avoidance action in its previous iteration, kept against a static
    /// obstacle within `params.hysteresis`; `None` for no hysteresis.
    pub previous_action: Option<AvoidanceAction>,
}

impl GoalInput<'_> {
    /// Checks every value and the start configuration:
    /// [`GoalError::NonFinite`] / [`GoalError::OutOfRange`] for bad numbers,
    /// [`GoalError::HorizonMismatch`] for an obstacle lifted over another horizon,
    /// [`GoalError::RobotInsideObstacle`] if `p` is inside an obstacle at `t = 0`, and
    /// [`GoalError::ReferenceInsideObstacle`] if `p_r` is inside a static obstacle (a
    /// moving one may leave it). "Inside" means deeper than [`INSIDE_TOL`]; the lowest
    /// offending index is reported.
    pub fn validate(&self) -> Result<(), GoalError> {
        let finite = |v: &Vec3| v.iter().all(|x| x.is_finite());
        if !finite(&self.position) {
            return Err(GoalError::NonFinite { what: "position" });
        }
        if !finite(&self.reference) {
            return Err(GoalError::NonFinite { what: "reference" });
        }
        if !finite(&self.q_pref) {
            return Err(GoalError::NonFinite { what: "q_pref" });
        }
        if !self.tau.is_finite() {
            return Err(GoalError::NonFinite { what: "tau" });
        }
        if self.tau <= 0.0 {
            return Err(GoalError::OutOfRange {
                what: "tau",
                value: self.tau,
                expected: "> 0",
            });
        }
        self.params.validate()?;
        for (i, o) in self.obstacles.iter().enumerate() {
            if (o.tau() - self.tau).abs() > TAU_REL_TOL * self.tau {
                return Err(GoalError::HorizonMismatch {
                    obstacle: i,
                    obstacle_tau: o.tau(),
                    tau: self.tau,
                });
            }
            if o.base().hpolytope().max_violation(&self.position) < -INSIDE_TOL {
                return Err(GoalError::RobotInsideObstacle {
                    obstacle: i,
                    position: self.position,
                });
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            if o.is_static() && o.base().hpolytope().max_violation(&self.reference) < -INSIDE_TOL {
                return Err(GoalError::ReferenceInsideObstacle {
                    obstacle: i,
                    reference: self.reference,
                });
            }
        }
        Ok(())
    }
}

/// The intermediate goal of one agent and the data the region computation needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IntermediateGoal {
    pub action: AvoidanceAction,
    /// Index of the obstacle accounted for (the closest hit), `None` for `Direct`.
    pub obstacle: Option<usize>,
    pub kind: Option<ObstacleKind>,
    /// `d_col` of that obstacle (4-2-1).
    pub d_col: Option<f64>,
    /// `p_int`: the reference (direct), or the chosen projected vertex in world
    /// coordinates, on the surface of the obstacle's projection (4-4), (4-9).
    pub p_int: Vec3,
    /// `p~_int` of (4-10); the reference itself in the direct case.
    pub p_int_translated: Vec3,
    /// The time of the second seed point (4-12): `tau`, or `t_min` for a dynamic
    /// obstacle.
    pub seed_time: f64,
    /// `t_min` (4-8) for a dynamic obstacle.
    pub t_min: Option<f64>,
    /// The signed cost `Delta alpha` (rad, as an angle, see [`ProjectedVertex::cost`]) of
    /// the chosen projected vertex; `None` for `Direct`.
    pub deviation: Option<f64>,
}

impl IntermediateGoal {
    fn direct(p_goal: Vec3, tau: f64) -> Self {
        Self {
            action: AvoidanceAction::Direct,
            obstacle: None,
            kind: None,
            d_col: None,
            p_int: p_goal,
            p_int_translated: p_goal,
            seed_time: tau,
            t_min: None,
            deviation: None,
        }
    }

    /// The seed points (4-11), (4-12) for a robot at `position`; see [`seed_points`].
    pub fn seed_points(&self, position: &Vec3) -> [geom::Vec4; 2] {
        seed_points(position, self)
    }
}

/// The preferred velocity of a team (2-1):
/// `q_pref = q_max min(1, |p_r - p_k| / d_p) (p_r - p_k) / |p_r - p_k|`, with `p_k` the
/// centroid of the team's positions; zero at the reference.
pub fn preferred_velocity(
    p_team_centroid: &Vec3,
    p_r: &Vec3,
    q_max: f64,
    d_p: f64,
) -> Result<Vec3, GoalError> {
    if !p_team_centroid.iter().all(|v| v.is_finite()) {
        return Err(GoalError::NonFinite {
            what: "team centroid",
        });
    }
    if !p_r.iter().all(|v| v.is_finite()) {
        return Err(GoalError::NonFinite { what: "reference" });
    }
    for (what, value) in [("q_max", q_max), ("d_p", d_p)] {
        if !value.is_finite() {
            return Err(GoalError::NonFinite { what });
        }
        if value <= 0.0 {
            return Err(GoalError::OutOfRange {
                what,
                value,
                expected: "> 0",
            });
        }
    }
    let delta = p_r - p_team_centroid;
    let dist = delta.norm();
    if dist <= f64::EPSILON {
        return Ok(Vec3::zeros());
    }
    Ok(delta * (q_max * (dist / d_p).min(1.0) / dist))
}

/// The intermediate goal of thesis 4-2-1/4-2-2 with the translation of 4-2-3, (4-10).
///
/// At the reference (`|p_r - p| <= AT_REFERENCE_TOL`) the goal is `Direct` with
/// `p_int = p~_int = p`. A free direct path gives `Direct` with `p_int = p~_int = p_r`
/// (not translated; the caller clips it to its bounded region). Otherwise the closest
/// obstacle hit decides, by the static or the dynamic rule, and `p~_int` is `p_int`
/// rotated by `alpha_R` away from the obstacle and pushed out by `f_int`.
pub fn intermediate_goal(input: &GoalInput<'_>) -> Result<IntermediateGoal, GoalError> {
    input.validate()?;
    let (p, p_r, tau) = (input.position, input.reference, input.tau);
    let Some(frame) = BodyFrame::new(p, p_r - p).filter(|_| (p_r - p).norm() > AT_REFERENCE_TOL)
    else {
        return Ok(IntermediateGoal::direct(p, tau));
    };
    let Some(hit) = collision_check(&p, &p_r, input.obstacles)? else {
        return Ok(IntermediateGoal::direct(p_r, tau));
    };
    let obstacle = &input.obstacles[hit.obstacle];
    let no_plane = GoalError::NoAvoidancePlane {
        obstacle: hit.obstacle,
    };
    let (action, kind, p_int, deviation, t_min) = if obstacle.is_static() {
        let c = intermediate_goal_static(&frame, obstacle.base().vertices()).ok_or(no_plane)?;
        let (action, p_int, cost) =
            keep_previous_side(&frame, obstacle.base().vertices(), &c, input);
        (action, ObstacleKind::Static, p_int, cost, None)
    } else {
        let c = intermediate_goal_dynamic(&frame, obstacle, &input.q_pref, tau).ok_or(no_plane)?;
        (
            c.action,
            ObstacleKind::Dynamic,
            c.p_int,
            c.vertex.cost,
            Some(c.t_min),
        )
    };
    let p_int_translated = translated_intermediate_goal(
        &frame,
        action,
        &p_int,
        input.params.alpha_r,
        input.params.f_int,
    );
    Ok(IntermediateGoal {
        action,
        obstacle: Some(hit.obstacle),
        kind: Some(kind),
        d_col: Some(hit.d_col),
        p_int,
        p_int_translated,
        seed_time: t_min.unwrap_or(tau),
        t_min,
        deviation: Some(deviation),
    })
}

/// Hysteresis on the static rule: the agent's previous avoidance action is kept while its
/// tangent deviates from the best by at most `GoalParams::hysteresis`. Without it an
/// agent near an obstacle's centre line, where (4-3) nearly ties, flips sides from one
/// iteration to the next and stays in front of the obstacle (the deadlock the thesis
/// attributes to local avoidance, 4-2-2). Returns `(action, p_int, signed cost)`.
fn keep_previous_side(
    frame: &BodyFrame,
    vertices: &[Vec3],
    best: &StaticChoice,
    input: &GoalInput<'_>,
) -> (AvoidanceAction, Vec3, f64) {
    let chosen = (best.action, best.p_int, best.vertex.cost);
    let Some(previous) = input.previous_action else {
        return chosen;
    };
    if previous == best.action {
        return chosen;
    }
    let Some((plane, side)) = previous.plane_side() else {
        return chosen;
    };
    let Some(extremes) = plane_extremes(frame, vertices, &Vec3::zeros(), plane) else {
        return chosen;
    };
    let vertex = match side {
        Side::Positive => extremes.max,
        Side::Negative => extremes.min,
    };
    if vertex.cost.abs() <= best.vertex.cost.abs() + input.params.hysteresis {
        (previous, vertex.to_world(frame, plane), vertex.cost)
    } else {
        chosen
    }
}
