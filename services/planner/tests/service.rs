//! The planner service in-process on a loopback Zenoh session: it stops for
//! each missing input in turn, refuses bad and foreign input without a
//! state change, drives once it has everything, stops on stale odometry and
//! reports a reached goal; behind a MAML model it drives with the adapted
//! weights it is sent, once they pass its checks.
//!
//! One file: each file under `tests/` is a test binary of its own that
//! links zenoh again, so these nine tests of the running service share one
//! binary and the odometry, estimate and scenario fixtures at its top.
#![allow(clippy::unwrap_used)]

mod common;
use common::{session, wait_for, wait_status};

use grip_planner::{PlannerOptions, StaleCoeffs, Uncertainty};
use grip_proto::msg::{
    AdaptedWeights, BodyTwist, CoeffEstimate, Goal, Health, Odometry, PlanStatus, PlanSummary, Pose2, Twist, UpdateOutcome,
};
use grip_proto::{decode, Keys, ModelId, SCHEMA_VERSION};
use grip_runtime::zenoh::Session;
use grip_runtime::{get_one, put_json, ServiceContext};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

const ROBOT: &str = "r1";

fn odometry(x: f64) -> Odometry {
    Odometry {
        schema_version: SCHEMA_VERSION,
        robot: ROBOT.into(),
        seq: 0,
        stamp: 0.0,
        pose: Pose2 { x, y: 0.0, yaw: 0.0 },
        twist: BodyTwist { vx: 0.0, vy: 0.0, wz: 0.0 },
        terrain: None,
    }
}

fn estimate(model_id: ModelId, alpha: Vec<f64>) -> CoeffEstimate {
    let k = alpha.len();
    let covariance = (0..k * k).map(|i| if i % (k + 1) == 0 { 1.0 } else { 0.0 }).collect();
    CoeffEstimate {
        schema_version: SCHEMA_VERSION,
        robot: ROBOT.into(),
        model_id,
        seq: 1,
        stamp: 0.0,
        terrain: None,
        alpha,
        covariance,
        prediction_error: 0.0,
        nis: 0.0,
        outcome: UpdateOutcome::Accepted,
        segment_samples: 1,
        seeded: None,
    }
}

/// Publishes odometry at `x` every 20 ms while `on` is set, numbered from
/// 1 and stamped 0.02 s apart, as a plant that just started.
fn odometry_feed(session: Session, key: String, x: f64, on: Arc<AtomicBool>) {
    odometry_feed_from(session, key, x, on, 1);
}

/// The same, from sample `first` of the plant's run.
fn odometry_feed_from(session: Session, key: String, x: f64, on: Arc<AtomicBool>, first: u64) {
    tokio::spawn(async move {
        let mut seq = first;
        while on.load(Ordering::Relaxed) {
            let o = Odometry { seq, stamp: seq as f64 * 0.02, ..odometry(x) };
            put_json(&session, &key, &o).await.unwrap();
            seq += 1;
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
}

fn stopped(why: &str) -> PlanStatus {
    PlanStatus::Stopped(why.into())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stops_refuses_drives_and_arrives() {
    let dir = tempfile::tempdir().unwrap();
    // No average function: alpha = 0 predicts nothing, so it waits for an estimate.
    let checkpoint = common::save(common::linear_vehicle(false), dir.path());
    let session = session().await;
    let keys = Keys::new("test").unwrap();
    let ctx = ServiceContext::new(session.clone(), keys.clone(), "planner");
    let counters = ctx.counters.clone();
    let mut opts = PlannerOptions::new(dir.path());
    opts.robots = vec![ROBOT.into()];
    opts.rate = 20.0;
    opts.stale_after = 0.3;
    // One estimate serves the whole test (expiry has its own).
    opts.coeffs_max_age = 600.0;
    let plans = session.declare_subscriber(keys.plan(ROBOT).unwrap()).await.unwrap();
    let cmds = session.declare_subscriber(keys.cmd(ROBOT).unwrap()).await.unwrap();
    let service = tokio::spawn(grip_planner::run(ctx, opts));

    let first = wait_status(&plans, stopped("no odometry yet")).await;
    assert_eq!(first.model_id.as_ref(), Some(checkpoint.id()));
    let zero = wait_for(&cmds, "zero command", |b| decode::<Twist>(b).ok()).await;
    assert_eq!((zero.linear, zero.angular), (0.0, 0.0));

    let odom_key = keys.odom(ROBOT).unwrap();
    session.put(&odom_key, "not json").await.unwrap();
    let feeding = Arc::new(AtomicBool::new(true));
    odometry_feed(session.clone(), odom_key.clone(), 0.0, feeding.clone());
    wait_status(&plans, stopped("no goal")).await;
    assert_eq!(counters.get("rejected.bad_json"), 1);

    let goal = Goal { schema_version: SCHEMA_VERSION, robot: ROBOT.into(), waypoints: vec![[3.0, 0.0]], tolerance: 0.3 };
    put_json(&session, &keys.goal(ROBOT).unwrap(), &goal).await.unwrap();
    wait_status(&plans, stopped("no coefficients yet")).await;

    // Another model's estimate, then one of the wrong size: both refused.
    let coeffs_key = keys.coeffs(ROBOT).unwrap();
    let other = ModelId::from_digest(&[7; 16]);
    put_json(&session, &coeffs_key, &estimate(other, vec![1.0])).await.unwrap();
    put_json(&session, &coeffs_key, &estimate(checkpoint.id().clone(), vec![1.0, 0.0])).await.unwrap();
    let mut wrong_robot = estimate(checkpoint.id().clone(), vec![1.0]);
    wrong_robot.robot = "r2".into();
    put_json(&session, &coeffs_key, &wrong_robot).await.unwrap();
    wait_for(&plans, "refusals", |_| (counters.get("rejected.wrong_robot") == 1).then_some(())).await;
    assert_eq!(counters.get("rejected.wrong_model"), 2);
    wait_status(&plans, stopped("no coefficients yet")).await;

    put_json(&session, &coeffs_key, &estimate(checkpoint.id().clone(), vec![1.0])).await.unwrap();
    let driving = wait_status(&plans, PlanStatus::Driving).await;
    assert_eq!(driving.nominal.len(), 21);
    assert!(driving.command[0] > 0.0 && driving.cost > 0.0 && driving.iteration_ms > 0.0, "{driving:?}");
    let nominal_end = driving.nominal[20];
    assert!(nominal_end[0] > 0.1, "the nominal goes nowhere: {:?}", driving.nominal);
    wait_for(&cmds, "a forward command", |b| decode::<Twist>(b).ok().filter(|t| t.linear > 0.0)).await;

    feeding.store(false, Ordering::Relaxed);
    wait_status(&plans, stopped("stale odometry")).await;

    let at_goal = Arc::new(AtomicBool::new(true));
    odometry_feed(session.clone(), odom_key, 2.9, at_goal.clone());
    let reached = wait_status(&plans, PlanStatus::Reached).await;
    assert_eq!(reached.command, [0.0, 0.0]);
    // The same goal again is no new goal; another one is.
    put_json(&session, &keys.goal(ROBOT).unwrap(), &goal).await.unwrap();
    wait_for(&plans, "the repeated goal", |_| (counters.get("goal.received") == 2).then_some(())).await;
    assert_eq!(counters.get("goal.unchanged"), 1);
    let elsewhere = Goal { waypoints: vec![[2.9, 0.0], [3.0, 0.0]], ..goal.clone() };
    put_json(&session, &keys.goal(ROBOT).unwrap(), &elsewhere).await.unwrap();
    wait_for(&plans, "the new goal", |_| (counters.get("goal.received") == 3).then_some(())).await;
    assert_eq!(counters.get("goal.unchanged"), 1);
    at_goal.store(false, Ordering::Relaxed);

    for name in ["odom.received", "coeffs.received", "goal.received", "iterations", "stopped.no_odometry", "stopped.stale_odometry"] {
        assert!(counters.get(name) > 0, "{name} is zero");
    }
    let health_key = keys.health("planner", "planner").unwrap();
    let health: Health = get_one(&session, &health_key, None, Duration::from_secs(5)).await.unwrap();
    assert_eq!(health.counters.get("coeffs.received"), Some(&1));
    assert!(health.gauges["iteration_ms.max"] >= health.gauges["iteration_ms.last"]);

    service.abort();
    session.close().await.unwrap();
}

/// A planner for ROBOT on a linear model with an average function (alpha =
/// 0 is the mean model: no estimate needed), whose scenario sends it to
/// (4, 0) after `start_delay`.
async fn scenario_planner(start_delay: f64, fleet: &str) -> (tempfile::TempDir, Session, Keys, ServiceContext, PlannerOptions) {
    let dir = tempfile::tempdir().unwrap();
    common::save(common::linear_vehicle(true), dir.path());
    let mut scenario = grip_world::Scenario::demo();
    scenario.robots[0].name = ROBOT.into();
    scenario.robots[0].waypoints = vec![[4.0, 0.0]];
    scenario.robots[0].start_delay = start_delay;
    let scenario_file = dir.path().join("scenario.json");
    std::fs::write(&scenario_file, serde_json::to_string(&scenario).unwrap()).unwrap();
    let session = session().await;
    let keys = Keys::new(fleet).unwrap();
    let ctx = ServiceContext::new(session.clone(), keys.clone(), "planner");
    let mut opts = PlannerOptions::new(dir.path());
    opts.robots = vec![ROBOT.into()];
    opts.scenario = Some(scenario_file);
    opts.rate = 20.0;
    (dir, session, keys, ctx, opts)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_scenario_gives_the_goal_after_the_delay_and_the_mean_model_drives() {
    let (_dir, session, keys, ctx, opts) = scenario_planner(0.5, "test2").await;
    let plans = session.declare_subscriber(keys.plan(ROBOT).unwrap()).await.unwrap();
    let feeding = Arc::new(AtomicBool::new(true));
    // The delay counts on the plant's clock: its samples come 20 ms apart
    // or slower, so 0.5 s of them take at least 0.5 s from the first.
    let started = tokio::time::Instant::now();
    odometry_feed(session.clone(), keys.odom(ROBOT).unwrap(), 0.0, feeding.clone());
    let service = tokio::spawn(grip_planner::run(ctx, opts));

    wait_status(&plans, stopped("no goal")).await;
    let driving = wait_status(&plans, PlanStatus::Driving).await;
    assert!(started.elapsed() >= Duration::from_millis(500), "the goal came before its delay");
    assert!(driving.command[0] > 0.0, "{driving:?}");

    feeding.store(false, Ordering::Relaxed);
    service.abort();
    session.close().await.unwrap();
}

/// A planner (re)started in the middle of a plant's run takes the
/// scenario's goal at once: the start delay counts from the plant's
/// start, which is long past (sample 2,000 at 50 Hz: 40 s in; delay 30 s).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_planner_that_joins_a_run_under_way_does_not_wait_the_start_delay_again() {
    let (_dir, session, keys, ctx, opts) = scenario_planner(30.0, "test-rejoin").await;
    let plans = session.declare_subscriber(keys.plan(ROBOT).unwrap()).await.unwrap();
    let feeding = Arc::new(AtomicBool::new(true));
    odometry_feed_from(session.clone(), keys.odom(ROBOT).unwrap(), 0.0, feeding.clone(), 2_000);
    let service = tokio::spawn(grip_planner::run(ctx, opts));
    // Within wait_status's 10 s, long before the 30 s delay.
    let driving = wait_status(&plans, PlanStatus::Driving).await;
    assert!(driving.command[0] > 0.0, "{driving:?}");

    feeding.store(false, Ordering::Relaxed);
    service.abort();
    session.close().await.unwrap();
}

/// An estimate older than --coeffs-max-age counts as gone: with an
/// average function the planner plans with it and says so in the plan
/// summary (the default), with `--stale-coeffs stop` or without one it
/// stops the robot; a fresh estimate brings the robot back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stale_estimate_gives_way_to_the_average_function_or_stops_the_robot() {
    for (average, mode) in [(true, StaleCoeffs::Average), (true, StaleCoeffs::Stop), (false, StaleCoeffs::Average)] {
        let dir = tempfile::tempdir().unwrap();
        let checkpoint = common::save(common::linear_vehicle(average), dir.path());
        let session = session().await;
        let keys = Keys::new("test-stale").unwrap();
        let ctx = ServiceContext::new(session.clone(), keys.clone(), "planner");
        let counters = ctx.counters.clone();
        let mut opts = PlannerOptions::new(dir.path());
        opts.robots = vec![ROBOT.into()];
        opts.rate = 20.0;
        opts.coeffs_max_age = 0.3;
        opts.stale_coeffs = mode;
        let plans = session.declare_subscriber(keys.plan(ROBOT).unwrap()).await.unwrap();
        let service = tokio::spawn(grip_planner::run(ctx, opts));
        let feeding = Arc::new(AtomicBool::new(true));
        odometry_feed(session.clone(), keys.odom(ROBOT).unwrap(), 0.0, feeding.clone());
        // Subscribed (it heard the odometry) before goal and estimate go out.
        wait_status(&plans, stopped("no goal")).await;
        let goal = Goal { schema_version: SCHEMA_VERSION, robot: ROBOT.into(), waypoints: vec![[3.0, 0.0]], tolerance: 0.3 };
        put_json(&session, &keys.goal(ROBOT).unwrap(), &goal).await.unwrap();
        let coeffs_key = keys.coeffs(ROBOT).unwrap();
        let fresh = |what| {
            wait_for(&plans, what, |b| decode::<PlanSummary>(b).ok().filter(|s| s.status == PlanStatus::Driving && s.fallback.is_none()))
        };
        put_json(&session, &coeffs_key, &estimate(checkpoint.id().clone(), vec![1.0])).await.unwrap();
        fresh("a plan with the estimate").await;
        // No estimate after that one: 0.3 s later it is gone.
        if average && mode == StaleCoeffs::Average {
            let plan = wait_for(&plans, "a plan on the average function", |b| {
                decode::<PlanSummary>(b).ok().filter(|s| s.status == PlanStatus::Driving && s.fallback.is_some())
            })
            .await;
            assert!(plan.fallback.as_deref().is_some_and(|f| f.contains("average function")), "{plan:?}");
        } else {
            wait_status(&plans, stopped("stale coefficients")).await;
            assert!(counters.get("stopped.stale_coefficients") > 0);
        }
        assert_eq!(counters.get("coeffs.expired"), 1, "average {average}, {mode:?}");
        put_json(&session, &coeffs_key, &estimate(checkpoint.id().clone(), vec![1.0])).await.unwrap();
        fresh("a plan with the fresh estimate").await;
        feeding.store(false, Ordering::Relaxed);
        service.abort();
        session.close().await.unwrap();
    }
}

/// With --uncertainty the plan summary says what the plan knew and what it
/// risked: the prior P before any estimate, the estimate's P (scaled)
/// after it; for `cvar` its draws and the chosen plan's cost spread over
/// them (a basis that moves the robot makes the draws disagree), for the
/// speed-scaling baseline the speed limit lowered by trace P.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_plan_summary_says_how_unsure_the_plan_was() {
    for mode in [Uncertainty::Cvar, Uncertainty::SpeedScaling] {
        let (dir, session, keys, ctx, mut opts) = scenario_planner(0.0, "test-uncertainty").await;
        let mut model = common::linear_vehicle(true);
        model.bases[0].layers[0].bias[0] = 0.5;
        let model_id = common::save(model, dir.path()).id().clone();
        (opts.uncertainty, opts.draws, opts.prior_variance, opts.covariance_scale) = (mode, 3, 0.5, 2.0);
        let plans = session.declare_subscriber(keys.plan(ROBOT).unwrap()).await.unwrap();
        let feeding = Arc::new(AtomicBool::new(true));
        odometry_feed(session.clone(), keys.odom(ROBOT).unwrap(), 0.0, feeding.clone());
        let service = tokio::spawn(grip_planner::run(ctx, opts));
        let driving = |trace: f64| {
            move |b: &[u8]| {
                decode::<PlanSummary>(b)
                    .ok()
                    .filter(|s| s.status == PlanStatus::Driving)
                    .and_then(|s| s.uncertainty.filter(|u| (u.trace_covariance - trace).abs() < 1e-9))
            }
        };
        // The prior, 0.5 x I, scaled by 2.
        let prior = wait_for(&plans, "a plan on the prior", driving(1.0)).await;
        assert_eq!(prior.method, mode.label());
        let mut est = estimate(model_id, vec![0.2]);
        est.covariance = vec![0.05];
        put_json(&session, &keys.coeffs(ROBOT).unwrap(), &est).await.unwrap();
        let sure = wait_for(&plans, "a plan on the estimate", driving(0.1)).await;
        match mode {
            Uncertainty::Cvar => {
                assert_eq!((prior.draws, sure.draws), (3, 3));
                assert_eq!((prior.speed_limit, sure.speed_limit), (1.5, 1.5));
                assert!(prior.cost_spread > 0.0 && sure.cost_spread > 0.0, "{prior:?} {sure:?}");
            }
            _ => {
                assert_eq!((prior.draws, prior.cost_spread), (1, 0.0));
                assert!((prior.speed_limit - 1.5 / 2.0).abs() < 1e-6, "{prior:?}");
                assert!((sure.speed_limit - 1.5 / 1.1).abs() < 1e-6, "{sure:?}");
            }
        }
        feeding.store(false, Ordering::Relaxed);
        service.abort();
        session.close().await.unwrap();
    }
}

/// A plan starts when fresh odometry arrives, not on the next timer tick:
/// at 0.05 Hz the timer's next tick is 20 s away (30 s for its fallback),
/// yet the plan from a sample arrives within the 10 s `wait_for` allows.
/// Samples faster than the rate are not each planned from.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plan_starts_when_fresh_odometry_arrives() {
    let dir = tempfile::tempdir().unwrap();
    common::save(common::linear_vehicle(true), dir.path());
    let session = session().await;
    let keys = Keys::new("test-fresh").unwrap();
    let ctx = ServiceContext::new(session.clone(), keys.clone(), "planner");
    let counters = ctx.counters.clone();
    let mut opts = PlannerOptions::new(dir.path());
    opts.robots = vec![ROBOT.into()];
    opts.rate = 0.05;
    opts.dt = Some(0.1);
    opts.stale_after = 60.0;
    let plans = session.declare_subscriber(keys.plan(ROBOT).unwrap()).await.unwrap();
    let service = tokio::spawn(grip_planner::run(ctx, opts));
    // The timer's first tick, before any odometry.
    wait_status(&plans, stopped("no odometry yet")).await;
    let goal = Goal { schema_version: SCHEMA_VERSION, robot: ROBOT.into(), waypoints: vec![[3.0, 0.0]], tolerance: 0.3 };
    put_json(&session, &keys.goal(ROBOT).unwrap(), &goal).await.unwrap();
    // Goal and odometry travel on different keys: the sample goes once the goal is in.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while counters.get("goal.received") == 0 {
        assert!(tokio::time::Instant::now() < deadline, "the planner did not take the goal");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let odom_key = keys.odom(ROBOT).unwrap();
    let mut sample = odometry(0.0);
    sample.stamp = 5.0;
    // Several samples, faster than the rate: the first starts a plan.
    let feeding = Arc::new(AtomicBool::new(true));
    let feeder = {
        let (session, key, on) = (session.clone(), odom_key.clone(), feeding.clone());
        tokio::spawn(async move {
            while on.load(Ordering::Relaxed) {
                put_json(&session, &key, &sample).await.unwrap();
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
    };
    let plan = wait_for(&plans, "a plan from the fresh sample", |b| {
        decode::<PlanSummary>(b).ok().filter(|s| s.status == PlanStatus::Driving && s.odometry_stamp == Some(5.0))
    })
    .await;
    assert!(plan.command[0] > 0.0, "{plan:?}");
    feeding.store(false, Ordering::Relaxed);
    feeder.await.unwrap();
    // One plan on odometry: the samples after it came within 0.8 / rate.
    assert_eq!(counters.get("iterations.on_odometry"), 1);
    service.abort();
    session.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_maml_model_drives_with_the_adapted_weights_it_is_sent() {
    let dir = tempfile::tempdir().unwrap();
    // Meta weights that predict no motion at all; the adapted ones are the vehicle.
    let mut vehicle = common::linear_vehicle(false);
    vehicle.arch.kind = grip_fe::ModelKind::Maml;
    let checkpoint = common::save(grip_fe::Model::zeros(vehicle.arch.clone()).unwrap(), dir.path());
    let session = session().await;
    let keys = Keys::new("test3").unwrap();
    let ctx = ServiceContext::new(session.clone(), keys.clone(), "planner");
    let counters = ctx.counters.clone();
    let mut opts = PlannerOptions::new(dir.path());
    opts.robots = vec![ROBOT.into()];
    opts.coeffs_max_age = 600.0;
    opts.rate = 20.0;
    let plans = session.declare_subscriber(keys.plan(ROBOT).unwrap()).await.unwrap();
    let feeding = Arc::new(AtomicBool::new(true));
    odometry_feed(session.clone(), keys.odom(ROBOT).unwrap(), 0.0, feeding.clone());
    let service = tokio::spawn(grip_planner::run(ctx, opts));
    // Subscribed once it reports: only then can it hear the goal.
    wait_status(&plans, stopped("no goal")).await;
    let goal = Goal { schema_version: SCHEMA_VERSION, robot: ROBOT.into(), waypoints: vec![[3.0, 0.0]], tolerance: 0.3 };
    put_json(&session, &keys.goal(ROBOT).unwrap(), &goal).await.unwrap();

    // The meta weights drive at once (alpha is fixed at 1), but go nowhere.
    let meta = wait_status(&plans, PlanStatus::Driving).await;
    assert!(meta.nominal[20][0].abs() < 1e-3, "the zero model moved: {:?}", meta.nominal);

    let weights_key = keys.weights(ROBOT).unwrap();
    let weights = |model_id: ModelId, params: Vec<f32>| AdaptedWeights {
        schema_version: SCHEMA_VERSION,
        robot: ROBOT.into(),
        model_id,
        seq: 1,
        stamp: 0.1,
        prediction_error: 0.0,
        samples: 1,
        steps: 5,
        params,
    };
    // Another model's weights, then too few: both refused, nothing changes.
    put_json(&session, &weights_key, &weights(ModelId::from_digest(&[7; 16]), vehicle.params())).await.unwrap();
    put_json(&session, &weights_key, &weights(checkpoint.id().clone(), vehicle.params()[1..].to_vec())).await.unwrap();
    wait_for(&plans, "refusals", |_| (counters.get("rejected.wrong_model") == 2).then_some(())).await;
    let still = wait_status(&plans, PlanStatus::Driving).await;
    assert!(still.nominal[20][0].abs() < 1e-3, "refused weights took effect: {:?}", still.nominal);

    put_json(&session, &weights_key, &weights(checkpoint.id().clone(), vehicle.params())).await.unwrap();
    let adapted = wait_for(&plans, "a plan with the adapted weights", |b| {
        decode::<PlanSummary>(b).ok().filter(|s| s.status == PlanStatus::Driving && s.nominal[20][0] > 0.1)
    })
    .await;
    assert!(adapted.command[0] > 0.0, "{adapted:?}");
    assert_eq!(counters.get("weights.received"), 1);

    feeding.store(false, Ordering::Relaxed);
    service.abort();
    session.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_model_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let session = session().await;
    let ctx = ServiceContext::new(session.clone(), Keys::new("test").unwrap(), "planner");
    let err = grip_planner::run(ctx, PlannerOptions::new(dir.path().join("nothing"))).await.unwrap_err();
    assert!(format!("{err:#}").contains("loading the model"), "{err:#}");
    session.close().await.unwrap();
}

/// In lockstep the plan for the sample that ends the run's first
/// transition waits for that transition's estimate, even before any
/// estimator has been heard: which message came first must not decide
/// what the robot does (runs with one seed differed from there).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_lockstep_the_first_transitions_plan_waits_for_its_estimate() {
    let dir = tempfile::tempdir().unwrap();
    let checkpoint = common::save(common::linear_vehicle(true), dir.path());
    let session = session().await;
    let keys = Keys::new("test-lockstep").unwrap();
    let ctx = ServiceContext::new(session.clone(), keys.clone(), "planner");
    let counters = ctx.counters.clone();
    let mut opts = PlannerOptions::new(dir.path());
    opts.robots = vec![ROBOT.into()];
    opts.lockstep = true;
    opts.lockstep_wait = 30.0;
    opts.dt = Some(0.1);
    opts.stale_after = 60.0;
    let plans = session.declare_subscriber(keys.plan(ROBOT).unwrap()).await.unwrap();
    let service = tokio::spawn(grip_planner::run(ctx, opts));
    let goal = Goal { schema_version: SCHEMA_VERSION, robot: ROBOT.into(), waypoints: vec![[3.0, 0.0]], tolerance: 0.3 };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while counters.get("goal.received") == 0 {
        assert!(tokio::time::Instant::now() < deadline, "the planner did not take the goal");
        put_json(&session, &keys.goal(ROBOT).unwrap(), &goal).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let odom_key = keys.odom(ROBOT).unwrap();
    let planned = |stamp: f64| move |b: &[u8]| decode::<PlanSummary>(b).ok().filter(|s| s.odometry_stamp == Some(stamp));
    // Sample 1 (resent until planned, as a lockstep plant does) ends no transition.
    let first = Odometry { seq: 1, stamp: 0.0, ..odometry(0.0) };
    loop {
        put_json(&session, &odom_key, &first).await.unwrap();
        match tokio::time::timeout(Duration::from_millis(200), wait_for(&plans, "the first plan", planned(0.0))).await {
            Ok(plan) => break assert_eq!(plan.status, PlanStatus::Driving, "{plan:?}"),
            Err(_) => assert!(tokio::time::Instant::now() < deadline, "no plan for the first sample"),
        }
    }
    put_json(&session, &odom_key, &Odometry { seq: 2, stamp: 0.1, ..odometry(0.05) }).await.unwrap();
    while counters.get("odom.received") < 2 {
        assert!(tokio::time::Instant::now() < deadline, "the second sample never arrived");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // Heard, and no estimator yet: no plan for it until its estimate comes.
    tokio::time::sleep(Duration::from_millis(300)).await;
    while let Ok(Some(sample)) = plans.try_recv() {
        let early = planned(0.1)(&sample.payload().to_bytes());
        assert!(early.is_none(), "planned before the estimate of its transition: {early:?}");
    }
    let est = CoeffEstimate { stamp: 0.1, ..estimate(checkpoint.id().clone(), vec![1.0]) };
    put_json(&session, &keys.coeffs(ROBOT).unwrap(), &est).await.unwrap();
    let plan = wait_for(&plans, "the plan for the second sample", planned(0.1)).await;
    assert_eq!(plan.status, PlanStatus::Driving, "{plan:?}");
    assert_eq!(counters.get("coeffs.received"), 1);
    assert_eq!(counters.get("lockstep.estimate_timeouts"), 0);
    service.abort();
    session.close().await.unwrap();
}
