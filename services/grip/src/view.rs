//! `grip view`: the fleet live in Foxglove. A Foxglove SDK WebSocket
//! server (`ws://127.0.0.1:8765` by default, Foxglove's own default) fed
//! from the fleet's Zenoh traffic, per robot:
//!
//! - `/robots/<robot>/pose`: `foxglove.PoseInFrame` in the `world` frame,
//!   and the `world -> <robot>` `foxglove.FrameTransform` on `/tf`, so the
//!   3D panel follows each robot;
//! - `/robots/<robot>/plan`: the planner's nominal path as
//!   `foxglove.PosesInFrame`;
//! - `/robots/<robot>/estimate`: JSON (`grip.view.Estimate`, schema below):
//!   alpha, trace P, NIS, the gate's outcome, the terrain, for the Plot
//!   and Raw Message panels.
//!
//! Messages are only encoded for channels a client subscribes to; with
//! no client connected, nothing is sent. Robots past
//! [`grip_router::live::MAX_ROBOTS`] get no channels (counted), as on the
//! live page. `docs/foxglove/grip-fleet.json` is a layout for it (the
//! compose fleet's robot-1 to robot-3: a 3D view of every pose and plan,
//! robot-1's alpha, everyone's trace P).

use anyhow::{Context, Result};
use clap::Args;
use foxglove::messages::{FrameTransform, Pose, PoseInFrame, PosesInFrame, Quaternion, Timestamp, Vector3};
use foxglove::{Channel, ChannelBuilder, RawChannel, Schema};
use grip_proto::msg::{CoeffEstimate, Odometry, PlanSummary};
use grip_proto::Keys;
use grip_runtime::CommonArgs;
use serde_json::json;
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

/// Arguments of `grip view`.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// Where the Foxglove WebSocket server listens (Foxglove's "Open
    /// connection" default is ws://localhost:8765). Port 0 picks a free one.
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub ws: SocketAddr,
    /// Fleet name and Zenoh endpoints (default: connect to the local fleet).
    #[command(flatten)]
    pub common: CommonArgs,
}

/// The frame every pose and path is in: the scenario's world.
pub const WORLD_FRAME: &str = "world";
/// The estimate channel's schema name.
pub const ESTIMATE_SCHEMA: &str = "grip.view.Estimate";

/// The JSON Schema of `/robots/<robot>/estimate`.
fn estimate_schema() -> serde_json::Value {
    json!({
        "title": ESTIMATE_SCHEMA,
        "type": "object",
        "properties": {
            "seq": { "type": "integer" },
            "terrain": { "type": ["string", "null"] },
            "alpha": { "type": "array", "items": { "type": "number" } },
            "sigma": { "type": "array", "items": { "type": "number" }, "description": "sqrt of P's diagonal" },
            "trace_p": { "type": "number" },
            "nis": { "type": ["number", "null"] },
            "prediction_error": { "type": "number" },
            "outcome": { "type": "string", "description": "the innovation gate's decision" },
            "seeded_from": { "type": ["string", "null"] }
        }
    })
}

/// One estimate as the estimate channel sends it (no I/O).
pub fn estimate_json(e: &CoeffEstimate) -> serde_json::Value {
    json!({
        "seq": e.seq,
        "terrain": e.terrain,
        "alpha": e.alpha,
        "sigma": e.sigma(),
        "trace_p": e.covariance_trace(),
        // JSON has no NaN: a NIS not computed (a regime change) is null.
        "nis": e.nis.is_finite().then_some(e.nis),
        "prediction_error": e.prediction_error,
        "outcome": e.outcome,
        "seeded_from": e.seeded.as_ref().map(|s| format!("{} r{}", s.terrain, s.revision)),
    })
}

fn yaw_quaternion(yaw: f64) -> Quaternion {
    Quaternion { x: 0.0, y: 0.0, z: (yaw / 2.0).sin(), w: (yaw / 2.0).cos() }
}

fn point(x: f64, y: f64) -> Vector3 {
    Vector3 { x, y, z: 0.0 }
}

/// A robot's odometry as a pose in the world frame.
pub fn pose_in_frame(odom: &Odometry, at: Timestamp) -> PoseInFrame {
    let p = odom.pose;
    PoseInFrame {
        timestamp: Some(at),
        frame_id: WORLD_FRAME.to_owned(),
        pose: Some(Pose { position: Some(point(p.x, p.y)), orientation: Some(yaw_quaternion(p.yaw)) }),
    }
}

/// The transform from the world to the robot's own frame (named after it).
pub fn frame_transform(odom: &Odometry, at: Timestamp) -> FrameTransform {
    let p = odom.pose;
    FrameTransform {
        timestamp: Some(at),
        parent_frame_id: WORLD_FRAME.to_owned(),
        child_frame_id: odom.robot.clone(),
        translation: Some(point(p.x, p.y)),
        rotation: Some(yaw_quaternion(p.yaw)),
    }
}

/// The planner's nominal path, each pose heading to the next.
pub fn planned_path(plan: &PlanSummary, at: Timestamp) -> PosesInFrame {
    let n = &plan.nominal;
    let poses = n
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let (from, to) = if i + 1 < n.len() { (p, &n[i + 1]) } else { (n.get(i.wrapping_sub(1)).unwrap_or(p), p) };
            let heading = (to[1] - from[1]).atan2(to[0] - from[0]);
            Pose { position: Some(point(p[0], p[1])), orientation: Some(yaw_quaternion(heading)) }
        })
        .collect();
    PosesInFrame { timestamp: Some(at), frame_id: WORLD_FRAME.to_owned(), poses }
}

struct RobotChannels {
    pose: Channel<PoseInFrame>,
    plan: Channel<PosesInFrame>,
    estimate: Arc<RawChannel>,
}

/// The channels, made on a robot's first message.
struct Channels {
    tf: Channel<FrameTransform>,
    robots: BTreeMap<String, RobotChannels>,
    counters: grip_runtime::Counters,
}

impl Channels {
    fn robot(&mut self, name: &str) -> Option<&RobotChannels> {
        if !self.robots.contains_key(name) {
            if self.robots.len() >= grip_router::live::MAX_ROBOTS {
                self.counters.incr("view.rejected.too_many_robots");
                return None;
            }
            let topic = |leaf: &str| format!("/robots/{name}/{leaf}");
            let schema = Schema::new(ESTIMATE_SCHEMA, "jsonschema", estimate_schema().to_string().into_bytes());
            match ChannelBuilder::new(topic("estimate")).message_encoding("json").schema(schema).build_raw() {
                Ok(estimate) => {
                    let channels = RobotChannels {
                        pose: ChannelBuilder::new(topic("pose")).build(),
                        plan: ChannelBuilder::new(topic("plan")).build(),
                        estimate,
                    };
                    self.robots.insert(name.to_owned(), channels);
                    tracing::info!(robot = name, "Foxglove channels /robots/{name}/{{pose,plan,estimate}}");
                }
                Err(e) => {
                    tracing::warn!(robot = name, "no Foxglove channels: {e}");
                    self.counters.incr("view.errors.channel");
                    return None;
                }
            }
        }
        self.robots.get(name)
    }
}

fn lock(channels: &Mutex<Channels>) -> std::sync::MutexGuard<'_, Channels> {
    channels.lock().unwrap_or_else(|e| e.into_inner())
}

/// Subscribes to `leaf` of every robot; each decoded message whose robot
/// is its key's goes to `log`.
async fn forward<M: grip_proto::Message + 'static>(
    session: &grip_runtime::zenoh::Session,
    keys: &Keys,
    leaf: &str,
    channels: &Arc<Mutex<Channels>>,
    robot_of: fn(&M) -> &String,
    log: fn(&mut Channels, &M, Timestamp),
) -> Result<()> {
    let channels = channels.clone();
    grip_runtime::on_robot_messages(session, keys, leaf, robot_of, move |msg: Option<M>| {
        let mut channels = lock(&channels);
        match msg {
            Some(msg) => log(&mut channels, &msg, Timestamp::now()),
            None => channels.counters.incr("view.rejected"),
        }
    })
    .await
}

/// Runs `grip view`: serves the fleet's poses, plans and estimates to
/// Foxglove until Ctrl-C.
pub fn run(a: ViewArgs) -> Result<()> {
    grip_runtime::init_tracing();
    crate::operator::with_session(&a.common, async |session, keys| {
        let server = foxglove::WebSocketServer::new()
            .name(format!("grip fleet {}", keys.fleet()))
            .bind(a.ws.ip().to_string(), a.ws.port())
            .start()
            .await
            .with_context(|| format!("starting the Foxglove WebSocket server on {}", a.ws))?;
        let channels = Arc::new(Mutex::new(Channels {
            tf: ChannelBuilder::new("/tf").build(),
            robots: BTreeMap::new(),
            counters: grip_runtime::Counters::default(),
        }));
        forward(
            session,
            keys,
            "odom",
            &channels,
            |m: &Odometry| &m.robot,
            |c, m, at| {
                // A robot past the cap gets no channels, and no transform either.
                if let Some(r) = c.robot(&m.robot) {
                    r.pose.log(&pose_in_frame(m, at));
                    c.tf.log(&frame_transform(m, at));
                }
            },
        )
        .await?;
        forward(
            session,
            keys,
            "plan",
            &channels,
            |m: &PlanSummary| &m.robot,
            |c, m, at| {
                if let Some(r) = c.robot(&m.robot) {
                    r.plan.log(&planned_path(m, at));
                }
            },
        )
        .await?;
        forward(
            session,
            keys,
            "coeffs",
            &channels,
            |m: &CoeffEstimate| &m.robot,
            |c, m, _| {
                if let Some(r) = c.robot(&m.robot) {
                    r.estimate.log(estimate_json(m).to_string().as_bytes());
                }
            },
        )
        .await?;
        println!("Foxglove live view of fleet {:?} on ws://{}:{} (Ctrl-C to stop)", keys.fleet(), a.ws.ip(), server.port());
        grip_runtime::shutdown_signal().await;
        server.stop().wait().await;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_proto::msg::{BodyTwist, PlanStatus, Pose2, UpdateOutcome};
    use grip_proto::{ModelId, SCHEMA_VERSION};

    #[test]
    fn poses_transforms_and_paths_are_in_the_world_frame_with_the_robots_heading() {
        let odom = Odometry {
            schema_version: SCHEMA_VERSION,
            robot: "robot-1".into(),
            seq: 1,
            stamp: 0.0,
            pose: Pose2 { x: 2.0, y: -1.0, yaw: std::f64::consts::FRAC_PI_2 },
            twist: BodyTwist { vx: 1.0, vy: 0.0, wz: 0.0 },
            terrain: None,
        };
        let at = Timestamp::new(5, 0);
        let pose = pose_in_frame(&odom, at).pose.unwrap();
        let q = pose.orientation.unwrap();
        assert_eq!(pose.position.unwrap(), point(2.0, -1.0));
        assert!((q.z - 0.5f64.sqrt()).abs() < 1e-12 && (q.w - 0.5f64.sqrt()).abs() < 1e-12, "{q:?}");
        let tf = frame_transform(&odom, at);
        assert_eq!((tf.parent_frame_id.as_str(), tf.child_frame_id.as_str()), (WORLD_FRAME, "robot-1"));
        let plan = PlanSummary {
            schema_version: SCHEMA_VERSION,
            robot: "robot-1".into(),
            seq: 1,
            stamp: 0.0,
            status: PlanStatus::Driving,
            command: [0.0, 0.0],
            cost: 0.0,
            iteration_ms: 1.0,
            samples: 8,
            horizon: 3,
            nominal: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]],
            waypoint: 0,
            model_id: None,
            odometry_stamp: None,
            fallback: None,
            uncertainty: None,
        };
        let path = planned_path(&plan, at);
        // East, then north, and the last keeps the heading into it.
        let yaw = |p: &Pose| {
            let q = p.orientation.as_ref().unwrap();
            2.0 * q.z.atan2(q.w)
        };
        let headings: Vec<f64> = path.poses.iter().map(yaw).collect();
        assert!(headings[0].abs() < 1e-12 && (headings[1] - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{headings:?}");
        assert!((headings[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{headings:?}");
        assert!(planned_path(&PlanSummary { nominal: vec![], ..plan }, at).poses.is_empty());
    }

    /// The committed layout names only topics `grip view` serves (for the
    /// compose fleet's robot-1 to robot-3) and fields the estimate has.
    #[test]
    fn the_committed_foxglove_layout_uses_only_what_grip_view_serves() {
        let layout: serde_json::Value = serde_json::from_str(include_str!("../../../docs/foxglove/grip-fleet.json")).unwrap();
        let served = |topic: &str| {
            topic == "/tf"
                || ["robot-1", "robot-2", "robot-3"]
                    .iter()
                    .any(|r| ["pose", "plan", "estimate"].iter().any(|leaf| topic == format!("/robots/{r}/{leaf}")))
        };
        let fields: Vec<String> = estimate_schema()["properties"].as_object().unwrap().keys().cloned().collect();
        let mut used = 0;
        for (id, config) in layout["configById"].as_object().unwrap() {
            for topic in config["topics"].as_object().into_iter().flat_map(|t| t.keys()) {
                assert!(served(topic), "{id} shows {topic}");
                used += 1;
            }
            let paths = config["paths"].as_array().into_iter().flatten().filter_map(|p| p["value"].as_str());
            for path in paths.chain(config["topicPath"].as_str()) {
                let (topic, field) = path.split_once('.').unwrap_or((path, ""));
                let field = field.split('[').next().unwrap_or("");
                assert!(served(topic) && (field.is_empty() || fields.iter().any(|f| f == field)), "{id} plots {path}");
                used += 1;
            }
        }
        assert!(used >= 10, "the layout shows almost nothing: {used} topics and paths");
        // Every panel placed in the layout is configured.
        let text = layout["layout"].to_string();
        for id in layout["configById"].as_object().unwrap().keys() {
            assert!(text.contains(id.as_str()), "{id} is configured but not placed");
        }
    }

    #[test]
    fn an_estimate_shows_sigma_from_p_and_a_missing_nis_as_null() {
        let e = CoeffEstimate {
            schema_version: SCHEMA_VERSION,
            robot: "robot-1".into(),
            model_id: ModelId::from_digest(&[1; 16]),
            seq: 9,
            stamp: 0.0,
            terrain: Some("ice".into()),
            alpha: vec![1.0, 2.0],
            covariance: vec![0.04, 0.0, 0.0, 0.25],
            prediction_error: 0.1,
            nis: f64::NAN,
            outcome: UpdateOutcome::RegimeChange,
            segment_samples: 3,
            seeded: None,
        };
        let v = estimate_json(&e);
        let close = |v: &serde_json::Value, want: f64| v.as_f64().is_some_and(|x| (x - want).abs() < 1e-12);
        assert!(close(&v["sigma"][0], 0.2) && close(&v["sigma"][1], 0.5), "{v}");
        assert!(close(&v["trace_p"], 0.29), "{v}");
        assert!(v["nis"].is_null());
        assert_eq!(v["terrain"], "ice");
    }
}
