//! `grip fleet synthetic`: the messages of N robots at the rates the real
//! services send them (odometry 20 Hz, estimates and plans 10 Hz), without
//! running a plant, an estimator or a planner: load for whatever watches a
//! fleet (the gateway's live page, `grip watch`, a recorder). Robots drive
//! circles of their own over two terrains; their coefficients drift and
//! their covariance shrinks, so every value on a page keeps changing.

use anyhow::{bail, Result};
use clap::Args;
use grip_node::net::{open_session, Role};
use grip_node::{put_json, CommonArgs};
use grip_proto::msg::{BodyTwist, CoeffEstimate, Odometry, PlanStatus, PlanSummary, Pose2, UpdateOutcome};
use grip_proto::{Keys, ModelId, SCHEMA_VERSION};
use std::time::{Duration, Instant};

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
    #[command(flatten)]
    pub common: CommonArgs,
}

/// Odometry every tick, an estimate and a plan every other one.
const TICK: Duration = Duration::from_millis(50);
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

pub fn run(a: SyntheticArgs) -> Result<()> {
    if a.robots == 0 || a.robots > 10_000 {
        bail!("--robots {} must be 1 to 10000", a.robots);
    }
    if a.k == 0 || a.k > 64 {
        bail!("--k {} must be 1 to 64", a.k);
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
        println!("synthetic fleet {:?}: {} robots (odometry 20 Hz, estimates and plans 10 Hz)", keys.fleet(), a.robots);
        let started = Instant::now();
        let mut every = tokio::time::interval(TICK);
        let mut seq = 0u64;
        loop {
            tokio::select! {
                _ = every.tick() => {}
                _ = grip_node::shutdown_signal() => break,
            }
            let t = started.elapsed().as_secs_f64();
            if a.duration.is_some_and(|d| t >= d) {
                break;
            }
            seq += 1;
            for (i, robot) in names.iter().enumerate() {
                let (p, terrain) = pose(i, t);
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
                if !seq.is_multiple_of(2) {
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
        println!("synthetic fleet stopped after {:.1} s ({seq} ticks)", started.elapsed().as_secs_f64());
        session.close().await.map_err(|e| anyhow::anyhow!("closing the session: {e}"))?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robots_drive_their_own_circles_over_both_terrains() {
        let (p, _) = pose(12, 0.0);
        let centre = (20.0, 10.0);
        assert!(((p.x - centre.0).hypot(p.y - centre.1) - RADIUS_M).abs() < 1e-9);
        let terrains: std::collections::BTreeSet<&str> = (0..40).map(|s| pose(0, s as f64).1).collect();
        assert_eq!(terrains.len(), 2);
    }
}
