//! `grip eval fleet`: what fleet learning is worth, in MuJoCo. N robots
//! (2, 4, 8 by default) drive a lap of a course of four terrains, one of
//! which (turf) gets wet mid-run, in lockstep with the services; each
//! fleet size and seed runs with the registry and without it (every robot
//! alone, as in the seed paper). From the bus recording and the registry's
//! own database it measures:
//!
//! - **acceptance**: the share of contributions the registry fused, from
//!   robots on terrain that had not changed (goal >= 95 %);
//! - **calibration**: between the final reports of two robots' visits of
//!   the same unchanged terrain, `d^2 = da^T (P1 + P2)^-1 da` should be
//!   chi-square with k degrees of freedom (its PIT values uniform);
//! - **versioning**: sim seconds from the first robot on wet turf to the
//!   registry's new version of turf, and from the second robot on it (the
//!   registry wants evidence from more than one short visit);
//! - **seeding**: for each robot's arrival on a terrain another robot
//!   crossed first, the first-2-s one-step error and the time to within
//!   1.5x of the oracle, with the registry against alone (same robot, seed
//!   and terrain), compared at the 90th percentile; beside them the
//!   visit's own oracle over the same window, the floor under any seed;
//! - **knowledge**: each terrain's entry, replayed contribution by
//!   contribution through the registry's own decision, scored on a held-out
//!   visit (robot-0's, from the run without the registry);
//! - **the heavier robot** (a payload on robot-2 in fleets of four or more):
//!   its seeded arrivals against its lone ones.
//!
//! One file: the six measures are computed from one recording per run
//! (`Arrival`s paired with and without the registry) and written into one
//! summary; splitting them would pass that pairing between files.

use crate::closed_loop::evaluation::{say, static_error};
use crate::closed_loop::seeding::visit_errors;
use crate::closed_loop::{self, Driver, LoopRecording, RunSpec, SimSettings};
use anyhow::{bail, Context, Result};
use grip_eval::plot::intervals::{interval_chart_png, IntervalChart};
use grip_eval::plot::{line_chart_png, LineChart, Series};
use grip_eval::stats::{mean, p10_p50_p90, quantile};
use grip_fe::Checkpoint;
use grip_proto::msg::{ContributionOutcome, ContributionRecord, Transition};
use grip_registry::policy::{decide, Decision, Policy, TerrainState};
use grip_registry::Store;
use serde::Serialize;
use serde_json::json;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The terrain whose friction changes mid-run, and its values.
pub const CHANGING: &str = "turf";
const TURF_DRY: f64 = 0.45;
const TURF_WET: f64 = 0.12;
/// The robot that carries the payload, in fleets of at least four.
const HEAVY_INDEX: usize = 2;
/// Lanes are this far apart (m).
const LANE: f64 = 3.0;
/// Robot i starts this many seconds after robot i - 1.
const STAGGER: f64 = 4.0;

/// Settings of `grip eval fleet` ([`fleet`]).
#[derive(Clone, Debug)]
pub struct FleetOptions {
    /// Fleet sizes to run.
    pub robots: Vec<usize>,
    /// Seeds per fleet size (at least 1); each runs with the registry and
    /// alone, seed i as the planner's MPPI seed.
    pub runs: usize,
    /// Laps of the course (east and back) per robot, at least 1.
    pub laps: usize,
    /// Sim second at which turf gets wet.
    pub change_at: f64,
    /// kg on the heavier robot.
    pub payload: f64,
    /// Function-encoder checkpoint behind estimator, registry and planner.
    pub fe: PathBuf,
    /// What every run shares.
    pub sim: SimSettings,
    /// More estimator options, for sweeps (`--report-block=30`).
    pub estimator_args: Vec<String>,
    /// Output folder: summary.md/json, the CSVs and plots, and per fleet
    /// size `n<N>/` with its scenario.json and one folder per run.
    pub out: PathBuf,
}

fn robot_name(i: usize) -> String {
    format!("robot-{i}")
}

fn is_heavy(robots: usize, i: usize) -> bool {
    robots > HEAVY_INDEX + 1 && i == HEAVY_INDEX
}

/// The course: pavement, then turf, gravel and ice strips across all
/// lanes; robot i weaves east along lane i and back, `laps` times,
/// starting `STAGGER * i` s after robot 0; turf gets wet at `change_at`.
pub fn course(robots: usize, laps: usize, change_at: f64, payload: f64) -> serde_json::Value {
    let top = LANE * robots.saturating_sub(1) as f64 + 2.0;
    let strip = |terrain: &str, friction: f64, x0: f64| json!({ "terrain": terrain, "friction": friction, "min": [x0, -2.0], "max": [x0 + 8.0, top] });
    let specs: Vec<serde_json::Value> = (0..robots)
        .map(|i| {
            let y = LANE * i as f64;
            // A waypoint every 4 m, alternately 0.75 m either side of the
            // lane: turns on every terrain (where slip shows).
            let side = |j: usize| if j.is_multiple_of(2) { 0.75 } else { -0.75 };
            let east = (1..=9).map(|j| [4.0 * j as f64, y + side(j)]);
            let west = (0..=8).rev().map(|j| [4.0 * j as f64, y + side(j)]);
            let lap: Vec<[f64; 2]> = east.chain(west).collect();
            let waypoints: Vec<[f64; 2]> = (0..laps).flat_map(|_| lap.clone()).collect();
            let mut r = json!({ "name": robot_name(i), "start": [0.0, y, 0.0], "waypoints": waypoints, "start_delay": STAGGER * i as f64 });
            if is_heavy(robots, i) {
                r["payload"] = json!(payload);
            }
            r
        })
        .collect();
    json!({
        "name": format!("fleet-course-{robots}"),
        "ground": { "terrain": "pavement", "friction": 0.9 },
        "regions": [strip(CHANGING, TURF_DRY, 8.0), strip("gravel", 0.3, 16.0), strip("ice", 0.08, 24.0)],
        "obstacles": [],
        "robots": specs,
        "friction_changes": [{ "at": change_at, "terrain": CHANGING, "friction": TURF_WET }],
    })
}

/// One robot's first visit of one terrain in one run.
#[derive(Clone, Debug, Serialize)]
pub struct Arrival {
    /// Fleet size of the run.
    pub robots: usize,
    /// Seed index of the run (its MPPI seed).
    pub run: usize,
    /// The run had the registry.
    pub registry: bool,
    /// The robot (`robot-<i>`).
    pub robot: String,
    /// The robot carried the payload.
    pub heavy: bool,
    /// The terrain visited.
    pub terrain: String,
    /// Sim second the visit began.
    pub start: f64,
    /// No other robot of the run had been on this terrain before.
    pub first: bool,
    /// The terrain had changed (wet turf) before the visit began.
    pub changed: bool,
    /// The estimator was seeded with this terrain during the visit.
    pub seeded: bool,
    /// Transitions of the visit with an estimator error.
    pub transitions: usize,
    /// Mean one-step error over the first 2 s after the label transition
    /// ([`grip_eval::metrics::visit_windows`]).
    pub first_window_error: f64,
    /// The visit's oracle over the same window (the floor under any seed).
    pub oracle_first_window_error: f64,
    /// Seconds until the error over the next 1 s is within 1.5x of the
    /// oracle's over the same samples (None: never).
    pub time_to_oracle: Option<f64>,
}

/// One contribution the registry answered (runs with the registry).
#[derive(Clone, Debug, Serialize)]
pub struct ContributionRow {
    /// Fleet size of the run.
    pub robots: usize,
    /// Seed index of the run.
    pub run: usize,
    /// The contributing robot.
    pub robot: String,
    /// The contributor carried the payload.
    pub heavy: bool,
    /// The terrain contributed to.
    pub terrain: String,
    /// Sim second it was received.
    pub received: f64,
    /// Transitions behind the contributed estimate.
    pub samples: u64,
    /// Received after the terrain changed (excluded from the honest acceptance).
    pub changed: bool,
    /// `created`, `fused`, `new_version` or `rejected: <why>`.
    pub outcome: String,
    /// The registry took it in (created, fused or opened a new version).
    pub accepted: bool,
    /// The terrain entry's version after it (0: no entry yet).
    pub version_after: u32,
    /// The reported alpha, `;`-separated, and the root of its mean variance.
    pub alpha: String,
    /// Root of the mean of the reported covariance's diagonal.
    pub sd: f64,
}

/// The chi-square check of two robots' final reports of one terrain.
#[derive(Clone, Debug, Serialize)]
pub struct NisRow {
    /// Fleet size of the run.
    pub robots: usize,
    /// Seed index of the run.
    pub run: usize,
    /// The terrain both reports are of (unchanged at the time).
    pub terrain: String,
    /// One robot of the pair.
    pub a: String,
    /// The other robot.
    pub b: String,
    /// Number of coefficients: the chi-square's degrees of freedom.
    pub k: usize,
    /// `da^T (P1 + P2)^-1 da` between the two reports, with their own covariances.
    pub d2: f64,
    /// `F_chi2(d2; k)`: uniform on [0, 1] when the covariances are honest.
    pub pit: f64,
    /// The same with the registry's spread between robots (its first
    /// version's, at the end of the run) added to both: the model the
    /// registry gates with.
    pub d2_with_spread: f64,
    /// `F_chi2(d2_with_spread; k)`.
    pub pit_with_spread: f64,
}

/// A terrain's entry after each fused contribution, on held-out data.
#[derive(Clone, Debug, Serialize)]
pub struct KnowledgeRow {
    /// Fleet size of the run.
    pub robots: usize,
    /// Seed index of the run.
    pub run: usize,
    /// The terrain of the entry.
    pub terrain: String,
    /// Contributions fused into the entry (its first version) so far.
    pub contributions: u64,
    /// The entry's mean one-step error on the held-out visit: robot-0's
    /// first visit of the terrain in the run without the registry.
    pub held_out_error: f64,
}

/// When the registry opened wet turf's new version, in one run with the registry.
#[derive(Clone, Debug, Serialize)]
pub struct VersionRow {
    /// Fleet size of the run.
    pub robots: usize,
    /// Seed index of the run.
    pub run: usize,
    /// Sim second the first robot was on wet turf.
    pub first_on_changed: Option<f64>,
    /// Sim second a second robot was on wet turf. The registry needs
    /// evidence from more than one short visit, so when the first robot
    /// only crossed a corner of the change, this is when the evidence
    /// could begin to agree.
    pub second_on_changed: Option<f64>,
    /// Sim second the registry opened turf's next version.
    pub new_version_at: Option<f64>,
    /// Seconds from the first robot on wet turf to the new version; None
    /// when either did not happen.
    pub latency: Option<f64>,
    /// Versions of turf the registry holds at the end (the old one kept).
    pub versions: usize,
}

/// `F_chi2(x; k)` by bisection on the quantile function.
fn chi_square_cdf(x: f64, k: usize) -> f64 {
    if x.is_nan() || x <= 0.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (1e-12, 1.0 - 1e-12);
    if x >= grip_rls::chi_square_quantile(hi, k) {
        return 1.0;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if grip_rls::chi_square_quantile(mid, k) < x {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Each robot's first visit of each terrain: its transitions there (a
/// contiguous run: no other terrain, no gap over 1 s) with the estimator's
/// one-step errors.
fn first_visits(rec: &LoopRecording, robot: &str) -> Vec<(String, Vec<(Transition, f64)>)> {
    let by_seq: BTreeMap<u64, f64> = rec.estimates.get(robot).into_iter().flatten().map(|e| (e.seq, e.prediction_error)).collect();
    let mut ts: Vec<&Transition> = rec.transitions.get(robot).into_iter().flatten().collect();
    ts.sort_by_key(|t| t.seq);
    let mut visits: Vec<(String, Vec<(Transition, f64)>)> = Vec::new();
    let mut open: Option<usize> = None;
    let mut last: Option<(&str, f64)> = None;
    for t in ts {
        let Some(terrain) = t.terrain.as_deref() else {
            (open, last) = (None, None);
            continue;
        };
        let continues = last.is_some_and(|(lt, ls)| lt == terrain && t.stamp - ls <= 1.0);
        if !continues {
            open = if visits.iter().any(|(v, _)| v == terrain) {
                None
            } else {
                visits.push((terrain.to_owned(), Vec::new()));
                Some(visits.len() - 1)
            };
        }
        last = Some((terrain, t.stamp));
        if let (Some(i), Some(e)) = (open, by_seq.get(&t.seq)) {
            visits[i].1.push((t.clone(), *e));
        }
    }
    visits
}

fn arrivals(fe: &Checkpoint, robots: usize, run: usize, registry: bool, change_at: f64, rec: &LoopRecording) -> Vec<Arrival> {
    let mut out = Vec::new();
    for i in 0..robots {
        let robot = robot_name(i);
        for (terrain, on) in first_visits(rec, &robot) {
            let Some((t0, _)) = on.first() else { continue };
            let start = t0.stamp;
            let Ok(v) = visit_errors(fe, &on) else { continue };
            let seeded = rec
                .estimates
                .get(&robot)
                .into_iter()
                .flatten()
                .filter(|e| e.stamp >= start && on.last().is_some_and(|(t, _)| e.stamp <= t.stamp + t.dt))
                .any(|e| e.seeded.as_ref().is_some_and(|s| s.terrain == terrain));
            out.push(Arrival {
                robots,
                run,
                registry,
                robot: robot.clone(),
                heavy: is_heavy(robots, i),
                terrain: terrain.clone(),
                start,
                first: false,
                changed: terrain == CHANGING && start >= change_at,
                seeded,
                transitions: on.len(),
                first_window_error: v.first_window_error,
                oracle_first_window_error: v.oracle_first_window_error,
                time_to_oracle: v.time_to_oracle,
            });
        }
    }
    // First on a terrain: no other robot's visit began earlier.
    let starts: Vec<(String, String, f64)> = out.iter().map(|a| (a.robot.clone(), a.terrain.clone(), a.start)).collect();
    for a in &mut out {
        a.first = !starts.iter().any(|(r, t, s)| *r != a.robot && *t == a.terrain && *s < a.start);
    }
    out
}

fn outcome_name(o: &ContributionOutcome) -> (String, bool) {
    match o {
        ContributionOutcome::Created => ("created".into(), true),
        ContributionOutcome::Fused => ("fused".into(), true),
        ContributionOutcome::NewVersion => ("new_version".into(), true),
        ContributionOutcome::Rejected(why) => (format!("rejected: {why}"), false),
    }
}

/// What one run with the registry left in its database.
struct RegistryRun {
    contributions: Vec<ContributionRow>,
    nis: Vec<NisRow>,
    /// (terrain, its history), for the knowledge replay.
    histories: Vec<(String, Vec<ContributionRecord>)>,
    version: VersionRow,
}

fn registry_run(dir: &Path, robots: usize, run: usize, change_at: f64, rec: &LoopRecording) -> Result<RegistryRun> {
    let path = dir.join("registry.redb");
    let store = Store::open(&path).with_context(|| format!("opening {}", path.display()))?;
    let heavy_name = (0..robots).find(|i| is_heavy(robots, *i)).map(robot_name);
    let mut contributions = Vec::new();
    let mut nis = Vec::new();
    let mut histories = Vec::new();
    let mut new_version_at = None;
    let mut turf_versions = 0;
    for (model, terrain) in store.history_keys()? {
        let history = store.history(&model, &terrain)?.complete()?;
        if terrain == CHANGING {
            turf_versions = store.versions(&model, &terrain)?.len();
        }
        for r in &history {
            let received = rec.sim_time(r.received);
            let (outcome, accepted) = outcome_name(&r.outcome);
            if terrain == CHANGING && r.outcome == ContributionOutcome::NewVersion && new_version_at.is_none() {
                new_version_at = Some(received);
            }
            contributions.push(ContributionRow {
                robots,
                run,
                robot: r.contribution.robot.clone(),
                heavy: heavy_name.as_deref() == Some(r.contribution.robot.as_str()),
                terrain: terrain.clone(),
                received,
                samples: r.contribution.samples,
                changed: terrain == CHANGING && received >= change_at,
                outcome,
                accepted,
                version_after: r.version_after,
                alpha: r.contribution.alpha.iter().map(|a| format!("{a:.4}")).collect::<Vec<_>>().join(";"),
                sd: {
                    let k = r.contribution.alpha.len();
                    ((0..k).map(|i| r.contribution.covariance[i * k + i]).sum::<f64>() / k as f64).sqrt()
                },
            });
        }
        // Each robot's final report of each visit: the last before its
        // sample count falls (a new segment starts counting again).
        let mut finals: Vec<&ContributionRecord> = Vec::new();
        let mut by_robot: BTreeMap<&str, Vec<&ContributionRecord>> = BTreeMap::new();
        for r in &history {
            if !(terrain == CHANGING && rec.sim_time(r.received) >= change_at) {
                by_robot.entry(r.contribution.robot.as_str()).or_default().push(r);
            }
        }
        for list in by_robot.values() {
            for (i, r) in list.iter().enumerate() {
                // (An equal count is the same report sent again.)
                if list.get(i + 1).is_none_or(|next| next.contribution.samples < r.contribution.samples) {
                    finals.push(r);
                }
            }
        }
        let spread = store.versions(&model, &terrain)?.first().map_or(0.0, |v| v.spread);
        for (i, a) in finals.iter().enumerate() {
            for b in &finals[i + 1..] {
                if a.contribution.robot == b.contribution.robot {
                    continue;
                }
                let (Ok(ea), Ok(eb)) = (
                    grip_registry::Estimate::new(&a.contribution.alpha, &a.contribution.covariance),
                    grip_registry::Estimate::new(&b.contribution.alpha, &b.contribution.covariance),
                ) else {
                    continue;
                };
                let Ok(gate) = grip_registry::consistency_gate(&ea, &eb, 0.5) else { continue };
                let k = ea.k();
                let widen = |c: &[f64]| grip_proto::msg::plus_diagonal(c.to_vec(), k, spread);
                let (Ok(wa), Ok(wb)) = (
                    grip_registry::Estimate::new(&a.contribution.alpha, &widen(&a.contribution.covariance)),
                    grip_registry::Estimate::new(&b.contribution.alpha, &widen(&b.contribution.covariance)),
                ) else {
                    continue;
                };
                let Ok(wide) = grip_registry::consistency_gate(&wa, &wb, 0.5) else { continue };
                nis.push(NisRow {
                    robots,
                    run,
                    terrain: terrain.clone(),
                    a: a.contribution.robot.clone(),
                    b: b.contribution.robot.clone(),
                    k,
                    d2: gate.d2,
                    pit: chi_square_cdf(gate.d2, k),
                    d2_with_spread: wide.d2,
                    pit_with_spread: chi_square_cdf(wide.d2, k),
                });
            }
        }
        histories.push((terrain, history));
    }
    // Each robot's first transition on wet turf, earliest first.
    let mut on_changed: Vec<f64> = rec
        .transitions
        .values()
        .filter_map(|ts| {
            ts.iter()
                .filter(|t| t.terrain.as_deref() == Some(CHANGING) && t.stamp + t.dt >= change_at)
                .map(|t| t.stamp.max(change_at))
                .min_by(f64::total_cmp)
        })
        .collect();
    on_changed.sort_by(f64::total_cmp);
    let (first_on_changed, second_on_changed) = (on_changed.first().copied(), on_changed.get(1).copied());
    let latency = match (first_on_changed, new_version_at) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    let version = VersionRow { robots, run, first_on_changed, second_on_changed, new_version_at, latency, versions: turf_versions };
    Ok(RegistryRun { contributions, nis, histories, version })
}

/// Replays each terrain's history through the registry's decision and
/// scores the first version's entry after every fused contribution on
/// `held_out` (per terrain, transitions no contribution came from).
fn knowledge(
    fe: &Checkpoint,
    robots: usize,
    run: usize,
    histories: &[(String, Vec<ContributionRecord>)],
    held_out: &BTreeMap<String, Vec<Transition>>,
) -> Result<Vec<KnowledgeRow>> {
    let policy = Policy::default();
    let mut rows = Vec::new();
    for (terrain, history) in histories {
        let Some(data) = held_out.get(terrain).filter(|d| !d.is_empty()) else { continue };
        let mut state = TerrainState::default();
        for r in history {
            let k = r.contribution.alpha.len();
            let decision = decide(&state, Some(k), &r.contribution, &policy, r.received).context("replaying the registry's history")?;
            if let Decision::Create(b) | Decision::Fuse(b) = &decision {
                let e = &b.entry;
                if e.version == 1 {
                    let alpha: Vec<f32> = e.alpha.iter().map(|a| *a as f32).collect();
                    let errors: Vec<f64> = data.iter().map(|t| static_error(fe, &alpha, t)).collect::<Result<_>>()?;
                    rows.push(KnowledgeRow {
                        robots,
                        run,
                        terrain: terrain.clone(),
                        contributions: e.contributions,
                        held_out_error: mean(&errors),
                    });
                }
            }
            state.apply(decision);
        }
    }
    Ok(rows)
}

fn csv<T: Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let mut out = String::new();
    for (i, row) in rows.iter().enumerate() {
        let serde_json::Value::Object(map) = serde_json::to_value(row)? else { bail!("csv rows must be structs") };
        if i == 0 {
            out.push_str(&map.keys().cloned().collect::<Vec<_>>().join(","));
            out.push('\n');
        }
        let cells: Vec<String> = map
            .values()
            .map(|v| match v {
                serde_json::Value::Null => String::new(),
                serde_json::Value::String(s) => format!("\"{}\"", s.replace('"', "\"\"")),
                other => other.to_string(),
            })
            .collect();
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    grip_eval::write_atomic(path, out.as_bytes())
}

/// Paired comparison of arrivals: registry against alone, for the
/// arrivals `keep` selects in the runs with the registry.
fn paired(arrivals: &[Arrival], keep: impl Fn(&Arrival) -> bool) -> Vec<(&Arrival, &Arrival)> {
    let alone: BTreeMap<(usize, usize, &str, &str), &Arrival> =
        arrivals.iter().filter(|a| !a.registry).map(|a| ((a.robots, a.run, a.robot.as_str(), a.terrain.as_str()), a)).collect();
    arrivals
        .iter()
        .filter(|a| a.registry && keep(a))
        .filter_map(|a| alone.get(&(a.robots, a.run, a.robot.as_str(), a.terrain.as_str())).map(|b| (a, *b)))
        .collect()
}

/// The pairs the seeding goals are judged on: arrivals of fleet size `n`
/// on a terrain another robot crossed first, before it changed.
fn after_another(arrivals: &[Arrival], n: usize) -> Vec<(&Arrival, &Arrival)> {
    paired(arrivals, |a| a.robots == n && !a.first && !a.changed)
}

/// Seconds to the oracle, "never" counted as the whole visit (so the worst
/// runs count).
fn oracle_time(a: &Arrival) -> f64 {
    a.time_to_oracle.unwrap_or(a.transitions as f64 * 0.1)
}

/// Runs `grip eval fleet`: for every fleet size and seed one run with the
/// registry and one alone, then prints the summary and writes it, the CSVs
/// and the plots under `opts.out`.
pub fn fleet(opts: &FleetOptions) -> Result<()> {
    if opts.runs == 0 {
        bail!("--runs must be at least 1");
    }
    if opts.laps == 0 {
        bail!("--laps must be at least 1");
    }
    if let Some(n) = opts.robots.iter().find(|n| !(2..=16).contains(*n)) {
        bail!("--robots {n}: fleet sizes are 2 to 16");
    }
    if !(opts.change_at.is_finite() && opts.change_at > 0.0 && opts.change_at < opts.sim.max_time) {
        bail!("--change-at {}: must be inside the run (0, --max-time {})", opts.change_at, opts.sim.max_time);
    }
    if !(0.0..=grip_world::scenario::MAX_PAYLOAD).contains(&opts.payload) {
        bail!("--payload {} kg: outside [0, {}]", opts.payload, grip_world::scenario::MAX_PAYLOAD);
    }
    std::fs::create_dir_all(&opts.out).with_context(|| format!("creating {}", opts.out.display()))?;
    let fe = Checkpoint::load(&opts.fe).with_context(|| format!("loading {}", opts.fe.display()))?;
    let total = opts.robots.len() * opts.runs * 2;
    let bar = crate::cli::progress(total as u64, "runs");
    let (mut all_arrivals, mut contributions, mut nis, mut knowledge_rows, mut versions) = (vec![], vec![], vec![], vec![], vec![]);
    for &n in &opts.robots {
        let dir = opts.out.join(format!("n{n}"));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let scenario = dir.join("scenario.json");
        let doc = course(n, opts.laps, opts.change_at, opts.payload);
        grip_world::Scenario::from_json(&doc.to_string(), "generated course").context("the generated course does not validate")?;
        grip_eval::write_atomic(&scenario, serde_json::to_string_pretty(&doc)?.as_bytes())?;
        let robots: Vec<String> = (0..n).map(robot_name).collect();
        for run in 0..opts.runs {
            let mut recordings = BTreeMap::new();
            for registry in [true, false] {
                let tag = if registry { "registry" } else { "alone" };
                bar.set_message(format!("{n} robots, {tag} run {}", run + 1));
                let spec = RunSpec {
                    scenario: scenario.clone(),
                    driver: Driver::FeRls,
                    model: opts.fe.clone(),
                    seed: run as u64,
                    registry,
                    sim: opts.sim.clone(),
                    planner_args: Vec::new(),
                    estimator_args: opts.estimator_args.clone(),
                    dir: dir.join(format!("{tag}-{run:02}")),
                };
                let rec = closed_loop::run(&spec, &robots).with_context(|| format!("{n} robots, {tag} run {run}"))?;
                let got = arrivals(&fe, n, run, registry, opts.change_at, &rec);
                say(&bar, format!("{n} robots, {tag} run {run}: {} arrivals, {:.0} s wall", got.len(), rec.wall_seconds));
                all_arrivals.extend(got);
                recordings.insert(registry, (spec.dir, rec));
                bar.inc(1);
            }
            let (Some((reg_dir, reg_rec)), Some((_, alone_rec))) = (recordings.get(&true), recordings.get(&false)) else { continue };
            let r = registry_run(reg_dir, n, run, opts.change_at, reg_rec)?;
            // Held out: robot-0's first visit of each terrain when alone.
            let held_out: BTreeMap<String, Vec<Transition>> =
                first_visits(alone_rec, &robot_name(0)).into_iter().map(|(t, v)| (t, v.into_iter().map(|(t, _)| t).collect())).collect();
            knowledge_rows.extend(knowledge(&fe, n, run, &r.histories, &held_out)?);
            say(
                &bar,
                format!(
                    "{n} robots, run {run}: {} of {} contributions accepted; turf's new version {}",
                    r.contributions.iter().filter(|c| c.accepted).count(),
                    r.contributions.len(),
                    r.version.latency.map_or("not opened".into(), |l| format!("{l:.1} s after the first robot on wet turf"))
                ),
            );
            contributions.extend(r.contributions);
            nis.extend(r.nis);
            versions.push(r.version);
        }
    }
    bar.finish_and_clear();
    csv(&opts.out.join("arrivals.csv"), &all_arrivals)?;
    csv(&opts.out.join("contributions.csv"), &contributions)?;
    csv(&opts.out.join("nis.csv"), &nis)?;
    csv(&opts.out.join("knowledge.csv"), &knowledge_rows)?;
    csv(&opts.out.join("versions.csv"), &versions)?;
    let summary = summarize(opts, &all_arrivals, &contributions, &nis, &knowledge_rows, &versions);
    print!("{}", summary.0);
    grip_eval::write_atomic(&opts.out.join("summary.md"), summary.0.as_bytes())?;
    grip_eval::write_atomic(&opts.out.join("summary.json"), serde_json::to_string_pretty(&summary.1)?.as_bytes())?;
    plots(opts, &all_arrivals, &nis, &knowledge_rows)?;
    println!("wrote {}/summary.md, summary.json, *.csv, *.png", opts.out.display());
    Ok(())
}

fn pct(part: usize, whole: usize) -> f64 {
    if whole == 0 {
        f64::NAN
    } else {
        100.0 * part as f64 / whole as f64
    }
}

fn summarize(
    opts: &FleetOptions,
    arrivals: &[Arrival],
    contributions: &[ContributionRow],
    nis: &[NisRow],
    knowledge: &[KnowledgeRow],
    versions: &[VersionRow],
) -> (String, serde_json::Value) {
    let mut md = String::new();
    let mut json = serde_json::Map::new();
    let _ = writeln!(
        md,
        "# grip eval fleet\n\nFleet sizes {:?}, {} seed(s), {} lap(s); turf {TURF_DRY} -> {TURF_WET} at {} s; payload {} kg on robot-{HEAVY_INDEX} (fleets of {} or more); {} MPPI samples.\n",
        opts.robots,
        opts.runs,
        opts.laps,
        opts.change_at,
        opts.payload,
        HEAVY_INDEX + 2,
        opts.sim.samples
    );
    let _ = writeln!(
        md,
        "| robots | contributions accepted (unchanged terrain) | of them, heavy robot | wet turf: new version after the first robot on it (s) | arrivals seeded | first 2 s p90: registry / alone (ratio) | the same, a perfect seed (the visit's oracle) / alone | time to 1.5x oracle p90 (s): registry / alone (ratio) |\n|---|---|---|---|---|---|---|---|"
    );
    for &n in &opts.robots {
        let honest: Vec<&ContributionRow> = contributions.iter().filter(|c| c.robots == n && !c.changed).collect();
        let accepted = honest.iter().filter(|c| c.accepted).count();
        let heavy: Vec<&&ContributionRow> = honest.iter().filter(|c| c.heavy).collect();
        let heavy_accepted = heavy.iter().filter(|c| c.accepted).count();
        let lat: Vec<String> = versions
            .iter()
            .filter(|v| v.robots == n)
            .map(|v| match (v.latency, v.new_version_at.zip(v.second_on_changed)) {
                (Some(l), Some((at, second))) if at >= second => format!("{l:.1} ({:.1} after the 2nd robot)", at - second),
                (Some(l), Some((at, second))) => format!("{l:.1} (before the 2nd robot, by {:.1})", second - at),
                (Some(l), None) => format!("{l:.1}"),
                (None, _) => "never".into(),
            })
            .collect();
        let pairs = after_another(arrivals, n);
        let seeded = pairs.iter().filter(|(a, _)| a.seeded).count();
        let first_reg: Vec<f64> = pairs.iter().map(|(a, _)| a.first_window_error).collect();
        let first_alone: Vec<f64> = pairs.iter().map(|(_, b)| b.first_window_error).collect();
        let time_reg: Vec<f64> = pairs.iter().map(|(a, _)| oracle_time(a)).collect();
        let time_alone: Vec<f64> = pairs.iter().map(|(_, b)| oracle_time(b)).collect();
        let (fr, fa) = (quantile(first_reg.iter().copied(), 0.9), quantile(first_alone.iter().copied(), 0.9));
        // The floor under any seed: the visit's own best constant coefficients.
        let fo = quantile(pairs.iter().map(|(a, _)| a.oracle_first_window_error), 0.9);
        let (tr, ta) = (quantile(time_reg.iter().copied(), 0.9), quantile(time_alone.iter().copied(), 0.9));
        let _ = writeln!(
            md,
            "| {n} | {accepted} / {} ({:.1} %) | {heavy_accepted} / {} | {} | {seeded} / {} | {fr:.3e} / {fa:.3e} ({:.2}) | {fo:.3e} ({:.2}) | {tr:.1} / {ta:.1} ({:.2}) |",
            honest.len(),
            pct(accepted, honest.len()),
            heavy.len(),
            lat.join(", "),
            pairs.len(),
            fr / fa,
            fo / fa,
            tr / ta
        );
        json.insert(
            format!("robots_{n}"),
            json!({
                "contributions_unchanged": honest.len(), "accepted_unchanged": accepted,
                "heavy_contributions": heavy.len(), "heavy_accepted": heavy_accepted,
                "version_latency_s": versions.iter().filter(|v| v.robots == n).map(|v| v.latency).collect::<Vec<_>>(),
                "paired_arrivals": pairs.len(), "seeded_arrivals": seeded,
                "first_window_error_p90": { "registry": fr, "alone": fa, "oracle": fo },
                "time_to_oracle_p90": { "registry": tr, "alone": ta },
            }),
        );
    }
    // The heavier robot: seeded against alone, over its arrivals where another robot was first.
    let heavy = paired(arrivals, |a| a.heavy && !a.first && !a.changed);
    let (hr, ha) = (
        mean(&heavy.iter().map(|(a, _)| a.first_window_error).collect::<Vec<_>>()),
        mean(&heavy.iter().map(|(_, b)| b.first_window_error).collect::<Vec<_>>()),
    );
    let _ = writeln!(md, "\nThe heavier robot ({} kg payload): first-2-s error over its {} arrivals after another robot, mean {hr:.3e} with the registry against {ha:.3e} alone ({}).", opts.payload, heavy.len(), if hr <= ha { "not made worse" } else { "MADE WORSE" });
    json.insert("heavy".into(), json!({ "arrivals": heavy.len(), "first_window_error_mean": { "registry": hr, "alone": ha } }));
    // Arrivals on wet turf.
    let wet = paired(arrivals, |a| a.changed && !a.first);
    let (wr, wa) =
        (quantile(wet.iter().map(|(a, _)| a.first_window_error), 0.9), quantile(wet.iter().map(|(_, b)| b.first_window_error), 0.9));
    if wet.is_empty() {
        // Arrivals are first visits; on this course they all begin before the change unless it comes early.
        let _ = writeln!(md, "Arrivals on wet turf: none (every robot's first visit of turf began before it got wet).");
    } else {
        let _ =
            writeln!(md, "Arrivals on wet turf ({}): first-2-s error p90 {wr:.3e} with the registry against {wa:.3e} alone.", wet.len());
    }
    // Calibration.
    let k = nis.first().map_or(0, |r| r.k);
    let _ = writeln!(
        md,
        "\nCalibration: {} pairs of two robots' final reports of one unchanged terrain, d^2 against chi-square({k}) (mean {k}; 0.1 % above the 0.999 quantile; PIT deciles {:.0} each):\n\n| covariance | d^2 mean | above the 0.999 quantile | PIT deciles |\n|---|---|---|---|",
        nis.len(),
        nis.len() as f64 / 10.0
    );
    let mut calibration = serde_json::Map::new();
    for (name, d2, pit) in [
        (
            "each robot's own (SegmentFit)",
            &(|r: &NisRow| r.d2) as &dyn Fn(&NisRow) -> f64,
            &(|r: &NisRow| r.pit) as &dyn Fn(&NisRow) -> f64,
        ),
        ("plus the registry's spread", &|r: &NisRow| r.d2_with_spread, &|r: &NisRow| r.pit_with_spread),
    ] {
        let deciles: Vec<usize> = (0..10).map(|d| nis.iter().filter(|r| ((pit(r) * 10.0).floor() as usize).min(9) == d).count()).collect();
        let mean_d2 = mean(&nis.iter().map(d2).collect::<Vec<_>>());
        let over = nis.iter().filter(|r| pit(r) > 0.999).count();
        let _ = writeln!(md, "| {name} | {mean_d2:.2} | {over} ({:.1} %) | {deciles:?} |", pct(over, nis.len()));
        calibration.insert(name.into(), json!({ "mean_d2": mean_d2, "above_0999": over, "pit_deciles": deciles }));
    }
    md.push('\n');
    json.insert("calibration".into(), json!({ "pairs": nis.len(), "k": k, "by_covariance": calibration }));
    // Knowledge: non-increasing with contributions?
    // (fleet size, seed, terrain) -> (contributions, held-out error).
    type ByRun = BTreeMap<(usize, usize, String), Vec<(u64, f64)>>;
    let mut series: ByRun = BTreeMap::new();
    for r in knowledge {
        series.entry((r.robots, r.run, r.terrain.clone())).or_default().push((r.contributions, r.held_out_error));
    }
    let (mut better, mut total) = (0, 0);
    for points in series.values() {
        if let (Some(first), Some(last)) = (points.first(), points.last()) {
            total += 1;
            better += usize::from(last.1 <= first.1);
        }
    }
    let _ = writeln!(md, "Knowledge: in {better} of {total} (fleet, seed, terrain) series the entry's held-out error after the last contribution is at most its error after the first (`knowledge.csv`, `knowledge.png`).");
    json.insert("knowledge".into(), json!({ "series": total, "final_not_worse": better }));
    let _ = writeln!(md, "Goals: accepted >= 95 %; new version <= 30 s; p90 ratios <= 0.2; heavy robot registry <= alone.");
    (md, serde_json::Value::Object(json))
}

fn plots(opts: &FleetOptions, arrivals: &[Arrival], nis: &[NisRow], knowledge: &[KnowledgeRow]) -> Result<()> {
    let categories: Vec<String> = opts.robots.iter().map(|n| format!("{n} robots")).collect();
    let methods = ["registry", "alone"];
    let by_size: Vec<Vec<(&Arrival, &Arrival)>> = opts.robots.iter().map(|&n| after_another(arrivals, n)).collect();
    let per = |f: &dyn Fn(&Arrival) -> f64| -> Vec<Vec<[f64; 3]>> {
        by_size
            .iter()
            .map(|pairs| {
                let reg: Vec<f64> = pairs.iter().map(|(a, _)| f(a)).collect();
                let alone: Vec<f64> = pairs.iter().map(|(_, b)| f(b)).collect();
                vec![p10_p50_p90(&reg), p10_p50_p90(&alone)]
            })
            .collect()
    };
    let mut first = per(&|a| a.first_window_error);
    // Beside them, the floor under any seed: each seeded visit's own oracle.
    for (pairs, bars) in by_size.iter().zip(&mut first) {
        bars.push(p10_p50_p90(&pairs.iter().map(|(a, _)| a.oracle_first_window_error).collect::<Vec<_>>()));
    }
    if first.iter().flatten().flatten().any(|v| v.is_finite() && *v > 0.0) {
        interval_chart_png(
            &opts.out.join("first_window_error.png"),
            &IntervalChart {
                title: "First 2 s on a terrain another robot crossed first (p10, median, p90)",
                y_label: "one-step squared error",
                categories: &categories,
                methods: &["registry", "alone", "a perfect seed (the visit's oracle)"],
                values: &first,
            },
        )?;
    }
    let time = per(&|a| oracle_time(a).max(0.05));
    if time.iter().flatten().flatten().any(|v| v.is_finite() && *v > 0.0) {
        interval_chart_png(
            &opts.out.join("time_to_oracle.png"),
            &IntervalChart {
                title: "Time to within 1.5x of the oracle (p10, median, p90; never = whole visit)",
                y_label: "s",
                categories: &categories,
                methods: &methods,
                values: &time,
            },
        )?;
    }
    if !nis.is_empty() {
        let sorted = |f: &dyn Fn(&NisRow) -> f64| -> Vec<(f64, f64)> {
            let mut pit: Vec<f64> = nis.iter().map(f).collect();
            pit.sort_by(f64::total_cmp);
            let m = pit.len() as f64;
            pit.iter().enumerate().map(|(i, p)| ((i as f64 + 0.5) / m, *p)).collect()
        };
        line_chart_png(
            &opts.out.join("calibration.png"),
            &LineChart {
                title: "Two robots' reports of one terrain: PIT of d^2 under chi-square(k), sorted",
                x_label: "uniform quantile",
                y_label: "F_chi2(d^2)",
                log_y: false,
                series: &[
                    Series { label: format!("each robot's own covariance ({} pairs)", nis.len()), points: sorted(&|r| r.pit) },
                    Series { label: "plus the registry's spread".into(), points: sorted(&|r| r.pit_with_spread) },
                    Series { label: "calibrated (diagonal)".into(), points: vec![(0.0, 0.0), (1.0, 1.0)] },
                ],
                markers: &[],
            },
        )?;
    }
    if !knowledge.is_empty() {
        let n = opts.robots.iter().copied().max().unwrap_or(0);
        let mut by_terrain: BTreeMap<&str, BTreeMap<u64, Vec<f64>>> = BTreeMap::new();
        for r in knowledge.iter().filter(|r| r.robots == n) {
            by_terrain.entry(r.terrain.as_str()).or_default().entry(r.contributions).or_default().push(r.held_out_error);
        }
        let series: Vec<Series> = by_terrain
            .into_iter()
            .map(|(t, pts)| Series { label: t.to_owned(), points: pts.into_iter().map(|(c, v)| (c as f64, mean(&v))).collect() })
            .collect();
        line_chart_png(
            &opts.out.join("knowledge.png"),
            &LineChart {
                title: &format!("Entry's error on a held-out visit against contributions fused ({n} robots, mean over seeds)"),
                x_label: "contributions fused",
                y_label: "one-step squared error",
                log_y: true,
                series: &series,
                markers: &[],
            },
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_course_validates_and_has_what_the_evaluation_needs() {
        for n in [2, 4, 8] {
            let doc = course(n, 2, 40.0, 25.0);
            let s = grip_world::Scenario::from_json(&doc.to_string(), "course").unwrap();
            assert_eq!(s.robots.len(), n);
            let terrains: Vec<&str> = s.regions.iter().map(|r| r.terrain.as_str()).chain([s.ground.terrain.as_str()]).collect();
            for t in ["pavement", CHANGING, "gravel", "ice"] {
                assert!(terrains.contains(&t), "{t} missing");
            }
            assert_eq!(s.friction_changes.len(), 1);
            let heavy: Vec<&str> = s.robots.iter().filter(|r| r.payload > 0.0).map(|r| r.name.as_str()).collect();
            assert_eq!(heavy, if n >= 4 { vec!["robot-2"] } else { vec![] });
            // Every lane lies inside the strips.
            for r in &s.robots {
                assert!(r.waypoints.iter().all(|w| w[1] > -2.0 && w[1] < LANE * (n - 1) as f64 + 2.0));
                assert_eq!(r.waypoints.len(), 2 * 18);
            }
        }
    }

    #[test]
    fn chi_square_cdf_inverts_the_quantile() {
        for k in [1, 4, 8] {
            for p in [0.05, 0.5, 0.9, 0.999] {
                let x = grip_rls::chi_square_quantile(p, k);
                assert!((chi_square_cdf(x, k) - p).abs() < 1e-6, "k {k} p {p}");
            }
        }
        assert_eq!(chi_square_cdf(0.0, 3), 0.0);
        assert_eq!(chi_square_cdf(1e9, 3), 1.0);
    }

    #[test]
    fn quantiles_interpolate_and_skip_non_finite() {
        assert_eq!(quantile([1.0, 2.0, 3.0, 4.0, 5.0], 0.9), 4.6);
        assert_eq!(quantile([f64::NAN, 2.0], 0.9), 2.0);
        assert!(quantile(std::iter::empty(), 0.5).is_nan());
    }
}
