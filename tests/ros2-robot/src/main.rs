//! A simulated ROS 2 ground robot written with hiroz, ZettaScale's native Rust ROS 2 over
//! Zenoh (rmw_zenoh compatible). grip's tests drive it to prove that grip's own rmw_zenoh code
//! interoperates with a ROS 2 client library that is not grip's.
//!
//! The robot publishes `nav_msgs/msg/Odometry`, obeys `geometry_msgs/msg/TwistStamped` (or
//! `Twist`) commands, optionally sends a `geometry_msgs/msg/PoseStamped` goal from a second node,
//! counts the `nav_msgs/msg/Path` plans it receives, and reports everything as JSON lines on
//! stdout.
//!
//! One file: a test fixture, one process whose parts (options, vehicle, graph report, bridge
//! key format) all serve the one event loop in `run` (about 245 lines); it is a workspace of its
//! own, and `humble/` builds this same file for ROS 2 Humble.

use std::collections::BTreeMap;
use std::io::Write;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use hiroz::context::{KeyExprFormat, ZContext, ZContextBuilder};
use hiroz::entity::{EndpointEntity, EndpointKind, Entity, LivelinessKE, NodeEntity, TopicKE};
use hiroz::msg::{ZDeserializer, ZMessage};
use hiroz::node::ZNode;
use hiroz::pubsub::{ZPub, ZSub};
use hiroz::qos::{QosDurability, QosHistory, QosProfile, QosReliability};
use hiroz::{Builder, MessageTypeInfo};
use hiroz_msgs::builtin_interfaces::Time;
use hiroz_msgs::geometry_msgs::{Point, Pose, PoseStamped, Quaternion, Twist, TwistStamped, Vector3};
use hiroz_msgs::nav_msgs::{Odometry, Path};
use hiroz_msgs::std_msgs::{Header, String as RosString};
use hiroz_protocol::format::rmw_zenoh::ros_type_name;
use hiroz_protocol::format::DynKeyExprFormatter;
use serde_json::{json, Value};
use tokio::signal::unix::{signal, SignalKind};

/// Internal integration step of the simulated vehicle (200 Hz).
const SIM_DT: Duration = Duration::from_millis(5);
/// A command older than this no longer drives the vehicle.
const CMD_TIMEOUT: Duration = Duration::from_millis(500);
const STATE_PERIOD: Duration = Duration::from_millis(200);
const GRAPH_PERIOD: Duration = Duration::from_secs(1);
/// Goal period before the first plan arrives, and after.
const GOAL_PERIOD_EARLY: Duration = Duration::from_secs(1);
const GOAL_PERIOD_LATE: Duration = Duration::from_secs(5);

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum CmdType {
    /// geometry_msgs/msg/TwistStamped
    #[value(name = "twist_stamped")]
    TwistStamped,
    /// geometry_msgs/msg/Twist
    #[value(name = "twist")]
    Twist,
}

/// How ROS topics map to Zenoh keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Convention {
    /// rmw_zenoh: `<domain>/<topic>/<type>/<hash>`, attachments, liveliness tokens.
    #[value(name = "rmw_zenoh")]
    RmwZenoh,
    /// zenoh-bridge-ros2dds: the topic without its leading slash (under --bridge-namespace),
    /// raw CDR without attachments: what a DDS robot behind the bridge puts on Zenoh.
    #[value(name = "bridge")]
    Bridge,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Reliability {
    #[value(name = "reliable")]
    Reliable,
    #[value(name = "best_effort")]
    BestEffort,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Durability {
    #[value(name = "volatile")]
    Volatile,
    #[value(name = "transient_local")]
    TransientLocal,
}

/// A simulated ROS 2 ground robot (unicycle with first-order lag) built on hiroz.
///
/// Connects as a Zenoh client to `--connect` (default tcp/127.0.0.1:7447), or, with `--listen`,
/// runs as a Zenoh peer listening there (and connecting to any `--connect`). Multicast scouting
/// is off either way. stdout carries one JSON object per line; errors go to stderr.
#[derive(Debug, Parser)]
#[command(name = "grip-ros2-robot", version)]
struct Args {
    /// Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable, or comma-separated).
    #[arg(long, value_delimiter = ',')]
    connect: Vec<String>,
    /// Run as a Zenoh peer listening on this endpoint instead of a client (repeatable).
    #[arg(long, value_delimiter = ',')]
    listen: Vec<String>,
    /// How long a client waits for its --connect endpoint before giving up, in ms (-1: forever).
    #[arg(long, default_value_t = 10_000, allow_negative_numbers = true)]
    connect_timeout_ms: i64,
    /// How topics map to Zenoh keys.
    #[arg(long, value_enum, default_value_t = Convention::RmwZenoh)]
    convention: Convention,
    /// The bridge's `namespace` setting, a key prefix (with --convention bridge).
    #[arg(long)]
    bridge_namespace: Option<String>,
    /// ROS domain id.
    #[arg(long, default_value_t = 0)]
    domain: u32,
    /// Node namespace, e.g. /site_a/bot1 (nested namespaces allowed; "/" for the root).
    #[arg(long, default_value = "/")]
    namespace: String,
    /// Name of the robot node.
    #[arg(long, default_value = "sim_robot")]
    node: String,
    /// Name of the node that sends the goal (same namespace), used with --goal.
    #[arg(long, default_value = "goal_sender")]
    goal_node: String,
    /// Odometry topic (relative to the namespace unless it starts with '/').
    #[arg(long, default_value = "odom")]
    odom_topic: String,
    /// Velocity command topic.
    #[arg(long, default_value = "cmd_vel")]
    cmd_topic: String,
    /// Goal topic.
    #[arg(long, default_value = "goal_pose")]
    goal_topic: String,
    /// Plan topic.
    #[arg(long, default_value = "plan")]
    plan_topic: String,
    /// Message type of the command topic.
    #[arg(long, value_enum, default_value_t = CmdType::TwistStamped)]
    cmd_type: CmdType,
    /// Reliability of the odometry publisher.
    #[arg(long, value_enum, default_value_t = Reliability::Reliable)]
    odom_reliability: Reliability,
    /// Durability of the goal publisher.
    #[arg(long, value_enum, default_value_t = Durability::Volatile)]
    goal_durability: Durability,
    /// Linear velocity gain.
    #[arg(long, default_value_t = 1.0)]
    kv: f64,
    /// Angular velocity gain.
    #[arg(long, default_value_t = 1.0)]
    kw: f64,
    /// Time constant of the first-order velocity lag, in seconds.
    #[arg(long, default_value_t = 0.2)]
    tau: f64,
    /// Start pose x,y,yaw (m, m, rad).
    #[arg(long, default_value = "0,0,0", value_parser = parse_start, allow_hyphen_values = true)]
    start: [f64; 3],
    /// Goal x,y (m) to publish as PoseStamped from the goal node.
    #[arg(long, value_parser = parse_goal, allow_hyphen_values = true)]
    goal: Option<[f64; 2]>,
    /// Odometry publication rate in Hz.
    #[arg(long, default_value_t = 50.0)]
    rate: f64,
    /// Exit by itself after this many seconds.
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
}

fn parse_floats<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!("expected {N} comma-separated numbers, got {s:?}"));
    }
    let mut out = [0.0; N];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p.parse::<f64>().map_err(|e| format!("{p:?}: {e}"))?;
        if !o.is_finite() {
            return Err(format!("{p:?} is not finite"));
        }
    }
    Ok(out)
}

fn parse_start(s: &str) -> Result<[f64; 3], String> {
    parse_floats::<3>(s)
}

fn parse_goal(s: &str) -> Result<[f64; 2], String> {
    parse_floats::<2>(s)
}

/// "/a/b/" and "a/b" become "/a/b"; "" and "/" stay the root namespace "/".
fn normalize_namespace(ns: &str) -> String {
    let trimmed = ns.trim_matches('/');
    if trimmed.is_empty() {
        "/".to_string()
    } else {
        format!("/{trimmed}")
    }
}

/// Print one JSON object as a line on stdout and flush it.
fn emit(v: &Value) {
    let mut out = std::io::stdout().lock();
    // A closed stdout (the test harness went away) is not worth a panic.
    let _ = writeln!(out, "{v}");
    let _ = out.flush();
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// What the subscribers have seen, shared with the main loop.
#[derive(Debug, Default)]
struct Inbox {
    cmds: u64,
    last_cmd: [f64; 2],
    last_cmd_at: Option<Instant>,
    paths: u64,
    path_len: usize,
    /// Samples that failed to deserialize, by topic role.
    bad_cmds: u64,
    bad_paths: u64,
}

/// Unicycle with first-order lag on both velocities.
#[derive(Debug, Clone, Copy)]
struct Vehicle {
    x: f64,
    y: f64,
    yaw: f64,
    v: f64,
    w: f64,
}

impl Vehicle {
    fn step(&mut self, u: [f64; 2], kv: f64, kw: f64, tau: f64, dt: f64) {
        // Semi-implicit Euler: the lag first, then the pose with the new velocities.
        if tau > 0.0 {
            self.v += dt * (kv * u[0] - self.v) / tau;
            self.w += dt * (kw * u[1] - self.w) / tau;
        } else {
            self.v = kv * u[0];
            self.w = kw * u[1];
        }
        self.x += dt * self.v * self.yaw.cos();
        self.y += dt * self.v * self.yaw.sin();
        self.yaw = wrap_angle(self.yaw + dt * self.w);
    }
}

fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if r <= -std::f64::consts::PI {
        r += two_pi;
    }
    r
}

fn yaw_quaternion(yaw: f64) -> Quaternion {
    Quaternion { x: 0.0, y: 0.0, z: (yaw / 2.0).sin(), w: (yaw / 2.0).cos() }
}

fn ros_time(node: &ZNode) -> Time {
    let ns = node.clock().now().as_unix_nanos();
    Time { sec: ns.div_euclid(1_000_000_000) as i32, nanosec: ns.rem_euclid(1_000_000_000) as u32 }
}

fn type_entry<T: MessageTypeInfo>() -> (String, Value) {
    (ros_type_name(T::type_name()), Value::String(T::type_hash().to_rihs_string()))
}

fn qos_profile(reliability: Reliability, durability: Durability) -> QosProfile {
    QosProfile {
        reliability: match reliability {
            Reliability::Reliable => QosReliability::Reliable,
            Reliability::BestEffort => QosReliability::BestEffort,
        },
        durability: match durability {
            Durability::Volatile => QosDurability::Volatile,
            Durability::TransientLocal => QosDurability::TransientLocal,
        },
        history: QosHistory::default(), // keep last 10
        ..Default::default()
    }
}

/// The Zenoh key expression hiroz declares a publisher or subscriber on.
fn key_of(format: &KeyExprFormat, entity: &hiroz::entity::EndpointEntity) -> Value {
    match format.topic_key_expr(entity) {
        Ok(ke) => Value::String(ke.to_string()),
        Err(e) => {
            eprintln!("grip-ros2-robot: cannot format the key of {}: {e}", entity.topic);
            Value::Null
        }
    }
}

/// The liveliness token hiroz declares for an endpoint (what the ROS graph is built from).
fn token_of(format: &KeyExprFormat, entity: &hiroz::entity::EndpointEntity) -> Value {
    let Some(node) = &entity.node else {
        return Value::Null;
    };
    match format.liveliness_key_expr(entity, &node.z_id) {
        Ok(ke) => Value::String(ke.as_str().to_string()),
        Err(e) => {
            eprintln!("grip-ros2-robot: cannot format the liveliness token of {}: {e}", entity.topic);
            Value::Null
        }
    }
}

fn endpoint_json(role: &str, entity: &Entity, own_zid: &str) -> Option<Value> {
    let Entity::Endpoint(ep) = entity else {
        return None;
    };
    let (node_name, node_ns, zid) = match &ep.node {
        Some(n) => (n.name.clone(), if n.namespace.is_empty() { "/".to_string() } else { n.namespace.clone() }, n.z_id.to_string()),
        None => (String::new(), String::new(), String::new()),
    };
    let (type_name, type_hash) = match &ep.type_info {
        Some(t) => (Value::String(ros_type_name(&t.name)), Value::String(t.hash.to_rihs_string())),
        None => (Value::Null, Value::Null),
    };
    let q = &ep.qos;
    let reliability = match q.reliability {
        hiroz_protocol::qos::QosReliability::Reliable => "reliable",
        hiroz_protocol::qos::QosReliability::BestEffort => "best_effort",
    };
    let durability = match q.durability {
        hiroz_protocol::qos::QosDurability::Volatile => "volatile",
        hiroz_protocol::qos::QosDurability::TransientLocal => "transient_local",
    };
    let (history, depth) = match q.history {
        hiroz_protocol::qos::QosHistory::KeepLast(d) => ("keep_last", Value::from(d)),
        hiroz_protocol::qos::QosHistory::KeepAll => ("keep_all", Value::Null),
    };
    let kind = match ep.kind {
        EndpointKind::Publisher => "publisher",
        EndpointKind::Subscription => "subscription",
        EndpointKind::Service => "service",
        EndpointKind::Client => "client",
    };
    Some(json!({
        "role": role,
        "kind": kind,
        "topic": ep.topic,
        "node_name": node_name,
        "node_namespace": node_ns,
        "type": type_name,
        "type_hash": type_hash,
        "qos": {"reliability": reliability, "durability": durability, "history": history, "depth": depth},
        "zid": zid,
        "local": zid == own_zid,
    }))
}

/// Topic names as hiroz qualified them, for the graph queries.
#[derive(Debug)]
struct Topics {
    odom: String,
    cmd: String,
    goal: String,
    plan: String,
}

fn graph_event(ctx: &ZContext, topics: &Topics, t: f64, own_zid: &str) -> Value {
    let graph = ctx.graph();
    let queries = [
        ("cmd_publisher", EndpointKind::Publisher, &topics.cmd),
        ("odom_subscriber", EndpointKind::Subscription, &topics.odom),
        ("plan_publisher", EndpointKind::Publisher, &topics.plan),
        ("goal_subscriber", EndpointKind::Subscription, &topics.goal),
    ];
    let mut endpoints = Vec::new();
    for (role, kind, topic) in queries {
        for e in graph.get_entities_by_topic(kind, topic.as_str()) {
            if let Some(v) = endpoint_json(role, &e, own_zid) {
                endpoints.push(v);
            }
        }
    }
    let mut nodes: Vec<(String, String)> = graph.get_node_names().into_iter().map(|(name, ns)| (ns, name)).collect();
    nodes.sort();
    json!({"event": "graph", "t": t, "endpoints": endpoints, "nodes": nodes})
}

/// Receive on a hiroz subscriber until the process ends, handing each message to `f`.
/// A sample that does not deserialize is reported and skipped, never fatal.
fn spawn_receiver<T, S, F, E>(
    sub: ZSub<T, zenoh::sample::Sample, S>,
    what: &'static str,
    mut f: F,
    mut on_err: E,
) -> tokio::task::JoinHandle<()>
where
    T: ZMessage,
    S: for<'a> ZDeserializer<Input<'a> = &'a [u8], Output = T> + Send + Sync + 'static,
    F: FnMut(T) + Send + 'static,
    E: FnMut() + Send + 'static,
{
    tokio::spawn(async move {
        loop {
            match sub.async_recv().await {
                Ok(msg) => f(msg),
                Err(e) => {
                    eprintln!("grip-ros2-robot: bad {what} sample: {e}");
                    on_err();
                }
            }
        }
    })
}

/// zenoh-bridge-ros2dds's keys (the topic without its leading slash, under the bridge's
/// namespace if set; no domain, type or hash), written here from the bridge's documentation so
/// that grip's bridge keys are checked against a second reading of it. hiroz always declares
/// liveliness tokens; they stay rmw_zenoh's, which grip ignores on a bridge robot.
#[derive(Debug)]
struct BridgeKeys {
    namespace: Option<String>,
}

impl DynKeyExprFormatter for BridgeKeys {
    fn topic_key_expr(&self, entity: &EndpointEntity) -> zenoh::Result<TopicKE> {
        let topic = entity.topic.trim_matches('/');
        let key = match self.namespace.as_deref().map(|ns| ns.trim_matches('/')) {
            Some(ns) if !ns.is_empty() => format!("{ns}/{topic}"),
            _ => topic.to_string(),
        };
        Ok(TopicKE::new(zenoh::key_expr::KeyExpr::try_from(key)?))
    }
    fn liveliness_key_expr(&self, entity: &EndpointEntity, zid: &zenoh::session::ZenohId) -> zenoh::Result<LivelinessKE> {
        KeyExprFormat::RmwZenoh.liveliness_key_expr(entity, zid)
    }
    fn node_liveliness_key_expr(&self, entity: &NodeEntity) -> zenoh::Result<LivelinessKE> {
        KeyExprFormat::RmwZenoh.node_liveliness_key_expr(entity)
    }
    fn parse_liveliness(&self, ke: &zenoh::key_expr::KeyExpr) -> zenoh::Result<Entity> {
        KeyExprFormat::RmwZenoh.parse_liveliness(ke)
    }
    fn encode_qos(&self, qos: &hiroz_protocol::qos::QosProfile, keyless: bool) -> String {
        KeyExprFormat::RmwZenoh.encode_qos(qos, keyless)
    }
    fn decode_qos(&self, s: &str) -> zenoh::Result<(bool, hiroz_protocol::qos::QosProfile)> {
        KeyExprFormat::RmwZenoh.decode_qos(s)
    }
    fn liveliness_pattern(&self, domain_id: usize) -> String {
        KeyExprFormat::RmwZenoh.liveliness_pattern(domain_id)
    }
}

fn build_context(args: &Args) -> hiroz::Result<ZContext> {
    let mut b = ZContextBuilder::default().with_domain_id(args.domain as usize).disable_multicast_scouting();
    if args.convention == Convention::Bridge {
        b = b.keyexpr_format(KeyExprFormat::Custom(Arc::new(BridgeKeys { namespace: args.bridge_namespace.clone() })));
    }
    if args.listen.is_empty() {
        let connect = if args.connect.is_empty() { vec!["tcp/127.0.0.1:7447".to_string()] } else { args.connect.clone() };
        b = b
            .with_mode("client")
            .with_connect_endpoints(connect)
            .with_listen_endpoints(Vec::<String>::new())
            .with_json("connect/timeout_ms", args.connect_timeout_ms)
            .with_json("connect/exit_on_failure", true);
    } else {
        b = b.with_mode("peer").with_listen_endpoints(args.listen.clone()).with_connect_endpoints(args.connect.clone());
    }
    b.build()
}

fn state_json(event: &str, t: f64, veh: &Vehicle, inbox: &Inbox, odom_sent: u64, goals_sent: u64, cmd_active: bool) -> Value {
    json!({
        "event": event,
        "t": t,
        "x": veh.x,
        "y": veh.y,
        "yaw": veh.yaw,
        "v": veh.v,
        "w": veh.w,
        "cmds": inbox.cmds,
        "last_cmd": inbox.last_cmd,
        "cmd_active": cmd_active,
        "paths": inbox.paths,
        "path_len": inbox.path_len,
        "odom_sent": odom_sent,
        "goals_sent": goals_sent,
        "bad_samples": inbox.bad_cmds + inbox.bad_paths,
    })
}

async fn run(args: Args) -> hiroz::Result<&'static str> {
    if !(args.rate.is_finite() && args.rate > 0.0) {
        return Err("--rate must be a positive number".into());
    }
    if !(args.duration.is_finite() && args.duration >= 0.0) {
        return Err("--duration must be a non-negative number".into());
    }
    if !(args.tau.is_finite() && args.tau >= 0.0) {
        return Err("--tau must be a non-negative number".into());
    }
    let namespace = normalize_namespace(&args.namespace);
    let ctx = build_context(&args)?;

    let robot = ctx.create_node(&args.node).with_namespace(&namespace).with_type_description_service().build()?;
    let zid = robot.session().zid().to_string();
    let format = robot.keyexpr_format();
    let inbox = Arc::new(Mutex::new(Inbox::default()));
    let mut receivers = Vec::new();

    // The bridge carries raw CDR: no attachments there.
    let attachments = args.convention == Convention::RmwZenoh;
    let odom_pub: ZPub<Odometry, <Odometry as ZMessage>::Serdes> = robot
        .create_pub::<Odometry>(&args.odom_topic)
        .with_qos(qos_profile(args.odom_reliability, Durability::Volatile))
        .with_attachment(attachments)
        .build()?;

    // The command subscriber: either message type, both reduced to (linear.x, angular.z).
    let cmd_qos = qos_profile(Reliability::Reliable, Durability::Volatile);
    let on_cmd = {
        let inbox = inbox.clone();
        move |u: [f64; 2]| {
            let mut i = lock(&inbox);
            i.cmds += 1;
            i.last_cmd = u;
            i.last_cmd_at = Some(Instant::now());
        }
    };
    let on_bad_cmd = {
        let inbox = inbox.clone();
        move || lock(&inbox).bad_cmds += 1
    };
    let cmd_entity = match args.cmd_type {
        CmdType::TwistStamped => {
            let sub = robot.create_sub::<TwistStamped>(&args.cmd_topic).with_qos(cmd_qos).build()?;
            let entity = sub.entity().clone();
            receivers.push(spawn_receiver(
                sub,
                "TwistStamped",
                move |m: TwistStamped| on_cmd([m.twist.linear.x, m.twist.angular.z]),
                on_bad_cmd,
            ));
            entity
        }
        CmdType::Twist => {
            let sub = robot.create_sub::<Twist>(&args.cmd_topic).with_qos(cmd_qos).build()?;
            let entity = sub.entity().clone();
            receivers.push(spawn_receiver(sub, "Twist", move |m: Twist| on_cmd([m.linear.x, m.angular.z]), on_bad_cmd));
            entity
        }
    };

    let plan_sub = robot.create_sub::<Path>(&args.plan_topic).with_qos(qos_profile(Reliability::Reliable, Durability::Volatile)).build()?;
    let plan_entity = plan_sub.entity().clone();
    {
        let inbox = inbox.clone();
        let inbox_err = inbox.clone();
        receivers.push(spawn_receiver(
            plan_sub,
            "Path",
            move |p: Path| {
                let mut i = lock(&inbox);
                i.paths += 1;
                i.path_len = p.poses.len();
            },
            move || lock(&inbox_err).bad_paths += 1,
        ));
    }

    // The goal sender: a second node in the same namespace (and the same Zenoh session).
    let goal = match args.goal {
        Some(g) => {
            let node = ctx.create_node(&args.goal_node).with_namespace(&namespace).with_type_description_service().build()?;
            let publisher = node
                .create_pub::<PoseStamped>(&args.goal_topic)
                .with_qos(qos_profile(Reliability::Reliable, args.goal_durability))
                .with_attachment(attachments)
                .build()?;
            Some((node, publisher, g))
        }
        None => None,
    };

    // Qualified topic names. The goal topic is qualified against the robot node when no goal
    // node exists: same namespace, same result.
    let goal_topic = match &goal {
        Some((_, p, _)) => p.entity().topic.clone(),
        None => hiroz::topic_name::qualify_topic_name(&args.goal_topic, &namespace, &args.node).map_err(|e| e.to_string())?,
    };
    let topics =
        Topics { odom: odom_pub.entity().topic.clone(), cmd: cmd_entity.topic.clone(), goal: goal_topic, plan: plan_entity.topic.clone() };

    let types: BTreeMap<String, Value> = [
        type_entry::<Odometry>(),
        type_entry::<Twist>(),
        type_entry::<TwistStamped>(),
        type_entry::<PoseStamped>(),
        type_entry::<Path>(),
        type_entry::<RosString>(),
    ]
    .into_iter()
    .collect();
    let mut endpoints = vec![("odom", odom_pub.entity()), ("cmd", &cmd_entity), ("plan", &plan_entity)];
    if let Some((_, p, _)) = &goal {
        endpoints.push(("goal", p.entity()));
    }
    let keys: serde_json::Map<String, Value> = endpoints.iter().map(|(n, e)| (n.to_string(), key_of(&format, e))).collect();
    let mut tokens: serde_json::Map<String, Value> = endpoints.iter().map(|(n, e)| (n.to_string(), token_of(&format, e))).collect();
    let node_token = format.node_liveliness_key_expr(robot.node_entity())?;
    tokens.insert("node".into(), Value::String(node_token.as_str().to_string()));
    let mode = if args.listen.is_empty() { "client" } else { "peer" };
    emit(&json!({
        "event": "ready",
        "zid": zid,
        "mode": mode,
        "convention": match args.convention { Convention::RmwZenoh => "rmw_zenoh", Convention::Bridge => "bridge" },
        "type_hashes": hiroz::TypeHash::is_supported(),
        "domain": args.domain,
        "namespace": namespace,
        "node": args.node,
        "goal_node": goal.as_ref().map(|_| args.goal_node.clone()),
        "topics": {"odom": topics.odom, "cmd": topics.cmd, "goal": topics.goal, "plan": topics.plan},
        "cmd_type": ros_type_name(match args.cmd_type { CmdType::TwistStamped => TwistStamped::type_name(), CmdType::Twist => Twist::type_name() }),
        "types": types,
        "keys": keys,
        "liveliness": tokens,
    }));

    // Main loop.
    let start = Instant::now();
    let deadline = tokio::time::Instant::from_std(start + Duration::from_secs_f64(args.duration));
    let mut sigterm = signal(SignalKind::terminate())?;
    let mut sigint = signal(SignalKind::interrupt())?;
    let mut sim_tick = tokio::time::interval(SIM_DT);
    let mut odom_tick = tokio::time::interval(Duration::from_secs_f64(1.0 / args.rate));
    let mut state_tick = tokio::time::interval(STATE_PERIOD);
    let mut graph_tick = tokio::time::interval(GRAPH_PERIOD);
    for t in [&mut sim_tick, &mut odom_tick, &mut state_tick, &mut graph_tick] {
        t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    }
    let goal_sleep = tokio::time::sleep(Duration::ZERO);
    tokio::pin!(goal_sleep);

    let [x0, y0, yaw0] = args.start;
    let mut veh = Vehicle { x: x0, y: y0, yaw: wrap_angle(yaw0), v: 0.0, w: 0.0 };
    let mut sim_time = start; // the vehicle has been integrated up to this instant
    let mut odom_sent = 0u64;
    let mut goals_sent = 0u64;
    let mut cmd_active = false;

    let reason = loop {
        tokio::select! {
            _ = tokio::time::sleep_until(deadline) => break "duration",
            _ = sigint.recv() => break "sigint",
            _ = sigterm.recv() => break "sigterm",
            _ = sim_tick.tick() => {
                let now = Instant::now();
                let (u, active) = {
                    let i = lock(&inbox);
                    let active = i.last_cmd_at.is_some_and(|at| now.duration_since(at) <= CMD_TIMEOUT);
                    (if active { i.last_cmd } else { [0.0, 0.0] }, active)
                };
                cmd_active = active;
                // Fixed 5 ms steps, as many as real time has advanced.
                while sim_time + SIM_DT <= now {
                    veh.step(u, args.kv, args.kw, args.tau, SIM_DT.as_secs_f64());
                    sim_time += SIM_DT;
                }
            }
            _ = odom_tick.tick() => {
                let msg = Odometry {
                    header: Header { stamp: ros_time(&robot), frame_id: "odom".to_string() },
                    child_frame_id: "base_link".to_string(),
                    pose: hiroz_msgs::geometry_msgs::PoseWithCovariance {
                        pose: Pose { position: Point { x: veh.x, y: veh.y, z: 0.0 }, orientation: yaw_quaternion(veh.yaw) },
                        ..Default::default()
                    },
                    twist: hiroz_msgs::geometry_msgs::TwistWithCovariance {
                        twist: Twist { linear: Vector3 { x: veh.v, y: 0.0, z: 0.0 }, angular: Vector3 { x: 0.0, y: 0.0, z: veh.w } },
                        ..Default::default()
                    },
                };
                match odom_pub.async_publish(&msg).await {
                    Ok(()) => odom_sent += 1,
                    Err(e) => eprintln!("grip-ros2-robot: odometry publish failed: {e}"),
                }
            }
            _ = state_tick.tick() => {
                let t = start.elapsed().as_secs_f64();
                let i = lock(&inbox);
                emit(&state_json("state", t, &veh, &i, odom_sent, goals_sent, cmd_active));
            }
            _ = graph_tick.tick() => {
                emit(&graph_event(&ctx, &topics, start.elapsed().as_secs_f64(), &zid));
            }
            _ = &mut goal_sleep, if goal.is_some() => {
                if let Some((node, publisher, [gx, gy])) = &goal {
                    let msg = PoseStamped {
                        header: Header { stamp: ros_time(node), frame_id: "odom".to_string() },
                        pose: Pose { position: Point { x: *gx, y: *gy, z: 0.0 }, orientation: yaw_quaternion(0.0) },
                    };
                    match publisher.async_publish(&msg).await {
                        Ok(()) => goals_sent += 1,
                        Err(e) => eprintln!("grip-ros2-robot: goal publish failed: {e}"),
                    }
                }
                let period = if lock(&inbox).paths > 0 { GOAL_PERIOD_LATE } else { GOAL_PERIOD_EARLY };
                goal_sleep.as_mut().reset(tokio::time::Instant::now() + period);
            }
        }
    };

    let t = start.elapsed().as_secs_f64();
    {
        let i = lock(&inbox);
        let mut done = state_json("done", t, &veh, &i, odom_sent, goals_sent, cmd_active);
        done["reason"] = Value::String(reason.to_string());
        emit(&done);
    }

    // Undeclare everything (liveliness tokens go with it) before closing the session.
    for r in &receivers {
        r.abort();
    }
    for r in receivers {
        let _ = r.await;
    }
    drop(odom_pub);
    drop(goal);
    drop(robot);
    ctx.shutdown()?;
    Ok(reason)
}

fn main() {
    let args = Args::parse();
    let rt = match tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("grip-ros2-robot: cannot start the tokio runtime: {e}");
            std::process::exit(1);
        }
    };
    let result = rt.block_on(run(args));
    // The subscriber tasks loop forever; do not wait for them.
    rt.shutdown_timeout(Duration::from_millis(200));
    match result {
        Ok(_) => std::process::exit(0),
        Err(e) => {
            eprintln!("grip-ros2-robot: {e}");
            std::process::exit(1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn namespaces_are_normalized() {
        assert_eq!(normalize_namespace("/site_a/bot1"), "/site_a/bot1");
        assert_eq!(normalize_namespace("site_a/bot1/"), "/site_a/bot1");
        assert_eq!(normalize_namespace("/"), "/");
        assert_eq!(normalize_namespace(""), "/");
    }

    #[test]
    fn vehicle_converges_to_commanded_speed() {
        let mut v = Vehicle { x: 0.0, y: 0.0, yaw: 0.0, v: 0.0, w: 0.0 };
        for _ in 0..400 {
            v.step([1.0, 0.0], 1.0, 1.0, 0.2, 0.005);
        }
        // 2 s = 10 tau: v within 1e-4 of 1, x close to t - tau.
        assert!((v.v - 1.0).abs() < 1e-3, "v = {}", v.v);
        assert!((v.x - 1.8).abs() < 0.02, "x = {}", v.x);
        assert_eq!(v.y, 0.0);
    }

    #[test]
    fn angles_wrap() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn bridge_keys_are_the_topic_under_the_bridge_namespace() {
        let topic = |ns: Option<&str>, t: &str| {
            let entity = EndpointEntity {
                id: 0,
                node: None,
                kind: EndpointKind::Publisher,
                topic: t.to_string(),
                type_info: None,
                qos: Default::default(),
            };
            BridgeKeys { namespace: ns.map(str::to_string) }.topic_key_expr(&entity).unwrap().to_string()
        };
        assert_eq!(topic(None, "/site_a/bot1/odom"), "site_a/bot1/odom");
        assert_eq!(topic(Some("fleet"), "/site_a/bot1/odom"), "fleet/site_a/bot1/odom");
        assert_eq!(topic(Some("/fleet/"), "/cmd_vel"), "fleet/cmd_vel");
    }

    #[test]
    fn floats_parse() {
        assert_eq!(parse_start("1,-2,0.5"), Ok([1.0, -2.0, 0.5]));
        assert!(parse_goal("1").is_err());
        assert!(parse_goal("1,x").is_err());
    }
}
