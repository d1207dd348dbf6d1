//! The messages grip services exchange, one definition each. JSON on the
//! wire (encoding `application/json` on every sample), a `schema_version`
//! in every message, and a JSON Schema per message generated from these
//! types and checked in under `proto/schemas/` (see [`crate::schema`]).
//!
//! Conventions: SI units; stamps in seconds on the sender's clock; the
//! vehicle state is `[x, y, yaw, vx, vy, wz]` with the pose in the frame of
//! the state's own start (zero at the start of a transition) and the
//! velocities in the body frame, as in the seed paper.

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
    pub x: f64,
    pub y: f64,
    /// Heading (rad), counter-clockwise from the world x axis.
    pub yaw: f64,
}

/// Velocity in the body frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BodyTwist {
    pub vx: f64,
    pub vy: f64,
    pub wz: f64,
}

/// Native odometry from a plant (`grip/<fleet>/<robot>/odom`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Odometry {
    pub schema_version: u32,
    pub robot: String,
    pub seq: u64,
    pub stamp: f64,
    pub pose: Pose2,
    pub twist: BodyTwist,
    /// Terrain label, when the robot knows what it drives on.
    #[serde(default)]
    pub terrain: Option<String>,
}

/// A velocity command: planned (`cmd`) or applied to the wheels (`cmd_applied`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Twist {
    pub schema_version: u32,
    pub robot: String,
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
    pub schema_version: u32,
    pub robot: String,
    pub stamp: f64,
    pub terrain: String,
}

/// A robot touched an obstacle (`grip/<fleet>/<robot>/collision`): sent
/// once when a contact begins, by a plant that can see contacts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Collision {
    pub schema_version: u32,
    pub robot: String,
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
    pub schema_version: u32,
    pub robot: String,
    pub seq: u64,
    pub stamp: f64,
    pub dt: f64,
    /// `[0, 0, 0, vx, vy, wz]` at the start.
    pub state: Vec<f64>,
    /// `[linear, angular]` held over the step (zero-order hold).
    pub control: Vec<f64>,
    /// `[dx, dy, dyaw, vx, vy, wz]` at the end, pose in the start's body frame.
    pub next: Vec<f64>,
    #[serde(default)]
    pub terrain: Option<String>,
}

/// What an RLS update did with a transition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum UpdateOutcome {
    Accepted,
    Gated,
    /// A run of gated samples was taken as a regime change and replayed.
    RegimeChange,
}

/// Where the estimator's current segment started from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SeedInfo {
    pub terrain: String,
    /// `label` (asked by terrain label) or `match` (best entry for recent data).
    pub how: String,
    pub revision: u64,
}

/// The estimator's coefficients after one transition (`coeffs`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CoeffEstimate {
    pub schema_version: u32,
    pub robot: String,
    pub model_id: ModelId,
    /// Sequence number of the transition this estimate has seen last.
    pub seq: u64,
    pub stamp: f64,
    pub terrain: Option<String>,
    pub alpha: Vec<f64>,
    /// `k x k`, row-major.
    pub covariance: Vec<f64>,
    /// Squared norm of the one-step prediction error on this transition,
    /// predicted before the update (in the model's state units).
    pub prediction_error: f64,
    /// Normalised innovation squared of this transition.
    pub nis: f64,
    pub outcome: UpdateOutcome,
    /// Transitions since the current segment started.
    pub segment_samples: u64,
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
    pub schema_version: u32,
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
    pub params: Vec<f32>,
}

/// Innovation statistics over recent transitions (exponential averages).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InnovationStats {
    pub last_nis: f64,
    pub mean_nis: f64,
    pub mean_prediction_error: f64,
    /// Degrees of freedom of the NIS (the state dimension).
    pub dof: u32,
}

/// Service health: `ok`, or `degraded` with a reason.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", tag = "status", content = "reason")]
pub enum HealthStatus {
    Ok,
    Degraded(String),
}

/// Reply of every service's health query (`grip/<fleet>/health/<service>/<instance>`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Health {
    pub schema_version: u32,
    pub service: String,
    pub instance: String,
    pub uptime_s: f64,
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
    pub schema_version: u32,
    pub robot: String,
    pub model_id: ModelId,
    pub terrain: Option<String>,
    pub alpha: Vec<f64>,
    pub covariance: Vec<f64>,
    pub covariance_trace: f64,
    pub innovation: InnovationStats,
    pub last_seq: Option<u64>,
    pub segment: u64,
    pub segment_samples: u64,
    pub seeded: Option<SeedInfo>,
    pub counters: BTreeMap<String, u64>,
    pub status: HealthStatus,
}

/// What a robot learned on one terrain segment, sent to the registry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Contribution {
    pub schema_version: u32,
    pub model_id: ModelId,
    pub terrain: String,
    pub robot: String,
    pub alpha: Vec<f64>,
    pub covariance: Vec<f64>,
    /// Transitions behind this estimate.
    pub samples: u64,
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
    pub schema_version: u32,
    pub model_id: ModelId,
    pub terrain: String,
    pub alpha: Vec<f64>,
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
    pub robot: String,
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
    pub schema_version: u32,
    pub model_id: ModelId,
    pub terrain: String,
    pub version: u32,
    pub forming: bool,
    /// At most [`crate::MAX_CONTRIBUTORS`], oldest received first.
    pub reports: Vec<FusedReport>,
}

/// What the registry did with a contribution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", tag = "outcome", content = "reason")]
pub enum ContributionOutcome {
    Created,
    Fused,
    /// The contribution completed the evidence that the terrain changed:
    /// a new version of the entry was opened from the disagreeing
    /// contributions (this one included); the old version is kept.
    NewVersion,
    Rejected(String),
}

/// Reply to a contribution, sent only after the store has committed it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ContributionAck {
    pub schema_version: u32,
    pub outcome: ContributionOutcome,
    pub entry: Option<RegistryEntry>,
}

/// One line of a registry entry's history: who sent what, when, and what
/// came of it (rejected contributions are kept too).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ContributionRecord {
    pub schema_version: u32,
    pub contribution: Contribution,
    /// Unix seconds at the registry.
    pub received: f64,
    pub outcome: ContributionOutcome,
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
    pub schema_version: u32,
    pub model_id: ModelId,
    pub robot: String,
    /// Number of coefficients.
    pub k: u32,
    /// Rows `m * n`, each `k` wide, row-major.
    pub phi: Vec<f64>,
    /// `m * n` measured increments (minus the average function's part).
    pub y: Vec<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MatchScore {
    pub terrain: String,
    pub revision: u64,
    #[serde(default = "first_version")]
    pub version: u32,
    /// Mean squared residual of the entry's alpha on the request's data.
    pub mse: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MatchReply {
    pub schema_version: u32,
    /// Best first.
    pub scores: Vec<MatchScore>,
}

/// Where a robot should go (`goal`): waypoints in the world frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    pub schema_version: u32,
    pub robot: String,
    pub waypoints: Vec<[f64; 2]>,
    /// Distance (m) at which a waypoint counts as reached.
    pub tolerance: f64,
}

/// What the planner is doing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", tag = "status", content = "reason")]
pub enum PlanStatus {
    Driving,
    Reached,
    /// Stopped, and why (stale odometry, no model, no goal).
    Stopped(String),
}

/// One planner iteration (`plan`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanSummary {
    pub schema_version: u32,
    pub robot: String,
    pub seq: u64,
    pub stamp: f64,
    pub status: PlanStatus,
    /// `[linear, angular]` sent this iteration.
    pub command: [f64; 2],
    pub cost: f64,
    pub iteration_ms: f64,
    pub samples: u32,
    pub horizon: u32,
    /// Nominal path (world x, y) of the chosen control sequence.
    pub nominal: Vec<[f64; 2]>,
    pub waypoint: u32,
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
