//! `grip eval closed-loop`: the scenario driven in lockstep with each model
//! behind the planner, `runs` times each (the MPPI seed changes per run);
//! per model: completion, collisions, departures from the course, time to
//! finish, tracking error and the one-step prediction error before and
//! after each terrain change. FE-RLS may plan over its uncertainty
//! (`fe-rls+cvar`, `fe-rls+expected`, `fe-rls+speed-scaling`: the
//! planner's `--uncertainty`); speed and trace P around each terrain
//! change are plotted per planner.
//! `grip eval seeding`: the same loop with FE-RLS, registry on against off,
//! measuring what a robot gains from what another learned (the first 2 s on
//! a terrain, and the time until it is within 1.5x of the oracle).

use crate::closed_loop::{self, Driver, LoopRecording, RunSpec, SimSettings};
use crate::online::oracle_alpha;
use crate::plot::{line_chart_png, LineChart, Series};
use crate::plot_map::{map_png, Track};
use crate::stats::{mean, median_of_finite};
use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use grip_fe::{Checkpoint, PhiWorkspace};
use grip_planner::Uncertainty;
use grip_proto::msg::Transition;
use grip_world::Scenario;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Transitions in a 2 s window at the 0.1 s step of the shipped models
/// (the plant runs at the model's dt; a model with another dt changes the
/// window's length in seconds, not its count).
pub(crate) const WINDOW: usize = 20;

/// A planner behind the loop: the model and, for FE-RLS, what the plan
/// does with the coefficients' covariance.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlannerVariant {
    pub driver: Driver,
    pub uncertainty: Uncertainty,
}

impl PlannerVariant {
    /// `fe-rls`, `node`, `maml`, or `fe-rls+<uncertainty>` (`cvar`, `expected`, `speed-scaling`).
    pub fn parse(s: &str) -> Result<Self> {
        let (model, uncertainty) = s.split_once('+').map_or((s, None), |(m, u)| (m, Some(u)));
        let driver = Driver::parse(model)?;
        let uncertainty = match uncertainty {
            None => Uncertainty::Ignore,
            Some(_) if driver != Driver::FeRls => bail!("--models: {s:?}: only fe-rls plans over its coefficients' uncertainty"),
            Some(u) => Uncertainty::from_str(u, false)
                .map_err(|_| anyhow::anyhow!("--models: {s:?}: unknown uncertainty {u:?} (expected, cvar, speed-scaling)"))?,
        };
        Ok(PlannerVariant { driver, uncertainty })
    }

    /// The planner's `--uncertainty` value, where it is not `ignore`.
    fn uncertainty_flag(&self) -> Option<String> {
        let value = self.uncertainty.to_possible_value().filter(|_| self.uncertainty != Uncertainty::Ignore)?;
        Some(value.get_name().to_owned())
    }

    pub fn label(&self) -> String {
        match self.uncertainty_flag() {
            Some(u) => format!("{}+{u}", self.driver.label()),
            None => self.driver.label().to_owned(),
        }
    }

    /// The planner flags of this variant.
    fn planner_args(&self) -> Vec<String> {
        self.uncertainty_flag().map(|u| vec!["--uncertainty".into(), u]).unwrap_or_default()
    }
}

#[derive(Clone, Debug)]
pub struct ClosedLoopOptions {
    pub scenario: PathBuf,
    pub planners: Vec<PlannerVariant>,
    /// More planner options for every run (`--covariance-scale 4`, ...).
    pub planner_args: Vec<String>,
    /// More estimator options for every run (`--reset-covariance-on-terrain-change`).
    pub estimator_args: Vec<String>,
    /// A run left the course when the robot was ever farther than this
    /// (m) from the waypoint polyline.
    pub departure: f64,
    pub runs: usize,
    pub fe: PathBuf,
    pub node: PathBuf,
    pub maml: PathBuf,
    pub sim: SimSettings,
    pub out: PathBuf,
}

#[derive(Clone, Debug, Serialize)]
pub struct TerrainChange {
    pub robot: String,
    pub from: Option<String>,
    pub to: Option<String>,
    pub stamp: f64,
    /// Mean one-step prediction error over the 2 s before and after.
    pub before: f64,
    pub after: f64,
    /// FE-RLS: how far alpha moved over the 2 s after the change (Euclidean
    /// norm); 0 for the models without coefficients (NODE, MAML).
    pub coefficient_shift: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    pub model: String,
    pub run: usize,
    pub completed: bool,
    pub collisions: usize,
    /// Farthest distance (m) from the waypoint polyline while driving, and
    /// whether it passed the evaluation's departure distance.
    pub max_deviation: f64,
    pub departed: bool,
    /// Sim seconds from the robot's start to its last waypoint (the slowest robot).
    pub time_to_finish: Option<f64>,
    /// Mean distance from the waypoint polyline (m).
    pub tracking_error: f64,
    pub prediction_error: f64,
    /// Transitions with a one-step prediction: all for NODE; for FE-RLS and
    /// MAML those the estimator or adapter answered while the run lasted.
    pub predicted: usize,
    pub changes: Vec<TerrainChange>,
    pub wall_seconds: f64,
    /// Wall ms from odometry to the planner's command for it (p50, p99), as
    /// the plant measured it.
    pub odometry_to_command_ms: Option<[f64; 2]>,
    /// Median MPPI time of the planner's iterations (ms): the part of that
    /// latency which is planning rather than the way there and back.
    pub planning_ms: f64,
}

/// Distance from `p` to the polyline through `pts`.
fn polyline_distance(p: [f64; 2], pts: &[[f64; 2]]) -> f64 {
    let seg = |a: [f64; 2], b: [f64; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let t = if len2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
        (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
    };
    pts.windows(2).map(|w| seg(w[0], w[1])).fold(f64::INFINITY, f64::min)
}

/// One-step prediction error of each transition, as the estimator defines
/// it (squared norm of the increment error): FE-RLS as the estimator
/// reported it before its update, MAML as the adapter reported it before
/// adapting on it; a static model computed here.
fn prediction_errors(driver: Driver, model: &Checkpoint, rec: &LoopRecording, robot: &str) -> Result<Vec<(Transition, f64)>> {
    let Some(ts) = rec.transitions.get(robot) else { return Ok(Vec::new()) };
    let by_seq: BTreeMap<u64, f64> = match driver {
        Driver::FeRls => rec.estimates.get(robot).into_iter().flatten().map(|e| (e.seq, e.prediction_error)).collect(),
        Driver::Maml => rec.adapted.get(robot).into_iter().flatten().copied().collect(),
        Driver::Node => return ts.iter().map(|t| Ok((t.clone(), static_error(model, &[1.0], t)?))).collect(),
    };
    Ok(ts.iter().filter_map(|t| by_seq.get(&t.seq).map(|e| (t.clone(), *e))).collect())
}

pub(crate) fn static_error(model: &Checkpoint, alpha: &[f32], t: &Transition) -> Result<f64> {
    let m = &model.model;
    let (n, k) = (m.state_dim(), m.num_basis());
    let mut ws = PhiWorkspace::new(m);
    let (mut phi, mut out) = (vec![0f32; n * k], vec![0f32; n]);
    let x: Vec<f32> = t.state.iter().map(|v| *v as f32).collect();
    let u: Vec<f32> = t.control.iter().map(|v| *v as f32).collect();
    m.predict_increment(alpha, &x, &u, t.dt as f32, &mut ws, &mut phi, &mut out)?;
    Ok((0..n).map(|i| (t.next[i] - t.state[i]) - f64::from(out[i])).map(|e| e * e).sum())
}

fn changes(robot: &str, errors: &[(Transition, f64)], alpha: &BTreeMap<u64, Vec<f64>>) -> Vec<TerrainChange> {
    let mut out = Vec::new();
    let shift = |a: u64, b: u64| match (alpha.get(&a), alpha.get(&b)) {
        (Some(a), Some(b)) => a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt(),
        _ => 0.0,
    };
    for i in 1..errors.len() {
        if errors[i].0.terrain != errors[i - 1].0.terrain {
            let e = |r: std::ops::Range<usize>| mean(&errors[r].iter().map(|(_, e)| *e).collect::<Vec<_>>());
            out.push(TerrainChange {
                robot: robot.to_owned(),
                from: errors[i - 1].0.terrain.clone(),
                to: errors[i].0.terrain.clone(),
                stamp: errors[i].0.stamp,
                before: e(i.saturating_sub(WINDOW)..i),
                after: e(i..(i + WINDOW).min(errors.len())),
                coefficient_shift: shift(errors[i - 1].0.seq, errors[(i + WINDOW).min(errors.len()) - 1].0.seq),
            });
        }
    }
    out
}

fn evaluate(
    scenario: &Scenario,
    planner: PlannerVariant,
    departure: f64,
    model: &Checkpoint,
    run: usize,
    rec: &LoopRecording,
) -> Result<RunResult> {
    let driver = planner.driver;
    let mut tracking = Vec::new();
    let mut errors = Vec::new();
    let mut all_changes = Vec::new();
    let mut finish = Vec::new();
    for spec in &scenario.robots {
        let path: Vec<[f64; 2]> = std::iter::once([spec.start[0], spec.start[1]]).chain(spec.waypoints.iter().copied()).collect();
        // While driving: from its start delay to its finish (or the cut-off).
        let end = rec.finished.get(&spec.name).copied().unwrap_or(f64::INFINITY);
        for o in rec.odometry.get(&spec.name).into_iter().flatten().filter(|o| o.stamp >= spec.start_delay && o.stamp <= end) {
            tracking.push(polyline_distance([o.pose.x, o.pose.y], &path));
        }
        let e = prediction_errors(driver, model, rec, &spec.name)?;
        errors.extend(e.iter().map(|(_, v)| *v));
        let alpha: BTreeMap<u64, Vec<f64>> =
            rec.estimates.get(&spec.name).into_iter().flatten().map(|e| (e.seq, e.alpha.clone())).collect();
        all_changes.extend(changes(&spec.name, &e, &alpha));
        finish.push(rec.finished.get(&spec.name).map(|t| t - spec.start_delay));
    }
    let completed = finish.iter().all(Option::is_some);
    let max_deviation = tracking.iter().copied().fold(0.0, f64::max);
    Ok(RunResult {
        model: planner.label(),
        run,
        completed,
        collisions: rec.collisions.len(),
        max_deviation,
        departed: max_deviation > departure,
        time_to_finish: if completed { finish.into_iter().flatten().reduce(f64::max) } else { None },
        tracking_error: mean(&tracking),
        prediction_error: mean(&errors),
        predicted: errors.len(),
        changes: all_changes,
        wall_seconds: rec.wall_seconds,
        odometry_to_command_ms: rec.odometry_to_command_ms,
        planning_ms: median_of_finite(rec.iteration_ms.iter().copied()),
    })
}

/// A line above the bar, or on stdout when there is no terminal to draw on.
pub(crate) fn say(bar: &indicatif::ProgressBar, line: String) {
    if bar.is_hidden() {
        println!("{line}");
    } else {
        bar.println(line);
    }
}

#[derive(Debug, Serialize)]
struct ModelSummary {
    model: String,
    runs: usize,
    completed: usize,
    runs_with_collisions: usize,
    collisions: usize,
    runs_departed: usize,
    /// Runs with no collision and no departure, finished.
    clean_runs: usize,
    time_to_finish_median: f64,
    tracking_error_median: f64,
    prediction_error_median: f64,
    /// Median over runs of the mean error in the 2 s before / after a terrain change.
    before_change_median: f64,
    after_change_median: f64,
}

fn summarize(model: &str, results: &[&RunResult]) -> ModelSummary {
    let per_run =
        |f: &dyn Fn(&TerrainChange) -> f64| median_of_finite(results.iter().map(|r| mean(&r.changes.iter().map(f).collect::<Vec<_>>())));
    ModelSummary {
        model: model.to_owned(),
        runs: results.len(),
        completed: results.iter().filter(|r| r.completed).count(),
        runs_with_collisions: results.iter().filter(|r| r.collisions > 0).count(),
        collisions: results.iter().map(|r| r.collisions).sum(),
        runs_departed: results.iter().filter(|r| r.departed).count(),
        clean_runs: results.iter().filter(|r| r.completed && r.collisions == 0 && !r.departed).count(),
        time_to_finish_median: median_of_finite(results.iter().filter_map(|r| r.time_to_finish)),
        tracking_error_median: median_of_finite(results.iter().map(|r| r.tracking_error)),
        prediction_error_median: median_of_finite(results.iter().map(|r| r.prediction_error)),
        before_change_median: per_run(&|c| c.before),
        after_change_median: per_run(&|c| c.after),
    }
}

fn markdown(scenario: &str, rows: &[ModelSummary]) -> String {
    let mut md = format!(
        "Closed loop on `{scenario}` (lockstep, medians over runs)\n\n\
         | model | completed | runs with collisions | runs off course | clean runs | time to finish (s) | tracking error (m) | prediction error | 2 s before change | 2 s after change |\n\
         |---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        md.push_str(&format!(
            "| {} | {}/{} | {} | {} | {}/{} | {:.1} | {:.3} | {:.2e} | {:.2e} | {:.2e} |\n",
            r.model,
            r.completed,
            r.runs,
            r.runs_with_collisions,
            r.runs_departed,
            r.clean_runs,
            r.runs,
            r.time_to_finish_median,
            r.tracking_error_median,
            r.prediction_error_median,
            r.before_change_median,
            r.after_change_median
        ));
    }
    md
}

fn checkpoint_for(opts: &ClosedLoopOptions, d: Driver) -> &Path {
    match d {
        Driver::FeRls => &opts.fe,
        Driver::Node => &opts.node,
        Driver::Maml => &opts.maml,
    }
}

pub fn closed_loop(opts: &ClosedLoopOptions) -> Result<()> {
    if opts.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let scenario = Scenario::load(&opts.scenario)?;
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let robots: Vec<String> = scenario.robots.iter().map(|r| r.name.clone()).collect();
    let total = (opts.planners.len() * opts.runs) as u64;
    let bar = crate::cli::progress(total, "runs");
    let mut results = Vec::new();
    let mut tracks = Vec::new();
    let mut collisions = Vec::new();
    let mut around = Vec::new();
    for planner in &opts.planners {
        let (driver, label) = (planner.driver, planner.label());
        let model_dir = checkpoint_for(opts, driver);
        let model = Checkpoint::load(model_dir).with_context(|| format!("loading {}", model_dir.display()))?;
        for run in 0..opts.runs {
            bar.set_message(format!("{label} run {}", run + 1));
            let spec = RunSpec {
                scenario: opts.scenario.clone(),
                driver,
                model: model_dir.to_path_buf(),
                seed: run as u64,
                registry: true,
                sim: opts.sim.clone(),
                estimator_args: opts.estimator_args.clone(),
                planner_args: [planner.planner_args(), opts.planner_args.clone()].concat(),
                dir: opts.out.join(format!("{label}-{run:02}")),
            };
            let rec = closed_loop::run(&spec, &robots).with_context(|| format!("{label} run {run}"))?;
            let r = evaluate(&scenario, *planner, opts.departure, &model, run, &rec)?;
            around.extend(around_changes(&label, &r.changes, &rec));
            say(
                &bar,
                format!(
                    "{} run {run}: {} in {:.1} s sim ({:.1} s wall), {} collisions, {:.2} m off the course at most, tracking {:.3} m{}{}",
                    r.model,
                    if r.completed { "finished" } else { "did not finish" },
                    r.time_to_finish.unwrap_or(f64::NAN),
                    r.wall_seconds,
                    r.collisions,
                    r.max_deviation,
                    r.tracking_error,
                    r.odometry_to_command_ms.map_or(String::new(), |[p50, p99]| format!(
                        ", odometry -> command p50 {p50:.2} ms p99 {p99:.2} ms (planning {:.2} ms)",
                        r.planning_ms
                    )),
                    timeouts_note(rec.estimate_timeouts),
                ),
            );
            for (robot, odom) in &rec.odometry {
                tracks.push(Track {
                    label: label.clone(),
                    robot: robot.clone(),
                    points: odom.iter().map(|o| (o.pose.x, o.pose.y)).collect(),
                });
            }
            collisions.extend(rec.collisions.iter().map(|c| (c.position[0], c.position[1])));
            results.push(r);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let rows: Vec<ModelSummary> =
        opts.planners.iter().map(|p| summarize(&p.label(), &results.iter().filter(|r| r.model == p.label()).collect::<Vec<_>>())).collect();
    let mut md = markdown(&scenario.name, &rows);
    md.push_str(&format!(
        "\n{} runs a model; planner options {:?}, estimator options {:?}; {} samples, {} rollout thread(s)\n",
        opts.runs, opts.planner_args, opts.estimator_args, opts.sim.samples, opts.sim.rollout_threads
    ));
    print!("{md}");
    std::fs::write(opts.out.join("summary.md"), &md).context("writing summary.md")?;
    let settings = serde_json::json!({
        "runs": opts.runs,
        "planner_args": opts.planner_args,
        "estimator_args": opts.estimator_args,
        "samples": opts.sim.samples,
        "rollout_threads": opts.sim.rollout_threads,
        "fast_tanh": opts.sim.fast_tanh,
        "max_time": opts.sim.max_time,
        "departure": opts.departure,
        "ros2": opts.sim.ros2.map(|k| format!("{k:?}").to_lowercase()),
        "models": { "fe": opts.fe, "node": opts.node, "maml": opts.maml },
    });
    let json = serde_json::json!({ "scenario": scenario.name, "settings": settings, "models": rows, "runs": results });
    std::fs::write(opts.out.join("summary.json"), serde_json::to_string_pretty(&json)?).context("writing summary.json")?;
    map_png(
        &opts.out.join("trajectories.png"),
        &format!("{}: trajectories over the terrain map", scenario.name),
        &scenario,
        &tracks,
        &collisions,
    )?;
    let plotted = plot_around_changes(&opts.out, &scenario.name, &around)?;
    println!("wrote {}/summary.json, summary.md, trajectories.png{plotted}", opts.out.display());
    Ok(())
}

/// Seconds before and after a terrain change that its plots show.
const AROUND: (f64, f64) = (-3.0, 10.0);

/// One run's speed and trace P around one terrain change, in seconds from it.
#[derive(Debug)]
struct AroundChange {
    planner: String,
    change: String,
    speed: Vec<(f64, f64)>,
    trace: Vec<(f64, f64)>,
}

fn around_changes(planner: &str, changes: &[TerrainChange], rec: &LoopRecording) -> Vec<AroundChange> {
    let window = |t: f64| (AROUND.0..=AROUND.1).contains(&t);
    changes
        .iter()
        .map(|c| {
            let odometry = rec.odometry.get(&c.robot).into_iter().flatten();
            let estimates = rec.estimates.get(&c.robot).into_iter().flatten();
            AroundChange {
                planner: planner.to_owned(),
                change: format!("{} -> {}", c.from.as_deref().unwrap_or("?"), c.to.as_deref().unwrap_or("?")),
                speed: odometry.map(|o| (o.stamp - c.stamp, o.twist.vx.hypot(o.twist.vy))).filter(|p| window(p.0)).collect(),
                trace: estimates.map(|e| (e.stamp - c.stamp, e.covariance_trace())).filter(|p| window(p.0)).collect(),
            }
        })
        .collect()
}

/// Median over runs in 0.1 s bins.
fn median_curve<'a>(runs: impl Iterator<Item = &'a [(f64, f64)]>) -> Vec<(f64, f64)> {
    let mut bins: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
    for points in runs {
        for &(t, v) in points {
            bins.entry((t * 10.0).round() as i64).or_default().push(v);
        }
    }
    bins.into_iter().map(|(b, v)| (b as f64 / 10.0, median_of_finite(v))).collect()
}

/// `speed_around_changes.png` and `trace_p_around_changes.png`: per
/// planner and terrain change the median over runs; returns what was
/// written, for the closing line.
fn plot_around_changes(out: &Path, scenario: &str, around: &[AroundChange]) -> Result<String> {
    let mut keys: Vec<(&str, &str)> = around.iter().map(|a| (a.planner.as_str(), a.change.as_str())).collect();
    keys.sort();
    keys.dedup();
    if keys.is_empty() {
        return Ok(String::new());
    }
    let curves = |pick: &dyn Fn(&AroundChange) -> &[(f64, f64)]| -> Vec<Series> {
        keys.iter()
            .map(|(planner, change)| Series {
                label: format!("{planner}, {change}"),
                points: median_curve(around.iter().filter(|a| a.planner == *planner && a.change == *change).map(pick)),
            })
            .filter(|s| !s.points.is_empty())
            .collect()
    };
    let markers = [(0.0, "terrain change".to_owned())];
    let speed = curves(&|a| &a.speed);
    let title = format!("{scenario}: speed around each terrain change (median over runs)");
    let chart =
        LineChart { title: &title, x_label: "s from the change", y_label: "speed (m/s)", log_y: false, series: &speed, markers: &markers };
    line_chart_png(&out.join("speed_around_changes.png"), &chart)?;
    let trace = curves(&|a| &a.trace);
    if trace.is_empty() {
        return Ok(", speed_around_changes.png".into());
    }
    let title = format!("{scenario}: trace P of the coefficients around each terrain change (median over runs)");
    let chart =
        LineChart { title: &title, x_label: "s from the change", y_label: "trace P", log_y: true, series: &trace, markers: &markers };
    line_chart_png(&out.join("trace_p_around_changes.png"), &chart)?;
    Ok(", speed_around_changes.png, trace_p_around_changes.png".into())
}

// ---------------------------------------------------------------- seeding

#[derive(Clone, Debug)]
pub struct SeedingOptions {
    pub scenario: PathBuf,
    /// The robot that arrives second, and the terrain it learns.
    pub robot: String,
    pub terrain: String,
    pub runs: usize,
    pub fe: PathBuf,
    pub sim: SimSettings,
    pub out: PathBuf,
}

#[derive(Clone, Debug, Serialize)]
pub struct SeedingRun {
    pub registry: bool,
    pub run: usize,
    /// Mean one-step error over the first 2 s on the terrain after the
    /// label transition ([`crate::fleet_log::visit_windows`]).
    pub first_window_error: f64,
    /// Seconds on the terrain until the error over the next 1 s is within
    /// 1.5x of the oracle's over the same samples (None: never).
    pub time_to_oracle: Option<f64>,
    pub oracle_error: f64,
    pub seeded: bool,
}

/// Said after a run whose planner planned without the latest estimate.
fn timeouts_note(timeouts: u64) -> String {
    match timeouts {
        0 => String::new(),
        n => format!("; {n} plan(s) without the step's estimate (--lockstep-wait ran out)"),
    }
}

/// (x, u, dt, x' - x) in f32, as the model takes them.
type Sample32 = (Vec<f32>, Vec<f32>, f32, Vec<f32>);

/// The robot's transitions on `terrain` (its first visit) with FE-RLS's errors.
fn terrain_errors(rec: &LoopRecording, robot: &str, terrain: &str) -> Vec<(Transition, f64)> {
    let by_seq: BTreeMap<u64, f64> = rec.estimates.get(robot).into_iter().flatten().map(|e| (e.seq, e.prediction_error)).collect();
    let ts = rec.transitions.get(robot).map(Vec::as_slice).unwrap_or_default();
    let on: Vec<(Transition, f64)> = ts
        .iter()
        .skip_while(|t| t.terrain.as_deref() != Some(terrain))
        .take_while(|t| t.terrain.as_deref() == Some(terrain))
        .filter_map(|t| by_seq.get(&t.seq).map(|e| (t.clone(), *e)))
        .collect();
    on
}

/// What a robot's visit of a terrain shows, from its transitions there with
/// FE-RLS's one-step errors (at least two windows of them).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct VisitErrors {
    /// Mean one-step error over the first 2 s after the label transition
    /// ([`crate::fleet_log::visit_windows`]).
    pub first_window_error: f64,
    /// Seconds until the error over the next 1 s is within 1.5x of the
    /// oracle's over the same samples (None: never).
    pub time_to_oracle: Option<f64>,
    /// The batch oracle's mean error on the visit (its alpha fitted to all of it).
    pub oracle_error: f64,
    /// The oracle's mean error over the same first-2-s window: what the
    /// best constant coefficients for this visit (a perfect seed) would
    /// have scored there, the floor under any seed.
    pub oracle_first_window_error: f64,
}

pub(crate) fn visit_errors(fe: &Checkpoint, on: &[(Transition, f64)]) -> Result<VisitErrors> {
    if on.len() < 2 * WINDOW {
        bail!("{} transitions; two windows of {WINDOW} are needed", on.len());
    }
    let xs: Vec<Sample32> = on
        .iter()
        .map(|(t, _)| {
            let f = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<f32>>();
            let inc: Vec<f32> = t.next.iter().zip(&t.state).map(|(n, s)| (n - s) as f32).collect();
            (f(&t.state), f(&t.control), t.dt as f32, inc)
        })
        .collect();
    let alpha = oracle_alpha(fe, xs.iter().map(|(x, u, dt, y)| (x.as_slice(), u.as_slice(), *dt, y.as_slice())))?;
    let oracle: Vec<f64> = on.iter().map(|(t, _)| static_error(fe, &alpha, t)).collect::<Result<_>>()?;
    let err: Vec<f64> = on.iter().map(|(_, e)| *e).collect();
    let start = on[0].0.stamp;
    let half = WINDOW / 2;
    let time_to_oracle =
        (0..err.len() - half).find(|&i| mean(&err[i..i + half]) <= 1.5 * mean(&oracle[i..i + half])).map(|i| on[i].0.stamp - start);
    let (first_window_error, _) = crate::fleet_log::visit_windows(&err);
    let (oracle_first_window_error, _) = crate::fleet_log::visit_windows(&oracle);
    Ok(VisitErrors { first_window_error, time_to_oracle, oracle_error: mean(&oracle), oracle_first_window_error })
}

/// A run whose robot left the terrain before two windows of transitions:
/// reported and counted, not averaged (the closed loop is not repeatable,
/// so one run sliding off the patch should not void the others).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ShortVisit {
    pub registry: bool,
    pub run: usize,
    pub transitions: usize,
}

fn seeding_run(
    fe: &Checkpoint,
    registry: bool,
    run: usize,
    rec: &LoopRecording,
    robot: &str,
    terrain: &str,
) -> Result<Result<SeedingRun, ShortVisit>> {
    let on = terrain_errors(rec, robot, terrain);
    if on.len() < 2 * WINDOW {
        return Ok(Err(ShortVisit { registry, run, transitions: on.len() }));
    }
    let v = visit_errors(fe, &on).with_context(|| format!("run {run}: {robot} on {terrain}"))?;
    let seeded = rec.estimates.get(robot).into_iter().flatten().any(|e| e.seeded.as_ref().is_some_and(|s| s.terrain == terrain));
    Ok(Ok(SeedingRun {
        registry,
        run,
        first_window_error: v.first_window_error,
        time_to_oracle: v.time_to_oracle,
        oracle_error: v.oracle_error,
        seeded,
    }))
}

fn spread(v: &[f64]) -> serde_json::Value {
    let m = mean(v);
    let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64).sqrt();
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    serde_json::json!({ "mean": m, "std": sd, "median": median_of_finite(v.iter().copied()), "min": s.first(), "max": s.last(), "n": v.len() })
}

pub fn seeding(opts: &SeedingOptions) -> Result<()> {
    if opts.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let scenario = Scenario::load(&opts.scenario)?;
    if scenario.robot(&opts.robot).is_none() {
        bail!("--robot {}: not in scenario {}", opts.robot, scenario.name);
    }
    if !scenario.regions.iter().chain(std::iter::once(&scenario.ground)).any(|r| r.terrain == opts.terrain) {
        bail!("--terrain {}: no region of scenario {} has it", opts.terrain, scenario.name);
    }
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let fe = Checkpoint::load(&opts.fe).with_context(|| format!("loading {}", opts.fe.display()))?;
    let robots: Vec<String> = scenario.robots.iter().map(|r| r.name.clone()).collect();
    let bar = crate::cli::progress((2 * opts.runs) as u64, "runs");
    let (mut runs, mut short) = (Vec::new(), Vec::new());
    for run in 0..opts.runs {
        for registry in [true, false] {
            let tag = if registry { "seeded" } else { "zero" };
            bar.set_message(format!("{tag} run {}", run + 1));
            let spec = RunSpec {
                scenario: opts.scenario.clone(),
                driver: Driver::FeRls,
                model: opts.fe.clone(),
                seed: run as u64,
                registry,
                sim: opts.sim.clone(),
                estimator_args: Vec::new(),
                planner_args: Vec::new(),
                dir: opts.out.join(format!("{tag}-{run:02}")),
            };
            let rec = closed_loop::run(&spec, &robots).with_context(|| format!("{tag} run {run}"))?;
            match seeding_run(&fe, registry, run, &rec, &opts.robot, &opts.terrain)? {
                Ok(r) => {
                    say(
                        &bar,
                        format!(
                            "{tag} run {run}: first 2 s error {:.3e}, within 1.5x of the oracle after {} (seeded: {}){}",
                            r.first_window_error,
                            r.time_to_oracle.map_or("never".into(), |t| format!("{t:.1} s")),
                            r.seeded,
                            timeouts_note(rec.estimate_timeouts)
                        ),
                    );
                    runs.push(r);
                }
                Err(s) => {
                    say(
                        &bar,
                        format!(
                            "{tag} run {run}: {} left {} after {} transitions ({} needed): not measured",
                            opts.robot,
                            opts.terrain,
                            s.transitions,
                            2 * WINDOW
                        ),
                    );
                    short.push(s);
                }
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let (md, json) = seeding_summary(&scenario.name, opts, &runs, &short)?;
    print!("{md}");
    std::fs::write(opts.out.join("seeding.md"), &md).context("writing seeding.md")?;
    std::fs::write(opts.out.join("seeding.json"), serde_json::to_string_pretty(&json)?).context("writing seeding.json")?;
    println!("wrote {}/seeding.json, seeding.md", opts.out.display());
    Ok(())
}

/// `seeding.md` and `seeding.json` from the measured runs and the short
/// visits; an error if either start has no measured run at all.
fn seeding_summary(
    scenario: &str,
    opts: &SeedingOptions,
    runs: &[SeedingRun],
    short: &[ShortVisit],
) -> Result<(String, serde_json::Map<String, serde_json::Value>)> {
    for (reg, name) in [(true, "with the registry"), (false, "alone")] {
        if !runs.iter().any(|r| r.registry == reg) {
            let lens: Vec<String> = short.iter().filter(|s| s.registry == reg).map(|s| s.transitions.to_string()).collect();
            bail!(
                "no run {name} kept {} on {} for {} transitions (visits: {}); the scenario must keep it there longer",
                opts.robot,
                opts.terrain,
                2 * WINDOW,
                lens.join(", ")
            );
        }
    }
    let pick = |reg: bool, f: &dyn Fn(&SeedingRun) -> Option<f64>| -> Vec<f64> {
        runs.iter().filter(|r| r.registry == reg).filter_map(f).collect()
    };
    let never = |reg: bool| runs.iter().filter(|r| r.registry == reg && r.time_to_oracle.is_none()).count();
    let too_short = |reg: bool| short.iter().filter(|s| s.registry == reg).count();
    let mut md = format!(
        "Fleet seeding on `{scenario}`: {} on {} ({} runs each)\n\n| start | first 2 s error: mean ± sd (median) | time to 1.5x oracle (s): mean ± sd (median) | never reached | seeded runs | too short to measure |\n|---|---|---|---|---|---|\n",
        opts.robot, opts.terrain, opts.runs
    );
    let mut json = serde_json::Map::new();
    for (reg, name) in [(true, "registry"), (false, "zero")] {
        let first = pick(reg, &|r| Some(r.first_window_error));
        let time = pick(reg, &|r| r.time_to_oracle);
        let seeded = runs.iter().filter(|r| r.registry == reg && r.seeded).count();
        let (f, t) = (spread(&first), spread(&time));
        md.push_str(&format!(
            "| {name} | {:.3e} ± {:.1e} ({:.3e}) | {:.2} ± {:.2} ({:.2}) | {} | {seeded} | {} |\n",
            f["mean"].as_f64().unwrap_or(f64::NAN),
            f["std"].as_f64().unwrap_or(f64::NAN),
            f["median"].as_f64().unwrap_or(f64::NAN),
            t["mean"].as_f64().unwrap_or(f64::NAN),
            t["std"].as_f64().unwrap_or(f64::NAN),
            t["median"].as_f64().unwrap_or(f64::NAN),
            never(reg),
            too_short(reg)
        ));
        json.insert(
            name.into(),
            serde_json::json!({ "first_window_error": f, "time_to_oracle": t, "never": never(reg), "seeded_runs": seeded, "too_short": too_short(reg) }),
        );
    }
    if !short.is_empty() {
        md.push_str(&format!(
            "\nToo short to measure ({} left {} before {} transitions): {}\n",
            opts.robot,
            opts.terrain,
            2 * WINDOW,
            short
                .iter()
                .map(|s| format!("{} run {} ({})", if s.registry { "seeded" } else { "zero" }, s.run, s.transitions))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    json.insert("runs".into(), serde_json::to_value(runs)?);
    json.insert("too_short".into(), serde_json::to_value(short)?);
    Ok((md, json))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seeding_opts() -> SeedingOptions {
        let sim = SimSettings { python: "python3".into(), max_time: 60.0, samples: 64, rollout_threads: 1, fast_tanh: false, ros2: None };
        SeedingOptions {
            scenario: "s.json".into(),
            robot: "robot-b".into(),
            terrain: "ice".into(),
            runs: 2,
            fe: "fe".into(),
            sim,
            out: "out".into(),
        }
    }

    fn measured(registry: bool, run: usize, first: f64) -> SeedingRun {
        SeedingRun { registry, run, first_window_error: first, time_to_oracle: Some(0.5), oracle_error: 1e-3, seeded: registry }
    }

    #[test]
    fn a_short_visit_is_counted_and_not_averaged() {
        let runs = [measured(true, 0, 1e-3), measured(false, 0, 4e-2), measured(false, 1, 6e-2)];
        let short = [ShortVisit { registry: true, run: 1, transitions: 34 }];
        let summary = seeding_summary("fleet-ice", &seeding_opts(), &runs, &short);
        let (md, json) = summary.map_or_else(|e| (format!("{e:#}"), serde_json::Value::Null), |(md, json)| (md, json.into()));
        let registry = &json["registry"];
        assert_eq!(registry["first_window_error"]["n"], 1, "{md}");
        assert_eq!(registry["first_window_error"]["mean"].as_f64(), Some(1e-3), "{md}");
        assert_eq!(registry["too_short"], 1, "{md}");
        assert_eq!(json["zero"]["too_short"], 0, "{md}");
        assert_eq!(json["zero"]["first_window_error"]["n"], 2, "{md}");
        assert_eq!(json["too_short"][0]["transitions"], 34, "{md}");
        assert!(md.contains("seeded run 1 (34)"), "{md}");
    }

    #[test]
    fn a_start_without_one_measured_run_is_an_error_that_names_the_visits() {
        let runs = [measured(false, 0, 4e-2)];
        let short = [ShortVisit { registry: true, run: 0, transitions: 12 }];
        let err = seeding_summary("fleet-ice", &seeding_opts(), &runs, &short).map_or_else(|e| format!("{e:#}"), |_| String::new());
        assert!(err.contains("no run with the registry kept robot-b on ice for 40 transitions (visits: 12)"), "{err}");
    }

    #[test]
    fn polyline_distance_is_to_the_nearest_segment() {
        let pts = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        assert!((polyline_distance([5.0, 2.0], &pts) - 2.0).abs() < 1e-12);
        assert!((polyline_distance([12.0, 5.0], &pts) - 2.0).abs() < 1e-12);
        assert!((polyline_distance([-3.0, 4.0], &pts) - 5.0).abs() < 1e-12);
    }
}
