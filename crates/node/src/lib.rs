//! What every grip service shares: a Zenoh session from configuration,
//! JSON publishing with the encoding set, validated decoding with counted
//! rejections, liveliness tokens, health queries, tracing and shutdown.

pub mod counters;
pub mod net;
pub mod service;
pub mod wire;

pub use counters::{Counters, RejectLog};
pub use net::{open_session, NetworkArgs, Role};
pub use service::{service_main, CommonArgs, ServiceContext};
pub use wire::{get_all, get_one, get_raw, on_robot_messages, put_json, reply_json, serve_health, HealthSource};
pub use zenoh;

use std::time::{SystemTime, UNIX_EPOCH};

/// Seconds since the Unix epoch (stamps of registry records and health).
pub fn unix_now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// Logs to stderr; the level comes from `RUST_LOG` (default `info`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
}

/// Resolves on Ctrl-C or SIGTERM (what `docker stop` sends).
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
