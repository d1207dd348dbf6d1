use thiserror::Error;

#[derive(Debug, Error)]
pub enum ModelError {
    #[error("invalid architecture: {0}")]
    InvalidArchitecture(String),
    #[error("invalid normalisation: {0} must be finite (and positive for scales)")]
    InvalidNormalization(&'static str),
    #[error("wrong size for {what}: expected {expected}, got {got}")]
    Shape { what: &'static str, expected: usize, got: usize },
    #[error("{0} contains NaN or infinity")]
    NonFinite(&'static str),
    #[error("least squares: {0}")]
    LeastSquares(&'static str),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    #[error("checkpoint {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}
