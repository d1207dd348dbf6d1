//! Operator commands: query, watch, registry, goal. Each opens a Zenoh
//! peer that connects to the local fleet (or wherever --connect /
//! --zenoh-config say), asks, prints and leaves.
//!
//! One file: the four operator commands share the runtime, the printing of
//! vectors and matrices and the check that something answered; about 30
//! of the lines are tests.

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use grip_proto::msg::{
    CoeffEstimate, ContributionOutcome, ContributionRecord, EstimatorState, Goal, PlanStatus, PlanSummary, RegistryEntry,
};
use grip_proto::{decode, Keys, Message, ModelId, SCHEMA_VERSION};
use grip_runtime::net::{open_session, Role};
use grip_runtime::zenoh::Session;
use grip_runtime::{get_all, get_one, put_json, CommonArgs};
use std::collections::VecDeque;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `grip query`.
#[derive(Debug, Args)]
pub struct QueryArgs {
    /// The robot whose estimator to ask.
    pub robot: String,
    /// Print the raw EstimatorState JSON (for scripts).
    #[arg(long)]
    pub json: bool,
    /// Seconds to wait for the estimator.
    #[arg(long, default_value_t = 3.0)]
    pub timeout: f64,
    /// Fleet name and Zenoh endpoints (default: connect to the local fleet).
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Arguments of `grip watch`.
#[derive(Debug, Args)]
pub struct WatchArgs {
    /// The robot to watch.
    pub robot: String,
    /// Stop after this many updates (default: until Ctrl-C).
    #[arg(long)]
    pub count: Option<usize>,
    /// One JSON object per line instead of the view, for scripts:
    /// `{"coeffs": CoeffEstimate}` for every estimate and `{"plan":
    /// PlanSummary}` for every plan, as they arrive.
    #[arg(long)]
    pub json: bool,
    /// Fleet name and Zenoh endpoints (default: connect to the local fleet).
    #[command(flatten)]
    pub common: CommonArgs,
}

/// `grip registry`: read the fleet's coefficient registry, or export and
/// import its database file.
#[derive(Debug, Subcommand)]
pub enum RegistryCommand {
    /// Every entry: model, terrain, revision, contributors, trace of P.
    List {
        /// Print the entries as JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Fleet name and Zenoh endpoints (default: connect to the local fleet).
        #[command(flatten)]
        common: CommonArgs,
    },
    /// One entry with alpha and P.
    Show {
        /// The entry's model id, as `grip registry list` prints it.
        model: String,
        /// The entry's terrain.
        terrain: String,
        /// Print the entry as JSON.
        #[arg(long)]
        json: bool,
        /// Fleet name and Zenoh endpoints (default: connect to the local fleet).
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Who contributed what to an entry, and what came of it.
    History {
        /// The entry's model id, as `grip registry list` prints it.
        model: String,
        /// The entry's terrain.
        terrain: String,
        /// Print the records as JSON, oldest first.
        #[arg(long)]
        json: bool,
        /// Fleet name and Zenoh endpoints (default: connect to the local fleet).
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Write a registry database file as a snapshot (JSON Lines, one
    /// stored value a line). Reads the file, not the network: stop the
    /// registry first, or use the backup it takes at every start
    /// (`<db>.backup.jsonl`). Unreadable values are left out and named,
    /// and the exit status says so.
    Export {
        /// The registry's database file.
        #[arg(long, value_name = "FILE")]
        db: PathBuf,
        /// Where to write the snapshot (default: standard output).
        #[arg(long, short, value_name = "FILE")]
        output: Option<PathBuf>,
    },
    /// Build a new registry database file from a snapshot (`export`'s
    /// output or a start-up backup), all or nothing; refuses a file that
    /// exists.
    Import {
        /// The database file to create.
        #[arg(long, value_name = "FILE")]
        db: PathBuf,
        /// The snapshot to read.
        snapshot: PathBuf,
    },
}

/// Arguments of `grip goal`.
#[derive(Debug, Args)]
pub struct GoalArgs {
    /// The robot to send.
    pub robot: String,
    /// Goal x (m) in the world frame.
    pub x: f64,
    /// Goal y (m) in the world frame.
    pub y: f64,
    /// Distance (m) at which the goal counts as reached.
    #[arg(long, default_value_t = 0.5)]
    pub tolerance: f64,
    /// Fleet name and Zenoh endpoints (default: connect to the local fleet).
    #[command(flatten)]
    pub common: CommonArgs,
}

const TIMEOUT: Duration = Duration::from_secs(3);

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("starting the async runtime")
}

/// Opens a session, waits briefly for the link, runs `f`, closes.
pub(crate) fn with_session<T>(common: &CommonArgs, f: impl AsyncFnOnce(&Session, &Keys) -> Result<T>) -> Result<T> {
    runtime()?.block_on(async {
        let keys = Keys::new(&common.fleet)?;
        let session = open_session(&common.net, Role::Connect).await?;
        // A peer's connect completes in the background; give it a moment.
        for _ in 0..20 {
            if session.info().peers_zid().await.next().is_some() || session.info().routers_zid().await.next().is_some() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let out = f(&session, &keys).await;
        let _ = session.close().await;
        out
    })
}

fn json<M: Message>(m: &M) -> Result<String> {
    serde_json::to_string_pretty(m).context("encoding JSON")
}

fn vector(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:>9.4}")).collect();
    format!("[{}]", parts.join(" "))
}

fn matrix(p: &[f64], k: usize) -> String {
    (0..k).map(|i| format!("    {}", vector(&p[i * k..(i + 1) * k]))).collect::<Vec<_>>().join("\n")
}

/// Runs `grip query`: asks the robot's estimator for its state and prints
/// it (alpha, P, innovation, counters) or its JSON.
pub fn query(a: QueryArgs) -> Result<()> {
    if !(a.timeout > 0.0 && a.timeout.is_finite()) {
        bail!("--timeout {} must be > 0", a.timeout);
    }
    let state: EstimatorState = with_session(&a.common, async |s, keys| {
        get_one(s, &keys.state(&a.robot)?, None, Duration::from_secs_f64(a.timeout))
            .await
            .with_context(|| format!("querying robot {}", a.robot))
    })?;
    if a.json {
        println!("{}", json(&state)?);
        return Ok(());
    }
    let k = state.alpha.len();
    println!("robot {}   model {}   status {:?}", state.robot, state.model_id, state.status);
    println!("terrain {:?}   segment {} ({} samples)   seeded {:?}", state.terrain, state.segment, state.segment_samples, state.seeded);
    println!("alpha {}", vector(&state.alpha));
    println!("P (trace {:.4e})\n{}", state.covariance_trace, matrix(&state.covariance, k));
    let i = &state.innovation;
    println!(
        "innovation: last NIS {:.2}, mean NIS {:.2} (dof {}), mean one-step error {:.3e}",
        i.last_nis, i.mean_nis, i.dof, i.mean_prediction_error
    );
    let counters: Vec<String> = state.counters.iter().map(|(k, v)| format!("{k}={v}")).collect();
    println!("counters: {}", counters.join(" "));
    Ok(())
}

fn sparkline(values: &VecDeque<f64>) -> String {
    const BARS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];
    let logs: Vec<f64> = values.iter().map(|v| v.max(1e-12).log10()).collect();
    let (lo, hi) = logs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
    logs.iter().map(|v| BARS[(((v - lo) / (hi - lo).max(1e-9)) * 7.0).round().clamp(0.0, 7.0) as usize]).collect()
}

/// Runs `grip watch`: the robot's estimates and plans as they arrive, as a
/// six-line view (redrawn in place on a terminal) or JSON lines, until
/// Ctrl-C or `--count` estimates.
pub fn watch(a: WatchArgs) -> Result<()> {
    with_session(&a.common, async |s, keys| {
        let sub = s.declare_subscriber(keys.coeffs(&a.robot)?).await.map_err(|e| anyhow!("subscribe: {e}"))?;
        let plans = s.declare_subscriber(keys.plan(&a.robot)?).await.map_err(|e| anyhow!("subscribe: {e}"))?;
        let mut errors = VecDeque::new();
        let mut seen = 0usize;
        let mut plan: Option<PlanSummary> = None;
        let mut out = std::io::stdout();
        // Cursor moves only on a terminal: piped, each update is a plain block.
        let redraw = !a.json && out.is_terminal();
        eprintln!("watching {} (Ctrl-C to stop)", a.robot);
        loop {
            let sample = tokio::select! {
                s = sub.recv_async() => s.map_err(|e| anyhow!("subscription closed: {e}"))?,
                p = plans.recv_async() => {
                    let p = p.map_err(|e| anyhow!("subscription closed: {e}"))?;
                    let Ok(p) = decode::<PlanSummary>(&p.payload().to_bytes()) else { continue };
                    if a.json {
                        writeln!(out, "{}", serde_json::json!({ "plan": p }))?;
                        out.flush()?;
                    }
                    plan = Some(p);
                    continue;
                }
                _ = grip_runtime::shutdown_signal() => return Ok(()),
            };
            let Ok(c) = decode::<CoeffEstimate>(&sample.payload().to_bytes()) else { continue };
            if a.json {
                writeln!(out, "{}", serde_json::json!({ "coeffs": c }))?;
            } else {
                if errors.len() == 60 {
                    errors.pop_front();
                }
                errors.push_back(c.prediction_error);
                // On a terminal, redraw the same six lines in place.
                let (up, clear) = if redraw { ("\x1b[6A", "\x1b[2K") } else { ("", "") };
                if seen > 0 {
                    write!(out, "{up}")?;
                }
                for line in view_lines(&c, &errors, plan.as_ref()) {
                    writeln!(out, "{clear}{line}")?;
                }
            }
            out.flush()?;
            seen += 1;
            if a.count.is_some_and(|n| seen >= n) {
                return Ok(());
            }
        }
    })
}

/// The six lines of `grip watch` for one estimate.
fn view_lines(c: &CoeffEstimate, errors: &VecDeque<f64>, plan: Option<&PlanSummary>) -> [String; 6] {
    [
        format!(
            "seq {:>6}  terrain {:<10} segment samples {:>5}  seeded {:?}",
            c.seq,
            c.terrain.as_deref().unwrap_or("?"),
            c.segment_samples,
            c.seeded.as_ref().map(|s| &s.terrain)
        ),
        format!("alpha {}", vector(&c.alpha)),
        format!("trace P {:>10.4e}   NIS {:>8.2}   outcome {:?}", c.covariance_trace(), c.nis, c.outcome),
        format!("one-step error {:>10.3e}", c.prediction_error),
        format!("last 60 (log) {}", sparkline(errors)),
        plan.map_or_else(|| "plan: none heard yet".to_owned(), plan_line),
    ]
}

/// The liveliness tokens of the fleet (`grip/<fleet>/alive/<service>/<instance>`), sorted.
pub(crate) async fn alive(session: &Session, keys: &Keys) -> Result<Vec<String>> {
    let replies = session.liveliness().get(keys.alive_all()).timeout(TIMEOUT).await.map_err(|e| anyhow!("liveliness query: {e}"))?;
    let mut alive = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            alive.push(sample.key_expr().as_str().to_owned());
        }
    }
    alive.sort();
    Ok(alive)
}

/// An empty answer from the registry is "no entries" only when a registry
/// is alive to give it; otherwise nothing answered, which is an error.
async fn registry_answered(session: &Session, keys: &Keys) -> Result<()> {
    let registries = alive(session, keys).await?.into_iter().filter(|k| k.contains("/alive/registry/")).count();
    if registries == 0 {
        bail!("no registry answered in fleet {:?} (is it running, and are you connected to it?)", keys.fleet());
    }
    Ok(())
}

/// The planner's last word: what it did, and the risk it took where it plans over P.
fn plan_line(p: &PlanSummary) -> String {
    let status = match &p.status {
        PlanStatus::Driving => "driving".to_owned(),
        PlanStatus::Reached => "reached".to_owned(),
        PlanStatus::Stopped(why) => format!("stopped ({why})"),
    };
    let risk = p.uncertainty.as_ref().map_or_else(
        || "   uncertainty ignored".to_owned(),
        |u| {
            format!(
                "   {} over {} draws: cost spread {:.3}, trace P {:.3e}, speed limit {:.2} m/s",
                u.method, u.draws, u.cost_spread, u.trace_covariance, u.speed_limit
            )
        },
    );
    format!("plan {status}, cost {:.2}, command [{:.2}, {:.2}]{risk}", p.cost, p.command[0], p.command[1])
}

fn model_id(s: &str) -> Result<ModelId> {
    ModelId::try_from(s.to_owned()).map_err(|e| anyhow!("{e}"))
}

fn trace(e: &RegistryEntry) -> f64 {
    grip_proto::msg::trace(&e.covariance, e.alpha.len())
}

/// Runs the `grip registry` subcommand: `list`, `show` and `history` ask the
/// registry over Zenoh; `export` and `import` work on a database file.
pub fn registry(c: RegistryCommand) -> Result<()> {
    match c {
        RegistryCommand::Export { db, output } => {
            let store = grip_registry::Store::open(&db)
                .with_context(|| format!("opening {} (a running registry holds it: stop it, or use its start-up backup)", db.display()))?;
            let exported = match &output {
                Some(path) => store.export_to(path)?,
                None => {
                    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
                    let exported = store.export(&mut out)?;
                    std::io::Write::flush(&mut out).context("writing the snapshot")?;
                    exported
                }
            };
            let to = output.as_ref().map_or("standard output".to_owned(), |p| p.display().to_string());
            eprintln!("exported {} to {to}", exported.counts);
            for e in &exported.unreadable {
                eprintln!("left out: {e}");
            }
            if !exported.unreadable.is_empty() {
                bail!("{} stored values were unreadable and are not in the snapshot (named above)", exported.unreadable.len());
            }
            Ok(())
        }
        RegistryCommand::Import { db, snapshot } => {
            let file = std::fs::File::open(&snapshot).with_context(|| format!("opening {}", snapshot.display()))?;
            let counts = grip_registry::store::import(&db, std::io::BufReader::new(file))
                .with_context(|| format!("importing {} into {}", snapshot.display(), db.display()))?;
            eprintln!("imported {counts} into {}", db.display());
            Ok(())
        }
        RegistryCommand::List { json: as_json, common } => {
            let entries = with_session(&common, async |s, keys| {
                let entries = get_all::<RegistryEntry>(s, &keys.registry_entries(None), None, TIMEOUT).await?;
                if entries.is_empty() {
                    registry_answered(s, keys).await?;
                }
                Ok(entries)
            })?;
            let mut good: Vec<RegistryEntry> = Vec::new();
            for e in entries {
                match e {
                    Ok((_, entry)) => good.push(entry),
                    Err(e) => eprintln!("warning: {e:#}"),
                }
            }
            good.sort_by(|a, b| (&a.model_id, &a.terrain).cmp(&(&b.model_id, &b.terrain)));
            if as_json {
                println!("{}", serde_json::to_string_pretty(&good)?);
                return Ok(());
            }
            println!(
                "{:<32}  {:<12} {:>3} {:>4} {:>6} {:>11} {:>10}  contributors",
                "model", "terrain", "ver", "rev", "contr", "trace P", "drift/s"
            );
            for e in &good {
                println!(
                    "{:<32}  {:<12} {:>3} {:>4} {:>6} {:>11.4e} {:>10.2e}  {}",
                    e.model_id,
                    e.terrain,
                    e.version,
                    e.revision,
                    e.contributions,
                    trace(e),
                    e.drift,
                    e.contributors.join(",")
                );
            }
            if good.is_empty() {
                println!("(no entries yet)");
            }
            Ok(())
        }
        RegistryCommand::Show { model, terrain, json: as_json, common } => {
            let model = model_id(&model)?;
            let e: RegistryEntry =
                with_session(&common, async |s, keys| get_one(s, &keys.registry_entry(&model, &terrain)?, None, TIMEOUT).await)?;
            if as_json {
                println!("{}", json(&e)?);
                return Ok(());
            }
            println!(
                "model {}   terrain {}   version {}   revision {}   contributions {} from {}",
                e.model_id,
                e.terrain,
                e.version,
                e.revision,
                e.contributions,
                e.contributors.join(",")
            );
            let age = (grip_runtime::unix_now() - e.updated).max(0.0);
            println!("drift {:.3e} per coefficient per s; last confirmed {age:.1} s ago", e.drift);
            println!("alpha {}", vector(&e.alpha));
            println!("P (trace {:.4e})\n{}", trace(&e), matrix(&e.covariance, e.alpha.len()));
            Ok(())
        }
        RegistryCommand::History { model, terrain, json: as_json, common } => {
            let model = model_id(&model)?;
            let records = with_session(&common, async |s, keys| {
                let records = history(s, &keys.registry_history(&model, &terrain)?).await?;
                if records.is_empty() {
                    registry_answered(s, keys).await?;
                }
                Ok(records)
            })?;
            if as_json {
                println!("{}", serde_json::to_string_pretty(&records)?);
                return Ok(());
            }
            println!("{:>14}  {:<12} {:>7} {:>3} {:>5}  outcome", "received", "robot", "samples", "ver", "rev");
            for r in &records {
                let outcome = match &r.outcome {
                    ContributionOutcome::Created => "created".to_owned(),
                    ContributionOutcome::Fused => "fused".to_owned(),
                    ContributionOutcome::NewVersion => format!("new version {}", r.version_after),
                    ContributionOutcome::Rejected(why) => format!("rejected: {why}"),
                };
                println!(
                    "{:>14.3}  {:<12} {:>7} {:>3} {:>5}  {outcome}",
                    r.received, r.contribution.robot, r.contribution.samples, r.version_after, r.revision_after
                );
            }
            Ok(())
        }
    }
}

/// The registry answers a history query with one reply per record, oldest first.
async fn history(session: &Session, selector: &str) -> Result<Vec<ContributionRecord>> {
    get_all::<ContributionRecord>(session, selector, None, TIMEOUT).await?.into_iter().map(|r| r.map(|(_, rec)| rec)).collect()
}

/// Runs `grip goal`: publishes a one-waypoint goal for the robot's planner.
pub fn goal(a: GoalArgs) -> Result<()> {
    let goal = Goal { schema_version: SCHEMA_VERSION, robot: a.robot.clone(), waypoints: vec![[a.x, a.y]], tolerance: a.tolerance };
    goal.validate().map_err(|(field, why)| anyhow!("goal {field}: {why}"))?;
    with_session(&a.common, async |s, keys| {
        put_json(s, &keys.goal(&a.robot)?, &goal).await?;
        // Let the sample leave before the session closes.
        tokio::time::sleep(Duration::from_millis(200)).await;
        Ok(())
    })?;
    println!("sent goal ({}, {}) to {}", a.x, a.y, a.robot);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use grip_proto::msg::PlanUncertainty;

    #[test]
    fn the_plan_line_shows_the_risk_the_plan_took() {
        let mut p = PlanSummary {
            schema_version: SCHEMA_VERSION,
            robot: "a".into(),
            seq: 1,
            stamp: 0.0,
            status: PlanStatus::Driving,
            command: [0.8, -0.1],
            cost: 12.5,
            iteration_ms: 10.0,
            samples: 256,
            horizon: 20,
            nominal: vec![],
            waypoint: 0,
            model_id: None,
            odometry_stamp: None,
            fallback: None,
            uncertainty: None,
        };
        assert!(plan_line(&p).ends_with("uncertainty ignored"), "{}", plan_line(&p));
        p.uncertainty =
            Some(PlanUncertainty { method: "cvar".into(), trace_covariance: 0.25, draws: 5, cost_spread: 3.5, speed_limit: 1.5 });
        let line = plan_line(&p);
        assert!(line.contains("cvar over 5 draws: cost spread 3.500, trace P 2.500e-1"), "{line}");
        p.status = PlanStatus::Stopped("no goal".into());
        assert!(plan_line(&p).starts_with("plan stopped (no goal)"));
    }
}
