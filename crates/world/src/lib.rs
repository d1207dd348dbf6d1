//! The world a fleet drives in, and a plant that needs no simulator.
//!
//! A [`Scenario`] (JSON; the Python MuJoCo plant reads the same file) names
//! terrain regions with a friction coefficient and a label, obstacles, and
//! each robot's start and waypoints. [`SkidSteer`] is a small analytic
//! skid-steer model whose traction is limited by the friction under it, so
//! a robot driving onto ice accelerates, brakes and turns worse, which is
//! what the estimator has to discover. No I/O, no async.

#![warn(missing_docs)]

pub mod scenario;
pub mod skid;

pub use scenario::{FrictionChange, Obstacle, Region, RobotSpec, Scenario, ScenarioError};
pub use skid::{SkidParams, SkidSteer, VehicleState};
