//! `grip eval kstep`: k-step prediction as in the seed paper. In each
//! terrain's held-out test block, at random start times, every method
//! integrates `horizon` steps ahead with the recorded commands from the
//! recorded start state; the error accumulates over the horizon. FE-RLS and
//! MAML use what they have adapted from the block up to the start (they
//! stream it sample by sample, starting from zero at the block's start).
//!
//! With `--whole` the files are any recordings, seen in training or not:
//! each is streamed whole in time order (the adaptive methods carry what
//! they learnt across terrain switches, as on a robot), the starts of each
//! terrain are drawn over the whole file, every window lies inside one run
//! of its terrain, and the oracle is fitted per run.

use crate::models::ModelSet;
use crate::online::{Method, Online, OnlineConfig, PerMethod, METHODS};
use crate::stats::p10_p50_p90_nearest_rank;
use crate::stream::{oracle_per_run, runs_of, seed_dirs};
use crate::training::{by_terrain, row, test_start, Split};
use crate::write_atomic;
use anyhow::{ensure, Context, Result};
use grip_data::se2::{compose, wrap_angle};
use grip_fe::{BatchKernel, BatchWorkspace, Model, PhiWorkspace, TanhForm};
use grip_proto::msg::Transition;
use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::PathBuf;

/// Settings of `grip eval kstep` ([`run`]); saved in summary.json.
#[derive(Clone, Debug, Serialize)]
pub struct KstepOptions {
    /// Folder written by `grip train --data`: `split.json` and one
    /// `seed-<s>/` of models per training seed.
    pub models: PathBuf,
    /// Datasets to score: the ones the models were trained on (their
    /// held-out blocks), or with [`whole`](Self::whole) any recording.
    pub data: Vec<PathBuf>,
    /// Output folder for kstep.csv, summary.json and kstep.png.
    pub out: PathBuf,
    /// Random start times per terrain of each file (at least 1).
    pub starts: usize,
    /// Steps integrated ahead from each start (at least 1).
    pub horizon: usize,
    /// Starts lie at least this far (s) into the block, so the adaptive
    /// methods have seen some data.
    pub warmup_seconds: f64,
    /// Seed of the start-time draw; every model seed is scored at the same starts.
    pub seed: u64,
    /// Settings of the adaptive methods (RLS and online MAML).
    pub online: OnlineConfig,
    /// Roll every method out through the lanes kernel with the fast tanh
    /// (`TanhForm::Fast`), the planner's `--fast-tanh`: its accuracy effect.
    pub fast_tanh: bool,
    /// Whole files, any recording (no split.json needed), instead of the
    /// training run's held-out blocks.
    pub whole: bool,
}

/// One start of one seed on one terrain.
#[derive(Clone, Debug, Serialize)]
pub struct Start {
    /// The training seed whose models were rolled out.
    pub seed: u64,
    /// The function the start belongs to: `<file>:<terrain>` (the file's
    /// [`label_from`](grip_data::label_from), `unlabelled` without a terrain).
    pub function: String,
    /// Start time (s) after the first transition of the streamed block (or
    /// file, with `whole`).
    pub at: f64,
    /// Sum over the horizon of the mean squared state error, per method.
    pub accumulated: PerMethod<f64>,
    /// Position error (m) at the end of the horizon, per method.
    pub final_position: PerMethod<f64>,
}

/// Rolls `model` (coefficients `alpha`) over `window` from its first state;
/// with `fast_tanh`, each step is a one-row prediction of the lanes kernel
/// with the fast tanh instead of the training's.
fn rollout(model: &Model, alpha: &[f32], window: &[&Transition], fast_tanh: bool) -> Result<(f64, f64)> {
    let n = model.state_dim();
    let mut ws = PhiWorkspace::new(model);
    let mut lanes = fast_tanh.then(|| BatchWorkspace::with_kernel(model, 1, BatchKernel::Lanes).with_tanh(TanhForm::Fast));
    let (mut phi, mut inc) = (vec![0f32; n * model.num_basis()], vec![0f32; n]);
    let (mut pose, mut truth) = ([0f64; 3], [0f64; 3]);
    let mut v = [window[0].state[3], window[0].state[4], window[0].state[5]];
    let (mut accumulated, mut last) = (0.0, 0.0);
    for t in window {
        let x = [0.0, 0.0, 0.0, v[0] as f32, v[1] as f32, v[2] as f32];
        let u = [t.control[0] as f32, t.control[1] as f32];
        if let Some(lanes) = lanes.as_mut() {
            model.predict_batch(alpha, &x, &u, &[t.dt as f32], lanes, &mut inc)?;
        } else {
            model.predict_increment(alpha, &x, &u, t.dt as f32, &mut ws, &mut phi, &mut inc)?;
        }
        let d: Vec<f64> = inc.iter().map(|v| f64::from(*v)).collect();
        pose = compose(pose, [d[0], d[1], d[2]]);
        for i in 0..3 {
            v[i] += d[3 + i];
        }
        truth = compose(truth, [t.next[0], t.next[1], t.next[2]]);
        let err =
            [pose[0] - truth[0], pose[1] - truth[1], wrap_angle(pose[2] - truth[2]), v[0] - t.next[3], v[1] - t.next[4], v[2] - t.next[5]];
        accumulated += err.iter().map(|e| e * e).sum::<f64>() / 6.0;
        last = err[0].hypot(err[1]);
    }
    Ok((accumulated, last))
}

/// Transition i..i+len is one unbroken stretch of time.
fn contiguous(ts: &[&Transition], i: usize, len: usize) -> bool {
    (i..i + len - 1).all(|j| (ts[j].stamp + ts[j].dt - ts[j + 1].stamp).abs() < 1e-6)
}

/// `opts.starts` random starts for each terrain of `ts` (named
/// `label:terrain`), each at least the warm-up into `ts`, its window one
/// unbroken stretch inside one of `runs` (which cover `ts` in order; each
/// run has one terrain and its own oracle fit), scored while every method
/// streams `ts` from zero.
fn starts_for(
    set: &ModelSet,
    opts: &KstepOptions,
    seed: u64,
    label: &str,
    ts: &[&Transition],
    runs: &[(usize, usize)],
) -> Result<Vec<Start>> {
    let h = opts.horizon;
    let mean_dt = ts.iter().map(|t| t.dt).sum::<f64>() / ts.len().max(1) as f64;
    let warmup = (opts.warmup_seconds / mean_dt).ceil() as usize;
    // Each run's function name; starts are drawn per name, over all its runs.
    let names: Vec<String> = runs.iter().map(|&(a, _)| format!("{label}:{}", ts[a].terrain.as_deref().unwrap_or("unlabelled"))).collect();
    let mut distinct = names.clone();
    distinct.sort();
    distinct.dedup();
    // Transition indices of every start, in time order.
    let mut chosen: Vec<usize> = Vec::new();
    for name in &distinct {
        let valid: Vec<usize> = runs
            .iter()
            .zip(&names)
            .filter(|(_, n)| *n == name)
            .flat_map(|(&(a, b), _)| a.max(warmup)..b.saturating_sub(h))
            .filter(|&i| contiguous(ts, i, h))
            .collect();
        ensure!(
            valid.len() >= opts.starts,
            "{name}: only {} unbroken {h}-step windows after {} s of warm-up, need {}",
            valid.len(),
            opts.warmup_seconds,
            opts.starts
        );
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        chosen.extend(sample(&mut rng, valid.len(), opts.starts).into_iter().map(|i| valid[i]));
    }
    chosen.sort();

    let rows: Vec<_> = ts.iter().map(|t| row(t)).collect();
    let oracles = oracle_per_run(set, ts, runs)?;
    let mut methods = Online::new(set, &opts.online)?;
    let mut out = Vec::new();
    let mut next = chosen.iter().peekable();
    for (r, &(a, b)) in runs.iter().enumerate() {
        let oracle = &oracles[r];
        for (i, (x, u, dt, _, nx)) in rows.iter().enumerate().take(b).skip(a) {
            if next.peek() == Some(&&i) {
                next.next();
                let window = &ts[i..i + h];
                let maml = methods.maml_model()?;
                let p = PerMethod([
                    rollout(&set.fe.model, &methods.alpha(), window, opts.fast_tanh)?,
                    rollout(&set.fe.model, oracle, window, opts.fast_tanh)?,
                    rollout(&set.node.model, &[1.0], window, opts.fast_tanh)?,
                    rollout(&maml, &[1.0], window, opts.fast_tanh)?,
                ]);
                out.push(Start {
                    seed,
                    function: names[r].clone(),
                    at: ts[i].stamp - ts[0].stamp,
                    accumulated: p.map(|p| p.0),
                    final_position: p.map(|p| p.1),
                });
            }
            methods.step(x, u, *dt, nx, oracle)?;
        }
    }
    Ok(out)
}

/// One row of the k-step table: one function over all its starts and seeds.
#[derive(Debug, Serialize)]
pub struct KstepRow {
    /// The function, as in [`Start::function`].
    pub function: String,
    /// Starts scored, over all seeds.
    pub starts: usize,
    /// [p10, median, p90] over starts and seeds, per method.
    pub accumulated: PerMethod<[f64; 3]>,
    /// [p10, median, p90] of the position error (m) at the end of the
    /// horizon, per method.
    pub final_position: PerMethod<[f64; 3]>,
}

/// What [`run`] returns and writes as summary.json.
#[derive(Debug, Serialize)]
pub struct KstepSummary {
    /// The settings it ran with.
    pub options: KstepOptions,
    /// Method keys, in the order of every per-method array ([`METHODS`]).
    pub methods: [&'static str; 4],
    /// One row per function, in the order first scored.
    pub table: Vec<KstepRow>,
    /// Every start of every seed.
    pub starts: Vec<Start>,
}

const LABELS: [&str; 4] = ["FE + RLS", "batch FE oracle", "static neural ODE", "MAML (online)"];

/// Runs `grip eval kstep`: every seed's models over every file, then
/// kstep.csv, summary.json and kstep.png under `opts.out`. `progress` gets
/// one line per seed and function (or file, with `whole`).
pub fn run(opts: &KstepOptions, progress: &mut dyn FnMut(&str)) -> Result<KstepSummary> {
    ensure!(opts.starts >= 1 && opts.horizon >= 1, "--starts and --horizon must be at least 1");
    // Held-out blocks are named by the training run; whole files need no split.
    let split = if opts.whole { None } else { Some(Split::load(&opts.models)?) };
    let seeds = seed_dirs(&opts.models)?;
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let data: Vec<_> = opts.data.iter().map(|p| grip_data::read_dataset(p).map(|d| (p, d))).collect::<Result<_, _>>()?;
    let mut starts = Vec::new();
    for (seed, dir) in &seeds {
        let set = ModelSet::load(dir)?;
        for (path, ds) in &data {
            let label = grip_data::label_from(path);
            let Some(split) = &split else {
                progress(&format!("seed {seed}: {label} (whole)"));
                let ts: Vec<&Transition> = ds.transitions.iter().collect();
                ensure!(!ts.is_empty(), "{}: no transitions", path.display());
                starts.extend(starts_for(&set, opts, *seed, &label, &ts, &runs_of(&ts))?);
                continue;
            };
            for (terrain, ts) in by_terrain(&ds.transitions) {
                let name = format!("{label}:{}", terrain.as_deref().unwrap_or("unlabelled"));
                ensure!(
                    split.functions.iter().any(|f| f.name == name),
                    "{}: {name} is not in {}/split.json (for a recording the models were not trained on, use --whole)",
                    path.display(),
                    opts.models.display()
                );
                progress(&format!("seed {seed}: {name}"));
                let block = &ts[test_start(ts.len(), split.holdout)..];
                starts.extend(starts_for(&set, opts, *seed, &label, block, &[(0, block.len())])?);
            }
        }
    }
    let mut functions: Vec<String> = Vec::new();
    for s in &starts {
        if !functions.contains(&s.function) {
            functions.push(s.function.clone());
        }
    }
    let table = functions
        .iter()
        .map(|f| {
            let mine: Vec<&Start> = starts.iter().filter(|s| &s.function == f).collect();
            let col = |m: Method, pick: fn(&Start) -> PerMethod<f64>| {
                p10_p50_p90_nearest_rank(&mine.iter().map(|s| pick(s)[m]).collect::<Vec<_>>())
            };
            KstepRow {
                function: f.clone(),
                starts: mine.len(),
                accumulated: PerMethod::from_fn(|m| col(m, |s| s.accumulated)),
                final_position: PerMethod::from_fn(|m| col(m, |s| s.final_position)),
            }
        })
        .collect();
    let summary = KstepSummary { options: opts.clone(), methods: METHODS, table, starts };
    let mut csv = format!(
        "seed,function,start_s,{}\n",
        METHODS.iter().map(|m| format!("{m}_accumulated,{m}_final_position_m")).collect::<Vec<_>>().join(",")
    );
    for s in &summary.starts {
        let cells: Vec<String> = Method::ALL.map(|m| format!("{:.6e},{:.4}", s.accumulated[m], s.final_position[m])).to_vec();
        csv.push_str(&format!("{},{},{:.2},{}\n", s.seed, s.function, s.at, cells.join(",")));
    }
    write_atomic(&opts.out.join("kstep.csv"), csv.as_bytes())?;
    write_atomic(&opts.out.join("summary.json"), &serde_json::to_vec_pretty(&summary)?)?;
    // "file:terrain", or the file alone when its name already says the terrain.
    let categories: Vec<String> = summary
        .table
        .iter()
        .map(|r| match r.function.split_once(':') {
            Some((file, terrain)) if file.ends_with(terrain) => file.to_owned(),
            _ => r.function.clone(),
        })
        .collect();
    let values: Vec<Vec<[f64; 3]>> = summary.table.iter().map(|r| r.accumulated.0.to_vec()).collect();
    let title =
        format!("{}-step error from {} random starts per terrain (dot: median, bar: 10th-90th percentile)", opts.horizon, opts.starts);
    crate::plot::intervals::interval_chart_png(
        &opts.out.join("kstep.png"),
        &crate::plot::intervals::IntervalChart {
            title: &title,
            y_label: "accumulated MSE over the horizon",
            categories: &categories,
            methods: &LABELS,
            values: &values,
        },
    )?;
    Ok(summary)
}
