//! The Zenoh side of ingest: one task per process, any number of robots.

use anyhow::{anyhow, bail, Result};
use clap::Args;
use grip_data::record::Recorder;
use grip_data::transitions::{Accepted, BuilderConfig, TransitionBuilder};
use grip_data::{BuildReport, DataError, DatasetMeta};
use grip_node::{put_json, Counters, RejectLog, ServiceContext};
use grip_proto::cdr;
use grip_proto::msg::{BodyTwist, Odometry, Pose2, TerrainLabel, Transition, Twist};
use grip_proto::{check_name, decode, Keys, SCHEMA_VERSION};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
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
    /// Record what ingest takes in as MCAP datasets (`grip data info`,
    /// `grip train --data`): every accepted odometry sample and applied
    /// command, a terrain label whenever the odometry's label changes, and
    /// every published transition. A dataset holds one robot, so each robot
    /// gets its own file: PATH with the robot's name inserted before the
    /// extension (`run.mcap` -> `run-robot-a.mcap`). Each is written to
    /// `<file>.part` as it goes and renamed when ingest shuts down (Ctrl-C,
    /// SIGTERM, the session closing); a recording that fails is logged and
    /// counted (`errors.record`) and ingest carries on.
    #[arg(long, value_name = "PATH")]
    pub record: Option<PathBuf>,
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

    /// `--record PATH`, checked: a file name in a folder that exists.
    fn record_base(&self) -> Result<Option<PathBuf>> {
        let Some(path) = &self.record else { return Ok(None) };
        if path.file_name().is_none() {
            bail!("--record {}: expected a file path, like runs/ingest.mcap", path.display());
        }
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if !dir.is_dir() {
            bail!("--record {}: the folder {} does not exist", path.display(), dir.display());
        }
        Ok(Some(path.clone()))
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

/// The file robot `robot`'s recording of `--record PATH` goes to: the
/// robot's name inserted before the extension (`run.mcap` ->
/// `run-<robot>.mcap`, `run` -> `run-<robot>`).
pub fn recording_path(path: &Path, robot: &str) -> PathBuf {
    let mut name = path.file_stem().map(|s| s.to_owned()).unwrap_or_default();
    name.push("-");
    name.push(robot);
    if let Some(ext) = path.extension() {
        name.push(".");
        name.push(ext);
    }
    path.with_file_name(name)
}

/// One robot's recording, and what its transition builder did, for the
/// dataset's report.
struct RobotRecording {
    /// `None` once creating or writing it failed: what was written stays in
    /// `<file>.part`.
    recorder: Option<Recorder>,
    source: String,
    report: BuildReport,
    label: Option<String>,
}

/// `--record`: one [`Recorder`] per robot, created with the robot's first
/// sample, finished on shutdown (explicitly when the loop ends, or on drop
/// when the service's future is dropped, as on Ctrl-C).
struct Recording {
    base: PathBuf,
    config: BuilderConfig,
    keys: Keys,
    ros2: HashMap<String, String>,
    counters: Counters,
    robots: HashMap<String, RobotRecording>,
}

fn count(map: &mut std::collections::BTreeMap<String, u64>, key: &str) {
    *map.entry(key.to_owned()).or_default() += 1;
}

impl Recording {
    fn robot(&mut self, robot: &str) -> &mut RobotRecording {
        let Recording { base, keys, ros2, counters, robots, .. } = self;
        robots.entry(robot.to_owned()).or_insert_with(|| {
            let path = recording_path(base, robot);
            let recorder = match Recorder::create(&path, robot) {
                Ok(r) => {
                    tracing::info!(robot, path = %r.part().display(), "recording");
                    Some(r)
                }
                Err(e) => {
                    counters.incr("errors.record");
                    tracing::error!(robot, "cannot record: {e}");
                    None
                }
            };
            let source = match ros2.get(robot) {
                Some(ns) => format!("zenoh: ROS 2 {ns}/odom, {ns}/cmd_vel"),
                None => format!("zenoh: {}, {}", keys.odom(robot).unwrap_or_default(), keys.cmd_applied(robot).unwrap_or_default()),
            };
            RobotRecording { recorder, source, report: BuildReport::default(), label: None }
        })
    }

    /// Writes with `write`, counting it under `counter`; a failure stops this
    /// robot's recording (logged once, counted), never ingest.
    fn write(&mut self, robot: &str, counter: &'static str, write: impl FnOnce(&mut Recorder) -> Result<(), DataError>) {
        let counters = self.counters.clone();
        let r = self.robot(robot);
        let Some(recorder) = r.recorder.as_mut() else { return };
        match write(recorder) {
            Ok(()) => counters.incr(counter),
            Err(e) => {
                counters.incr("errors.record");
                tracing::error!(robot, "recording stopped: {e}; {} keeps what was written", recorder.part().display());
                r.recorder = None;
            }
        }
    }

    fn command(&mut self, robot: &str, cmd: &Twist, accepted: bool) {
        self.robot(robot).report.commands += 1;
        if accepted {
            self.write(robot, "recorded.commands", |r| r.record_command(cmd));
        }
    }

    /// An odometry sample the builder took (a label first if its terrain changed).
    fn odometry(&mut self, robot: &str, odom: &Odometry) {
        let r = self.robot(robot);
        r.report.odometry += 1;
        if let Some(terrain) = odom.terrain.as_ref().filter(|t| r.label.as_ref() != Some(*t)) {
            r.label = Some(terrain.clone());
            let label =
                TerrainLabel { schema_version: SCHEMA_VERSION, robot: robot.to_owned(), stamp: odom.stamp, terrain: terrain.clone() };
            self.write(robot, "recorded.labels", |r| r.record_label(&label));
        }
        self.write(robot, "recorded.odometry", |r| r.record_odometry(odom));
    }

    /// An odometry sample the builder refused: counted in the report, not recorded.
    fn dropped(&mut self, robot: &str, reason: &str) {
        let report = &mut self.robot(robot).report;
        report.odometry += 1;
        count(&mut report.dropped, reason);
    }

    fn stream_break(&mut self, robot: &str, why: &str) {
        count(&mut self.robot(robot).report.breaks, why);
    }

    fn transition(&mut self, robot: &str, t: &Transition) {
        self.robot(robot).report.transitions += 1;
        self.write(robot, "recorded.transitions", |r| r.record_transition(t));
    }

    /// Finishes every recording: metadata, sync, rename to its path.
    fn finish(&mut self) {
        for (robot, r) in self.robots.drain() {
            let Some(recorder) = r.recorder else { continue };
            let counts = recorder.counts();
            let path = recorder.path().to_owned();
            let meta = DatasetMeta {
                format: "recording".into(),
                source: r.source,
                robot: robot.clone(),
                builder: self.config.clone(),
                report: r.report,
                created_by: concat!("grip ", env!("CARGO_PKG_VERSION")).into(),
            };
            match recorder.finish(&meta) {
                Ok(bytes) => {
                    self.counters.incr("recordings.finished");
                    tracing::info!(
                        robot,
                        path = %path.display(),
                        bytes,
                        odometry = counts.odometry,
                        commands = counts.commands,
                        transitions = counts.transitions,
                        "recording finished"
                    );
                }
                Err(e) => {
                    self.counters.incr("errors.record");
                    tracing::error!(robot, "finishing the recording failed: {e}");
                }
            }
        }
    }
}

impl Drop for Recording {
    fn drop(&mut self) {
        self.finish();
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
    recording: Option<Recording>,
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
            let result = builder.on_command(&cmd);
            if let Some(rec) = &mut self.recording {
                rec.command(&robot, &cmd, result.is_ok());
            }
            if let Err(e) = result {
                self.rejects.reject(e.reason(), &key, &e);
            }
            return;
        }
        let Some(odom) = odom else { return };
        let result = builder.on_odometry(&odom);
        if let Some(rec) = &mut self.recording {
            match &result {
                Ok(accepted) => {
                    rec.odometry(&robot, &odom);
                    let cut = match accepted {
                        Accepted::AfterGap => Some("after_gap"),
                        Accepted::NoCommand => Some("no_command"),
                        Accepted::CommandChanged => Some("command_changed"),
                        Accepted::PoseJump { .. } => Some("pose_jump"),
                        Accepted::ClockRestarted => Some("clock_restarted"),
                        Accepted::Pending | Accepted::Transition(_) => None,
                    };
                    if let Some(why) = cut {
                        rec.stream_break(&robot, why);
                    }
                }
                Err(e) => rec.dropped(&robot, e.reason()),
            }
        }
        let c = &self.ctx.counters;
        match result {
            Err(e) => self.rejects.reject(e.reason(), &key, &e),
            Ok(Accepted::Pending) => {}
            Ok(Accepted::AfterGap) => c.incr("gaps"),
            Ok(Accepted::NoCommand) => c.incr("skipped.no_command"),
            Ok(Accepted::CommandChanged) => c.incr("restarted.command_changed"),
            Ok(Accepted::PoseJump { .. }) => c.incr("dropped.pose_jump"),
            Ok(Accepted::ClockRestarted) => {
                c.incr("restarted.clock");
                tracing::warn!(robot, stamp = odom.stamp, "odometry clock restarted (plant restarted?): following it");
            }
            Ok(Accepted::Transition(t)) => match self.ctx.keys.transition(&robot) {
                Ok(out) => match put_json(&self.ctx.session, &out, &t).await {
                    Ok(()) => {
                        c.incr("transitions.published");
                        if let Some(rec) = &mut self.recording {
                            rec.transition(&robot, &t);
                        }
                    }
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

/// Runs ingest until the session closes (or the future is dropped); with
/// `--record`, the recordings are finished either way.
pub async fn run(ctx: ServiceContext, opts: IngestOptions) -> Result<()> {
    let config = opts.builder_config()?;
    for r in &opts.robots {
        check_name("robot", r)?;
    }
    let ros2 = opts.ros2_pairs()?;
    let recording = opts.record_base()?.map(|base| Recording {
        base,
        config: config.clone(),
        keys: ctx.keys.clone(),
        ros2: ros2.iter().cloned().collect(),
        counters: ctx.counters.clone(),
        robots: HashMap::new(),
    });
    let session = ctx.session.clone();
    let sub = |key: String| {
        let session = session.clone();
        async move { session.declare_subscriber(&key).await.map_err(|e| anyhow!("subscribe {key}: {e}")) }
    };
    let odom = sub(ctx.keys.hosted(&opts.robots, "odom")?).await?;
    let cmd = sub(ctx.keys.hosted(&opts.robots, "cmd_applied")?).await?;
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
    ctx.spawn_health("ingest", Arc::new(ctx.counters.clone()));
    let mut ingest = Ingest {
        rejects: RejectLog::new(ctx.counters.clone()),
        ctx,
        config,
        allowed: opts.robots.clone(),
        max_robots: opts.max_robots,
        builders: HashMap::new(),
        recording,
    };
    tracing::info!(dt = opts.dt, robots = ?opts.robots, record = ?opts.record, "ingest running");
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
    if let Some(rec) = &mut ingest.recording {
        rec.finish();
    }
    Ok(())
}
