//! Van der Pol data: dx1 = x2, dx2 = mu (1 - x1^2) x2 - x1. Each mu is one
//! function of the encoder; targets are exact one-step increments (RK4 with
//! fine substeps), so the only error left is the models'.

use grip_train::FunctionData;
use rand::Rng;

/// States are drawn from this box, which holds the limit cycles of every mu
/// the evaluation uses (|x1| <= ~2.1, |x2| <= ~5 at mu = 2.8).
pub const STATE_BOX: [(f32, f32); 2] = [(-3.0, 3.0), (-6.0, 6.0)];

fn field(x: [f64; 2], mu: f64) -> [f64; 2] {
    [x[1], mu * (1.0 - x[0] * x[0]) * x[1] - x[0]]
}

/// x(t + dt) by RK4 with 20 substeps.
pub fn flow(x: [f64; 2], mu: f64, dt: f64) -> [f64; 2] {
    const SUB: usize = 20;
    let h = dt / SUB as f64;
    let mut s = x;
    for _ in 0..SUB {
        let add = |a: [f64; 2], k: [f64; 2], c: f64| [a[0] + c * k[0], a[1] + c * k[1]];
        let k1 = field(s, mu);
        let k2 = field(add(s, k1, h / 2.0), mu);
        let k3 = field(add(s, k2, h / 2.0), mu);
        let k4 = field(add(s, k3, h), mu);
        s = [s[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]), s[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])];
    }
    s
}

/// `points` transitions of one mu from states uniform in [`STATE_BOX`].
pub fn function(mu: f64, points: usize, dt: f64, rng: &mut impl Rng) -> FunctionData {
    let mut f = FunctionData::new(format!("mu={mu:.3}"), 2, 0);
    for _ in 0..points {
        let x = [rng.random_range(STATE_BOX[0].0..STATE_BOX[0].1), rng.random_range(STATE_BOX[1].0..STATE_BOX[1].1)];
        let next = flow([f64::from(x[0]), f64::from(x[1])], mu, dt);
        let y = [(next[0] - f64::from(x[0])) as f32, (next[1] - f64::from(x[1])) as f32];
        f.push(&x, &[], dt as f32, &y);
    }
    f
}

/// `count` functions with mu uniform in `range`.
pub fn functions(count: usize, range: (f64, f64), points: usize, dt: f64, rng: &mut impl Rng) -> Vec<FunctionData> {
    (0..count).map(|_| function(rng.random_range(range.0..range.1), points, dt, rng)).collect()
}

/// One streamed sample of the test trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamSample {
    /// mu in effect for this step.
    pub mu: f64,
    /// Index of the segment (into the `mus` of [`switching_trajectory`]).
    pub segment: usize,
    /// State (x1, x2) before the step.
    pub x: [f32; 2],
    /// State one step `dt` later, by [`flow`].
    pub next: [f32; 2],
}

/// A trajectory that keeps its state across switches of mu: segment s runs
/// `steps` samples at `mus[s]`.
pub fn switching_trajectory(mus: &[f64], steps: usize, dt: f64, start: [f64; 2]) -> Vec<StreamSample> {
    let mut x = start;
    let mut out = Vec::with_capacity(mus.len() * steps);
    for (segment, &mu) in mus.iter().enumerate() {
        for _ in 0..steps {
            let next = flow(x, mu, dt);
            out.push(StreamSample { mu, segment, x: [x[0] as f32, x[1] as f32], next: [next[0] as f32, next[1] as f32] });
            x = next;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flow_matches_small_step_euler_and_stays_on_cycle() {
        // A tiny step agrees with the vector field.
        let x = [0.5, -1.0];
        let n = flow(x, 1.5, 1e-4);
        let f = field(x, 1.5);
        assert!(((n[0] - x[0]) / 1e-4 - f[0]).abs() < 1e-3 && ((n[1] - x[1]) / 1e-4 - f[1]).abs() < 1e-3);
        // The out-of-range mu's limit cycle stays inside the sampling box.
        let traj = switching_trajectory(&[2.8], 400, 0.1, [1.0, 0.0]);
        for s in &traj[100..] {
            assert!(s.x[0].abs() < STATE_BOX[0].1 && s.x[1].abs() < STATE_BOX[1].1, "{s:?}");
        }
    }
}
