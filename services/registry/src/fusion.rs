//! The registry's arithmetic: the random-effects mean of robots' reports,
//! the consistency gate that decides whether a report may join it at all,
//! and scoring entries against recent data. Pure functions over `nalgebra`;
//! every failure is an error, never a panic.
//!
//! # Why a random-effects mean
//!
//! Each report is one robot's least-squares fit over one terrain segment of
//! its own driving, so reports of different segments rest on different
//! data; what they share is the terrain, and what scatters them beyond
//! their own covariances is how each robot drove (the function encoder is
//! an approximation). That is the random-effects model of a meta-analysis:
//! report `c` estimates the terrain's coefficients with covariance
//! `P_c + s I`, and the best estimate is the information-weighted mean
//! ([`random_effects_mean`]). Repeats of the same data (a segment reported
//! again as it grows, a resend) would count twice in it; the registry's
//! policy keeps one report per robot segment instead ([`crate::policy`]).
//! Covariance intersection (Julier & Uhlmann, ACC 1997), used before, is
//! safe under any correlation but picks whichever convex weight minimises
//! trace P, which often means taking the newest single report whole: the
//! entry then did not improve as robots contributed.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use thiserror::Error;

/// Why a fusion function refused its inputs.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FusionError {
    /// An input has the wrong length: a covariance that is not `k x k`,
    /// estimates of different `k`, or `phi` rows not as wide as `alpha`.
    #[error("{what} has {got} elements, expected {expected}")]
    DimensionMismatch {
        /// Which input, e.g. `"covariance"` or `"alpha"`.
        what: &'static str,
        /// Elements it should have.
        expected: usize,
        /// Elements it has.
        got: usize,
    },
    /// The named input has no elements (`alpha`, `y`, or no reports at all).
    #[error("{0} is empty")]
    Empty(&'static str),
    /// The named input or result holds a NaN or an infinity (or, for an
    /// extra variance, is negative).
    #[error("{0} contains a non-finite number")]
    NotFinite(&'static str),
    /// The named covariance differs from its transpose by more than
    /// rounding: `1e-9 (1 + max |P_ij|)`.
    #[error("{0} is not symmetric")]
    NotSymmetric(&'static str),
    /// The named matrix has no Cholesky factor, so it cannot be a
    /// covariance (or inverted as one).
    #[error("{0} is not positive definite")]
    NotPositiveDefinite(&'static str),
    /// The gate probability is not strictly between 0 and 1.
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

    /// Number of coefficients (the length of `alpha`).
    pub fn k(&self) -> usize {
        self.alpha.len()
    }
    /// The coefficient vector, `k` long.
    pub fn alpha(&self) -> &[f64] {
        self.alpha.as_slice()
    }
    /// Row-major `k x k` (the wire layout).
    pub fn covariance(&self) -> Vec<f64> {
        self.cov.transpose().as_slice().to_vec()
    }
    /// Trace of the covariance: one number for how uncertain the estimate is
    /// (smaller is surer).
    pub fn trace(&self) -> f64 {
        self.cov.trace()
    }

    /// Smallest and largest eigenvalue of the covariance.
    pub fn eigenvalue_range(&self) -> (f64, f64) {
        let eig = nalgebra::SymmetricEigen::new(self.cov.clone()).eigenvalues;
        (eig.min(), eig.max())
    }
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
    /// `true` when the estimates agree: `d2` does not exceed `threshold`.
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

/// The weighted mean of independent estimates of one quantity, each
/// widened by its own extra variance `v_i` on every coefficient:
/// `W_i = (P_i + v_i I)^-1`, `P = (sum W_i)^-1`, `a = P sum W_i a_i`
/// (the random-effects mean of a meta-analysis, `v_i` the variance between
/// studies).
pub fn random_effects_mean(parts: &[(Estimate, f64)]) -> Result<Estimate, FusionError> {
    let Some((first, _)) = parts.first() else { return Err(FusionError::Empty("reports")) };
    let k = first.k();
    let mut info = DMatrix::<f64>::zeros(k, k);
    let mut weighted = DVector::<f64>::zeros(k);
    for (e, extra) in parts {
        same_k(first, e)?;
        if !(extra.is_finite() && *extra >= 0.0) {
            return Err(FusionError::NotFinite("extra variance"));
        }
        let widened = &e.cov + DMatrix::<f64>::identity(k, k) * *extra;
        let w = symmetric(cholesky(widened, "report covariance")?.inverse());
        weighted += &w * &e.alpha;
        info += w;
    }
    let chol = cholesky(symmetric(info), "summed information")?;
    let alpha = chol.solve(&weighted);
    let cov = symmetric(chol.inverse());
    if !alpha.iter().chain(cov.iter()).all(|x| x.is_finite()) {
        return Err(FusionError::NotFinite("mean estimate"));
    }
    cholesky(cov.clone(), "mean covariance")?;
    Ok(Estimate { alpha, cov })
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
    fn the_random_effects_mean_weighs_each_report_by_its_widened_information() {
        // One report is itself.
        let a = est(&[1.0, -2.0], &spd(2, 5, 0.1));
        let one = random_effects_mean(&[(a.clone(), 0.0)]).unwrap();
        assert!(one.alpha().iter().zip(a.alpha()).all(|(x, y)| (x - y).abs() < 1e-12), "{:?}", one.alpha());
        // Two reports of equal covariance: the average, with half the
        // widened variance (independent evidence adds up, unlike covariance intersection).
        let b = est(&[3.0, 0.0], &[0.2, 0.0, 0.0, 0.2]);
        let c = est(&[1.0, 2.0], &[0.2, 0.0, 0.0, 0.2]);
        let m = random_effects_mean(&[(b.clone(), 0.3), (c.clone(), 0.3)]).unwrap();
        assert!((m.alpha()[0] - 2.0).abs() < 1e-12 && (m.alpha()[1] - 1.0).abs() < 1e-12, "{:?}", m.alpha());
        assert!((m.covariance()[0] - 0.25).abs() < 1e-12 && m.covariance()[1].abs() < 1e-15, "{:?}", m.covariance());
        assert_spd(&m);
        // A report widened by a large extra variance (an old one, under
        // drift) barely moves the mean.
        let m = random_effects_mean(&[(b, 0.0), (c, 1e6)]).unwrap();
        assert!((m.alpha()[0] - 3.0).abs() < 1e-5, "{:?}", m.alpha());
        assert_eq!(random_effects_mean(&[]).unwrap_err(), FusionError::Empty("reports"));
        let wide = est(&[1.0, 2.0, 3.0], &spd(3, 1, 0.1));
        assert!(matches!(random_effects_mean(&[(a.clone(), 0.0), (wide, 0.0)]), Err(FusionError::DimensionMismatch { .. })));
        assert_eq!(random_effects_mean(&[(a, f64::NAN)]).unwrap_err(), FusionError::NotFinite("extra variance"));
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
