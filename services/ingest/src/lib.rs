//! The ingest service: subscribes a robot's odometry and applied commands
//! (native JSON or ROS 2 CDR), refuses bad samples with a counted reason,
//! and publishes transitions at the model's dt for the estimator.
//!
//! The pure part (validation and transition building) is
//! [`grip_data::transitions`], shared with dataset import; [`service`] is
//! the Zenoh loop around it.

#![warn(missing_docs)]

pub mod service;

pub use grip_data::transitions::{BuilderConfig, Reject, TransitionBuilder};
pub use service::{run, IngestOptions};
