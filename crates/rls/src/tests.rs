//! Behavioural tests of the estimator against independent references.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{chi_square_quantile, Rls, RlsConfig, RlsError, Update};

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box-Muller; 1 - u keeps the log argument in (0, 1].
    let u: f64 = rng.random();
    let v: f64 = rng.random();
    (-2.0 * (1.0 - u).ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

fn random_phi(rng: &mut ChaCha8Rng, k: usize, n: usize) -> Vec<f64> {
    (0..n * k).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// y = Phi alpha + noise_std * N(0, I).
fn measure(rng: &mut ChaCha8Rng, phi: &[f64], alpha: &[f64], noise_std: f64) -> Vec<f64> {
    phi.chunks_exact(alpha.len())
        .map(|row| {
            let clean: f64 = row.iter().zip(alpha).map(|(p, a)| p * a).sum();
            clean + noise_std * gaussian(rng)
        })
        .collect()
}

fn config(n: usize, forgetting: f64, p0: f64, r: f64) -> RlsConfig {
    RlsConfig { forgetting, initial_covariance: p0, measurement_noise: vec![r; n], ..RlsConfig::new(n) }
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Symmetric (exactly) and positive definite (nalgebra's Cholesky).
fn assert_spd(rls: &Rls) {
    let k = rls.num_coefficients();
    let p = rls.covariance();
    for i in 0..k {
        for j in 0..k {
            assert_eq!(p[i * k + j].to_bits(), p[j * k + i].to_bits(), "P[{i},{j}]");
        }
    }
    let m = DMatrix::from_row_slice(k, k, p);
    assert!(m.clone().cholesky().is_some(), "P not SPD: {m}");
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn without_forgetting_matches_the_ridge_solution() {
    let (k, n, p0, r) = (8, 6, 0.5, 1e-2);
    let mut rng = rng(1);
    let truth: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut rls = Rls::new(k, n, config(n, 1.0, p0, r)).unwrap();
    let mut gram = DMatrix::<f64>::zeros(k, k);
    let mut rhs = DVector::<f64>::zeros(k);
    for _ in 0..200 {
        let phi = random_phi(&mut rng, k, n);
        let y = measure(&mut rng, &phi, &truth, 0.1);
        assert!(matches!(rls.update(&phi, &y).unwrap(), Update::Accepted { .. }));
        let phi_m = DMatrix::from_row_slice(n, k, &phi);
        gram += phi_m.transpose() * &phi_m;
        rhs += phi_m.transpose() * DVector::from_column_slice(&y);
    }
    let ridge = (gram + DMatrix::identity(k, k) * (r / p0)).lu().solve(&rhs).unwrap();
    let alpha = DVector::from_column_slice(rls.coefficients());
    let rel = (&alpha - &ridge).norm() / ridge.norm();
    assert!(rel < 1e-8, "relative error {rel:e}");
    assert_spd(&rls);
    assert_eq!(rls.stats().accepted, 200);
}

#[test]
fn one_update_is_the_literal_joseph_form() {
    // Reference: the paper's formulas computed directly with nalgebra, from a
    // seeded random SPD covariance and forgetting below the trace bound; the
    // sizes cover the specialised kernels (n = 6) and the generic one.
    for (k, n) in [(5, 3), (3, 6), (8, 6), (16, 6), (2, 7), (1, 1), (7, 2), (15, 4)] {
        let gamma = 0.9;
        let mut rng = rng(2 + k as u64);
        let mut cfg = config(n, gamma, 1.0, 0.0);
        cfg.measurement_noise = (0..n).map(|_| rng.random_range(0.01..0.05)).collect();
        cfg.max_covariance_trace = Some(1e6);
        let mut rls = Rls::new(k, n, cfg.clone()).unwrap();
        let b = DMatrix::from_fn(k, k, |_, _| rng.random_range(-1.0..1.0));
        let p = &b * b.transpose() + DMatrix::identity(k, k) * 0.1;
        let alpha0: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
        let p_rows: Vec<f64> = p.transpose().as_slice().to_vec(); // row-major
        rls.seed(&alpha0, &p_rows).unwrap();
        let phi = random_phi(&mut rng, k, n);
        let y: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let out = rls.update(&phi, &y).unwrap();

        let phi_m = DMatrix::from_row_slice(n, k, &phi);
        let r_m = DMatrix::from_diagonal(&DVector::from_vec(cfg.measurement_noise.clone()));
        let p_pred = &p / gamma;
        let s = &phi_m * &p_pred * phi_m.transpose() + &r_m;
        let s_inv = s.try_inverse().unwrap();
        let gain = &p_pred * phi_m.transpose() * &s_inv;
        let a0 = DVector::from_vec(alpha0);
        let innovation = DVector::from_vec(y) - &phi_m * &a0;
        let nis = (innovation.transpose() * &s_inv * &innovation)[(0, 0)];
        let alpha = &a0 + &gain * innovation;
        let i_kphi = DMatrix::identity(k, k) - &gain * &phi_m;
        let joseph = &i_kphi * &p_pred * i_kphi.transpose() + &gain * &r_m * gain.transpose();
        let joseph_rows: Vec<f64> = joseph.transpose().as_slice().to_vec();
        let scale = joseph.amax();
        assert!(max_abs_diff(rls.coefficients(), alpha.as_slice()) < 1e-10, "k {k} n {n}");
        assert!(max_abs_diff(rls.covariance(), &joseph_rows) < 1e-12 * scale.max(1.0), "k {k} n {n}");
        assert!((out.nis() - nis).abs() < 1e-9 * nis.max(1.0), "k {k} n {n}");
        assert_spd(&rls);
    }
}

#[test]
fn forgetting_tracks_a_switch_in_alpha() {
    // After a switch the old data keep weight gamma^60 ~ 1.8e-3, so the error
    // is about 1.8e-3 |alpha_2 - alpha_1|; the switch here has |.| = 0.4.
    let (k, n) = (8, 6);
    let mut rng = rng(3);
    let alpha1: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
    let dir: Vec<f64> = (0..k).map(|_| gaussian(&mut rng)).collect();
    let norm = dir.iter().map(|d| d * d).sum::<f64>().sqrt();
    let alpha2: Vec<f64> = alpha1.iter().zip(&dir).map(|(a, d)| a + 0.4 * d / norm).collect();
    let noise = 1e-4;
    let mut cfg = config(n, 0.9, 1.0, noise * noise);
    cfg.max_covariance_trace = Some(1e3);
    let mut rls = Rls::new(k, n, cfg.clone()).unwrap();
    let mut still = Rls::new(k, n, RlsConfig { forgetting: 1.0, ..cfg }).unwrap();
    for t in 0..120 {
        let truth = if t < 60 { &alpha1 } else { &alpha2 };
        let phi = random_phi(&mut rng, k, n);
        let y = measure(&mut rng, &phi, truth, noise);
        rls.update(&phi, &y).unwrap();
        still.update(&phi, &y).unwrap();
        if t == 59 {
            assert!(max_abs_diff(rls.coefficients(), &alpha1) < 1e-4);
        }
    }
    let err = max_abs_diff(rls.coefficients(), &alpha2);
    let err_still = max_abs_diff(still.coefficients(), &alpha2);
    assert!(err < 1e-3, "error after the switch {err:e}");
    assert!(err_still > 0.05, "without forgetting {err_still:e}");
    assert_spd(&rls);
}

#[test]
fn nis_is_chi_square_when_the_model_holds() {
    // alpha ~ N(0, p0 I), gamma = 1, matched R: every innovation is N(0, S).
    let (k, n, p0, r) = (4, 6, 1.0, 0.01);
    let mut rng = rng(4);
    let mut total = 0.0;
    let runs = 200;
    let per_run = 20;
    for _ in 0..runs {
        let truth: Vec<f64> = (0..k).map(|_| p0 * gaussian(&mut rng)).collect();
        let mut rls = Rls::new(k, n, config(n, 1.0, p0, r)).unwrap();
        for _ in 0..per_run {
            let phi = random_phi(&mut rng, k, n);
            let y = measure(&mut rng, &phi, &truth, r.sqrt());
            total += rls.update(&phi, &y).unwrap().nis();
        }
        assert!(rls.stats().mean_nis.is_finite());
    }
    // Mean of 4000 chi2(6) draws: 6 +- 0.055.
    let mean = total / f64::from(runs * per_run);
    assert!((mean - n as f64).abs() < 0.3, "mean NIS {mean}");
}

#[test]
fn gate_rejects_an_outlier_and_opens_after_a_run_of_rejections() {
    let (k, n, noise) = (8, 6, 1e-2);
    let mut rng = rng(5);
    let truth: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut cfg = config(n, 0.95, 1.0, noise * noise);
    cfg.gate_probability = Some(0.999);
    let mut rls = Rls::new(k, n, cfg).unwrap();
    let threshold = rls.gate_threshold().unwrap();
    assert!((threshold - chi_square_quantile(0.999, n)).abs() < 1e-12);
    for _ in 0..50 {
        let phi = random_phi(&mut rng, k, n);
        let y = measure(&mut rng, &phi, &truth, noise);
        rls.update(&phi, &y).unwrap();
    }
    let before = (bits(rls.coefficients()), bits(rls.covariance()));
    let accepted = rls.stats().accepted;

    // One huge outlier: rejected, nothing changes.
    let phi = random_phi(&mut rng, k, n);
    let mut y = measure(&mut rng, &phi, &truth, noise);
    y[2] += 100.0;
    let out = rls.update(&phi, &y).unwrap();
    assert!(matches!(out, Update::Gated { nis } if nis > threshold), "{out:?}");
    assert!(!out.is_committed());
    assert_eq!((bits(rls.coefficients()), bits(rls.covariance())), before);
    assert_eq!(rls.stats().gated, 1);
    assert_eq!(rls.stats().last_nis, out.nis());

    // Clean data pass again.
    let phi = random_phi(&mut rng, k, n);
    let y = measure(&mut rng, &phi, &truth, noise);
    assert!(matches!(rls.update(&phi, &y).unwrap(), Update::Accepted { .. }));
    assert_eq!(rls.stats().accepted, accepted + 1);

    // A regime change: 5 rejections in a row, then the gate opens and stays
    // open until a sample passes it; afterwards the new alpha is tracked.
    let shifted: Vec<f64> = truth.iter().map(|a| a + 1.0).collect();
    let mut outcomes = Vec::new();
    for _ in 0..200 {
        let phi = random_phi(&mut rng, k, n);
        let y = measure(&mut rng, &phi, &shifted, noise);
        outcomes.push(rls.update(&phi, &y).unwrap());
    }
    assert!(outcomes[..5].iter().all(|u| matches!(u, Update::Gated { .. })));
    assert!(matches!(outcomes[5], Update::GateOverridden { .. }));
    let first_pass = outcomes.iter().position(|u| matches!(u, Update::Accepted { .. })).unwrap();
    assert!(outcomes[5..first_pass].iter().all(|u| matches!(u, Update::GateOverridden { .. })));
    let stats = rls.stats();
    assert_eq!(stats.gated, 6 + outcomes[first_pass..].iter().filter(|u| !u.is_committed()).count() as u64);
    assert!(stats.gate_overrides >= 1);
    assert!(max_abs_diff(rls.coefficients(), &shifted) < 1e-2);
    assert_spd(&rls);
}

/// Covariance resetting on a regime change forgets the old regime at once
/// and re-learns from the gated run: right after the switch it is at the new
/// alpha, far closer than plain forgetting, and it resets exactly once.
#[test]
fn regime_change_resets_covariance_and_adapts_faster() {
    let (k, n, noise) = (4, 2, 1e-3);
    let mut rng = rng(9);
    let truth: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
    let shifted: Vec<f64> = truth.iter().map(|a| a + 2.0).collect();
    let make = |reset: bool| {
        let mut cfg = config(n, 0.95, 1.0, noise * noise);
        cfg.gate_probability = Some(0.999);
        cfg.reset_covariance_on_regime_change = reset;
        Rls::new(k, n, cfg).unwrap()
    };
    let (mut with_reset, mut without) = (make(true), make(false));
    let samples: Vec<(Vec<f64>, Vec<f64>)> = (0..400)
        .map(|i| {
            let phi = random_phi(&mut rng, k, n);
            let y = measure(&mut rng, &phi, if i < 200 { &truth } else { &shifted }, noise);
            (phi, y)
        })
        .collect();
    let mut trace_before_switch = 0.0;
    for (i, (phi, y)) in samples.iter().enumerate() {
        if i == 200 {
            trace_before_switch = with_reset.covariance_trace();
        }
        let out = with_reset.update(phi, y).unwrap();
        without.update(phi, y).unwrap();
        if i == 205 {
            assert!(matches!(out, Update::GateOverridden { .. }), "{out:?}");
            // Re-identified at once from the buffered run of gated samples.
            let err = max_abs_diff(with_reset.coefficients(), &shifted);
            assert!(err < 1e-2, "right after the regime change: {err}");
            assert!(with_reset.covariance_trace() < trace_before_switch * 100.0);
        }
        if i == 215 {
            let (a, b) = (max_abs_diff(with_reset.coefficients(), &shifted), max_abs_diff(without.coefficients(), &shifted));
            assert!(a < 1e-2 && a < 0.1 * b, "after 15 samples: with reset {a}, without {b}");
        }
    }
    assert_eq!(with_reset.stats().regime_changes, 1);
    // Without the reset the slowly-fading old regime keeps tripping the gate.
    assert!(without.stats().regime_changes > 1);
    assert_spd(&with_reset);
}

#[test]
fn no_wind_up_without_excitation() {
    let (k, n) = (8, 6);
    for scale in [0.0, 1e-9] {
        let mut rls = Rls::new(k, n, RlsConfig::new(n)).unwrap();
        let bound = rls.trace_bound();
        assert_eq!(bound, 8.0);
        let mut rng = rng(6);
        for _ in 0..10_000 {
            let phi: Vec<f64> = random_phi(&mut rng, k, n).iter().map(|v| v * scale).collect();
            let y: Vec<f64> = (0..n).map(|_| 1e-2 * gaussian(&mut rng)).collect();
            rls.update(&phi, &y).unwrap();
        }
        assert!(rls.covariance_trace() <= bound, "scale {scale}");
        assert_eq!(rls.stats().forgetting_skipped, 10_000);
        assert_spd(&rls);
    }
}

#[test]
fn forgetting_inflates_up_to_the_trace_bound_only() {
    let (k, n) = (4, 2);
    let mut cfg = RlsConfig::new(n);
    cfg.min_excitation = 0.0; // forget even on Phi = 0
    cfg.max_covariance_trace = Some(2.0);
    let mut rls = Rls::new(k, n, cfg).unwrap();
    let p: Vec<f64> = (0..k * k).map(|i| if i % (k + 1) == 0 { 0.01 } else { 0.0 }).collect();
    rls.seed(&[0.0; 4], &p).unwrap();
    let mut last = rls.covariance_trace();
    for _ in 0..500 {
        rls.update(&[0.0; 8], &[0.1, -0.1]).unwrap();
        let trace = rls.covariance_trace();
        assert!(trace >= last && trace <= 2.0 * (1.0 + 1e-12), "{trace}");
        last = trace;
    }
    assert!((last - 2.0).abs() < 1e-12);

    // Persistent excitation in one direction only: the unexcited directions
    // grow, but the trace stays bounded and P stays SPD.
    let mut rls = Rls::new(k, n, RlsConfig::new(n)).unwrap();
    let phi = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..10_000 {
        rls.update(&phi, &[0.5, 0.0]).unwrap();
        assert!(rls.covariance_trace() <= 4.0 * (1.0 + 1e-12));
    }
    assert_spd(&rls);
    assert!((rls.coefficients()[0] - 0.5).abs() < 1e-6);
}

#[test]
fn invalid_input_changes_nothing() {
    let (k, n) = (3, 2);
    let mut rng = rng(7);
    let mut rls = Rls::new(k, n, RlsConfig::new(n)).unwrap();
    for _ in 0..5 {
        let phi = random_phi(&mut rng, k, n);
        rls.update(&phi, &[0.1, 0.2]).unwrap();
    }
    let before = (bits(rls.coefficients()), bits(rls.covariance()));
    let stats = *rls.stats();
    let good = random_phi(&mut rng, k, n);
    let mut nan_phi = good.clone();
    nan_phi[4] = f64::NAN;
    let cases: Vec<(Vec<f64>, Vec<f64>, RlsError)> = vec![
        (good[..5].to_vec(), vec![0.0, 0.0], RlsError::DimensionMismatch { what: "phi", expected: 6, got: 5 }),
        (good.clone(), vec![0.0; 3], RlsError::DimensionMismatch { what: "y", expected: 2, got: 3 }),
        (nan_phi, vec![0.0, 0.0], RlsError::NonFinite { what: "phi", index: 4 }),
        (good.clone(), vec![0.0, f64::INFINITY], RlsError::NonFinite { what: "y", index: 1 }),
    ];
    let count = cases.len() as u64;
    for (phi, y, expected) in cases {
        let err = rls.update(&phi, &y).unwrap_err();
        assert_eq!(err, expected);
        let (RlsError::DimensionMismatch { what, .. } | RlsError::NonFinite { what, .. }) = err else { unreachable!() };
        assert!(err.to_string().starts_with(what), "{err}");
    }
    assert_eq!((bits(rls.coefficients()), bits(rls.covariance())), before);
    assert_eq!(rls.stats().rejected_invalid, stats.rejected_invalid + count);
    assert_eq!(rls.stats().accepted, stats.accepted);
    assert_eq!(rls.stats().last_nis.to_bits(), stats.last_nis.to_bits());
}

#[test]
fn numeric_failure_is_reported_and_not_committed() {
    let (k, n) = (3, 2);
    let mut rls = Rls::new(k, n, RlsConfig::new(n)).unwrap();
    rls.update(&[1.0, 0.0, 0.5, 0.0, 1.0, 0.2], &[0.3, 0.1]).unwrap();
    let before = (bits(rls.coefficients()), bits(rls.covariance()));
    // Finite input whose S overflows.
    let err = rls.update(&[1e200; 6], &[0.0, 0.0]).unwrap_err();
    assert!(matches!(err, RlsError::NumericFailure(_)), "{err:?}");
    assert_eq!((bits(rls.coefficients()), bits(rls.covariance())), before);
    assert_eq!(rls.stats().numeric_failures, 1);
    assert_eq!(rls.stats().rejected_invalid, 0);
    assert_spd(&rls);
}

#[test]
fn seed_validates_and_leaves_state_untouched_on_error() {
    let k = 3;
    let mut rls = Rls::new(k, 2, RlsConfig::new(2)).unwrap();
    rls.update(&[1.0, 0.0, 0.5, 0.0, 1.0, 0.2], &[0.3, 0.1]).unwrap();
    let before = (bits(rls.coefficients()), bits(rls.covariance()));
    let alpha = [0.1, 0.2, 0.3];
    let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let indefinite = [1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let asymmetric = [1.0, 0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let mut nan = eye;
    nan[4] = f64::NAN;
    let cases: Vec<(&[f64], &[f64], RlsError)> = vec![
        (&alpha, &indefinite, RlsError::NotPositiveDefinite("covariance")),
        (&alpha, &[0.0; 9], RlsError::NotPositiveDefinite("covariance")),
        (&alpha, &asymmetric, RlsError::NotSymmetric { what: "covariance", row: 0, col: 1, difference: 0.1 }),
        (&alpha, &nan, RlsError::NonFinite { what: "covariance", index: 4 }),
        (&[0.1, f64::NAN, 0.3], &eye, RlsError::NonFinite { what: "alpha", index: 1 }),
        (&alpha, &eye[..8], RlsError::DimensionMismatch { what: "covariance", expected: 9, got: 8 }),
        (&alpha[..2], &eye, RlsError::DimensionMismatch { what: "alpha", expected: 3, got: 2 }),
    ];
    for (a, p, expected) in cases {
        assert_eq!(rls.seed(a, p).unwrap_err(), expected);
        assert_eq!((bits(rls.coefficients()), bits(rls.covariance())), before);
    }

    // Within tolerance the seed is accepted and symmetrised.
    let mut nearly = [2.0, 0.5, 0.0, 0.5, 2.0, 0.1, 0.0, 0.1, 2.0];
    nearly[1] += 1e-12;
    rls.seed(&alpha, &nearly).unwrap();
    assert_eq!(rls.coefficients(), &alpha);
    assert!(max_abs_diff(rls.covariance(), &nearly) < 1e-11);
    assert_spd(&rls);
}

#[test]
fn reset_restores_the_prior_and_keeps_counters() {
    let (k, n) = (4, 3);
    let mut rng = rng(8);
    let mut cfg = RlsConfig::new(n);
    cfg.initial_covariance = 2.0;
    let mut rls = Rls::new(k, n, cfg).unwrap();
    for _ in 0..10 {
        let phi = random_phi(&mut rng, k, n);
        rls.update(&phi, &[0.1, 0.2, 0.3]).unwrap();
    }
    let _ = rls.update(&[f64::NAN; 12], &[0.0; 3]);
    rls.reset();
    assert_eq!(rls.coefficients(), &[0.0; 4]);
    let p0: Vec<f64> = (0..16).map(|i| if i % 5 == 0 { 2.0 } else { 0.0 }).collect();
    assert_eq!(rls.covariance(), p0.as_slice());
    let stats = rls.stats();
    assert_eq!((stats.accepted, stats.rejected_invalid, stats.resets), (10, 1, 1));
}

/// A covariance reset keeps alpha and restores P_0, so the samples after it
/// move alpha as the first ones did: after a switch, 5 samples bring the
/// reset estimator closer to the new coefficients than the one that kept
/// its confident P (no gate here: the reset is the caller's, e.g. on a
/// labelled terrain change).
#[test]
fn a_covariance_reset_keeps_alpha_and_relearns_at_the_first_rate() {
    let (k, n, noise) = (4, 2, 1e-3);
    let mut rng = rng(12);
    let truth: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
    let shifted: Vec<f64> = truth.iter().map(|a| a - 1.5).collect();
    let mut kept = Rls::new(k, n, config(n, 0.95, 2.0, noise * noise)).unwrap();
    for _ in 0..200 {
        let phi = random_phi(&mut rng, k, n);
        kept.update(&phi, &measure(&mut rng, &phi, &truth, noise)).unwrap();
    }
    let mut reset = kept.clone();
    let learned = reset.coefficients().to_vec();
    reset.reset_covariance();
    assert_eq!(reset.coefficients(), learned.as_slice());
    let p0: Vec<f64> = (0..k * k).map(|i| if i % (k + 1) == 0 { 2.0 } else { 0.0 }).collect();
    assert_eq!(reset.covariance(), p0.as_slice());
    assert_eq!((reset.stats().covariance_resets, reset.stats().resets, reset.stats().accepted), (1, 0, 200));
    for _ in 0..5 {
        let phi = random_phi(&mut rng, k, n);
        let y = measure(&mut rng, &phi, &shifted, noise);
        reset.update(&phi, &y).unwrap();
        kept.update(&phi, &y).unwrap();
    }
    let (a, b) = (max_abs_diff(reset.coefficients(), &shifted), max_abs_diff(kept.coefficients(), &shifted));
    assert!(a < 0.05 && a < 0.5 * b, "5 samples after the switch: reset {a}, kept {b}");
    assert_spd(&reset);
}

#[test]
fn constructor_checks_config_and_dimensions() {
    let err = Rls::new(8, 6, RlsConfig::new(5)).unwrap_err();
    assert!(err.to_string().contains("measurement_noise"), "{err}");
    let err = Rls::new(8, 6, RlsConfig { forgetting: 1.2, ..RlsConfig::new(6) }).unwrap_err();
    assert_eq!(err.to_string(), "invalid RLS config: forgetting must be in (0, 1], got 1.2");
    let rls = Rls::new(3, 6, RlsConfig::new(6)).unwrap();
    assert_eq!((rls.num_coefficients(), rls.measurement_dim()), (3, 6));
    assert_eq!(rls.gate_threshold(), None);
    assert_eq!(rls.config(), &RlsConfig::new(6));
    assert!(format!("{rls:?}").starts_with("Rls {"));
}
