//! Ingest reading ROS 2 robots through Zenoh, on a loopback session: one
//! robot on rmw_zenoh keys in a nested namespace (TwistStamped commands, a
//! terrain topic, remapped odometry), one behind zenoh-bridge-ros2dds
//! (plain Twist), and one whose controller publishes the command it applied
//! (`cmd_vel_out`), which ingest learns from instead of the wanted `cmd_vel`.
//! All become grip transitions; every bad sample (not CDR,
//! a wrong type, a wrong type hash, a NaN, a megabyte frame id) is refused
//! under its reason and changes nothing.
#![allow(clippy::unwrap_used)]

use grip_ingest::IngestOptions;
use grip_proto::msg::Transition;
use grip_proto::{decode, Keys};
use grip_ros2::cdr::{self, Ros2Odometry, Ros2Twist, Ros2TwistStamped, Stamp};
use grip_ros2::convention::{Convention, Distro};
use grip_ros2::graph::Qos;
use grip_ros2::link::RosNode;
use grip_ros2::types::{ODOMETRY, STRING, TWIST, TWIST_STAMPED};
use grip_runtime::zenoh::{self, Session};
use grip_runtime::{Counters, ServiceContext};
use std::time::Duration;

async fn session() -> Session {
    let config = zenoh::Config::from_json5(
        r#"{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:0"] }, scouting: { multicast: { enabled: false } } }"#,
    )
    .unwrap();
    zenoh::open(config).await.unwrap()
}

fn odometry(t: f64, frame: &str) -> Vec<u8> {
    cdr::encode_odometry(&Ros2Odometry {
        stamp: Stamp::from_seconds(t),
        frame_id: frame.into(),
        child_frame_id: "base_link".into(),
        position: [t, 0.0, 0.0],
        orientation: [0.0, 0.0, 0.0, 1.0],
        pose_covariance: [0.0; 36],
        linear: [1.0, 0.0, 0.0],
        angular: [0.0; 3],
        twist_covariance: [0.0; 36],
    })
}

async fn wait_for(counters: &Counters, name: &str, want: u64) {
    grip_testkit::wait::until(|| async { counters.get(name) >= want }, Duration::from_secs(10), &format!("{name} to reach {want}")).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ros2_robots_on_rmw_zenoh_and_bridge_keys_become_transitions() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("robots.json");
    std::fs::write(
        &file,
        r#"{ "robots": [
            { "name": "jackal", "namespace": "/site_a/bot1", "topics": { "odom": "platform/odom", "terrain": "terrain" } },
            { "name": "old-bot", "namespace": "/old", "convention": "bridge", "cmd_type": "twist" },
            { "name": "husky", "namespace": "/husky", "topics": { "cmd_applied": "ddc/cmd_vel_out" } }
        ] }"#,
    )
    .unwrap();
    let robots = grip_ros2::config::load(&file).unwrap();
    let (jackal, old, husky) = (&robots[0], &robots[1], &robots[2]);
    let session = session().await;
    let keys = Keys::new("ros").unwrap();
    let ctx = ServiceContext::new(session.clone(), keys.clone(), "ingest");
    let counters = ctx.counters.clone();
    let transitions = session.declare_subscriber(keys.transition("jackal").unwrap()).await.unwrap();
    let old_transitions = session.declare_subscriber(keys.transition("old-bot").unwrap()).await.unwrap();
    let husky_transitions = session.declare_subscriber(keys.transition("husky").unwrap()).await.unwrap();
    let mirrored = session.declare_subscriber(keys.odom("jackal").unwrap()).await.unwrap();
    let opts = IngestOptions { ros2_robots: Some(file), ..Default::default() };
    let service = tokio::spawn(grip_ingest::run(ctx, opts));
    // Ingest is up once the last subscription it declares (husky's, the
    // last robot's, applied command) is in the graph: it declares them in
    // turn, each before its token.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let replies = session.liveliness().get("@ros2_lv/0/**/grip_ingest/%husky%ddc%cmd_vel_out/**").await.unwrap();
        if tokio::time::timeout(Duration::from_secs(1), replies.recv_async()).await.is_ok_and(|r| r.is_ok()) {
            break;
        }
        assert!(tokio::time::Instant::now() < deadline, "ingest's last subscription never appeared in the ROS graph");
    }

    let robot = RosNode::declare(&session, jackal, "sim_robot").await.unwrap();
    let odom = robot.publisher(&jackal.odom, &ODOMETRY, Qos::SENSOR_DATA).await.unwrap();
    let cmd = robot.publisher(&jackal.cmd_vel, &TWIST_STAMPED, Qos::DEFAULT).await.unwrap();
    let terrain = robot.publisher(jackal.terrain.as_deref().unwrap(), &STRING, Qos::DEFAULT).await.unwrap();
    let husky_node = RosNode::declare(&session, husky, "sim_husky").await.unwrap();
    let husky_odom = husky_node.publisher(&husky.odom, &ODOMETRY, Qos::SENSOR_DATA).await.unwrap();
    let husky_wanted = husky_node.publisher(&husky.cmd_vel, &TWIST_STAMPED, Qos::DEFAULT).await.unwrap();
    let husky_applied = husky_node.publisher(husky.cmd_applied.as_deref().unwrap(), &TWIST_STAMPED, Qos::DEFAULT).await.unwrap();
    let bridge = Convention::Bridge { prefix: None };
    let jazzy = Convention::RmwZenoh { domain: 0, distro: Distro::Jazzy };
    assert_eq!(odom.key(), "0/site_a/bot1/platform/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0");

    // Bad samples first: none may count as odometry or as a command.
    session.put(odom.key(), vec![0u8, 1, 0, 0, 9]).await.unwrap();
    session
        .put(jazzy.topic_key(&jackal.odom, &TWIST), cdr::encode_twist(&Ros2Twist { linear: [1.0; 3], angular: [0.0; 3] }))
        .await
        .unwrap();
    let humble = Convention::RmwZenoh { domain: 0, distro: Distro::Humble };
    session.put(humble.topic_key(&jackal.odom, &ODOMETRY), odometry(0.0, "odom")).await.unwrap();
    odom.put(odometry(f64::NAN, "odom")).await.unwrap();
    odom.put(odometry(0.0, &"f".repeat(1 << 20))).await.unwrap();
    terrain.put(cdr::encode_string("Not A Name")).await.unwrap();
    for (reason, n) in [("bad_cdr", 2), ("wrong_type", 1), ("wrong_type_hash", 1), ("invalid_field", 2)] {
        wait_for(&counters, &format!("rejected.{reason}"), n).await;
    }

    // 2 s at 20 Hz: a command, then odometry, on ice.
    terrain.put(cdr::encode_string("ice")).await.unwrap();
    wait_for(&counters, "terrain.received", 1).await;
    for i in 0..=40u32 {
        let t = 1000.0 + f64::from(i) * 0.05;
        if i % 10 == 0 {
            let twist = Ros2Twist { linear: [1.0, 0.0, 0.0], angular: [0.0, 0.0, 0.2] };
            cmd.put(cdr::encode_twist_stamped(&Ros2TwistStamped {
                stamp: Stamp::from_seconds(t),
                frame_id: "base_link".into(),
                twist: twist.clone(),
            }))
            .await
            .unwrap();
            session.put(bridge.topic_key(&old.cmd_vel, &TWIST), cdr::encode_twist(&twist)).await.unwrap();
            // Wanted 0.9 rad/s; the controller's limits let 0.2 through.
            let stamped = |angular: f64| {
                cdr::encode_twist_stamped(&Ros2TwistStamped {
                    stamp: Stamp::from_seconds(t),
                    frame_id: "base_link".into(),
                    twist: Ros2Twist { linear: [1.0, 0.0, 0.0], angular: [0.0, 0.0, angular] },
                })
            };
            husky_wanted.put(stamped(0.9)).await.unwrap();
            husky_applied.put(stamped(0.2)).await.unwrap();
            tokio::time::sleep(Duration::from_millis(3)).await;
        }
        odom.put(odometry(t, "odom")).await.unwrap();
        session.put(bridge.topic_key(&old.odom, &ODOMETRY), odometry(t, "odom")).await.unwrap();
        husky_odom.put(odometry(t, "odom")).await.unwrap();
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // Each robot's first transition, waited for (not polled: a loaded machine may be slow to deliver it).
    async fn first(sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>) -> Option<Transition> {
        let sample = tokio::time::timeout(Duration::from_secs(10), sub.recv_async()).await.ok()?.ok()?;
        decode::<Transition>(&sample.payload().to_bytes()).ok()
    }
    wait_for(&counters, "transitions.published", 45).await;
    let t = first(&transitions).await.unwrap();
    assert_eq!((t.robot.as_str(), t.terrain.as_deref(), t.control.as_slice()), ("jackal", Some("ice"), [1.0, 0.2].as_slice()), "{t:?}");
    let o = first(&old_transitions).await.unwrap();
    assert_eq!((o.robot.as_str(), o.terrain.as_deref(), o.control.as_slice()), ("old-bot", None, [1.0, 0.2].as_slice()), "{o:?}");
    let h = first(&husky_transitions).await.unwrap();
    assert_eq!(h.control.as_slice(), [1.0, 0.2].as_slice(), "ingest learned from the wanted command, not the applied one: {h:?}");
    assert_eq!(counters.get("rejected.bad_cdr"), 2, "no refusal among the good samples");
    // Exactly what came over ROS: ingest's own copies on grip's key (below) are not read again.
    assert_eq!(counters.get("odom.received"), 3 * 41 + 5);
    // The fleet sees a ROS robot's odometry on grip's key, with its terrain.
    let sample = tokio::time::timeout(Duration::from_secs(10), mirrored.recv_async()).await.unwrap().unwrap();
    let m = decode::<grip_proto::msg::Odometry>(&sample.payload().to_bytes()).unwrap();
    assert_eq!((m.robot.as_str(), m.terrain.as_deref()), ("jackal", Some("ice")), "{m:?}");
    assert!(counters.get("ros2.odom_mirrored") >= 3 * 41 - 2, "{}", counters.get("ros2.odom_mirrored"));

    // Ingest is still in the robot's ROS graph: its node and both subscriptions.
    let replies = session.liveliness().get("@ros2_lv/0/**/grip_ingest/**").await.unwrap();
    let mut tokens = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        tokens.extend(r.result().ok().map(|s| s.key_expr().as_str().to_owned()));
    }
    for part in [
        "/NN/%/%site_a%bot1/grip_ingest",
        "/MS/%/%site_a%bot1/grip_ingest/%site_a%bot1%platform%odom/",
        "/MS/%/%site_a%bot1/grip_ingest/%site_a%bot1%cmd_vel/",
        "/MS/%/%husky/grip_ingest/%husky%ddc%cmd_vel_out/geometry_msgs::msg::dds_::TwistStamped_/",
    ] {
        assert!(tokens.iter().any(|t| t.contains(part)), "no {part} in {tokens:#?}");
    }

    service.abort();
    session.close().await.unwrap();
}
