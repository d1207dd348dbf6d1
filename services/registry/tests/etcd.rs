//! The registry over etcd (`EtcdStore`), against real etcd processes on
//! loopback (Debian's `etcd-server`; `.ci/run` installs it): it decides
//! exactly as the redb store does, two registries racing for one entry
//! lose no contribution, and a 3-node cluster that loses a node mid-load
//! (killed, or frozen with its connections open) keeps every acknowledged
//! contribution and goes on answering.
#![allow(clippy::unwrap_used, clippy::expect_used)]
// The workspace's test build enables it (grip's dev-dependencies).
#![cfg(feature = "etcd")]

use grip_testkit::etcd;

use etcd::{cluster, endpoints, Node};
use grip_proto::msg::{Contribution, ContributionAck, ContributionOutcome};
use grip_proto::{ModelId, SCHEMA_VERSION};
use grip_registry::store::EtcdStore;
use grip_registry::{Policy, Store};
use std::time::{Duration, Instant};

/// Connects once the cluster has a leader (each try waits up to 2 s).
fn connect(rt: &tokio::runtime::Runtime, nodes: &[Node], prefix: &str) -> EtcdStore {
    let _guard = rt.enter();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        match EtcdStore::connect(&endpoints(nodes), prefix, Duration::from_secs(2)) {
            Ok(s) => return s,
            Err(e) => assert!(Instant::now() < deadline, "etcd never answered: {e}"),
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn model() -> ModelId {
    ModelId::from_digest(&[3; 16])
}

/// Robot `robot`'s report on `terrain`: alpha near (1, 2) by `offset`.
fn contribution(robot: &str, terrain: &str, offset: f64, fit: u64) -> Contribution {
    Contribution {
        schema_version: SCHEMA_VERSION,
        model_id: model(),
        terrain: terrain.into(),
        robot: robot.into(),
        alpha: vec![1.0 + offset, 2.0 - offset],
        covariance: vec![0.04, 0.0, 0.0, 0.04],
        samples: 100,
        stamp: 5.0,
        fit: Some(fit),
    }
}

/// A contribution of another model width (3) than the others (2).
fn three_wide(robot: &str, terrain: &str) -> Contribution {
    Contribution {
        alpha: vec![1.0, 2.0, 3.0],
        covariance: vec![0.04, 0.0, 0.0, 0.0, 0.04, 0.0, 0.0, 0.0, 0.04],
        ..contribution(robot, terrain, 0.0, 1)
    }
}

fn policy() -> Policy {
    Policy { version_after: 2, ..Policy::default() }
}

/// What an acknowledgement says, without the times it was stamped with.
fn outcome(a: &ContributionAck) -> (ContributionOutcome, Option<(u64, u64, Vec<f64>)>) {
    (a.outcome.clone(), a.entry.as_ref().map(|e| (e.revision, u64::from(e.version), e.alpha.clone())))
}

#[test]
fn etcd_decides_as_the_redb_store_does() {
    let dir = tempfile::tempdir().unwrap();
    let nodes = cluster(dir.path(), 1);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let etcd = connect(&rt, &nodes, "grip/test/registry/");
    let redb = Store::open(dir.path().join("registry.redb")).unwrap();
    // Created, fused, refused (another model width, too few samples, far
    // off), then two consistent reports far from the entry open version 2.
    let mut sequence = vec![
        contribution("a", "grass", 0.0, 1),
        contribution("b", "grass", 0.05, 1),
        contribution("c", "ice", -0.1, 1),
        three_wide("d", "mud"),
        Contribution { samples: 2, ..contribution("e", "grass", 0.0, 1) },
        contribution("a", "grass", 3.0, 2),
        contribution("b", "grass", 3.02, 2),
        contribution("c", "grass", 3.01, 2),
    ];
    sequence.push(contribution("a", "grass", 0.0, 1));
    let mut outcomes = Vec::new();
    for (i, c) in sequence.iter().enumerate() {
        let now = 100.0 + i as f64;
        let (theirs, ours) = (
            redb.apply_at(c, &policy(), now).unwrap(),
            rt.block_on(async {
                let (etcd, c, p) = (etcd.clone(), c.clone(), policy());
                tokio::task::spawn_blocking(move || etcd.apply_at(&c, &p, now)).await.unwrap()
            }),
        );
        let ours = ours.unwrap();
        assert_eq!(outcome(&ours), outcome(&theirs), "contribution {i}: {c:?}");
        outcomes.push(ours.outcome);
    }
    // The same sequence as one batch (the service's group commit): one
    // transaction per entry, entries in parallel, the same decisions.
    let batched = connect(&rt, &nodes, "grip/test/batched/");
    let acks = std::thread::scope(|s| s.spawn(|| batched.apply_batch_at(&sequence, &policy(), 100.0)).join().unwrap());
    let again = Store::open(dir.path().join("again.redb")).unwrap();
    for (i, (ours, c)) in acks.into_iter().zip(&sequence).enumerate() {
        let theirs = again.apply_at(c, &policy(), 100.0).unwrap();
        assert_eq!(outcome(&ours.unwrap()), outcome(&theirs), "batched contribution {i}: {c:?}");
    }
    // A second batch over the entries the first made: existing entries
    // are committed in parallel, the new terrains after them in order (the
    // first sets the model's width for the next).
    let second = vec![
        contribution("d", "grass", 3.0, 3),
        contribution("e", "ice", -0.1, 2),
        three_wide("f", "clay"),
        contribution("g", "sand", 0.2, 1),
        contribution("h", "ice", -0.12, 3),
        contribution("i", "sand", 0.21, 1),
        contribution("j", "clay", 0.0, 1),
    ];
    let acks = std::thread::scope(|s| s.spawn(|| batched.apply_batch_at(&second, &policy(), 200.0)).join().unwrap());
    let mut second_outcomes = Vec::new();
    for (i, (ours, c)) in acks.into_iter().zip(&second).enumerate() {
        let theirs = again.apply_at(c, &policy(), 200.0).unwrap();
        let ours = ours.unwrap();
        assert_eq!(outcome(&ours), outcome(&theirs), "second batch, contribution {i}: {c:?}");
        second_outcomes.push(ours.outcome);
    }
    // Fused into the existing entries, one new terrain of another width refused, two created.
    assert!(matches!(second_outcomes[1], ContributionOutcome::Fused), "{second_outcomes:?}");
    assert!(matches!(second_outcomes[2], ContributionOutcome::Rejected(_)), "{second_outcomes:?}");
    assert!(matches!(second_outcomes[3], ContributionOutcome::Created), "{second_outcomes:?}");
    assert!(matches!(second_outcomes[6], ContributionOutcome::Created), "{second_outcomes:?}");
    let (m, grass) = (model(), "grass".to_owned());
    let batched_history = std::thread::scope(|s| s.spawn(|| batched.history(&m, &grass).unwrap()).join().unwrap()).items;
    assert_eq!(format!("{batched_history:?}"), format!("{:?}", again.history(&m, &grass).unwrap().items));
    for kind in ["Created", "Fused", "Rejected", "NewVersion"] {
        assert!(outcomes.iter().any(|o| format!("{o:?}").starts_with(kind)), "the sequence never gave {kind}: {outcomes:?}");
    }
    let read = |f: &(dyn Fn(&EtcdStore) -> String + Sync)| {
        let etcd = etcd.clone();
        std::thread::scope(|s| s.spawn(|| f(&etcd)).join().unwrap())
    };
    assert_eq!(read(&|s| format!("{:?}", s.list(None).unwrap().items)), format!("{:?}", redb.list(None).unwrap().items));
    for terrain in ["grass", "ice", "mud"] {
        let (m, t) = (model(), terrain.to_owned());
        assert_eq!(
            read(&|s| format!("{:?}", s.history(&m, &t).unwrap().items)),
            format!("{:?}", redb.history(&m, &t).unwrap().items),
            "{terrain}"
        );
        assert_eq!(read(&|s| format!("{:?}", s.versions(&m, &t).unwrap())), format!("{:?}", redb.versions(&m, &t).unwrap()), "{terrain}");
    }
    assert_eq!(read(&|s| format!("{:?}", s.history_keys().unwrap())), format!("{:?}", redb.history_keys().unwrap()));
    assert_eq!(read(&|s| s.len().unwrap().to_string()), redb.len().unwrap().to_string());
}

#[test]
fn two_registries_racing_for_one_entry_lose_no_contribution() {
    let dir = tempfile::tempdir().unwrap();
    let nodes = cluster(dir.path(), 1);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (one, two) = (connect(&rt, &nodes, "race/"), connect(&rt, &nodes, "race/"));
    let per_registry: u32 = 40;
    let acks: Vec<Vec<ContributionAck>> = std::thread::scope(|s| {
        [(&one, "a"), (&two, "b")]
            .map(|(store, robot)| {
                s.spawn(move || {
                    (0..per_registry)
                        .map(|i| {
                            store.apply_at(&contribution(robot, "grass", 0.001 * f64::from(i), u64::from(i)), &policy(), 100.0).unwrap()
                        })
                        .collect()
                })
            })
            .map(|h| h.join().unwrap())
            .into_iter()
            .collect()
    });
    let kept = acks.iter().flatten().filter(|a| !matches!(a.outcome, ContributionOutcome::Rejected(_))).count() as u64;
    let history = std::thread::scope(|s| s.spawn(|| one.history(&model(), "grass").unwrap()).join().unwrap());
    assert_eq!(history.items.len(), 2 * per_registry as usize, "every contribution has its record");
    let entry = std::thread::scope(|s| s.spawn(|| two.list(None).unwrap()).join().unwrap()).items.remove(0);
    assert_eq!(entry.revision, kept, "every kept contribution moved the entry once: none was overwritten by the other registry");
}

#[test]
fn a_cluster_that_loses_a_node_mid_load_keeps_every_acknowledged_contribution() {
    a_cluster_keeps_every_acknowledged_contribution(Fault::Kill);
}

/// A node that stops answering without closing its connections (a frozen
/// process): the store must move on to another node by itself, not keep
/// sending it a share of the requests and waiting out each one.
#[test]
fn a_cluster_with_a_node_that_stops_answering_keeps_every_acknowledged_contribution() {
    a_cluster_keeps_every_acknowledged_contribution(Fault::Freeze);
}

#[derive(Debug)]
enum Fault {
    Kill,
    Freeze,
}

fn a_cluster_keeps_every_acknowledged_contribution(fault: Fault) {
    let dir = tempfile::tempdir().unwrap();
    let mut nodes = cluster(dir.path(), 3);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let store = connect(&rt, &nodes, "fault/");
    let mut acknowledged = Vec::new();
    let mut gap = Duration::ZERO;
    let mut killed = None;
    let mut lost: Option<String> = None;
    let start = Instant::now();
    for i in 0..120u64 {
        if i == 40 {
            // The node the store sends its requests to.
            let pinned = store.pinned_endpoint().to_owned();
            let at = endpoints(&nodes).iter().position(|e| *e == pinned).expect("the pinned node is one of the cluster's");
            killed = Some(nodes[at].name.clone());
            lost = Some(pinned);
            match fault {
                Fault::Kill => drop(nodes.remove(at)),
                Fault::Freeze => nodes[at].freeze(),
            }
        }
        let c = contribution(&format!("r{}", i % 4), "grass", 0.001 * i as f64, i);
        let tried = Instant::now();
        let ack = loop {
            let (store, c) = (store.clone(), c.clone());
            let result = std::thread::spawn(move || store.apply_at(&c, &policy(), 100.0)).join().unwrap();
            match result {
                Ok(a) => break a,
                // Until the client has moved to a live node: try again, as an estimator does.
                Err(e) => assert!(tried.elapsed() < Duration::from_secs(30), "no answer for 30 s after losing a node: {e}"),
            }
        };
        gap = gap.max(tried.elapsed());
        acknowledged.push((c, ack));
    }
    // Reads too may meet the dead node until the client has dropped it: again, as an operator's query would be.
    let tried = Instant::now();
    let history = loop {
        match std::thread::scope(|s| s.spawn(|| store.history(&model(), "grass")).join().unwrap()) {
            Ok(h) => break h.items,
            Err(e) => assert!(tried.elapsed() < Duration::from_secs(30), "no history for 30 s after losing a node: {e}"),
        }
    };
    for (c, _) in &acknowledged {
        let copies = history.iter().filter(|r| &r.contribution == c).count();
        assert!(copies >= 1, "acknowledged contribution lost after node {killed:?} died: {c:?}");
    }
    // It moved off the lost node, and says so.
    assert_ne!(Some(store.pinned_endpoint().to_owned()), lost, "still on the lost node");
    assert!(store.take_failovers() >= 1, "no failover counted");
    println!(
        "{} contributions acknowledged in {:.1} s with node {killed:?} ({fault:?}) at the 41st; longest wait for one acknowledgement {:.0} ms",
        acknowledged.len(),
        start.elapsed().as_secs_f64(),
        gap.as_secs_f64() * 1e3
    );
}
