//! `grip deploy render`: the docker-compose fleet for N robots, with the
//! Zenoh configuration of every process (TLS on every link, client
//! certificates, access control on the routers) and the scenario the
//! robots drive. What the files say is decided here, from the fleet's
//! keys and names; `deploy/fleet` runs it, `deploy/certs.sh` makes the
//! certificates the configurations name.
//!
//! Topology, as on real robots: each robot has an on-board router that its
//! plant, ingest, estimator and planner are clients of, on a network of its
//! own; the on-board router connects to the fleet router, where the
//! registry and operators are. Cut a robot off and its control loop keeps
//! running through its own router. The HTTP gateway is a process of its
//! own, a client of the fleet router, on an operators' network that no
//! robot joins. With `--etcd N` the registry is two
//! stateless instances over an N-node etcd cluster, on a network only they
//! and the store's nodes are on (etcd runs without TLS or auth here: the
//! network is its access control).
//!
//! One file: the compose file, every process's Zenoh configuration and the
//! access rules are rendered from one robot list and one set of
//! certificate names ([`robot_names`], [`certificate_names`]) and must
//! agree with each other; about 180 of the lines are tests that read the
//! rendered files back.

use anyhow::{bail, Context, Result};
use clap::Args;
use grip_proto::{check_name, Keys};
use grip_ros2::config::{RobotEntry, RobotsFile, RosRobot};
use grip_router::access::{self, onboard_identity, registry_instance, OnboardService, GATEWAY, OPERATOR, REGISTRY, ROUTER};
use grip_router::tls::{self, Credentials};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Where the files are inside the containers.
const TLS_DIR: &str = "/etc/grip/tls";
const ZENOH_DIR: &str = "/etc/grip/zenoh";
const SCENARIO: &str = "/etc/grip/scenario.json";
/// The ROS 2 robots' file (docs/ros2.md), mounted into their plant, ingest and planner.
const ROS2_ROBOTS: &str = "/etc/grip/ros2-robots.json";
const MODEL: &str = "/opt/grip/model";
const PORT: u16 = 7447;
const REST_PORT: u16 = 8000;
/// The HTTP gateway's bearer token, beside the certificates (deploy/fleet
/// makes it; only the gateway's and Prometheus' containers mount it).
pub const GATEWAY_TOKEN: &str = "gateway.token";
/// Where the registry keeps its database and start-up backup, on the host
/// (relative to the rendered folder) and in its container.
const REGISTRY_DATA: &str = "./data/registry";
const REGISTRY_DIR: &str = "/var/lib/grip";
/// The registry over etcd: how many registry instances share the cluster
/// (one may die; at most `access::MAX_REGISTRY_INSTANCES`), the nodes' ports, and where each keeps its data (on the
/// host, `./data/etcd-N`; etcd makes the `data` folder itself, mode 0700).
const REGISTRY_INSTANCES: usize = 2;
const MAX_ETCD_NODES: usize = 7;
const ETCD_CLIENT_PORT: u16 = 2379;
const ETCD_PEER_PORT: u16 = 2380;
const ETCD_DIR: &str = "/var/lib/etcd";
/// Laps (there and back) of the compose scenario: about half an hour, so
/// the robots still drive at the end of a 10-minute chaos run or memory
/// watch (tests/chaos.sh, deploy/planner-memory.sh).
const LAPS: usize = 30;
/// The monitoring profile's Prometheus: its files' folder in the container,
/// its port, and where it keeps its samples (lost with the container: it
/// watches the fleet, it is no archive).
const PROMETHEUS_DIR: &str = "/etc/prometheus";
const PROMETHEUS_PORT: u16 = 9090;
const PROMETHEUS_DATA: &str = "/tmp/prometheus";
/// The alert rules, hand-written beside their unit tests (alerts.test.yml).
const ALERT_RULES: &str = include_str!("../prometheus/alerts.yml");

/// Arguments of `grip deploy render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Number of robots (robot-1 ... robot-N).
    #[arg(long, default_value_t = 3, env = "ROBOTS")]
    pub robots: usize,
    /// Fleet name (the second chunk of every key).
    #[arg(long, default_value = "demo")]
    pub fleet: String,
    /// The function encoder the robots run (its id goes to the registry).
    #[arg(long, default_value = "models/sim-fe")]
    pub model: PathBuf,
    /// Output folder: docker-compose.yml, scenario.json, zenoh/*.json5.
    #[arg(long, default_value = "deploy")]
    pub out: PathBuf,
    /// Host port (on 127.0.0.1) of the fleet router, for operators.
    #[arg(long, default_value_t = 7447)]
    pub port: u16,
    /// Host port (on 127.0.0.1) of the HTTP gateway.
    #[arg(long, default_value_t = 8000)]
    pub rest_port: u16,
    /// Host port (on 127.0.0.1) of the monitoring profile's Prometheus.
    #[arg(long, default_value_t = 9090)]
    pub prometheus_port: u16,
    /// Keep the registry in an etcd cluster of this many nodes (containers
    /// etcd-1 ... etcd-N; odd, so that 3 outlive the loss of one), served
    /// by two registry instances; 0: one registry over its redb file.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub etcd: usize,
    /// The last N robots are ROS 2 robots (rmw_zenoh, Jazzy): their plant
    /// speaks nav_msgs/Odometry and geometry_msgs/TwistStamped in namespace
    /// `/robot_<i>`, and their ingest and planner read and drive those topics
    /// (ros2-robots.json); 0: every robot speaks grip's JSON.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub ros2: usize,
}

/// The rendered files, relative to the output folder.
#[derive(Debug)]
pub struct Rendered {
    /// Each file's path relative to the output folder, and its text.
    pub files: Vec<(PathBuf, String)>,
}

/// The deployment's robot names: `robot-1` ... `robot-<n>`.
pub fn robot_names(n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("robot-{i}")).collect()
}

/// The robots file of the fleet's ROS 2 robots: the last `n` of `robots`,
/// each grip's plant as a ROS 2 robot ([`RobotEntry::simulated`]).
fn ros2_robots(robots: &[String], n: usize) -> RobotsFile {
    RobotsFile { robots: robots[robots.len() - n..].iter().map(|r| RobotEntry::simulated(r)).collect() }
}

/// The certificates `deploy/certs.sh` must make for `n` robots, as
/// `name:dns,dns` (the router names are the hosts clients connect to):
/// the fleet's roles, then per robot its on-board router's and one for each
/// service on board.
pub fn certificate_names(n: usize) -> Result<Vec<String>> {
    let mut names = vec![format!("{ROUTER}:localhost"), REGISTRY.to_owned(), OPERATOR.to_owned(), GATEWAY.to_owned()];
    for r in robot_names(n) {
        names.push(format!("{r}:{r}-router"));
        for service in OnboardService::ALL {
            names.push(onboard_identity(&r, service)?);
        }
    }
    Ok(names)
}

/// The bind mounts of one identity's certificate, key and the CA
/// certificate: a container holds no other key, and never the CA's.
fn tls_mounts(name: &str) -> Vec<String> {
    let file = |f: &str| format!("./tls/{f}:{TLS_DIR}/{f}:ro");
    vec![file("ca.pem"), file(&format!("{name}.pem")), file(&format!("{name}.key"))]
}

fn creds(name: &str) -> Credentials {
    Credentials::in_dir(Path::new(TLS_DIR), name)
}

fn tls_endpoint(host: &str) -> Vec<String> {
    vec![format!("tls/{host}:{PORT}")]
}

fn json5(v: &Value) -> Result<String> {
    Ok(format!("// Rendered by `grip deploy render`; edit the renderer, not this file.\n{}\n", serde_json::to_string_pretty(v)?))
}

/// The files for `args`, with the id and time step read from the `--model`
/// checkpoint (nothing is written).
pub fn render(args: &RenderArgs) -> Result<Rendered> {
    let checkpoint =
        grip_fe::Checkpoint::load(&args.model).with_context(|| format!("--model {}: loading the checkpoint", args.model.display()))?;
    render_for(args, checkpoint.id().as_str(), checkpoint.manifest.dt)
}

/// The files for a model of this id and time step (nothing is read or written).
pub fn render_for(args: &RenderArgs, model_id: &str, dt: f64) -> Result<Rendered> {
    if args.robots == 0 || args.robots > 64 {
        bail!("--robots {}: a fleet has 1 to 64 robots", args.robots);
    }
    if !(dt.is_finite() && dt > 0.0) {
        bail!("model time step {dt} is not a positive number");
    }
    if args.etcd > MAX_ETCD_NODES {
        bail!("--etcd {}: an etcd cluster here has 0 (no etcd: the registry's redb file) to {MAX_ETCD_NODES} nodes", args.etcd);
    }
    if args.ros2 > args.robots {
        bail!("--ros2 {}: the fleet has only {} robots", args.ros2, args.robots);
    }
    let keys = Keys::new(&args.fleet)?;
    let robots = robot_names(args.robots);
    let ros2_file = ros2_robots(&robots, args.ros2);
    let ros2 = ros2_file.resolve("ros2-robots.json")?;
    let listen = vec![format!("tls/0.0.0.0:{PORT}")];
    let mut files = Vec::new();
    let mut add = |name: String, v: Value| -> Result<()> {
        files.push((PathBuf::from("zenoh").join(name), json5(&v)?));
        Ok(())
    };
    add(format!("{ROUTER}.json5"), tls::router(&listen, &[], &creds(ROUTER), access::fleet_router(&keys, &robots)?))?;
    add(format!("{REGISTRY}.json5"), tls::client(&tls_endpoint(ROUTER), &creds(REGISTRY)))?;
    // The gateway routes nothing: a client of the fleet router.
    add(format!("{GATEWAY}.json5"), tls::client(&tls_endpoint(ROUTER), &creds(GATEWAY)))?;
    for robot in &robots {
        let onboard = format!("{robot}-router");
        let acl = access::onboard_router(&keys, robot, ros2.iter().find(|r| &r.name == robot))?;
        add(format!("{onboard}.json5"), tls::router(&listen, &tls_endpoint(ROUTER), &creds(robot), acl))?;
        // The robot's own identity, for tools run in its router's container.
        add(format!("{robot}.json5"), tls::client(&tls_endpoint(&onboard), &creds(robot)))?;
        for service in OnboardService::ALL {
            let id = onboard_identity(robot, service)?;
            add(format!("{id}.json5"), tls::client(&tls_endpoint(&onboard), &creds(&id)))?;
        }
    }
    // Operators run on the host, through the port the fleet router publishes.
    let host_creds = Credentials::in_dir(&args.out.join("tls"), OPERATOR);
    add(format!("{OPERATOR}.json5"), tls::client(&[format!("tls/localhost:{}", args.port)], &host_creds))?;
    files.push((PathBuf::from("scenario.json"), serde_json::to_string_pretty(&scenario(&robots))? + "\n"));
    files.push((PathBuf::from("ros2-robots.json"), serde_json::to_string_pretty(&ros2_file)? + "\n"));
    files.push((PathBuf::from("prometheus/prometheus.yml"), prometheus_config()));
    files.push((PathBuf::from("prometheus/alerts.yml"), ALERT_RULES.to_owned()));
    files.push((PathBuf::from("docker-compose.yml"), compose(args, &robots, &ros2, &relative_to(&args.model, &args.out)?, model_id, dt)?));
    Ok(Rendered { files })
}

/// The MuJoCo scenario: robot i starts at y = 4 (i - 1) and drives laps
/// east and west over pavement and an ice field (x from 8 to 18), each
/// robot 5 s after the one before, so later robots can be seeded with ice
/// and every robot keeps driving while faults are tried.
pub fn scenario(robots: &[String]) -> Value {
    let rows = robots.len() as f64;
    let robots: Vec<Value> = robots
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let y = 4.0 * i as f64;
            let laps: Vec<[f64; 2]> = (0..LAPS).flat_map(|_| [[26.0, y], [0.0, y]]).collect();
            json!({ "name": name, "start": [0.0, y, 0.0], "waypoints": laps, "start_delay": 5.0 * i as f64 })
        })
        .collect();
    json!({
        "name": "compose-fleet",
        "ground": { "terrain": "pavement", "friction": 0.9 },
        "regions": [{ "terrain": "ice", "friction": 0.08, "min": [8.0, -2.0], "max": [18.0, 4.0 * rows - 2.0] }],
        "obstacles": [],
        "robots": robots,
    })
}

/// The monitoring profile's Prometheus: the gateway scraped
/// every 5 s with the gateway's token, the alert rules evaluated as often.
fn prometheus_config() -> String {
    format!(
        r#"# Rendered by `grip deploy render`; edit the renderer, not this file.
# The Prometheus of the compose fleet's monitoring profile
# (MONITORING=1 deploy/fleet up): it scrapes the HTTP gateway and
# evaluates alerts.yml (a copy of services/grip/prometheus/alerts.yml).
global:
  scrape_interval: 5s
  scrape_timeout: 4s
  evaluation_interval: 5s
rule_files: ["{PROMETHEUS_DIR}/alerts.yml"]
scrape_configs:
  - job_name: "grip"
    # The samples' own fleet, service and instance labels win over the target's.
    honor_labels: true
    metrics_path: "/metrics"
    authorization:
      type: "Bearer"
      credentials_file: "{TLS_DIR}/{GATEWAY_TOKEN}"
    static_configs:
      - targets: ["{GATEWAY}:{REST_PORT}"]
"#
    )
}

/// `path` as seen from `dir` (compose resolves volumes against the file's
/// folder): relative paths stay relative, so the rendered file is the same
/// on every machine.
fn relative_to(path: &Path, dir: &Path) -> Result<PathBuf> {
    if path.is_absolute() {
        return Ok(path.to_owned());
    }
    if dir.is_absolute() {
        return Ok(std::env::current_dir().context("current folder")?.join(path));
    }
    let ups = dir.components().filter(|c| matches!(c, std::path::Component::Normal(_))).count();
    let mut rel = PathBuf::new();
    for _ in 0..ups {
        rel.push("..");
    }
    Ok(rel.join(path))
}

fn q(s: &str) -> String {
    serde_json::Value::String(s.to_owned()).to_string()
}

fn list(items: &[String]) -> String {
    format!("[{}]", items.iter().map(|s| q(s)).collect::<Vec<_>>().join(", "))
}

/// One container: its image's defaults, command, networks, and the files
/// it may see (the shared read-only ones, then its own).
struct Container<'a> {
    name: &'a str,
    image: &'a str,
    command: &'a [String],
    networks: &'a [String],
    volumes: Vec<String>,
    extra: &'a str,
}

fn service(out: &mut String, c: Container) -> Result<()> {
    writeln!(out, "  {}:", c.name)?;
    writeln!(out, "    <<: *{}", c.image)?;
    writeln!(out, "    hostname: {}", q(c.name))?;
    writeln!(out, "    command: {}", list(c.command))?;
    writeln!(out, "    networks: {}", list(c.networks))?;
    // etcd reads no Zenoh configuration.
    let mut volumes = if c.image == "etcd" { Vec::new() } else { vec![format!("./zenoh:{ZENOH_DIR}:ro")] };
    volumes.extend(c.volumes);
    writeln!(out, "    volumes:")?;
    for v in &volumes {
        writeln!(out, "      - {}", q(v))?;
    }
    out.push_str(c.extra);
    Ok(())
}

/// Name lookups that fail in 1 s, not glibc's 2 x 5 s. On an internal
/// network Docker's DNS forwards a name it does not know (a stopped
/// container's) to servers it cannot reach, so a client retrying its
/// restarted router waited up to 10 s in one lookup (`getent ahosts` of a
/// missing name on an internal network: 10,015 ms, with these 1,015 ms).
const DNS_OPTIONS: &str = "  dns_opt: [\"timeout:1\", \"attempts:1\"]\n";

fn compose(args: &RenderArgs, robots: &[String], ros2: &[RosRobot], model_dir: &Path, model_id: &str, dt: f64) -> Result<String> {
    let fleet = args.fleet.as_str();
    check_name("fleet", fleet)?;
    let s = |v: &str| v.to_owned();
    let zcfg = |name: &str| vec![s("--zenoh-config"), format!("{ZENOH_DIR}/{name}.json5")];
    let mut out = String::new();
    out.push_str(&format!(
        r#"# The grip fleet: a Zenoh router, the HTTP gateway (on the operators'
# network, which no robot joins), the registry, and per robot an on-board
# router, the MuJoCo plant, ingest, estimator and planner; the last {ros2}
# a ROS 2 robot (ros2-robots.json: its plant speaks nav_msgs/Odometry and
# TwistStamped, its ingest and planner those topics); with the
# monitoring profile, a Prometheus with the fleet's alert rules.
# Rendered by `grip deploy render --robots {n}{etcd_flag}{ros2_flag}` (deploy/fleet up runs it;
# ROBOTS=N deploy/fleet up for another N, ETCD=3 for the registry as two
# instances over a 3-node etcd cluster);
# edit the renderer (services/grip/src/deploy.rs), not this file.
# Each container mounts only its own certificate and key (and the CA's
# certificate, never its key) and runs as an unprivileged user: GRIP_UID,
# GRIP_GID (deploy/fleet sets them to whoever owns the key files).
version: "2.4"

x-grip: &grip
  image: "grip:local"
  user: "${{GRIP_UID:-10001}}:${{GRIP_GID:-10001}}"
{dns}  environment:
    GRIP_FLEET: {fleet}
    RUST_LOG: "info"
    # One malloc arena: each reconnection to a restarted router runs new
    # threads, and glibc gave them arenas of their own that stay resident.
    MALLOC_ARENA_MAX: "1"
  restart: "on-failure"

x-plant: &plant
  image: "grip-plant:local"
  user: "${{GRIP_UID:-10001}}:${{GRIP_GID:-10001}}"
{dns}  restart: "on-failure"

x-monitoring: &monitoring
  image: "grip-prometheus:local"
  user: "${{GRIP_UID:-10001}}:${{GRIP_GID:-10001}}"
{dns}  restart: "on-failure"
{etcd_anchor}
services:
"#,
        n = robots.len(),
        fleet = q(fleet),
        dns = DNS_OPTIONS,
        etcd_flag = if args.etcd > 0 { format!(" --etcd {}", args.etcd) } else { String::new() },
        ros2 = match args.ros2 { 0 => "none".to_owned(), 1 => "one".to_owned(), n => n.to_string() },
        ros2_flag = if args.ros2 != 1 { format!(" --ros2 {}", args.ros2) } else { String::new() },
        etcd_anchor = if args.etcd > 0 {
            format!("\nx-etcd: &etcd\n  image: \"grip-etcd:local\"\n  user: \"${{GRIP_UID:-10001}}:${{GRIP_GID:-10001}}\"\n{DNS_OPTIONS}  restart: \"on-failure\"\n")
        } else {
            String::new()
        },
    ));
    let model = format!("{}:{MODEL}:ro", model_dir.display());
    let scenario = format!("./scenario.json:{SCENARIO}:ro");
    let ros2_mount = format!("./ros2-robots.json:{ROS2_ROBOTS}:ro");
    let token = format!("./tls/{GATEWAY_TOKEN}:{TLS_DIR}/{GATEWAY_TOKEN}:ro");
    let mut router = vec![s("grip-router"), s("--instance"), s(ROUTER)];
    router.extend(zcfg(ROUTER));
    let ports = format!("    ports: [\"127.0.0.1:{}:{PORT}\"]\n", args.port);
    let volumes = tls_mounts(ROUTER);
    let networks = [s("fleet"), s("operator")];
    service(&mut out, Container { name: ROUTER, image: "grip", command: &router, networks: &networks, volumes, extra: &ports })?;
    // The HTTP gateway: a client of the fleet router on the operators'
    // network, which robots do not join, so no robot can even open its
    // port. (Not a router: one more router in Zenoh's routing graph is one
    // more to rebuild after the fleet router restarts.)
    let mut gateway = vec![s("grip-router"), s("--gateway-only"), s("--instance"), s(GATEWAY), s("--rest"), format!("0.0.0.0:{REST_PORT}")];
    gateway.extend([s("--rest-token-file"), format!("{TLS_DIR}/{GATEWAY_TOKEN}")]);
    gateway.extend(zcfg(GATEWAY));
    let ports = format!("    ports: [\"127.0.0.1:{}:{REST_PORT}\"]\n", args.rest_port);
    let volumes = [tls_mounts(GATEWAY), vec![token]].concat();
    let operators = [s("operator")];
    service(&mut out, Container { name: GATEWAY, image: "grip", command: &gateway, networks: &operators, volumes, extra: &ports })?;
    let networks = [s("fleet")];
    if args.etcd == 0 {
        let mut registry = vec![s("grip-registry"), s("--instance"), s(REGISTRY), s("--db"), format!("{REGISTRY_DIR}/registry.redb")];
        registry.extend([s("--model"), s(model_id)]);
        registry.extend(zcfg(REGISTRY));
        let volumes = [tls_mounts(REGISTRY), vec![format!("{REGISTRY_DATA}:{REGISTRY_DIR}")]].concat();
        service(&mut out, Container { name: REGISTRY, image: "grip", command: &registry, networks: &networks, volumes, extra: "" })?;
    } else {
        etcd_registry(&mut out, args.etcd, fleet, model_id, &zcfg(REGISTRY))?;
    }
    for robot in robots {
        let onboard = format!("{robot}-router");
        let net = format!("{robot}-net");
        // It checks that it still routes to the fleet router (Zenoh 1.10's graph can lose it).
        let mut r = vec![s("grip-router"), s("--instance"), robot.clone(), s("--watch-uplink"), s(ROUTER)];
        r.extend(zcfg(&onboard));
        let both = [s("fleet"), net.clone()];
        let volumes = tls_mounts(robot);
        service(&mut out, Container { name: &onboard, image: "grip", command: &r, networks: &both, volumes, extra: "" })?;
        let net = std::slice::from_ref(&net);
        let is_ros = ros2.iter().any(|r| &r.name == robot);
        for role in OnboardService::ALL {
            let id = onboard_identity(robot, role)?;
            let mut command = match role {
                OnboardService::Plant => {
                    let mut v =
                        vec![s("python3"), s("-m"), s("grip_sim"), s("run"), s("--scenario"), s(SCENARIO), s("--robot"), robot.clone()];
                    v.extend([s("--fleet"), s(fleet), s("--instance"), robot.clone(), s("--rate"), format!("{}", 1.0 / dt)]);
                    v
                }
                _ => vec![format!("grip-{}", role.name()), s("--instance"), robot.clone(), s("--robot"), robot.clone()],
            };
            command.extend(zcfg(&id));
            let mut volumes = tls_mounts(&id);
            match role {
                OnboardService::Plant => volumes.push(scenario.clone()),
                OnboardService::Ingest => command.extend([s("--dt"), format!("{dt}")]),
                OnboardService::Estimator => {
                    // One estimator per robot, on board: none to hand the
                    // robot over from, and its access control allows it no
                    // state query (which would wait out the timeout).
                    command.extend([s("--model"), s(MODEL), s("--handover-timeout-ms"), s("0")]);
                    volumes.push(model.clone());
                }
                OnboardService::Planner => {
                    command.extend([s("--model"), s(MODEL), s("--scenario"), s(SCENARIO)]);
                    volumes.extend([model.clone(), scenario.clone()]);
                }
            }
            if is_ros && role != OnboardService::Estimator {
                command.extend([s("--ros2-robots"), s(ROS2_ROBOTS)]);
                volumes.push(ros2_mount.clone());
            }
            let image = if role == OnboardService::Plant { "plant" } else { "grip" };
            let name = format!("{robot}-{}", role.name());
            service(&mut out, Container { name: &name, image, command: &command, networks: net, volumes, extra: "" })?;
        }
    }
    // Monitoring, only with its profile (COMPOSE_PROFILES=monitoring): it
    // holds the gateway's token, which reads what an operator may read.
    let prometheus = [
        s("prometheus"),
        format!("--config.file={PROMETHEUS_DIR}/prometheus.yml"),
        format!("--storage.tsdb.path={PROMETHEUS_DATA}"),
        format!("--web.listen-address=0.0.0.0:{PROMETHEUS_PORT}"),
    ];
    let extra = format!("    profiles: [\"monitoring\"]\n    ports: [\"127.0.0.1:{}:{PROMETHEUS_PORT}\"]\n", args.prometheus_port);
    writeln!(out, "  prometheus:\n    <<: *monitoring\n    hostname: \"prometheus\"\n    command: {}", list(&prometheus))?;
    writeln!(out, "    networks: {}\n    volumes:", list(&operators))?;
    for v in [format!("./prometheus:{PROMETHEUS_DIR}:ro"), format!("./tls/{GATEWAY_TOKEN}:{TLS_DIR}/{GATEWAY_TOKEN}:ro")] {
        writeln!(out, "      - {}", q(&v))?;
    }
    out.push_str(&extra);
    // The operators' network: the gateway, the fleet router (the gateway's
    // uplink) and Prometheus; not internal, so the gateway's port can be
    // published on the host.
    out.push_str("\nnetworks:\n  fleet: {}\n  operator: {}\n");
    if args.etcd > 0 {
        // The store's network: its nodes and the registry instances only.
        out.push_str("  store:\n    internal: true\n");
    }
    for robot in robots {
        // A robot's own network: its containers and its on-board router only.
        out.push_str(&format!("  {robot}-net:\n    internal: true\n"));
    }
    Ok(out)
}

/// The name of etcd node `i` (1-based), its container's host name.
fn etcd_node(i: usize) -> String {
    format!("etcd-{i}")
}

/// The registry over etcd: `nodes` etcd containers forming one cluster on
/// the `store` network, and [`REGISTRY_INSTANCES`] registries (one Zenoh
/// identity, `registry`) on the fleet's network and the store's.
fn etcd_registry(out: &mut String, nodes: usize, fleet: &str, model_id: &str, zenoh_config: &[String]) -> Result<()> {
    let s = |v: &str| v.to_owned();
    let peer_url = |i: usize| format!("http://{}:{ETCD_PEER_PORT}", etcd_node(i));
    let cluster: Vec<String> = (1..=nodes).map(|i| format!("{}={}", etcd_node(i), peer_url(i))).collect();
    for i in 1..=REGISTRY_INSTANCES {
        let name = registry_instance(i);
        let mut command = vec![s("grip-registry"), s("--instance"), name.clone()];
        for n in 1..=nodes {
            command.extend([s("--etcd"), format!("{}:{ETCD_CLIENT_PORT}", etcd_node(n))]);
        }
        command.extend([s("--model"), s(model_id)]);
        command.extend(zenoh_config.iter().cloned());
        let networks = [s("fleet"), s("store")];
        service(
            out,
            Container { name: &name, image: "grip", command: &command, networks: &networks, volumes: tls_mounts(REGISTRY), extra: "" },
        )?;
    }
    for i in 1..=nodes {
        let name = etcd_node(i);
        let mut command = vec![s("etcd"), s("--name"), name.clone(), s("--data-dir"), format!("{ETCD_DIR}/data")];
        command.extend([s("--listen-client-urls"), format!("http://0.0.0.0:{ETCD_CLIENT_PORT}")]);
        command.extend([s("--advertise-client-urls"), format!("http://{name}:{ETCD_CLIENT_PORT}")]);
        command.extend([s("--listen-peer-urls"), format!("http://0.0.0.0:{ETCD_PEER_PORT}")]);
        command.extend([s("--initial-advertise-peer-urls"), peer_url(i)]);
        command.extend([s("--initial-cluster"), cluster.join(",")]);
        command.extend([s("--initial-cluster-state"), s("new"), s("--initial-cluster-token"), format!("grip-{fleet}")]);
        command.extend([s("--logger"), s("zap"), s("--log-outputs"), s("stderr")]);
        // The registry pings a node it waits on every second (to find one cut off).
        command.extend([s("--grpc-keepalive-min-time"), s("1s")]);
        // A node back from a partition asks before it calls an election
        // (the default from etcd 3.5 on), instead of unseating the leader.
        command.push(s("--pre-vote"));
        let volumes = vec![format!("./data/{name}:{ETCD_DIR}")];
        service(out, Container { name: &name, image: "etcd", command: &command, networks: &[s("store")], volumes, extra: "" })?;
    }
    Ok(())
}

/// Writes the rendered files under `out`, each through a temporary file
/// and a rename, so a failed render leaves the previous files whole.
pub fn write(out: &Path, rendered: &Rendered) -> Result<()> {
    for (rel, text) in &rendered.files {
        let path = out.join(rel);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        grip_eval::write_atomic(&path, text.as_bytes())?;
    }
    Ok(())
}

/// Runs `grip deploy render`: renders, writes under `--out` and prints
/// each file's path.
pub fn run(args: RenderArgs) -> Result<()> {
    let rendered = render(&args)?;
    write(&args.out, &rendered)?;
    for (rel, _) in &rendered.files {
        println!("{}", args.out.join(rel).display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::expect_used)]
    use super::*;

    fn args(robots: usize) -> RenderArgs {
        RenderArgs {
            robots,
            fleet: "demo".into(),
            model: "models/sim-fe".into(),
            out: "deploy".into(),
            port: 7447,
            rest_port: 8000,
            prometheus_port: 9090,
            etcd: 0,
            ros2: 1,
        }
    }

    /// A service's lines in a compose file: its name's, then those indented under it.
    fn service_block(compose: &str, name: &str) -> String {
        let mut lines = compose.lines().skip_while(|l| *l != format!("  {name}:"));
        let head = lines.next().unwrap_or_else(|| panic!("no service {name}"));
        let body: Vec<&str> = lines.take_while(|l| l.starts_with("    ")).collect();
        format!("{head}\n{}", body.join("\n"))
    }

    /// deploy/ holds the N = 3 render; GRIP_BLESS=1 rewrites it.
    #[test]
    fn the_committed_deploy_files_are_the_current_render() {
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let checkpoint = grip_fe::Checkpoint::load(&repo.join("models/sim-fe")).expect("models/sim-fe");
        let rendered = render_for(&args(3), checkpoint.id().as_str(), checkpoint.manifest.dt).expect("render");
        if std::env::var_os("GRIP_BLESS").is_some() {
            write(&repo.join("deploy"), &rendered).expect("bless");
        }
        for (rel, text) in &rendered.files {
            let path = repo.join("deploy").join(rel);
            let committed = std::fs::read_to_string(&path).unwrap_or_default();
            assert!(&committed == text, "{} is stale: run `grip deploy render` (or GRIP_BLESS=1 on this test)", path.display());
        }
    }

    #[test]
    fn every_robot_gets_its_own_router_network_and_services() {
        let rendered = render_for(&args(5), "0123456789abcdef0123456789abcdef", 0.1).expect("render");
        let file = |name: &str| rendered.files.iter().find(|(p, _)| p == Path::new(name)).map(|(_, t)| t.clone()).expect(name);
        let compose = file("docker-compose.yml");
        for r in robot_names(5) {
            for part in ["router", "plant", "ingest", "estimator", "planner"] {
                assert!(compose.contains(&format!("  {r}-{part}:\n")), "{r}-{part} missing");
            }
            assert!(compose.contains(&format!("  {r}-net:\n    internal: true")), "{r}-net missing");
            let client: Value =
                serde_json::from_str(file(&format!("zenoh/{r}.json5")).split_once('\n').map(|(_, j)| j).unwrap_or("")).expect("json");
            assert_eq!(client["connect"]["endpoints"][0], format!("tls/{r}-router:7447"));
        }
        let scenario: Value = serde_json::from_str(&file("scenario.json")).expect("scenario");
        assert_eq!(scenario["robots"].as_array().map(Vec::len), Some(5));
        // Prometheus only with its profile, scraping the gateway.
        let prometheus = compose.split("  prometheus:\n").nth(1).expect("a prometheus service");
        assert!(prometheus.contains("    profiles: [\"monitoring\"]\n"), "{prometheus}");
        assert!(file("prometheus/prometheus.yml").contains("targets: [\"gateway:8000\"]"));
        assert_eq!(file("prometheus/alerts.yml"), ALERT_RULES);
        let names = certificate_names(2).expect("names");
        assert_eq!(names[..5], ["router:localhost", "registry", "operator", "gateway", "robot-1:robot-1-router"]);
        assert_eq!(names[5..10], ["robot-1-plant", "robot-1-ingest", "robot-1-estimator", "robot-1-planner", "robot-2:robot-2-router"]);
        assert_eq!(names.len(), 4 + 2 * 5);
    }

    #[test]
    fn the_gateway_listens_only_on_the_operators_network() {
        let rendered = render_for(&args(2), "0123456789abcdef0123456789abcdef", 0.1).expect("render");
        let compose = &rendered.files.iter().find(|(p, _)| p == Path::new("docker-compose.yml")).expect("compose").1;
        let line = |name: &str, field: &str| {
            let block = service_block(compose, name);
            block.lines().find(|l| l.trim_start().starts_with(field)).map(|l| l.trim().to_owned()).unwrap_or_default()
        };
        assert_eq!(line("gateway", "networks:"), "networks: [\"operator\"]");
        assert_eq!(line("gateway", "ports:"), "ports: [\"127.0.0.1:8000:8000\"]");
        assert!(line("gateway", "command:").contains("\"--rest\", \"0.0.0.0:8000\", \"--rest-token-file\""));
        assert_eq!(line("router", "networks:"), "networks: [\"fleet\", \"operator\"]");
        assert_eq!(line("router", "ports:"), "ports: [\"127.0.0.1:7447:7447\"]");
        assert!(!line("router", "command:").contains("--rest"), "{}", line("router", "command:"));
        assert_eq!(line("prometheus", "networks:"), "networks: [\"operator\"]");
        for name in ["registry", "robot-1-router", "robot-2-planner"] {
            assert!(!line(name, "networks:").contains("operator"), "{name} is on the operators' network");
        }
        // The gateway routes nothing: a client of the fleet router.
        let config = &rendered.files.iter().find(|(p, _)| p == Path::new("zenoh/gateway.json5")).expect("gateway config").1;
        let config: Value = serde_json::from_str(config.split_once('\n').map(|(_, j)| j).unwrap_or("")).expect("json");
        assert_eq!(config["mode"], "client");
        assert_eq!(config["connect"]["endpoints"], json!(["tls/router:7447"]));
        assert!(line("gateway", "command:").contains("\"--gateway-only\""));
    }

    #[test]
    fn each_container_holds_only_its_own_key_and_never_the_cas() {
        let rendered = render_for(&args(2), "0123456789abcdef0123456789abcdef", 0.1).expect("render");
        let compose = &rendered.files.iter().find(|(p, _)| p == Path::new("docker-compose.yml")).expect("compose").1;
        assert!(!compose.contains("ca.key") && !compose.contains("\"./tls:"), "the CA key or the whole folder is mounted");
        // Per container (a block starts at "  <name>:"), the keys it mounts.
        let mut blocks: Vec<(String, Vec<String>)> = Vec::new();
        for line in compose.lines() {
            if let Some(name) = line.strip_prefix("  ").and_then(|l| l.strip_suffix(':')).filter(|n| !n.starts_with(' ')) {
                blocks.push((name.to_owned(), Vec::new()));
            } else if let (Some(key), Some(block)) = (line.split("/tls/").nth(1), blocks.last_mut()) {
                let file = key.split(':').next().unwrap_or("");
                if file.ends_with(".key") || file == GATEWAY_TOKEN {
                    block.1.push(file.to_owned());
                }
            }
        }
        let keys_of = |name: &str| blocks.iter().find(|(n, _)| n == name).map(|(_, k)| k.clone()).expect(name);
        assert_eq!(keys_of("router"), ["router.key"]);
        assert_eq!(keys_of("gateway"), ["gateway.key", GATEWAY_TOKEN]);
        assert_eq!(keys_of("registry"), ["registry.key"]);
        assert_eq!(keys_of("robot-1-router"), ["robot-1.key"]);
        // Prometheus reads the gateway with its token, and holds no key.
        assert_eq!(keys_of("prometheus"), [GATEWAY_TOKEN]);
        for service in ["plant", "ingest", "estimator", "planner"] {
            assert_eq!(keys_of(&format!("robot-2-{service}")), [format!("robot-2-{service}.key")]);
            let config = &rendered.files.iter().find(|(p, _)| p == Path::new(&format!("zenoh/robot-2-{service}.json5"))).expect("config").1;
            assert!(config.contains(&format!("/etc/grip/tls/robot-2-{service}.key")), "{config}");
        }
        assert!(compose.matches("user: \"${GRIP_UID:-10001}:${GRIP_GID:-10001}\"").count() == 3, "all three images run unprivileged");
        // Every image fails a lookup of a stopped container's name in 1 s.
        assert_eq!(compose.matches(DNS_OPTIONS).count(), 3, "every image's DNS options");
    }

    #[test]
    fn the_registry_over_etcd_is_two_instances_on_a_network_only_they_and_the_store_reach() {
        let rendered = render_for(&RenderArgs { etcd: 3, ..args(2) }, "0123456789abcdef0123456789abcdef", 0.1).expect("render");
        let compose = &rendered.files.iter().find(|(p, _)| p == Path::new("docker-compose.yml")).expect("compose").1;
        let block = |name: &str| service_block(compose, name);
        assert!(!compose.contains("\n  registry:\n"), "the redb registry is rendered beside etcd's");
        for i in 1..=2 {
            let registry = block(&format!("registry-{i}"));
            assert!(registry.contains("--etcd\", \"etcd-1:2379\", \"--etcd\", \"etcd-2:2379\", \"--etcd\", \"etcd-3:2379\""), "{registry}");
            assert!(registry.contains("networks: [\"fleet\", \"store\"]"), "{registry}");
            assert!(!registry.contains("--db"), "{registry}");
        }
        for i in 1..=3 {
            let node = block(&format!("etcd-{i}"));
            assert!(node.contains("<<: *etcd") && node.contains("networks: [\"store\"]"), "{node}");
            assert!(node.contains("etcd-1=http://etcd-1:2380,etcd-2=http://etcd-2:2380,etcd-3=http://etcd-3:2380"), "{node}");
            assert!(node.contains(&format!("\"--advertise-client-urls\", \"http://etcd-{i}:2379\"")), "{node}");
            // The registry pings a node every second; a node back from a partition asks before it calls an election.
            assert!(node.contains("\"--grpc-keepalive-min-time\", \"1s\"") && node.contains("\"--pre-vote\""), "{node}");
            // Its data and nothing else: no key, no Zenoh configuration.
            assert!(node.contains(&format!("\"./data/etcd-{i}:/var/lib/etcd\"")) && !node.contains("/etc/grip"), "{node}");
        }
        assert!(compose.contains("  store:\n    internal: true\n"), "the store's network reaches outside");
        // Nothing of a robot is on the store's network.
        assert_eq!(compose.matches("\"store\"]").count(), 2 + 3, "{compose}");
        assert!(render_for(&RenderArgs { etcd: 8, ..args(2) }, "0123456789abcdef0123456789abcdef", 0.1).is_err());
    }

    #[test]
    fn the_last_robot_is_a_ros2_robot_whose_topics_stay_on_board() {
        let rendered = render_for(&args(3), "0123456789abcdef0123456789abcdef", 0.1).expect("render");
        let file = |name: &str| rendered.files.iter().find(|(p, _)| p == Path::new(name)).map(|(_, t)| t.clone()).expect(name);
        let compose = file("docker-compose.yml");
        let robots: RobotsFile = serde_json::from_str(&file("ros2-robots.json")).expect("robots file");
        assert_eq!(robots.robots.iter().map(|r| (r.name.as_str(), r.namespace.as_str())).collect::<Vec<_>>(), [("robot-3", "/robot_3")]);
        for service in ["plant", "ingest", "planner"] {
            let ros = service_block(&compose, &format!("robot-3-{service}"));
            assert!(ros.contains("\"--ros2-robots\", \"/etc/grip/ros2-robots.json\"") && ros.contains("./ros2-robots.json:"), "{ros}");
            let json = service_block(&compose, &format!("robot-1-{service}"));
            assert!(!json.contains("ros2"), "{json}");
        }
        assert!(!service_block(&compose, "robot-3-estimator").contains("ros2"));
        let acl = |robot: &str| file(&format!("zenoh/{robot}-router.json5"));
        assert!(acl("robot-3").contains("0/robot_3/cmd_vel/*/*") && acl("robot-3").contains("@ros2_lv/0/**"));
        assert!(!acl("robot-1").contains("robot_1") && !acl("robot-1").contains("@ros2_lv"));
        // Every robot on grip's JSON, or more ROS robots than robots.
        let none = render_for(&RenderArgs { ros2: 0, ..args(3) }, "0123456789abcdef0123456789abcdef", 0.1).expect("render");
        assert!(!none.files.iter().any(|(p, t)| p == Path::new("docker-compose.yml") && t.contains("--ros2-robots")));
        assert!(render_for(&RenderArgs { ros2: 4, ..args(3) }, "0123456789abcdef0123456789abcdef", 0.1).is_err());
    }

    #[test]
    fn a_fleet_size_out_of_range_or_a_bad_time_step_is_refused() {
        assert!(render_for(&args(0), "0123456789abcdef0123456789abcdef", 0.1).is_err());
        assert!(render_for(&args(65), "0123456789abcdef0123456789abcdef", 0.1).is_err());
        assert!(render_for(&args(3), "0123456789abcdef0123456789abcdef", f64::NAN).is_err());
    }
}
