//! What a fleet run shows: every coefficient estimate recorded, cut into
//! terrain segments per robot, with the one-step prediction error at the
//! start of each segment (the first 2 s) against the rest of it; and the
//! latency from odometry to the estimate and to the command it led to.

use anyhow::{anyhow, Result};
use grip_eval::metrics::visit_windows;
use grip_proto::msg::{CoeffEstimate, Odometry, PlanSummary, Twist};
use grip_proto::{decode, Keys};
use grip_runtime::zenoh::sample::Sample;
use grip_runtime::zenoh::Session;
use serde::Serialize;
use std::collections::HashMap;
use std::collections::HashSet;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// One coefficient estimate as recorded (from a `CoeffEstimate`).
#[derive(Clone, Debug, Serialize)]
pub struct Record {
    /// Seconds since the recorder started.
    pub t: f64,
    /// The robot the estimate is for.
    pub robot: String,
    /// Sequence number of the last transition the estimate has seen.
    pub seq: u64,
    /// Terrain the estimator takes the robot to be on; None when unknown.
    pub terrain: Option<String>,
    /// Squared norm of the one-step prediction error on that transition,
    /// predicted before the update.
    pub prediction_error: f64,
    /// Trace of the coefficients' covariance P.
    pub covariance_trace: f64,
    /// Normalised innovation squared of the transition.
    pub nis: f64,
    /// The coefficient estimate, in the order of the model's basis.
    pub alpha: Vec<f64>,
    /// Terrain of the registry entry this segment was seeded from.
    pub seeded_from: Option<String>,
}

/// One robot's run of records with one terrain label.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Segment {
    /// The robot.
    pub robot: String,
    /// The segment's terrain label.
    pub terrain: Option<String>,
    /// [`Record::t`] of its first record (s since the recorder started).
    pub start_t: f64,
    /// Records in the segment.
    pub samples: usize,
    /// Mean one-step prediction error over the first [`FIRST_WINDOW`](grip_eval::metrics::FIRST_WINDOW)
    /// transitions after the one that brought the label ([`visit_windows`]).
    pub first_window_error: f64,
    /// Mean over the rest of the segment (NaN when there is no rest).
    pub later_error: f64,
    /// Terrain of the registry entry the segment was seeded from, if any.
    pub seeded_from: Option<String>,
}

/// Cuts each robot's records into runs of equal terrain label.
pub fn segments(records: &[Record]) -> Vec<Segment> {
    let mut robots: Vec<&str> = records.iter().map(|r| r.robot.as_str()).collect();
    robots.sort_unstable();
    robots.dedup();
    let mut out = Vec::new();
    for robot in robots {
        let mine: Vec<&Record> = records.iter().filter(|r| r.robot == robot).collect();
        let mut start = 0;
        for i in 1..=mine.len() {
            if i == mine.len() || mine[i].terrain != mine[start].terrain {
                let seg = &mine[start..i];
                let errors: Vec<f64> = seg.iter().map(|r| r.prediction_error).collect();
                let (first_window_error, later_error) = visit_windows(&errors);
                out.push(Segment {
                    robot: robot.to_owned(),
                    terrain: seg[0].terrain.clone(),
                    start_t: seg[0].t,
                    samples: seg.len(),
                    first_window_error,
                    later_error,
                    seeded_from: seg.iter().find_map(|r| r.seeded_from.clone()),
                });
                start = i;
            }
        }
    }
    out
}

/// One command traced to the odometry sample its plan started from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandLatency {
    /// Odometry published (plant) -> command published (planner), ms:
    /// waiting for the planner's next tick, the MPPI iteration, publishing.
    pub total_ms: f64,
    /// The MPPI iteration alone (`PlanSummary::iteration_ms`).
    pub compute_ms: f64,
}

/// Entries older than this are dropped once a map holds more than
/// [`MAX_PENDING`]: estimates and commands follow their odometry well
/// within it.
const KEEP_FOR: Duration = Duration::from_secs(5);
const MAX_PENDING: usize = 10_000;

/// Matches what arrives to the odometry it came from, by robot and stamp;
/// every arrival time is taken where Zenoh delivers the sample (in the
/// publisher's put when publisher and observer share a process), so the
/// differences are publication to publication on one clock.
#[derive(Debug, Default)]
pub struct Tracer {
    odometry: HashMap<(String, i64), Instant>,
    commands: HashMap<(String, i64), Instant>,
}

fn prune(map: &mut HashMap<(String, i64), Instant>, now: Instant) {
    if map.len() > MAX_PENDING {
        map.retain(|_, at| now.saturating_duration_since(*at) < KEEP_FOR);
        // A burst must not leave its capacity behind.
        map.shrink_to(2 * map.len());
    }
}

fn ms(from: Instant, to: Instant) -> f64 {
    to.saturating_duration_since(from).as_secs_f64() * 1e3
}

impl Tracer {
    /// An odometry sample of `robot` stamped `stamp` (s), delivered at `at`.
    pub fn on_odometry(&mut self, robot: &str, stamp: f64, at: Instant) {
        prune(&mut self.odometry, at);
        self.odometry.insert(stamp_key(robot, stamp), at);
    }

    /// The odometry -> estimate latency (ms) of an estimate whose transition
    /// ended at odometry `stamp`, if that odometry was seen.
    pub fn on_estimate(&self, robot: &str, stamp: f64, at: Instant) -> Option<f64> {
        self.odometry.get(&stamp_key(robot, stamp)).map(|&o| ms(o, at))
    }

    /// A command (`Twist` on `<robot>/cmd`); its plan summary, published
    /// right after it with the same stamp, says which odometry it used.
    pub fn on_command(&mut self, robot: &str, stamp: f64, at: Instant) {
        prune(&mut self.commands, at);
        self.commands.insert(stamp_key(robot, stamp), at);
    }

    /// The latency of the command `plan` summarises, if the plan names its
    /// odometry and both it and the command were seen.
    pub fn on_plan(&mut self, plan: &PlanSummary) -> Option<CommandLatency> {
        let odometry = *self.odometry.get(&stamp_key(&plan.robot, plan.odometry_stamp?))?;
        let command = self.commands.remove(&stamp_key(&plan.robot, plan.stamp))?;
        Some(CommandLatency { total_ms: ms(odometry, command), compute_ms: plan.iteration_ms })
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// What the recorder subscribes to, tagged in the one queue it reads.
enum Arrival {
    Odometry(Sample),
    Estimate(Sample),
    Command(Sample),
    Plan(Sample),
}

/// Records every robot's estimates in the background, how long each took
/// from the odometry sample that ended its transition (plant -> ingest ->
/// estimator -> here, all over Zenoh), and how long each planner command
/// took from the odometry sample its plan started from (plant -> planner).
///
/// Only the fleet's own robots are recorded: a sample on another robot
/// name is dropped in Zenoh's callback and counted ([`Recorder::ignored`]),
/// so a flood of made-up names costs no memory.
#[derive(Clone, Debug, Default)]
pub struct Recorder {
    records: Arc<Mutex<Vec<Record>>>,
    latencies_ms: Arc<Mutex<Vec<f64>>>,
    command_latencies: Arc<Mutex<Vec<CommandLatency>>>,
    ignored: Arc<AtomicU64>,
}

/// Odometry stamps are matched to estimates at microsecond resolution.
fn stamp_key(robot: &str, stamp: f64) -> (String, i64) {
    (robot.to_owned(), (stamp * 1e6).round() as i64)
}

impl Recorder {
    /// Records `robots` of the fleet `keys` names.
    pub async fn start(session: &Session, keys: &Keys, robots: &[String]) -> Result<Recorder> {
        // Each sample is stamped in Zenoh's delivery callback and queued, in
        // delivery order, for one task: a command is therefore handled
        // before the plan summary published after it.
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(Instant, Arrival)>();
        let rec = Recorder::default();
        let robots: Arc<HashSet<String>> = Arc::new(robots.iter().cloned().collect());
        for (leaf, tag) in [
            ("odom", Arrival::Odometry as fn(Sample) -> Arrival),
            ("coeffs", Arrival::Estimate),
            ("cmd", Arrival::Command),
            ("plan", Arrival::Plan),
        ] {
            let (tx, robots, keys, ignored) = (tx.clone(), robots.clone(), keys.clone(), rec.ignored.clone());
            session
                .declare_subscriber(keys.any_robot(leaf))
                .callback(move |s| {
                    if keys.robot_of(s.key_expr().as_str()).is_some_and(|r| robots.contains(r)) {
                        let _ = tx.send((Instant::now(), tag(s)));
                    } else {
                        ignored.fetch_add(1, Ordering::Relaxed);
                    }
                })
                .background()
                .await
                .map_err(|e| anyhow!("subscribe {leaf}: {e}"))?;
        }
        let (records, latencies, commands) = (rec.records.clone(), rec.latencies_ms.clone(), rec.command_latencies.clone());
        let started = Instant::now();
        tokio::spawn(async move {
            let mut tracer = Tracer::default();
            while let Some((at, arrival)) = rx.recv().await {
                match arrival {
                    Arrival::Odometry(s) => {
                        if let Ok(o) = decode::<Odometry>(&s.payload().to_bytes()) {
                            tracer.on_odometry(&o.robot, o.stamp, at);
                        }
                    }
                    Arrival::Command(s) => {
                        if let Ok(t) = decode::<Twist>(&s.payload().to_bytes()) {
                            tracer.on_command(&t.robot, t.stamp, at);
                        }
                    }
                    Arrival::Plan(s) => {
                        if let Some(l) = decode::<PlanSummary>(&s.payload().to_bytes()).ok().and_then(|p| tracer.on_plan(&p)) {
                            lock(&commands).push(l);
                        }
                    }
                    Arrival::Estimate(s) => {
                        let Ok(c) = decode::<CoeffEstimate>(&s.payload().to_bytes()) else { continue };
                        if let Some(ms) = tracer.on_estimate(&c.robot, c.stamp, at) {
                            lock(&latencies).push(ms);
                        }
                        let record = Record {
                            t: at.saturating_duration_since(started).as_secs_f64(),
                            covariance_trace: c.covariance_trace(),
                            robot: c.robot,
                            seq: c.seq,
                            terrain: c.terrain,
                            prediction_error: c.prediction_error,
                            nis: c.nis,
                            alpha: c.alpha,
                            seeded_from: c.seeded.map(|s| s.terrain),
                        };
                        lock(&records).push(record);
                    }
                }
            }
        });
        Ok(rec)
    }

    /// Every estimate recorded so far, in arrival order.
    pub fn snapshot(&self) -> Vec<Record> {
        lock(&self.records).clone()
    }

    /// Odometry -> coefficient estimate latencies (ms) seen so far.
    pub fn latencies_ms(&self) -> Vec<f64> {
        lock(&self.latencies_ms).clone()
    }

    /// Odometry -> command latencies seen so far (commands of plans that ran).
    pub fn command_latencies(&self) -> Vec<CommandLatency> {
        lock(&self.command_latencies).clone()
    }

    /// Samples dropped because they named a robot not in the fleet.
    pub fn ignored(&self) -> u64 {
        self.ignored.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use grip_proto::msg::PlanStatus;
    use grip_proto::SCHEMA_VERSION;

    fn plan(robot: &str, stamp: f64, odometry_stamp: Option<f64>) -> PlanSummary {
        PlanSummary {
            fallback: None,
            uncertainty: None,
            schema_version: SCHEMA_VERSION,
            robot: robot.into(),
            seq: 1,
            stamp,
            status: PlanStatus::Driving,
            command: [0.5, 0.0],
            cost: 1.0,
            iteration_ms: 14.0,
            samples: 256,
            horizon: 20,
            nominal: vec![],
            waypoint: 0,
            model_id: None,
            odometry_stamp,
        }
    }

    #[test]
    fn commands_are_traced_to_the_odometry_their_plan_started_from() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-6;
        let mut tracer = Tracer::default();
        tracer.on_odometry("a", 1.25, at(0));
        tracer.on_odometry("b", 1.25, at(10));
        assert!(tracer.on_estimate("a", 1.25, at(1)).is_some_and(|ms| close(ms, 1.0)));
        assert!(tracer.on_estimate("a", 9.0, at(1)).is_none(), "unseen odometry");
        // The same odometry stamp of another robot is another sample.
        tracer.on_command("a", 1000.5, at(70));
        tracer.on_command("b", 1000.5, at(95));
        let l = tracer.on_plan(&plan("a", 1000.5, Some(1.25))).unwrap_or_else(|| panic!("a's command is traced"));
        assert!(close(l.total_ms, 70.0) && l.compute_ms == 14.0, "{l:?}");
        assert!(tracer.on_plan(&plan("a", 1000.5, Some(1.25))).is_none(), "a command counts once");
        assert!(tracer.on_plan(&plan("b", 1000.5, None)).is_none(), "no plan ran (stopped): nothing to trace");
        tracer.on_command("b", 1000.6, at(120));
        let l = tracer.on_plan(&plan("b", 1000.6, Some(1.25))).unwrap_or_else(|| panic!("b's command is traced"));
        assert!(close(l.total_ms, 110.0), "{l:?}");
    }

    fn rec(t: f64, robot: &str, terrain: &str, err: f64) -> Record {
        Record {
            t,
            robot: robot.into(),
            seq: 0,
            terrain: Some(terrain.into()),
            prediction_error: err,
            covariance_trace: 1.0,
            nis: 1.0,
            alpha: vec![],
            seeded_from: None,
        }
    }

    #[test]
    fn segments_split_on_terrain_and_average_windows() {
        let mut r: Vec<Record> = (0..30).map(|i| rec(i as f64, "a", "grass", 1.0)).collect();
        // The label transition (predicted as grass) is left out of both windows.
        r.push(rec(30.0, "a", "ice", 100.0));
        r.extend((31..71).map(|i| rec(i as f64, "a", "ice", if i < 51 { 4.0 } else { 2.0 })));
        r.push(rec(0.0, "b", "grass", 9.0));
        let s = segments(&r);
        assert_eq!(s.len(), 3);
        assert_eq!((s[1].terrain.as_deref(), s[1].samples, s[1].first_window_error, s[1].later_error), (Some("ice"), 41, 4.0, 2.0));
        assert_eq!(s[2].robot, "b");
        assert!(s[2].first_window_error.is_nan() && s[2].later_error.is_nan());
        let (first, later) = visit_windows(&[9.0, 1.0, 3.0]);
        assert!(first == 2.0 && later.is_nan(), "{first} {later}");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    #[allow(clippy::unwrap_used)]
    async fn only_the_fleets_own_robots_are_recorded() {
        use grip_proto::msg::UpdateOutcome;
        use grip_proto::{encode, ModelId};
        // A session of its own, linked to nothing: samples are delivered
        // in the publishing put, so counts are final when it returns.
        let config =
            r#"{ mode: "peer", listen: { endpoints: [] }, connect: { endpoints: [] }, scouting: { multicast: { enabled: false } } }"#;
        let session = zenoh::open(zenoh::Config::from_json5(config).unwrap()).await.unwrap();
        let keys = Keys::new("recorder-test").unwrap();
        let recorder = Recorder::start(&session, &keys, &["robot-a".to_owned()]).await.unwrap();
        let estimate = |robot: &str| CoeffEstimate {
            schema_version: SCHEMA_VERSION,
            robot: robot.into(),
            model_id: ModelId::from_digest(&[7; 16]),
            seq: 1,
            stamp: 0.5,
            terrain: Some("ice".into()),
            alpha: vec![1.0],
            covariance: vec![0.1],
            prediction_error: 0.01,
            nis: 1.0,
            outcome: UpdateOutcome::Accepted,
            segment_samples: 1,
            seeded: None,
        };
        let flood = 2_000;
        for i in 0..flood {
            let name = format!("stranger-{i}");
            session.put(keys.coeffs(&name).unwrap(), encode(&estimate(&name))).await.unwrap();
            session.put(keys.odom(&name).unwrap(), "garbage").await.unwrap();
        }
        session.put(keys.coeffs("robot-a").unwrap(), encode(&estimate("robot-a"))).await.unwrap();
        assert_eq!(recorder.ignored(), 2 * flood);
        // The recorder's task takes what was queued in order: robot-a's
        // record arrives, and nothing else ever does.
        let deadline = Instant::now() + Duration::from_secs(10);
        while recorder.snapshot().is_empty() {
            assert!(Instant::now() < deadline, "robot-a's estimate was never recorded");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let robots: Vec<String> = recorder.snapshot().into_iter().map(|r| r.robot).collect();
        assert_eq!(robots, ["robot-a"]);
        session.close().await.unwrap();
    }
}
