//! The ROS 2 message types grip speaks: their names and their RIHS01 type
//! hashes (REP 2011: SHA-256 of the type description, from ROS 2 Iron on;
//! Humble has none). rmw_zenoh puts both into every topic key, so a wrong
//! hash is a topic nobody else is on. The values are those of the standard
//! interface packages (unchanged from Jazzy to Rolling); the ROS 2 test
//! (`tests/e2e/ros2.rs`) checks them against a ROS 2 client
//! library's own.

/// One message type.
#[derive(Debug, PartialEq, Eq)]
pub struct RosType {
    /// `package/msg/Name`, as `ros2 topic info` prints it.
    pub name: &'static str,
    /// `RIHS01_<64 hex digits>`.
    pub hash: &'static str,
}

/// What Humble's rmw_zenoh writes where the hash goes.
pub const NO_TYPE_HASH: &str = "TypeHashNotSupported";

/// `nav_msgs/msg/Odometry`: the robot's pose and twist, read by ingest and the planner.
pub const ODOMETRY: RosType =
    RosType { name: "nav_msgs/msg/Odometry", hash: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0" };
/// `geometry_msgs/msg/Twist`: an unstamped velocity command (`cmd_vel` on Humble).
pub const TWIST: RosType =
    RosType { name: "geometry_msgs/msg/Twist", hash: "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a" };
/// `geometry_msgs/msg/TwistStamped`: a velocity command with a header
/// (`cmd_vel` from Jazzy on, and a controller's applied command).
pub const TWIST_STAMPED: RosType =
    RosType { name: "geometry_msgs/msg/TwistStamped", hash: "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64" };
/// `geometry_msgs/msg/PoseStamped`: a goal pose (RViz's "2D Goal Pose").
pub const POSE_STAMPED: RosType =
    RosType { name: "geometry_msgs/msg/PoseStamped", hash: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8" };
/// `nav_msgs/msg/Path`: the planner's nominal path, published on `plan`.
pub const PATH: RosType =
    RosType { name: "nav_msgs/msg/Path", hash: "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b" };
/// `std_msgs/msg/String`: a robot's terrain label.
pub const STRING: RosType =
    RosType { name: "std_msgs/msg/String", hash: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18" };

/// Every type grip knows, for lookups by name.
pub const ALL: [&RosType; 6] = [&ODOMETRY, &TWIST, &TWIST_STAMPED, &POSE_STAMPED, &PATH, &STRING];

impl RosType {
    /// The DDS name rmw_zenoh uses in keys: `nav_msgs::msg::dds_::Odometry_`.
    pub fn dds_name(&self) -> String {
        let mut parts = self.name.rsplitn(2, '/');
        let (short, package_and_kind) = (parts.next().unwrap_or_default(), parts.next().unwrap_or_default());
        format!("{}::dds_::{short}_", package_and_kind.replace('/', "::"))
    }

    /// The type whose DDS name this is, among [`ALL`].
    pub fn from_dds_name(dds: &str) -> Option<&'static RosType> {
        ALL.into_iter().find(|t| t.dds_name() == dds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dds_names_are_rmw_zenohs() {
        assert_eq!(ODOMETRY.dds_name(), "nav_msgs::msg::dds_::Odometry_");
        assert_eq!(TWIST_STAMPED.dds_name(), "geometry_msgs::msg::dds_::TwistStamped_");
        assert_eq!(RosType::from_dds_name("std_msgs::msg::dds_::String_"), Some(&STRING));
        assert_eq!(RosType::from_dds_name("std_msgs::msg::dds_::Bool_"), None);
    }

    #[test]
    fn hashes_are_rihs01_sha256() {
        for t in ALL {
            let hex = t.hash.strip_prefix("RIHS01_").unwrap_or_default();
            assert!(hex.len() == 64 && hex.bytes().all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase()), "{}: {}", t.name, t.hash);
        }
    }
}
