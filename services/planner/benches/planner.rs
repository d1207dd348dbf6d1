//! One `Mppi::plan` iteration over the function-encoder adapter: a random
//! model with k = 4 bases plus an average function, 2 hidden layers of 32,
//! tanh, state 6, control 2 (weights uniform in +-1/sqrt(fan-in), seed 0),
//! 256 samples x 20 steps, dt 0.1, lambda 0.1, sigma [0.5, 1.0], smoothing
//! on, the demo scenario's obstacle in the cost. Also the adapter's step
//! alone over 256 rows, which is 1/21 of an iteration's model work.
#![allow(clippy::unwrap_used)]

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use grip_fe::{Architecture, Model};
use grip_mppi::{BatchDynamics, Mppi};
use grip_planner::{FeDynamics, GoalCost, PlannerOptions};
use grip_world::Scenario;

fn random_model() -> Model {
    let arch = Architecture::function_encoder(6, 2, 4, &[32, 32]);
    Model::seeded_uniform(arch, 0).unwrap()
}

fn bench_fe(c: &mut Criterion) {
    let model = Arc::new(random_model());
    let opts = PlannerOptions::new("unused");
    let config = opts.mppi_config(0).unwrap();
    let (samples, horizon) = (config.samples, config.horizon);
    let mut mppi = Mppi::new(config, 2).unwrap();
    let mut dynamics = FeDynamics::new(model.clone(), samples).unwrap();
    dynamics.set_alpha(&[0.5, -0.3, 0.2, 0.1]).unwrap();
    let scenario = Scenario::demo();
    let cost = GoalCost::new([24.0, 0.0], &scenario.obstacles, opts.cost_weights());
    let x0 = [0.0f32, 0.0, 0.0, 0.5, 0.0, 0.0];
    c.bench_function(&format!("mppi_fe_k4_2x32_{samples}x{horizon}"), |b| {
        b.iter(|| mppi.plan(black_box(&x0), &mut dynamics, &cost).unwrap().cost)
    });

    let states: Vec<f32> = (0..samples).flat_map(|i| [0.0, 0.0, 0.1 * i as f32, 0.5, 0.0, 0.1]).collect();
    let controls: Vec<f32> = (0..samples).flat_map(|_| [1.0, 0.2]).collect();
    let mut next = vec![0.0; states.len()];
    c.bench_function(&format!("fe_dynamics_step_{samples}"), |b| {
        b.iter(|| dynamics.step(black_box(&states), &controls, 0.1, &mut next).unwrap())
    });
}

criterion_group!(benches, bench_fe);
criterion_main!(benches);
