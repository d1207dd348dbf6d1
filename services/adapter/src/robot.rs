//! One robot's online MAML: predict each transition with the weights
//! adapted so far, remember it, adapt again.

use grip_fe::{Checkpoint, Model, ModelKind, PhiWorkspace};
use grip_proto::msg::{AdaptedWeights, Transition};
use grip_proto::order::{InOrder, SeqOrder, Stale};
use grip_proto::SCHEMA_VERSION;
use grip_train::maml::MamlAdapter;
use std::sync::Arc;
use thiserror::Error;

/// How a robot's adapter adapts: on how many transitions, and how often.
#[derive(Clone, Debug, PartialEq)]
pub struct AdapterConfig {
    /// Most recent transitions the inner steps fit (the offline evaluation's default).
    pub buffer: usize,
    /// Adapt after every this many transitions (1: after each).
    pub every: u64,
}

impl Default for AdapterConfig {
    fn default() -> Self {
        AdapterConfig { buffer: 50, every: 1 }
    }
}

/// Why a transition was not used. Nothing changes when one is refused.
#[derive(Debug, Error)]
pub enum TransitionReject {
    /// The transition names another robot than this adapter's.
    #[error("transition for robot {got:?} sent to the adapter of {want:?}")]
    WrongRobot {
        /// The robot the transition names.
        got: String,
        /// The robot this adapter serves.
        want: String,
    },
    /// The transition's number is not after the last one taken: a
    /// duplicate, a reordered one, or a restart not yet confirmed.
    #[error("transition seq {got} is not after the last one, {last}")]
    StaleSeq {
        /// The refused transition's number.
        got: u64,
        /// The number of the last transition taken.
        last: u64,
    },
    /// The current weights could not predict the transition; the model's error.
    #[error("the model cannot take this transition: {0}")]
    Model(String),
}

impl TransitionReject {
    /// The refusal's short name, counted as `rejected.<reason>`:
    /// `wrong_robot`, `stale_seq` or `model_error`.
    pub fn reason(&self) -> &'static str {
        match self {
            TransitionReject::WrongRobot { .. } => "wrong_robot",
            TransitionReject::StaleSeq { .. } => "stale_seq",
            TransitionReject::Model(_) => "model_error",
        }
    }
}

/// What one transition did.
#[derive(Debug)]
pub struct Step {
    /// The weights to publish for the planner: the current ones, with the
    /// error of predicting this transition before adapting on it.
    pub weights: AdaptedWeights,
    /// False when the weights are the previous ones: not an adapting
    /// transition (`every`), or the inner steps produced non-finite weights.
    pub adapted: bool,
    /// The inner steps gave weights that are not valid (non-finite, say),
    /// so the previous weights were kept.
    pub diverged: bool,
    /// The transition numbering restarted (ingest restarted) and is followed
    /// from this transition on ([`grip_proto::order`]).
    pub numbering_restarted: bool,
}

/// One robot's online MAML, without I/O: each transition is predicted with
/// the current weights and kept, then the inner steps start again from the
/// meta weights on the most recent transitions.
#[derive(Debug)]
pub struct RobotAdapter {
    robot: String,
    checkpoint: Arc<Checkpoint>,
    config: AdapterConfig,
    maml: MamlAdapter,
    /// The weights the planner drives with: the meta weights until the first adaptation.
    current: Model,
    ws: PhiWorkspace,
    phi: Vec<f32>,
    pred: Vec<f32>,
    order: SeqOrder,
    since_adapted: u64,
}

impl RobotAdapter {
    /// An adapter for `robot` driving with the checkpoint's meta weights.
    /// Refused when the checkpoint is not a MAML model, `config.every` is 0,
    /// or MAML cannot be set up from the manifest's training settings and
    /// `config.buffer`.
    pub fn new(robot: &str, checkpoint: Arc<Checkpoint>, config: AdapterConfig) -> Result<Self, String> {
        let arch = &checkpoint.model.arch;
        if arch.kind != ModelKind::Maml {
            return Err(format!("the adapter runs MAML checkpoints; this one is {:?}", arch.kind));
        }
        if config.every == 0 {
            return Err("adapt every must be at least 1 transition".into());
        }
        let maml = MamlAdapter::from_checkpoint(&checkpoint, config.buffer).map_err(|e| e.to_string())?;
        let n = arch.state_dim;
        Ok(RobotAdapter {
            robot: robot.to_owned(),
            current: checkpoint.model.clone(),
            ws: PhiWorkspace::new(&checkpoint.model),
            phi: vec![0.0; n],
            pred: vec![0.0; n],
            checkpoint,
            config,
            maml,
            order: SeqOrder::default(),
            since_adapted: 0,
        })
    }

    /// The robot this adapter serves.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// The weights the planner should drive with now.
    pub fn current(&self) -> &Model {
        &self.current
    }

    /// Predicts `t` with the current weights, then adapts on it.
    pub fn observe(&mut self, t: &Transition) -> Result<Step, TransitionReject> {
        if t.robot != self.robot {
            return Err(TransitionReject::WrongRobot { got: t.robot.clone(), want: self.robot.clone() });
        }
        let in_order = self.order.admit(t.seq).map_err(|Stale { got, last }| TransitionReject::StaleSeq { got, last })?;
        let x: Vec<f32> = t.state.iter().map(|&v| v as f32).collect();
        let u: Vec<f32> = t.control.iter().map(|&v| v as f32).collect();
        let y: Vec<f32> = t.next.iter().zip(&t.state).map(|(b, a)| (b - a) as f32).collect();
        let dt = t.dt as f32;
        self.current
            .predict_increment(&[1.0], &x, &u, dt, &mut self.ws, &mut self.phi, &mut self.pred)
            .map_err(|e| TransitionReject::Model(e.to_string()))?;
        let prediction_error = y.iter().zip(&self.pred).map(|(a, b)| f64::from(a - b).powi(2)).sum();
        // Committed from here on: the transition is valid data.
        self.maml.observe(&x, &u, dt, &y);
        self.order.take(t.seq);
        self.since_adapted += 1;
        let (mut adapted, mut diverged) = (false, false);
        if self.since_adapted >= self.config.every {
            self.since_adapted = 0;
            match self.maml.adapted().map_err(|e| e.to_string()).and_then(|m| m.validate().map(|()| m).map_err(|e| e.to_string())) {
                Ok(model) => {
                    self.current = model;
                    adapted = true;
                }
                // Too large a step for this buffer: keep driving with the last good weights.
                Err(_) => diverged = true,
            }
        }
        let weights = AdaptedWeights {
            schema_version: SCHEMA_VERSION,
            robot: self.robot.clone(),
            model_id: self.checkpoint.id().clone(),
            seq: t.seq,
            stamp: t.stamp + t.dt,
            prediction_error,
            samples: self.maml.samples() as u32,
            steps: self.maml.inner_steps() as u32,
            params: self.current.params(),
        };
        Ok(Step { weights, adapted, diverged, numbering_restarted: matches!(in_order, InOrder::Restarted { .. }) })
    }
}

#[cfg(test)]
mod tests;
