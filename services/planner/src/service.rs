//! The service: subscriptions, one fixed-rate loop per robot, publishing.
//!
//! Each robot's loop owns its state (latest odometry, accepted
//! coefficients or, behind a MAML model, adapted weights, goal) and selects
//! over its three subscriptions, the scenario's goal timer and the tick;
//! MPPI runs on a blocking thread while the loop waits, so messages queue
//! in the subscribers meanwhile.
//!
//! In lockstep (`--lockstep`) there is no tick: each odometry sample is
//! planned once, after the estimate (or adapted weights) of the step it
//! ends when an estimator or adapter is there, and the command carries the
//! sample's stamp, which is what the simulated plant waits for before it
//! steps.
//!
//! One file: one loop per robot; `Robot` (about 540 lines) holds the state
//! its handlers share, `Worker` is the part of it moved to a blocking
//! thread, and `run` and `supervise` only start and watch those loops (the
//! decisions, the cost and the options are modules of their own).

use crate::cost::{CostWeights, GoalCost};
use crate::decide::{decide, Decision, PlantClock, Situation, StopReason};
use crate::options::{PlannerOptions, StaleCoeffs, Uncertainty};
use crate::ros2::RosIo;
use anyhow::{anyhow, bail, Context, Result};
use grip_fe::{Checkpoint, Model, ModelId, ModelKind};
use grip_mppi::Mppi;
use grip_proto::msg::{
    AdaptedWeights, CoeffEstimate, Goal, HealthStatus, Odometry, PlanStatus, PlanSummary, PlanUncertainty, Twist, CONTROL_DIM,
};
use grip_proto::{decode, Message, SCHEMA_VERSION};
use grip_rollout::{FeDynamics, SigmaDraws};
use grip_runtime::zenoh::sample::Sample;
use grip_runtime::{put_json, unix_now, Counters, HealthSource, RejectLog, ServiceContext};
use grip_world::Scenario;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::task::JoinSet;
use tokio::time::MissedTickBehavior;

/// What every robot loop shares.
struct Shared {
    ctx: ServiceContext,
    model: Arc<Model>,
    model_id: ModelId,
    scenario: Scenario,
    opts: PlannerOptions,
    weights: CostWeights,
    rejects: RejectLog,
    /// Largest iteration time over all robots, as f64 bits: for
    /// non-negative floats the bit patterns order like the values.
    max_ms_bits: AtomicU64,
    /// The driven robots that are ROS 2 robots.
    ros2: HashMap<String, Arc<RosIo>>,
}

struct PlannerHealth {
    counters: Counters,
    period_ms: f64,
}

impl HealthSource for PlannerHealth {
    fn counters(&self) -> &Counters {
        &self.counters
    }
    fn status(&self) -> HealthStatus {
        let n = self.counters.get("robot_loops.failed");
        if n > 0 {
            return HealthStatus::Degraded(format!("{n} robot loop(s) failed; those robots are stopped"));
        }
        match self.counters.gauges().get("iteration_ms.last") {
            Some(&ms) if ms > self.period_ms => {
                HealthStatus::Degraded(format!("last iteration took {ms:.1} ms, more than the {:.0} ms period", self.period_ms))
            }
            _ => HealthStatus::Ok,
        }
    }
}

/// Runs the planner until the session closes (or the future is dropped).
pub async fn run(ctx: ServiceContext, opts: PlannerOptions) -> Result<()> {
    opts.validate()?;
    let dir = opts.model.display().to_string();
    let checkpoint = Checkpoint::load(&opts.model).with_context(|| format!("loading the model from {dir}"))?;
    let model_id = checkpoint.id().clone();
    let model = Arc::new(checkpoint.model);
    FeDynamics::new(model.clone(), 1).with_context(|| format!("model {dir} cannot drive a planar robot"))?;
    if opts.uncertainty != Uncertainty::Ignore {
        if model.arch.kind != ModelKind::FunctionEncoder {
            bail!(
                "--uncertainty {}: needs a function encoder's coefficient covariance; {dir} is a {:?} model",
                opts.uncertainty.label(),
                model.arch.kind
            );
        }
        SigmaDraws::new(model.num_basis(), opts.draws).map_err(|e| anyhow!("--draws: {e} (the model has k = {})", model.num_basis()))?;
    }
    let scenario = match &opts.scenario {
        Some(path) => Scenario::load(path)?,
        None => Scenario::demo(),
    };
    let robots: Vec<String> =
        if opts.robots.is_empty() { scenario.robots.iter().map(|r| r.name.clone()).collect() } else { opts.robots.clone() };
    if robots.is_empty() {
        bail!("no robots to drive: pass --robot or a scenario with robots");
    }
    let mut ros2 = HashMap::new();
    if let Some(path) = &opts.ros2_robots {
        for robot in grip_ros2::config::load(path)?.into_iter().filter(|r| robots.contains(&r.name)) {
            ros2.insert(robot.name.clone(), Arc::new(RosIo::new(&ctx.session, robot).await?));
        }
        if ros2.is_empty() {
            tracing::warn!(file = %path.display(), ?robots, "the ROS 2 robots file names none of the robots this planner drives");
        }
    }
    let period_ms = opts.period().as_secs_f64() * 1e3;
    ctx.spawn_health("planner", Arc::new(PlannerHealth { counters: ctx.counters.clone(), period_ms }));
    tracing::info!(model = %model_id, ?robots, samples = opts.samples, horizon = opts.horizon, rate = opts.rate, "planner ready");
    let shared = Arc::new(Shared {
        rejects: RejectLog::new(ctx.counters.clone()),
        weights: opts.cost_weights(),
        ctx,
        model,
        model_id,
        scenario,
        opts,
        max_ms_bits: AtomicU64::new(0),
        ros2,
    });
    let mut loops = JoinSet::new();
    let mut names = HashMap::new();
    for (i, name) in robots.into_iter().enumerate() {
        let robot = Robot::new(shared.clone(), name.clone(), i as u64)?;
        names.insert(loops.spawn(robot.run()).id(), name);
    }
    let stop = |robot: String| {
        let shared = shared.clone();
        async move { stop_robot(&shared, &robot).await }
    };
    supervise(loops, names, &shared.ctx.counters, stop).await
}

/// Waits for the robots' loops. Each is on its own: one that fails or
/// panics is counted (`robot_loops.failed`), its robot is stopped, and the
/// others go on. Only when every loop has failed does the service fail
/// (and its supervisor restart it).
async fn supervise<F: std::future::Future<Output = ()>>(
    mut loops: JoinSet<Result<()>>,
    names: HashMap<tokio::task::Id, String>,
    counters: &Counters,
    stop: impl Fn(String) -> F,
) -> Result<()> {
    let (total, mut failed) = (names.len(), 0);
    while let Some(done) = loops.join_next_with_id().await {
        let (id, why) = match done {
            Ok((_, Ok(()))) => continue,
            Ok((id, Err(e))) => (id, format!("{e:#}")),
            Err(e) => (e.id(), format!("panicked: {e}")),
        };
        let robot = names.get(&id).cloned().unwrap_or_default();
        failed += 1;
        counters.incr("robot_loops.failed");
        tracing::error!(robot, "robot loop ended: {why}; that robot is stopped, the others go on");
        stop(robot.clone()).await;
        if failed == total {
            bail!("every robot loop failed; the last ({robot}): {why}");
        }
    }
    Ok(())
}

/// A zero command for a robot whose loop has ended, so that it stops now
/// rather than when the plant's command watchdog fires.
async fn stop_robot(shared: &Shared, robot: &str) {
    if let Some(io) = shared.ros2.get(robot) {
        if let Err(e) = io.command(0.0, 0.0, unix_now()).await {
            tracing::warn!(robot, "stop command: {e:#}");
        }
        return;
    }
    let Ok(key) = shared.ctx.keys.cmd(robot) else { return };
    let twist = Twist { schema_version: SCHEMA_VERSION, robot: robot.to_owned(), stamp: unix_now(), linear: 0.0, angular: 0.0 };
    if let Err(e) = put_json(&shared.ctx.session, &key, &twist).await {
        tracing::warn!(robot, "stop command: {e:#}");
    }
}

/// The CPU side of one robot, moved to a blocking thread for each plan.
struct Worker {
    mppi: Mppi,
    dynamics: FeDynamics,
    uncertainty: Uncertainty,
    /// The sigma points of N(alpha, P), for `expected` and `cvar`.
    draws: Option<SigmaDraws>,
    /// P multiplied by this (`--covariance-scale`), and `--speed-gain`.
    covariance_scale: f64,
    speed_gain: f64,
}

struct PlanOutput {
    command: [f64; 2],
    cost: f64,
    nominal: Vec<[f64; 2]>,
    ms: f64,
    /// What the plan used instead of a stale adaptation (`PlanSummary::fallback`).
    fallback: Option<String>,
    uncertainty: Option<PlanUncertainty>,
}

impl Worker {
    fn plan(&mut self, x0: &[f32; 6], adapted: &Adapted, mut cost: GoalCost, reset: bool) -> Result<PlanOutput> {
        if reset {
            self.mppi.reset();
        }
        let k = self.dynamics.model().num_basis();
        // The estimate's P, scaled; none yet (or a stale one): the prior's.
        let trace_covariance = adapted.covariance.as_deref().map_or(0.0, |p| grip_proto::msg::trace(p, k)) * self.covariance_scale;
        match (&adapted.alpha, &mut self.draws, &adapted.covariance) {
            (Some(alpha), Some(draws), Some(p)) => {
                let d = draws.draw(alpha, p, self.covariance_scale).context("drawing coefficients from the estimate")?;
                self.dynamics.set_alpha_draws(d)?;
            }
            (Some(alpha), _, _) => self.dynamics.set_alpha(alpha)?,
            _ => {}
        }
        if self.uncertainty == Uncertainty::SpeedScaling {
            cost.weights.speed_limit /= (1.0 + self.speed_gain * trace_covariance) as f32;
        }
        if let Some(model) = &adapted.model {
            self.dynamics.set_model(model.clone())?;
        }
        let started = Instant::now();
        let plan = self.mppi.plan(x0, &mut self.dynamics, &cost)?;
        let ms = started.elapsed().as_secs_f64() * 1e3;
        if !plan.cost.is_finite() {
            bail!("the nominal rollout diverged");
        }
        let nominal = plan.states.chunks_exact(6).map(|s| [f64::from(s[0]), f64::from(s[1])]).collect();
        let uncertainty = (self.uncertainty != Uncertainty::Ignore).then(|| PlanUncertainty {
            method: self.uncertainty.label().to_owned(),
            trace_covariance,
            draws: plan.draw_costs.len() as u32,
            cost_spread: spread(plan.draw_costs),
            speed_limit: cost.weights.speed_limit.into(),
        });
        Ok(PlanOutput {
            command: [f64::from(plan.command[0]), f64::from(plan.command[1])],
            cost: plan.cost.into(),
            nominal,
            ms,
            fallback: None,
            uncertainty,
        })
    }
}

/// Standard deviation of the plan's cost over the draws (0 for one;
/// infinite draws count as not finite: reported as the largest f64).
fn spread(costs: &[f32]) -> f64 {
    let n = costs.len() as f64;
    let mean = costs.iter().map(|&c| f64::from(c)).sum::<f64>() / n;
    let var = costs.iter().map(|&c| (f64::from(c) - mean).powi(2)).sum::<f64>() / n;
    if var.is_finite() {
        var.sqrt()
    } else {
        f64::MAX
    }
}

/// How the planner's model follows the terrain.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Adaptation {
    /// Function encoder: coefficient estimates from the estimator (`coeffs`).
    Coefficients,
    /// MAML: whole adapted weights from the adapter (`weights`), alpha = [1].
    Weights,
    /// Static neural ODE: alpha = [1], estimates ignored (`coeffs.ignored`).
    Fixed,
}

impl Adaptation {
    fn of(kind: ModelKind) -> Self {
        match kind {
            ModelKind::FunctionEncoder => Adaptation::Coefficients,
            ModelKind::Maml => Adaptation::Weights,
            ModelKind::NeuralOde => Adaptation::Fixed,
        }
    }
}

/// What the next plan drives with: the latest coefficients and, for MAML,
/// the latest adapted weights (moved to the worker with each plan).
#[derive(Clone, Debug, Default)]
struct Adapted {
    alpha: Option<Vec<f64>>,
    /// The estimate's P (k x k), where the planner uses it (`--uncertainty`).
    covariance: Option<Vec<f64>>,
    model: Option<Arc<Model>>,
}

/// One robot's keys, resolved once from [`grip_proto::Keys`].
struct RobotKeys {
    odom: String,
    /// `coeffs`, or `weights` for a MAML model.
    adaptation: String,
    goal: String,
    cmd: String,
    plan: String,
}

struct Robot {
    shared: Arc<Shared>,
    name: String,
    keys: RobotKeys,
    /// Some for a ROS 2 robot: odometry, goals, commands and plans go through it.
    ros: Option<Arc<RosIo>>,
    odom: Option<(Odometry, Instant)>,
    adapted: Adapted,
    /// Stamp of the estimate or adapted weights last taken.
    adapted_stamp: Option<f64>,
    /// When the latest adaptation arrived (local clock).
    adapted_at: Option<Instant>,
    /// The latest adaptation is older than --coeffs-max-age (logged and
    /// counted when it turns so).
    adaptation_stale: bool,
    adaptation: Adaptation,
    /// The plant's run on its clock: when the scenario's goal is due.
    plant_clock: PlantClock,
    /// Lockstep: the last odometry stamp planned; a resent sample is not planned twice.
    last_planned: Option<f64>,
    /// Lockstep: a wait for the first estimate ran out with no estimator
    /// heard yet; until one is, plans do not wait.
    waited_unheard: bool,
    /// When the last iteration started (local clock), for the timer's fallback.
    last_iteration: Option<Instant>,
    /// When the last iteration that fresh odometry started began: the rate cap.
    last_on_odometry: Option<Instant>,
    goal: Option<Goal>,
    goal_from_bus: bool,
    waypoint: usize,
    /// The warm start is stale (stopped, new goal): reset before the next plan.
    reset: bool,
    failing: bool,
    seq: u64,
    worker: Option<Worker>,
}

impl Robot {
    fn new(shared: Arc<Shared>, name: String, index: u64) -> Result<Self> {
        let k = &shared.ctx.keys;
        let adaptation = Adaptation::of(shared.model.arch.kind);
        let adaptation_key = if adaptation == Adaptation::Weights { k.weights(&name)? } else { k.coeffs(&name)? };
        let keys =
            RobotKeys { odom: k.odom(&name)?, adaptation: adaptation_key, goal: k.goal(&name)?, cmd: k.cmd(&name)?, plan: k.plan(&name)? };
        let mppi = Mppi::new(shared.opts.mppi_config(index)?, CONTROL_DIM)?;
        let mut dynamics = FeDynamics::with_threads(shared.model.clone(), shared.opts.samples, shared.opts.rollout_threads.into())?;
        if shared.opts.fast_tanh {
            dynamics.set_tanh(grip_fe::TanhForm::Fast);
        }
        if let Some(isa) = shared.opts.isa {
            dynamics.set_isa(isa);
        }
        let opts = &shared.opts;
        let draws = if opts.uncertainty.draws() { Some(SigmaDraws::new(shared.model.num_basis(), opts.draws)?) } else { None };
        tracing::info!(robot = %name, isa = %dynamics.isa(), threads = dynamics.threads(), uncertainty = opts.uncertainty.label(), "rollouts");
        let worker = Worker {
            mppi,
            dynamics,
            uncertainty: opts.uncertainty,
            draws,
            covariance_scale: opts.covariance_scale,
            speed_gain: opts.speed_gain,
        };
        let ros = shared.ros2.get(&name).cloned();
        Ok(Robot {
            shared,
            name,
            keys,
            ros,
            odom: None,
            adapted: Adapted { alpha: (adaptation != Adaptation::Coefficients).then(|| vec![1.0]), covariance: None, model: None },
            adapted_stamp: None,
            adapted_at: None,
            adaptation_stale: false,
            adaptation,
            plant_clock: PlantClock::default(),
            last_planned: None,
            waited_unheard: false,
            last_iteration: None,
            last_on_odometry: None,
            goal: None,
            goal_from_bus: false,
            waypoint: 0,
            reset: true,
            failing: false,
            seq: 0,
            worker: Some(worker),
        })
    }

    async fn run(mut self) -> Result<()> {
        let session = self.shared.ctx.session.clone();
        let subscribe = |key: String| {
            let session = session.clone();
            async move { session.declare_subscriber(&key).await.map_err(|e| anyhow!("subscribing to {key}: {e}")) }
        };
        // A ROS robot's odometry comes from its topic only; goals from grip's key (operators) and its goal topic.
        let (ros_odom, ros_goals) = match &self.ros {
            Some(io) => (Some(io.subscribe_odometry().await?), Some(io.subscribe_goals().await?)),
            None => (None, None),
        };
        let grip_odom = match &ros_odom {
            Some(_) => None,
            None => Some(subscribe(self.keys.odom.clone()).await?),
        };
        let odom = match (&ros_odom, &grip_odom) {
            (Some(ros), _) => ros.subscriber(),
            (None, Some(grip)) => grip,
            (None, None) => bail!("robot {}: no odometry subscription", self.name),
        };
        let adaptations = subscribe(self.keys.adaptation.clone()).await?;
        let goals = subscribe(self.keys.goal.clone()).await?;

        let mut scenario_goal = self.shared.scenario.robot(&self.name).map(|r| {
            let goal = Goal {
                schema_version: SCHEMA_VERSION,
                robot: self.name.clone(),
                waypoints: r.waypoints.clone(),
                tolerance: self.shared.opts.tolerance,
            };
            // A delay that is no duration (negative, NaN) means now.
            (goal, Duration::try_from_secs_f64(r.start_delay).unwrap_or(Duration::ZERO))
        });
        let (lockstep, on_timer) = (self.shared.opts.lockstep, self.shared.opts.on_timer);
        let period = self.shared.opts.period();
        // Planning on odometry, the timer is only the fallback: it checks twice a period.
        let mut tick = tokio::time::interval(if on_timer { period } else { period / 2 });
        tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
        loop {
            tokio::select! {
                s = odom.recv_async() => match s {
                    Ok(s) => {
                        let fresh = self.on_odom(&s);
                        if fresh {
                            self.due_goal(&mut scenario_goal);
                        }
                        if fresh && lockstep && self.not_planned_yet() {
                            self.await_adaptation(&adaptations).await;
                            self.iterate().await?;
                        } else if fresh && !lockstep && !on_timer && since(self.last_on_odometry, period.mul_f64(0.8)) {
                            self.shared.ctx.counters.incr("iterations.on_odometry");
                            self.last_on_odometry = Some(Instant::now());
                            self.iterate().await?;
                        }
                    }
                    Err(_) => break,
                },
                s = adaptations.recv_async() => match s { Ok(s) => self.on_adaptation(&s), Err(_) => break },
                s = goals.recv_async() => match s { Ok(s) => self.on_goal(&s), Err(_) => break },
                s = next_sample(ros_goals.as_ref()) => match s { Some(s) => self.on_ros_goal(&s), None => break },
                _ = tick.tick(), if !lockstep => {
                    if on_timer || since(self.last_iteration, period.mul_f64(1.5)) {
                        self.iterate().await?;
                    }
                }
            }
        }
        Ok(())
    }

    /// Lockstep: true once per odometry stamp (the plant resends a sample
    /// whose command is late; that one is already being answered).
    fn not_planned_yet(&mut self) -> bool {
        let Some((odom, _)) = &self.odom else { return false };
        if self.last_planned.is_some_and(|t| odom.stamp <= t) {
            self.shared.ctx.counters.incr("lockstep.duplicates");
            return false;
        }
        self.last_planned = Some(odom.stamp);
        true
    }

    /// A goal sent on the bus before the scenario's time wins.
    fn scenario_goal(&mut self, goal: Goal) {
        if self.goal_from_bus {
            return;
        }
        if goal.waypoints.is_empty() {
            tracing::info!(robot = self.name, "the scenario gives no waypoints");
        } else {
            self.set_goal(goal);
        }
    }

    /// The scenario's start delay counts on the plant's clock, from the
    /// start of its run ([`PlantClock`]), in lockstep and in real time.
    fn due_goal(&mut self, pending: &mut Option<(Goal, Duration)>) {
        let Some((odom, _)) = &self.odom else { return };
        let due = pending.as_ref().is_some_and(|(_, delay)| self.plant_clock.due(*delay, odom.stamp));
        if let Some((goal, _)) = pending.take_if(|_| due) {
            self.scenario_goal(goal);
        }
    }

    /// Lockstep: waits (bounded) for the estimate (or adapted weights) of
    /// the step that ended at the current odometry, so the plan uses it
    /// whatever the message order, from the run's first transition on (the
    /// first plan with an estimate must not depend on which message came
    /// first, or runs with one seed differ from their first command). An
    /// estimator or adapter that is not there costs one wait, not one per
    /// step: after a wait that ran out with none heard, plans go on without
    /// waiting until one is heard.
    async fn await_adaptation(
        &mut self,
        adaptations: &grip_runtime::zenoh::pubsub::Subscriber<grip_runtime::zenoh::handlers::FifoChannelHandler<Sample>>,
    ) {
        let Some((odom, _)) = &self.odom else { return };
        let stamp = odom.stamp;
        // The run's first sample ends no transition: nothing to wait for.
        let ends_a_transition = self.plant_clock.elapsed(stamp).is_some_and(|t| t > 1e-9);
        if self.adaptation == Adaptation::Fixed || !ends_a_transition || (self.adapted_stamp.is_none() && self.waited_unheard) {
            return;
        }
        let deadline = tokio::time::Instant::now() + self.shared.opts.lockstep_wait();
        while self.adapted_stamp.is_none_or(|a| a < stamp - 1e-9) {
            match tokio::time::timeout_at(deadline, adaptations.recv_async()).await {
                Ok(Ok(s)) => self.on_adaptation(&s),
                Ok(Err(_)) => return,
                Err(_) => {
                    self.shared.ctx.counters.incr("lockstep.estimate_timeouts");
                    self.waited_unheard |= self.adapted_stamp.is_none();
                    return;
                }
            }
        }
    }

    /// Decodes and validates, counting a refusal under its reason.
    fn decode<M: Message>(&self, sample: &Sample) -> Option<M> {
        match decode::<M>(&sample.payload().to_bytes()) {
            Ok(m) => Some(m),
            Err(e) => {
                self.shared.rejects.reject(e.reason(), sample.key_expr().as_str(), &e);
                None
            }
        }
    }

    fn right_robot(&self, sample: &Sample, robot: &str) -> bool {
        if robot != self.name {
            let detail = format!("message for robot {robot} on {}'s key", self.name);
            self.shared.rejects.reject("wrong_robot", sample.key_expr().as_str(), &detail);
        }
        robot == self.name
    }

    /// True when the sample was accepted.
    fn on_odom(&mut self, sample: &Sample) -> bool {
        let odom = match &self.ros {
            Some(io) => io.odometry(sample).map_err(|r| self.shared.rejects.reject(r.reason, sample.key_expr().as_str(), &r.detail)).ok(),
            None => self.decode::<Odometry>(sample).filter(|m| self.right_robot(sample, &m.robot)),
        };
        let Some(odom) = odom else { return false };
        self.shared.ctx.counters.incr("odom.received");
        self.plant_clock.observe(odom.seq, odom.stamp);
        self.odom = Some((odom, Instant::now()));
        true
    }

    fn on_adaptation(&mut self, sample: &Sample) {
        match self.adaptation {
            Adaptation::Weights => self.on_weights(sample),
            Adaptation::Coefficients | Adaptation::Fixed => self.on_coeffs(sample),
        }
    }

    /// Adapted weights for this planner's MAML model: checked against it
    /// before they replace anything.
    fn on_weights(&mut self, sample: &Sample) {
        let Some(w) = self.decode::<AdaptedWeights>(sample).filter(|m| self.right_robot(sample, &m.robot)) else { return };
        let key = sample.key_expr().as_str();
        if w.model_id != self.shared.model_id {
            let detail = format!("weights adapted from model {}; this planner runs {}", w.model_id, self.shared.model_id);
            return self.shared.rejects.reject("wrong_model", key, &detail);
        }
        match self.shared.model.with_params(&w.params) {
            Ok(model) => {
                self.shared.ctx.counters.incr("weights.received");
                self.adapted.model = Some(Arc::new(model));
                self.adapted_stamp = Some(w.stamp);
                self.adapted_at = Some(Instant::now());
            }
            Err(e) => self.shared.rejects.reject("wrong_model", key, &e),
        }
    }

    fn on_coeffs(&mut self, sample: &Sample) {
        let Some(est) = self.decode::<CoeffEstimate>(sample).filter(|m| self.right_robot(sample, &m.robot)) else { return };
        let k = self.shared.model.num_basis();
        if est.model_id != self.shared.model_id || est.alpha.len() != k {
            let detail = format!(
                "estimate for model {} with {} coefficients; this planner runs {} with {k}",
                est.model_id,
                est.alpha.len(),
                self.shared.model_id
            );
            self.shared.rejects.reject("wrong_model", sample.key_expr().as_str(), &detail);
            return;
        }
        if self.adaptation == Adaptation::Fixed {
            self.shared.ctx.counters.incr("coeffs.ignored");
            return;
        }
        self.shared.ctx.counters.incr("coeffs.received");
        self.adapted.alpha = Some(est.alpha);
        if self.shared.opts.uncertainty != Uncertainty::Ignore {
            self.adapted.covariance = Some(est.covariance);
        }
        self.adapted_stamp = Some(est.stamp);
        self.adapted_at = Some(Instant::now());
    }

    fn on_goal(&mut self, sample: &Sample) {
        let Some(goal) = self.decode::<Goal>(sample).filter(|m| self.right_robot(sample, &m.robot)) else { return };
        self.shared.ctx.counters.incr("goal.received");
        self.goal_from_bus = true;
        self.set_goal(goal);
    }

    /// A `geometry_msgs/PoseStamped` on the robot's goal topic.
    fn on_ros_goal(&mut self, sample: &Sample) {
        let Some(io) = &self.ros else { return };
        match io.goal(sample, self.shared.opts.tolerance) {
            Ok(goal) => {
                self.shared.ctx.counters.incr("goal.received");
                self.goal_from_bus = true;
                self.set_goal(goal);
            }
            Err(r) => self.shared.rejects.reject(r.reason, sample.key_expr().as_str(), &r.detail),
        }
    }

    fn set_goal(&mut self, goal: Goal) {
        // The same goal again (a second click in RViz, a goal sender that
        // repeats itself) changes nothing: the robot keeps its progress
        // along the waypoints and MPPI its warm start.
        if self.goal.as_ref().is_some_and(|g| g.waypoints == goal.waypoints && g.tolerance == goal.tolerance) {
            self.shared.ctx.counters.incr("goal.unchanged");
            return;
        }
        tracing::info!(robot = self.name, waypoints = goal.waypoints.len(), "new goal");
        self.goal = Some(goal);
        self.waypoint = 0;
        self.reset = true;
    }

    async fn iterate(&mut self) -> Result<()> {
        let now = Instant::now();
        self.last_iteration = Some(now);
        // In lockstep the sample is current by construction: the plant waits for its answer.
        let lockstep = self.shared.opts.lockstep;
        let stale = self.adaptation_age(now).filter(|age| *age > self.shared.opts.coeffs_max_age());
        self.note_staleness(stale);
        let fallback = stale.and_then(|age| self.fallback(age));
        let situation = Situation {
            odom_age: self.odom.as_ref().map(|(_, at)| if lockstep { Duration::ZERO } else { now.saturating_duration_since(*at) }),
            stale_after: self.shared.opts.stale_after(),
            position: self.odom.as_ref().map_or([0.0; 2], |(o, _)| [o.pose.x, o.pose.y]),
            goal: self.goal.as_ref(),
            waypoint: self.waypoint,
            coefficients_ready: self.adapted.alpha.is_some() || self.shared.model.average.is_some(),
            coefficients_stale: stale.is_some() && fallback.is_none(),
        };
        match decide(&situation) {
            Decision::Stop(reason) => self.stop(reason).await,
            Decision::Reached { waypoint } => {
                self.waypoint = waypoint;
                self.reset = true;
                self.publish(PlanStatus::Reached, None, None).await;
            }
            Decision::Drive { waypoint } => {
                self.waypoint = waypoint;
                self.drive(fallback).await?;
            }
        }
        Ok(())
    }

    async fn stop(&mut self, reason: StopReason) {
        self.shared.ctx.counters.incr(&format!("stopped.{}", reason.label()));
        self.reset = true;
        self.publish(PlanStatus::Stopped(reason.message().to_owned()), None, None).await;
    }

    /// How old the robot's latest estimate (or adapted weights) is: on the
    /// plant's clock in lockstep (the plant waits for the planner), else
    /// since it arrived. None for a fixed model or before the first.
    fn adaptation_age(&self, now: Instant) -> Option<Duration> {
        if self.adaptation == Adaptation::Fixed {
            return None;
        }
        if self.shared.opts.lockstep {
            let (odom, adapted) = (self.odom.as_ref()?.0.stamp, self.adapted_stamp?);
            return Some(Duration::try_from_secs_f64(odom - adapted).unwrap_or(Duration::ZERO));
        }
        self.adapted_at.map(|at| now.saturating_duration_since(at))
    }

    /// Logs and counts the moment the adaptation turns stale (or fresh again).
    fn note_staleness(&mut self, stale: Option<Duration>) {
        if stale.is_some() != self.adaptation_stale {
            self.adaptation_stale = stale.is_some();
            if let Some(age) = stale {
                self.shared.ctx.counters.incr("coeffs.expired");
                let max = self.shared.opts.coeffs_max_age;
                tracing::warn!(robot = self.name, age_s = age.as_secs_f64(), max_s = max, "the latest estimate is too old");
            } else {
                tracing::info!(robot = self.name, "fresh estimate: planning with it again");
            }
        }
    }

    /// What a stale adaptation gives way to, if anything: the average
    /// function of a function encoder, where it has one and
    /// `--stale-coeffs average` (the default) says so.
    fn fallback(&self, age: Duration) -> Option<String> {
        let average = self.adaptation == Adaptation::Coefficients && self.shared.model.average.is_some();
        (average && self.shared.opts.stale_coeffs == StaleCoeffs::Average).then(|| {
            format!(
                "the average function: the latest estimate is {:.1} s old (--coeffs-max-age {} s)",
                age.as_secs_f64(),
                self.shared.opts.coeffs_max_age
            )
        })
    }

    async fn drive(&mut self, fallback: Option<String>) -> Result<()> {
        let (Some((odom, _)), Some(goal)) = (&self.odom, &self.goal) else { return Ok(()) };
        let (p, v, odometry_stamp) = (odom.pose, odom.twist, odom.stamp);
        let x0 = [p.x, p.y, p.yaw, v.vx, v.vy, v.wz].map(|s| s as f32);
        let cost = GoalCost::new(goal.waypoints[self.waypoint], &self.shared.scenario.obstacles, self.shared.weights.clone());
        // The weights move to the worker once; alpha and P are small and sent each time.
        let k = self.shared.model.num_basis();
        let (alpha, covariance) = match (&fallback, &self.adapted.alpha) {
            (None, Some(alpha)) => (Some(alpha.clone()), self.adapted.covariance.clone()),
            // The average function before any estimate, or instead of a stale one.
            _ if self.adaptation == Adaptation::Coefficients => (Some(vec![0.0; k]), None),
            _ => (self.adapted.alpha.clone(), None),
        };
        let covariance = covariance.or_else(|| (self.shared.opts.uncertainty != Uncertainty::Ignore).then(|| self.prior(k)));
        let adapted = Adapted { alpha, covariance, model: self.adapted.model.take() };
        let reset = std::mem::take(&mut self.reset);
        let mut worker = self.worker.take().ok_or_else(|| anyhow!("robot {}: planner state lost", self.name))?;
        let (worker, result) = tokio::task::spawn_blocking(move || {
            let result = worker.plan(&x0, &adapted, cost, reset);
            (worker, result)
        })
        .await
        .map_err(|e| anyhow!("robot {}: planning thread failed: {e}", self.name))?;
        self.worker = Some(worker);
        match result {
            Ok(mut out) => {
                out.fallback = fallback;
                self.failing = false;
                let counters = &self.shared.ctx.counters;
                counters.incr("iterations");
                counters.set_gauge("iteration_ms.last", out.ms);
                let max = self.shared.max_ms_bits.fetch_max(out.ms.to_bits(), Ordering::Relaxed).max(out.ms.to_bits());
                counters.set_gauge("iteration_ms.max", f64::from_bits(max));
                self.publish(PlanStatus::Driving, Some(out), Some(odometry_stamp)).await;
            }
            Err(e) => {
                if !self.failing {
                    tracing::warn!(robot = self.name, "planning failed, stopping: {e:#}");
                }
                self.failing = true;
                self.stop(StopReason::PlanFailed).await;
            }
        }
        Ok(())
    }

    /// P before any estimate: the estimator's prior, `--prior-variance` x I.
    fn prior(&self, k: usize) -> Vec<f64> {
        let mut p = vec![0.0; k * k];
        for i in 0..k {
            p[i * k + i] = self.shared.opts.prior_variance;
        }
        p
    }

    /// The command (zero without a plan) and its summary, which names the
    /// odometry sample the plan started from (so the command can be traced
    /// to it). A failed put is logged, not fatal: the next tick sends a
    /// fresh command anyway.
    async fn publish(&mut self, status: PlanStatus, plan: Option<PlanOutput>, odometry_stamp: Option<f64>) {
        // In lockstep the plant matches the command to its step by this stamp.
        let stamp = match (&self.odom, self.shared.opts.lockstep) {
            (Some((odom, _)), true) => odom.stamp,
            _ => unix_now(),
        };
        let command = plan.as_ref().map_or([0.0; 2], |p| p.command);
        let session = &self.shared.ctx.session;
        let sent = match &self.ros {
            Some(io) => io.command(command[0], command[1], stamp).await,
            None => {
                let twist =
                    Twist { schema_version: SCHEMA_VERSION, robot: self.name.clone(), stamp, linear: command[0], angular: command[1] };
                put_json(session, &self.keys.cmd, &twist).await
            }
        };
        if let Err(e) = sent {
            tracing::warn!(robot = self.name, "{e:#}");
        }
        self.seq += 1;
        let (cost, iteration_ms, nominal, fallback, uncertainty) =
            plan.map_or((0.0, 0.0, Vec::new(), None, None), |p| (p.cost, p.ms, p.nominal, p.fallback, p.uncertainty));
        if let Some(io) = &self.ros {
            if let Err(e) = io.path(&nominal, stamp).await {
                tracing::warn!(robot = self.name, "{e:#}");
            }
        }
        let summary = PlanSummary {
            schema_version: SCHEMA_VERSION,
            robot: self.name.clone(),
            seq: self.seq,
            stamp,
            status,
            command,
            cost,
            iteration_ms,
            samples: self.shared.opts.samples as u32,
            horizon: self.shared.opts.horizon as u32,
            nominal,
            waypoint: self.waypoint as u32,
            model_id: Some(self.shared.model_id.clone()),
            odometry_stamp,
            fallback,
            uncertainty,
        };
        if let Err(e) = put_json(session, &self.keys.plan, &summary).await {
            tracing::warn!(robot = self.name, "{e:#}");
        }
    }
}

/// The next sample of an optional subscription (never, without one).
async fn next_sample(sub: Option<&grip_ros2::link::RosSubscriber>) -> Option<Sample> {
    match sub {
        Some(s) => s.recv().await,
        None => std::future::pending().await,
    }
}

/// Whether `last` is at least `gap` ago (or never).
fn since(last: Option<Instant>, gap: Duration) -> bool {
    last.is_none_or(|t| t.elapsed() >= gap)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::sync::Mutex;

    #[tokio::test]
    async fn one_robots_failure_stops_that_robot_only() {
        let counters = Counters::default();
        let stopped = Mutex::new(Vec::new());
        let (go_on, finish) = tokio::sync::oneshot::channel::<()>();
        let go_on = Mutex::new(Some(go_on));
        let mut loops: JoinSet<Result<()>> = JoinSet::new();
        let mut names = HashMap::new();
        names.insert(loops.spawn(async { panic!("a bug in robot-a's loop") }).id(), "robot-a".to_owned());
        names.insert(loops.spawn(async { Err(anyhow!("robot-b's model failed")) }).id(), "robot-b".to_owned());
        let last = loops.spawn(async move {
            finish.await.unwrap();
            Ok(())
        });
        names.insert(last.id(), "robot-c".to_owned());
        let stop = |robot: String| {
            let mut s = stopped.lock().unwrap();
            s.push(robot);
            // Both failures were handled while robot-c still ran: let it end.
            if s.len() == 2 {
                let _ = go_on.lock().unwrap().take().unwrap().send(());
            }
            std::future::ready(())
        };
        supervise(loops, names, &counters, stop).await.unwrap();
        let mut s = stopped.into_inner().unwrap();
        s.sort();
        assert_eq!(s, ["robot-a", "robot-b"]);
        assert_eq!(counters.get("robot_loops.failed"), 2);
    }

    #[tokio::test]
    async fn the_service_fails_when_every_robot_has() {
        let counters = Counters::default();
        let mut loops: JoinSet<Result<()>> = JoinSet::new();
        let mut names = HashMap::new();
        names.insert(loops.spawn(async { Err(anyhow!("no model")) }).id(), "robot-a".to_owned());
        let err = supervise(loops, names, &counters, |_| std::future::ready(())).await.unwrap_err();
        assert!(err.to_string().contains("robot-a") && err.to_string().contains("no model"), "{err}");
    }
}
