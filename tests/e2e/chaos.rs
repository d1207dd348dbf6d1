//! The chaos run: the compose fleet while its services are SIGKILLed and
//! restarted at random (plant, ingest, estimator, planner, registry,
//! routers), robots are cut off the fleet network, and one robot's keys are
//! flooded with garbage. A probe contributes as a robot and keeps every
//! acknowledgement it gets. At the end: every acknowledged contribution is
//! in the registry's history with identical content; after each restart the
//! robot planned again (within 60 s; with a run of 5 minutes or more, within
//! 3 s of the process being back, its liveliness token seen again); no
//! container restarted but those killed (the short run reports, and does
//! not fail on, a death by SIGILL/SIGSEGV: Zenoh's TLS link defect,
//! eclipse-zenoh/zenoh#2557); with a run of 5 minutes or more, no
//! service's memory grew by more than 10 % after warm-up (the run's first
//! half).
//!
//! `GRIP_CHAOS_SECONDS` sets how long faults are made (default 60, the
//! test suite's short version); `tests/chaos.sh` runs the 10-minute one.

#![allow(clippy::expect_used)]

use super::compose::{build_images, operator, run, unix_secs, watch, within, Fleet, Seen, FLEET, ROBOTS};
use grip_proto::msg::{Contribution, ContributionAck, ContributionOutcome, ContributionRecord};
use grip_proto::{encode, ModelId, SCHEMA_VERSION};
use grip_runtime::{get_all, get_one};
use grip_testkit::repo;
use rand::{Rng, SeedableRng};
use std::collections::BTreeMap;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::sample::SampleKind;
use zenoh::Session;

const PROBE_TERRAIN: &str = "chaos-probe";
/// The robot whose certificate the probe uses (as a second session of it).
const PROBE_ROBOT: &str = "robot-3";
/// How soon a robot must plan again once a restarted process is back.
const REPLAN_LIMIT: Duration = Duration::from_secs(3);

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// When each liveliness token (`alive/<service>/<instance>`) last appeared.
async fn watch_alive(session: &Session) -> (Arc<Mutex<BTreeMap<String, Instant>>>, zenoh::pubsub::Subscriber<()>) {
    let appeared = Arc::new(Mutex::new(BTreeMap::new()));
    let a = appeared.clone();
    let sub = session
        .liveliness()
        .declare_subscriber(format!("grip/{FLEET}/alive/**"))
        .callback(move |s| {
            if s.kind() == SampleKind::Put {
                lock(&a).insert(s.key_expr().as_str().to_owned(), Instant::now());
            }
        })
        .await
        .expect("liveliness subscriber");
    (appeared, sub)
}

/// Contributes once a second as PROBE_ROBOT and keeps what was acknowledged.
fn probe(
    session: Session,
    model: ModelId,
    k: usize,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> tokio::task::JoinHandle<Vec<Contribution>> {
    tokio::spawn(async move {
        let key = format!("grip/{FLEET}/registry/contribute/{PROBE_ROBOT}");
        let mut acked = Vec::new();
        let mut i = 0u32;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            i += 1;
            let mut covariance = vec![0.0; k * k];
            for j in 0..k {
                covariance[j * k + j] = 0.05;
            }
            let c = Contribution {
                schema_version: SCHEMA_VERSION,
                model_id: model.clone(),
                terrain: PROBE_TERRAIN.into(),
                robot: PROBE_ROBOT.into(),
                alpha: (0..k).map(|j| 0.1 * j as f64 + 0.001 * f64::from(i % 7)).collect(),
                covariance,
                samples: 50,
                // Unique per contribution: how it is found in the history.
                stamp: f64::from(i),
                fit: None,
            };
            if let Ok(ack) = get_one::<ContributionAck>(&session, &key, Some(encode(&c)), Duration::from_secs(2)).await {
                if !matches!(&ack.outcome, ContributionOutcome::Rejected(why) if why.starts_with("rate_limited")) {
                    acked.push(c);
                }
            }
            tokio::time::sleep(Duration::from_secs(1)).await;
        }
        acked
    })
}

/// Resident memory of every container, MiB (`docker stats`).
fn memory(project: &str) -> BTreeMap<String, f64> {
    let out = run(Command::new("docker").args(["stats", "--no-stream", "--format", "{{.Name}} {{.MemUsage}}"]));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.starts_with(&format!("{project}_")))
        .filter_map(|l| {
            let (name, usage) = l.split_once(' ')?;
            let used = usage.split('/').next()?.trim();
            let (number, unit) = used.split_at(used.find(|c: char| c.is_ascii_alphabetic())?);
            let scale = match unit {
                "KiB" | "kB" => 1.0 / 1024.0,
                "MiB" | "MB" => 1.0,
                "GiB" | "GB" => 1024.0,
                _ => return None,
            };
            Some((name.to_owned(), number.parse::<f64>().ok()? * scale))
        })
        .collect()
}

/// One fault, applied and undone. A kill names the container's service,
/// the liveliness key its process holds, and the robot it belongs to.
#[derive(Debug)]
enum Fault {
    Kill { service: String, alive: String, robot: Option<String> },
    Partition { robot: String, seconds: u64 },
    Flood { robot: String },
}

/// The kinds of fault in the order they come round, so even the short run
/// makes each at least once; targets and durations are random.
const CYCLE: [&str; 7] = ["robot", "partition", "robot", "flood", "registry", "robot", "router"];

fn pick(rng: &mut impl Rng, n: usize, long: bool) -> Fault {
    let robot = ROBOTS[rng.random_range(0..ROBOTS.len())].to_owned();
    match CYCLE[n % CYCLE.len()] {
        "robot" => {
            let role = ["plant", "ingest", "estimator", "planner", "router"][rng.random_range(0..5)];
            let alive = format!("grip/{FLEET}/alive/{role}/{robot}");
            Fault::Kill { service: format!("{robot}-{role}"), alive, robot: Some(robot) }
        }
        "registry" => Fault::Kill { service: "registry".into(), alive: format!("grip/{FLEET}/alive/registry/registry"), robot: None },
        "router" => Fault::Kill { service: "router".into(), alive: format!("grip/{FLEET}/alive/router/router"), robot: None },
        "partition" => Fault::Partition { seconds: rng.random_range(5..=if long { 60 } else { 15 }), robot },
        _ => Fault::Flood { robot },
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_compose_fleet_survives_random_kills_partitions_and_floods() {
    let seconds: u64 = std::env::var("GRIP_CHAOS_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    let long = seconds >= 300;
    let seed: u64 = std::env::var("GRIP_CHAOS_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or_else(unix_secs);
    eprintln!("chaos: {seconds} s of faults, seed {seed} (GRIP_CHAOS_SEED={seed} repeats them)");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let checkpoint = grip_fe::Checkpoint::load(&repo().join("models/sim-fe")).expect("models/sim-fe");

    build_images();
    let up_since = unix_secs();
    let fleet = Fleet::new("chaos");
    run(&mut fleet.script("up"));
    let session = operator(fleet.dir.path()).await;
    let seen = Arc::new(Mutex::new(Seen::default()));
    let _subs = watch(&session, seen.clone()).await;
    let (appeared, _alive) = watch_alive(&session).await;
    within(Duration::from_secs(120), "every robot planning", &fleet, || async {
        let s = lock(&seen);
        ROBOTS.iter().all(|r| s.planned_since.contains_key(*r)).then_some(())
    })
    .await;

    // The probe: robot-3's certificate, straight to the fleet router.
    let tls = fleet.dir.path().join("tls");
    let creds = grip_router::tls::Credentials::in_dir(&tls, PROBE_ROBOT);
    let probe_config = grip_router::tls::client(&[format!("tls/localhost:{}", fleet.port)], &creds);
    let probe_session =
        zenoh::open(zenoh::Config::from_json5(&probe_config.to_string()).expect("probe config")).await.expect("probe session");
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let prober = probe(probe_session.clone(), checkpoint.id().clone(), checkpoint.model.num_basis(), stop.clone());

    // Warm-up over: what memory and starts look like before the faults.
    tokio::time::sleep(Duration::from_secs(10)).await;
    let memory_before = memory(&fleet.project);
    // Every 30 s, to tell a process that grows from one that settles.
    let sampling = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let samples = std::thread::spawn({
        let (sampling, fleet_project) = (sampling.clone(), fleet.project.clone());
        move || {
            let mut series: Vec<(u64, BTreeMap<String, f64>)> = Vec::new();
            let start = Instant::now();
            while sampling.load(std::sync::atomic::Ordering::Relaxed) {
                let next = start + Duration::from_secs(30 * (series.len() as u64 + 1));
                while Instant::now() < next && sampling.load(std::sync::atomic::Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(200));
                }
                series.push((start.elapsed().as_secs(), memory(&fleet_project)));
            }
            series
        }
    });
    let starts_before = fleet.starts("");
    let mut killed: Vec<String> = Vec::new();
    let mut replans: Vec<(String, f64)> = Vec::new();
    // Seen again from the host after a partition: reported, not a limit
    // (the robot planned all along, behind its own router).
    let mut rejoins: Vec<f64> = Vec::new();
    let mut faults = Vec::new();
    let network = format!("{}_fleet", fleet.project);
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(seconds) {
        let fault = pick(&mut rng, faults.len(), long);
        eprintln!("chaos t={:>5.1} s: {fault:?}", started.elapsed().as_secs_f64());
        match &fault {
            Fault::Kill { service, alive, robot } => {
                let container = fleet.container(service);
                let before = lock(&appeared).get(alive).copied();
                run(Command::new("docker").args(["kill", "-s", "SIGKILL", &container]));
                killed.push(container.clone());
                tokio::time::sleep(Duration::from_millis(rng.random_range(500..3000))).await;
                run(Command::new("docker").args(["start", &container]));
                // Back: its token is seen again (the fleet router's own
                // restart also brings the operator's view back).
                let back = within(Duration::from_secs(60), &format!("{service} alive again"), &fleet, || async {
                    lock(&appeared).get(alive).copied().filter(|t| Some(*t) != before)
                })
                .await;
                let robots: Vec<String> = match robot {
                    Some(r) => vec![r.clone()],
                    None if service == "router" => ROBOTS.map(String::from).to_vec(),
                    None => vec![],
                };
                for r in robots {
                    let planned = within(Duration::from_secs(60), &format!("{r} planning after {service} came back"), &fleet, || async {
                        lock(&seen).planned_since.get(&r).copied().filter(|t| *t > back)
                    })
                    .await;
                    replans.push((format!("{r} after {service}"), planned.duration_since(back).as_secs_f64()));
                }
            }
            Fault::Partition { robot, seconds } => {
                let onboard = fleet.container(&format!("{robot}-router"));
                run(Command::new("docker").args(["network", "disconnect", &network, &onboard]));
                tokio::time::sleep(Duration::from_secs(*seconds)).await;
                run(Command::new("docker").args(["network", "connect", &network, &onboard]));
                let rejoined = Instant::now();
                let planned = within(Duration::from_secs(60), &format!("{robot} seen planning after the partition"), &fleet, || async {
                    lock(&seen).planned_since.get(robot).copied().filter(|t| *t > rejoined)
                })
                .await;
                rejoins.push(planned.duration_since(rejoined).as_secs_f64());
            }
            Fault::Flood { robot } => {
                // The operator may publish goals: 2,000 of garbage, one of
                // 900 KiB, a deep nesting; the planner refuses them all.
                let key = format!("grip/{FLEET}/{robot}/goal");
                for i in 0..2000 {
                    session.put(&key, format!("{{\"garbage\": {i}")).await.expect("put");
                }
                session.put(&key, vec![b'['; 900 << 10]).await.expect("put");
                session.put(&key, "[".repeat(100_000)).await.expect("put");
            }
        }
        faults.push(fault);
        tokio::time::sleep(Duration::from_millis(rng.random_range(1000..4000))).await;
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let acked = prober.await.expect("probe");
    let _ = probe_session.close().await;
    let memory_after = memory(&fleet.project);
    sampling.store(false, std::sync::atomic::Ordering::Relaxed);
    let series = samples.join().expect("memory sampler");

    // Every acknowledged contribution is in the history, identical.
    let history_key = format!("grip/{FLEET}/registry/history/{}/{PROBE_TERRAIN}", checkpoint.id());
    let records: Vec<ContributionRecord> = within(Duration::from_secs(60), "the probe's history", &fleet, || async {
        let replies = get_all::<ContributionRecord>(&session, &history_key, None, Duration::from_secs(5)).await.ok()?;
        let records: Vec<ContributionRecord> = replies.into_iter().flatten().map(|(_, r)| r).collect();
        (!records.is_empty()).then_some(records)
    })
    .await;
    let stored: BTreeMap<u64, &Contribution> = records.iter().map(|r| (r.contribution.stamp as u64, &r.contribution)).collect();
    let lost: Vec<u64> = acked.iter().filter(|c| stored.get(&(c.stamp as u64)) != Some(c)).map(|c| c.stamp as u64).collect();
    assert!(acked.len() as u64 >= seconds / 4, "only {} contributions acknowledged in {seconds} s", acked.len());
    assert!(lost.is_empty(), "acknowledged but not in the history as sent: {lost:?} of {}", acked.len());

    // No container restarted but those the run killed.
    let starts_after = fleet.starts("");
    let unexpected: Vec<&String> = starts_before
        .iter()
        .filter(|(name, start)| !killed.iter().any(|k| name.contains(k.as_str())) && starts_after.get(*name) != Some(start))
        .map(|(n, _)| n)
        .collect();
    let post_mortems: Vec<String> = unexpected.iter().map(|name| fleet.post_mortem(name, up_since)).collect();
    // A process that died of SIGILL or SIGSEGV is memory corrupted: in
    // every one seen (dmesg: "trap invalid opcode" in thread `tx-0`) it was
    // Zenoh 1.10's TLS link, which reads and writes one rustls stream from
    // two tasks through an UnsafeCell (eclipse-zenoh/zenoh#2557, open
    // upstream; docs/reliability.md). The 10-minute run fails on it; the
    // short run reports it and fails on any other unasked restart.
    let upstream_crash = |name: &&String| {
        let codes = fleet.exit_codes(name, up_since);
        !codes.is_empty() && codes.iter().all(|c| *c == 128 + 4 || *c == 128 + 11)
    };
    // A router that stopped itself for a broken routing graph (exit 75)
    // and came back is the same upstream defect healed (services/router
    // watchdog): reported by the short run, a failure of the long one.
    let (known, other): (Vec<&String>, Vec<&String>) =
        unexpected.iter().partition(|n| !long && (upstream_crash(n) || fleet.only_watchdog_restarts(n, up_since)));
    if !known.is_empty() {
        eprintln!(
            "KNOWN UPSTREAM DEFECT (eclipse-zenoh/zenoh#2557, or Zenoh 1.10's routing graph): {known:?} died of SIGILL/SIGSEGV or stopped for a broken graph (exit 75) and were restarted\n{}",
            post_mortems.join("\n")
        );
    }
    assert!(other.is_empty(), "restarted without being killed: {other:?}\n{}\n{}", post_mortems.join("\n"), fleet.logs());

    let slow: Vec<&(String, f64)> = replans.iter().filter(|(_, s)| *s > REPLAN_LIMIT.as_secs_f64()).collect();
    let worst = replans.iter().map(|(_, s)| *s).fold(0.0, f64::max);
    // Warm-up is the run's first half. A process's first reconnections
    // cost it most: an estimator gained ~0.4 MiB over its router's first
    // 10 restarts, ~0.2 over the next 10 and -0.1 to +0.2 over the 16 after
    // (docs/reliability.md, "Memory"). The gateway's page buffers fill for
    // 300 s. What still grows by 10 % in the second half is a leak.
    let half = seconds / 2;
    let memory_warm = series.iter().find(|(t, _)| *t >= half).map_or(&memory_before, |(_, m)| m);
    let grown_from = |base: &BTreeMap<String, f64>| -> Vec<(String, f64, f64)> {
        base.iter()
            .filter(|(name, _)| !killed.contains(name))
            .filter_map(|(name, before)| memory_after.get(name).map(|after| (name.clone(), *before, *after)))
            .filter(|(_, before, after)| *after > 1.10 * before)
            .collect()
    };
    let grown = grown_from(memory_warm);
    let grown_since_start = grown_from(&memory_before);
    eprintln!(
        "chaos run: {seconds} s, seed {seed}, {} faults ({} kills, {} partitions, {} floods); {} contributions acknowledged, {} lost; replanning after a process came back: worst {worst:.1} s over {} restarts; seen again after a partition within {:.1} s at worst; memory grew > 10 % in the second half in {} of {} never-killed containers {grown:?} (since the start: {} of them)",
        faults.len(),
        faults.iter().filter(|f| matches!(f, Fault::Kill { .. })).count(),
        faults.iter().filter(|f| matches!(f, Fault::Partition { .. })).count(),
        faults.iter().filter(|f| matches!(f, Fault::Flood { .. })).count(),
        acked.len(),
        lost.len(),
        replans.len(),
        rejoins.iter().copied().fold(0.0, f64::max),
        grown.len(),
        memory_before.keys().filter(|n| !killed.contains(n)).count(),
        grown_since_start.len(),
    );
    for (name, _, _) in &grown_since_start {
        let trend: Vec<String> = series.iter().filter_map(|(t, m)| m.get(name).map(|v| format!("{t} s {v:.1}"))).collect();
        eprintln!("memory of {name} (MiB), every 30 s after warm-up: {}", trend.join(", "));
    }
    // The limits hold for the 10-minute run (tests/chaos.sh); the
    // short run checks that every robot planned again (within 60 s, above)
    // and prints its figures (docs/reliability.md, "Chaos run").
    if long {
        assert!(slow.is_empty(), "planning resumed later than {REPLAN_LIMIT:?} after: {slow:?}");
        assert!(grown.is_empty(), "memory grew by more than 10 % in the run's second half: {grown:?}");
    }
}
