//! `grip eval vdp`: the seed paper's Van der Pol experiment. Train FE, NODE
//! and MAML on mu in [0.5, 2.5], then stream one trajectory whose mu
//! switches (default 1.0 -> 2.8 -> 0.7, the middle one outside the training
//! range), one sample per step at dt = 0.1. Every method predicts x_{t+1}
//! before it sees it, then updates.

use crate::models::ModelSet;
use crate::online::{self, Method, Online, OnlineConfig, PerMethod};
use crate::stats::mean;
use crate::vdp;
use anyhow::{ensure, Context, Result};
use grip_fe::Architecture;
use grip_train::{Progress, TrainConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::PathBuf;

pub use crate::online::METHODS;
/// Window for "within 1.5x of the oracle" (samples, 2 s at dt = 0.1).
pub const WINDOW: usize = 20;
/// "Within 1.5x of the oracle".
pub const ORACLE_FACTOR: f64 = 1.5;

#[derive(Clone, Debug, Serialize)]
pub struct VdpOptions {
    pub quick: bool,
    pub seeds: usize,
    pub first_seed: u64,
    pub out: PathBuf,
    /// Load `DIR/seed-<s>/{fe,node,maml}` instead of training.
    pub models: Option<PathBuf>,
    pub mus: Vec<f64>,
    pub segment_steps: usize,
    pub dt: f64,
    pub forgetting: f64,
    pub maml_buffer: usize,
    pub oracle_points: usize,
    pub steps: Option<usize>,
    pub learning_rate: Option<f64>,
    /// RLS innovation gate probability; None turns the gate off.
    pub gate_probability: Option<f64>,
    /// Multiplies the manifest's residual variance to give the RLS noise R.
    pub noise_scale: f64,
}

impl VdpOptions {
    pub fn new(quick: bool, out: PathBuf) -> Self {
        VdpOptions {
            quick,
            seeds: 1,
            first_seed: 0,
            out,
            models: None,
            mus: vec![1.0, 2.8, 0.7],
            segment_steps: 200,
            dt: 0.1,
            forgetting: 0.95,
            maml_buffer: 50,
            oracle_points: 100,
            steps: None,
            learning_rate: None,
            gate_probability: Some(0.999),
            noise_scale: 1.0,
        }
    }

    pub fn validate(&self) -> Result<()> {
        ensure!(self.seeds >= 1, "--seeds must be at least 1");
        ensure!(!self.mus.is_empty() && self.mus.iter().all(|m| m.is_finite() && *m > 0.0), "--mus must be positive numbers");
        ensure!(self.segment_steps >= 2 * WINDOW, "--segment-steps must be at least {}", 2 * WINDOW);
        ensure!(self.dt.is_finite() && self.dt > 0.0, "--dt must be positive");
        ensure!(self.forgetting > 0.0 && self.forgetting <= 1.0, "--forgetting must be in (0, 1]");
        ensure!(self.maml_buffer >= 1, "--maml-buffer must be at least 1");
        ensure!(self.oracle_points >= 1, "--oracle-points must be at least 1");
        Ok(())
    }
}

/// Model and training sizes: the paper's, or a small set that trains in
/// about a minute on two cores and still separates the methods.
pub fn sizes(quick: bool, seed: u64) -> (Architecture, TrainConfig, usize, usize) {
    let mut config = TrainConfig { seed, ..TrainConfig::default() };
    let (k, width, functions, points) = if quick {
        config.steps = 1500;
        config.learning_rate = 3e-3;
        config.functions_per_batch = 8;
        config.query_points = 100;
        config.validate_every = 100;
        (4, 32, 64, 400)
    } else {
        (8, 128, 400, 1200)
    };
    let arch = Architecture { average_function: false, ..Architecture::function_encoder(2, 0, k, &[width, width]) };
    (arch, config, functions, points)
}

#[derive(Clone, Debug, Serialize)]
pub struct SegmentResult {
    pub segment: usize,
    pub mu: f64,
    pub in_training_range: bool,
    pub mse: f64,
    /// First sample t of the segment at which the method's MSE is within
    /// 1.5x of the oracle's on the same samples, both over the next WINDOW
    /// samples and over the rest of the segment (reached, and stays there on
    /// average; comparing on the same states cancels the phase of the
    /// cycle). None if never.
    pub samples_to_oracle: Option<usize>,
}

#[derive(Clone, Debug, Serialize)]
pub struct MethodResult {
    pub method: String,
    pub segments: Vec<SegmentResult>,
    pub mean_step_micros: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct SeedResult {
    pub seed: u64,
    pub fe_model_id: String,
    pub methods: PerMethod<MethodResult>,
    /// The FE-RLS estimator's counters at the end of the stream.
    pub rls_stats: grip_rls::RlsStats,
    /// `errors[method][t]`: squared prediction error (mean over state dims).
    #[serde(skip)]
    pub errors: PerMethod<Vec<f64>>,
    #[serde(skip)]
    pub stream: Vec<vdp::StreamSample>,
}

/// What the run reports while it works.
#[derive(Debug)]
pub enum Event<'a> {
    Training { seed: u64, progress: &'a Progress },
    Streaming { seed: u64, step: usize, total: usize },
}

pub const TRAINING_RANGE: (f64, f64) = (0.5, 2.5);

fn models_for_seed(opts: &VdpOptions, seed: u64, report: &mut dyn FnMut(Event<'_>)) -> Result<ModelSet> {
    let dir = opts.out.join("models").join(format!("seed-{seed}"));
    if let Some(from) = &opts.models {
        return ModelSet::load(&from.join(format!("seed-{seed}")));
    }
    let (arch, mut config, functions, points) = sizes(opts.quick, seed);
    config.steps = opts.steps.unwrap_or(config.steps);
    config.learning_rate = opts.learning_rate.unwrap_or(config.learning_rate);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let train = vdp::functions(functions, TRAINING_RANGE, points, opts.dt, &mut rng);
    let validation = vdp::functions(16, TRAINING_RANGE, points, opts.dt, &mut rng);
    let data = serde_json::json!({
        "generator": "van der pol", "mu_range": TRAINING_RANGE, "functions": functions,
        "points_per_function": points, "validation_functions": 16, "dt": opts.dt,
        "state_box": vdp::STATE_BOX, "seed": seed,
    });
    let set = crate::models::train_all(&arch, &config, &train, &validation, opts.dt, data, &mut |p| {
        report(Event::Training { seed, progress: p })
    })?;
    set.save(&dir)?;
    Ok(set)
}

/// Per-sample squared errors of every method on the switching stream.
fn stream(opts: &VdpOptions, seed: u64, set: &ModelSet, report: &mut dyn FnMut(Event<'_>)) -> Result<SeedResult> {
    let traj = vdp::switching_trajectory(&opts.mus, opts.segment_steps, opts.dt, [1.0, 0.0]);
    let dt = opts.dt as f32;

    // Oracle: batch least squares on oracle_points of each segment's function.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0ac1e);
    let mut oracle_alpha = Vec::new();
    for &mu in &opts.mus {
        let f = vdp::function(mu, opts.oracle_points, opts.dt, &mut rng);
        oracle_alpha.push(online::oracle_alpha(&set.fe, (0..f.len()).map(|r| f.row(r)))?);
    }
    let config = OnlineConfig {
        forgetting: opts.forgetting,
        gate_probability: opts.gate_probability,
        noise_scale: opts.noise_scale,
        maml_buffer: opts.maml_buffer,
    };
    let mut methods = Online::new(set, &config)?;
    let mut errors = PerMethod::from_fn(|_| Vec::with_capacity(traj.len()));
    for (t, s) in traj.iter().enumerate() {
        let e = methods.step(&s.x, &[], dt, &s.next, &oracle_alpha[s.segment])?;
        for (m, v) in e.iter() {
            errors[m].push(*v);
        }
        report(Event::Streaming { seed, step: t + 1, total: traj.len() });
    }
    let micros = methods.micros;
    let seg_len = opts.segment_steps;
    let results = PerMethod::from_fn(|m| MethodResult {
        method: m.key().to_string(),
        mean_step_micros: micros[m] / traj.len() as f64,
        segments: opts
            .mus
            .iter()
            .enumerate()
            .map(|(s, &mu)| {
                let range = s * seg_len..(s + 1) * seg_len;
                let e = &errors[m][range.clone()];
                SegmentResult {
                    segment: s,
                    mu,
                    in_training_range: (TRAINING_RANGE.0..=TRAINING_RANGE.1).contains(&mu),
                    mse: mean(e),
                    samples_to_oracle: samples_to_reach(e, &errors[Method::Oracle][range], ORACLE_FACTOR, WINDOW),
                }
            })
            .collect(),
    });
    Ok(SeedResult { seed, fe_model_id: set.fe.id().to_string(), methods: results, rls_stats: *methods.rls().stats(), errors, stream: traj })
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

/// Trains (or loads) and streams every seed.
pub fn run(opts: &VdpOptions, report: &mut dyn FnMut(Event<'_>)) -> Result<Vec<SeedResult>> {
    opts.validate()?;
    let mut results = Vec::new();
    for s in 0..opts.seeds {
        let seed = opts.first_seed + s as u64;
        let set = models_for_seed(opts, seed, report).with_context(|| format!("seed {seed}"))?;
        results.push(stream(opts, seed, &set, report)?);
    }
    Ok(results)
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
