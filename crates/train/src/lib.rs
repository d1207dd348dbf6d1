//! # grip-train: training function encoders and their baselines
//!
//! Autodiff by [candle](https://github.com/huggingface/candle) on the CPU;
//! see `docs/training.md` for why candle. Three models come out of the same
//! pipeline on the same data:
//!
//! - [`fe::train_function_encoder`]: k neural-ODE bases, coefficients by
//!   differentiable least squares per function.
//! - [`node::train_neural_ode`]: one MLP, parameter count matched.
//! - [`maml::train_maml`]: the same MLP meta-trained by first-order MAML,
//!   adapted online by [`maml::MamlAdapter`].
//!
//! Randomness comes from the seed in [`TrainConfig`]; progress is reported
//! through a callback so the caller decides how to show it.

pub mod config;
pub mod fe;
pub mod maml;
pub mod node;
mod optim;
pub mod samples;
pub mod solve;
pub mod stacked;
mod tanh_op;

pub use config::{Progress, TrainConfig};
pub use samples::FunctionData;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum TrainError {
    #[error("invalid training configuration: {0}")]
    Config(String),
    #[error("invalid training data: {0}")]
    Data(String),
    #[error(transparent)]
    Model(#[from] grip_fe::ModelError),
    #[error("tensor computation failed: {0}")]
    Tensor(#[from] candle_core::Error),
}

/// A trained model with what the trainer learned about it.
#[derive(Debug, Clone)]
pub struct Trained {
    pub model: grip_fe::Model,
    pub best_validation: f64,
    /// (step, training loss, validation loss) at each validation.
    pub history: Vec<(usize, f64, f64)>,
    /// Batch-FE residual variance per state dimension (FE only; empty otherwise).
    pub residual_variance: Vec<f64>,
    /// Mean squared target: the unit of every relative loss.
    pub y_scale: f64,
}

/// candle allocates a fresh buffer for every tensor op; above glibc's default
/// 128 KiB mmap threshold each one is an mmap, page faults and an munmap,
/// which dominated training steps on this machine. This keeps such buffers
/// on the heap (32 MiB is glibc's maximum threshold) and stops the heap from
/// being trimmed after every step. Process-wide; call once at start-up.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
    }
}
