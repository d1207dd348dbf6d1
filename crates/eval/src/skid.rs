//! `grip train skid`: a function encoder for the analytic skid-steer plant.
//! Each friction coefficient is one function of the encoder; transitions
//! start from random body velocities under random commands, with dt spread
//! around 0.1 s because ingest hands over real, jittered durations.

use crate::models::checkpoint;
use anyhow::{Context, Result};
use grip_fe::{Architecture, Checkpoint};
use grip_proto::msg::{CONTROL_DIM, STATE_DIM};
use grip_train::{FunctionData, Progress, TrainConfig};
use grip_world::{SkidParams, SkidSteer, VehicleState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// Settings of `grip train skid` ([`train`]); the defaults train the local
/// fleet's model.
#[derive(Clone, Debug)]
pub struct SkidOptions {
    /// Seed of the frictions, the transitions and the training. Default 0.
    pub seed: u64,
    /// Adam steps. Default 1,500.
    pub steps: usize,
    /// Training terrains, one friction each; `functions / 4 + 1` more
    /// validate. Default 48.
    pub functions: usize,
    /// Transitions per terrain. Default 400.
    pub points: usize,
    /// Number of basis functions k. Default 4.
    pub num_basis: usize,
    /// Width of the two hidden layers. Default 32.
    pub width: usize,
    /// Friction range of the training terrains.
    pub friction: (f64, f64),
}

impl Default for SkidOptions {
    fn default() -> Self {
        SkidOptions { seed: 0, steps: 1500, functions: 48, points: 400, num_basis: 4, width: 32, friction: (0.05, 1.0) }
    }
}

/// One terrain: `points` transitions at friction `mu`.
pub fn function(plant: &SkidSteer, mu: f64, points: usize, rng: &mut impl Rng) -> FunctionData {
    let mut f = FunctionData::new(format!("mu={mu:.3}"), STATE_DIM, CONTROL_DIM);
    let p = &plant.params;
    for _ in 0..points {
        let s = VehicleState {
            vx: rng.random_range(-0.5..p.max_speed),
            vy: rng.random_range(-0.3..0.3),
            wz: rng.random_range(-p.max_yaw_rate..p.max_yaw_rate),
            ..Default::default()
        };
        let (v, w) = (rng.random_range(-0.5..p.max_speed), rng.random_range(-p.max_yaw_rate..p.max_yaw_rate));
        let dt = rng.random_range(0.08..0.16);
        // From the origin at yaw 0 the world frame is the start's body frame.
        let n = plant.step(&s, v, w, mu, dt);
        let x = [0.0, 0.0, 0.0, s.vx as f32, s.vy as f32, s.wz as f32];
        let y = [n.x as f32, n.y as f32, n.yaw as f32, (n.vx - s.vx) as f32, (n.vy - s.vy) as f32, (n.wz - s.wz) as f32];
        f.push(&x, &[v as f32, w as f32], dt as f32, &y);
    }
    f
}

/// Frictions spread log-uniformly: ice matters as much as grass.
fn frictions(count: usize, range: (f64, f64), rng: &mut impl Rng) -> Vec<f64> {
    (0..count).map(|_| (rng.random_range(range.0.ln()..range.1.ln())).exp()).collect()
}

/// The ground-vehicle function encoder: k bases of two tanh layers over
/// the body-frame state and (v, w), plus an average function.
pub fn vehicle_architecture(num_basis: usize, width: usize) -> Architecture {
    Architecture::function_encoder(STATE_DIM, CONTROL_DIM, num_basis, &[width, width])
}

/// Trains the skid-steer function encoder on frictions drawn log-uniformly
/// from `opts.friction`; returns the checkpoint (dt 0.1 s) unsaved.
pub fn train(opts: &SkidOptions, progress: &mut dyn FnMut(&Progress)) -> Result<Checkpoint> {
    let plant = SkidSteer::new(SkidParams::default());
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let train: Vec<_> =
        frictions(opts.functions, opts.friction, &mut rng).into_iter().map(|mu| function(&plant, mu, opts.points, &mut rng)).collect();
    let validation: Vec<_> = frictions(opts.functions / 4 + 1, opts.friction, &mut rng)
        .into_iter()
        .map(|mu| function(&plant, mu, opts.points, &mut rng))
        .collect();
    let arch = vehicle_architecture(opts.num_basis, opts.width);
    let config = TrainConfig {
        seed: opts.seed,
        steps: opts.steps,
        learning_rate: 3e-3,
        functions_per_batch: 8,
        query_points: 200,
        validate_every: 100,
        ..TrainConfig::default()
    };
    let clock = Instant::now();
    let trained = grip_train::fe::train_function_encoder(&arch, &config, &train, &validation, progress)
        .context("training the skid-steer function encoder")?;
    let data = serde_json::json!({
        "generator": "grip_world::SkidSteer (default parameters)",
        "friction_range": [opts.friction.0, opts.friction.1],
        "functions": opts.functions,
        "points_per_function": opts.points,
        "dt_range": [0.08, 0.16],
        "seed": opts.seed,
    });
    checkpoint(&trained, clock.elapsed().as_secs_f64(), &config, 0.1, data)
}
