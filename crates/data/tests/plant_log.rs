//! Plant recordings (`grip_data::plant_log`): MCAP files laid out as the
//! MuJoCo plant writes them, generated here with the `mcap` writer and JSON
//! bodies built by hand (not through grip's own encoder): a short synthetic
//! drive at the plant's 10 Hz control rate, read back, turned into
//! transitions, and spoiled in the ways a recorder can spoil a file.

#![allow(clippy::unwrap_used)]

use grip_data::plant_log::{self, FORMAT, METADATA_NAME};
use grip_data::ros2::{ODOMETRY_SCHEMA, TWIST_SCHEMA};
use grip_data::{
    build_transitions, is_recording, read_bag, read_recording, write_dataset, BuilderConfig, Dataset, DatasetMeta, RecordingOptions,
    Ros2Options,
};
use grip_proto::SCHEMA_VERSION;
use grip_ros2::cdr::{self, Ros2Odometry, Ros2Twist, Stamp};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The plant's control period (s): each command is held this long.
const PERIOD: f64 = 0.1;
const TICKS: usize = 100;
/// The tick at which the terrain changes from grass to ice.
const SWITCH: usize = 60;

/// One message as the plant publishes it: topic, stamp (s), JSON body.
#[derive(Clone, Debug)]
struct Msg {
    topic: &'static str,
    stamp: f64,
    body: String,
}

fn msg(topic: &'static str, stamp: f64, body: &Value) -> Msg {
    Msg { topic, stamp, body: body.to_string() }
}

/// The command the plant applies at tick `k`: it changes every tick.
fn command(k: usize) -> (f64, f64) {
    let k = k as f64;
    (0.6 + 0.3 * (0.7 * k).sin(), 0.5 * (0.3 * k).cos())
}

/// A synthetic drive: at each tick the plant publishes the command it
/// applies for the next period, then the odometry that starts the period,
/// both with the tick's sim time (accumulated, as a sim clock is, so the
/// stamps carry float error); the terrain label when it changes.
/// `odom_first` swaps the two (a lockstep plant that learns the command
/// after publishing odometry).
fn drive(odom_first: bool) -> Vec<Msg> {
    let mut out = Vec::new();
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
    let (mut v, mut w) = (0.0, 0.0);
    let mut t = 0.0f64;
    for k in 0..TICKS {
        if k > 0 {
            x += v * yaw.cos() * PERIOD;
            y += v * yaw.sin() * PERIOD;
            yaw += w * PERIOD;
        }
        if k == 0 || k == SWITCH {
            let terrain = if k == 0 { "grass" } else { "ice" };
            out.push(msg("/terrain", t, &json!({"schema_version": SCHEMA_VERSION, "robot": "sim", "stamp": t, "terrain": terrain})));
        }
        let odom = msg(
            "/odom",
            t,
            &json!({
                "schema_version": SCHEMA_VERSION, "robot": "sim", "seq": k, "stamp": t,
                "pose": {"x": x, "y": y, "yaw": yaw},
                "twist": {"vx": v, "vy": 0.0, "wz": w},
            }),
        );
        (v, w) = command(k);
        let cmd = msg("/cmd_applied", t, &json!({"schema_version": SCHEMA_VERSION, "robot": "sim", "stamp": t, "linear": v, "angular": w}));
        if odom_first {
            out.extend([odom, cmd]);
        } else {
            out.extend([cmd, odom]);
        }
        t += PERIOD;
    }
    out
}

fn recording_metadata() -> BTreeMap<String, String> {
    [("source", "mujoco jackal.xml"), ("terrain", "grass"), ("friction", "0.9"), ("seed", "7"), ("rate", "10")]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

fn schema_text(name: &str) -> String {
    grip_proto::schema::all().into_iter().find(|(n, _)| *n == name).map(|(_, s)| s).unwrap()
}

/// Writes `messages` as the plant does: profile `grip`, zstd chunks (small
/// ones, so a cut file keeps whole chunks, as a long run does), one
/// JSON channel per topic with its JSON Schema (channels created in the
/// order `/odom`, `/cmd_applied`, `/terrain`, for topics that have
/// messages), log time = stamp, and the `grip.recording` metadata.
fn write(path: &Path, messages: &[Msg], metadata: Option<BTreeMap<String, String>>) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().profile("grip").chunk_size(Some(4096)).create(file).unwrap();
    let mut channels = BTreeMap::new();
    for (topic, name) in [("/odom", "Odometry"), ("/cmd_applied", "Twist"), ("/terrain", "TerrainLabel")] {
        if messages.iter().any(|m| m.topic == topic) {
            let schema = w.add_schema(&format!("grip.{name}"), "jsonschema", schema_text(name).as_bytes()).unwrap();
            channels.insert(topic, w.add_channel(schema, topic, "json", &BTreeMap::new()).unwrap());
        }
    }
    for (sequence, m) in messages.iter().enumerate() {
        let ns = (m.stamp * 1e9).round() as u64;
        let header =
            mcap::records::MessageHeader { channel_id: channels[m.topic], sequence: sequence as u32, log_time: ns, publish_time: ns };
        w.write_to_known_channel(&header, m.body.as_bytes()).unwrap();
    }
    if let Some(metadata) = metadata {
        w.write_metadata(&mcap::records::Metadata { name: METADATA_NAME.into(), metadata }).unwrap();
    }
    w.finish().unwrap();
}

fn recording(dir: &Path, name: &str, messages: &[Msg]) -> PathBuf {
    let path = dir.join(name);
    write(&path, messages, Some(recording_metadata()));
    path
}

fn builder(dt: f64, restart_on_command_change: bool) -> BuilderConfig {
    BuilderConfig { dt, tolerance: 0.05, max_speed: 5.0, max_yaw_rate: 5.0, restart_on_command_change, ..BuilderConfig::default() }
}

fn error(path: &Path) -> String {
    read_recording(path, &RecordingOptions::default()).unwrap_err().to_string()
}

#[test]
fn a_recording_reads_back_with_its_labels_and_builds_one_transition_per_period() {
    let dir = tempfile::tempdir().unwrap();
    let path = recording(dir.path(), "run.mcap", &drive(false));
    assert!(is_recording(&path).unwrap());
    let rec = read_recording(&path, &RecordingOptions::default()).unwrap();
    let log = &rec.log;
    assert_eq!(log.robot, "sim");
    assert_eq!((log.odometry.len(), log.commands.len(), log.labels.len()), (TICKS, TICKS, 2));
    assert_eq!(log.labels.iter().map(|l| l.terrain.as_str()).collect::<Vec<_>>(), ["grass", "ice"]);
    assert!((log.labels[1].stamp - SWITCH as f64 * PERIOD).abs() < 1e-9, "{:?}", log.labels[1]);
    assert_eq!(log.odometry[10].seq, 10);
    assert!((log.commands[10].linear - command(10).0).abs() < 1e-12);
    assert_eq!(rec.metadata, recording_metadata());
    assert!(rec.transitions.is_empty());

    // Each odometry sample starts a period and the next ends it: one
    // transition per period, carrying the command applied during it.
    let (ts, report) = build_transitions(log, &builder(PERIOD, false));
    assert_eq!(ts.len(), TICKS - 1, "{report:?}");
    assert!(report.dropped.is_empty() && report.breaks.is_empty(), "{report:?}");
    for (k, t) in ts.iter().enumerate() {
        let (v, w) = command(k);
        assert!((t.dt - PERIOD).abs() < 1e-9, "transition {k}: {t:?}");
        assert!((t.control[0] - v).abs() < 1e-12 && (t.control[1] - w).abs() < 1e-12, "transition {k}: {t:?}");
        assert_eq!(t.robot, "sim");
        // Body frame: the period's command moved the robot straight ahead.
        assert!((t.next[0] - v * PERIOD).abs() < 1e-9 && t.next[1].abs() < 1e-9, "transition {k}: {t:?}");
        assert_eq!(t.terrain.as_deref(), Some(if k < SWITCH { "grass" } else { "ice" }));
    }
    // At dt = the control period no transition spans a command change, so
    // restarting on a change (what ingest does online) builds the same.
    assert_eq!(build_transitions(log, &builder(PERIOD, true)).0, ts);
    // At two periods per step restarting would cut every step; holding the
    // start's command still builds them.
    let (held, _) = build_transitions(log, &builder(2.0 * PERIOD, false));
    let (restarted, report) = build_transitions(log, &builder(2.0 * PERIOD, true));
    assert_eq!(held.len(), (TICKS - 1) / 2);
    assert!(restarted.is_empty() && report.breaks.get("command_changed") > Some(&90), "{report:?}");

    // A plant that publishes the odometry before the command it then applies
    // is read and built the same: at equal stamps the command comes first.
    let swapped = recording(dir.path(), "swapped.mcap", &drive(true));
    let rec2 = read_recording(&swapped, &RecordingOptions::default()).unwrap();
    assert_eq!(rec2.log, *log);
    assert_eq!(build_transitions(&rec2.log, &builder(PERIOD, false)).0, ts);
}

#[test]
fn the_robot_can_be_renamed_and_the_terrain_comes_from_the_metadata_when_there_are_no_labels() {
    let dir = tempfile::tempdir().unwrap();
    let run = recording(dir.path(), "run.mcap", &drive(false));
    let opts = RecordingOptions { robot: Some("jackal".into()), terrain: Some("mud".into()) };
    let rec = read_recording(&run, &opts).unwrap();
    assert_eq!(rec.log.robot, "jackal");
    assert!(rec.log.odometry.iter().all(|o| o.robot == "jackal") && rec.log.commands.iter().all(|c| c.robot == "jackal"));
    // /terrain labels the run: --terrain is not used.
    assert_eq!(
        rec.log.labels.iter().map(|l| (l.robot.as_str(), l.terrain.as_str())).collect::<Vec<_>>(),
        [("jackal", "grass"), ("jackal", "ice")]
    );
    let (ts, _) = build_transitions(&rec.log, &builder(PERIOD, false));
    assert_eq!(ts.len(), TICKS - 1);

    let unlabelled: Vec<Msg> = drive(false).into_iter().filter(|m| m.topic != "/terrain").collect();
    let path = recording(dir.path(), "unlabelled.mcap", &unlabelled);
    let rec = read_recording(&path, &RecordingOptions::default()).unwrap();
    assert_eq!(rec.log.labels.len(), 1);
    assert_eq!((rec.log.labels[0].stamp, rec.log.labels[0].terrain.as_str()), (0.0, "grass"));
    let rec = read_recording(&path, &RecordingOptions { terrain: Some("mud".into()), ..Default::default() }).unwrap();
    assert_eq!(rec.log.labels[0].terrain, "mud");
    let bare = dir.path().join("bare.mcap");
    write(&bare, &unlabelled, None);
    let rec = read_recording(&bare, &RecordingOptions::default()).unwrap();
    assert!(rec.log.labels.is_empty() && rec.metadata.is_empty());

    let e = read_recording(&run, &RecordingOptions { robot: Some("Jackal 1".into()), ..Default::default() }).unwrap_err().to_string();
    assert!(e.contains("run.mcap") && e.contains("robot"), "{e}");
    let mut meta = recording_metadata();
    meta.insert("terrain".into(), "Wet Grass".into());
    write(&bare, &unlabelled, Some(meta));
    let e = error(&bare);
    assert!(e.contains("bare.mcap") && e.contains("grip.recording metadata") && e.contains("terrain"), "{e}");
}

#[test]
fn a_corrupt_message_is_named_by_file_topic_index_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let nth = |messages: &mut [Msg], topic: &str, index: usize| -> usize {
        messages.iter().enumerate().filter(|(_, m)| m.topic == topic).nth(index).map(|(i, _)| i).unwrap()
    };

    // Python's json.dumps writes a NaN as `NaN`, which is not JSON.
    let mut messages = drive(false);
    let i = nth(&mut messages, "/odom", 7);
    messages[i].body = messages[i].body.replacen("\"vy\":0.0", "\"vy\":NaN", 1);
    assert!(messages[i].body.contains("NaN"));
    let path = recording(dir.path(), "nan.mcap", &messages);
    let e = error(&path);
    assert!(e.contains("nan.mcap: message 7 on \"/odom\" (grip.Odometry): not valid JSON"), "{e}");

    // Valid JSON that breaks the schema: a field the schema does not have.
    let mut messages = drive(false);
    let i = nth(&mut messages, "/cmd_applied", 3);
    messages[i].body =
        json!({"schema_version": SCHEMA_VERSION, "robot": "sim", "stamp": 0.3, "linear": 0.5, "angular": 0.0, "lateral": 0.1}).to_string();
    let path = recording(dir.path(), "extra.mcap", &messages);
    let e = error(&path);
    assert!(e.contains("extra.mcap: message 3 on \"/cmd_applied\" (grip.Twist)") && e.contains("lateral"), "{e}");

    // A field that parses but is invalid: a robot name that is not a name.
    let mut messages = drive(false);
    let i = nth(&mut messages, "/terrain", 1);
    messages[i].body = messages[i].body.replace("\"robot\":\"sim\"", "\"robot\":\"sim/*\"");
    let path = recording(dir.path(), "name.mcap", &messages);
    let e = error(&path);
    assert!(e.contains("name.mcap: message 1 on \"/terrain\" (grip.TerrainLabel): TerrainLabel.robot"), "{e}");

    // Another robot's command in the run.
    let mut messages = drive(false);
    let i = nth(&mut messages, "/cmd_applied", 12);
    messages[i].body = messages[i].body.replace("\"robot\":\"sim\"", "\"robot\":\"other\"");
    let path = recording(dir.path(), "two.mcap", &messages);
    let e = error(&path);
    assert!(e.contains("two.mcap: message 12 on \"/cmd_applied\" (grip.Twist): robot \"other\"") && e.contains("one robot"), "{e}");

    // No odometry: nothing to import.
    let commands: Vec<Msg> = drive(false).into_iter().filter(|m| m.topic == "/cmd_applied").collect();
    let path = recording(dir.path(), "no_odom.mcap", &commands);
    let e = error(&path);
    assert!(e.contains("no_odom.mcap: no messages on \"/odom\""), "{e}");
}

#[test]
fn a_run_cut_short_is_still_a_recording_and_fails_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = recording(dir.path(), "run.mcap", &drive(false));
    let bytes = std::fs::read(&path).unwrap();
    // No summary, no footer: the records are scanned up to the /odom channel.
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    assert!(is_recording(&cut).unwrap());
    let e = error(&cut);
    assert!(e.contains("cut.mcap: not a readable MCAP file"), "{e}");
    let text = dir.path().join("text.mcap");
    std::fs::write(&text, "Time,xPos\n").unwrap();
    assert!(is_recording(&text).is_err());
    assert!(is_recording(&dir.path().join("missing.mcap")).is_err());
}

/// A ROS 2 bag as rosbag2 writes one: CDR `nav_msgs/msg/Odometry` on
/// `/odom`, `geometry_msgs/msg/Twist` on `/cmd_vel`.
fn ros2_bag(path: &Path) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().profile("ros2").chunk_size(Some(1024)).create(file).unwrap();
    let odom_schema = w.add_schema(ODOMETRY_SCHEMA, "ros2msg", b"std_msgs/Header header\n").unwrap();
    let cmd_schema = w.add_schema(TWIST_SCHEMA, "ros2msg", b"Vector3 linear\nVector3 angular\n").unwrap();
    let odom = w.add_channel(odom_schema, "/odom", "cdr", &BTreeMap::new()).unwrap();
    let cmd = w.add_channel(cmd_schema, "/cmd_vel", "cdr", &BTreeMap::new()).unwrap();
    for i in 0..50u32 {
        let t = 10.0 + f64::from(i) * 0.02;
        let o = Ros2Odometry {
            stamp: Stamp::from_seconds(t),
            frame_id: "odom".into(),
            child_frame_id: "base_link".into(),
            position: [0.5 * (t - 10.0), 0.0, 0.0],
            orientation: [0.0, 0.0, 0.0, 1.0],
            pose_covariance: [0.0; 36],
            linear: [0.5, 0.0, 0.0],
            angular: [0.0, 0.0, 0.0],
            twist_covariance: [0.0; 36],
        };
        let ns = (t * 1e9) as u64;
        let header = |channel_id| mcap::records::MessageHeader { channel_id, sequence: i, log_time: ns, publish_time: ns };
        w.write_to_known_channel(&header(odom), &cdr::encode_odometry(&o)).unwrap();
        if i % 5 == 0 {
            w.write_to_known_channel(&header(cmd), &cdr::encode_twist(&Ros2Twist { linear: [0.5, 0.0, 0.0], angular: [0.0; 3] })).unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn ros2_bags_and_mcap_files_without_a_json_odometry_channel_are_not_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag.mcap");
    ros2_bag(&bag);
    assert!(!is_recording(&bag).unwrap());
    assert_eq!(read_bag(&bag, "r", &Ros2Options::default()).unwrap().odometry.len(), 50, "a readable bag");
    // Read as a recording anyway, the bag is refused by channel, not message.
    let e = error(&bag);
    assert!(e.contains("bag.mcap: channel \"/odom\" carries \"cdr\"-encoded nav_msgs/msg/Odometry, not JSON grip.Odometry"), "{e}");
    // The same without a summary section (scanned from the start).
    let bytes = std::fs::read(&bag).unwrap();
    let cut = dir.path().join("bag_cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert!(!is_recording(&cut).unwrap());

    // JSON grip channels, but no /odom.
    let commands: Vec<Msg> = drive(false).into_iter().filter(|m| m.topic != "/odom").collect();
    let no_odom = recording(dir.path(), "no_odom.mcap", &commands);
    assert!(!is_recording(&no_odom).unwrap());

    // JSON on /odom of another schema (Foxglove's JSON odometry, say).
    let foreign = dir.path().join("foreign.mcap");
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&foreign).unwrap());
        let mut w = mcap::Writer::new(file).unwrap();
        let schema = w.add_schema("foxglove.PoseInFrame", "jsonschema", b"{}").unwrap();
        let channel = w.add_channel(schema, "/odom", "json", &BTreeMap::new()).unwrap();
        let header = mcap::records::MessageHeader { channel_id: channel, sequence: 0, log_time: 0, publish_time: 0 };
        w.write_to_known_channel(&header, b"{}").unwrap();
        w.finish().unwrap();
    }
    assert!(!is_recording(&foreign).unwrap());
}

#[test]
fn an_ingest_record_dataset_reads_as_a_recording_with_its_transitions() {
    let dir = tempfile::tempdir().unwrap();
    let run = recording(dir.path(), "run.mcap", &drive(false));
    let log = read_recording(&run, &RecordingOptions::default()).unwrap().log;
    let config = builder(PERIOD, true);
    let (transitions, report) = build_transitions(&log, &config);
    let meta = DatasetMeta {
        format: FORMAT.into(),
        source: "zenoh".into(),
        robot: "sim".into(),
        builder: config,
        report,
        created_by: "test".into(),
    };
    let ds = Dataset { meta, log, transitions };
    let path = dir.path().join("recorded.mcap");
    write_dataset(&path, &ds, true).unwrap();
    assert!(is_recording(&path).unwrap());
    let rec = plant_log::read_recording(&path, &RecordingOptions::default()).unwrap();
    assert_eq!(rec.log, ds.log);
    assert_eq!(rec.transitions, ds.transitions);
    assert!(rec.metadata.is_empty(), "a dataset has grip.dataset metadata, not grip.recording");
    // A plant's recording is not a dataset until imported.
    let e = grip_data::read_dataset(&run).unwrap_err().to_string();
    assert!(e.contains("not a grip dataset") && e.contains("plant recordings go through `grip data import`"), "{e}");
}
