//! The Zenoh side of ingest: one task per process, any number of robots.
//!
//! One file: the options, the loop and its `--record` recorder are one
//! service, and `Ingest::step` hands the recorder each outcome of the
//! transition builder, so the two change together.

use anyhow::{anyhow, bail, Result};
use clap::Args;
use grip_data::record::Recorder;
use grip_data::transitions::{Accepted, BuilderConfig, TransitionBuilder};
use grip_data::{BuildReport, DataError, DatasetMeta};
use grip_proto::msg::{Odometry, TerrainLabel, Transition, Twist};
use grip_proto::{decode, Keys, SCHEMA_VERSION};
use grip_ros2::config::RosRobot;
use grip_ros2::graph::Qos;
use grip_ros2::link::{self, RosNode};
use grip_ros2::{convert, types, Refusal};
use grip_runtime::{put_json, Counters, HostingArgs, RejectLog, ServiceContext};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use zenoh::sample::Sample;

/// Command-line options of the ingest service.
#[derive(Clone, Debug, Args)]
pub struct IngestOptions {
    /// Which robots on grip's keys this process ingests: named robots, one
    /// shard of the fleet, or any robot up to a bound. The robots of
    /// `ros2_robots` are ingested whatever it says.
    #[command(flatten)]
    pub hosting: HostingArgs,
    /// ROS 2 robots to ingest too, from a robots file (JSON; `docs/ros2.md`):
    /// each robot's odometry (nav_msgs/Odometry), the command it applied
    /// (geometry_msgs/Twist or TwistStamped, on its cmd_vel topic, or its
    /// controller's cmd_applied topic where the file names one) and
    /// optionally its terrain (std_msgs/String), over rmw_zenoh or
    /// zenoh-bridge-ros2dds keys. Ingest joins each robot's ROS graph as
    /// node `grip_ingest`.
    #[arg(long = "ros2-robots", value_name = "FILE")]
    pub ros2_robots: Option<PathBuf>,
    /// The model's time step (s): one transition per dt of odometry.
    #[arg(long, default_value_t = 0.1)]
    pub dt: f64,
    /// Longest silence (s) a transition may span; longer gaps restart the stream.
    #[arg(long, default_value_t = 0.5)]
    pub max_gap: f64,
    /// Faster apparent speed (m/s) is an implausible jump.
    #[arg(long, default_value_t = 10.0)]
    pub max_speed: f64,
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

impl Default for IngestOptions {
    /// A bare `grip-ingest`'s options: every robot that publishes, dt 0.1 s.
    fn default() -> Self {
        grip_runtime::options::defaults()
    }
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

    fn ros2_robots(&self) -> Result<Vec<RosRobot>> {
        Ok(match &self.ros2_robots {
            Some(path) => grip_ros2::config::load(path)?,
            None => Vec::new(),
        })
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
    ros2: HashMap<String, Arc<RosRobot>>,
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
                Some(r) => format!("zenoh: ROS 2 {}, {} ({})", r.odom, r.applied().0, r.convention),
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
    Ros2(Arc<RosRobot>, RosTopic),
}

/// Which of a ROS robot's topics a sample came on.
#[derive(Clone, Copy, Debug)]
enum RosTopic {
    Odom,
    Cmd,
    Terrain,
}

struct Ingest {
    ctx: ServiceContext,
    config: BuilderConfig,
    hosting: HostingArgs,
    /// ROS robots are ingested whatever --robot or --shard say: the robots file names them.
    ros2_names: Vec<String>,
    builders: HashMap<String, TransitionBuilder>,
    rejects: RejectLog,
    recording: Option<Recording>,
    /// Each ROS robot's latest terrain label, given to its odometry.
    ros2_terrain: HashMap<String, String>,
    /// ROS odometry without an rmw_zenoh attachment is numbered here.
    ros2_count: HashMap<String, u64>,
}

impl Ingest {
    fn builder(&mut self, robot: &str) -> Option<&mut TransitionBuilder> {
        if !self.builders.contains_key(robot)
            && !self.hosting.admits(robot, self.builders.len())
            && !self.ros2_names.iter().any(|r| r == robot)
        {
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
        // Another shard's robot: expected on the shared key, not an error.
        if matches!(input, Input::Odom | Input::Cmd) && self.hosting.another_shards(&self.ctx.keys, &key) {
            return c.incr("other_shard");
        }
        // The robot a grip key names (read once: this is every sample's path).
        let named = if matches!(input, Input::Odom | Input::Cmd) { self.robot_of(&sample) } else { None };
        // A ROS robot's inputs come from its topics only; its odometry on
        // grip's key is ingest's own copy for the fleet (below).
        if named.as_ref().is_some_and(|r| self.ros2_names.contains(r)) {
            return;
        }
        let (robot, odom, cmd) = match input {
            Input::Odom => {
                c.incr("odom.received");
                match decode::<Odometry>(&bytes) {
                    Ok(o) => (named, Some(o), None),
                    Err(e) => return self.rejects.reject(e.reason(), &key, &e),
                }
            }
            Input::Cmd => {
                c.incr("cmd.received");
                match decode::<Twist>(&bytes) {
                    Ok(t) => (named, None, Some(t)),
                    Err(e) => return self.rejects.reject(e.reason(), &key, &e),
                }
            }
            Input::Ros2(robot, topic) => match self.ros2_sample(&robot, topic, &sample) {
                Ok(Some((odom, cmd))) => {
                    if let Some(o) = &odom {
                        self.mirror(o).await;
                    }
                    (Some(robot.name.clone()), odom, cmd)
                }
                Ok(None) => return,
                Err(r) => return self.rejects.reject(r.reason, &key, &r.detail),
            },
        };
        let Some(robot) = robot else { return self.rejects.reject("bad_key", &key, &"no robot name in key") };
        self.step(robot, key, odom, cmd).await;
    }

    /// A ROS robot's checked odometry, on grip's `odom` key too: the fleet
    /// (the gateway's page and metrics, `grip watch`, the operators' tools)
    /// sees a ROS robot as it sees any other. A failed put costs learning nothing.
    async fn mirror(&self, odom: &Odometry) {
        let c = &self.ctx.counters;
        let sent = match self.ctx.keys.odom(&odom.robot) {
            Ok(key) => put_json(&self.ctx.session, &key, odom).await,
            Err(e) => Err(e.into()),
        };
        match sent {
            Ok(()) => c.incr("ros2.odom_mirrored"),
            Err(e) => {
                c.incr("errors.publish");
                tracing::warn!("mirroring {}'s odometry: {e:#}", odom.robot);
            }
        }
    }

    /// A ROS sample as grip's odometry or applied command; a terrain label
    /// is kept for the robot's next odometry (Ok(None)).
    #[allow(clippy::type_complexity)]
    fn ros2_sample(
        &mut self,
        robot: &RosRobot,
        topic: RosTopic,
        sample: &Sample,
    ) -> Result<Option<(Option<Odometry>, Option<Twist>)>, Refusal> {
        let key = sample.key_expr().as_str();
        let bytes = sample.payload().to_bytes();
        let c = &self.ctx.counters;
        match topic {
            RosTopic::Odom => {
                c.incr("odom.received");
                let count = self.ros2_count.entry(robot.name.clone()).or_default();
                let (mut odom, bad_attachment) = link::odometry(robot, sample, || {
                    *count += 1;
                    *count
                })?;
                if let Some(e) = bad_attachment {
                    c.incr("ros2.bad_attachment");
                    tracing::debug!("{key}: {e}");
                }
                odom.terrain = self.ros2_terrain.get(&robot.name).cloned();
                Ok(Some((Some(odom), None)))
            }
            RosTopic::Cmd => {
                c.incr("cmd.received");
                let (topic, accepted) = robot.applied();
                let ty = robot.convention.check_key(key, topic, &accepted)?;
                // A plain Twist carries no stamp: it holds from the latest odometry of this robot.
                let held = self.builders.get(&robot.name).and_then(|b| b.last_stamp()).unwrap_or(0.0);
                Ok(Some((None, Some(convert::applied_command(&robot.name, topic, ty, &bytes, held)?))))
            }
            RosTopic::Terrain => {
                let topic = robot.terrain.as_deref().unwrap_or_default();
                robot.convention.check_key(key, topic, &[&types::STRING])?;
                let label = convert::terrain(topic, &bytes)?;
                c.incr("terrain.received");
                self.ros2_terrain.insert(robot.name.clone(), label);
                Ok(None)
            }
        }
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
    opts.hosting.check()?;
    let ros2: Vec<Arc<RosRobot>> = opts.ros2_robots()?.into_iter().map(Arc::new).collect();
    let recording = opts.record_base()?.map(|base| Recording {
        base,
        config: config.clone(),
        keys: ctx.keys.clone(),
        ros2: ros2.iter().map(|r| (r.name.clone(), r.clone())).collect(),
        counters: ctx.counters.clone(),
        robots: HashMap::new(),
    });
    let session = ctx.session.clone();
    let sub = |key: String| {
        let session = session.clone();
        async move { session.declare_subscriber(&key).await.map_err(|e| anyhow!("subscribe {key}: {e}")) }
    };
    let odom = sub(opts.hosting.key(&ctx.keys, "odom")?).await?;
    let cmd = sub(opts.hosting.key(&ctx.keys, "cmd_applied")?).await?;
    let (tx, mut rx) = tokio::sync::mpsc::channel::<(Input, Sample)>(1024);
    // Each ROS robot's node must outlive the loop: it holds the graph tokens.
    let mut ros2_nodes = Vec::new();
    for robot in &ros2 {
        let node = RosNode::declare(&ctx.session, robot, "grip_ingest").await.map_err(|e| anyhow!("ROS 2 robot {}: {e}", robot.name))?;
        let (applied_topic, applied_types) = robot.applied();
        let mut topics = vec![
            (RosTopic::Odom, robot.odom.clone(), &types::ODOMETRY, Qos::SENSOR_DATA),
            (RosTopic::Cmd, applied_topic.to_owned(), applied_types[0], Qos::DEFAULT),
        ];
        if let Some(t) = &robot.terrain {
            topics.push((RosTopic::Terrain, t.clone(), &types::STRING, Qos::DEFAULT));
        }
        for (which, topic, ty, qos) in topics {
            let s = node.subscriber(&topic, ty, qos).await.map_err(|e| anyhow!("subscribing to {topic}: {e}"))?;
            let (tx, robot) = (tx.clone(), robot.clone());
            tokio::spawn(async move {
                while let Some(sample) = s.recv().await {
                    if tx.send((Input::Ros2(robot.clone(), which), sample)).await.is_err() {
                        break;
                    }
                }
            });
        }
        tracing::info!(robot = robot.name, odom = robot.odom, applied = applied_topic, convention = %robot.convention, "ROS 2 robot");
        ros2_nodes.push(node);
    }
    ctx.spawn_health("ingest", Arc::new(ctx.counters.clone()));
    let mut ingest = Ingest {
        rejects: RejectLog::new(ctx.counters.clone()),
        ctx,
        config,
        hosting: opts.hosting.clone(),
        ros2_names: ros2.iter().map(|r| r.name.clone()).collect(),
        builders: HashMap::new(),
        recording,
        ros2_terrain: HashMap::new(),
        ros2_count: HashMap::new(),
    };
    tracing::info!(dt = opts.dt, robots = ?opts.hosting.robots, shard = ?opts.hosting.shard.map(|s| s.to_string()), record = ?opts.record, "ingest running");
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
    drop(ros2_nodes);
    Ok(())
}

#[cfg(test)]
mod options_tests {
    use super::*;

    #[test]
    fn the_typed_options_are_the_bare_binarys() {
        let o = IngestOptions::default();
        assert_eq!((o.dt, o.max_gap, o.max_speed), (0.1, 0.5, 10.0));
        assert!(o.hosting.robots.is_empty() && o.ros2_robots.is_none() && o.record.is_none());
    }
}
