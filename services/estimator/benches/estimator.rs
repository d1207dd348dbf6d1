//! Estimator throughput with the paper-size basis (k = 8, 2 x 128, tanh,
//! 6 states + 2 controls), many robots on one core, `cargo bench -p grip-estimator`:
//! - `observe/paper`: Phi + RLS + bookkeeping for one transition;
//! - `service_path/paper_100_robots`: what the service does per transition
//!   besides Zenoh: decode the JSON, observe, encode the estimate, with 100
//!   robots taking turns (their states do not fit in L1 together).
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use grip_estimator::{EstimatorConfig, RobotEstimator};
use grip_fe::{Architecture, Checkpoint, Manifest, Model};
use grip_proto::msg::Transition;
use grip_proto::{decode, encode, SCHEMA_VERSION};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

fn paper_checkpoint() -> Checkpoint {
    let arch = Architecture { average_function: false, ..Architecture::function_encoder(6, 2, 8, &[128, 128]) };
    let model = Model::seeded_uniform(arch, 0).unwrap();
    let manifest = Manifest::for_model(&model, 0.1, vec![1e-4; 6]);
    Checkpoint::new(model, manifest).unwrap()
}

fn transition(robot: &str, seq: u64, rng: &mut ChaCha8Rng) -> Transition {
    let v: Vec<f64> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
    Transition {
        schema_version: SCHEMA_VERSION,
        robot: robot.into(),
        seq,
        stamp: seq as f64 * 0.1,
        dt: 0.1,
        state: vec![0.0, 0.0, 0.0, v[0], v[1], v[2]],
        control: vec![rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
        next: vec![0.1 * v[0], 0.0, 0.1 * v[2], v[0] * 0.9, v[1] * 0.9, v[2] * 0.9],
        terrain: Some("grass".into()),
    }
}

fn estimator(c: &mut Criterion) {
    let checkpoint = Arc::new(paper_checkpoint());
    let mut config = EstimatorConfig::for_model(&checkpoint);
    config.rls.gate_probability = None;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut g = c.benchmark_group("observe");
    g.throughput(Throughput::Elements(1));
    let mut est = RobotEstimator::new("r", checkpoint.clone(), config.clone()).unwrap();
    let mut seq = 0;
    let samples: Vec<Transition> = (0..256).map(|i| transition("r", i, &mut rng)).collect();
    g.bench_function("paper", |b| {
        b.iter(|| {
            seq += 1;
            let mut t = samples[(seq % 256) as usize].clone();
            t.seq = seq;
            est.observe(&t).unwrap()
        })
    });
    g.finish();

    let robots = 100;
    let names: Vec<String> = (0..robots).map(|i| format!("robot-{i}")).collect();
    let mut fleet: Vec<RobotEstimator> =
        names.iter().map(|n| RobotEstimator::new(n, checkpoint.clone(), config.clone()).unwrap()).collect();
    let payloads: Vec<Vec<Vec<u8>>> = names.iter().map(|n| (0..64).map(|i| encode(&transition(n, i, &mut rng))).collect()).collect();
    let mut g = c.benchmark_group("service_path");
    g.throughput(Throughput::Elements(1));
    let mut turn = 0usize;
    let mut seqs = vec![0u64; robots];
    g.bench_function("paper_100_robots", |b| {
        b.iter(|| {
            turn += 1;
            let r = turn % robots;
            let mut t: Transition = decode(&payloads[r][(turn / robots) % 64]).unwrap();
            seqs[r] += 1;
            t.seq = seqs[r];
            let obs = fleet[r].observe(&t).unwrap();
            encode(&obs.estimate)
        })
    });
    g.finish();
}

criterion_group!(benches, estimator);
criterion_main!(benches);
