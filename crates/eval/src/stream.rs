//! `grip eval stream`: one-step prediction error over a robot log while
//! FE-RLS (from zero), MAML (online), the static NODE and the batch-FE
//! oracle see it sample by sample, as in the seed paper.
//!
//! By default each terrain's held-out test block (see [`crate::training`])
//! is streamed on its own, every method starting fresh; `--whole` streams
//! whole files in time order instead, and the oracle refits per terrain
//! label, so each terrain switch shows how fast FE-RLS recovers.

use crate::metrics::samples_to_reach;
use crate::models::ModelSet;
use crate::online::{self, Method, Online, OnlineConfig, PerMethod, METHODS};
use crate::plot::{line_chart_png, LineChart, Series};
use crate::stats::{mean, median};
use crate::training::{by_terrain, row, test_start, Split};
use crate::write_atomic;
use anyhow::{ensure, Context, Result};
use grip_proto::msg::Transition;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Settings of `grip eval stream` ([`run`]); saved in summary.json.
#[derive(Clone, Debug, Serialize)]
pub struct LogEvalOptions {
    /// Folder written by `grip train --data`: `split.json` and `seed-<s>/`.
    pub models: PathBuf,
    /// Datasets to stream: the ones the models were trained on (their
    /// held-out blocks), or with [`whole`](Self::whole) any recording.
    pub data: Vec<PathBuf>,
    /// Output folder for summary.json, errors.csv and one PNG per stream.
    pub out: PathBuf,
    /// Stream whole files in time order, the oracle refitted per terrain
    /// run, instead of each terrain's held-out block (no split.json needed).
    pub whole: bool,
    /// Settings of the adaptive methods (RLS and online MAML).
    pub online: OnlineConfig,
    /// Window (s) over which "within 1.5x of the oracle" is judged.
    pub window_seconds: f64,
    /// "Reached the oracle" means a mean error within this factor (at least
    /// 1) of the oracle's, over the window and the rest of the stretch.
    pub factor: f64,
}

/// The seed folders under `models`, in seed order.
pub fn seed_dirs(models: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let mut seeds = Vec::new();
    for entry in std::fs::read_dir(models).with_context(|| format!("reading {}", models.display()))? {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(s) = name.strip_prefix("seed-").and_then(|s| s.parse::<u64>().ok()) {
            seeds.push((s, entry.path()));
        }
    }
    seeds.sort();
    ensure!(!seeds.is_empty(), "{} has no seed-<n> folders (train with `grip train --data`)", models.display());
    Ok(seeds)
}

/// One streamed stretch: a test block, or one terrain run of a whole file.
#[derive(Clone, Debug, Serialize)]
pub struct Segment {
    /// The training seed whose models were streamed.
    pub seed: u64,
    /// The stream's name: the file's label, with `:<terrain>` for a held-out block.
    pub file: String,
    /// The stretch's terrain label; None for unlabelled transitions.
    pub terrain: Option<String>,
    /// Seconds from the start of the stream to this stretch.
    pub starts_at: f64,
    /// Transitions in the stretch.
    pub samples: usize,
    /// Duration of the stretch (s): the sum of its transitions' dt.
    pub seconds: f64,
    /// Mean squared one-step error per method.
    pub mse: PerMethod<f64>,
    /// The FE with alpha = 0 (average function only): what adaptation starts from.
    pub mse_alpha_zero: f64,
    /// Seconds of data until the method is within `factor` of the oracle
    /// (over the next window and the rest of the stretch); None: never.
    pub seconds_to_oracle: PerMethod<Option<f64>>,
    /// Whether this stretch follows a terrain switch (whole-file mode).
    pub after_switch: bool,
}

/// Per-sample errors of one stream, for the CSV and the plot.
#[derive(Clone, Debug)]
pub struct Trace {
    /// The training seed whose models were streamed.
    pub seed: u64,
    /// The stream's name, as in [`Segment::file`].
    pub name: String,
    /// Each sample's time (s) since the stream's first transition.
    pub time: Vec<f64>,
    /// Each sample's terrain label.
    pub terrain: Vec<Option<String>>,
    /// Each sample's squared one-step error (mean over the state), per method.
    pub errors: PerMethod<Vec<f64>>,
    /// Each sample's error of the FE with alpha = 0 (its average function alone).
    pub alpha_zero: Vec<f64>,
}

/// Streams `ts` through fresh predictors; `segments` splits it into runs
/// with their own oracle fit.
fn stream(
    set: &ModelSet,
    opts: &LogEvalOptions,
    seed: u64,
    name: &str,
    ts: &[&Transition],
    runs: &[(usize, usize)],
) -> Result<(Trace, Vec<Segment>)> {
    let oracle = oracle_per_run(set, ts, runs)?;
    let mut methods = Online::new(set, &opts.online)?;
    let mut trace = Trace { seed, name: name.to_owned(), time: vec![], terrain: vec![], errors: Default::default(), alpha_zero: vec![] };
    let t0 = ts.first().map_or(0.0, |t| t.stamp);
    for (r, &(a, b)) in runs.iter().enumerate() {
        for t in &ts[a..b] {
            let (x, u, dt, _, next) = row(t);
            let e = methods.step(&x, &u, dt, &next, &oracle[r])?;
            for (m, v) in e.iter() {
                trace.errors[m].push(*v);
            }
            trace.alpha_zero.push(methods.average_only_error);
            trace.time.push(t.stamp - t0);
            trace.terrain.push(t.terrain.clone());
        }
    }
    let mut segments = Vec::new();
    for (r, &(a, b)) in runs.iter().enumerate() {
        let dts: Vec<f64> = ts[a..b].iter().map(|t| t.dt).collect();
        let seconds: f64 = dts.iter().sum();
        let window = ((opts.window_seconds / (seconds / dts.len() as f64)).round() as usize).max(1);
        let reference = &trace.errors[Method::Oracle][a..b];
        // A fold from +0: `sum` of no values is -0.0, which printed as "-0.0 s".
        let reach = |m: Method| {
            samples_to_reach(&trace.errors[m][a..b], reference, opts.factor, window).map(|i| dts[..i].iter().fold(0.0, |s, d| s + d))
        };
        segments.push(Segment {
            seed,
            file: name.to_owned(),
            terrain: ts[a].terrain.clone(),
            starts_at: ts[a].stamp - t0,
            samples: b - a,
            seconds,
            mse: PerMethod::from_fn(|m| mean(&trace.errors[m][a..b])),
            mse_alpha_zero: mean(&trace.alpha_zero[a..b]),
            seconds_to_oracle: PerMethod::from_fn(|m| if m == Method::Oracle { Some(0.0) } else { reach(m) }),
            after_switch: r > 0,
        });
    }
    Ok((trace, segments))
}

/// The oracle's coefficients for each run `a..b` of `ts`: its own batch fit.
pub(crate) fn oracle_per_run(set: &ModelSet, ts: &[&Transition], runs: &[(usize, usize)]) -> Result<Vec<Vec<f32>>> {
    runs.iter()
        .map(|&(a, b)| {
            let rows: Vec<_> = ts[a..b].iter().map(|t| row(t)).collect();
            online::oracle_alpha(&set.fe, rows.iter().map(|(x, u, dt, y, _)| (&x[..], &u[..], *dt, &y[..])))
        })
        .collect()
}

/// Maximal runs of equal terrain labels.
pub(crate) fn runs_of(ts: &[&Transition]) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut start = 0;
    for i in 1..=ts.len() {
        if i == ts.len() || ts[i].terrain != ts[start].terrain {
            runs.push((start, i));
            start = i;
        }
    }
    runs
}

/// What [`run`] returns and writes as summary.json.
#[derive(Debug, Serialize)]
pub struct StreamSummary {
    /// The settings it ran with.
    pub options: LogEvalOptions,
    /// Every streamed stretch of every seed.
    pub segments: Vec<Segment>,
    /// Median over seeds, per (file, terrain, stretch).
    pub table: Vec<TableRow>,
}

/// One row of `grip eval stream`'s table: one stretch, medians over seeds.
#[derive(Debug, Serialize)]
pub struct TableRow {
    /// The stream's name, as in [`Segment::file`].
    pub file: String,
    /// The stretch's terrain label.
    pub terrain: Option<String>,
    /// Seconds from the start of the stream to the stretch.
    pub starts_at: f64,
    /// Duration of the stretch (s).
    pub seconds: f64,
    /// Median over seeds of the mean squared one-step error, per method.
    pub mse: PerMethod<f64>,
    /// Median over seeds of the alpha = 0 FE's mean squared error.
    pub mse_alpha_zero: f64,
    /// Median over seeds; None when a seed never reached the oracle.
    pub fe_rls_seconds_to_oracle: Option<f64>,
    /// MAML's, likewise: median over seeds, None when a seed never reached it.
    pub maml_seconds_to_oracle: Option<f64>,
    /// FE-RLS's median MSE over the static NODE's (below 1: FE-RLS is better).
    pub fe_rls_over_node: f64,
    /// Seeds in the medians.
    pub seeds: usize,
}

fn table(segments: &[Segment]) -> Vec<TableRow> {
    let mut rows: Vec<TableRow> = Vec::new();
    let keys: Vec<(String, Option<String>, u64)> = {
        let mut k: Vec<_> = segments.iter().map(|s| (s.file.clone(), s.terrain.clone(), (s.starts_at * 1000.0) as u64)).collect();
        k.dedup();
        k.sort();
        k.dedup();
        k
    };
    for (file, terrain, at) in keys {
        let group: Vec<&Segment> =
            segments.iter().filter(|s| s.file == file && s.terrain == terrain && (s.starts_at * 1000.0) as u64 == at).collect();
        let reach = |m: Method| -> Option<f64> {
            let v: Option<Vec<f64>> = group.iter().map(|s| s.seconds_to_oracle[m]).collect();
            v.map(median)
        };
        let mse = PerMethod::from_fn(|m| median(group.iter().map(|s| s.mse[m]).collect()));
        rows.push(TableRow {
            file,
            terrain,
            starts_at: at as f64 / 1000.0,
            seconds: group[0].seconds,
            mse,
            mse_alpha_zero: median(group.iter().map(|s| s.mse_alpha_zero).collect()),
            fe_rls_seconds_to_oracle: reach(Method::FeRls),
            maml_seconds_to_oracle: reach(Method::Maml),
            fe_rls_over_node: mse[Method::FeRls] / mse[Method::Node],
            seeds: group.len(),
        });
    }
    rows.sort_by(|a, b| (a.file.as_str(), a.starts_at).partial_cmp(&(b.file.as_str(), b.starts_at)).unwrap_or(std::cmp::Ordering::Equal));
    rows
}

/// Runs the evaluation and writes summary.json, errors.csv and one PNG per stream.
pub fn run(opts: &LogEvalOptions, progress: &mut dyn FnMut(&str)) -> Result<StreamSummary> {
    ensure!(opts.factor >= 1.0 && opts.factor.is_finite(), "--factor must be at least 1, got {}", opts.factor);
    ensure!(opts.window_seconds > 0.0, "--window must be positive, got {}", opts.window_seconds);
    // Held-out blocks are named by the training run; whole files need no split.
    let split = if opts.whole { None } else { Some(Split::load(&opts.models)?) };
    let seeds = seed_dirs(&opts.models)?;
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let mut segments = Vec::new();
    let mut traces = Vec::new();
    let data: Vec<_> = opts.data.iter().map(|p| grip_data::read_dataset(p).map(|d| (p, d))).collect::<Result<_, _>>()?;
    for (seed, dir) in &seeds {
        let set = ModelSet::load(dir)?;
        for (path, ds) in &data {
            let label = grip_data::label_from(path);
            let Some(split) = &split else {
                progress(&format!("seed {seed}: {label} (whole)"));
                let ts: Vec<&Transition> = ds.transitions.iter().collect();
                let (trace, segs) = stream(&set, opts, *seed, &label, &ts, &runs_of(&ts))?;
                traces.push(trace);
                segments.extend(segs);
                continue;
            };
            for (terrain, ts) in by_terrain(&ds.transitions) {
                let name = format!("{label}:{}", terrain.as_deref().unwrap_or("unlabelled"));
                let f = split.functions.iter().find(|f| f.name == name).with_context(|| {
                    format!(
                        "{}: terrain {terrain:?} is not in {}/split.json (for a recording the models were not trained on, use --whole)",
                        path.display(),
                        opts.models.display()
                    )
                })?;
                let block = &ts[test_start(ts.len(), split.holdout)..];
                ensure!(
                    block.len() == f.test,
                    "{}: the test block of {name} has {} transitions, split.json says {}: re-imported since training?",
                    path.display(),
                    block.len(),
                    f.test
                );
                progress(&format!("seed {seed}: {name} (held-out {:.0} s)", block.iter().map(|t| t.dt).sum::<f64>()));
                let (trace, segs) = stream(&set, opts, *seed, &name, block, &[(0, block.len())])?;
                traces.push(trace);
                segments.extend(segs);
            }
        }
    }
    write_outputs(opts, &traces)?;
    let summary = StreamSummary { options: opts.clone(), table: table(&segments), segments };
    write_atomic(&opts.out.join("summary.json"), &serde_json::to_vec_pretty(&summary)?)?;
    Ok(summary)
}

fn write_outputs(opts: &LogEvalOptions, traces: &[Trace]) -> Result<()> {
    let mut csv = format!("seed,stream,time_s,terrain,{}\n", METHODS.join(","));
    for tr in traces {
        for i in 0..tr.time.len() {
            let e = tr.errors.iter().map(|(_, e)| format!("{:.6e}", e[i])).collect::<Vec<_>>();
            csv.push_str(&format!(
                "{},{},{:.3},{},{}\n",
                tr.seed,
                tr.name,
                tr.time[i],
                tr.terrain[i].as_deref().unwrap_or(""),
                e.join(",")
            ));
        }
    }
    write_atomic(&opts.out.join("errors.csv"), csv.as_bytes())?;
    // One chart per stream: the median over seeds of a trailing 1 s mean.
    let names: Vec<&str> = {
        let mut n: Vec<&str> = traces.iter().map(|t| t.name.as_str()).collect();
        n.sort();
        n.dedup();
        n
    };
    for name in names {
        let group: Vec<&Trace> = traces.iter().filter(|t| t.name == name).collect();
        let first = group[0];
        let len = first.time.len();
        let w = 10;
        let series: Vec<Series> = Method::ALL
            .into_iter()
            .map(|m| Series {
                label: match m {
                    Method::FeRls => "FE + RLS (from zero)",
                    Method::Oracle => "batch FE oracle",
                    Method::Node => "static neural ODE",
                    Method::Maml => "MAML (online)",
                }
                .into(),
                points: (0..len)
                    .map(|i| {
                        let lo = i.saturating_sub(w - 1);
                        (first.time[i], median(group.iter().map(|t| mean(&t.errors[m][lo..=i])).collect()))
                    })
                    .collect(),
            })
            .collect();
        let markers: Vec<(f64, String)> = (1..len)
            .filter(|&i| first.terrain[i] != first.terrain[i - 1])
            .map(|i| (first.time[i], first.terrain[i].clone().unwrap_or_default()))
            .collect();
        let title = format!("{name}: one-step prediction error (median of {} seed(s))", group.len());
        let file = opts.out.join(format!("{}.png", name.replace(':', "-")));
        line_chart_png(
            &file,
            &LineChart {
                title: &title,
                x_label: "time (s)",
                y_label: "MSE, trailing 10 samples",
                log_y: true,
                series: &series,
                markers: &markers,
            },
        )?;
    }
    Ok(())
}
