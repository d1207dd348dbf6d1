//! The frame every service runs in, as its own process or inside
//! `grip fleet up`: a session, the fleet's keys, counters, a health
//! queryable with a liveliness token, and shutdown on Ctrl-C / SIGTERM.

use crate::counters::Counters;
use crate::net::{open_session, NetworkArgs, Role};
use crate::wire::{serve_health, HealthSource};
use anyhow::{anyhow, Result};
use clap::Args;
use grip_proto::Keys;
use std::future::Future;
use std::sync::Arc;
use zenoh::Session;

/// Options every service process takes.
#[derive(Clone, Debug, Args)]
pub struct CommonArgs {
    /// Fleet name: the second chunk of every key (`grip/<fleet>/...`).
    #[arg(long, default_value = "demo", env = "GRIP_FLEET", global = true)]
    pub fleet: String,
    /// Name of this instance in health and liveliness keys (default: the service name).
    #[arg(long, global = true)]
    pub instance: Option<String>,
    /// Where the Zenoh session connects or listens.
    #[command(flatten)]
    pub net: NetworkArgs,
}

/// What a service gets to run with.
#[derive(Clone, Debug)]
pub struct ServiceContext {
    /// The process's Zenoh session.
    pub session: Session,
    /// The fleet's keys (`grip/<fleet>/...`).
    pub keys: Keys,
    /// The service's counters and gauges (empty from `ServiceContext::new`).
    pub counters: Counters,
    /// Name of this instance in health and liveliness keys.
    pub instance: String,
}

impl ServiceContext {
    /// A context on `session` for the fleet of `keys`, with empty counters.
    pub fn new(session: Session, keys: Keys, instance: impl Into<String>) -> Self {
        ServiceContext { session, keys, counters: Counters::default(), instance: instance.into() }
    }

    /// Serves health for `service` in the background (liveliness token included).
    pub fn spawn_health(&self, service: &'static str, source: Arc<dyn HealthSource>) {
        let (session, keys, instance) = (self.session.clone(), self.keys.clone(), self.instance.clone());
        tokio::spawn(async move {
            if let Err(e) = serve_health(session, keys, service, instance, source).await {
                tracing::error!(service, "health queryable failed: {e:#}");
            }
        });
    }
}

/// Runs one service as a process: tracing, session (a peer that connects to
/// the default endpoint unless told otherwise), then `run` until it ends or
/// a shutdown signal arrives.
pub async fn service_main<F, Fut>(service: &'static str, common: CommonArgs, run: F) -> Result<()>
where
    F: FnOnce(ServiceContext) -> Fut,
    Fut: Future<Output = Result<()>>,
{
    crate::init_tracing();
    crate::exit_on_panic(service, crate::PanicExit::InZenoh);
    let keys = Keys::new(&common.fleet)?;
    let session = open_session(&common.net, Role::Connect).await?;
    let instance = common.instance.clone().unwrap_or_else(|| service.to_owned());
    grip_proto::check_name("instance", &instance)?;
    tracing::info!(service, fleet = common.fleet, instance, zid = %session.zid(), "started");
    let ctx = ServiceContext::new(session.clone(), keys, instance);
    let result = tokio::select! {
        r = run(ctx) => r,
        _ = crate::shutdown_signal() => { tracing::info!(service, "shutting down"); Ok(()) }
    };
    session.close().await.map_err(|e| anyhow!("closing session: {e}"))?;
    result
}

/// A service binary's whole `main`: parses its command line (the
/// [`CommonArgs`] and the service's own options `O`) as the binary `name`
/// with the one-line help `about`, runs `run` on a multi-threaded runtime,
/// and turns its outcome into the exit status (the error's chain on
/// stderr). One definition for the seven binaries, each in its service's
/// crate.
pub fn process_main<O, F, Fut>(name: &'static str, about: &'static str, run: F) -> std::process::ExitCode
where
    O: Args + clap::FromArgMatches,
    F: FnOnce(CommonArgs, O) -> Fut,
    Fut: Future<Output = Result<()>>,
{
    use clap::FromArgMatches as _;
    let command = clap::Command::new(name).version(env!("CARGO_PKG_VERSION"));
    // After the options: each `Args` struct's own doc comment would otherwise
    // become the binary's description.
    let mut command = O::augment_args(CommonArgs::augment_args(command)).about(about).long_about(None);
    let matches = command.clone().get_matches();
    let parsed = CommonArgs::from_arg_matches(&matches).and_then(|common| Ok((common, O::from_arg_matches(&matches)?)));
    let (common, opts) = match parsed {
        Ok(parsed) => parsed,
        Err(e) => e.format(&mut command).exit(),
    };
    let outcome = match tokio::runtime::Runtime::new() {
        Ok(runtime) => runtime.block_on(run(common, opts)),
        Err(e) => Err(anyhow!("starting the async runtime: {e}")),
    };
    match outcome {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
