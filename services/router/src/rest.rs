//! A read-only HTTP gateway through the router: `GET /<key expression>`
//! sends that Zenoh query and answers with every reply as JSON,
//! `[{"key": ..., "value": ...}]`. Only what an operator may read is asked
//! (`access::operator_reads`); anything else is 403 and never reaches the
//! fleet, so the port gives no more than an operator certificate does.

use crate::access::operator_reads;
use anyhow::{anyhow, Result};
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use grip_node::{get_raw, Counters};
use grip_proto::Keys;
use serde_json::{json, Value};
use std::sync::Arc;
use std::time::Duration;
use zenoh::key_expr::OwnedKeyExpr;
use zenoh::Session;

#[derive(Clone, Debug)]
pub struct Gateway {
    session: Session,
    readable: Arc<Vec<OwnedKeyExpr>>,
    counters: Counters,
    timeout: Duration,
}

impl Gateway {
    pub fn new(session: Session, keys: &Keys, counters: Counters, timeout: Duration) -> Self {
        // The patterns are built by Keys from checked names: always valid.
        let readable = operator_reads(keys).into_iter().filter_map(|k| OwnedKeyExpr::autocanonize(k).ok()).collect();
        Gateway { session, readable: Arc::new(readable), counters, timeout }
    }

    pub async fn serve(self, listener: tokio::net::TcpListener) -> Result<()> {
        let app = Router::new().route("/{*key}", get(answer)).with_state(self);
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

async fn answer(State(gw): State<Gateway>, Path(key): Path<String>) -> Response {
    gw.counters.incr("rest.requests");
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
