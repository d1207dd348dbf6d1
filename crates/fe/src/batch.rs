//! Batched inference over many states at once: every layer is one GEMM
//! (`gemm` crate, run-time CPU dispatch) over the whole batch, followed by a
//! fused bias + activation pass. Buffers are sized once for a capacity.

use crate::activation::bias_act_in_place;
use crate::error::ModelError;
use crate::kernel::Isa;
use crate::lanes::TanhForm;
use crate::model::{Integrator, Layer, Mlp, Model};

/// Which kernel a batch runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BatchKernel {
    /// Predictions: [`BatchKernel::Lanes`], except on AVX-512 for fewer
    /// than 16 rows whose heads do not collapse into one
    /// ([`crate::lanes::collapses`]), which take [`BatchKernel::Tiles`].
    /// Phi and the average function: [`BatchKernel::Tiles`].
    Fastest,
    /// The whole prediction with rows in the lanes ([`crate::lanes`]), on
    /// every path; Phi and the average function take [`BatchKernel::Tiles`].
    Lanes,
    /// One layer at a time in row-major register tiles ([`crate::dense512`])
    /// on AVX-512; elsewhere [`BatchKernel::Gemm`].
    Tiles,
    /// The `gemm` crate, then a separate bias + activation pass (benchmarks compare).
    Gemm,
}

/// Scratch for up to `capacity` states of one architecture.
#[derive(Debug, Clone)]
pub struct BatchWorkspace {
    capacity: usize,
    kernel: BatchKernel,
    isa: Isa,
    tanh: TanhForm,
    z: Vec<f32>,
    h: [Vec<f32>; 2],
    k: [Vec<f32>; 4],
    stage: Vec<f32>,
    inc: Vec<f32>,
}

impl BatchWorkspace {
    /// Scratch for up to `capacity` rows of `model`'s architecture: the
    /// [`BatchKernel::Fastest`] kernel on the CPU's best path.
    pub fn new(model: &Model, capacity: usize) -> Self {
        Self::with_kernel(model, capacity, BatchKernel::Fastest)
    }

    /// As [`BatchWorkspace::new`], with the kernel chosen.
    pub fn with_kernel(model: &Model, capacity: usize, kernel: BatchKernel) -> Self {
        let a = &model.arch;
        let n = a.state_dim;
        BatchWorkspace {
            capacity,
            kernel,
            isa: Isa::detect(),
            tanh: TanhForm::Training,
            z: vec![0.0; capacity * a.input_dim()],
            h: [vec![0.0; capacity * a.max_width()], vec![0.0; capacity * a.max_width()]],
            k: std::array::from_fn(|_| vec![0.0; capacity * n]),
            stage: vec![0.0; capacity * n],
            inc: vec![0.0; capacity * n],
        }
    }

    /// The most rows one call may pass.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The tanh of predictions that take the lanes kernel (the default is
    /// the training's; see [`TanhForm::Fast`] before choosing the other).
    pub fn with_tanh(mut self, tanh: TanhForm) -> Self {
        self.tanh = tanh;
        self
    }

    /// Sets the tanh in place, as [`BatchWorkspace::with_tanh`].
    pub fn set_tanh(&mut self, tanh: TanhForm) {
        self.tanh = tanh;
    }

    /// The tanh of predictions that take the lanes kernel.
    pub fn tanh(&self) -> TanhForm {
        self.tanh
    }

    /// Runs the kernels on `isa` (the CPU's best by default); a path the
    /// CPU lacks gives way to the best below it ([`Isa::or_supported`]).
    /// Tests and benchmarks go through every path a machine runs this way.
    pub fn with_isa(mut self, isa: Isa) -> Self {
        self.set_isa(isa);
        self
    }

    /// Sets the path in place, as [`BatchWorkspace::with_isa`].
    pub fn set_isa(&mut self, isa: Isa) {
        self.isa = isa.or_supported();
    }

    /// The path predictions run on.
    pub fn isa(&self) -> Isa {
        self.isa
    }
}

/// `out[r, :] = W x[r, :] + b` for `rows` rows, then the activation: the
/// AVX-512 kernel with bias and activation fused when the CPU has it, else
/// a `gemm` call and a separate epilogue pass.
fn dense_batch(kernel: BatchKernel, isa: Isa, layer: &Layer, rows: usize, x: &[f32], out: &mut [f32], act: Option<crate::Activation>) {
    let (i, o) = (layer.inputs, layer.outputs);
    assert!(x.len() >= rows * i && out.len() >= rows * o && layer.weight.len() == i * o);
    if kernel != BatchKernel::Gemm
        && isa == Isa::Avx512
        && crate::dense512::dense(rows, i, o, x, &layer.weight, &layer.bias, act, out).is_some()
    {
        return;
    }
    // SAFETY: the assert above bounds every index gemm touches: dst is
    // rows x o (row stride o), lhs rows x i (row stride i), rhs the weight,
    // i x o row-major (row stride o).
    unsafe {
        gemm::gemm(
            rows,
            o,
            i,
            out.as_mut_ptr(),
            1,
            o as isize,
            false,
            x.as_ptr(),
            1,
            i as isize,
            layer.weight.as_ptr(),
            1,
            o as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
    match act {
        Some(a) => bias_act_in_place(&mut out[..rows * o], &layer.bias, a),
        None => {
            for row in out[..rows * o].chunks_exact_mut(o) {
                row.iter_mut().zip(&layer.bias).for_each(|(v, b)| *v += b);
            }
        }
    }
}

fn derivative_batch(
    kernel: BatchKernel,
    isa: Isa,
    model: &Model,
    mlp: &Mlp,
    rows: usize,
    x: &[f32],
    u: &[f32],
    z: &mut [f32],
    h: &mut [Vec<f32>; 2],
    out: &mut [f32],
) {
    let (n, m) = (model.arch.state_dim, model.arch.control_dim);
    let d = n + m;
    let norm = &model.norm;
    for r in 0..rows {
        let zr = &mut z[r * d..(r + 1) * d];
        for c in 0..n {
            zr[c] = (x[r * n + c] - norm.input_mean[c]) / norm.input_std[c];
        }
        for c in 0..m {
            zr[n + c] = (u[r * m + c] - norm.input_mean[n + c]) / norm.input_std[n + c];
        }
    }
    let act = model.arch.activation;
    // The trunk's layers, if shared, then the MLP's own: hidden + 1 in all.
    let last = model.arch.hidden.len();
    let [h0, h1] = h;
    for (l, layer) in model.network(mlp).enumerate() {
        let a = (l != last).then_some(act);
        match l {
            0 => dense_batch(kernel, isa, layer, rows, z, h0, a),
            _ if l % 2 == 1 => dense_batch(kernel, isa, layer, rows, h0, h1, a),
            _ => dense_batch(kernel, isa, layer, rows, h1, h0, a),
        }
    }
    let res = if last.is_multiple_of(2) { &h0[..] } else { &h1[..] };
    for r in 0..rows {
        for c in 0..n {
            out[r * n + c] = res[r * n + c] * norm.output_scale[c];
        }
    }
}

fn increment_batch(model: &Model, mlp: &Mlp, rows: usize, x: &[f32], u: &[f32], dt: &[f32], ws: &mut BatchWorkspace) {
    let n = model.arch.state_dim;
    let BatchWorkspace { z, h, k, stage, inc, kernel, isa, .. } = ws;
    let (kernel, isa) = (*kernel, *isa);
    let [k1, k2, k3, k4] = k;
    let step = |stage: &mut [f32], kk: &[f32], frac: f32| {
        for r in 0..rows {
            for c in 0..n {
                stage[r * n + c] = x[r * n + c] + frac * dt[r] * kk[r * n + c];
            }
        }
    };
    derivative_batch(kernel, isa, model, mlp, rows, x, u, z, h, k1);
    if model.arch.integrator == Integrator::Euler {
        for r in 0..rows {
            for c in 0..n {
                inc[r * n + c] = dt[r] * k1[r * n + c];
            }
        }
        return;
    }
    step(stage, k1, 0.5);
    derivative_batch(kernel, isa, model, mlp, rows, stage, u, z, h, k2);
    step(stage, k2, 0.5);
    derivative_batch(kernel, isa, model, mlp, rows, stage, u, z, h, k3);
    step(stage, k3, 1.0);
    derivative_batch(kernel, isa, model, mlp, rows, stage, u, z, h, k4);
    for r in 0..rows {
        for c in 0..n {
            let i = r * n + c;
            inc[i] = dt[r] / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

impl Model {
    fn check_batch(&self, rows: usize, x: &[f32], u: &[f32], dt: &[f32], ws: &BatchWorkspace) -> Result<(), ModelError> {
        let (n, m) = (self.arch.state_dim, self.arch.control_dim);
        if rows > ws.capacity {
            return Err(ModelError::Shape { what: "batch rows (workspace capacity)", expected: ws.capacity, got: rows });
        }
        if ws.stage.len() != ws.capacity * n || ws.z.len() != ws.capacity * (n + m) {
            return Err(ModelError::Shape {
                what: "workspace (made for another architecture)",
                expected: ws.capacity * n,
                got: ws.stage.len(),
            });
        }
        for (what, got, expected) in [("states", x.len(), rows * n), ("controls", u.len(), rows * m), ("dt", dt.len(), rows)] {
            if got != expected {
                return Err(ModelError::Shape { what, expected, got });
            }
        }
        if x.iter().chain(u).any(|v| !v.is_finite()) {
            return Err(ModelError::NonFinite("states or controls"));
        }
        if dt.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
            return Err(ModelError::NonFinite("dt (must be finite and positive)"));
        }
        Ok(())
    }

    /// Predicted increments for `dt.len()` rows: `x` is rows x n, `u` rows x m,
    /// `out` rows x n. `alpha` is one coefficient vector (k values) for
    /// every row, or several draws of one (d x k, row-major): row r then
    /// uses draw `r % d` (MPPI over the coefficients' uncertainty rolls
    /// each control sequence out under d draws, rows sample-major).
    pub fn predict_batch(
        &self,
        alpha: &[f32],
        x: &[f32],
        u: &[f32],
        dt: &[f32],
        ws: &mut BatchWorkspace,
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        let rows = dt.len();
        self.check_batch(rows, x, u, dt, ws)?;
        let k = self.arch.num_basis;
        let Some(draws) = crate::lanes::draw_count(k, alpha.len()).filter(|_| alpha.iter().all(|a| a.is_finite())) else {
            return Err(ModelError::Shape { what: "alpha (finite, one or more draws of one per basis)", expected: k, got: alpha.len() });
        };
        let n = self.arch.state_dim;
        if out.len() != rows * n {
            return Err(ModelError::Shape { what: "output", expected: rows * n, got: out.len() });
        }
        let lanes = match ws.kernel {
            // Below one AVX-512 vector of rows the row-major tiles win
            // there; elsewhere nothing beats the lanes (and gemm allocates).
            BatchKernel::Fastest => ws.isa != Isa::Avx512 || rows >= crate::lanes::LANES || crate::lanes::collapses(self),
            BatchKernel::Lanes => true,
            BatchKernel::Tiles | BatchKernel::Gemm => false,
        };
        if lanes && crate::lanes::predict_on(ws.isa, self, alpha, x, u, dt, ws.tanh, out).is_some() {
            return Ok(());
        }
        out.fill(0.0);
        if let Some(avg) = &self.average {
            increment_batch(self, avg, rows, x, u, dt, ws);
            out.copy_from_slice(&ws.inc[..rows * n]);
        }
        for (j, mlp) in self.bases.iter().enumerate() {
            increment_batch(self, mlp, rows, x, u, dt, ws);
            for (r, (o, v)) in out.chunks_exact_mut(n).zip(ws.inc.chunks_exact(n)).enumerate() {
                let a = alpha[(r % draws) * k + j];
                o.iter_mut().zip(v).for_each(|(o, v)| *o += a * v);
            }
        }
        Ok(())
    }

    /// Phi for `dt.len()` rows: `out` is rows x n x k (one row-major n x k
    /// block per row, as [`Model::phi`] writes it).
    pub fn phi_batch(&self, x: &[f32], u: &[f32], dt: &[f32], ws: &mut BatchWorkspace, out: &mut [f32]) -> Result<(), ModelError> {
        let rows = dt.len();
        self.check_batch(rows, x, u, dt, ws)?;
        let (n, k) = (self.arch.state_dim, self.arch.num_basis);
        if out.len() != rows * n * k {
            return Err(ModelError::Shape { what: "phi output", expected: rows * n * k, got: out.len() });
        }
        for (j, mlp) in self.bases.iter().enumerate() {
            increment_batch(self, mlp, rows, x, u, dt, ws);
            for r in 0..rows {
                for c in 0..n {
                    out[(r * n + c) * k + j] = ws.inc[r * n + c];
                }
            }
        }
        Ok(())
    }

    /// Average-function increments for `dt.len()` rows (zeros without one).
    pub fn average_batch(&self, x: &[f32], u: &[f32], dt: &[f32], ws: &mut BatchWorkspace, out: &mut [f32]) -> Result<(), ModelError> {
        let rows = dt.len();
        self.check_batch(rows, x, u, dt, ws)?;
        let n = self.arch.state_dim;
        if out.len() != rows * n {
            return Err(ModelError::Shape { what: "output", expected: rows * n, got: out.len() });
        }
        match &self.average {
            Some(avg) => {
                increment_batch(self, avg, rows, x, u, dt, ws);
                out.copy_from_slice(&ws.inc[..rows * n]);
            }
            None => out.fill(0.0),
        }
        Ok(())
    }
}
