//! Foxglove's well-known schemas, JSON-encoded, so that Foxglove's 3D panel
//! shows a dataset's robot without any configuration: its pose at up to
//! 20 Hz of odometry (`foxglove.PoseInFrame`), the transform from the
//! dataset's world frame to the robot (`foxglove.FrameTransform`, so the
//! panel can follow it) and the whole driven path in one message at the
//! log's start (`foxglove.PosesInFrame`). The field names are Foxglove's
//! (github.com/foxglove/foxglove-sdk, `schemas/jsonschema`); the JSON
//! Schemas written beside them are this crate's, naming those fields.
//! The grip channels stay as they are: these are views of the same
//! odometry, derived on writing and never read back.

use grip_proto::msg::Odometry;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

pub const POSE_IN_FRAME: &str = "foxglove.PoseInFrame";
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
pub const POSES_IN_FRAME: &str = "foxglove.PosesInFrame";

/// Channel topics of the Foxglove views.
pub mod topic {
    pub const POSE: &str = "/foxglove/pose";
    pub const TRANSFORM: &str = "/tf";
    pub const PATH: &str = "/foxglove/path";
}

/// The frame odometry poses are in.
pub const WORLD_FRAME: &str = "odom";
/// Points of the driven path at most this close are one.
pub const PATH_STEP_M: f64 = 0.05;
/// Poses and transforms are written at most this often (20 Hz): smooth in
/// a player, and a 50 Hz log's dataset does not grow by its odometry twice.
pub const VIEW_PERIOD_S: f64 = 0.05;

/// The odometry samples the views show: the first, then each at least
/// [`VIEW_PERIOD_S`] after the last one shown.
pub fn view_samples(odometry: &[Odometry]) -> impl Iterator<Item = &Odometry> {
    let mut last = f64::NEG_INFINITY;
    odometry.iter().filter(move |o| {
        let due = o.stamp - last >= VIEW_PERIOD_S - 1e-9;
        if due {
            last = o.stamp;
        }
        due
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseInFrame {
    pub timestamp: Time,
    pub frame_id: String,
    pub pose: Pose,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    pub timestamp: Time,
    pub parent_frame_id: String,
    pub child_frame_id: String,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PosesInFrame {
    pub timestamp: Time,
    pub frame_id: String,
    pub poses: Vec<Pose>,
}

/// `stamp` seconds (clamped at 0, as MCAP times are) as Foxglove's time.
pub fn time(stamp: f64) -> Time {
    let stamp = stamp.max(0.0);
    let sec = stamp.floor();
    Time { sec: sec as u64, nsec: (((stamp - sec) * 1e9).round() as u32).min(999_999_999) }
}

/// A planar pose as a 3-D one: on the ground, turned by `yaw` about z.
pub fn pose(o: &Odometry) -> Pose {
    let half = 0.5 * o.pose.yaw;
    Pose {
        position: Vector3 { x: o.pose.x, y: o.pose.y, z: 0.0 },
        orientation: Quaternion { x: 0.0, y: 0.0, z: half.sin(), w: half.cos() },
    }
}

pub fn pose_in_frame(o: &Odometry) -> PoseInFrame {
    PoseInFrame { timestamp: time(o.stamp), frame_id: WORLD_FRAME.to_owned(), pose: pose(o) }
}

/// World frame to the robot's own frame, named after the robot.
pub fn frame_transform(o: &Odometry) -> FrameTransform {
    let p = pose(o);
    FrameTransform {
        timestamp: time(o.stamp),
        parent_frame_id: WORLD_FRAME.to_owned(),
        child_frame_id: o.robot.clone(),
        translation: p.position,
        rotation: p.orientation,
    }
}

/// The driven path, a point every [`PATH_STEP_M`], stamped at its first
/// sample so that a player shows all of it from the start; none for a log
/// without odometry.
pub fn path(odometry: &[Odometry]) -> Option<PosesInFrame> {
    let first = odometry.first()?;
    let mut poses: Vec<Pose> = Vec::new();
    for o in odometry {
        let far = poses.last().is_none_or(|p| (p.position.x - o.pose.x).hypot(p.position.y - o.pose.y) >= PATH_STEP_M);
        if far {
            poses.push(pose(o));
        }
    }
    Some(PosesInFrame { timestamp: time(first.stamp), frame_id: WORLD_FRAME.to_owned(), poses })
}

/// The JSON Schema written with each channel.
pub fn schema(name: &str) -> String {
    let time = json!({"type": "object", "title": "time", "properties": {
        "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}});
    let vector = json!({"type": "object", "title": "foxglove.Vector3", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}});
    let quaternion = json!({"type": "object", "title": "foxglove.Quaternion", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}});
    let pose = json!({"type": "object", "title": "foxglove.Pose", "properties": {"position": vector, "orientation": quaternion}});
    let properties: Value = match name {
        POSE_IN_FRAME => json!({"timestamp": time, "frame_id": {"type": "string"}, "pose": pose}),
        FRAME_TRANSFORM => json!({"timestamp": time, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
                                  "translation": vector, "rotation": quaternion}),
        POSES_IN_FRAME => json!({"timestamp": time, "frame_id": {"type": "string"}, "poses": {"type": "array", "items": pose}}),
        _ => json!({}),
    };
    json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": name, "type": "object", "properties": properties})
        .to_string()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_proto::msg::{BodyTwist, Pose2};
    use grip_proto::SCHEMA_VERSION;

    fn odom(x: f64, yaw: f64, stamp: f64) -> Odometry {
        Odometry {
            schema_version: SCHEMA_VERSION,
            robot: "husky".into(),
            seq: 0,
            stamp,
            pose: Pose2 { x, y: 1.0, yaw },
            twist: BodyTwist { vx: 0.0, vy: 0.0, wz: 0.0 },
            terrain: None,
        }
    }

    #[test]
    fn a_planar_pose_is_a_ground_pose_turned_about_z() {
        let p = pose_in_frame(&odom(2.0, std::f64::consts::FRAC_PI_2, 12.25));
        assert_eq!(p.timestamp, Time { sec: 12, nsec: 250_000_000 });
        assert_eq!((p.pose.position.x, p.pose.position.y, p.pose.position.z), (2.0, 1.0, 0.0));
        let q = p.pose.orientation;
        let half = std::f64::consts::FRAC_PI_4;
        assert!(q.x == 0.0 && q.y == 0.0 && (q.z - half.sin()).abs() < 1e-12 && (q.w - half.cos()).abs() < 1e-12);
        let tf = frame_transform(&odom(2.0, 0.0, 1.0));
        assert_eq!((tf.parent_frame_id.as_str(), tf.child_frame_id.as_str()), (WORLD_FRAME, "husky"));
        assert_eq!(time(-3.0), Time { sec: 0, nsec: 0 });
    }

    #[test]
    fn views_show_at_most_twenty_samples_a_second() {
        let log: Vec<Odometry> = (0..100).map(|i| odom(0.0, 0.0, f64::from(i) * 0.02)).collect();
        let shown: Vec<f64> = view_samples(&log).map(|o| o.stamp).collect();
        assert_eq!(shown.len(), 34, "2 s of 50 Hz at 20 Hz: every third sample (0.06 s apart), {shown:?}");
        assert!(shown.windows(2).all(|w| w[1] - w[0] >= VIEW_PERIOD_S - 1e-9));
    }

    #[test]
    fn the_path_keeps_a_point_every_step() {
        let moving: Vec<Odometry> = (0..100).map(|i| odom(f64::from(i) * 0.1, 0.0, 5.0 + f64::from(i))).collect();
        let p = path(&moving).unwrap();
        assert_eq!(p.poses.len(), 100, "10 cm apart: every sample");
        assert_eq!(p.timestamp, Time { sec: 5, nsec: 0 }, "stamped at the first sample");
        let standing: Vec<Odometry> = (0..100).map(|i| odom(3.0, 0.0, f64::from(i))).collect();
        assert_eq!(path(&standing).unwrap().poses.len(), 1);
        assert!(path(&[]).is_none());
        let value: Value = serde_json::from_str(&schema(POSES_IN_FRAME)).unwrap();
        assert_eq!(value["title"], POSES_IN_FRAME);
        assert!(value["properties"]["poses"]["items"]["properties"]["orientation"]["properties"]["w"].is_object());
    }
}
