//! The summary statistics every evaluation uses, defined once: a mean that
//! is NaN for no values, and two medians that differ on purpose: one over
//! every value (NaN sorts last, as `total_cmp` orders it), one over the
//! finite values only (a run that never got there does not count). The two
//! quantiles differ on purpose too: the stream and latency tables report
//! nearest-rank values (a value that occurred), the fleet evaluation's
//! intervals interpolate over the finite values.

/// Arithmetic mean; NaN for an empty slice.
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Median of every value, NaN included (sorted by `total_cmp`, so NaNs
/// sit above every number); NaN when empty.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Median of the finite values (NaN when there are none).
pub fn median_of_finite(v: impl IntoIterator<Item = f64>) -> f64 {
    median(v.into_iter().filter(|x| x.is_finite()).collect())
}

/// The p-quantile (0..=1) of `v` by nearest rank; NaN when empty.
pub fn quantile_nearest_rank(v: &[f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((p * (s.len() - 1) as f64).round() as usize).min(s.len() - 1)]
}

/// The `q` quantile of the finite values (linear interpolation between
/// neighbours; NaN if none).
pub fn quantile(values: impl IntoIterator<Item = f64>, q: f64) -> f64 {
    let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (i, frac) = (pos.floor() as usize, pos.fract());
    if i + 1 < v.len() {
        v[i] + frac * (v[i + 1] - v[i])
    } else {
        v[i]
    }
}

/// The 10th, 50th and 90th percentile of `v` (nearest rank).
pub fn p10_p50_p90_nearest_rank(v: &[f64]) -> [f64; 3] {
    [quantile_nearest_rank(v, 0.1), quantile_nearest_rank(v, 0.5), quantile_nearest_rank(v, 0.9)]
}

/// The 10th, 50th and 90th percentile of the finite values of `v`
/// (interpolated, [`quantile`]).
pub fn p10_p50_p90(v: &[f64]) -> [f64; 3] {
    [quantile(v.iter().copied(), 0.1), quantile(v.iter().copied(), 0.5), quantile(v.iter().copied(), 0.9)]
}

/// Mean, sample standard deviation, median of the finite values, min, max
/// and count of `v`, as the closed-loop summaries write them.
pub fn describe(v: &[f64]) -> serde_json::Value {
    let m = mean(v);
    let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64).sqrt();
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    serde_json::json!({ "mean": m, "std": sd, "median": median_of_finite(v.iter().copied()), "min": s.first(), "max": s.last(), "n": v.len() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_inputs_give_nan() {
        assert!(mean(&[]).is_nan());
        assert!(median(Vec::new()).is_nan());
        assert!(median_of_finite([f64::NAN, f64::INFINITY]).is_nan());
    }

    #[test]
    fn the_medians_differ_only_on_non_finite_values() {
        assert_eq!(mean(&[1.0, 2.0, 6.0]), 3.0);
        assert_eq!(median(vec![3.0, 1.0, 2.0, 10.0]), 2.5);
        assert_eq!(median_of_finite([3.0, f64::NAN, 1.0, 2.0]), 2.0);
        // Kept, the NaN is the largest value: the middle moves up.
        assert_eq!(median(vec![3.0, f64::NAN, 1.0]), 3.0);
    }
}
