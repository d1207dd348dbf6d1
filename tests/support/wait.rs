//! Waiting on events, not on the clock: a test polls what it waits for
//! and fails with what it was waiting for once a generous deadline passes,
//! so it passes on a loaded machine and still ends when something hangs.

use std::future::Future;
use std::time::{Duration, Instant};

/// How often [`until`] asks again.
const POLL: Duration = Duration::from_millis(20);

/// Polls `condition` until it holds; panics naming `what` once `timeout`
/// has passed without it.
pub async fn until<F, Fut>(mut condition: F, timeout: Duration, what: &str)
where
    F: FnMut() -> Fut,
    Fut: Future<Output = bool>,
{
    let deadline = Instant::now() + timeout;
    while !condition().await {
        assert!(Instant::now() < deadline, "timed out after {timeout:?} waiting for {what}");
        tokio::time::sleep(POLL).await;
    }
}
