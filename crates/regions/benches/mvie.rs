//! The maximum-volume inscribed ellipsoid of the random bounded 4D polytopes of
//! `swarm bench` (`mvie_4d_{faces}_faces_us`): cold start, workspace reused.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use fixtures::polytopes::{BENCH_FACES, BENCH_SEED, bench_polytope_4d};
use regions::mvie::{MvieWorkspace, mvie};

fn mvie_4d(c: &mut Criterion) {
    let mut ws = MvieWorkspace::default();
    for faces in BENCH_FACES {
        let poly = bench_polytope_4d(faces, BENCH_SEED);
        mvie(&poly, &mut ws, None).unwrap_or_else(|e| panic!("MVIE, {faces} faces: {e}"));
        c.bench_function(&format!("mvie_4d_{faces}_faces"), |b| {
            b.iter(|| black_box(mvie(black_box(&poly), &mut ws, None).ok()))
        });
    }
}

criterion_group!(benches, mvie_4d);
criterion_main!(benches);
