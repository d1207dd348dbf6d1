//! The Zenoh session every process opens. The embedded default is a peer on
//! loopback with multicast scouting off, so nothing leaves the machine and
//! nothing else needs to be installed; any Zenoh configuration file (router,
//! client mode, TLS) replaces it.

use anyhow::{anyhow, Context, Result};
use clap::Args;
use std::path::PathBuf;
use zenoh::{Config, Session};

/// Where the fleet's own default listener lives (`grip fleet up`), and so
/// where operator commands connect when told nothing else.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Network options every grip process takes.
#[derive(Clone, Debug, Default, Args)]
pub struct NetworkArgs {
    /// A Zenoh configuration file (JSON5): mode, endpoints, TLS... It
    /// replaces the embedded loopback default; --listen/--connect still apply on top.
    #[arg(long, value_name = "FILE", env = "GRIP_ZENOH_CONFIG", global = true)]
    pub zenoh_config: Option<PathBuf>,
    /// Endpoints to listen on, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT", global = true)]
    pub listen: Vec<String>,
    /// Endpoints to connect to (repeatable); a peer keeps retrying one that is down.
    #[arg(long, value_name = "ENDPOINT", global = true)]
    pub connect: Vec<String>,
}

/// What a process does when neither a file nor flags say where to be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Listens on the default endpoint (the local fleet).
    Listen,
    /// Connects to the default endpoint (operator commands, lone services).
    Connect,
}

fn endpoints_json(endpoints: &[String]) -> Result<String> {
    serde_json::to_string(endpoints).context("encoding endpoints")
}

/// Where Zenoh keeps the receive limit of every link.
const RX_LIMIT_KEY: &str = "transport/link/rx/max_message_size";
/// Zenoh's own default for it (1 GiB).
const ZENOH_DEFAULT_RX_LIMIT: usize = 1 << 30;

/// Builds the configuration: the file, or the loopback default for `role`,
/// then the flags on top, then grip's receive limit
/// ([`grip_proto::wire::LINK_RX_LIMIT`]) unless the file chose its own
/// (a router that also carries camera images needs more).
pub fn zenoh_config(args: &NetworkArgs, role: Role) -> Result<Config> {
    let mut config = match &args.zenoh_config {
        Some(path) => Config::from_file(path).map_err(|e| anyhow!("zenoh config {}: {e}", path.display()))?,
        None => {
            let (listen, connect) = match role {
                Role::Listen => (vec![DEFAULT_ENDPOINT.to_owned()], vec![]),
                Role::Connect => (vec![], vec![DEFAULT_ENDPOINT.to_owned()]),
            };
            let json = format!(
                r#"{{ mode: "peer", listen: {{ endpoints: {} }}, connect: {{ endpoints: {} }},
                     scouting: {{ multicast: {{ enabled: false }} }} }}"#,
                endpoints_json(&listen)?,
                endpoints_json(&connect)?
            );
            Config::from_json5(&json).map_err(|e| anyhow!("embedded zenoh config: {e}"))?
        }
    };
    if !args.listen.is_empty() {
        config.insert_json5("listen/endpoints", &endpoints_json(&args.listen)?).map_err(|e| anyhow!("--listen: {e}"))?;
    }
    if !args.connect.is_empty() {
        config.insert_json5("connect/endpoints", &endpoints_json(&args.connect)?).map_err(|e| anyhow!("--connect: {e}"))?;
    }
    if rx_limit(&config) == ZENOH_DEFAULT_RX_LIMIT {
        let limit = grip_proto::wire::LINK_RX_LIMIT.to_string();
        config.insert_json5(RX_LIMIT_KEY, &limit).map_err(|e| anyhow!("setting {RX_LIMIT_KEY}: {e}"))?;
    }
    Ok(config)
}

/// The largest message the configuration lets a link reassemble.
pub fn rx_limit(config: &Config) -> usize {
    config.get_json(RX_LIMIT_KEY).ok().and_then(|v| v.parse().ok()).unwrap_or(ZENOH_DEFAULT_RX_LIMIT)
}

/// Opens a Zenoh session on the configuration [`zenoh_config`] builds.
pub async fn open_session(args: &NetworkArgs, role: Role) -> Result<Session> {
    let config = zenoh_config(args, role)?;
    zenoh::open(config).await.map_err(|e| anyhow!("opening the zenoh session: {e}"))
}

/// A session listening on a free loopback port, and its endpoint, for the
/// processes this one starts to connect to. The port is probed free and
/// then bound by Zenoh (which cannot report a port the OS picked without
/// its unstable API); another process may take it in between, and then the
/// bind fails and a fresh port is tried, up to five times.
pub async fn open_on_loopback() -> Result<(Session, String)> {
    let mut last = None;
    for _ in 0..5 {
        let probe = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free loopback port")?;
        let endpoint = format!("tcp/127.0.0.1:{}", probe.local_addr()?.port());
        drop(probe);
        let args = NetworkArgs { listen: vec![endpoint.clone()], ..NetworkArgs::default() };
        match open_session(&args, Role::Listen).await {
            Ok(session) => return Ok((session, endpoint)),
            Err(e) => last = Some(e),
        }
    }
    Err(last.unwrap_or_else(|| anyhow!("no free port")).context("listening on a free loopback port (5 tries)"))
}
