//! ROS 2 bags written by an independent implementation, the official
//! `mcap-ros2-support` Python package (`write_ros2_bag.py` beside this
//! file), read back by `grip_data::read_bag`: every value the script wrote
//! must come back, and transitions must build from the log.
//!
//! The test makes its own Python environment (`simulator/ensure_env.py`:
//! a venv under target/ with the simulator's `test` extras, which pin
//! mcap-ros2-support); without python3 it fails, it does not skip.

#![allow(clippy::unwrap_used)]

use grip_data::{
    build_transitions, read_bag, write_dataset_keeping_bag, BuilderConfig, DataError, Dataset, DatasetMeta, RobotLog, Ros2Options,
};
use grip_ros2::cdr::Stamp;
use serde_json::Value;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::Command;

const INSTALL: &str = "simulator/ensure_env.py installs mcap-ros2-support (the simulator's test extras)";
// The drive the script writes: a circle of radius V / W.
const V: f64 = 0.5;
const W: f64 = 0.25;

struct Bags {
    dir: tempfile::TempDir,
    expected: Value,
}

impl Bags {
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn topic(&self, bag: &str, topic: &str) -> &Vec<Value> {
        self.expected["bags"][bag]["topics"][topic].as_array().unwrap_or_else(|| panic!("expected.json has no {bag} {topic}"))
    }
}

/// The interpreter of the test environment, made on first use.
fn python() -> PathBuf {
    let ensure = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../simulator/ensure_env.py");
    let env = Path::new(env!("CARGO_TARGET_TMPDIR")).join("grip-pyenv");
    let out = Command::new("python3").arg(&ensure).arg(&env).output().unwrap_or_else(|e| panic!("cannot run python3 ({e})"));
    assert!(out.status.success(), "{} failed:\n{}", ensure.display(), String::from_utf8_lossy(&out.stderr));
    PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
}

fn write_bags() -> Bags {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/write_ros2_bag.py");
    let dir = tempfile::tempdir().unwrap();
    let out = match Command::new(python()).arg(&script).arg(dir.path()).output() {
        Ok(out) => out,
        Err(e) => panic!("cannot run python3 ({e}): this test needs Python 3 with the mcap-ros2-support package: {INSTALL}"),
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        let hint =
            if out.status.code() == Some(3) || stderr.contains("ModuleNotFoundError") { format!("; {INSTALL}") } else { String::new() };
        panic!("{} failed ({}){hint}:\n{stderr}", script.display(), out.status);
    }
    let text = std::fs::read_to_string(dir.path().join("expected.json")).unwrap();
    Bags { dir, expected: serde_json::from_str(&text).unwrap() }
}

fn f(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} in {v}"))
}

fn u(v: &Value, key: &str) -> u64 {
    v[key].as_u64().unwrap_or_else(|| panic!("{key} in {v}"))
}

fn header_stamp(v: &Value) -> f64 {
    Stamp { sec: u(v, "sec") as i32, nanosec: u(v, "nanosec") as u32 }.seconds()
}

fn angle_between(a: f64, b: f64) -> f64 {
    grip_data::se2::wrap_angle(a - b)
}

/// Odometry as written: header stamps, poses, yaw from the quaternion, body twists.
fn assert_odometry(log: &RobotLog, expected: &[Value], x_offset: f64) {
    assert_eq!(log.odometry.len(), expected.len());
    let t0 = log.odometry[0].stamp;
    let r = V / W;
    for (i, (o, e)) in log.odometry.iter().zip(expected).enumerate() {
        assert_eq!(o.seq, i as u64);
        assert_eq!(o.robot, "jackal");
        assert_eq!(o.stamp, header_stamp(e), "odometry {i}: the header stamp");
        assert!((o.stamp - u(e, "log_time") as f64 * 1e-9 + 0.0015).abs() < 1e-6, "odometry {i}: not the log time");
        assert!((o.pose.x - f(e, "x")).abs() < 1e-12 && (o.pose.y - f(e, "y")).abs() < 1e-12, "odometry {i}: {o:?} vs {e}");
        assert!(angle_between(o.pose.yaw, f(e, "yaw")).abs() < 1e-12, "odometry {i}: yaw {} vs {e}", o.pose.yaw);
        assert!((-PI..=PI).contains(&o.pose.yaw));
        assert_eq!((o.twist.vx, o.twist.vy, o.twist.wz), (f(e, "vx"), f(e, "vy"), f(e, "wz")), "odometry {i}");
        // And, independently of the JSON: a circle of radius V / W, heading W t.
        let t = o.stamp - t0;
        let (x, y) = (o.pose.x - x_offset, o.pose.y);
        assert!((x.hypot(y - r) - r).abs() < 1e-9, "odometry {i} is off the circle: {o:?}");
        assert!(angle_between(o.pose.yaw, W * t).abs() < 1e-6, "odometry {i}: yaw {} at t = {t}", o.pose.yaw);
    }
}

fn assert_transitions(log: &RobotLog, terrain: Option<&str>) {
    let (transitions, report) = build_transitions(log, &BuilderConfig::default());
    // 40 s at dt 0.1 (the default tolerance ends a step at 0.08 s at 50 Hz).
    assert!(transitions.len() > 400, "{report:?}");
    assert_eq!((report.odometry, report.commands), (log.odometry.len() as u64, log.commands.len() as u64));
    assert!(report.dropped.is_empty(), "{report:?}");
    let r = V / W;
    for t in &transitions {
        assert!(t.dt > 0.07 && t.dt < 0.11, "{t:?}");
        assert_eq!(t.state[3..], [V, 0.01, W]);
        assert!(t.control == [V, W] || t.control == [0.75, W], "{t:?}");
        // On a circle, the step in the start's body frame is (r sin, r (1 - cos)) of the turn.
        let turn = W * t.dt;
        let want = [r * turn.sin(), r * (1.0 - turn.cos()), turn];
        for (got, want) in t.next[..3].iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{t:?}: {want}");
        }
        assert_eq!(t.terrain.as_deref(), terrain);
    }
}

#[test]
fn twist_bag_from_mcap_ros2_support_reads_back_exactly() {
    let bags = write_bags();
    let path = bags.path("circle_twist.mcap");
    let opts = Ros2Options { terrain: Some("sidewalk".into()), ..Default::default() };
    let log = read_bag(&path, "jackal", &opts).unwrap();
    assert_odometry(&log, bags.topic("circle_twist.mcap", "/odom"), 0.0);
    let expected = bags.topic("circle_twist.mcap", "/cmd_vel");
    assert_eq!(log.commands.len(), expected.len());
    for (i, (c, e)) in log.commands.iter().zip(expected).enumerate() {
        let log_time = u(e, "log_time");
        let want = (log_time / 1_000_000_000) as f64 + (log_time % 1_000_000_000) as f64 * 1e-9;
        assert_eq!(c.stamp, want, "command {i}: a Twist is stamped with its log time");
        assert_eq!((c.linear, c.angular), (f(e, "linear"), f(e, "angular")), "command {i}");
    }
    assert_eq!(log.labels.len(), 1);
    assert_eq!((log.labels[0].stamp, log.labels[0].terrain.as_str()), (log.odometry[0].stamp, "sidewalk"));
    assert_transitions(&log, Some("sidewalk"));
}

#[test]
fn twist_stamped_bag_with_two_odometry_topics_needs_one_named() {
    let bags = write_bags();
    let path = bags.path("circle_stamped.mcap");
    let err = read_bag(&path, "jackal", &Ros2Options::default()).unwrap_err();
    assert!(matches!(err, DataError::Invalid { .. }), "{err:?}");
    let e = err.to_string();
    assert!(e.contains("several nav_msgs/msg/Odometry channels: /odometry/filtered, /wheel/odom"), "{e}");
    assert!(e.contains("Ros2Options::odometry_topic") && e.contains("/cmd_vel (geometry_msgs/msg/TwistStamped, cdr)"), "{e}");

    for (topic, offset) in [("/wheel/odom", 0.5), ("/odometry/filtered", 0.0)] {
        let opts = Ros2Options { odometry_topic: Some(topic.into()), ..Default::default() };
        let log = read_bag(&path, "jackal", &opts).unwrap();
        assert_odometry(&log, bags.topic("circle_stamped.mcap", topic), offset);
        let expected = bags.topic("circle_stamped.mcap", "/cmd_vel");
        assert_eq!(log.commands.len(), expected.len());
        for (i, (c, e)) in log.commands.iter().zip(expected).enumerate() {
            assert_eq!(c.stamp, header_stamp(e), "command {i}: a TwistStamped is stamped with its header");
            assert!((u(e, "log_time") as f64 * 1e-9 - c.stamp - 0.002).abs() < 1e-6, "command {i}: not the log time");
            assert_eq!((c.linear, c.angular), (f(e, "linear"), f(e, "angular")), "command {i}");
        }
        assert!(log.labels.is_empty());
        assert_transitions(&log, None);
    }
}

#[test]
fn the_writer_is_the_independent_one() {
    let bags = write_bags();
    let writer = bags.expected["writer"].as_str().unwrap();
    assert!(writer.starts_with("mcap-ros2-support "), "{writer}");
    // Its header names the Python library, not ours.
    let bytes = std::fs::read(bags.path("circle_twist.mcap")).unwrap();
    let text = String::from_utf8_lossy(&bytes[..256.min(bytes.len())]).into_owned();
    assert!(text.contains("mcap-ros2-support") && text.contains("ros2"), "{text:?}");
}

/// What the official reader (`mcap` + `mcap-ros2-support`'s decoder, as a
/// Foxglove-like tool would read it) decodes on each of `topics` of the
/// MCAP file at `path`: per topic, the number of messages and the first one.
fn decoded_by_the_official_reader(path: &Path, topics: &[&str]) -> Value {
    let script = r"
import json, sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
def plain(v):
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, (bytes, bytearray)):
        return list(v)
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    names = getattr(v, '__slots__', None) or list(vars(v))
    return {n: plain(getattr(v, n)) for n in names}
out = {}
with open(sys.argv[1], 'rb') as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, decoded in reader.iter_decoded_messages(topics=sys.argv[2:]):
        seen = out.setdefault(channel.topic, {'schema': schema.name, 'messages': 0})
        seen['messages'] += 1
        if seen['messages'] == 1:
            seen['log_time'] = message.log_time
            seen['first'] = plain(decoded)
print(json.dumps(out))
";
    let out = Command::new(python()).arg("-c").arg(script).arg(path).args(topics).output().unwrap();
    assert!(out.status.success(), "the official reader failed on {}:\n{}", path.display(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_dataset_keeps_the_bags_channels_for_the_official_reader() {
    let bags = write_bags();
    let bag = bags.path("circle_twist.mcap");
    let log = read_bag(&bag, "jackal", &Ros2Options { terrain: Some("sidewalk".into()), ..Default::default() }).unwrap();
    let builder = BuilderConfig::default();
    let (transitions, report) = build_transitions(&log, &builder);
    let meta = DatasetMeta {
        format: "ros2".into(),
        source: bag.display().to_string(),
        robot: "jackal".into(),
        builder,
        report,
        created_by: "test".into(),
    };
    let ds = Dataset { meta, log, transitions };
    let out = bags.path("dataset.mcap");
    let (_, kept) = write_dataset_keeping_bag(&out, &ds, true, &bag).unwrap();
    assert_eq!(kept.topics["/odom"], "/bag/odom", "grip's own /odom keeps its name");
    assert_eq!((kept.topics["/cmd_vel"].as_str(), kept.topics["/status"].as_str()), ("/cmd_vel", "/status"));
    let in_bag = decoded_by_the_official_reader(&bag, &["/odom", "/cmd_vel", "/status"]);
    let in_dataset = decoded_by_the_official_reader(&out, &["/bag/odom", "/cmd_vel", "/status"]);
    assert_eq!(in_dataset["/bag/odom"], in_bag["/odom"], "the bag's odometry, decoded by the official reader");
    for topic in ["/cmd_vel", "/status"] {
        assert_eq!(in_dataset[topic], in_bag[topic], "{topic}");
    }
    assert_eq!(in_bag["/odom"]["messages"].as_u64().unwrap(), bags.topic("circle_twist.mcap", "/odom").len() as u64);
    assert_eq!(in_dataset["/status"]["first"]["data"], "driving", "{in_dataset}");
    // And grip reads its own channels of that file back unchanged.
    assert_eq!(grip_data::read_dataset(&out).unwrap(), ds);
}
