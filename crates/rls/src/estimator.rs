//! The estimator: state, the update step, seeding and reset.

use serde::{Deserialize, Serialize};

use crate::chi2::chi_square_quantile;
use crate::kernel::{correction, innovation, symmetrize, Step, Workspace};
use crate::linalg::{cholesky_in_place, dot};
use crate::{RlsConfig, RlsError};

/// Weight of a new accepted NIS in [`RlsStats::mean_nis`].
const NIS_EMA_WEIGHT: f64 = 0.05;
/// Relative asymmetry tolerated in a seeded covariance (then symmetrised).
const SEED_SYMMETRY_TOLERANCE: f64 = 1e-9;

/// Outcome of one [`Rls::update`]. `nis` is the normalised innovation squared
/// e^T S^-1 e, chi-square with n degrees of freedom when the model is right.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Update {
    /// The sample passed the gate (or the gate is off) and was applied.
    Accepted {
        /// The sample's normalised innovation squared.
        nis: f64,
    },
    /// The gate rejected the sample; nothing changed.
    Gated {
        /// The sample's normalised innovation squared.
        nis: f64,
    },
    /// The gate would have rejected it, but it came after
    /// `max_consecutive_rejections` gated samples in a row (a regime change,
    /// not an outlier), so it was applied. The gate stays open, and further
    /// samples over it are applied too, until one passes it again.
    GateOverridden {
        /// The sample's normalised innovation squared.
        nis: f64,
    },
}

impl Update {
    /// The sample's normalised innovation squared.
    pub fn nis(&self) -> f64 {
        match *self {
            Update::Accepted { nis } | Update::Gated { nis } | Update::GateOverridden { nis } => nis,
        }
    }

    /// Whether the sample changed alpha and P.
    pub fn is_committed(&self) -> bool {
        !matches!(self, Update::Gated { .. })
    }
}

/// Counters since construction; [`Rls::reset`] keeps them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RlsStats {
    /// Samples applied after passing the gate (overrides not included).
    pub accepted: u64,
    /// Samples rejected by the gate.
    pub gated: u64,
    /// Samples applied although over the gate (see [`Update::GateOverridden`]).
    pub gate_overrides: u64,
    /// Calls rejected for wrong lengths or non-finite values.
    pub rejected_invalid: u64,
    /// Updates abandoned because the result was not SPD or not finite.
    pub numeric_failures: u64,
    /// Applied samples whose excitation was too small to forget on.
    pub forgetting_skipped: u64,
    /// Calls to [`Rls::reset`].
    pub resets: u64,
    /// Calls to [`Rls::reset_covariance`].
    pub covariance_resets: u64,
    /// Gate openings after a run of rejections (each one reset P to P_0
    /// when `reset_covariance_on_regime_change` is set).
    pub regime_changes: u64,
    /// NIS of the last valid sample, whatever the gate decided.
    pub last_nis: f64,
    /// Exponential moving average (weight 0.05) of the NIS of accepted samples.
    pub mean_nis: f64,
}

/// Recursive least squares on k coefficients from n-dimensional linear
/// measurements; see the crate documentation for the algorithm.
#[derive(Clone)]
pub struct Rls {
    k: usize,
    n: usize,
    config: RlsConfig,
    trace_bound: f64,
    /// Chi-square quantile; +inf when the gate is off.
    gate_threshold: f64,
    alpha: Vec<f64>,
    /// Row-major k x k, exactly symmetric and SPD at all times.
    p: Vec<f64>,
    consecutive_gated: u32,
    /// Samples left that bypass the gate after a regime change.
    grace_left: u32,
    /// The current run of gated samples, (phi, y) per slot.
    pending: Vec<f64>,
    stats: RlsStats,
    ws: Workspace,
}

impl std::fmt::Debug for Rls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rls")
            .field("k", &self.k)
            .field("n", &self.n)
            .field("config", &self.config)
            .field("trace_bound", &self.trace_bound)
            .field("gate_threshold", &self.gate_threshold)
            .field("alpha", &self.alpha)
            .field("p", &self.p)
            .field("consecutive_gated", &self.consecutive_gated)
            .field("grace_left", &self.grace_left)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Rls {
    /// An estimator at alpha = 0, P = p0 * I; all buffers are allocated here.
    pub fn new(k: usize, n: usize, config: RlsConfig) -> Result<Self, RlsError> {
        config.validate(k, n)?;
        let trace_bound = config.max_covariance_trace.unwrap_or(k as f64 * config.initial_covariance);
        let gate_threshold = match config.gate_probability {
            Some(p) => chi_square_quantile(p, n),
            None => f64::INFINITY,
        };
        let pending = vec![0.0; config.max_consecutive_rejections as usize * (n * k + n)];
        let mut rls = Self {
            k,
            n,
            config,
            trace_bound,
            gate_threshold,
            alpha: vec![0.0; k],
            p: vec![0.0; k * k],
            consecutive_gated: 0,
            grace_left: 0,
            pending,
            stats: RlsStats::default(),
            ws: Workspace::new(k, n),
        };
        rls.set_initial_state();
        Ok(rls)
    }

    /// k, the number of coefficients.
    pub fn num_coefficients(&self) -> usize {
        self.k
    }

    /// n, the length of each measurement `y`.
    pub fn measurement_dim(&self) -> usize {
        self.n
    }

    /// alpha, length k.
    pub fn coefficients(&self) -> &[f64] {
        &self.alpha
    }

    /// P, row-major k x k.
    pub fn covariance(&self) -> &[f64] {
        &self.p
    }

    /// The settings it was built with.
    pub fn config(&self) -> &RlsConfig {
        &self.config
    }

    /// Counters since construction.
    pub fn stats(&self) -> &RlsStats {
        &self.stats
    }

    /// Forgetting never inflates trace(P) above this.
    pub fn trace_bound(&self) -> f64 {
        self.trace_bound
    }

    /// The NIS above which the gate rejects; `None` when the gate is off.
    pub fn gate_threshold(&self) -> Option<f64> {
        self.gate_threshold.is_finite().then_some(self.gate_threshold)
    }

    /// trace(P).
    pub fn covariance_trace(&self) -> f64 {
        (0..self.k).map(|i| self.p[i * self.k + i]).sum()
    }

    /// One measurement y = Phi alpha + e: `phi` is n x k row-major (element
    /// (i, j) at i * k + j), `y` has length n. On any error alpha and P are
    /// unchanged. Never allocates.
    pub fn update(&mut self, phi: &[f64], y: &[f64]) -> Result<Update, RlsError> {
        if let Err(err) = self.check_measurement(phi, y) {
            self.stats.rejected_invalid += 1;
            return Err(err);
        }

        // Predict: P- = f P, with f capped so forgetting cannot wind P up.
        let skip_forgetting = dot(phi, phi) < self.config.min_excitation;
        let f = if skip_forgetting {
            1.0
        } else {
            let trace = self.covariance_trace();
            let inflate = 1.0 / self.config.forgetting;
            if trace > 0.0 {
                inflate.min(self.trace_bound / trace).max(1.0)
            } else {
                inflate
            }
        };
        let nis = self.innovation(phi, y, f)?;

        // Gate: reject outliers, but open after a run of rejections.
        let in_grace = self.grace_left > 0;
        self.grace_left = self.grace_left.saturating_sub(1);
        let over_gate = nis > self.gate_threshold && !in_grace;
        let limit = self.config.max_consecutive_rejections;
        if over_gate && self.consecutive_gated < limit {
            self.remember_gated(phi, y);
            self.consecutive_gated += 1;
            self.stats.gated += 1;
            self.stats.last_nis = nis;
            return Ok(Update::Gated { nis });
        }
        let regime_change = over_gate && self.consecutive_gated == limit;
        if regime_change && self.config.reset_covariance_on_regime_change {
            self.reidentify(phi, y)?;
        } else {
            self.commit(phi, y, f)?;
        }

        let stats = &mut self.stats;
        stats.last_nis = nis;
        stats.forgetting_skipped += u64::from(skip_forgetting);
        if over_gate {
            // Keep the gate open until a sample passes it again; the counter
            // moves past the limit so the reset happens once per run.
            stats.gate_overrides += 1;
            stats.regime_changes += u64::from(regime_change);
            if regime_change {
                self.grace_left = self.config.regime_change_grace;
            }
            self.consecutive_gated = self.consecutive_gated.saturating_add(1);
            Ok(Update::GateOverridden { nis })
        } else {
            self.consecutive_gated = 0;
            stats.mean_nis = if stats.accepted == 0 { nis } else { stats.mean_nis + NIS_EMA_WEIGHT * (nis - stats.mean_nis) };
            stats.accepted += 1;
            Ok(Update::Accepted { nis })
        }
    }

    /// Keeps a gated sample (slot = its place in the current run), so a
    /// regime change can learn from the whole run, not only its last sample.
    fn remember_gated(&mut self, phi: &[f64], y: &[f64]) {
        let nk = self.n * self.k;
        let stride = nk + self.n;
        let slot = self.consecutive_gated as usize * stride;
        if let Some(dst) = self.pending.get_mut(slot..slot + stride) {
            dst[..nk].copy_from_slice(phi);
            dst[nk..].copy_from_slice(y);
        }
    }

    /// Correction for a sample whose innovation was just computed with `f`;
    /// commits only a finite alpha and an SPD P.
    fn commit(&mut self, phi: &[f64], y: &[f64], f: f64) -> Result<(), RlsError> {
        let step = Step { phi, y, alpha: &self.alpha, p: &self.p, r: &self.config.measurement_noise, f };
        if let Err(what) = correction(self.k, self.n, &step, &mut self.ws) {
            self.stats.numeric_failures += 1;
            return Err(RlsError::NumericFailure(what));
        }
        std::mem::swap(&mut self.alpha, &mut self.ws.alpha_new);
        std::mem::swap(&mut self.p, &mut self.ws.p_new);
        Ok(())
    }

    /// Regime change: P back to P_0 (alpha kept), then the gated run and the
    /// current sample applied in order, without forgetting. All or nothing:
    /// on any failure alpha and P are restored.
    fn reidentify(&mut self, phi: &[f64], y: &[f64]) -> Result<(), RlsError> {
        let k = self.k;
        self.ws.alpha_backup.copy_from_slice(&self.alpha);
        self.ws.p_backup.copy_from_slice(&self.p);
        self.set_prior_covariance();
        let nk = self.n * k;
        let stride = nk + self.n;
        let run = self.consecutive_gated as usize;
        // Taken out (no allocation) so `apply` may borrow self mutably.
        let pending = std::mem::take(&mut self.pending);
        let mut result = Ok(());
        for sample in pending.chunks_exact(stride).take(run) {
            result = self.innovation(&sample[..nk], &sample[nk..], 1.0).and_then(|_| self.commit(&sample[..nk], &sample[nk..], 1.0));
            if result.is_err() {
                break;
            }
        }
        self.pending = pending;
        if result.is_ok() {
            result = self.innovation(phi, y, 1.0).and_then(|_| self.commit(phi, y, 1.0));
        }
        if result.is_err() {
            self.alpha.copy_from_slice(&self.ws.alpha_backup);
            self.p.copy_from_slice(&self.ws.p_backup);
        }
        result
    }

    /// NIS of a sample against the current state with forgetting factor `f`;
    /// fills the work space for `correction`.
    fn innovation(&mut self, phi: &[f64], y: &[f64], f: f64) -> Result<f64, RlsError> {
        let step = Step { phi, y, alpha: &self.alpha, p: &self.p, r: &self.config.measurement_noise, f };
        innovation(self.k, self.n, &step, &mut self.ws).map_err(|what| {
            self.stats.numeric_failures += 1;
            RlsError::NumericFailure(what)
        })
    }

    /// Starts from known coefficients and covariance (e.g. from the fleet
    /// registry). The covariance must be finite, symmetric within a relative
    /// 1e-9 (it is then symmetrised) and positive definite; on error nothing
    /// changes. A trace above the bound is kept: forgetting then waits until
    /// updates bring it under.
    pub fn seed(&mut self, alpha: &[f64], covariance: &[f64]) -> Result<(), RlsError> {
        let k = self.k;
        check_len("alpha", alpha, k)?;
        check_len("covariance", covariance, k * k)?;
        check_finite("alpha", alpha)?;
        check_finite("covariance", covariance)?;
        let scale = (0..k).map(|i| covariance[i * k + i].abs()).fold(0.0, f64::max);
        let tolerance = SEED_SYMMETRY_TOLERANCE * scale;
        for i in 0..k {
            for j in i + 1..k {
                let difference = (covariance[i * k + j] - covariance[j * k + i]).abs();
                if difference > tolerance {
                    return Err(RlsError::NotSymmetric { what: "covariance", row: i, col: j, difference });
                }
            }
        }
        let ws = &mut self.ws;
        ws.p_new.copy_from_slice(covariance);
        symmetrize(&mut ws.p_new, k);
        ws.chol.copy_from_slice(&ws.p_new);
        if !cholesky_in_place(&mut ws.chol, &mut ws.chol_inv_diag, k) {
            return Err(RlsError::NotPositiveDefinite("covariance"));
        }
        std::mem::swap(&mut self.p, &mut ws.p_new);
        self.alpha.copy_from_slice(alpha);
        self.consecutive_gated = 0;
        self.grace_left = 0;
        Ok(())
    }

    /// P back to P_0, alpha kept: what the estimate was learned on says
    /// little of what comes next (a new terrain), so the next samples move
    /// alpha as the first ones did and P says how little is known. Counters
    /// are kept and `covariance_resets` is incremented.
    pub fn reset_covariance(&mut self) {
        self.set_prior_covariance();
        self.stats.covariance_resets += 1;
    }

    /// P = P_0 = `initial_covariance` x I.
    fn set_prior_covariance(&mut self) {
        let k = self.k;
        self.p.fill(0.0);
        for i in 0..k {
            self.p[i * k + i] = self.config.initial_covariance;
        }
    }

    /// Back to alpha = 0, P = P_0 (zero knowledge); counters are kept and
    /// `resets` is incremented.
    pub fn reset(&mut self) {
        self.set_initial_state();
        self.stats.resets += 1;
    }

    fn set_initial_state(&mut self) {
        self.alpha.fill(0.0);
        self.set_prior_covariance();
        self.consecutive_gated = 0;
        self.grace_left = 0;
    }

    fn check_measurement(&self, phi: &[f64], y: &[f64]) -> Result<(), RlsError> {
        check_len("phi", phi, self.n * self.k)?;
        check_len("y", y, self.n)?;
        check_finite("phi", phi)?;
        check_finite("y", y)
    }
}

fn check_len(what: &'static str, v: &[f64], expected: usize) -> Result<(), RlsError> {
    if v.len() == expected {
        Ok(())
    } else {
        Err(RlsError::DimensionMismatch { what, expected, got: v.len() })
    }
}

fn check_finite(what: &'static str, v: &[f64]) -> Result<(), RlsError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(RlsError::NonFinite { what, index }),
    }
}
