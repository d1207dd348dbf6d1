//! Training configuration (paper defaults) with validation that names the
//! offending field.

use crate::TrainError;
use serde::{Deserialize, Serialize};

/// Settings shared by the three trainers; `Default` is the paper's. In serde,
/// missing fields take their default and unknown ones are refused.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seed of all randomness: initial weights and drawn batches (each
    /// trainer derives its own stream from it).
    pub seed: u64,
    /// Gradient steps (paper: 10,000).
    pub steps: usize,
    /// Adam learning rate (paper: 1e-3).
    pub learning_rate: f64,
    /// Global gradient-norm clip (paper: 1).
    pub grad_clip: f64,
    /// Functions per batch (paper: 32).
    pub functions_per_batch: usize,
    /// Example points per function: fit the coefficients (paper: 100).
    pub example_points: usize,
    /// Query points per function: score the fit (paper: 1000).
    pub query_points: usize,
    /// Ridge on the least-squares Gram matrix (paper: 1e-3).
    pub lambda: f64,
    /// Weight of the basis-norm regulariser mean((||g_j||^2 / ||y||^2 - 1)^2).
    pub basis_norm_weight: f64,
    /// Validation every this many steps (and at the end).
    pub validate_every: usize,
    /// MAML inner gradient steps (paper: 5).
    pub inner_steps: usize,
    /// MAML inner SGD learning rate (paper: 1e-2).
    pub inner_learning_rate: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 0,
            steps: 10_000,
            learning_rate: 1e-3,
            grad_clip: 1.0,
            functions_per_batch: 32,
            example_points: 100,
            query_points: 1000,
            lambda: 1e-3,
            basis_norm_weight: 0.1,
            validate_every: 250,
            inner_steps: 5,
            inner_learning_rate: 1e-2,
        }
    }
}

impl TrainConfig {
    /// Checks every field's range; the [`TrainError::Config`] names the field.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |field: &str, why: &str| Err(TrainError::Config(format!("{field} {why}")));
        if self.steps == 0 {
            return bad("steps", "must be at least 1");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", "must be finite and positive");
        }
        if !(self.grad_clip.is_finite() && self.grad_clip > 0.0) {
            return bad("grad_clip", "must be finite and positive");
        }
        if self.functions_per_batch == 0 || self.example_points == 0 || self.query_points == 0 {
            return bad("functions_per_batch, example_points and query_points", "must be at least 1");
        }
        if !(self.lambda.is_finite() && self.lambda > 0.0) {
            return bad("lambda", "must be finite and positive (it keeps G + lambda I invertible)");
        }
        if !(self.basis_norm_weight.is_finite() && self.basis_norm_weight >= 0.0) {
            return bad("basis_norm_weight", "must be finite and non-negative");
        }
        if self.validate_every == 0 {
            return bad("validate_every", "must be at least 1");
        }
        if !(self.inner_learning_rate.is_finite() && self.inner_learning_rate > 0.0) {
            return bad("inner_learning_rate", "must be finite and positive");
        }
        Ok(())
    }
}

/// What the trainer reports while it runs (the CLI draws a progress bar).
#[derive(Clone, Debug, PartialEq)]
pub struct Progress {
    /// Which trainer: `fe`, `node` or `maml`.
    pub model: &'static str,
    /// Steps done, from 1.
    pub step: usize,
    /// Steps in all ([`TrainConfig::steps`]).
    pub total: usize,
    /// This step's training loss: MSE relative to the mean squared target.
    pub loss: f64,
    /// The validation loss (same unit) when this step validated, else `None`.
    pub validation: Option<f64>,
}
