//! A per-robot rate limit on contributions: a token bucket per contributor,
//! so one robot (or one stolen key) flooding the registry cannot fill the
//! disk with history or starve the others' fsyncs. No I/O and no clock of
//! its own: the caller says what time it is.

use std::collections::HashMap;

/// Sustained contributions per second and burst allowed to each robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateLimit {
    /// Tokens added per second.
    pub per_second: f64,
    /// Bucket size: contributions a robot may send at once (a robot that
    /// rejoins after a partition resends its whole outbox).
    pub burst: f64,
}

impl RateLimit {
    /// Refuses values the bucket cannot work with, naming the option.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.per_second.is_finite() && self.per_second > 0.0) {
            return Err(format!("--rate-limit must be a positive number per second, got {}", self.per_second));
        }
        if !(self.burst.is_finite() && self.burst >= 1.0) {
            return Err(format!("--rate-burst must be at least 1, got {}", self.burst));
        }
        Ok(())
    }
}

/// Robots whose buckets are remembered at once. A full bucket is the same
/// as none, so beyond this the full ones are forgotten, and while all are
/// in use a robot not among them is refused. Names come from
/// access-controlled keys, so only a misconfigured router lets this many
/// names in; memory stays bounded even then.
const MAX_TRACKED: usize = 4096;

/// Token buckets for every contributing robot under one [`RateLimit`]; a
/// robot seen for the first time starts with a full bucket (`burst` tokens).
#[derive(Debug)]
pub struct Limiter {
    limit: RateLimit,
    /// robot -> (tokens, time they were counted)
    buckets: HashMap<String, (f64, f64)>,
}

impl Limiter {
    /// A limiter that has seen no robot yet.
    pub fn new(limit: RateLimit) -> Self {
        Limiter { limit, buckets: HashMap::new() }
    }

    /// Takes one token from `robot`'s bucket at time `now` (seconds, any
    /// monotonic origin). `false`: over the limit, nothing taken.
    pub fn allow(&mut self, robot: &str, now: f64) -> bool {
        let RateLimit { per_second, burst } = self.limit;
        let refill = |(tokens, at): (f64, f64)| (tokens + (now - at).max(0.0) * per_second).min(burst);
        let known = self.buckets.get(robot).copied();
        if known.is_none() && self.buckets.len() >= MAX_TRACKED {
            self.buckets.retain(|_, b| refill(*b) < burst);
            if self.buckets.len() >= MAX_TRACKED {
                return false;
            }
        }
        let tokens = known.map_or(burst, refill);
        let allowed = tokens >= 1.0;
        self.buckets.insert(robot.to_owned(), (if allowed { tokens - 1.0 } else { tokens }, now));
        allowed
    }

    /// The rate and burst this limiter applies to every robot.
    pub fn limit(&self) -> RateLimit {
        self.limit
    }

    /// Robots with a bucket that is not full.
    pub fn tracked(&self) -> usize {
        self.buckets.len()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn limiter(per_second: f64, burst: f64) -> Limiter {
        Limiter::new(RateLimit { per_second, burst })
    }

    #[test]
    fn a_robot_gets_its_burst_then_the_sustained_rate() {
        let mut l = limiter(2.0, 5.0);
        assert_eq!((0..8).filter(|_| l.allow("a", 0.0)).count(), 5);
        // Half a second refills one token; two seconds, four.
        assert!(l.allow("a", 0.5));
        assert!(!l.allow("a", 0.5));
        assert_eq!((0..8).filter(|_| l.allow("a", 2.5)).count(), 4);
        // A long pause refills to the burst, never beyond.
        assert_eq!((0..20).filter(|_| l.allow("a", 1000.0)).count(), 5);
    }

    #[test]
    fn one_robots_flood_does_not_limit_another() {
        let mut l = limiter(1.0, 3.0);
        let flooded = (0..1000).filter(|_| l.allow("flooder", 10.0)).count();
        assert_eq!(flooded, 3);
        assert_eq!((0..3).filter(|_| l.allow("honest", 10.0)).count(), 3);
    }

    #[test]
    fn a_clock_that_steps_back_grants_nothing_extra() {
        let mut l = limiter(1.0, 2.0);
        assert!(l.allow("a", 100.0));
        assert!(l.allow("a", 100.0));
        assert!(!l.allow("a", 50.0));
        assert!(!l.allow("a", 50.0));
    }

    #[test]
    fn memory_stays_bounded_under_many_names() {
        // Each name seen once; a millisecond later its bucket is full again
        // and can be forgotten.
        let mut l = limiter(1000.0, 2.0);
        for i in 0..3 * MAX_TRACKED {
            assert!(l.allow(&format!("robot-{i}"), i as f64 * 1e-3));
        }
        assert!(l.tracked() <= MAX_TRACKED, "{} buckets", l.tracked());
        // Buckets that never refill in time: past the bound a new name is
        // refused, the known ones go on.
        let mut l = limiter(1e-6, 2.0);
        let admitted = (0..2 * MAX_TRACKED).filter(|i| l.allow(&format!("robot-{i}"), 0.0)).count();
        assert_eq!(admitted, MAX_TRACKED);
        assert_eq!(l.tracked(), MAX_TRACKED);
        assert!(l.allow("robot-0", 0.0));
    }

    #[test]
    fn bad_limits_name_their_option() {
        assert!(RateLimit { per_second: 0.0, burst: 5.0 }.validate().unwrap_err().contains("--rate-limit"));
        assert!(RateLimit { per_second: f64::NAN, burst: 5.0 }.validate().unwrap_err().contains("--rate-limit"));
        assert!(RateLimit { per_second: 1.0, burst: 0.5 }.validate().unwrap_err().contains("--rate-burst"));
        assert!(RateLimit { per_second: 1.0, burst: 1.0 }.validate().is_ok());
    }
}
