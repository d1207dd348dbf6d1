//! # grip-rollout: the function-encoder model as MPPI's dynamics
//!
//! [`FeDynamics`] steps every rollout of an MPPI iteration at once through
//! `grip_fe::Model::predict_batch` (the lanes kernel where the CPU has
//! AVX-512) and turns the model's body-frame increments into world-frame
//! states, each rollout with its own coefficients if need be;
//! [`SigmaDraws`] gives those coefficients from the estimator's belief
//! (alpha, P). No I/O; the planner service and the benchmarks share it.

#![warn(missing_docs)]

pub mod draws;
pub mod dynamics;

pub use draws::{DrawError, SigmaDraws};
pub use dynamics::FeDynamics;

use grip_fe::{Architecture, Integrator, Model, ModelError};
use grip_proto::msg::{CONTROL_DIM, STATE_DIM};

/// The random models the MPPI benchmarks and the peer comparison run: k
/// tanh bases of two hidden layers of `width` plus an average function,
/// weights uniform in +-1/sqrt(fan-in) (`Model::seeded_uniform`, seed 0),
/// identity normalisation; `integrator` RK4 with separate MLPs is the
/// paper's model, Euler the discrete-step variant, `shared_trunk` the
/// shared-trunk one.
pub fn benchmark_model(k: usize, width: usize, integrator: Integrator, shared_trunk: bool) -> Result<Model, ModelError> {
    let arch = Architecture { integrator, shared_trunk, ..Architecture::function_encoder(STATE_DIM, CONTROL_DIM, k, &[width, width]) };
    Model::seeded_uniform(arch, 0)
}
