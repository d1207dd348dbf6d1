//! The fleet load generator (`grip fleet synthetic --as-plants`, what
//! `docs/scripts/fleet_scale.sh` runs at 10 to 1,000 robots) in its short
//! form: three synthetic robots' plants through a router, with the real
//! ingest, estimator and registry as processes; the generator stops by
//! itself and its summary must show every robot estimated, with latencies
//! taken from estimates the services really sent.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::fleet::router_and_client_config;
use grip_testkit::bins::bin;
use grip_testkit::children::{log_tails, Children};
use grip_testkit::repo;
use serde_json::Value;
use std::process::Command;
use std::time::{Duration, Instant};

const FLEET: &str = "scale";

#[test]
fn the_load_generator_drives_the_real_services_and_times_their_estimates() {
    let dir = tempfile::tempdir().unwrap();
    let s = |v: &str| v.to_owned();
    let mut procs = Children::default();
    let (_router_port, client_config) = router_and_client_config(dir.path(), FLEET, &mut procs);
    let fleet = [s("--fleet"), s(FLEET)];
    let common = [fleet.to_vec(), vec![s("--zenoh-config"), client_config.display().to_string()]].concat();
    let model = repo().join("models/sim-fe").display().to_string();
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(format!("{model}/manifest.json")).unwrap()).unwrap();
    let db = dir.path().join("registry.redb").display().to_string();
    let registry = [common.clone(), vec![s("--db"), db, s("--model"), manifest["model_id"].as_str().unwrap().to_owned(), s("--no-backup")]];
    procs.spawn(dir.path(), "registry", bin("grip-registry"), &registry.concat());
    procs.spawn(dir.path(), "ingest", bin("grip-ingest"), &common);
    procs.spawn(dir.path(), "estimator", bin("grip-estimator"), &[common.clone(), vec![s("--model"), s(&model)]].concat());
    let logs = || log_tails(dir.path(), &["router", "registry", "ingest", "estimator"], 15);

    // Load only once the three services are alive, so that every robot's
    // estimates can come back however slowly the processes start.
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        let out = Command::new(bin("grip")).args([&[s("fleet"), s("status"), s("--json")], &common[..]].concat()).output().unwrap();
        let status: Value = serde_json::from_slice(&out.stdout).unwrap_or(Value::Null);
        let alive: Vec<&str> = status["alive"].as_array().into_iter().flatten().filter_map(Value::as_str).collect();
        if ["ingest", "estimator", "registry"].iter().all(|svc| alive.iter().any(|k| k.contains(&format!("/alive/{svc}/")))) {
            break;
        }
        assert!(procs.dead().is_empty(), "a service died: {:?}\n{}", procs.dead(), logs());
        assert!(Instant::now() < deadline, "the services never came alive: {alive:?}\n{}", logs());
        std::thread::sleep(Duration::from_millis(300));
    }
    let generator =
        [vec![s("fleet"), s("synthetic"), s("--robots"), s("3"), s("--rate"), s("10"), s("--as-plants"), s("--duration"), s("6")], common]
            .concat();
    let out = Command::new(bin("grip")).args(&generator).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "the generator failed: {stdout}\n{}\n{}", String::from_utf8_lossy(&out.stderr), logs());
    let line = stdout.lines().find_map(|l| l.strip_prefix("summary ")).unwrap_or_else(|| panic!("no summary line: {stdout}"));
    let summary: Value = serde_json::from_str(line).unwrap();
    assert_eq!(summary["robots"], 3, "{summary}");
    assert_eq!(summary["robots_estimated"], 3, "every robot's estimates came back: {summary}\n{}", logs());
    let (sent, estimates) = (summary["odometry_sent"].as_u64().unwrap(), summary["estimates"].as_u64().unwrap());
    // One estimate per transition, and a transition ends at each sample but a robot's first.
    assert!(estimates > 0 && estimates < sent, "{summary}");
    let ms = |q: &str| summary["latency_ms"][q].as_f64().unwrap_or(f64::NAN);
    assert!(ms("p50") > 0.0 && ms("p50") <= ms("p99") && ms("p99") <= ms("max"), "{summary}");
    assert!(procs.dead().is_empty(), "a service died: {:?}\n{}", procs.dead(), logs());
}

/// A re-shard moves a robot to another estimator process; the new one asks
/// for the robot's state, and from then on both estimate it identically
/// (RLS without its gate is a function of the state and the transitions
/// alone), where a fresh start would begin from zero knowledge.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_moved_to_another_estimator_goes_on_from_its_state() {
    use grip_proto::msg::{EstimatorState, Health};
    use grip_proto::Keys;
    use grip_runtime::{get_all, get_one};

    let dir = tempfile::tempdir().unwrap();
    let s = |v: &str| v.to_owned();
    let mut procs = Children::default();
    let (_router_port, client_config) = router_and_client_config(dir.path(), FLEET, &mut procs);
    let common = vec![s("--fleet"), s(FLEET), s("--zenoh-config"), client_config.display().to_string()];
    let model = repo().join("models/sim-fe").display().to_string();
    let estimator = |instance: &str, more: &[&str]| {
        let own = [s("--model"), s(&model), s("--instance"), s(instance), s("--gate-probability"), s("0"), s("--no-registry")];
        [common.clone(), own.to_vec(), more.iter().map(|m| s(m)).collect()].concat()
    };
    procs.spawn(dir.path(), "ingest", bin("grip-ingest"), &common);
    procs.spawn(dir.path(), "est-a", bin("grip-estimator"), &estimator("est-a", &[]));
    let logs = || log_tails(dir.path(), &["router", "ingest", "est-a", "est-b", "generator"], 15);

    let session = zenoh::open(zenoh::Config::from_file(&client_config).unwrap()).await.unwrap();
    let keys = Keys::new(FLEET).unwrap();
    let health = |service: &'static str, instance: &'static str| {
        let (session, key) = (session.clone(), keys.health(service, instance).unwrap());
        async move { get_one::<Health>(&session, &key, None, Duration::from_millis(500)).await.ok() }
    };
    let deadline = Instant::now() + Duration::from_secs(90);
    while health("ingest", "ingest").await.is_none() || health("estimator", "est-a").await.is_none() {
        assert!(procs.dead().is_empty() && Instant::now() < deadline, "the services never answered\n{}", logs());
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let generator = [
        vec![s("fleet"), s("synthetic"), s("--robots"), s("2"), s("--rate"), s("10"), s("--as-plants"), s("--duration"), s("120")],
        common.clone(),
    ]
    .concat();
    procs.spawn(dir.path(), "generator", bin("grip"), &generator);

    // est-a has learned something about robot-0 ...
    let state_key = keys.state("robot-0").unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let state = get_one::<EstimatorState>(&session, &state_key, None, Duration::from_millis(500)).await;
        if state.is_ok_and(|s| s.last_seq.unwrap_or(0) >= 20) {
            break;
        }
        assert!(procs.dead().is_empty() && Instant::now() < deadline, "est-a never estimated robot-0\n{}", logs());
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // ... when robot-0 is given to est-b as well (the configuration of a re-shard).
    procs.spawn(dir.path(), "est-b", bin("grip-estimator"), &estimator("est-b", &["--robot", "robot-0"]));
    let deadline = Instant::now() + Duration::from_secs(60);
    let counters = loop {
        if let Some(h) = health("estimator", "est-b").await.filter(|h| h.counters.contains_key("updates")) {
            break h.counters;
        }
        assert!(procs.dead().is_empty() && Instant::now() < deadline, "est-b never estimated robot-0\n{}", logs());
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert_eq!(counters.get("handover.resumed"), Some(&1), "est-b resumed robot-0 from est-a's state: {counters:?}\n{}", logs());
    assert_eq!(counters.get("handover.none"), None, "{counters:?}");

    // Both answer robot-0's state now: where they stand at the same
    // transition, they hold the same coefficients and covariance.
    let deadline = Instant::now() + Duration::from_secs(30);
    let (a, b) = loop {
        let states: Vec<EstimatorState> = get_all::<EstimatorState>(&session, &state_key, None, Duration::from_secs(1))
            .await
            .unwrap()
            .into_iter()
            .filter_map(|r| r.ok().map(|(_, s)| s))
            .collect();
        if let [a, b] = &states[..] {
            if a.last_seq == b.last_seq {
                break (a.clone(), b.clone());
            }
        }
        assert!(Instant::now() < deadline, "never two states at the same transition: {states:?}\n{}", logs());
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert_eq!(a.alpha, b.alpha, "at seq {:?}", a.last_seq);
    assert_eq!(a.covariance, b.covariance, "at seq {:?}", a.last_seq);
    assert_eq!(a.terrain, b.terrain);
    // (A fresh start at est-b would not match to the bit: RLS from another
    // prior over fewer transitions; `robot::tests` shows the difference.)
    assert_eq!(a.segment_samples, b.segment_samples, "est-b counts on from est-a's segment");
    assert!(procs.dead().is_empty(), "a service died: {:?}\n{}", procs.dead(), logs());
}

/// The replicated registry (docs/scale.md): two registry processes over a
/// 3-node etcd cluster behind the router. A client sends contributions as
/// an estimator does (each again until it is acknowledged); the registry
/// that answers them is SIGKILLed, later an etcd node is. Every
/// acknowledged contribution is in the history the survivor serves, and
/// the longest wait for an acknowledgement is printed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replicated_registry_keeps_every_acknowledged_contribution_when_a_registry_and_an_etcd_node_die() {
    use grip_proto::msg::{Contribution, ContributionAck, ContributionRecord, Health};
    use grip_proto::{encode, Keys, ModelId, SCHEMA_VERSION};
    use grip_runtime::{get_all, get_one};

    let dir = tempfile::tempdir().unwrap();
    let s = |v: &str| v.to_owned();
    let mut procs = Children::default();
    let mut nodes = crate::etcd::cluster(dir.path(), 3);
    let (_router_port, client_config) = router_and_client_config(dir.path(), FLEET, &mut procs);
    let mut registry = vec![s("--fleet"), s(FLEET), s("--zenoh-config"), client_config.display().to_string()];
    for e in crate::etcd::endpoints(&nodes) {
        registry.extend([s("--etcd"), e]);
    }
    for name in ["reg-a", "reg-b"] {
        procs.spawn(dir.path(), name, bin("grip-registry"), &[registry.clone(), vec![s("--instance"), s(name)]].concat());
    }
    let logs = || log_tails(dir.path(), &["router", "reg-a", "reg-b", "n0", "n1", "n2"], 15);
    let session = zenoh::open(zenoh::Config::from_file(&client_config).unwrap()).await.unwrap();
    let keys = Keys::new(FLEET).unwrap();
    let health = |instance: &'static str| {
        let (session, key) = (session.clone(), keys.health("registry", instance).unwrap());
        async move { get_one::<Health>(&session, &key, None, Duration::from_millis(500)).await.ok() }
    };
    let deadline = Instant::now() + Duration::from_secs(90);
    while health("reg-a").await.is_none() || health("reg-b").await.is_none() {
        assert!(procs.dead().is_empty() && Instant::now() < deadline, "the registries never answered\n{}", logs());
        tokio::time::sleep(Duration::from_millis(200)).await;
    }

    let model = ModelId::from_digest(&[5; 16]);
    let contribution = |i: u64| Contribution {
        schema_version: SCHEMA_VERSION,
        model_id: model.clone(),
        terrain: s("grass"),
        robot: format!("robot-{}", i % 4),
        alpha: vec![1.0 + 0.001 * i as f64, 2.0],
        covariance: vec![0.04, 0.0, 0.0, 0.04],
        samples: 100,
        stamp: 5.0,
        fit: Some(i),
    };
    let (mut acknowledged, mut longest, mut killed) = (Vec::new(), Duration::ZERO, Vec::new());
    for i in 0..150u64 {
        if i == 50 {
            // The registry that has been answering.
            let received = |h: Option<Health>| h.and_then(|h| h.counters.get("contributions.received").copied()).unwrap_or(0);
            let (a, b) = (received(health("reg-a").await), received(health("reg-b").await));
            let serving = if a >= b { "reg-a" } else { "reg-b" };
            procs.kill9(serving);
            killed.push(serving);
        }
        if i == 100 {
            let node = nodes.remove(0);
            killed.push("etcd n0");
            drop(node);
        }
        let c = contribution(i);
        let key = keys.registry_contribute(&c.robot).unwrap();
        let tried = Instant::now();
        let ack = loop {
            match get_one::<ContributionAck>(&session, &key, Some(encode(&c)), Duration::from_secs(1)).await {
                Ok(ack) => break ack,
                Err(e) => assert!(tried.elapsed() < Duration::from_secs(60), "contribution {i} not acknowledged for 60 s: {e}\n{}", logs()),
            }
        };
        longest = longest.max(tried.elapsed());
        acknowledged.push((c, ack));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let history_key = keys.registry_history(&model, "grass").unwrap();
    let tried = Instant::now();
    let history: Vec<ContributionRecord> = loop {
        let replies = get_all::<ContributionRecord>(&session, &history_key, None, Duration::from_secs(2)).await.unwrap();
        let records: Vec<ContributionRecord> = replies.into_iter().filter_map(|r| r.ok().map(|(_, r)| r)).collect();
        if !records.is_empty() {
            break records;
        }
        assert!(tried.elapsed() < Duration::from_secs(30), "no history from the surviving registry\n{}", logs());
    };
    for (c, _) in &acknowledged {
        assert!(history.iter().any(|r| &r.contribution == c), "acknowledged, then lost: {c:?}\n{}", logs());
    }
    println!(
        "{} contributions acknowledged, {killed:?} killed; longest wait for one acknowledgement {:.0} ms; {} history records",
        acknowledged.len(),
        longest.as_secs_f64() * 1e3,
        history.len()
    );
}
