//! Projection of an obstacle onto the avoidance planes of `S_b` and the vertex costs,
//! thesis (4-1)-(4-3). Shared by the static rule and, for one plane, the dynamic rule.

use std::f64::consts::PI;

use geom::Vec3;
use serde::{Deserialize, Serialize};

use super::AvoidanceAction;
use super::frame::BodyFrame;

/// Two vertex costs (angles, rad) closer than this are equal for the tie rules.
pub const ANGLE_TIE_TOL: f64 = 1e-9;
/// Relative tolerance on `v_x` for the secondary tie rule (times `max(1, |v_x|)`).
const VX_TIE_REL_TOL: f64 = 1e-9;
/// A projected vertex or projected centroid closer than this (m) to the robot means
/// the robot lies on the projected obstacle.
const ORIGIN_TOL: f64 = 1e-12;

/// One of the two avoidance planes through the robot position `p`.
///
/// The thesis names the second plane "local y - z", but its cost (4-1) is the deviation
/// from the direct path along `x_b`, and an avoidance over or under the obstacle moves
/// in the vertical plane through that path. The second plane is therefore read as the
/// vertical plane `x_b - z_b`; both planes contain the direct path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AvoidancePlane {
    /// Plane 1, `x_b - y_b` (pass left or right).
    Horizontal,
    /// Plane 2, `x_b - z_b` (pass above or below).
    Vertical,
}

impl AvoidancePlane {
    /// The body axis (`y_b` or `z_b`) that spans the plane together with `x_b`.
    fn lateral_axis(self, frame: &BodyFrame) -> Vec3 {
        match self {
            Self::Horizontal => frame.y(),
            Self::Vertical => frame.z(),
        }
    }

    /// In-plane coordinates `(v_x, v_lat)` of a body-frame point.
    fn coordinates(self, body: &Vec3) -> (f64, f64) {
        match self {
            Self::Horizontal => (body.x, body.y),
            Self::Vertical => (body.x, body.z),
        }
    }
}

/// A projected vertex `V_k^pj`: its in-plane coordinates and its cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectedVertex {
    /// Index of the vertex in the obstacle's vertex list.
    pub index: usize,
    /// `v_kx^pj`, along `x_b`.
    pub vx: f64,
    /// `v_ky^p1` (plane 1) or `v_kz^p2` (plane 2).
    pub v_lat: f64,
    /// The cost `Delta alpha^pj(k) = atan2(v_lat, v_x)` (rad).
    ///
    /// The thesis (4-1) uses the ratio `v_lat / v_x`; for `v_x > 0` `atan` of that ratio
    /// is the same number through a strictly increasing map, so extremes, the order of
    /// `|cost|` and therefore every choice are unchanged. The angle also stays defined
    /// for vertices at or behind the robot (`v_x <= 0`), which a large obstacle close by
    /// has, where the ratio is infinite or changes sign.
    pub cost: f64,
}

impl ProjectedVertex {
    /// The projected vertex back in world coordinates: a point of the avoidance plane
    /// through `p`.
    pub fn to_world(&self, frame: &BodyFrame, plane: AvoidancePlane) -> Vec3 {
        frame.origin() + frame.x() * self.vx + plane.lateral_axis(frame) * self.v_lat
    }
}

/// The extremes (4-2) of the projected obstacle in one plane: the tangent vertices seen
/// from the robot on the positive side (`max`, left in plane 1, above in plane 2) and on
/// the negative side (`min`, right / below).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneExtremes {
    pub max: ProjectedVertex,
    pub min: ProjectedVertex,
}

/// Projects the vertices `vertices + offset` (world) onto `plane` of `frame` and returns
/// the extremes of the cost (4-2), or `None` if the plane is blocked.
///
/// The extremes are taken over the angle of each projected vertex measured from the
/// direction of the mean projected vertex (a point inside the projected polygon), so
/// that they are the two tangent vertices from the robot even when the polygon lies
/// behind the robot or straddles `-x_b`, where `atan2` wraps. When the polygon straddles
/// `+x_b`, which a static obstacle cut by the direct path always does, these are exactly
/// the maximum and minimum of (4-1).
///
/// Blocked: the robot (the origin of the plane) lies in or on the projected polygon,
/// i.e. the obstacle is above or below the robot (plane 1) or beside it (plane 2). No
/// tangent exists and no point of this plane can be reached on a straight line past the
/// obstacle on either side. Detected as: a projected vertex or the mean at the origin,
/// or an angular span of at least `pi` (minus [`ANGLE_TIE_TOL`]).
///
/// Ties within an extreme (vertices on one ray from the robot, e.g. the near and far
/// corner of a box edge-on, or corners above each other): the larger `v_x` (thesis,
/// for goal progress), then the lower vertex index.
pub fn plane_extremes(
    frame: &BodyFrame,
    vertices: &[Vec3],
    offset: &Vec3,
    plane: AvoidancePlane,
) -> Option<PlaneExtremes> {
    if vertices.is_empty() {
        return None;
    }
    let project = |k: usize| -> ProjectedVertex {
        let (vx, v_lat) = plane.coordinates(&frame.to_body(&(vertices[k] + offset)));
        ProjectedVertex {
            index: k,
            vx,
            v_lat,
            cost: v_lat.atan2(vx),
        }
    };
    let (mut cx, mut cy) = (0.0, 0.0);
    for k in 0..vertices.len() {
        let v = project(k);
        if v.vx.hypot(v.v_lat) <= ORIGIN_TOL {
            return None;
        }
        cx += v.vx;
        cy += v.v_lat;
    }
    let n = vertices.len() as f64;
    let (cx, cy) = (cx / n, cy / n);
    let c_norm = cx.hypot(cy);
    if c_norm <= ORIGIN_TOL {
        return None;
    }
    let (cx, cy) = (cx / c_norm, cy / c_norm);
    // Angle of a projected vertex counter-clockwise from the mean direction, in (-pi, pi].
    let relative = |v: &ProjectedVertex| (cx * v.v_lat - cy * v.vx).atan2(cx * v.vx + cy * v.v_lat);

    let (mut hi, mut lo) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..vertices.len() {
        let a = relative(&project(k));
        hi = hi.max(a);
        lo = lo.min(a);
    }
    if hi - lo >= PI - ANGLE_TIE_TOL {
        return None;
    }
    let pick = |extreme: f64| -> ProjectedVertex {
        let mut best: Option<ProjectedVertex> = None;
        for k in 0..vertices.len() {
            let v = project(k);
            if (relative(&v) - extreme).abs() > ANGLE_TIE_TOL {
                continue;
            }
            // Strictly larger v_x replaces; equal v_x keeps the lower index.
            if best.is_none_or(|b| v.vx > b.vx + VX_TIE_REL_TOL * b.vx.abs().max(1.0)) {
                best = Some(v);
            }
        }
        // The vertex that attained `extreme` is within the tolerance of itself.
        best.unwrap_or_else(|| project(0))
    };
    Some(PlaneExtremes {
        max: pick(hi),
        min: pick(lo),
    })
}

/// Which extreme of a plane to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// `Delta_max`: left (plane 1) or above (plane 2).
    Positive,
    /// `Delta_min`: right (plane 1) or below (plane 2).
    Negative,
}

/// The projected intermediate goal of one plane, (4-3): of the two extremes the one with
/// the smaller `|cost|`. Tie within [`ANGLE_TIE_TOL`]: the larger `v_x` (thesis), then
/// the positive side (left / above), a fixed rule so that an exactly symmetric obstacle
/// gives the same answer on every robot.
pub fn projected_intermediate_goal(extremes: &PlaneExtremes) -> (Side, ProjectedVertex) {
    let (max, min) = (extremes.max, extremes.min);
    let (cmax, cmin) = (max.cost.abs(), min.cost.abs());
    if cmin < cmax - ANGLE_TIE_TOL {
        return (Side::Negative, min);
    }
    if cmax < cmin - ANGLE_TIE_TOL {
        return (Side::Positive, max);
    }
    if min.vx > max.vx + VX_TIE_REL_TOL * max.vx.abs().max(1.0) {
        (Side::Negative, min)
    } else {
        (Side::Positive, max)
    }
}

/// The outcome of the static rule (4-1)-(4-4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticChoice {
    pub action: AvoidanceAction,
    pub plane: AvoidancePlane,
    /// The optimal projected intermediate goal `V_*^p`.
    pub vertex: ProjectedVertex,
    /// `V_*^p` in world coordinates: `p_int`, a point of the chosen avoidance plane.
    pub p_int: Vec3,
    /// `|Delta alpha|` of the best vertex of each plane, `None` where the plane is
    /// blocked (the robot lies on the obstacle's projection).
    pub plane_costs: [Option<f64>; 2],
}

/// The intermediate goal for a static obstacle, thesis (4-1)-(4-4): project the dilated
/// obstacle's vertices onto both avoidance planes of `S_b`, take the extremes (4-2) and
/// the better one per plane (4-3), then the plane whose candidate deviates less (4-4).
/// A tie between the planes (within [`ANGLE_TIE_TOL`]) goes to plane 1, the horizontal
/// avoidance, which keeps the team at its flight level. `p_int` is the chosen
/// projected vertex in world coordinates.
///
/// `None` if both planes are blocked (the obstacle overhangs the robot and also reaches
/// beside it): no tangent of either plane exists, and the caller falls back (the thesis
/// falls back on the original, not goal-directed, regions).
pub fn intermediate_goal_static(frame: &BodyFrame, vertices: &[Vec3]) -> Option<StaticChoice> {
    let zero = Vec3::zeros();
    let candidate = |plane: AvoidancePlane| {
        plane_extremes(frame, vertices, &zero, plane)
            .map(|e| (plane, projected_intermediate_goal(&e)))
    };
    let c1 = candidate(AvoidancePlane::Horizontal);
    let c2 = candidate(AvoidancePlane::Vertical);
    let plane_costs = [c1.map(|c| c.1.1.cost.abs()), c2.map(|c| c.1.1.cost.abs())];
    let (plane, (side, vertex)) = match (c1, c2) {
        (Some(a), Some(b)) => {
            if b.1.1.cost.abs() < a.1.1.cost.abs() - ANGLE_TIE_TOL {
                b
            } else {
                a
            }
        }
        (Some(a), None) => a,
        (None, Some(b)) => b,
        (None, None) => return None,
    };
    Some(StaticChoice {
        action: AvoidanceAction::from_plane_side(plane, side),
        plane,
        vertex,
        p_int: vertex.to_world(frame, plane),
        plane_costs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> BodyFrame {
        BodyFrame::new(Vec3::zeros(), Vec3::x()).unwrap()
    }

    fn box_vertices(lo: Vec3, hi: Vec3) -> Vec<Vec3> {
        (0..8)
            .map(|k| {
                Vec3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                )
            })
            .collect()
    }

    #[test]
    fn box_ahead_has_near_corners_as_tangents_and_far_x_wins_on_the_ray() {
        let v = box_vertices(Vec3::new(2.0, -1.0, -1.0), Vec3::new(3.0, 2.0, 1.0));
        let e = plane_extremes(&frame(), &v, &Vec3::zeros(), AvoidancePlane::Horizontal).unwrap();
        // Left tangent: (2, 2) at atan2(2, 2); right tangent: (2, -1) at atan2(-1, 2).
        assert!((e.max.cost - 2f64.atan2(2.0)).abs() < 1e-15);
        assert!((e.min.cost - (-1f64).atan2(2.0)).abs() < 1e-15);
        assert_eq!((e.max.vx, e.max.v_lat), (2.0, 2.0));
        // (2,-1,-1) and (2,-1,1) project onto the same point; the lower index wins.
        assert_eq!(e.min.index, 0);
        let (side, goal) = projected_intermediate_goal(&e);
        assert_eq!(side, Side::Negative);
        assert_eq!((goal.vx, goal.v_lat), (2.0, -1.0));
    }

    #[test]
    fn collinear_vertices_prefer_the_larger_vx() {
        // A wedge whose left edge lies on the ray y = x from the robot.
        let v = vec![
            Vec3::new(2.0, 2.0, -1.0),
            Vec3::new(4.0, 4.0, -1.0),
            Vec3::new(4.0, -1.0, -1.0),
            Vec3::new(2.0, 2.0, 1.0),
            Vec3::new(4.0, 4.0, 1.0),
            Vec3::new(4.0, -1.0, 1.0),
        ];
        let e = plane_extremes(&frame(), &v, &Vec3::zeros(), AvoidancePlane::Horizontal).unwrap();
        assert_eq!((e.max.vx, e.max.v_lat), (4.0, 4.0));
        assert_eq!(e.max.index, 1);
    }

    #[test]
    fn obstacle_over_the_robot_blocks_plane_1_but_not_plane_2() {
        // An overhang above the robot reaching down to the path ahead.
        let v = box_vertices(Vec3::new(-1.0, -1.0, 0.5), Vec3::new(3.0, 1.0, 2.0));
        assert!(plane_extremes(&frame(), &v, &Vec3::zeros(), AvoidancePlane::Horizontal).is_none());
        let e = plane_extremes(&frame(), &v, &Vec3::zeros(), AvoidancePlane::Vertical).unwrap();
        // Seen in x-z the box is above-ahead and above-behind: tangents exist.
        assert!(e.max.cost > e.min.cost);
    }

    #[test]
    fn translation_offset_moves_the_projection() {
        let v = box_vertices(Vec3::new(2.0, -1.0, -1.0), Vec3::new(3.0, 1.0, 1.0));
        let e = plane_extremes(
            &frame(),
            &v,
            &Vec3::new(0.0, 3.0, 0.0),
            AvoidancePlane::Horizontal,
        )
        .unwrap();
        assert!((e.min.cost - 2f64.atan2(3.0)).abs() < 1e-15);
        assert!((e.max.cost - 4f64.atan2(2.0)).abs() < 1e-15);
    }
}
