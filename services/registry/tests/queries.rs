//! The registry service on a real Zenoh session: session A (listening on a
//! reserved loopback port) runs it, session B (connected to A) queries it.

#![allow(clippy::unwrap_used)]

use grip_proto::msg::{
    Contribution, ContributionAck, ContributionOutcome, ContributionRecord, Health, MatchReply, MatchRequest, RegistryEntry,
};
use grip_proto::{encode, Keys, ModelId, SCHEMA_VERSION};
use grip_registry::{run, RegistryOptions};
use grip_runtime::net::zenoh_config;
use grip_runtime::zenoh::query::ConsolidationMode;
use grip_runtime::zenoh::{self, Session};
use grip_runtime::{get_all, get_one, Counters, NetworkArgs, Role, ServiceContext};
use grip_testkit::{ports, wait::until as wait_until};
use std::collections::BTreeMap;
use std::time::Duration;

const TIMEOUT: Duration = Duration::from_secs(5);

async fn open(args: NetworkArgs, role: Role) -> Session {
    zenoh::open(zenoh_config(&args, role).unwrap()).await.unwrap()
}

fn model() -> ModelId {
    ModelId::from_digest(&[0x5a; 16])
}

fn contribution(robot: &str, terrain: &str, alpha: Vec<f64>) -> Contribution {
    let k = alpha.len();
    let mut covariance = vec![0.0; k * k];
    for i in 0..k {
        covariance[i * k + i] = 0.05;
    }
    Contribution {
        schema_version: SCHEMA_VERSION,
        model_id: model(),
        terrain: terrain.into(),
        robot: robot.into(),
        alpha,
        covariance,
        samples: 40,
        stamp: 1.0,
        fit: None,
    }
}

struct Fleet {
    b: Session,
    keys: Keys,
    counters: Counters,
    _dir: tempfile::TempDir,
    service: tokio::task::JoinHandle<anyhow::Result<()>>,
}

impl Fleet {
    async fn start() -> Fleet {
        Fleet::start_with(|_| {}).await
    }

    async fn start_with(adjust: impl FnOnce(&mut RegistryOptions)) -> Fleet {
        // Held until A listens: after that the port is A's.
        let reserved = ports::reserve_port();
        let endpoint = format!("tcp/127.0.0.1:{}", reserved.port);
        let a = open(NetworkArgs { listen: vec![endpoint.clone()], ..Default::default() }, Role::Listen).await;
        drop(reserved);
        let b = open(NetworkArgs { connect: vec![endpoint], ..Default::default() }, Role::Connect).await;
        let keys = Keys::new("qtest").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut opts = RegistryOptions {
            db: dir.path().join("registry.redb"),
            models: vec![model()],
            etcd_timeout_ms: 5000,
            ..RegistryOptions::default()
        };
        adjust(&mut opts);
        let ctx = ServiceContext::new(a, keys.clone(), "registry-test");
        let counters = ctx.counters.clone();
        let service = tokio::spawn(run(ctx, opts));
        // The health queryable is declared after the registry's four, on the
        // same session: once B hears it, the registry is routed too.
        let health = keys.health("registry", "registry-test").unwrap();
        wait_until(
            || async { get_one::<Health>(&b, &health, None, Duration::from_millis(500)).await.is_ok() },
            TIMEOUT,
            "registry health from B",
        )
        .await;
        Fleet { b, keys, counters, _dir: dir, service }
    }

    /// Sends `payload` on `robot`'s contribute key.
    async fn contribute_as(&self, robot: &str, payload: Option<Vec<u8>>) -> anyhow::Result<ContributionAck> {
        get_one::<ContributionAck>(&self.b, &self.keys.registry_contribute(robot).unwrap(), payload, TIMEOUT).await
    }

    async fn contribute_raw(&self, payload: Option<Vec<u8>>) -> anyhow::Result<ContributionAck> {
        self.contribute_as("robot-a", payload).await
    }

    /// Sends `c` as the robot it names.
    async fn contribute(&self, c: &Contribution) -> ContributionAck {
        self.contribute_as(&c.robot, Some(encode(c))).await.unwrap()
    }

    async fn entry(&self, terrain: &str) -> RegistryEntry {
        get_one(&self.b, &self.keys.registry_entry(&model(), terrain).unwrap(), None, TIMEOUT).await.unwrap()
    }

    /// Records per history key, in arrival order (one reply per record).
    async fn history(&self, selector: &str) -> BTreeMap<String, Vec<ContributionRecord>> {
        let mut out: BTreeMap<String, Vec<ContributionRecord>> = BTreeMap::new();
        for reply in get_all::<ContributionRecord>(&self.b, selector, None, TIMEOUT).await.unwrap() {
            let (key, record) = reply.unwrap();
            out.entry(key).or_default().push(record);
        }
        out
    }
}

fn rejected(ack: &ContributionAck) -> &str {
    match &ack.outcome {
        ContributionOutcome::Rejected(r) => r,
        o => panic!("expected a rejection, got {o:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn contribute_get_list_history_and_match_over_zenoh() {
    let fleet = Fleet::start().await;

    let ack = fleet.contribute(&contribution("robot-a", "ice", vec![1.0, 2.0, 3.0])).await;
    assert_eq!(ack.outcome, ContributionOutcome::Created);
    let ack = fleet.contribute(&contribution("robot-b", "ice", vec![1.1, 2.0, 2.9])).await;
    assert_eq!(ack.outcome, ContributionOutcome::Fused);
    let ice = ack.entry.unwrap();
    assert_eq!((ice.revision, ice.contributors.clone()), (2, vec!["robot-a".to_owned(), "robot-b".to_owned()]));
    assert_eq!(fleet.entry("ice").await, ice);
    assert_eq!(fleet.contribute(&contribution("robot-a", "mud", vec![-1.0, 0.0, 1.0])).await.outcome, ContributionOutcome::Created);

    // Refused before the store: error replies, counted under their reason.
    let mut nan = serde_json::to_value(contribution("robot-c", "ice", vec![1.0, 2.0, 3.0])).unwrap();
    nan["alpha"][0] = serde_json::Value::Null;
    let nan_literal = String::from_utf8(encode(&contribution("robot-c", "ice", vec![1.5, 2.0, 3.0]))).unwrap().replace("1.5", "NaN");
    let mut huge = encode(&contribution("robot-c", "ice", vec![1.0, 2.0, 3.0]));
    huge.extend(std::iter::repeat_n(b' ', (1 << 20) + 1));
    let refused: [(Option<Vec<u8>>, &str); 6] = [
        (Some(b"\xff\x00garbage".to_vec()), "bad_json"),
        (Some(br#"{"robot": 3}"#.to_vec()), "bad_json"),
        (Some(serde_json::to_vec(&nan).unwrap()), "bad_json"),
        (Some(nan_literal.into_bytes()), "bad_json"),
        (Some(huge), "too_large"),
        (None, "missing_payload"),
    ];
    for (payload, reason) in refused {
        let err = fleet.contribute_raw(payload).await.unwrap_err().to_string();
        assert!(err.contains(&format!("{reason}: ")), "expected {reason}, got {err}");
    }
    // Refused by the store: acknowledged rejections, recorded in history.
    let other_model = Contribution { model_id: ModelId::from_digest(&[1; 16]), ..contribution("robot-c", "ice", vec![1.0, 2.0, 3.0]) };
    let checks = [
        (other_model, "unknown_model"),
        (contribution("robot-c", "ice", vec![1.0, 2.0]), "dimension_mismatch"),
        (contribution("robot-c", "ice", vec![9.0, 2.0, 3.0]), "inconsistent"),
        (Contribution { samples: 3, ..contribution("robot-c", "ice", vec![1.0, 2.0, 3.0]) }, "too_few_samples"),
    ];
    for (c, reason) in &checks {
        let ack = fleet.contribute(c).await;
        assert!(rejected(&ack).starts_with(&format!("{reason}: ")), "{:?}", ack.outcome);
    }
    // A robot contributes only as itself: the key names the sender.
    let impostor = encode(&contribution("robot-c", "ice", vec![1.0, 2.0, 3.0]));
    let ack = fleet.contribute_as("robot-a", Some(impostor)).await.unwrap();
    assert!(rejected(&ack).starts_with("wrong_robot: "), "{:?}", ack.outcome);
    assert_eq!(fleet.entry("ice").await, ice, "refusals left the entry as it was");

    let c = &fleet.counters;
    for (name, want) in [
        ("contributions.received", 14),
        ("contributions.created", 2),
        ("contributions.fused", 1),
        ("contributions.rejected.bad_json", 4),
        ("contributions.rejected.too_large", 1),
        ("contributions.rejected.missing_payload", 1),
        ("contributions.rejected.unknown_model", 1),
        ("contributions.rejected.dimension_mismatch", 1),
        ("contributions.rejected.inconsistent", 1),
        ("contributions.rejected.too_few_samples", 1),
        ("contributions.rejected.wrong_robot", 1),
        ("rejected.bad_json", 4),
    ] {
        assert_eq!(c.get(name), want, "{name}");
    }
    let health: Health = get_one(&fleet.b, &fleet.keys.health("registry", "registry-test").unwrap(), None, TIMEOUT).await.unwrap();
    assert_eq!(health.counters.get("contributions.rejected.inconsistent"), Some(&1));

    // List: every entry, and every entry of one model.
    for selector in [fleet.keys.registry_entries(None), fleet.keys.registry_entries(Some(&model()))] {
        let mut listed: Vec<_> =
            get_all::<RegistryEntry>(&fleet.b, &selector, None, TIMEOUT).await.unwrap().into_iter().map(|r| r.unwrap().1).collect();
        listed.sort_by(|x, y| x.terrain.cmp(&y.terrain));
        assert_eq!(listed.iter().map(|e| e.terrain.as_str()).collect::<Vec<_>>(), ["ice", "mud"], "{selector}");
    }
    let none = get_all::<RegistryEntry>(&fleet.b, &fleet.keys.registry_entries(Some(&ModelId::from_digest(&[2; 16]))), None, TIMEOUT).await;
    assert!(none.unwrap().is_empty());

    // History: the ice key holds its two accepted and four refused-by-store
    // contributions, oldest first (decode failures never reach the store).
    let ice_key = fleet.keys.registry_history(&model(), "ice").unwrap();
    let history = fleet.history(&ice_key).await;
    assert_eq!(history.len(), 1);
    let outcomes: Vec<_> = history[&ice_key].iter().map(|r| (r.contribution.robot.as_str(), r.revision_after)).collect();
    assert_eq!(outcomes, [("robot-a", 1), ("robot-b", 2), ("robot-c", 2), ("robot-c", 2), ("robot-c", 2)]);
    let all = fleet.history(&fleet.keys.registry_history_all()).await;
    assert_eq!(all.len(), 3, "ice, mud and the unknown model's ice: {:?}", all.keys().collect::<Vec<_>>());
    assert_eq!(all[&ice_key], history[&ice_key]);
    let records: usize = all.values().map(Vec::len).sum();

    // Match: data generated by ice's alpha ranks ice first.
    let k = 3;
    let phi: Vec<f64> = (0..12 * k).map(|i| ((i * 7 % 11) as f64 - 5.0) / 5.0).collect();
    let y: Vec<f64> = phi.chunks(k).map(|row| row.iter().zip(&ice.alpha).map(|(p, a)| p * a).sum()).collect();
    let request = MatchRequest { schema_version: SCHEMA_VERSION, model_id: model(), robot: "robot-d".into(), k: k as u32, phi, y };
    let reply: MatchReply = get_one(&fleet.b, &fleet.keys.registry_match(), Some(encode(&request)), TIMEOUT).await.unwrap();
    assert_eq!(reply.scores.iter().map(|s| s.terrain.as_str()).collect::<Vec<_>>(), ["ice", "mud"]);
    assert!(reply.scores[0].mse < 1e-20 && reply.scores[1].mse > 1.0, "{:?}", reply.scores);
    assert_eq!(reply.scores[0].revision, 2);
    let narrow = MatchRequest { k: 2, phi: vec![1.0; 24], ..request.clone() };
    let err = get_one::<MatchReply>(&fleet.b, &fleet.keys.registry_match(), Some(encode(&narrow)), TIMEOUT).await.unwrap_err();
    assert!(err.to_string().contains("dimension_mismatch: "), "{err}");
    let err = get_one::<MatchReply>(&fleet.b, &fleet.keys.registry_match(), Some(b"[]".to_vec()), TIMEOUT).await.unwrap_err();
    assert!(err.to_string().contains("bad_json: "), "{err}");

    // Browsing everything reaches the reads only: no error replies from the
    // write queryables, nothing counted as a contribution.
    let received = fleet.counters.get("contributions.received");
    let browse = format!("grip/{}/registry/**", fleet.keys.fleet());
    let replies = fleet.b.get(browse).consolidation(ConsolidationMode::None).timeout(TIMEOUT).await.unwrap();
    let mut n = 0;
    while let Ok(reply) = replies.recv_async().await {
        assert!(reply.result().is_ok(), "error reply while browsing");
        n += 1;
    }
    assert_eq!(n, 2 + records, "two entries and every history record");
    assert_eq!(fleet.counters.get("contributions.received"), received);

    assert!(!fleet.service.is_finished(), "the service is still serving");
    fleet.service.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_over_its_rate_limit_is_refused_before_the_store_and_others_go_on() {
    // A refill of one token in ~3 hours: nothing refills during the test.
    let fleet = Fleet::start_with(|o| {
        o.rate_limit = 1e-4;
        o.rate_burst = 3.0;
    })
    .await;
    let mut outcomes = Vec::new();
    for i in 0..6 {
        let ack = fleet.contribute(&contribution("robot-a", "ice", vec![1.0 + 0.01 * i as f64, 2.0, 3.0])).await;
        outcomes.push(match ack.outcome {
            ContributionOutcome::Rejected(why) => why.split(':').next().unwrap().to_owned(),
            o => format!("{o:?}"),
        });
    }
    assert_eq!(outcomes, ["Created", "Fused", "Fused", "rate_limited", "rate_limited", "rate_limited"]);
    // Garbage on the flooded key is refused by the limit too, unread.
    let ack = fleet.contribute_raw(Some(b"garbage".to_vec())).await.unwrap();
    assert!(rejected(&ack).starts_with("rate_limited: robot robot-a is over its limit"), "{:?}", ack.outcome);
    // Another robot is not limited by the first one's flood.
    let ack = fleet.contribute(&contribution("robot-b", "ice", vec![1.0, 2.0, 3.0])).await;
    assert_eq!(ack.outcome, ContributionOutcome::Fused);
    // Nothing refused by the limit reached the store.
    let ice_key = fleet.keys.registry_history(&model(), "ice").unwrap();
    let robots: Vec<_> = fleet.history(&ice_key).await[&ice_key].iter().map(|r| r.contribution.robot.clone()).collect();
    assert_eq!(robots, ["robot-a", "robot-a", "robot-a", "robot-b"]);
    assert_eq!(fleet.counters.get("contributions.rejected.rate_limited"), 4);
    assert_eq!(fleet.entry("ice").await.revision, 4);
    fleet.service.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn contributions_sent_at_once_are_each_acknowledged_after_a_group_commit() {
    let fleet = Fleet::start().await;
    let n = 96;
    let mut sending = tokio::task::JoinSet::new();
    for i in 0..n {
        let (session, keys) = (fleet.b.clone(), fleet.keys.clone());
        let c = contribution(&format!("robot-{}", i % 8), "ice", vec![1.0 + 0.001 * (i % 5) as f64, 2.0, 3.0]);
        sending.spawn(async move {
            let key = keys.registry_contribute(&c.robot).unwrap();
            get_one::<ContributionAck>(&session, &key, Some(encode(&c)), TIMEOUT).await
        });
    }
    let acks: Vec<ContributionAck> = sending.join_all().await.into_iter().map(|a| a.unwrap()).collect();
    let created = acks.iter().filter(|a| a.outcome == ContributionOutcome::Created).count();
    let fused = acks.iter().filter(|a| a.outcome == ContributionOutcome::Fused).count();
    assert_eq!((created, fused), (1, n - 1), "{:?}", acks.iter().map(|a| &a.outcome).collect::<Vec<_>>());
    // Each acknowledged entry is the state right after its own contribution.
    let mut revisions: Vec<u64> = acks.iter().map(|a| a.entry.as_ref().unwrap().revision).collect();
    revisions.sort();
    assert_eq!(revisions, (1..=n as u64).collect::<Vec<_>>());
    let entry = fleet.entry("ice").await;
    assert_eq!((entry.contributions, entry.revision), (n as u64, n as u64));
    let history = fleet.history(&fleet.keys.registry_history(&model(), "ice").unwrap()).await;
    let records = history.values().next().unwrap();
    assert_eq!(records.len(), n);
    assert!(records.windows(2).all(|w| w[1].revision_after == w[0].revision_after + 1), "history in commit order");
    let commits = fleet.counters.get("store.commits");
    assert!((1..=n as u64).contains(&commits), "{commits} commits for {n} contributions");
    eprintln!("{n} contributions sent at once: {commits} commits");
}
