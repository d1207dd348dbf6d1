//! The whole prediction `RK4_0 + sum_j alpha_j RK4_j` with the rows in
//! the vector lanes, in AVX-512: a tile of up to 64 rows (four 16-lane
//! vectors) goes through the normalisation, every MLP of every basis, the four RK4
//! stages and the alpha-weighted sum without leaving per-thread scratch
//! (17 KiB for a k = 3, 2 x 16 model, 74 KiB for k = 8, 2 x 128), so none
//! of the per-row loops of [`crate::batch`] remain.
//!
//! Each value of a layer is one vector per 16 rows: a dense layer is
//! `out[j] = act(b[j] + sum_i in[i] w[i, j])` with the weight broadcast
//! from memory (input-major, as [`crate::Layer`] keeps it, so a block of
//! outputs reads consecutive weights) and 24 independent accumulators:
//! `24 / R` outputs x `R` row vectors. A 6-output layer fills every lane, which
//! the row-major tiles of [`crate::dense512`] cannot (6 of 16 lanes).
//! Below 16 rows the lanes would be mostly empty; the caller takes
//! another kernel there.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use crate::model::{Mlp, Model};

/// Rows per vector.
pub const LANES: usize = 16;

/// Row vectors per tile at most. Four against two, three interleaved runs
/// each: the paper's basis over 3000 rows 134-136 against 131 GFLOP/s on
/// one thread, MPPI 256 x 25 65.2 against 67.8 ms, the robot's 100 x 25
/// 0.89-0.92 against 0.90-0.94 ms (a 64-row and a 48-row tile).
const MAX_R: usize = 4;

/// One vector's worth of one value for 16 rows, aligned for whole-line loads.
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug, Default)]
struct V([f32; LANES]);

/// Whether the CPU runs this kernel.
pub fn available() -> bool {
    crate::dense512::available()
}

/// Increments `out = RK4_0 + sum_j alpha_j RK4_j` for `dt.len()` rows, as
/// [`Model::predict_batch`] defines them. Bases whose alpha is exactly 0
/// are skipped. `None` when the CPU has no AVX-512 or a slice does not
/// match the model (the caller checks shapes first; this is the guard).
pub fn predict(model: &Model, alpha: &[f32], x: &[f32], u: &[f32], dt: &[f32], out: &mut [f32]) -> Option<()> {
    let (n, m, rows) = (model.arch.state_dim, model.arch.control_dim, dt.len());
    let shape = Shape::of(model);
    if !available()
        || alpha.len() != model.bases.len()
        || x.len() != rows * n
        || u.len() != rows * m
        || out.len() != rows * n
        || !shape.holds(model)
    {
        return None;
    }
    #[cfg(target_arch = "x86_64")]
    SCRATCH.with_borrow_mut(|scratch| {
        scratch.resize(shape.len(), V::default());
        let mut r0 = 0;
        while r0 < rows {
            let take = (rows - r0).min(MAX_R * LANES);
            // SAFETY: avx512f was detected; the scratch holds `shape`'s
            // buffers for MAX_R row vectors; every row read or written is
            // below `rows`, whose slices were checked above.
            unsafe {
                match take.div_ceil(LANES) {
                    1 => tile::<1>(model, &shape, alpha, x, u, dt, r0, take, scratch, out),
                    2 => tile::<2>(model, &shape, alpha, x, u, dt, r0, take, scratch, out),
                    3 => tile::<3>(model, &shape, alpha, x, u, dt, r0, take, scratch, out),
                    _ => tile::<4>(model, &shape, alpha, x, u, dt, r0, take, scratch, out),
                }
            }
            r0 += take;
        }
    });
    Some(())
}

#[cfg(target_arch = "x86_64")]
std::thread_local! {
    /// The tile's buffers, grown once per thread.
    static SCRATCH: std::cell::RefCell<Vec<V>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The sizes of one tile's buffers: state, control, dt, stage
/// derivative, RK4 sum, result, MLP input and two hidden buffers, each
/// value [`MAX_R`] row vectors at most.
#[derive(Debug)]
struct Shape {
    n: usize,
    m: usize,
    width: usize,
}

impl Shape {
    fn of(model: &Model) -> Self {
        let a = &model.arch;
        Shape { n: a.state_dim, m: a.control_dim, width: a.hidden.iter().copied().max().unwrap_or(0).max(1) }
    }

    /// Whether every layer of every MLP reads and writes within the
    /// tile's buffers (the fields are public, so a model may be malformed):
    /// the first reads the `n + m` inputs, the last writes the `n` states,
    /// hidden ones stay within `width`, and each weight is `i x o`.
    fn holds(&self, model: &Model) -> bool {
        let norm = &model.norm;
        let d = self.n + self.m;
        norm.input_mean.len() >= d
            && norm.input_std.len() >= d
            && norm.output_scale.len() >= self.n
            && model.mlps().all(|mlp| {
                let last = mlp.layers.len().wrapping_sub(1);
                !mlp.layers.is_empty()
                    && mlp.layers.iter().enumerate().all(|(l, layer)| {
                        let inputs_fit = if l == 0 { layer.inputs == d } else { layer.inputs <= self.width };
                        let outputs_fit = if l == last { layer.outputs == self.n } else { layer.outputs <= self.width };
                        inputs_fit && outputs_fit && layer.weight.len() == layer.inputs * layer.outputs && layer.bias.len() == layer.outputs
                    })
            })
    }

    /// Values in the scratch, MAX_R row vectors each.
    fn len(&self) -> usize {
        MAX_R * (5 * self.n + 2 * self.m + 1 + 2 * self.width)
    }
}

/// One activation on 16 lanes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn activate(y: __m512, act: Option<crate::Activation>) -> __m512 {
    match act {
        Some(crate::Activation::Tanh) => crate::dense512::tanh16(y),
        Some(crate::Activation::Relu) => _mm512_max_ps(y, _mm512_setzero_ps()),
        None => y,
    }
}

/// Outputs `j0..j0 + Q` of one dense layer for `R` row vectors: `input`
/// holds `i` values (`R` vectors each, value-major), `output` gets `o`.
///
/// # Safety
/// avx512f; `input` holds `i * R` vectors, `output` `o * R`; `w` is the
/// layer's `i x o` input-major weight, `bias` its `o` values; `j0 + Q <= o`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn block<const R: usize, const Q: usize>(
    input: *const V,
    i: usize,
    w: *const f32,
    bias: *const f32,
    o: usize,
    j0: usize,
    act: Option<crate::Activation>,
    output: *mut V,
) {
    let mut acc = [[_mm512_setzero_ps(); R]; Q];
    for q in 0..Q {
        // SAFETY (all pointer arithmetic below): within the bounds the caller guarantees.
        let b = _mm512_set1_ps(unsafe { *bias.add(j0 + q) });
        acc[q] = [b; R];
    }
    for k in 0..i {
        let a: [__m512; R] = std::array::from_fn(|r| unsafe { _mm512_load_ps(input.add(k * R + r).cast()) });
        let wk = unsafe { w.add(k * o + j0) };
        for q in 0..Q {
            let wq = _mm512_set1_ps(unsafe { *wk.add(q) });
            for r in 0..R {
                acc[q][r] = _mm512_fmadd_ps(a[r], wq, acc[q][r]);
            }
        }
    }
    for q in 0..Q {
        for r in 0..R {
            unsafe { _mm512_store_ps(output.add((j0 + q) * R + r).cast(), activate(acc[q][r], act)) };
        }
    }
}

/// One dense layer: blocks of `24 / R` outputs (24 accumulators, `R`
/// input vectors and a broadcast: 26-29 of the 32 registers), the rest in
/// blocks of 8, 4, 2 and 1.
///
/// # Safety
/// As [`block`] for every output of the layer.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dense<const R: usize>(layer: &crate::Layer, input: *const V, act: Option<crate::Activation>, output: *mut V) {
    let mut j0 = 0;
    // SAFETY: every block stays below the layer's outputs; the rest as the caller's.
    unsafe {
        match R {
            1 => blocks::<R, 24>(layer, input, act, output, &mut j0),
            2 => blocks::<R, 12>(layer, input, act, output, &mut j0),
            3 => blocks::<R, 8>(layer, input, act, output, &mut j0),
            _ => blocks::<R, 6>(layer, input, act, output, &mut j0),
        }
        blocks::<R, 8>(layer, input, act, output, &mut j0);
        blocks::<R, 4>(layer, input, act, output, &mut j0);
        blocks::<R, 2>(layer, input, act, output, &mut j0);
        blocks::<R, 1>(layer, input, act, output, &mut j0);
    }
}

/// As many whole blocks of `Q` outputs from `*j0` as the layer has left.
///
/// # Safety
/// As [`block`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn blocks<const R: usize, const Q: usize>(
    layer: &crate::Layer,
    input: *const V,
    act: Option<crate::Activation>,
    output: *mut V,
    j0: &mut usize,
) {
    let (i, o, w, b) = (layer.inputs, layer.outputs, layer.weight.as_ptr(), layer.bias.as_ptr());
    while *j0 + Q <= o {
        // SAFETY: outputs j0..j0 + Q are below o.
        unsafe { block::<R, Q>(input, i, w, b, o, *j0, act, output) };
        *j0 += Q;
    }
}

/// Buffers of one tile, `R` vectors per value.
#[cfg(target_arch = "x86_64")]
struct Tile<'a, const R: usize> {
    /// The rows' states and controls, transposed into lanes.
    x: &'a mut [V],
    u: &'a mut [V],
    dt: &'a mut [V],
    /// The RK4 stage's derivative, and the weighted sum of the stages'.
    k: &'a mut [V],
    sum: &'a mut [V],
    /// The prediction being accumulated over the MLPs.
    total: &'a mut [V],
    /// The normalised MLP input `[x, u]`, and the hidden layers' values.
    z: &'a mut [V],
    h: [&'a mut [V]; 2],
}

/// Rows `r0..r0 + rows` (at most `16 R`) through the whole model.
///
/// # Safety
/// avx512f; `scratch` holds `shape.len()` values; `x`, `u`, `out` are
/// the model's rows x n, rows x m and rows x n slices with `r0 + rows`
/// rows at least, `dt` as many values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn tile<const R: usize>(
    model: &Model,
    shape: &Shape,
    alpha: &[f32],
    x: &[f32],
    u: &[f32],
    dt: &[f32],
    r0: usize,
    rows: usize,
    scratch: &mut [V],
    out: &mut [f32],
) {
    let (n, m, d) = (shape.n, shape.m, shape.n + shape.m);
    let (xs, rest) = scratch.split_at_mut(n * R);
    let (us, rest) = rest.split_at_mut(m * R);
    let (dts, rest) = rest.split_at_mut(R);
    let (k, rest) = rest.split_at_mut(n * R);
    let (sum, rest) = rest.split_at_mut(n * R);
    let (total, rest) = rest.split_at_mut(n * R);
    let (z, rest) = rest.split_at_mut(d * R);
    let (h0, rest) = rest.split_at_mut(shape.width * R);
    let h1 = &mut rest[..shape.width * R];
    // Rows past the end are zeros: finite, computed, never written out.
    for buf in [&mut *xs, &mut *us, &mut *dts, &mut *total] {
        buf.fill(V::default());
    }
    for row in 0..rows {
        let (r, l) = (row / LANES, row % LANES);
        let g = r0 + row;
        for c in 0..n {
            xs[c * R + r].0[l] = x[g * n + c];
        }
        for c in 0..m {
            us[c * R + r].0[l] = u[g * m + c];
        }
        dts[r].0[l] = dt[g];
    }
    let mut t = Tile::<R> { x: xs, u: us, dt: dts, k, sum, total, z, h: [h0, h1] };
    // SAFETY: the tile's buffers were cut to the sizes `rk4` reads.
    unsafe {
        normalise_controls(model, &mut t);
        if let Some(avg) = &model.average {
            rk4(model, avg, 1.0, &mut t);
        }
        for (mlp, &a) in model.bases.iter().zip(alpha) {
            if a != 0.0 {
                rk4(model, mlp, a, &mut t);
            }
        }
    }
    for row in 0..rows {
        let (r, l) = (row / LANES, row % LANES);
        for c in 0..n {
            out[(r0 + row) * n + c] = t.total[c * R + r].0[l];
        }
    }
}

/// The control part of the MLP input, the same for every stage and MLP.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn normalise_controls<const R: usize>(model: &Model, t: &mut Tile<'_, R>) {
    let (n, m, norm) = (model.arch.state_dim, model.arch.control_dim, &model.norm);
    for c in 0..m {
        let (mean, std) = (_mm512_set1_ps(norm.input_mean[n + c]), _mm512_set1_ps(norm.input_std[n + c]));
        for r in 0..R {
            let v = load(&t.u[c * R + r]);
            store(&mut t.z[(n + c) * R + r], _mm512_div_ps(_mm512_sub_ps(v, mean), std));
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn load(v: &V) -> __m512 {
    // SAFETY: V is 16 aligned f32.
    unsafe { _mm512_load_ps(v.0.as_ptr()) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
fn store(v: &mut V, value: __m512) {
    // SAFETY: V is 16 aligned f32.
    unsafe { _mm512_store_ps(v.0.as_mut_ptr(), value) }
}

/// `total += coef * RK4(mlp)` over the tile: four stages, each the
/// normalised stage state through every layer, scaled to dx/dt.
///
/// # Safety
/// avx512f; the tile's buffers sized for the model (see [`tile`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn rk4<const R: usize>(model: &Model, mlp: &Mlp, coef: f32, t: &mut Tile<'_, R>) {
    let (n, norm, act) = (model.arch.state_dim, &model.norm, model.arch.activation);
    // Stage s is evaluated at x + FRAC[s] dt k_{s-1} and enters the sum with WEIGHT[s].
    const FRAC: [f32; 4] = [0.0, 0.5, 0.5, 1.0];
    const WEIGHT: [f32; 4] = [1.0, 2.0, 2.0, 1.0];
    for s in 0..4 {
        for c in 0..n {
            let (mean, std) = (_mm512_set1_ps(norm.input_mean[c]), _mm512_set1_ps(norm.input_std[c]));
            for r in 0..R {
                let i = c * R + r;
                let x = load(&t.x[i]);
                let v = if s == 0 {
                    x
                } else {
                    let fdt = _mm512_mul_ps(_mm512_set1_ps(FRAC[s]), load(&t.dt[r]));
                    _mm512_fmadd_ps(fdt, load(&t.k[i]), x)
                };
                store(&mut t.z[i], _mm512_div_ps(_mm512_sub_ps(v, mean), std));
            }
        }
        // Layer l reads z (l = 0) or h[(l - 1) % 2] and writes h[l % 2], the last into k.
        let last = mlp.layers.len() - 1;
        for (l, layer) in mlp.layers.iter().enumerate() {
            let input: *const V = if l == 0 { t.z.as_ptr() } else { t.h[(l - 1) % 2].as_ptr() };
            let (a, output) = if l == last { (None, t.k.as_mut_ptr()) } else { (Some(act), t.h[l % 2].as_mut_ptr()) };
            // SAFETY: z holds the layer's inputs (d), h the hidden widths
            // (at most shape.width), k the n outputs; R vectors each.
            unsafe { dense::<R>(layer, input, a, output) };
        }
        for c in 0..n {
            let scale = _mm512_set1_ps(norm.output_scale[c]);
            for r in 0..R {
                let i = c * R + r;
                let kc = _mm512_mul_ps(load(&t.k[i]), scale);
                store(&mut t.k[i], kc);
                let acc = if s == 0 { kc } else { _mm512_fmadd_ps(_mm512_set1_ps(WEIGHT[s]), kc, load(&t.sum[i])) };
                store(&mut t.sum[i], acc);
            }
        }
    }
    let sixth = _mm512_set1_ps(coef / 6.0);
    for c in 0..n {
        for r in 0..R {
            let i = c * R + r;
            let inc = _mm512_mul_ps(_mm512_mul_ps(sixth, load(&t.dt[r])), load(&t.sum[i]));
            let total = _mm512_add_ps(load(&t.total[i]), inc);
            store(&mut t.total[i], total);
        }
    }
}
