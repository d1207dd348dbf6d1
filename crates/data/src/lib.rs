//! # grip-data: robot logs in, datasets out
//!
//! One dataset format, [MCAP](https://mcap.dev) (what Foxglove opens), with
//! four JSON channels whose schemas are the generated `proto/schemas`:
//! odometry as recorded, the applied commands, terrain labels, and the
//! transitions built from them at the model's dt, and Foxglove's
//! well-known pose, transform and path views of the odometry
//! ([`foxglove`]) for its 3D panel. Importers read the seed
//! paper's CSV layout ([`csv_log`]), ROS 2 bags ([`ros2`]) and a plant's
//! MCAP recordings ([`plant_log`]); [`info`] summarises a dataset, warts
//! included.
//!
//! No process, no logging: functions from bytes and files to values, and
//! errors that name the file, line or message, and field.

#![warn(missing_docs)]

pub mod csv_log;
pub mod error;
pub mod foxglove;
pub mod info;
pub mod log;
pub mod mcap_io;
pub mod plant_log;
pub mod record;
pub mod ros2;
pub mod se2;
pub mod transitions;

pub use error::DataError;
pub use log::{build_transitions, BuildReport, RobotLog};
pub use mcap_io::{read_dataset, write_dataset, write_dataset_keeping_bag, Dataset, DatasetMeta};
pub use plant_log::{is_recording, read_recording, Recording, RecordingOptions};
pub use ros2::{read_bag, KeptChannels, Ros2Options};
pub use transitions::{Accepted, BuilderConfig, Reject, TransitionBuilder};

/// A dataset's label from its file name: the stem, lowercase, other
/// characters than letters, digits, `-` and `_` as `_`, at most 64;
/// `unknown` when nothing is left. `grip data import` names a terrain by it
/// and the evaluations name a file by it.
pub fn label_from(path: &std::path::Path) -> String {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name: String =
        stem.to_lowercase().chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).take(64).collect();
    if name.is_empty() {
        "unknown".into()
    } else {
        name
    }
}
