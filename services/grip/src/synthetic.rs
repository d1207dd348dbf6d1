//! `grip fleet synthetic`: the messages of N robots at the rates the real
//! services send them (odometry 20 Hz, estimates and plans 10 Hz), without
//! running a plant, an estimator or a planner: load for whatever watches a
//! fleet (the gateway's live page, `grip watch`, a recorder). Robots drive
//! circles of their own over two terrains; their coefficients drift and
//! their covariance shrinks, so every value on a page keeps changing.
//!
//! With `--as-plants` it is a load generator for the fleet's own services
//! instead: it publishes only what robots' plants publish (the applied
//! command and odometry, at `--rate`), so the real ingest, estimator and
//! registry do their work, and it times each estimate they send back
//! against the odometry sample that ended its transition
//! (`docs/scripts/fleet_scale.sh` runs it beside them and measures them).

use anyhow::{bail, Result};
use clap::Args;
use grip_proto::msg::{BodyTwist, CoeffEstimate, Odometry, PlanStatus, PlanSummary, Pose2, Twist, UpdateOutcome};
use grip_proto::{Keys, ModelId, SCHEMA_VERSION};
use grip_runtime::net::{open_session, Role};
use grip_runtime::{put_json, CommonArgs};
use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Arguments of `grip fleet synthetic`.
#[derive(Debug, Args)]
pub struct SyntheticArgs {
    /// Robots, named robot-0, robot-1, ...
    #[arg(long, default_value_t = 50)]
    pub robots: usize,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Coefficients per estimate.
    #[arg(long, default_value_t = 3)]
    pub k: usize,
    /// Odometry per robot per second (estimates and plans at half of it).
    #[arg(long, default_value_t = 20.0)]
    pub rate: f64,
    /// Publish only what plants publish (applied command and odometry) for
    /// the real ingest, estimator and registry, and print the odometry ->
    /// estimate latency of what they send back (one `summary {json}` line).
    #[arg(long)]
    pub as_plants: bool,
    /// With --as-plants: every robot publishes at the start of each period,
    /// back to back (the worst case for queueing), instead of at a phase of
    /// its own spread over the period.
    #[arg(long, requires = "as_plants")]
    pub burst: bool,
    /// Fleet name and Zenoh endpoints (default: connect to the local fleet).
    #[command(flatten)]
    pub common: CommonArgs,
}

const RADIUS_M: f64 = 3.0;
const SPEED_MPS: f64 = 1.0;
const HORIZON: usize = 25;

/// Robot `i` at time `t`: where it is on its circle.
fn pose(i: usize, t: f64) -> (Pose2, &'static str) {
    let (cx, cy) = (10.0 * (i % 10) as f64, 10.0 * (i / 10) as f64);
    let angle = t * SPEED_MPS / RADIUS_M + i as f64;
    let terrain = if angle.rem_euclid(std::f64::consts::TAU) < std::f64::consts::PI { "grass" } else { "ice" };
    (Pose2 { x: cx + RADIUS_M * angle.cos(), y: cy + RADIUS_M * angle.sin(), yaw: angle + std::f64::consts::FRAC_PI_2 }, terrain)
}

/// Runs `grip fleet synthetic` until Ctrl-C or `--duration`.
pub fn run(a: SyntheticArgs) -> Result<()> {
    if a.robots == 0 || a.robots > 10_000 {
        bail!("--robots {} must be 1 to 10000", a.robots);
    }
    if a.k == 0 || a.k > 64 {
        bail!("--k {} must be 1 to 64", a.k);
    }
    if !(a.rate > 0.0 && a.rate <= 1000.0) {
        bail!("--rate {} must be above 0 and at most 1000 Hz", a.rate);
    }
    if let Some(d) = a.duration {
        if !(d > 0.0 && d.is_finite()) {
            bail!("--duration {d} must be > 0 seconds");
        }
    }
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let keys = Keys::new(&a.common.fleet)?;
        let session = open_session(&a.common.net, Role::Connect).await?;
        let names: Vec<String> = (0..a.robots).map(|i| format!("robot-{i}")).collect();
        let model_id = ModelId::from_digest(&[0x5a; 16]);
        let started = Instant::now();
        let latency = Arc::new(Mutex::new(Latency::default()));
        if a.as_plants {
            println!("synthetic fleet {:?}: {} robots as plants (applied command and odometry {} Hz)", keys.fleet(), a.robots, a.rate);
            let latency = latency.clone();
            grip_runtime::on_robot_messages(
                &session,
                &keys,
                "coeffs",
                |m: &CoeffEstimate| &m.robot,
                move |msg| {
                    if let Some(m) = msg {
                        // The estimate is stamped with the odometry sample that ended its transition.
                        lock(&latency).record(&m.robot, started.elapsed().as_secs_f64() - m.stamp);
                    }
                },
            )
            .await?;
        } else {
            println!(
                "synthetic fleet {:?}: {} robots (odometry {} Hz, estimates and plans {} Hz)",
                keys.fleet(),
                a.robots,
                a.rate,
                a.rate / 2.0
            );
        }
        // Odometry every tick; in the viewers' load, an estimate and a plan every other one.
        let period = Duration::from_secs_f64(1.0 / a.rate);
        let mut every = tokio::time::interval(period);
        let mut seq = 0u64;
        let mut sent = 0u64;
        loop {
            let tick = tokio::select! {
                tick = every.tick() => tick,
                _ = grip_runtime::shutdown_signal() => break,
            };
            let t = started.elapsed().as_secs_f64();
            if a.duration.is_some_and(|d| t >= d) {
                break;
            }
            seq += 1;
            for (i, robot) in names.iter().enumerate() {
                if a.as_plants && !a.burst {
                    // Robots publish at phases of their own, spread over the period, as a fleet does.
                    tokio::time::sleep_until(tick + period.mul_f64(i as f64 / names.len() as f64)).await;
                }
                // Each robot's own clock: a large fleet takes a while to publish.
                let t = started.elapsed().as_secs_f64();
                let (p, terrain) = pose(i, t);
                if a.as_plants {
                    let applied = Twist {
                        schema_version: SCHEMA_VERSION,
                        robot: robot.clone(),
                        stamp: t,
                        linear: SPEED_MPS,
                        angular: SPEED_MPS / RADIUS_M,
                    };
                    put_json(&session, &keys.cmd_applied(robot)?, &applied).await?;
                }
                let odom = Odometry {
                    schema_version: SCHEMA_VERSION,
                    robot: robot.clone(),
                    seq,
                    stamp: t,
                    pose: p,
                    twist: BodyTwist { vx: SPEED_MPS, vy: 0.0, wz: SPEED_MPS / RADIUS_M },
                    terrain: Some(terrain.to_owned()),
                };
                put_json(&session, &keys.odom(robot)?, &odom).await?;
                sent += 1;
                if a.as_plants || !seq.is_multiple_of(2) {
                    continue;
                }
                let variance = 1.0 / (1.0 + t);
                let mut covariance = vec![0.0; a.k * a.k];
                for j in 0..a.k {
                    covariance[j * a.k + j] = variance * (1.0 + j as f64 * 0.1);
                }
                let estimate = CoeffEstimate {
                    schema_version: SCHEMA_VERSION,
                    robot: robot.clone(),
                    model_id: model_id.clone(),
                    seq: seq / 2,
                    stamp: t,
                    terrain: Some(terrain.to_owned()),
                    alpha: (0..a.k).map(|j| (0.3 * t + (i + j) as f64).sin()).collect(),
                    covariance,
                    prediction_error: 1e-3 * (1.0 + (t + i as f64).sin().abs()),
                    nis: 6.0 * (1.0 + 0.5 * (0.7 * t + i as f64).sin()),
                    outcome: if seq.is_multiple_of(40) { UpdateOutcome::Gated } else { UpdateOutcome::Accepted },
                    segment_samples: seq / 2,
                    seeded: None,
                };
                put_json(&session, &keys.coeffs(robot)?, &estimate).await?;
                let nominal = (1..=HORIZON).map(|h| pose(i, t + 0.1 * h as f64).0).map(|q| [q.x, q.y]).collect();
                let plan = PlanSummary {
                    schema_version: SCHEMA_VERSION,
                    robot: robot.clone(),
                    seq: seq / 2,
                    stamp: t,
                    status: PlanStatus::Driving,
                    command: [SPEED_MPS, SPEED_MPS / RADIUS_M],
                    cost: 10.0 + (t + i as f64).cos(),
                    iteration_ms: 5.0,
                    samples: 256,
                    horizon: HORIZON as u32,
                    nominal,
                    waypoint: 0,
                    model_id: Some(model_id.clone()),
                    odometry_stamp: Some(t),
                    fallback: None,
                    uncertainty: None,
                };
                put_json(&session, &keys.plan(robot)?, &plan).await?;
            }
        }
        let seconds = started.elapsed().as_secs_f64();
        println!("synthetic fleet stopped after {seconds:.1} s ({seq} ticks)");
        if a.as_plants {
            println!("summary {}", lock(&latency).summary(a.robots, seconds, sent));
        }
        session.close().await.map_err(|e| anyhow::anyhow!("closing the session: {e}"))?;
        Ok(())
    })
}

/// Odometry -> estimate latency of what the fleet's services send back.
#[derive(Default)]
struct Latency {
    seconds: Vec<f64>,
    robots: BTreeSet<String>,
}

impl Latency {
    fn record(&mut self, robot: &str, seconds: f64) {
        self.seconds.push(seconds);
        if !self.robots.contains(robot) {
            self.robots.insert(robot.to_owned());
        }
    }

    /// One JSON object: estimates received and their latency quantiles (ms).
    fn summary(&self, robots: usize, seconds: f64, odometry_sent: u64) -> serde_json::Value {
        let ms: Vec<f64> = self.seconds.iter().map(|s| s * 1e3).collect();
        let q = |p: f64| grip_eval::stats::quantile_nearest_rank(&ms, p);
        serde_json::json!({
            "robots": robots,
            "seconds": seconds,
            "odometry_sent": odometry_sent,
            "estimates": ms.len(),
            "estimates_per_s": ms.len() as f64 / seconds,
            "robots_estimated": self.robots.len(),
            "latency_ms": { "p50": q(0.5), "p99": q(0.99), "max": ms.iter().copied().fold(f64::NAN, f64::max) },
        })
    }
}

fn lock(latency: &Mutex<Latency>) -> std::sync::MutexGuard<'_, Latency> {
    latency.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_latency_summary_counts_robots_and_quantiles() {
        let mut l = Latency::default();
        for i in 0..100 {
            l.record(if i % 2 == 0 { "robot-0" } else { "robot-1" }, f64::from(i + 1) * 1e-3);
        }
        let s = l.summary(3, 10.0, 300);
        assert_eq!((s["estimates"].as_u64(), s["robots_estimated"].as_u64()), (Some(100), Some(2)));
        assert_eq!(s["estimates_per_s"].as_f64(), Some(10.0));
        let ms = |k: &str| s["latency_ms"][k].as_f64().unwrap();
        assert!((ms("p50") - 51.0).abs() < 1e-9 && (ms("p99") - 99.0).abs() < 1e-9 && (ms("max") - 100.0).abs() < 1e-9, "{s}");
    }

    #[test]
    fn robots_drive_their_own_circles_over_both_terrains() {
        let (p, _) = pose(12, 0.0);
        let centre = (20.0, 10.0);
        assert!(((p.x - centre.0).hypot(p.y - centre.1) - RADIUS_M).abs() < 1e-9);
        let terrains: std::collections::BTreeSet<&str> = (0..40).map(|s| pose(0, s as f64).1).collect();
        assert_eq!(terrains.len(), 2);
    }
}
