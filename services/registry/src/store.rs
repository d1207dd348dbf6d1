//! The registry's durable state: a redb file with five tables.
//!
//! ```text
//! entries   "<model>/<terrain>"             -> RegistryEntry JSON (the current version)
//! versions  ("<model>/<terrain>", version)  -> RegistryEntry JSON (retired versions)
//! forming   "<model>/<terrain>"             -> RegistryEntry JSON (evidence of the next version)
//! reports   ("<model>/<terrain>", slot)     -> EntryReports JSON (the reports behind the
//!                                              current version, slot 0, and the forming one, 1)
//! history   ("<model>/<terrain>", seq)      -> ContributionRecord JSON   (seq from 0)
//! ```
//!
//! A file written before versions existed opens as it is: its entries read
//! as version 1 with no drift estimate, and the new tables are created. An
//! entry with no reports (written before they were kept) stands for one
//! report of its own ([`crate::policy::Belief`]).
//!
//! [`Store::apply`] reads, decides, writes the entry, the forming version
//! and the history record and commits in one write transaction; redb's default durability fsyncs
//! on commit, so an acknowledgement is only returned for a contribution
//! that survives a crash (kill -9, power loss), and a crash before the
//! commit leaves the previous state whole. [`Store::apply_batch`] does the
//! same for many contributions in one transaction and one fsync (group
//! commit): the service batches whatever has queued while the last commit
//! was on disk.
//!
//! One file: for now; the redb backend (`Store`, `Tables`, the table
//! definitions) could move to `store/redb.rs` beside `store/etcd.rs`,
//! leaving here what both backends share (`StoreError`, `Readable`, the
//! keys, `EntryTxn` and `apply_one`, `Backend`); about 320 of the lines are
//! tests of the redb store.

use crate::fusion::FusionError;
use crate::policy::{decide, Belief, Decision, Policy, TerrainState};
use grip_proto::msg::{Contribution, ContributionAck, ContributionOutcome, ContributionRecord, EntryReports, FusedReport, RegistryEntry};
use grip_proto::{decode, encode, DecodeError, Message, ModelId, SCHEMA_VERSION};
use redb::{Database, Durability, ReadableTable, ReadableTableMetadata, TableDefinition};
use std::path::{Path, PathBuf};
use thiserror::Error;

#[cfg(feature = "etcd")]
mod etcd;
mod snapshot;
#[cfg(feature = "etcd")]
pub use etcd::EtcdStore;
pub use snapshot::{default_backup_path, import, Backup, Exported, SnapshotCounts, SnapshotLine};

const ENTRIES: TableDefinition<&str, &[u8]> = TableDefinition::new("entries");
const HISTORY: TableDefinition<(&str, u64), &[u8]> = TableDefinition::new("history");
const VERSIONS: TableDefinition<(&str, u64), &[u8]> = TableDefinition::new("versions");
const FORMING: TableDefinition<&str, &[u8]> = TableDefinition::new("forming");
const REPORTS: TableDefinition<(&str, u8), &[u8]> = TableDefinition::new("reports");
/// The slots of [`REPORTS`].
const CURRENT_REPORTS: u8 = 0;
const FORMING_REPORTS: u8 = 1;

fn reports_slot(forming: bool) -> u8 {
    if forming {
        FORMING_REPORTS
    } else {
        CURRENT_REPORTS
    }
}

/// What went wrong inside the store (never the contributor's fault: those
/// are rejections inside a successful [`ContributionAck`]).
#[derive(Debug, Error)]
pub enum StoreError {
    /// The database file could not be created, opened or given its tables.
    #[error("registry database {path}: {source}")]
    Open {
        /// The database file.
        path: PathBuf,
        /// redb's error.
        #[source]
        source: Box<redb::Error>,
    },
    /// A redb transaction or table operation failed.
    // Boxed: redb's error is large and most results here are small.
    #[error("registry database: {0}")]
    Db(#[source] Box<redb::Error>),
    /// A stored value does not decode as the message its table holds.
    #[error("stored value at {key} is unreadable: {source}")]
    Corrupt {
        /// Where the value is: `<model>/<terrain>`, and the record in tables
        /// other than the entries (e.g. `<model>/<terrain>#<seq>` in the history).
        key: String,
        /// Why it did not decode.
        #[source]
        source: DecodeError,
    },
    /// A stored key is not `<model>/<terrain>` with a valid model id.
    #[error("stored key {0:?} is not <model>/<terrain>")]
    BadKey(String),
    /// A stored entry decoded but the fusion arithmetic refused it (the
    /// registry's fault, not the contributor's).
    #[error("stored entry {key} cannot be fused: {source}")]
    Unusable {
        /// The entry's key, `<model>/<terrain>`.
        key: String,
        /// What the arithmetic refused.
        #[source]
        source: FusionError,
    },
    /// A step outside the database failed: reading or writing a snapshot,
    /// backup or import file, or (etcd) finding no tokio runtime for the client.
    #[error("{what}: {source}")]
    Io {
        /// What was being done, e.g. `"writing the snapshot"`.
        what: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A snapshot line is not valid JSON of a [`SnapshotLine`], or its value
    /// fails the wire checks; an import stops at the first.
    #[error("snapshot line {line}: {why}")]
    BadSnapshot {
        /// The line's number, from 1.
        line: usize,
        /// What is wrong with it.
        why: String,
    },
    /// Connecting to an etcd node, or a request to one, failed (e.g. it did
    /// not answer within the timeout).
    #[cfg(feature = "etcd")]
    #[error("registry store: {what}: {source}")]
    Remote {
        /// What was being done, e.g. `"reading an entry"`.
        what: String,
        /// etcd's client error.
        #[source]
        source: Box<etcd_client::Error>,
    },
    /// With etcd: the entry's compare-and-swap commit lost to another
    /// registry every time it was tried; the contribution was not stored.
    #[error("entry {key}: another registry changed it first {attempts} times in a row")]
    Contended {
        /// The entry's key, `<model>/<terrain>`.
        key: String,
        /// Commits tried.
        attempts: u32,
    },
    /// A batch's contribution that was not committed because the store failed for the batch.
    #[error("registry store: {0}")]
    Failed(String),
}

type Result<T> = std::result::Result<T, StoreError>;

fn db<E: Into<redb::Error>>(e: E) -> StoreError {
    StoreError::Db(Box::new(e.into()))
}

/// `<model>/<terrain>`: the entry's key in both tables.
pub fn entry_key(model: &ModelId, terrain: &str) -> String {
    format!("{model}/{terrain}")
}

fn split_key(key: &str) -> Result<(ModelId, String)> {
    let bad = || StoreError::BadKey(key.to_owned());
    let (model, terrain) = key.split_once('/').ok_or_else(bad)?;
    let model = ModelId::try_from(model.to_owned()).map_err(|_| bad())?;
    Ok((model, terrain.to_owned()))
}

fn parse<M: Message>(key: &str, bytes: &[u8]) -> Result<M> {
    decode::<M>(bytes).map_err(|source| StoreError::Corrupt { key: key.to_owned(), source })
}

/// What a read over many stored values found: the readable ones, and what
/// could not be read (skipped, so one bad value hides nothing else).
#[derive(Debug)]
pub struct Readable<T> {
    /// The values that could be read, in the read's order.
    pub items: Vec<T>,
    /// One error for each value that could not be read.
    pub unreadable: Vec<StoreError>,
}

impl<T> Default for Readable<T> {
    fn default() -> Self {
        Readable { items: Vec::new(), unreadable: Vec::new() }
    }
}

impl<T> Readable<T> {
    /// Every value, or the first that could not be read (for readers that
    /// need all of them, such as an evaluation over its own fresh store).
    pub fn complete(self) -> Result<Vec<T>> {
        match self.unreadable.into_iter().next() {
            Some(e) => Err(e),
            None => Ok(self.items),
        }
    }

    fn take(&mut self, item: Result<T>) {
        match item {
            Ok(v) => self.items.push(v),
            Err(e) => self.unreadable.push(e),
        }
    }
}

/// The registry database. `Send + Sync`: readers run concurrently, writers
/// one at a time (redb serialises write transactions).
#[derive(Debug)]
pub struct Store {
    db: Database,
}

impl Store {
    /// Opens the file, creating it (and both tables) if missing.
    pub fn open(path: impl AsRef<Path>) -> Result<Store> {
        let path = path.as_ref();
        let open_err = |e: redb::Error| StoreError::Open { path: path.to_owned(), source: Box::new(e) };
        let db = Database::create(path).map_err(|e| open_err(e.into()))?;
        let txn = db.begin_write().map_err(|e| open_err(e.into()))?;
        txn.open_table(ENTRIES).map_err(|e| open_err(e.into()))?;
        txn.open_table(HISTORY).map_err(|e| open_err(e.into()))?;
        txn.open_table(VERSIONS).map_err(|e| open_err(e.into()))?;
        txn.open_table(FORMING).map_err(|e| open_err(e.into()))?;
        txn.open_table(REPORTS).map_err(|e| open_err(e.into()))?;
        txn.commit().map_err(|e| open_err(e.into()))?;
        Ok(Store { db })
    }

    /// Decides about `c` and records the outcome durably, stamping it with
    /// the current time. See [`Store::apply_at`].
    pub fn apply(&self, c: &Contribution, policy: &Policy) -> Result<ContributionAck> {
        self.apply_at(c, policy, grip_runtime::unix_now())
    }

    /// Reads the entry, decides (created / fused / new version / rejected),
    /// writes the entry, the forming version and a history record (always),
    /// and returns only after the commit is on disk. A rejection leaves the
    /// entry's stored bytes and revision as they were.
    pub fn apply_at(&self, c: &Contribution, policy: &Policy, now: f64) -> Result<ContributionAck> {
        self.write(|tables| tables.apply(c, policy, now))
    }

    /// [`Store::apply_batch_at`] at the current time.
    pub fn apply_batch(&self, batch: &[Contribution], policy: &Policy) -> Result<Vec<Result<ContributionAck>>> {
        self.apply_batch_at(batch, policy, grip_runtime::unix_now())
    }

    /// Group commit: applies the contributions in order, each as
    /// [`Store::apply_at`] would (each sees the ones before it), in one
    /// write transaction with one fsync, and returns their acknowledgements
    /// only after that commit is on disk. A contribution the store cannot
    /// decide about (an unreadable or unusable stored entry) gets its error
    /// and writes nothing; the rest are kept. A failed table operation
    /// commits nothing of the batch (the error is returned for all).
    pub fn apply_batch_at(&self, batch: &[Contribution], policy: &Policy, now: f64) -> Result<Vec<Result<ContributionAck>>> {
        self.write(|tables| {
            let mut acks = Vec::with_capacity(batch.len());
            for c in batch {
                match tables.apply(c, policy, now) {
                    // It may have written part of this contribution: drop the transaction.
                    Err(e @ StoreError::Db(_)) => return Err(e),
                    other => acks.push(other),
                }
            }
            Ok(acks)
        })
    }

    /// Runs `f` in one write transaction over the five tables and commits
    /// (fsync) if it succeeds; an error drops the transaction, so nothing of
    /// it is stored.
    fn write<T>(&self, f: impl FnOnce(&mut Tables<'_>) -> Result<T>) -> Result<T> {
        let mut txn = self.db.begin_write().map_err(db)?;
        // redb's default, set anyway: the acknowledgement promises this.
        txn.set_durability(Durability::Immediate);
        let out = {
            let mut tables = Tables {
                entries: txn.open_table(ENTRIES).map_err(db)?,
                history: txn.open_table(HISTORY).map_err(db)?,
                versions: txn.open_table(VERSIONS).map_err(db)?,
                forming: txn.open_table(FORMING).map_err(db)?,
                reports: txn.open_table(REPORTS).map_err(db)?,
            };
            f(&mut tables)?
        };
        txn.commit().map_err(db)?;
        Ok(out)
    }

    /// Every version of one (model, terrain), oldest first: the retired
    /// ones, then the current one.
    pub fn versions(&self, model: &ModelId, terrain: &str) -> Result<Vec<RegistryEntry>> {
        let key = entry_key(model, terrain);
        let txn = self.db.begin_read().map_err(db)?;
        let versions = txn.open_table(VERSIONS).map_err(db)?;
        let mut out = Vec::new();
        for item in versions.range((key.as_str(), 0)..=(key.as_str(), u64::MAX)).map_err(db)? {
            let (k, v) = item.map_err(db)?;
            out.push(parse(&format!("{key} version {}", k.value().1), v.value())?);
        }
        let entries = txn.open_table(ENTRIES).map_err(db)?;
        if let Some(v) = entries.get(key.as_str()).map_err(db)? {
            out.push(parse(&key, v.value())?);
        }
        Ok(out)
    }

    /// The evidence of a next version gathered so far, if any.
    pub fn forming(&self, model: &ModelId, terrain: &str) -> Result<Option<RegistryEntry>> {
        let key = entry_key(model, terrain);
        let txn = self.db.begin_read().map_err(db)?;
        let forming = txn.open_table(FORMING).map_err(db)?;
        let value = forming.get(key.as_str()).map_err(db)?;
        value.map(|v| parse(&format!("{key} (forming)"), v.value())).transpose()
    }

    /// The reports behind the current version of one (model, terrain) or,
    /// with `forming`, behind the evidence of the next one.
    pub fn reports(&self, model: &ModelId, terrain: &str, forming: bool) -> Result<Option<EntryReports>> {
        let key = entry_key(model, terrain);
        let txn = self.db.begin_read().map_err(db)?;
        let reports = txn.open_table(REPORTS).map_err(db)?;
        let value = reports.get((key.as_str(), reports_slot(forming))).map_err(db)?;
        value.map(|v| parse(&format!("{key} (reports)"), v.value())).transpose()
    }

    /// The current version of one (model, terrain), if it has an entry.
    pub fn get(&self, model: &ModelId, terrain: &str) -> Result<Option<RegistryEntry>> {
        let key = entry_key(model, terrain);
        let txn = self.db.begin_read().map_err(db)?;
        let entries = txn.open_table(ENTRIES).map_err(db)?;
        let value = entries.get(key.as_str()).map_err(db)?;
        value.map(|v| parse(&key, v.value())).transpose()
    }

    /// Every entry, or every entry of one model, in key order; an entry
    /// that cannot be read is skipped and reported.
    pub fn list(&self, model: Option<&ModelId>) -> Result<Readable<RegistryEntry>> {
        let txn = self.db.begin_read().map_err(db)?;
        let entries = txn.open_table(ENTRIES).map_err(db)?;
        let prefix = model.map(|m| format!("{m}/")).unwrap_or_default();
        let mut out = Readable::default();
        for item in entries.range(prefix.as_str()..).map_err(db)? {
            let (k, v) = item.map_err(db)?;
            if !k.value().starts_with(&prefix) {
                break;
            }
            out.take(parse(k.value(), v.value()));
        }
        Ok(out)
    }

    /// The records kept of one (model, terrain), oldest first, rejected
    /// contributions included (at most [`Policy::history_keep`]); a record
    /// that cannot be read is skipped and reported.
    pub fn history(&self, model: &ModelId, terrain: &str) -> Result<Readable<ContributionRecord>> {
        let key = entry_key(model, terrain);
        let txn = self.db.begin_read().map_err(db)?;
        let history = txn.open_table(HISTORY).map_err(db)?;
        let mut out = Readable::default();
        for item in history.range((key.as_str(), 0)..=(key.as_str(), u64::MAX)).map_err(db)? {
            let (k, v) = item.map_err(db)?;
            out.take(parse(&format!("{key}#{}", k.value().1), v.value()));
        }
        Ok(out)
    }

    /// Every (model, terrain) with a history, entry or not (a key that
    /// only ever saw rejections has no entry).
    pub fn history_keys(&self) -> Result<Vec<(ModelId, String)>> {
        let txn = self.db.begin_read().map_err(db)?;
        let history = txn.open_table(HISTORY).map_err(db)?;
        let mut out: Vec<(ModelId, String)> = Vec::new();
        let mut last = String::new();
        for item in history.iter().map_err(db)? {
            let (k, _) = item.map_err(db)?;
            let key = k.value().0;
            if key != last {
                out.push(split_key(key)?);
                last = key.to_owned();
            }
        }
        Ok(out)
    }

    /// Number of entries.
    pub fn len(&self) -> Result<u64> {
        let txn = self.db.begin_read().map_err(db)?;
        let entries = txn.open_table(ENTRIES).map_err(db)?;
        entries.len().map_err(db)
    }

    /// Whether the store holds no entry (history may still exist).
    pub fn is_empty(&self) -> Result<bool> {
        Ok(self.len()? == 0)
    }
}

/// Where the registry keeps its state: a redb file on this machine (the
/// default), or an etcd cluster that several registry processes share
/// (`EtcdStore`, with the `etcd` feature). The service reads and writes through this alone.
#[derive(Debug)]
pub enum Backend {
    /// A redb file on this machine, served by this registry alone.
    Redb(Store),
    /// An etcd cluster, shared by every registry process pointed at it.
    // Boxed: etcd's client is large beside redb's handle.
    #[cfg(feature = "etcd")]
    Etcd(Box<EtcdStore>),
}

impl Backend {
    /// Group commit on redb ([`Store::apply_batch_at`]); on etcd each
    /// entry's contributions share one transaction (`EtcdStore::apply_batch_at`).
    pub fn apply_batch(&self, batch: &[Contribution], policy: &Policy) -> Result<Vec<Result<ContributionAck>>> {
        let now = grip_runtime::unix_now();
        match self {
            Backend::Redb(s) => s.apply_batch_at(batch, policy, now),
            #[cfg(feature = "etcd")]
            Backend::Etcd(s) => Ok(s.apply_batch_at(batch, policy, now)),
        }
    }
    /// Every entry, or every entry of one model, in key order; unreadable
    /// ones are skipped and reported ([`Store::list`]).
    pub fn list(&self, model: Option<&ModelId>) -> Result<Readable<RegistryEntry>> {
        match self {
            Backend::Redb(s) => s.list(model),
            #[cfg(feature = "etcd")]
            Backend::Etcd(s) => s.list(model),
        }
    }
    /// One (model, terrain)'s history records, oldest first ([`Store::history`]).
    pub fn history(&self, model: &ModelId, terrain: &str) -> Result<Readable<ContributionRecord>> {
        match self {
            Backend::Redb(s) => s.history(model, terrain),
            #[cfg(feature = "etcd")]
            Backend::Etcd(s) => s.history(model, terrain),
        }
    }
    /// Every (model, terrain) with a history, entry or not ([`Store::history_keys`]).
    pub fn history_keys(&self) -> Result<Vec<(ModelId, String)>> {
        match self {
            Backend::Redb(s) => s.history_keys(),
            #[cfg(feature = "etcd")]
            Backend::Etcd(s) => s.history_keys(),
        }
    }
    /// Number of entries (current versions).
    pub fn len(&self) -> Result<u64> {
        match self {
            Backend::Redb(s) => s.len(),
            #[cfg(feature = "etcd")]
            Backend::Etcd(s) => s.len(),
        }
    }
    /// Whether the store holds no entry.
    pub fn is_empty(&self) -> Result<bool> {
        Ok(self.len()? == 0)
    }
}

/// What deciding about one contribution reads and writes, inside one
/// transaction of the backend that holds the registry: redb's five tables
/// ([`Tables`]), or etcd's keys read at one revision and committed by
/// compare-and-swap (`etcd::EtcdTxn`). Values are wire JSON; `key` is
/// [`entry_key`].
pub(crate) trait EntryTxn {
    fn entry(&mut self, key: &str) -> Result<Option<Vec<u8>>>;
    fn forming(&mut self, key: &str) -> Result<Option<Vec<u8>>>;
    fn reports(&mut self, key: &str, slot: u8) -> Result<Option<Vec<u8>>>;
    /// The width of the model's stored entries (the first readable one's:
    /// an unreadable entry keeps no other terrain from being created).
    fn model_width(&mut self, model: &ModelId) -> Result<Option<usize>>;
    /// The first and last number of the entry's history records.
    fn history_span(&mut self, key: &str) -> Result<Option<(u64, u64)>>;
    fn put_entry(&mut self, key: &str, value: &[u8]) -> Result<()>;
    fn put_forming(&mut self, key: &str, value: &[u8]) -> Result<()>;
    fn remove_forming(&mut self, key: &str) -> Result<()>;
    fn put_reports(&mut self, key: &str, slot: u8, value: &[u8]) -> Result<()>;
    fn remove_reports(&mut self, key: &str, slot: u8) -> Result<()>;
    fn put_version(&mut self, key: &str, version: u64, value: &[u8]) -> Result<()>;
    fn put_history(&mut self, key: &str, seq: u64, value: &[u8]) -> Result<()>;
    fn remove_history(&mut self, key: &str, seq: u64) -> Result<()>;
}

/// One contribution: every read and the decision come before any write,
/// so an error other than the backend's own leaves the store as it was.
pub(crate) fn apply_one(tx: &mut impl EntryTxn, c: &Contribution, policy: &Policy, now: f64) -> Result<ContributionAck> {
    let key = entry_key(&c.model_id, &c.terrain);
    let current: Option<RegistryEntry> = tx.entry(&key)?.map(|v| parse(&key, &v)).transpose()?;
    let forming: Option<RegistryEntry> = tx.forming(&key)?.map(|v| parse(&format!("{key} (forming)"), &v)).transpose()?;
    let model_k = match &current {
        Some(_) => None,
        None => tx.model_width(&c.model_id)?,
    };
    let current = current.map(|e| belief(tx, &key, e, false)).transpose()?;
    let forming = forming.map(|e| belief(tx, &key, e, true)).transpose()?;
    let state = TerrainState { current, forming };
    let decision = decide(&state, model_k, c, policy, now).map_err(|source| StoreError::Unusable { key: key.clone(), source })?;
    let (outcome, entry) = match decision {
        Decision::Create(b) => (ContributionOutcome::Created, Some(b)),
        Decision::Fuse(b) => (ContributionOutcome::Fused, Some(b)),
        Decision::NewVersion { entry, retired } => {
            tx.put_version(&key, u64::from(retired.version), &encode(&retired))?;
            tx.remove_forming(&key)?;
            tx.remove_reports(&key, FORMING_REPORTS)?;
            (ContributionOutcome::NewVersion, Some(entry))
        }
        Decision::Reject { rejection, forming } => {
            if let Some(f) = forming {
                tx.put_forming(&key, &encode(&f.entry))?;
                put_reports(tx, &key, &f, true)?;
            }
            (ContributionOutcome::Rejected(rejection.to_string()), None)
        }
    };
    if let Some(b) = &entry {
        tx.put_entry(&key, &encode(&b.entry))?;
        put_reports(tx, &key, b, false)?;
    }
    let entry = entry.map(|b| b.entry);
    let current = state.current.map(|b| b.entry);
    let after = entry.as_ref().or(current.as_ref());
    let record = ContributionRecord {
        schema_version: SCHEMA_VERSION,
        contribution: c.clone(),
        received: now,
        outcome: outcome.clone(),
        revision_after: after.map_or(0, |e| e.revision),
        version_after: after.map_or(0, |e| e.version),
    };
    let span = tx.history_span(&key)?;
    let seq = span.map_or(0, |(_, last)| last + 1);
    tx.put_history(&key, seq, &encode(&record))?;
    // Retention: the oldest records go once there are more than
    // `history_keep` (records are numbered without gaps, so the count is
    // last - first + 1).
    let first = span.map_or(seq, |(first, _)| first);
    let keep = policy.history_keep.max(1);
    for old in first..(seq + 1).saturating_sub(keep) {
        tx.remove_history(&key, old)?;
    }
    Ok(ContributionAck { schema_version: SCHEMA_VERSION, outcome, entry: entry.or(current) })
}

/// `entry` with the reports stored for it (none when they are of another
/// version, or were never kept: the entry then stands for one).
fn belief(tx: &mut impl EntryTxn, key: &str, entry: RegistryEntry, forming: bool) -> Result<Belief> {
    let reports: Vec<FusedReport> = match tx.reports(key, reports_slot(forming))? {
        Some(v) => {
            let stored: EntryReports = parse(&format!("{key} (reports{})", if forming { ", forming" } else { "" }), &v)?;
            if stored.version == entry.version {
                stored.reports
            } else {
                Vec::new()
            }
        }
        None => Vec::new(),
    };
    Ok(Belief { entry, reports })
}

fn put_reports(tx: &mut impl EntryTxn, key: &str, b: &Belief, forming: bool) -> Result<()> {
    let stored = EntryReports {
        schema_version: SCHEMA_VERSION,
        model_id: b.entry.model_id.clone(),
        terrain: b.entry.terrain.clone(),
        version: b.entry.version,
        forming,
        reports: b.reports.clone(),
    };
    tx.put_reports(key, reports_slot(forming), &encode(&stored))
}

/// The five tables, open in one write transaction.
struct Tables<'txn> {
    entries: redb::Table<'txn, &'static str, &'static [u8]>,
    history: redb::Table<'txn, (&'static str, u64), &'static [u8]>,
    versions: redb::Table<'txn, (&'static str, u64), &'static [u8]>,
    forming: redb::Table<'txn, &'static str, &'static [u8]>,
    reports: redb::Table<'txn, (&'static str, u8), &'static [u8]>,
}

impl Tables<'_> {
    fn apply(&mut self, c: &Contribution, policy: &Policy, now: f64) -> Result<ContributionAck> {
        apply_one(self, c, policy, now)
    }
}

impl EntryTxn for Tables<'_> {
    fn entry(&mut self, key: &str) -> Result<Option<Vec<u8>>> {
        Ok(self.entries.get(key).map_err(db)?.map(|v| v.value().to_vec()))
    }
    fn forming(&mut self, key: &str) -> Result<Option<Vec<u8>>> {
        Ok(self.forming.get(key).map_err(db)?.map(|v| v.value().to_vec()))
    }
    fn reports(&mut self, key: &str, slot: u8) -> Result<Option<Vec<u8>>> {
        Ok(self.reports.get((key, slot)).map_err(db)?.map(|v| v.value().to_vec()))
    }
    fn model_width(&mut self, model: &ModelId) -> Result<Option<usize>> {
        model_width(&self.entries, model)
    }
    fn history_span(&mut self, key: &str) -> Result<Option<(u64, u64)>> {
        let all = (key, 0)..=(key, u64::MAX);
        let last = match self.history.range(all.clone()).map_err(db)?.next_back() {
            Some(last) => last.map_err(db)?.0.value().1,
            None => return Ok(None),
        };
        let first = match self.history.range(all).map_err(db)?.next() {
            Some(first) => first.map_err(db)?.0.value().1,
            None => last,
        };
        Ok(Some((first, last)))
    }
    fn put_entry(&mut self, key: &str, value: &[u8]) -> Result<()> {
        self.entries.insert(key, value).map_err(db).map(drop)
    }
    fn put_forming(&mut self, key: &str, value: &[u8]) -> Result<()> {
        self.forming.insert(key, value).map_err(db).map(drop)
    }
    fn remove_forming(&mut self, key: &str) -> Result<()> {
        self.forming.remove(key).map_err(db).map(drop)
    }
    fn put_reports(&mut self, key: &str, slot: u8, value: &[u8]) -> Result<()> {
        self.reports.insert((key, slot), value).map_err(db).map(drop)
    }
    fn remove_reports(&mut self, key: &str, slot: u8) -> Result<()> {
        self.reports.remove((key, slot)).map_err(db).map(drop)
    }
    fn put_version(&mut self, key: &str, version: u64, value: &[u8]) -> Result<()> {
        self.versions.insert((key, version), value).map_err(db).map(drop)
    }
    fn put_history(&mut self, key: &str, seq: u64, value: &[u8]) -> Result<()> {
        self.history.insert((key, seq), value).map_err(db).map(drop)
    }
    fn remove_history(&mut self, key: &str, seq: u64) -> Result<()> {
        self.history.remove((key, seq)).map_err(db).map(drop)
    }
}

/// The width of the model's stored entries (the first readable one's: an
/// unreadable entry keeps no other terrain from being created).
fn model_width(entries: &impl ReadableTable<&'static str, &'static [u8]>, model: &ModelId) -> Result<Option<usize>> {
    let prefix = format!("{model}/");
    for item in entries.range(prefix.as_str()..).map_err(db)? {
        let (k, v) = item.map_err(db)?;
        if !k.value().starts_with(&prefix) {
            break;
        }
        if let Ok(entry) = parse::<RegistryEntry>(k.value(), v.value()) {
            return Ok(Some(entry.alpha.len()));
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    pub(super) fn model() -> ModelId {
        ModelId::from_digest(&[0x42; 16])
    }

    pub(super) fn contribution(robot: &str, terrain: &str, alpha: Vec<f64>) -> Contribution {
        let k = alpha.len();
        let mut covariance = vec![0.0; k * k];
        for i in 0..k {
            covariance[i * k + i] = 0.04;
        }
        Contribution {
            schema_version: SCHEMA_VERSION,
            model_id: model(),
            terrain: terrain.into(),
            robot: robot.into(),
            alpha,
            covariance,
            samples: 100,
            stamp: 5.0,
            fit: None,
        }
    }

    fn raw_entry(store: &Store, key: &str) -> Option<Vec<u8>> {
        let txn = store.db.begin_read().unwrap();
        let t = txn.open_table(ENTRIES).unwrap();
        t.get(key).unwrap().map(|v| v.value().to_vec())
    }

    /// A store whose ice entry is not JSON, and that entry's key.
    fn with_unreadable_ice(dir: &Path) -> (Store, String) {
        let store = Store::open(dir.join("r.redb")).unwrap();
        let key = entry_key(&model(), "ice");
        let txn = store.db.begin_write().unwrap();
        txn.open_table(ENTRIES).unwrap().insert(key.as_str(), b"{not json".as_slice()).unwrap();
        txn.commit().unwrap();
        (store, key)
    }

    fn rejected(ack: &ContributionAck) -> &str {
        match &ack.outcome {
            ContributionOutcome::Rejected(r) => r,
            o => panic!("expected a rejection, got {o:?}"),
        }
    }

    #[test]
    fn the_reports_behind_each_version_are_stored_with_it() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path().join("r.redb")).unwrap();
        let p = Policy::default();
        let m = model();
        store.apply_at(&contribution("a", "ice", vec![1.0, 2.0]), &p, 100.0).unwrap();
        store.apply_at(&contribution("b", "ice", vec![1.1, 2.0]), &p, 101.0).unwrap();
        let robots = |r: Option<EntryReports>| r.map(|r| (r.version, r.reports.into_iter().map(|r| r.robot).collect::<Vec<_>>()));
        assert_eq!(robots(store.reports(&m, "ice", false).unwrap()), Some((1, vec!["a".into(), "b".into()])));
        // The terrain changes: the evidence keeps its own reports, and they
        // become the new version's.
        for (i, robot) in ["a", "b"].iter().enumerate() {
            store.apply_at(&contribution(robot, "ice", vec![4.0, -1.0]), &p, 110.0 + i as f64).unwrap();
        }
        assert_eq!(robots(store.reports(&m, "ice", true).unwrap()), Some((2, vec!["a".into(), "b".into()])));
        let ack = store.apply_at(&contribution("c", "ice", vec![4.0, -1.0]), &p, 112.0).unwrap();
        assert_eq!(ack.outcome, ContributionOutcome::NewVersion);
        assert_eq!(robots(store.reports(&m, "ice", false).unwrap()), Some((2, vec!["a".into(), "b".into(), "c".into()])));
        assert_eq!(store.reports(&m, "ice", true).unwrap(), None);
        // An entry without reports (a file from before they were kept) stands for one.
        {
            let txn = store.db.begin_write().unwrap();
            txn.open_table(REPORTS).unwrap().remove((entry_key(&m, "ice").as_str(), CURRENT_REPORTS)).unwrap();
            txn.commit().unwrap();
        }
        store.apply_at(&contribution("d", "ice", vec![4.0, -1.0]), &p, 113.0).unwrap();
        let after = robots(store.reports(&m, "ice", false).unwrap());
        assert_eq!(after, Some((2, vec![crate::policy::EARLIER_ENTRY.into(), "d".into()])));
    }

    #[test]
    fn created_fused_rejected_sequence() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path().join("r.redb")).unwrap();
        let p = Policy::default();

        let ack = store.apply_at(&contribution("a", "ice", vec![1.0, 2.0]), &p, 100.0).unwrap();
        assert_eq!(ack.outcome, ContributionOutcome::Created);
        assert_eq!(ack.entry.as_ref().unwrap().revision, 1);

        let ack = store.apply_at(&contribution("b", "ice", vec![1.1, 2.0]), &p, 200.0).unwrap();
        assert_eq!(ack.outcome, ContributionOutcome::Fused);
        let fused = ack.entry.unwrap();
        assert_eq!((fused.revision, fused.contributions, fused.created, fused.updated), (2, 2, 100.0, 200.0));
        assert_eq!(fused.contributors, ["a", "b"]);

        let ack = store.apply_at(&contribution("c", "ice", vec![9.0, 2.0]), &p, 300.0).unwrap();
        let reason = rejected(&ack);
        assert!(reason.starts_with("inconsistent: d2 = "), "{reason}");
        assert_eq!(ack.entry.as_ref(), Some(&fused), "a rejection acknowledges the unchanged entry");

        assert_eq!(store.get(&model(), "ice").unwrap(), Some(fused.clone()));
        let history = store.history(&model(), "ice").unwrap().items;
        let outcomes: Vec<_> = history.iter().map(|r| (r.contribution.robot.as_str(), r.revision_after, r.received)).collect();
        assert_eq!(outcomes, [("a", 1, 100.0), ("b", 2, 200.0), ("c", 2, 300.0)]);
        assert!(matches!(history[2].outcome, ContributionOutcome::Rejected(_)));
    }

    #[test]
    fn a_new_version_retires_the_old_one_and_history_keeps_both() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.redb");
        let p = Policy::default();
        {
            let store = Store::open(&path).unwrap();
            store.apply_at(&contribution("a", "ice", vec![1.0, 2.0]), &p, 100.0).unwrap();
            // (Robot a's own next report of the same fit would replace its
            // first: a robot alone is not refused by its earlier report.)
            for (i, robot) in ["d", "b"].into_iter().enumerate() {
                let ack = store.apply_at(&contribution(robot, "ice", vec![4.0, -1.0]), &p, 101.0 + i as f64).unwrap();
                assert!(rejected(&ack).contains(&format!("evidence of a new version: {} of 3", i + 1)), "{:?}", ack.outcome);
                assert_eq!(store.forming(&model(), "ice").unwrap().unwrap().contributions, i as u64 + 1);
            }
            let ack = store.apply_at(&contribution("c", "ice", vec![4.0, -1.0]), &p, 103.0).unwrap();
            assert_eq!(ack.outcome, ContributionOutcome::NewVersion);
            assert_eq!(ack.entry.as_ref().unwrap().version, 2);
        }
        // Durable: all of it is there after reopening.
        let store = Store::open(&path).unwrap();
        assert_eq!(store.forming(&model(), "ice").unwrap(), None, "the evidence was used up");
        let versions = store.versions(&model(), "ice").unwrap();
        assert_eq!(versions.iter().map(|v| (v.version, v.revision)).collect::<Vec<_>>(), [(1, 1), (2, 2)]);
        assert_eq!(versions[0].alpha, [1.0, 2.0]);
        assert_eq!(store.get(&model(), "ice").unwrap().as_ref(), versions.last());
        let history = store.history(&model(), "ice").unwrap().items;
        let after: Vec<_> = history.iter().map(|r| (r.version_after, r.revision_after)).collect();
        assert_eq!(after, [(1, 1), (1, 1), (1, 1), (2, 2)]);
    }

    #[test]
    fn bad_contributions_leave_the_entry_byte_identical() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path().join("r.redb")).unwrap();
        let p = Policy { models: vec![model()], ..Policy::default() };
        store.apply_at(&contribution("a", "ice", vec![1.0, 2.0]), &p, 1.0).unwrap();
        let key = entry_key(&model(), "ice");
        let before = raw_entry(&store, &key).unwrap();

        let wide = contribution("b", "ice", vec![1.0, 2.0, 3.0]);
        let far = contribution("b", "ice", vec![50.0, 2.0]);
        let few = Contribution { samples: 2, ..contribution("b", "ice", vec![1.0, 2.0]) };
        let other = Contribution { model_id: ModelId::from_digest(&[1; 16]), ..contribution("b", "ice", vec![1.0, 2.0]) };
        for (c, label) in [(&wide, "dimension_mismatch"), (&far, "inconsistent"), (&few, "too_few_samples"), (&other, "unknown_model")] {
            let ack = store.apply_at(c, &p, 2.0).unwrap();
            assert!(rejected(&ack).starts_with(label), "{:?}", ack.outcome);
            assert_eq!(raw_entry(&store, &key).unwrap(), before, "{label} changed the entry");
        }
        assert_eq!(store.history(&model(), "ice").unwrap().items.len(), 4);
        // A new terrain of the same model must have the model's width too.
        let ack = store.apply_at(&contribution("b", "mud", vec![1.0]), &p, 3.0).unwrap();
        assert!(rejected(&ack).starts_with("dimension_mismatch"));
        assert_eq!(ack.entry, None);
        assert_eq!(store.len().unwrap(), 1);
        let keys = store.history_keys().unwrap();
        assert_eq!(keys.len(), 3, "{keys:?}"); // ice, mud, and the unknown model's ice
    }

    #[test]
    fn acknowledged_entries_survive_reopening() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.redb");
        let mut acked = Vec::new();
        {
            let store = Store::open(&path).unwrap();
            for (i, terrain) in ["ice", "mud", "sand"].iter().enumerate() {
                for robot in ["a", "b"] {
                    let ack = store.apply_at(&contribution(robot, terrain, vec![i as f64, 1.0]), &Policy::default(), 1.0).unwrap();
                    acked.push(ack.entry.unwrap());
                }
            }
        }
        let store = Store::open(&path).unwrap();
        let listed = store.list(None).unwrap().items;
        assert_eq!(listed.len(), 3);
        for e in acked.chunks(2).map(|pair| &pair[1]) {
            assert_eq!(store.get(&e.model_id, &e.terrain).unwrap().as_ref(), Some(e));
        }
        assert_eq!(store.list(Some(&model())).unwrap().items, listed);
        assert!(store.list(Some(&ModelId::from_digest(&[9; 16]))).unwrap().items.is_empty());
        assert_eq!(store.history(&model(), "mud").unwrap().items.len(), 2);
    }

    #[test]
    fn history_keeps_the_newest_records_up_to_the_cap() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path().join("r.redb")).unwrap();
        let policy = Policy { history_keep: 3, ..Policy::default() };
        for i in 0..5 {
            store.apply_at(&contribution(&format!("r{i}"), "ice", vec![1.0]), &policy, i as f64).unwrap();
        }
        let kept: Vec<f64> = store.history(&model(), "ice").unwrap().items.iter().map(|r| r.received).collect();
        assert_eq!(kept, [2.0, 3.0, 4.0], "the oldest two were dropped");
        // A larger cap later keeps everything from then on.
        let wide = Policy { history_keep: 10, ..Policy::default() };
        store.apply_at(&contribution("r5", "ice", vec![1.0]), &wide, 5.0).unwrap();
        assert_eq!(store.history(&model(), "ice").unwrap().items.len(), 4);
    }

    #[test]
    fn one_unreadable_value_is_skipped_and_reported_by_reads_over_many() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path().join("r.redb")).unwrap();
        store.apply_at(&contribution("a", "mud", vec![1.0]), &Policy::default(), 1.0).unwrap();
        {
            let txn = store.db.begin_write().unwrap();
            txn.open_table(ENTRIES).unwrap().insert(entry_key(&model(), "ice").as_str(), b"{not json".as_slice()).unwrap();
            txn.open_table(HISTORY).unwrap().insert((entry_key(&model(), "mud").as_str(), 7), b"\xff".as_slice()).unwrap();
            txn.commit().unwrap();
        }
        let listed = store.list(None).unwrap();
        assert_eq!(listed.items.iter().map(|e| e.terrain.as_str()).collect::<Vec<_>>(), ["mud"]);
        assert_eq!(listed.unreadable.len(), 1);
        assert!(listed.unreadable[0].to_string().contains("/ice"), "{}", listed.unreadable[0]);
        let history = store.history(&model(), "mud").unwrap();
        assert_eq!((history.items.len(), history.unreadable.len()), (1, 1));
        assert!(history.unreadable[0].to_string().contains("mud#7"), "{}", history.unreadable[0]);
    }

    #[test]
    fn corrupt_values_are_errors_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let (store, key) = with_unreadable_ice(dir.path());
        let err = store.get(&model(), "ice").unwrap_err();
        assert!(matches!(err, StoreError::Corrupt { .. }));
        assert!(err.to_string().contains(&key), "{err}");
        assert_eq!(store.list(None).unwrap().unreadable.len(), 1, "reported, not fatal");
        let err = store.apply_at(&contribution("a", "ice", vec![1.0]), &Policy::default(), 1.0).unwrap_err();
        assert!(err.to_string().contains(&key), "{err}");
        assert!(store.history(&model(), "ice").unwrap().items.is_empty(), "the failed apply wrote nothing");
    }

    #[test]
    fn a_batch_decides_as_one_contribution_after_another() {
        let dir = tempfile::tempdir().unwrap();
        let (alone, together) = (Store::open(dir.path().join("a.redb")).unwrap(), Store::open(dir.path().join("b.redb")).unwrap());
        let p = Policy::default();
        let batch = [
            contribution("a", "ice", vec![1.0, 2.0]),
            contribution("b", "ice", vec![1.1, 2.0]),
            contribution("c", "ice", vec![9.0, -5.0]),
            contribution("a", "grass", vec![0.5, 0.5]),
            contribution("c", "ice", vec![1.05, 2.05]),
        ];
        let one_by_one: Vec<ContributionAck> = batch.iter().map(|c| alone.apply_at(c, &p, 50.0).unwrap()).collect();
        let acks: Vec<ContributionAck> = together.apply_batch_at(&batch, &p, 50.0).unwrap().into_iter().map(Result::unwrap).collect();
        assert_eq!(acks, one_by_one);
        let outcomes: Vec<&str> = acks
            .iter()
            .map(|a| match a.outcome {
                ContributionOutcome::Created => "created",
                ContributionOutcome::Fused => "fused",
                ContributionOutcome::Rejected(_) => "rejected",
                ContributionOutcome::NewVersion => "new version",
            })
            .collect();
        assert_eq!(outcomes, ["created", "fused", "rejected", "created", "fused"], "each sees the ones before it");
        for terrain in ["ice", "grass"] {
            let key = entry_key(&model(), terrain);
            assert_eq!(raw_entry(&alone, &key), raw_entry(&together, &key), "{terrain}");
            assert_eq!(alone.history(&model(), terrain).unwrap().items, together.history(&model(), terrain).unwrap().items);
        }
    }

    #[test]
    fn a_contribution_the_store_cannot_decide_about_leaves_the_rest_of_its_batch() {
        let dir = tempfile::tempdir().unwrap();
        let (store, key) = with_unreadable_ice(dir.path());
        let batch = [contribution("a", "grass", vec![1.0]), contribution("a", "ice", vec![1.0]), contribution("b", "grass", vec![1.02])];
        let acks = store.apply_batch_at(&batch, &Policy::default(), 1.0).unwrap();
        assert!(matches!(&acks[1], Err(StoreError::Corrupt { key: k, .. }) if *k == key), "{:?}", acks[1]);
        assert_eq!(acks[0].as_ref().unwrap().outcome, ContributionOutcome::Created);
        assert_eq!(acks[2].as_ref().unwrap().outcome, ContributionOutcome::Fused);
        assert_eq!(store.get(&model(), "grass").unwrap().unwrap().contributions, 2, "committed");
        assert!(store.history(&model(), "ice").unwrap().items.is_empty(), "the undecidable one wrote nothing");
    }

    #[test]
    fn a_second_open_of_the_same_file_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.redb");
        let _first = Store::open(&path).unwrap();
        let err = Store::open(&path).unwrap_err();
        assert!(err.to_string().contains("r.redb"), "{err}");
    }

    #[test]
    fn a_damaged_file_is_an_error_naming_it_and_its_backup_rebuilds_the_registry() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.redb");
        let backup = default_backup_path(&path);
        {
            let store = Store::open(&path).unwrap();
            store.apply_at(&contribution("a", "ice", vec![1.0, 2.0]), &Policy::default(), 1.0).unwrap();
            assert!(store.backup_to(&backup).unwrap().exported.unreadable.is_empty());
        }
        // The file's header and first pages overwritten (a torn disk write, a bad copy).
        let mut bytes = std::fs::read(&path).unwrap();
        let damaged = 4096.min(bytes.len());
        bytes[..damaged].fill(0xa5);
        std::fs::write(&path, &bytes).unwrap();
        let err = Store::open(&path).unwrap_err();
        assert!(matches!(err, StoreError::Open { .. }) && err.to_string().contains("r.redb"), "{err}");
        let rebuilt = dir.path().join("rebuilt.redb");
        import(&rebuilt, std::io::BufReader::new(std::fs::File::open(&backup).unwrap())).unwrap();
        let store = Store::open(&rebuilt).unwrap();
        assert_eq!(store.get(&model(), "ice").unwrap().unwrap().contributors, ["a"]);
    }
}
