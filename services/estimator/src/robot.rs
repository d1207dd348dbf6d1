//! One robot's estimator: predict before update, RLS on alpha, terrain
//! segments (from labels, or from a run of gated innovations when there
//! are none), contributions for the registry and seeds from it.
//!
//! One file: one type without I/O, `RobotEstimator`, with its config and
//! result types; about 300 of the lines are tests that drive it through
//! terrain changes, restarts, handovers and refusals.

use grip_fe::{Checkpoint, PhiWorkspace};
use grip_proto::msg::*;
use grip_proto::order::{InOrder, SeqOrder, Stale};
use grip_proto::{ModelId, SCHEMA_VERSION};
use grip_rls::{Rls, RlsConfig, SegmentFit, Update};
use std::collections::VecDeque;
use std::sync::Arc;
use thiserror::Error;

/// Weight of a new sample in the exponential innovation averages.
const EMA_WEIGHT: f64 = 0.05;

/// How a robot's estimator runs: RLS's settings, what it reports to the
/// registry and when, and what a terrain change does to the covariance.
#[derive(Clone, Debug)]
pub struct EstimatorConfig {
    /// RLS on alpha: forgetting factor, P_0, measurement noise R and the
    /// innovation gate.
    pub rls: RlsConfig,
    /// Send the segment's estimate to the registry every this many transitions.
    pub contribute_every: u64,
    /// Segments shorter than this are not reported.
    pub min_segment_samples: u64,
    /// Transitions kept for a registry match request.
    pub match_window: usize,
    /// Transitions per block of the contribution's calibration
    /// ([`grip_rls::SegmentFit`]); a report needs two blocks.
    pub calibration_block: u32,
    /// On a labelled terrain change, P goes back to P_0 (alpha kept) until
    /// a registry seed replaces both: the old terrain's data say little of
    /// the new one, and a P that only counts noise would tell the planner
    /// the robot is sure of a grip it has not felt yet.
    pub reset_covariance_on_terrain_change: bool,
    /// Publish P multiplied by max(1, mean NIS / dof), the innovations'
    /// exponential mean (weight 0.05) against what a consistent
    /// estimate gives: where the model explains the data worse than P and
    /// R say (after a terrain change, on a terrain the basis fits badly),
    /// the published covariance says so. RLS itself keeps its own P.
    pub inflate_covariance_by_nis: bool,
}

impl EstimatorConfig {
    /// Paper RLS settings with the model's calibrated residual variance as R,
    /// and the innovation gate on (it is how unlabelled terrain changes show).
    pub fn for_model(checkpoint: &Checkpoint) -> Self {
        let mut rls = RlsConfig::new(checkpoint.model.state_dim());
        rls.measurement_noise = checkpoint.manifest.residual_variance.iter().map(|v| v.max(1e-10)).collect();
        rls.gate_probability = Some(0.9999);
        EstimatorConfig {
            rls,
            contribute_every: 30,
            min_segment_samples: 20,
            match_window: 30,
            calibration_block: 10,
            reset_covariance_on_terrain_change: false,
            inflate_covariance_by_nis: false,
        }
    }
}

/// Why a transition was not used. Nothing changes when one is refused.
#[derive(Debug, Error, PartialEq)]
pub enum TransitionReject {
    /// The transition's number is not after the last one taken: a
    /// duplicate, a reordered one, or a restart not yet confirmed.
    #[error("transition seq {got} is not after {last} (duplicate, reordered, or a restart not yet confirmed)")]
    StaleSeq {
        /// The refused transition's number.
        got: u64,
        /// The number of the last transition taken.
        last: u64,
    },
    /// The transition names another robot than this estimator's.
    #[error("transition is for robot {got:?}, this estimator is {want:?}")]
    WrongRobot {
        /// The robot the transition names.
        got: String,
        /// The robot this estimator serves.
        want: String,
    },
    /// The model could not evaluate Phi or the average increment for the
    /// transition; the model's error.
    #[error("model rejected the transition: {0}")]
    Model(String),
    /// The RLS update refused the measurement; RLS's error.
    #[error("RLS rejected the transition: {0}")]
    Rls(String),
}

impl TransitionReject {
    /// The refusal's short name, counted as `rejected.<reason>`:
    /// `stale_seq`, `wrong_robot`, `model_error` or `rls_error`.
    pub fn reason(&self) -> &'static str {
        match self {
            TransitionReject::StaleSeq { .. } => "stale_seq",
            TransitionReject::WrongRobot { .. } => "wrong_robot",
            TransitionReject::Model(_) => "model_error",
            TransitionReject::Rls(_) => "rls_error",
        }
    }
}

/// What one transition produced.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// The coefficient estimate after this transition, to publish.
    pub estimate: CoeffEstimate,
    /// Contributions to send (a segment that ended, or a periodic report).
    pub contributions: Vec<Contribution>,
    /// The robot's terrain label changed to this: ask the registry for a seed.
    pub entered: Option<String>,
    /// Unlabelled regime change: ask the registry which entry fits recent data.
    pub unlabelled_change: bool,
    /// The transition numbering restarted (ingest restarted) and is followed
    /// from this transition on ([`grip_proto::order`]).
    pub numbering_restarted: bool,
}

/// One robot's estimator, without I/O: RLS on the function encoder's
/// coefficients alpha, the robot's terrain segments, its reports to the
/// registry and the seeds it takes from it.
#[derive(Clone)]
pub struct RobotEstimator {
    robot: String,
    checkpoint: Arc<Checkpoint>,
    config: EstimatorConfig,
    rls: Rls,
    /// The segment's least squares, what contributions report.
    fit: SegmentFit,
    ws: PhiWorkspace,
    x: Vec<f32>,
    u: Vec<f32>,
    phi32: Vec<f32>,
    avg: Vec<f32>,
    phi: Vec<f64>,
    y: Vec<f64>,
    /// (Phi, y) of the last `match_window` transitions, oldest first.
    recent: VecDeque<(Vec<f64>, Vec<f64>)>,
    terrain: Option<String>,
    segment: u64,
    segment_samples: u64,
    /// Fits started since this estimator started: what its contributions
    /// number their fit with (a segment, or a regime inside one).
    fits: u64,
    seeded: Option<SeedInfo>,
    innovation: InnovationStats,
    order: SeqOrder,
}

impl std::fmt::Debug for RobotEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotEstimator")
            .field("robot", &self.robot)
            .field("terrain", &self.terrain)
            .field("rls", &self.rls)
            .finish_non_exhaustive()
    }
}

impl RobotEstimator {
    /// An estimator for `robot` starting from alpha = 0 and P_0. Refused
    /// when the model's state or control dimensions are not the fleet's, or
    /// RLS or the segment fit cannot start with `config`.
    pub fn new(robot: &str, checkpoint: Arc<Checkpoint>, config: EstimatorConfig) -> Result<Self, String> {
        let m = &checkpoint.model;
        let (n, k) = (m.state_dim(), m.num_basis());
        if n != STATE_DIM || m.control_dim() != CONTROL_DIM {
            return Err(format!("model has state/control dims {n}/{}, the fleet speaks {STATE_DIM}/{CONTROL_DIM}", m.control_dim()));
        }
        let rls = Rls::new(k, n, config.rls.clone()).map_err(|e| e.to_string())?;
        let fit = SegmentFit::new(k, &config.rls.measurement_noise, config.calibration_block).map_err(|e| e.to_string())?;
        let ws = PhiWorkspace::new(m);
        Ok(RobotEstimator {
            robot: robot.to_owned(),
            config,
            rls,
            fit,
            ws,
            x: vec![0.0; n],
            u: vec![0.0; CONTROL_DIM],
            phi32: vec![0.0; n * k],
            avg: vec![0.0; n],
            phi: vec![0.0; n * k],
            y: vec![0.0; n],
            recent: VecDeque::new(),
            terrain: None,
            segment: 0,
            segment_samples: 0,
            fits: 0,
            seeded: None,
            innovation: InnovationStats { dof: n as u32, ..Default::default() },
            order: SeqOrder::default(),
            checkpoint,
        })
    }

    /// The id of the model this estimator runs.
    pub fn model_id(&self) -> &ModelId {
        self.checkpoint.id()
    }
    /// The current coefficient estimate.
    pub fn alpha(&self) -> &[f64] {
        self.rls.coefficients()
    }
    /// The current segment's terrain: from the robot's labels, a registry
    /// match or a handed-over state; `None` when unknown.
    pub fn terrain(&self) -> Option<&str> {
        self.terrain.as_deref()
    }

    /// Phi and the measurement y = x' - x - average for a transition.
    fn measure(&mut self, t: &Transition) -> Result<(), TransitionReject> {
        for (d, s) in self.x.iter_mut().zip(&t.state) {
            *d = *s as f32;
        }
        for (d, s) in self.u.iter_mut().zip(&t.control) {
            *d = *s as f32;
        }
        let m = &self.checkpoint.model;
        let err = |e: grip_fe::ModelError| TransitionReject::Model(e.to_string());
        m.average_increment(&self.x, &self.u, t.dt as f32, &mut self.ws, &mut self.avg).map_err(err)?;
        m.phi(&self.x, &self.u, t.dt as f32, &mut self.ws, &mut self.phi32).map_err(err)?;
        for (d, s) in self.phi.iter_mut().zip(&self.phi32) {
            *d = *s as f64;
        }
        for i in 0..self.y.len() {
            self.y[i] = (t.next[i] - t.state[i]) - self.avg[i] as f64;
        }
        Ok(())
    }

    /// Squared norm of y - Phi alpha under the current alpha.
    fn prior_error(&self) -> f64 {
        let k = self.rls.num_coefficients();
        let alpha = self.rls.coefficients();
        (0..self.y.len()).map(|i| self.y[i] - (0..k).map(|j| self.phi[i * k + j] * alpha[j]).sum::<f64>()).map(|e| e * e).sum()
    }

    /// The segment's estimate for the registry: least squares over the
    /// whole segment with a covariance calibrated out of sample on the
    /// robot's own driving ([`grip_rls::SegmentFit`]), not RLS's forgetting
    /// estimate and its noise-only P.
    fn contribution(&self) -> Option<Contribution> {
        let terrain = self.terrain.clone()?;
        if self.fit.samples() < self.config.min_segment_samples {
            return None;
        }
        let fit = self.fit.estimate()?;
        Some(Contribution {
            schema_version: SCHEMA_VERSION,
            model_id: self.model_id().clone(),
            terrain,
            robot: self.robot.clone(),
            alpha: fit.alpha,
            covariance: fit.covariance,
            samples: fit.samples,
            stamp: 0.0,
            fit: Some(self.fits),
        })
    }

    fn start_segment(&mut self, terrain: Option<String>) {
        self.terrain = terrain;
        self.segment += 1;
        self.fits += 1;
        self.segment_samples = 0;
        self.seeded = None;
        self.fit.reset();
    }

    /// Predicts, then updates. A rejected transition changes nothing.
    pub fn observe(&mut self, t: &Transition) -> Result<Observation, TransitionReject> {
        if t.robot != self.robot {
            return Err(TransitionReject::WrongRobot { got: t.robot.clone(), want: self.robot.clone() });
        }
        let in_order = self.order.admit(t.seq).map_err(|Stale { got, last }| TransitionReject::StaleSeq { got, last })?;
        self.measure(t)?;
        let prediction_error = self.prior_error();
        let regime_changes = self.rls.stats().regime_changes;
        let update = self.rls.update(&self.phi, &self.y).map_err(|e| TransitionReject::Rls(e.to_string()))?;
        // Committed from here on.
        self.order.take(t.seq);
        let mut contributions = Vec::new();
        let mut entered = None;
        if t.terrain.is_some() && t.terrain != self.terrain {
            contributions.extend(self.contribution());
            self.start_segment(t.terrain.clone());
            entered = t.terrain.clone();
            if self.config.reset_covariance_on_terrain_change {
                self.rls.reset_covariance();
            }
        }
        let regime_change = self.rls.stats().regime_changes > regime_changes;
        let unlabelled_change = t.terrain.is_none() && regime_change;
        if unlabelled_change {
            self.start_segment(None);
        } else if regime_change {
            // The terrain under a label changed in place (rain, a groomed
            // rink): report the old regime, then learn the new one apart.
            contributions.extend(self.contribution());
            self.fit.reset();
            self.fits += 1;
        }
        if !matches!(update, Update::Gated { .. }) {
            // Sizes and finiteness were checked by the RLS update.
            let _ = self.fit.push(&self.phi, &self.y);
        }
        self.segment_samples += 1;
        if self.segment_samples.is_multiple_of(self.config.contribute_every) {
            contributions.extend(self.contribution());
        }
        if self.recent.len() == self.config.match_window {
            self.recent.pop_front();
        }
        self.recent.push_back((self.phi.clone(), self.y.clone()));
        let nis = update.nis();
        let i = &mut self.innovation;
        i.last_nis = nis;
        i.mean_nis += EMA_WEIGHT * (nis - i.mean_nis);
        i.mean_prediction_error += EMA_WEIGHT * (prediction_error - i.mean_prediction_error);
        let outcome = match update {
            Update::Accepted { .. } => UpdateOutcome::Accepted,
            Update::Gated { .. } => UpdateOutcome::Gated,
            Update::GateOverridden { .. } => UpdateOutcome::RegimeChange,
        };
        let estimate = CoeffEstimate {
            schema_version: SCHEMA_VERSION,
            robot: self.robot.clone(),
            model_id: self.model_id().clone(),
            seq: t.seq,
            stamp: t.stamp + t.dt,
            terrain: self.terrain.clone(),
            alpha: self.rls.coefficients().to_vec(),
            covariance: self.published_covariance(),
            prediction_error,
            nis,
            outcome,
            segment_samples: self.segment_samples,
            seeded: self.seeded.clone(),
        };
        let numbering_restarted = matches!(in_order, InOrder::Restarted { .. });
        Ok(Observation { estimate, contributions, entered, unlabelled_change, numbering_restarted })
    }

    /// Starts the current segment from a registry entry, believed as the
    /// registry would at unix time `now` (its covariance grown by the drift
    /// since it was last confirmed, plus the spread between robots: this
    /// robot's coefficients are one draw around the fleet's mean). Refused (nothing changes) when it is for another model, another
    /// terrain than the one the robot is on now, or not a valid covariance.
    pub fn seed(&mut self, entry: &RegistryEntry, how: &str, now: f64) -> Result<(), String> {
        if &entry.model_id != self.model_id() {
            return Err(format!("entry is for model {}, this estimator runs {}", entry.model_id, self.model_id()));
        }
        if how == "label" && self.terrain.as_deref() != Some(entry.terrain.as_str()) {
            return Err(format!("entry is for terrain {}, robot is now on {:?}", entry.terrain, self.terrain));
        }
        self.rls.seed(&entry.alpha, &entry.seed_covariance_at(now)).map_err(|e| e.to_string())?;
        if how == "match" {
            self.terrain = Some(entry.terrain.clone());
        }
        self.seeded = Some(SeedInfo { terrain: entry.terrain.clone(), how: how.to_owned(), revision: entry.revision });
        Ok(())
    }

    /// Numbers this robot's segment fits from `first` on. A process that
    /// serves a robot another one served before (a restart, a re-shard)
    /// must not reuse that one's numbers: the registry takes a report with
    /// the same number and more samples as that fit grown, and would
    /// replace the older fit's report with it.
    pub fn number_fits_from(&mut self, first: u64) {
        self.fits = first;
    }

    /// Continues from the state another estimator published for this robot
    /// (a robot moved between estimators): its coefficients and covariance,
    /// terrain, innovation statistics, seed and where its transition
    /// numbering stood, so the next transition updates what that estimator
    /// knew. The segment's own least-squares fit starts again: its next
    /// report to the registry is a new fit. Refused (nothing changes) for
    /// another robot or model, or a state RLS cannot start from.
    pub fn resume(&mut self, state: &EstimatorState) -> Result<(), String> {
        if state.robot != self.robot {
            return Err(format!("state is robot {:?}'s, this is {:?}", state.robot, self.robot));
        }
        if &state.model_id != self.model_id() {
            return Err(format!("state is for model {}, this estimator runs {}", state.model_id, self.model_id()));
        }
        if state.innovation.dof != self.innovation.dof {
            return Err(format!("state's innovations have {} degrees of freedom, the model {}", state.innovation.dof, self.innovation.dof));
        }
        // A published P was multiplied by the NIS inflation: take it as the
        // (more cautious) covariance to go on from.
        self.rls.seed(&state.alpha, &state.covariance).map_err(|e| e.to_string())?;
        self.terrain = state.terrain.clone();
        self.segment_samples = state.segment_samples;
        self.seeded = state.seeded.clone();
        self.innovation = state.innovation.clone();
        self.order = SeqOrder::default();
        if let Some(last) = state.last_seq {
            self.order.take(last);
        }
        self.fit.reset();
        self.recent.clear();
        Ok(())
    }

    /// What the published P is RLS's multiplied by (1 unless
    /// `inflate_covariance_by_nis`).
    pub fn covariance_inflation(&self) -> f64 {
        if !self.config.inflate_covariance_by_nis {
            return 1.0;
        }
        let i = &self.innovation;
        (i.mean_nis / f64::from(i.dof.max(1))).max(1.0)
    }

    /// The covariance the estimate and the state query report.
    fn published_covariance(&self) -> Vec<f64> {
        let scale = self.covariance_inflation();
        self.rls.covariance().iter().map(|p| p * scale).collect()
    }

    /// The recent transitions as a registry match request.
    pub fn match_request(&self) -> Option<MatchRequest> {
        if self.recent.is_empty() {
            return None;
        }
        Some(MatchRequest {
            schema_version: SCHEMA_VERSION,
            model_id: self.model_id().clone(),
            robot: self.robot.clone(),
            k: self.rls.num_coefficients() as u32,
            phi: self.recent.iter().flat_map(|(p, _)| p.iter().copied()).collect(),
            y: self.recent.iter().flat_map(|(_, y)| y.iter().copied()).collect(),
        })
    }

    /// The robot's state, as a `state` query and a handover see it: the
    /// estimate with the published covariance, terrain segment, innovation
    /// statistics and the last transition number taken, with `counters`
    /// and RLS's own counts (`rls.*`); degraded after RLS numeric failures.
    pub fn state(&self, counters: std::collections::BTreeMap<String, u64>) -> EstimatorState {
        let s = self.rls.stats();
        let mut counters = counters;
        counters.insert("rls.accepted".into(), s.accepted);
        counters.insert("rls.gated".into(), s.gated);
        counters.insert("rls.gate_overrides".into(), s.gate_overrides);
        counters.insert("rls.regime_changes".into(), s.regime_changes);
        counters.insert("rls.covariance_resets".into(), s.covariance_resets);
        counters.insert("rls.numeric_failures".into(), s.numeric_failures);
        let status = if s.numeric_failures > 0 {
            HealthStatus::Degraded(format!("{} numeric failures", s.numeric_failures))
        } else {
            HealthStatus::Ok
        };
        let covariance = self.published_covariance();
        EstimatorState {
            schema_version: SCHEMA_VERSION,
            robot: self.robot.clone(),
            model_id: self.model_id().clone(),
            terrain: self.terrain.clone(),
            alpha: self.rls.coefficients().to_vec(),
            covariance_trace: trace(&covariance, self.rls.num_coefficients()),
            covariance,
            innovation: self.innovation.clone(),
            last_seq: self.order.last(),
            segment: self.segment,
            segment_samples: self.segment_samples,
            seeded: self.seeded.clone(),
            counters,
            status,
        }
    }
}

impl RobotEstimator {
    /// Mean squared residual of `alpha` over the recent window (what a
    /// registry match is compared against before it is applied).
    pub fn window_mse(&self, alpha: &[f64]) -> f64 {
        let k = self.rls.num_coefficients();
        if alpha.len() != k || self.recent.is_empty() {
            return f64::INFINITY;
        }
        let (mut sum, mut count) = (0.0, 0usize);
        for (phi, y) in &self.recent {
            for (i, yi) in y.iter().enumerate() {
                let e = yi - (0..k).map(|j| phi[i * k + j] * alpha[j]).sum::<f64>();
                sum += e * e;
                count += 1;
            }
        }
        sum / count as f64
    }

    /// The current terrain segment's number: 0 before the first, one more
    /// with each new segment.
    pub fn segment(&self) -> u64 {
        self.segment
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_fe::{Architecture, Manifest, Model};

    /// A tiny model whose bases are fixed non-zero functions.
    fn checkpoint() -> Arc<Checkpoint> {
        let mut model = Model::zeros(Architecture::function_encoder(6, 2, 2, &[8])).unwrap();
        for (m, mlp) in model.mlps_mut().enumerate() {
            for layer in &mut mlp.layers {
                for (i, w) in layer.weight.iter_mut().enumerate() {
                    *w = (((i * 7 + m * 13) % 11) as f32 - 5.0) / 10.0;
                }
            }
        }
        let manifest = Manifest::for_model(&model, 0.1, vec![1e-4; 6]);
        Arc::new(Checkpoint::new(model, manifest).unwrap())
    }

    fn config() -> EstimatorConfig {
        let mut c = EstimatorConfig::for_model(&checkpoint());
        c.rls.gate_probability = None;
        c.contribute_every = 10;
        c.min_segment_samples = 5;
        c.calibration_block = 5;
        c
    }

    fn transition(seq: u64, terrain: &str) -> Transition {
        let s = (seq as f64 * 0.7).sin();
        Transition {
            schema_version: SCHEMA_VERSION,
            robot: "r".into(),
            seq,
            stamp: seq as f64 * 0.1,
            dt: 0.1,
            state: vec![0.0, 0.0, 0.0, s, 0.1 * s, 0.3],
            control: vec![1.0 - s, 0.2],
            next: vec![0.1, 0.01, 0.03, s + 0.05, 0.1 * s, 0.31],
            terrain: Some(terrain.into()),
        }
    }

    /// A transition the model itself generates with coefficients `alpha`.
    fn generated(ck: &Checkpoint, seq: u64, alpha: &[f32]) -> Transition {
        let mut t = transition(seq, "grass");
        let x: Vec<f32> = t.state.iter().map(|v| *v as f32).collect();
        let u: Vec<f32> = t.control.iter().map(|v| *v as f32).collect();
        let mut ws = PhiWorkspace::new(&ck.model);
        let (mut phi, mut inc) = (vec![0.0; 12], vec![0.0; 6]);
        ck.model.predict_increment(alpha, &x, &u, 0.1, &mut ws, &mut phi, &mut inc).unwrap();
        t.next = t.state.iter().zip(&inc).map(|(s, d)| s + f64::from(*d)).collect();
        t
    }

    #[test]
    fn predicts_before_updating_and_learns() {
        let ck = checkpoint();
        let mut e = RobotEstimator::new("r", ck.clone(), config()).unwrap();
        let truth = [0.7f32, -0.3];
        let first = e.observe(&generated(&ck, 1, &truth)).unwrap();
        assert_eq!(first.entered.as_deref(), Some("grass"));
        assert!(first.estimate.prediction_error > 0.0, "predicted with alpha = 0 before the update");
        for s in 2..60 {
            e.observe(&generated(&ck, s, &truth)).unwrap();
        }
        let late = e.observe(&generated(&ck, 60, &truth)).unwrap().estimate.prediction_error;
        assert!(late < 1e-3 * first.estimate.prediction_error, "error did not fall: {} -> {late}", first.estimate.prediction_error);
        for (a, t) in e.alpha().iter().zip(truth) {
            assert!((a - f64::from(t)).abs() < 0.05, "alpha {:?} vs {truth:?}", e.alpha());
        }
    }

    #[test]
    fn terrain_change_reports_the_segment_and_asks_for_a_seed() {
        let mut e = RobotEstimator::new("r", checkpoint(), config()).unwrap();
        let mut periodic = 0;
        for s in 1..=25 {
            periodic += e.observe(&transition(s, "grass")).unwrap().contributions.len();
        }
        assert_eq!(periodic, 2, "one report every 10 transitions");
        let obs = e.observe(&transition(26, "ice")).unwrap();
        assert_eq!(obs.entered.as_deref(), Some("ice"));
        assert_eq!(obs.contributions.len(), 1);
        let c = &obs.contributions[0];
        assert_eq!((c.terrain.as_str(), c.samples, &c.model_id), ("grass", 25, e.model_id()));
        assert_eq!(obs.estimate.terrain.as_deref(), Some("ice"));
        assert_eq!(obs.estimate.segment_samples, 1);
    }

    /// With the option on, entering a labelled terrain puts P back to P_0
    /// (alpha kept), so the estimate says how little it knows of the new
    /// grip; off (the default), P stays what the old terrain made it.
    #[test]
    fn a_new_terrain_label_can_reset_the_covariance_keeping_alpha() {
        let ck = checkpoint();
        let run = |reset: bool| {
            let mut c = config();
            c.reset_covariance_on_terrain_change = reset;
            let mut e = RobotEstimator::new("r", ck.clone(), c).unwrap();
            for s in 1..=40 {
                e.observe(&generated(&ck, s, &[0.7, -0.3])).unwrap();
            }
            let before = e.alpha().to_vec();
            let mut t = generated(&ck, 41, &[0.7, -0.3]);
            t.terrain = Some("ice".into());
            let obs = e.observe(&t).unwrap();
            (before, obs.estimate)
        };
        let p0 = EstimatorConfig::for_model(&ck).rls.initial_covariance;
        let (before, reset) = run(true);
        assert_eq!(reset.terrain.as_deref(), Some("ice"));
        assert_eq!(reset.covariance, vec![p0, 0.0, 0.0, p0]);
        // The transition was generated with the learned coefficients: the
        // update before the reset hardly moved them, and the reset kept them.
        for (a, b) in reset.alpha.iter().zip(&before) {
            assert!((a - b).abs() < 1e-3, "alpha {:?} -> {:?}", before, reset.alpha);
        }
        let (_, kept) = run(false);
        assert!(kept.covariance_trace() < 1e-2 * reset.covariance_trace(), "trace P kept {}", kept.covariance_trace());
    }

    /// With NIS inflation on, the published P is RLS's while the model
    /// explains the data (NIS about 0 here: generated without noise), and
    /// many times larger after the coefficients change under it, until the
    /// innovations' mean comes back down; RLS's own P is never touched.
    #[test]
    fn a_model_that_stops_explaining_the_data_publishes_a_larger_covariance() {
        let ck = checkpoint();
        let mut c = config();
        c.inflate_covariance_by_nis = true;
        let mut e = RobotEstimator::new("r", ck.clone(), c).unwrap();
        let (dry, wet) = ([0.7f32, -0.3], [-2.0f32, 1.5]);
        let mut last = None;
        for s in 1..=60 {
            last = Some(e.observe(&generated(&ck, s, &dry)).unwrap().estimate);
        }
        let est = last.unwrap();
        assert_eq!(e.covariance_inflation(), 1.0);
        assert_eq!(est.covariance, e.rls.covariance().to_vec());
        let mut peak: f64 = 1.0;
        for s in 61..=70 {
            let est = e.observe(&generated(&ck, s, &wet)).unwrap().estimate;
            let scale = e.covariance_inflation();
            assert!((est.covariance_trace() - scale * e.rls.covariance_trace()).abs() <= 1e-9 * est.covariance_trace());
            peak = peak.max(scale);
        }
        assert!(peak > 10.0, "inflation after the change peaked at {peak}");
        let state = e.state(Default::default());
        assert_eq!(state.covariance, e.published_covariance());
        assert!((state.covariance_trace - grip_proto::msg::trace(&state.covariance, 2)).abs() <= 1e-12 * state.covariance_trace);
        for s in 71..=400 {
            e.observe(&generated(&ck, s, &wet)).unwrap();
        }
        assert!(e.covariance_inflation() < 1.5, "still inflated x{} long after the change", e.covariance_inflation());
    }

    /// The terrain under one label changes in place: the old regime is
    /// reported, and later reports hold only the new regime's transitions.
    #[test]
    fn a_change_under_one_label_reports_the_old_regime_and_starts_again() {
        let ck = checkpoint();
        let mut c = config();
        c.rls.gate_probability = Some(0.9999);
        c.contribute_every = 1000;
        let mut e = RobotEstimator::new("r", ck.clone(), c).unwrap();
        let (dry, wet) = ([0.7f32, -0.3], [-2.0f32, 1.5]);
        for s in 1..=60 {
            assert!(e.observe(&generated(&ck, s, &dry)).unwrap().contributions.is_empty());
        }
        let mut reports = Vec::new();
        let mut changed_at = None;
        for s in 61..=120 {
            let obs = e.observe(&generated(&ck, s, &wet)).unwrap();
            if obs.estimate.outcome == UpdateOutcome::RegimeChange && changed_at.is_none() {
                changed_at = Some(s);
            }
            reports.extend(obs.contributions);
        }
        let Some(at) = changed_at else { panic!("the RLS gate never saw the change") };
        assert_eq!(reports.len(), 1, "one report of the old regime: {reports:?}");
        let old = &reports[0];
        assert_eq!(old.terrain, "grass");
        assert!(old.samples >= 60 && old.samples < at, "the old regime's transitions only: {} (change at {at})", old.samples);
        for (a, t) in old.alpha.iter().zip(dry) {
            assert!((a - f64::from(t)).abs() < 0.05, "old regime's alpha {:?}", old.alpha);
        }
        // What is reported next is the new regime alone.
        let Some(next) = e.contribution() else { panic!("not enough of the new regime to report") };
        assert!(next.samples <= 120 - at + 1, "{} samples since the change at {at}", next.samples);
        for (a, t) in next.alpha.iter().zip(wet) {
            assert!((a - f64::from(t)).abs() < 0.05, "new regime's alpha {:?}", next.alpha);
        }
    }

    #[test]
    fn a_restarted_ingest_is_followed_after_one_transition() {
        let mut e = RobotEstimator::new("r", checkpoint(), config()).unwrap();
        for s in [1, 2, 3, u64::MAX] {
            e.observe(&transition(s, "grass")).unwrap();
        }
        let before = format!("{:?}", e.state(Default::default()));
        // Numbered from 1 again (a restart, or after u64::MAX): one refused...
        assert_eq!(e.observe(&transition(1, "grass")).unwrap_err().reason(), "stale_seq");
        assert_eq!(format!("{:?}", e.state(Default::default())), before, "a refused transition changes no estimate");
        // ...and its successor is taken, and so is everything after it.
        assert!(e.observe(&transition(2, "grass")).unwrap().numbering_restarted);
        let next = e.observe(&transition(3, "grass")).unwrap();
        assert!(!next.numbering_restarted);
        assert_eq!(e.state(Default::default()).last_seq, Some(3));
    }

    #[test]
    fn a_resumed_robot_goes_on_exactly_where_the_other_estimator_was() {
        let ck = checkpoint();
        let truth = [0.7f32, -0.3];
        let mut before = RobotEstimator::new("r", ck.clone(), config()).unwrap();
        for s in 1..=30 {
            before.observe(&generated(&ck, s, &truth)).unwrap();
        }
        // As it crosses the network: the state query's JSON.
        let state: EstimatorState = grip_proto::decode(&grip_proto::encode(&before.state(Default::default()))).unwrap();
        let mut after = RobotEstimator::new("r", ck.clone(), config()).unwrap();
        after.number_fits_from(1_000);
        after.resume(&state).unwrap();
        let mut fresh = RobotEstimator::new("r", ck.clone(), config()).unwrap();
        // A transition the other estimator had already taken is stale here too.
        assert_eq!(after.observe(&generated(&ck, 30, &truth)).unwrap_err().reason(), "stale_seq");
        let (mut contributed_before, mut contributed_after) = (Vec::new(), Vec::new());
        for s in 31..=45 {
            let t = generated(&ck, s, &truth);
            let (a, b) = (before.observe(&t).unwrap(), after.observe(&t).unwrap());
            assert_eq!(a.estimate.alpha, b.estimate.alpha, "alpha at seq {s}");
            assert_eq!(a.estimate.covariance, b.estimate.covariance, "P at seq {s}");
            assert_eq!((a.estimate.terrain, a.estimate.segment_samples), (b.estimate.terrain, b.estimate.segment_samples));
            assert!(b.entered.is_none(), "the terrain was handed over: no seed to ask for");
            contributed_before.extend(a.contributions.into_iter().map(|c| c.fit));
            contributed_after.extend(b.contributions.into_iter().map(|c| c.fit));
            fresh.observe(&t).unwrap();
            if s == 31 {
                let gap = fresh.alpha().iter().zip(before.alpha()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                assert!(gap > 1e-2, "a fresh start would not know the same after one transition: {gap}");
            }
        }
        // Reports after the move are new fits, numbered apart from the other estimator's.
        assert!(!contributed_after.is_empty() && contributed_after.iter().all(|f| f.is_some_and(|n| n >= 1_000)), "{contributed_after:?}");
        assert!(contributed_before.iter().all(|f| f.is_some_and(|n| n < 1_000)), "{contributed_before:?}");

        // What cannot be resumed from changes nothing.
        let untouched = format!("{:?}", fresh.state(Default::default()));
        let mut other_robot = state.clone();
        other_robot.robot = "s".into();
        let mut other_model = state.clone();
        other_model.model_id = ModelId::from_digest(&[9; 16]);
        let mut indefinite = state.clone();
        indefinite.covariance = vec![1.0, 2.0, 2.0, 1.0];
        for bad in [other_robot, other_model, indefinite] {
            assert!(fresh.resume(&bad).is_err());
            assert_eq!(format!("{:?}", fresh.state(Default::default())), untouched);
        }
    }

    #[test]
    fn rejected_transitions_and_seeds_change_nothing() {
        let mut e = RobotEstimator::new("r", checkpoint(), config()).unwrap();
        for s in 1..=5 {
            e.observe(&transition(s, "grass")).unwrap();
        }
        let before = format!("{:?}", e.state(Default::default()));
        assert_eq!(e.observe(&transition(5, "grass")).unwrap_err().reason(), "stale_seq");
        let mut other = transition(6, "grass");
        other.robot = "s".into();
        assert_eq!(e.observe(&other).unwrap_err().reason(), "wrong_robot");
        let entry = |model: ModelId, terrain: &str, cov: Vec<f64>| RegistryEntry {
            schema_version: SCHEMA_VERSION,
            model_id: model,
            terrain: terrain.into(),
            alpha: vec![1.0, 2.0],
            covariance: cov,
            revision: 1,
            version: 1,
            drift: 0.0,
            spread: 0.0,
            contributions: 1,
            contributors: vec!["x".into()],
            created: 0.0,
            updated: 0.0,
        };
        let id = e.model_id().clone();
        assert!(e.seed(&entry(ModelId::from_digest(&[9; 16]), "grass", vec![1.0, 0.0, 0.0, 1.0]), "label", 0.0).is_err());
        assert!(e.seed(&entry(id.clone(), "ice", vec![1.0, 0.0, 0.0, 1.0]), "label", 0.0).is_err());
        assert!(e.seed(&entry(id.clone(), "grass", vec![1.0, 2.0, 2.0, 1.0]), "label", 0.0).is_err(), "not positive definite");
        assert_eq!(format!("{:?}", e.state(Default::default())), before);
        e.seed(&entry(id, "grass", vec![0.5, 0.0, 0.0, 0.5]), "label", 0.0).unwrap();
        assert_eq!(e.alpha(), &[1.0, 2.0]);
        assert_eq!(e.state(Default::default()).seeded.unwrap().terrain, "grass");
    }
}
