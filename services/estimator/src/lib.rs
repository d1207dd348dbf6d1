//! The estimator service: one RLS state per robot over the coefficients of
//! a trained function encoder, fed by transitions from ingest.
//!
//! [`robot`] is the per-robot logic without I/O (predict, update, terrain
//! segments, what to contribute, what to seed); [`service`] hosts any
//! number of robots on one Zenoh session, publishes estimates, answers
//! `state` queries and talks to the registry; [`outbox`] keeps what the
//! registry did not answer, to send again.

#![warn(missing_docs)]

pub mod outbox;
pub mod robot;
pub mod service;

pub use robot::{EstimatorConfig, Observation, RobotEstimator, TransitionReject};
pub use service::{run, EstimatorOptions};
