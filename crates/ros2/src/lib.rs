//! ROS 2 for grip, in one place: no other crate builds a ROS key or reads
//! CDR.
//!
//! - [`cdr`]: the message types grip reads and writes (`nav_msgs/Odometry`,
//!   `geometry_msgs/Twist`, `TwistStamped`, `PoseStamped`, `nav_msgs/Path`,
//!   `std_msgs/String`) in XCDR1.
//! - [`types`]: their names and RIHS01 type hashes.
//! - [`names`]: ROS names (namespaces, topics, remapping to fully qualified
//!   names) and their checks.
//! - [`convention`]: how a topic becomes a Zenoh key: rmw_zenoh (Humble's
//!   hash-less keys, or Jazzy and later) or zenoh-bridge-ros2dds.
//! - [`attachment`]: the sequence number, source time and GID rmw_zenoh
//!   puts on every sample.
//! - [`graph`]: the liveliness tokens that put grip's nodes, publishers and
//!   subscriptions into the ROS graph (`ros2 node list`, `ros2 topic info -v`).
//! - [`config`]: the ROS 2 robots file (robot name <-> namespace, topics,
//!   convention), shared by ingest and planner.
//! - [`convert`]: ROS messages <-> grip's messages, with the checks that
//!   refuse what cannot be used.
//! - [`contract`]: `proto/ros2.json`, these facts for the MuJoCo plant
//!   (Python), with examples its tests compare against.
//! - [`link`]: the Zenoh side: a node that publishes with attachments and
//!   holds its graph tokens.
//!
//! Everything but `link` (the default feature of that name) is pure: no I/O.

#![warn(missing_docs)]

pub mod attachment;
pub mod cdr;
pub mod config;
pub mod contract;
pub mod convention;
pub mod convert;
#[doc(hidden)]
pub mod fuzzing;
pub mod graph;
#[cfg(feature = "link")]
pub mod link;
pub mod names;
pub mod types;

/// Why a ROS sample was not used: `reason` is the counter's suffix
/// (`rejected.<reason>`), `detail` names the topic and the field.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{detail}")]
pub struct Refusal {
    /// Short cause, the suffix of the `rejected.<reason>` counter (`bad_cdr`,
    /// `wrong_type`, `wrong_type_hash`, `invalid_field`, `wrong_frame`, ...).
    pub reason: &'static str,
    /// Human-readable explanation naming the topic and the field; the error's `Display`.
    pub detail: String,
}

impl Refusal {
    /// A refusal counted as `reason`, explained by `detail`.
    pub fn new(reason: &'static str, detail: impl Into<String>) -> Self {
        Refusal { reason, detail: detail.into() }
    }
}
