//! `grip eval vdp`: the seed paper's Van der Pol experiment. Train FE, NODE
//! and MAML on mu in [0.5, 2.5], then stream one trajectory whose mu
//! switches (default 1.0 -> 2.8 -> 0.7, the middle one outside the training
//! range), one sample per step at dt = 0.1. Every method predicts x_{t+1}
//! before it sees it, then updates.

pub mod report;
pub mod system;

use crate::metrics::samples_to_reach;
use crate::models::ModelSet;
use crate::online::{self, Method, Online, OnlineConfig, PerMethod};
use crate::stats::mean;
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

/// Settings of `grip eval vdp` ([`run`]); saved in summary.json. Start from
/// [`VdpOptions::new`].
#[derive(Clone, Debug, Serialize)]
pub struct VdpOptions {
    /// Small models and short training (about a minute per seed on two
    /// cores) instead of the paper's sizes; see [`sizes`].
    pub quick: bool,
    /// Number of seeds (at least 1), each with its own models. Default 1.
    pub seeds: usize,
    /// The first seed (seeds `first_seed..first_seed + seeds`). Default 0.
    pub first_seed: u64,
    /// Output folder: summary.json, error_over_time.{csv,png}, and
    /// `models/seed-<s>/` for the models it trains.
    pub out: PathBuf,
    /// Load `DIR/seed-<s>/{fe,node,maml}` instead of training.
    pub models: Option<PathBuf>,
    /// mu of each segment of the test stream (positive). Default 1.0, 2.8, 0.7.
    pub mus: Vec<f64>,
    /// Samples per segment, at least 2 x [`WINDOW`]. Default 200.
    pub segment_steps: usize,
    /// Sample step (s) of the training data and the stream. Default 0.1.
    pub dt: f64,
    /// RLS forgetting factor gamma in (0, 1]. Default 0.95.
    pub forgetting: f64,
    /// Recent samples MAML adapts on before each prediction. Default 50.
    pub maml_buffer: usize,
    /// Transitions per segment's mu, drawn from [`system::STATE_BOX`], that
    /// the batch oracle is fitted on. Default 100.
    pub oracle_points: usize,
    /// Overrides the training steps (quick: 1,500; paper: 10,000).
    pub steps: Option<usize>,
    /// Overrides the Adam learning rate (quick: 3e-3; paper: 1e-3).
    pub learning_rate: Option<f64>,
    /// RLS innovation gate probability; None turns the gate off.
    pub gate_probability: Option<f64>,
    /// Multiplies the manifest's residual variance to give the RLS noise R.
    pub noise_scale: f64,
}

impl VdpOptions {
    /// The defaults listed on each field (gate probability 0.999, noise
    /// scale 1), writing to `out`, with the paper's sizes or `quick` ones.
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

    /// Rejects settings the run cannot use (no seeds, a non-positive mu,
    /// segments shorter than 2 x [`WINDOW`], gamma outside (0, 1], ...),
    /// naming the command-line option.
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

/// One method on one segment of one seed's stream.
#[derive(Clone, Debug, Serialize)]
pub struct SegmentResult {
    /// Index of the segment in [`VdpOptions::mus`].
    pub segment: usize,
    /// The segment's mu.
    pub mu: f64,
    /// Whether mu lies in [`TRAINING_RANGE`].
    pub in_training_range: bool,
    /// Mean squared one-step error over the segment.
    pub mse: f64,
    /// First sample t of the segment at which the method's MSE is within
    /// 1.5x of the oracle's on the same samples, both over the next WINDOW
    /// samples and over the rest of the segment (reached, and stays there on
    /// average; comparing on the same states cancels the phase of the
    /// cycle). None if never.
    pub samples_to_oracle: Option<usize>,
}

/// One method over one seed's stream.
#[derive(Clone, Debug, Serialize)]
pub struct MethodResult {
    /// The method's key ([`METHODS`]).
    pub method: String,
    /// One result per segment, in stream order.
    pub segments: Vec<SegmentResult>,
    /// Mean wall time (us) per sample of the method's predict and learn.
    pub mean_step_micros: f64,
}

/// Everything one seed's stream produced.
#[derive(Clone, Debug, Serialize)]
pub struct SeedResult {
    /// The seed: its models were trained with it (or loaded from
    /// `seed-<s>/`), and it draws the oracle's points.
    pub seed: u64,
    /// Model id of the seed's function-encoder checkpoint.
    pub fe_model_id: String,
    /// Per-method results.
    pub methods: PerMethod<MethodResult>,
    /// The FE-RLS estimator's counters at the end of the stream.
    pub rls_stats: grip_rls::RlsStats,
    /// `errors[method][t]`: squared prediction error (mean over state dims).
    #[serde(skip)]
    pub errors: PerMethod<Vec<f64>>,
    /// The test trajectory, sample by sample, as streamed.
    #[serde(skip)]
    pub stream: Vec<system::StreamSample>,
}

/// What the run reports while it works.
#[derive(Debug)]
pub enum Event<'a> {
    /// A training step of one of the seed's three models.
    Training {
        /// The seed being trained.
        seed: u64,
        /// Which model, its step, loss and any validation.
        progress: &'a Progress,
    },
    /// A sample of the seed's test stream done.
    Streaming {
        /// The seed being streamed.
        seed: u64,
        /// Samples done so far (1 to `total`).
        step: usize,
        /// Samples in the stream.
        total: usize,
    },
}

/// The range of mu the models are trained on; segments outside it test
/// extrapolation.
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
    let train = system::functions(functions, TRAINING_RANGE, points, opts.dt, &mut rng);
    let validation = system::functions(16, TRAINING_RANGE, points, opts.dt, &mut rng);
    let data = serde_json::json!({
        "generator": "van der pol", "mu_range": TRAINING_RANGE, "functions": functions,
        "points_per_function": points, "validation_functions": 16, "dt": opts.dt,
        "state_box": system::STATE_BOX, "seed": seed,
    });
    let set = crate::models::train_all(&arch, &config, &train, &validation, opts.dt, data, &mut |p| {
        report(Event::Training { seed, progress: p })
    })?;
    set.save(&dir)?;
    Ok(set)
}

/// Per-sample squared errors of every method on the switching stream.
fn stream(opts: &VdpOptions, seed: u64, set: &ModelSet, report: &mut dyn FnMut(Event<'_>)) -> Result<SeedResult> {
    let traj = system::switching_trajectory(&opts.mus, opts.segment_steps, opts.dt, [1.0, 0.0]);
    let dt = opts.dt as f32;

    // Oracle: batch least squares on oracle_points of each segment's function.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0ac1e);
    let mut oracle_alpha = Vec::new();
    for &mu in &opts.mus {
        let f = system::function(mu, opts.oracle_points, opts.dt, &mut rng);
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
