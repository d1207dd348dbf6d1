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

const LANES: usize = 8;
const ROWS: usize = 4;

#[inline(always)]
fn dot_tail<M: Madd>(row: &[f32], x: &[f32], from: usize, mut acc: f32) -> f32 {
    for d in from..x.len() {
        acc = M::madd(row[d], x[d], acc);
    }
    acc
}

/// `out = act(W x + b)`; `act = None` for the output layer. Four rows at a
/// time share each load of `x`; eight lanes per row keep the FMA units busy.
#[inline(always)]
pub(crate) fn dense<M: Madd>(layer: &Layer, x: &[f32], out: &mut [f32], act: Option<Activation>) {
    let n_in = layer.inputs;
    let w = &layer.weight;
    let x = &x[..n_in];
    let full = n_in / LANES * LANES;
    let mut o = 0;
    while o + ROWS <= layer.outputs {
        let mut acc = [[0.0f32; LANES]; ROWS];
        let rows: [&[f32]; ROWS] = std::array::from_fn(|r| &w[(o + r) * n_in..(o + r + 1) * n_in]);
        let mut d = 0;
        while d < full {
            let xc = &x[d..d + LANES];
            for r in 0..ROWS {
                let wc = &rows[r][d..d + LANES];
                for l in 0..LANES {
                    acc[r][l] = M::madd(wc[l], xc[l], acc[r][l]);
                }
            }
            d += LANES;
        }
        for r in 0..ROWS {
            let s = acc[r].iter().sum::<f32>();
            let v = dot_tail::<M>(rows[r], x, full, s) + layer.bias[o + r];
            out[o + r] = act.map_or(v, |a| a.apply(v));
        }
        o += ROWS;
    }
    while o < layer.outputs {
        let row = &w[o * n_in..(o + 1) * n_in];
        let mut acc = [0.0f32; LANES];
        let mut d = 0;
        while d < full {
            for l in 0..LANES {
                acc[l] = M::madd(row[d + l], x[d + l], acc[l]);
            }
            d += LANES;
        }
        let v = dot_tail::<M>(row, x, full, acc.iter().sum::<f32>()) + layer.bias[o];
        out[o] = act.map_or(v, |a| a.apply(v));
        o += 1;
    }
}

/// Which kernel this CPU runs; detected once per workspace.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// x86-64 with AVX2 and FMA (checked at run time).
    Avx2Fma,
    /// Anything else: plain multiply and add.
    Portable,
}

impl Isa {
    /// std caches the cpuid result, so this is cheap to call often.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx2Fma;
            }
        }
        Isa::Portable
    }
}
