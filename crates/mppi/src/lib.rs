//! # grip-mppi: model predictive path integral control
//!
//! Given a nominal control sequence `U = (u_0 .. u_{H-1})`, each call to
//! [`Mppi::plan`] samples K perturbations `eps_k,t ~ N(0, Sigma)` (Sigma
//! diagonal), rolls out `v_k,t = clamp(u_t + eps_k,t)` through the dynamics
//! from the current state and scores each rollout
//!
//! ```text
//! S_k = sum_t [ c(x_k,t+1, v_k,t, t) + lambda u_t^T Sigma^-1 eps_k,t ] + phi(x_k,H)
//! ```
//!
//! (stage cost on the state each control leads to, as pytorch_mppi does; the
//! second term is the importance-sampling correction of Williams et al.,
//! "Information Theoretic MPC for Model-Based Reinforcement Learning", 2017).
//! The update is the softmin-weighted mean of the perturbations,
//!
//! ```text
//! w_k = exp(-(S_k - min_j S_j) / lambda) / eta,    U <- clamp(U + SG(sum_k w_k eps_k))
//! ```
//!
//! where SG is the 5-point Savitzky-Golay filter `[-3, 12, 17, 12, -3] / 35`
//! along the horizon (MPPI-Generic, Vlahov et al. 2024), and `eps` is the
//! perturbation after clamping, so the update never points outside the
//! bounds. Sample 0 is always the unperturbed nominal, so a good warm start
//! cannot be lost to an unlucky draw. Between calls the nominal shifts one
//! step (the last control repeats): the planner expects to be called once
//! per `dt`.
//!
//! Over uncertain dynamics ([`MppiConfig::draws`] = d) each sequence is
//! rolled out under d draws of the model (same perturbation, same seed)
//! and `S_k` is their mean or their CVaR ([`Risk`]): a sequence is judged
//! by what it costs over what the dynamics might be, not under one guess.
//!
//! Rollouts are batched: one [`BatchDynamics::step`] per horizon step over
//! all K samples. A rollout whose state or cost stops being finite gets
//! weight zero. Randomness is a seeded ChaCha8 stream, so the same calls
//! give the same plans. All buffers live in [`Mppi`]; after the first call
//! `plan` does not allocate. No I/O, no clock, no logging.

#![warn(missing_docs)]

mod config;
pub mod examples;
mod planner;
mod smoothing;
#[cfg(test)]
mod tests;

pub use config::{ConfigError, MppiConfig, Risk};
pub use planner::{Mppi, MppiError, Plan};
pub use smoothing::savitzky_golay;

/// A dynamics model that advances many states at once.
///
/// With [`MppiConfig::draws`] = d > 1 the planner rolls every control
/// sequence out under d versions of the dynamics: a step's rows are
/// sample-major (row `k d + i` is sample k under draw i) and the nominal's
/// are its d draws, so a model that is unsure of itself gives row r its
/// draw `r % d` (draw 0 its best guess, which the nominal's path shows).
/// A model that ignores the rows' index rolls out d copies.
pub trait BatchDynamics {
    /// Why a step failed; the planner returns it as `MppiError::Dynamics`.
    type Error: std::error::Error + Send + Sync + 'static;

    /// Values in one state row (n).
    fn state_dim(&self) -> usize;
    /// Values in one control row (m).
    fn control_dim(&self) -> usize;

    /// Advances `rows = states.len() / state_dim` states by `dt` with each
    /// row's control held: `states` and `next` are rows x state_dim,
    /// `controls` rows x control_dim.
    fn step(&mut self, states: &[f32], controls: &[f32], dt: f32, next: &mut [f32]) -> Result<(), Self::Error>;
}

/// What the planner minimises.
pub trait Cost {
    /// Cost of reaching `state` with `control` at horizon step `t`.
    fn stage(&self, state: &[f32], control: &[f32], t: usize) -> f32;
    /// Cost of the state at the end of the horizon.
    fn terminal(&self, state: &[f32]) -> f32;
}
