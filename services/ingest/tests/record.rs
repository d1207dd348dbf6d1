//! Ingest with `--record` on a loopback Zenoh session: two robots stream
//! odometry (with terrain labels, a duplicate sample, a command change);
//! when the service stops, each robot's dataset holds exactly what ingest
//! accepted and published, and replays to the same transitions.
#![allow(clippy::unwrap_used)]

use grip_data::{build_transitions, read_dataset, BuilderConfig};
use grip_ingest::service::recording_path;
use grip_ingest::IngestOptions;
use grip_proto::msg::{BodyTwist, Odometry, Pose2, TerrainLabel, Transition, Twist};
use grip_proto::{decode, Keys, SCHEMA_VERSION};
use grip_runtime::zenoh::{self, Session};
use grip_runtime::{put_json, Counters, ServiceContext};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

const ROBOTS: [&str; 2] = ["robot-a", "robot-b"];

async fn session() -> Session {
    let config = zenoh::Config::from_json5(
        r#"{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:0"] }, scouting: { multicast: { enabled: false } } }"#,
    )
    .unwrap();
    zenoh::open(config).await.unwrap()
}

fn options(record: Option<PathBuf>) -> IngestOptions {
    IngestOptions { record, ..Default::default() }
}

fn odometry(robot: &str, seq: u64, t: f64) -> Odometry {
    Odometry {
        schema_version: SCHEMA_VERSION,
        robot: robot.into(),
        seq,
        stamp: t,
        pose: Pose2 { x: t, y: 0.0, yaw: 0.0 },
        twist: BodyTwist { vx: 1.0, vy: 0.0, wz: 0.0 },
        terrain: Some(if t < 1.0 { "grass" } else { "ice" }.into()),
    }
}

fn command(robot: &str, t: f64, linear: f64) -> Twist {
    Twist { schema_version: SCHEMA_VERSION, robot: robot.into(), stamp: t, linear, angular: 0.0 }
}

/// What each robot sent that ingest should accept.
#[derive(Default)]
struct Sent {
    odometry: Vec<Odometry>,
    commands: Vec<Twist>,
}

/// 2 s of odometry at 20 Hz per robot, a command change at 1 s and one
/// duplicated sample, paced so ingest sees them in publication order.
async fn feed(session: &Session, keys: &Keys, robots: &[&str]) -> HashMap<String, Sent> {
    let mut sent: HashMap<String, Sent> = HashMap::new();
    for i in 0..=40u32 {
        let t = f64::from(i) * 0.05;
        for robot in robots {
            let s = sent.entry((*robot).to_owned()).or_default();
            if i == 0 || i == 20 {
                let c = command(robot, t, if i == 0 { 1.0 } else { 0.5 });
                put_json(session, &keys.cmd_applied(robot).unwrap(), &c).await.unwrap();
                s.commands.push(c);
                // Commands and odometry are separate subscriptions: let the
                // command land first, as offline replay orders equal stamps.
                tokio::time::sleep(Duration::from_millis(3)).await;
            }
            let o = odometry(robot, u64::from(i), t);
            put_json(session, &keys.odom(robot).unwrap(), &o).await.unwrap();
            if i == 10 {
                // The same stamp again: refused (duplicate_stamp), so not recorded.
                put_json(session, &keys.odom(robot).unwrap(), &o).await.unwrap();
            }
            s.odometry.push(o);
        }
        tokio::time::sleep(Duration::from_millis(3)).await;
    }
    sent
}

/// Waits until `name` reaches `want`, then a little longer: the transition
/// a sample ends is published after the sample is recorded.
async fn wait_for(counters: &Counters, name: &str, want: u64) {
    grip_testkit::wait::until(|| async { counters.get(name) >= want }, Duration::from_secs(10), &format!("{name} to reach {want}")).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
}

fn check_dataset(path: &Path, robot: &str, sent: &Sent, published: &[Transition]) {
    let ds = read_dataset(path).unwrap();
    assert_eq!(ds.meta.format, "recording");
    assert_eq!(ds.meta.robot, robot);
    assert!(ds.meta.source.contains(&format!("{robot}/odom")), "{}", ds.meta.source);
    let builder = BuilderConfig { dt: 0.1, max_gap: 0.5, max_speed: 10.0, ..BuilderConfig::default() };
    assert_eq!(ds.meta.builder, builder);
    assert_eq!(ds.log.odometry, sent.odometry, "every accepted odometry sample, in order");
    assert_eq!(ds.log.commands, sent.commands);
    let label =
        |stamp: f64, terrain: &str| TerrainLabel { schema_version: SCHEMA_VERSION, robot: robot.into(), stamp, terrain: terrain.into() };
    assert_eq!(ds.log.labels, vec![label(0.0, "grass"), label(1.0, "ice")], "a label when the terrain changes");
    assert!(published.len() >= 15, "{} transitions", published.len());
    assert_eq!(ds.transitions, published, "every published transition");
    let report = &ds.meta.report;
    assert_eq!((report.odometry, report.commands, report.transitions), (42, 2, published.len() as u64), "{report:?}");
    assert_eq!(report.dropped.get("duplicate_stamp"), Some(&1), "{report:?}");
    // The recording replays offline to what ingest published live.
    let (replayed, _) = build_transitions(&ds.log, &ds.meta.builder);
    assert_eq!(replayed, published);
}

#[test]
fn the_robot_name_goes_before_the_extension() {
    assert_eq!(recording_path(Path::new("runs/run.mcap"), "robot-a"), Path::new("runs/run-robot-a.mcap"));
    assert_eq!(recording_path(Path::new("run"), "b"), Path::new("run-b"));
    assert_eq!(recording_path(Path::new("a.b.mcap"), "c"), Path::new("a.b-c.mcap"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn records_one_dataset_per_robot_and_finishes_them_on_shutdown() {
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().join("run.mcap");
    let session = session().await;
    let keys = Keys::new("test").unwrap();
    let ctx = ServiceContext::new(session.clone(), keys.clone(), "ingest");
    let counters = ctx.counters.clone();
    let transitions = session.declare_subscriber(keys.any_robot("transition")).await.unwrap();
    let service = tokio::spawn(grip_ingest::run(ctx, options(Some(base.clone()))));
    tokio::time::sleep(Duration::from_millis(300)).await;

    let sent = feed(&session, &keys, &ROBOTS).await;
    wait_for(&counters, "recorded.odometry", 2 * 41).await;
    assert!(dir.path().join("run-robot-a.mcap.part").exists() && !dir.path().join("run-robot-a.mcap").exists());
    let mut published: HashMap<String, Vec<Transition>> = HashMap::new();
    while let Ok(Some(s)) = transitions.try_recv() {
        let t = decode::<Transition>(&s.payload().to_bytes()).unwrap();
        published.entry(t.robot.clone()).or_default().push(t);
    }
    assert_eq!(counters.get("recorded.transitions"), published.values().map(|v| v.len() as u64).sum::<u64>());

    // What a shutdown signal does in service_main: the service's future is dropped.
    service.abort();
    assert!(service.await.unwrap_err().is_cancelled());
    assert_eq!(counters.get("recordings.finished"), 2);
    assert_eq!(counters.get("errors.record"), 0);
    for robot in ROBOTS {
        check_dataset(&recording_path(&base, robot), robot, &sent[robot], &published[robot]);
    }
    let mut names: Vec<String> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(names, ["run-robot-a.mcap", "run-robot-b.mcap"], "no .part file is left");
    session.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_closed_session_finishes_the_recording_and_a_bad_path_is_refused_up_front() {
    let dir = tempfile::tempdir().unwrap();
    let session = session().await;
    let keys = Keys::new("test").unwrap();
    let e = grip_ingest::run(ServiceContext::new(session.clone(), keys.clone(), "ingest"), options(Some(dir.path().join("no/run.mcap"))))
        .await
        .unwrap_err();
    assert!(e.to_string().contains("does not exist"), "{e:#}");

    let base = dir.path().join("run.mcap");
    let ctx = ServiceContext::new(session.clone(), keys.clone(), "ingest");
    let counters = ctx.counters.clone();
    let transitions = session.declare_subscriber(keys.transition("robot-a").unwrap()).await.unwrap();
    let service = tokio::spawn(grip_ingest::run(ctx, options(Some(base.clone()))));
    tokio::time::sleep(Duration::from_millis(300)).await;
    let sent = feed(&session, &keys, &ROBOTS[..1]).await;
    wait_for(&counters, "recorded.odometry", 41).await;
    let mut published = Vec::new();
    while let Ok(Some(s)) = transitions.try_recv() {
        published.push(decode::<Transition>(&s.payload().to_bytes()).unwrap());
    }
    session.close().await.unwrap();
    tokio::time::timeout(Duration::from_secs(10), service).await.unwrap().unwrap().unwrap();
    assert_eq!(counters.get("recordings.finished"), 1);
    check_dataset(&recording_path(&base, "robot-a"), "robot-a", &sent["robot-a"], &published);
}
