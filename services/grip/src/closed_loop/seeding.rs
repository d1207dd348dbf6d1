//! `grip eval seeding`: the closed loop with FE-RLS, registry on against
//! off, measuring what a robot gains from what another learned (the first
//! 2 s on a terrain, and the time until it is within 1.5x of the oracle).

use super::evaluation::{say, static_error, timeouts_note, WINDOW};
use crate::closed_loop::{self, Driver, LoopRecording, RunSpec, SimSettings};
use anyhow::{bail, Context, Result};
use grip_eval::online::oracle_alpha;
use grip_eval::stats::{describe, mean};
use grip_fe::Checkpoint;
use grip_proto::msg::Transition;
use grip_world::Scenario;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Settings of `grip eval seeding` ([`seeding`]).
#[derive(Clone, Debug)]
pub struct SeedingOptions {
    /// Scenario file; it must hold `robot`, and `terrain` on a region or the ground.
    pub scenario: PathBuf,
    /// The robot that arrives second, and the terrain it learns.
    pub robot: String,
    /// The terrain whose first visit by `robot` is measured.
    pub terrain: String,
    /// Runs with the registry and as many without (at least 1); run i plans
    /// with MPPI seed i.
    pub runs: usize,
    /// Function-encoder checkpoint behind estimator and planner.
    pub fe: PathBuf,
    /// What every run shares.
    pub sim: SimSettings,
    /// Output folder: seeding.md, seeding.json and one folder per run
    /// (`seeded-<run>`, `zero-<run>`).
    pub out: PathBuf,
}

/// One measured run of `grip eval seeding`.
#[derive(Clone, Debug, Serialize)]
pub struct SeedingRun {
    /// The registry ran, so the robot could be seeded.
    pub registry: bool,
    /// Index of the run (0-based), also its MPPI seed.
    pub run: usize,
    /// Mean one-step error over the first 2 s on the terrain after the
    /// label transition ([`grip_eval::metrics::visit_windows`]).
    pub first_window_error: f64,
    /// Seconds on the terrain until the error over the next 1 s is within
    /// 1.5x of the oracle's over the same samples (None: never).
    pub time_to_oracle: Option<f64>,
    /// The batch oracle's mean error on the visit (its alpha fitted to all of it).
    pub oracle_error: f64,
    /// The estimator seeded the robot's coefficients for this terrain from
    /// the registry.
    pub seeded: bool,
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
    /// ([`grip_eval::metrics::visit_windows`]).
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
    let (first_window_error, _) = grip_eval::metrics::visit_windows(&err);
    let (oracle_first_window_error, _) = grip_eval::metrics::visit_windows(&oracle);
    Ok(VisitErrors { first_window_error, time_to_oracle, oracle_error: mean(&oracle), oracle_first_window_error })
}

/// A run whose robot left the terrain before two windows of transitions:
/// reported and counted, not averaged (the closed loop is not repeatable,
/// so one run sliding off the patch should not void the others).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ShortVisit {
    /// The registry ran.
    pub registry: bool,
    /// Index of the run (0-based).
    pub run: usize,
    /// Transitions measured on the terrain, fewer than two 2 s windows' worth.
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

/// Runs `grip eval seeding`: each run once with the registry and once
/// without, measuring `robot`'s first visit of `terrain`; prints the table
/// and writes seeding.md and seeding.json under `opts.out`.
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
        let (f, t) = (describe(&first), describe(&time));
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
}
