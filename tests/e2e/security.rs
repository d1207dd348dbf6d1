//! The fleet router's security, as deployed: TLS with client certificates
//! from deploy/certs.sh and the access control grip_router::access builds,
//! served by the real grip-router process. Each refused attempt is checked
//! beside an allowed one on the same path, so "nothing arrived" means the
//! router refused it, not that the path was slow.

#![allow(clippy::expect_used)]

use grip_proto::Keys;
use grip_router::tls::{self, Credentials};
use grip_testkit::bins::bin;
use grip_testkit::repo;
use serde_json::{json, Value};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use zenoh::Session;

const FLEET: &str = "sec";

struct Router {
    child: Child,
    port: u16,
    _reserved: crate::ports::ReservedPort,
    dir: tempfile::TempDir,
}

impl Drop for Router {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn certs(dir: &Path, names: &[&str]) {
    let out = Command::new(repo().join("deploy/certs.sh")).arg(dir).args(names).output().expect("run deploy/certs.sh");
    assert!(out.status.success(), "certs.sh: {}", String::from_utf8_lossy(&out.stderr));
}

fn start_router() -> Router {
    let robots = vec!["robot-1".to_owned(), "robot-2".to_owned()];
    let acl = grip_router::access::fleet_router(&Keys::new(FLEET).expect("fleet name"), &robots).expect("acl");
    start_router_as("router", &["router:localhost", "registry", "operator", "robot-1", "robot-2"], acl)
}

/// A grip-router presenting `own`'s certificate, with these certificates
/// made by one CA (and a rogue robot-1 by another) and this access control.
fn start_router_as(own: &str, names: &[&str], acl: Value) -> Router {
    let dir = tempfile::tempdir().expect("tempdir");
    let tls_dir = dir.path().join("tls");
    certs(&tls_dir, names);
    // Same names, another CA: certificates nobody here trusts.
    certs(&dir.path().join("rogue"), &["robot-1"]);
    let reserved = crate::ports::reserve_port();
    let port = reserved.port;
    let config = tls::router(&[format!("tls/127.0.0.1:{port}")], &[], &Credentials::in_dir(&tls_dir, own), acl);
    let file = dir.path().join("router.json5");
    std::fs::write(&file, serde_json::to_string_pretty(&config).expect("json")).expect("write config");
    let log = std::fs::File::create(dir.path().join("router.log")).expect("log");
    let child = Command::new(bin("grip-router"))
        .args(["--fleet", FLEET, "--zenoh-config"])
        .arg(&file)
        .stdin(Stdio::null())
        .stdout(log.try_clone().expect("log"))
        .stderr(log)
        .spawn()
        .expect("start grip-router");
    Router { child, port, _reserved: reserved, dir }
}

impl Router {
    fn client_config(&self, creds: Option<Credentials>, endpoint: &str) -> Value {
        let creds = creds.unwrap_or_else(|| Credentials::in_dir(&self.dir.path().join("tls"), "operator"));
        let mut c = tls::client(&[endpoint.to_owned()], &creds);
        // Fail instead of retrying forever: a refusal must show as an error.
        c["connect"]["timeout_ms"] = json!(3000);
        c["connect"]["exit_on_failure"] = json!(true);
        c
    }

    async fn open(&self, config: Value) -> zenoh::Result<Session> {
        let config = zenoh::Config::from_json5(&config.to_string())?;
        zenoh::open(config).await
    }

    /// A client with `name`'s certificate; waits for the router to be up.
    async fn as_(&self, name: &str) -> Session {
        let creds = Credentials::in_dir(&self.dir.path().join("tls"), name);
        let endpoint = format!("tls/localhost:{}", self.port);
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            match self.open(self.client_config(Some(creds.clone()), &endpoint)).await {
                Ok(s) => return s,
                Err(e) if Instant::now() > until => {
                    let log = std::fs::read_to_string(self.dir.path().join("router.log")).unwrap_or_default();
                    panic!("{name} cannot connect: {e}\nrouter log:\n{log}");
                }
                Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
            }
        }
    }
}

/// Collects what a subscriber receives.
struct Inbox(zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>);

async fn inbox(session: &Session, key: &str) -> Inbox {
    Inbox(session.declare_subscriber(key).await.expect("subscribe"))
}

impl Inbox {
    /// What `item` reads of each sample received until it reads `want` (or
    /// 10 s pass), plus 300 ms for anything that should not have come.
    async fn collect_until(&self, want: &str, item: fn(&zenoh::sample::Sample) -> String) -> Vec<String> {
        let mut got = Vec::new();
        let until = Instant::now() + Duration::from_secs(10);
        while Instant::now() < until && !got.iter().any(|k| k == want) {
            if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(100), self.0.recv_async()).await {
                got.push(item(&s));
            }
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        while let Ok(Some(s)) = self.0.try_recv() {
            got.push(item(&s));
        }
        got
    }

    /// The keys received until `want` arrives.
    async fn until(&self, want: &str) -> Vec<String> {
        self.collect_until(want, |s| s.key_expr().as_str().to_owned()).await
    }

    /// The payloads received until `want` arrives.
    async fn payloads_until(&self, want: &str) -> Vec<String> {
        self.collect_until(want, |s| String::from_utf8_lossy(&s.payload().to_bytes()).into_owned()).await
    }
}

/// The router with an operator, robot-1 and the registry connected.
async fn parties() -> (Router, Session, Session, Session) {
    let router = start_router();
    let operator = router.as_("operator").await;
    let robot1 = router.as_("robot-1").await;
    let registry = router.as_("registry").await;
    (router, operator, robot1, registry)
}

/// Declarations travel to the router and on before puts can match them.
async fn settle() {
    tokio::time::sleep(Duration::from_millis(500)).await;
}

fn key(leaf: &str) -> String {
    format!("grip/{FLEET}/{leaf}")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_without_a_valid_certificate_cannot_connect() {
    let router = start_router();
    let _operator = router.as_("operator").await; // the router is up, and a valid certificate gets in
    let tls_dir = router.dir.path().join("tls");
    let endpoint = format!("tls/localhost:{}", router.port);

    // No client certificate at all: TLS to the right CA, but mTLS wants one.
    let mut no_cert = router.client_config(None, &endpoint);
    let link = &mut no_cert["transport"]["link"]["tls"];
    link["connect_certificate"] = Value::Null;
    link["connect_private_key"] = Value::Null;
    assert!(router.open(no_cert).await.is_err(), "a client without a certificate connected");

    // robot-1's name, signed by another CA.
    let rogue = Credentials { ca: tls_dir.join("ca.pem"), ..Credentials::in_dir(&router.dir.path().join("rogue"), "robot-1") };
    assert!(router.open(router.client_config(Some(rogue), &endpoint)).await.is_err(), "a certificate of another CA connected");

    // Plain TCP to the TLS port.
    let mut plain = router.client_config(None, &format!("tcp/127.0.0.1:{}", router.port));
    plain["transport"] = json!({});
    assert!(router.open(plain).await.is_err(), "plain TCP connected to the TLS listener");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_cannot_publish_another_robots_command_or_write_the_registry() {
    let (_router, operator, robot1, registry) = parties().await;
    let seen = inbox(&operator, &key("**")).await;
    settle().await;

    robot1.put(key("robot-2/cmd"), "{}").await.expect("put");
    robot1.put(key("registry/entry/m/ice"), "{}").await.expect("put");
    robot1.put(key("robot-1/cmd"), "{}").await.expect("put");
    let got = seen.until(&key("robot-1/cmd")).await;
    assert!(got.contains(&key("robot-1/cmd")), "robot-1's own command did not arrive: {got:?}");
    assert!(!got.contains(&key("robot-2/cmd")), "robot-1 published robot-2's command: {got:?}");
    assert!(!got.contains(&key("registry/entry/m/ice")), "robot-1 published a registry entry: {got:?}");

    // Answering registry queries is the registry's alone.
    let fake = robot1.declare_queryable(key("registry/entry/**")).await.expect("queryable");
    let real = registry.declare_queryable(key("registry/entry/**")).await.expect("queryable");
    let serve = |q: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>, who: &'static str| {
        tokio::spawn(async move {
            while let Ok(query) = q.recv_async().await {
                let _ = query.reply(query.key_expr().clone(), who).await;
            }
        })
    };
    let (_a, _b) = (serve(fake, "robot-1"), serve(real, "registry"));
    settle().await;
    let replies = operator.get(key("registry/entry/m/ice")).timeout(Duration::from_secs(2)).await.expect("get");
    let mut from = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            from.push(String::from_utf8_lossy(&s.payload().to_bytes()).into_owned());
        }
    }
    assert_eq!(from, vec!["registry".to_owned()], "who answered a registry query");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_cannot_publish_commands_or_contributions() {
    let (_router, operator, robot1, registry) = parties().await;
    let at_robot = inbox(&robot1, &key("robot-1/**")).await;
    settle().await;

    operator.put(key("robot-1/cmd"), "{}").await.expect("put");
    operator.put(key("robot-1/coeffs"), "{}").await.expect("put");
    operator.put(key("robot-1/goal"), "{}").await.expect("put");
    let got = at_robot.until(&key("robot-1/goal")).await;
    assert!(got.contains(&key("robot-1/goal")), "the operator's goal did not arrive: {got:?}");
    assert!(!got.contains(&key("robot-1/cmd")), "an operator published a command: {got:?}");
    assert!(!got.contains(&key("robot-1/coeffs")), "an operator published coefficients: {got:?}");

    // Contributions are queries to the registry: robots may, as themselves
    // only; operators not, not even through a wildcard that covers the key.
    let contribute = registry.declare_queryable(key("registry/**")).await.expect("queryable");
    settle().await;
    let ask = |s: &Session, k: String| {
        let s = s.clone();
        async move {
            let replies = s.get(k).payload("{}").timeout(Duration::from_millis(800)).await.expect("get");
            while replies.recv_async().await.is_ok() {}
        }
    };
    ask(&operator, key("registry/contribute/robot-1")).await;
    ask(&operator, key("registry/*")).await;
    // A robot contributes only under its own name.
    ask(&robot1, key("registry/contribute/robot-2")).await;
    ask(&robot1, key("registry/contribute/*")).await;
    ask(&robot1, key("registry/contribute/robot-1")).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut asked = Vec::new();
    while let Ok(q) = contribute.try_recv() {
        match q {
            Some(q) => asked.push(q.key_expr().as_str().to_owned()),
            None => break,
        }
    }
    assert_eq!(asked, vec![key("registry/contribute/robot-1")], "the registry was asked by robot-1, as itself, only");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_board_each_service_may_use_only_its_roles_keys() {
    let acl = grip_router::access::onboard_router(&Keys::new(FLEET).expect("fleet name"), "robot-1", None).expect("acl");
    let names = ["robot-1:localhost", "robot-1-plant", "robot-1-ingest", "robot-1-estimator", "robot-1-planner", "robot-2-planner"];
    let router = start_router_as("robot-1", &names, acl);
    let plant = router.as_("robot-1-plant").await;
    let ingest = router.as_("robot-1-ingest").await;
    let estimator = router.as_("robot-1-estimator").await;
    let planner = router.as_("robot-1-planner").await;
    // A valid certificate of the fleet, but another robot's service.
    let stranger = router.as_("robot-2-planner").await;
    let at_plant = inbox(&plant, &key("robot-1/cmd")).await;
    let at_ingest = inbox(&ingest, &key("robot-1/odom")).await;
    let at_estimator = inbox(&estimator, &key("robot-1/transition")).await;
    let at_planner = inbox(&planner, &key("robot-1/coeffs")).await;
    settle().await;

    // Each key from every service that must not write it, then from the one
    // that may. (Not from the receiver itself: a session hears its own puts
    // without the router.)
    for who in [&ingest, &estimator, &stranger] {
        who.put(key("robot-1/cmd"), "forged").await.expect("put");
    }
    planner.put(key("robot-1/cmd"), "planner").await.expect("put");
    let got = at_plant.payloads_until("planner").await;
    assert_eq!(got, ["planner"], "commands the plant received");

    for who in [&estimator, &planner, &stranger] {
        who.put(key("robot-1/odom"), "forged").await.expect("put");
    }
    plant.put(key("robot-1/odom"), "plant").await.expect("put");
    assert_eq!(at_ingest.payloads_until("plant").await, ["plant"], "odometry ingest received");

    for who in [&plant, &planner, &stranger] {
        who.put(key("robot-1/transition"), "forged").await.expect("put");
    }
    ingest.put(key("robot-1/transition"), "ingest").await.expect("put");
    assert_eq!(at_estimator.payloads_until("ingest").await, ["ingest"], "transitions the estimator received");

    for who in [&plant, &ingest, &stranger] {
        who.put(key("robot-1/coeffs"), "forged").await.expect("put");
    }
    estimator.put(key("robot-1/coeffs"), "estimator").await.expect("put");
    assert_eq!(at_planner.payloads_until("estimator").await, ["estimator"], "coefficients the planner received");

    // A service cannot listen beyond its role: the plant subscribing to
    // the coefficients hears nothing while the planner does.
    let eavesdrop = inbox(&plant, &key("robot-1/coeffs")).await;
    settle().await;
    estimator.put(key("robot-1/coeffs"), "again").await.expect("put");
    assert_eq!(at_planner.payloads_until("again").await, ["again"]);
    assert!(eavesdrop.payloads_until("never").await.is_empty(), "the plant heard the coefficients");
}
