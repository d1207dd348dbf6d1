//! What grip's tests share, one definition each: ports reserved for the
//! processes a test starts ([`ports`]), a real etcd cluster on loopback
//! ([`etcd`]), a global allocator that counts one thread's heap calls
//! ([`counting_alloc`]), waits on a condition instead of fixed sleeps
//! ([`wait`]), the binaries' paths ([`bins`]) and the repository's root
//! ([`repo`]). A dev-dependency only: nothing here is built into a service.

pub mod bins;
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
