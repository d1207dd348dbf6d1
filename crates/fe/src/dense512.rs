//! The batched dense layer `out = act(x W + b)` in AVX-512, written for
//! the shapes of a basis MLP over many states: K and N of 6 to a few
//! hundred, thousands of rows.
//!
//! Register tiles of 6 rows x 64 outputs (24 accumulators, 4 weight
//! vectors, 1 broadcast: 29 of the 32 zmm registers; narrower panels take
//! taller tiles, down to 16 rows x 16 outputs) run over all of K at
//! once, so every accumulator is written exactly once, already through the
//! bias and the activation: no second pass over the output. Weights are
//! input-major (`w[k * n + o]`, as [`crate::Layer`] keeps them); each
//! 64-column panel is first copied contiguous and zero-padded (32 KiB for
//! a 128-wide layer), so it stays in L1 while the tiles walk down the rows.
//! Outputs that are not a multiple of 16 are masked stores, the last rows
//! narrower tiles.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use crate::activation::Activation;

/// 16-lane vectors per column panel (the widest register tile, 6 x 4).
const NV: usize = 4;

/// Whether the CPU runs this kernel (std caches the cpuid answer).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `out[r, :] = act(bias + x[r, :] W)` for `rows` rows; `x` is rows x i,
/// `w` i x o input-major, `out` rows x o. `None` when the CPU has no
/// AVX-512 (the caller falls back) or a slice is too short.
pub fn dense(rows: usize, i: usize, o: usize, x: &[f32], w: &[f32], bias: &[f32], act: Option<Activation>, out: &mut [f32]) -> Option<()> {
    if !available() || x.len() < rows * i || w.len() < i * o || bias.len() < o || out.len() < rows * o || i == 0 || o == 0 {
        return None;
    }
    #[cfg(target_arch = "x86_64")]
    // SAFETY: avx512f was detected above, and every slice was checked to
    // hold what the tiles read and write (rows x i, i x o, o, rows x o).
    unsafe {
        dense_avx512(rows, i, o, x, w, bias, act, out);
    }
    Some(())
}

/// The tanh of [`crate::activation::fast_tanh`] on 16 lanes: the same
/// clamp and the same 13/6 rational, with fused multiply-adds and a
/// refined reciprocal for the division (so it differs from the scalar
/// version in the last bits only).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) fn tanh16(x: __m512) -> __m512 {
    use crate::activation::{TANH_CLAMP as C, TANH_P, TANH_Q};
    let x = _mm512_min_ps(_mm512_max_ps(x, _mm512_set1_ps(-C)), _mm512_set1_ps(C));
    let x2 = _mm512_mul_ps(x, x);
    let horner = |c: &[f32]| c[1..].iter().fold(_mm512_set1_ps(c[0]), |acc, &k| _mm512_fmadd_ps(x2, acc, _mm512_set1_ps(k)));
    let p = _mm512_mul_ps(horner(&TANH_P), x);
    let q = horner(&TANH_Q);
    // p / q without the divider (one zmm division takes the divider ~10
    // cycles, longer than the rest of this function): the 14-bit reciprocal
    // estimate and one Newton step, r' = r (2 - q r), good to ~1 ulp.
    let r = _mm512_rcp14_ps(q);
    let r = _mm512_mul_ps(r, _mm512_fnmadd_ps(q, r, _mm512_set1_ps(2.0)));
    _mm512_mul_ps(p, r)
}

/// Lane mask for the 16 outputs from column `col` of a row of `o`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn lanes(o: usize, col: usize) -> __mmask16 {
    let left = o.saturating_sub(col).min(16);
    if left == 16 {
        0xffff
    } else {
        ((1u32 << left) - 1) as __mmask16
    }
}

#[cfg(target_arch = "x86_64")]
std::thread_local! {
    /// The weight panel being worked on, copied contiguous and zero-padded
    /// to whole vectors. Read in place, a 128-wide layer's 64-column panel
    /// sits at a 512-byte stride: half of L1's sets, 16 lines each for 12
    /// ways, so it would not stay in L1. Grown once, reused after.
    static PANEL: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dense_avx512(rows: usize, i: usize, o: usize, x: &[f32], w: &[f32], bias: &[f32], act: Option<Activation>, out: &mut [f32]) {
    PANEL.with_borrow_mut(|panel| {
        let vectors = o.div_ceil(16);
        let mut v0 = 0;
        while v0 < vectors {
            let nv = (vectors - v0).min(NV);
            let (col, width) = (v0 * 16, 16 * nv);
            panel.clear();
            panel.resize(i * width, 0.0);
            let take = width.min(o - col);
            for (k, dst) in panel.chunks_exact_mut(width).enumerate() {
                dst[..take].copy_from_slice(&w[k * o + col..k * o + col + take]);
            }
            let job = Panel { col, i, o, x, weights: &panel[..], bias, act };
            // SAFETY (all tile calls): the row ranges stay below rows; the
            // panel is i x 16 nv; columns from col are masked to o in bias
            // and out; all within what `dense` checked.
            unsafe {
                match nv {
                    4 => rows_of::<6, 4>(&job, rows, out),
                    3 => rows_of::<8, 3>(&job, rows, out),
                    2 => rows_of::<12, 2>(&job, rows, out),
                    _ => rows_of::<16, 1>(&job, rows, out),
                }
            }
            v0 += nv;
        }
    })
}

/// Every row of one column panel: whole `M`-row tiles, then one-row tiles
/// for the rest. Narrow panels take taller tiles, so every shape keeps
/// 16-24 independent accumulators, enough to hide the FMA latency on both
/// ports (the 128 -> 6 output layer over 3000 rows: 146 us as 6 x 1 tiles,
/// six chains; 106 us as 16 x 1).
///
/// # Safety
/// As [`tile`], for every row below `rows`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn rows_of<const M: usize, const V: usize>(job: &Panel<'_>, rows: usize, out: &mut [f32]) {
    let mut r = 0;
    while r + M <= rows {
        // SAFETY: rows r..r + M are below rows; the rest as the caller's.
        unsafe { tile::<M, V>(job, r, out) };
        r += M;
    }
    for r in r..rows {
        // SAFETY: row r is below rows.
        unsafe { tile::<1, V>(job, r, out) };
    }
}

/// One column panel of a layer: what every tile of it reads.
#[cfg(target_arch = "x86_64")]
struct Panel<'a> {
    /// First output column of the panel.
    col: usize,
    /// Inputs (K) and outputs (N) of the layer.
    i: usize,
    o: usize,
    /// The layer's input, rows x i.
    x: &'a [f32],
    /// This panel's weights, i x 16 V, zero-padded.
    weights: &'a [f32],
    bias: &'a [f32],
    act: Option<Activation>,
}

/// Rows `r0..r0 + M` and columns `col..col + 16 V` (masked to `o`).
///
/// # Safety
/// avx512f; `job.x` holds rows `r0..r0 + M` of `i` values,
/// `job.weights` is `i x 16 V`, `job.bias` has `o` values, `out` holds
/// rows `r0..r0 + M` of `o` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn tile<const M: usize, const V: usize>(job: &Panel<'_>, r0: usize, out: &mut [f32]) {
    let Panel { col, i, o, x, weights: panel, bias, act } = *job;
    let masks: [__mmask16; V] = std::array::from_fn(|v| lanes(o, col + 16 * v));
    let mut acc = [[_mm512_setzero_ps(); V]; M];
    let (xp, wp) = (x.as_ptr(), panel.as_ptr());
    for k in 0..i {
        // SAFETY: k < i: row k of the panel is 16 V values from 16 V k;
        // row r0 + m of x has index k below i.
        let b: [__m512; V] = std::array::from_fn(|v| unsafe { _mm512_loadu_ps(wp.add((k * V + v) * 16)) });
        for m in 0..M {
            let a = _mm512_set1_ps(unsafe { *xp.add((r0 + m) * i + k) });
            for v in 0..V {
                acc[m][v] = _mm512_fmadd_ps(a, b[v], acc[m][v]);
            }
        }
    }
    let bp = bias.as_ptr();
    // SAFETY: the bias has o values; masked lanes stop at o.
    let b: [__m512; V] = std::array::from_fn(|v| unsafe { _mm512_maskz_loadu_ps(masks[v], bp.add(col + 16 * v)) });
    let op = out.as_mut_ptr();
    for m in 0..M {
        for v in 0..V {
            let mut y = _mm512_add_ps(acc[m][v], b[v]);
            y = match act {
                Some(Activation::Tanh) => tanh16(y),
                Some(Activation::Relu) => _mm512_max_ps(y, _mm512_setzero_ps()),
                None => y,
            };
            // SAFETY: row r0 + m of out has o values; masked lanes stop at o.
            unsafe { _mm512_mask_storeu_ps(op.add((r0 + m) * o + col + 16 * v), masks[v], y) };
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::activation::fast_tanh;

    /// The scalar definition, in f64 accumulation.
    fn reference(rows: usize, i: usize, o: usize, x: &[f32], w: &[f32], bias: &[f32], act: Option<Activation>) -> Vec<f32> {
        let mut out = vec![0.0; rows * o];
        for r in 0..rows {
            for c in 0..o {
                let s = f64::from(bias[c]) + (0..i).map(|k| f64::from(x[r * i + k]) * f64::from(w[k * o + c])).sum::<f64>();
                out[r * o + c] = match act {
                    Some(a) => a.apply(s as f32),
                    None => s as f32,
                };
            }
        }
        out
    }

    fn values(n: usize, seed: u32) -> Vec<f32> {
        (0..n).map(|j| ((j as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) % 2001) as f32 / 1000.0 - 1.0).collect()
    }

    #[test]
    fn matches_the_scalar_layer_on_every_edge_shape() {
        if !available() {
            eprintln!("no AVX-512 here: nothing to compare");
            return;
        }
        // Rows around each tile height (6, 8, 12, 16 for 4, 3, 2, 1 vectors), outputs
        // around 16 and 64, and the basis shapes (8 -> 128 -> 128 -> 6).
        for (rows, i, o) in [
            (1, 8, 6),
            (5, 3, 17),
            (6, 8, 128),
            (7, 128, 128),
            (13, 128, 6),
            (40, 33, 80),
            (100, 16, 64),
            (33, 128, 6),
            (25, 20, 40),
            (26, 9, 32),
            (3000, 128, 128),
        ] {
            let (x, w, bias) = (values(rows * i, 1), values(i * o, 2), values(o, 3));
            for act in [None, Some(Activation::Tanh), Some(Activation::Relu)] {
                let mut out = vec![f32::NAN; rows * o + 5];
                dense(rows, i, o, &x, &w, &bias, act, &mut out).unwrap();
                let want = reference(rows, i, o, &x, &w, &bias, act);
                for (j, (got, want)) in out.iter().zip(&want).enumerate() {
                    let tol = 2e-5 * (1.0 + want.abs()) * (i as f32).sqrt();
                    assert!((got - want).abs() <= tol, "{rows}x{i}->{o} {act:?} [{j}]: {got} vs {want}");
                }
                assert!(out[rows * o..].iter().all(|v| v.is_nan()), "wrote past the end");
            }
        }
    }

    #[test]
    fn the_vector_tanh_is_the_scalar_one() {
        if !available() {
            return;
        }
        let xs: Vec<f32> = (-1200..1200).map(|j| j as f32 / 100.0).collect();
        for chunk in xs.chunks_exact(16) {
            let mut got = [0f32; 16];
            // SAFETY: avx512f is available; 16 values in and out.
            unsafe { _mm512_storeu_ps(got.as_mut_ptr(), tanh16(_mm512_loadu_ps(chunk.as_ptr()))) };
            for (g, x) in got.iter().zip(chunk) {
                // Fused and unfused rounding of the polynomials differ by a few ulp near +-1.
                assert!((g - fast_tanh(*x)).abs() <= 5e-7, "tanh({x}): {g} vs {}", fast_tanh(*x));
                assert!((f64::from(*g) - f64::from(*x).tanh()).abs() <= 5e-7, "tanh({x}): {g}");
            }
        }
    }

    #[test]
    fn short_slices_are_refused() {
        let (x, w, b) = (vec![0.0; 8], vec![0.0; 8 * 6], vec![0.0; 6]);
        let mut out = vec![0.0; 6];
        assert!(dense(2, 8, 6, &x, &w, &b, None, &mut out).is_none());
        assert!(dense(1, 8, 6, &x, &w[1..], &b, None, &mut out).is_none());
    }
}
