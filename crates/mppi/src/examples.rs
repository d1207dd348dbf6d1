//! Small analytic models for tests, benchmarks and documentation.

use crate::{BatchDynamics, Cost, MppiConfig};
use std::convert::Infallible;

/// Unicycle `[x, y, yaw]` driven by `[v, w]`, explicit Euler: the
/// differential-drive model of MPPI-Generic's CPU benchmark.
#[derive(Clone, Copy, Debug, Default)]
pub struct Unicycle;

impl BatchDynamics for Unicycle {
    type Error = Infallible;

    fn state_dim(&self) -> usize {
        3
    }
    fn control_dim(&self) -> usize {
        2
    }
    #[inline]
    fn step(&mut self, states: &[f32], controls: &[f32], dt: f32, next: &mut [f32]) -> Result<(), Infallible> {
        debug_assert!(states.len() / 3 == controls.len() / 2 && states.len() == next.len());
        for ((x, u), out) in states.chunks_exact(3).zip(controls.chunks_exact(2)).zip(next.chunks_exact_mut(3)) {
            let (sin, cos) = x[2].sin_cos();
            out[0] = x[0] + u[0] * cos * dt;
            out[1] = x[1] + u[0] * sin * dt;
            out[2] = x[2] + u[1] * dt;
        }
        Ok(())
    }
}

/// A disc to keep out of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disc {
    /// Centre, in the state's position coordinates.
    pub center: [f32; 2],
    /// Radius; a position strictly inside it collides.
    pub radius: f32,
}

/// Reach a point, stay out of discs: distance to the goal each step and at
/// the end, a large constant inside a disc, and a little control effort.
/// The state's first two entries are the position.
#[derive(Clone, Debug, PartialEq)]
pub struct ReachAvoid {
    /// Position to reach.
    pub goal: [f32; 2],
    /// Discs to keep out of.
    pub obstacles: Vec<Disc>,
    /// Weight of the distance to the goal in each stage cost (1 from `new`).
    pub goal_weight: f32,
    /// Weight of the distance to the goal at the end (10 from `new`).
    pub terminal_weight: f32,
    /// Added to a stage's cost inside a disc (1000 from `new`).
    pub collision_cost: f32,
    /// Weight of the control's squared norm in each stage cost (0.01 from `new`).
    pub control_weight: f32,
}

impl ReachAvoid {
    /// Reach `goal`, no obstacles, the weights above.
    pub fn new(goal: [f32; 2]) -> Self {
        ReachAvoid { goal, obstacles: Vec::new(), goal_weight: 1.0, terminal_weight: 10.0, collision_cost: 1000.0, control_weight: 0.01 }
    }

    // sqrt of squares, not hypot: libm's hypotf was a sixth of an iteration.
    fn distance(&self, state: &[f32]) -> f32 {
        ((state[0] - self.goal[0]).powi(2) + (state[1] - self.goal[1]).powi(2)).sqrt()
    }
}

impl Cost for ReachAvoid {
    #[inline]
    fn stage(&self, state: &[f32], control: &[f32], _t: usize) -> f32 {
        let hit = self.obstacles.iter().any(|o| (state[0] - o.center[0]).powi(2) + (state[1] - o.center[1]).powi(2) < o.radius * o.radius);
        let effort: f32 = control.iter().map(|u| u * u).sum();
        self.goal_weight * self.distance(state) + if hit { self.collision_cost } else { 0.0 } + self.control_weight * effort
    }

    #[inline]
    fn terminal(&self, state: &[f32]) -> f32 {
        self.terminal_weight * self.distance(state)
    }
}

/// Squared distance to a goal plus a little control effort, the terminal
/// state 10x: the cost of the MPPI benchmarks and of the comparison with
/// PyTorch and pytorch_mppi, simple enough to write the same in both.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadraticGoal {
    /// Position to reach.
    pub goal: [f32; 2],
}

impl QuadraticGoal {
    fn squared_distance(&self, state: &[f32]) -> f32 {
        (state[0] - self.goal[0]).powi(2) + (state[1] - self.goal[1]).powi(2)
    }
}

impl Cost for QuadraticGoal {
    #[inline]
    fn stage(&self, state: &[f32], control: &[f32], _t: usize) -> f32 {
        self.squared_distance(state) + 0.01 * control.iter().map(|u| u * u).sum::<f32>()
    }

    #[inline]
    fn terminal(&self, state: &[f32]) -> f32 {
        10.0 * self.squared_distance(state)
    }
}

/// The settings for [`Unicycle`] of this crate's tests and benchmarks:
/// [`benchmark_config`] with the unicycle's asymmetric speed range
/// (-1..1.5 m/s, +-2 rad/s).
pub fn unicycle_config(samples: usize, horizon: usize) -> MppiConfig {
    MppiConfig { control_min: vec![-1.0, -2.0], control_max: vec![1.5, 2.0], ..benchmark_config(samples, horizon) }
}

/// The MPPI settings of the benchmarks and of the peer comparison (the
/// planner's defaults for a 2-control robot): dt 0.1, lambda 0.1, noise
/// sigma (0.5, 1.0), controls within +-2, smoothing on, seed 0.
pub fn benchmark_config(samples: usize, horizon: usize) -> MppiConfig {
    MppiConfig {
        samples,
        horizon,
        dt: 0.1,
        lambda: 0.1,
        noise_sigma: vec![0.5, 1.0],
        control_min: vec![-2.0, -2.0],
        control_max: vec![2.0, 2.0],
        smoothing: true,
        seed: 0,
        draws: 1,
        risk: crate::Risk::Expected,
    }
}
