//! `grip view`, the Foxglove live view, as Foxglove meets it: a router, a
//! synthetic fleet of two robots publishing through it, and `grip view`;
//! a WebSocket client speaking Foxglove's protocol reads the channels it
//! advertises, subscribes to a robot's pose and estimate, and decodes
//! what comes (the pose as Foxglove's protobuf PoseInFrame, the estimate
//! as JSON).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::fleet::router_and_client_config;
use crate::ports::reserve_port;
use futures_util::{SinkExt, StreamExt};
use grip_testkit::bins::bin;
use grip_testkit::children::{log_tails, Children};
use prost::Message as _;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

const FLEET: &str = "view";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foxglove_receives_each_robots_pose_and_estimate_from_grip_view() {
    let dir = tempfile::tempdir().unwrap();
    let view_port = reserve_port();
    let s = |v: &str| v.to_owned();
    let mut procs = Children::default();
    let (_router_port, client_config) = router_and_client_config(dir.path(), FLEET, &mut procs);
    let fleet = [s("--fleet"), s(FLEET)];
    let connect = [s("--zenoh-config"), client_config.display().to_string()];
    let view_args = [vec![s("view"), s("--ws"), format!("127.0.0.1:{}", view_port.port)], fleet.to_vec(), connect.to_vec()].concat();
    procs.spawn(dir.path(), "view", bin("grip"), &view_args);
    let synthetic = [vec![s("fleet"), s("synthetic"), s("--robots"), s("2"), s("--k"), s("3")], fleet.to_vec(), connect.to_vec()].concat();
    procs.spawn(dir.path(), "synthetic", bin("grip"), &synthetic);
    let logs = || log_tails(dir.path(), &["router", "view", "synthetic"], 15);

    // The server is up when it takes the connection (it starts in the background).
    let url = format!("ws://127.0.0.1:{}", view_port.port);
    let deadline = Instant::now() + Duration::from_secs(60);
    let (mut ws, response) = loop {
        let mut request = url.as_str().into_client_request().unwrap();
        request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1, foxglove.websocket.v1".parse().unwrap());
        match tokio_tungstenite::connect_async(request).await {
            Ok(connected) => break connected,
            Err(e) => assert!(Instant::now() < deadline, "grip view never took a WebSocket connection: {e}\n{}", logs()),
        }
        assert!(procs.dead().is_empty(), "a process died: {:?}\n{}", procs.dead(), logs());
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let protocol = response.headers().get("Sec-WebSocket-Protocol").and_then(|v| v.to_str().ok()).unwrap_or("").to_owned();
    assert!(protocol.starts_with("foxglove."), "no Foxglove subprotocol agreed: {protocol:?}");

    // Channels are advertised as robots are first heard: wait for robot-1's.
    let mut channels: BTreeMap<String, Value> = BTreeMap::new();
    let wanted = ["/robots/robot-1/pose", "/robots/robot-1/estimate", "/tf"];
    while !wanted.iter().all(|t| channels.contains_key(*t)) {
        let next = tokio::time::timeout_at(deadline.into(), ws.next()).await;
        let frame = next.unwrap_or_else(|_| panic!("channels advertised: {:?}\n{}", channels.keys(), logs())).unwrap().unwrap();
        if let Message::Text(text) = frame {
            let op: Value = serde_json::from_str(&text).unwrap();
            if op["op"] == "advertise" {
                for c in op["channels"].as_array().unwrap() {
                    channels.insert(c["topic"].as_str().unwrap().to_owned(), c.clone());
                }
            }
        }
    }
    let pose = &channels["/robots/robot-1/pose"];
    assert_eq!((pose["encoding"].as_str(), pose["schemaName"].as_str()), (Some("protobuf"), Some("foxglove.PoseInFrame")), "{pose}");
    let estimate = &channels["/robots/robot-1/estimate"];
    assert_eq!((estimate["encoding"].as_str(), estimate["schemaName"].as_str()), (Some("json"), Some("grip.view.Estimate")), "{estimate}");
    assert_eq!(channels["/tf"]["schemaName"], "foxglove.FrameTransform");

    // Subscribe to both; decode what each subscription receives.
    let (pose_sub, estimate_sub) = (1u32, 2u32);
    let subscribe = json!({ "op": "subscribe", "subscriptions": [
        { "id": pose_sub, "channelId": pose["id"] }, { "id": estimate_sub, "channelId": estimate["id"] } ] });
    ws.send(Message::Text(subscribe.to_string().into())).await.unwrap();
    let (mut got_pose, mut got_estimate) = (None, None);
    while got_pose.is_none() || got_estimate.is_none() {
        let next = tokio::time::timeout_at(deadline.into(), ws.next()).await;
        let frame = next.unwrap_or_else(|_| panic!("no message on a subscription\n{}", logs())).unwrap().unwrap();
        let Message::Binary(bytes) = frame else { continue };
        // Message data: opcode 1, subscription id (u32 LE), log time (u64 LE), payload.
        if bytes.len() < 13 || bytes[0] != 1 {
            continue;
        }
        let sub = u32::from_le_bytes(bytes[1..5].try_into().unwrap());
        let payload = &bytes[13..];
        if sub == pose_sub {
            got_pose = Some(foxglove::messages::PoseInFrame::decode(payload).expect("a protobuf PoseInFrame"));
        } else if sub == estimate_sub {
            got_estimate = Some(serde_json::from_slice::<Value>(payload).expect("a JSON estimate"));
        }
    }
    let pose = got_pose.unwrap();
    assert_eq!(pose.frame_id, "world");
    let position = pose.pose.and_then(|p| p.position).expect("a position");
    // robot-1's synthetic circle: centre (10, 0), radius 3 m.
    let off_centre = (position.x - 10.0).hypot(position.y);
    assert!((off_centre - 3.0).abs() < 1e-6, "robot-1 at ({}, {}), not on its circle", position.x, position.y);
    let estimate = got_estimate.unwrap();
    assert_eq!(estimate["alpha"].as_array().map(Vec::len), Some(3), "{estimate}");
    assert!(estimate["trace_p"].as_f64().is_some_and(|t| t > 0.0), "{estimate}");
    assert!(procs.dead().is_empty(), "a process died: {:?}\n{}", procs.dead(), logs());
}
