//! `grip train --data a.mcap b.mcap ...`: the function encoder (and the
//! static NODE and MAML baselines, parameter-matched) from robot logs. Each
//! terrain of each file (the file's label, or each labelled segment) is one
//! function of the encoder.
//!
//! The split is by time, never by shuffled neighbours (consecutive
//! transitions are nearly equal): the last `holdout` of each function's
//! transitions is the test block the evaluations stream; of the rest, every
//! `val_every`-th block of `block_seconds` validates.

use crate::models::ModelSet;
use anyhow::{ensure, Context, Result};
use grip_fe::{Architecture, Integrator};
use grip_proto::msg::{Transition, CONTROL_DIM, STATE_DIM};
use grip_train::{FunctionData, Progress, TrainConfig};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Name of the [`Split`] record [`train`] writes next to the seed folders.
pub const SPLIT_FILE: &str = "split.json";

/// Settings of `grip train --data` ([`train`]).
#[derive(Clone, Debug, Serialize)]
pub struct DataTrainOptions {
    /// Datasets from `grip data import`; each terrain of each file is one function.
    pub data: Vec<PathBuf>,
    /// Output folder: split.json and `seed-<s>/{fe,node,maml}`.
    pub out: PathBuf,
    /// Number of seeds, each training its own three models.
    pub seeds: usize,
    /// The first seed (seeds `first_seed..first_seed + seeds`).
    pub first_seed: u64,
    /// Number of basis functions k.
    pub num_basis: usize,
    /// Width of the two hidden layers.
    pub width: usize,
    /// How each MLP's dx/dt is integrated over a step, for all three models.
    pub integrator: Integrator,
    /// The FE's bases share one hidden trunk, each with its own linear head.
    pub shared_trunk: bool,
    /// Adam steps per model.
    pub steps: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Fraction in (0, 1) of each function's transitions, at its end, held
    /// out as the test block the evaluations stream.
    pub holdout: f64,
    /// Length (s) of the time blocks the rest is cut into for validation.
    pub block_seconds: f64,
    /// Every this-many-th block (at least 2) validates; the others train.
    pub val_every: usize,
    /// Functions with fewer training transitions are left out (and said so).
    pub min_transitions: usize,
}

/// One function: a (file, terrain) pair, and where its blocks lie.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FunctionSplit {
    /// `<file>:<terrain>`: the file's [`grip_data::label_from`], `unlabelled` without a terrain.
    pub name: String,
    /// The dataset's path, as given to `--data`.
    pub file: String,
    /// The terrain label; None for transitions without one.
    pub terrain: Option<String>,
    /// Transitions in the training blocks.
    pub train: usize,
    /// Transitions in the validation blocks.
    pub validation: usize,
    /// Transitions in the held-out test block.
    pub test: usize,
    /// Stamps of the first and last test transition.
    pub test_span: (f64, f64),
}

/// How a training run split its data ([`SPLIT_FILE`]): what the evaluations
/// read to find the held-out test blocks again.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// Fraction of each function's transitions held out at its end.
    pub holdout: f64,
    /// Length (s) of the validation time blocks.
    pub block_seconds: f64,
    /// Every this-many-th block validated.
    pub val_every: usize,
    /// Transition step (s) the datasets were built at, the same for all.
    pub dt: f64,
    /// Every function, those left out of training for too few transitions too.
    pub functions: Vec<FunctionSplit>,
}

impl Split {
    /// Reads `models/split.json`, as written by `grip train --data`.
    pub fn load(models: &Path) -> Result<Split> {
        let path = models.join(SPLIT_FILE);
        let text =
            std::fs::read_to_string(&path).with_context(|| format!("reading {} (written by `grip train --data`)", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }

    /// The test block of `file`'s function for `terrain`.
    pub fn function(&self, file: &str, terrain: Option<&str>) -> Option<&FunctionSplit> {
        self.functions.iter().find(|f| f.file == file && f.terrain.as_deref() == terrain)
    }
}

/// Model state, control, dt and increment of a transition, as f32.
pub fn row(t: &Transition) -> ([f32; STATE_DIM], [f32; CONTROL_DIM], f32, [f32; STATE_DIM], [f32; STATE_DIM]) {
    let (mut x, mut u, mut y, mut next) = ([0f32; STATE_DIM], [0f32; CONTROL_DIM], [0f32; STATE_DIM], [0f32; STATE_DIM]);
    for i in 0..STATE_DIM {
        x[i] = t.state[i] as f32;
        next[i] = t.next[i] as f32;
        y[i] = (t.next[i] - t.state[i]) as f32;
    }
    for i in 0..CONTROL_DIM {
        u[i] = t.control[i] as f32;
    }
    (x, u, t.dt as f32, y, next)
}

/// Transitions of one file grouped by terrain label, in time order.
pub fn by_terrain(transitions: &[Transition]) -> BTreeMap<Option<String>, Vec<&Transition>> {
    let mut groups: BTreeMap<Option<String>, Vec<&Transition>> = BTreeMap::new();
    for t in transitions {
        groups.entry(t.terrain.clone()).or_default().push(t);
    }
    groups
}

/// The test block: the last `holdout` of a function's transitions.
pub fn test_start(len: usize, holdout: f64) -> usize {
    len - ((len as f64 * holdout).round() as usize).min(len)
}

/// Train / validation / test functions and the split record.
pub fn split(opts: &DataTrainOptions) -> Result<(Vec<FunctionData>, Vec<FunctionData>, Split)> {
    let mut split =
        Split { holdout: opts.holdout, block_seconds: opts.block_seconds, val_every: opts.val_every, dt: 0.0, functions: vec![] };
    let (mut train, mut validation) = (Vec::new(), Vec::new());
    for path in &opts.data {
        let ds = grip_data::read_dataset(path)?;
        if split.dt == 0.0 {
            split.dt = ds.meta.builder.dt;
        }
        ensure!(
            (ds.meta.builder.dt - split.dt).abs() < 1e-9,
            "{} was built at dt {} s, the others at {} s: re-import with the same --dt",
            path.display(),
            ds.meta.builder.dt,
            split.dt
        );
        let file = path.display().to_string();
        for (terrain, ts) in by_terrain(&ds.transitions) {
            let name = format!("{}:{}", grip_data::label_from(path), terrain.as_deref().unwrap_or("unlabelled"));
            let cut = test_start(ts.len(), opts.holdout);
            let (mut tr, mut va) = (FunctionData::new(&name, STATE_DIM, CONTROL_DIM), FunctionData::new(&name, STATE_DIM, CONTROL_DIM));
            let t0 = ts.first().map_or(0.0, |t| t.stamp);
            for t in &ts[..cut] {
                let (x, u, dt, y, _) = row(t);
                let block = ((t.stamp - t0) / opts.block_seconds).floor() as usize;
                let f = if block % opts.val_every == opts.val_every - 1 { &mut va } else { &mut tr };
                f.push(&x, &u, dt, &y);
            }
            let test = &ts[cut..];
            let span = (test.first().map_or(f64::NAN, |t| t.stamp), test.last().map_or(f64::NAN, |t| t.stamp));
            split.functions.push(FunctionSplit {
                name: name.clone(),
                file: file.clone(),
                terrain: terrain.clone(),
                train: tr.len(),
                validation: va.len(),
                test: test.len(),
                test_span: span,
            });
            if tr.len() < opts.min_transitions {
                eprintln!("note: {name} has {} training transitions (< {}): not used for training", tr.len(), opts.min_transitions);
                continue;
            }
            train.push(tr);
            if !va.is_empty() {
                validation.push(va);
            }
        }
    }
    ensure!(train.len() >= 2, "need at least two terrains with data to train a function encoder, found {}", train.len());
    Ok((train, validation, split))
}

/// Trains every seed into `out/seed-<s>/{fe,node,maml}` and writes `out/split.json`.
pub fn train(opts: &DataTrainOptions, progress: &mut dyn FnMut(u64, &Progress)) -> Result<Vec<ModelSet>> {
    ensure!(!opts.data.is_empty(), "--data needs at least one dataset");
    ensure!(opts.holdout > 0.0 && opts.holdout < 1.0, "--holdout must be in (0, 1)");
    ensure!(opts.block_seconds > 0.0 && opts.val_every >= 2, "--block-seconds must be > 0 and --val-every >= 2");
    let (train, validation, split) = split(opts)?;
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let arch = Architecture {
        integrator: opts.integrator,
        shared_trunk: opts.shared_trunk,
        ..crate::skid::vehicle_architecture(opts.num_basis, opts.width)
    };
    let mut sets = Vec::new();
    for s in 0..opts.seeds {
        let seed = opts.first_seed + s as u64;
        let config = TrainConfig {
            seed,
            steps: opts.steps,
            learning_rate: opts.learning_rate,
            functions_per_batch: train.len().min(8),
            query_points: 200,
            validate_every: 100,
            ..TrainConfig::default()
        };
        let data = serde_json::json!({
            "generator": "robot logs (grip data import)",
            "files": opts.data,
            "functions": split.functions.iter().map(|f| &f.name).collect::<Vec<_>>(),
            "split": { "holdout": opts.holdout, "block_seconds": opts.block_seconds, "val_every": opts.val_every },
            "seed": seed,
        });
        let set = crate::models::train_all(&arch, &config, &train, &validation, split.dt, data, &mut |p| progress(seed, p))?;
        set.save(&opts.out.join(format!("seed-{seed}")))?;
        sets.push(set);
    }
    let text = serde_json::to_string_pretty(&split)?;
    crate::write_atomic(&opts.out.join(SPLIT_FILE), text.as_bytes())?;
    Ok(sets)
}
