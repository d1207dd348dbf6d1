//! The summary statistics every evaluation uses, defined once: a mean that
//! is NaN for no values, and two medians that differ on purpose: one over
//! every value (NaN sorts last, as `total_cmp` orders it), one over the
//! finite values only (a run that never got there does not count).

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
