//! A ROS 2 robot written with a ROS 2 client library that is not grip's
//! (hiroz, rmw_zenoh-compatible: `tests/ros2-robot`) plugs in with a robots
//! file and nothing else: it publishes nav_msgs/Odometry at 50 Hz and takes
//! geometry_msgs/TwistStamped (Twist on Humble) on cmd_vel, in a nested
//! namespace; grip's ingest, estimator and planner (separate processes,
//! clients of a grip-router) learn its coefficients and drive it to the goal
//! its goal_sender node publishes on goal_pose. Three ways onto Zenoh: rmw_zenoh
//! on Jazzy (the robot's view of the ROS graph shows grip's nodes with the
//! right types and QoS), rmw_zenoh on Humble (hiroz built for Humble: keys
//! without type hashes), and zenoh-bridge-ros2dds keys (raw CDR, no
//! attachments, no graph).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::ports::reserve_port;
use grip_proto::msg::{CoeffEstimate, PlanStatus, PlanSummary, UpdateOutcome};
use grip_proto::{decode, Keys};
use grip_runtime::zenoh;
use grip_testkit::bins::bin;
use grip_testkit::children::{log_tails, Children};
use grip_testkit::repo;
use serde_json::Value;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const FLEET: &str = "ros";
const ROBOT: &str = "ros-bot";
const NAMESPACE: &str = "/site_a/bot1";
const GOAL: [f64; 2] = [4.0, 1.5];

/// How the robot of one test meets Zenoh.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Wire {
    Jazzy,
    Humble,
    Bridge,
}

impl Wire {
    /// The hiroz robot's package (and binary): hiroz's distro is a build feature.
    fn package(self) -> &'static str {
        match self {
            Wire::Humble => "grip-ros2-robot-humble",
            Wire::Jazzy | Wire::Bridge => "grip-ros2-robot",
        }
    }

    /// The robot's entry in grip's robots file.
    fn robots_entry(self) -> String {
        match self {
            Wire::Jazzy => format!(r#"{{ "name": "{ROBOT}", "namespace": "{NAMESPACE}" }}"#),
            // Humble's controllers take Twist, the default there.
            Wire::Humble => format!(r#"{{ "name": "{ROBOT}", "namespace": "{NAMESPACE}", "distro": "humble" }}"#),
            Wire::Bridge => format!(
                r#"{{ "name": "{ROBOT}", "namespace": "{NAMESPACE}", "convention": "bridge", "bridge_namespace": "{BRIDGE_NAMESPACE}" }}"#
            ),
        }
    }

    fn robot_args(self) -> Vec<&'static str> {
        match self {
            Wire::Jazzy => vec![],
            Wire::Humble => vec!["--cmd-type", "twist"],
            Wire::Bridge => vec!["--convention", "bridge", "--bridge-namespace", BRIDGE_NAMESPACE],
        }
    }
}

const BRIDGE_NAMESPACE: &str = "yard";

/// Builds the hiroz robot (its own workspace, so hiroz's Zenoh features
/// stay out of grip's build) into this build's target directory; a no-op
/// once built.
fn ros2_robot(package: &str) -> PathBuf {
    let profile_dir = bin("grip").parent().unwrap().to_owned();
    let target = profile_dir.parent().unwrap();
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut build = Command::new(cargo);
    // What cargo and nextest set for this test (CARGO_PKG_*, CARGO_MANIFEST_DIR,
    // NEXTEST_*) would make the robot's build scripts rerun and rebuild it each time.
    for (name, _) in std::env::vars_os() {
        let name = name.to_string_lossy().into_owned();
        if (name.starts_with("CARGO_") && name != "CARGO_HOME") || name.contains("NEXTEST") {
            build.env_remove(name);
        }
    }
    let out = build
        .args(["build", "--quiet", "-p", package, "--manifest-path"])
        .arg(repo().join("tests/ros2-robot/Cargo.toml"))
        .arg("--target-dir")
        .arg(target)
        .output()
        .expect("running cargo");
    assert!(out.status.success(), "building tests/ros2-robot failed:\n{}", String::from_utf8_lossy(&out.stderr));
    profile_dir.join(package)
}

fn client_config(dir: &Path, port: u16) -> PathBuf {
    let path = dir.join("client.json5");
    let config = format!(
        r#"{{ mode: "client", connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"#
    );
    std::fs::write(&path, config).unwrap();
    path
}

fn logs(dir: &Path) -> String {
    log_tails(dir, &["router", "ingest", "estimator", "planner", "robot"], 12)
}

/// The endpoints of the robot's last graph event that `role` names.
fn endpoints<'a>(graph: &'a Value, role: &str) -> Vec<&'a Value> {
    graph["endpoints"].as_array().map(|a| a.iter().filter(|e| e["role"] == role).collect()).unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros2_robot_on_rmw_zenoh_is_learned_and_driven_to_its_goal_pose() {
    drive(Wire::Jazzy).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros2_humble_robot_without_type_hashes_is_learned_and_driven_to_its_goal_pose() {
    drive(Wire::Humble).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros2_robot_behind_the_dds_bridge_is_learned_and_driven_to_its_goal_pose() {
    drive(Wire::Bridge).await;
}

async fn drive(wire: Wire) {
    let robot_exe = ros2_robot(wire.package());
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = d.join("model");
    grip::fleet::embedded_model().unwrap().save(&model).unwrap();
    let robots_file = d.join("robots.json");
    std::fs::write(&robots_file, format!(r#"{{ "robots": [ {} ] }}"#, wire.robots_entry())).unwrap();
    let reserved = reserve_port();
    let port = reserved.port;
    let client = client_config(d, port).display().to_string();
    let (m, rf) = (model.display().to_string(), robots_file.display().to_string());
    let common = |extra: &[&str]| -> Vec<String> {
        ["--fleet", FLEET, "--zenoh-config", &client].iter().chain(extra).map(|s| s.to_string()).collect()
    };
    let mut procs = Children::default();
    let router_args: Vec<String> = ["--fleet", FLEET, "--listen", &format!("tcp/127.0.0.1:{port}")].map(String::from).to_vec();
    procs.spawn(d, "router", bin("grip-router"), &router_args);
    // Clients give up on a router that is not there yet: wait for its listener.
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline && procs.dead().is_empty(), "grip-router never listened\n{}", logs(d));
        std::thread::sleep(Duration::from_millis(50));
    }
    procs.spawn(d, "ingest", bin("grip-ingest"), &common(&["--ros2-robots", &rf]));
    procs.spawn(d, "estimator", bin("grip-estimator"), &common(&["--model", &m, "--robot", ROBOT, "--no-registry"]));
    procs.spawn(d, "planner", bin("grip-planner"), &common(&["--model", &m, "--robot", ROBOT, "--ros2-robots", &rf]));

    // The test watches grip's side through the router too.
    let config = zenoh::Config::from_file(&client).unwrap();
    let session = zenoh::open(config).await.unwrap();
    let keys = Keys::new(FLEET).unwrap();
    let coeffs = session.declare_subscriber(keys.coeffs(ROBOT).unwrap()).await.unwrap();
    let plans = session.declare_subscriber(keys.plan(ROBOT).unwrap()).await.unwrap();
    // The planner is up once it reports (stopped: no odometry yet).
    let deadline = Instant::now() + Duration::from_secs(30);
    while tokio::time::timeout(Duration::from_secs(1), plans.recv_async()).await.is_err() {
        assert!(Instant::now() < deadline && procs.dead().is_empty(), "the planner never reported\n{}", logs(d));
    }

    let goal = format!("{},{}", GOAL[0], GOAL[1]);
    let robot_log = std::fs::File::create(d.join("robot.log")).unwrap();
    let mut robot = Command::new(&robot_exe)
        .args(["--connect", &format!("tcp/127.0.0.1:{port}"), "--namespace", NAMESPACE, "--goal", &goal, "--duration", "120"])
        .args(wire.robot_args())
        .stdout(Stdio::piped())
        .stderr(robot_log)
        .spawn()
        .expect("starting the ROS 2 robot");
    let (tx, events) = mpsc::channel::<Value>();
    let stdout = robot.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            if let Ok(v) = serde_json::from_str::<Value>(&line) {
                if tx.send(v).is_err() {
                    break;
                }
            }
        }
    });
    procs.adopt("robot", robot);

    // Events until the robot is at the goal and grip's planner has said so.
    let (mut ready, mut last_state, mut last_graph, mut reached, mut accepted) = (None, None, None, false, 0u32);
    let deadline = Instant::now() + Duration::from_secs(90);
    while !(reached && accepted > 0 && last_graph.is_some()) {
        assert!(Instant::now() < deadline, "not there after 90 s: {last_state:?}\n{}", logs(d));
        assert!(procs.dead().is_empty(), "died: {:?}\n{}", procs.dead(), logs(d));
        while let Ok(e) = events.try_recv() {
            match e["event"].as_str() {
                Some("ready") => ready = Some(e),
                Some("state") => last_state = Some(e),
                // On rmw_zenoh, the first graph that shows grip's command publisher;
                // behind the bridge (no graph for grip to join), the latest.
                Some("graph") if wire == Wire::Bridge || !endpoints(&e, "cmd_publisher").is_empty() => last_graph = Some(e),
                _ => {}
            }
        }
        while let Ok(Some(s)) = coeffs.try_recv() {
            if decode::<CoeffEstimate>(&s.payload().to_bytes()).is_ok_and(|c| c.outcome == UpdateOutcome::Accepted) {
                accepted += 1;
            }
        }
        while let Ok(Some(s)) = plans.try_recv() {
            reached |= decode::<PlanSummary>(&s.payload().to_bytes()).is_ok_and(|p| p.status == PlanStatus::Reached);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    // Where the robot is, by its own odometry.
    let state = last_state.unwrap();
    let (x, y) = (state["x"].as_f64().unwrap(), state["y"].as_f64().unwrap());
    let miss = (x - GOAL[0]).hypot(y - GOAL[1]);
    assert!(miss < 1.0, "the robot stopped {miss:.2} m from the goal: {state}");
    assert!(state["cmds"].as_u64().unwrap() > 20 && state["paths"].as_u64().unwrap() > 0, "{state}");
    assert_eq!(state["bad_samples"].as_u64(), Some(0), "{state}");

    let ready = ready.expect("the robot's ready line");
    let graph = last_graph.unwrap();
    let odom_key = ready["keys"]["odom"].as_str().unwrap();
    match wire {
        Wire::Jazzy => {
            // grip's type hashes are the ROS 2 client library's.
            for ty in grip_ros2::types::ALL {
                assert_eq!(ready["types"][ty.name].as_str(), Some(ty.hash), "{}", ty.name);
            }
            assert!(odom_key.ends_with(grip_ros2::types::ODOMETRY.hash), "{odom_key}");
        }
        Wire::Humble => {
            assert_eq!(ready["type_hashes"], false, "{ready}");
            assert!(odom_key.ends_with("/TypeHashNotSupported"), "{odom_key}");
        }
        Wire::Bridge => {
            assert_eq!(odom_key, format!("{BRIDGE_NAMESPACE}{NAMESPACE}/odom"), "{ready}");
            // No rmw_zenoh graph behind a bridge: grip announces nothing there.
            assert!(endpoints(&graph, "cmd_publisher").is_empty() && endpoints(&graph, "odom_subscriber").is_empty(), "{graph:#}");
        }
    }
    if wire != Wire::Bridge {
        grip_is_in_the_graph(&graph, wire);
    }
    drop(procs);
    session.close().await.unwrap();
}

/// The ROS graph as the robot sees it (rmw_zenoh): grip_planner publishes cmd_vel
/// (TwistStamped on Jazzy, Twist on Humble; reliable) and nav_msgs/Path;
/// grip_ingest and grip_planner subscribe to odom (best effort, which
/// matches any publisher).
fn grip_is_in_the_graph(graph: &Value, wire: Wire) {
    let cmd_type = if wire == Wire::Humble { "geometry_msgs/msg/Twist" } else { "geometry_msgs/msg/TwistStamped" };
    let cmd = endpoints(graph, "cmd_publisher");
    assert!(
        cmd.iter().any(|e| e["node_name"] == "grip_planner"
            && e["node_namespace"] == NAMESPACE
            && e["type"] == cmd_type
            && e["qos"]["reliability"] == "reliable"),
        "{graph:#}"
    );
    let odom_nodes: Vec<&str> = endpoints(graph, "odom_subscriber").iter().filter_map(|e| e["node_name"].as_str()).collect();
    assert!(odom_nodes.contains(&"grip_ingest") && odom_nodes.contains(&"grip_planner"), "{graph:#}");
    assert!(endpoints(graph, "plan_publisher").iter().any(|e| e["type"] == "nav_msgs/msg/Path"), "{graph:#}");
    assert!(endpoints(graph, "goal_subscriber").iter().any(|e| e["node_name"] == "grip_planner"), "{graph:#}");
}
