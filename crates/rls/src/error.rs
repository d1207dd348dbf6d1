//! Errors of the estimator. None of them allocates except `InvalidConfig`,
//! which only configuration checks return, so `update` stays allocation-free.

/// What went wrong; the estimator's state is unchanged whenever one is returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RlsError {
    /// A slice had the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    DimensionMismatch {
        /// The slice's name.
        what: &'static str,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        got: usize,
    },
    /// A NaN or infinity in an input (flat, row-major index).
    #[error("{what}[{index}] is not finite")]
    NonFinite {
        /// The input's name.
        what: &'static str,
        /// Index of the first non-finite value.
        index: usize,
    },
    /// A configuration field is out of range; the message names it.
    #[error("invalid RLS config: {0}")]
    InvalidConfig(String),
    /// A covariance handed in is not symmetric within tolerance.
    #[error("{what} is not symmetric: |P[{row},{col}] - P[{col},{row}]| = {difference:e}")]
    NotSymmetric {
        /// The covariance's name.
        what: &'static str,
        /// Row of the first element out of tolerance.
        row: usize,
        /// Its column (above the diagonal).
        col: usize,
        /// `|P[row, col] - P[col, row]|`.
        difference: f64,
    },
    /// A covariance handed in failed the Cholesky test.
    #[error("{0} is not positive definite")]
    NotPositiveDefinite(&'static str),
    /// The update itself broke down (innovation covariance or updated
    /// covariance not positive definite, or a non-finite result); nothing
    /// was committed.
    #[error("numerical failure in RLS update: {0}; state left unchanged")]
    NumericFailure(&'static str),
}
