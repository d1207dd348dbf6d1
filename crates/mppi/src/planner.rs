//! The MPPI iteration: shift, sample, roll out, weigh, update, roll out the nominal.

use crate::config::{ConfigError, MppiConfig};
use crate::smoothing::savitzky_golay;
use crate::{BatchDynamics, Cost};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use thiserror::Error;

/// Why a planner could not be built or an iteration failed.
#[derive(Debug, Error)]
pub enum MppiError {
    /// The configuration is invalid, or has another number of controls
    /// than the dynamics.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The dynamics' control count or the initial state's length is not
    /// what the planner expects.
    #[error("wrong size for {what}: expected {expected}, got {got}")]
    Shape {
        /// What was mis-sized.
        what: &'static str,
        /// The size it must have.
        expected: usize,
        /// The size it has.
        got: usize,
    },
    /// The initial state contains a NaN or infinity.
    #[error("initial state contains NaN or infinity")]
    NonFiniteState,
    /// The dynamics' `step` failed; its error is the source.
    #[error("dynamics step failed")]
    Dynamics(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// No rollout had a finite cost; holds the number of rollouts (K).
    #[error("none of the {0} rollouts had a finite cost")]
    NoFiniteRollout(usize),
}

/// One iteration's result, borrowed from the planner's buffers.
#[derive(Clone, Copy, Debug)]
pub struct Plan<'a> {
    /// First control of the updated nominal: the command to apply now.
    pub command: &'a [f32],
    /// Cost of the updated nominal (stage + terminal, no sampling term);
    /// infinite if its rollout left the finite numbers.
    pub cost: f32,
    /// Nominal controls, H x m.
    pub controls: &'a [f32],
    /// Nominal states x_0 .. x_H, (H + 1) x n, under draw 0 of the
    /// dynamics. Always finite: if the rollout diverges, the last finite
    /// state is held.
    pub states: &'a [f32],
    /// The nominal's cost under each dynamics draw (`cost` first; one
    /// value without draws): how much what the dynamics might be changes
    /// what this plan costs.
    pub draw_costs: &'a [f32],
    /// Rollouts with a finite cost this iteration.
    pub finite_samples: usize,
    /// Effective sample size `1 / sum w_k^2`: near 1 means one rollout took
    /// all the weight (lambda too small), near K means no preference.
    pub effective_samples: f32,
}

/// A sampling planner; see the crate docs for the mathematics.
#[derive(Debug)]
pub struct Mppi {
    cfg: MppiConfig,
    m: usize,
    /// State dimension, known from the first `plan` (0 before).
    n: usize,
    rng: ChaCha8Rng,
    inv_var: Vec<f32>,
    /// Nominal controls, H x m.
    u: Vec<f32>,
    /// Clamped perturbations, H x K x m (t-major, so one step's rows are contiguous).
    eps: Vec<f32>,
    /// One step's controls for all rollouts, K d x m (each sample's control
    /// once per dynamics draw).
    ctrl: Vec<f32>,
    /// K d x n: sample k under draw i is row `k d + i`.
    states: Vec<f32>,
    next: Vec<f32>,
    /// Per row (K d), then combined per sample by the risk measure into `costs`.
    row_costs: Vec<f32>,
    costs: Vec<f32>,
    /// One sample's costs over its draws, for the CVaR's sort.
    tail: Vec<f32>,
    weights: Vec<f32>,
    du: Vec<f32>,
    du_smooth: Vec<f32>,
    nominal: Vec<f32>,
    /// The nominal under every draw: this step's states, the next, the controls (d rows).
    nominal_rows: [Vec<f32>; 2],
    nominal_ctrl: Vec<f32>,
    draw_costs: Vec<f32>,
    warm: bool,
}

impl Mppi {
    /// A planner for dynamics with `control_dim` controls, its nominal at
    /// zero (clamped into the bounds); refused if the configuration is
    /// invalid or describes another number of controls.
    pub fn new(config: MppiConfig, control_dim: usize) -> Result<Self, MppiError> {
        config.validate()?;
        if config.control_dim() != control_dim {
            return Err(ConfigError {
                field: "noise_sigma",
                why: format!("has {} values, the dynamics has {control_dim} controls", config.control_dim()),
            }
            .into());
        }
        let (k, h, m, d) = (config.samples, config.horizon, control_dim, config.draws);
        let mut mppi = Mppi {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            inv_var: config.noise_sigma.iter().map(|s| 1.0 / (s * s)).collect(),
            m,
            n: 0,
            u: vec![0.0; h * m],
            eps: vec![0.0; h * k * m],
            ctrl: vec![0.0; k * d * m],
            states: Vec::new(),
            next: Vec::new(),
            row_costs: vec![0.0; k * d],
            costs: vec![0.0; k],
            tail: vec![0.0; d],
            weights: vec![0.0; k],
            du: vec![0.0; h * m],
            du_smooth: vec![0.0; h * m],
            nominal: Vec::new(),
            nominal_rows: [Vec::new(), Vec::new()],
            nominal_ctrl: vec![0.0; d * m],
            draw_costs: vec![0.0; d],
            warm: false,
            cfg: config,
        };
        mppi.reset();
        Ok(mppi)
    }

    /// The settings it was built with.
    pub fn config(&self) -> &MppiConfig {
        &self.cfg
    }

    /// The nominal control sequence, H x m.
    pub fn nominal_controls(&self) -> &[f32] {
        &self.u
    }

    /// Forgets the warm start: the nominal becomes zero (clamped into the
    /// bounds). Use it when the goal changes or the robot was stopped.
    pub fn reset(&mut self) {
        for (i, u) in self.u.iter_mut().enumerate() {
            let j = i % self.m;
            *u = 0.0f32.clamp(self.cfg.control_min[j], self.cfg.control_max[j]);
        }
        self.warm = false;
    }

    /// One MPPI iteration from state `x0`.
    pub fn plan<D: BatchDynamics, C: Cost>(&mut self, x0: &[f32], dynamics: &mut D, cost: &C) -> Result<Plan<'_>, MppiError> {
        if dynamics.control_dim() != self.m {
            return Err(MppiError::Shape { what: "dynamics control_dim", expected: self.m, got: dynamics.control_dim() });
        }
        let n = dynamics.state_dim();
        if x0.len() != n {
            return Err(MppiError::Shape { what: "initial state", expected: n, got: x0.len() });
        }
        if x0.iter().any(|v| !v.is_finite()) {
            return Err(MppiError::NonFiniteState);
        }
        if n != self.n {
            // The only allocation after `new`, on the first call.
            let (k, h, d) = (self.cfg.samples, self.cfg.horizon, self.cfg.draws);
            self.n = n;
            self.states = vec![0.0; k * d * n];
            self.next = vec![0.0; k * d * n];
            self.nominal = vec![0.0; (h + 1) * n];
            self.nominal_rows = [vec![0.0; d * n], vec![0.0; d * n]];
        }
        if self.warm {
            self.shift();
        }
        self.sample();
        self.rollouts(x0, dynamics, cost)?;
        let (finite_samples, effective_samples) = self.weigh()?;
        self.update();
        self.rollout_nominal(x0, dynamics, cost)?;
        self.warm = true;
        Ok(Plan {
            command: &self.u[..self.m],
            cost: self.draw_costs[0],
            controls: &self.u,
            states: &self.nominal,
            draw_costs: &self.draw_costs,
            finite_samples,
            effective_samples,
        })
    }

    /// Drops the control just applied; the last one repeats.
    fn shift(&mut self) {
        let (m, len) = (self.m, self.u.len());
        if len > m {
            self.u.copy_within(m.., 0);
            self.u.copy_within(len - 2 * m..len - m, len - m);
        }
    }

    fn sample(&mut self) {
        let (k_n, m) = (self.cfg.samples, self.m);
        let (lo, hi, sigma) = (&self.cfg.control_min, &self.cfg.control_max, &self.cfg.noise_sigma);
        // Draw first, then scale and clamp in a second pass the compiler can vectorise.
        for e in self.eps.iter_mut() {
            *e = self.rng.sample(StandardNormal);
        }
        for (t, eps_t) in self.eps.chunks_exact_mut(k_n * m).enumerate() {
            let u_t = &self.u[t * m..(t + 1) * m];
            // Sample 0 stays the nominal itself.
            eps_t[..m].fill(0.0);
            for e in eps_t[m..].chunks_exact_mut(m) {
                for j in 0..m {
                    e[j] = (u_t[j] + sigma[j] * e[j]).clamp(lo[j], hi[j]) - u_t[j];
                }
            }
        }
    }

    fn rollouts<D: BatchDynamics, C: Cost>(&mut self, x0: &[f32], dynamics: &mut D, cost: &C) -> Result<(), MppiError> {
        let (k_n, h, m, n, d) = (self.cfg.samples, self.cfg.horizon, self.m, self.n, self.cfg.draws);
        let (dt, lambda) = (self.cfg.dt, self.cfg.lambda);
        for row in self.states.chunks_exact_mut(n) {
            row.copy_from_slice(x0);
        }
        self.row_costs.fill(0.0);
        for t in 0..h {
            let eps_t = &self.eps[t * k_n * m..(t + 1) * k_n * m];
            let u_t = &self.u[t * m..(t + 1) * m];
            // Row k d + i: sample k's control, under draw i.
            for (c, e) in self.ctrl.chunks_exact_mut(d * m).zip(eps_t.chunks_exact(m)) {
                for c in c.chunks_exact_mut(m) {
                    for j in 0..m {
                        c[j] = u_t[j] + e[j];
                    }
                }
            }
            dynamics.step(&self.states, &self.ctrl, dt, &mut self.next).map_err(|e| MppiError::Dynamics(Box::new(e)))?;
            for row in 0..k_n * d {
                let (prev, next) = (&self.states[row * n..(row + 1) * n], &mut self.next[row * n..(row + 1) * n]);
                if next.iter().any(|v| !v.is_finite()) {
                    // Hold a finite state so the model never sees NaN; the rollout is out.
                    next.copy_from_slice(prev);
                    self.row_costs[row] = f32::INFINITY;
                    continue;
                }
                if !self.row_costs[row].is_finite() {
                    continue;
                }
                let e = &eps_t[(row / d) * m..(row / d + 1) * m];
                let is: f32 = (0..m).map(|j| u_t[j] * self.inv_var[j] * e[j]).sum();
                let s = self.row_costs[row] + cost.stage(next, &self.ctrl[row * m..(row + 1) * m], t) + lambda * is;
                self.row_costs[row] = if s.is_finite() { s } else { f32::INFINITY };
            }
            std::mem::swap(&mut self.states, &mut self.next);
        }
        for (c, x) in self.row_costs.iter_mut().zip(self.states.chunks_exact(n)) {
            let s = *c + cost.terminal(x);
            *c = if s.is_finite() { s } else { f32::INFINITY };
        }
        let worst = self.cfg.risk.worst(d);
        for (c, rows) in self.costs.iter_mut().zip(self.row_costs.chunks_exact(d)) {
            *c = combine(rows, worst, &mut self.tail);
        }
        Ok(())
    }

    /// Softmin weights; returns (finite rollouts, effective sample size).
    fn weigh(&mut self) -> Result<(usize, f32), MppiError> {
        let min = self.costs.iter().copied().filter(|c| c.is_finite()).fold(f32::INFINITY, f32::min);
        if !min.is_finite() {
            return Err(MppiError::NoFiniteRollout(self.cfg.samples));
        }
        let inv_lambda = 1.0 / self.cfg.lambda;
        let mut sum = 0.0;
        let mut finite = 0;
        for (w, &c) in self.weights.iter_mut().zip(&self.costs) {
            *w = if c.is_finite() {
                finite += 1;
                (-(c - min) * inv_lambda).exp()
            } else {
                0.0
            };
            sum += *w;
        }
        // sum >= 1: the best rollout has weight exp(0).
        let mut sq = 0.0;
        for w in self.weights.iter_mut() {
            *w /= sum;
            sq += *w * *w;
        }
        Ok((finite, 1.0 / sq))
    }

    fn update(&mut self) {
        let (k_n, h, m) = (self.cfg.samples, self.cfg.horizon, self.m);
        self.du.fill(0.0);
        for t in 0..h {
            let du_t = &mut self.du[t * m..(t + 1) * m];
            for (k, &w) in self.weights.iter().enumerate() {
                if w == 0.0 {
                    continue;
                }
                let e = &self.eps[(t * k_n + k) * m..(t * k_n + k + 1) * m];
                for j in 0..m {
                    du_t[j] += w * e[j];
                }
            }
        }
        if self.cfg.smoothing {
            savitzky_golay(&self.du, m, &mut self.du_smooth);
        } else {
            self.du_smooth.copy_from_slice(&self.du);
        }
        for (i, (u, d)) in self.u.iter_mut().zip(&self.du_smooth).enumerate() {
            let j = i % m;
            *u = (*u + d).clamp(self.cfg.control_min[j], self.cfg.control_max[j]);
        }
    }

    /// The updated nominal under every draw (d rows): its path under draw
    /// 0 into `nominal`, its cost under each into `draw_costs`.
    fn rollout_nominal<D: BatchDynamics, C: Cost>(&mut self, x0: &[f32], dynamics: &mut D, cost: &C) -> Result<(), MppiError> {
        let (h, m, n) = (self.cfg.horizon, self.m, self.n);
        let [rows, next_rows] = &mut self.nominal_rows;
        for row in rows.chunks_exact_mut(n) {
            row.copy_from_slice(x0);
        }
        self.nominal[..n].copy_from_slice(x0);
        self.draw_costs.fill(0.0);
        for t in 0..h {
            let u_t = &self.u[t * m..(t + 1) * m];
            for c in self.nominal_ctrl.chunks_exact_mut(m) {
                c.copy_from_slice(u_t);
            }
            dynamics.step(rows, &self.nominal_ctrl, self.cfg.dt, next_rows).map_err(|e| MppiError::Dynamics(Box::new(e)))?;
            for ((prev, next), total) in rows.chunks_exact(n).zip(next_rows.chunks_exact_mut(n)).zip(self.draw_costs.iter_mut()) {
                if next.iter().any(|v| !v.is_finite()) {
                    next.copy_from_slice(prev);
                    *total = f32::INFINITY;
                } else if total.is_finite() {
                    *total += cost.stage(next, u_t, t);
                }
            }
            std::mem::swap(rows, next_rows);
            self.nominal[(t + 1) * n..(t + 2) * n].copy_from_slice(&rows[..n]);
        }
        for (total, x) in self.draw_costs.iter_mut().zip(rows.chunks_exact(n)) {
            let s = *total + cost.terminal(x);
            *total = if s.is_nan() { f32::INFINITY } else { s };
        }
        Ok(())
    }
}

/// One sequence's cost from its costs under the draws: the mean of the
/// `worst` largest (all of them: the expected cost); infinite if any is.
fn combine(costs: &[f32], worst: usize, scratch: &mut [f32]) -> f32 {
    if costs.iter().any(|c| !c.is_finite()) {
        return f32::INFINITY;
    }
    if worst >= costs.len() {
        return costs.iter().sum::<f32>() / costs.len() as f32;
    }
    let scratch = &mut scratch[..costs.len()];
    scratch.copy_from_slice(costs);
    scratch.sort_unstable_by(|a, b| b.total_cmp(a));
    scratch[..worst].iter().sum::<f32>() / worst as f32
}
