//! The planner driving a ROS 2 robot (rmw_zenoh keys): the robot here is
//! played with grip_ros2's own node, on a loopback Zenoh session; the
//! interoperation with a ROS 2 client library written by others is
//! `tests/e2e/ros2.rs`. The stop rules hold on the ROS path,
//! every bad sample is refused by name and changes nothing, and grip's
//! endpoints are in the robot's ROS graph.
#![allow(clippy::unwrap_used)]

mod common;
use common::{session, wait_for_sample, wait_status};

use grip_planner::PlannerOptions;
use grip_proto::msg::PlanStatus;
use grip_proto::Keys;
use grip_ros2::attachment::Attachment;
use grip_ros2::cdr::{self, Ros2Odometry, Ros2PoseStamped, Stamp};
use grip_ros2::config::RosRobot;
use grip_ros2::convention::{Convention, Distro};
use grip_ros2::graph::Qos;
use grip_ros2::link::RosNode;
use grip_ros2::types::{ODOMETRY, PATH, POSE_STAMPED, TWIST_STAMPED};
use grip_runtime::ServiceContext;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

fn ros_odometry(x: f64, t: f64) -> Vec<u8> {
    cdr::encode_odometry(&Ros2Odometry {
        stamp: Stamp::from_seconds(t),
        frame_id: "odom".into(),
        child_frame_id: "base_link".into(),
        position: [x, 0.0, 0.0],
        orientation: [0.0, 0.0, 0.0, 1.0],
        pose_covariance: [0.0; 36],
        linear: [0.0; 3],
        angular: [0.0; 3],
        twist_covariance: [0.0; 36],
    })
}

fn pose(frame: &str, x: f64) -> Vec<u8> {
    cdr::encode_pose_stamped(&Ros2PoseStamped {
        stamp: Stamp { sec: 0, nanosec: 0 },
        frame_id: frame.into(),
        position: [x, 0.0, 0.0],
        orientation: [0.0, 0.0, 0.0, 1.0],
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros2_robot_is_stopped_refused_and_driven() {
    let dir = tempfile::tempdir().unwrap();
    // The vehicle is the average function: it drives without an estimate.
    common::save(common::linear_vehicle(true), dir.path());
    let robots_file = dir.path().join("robots.json");
    std::fs::write(&robots_file, r#"{ "robots": [ { "name": "r1", "namespace": "/site_a/bot1" } ] }"#).unwrap();
    let robot: RosRobot = grip_ros2::config::load(&robots_file).unwrap().remove(0);
    let jazzy = Convention::RmwZenoh { domain: 0, distro: Distro::Jazzy };

    let session = session().await;
    let keys = Keys::new("ros").unwrap();
    let ctx = ServiceContext::new(session.clone(), keys.clone(), "planner");
    let counters = ctx.counters.clone();
    let mut opts = PlannerOptions::new(dir.path());
    opts.robots = vec!["r1".into()];
    opts.ros2_robots = Some(robots_file);
    opts.rate = 20.0;
    opts.stale_after = 0.3;

    // The robot's side: what an rmw_zenoh robot subscribes and publishes.
    let sim = RosNode::declare(&session, &robot, "sim_robot").await.unwrap();
    let odom = sim.publisher(&robot.odom, &ODOMETRY, Qos::SENSOR_DATA).await.unwrap();
    let goal = sim.publisher(&robot.goal, &POSE_STAMPED, Qos::DEFAULT).await.unwrap();
    let cmd_key = jazzy.topic_key(&robot.cmd_vel, &TWIST_STAMPED);
    let cmds = session.declare_subscriber(&cmd_key).await.unwrap();
    let paths = session.declare_subscriber(jazzy.topic_key(&robot.plan, &PATH)).await.unwrap();
    let plans = session.declare_subscriber(keys.plan("r1").unwrap()).await.unwrap();
    let service = tokio::spawn(grip_planner::run(ctx, opts));

    // No odometry: a zero TwistStamped, with rmw_zenoh's attachment, numbered from 1.
    let (first, stamped) = wait_for_sample(&cmds, "a zero command", |s| {
        let a = Attachment::decode(&s.attachment()?.to_bytes()).ok()?;
        Some((a, cdr::decode_twist_stamped(&s.payload().to_bytes()).ok()?))
    })
    .await;
    assert_eq!((stamped.twist.linear[0], stamped.twist.angular[2], stamped.frame_id.as_str()), (0.0, 0.0, "base_link"));
    let next = wait_for_sample(&cmds, "the next command", |s| Attachment::decode(&s.attachment()?.to_bytes()).ok()).await;
    assert!(next.sequence_number > first.sequence_number && next.gid == first.gid, "{first:?} then {next:?}");
    wait_status(&plans, PlanStatus::Stopped("no odometry yet".into())).await;

    // grip is in the robot's ROS graph: its node, a publisher of cmd_vel and a subscription of odom.
    let tokens: Vec<String> = {
        let replies = session.liveliness().get("@ros2_lv/0/**").await.unwrap();
        let mut out = Vec::new();
        while let Ok(Ok(r)) = tokio::time::timeout(Duration::from_secs(2), replies.recv_async()).await {
            if let Ok(s) = r.result() {
                out.push(s.key_expr().as_str().to_owned());
            }
        }
        out
    };
    let has = |part: &str| tokens.iter().any(|t| t.contains(part));
    assert!(has("/NN/%/%site_a%bot1/grip_planner"), "{tokens:#?}");
    assert!(has("/MP/%/%site_a%bot1/grip_planner/%site_a%bot1%cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0f"), "{tokens:#?}");
    assert!(has("/MS/%/%site_a%bot1/grip_planner/%site_a%bot1%odom/nav_msgs::msg::dds_::Odometry_/"), "{tokens:#?}");
    assert!(has("/MP/%/%site_a%bot1/grip_planner/%site_a%bot1%plan/nav_msgs::msg::dds_::Path_/"), "{tokens:#?}");

    // Bad samples on the odometry topic: not CDR, a Humble key, a NaN pose. Refused, counted, no odometry.
    session.put(jazzy.topic_key(&robot.odom, &ODOMETRY), vec![1u8, 2, 3]).await.unwrap();
    let humble = Convention::RmwZenoh { domain: 0, distro: Distro::Humble };
    session.put(humble.topic_key(&robot.odom, &ODOMETRY), ros_odometry(0.0, 1.0)).await.unwrap();
    odom.put(ros_odometry(f64::NAN, 1.0)).await.unwrap();
    wait_for_sample(&plans, "the refusals", |_| {
        (counters.get("rejected.bad_cdr") == 1
            && counters.get("rejected.wrong_type_hash") == 1
            && counters.get("rejected.invalid_field") == 1)
            .then_some(())
    })
    .await;
    assert_eq!(counters.get("odom.received"), 0);
    wait_status(&plans, PlanStatus::Stopped("no odometry yet".into())).await;

    // Odometry at 50 Hz: no goal yet.
    let feeding = Arc::new(AtomicBool::new(true));
    let feed = {
        let feeding = feeding.clone();
        tokio::spawn(async move {
            let mut t = 100.0;
            while feeding.load(Ordering::Relaxed) {
                odom.put(ros_odometry(0.0, t)).await.unwrap();
                t += 0.02;
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
    };
    wait_status(&plans, PlanStatus::Stopped("no goal".into())).await;

    // A goal in the map frame is refused (no tf here); one in odom drives the robot.
    goal.put(pose("map", 3.0)).await.unwrap();
    wait_for_sample(&plans, "the map goal's refusal", |_| (counters.get("rejected.wrong_frame") == 1).then_some(())).await;
    wait_status(&plans, PlanStatus::Stopped("no goal".into())).await;
    goal.put(pose("odom", 3.0)).await.unwrap();
    let driving = wait_status(&plans, PlanStatus::Driving).await;
    assert!(driving.command[0] > 0.0, "{driving:?}");
    wait_for_sample(&cmds, "a forward TwistStamped", |s| {
        cdr::decode_twist_stamped(&s.payload().to_bytes()).ok().filter(|t| t.twist.linear[0] > 0.0)
    })
    .await;
    let path =
        wait_for_sample(&paths, "a nav_msgs/Path", |s| cdr::decode_path(&s.payload().to_bytes()).ok().filter(|p| !p.poses.is_empty()))
            .await;
    assert_eq!((path.poses.len(), path.frame_id.as_str()), (driving.nominal.len(), "odom"));
    assert!(path.poses.last().unwrap().position[0] > 0.1, "the path goes nowhere: {path:?}");

    // Stale odometry stops the robot: zero commands again.
    feeding.store(false, Ordering::Relaxed);
    feed.await.unwrap();
    wait_status(&plans, PlanStatus::Stopped("stale odometry".into())).await;
    wait_for_sample(&cmds, "a zero command", |s| {
        cdr::decode_twist_stamped(&s.payload().to_bytes()).ok().filter(|t| t.twist.linear[0] == 0.0)
    })
    .await;
    assert!(counters.get("stopped.stale_odometry") > 0 && counters.get("goal.received") == 1);

    service.abort();
    session.close().await.unwrap();
}
