//! Counters and gauges a service reports in its health reply, and
//! rate-limited warnings for rejected input (a flood of garbage must not
//! become a flood of log lines).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

#[derive(Debug, Default)]
struct Inner {
    counters: BTreeMap<String, u64>,
    gauges: BTreeMap<String, f64>,
}

/// Shared, cheap to clone.
#[derive(Clone, Debug, Default)]
pub struct Counters(Arc<Mutex<Inner>>);

impl Counters {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic elsewhere must not take the counters down with it.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn add(&self, name: &str, n: u64) {
        *self.lock().counters.entry(name.to_owned()).or_default() += n;
    }
    pub fn incr(&self, name: &str) {
        self.add(name, 1);
    }
    pub fn get(&self, name: &str) -> u64 {
        self.lock().counters.get(name).copied().unwrap_or(0)
    }
    pub fn set_gauge(&self, name: &str, value: f64) {
        self.lock().gauges.insert(name.to_owned(), value);
    }
    pub fn counters(&self) -> BTreeMap<String, u64> {
        self.lock().counters.clone()
    }
    pub fn gauges(&self) -> BTreeMap<String, f64> {
        self.lock().gauges.clone()
    }
}

/// Counts a rejection under `rejected.<reason>` and warns at most once per
/// second per reason, saying how many were suppressed.
#[derive(Debug)]
pub struct RejectLog {
    counters: Counters,
    last: Mutex<BTreeMap<&'static str, (Instant, u64)>>,
}

const WARN_EVERY: Duration = Duration::from_secs(1);

impl RejectLog {
    pub fn new(counters: Counters) -> Self {
        RejectLog { counters, last: Mutex::new(BTreeMap::new()) }
    }

    pub fn reject(&self, reason: &'static str, key: &str, detail: &dyn std::fmt::Display) {
        self.counters.incr(&format!("rejected.{reason}"));
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        let now = Instant::now();
        match last.get_mut(reason) {
            Some((at, suppressed)) if now.duration_since(*at) < WARN_EVERY => *suppressed += 1,
            entry => {
                let suppressed = entry.map(|(_, s)| *s).unwrap_or(0);
                tracing::warn!(reason, key, suppressed, "rejected input: {detail}");
                last.insert(reason, (now, 0));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejections_are_counted_by_reason() {
        let c = Counters::default();
        let log = RejectLog::new(c.clone());
        for _ in 0..5 {
            log.reject("bad_json", "k", &"x");
        }
        log.reject("too_large", "k", &"y");
        assert_eq!(c.get("rejected.bad_json"), 5);
        assert_eq!(c.get("rejected.too_large"), 1);
        assert_eq!(c.get("rejected.other"), 0);
    }
}
