#![allow(clippy::unwrap_used)]

use crate::examples::{Disc, ReachAvoid, Unicycle};
use crate::{savitzky_golay, BatchDynamics, Cost, Mppi, MppiConfig, MppiError};

fn config(seed: u64) -> MppiConfig {
    MppiConfig {
        samples: 256,
        horizon: 30,
        dt: 0.1,
        lambda: 0.1,
        noise_sigma: vec![0.5, 1.0],
        control_min: vec![-1.0, -2.0],
        control_max: vec![1.5, 2.0],
        smoothing: true,
        seed,
    }
}

/// Closed loop on the unicycle itself; returns the visited states.
fn drive(mppi: &mut Mppi, cost: &ReachAvoid, x0: [f32; 3], steps: usize) -> Vec<[f32; 3]> {
    let mut x = x0;
    let mut path = vec![x];
    for _ in 0..steps {
        let command = mppi.plan(&x, &mut Unicycle, cost).unwrap().command.to_vec();
        let mut next = [0.0; 3];
        Unicycle.step(&x, &command, mppi.config().dt, &mut next).unwrap();
        x = next;
        path.push(x);
    }
    path
}

fn distance(p: &[f32; 3], q: [f32; 2]) -> f32 {
    (p[0] - q[0]).hypot(p[1] - q[1])
}

#[test]
fn reaches_the_goal() {
    let cost = ReachAvoid::new([3.0, 2.0]);
    let mut mppi = Mppi::new(config(1), 2).unwrap();
    let path = drive(&mut mppi, &cost, [0.0, 0.0, 0.0], 60);
    let closest = path.iter().map(|p| distance(p, cost.goal)).fold(f32::INFINITY, f32::min);
    assert!(closest < 0.15, "closest approach {closest}");
}

#[test]
fn goes_around_a_disc() {
    let mut cost = ReachAvoid::new([6.0, 0.0]);
    let disc = Disc { center: [3.0, 0.1], radius: 1.0 };
    cost.obstacles.push(disc);
    let mut mppi = Mppi::new(config(2), 2).unwrap();
    let path = drive(&mut mppi, &cost, [0.0, 0.0, 0.0], 100);
    let clearance = path.iter().map(|p| distance(p, disc.center)).fold(f32::INFINITY, f32::min);
    assert!(clearance > disc.radius, "entered the disc: clearance {clearance}");
    let end = distance(&path[path.len() - 1], cost.goal);
    assert!(end < 0.3, "ended {end} m from the goal");
}

/// Sum of squared step-to-step changes of the nominal controls.
fn jitter(u: &[f32], m: usize) -> f32 {
    u.windows(2 * m).step_by(m).map(|w| (0..m).map(|j| (w[m + j] - w[j]).powi(2)).sum::<f32>()).sum()
}

#[test]
fn smoothing_reduces_jitter() {
    let cost = ReachAvoid::new([3.0, 2.0]);
    for seed in 0..5 {
        let mut rough = 0.0;
        let mut smooth = 0.0;
        for (smoothing, out) in [(false, &mut rough), (true, &mut smooth)] {
            let mut cfg = config(seed);
            cfg.smoothing = smoothing;
            let mut mppi = Mppi::new(cfg, 2).unwrap();
            mppi.plan(&[0.0, 0.0, 0.0], &mut Unicycle, &cost).unwrap();
            *out = jitter(mppi.nominal_controls(), 2);
        }
        assert!(smooth < 0.5 * rough, "seed {seed}: jitter {smooth} smoothed vs {rough} raw");
    }
}

#[test]
fn warm_start_lowers_the_cost() {
    let cost = ReachAvoid::new([3.0, 2.0]);
    let x0 = [0.0, 0.0, 0.0];
    for seed in 0..5 {
        let mut warm = Mppi::new(config(seed), 2).unwrap();
        let first = warm.plan(&x0, &mut Unicycle, &cost).unwrap();
        let (first_cost, command) = (first.cost, first.command.to_vec());
        let mut x1 = [0.0; 3];
        Unicycle.step(&x0, &command, 0.1, &mut x1).unwrap();
        let warm_cost = warm.plan(&x1, &mut Unicycle, &cost).unwrap().cost;
        let cold_cost = Mppi::new(config(seed + 100), 2).unwrap().plan(&x1, &mut Unicycle, &cost).unwrap().cost;
        assert!(warm_cost < cold_cost, "seed {seed}: warm {warm_cost} vs cold {cold_cost}");
        assert!(warm_cost < first_cost, "seed {seed}: second call {warm_cost} vs first {first_cost}");
    }
}

#[test]
fn same_seed_same_plan_and_bounds_hold() {
    let cost = ReachAvoid::new([3.0, 2.0]);
    let run = |seed| {
        let mut mppi = Mppi::new(config(seed), 2).unwrap();
        mppi.plan(&[0.0, 0.0, 0.0], &mut Unicycle, &cost).unwrap();
        mppi.plan(&[0.1, 0.0, 0.0], &mut Unicycle, &cost).unwrap().controls.to_vec()
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7), run(8));
    let cfg = config(7);
    for u in run(7).chunks_exact(2) {
        for j in 0..2 {
            assert!(u[j] >= cfg.control_min[j] && u[j] <= cfg.control_max[j], "{u:?}");
        }
    }
}

/// The unicycle, except that speeds above `limit` give NaN states.
struct Fragile(f32);

impl BatchDynamics for Fragile {
    type Error = std::convert::Infallible;
    fn state_dim(&self) -> usize {
        3
    }
    fn control_dim(&self) -> usize {
        2
    }
    fn step(&mut self, states: &[f32], controls: &[f32], dt: f32, next: &mut [f32]) -> Result<(), Self::Error> {
        Unicycle.step(states, controls, dt, next)?;
        for (u, x) in controls.chunks_exact(2).zip(next.chunks_exact_mut(3)) {
            if u[0] > self.0 {
                x[0] = f32::NAN;
            }
        }
        Ok(())
    }
}

/// A cost that is NaN east of x = 0.5.
struct NanEast(ReachAvoid);

impl Cost for NanEast {
    fn stage(&self, state: &[f32], control: &[f32], t: usize) -> f32 {
        if state[0] > 0.5 {
            f32::NAN
        } else {
            self.0.stage(state, control, t)
        }
    }
    fn terminal(&self, state: &[f32]) -> f32 {
        self.0.terminal(state)
    }
}

#[test]
fn non_finite_rollouts_get_no_weight() {
    let cost = ReachAvoid::new([3.0, 0.0]);
    let mut mppi = Mppi::new(config(3), 2).unwrap();
    let plan = mppi.plan(&[0.0, 0.0, 0.0], &mut Fragile(0.8), &cost).unwrap();
    assert!(plan.finite_samples > 0 && plan.finite_samples < 256, "{} finite", plan.finite_samples);
    // The smoothed nominal may overshoot into the NaN region: then its cost
    // is +inf (never NaN) and its states hold the last finite one.
    assert!(!plan.cost.is_nan() && plan.states.iter().all(|v| v.is_finite()));
    assert!(plan.controls.iter().all(|v| v.is_finite()));

    let mut mppi = Mppi::new(config(3), 2).unwrap();
    let plan = mppi.plan(&[0.0, 0.0, 0.0], &mut Unicycle, &NanEast(cost.clone())).unwrap();
    assert!(plan.finite_samples < 256 && plan.command.iter().all(|v| v.is_finite()));

    let mut all_bad = config(3);
    all_bad.control_min[0] = 1.0;
    let mut mppi = Mppi::new(all_bad, 2).unwrap();
    assert!(matches!(mppi.plan(&[0.0, 0.0, 0.0], &mut Fragile(0.5), &cost), Err(MppiError::NoFiniteRollout(256))));
}

type Breaker<T> = fn(&mut T);

#[test]
fn invalid_configs_name_the_field() {
    let cases: [(&str, Breaker<MppiConfig>); 9] = [
        ("samples", |c| c.samples = 1),
        ("horizon", |c| c.horizon = 0),
        ("dt", |c| c.dt = 0.0),
        ("lambda", |c| c.lambda = f32::NAN),
        ("noise_sigma", |c| c.noise_sigma[1] = -1.0),
        ("noise_sigma", |c| c.noise_sigma.clear()),
        ("control_min", |c| c.control_min.push(0.0)),
        ("control_max", |c| c.control_max[0] = f32::INFINITY),
        ("control_min", |c| c.control_min[0] = 2.0),
    ];
    for (field, break_it) in cases {
        let mut cfg = config(0);
        break_it(&mut cfg);
        let err = cfg.validate().unwrap_err();
        assert_eq!(err.field, field, "{err}");
        assert!(Mppi::new(cfg, 2).unwrap_err().to_string().contains(field));
    }
    let err = Mppi::new(config(0), 3).unwrap_err();
    assert!(err.to_string().contains("noise_sigma"), "{err}");
}

#[test]
fn wrong_shapes_and_bad_states_are_refused() {
    let cost = ReachAvoid::new([1.0, 0.0]);
    let mut mppi = Mppi::new(config(0), 2).unwrap();
    assert!(matches!(mppi.plan(&[0.0, 0.0], &mut Unicycle, &cost), Err(MppiError::Shape { .. })));
    assert!(matches!(mppi.plan(&[f32::NAN, 0.0, 0.0], &mut Unicycle, &cost), Err(MppiError::NonFiniteState)));
}

#[test]
fn savitzky_golay_keeps_quadratics_and_damps_alternation() {
    let mut out = vec![0.0; 8];
    savitzky_golay(&[2.0; 8], 2, &mut out);
    assert!(out.iter().all(|v| (v - 2.0).abs() < 1e-6), "{out:?}");

    let quad: Vec<f32> = (0..10).map(|t| (t * t) as f32 - 3.0 * t as f32).collect();
    let mut out = vec![0.0; 10];
    savitzky_golay(&quad, 1, &mut out);
    for t in 2..8 {
        assert!((out[t] - quad[t]).abs() < 1e-4, "t {t}: {} vs {}", out[t], quad[t]);
    }

    let alt: Vec<f32> = (0..10).map(|t| if t % 2 == 0 { 1.0 } else { -1.0 }).collect();
    savitzky_golay(&alt, 1, &mut out);
    assert!(out[2..8].iter().all(|v| v.abs() < 0.4), "{out:?}");
}
