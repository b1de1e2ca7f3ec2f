//! The goal-directed obstacle-free convex region of one agent (thesis 4-2): from the
//! agent's view of the consensus obstacles to its region `P_i` in position-time, with
//! the relaxations of 4-2-3 — the dilation factor `alpha_d` first, then the contraction
//! `alpha_c` of the goal seed (4-13) — and plain IRIS as the "original approach".

use geom::{ConvexPolytope3, GeomError, HPolytope, LiftedObstacle, RobotShape, Vec3, Vec4, dilate};
use serde::Serialize;
use thiserror::Error;

use crate::goal::{
    AvoidanceAction, BodyFrame, GoalError, GoalInput, GoalParams, INSIDE_TOL, IntermediateGoal,
    ObstacleKind, intermediate_goal, seed_points,
};
use crate::inflation::{
    Inflated, InflationError, InflationSettings, InflationWorkspace, clear_seed_ellipsoid, inflate,
    seed_ellipsoid_points,
};
use crate::intersection::additional_halfspace;
use crate::separation::ObstacleVertices;

/// An obstacle as sensed: its convex shape now and its velocity (zero when static).
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    pub shape: ConvexPolytope3,
    pub velocity: Vec3,
}

/// The method parameters that shape a region (thesis 5-1 defaults in `Default`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RegionParams {
    /// Prediction horizon `tau` (s).
    pub tau: f64,
    /// Visibility radius `r_B` (m); with `q_max tau` it bounds the region (see
    /// [`RegionParams::reach`]).
    pub r_b: f64,
    /// Maximum speed `q_max` (m/s).
    pub q_max: f64,
    /// The robot's cylinder.
    pub robot: RobotShape,
    /// Extra dilation factor `alpha_d >= 1` (2-1-2).
    pub alpha_d: f64,
    /// Translation of the intermediate goal `f_int` (m), (4-10).
    pub f_int: f64,
    /// Rotation `alpha_R` of the intermediate goal away from the obstacle (rad), App. A.
    pub alpha_r: f64,
    /// Distance `d_p` from the reference below which the preferred speed drops (2-1).
    pub d_p: f64,
    /// Hysteresis (rad) on the avoidance side against a static obstacle, see
    /// [`crate::goal::GoalParams::hysteresis`].
    pub hysteresis: f64,
    /// Optional world bounds (e.g. floor and ceiling): the workspace the robot's whole
    /// body stays in, intersected with the region's box (see [`region_bounds`]).
    pub world_bounds: Option<(Vec3, Vec3)>,
    /// Values of `alpha_d` tried, in order, after the nominal one fails (4-2-3).
    pub alpha_d_relaxations: Vec<f64>,
    /// IRIS settings.
    pub inflation: InflationSettings,
    /// Bound the GDOFCR of a static obstacle's avoidance by the avoidance half-space
    /// (see [`avoidance_halfspace`]).
    pub avoidance_halfspace: bool,
}

impl RegionParams {
    /// The half-width of the box around the agent that bounds its regions: the larger of
    /// the view `r_B` and the reachable distance `q_max tau`. The thesis bounds the
    /// formation by reachability (4-4), not by sight: with a view shorter than the
    /// reachable space, `P^k` may overlap obstacles not yet seen (5-2-1, "Visibility
    /// range"), which the local planner avoids once they are. Bounded by the view
    /// instead, four views of 2 m left the team a common region in which its formation
    /// of 1.5 m could move 0.15 m per second.
    pub fn reach(&self) -> f64 {
        self.r_b.max(self.q_max * self.tau)
    }
}

impl Default for RegionParams {
    fn default() -> Self {
        Self {
            tau: 3.0,
            r_b: 6.0,
            q_max: 2.0,
            robot: RobotShape::default(),
            alpha_d: 1.2,
            f_int: 1.0,
            alpha_r: 10f64.to_radians(),
            d_p: 1.0,
            hysteresis: 0.1,
            world_bounds: None,
            alpha_d_relaxations: vec![1.1, 1.0],
            inflation: InflationSettings::default(),
            avoidance_halfspace: true,
        }
    }
}

/// One agent's view: where it is, where its team goes, what it sees.
#[derive(Debug, Clone, Copy)]
pub struct AgentView<'a> {
    pub position: Vec3,
    pub reference: Vec3,
    /// The team's preferred velocity (2-1), used against dynamic obstacles (4-6), (4-8),
    /// and to tell a team arriving at its reference (slower than `q_max`: within `d_p`).
    pub preferred_velocity: Vec3,
    pub obstacles: &'a [Obstacle],
    /// The agent's avoidance action in its previous iteration (hysteresis), if any.
    pub previous_action: Option<AvoidanceAction>,
}

/// Which relaxations a region needed (4-2-3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Relaxation {
    /// The dilation factor the region was computed with.
    pub alpha_d: f64,
    /// The contraction of the goal seed, (4-13); 1 means none.
    pub alpha_c: f64,
    /// Relaxation steps taken before the region was valid (0: none).
    pub steps: usize,
}

/// The GDOFCR `P_i` with what produced it.
#[derive(Debug, Clone)]
pub struct Gdofcr {
    pub region: Inflated,
    pub goal: IntermediateGoal,
    /// `p_E,1` and the (possibly contracted and clipped) `p_E,2`, (4-11), (4-12).
    pub seeds: [Vec4; 2],
    pub relaxation: Relaxation,
    /// The additional half-space (4-15) for the split check, `None` without direction.
    pub additional: Option<(Vec4, f64)>,
    /// Where the reference lies inside a static obstacle as dilated by the robot (a goal
    /// beside a wall, or in it): the nearest admissible point used instead, and the
    /// obstacle; the robot cannot arrive at the reference itself.
    pub admissible_reference: Option<AdmissibleReference>,
}

/// The reference moved out of a static obstacle's dilation (see
/// [`Gdofcr::admissible_reference`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AdmissibleReference {
    pub point: Vec3,
    /// The (last) obstacle the reference was moved out of.
    pub obstacle: usize,
}

/// How far beyond a dilated obstacle's face an inadmissible reference is placed (m).
const ADMISSIBLE_MARGIN: f64 = 1e-3;

/// `reference` moved out of every static obstacle of `lifted` (dilated) across the
/// nearest face of the one containing it, repeated while that lands in another; `None`
/// if it is inside none. A point boxed in after `obstacles + 1` moves is returned as
/// last moved: the goal computation then names the obstacle it is still inside.
fn admissible_reference(
    reference: &Vec3,
    lifted: &[LiftedObstacle],
) -> Option<AdmissibleReference> {
    let mut point = *reference;
    let mut moved = None;
    for _ in 0..=lifted.len() {
        let inside = lifted.iter().enumerate().find(|(_, o)| {
            o.is_static() && o.base().hpolytope().max_violation(&point) < -INSIDE_TOL
        });
        let Some((k, o)) = inside else { break };
        // The nearest face: the largest `a . x - b` (all negative inside).
        let Some((a, b)) = o
            .base()
            .hpolytope()
            .faces()
            .max_by(|x, y| (x.0.dot(&point) - x.1).total_cmp(&(y.0.dot(&point) - y.1)))
        else {
            break;
        };
        point += a * (b - a.dot(&point) + ADMISSIBLE_MARGIN);
        moved = Some(AdmissibleReference { point, obstacle: k });
    }
    moved
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum RegionError {
    #[error("invalid parameter {name}: {value}")]
    InvalidParameter { name: &'static str, value: f64 },
    #[error("non-finite {what}")]
    NonFinite { what: &'static str },
    #[error(
        "the robot at {position:?} collides with obstacle {obstacle} even without extra dilation"
    )]
    RobotInCollision { obstacle: usize, position: [f64; 3] },
    #[error("no valid region after every relaxation: {last}")]
    NoValidRegion { last: InflationError },
    #[error(transparent)]
    Goal(#[from] GoalError),
    #[error(transparent)]
    Geometry(#[from] GeomError),
    #[error(transparent)]
    Inflation(#[from] InflationError),
}

impl RegionParams {
    /// Checks every parameter, naming the one that is off.
    pub fn validate(&self) -> Result<(), RegionError> {
        let positive = [
            ("tau", self.tau),
            ("r_b", self.r_b),
            ("q_max", self.q_max),
            ("d_p", self.d_p),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(RegionError::InvalidParameter { name, value });
            }
        }
        if !(self.alpha_d.is_finite() && self.alpha_d >= 1.0) {
            return Err(RegionError::InvalidParameter {
                name: "alpha_d",
                value: self.alpha_d,
            });
        }
        if !(self.f_int.is_finite() && self.f_int >= 0.0) {
            return Err(RegionError::InvalidParameter {
                name: "f_int",
                value: self.f_int,
            });
        }
        if !(self.alpha_r.is_finite() && (0.0..std::f64::consts::FRAC_PI_2).contains(&self.alpha_r))
        {
            return Err(RegionError::InvalidParameter {
                name: "alpha_r",
                value: self.alpha_r,
            });
        }
        for &a in &self.alpha_d_relaxations {
            if !(a.is_finite() && a >= 1.0) {
                return Err(RegionError::InvalidParameter {
                    name: "alpha_d_relaxations",
                    value: a,
                });
            }
        }
        self.robot.validate()?;
        Ok(())
    }
}

/// How far beyond a robot's own coordinate the workspace face it stands past admits
/// positions at `t = 0` (m), see [`region_bounds`]: the seed `(p, 0)` then lies strictly
/// inside, as the clipping of the goal seed needs.
pub const WORKSPACE_RECOVERY_SLACK: f64 = 0.01;

/// The bounds of every region: the box of half-width [`RegionParams::reach`] around the
/// agent, the optional workspace, and `0 <= t <= tau` (thesis 4-2-3).
///
/// The workspace enters as an obstacle would (2-4): its outside is forbidden to the
/// robot's whole cylinder `A(p)`, so the robot's centre is bounded by the workspace
/// shrunk by the radius `r` in `x`, `y` and by the half-height `h` in `z`. A robot that
/// stands beyond such a face (tracking error, the local planner's avoidance, or a start
/// outside) could not contain its own seed `(p, 0)` there, and a region that does not
/// exist stops its whole team. The face is then tilted in position-time instead,
/// `e . x + ((b_0 - c) / tau) t <= b_0` with `b_0 = e . p + WORKSPACE_RECOVERY_SLACK`:
/// at `t = 0` it admits no more than the robot's current position (plus the slack), at
/// `t = tau`, where the formation's slots are (4-18), exactly the shrunk workspace.
pub fn region_bounds(position: &Vec3, params: &RegionParams) -> HPolytope<4> {
    let inner = inner_workspace(params);
    let mut bounds = HPolytope::with_capacity(8);
    for k in 0..3 {
        // The face `sign x_k <= bound`, upper side first.
        for sign in [1.0, -1.0] {
            let mut e = Vec4::zeros();
            e[k] = sign;
            let p = sign * position[k];
            let view = p + params.reach();
            let Some(c) = inner.map(|(lo, hi)| if sign > 0.0 { hi[k] } else { -lo[k] }) else {
                bounds.push_unit(e, view);
                continue;
            };
            let b0 = p + WORKSPACE_RECOVERY_SLACK;
            if b0 <= c || view <= c {
                bounds.push_unit(e, view.min(c));
                continue;
            }
            let mut a = e;
            a[3] = (b0 - c) / params.tau;
            let n = a.norm();
            bounds.push_unit(a / n, b0 / n);
            if view < b0 {
                bounds.push_unit(e, view);
            }
        }
    }
    bounds.push_unit(Vec4::new(0.0, 0.0, 0.0, 1.0), params.tau);
    bounds.push_unit(Vec4::new(0.0, 0.0, 0.0, -1.0), 0.0);
    bounds
}

/// The box of the robot centres whose cylinder lies inside the world bounds: the bounds
/// shrunk by `(r, r, h)` (2-4), if there are bounds.
pub fn inner_workspace(params: &RegionParams) -> Option<(Vec3, Vec3)> {
    params.world_bounds.map(|(wlo, whi)| {
        let r = params.robot;
        let m = Vec3::new(r.radius, r.radius, r.half_height);
        (wlo + m, whi - m)
    })
}

/// The avoidance half-space of a static obstacle: the side of the plane through the
/// robot and the intermediate goal `p_int` (within the avoidance plane of the action)
/// on which the avoidance passes, `{x : m . (x - p) >= 0}` for all `t` (Figure 4-5: the
/// points of the avoidance plane reachable on a direct path past the obstacle).
///
/// The thesis's regions carry the avoidance action implicitly, through the seed points.
/// IRIS in the whole bounding box, however, grows a single obstacle's region across the
/// obstacle's front, and the team's formation, pulled toward the reference, then parks
/// in front of the obstacle. Bounding the region by this half-space makes the action
/// explicit: the region only shrinks (it stays obstacle-free), `(p, 0)` lies on its
/// boundary and the translated goal, rotated away by `alpha_R`, strictly inside.
/// `None` for a direct path or a dynamic obstacle (whose tangent moves with time).
pub fn avoidance_halfspace(
    position: &Vec3,
    reference: &Vec3,
    goal: &IntermediateGoal,
) -> Option<(Vec4, f64)> {
    if goal.kind != Some(ObstacleKind::Static) {
        return None;
    }
    let frame = BodyFrame::new(*position, reference - position)?;
    let side = match goal.action {
        AvoidanceAction::Left => frame.y(),
        AvoidanceAction::Right => -frame.y(),
        AvoidanceAction::Above => frame.z(),
        AvoidanceAction::Below => -frame.z(),
        AvoidanceAction::Direct => return None,
    };
    let d = (goal.p_int - position).try_normalize(1e-9)?;
    let m = (side - d * side.dot(&d)).try_normalize(1e-9)?;
    Some((Vec4::new(-m.x, -m.y, -m.z, 0.0), -m.dot(position)))
}

/// Reusable state for computing regions: the workspaces of the inflation and the
/// obstacles as last dilated, so that a hot loop allocates nothing once warm.
#[derive(Debug, Default)]
pub struct RegionComputer {
    inflation: InflationWorkspace,
    lifted: Vec<LiftedObstacle>,
    vertices: ObstacleVertices,
    vertex_buf: Vec<Vec4>,
    /// The bounds of the inflation under way (region bounds plus avoidance half-space).
    bounds: HPolytope<4>,
    /// What `lifted` and `vertices` hold the dilation of, if they are complete: the
    /// GDOFCR's relaxations, the original region's seeds and the next iteration mostly
    /// dilate the same obstacles with the same factor again.
    prepared: Option<Prepared>,
}

/// The inputs of one [`RegionComputer::prepare_obstacles`], compared bit for bit.
#[derive(Debug, Default)]
struct Prepared {
    obstacles: Vec<Obstacle>,
    robot: RobotShape,
    alpha_d: f64,
    tau: f64,
}

impl Prepared {
    fn matches(&self, obstacles: &[Obstacle], params: &RegionParams, alpha_d: f64) -> bool {
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
        let same_all =
            |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same(*x, *y));
        let same_vecs = |a: &[Vec3], b: &[Vec3]| {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| same_all(x.as_slice(), y.as_slice()))
        };
        same(self.alpha_d, alpha_d)
            && same(self.tau, params.tau)
            && same(self.robot.radius, params.robot.radius)
            && same(self.robot.half_height, params.robot.half_height)
            && self.obstacles.len() == obstacles.len()
            && self.obstacles.iter().zip(obstacles).all(|(a, b)| {
                let (ha, hb) = (a.shape.hpolytope(), b.shape.hpolytope());
                same_all(a.velocity.as_slice(), b.velocity.as_slice())
                    && same_vecs(a.shape.vertices(), b.shape.vertices())
                    && same_all(ha.offsets(), hb.offsets())
                    && ha.normals().len() == hb.normals().len()
                    && ha
                        .normals()
                        .iter()
                        .zip(hb.normals())
                        .all(|(x, y)| same_all(x.as_slice(), y.as_slice()))
            })
    }
}

impl RegionComputer {
    pub fn new() -> Self {
        Self::default()
    }

    /// Dilates (2-4), (2-5) and lifts (2-6) the obstacles with factor `alpha_d`.
    fn prepare_obstacles(
        &mut self,
        obstacles: &[Obstacle],
        params: &RegionParams,
        alpha_d: f64,
    ) -> Result<(), RegionError> {
        // A pure function of its inputs: the same inputs, bit for bit, leave the same
        // result in place.
        if self
            .prepared
            .as_ref()
            .is_some_and(|p| p.matches(obstacles, params, alpha_d))
        {
            return Ok(());
        }
        let mut inputs = self.prepared.take().unwrap_or_default();
        self.lifted.clear();
        self.vertices.clear();
        for o in obstacles {
            let dilated = dilate(&o.shape, params.robot, alpha_d)?;
            let lifted = LiftedObstacle::new(dilated, o.velocity, params.tau)?;
            lifted.fill_vertices4(&mut self.vertex_buf);
            self.vertices.push(self.vertex_buf.iter().copied());
            self.lifted.push(lifted);
        }
        inputs.obstacles.clear();
        inputs.obstacles.extend_from_slice(obstacles);
        inputs.robot = params.robot;
        inputs.alpha_d = alpha_d;
        inputs.tau = params.tau;
        self.prepared = Some(inputs);
        Ok(())
    }

    /// The obstacles as dilated and lifted by the last call, for checks and reports.
    pub fn lifted_obstacles(&self) -> &[LiftedObstacle] {
        &self.lifted
    }

    /// The GDOFCR `P_i` of thesis 4-2: intermediate goal, seed points, inflation with
    /// the goal-direction stopping rule, and the relaxations `alpha_d` then `alpha_c`.
    pub fn gdofcr(
        &mut self,
        view: &AgentView<'_>,
        params: &RegionParams,
    ) -> Result<Gdofcr, RegionError> {
        params.validate()?;
        check_view(view)?;
        let bounds = region_bounds(&view.position, params);

        // 4-2-3: first the dilation factor is lowered with the goal seed as it is, then,
        // at the lowest dilation that gave a goal, the goal seed is contracted (4-13).
        let mut steps = 0;
        let mut last_error = None;
        let mut lowest_with_goal: Option<(f64, IntermediateGoal)> = None;
        let alphas: Vec<f64> = std::iter::once(params.alpha_d)
            .chain(
                params
                    .alpha_d_relaxations
                    .iter()
                    .copied()
                    .filter(|&a| a < params.alpha_d),
            )
            .collect();
        for &alpha_d in &alphas {
            self.prepare_obstacles(view.obstacles, params, alpha_d)?;
            let adjusted = admissible_reference(&view.reference, &self.lifted);
            let view = &AgentView {
                reference: adjusted.map_or(view.reference, |a| a.point),
                ..*view
            };
            let goal = match self.goal(view, params) {
                Ok(goal) => goal,
                // Too close for this dilation, or flush against it so that no avoidance
                // plane passes: a smaller dilation may resolve both.
                Err(
                    e
                    @ (GoalError::RobotInsideObstacle { .. } | GoalError::NoAvoidancePlane { .. }),
                ) => {
                    last_error = Some(RegionError::Goal(e));
                    steps += 1;
                    continue;
                }
                Err(e) => return Err(e.into()),
            };
            match self.inflate_toward(view, params, &goal, &bounds, 1.0) {
                Ok((region, seeds)) => {
                    let mut g = self.finish(view, params, region, goal, seeds, alpha_d, 1.0, steps);
                    g.admissible_reference = adjusted;
                    return Ok(g);
                }
                Err(e) => {
                    last_error = Some(RegionError::Inflation(e));
                    steps += 1;
                }
            }
            lowest_with_goal = Some((alpha_d, goal));
        }
        if let Some((alpha_d, goal)) = lowest_with_goal {
            if alphas.last() != Some(&alpha_d) {
                self.prepare_obstacles(view.obstacles, params, alpha_d)?;
            }
            let adjusted = admissible_reference(&view.reference, &self.lifted);
            let view = &AgentView {
                reference: adjusted.map_or(view.reference, |a| a.point),
                ..*view
            };
            // (4-13): alpha_c = 1 - k 0.1 for k = 1..9.
            for k in 1..10 {
                let alpha_c = 1.0 - k as f64 * 0.1;
                match self.inflate_toward(view, params, &goal, &bounds, alpha_c) {
                    Ok((region, seeds)) => {
                        let mut g =
                            self.finish(view, params, region, goal, seeds, alpha_d, alpha_c, steps);
                        g.admissible_reference = adjusted;
                        return Ok(g);
                    }
                    Err(e) => {
                        last_error = Some(RegionError::Inflation(e));
                        steps += 1;
                    }
                }
            }
        }
        match last_error {
            Some(RegionError::Goal(GoalError::RobotInsideObstacle { obstacle, .. })) => {
                let p = view.position;
                Err(RegionError::RobotInCollision {
                    obstacle,
                    position: [p.x, p.y, p.z],
                })
            }
            Some(RegionError::Inflation(last)) => Err(RegionError::NoValidRegion { last }),
            Some(other) => Err(other),
            None => Err(RegionError::NoValidRegion {
                last: InflationError::NoSeeds,
            }),
        }
    }

    /// The intermediate goal (4-2-1, 4-2-2) among the obstacles as last prepared.
    fn goal(
        &self,
        view: &AgentView<'_>,
        params: &RegionParams,
    ) -> Result<IntermediateGoal, GoalError> {
        intermediate_goal(&GoalInput {
            position: view.position,
            reference: view.reference,
            obstacles: &self.lifted,
            q_pref: view.preferred_velocity,
            tau: params.tau,
            params: GoalParams {
                f_int: params.f_int,
                alpha_r: params.alpha_r,
                hysteresis: params.hysteresis,
            },
            previous_action: view.previous_action,
        })
    }

    /// One inflation from the seed points of `goal`, the goal seed contracted by `alpha_c`.
    fn inflate_toward(
        &mut self,
        view: &AgentView<'_>,
        params: &RegionParams,
        goal: &IntermediateGoal,
        bounds: &HPolytope<4>,
        alpha_c: f64,
    ) -> Result<(Inflated, [Vec4; 2]), InflationError> {
        let [p1, p2_nominal] = seed_points(&view.position, goal);
        let p2_nominal = clip_seed_to_bounds(&p1, &p2_nominal, bounds);
        let p2 = p1 + (p2_nominal - p1) * alpha_c;
        let seeds = [p1, p2];
        let (initial, width) = clear_seed_ellipsoid(
            &p1,
            &p2,
            params.inflation.seed_width,
            &self.vertices,
            &mut self.inflation,
        )?;
        let defining = seed_ellipsoid_points(&p1, &p2, width);
        self.bounds.clear();
        self.bounds.extend_from(bounds);
        if params.avoidance_halfspace
            && let Some((a, b)) = avoidance_halfspace(&view.position, &view.reference, goal)
        {
            self.bounds.push_unit(a, b);
        }
        // The seed points must stay in the region; the ends of the short semi-axes only
        // where the bounds admit them: near the robot, a contracted seed (4-13) puts
        // them across the avoidance half-space, which passes through the robot.
        let mut required = [Vec4::zeros(); 8];
        let mut n = 0;
        for (k, q) in defining.iter().enumerate() {
            if k < 2 || self.bounds.contains(q, 0.0) {
                required[n] = *q;
                n += 1;
            }
        }
        let region = inflate(
            &initial,
            &required[..n],
            &self.vertices,
            &self.bounds,
            &params.inflation,
            &mut self.inflation,
        )?;
        Ok((region, seeds))
    }

    #[allow(clippy::too_many_arguments)] // the parts of one result, named at the call
    fn finish(
        &self,
        view: &AgentView<'_>,
        params: &RegionParams,
        region: Inflated,
        goal: IntermediateGoal,
        seeds: [Vec4; 2],
        alpha_d: f64,
        alpha_c: f64,
        steps: usize,
    ) -> Gdofcr {
        // (4-15) takes the side ahead along `p~_int - p`; on a direct goal `p~_int` is
        // the team's reference. Within `d_p` of it the team arrives (its preferred
        // speed drops, (2-1)) and its members surround the reference: "ahead" then
        // points inwards from every side, members on opposite sides keep opposite
        // half-spaces whose common part is the strip between them, and a team arriving
        // in open space splits. A direct goal in the arrival zone therefore has no side
        // ahead; nor has an avoiding agent whose `p~_int` lies within its own body.
        let arriving = view.preferred_velocity.norm() < params.q_max * (1.0 - 1e-9);
        let additional = match goal.action {
            AvoidanceAction::Direct if arriving => None,
            _ => additional_halfspace(&view.position, &goal.p_int_translated, params.robot.radius),
        };
        Gdofcr {
            region,
            goal,
            seeds,
            relaxation: Relaxation {
                alpha_d,
                alpha_c,
                steps,
            },
            additional,
            admissible_reference: None,
        }
    }

    /// Plain IRIS from the given seed points, without goal direction or relaxations:
    /// the regions of the thesis's "original approach" [2], its baseline and the fallback
    /// of 4-4. The seed ellipsoid spans the first and last seed; every seed must stay in.
    pub fn iris(
        &mut self,
        seeds: &[Vec4],
        obstacles: &[Obstacle],
        bounds: &HPolytope<4>,
        params: &RegionParams,
    ) -> Result<Inflated, RegionError> {
        params.validate()?;
        let (Some(first), Some(last)) = (seeds.first(), seeds.last()) else {
            return Err(InflationError::NoSeeds.into());
        };
        if !seeds.iter().all(|s| s.iter().all(|v| v.is_finite())) {
            return Err(RegionError::NonFinite { what: "seed point" });
        }
        self.prepare_obstacles(obstacles, params, params.alpha_d)?;
        let (initial, _) = clear_seed_ellipsoid(
            first,
            last,
            params.inflation.seed_width,
            &self.vertices,
            &mut self.inflation,
        )?;
        Ok(inflate(
            &initial,
            seeds,
            &self.vertices,
            bounds,
            &params.inflation,
            &mut self.inflation,
        )?)
    }

    /// The original approach's region for one agent, as in [2]: IRIS grown from the
    /// agent's share of the team's hull, the segment from its position `p` to the team's
    /// centroid `c`, now and after `tau` at the team's desired velocity `v` (the team's
    /// agreed direction of movement, [`AgentView::preferred_velocity`]): the seeds
    /// `(p, 0)`, `(c, 0)`, `(c + tau v, tau)`, `(p + tau v, tau)`. Where that motion is
    /// blocked it is drawn back ([`ORIGINAL_SEED_FRACTIONS`]), down to the team staying
    /// where it is; a robot beyond a face of the workspace (see [`region_bounds`]) aims at
    /// the nearest admissible position.
    ///
    /// [2] grows one region from the convex hull of the team's positions and its
    /// translation along the direction; here every agent grows its own from its part of
    /// that hull, and the team intersects them (4-4) as for the goal-directed regions.
    /// Every member's region holds the centroid's motion, so the intersection is not empty
    /// where the motion is free.
    pub fn original(
        &mut self,
        view: &AgentView<'_>,
        centroid: &Vec3,
        params: &RegionParams,
    ) -> Result<Inflated, RegionError> {
        check_view(view)?;
        if !centroid.iter().all(|v| v.is_finite()) {
            return Err(RegionError::NonFinite { what: "centroid" });
        }
        let p = view.position;
        let bounds = region_bounds(&p, params);
        let mut last_error = None;
        let lift = |x: &Vec3, t: f64| Vec4::new(x.x, x.y, x.z, t);
        let admissible = |mut q: Vec3| {
            if let Some((lo, hi)) = inner_workspace(params) {
                for k in 0..3 {
                    q[k] = q[k].max(lo[k]).min(hi[k]);
                }
            }
            q
        };
        let start = lift(&p, 0.0);
        let centre = lift(centroid, 0.0);
        for fraction in ORIGINAL_SEED_FRACTIONS {
            let motion = view.preferred_velocity * (params.tau * fraction);
            let own = lift(&admissible(p + motion), params.tau);
            let team = lift(&admissible(centroid + motion), params.tau);
            let seeds = [
                start,
                centre,
                clip_seed_to_bounds(&centre, &team, &bounds),
                clip_seed_to_bounds(&start, &own, &bounds),
            ];
            match self.iris(&seeds, view.obstacles, &bounds, params) {
                Ok(region) => return Ok(region),
                Err(e) => last_error = Some(e),
            }
        }
        Err(last_error.unwrap_or(RegionError::NonFinite { what: "seed point" }))
    }
}

/// Fractions of the desired motion over `tau` tried, in order, as the second seed of the
/// original approach's region; 0 is hovering in place, the last resort.
pub const ORIGINAL_SEED_FRACTIONS: [f64; 5] = [1.0, 0.75, 0.5, 0.25, 0.0];

fn check_view(view: &AgentView<'_>) -> Result<(), RegionError> {
    let finite = |v: &Vec3| v.iter().all(|x| x.is_finite());
    if !finite(&view.position) {
        return Err(RegionError::NonFinite { what: "position" });
    }
    if !finite(&view.reference) {
        return Err(RegionError::NonFinite { what: "reference" });
    }
    if !finite(&view.preferred_velocity) {
        return Err(RegionError::NonFinite {
            what: "preferred velocity",
        });
    }
    Ok(())
}

/// Pulls `p2` back along the segment from `p1` until it lies inside `bounds` (with a
/// small margin): a far reference would otherwise put the goal seed outside the region's
/// box and no region could contain it. `p1` is inside by construction of the bounds.
fn clip_seed_to_bounds(p1: &Vec4, p2: &Vec4, bounds: &HPolytope<4>) -> Vec4 {
    const MARGIN: f64 = 1e-3;
    let dir = p2 - p1;
    let mut s_max: f64 = 1.0;
    for (a, b) in bounds.faces() {
        let rate = a.dot(&dir);
        if rate > 0.0 {
            s_max = s_max.min(((b - MARGIN - a.dot(p1)) / rate).max(0.0));
        }
    }
    p1 + dir * s_max
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::goal::AvoidanceAction;

    fn cuboid(lo: [f64; 3], hi: [f64; 3]) -> Obstacle {
        Obstacle {
            shape: ConvexPolytope3::from_box(Vec3::from(lo), Vec3::from(hi)).expect("box"),
            velocity: Vec3::zeros(),
        }
    }

    fn view<'a>(p: [f64; 3], r: [f64; 3], obstacles: &'a [Obstacle]) -> AgentView<'a> {
        let (p, r) = (Vec3::from(p), Vec3::from(r));
        AgentView {
            position: p,
            reference: r,
            preferred_velocity: (r - p).normalize() * 2.0,
            obstacles,
            previous_action: None,
        }
    }

    fn assert_seeds_inside(g: &Gdofcr) {
        for s in &g.seeds {
            assert!(g.region.polytope.contains(s, 1e-7), "seed {s:?} outside");
        }
    }

    #[test]
    fn a_reused_computer_gives_what_a_fresh_one_gives_as_the_obstacles_change() {
        let params = RegionParams::default();
        let near = [cuboid([5.0, 6.0, 3.0], [7.0, 9.0, 9.0])];
        // The same box moved by a hair, one moving, and a robot of another size: each
        // must be dilated anew, not taken from the last call.
        let nudged = [cuboid([5.0, 6.0, 3.0], [7.0, 9.0 + 1e-12, 9.0])];
        let moving = [Obstacle {
            velocity: Vec3::new(0.0, -0.5, 0.0),
            ..near[0].clone()
        }];
        let bigger = RegionParams {
            robot: RobotShape::new(0.3, 0.1).expect("robot"),
            ..params.clone()
        };
        let cases: [(&[Obstacle], &RegionParams); 5] = [
            (&near, &params),
            (&nudged, &params),
            (&moving, &params),
            (&near, &bigger),
            (&near, &params),
        ];
        let mut reused = RegionComputer::new();
        for (obstacles, params) in cases {
            let v = view([2.0, 8.0, 6.0], [14.0, 8.0, 6.0], obstacles);
            let fresh = RegionComputer::new().gdofcr(&v, params).unwrap();
            let again = reused.gdofcr(&v, params).unwrap();
            assert_eq!(again.region.polytope, fresh.region.polytope);
            assert_eq!(again.relaxation, fresh.relaxation);
            let fresh = RegionComputer::new()
                .original(&v, &Vec3::new(2.0, 8.5, 6.0), params)
                .unwrap();
            let again = reused
                .original(&v, &Vec3::new(2.0, 8.5, 6.0), params)
                .unwrap();
            assert_eq!(again.polytope, fresh.polytope);
        }
    }

    #[test]
    fn free_path_heads_for_the_reference_within_the_view_box() {
        let params = RegionParams::default();
        let g = RegionComputer::new()
            .gdofcr(&view([2.0, 8.0, 6.0], [14.0, 8.0, 6.0], &[]), &params)
            .unwrap();
        assert_eq!(g.goal.action, AvoidanceAction::Direct);
        assert_eq!(
            g.relaxation,
            Relaxation {
                alpha_d: 1.2,
                alpha_c: 1.0,
                steps: 0
            }
        );
        assert_seeds_inside(&g);
        // The far reference is pulled back into the region's box, along the path.
        let p2 = g.seeds[1];
        assert!(
            (p2.x - (2.0 + params.reach())).abs() < 0.01 && (p2.y - 8.0).abs() < 1e-9,
            "{p2:?}"
        );
        assert!(p2.w > 0.0 && p2.w <= params.tau);
        // Without obstacles the region is the whole box over the horizon.
        let far = Vec4::new(2.0 - 5.9, 8.0 + 5.9, 6.0 - 5.9, 2.9);
        assert!(g.region.polytope.contains(&far, 1e-9));
    }

    #[test]
    fn robot_close_to_an_obstacle_relaxes_the_dilation_first() {
        // 0.29 m from a wall: inside its dilation by alpha_d = 1.2 (the octagon's
        // apothem is 0.3 m), outside by 1.1 (0.275 m).
        let params = RegionParams::default();
        let wall = [cuboid([1.0, 8.29, 4.0], [3.0, 10.0, 8.0])];
        let g = RegionComputer::new()
            .gdofcr(&view([2.0, 8.0, 6.0], [14.0, 8.0, 6.0], &wall), &params)
            .unwrap();
        assert_eq!(g.relaxation.alpha_d, 1.1);
        assert_eq!(g.relaxation.alpha_c, 1.0);
        assert_eq!(g.relaxation.steps, 1);
        assert_seeds_inside(&g);
    }

    #[test]
    fn blocked_goal_seed_contracts_toward_the_robot() {
        // The box ahead sends the goal to the right, where a second box sits across
        // the seed segment: only a contracted seed (4-13) admits a region.
        let params = RegionParams::default();
        let obstacles = [
            cuboid([4.0, 7.5, 4.0], [5.0, 9.0, 8.0]),
            cuboid([3.0, 5.8, 4.0], [4.5, 6.8, 8.0]),
        ];
        let g = RegionComputer::new()
            .gdofcr(
                &view([2.0, 8.0, 6.0], [14.0, 8.0, 6.0], &obstacles),
                &params,
            )
            .unwrap();
        assert_eq!(g.goal.action, AvoidanceAction::Right);
        assert!(g.relaxation.alpha_c < 1.0, "{:?}", g.relaxation);
        assert_eq!(
            g.relaxation.alpha_d, 1.0,
            "alpha_d is relaxed before alpha_c"
        );
        assert_seeds_inside(&g);
    }

    #[test]
    fn non_finite_view_and_bad_parameters_are_typed_errors() {
        let params = RegionParams::default();
        let mut c = RegionComputer::new();
        let err = c
            .gdofcr(&view([f64::NAN, 8.0, 6.0], [14.0, 8.0, 6.0], &[]), &params)
            .unwrap_err();
        assert_eq!(err, RegionError::NonFinite { what: "position" });
        let bad = RegionParams {
            tau: 0.0,
            ..RegionParams::default()
        };
        let err = c
            .gdofcr(&view([2.0, 8.0, 6.0], [14.0, 8.0, 6.0], &[]), &bad)
            .unwrap_err();
        assert_eq!(
            err,
            RegionError::InvalidParameter {
                name: "tau",
                value: 0.0
            }
        );
        let inside = [cuboid([1.0, 7.0, 5.0], [3.0, 9.0, 7.0])];
        let err = c
            .gdofcr(&view([2.0, 8.0, 6.0], [14.0, 8.0, 6.0], &inside), &params)
            .unwrap_err();
        assert!(
            matches!(err, RegionError::RobotInCollision { obstacle: 0, .. }),
            "{err:?}"
        );
    }

    /// The sixteen-static workspace: floor at 0, ceiling at 10, walls at 0 and 16.
    fn in_workspace(params: &RegionParams) -> RegionParams {
        RegionParams {
            world_bounds: Some((Vec3::new(0.0, 0.0, 0.0), Vec3::new(16.0, 16.0, 10.0))),
            ..params.clone()
        }
    }

    /// Whether the robot's cylinder around `x` lies inside the workspace of
    /// [`in_workspace`] (to `tol`): `r <= x, y <= 16 - r` and `h <= z <= 10 - h`.
    fn body_inside(x: &Vec4, params: &RegionParams, tol: f64) -> bool {
        let (r, h) = (params.robot.radius, params.robot.half_height);
        (r - tol..=16.0 - r + tol).contains(&x.x)
            && (r - tol..=16.0 - r + tol).contains(&x.y)
            && (h - tol..=10.0 - h + tol).contains(&x.z)
    }

    /// Every point of a grid around `p` (0.05 m apart across the faces of the workspace,
    /// at five times over the horizon) that `region` contains.
    fn sampled_points(region: &HPolytope<4>, p: &Vec3, tau: f64) -> Vec<Vec4> {
        let mut out = Vec::new();
        for it in 0..=4 {
            let t = tau * it as f64 / 4.0;
            for i in -40..=40 {
                for j in -10..=10 {
                    for k in -40..=40 {
                        let x = Vec4::new(
                            p.x + 0.05 * i as f64,
                            p.y + 0.3 * j as f64,
                            p.z + 0.05 * k as f64,
                            t,
                        );
                        if region.contains(&x, 0.0) {
                            out.push(x);
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn regions_keep_the_robots_body_inside_the_workspace() {
        // Near the floor and near a wall: (2-4) with the workspace's outside as the
        // obstacle bounds the centre by r across and h up and down.
        let params = in_workspace(&RegionParams::default());
        let mut c = RegionComputer::new();
        for p in [[2.0, 8.0, 0.5], [0.6, 8.0, 6.0], [15.5, 8.0, 9.7]] {
            let v = view(p, [14.0, 8.0, p[2]], &[]);
            let g = c.gdofcr(&v, &params).unwrap();
            assert_seeds_inside(&g);
            let o = c.original(&v, &v.position, &params).unwrap();
            for region in [&g.region.polytope, &o.polytope] {
                let inside = sampled_points(region, &v.position, params.tau);
                assert!(inside.len() > 1000, "{p:?}: {} points", inside.len());
                for x in &inside {
                    assert!(body_inside(x, &params, 1e-9), "{p:?}: {x:?} in the region");
                }
            }
        }
    }

    #[test]
    fn a_robot_past_a_workspace_face_gets_a_region_that_leads_back_inside() {
        // Outside the workspace (the back row of a 4x4 square centred 2 m from the wall),
        // inside it but with the body across the wall, and below the floor's margin.
        let params = in_workspace(&RegionParams::default());
        let mut c = RegionComputer::new();
        for (p, out) in [
            ([-0.25, 5.75, 6.0], Vec4::new(-1.0, 0.0, 0.0, 0.0)),
            ([15.9, 8.0, 6.0], Vec4::new(1.0, 0.0, 0.0, 0.0)),
            ([2.0, 8.0, 0.05], Vec4::new(0.0, 0.0, -1.0, 0.0)),
        ] {
            let v = view(p, [14.0, 8.0, 6.0], &[]);
            let g = c
                .gdofcr(&v, &params)
                .unwrap_or_else(|e| panic!("{p:?}: {e}"));
            assert_seeds_inside(&g);
            let o = c
                .original(&v, &v.position, &params)
                .unwrap_or_else(|e| panic!("{p:?}: {e}"));
            let here = Vec4::new(p[0], p[1], p[2], 0.0);
            for region in [&g.region.polytope, &o.polytope] {
                assert!(region.contains(&here, 1e-9), "{p:?}: (p, 0) outside");
                // No further out than the robot already is (plus the slack) at t = 0 ...
                let beyond = here + out * (2.0 * WORKSPACE_RECOVERY_SLACK);
                assert!(!region.contains(&beyond, 0.0), "{p:?}: {beyond:?} admitted");
                // ... and at tau, where the slots are, only where the body is inside.
                let inside = sampled_points(region, &v.position, params.tau);
                let at_tau: Vec<_> = inside.iter().filter(|x| x.w == params.tau).collect();
                assert!(!at_tau.is_empty(), "{p:?}: nothing at tau");
                for x in at_tau {
                    assert!(body_inside(x, &params, 1e-9), "{p:?}: {x:?} at tau");
                }
            }
        }
    }

    /// The box that bounds a region reaches as far as the drone can fly within the
    /// horizon, also where its view is shorter (thesis 5-2-1, "Visibility range"), and as
    /// far as it sees where the view is longer.
    #[test]
    fn regions_are_bounded_by_the_reachable_space_or_the_view_whichever_is_larger() {
        let p = Vec3::new(10.0, 10.0, 5.0);
        for (r_b, half_width) in [(2.0, 6.0), (6.0, 6.0), (10.0, 10.0)] {
            let params = RegionParams {
                r_b,
                ..RegionParams::default()
            };
            assert_eq!(params.q_max * params.tau, 6.0);
            assert_eq!(params.reach(), half_width);
            let bounds = region_bounds(&p, &params);
            for axis in 0..3 {
                for sign in [1.0, -1.0] {
                    let mut inside = Vec4::new(p.x, p.y, p.z, 1.0);
                    inside[axis] += sign * (half_width - 0.01);
                    let mut outside = inside;
                    outside[axis] += sign * 0.02;
                    assert!(bounds.contains(&inside, 1e-12), "r_B {r_b}: {inside:?}");
                    assert!(!bounds.contains(&outside, 1e-12), "r_B {r_b}: {outside:?}");
                }
            }
        }
    }
}
