//! ROS 2 bags in MCAP (rosbag2's `mcap` storage) as a [`RobotLog`].
//!
//! One streaming pass over the file (memory scales with a chunk, not the
//! bag, so bags with camera topics are fine): schemas and channels are
//! collected, and the messages of the candidate channels, `cdr`-encoded
//! `nav_msgs/msg/Odometry` and `geometry_msgs/msg/Twist` or `TwistStamped`,
//! are decoded with [`grip_ros2::cdr`]. Everything else is skipped. After
//! the pass the odometry and command topics are chosen: the ones named in
//! [`Ros2Options`], or the only one of each kind in the bag.
//!
//! Mapping: odometry's stamp is its header stamp, the pose is `x`, `y` and
//! the yaw of the orientation quaternion, and the twist (in the child, body,
//! frame, as REP 105 says) gives `vx = linear.x`, `vy = linear.y`,
//! `wz = angular.z`. A `Twist` command has no header, so its stamp is the
//! message's MCAP `log_time`; a `TwistStamped` uses its header stamp. Only a
//! command's `linear.x` and `angular.z` are kept (a ground robot's).
//!
//! Stamps, poses and velocities are kept as recorded, warts included; a
//! message that does not decode, or whose used fields are not finite, is an
//! error naming the file, topic, message index and field.
//!
//! One file: the import (`read_bag`) and the copy of a bag's channels into
//! a dataset (`copy_channels`) share the streaming MCAP reader and the
//! rosbag2 folder lookup; about 340 of the lines are tests, on bags the
//! tests write themselves.

use crate::error::DataError;
use crate::log::RobotLog;
use grip_proto::msg::{BodyTwist, Odometry, Pose2, TerrainLabel, Twist};
use grip_proto::SCHEMA_VERSION;
use grip_ros2::cdr;
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Schema of the odometry topic read from a bag.
pub const ODOMETRY_SCHEMA: &str = "nav_msgs/msg/Odometry";
/// Schema of an unstamped command topic (stamped by each message's MCAP log time).
pub const TWIST_SCHEMA: &str = "geometry_msgs/msg/Twist";
/// Schema of a stamped command topic (stamped by its header).
pub const TWIST_STAMPED_SCHEMA: &str = "geometry_msgs/msg/TwistStamped";
/// The message encoding of ROS 2 topics in a bag.
pub const MESSAGE_ENCODING: &str = "cdr";

/// Which topics to read, and how to label the log.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Ros2Options {
    /// The `nav_msgs/msg/Odometry` topic; `None`: the only one in the bag.
    pub odometry_topic: Option<String>,
    /// The applied command topic (`geometry_msgs/msg/Twist` or
    /// `TwistStamped`); `None`: the only one in the bag.
    pub command_topic: Option<String>,
    /// Terrain label for the whole log, from its first odometry stamp.
    pub terrain: Option<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Odometry,
    Twist,
    TwistStamped,
}

impl Kind {
    fn of(schema: &str, encoding: &str) -> Option<Kind> {
        if encoding != MESSAGE_ENCODING {
            return None;
        }
        match schema {
            ODOMETRY_SCHEMA => Some(Kind::Odometry),
            TWIST_SCHEMA => Some(Kind::Twist),
            TWIST_STAMPED_SCHEMA => Some(Kind::TwistStamped),
            _ => None,
        }
    }
}

/// The two streams a log is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    Odometry,
    Command,
}

impl Role {
    fn of(kind: Kind) -> Role {
        match kind {
            Kind::Odometry => Role::Odometry,
            Kind::Twist | Kind::TwistStamped => Role::Command,
        }
    }

    fn wanted(self) -> &'static str {
        match self {
            Role::Odometry => "nav_msgs/msg/Odometry",
            Role::Command => "geometry_msgs/msg/Twist or geometry_msgs/msg/TwistStamped",
        }
    }

    fn option(self) -> &'static str {
        match self {
            Role::Odometry => "the odometry topic (Ros2Options::odometry_topic)",
            Role::Command => "the command topic (Ros2Options::command_topic)",
        }
    }

    fn chosen(self, opts: &Ros2Options) -> Option<&str> {
        match self {
            Role::Odometry => opts.odometry_topic.as_deref(),
            Role::Command => opts.command_topic.as_deref(),
        }
    }
}

struct ChannelInfo {
    topic: String,
    schema: String,
    encoding: String,
    kind: Option<Kind>,
    /// Decode its messages: a candidate for its role.
    decode: bool,
}

/// What one topic's messages decoded to.
#[derive(Default)]
struct Stream {
    /// Messages seen on the topic (the index of the next one).
    messages: usize,
    odometry: Vec<Odometry>,
    commands: Vec<Twist>,
    /// The first message that did not decode; decoding the topic stops there.
    error: Option<DataError>,
}

struct Bag<'a> {
    path: &'a Path,
    robot: &'a str,
    opts: &'a Ros2Options,
    schemas: BTreeMap<u16, String>,
    channels: BTreeMap<u16, ChannelInfo>,
    streams: BTreeMap<String, Stream>,
    messages: u64,
}

/// Reads the ROS 2 bag at `path` (an `.mcap` file, or a rosbag2 folder
/// holding exactly one) as the log of `robot`.
pub fn read_bag(path: &Path, robot: &str, opts: &Ros2Options) -> Result<RobotLog, DataError> {
    grip_proto::check_name("robot", robot).map_err(|e| DataError::invalid(path, e.to_string()))?;
    if let Some(terrain) = &opts.terrain {
        grip_proto::check_name("terrain", terrain).map_err(|e| DataError::invalid(path, e.to_string()))?;
    }
    let file_path = bag_file(path)?;
    let path = file_path.as_path();
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let mut bag = Bag { path, robot, opts, schemas: BTreeMap::new(), channels: BTreeMap::new(), streams: BTreeMap::new(), messages: 0 };
    read_records(path, file, |record| bag.on_record(record))?;
    bag.finish()
}

/// A rosbag2 folder is `metadata.yaml` beside the storage file(s).
fn bag_file(path: &Path) -> Result<PathBuf, DataError> {
    if !path.is_dir() {
        return Ok(path.to_owned());
    }
    let entries = std::fs::read_dir(path).map_err(|e| DataError::io(path, e))?;
    let mut files = Vec::new();
    for entry in entries {
        let p = entry.map_err(|e| DataError::io(path, e))?.path();
        if p.extension().is_some_and(|e| e == "mcap") {
            files.push(p);
        }
    }
    files.sort();
    match files.len() {
        1 => Ok(files.remove(0)),
        0 => Err(DataError::invalid(
            path,
            "a folder without an .mcap file (rosbag2 bags stored as sqlite3 need `ros2 bag convert` to mcap first)",
        )),
        n => Err(DataError::invalid(
            path,
            format!(
                "a split bag ({n} .mcap files: {}): read one file at a time",
                files.iter().filter_map(|f| f.file_name()).map(|f| f.to_string_lossy()).collect::<Vec<_>>().join(", ")
            ),
        )),
    }
}

fn mcap_error(path: &Path, messages: u64, e: &mcap::McapError) -> DataError {
    let hint = match e {
        mcap::McapError::UnsupportedCompression(_) => " (grip reads zstd-compressed or uncompressed MCAP; recompress the bag with zstd)",
        _ => "",
    };
    DataError::Mcap { path: path.to_owned(), why: format!("after {messages} messages: {e}{hint}") }
}

/// Streams the records of an MCAP file, those inside chunks included, to
/// `on`, which returns the number of messages seen so far (for errors).
fn read_records(path: &Path, mut file: impl Read, mut on: impl FnMut(Record<'_>) -> Result<u64, DataError>) -> Result<(), DataError> {
    let mut reader = LinearReader::new_with_options(LinearReaderOptions::default().with_validate_chunk_crcs(true));
    let mut messages = 0;
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| mcap_error(path, messages, &e))? {
            LinearReadEvent::ReadRequest(need) => {
                let buf = reader.insert(need);
                let n = loop {
                    match file.read(buf) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(e) => return Err(DataError::io(path, e)),
                    }
                };
                reader.notify_read(n);
            }
            LinearReadEvent::Record { data, opcode } => {
                let record = mcap::parse_record(opcode, data).map_err(|e| mcap_error(path, messages, &e))?;
                messages = on(record)?;
            }
        }
    }
    Ok(())
}

/// What [`write_dataset_keeping_bag`](crate::write_dataset_keeping_bag) copied from a bag into a dataset.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct KeptChannels {
    /// Each bag topic and the topic it has in the dataset: the same name,
    /// unless one of grip's own channels has it (`/odom`, `/tf`, ...); then
    /// it is kept under `/bag` (`/bag/odom`).
    pub topics: BTreeMap<String, String>,
    /// Messages copied, over all kept topics.
    pub messages: u64,
}

/// The topic a bag's channel gets in a dataset whose own channels use `taken`.
fn kept_topic(topic: &str, taken: &[&str]) -> String {
    let mut kept = topic.to_owned();
    while taken.contains(&kept.as_str()) {
        kept = if kept.starts_with('/') { format!("/bag{kept}") } else { format!("/bag/{kept}") };
    }
    kept
}

/// Copies every schema, channel (with its metadata: rosbag2's QoS
/// profiles) and message of the ROS 2 bag at `path` (file or rosbag2
/// folder) into `writer` as recorded: same bytes, encodings, log and
/// publish times and sequence numbers, so Foxglove opens them as it opens
/// the bag. Only a topic that one of grip's own channels (`taken`) has is
/// renamed (see [`KeptChannels::topics`]). One more streaming pass over the
/// bag; memory scales with a chunk.
pub(crate) fn copy_channels<W: std::io::Write + std::io::Seek>(
    path: &Path,
    writer: &mut mcap::Writer<W>,
    taken: &[&str],
) -> Result<KeptChannels, DataError> {
    let file_path = bag_file(path)?;
    let path = file_path.as_path();
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let write_err = |e: mcap::McapError| DataError::Mcap { path: path.to_owned(), why: format!("copying the bag's channels: {e}") };
    // Bag ids to dataset ids (the summary section repeats both records).
    let mut schemas: BTreeMap<u16, u16> = BTreeMap::new();
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut kept = KeptChannels::default();
    let mut seen = 0;
    read_records(path, file, |record| {
        match record {
            Record::Schema { header, data } => {
                if let std::collections::btree_map::Entry::Vacant(slot) = schemas.entry(header.id) {
                    slot.insert(writer.add_schema(&header.name, &header.encoding, &data).map_err(write_err)?);
                }
            }
            Record::Channel(c) if !channels.contains_key(&c.id) => {
                let schema = match c.schema_id {
                    0 => 0,
                    id => *schemas.get(&id).ok_or_else(|| DataError::Mcap {
                        path: path.to_owned(),
                        why: format!("channel {:?} refers to schema {id}, which is not defined before it", c.topic),
                    })?,
                };
                let topic = kept_topic(&c.topic, taken);
                let id = writer.add_channel(schema, &topic, &c.message_encoding, &c.metadata).map_err(write_err)?;
                channels.insert(c.id, id);
                kept.topics.insert(c.topic, topic);
            }
            Record::Message { header, data } => {
                seen += 1;
                let channel_id = *channels.get(&header.channel_id).ok_or_else(|| DataError::Mcap {
                    path: path.to_owned(),
                    why: format!("message {} is on channel {}, which is not defined before it", seen - 1, header.channel_id),
                })?;
                writer.write_to_known_channel(&mcap::records::MessageHeader { channel_id, ..header }, &data).map_err(write_err)?;
                kept.messages += 1;
            }
            _ => {} // attachments and the bag's own metadata are the bag's, not the dataset's
        }
        Ok(seen)
    })?;
    Ok(kept)
}

fn seconds(nanos: u64) -> f64 {
    // As `Stamp::seconds` does, so equal times give equal stamps.
    (nanos / 1_000_000_000) as f64 + (nanos % 1_000_000_000) as f64 * 1e-9
}

fn finite(values: &[(&str, f64)]) -> Result<(), String> {
    match values.iter().find(|(_, v)| !v.is_finite()) {
        Some((field, v)) => Err(format!("{field} is {v} (not finite)")),
        None => Ok(()),
    }
}

fn odometry(robot: &str, data: &[u8]) -> Result<Odometry, String> {
    let mut o = cdr::decode_odometry(data).map_err(|e| e.to_string())?;
    let q = o.orientation;
    finite(&[
        ("pose.pose.orientation.x", q[0]),
        ("pose.pose.orientation.y", q[1]),
        ("pose.pose.orientation.z", q[2]),
        ("pose.pose.orientation.w", q[3]),
    ])?;
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm < 1e-6 {
        return Err(format!("pose.pose.orientation has norm {norm:e}: not a rotation (an orientation never filled in?)"));
    }
    // Recorded quaternions drift off unit length (float32 round trips); the
    // heading is that of the rotation they stand for.
    o.orientation = q.map(|v| v / norm);
    let pose = Pose2 { x: o.position[0], y: o.position[1], yaw: o.yaw() };
    let twist = BodyTwist { vx: o.linear[0], vy: o.linear[1], wz: o.angular[2] };
    finite(&[
        ("pose.pose.position.x", pose.x),
        ("pose.pose.position.y", pose.y),
        ("twist.twist.linear.x", twist.vx),
        ("twist.twist.linear.y", twist.vy),
        ("twist.twist.angular.z", twist.wz),
    ])?;
    Ok(Odometry { schema_version: SCHEMA_VERSION, robot: robot.to_owned(), seq: 0, stamp: o.stamp.seconds(), pose, twist, terrain: None })
}

fn command(robot: &str, kind: Kind, log_time: u64, data: &[u8]) -> Result<Twist, String> {
    let (stamp, twist, prefix) = match kind {
        Kind::TwistStamped => {
            let t = cdr::decode_twist_stamped(data).map_err(|e| e.to_string())?;
            (t.stamp.seconds(), t.twist, "twist.")
        }
        _ => (seconds(log_time), cdr::decode_twist(data).map_err(|e| e.to_string())?, ""),
    };
    let (linear, angular) = (twist.linear[0], twist.angular[2]);
    finite(&[(&format!("{prefix}linear.x"), linear), (&format!("{prefix}angular.z"), angular)])?;
    Ok(Twist { schema_version: SCHEMA_VERSION, robot: robot.to_owned(), stamp, linear, angular })
}

impl Bag<'_> {
    /// Returns the number of messages seen so far.
    fn on_record(&mut self, record: Record<'_>) -> Result<u64, DataError> {
        match record {
            Record::Schema { header, .. } => {
                self.schemas.entry(header.id).or_insert(header.name);
            }
            Record::Channel(c) => {
                if self.channels.contains_key(&c.id) {
                    return Ok(self.messages); // the summary section repeats channels
                }
                let schema = match c.schema_id {
                    0 => String::new(),
                    id => self.schemas.get(&id).cloned().ok_or_else(|| DataError::Mcap {
                        path: self.path.to_owned(),
                        why: format!("channel {:?} refers to schema {id}, which is not defined before it", c.topic),
                    })?,
                };
                let kind = Kind::of(&schema, &c.message_encoding);
                let decode = kind.is_some_and(|k| Role::of(k).chosen(self.opts).is_none_or(|t| t == c.topic));
                self.channels.insert(c.id, ChannelInfo { topic: c.topic, schema, encoding: c.message_encoding, kind, decode });
            }
            Record::Message { header, data } => {
                self.messages += 1;
                let Some(channel) = self.channels.get(&header.channel_id) else {
                    return Err(DataError::Mcap {
                        path: self.path.to_owned(),
                        why: format!("message {} is on channel {}, which is not defined before it", self.messages - 1, header.channel_id),
                    });
                };
                let (true, Some(kind)) = (channel.decode, channel.kind) else {
                    return Ok(self.messages);
                };
                let stream = self.streams.entry(channel.topic.clone()).or_default();
                let index = stream.messages;
                stream.messages += 1;
                if stream.error.is_some() {
                    return Ok(self.messages);
                }
                let decoded = match kind {
                    Kind::Odometry => odometry(self.robot, &data).map(|o| stream.odometry.push(o)),
                    _ => command(self.robot, kind, header.log_time, &data).map(|c| stream.commands.push(c)),
                };
                if let Err(why) = decoded {
                    stream.error = Some(DataError::Message {
                        path: self.path.to_owned(),
                        topic: channel.topic.clone(),
                        schema: channel.schema.clone(),
                        index,
                        why,
                    });
                }
            }
            _ => {}
        }
        Ok(self.messages)
    }

    fn listing(&self) -> String {
        if self.channels.is_empty() {
            return "none".into();
        }
        let schema = |c: &ChannelInfo| if c.schema.is_empty() { "no schema".to_owned() } else { c.schema.clone() };
        self.channels.values().map(|c| format!("{} ({}, {})", c.topic, schema(c), c.encoding)).collect::<Vec<_>>().join(", ")
    }

    /// The topic that plays `role`: the one named in the options, or the only candidate.
    fn select(&self, role: Role) -> Result<String, DataError> {
        let fits = |c: &ChannelInfo| c.kind.is_some_and(|k| Role::of(k) == role);
        if let Some(topic) = role.chosen(self.opts) {
            let on_topic: Vec<&ChannelInfo> = self.channels.values().filter(|c| c.topic == topic).collect();
            if on_topic.is_empty() {
                return Err(DataError::invalid(self.path, format!("no channel {topic:?} in the bag (channels: {})", self.listing())));
            }
            if !on_topic.iter().any(|c| fits(c)) {
                let c = on_topic[0];
                return Err(DataError::invalid(
                    self.path,
                    format!("{topic:?} carries {} ({}), not {} ({MESSAGE_ENCODING})", c.schema, c.encoding, role.wanted()),
                ));
            }
            return Ok(topic.to_owned());
        }
        let mut topics: Vec<&str> = self.channels.values().filter(|c| fits(c)).map(|c| c.topic.as_str()).collect();
        topics.sort_unstable();
        topics.dedup();
        match topics[..] {
            [one] => Ok(one.to_owned()),
            [] => Err(DataError::invalid(
                self.path,
                format!(
                    "no {} channel ({MESSAGE_ENCODING}) in the bag (channels: {}); set {} to the topic to read",
                    role.wanted(),
                    self.listing(),
                    role.option()
                ),
            )),
            _ => Err(DataError::invalid(
                self.path,
                format!(
                    "several {} channels: {}; set {} to the one to read (channels: {})",
                    role.wanted(),
                    topics.join(", "),
                    role.option(),
                    self.listing()
                ),
            )),
        }
    }

    fn finish(mut self) -> Result<RobotLog, DataError> {
        let odometry_topic = self.select(Role::Odometry)?;
        let command_topic = self.select(Role::Command)?;
        let mut odometry = self.streams.remove(&odometry_topic).unwrap_or_default();
        if let Some(e) = odometry.error.take() {
            return Err(e);
        }
        let mut commands = self.streams.remove(&command_topic).unwrap_or_default();
        if let Some(e) = commands.error.take() {
            return Err(e);
        }
        if odometry.odometry.is_empty() {
            return Err(DataError::invalid(
                self.path,
                format!("no messages on the odometry topic {odometry_topic:?} ({ODOMETRY_SCHEMA}): nothing to import"),
            ));
        }
        for (seq, o) in odometry.odometry.iter_mut().enumerate() {
            o.seq = seq as u64;
        }
        let mut log =
            RobotLog { robot: self.robot.to_owned(), odometry: odometry.odometry, commands: commands.commands, labels: Vec::new() };
        if let (Some(terrain), Some((start, _))) = (&self.opts.terrain, log.span()) {
            log.labels.push(TerrainLabel {
                schema_version: SCHEMA_VERSION,
                robot: self.robot.to_owned(),
                stamp: start,
                terrain: terrain.clone(),
            });
        }
        Ok(log)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_ros2::cdr::{Ros2Odometry, Ros2Twist, Ros2TwistStamped, Stamp};
    use std::io::Cursor;

    /// A bag written with our own `mcap::Writer`: `(topic, schema, encoding, messages)`,
    /// each message `(log_time ns, CDR bytes)`.
    type Topic<'a> = (&'a str, &'a str, &'a str, Vec<(u64, Vec<u8>)>);

    fn bag(topics: &[Topic<'_>]) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        {
            let mut w = mcap::Writer::new(&mut out).unwrap();
            let mut sequence = 0;
            for (topic, schema, encoding, messages) in topics {
                let schema = w.add_schema(schema, "ros2msg", b"# definition not needed by grip").unwrap();
                // rosbag2 writes each topic's QoS profiles as channel metadata.
                let qos = BTreeMap::from([("offered_qos_profiles".to_owned(), format!("- history: keep_last # {topic}"))]);
                let channel = w.add_channel(schema, topic, encoding, &qos).unwrap();
                for (log_time, data) in messages {
                    sequence += 1;
                    let header =
                        mcap::records::MessageHeader { channel_id: channel, sequence, log_time: *log_time, publish_time: *log_time };
                    w.write_to_known_channel(&header, data).unwrap();
                }
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    fn ros_odom(t: f64, x: f64, yaw: f64) -> Ros2Odometry {
        Ros2Odometry {
            stamp: Stamp::from_seconds(t),
            frame_id: "odom".into(),
            child_frame_id: "base_link".into(),
            position: [x, -1.0, 0.3],
            orientation: [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()],
            pose_covariance: [0.5; 36],
            linear: [0.8, 0.05, 9.0],
            angular: [7.0, 8.0, 0.3],
            twist_covariance: [0.25; 36],
        }
    }

    fn odom_messages(n: u32) -> Vec<(u64, Vec<u8>)> {
        (0..n)
            .map(|i| {
                let t = 100.0 + f64::from(i) * 0.02;
                ((t * 1e9) as u64 + 3_000_000, cdr::encode_odometry(&ros_odom(t, f64::from(i) * 0.016, 0.1 * f64::from(i))))
            })
            .collect()
    }

    fn twist(linear: f64, angular: f64) -> Ros2Twist {
        Ros2Twist { linear: [linear, 0.4, 0.0], angular: [0.6, 0.0, angular] }
    }

    fn twist_messages(n: u32) -> Vec<(u64, Vec<u8>)> {
        (0..n).map(|i| (100_000_000_000 + u64::from(i) * 100_000_000, cdr::encode_twist(&twist(0.8, -0.3)))).collect()
    }

    fn write(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    fn error(path: &Path, opts: &Ros2Options) -> String {
        read_bag(path, "jackal", opts).unwrap_err().to_string()
    }

    type Copied = (String, String, String, Vec<u8>, String, BTreeMap<String, String>, u32, u64, u64, Vec<u8>);

    /// Every message of the MCAP file at `path` on a topic `wanted` maps,
    /// under the name it maps to, with its schema, channel and header.
    fn copied(path: &Path, wanted: &BTreeMap<String, String>) -> Vec<Copied> {
        let bytes = std::fs::read(path).unwrap();
        let mut out: Vec<Copied> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(Result::unwrap)
            .filter_map(|m| {
                let c = &m.channel;
                let topic = wanted.get(&c.topic)?.clone();
                let s = c.schema.as_ref().unwrap();
                let (name, encoding, data) = (s.name.clone(), s.encoding.clone(), s.data.to_vec());
                Some((
                    topic,
                    name,
                    encoding,
                    data,
                    c.message_encoding.clone(),
                    c.metadata.clone(),
                    m.sequence,
                    m.log_time,
                    m.publish_time,
                    m.data.to_vec(),
                ))
            })
            .collect();
        out.sort();
        out
    }

    #[test]
    fn a_dataset_keeps_the_bags_own_channels_as_recorded() {
        use crate::mcap_io::{read_dataset, write_dataset_keeping_bag, Dataset, DatasetMeta, ROS2_CHANNELS_METADATA};
        let dir = tempfile::tempdir().unwrap();
        let camera = vec![(1, vec![0, 1, 0, 0, 9, 9]), (5, vec![0, 1, 0, 0, 7])];
        let tf = vec![(2, vec![0, 1, 0, 0, 1, 2, 3, 4])];
        let bag_path = write(
            &dir,
            "b.mcap",
            &bag(&[
                ("/odom", ODOMETRY_SCHEMA, "cdr", odom_messages(50)),
                ("/cmd_vel", TWIST_SCHEMA, "cdr", twist_messages(10)),
                ("/camera", "sensor_msgs/msg/Image", "cdr", camera),
                ("/tf", "tf2_msgs/msg/TFMessage", "cdr", tf),
            ]),
        );
        let log = read_bag(&bag_path, "jackal", &Ros2Options { terrain: Some("grass".into()), ..Default::default() }).unwrap();
        let builder = crate::BuilderConfig::default();
        let (transitions, report) = crate::build_transitions(&log, &builder);
        let meta = DatasetMeta {
            format: "ros2".into(),
            source: bag_path.display().to_string(),
            robot: "jackal".into(),
            builder,
            report,
            created_by: "test".into(),
        };
        let ds = Dataset { meta, log, transitions };
        let out = dir.path().join("ds.mcap");
        let (_, kept) = write_dataset_keeping_bag(&out, &ds, true, &bag_path).unwrap();
        // grip's own /odom and /tf keep their names; the bag's move under /bag.
        let renamed: BTreeMap<String, String> =
            [("/odom", "/bag/odom"), ("/cmd_vel", "/cmd_vel"), ("/camera", "/camera"), ("/tf", "/bag/tf")]
                .map(|(a, b)| (a.to_owned(), b.to_owned()))
                .into();
        assert_eq!(kept, KeptChannels { topics: renamed.clone(), messages: 50 + 10 + 2 + 1 });
        // Bytes, times, sequence numbers, schemas and QoS as in the bag.
        let identity: BTreeMap<String, String> = renamed.values().map(|t| (t.clone(), t.clone())).collect();
        let from_bag = copied(&bag_path, &renamed);
        assert_eq!(from_bag.len(), 63);
        assert_eq!(copied(&out, &identity), from_bag);
        // grip's channels are untouched beside them, and the mapping is recorded.
        assert_eq!(read_dataset(&out).unwrap(), ds);
        let bytes = std::fs::read(&out).unwrap();
        let own_tf = mcap::MessageStream::new(&bytes).unwrap().map(Result::unwrap).find(|m| m.channel.topic == "/tf").unwrap();
        assert_eq!(own_tf.channel.schema.as_ref().unwrap().name, crate::foxglove::FRAME_TRANSFORM);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let index = summary.metadata_indexes.iter().find(|i| i.name == ROS2_CHANNELS_METADATA).unwrap();
        assert_eq!(mcap::read::metadata(&bytes, index).unwrap().metadata, renamed);

        // A bag that no longer reads leaves no dataset behind, and says why.
        let cut = std::fs::read(&bag_path).unwrap();
        let broken = write(&dir, "cut.mcap", &cut[..cut.len() / 2]);
        let out2 = dir.path().join("ds2.mcap");
        let e = write_dataset_keeping_bag(&out2, &ds, true, &broken).unwrap_err().to_string();
        assert!(e.contains("cut.mcap"), "{e}");
        assert!(!out2.exists());
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert!(names.iter().all(|n| !n.to_string_lossy().ends_with(".part")), "{names:?}");
    }

    #[test]
    fn reads_odometry_and_twist_in_the_body_frame() {
        let dir = tempfile::tempdir().unwrap();
        let other = ("/camera", "sensor_msgs/msg/Image", "cdr", vec![(1, vec![0, 1, 0, 0, 9, 9])]);
        let path = write(
            &dir,
            "b.mcap",
            &bag(&[("/odom", ODOMETRY_SCHEMA, "cdr", odom_messages(50)), ("/cmd_vel", TWIST_SCHEMA, "cdr", twist_messages(10)), other]),
        );
        let opts = Ros2Options { terrain: Some("grass".into()), ..Default::default() };
        let log = read_bag(&path, "jackal", &opts).unwrap();
        assert_eq!((log.robot.as_str(), log.odometry.len(), log.commands.len()), ("jackal", 50, 10));
        let o = &log.odometry[7];
        assert_eq!((o.seq, o.robot.as_str(), o.terrain.as_deref()), (7, "jackal", None));
        assert_eq!(o.stamp, Stamp::from_seconds(100.0 + 7.0 * 0.02).seconds(), "the header stamp, not the log time");
        assert!((o.pose.x - 7.0 * 0.016).abs() < 1e-12 && o.pose.y == -1.0 && (o.pose.yaw - 0.7).abs() < 1e-12, "{o:?}");
        assert_eq!(o.twist, BodyTwist { vx: 0.8, vy: 0.05, wz: 0.3 });
        // Yaw past pi wraps, as atan2 gives it.
        assert!((log.odometry[40].pose.yaw - (4.0 - 2.0 * std::f64::consts::PI)).abs() < 1e-9);
        let c = &log.commands[3];
        assert_eq!((c.stamp, c.linear, c.angular), (100.3, 0.8, -0.3), "a Twist's stamp is its log time");
        assert_eq!(log.labels.len(), 1);
        assert_eq!((log.labels[0].stamp, log.labels[0].terrain.as_str()), (log.odometry[0].stamp, "grass"));
        assert!(log.odometry.windows(2).all(|w| w[1].seq == w[0].seq + 1));
    }

    #[test]
    fn twist_stamped_uses_its_header_stamp_and_a_rosbag2_folder_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let stamped =
            Ros2TwistStamped { stamp: Stamp { sec: 100, nanosec: 250_000_000 }, frame_id: "base_link".into(), twist: twist(1.5, 0.5) };
        let messages = vec![(999_000_000_000, cdr::encode_twist_stamped(&stamped))];
        let bytes = bag(&[("/cmd_vel", TWIST_STAMPED_SCHEMA, "cdr", messages), ("/odom", ODOMETRY_SCHEMA, "cdr", odom_messages(3))]);
        write(&dir, "rosbag2_0.mcap", &bytes);
        std::fs::write(dir.path().join("metadata.yaml"), "rosbag2_bagfile_information: {}\n").unwrap();
        let log = read_bag(dir.path(), "jackal", &Ros2Options::default()).unwrap();
        assert_eq!(log.commands.len(), 1);
        assert_eq!((log.commands[0].stamp, log.commands[0].linear, log.commands[0].angular), (100.25, 1.5, 0.5));
        assert_eq!(log.odometry.len(), 3);
    }

    #[test]
    fn ambiguous_or_missing_channels_list_what_is_there_and_the_option() {
        let dir = tempfile::tempdir().unwrap();
        let two = write(
            &dir,
            "two.mcap",
            &bag(&[
                ("/odometry/filtered", ODOMETRY_SCHEMA, "cdr", odom_messages(5)),
                ("/wheel/odom", ODOMETRY_SCHEMA, "cdr", odom_messages(5)),
                ("/cmd_vel", TWIST_SCHEMA, "cdr", twist_messages(2)),
            ]),
        );
        let e = error(&two, &Ros2Options::default());
        assert!(e.contains("two.mcap: several nav_msgs/msg/Odometry channels: /odometry/filtered, /wheel/odom"), "{e}");
        assert!(e.contains("Ros2Options::odometry_topic") && e.contains("/cmd_vel (geometry_msgs/msg/Twist, cdr)"), "{e}");
        let chosen = Ros2Options { odometry_topic: Some("/wheel/odom".into()), ..Default::default() };
        assert_eq!(read_bag(&two, "jackal", &chosen).unwrap().odometry.len(), 5);

        let missing = Ros2Options { odometry_topic: Some("/odom".into()), ..Default::default() };
        let e = error(&two, &missing);
        assert!(e.contains("no channel \"/odom\" in the bag (channels: /odometry/filtered (nav_msgs/msg/Odometry, cdr)"), "{e}");
        let wrong =
            Ros2Options { command_topic: Some("/wheel/odom".into()), odometry_topic: Some("/wheel/odom".into()), ..Default::default() };
        let e = error(&two, &wrong);
        assert!(e.contains("\"/wheel/odom\" carries nav_msgs/msg/Odometry (cdr), not geometry_msgs/msg/Twist or"), "{e}");

        // JSON-encoded twists are not a ROS 2 command channel.
        let no_cmd = write(
            &dir,
            "no_cmd.mcap",
            &bag(&[("/odom", ODOMETRY_SCHEMA, "cdr", odom_messages(5)), ("/cmd_vel", TWIST_SCHEMA, "json", vec![])]),
        );
        let e = error(&no_cmd, &Ros2Options::default());
        assert!(e.contains("no geometry_msgs/msg/Twist or geometry_msgs/msg/TwistStamped channel (cdr) in the bag"), "{e}");
        assert!(e.contains("/cmd_vel (geometry_msgs/msg/Twist, json)") && e.contains("Ros2Options::command_topic"), "{e}");
    }

    #[test]
    fn a_wrong_length_odometry_is_named_by_topic_index_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let mut messages = odom_messages(10);
        let cut = messages[6].1.len() - 8;
        messages[6].1.truncate(cut);
        messages[8].1.truncate(3);
        let path = write(
            &dir,
            "short.mcap",
            &bag(&[("/odom", ODOMETRY_SCHEMA, "cdr", messages), ("/cmd_vel", TWIST_SCHEMA, "cdr", twist_messages(2))]),
        );
        let err = read_bag(&path, "jackal", &Ros2Options::default()).unwrap_err();
        match &err {
            DataError::Message { path: p, topic, schema, index, why } => {
                assert_eq!((p.as_path(), topic.as_str(), schema.as_str(), *index), (path.as_path(), "/odom", ODOMETRY_SCHEMA, 6));
                assert!(why.contains("twist.covariance"), "{why}");
            }
            other => panic!("{other:?}"),
        }
        assert!(err.to_string().contains("short.mcap: message 6 on \"/odom\" (nav_msgs/msg/Odometry)"), "{err}");

        let mut long = twist_messages(3);
        long[1].1.extend_from_slice(&[0; 16]);
        let path =
            write(&dir, "long.mcap", &bag(&[("/odom", ODOMETRY_SCHEMA, "cdr", odom_messages(2)), ("/cmd", TWIST_SCHEMA, "cdr", long)]));
        let e = error(&path, &Ros2Options::default());
        assert!(e.contains("message 1 on \"/cmd\" (geometry_msgs/msg/Twist)") && e.contains("16 bytes left after the last field"), "{e}");
    }

    #[test]
    fn non_finite_values_and_empty_quaternions_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut nan = ros_odom(1.0, 0.0, 0.0);
        nan.linear[1] = f64::NAN;
        let mut zero = ros_odom(1.02, 0.0, 0.0);
        zero.orientation = [0.0; 4];
        for (name, o, field) in [("nan.mcap", nan, "twist.twist.linear.y is NaN"), ("zero.mcap", zero, "pose.pose.orientation has norm 0")]
        {
            let messages = vec![(0, cdr::encode_odometry(&ros_odom(0.98, 0.0, 0.0))), (0, cdr::encode_odometry(&o))];
            let path = write(&dir, name, &bag(&[("/odom", ODOMETRY_SCHEMA, "cdr", messages), ("/cmd_vel", TWIST_SCHEMA, "cdr", vec![])]));
            let e = error(&path, &Ros2Options::default());
            assert!(e.contains(&format!("{name}: message 1 on \"/odom\"")) && e.contains(field), "{e}");
        }
        // A quaternion off unit length still gives its rotation's heading.
        let mut scaled = ros_odom(1.0, 0.0, 0.9);
        scaled.orientation = scaled.orientation.map(|v| v * 1.01);
        let path = write(
            &dir,
            "scaled.mcap",
            &bag(&[("/odom", ODOMETRY_SCHEMA, "cdr", vec![(0, cdr::encode_odometry(&scaled))]), ("/c", TWIST_SCHEMA, "cdr", vec![])]),
        );
        assert!((read_bag(&path, "r", &Ros2Options::default()).unwrap().odometry[0].pose.yaw - 0.9).abs() < 1e-12);
    }

    #[test]
    fn truncated_foreign_and_empty_bags_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let bytes = bag(&[("/odom", ODOMETRY_SCHEMA, "cdr", odom_messages(300)), ("/cmd_vel", TWIST_SCHEMA, "cdr", twist_messages(20))]);
        for keep in [bytes.len() - 1, bytes.len() * 2 / 3, bytes.len() / 3, 20, 3] {
            let path = write(&dir, "cut.mcap", &bytes[..keep]);
            let err = read_bag(&path, "jackal", &Ros2Options::default()).unwrap_err();
            assert!(matches!(err, DataError::Mcap { .. }), "{keep}: {err:?}");
            assert!(err.to_string().contains("cut.mcap: not a readable MCAP file"), "{err}");
        }
        let text = write(&dir, "text.mcap", b"Time,xPos\n0,1\n");
        assert!(error(&text, &Ros2Options::default()).contains("text.mcap: not a readable MCAP file"));
        let missing = dir.path().join("missing.mcap");
        assert!(error(&missing, &Ros2Options::default()).contains("missing.mcap"));

        let empty = write(
            &dir,
            "empty.mcap",
            &bag(&[("/odom", ODOMETRY_SCHEMA, "cdr", vec![]), ("/cmd_vel", TWIST_SCHEMA, "cdr", twist_messages(2))]),
        );
        let e = error(&empty, &Ros2Options::default());
        assert!(e.contains("empty.mcap: no messages on the odometry topic \"/odom\""), "{e}");
        let nothing = write(&dir, "nothing.mcap", &bag(&[]));
        let e = error(&nothing, &Ros2Options::default());
        assert!(e.contains("no nav_msgs/msg/Odometry channel (cdr) in the bag (channels: none)"), "{e}");
    }

    #[test]
    fn names_are_checked_before_reading() {
        let dir = tempfile::tempdir().unwrap();
        let path =
            write(&dir, "b.mcap", &bag(&[("/odom", ODOMETRY_SCHEMA, "cdr", odom_messages(2)), ("/cmd_vel", TWIST_SCHEMA, "cdr", vec![])]));
        let e = error(&path, &Ros2Options { terrain: Some("Wet Grass".into()), ..Default::default() });
        assert!(e.contains("b.mcap") && e.contains("terrain"), "{e}");
        let e = read_bag(&path, "robot/*", &Ros2Options::default()).unwrap_err().to_string();
        assert!(e.contains("robot"), "{e}");
        let empty_dir = tempfile::tempdir().unwrap();
        let e = error(empty_dir.path(), &Ros2Options::default());
        assert!(e.contains("a folder without an .mcap file"), "{e}");
    }
}
