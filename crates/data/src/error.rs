//! Errors that say where: file, line and column, or message and field.

use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum DataError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A CSV cell or header: `line` counts from 1 (the header is line 1).
    #[error("{}, line {line}, column {column:?}: {why}", path.display())]
    Csv { path: PathBuf, line: u64, column: String, why: String },
    #[error("{}: not a readable MCAP file: {why}", path.display())]
    Mcap { path: PathBuf, why: String },
    /// One message of a log: `index` counts the messages on its topic from 0.
    #[error("{}: message {index} on {topic:?} ({schema}): {why}", path.display())]
    Message { path: PathBuf, topic: String, schema: String, index: usize, why: String },
    #[error("{}: {why}", path.display())]
    Invalid { path: PathBuf, why: String },
}

impl DataError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        DataError::Io { path: path.to_owned(), source }
    }

    pub fn invalid(path: &Path, why: impl Into<String>) -> Self {
        DataError::Invalid { path: path.to_owned(), why: why.into() }
    }
}
