//! The seed paper's CSV layout: a folder with `odom.csv`
//! (`Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel`), `cmd_vel.csv`
//! (`Time,linear.x,...,angular.z`) and, optionally, `triggers.csv`
//! (`Time,Scene`: the moment each terrain switch takes effect).
//!
//! Columns are found by header name, so extra or reordered columns are
//! fine; a missing column, text in a number field or a non-finite value is
//! an error naming the file, line and column.

use crate::error::DataError;
use crate::log::RobotLog;
use grip_proto::msg::{BodyTwist, Odometry, Pose2, TerrainLabel, Twist};
use grip_proto::SCHEMA_VERSION;
use std::path::Path;

/// Odometry of a log folder: `Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel`;
/// `Time` is the stamp (s) and the velocities are read as the body-frame twist.
pub const ODOMETRY_FILE: &str = "odom.csv";
/// Commands of a log folder: `Time,linear.x,...,angular.z`; only `Time`,
/// `linear.x` (m/s) and `angular.z` (rad/s) are read.
pub const COMMAND_FILE: &str = "cmd_vel.csv";
/// Optional terrain switches of a log folder: `Time,Scene`.
pub const TRIGGER_FILE: &str = "triggers.csv";

/// How to label a CSV log's terrain.
#[derive(Clone, Debug, Default)]
pub struct CsvOptions {
    /// Label for the whole log when it has no `triggers.csv`.
    pub terrain: Option<String>,
    /// Label before the first trigger (`triggers.csv` names switches only).
    pub initial_terrain: Option<String>,
    /// Renames of trigger scene names (`scene_1` -> `ice`).
    pub rename: Vec<(String, String)>,
}

struct Table {
    path: std::path::PathBuf,
    reader: csv::Reader<std::fs::File>,
    columns: Vec<usize>,
    names: Vec<&'static str>,
}

impl Table {
    fn open(path: &Path, names: &[&'static str]) -> Result<Table, DataError> {
        let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
        let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(file);
        let header = reader.headers().map_err(|e| csv_error(path, 1, "", &e))?.clone();
        let columns = names
            .iter()
            .map(|name| {
                header.iter().position(|h| h == *name).ok_or_else(|| DataError::Csv {
                    path: path.to_owned(),
                    line: 1,
                    column: (*name).to_owned(),
                    why: format!("missing column (the header has {:?})", header.iter().collect::<Vec<_>>()),
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Table { path: path.to_owned(), reader, columns, names: names.to_vec() })
    }

    /// Calls `row(line, cells)` for every data row; numbers only.
    fn numbers(mut self, mut row: impl FnMut(&[f64])) -> Result<(), DataError> {
        let mut record = csv::StringRecord::new();
        let mut cells = vec![0f64; self.columns.len()];
        loop {
            match self.reader.read_record(&mut record) {
                Ok(false) => return Ok(()),
                Ok(true) => {}
                Err(e) => {
                    let line = e.position().map_or(0, |p| p.line());
                    return Err(csv_error(&self.path, line, "", &e));
                }
            }
            let line = record.position().map_or(0, |p| p.line());
            for (i, &c) in self.columns.iter().enumerate() {
                let text = record.get(c).unwrap_or("");
                let bad = |why: String| DataError::Csv { path: self.path.clone(), line, column: self.names[i].to_owned(), why };
                let v: f64 = text.parse().map_err(|_| bad(format!("{text:?} is not a number")))?;
                if !v.is_finite() {
                    return Err(bad(format!("{text:?} is not finite")));
                }
                cells[i] = v;
            }
            row(&cells);
        }
    }
}

fn csv_error(path: &Path, line: u64, column: &str, e: &csv::Error) -> DataError {
    DataError::Csv { path: path.to_owned(), line, column: column.to_owned(), why: e.to_string() }
}

/// Reads a folder in the paper's layout as the log of `robot`.
pub fn read_folder(dir: &Path, robot: &str, opts: &CsvOptions) -> Result<RobotLog, DataError> {
    let mut log = RobotLog { robot: robot.to_owned(), ..Default::default() };
    let names = ["Time", "xPos", "yPos", "yaw", "xVel", "yVel", "zAngVel"];
    let mut seq = 0;
    Table::open(&dir.join(ODOMETRY_FILE), &names)?.numbers(|c| {
        log.odometry.push(Odometry {
            schema_version: SCHEMA_VERSION,
            robot: robot.to_owned(),
            seq,
            stamp: c[0],
            pose: Pose2 { x: c[1], y: c[2], yaw: c[3] },
            twist: BodyTwist { vx: c[4], vy: c[5], wz: c[6] },
            terrain: None,
        });
        seq += 1;
    })?;
    Table::open(&dir.join(COMMAND_FILE), &["Time", "linear.x", "angular.z"])?.numbers(|c| {
        log.commands.push(Twist { schema_version: SCHEMA_VERSION, robot: robot.to_owned(), stamp: c[0], linear: c[1], angular: c[2] });
    })?;
    // A whole-log label starts with the log's first message of either stream.
    let start = log.span().map(|s| s.0).into_iter().chain(log.commands.first().map(|c| c.stamp)).reduce(f64::min);
    let triggers = dir.join(TRIGGER_FILE);
    if triggers.exists() {
        log.labels = read_triggers(&triggers, robot, opts)?;
        if let (Some(first), Some(start), Some(initial)) = (log.labels.first(), start, &opts.initial_terrain) {
            let stamp = start.min(first.stamp);
            log.labels.insert(0, label(robot, stamp, initial, &triggers)?);
        }
    } else if let (Some(terrain), Some(start)) = (&opts.terrain, start) {
        log.labels.push(label(robot, start, terrain, dir)?);
    }
    if log.odometry.is_empty() {
        return Err(DataError::invalid(&dir.join(ODOMETRY_FILE), "has no data rows"));
    }
    Ok(log)
}

fn label(robot: &str, stamp: f64, terrain: &str, path: &Path) -> Result<TerrainLabel, DataError> {
    grip_proto::check_name("terrain", terrain).map_err(|e| DataError::invalid(path, e.to_string()))?;
    Ok(TerrainLabel { schema_version: SCHEMA_VERSION, robot: robot.to_owned(), stamp, terrain: terrain.to_owned() })
}

fn read_triggers(path: &Path, robot: &str, opts: &CsvOptions) -> Result<Vec<TerrainLabel>, DataError> {
    let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
    let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(file);
    let header = reader.headers().map_err(|e| csv_error(path, 1, "", &e))?.clone();
    let col = |name: &str| {
        header.iter().position(|h| h == name).ok_or_else(|| DataError::Csv {
            path: path.to_owned(),
            line: 1,
            column: name.to_owned(),
            why: "missing column".into(),
        })
    };
    let (time, scene) = (col("Time")?, col("Scene")?);
    let mut labels: Vec<TerrainLabel> = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| csv_error(path, e.position().map_or(0, |p| p.line()), "", &e))?;
        let line = record.position().map_or(0, |p| p.line());
        let text = record.get(time).unwrap_or("");
        let stamp: f64 = text.parse().ok().filter(|t: &f64| t.is_finite()).ok_or_else(|| DataError::Csv {
            path: path.to_owned(),
            line,
            column: "Time".into(),
            why: format!("{text:?} is not a number"),
        })?;
        if labels.last().is_some_and(|l| l.stamp >= stamp) {
            return Err(DataError::Csv {
                path: path.to_owned(),
                line,
                column: "Time".into(),
                why: "triggers must be in increasing time".into(),
            });
        }
        let raw = record.get(scene).unwrap_or("");
        let name = opts.rename.iter().find(|(from, _)| from == raw).map_or(raw, |(_, to)| to.as_str());
        let l = label(robot, stamp, name, path).map_err(|e| DataError::Csv {
            path: path.to_owned(),
            line,
            column: "Scene".into(),
            why: e.to_string(),
        })?;
        labels.push(l);
    }
    Ok(labels)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn folder(odom: &str, cmd: &str, triggers: Option<&str>) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(ODOMETRY_FILE), odom).unwrap();
        std::fs::write(dir.path().join(COMMAND_FILE), cmd).unwrap();
        if let Some(t) = triggers {
            std::fs::write(dir.path().join(TRIGGER_FILE), t).unwrap();
        }
        dir
    }

    const ODOM: &str = "Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel\n0.0,0.0,1,2,0.5,0.1,0,0\n0.1,0.1,1.01,2,0.5,0.1,0,0\n";
    const CMD: &str = "Time,linear.x,linear.y,linear.z,angular.x,angular.y,angular.z\n0.0,0.5,0,0,0,0,0.1\n";

    #[test]
    fn reads_the_paper_layout_with_labels() {
        let dir = folder(ODOM, CMD, Some("Time,Scene\n0.05,scene_1\n"));
        let opts =
            CsvOptions { initial_terrain: Some("pavement".into()), rename: vec![("scene_1".into(), "ice".into())], ..Default::default() };
        let log = read_folder(dir.path(), "jackal", &opts).unwrap();
        assert_eq!(log.odometry.len(), 2);
        assert_eq!(log.odometry[1].pose, Pose2 { x: 1.01, y: 2.0, yaw: 0.5 });
        assert_eq!((log.commands[0].linear, log.commands[0].angular), (0.5, 0.1));
        assert_eq!(log.terrain_at(0.0), Some("pavement"));
        assert_eq!(log.terrain_at(0.06), Some("ice"));
    }

    #[test]
    fn errors_name_file_line_and_column() {
        let missing = folder(&ODOM.replace("xVel", "vx"), CMD, None);
        let e = read_folder(missing.path(), "r", &CsvOptions::default()).unwrap_err().to_string();
        assert!(e.contains("odom.csv, line 1, column \"xVel\": missing column"), "{e}");

        let text = folder(&ODOM.replace("1.01", "abc"), CMD, None);
        let e = read_folder(text.path(), "r", &CsvOptions::default()).unwrap_err().to_string();
        assert!(e.contains("odom.csv, line 3, column \"xPos\": \"abc\" is not a number"), "{e}");

        let nan = folder(ODOM, &CMD.replace("0.5", "nan"), None);
        let e = read_folder(nan.path(), "r", &CsvOptions::default()).unwrap_err().to_string();
        assert!(e.contains("cmd_vel.csv, line 2, column \"linear.x\": \"nan\" is not finite"), "{e}");

        let short = folder(&format!("{ODOM}0.2,0.2,1\n"), CMD, None);
        let e = read_folder(short.path(), "r", &CsvOptions::default()).unwrap_err().to_string();
        assert!(e.contains("odom.csv, line 4"), "{e}");

        let bad_scene = folder(ODOM, CMD, Some("Time,Scene\n0.05,Scene One\n"));
        let e = read_folder(bad_scene.path(), "r", &CsvOptions::default()).unwrap_err().to_string();
        assert!(e.contains("triggers.csv, line 2, column \"Scene\""), "{e}");

        let none = tempfile::tempdir().unwrap();
        let e = read_folder(none.path(), "r", &CsvOptions::default()).unwrap_err().to_string();
        assert!(e.contains("odom.csv"), "{e}");
    }
}
