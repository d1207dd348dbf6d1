//! The whole prediction `RK4_0 + sum_j alpha_j RK4_j` with the rows in
//! the vector lanes: a tile of up to four row vectors goes through the
//! normalisation, every MLP of every basis, the four RK4 stages (one for
//! the Euler basis) and the alpha-weighted sum without leaving per-thread
//! scratch (17 KiB for a k = 3, 2 x 16 model, 74 KiB for k = 8, 2 x 128,
//! in 16 lanes), so none of the per-row loops of [`crate::batch`] remain.
//!
//! The kernel is written once over `Simd`, a vector of `L` f32 and the
//! handful of operations it needs, and compiled for each [`crate::Isa`]:
//! AVX-512 (16 lanes, blocks of 24 accumulators, tiles of up to four row
//! vectors), AVX2 + FMA (8 lanes, 8-12 accumulators so that they, the
//! inputs and the broadcast fit the 16 ymm registers, tiles of two) and
//! portable Rust (8 lanes in arrays, which the compiler vectorises for the
//! target's baseline: SSE2 on x86-64, NEON on aarch64). Each path's entry
//! point carries its target features and everything below it is inlined
//! into it.
//!
//! Each value of a layer is one vector per `L` rows: a dense layer is
//! `out[j] = act(b[j] + sum_i in[i] w[i, j])` with the weight broadcast
//! from memory (input-major, as [`crate::Layer`] keeps it, so a block of
//! outputs reads consecutive weights) and `Q R` independent accumulators:
//! `Q` outputs x `R` row vectors. A 6-output layer fills every lane, which
//! the row-major tiles of [`crate::dense512`] cannot (6 of 16 lanes).
//!
//! One file: the kernel is generic over the private `Simd` trait and
//! inlined (`#[inline(always)]`) into each path's `#[target_feature]` entry
//! point, so the trait, its three implementations (about 320 lines) and the
//! kernel are one unit; the tests call each implementation's fast tanh.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use crate::kernel::Isa;
use crate::model::{Mlp, Model, Tableau};

/// Rows per vector on the widest path (AVX-512). Every path's vector
/// width divides it, so rows split at a multiple of it are whole vectors
/// on every path.
pub const LANES: usize = Isa::Avx512.lanes();

/// Row vectors per tile at most. Four against two on AVX-512, three
/// interleaved runs each: the paper's basis over 3000 rows 134-136 against
/// 131 GFLOP/s on one thread, MPPI 256 x 25 65.2 against 67.8 ms, the
/// robot's 100 x 25 0.89-0.92 against 0.90-0.94 ms (a 64-row and a 48-row tile).
const MAX_R: usize = 4;

/// One cache line of scratch: the unit the per-thread buffers are made
/// of, so every vector of every path is aligned for whole-vector loads.
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug, Default)]
struct Line([f32; 16]);

/// The tanh the lanes kernel evaluates for `Activation::Tanh`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TanhForm {
    /// The training's 13/6 rational ([`crate::activation::fast_tanh`]),
    /// 17 vector operations: predictions agree with every other kernel.
    #[default]
    Training,
    /// A 7/6 minimax rational on |x| <= 7, within 6.2e-5 of tanh (and of
    /// the training's form) everywhere: an inference-only option whose
    /// k-step effect is measured in docs/benchmarks.md. On AVX-512 the
    /// divide is the 14-bit reciprocal estimate alone (11 operations); AVX2's
    /// estimate has 12 bits, so it takes one Newton step (13 operations,
    /// within 1.5e-6); the portable path divides. Other kernels keep the
    /// training's form.
    Fast,
}

/// Increments `out = RK4_0 + sum_j alpha_j RK4_j` for `dt.len()` rows, as
/// [`Model::predict_batch`] defines them, with `tanh` for the activation,
/// on the CPU's best path. `alpha` holds one or more draws of k values;
/// row r uses draw `r % draws`. Bases whose alpha is exactly 0 in every
/// draw are skipped. `None` when a slice does not match the model (the
/// caller checks shapes first; this is the guard).
pub fn predict(model: &Model, alpha: &[f32], x: &[f32], u: &[f32], dt: &[f32], tanh: TanhForm, out: &mut [f32]) -> Option<()> {
    predict_on(Isa::detect(), model, alpha, x, u, dt, tanh, out)
}

/// [`predict`] on the path `isa` ([`crate::Isa::or_supported`] where the CPU lacks it).
pub fn predict_on(isa: Isa, model: &Model, alpha: &[f32], x: &[f32], u: &[f32], dt: &[f32], tanh: TanhForm, out: &mut [f32]) -> Option<()> {
    let (n, m, rows) = (model.arch.state_dim, model.arch.control_dim, dt.len());
    let shape = Shape::of(model);
    let draws = draw_count(model.bases.len(), alpha.len())?;
    if x.len() != rows * n || u.len() != rows * m || out.len() != rows * n || !shape.holds(model) {
        return None;
    }
    SCRATCH.with_borrow_mut(|(scratch, head)| {
        // One head per draw would be no cheaper than the heads themselves.
        let collapsed = (draws == 1 && collapse_heads(model, alpha, head)).then_some(&*head);
        let job = Job { model, shape: &shape, alpha, draws, collapsed, x, u, dt, tanh };
        match isa.or_supported() {
            // SAFETY: `or_supported` returns a path only where the CPU has its features.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { run_avx512(&job, scratch, out) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma => unsafe { run_avx2(&job, scratch, out) },
            _ => run(Portable, &job, scratch, out),
        }
    });
    Some(())
}

/// Draws in `alpha` of `k` coefficients each (at least one; `None` when
/// the length is not a whole number of them).
pub(crate) fn draw_count(k: usize, alpha: usize) -> Option<usize> {
    match k {
        0 => (alpha == 0).then_some(1),
        _ => (alpha >= k && alpha.is_multiple_of(k)).then_some(alpha / k),
    }
}

std::thread_local! {
    /// The tile's buffers and the collapsed head, grown once per thread.
    static SCRATCH: std::cell::RefCell<(Vec<Line>, Mlp)> = const { std::cell::RefCell::new((Vec::new(), Mlp { layers: Vec::new() })) };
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

    /// Vectors in the scratch, `max_r` row vectors per value.
    fn vectors(&self, max_r: usize) -> usize {
        max_r * (5 * self.n + 2 * self.m + 2 + 2 * self.width)
    }
}

/// One vector of `LANES` f32 on one instruction set, and the operations
/// the kernel needs. A value of the implementing type is the proof that
/// the CPU has the instruction set (made only after detection), so the
/// operations are safe to call; they are `inline(always)`, so that they
/// compile into the path's entry point with its target features.
trait Simd: Copy {
    /// f32 per vector.
    const LANES: usize;
    /// Row vectors per tile at most (at most [`MAX_R`]).
    const MAX_R: usize;
    /// Outputs of a dense block for `R` row vectors (`Q[R - 1]`): `Q R`
    /// accumulators, the `R` input vectors and the broadcast weight must
    /// fit in the registers, and `Q R` must cover the FMA latency on both ports.
    const Q: [usize; 4];
    type V: Copy;

    /// # Safety
    /// `p` is aligned to the vector and `LANES` values from it are readable.
    unsafe fn load(self, p: *const f32) -> Self::V;
    /// # Safety
    /// `p` is aligned to the vector and `LANES` values from it are writable.
    unsafe fn store(self, p: *mut f32, v: Self::V);
    fn splat(self, x: f32) -> Self::V;
    fn add(self, a: Self::V, b: Self::V) -> Self::V;
    fn sub(self, a: Self::V, b: Self::V) -> Self::V;
    fn mul(self, a: Self::V, b: Self::V) -> Self::V;
    fn div(self, a: Self::V, b: Self::V) -> Self::V;
    /// `a * b + c`, fused where the ISA has it.
    fn fmadd(self, a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    fn max(self, a: Self::V, b: Self::V) -> Self::V;
    /// [`TanhForm::Training`].
    fn tanh(self, x: Self::V) -> Self::V;
    /// [`TanhForm::Fast`].
    fn fast_tanh(self, x: Self::V) -> Self::V;

    /// Vector `i` of `buf`, `LANES` values from `i * LANES` (bounds checked).
    #[inline(always)]
    fn get(self, buf: &[f32], i: usize) -> Self::V {
        let v = &buf[i * Self::LANES..(i + 1) * Self::LANES];
        // SAFETY: the slice holds LANES values; buffers are cut from the
        // line-aligned scratch at whole vectors.
        unsafe { self.load(v.as_ptr()) }
    }

    /// Writes vector `i` of `buf` (bounds checked).
    #[inline(always)]
    fn set(self, buf: &mut [f32], i: usize, value: Self::V) {
        let v = &mut buf[i * Self::LANES..(i + 1) * Self::LANES];
        // SAFETY: as in `get`.
        unsafe { self.store(v.as_mut_ptr(), value) }
    }
}

/// The 7/6 minimax coefficients of [`TanhForm::Fast`] (fitted in f64 by
/// Lawson-weighted least squares on |x| <= 7, 9e-7; tanh is within 1.7e-6
/// of 1 beyond), numerator then denominator, highest power first.
#[allow(clippy::excessive_precision)] // the fitted coefficients as printed
const FAST_P: [f32; 4] = [3.929_982_1e-6, 2.276_983_1e-3, 0.123_021_774, 0.999_995_7];
#[allow(clippy::excessive_precision)]
const FAST_Q: [f32; 4] = [1.423_501_7e-4, 2.107_215_5e-2, 0.456_340_25, 1.0];
const FAST_CLAMP: f32 = 7.0;

// No closures in the vector code below: a closure does not inherit the
// target features of the entry point it is inlined into, and one left out
// of line would call every intrinsic in it.

/// `sum c[i] x2^(N-1-i)` by Horner's rule.
#[inline(always)]
fn horner<S: Simd, const N: usize>(s: S, x2: S::V, c: [f32; N]) -> S::V {
    let mut acc = s.splat(c[0]);
    for &k in &c[1..] {
        acc = s.fmadd(x2, acc, s.splat(k));
    }
    acc
}

/// The fast form's numerator `x P(x^2)` and denominator `Q(x^2)` at the
/// clamped `x`, in any ISA; each path divides its own way.
#[inline(always)]
fn fast_tanh_parts<S: Simd>(s: S, x: S::V) -> (S::V, S::V) {
    let x2 = s.mul(x, x);
    (s.mul(horner(s, x2, FAST_P), x), horner(s, x2, FAST_Q))
}

/// The operations of [`Simd`] that are one intrinsic each, for an x86
/// vector type. SAFETY (every intrinsic): the implementing token proves
/// the CPU has the instruction set; loads and stores have the callers'
/// guarantees.
#[cfg(target_arch = "x86_64")]
macro_rules! vector_ops {
    ($v:ty, $load:ident, $store:ident, $splat:ident, $add:ident, $sub:ident, $mul:ident, $div:ident, $fmadd:ident, $max:ident) => {
        #[inline(always)]
        unsafe fn load(self, p: *const f32) -> $v {
            unsafe { $load(p) }
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f32, v: $v) {
            unsafe { $store(p, v) }
        }
        #[inline(always)]
        fn splat(self, x: f32) -> $v {
            unsafe { $splat(x) }
        }
        #[inline(always)]
        fn add(self, a: $v, b: $v) -> $v {
            unsafe { $add(a, b) }
        }
        #[inline(always)]
        fn sub(self, a: $v, b: $v) -> $v {
            unsafe { $sub(a, b) }
        }
        #[inline(always)]
        fn mul(self, a: $v, b: $v) -> $v {
            unsafe { $mul(a, b) }
        }
        #[inline(always)]
        fn div(self, a: $v, b: $v) -> $v {
            unsafe { $div(a, b) }
        }
        #[inline(always)]
        fn fmadd(self, a: $v, b: $v, c: $v) -> $v {
            unsafe { $fmadd(a, b, c) }
        }
        #[inline(always)]
        fn max(self, a: $v, b: $v) -> $v {
            unsafe { $max(a, b) }
        }
    };
}

/// AVX-512 F and DQ.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
struct Avx512(());

#[cfg(target_arch = "x86_64")]
impl Simd for Avx512 {
    const LANES: usize = Isa::Avx512.lanes();
    const MAX_R: usize = 4;
    /// 24 accumulators (26-29 of the 32 zmm registers).
    const Q: [usize; 4] = [24, 12, 8, 6];
    type V = __m512;

    vector_ops!(
        __m512,
        _mm512_load_ps,
        _mm512_store_ps,
        _mm512_set1_ps,
        _mm512_add_ps,
        _mm512_sub_ps,
        _mm512_mul_ps,
        _mm512_div_ps,
        _mm512_fmadd_ps,
        _mm512_max_ps
    );
    #[inline(always)]
    fn tanh(self, x: __m512) -> __m512 {
        unsafe { crate::dense512::tanh16(x) }
    }
    /// The clamp is one `vrangeps` (the smaller magnitude, the sign of x),
    /// the divide the 14-bit reciprocal estimate (relative error 2^-14, so
    /// |y| may pass 1 by as much): 11 operations against the training
    /// form's 17. A Newton step on the reciprocal (13 operations, within
    /// 1.2e-6) measured 65 % of the two-core peak against this form's 70 %.
    #[inline(always)]
    fn fast_tanh(self, x: __m512) -> __m512 {
        let (p, q) = fast_tanh_parts(self, unsafe { _mm512_range_ps::<0b0010>(x, _mm512_set1_ps(FAST_CLAMP)) });
        unsafe { _mm512_mul_ps(p, _mm512_rcp14_ps(q)) }
    }
}

/// AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy, Debug)]
struct Avx2(());

#[cfg(target_arch = "x86_64")]
impl Avx2 {
    /// The 12-bit reciprocal estimate and one Newton step, `r (2 - q r)`:
    /// ~1 ulp, without the divider (a ymm division is ~10 cycles a lane group).
    #[inline(always)]
    fn recip(self, q: __m256) -> __m256 {
        // SAFETY: the token proves avx2 and fma.
        unsafe {
            let r = _mm256_rcp_ps(q);
            _mm256_mul_ps(r, _mm256_fnmadd_ps(q, r, _mm256_set1_ps(2.0)))
        }
    }

    #[inline(always)]
    fn clamp(self, x: __m256, c: f32) -> __m256 {
        // SAFETY: as in `recip`.
        unsafe { _mm256_min_ps(_mm256_max_ps(x, _mm256_set1_ps(-c)), _mm256_set1_ps(c)) }
    }
}

#[cfg(target_arch = "x86_64")]
impl Simd for Avx2 {
    const LANES: usize = Isa::Avx2Fma.lanes();
    /// Tiles of two row vectors: 124 ms for MPPI 256 x 25 against 131 ms
    /// with four (one thread, docs/benchmarks.md).
    const MAX_R: usize = 2;
    /// Of the 16 ymm registers: 12 accumulators + 1 or 2 inputs + the
    /// broadcast (12 + 3 + 1 at three vectors, 8 + 4 + 1 at four). Blocks
    /// translated from AVX-512's 24 / R spilled at four vectors: 236 ms.
    const Q: [usize; 4] = [12, 6, 4, 2];
    type V = __m256;

    vector_ops!(
        __m256,
        _mm256_load_ps,
        _mm256_store_ps,
        _mm256_set1_ps,
        _mm256_add_ps,
        _mm256_sub_ps,
        _mm256_mul_ps,
        _mm256_div_ps,
        _mm256_fmadd_ps,
        _mm256_max_ps
    );
    /// The training's 13/6 rational, as [`crate::dense512::tanh16`] in 8 lanes.
    #[inline(always)]
    fn tanh(self, x: __m256) -> __m256 {
        use crate::activation::{TANH_CLAMP, TANH_P, TANH_Q};
        let x = self.clamp(x, TANH_CLAMP);
        let x2 = self.mul(x, x);
        let (p, q) = (horner(self, x2, TANH_P), horner(self, x2, TANH_Q));
        self.mul(self.mul(p, x), self.recip(q))
    }
    #[inline(always)]
    fn fast_tanh(self, x: __m256) -> __m256 {
        let (p, q) = fast_tanh_parts(self, self.clamp(x, FAST_CLAMP));
        self.mul(p, self.recip(q))
    }
}

/// Plain Rust over 8-lane arrays: the compiler vectorises the loops for
/// the target's baseline. Multiply and add stay separate where the
/// baseline has no FMA (`mul_add` without the `fma` feature is a library call).
#[derive(Clone, Copy, Debug)]
struct Portable;

/// Eight lanes, aligned as AVX2's so the scratch layout is the same.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct P8([f32; 8]);

impl Portable {
    #[inline(always)]
    fn map(a: P8, f: impl Fn(f32) -> f32) -> P8 {
        P8(a.0.map(f))
    }

    #[inline(always)]
    fn zip(a: P8, b: P8, f: impl Fn(f32, f32) -> f32) -> P8 {
        P8(std::array::from_fn(|l| f(a.0[l], b.0[l])))
    }
}

impl Simd for Portable {
    const LANES: usize = Isa::Portable.lanes();
    const MAX_R: usize = 2;
    /// Two SSE registers a value: 12 + 2 + 2 of the 16 at one vector, 8 + 4 + 2 at two.
    const Q: [usize; 4] = [6, 2, 1, 1];
    type V = P8;

    #[inline(always)]
    unsafe fn load(self, p: *const f32) -> P8 {
        // SAFETY: the caller's.
        unsafe { p.cast::<P8>().read() }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32, v: P8) {
        // SAFETY: the caller's.
        unsafe { p.cast::<P8>().write(v) }
    }
    #[inline(always)]
    fn splat(self, x: f32) -> P8 {
        P8([x; 8])
    }
    #[inline(always)]
    fn add(self, a: P8, b: P8) -> P8 {
        Self::zip(a, b, |a, b| a + b)
    }
    #[inline(always)]
    fn sub(self, a: P8, b: P8) -> P8 {
        Self::zip(a, b, |a, b| a - b)
    }
    #[inline(always)]
    fn mul(self, a: P8, b: P8) -> P8 {
        Self::zip(a, b, |a, b| a * b)
    }
    #[inline(always)]
    fn div(self, a: P8, b: P8) -> P8 {
        Self::zip(a, b, |a, b| a / b)
    }
    /// Fused where the target has FMA in its baseline (aarch64 always:
    /// one NEON `fmla`), else a multiply and an add.
    #[inline(always)]
    fn fmadd(self, a: P8, b: P8, c: P8) -> P8 {
        #[cfg(any(target_arch = "aarch64", target_feature = "fma"))]
        {
            P8(std::array::from_fn(|l| a.0[l].mul_add(b.0[l], c.0[l])))
        }
        #[cfg(not(any(target_arch = "aarch64", target_feature = "fma")))]
        {
            P8(std::array::from_fn(|l| a.0[l] * b.0[l] + c.0[l]))
        }
    }
    #[inline(always)]
    fn max(self, a: P8, b: P8) -> P8 {
        Self::zip(a, b, f32::max)
    }
    #[inline(always)]
    fn tanh(self, x: P8) -> P8 {
        Self::map(x, crate::activation::fast_tanh)
    }
    #[inline(always)]
    fn fast_tanh(self, x: P8) -> P8 {
        let (p, q) = fast_tanh_parts(self, Self::map(x, |v| v.clamp(-FAST_CLAMP, FAST_CLAMP)));
        self.div(p, q)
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

/// One activation, `A` one of `Act`'s constants.
#[inline(always)]
fn activate<S: Simd, const A: u8>(s: S, y: S::V) -> S::V {
    match A {
        Act::TANH => s.tanh(y),
        Act::FAST_TANH => s.fast_tanh(y),
        Act::RELU => s.max(y, s.splat(0.0)),
        _ => y,
    }
}

/// One prediction's inputs, handed to a path's entry point.
struct Job<'a> {
    model: &'a Model,
    shape: &'a Shape,
    /// `draws` x k coefficients; row r takes draw `r % draws`.
    alpha: &'a [f32],
    draws: usize,
    collapsed: Option<&'a Mlp>,
    x: &'a [f32],
    u: &'a [f32],
    dt: &'a [f32],
    tanh: TanhForm,
}

/// # Safety
/// The CPU has avx512f and avx512dq.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
unsafe fn run_avx512(job: &Job<'_>, scratch: &mut Vec<Line>, out: &mut [f32]) {
    run(Avx512(()), job, scratch, out)
}

/// # Safety
/// The CPU has avx2 and fma.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2(job: &Job<'_>, scratch: &mut Vec<Line>, out: &mut [f32]) {
    run(Avx2(()), job, scratch, out)
}

/// Every tile of the job, `MAX_R` row vectors each (fewer for the last).
#[inline(always)]
fn run<S: Simd>(s: S, job: &Job<'_>, scratch: &mut Vec<Line>, out: &mut [f32]) {
    // `tile` is instantiated for 1 to MAX_R row vectors.
    const { assert!(S::MAX_R >= 1 && S::MAX_R <= MAX_R) };
    let floats = job.shape.vectors(S::MAX_R) * S::LANES;
    scratch.resize(floats.div_ceil(16), Line::default());
    // SAFETY: Line is 16 f32 with no padding; the slice covers the Vec's lines.
    let scratch = unsafe { std::slice::from_raw_parts_mut(scratch.as_mut_ptr().cast::<f32>(), floats) };
    let rows = job.dt.len();
    let mut r0 = 0;
    while r0 < rows {
        let take = (rows - r0).min(S::MAX_R * S::LANES);
        match take.div_ceil(S::LANES) {
            1 => tile::<S, 1>(s, job, r0, take, scratch, out),
            2 => tile::<S, 2>(s, job, r0, take, scratch, out),
            3 => tile::<S, 3>(s, job, r0, take, scratch, out),
            _ => tile::<S, 4>(s, job, r0, take, scratch, out),
        }
        r0 += take;
    }
}

/// Outputs `j0..j0 + Q` of one dense layer for `R` row vectors: `input`
/// holds `i` values (`R` vectors each, value-major), `output` gets `o`.
///
/// # Safety
/// `input` holds `i * R` vectors, `output` `o * R`, both aligned; `w` is
/// the layer's `i x o` input-major weight, `bias` its `o` values; `j0 + Q <= o`.
#[inline(always)]
unsafe fn block<S: Simd, const R: usize, const Q: usize, const A: u8>(
    s: S,
    input: *const f32,
    i: usize,
    w: *const f32,
    bias: *const f32,
    o: usize,
    j0: usize,
    output: *mut f32,
) {
    let l = S::LANES;
    let mut acc = [[s.splat(0.0); R]; Q];
    for q in 0..Q {
        // SAFETY (all pointer arithmetic below): within the bounds the caller guarantees.
        acc[q] = [s.splat(unsafe { *bias.add(j0 + q) }); R];
    }
    for k in 0..i {
        let mut a = [s.splat(0.0); R];
        for r in 0..R {
            a[r] = unsafe { s.load(input.add((k * R + r) * l)) };
        }
        let wk = unsafe { w.add(k * o + j0) };
        for q in 0..Q {
            let wq = s.splat(unsafe { *wk.add(q) });
            for r in 0..R {
                acc[q][r] = s.fmadd(a[r], wq, acc[q][r]);
            }
        }
    }
    for q in 0..Q {
        for r in 0..R {
            unsafe { s.store(output.add(((j0 + q) * R + r) * l), activate::<S, A>(s, acc[q][r])) };
        }
    }
}

/// One dense layer: blocks of `S::Q[R - 1]` outputs, the rest in blocks
/// of 8, 4, 2 and 1.
///
/// # Safety
/// As [`block`] for every output of the layer.
#[inline(always)]
unsafe fn dense<S: Simd, const R: usize>(s: S, layer: &crate::Layer, input: *const f32, act: Act, output: *mut f32) {
    // SAFETY: as the caller's.
    unsafe {
        match act {
            Act::Identity => dense_with::<S, R, { Act::IDENTITY }>(s, layer, input, output),
            Act::Relu => dense_with::<S, R, { Act::RELU }>(s, layer, input, output),
            Act::Tanh => dense_with::<S, R, { Act::TANH }>(s, layer, input, output),
            Act::FastTanh => dense_with::<S, R, { Act::FAST_TANH }>(s, layer, input, output),
        }
    }
}

/// [`dense`] with the activation `A` fixed.
///
/// # Safety
/// As [`block`] for every output of the layer.
#[inline(always)]
unsafe fn dense_with<S: Simd, const R: usize, const A: u8>(s: S, layer: &crate::Layer, input: *const f32, output: *mut f32) {
    let mut j0 = 0;
    // SAFETY: every block stays below the layer's outputs; the rest as the caller's.
    // The match on constants folds away.
    unsafe {
        match S::Q[R - 1] {
            24 => blocks::<S, R, 24, A>(s, layer, input, output, &mut j0),
            12 => blocks::<S, R, 12, A>(s, layer, input, output, &mut j0),
            8 => blocks::<S, R, 8, A>(s, layer, input, output, &mut j0),
            6 => blocks::<S, R, 6, A>(s, layer, input, output, &mut j0),
            4 => blocks::<S, R, 4, A>(s, layer, input, output, &mut j0),
            3 => blocks::<S, R, 3, A>(s, layer, input, output, &mut j0),
            2 => blocks::<S, R, 2, A>(s, layer, input, output, &mut j0),
            _ => {}
        }
        blocks::<S, R, 8, A>(s, layer, input, output, &mut j0);
        blocks::<S, R, 4, A>(s, layer, input, output, &mut j0);
        blocks::<S, R, 2, A>(s, layer, input, output, &mut j0);
        blocks::<S, R, 1, A>(s, layer, input, output, &mut j0);
    }
}

/// As many whole blocks of `Q` outputs from `*j0` as the layer has left.
///
/// # Safety
/// As [`block`].
#[inline(always)]
unsafe fn blocks<S: Simd, const R: usize, const Q: usize, const A: u8>(
    s: S,
    layer: &crate::Layer,
    input: *const f32,
    output: *mut f32,
    j0: &mut usize,
) {
    let (i, o, w, b) = (layer.inputs, layer.outputs, layer.weight.as_ptr(), layer.bias.as_ptr());
    while *j0 + Q <= o {
        // SAFETY: outputs j0..j0 + Q are below o.
        unsafe { block::<S, R, Q, A>(s, input, i, w, b, o, *j0, output) };
        *j0 += Q;
    }
}

/// Buffers of one tile, `R` vectors per value, value-major.
struct Tile<'a> {
    /// The rows' states and controls, transposed into lanes.
    x: &'a mut [f32],
    u: &'a mut [f32],
    dt: &'a mut [f32],
    /// The coefficient of the network being added, per row.
    coef: &'a mut [f32],
    /// The RK4 stage's derivative, and the weighted sum of the stages'.
    k: &'a mut [f32],
    sum: &'a mut [f32],
    /// The prediction being accumulated over the MLPs.
    total: &'a mut [f32],
    /// The normalised MLP input `[x, u]`, and the hidden layers' values.
    z: &'a mut [f32],
    h: [&'a mut [f32]; 2],
}

/// Rows `r0..r0 + rows` (at most `LANES R`) of the job through the whole model.
#[inline(always)]
fn tile<S: Simd, const R: usize>(s: S, job: &Job<'_>, r0: usize, rows: usize, scratch: &mut [f32], out: &mut [f32]) {
    let (model, shape, l) = (job.model, job.shape, S::LANES);
    let (n, m, d) = (shape.n, shape.m, shape.n + shape.m);
    let vectors = |values: usize| values * R * l;
    let (xs, rest) = scratch.split_at_mut(vectors(n));
    let (us, rest) = rest.split_at_mut(vectors(m));
    let (dts, rest) = rest.split_at_mut(vectors(1));
    let (coef, rest) = rest.split_at_mut(vectors(1));
    let (k, rest) = rest.split_at_mut(vectors(n));
    let (sum, rest) = rest.split_at_mut(vectors(n));
    let (total, rest) = rest.split_at_mut(vectors(n));
    let (z, rest) = rest.split_at_mut(vectors(d));
    let (h0, rest) = rest.split_at_mut(vectors(shape.width));
    let h1 = &mut rest[..vectors(shape.width)];
    // Rows past the end are zeros: finite, computed, never written out.
    for buf in [&mut *xs, &mut *us, &mut *dts, &mut *total] {
        buf.fill(0.0);
    }
    // Row `row` of the tile is lane `row % l` of row vector `row / l`.
    let lane = |value: usize, row: usize| (value * R + row / l) * l + row % l;
    for row in 0..rows {
        let g = r0 + row;
        for c in 0..n {
            xs[lane(c, row)] = job.x[g * n + c];
        }
        for c in 0..m {
            us[lane(c, row)] = job.u[g * m + c];
        }
        dts[lane(0, row)] = job.dt[g];
    }
    let mut t = Tile { x: xs, u: us, dt: dts, coef, k, sum, total, z, h: [h0, h1] };
    let act = Act::hidden(model.arch.activation, job.tanh);
    normalise_controls::<S, R>(s, model, &mut t);
    // The collapsed head alone, or the average function and every basis
    // (index j) whose alpha is not 0 in every draw.
    let networks = job.collapsed.map(|head| (head, None)).into_iter().chain(
        job.collapsed
            .is_none()
            .then(|| model.average.iter().map(|avg| (avg, None)).chain(model.bases.iter().enumerate().map(|(j, b)| (b, Some(j)))))
            .into_iter()
            .flatten(),
    );
    let k = model.bases.len();
    for (mlp, basis) in networks {
        match basis {
            None => t.coef.fill(1.0),
            Some(j) if job.draws == 1 => t.coef.fill(job.alpha[j]),
            Some(j) => {
                t.coef.fill(0.0);
                for row in 0..rows {
                    t.coef[lane(0, row)] = job.alpha[((r0 + row) % job.draws) * k + j];
                }
            }
        }
        if basis.is_some() && t.coef.iter().all(|a| *a == 0.0) {
            continue;
        }
        increment::<S, R>(s, model, model.network(mlp), act, &mut t);
    }
    for row in 0..rows {
        for c in 0..n {
            out[(r0 + row) * n + c] = t.total[lane(c, row)];
        }
    }
}

/// The control part of the MLP input, the same for every stage and MLP.
#[inline(always)]
fn normalise_controls<S: Simd, const R: usize>(s: S, model: &Model, t: &mut Tile<'_>) {
    let (n, m, norm) = (model.arch.state_dim, model.arch.control_dim, &model.norm);
    for c in 0..m {
        let (mean, std) = (s.splat(norm.input_mean[n + c]), s.splat(norm.input_std[n + c]));
        for r in 0..R {
            let v = s.get(t.u, c * R + r);
            s.set(t.z, (n + c) * R + r, s.div(s.sub(v, mean), std));
        }
    }
}

/// `total += coef * increment(network)` over the tile (`coef` per row), by the
/// architecture's integrator (four stages for RK4, one for Euler), each
/// stage the normalised stage state through every layer of the network
/// (an MLP's, trunk included), scaled to dx/dt. The network is one that
/// [`Shape::holds`] checked.
#[inline(always)]
fn increment<'a, S: Simd, const R: usize>(
    s: S,
    model: &Model,
    network: impl Iterator<Item = &'a crate::Layer> + Clone,
    act: Act,
    t: &mut Tile<'_>,
) {
    let (n, norm) = (model.arch.state_dim, &model.norm);
    // Stage s is evaluated at x + frac[s] dt k_{s-1} and enters the sum with weight[s].
    let Tableau { frac, weight, divisor } = model.arch.integrator.tableau();
    for stage in 0..frac.len() {
        for c in 0..n {
            let (mean, std) = (s.splat(norm.input_mean[c]), s.splat(norm.input_std[c]));
            for r in 0..R {
                let i = c * R + r;
                let x = s.get(t.x, i);
                let v = if stage == 0 {
                    x
                } else {
                    let fdt = s.mul(s.splat(frac[stage]), s.get(t.dt, r));
                    s.fmadd(fdt, s.get(t.k, i), x)
                };
                s.set(t.z, i, s.div(s.sub(v, mean), std));
            }
        }
        // Layer l reads z (l = 0) or h[(l - 1) % 2] and writes h[l % 2], the last into k.
        let last = network.clone().count() - 1;
        for (l, layer) in network.clone().enumerate() {
            let input: *const f32 = if l == 0 { t.z.as_ptr() } else { t.h[(l - 1) % 2].as_ptr() };
            let (a, output) = if l == last { (Act::Identity, t.k.as_mut_ptr()) } else { (act, t.h[l % 2].as_mut_ptr()) };
            // SAFETY: z holds the layer's inputs (d), h the hidden widths
            // (at most shape.width), k the n outputs; R vectors each, cut
            // at whole vectors from the line-aligned scratch.
            unsafe { dense::<S, R>(s, layer, input, a, output) };
        }
        for c in 0..n {
            let scale = s.splat(norm.output_scale[c]);
            for r in 0..R {
                let i = c * R + r;
                let kc = s.mul(s.get(t.k, i), scale);
                s.set(t.k, i, kc);
                let acc = if stage == 0 { kc } else { s.fmadd(s.splat(weight[stage]), kc, s.get(t.sum, i)) };
                s.set(t.sum, i, acc);
            }
        }
    }
    let divisor = s.splat(divisor);
    for r in 0..R {
        // coef / divisor * dt, once per row vector: a per-row coefficient costs no more than one for all.
        let scale = s.mul(s.div(s.get(t.coef, r), divisor), s.get(t.dt, r));
        for c in 0..n {
            let i = c * R + r;
            s.set(t.total, i, s.add(s.get(t.total, i), s.mul(scale, s.get(t.sum, i))));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast tanh of 16 values on `isa`, through the path's own code.
    fn fast(isa: Isa, x: &[f32; 16]) -> [f32; 16] {
        let mut out = [0f32; 16];
        match isa {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: called only for a path the CPU supports.
            Isa::Avx512 => unsafe { fast_avx512(x, &mut out) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            Isa::Avx2Fma => unsafe { fast_avx2(x, &mut out) },
            _ => {
                for (x, o) in x.chunks_exact(8).zip(out.chunks_exact_mut(8)) {
                    let mut v = [0f32; 8];
                    v.copy_from_slice(x);
                    o.copy_from_slice(&Portable.fast_tanh(P8(v)).0);
                }
            }
        }
        out
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq")]
    unsafe fn fast_avx512(x: &[f32; 16], out: &mut [f32; 16]) {
        let s = Avx512(());
        // SAFETY: 16 values each; unaligned loads.
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), s.fast_tanh(_mm512_loadu_ps(x.as_ptr()))) };
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn fast_avx2(x: &[f32; 16], out: &mut [f32; 16]) {
        let s = Avx2(());
        for h in 0..2 {
            // SAFETY: 8 values from 8 h in each of the 16; unaligned loads.
            unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(8 * h), s.fast_tanh(_mm256_loadu_ps(x.as_ptr().add(8 * h)))) };
        }
    }

    #[test]
    fn the_fast_tanh_is_within_its_stated_error_on_every_path() {
        for isa in Isa::available() {
            let mut worst = 0f64;
            let mut from_training = 0f32;
            for block in (-1_250_000i32..1_250_000).step_by(16) {
                let x: [f32; 16] = std::array::from_fn(|l| (block + l as i32) as f32 * 1e-5);
                let y = fast(isa, &x);
                for (x, y) in x.iter().zip(&y) {
                    worst = worst.max((f64::from(*y) - f64::from(*x).tanh()).abs());
                    from_training = from_training.max((y - crate::activation::fast_tanh(*x)).abs());
                    assert!(y.abs() <= 1.0 + 6.2e-5, "{isa}: tanh({x}) = {y}");
                }
            }
            assert!(worst <= 6.2e-5, "{isa}: max abs error {worst}");
            // The 7/6 rational alone is 9e-7 from tanh; the training form 5e-7.
            assert!(from_training > 5e-7, "{isa}: as close to the training's form as it ({from_training}): is the fast form evaluated?");
            if isa == Isa::Avx512 {
                assert!(worst > 1e-6, "{isa}: the 14-bit estimate alone should show ({worst})");
            } else {
                assert!(worst <= 1.5e-6, "{isa}: the divide should be exact to ~1 ulp ({worst})");
            }
            let y = fast(isa, &[0.0, -0.0, 50.0, -50.0, 1e30, -1e30, 7.0, -7.0, 1e-20, 0.5, -0.5, 3.0, -3.0, 6.9, 7.1, 100.0]);
            assert_eq!(y[0], 0.0, "{isa}");
            assert!((y[2] - 1.0).abs() <= 6.2e-5 && y[3] == -y[2] && y[4] == y[2] && y[5] == y[3], "{isa}: {y:?}");
            assert_eq!(y[9], -y[10], "{isa}");
        }
    }
}
