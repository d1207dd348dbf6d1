//! Writes what `grip eval vdp` found: summary.json (per seed, per method, per
//! segment, plus medians over seeds and the paper's claims checked),
//! error_over_time.csv, and error_over_time.png.

use crate::online::Method;
use crate::plot::{line_chart_png, LineChart, Series};
use crate::stats::{mean, median};
use crate::vdp::{SeedResult, VdpOptions, METHODS, ORACLE_FACTOR, WINDOW};
use crate::write_atomic;
use anyhow::{Context, Result};
use serde::Serialize;

/// Samples after a switch within which FE-RLS must reach 1.5x the oracle.
pub const ADAPT_BUDGET: usize = 50;
/// FE-RLS out-of-range MSE must be at most this fraction of NODE's.
pub const NODE_FACTOR: f64 = 0.25;

/// One method on one segment, over all seeds.
#[derive(Debug, Serialize)]
pub struct Aggregate {
    /// The method's key ([`METHODS`]).
    pub method: String,
    /// Index of the segment in the stream.
    pub segment: usize,
    /// The segment's mu.
    pub mu: f64,
    /// Median over seeds of the segment's MSE.
    pub mse_median: f64,
    /// Smallest MSE over seeds.
    pub mse_min: f64,
    /// Largest MSE over seeds.
    pub mse_max: f64,
    /// Worst over seeds; None if some seed never got there.
    pub samples_to_oracle_worst: Option<usize>,
    /// Median over seeds of the samples to reach 1.5x the oracle; None if
    /// some seed never got there.
    pub samples_to_oracle_median: Option<f64>,
}

/// The seed paper's claims, checked over every seed.
#[derive(Debug, Serialize)]
pub struct Checks {
    /// Every seed, every segment: FE-RLS within 1.5x of the oracle's MSE
    /// within ADAPT_BUDGET samples.
    pub fe_rls_reaches_oracle: bool,
    /// Every seed: FE-RLS MSE <= 0.25 x NODE's on each out-of-range segment.
    pub fe_rls_beats_node_out_of_range: bool,
    /// Largest FE-RLS/NODE MSE ratio on out-of-range segments.
    pub worst_out_of_range_ratio: f64,
}

/// What summary.json holds.
#[derive(Debug, Serialize)]
pub struct Summary<'a> {
    /// The settings the run used.
    pub options: &'a VdpOptions,
    /// [`WINDOW`]: samples over which "within the factor of the oracle" is judged.
    pub window: usize,
    /// [`ORACLE_FACTOR`]: how close to the oracle's MSE counts as reached.
    pub oracle_factor: f64,
    /// [`ADAPT_BUDGET`]: samples after a switch FE-RLS may take to reach it.
    pub adapt_budget: usize,
    /// The paper's claims, checked.
    pub checks: Checks,
    /// One entry per method and segment, methods in [`METHODS`] order.
    pub aggregate: Vec<Aggregate>,
    /// Every seed's results.
    pub seeds: &'a [SeedResult],
}

/// Medians over seeds per method and segment, and the paper's claims checked.
pub fn summarize<'a>(opts: &'a VdpOptions, seeds: &'a [SeedResult]) -> Summary<'a> {
    let mut aggregate = Vec::new();
    for m in Method::ALL {
        for (s, &mu) in opts.mus.iter().enumerate() {
            let segs: Vec<_> = seeds.iter().map(|r| &r.methods[m].segments[s]).collect();
            let mses: Vec<f64> = segs.iter().map(|g| g.mse).collect();
            let reach: Option<Vec<usize>> = segs.iter().map(|g| g.samples_to_oracle).collect();
            aggregate.push(Aggregate {
                method: m.key().to_string(),
                segment: s,
                mu,
                mse_median: median(mses.clone()),
                mse_min: mses.iter().copied().fold(f64::INFINITY, f64::min),
                mse_max: mses.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                samples_to_oracle_worst: reach.as_ref().and_then(|r| r.iter().copied().max()),
                samples_to_oracle_median: reach.map(|r| median(r.iter().map(|v| *v as f64).collect())),
            });
        }
    }
    let fe_rls_reaches_oracle =
        seeds.iter().all(|r| r.methods[Method::FeRls].segments.iter().all(|g| g.samples_to_oracle.is_some_and(|t| t <= ADAPT_BUDGET)));
    let mut worst = 0f64;
    for r in seeds {
        for (fe, node) in r.methods[Method::FeRls].segments.iter().zip(&r.methods[Method::Node].segments) {
            if !fe.in_training_range {
                worst = worst.max(fe.mse / node.mse);
            }
        }
    }
    let checks = Checks { fe_rls_reaches_oracle, fe_rls_beats_node_out_of_range: worst <= NODE_FACTOR, worst_out_of_range_ratio: worst };
    Summary { options: opts, window: WINDOW, oracle_factor: ORACLE_FACTOR, adapt_budget: ADAPT_BUDGET, checks, aggregate, seeds }
}

/// Writes the three result files into `opts.out`.
pub fn write_all(opts: &VdpOptions, seeds: &[SeedResult]) -> Result<()> {
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let summary = summarize(opts, seeds);
    write_atomic(&opts.out.join("summary.json"), &serde_json::to_vec_pretty(&summary)?)?;

    let mut csv = String::from("seed,step,time_s,mu,segment");
    for m in METHODS {
        csv.push(',');
        csv.push_str(m);
    }
    csv.push('\n');
    for r in seeds {
        for (t, s) in r.stream.iter().enumerate() {
            csv.push_str(&format!("{},{},{:.3},{},{}", r.seed, t, t as f64 * opts.dt, s.mu, s.segment));
            for (_, e) in r.errors.iter() {
                csv.push_str(&format!(",{:.6e}", e[t]));
            }
            csv.push('\n');
        }
    }
    write_atomic(&opts.out.join("error_over_time.csv"), csv.as_bytes())?;

    // Median over seeds of the trailing-window MSE, so the lines read as
    // trends rather than per-sample noise.
    let steps = seeds.first().map_or(0, |r| r.stream.len());
    let series: Vec<Series> = Method::ALL
        .into_iter()
        .map(|m| Series {
            label: match m {
                Method::FeRls => "FE + RLS (from zero)".into(),
                Method::Oracle => "batch FE oracle (100 points)".into(),
                Method::Node => "static neural ODE".into(),
                Method::Maml => format!("MAML (online, {} samples)", opts.maml_buffer),
            },
            points: (0..steps)
                .map(|t| {
                    let lo = t.saturating_sub(WINDOW - 1);
                    let v = median(seeds.iter().map(|r| mean(&r.errors[m][lo..=t])).collect());
                    (t as f64 * opts.dt, v)
                })
                .collect(),
        })
        .collect();
    let markers: Vec<(f64, String)> =
        opts.mus.iter().enumerate().map(|(s, mu)| ((s * opts.segment_steps) as f64 * opts.dt, format!("mu = {mu}"))).collect();
    let title = format!("Van der Pol, mu switching: one-step prediction error (median of {} seed(s))", seeds.len());
    line_chart_png(
        &opts.out.join("error_over_time.png"),
        &LineChart {
            title: &title,
            x_label: "time (s), one sample per 0.1 s",
            y_label: "MSE, trailing 20 samples",
            log_y: true,
            series: &series,
            markers: &markers,
        },
    )
}
