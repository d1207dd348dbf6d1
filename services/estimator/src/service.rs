//! The Zenoh side of the estimator: many robots on one session.

use crate::outbox::Outbox;
use crate::robot::{EstimatorConfig, Observation, RobotEstimator};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use grip_fe::Checkpoint;
use grip_node::{get_one, put_json, reply_json, unix_now, RejectLog, ServiceContext};
use grip_proto::msg::{Contribution, ContributionAck, ContributionOutcome, MatchReply, RegistryEntry, Transition};
use grip_proto::{check_name, decode, encode};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::mpsc;
use zenoh::key_expr::KeyExpr;

#[derive(Clone, Debug, Args)]
pub struct EstimatorOptions {
    /// Trained function encoder (checkpoint directory).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Robots to estimate (repeatable); none = every robot that sends transitions, up to --max-robots.
    #[arg(long = "robot", value_name = "NAME")]
    pub robots: Vec<String>,
    #[arg(long, default_value_t = 1000)]
    pub max_robots: usize,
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
}

/// A registry answer on its way back to the loop that owns the estimators.
struct Seed {
    robot: String,
    segment: u64,
    entry: RegistryEntry,
    how: &'static str,
}

struct Estimator {
    ctx: ServiceContext,
    checkpoint: Arc<Checkpoint>,
    config: EstimatorConfig,
    opts: EstimatorOptions,
    robots: HashMap<String, RobotEstimator>,
    rejects: RejectLog,
    seeds: mpsc::Sender<Seed>,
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

    fn robot(&mut self, name: &str) -> Result<&mut RobotEstimator, &'static str> {
        if !self.robots.contains_key(name) {
            let allowed = if self.opts.robots.is_empty() {
                self.robots.len() < self.opts.max_robots
            } else {
                self.opts.robots.iter().any(|r| r == name)
            };
            if !allowed {
                return Err("unknown_robot");
            }
            let est = RobotEstimator::new(name, self.checkpoint.clone(), self.config.clone()).map_err(|_| "model_error")?;
            tracing::info!(robot = name, "estimating from zero knowledge");
            self.robots.insert(name.to_owned(), est);
        }
        self.robots.get_mut(name).ok_or("unknown_robot")
    }

    async fn on_transition(&mut self, key: &str, bytes: &[u8]) {
        let c = self.ctx.counters.clone();
        c.incr("transitions.received");
        let t = match decode::<Transition>(bytes) {
            Ok(t) => t,
            Err(e) => return self.rejects.reject(e.reason(), key, &e),
        };
        if self.ctx.keys.robot_of(key) != Some(t.robot.as_str()) {
            return self.rejects.reject("wrong_robot", key, &format!("transition names robot {:?}", t.robot));
        }
        let est = match self.robot(&t.robot) {
            Ok(e) => e,
            Err(reason) => return self.rejects.reject(reason, key, &format!("robot {:?} not estimated here", t.robot)),
        };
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
            match get_one::<ContributionAck>(&session, &key, Some(encode(&contribution)), timeout).await {
                Ok(ack) => {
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
        for (name, est) in &self.robots {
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

/// Loads the model and the options into a ready configuration.
fn configure(opts: &EstimatorOptions) -> Result<(Arc<Checkpoint>, EstimatorConfig)> {
    for r in &opts.robots {
        check_name("robot", r)?;
    }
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
        .declare_subscriber(ctx.keys.hosted(&opts.robots, "transition")?)
        .await
        .map_err(|e| anyhow!("subscribe transitions: {e}"))?;
    let states =
        ctx.session.declare_queryable(ctx.keys.hosted(&opts.robots, "state")?).await.map_err(|e| anyhow!("state queryable: {e}"))?;
    ctx.spawn_health("estimator", Arc::new(ctx.counters.clone()));
    let (tx, mut rx) = mpsc::channel(256);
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
        }
    }
    Ok(())
}
