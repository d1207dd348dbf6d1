//! Counters and gauges a service reports in its health reply, and
//! rate-limited warnings for rejected input (a flood of garbage must not
//! become a flood of log lines).

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

#[derive(Debug, Default)]
struct Inner {
    counters: BTreeMap<String, u64>,
    gauges: BTreeMap<String, f64>,
    /// The last [`OBSERVED_WINDOW`] values of each observed quantity.
    observed: BTreeMap<String, VecDeque<f64>>,
}

/// How many of a quantity's latest values [`Counters::observe`] summarises.
pub const OBSERVED_WINDOW: usize = 1024;

/// Named counters (u64) and gauges (f64) of one service. Shared, cheap to
/// clone: every clone sees and changes the same values.
#[derive(Clone, Debug, Default)]
pub struct Counters(Arc<Mutex<Inner>>);

impl Counters {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic elsewhere must not take the counters down with it.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Adds `n` to counter `name` (which starts at 0).
    pub fn add(&self, name: &str, n: u64) {
        *self.lock().counters.entry(name.to_owned()).or_default() += n;
    }
    /// Adds 1 to counter `name`.
    pub fn incr(&self, name: &str) {
        self.add(name, 1);
    }
    /// Counter `name`'s value; 0 if it was never counted.
    pub fn get(&self, name: &str) -> u64 {
        self.lock().counters.get(name).copied().unwrap_or(0)
    }
    /// Sets gauge `name` to `value`.
    pub fn set_gauge(&self, name: &str, value: f64) {
        self.lock().gauges.insert(name.to_owned(), value);
    }
    /// Records one value of a measured quantity (a latency, say) and sets
    /// the gauges `<name>.p50`, `<name>.p99` and `<name>.max` over its last
    /// [`OBSERVED_WINDOW`] values (nearest-rank quantiles). Non-finite
    /// values are not recorded.
    pub fn observe(&self, name: &str, value: f64) {
        if !value.is_finite() {
            return;
        }
        let mut inner = self.lock();
        let window = inner.observed.entry(name.to_owned()).or_default();
        if window.len() == OBSERVED_WINDOW {
            window.pop_front();
        }
        window.push_back(value);
        let mut sorted: Vec<f64> = window.iter().copied().collect();
        sorted.sort_unstable_by(f64::total_cmp);
        let rank = |q: f64| sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1];
        let summary = [("p50", rank(0.5)), ("p99", rank(0.99)), ("max", rank(1.0))];
        for (what, v) in summary {
            inner.gauges.insert(format!("{name}.{what}"), v);
        }
    }
    /// A copy of every counter, by name.
    pub fn counters(&self) -> BTreeMap<String, u64> {
        self.lock().counters.clone()
    }
    /// A copy of every gauge, by name (those `observe` sets included).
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
    /// A log that counts into `counters`.
    pub fn new(counters: Counters) -> Self {
        RejectLog { counters, last: Mutex::new(BTreeMap::new()) }
    }

    /// Counts one input on `key` rejected for `reason` (under
    /// `rejected.<reason>`) and warns with `detail`, unless this reason
    /// warned less than a second ago: the next warning then says how many
    /// were suppressed.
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
    fn observed_values_are_summarised_over_the_latest_window() {
        let c = Counters::default();
        for v in 1..=100 {
            c.observe("ack_ms", f64::from(v));
        }
        c.observe("ack_ms", f64::NAN);
        let g = c.gauges();
        assert_eq!((g["ack_ms.p50"], g["ack_ms.p99"], g["ack_ms.max"]), (50.0, 99.0, 100.0));
        // Only the latest window counts: 1..=100 have all left it.
        for _ in 0..OBSERVED_WINDOW {
            c.observe("ack_ms", 7.0);
        }
        let g = c.gauges();
        assert_eq!((g["ack_ms.p50"], g["ack_ms.p99"], g["ack_ms.max"]), (7.0, 7.0, 7.0));
    }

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
