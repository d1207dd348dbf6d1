//! Inference kernels at the paper's sizes (k = 8 bases, two hidden layers of
//! 128, tanh, 6 states + 2 controls), `cargo bench -p grip-fe`:
//! - `phi/paper`: Phi for one sample (8 bases x 4 RK4 stages);
//! - `phi_rls/paper`: Phi plus one RLS update, the estimator's per-sample cost;
//! - `predict_batch/paper_3000`: prediction of 3000 states (one MPPI step of
//!   the paper's simulation), with the fastest kernel (`fastest`: the lanes
//!   kernel), each kernel by name (`lanes`, `tiles`, `gemm`), split over
//!   two threads (`fastest_2threads`), and the lanes kernel with the
//!   inference-only fast tanh (`..._fast_tanh`); the lanes rows once per
//!   instruction-set path the machine runs (`.../avx512`, `.../avx2`,
//!   `.../portable`), the others on the best;
//! - `dense512/*`: the AVX-512 dense layer alone at each layer shape of a
//!   paper basis, 3000 rows (AVX-512 machines only);
//! - `fma_peak/{avx512,avx2}_{1,2}threads`: the FP32 FMA peak of each
//!   vector path, measured in the same run: independent FMA chains in
//!   registers (24 zmm, 12 ymm), enough to cover two FMA ports' latency;
//! - `bf16_peak/1threads`: the same with AVX-512 BF16 dot products (32
//!   multiply-adds an instruction), where the CPU has them.
//!
//! The throughput criterion prints is FLOP/s (2 per multiply-add).
#![allow(clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use grip_fe::{Activation, Architecture, BatchKernel, BatchWorkspace, Isa, Model, PhiWorkspace, TanhForm};
use grip_rls::{Rls, RlsConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn paper_model() -> Model {
    let arch = Architecture { average_function: false, ..Architecture::function_encoder(6, 2, 8, &[128, 128]) };
    Model::seeded_uniform(arch, 0).unwrap()
}

fn benches(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let model = paper_model();
    let x = [0.0, 0.0, 0.0, 1.2, -0.1, 0.3];
    let u = [1.0, 0.2];
    let mut phi = vec![0f32; 48];

    println!("CPU paths: {:?} (best: {})", Isa::available().collect::<Vec<_>>(), Isa::detect());
    let mut g = c.benchmark_group("phi");
    for isa in Isa::available() {
        let mut ws = PhiWorkspace::with_isa(&model, isa);
        g.bench_function(BenchmarkId::new("paper", isa), |b| b.iter(|| model.phi(&x, &u, 0.1, &mut ws, &mut phi).unwrap()));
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
    let mut out = vec![0f32; rows * 6];
    let mut g = c.benchmark_group("predict_batch");
    // Multiply-adds of one RK4 prediction per row: 8 bases x 4 stages x layers.
    let macs = 8 * 4 * (8 * 128 + 128 * 128 + 128 * 6) * rows;
    g.throughput(Throughput::Elements(2 * macs as u64));
    let (training, fast) = (TanhForm::Training, TanhForm::Fast);
    let best = Isa::detect();
    let mut rows_to_run = vec![("fastest".to_string(), BatchKernel::Fastest, training, best)];
    for isa in Isa::available() {
        rows_to_run.push((format!("lanes/{isa}"), BatchKernel::Lanes, training, isa));
        rows_to_run.push((format!("lanes_fast_tanh/{isa}"), BatchKernel::Lanes, fast, isa));
    }
    if best == Isa::Avx512 {
        rows_to_run.push(("tiles".to_string(), BatchKernel::Tiles, training, best));
    }
    rows_to_run.push(("gemm".to_string(), BatchKernel::Gemm, training, best));
    for (name, kernel, tanh, isa) in rows_to_run {
        let mut bws = BatchWorkspace::with_kernel(&model, rows, kernel).with_tanh(tanh).with_isa(isa);
        g.bench_function(format!("paper_3000/{name}"), |b| {
            b.iter(|| model.predict_batch(&alpha, &xs, &us, &dts, &mut bws, &mut out).unwrap())
        });
    }
    for isa in Isa::available().filter(|isa| *isa != Isa::Portable) {
        for (name, tanh) in [("fastest_2threads", training), ("fastest_2threads_fast_tanh", fast)] {
            two_threads(&mut g, &format!("paper_3000/{name}/{isa}"), &model, &alpha, &xs, &us, &dts, tanh, isa, &mut out);
        }
    }
    g.finish();

    // The three layers of a paper basis over 3000 rows, one call each (AVX-512 only).
    if Isa::Avx512.supported() {
        let mut g = c.benchmark_group("dense512");
        for (name, i, o, act) in [
            ("8x128_tanh", 8, 128, Some(Activation::Tanh)),
            ("128x128_tanh", 128, 128, Some(Activation::Tanh)),
            ("128x128_linear", 128, 128, None),
            ("128x6_linear", 128, 6, None),
        ] {
            let x: Vec<f32> = (0..rows * i).map(|_| rng.random_range(-1.0..1.0)).collect();
            let w: Vec<f32> = (0..i * o).map(|_| rng.random_range(-0.1..0.1)).collect();
            let bias = vec![0.01f32; o];
            let mut y = vec![0f32; rows * o];
            g.throughput(Throughput::Elements((2 * rows * i * o) as u64));
            g.bench_function(name, |b| b.iter(|| grip_fe::dense512::dense(rows, i, o, &x, &w, &bias, act, &mut y)));
        }
        g.finish();
    }

    #[cfg(target_arch = "x86_64")]
    {
        const ITERS: usize = 1 << 20;
        let mut g = c.benchmark_group("fma_peak");
        // (path, f32 multiply-adds a round, the round): 24 zmm or 12 ymm chains.
        let mut peaks: Vec<(Isa, usize, FmaChains)> = Vec::new();
        if Isa::Avx512.supported() {
            peaks.push((Isa::Avx512, 24 * 16, fma_chains_avx512));
        }
        if Isa::Avx2Fma.supported() {
            peaks.push((Isa::Avx2Fma, 12 * 8, fma_chains_avx2));
        }
        for (isa, per_round, chains) in peaks {
            for threads in [1usize, 2] {
                g.throughput(Throughput::Elements((threads * ITERS * per_round * 2) as u64));
                g.bench_function(format!("{isa}_{threads}threads"), |b| {
                    b.iter(|| {
                        std::thread::scope(|s| {
                            // SAFETY: the path's features were detected above.
                            let handles: Vec<_> = (0..threads).map(|_| s.spawn(|| unsafe { chains(ITERS) })).collect();
                            handles.into_iter().map(|h| h.join().unwrap()).sum::<f32>()
                        })
                    })
                });
            }
        }
        g.finish();
    }

    // The AVX-512 BF16 dot product's throughput, beside the FMA's: each
    // instruction does 32 multiply-adds (pairs of bf16) into 16 f32 lanes.
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512bf16") {
        const ITERS: usize = 1 << 20;
        let mut g = c.benchmark_group("bf16_peak");
        g.throughput(Throughput::Elements((ITERS * CHAINS * 32 * 2) as u64));
        // SAFETY: avx512bf16 (and so avx512f) was detected above.
        g.bench_function("1threads", |b| b.iter(|| unsafe { dpbf16_chains(ITERS) }));
        g.finish();
    }
}

/// `iters` rounds of `CHAINS` independent `vdpbf16ps` in registers.
///
/// # Safety
/// The CPU must have AVX-512 BF16.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn dpbf16_chains(iters: usize) -> f32 {
    use std::arch::x86_64::*;
    let pairs = _mm512_cvtne2ps_pbh(_mm512_set1_ps(0.999), _mm512_set1_ps(1e-3));
    let mut acc = [_mm512_set1_ps(1.0); CHAINS];
    for _ in 0..iters {
        for v in acc.iter_mut() {
            *v = _mm512_dpbf16_ps(*v, pairs, pairs);
        }
    }
    let sum = acc.iter().fold(_mm512_setzero_ps(), |s, v| _mm512_add_ps(s, *v));
    _mm512_reduce_add_ps(std::hint::black_box(sum))
}

/// `iters` rounds of a path's independent FMA chains (unsafe: the CPU must have the path).
#[cfg(target_arch = "x86_64")]
type FmaChains = unsafe fn(usize) -> f32;

/// Independent AVX-512 FMA chains: enough to cover the FMA latency on both ports.
const CHAINS: usize = 24;

/// `iters` rounds of `CHAINS` 16-lane FMAs that stay in registers.
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_chains_avx512(iters: usize) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    let mut acc = [_mm512_set1_ps(1.0); CHAINS];
    for _ in 0..iters {
        for v in acc.iter_mut() {
            *v = _mm512_fmadd_ps(*v, a, b);
        }
    }
    let sum = acc.iter().fold(_mm512_setzero_ps(), |s, v| _mm512_add_ps(s, *v));
    _mm512_reduce_add_ps(std::hint::black_box(sum))
}

/// `iters` rounds of 12 independent 8-lane FMAs in the 16 ymm registers
/// (two ports x a latency of 4-5 cycles needs 8-10).
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_chains_avx2(iters: usize) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    let mut acc = [_mm256_set1_ps(1.0); 12];
    for _ in 0..iters {
        for v in acc.iter_mut() {
            *v = _mm256_fmadd_ps(*v, a, b);
        }
    }
    let sum = acc.iter().fold(_mm256_setzero_ps(), |s, v| _mm256_add_ps(s, *v));
    let mut lanes = [0f32; 8];
    // SAFETY: eight f32 into eight.
    unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), std::hint::black_box(sum)) };
    lanes.iter().sum()
}

criterion_group!(name = inference; config = Criterion::default().sample_size(30); targets = benches);
criterion_main!(inference);

/// The paper prediction over two threads, each its own half of the rows
/// and its own workspace (a thread spawned per call, ~20 us).
#[allow(clippy::too_many_arguments)]
fn two_threads(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    model: &Model,
    alpha: &[f32],
    xs: &[f32],
    us: &[f32],
    dts: &[f32],
    tanh: TanhForm,
    isa: Isa,
    out: &mut [f32],
) {
    let (n, m) = (model.arch.state_dim, model.arch.control_dim);
    // The split at a whole vector of rows, as grip_rollout's two threads.
    let half = (dts.len() / 2).next_multiple_of(grip_fe::lanes::LANES);
    let mut halves = [half, dts.len() - half].map(|rows| BatchWorkspace::new(model, rows).with_tanh(tanh).with_isa(isa));
    g.bench_function(name, |b| {
        b.iter(|| {
            let (o1, o2) = out.split_at_mut(half * n);
            let [w1, w2] = &mut halves;
            std::thread::scope(|s| {
                let (x1, u1, d1) = (&xs[..half * n], &us[..half * m], &dts[..half]);
                s.spawn(move || model.predict_batch(alpha, x1, u1, d1, w1, o1).unwrap());
                model.predict_batch(alpha, &xs[half * n..], &us[half * m..], &dts[half..], w2, o2).unwrap();
            });
        })
    });
}
