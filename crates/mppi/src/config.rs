//! Planner configuration and its validation.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A configuration value that cannot work, named by its field.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("mppi config: {field}: {why}")]
pub struct ConfigError {
    /// The `MppiConfig` field at fault.
    pub field: &'static str,
    /// What is wrong with it.
    pub why: String,
}

/// Settings of one `Mppi` planner.
///
/// In serialised form `draws` and `risk` may be omitted and take their
/// defaults; unknown (e.g. misspelled) fields are an error.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MppiConfig {
    /// Rollouts per iteration (K).
    pub samples: usize,
    /// Steps per rollout (H).
    pub horizon: usize,
    /// Step length (s); also the period at which `plan` should be called.
    pub dt: f32,
    /// Temperature of the softmin over rollout costs, in cost units.
    pub lambda: f32,
    /// Standard deviation of the exploration noise, one per control dimension.
    pub noise_sigma: Vec<f32>,
    /// Lower bound of each control dimension: samples and the nominal are
    /// clamped to it.
    pub control_min: Vec<f32>,
    /// Upper bound of each control dimension, likewise.
    pub control_max: Vec<f32>,
    /// Savitzky-Golay smoothing of the update along the horizon.
    pub smoothing: bool,
    /// Seed of the ChaCha8 stream the perturbations are drawn from.
    pub seed: u64,
    /// Dynamics draws each control sequence is rolled out under (d >= 1):
    /// K d rows a step, sample-major (row `k d + i` is sample k under
    /// draw i), the nominal d rows; see [`crate::BatchDynamics`]. 1 (the
    /// default) is plain MPPI.
    #[serde(default = "one")]
    pub draws: usize,
    /// How a sequence's costs under the draws become the one MPPI weighs.
    #[serde(default)]
    pub risk: Risk,
}

fn one() -> usize {
    1
}

/// How a control sequence's costs under the dynamics draws combine.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Risk {
    /// Their mean: the expected cost over what the dynamics might be.
    #[default]
    Expected,
    /// Conditional value at risk: the mean of the worst `tail` fraction
    /// of the draws (at least one draw; 1 is the mean, near 0 the worst).
    Cvar {
        /// Fraction of the draws whose costs are averaged, in (0, 1].
        tail: f32,
    },
}

impl Risk {
    /// Draws whose costs a sequence's cost is the mean of, out of `draws`.
    pub fn worst(self, draws: usize) -> usize {
        match self {
            Risk::Expected => draws,
            Risk::Cvar { tail } => ((tail * draws as f32).ceil() as usize).clamp(1, draws.max(1)),
        }
    }
}

impl std::fmt::Display for Risk {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Risk::Expected => write!(f, "expected cost"),
            Risk::Cvar { tail } => write!(f, "CVaR {tail}"),
        }
    }
}

fn err(field: &'static str, why: impl Into<String>) -> Result<(), ConfigError> {
    Err(ConfigError { field, why: why.into() })
}

impl MppiConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.samples < 2 {
            return err("samples", format!("{} must be at least 2", self.samples));
        }
        if self.horizon == 0 {
            return err("horizon", "must be at least 1");
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return err("dt", format!("{} must be finite and > 0", self.dt));
        }
        if !(self.lambda.is_finite() && self.lambda > 0.0) {
            return err("lambda", format!("{} must be finite and > 0", self.lambda));
        }
        let m = self.noise_sigma.len();
        if m == 0 {
            return err("noise_sigma", "needs one value per control dimension");
        }
        if let Some(s) = self.noise_sigma.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return err("noise_sigma", format!("{s} must be finite and > 0"));
        }
        for (field, v) in [("control_min", &self.control_min), ("control_max", &self.control_max)] {
            if v.len() != m {
                return err(field, format!("has {} values, noise_sigma has {m}", v.len()));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return err(field, "must be finite");
            }
        }
        if self.draws == 0 {
            return err("draws", "must be at least 1");
        }
        if let Risk::Cvar { tail } = self.risk {
            if !(tail > 0.0 && tail <= 1.0) {
                return err("risk", format!("CVaR tail {tail} must be in (0, 1]"));
            }
        }
        if let Some(j) = (0..m).find(|&j| self.control_min[j] > self.control_max[j]) {
            return err("control_min", format!("element {j} is above control_max ({} > {})", self.control_min[j], self.control_max[j]));
        }
        Ok(())
    }

    /// Number of control dimensions the configuration describes.
    pub fn control_dim(&self) -> usize {
        self.noise_sigma.len()
    }
}
