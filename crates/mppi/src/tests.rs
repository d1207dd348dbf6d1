#![allow(clippy::unwrap_used)]

use crate::examples::{Disc, ReachAvoid, Unicycle};
use crate::{savitzky_golay, BatchDynamics, Cost, Mppi, MppiConfig, MppiError};

fn config(seed: u64) -> MppiConfig {
    MppiConfig { seed, ..crate::examples::unicycle_config(256, 30) }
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

/// A unicycle on ground of unknown grip: row r's speed is scaled by
/// `gains[r % d]`, as `BatchDynamics` lays out d dynamics draws.
struct UncertainGrip {
    gains: Vec<f32>,
}

impl BatchDynamics for UncertainGrip {
    type Error = std::convert::Infallible;

    fn state_dim(&self) -> usize {
        3
    }
    fn control_dim(&self) -> usize {
        2
    }
    fn step(&mut self, states: &[f32], controls: &[f32], dt: f32, next: &mut [f32]) -> Result<(), Self::Error> {
        let d = self.gains.len();
        for (r, ((x, u), out)) in states.chunks_exact(3).zip(controls.chunks_exact(2)).zip(next.chunks_exact_mut(3)).enumerate() {
            let v = u[0] * self.gains[r % d];
            let (sin, cos) = x[2].sin_cos();
            out[0] = x[0] + v * cos * dt;
            out[1] = x[1] + v * sin * dt;
            out[2] = x[2] + u[1] * dt;
        }
        Ok(())
    }
}

/// The goal with a disc just past it, which a robot that overshoots hits.
fn goal_before_a_wall() -> ReachAvoid {
    let mut cost = ReachAvoid::new([2.0, 0.0]);
    cost.obstacles.push(Disc { center: [2.7, 0.0], radius: 0.4 });
    cost
}

/// Where the nominal plan ends (x, under draw 0) and its costs under
/// each draw, after a few iterations from rest 0.8 m before the goal
/// under `gains`.
fn plan_near_the_wall(cfg: MppiConfig, gains: Vec<f32>) -> (f32, Vec<f32>) {
    let cost = goal_before_a_wall();
    let mut mppi = Mppi::new(cfg, 2).unwrap();
    let mut dynamics = UncertainGrip { gains };
    let x0 = [1.2, 0.0, 0.0];
    for _ in 0..10 {
        mppi.plan(&x0, &mut dynamics, &cost).unwrap();
    }
    let plan = mppi.plan(&x0, &mut dynamics, &cost).unwrap();
    assert_eq!(plan.cost, plan.draw_costs[0]);
    (plan.states[plan.states.len() - 3], plan.draw_costs.to_vec())
}

#[test]
fn identical_draws_plan_as_one() {
    for seed in 0..3 {
        let (one, costs) = plan_near_the_wall(config(seed), vec![1.0]);
        assert_eq!(costs.len(), 1);
        for risk in [crate::Risk::Expected, crate::Risk::Cvar { tail: 0.3 }] {
            let cfg = MppiConfig { draws: 3, risk, ..config(seed) };
            let (three, costs) = plan_near_the_wall(cfg, vec![1.0; 3]);
            // The mean of three equal costs rounds, and ten iterations carry it on.
            assert!((one - three).abs() < 1e-2, "seed {seed}, {risk}: {one} vs {three}");
            assert_eq!(costs.len(), 3);
            assert!(costs.iter().all(|c| (c - costs[0]).abs() <= 1e-3 * costs[0].abs()), "{costs:?}");
        }
    }
}

/// Sure of the grip, the plan ends at the goal, 0.3 m before the wall;
/// unsure whether the ground carries the robot 60 % further, it stops
/// short, so that the far draw stays out of the wall too.
#[test]
fn a_planner_unsure_of_the_grip_stops_short_of_a_wall() {
    for seed in 0..5 {
        let (sure, _) = plan_near_the_wall(config(seed), vec![1.0]);
        assert!((sure - 2.0).abs() < 0.15, "seed {seed}: the sure plan ends at x = {sure}");
        // Where the same controls end on the ground that carries the robot 60 % further.
        let far = |x: f32| 1.2 + 1.6 * (x - 1.2);
        let wall = 2.7 - 0.4;
        // The mean guess, and grounds that carry the robot 60 % further or 40 % less far.
        let gains = vec![1.0, 1.6, 0.6];
        for risk in [crate::Risk::Expected, crate::Risk::Cvar { tail: 0.34 }] {
            let cfg = MppiConfig { draws: 3, risk, ..config(seed) };
            let (unsure, costs) = plan_near_the_wall(cfg, gains.clone());
            assert!(unsure < sure - 0.05, "seed {seed}, {risk}: the plan ends at x = {unsure} unsure vs {sure} sure");
            assert!(far(unsure) < wall, "seed {seed}, {risk}: on the far ground the unsure plan ends in the wall ({})", far(unsure));
            // The draws disagree on what the plan costs.
            assert!(costs[1] != costs[0] && costs.iter().all(|c| c.is_finite()), "{costs:?}");
        }
    }
}

#[test]
fn bad_draws_and_tails_are_refused() {
    for (cfg, field) in [
        (MppiConfig { draws: 0, ..config(0) }, "draws"),
        (MppiConfig { draws: 3, risk: crate::Risk::Cvar { tail: 0.0 }, ..config(0) }, "risk"),
        (MppiConfig { draws: 3, risk: crate::Risk::Cvar { tail: 1.5 }, ..config(0) }, "risk"),
        (MppiConfig { draws: 3, risk: crate::Risk::Cvar { tail: f32::NAN }, ..config(0) }, "risk"),
    ] {
        match Mppi::new(cfg, 2) {
            Err(MppiError::Config(e)) => assert_eq!(e.field, field),
            other => panic!("{field}: {other:?}"),
        }
    }
    assert_eq!(crate::Risk::Cvar { tail: 0.2 }.worst(5), 1);
    assert_eq!(crate::Risk::Cvar { tail: 0.25 }.worst(5), 2);
    assert_eq!(crate::Risk::Cvar { tail: 0.01 }.worst(5), 1);
    assert_eq!(crate::Risk::Expected.worst(5), 5);
}
