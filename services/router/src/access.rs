//! Who may do what on the fleet router: Zenoh access control built from
//! the fleet's keys (`grip_proto::Keys`), one subject per certificate
//! common name. Everything not allowed here is refused (default deny);
//! what the router sends out is not restricted, what comes in is.
//!
//! - a robot (its on-board router) publishes and serves only its own keys,
//!   asks the registry, and holds its own health/liveliness; on board, each
//!   of its services may use only the keys of its role ([`onboard_router`]);
//! - the registry alone answers registry keys;
//! - operators read state, health and the registry and send goals, but
//!   cannot publish commands, coefficients or contributions; so may the
//!   HTTP gateway (`grip-router --gateway-only`, a client of the fleet
//!   router on the operators' network), which also serves its own health.

use grip_proto::names::NameError;
use grip_proto::{check_name, Keys};
use grip_ros2::config::RosRobot;
use serde_json::{json, Value};

/// The certificate common names of the fleet's fixed roles.
pub const REGISTRY: &str = "registry";
/// Operators' common name: they read state, health and the registry and
/// send goals, but publish no commands, coefficients or contributions.
pub const OPERATOR: &str = "operator";
/// The fleet router's common name, which an on-board router sees as its
/// uplink (allowed anything on the fleet's keys); also the fleet router's
/// health service and instance.
pub const ROUTER: &str = "router";
/// The HTTP gateway's process (`grip-router --gateway-only`, on a network
/// robots do not join); also its health and liveliness instance.
pub const GATEWAY: &str = "gateway";

/// Registry processes sharing one store (etcd) run as instances
/// `registry-1` ... `registry-N` of the one `registry` identity, each with
/// its own health and liveliness keys; this many at most.
pub const MAX_REGISTRY_INSTANCES: usize = 8;

/// The instance name of the `i`-th (1-based) of several registry processes.
pub fn registry_instance(i: usize) -> String {
    format!("{REGISTRY}-{i}")
}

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
    /// query is `health/**`, which no per-robot key includes) always go
    /// out, on the fleet's keys and on `also_out` (a ROS robot's topics).
    fn build(mut self, keys: &Keys, also_out: Vec<String>) -> Value {
        let out: Vec<String> = std::iter::once(keys.fleet_all()).chain(also_out).collect();
        self.rules.push(json!({
            "id": "always-out", "messages": ALWAYS_OUT, "flows": ["egress"], "permission": "allow", "key_exprs": out,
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
        // Contributions only under its own name: the registry refuses a
        // payload naming another robot. The fleet router's health: the
        // on-board router's check that it still routes to it.
        (QUERY, vec![keys.registry_contribute(robot)?, keys.registry_match(), keys.registry_entry_all(), keys.health(ROUTER, ROUTER)?]),
        (TOKEN, vec![keys.alive_of_instance(robot)?]),
    ])
}

/// What data the fleet router sends on to one robot: its own keys (goals)
/// and the registry's replies. No other robot's traffic, so N robots do
/// not cost each of them N streams.
fn robot_egress(keys: &Keys, robot: &str) -> Result<Allowances, NameError> {
    Ok(vec![(PUT, vec![keys.robot_all(robot)?]), (REPLY, vec![keys.registry_all(), keys.health(ROUTER, ROUTER)?])])
}

/// Access control of the fleet router for these robots.
pub fn fleet_router(keys: &Keys, robots: &[String]) -> Result<Value, NameError> {
    let mut acl = Acl::new();
    for robot in robots {
        check_name("robot", robot)?;
        acl.subject(robot, robot_ingress(keys, robot)?, robot_egress(keys, robot)?);
    }
    let instances: Vec<String> = std::iter::once(REGISTRY.to_owned()).chain((1..=MAX_REGISTRY_INSTANCES).map(registry_instance)).collect();
    let mut registry_keys = vec![keys.registry_all()];
    let mut alive = Vec::new();
    for instance in &instances {
        registry_keys.push(keys.health_of_instance(instance)?);
        alive.push(keys.alive_of_instance(instance)?);
    }
    acl.subject(REGISTRY, vec![(SERVE, registry_keys), (TOKEN, alive)], vec![]);
    let (ingress, egress) = operator_rights(keys);
    acl.subject(OPERATOR, ingress, egress);
    // The gateway acts for operators, and holds its own health and token.
    let (mut ingress, egress) = operator_rights(keys);
    ingress.extend([(SERVE, vec![keys.health_of_instance(GATEWAY)?]), (TOKEN, vec![keys.alive_of_instance(GATEWAY)?])]);
    acl.subject(GATEWAY, ingress, egress);
    Ok(acl.build(keys, Vec::new()))
}

/// An operator's rights at the fleet router: send goals, see everything
/// of the fleet, ask what [`operator_reads`] names and the registry.
fn operator_rights(keys: &Keys) -> (Allowances, Allowances) {
    let ingress: Allowances = vec![
        (PUT, vec![keys.any_robot("goal")]),
        (SUBSCRIBE, vec![keys.fleet_all()]),
        (QUERY, [operator_reads(keys), vec![keys.registry_match()]].concat()),
        (WATCH_ALIVE, vec![keys.alive_all()]),
    ];
    (ingress, vec![(&["put", "reply"], vec![keys.fleet_all()])])
}

/// A service on a robot; each has a certificate of its own,
/// `<robot>-<service>` ([`onboard_identity`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnboardService {
    /// The robot (or its simulator): publishes odometry, applied commands
    /// and collisions, and takes `cmd`.
    Plant,
    /// Turns odometry and applied commands into the estimator's transitions.
    Ingest,
    /// Adapts the coefficients (RLS), publishes them, answers the robot's
    /// `state` queries, and asks the registry.
    Estimator,
    /// Plans from odometry, coefficients (or adapted weights) and goals,
    /// and publishes `cmd` and `plan`.
    Planner,
}

impl OnboardService {
    /// Every on-board service, each given a subject of its own by
    /// [`onboard_router`].
    pub const ALL: [OnboardService; 4] =
        [OnboardService::Plant, OnboardService::Ingest, OnboardService::Estimator, OnboardService::Planner];

    /// The service name in health and liveliness keys.
    pub fn name(self) -> &'static str {
        match self {
            OnboardService::Plant => "plant",
            OnboardService::Ingest => "ingest",
            OnboardService::Estimator => "estimator",
            OnboardService::Planner => "planner",
        }
    }
}

/// The certificate common name of one service on one robot.
pub fn onboard_identity(robot: &str, service: OnboardService) -> Result<String, NameError> {
    let name = format!("{robot}-{}", service.name());
    check_name("on-board identity", &name)?;
    Ok(name)
}

/// What one on-board service may send into its robot's router (ingress)
/// and what data the router may send on to it (egress): exactly the keys
/// its role uses, so a compromised service can neither command the robot
/// (unless it is the planner) nor feed the estimator (unless it is ingest).
fn onboard_role(keys: &Keys, robot: &str, service: OnboardService) -> Result<(Allowances, Allowances), NameError> {
    let health = keys.health(service.name(), robot)?;
    let mut ingress: Allowances = vec![(TOKEN, vec![keys.alive(service.name(), robot)?])];
    let egress: Allowances = match service {
        OnboardService::Plant => {
            ingress.extend([
                (PUT, vec![keys.odom(robot)?, keys.cmd_applied(robot)?, keys.collision(robot)?]),
                (SUBSCRIBE, vec![keys.cmd(robot)?]),
                (SERVE, vec![health]),
                // Lockstep runs wait for a planner's liveliness token.
                (WATCH_ALIVE, vec![keys.alive_all()]),
            ]);
            vec![(PUT, vec![keys.cmd(robot)?]), (REPLY, vec![keys.alive_all()])]
        }
        OnboardService::Ingest => {
            ingress.extend([
                (SUBSCRIBE, vec![keys.odom(robot)?, keys.cmd_applied(robot)?]),
                (PUT, vec![keys.transition(robot)?]),
                (SERVE, vec![health]),
            ]);
            vec![(PUT, vec![keys.odom(robot)?, keys.cmd_applied(robot)?])]
        }
        OnboardService::Estimator => {
            ingress.extend([
                (SUBSCRIBE, vec![keys.transition(robot)?]),
                (PUT, vec![keys.coeffs(robot)?]),
                (SERVE, vec![keys.state(robot)?, health]),
                (QUERY, vec![keys.registry_contribute(robot)?, keys.registry_match(), keys.registry_entry_all()]),
            ]);
            vec![(PUT, vec![keys.transition(robot)?]), (REPLY, vec![keys.registry_all()])]
        }
        OnboardService::Planner => {
            let inputs = vec![keys.odom(robot)?, keys.coeffs(robot)?, keys.weights(robot)?, keys.goal(robot)?];
            ingress.extend([(SUBSCRIBE, inputs.clone()), (PUT, vec![keys.cmd(robot)?, keys.plan(robot)?]), (SERVE, vec![health])]);
            vec![(PUT, inputs)]
        }
    };
    Ok((ingress, egress))
}

/// Access control of a robot's on-board router. Each [`OnboardService`]
/// may use only its role's keys (planner: `cmd`, `plan`; plant: `odom`,
/// `cmd_applied`, `collision`; ingest: `transition`; estimator: `coeffs`,
/// `state`, registry queries; each subscribing to its inputs only);
/// the robot's own certificate, which the router presents upstream, lets
/// a local tool (`grip fleet status` in the router's container) read
/// health and state; the uplink (the fleet router, whose access control
/// decides what reaches this robot) may do anything on the fleet's keys.
/// No other certificate may do anything. For a ROS 2 robot (`ros`, its
/// robots-file entry) the same roles on its ROS topics (`ros_role`);
/// those stay on board: the uplink may not carry them.
pub fn onboard_router(keys: &Keys, robot: &str, ros: Option<&RosRobot>) -> Result<Value, NameError> {
    check_name("robot", robot)?;
    let mut acl = Acl::new();
    for service in OnboardService::ALL {
        let (mut ingress, mut egress) = onboard_role(keys, robot, service)?;
        if let Some(ros) = ros {
            let (more_in, more_out) = ros_role(keys, robot, ros, service)?;
            ingress.extend(more_in);
            egress.extend(more_out);
        }
        acl.subject(&onboard_identity(robot, service)?, ingress, egress);
    }
    acl.subject(
        robot,
        vec![(QUERY, vec![keys.health_all(), keys.state(robot)?, keys.registry_entry_all()]), (WATCH_ALIVE, vec![keys.alive_all()])],
        vec![(REPLY, vec![keys.fleet_all()])],
    );
    let everything = || vec![(ALL, vec![keys.fleet_all()])];
    acl.subject(ROUTER, everything(), everything());
    let ros_out = ros.map(|r| [r.topic_keys(&ros_topics(r)), r.graph_tokens().into_iter().collect()].concat()).unwrap_or_default();
    Ok(acl.build(keys, ros_out))
}

/// Every ROS topic grip uses on a robot.
fn ros_topics(r: &RosRobot) -> Vec<&str> {
    let mut topics = vec![r.odom.as_str(), r.cmd_vel.as_str(), r.goal.as_str(), r.plan.as_str()];
    topics.extend(r.terrain.as_deref());
    topics.extend(r.cmd_applied.as_deref());
    topics
}

/// What one on-board service of a ROS 2 robot may do on the robot's ROS
/// topics (see docs/ros2.md): the plant is the robot (odometry, terrain,
/// applied command out; `cmd_vel` in), ingest reads what the robot
/// publishes and copies its odometry onto grip's `odom` for the fleet,
/// the planner reads odometry and goals and drives `cmd_vel` and `plan`.
/// With rmw_zenoh each may hold graph tokens in the robot's domain.
fn ros_role(keys: &Keys, robot: &str, ros: &RosRobot, service: OnboardService) -> Result<(Allowances, Allowances), NameError> {
    let topics = |names: &[&str]| ros.topic_keys(names);
    let (odom, cmd_vel) = (ros.odom.as_str(), ros.cmd_vel.as_str());
    let mut robot_out = vec![odom];
    robot_out.extend(ros.terrain.as_deref());
    robot_out.extend(ros.cmd_applied.as_deref());
    let mut ingress: Allowances = ros.graph_tokens().map(|t| (TOKEN, vec![t])).into_iter().collect();
    let egress: Allowances = match service {
        OnboardService::Plant => {
            ingress.extend([(PUT, topics(&robot_out)), (SUBSCRIBE, topics(&[cmd_vel]))]);
            vec![(PUT, topics(&[cmd_vel]))]
        }
        OnboardService::Ingest => {
            let mut reads = vec![odom, ros.applied().0];
            reads.extend(ros.terrain.as_deref());
            ingress.extend([(SUBSCRIBE, topics(&reads)), (PUT, vec![keys.odom(robot)?])]);
            vec![(PUT, topics(&reads))]
        }
        OnboardService::Planner => {
            let reads = topics(&[odom, &ros.goal]);
            ingress.extend([(SUBSCRIBE, reads.clone()), (PUT, topics(&[cmd_vel, &ros.plan]))]);
            vec![(PUT, reads)]
        }
        OnboardService::Estimator => return Ok((Vec::new(), Vec::new())),
    };
    Ok((ingress, egress))
}

/// The HTTP gateway's read set: what an operator may query.
pub fn operator_reads(keys: &Keys) -> Vec<String> {
    vec![keys.any_robot("state"), keys.health_all(), keys.registry_entry_all(), keys.registry_history_any()]
}

#[cfg(test)]
mod tests;
