//! The registry on the bus: four queryables over one [`Backend`] (a redb
//! file by default, or an etcd cluster shared by several registries).
//!
//! The read queryables serve their queries one at a time; the four run
//! concurrently. Store work runs on tokio's blocking pool, and every write
//! is one transaction (redb's, or etcd's compare-and-swap), so the store
//! is never half-updated whatever the interleaving.
//!
//! Contributions are group-committed: the contribute queryable checks and
//! decodes each query as it arrives and queues it, in arrival order, for
//! one committer, which takes everything queued (up to [`MAX_BATCH`]) into
//! one transaction and one fsync ([`Store::apply_batch`]) and answers each
//! query only after that commit. An idle registry commits each
//! contribution alone, as soon as it arrives; under load the batches grow
//! by themselves while the last commit is on disk, with no timer.
//!
//! One file: the four queryables and the committer share one private
//! `Shared` (store, limiter, health) and its `blocking` store calls, and
//! the options are what `run` builds it from; the decisions and the storage
//! themselves are `policy` and `store`.

use crate::fusion::rank;
use crate::limit::{Limiter, RateLimit};
use crate::policy::{Policy, Rejection};
#[cfg(feature = "etcd")]
use crate::store::EtcdStore;
use crate::store::{default_backup_path, Backend, Readable, Store, StoreError};
use anyhow::{anyhow, Context, Result};
use grip_proto::msg::{Contribution, ContributionAck, ContributionOutcome, HealthStatus, MatchReply, MatchRequest, MatchScore};
use grip_proto::{check_name, decode, Keys, Message, ModelId, SCHEMA_VERSION};
use grip_runtime::zenoh::bytes::Encoding;
use grip_runtime::zenoh::handlers::FifoChannelHandler;
use grip_runtime::zenoh::key_expr::KeyExpr;
use grip_runtime::zenoh::query::{Query, Queryable};
use grip_runtime::{reply_json, Counters, HealthSource, RejectLog, ServiceContext};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Command-line options of the registry service.
#[derive(clap::Args, Clone, Debug)]
pub struct RegistryOptions {
    /// Database file, created if missing.
    #[arg(long, value_name = "PATH", default_value = "grip-registry.redb")]
    pub db: PathBuf,
    /// Accept contributions only for this model id (repeatable; none: any model).
    #[arg(long = "model", value_name = "ID", value_parser = parse_model)]
    pub models: Vec<ModelId>,
    /// Chi-square probability of the consistency gate: a contribution whose
    /// Mahalanobis distance to the entry exceeds this quantile is rejected.
    #[arg(long, value_name = "P", default_value_t = 0.999, value_parser = parse_probability)]
    pub gate_probability: f64,
    /// Fewest transitions a contribution must be based on.
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub min_samples: u64,
    /// Contributions that disagree with an entry but agree with each other
    /// and open a new version of the terrain (it changed).
    #[arg(long, value_name = "N", default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    pub version_after: u64,
    /// Seconds within which those contributions must arrive.
    #[arg(long, value_name = "SECONDS", default_value_t = 60.0, value_parser = parse_seconds)]
    pub version_window: f64,
    /// Prior on terrain drift: an unconfirmed entry's variance grows by its
    /// own mean diagonal in this many seconds, until the contributions it
    /// fuses measure the drift.
    #[arg(long, value_name = "SECONDS", default_value_t = 120.0, value_parser = parse_seconds)]
    pub drift_prior_seconds: f64,
    /// History records kept per (model, terrain): the oldest are dropped
    /// beyond this (about 1 KB each).
    #[arg(long, value_name = "N", default_value_t = 20_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub history_keep: u64,
    /// Contributions a second each robot may send, sustained; more are
    /// refused (`rate_limited`) before they are read or stored. An honest
    /// estimator sends one every 3 s per robot.
    #[arg(long, value_name = "PER_SECOND", default_value_t = 2.0)]
    pub rate_limit: f64,
    /// Contributions a robot may send at once: room for an estimator's
    /// whole outbox (256) when it rejoins after a partition.
    #[arg(long, value_name = "N", default_value_t = 300.0)]
    pub rate_burst: f64,
    /// Where to write the backup taken at every start, a snapshot that
    /// `grip registry import` turns back into a database (default:
    /// `<db>.backup.jsonl`).
    #[arg(long, value_name = "PATH", conflicts_with = "no_backup")]
    pub backup: Option<PathBuf>,
    /// Take no backup at start.
    #[arg(long)]
    pub no_backup: bool,
    /// Keep the registry in this etcd cluster instead of --db (repeatable:
    /// any of its nodes, HOST:PORT). Several registry processes may share
    /// one cluster, and the fleet keeps its registry when one of them or a
    /// minority of etcd's nodes is lost (docs/scale.md). No start-up
    /// backup: etcd takes its own (`etcdctl snapshot save`). The nodes
    /// should run with `--grpc-keepalive-min-time 1s`: the registry pings
    /// a node it waits on every second, to find one cut off.
    // Listed in --help only where built with etcd: scripts test for it.
    #[arg(long = "etcd", value_name = "HOST:PORT")]
    #[cfg_attr(not(feature = "etcd"), arg(hide = true))]
    pub etcd: Vec<String>,
    /// Where the registry's keys start in etcd (default `grip/<fleet>/registry/`).
    #[arg(long, value_name = "PREFIX", requires = "etcd")]
    #[cfg_attr(not(feature = "etcd"), arg(hide = true))]
    pub etcd_prefix: Option<String>,
    /// How long to wait for etcd to connect and answer one request (ms);
    /// a node that does not answer in time is left for the next.
    #[arg(long, value_name = "MS", default_value_t = 2000)]
    #[cfg_attr(not(feature = "etcd"), arg(hide = true))]
    pub etcd_timeout_ms: u64,
}

impl Default for RegistryOptions {
    /// A bare `grip-registry`'s options (its database `grip-registry.redb`).
    fn default() -> Self {
        grip_runtime::options::defaults()
    }
}

fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not a positive number of seconds"))
    }
}

fn parse_model(s: &str) -> Result<ModelId, String> {
    ModelId::try_from(s.to_owned()).map_err(|e| e.to_string())
}

fn parse_probability(s: &str) -> Result<f64, String> {
    let p: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if p > 0.0 && p < 1.0 {
        Ok(p)
    } else {
        Err(format!("{p} is outside (0, 1)"))
    }
}

impl RegistryOptions {
    /// The acceptance rules these options set (not yet validated: see
    /// [`Policy::validate`]).
    pub fn policy(&self) -> Policy {
        Policy {
            models: self.models.clone(),
            gate_probability: self.gate_probability,
            min_samples: self.min_samples,
            version_after: self.version_after,
            version_window: self.version_window,
            drift_prior_seconds: self.drift_prior_seconds,
            history_keep: self.history_keep,
        }
    }

    /// The per-robot limit from `--rate-limit` and `--rate-burst` (not yet
    /// validated: see [`RateLimit::validate`]).
    pub fn rate_limit(&self) -> RateLimit {
        RateLimit { per_second: self.rate_limit, burst: self.rate_burst }
    }
}

/// State shared by the queryables and the health reply.
struct Shared {
    store: Arc<Backend>,
    policy: Policy,
    keys: Keys,
    counters: Counters,
    rejects: RejectLog,
    /// The last store failure, until a store call succeeds again.
    store_fault: Mutex<Option<String>>,
    limiter: Mutex<Limiter>,
    /// The limiter's clock.
    started: Instant,
}

impl HealthSource for Shared {
    fn status(&self) -> HealthStatus {
        match &*self.store_fault.lock().unwrap_or_else(|p| p.into_inner()) {
            None => HealthStatus::Ok,
            Some(why) => HealthStatus::Degraded(why.clone()),
        }
    }
    fn counters(&self) -> &Counters {
        &self.counters
    }
}

type Handler = Queryable<FifoChannelHandler<Query>>;

/// Most contributions in one commit (and queued for it): a bound on one
/// transaction's size and on the memory of a flood.
pub const MAX_BATCH: usize = 256;

/// Contributions being acknowledged at once: beyond this the queryable
/// stops taking queries until some are answered.
const MAX_IN_FLIGHT: usize = 4 * MAX_BATCH;

/// A decoded contribution waiting for the committer, and where its
/// acknowledgement (or the store's error) goes.
struct Pending {
    contribution: Contribution,
    done: tokio::sync::oneshot::Sender<Result<ContributionAck, String>>,
}

/// Opens the store and answers registry queries until the session closes.
pub async fn run(ctx: ServiceContext, opts: RegistryOptions) -> Result<()> {
    let policy = opts.policy();
    policy.validate().map_err(|e| anyhow!(e))?;
    let rate_limit = opts.rate_limit();
    rate_limit.validate().map_err(|e| anyhow!(e))?;
    let store = if opts.etcd.is_empty() { open_redb(&opts, &ctx.counters).await? } else { open_etcd(&opts, &ctx.keys).await? };
    let shared = Arc::new(Shared {
        store: Arc::new(store),
        policy,
        keys: ctx.keys.clone(),
        counters: ctx.counters.clone(),
        rejects: RejectLog::new(ctx.counters.clone()),
        store_fault: Mutex::new(None),
        limiter: Mutex::new(Limiter::new(rate_limit)),
        started: Instant::now(),
    });
    // Complete: each registry holds all of the registry's answers, so a
    // query (Zenoh's default target, best matching) goes to one of several
    // registries sharing an etcd cluster, not to every one (which would
    // apply a contribution once per registry).
    let declare = |key: String| {
        let session = ctx.session.clone();
        async move { session.declare_queryable(&key).complete(true).await.map_err(|e| anyhow!("queryable {key}: {e}")) }
    };
    let entries = declare(ctx.keys.registry_entries(None)).await?;
    let history = declare(ctx.keys.registry_history_all()).await?;
    let contribute = declare(ctx.keys.registry_contribute_all()).await?;
    let matching = declare(ctx.keys.registry_match()).await?;
    ctx.spawn_health("registry", shared.clone());
    let (queue, queued) = tokio::sync::mpsc::channel(MAX_BATCH);
    tokio::join!(
        serve(entries, &shared, answer_entries),
        serve(history, &shared, answer_history),
        serve_contributions(contribute, &shared, queue),
        commit(&shared, queued),
        serve(matching, &shared, answer_match),
    );
    Ok(())
}

#[cfg(feature = "etcd")]
async fn open_etcd(opts: &RegistryOptions, keys: &Keys) -> Result<Backend> {
    let (endpoints, timeout) = (opts.etcd.clone(), std::time::Duration::from_millis(opts.etcd_timeout_ms));
    let prefix = opts.etcd_prefix.clone().unwrap_or_else(|| format!("grip/{}/registry/", keys.fleet()));
    Ok(Backend::Etcd(Box::new(connect_etcd(endpoints, prefix, timeout).await?)))
}

#[cfg(not(feature = "etcd"))]
async fn open_etcd(_: &RegistryOptions, _: &Keys) -> Result<Backend> {
    anyhow::bail!(
        "--etcd: this grip-registry was built without etcd (cargo build --release -p grip-registry --features etcd; needs protoc)"
    )
}

#[cfg(feature = "etcd")]
/// Connects to etcd, trying again every second until a quorum answers: its
/// nodes may start after this registry (a compose fleet), and a registry
/// without its store has nothing to serve.
async fn connect_etcd(endpoints: Vec<String>, prefix: String, timeout: std::time::Duration) -> Result<EtcdStore> {
    let mut tries = 0u64;
    loop {
        let (at, connecting) = (endpoints.clone(), prefix.clone());
        // The store blocks: it is only ever called on the blocking pool.
        let connect = move || EtcdStore::connect(&at, &connecting, timeout).and_then(|s| s.len().map(|n| (s, n)));
        match tokio::task::spawn_blocking(connect).await.context("connecting to etcd")? {
            Ok((store, entries)) => {
                tracing::info!(etcd = endpoints.join(","), prefix, entries, "registry store: etcd");
                return Ok(store);
            }
            Err(e) => {
                if tries.is_multiple_of(10) {
                    tracing::warn!("waiting for etcd: {e}");
                }
                tries += 1;
                tokio::time::sleep(std::time::Duration::from_secs(1)).await;
            }
        }
    }
}

/// Opens the redb file (taking the start-up backup unless told not to).
async fn open_redb(opts: &RegistryOptions, counters: &Counters) -> Result<Backend> {
    let path = opts.db.clone();
    let backup = (!opts.no_backup).then(|| opts.backup.clone().unwrap_or_else(|| default_backup_path(&opts.db)));
    let recovery = backup.clone().unwrap_or_else(|| default_backup_path(&opts.db));
    let store =
        tokio::task::spawn_blocking(move || Store::open(&path)).await.context("opening the registry database")?.with_context(|| {
            format!(
                "opening the registry database {} (if the file is damaged, rebuild it from the backup taken at the last start: \
                 `grip registry import --db NEW.redb {}`, then start with --db NEW.redb; see docs/reliability.md)",
                opts.db.display(),
                recovery.display()
            )
        })?;
    let entries = store.len().unwrap_or(0);
    tracing::info!(db = %opts.db.display(), entries, models = opts.models.len(), "registry store open");
    let store = Arc::new(store);
    if let Some(path) = backup {
        let (store, counters) = (store.clone(), counters.clone());
        let taken = tokio::task::spawn_blocking(move || store.backup_to(&path)).await.context("taking the start-up backup")?;
        // A backup that cannot be written is a fault to fix, not a reason to
        // leave the fleet without its registry.
        match taken {
            Ok(b) if b.exported.unreadable.is_empty() => tracing::info!(path = %b.written.display(), "backup: {}", b.exported.counts),
            Ok(b) => {
                for e in &b.exported.unreadable {
                    counters.incr("store.unreadable");
                    tracing::error!("backup skipped: {e}");
                }
                tracing::error!(path = %b.written.display(), "backup incomplete ({} unreadable values): the last complete backup is kept", b.exported.unreadable.len());
            }
            Err(e) => {
                counters.incr("errors.backup");
                tracing::error!("start-up backup failed: {e}");
            }
        }
    }
    let store = Arc::into_inner(store).ok_or_else(|| anyhow!("the registry database is still held by its backup"))?;
    Ok(Backend::Redb(store))
}

/// Takes contribution queries in arrival order: refused ones are answered
/// at once, accepted ones queued for [`commit`], and each is acknowledged
/// on its own task so that the next query is read meanwhile.
async fn serve_contributions(queryable: Handler, shared: &Arc<Shared>, queue: tokio::sync::mpsc::Sender<Pending>) {
    let in_flight = Arc::new(tokio::sync::Semaphore::new(MAX_IN_FLIGHT));
    while let Ok(query) = queryable.recv_async().await {
        let Ok(permit) = in_flight.clone().acquire_owned().await else { return };
        let Some((key, checked)) = check_contribution(shared, &query).await else { continue };
        let shared = shared.clone();
        match checked {
            Ok(contribution) => {
                let (done, answer) = tokio::sync::oneshot::channel();
                if queue.send(Pending { contribution, done }).await.is_err() {
                    return;
                }
                tokio::spawn(async move {
                    let _permit = permit;
                    match answer.await {
                        Ok(Ok(ack)) => acknowledge(&shared, &query, &key, ack).await,
                        Ok(Err(e)) => reply_err(&shared, &query, &format!("store_error: {e}")).await,
                        Err(_) => reply_err(&shared, &query, "store_error: the registry is shutting down").await,
                    }
                });
            }
            Err(refused) => {
                tokio::spawn(async move {
                    let _permit = permit;
                    acknowledge(&shared, &query, &key, refused).await;
                });
            }
        }
    }
}

/// The committer: everything queued, up to [`MAX_BATCH`], in one
/// transaction; each waiting query gets its own outcome after the commit.
async fn commit(shared: &Shared, mut queued: tokio::sync::mpsc::Receiver<Pending>) {
    let mut batch = Vec::with_capacity(MAX_BATCH);
    while queued.recv_many(&mut batch, MAX_BATCH).await > 0 {
        let (contributions, answers): (Vec<Contribution>, Vec<_>) = batch.drain(..).map(|p| (p.contribution, p.done)).unzip();
        let policy = shared.policy.clone();
        shared.counters.incr("store.commits");
        shared.counters.set_gauge("store.last_batch", answers.len() as f64);
        let acks = shared.blocking(move |s| s.apply_batch(&contributions, &policy)).await;
        let results: Vec<Result<ContributionAck, String>> = match acks {
            Ok(acks) => acks.into_iter().map(|a| a.map_err(|e| shared.store_failed(e.to_string()))).collect(),
            Err(e) => vec![Err(e); answers.len()],
        };
        for (done, result) in answers.into_iter().zip(results) {
            // The query may have gone (its client timed out): nothing to answer.
            let _ = done.send(result);
        }
    }
}

async fn serve<F>(queryable: Handler, shared: &Shared, answer: F)
where
    F: AsyncFn(&Shared, &Query),
{
    while let Ok(query) = queryable.recv_async().await {
        answer(shared, &query).await;
    }
}

impl Shared {
    /// The readable values; each unreadable one is counted
    /// (`store.unreadable`) and logged, and the reply goes on without it.
    fn report_unreadable<T>(&self, read: Readable<T>) -> Vec<T> {
        for e in &read.unreadable {
            self.counters.incr("store.unreadable");
            tracing::error!("skipped: {e} (the rest is readable; `grip registry export` saves it, see docs/reliability.md)");
        }
        read.items
    }

    /// Runs store work on the blocking pool and keeps the health status.
    async fn blocking<T, F>(&self, f: F) -> Result<T, String>
    where
        T: Send + 'static,
        F: FnOnce(&Backend) -> Result<T, StoreError> + Send + 'static,
    {
        let store = self.store.clone();
        let started = Instant::now();
        let result = match tokio::task::spawn_blocking(move || f(&store)).await {
            Ok(r) => r.map_err(|e| e.to_string()),
            Err(e) => Err(format!("store task failed: {e}")),
        };
        self.counters.set_gauge("store.last_call_ms", started.elapsed().as_secs_f64() * 1e3);
        #[cfg(feature = "etcd")]
        if let Backend::Etcd(etcd) = &*self.store {
            let moved = etcd.take_failovers();
            if moved > 0 {
                self.counters.add("etcd.failovers", moved);
            }
        }
        let mut fault = self.store_fault.lock().unwrap_or_else(|p| p.into_inner());
        match &result {
            Ok(_) => *fault = None,
            Err(e) => {
                tracing::error!("registry store: {e}");
                self.counters.incr("errors.store");
                *fault = Some(e.clone());
            }
        }
        result
    }

    /// A store failure met inside a call that otherwise succeeded (one
    /// contribution of a committed batch): counted, logged and shown in the
    /// health status as [`Shared::blocking`] does for a failed call.
    fn store_failed(&self, e: String) -> String {
        tracing::error!("registry store: {e}");
        self.counters.incr("errors.store");
        *self.store_fault.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.clone());
        e
    }

    /// Refuses a query: counted, logged at a limited rate, answered with `<reason>: <detail>`.
    async fn refuse(&self, query: &Query, counter: &str, reason: &'static str, detail: &(dyn std::fmt::Display + Sync)) {
        self.counters.incr(&format!("{counter}.{reason}"));
        self.rejects.reject(reason, query.key_expr().as_str(), detail);
        reply_err(self, query, &format!("{reason}: {detail}")).await;
    }

    /// The payload decoded as `M`, or the query refused with the reason.
    async fn payload<M: Message>(&self, query: &Query, counter: &str) -> Option<M> {
        let Some(payload) = query.payload() else {
            self.refuse(query, counter, "missing_payload", &format!("a {} payload is required", M::NAME)).await;
            return None;
        };
        match decode::<M>(&payload.to_bytes()) {
            Ok(m) => Some(m),
            Err(e) => {
                self.refuse(query, counter, e.reason(), &e).await;
                None
            }
        }
    }
}

async fn reply_err(shared: &Shared, query: &Query, text: &str) {
    if let Err(e) = query.reply_err(text.as_bytes().to_vec()).encoding(Encoding::TEXT_PLAIN).await {
        shared.counters.incr("replies.failed");
        tracing::debug!("error reply on {}: {e}", query.key_expr());
    }
}

async fn reply<M: Message>(shared: &Shared, query: &Query, key: &str, msg: &M) {
    if let Err(e) = reply_json(query, key, msg).await {
        shared.counters.incr("replies.failed");
        tracing::debug!("{e:#}");
    }
}

fn intersects(key: &str, query: &Query) -> bool {
    KeyExpr::try_from(key).is_ok_and(|k| k.intersects(query.key_expr()))
}

/// The (model, terrain) a query names exactly, if it names one.
fn exact_parts(keys: &Keys, query: &Query) -> (Option<ModelId>, Option<String>) {
    let Some((model, terrain)) = keys.registry_parts(query.key_expr().as_str()) else { return (None, None) };
    let model = ModelId::try_from(model.to_owned()).ok();
    let terrain = check_name("terrain", terrain).ok().map(|_| terrain.to_owned());
    (model, terrain)
}

/// Every stored entry whose key intersects the query, one reply each.
async fn answer_entries(shared: &Shared, query: &Query) {
    shared.counters.incr("queries.get");
    let (model, _) = exact_parts(&shared.keys, query);
    let entries = match shared.blocking(move |s| s.list(model.as_ref())).await {
        Ok(e) => shared.report_unreadable(e),
        Err(e) => return reply_err(shared, query, &format!("store_error: {e}")).await,
    };
    for entry in entries {
        match shared.keys.registry_entry(&entry.model_id, &entry.terrain) {
            Ok(key) if intersects(&key, query) => reply(shared, query, &key, &entry).await,
            Ok(_) => {}
            Err(e) => tracing::warn!("stored entry with an unusable key: {e}"),
        }
    }
}

/// Each intersecting (model, terrain)'s history, one reply per
/// [`ContributionRecord`](grip_proto::msg::ContributionRecord) on the
/// history key, oldest first. Zenoh's default consolidation keeps only the
/// last reply per key: clients query without it ([`grip_runtime::get_all`] does).
async fn answer_history(shared: &Shared, query: &Query) {
    shared.counters.incr("queries.history");
    let exact = match exact_parts(&shared.keys, query) {
        (Some(m), Some(t)) => Some((m, t)),
        _ => None,
    };
    let keys = shared.keys.clone();
    let found = shared
        .blocking(move |s| {
            let parts = match exact {
                Some(part) => vec![part],
                None => s.history_keys()?,
            };
            let mut found = Vec::new();
            for (model, terrain) in parts {
                // A stored terrain is a checked name, so the key builds.
                let Ok(key) = keys.registry_history(&model, &terrain) else { continue };
                found.push((key, model, terrain));
            }
            Ok(found)
        })
        .await;
    let found = match found {
        Ok(f) => f,
        Err(e) => return reply_err(shared, query, &format!("store_error: {e}")).await,
    };
    for (key, model, terrain) in found.into_iter().filter(|(key, _, _)| intersects(key, query)) {
        let records = match shared.blocking(move |s| s.history(&model, &terrain)).await {
            Ok(r) => shared.report_unreadable(r),
            Err(e) => return reply_err(shared, query, &format!("store_error: {e}")).await,
        };
        for record in &records {
            reply(shared, query, &key, record).await;
        }
    }
}

/// Writes need their exact key: a wildcard query (an operator browsing
/// `grip/<fleet>/registry/**`) must not reach them.
fn addressed(shared: &Shared, query: &Query, key: &str) -> bool {
    let exact = query.key_expr().as_str() == key;
    if !exact {
        shared.counters.incr("queries.ignored_wildcard");
    }
    exact
}

/// A contribution query's key and what to do with it: commit the
/// contribution, or answer with a refusal (rate-limited, or a payload that
/// names another robot than its key). `None`: already answered (a bad
/// payload) or not a write (a wildcard query).
async fn check_contribution(shared: &Shared, query: &Query) -> Option<(String, Result<Contribution, ContributionAck>)> {
    // Only a key that names one robot: a wildcard query is not a write.
    let key = query.key_expr().as_str().to_owned();
    let Some(sender) = shared.keys.contributor_of(&key).map(str::to_owned) else {
        shared.counters.incr("queries.ignored_wildcard");
        return None;
    };
    shared.counters.incr("contributions.received");
    let (allowed, limit) = {
        let mut limiter = shared.limiter.lock().unwrap_or_else(|p| p.into_inner());
        (limiter.allow(&sender, shared.started.elapsed().as_secs_f64()), limiter.limit())
    };
    let refused = |why: Rejection| ContributionAck {
        schema_version: SCHEMA_VERSION,
        outcome: ContributionOutcome::Rejected(why.to_string()),
        entry: None,
    };
    if !allowed {
        // Refused before the payload is read: a flood costs no decoding and no fsync.
        return Some((key, Err(refused(Rejection::RateLimited { robot: sender, per_second: limit.per_second, burst: limit.burst }))));
    }
    let contribution = shared.payload::<Contribution>(query, "contributions.rejected").await?;
    if contribution.robot != sender {
        // Nothing is stored: who sent it is what the key (and so the
        // access control) says, not what the payload claims.
        let why = Rejection::WrongRobot { key: key.clone(), payload: contribution.robot.clone() };
        return Some((key, Err(refused(why))));
    }
    Some((key, Ok(contribution)))
}

/// Counts the outcome and replies with the acknowledgement.
async fn acknowledge(shared: &Shared, query: &Query, key: &str, ack: ContributionAck) {
    match &ack.outcome {
        ContributionOutcome::Created => shared.counters.incr("contributions.created"),
        ContributionOutcome::Fused => shared.counters.incr("contributions.fused"),
        ContributionOutcome::NewVersion => {
            shared.counters.incr("contributions.new_version");
            if let Some(e) = &ack.entry {
                tracing::info!(terrain = e.terrain, version = e.version, contributors = ?e.contributors, "terrain changed: new version");
            }
        }
        ContributionOutcome::Rejected(why) => {
            let label = Rejection::label_of(why).unwrap_or("other");
            shared.counters.incr(&format!("contributions.rejected.{label}"));
            shared.rejects.reject(label, key, why);
        }
    }
    reply(shared, query, key, &ack).await;
}

/// Scores the model's entries on the request's data, best first.
async fn answer_match(shared: &Shared, query: &Query) {
    let key = shared.keys.registry_match();
    if !addressed(shared, query, &key) {
        return;
    }
    shared.counters.incr("queries.match");
    let Some(request) = shared.payload::<MatchRequest>(query, "match.rejected").await else { return };
    let model = request.model_id.clone();
    let entries = match shared.blocking(move |s| s.list(Some(&model))).await {
        Ok(e) => shared.report_unreadable(e),
        Err(e) => return reply_err(shared, query, &format!("store_error: {e}")).await,
    };
    let candidates = entries.iter().map(|e| (e, e.alpha.as_slice()));
    let scores = match rank(&request.phi, &request.y, request.k as usize, candidates) {
        Ok(s) => s,
        Err(e) => return shared.refuse(query, "match.rejected", "dimension_mismatch", &e).await,
    };
    let scores = scores
        .into_iter()
        .map(|(e, mse)| MatchScore { terrain: e.terrain.clone(), revision: e.revision, version: e.version, mse })
        .collect();
    reply(shared, query, &key, &MatchReply { schema_version: SCHEMA_VERSION, scores }).await;
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        opts: RegistryOptions,
    }

    #[test]
    fn the_typed_options_are_the_bare_binarys() {
        let typed = RegistryOptions::default();
        assert_eq!(format!("{typed:?}"), format!("{:?}", Cli::try_parse_from(["grip-registry"]).unwrap().opts));
        assert_eq!((typed.db, typed.gate_probability, typed.min_samples), (PathBuf::from("grip-registry.redb"), 0.999, 10));
    }

    /// `grip fleet up` spawns services on a multi-threaded runtime.
    #[allow(dead_code)]
    fn run_is_send(ctx: ServiceContext, opts: RegistryOptions) {
        fn send<T: Send>(_: &T) {}
        send(&run(ctx, opts));
    }

    #[test]
    fn options_parse_with_defaults_and_refuse_bad_values() {
        let cli = Cli::try_parse_from(["r"]).unwrap();
        assert_eq!(cli.opts.policy(), Policy::default());
        assert_eq!(cli.opts.db, PathBuf::from("grip-registry.redb"));
        let m = ModelId::from_digest(&[3; 16]);
        let cli = Cli::try_parse_from(["r", "--model", m.as_str(), "--gate-probability", "0.99", "--min-samples", "5"]).unwrap();
        assert_eq!(cli.opts.policy(), Policy { models: vec![m], gate_probability: 0.99, min_samples: 5, ..Policy::default() });
        let cli = Cli::try_parse_from(["r", "--version-after", "2", "--version-window", "30", "--drift-prior-seconds", "600"]).unwrap();
        assert_eq!(cli.opts.policy(), Policy { version_after: 2, version_window: 30.0, drift_prior_seconds: 600.0, ..Policy::default() });
        for bad in ["--version-after=0", "--version-window=-1", "--drift-prior-seconds=inf"] {
            let err = Cli::try_parse_from(["r", bad]).err().unwrap().to_string();
            let option = bad.split('=').next().unwrap();
            assert!(err.contains(option), "{err}");
        }
        let err = Cli::try_parse_from(["r", "--gate-probability", "1.5"]).err().unwrap().to_string();
        assert!(err.contains("--gate-probability"), "{err}");
        let err = Cli::try_parse_from(["r", "--model", "XYZ"]).err().unwrap().to_string();
        assert!(err.contains("--model"), "{err}");
    }
}
