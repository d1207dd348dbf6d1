//! Hidden-layer activations shared by training and inference.
//!
//! `tanh` is a rational approximation (the 13/6 minimax form used by Eigen's
//! `generic_fast_tanh_float`, max error ~1e-7 on f32): libm `tanhf` costs ~10x
//! the GEMM it follows on this hardware, and both the autodiff training pass
//! and the fast inference path call this one function, so they agree exactly.

use serde::{Deserialize, Serialize};

/// Activation applied after every hidden layer (never after the output layer).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `max(x, 0)`.
    Relu,
    /// tanh, as the rational approximation [`fast_tanh`].
    Tanh,
}

impl Activation {
    /// The activation of one value.
    #[inline(always)]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Relu => x.max(0.0),
            Activation::Tanh => fast_tanh(x),
        }
    }

    /// Derivative expressed through the activation's output `y = f(x)`.
    #[inline(always)]
    pub fn derivative_from_output(self, y: f32) -> f32 {
        match self {
            Activation::Relu => {
                if y > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Activation::Tanh => 1.0 - y * y,
        }
    }

    /// Inlined so it vectorises with the caller's target features.
    #[inline(always)]
    pub fn apply_slice(self, xs: &mut [f32]) {
        match self {
            Activation::Relu => xs.iter_mut().for_each(|x| *x = x.max(0.0)),
            Activation::Tanh => xs.iter_mut().for_each(|x| *x = fast_tanh(*x)),
        }
    }
}

/// `v[r, :] = act(v[r, :] + bias)` in place over rows of `bias.len()`: the
/// fused epilogue of a batched hidden layer, AVX2+FMA when the CPU has it.
pub fn bias_act_in_place(values: &mut [f32], bias: &[f32], act: Activation) {
    #[cfg(target_arch = "x86_64")]
    if crate::kernel::Isa::detect() != crate::kernel::Isa::Portable {
        // SAFETY: avx2 and fma were detected at run time.
        unsafe { bias_act_avx2(values, bias, act) };
        return;
    }
    bias_act_generic(values, bias, act)
}

#[inline(always)]
fn bias_act_generic(values: &mut [f32], bias: &[f32], act: Activation) {
    for row in values.chunks_exact_mut(bias.len().max(1)) {
        match act {
            Activation::Relu => row.iter_mut().zip(bias).for_each(|(v, b)| *v = (*v + b).max(0.0)),
            Activation::Tanh => row.iter_mut().zip(bias).for_each(|(v, b)| *v = fast_tanh(*v + b)),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn bias_act_avx2(values: &mut [f32], bias: &[f32], act: Activation) {
    bias_act_generic(values, bias, act)
}

/// The training's tanh, `x P(x^2) / Q(x^2)` on |x| <= [`TANH_CLAMP`]
/// (beyond it the f32 result rounds to +-1): the one definition every
/// kernel's tanh evaluates. Coefficients highest power first.
pub(crate) const TANH_CLAMP: f32 = 7.905_311;
#[allow(clippy::excessive_precision)] // the published coefficients, verbatim
pub(crate) const TANH_P: [f32; 7] =
    [-2.760_768_5e-16, 2.000_187_9e-13, -8.604_672e-11, 5.122_297e-8, 1.485_722_4e-5, 6.372_619_3e-4, 4.893_524_6e-3];
#[allow(clippy::excessive_precision)]
pub(crate) const TANH_Q: [f32; 4] = [1.198_258_4e-6, 1.185_347_1e-4, 2.268_434_6e-3, 4.893_525e-3];

/// Branch-free rational tanh; vectorises under autovectorisation.
#[inline(always)]
pub fn fast_tanh(x: f32) -> f32 {
    let x = x.clamp(-TANH_CLAMP, TANH_CLAMP);
    let x2 = x * x;
    let horner = |c: &[f32]| c[1..].iter().fold(c[0], |acc, &k| x2 * acc + k);
    x * horner(&TANH_P) / horner(&TANH_Q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_tanh_matches_libm() {
        let mut worst = 0.0f32;
        for i in -20_000..=20_000 {
            let x = i as f32 * 1e-3;
            worst = worst.max((fast_tanh(x) - x.tanh()).abs());
        }
        assert!(worst < 5e-7, "max abs error {worst}");
        assert_eq!(fast_tanh(100.0), 1.0);
        assert_eq!(fast_tanh(-100.0), -1.0);
        assert_eq!(fast_tanh(0.0), 0.0);
    }

    #[test]
    fn relu_and_derivatives() {
        assert_eq!(Activation::Relu.apply(-2.0), 0.0);
        assert_eq!(Activation::Relu.apply(3.0), 3.0);
        assert_eq!(Activation::Relu.derivative_from_output(0.0), 0.0);
        let y = Activation::Tanh.apply(0.3);
        assert!((Activation::Tanh.derivative_from_output(y) - (1.0 - 0.3f32.tanh().powi(2))).abs() < 1e-6);
    }
}
