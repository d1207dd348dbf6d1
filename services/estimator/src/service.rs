//! The Zenoh side of the estimator: many robots on one session.

use crate::outbox::Outbox;
use crate::robot::{EstimatorConfig, Observation, RobotEstimator};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use grip_fe::Checkpoint;
use grip_proto::msg::{Contribution, ContributionAck, ContributionOutcome, EstimatorState, MatchReply, RegistryEntry, Transition};
use grip_proto::{decode, encode};
use grip_runtime::{get_one, put_json, reply_json, unix_now, HostingArgs, RejectLog, ServiceContext};
use std::collections::{HashMap, VecDeque};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::mpsc;
use zenoh::key_expr::KeyExpr;
use zenoh::sample::Locality;

/// Command-line options of the estimator service.
#[derive(Clone, Debug, Args)]
pub struct EstimatorOptions {
    /// Trained function encoder (checkpoint directory).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Which robots this process estimates: named robots, one shard of the
    /// fleet, or any robot up to a bound.
    #[command(flatten)]
    pub hosting: HostingArgs,
    /// RLS forgetting factor (paper: 0.95).
    #[arg(long, default_value_t = 0.95)]
    pub forgetting: f64,
    /// Innovation gate probability; a run of gated samples marks an unlabelled terrain change. 0 turns it off.
    #[arg(long, default_value_t = 0.9999)]
    pub gate_probability: f64,
    /// Report the segment's estimate to the registry every this many transitions.
    #[arg(long, default_value_t = 30)]
    pub contribute_every: u64,
    /// Transitions per block of a report's out-of-sample calibration
    /// (`grip_rls::SegmentFit`); a report needs two blocks.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    pub report_block: u32,
    /// Do not seed from or report to the registry (each robot alone, as in the paper).
    #[arg(long)]
    pub no_registry: bool,
    /// On a labelled terrain change, put RLS's covariance back to P_0
    /// (alpha kept) until a registry seed arrives, so a planner over the
    /// covariance is unsure where the robot has not felt the grip yet.
    #[arg(long)]
    pub reset_covariance_on_terrain_change: bool,
    /// Publish P multiplied by max(1, mean NIS / dof) (innovations'
    /// exponential mean, weight 0.05): where the model explains the data
    /// worse than P says, as after a terrain change, the estimate says so.
    #[arg(long)]
    pub inflate_covariance_by_nis: bool,
    /// How long to wait for the registry (ms).
    #[arg(long, default_value_t = 1000)]
    pub registry_timeout_ms: u64,
    /// How long a robot new to this estimator waits for the state another
    /// estimator published for it (a re-shard moves robots; docs/scale.md)
    /// before it starts from what the registry knows. Its transitions wait
    /// meanwhile. 0: do not ask.
    #[arg(long, default_value_t = 500)]
    pub handover_timeout_ms: u64,
}

impl EstimatorOptions {
    /// `grip-estimator --model MODEL`'s options: the rest at their defaults.
    pub fn new(model: impl Into<PathBuf>) -> Self {
        EstimatorOptions { model: model.into(), ..grip_runtime::options::defaults() }
    }
}

/// A registry answer on its way back to the loop that owns the estimators.
struct Seed {
    robot: String,
    segment: u64,
    entry: RegistryEntry,
    how: &'static str,
}

/// What other estimators answered for a robot new to this one.
struct Handover {
    robot: String,
    state: Option<EstimatorState>,
}

/// Transitions kept per robot while its handover is asked for; the oldest
/// go first beyond it (5 s of a 10 Hz robot).
const HANDOVER_BUFFER: usize = 50;

struct Estimator {
    ctx: ServiceContext,
    checkpoint: Arc<Checkpoint>,
    config: EstimatorConfig,
    opts: EstimatorOptions,
    robots: HashMap<String, RobotEstimator>,
    rejects: RejectLog,
    seeds: mpsc::Sender<Seed>,
    handovers: mpsc::Sender<Handover>,
    /// Robots whose handover is being asked for, with their transitions so far.
    awaiting: HashMap<String, VecDeque<Transition>>,
    outbox: Arc<Mutex<Outbox>>,
}

/// Unanswered contributions kept (per robot, terrain and segment, the
/// newest); the oldest go first beyond it.
const OUTBOX_CAPACITY: usize = 256;
/// How often unanswered contributions are sent again.
const RESEND_EVERY: Duration = Duration::from_secs(5);

fn lock(outbox: &Mutex<Outbox>) -> std::sync::MutexGuard<'_, Outbox> {
    outbox.lock().unwrap_or_else(|p| p.into_inner())
}

impl Estimator {
    fn timeout(&self) -> Duration {
        Duration::from_millis(self.opts.registry_timeout_ms)
    }

    async fn on_transition(&mut self, key: &str, bytes: &[u8]) {
        let c = self.ctx.counters.clone();
        // Another shard's robot: expected on the shared key, not an error.
        if self.opts.hosting.another_shards(&self.ctx.keys, key) {
            return c.incr("transitions.other_shard");
        }
        c.incr("transitions.received");
        let t = match decode::<Transition>(bytes) {
            Ok(t) => t,
            Err(e) => return self.rejects.reject(e.reason(), key, &e),
        };
        if self.ctx.keys.robot_of(key) != Some(t.robot.as_str()) {
            return self.rejects.reject("wrong_robot", key, &format!("transition names robot {:?}", t.robot));
        }
        if let Some(waiting) = self.awaiting.get_mut(&t.robot) {
            if waiting.len() == HANDOVER_BUFFER {
                waiting.pop_front();
                c.incr("handover.transitions_dropped");
            }
            return waiting.push_back(t);
        }
        if !self.robots.contains_key(&t.robot) {
            if !self.opts.hosting.admits(&t.robot, self.robots.len() + self.awaiting.len()) {
                return self.rejects.reject("unknown_robot", key, &format!("robot {:?} not estimated here", t.robot));
            }
            return self.ask_handover(t);
        }
        self.update(key, t).await;
    }

    /// A robot new here: ask the estimators that may have served it for
    /// its state, keeping its transitions until they answer.
    fn ask_handover(&mut self, first: Transition) {
        let robot = first.robot.clone();
        self.awaiting.insert(robot.clone(), VecDeque::from([first]));
        // The name came from a checked key, so its state key exists; without
        // one the robot starts from zero rather than wait for ever.
        let key = self.ctx.keys.state(&robot).ok();
        let (session, timeout, tx) =
            (self.ctx.session.clone(), Duration::from_millis(self.opts.handover_timeout_ms), self.handovers.clone());
        tokio::spawn(async move {
            let state = match key {
                Some(key) if !timeout.is_zero() => latest_state_elsewhere(&session, &key, timeout).await,
                _ => None,
            };
            let _ = tx.send(Handover { robot, state }).await;
        });
    }

    /// Starts estimating a robot, from the handed-over state if one came,
    /// then takes the transitions that waited for it.
    async fn on_handover(&mut self, handover: Handover) {
        let c = self.ctx.counters.clone();
        let Some(waiting) = self.awaiting.remove(&handover.robot) else { return };
        let robot = handover.robot;
        let mut est = match RobotEstimator::new(&robot, self.checkpoint.clone(), self.config.clone()) {
            Ok(e) => e,
            Err(e) => return self.rejects.reject("model_error", &robot, &e),
        };
        // Fits numbered from now in ms: apart from every earlier process's
        // fits for this robot (RobotEstimator::number_fits_from).
        est.number_fits_from((unix_now() * 1e3) as u64);
        let mut resumed_after = None;
        match handover.state {
            Some(state) => match est.resume(&state) {
                Ok(()) => {
                    c.incr("handover.resumed");
                    resumed_after = state.last_seq;
                    tracing::info!(robot, last_seq = ?state.last_seq, terrain = ?state.terrain, "resuming from another estimator's state");
                }
                Err(e) => self.rejects.reject("bad_handover", &robot, &e),
            },
            None => {
                c.incr("handover.none");
                tracing::info!(robot, "estimating from zero knowledge");
            }
        }
        self.robots.insert(robot.clone(), est);
        let key = self.ctx.keys.transition(&robot).unwrap_or_default();
        for t in waiting {
            // What the other estimator had taken is in its state already.
            if resumed_after.is_some_and(|last| t.seq <= last) {
                c.incr("handover.transitions_known");
                continue;
            }
            self.update(&key, t).await;
        }
    }

    async fn update(&mut self, key: &str, t: Transition) {
        let c = self.ctx.counters.clone();
        let Some(est) = self.robots.get_mut(&t.robot) else { return };
        let obs = match est.observe(&t) {
            Ok(o) => o,
            Err(e) => return self.rejects.reject(e.reason(), key, &e),
        };
        let segment = est.segment();
        let request = obs.unlabelled_change.then(|| est.match_request()).flatten();
        c.incr("updates");
        if obs.numbering_restarted {
            c.incr("restarted.numbering");
            tracing::warn!(robot = t.robot, seq = t.seq, "transition numbering restarted (ingest restarted?): following it");
        }
        self.publish(&t.robot, obs, segment, request).await;
    }

    /// Sends one contribution; without an answer it goes to the outbox.
    fn contribute(&self, segment: u64, contribution: Contribution) {
        // The robot's name was checked when it was configured.
        let Ok(key) = self.ctx.keys.registry_contribute(&contribution.robot) else { return };
        let ticket = lock(&self.outbox).send(segment, &contribution);
        let (session, counters, timeout, outbox) =
            (self.ctx.session.clone(), self.ctx.counters.clone(), self.timeout(), self.outbox.clone());
        tokio::spawn(async move {
            let sent = std::time::Instant::now();
            match get_one::<ContributionAck>(&session, &key, Some(encode(&contribution)), timeout).await {
                Ok(ack) => {
                    // From the query to its answer: the registry's queue, its durable commit and two network hops.
                    counters.observe("contributions.ack_ms", sent.elapsed().as_secs_f64() * 1e3);
                    lock(&outbox).answered(&ticket);
                    match ack.outcome {
                        ContributionOutcome::Created | ContributionOutcome::Fused => counters.incr("contributions.acknowledged"),
                        ContributionOutcome::NewVersion => {
                            counters.incr("contributions.acknowledged");
                            counters.incr("contributions.new_version");
                        }
                        ContributionOutcome::Rejected(why) => {
                            counters.incr("contributions.refused");
                            tracing::info!(
                                robot = contribution.robot,
                                terrain = contribution.terrain,
                                "registry refused contribution: {why}"
                            );
                        }
                    }
                }
                Err(e) => {
                    counters.incr("contributions.unacknowledged");
                    tracing::warn!("contribution not acknowledged, kept to send again: {e:#}");
                    if lock(&outbox).unanswered(ticket, contribution) {
                        counters.incr("contributions.dropped");
                    }
                }
            }
            counters.set_gauge("contributions.pending", lock(&outbox).len() as f64);
        });
    }

    /// Sends again what the registry has not answered (it was down, or
    /// this robot was cut off).
    fn resend_pending(&self) {
        let pending = lock(&self.outbox).take_all();
        for (segment, contribution) in pending {
            self.ctx.counters.incr("contributions.resent");
            self.contribute(segment, contribution);
        }
    }

    async fn publish(&self, robot: &str, obs: Observation, segment: u64, request: Option<grip_proto::msg::MatchRequest>) {
        let c = &self.ctx.counters;
        match self.ctx.keys.coeffs(robot) {
            Ok(key) => {
                if let Err(e) = put_json(&self.ctx.session, &key, &obs.estimate).await {
                    c.incr("errors.publish");
                    tracing::warn!("{e:#}");
                }
            }
            Err(e) => tracing::warn!("{e}"),
        }
        if self.opts.no_registry {
            return;
        }
        for mut contribution in obs.contributions {
            contribution.stamp = unix_now();
            self.contribute(segment, contribution);
        }
        if let Some(terrain) = obs.entered {
            self.ask_seed(robot, segment, terrain, "label");
        }
        if let Some(request) = request {
            let (session, keys, counters, timeout, tx, robot) =
                (self.ctx.session.clone(), self.ctx.keys.clone(), c.clone(), self.timeout(), self.seeds.clone(), robot.to_owned());
            tokio::spawn(async move {
                counters.incr("registry.match_requests");
                let reply = match get_one::<MatchReply>(&session, &keys.registry_match(), Some(encode(&request)), timeout).await {
                    Ok(r) => r,
                    Err(e) => return tracing::warn!("registry match: {e:#}"),
                };
                let Some(best) = reply.scores.first() else { return };
                let Ok(key) = keys.registry_entry(&request.model_id, &best.terrain) else { return };
                match get_one::<RegistryEntry>(&session, &key, None, timeout).await {
                    Ok(entry) => {
                        let _ = tx.send(Seed { robot, segment, entry, how: "match" }).await;
                    }
                    Err(e) => tracing::warn!("registry entry {key}: {e:#}"),
                }
            });
        }
    }

    fn ask_seed(&self, robot: &str, segment: u64, terrain: String, how: &'static str) {
        let Ok(key) = self.ctx.keys.registry_entry(self.checkpoint.id(), &terrain) else { return };
        let (session, counters, timeout, tx, robot) =
            (self.ctx.session.clone(), self.ctx.counters.clone(), self.timeout(), self.seeds.clone(), robot.to_owned());
        tokio::spawn(async move {
            counters.incr("registry.seed_requests");
            match get_one::<RegistryEntry>(&session, &key, None, timeout).await {
                Ok(entry) => {
                    let _ = tx.send(Seed { robot, segment, entry, how }).await;
                }
                Err(e) => {
                    counters.incr("registry.no_seed");
                    tracing::info!(terrain, "no registry seed: {e:#}");
                }
            }
        });
    }

    fn apply_seed(&mut self, seed: Seed) {
        let c = self.ctx.counters.clone();
        let Some(est) = self.robots.get_mut(&seed.robot) else { return };
        if est.segment() != seed.segment {
            c.incr("seeds.stale");
            return;
        }
        if seed.how == "match" {
            let (theirs, ours) = (est.window_mse(&seed.entry.alpha), est.window_mse(est.alpha()));
            // NaN (no data) counts as not better.
            if theirs.partial_cmp(&ours) != Some(std::cmp::Ordering::Less) {
                c.incr("seeds.match_not_better");
                return;
            }
        }
        match est.seed(&seed.entry, seed.how, unix_now()) {
            Ok(()) => {
                c.incr("seeds.applied");
                tracing::info!(
                    robot = seed.robot,
                    terrain = seed.entry.terrain,
                    revision = seed.entry.revision,
                    how = seed.how,
                    "seeded from registry"
                );
            }
            Err(e) => self.rejects.reject("bad_seed", &seed.robot, &e),
        }
    }

    async fn on_state_query(&self, query: zenoh::query::Query) {
        let c = &self.ctx.counters;
        c.incr("queries.state");
        // One robot's own key (what a handover asks, once per robot moved)
        // is a lookup, not a scan of every robot served.
        let asked = query.key_expr().as_str();
        let one = self.ctx.keys.robot_of(asked).filter(|r| self.ctx.keys.state(r).is_ok_and(|k| k == asked));
        let robots: Vec<(&String, &RobotEstimator)> = match one {
            Some(robot) => self.robots.get_key_value(robot).into_iter().collect(),
            None => self.robots.iter().collect(),
        };
        for (name, est) in robots {
            let Ok(key) = self.ctx.keys.state(name) else { continue };
            let Ok(ke) = KeyExpr::try_from(key.as_str()) else { continue };
            if query.key_expr().intersects(&ke) {
                let mut counters = c.counters();
                counters.retain(|k, _| !k.starts_with("queries"));
                if let Err(e) = reply_json(&query, &key, &est.state(counters)).await {
                    tracing::debug!("{e:#}");
                }
            }
        }
    }
}

/// The newest state (by transition number) that estimators other than this
/// process publish on `key`, if any answers within `timeout`.
async fn latest_state_elsewhere(session: &zenoh::Session, key: &str, timeout: Duration) -> Option<EstimatorState> {
    let replies = match session.get(key).allowed_destination(Locality::Remote).timeout(timeout).await {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!("handover query {key}: {e}");
            return None;
        }
    };
    let mut newest: Option<EstimatorState> = None;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        match decode::<EstimatorState>(&sample.payload().to_bytes()) {
            Ok(s) if newest.as_ref().is_none_or(|n| s.last_seq > n.last_seq) => newest = Some(s),
            Ok(_) => {}
            Err(e) => tracing::warn!("handover reply on {key}: {e}"),
        }
    }
    newest
}

/// Loads the model and the options into a ready configuration.
fn configure(opts: &EstimatorOptions) -> Result<(Arc<Checkpoint>, EstimatorConfig)> {
    opts.hosting.check()?;
    let checkpoint = Checkpoint::load(&opts.model).with_context(|| format!("loading model {}", opts.model.display()))?;
    let mut config = EstimatorConfig::for_model(&checkpoint);
    config.rls.forgetting = opts.forgetting;
    config.rls.gate_probability = (opts.gate_probability > 0.0).then_some(opts.gate_probability);
    if opts.contribute_every == 0 {
        bail!("--contribute-every must be at least 1");
    }
    config.contribute_every = opts.contribute_every;
    config.calibration_block = opts.report_block;
    config.reset_covariance_on_terrain_change = opts.reset_covariance_on_terrain_change;
    config.inflate_covariance_by_nis = opts.inflate_covariance_by_nis;
    config.rls.validate(checkpoint.model.num_basis(), checkpoint.model.state_dim()).map_err(|e| anyhow!("{e}"))?;
    // Fail now, not at the first transition, if the model does not fit the fleet's messages.
    RobotEstimator::new("check", Arc::new(checkpoint.clone()), config.clone())
        .map_err(|e| anyhow!("model {}: {e}", opts.model.display()))?;
    Ok((Arc::new(checkpoint), config))
}

/// Runs the estimator until the session closes.
pub async fn run(ctx: ServiceContext, opts: EstimatorOptions) -> Result<()> {
    let (checkpoint, config) = configure(&opts)?;
    let transitions = ctx
        .session
        .declare_subscriber(opts.hosting.key(&ctx.keys, "transition")?)
        .await
        .map_err(|e| anyhow!("subscribe transitions: {e}"))?;
    let states = ctx.session.declare_queryable(opts.hosting.key(&ctx.keys, "state")?).await.map_err(|e| anyhow!("state queryable: {e}"))?;
    ctx.spawn_health("estimator", Arc::new(ctx.counters.clone()));
    let (tx, mut rx) = mpsc::channel(256);
    let (handovers, mut handed_over) = mpsc::channel(256);
    let outbox = Arc::new(Mutex::new(Outbox::new(OUTBOX_CAPACITY)));
    tracing::info!(model = %checkpoint.id(), k = checkpoint.model.num_basis(), "estimator running");
    let mut est = Estimator {
        rejects: RejectLog::new(ctx.counters.clone()),
        ctx,
        checkpoint,
        config,
        opts,
        robots: HashMap::new(),
        seeds: tx,
        handovers,
        awaiting: HashMap::new(),
        outbox,
    };
    let mut resend = tokio::time::interval(RESEND_EVERY);
    resend.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = resend.tick() => est.resend_pending(),
            s = transitions.recv_async() => match s {
                Ok(s) => est.on_transition(s.key_expr().as_str(), &s.payload().to_bytes()).await,
                Err(_) => break,
            },
            q = states.recv_async() => match q {
                Ok(q) => est.on_state_query(q).await,
                Err(_) => break,
            },
            Some(seed) = rx.recv() => est.apply_seed(seed),
            Some(handover) = handed_over.recv() => est.on_handover(handover).await,
        }
    }
    Ok(())
}

#[cfg(test)]
mod options_tests {
    use super::*;

    #[test]
    fn the_typed_options_are_the_binarys_with_the_model_set() {
        let o = EstimatorOptions::new("models/m");
        assert_eq!(o.model, PathBuf::from("models/m"));
        assert_eq!((o.forgetting, o.contribute_every, o.handover_timeout_ms), (0.95, 30, 500));
        assert!(!o.no_registry && o.hosting.robots.is_empty());
    }
}
