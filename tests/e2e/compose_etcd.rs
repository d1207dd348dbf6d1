//! The replicated registry as deployed (`ETCD=3 deploy/fleet up`): two
//! registry containers over a 3-node etcd cluster of containers, with two
//! MuJoCo robots contributing what they learn. Mid-run the registry that
//! answers is SIGKILLed and stays dead, then one etcd node is SIGKILLed
//! (and started again), then another is cut off the store's network for
//! 15 s. The fleet must keep being answered (the operator's longest wait
//! is measured) and every contribution an estimator counted as
//! acknowledged must be in the history the surviving registry serves.

#![allow(clippy::expect_used)]

use crate::compose::{build_images, counter, entries, health, operator, run, within, Fleet, FLEET};
use grip_proto::msg::{ContributionOutcome, ContributionRecord, Health};
use grip_runtime::get_all;
use std::collections::BTreeMap;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Session;

const ROBOTS: [&str; 2] = ["robot-1", "robot-2"];
const REGISTRIES: [&str; 2] = ["registry-1", "registry-2"];

/// Contributions the estimators have counted as acknowledged, per robot.
async fn acknowledged(session: &Session) -> BTreeMap<&'static str, u64> {
    let mut out = BTreeMap::new();
    for robot in ROBOTS {
        let h = health(session, "estimator", robot).await;
        out.insert(robot, h.map_or(0, |h| counter(&h, "contributions.acknowledged")));
    }
    out
}

/// Waits until the estimators have `more` acknowledgements beyond `from`.
async fn acknowledged_beyond(session: &Session, fleet: &Fleet, from: u64, more: u64, what: &str) -> u64 {
    within(Duration::from_secs(120), what, fleet, || async {
        let total: u64 = acknowledged(session).await.values().sum();
        (total >= from + more).then_some(total)
    })
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_compose_registry_over_etcd_loses_no_acknowledged_contribution_to_a_dead_registry_or_store_node() {
    build_images();
    let fleet = Fleet::new("etcd").sized(ROBOTS.len(), 3);
    run(&mut fleet.script("up"));
    let session = operator(fleet.dir.path()).await;
    let registry_health = |instance: &'static str| {
        let session = session.clone();
        async move { health(&session, "registry", instance).await }
    };
    within(Duration::from_secs(120), "both registry instances answering over etcd", &fleet, || async {
        (registry_health(REGISTRIES[0]).await.is_some() && registry_health(REGISTRIES[1]).await.is_some()).then_some(())
    })
    .await;
    let start = acknowledged_beyond(&session, &fleet, 0, 4, "the robots' first acknowledged contributions").await;

    // The operator's view of the registry, asked every 200 ms from here on:
    // per fault, the longest time between two answers with entries in them.
    let stop = Arc::new(AtomicBool::new(false));
    let phase = Arc::new(Mutex::new("before the faults"));
    let gaps: Arc<Mutex<BTreeMap<&'static str, Duration>>> = Arc::default();
    let watcher = {
        let (session, stop, phase, gaps) = (session.clone(), stop.clone(), phase.clone(), gaps.clone());
        tokio::spawn(async move {
            let mut last = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                if !entries(&session).await.is_empty() {
                    let now = *phase.lock().unwrap_or_else(|p| p.into_inner());
                    let mut gaps = gaps.lock().unwrap_or_else(|p| p.into_inner());
                    let gap = gaps.entry(now).or_default();
                    *gap = (*gap).max(last.elapsed());
                    last = Instant::now();
                }
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        })
    };
    let enter = |name: &'static str| *phase.lock().unwrap_or_else(|p| p.into_inner()) = name;

    // 1. The registry that has been answering, SIGKILLed for good.
    let received = |h: Option<Health>| h.map_or(0, |h| counter(&h, "contributions.received"));
    let (a, b) = (received(registry_health(REGISTRIES[0]).await), received(registry_health(REGISTRIES[1]).await));
    let (serving, survivor) = if a >= b { (REGISTRIES[0], REGISTRIES[1]) } else { (REGISTRIES[1], REGISTRIES[0]) };
    enter("a registry killed");
    run(fleet.compose().args(["kill", "-s", "SIGKILL", serving]));
    let after_registry = acknowledged_beyond(&session, &fleet, start, 2, "contributions acknowledged after a registry died").await;

    // 2. An etcd node SIGKILLed; the other two keep a quorum. Then it comes back.
    enter("etcd-1 killed");
    run(fleet.compose().args(["kill", "-s", "SIGKILL", "etcd-1"]));
    let after_node = acknowledged_beyond(&session, &fleet, after_registry, 2, "contributions acknowledged with etcd-1 dead").await;
    run(fleet.compose().args(["start", "etcd-1"]));
    enter("etcd-1 started again");

    // 3. Another node cut off the store's network for 15 s (packets
    // dropped, connections left hanging, unlike a kill).
    let network = format!("{}_store", fleet.project);
    let node = fleet.container("etcd-2");
    enter("etcd-2 cut off");
    run(Command::new("docker").args(["network", "disconnect", &network, &node]));
    let cut = Instant::now();
    let during_cut = acknowledged_beyond(&session, &fleet, after_node, 2, "contributions acknowledged with etcd-2 cut off").await;
    tokio::time::sleep(Duration::from_secs(15).saturating_sub(cut.elapsed())).await;
    run(Command::new("docker").args(["network", "connect", &network, &node]));
    enter("etcd-2 back");
    let cut_s = cut.elapsed().as_secs_f64();
    let end = acknowledged_beyond(&session, &fleet, during_cut, 2, "contributions acknowledged after etcd-2 rejoined").await;
    stop.store(true, Ordering::Relaxed);
    watcher.await.expect("the watcher");

    // What every estimator counted as acknowledged is in the survivor's history.
    let acked = acknowledged(&session).await;
    let history_key = format!("grip/{FLEET}/registry/history/*/*");
    let records: Vec<ContributionRecord> = within(Duration::from_secs(30), "the surviving registry's history", &fleet, || async {
        let replies = get_all::<ContributionRecord>(&session, &history_key, None, Duration::from_secs(5)).await.ok()?;
        let records: Vec<ContributionRecord> = replies.into_iter().filter_map(|r| r.ok().map(|(_, r)| r)).collect();
        (!records.is_empty()).then_some(records)
    })
    .await;
    let kept = |robot: &str| {
        records
            .iter()
            .filter(|r| r.contribution.robot == robot)
            .filter(|r| matches!(r.outcome, ContributionOutcome::Created | ContributionOutcome::Fused | ContributionOutcome::NewVersion))
            .count() as u64
    };
    for robot in ROBOTS {
        // A contribution acknowledged once is one record; one resent after
        // its answer was lost may be two, so: at least as many records.
        assert!(kept(robot) >= acked[robot], "{robot}: {} acknowledged, {} in the history\n{}", acked[robot], kept(robot), fleet.logs());
    }
    let survivor_health = registry_health(survivor).await.expect("the surviving registry's health");
    let estimators: Vec<Health> = {
        let mut v = Vec::new();
        for robot in ROBOTS {
            v.extend(health(&session, "estimator", robot).await);
        }
        v
    };
    let unacknowledged: u64 = estimators.iter().map(|h| counter(h, "contributions.unacknowledged")).sum();
    let ack_max_ms = estimators.iter().filter_map(|h| h.gauges.get("contributions.ack_ms.max").copied()).fold(0.0, f64::max);
    let gaps: Vec<String> = {
        let gaps = gaps.lock().unwrap_or_else(|p| p.into_inner());
        gaps.iter().map(|(phase, gap)| format!("{phase} {:.1} s", gap.as_secs_f64())).collect()
    };
    eprintln!(
        "compose registry over etcd: {serving} and etcd-1 killed, etcd-2 cut off for {:.0} s; {} contributions acknowledged ({start} before the faults), {} accepted records in {survivor}'s history, {unacknowledged} sends timed out and were sent again; longest ack {ack_max_ms:.0} ms; the operator's longest wait for entries: {}; {survivor} received {} and moved to another etcd node {} times",
        cut_s,
        acked.values().sum::<u64>(),
        ROBOTS.iter().map(|r| kept(r)).sum::<u64>(),
        gaps.join(", "),
        counter(&survivor_health, "contributions.received"),
        counter(&survivor_health, "etcd.failovers"),
    );
    assert!(end > start, "no contribution acknowledged during the faults");
}
