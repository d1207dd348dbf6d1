//! Errors that say where: file, line and column, or message and field.

use std::path::{Path, PathBuf};
use thiserror::Error;

/// What went wrong reading or writing a log or dataset; every variant names
/// the file it concerns.
#[derive(Debug, Error)]
pub enum DataError {
    /// Opening, reading, writing, syncing or renaming a file or folder failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A CSV cell or header: `line` counts from 1 (the header is line 1).
    #[error("{}, line {line}, column {column:?}: {why}", path.display())]
    Csv {
        /// The CSV file.
        path: PathBuf,
        /// Line in the file, from 1 (the header); 0 when the reader cannot tell.
        line: u64,
        /// Header name of the offending column; empty when no one cell is at fault.
        column: String,
        /// What is wrong.
        why: String,
    },
    /// The MCAP layer failed: a truncated, corrupt or foreign file on reading,
    /// or an error of the MCAP writer.
    #[error("{}: not a readable MCAP file: {why}", path.display())]
    Mcap {
        /// The MCAP file being read or written.
        path: PathBuf,
        /// What failed, as the MCAP library (or the check) reports it.
        why: String,
    },
    /// One message of a log: `index` counts the messages on its topic from 0.
    #[error("{}: message {index} on {topic:?} ({schema}): {why}", path.display())]
    Message {
        /// The log or dataset file.
        path: PathBuf,
        /// The message's topic.
        topic: String,
        /// The channel's schema name (`grip.Odometry`, `nav_msgs/msg/Odometry`, ...).
        schema: String,
        /// Index of the message among those on its topic, from 0.
        index: usize,
        /// What is wrong: the decoding error, or the offending field.
        why: String,
    },
    /// A file that reads but cannot be used as asked: a bad robot or terrain
    /// name, missing metadata or channels, no odometry, another robot's data.
    #[error("{}: {why}", path.display())]
    Invalid {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong with it.
        why: String,
    },
}

impl DataError {
    /// A [`DataError::Io`] on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        DataError::Io { path: path.to_owned(), source }
    }

    /// A [`DataError::Invalid`] on `path`.
    pub fn invalid(path: &Path, why: impl Into<String>) -> Self {
        DataError::Invalid { path: path.to_owned(), why: why.into() }
    }
}
