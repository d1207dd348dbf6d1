//! # grip-rollout: the function-encoder model as MPPI's dynamics
//!
//! [`FeDynamics`] steps every rollout of an MPPI iteration at once through
//! `grip_fe::Model::predict_batch` (the batched kernel: AVX-512 where the
//! CPU has it) and turns the model's body-frame increments into world-frame
//! states. No I/O; the planner service and the benchmarks share it.

pub mod dynamics;

pub use dynamics::FeDynamics;
