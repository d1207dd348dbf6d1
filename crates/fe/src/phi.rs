//! Fast inference for one sample, no autodiff: Phi (the n x k matrix of
//! per-basis RK4 increments), the average function's increment and the
//! alpha-weighted prediction. All buffers live in a [`PhiWorkspace`], so a
//! call allocates nothing.

use crate::error::ModelError;
use crate::kernel::{dense, Fused, Isa, Madd, Plain};
use crate::model::{Integrator, Mlp, Model};

/// Scratch space for single-sample evaluation of one architecture.
#[derive(Debug, Clone)]
pub struct PhiWorkspace {
    isa: Isa,
    z: Vec<f32>,
    h: [Vec<f32>; 2],
    k: [Vec<f32>; 4],
    stage: Vec<f32>,
    inc: Vec<f32>,
}

impl PhiWorkspace {
    /// Scratch for `model`'s architecture, on the CPU's best path.
    pub fn new(model: &Model) -> Self {
        Self::with_isa(model, Isa::detect())
    }

    /// Forces a kernel (tests compare them); one the CPU lacks gives way
    /// to the best below it ([`Isa::or_supported`]).
    pub fn with_isa(model: &Model, isa: Isa) -> Self {
        let a = &model.arch;
        let n = a.state_dim;
        PhiWorkspace {
            isa: isa.or_supported(),
            z: vec![0.0; a.input_dim()],
            h: [vec![0.0; a.max_width()], vec![0.0; a.max_width()]],
            k: std::array::from_fn(|_| vec![0.0; n]),
            stage: vec![0.0; n],
            inc: vec![0.0; n],
        }
    }

    /// The path the kernels run on.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    fn fits(&self, model: &Model) -> bool {
        let a = &model.arch;
        self.z.len() == a.input_dim() && self.h[0].len() >= a.max_width() && self.stage.len() == a.state_dim
    }
}

/// Normalised MLP at (x, u), scaled to dx/dt, written into `out`.
#[inline(always)]
fn derivative<M: Madd>(model: &Model, mlp: &Mlp, x: &[f32], u: &[f32], ws_z: &mut [f32], h: &mut [Vec<f32>; 2], out: &mut [f32]) {
    let norm = &model.norm;
    let n = x.len();
    for i in 0..n {
        ws_z[i] = (x[i] - norm.input_mean[i]) / norm.input_std[i];
    }
    for i in 0..u.len() {
        ws_z[n + i] = (u[i] - norm.input_mean[n + i]) / norm.input_std[n + i];
    }
    let act = model.arch.activation;
    // The trunk's layers, if shared, then the MLP's own: hidden + 1 in all.
    let last = model.arch.hidden.len();
    let [h0, h1] = h;
    for (l, layer) in model.network(mlp).enumerate() {
        let (src, dst): (&[f32], &mut [f32]) = match l {
            0 => (&ws_z[..], &mut h0[..]),
            _ if l % 2 == 1 => (&h0[..], &mut h1[..]),
            _ => (&h1[..], &mut h0[..]),
        };
        dense::<M>(layer, src, dst, (l != last).then_some(act));
    }
    let res = if last.is_multiple_of(2) { &h0[..] } else { &h1[..] };
    for i in 0..n {
        out[i] = res[i] * norm.output_scale[i];
    }
}

/// Increment of one MLP with the control held, into `ws.inc`, by the
/// architecture's integrator.
#[inline(always)]
fn increment<M: Madd>(model: &Model, mlp: &Mlp, x: &[f32], u: &[f32], dt: f32, ws: &mut PhiWorkspace) {
    let PhiWorkspace { z, h, k, stage, inc, .. } = ws;
    let [k1, k2, k3, k4] = k;
    derivative::<M>(model, mlp, x, u, z, h, k1);
    if model.arch.integrator == Integrator::Euler {
        for i in 0..x.len() {
            inc[i] = dt * k1[i];
        }
        return;
    }
    for i in 0..x.len() {
        stage[i] = x[i] + 0.5 * dt * k1[i];
    }
    derivative::<M>(model, mlp, stage, u, z, h, k2);
    for i in 0..x.len() {
        stage[i] = x[i] + 0.5 * dt * k2[i];
    }
    derivative::<M>(model, mlp, stage, u, z, h, k3);
    for i in 0..x.len() {
        stage[i] = x[i] + dt * k3[i];
    }
    derivative::<M>(model, mlp, stage, u, z, h, k4);
    for i in 0..x.len() {
        inc[i] = dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

#[inline(always)]
fn phi_generic<M: Madd>(model: &Model, x: &[f32], u: &[f32], dt: f32, ws: &mut PhiWorkspace, phi: &mut [f32]) {
    let k = model.arch.num_basis;
    for (j, mlp) in model.bases.iter().enumerate() {
        increment::<M>(model, mlp, x, u, dt, ws);
        for (i, v) in ws.inc.iter().enumerate() {
            phi[i * k + j] = *v;
        }
    }
}

#[inline(always)]
fn average_generic<M: Madd>(model: &Model, x: &[f32], u: &[f32], dt: f32, ws: &mut PhiWorkspace, out: &mut [f32]) {
    match &model.average {
        Some(mlp) => {
            increment::<M>(model, mlp, x, u, dt, ws);
            out.copy_from_slice(&ws.inc);
        }
        None => out.fill(0.0),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn phi_avx2(model: &Model, x: &[f32], u: &[f32], dt: f32, ws: &mut PhiWorkspace, phi: &mut [f32]) {
    phi_generic::<Fused>(model, x, u, dt, ws, phi)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn average_avx2(model: &Model, x: &[f32], u: &[f32], dt: f32, ws: &mut PhiWorkspace, out: &mut [f32]) {
    average_generic::<Fused>(model, x, u, dt, ws, out)
}

impl Model {
    fn check_sample(&self, x: &[f32], u: &[f32], dt: f32, ws: &PhiWorkspace) -> Result<(), ModelError> {
        let a = &self.arch;
        if x.len() != a.state_dim {
            return Err(ModelError::Shape { what: "state", expected: a.state_dim, got: x.len() });
        }
        if u.len() != a.control_dim {
            return Err(ModelError::Shape { what: "control", expected: a.control_dim, got: u.len() });
        }
        if x.iter().chain(u).any(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite("state or control"));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ModelError::NonFinite("dt (must be finite and positive)"));
        }
        if !ws.fits(self) {
            return Err(ModelError::Shape { what: "workspace (made for another architecture)", expected: a.input_dim(), got: ws.z.len() });
        }
        Ok(())
    }

    /// Phi(x, u, dt): row-major n x k, `phi[i * k + j]` = increment of state
    /// i by basis j alone.
    pub fn phi(&self, x: &[f32], u: &[f32], dt: f32, ws: &mut PhiWorkspace, phi: &mut [f32]) -> Result<(), ModelError> {
        self.check_sample(x, u, dt, ws)?;
        let len = self.arch.state_dim * self.arch.num_basis;
        if phi.len() != len {
            return Err(ModelError::Shape { what: "phi output", expected: len, got: phi.len() });
        }
        match ws.isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the workspace's ISA was checked to be supported when it was made.
            Isa::Avx512 | Isa::Avx2Fma => unsafe { phi_avx2(self, x, u, dt, ws, phi) },
            _ => phi_generic::<Plain>(self, x, u, dt, ws, phi),
        }
        Ok(())
    }

    /// Increment of the average function (zeros when there is none).
    pub fn average_increment(&self, x: &[f32], u: &[f32], dt: f32, ws: &mut PhiWorkspace, out: &mut [f32]) -> Result<(), ModelError> {
        self.check_sample(x, u, dt, ws)?;
        if out.len() != self.arch.state_dim {
            return Err(ModelError::Shape { what: "increment output", expected: self.arch.state_dim, got: out.len() });
        }
        match ws.isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as in `phi`.
            Isa::Avx512 | Isa::Avx2Fma => unsafe { average_avx2(self, x, u, dt, ws, out) },
            _ => average_generic::<Plain>(self, x, u, dt, ws, out),
        }
        Ok(())
    }

    /// Predicted increment x_{t+1} - x_t = average + Phi alpha; `phi` is
    /// scratch of length n k (returned filled, for callers that also update).
    pub fn predict_increment(
        &self,
        alpha: &[f32],
        x: &[f32],
        u: &[f32],
        dt: f32,
        ws: &mut PhiWorkspace,
        phi: &mut [f32],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        let k = self.arch.num_basis;
        if alpha.len() != k {
            return Err(ModelError::Shape { what: "alpha", expected: k, got: alpha.len() });
        }
        if alpha.iter().any(|a| !a.is_finite()) {
            return Err(ModelError::NonFinite("alpha"));
        }
        self.average_increment(x, u, dt, ws, out)?;
        self.phi(x, u, dt, ws, phi)?;
        for (i, o) in out.iter_mut().enumerate() {
            *o += phi[i * k..(i + 1) * k].iter().zip(alpha).map(|(p, a)| p * a).sum::<f32>();
        }
        Ok(())
    }
}
