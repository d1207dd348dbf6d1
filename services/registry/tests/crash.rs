//! An acknowledged contribution survives kill -9: a child process (this
//! test binary, re-run as `writer`) applies contributions and prints each
//! acknowledged revision; the parent kills it mid-stream with SIGKILL and
//! reopens the database.

#![allow(clippy::unwrap_used)]

use grip_proto::msg::{Contribution, ContributionOutcome};
use grip_proto::{ModelId, SCHEMA_VERSION};
use grip_registry::{Policy, Store};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};

const DB_ENV: &str = "GRIP_REGISTRY_CRASH_DB";

fn contribution(i: u64) -> Contribution {
    Contribution {
        schema_version: SCHEMA_VERSION,
        model_id: ModelId::from_digest(&[0x77; 16]),
        terrain: "gravel".into(),
        robot: format!("robot-{}", i % 3),
        alpha: vec![1.0 + (i % 5) as f64 * 0.01, -0.5],
        covariance: vec![0.1, 0.0, 0.0, 0.1],
        samples: 20,
        stamp: i as f64,
        fit: None,
    }
}

/// The child: writes until killed. A no-op when run as an ordinary test.
#[test]
fn writer() {
    let Ok(path) = std::env::var(DB_ENV) else { return };
    let store = Store::open(path).unwrap();
    let mut out = std::io::stdout().lock();
    for i in 0.. {
        let ack = store.apply(&contribution(i), &Policy::default()).unwrap();
        assert!(matches!(ack.outcome, ContributionOutcome::Created | ContributionOutcome::Fused), "{:?}", ack.outcome);
        writeln!(out, "ack {}", ack.entry.unwrap().revision).unwrap();
        out.flush().unwrap();
    }
}

#[test]
fn acknowledged_writes_survive_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crash.redb");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["writer", "--exact", "--nocapture", "--test-threads=1"])
        .env(DB_ENV, &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut last_acked = 0;
    while last_acked < 25 {
        let Some(line) = lines.next() else { panic!("the writer ended before {last_acked} acknowledgements") };
        let line = line.unwrap();
        if let Some(rev) = line.strip_prefix("ack ") {
            last_acked = rev.parse().unwrap();
        }
    }
    child.kill().unwrap(); // SIGKILL on Unix: no destructors, no flush
    child.wait().unwrap();

    let store = Store::open(&path).unwrap();
    let entry = store.get(&contribution(0).model_id, "gravel").unwrap().unwrap();
    assert!(entry.revision >= last_acked, "acknowledged revision {last_acked}, stored {}", entry.revision);
    let history = store.history(&entry.model_id, "gravel").unwrap().complete().unwrap();
    assert!(history.len() as u64 >= last_acked);
    assert_eq!(history.last().unwrap().revision_after, entry.revision, "entry and history committed together");
}
