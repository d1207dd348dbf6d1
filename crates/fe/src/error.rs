use thiserror::Error;

/// Why a model, checkpoint or evaluation call was refused.
#[derive(Debug, Error)]
pub enum ModelError {
    /// The architecture is inconsistent (a zero dimension or width, a baseline
    /// with more than one MLP, ...) or the model's parts do not match it.
    #[error("invalid architecture: {0}")]
    InvalidArchitecture(String),
    /// The named normalisation vector holds a non-finite value, or a scale that is not positive.
    #[error("invalid normalisation: {0} must be finite (and positive for scales)")]
    InvalidNormalization(&'static str),
    /// A slice, tensor or workspace has the wrong size.
    #[error("wrong size for {what}: expected {expected}, got {got}")]
    Shape {
        /// What was checked (e.g. `alpha`, `phi output`, `batch rows`).
        what: &'static str,
        /// The size it must have.
        expected: usize,
        /// The size it had.
        got: usize,
    },
    /// The named input holds NaN or infinity (for dt: is not finite and positive).
    #[error("{0} contains NaN or infinity")]
    NonFinite(&'static str),
    /// A least-squares solve failed: no example points, a negative or
    /// non-finite lambda, or `G + lambda I` not positive definite.
    #[error("least squares: {0}")]
    LeastSquares(&'static str),
    /// A checkpoint is malformed: unreadable weights or manifest, missing or
    /// misshapen tensors, another schema version, or a model id that does not
    /// match the contents.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// Reading or writing a checkpoint file failed.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file or directory.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}
