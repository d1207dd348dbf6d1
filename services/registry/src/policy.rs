//! What the registry does with a contribution, decided without I/O: create
//! the entry, fuse into it, or reject with a reason. [`crate::store`] runs
//! the decision inside a write transaction.

use crate::fusion::{consistency_gate, covariance_intersection, Estimate, FusionError};
use grip_proto::msg::{Contribution, RegistryEntry};
use grip_proto::{Message, ModelId, SCHEMA_VERSION};
use std::fmt;

/// The registry's acceptance rules.
#[derive(Clone, Debug, PartialEq)]
pub struct Policy {
    /// Model ids accepted; empty accepts any.
    pub models: Vec<ModelId>,
    /// Chi-square probability of the consistency gate, in (0, 1).
    pub gate_probability: f64,
    /// Fewest transitions a contribution must be based on.
    pub min_samples: u64,
}

impl Default for Policy {
    fn default() -> Self {
        Policy { models: Vec::new(), gate_probability: 0.999, min_samples: 10 }
    }
}

impl Policy {
    /// Refuses values the rules cannot work with, naming the option.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.gate_probability > 0.0 && self.gate_probability < 1.0) {
            return Err(format!("--gate-probability must be in (0, 1), got {}", self.gate_probability));
        }
        Ok(())
    }

    fn accepts(&self, model: &ModelId) -> bool {
        self.models.is_empty() || self.models.contains(model)
    }
}

/// Why a contribution was not fused. The text of a rejected outcome is
/// `"<label>: <detail>"`; [`Rejection::label_of`] reads the label back.
#[derive(Clone, Debug, PartialEq)]
pub enum Rejection {
    UnknownModel(ModelId),
    TooFewSamples {
        samples: u64,
        min: u64,
    },
    DimensionMismatch {
        expected: usize,
        got: usize,
    },
    NotPositiveDefinite(String),
    Inconsistent {
        d2: f64,
        threshold: f64,
        probability: f64,
    },
    /// Failed message validation (for contributions that did not come through `decode`).
    Invalid(String),
}

impl Rejection {
    /// Every label, for counters and for [`Rejection::label_of`].
    pub const LABELS: [&'static str; 6] =
        ["unknown_model", "too_few_samples", "dimension_mismatch", "not_positive_definite", "inconsistent", "invalid_field"];

    pub fn label(&self) -> &'static str {
        match self {
            Rejection::UnknownModel(_) => "unknown_model",
            Rejection::TooFewSamples { .. } => "too_few_samples",
            Rejection::DimensionMismatch { .. } => "dimension_mismatch",
            Rejection::NotPositiveDefinite(_) => "not_positive_definite",
            Rejection::Inconsistent { .. } => "inconsistent",
            Rejection::Invalid(_) => "invalid_field",
        }
    }

    /// The label at the start of a rejected outcome's text.
    pub fn label_of(text: &str) -> Option<&'static str> {
        let head = text.split(':').next().unwrap_or(text);
        Self::LABELS.iter().copied().find(|l| *l == head)
    }
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: ", self.label())?;
        match self {
            Rejection::UnknownModel(m) => write!(f, "model {m} is not served by this registry"),
            Rejection::TooFewSamples { samples, min } => write!(f, "{samples} samples, at least {min} needed"),
            Rejection::DimensionMismatch { expected, got } => write!(f, "{got} coefficients, the model's entries have {expected}"),
            Rejection::NotPositiveDefinite(why) => write!(f, "{why}"),
            Rejection::Inconsistent { d2, threshold, probability } => {
                write!(f, "d2 = {d2:.4} exceeds {threshold:.4} (chi-square {probability} quantile)")
            }
            Rejection::Invalid(why) => write!(f, "{why}"),
        }
    }
}

/// What to do with a contribution.
#[derive(Clone, Debug, PartialEq)]
pub enum Decision {
    Create(RegistryEntry),
    Fuse(RegistryEntry),
    Reject(Rejection),
}

/// Decides about `c` given the current entry for its (model, terrain) and
/// the width `model_k` of the model's other entries, if any. An error means
/// the *stored* entry is unusable, which is the registry's fault, not the
/// contributor's.
pub fn decide(
    current: Option<&RegistryEntry>,
    model_k: Option<usize>,
    c: &Contribution,
    policy: &Policy,
    now: f64,
) -> Result<Decision, FusionError> {
    let reject = |r| Ok(Decision::Reject(r));
    if c.schema_version != SCHEMA_VERSION {
        return reject(Rejection::Invalid(format!("schema_version {} (this build speaks {SCHEMA_VERSION})", c.schema_version)));
    }
    if let Err((field, why)) = c.validate() {
        return reject(Rejection::Invalid(format!("{field}: {why}")));
    }
    if !policy.accepts(&c.model_id) {
        return reject(Rejection::UnknownModel(c.model_id.clone()));
    }
    if c.samples < policy.min_samples {
        return reject(Rejection::TooFewSamples { samples: c.samples, min: policy.min_samples });
    }
    let k = c.alpha.len();
    let expected = current.map(|e| e.alpha.len()).or(model_k);
    if let Some(expected) = expected.filter(|e| *e != k) {
        return reject(Rejection::DimensionMismatch { expected, got: k });
    }
    let incoming = match Estimate::new(&c.alpha, &c.covariance) {
        Ok(e) => e,
        Err(e) => return reject(Rejection::NotPositiveDefinite(e.to_string())),
    };
    let Some(entry) = current else {
        return Ok(Decision::Create(RegistryEntry {
            schema_version: SCHEMA_VERSION,
            model_id: c.model_id.clone(),
            terrain: c.terrain.clone(),
            alpha: incoming.alpha().to_vec(),
            covariance: incoming.covariance(),
            revision: 1,
            contributions: 1,
            contributors: vec![c.robot.clone()],
            created: now,
            updated: now,
        }));
    };
    let stored = Estimate::new(&entry.alpha, &entry.covariance)?;
    let gate = consistency_gate(&stored, &incoming, policy.gate_probability)?;
    if !gate.consistent() {
        return reject(Rejection::Inconsistent { d2: gate.d2, threshold: gate.threshold, probability: policy.gate_probability });
    }
    let fused = covariance_intersection(&stored, &incoming)?.estimate;
    let mut contributors = entry.contributors.clone();
    if !contributors.contains(&c.robot) {
        contributors.push(c.robot.clone());
    }
    Ok(Decision::Fuse(RegistryEntry {
        alpha: fused.alpha().to_vec(),
        covariance: fused.covariance(),
        revision: entry.revision + 1,
        contributions: entry.contributions + 1,
        contributors,
        updated: now,
        ..entry.clone()
    }))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn contribution(robot: &str, alpha: Vec<f64>) -> Contribution {
        let k = alpha.len();
        let mut covariance = vec![0.0; k * k];
        for i in 0..k {
            covariance[i * k + i] = 0.1;
        }
        Contribution {
            schema_version: SCHEMA_VERSION,
            model_id: ModelId::from_digest(&[7; 16]),
            terrain: "ice".into(),
            robot: robot.into(),
            alpha,
            covariance,
            samples: 50,
            stamp: 1.0,
        }
    }

    fn created(c: &Contribution) -> RegistryEntry {
        match decide(None, None, c, &Policy::default(), 10.0).unwrap() {
            Decision::Create(e) => e,
            d => panic!("expected create, got {d:?}"),
        }
    }

    #[test]
    fn create_then_fuse_counts_contributors_once() {
        let a = contribution("a", vec![1.0, 2.0]);
        let e = created(&a);
        assert_eq!((e.revision, e.contributions, e.created, e.updated), (1, 1, 10.0, 10.0));
        let Decision::Fuse(f) = decide(Some(&e), Some(2), &a, &Policy::default(), 20.0).unwrap() else { panic!() };
        assert_eq!((f.revision, f.contributions, f.created, f.updated), (2, 2, 10.0, 20.0));
        assert_eq!(f.contributors, ["a"]);
        let b = contribution("b", vec![1.05, 2.0]);
        let Decision::Fuse(g) = decide(Some(&f), Some(2), &b, &Policy::default(), 30.0).unwrap() else { panic!() };
        assert_eq!(g.contributors, ["a", "b"]);
    }

    #[test]
    fn each_rule_rejects_with_its_label() {
        let label =
            |current: Option<&RegistryEntry>, model_k, c: &Contribution, p: &Policy| match decide(current, model_k, c, p, 0.0).unwrap() {
                Decision::Reject(r) => {
                    let text = r.to_string();
                    assert_eq!(Rejection::label_of(&text), Some(r.label()), "{text}");
                    r.label()
                }
                d => panic!("expected a rejection, got {d:?}"),
            };
        let c = contribution("a", vec![1.0, 2.0]);
        let only_other = Policy { models: vec![ModelId::from_digest(&[1; 16])], ..Policy::default() };
        assert_eq!(label(None, None, &c, &only_other), "unknown_model");
        let few = Contribution { samples: 3, ..c.clone() };
        assert_eq!(label(None, None, &few, &Policy::default()), "too_few_samples");
        assert_eq!(label(None, Some(3), &c, &Policy::default()), "dimension_mismatch");
        let e = created(&c);
        let wide = contribution("a", vec![1.0, 2.0, 3.0]);
        assert_eq!(label(Some(&e), Some(2), &wide, &Policy::default()), "dimension_mismatch");
        let far = contribution("b", vec![10.0, 2.0]);
        assert_eq!(label(Some(&e), Some(2), &far, &Policy::default()), "inconsistent");
        let indefinite = Contribution { covariance: vec![1.0, 2.0, 2.0, 1.0], ..c.clone() };
        assert_eq!(label(None, None, &indefinite, &Policy::default()), "not_positive_definite");
        let nan = Contribution { alpha: vec![f64::NAN, 1.0], ..c.clone() };
        assert_eq!(label(None, None, &nan, &Policy::default()), "invalid_field");
    }

    #[test]
    fn inconsistent_text_names_d2_and_threshold() {
        let r = Rejection::Inconsistent { d2: 50.0, threshold: 13.8155, probability: 0.999 };
        assert_eq!(r.to_string(), "inconsistent: d2 = 50.0000 exceeds 13.8155 (chi-square 0.999 quantile)");
        assert_eq!(Rejection::label_of("nonsense"), None);
    }

    #[test]
    fn policy_validation_names_the_option() {
        assert!(Policy::default().validate().is_ok());
        let bad = Policy { gate_probability: 1.0, ..Policy::default() };
        assert!(bad.validate().unwrap_err().contains("--gate-probability"));
    }
}
