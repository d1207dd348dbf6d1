//! Limits at the door: every grip session refuses, while Zenoh reassembles
//! it, a message larger than `LINK_RX_LIMIT`, so an oversized payload is
//! never copied or decoded; messages under it pass.

#![allow(clippy::unwrap_used)]

use grip_proto::wire::LINK_RX_LIMIT;
use grip_runtime::net::{open_on_loopback, rx_limit, zenoh_config, NetworkArgs, Role};
use std::time::{Duration, Instant};

#[test]
fn every_configuration_gets_grips_limit_unless_its_file_sets_one() {
    for role in [Role::Listen, Role::Connect] {
        assert_eq!(rx_limit(&zenoh_config(&NetworkArgs::default(), role).unwrap()), LINK_RX_LIMIT);
    }
    let dir = std::env::temp_dir().join(format!("grip-rx-limit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plain = dir.join("plain.json5");
    std::fs::write(&plain, r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7447"] } }"#).unwrap();
    let own = dir.join("own.json5");
    std::fs::write(&own, r#"{ mode: "router", transport: { link: { rx: { max_message_size: 8388608 } } } }"#).unwrap();
    let args = |path: &std::path::Path| NetworkArgs { zenoh_config: Some(path.to_owned()), ..NetworkArgs::default() };
    assert_eq!(rx_limit(&zenoh_config(&args(&plain), Role::Connect).unwrap()), LINK_RX_LIMIT);
    assert_eq!(rx_limit(&zenoh_config(&args(&own), Role::Connect).unwrap()), 8 << 20);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_message_over_the_limit_is_dropped_on_the_link_and_the_next_ones_pass() {
    let (receiver, endpoint) = open_on_loopback().await.unwrap();
    let sender = zenoh::open(zenoh_config(&NetworkArgs { connect: vec![endpoint], ..NetworkArgs::default() }, Role::Connect).unwrap())
        .await
        .unwrap();
    let subscriber = receiver.declare_subscriber("rx/**").await.unwrap();
    // Linked and declared once a ping gets through (waits on the event,
    // not a fixed delay).
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        sender.put("rx/ping", "ping").await.unwrap();
        if let Ok(Ok(sample)) = tokio::time::timeout(Duration::from_millis(200), subscriber.recv_async()).await {
            if sample.key_expr().as_str() == "rx/ping" {
                break;
            }
        }
        assert!(Instant::now() < deadline, "the two sessions never linked");
    }
    let under = vec![b'u'; LINK_RX_LIMIT - (64 << 10)];
    let over = vec![b'o'; 2 * LINK_RX_LIMIT];
    sender.put("rx/under", under.clone()).await.unwrap();
    sender.put("rx/over", over).await.unwrap();
    sender.put("rx/end", "end").await.unwrap();
    // One reliable, ordered channel: had "over" been delivered it would
    // have come before "end".
    let mut got = Vec::new();
    loop {
        let sample = tokio::time::timeout(Duration::from_secs(20), subscriber.recv_async()).await.unwrap().unwrap();
        let key = sample.key_expr().as_str().to_owned();
        if key == "rx/ping" {
            continue;
        }
        got.push((key.clone(), sample.payload().len()));
        if key == "rx/end" {
            break;
        }
    }
    assert_eq!(got, vec![("rx/under".to_owned(), under.len()), ("rx/end".to_owned(), 3)]);
    sender.close().await.unwrap();
    receiver.close().await.unwrap();
}
