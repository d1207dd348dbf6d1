//! Which process of several serves a robot: the fleet's one assignment
//! rule, so ingest and estimator shards agree without a coordinator.
//!
//! A robot belongs to shard `fnv1a64(name) mod count`. FNV-1a is fixed by
//! its specification (offset basis 0xcbf29ce484222325, prime
//! 0x100000001b3, over the name's UTF-8 bytes), so any client in any
//! language computes the same split, and it does not change between
//! releases as Rust's `DefaultHasher` may. Changing the count moves most
//! robots (no consistent hashing): a re-shard is a planned event, and the
//! estimator hands each moved robot's state over (docs/scale.md).

use std::fmt;
use std::str::FromStr;
use thiserror::Error;

/// One shard of `count`, written `index/count` (e.g. `0/2`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    index: u32,
    count: u32,
}

/// A shard that is not `INDEX/COUNT` with `0 <= INDEX < COUNT`; holds the text
/// refused.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("shard must be INDEX/COUNT with 0 <= INDEX < COUNT (e.g. 0/2), got {0:?}")]
pub struct ShardError(String);

impl Shard {
    /// Shard `index` of `count`; refused unless `index < count` (so `count` is
    /// at least 1).
    pub fn new(index: u32, count: u32) -> Result<Shard, ShardError> {
        if count == 0 || index >= count {
            return Err(ShardError(format!("{index}/{count}")));
        }
        Ok(Shard { index, count })
    }

    /// This shard's index, in `0..count`.
    pub fn index(&self) -> u32 {
        self.index
    }
    /// How many shards the fleet's robots are split over.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Whether this shard serves `robot`.
    pub fn owns(&self, robot: &str) -> bool {
        shard_of(robot, self.count) == self.index
    }
}

/// The shard of `count` that serves `robot` (`count` 0 is taken as 1).
pub fn shard_of(robot: &str, count: u32) -> u32 {
    const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let hash = robot.bytes().fold(OFFSET_BASIS, |h, b| (h ^ u64::from(b)).wrapping_mul(PRIME));
    (hash % u64::from(count.max(1))) as u32
}

impl FromStr for Shard {
    type Err = ShardError;
    fn from_str(s: &str) -> Result<Shard, ShardError> {
        let bad = || ShardError(s.to_owned());
        let (index, count) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (index.trim().parse().map_err(|_| bad())?, count.trim().parse().map_err(|_| bad())?);
        Shard::new(index, count).map_err(|_| bad())
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_hash_is_fnv1a_64_as_specified() {
        // Reference values of FNV-1a 64 (the specification's test vectors:
        // "" -> the offset basis, "a" -> 0xaf63dc4c8601ec8c).
        assert_eq!(shard_of("", u32::MAX), (0xcbf2_9ce4_8422_2325u64 % u64::from(u32::MAX)) as u32);
        assert_eq!(shard_of("a", u32::MAX), (0xaf63_dc4c_8601_ec8cu64 % u64::from(u32::MAX)) as u32);
        assert_eq!(shard_of("foobar", u32::MAX), (0x8594_4171_f739_67e8u64 % u64::from(u32::MAX)) as u32);
    }

    #[test]
    fn every_robot_has_exactly_one_shard_and_the_split_is_even() {
        let count = 4;
        let shards: Vec<Shard> = (0..count).map(|i| Shard::new(i, count).unwrap()).collect();
        let mut per_shard = [0usize; 4];
        for n in 0..4000 {
            let robot = format!("robot-{n}");
            let owners: Vec<u32> = shards.iter().filter(|s| s.owns(&robot)).map(Shard::index).collect();
            assert_eq!(owners.len(), 1, "{robot}: {owners:?}");
            per_shard[owners[0] as usize] += 1;
        }
        // 1,000 expected each; a binomial spread is about 27.
        assert!(per_shard.iter().all(|&n| (850..1150).contains(&n)), "{per_shard:?}");
    }

    #[test]
    fn shards_parse_print_and_refuse_what_is_not_one() {
        let s: Shard = "1/3".parse().unwrap();
        assert_eq!((s.index(), s.count(), s.to_string()), (1, 3, "1/3".to_owned()));
        for bad in ["3/3", "0/0", "1", "a/2", "1/2/3", "-1/2", ""] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.to_string().contains(&format!("{bad:?}")), "{bad}: {e}");
        }
        assert!(Shard::new(0, 1).unwrap().owns("anything"));
    }
}
