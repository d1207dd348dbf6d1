//! The fleet load generator (`grip fleet synthetic --as-plants`, what
//! `docs/scripts/fleet_scale.sh` runs at 10 to 1,000 robots) in its short
//! form: three synthetic robots' plants through a router, with the real
//! ingest, estimator and registry as processes; the generator stops by
//! itself and its summary must show every robot estimated, with latencies
//! taken from estimates the services really sent.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::fleet::{log_tails, router_and_client_config, Procs};
use serde_json::Value;
use std::process::Command;
use std::time::{Duration, Instant};

const FLEET: &str = "scale";

#[test]
fn the_load_generator_drives_the_real_services_and_times_their_estimates() {
    let dir = tempfile::tempdir().unwrap();
    let s = |v: &str| v.to_owned();
    let mut procs = Procs(Vec::new());
    let (_router_port, client_config) = router_and_client_config(dir.path(), FLEET, &mut procs);
    let fleet = [s("--fleet"), s(FLEET)];
    let common = [fleet.to_vec(), vec![s("--zenoh-config"), client_config.display().to_string()]].concat();
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/sim-fe");
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(format!("{model}/manifest.json")).unwrap()).unwrap();
    let db = dir.path().join("registry.redb").display().to_string();
    let registry = [common.clone(), vec![s("--db"), db, s("--model"), manifest["model_id"].as_str().unwrap().to_owned(), s("--no-backup")]];
    procs.spawn(dir.path(), "registry", env!("CARGO_BIN_EXE_grip-registry"), &registry.concat());
    procs.spawn(dir.path(), "ingest", env!("CARGO_BIN_EXE_grip-ingest"), &common);
    procs.spawn(dir.path(), "estimator", env!("CARGO_BIN_EXE_grip-estimator"), &[common.clone(), vec![s("--model"), s(model)]].concat());
    let logs = || log_tails(dir.path(), &["router", "registry", "ingest", "estimator"], 15);

    // Load only once the three services are alive, so that every robot's
    // estimates can come back however slowly the processes start.
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        let out = Command::new(env!("CARGO_BIN_EXE_grip"))
            .args([&[s("fleet"), s("status"), s("--json")], &common[..]].concat())
            .output()
            .unwrap();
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
    let out = Command::new(env!("CARGO_BIN_EXE_grip")).args(&generator).output().unwrap();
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
