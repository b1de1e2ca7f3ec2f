//! One drone's ORCA step among 16 neighbours and three boxes, one of them moving
//! (`orca_16_neighbours_us` of `swarm bench`).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use fixtures::orca::bench_scene_16_neighbours;

fn orca_16_neighbours(c: &mut Criterion) {
    let scene = bench_scene_16_neighbours();
    let obstacles = scene.obstacles();
    let mut planner = scene.planner();
    c.bench_function("orca_16_neighbours", |b| {
        b.iter(|| black_box(scene.plan(&mut planner, black_box(&obstacles))))
    });
}

criterion_group!(benches, orca_16_neighbours);
criterion_main!(benches);
