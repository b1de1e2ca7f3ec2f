//! One agent's GDOFCR on the seeded scenes of `swarm bench` (`gdofcr_{n}_obstacles_us`),
//! and the size of the intersection of two neighbours' regions
//! (`intersection_volume_us`). The computer and the MVIE workspace are reused, as the
//! agent reuses them from one iteration to the next.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use fixtures::scenes::{BENCH_OBSTACLES, bench_scene};
use regions::gdofcr::{RegionComputer, RegionParams};
use regions::intersection::intersection_size;
use regions::mvie::MvieWorkspace;

fn gdofcr(c: &mut Criterion) {
    let params = RegionParams::default();
    let mut computer = RegionComputer::new();
    for n in BENCH_OBSTACLES {
        let scene = bench_scene(n, params.r_b);
        let view = scene.view();
        computer
            .gdofcr(&view, &params)
            .unwrap_or_else(|e| panic!("GDOFCR with {n} obstacles: {e}"));
        c.bench_function(&format!("gdofcr_{n}_obstacles"), |b| {
            b.iter(|| black_box(computer.gdofcr(black_box(&view), &params).ok()))
        });
    }
}

fn intersection(c: &mut Criterion) {
    let params = RegionParams::default();
    let mut computer = RegionComputer::new();
    let scene = bench_scene(10, params.r_b);
    let mut shifted = scene.clone();
    shifted.position.y += 1.5;
    let [a, b] = [&scene, &shifted].map(|s| {
        computer
            .gdofcr(&s.view(), &params)
            .unwrap_or_else(|e| panic!("GDOFCR of the intersection scene: {e}"))
            .region
            .polytope
    });
    let mut scratch = geom::HPolytope::new();
    let mut ws = MvieWorkspace::default();
    c.bench_function("intersection_volume", |bench| {
        bench.iter(|| black_box(intersection_size(&a, &b, &mut scratch, &mut ws).ok()))
    });
}

criterion_group!(benches, gdofcr, intersection);
criterion_main!(benches);
