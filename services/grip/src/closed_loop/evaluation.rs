//! `grip eval closed-loop`: the scenario driven in lockstep with each model
//! behind the planner, `runs` times each (the MPPI seed changes per run);
//! per model: completion, collisions, departures from the course, time to
//! finish, tracking error and the one-step prediction error before and
//! after each terrain change. FE-RLS may plan over its uncertainty
//! (`fe-rls+cvar`, `fe-rls+expected`, `fe-rls+speed-scaling`: the
//! planner's `--uncertainty`); speed and trace P around each terrain
//! change are plotted per planner. `grip eval seeding`, the same loop
//! with the registry on and off, is [`super::seeding`].
//!
//! One file: the options, the runs, the per-run metrics, the summary table
//! and the plots of one evaluation, read top to bottom; about 50 of the
//! lines are tests.

use crate::closed_loop::{self, Driver, LoopRecording, RunSpec, SimSettings};
use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use grip_eval::plot::map::{map_png, Track};
use grip_eval::plot::{line_chart_png, LineChart, Series};
use grip_eval::stats::{mean, median_of_finite};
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
    /// The model behind the planner.
    pub driver: Driver,
    /// The planner's `--uncertainty`; `Ignore` for NODE and MAML.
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

    /// The name [`parse`](Self::parse) reads (`fe-rls+cvar`, `node`, ...), as
    /// the summaries and run folders show it.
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

/// Settings of `grip eval closed-loop` ([`closed_loop()`]).
#[derive(Clone, Debug)]
pub struct ClosedLoopOptions {
    /// Scenario file every run drives.
    pub scenario: PathBuf,
    /// The planners to compare, in table order.
    pub planners: Vec<PlannerVariant>,
    /// More planner options for every run (`--covariance-scale 4`, ...).
    pub planner_args: Vec<String>,
    /// More estimator options for every run (`--reset-covariance-on-terrain-change`).
    pub estimator_args: Vec<String>,
    /// A run left the course when the robot was ever farther than this
    /// (m) from the waypoint polyline.
    pub departure: f64,
    /// Runs per planner (at least 1); run i plans with MPPI seed i.
    pub runs: usize,
    /// Function-encoder checkpoint (FE-RLS).
    pub fe: PathBuf,
    /// Static neural ODE checkpoint.
    pub node: PathBuf,
    /// Meta-trained MAML checkpoint, adapted online by the adapter.
    pub maml: PathBuf,
    /// What every run shares.
    pub sim: SimSettings,
    /// Output folder: summary.md/json, trajectories.png, the plots around
    /// terrain changes and one folder per run (`<planner>-<run>`).
    pub out: PathBuf,
}

/// One robot's crossing from one terrain label to another in one run.
#[derive(Clone, Debug, Serialize)]
pub struct TerrainChange {
    /// The robot that crossed.
    pub robot: String,
    /// Terrain label before the change (None: unlabelled).
    pub from: Option<String>,
    /// Terrain label after the change (None: unlabelled).
    pub to: Option<String>,
    /// Sim stamp (s) of the first transition with the new label.
    pub stamp: f64,
    /// Mean one-step prediction error over the 2 s before and after.
    pub before: f64,
    /// The same over the 2 s from the change on.
    pub after: f64,
    /// FE-RLS: how far alpha moved over the 2 s after the change (Euclidean
    /// norm); 0 for the models without coefficients (NODE, MAML).
    pub coefficient_shift: f64,
}

/// What one closed-loop run scored (all robots of the scenario together).
#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    /// The planner's [`PlannerVariant::label`].
    pub model: String,
    /// Index of the run (0-based), also its MPPI seed.
    pub run: usize,
    /// Every robot reached its last waypoint before the cut-off.
    pub completed: bool,
    /// Collisions the plant reported.
    pub collisions: usize,
    /// Farthest distance (m) from the waypoint polyline while driving, and
    /// whether it passed the evaluation's departure distance.
    pub max_deviation: f64,
    /// `max_deviation` exceeded [`ClosedLoopOptions::departure`]: the run left the course.
    pub departed: bool,
    /// Sim seconds from the robot's start to its last waypoint (the slowest robot).
    pub time_to_finish: Option<f64>,
    /// Mean distance from the waypoint polyline (m).
    pub tracking_error: f64,
    /// Mean one-step prediction error (squared norm of the increment error)
    /// over the predicted transitions.
    pub prediction_error: f64,
    /// Transitions with a one-step prediction: all for NODE; for FE-RLS and
    /// MAML those the estimator or adapter answered while the run lasted.
    pub predicted: usize,
    /// Every terrain change of every robot, robot by robot.
    pub changes: Vec<TerrainChange>,
    /// Wall time (s) the run took.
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

/// Runs `grip eval closed-loop`: every planner `runs` times, then prints the
/// table and writes the summaries and plots under `opts.out`.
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

/// Said after a run whose planner planned without the latest estimate.
pub(crate) fn timeouts_note(timeouts: u64) -> String {
    match timeouts {
        0 => String::new(),
        n => format!("; {n} plan(s) without the step's estimate (--lockstep-wait ran out)"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polyline_distance_is_to_the_nearest_segment() {
        let pts = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        assert!((polyline_distance([5.0, 2.0], &pts) - 2.0).abs() < 1e-12);
        assert!((polyline_distance([12.0, 5.0], &pts) - 2.0).abs() < 1e-12);
        assert!((polyline_distance([-3.0, 4.0], &pts) - 5.0).abs() < 1e-12);
    }
}
