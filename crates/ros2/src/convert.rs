//! ROS 2 messages <-> grip's. What comes in is checked like any grip
//! message ([`grip_proto::wire::check`]: finite numbers, names, sizes), so
//! a NaN pose from a ROS robot is refused exactly as one from a grip plant.

use crate::cdr::{self, CdrError, Ros2Odometry, Ros2Path, Ros2PoseStamped, Ros2Twist, Ros2TwistStamped, Stamp};
use crate::config::CmdType;
use crate::types::{RosType, TWIST, TWIST_STAMPED};
use crate::Refusal;
use grip_proto::msg::{BodyTwist, Goal, Odometry, Pose2, Twist};
use grip_proto::wire::check;
use grip_proto::SCHEMA_VERSION;

fn refused(topic: &str, e: impl std::fmt::Display, reason: &'static str) -> Refusal {
    Refusal::new(reason, format!("{topic}: {e}"))
}

fn bad_cdr(topic: &str) -> impl Fn(CdrError) -> Refusal + '_ {
    move |e| refused(topic, e, "bad_cdr")
}

fn checked<M: grip_proto::Message>(topic: &str, m: M) -> Result<M, Refusal> {
    check(m).map_err(|e| refused(topic, &e, e.reason()))
}

/// `nav_msgs/Odometry` as grip's odometry of `robot`. ROS odometry has no
/// sequence number: `seq` is the attachment's, or the receiver's count.
pub fn odometry(robot: &str, topic: &str, bytes: &[u8], seq: u64) -> Result<Odometry, Refusal> {
    let o: Ros2Odometry = cdr::decode_odometry(bytes).map_err(bad_cdr(topic))?;
    let odom = Odometry {
        schema_version: SCHEMA_VERSION,
        robot: robot.to_owned(),
        seq,
        stamp: o.stamp.seconds(),
        pose: Pose2 { x: o.position[0], y: o.position[1], yaw: o.yaw() },
        twist: BodyTwist { vx: o.linear[0], vy: o.linear[1], wz: o.angular[2] },
        terrain: None,
    };
    checked(topic, odom)
}

/// A command the robot applied (`Twist` or `TwistStamped`, as the key or
/// the robots file says) as grip's. A plain `Twist` has no stamp: it is
/// given `unstamped_at`, the receiver's time on the odometry clock.
pub fn applied_command(robot: &str, topic: &str, ty: &RosType, bytes: &[u8], unstamped_at: f64) -> Result<Twist, Refusal> {
    let (stamp, t) = if ty == &TWIST_STAMPED {
        let s = cdr::decode_twist_stamped(bytes).map_err(bad_cdr(topic))?;
        (s.stamp.seconds(), s.twist)
    } else {
        (unstamped_at, cdr::decode_twist(bytes).map_err(bad_cdr(topic))?)
    };
    let twist = Twist { schema_version: SCHEMA_VERSION, robot: robot.to_owned(), stamp, linear: t.linear[0], angular: t.angular[2] };
    checked(topic, twist)
}

/// RViz's "2D Goal Pose" (`geometry_msgs/PoseStamped`) as a one-waypoint
/// goal. It must be in the robot's odometry frame: grip plans there, and
/// without tf it cannot move a pose from `map` into `odom`.
pub fn goal(robot: &str, topic: &str, bytes: &[u8], odom_frame: &str, tolerance: f64) -> Result<Goal, Refusal> {
    let p = cdr::decode_pose_stamped(bytes).map_err(bad_cdr(topic))?;
    if !p.frame_id.is_empty() && p.frame_id != odom_frame {
        let detail = format!("{topic}: goal in frame {:?}; grip plans in the odometry frame {odom_frame:?} (set odom_frame)", p.frame_id);
        return Err(Refusal::new("wrong_frame", detail));
    }
    let goal = Goal { schema_version: SCHEMA_VERSION, robot: robot.to_owned(), waypoints: vec![[p.position[0], p.position[1]]], tolerance };
    checked(topic, goal)
}

/// The terrain label a robot publishes as `std_msgs/String`.
pub fn terrain(topic: &str, bytes: &[u8]) -> Result<String, Refusal> {
    let label = cdr::decode_string(bytes).map_err(bad_cdr(topic))?;
    grip_proto::check_name("terrain", &label).map_err(|e| refused(topic, e, "invalid_field"))?;
    Ok(label)
}

/// The command grip sends, as the robot takes it.
pub fn command(cmd_type: CmdType, linear: f64, angular: f64, stamp: f64, base_frame: &str) -> Vec<u8> {
    let twist = Ros2Twist { linear: [linear, 0.0, 0.0], angular: [0.0, 0.0, angular] };
    match cmd_type {
        CmdType::Twist => cdr::encode_twist(&twist),
        CmdType::TwistStamped => {
            cdr::encode_twist_stamped(&Ros2TwistStamped { stamp: Stamp::from_seconds(stamp), frame_id: base_frame.to_owned(), twist })
        }
    }
}

/// The planner's nominal path (x, y per step) as `nav_msgs/Path`, each
/// pose facing the next.
pub fn path(nominal: &[[f64; 2]], stamp: f64, odom_frame: &str) -> Vec<u8> {
    let stamp = Stamp::from_seconds(stamp);
    let poses = nominal
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let (a, b) = if i + 1 < nominal.len() { (p, &nominal[i + 1]) } else { (&nominal[i.saturating_sub(1)], p) };
            let yaw = (b[1] - a[1]).atan2(b[0] - a[0]);
            Ros2PoseStamped { stamp, frame_id: odom_frame.to_owned(), position: [p[0], p[1], 0.0], orientation: cdr::yaw_quaternion(yaw) }
        })
        .collect();
    cdr::encode_path(&Ros2Path { stamp, frame_id: odom_frame.to_owned(), poses })
}

/// The types a `cmd_vel` topic may carry when grip reads it: the robots
/// file's first, then the other (rmw_zenoh keys say which arrived).
pub fn command_types(configured: CmdType) -> [&'static RosType; 2] {
    match configured {
        CmdType::Twist => [&TWIST, &TWIST_STAMPED],
        CmdType::TwistStamped => [&TWIST_STAMPED, &TWIST],
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn odom_bytes(x: f64) -> Vec<u8> {
        cdr::encode_odometry(&Ros2Odometry {
            stamp: Stamp { sec: 10, nanosec: 0 },
            frame_id: "odom".into(),
            child_frame_id: "base_link".into(),
            position: [x, 2.0, 0.0],
            orientation: cdr::yaw_quaternion(0.3),
            pose_covariance: [0.0; 36],
            linear: [0.5, 0.0, 0.0],
            angular: [0.0, 0.0, 0.1],
            twist_covariance: [0.0; 36],
        })
    }

    #[test]
    fn odometry_becomes_grips_and_nan_is_refused_as_anywhere() {
        let o = odometry("bot", "/b/odom", &odom_bytes(1.0), 4).unwrap();
        assert_eq!((o.seq, o.stamp, o.pose.x), (4, 10.0, 1.0));
        assert!((o.pose.yaw - 0.3).abs() < 1e-12);
        let err = odometry("bot", "/b/odom", &odom_bytes(f64::NAN), 5).unwrap_err();
        assert_eq!(err.reason, "invalid_field");
        assert!(err.detail.starts_with("/b/odom: "), "{err}");
        assert_eq!(odometry("bot", "/b/odom", &[0, 1, 0, 0, 1], 5).unwrap_err().reason, "bad_cdr");
    }

    #[test]
    fn commands_out_and_in_agree() {
        for ty in [CmdType::Twist, CmdType::TwistStamped] {
            let bytes = command(ty, 0.7, -0.2, 12.25, "base_link");
            let back = applied_command("bot", "/b/cmd_vel", ty.ros_type(), &bytes, 99.0).unwrap();
            assert_eq!((back.linear, back.angular), (0.7, -0.2));
            assert_eq!(back.stamp, if ty == CmdType::Twist { 99.0 } else { 12.25 });
        }
    }

    #[test]
    fn goals_must_be_in_the_odometry_frame() {
        let pose = |frame: &str| {
            cdr::encode_pose_stamped(&Ros2PoseStamped {
                stamp: Stamp { sec: 1, nanosec: 0 },
                frame_id: frame.into(),
                position: [5.0, -1.0, 0.0],
                orientation: [0.0, 0.0, 0.0, 1.0],
            })
        };
        assert_eq!(goal("bot", "/b/goal_pose", &pose("odom"), "odom", 0.5).unwrap().waypoints, vec![[5.0, -1.0]]);
        assert_eq!(goal("bot", "/b/goal_pose", &pose("map"), "odom", 0.5).unwrap_err().reason, "wrong_frame");
        let path = cdr::decode_path(&path(&[[0.0, 0.0], [1.0, 1.0], [2.0, 1.0]], 3.0, "odom")).unwrap();
        assert_eq!(path.poses.len(), 3);
        assert!((path.poses[0].yaw() - std::f64::consts::FRAC_PI_4).abs() < 1e-9 && path.poses[2].yaw().abs() < 1e-9);
    }
}
