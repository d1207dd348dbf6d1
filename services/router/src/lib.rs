//! The fleet's Zenoh router as a grip process: Zenoh in router mode from a
//! configuration file (TLS, access control), the health every service
//! answers, and a read-only HTTP gateway (`GET /grip/<fleet>/<robot>/state`)
//! for operators. `access` and `tls` build the configurations the
//! deployment renders; they do no I/O.

pub mod access;
pub mod rest;
pub mod tls;

use anyhow::{anyhow, Context, Result};
use clap::Args;
use grip_node::{CommonArgs, Role, ServiceContext};
use grip_proto::Keys;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

#[derive(Clone, Debug, Args)]
pub struct RouterOptions {
    /// Serve the read-only HTTP gateway on this address (e.g. 0.0.0.0:8000).
    #[arg(long, value_name = "ADDR")]
    pub rest: Option<SocketAddr>,
    /// How long an HTTP GET waits for answers (ms).
    #[arg(long, default_value_t = 2000)]
    pub rest_timeout_ms: u64,
}

/// Runs the router until Ctrl-C / SIGTERM. Without a configuration file
/// it listens on the loopback default, like `grip fleet up`.
pub async fn run_process(common: CommonArgs, opts: RouterOptions) -> Result<()> {
    grip_node::init_tracing();
    let keys = Keys::new(&common.fleet)?;
    let mut config = grip_node::net::zenoh_config(&common.net, Role::Listen)?;
    config.insert_json5("mode", r#""router""#).map_err(|e| anyhow!("setting router mode: {e}"))?;
    let session = zenoh::open(config).await.map_err(|e| anyhow!("opening the zenoh router: {e}"))?;
    let instance = common.instance.clone().unwrap_or_else(|| "router".to_owned());
    grip_proto::check_name("instance", &instance)?;
    tracing::info!(fleet = common.fleet, instance, zid = %session.zid(), "router started");
    let ctx = ServiceContext::new(session.clone(), keys.clone(), instance);
    ctx.spawn_health("router", Arc::new(ctx.counters.clone()));
    let rest = async {
        match opts.rest {
            Some(addr) => {
                let listener = tokio::net::TcpListener::bind(addr).await.with_context(|| format!("--rest {addr}"))?;
                tracing::info!(%addr, "HTTP gateway listening");
                let gateway = rest::Gateway::new(session.clone(), &keys, ctx.counters.clone(), Duration::from_millis(opts.rest_timeout_ms));
                gateway.serve(listener).await
            }
            None => std::future::pending::<Result<()>>().await,
        }
    };
    let result = tokio::select! {
        r = rest => r,
        _ = grip_node::shutdown_signal() => { tracing::info!("router shutting down"); Ok(()) }
    };
    session.close().await.map_err(|e| anyhow!("closing the router: {e}"))?;
    result
}
