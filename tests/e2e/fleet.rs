//! The fleet as separate OS processes on loopback: plant, ingest,
//! estimator, registry and planner binaries, each its own Zenoh peer.
//! Two robots drive over grass onto ice; robot-b reaches the ice after
//! robot-a has reported it, is seeded from the registry, and predicts
//! better in its first 2 s there than robot-a did. Then: bad input on every
//! subscribed key changes nothing and kills nothing, and the registry
//! keeps every acknowledged entry across kill -9.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::ports::{reserve_port, ReservedPort};
use grip::recorder::{segments, Recorder};
use grip_proto::msg::*;
use grip_proto::{encode, Keys, SCHEMA_VERSION};
use grip_runtime::net::{zenoh_config, Role};
use grip_runtime::{get_one, NetworkArgs};
use grip_testkit::bins::bin;
use grip_testkit::children::{log_tails, Children};
use grip_testkit::wait::until;
use grip_world::{Region, RobotSpec, Scenario};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const FLEET: &str = "e2e";

/// Starts a grip-router of `fleet` on a reserved port as the child `router`,
/// and writes `dir/client.json5`: a Zenoh client of it, as deployed (two
/// peers that connect to one router are not routed to each other). Returns
/// the port, held until dropped, and the client configuration's path.
pub(crate) fn router_and_client_config(dir: &Path, fleet: &str, procs: &mut Children) -> (ReservedPort, PathBuf) {
    let port = reserve_port();
    let router = endpoint(port.port);
    let args = ["--fleet", fleet, "--listen", &router].map(str::to_owned);
    procs.spawn(dir, "router", bin("grip-router"), &args);
    let client = serde_json::json!({ "mode": "client", "connect": { "endpoints": [router], "exit_on_failure": false, "timeout_ms": -1 },
                                     "scouting": { "multicast": { "enabled": false } } });
    let path = dir.join("client.json5");
    std::fs::write(&path, client.to_string()).unwrap();
    (port, path)
}

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

fn scenario() -> Scenario {
    let mut s = Scenario::demo();
    s.name = "e2e".into();
    s.regions = vec![Region::rect("ice", 0.08, [5.0, -20.0], [40.0, 20.0])];
    s.obstacles.clear();
    // Weaving keeps the yaw rate changing, which is where ice shows.
    let weave = |y0: f64| (1..=12).map(|i| [3.0 * i as f64, y0 + if i % 2 == 0 { 1.5 } else { -1.5 }]).collect::<Vec<_>>();
    s.robots = vec![
        RobotSpec { name: "robot-a".into(), start: [0.0, 0.0, 0.0], waypoints: weave(0.0), start_delay: 0.0, payload: 0.0 },
        RobotSpec { name: "robot-b".into(), start: [0.0, 6.0, 0.0], waypoints: weave(6.0), start_delay: 14.0, payload: 0.0 },
    ];
    s
}

struct Fleet {
    /// First, so it drops first: its children die, and on a failure print
    /// their logs, while `dir` still holds them.
    procs: Children,
    dir: tempfile::TempDir,
    /// Held while the fleet lives: one each for services 0-4, one for the test.
    ports: Vec<ReservedPort>,
}

impl Fleet {
    fn args(&self, me: usize) -> Vec<String> {
        let mut a = vec!["--fleet".into(), FLEET.into(), "--listen".into(), endpoint(self.ports[me].port)];
        for (i, p) in self.ports.iter().enumerate() {
            if i != me {
                a.extend(["--connect".into(), endpoint(p.port)]);
            }
        }
        a
    }

    fn spawn(&mut self, name: &str, me: usize, extra: &[String]) {
        assert!(["registry", "estimator", "ingest", "planner", "plant"].contains(&name), "no service {name}");
        let exe = bin(&format!("grip-{name}"));
        let args = [self.args(me), extra.to_vec()].concat();
        self.procs.spawn(self.dir.path(), name, exe, &args);
    }

    fn kill9(&mut self, name: &str) {
        self.procs.kill9(name);
    }

    fn logs(&self) -> String {
        log_tails(self.dir.path(), &["registry", "estimator", "ingest", "planner", "plant"], 15)
    }

    fn grip(&self, args: &[&str]) -> String {
        self.try_grip(args).unwrap_or_else(|e| panic!("grip {args:?} failed: {e}{}", self.logs()))
    }

    /// `grip ARGS` against this fleet: its stdout, or its stderr when it failed.
    fn try_grip(&self, args: &[&str]) -> Result<String, String> {
        let mut cmd = Command::new(bin("grip"));
        cmd.args(args).args(["--fleet", FLEET]);
        for p in &self.ports {
            cmd.args(["--connect", &endpoint(p.port)]);
        }
        let out = cmd.output().unwrap();
        if out.status.success() {
            Ok(String::from_utf8(out.stdout).unwrap())
        } else {
            Err(String::from_utf8_lossy(&out.stderr).into_owned())
        }
    }
}

fn path_arg(p: &Path) -> String {
    p.display().to_string()
}

async fn state(session: &zenoh::Session, keys: &Keys, robot: &str) -> EstimatorState {
    get_one(session, &keys.state(robot).unwrap(), None, Duration::from_secs(3)).await.unwrap()
}

async fn health(session: &zenoh::Session, keys: &Keys, service: &str) -> Health {
    get_one(session, &keys.health(service, service).unwrap(), None, Duration::from_secs(3)).await.unwrap()
}

fn rejected(h: &Health) -> u64 {
    h.counters.iter().filter(|(k, _)| k.starts_with("rejected.")).map(|(_, v)| v).sum()
}

#[test]
fn reserved_ports_are_distinct_below_the_ephemeral_range_and_held() {
    let ephemeral_floor = crate::ports::ephemeral_floor();
    let held: Vec<ReservedPort> = (0..50).map(|_| reserve_port()).collect();
    let mut ports: Vec<u16> = held.iter().map(|r| r.port).collect();
    assert!(ports.iter().all(|p| (10_000..ephemeral_floor).contains(p)), "{ports:?}");
    ports.sort_unstable();
    ports.dedup();
    assert_eq!(ports.len(), 50, "a port was handed out twice while held");
    // While held, its lock file cannot be taken by another reservation.
    let lock = std::fs::File::open(std::env::temp_dir().join("grip-test-ports").join(format!("{}.lock", held[0].port))).unwrap();
    assert!(lock.try_lock().is_err(), "port {} is not locked while held", held[0].port);
    let first = held[0].port;
    drop(held);
    assert!(lock.try_lock().is_ok(), "port {first} still locked after its guard was dropped");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_robots_share_ice_through_the_registry_as_separate_processes() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model");
    let checkpoint = grip::fleet::embedded_model().unwrap();
    checkpoint.save(&model).unwrap();
    let scenario_path: PathBuf = dir.path().join("scenario.json");
    std::fs::write(&scenario_path, serde_json::to_string(&scenario()).unwrap()).unwrap();
    let db = dir.path().join("registry.redb");
    let ports = (0..6).map(|_| reserve_port()).collect();
    let mut fleet = Fleet { dir, ports, procs: Children::default() };
    let (m, sc, robots) = (path_arg(&model), path_arg(&scenario_path), ["--robot", "robot-a", "--robot", "robot-b"].map(String::from));
    let registry_args = vec!["--db".into(), path_arg(&db), "--model".into(), checkpoint.id().to_string()];
    fleet.spawn("registry", 0, &registry_args);
    fleet.spawn("estimator", 1, &[vec!["--model".into(), m.clone()], robots.to_vec()].concat());
    fleet.spawn("ingest", 2, &robots);
    fleet.spawn("planner", 3, &[vec!["--model".into(), m.clone(), "--scenario".into(), sc.clone()], robots.to_vec()].concat());

    // This test is a peer too: it records estimates and sends bad input.
    let net = NetworkArgs {
        zenoh_config: None,
        listen: vec![endpoint(fleet.ports[5].port)],
        connect: fleet.ports[..5].iter().map(|p| endpoint(p.port)).collect(),
    };
    let session = zenoh::open(zenoh_config(&net, Role::Listen).unwrap()).await.unwrap();
    let keys = Keys::new(FLEET).unwrap();
    let recorder = Recorder::start(&session, &keys, &["robot-a".to_owned(), "robot-b".to_owned()]).await.unwrap();
    // Everyone up before the robots move.
    let deadline = Instant::now() + Duration::from_secs(20);
    for service in ["registry", "estimator", "ingest", "planner"] {
        while get_one::<Health>(&session, &keys.health(service, service).unwrap(), None, Duration::from_millis(500)).await.is_err() {
            assert!(Instant::now() < deadline, "{service} never answered health\n{}", fleet.logs());
        }
    }
    fleet.spawn("plant", 4, &["--scenario".into(), sc]);

    // robot-a is on the ice from ~6 s and reports it every ~3 s; robot-b
    // follows from ~19 s. Give it 4 s there: at least 27 s, longer (up to
    // 60 s) when a loaded machine slows the robots down.
    let started = Instant::now();
    loop {
        tokio::time::sleep(Duration::from_secs(1)).await;
        let on_ice = segments(&recorder.snapshot())
            .iter()
            .find(|s| s.robot == "robot-b" && s.terrain.as_deref() == Some("ice"))
            .map_or(0, |s| s.samples);
        let waited = started.elapsed();
        if (waited >= Duration::from_secs(27) && on_ice >= 40) || waited >= Duration::from_secs(60) {
            break;
        }
    }
    assert!(fleet.procs.dead().is_empty(), "died: {:?}\n{}", fleet.procs.dead(), fleet.logs());
    let records = recorder.snapshot();
    let segs = segments(&records);
    let ice = |robot: &str| segs.iter().find(|s| s.robot == robot && s.terrain.as_deref() == Some("ice")).cloned();
    let (a, b) = (ice("robot-a"), ice("robot-b"));
    let (Some(a), Some(b)) = (a, b) else { panic!("a robot never reached the ice: {segs:#?}\n{}", fleet.logs()) };
    assert!(a.samples > 40 && b.samples >= 20, "{segs:#?}");
    assert!(a.later_error < a.first_window_error, "robot-a's error did not drop on ice: {a:?}");
    assert!(a.seeded_from.is_none(), "robot-a was first on the ice and had nothing to be seeded from: {a:?}");
    assert_eq!(b.seeded_from.as_deref(), Some("ice"), "robot-b was not seeded: {segs:#?}\n{}", fleet.logs());
    // Each robot's first transition on the ice is predicted as grass (the
    // label arrives with it); the windows start after it. Issue 18's goal:
    // at most a fifth. Printed on failure: the first 2 s per transition,
    // "s" where the estimate was seeded.
    let first_errors = |robot: &str| {
        records
            .iter()
            .filter(|r| r.robot == robot && r.terrain.as_deref() == Some("ice"))
            .take(1 + grip_eval::metrics::FIRST_WINDOW)
            .map(|r| format!("{:.1e}{}", r.prediction_error, if r.seeded_from.is_some() { "s" } else { "" }))
            .collect::<Vec<_>>()
            .join(" ")
    };
    assert!(
        b.first_window_error < 0.2 * a.first_window_error,
        "seeded robot-b's first 2 s on ice ({:.3e}) not measurably better than robot-a's ({:.3e})\nrobot-a: {}\nrobot-b: {}",
        b.first_window_error,
        a.first_window_error,
        first_errors("robot-a"),
        first_errors("robot-b")
    );
    eprintln!("first 2 s on ice: robot-a {:.3e}, seeded robot-b {:.3e}", a.first_window_error, b.first_window_error);

    // Operators see alpha and P of both robots.
    let k = checkpoint.model.num_basis();
    for robot in ["robot-a", "robot-b"] {
        let out = fleet.grip(&["query", robot, "--json"]);
        let st: EstimatorState = serde_json::from_str(&out).unwrap();
        assert_eq!((st.alpha.len(), st.covariance.len()), (k, k * k), "{out}");
        assert!(st.alpha.iter().any(|v| *v != 0.0));
    }
    // `grip watch` for scripts: one JSON object a line; piped, the view
    // has no terminal escapes.
    let lines = fleet.grip(&["watch", "robot-a", "--json", "--count", "3"]);
    let estimates: Vec<CoeffEstimate> = lines
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap_or_else(|e| panic!("not one JSON object a line ({e}): {l}")))
        .filter_map(|v| v.get("coeffs").map(|c| serde_json::from_value(c.clone()).unwrap()))
        .collect();
    assert_eq!(estimates.len(), 3, "{lines}");
    assert!(estimates.iter().all(|e| e.robot == "robot-a" && e.alpha.len() == k), "{lines}");
    let view = fleet.grip(&["watch", "robot-a", "--count", "2"]);
    assert!(view.contains("alpha") && !view.contains('\x1b'), "{view:?}");

    // Freeze the fleet (no more odometry), then throw bad input at every key.
    fleet.kill9("plant");
    // Settled: the estimator has taken every transition ingest published.
    let counter = |h: &Health, name: &str| h.counters.get(name).copied().unwrap_or(0);
    let (s, k) = (&session, &keys);
    until(
        || async move {
            let (ingest, estimator) = (health(s, k, "ingest").await, health(s, k, "estimator").await);
            counter(&ingest, "transitions.published") == counter(&estimator, "transitions.received")
        },
        Duration::from_secs(20),
        "the estimator to receive every transition ingest published",
    )
    .await;
    let before_a = state(&session, &keys, "robot-a").await;
    let entries_before = fleet.grip(&["registry", "list", "--json"]);
    let before: Vec<RegistryEntry> = serde_json::from_str(&entries_before).unwrap();
    assert!(before.iter().any(|e| e.terrain == "ice" && e.contributors.contains(&"robot-a".to_owned())), "{entries_before}");
    let rejected_before: Vec<u64> =
        futures_join(&session, &keys, &["ingest", "estimator", "registry", "planner"]).await.iter().map(rejected).collect();

    let huge = vec![b'['; 2 << 20];
    let nan_transition = String::from_utf8(encode(&Transition {
        schema_version: SCHEMA_VERSION,
        robot: "robot-a".into(),
        seq: 1_000_000,
        stamp: 1e9,
        dt: 0.1,
        state: vec![0.0; 6],
        control: vec![0.0; 2],
        next: vec![0.0; 6],
        terrain: None,
    }))
    .unwrap()
    .replace("\"dt\":0.1", "\"dt\":NaN");
    let wrong_size = String::from_utf8(encode(&Transition {
        schema_version: SCHEMA_VERSION,
        robot: "robot-a".into(),
        seq: 1_000_001,
        stamp: 1e9,
        dt: 0.1,
        state: vec![0.0; 5],
        control: vec![0.0; 2],
        next: vec![0.0; 6],
        terrain: None,
    }))
    .unwrap();
    let garbage: Vec<Vec<u8>> =
        vec![b"\x00\xffgarbage".to_vec(), b"{\"robot\": 3}".to_vec(), nan_transition.into_bytes(), wrong_size.into_bytes(), huge];
    for leaf in ["odom", "cmd_applied", "transition", "cmd", "goal", "coeffs"] {
        let key = keys.any_robot(leaf).replace('*', "robot-a");
        for g in &garbage {
            session.put(&key, g.clone()).await.unwrap();
        }
    }
    let mut wrong_model = Contribution {
        schema_version: SCHEMA_VERSION,
        model_id: grip_proto::ModelId::from_digest(&[7; 16]),
        terrain: "ice".into(),
        robot: "intruder".into(),
        alpha: before[0].alpha.clone(),
        covariance: before[0].covariance.clone(),
        samples: 100,
        stamp: 0.0,
        fit: None,
    };
    for g in garbage.iter().cloned().chain([encode(&wrong_model)]) {
        let r = get_one::<ContributionAck>(&session, &keys.registry_contribute("intruder").unwrap(), Some(g), Duration::from_secs(2)).await;
        if let Ok(ack) = r {
            assert!(matches!(ack.outcome, ContributionOutcome::Rejected(_)), "{ack:?}");
        }
    }
    wrong_model.model_id = checkpoint.id().clone();
    wrong_model.alpha.iter_mut().for_each(|a| *a += 1e6);
    let contribute_as = |robot: &str| keys.registry_contribute(robot).unwrap();
    let ack =
        get_one::<ContributionAck>(&session, &contribute_as("intruder"), Some(encode(&wrong_model)), Duration::from_secs(2)).await.unwrap();
    assert!(matches!(ack.outcome, ContributionOutcome::Rejected(_)), "an inconsistent contribution was fused: {ack:?}");
    // Posing as robot-a with robot-a's own entry: refused, the key names the sender.
    let impostor = Contribution { robot: "robot-a".into(), alpha: before[0].alpha.clone(), ..wrong_model.clone() };
    let ack =
        get_one::<ContributionAck>(&session, &contribute_as("intruder"), Some(encode(&impostor)), Duration::from_secs(2)).await.unwrap();
    assert!(matches!(&ack.outcome, ContributionOutcome::Rejected(why) if why.starts_with("wrong_robot")), "{ack:?}");
    // Handled: every service has counted the bad input it was sent.
    let (services, rejected_earlier) = (["ingest", "estimator", "registry", "planner"], &rejected_before);
    until(
        || async move {
            let now = futures_join(s, k, &services).await;
            now.iter().zip(rejected_earlier).all(|(h, before)| rejected(h) >= before + 4)
        },
        Duration::from_secs(20),
        "every service to count the bad input",
    )
    .await;

    assert!(fleet.procs.dead().iter().all(|n| n == "plant"), "bad input killed {:?}\n{}", fleet.procs.dead(), fleet.logs());
    let after_a = state(&session, &keys, "robot-a").await;
    assert_eq!((&after_a.alpha, &after_a.covariance, after_a.last_seq), (&before_a.alpha, &before_a.covariance, before_a.last_seq));
    let entries_after: Vec<RegistryEntry> = serde_json::from_str(&fleet.grip(&["registry", "list", "--json"])).unwrap();
    assert_eq!(entries_after, before, "bad input changed the registry");
    let rejected_after: Vec<u64> =
        futures_join(&session, &keys, &["ingest", "estimator", "registry", "planner"]).await.iter().map(rejected).collect();
    for (i, service) in ["ingest", "estimator", "registry", "planner"].iter().enumerate() {
        assert!(
            rejected_after[i] >= rejected_before[i] + 4,
            "{service} counted {} -> {} rejections",
            rejected_before[i],
            rejected_after[i]
        );
    }

    // kill -9 the registry: every acknowledged entry survives the restart.
    fleet.kill9("registry");
    fleet.spawn("registry", 0, &registry_args);
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        // Until the new registry is up, nothing answers: an error, retried.
        let out = fleet.try_grip(&["registry", "list", "--json"]).unwrap_or_else(|e| e);
        if serde_json::from_str::<Vec<RegistryEntry>>(&out).is_ok_and(|entries| entries == before) {
            break;
        }
        assert!(Instant::now() < deadline, "registry after kill -9 lists {out}, expected {entries_before}");
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    session.close().await.unwrap();
}

async fn futures_join(session: &zenoh::Session, keys: &Keys, services: &[&str]) -> Vec<Health> {
    let mut out = Vec::new();
    for s in services {
        out.push(health(session, keys, s).await);
    }
    out
}
