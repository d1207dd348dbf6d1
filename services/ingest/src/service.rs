//! The Zenoh side of ingest: one task per process, any number of robots.

use anyhow::{anyhow, bail, Result};
use clap::Args;
use grip_data::transitions::{Accepted, BuilderConfig, TransitionBuilder};
use grip_node::{put_json, HealthSource, RejectLog, ServiceContext};
use grip_proto::cdr;
use grip_proto::msg::{BodyTwist, Odometry, Pose2, Twist};
use grip_proto::{check_name, decode, SCHEMA_VERSION};
use std::collections::HashMap;
use std::sync::Arc;
use zenoh::sample::Sample;

#[derive(Clone, Debug, Args)]
pub struct IngestOptions {
    /// Robots to ingest (repeatable); none = every robot that publishes, up to --max-robots.
    #[arg(long = "robot", value_name = "NAME")]
    pub robots: Vec<String>,
    /// A ROS 2 robot bridged into Zenoh, as NAME=NAMESPACE: reads
    /// `<ns>/odom` (nav_msgs/Odometry, CDR) and `<ns>/cmd_vel` (geometry_msgs/Twist, CDR).
    #[arg(long = "ros2", value_name = "NAME=NAMESPACE")]
    pub ros2: Vec<String>,
    /// The model's time step (s): one transition per dt of odometry.
    #[arg(long, default_value_t = 0.1)]
    pub dt: f64,
    /// Longest silence (s) a transition may span; longer gaps restart the stream.
    #[arg(long, default_value_t = 0.5)]
    pub max_gap: f64,
    /// Faster apparent speed (m/s) is an implausible jump.
    #[arg(long, default_value_t = 10.0)]
    pub max_speed: f64,
    /// With no --robot list: most robots tracked at once (names beyond are refused).
    #[arg(long, default_value_t = 1000)]
    pub max_robots: usize,
}

impl IngestOptions {
    fn builder_config(&self) -> Result<BuilderConfig> {
        if !(self.dt > 0.0 && self.dt <= 10.0) {
            bail!("--dt {} must be in (0, 10] s", self.dt);
        }
        if self.max_gap.is_nan() || self.max_gap <= self.dt {
            bail!("--max-gap {} must exceed --dt {}", self.max_gap, self.dt);
        }
        Ok(BuilderConfig { dt: self.dt, max_gap: self.max_gap, max_speed: self.max_speed, ..BuilderConfig::default() })
    }

    fn ros2_pairs(&self) -> Result<Vec<(String, String)>> {
        self.ros2
            .iter()
            .map(|s| {
                let (name, ns) = s.split_once('=').ok_or_else(|| anyhow!("--ros2 {s:?}: expected NAME=NAMESPACE"))?;
                check_name("robot", name)?;
                check_name("ros2 namespace", ns)?;
                Ok((name.to_owned(), ns.to_owned()))
            })
            .collect()
    }
}

struct Health(grip_node::Counters);
impl HealthSource for Health {
    fn counters(&self) -> &grip_node::Counters {
        &self.0
    }
}

/// Where a sample came from, so it is decoded the right way.
enum Input {
    Odom,
    Cmd,
    Ros2Odom(String),
    Ros2Cmd(String),
}

struct Ingest {
    ctx: ServiceContext,
    config: BuilderConfig,
    allowed: Vec<String>,
    max_robots: usize,
    builders: HashMap<String, TransitionBuilder>,
    rejects: RejectLog,
}

impl Ingest {
    fn builder(&mut self, robot: &str) -> Option<&mut TransitionBuilder> {
        let known = self.builders.contains_key(robot);
        let allowed =
            if self.allowed.is_empty() { known || self.builders.len() < self.max_robots } else { self.allowed.iter().any(|r| r == robot) };
        if !allowed {
            return None;
        }
        Some(self.builders.entry(robot.to_owned()).or_insert_with(|| TransitionBuilder::new(robot, self.config.clone())))
    }

    fn robot_of(&self, sample: &Sample) -> Option<String> {
        self.ctx.keys.robot_of(sample.key_expr().as_str()).map(str::to_owned)
    }

    async fn handle(&mut self, input: Input, sample: Sample) {
        let key = sample.key_expr().as_str().to_owned();
        let bytes = sample.payload().to_bytes();
        let c = self.ctx.counters.clone();
        let (robot, odom, cmd) = match input {
            Input::Odom => {
                c.incr("odom.received");
                match decode::<Odometry>(&bytes) {
                    Ok(o) => (self.robot_of(&sample), Some(o), None),
                    Err(e) => return self.rejects.reject(e.reason(), &key, &e),
                }
            }
            Input::Cmd => {
                c.incr("cmd.received");
                match decode::<Twist>(&bytes) {
                    Ok(t) => (self.robot_of(&sample), None, Some(t)),
                    Err(e) => return self.rejects.reject(e.reason(), &key, &e),
                }
            }
            Input::Ros2Odom(robot) => {
                c.incr("odom.received");
                match cdr::decode_odometry(&bytes) {
                    Ok(o) => {
                        let odom = Odometry {
                            schema_version: SCHEMA_VERSION,
                            robot: robot.clone(),
                            seq: 0,
                            stamp: o.stamp.seconds(),
                            pose: Pose2 { x: o.position[0], y: o.position[1], yaw: o.yaw() },
                            twist: BodyTwist { vx: o.linear[0], vy: o.linear[1], wz: o.angular[2] },
                            terrain: None,
                        };
                        if [odom.pose.x, odom.pose.y, odom.pose.yaw, odom.twist.vx, odom.twist.vy, odom.twist.wz, odom.stamp]
                            .iter()
                            .any(|v| !v.is_finite())
                        {
                            return self.rejects.reject("invalid_field", &key, &"non-finite field in nav_msgs/Odometry");
                        }
                        (Some(robot), Some(odom), None)
                    }
                    Err(e) => return self.rejects.reject("bad_cdr", &key, &e),
                }
            }
            Input::Ros2Cmd(robot) => {
                c.incr("cmd.received");
                match cdr::decode_twist(&bytes) {
                    // cmd_vel carries no stamp: the receive time on the odometry clock is unknown,
                    // so it is held from the latest odometry stamp of this robot.
                    Ok(t) if t.linear[0].is_finite() && t.angular[2].is_finite() => {
                        let stamp = self.builders.get(&robot).and_then(|b| b.last_stamp()).unwrap_or(0.0);
                        let twist = Twist {
                            schema_version: SCHEMA_VERSION,
                            robot: robot.clone(),
                            stamp,
                            linear: t.linear[0],
                            angular: t.angular[2],
                        };
                        (Some(robot), None, Some(twist))
                    }
                    Ok(_) => return self.rejects.reject("invalid_field", &key, &"non-finite geometry_msgs/Twist"),
                    Err(e) => return self.rejects.reject("bad_cdr", &key, &e),
                }
            }
        };
        let Some(robot) = robot else { return self.rejects.reject("bad_key", &key, &"no robot name in key") };
        self.step(robot, key, odom, cmd).await;
    }

    async fn step(&mut self, robot: String, key: String, odom: Option<Odometry>, cmd: Option<Twist>) {
        let Some(builder) = self.builder(&robot) else {
            return self.rejects.reject("unknown_robot", &key, &format!("robot {robot:?} is not ingested here"));
        };
        if let Some(cmd) = cmd {
            if let Err(e) = builder.on_command(&cmd) {
                self.rejects.reject(e.reason(), &key, &e);
            }
            return;
        }
        let Some(odom) = odom else { return };
        let result = builder.on_odometry(&odom);
        let c = &self.ctx.counters;
        match result {
            Err(e) => self.rejects.reject(e.reason(), &key, &e),
            Ok(Accepted::Pending) => {}
            Ok(Accepted::AfterGap) => c.incr("gaps"),
            Ok(Accepted::NoCommand) => c.incr("skipped.no_command"),
            Ok(Accepted::CommandChanged) => c.incr("restarted.command_changed"),
            Ok(Accepted::PoseJump { .. }) => c.incr("dropped.pose_jump"),
            Ok(Accepted::Transition(t)) => match self.ctx.keys.transition(&robot) {
                Ok(out) => match put_json(&self.ctx.session, &out, &t).await {
                    Ok(()) => c.incr("transitions.published"),
                    Err(e) => {
                        c.incr("errors.publish");
                        tracing::warn!("{e:#}");
                    }
                },
                Err(e) => self.rejects.reject("bad_key", &key, &e),
            },
        }
    }
}

/// Runs ingest until the session closes.
pub async fn run(ctx: ServiceContext, opts: IngestOptions) -> Result<()> {
    let config = opts.builder_config()?;
    for r in &opts.robots {
        check_name("robot", r)?;
    }
    let ros2 = opts.ros2_pairs()?;
    let session = ctx.session.clone();
    let sub = |key: String| {
        let session = session.clone();
        async move { session.declare_subscriber(&key).await.map_err(|e| anyhow!("subscribe {key}: {e}")) }
    };
    let odom = sub(ctx.keys.any_robot("odom")).await?;
    let cmd = sub(ctx.keys.any_robot("cmd_applied")).await?;
    let (tx, mut rx) = tokio::sync::mpsc::channel::<(Input, Sample)>(1024);
    for (robot, ns) in ros2 {
        for (key, cmd) in [(grip_proto::Keys::ros2_odom(&ns)?, false), (grip_proto::Keys::ros2_cmd_vel(&ns)?, true)] {
            let s = sub(key).await?;
            let (tx, robot) = (tx.clone(), robot.clone());
            tokio::spawn(async move {
                while let Ok(sample) = s.recv_async().await {
                    let input = if cmd { Input::Ros2Cmd(robot.clone()) } else { Input::Ros2Odom(robot.clone()) };
                    if tx.send((input, sample)).await.is_err() {
                        break;
                    }
                }
            });
        }
    }
    ctx.spawn_health("ingest", Arc::new(Health(ctx.counters.clone())));
    let mut ingest = Ingest {
        rejects: RejectLog::new(ctx.counters.clone()),
        ctx,
        config,
        allowed: opts.robots.clone(),
        max_robots: opts.max_robots,
        builders: HashMap::new(),
    };
    tracing::info!(dt = opts.dt, robots = ?opts.robots, "ingest running");
    loop {
        tokio::select! {
            s = odom.recv_async() => match s {
                Ok(s) => ingest.handle(Input::Odom, s).await,
                Err(_) => break,
            },
            s = cmd.recv_async() => match s {
                Ok(s) => ingest.handle(Input::Cmd, s).await,
                Err(_) => break,
            },
            Some((input, s)) = rx.recv() => ingest.handle(input, s).await,
        }
    }
    Ok(())
}
