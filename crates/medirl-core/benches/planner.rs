//! `medirl plan`'s Dijkstra on a 100 × 100 cost map, corner to corner (the longest
//! searches: nearly every cell is settled before the goal).
//!
//! `cargo bench -p medirl-core --bench planner`; the figure is in docs/mdp.md.

use criterion::{criterion_group, criterion_main, Criterion};
use medirl_core::planner::plan;
use medirl_core::{Cell, GridShape};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn planner(c: &mut Criterion) {
    let shape = GridShape::new(100, 100);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    // Costs like a learned map's (softplus outputs between 0.1 and 10), 10 % walls.
    let cost: Vec<f32> = (0..shape.cells())
        .map(|_| {
            if rng.random_bool(0.1) {
                f32::INFINITY
            } else {
                rng.random_range(0.1..10.0)
            }
        })
        .collect();
    let (mut start, mut goal) = (Cell::new(0, 0), Cell::new(99, 99));
    let mut finite = cost.clone();
    for cell in [&mut start, &mut goal] {
        finite[shape.state(*cell)] = 1.0;
    }
    c.bench_function("plan_100x100_corner_to_corner", |b| {
        b.iter(|| plan(shape, &finite, start, goal).unwrap())
    });
    let uniform = vec![1.0f32; shape.cells()];
    c.bench_function("plan_100x100_uniform_cost", |b| {
        b.iter(|| plan(shape, &uniform, start, goal).unwrap())
    });
}

criterion_group!(benches, planner);
criterion_main!(benches);
