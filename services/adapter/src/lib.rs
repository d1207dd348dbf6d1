//! The adapter service: the paper's MAML baseline in the fleet. Where the
//! estimator fits k coefficients by RLS, the adapter takes gradient steps
//! on one meta-trained neural ODE: after each transition it starts again
//! from the meta weights and takes the checkpoint's inner steps on the
//! robot's most recent transitions (Finn et al.; Ward et al. sec. V), then
//! publishes the adapted weights for the planner.
//!
//! [`robot`] is the per-robot logic without I/O; [`service`] hosts any
//! number of robots on one Zenoh session.

#![warn(missing_docs)]

pub mod robot;
pub mod service;

pub use robot::{AdapterConfig, RobotAdapter, TransitionReject};
pub use service::{run, AdapterOptions};
