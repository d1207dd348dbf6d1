//! Savitzky-Golay smoothing along the horizon.

/// 5-point quadratic Savitzky-Golay weights (MPPI-Generic's control filter).
const SG5: [f32; 5] = [-3.0 / 35.0, 12.0 / 35.0, 17.0 / 35.0, 12.0 / 35.0, -3.0 / 35.0];

/// Smooths `input` (`steps` x `dim`, row-major) along its rows into `out`.
/// Rows beyond either end repeat the end row, so a constant sequence comes
/// out unchanged and short horizons need no special case.
pub fn savitzky_golay(input: &[f32], dim: usize, out: &mut [f32]) {
    let steps = input.len().checked_div(dim).unwrap_or(0);
    debug_assert_eq!(out.len(), input.len());
    for t in 0..steps {
        for j in 0..dim {
            let mut acc = 0.0;
            for (i, w) in SG5.iter().enumerate() {
                let s = (t + i).saturating_sub(2).min(steps - 1);
                acc += w * input[s * dim + j];
            }
            out[t * dim + j] = acc;
        }
    }
}
