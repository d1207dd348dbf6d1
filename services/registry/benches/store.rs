//! Durable `Store::apply` throughput: each iteration is one write
//! transaction committed with redb's default durability (fsync), on a file
//! in a temporary directory.
//!
//! Parameters: k = 8 coefficients (a 64-entry covariance), diagonal
//! covariance 0.05, 100 samples per contribution, default policy. Three
//! cases: `create` (a new terrain each time), `fuse` (the same terrain,
//! consistent: CI + gate + history append), `reject` (inconsistent: the
//! gate refuses, only the history record is written), and `fuse_batch_N`
//! (N fusions in one transaction: the service's group commit). Numbers
//! depend on the disk's fsync latency far more than on the arithmetic.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use grip_proto::msg::Contribution;
use grip_proto::{ModelId, SCHEMA_VERSION};
use grip_registry::{Policy, Store};
use std::hint::black_box;

const K: usize = 8;

fn contribution(terrain: String, shift: f64) -> Contribution {
    let mut covariance = vec![0.0; K * K];
    for i in 0..K {
        covariance[i * K + i] = 0.05;
    }
    Contribution {
        schema_version: SCHEMA_VERSION,
        model_id: ModelId::from_digest(&[0x11; 16]),
        terrain,
        robot: "bench".into(),
        alpha: (0..K).map(|i| i as f64 * 0.1 + shift).collect(),
        covariance,
        samples: 100,
        stamp: 0.0,
        fit: None,
    }
}

fn bench_apply(c: &mut Criterion) {
    let Ok(dir) = tempfile::tempdir() else { return eprintln!("no temporary directory") };
    let store = match Store::open(dir.path().join("bench.redb")) {
        Ok(s) => s,
        Err(e) => return eprintln!("{e}"),
    };
    let policy = Policy::default();
    let mut group = c.benchmark_group("store_apply");
    group.throughput(Throughput::Elements(1));
    let mut n = 0u64;
    group.bench_function("create", |b| {
        b.iter(|| {
            n += 1;
            black_box(store.apply(&contribution(format!("t{n}"), 0.0), &policy).is_ok())
        })
    });
    let same = contribution("fused".into(), 0.0);
    let far = contribution("fused".into(), 100.0);
    let _ = store.apply(&same, &policy);
    group.bench_function("fuse", |b| b.iter(|| black_box(store.apply(&same, &policy).is_ok())));
    group.bench_function("reject", |b| b.iter(|| black_box(store.apply(&far, &policy).is_ok())));
    // Group commit: the same fusion, many contributions per transaction and fsync.
    for n in [16, 256] {
        let batch = vec![same.clone(); n];
        group.throughput(Throughput::Elements(n as u64));
        group.bench_function(format!("fuse_batch_{n}"), |b| b.iter(|| black_box(store.apply_batch(&batch, &policy).is_ok())));
    }
    group.finish();
}

criterion_group!(benches, bench_apply);
criterion_main!(benches);
