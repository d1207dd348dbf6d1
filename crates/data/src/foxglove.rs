//! Foxglove's well-known schemas, JSON-encoded, so that Foxglove's 3D panel
//! shows a dataset's robot without any configuration: its pose at up to
//! 20 Hz of odometry (`foxglove.PoseInFrame`), the transform from the
//! dataset's world frame to the robot (`foxglove.FrameTransform`, so the
//! panel can follow it) and the whole driven path in one message at the
//! log's start (`foxglove.PosesInFrame`), and that path again as terrain
//! patches, one coloured, labelled strip per terrain span
//! (`foxglove.SceneUpdate`). The field names are Foxglove's
//! (github.com/foxglove/foxglove-sdk, `schemas/jsonschema`); the JSON
//! Schemas written beside them are this crate's, naming those fields.
//! The grip channels stay as they are: these are views of the same
//! odometry, derived on writing and never read back.
//!
//! One file: the four views share `Time`, `Pose` and `Quaternion`, and
//! `schema` must name exactly the fields the structs above it serialise;
//! most of the lines are field docs, and about 90 are tests.

use crate::log::RobotLog;
use grip_proto::msg::Odometry;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

/// Schema name of the pose view ([`PoseInFrame`] on [`topic::POSE`]).
pub const POSE_IN_FRAME: &str = "foxglove.PoseInFrame";
/// Schema name of the transform view ([`FrameTransform`] on [`topic::TRANSFORM`]).
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
/// Schema name of the driven-path view ([`PosesInFrame`] on [`topic::PATH`]).
pub const POSES_IN_FRAME: &str = "foxglove.PosesInFrame";
/// Schema name of the terrain patches ([`SceneUpdate`] on [`topic::TERRAIN`]).
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";

/// Channel topics of the Foxglove views.
pub mod topic {
    /// The robot's pose at up to 20 Hz ([`super::POSE_IN_FRAME`]).
    pub const POSE: &str = "/foxglove/pose";
    /// World frame to the robot's frame at the same samples ([`super::FRAME_TRANSFORM`]).
    pub const TRANSFORM: &str = "/tf";
    /// The whole driven path, one message at the log's start ([`super::POSES_IN_FRAME`]).
    pub const PATH: &str = "/foxglove/path";
    /// Terrain patches along the path, one message at the log's start
    /// ([`super::SCENE_UPDATE`]).
    pub const TERRAIN: &str = "/foxglove/terrain";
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

/// Foxglove's `time`: a stamp (s, on the log's clock) as whole seconds and
/// nanoseconds; see [`time`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: u64,
    /// Nanoseconds past `sec`, 0 to 999,999,999.
    pub nsec: u32,
}

/// `foxglove.Vector3`: here a position or translation (m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m); 0 for a ground robot's poses.
    pub z: f64,
}

/// `foxglove.Quaternion`: a rotation as a unit quaternion, `w` the scalar part.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x of the vector part.
    pub x: f64,
    /// y of the vector part.
    pub y: f64,
    /// z of the vector part (`sin(yaw / 2)` for a planar heading).
    pub z: f64,
    /// The scalar part (`cos(yaw / 2)` for a planar heading).
    pub w: f64,
}

/// `foxglove.Pose`: a position and orientation in the message's frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `foxglove.PoseInFrame`: the robot's pose at one odometry sample ([`topic::POSE`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseInFrame {
    /// The odometry sample's stamp.
    pub timestamp: Time,
    /// Frame the pose is in ([`WORLD_FRAME`]).
    pub frame_id: String,
    /// The robot's pose, on the ground plane.
    pub pose: Pose,
}

/// `foxglove.FrameTransform`: world frame to the robot's frame at one
/// odometry sample ([`topic::TRANSFORM`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    /// The odometry sample's stamp.
    pub timestamp: Time,
    /// The world frame ([`WORLD_FRAME`]).
    pub parent_frame_id: String,
    /// The robot's frame, named after the robot.
    pub child_frame_id: String,
    /// The robot's position in the parent frame (m).
    pub translation: Vector3,
    /// The robot's orientation in the parent frame.
    pub rotation: Quaternion,
}

/// `foxglove.PosesInFrame`: the driven path ([`topic::PATH`]); see [`path`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PosesInFrame {
    /// Stamp of the log's first odometry sample.
    pub timestamp: Time,
    /// Frame the poses are in ([`WORLD_FRAME`]).
    pub frame_id: String,
    /// A pose every [`PATH_STEP_M`] along the path, in driving order.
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

/// The pose view of one odometry sample, in [`WORLD_FRAME`].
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

/// `foxglove.Color`: RGBA, every channel in [0, 1].
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Color {
    /// Red, 0 to 1.
    pub r: f64,
    /// Green, 0 to 1.
    pub g: f64,
    /// Blue, 0 to 1.
    pub b: f64,
    /// Opacity, 0 (transparent) to 1 (opaque).
    pub a: f64,
}

/// `foxglove.KeyValuePair`: one metadata entry of a [`SceneEntity`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KeyValuePair {
    /// The key.
    pub key: String,
    /// Its value, as text.
    pub value: String,
}

/// `foxglove.LinePrimitive`; `type` 0 is a line strip.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinePrimitive {
    /// Foxglove's `type`: 0 line strip, 1 line loop, 2 line list.
    #[serde(rename = "type")]
    pub kind: u8,
    /// Origin of `points` in the entity's frame.
    pub pose: Pose,
    /// Metres (not pixels: `scale_invariant` is false), so a strip is a patch of ground.
    pub thickness: f64,
    /// Whether `thickness` is in screen pixels (true) or metres (false).
    pub scale_invariant: bool,
    /// The vertices (m), relative to `pose`.
    pub points: Vec<Vector3>,
    /// Colour of the whole line, used when `colors` is empty.
    pub color: Color,
    /// One colour per point; empty for the single `color`.
    pub colors: Vec<Color>,
    /// Indices into `points` (and `colors`) to draw; empty for all, in order.
    pub indices: Vec<u32>,
}

/// `foxglove.TextPrimitive`: a text in the scene (a terrain patch's name).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TextPrimitive {
    /// Where the text is, in the entity's frame.
    pub pose: Pose,
    /// Whether the text always faces the camera.
    pub billboard: bool,
    /// Height of one line of text.
    pub font_size: f64,
    /// Whether the text keeps its on-screen size at any camera distance.
    pub scale_invariant: bool,
    /// Text colour.
    pub color: Color,
    /// The text.
    pub text: String,
}

/// `foxglove.SceneEntity` with lines and texts; its other primitive lists are empty.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneEntity {
    /// Stamp of the log's first odometry sample.
    pub timestamp: Time,
    /// Frame the entity is in ([`WORLD_FRAME`]).
    pub frame_id: String,
    /// Identifier, unique in the scene (`terrain-<span index>`).
    pub id: String,
    /// Zero: shown until replaced or deleted.
    pub lifetime: Time,
    /// Whether the entity follows `frame_id` as it moves (false: stays where drawn).
    pub frame_locked: bool,
    /// Shown with the entity: `terrain`, and the span's first and last stamp
    /// (`from_s`, `to_s`, s).
    pub metadata: Vec<KeyValuePair>,
    /// Arrow primitives; always empty here.
    pub arrows: Vec<Value>,
    /// Cube primitives; always empty here.
    pub cubes: Vec<Value>,
    /// Sphere primitives; always empty here.
    pub spheres: Vec<Value>,
    /// Cylinder primitives; always empty here.
    pub cylinders: Vec<Value>,
    /// Line primitives: the terrain strip.
    pub lines: Vec<LinePrimitive>,
    /// Triangle primitives; always empty here.
    pub triangles: Vec<Value>,
    /// Text primitives: the terrain's name at the strip's start.
    pub texts: Vec<TextPrimitive>,
    /// Model primitives; always empty here.
    pub models: Vec<Value>,
}

/// `foxglove.SceneUpdate`: the terrain patches ([`topic::TERRAIN`]); see
/// [`terrain_patches`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneUpdate {
    /// Entities to delete first; always empty here.
    pub deletions: Vec<Value>,
    /// Entities to add or replace: one per labelled terrain span.
    pub entities: Vec<SceneEntity>,
}

/// Width of a terrain patch (m): about a ground robot's track.
pub const TERRAIN_PATCH_WIDTH_M: f64 = 0.6;

/// A terrain's colour: the same name always gets the same hue (FNV-1a of
/// the name), at a saturation and lightness readable on Foxglove's grid.
pub fn terrain_color(terrain: &str) -> Color {
    let hash = terrain.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    let hue = (hash % 360) as f64 / 60.0;
    // HSV with s = 0.7, v = 0.9 to RGB.
    let (v, c) = (0.9, 0.9 * 0.7);
    let x = c * (1.0 - (hue % 2.0 - 1.0).abs());
    let (r, g, b) = match hue as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    Color { r: r + m, g: g + m, b: b + m, a: 0.6 }
}

/// The driven path as terrain patches: one entity per span of odometry on
/// one terrain (its sample's own terrain, else the log's label at its
/// stamp), a strip [`TERRAIN_PATCH_WIDTH_M`] wide through a point every
/// [`PATH_STEP_M`] in the terrain's colour, named by a text at its start.
/// Each strip starts where the one before it ended, so the path has no
/// holes. Unlabelled spans get no patch; a log with no labelled odometry
/// gets none. Stamped at the first sample, as [`path`] is.
pub fn terrain_patches(log: &RobotLog) -> Option<SceneUpdate> {
    let first = log.odometry.first()?;
    let mut spans: Vec<(Option<&str>, f64, f64, Vec<Vector3>)> = Vec::new();
    for o in &log.odometry {
        let terrain = o.terrain.as_deref().or(log.terrain_at(o.stamp));
        let point = Vector3 { x: o.pose.x, y: o.pose.y, z: 0.0 };
        match spans.last_mut() {
            Some(span) if span.0 == terrain => {
                span.2 = o.stamp;
                let far = span.3.last().is_none_or(|p| (p.x - point.x).hypot(p.y - point.y) >= PATH_STEP_M);
                if far {
                    span.3.push(point);
                }
            }
            last => {
                let mut points: Vec<Vector3> = last.and_then(|span| span.3.last().copied()).into_iter().collect();
                points.push(point);
                spans.push((terrain, o.stamp, o.stamp, points));
            }
        }
    }
    let upright = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };
    let origin = Pose { position: Vector3 { x: 0.0, y: 0.0, z: 0.0 }, orientation: upright };
    let entities: Vec<SceneEntity> = spans
        .into_iter()
        .enumerate()
        .filter_map(|(i, (terrain, from, to, points))| {
            let terrain = terrain?;
            let color = terrain_color(terrain);
            let label_at = Pose { position: Vector3 { z: 0.5, ..points[points.len().min(2) - 1] }, orientation: upright };
            Some(SceneEntity {
                timestamp: time(first.stamp),
                frame_id: WORLD_FRAME.to_owned(),
                id: format!("terrain-{i}"),
                lifetime: Time { sec: 0, nsec: 0 },
                frame_locked: false,
                metadata: vec![
                    KeyValuePair { key: "terrain".into(), value: terrain.to_owned() },
                    KeyValuePair { key: "from_s".into(), value: format!("{from:.3}") },
                    KeyValuePair { key: "to_s".into(), value: format!("{to:.3}") },
                ],
                arrows: Vec::new(),
                cubes: Vec::new(),
                spheres: Vec::new(),
                cylinders: Vec::new(),
                lines: vec![LinePrimitive {
                    kind: 0,
                    pose: origin,
                    thickness: TERRAIN_PATCH_WIDTH_M,
                    scale_invariant: false,
                    points,
                    color,
                    colors: Vec::new(),
                    indices: Vec::new(),
                }],
                triangles: Vec::new(),
                texts: vec![TextPrimitive {
                    pose: label_at,
                    billboard: true,
                    font_size: 14.0,
                    scale_invariant: true,
                    color: Color { a: 1.0, ..color },
                    text: terrain.to_owned(),
                }],
                models: Vec::new(),
            })
        })
        .collect();
    (!entities.is_empty()).then_some(SceneUpdate { deletions: Vec::new(), entities })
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
        SCENE_UPDATE => {
            let color = json!({"type": "object", "title": "foxglove.Color", "properties": {
                "r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}}});
            let list = |items: Value| json!({"type": "array", "items": items});
            let any = json!({"type": "object"});
            let line = json!({"type": "object", "title": "foxglove.LinePrimitive", "properties": {
                "type": {"type": "integer", "minimum": 0, "maximum": 2}, "pose": pose, "thickness": {"type": "number"},
                "scale_invariant": {"type": "boolean"}, "points": list(vector.clone()), "color": color,
                "colors": list(color.clone()), "indices": list(json!({"type": "integer", "minimum": 0}))}});
            let text = json!({"type": "object", "title": "foxglove.TextPrimitive", "properties": {
                "pose": pose, "billboard": {"type": "boolean"}, "font_size": {"type": "number"},
                "scale_invariant": {"type": "boolean"}, "color": color, "text": {"type": "string"}}});
            let pair = json!({"type": "object", "title": "foxglove.KeyValuePair", "properties": {
                "key": {"type": "string"}, "value": {"type": "string"}}});
            let entity = json!({"type": "object", "title": "foxglove.SceneEntity", "properties": {
                "timestamp": time, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": time,
                "frame_locked": {"type": "boolean"}, "metadata": list(pair), "arrows": list(any.clone()),
                "cubes": list(any.clone()), "spheres": list(any.clone()), "cylinders": list(any.clone()),
                "lines": list(line), "triangles": list(any.clone()), "texts": list(text), "models": list(any.clone())}});
            json!({"deletions": list(any), "entities": list(entity)})
        }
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
    fn terrain_patches_follow_the_labels_without_holes() {
        use grip_proto::msg::TerrainLabel;
        let mut log = RobotLog { robot: "husky".into(), ..Default::default() };
        log.odometry = (0..100).map(|i| odom(f64::from(i) * 0.1, 0.0, f64::from(i))).collect();
        let label = |stamp: f64, terrain: &str| TerrainLabel {
            schema_version: SCHEMA_VERSION,
            robot: "husky".into(),
            stamp,
            terrain: terrain.into(),
        };
        assert!(terrain_patches(&log).is_none(), "no labels, no patches");
        log.labels = vec![label(10.0, "grass"), label(60.0, "ice")];
        let scene = terrain_patches(&log).unwrap();
        // 0-9 s is unlabelled: no patch there.
        assert_eq!(scene.entities.len(), 2);
        let (grass, ice) = (&scene.entities[0], &scene.entities[1]);
        assert_eq!((grass.texts[0].text.as_str(), ice.texts[0].text.as_str()), ("grass", "ice"));
        assert_eq!(grass.metadata[1].value, "10.000");
        assert_eq!(grass.metadata[2].value, "59.000");
        let (g, i) = (&grass.lines[0].points, &ice.lines[0].points);
        // Grass starts where the unlabelled span ended (x = 0.9) and runs to 5.9 m; ice starts there.
        assert_eq!((g.len(), g[0].x, g[g.len() - 1].x), (51, 0.9, 5.9));
        assert_eq!((i[0].x, i[1].x, i[i.len() - 1].x), (5.9, 6.0, 9.9));
        assert_ne!(grass.lines[0].color, ice.lines[0].color);
        assert_eq!(terrain_color("ice"), ice.lines[0].color, "one colour per name");
        assert!(grass.timestamp == time(0.0) && ice.lifetime == Time { sec: 0, nsec: 0 });
        // A sample's own terrain wins over the label.
        log.odometry[80].terrain = Some("puddle".into());
        assert_eq!(terrain_patches(&log).unwrap().entities.len(), 4);
        let value: Value = serde_json::from_str(&schema(SCENE_UPDATE)).unwrap();
        assert!(value["properties"]["entities"]["items"]["properties"]["lines"]["items"]["properties"]["points"].is_object());
        let json = serde_json::to_value(&scene).unwrap();
        assert_eq!(json["entities"][0]["lines"][0]["type"], 0);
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
