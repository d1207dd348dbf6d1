//! `grip fleet up`: the whole local fleet in one process (plant, ingest,
//! estimator, registry, planner sharing one Zenoh session; nothing else
//! installed), with a live status line and, at the end, a summary, a CSV and
//! a plot of each robot's one-step prediction error per terrain segment.
//! `grip fleet status`: who is alive (liveliness tokens) and their health.

use crate::local_fleet::LocalFleet;
use crate::recorder::{segments, CommandLatency, Recorder, Segment};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use grip_eval::plot::{line_chart_png, LineChart, Series};
use grip_eval::stats::quantile_nearest_rank;
use grip_fe::Checkpoint;
use grip_proto::msg::Health;
use grip_proto::Keys;
use grip_runtime::net::{open_session, Role};
use grip_runtime::{get_all, CommonArgs};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `grip fleet`: run the local fleet, ask who is alive, or publish a synthetic one.
#[derive(Debug, Subcommand)]
pub enum FleetCommand {
    /// Run plant, ingest, estimator, registry and planner for every robot of a
    /// scenario in this process (default: two robots driving over grass onto ice).
    Up(UpArgs),
    /// Which services are alive, and their health counters.
    Status(StatusArgs),
    /// Publish N synthetic robots' odometry, estimates and plans at the real
    /// services' rates (load for the live page, `grip watch`, recorders).
    Synthetic(crate::synthetic::SyntheticArgs),
}

/// Arguments of `grip fleet up`.
#[derive(Debug, Args)]
pub struct UpArgs {
    /// Scenario file (JSON, see grip_world::Scenario); default: the built-in demo.
    pub config: Option<PathBuf>,
    /// Model checkpoint directory; default: the skid-steer model built into grip.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Stop after this many seconds and write the summary (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Output folder: summary.json, coeffs.csv, error_over_time.png, registry.redb.
    #[arg(long, default_value = "runs/fleet")]
    pub out: PathBuf,
    /// Robots adapt alone: no registry seeding (the paper's setting).
    #[arg(long)]
    pub no_registry: bool,
    /// Keep the registry database from a previous run instead of starting empty.
    #[arg(long)]
    pub keep_registry: bool,
    /// The plant sends no terrain labels: changes are found from innovations.
    #[arg(long)]
    pub no_terrain_labels: bool,
    /// Planners plan on their timer alone, not when fresh odometry arrives
    /// (the planner's --on-timer: the behaviour before, for latency comparisons).
    #[arg(long)]
    pub planner_on_timer: bool,
    /// Serve the operators' live fleet page (and the gateway's read-only
    /// HTTP API) on this loopback address; open http://ADDR/ in a browser.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8000")]
    pub page: std::net::SocketAddr,
    /// No page.
    #[arg(long, conflicts_with = "page")]
    pub no_page: bool,
    /// Fleet name, instance and Zenoh endpoints; without any, the session
    /// listens on the default loopback endpoint.
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Arguments of `grip fleet status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// Print the live keys and health replies as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Fleet name and Zenoh endpoints; without any, the session connects to
    /// the default loopback endpoint.
    #[command(flatten)]
    pub common: CommonArgs,
}

const EMBEDDED_WEIGHTS: &[u8] = include_bytes!("../../../models/skid-fe/weights.safetensors");
const EMBEDDED_MANIFEST: &str = include_str!("../../../models/skid-fe/manifest.json");

/// The skid-steer model compiled into grip (models/skid-fe).
pub fn embedded_model() -> Result<Checkpoint> {
    Checkpoint::decode(EMBEDDED_WEIGHTS, EMBEDDED_MANIFEST).context("decoding the embedded skid-steer model")
}

/// Runs the `grip fleet` subcommand.
pub fn run(c: FleetCommand) -> Result<()> {
    match c {
        FleetCommand::Up(a) => up(a),
        FleetCommand::Status(a) => status(a),
        FleetCommand::Synthetic(a) => crate::synthetic::run(a),
    }
}

fn up(a: UpArgs) -> Result<()> {
    if let Some(d) = a.duration {
        if !(d > 0.0 && d.is_finite()) {
            bail!("--duration {d} must be > 0 seconds");
        }
    }
    if !a.no_page && !a.page.ip().is_loopback() {
        bail!(
            "--page {}: the local fleet's page has no token, so it listens on loopback only (grip-router --rest with --rest-token-file serves it to a network)",
            a.page
        );
    }
    let scenario = grip_plant::load_scenario(a.config.as_ref())?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let model_dir = match &a.model {
        Some(m) => m.clone(),
        None => {
            let dir = a.out.join("model");
            embedded_model()?.save(&dir)?;
            dir
        }
    };
    let checkpoint = Checkpoint::load(&model_dir).with_context(|| format!("loading model {}", model_dir.display()))?;
    let db = a.out.join("registry.redb");
    if !a.keep_registry && db.exists() {
        std::fs::remove_file(&db).with_context(|| format!("removing the previous registry {}", db.display()))?;
    }
    let robots: Vec<String> = scenario.robots.iter().map(|r| r.name.clone()).collect();
    let hosting = grip_runtime::HostingArgs { robots: robots.clone(), ..Default::default() };
    let plant = grip_plant::PlantOptions { scenario: a.config.clone(), no_terrain_labels: a.no_terrain_labels, ..Default::default() };
    let ingest = grip_ingest::IngestOptions { hosting: hosting.clone(), dt: checkpoint.manifest.dt, ..Default::default() };
    let estimator = grip_estimator::EstimatorOptions {
        hosting,
        // The only estimator of this fleet: no other to hand a robot over from.
        handover_timeout_ms: 0,
        no_registry: a.no_registry,
        ..grip_estimator::EstimatorOptions::new(&model_dir)
    };
    let registry = grip_registry::RegistryOptions { db, models: vec![checkpoint.id().clone()], ..Default::default() };
    let planner = grip_planner::PlannerOptions {
        robots: robots.clone(),
        scenario: a.config.clone(),
        on_timer: a.planner_on_timer,
        ..grip_planner::PlannerOptions::new(&model_dir)
    };

    grip_runtime::init_tracing();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let keys = Keys::new(&a.common.fleet)?;
        let session = open_session(&a.common.net, Role::Listen).await?;
        let mut fleet = LocalFleet::new(session.clone(), keys.clone());
        fleet.registry(registry).await?;
        fleet.estimator(estimator);
        fleet.ingest(ingest);
        fleet.planner(planner);
        fleet.plant(plant);
        let page = if a.no_page { None } else { serve_page(&mut fleet, &session, &keys, a.page).await };
        let recorder = Recorder::start(&session, &keys, &robots).await?;
        println!(
            "fleet {:?} up: scenario {:?}, {} robots, model {} (k = {}); operators connect to {}",
            keys.fleet(),
            scenario.name,
            scenario.robots.len(),
            checkpoint.id(),
            checkpoint.model.num_basis(),
            grip_runtime::net::DEFAULT_ENDPOINT
        );
        if let Some(addr) = page {
            println!("the fleet's live page: http://{addr}/");
        }
        println!("try: grip query {0}   grip watch {0}   grip registry list   grip fleet status", scenario.robots[0].name);
        let started = Instant::now();
        let deadline = a.duration.map(Duration::from_secs_f64);
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        let outcome: Result<()> = loop {
            tokio::select! {
                _ = tick.tick() => {
                    status_line(&recorder, started.elapsed().as_secs_f64());
                    if deadline.is_some_and(|d| started.elapsed() >= d) { break Ok(()); }
                }
                ended = fleet.ended() => break Err(ended),
                _ = grip_runtime::shutdown_signal() => break Ok(()),
            }
        };
        println!();
        let records = recorder.snapshot();
        let lat = recorder.latencies_ms();
        let cmd_lat = recorder.command_latencies();
        write_report(&a.out, &records, &segments(&records), &lat, &cmd_lat)?;
        fleet.abort_all();
        let _ = session.close().await;
        outcome
    })
}

/// The gateway with the live page on `addr`, beside the fleet; where the
/// port is taken the fleet runs without it (and says so).
async fn serve_page(
    fleet: &mut LocalFleet,
    session: &grip_runtime::zenoh::Session,
    keys: &Keys,
    addr: std::net::SocketAddr,
) -> Option<std::net::SocketAddr> {
    match tokio::net::TcpListener::bind(addr).await {
        Ok(listener) => {
            let gateway = grip_router::rest::Gateway::new(session.clone(), keys, grip_runtime::Counters::default(), Duration::from_secs(2));
            fleet.spawn("page", gateway.serve(listener));
            Some(addr)
        }
        Err(e) => {
            eprintln!("no live page: --page {addr}: {e} (choose another address with --page, or --no-page)");
            None
        }
    }
}

fn status_line(recorder: &Recorder, t: f64) {
    let records = recorder.snapshot();
    let mut robots: Vec<&str> = records.iter().map(|r| r.robot.as_str()).collect();
    robots.sort_unstable();
    robots.dedup();
    let parts: Vec<String> = robots
        .iter()
        .filter_map(|name| records.iter().rev().find(|r| r.robot == *name))
        .map(|r| {
            format!("{} {} err {:.1e} trP {:.2e}", r.robot, r.terrain.as_deref().unwrap_or("?"), r.prediction_error, r.covariance_trace)
        })
        .collect();
    print!("\r\x1b[2K{t:>5.0} s  {}", parts.join(" | "));
    let _ = std::io::stdout().flush();
}

/// p50, p99 and count, as summary.json holds them.
fn percentiles(v: &[f64]) -> serde_json::Value {
    serde_json::json!({ "p50": quantile_nearest_rank(v, 0.5), "p99": quantile_nearest_rank(v, 0.99), "count": v.len() })
}

fn write_report(
    out: &Path,
    records: &[crate::recorder::Record],
    segs: &[Segment],
    latencies_ms: &[f64],
    commands: &[CommandLatency],
) -> Result<()> {
    let (p50, p99) = (quantile_nearest_rank(latencies_ms, 0.5), quantile_nearest_rank(latencies_ms, 0.99));
    let total: Vec<f64> = commands.iter().map(|c| c.total_ms).collect();
    let compute: Vec<f64> = commands.iter().map(|c| c.compute_ms).collect();
    let rest: Vec<f64> = commands.iter().map(|c| c.total_ms - c.compute_ms).collect();
    let mut csv = String::from("t,robot,seq,terrain,prediction_error,covariance_trace,nis,seeded_from\n");
    for r in records {
        csv.push_str(&format!(
            "{:.3},{},{},{},{:.6e},{:.6e},{:.4},{}\n",
            r.t,
            r.robot,
            r.seq,
            r.terrain.as_deref().unwrap_or(""),
            r.prediction_error,
            r.covariance_trace,
            r.nis,
            r.seeded_from.as_deref().unwrap_or("")
        ));
    }
    std::fs::write(out.join("coeffs.csv"), csv).context("writing coeffs.csv")?;
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "segments": segs,
            "odometry_to_estimate_ms": percentiles(latencies_ms),
            // Odometry published -> the command of the plan that started from it published.
            "odometry_to_command_ms": percentiles(&total),
            // Of it: the MPPI iteration, and the rest (waiting for the 10 Hz tick, handing over, publishing).
            "odometry_to_command_compute_ms": percentiles(&compute),
            "odometry_to_command_rest_ms": percentiles(&rest),
        }))?,
    )
    .context("writing summary.json")?;
    println!(
        "{:<10} {:<8} {:>8} {:>8} {:>16} {:>14}  seeded from",
        "robot", "terrain", "start s", "samples", "first 2 s error", "later error"
    );
    for g in segs {
        println!(
            "{:<10} {:<8} {:>8.1} {:>8} {:>16.3e} {:>14.3e}  {}",
            g.robot,
            g.terrain.as_deref().unwrap_or("?"),
            g.start_t,
            g.samples,
            g.first_window_error,
            g.later_error,
            g.seeded_from.as_deref().unwrap_or("-")
        );
    }
    let mut robots: Vec<&str> = records.iter().map(|r| r.robot.as_str()).collect();
    robots.sort_unstable();
    robots.dedup();
    let series: Vec<Series> = robots
        .iter()
        .map(|name| Series {
            label: name.to_string(),
            points: records.iter().filter(|r| r.robot == *name && r.prediction_error > 0.0).map(|r| (r.t, r.prediction_error)).collect(),
        })
        .collect();
    let markers: Vec<(f64, String)> = segs
        .iter()
        .filter(|g| g.start_t > 0.5)
        .map(|g| (g.start_t, format!("{} -> {}", g.robot, g.terrain.as_deref().unwrap_or("?"))))
        .collect();
    if !records.is_empty() {
        line_chart_png(
            &out.join("error_over_time.png"),
            &LineChart {
                title: "one-step prediction error per robot (registry seeding on terrain change)",
                x_label: "time (s)",
                y_label: "squared error",
                log_y: true,
                series: &series,
                markers: &markers,
            },
        )?;
    }
    println!("odometry -> estimate latency over Zenoh: p50 {p50:.2} ms, p99 {p99:.2} ms ({} estimates)", latencies_ms.len());
    let q = |v: &[f64]| (quantile_nearest_rank(v, 0.5), quantile_nearest_rank(v, 0.99));
    let ((t50, t99), (c50, c99), (r50, r99)) = (q(&total), q(&compute), q(&rest));
    println!(
        "odometry -> command latency over Zenoh: p50 {t50:.1} ms, p99 {t99:.1} ms ({} commands); \
         of it MPPI p50 {c50:.1} ms, p99 {c99:.1} ms, waiting for the tick and the rest p50 {r50:.1} ms, p99 {r99:.1} ms",
        commands.len()
    );
    println!("wrote {}/summary.json, coeffs.csv, error_over_time.png", out.display());
    Ok(())
}

fn status(a: StatusArgs) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async {
        let keys = Keys::new(&a.common.fleet)?;
        let session = open_session(&a.common.net, Role::Connect).await?;
        tokio::time::sleep(Duration::from_millis(300)).await;
        let alive = crate::operator::alive(&session, &keys).await?;
        let health = get_all::<Health>(&session, &keys.health_all(), None, Duration::from_secs(2)).await?;
        let health: Vec<Health> = health.into_iter().filter_map(|h| h.ok().map(|(_, h)| h)).collect();
        let _ = session.close().await;
        if a.json {
            println!("{}", serde_json::to_string_pretty(&serde_json::json!({ "alive": alive, "health": health }))?);
        }
        if alive.is_empty() {
            bail!("nothing alive in fleet {:?} (is `grip fleet up` running, and are you connected to it?)", keys.fleet());
        }
        if a.json {
            return Ok(());
        }
        for key in &alive {
            let parts: Vec<&str> = key.rsplitn(3, '/').collect();
            let (instance, service) = (parts[0], parts.get(1).copied().unwrap_or("?"));
            let h = health.iter().find(|h| h.service == service && h.instance == instance);
            let detail = h.map_or("no health reply".to_owned(), |h| {
                let mut c: Vec<String> =
                    h.counters.iter().filter(|(k, _)| !k.starts_with("queries")).take(6).map(|(k, v)| format!("{k}={v}")).collect();
                // Gauges (iteration and call times) after the counters.
                c.extend(h.gauges.iter().map(|(k, v)| format!("{k}={v:.1}")));
                format!("up {:.0} s, {:?}, {}", h.uptime_s, h.status, c.join(" "))
            });
            println!("{service:<10} {instance:<12} {detail}");
        }
        Ok(())
    })
}
