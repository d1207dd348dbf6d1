//! Who may do what on the fleet router: Zenoh access control built from
//! the fleet's keys (`grip_proto::Keys`), one subject per certificate
//! common name. Everything not allowed here is refused (default deny);
//! what the router sends out is not restricted, what comes in is.
//!
//! - a robot (its on-board router and services) publishes and serves only
//!   its own keys, asks the registry, and holds its own health/liveliness;
//! - the registry alone answers registry keys;
//! - operators read state, health and the registry and send goals, but
//!   cannot publish commands, coefficients or contributions.

use grip_proto::names::NameError;
use grip_proto::{check_name, Keys};
use serde_json::{json, Value};

/// The certificate common names of the fleet's fixed roles.
pub const REGISTRY: &str = "registry";
pub const OPERATOR: &str = "operator";
pub const ROUTER: &str = "router";

const PUT: &[&str] = &["put", "delete"];
const SUBSCRIBE: &[&str] = &["declare_subscriber"];
const SERVE: &[&str] = &["declare_queryable", "reply"];
const QUERY: &[&str] = &["query"];
const REPLY: &[&str] = &["reply"];
/// What may always be sent out: declarations and queries. They only ask;
/// every answer and every datum is checked where it comes in.
const ALWAYS_OUT: &[&str] =
    &["declare_subscriber", "declare_queryable", "liveliness_token", "liveliness_query", "declare_liveliness_subscriber", "query"];
const TOKEN: &[&str] = &["liveliness_token"];
const WATCH_ALIVE: &[&str] = &["liveliness_query", "declare_liveliness_subscriber"];
const ALL: &[&str] = &[
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
];

/// Rules and policies under construction; ids are derived from the subject.
struct Acl {
    rules: Vec<Value>,
    subjects: Vec<Value>,
    policies: Vec<Value>,
}

/// Messages and the key expressions they may carry, in one direction.
type Allowances = Vec<(&'static [&'static str], Vec<String>)>;

impl Acl {
    fn new() -> Self {
        Acl { rules: Vec::new(), subjects: Vec::new(), policies: Vec::new() }
    }

    /// One subject (a certificate common name): what it may send in, and
    /// what may be sent out to it besides declarations.
    fn subject(&mut self, name: &str, ingress: Allowances, egress: Allowances) {
        let subject = format!("cn-{name}");
        self.subjects.push(json!({ "id": subject, "cert_common_names": [name] }));
        let mut rules = vec!["always-out".to_owned()];
        for (flow, allow) in [("ingress", ingress), ("egress", egress)] {
            for (i, (messages, keys)) in allow.into_iter().enumerate() {
                let id = format!("{name}-{flow}-{i}");
                self.rules.push(json!({
                    "id": id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": keys,
                }));
                rules.push(id);
            }
        }
        self.policies.push(json!({ "rules": rules, "subjects": [subject] }));
    }

    /// Declarations (without them nothing routes) and queries (a health
    /// query is `health/**`, which no per-robot key includes) always go out.
    fn build(mut self, keys: &Keys) -> Value {
        self.rules.push(json!({
            "id": "always-out", "messages": ALWAYS_OUT, "flows": ["egress"], "permission": "allow", "key_exprs": [keys.fleet_all()],
        }));
        json!({ "enabled": true, "default_permission": "deny", "rules": self.rules, "subjects": self.subjects, "policies": self.policies })
    }
}

/// What one robot's credentials may send into the fleet router.
fn robot_ingress(keys: &Keys, robot: &str) -> Result<Allowances, NameError> {
    let own = keys.robot_all(robot)?;
    Ok(vec![
        (PUT, vec![own.clone()]),
        (SUBSCRIBE, vec![own.clone()]),
        (SERVE, vec![own, keys.health_of_instance(robot)?]),
        // Contributions only under its own name: the registry refuses a payload naming another robot.
        (QUERY, vec![keys.registry_contribute(robot)?, keys.registry_match(), keys.registry_entry_all()]),
        (TOKEN, vec![keys.alive_of_instance(robot)?]),
    ])
}

/// What data the fleet router sends on to one robot: its own keys (goals)
/// and the registry's replies. No other robot's traffic, so N robots do
/// not cost each of them N streams.
fn robot_egress(keys: &Keys, robot: &str) -> Result<Allowances, NameError> {
    Ok(vec![(PUT, vec![keys.robot_all(robot)?]), (REPLY, vec![keys.registry_all()])])
}

/// Access control of the fleet router for these robots.
pub fn fleet_router(keys: &Keys, robots: &[String]) -> Result<Value, NameError> {
    let mut acl = Acl::new();
    for robot in robots {
        check_name("robot", robot)?;
        acl.subject(robot, robot_ingress(keys, robot)?, robot_egress(keys, robot)?);
    }
    let registry_keys = vec![keys.registry_all(), keys.health_of_instance(REGISTRY)?];
    acl.subject(REGISTRY, vec![(SERVE, registry_keys), (TOKEN, vec![keys.alive_of_instance(REGISTRY)?])], vec![]);
    acl.subject(
        OPERATOR,
        vec![
            (PUT, vec![keys.any_robot("goal")]),
            (SUBSCRIBE, vec![keys.fleet_all()]),
            (QUERY, [operator_reads(keys), vec![keys.registry_match()]].concat()),
            (WATCH_ALIVE, vec![keys.alive_all()]),
        ],
        // Operators may see everything of the fleet.
        vec![(&["put", "reply"], vec![keys.fleet_all()])],
    );
    Ok(acl.build(keys))
}

/// Access control of a robot's on-board router: its own services and
/// plant (the robot's certificate) and the uplink to the fleet router may
/// do anything on the fleet's keys; no one else may.
pub fn onboard_router(keys: &Keys, robot: &str) -> Result<Value, NameError> {
    check_name("robot", robot)?;
    let mut acl = Acl::new();
    let everything = || vec![(ALL, vec![keys.fleet_all()])];
    acl.subject(robot, everything(), everything());
    acl.subject(ROUTER, everything(), everything());
    Ok(acl.build(keys))
}

/// The HTTP gateway's read set: what an operator may query.
pub fn operator_reads(keys: &Keys) -> Vec<String> {
    vec![keys.any_robot("state"), keys.health_all(), keys.registry_entry_all(), keys.registry_history_any()]
}

#[cfg(test)]
mod tests;
