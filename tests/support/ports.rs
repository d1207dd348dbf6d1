//! TCP ports for the processes a test starts, which must be told their
//! port before they bind it. Binding port 0 and dropping the listener (the
//! old `free_port`) hands out a port from the kernel's ephemeral range: any
//! outgoing connection on the machine may take it as its source port before
//! the child binds it, and two tests running at once may be handed the same
//! one. A reserved port lies below the ephemeral range and is held by an
//! exclusive lock on a file named after it for as long as the guard lives,
//! so no other test process on this machine is given it meanwhile. The
//! end-to-end tests of grip and the registry's tests use it.

// A test that cannot get a port fails there, loudly.
#![allow(clippy::expect_used)]

use std::fs::File;
use std::net::TcpListener;
use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

/// A port no other test holds; free again when this is dropped.
#[derive(Debug)]
pub struct ReservedPort {
    /// The reserved port number (checked free on 127.0.0.1 when reserved).
    pub port: u16,
    _lock: File,
}

/// The lowest port of the kernel's ephemeral range (Linux default 32768).
pub fn ephemeral_floor() -> u16 {
    std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|low| low.parse().ok()))
        .unwrap_or(32768)
}

/// Reserves a port in 10000..(the ephemeral floor), starting at a place of
/// its own so that tests rarely even try the same one.
pub fn reserve_port() -> ReservedPort {
    let (low, high) = (10_000u32, u32::from(ephemeral_floor()).max(12_000));
    let span = high - low;
    let dir: PathBuf = std::env::temp_dir().join("grip-test-ports");
    std::fs::create_dir_all(&dir).expect("creating the port lock folder");
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let start = (std::process::id().wrapping_mul(7919) ^ nanos) % span;
    for i in 0..span {
        let port = (low + (start + i) % span) as u16;
        let lock = File::create(dir.join(format!("{port}.lock"))).expect("creating a port lock file");
        if lock.try_lock().is_err() {
            continue; // another test holds it
        }
        // Not listened on by anything outside the tests either.
        if TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return ReservedPort { port, _lock: lock };
        }
    }
    panic!("no port free in {low}..{high}");
}
