//! Import throughput, in messages per second: a CSV folder to a `RobotLog`,
//! a ROS 2 bag (MCAP, CDR) to a `RobotLog`, a dataset file read back (zstd
//! and uncompressed chunks), and building transitions from the log.
//!
//! The log is the largest (most odometry bytes) CSV folder under
//! `$GRIP_DATA`, e.g. `GRIP_DATA=/work/shared/data`, read in place; without
//! the variable, a synthetic log of the same size as the largest one there
//! (jackal_0770/short_bags/sidewalk: 26,944 odometry rows at 100 Hz, 8,652
//! commands) is generated into a temporary folder, so `cargo bench` runs
//! anywhere. The bag and dataset files are written into a temporary folder.
//!
//! ```sh
//! GRIP_DATA=/work/shared/data cargo bench -p grip-data --bench import -- --warm-up-time 1 --measurement-time 3
//! ```
#![allow(clippy::expect_used)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use grip_data::csv_log::{self, CsvOptions};
use grip_data::mcap_io::DatasetMeta;
use grip_data::{build_transitions, read_bag, read_dataset, write_dataset, BuilderConfig, Dataset, RobotLog, Ros2Options};
use grip_ros2::cdr::{self, Ros2Odometry, Ros2Twist, Stamp};
use std::collections::BTreeMap;
use std::hint::black_box;
use std::io::Write;
use std::path::{Path, PathBuf};

const ROBOT: &str = "jackal";
const SYNTHETIC_ODOMETRY: usize = 26_944;
const SYNTHETIC_COMMANDS: usize = 8_652;

/// The folder under `root` whose `odom.csv` is the largest.
fn largest_log(root: &Path) -> Option<PathBuf> {
    let mut best: Option<(u64, PathBuf)> = None;
    let mut stack = vec![root.to_owned()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.file_name().is_some_and(|n| n == csv_log::ODOMETRY_FILE) && dir.join(csv_log::COMMAND_FILE).exists() {
                let size = entry.metadata().map_or(0, |m| m.len());
                if best.as_ref().is_none_or(|(b, _)| size > *b) {
                    best = Some((size, dir.clone()));
                }
            }
        }
    }
    best.map(|(_, dir)| dir)
}

/// A robot driving slow curves, in the paper's CSV layout (the odometry
/// follows the commands smoothly; only the sizes and rates matter here).
fn synthetic(dir: &Path) -> std::io::Result<()> {
    let mut odom = std::io::BufWriter::new(std::fs::File::create(dir.join(csv_log::ODOMETRY_FILE))?);
    writeln!(odom, "Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel")?;
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
    let dt = 0.01;
    for i in 0..SYNTHETIC_ODOMETRY {
        let t = i as f64 * dt;
        let (v, w) = (0.6 + 0.3 * (0.05 * t).sin(), 0.4 * (0.11 * t).sin());
        writeln!(odom, "{t},{t},{x},{y},{yaw},{v},{},{w}", 0.01 * w)?;
        x += v * yaw.cos() * dt;
        y += v * yaw.sin() * dt;
        yaw = grip_data::se2::wrap_angle(yaw + w * dt);
    }
    odom.flush()?;
    let mut cmd = std::io::BufWriter::new(std::fs::File::create(dir.join(csv_log::COMMAND_FILE))?);
    writeln!(cmd, "Time,linear.x,linear.y,linear.z,angular.x,angular.y,angular.z")?;
    let period = SYNTHETIC_ODOMETRY as f64 * dt / SYNTHETIC_COMMANDS as f64;
    for i in 0..SYNTHETIC_COMMANDS {
        // Held for 2 s at a time, as a teleoperator's commands are, so steps build.
        let (t, held) = (i as f64 * period, (i as f64 * period / 2.0).floor() * 2.0);
        writeln!(cmd, "{t},{},0,0,0,0,{}", 0.6 + 0.3 * (0.05 * held).sin(), 0.4 * (0.11 * held).sin())?;
    }
    cmd.flush()
}

/// The log as rosbag2 would record it: Odometry on /odom, Twist on /cmd_vel, zstd chunks.
fn write_bag(path: &Path, log: &RobotLog) -> mcap::McapResult<()> {
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .create(std::io::BufWriter::new(std::fs::File::create(path)?))?;
    let odom_schema = w.add_schema("nav_msgs/msg/Odometry", "ros2msg", b"std_msgs/Header header\n")?;
    let cmd_schema = w.add_schema("geometry_msgs/msg/Twist", "ros2msg", b"Vector3 linear\nVector3 angular\n")?;
    let odom = w.add_channel(odom_schema, "/odom", "cdr", &BTreeMap::new())?;
    let cmd = w.add_channel(cmd_schema, "/cmd_vel", "cdr", &BTreeMap::new())?;
    let nanos = |t: f64| (t.max(0.0) * 1e9) as u64;
    let mut commands = log.commands.iter().peekable();
    let mut sequence = 0;
    for o in &log.odometry {
        while let Some(c) = commands.next_if(|c| c.stamp <= o.stamp) {
            sequence += 1;
            let data = cdr::encode_twist(&Ros2Twist { linear: [c.linear, 0.0, 0.0], angular: [0.0, 0.0, c.angular] });
            let header = mcap::records::MessageHeader { channel_id: cmd, sequence, log_time: nanos(c.stamp), publish_time: nanos(c.stamp) };
            w.write_to_known_channel(&header, &data)?;
        }
        sequence += 1;
        let m = Ros2Odometry {
            stamp: Stamp::from_seconds(o.stamp.max(0.0)),
            frame_id: "odom".into(),
            child_frame_id: "base_link".into(),
            position: [o.pose.x, o.pose.y, 0.0],
            orientation: [0.0, 0.0, (o.pose.yaw / 2.0).sin(), (o.pose.yaw / 2.0).cos()],
            pose_covariance: [0.0; 36],
            linear: [o.twist.vx, o.twist.vy, 0.0],
            angular: [0.0, 0.0, o.twist.wz],
            twist_covariance: [0.0; 36],
        };
        let header = mcap::records::MessageHeader { channel_id: odom, sequence, log_time: nanos(o.stamp), publish_time: nanos(o.stamp) };
        w.write_to_known_channel(&header, &cdr::encode_odometry(&m))?;
    }
    for c in commands {
        sequence += 1;
        let data = cdr::encode_twist(&Ros2Twist { linear: [c.linear, 0.0, 0.0], angular: [0.0, 0.0, c.angular] });
        let header = mcap::records::MessageHeader { channel_id: cmd, sequence, log_time: nanos(c.stamp), publish_time: nanos(c.stamp) };
        w.write_to_known_channel(&header, &data)?;
    }
    w.finish()?;
    Ok(())
}

fn data_root(var: &str) -> PathBuf {
    let given = PathBuf::from(var);
    if given.is_relative() && !given.exists() {
        // `cargo bench` runs in the crate folder; a path relative to the workspace root works too.
        let from_root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(&given);
        if from_root.exists() {
            return from_root;
        }
    }
    given
}

fn import(c: &mut Criterion) {
    let tmp = tempfile::tempdir().expect("temporary folder");
    let (folder, what) = match std::env::var("GRIP_DATA") {
        Ok(root) => {
            let root = data_root(&root);
            let folder =
                largest_log(&root).unwrap_or_else(|| panic!("GRIP_DATA={}: no folder with odom.csv and cmd_vel.csv", root.display()));
            let what = folder.display().to_string();
            (folder, what)
        }
        Err(_) => {
            let folder = tmp.path().join("synthetic");
            std::fs::create_dir(&folder).expect("synthetic folder");
            synthetic(&folder).expect("synthetic log");
            (folder, "synthetic (GRIP_DATA unset)".to_owned())
        }
    };
    let log = csv_log::read_folder(&folder, ROBOT, &CsvOptions::default()).expect("the log reads");
    // As `grip data import` builds recorded logs.
    let builder = BuilderConfig { tolerance: 0.05, restart_on_command_change: false, ..BuilderConfig::default() };
    let (transitions, report) = build_transitions(&log, &builder);
    let rows = (log.odometry.len() + log.commands.len()) as u64;
    eprintln!("import bench: {what}: {} odometry, {} commands, {} transitions", log.odometry.len(), log.commands.len(), transitions.len());

    let meta = DatasetMeta {
        format: "csv".into(),
        source: what.clone(),
        robot: ROBOT.into(),
        builder: builder.clone(),
        report,
        created_by: "bench".into(),
    };
    let dataset = Dataset { meta, log: log.clone(), transitions };
    let messages = rows + (dataset.log.labels.len() + dataset.transitions.len()) as u64;
    let zstd = tmp.path().join("zstd.mcap");
    let plain = tmp.path().join("plain.mcap");
    let zstd_bytes = write_dataset(&zstd, &dataset, true).expect("dataset writes");
    let plain_bytes = write_dataset(&plain, &dataset, false).expect("dataset writes");
    let bag = tmp.path().join("bag.mcap");
    write_bag(&bag, &log).expect("bag writes");
    let bag_bytes = std::fs::metadata(&bag).map_or(0, |m| m.len());
    eprintln!("import bench: dataset {zstd_bytes} B (zstd), {plain_bytes} B (plain); ROS 2 bag {bag_bytes} B (zstd)");
    assert_eq!(read_bag(&bag, ROBOT, &Ros2Options::default()).expect("bag reads").odometry.len(), log.odometry.len());

    let mut g = c.benchmark_group("import");
    g.throughput(Throughput::Elements(rows));
    g.bench_function("csv_folder", |b| b.iter(|| black_box(csv_log::read_folder(&folder, ROBOT, &CsvOptions::default()).expect("reads"))));
    g.bench_function("ros2_bag", |b| b.iter(|| black_box(read_bag(&bag, ROBOT, &Ros2Options::default()).expect("reads"))));
    g.bench_function("build_transitions", |b| b.iter(|| black_box(build_transitions(&log, &builder))));
    g.throughput(Throughput::Elements(messages));
    g.bench_function("dataset_read_zstd", |b| b.iter(|| black_box(read_dataset(&zstd).expect("reads"))));
    g.bench_function("dataset_read_plain", |b| b.iter(|| black_box(read_dataset(&plain).expect("reads"))));
    g.finish();
}

criterion_group!(benches, import);
criterion_main!(benches);
