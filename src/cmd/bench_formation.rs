//! Benchmarks of the formation crate for `swarm bench` (thesis 4-4 and 4-5-1): the
//! optimal formation state for 4 robots (square and diamond) in a region of 30 faces,
//! for 16 robots (three templates), and the assignment for 16 and 64 robots.

use std::collections::BTreeMap;
use std::hint::black_box;

use formation::{Assigner, FormationSettings, FormationSolver, Robot, TemplateLibrary};
use geom::HPolytope;
use nalgebra::{Vector3, Vector4};

use super::bench::median_us;

const TAU: f64 = 3.0;

/// A deterministic sequence in [0, 1) (Weyl sequence), so the benchmark needs no RNG.
fn weyl(k: usize, alpha: f64) -> f64 {
    (k as f64 * alpha).fract()
}

/// `P^k` with `faces` rows: a box in space and time (8 rows) and `faces - 8` tilted
/// position-time faces around `centre`, spread over the sphere (Fibonacci lattice).
pub fn bench_region(faces: usize, centre: Vector3<f64>) -> HPolytope<4> {
    // Invariant: every row below is finite with a non-zero normal.
    let mut region = HPolytope::from_box(
        Vector4::new(centre.x - 15.0, centre.y - 15.0, centre.z - 5.0, 0.0),
        Vector4::new(centre.x + 15.0, centre.y + 15.0, centre.z + 5.0, TAU),
    )
    .expect("box rows are valid");
    let c4 = Vector4::new(centre.x, centre.y, centre.z, 0.5 * TAU);
    let extra = faces.saturating_sub(8);
    for k in 0..extra {
        let z = 1.0 - 2.0 * (k as f64 + 0.5) / extra as f64;
        let r = (1.0 - z * z).sqrt();
        let phi = k as f64 * 2.399_963_229_728_653;
        let a = Vector4::new(
            r * phi.cos(),
            r * phi.sin(),
            0.4 * z,
            0.3 * (weyl(k, 0.618_034) - 0.5),
        )
        .normalize();
        let offset = 2.0 + 3.0 * weyl(k, 0.754_877_666);
        region
            .try_push(a, a.dot(&c4) + offset)
            .expect("tilted rows are valid");
    }
    region
}

fn team_positions(n: usize, centre: Vector3<f64>) -> Vec<Robot> {
    (0..n)
        .map(|k| Robot {
            id: (n - k) as u64 * 7,
            position: centre
                + Vector3::new(
                    8.0 * weyl(k, 0.569_840_29) - 4.0,
                    8.0 * weyl(k, 0.754_877_66) - 4.0,
                    weyl(k, 0.41) - 0.5,
                ),
        })
        .collect()
}

pub fn formation_benches(out: &mut BTreeMap<String, f64>) {
    let lib = TemplateLibrary::thesis_defaults();
    let centre = Vector3::new(10.0, 8.0, 6.0);
    let reference = centre + Vector3::new(6.0, 1.5, 0.5);
    // Invariant: the default settings are valid and the library covers 4, 16 and 64.
    let mut solver =
        FormationSolver::new(FormationSettings::default()).expect("default settings are valid");
    let region = bench_region(30, centre);
    let four = lib.for_size(4).expect("templates for 4");
    out.insert(
        "formation_4_robots_us".into(),
        median_us(200, || {
            black_box(
                solver
                    .solve(&region, TAU, &reference, four)
                    .map(|c| c.outcomes().len())
                    .ok(),
            );
        }),
    );
    let sixteen = lib.for_size(16).expect("templates for 16");
    out.insert(
        "formation_16_robots_us".into(),
        median_us(100, || {
            black_box(
                solver
                    .solve(&region, TAU, &reference, sixteen)
                    .map(|c| c.outcomes().len())
                    .ok(),
            );
        }),
    );
    let mut assigner = Assigner::new();
    for (n, key) in [(16, "assignment_16_us"), (64, "assignment_64_us")] {
        let template = &lib.for_size(n).expect("templates up to 64")[0];
        let slots: Vec<Vector3<f64>> = template.slots().iter().map(|p| centre + p * 1.5).collect();
        let robots = team_positions(n, centre);
        out.insert(
            key.into(),
            median_us(200, || {
                black_box(assigner.assign(&robots, &slots).map(|a| a.len()).ok());
            }),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formation_benches_fill_their_keys() {
        let mut out = BTreeMap::new();
        formation_benches(&mut out);
        for key in [
            "formation_4_robots_us",
            "formation_16_robots_us",
            "assignment_16_us",
            "assignment_64_us",
        ] {
            assert!(out[key].is_finite() && out[key] > 0.0, "{key}");
        }
        eprintln!("{out:?}");
    }
}
