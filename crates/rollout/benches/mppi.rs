//! One MPPI iteration (sample, roll out every sample over the horizon,
//! weigh, update, roll out the nominal) over [`FeDynamics`] at the three
//! sizes of the seed paper, `cargo bench -p grip-rollout`:
//! - `mppi/robot_k3_w16_100x25`: the paper's robot (3 bases of 2 x 16,
//!   100 rollouts x 25 steps), goal >= 1 kHz;
//! - `mppi/paper_k8_w128_256x25`: the paper's basis size (8 bases of
//!   2 x 128) at 256 x 25, goal >= 20 Hz;
//! - `mppi/paper_k8_w128_3000x100`: the paper's simulation configuration;
//! - `..._2threads`: the same with the rollouts split over two threads
//!   (where a step is large enough to gain from it: the robot's is not,
//!   so its row must match the one-thread row);
//! - `..._euler`: the discrete-step basis (one evaluation a step, not four);
//! - `..._euler_trunk`: the discrete-step basis with a shared trunk (one
//!   trunk evaluation a step for all bases, then one collapsed head);
//! - `..._fast_tanh`: the inference-only fast tanh (`grip_fe::TanhForm::Fast`);
//! - `draws/...`: MPPI over the coefficients' uncertainty, every sequence
//!   under 5 coefficient draws (`MppiConfig::draws`, each row its own
//!   alpha), against plain MPPI over the same number of rows with one
//!   alpha (`..._rows`: 5 x the samples): the cost of a per-row alpha
//!   alone, and of the draws at the same sample count (the plain row above).
//!
//! Every name starts with the instruction-set path it ran on,
//! `mppi/<path>/...`: all rows on the CPU's best path, and the two
//! control-rate rows (100 x 25 and 256 x 25) on every other path it runs.
//!
//! Random models (weights uniform in +-1/sqrt(fan-in), seed 0) with an
//! average function, tanh, dt 0.1, lambda 0.1, noise sigma (0.5, 1.0),
//! controls within +-2 m/s and +-2 rad/s (the planner's defaults),
//! smoothing on, a quadratic goal cost 5 m ahead. The throughput criterion
//! prints is rollout steps per second.
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use grip_fe::{Integrator, Isa, TanhForm};
use grip_mppi::examples::{benchmark_config, QuadraticGoal};
use grip_mppi::Mppi;
use grip_rollout::{benchmark_model, FeDynamics};
use std::hint::black_box;
use std::sync::Arc;

fn bench(c: &mut Criterion) {
    println!("CPU paths: {:?} (best: {})", Isa::available().collect::<Vec<_>>(), Isa::detect());
    let mut g = c.benchmark_group("mppi");
    let (rk4, euler, fast, training) = (Integrator::Rk4, Integrator::Euler, TanhForm::Fast, TanhForm::Training);
    for row in [
        ("robot_k3_w16_100x25", 3, 16, 100, 25, 1, rk4, false, training),
        ("robot_k3_w16_100x25_2threads", 3, 16, 100, 25, 2, rk4, false, training),
        ("robot_k3_w16_100x25_fast_tanh", 3, 16, 100, 25, 1, rk4, false, fast),
        ("robot_k3_w16_100x25_euler", 3, 16, 100, 25, 1, euler, false, training),
        ("robot_k3_w16_100x25_euler_trunk", 3, 16, 100, 25, 1, euler, true, training),
        ("paper_k8_w128_256x25", 8, 128, 256, 25, 1, rk4, false, training),
        ("paper_k8_w128_256x25_2threads", 8, 128, 256, 25, 2, rk4, false, training),
        ("paper_k8_w128_256x25_2threads_fast_tanh", 8, 128, 256, 25, 2, rk4, false, fast),
        ("paper_k8_w128_256x25_2threads_euler", 8, 128, 256, 25, 2, euler, false, training),
        ("paper_k8_w128_256x25_2threads_euler_trunk", 8, 128, 256, 25, 2, euler, true, training),
        ("paper_k8_w128_3000x100", 8, 128, 3000, 100, 1, rk4, false, training),
        ("paper_k8_w128_3000x100_2threads", 8, 128, 3000, 100, 2, rk4, false, training),
        ("paper_k8_w128_3000x100_2threads_euler", 8, 128, 3000, 100, 2, euler, false, training),
        ("paper_k8_w128_3000x100_2threads_euler_trunk", 8, 128, 3000, 100, 2, euler, true, training),
    ]
    .into_iter()
    .flat_map(|row| Isa::available().map(move |isa| (isa, row)))
    {
        let (isa, (name, k, width, samples, horizon, threads, integrator, trunk, tanh)) = row;
        let control_rate = ["robot_k3_w16_100x25", "robot_k3_w16_100x25_2threads", "paper_k8_w128_256x25_2threads"].contains(&name);
        if isa != Isa::detect() && !control_rate {
            continue;
        }
        let mut mppi = Mppi::new(benchmark_config(samples, horizon), 2).unwrap();
        let model = Arc::new(benchmark_model(k, width, integrator, trunk).unwrap());
        let mut dynamics = FeDynamics::with_threads(model, samples, threads).unwrap();
        dynamics.set_tanh(tanh);
        dynamics.set_isa(isa);
        dynamics.set_alpha(&vec![0.2; k]).unwrap();
        let cost = QuadraticGoal { goal: [5.0, 0.0] };
        let x0 = [0.0f32, 0.0, 0.0, 0.5, 0.0, 0.0];
        if samples >= 1000 {
            g.sample_size(10);
        }
        // Rollout steps, the nominal's included.
        g.throughput(Throughput::Elements(((samples + 1) * horizon) as u64));
        g.bench_function(format!("{isa}/{name}"), |b| b.iter(|| mppi.plan(black_box(&x0), &mut dynamics, &cost).unwrap().cost));
    }
    for (name, k, width, samples, threads) in [("robot_k3_w16_100x25", 3, 16, 100, 1), ("paper_k8_w128_256x25_2threads", 8, 128, 256, 2)] {
        let isa = Isa::detect();
        let model = Arc::new(benchmark_model(k, width, rk4, false).unwrap());
        let cost = QuadraticGoal { goal: [5.0, 0.0] };
        let x0 = [0.0f32, 0.0, 0.0, 0.5, 0.0, 0.0];
        // 5 distinct draws around 0.2 (as SigmaDraws gives: the mean, then pairs).
        let draws: Vec<f64> = (0..5 * k).map(|i| 0.2 + [0.0, 0.1, -0.1, 0.05, -0.05][i / k] * (1.0 + (i % k) as f64)).collect();
        for (variant, rows, config) in [
            ("draws5", samples * 5, grip_mppi::MppiConfig { draws: 5, ..benchmark_config(samples, 25) }),
            ("rows", samples * 5, benchmark_config(samples * 5, 25)),
        ] {
            let mut mppi = Mppi::new(config, 2).unwrap();
            let mut dynamics = FeDynamics::with_threads(model.clone(), rows, threads).unwrap();
            if variant == "draws5" {
                dynamics.set_alpha_draws(&draws).unwrap();
            } else {
                dynamics.set_alpha(&vec![0.2; k]).unwrap();
            }
            g.sample_size(if k == 8 { 10 } else { 100 });
            g.throughput(Throughput::Elements((rows * 25) as u64));
            g.bench_function(format!("{isa}/draws/{name}_{variant}"), |b| {
                b.iter(|| mppi.plan(black_box(&x0), &mut dynamics, &cost).unwrap().cost)
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
