//! One `Mppi::plan` iteration (sample, roll out, weigh, smooth, nominal
//! rollout) over the analytic unicycle: 1,024 samples x 100 steps, dt 0.1,
//! lambda 0.1, sigma [0.5, 1.0], smoothing on, one disc obstacle: the
//! problem size of MPPI-Generic's CPU reference (3.4 ms, i9-13900K, AVX).
//! The function-encoder version lives in grip-planner's `planner` bench.
#![allow(clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use grip_mppi::examples::{unicycle_config, Disc, ReachAvoid, Unicycle};
use grip_mppi::Mppi;

fn bench_unicycle(c: &mut Criterion) {
    let config = unicycle_config(1024, 100);
    let mut cost = ReachAvoid::new([8.0, 2.0]);
    cost.obstacles.push(Disc { center: [4.0, 1.0], radius: 1.0 });
    let mut mppi = Mppi::new(config, 2).unwrap();
    let x0 = [0.0f32, 0.0, 0.0];
    c.bench_function("mppi_unicycle_1024x100", |b| b.iter(|| mppi.plan(black_box(&x0), &mut Unicycle, &cost).unwrap().cost));
}

criterion_group!(benches, bench_unicycle);
criterion_main!(benches);
