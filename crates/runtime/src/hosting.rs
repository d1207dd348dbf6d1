//! Which robots one ingest or estimator process serves: named robots, one
//! shard of the fleet ([`grip_proto::shard`]), or any robot up to a bound.
//! Both services take the same options, so a fleet is split the same way
//! at each stage by configuration alone.

use anyhow::{bail, Result};
use clap::Args;
use grip_proto::{check_name, Keys, Shard};

/// Which robots one ingest or estimator process serves: those listed, those
/// of one shard, or any up to a bound.
#[derive(Clone, Debug, Args)]
pub struct HostingArgs {
    /// Robots to serve (repeatable); none = every robot that publishes (of
    /// this --shard), up to --max-robots.
    #[arg(long = "robot", value_name = "NAME")]
    pub robots: Vec<String>,
    /// Serve only the robots of this shard, INDEX/COUNT (e.g. 0/2): a
    /// robot's shard is FNV-1a 64 of its name modulo COUNT, the same in
    /// every process (docs/scale.md). Not with --robot.
    #[arg(long, value_name = "INDEX/COUNT", conflicts_with = "robots")]
    pub shard: Option<Shard>,
    /// With no --robot list: most robots served at once (names beyond are refused).
    #[arg(long, default_value_t = 1000)]
    pub max_robots: usize,
}

impl Default for HostingArgs {
    /// Every robot that publishes, up to the default --max-robots.
    fn default() -> Self {
        crate::options::defaults()
    }
}

impl HostingArgs {
    /// Every robot's name is a valid key chunk, and a list and a shard are
    /// not both given (clap refuses that too; this covers code that builds
    /// the options itself).
    pub fn check(&self) -> Result<()> {
        for r in &self.robots {
            check_name("robot", r)?;
        }
        if self.shard.is_some() && !self.robots.is_empty() {
            bail!("--shard and --robot are exclusive: a shard serves whichever robots hash to it");
        }
        Ok(())
    }

    /// Whether a robot not served yet may be taken on, with `served`
    /// robots served now.
    pub fn admits(&self, robot: &str, served: usize) -> bool {
        if !self.robots.is_empty() {
            return self.robots.iter().any(|r| r == robot);
        }
        self.shard.is_none_or(|s| s.owns(robot)) && served < self.max_robots
    }

    /// Whether a message on `key` is about a robot of another shard: it
    /// arrives on the shared key and is dropped before decoding, counted,
    /// not refused.
    pub fn another_shards(&self, keys: &Keys, key: &str) -> bool {
        self.shard.is_some_and(|s| keys.robot_of(key).is_some_and(|r| !s.owns(r)))
    }

    /// The key to subscribe or answer on for `leaf`: a single listed
    /// robot's own key (what per-robot access control allows), else every
    /// robot's; a shard filters by name after the key.
    pub fn key(&self, keys: &Keys, leaf: &str) -> Result<String> {
        Ok(keys.hosted(&self.robots, leaf)?)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_default_is_every_robot_up_to_the_bound() {
        let o = HostingArgs::default();
        assert!(o.robots.is_empty() && o.shard.is_none());
        assert_eq!(o.max_robots, 1000);
    }

    #[test]
    fn a_list_a_shard_or_a_bound_decides_which_robots_are_served() {
        let listed = HostingArgs { robots: vec!["a".into()], ..Default::default() };
        assert!(listed.admits("a", 5000) && !listed.admits("b", 0));
        let bounded = HostingArgs { max_robots: 2, ..Default::default() };
        assert!(bounded.admits("x", 1) && !bounded.admits("x", 2));
        let halves: Vec<HostingArgs> =
            (0..2).map(|i| HostingArgs { shard: Some(Shard::new(i, 2).unwrap()), ..Default::default() }).collect();
        for n in 0..100 {
            let robot = format!("r{n}");
            assert_eq!(halves.iter().filter(|h| h.admits(&robot, 0)).count(), 1, "{robot}");
        }
        let keys = Keys::new("f").unwrap();
        let mine = (0..100).map(|n| format!("r{n}")).find(|r| halves[0].admits(r, 0)).unwrap();
        assert!(!halves[0].another_shards(&keys, &keys.transition(&mine).unwrap()));
        assert!(halves[1].another_shards(&keys, &keys.transition(&mine).unwrap()));
        assert!(!listed.another_shards(&keys, &keys.transition("b").unwrap()), "a list refuses, it does not drop");
        let both = HostingArgs { robots: vec!["a".into()], shard: Some(Shard::new(0, 2).unwrap()), ..Default::default() };
        assert!(both.check().unwrap_err().to_string().contains("exclusive"));
        let bad = HostingArgs { robots: vec!["a/b".into()], ..Default::default() };
        assert!(bad.check().is_err());
    }
}
