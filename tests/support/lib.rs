//! What grip's tests share, one definition each: the processes a test
//! starts, killed on drop and their logs printed when it fails
//! ([`children`]), ports reserved for them ([`ports`]), a real etcd cluster on loopback
//! ([`etcd`]), a global allocator that counts one thread's heap calls
//! ([`counting_alloc`]), waits on a condition instead of fixed sleeps
//! ([`wait`]), the binaries' paths ([`bins`]) and the repository's root
//! ([`repo`]). A dev-dependency only: nothing here is built into a service.

#![warn(missing_docs)]

pub mod bins;
pub mod children;
pub mod counting_alloc;
pub mod etcd;
pub mod ports;
pub mod wait;

/// The repository's root, for tests that read its files (scenarios, models,
/// `deploy/`) or run its scripts.
///
/// # Panics
///
/// If the checkout's folder cannot be resolved (it was moved mid-run).
#[allow(clippy::expect_used)]
pub fn repo() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().expect("the repository's root")
}
