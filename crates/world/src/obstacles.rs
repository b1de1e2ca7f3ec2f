//! The world: convex obstacles that stand still or move by translation (constant
//! velocity or waypoints), and what a drone senses of them within `r_B` (thesis 2-1-1).

use geom::{ConvexPolytope3, MinNormWorkspace, SensedObstacle, Vec3};
use serde::{Deserialize, Serialize};

use crate::WorldError;

/// A convex obstacle: an axis-aligned box (`min`, `max`) or the hull of `vertices`, and
/// how it moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub min: Option<Vec3>,
    #[serde(default)]
    pub max: Option<Vec3>,
    #[serde(default)]
    pub vertices: Option<Vec<Vec3>>,
    #[serde(default)]
    pub motion: ObstacleMotion,
}

/// How an obstacle moves: by a translation of the shape as given.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObstacleMotion {
    #[default]
    Static,
    /// Constant velocity from time 0 (m/s).
    ConstantVelocity { velocity: Vec3 },
    /// Piecewise-linear translation through `(time, offset)` points, sorted by time;
    /// held before the first and after the last.
    Waypoints { points: Vec<(f64, Vec3)> },
}

/// One obstacle: its shape at offset zero and its motion.
#[derive(Debug, Clone)]
pub struct WorldObstacle {
    /// The identity reported to the agents (its index in the scenario).
    pub id: u32,
    pub name: String,
    pub shape: ConvexPolytope3,
    pub motion: ObstacleMotion,
}

impl WorldObstacle {
    /// Builds the obstacle `index` of a scenario.
    pub fn from_spec(index: usize, spec: &ObstacleSpec) -> Result<Self, WorldError> {
        let shape = match (&spec.min, &spec.max, &spec.vertices) {
            (Some(lo), Some(hi), _) => ConvexPolytope3::from_box(*lo, *hi),
            (_, _, Some(v)) => ConvexPolytope3::from_vertices(v),
            _ => Err(geom::GeomError::Empty {
                what: "obstacle (neither a box nor vertices)",
            }),
        }
        .map_err(|source| WorldError::Obstacle { index, source })?;
        Ok(Self {
            id: index as u32,
            name: spec.name.clone(),
            shape,
            motion: spec.motion.clone(),
        })
    }

    /// Translation of the shape at time `t`.
    pub fn offset_at(&self, t: f64) -> Vec3 {
        match &self.motion {
            ObstacleMotion::Static => Vec3::zeros(),
            ObstacleMotion::ConstantVelocity { velocity } => velocity * t,
            ObstacleMotion::Waypoints { points } => waypoint_offset(points, t),
        }
    }

    /// Velocity at time `t` (that of the current waypoint segment; zero outside).
    pub fn velocity_at(&self, t: f64) -> Vec3 {
        match &self.motion {
            ObstacleMotion::Static => Vec3::zeros(),
            ObstacleMotion::ConstantVelocity { velocity } => *velocity,
            ObstacleMotion::Waypoints { points } => points
                .windows(2)
                .find(|w| w[0].0 <= t && t < w[1].0)
                .map_or(Vec3::zeros(), |w| (w[1].1 - w[0].1) / (w[1].0 - w[0].0)),
        }
    }

    pub fn is_static(&self) -> bool {
        matches!(self.motion, ObstacleMotion::Static)
    }
}

/// Linear interpolation through `(time, offset)` points, held outside their span.
fn waypoint_offset(points: &[(f64, Vec3)], t: f64) -> Vec3 {
    let Some(first) = points.first() else {
        return Vec3::zeros();
    };
    if t <= first.0 {
        return first.1;
    }
    for w in points.windows(2) {
        let ((t0, p0), (t1, p1)) = (w[0], w[1]);
        if t < t1 {
            let span = t1 - t0;
            if span <= 0.0 {
                return p1;
            }
            return p0 + (p1 - p0) * ((t - t0) / span);
        }
    }
    points.last().map_or(first.1, |p| p.1)
}

/// The obstacles of a scenario.
#[derive(Debug, Clone, Default)]
pub struct World {
    pub obstacles: Vec<WorldObstacle>,
}

/// An obstacle's state at one instant.
#[derive(Debug, Clone)]
pub struct ObstacleState {
    pub id: u32,
    pub offset: Vec3,
    pub velocity: Vec3,
}

impl World {
    pub fn from_specs(specs: &[ObstacleSpec]) -> Result<Self, WorldError> {
        let obstacles = specs
            .iter()
            .enumerate()
            .map(|(i, s)| WorldObstacle::from_spec(i, s))
            .collect::<Result<_, _>>()?;
        Ok(Self { obstacles })
    }

    /// Offset and velocity of every obstacle at `t`, in id order.
    pub fn states_at(&self, t: f64) -> Vec<ObstacleState> {
        self.obstacles
            .iter()
            .map(|o| ObstacleState {
                id: o.id,
                offset: o.offset_at(t),
                velocity: o.velocity_at(t),
            })
            .collect()
    }

    /// The shape of obstacle `index` at `t` (a copy for moving ones).
    pub fn shape_at(&self, index: usize, t: f64) -> Option<ConvexPolytope3> {
        let o = self.obstacles.get(index)?;
        Some(if o.is_static() {
            o.shape.clone()
        } else {
            o.shape.translated(&o.offset_at(t))
        })
    }

    /// The indices of the obstacles a drone at `position` senses at `t`: those with any
    /// point within `r_b` (Euclidean distance of the convex hull to the drone's centre).
    pub fn sensed_indices(
        &self,
        t: f64,
        position: &Vec3,
        r_b: f64,
        workspace: &mut MinNormWorkspace<3>,
    ) -> Vec<usize> {
        self.obstacles
            .iter()
            .enumerate()
            .filter(|(_, o)| {
                let offset = o.offset_at(t);
                distance_to_hull(o.shape.vertices(), &(position - offset), workspace) <= r_b
            })
            .map(|(i, _)| i)
            .collect()
    }

    /// What a drone at `position` senses at `t` (thesis 2-1-1: the sphere `B` of radius
    /// `r_B`): each obstacle within range with its id, current vertices and velocity.
    pub fn sense(
        &self,
        t: f64,
        position: &Vec3,
        r_b: f64,
        workspace: &mut MinNormWorkspace<3>,
    ) -> Vec<SensedObstacle> {
        self.sensed_indices(t, position, r_b, workspace)
            .into_iter()
            .map(|i| {
                let o = &self.obstacles[i];
                let offset = o.offset_at(t);
                SensedObstacle {
                    id: o.id,
                    vertices: o.shape.vertices().iter().map(|v| v + offset).collect(),
                    velocity: o.velocity_at(t),
                }
            })
            .collect()
    }
}

/// Distance from `point` to the convex hull of `vertices` (Wolfe's min-norm point of the
/// shifted vertices). A hull the solver refuses (it never does for the finite vertices of
/// a built polytope) counts as out of reach.
pub fn distance_to_hull(
    vertices: &[Vec3],
    point: &Vec3,
    workspace: &mut MinNormWorkspace<3>,
) -> f64 {
    workspace
        .solve_mapped(vertices, |v| v - point)
        .map_or(f64::INFINITY, |m| m.distance)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec_box(lo: [f64; 3], hi: [f64; 3], motion: ObstacleMotion) -> ObstacleSpec {
        ObstacleSpec {
            name: String::new(),
            min: Some(Vec3::from(lo)),
            max: Some(Vec3::from(hi)),
            vertices: None,
            motion,
        }
    }

    #[test]
    fn waypoints_interpolate_and_hold() {
        let o = WorldObstacle::from_spec(
            0,
            &spec_box(
                [0.0; 3],
                [1.0; 3],
                ObstacleMotion::Waypoints {
                    points: vec![(1.0, Vec3::zeros()), (3.0, Vec3::new(2.0, 0.0, 0.0))],
                },
            ),
        )
        .unwrap();
        assert_eq!(o.offset_at(0.0), Vec3::zeros());
        assert!((o.offset_at(2.0) - Vec3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(o.offset_at(5.0), Vec3::new(2.0, 0.0, 0.0));
        assert_eq!(o.velocity_at(2.0), Vec3::new(1.0, 0.0, 0.0));
        assert_eq!(o.velocity_at(4.0), Vec3::zeros());
    }

    #[test]
    fn constant_velocity_moves_the_sensed_vertices() {
        let world = World::from_specs(&[spec_box(
            [0.0; 3],
            [1.0; 3],
            ObstacleMotion::ConstantVelocity {
                velocity: Vec3::new(0.5, 0.0, 0.0),
            },
        )])
        .unwrap();
        let mut ws = MinNormWorkspace::default();
        let s = world.sense(2.0, &Vec3::new(3.0, 0.5, 0.5), 1.1, &mut ws);
        assert_eq!(s.len(), 1);
        assert!(s[0].vertices.iter().any(|v| (v.x - 2.0).abs() < 1e-12));
        assert_eq!(s[0].velocity, Vec3::new(0.5, 0.0, 0.0));
        assert!(
            world
                .sense(0.0, &Vec3::new(3.0, 0.5, 0.5), 1.1, &mut ws)
                .is_empty()
        );
    }
}
