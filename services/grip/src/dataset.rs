//! `grip data import | info`: robot logs into MCAP datasets, and what a
//! dataset holds.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use grip_data::csv_log::{self, CsvOptions};
use grip_data::plant_log::{self, RecordingOptions};
use grip_data::ros2::{self, Ros2Options};
use grip_data::{build_transitions, BuilderConfig, Dataset, DatasetMeta, RobotLog};
use std::path::{Path, PathBuf};

/// `grip data`: import a robot log, or describe datasets.
#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Import a robot log (the seed paper's CSV folder, a ROS 2 bag in MCAP,
    /// or a plant's MCAP recording) into a grip dataset: raw streams plus
    /// transitions at dt.
    Import(Box<ImportArgs>),
    /// Duration, rates, gaps, dropped samples, and speed and yaw-rate
    /// ranges per terrain, warts included.
    Info(InfoArgs),
}

/// What `grip data import` reads (`--format`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// A folder with odom.csv is CSV; a .mcap file with a JSON grip.Odometry /odom channel is a
    /// recording; any other .mcap file, or a rosbag2 folder, is a ROS 2 bag.
    Auto,
    /// The seed paper's CSV folder: odom.csv and cmd_vel.csv, triggers.csv optional.
    Csv,
    /// A ROS 2 bag: a .mcap file, or a rosbag2 folder holding one.
    Ros2,
    /// A plant's MCAP recording (JSON /odom, /cmd_applied, /terrain; also `ingest --record` output).
    Recording,
}

/// Arguments of `grip data import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// A folder with odom.csv and cmd_vel.csv (triggers.csv optional), a ROS 2 bag (.mcap), or a plant recording (.mcap).
    pub source: PathBuf,
    /// Dataset file to write (.mcap); written whole or not at all.
    #[arg(long, short)]
    pub out: PathBuf,
    /// The source's format; auto tells them apart by what the source holds.
    #[arg(long, value_enum, default_value = "auto")]
    pub format: Format,
    /// Robot name in the dataset's messages [default: `robot`; a recording's own robot].
    #[arg(long)]
    pub robot: Option<String>,
    /// Terrain label of the whole log [default: the folder or file name; a
    /// recording's grip.recording terrain]. Ignored when triggers.csv, or a
    /// recording's /terrain, labels the log.
    #[arg(long)]
    pub terrain: Option<String>,
    /// Terrain before the first switch in triggers.csv.
    #[arg(long)]
    pub initial_terrain: Option<String>,
    /// Rename a trigger scene, e.g. `--rename scene_1=ice` (repeatable).
    #[arg(long, value_name = "FROM=TO", value_parser = parse_rename)]
    pub rename: Vec<(String, String)>,
    /// The model's time step (s): transitions end at the first odometry sample this long after their start.
    #[arg(long, default_value_t = 0.1)]
    pub dt: f64,
    /// A transition may end this fraction of dt early (absorbs odometry jitter).
    #[arg(long, default_value_t = 0.05)]
    pub tolerance: f64,
    /// Odometry silences longer than this (s) cut the stream; never interpolated across.
    #[arg(long, default_value_t = 0.5)]
    pub max_gap: f64,
    /// Reported or pose-implied speed (m/s) above this is a jump and dropped:
    /// a physical limit, not tied to the recorded commands (a robot on ice
    /// spins and slides faster than it is told to).
    #[arg(long, default_value_t = BuilderConfig::default().max_speed)]
    pub max_speed: f64,
    /// Reported or pose-implied yaw rate (rad/s) above this is a jump and dropped.
    #[arg(long, default_value_t = BuilderConfig::default().max_yaw_rate)]
    pub max_yaw_rate: f64,
    /// A transition whose speed from the pose lies more than this (m/s)
    /// outside the speeds the odometry reports at its ends is a pose jump
    /// (a localisation correction or an estimator glitch) and dropped.
    #[arg(long, default_value_t = BuilderConfig::default().pose_speed_margin)]
    pub pose_speed_margin: f64,
    /// The same for the yaw rate (rad/s).
    #[arg(long, default_value_t = BuilderConfig::default().pose_yaw_margin)]
    pub pose_yaw_margin: f64,
    /// A command older than this (s) is not held (the robot was not being driven).
    #[arg(long, default_value_t = 1.0)]
    pub max_command_age: f64,
    /// ROS 2 bag: odometry topic [default: the one nav_msgs/msg/Odometry channel].
    #[arg(long)]
    pub odom_topic: Option<String>,
    /// ROS 2 bag: command topic [default: the one geometry_msgs Twist or TwistStamped channel].
    #[arg(long)]
    pub cmd_topic: Option<String>,
    /// ROS 2 bag: leave the bag's own channels out of the dataset. By default
    /// every one of them (cameras and lidar included) is copied in as
    /// recorded, so Foxglove shows them beside grip's; a topic grip's own
    /// channels use (`/odom`, `/tf`) is kept as `/bag/odom`, `/bag/tf`.
    #[arg(long)]
    pub drop_ros_channels: bool,
    /// Write uncompressed chunks (zstd is the default).
    #[arg(long)]
    pub no_compression: bool,
}

/// Arguments of `grip data info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// Dataset files (.mcap) written by `grip data import`.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Intervals longer than this (s) count as gaps.
    #[arg(long, default_value_t = 0.2)]
    pub gap: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

fn parse_rename(s: &str) -> Result<(String, String), String> {
    let (a, b) = s.split_once('=').ok_or_else(|| format!("{s:?} is not FROM=TO"))?;
    Ok((a.to_owned(), b.to_owned()))
}

fn is_mcap(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "mcap")
}

/// Reads the source and builds its transitions (nothing written).
pub fn import(a: &ImportArgs) -> Result<Dataset> {
    if let Some(robot) = &a.robot {
        grip_proto::check_name("robot", robot)?;
    }
    anyhow::ensure!(a.dt.is_finite() && a.dt > 0.0, "--dt must be positive, got {}", a.dt);
    anyhow::ensure!((0.0..1.0).contains(&a.tolerance), "--tolerance must be in [0, 1), got {}", a.tolerance);
    for (flag, v) in [
        ("--max-speed", a.max_speed),
        ("--max-yaw-rate", a.max_yaw_rate),
        ("--pose-speed-margin", a.pose_speed_margin),
        ("--pose-yaw-margin", a.pose_yaw_margin),
    ] {
        anyhow::ensure!(v.is_finite() && v > 0.0, "{flag} must be positive, got {v}");
    }
    let format = match a.format {
        Format::Auto if [csv_log::ODOMETRY_FILE, csv_log::COMMAND_FILE].iter().any(|f| a.source.join(f).is_file()) => Format::Csv,
        // A file that cannot be read as MCAP is left to the bag reader, which names what is wrong.
        Format::Auto if a.source.is_file() && is_mcap(&a.source) && plant_log::is_recording(&a.source).unwrap_or(false) => {
            Format::Recording
        }
        // A .mcap bag, or a rosbag2 folder holding one.
        Format::Auto if a.source.is_dir() || is_mcap(&a.source) => Format::Ros2,
        Format::Auto => bail!("{}: neither a folder with {} nor a .mcap file; pass --format", a.source.display(), csv_log::ODOMETRY_FILE),
        f => f,
    };
    let terrain = Some(a.terrain.clone().unwrap_or_else(|| grip_data::label_from(&a.source)));
    let robot = a.robot.as_deref().unwrap_or("robot");
    let log: RobotLog = match format {
        Format::Csv => {
            let opts = CsvOptions { terrain, initial_terrain: a.initial_terrain.clone(), rename: a.rename.clone() };
            csv_log::read_folder(&a.source, robot, &opts)?
        }
        Format::Recording => {
            // The recording's own labels, else --terrain, else its metadata's terrain.
            let opts = RecordingOptions { robot: a.robot.clone(), terrain: a.terrain.clone() };
            plant_log::read_recording(&a.source, &opts)?.log
        }
        _ => {
            let opts = Ros2Options { odometry_topic: a.odom_topic.clone(), command_topic: a.cmd_topic.clone(), terrain };
            ros2::read_bag(&a.source, robot, &opts)?
        }
    };
    let builder = BuilderConfig {
        dt: a.dt,
        tolerance: a.tolerance,
        max_gap: a.max_gap,
        max_speed: a.max_speed,
        max_yaw_rate: a.max_yaw_rate,
        pose_speed_margin: a.pose_speed_margin,
        pose_yaw_margin: a.pose_yaw_margin,
        max_command_age: a.max_command_age,
        // Hold the command in effect at a transition's start. Recorded
        // joysticks command faster than dt; a plant recording holds each
        // command for one control period and stamps it with the odometry
        // that starts the period, so at dt = the period no step spans a
        // change and restarting would change nothing, while at a dt of
        // several periods it would restart at nearly every sample.
        restart_on_command_change: false,
    };
    let (transitions, report) = build_transitions(&log, &builder);
    let meta = DatasetMeta {
        format: match format {
            Format::Csv => "csv",
            Format::Recording => plant_log::FORMAT,
            _ => "ros2",
        }
        .into(),
        source: a.source.display().to_string(),
        robot: log.robot.clone(),
        builder,
        report,
        created_by: concat!("grip ", env!("CARGO_PKG_VERSION")).into(),
    };
    Ok(Dataset { meta, log, transitions })
}

/// Runs `grip data import` (writes the dataset, prints what it holds and
/// dropped) or `grip data info` (a table, or JSON, per file).
pub fn run(c: DataCommand) -> Result<()> {
    match c {
        DataCommand::Import(a) => {
            let ds = import(&a).with_context(|| format!("importing {}", a.source.display()))?;
            anyhow::ensure!(
                !ds.transitions.is_empty(),
                "{}: no transitions could be built (see `grip data info` on a partial import)",
                a.source.display()
            );
            let (bytes, kept) = if ds.meta.format == "ros2" && !a.drop_ros_channels {
                let (bytes, kept) = grip_data::write_dataset_keeping_bag(&a.out, &ds, !a.no_compression, &a.source)?;
                (bytes, Some(kept))
            } else {
                (grip_data::write_dataset(&a.out, &ds, !a.no_compression)?, None)
            };
            let r = &ds.meta.report;
            println!(
                "wrote {} ({:.1} MB): {} odometry, {} commands, {} labels, {} transitions at dt {} s; dropped {:?}, cut {:?}",
                a.out.display(),
                bytes as f64 / 1e6,
                r.odometry,
                r.commands,
                ds.log.labels.len(),
                r.transitions,
                ds.meta.builder.dt,
                r.dropped,
                r.breaks
            );
            if let Some(kept) = kept {
                let renamed: Vec<String> =
                    kept.topics.iter().filter(|(from, to)| from != to).map(|(from, to)| format!("{from} as {to}")).collect();
                println!(
                    "kept the bag's {} channel(s), {} messages, as recorded{}",
                    kept.topics.len(),
                    kept.messages,
                    if renamed.is_empty() { String::new() } else { format!(" ({})", renamed.join(", ")) }
                );
            }
            Ok(())
        }
        DataCommand::Info(a) => {
            for (i, f) in a.files.iter().enumerate() {
                let ds = grip_data::read_dataset(f)?;
                let info = grip_data::info::info(&ds, a.gap);
                if a.json {
                    println!("{}", serde_json::to_string_pretty(&info)?);
                } else {
                    if i > 0 {
                        println!();
                    }
                    println!("== {}\n{info}", f.display());
                }
            }
            Ok(())
        }
    }
}
