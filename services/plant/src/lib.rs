//! The analytic plant as a service: each robot of the scenario is a
//! [`grip_world::SkidSteer`] driven by the commands on its `cmd` key;
//! at a fixed rate it publishes odometry (with the terrain label, as a robot
//! with a terrain classifier would) and the command the wheels applied.
//! Commands older than the watchdog time stop the motors.

#![warn(missing_docs)]

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use grip_proto::msg::{BodyTwist, Odometry, Pose2, Twist};
use grip_proto::{decode, SCHEMA_VERSION};
use grip_runtime::{put_json, RejectLog, ServiceContext};
use grip_world::{Scenario, SkidParams, SkidSteer, VehicleState};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Command-line options of the plant service.
#[derive(Clone, Debug, Args)]
pub struct PlantOptions {
    /// Scenario file (JSON); default: the built-in grass-ice-grass demo.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Odometry rate (Hz).
    #[arg(long, default_value_t = 20.0)]
    pub rate: f64,
    /// Stop the motors when the last command is older than this (s).
    #[arg(long, default_value_t = 0.5)]
    pub watchdog: f64,
    /// Do not put the terrain label into odometry (the estimator must then
    /// detect changes from its innovations).
    #[arg(long)]
    pub no_terrain_labels: bool,
    /// Standard deviation of velocity noise added to odometry (m/s, rad/s).
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Seed of the odometry noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl Default for PlantOptions {
    /// A bare `grip-plant`'s options: the built-in scenario at 20 Hz.
    fn default() -> Self {
        grip_runtime::options::defaults()
    }
}

struct Robot {
    name: String,
    state: VehicleState,
    command: Option<(Instant, f64, f64)>,
    /// What the wheels apply until the next tick.
    applied: (f64, f64),
    seq: u64,
    odom_key: String,
    applied_key: String,
}

/// The scenario in the file at `path` (JSON), or the built-in
/// grass-ice-grass demo when there is none; a file that does not load is
/// an error naming it.
pub fn load_scenario(path: Option<&PathBuf>) -> Result<Scenario> {
    match path {
        Some(p) => Scenario::load(p).with_context(|| format!("scenario {}", p.display())),
        None => Ok(Scenario::demo()),
    }
}

/// Runs the plant until the session closes.
pub async fn run(ctx: ServiceContext, opts: PlantOptions) -> Result<()> {
    if !(opts.rate > 0.0 && opts.rate <= 1000.0) {
        bail!("--rate {} must be in (0, 1000] Hz", opts.rate);
    }
    if !(opts.noise >= 0.0 && opts.noise.is_finite()) {
        bail!("--noise {} must be >= 0", opts.noise);
    }
    let scenario = load_scenario(opts.scenario.as_ref())?;
    let plant = SkidSteer::new(SkidParams::default());
    let noise = Normal::new(0.0, opts.noise.max(1e-12)).map_err(|e| anyhow!("--noise: {e}"))?;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut robots = Vec::new();
    let (tx, mut rx) = tokio::sync::mpsc::channel::<(usize, Vec<u8>, String)>(1024);
    for (i, spec) in scenario.robots.iter().enumerate() {
        let [x, y, yaw] = spec.start;
        let cmd_key = ctx.keys.cmd(&spec.name)?;
        let sub = ctx.session.declare_subscriber(&cmd_key).await.map_err(|e| anyhow!("subscribe {cmd_key}: {e}"))?;
        let tx = tx.clone();
        tokio::spawn(async move {
            while let Ok(s) = sub.recv_async().await {
                if tx.send((i, s.payload().to_bytes().into_owned(), s.key_expr().as_str().to_owned())).await.is_err() {
                    break;
                }
            }
        });
        robots.push(Robot {
            name: spec.name.clone(),
            state: VehicleState { x, y, yaw, ..Default::default() },
            command: None,
            applied: (0.0, 0.0),
            seq: 0,
            odom_key: ctx.keys.odom(&spec.name)?,
            applied_key: ctx.keys.cmd_applied(&spec.name)?,
        });
    }
    ctx.spawn_health("plant", Arc::new(ctx.counters.clone()));
    let rejects = RejectLog::new(ctx.counters.clone());
    let period = Duration::from_secs_f64(1.0 / opts.rate);
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let started = Instant::now();
    let mut last_step: Option<Instant> = None;
    tracing::info!(scenario = scenario.name, robots = robots.len(), rate = opts.rate, "plant running");
    loop {
        tokio::select! {
            Some((i, bytes, key)) = rx.recv() => {
                ctx.counters.incr("cmd.received");
                match decode::<Twist>(&bytes) {
                    Ok(t) if t.robot == robots[i].name => robots[i].command = Some((Instant::now(), t.linear, t.angular)),
                    Ok(t) => rejects.reject("wrong_robot", &key, &format!("command names robot {:?}", t.robot)),
                    Err(e) => rejects.reject(e.reason(), &key, &e),
                }
            }
            now = tick.tick() => {
                let now = now.into_std();
                // Integrate over the real elapsed time, so odometry stays true when ticks slip.
                let dt = last_step.map(|l| now.duration_since(l).as_secs_f64()).unwrap_or(0.0);
                last_step = Some(now);
                let stamp = now.duration_since(started).as_secs_f64();
                for r in &mut robots {
                    // The command chosen at the last tick drove the wheels since then.
                    if dt > 0.0 {
                        let mu = scenario.friction_at(r.state.x, r.state.y, stamp);
                        r.state = plant.step(&r.state, r.applied.0, r.applied.1, mu, dt);
                    }
                    let region = scenario.region_at(r.state.x, r.state.y);
                    let (v, w) = match r.command {
                        Some((at, v, w)) if now.duration_since(at).as_secs_f64() <= opts.watchdog => (v, w),
                        _ => (0.0, 0.0),
                    };
                    let (v, w) = plant.applied(v, w);
                    r.applied = (v, w);
                    r.seq += 1;
                    let mut jitter = || if opts.noise > 0.0 { noise.sample(&mut rng) } else { 0.0 };
                    let odom = Odometry {
                        schema_version: SCHEMA_VERSION,
                        robot: r.name.clone(),
                        seq: r.seq,
                        stamp,
                        pose: Pose2 { x: r.state.x, y: r.state.y, yaw: r.state.yaw },
                        twist: BodyTwist { vx: r.state.vx + jitter(), vy: r.state.vy + jitter(), wz: r.state.wz + jitter() },
                        terrain: (!opts.no_terrain_labels).then(|| region.terrain.clone()),
                    };
                    let applied = Twist { schema_version: SCHEMA_VERSION, robot: r.name.clone(), stamp, linear: v, angular: w };
                    // The command for the next interval goes first: ingest holds it from this odometry sample on.
                    let sent = put_json(&ctx.session, &r.applied_key, &applied).await.and(put_json(&ctx.session, &r.odom_key, &odom).await);
                    match sent {
                        Ok(()) => ctx.counters.incr("odom.published"),
                        Err(e) => { ctx.counters.incr("errors.publish"); tracing::warn!("{e:#}"); }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod options_tests {
    use super::*;

    #[test]
    fn the_typed_options_are_the_bare_binarys() {
        let o = PlantOptions::default();
        assert_eq!((o.rate, o.watchdog, o.noise, o.seed), (20.0, 0.5, 0.0, 0));
        assert!(o.scenario.is_none() && !o.no_terrain_labels);
    }
}
