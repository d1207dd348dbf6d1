//! The dataset file: MCAP with zstd chunks, one JSON channel per stream,
//! each with the message's generated JSON Schema (so Foxglove shows fields
//! by name), Foxglove's pose, transform and path views of the odometry
//! (so its 3D panel shows the robot), and a `grip.dataset` metadata record
//! saying where the data came from and how the transitions were built.

use crate::error::DataError;
use crate::foxglove;
use crate::log::{BuildReport, RobotLog};
use crate::ros2::KeptChannels;
use crate::transitions::BuilderConfig;
use grip_proto::msg::{Odometry, TerrainLabel, Transition, Twist};
use grip_proto::Message;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::Path;

/// MCAP profile of a dataset file (and of a plant's recording).
pub const PROFILE: &str = "grip";
/// Name of the metadata record holding the [`DatasetMeta`], as JSON under key `json`.
pub const METADATA_NAME: &str = "grip.dataset";

/// Channel topics of a dataset.
pub mod topic {
    /// Odometry as recorded (`grip.Odometry`).
    pub const ODOMETRY: &str = "/odom";
    /// Applied commands as recorded (`grip.Twist`).
    pub const COMMAND: &str = "/cmd_applied";
    /// Terrain labels (`grip.TerrainLabel`).
    pub const TERRAIN: &str = "/terrain";
    /// Transitions built at the model's dt (`grip.Transition`).
    pub const TRANSITION: &str = "/transition";
}

/// Where a dataset came from and how its transitions were built.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetMeta {
    /// `csv`, `ros2` or `recording`: recorded live, by `ingest --record`
    /// or by a plant (an MCAP run imported with `grip data import`, see
    /// [`plant_log`](crate::plant_log)).
    pub format: String,
    /// The imported path, as given.
    pub source: String,
    /// The robot the dataset is of.
    pub robot: String,
    /// How the transitions were built.
    pub builder: BuilderConfig,
    /// What building the transitions dropped and cut.
    pub report: BuildReport,
    /// `grip <version>`.
    pub created_by: String,
}

/// Everything a dataset file holds.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// Where it came from and how its transitions were built.
    pub meta: DatasetMeta,
    /// The recorded streams, labels included.
    pub log: RobotLog,
    /// Transitions built from `log`.
    pub transitions: Vec<Transition>,
}

fn schema_text(name: &str) -> String {
    grip_proto::schema::all().into_iter().find(|(n, _)| *n == name).map(|(_, s)| s).unwrap_or_default()
}

fn nanos(stamp: f64) -> u64 {
    // MCAP times are unsigned; logs that start before 0 s clamp to 0.
    (stamp.max(0.0) * 1e9) as u64
}

pub(crate) struct Channels<W: Write + std::io::Seek> {
    pub(crate) writer: mcap::Writer<W>,
    pub(crate) sequence: u32,
}

impl<W: Write + std::io::Seek> Channels<W> {
    pub(crate) fn channel<M: Message>(&mut self, topic: &str) -> Result<u16, mcap::McapError> {
        let schema = self.writer.add_schema(&format!("grip.{}", M::NAME), "jsonschema", schema_text(M::NAME).as_bytes())?;
        self.writer.add_channel(schema, topic, "json", &BTreeMap::new())
    }

    /// A JSON channel of one of Foxglove's schemas ([`crate::foxglove`]).
    pub(crate) fn foxglove_channel(&mut self, schema_name: &str, topic: &str) -> Result<u16, mcap::McapError> {
        let schema = self.writer.add_schema(schema_name, "jsonschema", crate::foxglove::schema(schema_name).as_bytes())?;
        self.writer.add_channel(schema, topic, "json", &BTreeMap::new())
    }

    pub(crate) fn put<M: Message>(&mut self, channel: u16, stamp: f64, m: &M) -> Result<(), mcap::McapError> {
        self.put_bytes(channel, stamp, &grip_proto::encode(m))
    }

    pub(crate) fn put_json<T: Serialize>(&mut self, channel: u16, stamp: f64, value: &T) -> Result<(), mcap::McapError> {
        // Plain data of numbers and strings: serialising cannot fail.
        self.put_bytes(channel, stamp, &serde_json::to_vec(value).unwrap_or_default())
    }

    fn put_bytes(&mut self, channel: u16, stamp: f64, bytes: &[u8]) -> Result<(), mcap::McapError> {
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: nanos(stamp),
            publish_time: nanos(stamp),
        };
        self.writer.write_to_known_channel(&header, bytes)
    }
}

/// Writes `ds` to `path` atomically: into a temporary file beside it,
/// renamed over `path` only when complete, so a failed write leaves nothing.
pub fn write_dataset(path: &Path, ds: &Dataset, compress: bool) -> Result<u64, DataError> {
    write(path, ds, compress, None).map(|(bytes, _)| bytes)
}

/// [`write_dataset`], with every channel of the ROS 2 bag `ds` was imported
/// from (file or rosbag2 folder) copied in as recorded
/// ([`ros2::copy_channels`](crate::ros2)), so the dataset opens in Foxglove
/// with the robot's own topics beside grip's. Which bag topic became which
/// is the [`ROS2_CHANNELS_METADATA`] record.
pub fn write_dataset_keeping_bag(path: &Path, ds: &Dataset, compress: bool, bag: &Path) -> Result<(u64, KeptChannels), DataError> {
    write(path, ds, compress, Some(bag)).map(|(bytes, kept)| (bytes, kept.unwrap_or_default()))
}

/// The metadata record naming, for each kept bag topic, its topic in the dataset.
pub const ROS2_CHANNELS_METADATA: &str = "grip.ros2_channels";

/// The topics of grip's own channels: a kept bag topic with one of these names is renamed.
fn own_topics() -> [&'static str; 8] {
    [
        topic::ODOMETRY,
        topic::COMMAND,
        topic::TERRAIN,
        topic::TRANSITION,
        foxglove::topic::POSE,
        foxglove::topic::TRANSFORM,
        foxglove::topic::PATH,
        foxglove::topic::TERRAIN,
    ]
}

fn write(path: &Path, ds: &Dataset, compress: bool, bag: Option<&Path>) -> Result<(u64, Option<KeptChannels>), DataError> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    // An output folder that does not exist yet is made, as `--out` promises.
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let tmp = tempfile::Builder::new().prefix(".grip-dataset-").suffix(".part").tempfile_in(dir).map_err(|e| DataError::io(dir, e))?;
    let mcap_err = |e: mcap::McapError| DataError::Mcap { path: path.to_owned(), why: e.to_string() };
    let compression = compress.then_some(mcap::Compression::Zstd);
    let writer = mcap::WriteOptions::new()
        .profile(PROFILE)
        .library(concat!("grip-data ", env!("CARGO_PKG_VERSION")))
        .compression(compression)
        .create(BufWriter::new(tmp.as_file()))
        .map_err(mcap_err)?;
    let mut out = Channels { writer, sequence: 0 };
    let odom = out.channel::<Odometry>(topic::ODOMETRY).map_err(mcap_err)?;
    let cmd = out.channel::<Twist>(topic::COMMAND).map_err(mcap_err)?;
    let terrain = out.channel::<TerrainLabel>(topic::TERRAIN).map_err(mcap_err)?;
    let transition = out.channel::<Transition>(topic::TRANSITION).map_err(mcap_err)?;
    let pose = out.foxglove_channel(foxglove::POSE_IN_FRAME, foxglove::topic::POSE).map_err(mcap_err)?;
    let transform = out.foxglove_channel(foxglove::FRAME_TRANSFORM, foxglove::topic::TRANSFORM).map_err(mcap_err)?;
    let driven = out.foxglove_channel(foxglove::POSES_IN_FRAME, foxglove::topic::PATH).map_err(mcap_err)?;
    let patches = out.foxglove_channel(foxglove::SCENE_UPDATE, foxglove::topic::TERRAIN).map_err(mcap_err)?;
    for l in &ds.log.labels {
        out.put(terrain, l.stamp, l).map_err(mcap_err)?;
    }
    if let Some(path) = foxglove::path(&ds.log.odometry) {
        let stamp = ds.log.odometry.first().map_or(0.0, |o| o.stamp);
        out.put_json(driven, stamp, &path).map_err(mcap_err)?;
    }
    if let Some(scene) = foxglove::terrain_patches(&ds.log) {
        let stamp = ds.log.odometry.first().map_or(0.0, |o| o.stamp);
        out.put_json(patches, stamp, &scene).map_err(mcap_err)?;
    }
    for o in &ds.log.odometry {
        out.put(odom, o.stamp, o).map_err(mcap_err)?;
    }
    for o in foxglove::view_samples(&ds.log.odometry) {
        out.put_json(pose, o.stamp, &foxglove::pose_in_frame(o)).map_err(mcap_err)?;
        out.put_json(transform, o.stamp, &foxglove::frame_transform(o)).map_err(mcap_err)?;
    }
    for c in &ds.log.commands {
        out.put(cmd, c.stamp, c).map_err(mcap_err)?;
    }
    for t in &ds.transitions {
        out.put(transition, t.stamp, t).map_err(mcap_err)?;
    }
    let kept = match bag {
        Some(bag) => Some(crate::ros2::copy_channels(bag, &mut out.writer, &own_topics())?),
        None => None,
    };
    let meta = serde_json::to_string(&ds.meta).map_err(|e| DataError::invalid(path, format!("metadata: {e}")))?;
    let record = mcap::records::Metadata { name: METADATA_NAME.into(), metadata: BTreeMap::from([("json".to_owned(), meta)]) };
    out.writer.write_metadata(&record).map_err(mcap_err)?;
    if let Some(kept) = &kept {
        let record = mcap::records::Metadata { name: ROS2_CHANNELS_METADATA.into(), metadata: kept.topics.clone() };
        out.writer.write_metadata(&record).map_err(mcap_err)?;
    }
    out.writer.finish().map_err(mcap_err)?;
    drop(out);
    tmp.as_file().sync_all().map_err(|e| DataError::io(path, e))?;
    // A temporary file is private (0600); a dataset is an ordinary file.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = tmp.as_file().set_permissions(std::fs::Permissions::from_mode(0o644));
    }
    let file = tmp.persist(path).map_err(|e| DataError::io(path, e.error))?;
    Ok((file.metadata().map(|m| m.len()).unwrap_or(0), kept))
}

fn decode_into<M: Message>(bytes: &[u8], into: &mut Vec<M>, path: &Path, topic: &str) -> Result<(), DataError> {
    let m = grip_proto::decode::<M>(bytes).map_err(|e| DataError::Message {
        path: path.to_owned(),
        topic: topic.to_owned(),
        schema: format!("grip.{}", M::NAME),
        index: into.len(),
        why: e.to_string(),
    })?;
    into.push(m);
    Ok(())
}

/// A dataset topic's channel must carry JSON of its grip schema: anything
/// else (a ROS 2 bag's CDR `/odom`) is named as such, not as a message
/// that failed to parse.
fn check_channel<M: Message>(channel: &mcap::Channel<'_>, path: &Path) -> Result<(), DataError> {
    let schema = channel.schema.as_ref().map_or("no schema", |s| s.name.as_str());
    let expected = format!("grip.{}", M::NAME);
    if channel.message_encoding == "json" && schema == expected {
        return Ok(());
    }
    Err(DataError::invalid(
        path,
        format!(
            "channel {:?} carries {:?}-encoded {schema}, not JSON {expected} (a ROS 2 bag? `grip data import --format ros2` reads it)",
            channel.topic, channel.message_encoding
        ),
    ))
}

/// The dataset channels of the MCAP file `bytes` (read from `path`):
/// odometry, commands and labels (sorted by stamp) as a log without a
/// robot name, and the transitions. Every message is decoded and validated
/// with [`grip_proto::decode`]; a bad one is named by file, topic, index on
/// its topic and field. Other channels (a recorder's extras) are skipped.
/// [`read_dataset`] and [`read_recording`](crate::plant_log::read_recording)
/// both read through here.
pub(crate) fn read_channels(path: &Path, bytes: &[u8]) -> Result<(RobotLog, Vec<Transition>), DataError> {
    let mcap_err = |e: mcap::McapError| DataError::Mcap { path: path.to_owned(), why: e.to_string() };
    let mut log = RobotLog::default();
    let mut transitions = Vec::new();
    // Channels already checked (ids are per file).
    let mut checked = std::collections::BTreeSet::new();
    for (messages, message) in mcap::MessageStream::new(bytes).map_err(mcap_err)?.enumerate() {
        let message = message.map_err(|e| DataError::Mcap { path: path.to_owned(), why: format!("after {messages} messages: {e}") })?;
        let (channel, data) = (&*message.channel, &message.data[..]);
        let topic = channel.topic.as_str();
        let fresh = checked.insert(channel.id);
        match topic {
            topic::ODOMETRY => {
                if fresh {
                    check_channel::<Odometry>(channel, path)?;
                }
                decode_into(data, &mut log.odometry, path, topic)?;
            }
            topic::COMMAND => {
                if fresh {
                    check_channel::<Twist>(channel, path)?;
                }
                decode_into(data, &mut log.commands, path, topic)?;
            }
            topic::TERRAIN => {
                if fresh {
                    check_channel::<TerrainLabel>(channel, path)?;
                }
                decode_into(data, &mut log.labels, path, topic)?;
            }
            topic::TRANSITION => {
                if fresh {
                    check_channel::<Transition>(channel, path)?;
                }
                decode_into(data, &mut transitions, path, topic)?;
            }
            _ => {} // other channels (a recorder's extras) are not the dataset's
        }
    }
    log.labels.sort_by(|a, b| a.stamp.total_cmp(&b.stamp));
    Ok((log, transitions))
}

/// Reads a dataset written by [`write_dataset`] (or by a recorder with the
/// same channels). Every message is decoded and validated.
pub fn read_dataset(path: &Path) -> Result<Dataset, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let (mut log, transitions) = read_channels(path, &bytes)?;
    let meta = read_meta(&bytes).map_err(|why| DataError::Mcap { path: path.to_owned(), why })?;
    let Some(meta) = meta else {
        return Err(DataError::invalid(
            path,
            format!("no {METADATA_NAME:?} metadata: not a grip dataset (ROS 2 bags and plant recordings go through `grip data import`)"),
        ));
    };
    log.robot = meta.robot.clone();
    Ok(Dataset { meta, log, transitions })
}

fn read_meta(bytes: &[u8]) -> Result<Option<DatasetMeta>, String> {
    let summary = mcap::Summary::read(bytes).map_err(|e| e.to_string())?.ok_or("no summary section")?;
    let Some(index) = summary.metadata_indexes.iter().find(|i| i.name == METADATA_NAME) else { return Ok(None) };
    let record = mcap::read::metadata(bytes, index).map_err(|e| e.to_string())?;
    let json = record.metadata.get("json").ok_or("metadata has no \"json\" entry")?;
    serde_json::from_str(json).map(Some).map_err(|e| format!("metadata: {e}"))
}

#[cfg(test)]
pub(crate) mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::log::build_transitions;
    use grip_proto::msg::{BodyTwist, Pose2};
    use grip_proto::SCHEMA_VERSION;

    pub(crate) fn dataset() -> Dataset {
        let mut log = RobotLog { robot: "r".into(), ..Default::default() };
        for i in 0..200 {
            let t = f64::from(i) * 0.02;
            log.odometry.push(Odometry {
                schema_version: SCHEMA_VERSION,
                robot: "r".into(),
                seq: i as u64,
                stamp: t,
                pose: Pose2 { x: t, y: 0.0, yaw: 0.0 },
                twist: BodyTwist { vx: 1.0, vy: 0.0, wz: 0.0 },
                terrain: None,
            });
            if i % 3 == 0 {
                log.commands.push(Twist { schema_version: SCHEMA_VERSION, robot: "r".into(), stamp: t, linear: 1.0, angular: 0.0 });
            }
        }
        log.labels.push(TerrainLabel { schema_version: SCHEMA_VERSION, robot: "r".into(), stamp: 0.0, terrain: "grass".into() });
        let builder = BuilderConfig { restart_on_command_change: false, ..BuilderConfig::default() };
        let (transitions, report) = build_transitions(&log, &builder);
        let meta =
            DatasetMeta { format: "csv".into(), source: "test".into(), robot: "r".into(), builder, report, created_by: "test".into() };
        Dataset { meta, log, transitions }
    }

    #[test]
    fn round_trips_every_channel_and_the_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let ds = dataset();
        for compress in [true, false] {
            let path = dir.path().join(format!("d-{compress}.mcap"));
            write_dataset(&path, &ds, compress).unwrap();
            assert_eq!(read_dataset(&path).unwrap(), ds);
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2, "no temporary file is left behind");
        let nested = dir.path().join("new/folder/d.mcap");
        write_dataset(&nested, &ds, true).unwrap();
        assert_eq!(read_dataset(&nested).unwrap(), ds);
    }

    /// What Foxglove's 3D panel needs is there, in its own schemas: a
    /// pose and a transform per odometry sample, and the driven path.
    #[test]
    fn the_odometry_is_also_in_foxgloves_pose_transform_and_path_schemas() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.mcap");
        let mut ds = dataset();
        for (i, o) in ds.log.odometry.iter_mut().enumerate() {
            o.pose.yaw = 0.01 * i as f64;
        }
        write_dataset(&path, &ds, true).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let mut by_topic: BTreeMap<String, (String, String, Vec<serde_json::Value>)> = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let schema = m.channel.schema.as_ref().map(|s| (s.name.clone(), s.encoding.clone())).unwrap();
            let entry = by_topic.entry(m.channel.topic.clone()).or_insert((schema.0, schema.1, Vec::new()));
            if m.channel.topic.starts_with("/foxglove") || m.channel.topic == "/tf" {
                assert_eq!(m.channel.message_encoding, "json");
                entry.2.push(serde_json::from_slice(&m.data).unwrap());
            }
        }
        let (schema, encoding, poses) = &by_topic[foxglove::topic::POSE];
        assert_eq!((schema.as_str(), encoding.as_str()), (foxglove::POSE_IN_FRAME, "jsonschema"));
        // The test log is 50 Hz; the views are at most 20 Hz.
        let shown: Vec<&Odometry> = foxglove::view_samples(&ds.log.odometry).collect();
        assert!(shown.len() < ds.log.odometry.len() / 2 && shown.len() > ds.log.odometry.len() / 4, "{}", shown.len());
        assert_eq!(poses.len(), shown.len());
        let (last, odom) = (&poses[poses.len() - 1], shown[shown.len() - 1]);
        assert_eq!(last["frame_id"], foxglove::WORLD_FRAME);
        assert_eq!(last["pose"]["position"]["x"].as_f64(), Some(odom.pose.x));
        assert!((last["pose"]["orientation"]["z"].as_f64().unwrap() - (0.5 * odom.pose.yaw).sin()).abs() < 1e-12);
        let (schema, _, transforms) = &by_topic[foxglove::topic::TRANSFORM];
        assert_eq!(schema, foxglove::FRAME_TRANSFORM);
        assert_eq!(transforms.len(), shown.len());
        assert_eq!(transforms[0]["child_frame_id"], "r");
        let (schema, _, paths) = &by_topic[foxglove::topic::PATH];
        assert_eq!(schema, foxglove::POSES_IN_FRAME);
        assert_eq!(paths.len(), 1);
        assert!(paths[0]["poses"].as_array().unwrap().len() > 10);
        let (schema, _, scenes) = &by_topic[foxglove::topic::TERRAIN];
        assert_eq!(schema, foxglove::SCENE_UPDATE);
        assert_eq!(scenes.len(), 1);
        assert_eq!(scenes[0]["entities"][0]["texts"][0]["text"], "grass");
        // The dataset itself reads back unchanged.
        assert_eq!(read_dataset(&path).unwrap(), ds);
    }

    #[test]
    fn truncated_and_foreign_files_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.mcap");
        write_dataset(&path, &dataset(), true).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let e = read_dataset(&cut).unwrap_err().to_string();
        assert!(e.contains("cut.mcap: not a readable MCAP file"), "{e}");
        let text = dir.path().join("text.mcap");
        std::fs::write(&text, "Time,xPos\n").unwrap();
        let e = read_dataset(&text).unwrap_err().to_string();
        assert!(e.contains("text.mcap: not a readable MCAP file"), "{e}");
    }

    #[test]
    fn a_bad_message_is_named_by_topic_index_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let mut ds = dataset();
        ds.log.odometry[7].robot = "R/*".into();
        let path = dir.path().join("d.mcap");
        write_dataset(&path, &ds, true).unwrap();
        let e = read_dataset(&path).unwrap_err().to_string();
        assert!(e.contains("message 7 on \"/odom\" (grip.Odometry)") && e.contains("robot"), "{e}");
    }

    #[test]
    fn a_write_where_no_folder_can_be_made_fails_and_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        // The "folder" is a file: nothing can be created under it.
        std::fs::write(dir.path().join("file"), "x").unwrap();
        let path = dir.path().join("file/d.mcap");
        let e = write_dataset(&path, &dataset(), true).unwrap_err().to_string();
        assert!(e.contains("file"), "{e}");
        assert!(!path.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "nothing but the file");
    }
}
