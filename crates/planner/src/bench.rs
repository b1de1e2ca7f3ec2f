//! A fixed scene for timing one agent's plan (`orca_16_neighbours_us` in `swarm bench`).

use geom::{ConvexPolytope3, Vec3};

use crate::{Neighbour, Planner, PlannerObstacle, PlannerParams};

/// One agent among 16 neighbours (1 to 4.5 m away, several on collision courses) and
/// three boxes within reach of its obstacle horizon, one of them moving.
#[derive(Debug, Clone)]
pub struct BenchScene {
    pub params: PlannerParams,
    pub position: Vec3,
    pub velocity: Vec3,
    pub preferred: Vec3,
    pub neighbours: Vec<Neighbour>,
    pub shapes: Vec<ConvexPolytope3>,
    pub shape_velocities: Vec<Vec3>,
}

impl BenchScene {
    /// The obstacles borrowing the scene's shapes (build once, outside the timed loop).
    pub fn obstacles(&self) -> Vec<PlannerObstacle<'_>> {
        self.shapes
            .iter()
            .zip(&self.shape_velocities)
            .map(|(shape, velocity)| PlannerObstacle {
                shape,
                velocity: *velocity,
            })
            .collect()
    }

    /// A planner with the scene's parameters.
    pub fn planner(&self) -> Planner {
        // Invariant: the default parameters are valid (tested in `params`).
        Planner::new(self.params).expect("default planner parameters are valid")
    }

    /// One plan of the scene's agent, the timed operation.
    pub fn plan(&self, planner: &mut Planner, obstacles: &[PlannerObstacle<'_>]) -> Vec3 {
        planner.plan(
            self.position,
            self.velocity,
            self.preferred,
            &self.neighbours,
            obstacles,
        )
    }
}

/// The benchmark scene: deterministic (a Weyl sequence, no RNG).
pub fn bench_scene_16_neighbours() -> BenchScene {
    let weyl = |k: usize, alpha: f64| (k as f64 * alpha).fract();
    let neighbours = (0..16)
        .map(|k| {
            // Fibonacci directions, distances 1..4.5 m, velocities mostly toward the agent.
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / 16.0;
            let rho = (1.0 - z * z).sqrt();
            let phi = k as f64 * 2.399_963_229_728_653;
            let dir = Vec3::new(rho * phi.cos(), rho * phi.sin(), 0.4 * z);
            let distance = 1.0 + 3.5 * weyl(k, 0.618_034);
            let position = dir * distance;
            let velocity = -dir * (2.0 * weyl(k, 0.754_877_666))
                + Vec3::new(0.0, 0.5 * weyl(k, 0.569_840_29) - 0.25, 0.0);
            Neighbour {
                position,
                velocity,
                radius: 0.3,
            }
        })
        .collect();
    // Invariant: boxes with positive extent are valid polytopes.
    let boxes = [
        (Vec3::new(1.4, -0.5, -0.5), Vec3::new(2.4, 0.5, 0.5)),
        (Vec3::new(-0.5, 1.2, -1.0), Vec3::new(0.5, 2.0, 1.0)),
        (Vec3::new(0.5, -2.5, -0.5), Vec3::new(1.5, -1.5, 0.5)),
    ];
    let shapes = boxes
        .iter()
        .map(|(lo, hi)| ConvexPolytope3::from_box(*lo, *hi).expect("valid box"))
        .collect();
    BenchScene {
        params: PlannerParams::default(),
        position: Vec3::zeros(),
        velocity: Vec3::new(1.5, 0.2, 0.0),
        preferred: Vec3::new(2.0, 0.0, 0.0),
        neighbours,
        shapes,
        shape_velocities: vec![Vec3::zeros(), Vec3::zeros(), Vec3::new(0.0, 1.0, 0.0)],
    }
}
