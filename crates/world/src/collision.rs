//! Exact collision tests between the drones' cylinders (thesis 2-1-1: radius `r`,
//! height `2h`, upright and non-rotating) and between a cylinder and a convex obstacle.
//!
//! Shapes touching on their boundary do not collide; any overlap of positive depth does.

use std::collections::BTreeSet;

use geom::{MinNormWorkspace, RobotShape, Vec3};
use nalgebra::Vector2;

use serde::{Deserialize, Serialize};

use crate::obstacles::WorldObstacle;

/// Collision events of a run (or their sum over runs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Collisions {
    pub robot_robot: u64,
    pub robot_obstacle: u64,
}

/// Whether the cylinders of two drones at `a` and `b` overlap: their vertical extents
/// overlap (`|dz| < 2h`) and their discs do (`|dxy| < 2r`).
pub fn robots_collide(a: &Vec3, b: &Vec3, shape: RobotShape) -> bool {
    let d = a - b;
    d.z.abs() < 2.0 * shape.half_height && d.xy().norm() < 2.0 * shape.radius
}

/// Horizontal distance from the cylinder's axis at `centre` to the part of the convex
/// hull of `vertices + offset` within the cylinder's vertical extent
/// `[centre.z - h, centre.z + h]`; infinite when the hull does not reach that slab.
///
/// Exact: the section of a convex hull of points by a horizontal slab is the hull of the
/// points inside the slab and of the crossings of every segment between two points with
/// the slab's two planes; the cylinder meets the obstacle iff the disc of radius `r` at
/// the axis meets the projection of that section, i.e. iff this distance is below `r`.
pub fn slab_section_distance(
    centre: &Vec3,
    half_height: f64,
    vertices: &[Vec3],
    offset: &Vec3,
    points: &mut Vec<Vector2<f64>>,
    workspace: &mut MinNormWorkspace<2>,
) -> f64 {
    let lo = centre.z - half_height;
    let hi = centre.z + half_height;
    let axis = centre.xy();
    points.clear();
    for (i, vi) in vertices.iter().enumerate() {
        let a = vi + offset;
        if (lo..=hi).contains(&a.z) {
            points.push(a.xy() - axis);
        }
        for vj in &vertices[i + 1..] {
            let b = vj + offset;
            for plane in [lo, hi] {
                let (da, db) = (a.z - plane, b.z - plane);
                if da * db < 0.0 {
                    let s = da / (da - db);
                    points.push((a + (b - a) * s).xy() - axis);
                }
            }
        }
    }
    if points.is_empty() {
        return f64::INFINITY;
    }
    workspace
        .solve(points)
        .map_or(f64::INFINITY, |m| m.distance)
}

/// Reusable buffers of the cylinder-obstacle test.
#[derive(Debug, Default, Clone)]
pub struct CollisionWorkspace {
    points: Vec<Vector2<f64>>,
    min_norm: MinNormWorkspace<2>,
}

impl CollisionWorkspace {
    /// Whether the drone's cylinder at `centre` overlaps the convex hull of
    /// `vertices + offset` (see [`slab_section_distance`]).
    pub fn robot_hits_obstacle(
        &mut self,
        centre: &Vec3,
        shape: RobotShape,
        vertices: &[Vec3],
        offset: &Vec3,
    ) -> bool {
        slab_section_distance(
            centre,
            shape.half_height,
            vertices,
            offset,
            &mut self.points,
            &mut self.min_norm,
        ) < shape.radius
    }
}

/// A collision that began at the time of [`CollisionCounter::update`]; indices into the
/// robots and the obstacles it was given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Contact {
    Robots(usize, usize),
    Obstacle { robot: usize, obstacle: usize },
}

/// Counts collisions as events of entering collision, per pair, not as samples: the
/// measure of the embedded simulation and of the simulated world peer alike.
#[derive(Debug, Default, Clone)]
pub struct CollisionCounter {
    workspace: CollisionWorkspace,
    robot_pairs: BTreeSet<(usize, usize)>,
    robot_obstacle: BTreeSet<(usize, usize)>,
    counts: Collisions,
}

impl CollisionCounter {
    /// The robots `0..n` at `position(i)` and the obstacles at time `t`: counts and hands
    /// `on_contact` every pair that collides now and did not at the last update.
    pub fn update(
        &mut self,
        t: f64,
        n: usize,
        position: impl Fn(usize) -> Vec3,
        shape: RobotShape,
        obstacles: &[WorldObstacle],
        mut on_contact: impl FnMut(Contact),
    ) {
        for i in 0..n {
            let p = position(i);
            for j in i + 1..n {
                let now = robots_collide(&p, &position(j), shape);
                if now && self.robot_pairs.insert((i, j)) {
                    self.counts.robot_robot += 1;
                    on_contact(Contact::Robots(i, j));
                } else if !now {
                    self.robot_pairs.remove(&(i, j));
                }
            }
            for (k, o) in obstacles.iter().enumerate() {
                let now = self.workspace.robot_hits_obstacle(
                    &p,
                    shape,
                    o.shape.vertices(),
                    &o.offset_at(t),
                );
                if now && self.robot_obstacle.insert((i, k)) {
                    self.counts.robot_obstacle += 1;
                    on_contact(Contact::Obstacle {
                        robot: i,
                        obstacle: k,
                    });
                } else if !now {
                    self.robot_obstacle.remove(&(i, k));
                }
            }
        }
    }

    /// The collision events so far.
    pub fn counts(&self) -> Collisions {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHAPE: RobotShape = RobotShape {
        radius: 0.25,
        half_height: 0.1,
    };

    #[test]
    fn robots_side_by_side_and_stacked() {
        let o = Vec3::zeros();
        assert!(robots_collide(&o, &Vec3::new(0.49, 0.0, 0.0), SHAPE));
        assert!(!robots_collide(&o, &Vec3::new(0.5, 0.0, 0.0), SHAPE));
        assert!(!robots_collide(&o, &Vec3::new(0.36, 0.36, 0.0), SHAPE)); // 0.509 apart
        assert!(robots_collide(&o, &Vec3::new(0.0, 0.0, 0.19), SHAPE));
        assert!(!robots_collide(&o, &Vec3::new(0.0, 0.0, 0.2), SHAPE));
        assert!(!robots_collide(&o, &Vec3::new(0.1, 0.0, 0.25), SHAPE));
    }

    #[test]
    fn a_contact_counts_once_until_the_robots_part() {
        let mut c = CollisionCounter::default();
        let mut seen = Vec::new();
        let step = |c: &mut CollisionCounter, x: f64, seen: &mut Vec<Contact>| {
            let ps = [Vec3::zeros(), Vec3::new(x, 0.0, 0.0)];
            c.update(0.0, 2, |i| ps[i], SHAPE, &[], |k| seen.push(k));
        };
        for x in [1.0, 0.4, 0.3, 0.45, 1.0, 0.2] {
            step(&mut c, x, &mut seen);
        }
        assert_eq!(seen, vec![Contact::Robots(0, 1), Contact::Robots(0, 1)]);
        assert_eq!(c.counts().robot_robot, 2);
    }
}
