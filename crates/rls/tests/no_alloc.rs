//! `Rls::update` must not touch the heap: a counting global allocator
//! (counting only on this test's thread) watches 1,000 updates, including
//! gated samples, invalid input and forgetting-skipped samples.
#![allow(clippy::unwrap_used)]

use grip_rls::{Rls, RlsConfig, Update};

use grip_testkit::counting_alloc::{allocations_in, Counting};

#[global_allocator]
static ALLOCATOR: Counting = Counting;

#[test]
fn update_does_not_allocate() {
    // (8, 6) runs a size-specialised kernel, (5, 3) the generic one.
    for (k, n) in [(8, 6), (5, 3)] {
        let allocations = count_allocations_in_updates(k, n);
        assert_eq!(allocations, 0, "k {k} n {n}: update allocated {allocations} times");
    }
}

fn count_allocations_in_updates(k: usize, n: usize) -> u64 {
    let mut config = RlsConfig::new(n);
    config.gate_probability = Some(0.999);
    let mut rls = Rls::new(k, n, config).unwrap();

    // Inputs prepared up front; a cheap LCG keeps the loop allocation-free.
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut next = move || {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let truth: Vec<f64> = (0..k).map(|_| next()).collect();
    let mut phi = vec![0.0; n * k];
    let mut y = vec![0.0; n];
    let nan_y = vec![f64::NAN; n];
    let zero_phi = vec![0.0; n * k];
    let short_phi = vec![0.0; n * k - 1];

    let (mut accepted, mut gated, mut errors) = (0, 0, 0);
    let ((), allocations) = allocations_in(|| {
        for t in 0..1_000 {
            for v in phi.iter_mut() {
                *v = next();
            }
            for (y_l, row) in y.iter_mut().zip(phi.chunks_exact(k)) {
                *y_l = row.iter().zip(&truth).map(|(p, a)| p * a).sum::<f64>() + 1e-2 * next();
            }
            let outcome = match t % 50 {
                10 => {
                    y[0] += 1e3; // outlier
                    rls.update(&phi, &y)
                }
                20 => rls.update(&phi, &nan_y),
                30 => rls.update(&short_phi, &y),
                40 => rls.update(&zero_phi, &y),
                _ => rls.update(&phi, &y),
            };
            match outcome {
                Ok(Update::Accepted { .. }) => accepted += 1,
                Ok(Update::Gated { .. }) => gated += 1,
                Ok(Update::GateOverridden { .. }) => {}
                Err(_) => errors += 1,
            }
        }
    });
    // The loop really exercised every path.
    assert!(accepted > 800 && gated >= 20 && errors == 40, "{accepted} {gated} {errors}");
    allocations
}
