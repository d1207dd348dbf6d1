//! The registry's arithmetic: fusing two estimates by covariance
//! intersection, the consistency gate that decides whether they may be
//! fused at all, and scoring entries against recent data. Pure functions
//! over `nalgebra`; every failure is an error, never a panic.
//!
//! # Why covariance intersection
//!
//! An entry is the registry's belief `(a1, P1)` about one (model, terrain);
//! a contribution `(a2, P2)` is one robot's belief about the same thing. The
//! two are *correlated by an unknown amount*: several robots learn from the
//! same terrain, one robot may send the same segment twice (a retry, a
//! reconnect), and an entry that seeded a robot comes back inside that
//! robot's later contribution. The information-filter sum
//! `P^-1 = P1^-1 + P2^-1` assumes independence, so every repeat of the same
//! data would shrink `P` further and the registry would grow confident
//! without learning anything. Covariance intersection (Julier & Uhlmann,
//! "A non-divergent estimation algorithm in the presence of unknown
//! correlations", ACC 1997) takes a convex combination of the informations,
//!
//! ```text
//! P^-1 = w P1^-1 + (1 - w) P2^-1
//! a    = P (w P1^-1 a1 + (1 - w) P2^-1 a2),      w in [0, 1],
//! ```
//!
//! which is consistent (never over-confident) for *any* cross-correlation.
//! Fusing an estimate with itself returns it unchanged, and the fused trace
//! is never above the smaller of the two. `w` is chosen to minimise
//! `trace(P)`; `tr(X^-1)` is convex on positive definite `X` and `X(w)` is
//! affine, so a golden-section search finds the global minimum.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use thiserror::Error;

/// Why a fusion function refused its inputs.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FusionError {
    #[error("{what} has {got} elements, expected {expected}")]
    DimensionMismatch { what: &'static str, expected: usize, got: usize },
    #[error("{0} is empty")]
    Empty(&'static str),
    #[error("{0} contains a non-finite number")]
    NotFinite(&'static str),
    #[error("{0} is not symmetric")]
    NotSymmetric(&'static str),
    #[error("{0} is not positive definite")]
    NotPositiveDefinite(&'static str),
    #[error("gate probability {0} is outside (0, 1)")]
    BadProbability(f64),
}

/// A coefficient vector and its covariance, checked: `k >= 1`, finite,
/// symmetric, positive definite.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    alpha: DVector<f64>,
    cov: DMatrix<f64>,
}

impl Estimate {
    /// From `alpha` (k) and a row-major `k x k` covariance.
    pub fn new(alpha: &[f64], covariance: &[f64]) -> Result<Self, FusionError> {
        let k = alpha.len();
        if k == 0 {
            return Err(FusionError::Empty("alpha"));
        }
        if covariance.len() != k * k {
            return Err(FusionError::DimensionMismatch { what: "covariance", expected: k * k, got: covariance.len() });
        }
        if !alpha.iter().all(|x| x.is_finite()) {
            return Err(FusionError::NotFinite("alpha"));
        }
        if !covariance.iter().all(|x| x.is_finite()) {
            return Err(FusionError::NotFinite("covariance"));
        }
        let cov = DMatrix::from_row_slice(k, k, covariance);
        let asym = (&cov - cov.transpose()).amax();
        if asym > 1e-9 * (1.0 + cov.amax()) {
            return Err(FusionError::NotSymmetric("covariance"));
        }
        let cov = symmetric(cov);
        if Cholesky::new(cov.clone()).is_none() {
            return Err(FusionError::NotPositiveDefinite("covariance"));
        }
        Ok(Estimate { alpha: DVector::from_column_slice(alpha), cov })
    }

    pub fn k(&self) -> usize {
        self.alpha.len()
    }
    pub fn alpha(&self) -> &[f64] {
        self.alpha.as_slice()
    }
    /// Row-major `k x k` (the wire layout).
    pub fn covariance(&self) -> Vec<f64> {
        self.cov.transpose().as_slice().to_vec()
    }
    pub fn trace(&self) -> f64 {
        self.cov.trace()
    }

    /// Smallest and largest eigenvalue of the covariance.
    pub fn eigenvalue_range(&self) -> (f64, f64) {
        let eig = nalgebra::SymmetricEigen::new(self.cov.clone()).eigenvalues;
        (eig.min(), eig.max())
    }
}

/// Result of [`covariance_intersection`].
#[derive(Clone, Debug, PartialEq)]
pub struct Fused {
    pub estimate: Estimate,
    /// Weight of the first estimate (the entry).
    pub weight: f64,
}

/// Consistency of two estimates of the same quantity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gate {
    /// `(a1 - a2)^T (P1 + P2)^-1 (a1 - a2)`.
    pub d2: f64,
    /// The chi-square quantile (k degrees of freedom) `d2` is compared with.
    pub threshold: f64,
}

impl Gate {
    pub fn consistent(&self) -> bool {
        self.d2 <= self.threshold
    }
}

fn symmetric(m: DMatrix<f64>) -> DMatrix<f64> {
    (&m + m.transpose()) * 0.5
}

fn cholesky(m: DMatrix<f64>, what: &'static str) -> Result<Cholesky<f64, Dyn>, FusionError> {
    Cholesky::new(m).ok_or(FusionError::NotPositiveDefinite(what))
}

fn same_k(a: &Estimate, b: &Estimate) -> Result<usize, FusionError> {
    if a.k() == b.k() {
        Ok(a.k())
    } else {
        Err(FusionError::DimensionMismatch { what: "alpha", expected: a.k(), got: b.k() })
    }
}

/// Covariance intersection of `entry` with `contribution`, `w` minimising
/// the fused trace (see the module docs).
pub fn covariance_intersection(entry: &Estimate, contribution: &Estimate) -> Result<Fused, FusionError> {
    same_k(entry, contribution)?;
    let info1 = symmetric(cholesky(entry.cov.clone(), "entry covariance")?.inverse());
    let info2 = symmetric(cholesky(contribution.cov.clone(), "contribution covariance")?.inverse());
    let combine = |w: f64| -> Result<(Cholesky<f64, Dyn>, f64), FusionError> {
        let info = symmetric(&info1 * w + &info2 * (1.0 - w));
        let chol = cholesky(info, "fused information")?;
        let trace = chol.inverse().trace();
        if trace.is_finite() {
            Ok((chol, trace))
        } else {
            Err(FusionError::NotFinite("fused covariance"))
        }
    };
    let w = golden_section_min(|w| combine(w).map(|(_, t)| t), 0.0, 1.0, 48)?;
    // The ends are the inputs themselves: never return worse than either.
    let mut best = (w, combine(w)?.1);
    for end in [0.0, 1.0] {
        let t = combine(end)?.1;
        if t < best.1 {
            best = (end, t);
        }
    }
    let w = best.0;
    let (chol, _) = combine(w)?;
    let rhs = &info1 * &entry.alpha * w + &info2 * &contribution.alpha * (1.0 - w);
    let alpha = chol.solve(&rhs);
    let cov = symmetric(chol.inverse());
    if !alpha.iter().chain(cov.iter()).all(|x| x.is_finite()) {
        return Err(FusionError::NotFinite("fused estimate"));
    }
    cholesky(cov.clone(), "fused covariance")?;
    Ok(Fused { estimate: Estimate { alpha, cov }, weight: w })
}

/// Minimiser of a unimodal `f` on `[lo, hi]` after `iterations` shrinks.
fn golden_section_min<F>(f: F, lo: f64, hi: f64, iterations: usize) -> Result<f64, FusionError>
where
    F: Fn(f64) -> Result<f64, FusionError>,
{
    let inv_phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (lo, hi);
    let mut c = b - inv_phi * (b - a);
    let mut d = a + inv_phi * (b - a);
    let (mut fc, mut fd) = (f(c)?, f(d)?);
    for _ in 0..iterations {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - inv_phi * (b - a);
            fc = f(c)?;
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + inv_phi * (b - a);
            fd = f(d)?;
        }
    }
    Ok((a + b) / 2.0)
}

/// Squared Mahalanobis distance between two estimates under the sum of
/// their covariances, against the chi-square `probability` quantile with
/// `k` degrees of freedom.
pub fn consistency_gate(a: &Estimate, b: &Estimate, probability: f64) -> Result<Gate, FusionError> {
    if !(probability > 0.0 && probability < 1.0) {
        return Err(FusionError::BadProbability(probability));
    }
    let k = same_k(a, b)?;
    let chol = cholesky(symmetric(&a.cov + &b.cov), "summed covariance")?;
    let diff = &a.alpha - &b.alpha;
    let d2 = diff.dot(&chol.solve(&diff));
    if !d2.is_finite() {
        return Err(FusionError::NotFinite("Mahalanobis distance"));
    }
    let threshold = grip_rls::chi_square_quantile(probability, k);
    if !threshold.is_finite() {
        return Err(FusionError::BadProbability(probability));
    }
    Ok(Gate { d2, threshold })
}

/// Mean squared residual `mean((y - Phi alpha)^2)` of `alpha` on rows `phi`
/// (`y.len()` rows, each `alpha.len()` wide, row-major).
pub fn mse(phi: &[f64], y: &[f64], alpha: &[f64]) -> Result<f64, FusionError> {
    let k = alpha.len();
    if k == 0 {
        return Err(FusionError::Empty("alpha"));
    }
    if y.is_empty() {
        return Err(FusionError::Empty("y"));
    }
    if phi.len() != y.len() * k {
        return Err(FusionError::DimensionMismatch { what: "phi", expected: y.len() * k, got: phi.len() });
    }
    let sum: f64 = phi
        .chunks_exact(k)
        .zip(y)
        .map(|(row, yi)| {
            let r = yi - row.iter().zip(alpha).map(|(p, a)| p * a).sum::<f64>();
            r * r
        })
        .sum();
    let mse = sum / y.len() as f64;
    if mse.is_finite() {
        Ok(mse)
    } else {
        Err(FusionError::NotFinite("mean squared residual"))
    }
}

/// Scores every candidate `(name, alpha)` by [`mse`] on `(phi, y)` with
/// `k` coefficients, best (lowest) first. A candidate of another width is
/// an error: one model has one `k`, so a mismatch means the request is wrong.
pub fn rank<'a, T>(
    phi: &[f64],
    y: &[f64],
    k: usize,
    candidates: impl IntoIterator<Item = (T, &'a [f64])>,
) -> Result<Vec<(T, f64)>, FusionError> {
    let mut scored = Vec::new();
    for (tag, alpha) in candidates {
        if alpha.len() != k {
            return Err(FusionError::DimensionMismatch { what: "entry alpha", expected: k, got: alpha.len() });
        }
        scored.push((tag, mse(phi, y, alpha)?));
    }
    scored.sort_by(|a, b| a.1.total_cmp(&b.1));
    Ok(scored)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn est(alpha: &[f64], cov: &[f64]) -> Estimate {
        Estimate::new(alpha, cov).unwrap()
    }

    /// A deterministic SPD matrix family: L L^T + d I with L from a seed.
    fn spd(k: usize, seed: u64, d: f64) -> Vec<f64> {
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut next = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let l = DMatrix::from_fn(k, k, |_, _| next());
        let m = &l * l.transpose() + DMatrix::identity(k, k) * d;
        m.transpose().as_slice().to_vec()
    }

    fn assert_spd(e: &Estimate) {
        let c = e.covariance();
        let k = e.k();
        for i in 0..k {
            for j in 0..k {
                assert_eq!(c[i * k + j], c[j * k + i], "asymmetric at {i},{j}");
            }
        }
        assert!(Cholesky::new(DMatrix::from_row_slice(k, k, &c)).is_some());
    }

    #[test]
    fn fusing_an_estimate_with_itself_returns_it() {
        for (k, seed) in [(1, 1), (3, 2), (8, 3), (16, 4)] {
            let alpha: Vec<f64> = (0..k).map(|i| i as f64 * 0.3 - 1.0).collect();
            let e = est(&alpha, &spd(k, seed, 0.1));
            let f = covariance_intersection(&e, &e).unwrap().estimate;
            for (x, y) in f.alpha().iter().zip(e.alpha()) {
                assert!((x - y).abs() < 1e-9 * (1.0 + y.abs()), "alpha {x} vs {y}");
            }
            for (x, y) in f.covariance().iter().zip(e.covariance()) {
                assert!((x - y).abs() < 1e-9 * (1.0 + y.abs()), "cov {x} vs {y}");
            }
            assert!(f.trace() >= e.trace() * (1.0 - 1e-9), "P shrank: {} < {}", f.trace(), e.trace());
        }
    }

    #[test]
    fn repeated_fusion_of_the_same_contribution_does_not_shrink_p() {
        let a = est(&[1.0, 2.0], &[1.0, 0.2, 0.2, 0.5]);
        let b = est(&[1.1, 1.9], &[0.5, 0.0, 0.0, 2.0]);
        let once = covariance_intersection(&a, &b).unwrap().estimate;
        let mut e = once.clone();
        for _ in 0..20 {
            e = covariance_intersection(&e, &b).unwrap().estimate;
        }
        assert!(e.trace() >= once.trace() * (1.0 - 1e-6) - 1e-12, "{} < {}", e.trace(), once.trace());
    }

    #[test]
    fn fused_trace_is_at_most_the_smaller_and_result_is_spd() {
        for seed in 0..50u64 {
            let k = 1 + (seed as usize % 7);
            let a1: Vec<f64> = (0..k).map(|i| (i as f64 + seed as f64).sin()).collect();
            let a2: Vec<f64> = (0..k).map(|i| (i as f64 * 2.0 + seed as f64).cos()).collect();
            let e1 = est(&a1, &spd(k, seed, 0.01 + seed as f64 * 0.01));
            let e2 = est(&a2, &spd(k, seed + 1000, 0.5));
            let f = covariance_intersection(&e1, &e2).unwrap();
            assert!((0.0..=1.0).contains(&f.weight));
            let min = e1.trace().min(e2.trace());
            assert!(f.estimate.trace() <= min * (1.0 + 1e-12), "seed {seed}: {} > {min}", f.estimate.trace());
            assert_spd(&f.estimate);
        }
    }

    #[test]
    fn a_much_better_contribution_dominates() {
        let entry = est(&[0.0], &[100.0]);
        let good = est(&[1.0], &[0.01]);
        let f = covariance_intersection(&entry, &good).unwrap();
        assert!(f.weight < 1e-6);
        assert!((f.estimate.alpha()[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert_eq!(Estimate::new(&[], &[]), Err(FusionError::Empty("alpha")));
        assert!(matches!(Estimate::new(&[1.0, 2.0], &[1.0]), Err(FusionError::DimensionMismatch { .. })));
        assert_eq!(Estimate::new(&[f64::NAN], &[1.0]), Err(FusionError::NotFinite("alpha")));
        assert_eq!(Estimate::new(&[1.0, 2.0], &[1.0, 0.5, 0.0, 1.0]), Err(FusionError::NotSymmetric("covariance")));
        // Positive diagonal but indefinite.
        assert_eq!(Estimate::new(&[1.0, 2.0], &[1.0, 2.0, 2.0, 1.0]), Err(FusionError::NotPositiveDefinite("covariance")));
        let a = est(&[1.0], &[1.0]);
        let b = est(&[1.0, 2.0], &[1.0, 0.0, 0.0, 1.0]);
        assert!(matches!(covariance_intersection(&a, &b), Err(FusionError::DimensionMismatch { .. })));
        assert!(matches!(consistency_gate(&a, &b, 0.999), Err(FusionError::DimensionMismatch { .. })));
        assert_eq!(consistency_gate(&a, &a, 1.0), Err(FusionError::BadProbability(1.0)));
    }

    #[test]
    fn gate_uses_summed_covariance_and_chi_square_threshold() {
        let a = est(&[0.0, 0.0], &[1.0, 0.0, 0.0, 1.0]);
        let b = est(&[2.0, 0.0], &[1.0, 0.0, 0.0, 1.0]);
        let g = consistency_gate(&a, &b, 0.999).unwrap();
        assert!((g.d2 - 2.0).abs() < 1e-12); // 2^2 / (1 + 1)
        assert!((g.threshold - 13.8155).abs() < 1e-3); // chi2(0.999, 2)
        assert!(g.consistent());
        let far = est(&[10.0, 0.0], &[1.0, 0.0, 0.0, 1.0]);
        let g = consistency_gate(&a, &far, 0.999).unwrap();
        assert!((g.d2 - 50.0).abs() < 1e-9);
        assert!(!g.consistent());
    }

    #[test]
    fn rank_scores_by_mse_best_first() {
        // y = 2 x over x = 1, 2, 3 (k = 1).
        let phi = [1.0, 2.0, 3.0];
        let y = [2.0, 4.0, 6.0];
        let candidates: [(&str, &[f64]); 3] = [("far", &[0.0]), ("exact", &[2.0]), ("near", &[2.1])];
        let ranked = rank(&phi, &y, 1, candidates).unwrap();
        let names: Vec<_> = ranked.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["exact", "near", "far"]);
        assert_eq!(ranked[0].1, 0.0);
        assert!((ranked[1].1 - 0.01 * 14.0 / 3.0).abs() < 1e-12);
        assert!(matches!(rank(&phi, &y, 1, [("x", &[1.0, 2.0][..])]), Err(FusionError::DimensionMismatch { .. })));
        assert!(matches!(mse(&phi[..2], &y, &[1.0]), Err(FusionError::DimensionMismatch { .. })));
        assert_eq!(mse(&[1e200], &[0.0], &[1e200]), Err(FusionError::NotFinite("mean squared residual")));
    }
}
