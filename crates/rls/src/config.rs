//! Estimator configuration and its validation.

use serde::{Deserialize, Serialize};

use crate::RlsError;

/// Settings of one [`crate::Rls`] estimator.
///
/// In serialised form every field but `measurement_noise` may be omitted and
/// takes the default below; unknown (e.g. misspelled) fields are an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RlsConfig {
    /// Forgetting factor gamma in (0, 1]; 1 = no forgetting. Default 0.95 (paper).
    #[serde(default = "default_forgetting")]
    pub forgetting: f64,
    /// p0 in P_0 = p0 * I. Default 1.0 (paper).
    #[serde(default = "default_initial_covariance")]
    pub initial_covariance: f64,
    /// diag(R), one variance per state dimension (length n), each > 0.
    pub measurement_noise: Vec<f64>,
    /// Forgetting never inflates trace(P) above this; `None` means
    /// trace(P_0) = k * p0.
    #[serde(default)]
    pub max_covariance_trace: Option<f64>,
    /// Forgetting is skipped for samples with ||Phi||_F^2 below this, so a
    /// robot standing still does not blow P up. Default 1e-12.
    #[serde(default = "default_min_excitation")]
    pub min_excitation: f64,
    /// Chi-square innovation gate: samples whose NIS exceeds the quantile at
    /// this probability (n degrees of freedom) are rejected. `None` (the
    /// default, as in the paper) disables the gate.
    #[serde(default)]
    pub gate_probability: Option<f64>,
    /// After this many gated samples in a row the gate opens (a regime
    /// change, not an outlier) until a sample passes it again. Default 5.
    #[serde(default = "default_max_consecutive_rejections")]
    pub max_consecutive_rejections: u32,
    /// When the gate opens after such a run (a regime change: new terrain,
    /// new mu), reset P to P_0 keeping alpha, so the old regime's data stop
    /// weighing on the estimate at once instead of fading as gamma^t
    /// (covariance resetting, Goodwin & Sin). Default true; acts only with
    /// the gate on.
    #[serde(default = "default_true")]
    pub reset_covariance_on_regime_change: bool,
    /// Samples after a regime change that bypass the gate while alpha is
    /// re-identified (otherwise the still-wrong alpha trips it again).
    /// Default 20, one forgetting time constant at gamma = 0.95.
    #[serde(default = "default_regime_change_grace")]
    pub regime_change_grace: u32,
}

/// Largest run of gated samples the estimator buffers.
pub const MAX_RUN: u32 = 1000;

fn default_regime_change_grace() -> u32 {
    20
}

fn default_true() -> bool {
    true
}

fn default_forgetting() -> f64 {
    0.95
}
fn default_initial_covariance() -> f64 {
    1.0
}
fn default_min_excitation() -> f64 {
    1e-12
}
fn default_max_consecutive_rejections() -> u32 {
    5
}

impl RlsConfig {
    /// Defaults for an n-dimensional measurement, with R = 1e-4 * I (a
    /// placeholder: set it from the odometry noise you actually have).
    pub fn new(n: usize) -> Self {
        Self {
            forgetting: default_forgetting(),
            initial_covariance: default_initial_covariance(),
            measurement_noise: vec![1e-4; n],
            max_covariance_trace: None,
            min_excitation: default_min_excitation(),
            gate_probability: None,
            max_consecutive_rejections: default_max_consecutive_rejections(),
            reset_covariance_on_regime_change: true,
            regime_change_grace: default_regime_change_grace(),
        }
    }

    /// Checks the settings for k coefficients and n measurement dimensions;
    /// the error message names the offending field.
    pub fn validate(&self, k: usize, n: usize) -> Result<(), RlsError> {
        let bad = |msg: String| Err(RlsError::InvalidConfig(msg));
        if k == 0 {
            return bad("number of coefficients k must be at least 1, got 0".into());
        }
        if n == 0 {
            return bad("measurement dimension n must be at least 1, got 0".into());
        }
        let g = self.forgetting;
        if !(g.is_finite() && g > 0.0 && g <= 1.0) {
            return bad(format!("forgetting must be in (0, 1], got {g}"));
        }
        let p0 = self.initial_covariance;
        if !(p0.is_finite() && p0 > 0.0) {
            return bad(format!("initial_covariance must be finite and > 0, got {p0}"));
        }
        if self.measurement_noise.len() != n {
            return bad(format!("measurement_noise must have length n = {n}, got {}", self.measurement_noise.len()));
        }
        if let Some((i, r)) = self.measurement_noise.iter().enumerate().find(|(_, r)| !(r.is_finite() && **r > 0.0)) {
            return bad(format!("measurement_noise[{i}] must be finite and > 0, got {r}"));
        }
        if let Some(b) = self.max_covariance_trace {
            if !(b.is_finite() && b > 0.0) {
                return bad(format!("max_covariance_trace must be finite and > 0, got {b}"));
            }
        }
        let m = self.min_excitation;
        if !(m.is_finite() && m >= 0.0) {
            return bad(format!("min_excitation must be finite and >= 0, got {m}"));
        }
        if let Some(p) = self.gate_probability {
            if !(p > 0.0 && p < 1.0) {
                return bad(format!("gate_probability must be in (0, 1), got {p}"));
            }
        }
        // The estimator keeps one run of gated samples to learn from.
        if self.max_consecutive_rejections > MAX_RUN {
            return bad(format!("max_consecutive_rejections must be at most {MAX_RUN}, got {}", self.max_consecutive_rejections));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn message(config: &RlsConfig, k: usize, n: usize) -> String {
        match config.validate(k, n) {
            Err(RlsError::InvalidConfig(m)) => m,
            other => panic!("expected InvalidConfig, got {other:?}"),
        }
    }

    #[test]
    fn defaults_are_valid() {
        let c = RlsConfig::new(6);
        assert_eq!(c.forgetting, 0.95);
        assert_eq!(c.initial_covariance, 1.0);
        assert_eq!(c.measurement_noise, vec![1e-4; 6]);
        assert_eq!(c.max_consecutive_rejections, 5);
        c.validate(8, 6).unwrap();
    }

    #[test]
    fn validation_errors_name_the_field() {
        let base = RlsConfig::new(3);
        let cases: Vec<(RlsConfig, &str)> = vec![
            (RlsConfig { forgetting: 1.2, ..base.clone() }, "forgetting must be in (0, 1], got 1.2"),
            (RlsConfig { forgetting: 0.0, ..base.clone() }, "forgetting"),
            (RlsConfig { forgetting: f64::NAN, ..base.clone() }, "forgetting"),
            (RlsConfig { initial_covariance: -1.0, ..base.clone() }, "initial_covariance"),
            (RlsConfig { measurement_noise: vec![1e-4; 2], ..base.clone() }, "measurement_noise must have length n = 3, got 2"),
            (RlsConfig { measurement_noise: vec![1e-4, 0.0, 1e-4], ..base.clone() }, "measurement_noise[1]"),
            (RlsConfig { max_covariance_trace: Some(f64::INFINITY), ..base.clone() }, "max_covariance_trace"),
            (RlsConfig { min_excitation: -1.0, ..base.clone() }, "min_excitation"),
            (RlsConfig { gate_probability: Some(1.0), ..base.clone() }, "gate_probability"),
        ];
        for (config, needle) in cases {
            let m = message(&config, 4, 3);
            assert!(m.contains(needle), "{m:?} does not mention {needle:?}");
        }
        assert!(message(&base, 0, 3).contains("k"));
        assert!(message(&RlsConfig::new(0), 4, 0).contains("n"));
    }

    #[test]
    fn serde_round_trip() {
        let c = RlsConfig {
            forgetting: 0.9,
            initial_covariance: 2.5,
            measurement_noise: vec![1e-3, 2e-3],
            max_covariance_trace: Some(10.0),
            min_excitation: 1e-9,
            gate_probability: Some(0.999),
            max_consecutive_rejections: 7,
            reset_covariance_on_regime_change: false,
            regime_change_grace: 3,
        };
        let json = serde_json::to_string(&c).unwrap();
        let back: RlsConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn serde_fills_defaults_and_rejects_unknown_fields() {
        let c: RlsConfig = serde_json::from_str(r#"{"measurement_noise": [0.01, 0.02]}"#).unwrap();
        assert_eq!(c, RlsConfig { measurement_noise: vec![0.01, 0.02], ..RlsConfig::new(2) });
        let err = serde_json::from_str::<RlsConfig>(r#"{"measurement_noise": [0.01], "forgeting": 0.9}"#).unwrap_err();
        assert!(err.to_string().contains("forgeting"), "{err}");
        // measurement_noise has no default.
        assert!(serde_json::from_str::<RlsConfig>("{}").is_err());
    }
}
