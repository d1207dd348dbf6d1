//! A read-only HTTP gateway through the router: `GET /<key expression>`
//! sends that Zenoh query and answers with every reply as JSON,
//! `[{"key": ..., "value": ...}]`. Only what an operator may read is asked
//! (`access::operator_reads`); anything else is 403 and never reaches the
//! fleet, so the port gives no more than an operator certificate does.
//!
//! `GET /metrics` collects every service's health (`health/**`) and
//! answers it, with what the live view sees of each robot, in the
//! OpenMetrics text format, for Prometheus ([`crate::metrics`]).
//!
//! `POST /grip/<fleet>/<robot>/goal` with a `Goal` message (JSON, as on
//! the wire) publishes it: the one write the gateway passes on, what the
//! operator's certificate may publish (`grip goal`), so the page can send
//! a robot a goal from a click on its map. Any other key is 403.
//!
//! `GET /` is the operators' live fleet page (plain HTML, CSS and
//! JavaScript from `web/`, compiled in; they hold no fleet data, so they
//! are served to anyone), and `GET /events` the server-sent events it
//! reads: a snapshot of [`crate::live::FleetView`], then its updates.
//!
//! With a token ([`Gateway::with_token`]) every request must carry
//! `Authorization: Bearer <token>`, or it is 401 before anything else is
//! looked at; the router requires one on any address but loopback.
//!
//! One file: one axum router over one `Gateway` state, every data handler
//! behind the same token check; about 215 of the lines are tests that serve
//! a real gateway and speak plain HTTP/1.1 to it.

use crate::access::operator_reads;
use crate::live::Live;
use anyhow::{anyhow, Result};
use axum::extract::DefaultBodyLimit;
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use grip_proto::msg::{Goal, Health};
use grip_proto::Keys;
use grip_runtime::{get_raw, Counters};
use serde_json::{json, Value};
use std::convert::Infallible;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::broadcast::error::RecvError;
use zenoh::key_expr::OwnedKeyExpr;
use zenoh::Session;

/// The HTTP gateway: answers operators' reads over one Zenoh session,
/// publishes their goals, and serves the live page and `/metrics`.
#[derive(Clone, Debug)]
pub struct Gateway {
    session: Session,
    keys: Keys,
    readable: Arc<Vec<OwnedKeyExpr>>,
    counters: Counters,
    timeout: Duration,
    token: Option<Arc<str>>,
    /// The fleet as the page shows it; started by [`Gateway::serve`].
    live: Option<Live>,
    pages_open: Arc<AtomicUsize>,
}

/// Shortest token accepted: a guessable one is no authentication.
pub const MIN_TOKEN_LEN: usize = 16;

/// Reads the gateway's token from a file (surrounding whitespace dropped).
pub fn read_token(path: &std::path::Path) -> Result<String> {
    let text = std::fs::read_to_string(path).map_err(|e| anyhow!("--rest-token-file {}: {e}", path.display()))?;
    let token = text.trim();
    if token.len() < MIN_TOKEN_LEN || token.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(anyhow!(
            "--rest-token-file {}: the token must be at least {MIN_TOKEN_LEN} printable characters without spaces (e.g. `openssl rand -hex 32`)",
            path.display()
        ));
    }
    Ok(token.to_owned())
}

/// Equal without an early exit, so the time taken says nothing about how
/// much of a guess was right.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Gateway {
    /// A gateway on `session` for the fleet of `keys`, without a token;
    /// `timeout` is how long each Zenoh query waits for replies, and
    /// `counters` are the router's health counters.
    pub fn new(session: Session, keys: &Keys, counters: Counters, timeout: Duration) -> Self {
        // The patterns are built by Keys from checked names: always valid.
        let readable = operator_reads(keys).into_iter().filter_map(|k| OwnedKeyExpr::autocanonize(k).ok()).collect();
        Gateway {
            session,
            keys: keys.clone(),
            readable: Arc::new(readable),
            counters,
            timeout,
            token: None,
            live: None,
            pages_open: Arc::default(),
        }
    }

    /// Requires `Authorization: Bearer <token>` on every request.
    pub fn with_token(mut self, token: String) -> Self {
        self.token = Some(token.into());
        self
    }

    /// Whether the request carries the token (always, without one).
    fn authorized(&self, headers: &HeaderMap) -> bool {
        let Some(token) = &self.token else { return true };
        let given = headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()).and_then(|v| v.strip_prefix("Bearer "));
        given.is_some_and(|g| same(g.trim().as_bytes(), token.as_bytes()))
    }

    /// Starts the live view, then serves HTTP on `listener`; returns only
    /// on an error (the view's start, or the server's).
    pub async fn serve(mut self, listener: tokio::net::TcpListener) -> Result<()> {
        self.live = Some(Live::start(self.session.clone(), self.keys.clone(), self.counters.clone(), self.timeout).await?);
        let app = Router::new()
            .route("/", get(|| async { page(PAGE_HTML, "text/html; charset=utf-8") }))
            .route("/app.js", get(|| async { page(PAGE_JS, "text/javascript; charset=utf-8") }))
            .route("/style.css", get(|| async { page(PAGE_CSS, "text/css; charset=utf-8") }))
            .route("/events", get(events))
            .route("/metrics", get(metrics))
            .route("/{*key}", get(answer).post(send_goal).layer(DefaultBodyLimit::max(GOAL_BODY_LIMIT)))
            .with_state(self);
        axum::serve(listener, app).await.map_err(|e| anyhow!("HTTP gateway: {e}"))
    }

    /// Whether `key` may be asked: it is a key expression that one of the
    /// readable patterns includes.
    pub fn may_read(&self, key: &str) -> Result<OwnedKeyExpr, (StatusCode, String)> {
        let ke = OwnedKeyExpr::autocanonize(key.to_owned())
            .map_err(|e| (StatusCode::BAD_REQUEST, format!("{key:?} is not a key expression: {e}")))?;
        if self.readable.iter().any(|pattern| pattern.includes(&ke)) {
            Ok(ke)
        } else {
            let allowed: Vec<&str> = self.readable.iter().map(|k| k.as_str()).collect();
            Err((StatusCode::FORBIDDEN, format!("{key} is not readable here (readable: {})", allowed.join(", "))))
        }
    }
}

/// Largest goal body taken (a goal is a few waypoints; `MAX_PAYLOAD`
/// would allow far more than any operator clicks).
const GOAL_BODY_LIMIT: usize = 64 * 1024;

const PAGE_HTML: &str = include_str!("../web/index.html");
const PAGE_JS: &str = include_str!("../web/app.js");
const PAGE_CSS: &str = include_str!("../web/style.css");

fn page(body: &'static str, content_type: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type), (header::CACHE_CONTROL, "no-cache")], body).into_response()
}

/// Counts a page while its event stream is open (the gauge `rest.pages_open`).
struct OpenPage {
    counters: Counters,
    open: Arc<AtomicUsize>,
}

impl OpenPage {
    fn new(gw: &Gateway) -> Self {
        let open = gw.pages_open.fetch_add(1, Ordering::Relaxed) + 1;
        gw.counters.set_gauge("rest.pages_open", open as f64);
        gw.counters.incr("rest.pages");
        OpenPage { counters: gw.counters.clone(), open: gw.pages_open.clone() }
    }
}

impl Drop for OpenPage {
    fn drop(&mut self) {
        let open = self.open.fetch_sub(1, Ordering::Relaxed) - 1;
        self.counters.set_gauge("rest.pages_open", open as f64);
    }
}

/// The page's live feed: a `snapshot` event, then an `update` event a
/// tick with what changed. A page that falls behind gets a new snapshot
/// instead of the updates it missed.
async fn events(State(gw): State<Gateway>, headers: HeaderMap) -> Response {
    if let Some(refused) = refuse_unauthorized(&gw, &headers) {
        return refused;
    }
    let Some(live) = gw.live.clone() else {
        return (StatusCode::SERVICE_UNAVAILABLE, "the live view is not running").into_response();
    };
    let (updates, snapshot) = live.connect();
    let state = (updates, Some(snapshot), live, OpenPage::new(&gw));
    let stream = futures_util::stream::unfold(state, |(mut updates, first, live, open)| async move {
        let event = |kind: &str, data: &str| Ok::<_, Infallible>(Event::default().event(kind).data(data));
        if let Some(snapshot) = first {
            return Some((event("snapshot", &snapshot), (updates, None, live, open)));
        }
        let next = match updates.recv().await {
            Ok(update) => event("update", &update),
            Err(RecvError::Lagged(_)) => event("snapshot", &live.snapshot()),
            Err(RecvError::Closed) => return None,
        };
        Some((next, (updates, None, live, open)))
    });
    Sse::new(stream).keep_alive(KeepAlive::default()).into_response()
}

/// 401 unless the request carries the token (counted either way).
fn refuse_unauthorized(gw: &Gateway, headers: &HeaderMap) -> Option<Response> {
    gw.counters.incr("rest.requests");
    if gw.authorized(headers) {
        return None;
    }
    gw.counters.incr("rest.rejected.unauthorized");
    Some(
        (StatusCode::UNAUTHORIZED, [(header::WWW_AUTHENTICATE, "Bearer")], "a bearer token is required (Authorization: Bearer <token>)")
            .into_response(),
    )
}

/// Every service's counters and gauges for Prometheus. Unreadable replies
/// are left out and counted (`rest.metrics.unreadable`).
async fn metrics(State(gw): State<Gateway>, headers: HeaderMap) -> Response {
    if let Some(refused) = refuse_unauthorized(&gw, &headers) {
        return refused;
    }
    let replies = match grip_runtime::get_all::<Health>(&gw.session, &gw.keys.health_all(), None, gw.timeout).await {
        Ok(replies) => replies,
        Err(e) => {
            gw.counters.incr("rest.failed");
            return (StatusCode::BAD_GATEWAY, format!("{e:#}")).into_response();
        }
    };
    let mut health = Vec::with_capacity(replies.len());
    for reply in replies {
        match reply {
            Ok((_, h)) => health.push(h),
            Err(_) => gw.counters.incr("rest.metrics.unreadable"),
        }
    }
    health.sort_by(|a, b| (&a.service, &a.instance).cmp(&(&b.service, &b.instance)));
    let robots = gw.live.as_ref().map(Live::robot_metrics).unwrap_or_default();
    ([(header::CONTENT_TYPE, crate::metrics::CONTENT_TYPE)], crate::metrics::openmetrics(gw.keys.fleet(), &health, &robots)).into_response()
}

async fn answer(State(gw): State<Gateway>, headers: HeaderMap, Path(key): Path<String>) -> Response {
    if let Some(refused) = refuse_unauthorized(&gw, &headers) {
        return refused;
    }
    let ke = match gw.may_read(&key) {
        Ok(ke) => ke,
        Err((status, why)) => {
            gw.counters.incr(if status == StatusCode::FORBIDDEN { "rest.rejected.forbidden" } else { "rest.rejected.key" });
            return (status, why).into_response();
        }
    };
    match query(&gw, &ke).await {
        Ok(replies) => Json(replies).into_response(),
        Err(e) => {
            gw.counters.incr("rest.failed");
            (StatusCode::BAD_GATEWAY, format!("{e:#}")).into_response()
        }
    }
}

/// Publishes an operator's goal: the key must be a robot's `goal` of this
/// fleet and the body a valid `Goal` for that robot.
async fn send_goal(State(gw): State<Gateway>, headers: HeaderMap, Path(key): Path<String>, body: axum::body::Bytes) -> Response {
    if let Some(refused) = refuse_unauthorized(&gw, &headers) {
        return refused;
    }
    let robot = gw.keys.robot_of(&key).filter(|robot| gw.keys.goal(robot).is_ok_and(|goal| goal == key));
    let Some(robot) = robot else {
        gw.counters.incr("rest.rejected.forbidden");
        let example = gw.keys.goal("ROBOT").unwrap_or_default();
        return (StatusCode::FORBIDDEN, format!("{key} is not writable here: only a robot's goal ({example}) is")).into_response();
    };
    let goal: Goal = match grip_proto::decode(&body) {
        Ok(goal) => goal,
        Err(e) => {
            gw.counters.incr(&format!("rest.rejected.goal_{}", e.reason()));
            return (StatusCode::BAD_REQUEST, format!("not a goal: {e}")).into_response();
        }
    };
    if goal.robot != robot {
        gw.counters.incr("rest.rejected.goal_wrong_robot");
        return (StatusCode::BAD_REQUEST, format!("the goal names robot {:?}, its key {robot:?}", goal.robot)).into_response();
    }
    match grip_runtime::put_json(&gw.session, &key, &goal).await {
        Ok(()) => {
            gw.counters.incr("rest.goals");
            tracing::info!(robot, waypoints = ?goal.waypoints, "goal sent from the gateway");
            (StatusCode::ACCEPTED, Json(json!({ "sent": key, "goal": goal }))).into_response()
        }
        Err(e) => {
            gw.counters.incr("rest.failed");
            (StatusCode::BAD_GATEWAY, format!("{e:#}")).into_response()
        }
    }
}

async fn query(gw: &Gateway, ke: &OwnedKeyExpr) -> Result<Vec<Value>> {
    let replies = get_raw(&gw.session, ke.as_str(), None, gw.timeout).await?;
    Ok(replies
        .into_iter()
        .map(|r| match r {
            Ok((key, bytes)) => {
                let value =
                    serde_json::from_slice::<Value>(&bytes).unwrap_or_else(|_| Value::String(String::from_utf8_lossy(&bytes).into_owned()));
                json!({ "key": key, "value": value })
            }
            Err(e) => json!({ "error": format!("{e:#}") }),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    /// The status code and whole response of one plain HTTP/1.1 GET.
    async fn get(addr: std::net::SocketAddr, path: &str, authorization: Option<&str>) -> (u16, String) {
        request(addr, "GET", path, authorization, b"").await
    }

    /// The same for any method, with a body.
    async fn request(addr: std::net::SocketAddr, method: &str, path: &str, authorization: Option<&str>, body: &[u8]) -> (u16, String) {
        let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
        let auth = authorization.map(|a| format!("Authorization: {a}\r\n")).unwrap_or_default();
        let length = if body.is_empty() { String::new() } else { format!("Content-Length: {}\r\n", body.len()) };
        let request = format!("{method} {path} HTTP/1.1\r\nHost: gateway\r\n{auth}{length}Connection: close\r\n\r\n");
        stream.write_all(request.as_bytes()).await.unwrap();
        stream.write_all(body).await.unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).await.unwrap();
        (response.split_whitespace().nth(1).and_then(|code| code.parse().ok()).unwrap_or(0), response)
    }

    /// A Zenoh session that links to nothing: the gateway and what it asks
    /// live on it.
    async fn lone_session() -> Session {
        let config =
            r#"{ mode: "peer", listen: { endpoints: [] }, connect: { endpoints: [] }, scouting: { multicast: { enabled: false } } }"#;
        zenoh::open(zenoh::Config::from_json5(config).unwrap()).await.unwrap()
    }

    const TOKEN: &str = "0123456789abcdef0123456789abcdef";

    /// A gateway on `session` behind [`TOKEN`], on a port bound here
    /// before serving (the address is ours, no race for a port).
    async fn serve_with_token(
        session: &Session,
        keys: &Keys,
        counters: &Counters,
    ) -> (std::net::SocketAddr, tokio::task::JoinHandle<Result<()>>) {
        let gateway = Gateway::new(session.clone(), keys, counters.clone(), Duration::from_millis(200)).with_token(TOKEN.to_owned());
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        (addr, tokio::spawn(gateway.serve(listener)))
    }

    async fn status(addr: std::net::SocketAddr, path: &str, authorization: Option<&str>) -> u16 {
        get(addr, path, authorization).await.0
    }

    /// `/metrics` answers what the services' health says, in OpenMetrics
    /// text, behind the same token as everything else.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn metrics_are_the_services_counters_behind_the_token() {
        let session = lone_session().await;
        let keys = Keys::new("gw").unwrap();
        // A planner of robot-1 on the same session, with a counter and a gauge.
        let planner = grip_runtime::ServiceContext::new(session.clone(), keys.clone(), "robot-1");
        planner.counters.add("rejected.bad_json", 3);
        planner.counters.set_gauge("iteration_ms.last", 6.5);
        planner.spawn_health("planner", Arc::new(planner.counters.clone()));
        let token = "0123456789abcdef0123456789abcdef";
        let gateway = Gateway::new(session.clone(), &keys, Counters::default(), Duration::from_millis(500)).with_token(token.to_owned());
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let server = tokio::spawn(gateway.serve(listener));
        assert_eq!(status(addr, "/metrics", None).await, 401);
        let labels = r#"{fleet="gw",service="planner",instance="robot-1"}"#;
        // The health queryable is declared in the background: ask until it answers.
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        let body = loop {
            let (code, response) = get(addr, "/metrics", Some(&format!("Bearer {token}"))).await;
            assert_eq!(code, 200, "{response}");
            if response.contains(&format!("grip_rejected_bad_json_total{labels} 3")) {
                break response;
            }
            assert!(std::time::Instant::now() < deadline, "the planner's counters never showed:\n{response}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        assert!(body.contains(crate::metrics::CONTENT_TYPE), "{body}");
        assert!(body.contains(&format!("grip_iteration_ms_last{labels} 6.5")), "{body}");
        assert!(body.contains(&format!("grip_up{labels} 1")), "{body}");
        assert!(body.trim_end().ends_with("# EOF"), "{body}");
        server.abort();
        session.close().await.unwrap();
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn without_the_token_nothing_is_asked_and_with_it_only_operator_reads() {
        let (session, keys, counters, token) = (lone_session().await, Keys::new("gw").unwrap(), Counters::default(), TOKEN);
        let (addr, server) = serve_with_token(&session, &keys, &counters).await;
        let state = "/grip/gw/robot-1/state";
        let bearer = format!("Bearer {token}");
        assert_eq!(status(addr, state, None).await, 401);
        assert_eq!(status(addr, state, Some("Bearer 0123456789abcdef0123456789abcdeX")).await, 401);
        assert_eq!(status(addr, state, Some(&format!("Basic {token}"))).await, 401);
        assert_eq!(status(addr, "/grip/gw/registry/contribute/robot-1", None).await, 401, "authentication comes first");
        assert_eq!(counters.get("rest.rejected.unauthorized"), 4);
        assert_eq!(status(addr, state, Some(&bearer)).await, 200);
        assert_eq!(status(addr, "/grip/gw/registry/contribute/robot-1", Some(&bearer)).await, 403);
        assert_eq!(counters.get("rest.requests"), 6);
        server.abort();
        session.close().await.unwrap();
    }

    /// A goal POSTed with the token reaches the robot's goal key; nothing
    /// else is written, and a bad goal is refused with its reason.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_goal_is_the_one_write_passed_on_and_only_a_valid_one() {
        let (session, keys, counters, token) = (lone_session().await, Keys::new("gw").unwrap(), Counters::default(), TOKEN);
        let (addr, server) = serve_with_token(&session, &keys, &counters).await;
        let goals = session.declare_subscriber(keys.any_robot("goal")).await.unwrap();
        let bearer = format!("Bearer {token}");
        let goal = |robot: &str, x: f64| {
            format!(r#"{{"schema_version":{},"robot":"{robot}","waypoints":[[{x},2.5]],"tolerance":0.5}}"#, grip_proto::SCHEMA_VERSION)
        };
        let post = |path: &'static str, auth: Option<String>, body: String| async move {
            request(addr, "POST", path, auth.as_deref(), body.as_bytes()).await
        };
        let path = "/grip/gw/robot-1/goal";
        assert_eq!(post(path, None, goal("robot-1", 4.0)).await.0, 401);
        assert_eq!(post("/grip/gw/robot-1/cmd", Some(bearer.clone()), goal("robot-1", 4.0)).await.0, 403);
        assert_eq!(post("/grip/gw/registry/contribute/robot-1", Some(bearer.clone()), goal("robot-1", 4.0)).await.0, 403);
        let (code, why) = post(path, Some(bearer.clone()), goal("robot-2", 4.0)).await;
        assert!(code == 400 && why.contains("robot-2"), "{why}");
        let (code, why) = post(path, Some(bearer.clone()), goal("robot-1", 4.0).replace("0.5", "-1")).await;
        assert!(code == 400 && why.contains("tolerance"), "{why}");
        assert_eq!(post(path, Some(bearer.clone()), "{not json".into()).await.0, 400);
        assert!(goals.try_recv().unwrap().is_none(), "a refused goal was published");
        let (code, reply) = post(path, Some(bearer.clone()), goal("robot-1", 4.0)).await;
        assert_eq!(code, 202, "{reply}");
        let sample = tokio::time::timeout(Duration::from_secs(10), goals.recv_async()).await.unwrap().unwrap();
        assert_eq!(sample.key_expr().as_str(), "grip/gw/robot-1/goal");
        let sent: Goal = grip_proto::decode(&sample.payload().to_bytes()).unwrap();
        assert_eq!((sent.robot.as_str(), sent.waypoints.clone()), ("robot-1", vec![[4.0, 2.5]]));
        assert_eq!(counters.get("rest.goals"), 1);
        assert_eq!(counters.get("rest.rejected.goal_wrong_robot"), 1);
        server.abort();
        session.close().await.unwrap();
    }

    /// The page is served to anyone (it holds no data); its event stream
    /// only with the token: a snapshot, then the estimates the fleet
    /// publishes, as updates.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_page_is_static_and_its_event_stream_carries_the_fleet_behind_the_token() {
        use grip_proto::msg::{CoeffEstimate, UpdateOutcome};
        let session = lone_session().await;
        let keys = Keys::new("gw").unwrap();
        let token = "0123456789abcdef0123456789abcdef";
        let gateway = Gateway::new(session.clone(), &keys, Counters::default(), Duration::from_millis(200)).with_token(token.to_owned());
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let server = tokio::spawn(gateway.serve(listener));
        let (code, page) = get(addr, "/", None).await;
        assert_eq!(code, 200, "{page}");
        assert!(page.contains(r#"<script src="app.js""#) && page.contains("text/html"), "{page}");
        assert_eq!(status(addr, "/app.js", None).await, 200);
        assert_eq!(status(addr, "/style.css", None).await, 200);
        assert_eq!(status(addr, "/events", None).await, 401);

        let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
        // HTTP/1.0: the stream comes unchunked and ends with the connection.
        let request = format!("GET /events HTTP/1.0\r\nAuthorization: Bearer {token}\r\n\r\n");
        stream.write_all(request.as_bytes()).await.unwrap();
        let mut seen = String::new();
        let mut buf = vec![0u8; 1 << 16];
        let estimate = CoeffEstimate {
            schema_version: grip_proto::SCHEMA_VERSION,
            robot: "robot-1".into(),
            model_id: grip_proto::ModelId::from_digest(&[3; 16]),
            seq: 42,
            stamp: 1.0,
            terrain: Some("grass".into()),
            alpha: vec![0.25, -1.5],
            covariance: vec![0.01, 0.0, 0.0, 0.04],
            prediction_error: 0.0,
            nis: 1.0,
            outcome: UpdateOutcome::Accepted,
            segment_samples: 42,
            seeded: None,
        };
        let key = keys.coeffs("robot-1").unwrap();
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        while !(seen.contains("event: update") && seen.contains(r#""alpha":[0.25,-1.5]"#)) {
            assert!(std::time::Instant::now() < deadline, "no update with the estimate:\n{seen}");
            if seen.contains("event: snapshot") {
                grip_runtime::put_json(&session, &key, &estimate).await.unwrap();
            }
            if let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(300), stream.read(&mut buf)).await {
                assert!(n > 0, "the stream ended:\n{seen}");
                seen.push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        }
        assert!(seen.starts_with("HTTP/1.0 200") && seen.contains("text/event-stream"), "{seen}");
        assert!(seen.contains(r#""seq":42"#) && seen.contains(r#""trace_p":0.05"#), "{seen}");
        server.abort();
        session.close().await.unwrap();
    }

    #[test]
    fn a_short_or_missing_token_file_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("grip-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("token");
        std::fs::write(&file, "short\n").unwrap();
        assert!(read_token(&file).unwrap_err().to_string().contains("at least 16"));
        std::fs::write(&file, "  0123456789abcdef0123456789abcdef\n").unwrap();
        assert_eq!(read_token(&file).unwrap(), "0123456789abcdef0123456789abcdef");
        let missing = dir.join("missing");
        assert!(read_token(&missing).unwrap_err().to_string().contains("--rest-token-file"));
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(same(b"abc", b"abc") && !same(b"abc", b"abd") && !same(b"abc", b"abcd"));
    }
}
