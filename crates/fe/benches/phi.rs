//! Inference kernels at the paper's sizes (k = 8 bases, two hidden layers of
//! 128, tanh, 6 states + 2 controls), `cargo bench -p grip-fe`:
//! - `phi/paper`: Phi for one sample (8 bases x 4 RK4 stages);
//! - `phi_rls/paper`: Phi plus one RLS update, the estimator's per-sample cost;
//! - `predict_batch/paper_3000`: prediction of 3000 states (one MPPI step).
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use grip_fe::{Activation, Architecture, BatchWorkspace, Isa, Model, ModelKind, PhiWorkspace};
use grip_rls::{Rls, RlsConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn paper_model() -> Model {
    let arch = Architecture {
        kind: ModelKind::FunctionEncoder,
        state_dim: 6,
        control_dim: 2,
        num_basis: 8,
        hidden: vec![128, 128],
        activation: Activation::Tanh,
        average_function: false,
    };
    Model::seeded_uniform(arch, 0).unwrap()
}

fn benches(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let model = paper_model();
    let x = [0.0, 0.0, 0.0, 1.2, -0.1, 0.3];
    let u = [1.0, 0.2];
    let mut phi = vec![0f32; 48];

    let mut g = c.benchmark_group("phi");
    for isa in [Isa::detect(), Isa::Portable] {
        let mut ws = PhiWorkspace::with_isa(&model, isa);
        g.bench_function(BenchmarkId::new("paper", format!("{isa:?}")), |b| b.iter(|| model.phi(&x, &u, 0.1, &mut ws, &mut phi).unwrap()));
    }
    g.finish();

    let mut ws = PhiWorkspace::new(&model);
    let mut config = RlsConfig::new(6);
    config.gate_probability = Some(0.999);
    let mut rls = Rls::new(8, 6, config).unwrap();
    let (mut phi64, mut y) = (vec![0f64; 48], vec![0f64; 6]);
    c.bench_function("phi_rls/paper", |b| {
        b.iter(|| {
            model.phi(&x, &u, 0.1, &mut ws, &mut phi).unwrap();
            phi64.iter_mut().zip(&phi).for_each(|(d, s)| *d = f64::from(*s));
            y.iter_mut().zip(&phi64).for_each(|(d, s)| *d = 0.5 * s);
            rls.update(&phi64, &y).unwrap()
        })
    });

    let rows = 3000;
    let xs: Vec<f32> = (0..rows * 6).map(|_| rng.random_range(-1.0..1.0)).collect();
    let us: Vec<f32> = (0..rows * 2).map(|_| rng.random_range(-1.0..1.0)).collect();
    let dts = vec![0.1f32; rows];
    let alpha = [0.3f32; 8];
    let mut bws = BatchWorkspace::new(&model, rows);
    let mut out = vec![0f32; rows * 6];
    let mut g = c.benchmark_group("predict_batch");
    // Multiply-adds of one RK4 prediction per row: 8 bases x 4 stages x layers.
    let macs = 8 * 4 * (8 * 128 + 128 * 128 + 128 * 6) * rows;
    g.throughput(Throughput::Elements(2 * macs as u64));
    g.bench_function("paper_3000", |b| b.iter(|| model.predict_batch(&alpha, &xs, &us, &dts, &mut bws, &mut out).unwrap()));
    g.finish();
}

criterion_group!(name = inference; config = Criterion::default().sample_size(30); targets = benches);
criterion_main!(inference);
