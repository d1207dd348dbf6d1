//! Batch least-squares coefficients of a function encoder:
//!
//! ```text
//! alpha = (G + lambda I)^-1 F,  G = mean_i Phi_i^T Phi_i,  F = mean_i Phi_i^T y_i
//! ```
//!
//! over example points i (Ingebrand et al.; lambda = 1e-3 in the paper's code).
//! The batch-FE oracle and the initial fit of a registry entry both use it.

use crate::error::ModelError;
use nalgebra::{DMatrix, DVector};

/// Running sums for G and F, so callers can stream example points without
/// keeping them.
#[derive(Debug, Clone)]
pub struct NormalEquations {
    k: usize,
    n: usize,
    gram: DMatrix<f64>,
    rhs: DVector<f64>,
    count: usize,
}

impl NormalEquations {
    /// Empty sums for `k` basis functions and `n` state dimensions.
    pub fn new(k: usize, n: usize) -> Self {
        NormalEquations { k, n, gram: DMatrix::zeros(k, k), rhs: DVector::zeros(k), count: 0 }
    }

    /// Adds one example: `phi` row-major n x k, `y` length n.
    pub fn add(&mut self, phi: &[f32], y: &[f32]) -> Result<(), ModelError> {
        let (k, n) = (self.k, self.n);
        if phi.len() != n * k {
            return Err(ModelError::Shape { what: "phi", expected: n * k, got: phi.len() });
        }
        if y.len() != n {
            return Err(ModelError::Shape { what: "target", expected: n, got: y.len() });
        }
        if phi.iter().chain(y).any(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite("example point"));
        }
        for i in 0..n {
            let row = &phi[i * k..(i + 1) * k];
            for a in 0..k {
                let pa = f64::from(row[a]);
                self.rhs[a] += pa * f64::from(y[i]);
                for b in a..k {
                    self.gram[(a, b)] += pa * f64::from(row[b]);
                }
            }
        }
        self.count += 1;
        Ok(())
    }

    /// Example points added so far.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Solves for alpha with ridge `lambda` (G and F taken as means).
    pub fn solve(&self, lambda: f64) -> Result<Vec<f64>, ModelError> {
        if self.count == 0 {
            return Err(ModelError::LeastSquares("no example points"));
        }
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(ModelError::LeastSquares("lambda must be finite and non-negative"));
        }
        let scale = 1.0 / self.count as f64;
        let mut g = DMatrix::zeros(self.k, self.k);
        for a in 0..self.k {
            for b in a..self.k {
                let v = self.gram[(a, b)] * scale;
                g[(a, b)] = v;
                g[(b, a)] = v;
            }
            g[(a, a)] += lambda;
        }
        let f = &self.rhs * scale;
        let chol = g.cholesky().ok_or(ModelError::LeastSquares("G + lambda I is not positive definite (raise lambda)"))?;
        Ok(chol.solve(&f).iter().copied().collect())
    }
}

/// One-shot form: `phis` is m blocks of n x k, `ys` m blocks of n.
pub fn least_squares(phis: &[f32], ys: &[f32], k: usize, n: usize, lambda: f64) -> Result<Vec<f64>, ModelError> {
    if n == 0 || k == 0 || !ys.len().is_multiple_of(n) || phis.len() != ys.len() / n * n * k {
        return Err(ModelError::Shape { what: "phis (m x n x k for m targets of n)", expected: ys.len() * k, got: phis.len() });
    }
    let mut ne = NormalEquations::new(k, n);
    for (phi, y) in phis.chunks_exact(n * k).zip(ys.chunks_exact(n)) {
        ne.add(phi, y)?;
    }
    ne.solve(lambda)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Targets built from a known alpha over a fixed basis are recovered
    /// exactly (lambda = 0) and almost exactly (lambda = 1e-9).
    #[test]
    fn recovers_known_alpha() {
        let (k, n, m) = (4, 3, 50);
        let alpha = [0.7, -1.3, 2.0, 0.25];
        let mut phis = Vec::new();
        let mut ys = Vec::new();
        let mut s = 1u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 33) as f32 / (1u64 << 31) as f32) - 0.5
        };
        for _ in 0..m {
            let phi: Vec<f32> = (0..n * k).map(|_| rnd()).collect();
            for i in 0..n {
                ys.push((0..k).map(|j| phi[i * k + j] as f64 * alpha[j]).sum::<f64>() as f32);
            }
            phis.extend(phi);
        }
        let est = least_squares(&phis, &ys, k, n, 0.0).unwrap();
        for (e, a) in est.iter().zip(alpha) {
            assert!((e - a).abs() < 1e-5, "{est:?}");
        }
        let ridge = least_squares(&phis, &ys, k, n, 1e-3).unwrap();
        assert!(ridge.iter().zip(alpha).all(|(e, a)| (e - a).abs() < 0.05));
        assert!(ridge.iter().zip(&est).any(|(r, e)| (r - e).abs() > 1e-7), "ridge must shrink");
    }

    #[test]
    fn rejects_bad_input() {
        let mut ne = NormalEquations::new(2, 1);
        assert!(ne.solve(1e-3).is_err());
        assert!(ne.add(&[1.0, f32::NAN], &[1.0]).is_err());
        assert!(ne.add(&[1.0], &[1.0]).is_err());
        assert_eq!(ne.count(), 0);
        ne.add(&[1.0, 0.0], &[2.0]).unwrap();
        assert!(ne.solve(0.0).is_err(), "singular G without ridge");
        assert!(ne.solve(-1.0).is_err());
        let a = ne.solve(1e-6).unwrap();
        assert!((a[0] - 2.0).abs() < 1e-4 && a[1].abs() < 1e-9);
    }
}
