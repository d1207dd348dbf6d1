//! What the registry does with a contribution, decided without I/O: create
//! the entry, fuse into it, open a new version of the terrain, or reject
//! with a reason. [`crate::store`] runs the decision inside a write
//! transaction.
//!
//! # The entry's model
//!
//! An entry is the fleet's belief `(alpha, P)` about one (model, terrain).
//! It is the **random-effects mean of the reports behind it**: each robot
//! report `(a_c, P_c)` is one segment's least-squares fit over the robot's
//! own transitions (`grip_rls::SegmentFit`), so reports of different
//! segments are independent data, and
//!
//! ```text
//! W_c = (P_c + (s + q age_c) I)^-1,   P = (sum W_c)^-1,   alpha = P sum W_c a_c
//! ```
//!
//! The entry keeps its reports ([`Belief`]). A report of the same robot on
//! at least as many transitions as its latest continues that segment (or
//! is a resend) and replaces it; one on fewer is a new segment. One robot
//! keeps at most [`MAX_REPORTS_PER_ROBOT`], an entry at most
//! [`MAX_CONTRIBUTORS`]. Repeats therefore never count twice, and one
//! robot's weight is bounded, which is what covariance intersection gave
//! before: but CI chooses a weight that minimises trace P, which often
//! jumps to the newest single report instead of averaging, so the entry's
//! error did not fall as robots contributed (`grip eval fleet`). The
//! consistency gate compares a report with the mean of the *other* reports,
//! so a robot's own earlier report of the segment does not vouch for it.
//!
//! Terrain changes: rain on turf, a groomed rink, wear; and robots differ.
//! Three mechanisms say so:
//!
//! - **Slow drift.** Between confirmations the coefficients are a random
//!   walk, `alpha(t + dt) = alpha(t) + w`, `w ~ N(0, q dt I)`: a report
//!   `age` seconds old is believed with `q age` more variance, in the gate
//!   and in the mean, and an entry with `P + q dt I` when it seeds a robot
//!   `dt` after its last change. `q` (the entry's `drift`) starts from a
//!   prior (the first report's mean variance per
//!   [`Policy::drift_prior_seconds`]) and is then estimated from the
//!   contributions it fuses: under the model
//!   `E |a_c - a_o|^2 = tr(P_o + P_c) + k s + k q dt` (`a_o`, `P_o` the other
//!   reports' mean, `dt` since the newest of them), so each fused
//!   contribution gives the moment estimate
//!   `max(0, |a_c - a_o|^2 - tr(P_o + P_c) - k s) / (k dt)` and `q` follows
//!   them (exponential average, weight [`DRIFT_GAIN`]).
//! - **Robots that drive differently.** The function encoder is an
//!   approximation, so the coefficients that fit a robot's data best
//!   depend on how it drove (turning, speed); honest reports of one terrain
//!   scatter by more than their own covariances. As in a random-effects
//!   meta-analysis, a report estimates the terrain's coefficients with
//!   `P_c + s I`, `s` (the entry's `spread`) the variance between reports;
//!   `s` starts at the first report's own mean variance and follows the
//!   moment estimate `max(0, |a_c - a_o|^2 - tr(P_o + P_c) - k q dt) / k`
//!   of each fused contribution. Only fused contributions move either (and
//!   not the one report of a robot alone on a terrain, which has nothing to
//!   be compared with): a refused one leaves the entry as it was, so no
//!   sender can widen the gate by sending nonsense.
//! - **A regime change.** A contribution the gate refuses is kept as
//!   evidence: contributions that disagree with the entry but agree with
//!   each other (the same gate against their own mean) form a *forming
//!   version*, itself the mean of its reports; when
//!   [`Policy::version_after`] contributions joined it within
//!   [`Policy::version_window`] seconds, it becomes the terrain's new
//!   version and the old one is retired to the history. One outlier, or
//!   outliers that disagree with each other, start the forming version
//!   over instead. Two regimes are never averaged: a report joins only the
//!   version it is consistent with.
//!
//! One file: one decision, `decide`, with the types it reads and returns
//! and its private helpers, all without I/O; the model above documents it,
//! and about 340 of the lines are tests, one or more for each mechanism.

use crate::fusion::{consistency_gate, random_effects_mean, Estimate, FusionError};
use grip_proto::msg::{Contribution, FusedReport, RegistryEntry};
use grip_proto::{Message, ModelId, MAX_CONTRIBUTORS, SCHEMA_VERSION};
use std::fmt;

/// Weight of one fused contribution's moment estimates in the entry's `drift` and `spread`.
pub const DRIFT_GAIN: f64 = 0.2;

/// A contribution's covariance must have its eigenvalues in this range
/// and a condition number below [`MAX_CONDITION`]: outside it a robot either
/// claims knowledge no odometry gives or knows nothing, and inverting it
/// (the gate, the fusion) would lose all precision or overflow.
pub const VARIANCE_RANGE: (f64, f64) = (1e-12, 1e6);
/// Largest ratio of a contribution covariance's largest to smallest
/// eigenvalue (see [`VARIANCE_RANGE`]).
pub const MAX_CONDITION: f64 = 1e12;

/// Reports one robot keeps in an entry: its latest segments. A robot's
/// reports are new data only when they are new segments, and this bounds
/// how much one robot (or one that numbers its segments wrongly) can
/// weigh against the rest of the fleet.
pub const MAX_REPORTS_PER_ROBOT: usize = 8;

/// The robot name of the one report an entry stored before reports were
/// kept stands for (see [`Belief::reports`]).
pub const EARLIER_ENTRY: &str = "_entry";

/// A contribution less than this many seconds after the entry's last change
/// says nothing about drift (its `dt` is too short to divide by).
pub const MIN_DRIFT_INTERVAL: f64 = 1.0;

/// The registry's acceptance rules.
#[derive(Clone, Debug, PartialEq)]
pub struct Policy {
    /// Model ids accepted; empty accepts any.
    pub models: Vec<ModelId>,
    /// Chi-square probability of the consistency gate, in (0, 1).
    pub gate_probability: f64,
    /// Fewest transitions a contribution must be based on.
    pub min_samples: u64,
    /// Mutually consistent contributions that disagree with the entry and
    /// open a new version of the terrain.
    pub version_after: u64,
    /// Seconds from a forming version's first contribution within which
    /// the rest must arrive; older evidence is dropped.
    pub version_window: f64,
    /// The drift prior: an unconfirmed entry's variance grows by its own
    /// mean diagonal in this many seconds, until fused contributions say
    /// how fast the terrain really drifts.
    pub drift_prior_seconds: f64,
    /// History records kept per (model, terrain); older ones are dropped.
    pub history_keep: u64,
}

impl Default for Policy {
    fn default() -> Self {
        Policy {
            models: Vec::new(),
            gate_probability: 0.999,
            min_samples: 10,
            version_after: 3,
            version_window: 60.0,
            drift_prior_seconds: 120.0,
            history_keep: 20_000,
        }
    }
}

impl Policy {
    /// Refuses values the rules cannot work with, naming the option.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.gate_probability > 0.0 && self.gate_probability < 1.0) {
            return Err(format!("--gate-probability must be in (0, 1), got {}", self.gate_probability));
        }
        if self.version_after == 0 {
            return Err("--version-after must be at least 1".into());
        }
        if !(self.version_window.is_finite() && self.version_window > 0.0) {
            return Err(format!("--version-window must be a positive number of seconds, got {}", self.version_window));
        }
        if !(self.drift_prior_seconds.is_finite() && self.drift_prior_seconds > 0.0) {
            return Err(format!("--drift-prior-seconds must be a positive number of seconds, got {}", self.drift_prior_seconds));
        }
        Ok(())
    }

    fn accepts(&self, model: &ModelId) -> bool {
        self.models.is_empty() || self.models.contains(model)
    }

    /// The prior drift of a new version with covariance `cov` (row-major k x k).
    fn prior_drift(&self, cov: &[f64], k: usize) -> f64 {
        (0..k).map(|i| cov[i * k + i]).sum::<f64>() / k as f64 / self.drift_prior_seconds
    }
}

/// Why a contribution was not fused. The text of a rejected outcome is
/// `"<label>: <detail>"`; [`Rejection::label_of`] reads the label back.
#[derive(Clone, Debug, PartialEq)]
pub enum Rejection {
    /// The contribution's model is not among [`Policy::models`] (a list
    /// that is not empty).
    UnknownModel(ModelId),
    /// The contribution rests on fewer transitions than [`Policy::min_samples`].
    TooFewSamples {
        /// Transitions the contribution is based on.
        samples: u64,
        /// Fewest the policy accepts.
        min: u64,
    },
    /// The contribution's `k` differs from that of the entry, or of the
    /// model's other entries.
    DimensionMismatch {
        /// Coefficients the model's entries have.
        expected: usize,
        /// Coefficients the contribution has.
        got: usize,
    },
    /// The contribution's `(alpha, P)` failed [`Estimate::new`]'s checks
    /// (non-finite, asymmetric or not positive definite); the text says which.
    NotPositiveDefinite(String),
    /// Eigenvalues or condition number outside [`VARIANCE_RANGE`], [`MAX_CONDITION`].
    ImplausibleCovariance(String),
    /// Refused by the gate against the current version; kept as evidence
    /// for a new one (`evidence` of `needed` so far).
    Inconsistent {
        /// Squared Mahalanobis distance to the mean of the entry's other reports.
        d2: f64,
        /// The chi-square quantile `d2` exceeded.
        threshold: f64,
        /// The gate probability the quantile is for ([`Policy::gate_probability`]).
        probability: f64,
        /// Contributions in the forming version, this one included.
        evidence: u64,
        /// Contributions that make it the new version ([`Policy::version_after`]).
        needed: u64,
    },
    /// Failed message validation (for contributions that did not come through `decode`).
    Invalid(String),
    /// The payload names another robot than the key it was sent on.
    WrongRobot {
        /// The key expression the contribution arrived on.
        key: String,
        /// The robot the contribution names.
        payload: String,
    },
    /// The robot sent more than its rate limit allows; nothing was read or stored.
    RateLimited {
        /// The robot that was refused.
        robot: String,
        /// Its sustained limit, contributions per second.
        per_second: f64,
        /// Its burst allowance, contributions.
        burst: f64,
    },
}

impl Rejection {
    /// Every label, for counters and for [`Rejection::label_of`].
    pub const LABELS: [&'static str; 9] = [
        "unknown_model",
        "too_few_samples",
        "dimension_mismatch",
        "not_positive_definite",
        "implausible_covariance",
        "inconsistent",
        "invalid_field",
        "wrong_robot",
        "rate_limited",
    ];

    /// The reason's short name (one of [`Rejection::LABELS`]), used in
    /// counters (`contributions.rejected.<label>`) and at the start of the text.
    pub fn label(&self) -> &'static str {
        match self {
            Rejection::UnknownModel(_) => "unknown_model",
            Rejection::TooFewSamples { .. } => "too_few_samples",
            Rejection::DimensionMismatch { .. } => "dimension_mismatch",
            Rejection::NotPositiveDefinite(_) => "not_positive_definite",
            Rejection::ImplausibleCovariance(_) => "implausible_covariance",
            Rejection::Inconsistent { .. } => "inconsistent",
            Rejection::Invalid(_) => "invalid_field",
            Rejection::WrongRobot { .. } => "wrong_robot",
            Rejection::RateLimited { .. } => "rate_limited",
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
            Rejection::NotPositiveDefinite(why) | Rejection::ImplausibleCovariance(why) => write!(f, "{why}"),
            Rejection::Inconsistent { d2, threshold, probability, evidence, needed } => {
                write!(
                    f,
                    "d2 = {d2:.4} exceeds {threshold:.4} (chi-square {probability} quantile); evidence of a new version: {evidence} of {needed}"
                )
            }
            Rejection::Invalid(why) => write!(f, "{why}"),
            Rejection::WrongRobot { key, payload } => write!(f, "sent on {key}, the contribution names robot {payload:?}"),
            Rejection::RateLimited { robot, per_second, burst } => {
                write!(f, "robot {robot} is over its limit of {per_second} contributions a second (burst {burst})")
            }
        }
    }
}

/// One version of a (model, terrain): the entry and the reports it is the
/// random-effects mean of.
#[derive(Clone, Debug, PartialEq)]
pub struct Belief {
    /// The version as stored and served: the mean `(alpha, P)`, its
    /// revision, drift, spread and contributors.
    pub entry: RegistryEntry,
    /// Oldest received first. Empty for an entry stored before reports were
    /// kept: it then stands for one report of its own ([`EARLIER_ENTRY`]).
    pub reports: Vec<FusedReport>,
}

/// What the registry knows about one (model, terrain) before a contribution.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TerrainState {
    /// The current version.
    pub current: Option<Belief>,
    /// Contributions that disagree with it (see the module docs).
    pub forming: Option<Belief>,
}

impl TerrainState {
    /// The state the store holds after `decision` (for replays of a history).
    pub fn apply(&mut self, decision: Decision) {
        match decision {
            Decision::Create(b) | Decision::Fuse(b) => self.current = Some(b),
            Decision::Reject { forming, .. } => {
                if forming.is_some() {
                    self.forming = forming;
                }
            }
            Decision::NewVersion { entry, .. } => {
                self.current = Some(entry);
                self.forming = None;
            }
        }
    }
}

/// What to do with a contribution.
#[derive(Clone, Debug, PartialEq)]
pub enum Decision {
    /// No entry yet: this belief, from the contribution alone, is the first
    /// version.
    Create(Belief),
    /// The contribution passed the gate (or only grew the entry's one
    /// report): this belief, its report included, replaces the current version.
    Fuse(Belief),
    /// Not fused. `forming`: the forming version to store now (`None`:
    /// leave it as it is).
    Reject {
        /// Why it was not fused.
        rejection: Rejection,
        /// The forming version to store, if it changed.
        forming: Option<Belief>,
    },
    /// `entry` replaces `retired` as the current version; the forming
    /// version is used up.
    NewVersion {
        /// The new current version (version number one higher).
        entry: Belief,
        /// The version it replaces, for the history.
        retired: RegistryEntry,
    },
}

/// `entry`'s belief at `now`: its covariance plus the drift since its last change.
pub fn predicted(entry: &RegistryEntry, now: f64) -> Result<Estimate, FusionError> {
    Estimate::new(&entry.alpha, &entry.covariance_at(now))
}

/// `list` with `robot` added at the end if new, the oldest dropped beyond
/// [`MAX_CONTRIBUTORS`].
fn with_robot(list: &[String], robot: &str) -> Vec<String> {
    let mut out = list.to_vec();
    if !out.iter().any(|r| r == robot) {
        out.push(robot.to_owned());
    }
    let excess = out.len().saturating_sub(MAX_CONTRIBUTORS);
    out.drain(..excess);
    out
}

/// The reports `belief` is the mean of: an entry stored before reports were
/// kept stands for one report, its own coefficients and covariance (which
/// already hold the spread: counted twice there, on the safe side), never
/// replaced by a robot's report.
fn reports_of(belief: &Belief) -> Vec<FusedReport> {
    if !belief.reports.is_empty() {
        return belief.reports.clone();
    }
    let e = &belief.entry;
    vec![FusedReport {
        robot: EARLIER_ENTRY.into(),
        alpha: e.alpha.clone(),
        covariance: e.covariance.clone(),
        samples: u64::MAX,
        fit: None,
        received: e.updated,
    }]
}

/// Where in `reports` the report `c` replaces: the robot's latest of the
/// same fit, when `c` rests on at least as many transitions (the fit,
/// grown, or sent again). Another fit, or one on fewer transitions (the
/// robot started it again), is new data.
fn replaced_by(reports: &[FusedReport], c: &Contribution) -> Option<usize> {
    let same_fit = |r: &FusedReport| r.robot == c.robot && r.fit == c.fit;
    let latest = reports.iter().enumerate().filter(|(_, r)| same_fit(r)).max_by(|a, b| a.1.received.total_cmp(&b.1.received));
    latest.filter(|(_, r)| r.samples <= c.samples).map(|(i, _)| i)
}

/// The reports of `belief` that `c` leaves standing: all but the one it
/// replaces ([`replaced_by`]).
fn others_than(belief: &Belief, c: &Contribution) -> Vec<FusedReport> {
    let mut reports = reports_of(belief);
    if let Some(i) = replaced_by(&reports, c) {
        reports.remove(i);
    }
    reports
}

/// `others` (oldest first) with `report` added at the end: the robot keeps
/// at most [`MAX_REPORTS_PER_ROBOT`], the entry at most [`MAX_CONTRIBUTORS`],
/// the oldest going first.
fn with_report(mut others: Vec<FusedReport>, report: FusedReport) -> Vec<FusedReport> {
    let robot = report.robot.clone();
    others.push(report);
    while others.iter().filter(|r| r.robot == robot).count() > MAX_REPORTS_PER_ROBOT {
        let oldest = others.iter().position(|r| r.robot == robot);
        others.remove(oldest.unwrap_or(0));
    }
    let excess = others.len().saturating_sub(MAX_CONTRIBUTORS);
    others.drain(..excess);
    others
}

/// The random-effects mean of `reports` at `now`: each believed with its
/// own covariance plus `spread + drift * age` on every coefficient.
pub fn mean_of(reports: &[FusedReport], spread: f64, drift: f64, now: f64) -> Result<Estimate, FusionError> {
    let parts = reports
        .iter()
        .map(|r| Ok((Estimate::new(&r.alpha, &r.covariance)?, spread + drift * (now - r.received).max(0.0))))
        .collect::<Result<Vec<_>, FusionError>>()?;
    random_effects_mean(&parts)
}

/// `entry` made the mean of `reports` at `now` (its spread and drift as given).
fn remeaned(entry: RegistryEntry, reports: Vec<FusedReport>, now: f64) -> Result<Belief, FusionError> {
    let mean = mean_of(&reports, entry.spread, entry.drift, now)?;
    Ok(Belief { entry: RegistryEntry { alpha: mean.alpha().to_vec(), covariance: mean.covariance(), updated: now, ..entry }, reports })
}

/// Decides about `c` given what is stored for its (model, terrain) and the
/// width `model_k` of the model's other entries, if any. An error means a
/// *stored* entry is unusable, which is the registry's fault, not the
/// contributor's.
pub fn decide(state: &TerrainState, model_k: Option<usize>, c: &Contribution, policy: &Policy, now: f64) -> Result<Decision, FusionError> {
    let reject = |rejection| Ok(Decision::Reject { rejection, forming: None });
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
    let expected = state.current.as_ref().map(|b| b.entry.alpha.len()).or(model_k);
    if let Some(expected) = expected.filter(|e| *e != k) {
        return reject(Rejection::DimensionMismatch { expected, got: k });
    }
    let incoming = match Estimate::new(&c.alpha, &c.covariance) {
        Ok(e) => e,
        Err(e) => return reject(Rejection::NotPositiveDefinite(e.to_string())),
    };
    let (low, high) = incoming.eigenvalue_range();
    let (min, max) = VARIANCE_RANGE;
    if !(low >= min && high <= max && high <= MAX_CONDITION * low) {
        return reject(Rejection::ImplausibleCovariance(format!(
            "covariance eigenvalues {low:.3e} to {high:.3e} (condition {:.3e}); allowed {min:e} to {max:e}, condition at most {MAX_CONDITION:e}",
            high / low
        )));
    }
    let report = FusedReport {
        robot: c.robot.clone(),
        alpha: c.alpha.clone(),
        covariance: c.covariance.clone(),
        samples: c.samples,
        fit: c.fit,
        received: now,
    };
    // A first report: the spread between reports is taken to be as large
    // as its own uncertainty until other reports measure it.
    let spread = state.current.as_ref().map_or_else(|| mean_variance(&incoming), |b| b.entry.spread);
    let as_terrain = widened(&incoming, spread)?;
    let fresh = |version: u32, revision: u64| Belief {
        entry: RegistryEntry {
            schema_version: SCHEMA_VERSION,
            model_id: c.model_id.clone(),
            terrain: c.terrain.clone(),
            alpha: as_terrain.alpha().to_vec(),
            covariance: as_terrain.covariance(),
            revision,
            version,
            drift: policy.prior_drift(&c.covariance, k),
            spread,
            contributions: 1,
            contributors: vec![c.robot.clone()],
            created: now,
            updated: now,
        },
        reports: vec![report.clone()],
    };
    let Some(current) = &state.current else {
        return Ok(Decision::Create(fresh(1, 1)));
    };
    let entry = &current.entry;
    let confirmed = |drift: f64, spread: f64| RegistryEntry {
        revision: entry.revision + 1,
        drift,
        spread,
        contributions: entry.contributions + 1,
        contributors: with_robot(&entry.contributors, &c.robot),
        ..entry.clone()
    };
    // The gate compares the report with the mean of every *other* report:
    // the robot's own earlier report of this segment would pull the mean
    // towards it.
    let others = others_than(current, c);
    if others.is_empty() {
        // The only report was this segment's own, now grown: nothing to
        // compare it with, and nothing it says about the spread or drift.
        return Ok(Decision::Fuse(remeaned(confirmed(entry.drift, entry.spread), vec![report.clone()], now)?));
    }
    let reference = mean_of(&others, entry.spread, entry.drift, now)?;
    let gate = consistency_gate(&reference, &as_terrain, policy.gate_probability)?;
    if gate.consistent() {
        let last_confirmed = others.iter().map(|r| r.received).fold(f64::NEG_INFINITY, f64::max);
        let unaged = mean_of(&others, entry.spread, 0.0, now)?;
        let (drift, spread) = updated_moments(&unaged, last_confirmed, entry.drift, entry.spread, &incoming, now);
        return Ok(Decision::Fuse(remeaned(confirmed(drift, spread), with_report(others, report.clone()), now)?));
    }
    // Disagreement: evidence for a new version, if it agrees with the
    // evidence so far; otherwise the evidence starts over from it.
    let next = entry.version + 1;
    let joined = match state.forming.as_ref().filter(|f| f.entry.version == next && now - f.entry.created <= policy.version_window) {
        Some(forming) => {
            let so_far = Estimate::new(&forming.entry.alpha, &forming.entry.covariance)?;
            if consistency_gate(&so_far, &as_terrain, policy.gate_probability)?.consistent() {
                let reports = others_than(forming, c);
                let grown = RegistryEntry {
                    contributions: forming.entry.contributions + 1,
                    contributors: with_robot(&forming.entry.contributors, &c.robot),
                    ..forming.entry.clone()
                };
                Some(remeaned(grown, with_report(reports, report.clone()), now)?)
            } else {
                None
            }
        }
        None => None,
    };
    let forming = joined.unwrap_or_else(|| fresh(next, 0));
    if forming.entry.contributions >= policy.version_after {
        let Belief { entry: f, reports } = forming;
        let drift = policy.prior_drift(&f.covariance, k);
        return Ok(Decision::NewVersion {
            entry: Belief { entry: RegistryEntry { revision: entry.revision + 1, drift, created: now, updated: now, ..f }, reports },
            retired: entry.clone(),
        });
    }
    Ok(Decision::Reject {
        rejection: Rejection::Inconsistent {
            d2: gate.d2,
            threshold: gate.threshold,
            probability: policy.gate_probability,
            evidence: forming.entry.contributions,
            needed: policy.version_after,
        },
        forming: Some(forming),
    })
}

fn mean_variance(e: &Estimate) -> f64 {
    e.trace() / e.k() as f64
}

/// `e` with `spread` added to every coefficient's variance.
fn widened(e: &Estimate, spread: f64) -> Result<Estimate, FusionError> {
    Estimate::new(e.alpha(), &grip_proto::msg::plus_diagonal(e.covariance(), e.k(), spread))
}

/// The entry's drift and spread after fusing `incoming` (its own
/// covariance, before the spread; see the module docs). `reference` is the
/// other reports' mean without drift, last confirmed at `since`: under the
/// model `E |a_c - a_r|^2 = tr(P_r + P_c) + k s + k q dt`, and each moment
/// takes what the other's current estimate leaves.
fn updated_moments(reference: &Estimate, since: f64, drift: f64, spread: f64, incoming: &Estimate, now: f64) -> (f64, f64) {
    let kf = reference.k() as f64;
    let distance: f64 = reference.alpha().iter().zip(incoming.alpha()).map(|(a, b)| (a - b).powi(2)).sum();
    let excess = distance - reference.trace() - incoming.trace();
    let dt = (now - since).max(0.0);
    let follow = |old: f64, sample: f64| {
        let new = old + DRIFT_GAIN * (sample.max(0.0) - old);
        if new.is_finite() {
            new
        } else {
            old
        }
    };
    let new_spread = follow(spread, (excess - kf * drift * dt) / kf);
    let new_drift = if dt >= MIN_DRIFT_INTERVAL { follow(drift, (excess - kf * spread) / (kf * dt)) } else { drift };
    (new_drift, new_spread)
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
            fit: None,
        }
    }

    fn on(current: &Belief) -> TerrainState {
        TerrainState { current: Some(current.clone()), forming: None }
    }

    fn created(c: &Contribution) -> Belief {
        match decide(&TerrainState::default(), None, c, &Policy::default(), 10.0).unwrap() {
            Decision::Create(e) => e,
            d => panic!("expected create, got {d:?}"),
        }
    }

    fn fused(d: Decision) -> Belief {
        match d {
            Decision::Fuse(e) => e,
            d => panic!("expected fuse, got {d:?}"),
        }
    }

    #[test]
    fn create_then_fuse_counts_contributors_once() {
        let a = contribution("a", vec![1.0, 2.0]);
        let e = created(&a).entry;
        assert_eq!((e.revision, e.version, e.contributions, e.created, e.updated), (1, 1, 1, 10.0, 10.0));
        // The prior drift: the report's mean variance per drift_prior_seconds;
        // the prior spread between robots: that variance itself, which the
        // entry's covariance includes (one report of one robot's driving).
        assert!((e.drift - 0.1 / 120.0).abs() < 1e-15, "{}", e.drift);
        assert!((e.spread - 0.1).abs() < 1e-15, "{}", e.spread);
        assert!((e.covariance[0] - 0.2).abs() < 1e-15 && e.covariance[1] == 0.0, "{:?}", e.covariance);
        let f = fused(decide(&on(&created(&a)), Some(2), &a, &Policy::default(), 20.0).unwrap());
        assert_eq!((f.entry.revision, f.entry.version, f.entry.contributions, f.entry.created, f.entry.updated), (2, 1, 2, 10.0, 20.0));
        assert_eq!(f.entry.contributors, ["a"]);
        // The same segment sent again replaces its report: one report, not two.
        assert_eq!(f.reports.len(), 1);
        let close = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(a, b)| (a - b).abs() < 1e-12);
        assert!(close(&f.entry.alpha, &e.alpha) && close(&f.entry.covariance, &e.covariance), "{:?} vs {:?}", f.entry, e);
        let b = contribution("b", vec![1.05, 2.0]);
        let g = fused(decide(&on(&f), Some(2), &b, &Policy::default(), 30.0).unwrap());
        assert_eq!(g.entry.contributors, ["a", "b"]);
        assert_eq!(g.reports.iter().map(|r| r.robot.as_str()).collect::<Vec<_>>(), ["a", "b"]);
    }

    #[test]
    fn each_rule_rejects_with_its_label() {
        let label = |state: &TerrainState, model_k, c: &Contribution, p: &Policy| match decide(state, model_k, c, p, 10.0).unwrap() {
            Decision::Reject { rejection: r, .. } => {
                let text = r.to_string();
                assert_eq!(Rejection::label_of(&text), Some(r.label()), "{text}");
                r.label()
            }
            d => panic!("expected a rejection, got {d:?}"),
        };
        let none = TerrainState::default();
        let c = contribution("a", vec![1.0, 2.0]);
        let only_other = Policy { models: vec![ModelId::from_digest(&[1; 16])], ..Policy::default() };
        assert_eq!(label(&none, None, &c, &only_other), "unknown_model");
        let few = Contribution { samples: 3, ..c.clone() };
        assert_eq!(label(&none, None, &few, &Policy::default()), "too_few_samples");
        assert_eq!(label(&none, Some(3), &c, &Policy::default()), "dimension_mismatch");
        let e = created(&c);
        let wide = contribution("a", vec![1.0, 2.0, 3.0]);
        assert_eq!(label(&on(&e), Some(2), &wide, &Policy::default()), "dimension_mismatch");
        let far = contribution("b", vec![10.0, 2.0]);
        assert_eq!(label(&on(&e), Some(2), &far, &Policy::default()), "inconsistent");
        let indefinite = Contribution { covariance: vec![1.0, 2.0, 2.0, 1.0], ..c.clone() };
        assert_eq!(label(&none, None, &indefinite, &Policy::default()), "not_positive_definite");
        let nan = Contribution { alpha: vec![f64::NAN, 1.0], ..c.clone() };
        assert_eq!(label(&none, None, &nan, &Policy::default()), "invalid_field");
        // Claims no odometry supports, or knowledge of nothing, or a
        // covariance whose inverse would overflow: refused before any inversion.
        for cov in [vec![1e-309, 0.0, 0.0, 1e-309], vec![1e-14, 0.0, 0.0, 0.1], vec![1e7, 0.0, 0.0, 1.0], vec![1e5, 0.0, 0.0, 1e-8]] {
            let odd = Contribution { covariance: cov.clone(), ..c.clone() };
            assert_eq!(label(&none, None, &odd, &Policy::default()), "implausible_covariance", "{cov:?}");
        }
    }

    #[test]
    fn an_entry_names_at_most_max_contributors_robots() {
        let policy = Policy::default();
        let mut state = TerrainState::default();
        for i in 0..MAX_CONTRIBUTORS + 10 {
            apply(&mut state, &contribution(&format!("r{i}"), vec![1.0, 2.0]), &policy, 10.0 + i as f64);
        }
        let Belief { entry: e, reports } = state.current.unwrap();
        assert_eq!(reports.len(), MAX_CONTRIBUTORS);
        assert_eq!(reports.first().map(|r| r.robot.as_str()), Some("r10"));
        assert_eq!(e.contributions, (MAX_CONTRIBUTORS + 10) as u64);
        assert_eq!(e.contributors.len(), MAX_CONTRIBUTORS);
        assert_eq!(e.contributors.first().map(String::as_str), Some("r10"), "the oldest go first");
        assert_eq!(e.contributors.last().map(String::as_str), Some(format!("r{}", MAX_CONTRIBUTORS + 9).as_str()));
    }

    #[test]
    fn inconsistent_text_names_d2_threshold_and_the_evidence() {
        let r = Rejection::Inconsistent { d2: 50.0, threshold: 13.8155, probability: 0.999, evidence: 2, needed: 3 };
        assert_eq!(
            r.to_string(),
            "inconsistent: d2 = 50.0000 exceeds 13.8155 (chi-square 0.999 quantile); evidence of a new version: 2 of 3"
        );
        assert_eq!(Rejection::label_of("nonsense"), None);
        let limited = Rejection::RateLimited { robot: "r".into(), per_second: 2.0, burst: 300.0 };
        assert_eq!(Rejection::label_of(&limited.to_string()), Some("rate_limited"));
        assert_eq!(limited.to_string(), "rate_limited: robot r is over its limit of 2 contributions a second (burst 300)");
    }

    #[test]
    fn policy_validation_names_the_option() {
        assert!(Policy::default().validate().is_ok());
        for (bad, option) in [
            (Policy { gate_probability: 1.0, ..Policy::default() }, "--gate-probability"),
            (Policy { version_after: 0, ..Policy::default() }, "--version-after"),
            (Policy { version_window: f64::NAN, ..Policy::default() }, "--version-window"),
            (Policy { drift_prior_seconds: 0.0, ..Policy::default() }, "--drift-prior-seconds"),
        ] {
            assert!(bad.validate().unwrap_err().contains(option), "{option}");
        }
    }

    /// Applies `c` to `state` as the store would, returning the outcome's name.
    fn apply(state: &mut TerrainState, c: &Contribution, policy: &Policy, now: f64) -> &'static str {
        let decision = decide(state, Some(c.alpha.len()), c, policy, now).unwrap();
        let name = match &decision {
            Decision::Create(_) => "created",
            Decision::Fuse(_) => "fused",
            Decision::Reject { .. } => "rejected",
            Decision::NewVersion { entry, retired } => {
                assert_eq!(retired.version + 1, entry.entry.version);
                assert_eq!(Some(retired), state.current.as_ref().map(|b| &b.entry));
                "new_version"
            }
        };
        state.apply(decision);
        name
    }

    #[test]
    fn consistent_disagreement_opens_a_new_version_and_one_outlier_does_not() {
        let policy = Policy::default();
        let mut state = TerrainState::default();
        assert_eq!(apply(&mut state, &contribution("a", vec![1.0, 2.0]), &policy, 0.0), "created");
        // One outlier, then agreement again: no new version.
        assert_eq!(apply(&mut state, &contribution("b", vec![9.0, 2.0]), &policy, 1.0), "rejected");
        assert_eq!(apply(&mut state, &contribution("c", vec![1.1, 2.0]), &policy, 2.0), "fused");
        assert_eq!(state.current.as_ref().unwrap().entry.version, 1);
        // Outliers that disagree with each other start the evidence over.
        assert_eq!(apply(&mut state, &contribution("b", vec![-6.0, 2.0]), &policy, 3.0), "rejected");
        assert_eq!(state.forming.as_ref().unwrap().entry.contributions, 1);
        assert_eq!(apply(&mut state, &contribution("b", vec![6.0, 9.0]), &policy, 4.0), "rejected");
        assert_eq!(state.forming.as_ref().unwrap().entry.contributions, 1);
        // The terrain changed: three that agree with each other.
        for (i, robot) in ["a", "b"].iter().enumerate() {
            assert_eq!(apply(&mut state, &contribution(robot, vec![5.0 + 0.1 * i as f64, -1.0]), &policy, 5.0 + i as f64), "rejected");
        }
        let before = state.current.clone().unwrap().entry;
        assert_eq!(apply(&mut state, &contribution("c", vec![5.05, -1.0]), &policy, 8.0), "new_version");
        let now = state.current.clone().unwrap().entry;
        assert_eq!((now.version, now.revision, now.contributions), (2, before.revision + 1, 3));
        assert_eq!(now.contributors, ["a", "b", "c"]);
        assert!((now.alpha[0] - 5.05).abs() < 0.1 && (now.alpha[1] + 1.0).abs() < 1e-9, "{:?}", now.alpha);
        assert_eq!(now.created, 8.0);
        // And the new version takes what agrees with it.
        assert_eq!(apply(&mut state, &contribution("a", vec![5.0, -1.0]), &policy, 9.0), "fused");
    }

    #[test]
    fn evidence_older_than_the_window_does_not_count() {
        let policy = Policy { version_window: 10.0, ..Policy::default() };
        let mut state = TerrainState::default();
        apply(&mut state, &contribution("a", vec![1.0, 2.0]), &policy, 0.0);
        apply(&mut state, &contribution("b", vec![5.0, -1.0]), &policy, 1.0);
        apply(&mut state, &contribution("b", vec![5.0, -1.0]), &policy, 2.0);
        assert_eq!(state.forming.as_ref().unwrap().entry.contributions, 2);
        // 12 s after the first piece of evidence: it starts over.
        assert_eq!(apply(&mut state, &contribution("b", vec![5.0, -1.0]), &policy, 12.0), "rejected");
        assert_eq!(state.forming.as_ref().unwrap().entry.contributions, 1);
        assert_eq!(state.current.as_ref().unwrap().entry.version, 1);
    }

    #[test]
    fn an_old_entry_is_trusted_less_and_drift_is_learnt_from_the_data() {
        let policy = Policy::default();
        let e = created(&contribution("a", vec![1.0, 2.0]));
        // d^2 = 2.5^2 / (0.2 + 0.1 + 0.1 spread) = 15.6 > 13.8 right away;
        // after ten minutes without confirmation the prior drift (variance
        // 0.1 per 120 s) has made the entry's variance 0.7, and it is accepted.
        let moved = contribution("b", vec![3.5, 2.0]);
        assert!(matches!(decide(&on(&e), Some(2), &moved, &policy, 10.0).unwrap(), Decision::Reject { .. }));
        let later = fused(decide(&on(&e), Some(2), &moved, &policy, 610.0).unwrap()).entry;
        // It moved more than the covariances explain: the drift estimate rises.
        assert!(later.drift > e.entry.drift, "{} <= {}", later.drift, e.entry.drift);
        // Other robots that confirm the entry exactly bring it down.
        let mut belief = e.clone();
        for i in 1..=20 {
            let same = contribution(&format!("c{i}"), vec![1.0, 2.0]);
            belief = fused(decide(&on(&belief), Some(2), &same, &policy, 10.0 + 5.0 * i as f64).unwrap());
        }
        let entry = &belief.entry;
        assert!(entry.drift < 0.05 * e.entry.drift, "{} vs prior {}", entry.drift, e.entry.drift);
        // Confirmations less than a second apart say nothing about drift.
        let near = contribution("b", vec![1.05, 2.0]);
        let quick = fused(decide(&on(&belief), Some(2), &near, &policy, entry.updated + 0.5).unwrap());
        assert_eq!(quick.entry.drift, entry.drift);
    }

    #[test]
    fn the_spread_between_robots_is_learnt_from_what_is_fused_and_only_from_that() {
        let policy = Policy::default();
        // Honest robots whose reports scatter by 0.5 around (1, 2) though
        // each claims a variance of 0.01.
        let report = |robot: &str, a: [f64; 2]| Contribution { covariance: vec![0.01, 0.0, 0.0, 0.01], ..contribution(robot, a.to_vec()) };
        let scatter = [[1.5, 2.0], [0.5, 2.0], [1.0, 2.5], [1.0, 1.5], [1.4, 2.3], [0.6, 1.7]];
        let mut state = TerrainState::default();
        let mut fused = 0;
        for round in 0..5 {
            for (i, a) in scatter.iter().enumerate() {
                let now = 10.0 + (round * scatter.len() + i) as f64 * 0.5;
                fused += usize::from(apply(&mut state, &report(&format!("r{i}"), *a), &policy, now) == "fused");
            }
        }
        let belief = state.current.clone().unwrap();
        let entry = &belief.entry;
        // Variance per coefficient of the scatter: about 0.1.
        assert!(entry.spread > 0.03, "spread {} did not grow towards the scatter", entry.spread);
        assert!(fused >= 25, "only {fused} of 29 honest reports fused");
        assert_eq!(entry.version, 1, "scatter is not a regime change");
        // A refused report changes nothing, spread included.
        let far = report("x", [40.0, 2.0]);
        let Decision::Reject { .. } = decide(&on(&belief), Some(2), &far, &policy, 30.0).unwrap() else { panic!("far report fused") };
    }

    /// `c` on `samples` transitions.
    fn on_samples(c: Contribution, samples: u64) -> Contribution {
        Contribution { samples, ..c }
    }

    #[test]
    fn the_entry_is_the_mean_of_its_reports_not_one_of_them() {
        let policy = Policy::default();
        // Six robots' honest reports, scattered symmetrically around (1, 2).
        let scatter = [[1.3, 2.0], [0.7, 2.0], [1.0, 2.3], [1.0, 1.7], [1.2, 2.2], [0.8, 1.8]];
        let mut state = TerrainState::default();
        let mut traces = Vec::new();
        for (i, a) in scatter.iter().enumerate() {
            assert_ne!(apply(&mut state, &contribution(&format!("r{i}"), a.to_vec()), &policy, 10.0 + i as f64), "rejected");
            traces.push(state.current.as_ref().unwrap().entry.covariance.iter().step_by(3).sum::<f64>());
        }
        let b = state.current.clone().unwrap();
        assert_eq!(b.reports.len(), 6);
        let error = ((b.entry.alpha[0] - 1.0).powi(2) + (b.entry.alpha[1] - 2.0).powi(2)).sqrt();
        assert!(error < 0.05, "the mean of six reports is {:?}", b.entry.alpha);
        // Independent reports add up: the entry is surer with each one.
        assert!(traces.windows(2).all(|w| w[1] < w[0]), "{traces:?}");
        // It is their random-effects mean at the time of the last change.
        let mean = mean_of(&b.reports, b.entry.spread, b.entry.drift, b.entry.updated).unwrap();
        assert_eq!((mean.alpha(), mean.covariance()), (b.entry.alpha.as_slice(), b.entry.covariance.clone()));
    }

    #[test]
    fn a_robot_weighs_as_its_latest_segments_however_often_it_reports() {
        let policy = Policy::default();
        let mut state = TerrainState::default();
        apply(&mut state, &contribution("a", vec![1.0, 2.0]), &policy, 0.0);
        // The same segment, reported as it grows: it replaces itself, and a
        // robot alone on a terrain is never refused by its own earlier report.
        for (i, samples) in [60, 80, 120].into_iter().enumerate() {
            let c = on_samples(contribution("a", vec![4.0 + i as f64, 2.0]), samples);
            assert_eq!(apply(&mut state, &c, &policy, 1.0 + i as f64), "fused");
        }
        let b = state.current.clone().unwrap();
        assert_eq!((b.reports.len(), b.entry.contributions), (1, 4));
        assert!((b.entry.alpha[0] - 6.0).abs() < 1e-12, "{:?}", b.entry.alpha);
        // New segments (fewer transitions than its latest) are new data, up
        // to MAX_REPORTS_PER_ROBOT of them.
        for i in 0..20 {
            let c = on_samples(contribution("a", vec![6.0, 2.0]), 100 - i);
            assert_eq!(apply(&mut state, &c, &policy, 10.0 + i as f64), "fused");
        }
        let b = state.current.clone().unwrap();
        assert_eq!(b.reports.len(), MAX_REPORTS_PER_ROBOT);
        assert_eq!(b.reports.last().map(|r| r.samples), Some(81));
        // Another robot's one report still counts against all of them as
        // one of nine reports, with the spread between reports in each.
        apply(&mut state, &contribution("b", vec![6.2, 2.0]), &policy, 40.0);
        assert_eq!(state.current.as_ref().unwrap().reports.len(), MAX_REPORTS_PER_ROBOT + 1);
        // A robot that numbers its fits: a new fit is new data even on more
        // samples (two segments handed over at once after a partition), and
        // its own next report replaces it.
        let fit = |n: u64, samples: u64| Contribution { fit: Some(n), ..on_samples(contribution("b", vec![6.1, 2.0]), samples) };
        apply(&mut state, &fit(1, 90), &policy, 41.0);
        apply(&mut state, &fit(2, 120), &policy, 42.0);
        apply(&mut state, &fit(2, 150), &policy, 43.0);
        let b = state.current.clone().unwrap();
        let of_b: Vec<(Option<u64>, u64)> = b.reports.iter().filter(|r| r.robot == "b").map(|r| (r.fit, r.samples)).collect();
        assert_eq!(of_b, [(None, 50), (Some(1), 90), (Some(2), 150)]);
    }

    #[test]
    fn an_entry_stored_before_reports_were_kept_counts_as_one_report() {
        let policy = Policy::default();
        let mut old = created(&contribution("a", vec![1.0, 2.0]));
        old.reports.clear();
        let b = fused(decide(&on(&old), Some(2), &contribution("a", vec![1.1, 2.0]), &policy, 20.0).unwrap());
        // Not replaced by "a" (whose report it may hold): kept beside it.
        assert_eq!(b.reports.iter().map(|r| r.robot.as_str()).collect::<Vec<_>>(), [EARLIER_ENTRY, "a"]);
        assert!(b.entry.alpha[0] > 1.0 && b.entry.alpha[0] < 1.1, "{:?}", b.entry.alpha);
    }

    #[test]
    fn predicted_adds_the_drift_since_the_last_change() {
        let mut e = created(&contribution("a", vec![1.0, 2.0])).entry;
        e.drift = 0.01;
        let p = predicted(&e, e.updated + 30.0).unwrap().covariance();
        assert!((p[0] - 0.5).abs() < 1e-12 && (p[3] - 0.5).abs() < 1e-12 && p[1] == 0.0, "{p:?}");
        // A clock that went backwards adds nothing.
        assert_eq!(predicted(&e, e.updated - 30.0).unwrap().covariance(), e.covariance);
        // A robot seeded from it: one draw around the mean, the spread (0.1) added.
        let seed = e.seed_covariance_at(e.updated + 30.0);
        assert!((seed[0] - 0.6).abs() < 1e-12 && (seed[3] - 0.6).abs() < 1e-12 && seed[1] == 0.0, "{seed:?}");
    }
}
