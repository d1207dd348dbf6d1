//! Recursive least squares (a Kalman filter on a constant parameter) for
//! online adaptation of function-encoder coefficients, after Ward et al.,
//! "Zero to Autonomy in Real-Time", Algorithm 1.
//!
//! # Model
//!
//! The unknown coefficient vector is alpha in R^k. Each transition gives a
//! linear measurement
//!
//! ```text
//! y = Phi alpha + e,   y in R^n,   Phi in R^{n x k},   e ~ N(0, R),   R diagonal
//! ```
//!
//! with `Phi` passed row-major (element (i, j) at `i * k + j`).
//!
//! # Algorithm (paper's Algorithm 1, predict before update)
//!
//! Start at alpha_0 = 0, P_0 = p0 I. For every sample, with forgetting factor
//! gamma in (0, 1]:
//!
//! ```text
//! predict:     P- = f P                       (paper: f = 1 / gamma; alpha unchanged)
//! innovation:  e = y - Phi alpha,   S = Phi P- Phi^T + R,   K = P- Phi^T S^-1
//! update:      alpha += K e
//!              P = (I - K Phi) P- (I - K Phi)^T + K R K^T   (Joseph form), symmetrised
//! ```
//!
//! The paper's authors use a square-root (QR) form; here the Joseph form plus
//! an explicit check gives the same guarantee: an update is committed only
//! if the new P passes a Cholesky factorisation, so P stays symmetric
//! positive definite forever, and alpha and P are untouched on any error.
//!
//! # Additions to the paper
//!
//! - **No wind-up.** Plain forgetting multiplies P by 1/gamma every step,
//!   so P explodes while the robot stands still (Phi = 0). Here
//!   `f = max(1, min(1/gamma, bound / trace(P)))`, with `bound` =
//!   [`RlsConfig::max_covariance_trace`] (default trace(P_0) = k p0), and
//!   f = 1 for samples with ||Phi||_F^2 < [`RlsConfig::min_excitation`].
//! - **Innovation gate.** The normalised innovation squared
//!   NIS = e^T S^-1 e is chi-square with n degrees of freedom when the model
//!   holds; a sample whose NIS exceeds the quantile at
//!   [`RlsConfig::gate_probability`] is rejected ([`Update::Gated`]). After
//!   [`RlsConfig::max_consecutive_rejections`] rejections in a row the data
//!   are taken to show a regime change rather than outliers, and samples are
//!   applied ([`Update::GateOverridden`]) until one passes the gate again.
//! - **No allocation per update.** All work space is allocated in
//!   [`Rls::new`]; [`Rls::update`] runs in O(k^2 n + k n^2 + n^3 + k^3).
//!
//! This crate does no I/O, logging or async: plain structs and functions.

#![warn(missing_docs)]

mod chi2;
mod config;
mod error;
mod estimator;
mod kernel;
mod linalg;
mod segment;

pub use chi2::{chi_square_quantile, normal_quantile};
pub use config::RlsConfig;
pub use error::RlsError;
pub use estimator::{Rls, RlsStats, Update};
pub use segment::{SegmentEstimate, SegmentFit, MAX_BLOCKS};

#[cfg(test)]
mod tests;
