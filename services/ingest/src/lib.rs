//! The ingest service: subscribes a robot's odometry and applied commands
//! (native JSON or ROS 2 CDR), refuses bad samples with a counted reason,
//! and publishes transitions at the model's dt for the estimator.
//!
//! [`builder`] is the pure part (validation and transition building);
//! [`service`] is the Zenoh loop around it.

pub mod builder;
pub mod service;

pub use builder::{BuilderConfig, Reject, TransitionBuilder};
pub use service::{run, IngestOptions};
