//! Recording a dataset as it happens: a [`Recorder`] streams one robot's
//! odometry, applied commands, terrain labels and transitions into
//! `PATH.part` (the channels, schemas and zstd chunks of
//! [`write_dataset`](crate::write_dataset)), and [`Recorder::finish`]
//! writes the `grip.dataset` metadata, syncs the file and renames it to
//! `PATH`, so `PATH` only ever names a complete dataset that
//! [`read_dataset`](crate::read_dataset) reads.
//!
//! Memory stays bounded: messages go into the current chunk, and the chunk
//! is compressed and written out once it holds `chunk_size` bytes (1 MiB by
//! default), as the MCAP writer does. What is kept for the summary grows by
//! one index entry per chunk and a count per channel.
//!
//! A recorder dropped without `finish` (the process stopped, a write
//! failed) leaves `PATH.part`: an MCAP file without the dataset metadata,
//! closed as far as the writer got, and no `PATH`.

use crate::error::DataError;
use crate::mcap_io::{topic, Channels, DatasetMeta, METADATA_NAME, PROFILE};
use grip_proto::msg::{Odometry, TerrainLabel, Transition, Twist};
use grip_proto::Message;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// How many messages a recorder has written, per channel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RecordCounts {
    /// Odometry samples.
    pub odometry: u64,
    /// Applied commands.
    pub commands: u64,
    /// Terrain labels.
    pub labels: u64,
    /// Transitions.
    pub transitions: u64,
}

#[derive(Clone, Copy, Debug)]
struct ChannelIds {
    odometry: u16,
    command: u16,
    terrain: u16,
    transition: u16,
}

/// A dataset being recorded: one robot, written incrementally to
/// `PATH.part`, renamed to `PATH` by [`finish`](Recorder::finish).
pub struct Recorder {
    path: PathBuf,
    part: PathBuf,
    robot: String,
    out: Channels<BufWriter<File>>,
    ids: ChannelIds,
    counts: RecordCounts,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("part", &self.part).field("robot", &self.robot).field("counts", &self.counts).finish()
    }
}

/// `PATH.part`: where a recording of `PATH` is written until it is finished.
pub fn part_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".part");
    PathBuf::from(name)
}

impl Recorder {
    /// Default uncompressed size of a chunk before it is written out.
    pub const DEFAULT_CHUNK_SIZE: u64 = mcap::WriteOptions::DEFAULT_CHUNK_SIZE;

    /// Starts recording `robot` into `PATH.part` (created, or truncated if a
    /// previous recording left one). `PATH` itself is not touched until
    /// [`finish`](Recorder::finish).
    pub fn create(path: &Path, robot: &str) -> Result<Recorder, DataError> {
        Recorder::with_chunk_size(path, robot, Recorder::DEFAULT_CHUNK_SIZE)
    }

    /// [`create`](Recorder::create) with another chunk size (bytes of
    /// uncompressed messages per chunk): smaller chunks lose less on a
    /// crash and hold less memory, larger ones compress better.
    pub fn with_chunk_size(path: &Path, robot: &str, chunk_size: u64) -> Result<Recorder, DataError> {
        grip_proto::check_name("robot", robot).map_err(|e| DataError::invalid(path, e.to_string()))?;
        let part = part_path(path);
        let file = File::create(&part).map_err(|e| DataError::io(&part, e))?;
        let mcap_err = |e: mcap::McapError| DataError::Mcap { path: part.clone(), why: e.to_string() };
        let writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("grip-data ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(chunk_size.max(1)))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let mut out = Channels { writer, sequence: 0 };
        let ids = ChannelIds {
            odometry: out.channel::<Odometry>(topic::ODOMETRY).map_err(mcap_err)?,
            command: out.channel::<Twist>(topic::COMMAND).map_err(mcap_err)?,
            terrain: out.channel::<TerrainLabel>(topic::TERRAIN).map_err(mcap_err)?,
            transition: out.channel::<Transition>(topic::TRANSITION).map_err(mcap_err)?,
        };
        Ok(Recorder { path: path.to_owned(), part, robot: robot.to_owned(), out, ids, counts: RecordCounts::default() })
    }

    /// The dataset's final path (`PATH`).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where the recording is written until it is finished (`PATH.part`).
    pub fn part(&self) -> &Path {
        &self.part
    }

    /// The robot being recorded; messages naming another are refused.
    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// Messages written so far, per channel.
    pub fn counts(&self) -> RecordCounts {
        self.counts
    }

    fn put<M: Message>(&mut self, channel: u16, robot: &str, stamp: f64, m: &M) -> Result<(), DataError> {
        if robot != self.robot {
            return Err(DataError::invalid(
                &self.part,
                format!("a {} of robot {robot:?} in the recording of {:?}: a dataset holds one robot", M::NAME, self.robot),
            ));
        }
        self.out.put(channel, stamp, m).map_err(|e| DataError::Mcap { path: self.part.clone(), why: e.to_string() })
    }

    /// Records an odometry sample (the dataset keeps them in this order).
    pub fn record_odometry(&mut self, o: &Odometry) -> Result<(), DataError> {
        self.put(self.ids.odometry, &o.robot, o.stamp, o)?;
        self.counts.odometry += 1;
        Ok(())
    }

    /// Records an applied command.
    pub fn record_command(&mut self, c: &Twist) -> Result<(), DataError> {
        self.put(self.ids.command, &c.robot, c.stamp, c)?;
        self.counts.commands += 1;
        Ok(())
    }

    /// Records a terrain label (it holds from its stamp until the next).
    pub fn record_label(&mut self, l: &TerrainLabel) -> Result<(), DataError> {
        self.put(self.ids.terrain, &l.robot, l.stamp, l)?;
        self.counts.labels += 1;
        Ok(())
    }

    /// Records a transition built from the recorded streams.
    pub fn record_transition(&mut self, t: &Transition) -> Result<(), DataError> {
        self.put(self.ids.transition, &t.robot, t.stamp, t)?;
        self.counts.transitions += 1;
        Ok(())
    }

    /// Writes `meta` (its robot must be the recorded one), closes the MCAP
    /// file (last chunk, summary, footer), syncs it and renames `PATH.part`
    /// to `PATH`. Returns the file's size. On an error `PATH` is untouched
    /// and what was written stays in `PATH.part`.
    pub fn finish(self, meta: &DatasetMeta) -> Result<u64, DataError> {
        let Recorder { path, part, robot, mut out, .. } = self;
        if meta.robot != robot {
            return Err(DataError::invalid(&part, format!("metadata for robot {:?} on the recording of {robot:?}", meta.robot)));
        }
        let mcap_err = |e: mcap::McapError| DataError::Mcap { path: part.clone(), why: e.to_string() };
        let json = serde_json::to_string(meta).map_err(|e| DataError::invalid(&part, format!("metadata: {e}")))?;
        let record = mcap::records::Metadata { name: METADATA_NAME.into(), metadata: BTreeMap::from([("json".to_owned(), json)]) };
        out.writer.write_metadata(&record).map_err(mcap_err)?;
        out.writer.finish().map_err(mcap_err)?;
        let file = out.writer.into_inner().into_inner().map_err(|e| DataError::io(&part, e.into_error()))?;
        file.sync_all().map_err(|e| DataError::io(&part, e))?;
        let len = file.metadata().map(|m| m.len()).unwrap_or(0);
        drop(file);
        std::fs::rename(&part, &path).map_err(|e| DataError::io(&path, e))?;
        // The rename is durable once the folder is synced (best effort: not every platform can).
        #[cfg(unix)]
        if let Some(dir) = path.parent().map(|p| if p.as_os_str().is_empty() { Path::new(".") } else { p }) {
            let _ = File::open(dir).and_then(|d| d.sync_all());
        }
        Ok(len)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::mcap_io::tests::dataset;
    use crate::mcap_io::{read_dataset, Dataset};
    use grip_proto::SCHEMA_VERSION;

    /// Records `ds` the way a live robot produces it: odometry and commands
    /// interleaved in time, a label when the terrain changes, transitions
    /// as they complete.
    fn record(rec: &mut Recorder, ds: &Dataset) {
        let (mut c, mut l, mut t) = (0, 0, 0);
        for o in &ds.log.odometry {
            while let Some(label) = ds.log.labels.get(l).filter(|x| x.stamp <= o.stamp) {
                rec.record_label(label).unwrap();
                l += 1;
            }
            while let Some(cmd) = ds.log.commands.get(c).filter(|x| x.stamp <= o.stamp) {
                rec.record_command(cmd).unwrap();
                c += 1;
            }
            rec.record_odometry(o).unwrap();
            while let Some(tr) = ds.transitions.get(t).filter(|x| x.stamp <= o.stamp) {
                rec.record_transition(tr).unwrap();
                t += 1;
            }
        }
        for label in &ds.log.labels[l..] {
            rec.record_label(label).unwrap();
        }
        for cmd in &ds.log.commands[c..] {
            rec.record_command(cmd).unwrap();
        }
        for tr in &ds.transitions[t..] {
            rec.record_transition(tr).unwrap();
        }
    }

    #[test]
    fn a_finished_recording_reads_back_equal_in_many_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let mut ds = dataset();
        ds.meta.format = "recording".into();
        // 4 KiB chunks: a few hundred messages span many of them.
        let mut rec = Recorder::with_chunk_size(&path, "r", 4096).unwrap();
        assert_eq!(rec.part(), dir.path().join("run.mcap.part"));
        assert!(rec.part().exists() && !path.exists(), "recording goes to PATH.part until finished");
        record(&mut rec, &ds);
        let counts = rec.counts();
        let total = counts.odometry + counts.commands + counts.labels + counts.transitions;
        assert!(total >= 300, "{counts:?}");
        assert_eq!(counts.transitions, ds.transitions.len() as u64);
        let len = rec.finish(&ds.meta).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().len(), len);
        assert!(!part_path(&path).exists());
        assert_eq!(read_dataset(&path).unwrap(), ds);
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(summary.chunk_indexes.len() > 3, "{} chunks", summary.chunk_indexes.len());
        assert!(summary.chunk_indexes.iter().all(|c| c.compression == "zstd"));
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "nothing else is left behind");
    }

    #[test]
    fn another_robots_messages_and_metadata_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let ds = dataset();
        let mut rec = Recorder::create(&path, "r").unwrap();
        let mut odom = ds.log.odometry[0].clone();
        odom.robot = "other".into();
        let e = rec.record_odometry(&odom).unwrap_err().to_string();
        assert!(e.contains("one robot"), "{e}");
        let cmd = Twist { schema_version: SCHEMA_VERSION, robot: "other".into(), stamp: 0.0, linear: 0.0, angular: 0.0 };
        assert!(rec.record_command(&cmd).is_err());
        assert_eq!(rec.counts(), RecordCounts::default());
        rec.record_odometry(&ds.log.odometry[0]).unwrap();
        let meta = DatasetMeta { robot: "other".into(), ..ds.meta.clone() };
        assert!(rec.finish(&meta).is_err());
        assert!(!path.exists(), "an unfinished recording never appears as PATH");
    }

    #[test]
    fn an_unfinished_recording_stays_a_part_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let ds = dataset();
        let mut rec = Recorder::create(&path, "r").unwrap();
        record(&mut rec, &ds);
        drop(rec);
        assert!(!path.exists());
        let e = read_dataset(&part_path(&path)).unwrap_err().to_string();
        assert!(e.contains("no \"grip.dataset\" metadata"), "{e}");
        // A new recording of the same path starts over.
        let mut rec = Recorder::create(&path, "r").unwrap();
        record(&mut rec, &ds);
        rec.finish(&ds.meta).unwrap();
        assert_eq!(read_dataset(&path).unwrap(), ds);
    }

    #[test]
    fn a_recording_into_a_missing_folder_fails_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let e = Recorder::create(&dir.path().join("no/such/run.mcap"), "r").unwrap_err().to_string();
        assert!(e.contains("run.mcap.part"), "{e}");
        assert!(Recorder::create(&dir.path().join("run.mcap"), "R/*").is_err());
    }
}
