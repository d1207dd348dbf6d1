//! The docker-compose fleet, from nothing, as a user starts it: the images
//! built here (the base made by deploy/base-image.sh where it is missing),
//! `deploy/fleet up` with three robots, then the faults an operator meets:
//! the registry SIGKILLed, one robot cut off the network for 30 s, one
//! robot's planner SIGKILLed (the monitoring profile's Prometheus must
//! alert), the router restarted. Everything is observed from the host over
//! the router, with the operator's certificate, as an operator would.
//!
//! One file: for now; the fleet harness (`Fleet`, `watch`, `within`, the log
//! digest: about 430 lines, which `chaos.rs` and `compose_etcd.rs` use too)
//! could be split into a module of its own, leaving here the one test
//! (about 320 lines).

#![allow(clippy::expect_used)]

use grip::recorder::Tracer;
use grip_eval::stats::quantile_nearest_rank;
use grip_proto::decode;
use grip_proto::msg::{Health, Odometry, PlanSummary, RegistryEntry, Twist};
use grip_runtime::{get_all, get_one};
use grip_testkit::repo;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Session;

pub(crate) const FLEET: &str = "demo";
pub(crate) const ROBOTS: [&str; 3] = ["robot-1", "robot-2", "robot-3"];

pub(crate) fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    assert!(out.status.success(), "{cmd:?} failed:\n{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    out
}

/// Whole seconds since the Unix epoch, as `docker events --since` takes them.
pub(crate) fn unix_secs() -> u64 {
    grip_runtime::unix_now() as u64
}

/// A compose fleet of its own: files in a temporary folder, a project
/// name and host ports no other fleet here uses.
pub(crate) struct Fleet {
    pub(crate) dir: tempfile::TempDir,
    pub(crate) project: String,
    pub(crate) port: u16,
    pub(crate) rest_port: u16,
    pub(crate) prometheus_port: u16,
    /// With the monitoring profile's Prometheus (left out of the chaos
    /// run, whose memory watch would see its samples pile up).
    monitoring: bool,
    robots: usize,
    /// Nodes of the registry's etcd cluster (0: the registry's redb file).
    etcd: usize,
    _reserved: [crate::ports::ReservedPort; 3],
}

/// Builds the images (the base made by deploy/base-image.sh where it is
/// missing), once per test that needs them.
pub(crate) fn build_images() {
    let built = Instant::now();
    run(Command::new(repo().join("deploy/images.sh")).current_dir(repo()));
    eprintln!("images built in {:.0} s", built.elapsed().as_secs_f64());
}

impl Fleet {
    pub(crate) fn new(name: &str) -> Fleet {
        let reserved = [crate::ports::reserve_port(), crate::ports::reserve_port(), crate::ports::reserve_port()];
        let (port, rest_port, prometheus_port) = (reserved[0].port, reserved[1].port, reserved[2].port);
        let project = format!("grip{name}{}", std::process::id());
        Fleet {
            dir: tempfile::tempdir().expect("tempdir"),
            project,
            port,
            rest_port,
            prometheus_port,
            monitoring: false,
            robots: ROBOTS.len(),
            etcd: 0,
            _reserved: reserved,
        }
    }

    /// The same fleet with the monitoring profile.
    pub(crate) fn monitored(mut self) -> Fleet {
        self.monitoring = true;
        self
    }

    /// The same fleet with `robots` robots and the registry over an
    /// etcd cluster of `nodes` containers (`ETCD=nodes deploy/fleet up`).
    pub(crate) fn sized(mut self, robots: usize, nodes: usize) -> Fleet {
        (self.robots, self.etcd) = (robots, nodes);
        self
    }

    /// `deploy/fleet VERB` for this fleet.
    pub(crate) fn script(&self, verb: &str) -> Command {
        let mut c = Command::new(repo().join("deploy/fleet"));
        c.arg(verb)
            .current_dir(repo())
            .env("GRIP_DEPLOY_DIR", self.dir.path())
            .env("GRIP_PROJECT", &self.project)
            .env("GRIP_PORT", self.port.to_string())
            .env("GRIP_REST_PORT", self.rest_port.to_string())
            .env("GRIP_PROMETHEUS_PORT", self.prometheus_port.to_string())
            .env("MONITORING", if self.monitoring { "1" } else { "0" })
            .env("ROBOTS", self.robots.to_string())
            .env("ETCD", self.etcd.to_string());
        c
    }

    pub(crate) fn compose(&self) -> Command {
        let mut c = Command::new("docker-compose");
        c.arg("-p").arg(&self.project).arg("-f").arg(self.dir.path().join("docker-compose.yml"));
        if self.monitoring {
            c.env("COMPOSE_PROFILES", "monitoring");
        }
        c
    }

    /// A GET of the monitoring profile's Prometheus HTTP API (`path` and
    /// its query parameters, URL-encoded here), its JSON `data`.
    pub(crate) fn prometheus(&self, path: &str, params: &[(&str, &str)]) -> serde_json::Value {
        let mut curl = Command::new("curl");
        curl.args(["-s", "-m", "10", "-G"]);
        for (k, v) in params {
            curl.arg("--data-urlencode").arg(format!("{k}={v}"));
        }
        let out = run(curl.arg(format!("http://127.0.0.1:{}/api/v1/{path}", self.prometheus_port)));
        let reply: serde_json::Value = serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|e| panic!("Prometheus /api/v1/{path}: {e}: {}", String::from_utf8_lossy(&out.stdout)));
        assert_eq!(reply["status"], "success", "Prometheus /api/v1/{path}: {reply}");
        reply["data"].clone()
    }

    /// The robots a Prometheus alert of this name is in `state` for.
    pub(crate) fn alerting(&self, alertname: &str, state: &str) -> Vec<String> {
        let data = self.prometheus("alerts", &[]);
        let mut robots: Vec<String> = data["alerts"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|a| a["labels"]["alertname"] == alertname && a["state"] == state)
            .filter_map(|a| a["labels"]["robot"].as_str().map(str::to_owned))
            .collect();
        robots.sort();
        robots
    }

    pub(crate) fn container(&self, service: &str) -> String {
        format!("{}_{service}_1", self.project)
    }

    /// (StartedAt, RestartCount) of every container of the fleet but `except`.
    pub(crate) fn starts(&self, except: &str) -> BTreeMap<String, String> {
        let ps = run(self.compose().args(["ps", "-q"]));
        let ids: Vec<String> = String::from_utf8_lossy(&ps.stdout).split_whitespace().map(str::to_owned).collect();
        let mut out = BTreeMap::new();
        for id in ids {
            let i = run(Command::new("docker").args(["inspect", "-f", "{{.Name}} {{.State.StartedAt}} {{.RestartCount}}", &id]));
            let line = String::from_utf8_lossy(&i.stdout).trim().to_owned();
            let (name, rest) = line.split_once(' ').unwrap_or((&line, ""));
            if !name.contains(&format!("_{except}_")) {
                out.insert(name.to_owned(), rest.to_owned());
            }
        }
        out
    }

    /// Health of one robot's services, asked from inside the robot (its
    /// on-board router's container, with the robot's own credentials).
    fn inside(&self, robot: &str) -> BTreeMap<String, Health> {
        let out = run(Command::new("docker").args([
            "exec",
            &self.container(&format!("{robot}-router")),
            "timeout",
            "20",
            "grip",
            "fleet",
            "status",
            "--json",
            "--zenoh-config",
            &format!("/etc/grip/zenoh/{robot}.json5"),
        ]));
        let status: serde_json::Value = serde_json::from_slice(&out.stdout).expect("fleet status --json");
        let list: Vec<Health> = serde_json::from_value(status["health"].clone()).expect("health list");
        list.into_iter().filter(|h| h.instance == robot).map(|h| (h.service.clone(), h)).collect()
    }

    /// The exit code of every death of `container` since unix time `since`
    /// (docker's `die` events): 137 for a SIGKILL, 128 + N for signal N.
    pub(crate) fn exit_codes(&self, container: &str, since: u64) -> Vec<i32> {
        let name = container.trim_start_matches('/');
        // Events of the current second may not be listed yet.
        std::thread::sleep(Duration::from_millis(1100));
        let until = unix_secs();
        let out = Command::new("docker")
            .args(["events", "--since", &since.to_string(), "--until", &until.to_string(), "--filter"])
            .arg(format!("container={name}"))
            .args(["--filter", "event=die", "--format", "{{.Actor.Attributes.exitCode}}"])
            .output();
        out.map(|o| String::from_utf8_lossy(&o.stdout).lines().filter_map(|l| l.trim().parse().ok()).collect()).unwrap_or_default()
    }

    /// Whether every death of `container` since unix time `since` was an
    /// on-board or fleet router stopping itself for a broken routing graph
    /// (`grip-router`'s watchdog, exit 75): the designed recovery from
    /// Zenoh 1.10's routing defect, not a fault of its own.
    pub(crate) fn only_watchdog_restarts(&self, container: &str, since: u64) -> bool {
        let codes = self.exit_codes(container, since);
        container.ends_with("router_1") && !codes.is_empty() && codes.iter().all(|c| *c == grip_router::BROKEN_GRAPH_EXIT)
    }

    /// Why a container stopped (the exit codes of its deaths since `since`,
    /// OOM kill) and its own last lines, `docker logs` of every start: what
    /// a test that saw an unexpected restart prints first, before the
    /// fleet's logs.
    pub(crate) fn post_mortem(&self, container: &str, since: u64) -> String {
        let name = container.trim_start_matches('/');
        let codes = self.exit_codes(name, since);
        let state = Command::new("docker")
            .args([
                "inspect",
                "-f",
                "exit code {{.State.ExitCode}}, OOM-killed {{.State.OOMKilled}}, restarts {{.RestartCount}}, error {{.State.Error}}",
                name,
            ])
            .output();
        let logs = Command::new("docker").args(["logs", "--tail", "80", name]).output();
        let text = |o: std::io::Result<std::process::Output>| {
            o.map(|o| format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))).unwrap_or_default()
        };
        format!("--- {name}: exit codes {codes:?}; {}--- its last lines:\n{}", text(state), text(logs))
    }

    /// What a failed check prints: first each container's distinct
    /// warnings and errors over the whole run (counted, with the time of
    /// the first and last), so the cause survives the failure output being
    /// cut short; then each container's last 30 lines.
    pub(crate) fn logs(&self) -> String {
        let text = |args: &[&str]| {
            let out = self.compose().args(args).output();
            out.map(|o| String::from_utf8_lossy(&o.stdout).into_owned()).unwrap_or_default()
        };
        format!("{}\n{}", log_digest(&text(&["logs", "--no-color"])), text(&["logs", "--no-color", "--tail", "30"]))
    }
}

/// The distinct WARN and ERROR lines of `docker-compose logs` (its
/// `container | line` form; the services' tracing lines start with a
/// timestamp, which is left out of the comparison), per container in the
/// order first seen, each with its count and the first and last time.
fn log_digest(logs: &str) -> String {
    struct Seen {
        count: usize,
        first: String,
        last: String,
    }
    let mut distinct: Vec<((String, String), Seen)> = Vec::new();
    let mut left_out: BTreeMap<String, usize> = BTreeMap::new();
    for line in logs.lines() {
        let line = strip_ansi(line);
        let Some((container, rest)) = line.split_once(" | ") else { continue };
        let rest = rest.trim_start();
        let (stamp, message) = match rest.split_once(' ') {
            Some((t, m)) if t.len() > 20 && t.as_bytes()[4] == b'-' && t.ends_with('Z') => (t, m.trim_start()),
            _ => ("", rest),
        };
        let alarming =
            message.starts_with("WARN") || message.starts_with("ERROR") || message.contains("panicked") || message.starts_with("Traceback");
        if !alarming {
            continue;
        }
        let key = (container.trim().to_owned(), message.to_owned());
        let shown = distinct.iter().filter(|((c, _), _)| *c == key.0).count();
        match distinct.iter_mut().find(|(k, _)| *k == key) {
            Some((_, seen)) => {
                seen.count += 1;
                seen.last = stamp.to_owned();
            }
            // A few per container: messages that carry changing values
            // would otherwise each be one.
            None if shown >= DIGEST_PER_CONTAINER => *left_out.entry(key.0).or_insert(0) += 1,
            None => distinct.push((key, Seen { count: 1, first: stamp.to_owned(), last: stamp.to_owned() })),
        }
    }
    let mut out = format!("--- warnings and errors over the whole run ({} distinct shown):\n", distinct.len());
    for ((container, message), seen) in &distinct {
        out.push_str(&format!("{container} | {}x {} .. {}: {message}\n", seen.count, seen.first, seen.last));
    }
    for (container, n) in &left_out {
        out.push_str(&format!("{container} | and {n} more lines of other warnings\n"));
    }
    out
}

/// `line` without terminal colour sequences (`ESC [ ... m`).
fn strip_ansi(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// The distinct warnings a failure message shows of one container.
const DIGEST_PER_CONTAINER: usize = 12;

#[test]
fn the_log_digest_counts_each_containers_distinct_warnings() {
    let logs = "\
router_1  | 2026-12-24T01:02:19.865253Z  WARN zenoh: link lost
router_1  | 2026-12-24T01:02:20.000000Z  INFO zenoh: fine
router_1  | \u{1b}[2m2026-12-24T01:02:21.100000Z\u{1b}[0m \u{1b}[33m WARN\u{1b}[0m zenoh: link lost
robot-1-estimator_1  | 2026-12-24T01:02:22.000000Z  WARN zenoh: link lost
robot-1-estimator_1  | thread 'main' panicked at src/x.rs:1:1:
";
    let digest = log_digest(logs);
    assert!(digest.contains("router_1 | 2x 2026-12-24T01:02:19.865253Z .. 2026-12-24T01:02:21.100000Z: WARN zenoh: link lost"), "{digest}");
    assert!(digest.contains("robot-1-estimator_1 | 1x"), "{digest}");
    assert!(digest.contains("panicked at src/x.rs"), "{digest}");
    assert!(!digest.contains("fine"), "{digest}");
    let many: String = (0..20).map(|i| format!("a_1  | 2026-12-24T01:02:19.865253Z  WARN value {i}\n")).collect();
    let digest = log_digest(&many);
    assert!(digest.contains("a_1 | and 8 more lines"), "{digest}");
    assert_eq!(digest.lines().filter(|l| l.contains("WARN value")).count(), DIGEST_PER_CONTAINER, "{digest}");
}

impl Drop for Fleet {
    fn drop(&mut self) {
        // A failed run's whole logs, where asked (a failure message keeps
        // only each container's last lines): GRIP_COMPOSE_LOGS=FILE.
        if let Some(path) = std::env::var_os("GRIP_COMPOSE_LOGS").filter(|_| std::thread::panicking()) {
            if let Ok(out) = self.compose().args(["logs", "--no-color", "--timestamps"]).output() {
                let _ = std::fs::write(&path, out.stdout);
            }
        }
        let _ = self.compose().args(["down", "-v", "--remove-orphans", "-t", "5"]).output();
    }
}

/// What the operator sees of the robots over the router.
#[derive(Default)]
pub(crate) struct Seen {
    tracer: Tracer,
    latencies_ms: Vec<f64>,
    /// Of each, the MPPI iteration alone.
    mppi_ms: Vec<f64>,
    first_plan: Option<Instant>,
    /// When each robot's last plan from odometry was seen.
    pub(crate) planned_since: BTreeMap<String, Instant>,
    max_x: BTreeMap<String, f64>,
}

pub(crate) type Subs = Vec<zenoh::pubsub::Subscriber<()>>;

pub(crate) async fn watch(session: &Session, seen: Arc<Mutex<Seen>>) -> Subs {
    let mut subs = Vec::new();
    let s = seen.clone();
    subs.push(
        session
            .declare_subscriber(format!("grip/{FLEET}/*/odom"))
            .callback(move |sample| {
                if let Ok(o) = decode::<Odometry>(&sample.payload().to_bytes()) {
                    let mut s = s.lock().unwrap_or_else(|p| p.into_inner());
                    s.tracer.on_odometry(&o.robot, o.stamp, Instant::now());
                    let x = s.max_x.entry(o.robot.clone()).or_insert(f64::MIN);
                    *x = x.max(o.pose.x);
                }
            })
            .await
            .expect("subscribe odom"),
    );
    let s = seen.clone();
    subs.push(
        session
            .declare_subscriber(format!("grip/{FLEET}/*/cmd"))
            .callback(move |sample| {
                if let Ok(c) = decode::<Twist>(&sample.payload().to_bytes()) {
                    s.lock().unwrap_or_else(|p| p.into_inner()).tracer.on_command(&c.robot, c.stamp, Instant::now());
                }
            })
            .await
            .expect("subscribe cmd"),
    );
    let s = seen;
    subs.push(
        session
            .declare_subscriber(format!("grip/{FLEET}/*/plan"))
            .callback(move |sample| {
                if let Ok(p) = decode::<PlanSummary>(&sample.payload().to_bytes()) {
                    let mut s = s.lock().unwrap_or_else(|p| p.into_inner());
                    if p.odometry_stamp.is_some() {
                        let now = Instant::now();
                        s.first_plan.get_or_insert(now);
                        s.planned_since.insert(p.robot.clone(), now);
                    }
                    if let Some(l) = s.tracer.on_plan(&p) {
                        s.latencies_ms.push(l.total_ms);
                        s.mppi_ms.push(l.compute_ms);
                    }
                }
            })
            .await
            .expect("subscribe plan"),
    );
    subs
}

pub(crate) async fn operator(dir: &Path) -> Session {
    let config = zenoh::Config::from_file(dir.join("zenoh/operator.json5")).expect("operator config");
    tokio::time::timeout(Duration::from_secs(60), zenoh::open(config))
        .await
        .expect("the router answers within 60 s")
        .expect("operator session")
}

pub(crate) async fn entries(session: &Session) -> BTreeMap<String, RegistryEntry> {
    let replies = get_all::<RegistryEntry>(session, &format!("grip/{FLEET}/registry/entry/*/*"), None, Duration::from_secs(2)).await;
    replies.into_iter().flatten().flatten().map(|(_, e)| (e.terrain.clone(), e)).collect()
}

pub(crate) async fn health(session: &Session, service: &str, robot: &str) -> Option<Health> {
    get_one::<Health>(session, &format!("grip/{FLEET}/health/{service}/{robot}"), None, Duration::from_secs(2)).await.ok()
}

pub(crate) fn counter(h: &Health, name: &str) -> u64 {
    h.counters.get(name).copied().unwrap_or(0)
}

/// Polls `check` every 500 ms until it gives a value or `limit` passes.
pub(crate) async fn within<T, F, Fut>(limit: Duration, what: &str, fleet: &Fleet, mut check: F) -> T
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let until = Instant::now() + limit;
    loop {
        if let Some(v) = check().await {
            return v;
        }
        if Instant::now() > until {
            panic!("{what}: not within {} s\n{}", limit.as_secs(), fleet.logs());
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_compose_fleet_comes_up_from_nothing_and_survives_its_faults() {
    build_images();
    let fleet = Fleet::new("test").monitored();
    let rest_port = fleet.rest_port;
    let up = Instant::now();
    run(&mut fleet.script("up"));
    let session = operator(fleet.dir.path()).await;
    let seen = Arc::new(Mutex::new(Seen::default()));
    let _subs = watch(&session, seen.clone()).await;
    let first = within(Duration::from_secs(90), "a first planned command", &fleet, || async {
        seen.lock().unwrap_or_else(|p| p.into_inner()).first_plan
    })
    .await;
    let to_first_plan = first.duration_since(up).as_secs_f64();

    // Least privilege, as deployed: no container runs as root, and each
    // sees its own certificate and key and the CA's certificate, nothing else.
    let mut services = vec!["router".to_owned(), "gateway".to_owned(), "registry".to_owned(), "prometheus".to_owned()];
    for robot in ROBOTS {
        services.extend(["router", "plant", "ingest", "estimator", "planner"].map(|s| format!("{robot}-{s}")));
    }
    for service in &services {
        let exec = |args: &[&str]| {
            let out = run(Command::new("docker").args(["exec", &fleet.container(service)]).args(args));
            String::from_utf8_lossy(&out.stdout).trim().to_owned()
        };
        assert_ne!(exec(&["id", "-u"]), "0", "{service} runs as root");
        let identity = service.strip_suffix("-router").unwrap_or(service);
        let mut want = vec!["ca.pem".to_owned(), format!("{identity}.key"), format!("{identity}.pem")];
        if service == "gateway" {
            want.push("gateway.token".to_owned());
        }
        // Prometheus only reads the gateway, with its token.
        if service == "prometheus" {
            want = vec!["gateway.token".to_owned()];
        }
        want.sort();
        let mut files: Vec<String> = exec(&["ls", "/etc/grip/tls"]).lines().map(str::to_owned).collect();
        files.sort();
        assert_eq!(files, want, "what {service} can read of the fleet's keys");
    }

    // The gateway is on the operators' network only: a robot's container
    // cannot open its port, by name or by address; the fleet router's
    // container (on both networks) can.
    let gateway_ip = {
        let network = format!("{}_operator", fleet.project);
        let format = format!("{{{{(index .NetworkSettings.Networks \"{network}\").IPAddress}}}}");
        let out = run(Command::new("docker").args(["inspect", "-f", &format, &fleet.container("gateway")]));
        String::from_utf8_lossy(&out.stdout).trim().to_owned()
    };
    assert!(gateway_ip.parse::<std::net::Ipv4Addr>().is_ok(), "the gateway's address on the operators' network: {gateway_ip:?}");
    let opens = |from: &str, host: &str| {
        let probe = format!("exec 3<>/dev/tcp/{host}/8000");
        let status = Command::new("docker")
            .args(["exec", &fleet.container(from), "timeout", "3", "bash", "-c", &probe])
            .stderr(std::process::Stdio::null())
            .status()
            .expect("docker exec");
        status.success()
    };
    assert!(opens("router", "gateway"), "the fleet router cannot reach the gateway: the check below would prove nothing");
    for robot_side in ["robot-1-router", "registry"] {
        for host in ["gateway", gateway_ip.as_str()] {
            assert!(!opens(robot_side, host), "{robot_side} (on the fleet network) opened the gateway's port at {host}");
        }
    }

    // Three robots drive, and the registry fuses what more than one of them learnt on ice.
    let ice = within(Duration::from_secs(180), "a fused ice entry from two robots", &fleet, || async {
        entries(&session).await.remove("ice").filter(|e| e.contributors.len() >= 2)
    })
    .await;
    eprintln!("ice entry: revision {} from {:?}", ice.revision, ice.contributors);
    let past_ice = || {
        let s = seen.lock().unwrap_or_else(|p| p.into_inner());
        (ROBOTS.iter().all(|r| s.max_x.get(*r).is_some_and(|x| *x > 18.0)), format!("{:?}", s.max_x))
    };
    let until = Instant::now() + Duration::from_secs(90);
    while !past_ice().0 {
        assert!(Instant::now() < until, "not every robot got past the ice (x > 18) in 90 s: farthest x {}\n{}", past_ice().1, fleet.logs());
        tokio::time::sleep(Duration::from_millis(500)).await;
    }

    // robot-3 is a ROS 2 robot (deploy's default, ros2-robots.json): what
    // got it past the ice came over its ROS topics (terrain on its
    // std_msgs/String topic, which grip's JSON plants do not have), and
    // ingest's copy of its odometry on grip's key is what the fleet sees.
    let ros_ingest = health(&session, "ingest", "robot-3").await.expect("robot-3's ingest answers");
    assert!(counter(&ros_ingest, "terrain.received") > 0 && counter(&ros_ingest, "ros2.odom_mirrored") > 0, "{ros_ingest:?}");
    assert_eq!(counter(&ros_ingest, "rejected.wrong_type_hash") + counter(&ros_ingest, "rejected.bad_cdr"), 0, "{ros_ingest:?}");
    let json_ingest = health(&session, "ingest", "robot-1").await.expect("robot-1's ingest answers");
    assert_eq!(counter(&json_ingest, "terrain.received"), 0, "robot-1 is not a ROS robot: {json_ingest:?}");

    // Operators over HTTP, with the gateway's token: the router's gateway
    // reads state, and nothing else; without the token, nothing.
    let token = std::fs::read_to_string(fleet.dir.path().join("tls/gateway.token")).expect("gateway token");
    let get = |path: &str, token: Option<&str>| {
        let mut curl = Command::new("curl");
        curl.args(["-s", "-m", "10", "-w", "\n%{http_code}"]);
        if let Some(t) = token {
            curl.args(["-H", &format!("Authorization: Bearer {}", t.trim())]);
        }
        let out = run(curl.arg(format!("http://127.0.0.1:{rest_port}/{path}")));
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let (body, code) = text.rsplit_once('\n').unwrap_or(("", ""));
        (code.to_owned(), body.to_owned())
    };
    let state_path = format!("grip/{FLEET}/robot-1/state");
    let (code, body) = get(&state_path, Some(&token));
    assert_eq!(code, "200", "GET state: {body}");
    let state: serde_json::Value = serde_json::from_str(&body).expect("state JSON");
    assert_eq!(state[0]["value"]["alpha"].as_array().map(Vec::len), Some(ice.alpha.len()), "GET state: {body}");
    assert_eq!(get(&state_path, None).0, "401", "the gateway answered without its token");
    let (code, _) = get(&format!("grip/{FLEET}/registry/contribute/robot-1"), Some(&token));
    assert_eq!(code, "403", "the gateway passed a registry write on");
    // The live page through the same router: its files to anyone (they
    // hold no data), its stream only with the token, and in the stream's
    // first frame every robot with an estimate and the router's health.
    let (code, page) = get("", None);
    assert!(code == "200" && page.contains("app.js"), "GET /: {code} {page}");
    assert_eq!(get("events", None).0, "401", "the page's stream answered without the token");
    let stream = Command::new("curl")
        .args(["-s", "-N", "-m", "4", "-H", &format!("Authorization: Bearer {}", token.trim())])
        .arg(format!("http://127.0.0.1:{rest_port}/events"))
        .output()
        .expect("curl");
    let text = String::from_utf8_lossy(&stream.stdout);
    let snapshot: serde_json::Value = text
        .lines()
        .find_map(|l| l.strip_prefix("data: "))
        .and_then(|d| serde_json::from_str(d).ok())
        .unwrap_or_else(|| panic!("no snapshot on /events: {text}"));
    assert_eq!(snapshot["kind"], "snapshot", "{snapshot}");
    for robot in ROBOTS {
        let alpha = snapshot["robots"][robot]["estimate"]["alpha"].as_array().map(Vec::len);
        assert_eq!(alpha, Some(ice.alpha.len()), "{robot} has no estimate on the page's stream: {snapshot}");
    }
    assert_eq!(snapshot["services"]["router/router"]["status"], "ok", "the router's health is not on the page's stream: {snapshot}");

    // robot-2's own rates before the cut, the yardstick for its rates
    // during it: how often a robot plans and learns depends on the CPU
    // (three robots on two cores: ~5 Hz on a Zen 1, 10 Hz on faster ones),
    // not on the network, which is what the cut tests.
    let (b0, base0) = (Instant::now(), fleet.inside("robot-2"));

    // The registry SIGKILLed mid-run: every acknowledged entry is back.
    let before = entries(&session).await;
    run(fleet.compose().args(["kill", "-s", "SIGKILL", "registry"]));
    run(fleet.compose().args(["start", "registry"]));
    let after = within(Duration::from_secs(30), "the registry answering after SIGKILL", &fleet, || async {
        let e = entries(&session).await;
        (!e.is_empty()).then_some(e)
    })
    .await;
    for (terrain, entry) in &before {
        let now = after.get(terrain).unwrap_or_else(|| panic!("entry {terrain} lost in the SIGKILL"));
        assert!(now.revision >= entry.revision, "{terrain}: revision {} went back to {}", entry.revision, now.revision);
        if now.revision == entry.revision {
            assert_eq!(now.alpha, entry.alpha, "{terrain}: same revision, other alpha");
        }
    }

    // robot-2 cut off the fleet network for 30 s: it goes on alone (seen from
    // inside the robot, over its own router), then catches up.
    tokio::time::sleep(Duration::from_secs(10).saturating_sub(b0.elapsed())).await;
    let (b1, base1) = (Instant::now(), fleet.inside("robot-2"));
    let base_s = b1.duration_since(b0).as_secs_f64();
    let rate_before = |service: &str, name: &str| (counter(&base1[service], name) as f64 - counter(&base0[service], name) as f64) / base_s;
    let (plan_rate, update_rate) = (rate_before("planner", "iterations"), rate_before("estimator", "updates"));
    assert!(
        plan_rate > 0.0 && update_rate > 0.0,
        "before the cut robot-2 planned {plan_rate:.1} and adapted {update_rate:.1} times a second"
    );
    let network = format!("{}_fleet", fleet.project);
    let onboard = fleet.container("robot-2-router");
    run(Command::new("docker").args(["network", "disconnect", &network, &onboard]));
    let cut = Instant::now();
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert!(health(&session, "planner", "robot-2").await.is_none(), "robot-2 still answers through a cut network");
    let (t0, inside0) = (Instant::now(), fleet.inside("robot-2"));
    tokio::time::sleep(Duration::from_secs(28).saturating_sub(cut.elapsed())).await;
    let (t1, inside1) = (Instant::now(), fleet.inside("robot-2"));
    run(Command::new("docker").args(["network", "connect", &network, &onboard]));
    let cut_s = cut.elapsed().as_secs_f64();
    let apart = t1.duration_since(t0).as_secs_f64();
    let grew = |service: &str, name: &str| counter(&inside1[service], name) - counter(&inside0[service], name);
    let (iterations, updates) = (grew("planner", "iterations"), grew("estimator", "updates"));
    let (plan_cut, update_cut) = (iterations as f64 / apart, updates as f64 / apart);
    assert!(plan_cut >= 0.6 * plan_rate, "cut off, robot-2 planned {plan_cut:.1} times a second, {plan_rate:.1} before the cut");
    assert!(
        update_cut >= 0.6 * update_rate,
        "cut off, robot-2 adapted on {update_cut:.1} transitions a second, {update_rate:.1} before the cut"
    );
    assert!(grew("estimator", "contributions.unacknowledged") > 0, "cut off, robot-2 never tried the registry");
    let pending = |h: &Health| h.gauges.get("contributions.pending").copied().unwrap_or(0.0);
    assert!(pending(&inside1["estimator"]) > 0.0, "cut off, robot-2 kept no contribution to hand over");
    // Caught up: what robot-2 kept is handed over and answered (the registry
    // may refuse one that drifted from what the fleet learnt meanwhile: the
    // consistency gate, with its reason, is an answer too).
    let answered = |h: &Health| counter(h, "contributions.acknowledged") + counter(h, "contributions.refused");
    let before = answered(&inside1["estimator"]);
    let after = within(Duration::from_secs(60), "robot-2's kept contributions answered after the partition", &fleet, || async {
        let h = health(&session, "estimator", "robot-2").await?;
        (answered(&h) > before && pending(&h) == 0.0).then_some(h)
    })
    .await;
    // Merged or refused (printed below; docs/fleet.md keeps the figures).
    let grown = |name: &str| counter(&after, name).saturating_sub(counter(&inside1["estimator"], name));
    let (merged, refused) = (grown("contributions.acknowledged"), grown("contributions.refused"));
    let rejoin_s = cut.elapsed().as_secs_f64() - cut_s;

    // The router restarted: everything reconnects by itself.
    let starts = fleet.starts("router");
    let restarted = Instant::now();
    let restarted_unix = unix_secs();
    run(fleet.compose().args(["restart", "-t", "5", "router"]));
    drop(_subs);
    let _ = session.close().await;
    let session = operator(fleet.dir.path()).await;
    let seen2 = Arc::new(Mutex::new(Seen::default()));
    let _subs2 = watch(&session, seen2.clone()).await;
    within(Duration::from_secs(60), "every robot planning and the registry answering after the router restart", &fleet, || async {
        let all_plan = {
            let s = seen2.lock().unwrap_or_else(|p| p.into_inner());
            ROBOTS.iter().all(|r| s.planned_since.contains_key(*r))
        };
        (all_plan && !entries(&session).await.is_empty()).then_some(())
    })
    .await;
    let reconnect_s = restarted.elapsed().as_secs_f64();
    // No service restarted along with the router; an on-board router may
    // have stopped itself for a broken routing graph and come back (its
    // watchdog, the known upstream defect), which is reported.
    let after = fleet.starts("router");
    let moved: Vec<&String> = starts.iter().filter(|(name, start)| after.get(*name) != Some(start)).map(|(n, _)| n).collect();
    let (healed, other): (Vec<&String>, Vec<&String>) =
        moved.into_iter().partition(|name| fleet.only_watchdog_restarts(name, restarted_unix));
    if !healed.is_empty() {
        eprintln!("KNOWN UPSTREAM DEFECT (Zenoh 1.10 routing graph): {healed:?} stopped for a broken graph and came back");
    }
    let post_mortems: Vec<String> = other.iter().map(|name| fleet.post_mortem(name, restarted_unix)).collect();
    assert!(other.is_empty(), "restarted along with the router: {other:?}\n{}", post_mortems.join("\n"));

    // Monitoring: the real Prometheus scrapes the gateway, and robot-3's
    // planner SIGKILLed fires GripRobotNotPlanning for robot-3 alone, which
    // clears once the planner is back.
    // After the router restart, not before it: with the planner killed
    // and started just before the restart, an on-board router's Zenoh
    // routing broke at the restart in two runs of five (docs/reliability.md).
    // The router has just restarted: Prometheus's last scrape may be older.
    within(Duration::from_secs(60), "Prometheus scraping the gateway and seeing every robot planning", &fleet, || async {
        let up = fleet.prometheus("targets", &[("state", "active")]);
        if up["activeTargets"][0]["health"] != "up" {
            return None;
        }
        let planning = fleet.prometheus("query", &[("query", "grip_robot_plan_age_seconds < 5")]);
        let mut robots: Vec<&str> =
            planning["result"].as_array().into_iter().flatten().filter_map(|r| r["metric"]["robot"].as_str()).collect();
        robots.sort();
        (robots == ROBOTS).then_some(())
    })
    .await;
    assert!(
        fleet.alerting("GripRobotNotPlanning", "firing").is_empty(),
        "GripRobotNotPlanning firing before the planner is killed: {}",
        fleet.prometheus("alerts", &[])
    );
    run(fleet.compose().args(["kill", "-s", "SIGKILL", "robot-3-planner"]));
    let killed = Instant::now();
    let firing = within(Duration::from_secs(90), "GripRobotNotPlanning firing for robot-3", &fleet, || async {
        let firing = fleet.alerting("GripRobotNotPlanning", "firing");
        (!firing.is_empty()).then_some(firing)
    })
    .await;
    let to_alert_s = killed.elapsed().as_secs_f64();
    assert_eq!(firing, ["robot-3"], "the alert names other robots than the one whose planner died");
    // Every rule evaluates on the real metrics (a rule can be valid and
    // still fail on them: two series of one label set, say).
    let groups = fleet.prometheus("rules", &[]);
    let rules: Vec<&serde_json::Value> =
        groups["groups"].as_array().into_iter().flatten().flat_map(|g| g["rules"].as_array().into_iter().flatten()).collect();
    assert!(rules.len() >= 7 && rules.iter().all(|r| r["health"] == "ok"), "a rule fails to evaluate: {groups}");
    run(fleet.compose().args(["start", "robot-3-planner"]));
    let restarted_planner = Instant::now();
    within(Duration::from_secs(90), "GripRobotNotPlanning clearing once robot-3's planner is back", &fleet, || async {
        fleet.alerting("GripRobotNotPlanning", "firing").is_empty().then_some(())
    })
    .await;
    let to_clear_s = restarted_planner.elapsed().as_secs_f64();

    // down, then up again: the registry's volume keeps every entry.
    let kept = entries(&session).await;
    drop(_subs2);
    let _ = session.close().await;
    run(&mut fleet.script("down"));
    run(&mut fleet.script("up"));
    let session = operator(fleet.dir.path()).await;
    let back = within(Duration::from_secs(60), "the registry's entries after down and up", &fleet, || async {
        let e = entries(&session).await;
        (e.len() >= kept.len()).then_some(e)
    })
    .await;
    for (terrain, entry) in &kept {
        assert!(back.get(terrain).is_some_and(|e| e.revision >= entry.revision), "{terrain} did not survive down/up");
    }

    let (latencies, mppi) = {
        let s = seen.lock().unwrap_or_else(|p| p.into_inner());
        (s.latencies_ms.clone(), s.mppi_ms.clone())
    };
    assert!(latencies.len() > 100, "only {} commands traced to their odometry", latencies.len());
    eprintln!(
        "compose fleet: up -> first planned command {to_first_plan:.1} s; odometry -> command through the router p50 {:.1} ms, p99 {:.1} ms ({} commands; of it MPPI p50 {:.1} ms, p99 {:.1} ms); partition {cut_s:.0} s: {iterations} plans and {updates} updates in {apart:.0} s cut off, contributions answered {rejoin_s:.1} s after rejoining ({merged} fused, {refused} refused); planner killed -> Prometheus alert {to_alert_s:.0} s, cleared {to_clear_s:.0} s after its restart; router restart -> all planning {reconnect_s:.1} s",
        quantile_nearest_rank(&latencies, 0.5),
        quantile_nearest_rank(&latencies, 0.99),
        latencies.len(),
        quantile_nearest_rank(&mppi, 0.5),
        quantile_nearest_rank(&mppi, 0.99)
    );
}
