//! The registry as a text file, for backups and for recovery from a damaged
//! database: JSON Lines, one stored value a line, tagged with its table.
//!
//! ```text
//! {"table":"entry","value":<RegistryEntry>}          the current version of a terrain
//! {"table":"version","value":<RegistryEntry>}        a retired version
//! {"table":"forming","value":<RegistryEntry>}        evidence of a next version
//! {"table":"reports","value":<EntryReports>}         the reports behind a current or forming version
//! {"table":"history","value":<ContributionRecord>}   oldest first per terrain
//! ```
//!
//! Every value is checked as a message is on the wire (schema version,
//! finite numbers, names) when it is read back. [`Store::export`] skips and
//! reports a value it cannot read, so one bad value costs only itself;
//! [`import`] writes a new database in one transaction and renames it into
//! place, so a failed import leaves nothing behind.

use super::{db, entry_key, parse, reports_slot, Store, StoreError, ENTRIES, FORMING, HISTORY, REPORTS, VERSIONS};
use grip_proto::msg::{ContributionRecord, EntryReports, RegistryEntry};
use grip_proto::{encode, Message};
use redb::ReadableTable;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

/// One line of a snapshot.
#[derive(Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "table", content = "value", rename_all = "snake_case", deny_unknown_fields)]
pub enum SnapshotLine {
    /// `"entry"`: the current version of a (model, terrain).
    Entry(RegistryEntry),
    /// `"version"`: a retired version.
    Version(RegistryEntry),
    /// `"forming"`: the evidence of a next version.
    Forming(RegistryEntry),
    /// `"reports"`: the reports behind a current or forming version (its
    /// `forming` flag says which).
    Reports(EntryReports),
    /// `"history"`: one contribution and its outcome; an import renumbers
    /// these from 0 per terrain, in file order.
    History(ContributionRecord),
}

/// What an export wrote or an import read, per table.
#[derive(Debug, Default, PartialEq)]
pub struct SnapshotCounts {
    /// Current versions ([`SnapshotLine::Entry`]).
    pub entries: u64,
    /// Retired versions ([`SnapshotLine::Version`]).
    pub versions: u64,
    /// Forming versions ([`SnapshotLine::Forming`]).
    pub forming: u64,
    /// Report sets ([`SnapshotLine::Reports`]).
    pub reports: u64,
    /// History records ([`SnapshotLine::History`]).
    pub history: u64,
}

impl SnapshotCounts {
    fn count(&mut self, line: &SnapshotLine) {
        match line {
            SnapshotLine::Entry(_) => self.entries += 1,
            SnapshotLine::Version(_) => self.versions += 1,
            SnapshotLine::Forming(_) => self.forming += 1,
            SnapshotLine::Reports(_) => self.reports += 1,
            SnapshotLine::History(_) => self.history += 1,
        }
    }
}

impl std::fmt::Display for SnapshotCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let SnapshotCounts { entries, versions, forming, reports, history } = self;
        write!(f, "{entries} entries, {versions} retired versions, {forming} forming, {reports} report sets, {history} history records")
    }
}

/// What an export wrote, and the stored values it could not read.
#[derive(Debug)]
pub struct Exported {
    /// Lines written, per table.
    pub counts: SnapshotCounts,
    /// One error for each stored value that could not be read and was left out.
    pub unreadable: Vec<StoreError>,
}

fn io(what: String) -> impl FnOnce(std::io::Error) -> StoreError {
    move |source| StoreError::Io { what, source }
}

fn write_line(out: &mut impl Write, line: &SnapshotLine, counts: &mut SnapshotCounts) -> Result<(), StoreError> {
    let mut bytes = serde_json::to_vec(line).map_err(|e| StoreError::Io { what: "encoding a snapshot line".into(), source: e.into() })?;
    bytes.push(b'\n');
    out.write_all(&bytes).map_err(io("writing the snapshot".into()))?;
    counts.count(line);
    Ok(())
}

/// The outcome of [`Store::backup_to`].
#[derive(Debug)]
pub struct Backup {
    /// What the snapshot holds and what it had to leave out.
    pub exported: Exported,
    /// Where this snapshot is: the backup path when every value was
    /// readable, `<path>.partial` otherwise (the last complete backup kept).
    pub written: PathBuf,
}

impl Store {
    /// Writes every readable stored value to `out` in one read transaction
    /// (a consistent view while the registry keeps serving).
    pub fn export(&self, out: &mut impl Write) -> Result<Exported, StoreError> {
        let txn = self.db.begin_read().map_err(db)?;
        let mut counts = SnapshotCounts::default();
        let mut unreadable = Vec::new();
        let mut emit = |line: Result<SnapshotLine, StoreError>, counts: &mut SnapshotCounts| match line {
            Ok(line) => write_line(out, &line, counts),
            Err(e) => {
                unreadable.push(e);
                Ok(())
            }
        };
        for item in txn.open_table(ENTRIES).map_err(db)?.iter().map_err(db)? {
            let (k, v) = item.map_err(db)?;
            emit(parse(k.value(), v.value()).map(SnapshotLine::Entry), &mut counts)?;
        }
        for item in txn.open_table(VERSIONS).map_err(db)?.iter().map_err(db)? {
            let (k, v) = item.map_err(db)?;
            let (key, version) = k.value();
            emit(parse(&format!("{key} version {version}"), v.value()).map(SnapshotLine::Version), &mut counts)?;
        }
        for item in txn.open_table(FORMING).map_err(db)?.iter().map_err(db)? {
            let (k, v) = item.map_err(db)?;
            emit(parse(&format!("{} (forming)", k.value()), v.value()).map(SnapshotLine::Forming), &mut counts)?;
        }
        for item in txn.open_table(REPORTS).map_err(db)?.iter().map_err(db)? {
            let (k, v) = item.map_err(db)?;
            let (key, slot) = k.value();
            emit(parse(&format!("{key} (reports {slot})"), v.value()).map(SnapshotLine::Reports), &mut counts)?;
        }
        for item in txn.open_table(HISTORY).map_err(db)?.iter().map_err(db)? {
            let (k, v) = item.map_err(db)?;
            let (key, seq) = k.value();
            emit(parse(&format!("{key}#{seq}"), v.value()).map(SnapshotLine::History), &mut counts)?;
        }
        Ok(Exported { counts, unreadable })
    }

    /// Exports to `path` through a temporary file renamed into place, so
    /// the previous file stays whole until the new one is complete.
    pub fn export_to(&self, path: &Path) -> Result<Exported, StoreError> {
        let tmp = sibling(path, "tmp");
        let result = (|| {
            let file = std::fs::File::create(&tmp).map_err(io(format!("creating {}", tmp.display())))?;
            let mut out = std::io::BufWriter::new(file);
            let exported = self.export(&mut out)?;
            let file =
                out.into_inner().map_err(|e| StoreError::Io { what: format!("writing {}", tmp.display()), source: e.into_error() })?;
            file.sync_all().map_err(io(format!("syncing {}", tmp.display())))?;
            Ok(exported)
        })();
        put_in_place(&tmp, path, result)
    }

    /// The start-up backup: a snapshot at `path`, replacing the previous
    /// one only when every value could be read, so a value damaged since
    /// never overwrites its last good copy.
    pub fn backup_to(&self, path: &Path) -> Result<Backup, StoreError> {
        let partial = sibling(path, "partial");
        let exported = self.export_to(&partial)?;
        if !exported.unreadable.is_empty() {
            return Ok(Backup { exported, written: partial });
        }
        std::fs::rename(&partial, path).map_err(io(format!("renaming {} to {}", partial.display(), path.display())))?;
        Ok(Backup { exported, written: path.to_owned() })
    }
}

/// The backup next to a database: `<db>.backup.jsonl`.
pub fn default_backup_path(db: &Path) -> PathBuf {
    sibling(db, "backup.jsonl")
}

/// `path` with `.<suffix>` appended to its file name.
fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".{suffix}"));
    path.with_file_name(name)
}

fn checked<M: Message>(line: usize, m: M) -> Result<M, StoreError> {
    grip_proto::wire::check(m).map_err(|e| StoreError::BadSnapshot { line, why: e.to_string() })
}

/// Writes a new database at `path` from a snapshot. Refuses a `path` that
/// exists (an import never merges into or overwrites a registry); any bad
/// line fails the whole import, naming the line, and leaves no file.
pub fn import(path: &Path, input: impl BufRead) -> Result<SnapshotCounts, StoreError> {
    if path.exists() {
        return Err(StoreError::Io {
            what: format!("importing into {}", path.display()),
            source: std::io::Error::new(std::io::ErrorKind::AlreadyExists, "the file exists; import writes a new database"),
        });
    }
    let tmp = sibling(path, "importing");
    let _ = std::fs::remove_file(&tmp);
    let result = (|| {
        let store = Store::open(&tmp)?;
        let counts = fill(&store, input)?;
        drop(store);
        Ok(counts)
    })();
    put_in_place(&tmp, path, result)
}

/// Renames the finished `tmp` to `path`, or removes it when making it failed.
fn put_in_place<T>(tmp: &Path, path: &Path, made: Result<T, StoreError>) -> Result<T, StoreError> {
    match made {
        Ok(v) => {
            std::fs::rename(tmp, path).map_err(io(format!("renaming {} to {}", tmp.display(), path.display())))?;
            Ok(v)
        }
        Err(e) => {
            let _ = std::fs::remove_file(tmp);
            Err(e)
        }
    }
}

fn fill(store: &Store, input: impl BufRead) -> Result<SnapshotCounts, StoreError> {
    let txn = store.db.begin_write().map_err(db)?;
    let mut counts = SnapshotCounts::default();
    {
        let mut entries = txn.open_table(ENTRIES).map_err(db)?;
        let mut versions = txn.open_table(VERSIONS).map_err(db)?;
        let mut forming = txn.open_table(FORMING).map_err(db)?;
        let mut history = txn.open_table(HISTORY).map_err(db)?;
        let mut reports = txn.open_table(REPORTS).map_err(db)?;
        // History is renumbered from 0 per terrain, in file order.
        let mut next_seq: HashMap<String, u64> = HashMap::new();
        for (i, text) in input.lines().enumerate() {
            let number = i + 1;
            let text = text.map_err(io(format!("reading snapshot line {number}")))?;
            if text.trim().is_empty() {
                continue;
            }
            let line: SnapshotLine =
                serde_json::from_str(&text).map_err(|e| StoreError::BadSnapshot { line: number, why: e.to_string() })?;
            counts.count(&line);
            match line {
                SnapshotLine::Entry(e) => {
                    let e = checked(number, e)?;
                    entries.insert(entry_key(&e.model_id, &e.terrain).as_str(), encode(&e).as_slice()).map_err(db)?;
                }
                SnapshotLine::Version(e) => {
                    let e = checked(number, e)?;
                    let key = entry_key(&e.model_id, &e.terrain);
                    versions.insert((key.as_str(), u64::from(e.version)), encode(&e).as_slice()).map_err(db)?;
                }
                SnapshotLine::Forming(e) => {
                    let e = checked(number, e)?;
                    forming.insert(entry_key(&e.model_id, &e.terrain).as_str(), encode(&e).as_slice()).map_err(db)?;
                }
                SnapshotLine::Reports(r) => {
                    let r = checked(number, r)?;
                    let key = entry_key(&r.model_id, &r.terrain);
                    reports.insert((key.as_str(), reports_slot(r.forming)), encode(&r).as_slice()).map_err(db)?;
                }
                SnapshotLine::History(r) => {
                    let r = checked(number, r)?;
                    let key = entry_key(&r.contribution.model_id, &r.contribution.terrain);
                    let seq = next_seq.entry(key.clone()).or_insert(0);
                    history.insert((key.as_str(), *seq), encode(&r).as_slice()).map_err(db)?;
                    *seq += 1;
                }
            }
        }
    }
    txn.commit().map_err(db)?;
    Ok(counts)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::policy::Policy;
    use crate::store::tests::{contribution, model};
    use grip_proto::msg::{Contribution, ContributionOutcome};

    /// A store with every table in use: two terrains, a retired version
    /// of ice, evidence forming for the next, refusals in history.
    fn busy_store(path: &Path) -> Store {
        let store = Store::open(path).unwrap();
        let p = Policy::default();
        let mut t = 100.0;
        let mut send = |c: Contribution| {
            t += 1.0;
            store.apply_at(&c, &p, t).unwrap()
        };
        send(contribution("a", "ice", vec![1.0, 2.0]));
        send(contribution("b", "ice", vec![1.1, 2.0]));
        send(contribution("a", "mud", vec![-1.0, 0.5]));
        for robot in ["a", "b", "c"] {
            send(contribution(robot, "ice", vec![4.0, -1.0]));
        }
        assert_eq!(send(contribution("c", "ice", vec![4.0, -1.0])).outcome, ContributionOutcome::Fused);
        for robot in ["a", "b"] {
            assert!(matches!(send(contribution(robot, "ice", vec![8.0, 8.0])).outcome, ContributionOutcome::Rejected(_)));
        }
        store
    }

    fn export_bytes(store: &Store) -> (Vec<u8>, Exported) {
        let mut out = Vec::new();
        let exported = store.export(&mut out).unwrap();
        (out, exported)
    }

    #[test]
    fn an_export_imports_into_a_registry_that_exports_the_same() {
        let dir = tempfile::tempdir().unwrap();
        let store = busy_store(&dir.path().join("a.redb"));
        let (first, exported) = export_bytes(&store);
        assert!(exported.unreadable.is_empty());
        assert_eq!(exported.counts, SnapshotCounts { entries: 2, versions: 1, forming: 1, reports: 3, history: 9 });
        let copy = dir.path().join("b.redb");
        assert_eq!(import(&copy, first.as_slice()).unwrap(), exported.counts);
        let imported = Store::open(&copy).unwrap();
        assert_eq!(export_bytes(&imported).0, first, "the same values, line for line");
        let m = model();
        assert_eq!(imported.versions(&m, "ice").unwrap(), store.versions(&m, "ice").unwrap());
        assert_eq!(imported.forming(&m, "ice").unwrap(), store.forming(&m, "ice").unwrap());
        // The imported registry goes on where the original was.
        let p = Policy::default();
        let next = contribution("d", "mud", vec![-1.0, 0.5]);
        let (a, b) = (store.apply_at(&next, &p, 500.0).unwrap(), imported.apply_at(&next, &p, 500.0).unwrap());
        assert_eq!((a.outcome.clone(), a.entry), (ContributionOutcome::Fused, b.entry));
        assert_eq!(imported.history(&m, "mud").unwrap().items, store.history(&m, "mud").unwrap().items);
    }

    #[test]
    fn an_unreadable_value_is_left_out_and_reported_not_fatal() {
        let dir = tempfile::tempdir().unwrap();
        let store = busy_store(&dir.path().join("a.redb"));
        {
            let txn = store.db.begin_write().unwrap();
            let key = entry_key(&model(), "mud");
            txn.open_table(ENTRIES).unwrap().insert(key.as_str(), b"{not json".as_slice()).unwrap();
            txn.commit().unwrap();
        }
        let (bytes, exported) = export_bytes(&store);
        assert_eq!(exported.counts.entries, 1);
        assert_eq!(exported.unreadable.len(), 1);
        assert!(exported.unreadable[0].to_string().contains("/mud"), "{}", exported.unreadable[0]);
        let copy = dir.path().join("b.redb");
        assert_eq!(import(&copy, bytes.as_slice()).unwrap().entries, 1);
    }

    #[test]
    fn a_bad_snapshot_names_its_line_and_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let (good, _) = export_bytes(&busy_store(&dir.path().join("a.redb")));
        let text = String::from_utf8(good).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let nan = lines[1].replacen("\"alpha\":[", "\"alpha\":[1e999,", 1);
        let unknown_table = r#"{"table":"secrets","value":{}}"#.to_owned();
        let wrong_version = lines[0].replacen("\"schema_version\":1", "\"schema_version\":7", 1);
        for (bad, why) in [(nan, "line 2"), (unknown_table, "line 2"), (wrong_version, "line 2")] {
            let input = [lines[0], &bad, lines[2]].join("\n");
            let target = dir.path().join("b.redb");
            let err = import(&target, input.as_bytes()).unwrap_err().to_string();
            assert!(err.contains(why), "{err}");
            assert!(!target.exists() && !sibling(&target, "importing").exists(), "nothing left behind after: {err}");
        }
        // Never over an existing registry.
        let existing = dir.path().join("a.redb");
        let err = import(&existing, text.as_bytes()).unwrap_err().to_string();
        assert!(err.contains("exists"), "{err}");
    }

    #[test]
    fn a_backup_with_an_unreadable_value_keeps_the_last_complete_one() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("a.redb");
        let store = busy_store(&db);
        let backup = default_backup_path(&db);
        assert_eq!(backup.file_name().unwrap(), "a.redb.backup.jsonl");
        let good = store.backup_to(&backup).unwrap();
        assert_eq!(good.written, backup);
        let complete = std::fs::read(&backup).unwrap();
        {
            let txn = store.db.begin_write().unwrap();
            let key = entry_key(&model(), "mud");
            txn.open_table(ENTRIES).unwrap().insert(key.as_str(), b"\xff".as_slice()).unwrap();
            txn.commit().unwrap();
        }
        let damaged = store.backup_to(&backup).unwrap();
        assert_eq!(damaged.exported.unreadable.len(), 1);
        assert_eq!(damaged.written, sibling(&backup, "partial"));
        assert_eq!(std::fs::read(&backup).unwrap(), complete, "the complete backup is kept");
    }

    #[test]
    fn export_to_replaces_the_file_only_when_complete() {
        let dir = tempfile::tempdir().unwrap();
        let store = busy_store(&dir.path().join("a.redb"));
        let backup = dir.path().join("a.redb.backup.jsonl");
        std::fs::write(&backup, "old").unwrap();
        let exported = store.export_to(&backup).unwrap();
        assert_eq!(exported.counts.history, 9);
        assert_eq!(std::fs::read(&backup).unwrap(), export_bytes(&store).0);
        assert!(!sibling(&backup, "tmp").exists());
        let err = store.export_to(&dir.path().join("no-such-dir").join("x.jsonl")).unwrap_err().to_string();
        assert!(err.contains("no-such-dir"), "{err}");
    }
}
