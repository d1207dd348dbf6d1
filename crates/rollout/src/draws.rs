//! Coefficient draws for MPPI over what the terrain might be.
//!
//! The estimator's belief about the coefficients is N(alpha, P). MPPI
//! cannot afford many Monte Carlo draws per control sequence (each is a
//! whole extra rollout), so the draws are deterministic sigma points along
//! the principal axes of P, the largest variance first:
//!
//! ```text
//! draw 0 = alpha,   draw 2i-1, 2i = alpha +- sqrt(lambda_i) v_i   (i = 1 .. (d-1)/2)
//! ```
//!
//! where `P v_i = lambda_i v_i`. With d = 2k + 1 they are the symmetric
//! sigma-point set of the unscented transform with unit spread; fewer keep
//! the directions in which the terrain is least known. Their mean is alpha
//! exactly, so the expected cost over them is centred on the estimate, and
//! the same P gives the same draws (no sampling noise from one plan to the
//! next). Draw 0 is the estimate itself, which the nominal's path shows.

use nalgebra::{DMatrix, SymmetricEigen};
use thiserror::Error;

/// Why `SigmaDraws::new` or `SigmaDraws::draw` refused its arguments.
#[derive(Debug, Error, PartialEq)]
pub enum DrawError {
    /// An input, or the number of draws, has the wrong size.
    #[error("{what} has {got} values, expected {expected}")]
    Shape {
        /// What was mis-sized.
        what: &'static str,
        /// The size it must have (for the number of draws, the most it may be).
        expected: usize,
        /// The size it has.
        got: usize,
    },
    /// The named input cannot be drawn from: a NaN or infinity in alpha or
    /// the covariance, a negative or non-finite scale, a covariance too
    /// large to draw from, or one with no eigen-decomposition.
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    /// An even number of draws was asked for.
    #[error("draws: {0} must be odd (the estimate and pairs around it)")]
    EvenDraws(usize),
}

/// d draws of k coefficients from (alpha, P), row-major d x k.
#[derive(Clone, Debug)]
pub struct SigmaDraws {
    k: usize,
    draws: usize,
    out: Vec<f64>,
}

impl SigmaDraws {
    /// `draws` odd, from 1 (the estimate alone) to 2k + 1 (every axis).
    pub fn new(k: usize, draws: usize) -> Result<Self, DrawError> {
        if draws.is_multiple_of(2) {
            return Err(DrawError::EvenDraws(draws));
        }
        if draws > 2 * k + 1 {
            return Err(DrawError::Shape { what: "draws (at most 2k + 1)", expected: 2 * k + 1, got: draws });
        }
        Ok(SigmaDraws { k, draws, out: vec![0.0; draws * k] })
    }

    /// d, the number of draws each `draw` gives.
    pub fn draws(&self) -> usize {
        self.draws
    }

    /// The draws for mean `alpha` and covariance `covariance` (k x k,
    /// row-major; symmetrised, negative eigenvalues counted as 0) times
    /// `scale`. A bad input is refused and the previous draws are kept.
    pub fn draw(&mut self, alpha: &[f64], covariance: &[f64], scale: f64) -> Result<&[f64], DrawError> {
        let k = self.k;
        if alpha.len() != k {
            return Err(DrawError::Shape { what: "alpha", expected: k, got: alpha.len() });
        }
        if covariance.len() != k * k {
            return Err(DrawError::Shape { what: "covariance", expected: k * k, got: covariance.len() });
        }
        if alpha.iter().any(|a| !a.is_finite()) {
            return Err(DrawError::NonFinite("alpha"));
        }
        if covariance.iter().any(|a| !a.is_finite()) {
            return Err(DrawError::NonFinite("covariance"));
        }
        if !(scale.is_finite() && scale >= 0.0) {
            return Err(DrawError::NonFinite("covariance scale (finite, >= 0)"));
        }
        let pairs = (self.draws - 1) / 2;
        if pairs == 0 {
            self.out.copy_from_slice(alpha);
            return Ok(&self.out);
        }
        let p = DMatrix::from_fn(k, k, |i, j| 0.5 * (covariance[i * k + j] + covariance[j * k + i]) * scale);
        let too_large = DrawError::NonFinite("covariance (too large to draw from)");
        if p.iter().any(|v| !v.is_finite()) {
            return Err(too_large);
        }
        // Bounded: a k x k symmetric matrix converges in a few sweeps.
        let eigen = SymmetricEigen::try_new(p, f64::EPSILON, 10_000).ok_or(DrawError::NonFinite("covariance (no eigen-decomposition)"))?;
        let mut order: Vec<usize> = (0..k).collect();
        order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
        let mut out = vec![0.0; self.out.len()];
        for row in out.chunks_exact_mut(k) {
            row.copy_from_slice(alpha);
        }
        for (i, &axis) in order.iter().take(pairs).enumerate() {
            let spread = eigen.eigenvalues[axis].max(0.0).sqrt();
            let v = eigen.eigenvectors.column(axis);
            for (sign, draw) in [(1.0, 2 * i + 1), (-1.0, 2 * i + 2)] {
                for (j, a) in out[draw * k..(draw + 1) * k].iter_mut().enumerate() {
                    *a += sign * spread * v[j];
                }
            }
        }
        if out.iter().any(|a| !a.is_finite()) {
            return Err(too_large);
        }
        self.out = out;
        Ok(&self.out)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn mean_and_covariance(draws: &[f64], k: usize) -> (Vec<f64>, Vec<f64>) {
        let d = draws.len() / k;
        let mean: Vec<f64> = (0..k).map(|j| (0..d).map(|i| draws[i * k + j]).sum::<f64>() / d as f64).collect();
        let mut cov = vec![0.0; k * k];
        for i in 0..d {
            for a in 0..k {
                for b in 0..k {
                    cov[a * k + b] += (draws[i * k + a] - mean[a]) * (draws[i * k + b] - mean[b]);
                }
            }
        }
        (mean, cov)
    }

    #[test]
    fn the_full_set_has_the_estimate_as_mean_and_p_as_spread() {
        let alpha = [0.5, -1.0, 2.0];
        let p = [0.30, 0.05, -0.02, 0.05, 0.10, 0.01, -0.02, 0.01, 0.02];
        let mut draws = SigmaDraws::new(3, 7).unwrap();
        let d = draws.draw(&alpha, &p, 2.0).unwrap().to_vec();
        assert_eq!(&d[..3], &alpha);
        let (mean, cov) = mean_and_covariance(&d, 3);
        for j in 0..3 {
            assert!((mean[j] - alpha[j]).abs() < 1e-12);
        }
        // Each pair +-sqrt(lambda) v contributes 2 lambda v v^T: the sum is 2 scale P.
        for (c, p) in cov.iter().zip(&p) {
            assert!((c - 2.0 * 2.0 * p).abs() < 1e-12, "{cov:?}");
        }
    }

    #[test]
    fn fewer_draws_follow_the_least_known_direction() {
        // Almost all the variance along (1, 1) / sqrt 2.
        let p = [1.0, 0.99, 0.99, 1.0];
        let mut draws = SigmaDraws::new(2, 3).unwrap();
        let d = draws.draw(&[0.0, 0.0], &p, 1.0).unwrap();
        let spread = 1.99f64.sqrt() / 2f64.sqrt();
        assert!((d[2].abs() - spread).abs() < 1e-9 && (d[2] - d[3]).abs() < 1e-9, "{d:?}");
        assert!((d[4] + d[2]).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_refused_and_the_draws_kept() {
        assert_eq!(SigmaDraws::new(4, 4).unwrap_err(), DrawError::EvenDraws(4));
        assert!(SigmaDraws::new(2, 7).is_err());
        let mut draws = SigmaDraws::new(2, 5).unwrap();
        let good = draws.draw(&[1.0, 2.0], &[0.1, 0.0, 0.0, 0.2], 1.0).unwrap().to_vec();
        for (alpha, p, scale) in [
            (vec![1.0], vec![0.1, 0.0, 0.0, 0.2], 1.0),
            (vec![1.0, f64::NAN], vec![0.1, 0.0, 0.0, 0.2], 1.0),
            (vec![1.0, 2.0], vec![0.1, 0.0, 0.0], 1.0),
            (vec![1.0, 2.0], vec![0.1, f64::INFINITY, 0.0, 0.2], 1.0),
            (vec![1.0, 2.0], vec![0.1, 0.0, 0.0, 0.2], -1.0),
        ] {
            assert!(draws.draw(&alpha, &p, scale).is_err());
        }
        assert!(draws.draw(&[1.0, 2.0], &[f64::MAX, 0.0, 0.0, f64::MAX], 10.0).is_err());
        // A covariance that is not positive (a rounding error's negative
        // eigenvalue) spreads nothing along that axis.
        let flat = draws.draw(&[1.0, 2.0], &[0.0, 0.0, 0.0, -1e-9], 1.0).unwrap();
        assert!(flat.iter().all(|a| a.is_finite()));
        assert_eq!(draws.draw(&[1.0, 2.0], &[0.1, 0.0, 0.0, 0.2], 1.0).unwrap(), &good[..]);
    }
}
