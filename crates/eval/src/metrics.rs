//! The metrics the evaluations report beyond plain statistics: how long a
//! method takes to come within a factor of a reference, and a terrain
//! visit's first-window error.

use crate::stats::mean;

/// Transitions in the "first 2 s" of a segment at the model's 0.1 s step.
pub const FIRST_WINDOW: usize = 20;

/// The mean one-step error over a terrain visit's first 2 s, from its
/// second transition on, and over the rest of the visit (NaN when there is
/// none). The first transition is the one whose label told the estimator
/// the terrain changed: it was predicted with the previous terrain's
/// coefficients before a seed could be asked for or an update made, so it
/// measures the old terrain, not what the robot knows about the new one.
/// Being one sample against nineteen, it would dominate the window (often
/// 0.1-0.7 against 1e-3 for a seeded robot's next ones) and make a seed's
/// gain depend on how the robot happened to cross the boundary.
pub fn visit_windows(errors: &[f64]) -> (f64, f64) {
    let after_label = errors.get(1..).unwrap_or_default();
    let split = after_label.len().min(FIRST_WINDOW);
    (mean(&after_label[..split]), mean(&after_label[split..]))
}

/// First t with mean(errors[t..t+w]) <= factor * mean(reference[t..t+w])
/// and the same over errors[t..] against reference[t..].
pub fn samples_to_reach(errors: &[f64], reference: &[f64], factor: f64, w: usize) -> Option<usize> {
    if errors.len() < w || reference.len() != errors.len() {
        return None;
    }
    (0..=errors.len() - w)
        .find(|&t| mean(&errors[t..t + w]) <= factor * mean(&reference[t..t + w]) && mean(&errors[t..]) <= factor * mean(&reference[t..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_to_reach_requires_staying_below() {
        let e = [5.0, 5.0, 1.0, 1.0, 9.0, 1.0, 1.0, 1.0, 1.0];
        let one = [1.0; 9];
        // t = 2 has a good window but the rest of the segment averages 2.1.
        assert_eq!(samples_to_reach(&e, &one, 1.0, 2), Some(5));
        assert_eq!(samples_to_reach(&e, &one, 2.2, 2), Some(2));
        assert_eq!(samples_to_reach(&e, &one, 10.0, 2), Some(0));
        assert_eq!(samples_to_reach(&e, &one, 0.5, 2), None);
        assert_eq!(samples_to_reach(&e[..1], &one[..1], 10.0, 2), None);
        // The reference moves with the phase: a stretch hard for both is fine.
        let reference = [5.0, 5.0, 1.0, 1.0, 9.0, 1.0, 1.0, 1.0, 1.0];
        assert_eq!(samples_to_reach(&e, &reference, 1.0, 2), Some(0));
    }
}
