//! The live fleet view behind the operators' page: what the gateway has
//! seen of each robot (pose and trail, estimate with its last minutes,
//! plan, collisions), the registry's entries and every service's health.
//!
//! [`FleetView`] is state only, no I/O: it takes messages and the time they
//! arrived, and answers frames, JSON objects the page applies as they come
//! (a `snapshot` when a page connects, then every [`TICK`] an `update`
//! with what changed). [`Live::start`] feeds it from Zenoh: subscriptions
//! to every robot's `odom`, `coeffs`, `plan` and `collision`, and a poll of
//! the registry's entries and the services' health (those are queryables,
//! not publications).
//!
//! Robots publish at 10-50 Hz; the page gets at most one update per tick
//! with the last value of each, so what a browser receives grows with the
//! number of robots, not with their rates (docs/operators.md measures it).
//!
//! One file: `Live` is the thin I/O shell of `FleetView` (subscriptions, a
//! poll and the tick, each taking the view's lock to call into it), and the
//! frames they send are one format with the page's `web/app.js`; about 200
//! of the lines are tests of the view.

use grip_proto::msg::{CoeffEstimate, Collision, Health, HealthStatus, Odometry, PlanStatus, PlanSummary, RegistryEntry, UpdateOutcome};
use grip_proto::Keys;
use grip_runtime::Counters;
use serde_json::{json, Map, Value};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::sync::broadcast;
use zenoh::Session;

/// How often changes go to the pages.
pub const TICK: Duration = Duration::from_millis(250);
/// How often the registry's entries and the services' health are asked.
pub const POLL: Duration = Duration::from_secs(2);
/// The window of the gate's decisions and the mean NIS.
pub const WINDOW_S: f64 = 60.0;
/// Trail points kept per robot, one every [`TRAIL_STEP_M`] of travel.
pub const TRAIL_POINTS: usize = 400;
/// Metres of travel between trail points (one is also added wherever the
/// terrain changes).
pub const TRAIL_STEP_M: f64 = 0.25;
/// Seconds of trace P and mean NIS kept per robot, one point a second.
pub const HISTORY_POINTS: usize = 300;
/// Recent collisions kept per robot (for the map).
pub const COLLISIONS_KEPT: usize = 20;
/// Robots shown at most: a flood of made-up names (where no access control
/// binds names to identities, as in the local fleet) must not grow the
/// gateway or every page without bound. #25's fleet size.
pub const MAX_ROBOTS: usize = 1000;
/// A service that has not answered for this long is shown as not answering.
pub const SILENT_AFTER_S: f64 = 3.0 * 2.0;

/// Rounded to a centimetre (or a hundredth of a radian, of a m/s): a map
/// needs no more, and every digit less is bytes less to every page.
fn cm(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

/// Points of a planned path drawn: every other one, and the last.
fn thinned(path: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let last = path.len().saturating_sub(1);
    path.iter().enumerate().filter(|(i, _)| i % 2 == 0 || *i == last).map(|(_, p)| [cm(p[0]), cm(p[1])]).collect()
}

#[derive(Debug, Default)]
struct RobotView {
    pose: Option<Value>,
    last_trail_point: Option<([f64; 2], Option<String>)>,
    /// `[x, y, terrain]`.
    trail: VecDeque<Value>,
    /// Trail points ever added; the page uses it to skip points it has.
    trail_total: u64,
    trail_sent: u64,
    estimate: Option<CoeffEstimate>,
    estimate_received: f64,
    /// (arrival, NIS, outcome) of the last [`WINDOW_S`].
    decisions: VecDeque<(f64, f64, UpdateOutcome)>,
    history: VecDeque<[f64; 3]>,
    history_total: u64,
    history_sent: u64,
    last_history: f64,
    plan: Option<Value>,
    /// Arrival of the last odometry and plan (0: none yet), for /metrics.
    odometry_received: f64,
    plan_received: f64,
    plan_stopped: bool,
    collisions: VecDeque<[f64; 3]>,
    collisions_total: u64,
}

impl RobotView {
    fn forget_before(&mut self, now: f64) {
        while self.decisions.front().is_some_and(|d| d.0 < now - WINDOW_S) {
            self.decisions.pop_front();
        }
    }

    /// Mean of the finite NIS values over the window; none without one.
    fn mean_nis(&self) -> Option<f64> {
        let (sum, n) = self.decisions.iter().map(|d| d.1).filter(|v| v.is_finite()).fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
        (n > 0).then(|| sum / n as f64)
    }

    /// Mean NIS and the gate's decisions over the window.
    fn window(&self) -> Value {
        let n = self.decisions.len();
        let count = |o: UpdateOutcome| self.decisions.iter().filter(|d| d.2 == o).count();
        let mean_nis = self.mean_nis();
        json!({
            "seconds": WINDOW_S,
            "updates": n,
            "accepted": count(UpdateOutcome::Accepted),
            "gated": count(UpdateOutcome::Gated),
            "regime_change": count(UpdateOutcome::RegimeChange),
            "mean_nis": mean_nis,
        })
    }

    fn estimate_json(e: &CoeffEstimate, received: f64) -> Value {
        json!({
            "seq": e.seq,
            "stamp": e.stamp,
            "model_id": e.model_id.as_str(),
            "terrain": e.terrain,
            "alpha": e.alpha,
            "sigma": e.sigma(),
            "trace_p": e.covariance_trace(),
            "nis": e.nis,
            "prediction_error": e.prediction_error,
            "outcome": e.outcome,
            "segment_samples": e.segment_samples,
            "seeded": e.seeded,
            "received": received,
        })
    }

    /// The robot as a frame shows it: everything for a snapshot, and for an
    /// update the trail and history points since the last update.
    fn frame(&self, full: bool) -> Value {
        let trail_from = if full { self.trail_total - self.trail.len() as u64 } else { self.trail_sent };
        let history_from = if full { self.history_total - self.history.len() as u64 } else { self.history_sent };
        let since = |total: u64, from: u64, len: usize| len.saturating_sub((total - from) as usize);
        let trail: Vec<&Value> = self.trail.iter().skip(since(self.trail_total, trail_from, self.trail.len())).collect();
        let history: Vec<&[f64; 3]> = self.history.iter().skip(since(self.history_total, history_from, self.history.len())).collect();
        json!({
            "pose": self.pose,
            "trail_from": self.trail_total - trail.len() as u64,
            "trail": trail,
            "estimate": self.estimate.as_ref().map(|e| Self::estimate_json(e, self.estimate_received)),
            "window": self.window(),
            "history_from": self.history_total - history.len() as u64,
            "history": history,
            "plan": self.plan,
            "collisions": self.collisions,
            "collisions_total": self.collisions_total,
        })
    }
}

/// One robot as the gateway sees it from the fleet's messages: how long
/// since each of its streams was last heard, and its estimate's state.
/// Ages are `None` before the first message.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotMetrics {
    /// The robot's name.
    pub robot: String,
    /// Seconds since its last odometry arrived.
    pub odometry_age_s: Option<f64>,
    /// Seconds since its last coefficient estimate arrived.
    pub estimate_age_s: Option<f64>,
    /// Seconds since its last plan summary arrived.
    pub plan_age_s: Option<f64>,
    /// The last plan says the planner stopped the robot.
    pub plan_stopped: bool,
    /// Trace of the last estimate's covariance P (`None` before an estimate).
    pub trace_p: Option<f64>,
    /// Mean of the finite NIS values over [`WINDOW_S`] (`None` without one).
    pub mean_nis: Option<f64>,
    /// Updates the innovation gate held back over [`WINDOW_S`].
    pub gated: usize,
    /// Collisions reported since the gateway started watching the robot.
    pub collisions: u64,
}

/// What the page shows, kept up to date from the fleet's messages.
#[derive(Debug, Default)]
pub struct FleetView {
    fleet: String,
    robots: BTreeMap<String, RobotView>,
    entries: BTreeMap<String, (RegistryEntry, f64)>,
    services: BTreeMap<String, (Health, f64)>,
    dirty_robots: BTreeSet<String>,
    dirty_entries: BTreeSet<String>,
    dirty_services: bool,
}

impl FleetView {
    /// An empty view of fleet `fleet` (the name frames carry).
    pub fn new(fleet: &str) -> Self {
        FleetView { fleet: fleet.to_owned(), ..Default::default() }
    }

    /// The robot's view, new if there is room ([`MAX_ROBOTS`]).
    fn robot(&mut self, name: &str) -> Option<&mut RobotView> {
        if !self.robots.contains_key(name) && self.robots.len() >= MAX_ROBOTS {
            return None;
        }
        self.dirty_robots.insert(name.to_owned());
        Some(self.robots.entry(name.to_owned()).or_default())
    }

    /// Each message's effect; false when it was not taken (a robot past
    /// [`MAX_ROBOTS`]).
    pub fn odometry(&mut self, odom: &Odometry, now: f64) -> bool {
        let Some(robot) = self.robot(&odom.robot) else { return false };
        let p = odom.pose;
        robot.pose = Some(json!({
            "x": cm(p.x), "y": cm(p.y), "yaw": cm(p.yaw), "speed": cm(odom.twist.vx.hypot(odom.twist.vy)),
            "terrain": odom.terrain, "stamp": odom.stamp, "received": now,
        }));
        robot.odometry_received = now;
        let here = [cm(p.x), cm(p.y)];
        // A point every step of travel, and where the terrain changes.
        let new_point = robot
            .last_trail_point
            .as_ref()
            .is_none_or(|(q, terrain)| (q[0] - here[0]).hypot(q[1] - here[1]) >= TRAIL_STEP_M || *terrain != odom.terrain);
        if new_point {
            robot.last_trail_point = Some((here, odom.terrain.clone()));
            robot.trail.push_back(json!([here[0], here[1], odom.terrain]));
            robot.trail_total += 1;
            if robot.trail.len() > TRAIL_POINTS {
                robot.trail.pop_front();
            }
        }
        true
    }

    /// Takes a coefficient estimate that arrived at `now` (seconds), adding
    /// its gate decision and NIS to the window; false for a robot past [`MAX_ROBOTS`].
    pub fn estimate(&mut self, estimate: CoeffEstimate, now: f64) -> bool {
        let Some(robot) = self.robot(&estimate.robot) else { return false };
        robot.decisions.push_back((now, estimate.nis, estimate.outcome));
        robot.forget_before(now);
        robot.estimate = Some(estimate);
        robot.estimate_received = now;
        true
    }

    /// Takes a plan summary (status, command, a thinned nominal path);
    /// false for a robot past [`MAX_ROBOTS`].
    pub fn plan(&mut self, plan: &PlanSummary, now: f64) -> bool {
        let (status, reason) = match &plan.status {
            PlanStatus::Driving => ("driving", None),
            PlanStatus::Reached => ("reached", None),
            PlanStatus::Stopped(why) => ("stopped", Some(why.as_str())),
        };
        let nominal = thinned(&plan.nominal);
        let value = json!({
            "seq": plan.seq, "status": status, "reason": reason, "command": plan.command, "cost": plan.cost,
            "iteration_ms": plan.iteration_ms, "samples": plan.samples, "horizon": plan.horizon,
            "waypoint": plan.waypoint, "nominal": nominal, "fallback": plan.fallback,
            "uncertainty": plan.uncertainty.as_ref().map(|u| json!({"method": u.method, "speed_limit": u.speed_limit})),
        });
        let Some(robot) = self.robot(&plan.robot) else { return false };
        robot.plan = Some(value);
        robot.plan_received = now;
        robot.plan_stopped = matches!(plan.status, PlanStatus::Stopped(_));
        true
    }

    /// Takes a collision report (its position kept for the map, the last
    /// [`COLLISIONS_KEPT`]); false for a robot past [`MAX_ROBOTS`].
    pub fn collision(&mut self, collision: &Collision, now: f64) -> bool {
        let Some(robot) = self.robot(&collision.robot) else { return false };
        robot.collisions.push_back([cm(collision.position[0]), cm(collision.position[1]), now]);
        robot.collisions_total += 1;
        if robot.collisions.len() > COLLISIONS_KEPT {
            robot.collisions.pop_front();
        }
        true
    }

    /// The registry's entries as one poll answered them (keyed by their
    /// Zenoh key). An entry a poll misses is kept: the registry may just
    /// have been slow, and entries are never deleted.
    pub fn entries(&mut self, entries: Vec<(String, RegistryEntry)>, now: f64) {
        for (key, entry) in entries {
            let changed = self.entries.get(&key).is_none_or(|(old, _)| *old != entry);
            if changed {
                self.dirty_entries.insert(key.clone());
                self.entries.insert(key, (entry, now));
            }
        }
    }

    /// Every service's health as one poll answered it (none, when the
    /// poll failed: those not heard from for [`SILENT_AFTER_S`] show so).
    pub fn health(&mut self, replies: Vec<Health>, now: f64) {
        for h in replies {
            self.services.insert(format!("{}/{}", h.service, h.instance), (h, now));
        }
        self.dirty_services = true;
    }

    /// Once a [`TICK`]: a point of each robot's history every second.
    pub fn tick(&mut self, now: f64) {
        let mut changed = Vec::new();
        for (name, robot) in &mut self.robots {
            robot.forget_before(now);
            let Some(estimate) = &robot.estimate else { continue };
            if now - robot.last_history >= 1.0 {
                robot.last_history = now;
                let mean = robot.mean_nis().unwrap_or(f64::NAN);
                robot.history.push_back([now.round(), estimate.covariance_trace(), mean]);
                robot.history_total += 1;
                if robot.history.len() > HISTORY_POINTS {
                    robot.history.pop_front();
                }
                changed.push(name.clone());
            }
        }
        self.dirty_robots.extend(changed);
    }

    fn services_json(&self, now: f64) -> Value {
        let mut out = Map::new();
        for (key, (h, seen)) in &self.services {
            let (status, reason) = match &h.status {
                _ if now - seen > SILENT_AFTER_S => ("silent", Some(format!("no answer for {:.0} s", now - seen))),
                HealthStatus::Ok => ("ok", None),
                HealthStatus::Degraded(why) => ("degraded", Some(why.clone())),
            };
            out.insert(
                key.clone(),
                json!({"service": h.service, "instance": h.instance, "status": status, "reason": reason,
                       "uptime_s": h.uptime_s, "counters": h.counters, "gauges": h.gauges, "seen": seen}),
            );
        }
        Value::Object(out)
    }

    fn entry_json(entry: &RegistryEntry, seen: f64) -> Value {
        let k = entry.alpha.len();
        json!({
            "model_id": entry.model_id.as_str(), "terrain": entry.terrain, "version": entry.version,
            "revision": entry.revision, "contributions": entry.contributions, "contributors": entry.contributors,
            "alpha": entry.alpha, "trace_p": grip_proto::msg::trace(&entry.covariance, k), "spread": entry.spread,
            "created": entry.created, "updated": entry.updated, "seen": seen,
        })
    }

    /// Everything, for a page that has just connected.
    pub fn snapshot(&self, now: f64) -> Value {
        let robots: Map<String, Value> = self.robots.iter().map(|(n, r)| (n.clone(), r.frame(true))).collect();
        let entries: Map<String, Value> = self.entries.iter().map(|(k, (e, seen))| (k.clone(), Self::entry_json(e, *seen))).collect();
        json!({"kind": "snapshot", "fleet": self.fleet, "schema_version": grip_proto::SCHEMA_VERSION, "now": now,
               "robots": robots, "entries": entries, "services": self.services_json(now)})
    }

    /// Every robot as the gateway sees it, for `/metrics`.
    pub fn robot_metrics(&self, now: f64) -> Vec<RobotMetrics> {
        let age = |at: f64| (at > 0.0).then(|| (now - at).max(0.0));
        self.robots
            .iter()
            .map(|(name, r)| RobotMetrics {
                robot: name.clone(),
                odometry_age_s: age(r.odometry_received),
                estimate_age_s: age(r.estimate_received),
                plan_age_s: age(r.plan_received),
                plan_stopped: r.plan_received > 0.0 && r.plan_stopped,
                trace_p: r.estimate.as_ref().map(CoeffEstimate::covariance_trace),
                mean_nis: r.mean_nis(),
                gated: r.decisions.iter().filter(|d| d.2 == UpdateOutcome::Gated).count(),
                collisions: r.collisions_total,
            })
            .collect()
    }

    /// What changed since the last update, or `None` when nothing did.
    pub fn take_update(&mut self, now: f64) -> Option<Value> {
        if self.dirty_robots.is_empty() && self.dirty_entries.is_empty() && !self.dirty_services {
            return None;
        }
        let mut robots = Map::new();
        for name in std::mem::take(&mut self.dirty_robots) {
            if let Some(robot) = self.robots.get_mut(&name) {
                robots.insert(name, robot.frame(false));
                robot.trail_sent = robot.trail_total;
                robot.history_sent = robot.history_total;
            }
        }
        let entries: Map<String, Value> = std::mem::take(&mut self.dirty_entries)
            .into_iter()
            .filter_map(|k| self.entries.get(&k).map(|(e, seen)| (k.clone(), Self::entry_json(e, *seen))))
            .collect();
        let services = if std::mem::take(&mut self.dirty_services) { self.services_json(now) } else { json!({}) };
        Some(json!({"kind": "update", "fleet": self.fleet, "now": now, "robots": robots, "entries": entries, "services": services}))
    }
}

/// The view, fed from Zenoh, and the updates every page subscribes to.
#[derive(Clone, Debug)]
pub struct Live {
    view: Arc<Mutex<FleetView>>,
    updates: broadcast::Sender<Arc<str>>,
}

fn lock(view: &Mutex<FleetView>) -> MutexGuard<'_, FleetView> {
    // A panic while holding it leaves plain data: still good to show.
    view.lock().unwrap_or_else(|e| e.into_inner())
}

impl Live {
    /// Subscribes to the fleet's robots and starts polling the registry and
    /// health. Undecodable messages are counted (`live.rejected`), never
    /// shown, and so are robots past [`MAX_ROBOTS`] (`live.rejected.too_many_robots`).
    pub async fn start(session: Session, keys: Keys, counters: Counters, timeout: Duration) -> anyhow::Result<Self> {
        let view = Arc::new(Mutex::new(FleetView::new(keys.fleet())));
        let (updates, _) = broadcast::channel(64);
        let live = Live { view, updates };
        live.subscribe(&session, &keys, "odom", &counters, |m: &Odometry| &m.robot, |v, m, now| v.odometry(&m, now)).await?;
        live.subscribe(&session, &keys, "coeffs", &counters, |m: &CoeffEstimate| &m.robot, |v, m, now| v.estimate(m, now)).await?;
        live.subscribe(&session, &keys, "plan", &counters, |m: &PlanSummary| &m.robot, |v, m, now| v.plan(&m, now)).await?;
        live.subscribe(&session, &keys, "collision", &counters, |m: &Collision| &m.robot, |v, m, now| v.collision(&m, now)).await?;
        tokio::spawn(live.clone().poll(session.clone(), keys, counters, timeout));
        tokio::spawn(live.clone().broadcast(session));
        Ok(live)
    }

    async fn subscribe<M: grip_proto::Message + 'static>(
        &self,
        session: &Session,
        keys: &Keys,
        leaf: &str,
        counters: &Counters,
        robot_of: fn(&M) -> &String,
        apply: impl Fn(&mut FleetView, M, f64) -> bool + Send + Sync + 'static,
    ) -> anyhow::Result<()> {
        let (view, counters) = (self.view.clone(), counters.clone());
        // A message about another robot than its key says is not shown.
        grip_runtime::on_robot_messages(session, keys, leaf, robot_of, move |msg: Option<M>| match msg {
            Some(msg) => {
                if !apply(&mut lock(&view), msg, grip_runtime::unix_now()) {
                    counters.incr("live.rejected.too_many_robots");
                }
            }
            None => counters.incr("live.rejected"),
        })
        .await
    }

    async fn poll(self, session: Session, keys: Keys, counters: Counters, timeout: Duration) {
        let mut every = tokio::time::interval(POLL);
        while !session.is_closed() {
            every.tick().await;
            let (entry_keys, health_keys) = (keys.registry_entry_all(), keys.health_all());
            let (entries, health) = tokio::join!(
                grip_runtime::get_all::<RegistryEntry>(&session, &entry_keys, None, timeout),
                grip_runtime::get_all::<Health>(&session, &health_keys, None, timeout),
            );
            let now = grip_runtime::unix_now();
            let mut view = lock(&self.view);
            if let Ok(replies) = entries {
                view.entries(replies.into_iter().filter_map(|r| r.map_err(|_| counters.incr("live.rejected")).ok()).collect(), now);
            }
            match health {
                Ok(replies) => view.health(
                    replies.into_iter().filter_map(|r| r.map_err(|_| counters.incr("live.rejected")).ok().map(|(_, h)| h)).collect(),
                    now,
                ),
                // Nobody answered at all: the services shown still age into "silent".
                Err(_) => {
                    counters.incr("live.poll_failed");
                    view.health(Vec::new(), now);
                }
            }
        }
    }

    /// Until the session closes: the fleet is gone, and so are the pages' streams.
    async fn broadcast(self, session: Session) {
        let mut every = tokio::time::interval(TICK);
        while !session.is_closed() {
            every.tick().await;
            let now = grip_runtime::unix_now();
            let update = {
                let mut view = lock(&self.view);
                view.tick(now);
                view.take_update(now)
            };
            if let Some(update) = update {
                // No page listening is no error.
                let _ = self.updates.send(update.to_string().into());
            }
        }
    }

    /// The updates from now on, and a snapshot of everything (taken after
    /// subscribing, so no change falls between the two).
    pub fn connect(&self) -> (broadcast::Receiver<Arc<str>>, String) {
        let updates = self.updates.subscribe();
        (updates, self.snapshot())
    }

    /// A `snapshot` frame of everything now, as JSON text.
    pub fn snapshot(&self) -> String {
        lock(&self.view).snapshot(grip_runtime::unix_now()).to_string()
    }

    /// Every robot as the gateway sees it now, for `/metrics`.
    pub fn robot_metrics(&self) -> Vec<RobotMetrics> {
        lock(&self.view).robot_metrics(grip_runtime::unix_now())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_proto::msg::{BodyTwist, Pose2};
    use grip_proto::{ModelId, SCHEMA_VERSION};

    fn odom(robot: &str, x: f64, terrain: &str) -> Odometry {
        Odometry {
            schema_version: SCHEMA_VERSION,
            robot: robot.into(),
            seq: 0,
            stamp: 0.0,
            pose: Pose2 { x, y: 0.0, yaw: 0.0 },
            twist: BodyTwist { vx: 1.0, vy: 0.0, wz: 0.0 },
            terrain: Some(terrain.into()),
        }
    }

    fn estimate(robot: &str, seq: u64, nis: f64, outcome: UpdateOutcome) -> CoeffEstimate {
        CoeffEstimate {
            schema_version: SCHEMA_VERSION,
            robot: robot.into(),
            model_id: ModelId::from_digest(&[7; 16]),
            seq,
            stamp: seq as f64,
            terrain: Some("grass".into()),
            alpha: vec![1.0, -2.0],
            covariance: vec![0.04, 0.01, 0.01, 0.09],
            prediction_error: 0.1,
            nis,
            outcome,
            segment_samples: seq,
            seeded: None,
        }
    }

    fn entry(terrain: &str, revision: u64) -> RegistryEntry {
        RegistryEntry {
            schema_version: SCHEMA_VERSION,
            model_id: ModelId::from_digest(&[7; 16]),
            terrain: terrain.into(),
            alpha: vec![1.0, 2.0],
            covariance: vec![1.0, 0.0, 0.0, 2.0],
            revision,
            version: 1,
            drift: 0.0,
            spread: 0.0,
            contributions: revision,
            contributors: vec!["robot-a".into()],
            created: 0.0,
            updated: 0.0,
        }
    }

    #[test]
    fn a_snapshot_shows_the_estimate_with_its_sigma_and_the_gate_over_the_window() {
        let mut view = FleetView::new("f");
        view.estimate(estimate("robot-a", 1, 2.0, UpdateOutcome::Accepted), 100.0);
        view.estimate(estimate("robot-a", 2, 4.0, UpdateOutcome::Gated), 130.0);
        view.estimate(estimate("robot-a", 3, 9.0, UpdateOutcome::Accepted), 165.0);
        let snap = view.snapshot(165.0);
        let robot = &snap["robots"]["robot-a"];
        let e = &robot["estimate"];
        assert_eq!(e["seq"], 3);
        assert_eq!(e["alpha"], json!([1.0, -2.0]));
        assert!((e["sigma"][0].as_f64().unwrap() - 0.2).abs() < 1e-12 && (e["sigma"][1].as_f64().unwrap() - 0.3).abs() < 1e-12);
        assert!((e["trace_p"].as_f64().unwrap() - 0.13).abs() < 1e-12);
        // The first decision is older than the window at 165 s.
        let w = &robot["window"];
        assert_eq!((w["updates"].as_u64(), w["accepted"].as_u64(), w["gated"].as_u64()), (Some(2), Some(1), Some(1)));
        assert!((w["mean_nis"].as_f64().unwrap() - 6.5).abs() < 1e-12);
    }

    #[test]
    fn updates_carry_only_what_changed_and_trail_points_once() {
        let mut view = FleetView::new("f");
        view.odometry(&odom("robot-a", 0.0, "grass"), 1.0);
        view.odometry(&odom("robot-a", 0.1, "grass"), 1.1); // closer than a step: no point
        view.odometry(&odom("robot-a", 0.3, "grass"), 1.2);
        view.odometry(&odom("robot-a", 0.35, "ice"), 1.3); // the terrain changed: a point
        view.odometry(&odom("robot-b", 5.0, "grass"), 1.3);
        let first = view.take_update(1.3).unwrap();
        assert_eq!(first["robots"]["robot-a"]["trail"], json!([[0.0, 0.0, "grass"], [0.3, 0.0, "grass"], [0.35, 0.0, "ice"]]));
        assert_eq!(first["robots"]["robot-a"]["trail_from"], 0);
        assert!(view.take_update(1.4).is_none(), "nothing changed");
        view.odometry(&odom("robot-a", 1.0, "ice"), 1.5);
        let second = view.take_update(1.5).unwrap();
        let robots = second["robots"].as_object().unwrap();
        assert_eq!(robots.keys().collect::<Vec<_>>(), ["robot-a"], "robot-b did not change");
        assert_eq!(robots["robot-a"]["trail"], json!([[1.0, 0.0, "ice"]]));
        assert_eq!(robots["robot-a"]["trail_from"], 3);
        assert_eq!(robots["robot-a"]["pose"]["x"], 1.0);
        // A page connecting now gets the whole trail.
        assert_eq!(view.snapshot(1.6)["robots"]["robot-a"]["trail"].as_array().unwrap().len(), 4);
    }

    #[test]
    fn robot_metrics_age_each_stream_from_its_last_message() {
        let mut view = FleetView::new("f");
        view.odometry(&odom("robot-a", 0.0, "grass"), 10.0);
        view.estimate(estimate("robot-a", 1, 2.0, UpdateOutcome::Gated), 11.0);
        let plan = |status: PlanStatus| PlanSummary {
            schema_version: SCHEMA_VERSION,
            robot: "robot-a".into(),
            seq: 1,
            stamp: 0.0,
            status,
            command: [0.0, 0.0],
            cost: 0.0,
            iteration_ms: 5.0,
            samples: 64,
            horizon: 20,
            nominal: vec![],
            waypoint: 0,
            model_id: None,
            odometry_stamp: None,
            fallback: None,
            uncertainty: None,
        };
        view.plan(&plan(PlanStatus::Driving), 12.0);
        view.odometry(&odom("robot-b", 0.0, "grass"), 12.0);
        let m = view.robot_metrics(20.0);
        assert_eq!(m.len(), 2);
        let a = &m[0];
        assert_eq!((a.robot.as_str(), a.odometry_age_s, a.estimate_age_s, a.plan_age_s), ("robot-a", Some(10.0), Some(9.0), Some(8.0)));
        assert_eq!((a.gated, a.mean_nis, a.plan_stopped), (1, Some(2.0), false));
        assert!((a.trace_p.unwrap() - 0.13).abs() < 1e-12);
        // robot-b has sent odometry and nothing else: no plan is no age.
        assert_eq!((m[1].plan_age_s, m[1].estimate_age_s, m[1].trace_p), (None, None, None));
        view.plan(&plan(PlanStatus::Stopped("estimate too old".into())), 21.0);
        assert!(view.robot_metrics(21.0)[0].plan_stopped);
    }

    #[test]
    fn a_planned_path_is_sent_in_centimetres_every_other_point_and_the_last() {
        let path: Vec<[f64; 2]> = (0..6).map(|i| [i as f64 + 0.123_4, -0.005_1]).collect();
        assert_eq!(thinned(&path), vec![[0.12, -0.01], [2.12, -0.01], [4.12, -0.01], [5.12, -0.01]]);
        assert!(thinned(&[]).is_empty());
    }

    #[test]
    fn robots_past_the_limit_are_refused_and_known_ones_still_shown() {
        let mut view = FleetView::new("f");
        for i in 0..MAX_ROBOTS {
            assert!(view.odometry(&odom(&format!("robot-{i}"), 0.0, "grass"), 0.0));
        }
        assert!(!view.odometry(&odom("one-too-many", 0.0, "grass"), 0.0));
        assert!(!view.estimate(estimate("one-too-many", 1, 1.0, UpdateOutcome::Accepted), 0.0));
        assert!(view.estimate(estimate("robot-7", 1, 1.0, UpdateOutcome::Accepted), 0.0));
        let snap = view.snapshot(0.0);
        assert_eq!(snap["robots"].as_object().unwrap().len(), MAX_ROBOTS);
        assert!(snap["robots"].get("one-too-many").is_none());
    }

    #[test]
    fn history_gains_a_point_a_second_and_the_trail_stays_bounded() {
        let mut view = FleetView::new("f");
        for i in 0..(TRAIL_POINTS + 50) {
            view.odometry(&odom("robot-a", i as f64, "grass"), i as f64 * 0.01);
        }
        view.estimate(estimate("robot-a", 1, 3.0, UpdateOutcome::Accepted), 10.0);
        for tick in 0..12 {
            view.tick(10.0 + tick as f64 * 0.25);
        }
        let snap = view.snapshot(13.0);
        let robot = &snap["robots"]["robot-a"];
        assert_eq!(robot["trail"].as_array().unwrap().len(), TRAIL_POINTS);
        assert_eq!(robot["trail_from"], 50);
        // Ticks at 10, 11, 12 s (a second apart), each [t, trace P, mean NIS].
        assert_eq!(robot["history"], json!([[10.0, 0.13, 3.0], [11.0, 0.13, 3.0], [12.0, 0.13, 3.0]]));
    }

    #[test]
    fn an_entry_is_sent_when_it_changes_and_a_silent_service_says_so() {
        let mut view = FleetView::new("f");
        let key = "grip/f/registry/entry/m/grass".to_owned();
        view.entries(vec![(key.clone(), entry("grass", 1))], 0.0);
        assert_eq!(view.take_update(0.0).unwrap()["entries"][&key]["revision"], 1);
        view.entries(vec![(key.clone(), entry("grass", 1))], 2.0);
        assert!(view.take_update(2.0).is_none(), "the same entry again is no change");
        view.entries(vec![(key.clone(), entry("grass", 2))], 4.0);
        let update = view.take_update(4.0).unwrap();
        assert_eq!(update["entries"][&key]["revision"], 2);
        assert!((update["entries"][&key]["trace_p"].as_f64().unwrap() - 3.0).abs() < 1e-12);

        let health = |service: &str| Health {
            schema_version: SCHEMA_VERSION,
            service: service.into(),
            instance: "robot-a".into(),
            uptime_s: 5.0,
            status: HealthStatus::Degraded("no model".into()),
            counters: BTreeMap::new(),
            gauges: BTreeMap::new(),
        };
        view.health(vec![health("planner")], 10.0);
        view.health(vec![health("estimator")], 10.0 + SILENT_AFTER_S + 1.0);
        let services = view.take_update(10.0 + SILENT_AFTER_S + 1.0).unwrap()["services"].clone();
        assert_eq!(services["estimator/robot-a"]["status"], "degraded");
        assert_eq!(services["estimator/robot-a"]["reason"], "no model");
        assert_eq!(services["planner/robot-a"]["status"], "silent");
        // A poll nobody answered still ages what is shown.
        let later = 10.0 + 3.0 * SILENT_AFTER_S;
        view.health(Vec::new(), later);
        assert_eq!(view.take_update(later).unwrap()["services"]["estimator/robot-a"]["status"], "silent");
    }
}
