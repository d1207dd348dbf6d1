//! Dense-layer kernels for one sample, compiled twice: with AVX2+FMA (chosen
//! at run time when the CPU has it) and portable. `f32::mul_add` without the
//! `fma` target feature becomes a libm call, hence the `Madd` switch.

use crate::activation::Activation;
use crate::model::Layer;

pub(crate) trait Madd {
    fn madd(a: f32, b: f32, c: f32) -> f32;
}

/// Fused multiply-add (only used inside `target_feature(enable = "fma")`).
pub(crate) struct Fused;
/// Separate multiply and add: the portable fallback.
pub(crate) struct Plain;

impl Madd for Fused {
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

impl Madd for Plain {
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// Outputs accumulated in registers at once: eight AVX2 registers, enough
/// independent FMA chains to cover the FMA latency (four were not).
const BLOCK: usize = 64;
const LANES: usize = 8;

/// `acc[..W] += x_i * W[i, o..o + W]` over all inputs i, acc starting at
/// the bias: every weight is loaded once and the accumulators never leave
/// registers.
#[inline(always)]
fn block<M: Madd, const W: usize>(layer: &Layer, x: &[f32], o: usize, out: &mut [f32]) {
    let n_out = layer.outputs;
    let mut acc = [0.0f32; W];
    acc.copy_from_slice(&layer.bias[o..o + W]);
    for (i, &xi) in x.iter().enumerate() {
        let w = &layer.weight[i * n_out + o..i * n_out + o + W];
        for l in 0..W {
            acc[l] = M::madd(xi, w[l], acc[l]);
        }
    }
    out[o..o + W].copy_from_slice(&acc);
}

/// The last `outputs - o` (< 8) outputs, e.g. a 6-state output layer: all
/// of them in one pass over the inputs, even and odd inputs in separate
/// accumulators, so no output is one long chain of dependent FMAs (that
/// alone was 30 us of the paper-size Phi).
#[inline(always)]
fn tail<M: Madd>(layer: &Layer, x: &[f32], o: usize, out: &mut [f32]) {
    let (n_out, t) = (layer.outputs, layer.outputs - o);
    let (mut even, mut odd) = ([0.0f32; LANES], [0.0f32; LANES]);
    let pairs = x.len() / 2;
    for p in 0..pairs {
        let (i, j) = (2 * p, 2 * p + 1);
        let (wi, wj) = (&layer.weight[i * n_out + o..i * n_out + n_out], &layer.weight[j * n_out + o..j * n_out + n_out]);
        for l in 0..t {
            even[l] = M::madd(x[i], wi[l], even[l]);
            odd[l] = M::madd(x[j], wj[l], odd[l]);
        }
    }
    if x.len() % 2 == 1 {
        let i = x.len() - 1;
        let wi = &layer.weight[i * n_out + o..i * n_out + n_out];
        for l in 0..t {
            even[l] = M::madd(x[i], wi[l], even[l]);
        }
    }
    for l in 0..t {
        out[o + l] = layer.bias[o + l] + even[l] + odd[l];
    }
}

/// `out = act(W^T x + b)`; `act = None` for the output layer.
#[inline(always)]
pub(crate) fn dense<M: Madd>(layer: &Layer, x: &[f32], out: &mut [f32], act: Option<Activation>) {
    let x = &x[..layer.inputs];
    let mut o = 0;
    while o + BLOCK <= layer.outputs {
        block::<M, BLOCK>(layer, x, o, out);
        o += BLOCK;
    }
    while o + LANES <= layer.outputs {
        block::<M, LANES>(layer, x, o, out);
        o += LANES;
    }
    if o < layer.outputs {
        tail::<M>(layer, x, o, out);
    }
    // The activation in its own pass over the output vector, where it
    // vectorises (tanh's division included).
    if let Some(a) = act {
        a.apply_slice(&mut out[..layer.outputs]);
    }
}

/// An instruction set the kernels are compiled for, chosen at run time.
/// Every x86-64 CPU with AVX-512 F and DQ also has AVX2 and FMA, so a
/// machine runs its best path and every one below it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Isa {
    /// x86-64 with AVX-512 F and DQ: the lanes kernel in 16 lanes and the
    /// row-major tiles of [`crate::dense512`]; one sample as [`Isa::Avx2Fma`].
    Avx512,
    /// x86-64 with AVX2 and FMA: 8 lanes, fused multiply-adds.
    Avx2Fma,
    /// Anything else (an ARM robot included): plain Rust the compiler
    /// vectorises for the target's baseline (SSE2, NEON), separate multiply and add.
    Portable,
}

impl Isa {
    /// Every path, best first.
    pub const ALL: [Isa; 3] = [Isa::Avx512, Isa::Avx2Fma, Isa::Portable];

    /// The best path this CPU runs. std caches the cpuid result, so this is
    /// cheap to call often.
    pub fn detect() -> Self {
        Self::ALL.into_iter().find(|isa| isa.supported()).unwrap_or(Isa::Portable)
    }

    /// Whether this CPU runs the path.
    pub fn supported(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            let avx2 = has!("avx2") && has!("fma");
            match self {
                Isa::Avx512 => avx2 && has!("avx512f") && has!("avx512dq"),
                Isa::Avx2Fma => avx2,
                Isa::Portable => true,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self == Isa::Portable
        }
    }

    /// This path where the CPU runs it, else the best one below it that it
    /// runs: a path asked for never executes instructions the CPU lacks.
    pub fn or_supported(self) -> Self {
        Self::ALL.into_iter().skip_while(|isa| *isa != self).find(|isa| isa.supported()).unwrap_or(Isa::Portable)
    }

    /// The paths this CPU runs, best first: what tests and benchmarks go through.
    pub fn available() -> impl Iterator<Item = Isa> {
        Self::ALL.into_iter().filter(|isa| isa.supported())
    }

    /// Rows per vector of the lanes kernel on this path (the one definition
    /// its `Simd` implementations take).
    pub const fn lanes(self) -> usize {
        match self {
            Isa::Avx512 => 16,
            Isa::Avx2Fma | Isa::Portable => 8,
        }
    }

    /// The name benchmarks, logs and `--isa` options use.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2Fma => "avx2",
            Isa::Portable => "portable",
        }
    }
}

impl std::fmt::Display for Isa {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Isa {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|isa| isa.name() == s).ok_or_else(|| format!("unknown ISA path {s:?} (one of avx512, avx2, portable)"))
    }
}
