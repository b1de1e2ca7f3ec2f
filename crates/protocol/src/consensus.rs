//! Consensus on the obstacle set `F(t_0)` (thesis 4-1, Alg. 1).
//!
//! At the start of epoch `k` every member reports the obstacles it senses (its latest
//! observation) as one item per obstacle id; the reports flood for `d` rounds, and the
//! consensus set is, for every id reported by a member, the newest report (ties to the
//! lower origin id), its vertices moved by its velocity to `T_k`. All members holding
//! the same reports compute bit-identical obstacles. Without obstacle consensus
//! (thesis 5-3) an agent uses its own report alone, prepared the same way.

use geom::{ConvexPolytope3, Vec3};
use regions::gdofcr::Obstacle;

use crate::api::{AgentId, SensedObstacle};
use crate::flood::Store;
use crate::wire::{Item, Key, limits, to3};

/// The reports of one agent's observation for epoch `epoch` (Alg. 1, line 1).
/// Obstacles with more vertices than the wire allows or with non-finite numbers are
/// not reported (the agent still uses them itself through [`own_obstacles`]).
pub fn reports(
    epoch: u64,
    origin: AgentId,
    observed_at: f64,
    sensed: &[SensedObstacle],
) -> impl Iterator<Item = Item> + '_ {
    sensed
        .iter()
        .filter(|o| {
            o.vertices.len() <= limits::VERTICES
                && o.vertices.iter().all(|v| v.iter().all(|x| x.is_finite()))
                && o.velocity.iter().all(|x| x.is_finite())
        })
        .map(move |o| Item::Obstacle {
            epoch,
            id: o.id,
            origin,
            observed_at,
            vertices: o.vertices.iter().map(to3).collect(),
            velocity: to3(&o.velocity),
        })
}

/// The obstacle of a report, its hull moved from `observed_at` to `t_k`; `None` if the
/// vertices span no volume.
fn prepare(vertices: &[Vec3], velocity: &Vec3, observed_at: f64, t_k: f64) -> Option<Obstacle> {
    let shift = velocity * (t_k - observed_at);
    let moved: Vec<Vec3> = vertices.iter().map(|v| v + shift).collect();
    match ConvexPolytope3::from_vertices(&moved) {
        Ok(shape) => Some(Obstacle {
            shape,
            velocity: *velocity,
        }),
        Err(e) => {
            tracing::debug!(error = %e, "obstacle report without a hull ignored");
            None
        }
    }
}

/// The consensus set of epoch `epoch` from the store (Alg. 1, line 8), sorted by id.
pub fn agreed_obstacles(store: &Store, epoch: u64, t_k: f64, out: &mut Vec<Obstacle>) {
    out.clear();
    let lo = Key::Obstacle { epoch, id: 0 };
    let hi = Key::Obstacle {
        epoch,
        id: u32::MAX,
    };
    for item in store.range(lo..=hi) {
        if let Item::Obstacle {
            observed_at,
            vertices,
            velocity,
            ..
        } = item
        {
            let vs: Vec<Vec3> = vertices.iter().map(|v| Vec3::from(*v)).collect();
            if let Some(o) = prepare(&vs, &Vec3::from(*velocity), *observed_at, t_k) {
                out.push(o);
            }
        }
    }
}

/// The agent's own obstacles (no consensus, thesis 5-3), sorted by id.
pub fn own_obstacles(
    sensed: &[SensedObstacle],
    observed_at: f64,
    t_k: f64,
    out: &mut Vec<Obstacle>,
) {
    out.clear();
    let mut sorted: Vec<&SensedObstacle> = sensed.iter().collect();
    sorted.sort_by_key(|o| o.id);
    sorted.dedup_by_key(|o| o.id);
    for o in sorted {
        if let Some(p) = prepare(&o.vertices, &o.velocity, observed_at, t_k) {
            out.push(p);
        }
    }
}
