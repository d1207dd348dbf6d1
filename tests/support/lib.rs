//! What grip's tests share, one definition each: ports reserved for the
//! processes a test starts ([`ports`]), a real etcd cluster on loopback
//! ([`etcd`]), a global allocator that counts one thread's heap calls
//! ([`counting_alloc`]) and waits on a condition instead of fixed sleeps
//! ([`wait`]). A dev-dependency only: nothing here is built into a service.

pub mod counting_alloc;
pub mod etcd;
pub mod ports;
pub mod wait;
