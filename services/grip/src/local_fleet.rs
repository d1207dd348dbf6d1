//! The fleet's services in this process, over one Zenoh session: what
//! `grip fleet up` and the closed-loop evaluations run. Each service starts
//! from its typed options (`EstimatorOptions::new(model)` and fields set by
//! name), so a renamed option is a compile error here; the registry starts
//! first and the others only once it answers its health query, so no
//! estimator's first question waits out a timeout on a loaded machine.
//!
//! It lives here, above the services, because the service runtime
//! (`grip-runtime`) is below them and cannot name them.

use anyhow::{anyhow, bail, Result};
use grip_proto::Keys;
use grip_runtime::zenoh::Session;
use grip_runtime::{Counters, ServiceContext};
use std::future::Future;
use std::time::{Duration, Instant};
use tokio::task::{JoinError, JoinSet};

/// How long the in-process registry may take to open its database.
const REGISTRY_START: Duration = Duration::from_secs(30);

/// Services of one fleet running as tasks of this process.
#[derive(Debug)]
pub struct LocalFleet {
    session: Session,
    keys: Keys,
    tasks: JoinSet<(&'static str, Result<()>)>,
}

impl LocalFleet {
    /// No services yet, on `session` for the fleet of `keys`.
    pub fn new(session: Session, keys: Keys) -> Self {
        LocalFleet { session, keys, tasks: JoinSet::new() }
    }

    fn context(&self, instance: &str) -> ServiceContext {
        ServiceContext::new(self.session.clone(), self.keys.clone(), instance)
    }

    /// Starts the registry and returns once it answers its health query (it
    /// declares its queryables before its health), or with why it ended.
    pub async fn registry(&mut self, options: grip_registry::RegistryOptions) -> Result<()> {
        let service = grip_registry::run(self.context("registry"), options);
        self.spawn("registry", service);
        let (session, keys) = (self.session.clone(), self.keys.clone());
        tokio::select! {
            ready = registry_ready(&session, &keys) => ready,
            ended = self.ended() => Err(ended),
        }
    }

    /// Starts the estimator (instance `estimator`).
    pub fn estimator(&mut self, options: grip_estimator::EstimatorOptions) {
        let service = grip_estimator::run(self.context("estimator"), options);
        self.spawn("estimator", service);
    }

    /// Starts the MAML adapter (instance `adapter`).
    pub fn adapter(&mut self, options: grip_adapter::AdapterOptions) {
        let service = grip_adapter::run(self.context("adapter"), options);
        self.spawn("adapter", service);
    }

    /// Starts ingest (instance `ingest`).
    pub fn ingest(&mut self, options: grip_ingest::IngestOptions) {
        let service = grip_ingest::run(self.context("ingest"), options);
        self.spawn("ingest", service);
    }

    /// Starts the planner (instance `planner`) and returns its counters,
    /// which the closed-loop evaluations read after the run.
    pub fn planner(&mut self, options: grip_planner::PlannerOptions) -> Counters {
        let context = self.context("planner");
        let counters = context.counters.clone();
        self.spawn("planner", grip_planner::run(context, options));
        counters
    }

    /// Starts the Rust plant (instance `plant`).
    pub fn plant(&mut self, options: grip_plant::PlantOptions) {
        let service = grip_plant::run(self.context("plant"), options);
        self.spawn("plant", service);
    }

    /// Runs any other task of the fleet (the live page's gateway) beside the
    /// services, watched as they are.
    pub fn spawn(&mut self, name: &'static str, service: impl Future<Output = Result<()>> + Send + 'static) {
        self.tasks.spawn(async move { (name, service.await) });
    }

    /// Waits until a service ends (none of them should) and says which and
    /// why; with none running, waits for ever.
    pub async fn ended(&mut self) -> anyhow::Error {
        match self.tasks.join_next().await {
            Some(done) => service_ended(done),
            None => std::future::pending().await,
        }
    }

    /// Why a service has ended, if one has.
    pub fn try_ended(&mut self) -> Option<anyhow::Error> {
        self.tasks.try_join_next().map(service_ended)
    }

    /// Stops every service.
    pub fn abort_all(&mut self) {
        self.tasks.abort_all();
    }
}

/// Why a service of the in-process fleet is no longer running.
fn service_ended(done: Result<(&'static str, Result<()>), JoinError>) -> anyhow::Error {
    match done {
        Ok((name, Ok(()))) => anyhow!("the {name} service stopped"),
        Ok((name, Err(e))) => e.context(format!("the {name} service failed")),
        Err(e) => anyhow!("a service panicked: {e}"),
    }
}

/// Waits until the fleet's registry answers its health query, for at most
/// [`REGISTRY_START`] (polled, not a fixed sleep, which a loaded machine
/// outlasts).
async fn registry_ready(session: &Session, keys: &Keys) -> Result<()> {
    let key = keys.health("registry", "registry")?;
    let started = Instant::now();
    loop {
        if grip_runtime::health_answers(session, &key, Duration::from_millis(250)).await {
            return Ok(());
        }
        if started.elapsed() >= REGISTRY_START {
            bail!("the registry did not answer {key} within {REGISTRY_START:?}");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_runtime::net::{open_session, NetworkArgs, Role};

    async fn loopback_session() -> Session {
        let net = NetworkArgs { listen: vec!["tcp/127.0.0.1:0".into()], ..NetworkArgs::default() };
        open_session(&net, Role::Listen).await.unwrap()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_registry_is_ready_before_the_call_returns_and_a_failed_service_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let session = loopback_session().await;
        let keys = Keys::new("local-fleet-test").unwrap();
        let mut fleet = LocalFleet::new(session.clone(), keys.clone());
        let registry = grip_registry::RegistryOptions { db: dir.path().join("registry.redb"), ..Default::default() };
        fleet.registry(registry).await.unwrap();
        // Ready means answering: one health query, no retry.
        assert!(grip_runtime::health_answers(&session, &keys.health("registry", "registry").unwrap(), Duration::from_secs(5)).await);

        // An estimator whose model is missing fails, and the fleet says which service.
        fleet.estimator(grip_estimator::EstimatorOptions::new(dir.path().join("no-model")));
        let e = format!("{:#}", fleet.ended().await);
        assert!(e.contains("the estimator service failed"), "{e}");
        assert!(fleet.try_ended().is_none(), "the registry still runs");
        fleet.abort_all();
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_registry_that_cannot_start_is_an_error_not_a_wait() {
        let dir = tempfile::tempdir().unwrap();
        let mut fleet = LocalFleet::new(loopback_session().await, Keys::new("local-fleet-test").unwrap());
        // Its database's folder is a file.
        std::fs::write(dir.path().join("file"), b"").unwrap();
        let registry = grip_registry::RegistryOptions { db: dir.path().join("file/registry.redb"), ..Default::default() };
        let e = format!("{:#}", fleet.registry(registry).await.unwrap_err());
        assert!(e.contains("the registry service failed"), "{e}");
    }
}
