//! The fleet's Zenoh router as a grip process: Zenoh in router mode from a
//! configuration file (TLS, access control), the health every service
//! answers, and a read-only HTTP gateway for operators (the live fleet
//! page at `/`, `GET /grip/<fleet>/<robot>/state`, `/metrics`). `access`
//! and `tls` build the configurations the deployment renders (no I/O);
//! `live` keeps the page's view of the fleet (`FleetView`, no I/O) from the
//! gateway's subscriptions.

#![warn(missing_docs)]

pub mod access;
pub mod live;
pub mod metrics;
pub mod rest;
pub mod tls;
mod watchdog;

pub use watchdog::BROKEN_GRAPH_EXIT;

use anyhow::{anyhow, Context, Result};
use clap::Args;
use grip_proto::Keys;
use grip_runtime::{CommonArgs, Role, ServiceContext};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

/// Command-line options of the router process.
#[derive(Clone, Debug, Args)]
pub struct RouterOptions {
    /// Serve the read-only HTTP gateway on this address (e.g. 0.0.0.0:8000):
    /// the operators' live fleet page at /, key queries, /metrics.
    #[arg(long, value_name = "ADDR")]
    pub rest: Option<SocketAddr>,
    /// How long an HTTP GET waits for answers (ms).
    #[arg(long, default_value_t = 2000)]
    pub rest_timeout_ms: u64,
    /// A file holding the gateway's bearer token: every request must send
    /// `Authorization: Bearer <token>`. Required unless --rest is a
    /// loopback address.
    #[arg(long, value_name = "FILE", requires = "rest")]
    pub rest_token_file: Option<std::path::PathBuf>,
    /// Route nothing: serve only the HTTP gateway, as a Zenoh client of
    /// the router --zenoh-config names (its health as service `gateway`).
    /// The deployment runs it so on a network robots do not join.
    #[arg(long, requires = "rest")]
    pub gateway_only: bool,
    /// An on-board router: ask the health of the uplink router of this
    /// instance (`router` in deploy/) once a second, and exit (75, to be
    /// restarted) when a link is open but it has gone unanswered 15 times
    /// in a row: Zenoh's routing graph lost the uplink.
    #[arg(long, value_name = "INSTANCE", conflicts_with = "gateway_only")]
    pub watch_uplink: Option<String>,
}

impl Default for RouterOptions {
    /// A bare `grip-router`'s options: no HTTP gateway.
    fn default() -> Self {
        grip_runtime::options::defaults()
    }
}

/// The gateway's token, or why the gateway may not start: off loopback,
/// a gateway without one would answer anyone on the network.
fn gateway_token(addr: SocketAddr, file: Option<&std::path::Path>) -> Result<Option<String>> {
    match file {
        Some(path) => Ok(Some(rest::read_token(path)?)),
        None if addr.ip().is_loopback() => Ok(None),
        None => Err(anyhow!(
            "--rest {addr} is reachable from the network: give --rest-token-file (operators then send `Authorization: Bearer <token>`), or listen on 127.0.0.1"
        )),
    }
}

/// Runs the router until Ctrl-C / SIGTERM. Without a configuration file
/// it listens on the loopback default, like `grip fleet up`.
pub async fn run_process(common: CommonArgs, opts: RouterOptions) -> Result<()> {
    watchdog::init_tracing();
    grip_runtime::exit_on_panic("grip-router", grip_runtime::PanicExit::Any);
    let keys = Keys::new(&common.fleet)?;
    let token = match opts.rest {
        Some(addr) => gateway_token(addr, opts.rest_token_file.as_deref())?,
        None => None,
    };
    let service = if opts.gateway_only { "gateway" } else { "router" };
    let session = if opts.gateway_only {
        grip_runtime::net::open_session(&common.net, Role::Connect).await?
    } else {
        let mut config = grip_runtime::net::zenoh_config(&common.net, Role::Listen)?;
        config.insert_json5("mode", r#""router""#).map_err(|e| anyhow!("setting router mode: {e}"))?;
        zenoh::open(config).await.map_err(|e| anyhow!("opening the zenoh router: {e}"))?
    };
    let instance = common.instance.clone().unwrap_or_else(|| service.to_owned());
    grip_proto::check_name("instance", &instance)?;
    tracing::info!(fleet = common.fleet, instance, zid = %session.zid(), "{service} started");
    let ctx = ServiceContext::new(session.clone(), keys.clone(), instance);
    ctx.spawn_health(service, Arc::new(ctx.counters.clone()));
    if let Some(uplink) = &opts.watch_uplink {
        tokio::spawn(watchdog::watch_uplink(session.clone(), keys.health("router", uplink)?));
    }
    let rest = async {
        match opts.rest {
            Some(addr) => {
                let listener = tokio::net::TcpListener::bind(addr).await.with_context(|| format!("--rest {addr}"))?;
                tracing::info!(%addr, authenticated = token.is_some(), "HTTP gateway listening");
                let mut gateway =
                    rest::Gateway::new(session.clone(), &keys, ctx.counters.clone(), Duration::from_millis(opts.rest_timeout_ms));
                if let Some(token) = token.clone() {
                    gateway = gateway.with_token(token);
                }
                gateway.serve(listener).await
            }
            None => std::future::pending::<Result<()>>().await,
        }
    };
    let result = tokio::select! {
        r = rest => r,
        _ = grip_runtime::shutdown_signal() => { tracing::info!("router shutting down"); Ok(()) }
    };
    session.close().await.map_err(|e| anyhow!("closing the router: {e}"))?;
    result
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_typed_options_are_the_bare_binarys() {
        let o = RouterOptions::default();
        assert!(o.rest.is_none() && o.rest_token_file.is_none() && !o.gateway_only && o.watch_uplink.is_none());
        assert_eq!(o.rest_timeout_ms, 2000);
    }

    #[test]
    fn a_gateway_off_loopback_needs_a_token() {
        let err = gateway_token("0.0.0.0:8000".parse().unwrap(), None).unwrap_err().to_string();
        assert!(err.contains("--rest-token-file"), "{err}");
        assert!(gateway_token("127.0.0.1:8000".parse().unwrap(), None).unwrap().is_none());
        assert!(gateway_token("[::1]:8000".parse().unwrap(), None).unwrap().is_none());
    }
}
