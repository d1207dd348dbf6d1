//! The messages grip services exchange, one definition each. JSON on the
//! wire (encoding `application/json` on every sample), a `schema_version`
//! in every message, and a JSON Schema per message generated from these
//! types and checked in under `proto/schemas/` (see [`crate::schema`]).
//!
//! Conventions: SI units; stamps in seconds on the sender's clock; the
//! vehicle state is `[x, y, yaw, vx, vy, wz]` with the pose in the frame of
//! the state's own start (zero at the start of a transition) and the
//! velocities in the body frame, as in the seed paper.
//!
//! One file: "one definition of each message" is the rule, and the
//! messages nest (an `Odometry` holds a `Pose2` and a `BodyTwist`, a
//! `CoeffEstimate` a `SeedInfo`), so their schemas are read in one place;
//! most of the lines are the field docs that become the schemas' descriptions.

use crate::ModelId;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Model state: body-frame pose increment and body-frame velocities.
pub const STATE_DIM: usize = 6;
/// Control: commanded forward speed (m/s) and yaw rate (rad/s).
pub const CONTROL_DIM: usize = 2;

/// Planar pose in the world frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Pose2 {
    /// Position along the world x axis (m).
    pub x: f64,
    /// Position along the world y axis (m).
    pub y: f64,
    /// Heading (rad), counter-clockwise from the world x axis.
    pub yaw: f64,
}

/// Velocity in the body frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BodyTwist {
    /// Forward velocity (m/s) along the body x axis.
    pub vx: f64,
    /// Lateral velocity (m/s) along the body y axis (to the left).
    pub vy: f64,
    /// Yaw rate (rad/s), counter-clockwise positive.
    pub wz: f64,
}

/// Native odometry from a plant (`grip/<fleet>/<robot>/odom`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Odometry {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// Sample number from the plant, increasing.
    pub seq: u64,
    /// Sample time (s) on the plant's clock.
    pub stamp: f64,
    /// Pose of the robot in the world frame.
    pub pose: Pose2,
    /// Velocity of the robot in its body frame.
    pub twist: BodyTwist,
    /// Terrain label, when the robot knows what it drives on.
    #[serde(default)]
    pub terrain: Option<String>,
}

/// A velocity command: planned (`cmd`) or applied to the wheels (`cmd_applied`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Twist {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// Send time (s) on the sender's clock; in lockstep the planner stamps a
    /// command with the stamp of the odometry sample it answers.
    pub stamp: f64,
    /// Forward speed (m/s).
    pub linear: f64,
    /// Yaw rate (rad/s).
    pub angular: f64,
}

/// The terrain under a robot from `stamp` on, when something knows it: a
/// plant's terrain map, or a dataset's labels (`triggers.csv`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TerrainLabel {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// Time (s) from which the label holds, on the sender's clock.
    pub stamp: f64,
    /// Terrain name (key-safe), e.g. `grass` or `ice`.
    pub terrain: String,
}

/// A robot touched an obstacle (`grip/<fleet>/<robot>/collision`): sent
/// once when a contact begins, by a plant that can see contacts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Collision {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// Time (s) the contact began, on the plant's clock.
    pub stamp: f64,
    /// Index of the obstacle in the scenario's `obstacles` list.
    pub obstacle: u32,
    /// Contact point in the world frame.
    pub position: [f64; 2],
    /// Robot speed when the contact began (m/s).
    pub speed: f64,
}

/// One measurement for the estimator: the state at `stamp`, the command
/// held over `dt`, and the state at `stamp + dt` in the start's body frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Transition {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// Transition number of this robot, increasing (ingest counts from 1).
    pub seq: u64,
    /// Stamp (s) of the odometry sample the transition starts at (the plant's
    /// clock).
    pub stamp: f64,
    /// Duration of the step (s), in (0, 10].
    pub dt: f64,
    /// `[0, 0, 0, vx, vy, wz]` at the start.
    pub state: Vec<f64>,
    /// `[linear, angular]` held over the step (zero-order hold).
    pub control: Vec<f64>,
    /// `[dx, dy, dyaw, vx, vy, wz]` at the end, pose in the start's body frame.
    pub next: Vec<f64>,
    /// Terrain label at the start of the transition, when one is known.
    #[serde(default)]
    pub terrain: Option<String>,
}

/// What an RLS update did with a transition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum UpdateOutcome {
    /// The sample passed the innovation gate and updated the estimate.
    Accepted,
    /// The sample's NIS exceeded the chi-square gate: the estimate was left
    /// unchanged.
    Gated,
    /// A run of gated samples was taken as a regime change and replayed.
    RegimeChange,
}

/// Where the estimator's current segment started from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SeedInfo {
    /// Terrain of the registry entry the segment was seeded from.
    pub terrain: String,
    /// `label` (asked by terrain label) or `match` (best entry for recent data).
    pub how: String,
    /// That entry's revision when it was applied.
    pub revision: u64,
}

/// The estimator's coefficients after one transition (`coeffs`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CoeffEstimate {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// The model whose basis `alpha` is in (alpha means nothing under another).
    pub model_id: ModelId,
    /// Sequence number of the transition this estimate has seen last.
    pub seq: u64,
    /// End of that transition (its `stamp + dt`, the plant's clock).
    pub stamp: f64,
    /// Terrain the estimator takes the robot to be on (from a label or a
    /// registry match); `None` when unknown.
    pub terrain: Option<String>,
    /// Coefficient estimate, `k` values in the order of the model's basis.
    pub alpha: Vec<f64>,
    /// `k x k`, row-major.
    pub covariance: Vec<f64>,
    /// Squared norm of the one-step prediction error on this transition,
    /// predicted before the update (in the model's state units).
    pub prediction_error: f64,
    /// Normalised innovation squared of this transition.
    pub nis: f64,
    /// What the RLS update did with this transition.
    pub outcome: UpdateOutcome,
    /// Transitions since the current segment started.
    pub segment_samples: u64,
    /// The registry entry the current segment was seeded from; `None` when it
    /// was not seeded.
    pub seeded: Option<SeedInfo>,
}

impl CoeffEstimate {
    /// trace(P) of the estimate's covariance.
    pub fn covariance_trace(&self) -> f64 {
        trace(&self.covariance, self.alpha.len())
    }

    /// Each coefficient's standard deviation, the square root of P's
    /// diagonal (a negative diagonal counts as 0, a missing one is NaN).
    pub fn sigma(&self) -> Vec<f64> {
        let k = self.alpha.len();
        (0..k).map(|i| self.covariance.get(i * k + i).copied().unwrap_or(f64::NAN).max(0.0).sqrt()).collect()
    }
}

/// trace of a `k x k` row-major matrix (the wire layout of a covariance);
/// missing elements count as 0.
pub fn trace(matrix: &[f64], k: usize) -> f64 {
    (0..k).map(|i| matrix.get(i * k + i).copied().unwrap_or(0.0)).sum()
}

/// `matrix` with `value` added to its diagonal: a covariance widened by an
/// isotropic variance (drift over time, the spread between robots). A
/// matrix that is not `k x k` row-major is returned unchanged.
pub fn plus_diagonal(mut matrix: Vec<f64>, k: usize, value: f64) -> Vec<f64> {
    if matrix.len() == k * k {
        for i in 0..k {
            matrix[i * k + i] += value;
        }
    }
    matrix
}

/// A model adapted online by gradient steps (the MAML baseline): what the
/// adapter publishes after each transition, for the planner to drive with.
/// `params` are the weights of the model `model_id` names, in the order of
/// `grip_fe::Model::params` (each layer's weights, then its bias, MLP by
/// MLP): the receiver needs that checkpoint for the architecture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AdaptedWeights {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// The meta-trained checkpoint these weights were adapted from.
    pub model_id: ModelId,
    /// Sequence number of the transition adapted on last.
    pub seq: u64,
    /// End stamp of that transition.
    pub stamp: f64,
    /// Squared norm of the one-step prediction error on that transition,
    /// predicted before adapting on it (as in `CoeffEstimate`).
    pub prediction_error: f64,
    /// Transitions in the buffer the weights were adapted on.
    pub samples: u32,
    /// Gradient steps taken from the meta weights.
    pub steps: u32,
    /// The adapted weights, in the order given above (1 to `MAX_PARAMS` finite
    /// values).
    pub params: Vec<f32>,
}

/// Innovation statistics over recent transitions (exponential averages).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InnovationStats {
    /// Normalised innovation squared of the latest transition.
    pub last_nis: f64,
    /// Exponential average of the NIS; about `dof` while the model and R fit
    /// the data.
    pub mean_nis: f64,
    /// Exponential average of the squared one-step prediction error.
    pub mean_prediction_error: f64,
    /// Degrees of freedom of the NIS (the state dimension).
    pub dof: u32,
}

/// Service health: `ok`, or `degraded` with a reason.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", tag = "status", content = "reason")]
pub enum HealthStatus {
    /// The service runs and answers.
    Ok,
    /// The service runs but something is wrong; the string says what.
    Degraded(String),
}

/// Reply of every service's health query (`grip/<fleet>/health/<service>/<instance>`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Health {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Service name, one of [`crate::keys::SERVICES`].
    pub service: String,
    /// Instance name: the robot the instance serves, or another key-safe name.
    pub instance: String,
    /// Seconds since the instance started answering health queries.
    pub uptime_s: f64,
    /// Whether the instance is healthy.
    pub status: HealthStatus,
    /// Counters: received, rejected by reason, updates...
    pub counters: BTreeMap<String, u64>,
    /// Gauges: iteration times, rates...
    pub gauges: BTreeMap<String, f64>,
}

/// Reply of the estimator's `state` query for one robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EstimatorState {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// The model whose basis `alpha` is in.
    pub model_id: ModelId,
    /// Terrain the estimator takes the robot to be on; `None` when unknown.
    pub terrain: Option<String>,
    /// Current coefficient estimate (`k` values).
    pub alpha: Vec<f64>,
    /// Covariance of `alpha` as published in `coeffs` (`k x k`, row-major).
    pub covariance: Vec<f64>,
    /// trace of `covariance`.
    pub covariance_trace: f64,
    /// Innovation statistics over recent transitions.
    pub innovation: InnovationStats,
    /// Number of the last transition taken; `None` before the first.
    pub last_seq: Option<u64>,
    /// Segments (a new terrain, or an unlabelled regime change) this
    /// estimator has started for the robot; 0 before the first.
    pub segment: u64,
    /// Transitions since the current segment started.
    pub segment_samples: u64,
    /// The registry entry the current segment was seeded from, if any.
    pub seeded: Option<SeedInfo>,
    /// The estimator service's counters (query counts left out) and this
    /// robot's RLS counts (`rls.accepted`, `rls.gated`...).
    pub counters: BTreeMap<String, u64>,
    /// Degraded after RLS numeric failures, else ok.
    pub status: HealthStatus,
}

/// What a robot learned on one terrain segment, sent to the registry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Contribution {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// The model whose basis `alpha` is in.
    pub model_id: ModelId,
    /// Terrain the segment was driven on.
    pub terrain: String,
    /// The sending robot; it must be the one the contribute key names.
    pub robot: String,
    /// The segment's least-squares coefficients (`k` values).
    pub alpha: Vec<f64>,
    /// Covariance of `alpha`, calibrated on the robot's own driving (`k x k`,
    /// row-major).
    pub covariance: Vec<f64>,
    /// Transitions behind this estimate.
    pub samples: u64,
    /// Unix time (s) at which the estimator first sent it (resends keep it).
    pub stamp: f64,
    /// Which of the robot's segment fits this reports, numbered by the
    /// robot: a later report with the same number (and at least as many
    /// samples) continues that fit and replaces it in the registry's mean;
    /// another number is new data. Without it the registry takes a report
    /// on fewer samples than the robot's latest as a new fit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<u64>,
}

/// The registry's fused knowledge of one (model, terrain).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RegistryEntry {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// The model whose basis `alpha` is in.
    pub model_id: ModelId,
    /// The terrain this entry describes.
    pub terrain: String,
    /// Fused coefficients: the random-effects mean of this version's reports.
    pub alpha: Vec<f64>,
    /// Uncertainty of that mean at `updated` (`k x k`, row-major); see
    /// [`RegistryEntry::covariance_at`].
    pub covariance: Vec<f64>,
    /// Bumped by every change of the entry (a fused contribution, a new
    /// version): increases for the (model, terrain) across versions.
    pub revision: u64,
    /// Which regime of the terrain this is: 1 for the first; a new version
    /// opens when contributions consistently disagree with the current one
    /// (the terrain changed). Older versions stay in the registry's history.
    #[serde(default = "first_version")]
    pub version: u32,
    /// Estimated drift of the coefficients: variance per coefficient per
    /// second without a confirming contribution. The entry's covariance at
    /// time `t` is `covariance + drift * (t - updated) * I`.
    #[serde(default)]
    pub drift: f64,
    /// Estimated spread of honest contributions beyond their own
    /// covariances (variance per coefficient): the function encoder is an
    /// approximation, so the coefficients that fit best depend on how a
    /// robot drove. The registry adds it to each report's covariance in the
    /// gate and the mean; `covariance` is the uncertainty of the mean, and
    /// one robot's coefficients are believed with `covariance + spread I`
    /// ([`RegistryEntry::seed_covariance_at`]).
    #[serde(default)]
    pub spread: f64,
    /// Contributions fused into this version.
    pub contributions: u64,
    /// The robots whose contributions were fused, in the order they first
    /// were; at most [`crate::MAX_CONTRIBUTORS`] (the oldest go first), so an entry
    /// stays small however many names contribute.
    pub contributors: Vec<String>,
    /// Unix seconds.
    pub created: f64,
    /// Unix seconds of the last change: the time `drift` counts from.
    pub updated: f64,
}

fn first_version() -> u32 {
    1
}

impl RegistryEntry {
    /// The covariance believed at unix time `now`: the stored one plus the
    /// drift since the last change (row-major; nothing added for a clock
    /// that went backwards).
    pub fn covariance_at(&self, now: f64) -> Vec<f64> {
        let grown = self.drift * (now - self.updated).max(0.0);
        if grown.is_finite() && grown > 0.0 {
            plus_diagonal(self.covariance.clone(), self.alpha.len(), grown)
        } else {
            self.covariance.clone()
        }
    }

    /// What a robot starting on this terrain at `now` believes its own
    /// coefficients with: the mean's covariance at `now` plus the spread
    /// between robots' reports (the robot's own deviation from the mean).
    pub fn seed_covariance_at(&self, now: f64) -> Vec<f64> {
        let cov = self.covariance_at(now);
        if self.spread.is_finite() && self.spread > 0.0 {
            plus_diagonal(cov, self.alpha.len(), self.spread)
        } else {
            cov
        }
    }
}

/// One fused contribution as the registry keeps it behind an entry: the
/// entry's coefficients are the random-effects mean of these reports
/// (each weighed by `(covariance + (spread + drift * age) I)^-1`), so a
/// further report of the same robot's segment replaces its earlier one
/// instead of counting twice.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FusedReport {
    /// The robot that sent the report.
    pub robot: String,
    /// The robot's coefficients, as it sent them.
    pub alpha: Vec<f64>,
    /// The robot's own covariance, as it sent it (row-major k x k).
    pub covariance: Vec<f64>,
    /// Transitions behind it: a report of the same robot and fit with at
    /// least as many continues it and replaces this one.
    pub samples: u64,
    /// The robot's fit number ([`Contribution::fit`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<u64>,
    /// Unix seconds at the registry.
    pub received: f64,
}

/// The reports behind one version of one (model, terrain): the current
/// version's, or the forming version's (`forming`). Stored by the registry
/// beside the entry and written to its backups.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EntryReports {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// The model of the entry.
    pub model_id: ModelId,
    /// The terrain of the entry.
    pub terrain: String,
    /// The version these reports make up (from 1).
    pub version: u32,
    /// Whether these are the forming version's reports (evidence of a new
    /// regime) rather than the current version's.
    pub forming: bool,
    /// At most [`crate::MAX_CONTRIBUTORS`], oldest received first.
    pub reports: Vec<FusedReport>,
}

/// What the registry did with a contribution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", tag = "outcome", content = "reason")]
pub enum ContributionOutcome {
    /// The (model, terrain) had no entry: this contribution opened one.
    Created,
    /// Fused into the entry's current version (it agreed with the other
    /// reports, or continued the robot's own).
    Fused,
    /// The contribution completed the evidence that the terrain changed:
    /// a new version of the entry was opened from the disagreeing
    /// contributions (this one included); the old version is kept.
    NewVersion,
    /// Refused, and why; nothing was fused.
    Rejected(String),
}

/// Reply to a contribution, sent only after the store has committed it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ContributionAck {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// What the registry did with the contribution.
    pub outcome: ContributionOutcome,
    /// The entry after the contribution (unchanged when it was refused); `None`
    /// when there is no entry yet or the contribution was refused before it was
    /// read.
    pub entry: Option<RegistryEntry>,
}

/// One line of a registry entry's history: who sent what, when, and what
/// came of it (rejected contributions are kept too).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ContributionRecord {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// The contribution as it was received.
    pub contribution: Contribution,
    /// Unix seconds at the registry.
    pub received: f64,
    /// What the registry did with it.
    pub outcome: ContributionOutcome,
    /// The entry's revision after this record (0: no entry yet).
    pub revision_after: u64,
    /// The entry's version after this record (0: no entry yet).
    #[serde(default)]
    pub version_after: u32,
}

/// Ask the registry which entry of a model best explains recent data:
/// `m` stacked measurements `y = Phi alpha + e`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MatchRequest {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// The model whose basis `phi` is in; only its entries are ranked.
    pub model_id: ModelId,
    /// The asking robot.
    pub robot: String,
    /// Number of coefficients.
    pub k: u32,
    /// Rows `m * n`, each `k` wide, row-major.
    pub phi: Vec<f64>,
    /// `m * n` measured increments (minus the average function's part).
    pub y: Vec<f64>,
}

/// How well one registry entry explains a match request's data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MatchScore {
    /// Terrain of the entry.
    pub terrain: String,
    /// The entry's revision when it was scored.
    pub revision: u64,
    /// The entry's version (the terrain's current one).
    #[serde(default = "first_version")]
    pub version: u32,
    /// Mean squared residual of the entry's alpha on the request's data.
    pub mse: f64,
}

/// The registry's answer to a [`MatchRequest`]: the model's entries, ranked by
/// `mse`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MatchReply {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Best first.
    pub scores: Vec<MatchScore>,
}

/// Where a robot should go (`goal`): waypoints in the world frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// Points (x, y) in m, driven to in order; 1 to 1000 of them.
    pub waypoints: Vec<[f64; 2]>,
    /// Distance (m) at which a waypoint counts as reached.
    pub tolerance: f64,
}

/// What the planner is doing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", tag = "status", content = "reason")]
pub enum PlanStatus {
    /// Planning and sending commands towards the current waypoint.
    Driving,
    /// The goal's last waypoint is reached; the command sent is zero.
    Reached,
    /// Stopped, and why (stale odometry, no model, no goal).
    Stopped(String),
}

/// One planner iteration (`plan`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanSummary {
    /// Format version: `decode` refuses any but `grip_proto::SCHEMA_VERSION`.
    pub schema_version: u32,
    /// Robot name (key-safe: lowercase letters, digits, `_` and `-`).
    pub robot: String,
    /// Iteration number, counted by the planner per robot from 1.
    pub seq: u64,
    /// Time (s) the command was sent: unix time, or in lockstep the stamp of
    /// the odometry sample it answers.
    pub stamp: f64,
    /// What the planner is doing.
    pub status: PlanStatus,
    /// `[linear, angular]` sent this iteration.
    pub command: [f64; 2],
    /// MPPI cost of the updated nominal (stage + terminal); 0 without a plan.
    pub cost: f64,
    /// Wall time (ms) the MPPI iteration took; 0 without a plan.
    pub iteration_ms: f64,
    /// MPPI rollouts per iteration (the planner's `--samples`).
    pub samples: u32,
    /// MPPI steps per rollout (the planner's `--horizon`).
    pub horizon: u32,
    /// Nominal path (world x, y) of the chosen control sequence.
    pub nominal: Vec<[f64; 2]>,
    /// Index (from 0) of the goal's waypoint being driven to.
    pub waypoint: u32,
    /// The model the planner drives with.
    pub model_id: Option<ModelId>,
    /// Stamp of the odometry sample the plan started from (the plant's
    /// clock, as in `Odometry.stamp`), so the command can be traced back
    /// to it; null when no plan ran (stopped, waypoint reached) or from
    /// a planner that does not say.
    #[serde(default)]
    pub odometry_stamp: Option<f64>,
    /// Set when the plan did not use the robot's latest adaptation
    /// because it was older than the planner's `--coeffs-max-age`: what
    /// it used instead (the model's average function), and why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fallback: Option<String>,
    /// How the plan took the model's uncertainty into account, where the
    /// planner does (`--uncertainty`); absent for a planner that plans
    /// with the coefficient estimate alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<PlanUncertainty>,
}

/// The risk a plan took: what the planner knew of the coefficients and
/// how much that changed what the chosen controls cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanUncertainty {
    /// `expected`, `cvar` (over coefficient draws) or `speed_scaling`
    /// (the speed limit lowered by trace P).
    pub method: String,
    /// trace(P) of the coefficients planned with (the estimate's, scaled by
    /// the planner's `--covariance-scale`; the prior's before any estimate).
    pub trace_covariance: f64,
    /// Coefficient draws each control sequence was rolled out under (1 for `speed_scaling`).
    pub draws: u32,
    /// Standard deviation of the chosen plan's cost over those draws (0 with one draw).
    pub cost_spread: f64,
    /// The planar speed limit (m/s) the plan was held to.
    pub speed_limit: f64,
}
