//! How a ROS 2 topic becomes a Zenoh key.
//!
//! - **rmw_zenoh** (the Zenoh middleware of ROS 2): `<domain>/<topic>/<dds
//!   type>/<type hash>`, the topic's fully qualified name without its
//!   leading `/`; the hash is `RIHS01_...` from Iron on and
//!   `TypeHashNotSupported` on Humble.
//! - **bridge** (zenoh-bridge-ros2dds, zenoh-plugin-ros2dds): the topic
//!   name without its leading `/`, under the bridge's optional namespace;
//!   raw CDR, no type in the key.

use crate::types::{RosType, NO_TYPE_HASH};
use crate::Refusal;
use serde::{Deserialize, Serialize};

/// The ROS 2 release a robot runs, which decides the type hash in its keys.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Distro {
    /// Humble: rmw_zenoh keys carry no type hash (`TypeHashNotSupported`).
    Humble,
    /// Jazzy, the default: RIHS01 type hashes, as on every later release.
    #[default]
    Jazzy,
    /// Kilted.
    Kilted,
    /// Rolling.
    Rolling,
}

impl Distro {
    /// As the robots file writes it.
    pub fn name(self) -> &'static str {
        match self {
            Distro::Humble => "humble",
            Distro::Jazzy => "jazzy",
            Distro::Kilted => "kilted",
            Distro::Rolling => "rolling",
        }
    }

    /// What goes where the type hash is: none on Humble.
    pub fn type_hash(self, ty: &RosType) -> &'static str {
        match self {
            Distro::Humble => NO_TYPE_HASH,
            _ => ty.hash,
        }
    }
}

/// A robot's key convention.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Convention {
    /// rmw_zenoh: keys `<domain>/<topic>/<dds type>/<type hash>`.
    RmwZenoh {
        /// The `ROS_DOMAIN_ID`, the first chunk of every key.
        domain: u32,
        /// The ROS 2 release, which decides the type hash in keys.
        distro: Distro,
    },
    /// `prefix` is the bridge's `namespace` setting, if any (no slashes at either end).
    Bridge {
        /// The bridge's namespace, `None` when it has none.
        prefix: Option<String>,
    },
}

impl Convention {
    /// The key a sample of type `ty` on topic `topic` (fully qualified) is put on.
    pub fn topic_key(&self, topic: &str, ty: &RosType) -> String {
        let bare = topic.trim_start_matches('/');
        match self {
            Convention::RmwZenoh { domain, distro } => format!("{domain}/{bare}/{}/{}", ty.dds_name(), distro.type_hash(ty)),
            Convention::Bridge { prefix } => bridge_key(prefix.as_deref(), bare),
        }
    }

    /// The key expression a subscriber of `topic` declares: with rmw_zenoh,
    /// any type and hash, so that a wrong one is seen and refused by name
    /// ([`Convention::check_key`]) rather than never arriving.
    pub fn subscription(&self, topic: &str) -> String {
        let bare = topic.trim_start_matches('/');
        match self {
            Convention::RmwZenoh { domain, .. } => format!("{domain}/{bare}/*/*"),
            Convention::Bridge { prefix } => bridge_key(prefix.as_deref(), bare),
        }
    }

    /// Which of `accepted` the sample on `key` (for `topic`) carries. With
    /// rmw_zenoh the key names the type and its hash; with the bridge it
    /// names neither, and the first of `accepted` is taken (the robot
    /// file's choice).
    pub fn check_key(&self, key: &str, topic: &str, accepted: &[&'static RosType]) -> Result<&'static RosType, Refusal> {
        let Convention::RmwZenoh { domain, distro } = self else {
            return accepted.first().copied().ok_or_else(|| Refusal::new("wrong_type", format!("{topic}: no type accepted")));
        };
        let prefix = format!("{domain}/{}/", topic.trim_start_matches('/'));
        let rest = key.strip_prefix(&prefix).ok_or_else(|| Refusal::new("bad_key", format!("{key} is not a key of {topic}")))?;
        let (dds, hash) = rest.split_once('/').ok_or_else(|| Refusal::new("bad_key", format!("{key}: no type hash after the type")))?;
        let wanted = accepted.iter().map(|t| t.name).collect::<Vec<_>>().join(" or ");
        let ty = accepted.iter().copied().find(|t| t.dds_name() == dds).ok_or_else(|| {
            let got = RosType::from_dds_name(dds).map_or(dds, |t| t.name);
            Refusal::new("wrong_type", format!("{topic} carries {got}; grip reads {wanted} there"))
        })?;
        let expected = distro.type_hash(ty);
        if hash != expected {
            let hint = match (hash == NO_TYPE_HASH, *distro == Distro::Humble) {
                (true, false) => " (the publisher runs Humble: set \"distro\": \"humble\" for this robot)",
                (false, true) => " (the publisher runs Iron or later: set its \"distro\")",
                _ => " (a different definition of the message)",
            };
            return Err(Refusal::new("wrong_type_hash", format!("{topic}: {} with type hash {hash}, expected {expected}{hint}", ty.name)));
        }
        Ok(ty)
    }
}

impl std::fmt::Display for Convention {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Convention::RmwZenoh { domain, distro } => write!(f, "rmw_zenoh, domain {domain}, {}", distro.name()),
            Convention::Bridge { prefix: Some(p) } => write!(f, "zenoh-bridge-ros2dds, namespace {p}"),
            Convention::Bridge { prefix: None } => write!(f, "zenoh-bridge-ros2dds"),
        }
    }
}

fn bridge_key(prefix: Option<&str>, bare_topic: &str) -> String {
    match prefix {
        Some(p) => format!("{p}/{bare_topic}"),
        None => bare_topic.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::types::*;

    const JAZZY: Convention = Convention::RmwZenoh { domain: 0, distro: Distro::Jazzy };

    #[test]
    fn keys_follow_rmw_zenoh_and_the_bridge() {
        assert_eq!(
            JAZZY.topic_key("/site_a/bot1/cmd_vel", &TWIST_STAMPED),
            "0/site_a/bot1/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
        );
        let humble = Convention::RmwZenoh { domain: 42, distro: Distro::Humble };
        assert_eq!(humble.topic_key("/odom", &ODOMETRY), "42/odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported");
        assert_eq!(Convention::Bridge { prefix: None }.topic_key("/bot1/odom", &ODOMETRY), "bot1/odom");
        assert_eq!(Convention::Bridge { prefix: Some("site_a".into()) }.topic_key("/bot1/odom", &ODOMETRY), "site_a/bot1/odom");
        assert_eq!(JAZZY.subscription("/bot1/odom"), "0/bot1/odom/*/*");
    }

    #[test]
    fn a_key_is_checked_for_type_and_hash() {
        let key = JAZZY.topic_key("/b/cmd_vel", &TWIST);
        assert_eq!(JAZZY.check_key(&key, "/b/cmd_vel", &[&TWIST_STAMPED, &TWIST]).unwrap(), &TWIST);
        let err = JAZZY.check_key(&key, "/b/cmd_vel", &[&TWIST_STAMPED]).unwrap_err();
        assert_eq!(err.reason, "wrong_type");
        assert!(err.detail.contains("carries geometry_msgs/msg/Twist"), "{err}");
        let humble_key = Convention::RmwZenoh { domain: 0, distro: Distro::Humble }.topic_key("/b/cmd_vel", &TWIST);
        let err = JAZZY.check_key(&humble_key, "/b/cmd_vel", &[&TWIST]).unwrap_err();
        assert_eq!(err.reason, "wrong_type_hash");
        assert!(err.detail.contains("runs Humble"), "{err}");
        let forged = key.replace("RIHS01_9c", "RIHS01_00");
        assert_eq!(JAZZY.check_key(&forged, "/b/cmd_vel", &[&TWIST]).unwrap_err().reason, "wrong_type_hash");
        assert_eq!(JAZZY.check_key("0/b/cmd_vel/x", "/b/cmd_vel", &[&TWIST]).unwrap_err().reason, "bad_key");
        assert_eq!(JAZZY.check_key("1/b/cmd_vel/x/y", "/b/cmd_vel", &[&TWIST]).unwrap_err().reason, "bad_key");
    }
}
