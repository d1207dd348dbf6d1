#![allow(clippy::expect_used)]
use super::*;
use crate::tls::{self, Credentials};
use std::path::Path;

fn keys() -> Keys {
    Keys::new("f").expect("fleet name")
}

fn robots() -> Vec<String> {
    vec!["robot-1".to_owned(), "robot-2".to_owned()]
}

/// (messages, key expressions) of every rule of one subject in one direction.
fn allowances(acl: &Value, name: &str, flow: &str) -> Vec<(Vec<String>, Vec<String>)> {
    let subject = format!("cn-{name}");
    let policy = acl["policies"].as_array().into_iter().flatten().find(|p| p["subjects"][0] == subject.as_str()).expect("policy");
    let ids: Vec<&str> = policy["rules"].as_array().into_iter().flatten().filter_map(|r| r.as_str()).collect();
    acl["rules"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|r| ids.contains(&r["id"].as_str().unwrap_or("")) && r["flows"][0] == flow)
        .map(|r| {
            let strings = |v: &Value| v.as_array().into_iter().flatten().filter_map(|s| s.as_str().map(str::to_owned)).collect();
            (strings(&r["messages"]), strings(&r["key_exprs"]))
        })
        .collect()
}

fn may(acl: &Value, name: &str, message: &str) -> Vec<String> {
    allowances(acl, name, "ingress").into_iter().filter(|(m, _)| m.iter().any(|x| x == message)).flat_map(|(_, k)| k).collect()
}

#[test]
fn the_rendered_router_configurations_are_valid_zenoh_configurations() {
    let creds = Credentials::in_dir(Path::new("/etc/grip/tls"), "router");
    let fleet = tls::router(&["tls/0.0.0.0:7447".to_owned()], &[], &creds, fleet_router(&keys(), &robots()).expect("acl"));
    zenoh::Config::from_json5(&fleet.to_string()).expect("fleet router config");
    let onboard = tls::router(
        &["tls/0.0.0.0:7447".to_owned()],
        &["tls/router:7447".to_owned()],
        &creds,
        onboard_router(&keys(), "robot-1", None).expect("acl"),
    );
    zenoh::Config::from_json5(&onboard.to_string()).expect("on-board router config");
    let client = tls::client(&["tls/router:7447".to_owned()], &creds);
    zenoh::Config::from_json5(&client.to_string()).expect("client config");
}

#[test]
fn a_robot_may_publish_and_serve_only_its_own_keys() {
    let acl = fleet_router(&keys(), &robots()).expect("acl");
    for message in ["put", "declare_subscriber", "declare_queryable", "reply", "liveliness_token"] {
        let allowed = may(&acl, "robot-1", message);
        assert!(!allowed.is_empty(), "robot-1 may not {message} at all");
        assert!(
            allowed.iter().all(|k| k.contains("robot-1") && !k.contains("robot-2") && !k.contains("registry")),
            "{message}: {allowed:?}"
        );
    }
    let queries = may(&acl, "robot-1", "query");
    assert!(queries.contains(&keys().registry_contribute("robot-1").expect("key")));
    assert!(
        !queries.iter().any(|k| k == &keys().registry_contribute("robot-2").expect("key") || k == &keys().registry_contribute_all()),
        "robot-1 may contribute only as itself: {queries:?}"
    );
    // The registry, and the fleet router's health (the on-board router's routing check).
    assert!(queries.iter().all(|k| k.starts_with("grip/f/registry/") || k == "grip/f/health/router/router"), "{queries:?}");
}

#[test]
fn a_robot_is_sent_only_its_own_data_and_the_registrys_replies() {
    let acl = fleet_router(&keys(), &robots()).expect("acl");
    let out = allowances(&acl, "robot-1", "egress");
    let puts: Vec<String> = out.iter().filter(|(m, _)| m.contains(&"put".to_owned())).flat_map(|(_, k)| k.clone()).collect();
    assert_eq!(puts, vec![keys().robot_all("robot-1").expect("key")]);
    let replies: Vec<String> = out.iter().filter(|(m, _)| m.contains(&"reply".to_owned())).flat_map(|(_, k)| k.clone()).collect();
    assert_eq!(replies, vec![keys().registry_all(), "grip/f/health/router/router".to_owned()]);
}

#[test]
fn only_the_registry_answers_registry_keys_and_operators_cannot_command() {
    let acl = fleet_router(&keys(), &robots()).expect("acl");
    // Its own health, as the one registry or as each of several sharing etcd.
    let served = may(&acl, REGISTRY, "declare_queryable");
    assert_eq!(served[..3], [keys().registry_all(), "grip/f/health/*/registry".to_owned(), "grip/f/health/*/registry-1".to_owned()]);
    assert_eq!(served.len(), 2 + MAX_REGISTRY_INSTANCES);
    assert!(served.iter().all(|k| k == &keys().registry_all() || k.starts_with("grip/f/health/*/registry")), "{served:?}");
    assert!(may(&acl, "robot-1", "declare_queryable").iter().all(|k| !k.contains("/registry")), "a robot serves registry keys");
    assert!(may(&acl, REGISTRY, "put").is_empty());
    assert_eq!(may(&acl, OPERATOR, "put"), vec![keys().any_robot("goal")]);
    let reads = may(&acl, OPERATOR, "query");
    assert!(!reads.iter().any(|k| k.contains("/registry/contribute") || k == "grip/f/**" || k == &keys().registry_all()), "{reads:?}");
    assert!(may(&acl, OPERATOR, "declare_queryable").is_empty());
}

#[test]
fn the_gateway_may_do_what_operators_may_and_serve_only_its_own_health() {
    let acl = fleet_router(&keys(), &robots()).expect("acl");
    for message in ["put", "declare_subscriber", "query", "liveliness_query"] {
        assert_eq!(may(&acl, GATEWAY, message), may(&acl, OPERATOR, message), "{message}");
    }
    assert_eq!(allowances(&acl, GATEWAY, "egress"), allowances(&acl, OPERATOR, "egress"));
    assert_eq!(may(&acl, GATEWAY, "declare_queryable"), vec!["grip/f/health/*/gateway".to_owned()]);
    assert_eq!(may(&acl, GATEWAY, "liveliness_token"), vec!["grip/f/alive/*/gateway".to_owned()]);
    assert!(may(&acl, OPERATOR, "liveliness_token").is_empty());
}

#[test]
fn names_that_would_widen_a_key_are_refused() {
    assert!(fleet_router(&keys(), &["robot-*".to_owned()]).is_err());
    assert!(fleet_router(&keys(), &["a/b".to_owned()]).is_err());
    assert!(onboard_router(&keys(), "**", None).is_err());
}

#[test]
fn on_board_each_service_may_use_only_its_roles_keys() {
    let acl = onboard_router(&keys(), "robot-1", None).expect("acl");
    let id = |s: OnboardService| onboard_identity("robot-1", s).expect("identity");
    let k = keys();
    let puts = |s: OnboardService| may(&acl, &id(s), "put");
    // Who may command the robot, feed its estimator, report its motion.
    let only = |key: String, service: OnboardService| {
        for other in OnboardService::ALL {
            let allowed = puts(other).contains(&key);
            assert_eq!(allowed, other == service, "{} put {key}: {allowed}", other.name());
        }
    };
    only(k.cmd("robot-1").expect("key"), OnboardService::Planner);
    only(k.transition("robot-1").expect("key"), OnboardService::Ingest);
    only(k.odom("robot-1").expect("key"), OnboardService::Plant);
    only(k.coeffs("robot-1").expect("key"), OnboardService::Estimator);
    for service in OnboardService::ALL {
        for message in ["put", "declare_subscriber", "declare_queryable", "liveliness_token"] {
            let allowed = may(&acl, &id(service), message);
            assert!(allowed.iter().all(|key| key.starts_with("grip/f/robot-1/") || key.ends_with("/robot-1")), "{message}: {allowed:?}");
            assert!(!allowed.iter().any(|key| key.contains('*')), "{} {message} a wildcard: {allowed:?}", service.name());
        }
        let queries = may(&acl, &id(service), "query");
        assert_eq!(!queries.is_empty(), service == OnboardService::Estimator, "{}: {queries:?}", service.name());
    }
    assert!(!may(&acl, &id(OnboardService::Estimator), "query").contains(&k.registry_contribute_all()));
    // The robot's own certificate reads, and writes nothing.
    for message in ["put", "declare_queryable", "reply", "liveliness_token"] {
        assert!(may(&acl, "robot-1", message).is_empty(), "robot-1 may {message}");
    }
    assert!(may(&acl, "robot-1", "query").contains(&k.health_all()));
    // Nobody else: robot-2's services have no policy on robot-1's router.
    let subjects: Vec<&str> = acl["subjects"].as_array().into_iter().flatten().filter_map(|s| s["id"].as_str()).collect();
    assert!(!subjects.iter().any(|s| s.contains("robot-2")), "{subjects:?}");
    assert!(onboard_identity(&"r".repeat(60), OnboardService::Estimator).is_err(), "an identity longer than a name");
}

/// robot-1 as grip's plant in ROS 2 form (namespace /robot_1, terrain, cmd_vel_out).
fn ros_robot(convention: grip_ros2::config::ConventionName) -> RosRobot {
    let mut entry = grip_ros2::config::RobotEntry::simulated("robot-1");
    entry.convention = convention;
    let file = grip_ros2::config::RobotsFile { robots: vec![entry] };
    file.resolve("robots.json").expect("robots file").remove(0)
}

#[test]
fn on_board_a_ros2_robots_topics_follow_the_same_roles_and_stay_on_board() {
    let ros = ros_robot(grip_ros2::config::ConventionName::RmwZenoh);
    let acl = onboard_router(&keys(), "robot-1", Some(&ros)).expect("acl");
    let id = |s: OnboardService| onboard_identity("robot-1", s).expect("identity");
    let ros_key = |topic: &str| ros.topic_keys(&[topic]).remove(0);
    let (odom, cmd_vel, goal, plan) =
        (ros_key("/robot_1/odom"), ros_key("/robot_1/cmd_vel"), ros_key("/robot_1/goal_pose"), ros_key("/robot_1/plan"));
    assert_eq!(odom, "0/robot_1/odom/*/*");
    let has = |s: OnboardService, message: &str, key: &str| may(&acl, &id(s), message).iter().any(|k| k == key);
    // Only the plant is the robot; only the planner drives it.
    for service in OnboardService::ALL {
        assert_eq!(has(service, "put", &odom), service == OnboardService::Plant, "{} put odom", service.name());
        assert_eq!(has(service, "put", &cmd_vel), service == OnboardService::Planner, "{} put cmd_vel", service.name());
        assert_eq!(has(service, "put", &plan), service == OnboardService::Planner, "{} put plan", service.name());
        assert_eq!(has(service, "declare_subscriber", &goal), service == OnboardService::Planner, "{} goal", service.name());
        let reads_odom = matches!(service, OnboardService::Ingest | OnboardService::Planner);
        assert_eq!(has(service, "declare_subscriber", &odom), reads_odom, "{} subscribe odom", service.name());
        // Graph tokens in the robot's domain for its ROS nodes, none for the estimator.
        assert_eq!(has(service, "liveliness_token", "@ros2_lv/0/**"), service != OnboardService::Estimator, "{}", service.name());
    }
    assert!(has(OnboardService::Ingest, "declare_subscriber", &ros_key("/robot_1/cmd_vel_out")));
    assert!(has(OnboardService::Ingest, "declare_subscriber", &ros_key("/robot_1/terrain")));
    // Ingest copies the odometry onto grip's key for the fleet; nobody else but the plant may put it.
    assert!(has(OnboardService::Ingest, "put", &keys().odom("robot-1").expect("key")));
    assert!(!has(OnboardService::Estimator, "put", &keys().odom("robot-1").expect("key")));
    // The uplink may carry the fleet's keys only: the ROS topics stay on board.
    let uplink: Vec<String> = allowances(&acl, ROUTER, "ingress").into_iter().flat_map(|(_, k)| k).collect();
    assert_eq!(uplink, [keys().fleet_all()]);
    // The ROS topics' declarations go out to the services on board.
    let out: Vec<String> = acl["rules"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|r| r["id"] == "always-out")
        .flat_map(|r| r["key_exprs"].as_array().cloned().unwrap_or_default())
        .filter_map(|k| k.as_str().map(str::to_owned))
        .collect();
    assert!(out.contains(&odom) && out.contains(&cmd_vel) && out.contains(&"@ros2_lv/0/**".to_owned()), "{out:?}");
    // The configuration is one Zenoh accepts.
    let creds = Credentials::in_dir(Path::new("/etc/grip/tls"), "robot-1");
    let config = tls::router(&["tls/0.0.0.0:7447".to_owned()], &["tls/router:7447".to_owned()], &creds, acl);
    zenoh::Config::from_json5(&config.to_string()).expect("on-board router config");

    // Behind a bridge: the bare topics, and no graph tokens.
    let bridge = ros_robot(grip_ros2::config::ConventionName::Bridge);
    let acl = onboard_router(&keys(), "robot-1", Some(&bridge)).expect("acl");
    assert!(may(&acl, &id(OnboardService::Planner), "put").contains(&"robot_1/cmd_vel".to_owned()));
    assert!(!may(&acl, &id(OnboardService::Planner), "liveliness_token").iter().any(|k| k.starts_with("@ros2_lv")));
}
