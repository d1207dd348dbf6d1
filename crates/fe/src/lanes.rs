//! The whole prediction `RK4_0 + sum_j alpha_j RK4_j` with the rows in
//! the vector lanes, in AVX-512: a tile of up to 64 rows (four 16-lane
//! vectors) goes through the normalisation, every MLP of every basis, the four RK4
//! stages (one for the Euler basis) and the alpha-weighted sum without leaving per-thread scratch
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

use crate::model::{Mlp, Model, Tableau};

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

/// Whether the CPU runs this kernel (AVX-512 F and DQ).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        crate::dense512::available() && std::arch::is_x86_feature_detected!("avx512dq")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The tanh the lanes kernel evaluates for `Activation::Tanh`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TanhForm {
    /// The training's 13/6 rational ([`crate::activation::fast_tanh`]),
    /// 17 vector operations: predictions agree with every other kernel.
    #[default]
    Training,
    /// A 7/6 minimax rational on |x| <= 7 divided by the 14-bit reciprocal
    /// estimate alone, 11 vector operations, within 6.2e-5 of tanh (and of
    /// the training's form) everywhere: an inference-only option whose
    /// k-step effect is measured in docs/benchmarks.md. Other kernels keep
    /// the training's form.
    Fast,
}

/// Increments `out = RK4_0 + sum_j alpha_j RK4_j` for `dt.len()` rows, as
/// [`Model::predict_batch`] defines them, with `tanh` for the activation.
/// Bases whose alpha is exactly 0 are skipped. `None` when the CPU has no
/// AVX-512 or a slice does not match the model (the caller checks shapes
/// first; this is the guard).
pub fn predict(model: &Model, alpha: &[f32], x: &[f32], u: &[f32], dt: &[f32], tanh: TanhForm, out: &mut [f32]) -> Option<()> {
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
    SCRATCH.with_borrow_mut(|(scratch, head)| {
        scratch.resize(shape.len(), V::default());
        let collapsed = collapse_heads(model, alpha, head).then_some(&*head);
        let mut r0 = 0;
        while r0 < rows {
            let take = (rows - r0).min(MAX_R * LANES);
            // SAFETY: avx512f was detected; the scratch holds `shape`'s
            // buffers for MAX_R row vectors; every row read or written is
            // below `rows`, whose slices were checked above.
            unsafe {
                match take.div_ceil(LANES) {
                    1 => tile::<1>(model, &shape, alpha, collapsed, x, u, dt, tanh, r0, take, scratch, out),
                    2 => tile::<2>(model, &shape, alpha, collapsed, x, u, dt, tanh, r0, take, scratch, out),
                    3 => tile::<3>(model, &shape, alpha, collapsed, x, u, dt, tanh, r0, take, scratch, out),
                    _ => tile::<4>(model, &shape, alpha, collapsed, x, u, dt, tanh, r0, take, scratch, out),
                }
            }
            r0 += take;
        }
    });
    Some(())
}

#[cfg(target_arch = "x86_64")]
std::thread_local! {
    /// The tile's buffers and the collapsed head, grown once per thread.
    static SCRATCH: std::cell::RefCell<(Vec<V>, Mlp)> = const { std::cell::RefCell::new((Vec::new(), Mlp { layers: Vec::new() })) };
}

/// Whether a prediction of this model evaluates one network a step: a
/// shared trunk with the Euler step, whose heads this kernel folds into one.
/// Then even one row is cheaper here, in one vector, than basis by basis
/// in the row-major tiles.
pub fn collapses(model: &Model) -> bool {
    model.trunk.is_some() && model.arch.integrator == crate::Integrator::Euler
}

/// A shared trunk with one Euler stage evaluates the trunk once at x for
/// every MLP, and the heads are linear in it: `g_0 + sum_j alpha_j g_j`
/// is one head `(W_0 + sum_j alpha_j W_j) h + (b_0 + sum_j alpha_j b_j)`.
/// Writes that head into `head` and says whether the model is of this
/// kind (with RK4 each basis has its own stage states, so nothing is shared).
#[cfg(target_arch = "x86_64")]
fn collapse_heads(model: &Model, alpha: &[f32], head: &mut Mlp) -> bool {
    if !collapses(model) {
        return false;
    }
    let Some(first) = model.mlps().next().and_then(|m| m.layers.first()) else { return false };
    head.layers.resize_with(1, || crate::Layer::zeros(0, 0));
    let layer = &mut head.layers[0];
    (layer.inputs, layer.outputs) = (first.inputs, first.outputs);
    layer.weight.clear();
    layer.weight.resize(first.weight.len(), 0.0);
    layer.bias.clear();
    layer.bias.resize(first.bias.len(), 0.0);
    let coefs = model.average.iter().map(|m| (m, 1.0)).chain(model.bases.iter().zip(alpha.iter().copied()));
    for (mlp, a) in coefs.filter(|(_, a)| *a != 0.0) {
        for (part, own) in [(&mut layer.weight, &mlp.layers[0].weight), (&mut layer.bias, &mlp.layers[0].bias)] {
            part.iter_mut().zip(own).for_each(|(d, w)| *d += a * w);
        }
    }
    true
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

    /// Whether every layer of every MLP's network (trunk included) reads
    /// and writes within the tile's buffers (the fields are public, so a
    /// model may be malformed):
    /// the first reads the `n + m` inputs, the last writes the `n` states,
    /// hidden ones stay within `width`, and each weight is `i x o`.
    fn holds(&self, model: &Model) -> bool {
        let norm = &model.norm;
        let d = self.n + self.m;
        // The collapsed head of a shared trunk sums heads of one shape.
        let heads_alike = model.trunk.is_none() || {
            let inputs = model.mlps().next().and_then(|m| m.layers.first()).map(|l| l.inputs);
            model.mlps().all(|m| m.layers.len() == 1 && Some(m.layers[0].inputs) == inputs)
        };
        heads_alike
            && norm.input_mean.len() >= d
            && norm.input_std.len() >= d
            && norm.output_scale.len() >= self.n
            && model.mlps().all(|mlp| {
                let last = model.network(mlp).count().wrapping_sub(1);
                model.network(mlp).next().is_some()
                    && model.network(mlp).enumerate().all(|(l, layer)| {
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

/// What a layer applies to its outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Act {
    Identity,
    Relu,
    Tanh,
    FastTanh,
}

impl Act {
    fn hidden(act: crate::Activation, tanh: TanhForm) -> Self {
        match (act, tanh) {
            (crate::Activation::Relu, _) => Act::Relu,
            (crate::Activation::Tanh, TanhForm::Training) => Act::Tanh,
            (crate::Activation::Tanh, TanhForm::Fast) => Act::FastTanh,
        }
    }
}

impl Act {
    /// As a const parameter: one monomorphised kernel per activation. With
    /// the activation a run-time value (four arms in every block's
    /// epilogue), the accumulators went through the stack in the inner
    /// loop: 25 -> 50 ms for the paper basis over 3000 rows.
    const IDENTITY: u8 = 0;
    const RELU: u8 = 1;
    const TANH: u8 = 2;
    const FAST_TANH: u8 = 3;
}

/// One activation on 16 lanes, `A` one of `Act`'s constants.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
fn activate<const A: u8>(y: __m512) -> __m512 {
    match A {
        Act::TANH => crate::dense512::tanh16(y),
        Act::FAST_TANH => fast_tanh16(y),
        Act::RELU => _mm512_max_ps(y, _mm512_setzero_ps()),
        _ => y,
    }
}

/// [`TanhForm::Fast`]: `x P(x^2) / Q(x^2)`, degrees 7 / 6, minimax on
/// |x| <= 7 (fitted in f64 by Lawson-weighted least squares, 9e-7),
/// where tanh is within 1.7e-6 of 1. The clamp is one `vrangeps` (the
/// smaller magnitude, the sign of x), the divide the 14-bit reciprocal
/// estimate (relative error 2^-14, so |y| may pass 1 by as much): 11
/// operations against the training form's 17. A Newton step on the
/// reciprocal (13 operations, within 1.2e-6) measured 65 % of the
/// two-core peak against this form's 70 %.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
#[allow(clippy::excessive_precision)] // the fitted coefficients as printed
pub(crate) fn fast_tanh16(x: __m512) -> __m512 {
    let x = _mm512_range_ps::<0b0010>(x, _mm512_set1_ps(7.0));
    let x2 = _mm512_mul_ps(x, x);
    let f = |acc: __m512, k: f32| _mm512_fmadd_ps(x2, acc, _mm512_set1_ps(k));
    let mut p = f(_mm512_set1_ps(3.929_982_1e-6), 2.276_983_1e-3);
    p = f(p, 0.123_021_774);
    p = f(p, 0.999_995_7);
    p = _mm512_mul_ps(p, x);
    let mut q = f(_mm512_set1_ps(1.423_501_7e-4), 2.107_215_5e-2);
    q = f(q, 0.456_340_25);
    q = f(q, 1.0);
    _mm512_mul_ps(p, _mm512_rcp14_ps(q))
}

/// Outputs `j0..j0 + Q` of one dense layer for `R` row vectors: `input`
/// holds `i` values (`R` vectors each, value-major), `output` gets `o`.
///
/// # Safety
/// avx512f; `input` holds `i * R` vectors, `output` `o * R`; `w` is the
/// layer's `i x o` input-major weight, `bias` its `o` values; `j0 + Q <= o`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
unsafe fn block<const R: usize, const Q: usize, const A: u8>(
    input: *const V,
    i: usize,
    w: *const f32,
    bias: *const f32,
    o: usize,
    j0: usize,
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
            unsafe { _mm512_store_ps(output.add((j0 + q) * R + r).cast(), activate::<A>(acc[q][r])) };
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
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn dense<const R: usize>(layer: &crate::Layer, input: *const V, act: Act, output: *mut V) {
    // SAFETY: as the caller's.
    unsafe {
        match act {
            Act::Identity => dense_with::<R, { Act::IDENTITY }>(layer, input, output),
            Act::Relu => dense_with::<R, { Act::RELU }>(layer, input, output),
            Act::Tanh => dense_with::<R, { Act::TANH }>(layer, input, output),
            Act::FastTanh => dense_with::<R, { Act::FAST_TANH }>(layer, input, output),
        }
    }
}

/// [`dense`] with the activation `A` fixed.
///
/// # Safety
/// As [`block`] for every output of the layer.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn dense_with<const R: usize, const A: u8>(layer: &crate::Layer, input: *const V, output: *mut V) {
    let mut j0 = 0;
    // SAFETY: every block stays below the layer's outputs; the rest as the caller's.
    unsafe {
        match R {
            1 => blocks::<R, 24, A>(layer, input, output, &mut j0),
            2 => blocks::<R, 12, A>(layer, input, output, &mut j0),
            3 => blocks::<R, 8, A>(layer, input, output, &mut j0),
            _ => blocks::<R, 6, A>(layer, input, output, &mut j0),
        }
        blocks::<R, 8, A>(layer, input, output, &mut j0);
        blocks::<R, 4, A>(layer, input, output, &mut j0);
        blocks::<R, 2, A>(layer, input, output, &mut j0);
        blocks::<R, 1, A>(layer, input, output, &mut j0);
    }
}

/// As many whole blocks of `Q` outputs from `*j0` as the layer has left.
///
/// # Safety
/// As [`block`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
unsafe fn blocks<const R: usize, const Q: usize, const A: u8>(layer: &crate::Layer, input: *const V, output: *mut V, j0: &mut usize) {
    let (i, o, w, b) = (layer.inputs, layer.outputs, layer.weight.as_ptr(), layer.bias.as_ptr());
    while *j0 + Q <= o {
        // SAFETY: outputs j0..j0 + Q are below o.
        unsafe { block::<R, Q, A>(input, i, w, b, o, *j0, output) };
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
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn tile<const R: usize>(
    model: &Model,
    shape: &Shape,
    alpha: &[f32],
    collapsed: Option<&Mlp>,
    x: &[f32],
    u: &[f32],
    dt: &[f32],
    tanh: TanhForm,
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
    let act = Act::hidden(model.arch.activation, tanh);
    // SAFETY: the tile's buffers were cut to the sizes `increment` reads.
    unsafe {
        normalise_controls(model, &mut t);
        if let Some(head) = collapsed {
            increment(model, model.network(head), 1.0, act, &mut t);
        } else {
            if let Some(avg) = &model.average {
                increment(model, model.network(avg), 1.0, act, &mut t);
            }
            for (mlp, &a) in model.bases.iter().zip(alpha) {
                if a != 0.0 {
                    increment(model, model.network(mlp), a, act, &mut t);
                }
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
#[target_feature(enable = "avx512f,avx512dq")]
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
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
fn load(v: &V) -> __m512 {
    // SAFETY: V is 16 aligned f32.
    unsafe { _mm512_load_ps(v.0.as_ptr()) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
#[inline]
fn store(v: &mut V, value: __m512) {
    // SAFETY: V is 16 aligned f32.
    unsafe { _mm512_store_ps(v.0.as_mut_ptr(), value) }
}

/// `total += coef * increment(network)` over the tile, by the
/// architecture's integrator (four stages for RK4, one for Euler), each
/// stage the normalised stage state through every layer of the network
/// (an MLP's, trunk included), scaled to dx/dt.
///
/// # Safety
/// avx512f; the tile's buffers sized for the model (see [`tile`]), the
/// network one that [`Shape::holds`] checked.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn increment<'a, const R: usize>(
    model: &Model,
    network: impl Iterator<Item = &'a crate::Layer> + Clone,
    coef: f32,
    act: Act,
    t: &mut Tile<'_, R>,
) {
    let (n, norm) = (model.arch.state_dim, &model.norm);
    // Stage s is evaluated at x + frac[s] dt k_{s-1} and enters the sum with weight[s].
    let Tableau { frac, weight, divisor } = model.arch.integrator.tableau();
    for s in 0..frac.len() {
        for c in 0..n {
            let (mean, std) = (_mm512_set1_ps(norm.input_mean[c]), _mm512_set1_ps(norm.input_std[c]));
            for r in 0..R {
                let i = c * R + r;
                let x = load(&t.x[i]);
                let v = if s == 0 {
                    x
                } else {
                    let fdt = _mm512_mul_ps(_mm512_set1_ps(frac[s]), load(&t.dt[r]));
                    _mm512_fmadd_ps(fdt, load(&t.k[i]), x)
                };
                store(&mut t.z[i], _mm512_div_ps(_mm512_sub_ps(v, mean), std));
            }
        }
        // Layer l reads z (l = 0) or h[(l - 1) % 2] and writes h[l % 2], the last into k.
        let last = network.clone().count() - 1;
        for (l, layer) in network.clone().enumerate() {
            let input: *const V = if l == 0 { t.z.as_ptr() } else { t.h[(l - 1) % 2].as_ptr() };
            let (a, output) = if l == last { (Act::Identity, t.k.as_mut_ptr()) } else { (act, t.h[l % 2].as_mut_ptr()) };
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
                let acc = if s == 0 { kc } else { _mm512_fmadd_ps(_mm512_set1_ps(weight[s]), kc, load(&t.sum[i])) };
                store(&mut t.sum[i], acc);
            }
        }
    }
    let scale = _mm512_set1_ps(coef / divisor);
    for c in 0..n {
        for r in 0..R {
            let i = c * R + r;
            let inc = _mm512_mul_ps(_mm512_mul_ps(scale, load(&t.dt[r])), load(&t.sum[i]));
            let total = _mm512_add_ps(load(&t.total[i]), inc);
            store(&mut t.total[i], total);
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    fn fast(x: &[f32; 16]) -> [f32; 16] {
        let mut out = [0f32; 16];
        // SAFETY: called only where `available()` said the CPU has the features.
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), fast_tanh16(_mm512_loadu_ps(x.as_ptr()))) };
        out
    }

    #[test]
    fn the_fast_tanh_is_within_its_stated_error_everywhere() {
        if !available() {
            return;
        }
        let mut worst = 0f64;
        for block in (-1_250_000i32..1_250_000).step_by(16) {
            let x: [f32; 16] = std::array::from_fn(|l| (block + l as i32) as f32 * 1e-5);
            let y = fast(&x);
            for (x, y) in x.iter().zip(&y) {
                worst = worst.max((f64::from(*y) - f64::from(*x).tanh()).abs());
                assert!(y.abs() <= 1.0 + 6.2e-5, "tanh({x}) = {y}");
            }
        }
        assert!(worst <= 6.2e-5, "max abs error {worst}");
        assert!(worst > 1e-6, "as accurate as the training's form ({worst}): is the fast form evaluated?");
        let y = fast(&[0.0, -0.0, 50.0, -50.0, 1e30, -1e30, 7.0, -7.0, 1e-20, 0.5, -0.5, 3.0, -3.0, 6.9, 7.1, 100.0]);
        assert_eq!(y[0], 0.0);
        assert!((y[2] - 1.0).abs() <= 6.2e-5 && y[3] == -y[2] && y[4] == y[2] && y[5] == y[3], "{y:?}");
        assert_eq!(y[9], -y[10]);
    }
}
