//! A robot's recorded streams, and transitions built from them.

use crate::transitions::{Accepted, BuilderConfig, TransitionBuilder};
use grip_proto::msg::{Odometry, TerrainLabel, Transition, Twist};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Odometry and applied commands as recorded (file order, warts kept), and
/// terrain labels (each holds from its stamp until the next).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RobotLog {
    /// Name of the robot the log is of.
    pub robot: String,
    /// Odometry samples in recorded order (stamps may repeat or go backwards).
    pub odometry: Vec<Odometry>,
    /// Applied velocity commands in recorded order.
    pub commands: Vec<Twist>,
    /// Terrain labels in stamp order.
    pub labels: Vec<TerrainLabel>,
}

impl RobotLog {
    /// The label in effect at `stamp` (labels in stamp order).
    pub fn terrain_at(&self, stamp: f64) -> Option<&str> {
        let after = self.labels.partition_point(|l| l.stamp <= stamp);
        after.checked_sub(1).map(|i| self.labels[i].terrain.as_str())
    }

    /// First and last odometry stamp.
    pub fn span(&self) -> Option<(f64, f64)> {
        let first = self.odometry.first()?.stamp;
        let last = self.odometry.iter().map(|o| o.stamp).fold(first, f64::max);
        Some((first, last))
    }
}

/// What building transitions from a log did with each sample.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BuildReport {
    /// Odometry samples in the log.
    pub odometry: u64,
    /// Commands in the log.
    pub commands: u64,
    /// Transitions built.
    pub transitions: u64,
    /// Odometry samples dropped, by reason (duplicate_stamp, time_backwards,
    /// implausible_jump: a reported velocity over the limits).
    pub dropped: BTreeMap<String, u64>,
    /// Places the stream was cut without a transition: after_gap,
    /// no_command (none yet, or older than `max_command_age`),
    /// command_changed, pose_jump (a transition that moved implausibly fast).
    pub breaks: BTreeMap<String, u64>,
}

/// Replays the log in time order through a [`TransitionBuilder`]. The two
/// streams are merged, each kept in its recorded order, so a stamp that
/// goes backwards in the file is seen (and dropped) as such; at equal
/// stamps the command comes first, as a plant publishes it.
pub fn build_transitions(log: &RobotLog, config: &BuilderConfig) -> (Vec<Transition>, BuildReport) {
    let mut builder = TransitionBuilder::new(&log.robot, config.clone());
    let mut report = BuildReport { odometry: log.odometry.len() as u64, commands: log.commands.len() as u64, ..Default::default() };
    let mut out = Vec::with_capacity(log.odometry.len());
    let mut commands = log.commands.iter().peekable();
    for odom in &log.odometry {
        while let Some(cmd) = commands.next_if(|c| c.stamp <= odom.stamp) {
            // A command for another robot cannot be in a one-robot log.
            let _ = builder.on_command(cmd);
        }
        let labelled;
        let odom = if odom.terrain.is_none() && !log.labels.is_empty() {
            labelled = Odometry { terrain: log.terrain_at(odom.stamp).map(str::to_owned), ..odom.clone() };
            &labelled
        } else {
            odom
        };
        let count = |map: &mut BTreeMap<String, u64>, key: &str| *map.entry(key.to_owned()).or_default() += 1;
        match builder.on_odometry(odom) {
            Ok(Accepted::Transition(t)) => out.push(t),
            Ok(Accepted::Pending) => {}
            Ok(Accepted::AfterGap) => count(&mut report.breaks, "after_gap"),
            Ok(Accepted::NoCommand) => count(&mut report.breaks, "no_command"),
            Ok(Accepted::CommandChanged) => count(&mut report.breaks, "command_changed"),
            Ok(Accepted::PoseJump { .. }) => count(&mut report.breaks, "pose_jump"),
            Ok(Accepted::ClockRestarted) => count(&mut report.breaks, "clock_restarted"),
            Err(reject) => count(&mut report.dropped, reject.reason()),
        }
    }
    report.transitions = out.len() as u64;
    (out, report)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_proto::msg::{BodyTwist, Pose2};
    use grip_proto::SCHEMA_VERSION;

    pub(crate) fn odom(t: f64, x: f64, vx: f64) -> Odometry {
        Odometry {
            schema_version: SCHEMA_VERSION,
            robot: "r".into(),
            seq: 0,
            stamp: t,
            pose: Pose2 { x, y: 0.0, yaw: 0.0 },
            twist: BodyTwist { vx, vy: 0.0, wz: 0.0 },
            terrain: None,
        }
    }

    fn log() -> RobotLog {
        let mut log = RobotLog { robot: "r".into(), ..Default::default() };
        // 1 m/s along x, 100 Hz, for 1 s; command 1 m/s from t = 0.
        log.commands.push(Twist { schema_version: SCHEMA_VERSION, robot: "r".into(), stamp: 0.0, linear: 1.0, angular: 0.0 });
        for i in 0..=100 {
            let t = f64::from(i) * 0.01;
            log.odometry.push(odom(t, t, 1.0));
        }
        log.labels.push(TerrainLabel { schema_version: SCHEMA_VERSION, robot: "r".into(), stamp: 0.5, terrain: "ice".into() });
        log
    }

    #[test]
    fn labels_hold_until_the_next() {
        let log = log();
        assert_eq!(log.terrain_at(0.2), None);
        assert_eq!(log.terrain_at(0.5), Some("ice"));
        assert_eq!(log.terrain_at(9.0), Some("ice"));
    }

    #[test]
    fn transitions_come_at_dt_with_labels_and_counted_drops() {
        let mut log = log();
        // A duplicated row and a row out of order, as real logs have.
        log.odometry.insert(10, log.odometry[9].clone());
        log.odometry.insert(40, odom(0.05, 0.05, 1.0));
        let config = BuilderConfig { tolerance: 0.05, restart_on_command_change: false, ..BuilderConfig::default() };
        let (ts, report) = build_transitions(&log, &config);
        assert_eq!(report.transitions, 10, "{report:?}");
        assert_eq!(ts.len(), 10);
        assert_eq!(report.dropped.get("duplicate_stamp"), Some(&1));
        assert_eq!(report.dropped.get("time_backwards"), Some(&1));
        for t in &ts {
            assert!((t.dt - 0.1).abs() < 1e-9 && (t.next[0] - 0.1).abs() < 1e-9, "{t:?}");
        }
        assert_eq!(ts[4].terrain, None);
        assert_eq!(ts[5].terrain.as_deref(), Some("ice"));
    }
}
