//! The numeric core of one update, on preallocated buffers.
//!
//! Both phases are written once for run-time sizes and instantiated by
//! `dispatch!` with compile-time constants for the common sizes (k = 3, 8
//! and 16 with n = 6: the paper's robot and simulation bases), so that the
//! short loops unroll and vectorise instead of paying per-loop set-up costs
//! (about 1.2x faster here); any other size runs the same code generically.

use crate::linalg::{cholesky_in_place, cholesky_solve_rows, dot, forward_solve, lincomb};

/// Preallocated work space; every buffer is written before it is read.
#[derive(Debug, Clone)]
pub(crate) struct Workspace {
    /// n x k: A^T = (P- Phi^T)^T.
    at: Vec<f64>,
    /// n x n: S, then its lower Cholesky factor; n: 1 / diag of that factor.
    s: Vec<f64>,
    s_inv_diag: Vec<f64>,
    /// n: innovation e; n: L^-1 e.
    e: Vec<f64>,
    w: Vec<f64>,
    /// n x k: gain K^T.
    kt: Vec<f64>,
    /// k x k: C^T = ((I - K Phi) P-)^T.
    ct: Vec<f64>,
    /// n x k: G = (C Phi^T - K R)^T.
    g: Vec<f64>,
    /// k x k: candidate P (built as D^T), and its Cholesky factor; k: 1 /
    /// diag of that factor (unused, but the factorisation writes it).
    pub(crate) p_new: Vec<f64>,
    pub(crate) chol: Vec<f64>,
    pub(crate) chol_inv_diag: Vec<f64>,
    /// k: candidate alpha.
    pub(crate) alpha_new: Vec<f64>,
    /// alpha and P before a regime change, restored if it fails.
    pub(crate) alpha_backup: Vec<f64>,
    pub(crate) p_backup: Vec<f64>,
}

impl Workspace {
    pub(crate) fn new(k: usize, n: usize) -> Self {
        Self {
            at: vec![0.0; n * k],
            alpha_backup: vec![0.0; k],
            p_backup: vec![0.0; k * k],
            s: vec![0.0; n * n],
            s_inv_diag: vec![0.0; n],
            e: vec![0.0; n],
            w: vec![0.0; n],
            kt: vec![0.0; n * k],
            ct: vec![0.0; k * k],
            g: vec![0.0; n * k],
            p_new: vec![0.0; k * k],
            chol: vec![0.0; k * k],
            chol_inv_diag: vec![0.0; k],
            alpha_new: vec![0.0; k],
        }
    }
}

/// One sample and the current state; `f` is the forgetting inflation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Step<'a> {
    pub phi: &'a [f64],
    pub y: &'a [f64],
    pub alpha: &'a [f64],
    pub p: &'a [f64],
    pub r: &'a [f64],
    pub f: f64,
}

/// Calls `$body(k, n, ...)` with literal sizes where they match a common
/// case, else with the run-time ones.
macro_rules! dispatch {
    ($k:expr, $n:expr, $body:ident($($arg:expr),*)) => {
        match ($k, $n) {
            (3, 6) => $body(3, 6, $($arg),*),
            (8, 6) => $body(8, 6, $($arg),*),
            (16, 6) => $body(16, 6, $($arg),*),
            (k, n) => $body(k, n, $($arg),*),
        }
    };
}

/// Phase 1: A^T, S = Phi P- Phi^T + R and its Cholesky factor, e = y - Phi
/// alpha and NIS = e^T S^-1 e. `Err` names what broke down.
pub(crate) fn innovation(k: usize, n: usize, step: &Step<'_>, ws: &mut Workspace) -> Result<f64, &'static str> {
    dispatch!(k, n, innovation_impl(step, ws))
}

/// Phase 2 (after phase 1 on the same step): K, candidate alpha and the
/// Joseph-form P (symmetrised) into `ws`, checked finite and SPD.
pub(crate) fn correction(k: usize, n: usize, step: &Step<'_>, ws: &mut Workspace) -> Result<(), &'static str> {
    dispatch!(k, n, correction_impl(step, ws))
}

#[inline(always)]
fn innovation_impl(k: usize, n: usize, step: &Step<'_>, ws: &mut Workspace) -> Result<f64, &'static str> {
    let Step { phi, y, alpha, p, r, f, .. } = *step;
    // A^T row l = f P phi_l (P symmetric: its rows are its columns).
    for (at_l, phi_l) in ws.at.chunks_exact_mut(k).zip(phi.chunks_exact(k)) {
        lincomb::<false>(at_l, None, phi_l, 1, p, k);
        at_l.iter_mut().for_each(|a| *a *= f);
    }
    // Lower triangle of S, then its Cholesky factor in place.
    for (l, (phi_l, r_l)) in phi.chunks_exact(k).zip(r).enumerate() {
        for m in 0..=l {
            ws.s[l * n + m] = dot(phi_l, &ws.at[m * k..(m + 1) * k]);
        }
        ws.s[l * n + l] += r_l;
    }
    if !cholesky_in_place(&mut ws.s, &mut ws.s_inv_diag, n) {
        return Err("innovation covariance S is not positive definite");
    }
    for ((e, y_l), phi_l) in ws.e.iter_mut().zip(y).zip(phi.chunks_exact(k)) {
        *e = y_l - dot(phi_l, alpha);
    }
    ws.w.copy_from_slice(&ws.e);
    forward_solve(&ws.s, &ws.s_inv_diag, &mut ws.w, n);
    let nis = dot(&ws.w, &ws.w);
    if nis.is_finite() {
        Ok(nis)
    } else {
        Err("innovation is not finite")
    }
}

#[inline(always)]
fn correction_impl(k: usize, n: usize, step: &Step<'_>, ws: &mut Workspace) -> Result<(), &'static str> {
    let Step { phi, alpha, p, r, f, .. } = *step;
    // Gain K^T = S^-1 A^T; alpha+ = alpha + K e.
    ws.kt.copy_from_slice(&ws.at);
    cholesky_solve_rows(&ws.s, &ws.s_inv_diag, &mut ws.kt, n, k);
    lincomb::<false>(&mut ws.alpha_new, Some((alpha, 1.0)), &ws.e, 1, &ws.kt, n);

    // Joseph form (I - K Phi) P- (I - K Phi)^T + K R K^T, factored as
    // C = (I - K Phi) P- = P- - K A^T, then C - (C Phi^T - K R) K^T: exact
    // for any gain (no optimality assumed), 4 k^2 n multiply-adds. C and D
    // are built transposed so that every pass combines contiguous rows.
    // C^T row j = f P_j - sum_l A[j][l] K^T_l.
    for (j, (ct_j, p_j)) in ws.ct.chunks_exact_mut(k).zip(p.chunks_exact(k)).enumerate() {
        lincomb::<true>(ct_j, Some((p_j, f)), &ws.at[j..], k, &ws.kt, n);
    }
    // G row l = -r_l K^T_l + sum_j phi_lj C^T_j.
    for ((g_l, kt_l), (phi_l, r_l)) in ws.g.chunks_exact_mut(k).zip(ws.kt.chunks_exact(k)).zip(phi.chunks_exact(k).zip(r)) {
        lincomb::<false>(g_l, Some((kt_l, -r_l)), phi_l, 1, &ws.ct, k);
    }
    // D^T row j = C^T_j - sum_l K[j][l] G_l.
    for (j, (d_j, ct_j)) in ws.p_new.chunks_exact_mut(k).zip(ws.ct.chunks_exact(k)).enumerate() {
        lincomb::<true>(d_j, Some((ct_j, 1.0)), &ws.kt[j..], k, &ws.g, n);
    }
    symmetrize(&mut ws.p_new, k);

    if !ws.alpha_new.iter().all(|v| v.is_finite()) {
        return Err("updated coefficients are not finite");
    }
    ws.chol.copy_from_slice(&ws.p_new);
    if !cholesky_in_place(&mut ws.chol, &mut ws.chol_inv_diag, k) {
        return Err("updated covariance is not positive definite");
    }
    Ok(())
}

/// P <- (P + P^T) / 2; the result is exactly symmetric.
#[inline(always)]
pub(crate) fn symmetrize(p: &mut [f64], k: usize) {
    for i in 0..k {
        for j in i + 1..k {
            let v = 0.5 * (p[i * k + j] + p[j * k + i]);
            p[i * k + j] = v;
            p[j * k + i] = v;
        }
    }
}
