//! Zenoh I/O of grip messages: JSON with the encoding set, every received
//! payload decoded and validated, queries with timeouts.

use crate::counters::Counters;
use anyhow::{anyhow, Result};
use grip_proto::msg::{Health, HealthStatus};
use grip_proto::{decode, encode, Keys, Message, SCHEMA_VERSION};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::bytes::Encoding;
use zenoh::query::{ConsolidationMode, Query};
use zenoh::Session;

/// Publishes `msg` on `key` as JSON, with the encoding set to
/// `application/json`.
pub async fn put_json<M: Message>(session: &Session, key: &str, msg: &M) -> Result<()> {
    session.put(key, encode(msg)).encoding(Encoding::APPLICATION_JSON).await.map_err(|e| anyhow!("put {key}: {e}"))
}

/// Answers `query` with `msg` on `key` as JSON, with the encoding set to
/// `application/json`.
pub async fn reply_json<M: Message>(query: &Query, key: &str, msg: &M) -> Result<()> {
    query.reply(key, encode(msg)).encoding(Encoding::APPLICATION_JSON).await.map_err(|e| anyhow!("reply on {key}: {e}"))
}

/// Calls `on` (in Zenoh's callback, so keep it short) with every message
/// published on `leaf` of any robot of the fleet: `Some` when it decodes
/// and names the robot its key names, `None` otherwise (to be counted).
/// Lives until the session closes.
pub async fn on_robot_messages<M: Message + 'static>(
    session: &Session,
    keys: &Keys,
    leaf: &str,
    robot_of: fn(&M) -> &String,
    on: impl Fn(Option<M>) + Send + Sync + 'static,
) -> Result<()> {
    let keys2 = keys.clone();
    session
        .declare_subscriber(keys.any_robot(leaf))
        .callback(move |sample| {
            let from = keys2.robot_of(sample.key_expr().as_str()).map(str::to_owned);
            let msg = decode::<M>(&sample.payload().to_bytes()).ok();
            on(msg.filter(|m| from.as_deref() == Some(robot_of(m).as_str())));
        })
        .background()
        .await
        .map_err(|e| anyhow!("subscribing to {}: {e}", keys.any_robot(leaf)))
}

/// Sends a query (with an optional JSON payload) and returns every reply
/// as (key, payload bytes); error replies are returned as errors.
pub async fn get_raw(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Vec<Result<(String, Vec<u8>)>>> {
    // No consolidation: a history answers with many replies on one key.
    let mut get = session.get(selector).timeout(timeout).consolidation(ConsolidationMode::None);
    if let Some(p) = payload {
        get = get.payload(p).encoding(Encoding::APPLICATION_JSON);
    }
    let replies = get.await.map_err(|e| anyhow!("query {selector}: {e}"))?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        out.push(match reply.result() {
            Ok(sample) => Ok((sample.key_expr().as_str().to_owned(), sample.payload().to_bytes().into_owned())),
            Err(err) => Err(anyhow!("{selector} answered with an error: {}", String::from_utf8_lossy(&err.payload().to_bytes()))),
        });
    }
    Ok(out)
}

/// Whether a health report answers `key` within `timeout` (a service's
/// readiness, a router's reachability).
pub async fn health_answers(session: &Session, key: &str, timeout: Duration) -> bool {
    get_all::<Health>(session, key, None, timeout).await.is_ok_and(|replies| replies.iter().any(Result::is_ok))
}

/// Sends a query (with an optional JSON payload) and decodes every reply;
/// replies that fail to decode are returned as errors, not dropped.
pub async fn get_all<M: Message>(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Vec<Result<(String, M)>>> {
    let replies = get_raw(session, selector, payload, timeout).await?;
    Ok(replies
        .into_iter()
        .map(|r| r.and_then(|(key, bytes)| decode::<M>(&bytes).map(|m| (key.clone(), m)).map_err(|e| anyhow!("reply on {key}: {e}"))))
        .collect())
}

/// Like [`get_all`] but wants exactly one good reply.
pub async fn get_one<M: Message>(session: &Session, selector: &str, payload: Option<Vec<u8>>, timeout: Duration) -> Result<M> {
    let replies = get_all::<M>(session, selector, payload, timeout).await?;
    let mut errors = Vec::new();
    for r in replies {
        match r {
            Ok((_, m)) => return Ok(m),
            Err(e) => errors.push(e.to_string()),
        }
    }
    if errors.is_empty() {
        Err(anyhow!("no answer on {selector} within {:.1} s (is the service running and connected?)", timeout.as_secs_f64()))
    } else {
        Err(anyhow!(errors.join("; ")))
    }
}

/// A service's view of its own health, asked at each health query.
pub trait HealthSource: Send + Sync + 'static {
    /// The status to report; `HealthStatus::Ok` unless the service says otherwise.
    fn status(&self) -> HealthStatus {
        HealthStatus::Ok
    }
    /// The counters and gauges the health reply carries.
    fn counters(&self) -> &Counters;
}

/// A service whose health is its counters alone (status always Ok).
impl HealthSource for Counters {
    fn counters(&self) -> &Counters {
        self
    }
}

/// Answers `grip/<fleet>/health/<service>/<instance>` until the session closes,
/// and holds the liveliness token `grip/<fleet>/alive/<service>/<instance>`.
pub async fn serve_health(
    session: Session,
    keys: Keys,
    service: &'static str,
    instance: String,
    source: Arc<dyn HealthSource>,
) -> Result<()> {
    let key = keys.health(service, &instance)?;
    let alive = keys.alive(service, &instance)?;
    let _token = session.liveliness().declare_token(&alive).await.map_err(|e| anyhow!("liveliness {alive}: {e}"))?;
    let queryable = session.declare_queryable(&key).await.map_err(|e| anyhow!("queryable {key}: {e}"))?;
    let started = Instant::now();
    while let Ok(query) = queryable.recv_async().await {
        let counters = source.counters();
        let health = Health {
            schema_version: SCHEMA_VERSION,
            service: service.to_owned(),
            instance: instance.clone(),
            uptime_s: started.elapsed().as_secs_f64(),
            status: source.status(),
            counters: counters.counters(),
            gauges: counters.gauges(),
        };
        if let Err(e) = reply_json(&query, &key, &health).await {
            tracing::debug!("health reply: {e}");
        }
    }
    Ok(())
}
