//! Least squares over a whole terrain segment, with a covariance that says
//! what the data really pin down: what a robot reports to the fleet.
//!
//! # Why not RLS's own P
//!
//! The online estimator forgets (gamma = 0.95, about 2 s of data) and its P
//! assumes that R is the whole error. Neither holds for a report: a terrain
//! segment is one regime, so all of it is evidence; and the function
//! encoder is an approximation, so the coefficients that fit best depend on
//! how the robot was driven (turning, braking, speed). Two robots that
//! drive the same ice differently get coefficients that differ by more than
//! their noise-only covariances allow; the registry then refuses honest
//! reports as inconsistent (seen in the compose fleet: 2 of 46 accepted on
//! ice).
//!
//! # Model
//!
//! The segment's estimate is the generalised least-squares fit over all its
//! transitions, `alpha = A^-1 b` with `A = sum Phi^T R^-1 Phi` and
//! `b = sum Phi^T R^-1 y`. Its noise-only covariance is `A^-1`. The data are
//! cut into consecutive blocks of `block_len` transitions; each block's own
//! fit `alpha_b = A_b^-1 b_b` differs from `alpha` by
//! `Cov(alpha_b - alpha) = A_b^-1 - A^-1` if the model and R were right, so
//!
//! ```text
//! c = max(1, sum_b d_b^2 / (B k)),   d_b^2 = (alpha_b - alpha)^T (A_b^-1 - A^-1)^-1 (alpha_b - alpha)
//! ```
//!
//! is 1 in expectation when they are, and measures by how much the fitted
//! coefficients really move with the data when they are not (model error,
//! excitation, a wrong R). A manoeuvre outlasts a block, so consecutive
//! blocks deviate alike; their lag-one correlation `rho` (weighted by `A`)
//! multiplies `c` by `(1 + rho) / (1 - rho)`, the batch-means correction
//! for an AR(1) series. The report's covariance is `c A^-1`: a
//! cross-validation of the estimate on the robot's own driving, out of
//! sample block by block. One scale for all directions keeps it stable with
//! few blocks (B k degrees of freedom instead of a k x k scatter from B
//! blocks). What it cannot see is a difference the robot never drove into
//! (another robot's driving style, payload): the fleet evaluation measures
//! that against other robots' estimates (`grip eval fleet`).

use crate::linalg::{cholesky_in_place, cholesky_solve_rows};
use crate::RlsError;

/// Blocks kept for the calibration; the oldest are dropped beyond this (a
/// long segment's calibration then rests on its last few minutes).
pub const MAX_BLOCKS: usize = 256;

/// The block correlation used is at most this (it multiplies the
/// covariance by at most (1 + rho) / (1 - rho) = 19).
pub const MAX_BLOCK_CORRELATION: f64 = 0.9;

/// Normal equations `A = sum Phi^T R^-1 Phi`, `b = sum Phi^T R^-1 y`.
#[derive(Clone, Debug, PartialEq)]
struct Normal {
    a: Vec<f64>,
    b: Vec<f64>,
}

impl Normal {
    fn zeros(k: usize) -> Self {
        Normal { a: vec![0.0; k * k], b: vec![0.0; k] }
    }
    fn clear(&mut self) {
        self.a.iter_mut().for_each(|v| *v = 0.0);
        self.b.iter_mut().for_each(|v| *v = 0.0);
    }
}

/// `m^-1` of a symmetric positive definite `k x k` matrix, or `None`.
fn spd_inverse(m: &[f64], k: usize) -> Option<Vec<f64>> {
    let mut l = m.to_vec();
    let mut inv_diag = vec![0.0; k];
    if !cholesky_in_place(&mut l, &mut inv_diag, k) {
        return None;
    }
    let mut x = vec![0.0; k * k];
    for i in 0..k {
        x[i * k + i] = 1.0;
    }
    cholesky_solve_rows(&l, &inv_diag, &mut x, k, k);
    // Symmetric by construction up to rounding; make it exact.
    for i in 0..k {
        for j in i + 1..k {
            let v = 0.5 * (x[i * k + j] + x[j * k + i]);
            x[i * k + j] = v;
            x[j * k + i] = v;
        }
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

fn mat_vec(m: &[f64], v: &[f64], k: usize) -> Vec<f64> {
    (0..k).map(|i| (0..k).map(|j| m[i * k + j] * v[j]).sum()).collect()
}

/// A segment's estimate for the registry.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentEstimate {
    /// The fitted coefficients `A^-1 b`, length `k`.
    pub alpha: Vec<f64>,
    /// Row-major `k x k`: `inflation * A^-1`.
    pub covariance: Vec<f64>,
    /// `c` of the module docs times the block-correlation factor (>= 1).
    pub inflation: f64,
    /// Blocks the calibration used.
    pub blocks: usize,
    /// Transitions behind the estimate.
    pub samples: u64,
}

/// Accumulates one segment's transitions (see the module docs).
#[derive(Clone, Debug)]
pub struct SegmentFit {
    k: usize,
    n: usize,
    r_inv: Vec<f64>,
    block_len: u32,
    whole: Normal,
    block: Normal,
    block_samples: u32,
    blocks: std::collections::VecDeque<Normal>,
    samples: u64,
}

impl SegmentFit {
    /// `k` coefficients, measurements of `measurement_noise.len()` values
    /// with those variances, calibration blocks of `block_len` transitions.
    pub fn new(k: usize, measurement_noise: &[f64], block_len: u32) -> Result<Self, RlsError> {
        if k == 0 {
            return Err(RlsError::InvalidConfig("a segment fit needs k >= 1".into()));
        }
        if block_len == 0 {
            return Err(RlsError::InvalidConfig("block_len must be >= 1".into()));
        }
        if let Some(i) = measurement_noise.iter().position(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(RlsError::InvalidConfig(format!("measurement_noise[{i}] must be finite and > 0")));
        }
        if measurement_noise.is_empty() {
            return Err(RlsError::InvalidConfig("measurement_noise is empty".into()));
        }
        Ok(SegmentFit {
            k,
            n: measurement_noise.len(),
            r_inv: measurement_noise.iter().map(|r| 1.0 / r).collect(),
            block_len,
            whole: Normal::zeros(k),
            block: Normal::zeros(k),
            block_samples: 0,
            blocks: Default::default(),
            samples: 0,
        })
    }

    /// Forgets everything: a new segment (or a regime change inside one).
    pub fn reset(&mut self) {
        self.whole.clear();
        self.block.clear();
        self.block_samples = 0;
        self.blocks.clear();
        self.samples = 0;
    }

    /// Transitions pushed since construction or the last `reset`.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Adds one transition: `phi` row-major `n x k`, `y` of length `n`.
    /// Refused (nothing changes) on a wrong length or a non-finite value.
    pub fn push(&mut self, phi: &[f64], y: &[f64]) -> Result<(), RlsError> {
        let (k, n) = (self.k, self.n);
        if phi.len() != n * k {
            return Err(RlsError::DimensionMismatch { what: "phi", expected: n * k, got: phi.len() });
        }
        if y.len() != n {
            return Err(RlsError::DimensionMismatch { what: "y", expected: n, got: y.len() });
        }
        if let Some(index) = phi.iter().position(|v| !v.is_finite()) {
            return Err(RlsError::NonFinite { what: "phi", index });
        }
        if let Some(index) = y.iter().position(|v| !v.is_finite()) {
            return Err(RlsError::NonFinite { what: "y", index });
        }
        for normal in [&mut self.whole, &mut self.block] {
            for (row, (yi, ri)) in phi.chunks_exact(k).zip(y.iter().zip(&self.r_inv)) {
                for i in 0..k {
                    let wi = row[i] * ri;
                    normal.b[i] += wi * yi;
                    for j in 0..k {
                        normal.a[i * k + j] += wi * row[j];
                    }
                }
            }
        }
        self.samples += 1;
        self.block_samples += 1;
        if self.block_samples == self.block_len {
            if self.blocks.len() == MAX_BLOCKS {
                self.blocks.pop_front();
            }
            self.blocks.push_back(self.block.clone());
            self.block.clear();
            self.block_samples = 0;
        }
        Ok(())
    }

    /// The segment's estimate, or `None` while the data do not determine
    /// alpha or fewer than two blocks can check it.
    pub fn estimate(&self) -> Option<SegmentEstimate> {
        let k = self.k;
        let base = spd_inverse(&self.whole.a, k)?;
        let alpha = mat_vec(&base, &self.whole.b, k);
        let (mut d2_sum, mut used) = (0.0, 0usize);
        // Deviations of consecutive blocks, for their correlation.
        let (mut lag0, mut lag1) = (0.0, 0.0);
        let mut previous: Option<Vec<f64>> = None;
        for block in &self.blocks {
            let Some(block_cov) = spd_inverse(&block.a, k) else {
                previous = None;
                continue;
            };
            let diff_cov: Vec<f64> = block_cov.iter().zip(&base).map(|(b, a)| b - a).collect();
            let Some(diff_info) = spd_inverse(&diff_cov, k) else {
                previous = None;
                continue;
            };
            let alpha_b = mat_vec(&block_cov, &block.b, k);
            let d: Vec<f64> = alpha_b.iter().zip(&alpha).map(|(b, a)| b - a).collect();
            let d2: f64 = d.iter().zip(mat_vec(&diff_info, &d, k)).map(|(x, y)| x * y).sum();
            if !d2.is_finite() {
                previous = None;
                continue;
            }
            d2_sum += d2;
            used += 1;
            // Weighted by the whole segment's information, so that every
            // coefficient counts on the scale it is known to.
            let weighted = mat_vec(&self.whole.a, &d, k);
            lag0 += d.iter().zip(&weighted).map(|(x, y)| x * y).sum::<f64>();
            if let Some(p) = &previous {
                lag1 += p.iter().zip(&weighted).map(|(x, y)| x * y).sum::<f64>();
            }
            previous = Some(d);
        }
        if used < 2 {
            return None;
        }
        // A manoeuvre lasts longer than a block: consecutive blocks then
        // deviate alike, and the mean of B of them varies as that of fewer
        // independent ones, B (1 - rho) / (1 + rho) for lag-one correlation
        // rho (the batch-means correction for an AR(1) series).
        let rho = if lag0 > 0.0 { (lag1 / lag0).clamp(0.0, MAX_BLOCK_CORRELATION) } else { 0.0 };
        let inflation = (d2_sum / (used * k) as f64).max(1.0) * (1.0 + rho) / (1.0 - rho);
        let covariance: Vec<f64> = base.iter().map(|v| v * inflation).collect();
        if !alpha.iter().chain(&covariance).all(|v| v.is_finite()) {
            return None;
        }
        Some(SegmentEstimate { alpha, covariance, inflation, blocks: used, samples: self.samples })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    const K: usize = 3;
    const N: usize = 2;

    /// A transition's Phi (row-major N x K) with excitation `scale`.
    fn phi(rng: &mut ChaCha8Rng, scale: f64) -> Vec<f64> {
        (0..N * K).map(|_| scale * rng.random_range(-1.0..1.0)).collect()
    }

    fn noise(rng: &mut ChaCha8Rng, sd: f64) -> f64 {
        let z: f64 = StandardNormal.sample(rng);
        sd * z
    }

    fn d2(a: &SegmentEstimate, b: &SegmentEstimate) -> f64 {
        let sum: Vec<f64> = a.covariance.iter().zip(&b.covariance).map(|(x, y)| x + y).collect();
        let info = spd_inverse(&sum, K).unwrap();
        let d: Vec<f64> = a.alpha.iter().zip(&b.alpha).map(|(x, y)| x - y).collect();
        d.iter().zip(mat_vec(&info, &d, K)).map(|(x, y)| x * y).sum()
    }

    #[test]
    fn a_correct_model_is_left_uninflated_and_recovers_alpha() {
        let truth = [0.5, -1.0, 2.0];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut fit = SegmentFit::new(K, &[0.01; N], 10).unwrap();
        for _ in 0..400 {
            let p = phi(&mut rng, 1.0);
            let y: Vec<f64> =
                p.chunks_exact(K).map(|r| r.iter().zip(&truth).map(|(a, b)| a * b).sum::<f64>() + noise(&mut rng, 0.1)).collect();
            fit.push(&p, &y).unwrap();
        }
        let e = fit.estimate().unwrap();
        assert_eq!((e.samples, e.blocks), (400, 40));
        assert!(e.inflation < 1.3, "inflation {} for a correct model", e.inflation);
        for (a, t) in e.alpha.iter().zip(truth) {
            assert!((a - t).abs() < 0.05, "{:?}", e.alpha);
        }
    }

    /// Two robots on the same terrain whose best-fitting coefficients
    /// depend on how they drive (the true increment has a term no basis
    /// spans, correlated with the excitation): with the noise-only
    /// covariance their estimates are far apart in Mahalanobis terms; with
    /// the calibrated one the distances are chi-square-sized.
    #[test]
    fn model_error_is_measured_and_makes_two_robots_consistent() {
        let truth = [0.5, -1.0, 2.0];
        let k_quantile = crate::chi_square_quantile(0.999, K);
        let (mut honest, mut naive) = (0, 0);
        for seed in 0..20u64 {
            let mut estimates = Vec::new();
            let mut uncalibrated = Vec::new();
            for robot in 0..2u64 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed * 10 + robot);
                let mut fit = SegmentFit::new(K, &[0.0001; N], 10).unwrap();
                // Driving is a sequence of manoeuvres (7 transitions each,
                // not aligned with the blocks), each with its own mean
                // excitation; the unmodelled term makes the best-fitting
                // alpha depend on which manoeuvres a robot happened to drive.
                let mut bias = vec![0.0; K];
                for step in 0..300 {
                    if step % 7 == 0 {
                        bias.iter_mut().for_each(|b| *b = rng.random_range(-0.5..0.5));
                    }
                    let p = phi(&mut rng, 1.0);
                    let y: Vec<f64> = p
                        .chunks_exact(K)
                        .map(|r| {
                            let linear: f64 = r.iter().zip(&truth).map(|(a, b)| a * b).sum();
                            let unmodelled: f64 = 0.3 * r.iter().zip(&bias).map(|(a, b)| (a + b).powi(2)).sum::<f64>();
                            linear + unmodelled + noise(&mut rng, 0.01)
                        })
                        .collect();
                    fit.push(&p, &y).unwrap();
                }
                let e = fit.estimate().unwrap();
                assert!(e.inflation > 5.0, "model error not seen: inflation {}", e.inflation);
                uncalibrated.push(SegmentEstimate { covariance: e.covariance.iter().map(|c| c / e.inflation).collect(), ..e.clone() });
                estimates.push(e);
            }
            honest += usize::from(d2(&estimates[0], &estimates[1]) <= k_quantile);
            naive += usize::from(d2(&uncalibrated[0], &uncalibrated[1]) <= k_quantile);
        }
        assert!(honest >= 18, "calibrated: {honest} of 20 pairs consistent");
        assert!(naive <= 10, "noise-only covariance: {naive} of 20 pairs consistent (the test's model error is too small)");
    }

    #[test]
    fn too_little_data_gives_no_estimate_and_bad_input_changes_nothing() {
        let mut fit = SegmentFit::new(K, &[0.01; N], 10).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..15 {
            fit.push(&phi(&mut rng, 1.0), &[0.1, 0.2]).unwrap();
        }
        assert!(fit.estimate().is_none(), "one full block cannot calibrate");
        let before = format!("{fit:?}");
        assert!(matches!(fit.push(&[0.0; 5], &[0.0; 2]), Err(RlsError::DimensionMismatch { what: "phi", .. })));
        assert!(matches!(fit.push(&[0.0; 6], &[0.0; 3]), Err(RlsError::DimensionMismatch { what: "y", .. })));
        assert!(matches!(fit.push(&[f64::NAN; 6], &[0.0; 2]), Err(RlsError::NonFinite { what: "phi", index: 0 })));
        assert!(matches!(fit.push(&[0.0; 6], &[0.0, f64::INFINITY]), Err(RlsError::NonFinite { what: "y", index: 1 })));
        assert_eq!(format!("{fit:?}"), before);
        // Standing still: Phi = 0 determines nothing.
        let mut still = SegmentFit::new(K, &[0.01; N], 10).unwrap();
        for _ in 0..50 {
            still.push(&[0.0; 6], &[0.0; 2]).unwrap();
        }
        assert!(still.estimate().is_none());
        assert!(SegmentFit::new(0, &[0.01], 10).is_err());
        assert!(SegmentFit::new(K, &[0.01, 0.0], 10).is_err());
        assert!(SegmentFit::new(K, &[0.01], 0).is_err());
        fit.reset();
        assert_eq!(fit.samples(), 0);
        assert!(fit.estimate().is_none());
    }
}
