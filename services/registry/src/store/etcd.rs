//! The registry's state in etcd, so that it survives losing a machine:
//! several stateless registry processes serve one fleet over one 3- or
//! 5-node etcd cluster, and any of them (or a minority of etcd's nodes) may
//! die. The same decision ([`super::apply_one`]) runs over etcd's keys:
//!
//! ```text
//! <prefix>entries/<model>/<terrain>              RegistryEntry JSON (current version)
//! <prefix>forming/<model>/<terrain>              RegistryEntry JSON (evidence of the next)
//! <prefix>reports/<model>/<terrain>/<slot>       EntryReports JSON (0 current, 1 forming)
//! <prefix>versions/<model>/<terrain>/<version>   RegistryEntry JSON (retired versions)
//! <prefix>history/<model>/<terrain>/<seq>        ContributionRecord JSON
//! ```
//!
//! (numbers zero-padded to 20 digits, so key order is number order; model
//! ids and terrain names hold no `/`). A contribution reads its entry's
//! keys at one revision, decides, and commits every write in one etcd
//! transaction that holds only if none of the keys it read changed since
//! (compare-and-swap on each key's `mod_revision`) and its history number
//! is still free; otherwise another registry got there first and it reads
//! and decides again. etcd acknowledges a transaction once a quorum has it
//! in its fsynced log, so an acknowledged contribution survives losing a
//! minority of the cluster.
//!
//! The model width read for a new terrain is not part of the compare (two
//! registries creating different terrains of one model at once with
//! different widths could both succeed; a contribution's width is checked
//! against its own model's manifest elsewhere). Within one registry's
//! batch, entries that exist are committed in parallel and new terrains
//! after them, one at a time, so a batch decides as it would one by one.
//!
//! One file: one backend, `EtcdStore` (node pinning and failover) and the
//! `EtcdTxn` through which `apply_one` reads and writes it, whose requests
//! all go to the node pinned when it began; its tests need a live etcd
//! cluster and are in `tests/etcd.rs`.

use super::{apply_one, entry_key, parse, split_key, EntryTxn, Readable, Result, StoreError};
use crate::policy::Policy;
use etcd_client::{Client, Compare, CompareOp, GetOptions, KeyValue, SortOrder, SortTarget, Txn, TxnOp};
use grip_proto::msg::{Contribution, ContributionAck, ContributionRecord, EntryReports, RegistryEntry};
use grip_proto::ModelId;
use std::collections::{BTreeMap, HashMap};
use std::future::Future;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::runtime::Handle;

/// How often one contribution is decided again after losing a race to
/// another registry before it fails (with `store_error`; the estimator
/// keeps it and sends it again).
const MAX_ATTEMPTS: u32 = 32;

/// Most contributions in one etcd transaction: each writes its history
/// record (and may drop one old one) beside the entry's few keys, and etcd
/// takes at most 128 operations a transaction by default.
const PER_TRANSACTION: usize = 32;

/// How often the client pings an etcd node it waits on, and how long it
/// waits for the answer before it takes the node for gone. etcd refuses
/// pings more often than its `--grpc-keepalive-min-time` (default 5 s),
/// so its nodes run with `--grpc-keepalive-min-time 1s` (as
/// `grip deploy render --etcd` renders them).
const KEEP_ALIVE_INTERVAL: Duration = Duration::from_secs(1);
const KEEP_ALIVE_TIMEOUT: Duration = Duration::from_secs(1);

/// Most entries of one batch committed at once (one thread each): their
/// keys are disjoint, so their transactions cannot conflict, and a batch's
/// wait is then its slowest entry's round trips, not their sum.
const PARALLEL_ENTRIES: usize = 8;

/// A connection to an etcd cluster holding one fleet's registry.
/// `Send + Sync`; its blocking methods run the client on the runtime it
/// was opened in and must be called from a blocking thread (tokio's
/// `spawn_blocking`, or outside any runtime), as redb's are.
///
/// One client per node, and every request goes to one of them, the pinned
/// node, until a request to it fails; then the next node is pinned. A
/// balanced client over all nodes keeps sending a share of its requests to
/// a node that holds its connections open and answers nothing (a frozen
/// process), each waiting out the timeout; pinned, that costs one request.
#[derive(Clone)]
pub struct EtcdStore {
    nodes: Vec<(String, Client)>,
    pinned: Arc<AtomicUsize>,
    /// Moves to the next node not yet reported ([`EtcdStore::take_failovers`]).
    failovers: Arc<AtomicU64>,
    prefix: String,
    runtime: Handle,
}

impl std::fmt::Debug for EtcdStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EtcdStore").field("prefix", &self.prefix).finish_non_exhaustive()
    }
}

fn etcd(what: &str, e: etcd_client::Error) -> StoreError {
    StoreError::Remote { what: what.to_owned(), source: Box::new(e) }
}

fn number(n: u64) -> String {
    format!("{n:020}")
}

impl EtcdStore {
    /// Connects to the cluster at `endpoints` (`host:port`, any of its
    /// nodes), keeping every key under `prefix`. Needs a tokio runtime to
    /// be current (it stays the client's); fails if no node answers within
    /// `timeout`.
    pub fn connect(endpoints: &[String], prefix: &str, timeout: Duration) -> Result<EtcdStore> {
        let runtime = Handle::try_current().map_err(|e| StoreError::Io {
            what: "the etcd client needs a tokio runtime".into(),
            source: std::io::Error::other(e.to_string()),
        })?;
        // HTTP/2 pings, while requests are out, find a node cut off the
        // network (its connection stays open, nothing comes back) before
        // `timeout`: the request fails and the next node is pinned.
        let options = etcd_client::ConnectOptions::new()
            .with_connect_timeout(timeout)
            .with_timeout(timeout)
            .with_keep_alive(KEEP_ALIVE_INTERVAL, KEEP_ALIVE_TIMEOUT)
            .with_keep_alive_while_idle(false);
        if endpoints.is_empty() {
            return Err(StoreError::Failed("no etcd endpoint given".into()));
        }
        let mut nodes = Vec::with_capacity(endpoints.len());
        for endpoint in endpoints {
            let connect = Client::connect([endpoint.as_str()], Some(options.clone()));
            let client = runtime.block_on(connect).map_err(|e| etcd(&format!("connecting to etcd at {endpoint}"), e))?;
            nodes.push((endpoint.clone(), client));
        }
        let store = EtcdStore {
            nodes,
            pinned: Arc::new(AtomicUsize::new(0)),
            failovers: Arc::new(AtomicU64::new(0)),
            prefix: prefix.to_owned(),
            runtime,
        };
        // A cluster that accepted the connection but has no quorum answers
        // nothing: find out now, from the first node that answers.
        let mut last = None;
        for _ in 0..store.nodes.len() {
            match store.len() {
                Ok(_) => return Ok(store),
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or_else(|| StoreError::Failed("no etcd node answered".into())))
    }

    /// The node (`host:port`) requests go to now.
    pub fn pinned_endpoint(&self) -> &str {
        &self.nodes[self.pinned().0].0
    }

    /// How often the store moved to the next node since the last call
    /// (the registry counts them: `etcd.failovers`).
    pub fn take_failovers(&self) -> u64 {
        self.failovers.swap(0, Ordering::Relaxed)
    }

    /// The pinned node: its index and client.
    fn pinned(&self) -> (usize, &Client) {
        let i = self.pinned.load(Ordering::Relaxed) % self.nodes.len();
        (i, &self.nodes[i].1)
    }

    /// A request to node `i` failed: pin the next one (unless another
    /// thread has moved on already).
    fn fail_over(&self, i: usize) {
        let next = (i + 1) % self.nodes.len();
        if next != i && self.pinned.compare_exchange(i, next, Ordering::Relaxed, Ordering::Relaxed).is_ok() {
            self.failovers.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(from = self.nodes[i].0, to = self.nodes[next].0, "etcd node did not answer: moving to the next");
        }
    }

    /// One request to the pinned node; on failure the next node is pinned.
    fn request<T, Fut>(&self, what: &str, f: impl FnOnce(Client) -> Fut) -> Result<T>
    where
        Fut: Future<Output = std::result::Result<T, etcd_client::Error>>,
    {
        let (i, client) = self.pinned();
        self.request_on(i, client, what, f)
    }

    /// One request to node `i` (its `client`); on failure the next node is pinned.
    fn request_on<T, Fut>(&self, i: usize, client: &Client, what: &str, f: impl FnOnce(Client) -> Fut) -> Result<T>
    where
        Fut: Future<Output = std::result::Result<T, etcd_client::Error>>,
    {
        self.run(f(client.clone())).map_err(|e| {
            self.fail_over(i);
            etcd(what, e)
        })
    }

    fn key(&self, table: &str, rest: &str) -> String {
        format!("{}{table}/{rest}", self.prefix)
    }

    fn run<T>(&self, f: impl Future<Output = T>) -> T {
        // From a thread that may block (see the type's comment).
        self.runtime.block_on(f)
    }

    fn range(&self, what: &str, prefix: String, options: GetOptions) -> Result<Vec<KeyValue>> {
        let response = self.request(what, |c| async move { c.kv_client().get(prefix, Some(options.with_prefix())).await })?;
        Ok(response.kvs().to_vec())
    }

    fn one(&self, what: &str, key: String) -> Result<Option<Vec<u8>>> {
        let response = self.request(what, |c| async move { c.kv_client().get(key, None).await })?;
        Ok(response.kvs().first().map(|kv| kv.value().to_vec()))
    }

    /// Decides about `c` and commits the outcome ([`super::Store::apply_at`]),
    /// again from a fresh read each time another registry changed the
    /// entry first.
    pub fn apply_at(&self, c: &Contribution, policy: &Policy, now: f64) -> Result<ContributionAck> {
        let mut results = self.apply_to_one_entry(&[c], policy, now, false).unwrap_or_default();
        results.pop().unwrap_or_else(|| Err(StoreError::Failed("no result".into())))
    }

    /// Group commit on etcd: the contributions to one entry, in order, go
    /// into one transaction of up to [`PER_TRANSACTION`] (each decided
    /// over what the ones before it wrote). Entries that exist are
    /// committed at once, up to [`PARALLEL_ENTRIES`]; a group that would
    /// create a terrain goes after them, one after another in the order
    /// they first appear, because a new terrain's width is checked against
    /// the model's other entries, which an earlier group may create. Each
    /// result is as [`EtcdStore::apply_at`]'s would be in the batch's order.
    pub fn apply_batch_at(&self, batch: &[Contribution], policy: &Policy, now: f64) -> Vec<Result<ContributionAck>> {
        let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
        for (i, c) in batch.iter().enumerate() {
            let key = entry_key(&c.model_id, &c.terrain);
            match groups.iter_mut().find(|(k, _)| *k == key) {
                Some((_, members)) => members.push(i),
                None => groups.push((key, vec![i])),
            }
        }
        let mut out: Vec<Option<Result<ContributionAck>>> = batch.iter().map(|_| None).collect();
        let members_of = |members: &[usize]| -> Vec<&Contribution> { members.iter().map(|&i| &batch[i]).collect() };
        let mut creating = Vec::new();
        for wave in groups.chunks(PARALLEL_ENTRIES) {
            let results: Vec<Option<Vec<Result<ContributionAck>>>> = if let [(_, members)] = wave {
                vec![self.apply_to_one_entry(&members_of(members), policy, now, true)]
            } else {
                std::thread::scope(|scope| {
                    let running: Vec<_> = wave
                        .iter()
                        .map(|(_, members)| scope.spawn(move || self.apply_to_one_entry(&members_of(members), policy, now, true)))
                        .collect();
                    // A thread that panicked leaves its members without a result: failed, below.
                    running.into_iter().map(|t| t.join().unwrap_or_else(|_| Some(Vec::new()))).collect()
                })
            };
            for ((_, members), result) in wave.iter().zip(results) {
                match result {
                    Some(results) => members.iter().zip(results).for_each(|(&i, r)| out[i] = Some(r)),
                    None => creating.push(members),
                }
            }
        }
        for members in creating {
            let results = self.apply_to_one_entry(&members_of(members), policy, now, false).unwrap_or_default();
            members.iter().zip(results).for_each(|(&i, r)| out[i] = Some(r));
        }
        out.into_iter().map(|r| r.unwrap_or_else(|| Err(StoreError::Failed("no result".into())))).collect()
    }

    /// Contributions to one entry, committed [`PER_TRANSACTION`] at a time;
    /// `None`, with nothing committed, where `defer_creating` and the first
    /// transaction would read the model's width (the entry does not exist).
    fn apply_to_one_entry(
        &self,
        contributions: &[&Contribution],
        policy: &Policy,
        now: f64,
        defer_creating: bool,
    ) -> Option<Vec<Result<ContributionAck>>> {
        let mut out = Vec::with_capacity(contributions.len());
        for (n, chunk) in contributions.chunks(PER_TRANSACTION).enumerate() {
            // After a first commit the entry exists (a chunk that creates
            // nothing read the width, and was deferred).
            out.extend(self.commit_chunk(chunk, policy, now, defer_creating && n == 0)?);
        }
        Some(out)
    }

    fn commit_chunk(
        &self,
        chunk: &[&Contribution],
        policy: &Policy,
        now: f64,
        defer_creating: bool,
    ) -> Option<Vec<Result<ContributionAck>>> {
        let all_fail = |why: String| Some(chunk.iter().map(|_| Err(StoreError::Failed(why.clone()))).collect());
        let mut unanswered_reads = 0;
        'attempts: for _ in 0..MAX_ATTEMPTS {
            let mut txn = EtcdTxn::new(self);
            let mut results = Vec::with_capacity(chunk.len());
            for c in chunk {
                match apply_one(&mut txn, c, policy, now) {
                    // A read failed (nothing is written before the commit):
                    // again on the next node, once per node at most.
                    Err(StoreError::Remote { .. }) if unanswered_reads + 1 < self.nodes.len() => {
                        unanswered_reads += 1;
                        continue 'attempts;
                    }
                    Err(e @ StoreError::Remote { .. }) => return all_fail(e.to_string()),
                    other => results.push(other),
                }
            }
            if defer_creating && txn.read_width {
                return None;
            }
            let commit = Txn::new().when(std::mem::take(&mut txn.compares)).and_then(txn.ops());
            // Not tried again on another node when it fails: it may have
            // been committed (the estimator sends the contribution again,
            // and its report replaces itself in the entry).
            match txn.request("committing contributions", |c| async move { c.kv_client().txn(commit).await }) {
                Ok(response) if response.succeeded() => return Some(results),
                Ok(_) => continue,
                Err(e) => return all_fail(e.to_string()),
            }
        }
        Some(chunk.iter().map(|c| Err(StoreError::Contended { key: entry_key(&c.model_id, &c.terrain), attempts: MAX_ATTEMPTS })).collect())
    }

    /// The current version of one (model, terrain), if it has an entry.
    pub fn get(&self, model: &ModelId, terrain: &str) -> Result<Option<RegistryEntry>> {
        let key = entry_key(model, terrain);
        self.one("reading an entry", self.key("entries", &key))?.map(|v| parse(&key, &v)).transpose()
    }

    /// The evidence of a next version gathered so far, if any.
    pub fn forming(&self, model: &ModelId, terrain: &str) -> Result<Option<RegistryEntry>> {
        let key = entry_key(model, terrain);
        self.one("reading a forming version", self.key("forming", &key))?.map(|v| parse(&format!("{key} (forming)"), &v)).transpose()
    }

    /// The reports behind the current version of one (model, terrain) or,
    /// with `forming`, behind the evidence of the next one.
    pub fn reports(&self, model: &ModelId, terrain: &str, forming: bool) -> Result<Option<EntryReports>> {
        let key = entry_key(model, terrain);
        let slot = super::reports_slot(forming);
        self.one("reading reports", self.key("reports", &format!("{key}/{slot}")))?
            .map(|v| parse(&format!("{key} (reports)"), &v))
            .transpose()
    }

    /// Every entry, or every entry of one model, in key order; an
    /// unreadable one is skipped and reported.
    pub fn list(&self, model: Option<&ModelId>) -> Result<Readable<RegistryEntry>> {
        let prefix = self.key("entries", &model.map(|m| format!("{m}/")).unwrap_or_default());
        let mut out = Readable::default();
        for kv in self.range("listing entries", prefix, GetOptions::new())? {
            let key = String::from_utf8_lossy(kv.key()).trim_start_matches(&self.key("entries", "")).to_owned();
            out.take(parse(&key, kv.value()));
        }
        Ok(out)
    }

    /// Every version of one (model, terrain), oldest first.
    pub fn versions(&self, model: &ModelId, terrain: &str) -> Result<Vec<RegistryEntry>> {
        let key = entry_key(model, terrain);
        let mut out = Vec::new();
        for kv in self.range("reading versions", self.key("versions", &format!("{key}/")), GetOptions::new())? {
            out.push(parse(&format!("{key} version {}", String::from_utf8_lossy(kv.key())), kv.value())?);
        }
        out.extend(self.get(model, terrain)?);
        Ok(out)
    }

    /// The records kept of one (model, terrain), oldest first.
    pub fn history(&self, model: &ModelId, terrain: &str) -> Result<Readable<ContributionRecord>> {
        let key = entry_key(model, terrain);
        let mut out = Readable::default();
        for kv in self.range("reading history", self.key("history", &format!("{key}/")), GetOptions::new())? {
            out.take(parse(&format!("{key}#{}", String::from_utf8_lossy(kv.key())), kv.value()));
        }
        Ok(out)
    }

    /// Every (model, terrain) with a history.
    pub fn history_keys(&self) -> Result<Vec<(ModelId, String)>> {
        let base = self.key("history", "");
        let mut out: Vec<(ModelId, String)> = Vec::new();
        for kv in self.range("listing histories", base.clone(), GetOptions::new().with_keys_only())? {
            let full = String::from_utf8_lossy(kv.key()).into_owned();
            let rest = full.strip_prefix(&base).unwrap_or(&full);
            let entry = rest.rsplit_once('/').map_or(rest, |(entry, _seq)| entry);
            let parsed = split_key(entry)?;
            if out.last() != Some(&parsed) {
                out.push(parsed);
            }
        }
        Ok(out)
    }

    /// Number of entries.
    pub fn len(&self) -> Result<u64> {
        let (key, options) = (self.key("entries", ""), GetOptions::new().with_prefix().with_count_only());
        let response = self.request("counting entries", |c| async move { c.kv_client().get(key, Some(options)).await })?;
        Ok(response.count().max(0) as u64)
    }

    /// Whether the cluster holds no entry under this store's prefix.
    pub fn is_empty(&self) -> Result<bool> {
        Ok(self.len()? == 0)
    }
}

/// Contributions' reads at one revision, and the writes that commit only
/// if those reads still hold. Later contributions in the same transaction
/// read what the earlier ones wrote.
struct EtcdTxn<'s> {
    store: &'s EtcdStore,
    /// The node every request of this transaction goes to (the pinned one
    /// when it began), and its client.
    node: usize,
    client: Client,
    /// The revision every read is at: the first read's.
    revision: Option<i64>,
    compares: Vec<Compare>,
    /// What was read from etcd (each key compared once).
    seen: HashMap<String, Option<Vec<u8>>>,
    /// What this transaction writes: a value, or `None` to delete (etcd
    /// takes one operation per key in a transaction).
    written: BTreeMap<String, Option<Vec<u8>>>,
    /// Each entry's history numbers as this transaction leaves them.
    spans: HashMap<String, Option<(u64, u64)>>,
    /// Whether a decision read the model's width (a terrain new to it).
    read_width: bool,
}

impl<'s> EtcdTxn<'s> {
    fn new(store: &'s EtcdStore) -> Self {
        let (node, client) = store.pinned();
        EtcdTxn {
            store,
            node,
            client: client.clone(),
            revision: None,
            compares: Vec::new(),
            seen: HashMap::new(),
            written: BTreeMap::new(),
            spans: HashMap::new(),
            read_width: false,
        }
    }

    /// One request to this transaction's node; on failure the store pins
    /// the next node.
    fn request<T, Fut>(&self, what: &str, f: impl FnOnce(Client) -> Fut) -> Result<T>
    where
        Fut: Future<Output = std::result::Result<T, etcd_client::Error>>,
    {
        self.store.request_on(self.node, &self.client, what, f)
    }

    fn options(&self) -> GetOptions {
        match self.revision {
            Some(r) => GetOptions::new().with_revision(r),
            None => GetOptions::new(),
        }
    }

    /// Reads `key` (this transaction's own write first) and makes the
    /// commit depend on it being unchanged.
    fn read(&mut self, key: String) -> Result<Option<Vec<u8>>> {
        if let Some(v) = self.written.get(&key).or_else(|| self.seen.get(&key)) {
            return Ok(v.clone());
        }
        let (k, options) = (key.clone(), self.options());
        let response = self.request("reading", |c| async move { c.kv_client().get(k, Some(options)).await })?;
        if self.revision.is_none() {
            self.revision = response.header().map(|h| h.revision());
        }
        let found = response.kvs().first();
        self.compares.push(Compare::mod_revision(key.clone(), CompareOp::Equal, found.map_or(0, |kv| kv.mod_revision())));
        let value = found.map(|kv| kv.value().to_vec());
        self.seen.insert(key, value.clone());
        Ok(value)
    }

    /// The first or last history number under `prefix`.
    fn history_end(&mut self, prefix: &str, order: SortOrder) -> Result<Option<u64>> {
        let (k, options) =
            (prefix.to_owned(), self.options().with_prefix().with_keys_only().with_sort(SortTarget::Key, order).with_limit(1));
        let response = self.request("reading history", |c| async move { c.kv_client().get(k, Some(options)).await })?;
        if self.revision.is_none() {
            self.revision = response.header().map(|h| h.revision());
        }
        let Some(found) = response.kvs().first() else { return Ok(None) };
        let full = String::from_utf8_lossy(found.key()).into_owned();
        let seq = full.strip_prefix(prefix).and_then(|n| n.parse().ok());
        seq.map(Some).ok_or(StoreError::BadKey(full))
    }

    fn put(&mut self, key: String, value: &[u8]) {
        self.written.insert(key, Some(value.to_vec()));
    }

    fn delete(&mut self, key: String) {
        self.written.insert(key, None);
    }

    /// The writes, one operation per key.
    fn ops(&self) -> Vec<TxnOp> {
        self.written
            .iter()
            .map(|(k, v)| match v {
                Some(v) => TxnOp::put(k.clone(), v.clone(), None),
                None => TxnOp::delete(k.clone(), None),
            })
            .collect()
    }
}

impl EntryTxn for EtcdTxn<'_> {
    fn entry(&mut self, key: &str) -> Result<Option<Vec<u8>>> {
        self.read(self.store.key("entries", key))
    }
    fn forming(&mut self, key: &str) -> Result<Option<Vec<u8>>> {
        self.read(self.store.key("forming", key))
    }
    fn reports(&mut self, key: &str, slot: u8) -> Result<Option<Vec<u8>>> {
        self.read(self.store.key("reports", &format!("{key}/{slot}")))
    }
    fn model_width(&mut self, model: &ModelId) -> Result<Option<usize>> {
        self.read_width = true;
        let (prefix, options) = (self.store.key("entries", &format!("{model}/")), self.options().with_prefix());
        let response = self.request("reading the model's entries", |c| async move { c.kv_client().get(prefix, Some(options)).await })?;
        Ok(response.kvs().iter().find_map(|kv| parse::<RegistryEntry>("", kv.value()).ok()).map(|e| e.alpha.len()))
    }
    fn history_span(&mut self, key: &str) -> Result<Option<(u64, u64)>> {
        if let Some(span) = self.spans.get(key) {
            return Ok(*span);
        }
        let prefix = self.store.key("history", &format!("{key}/"));
        let span = match self.history_end(&prefix, SortOrder::Descend)? {
            Some(last) => Some((self.history_end(&prefix, SortOrder::Ascend)?.unwrap_or(last), last)),
            None => None,
        };
        self.spans.insert(key.to_owned(), span);
        Ok(span)
    }
    fn put_entry(&mut self, key: &str, value: &[u8]) -> Result<()> {
        self.put(self.store.key("entries", key), value);
        Ok(())
    }
    fn put_forming(&mut self, key: &str, value: &[u8]) -> Result<()> {
        self.put(self.store.key("forming", key), value);
        Ok(())
    }
    fn remove_forming(&mut self, key: &str) -> Result<()> {
        self.delete(self.store.key("forming", key));
        Ok(())
    }
    fn put_reports(&mut self, key: &str, slot: u8, value: &[u8]) -> Result<()> {
        self.put(self.store.key("reports", &format!("{key}/{slot}")), value);
        Ok(())
    }
    fn remove_reports(&mut self, key: &str, slot: u8) -> Result<()> {
        self.delete(self.store.key("reports", &format!("{key}/{slot}")));
        Ok(())
    }
    fn put_version(&mut self, key: &str, version: u64, value: &[u8]) -> Result<()> {
        self.put(self.store.key("versions", &format!("{key}/{}", number(version))), value);
        Ok(())
    }
    fn put_history(&mut self, key: &str, seq: u64, value: &[u8]) -> Result<()> {
        let record = self.store.key("history", &format!("{key}/{}", number(seq)));
        // The number must still be free: another registry may have taken it.
        self.compares.push(Compare::create_revision(record.clone(), CompareOp::Equal, 0));
        self.put(record, value);
        let first = self.spans.get(key).copied().flatten().map_or(seq, |(first, _)| first);
        self.spans.insert(key.to_owned(), Some((first, seq)));
        Ok(())
    }
    fn remove_history(&mut self, key: &str, seq: u64) -> Result<()> {
        self.delete(self.store.key("history", &format!("{key}/{}", number(seq))));
        if let Some(Some((first, last))) = self.spans.get(key).copied() {
            if seq == first {
                self.spans.insert(key.to_owned(), (seq < last).then_some((seq + 1, last)));
            }
        }
        Ok(())
    }
}
