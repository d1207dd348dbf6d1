//! Every key expression grip uses, built in one place.
//!
//! ```text
//! grip/<fleet>/<robot>/odom         plant -> ingest          Odometry
//! grip/<fleet>/<robot>/cmd          planner -> plant         Twist (planned command)
//! grip/<fleet>/<robot>/cmd_applied  plant -> ingest          Twist (what the wheels got)
//! grip/<fleet>/<robot>/transition   ingest -> estimator      Transition
//! grip/<fleet>/<robot>/coeffs       estimator -> planner...  CoeffEstimate
//! grip/<fleet>/<robot>/weights      adapter -> planner       AdaptedWeights (MAML baseline)
//! grip/<fleet>/<robot>/plan         planner -> operators     PlanSummary
//! grip/<fleet>/<robot>/goal         operators -> planner     Goal
//! grip/<fleet>/<robot>/state        queryable (estimator)    EstimatorState
//! grip/<fleet>/<robot>/collision    plant -> operators       Collision
//! grip/<fleet>/health/<service>/<robot-or-instance>  queryable: Health
//! grip/<fleet>/registry/entry/<model>/<terrain>      queryable: RegistryEntry
//! grip/<fleet>/registry/contribute/<robot>          query with payload: Contribution -> ContributionAck
//! grip/<fleet>/registry/match       query with payload: MatchRequest -> MatchReply
//! grip/<fleet>/registry/history/<model>/<terrain>    queryable: ContributionRecord, one reply per record
//! grip/<fleet>/alive/<service>/<instance>            liveliness tokens
//! ```
//!
//! [`catalog`] writes this table as JSON (`proto/keys.json`, checked by a
//! test) for processes outside Rust: the Python plant builds its keys from it.
//!
//! ROS 2 topics (rmw_zenoh and bridge keys) are built by `grip-ros2`, from
//! each robot's entry in the ROS 2 robots file.

use crate::names::{check_name, NameError};
use crate::ModelId;

/// Key builder for one fleet. Every name is checked once, here.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Keys {
    fleet: String,
}

/// The services that hold liveliness tokens and answer health queries.
pub const SERVICES: [&str; 7] = ["ingest", "estimator", "adapter", "registry", "planner", "plant", "router"];

/// Per-robot keys `grip/<fleet>/<robot>/<leaf>`: (leaf, message, who talks to whom).
pub const ROBOT_KEYS: [(&str, &str, &str); 10] = [
    ("odom", "Odometry", "plant -> ingest, planner"),
    ("cmd", "Twist", "planner -> plant"),
    ("cmd_applied", "Twist", "plant -> ingest"),
    ("transition", "Transition", "ingest -> estimator"),
    ("coeffs", "CoeffEstimate", "estimator -> planner, operators"),
    ("weights", "AdaptedWeights", "adapter -> planner (the MAML baseline)"),
    ("plan", "PlanSummary", "planner -> operators"),
    ("goal", "Goal", "operators -> planner"),
    ("state", "EstimatorState", "queryable: estimator"),
    ("collision", "Collision", "plant -> operators"),
];

/// The key templates as JSON, with `{fleet}`, `{robot}`, `{service}` and
/// `{instance}` as placeholders and the name rule they must satisfy.
pub fn catalog() -> serde_json::Value {
    let robot: serde_json::Map<String, serde_json::Value> = ROBOT_KEYS
        .iter()
        .map(|(leaf, message, flow)| {
            let entry = serde_json::json!({ "key": format!("grip/{{fleet}}/{{robot}}/{leaf}"), "message": message, "flow": flow });
            (leaf.to_string(), entry)
        })
        .collect();
    serde_json::json!({
        "schema_version": crate::SCHEMA_VERSION,
        "name": { "pattern": crate::names::NAME_PATTERN, "max_len": crate::names::MAX_NAME_LEN },
        "limits": { "max_payload": crate::wire::MAX_PAYLOAD, "link_rx_limit": crate::wire::LINK_RX_LIMIT },
        "robot": robot,
        "health": { "key": "grip/{fleet}/health/{service}/{instance}", "message": "Health" },
        "alive": { "key": "grip/{fleet}/alive/{service}/{instance}" },
        "services": SERVICES,
    })
}

impl Keys {
    /// A builder for the fleet `fleet`; refused unless the name passes
    /// [`check_name`].
    pub fn new(fleet: &str) -> Result<Self, NameError> {
        check_name("fleet", fleet)?;
        Ok(Keys { fleet: fleet.to_owned() })
    }

    /// The fleet name every key of this builder starts with
    /// (`grip/<fleet>/...`).
    pub fn fleet(&self) -> &str {
        &self.fleet
    }

    fn robot_key(&self, robot: &str, leaf: &str) -> Result<String, NameError> {
        check_name("robot", robot)?;
        Ok(format!("grip/{}/{robot}/{leaf}", self.fleet))
    }

    /// `grip/<fleet>/<robot>/odom`: `Odometry` from the plant; refused for an
    /// unsafe robot name, as is every per-robot key.
    pub fn odom(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "odom")
    }
    /// `grip/<fleet>/<robot>/cmd`: the planner's `Twist` command to the plant.
    pub fn cmd(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "cmd")
    }
    /// `grip/<fleet>/<robot>/cmd_applied`: the `Twist` the plant applied to the
    /// wheels (after its limits).
    pub fn cmd_applied(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "cmd_applied")
    }
    /// `grip/<fleet>/<robot>/transition`: ingest's `Transition`s, for the
    /// estimator.
    pub fn transition(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "transition")
    }
    /// `grip/<fleet>/<robot>/coeffs`: the estimator's `CoeffEstimate` after
    /// each transition.
    pub fn coeffs(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "coeffs")
    }
    /// `grip/<fleet>/<robot>/weights`: the adapter's `AdaptedWeights` (the MAML
    /// baseline).
    pub fn weights(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "weights")
    }
    /// `grip/<fleet>/<robot>/plan`: the planner's `PlanSummary`, one per
    /// iteration.
    pub fn plan(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "plan")
    }
    /// `grip/<fleet>/<robot>/goal`: the `Goal` operators send to the planner.
    pub fn goal(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "goal")
    }
    /// `grip/<fleet>/<robot>/state`: the estimator's queryable answering
    /// `EstimatorState`.
    pub fn state(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "state")
    }
    /// `grip/<fleet>/<robot>/collision`: `Collision`s reported by a plant that
    /// sees contacts.
    pub fn collision(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "collision")
    }

    /// All robots' keys of one kind, for a service hosting many robots:
    /// `grip/<fleet>/*/<leaf>`.
    pub fn any_robot(&self, leaf: &str) -> String {
        format!("grip/{}/*/{leaf}", self.fleet)
    }

    /// Every key of one robot, `grip/<fleet>/<robot>/**` (access control).
    pub fn robot_all(&self, robot: &str) -> Result<String, NameError> {
        self.robot_key(robot, "**")
    }

    /// Everything of the fleet, `grip/<fleet>/**`.
    pub fn fleet_all(&self) -> String {
        format!("grip/{}/**", self.fleet)
    }

    /// What a service hosting `robots` declares for `leaf`: that robot's
    /// own key when it hosts exactly one, else every robot's (`*`). Where
    /// access control allows a robot only its own keys (the compose
    /// fleet), a one-robot process then declares nothing wider.
    pub fn hosted(&self, robots: &[String], leaf: &str) -> Result<String, NameError> {
        match robots {
            [robot] => self.robot_key(robot, leaf),
            _ => Ok(self.any_robot(leaf)),
        }
    }

    /// The robot name in a key built by this builder, if it is one.
    pub fn robot_of<'k>(&self, key: &'k str) -> Option<&'k str> {
        let rest = key.strip_prefix("grip/")?.strip_prefix(self.fleet.as_str())?.strip_prefix('/')?;
        let (robot, _leaf) = rest.split_once('/')?;
        check_name("robot", robot).ok().map(|_| robot)
    }

    /// `grip/<fleet>/health/<service>/<instance>`: the queryable answering that
    /// instance's `Health`.
    pub fn health(&self, service: &str, instance: &str) -> Result<String, NameError> {
        check_name("service", service)?;
        check_name("instance", instance)?;
        Ok(format!("grip/{}/health/{service}/{instance}", self.fleet))
    }
    /// Every health queryable of the fleet, `grip/<fleet>/health/**`.
    pub fn health_all(&self) -> String {
        format!("grip/{}/health/**", self.fleet)
    }

    /// One instance's health under any service name, `grip/<fleet>/health/*/<instance>`.
    pub fn health_of_instance(&self, instance: &str) -> Result<String, NameError> {
        check_name("instance", instance)?;
        Ok(format!("grip/{}/health/*/{instance}", self.fleet))
    }

    /// `grip/<fleet>/alive/<service>/<instance>`: the instance's liveliness
    /// token.
    pub fn alive(&self, service: &str, instance: &str) -> Result<String, NameError> {
        check_name("service", service)?;
        check_name("instance", instance)?;
        Ok(format!("grip/{}/alive/{service}/{instance}", self.fleet))
    }
    /// Every liveliness token of the fleet, `grip/<fleet>/alive/**`.
    pub fn alive_all(&self) -> String {
        format!("grip/{}/alive/**", self.fleet)
    }

    /// One instance's liveliness token under any service name.
    pub fn alive_of_instance(&self, instance: &str) -> Result<String, NameError> {
        check_name("instance", instance)?;
        Ok(format!("grip/{}/alive/*/{instance}", self.fleet))
    }

    /// Every registry key, `grip/<fleet>/registry/**`.
    pub fn registry_all(&self) -> String {
        format!("grip/{}/registry/**", self.fleet)
    }
    /// Every entry key at any depth, `grip/<fleet>/registry/entry/**` (access control).
    pub fn registry_entry_all(&self) -> String {
        format!("grip/{}/registry/entry/**", self.fleet)
    }
    /// Every history key at any depth, `grip/<fleet>/registry/history/**`.
    pub fn registry_history_any(&self) -> String {
        format!("grip/{}/registry/history/**", self.fleet)
    }

    /// `grip/<fleet>/registry/entry/<model>/<terrain>`: the queryable answering
    /// that `RegistryEntry`.
    pub fn registry_entry(&self, model: &ModelId, terrain: &str) -> Result<String, NameError> {
        check_name("terrain", terrain)?;
        Ok(format!("grip/{}/registry/entry/{model}/{terrain}", self.fleet))
    }
    /// Every entry, or every entry of one model.
    pub fn registry_entries(&self, model: Option<&ModelId>) -> String {
        match model {
            Some(m) => format!("grip/{}/registry/entry/{m}/*", self.fleet),
            None => format!("grip/{}/registry/entry/*/*", self.fleet),
        }
    }
    /// `grip/<fleet>/registry/history/<model>/<terrain>`: that entry's
    /// `ContributionRecord`s, one reply per record.
    pub fn registry_history(&self, model: &ModelId, terrain: &str) -> Result<String, NameError> {
        check_name("terrain", terrain)?;
        Ok(format!("grip/{}/registry/history/{model}/{terrain}", self.fleet))
    }
    /// Every entry's history, `grip/<fleet>/registry/history/*/*`.
    pub fn registry_history_all(&self) -> String {
        format!("grip/{}/registry/history/*/*", self.fleet)
    }
    /// Where `robot` contributes: the key names the sender, so access
    /// control (which robot may query which key) binds identity to it, and
    /// the registry refuses a payload naming another robot.
    pub fn registry_contribute(&self, robot: &str) -> Result<String, NameError> {
        check_name("robot", robot)?;
        Ok(format!("grip/{}/registry/contribute/{robot}", self.fleet))
    }
    /// Every robot's contribute key, `grip/<fleet>/registry/contribute/*`.
    pub fn registry_contribute_all(&self) -> String {
        format!("grip/{}/registry/contribute/*", self.fleet)
    }
    /// The robot a contribute key names (None for any other key, a
    /// wildcard included).
    pub fn contributor_of<'k>(&self, key: &'k str) -> Option<&'k str> {
        let prefix = format!("grip/{}/registry/contribute/", self.fleet);
        let robot = key.strip_prefix(prefix.as_str())?;
        check_name("robot", robot).ok().map(|_| robot)
    }
    /// `grip/<fleet>/registry/match`: query with a `MatchRequest` payload,
    /// answered by a `MatchReply`.
    pub fn registry_match(&self) -> String {
        format!("grip/{}/registry/match", self.fleet)
    }

    /// (model, terrain) from a registry entry or history key.
    pub fn registry_parts<'k>(&self, key: &'k str) -> Option<(&'k str, &'k str)> {
        let prefix = format!("grip/{}/registry/", self.fleet);
        let rest = key.strip_prefix(prefix.as_str())?;
        let (_kind, rest) = rest.split_once('/')?;
        rest.split_once('/')
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn keys_are_built_and_parsed_back() {
        let k = Keys::new("demo").unwrap();
        let key = k.odom("robot-a").unwrap();
        assert_eq!(key, "grip/demo/robot-a/odom");
        assert_eq!(k.robot_of(&key), Some("robot-a"));
        assert_eq!(k.robot_of("grip/other/robot-a/odom"), None);
        assert!(k.odom("a/b").is_err());
        let m = ModelId::from_digest(&[1; 16]);
        let e = k.registry_entry(&m, "ice").unwrap();
        assert_eq!(k.registry_parts(&e), Some((m.as_str(), "ice")));
        assert!(k.registry_entry(&m, "**").is_err());
        let c = k.registry_contribute("robot-a").unwrap();
        assert_eq!(k.contributor_of(&c), Some("robot-a"));
        assert_eq!(k.contributor_of(&k.registry_contribute_all()), None, "a wildcard names no one");
        assert_eq!(k.contributor_of("grip/demo/registry/contribute/a/b"), None);
        assert!(k.registry_contribute("*").is_err());
    }

    #[test]
    fn a_one_robot_service_declares_only_that_robots_keys() {
        let k = Keys::new("demo").unwrap();
        assert_eq!(k.hosted(&["robot-a".to_owned()], "state").unwrap(), "grip/demo/robot-a/state");
        assert_eq!(k.hosted(&[], "state").unwrap(), "grip/demo/*/state");
        assert_eq!(k.hosted(&["a".to_owned(), "b".to_owned()], "odom").unwrap(), "grip/demo/*/odom");
        assert!(k.hosted(&["a/b".to_owned()], "odom").is_err());
        assert_eq!(k.robot_all("robot-a").unwrap(), "grip/demo/robot-a/**");
        assert_eq!(k.health_of_instance("robot-a").unwrap(), "grip/demo/health/*/robot-a");
    }

    #[test]
    fn the_catalog_matches_the_builders_and_is_checked_in() {
        let k = Keys::new("f").unwrap();
        let built = [
            k.odom("r"),
            k.cmd("r"),
            k.cmd_applied("r"),
            k.transition("r"),
            k.coeffs("r"),
            k.weights("r"),
            k.plan("r"),
            k.goal("r"),
            k.state("r"),
            k.collision("r"),
        ];
        assert_eq!(built.len(), ROBOT_KEYS.len());
        for ((leaf, message, _), key) in ROBOT_KEYS.iter().zip(built) {
            assert_eq!(key.unwrap(), format!("grip/f/r/{leaf}"));
            let schema = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("schemas/{message}.json"));
            assert!(schema.exists(), "{leaf}: no schema for {message}");
        }
        assert_eq!(k.health("plant", "sim").unwrap(), "grip/f/health/plant/sim");
        let mut text = serde_json::to_string_pretty(&catalog()).unwrap();
        text.push('\n');
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("keys.json");
        if std::env::var_os("GRIP_BLESS").is_some() {
            std::fs::write(&path, &text).unwrap();
        }
        let stale = std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str());
        assert!(!stale, "proto/keys.json is stale: run GRIP_BLESS=1 cargo nextest run -p grip-proto");
    }
}
