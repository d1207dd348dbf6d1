//! The ROS 2 robots file: which grip robot is which ROS 2 robot, and how
//! to reach its topics. One JSON file, read by ingest and by the planner,
//! so the two can never disagree about a robot.
//!
//! ```json
//! { "robots": [
//!     { "name": "jackal-1", "namespace": "/site_a/bot1" },
//!     { "name": "husky-2", "namespace": "/husky", "distro": "humble", "domain": 3,
//!       "topics": { "odom": "platform/odom/filtered", "cmd_vel": "platform/cmd_vel" } },
//!     { "name": "old-bot", "namespace": "/old", "convention": "bridge", "cmd_type": "twist" }
//! ] }
//! ```
//!
//! Every field but `name` and `namespace` has a default: rmw_zenoh, Jazzy,
//! domain 0, the standard topic names (`odom`, `cmd_vel`, `goal_pose`,
//! `plan`), `TwistStamped` commands (`Twist` on Humble, whose
//! diff_drive_controller takes it), frames `odom` and `base_link`. Topic
//! names are remapped here: relative ones resolve in the namespace,
//! absolute ones (`/odom`) are taken as they are. `topics.cmd_applied`
//! (none by default) names the controller's limited command
//! (`TwistStamped`), which ingest then learns from instead of `cmd_vel`.

use crate::convention::{Convention, Distro};
use crate::names;
use crate::types::{RosType, TWIST, TWIST_STAMPED};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A robot's key convention as the robots file writes it (`"convention"`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConventionName {
    /// `rmw_zenoh`: the robot runs ROS 2's Zenoh middleware (the default).
    #[default]
    RmwZenoh,
    /// `bridge`: a DDS robot behind zenoh-bridge-ros2dds (or zenoh-plugin-ros2dds).
    Bridge,
}

/// The command message a robot takes on its `cmd_vel` topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CmdType {
    /// `twist`: `geometry_msgs/msg/Twist`, the default on Humble.
    Twist,
    /// `twist_stamped`: `geometry_msgs/msg/TwistStamped`, the default from Jazzy on.
    TwistStamped,
}

impl CmdType {
    /// The ROS message type of this command.
    pub fn ros_type(self) -> &'static RosType {
        match self {
            CmdType::Twist => &TWIST,
            CmdType::TwistStamped => &TWIST_STAMPED,
        }
    }
}

fn default_topic(name: &str) -> String {
    name.to_owned()
}

/// A robot's topic names (`"topics"`): relative names resolve in the
/// robot's namespace, absolute ones (`/odom`) are taken as they are.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicNames {
    /// Odometry in (`nav_msgs/msg/Odometry`); default `odom`.
    #[serde(default = "odom_topic")]
    pub odom: String,
    /// Velocity commands: the planner publishes here, and ingest reads them
    /// unless `cmd_applied` is set; default `cmd_vel`.
    #[serde(default = "cmd_topic")]
    pub cmd_vel: String,
    /// Goal poses in (`geometry_msgs/msg/PoseStamped`, RViz's "2D Goal Pose");
    /// default `goal_pose`.
    #[serde(default = "goal_topic")]
    pub goal: String,
    /// The planner's nominal path out (`nav_msgs/msg/Path`); default `plan`.
    #[serde(default = "plan_topic")]
    pub plan: String,
    /// A `std_msgs/String` with the terrain under the robot, if it has one.
    #[serde(default)]
    pub terrain: Option<String>,
    /// What the robot's controller applied after its limits, if it says
    /// (diff_drive_controller's `~/cmd_vel_out` with
    /// `publish_limited_velocity`): ingest learns from it instead of `cmd_vel`.
    #[serde(default)]
    pub cmd_applied: Option<String>,
}

fn odom_topic() -> String {
    default_topic("odom")
}
fn cmd_topic() -> String {
    default_topic("cmd_vel")
}
fn goal_topic() -> String {
    default_topic("goal_pose")
}
fn plan_topic() -> String {
    default_topic("plan")
}
fn odom_frame() -> String {
    "odom".into()
}
fn base_frame() -> String {
    "base_link".into()
}

impl Default for TopicNames {
    fn default() -> Self {
        TopicNames { odom: odom_topic(), cmd_vel: cmd_topic(), goal: goal_topic(), plan: plan_topic(), terrain: None, cmd_applied: None }
    }
}

/// One robot as written in the file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotEntry {
    /// The grip robot name (`grip/<fleet>/<name>/...`).
    pub name: String,
    /// The robot's ROS namespace, nested allowed (`/site_a/bot1`); a missing
    /// leading `/` is added.
    pub namespace: String,
    /// How its topics become Zenoh keys; default `rmw_zenoh`.
    #[serde(default)]
    pub convention: ConventionName,
    /// rmw_zenoh only.
    #[serde(default)]
    pub distro: Distro,
    /// rmw_zenoh only: `ROS_DOMAIN_ID`.
    #[serde(default)]
    pub domain: u32,
    /// bridge only: the bridge's `namespace` setting.
    #[serde(default)]
    pub bridge_namespace: Option<String>,
    /// Topic names (remapping); the standard names by default.
    #[serde(default)]
    pub topics: TopicNames,
    /// The command message its controller takes; unset means `TwistStamped`,
    /// or `Twist` on Humble.
    #[serde(default)]
    pub cmd_type: Option<CmdType>,
    /// The frame of odometry, goals and plans.
    #[serde(default = "odom_frame")]
    pub odom_frame: String,
    /// The frame of stamped commands.
    #[serde(default = "base_frame")]
    pub base_frame: String,
}

impl RobotEntry {
    /// A robot with every default: rmw_zenoh, Jazzy, domain 0, the standard
    /// topic names and frames.
    pub fn new(name: &str, namespace: &str) -> RobotEntry {
        RobotEntry {
            name: name.to_owned(),
            namespace: namespace.to_owned(),
            convention: ConventionName::default(),
            distro: Distro::default(),
            domain: 0,
            bridge_namespace: None,
            topics: TopicNames::default(),
            cmd_type: None,
            odom_frame: odom_frame(),
            base_frame: base_frame(),
        }
    }

    /// grip's MuJoCo plant as a ROS 2 robot: in its own namespace
    /// (`robot-a` -> `/robot_a`, since ROS names take no `-`), publishing
    /// its terrain label and its command after the plant's limits as a
    /// driver stack would (`terrain`, `cmd_vel_out`).
    pub fn simulated(name: &str) -> RobotEntry {
        let mut r = RobotEntry::new(name, &format!("/{}", name.replace('-', "_")));
        r.topics.terrain = Some("terrain".into());
        r.topics.cmd_applied = Some("cmd_vel_out".into());
        r
    }
}

/// The whole robots file, `{ "robots": [...] }`, as parsed and before any check.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotsFile {
    /// Every robot; [`RobotsFile::resolve`] refuses a name given twice, and two
    /// robots of one convention on one odometry topic.
    pub robots: Vec<RobotEntry>,
}

/// One robot, checked and resolved: every topic fully qualified.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RosRobot {
    /// The grip robot name (`grip/<fleet>/<name>/...`).
    pub name: String,
    /// The normalised ROS namespace (`/` for the root).
    pub namespace: String,
    /// How its topics become Zenoh keys (with domain and distro for rmw_zenoh).
    pub convention: Convention,
    /// The ROS 2 release it runs, as configured (keys depend on it with rmw_zenoh).
    pub distro: Distro,
    /// Its `ROS_DOMAIN_ID` (rmw_zenoh), 0 to [`MAX_DOMAIN`].
    pub domain: u32,
    /// Fully qualified odometry topic.
    pub odom: String,
    /// Fully qualified command topic, where the planner publishes.
    pub cmd_vel: String,
    /// Fully qualified goal topic.
    pub goal: String,
    /// Fully qualified topic of the planner's nominal path.
    pub plan: String,
    /// Fully qualified terrain label topic (`std_msgs/msg/String`), if any.
    pub terrain: Option<String>,
    /// The controller's applied command (`TwistStamped`), where the robot publishes one.
    pub cmd_applied: Option<String>,
    /// The command type published on `cmd_vel` (the file's, else the distro's default).
    pub cmd_type: CmdType,
    /// The frame of odometry, goals and plans (default `odom`).
    pub odom_frame: String,
    /// The frame of stamped commands (default `base_link`).
    pub base_frame: String,
}

impl RosRobot {
    /// Where ingest reads the command the robot applied (`cmd_applied`,
    /// else `cmd_vel`) and the types accepted there, the expected one first
    /// (what a bridge key, which names no type, is taken to carry).
    pub fn applied(&self) -> (&str, [&'static RosType; 2]) {
        match &self.cmd_applied {
            Some(topic) => (topic, crate::convert::command_types(CmdType::TwistStamped)),
            None => (&self.cmd_vel, crate::convert::command_types(self.cmd_type)),
        }
    }

    /// The key expressions grip's ROS side uses for these topics (fully
    /// qualified), any type and hash: what access control allows.
    pub fn topic_keys(&self, topics: &[&str]) -> Vec<String> {
        topics.iter().map(|t| self.convention.subscription(t)).collect()
    }

    /// The key expression of every ROS graph token in this robot's domain
    /// (rmw_zenoh); none behind a bridge, where grip declares no tokens.
    pub fn graph_tokens(&self) -> Option<String> {
        match self.convention {
            Convention::RmwZenoh { domain, .. } => Some(crate::graph::domain_tokens(domain)),
            Convention::Bridge { .. } => None,
        }
    }
}

/// The largest `ROS_DOMAIN_ID` ROS 2 allows.
pub const MAX_DOMAIN: u32 = 232;

/// Why a robots file was not used; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("ROS 2 robots file {path}: {source}")]
    Read {
        /// The file, as given.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a robots file: bad JSON, an unknown field or variant, a wrong type.
    #[error("ROS 2 robots file {path}: {source}")]
    Parse {
        /// The file, as given.
        path: String,
        /// The JSON error, with its line and column.
        source: serde_json::Error,
    },
    /// One robot is wrong: its name, namespace, domain, a topic or frame, or a
    /// clash with another robot.
    #[error("ROS 2 robots file {path}: robot {robot:?}: {why}")]
    Robot {
        /// The file, as given.
        path: String,
        /// The robot's `name` as written.
        robot: String,
        /// What is wrong, naming the field.
        why: String,
    },
}

impl RobotEntry {
    fn resolve(&self) -> Result<RosRobot, String> {
        grip_proto::check_name("robot", &self.name).map_err(|e| e.to_string())?;
        let namespace = names::namespace(&self.namespace).map_err(|e| e.detail)?;
        let convention = match self.convention {
            ConventionName::RmwZenoh => {
                if self.domain > MAX_DOMAIN {
                    return Err(format!("domain {} is above ROS 2's largest, {MAX_DOMAIN}", self.domain));
                }
                if self.bridge_namespace.is_some() {
                    return Err("bridge_namespace is for \"convention\": \"bridge\"".into());
                }
                Convention::RmwZenoh { domain: self.domain, distro: self.distro }
            }
            ConventionName::Bridge => {
                let prefix = match &self.bridge_namespace {
                    Some(p) => {
                        Some(names::namespace(p).map_err(|e| e.detail)?.trim_start_matches('/').to_owned()).filter(|p| !p.is_empty())
                    }
                    None => None,
                };
                Convention::Bridge { prefix }
            }
        };
        let topic = |t: &str| names::resolve(&namespace, t).map_err(|e| e.detail);
        let (odom, cmd_vel, goal, plan) =
            (topic(&self.topics.odom)?, topic(&self.topics.cmd_vel)?, topic(&self.topics.goal)?, topic(&self.topics.plan)?);
        let terrain = self.topics.terrain.as_deref().map(topic).transpose()?;
        let cmd_applied = self.topics.cmd_applied.as_deref().map(topic).transpose()?;
        let all = [Some(&odom), Some(&cmd_vel), Some(&goal), Some(&plan), terrain.as_ref(), cmd_applied.as_ref()];
        for (i, a) in all.iter().enumerate() {
            if all[i + 1..].iter().any(|b| b.is_some() && b == a) {
                return Err(format!("topic {} is given twice", a.map_or("", |s| s.as_str())));
            }
        }
        for (what, frame) in [("odom_frame", &self.odom_frame), ("base_frame", &self.base_frame)] {
            if frame.is_empty() || frame.len() > crate::cdr::MAX_STRING_LEN {
                return Err(format!("{what} must be 1 to {} bytes", crate::cdr::MAX_STRING_LEN));
            }
        }
        let cmd_type = self.cmd_type.unwrap_or(if self.distro == Distro::Humble { CmdType::Twist } else { CmdType::TwistStamped });
        Ok(RosRobot {
            name: self.name.clone(),
            namespace,
            convention,
            distro: self.distro,
            domain: self.domain,
            odom,
            cmd_vel,
            goal,
            plan,
            terrain,
            cmd_applied,
            cmd_type,
            odom_frame: self.odom_frame.clone(),
            base_frame: self.base_frame.clone(),
        })
    }
}

impl RobotsFile {
    /// Checks every robot; `path` only names the file in errors.
    pub fn resolve(&self, path: &str) -> Result<Vec<RosRobot>, ConfigError> {
        let mut out: Vec<RosRobot> = Vec::new();
        for entry in &self.robots {
            let fail = |why: String| ConfigError::Robot { path: path.to_owned(), robot: entry.name.clone(), why };
            let robot = entry.resolve().map_err(fail)?;
            if out.iter().any(|r| r.name == robot.name) {
                return Err(fail("named twice".into()));
            }
            if let Some(other) = out.iter().find(|r| r.convention == robot.convention && r.odom == robot.odom) {
                return Err(fail(format!("reads the same odometry topic {} as {}", robot.odom, other.name)));
            }
            out.push(robot);
        }
        Ok(out)
    }
}

/// Reads and checks a robots file.
pub fn load(path: &Path) -> Result<Vec<RosRobot>, ConfigError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: shown.clone(), source })?;
    let file: RobotsFile = serde_json::from_str(&text).map_err(|source| ConfigError::Parse { path: shown.clone(), source })?;
    file.resolve(&shown)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn parse(json: &str) -> Result<Vec<RosRobot>, ConfigError> {
        serde_json::from_str::<RobotsFile>(json).map_err(|source| ConfigError::Parse { path: "t".into(), source })?.resolve("t")
    }

    #[test]
    fn defaults_are_the_standard_names() {
        let r = parse(r#"{"robots":[{"name":"jackal-1","namespace":"/site_a/bot1"}]}"#).unwrap().remove(0);
        assert_eq!(r.convention, Convention::RmwZenoh { domain: 0, distro: Distro::Jazzy });
        assert_eq!((r.odom.as_str(), r.cmd_vel.as_str()), ("/site_a/bot1/odom", "/site_a/bot1/cmd_vel"));
        assert_eq!((r.goal.as_str(), r.plan.as_str()), ("/site_a/bot1/goal_pose", "/site_a/bot1/plan"));
        assert_eq!(r.cmd_type, CmdType::TwistStamped);
        let h = parse(r#"{"robots":[{"name":"h","namespace":"h","distro":"humble","topics":{"odom":"/odom"}}]}"#).unwrap().remove(0);
        assert_eq!((h.cmd_type, h.odom.as_str()), (CmdType::Twist, "/odom"));
        let b = parse(r#"{"robots":[{"name":"b","namespace":"/b","convention":"bridge","bridge_namespace":"/site"}]}"#).unwrap().remove(0);
        assert_eq!(b.convention, Convention::Bridge { prefix: Some("site".into()) });
    }

    #[test]
    fn ingest_learns_from_the_controllers_applied_command_where_there_is_one() {
        let plain = parse(r#"{"robots":[{"name":"a","namespace":"/a","cmd_type":"twist"}]}"#).unwrap().remove(0);
        assert_eq!(plain.applied(), ("/a/cmd_vel", [&TWIST, &TWIST_STAMPED]));
        let limited = parse(r#"{"robots":[{"name":"a","namespace":"/a","cmd_type":"twist","topics":{"cmd_applied":"ddc/cmd_vel_out"}}]}"#)
            .unwrap()
            .remove(0);
        assert_eq!(limited.applied(), ("/a/ddc/cmd_vel_out", [&TWIST_STAMPED, &TWIST]));
        assert_eq!(limited.cmd_vel, "/a/cmd_vel", "the planner still commands cmd_vel");
        let same = parse(r#"{"robots":[{"name":"a","namespace":"/a","topics":{"cmd_applied":"cmd_vel"}}]}"#).unwrap_err();
        assert!(same.to_string().contains("given twice"), "{same}");
    }

    #[test]
    fn a_robot_made_in_code_has_the_files_defaults() {
        let written = serde_json::to_string(&RobotsFile { robots: vec![RobotEntry::new("jackal-1", "/site_a/bot1")] }).unwrap();
        assert_eq!(parse(&written).unwrap(), parse(r#"{"robots":[{"name":"jackal-1","namespace":"/site_a/bot1"}]}"#).unwrap());
    }

    #[test]
    fn mistakes_name_the_robot_and_the_field() {
        for (json, expect) in [
            (r#"{"robots":[{"name":"Bad","namespace":"/a"}]}"#, "robot"),
            (r#"{"robots":[{"name":"a","namespace":"/a//b"}]}"#, "empty token"),
            (r#"{"robots":[{"name":"a","namespace":"/a","domain":300}]}"#, "domain 300"),
            (r#"{"robots":[{"name":"a","namespace":"/a","topics":{"odom":"x","cmd_vel":"x"}}]}"#, "given twice"),
            (r#"{"robots":[{"name":"a","namespace":"/a"},{"name":"a","namespace":"/b"}]}"#, "named twice"),
            (r#"{"robots":[{"name":"a","namespace":"/a"},{"name":"b","namespace":"/a"}]}"#, "same odometry topic"),
            (r#"{"robots":[{"name":"a","namespace":"/a","nickname":"x"}]}"#, "unknown field"),
            (r#"{"robots":[{"name":"a","namespace":"/a","distro":"foxy"}]}"#, "unknown variant"),
            (r#"{"robots":[{"name":"a","namespace":"/a","bridge_namespace":"x"}]}"#, "convention"),
        ] {
            let err = parse(json).unwrap_err().to_string();
            assert!(err.contains(expect), "{json}: {err}");
        }
    }
}
