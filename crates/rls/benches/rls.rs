//! One `Rls::update` (gate on, gamma 0.95) at the paper's sizes: k = 8 and
//! k = 3 basis functions, and k = 16, each with n = 6 state dimensions.
#![allow(clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use grip_rls::{Rls, RlsConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Samples cycled through, so the estimator sees fresh, consistent data.
const POOL: usize = 256;

fn bench_update(c: &mut Criterion) {
    let mut group = c.benchmark_group("rls_update");
    let n = 6;
    for k in [3, 8, 16] {
        let mut rng = ChaCha8Rng::seed_from_u64(k as u64);
        let truth: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
        let samples: Vec<(Vec<f64>, Vec<f64>)> = (0..POOL)
            .map(|_| {
                let phi: Vec<f64> = (0..n * k).map(|_| rng.random_range(-1.0..1.0)).collect();
                let y = phi
                    .chunks_exact(k)
                    .map(|row| {
                        let clean: f64 = row.iter().zip(&truth).map(|(p, a)| p * a).sum();
                        clean + 1e-2 * rng.random_range(-1.0..1.0)
                    })
                    .collect();
                (phi, y)
            })
            .collect();
        let mut config = RlsConfig::new(n);
        config.forgetting = 0.95;
        config.gate_probability = Some(0.999);
        let mut rls = Rls::new(k, n, config).unwrap();
        let mut i = 0;
        group.bench_function(BenchmarkId::new(format!("k{k}_n{n}"), k), |b| {
            b.iter(|| {
                let (phi, y) = &samples[i % POOL];
                i += 1;
                black_box(rls.update(black_box(phi), black_box(y)))
            })
        });
        // Keep the comparison honest: nearly every sample was a full update.
        let stats = rls.stats();
        assert!(stats.gated * 20 < stats.accepted + stats.gate_overrides + 1);
    }
    group.finish();
}

criterion_group!(benches, bench_update);
criterion_main!(benches);
