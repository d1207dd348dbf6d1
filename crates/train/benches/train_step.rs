//! One training step of each pipeline. `cargo bench -p grip-train`.
//! Sizes: the paper's batch (32 functions x (100 example + 1000 query)
//! points, k = 8, two hidden layers of 128, 6 states + 2 controls) and the
//! `grip eval vdp --quick` configuration.
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, Criterion};
use grip_fe::Architecture;
use grip_train::fe::{sample_fe_batch, FeNet};
use grip_train::samples::{normalization, Batch, FunctionData};
use grip_train::stacked::Stacked;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn functions(n: usize, m: usize, count: usize, rows: usize, rng: &mut ChaCha8Rng) -> Vec<FunctionData> {
    (0..count)
        .map(|f| {
            let mut d = FunctionData::new(format!("f{f}"), n, m);
            for _ in 0..rows {
                let x: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
                let u: Vec<f32> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
                let y: Vec<f32> = x.iter().map(|v| 0.1 * v * (f as f32 + 1.0)).collect();
                d.push(&x, &u, 0.1, &y);
            }
            d
        })
        .collect()
}

fn fe_step(c: &mut Criterion, name: &str, arch: Architecture, b: usize, ne: usize, nq: usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let data = functions(arch.state_dim, arch.control_dim, 16, 2000, &mut rng);
    let norm = normalization(&arch, &data).unwrap();
    let bases = Stacked::random(&arch, &norm, arch.num_basis, &mut rng).unwrap();
    let net = FeNet { bases, average: None, y_scale: 1e-2, lambda: 1e-3, basis_norm_weight: 0.1 };
    let mut batch = Batch::default();
    sample_fe_batch(&data, b, ne, nq, &mut rng, &mut batch);
    let (n, m) = (arch.state_dim, arch.control_dim);
    c.bench_function(name, |bench| {
        bench.iter(|| {
            let loss = net.loss(&batch, b, ne, nq, n, m).unwrap();
            loss.total.backward().unwrap()
        })
    });
}

fn benches(c: &mut Criterion) {
    let paper = Architecture { average_function: false, ..Architecture::function_encoder(6, 2, 8, &[128, 128]) };
    let quick = Architecture { state_dim: 2, control_dim: 0, num_basis: 4, hidden: vec![32, 32], ..paper.clone() };
    fe_step(c, "fe_loss_backward/vdp_quick_k4_w32_b8x300", quick, 8, 100, 200);
    let mut g = c.benchmark_group("paper");
    g.sample_size(10);
    drop(g);
    fe_step(c, "fe_loss_backward/paper_k8_w128_b32x1100", paper, 32, 100, 1000);
}

criterion_group!(name = train; config = Criterion::default().sample_size(10); targets = benches);
criterion_main!(train);
