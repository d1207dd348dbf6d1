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

#![warn(missing_docs)]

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

/// Why training, or building a MAML adapter, failed.
#[derive(Debug, Error)]
pub enum TrainError {
    /// A setting is out of range or does not fit the trainer (a
    /// [`TrainConfig`] field, the architecture's kind, a MAML manifest or
    /// buffer); the message names it.
    #[error("invalid training configuration: {0}")]
    Config(String),
    /// The data cannot be trained on: no functions or samples, arrays of the
    /// wrong length, non-finite values or dims that disagree with the architecture.
    #[error("invalid training data: {0}")]
    Data(String),
    /// The architecture or model was refused by `grip_fe`, or evaluating it failed.
    #[error(transparent)]
    Model(#[from] grip_fe::ModelError),
    /// A candle operation failed, or training diverged (a non-finite gradient norm).
    #[error("tensor computation failed: {0}")]
    Tensor(#[from] candle_core::Error),
}

/// A trained model with what the trainer learned about it.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The weights at the best validation.
    pub model: grip_fe::Model,
    /// Their validation loss: MSE relative to [`Trained::y_scale`], on the
    /// validation functions (the training ones when there are none).
    pub best_validation: f64,
    /// (step, training loss, validation loss) at each validation.
    pub history: Vec<(usize, f64, f64)>,
    /// Batch-FE residual variance per state dimension (FE only; empty otherwise).
    pub residual_variance: Vec<f64>,
    /// Mean squared target: the unit of every relative loss.
    pub y_scale: f64,
}

/// Layers at least this wide train faster with candle's matrix products
/// split over every core; narrower ones faster on one. Measured on a 2-core
/// Xeon (docs/training.md, "Training threads"): `grip eval vdp --quick`
/// (2 x 32, 1,600-row batches) trains in 21-24 s on one thread against 26 s
/// on two, and 24 s against 40 s on candle's default when another process
/// holds the second core; the paper's size (2 x 128, 35,200 rows) takes 16 %
/// less time on two.
pub const PARALLEL_MATMUL_WIDTH: usize = 128;

/// Threads for candle's matrix products when training layers `widest` wide.
pub fn matmul_threads(widest: usize) -> usize {
    if widest >= PARALLEL_MATMUL_WIDTH {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        1
    }
}

/// Process-wide set-up for training with layers up to `widest` wide.
///
/// candle allocates a fresh buffer for every tensor op; above glibc's default
/// 128 KiB mmap threshold each one is an mmap, page faults and an munmap,
/// which dominated training steps on this machine. This keeps such buffers
/// on the heap (32 MiB is glibc's maximum threshold) and stops the heap from
/// being trimmed after every step.
///
/// candle reads its thread count from `RAYON_NUM_THREADS` on every matrix
/// product and, where that is unset, parses `/proc/cpuinfo` each time
/// (a fifth of a small model's training time). This sets it to
/// [`matmul_threads`] unless the user has set it.
///
/// # Safety
///
/// It writes the environment: call it before any other thread starts (the
/// first thing in `main`, or at the start of a test process).
pub unsafe fn tune_process(widest: usize) {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
    }
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: the caller guarantees that no other thread reads or
        // writes the environment meanwhile.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", matmul_threads(widest).to_string()) };
    }
}
