//! Plant recordings: the MCAP files a plant writes of its runs (the MuJoCo
//! simulator in `simulator/`), read as a [`RobotLog`].
//!
//! A recording is a dataset without transitions: profile `grip`, the JSON
//! channels `/odom` (`grip.Odometry`), `/cmd_applied` (`grip.Twist`) and
//! `/terrain` (`grip.TerrainLabel`), schema encoding `jsonschema`, stamps in
//! sim time (log time = stamp), and in place of `grip.dataset` a
//! `grip.recording` metadata record (a string map: `source`, `terrain`,
//! `friction`, `seed`, `rate`), kept in [`Recording::metadata`].
//!
//! The channels are read by the very function [`read_dataset`] uses: every
//! message is decoded and validated with [`grip_proto::decode`], and a bad
//! one is named by file, topic, index on its topic and field. A recording
//! that also has `/transition` (an `ingest --record` dataset) is read the
//! same way; its transitions are validated and returned, and importing
//! rebuilds them anyway.
//!
//! [`read_dataset`]: crate::read_dataset

use crate::error::DataError;
use crate::log::RobotLog;
use crate::mcap_io::{read_channels, topic};
use grip_proto::msg::{TerrainLabel, Transition};
use grip_proto::SCHEMA_VERSION;
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions, SummaryReadEvent, SummaryReader};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// Name of a recording's metadata record.
pub const METADATA_NAME: &str = "grip.recording";
/// `DatasetMeta::format` of a dataset imported from a recording (the same
/// word `ingest --record` writes: both are recorded live).
pub const FORMAT: &str = "recording";
/// What makes an MCAP file a recording: its `/odom` channel carries JSON
/// of this schema.
pub const ODOMETRY_SCHEMA: &str = "grip.Odometry";

/// How to read a recording into a log.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordingOptions {
    /// Robot name for the log's messages; `None`: the recording's own. Either
    /// way every message of the recording must name one robot.
    pub robot: Option<String>,
    /// Terrain label of the whole log (from its first odometry stamp) when
    /// `/terrain` holds none; `None`: the `grip.recording` metadata's
    /// `terrain`, if any. Ignored when `/terrain` labels the recording.
    pub terrain: Option<String>,
}

/// A recording as read.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// Odometry and commands as recorded, labels by stamp.
    pub log: RobotLog,
    /// The `grip.recording` metadata; empty when the file has none.
    pub metadata: BTreeMap<String, String>,
    /// `/transition` as recorded (an `ingest --record` dataset has them; a
    /// plant's recording has none). Importing builds its own.
    pub transitions: Vec<Transition>,
}

fn is_odometry(topic: &str, message_encoding: &str, schema: Option<&str>) -> bool {
    topic == topic::ODOMETRY && message_encoding == "json" && schema == Some(ODOMETRY_SCHEMA)
}

fn summary(file: &mut File) -> mcap::McapResult<Option<mcap::Summary>> {
    let mut reader = SummaryReader::new();
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need))?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Scans records from the start (those in chunks included) up to the
/// `/odom` channel.
fn scan(path: &Path, mut file: File) -> Result<bool, DataError> {
    let mcap_err = |e: mcap::McapError| DataError::Mcap { path: path.to_owned(), why: e.to_string() };
    let mut reader = LinearReader::new_with_options(LinearReaderOptions::default());
    let mut schemas = BTreeMap::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(mcap_err)? {
            LinearReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).map_err(|e| DataError::io(path, e))?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { data, opcode } => match mcap::parse_record(opcode, data).map_err(mcap_err)? {
                Record::Schema { header, .. } => {
                    schemas.insert(header.id, header.name);
                }
                Record::Channel(c) if c.topic == topic::ODOMETRY => {
                    return Ok(is_odometry(&c.topic, &c.message_encoding, schemas.get(&c.schema_id).map(String::as_str)));
                }
                _ => {}
            },
        }
    }
    Ok(false)
}

/// Whether the MCAP file at `path` is a recording: it has a JSON `/odom`
/// channel of schema `grip.Odometry` (a plant's run, an `ingest --record`
/// dataset, or any grip dataset). A ROS 2 bag's `/odom` is CDR
/// `nav_msgs/msg/Odometry`, so it is not. The summary section answers when
/// the file has one; otherwise (a run cut short) the records are scanned
/// from the start up to the `/odom` channel. An error means the file could
/// not be read as MCAP at all.
pub fn is_recording(path: &Path) -> Result<bool, DataError> {
    let mut file = File::open(path).map_err(|e| DataError::io(path, e))?;
    if let Ok(Some(summary)) = summary(&mut file) {
        if !summary.channels.is_empty() {
            return Ok(summary
                .channels
                .values()
                .any(|c| is_odometry(&c.topic, &c.message_encoding, c.schema.as_ref().map(|s| s.name.as_str()))));
        }
    }
    file.seek(SeekFrom::Start(0)).map_err(|e| DataError::io(path, e))?;
    scan(path, file)
}

/// The `grip.recording` metadata record (top-level records only: metadata
/// never sits in a chunk).
fn recording_metadata(path: &Path, bytes: &[u8]) -> Result<BTreeMap<String, String>, DataError> {
    let mcap_err = |e: mcap::McapError| DataError::Mcap { path: path.to_owned(), why: e.to_string() };
    for record in mcap::read::LinearReader::new(bytes).map_err(mcap_err)? {
        if let Record::Metadata(m) = record.map_err(mcap_err)? {
            if m.name == METADATA_NAME {
                return Ok(m.metadata);
            }
        }
    }
    Ok(BTreeMap::new())
}

/// Every message names `robot`, or the first that does not is named.
fn one_robot<'a>(path: &Path, robot: &str, topic: &str, schema: &str, robots: impl Iterator<Item = &'a str>) -> Result<(), DataError> {
    match robots.enumerate().find(|(_, r)| *r != robot) {
        None => Ok(()),
        Some((index, got)) => Err(DataError::Message {
            path: path.to_owned(),
            topic: topic.to_owned(),
            schema: schema.to_owned(),
            index,
            why: format!("robot {got:?}, but the recording's odometry names {robot:?}: a recording holds one robot"),
        }),
    }
}

/// Reads the recording at `path` (see the [module](self) documentation).
/// It must have odometry, and all its messages must name one robot.
pub fn read_recording(path: &Path, opts: &RecordingOptions) -> Result<Recording, DataError> {
    let name_err = |e: grip_proto::names::NameError| DataError::invalid(path, e.to_string());
    if let Some(robot) = &opts.robot {
        grip_proto::check_name("robot", robot).map_err(name_err)?;
    }
    if let Some(terrain) = &opts.terrain {
        grip_proto::check_name("terrain", terrain).map_err(name_err)?;
    }
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    let (mut log, mut transitions) = read_channels(path, &bytes)?;
    let metadata = recording_metadata(path, &bytes)?;
    let Some(first) = log.odometry.first() else {
        return Err(DataError::invalid(path, format!("no messages on {:?} ({ODOMETRY_SCHEMA}): nothing to import", topic::ODOMETRY)));
    };
    let robot = first.robot.clone();
    one_robot(path, &robot, topic::ODOMETRY, ODOMETRY_SCHEMA, log.odometry.iter().map(|m| m.robot.as_str()))?;
    one_robot(path, &robot, topic::COMMAND, "grip.Twist", log.commands.iter().map(|m| m.robot.as_str()))?;
    one_robot(path, &robot, topic::TERRAIN, "grip.TerrainLabel", log.labels.iter().map(|m| m.robot.as_str()))?;
    one_robot(path, &robot, topic::TRANSITION, "grip.Transition", transitions.iter().map(|m| m.robot.as_str()))?;
    log.robot = opts.robot.clone().unwrap_or(robot);
    if let Some(robot) = &opts.robot {
        log.odometry.iter_mut().for_each(|m| m.robot.clone_from(robot));
        log.commands.iter_mut().for_each(|m| m.robot.clone_from(robot));
        log.labels.iter_mut().for_each(|m| m.robot.clone_from(robot));
        transitions.iter_mut().for_each(|m| m.robot.clone_from(robot));
    }
    if log.labels.is_empty() {
        let terrain = match (&opts.terrain, metadata.get("terrain")) {
            (Some(t), _) => Some(t.clone()),
            (None, Some(t)) => {
                grip_proto::check_name("terrain", t).map_err(|e| DataError::invalid(path, format!("{METADATA_NAME} metadata: {e}")))?;
                Some(t.clone())
            }
            (None, None) => None,
        };
        if let Some(terrain) = terrain {
            let stamp = log.odometry.iter().map(|o| o.stamp).fold(f64::INFINITY, f64::min);
            log.labels.push(TerrainLabel { schema_version: SCHEMA_VERSION, robot: log.robot.clone(), stamp, terrain });
        }
    }
    Ok(Recording { log, metadata, transitions })
}
