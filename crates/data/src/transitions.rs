//! From an odometry stream and a command stream to transitions.
//!
//! - The command is held between its messages (zero-order hold): a
//!   transition carries the last command received before its start.
//! - Odometry is taken at the model's dt: a transition ends at the first
//!   sample at least `dt - tolerance` after its start, and its real
//!   duration goes into the message (the model accepts any dt).
//! - The pose increment is rotated into the start's body frame.
//! - Online (`restart_on_command_change`), a transition never spans a change
//!   of the applied command: when the command changes before dt has
//!   elapsed, the transition restarts at that sample. Recorded logs whose
//!   commands come faster than dt (a joystick at ~30 Hz) turn this off and
//!   hold the command in effect at the start.
//! - A command stamped exactly at the current start sample but arriving
//!   after it (a lockstep plant: odometry out, command back, then the
//!   step) is the command of the transition starting there.
//! - Duplicates, time going backwards and implausible reported velocities
//!   are dropped and counted; a gap longer than `max_gap` ends the current
//!   transition without one (never interpolated across).
//! - A pose jump (a localisation correction, an estimator glitch) is
//!   judged over a whole transition, not between neighbouring samples: at
//!   100 Hz a millimetre of pose noise already reads as metres per second,
//!   and a sample-level check would then refuse every sample after a
//!   genuine correction. A transition is dropped (counted) and the next one
//!   starts there when its pose increment implies more than `max_speed` or
//!   `max_yaw_rate`, or when it disagrees with the velocities the odometry
//!   reports at its two ends: a body-frame velocity component (vx, vy, wz)
//!   from the pose increment outside `[min, max]` of the two reported ones,
//!   widened by `pose_speed_margin` (`pose_yaw_margin`). Fast motion the
//!   odometry reports consistently (a spin on ice, driving faster than the
//!   recorded commands) is kept:
//!   the limits are physical ones, not tied to the commands (docs/data.md
//!   has the measurements on the seed authors' logs that set them).
//!
//! One file: one state machine, `TransitionBuilder`, with its settings and
//! its two outcome types; the rules above document it, and about 200 of the
//! lines are tests, one or more for each rule.

use crate::se2;
use grip_proto::msg::{Odometry, Transition, Twist, CONTROL_DIM, STATE_DIM};
use grip_proto::SCHEMA_VERSION;
use serde::{Deserialize, Serialize};

/// How a [`TransitionBuilder`] cuts the streams into transitions; kept in
/// each dataset's metadata. `Default` is the online setting (dt 0.1 s, a
/// command change restarts the transition); imports of recorded logs turn
/// `restart_on_command_change` off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BuilderConfig {
    /// The model's time step (s).
    pub dt: f64,
    /// A transition may end this early (fraction of dt) to absorb jitter.
    pub tolerance: f64,
    /// Longer silences (s) break the stream.
    pub max_gap: f64,
    /// Faster apparent motion (m/s, from pose differences or reported) is a jump.
    pub max_speed: f64,
    /// Faster yaw rate (rad/s) is a jump.
    pub max_yaw_rate: f64,
    /// A command older than this (s) at a transition's start is not used.
    pub max_command_age: f64,
    /// Restart a transition when the command changes inside it.
    pub restart_on_command_change: bool,
    /// A transition whose pose-derived body-frame velocity (m/s, vx or vy)
    /// lies further than this outside the ones reported at its ends is a
    /// pose jump.
    #[serde(default = "default_pose_speed_margin")]
    pub pose_speed_margin: f64,
    /// The same for the yaw rate (rad/s).
    #[serde(default = "default_pose_yaw_margin")]
    pub pose_yaw_margin: f64,
}

/// Above every disagreement but three on eight of the nine seed logs (the
/// 99.9th percentile at most 2.4 m/s and 2.8 rad/s at dt 0.1 s: 100 Hz pose
/// noise), below the 20 of bluebonnet/ice5's glitches (up to 13 m/s;
/// docs/data.md, "What is a glitch").
fn default_pose_speed_margin() -> f64 {
    3.0
}

fn default_pose_yaw_margin() -> f64 {
    3.0
}

impl Default for BuilderConfig {
    fn default() -> Self {
        BuilderConfig {
            dt: 0.1,
            tolerance: 0.25,
            max_gap: 0.5,
            max_speed: 10.0,
            max_yaw_rate: 10.0,
            max_command_age: 1.0,
            restart_on_command_change: true,
            pose_speed_margin: default_pose_speed_margin(),
            pose_yaw_margin: default_pose_yaw_margin(),
        }
    }
}

/// Why a sample produced nothing. `reason()` labels the counter.
#[derive(Clone, Debug, PartialEq)]
pub enum Reject {
    /// The stamp equals the last accepted sample's.
    DuplicateStamp,
    /// The stamp is earlier than the last accepted sample's.
    TimeBackwards {
        /// How far back (s, positive).
        by: f64,
    },
    /// The reported velocity is over `max_speed` or `max_yaw_rate`.
    ImplausibleJump {
        /// The reported speed (m/s) or |yaw rate| (rad/s) over the limit.
        speed: f64,
    },
    /// The message names another robot than the builder's.
    WrongRobot {
        /// The robot it names.
        got: String,
    },
}

impl Reject {
    /// The counter label: `duplicate_stamp`, `time_backwards`,
    /// `implausible_jump` or `wrong_robot`.
    pub fn reason(&self) -> &'static str {
        match self {
            Reject::DuplicateStamp => "duplicate_stamp",
            Reject::TimeBackwards { .. } => "time_backwards",
            Reject::ImplausibleJump { .. } => "implausible_jump",
            Reject::WrongRobot { .. } => "wrong_robot",
        }
    }
}

impl std::fmt::Display for Reject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reject::DuplicateStamp => write!(f, "odometry stamp equals the previous one"),
            Reject::TimeBackwards { by } => write!(f, "odometry stamp went back by {by:.4} s"),
            Reject::ImplausibleJump { speed } => write!(f, "odometry implies {speed:.1} (m/s or rad/s), over the plausible limit"),
            Reject::WrongRobot { got } => write!(f, "message names robot {got:?}"),
        }
    }
}

/// What happened to an accepted odometry sample.
#[derive(Clone, Debug, PartialEq)]
pub enum Accepted {
    /// Completed a transition.
    Transition(Transition),
    /// Stored; no transition yet (waiting for dt to elapse).
    Pending,
    /// Started afresh after a gap longer than `max_gap` (counted).
    AfterGap,
    /// No command known yet, or too old: nothing to hold.
    NoCommand,
    /// The applied command changed before dt elapsed: restarted here (counted).
    CommandChanged,
    /// The transition ending here moved implausibly fast, or its pose
    /// disagrees with its reported velocities: dropped, the next one starts
    /// here (counted). `speed`: the pose-derived speed (m/s) or yaw rate
    /// (rad/s) that failed.
    PoseJump {
        /// The pose-derived speed (m/s) or yaw rate (rad/s) that failed.
        speed: f64,
    },
    /// The publisher's clock restarted (a restarted plant stamping from 0),
    /// or the last stamp was an outlier far ahead: this sample continues the
    /// one refused just before it as `time_backwards`, so the stream is
    /// followed from here (counted).
    ClockRestarted,
}

#[derive(Clone, Debug)]
struct Start {
    odom: Odometry,
    command: Option<[f64; CONTROL_DIM]>,
}

/// Whether `value` lies more than `margin` outside the range of `ends`.
fn outside(value: f64, ends: [f64; 2], margin: f64) -> bool {
    value > ends[0].max(ends[1]) + margin || value < ends[0].min(ends[1]) - margin
}

/// Per-robot state of the transition builder.
#[derive(Clone, Debug)]
pub struct TransitionBuilder {
    robot: String,
    config: BuilderConfig,
    last: Option<Odometry>,
    start: Option<Start>,
    command: Option<(f64, [f64; CONTROL_DIM])>,
    seq: u64,
    /// Stamp of the last sample refused as `time_backwards`: the next one,
    /// if it continues this stamp, confirms that the clock restarted.
    refused_stamp: Option<f64>,
}

impl TransitionBuilder {
    /// A builder for `robot`'s streams that has seen nothing yet.
    pub fn new(robot: &str, config: BuilderConfig) -> Self {
        TransitionBuilder { robot: robot.to_owned(), config, last: None, start: None, command: None, seq: 0, refused_stamp: None }
    }

    /// Stamp of the last accepted odometry sample.
    pub fn last_stamp(&self) -> Option<f64> {
        self.last.as_ref().map(|o| o.stamp)
    }

    /// The settings it was made with.
    pub fn config(&self) -> &BuilderConfig {
        &self.config
    }

    /// Records the applied command (held until the next one).
    pub fn on_command(&mut self, cmd: &Twist) -> Result<(), Reject> {
        if cmd.robot != self.robot {
            return Err(Reject::WrongRobot { got: cmd.robot.clone() });
        }
        let c = [cmd.linear, cmd.angular];
        self.command = Some((cmd.stamp, c));
        // A lockstep plant learns the command only after it published the
        // odometry that starts the step: a command with the start's own
        // stamp is the one held from that start.
        if let Some(start) = self.start.as_mut().filter(|s| s.odom.stamp == cmd.stamp) {
            start.command = Some(c);
        }
        Ok(())
    }

    fn command_at(&self, stamp: f64) -> Option<[f64; CONTROL_DIM]> {
        let (at, c) = self.command?;
        (stamp - at <= self.config.max_command_age).then_some(c)
    }

    fn check(&self, odom: &Odometry) -> Result<(), Reject> {
        if odom.robot != self.robot {
            return Err(Reject::WrongRobot { got: odom.robot.clone() });
        }
        let c = &self.config;
        let reported = odom.twist.vx.hypot(odom.twist.vy);
        if reported > c.max_speed {
            return Err(Reject::ImplausibleJump { speed: reported });
        }
        if odom.twist.wz.abs() > c.max_yaw_rate {
            return Err(Reject::ImplausibleJump { speed: odom.twist.wz.abs() });
        }
        let Some(last) = &self.last else { return Ok(()) };
        let dt = odom.stamp - last.stamp;
        if dt == 0.0 {
            return Err(Reject::DuplicateStamp);
        }
        if dt < 0.0 {
            return Err(Reject::TimeBackwards { by: -dt });
        }
        Ok(())
    }

    /// Takes one odometry sample; a rejected sample changes nothing but the
    /// memory of a backwards stamp, so that a restarted clock (or a stamp
    /// far ahead, then normal ones) costs two samples, not the stream.
    pub fn on_odometry(&mut self, odom: &Odometry) -> Result<Accepted, Reject> {
        match self.check(odom) {
            Ok(()) => self.refused_stamp = None,
            Err(e @ Reject::TimeBackwards { .. }) => {
                let continues = self.refused_stamp.is_some_and(|r| odom.stamp > r && odom.stamp - r <= self.config.max_gap);
                if !continues {
                    self.refused_stamp = Some(odom.stamp);
                    return Err(e);
                }
                // Same robot, a new clock: start over from this sample. The
                // held command was stamped on the old clock.
                self.refused_stamp = None;
                self.command = None;
                self.last = Some(odom.clone());
                self.start = Some(Start { odom: odom.clone(), command: None });
                return Ok(Accepted::ClockRestarted);
            }
            Err(e) => return Err(e),
        }
        let gap = self.last.as_ref().is_some_and(|l| odom.stamp - l.stamp > self.config.max_gap);
        self.last = Some(odom.clone());
        let start = match self.start.take() {
            Some(s) if !gap => s,
            _ => {
                self.start = Some(Start { odom: odom.clone(), command: self.command_at(odom.stamp) });
                return Ok(if gap { Accepted::AfterGap } else { Accepted::Pending });
            }
        };
        let elapsed = odom.stamp - start.odom.stamp;
        if elapsed < self.config.dt * (1.0 - self.config.tolerance) {
            let now = self.command_at(odom.stamp);
            if self.config.restart_on_command_change && now != start.command {
                self.start = Some(Start { odom: odom.clone(), command: now });
                return Ok(Accepted::CommandChanged);
            }
            self.start = Some(start);
            return Ok(Accepted::Pending);
        }
        self.start = Some(Start { odom: odom.clone(), command: self.command_at(odom.stamp) });
        let Some(command) = start.command else { return Ok(Accepted::NoCommand) };
        let (a, b, c) = (&start.odom, odom, &self.config);
        // The pose increment in the start's body frame, as velocities, against
        // the body-frame velocities reported at the two ends (between which
        // a steady acceleration keeps it; turning bends it by ~v w dt / 2).
        let [dx, dy, dyaw] = se2::relative([a.pose.x, a.pose.y, a.pose.yaw], [b.pose.x, b.pose.y, b.pose.yaw]).map(|d| d / elapsed);
        let speed = dx.hypot(dy);
        let moved_otherwise =
            outside(dx, [a.twist.vx, b.twist.vx], c.pose_speed_margin) || outside(dy, [a.twist.vy, b.twist.vy], c.pose_speed_margin);
        if speed > c.max_speed || moved_otherwise {
            return Ok(Accepted::PoseJump { speed });
        }
        if dyaw.abs() > c.max_yaw_rate || outside(dyaw, [a.twist.wz, b.twist.wz], c.pose_yaw_margin) {
            return Ok(Accepted::PoseJump { speed: dyaw.abs() });
        }
        self.seq += 1;
        Ok(Accepted::Transition(self.transition(&start.odom, odom, command, elapsed)))
    }

    fn transition(&self, a: &Odometry, b: &Odometry, command: [f64; CONTROL_DIM], dt: f64) -> Transition {
        let [dx, dy, dyaw] = se2::relative([a.pose.x, a.pose.y, a.pose.yaw], [b.pose.x, b.pose.y, b.pose.yaw]);
        let state: [f64; STATE_DIM] = [0.0, 0.0, 0.0, a.twist.vx, a.twist.vy, a.twist.wz];
        let next: [f64; STATE_DIM] = [dx, dy, dyaw, b.twist.vx, b.twist.vy, b.twist.wz];
        Transition {
            schema_version: SCHEMA_VERSION,
            robot: self.robot.clone(),
            seq: self.seq,
            stamp: a.stamp,
            dt,
            state: state.to_vec(),
            control: command.to_vec(),
            next: next.to_vec(),
            terrain: a.terrain.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use grip_proto::msg::{BodyTwist, Pose2};

    fn odom(t: f64, x: f64, y: f64, yaw: f64, vx: f64) -> Odometry {
        Odometry {
            schema_version: SCHEMA_VERSION,
            robot: "r".into(),
            seq: 0,
            stamp: t,
            pose: Pose2 { x, y, yaw },
            twist: BodyTwist { vx, vy: 0.0, wz: 0.0 },
            terrain: Some("grass".into()),
        }
    }

    fn cmd(t: f64, v: f64) -> Twist {
        Twist { schema_version: SCHEMA_VERSION, robot: "r".into(), stamp: t, linear: v, angular: 0.0 }
    }

    fn builder() -> TransitionBuilder {
        let mut b = TransitionBuilder::new("r", BuilderConfig::default());
        b.on_command(&cmd(0.0, 1.0)).unwrap();
        b
    }

    #[test]
    fn builds_body_frame_transitions_at_dt() {
        let mut b = builder();
        // Heading +90 degrees: moving +y in the world is +x in the body.
        let yaw = std::f64::consts::PI / 2.0;
        assert_eq!(b.on_odometry(&odom(0.00, 1.0, 1.0, yaw, 1.0)).unwrap(), Accepted::Pending);
        assert_eq!(b.on_odometry(&odom(0.05, 1.0, 1.05, yaw, 1.0)).unwrap(), Accepted::Pending);
        let Accepted::Transition(t) = b.on_odometry(&odom(0.10, 1.0, 1.1, yaw, 1.0)).unwrap() else { panic!() };
        assert!((t.dt - 0.1).abs() < 1e-12);
        assert!((t.next[0] - 0.1).abs() < 1e-9 && t.next[1].abs() < 1e-9, "{:?}", t.next);
        assert_eq!(t.control, vec![1.0, 0.0]);
        assert_eq!(t.terrain.as_deref(), Some("grass"));
        assert_eq!(t.seq, 1);
    }

    #[test]
    fn command_is_held_from_the_transition_start() {
        let mut b = builder();
        b.on_odometry(&odom(0.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
        // A new command at the end sample applies after it: the transition stands.
        b.on_command(&cmd(0.1, -0.5)).unwrap();
        let Accepted::Transition(t) = b.on_odometry(&odom(0.1, 0.0, 0.0, 0.0, 0.0)).unwrap() else { panic!() };
        assert_eq!(t.control[0], 1.0, "the command in effect at the start is held");
        let Accepted::Transition(t) = b.on_odometry(&odom(0.2, 0.0, 0.0, 0.0, 0.0)).unwrap() else { panic!() };
        assert_eq!(t.control[0], -0.5);
    }

    #[test]
    fn a_command_stamped_at_the_start_but_arriving_after_it_is_held() {
        let mut b = builder();
        b.on_odometry(&odom(0.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
        b.on_command(&cmd(0.0, 0.7)).unwrap();
        let Accepted::Transition(t) = b.on_odometry(&odom(0.1, 0.0, 0.0, 0.0, 0.0)).unwrap() else { panic!() };
        assert_eq!(t.control[0], 0.7);
        // Stamped after the start: a change inside the step, which restarts it.
        b.on_command(&cmd(0.15, 0.2)).unwrap();
        assert_eq!(b.on_odometry(&odom(0.15, 0.0, 0.0, 0.0, 0.0)).unwrap(), Accepted::CommandChanged);
    }

    #[test]
    fn a_command_change_inside_a_step_restarts_it() {
        let mut b = builder();
        b.on_odometry(&odom(0.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
        b.on_command(&cmd(0.05, 0.3)).unwrap();
        assert_eq!(b.on_odometry(&odom(0.05, 0.0, 0.0, 0.0, 0.0)).unwrap(), Accepted::CommandChanged);
        assert_eq!(b.on_odometry(&odom(0.10, 0.0, 0.0, 0.0, 0.0)).unwrap(), Accepted::Pending);
        let Accepted::Transition(t) = b.on_odometry(&odom(0.15, 0.0, 0.0, 0.0, 0.0)).unwrap() else { panic!() };
        assert_eq!((t.stamp, t.control[0]), (0.05, 0.3));
    }

    #[test]
    fn offline_logs_hold_the_start_command_across_changes() {
        let mut b = TransitionBuilder::new("r", BuilderConfig { restart_on_command_change: false, ..BuilderConfig::default() });
        b.on_command(&cmd(0.0, 1.0)).unwrap();
        b.on_odometry(&odom(0.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
        b.on_command(&cmd(0.05, 0.3)).unwrap();
        assert_eq!(b.on_odometry(&odom(0.05, 0.0, 0.0, 0.0, 0.0)).unwrap(), Accepted::Pending);
        let Accepted::Transition(t) = b.on_odometry(&odom(0.10, 0.0, 0.0, 0.0, 0.0)).unwrap() else { panic!() };
        assert_eq!((t.stamp, t.control[0]), (0.0, 1.0));
    }

    #[test]
    fn bad_samples_are_refused_without_changing_state() {
        let mut b = builder();
        b.on_odometry(&odom(1.0, 0.0, 0.0, 0.0, 1.0)).unwrap();
        let before = format!("{b:?}");
        assert_eq!(b.on_odometry(&odom(1.0, 0.0, 0.0, 0.0, 1.0)).unwrap_err(), Reject::DuplicateStamp);
        assert_eq!(b.on_odometry(&odom(1.05, 0.0, 0.0, 0.0, 50.0)).unwrap_err().reason(), "implausible_jump");
        let mut other = odom(1.05, 0.0, 0.0, 0.0, 1.0);
        other.robot = "s".into();
        assert_eq!(b.on_odometry(&other).unwrap_err().reason(), "wrong_robot");
        assert_eq!(format!("{b:?}"), before);
        // A late sample is refused and only remembered: the stream goes on.
        assert_eq!(b.on_odometry(&odom(0.9, 0.0, 0.0, 0.0, 1.0)).unwrap_err().reason(), "time_backwards");
        assert!(b.on_odometry(&odom(1.05, 0.0, 0.0, 0.0, 1.0)).is_ok());
        assert_eq!(b.on_odometry(&odom(0.95, 0.0, 0.0, 0.0, 1.0)).unwrap_err().reason(), "time_backwards", "1.05 cleared 0.9");
    }

    /// Feeds a moving robot at 10 Hz from `t0` with a command at every
    /// sample; returns how many transitions came out.
    fn drive(b: &mut TransitionBuilder, t0: f64, n: usize) -> usize {
        (0..n)
            .filter(|i| {
                let t = t0 + 0.1 * *i as f64;
                let got = b.on_odometry(&odom(t, t, 0.0, 0.0, 1.0));
                b.on_command(&cmd(t, 1.0)).unwrap();
                matches!(got, Ok(Accepted::Transition(_)))
            })
            .count()
    }

    #[test]
    fn a_restarted_clock_costs_two_samples_not_the_stream() {
        let mut b = builder();
        assert_eq!(drive(&mut b, 100.0, 10), 9);
        // The plant restarts and stamps from 0 again.
        assert_eq!(b.on_odometry(&odom(0.0, 0.0, 0.0, 0.0, 1.0)).unwrap_err().reason(), "time_backwards");
        assert_eq!(b.on_odometry(&odom(0.1, 0.1, 0.0, 0.0, 1.0)).unwrap(), Accepted::ClockRestarted);
        b.on_command(&cmd(0.1, 1.0)).unwrap();
        let Accepted::Transition(t) = b.on_odometry(&odom(0.2, 0.2, 0.0, 0.0, 1.0)).unwrap() else {
            panic!("no transition after the restart")
        };
        assert!((t.stamp - 0.1).abs() < 1e-12 && t.control == [1.0, 0.0]);
    }

    #[test]
    fn a_stamp_far_ahead_does_not_wedge_the_stream() {
        let mut b = builder();
        drive(&mut b, 1.0, 5);
        assert_eq!(b.on_odometry(&odom(1e300, 1.5, 0.0, 0.0, 1.0)).unwrap(), Accepted::AfterGap);
        assert_eq!(b.on_odometry(&odom(1.5, 1.5, 0.0, 0.0, 1.0)).unwrap_err().reason(), "time_backwards");
        assert_eq!(b.on_odometry(&odom(1.6, 1.6, 0.0, 0.0, 1.0)).unwrap(), Accepted::ClockRestarted);
        assert_eq!(drive(&mut b, 1.7, 5), 4, "transitions flow again");
    }

    #[test]
    fn a_pose_jump_drops_its_transition_only() {
        let mut b = builder();
        b.on_odometry(&odom(0.0, 0.0, 0.0, 0.0, 1.0)).unwrap();
        // Pose noise between 100 Hz neighbours is not judged on its own.
        assert_eq!(b.on_odometry(&odom(0.01, 0.05, 0.0, 0.0, 1.0)).unwrap(), Accepted::Pending);
        let Accepted::PoseJump { speed } = b.on_odometry(&odom(0.1, 2.0, 0.0, 0.0, 1.0)).unwrap() else { panic!() };
        assert!((speed - 20.0).abs() < 1e-9);
        // The stream goes on from the corrected pose.
        let Accepted::Transition(t) = b.on_odometry(&odom(0.2, 2.1, 0.0, 0.0, 1.0)).unwrap() else { panic!() };
        assert!((t.next[0] - 0.1).abs() < 1e-9);
    }

    #[test]
    fn a_pose_that_disagrees_with_the_reported_velocity_is_a_jump() {
        // 0.6 m in 0.1 s is under the 10 m/s limit, but the odometry says 1 m/s.
        let mut b = builder();
        b.on_odometry(&odom(0.0, 0.0, 0.0, 0.0, 1.0)).unwrap();
        let Accepted::PoseJump { speed } = b.on_odometry(&odom(0.1, 0.6, 0.0, 0.0, 1.0)).unwrap() else { panic!() };
        assert!((speed - 6.0).abs() < 1e-9);
        // A pose that stands still while both ends report 5 m/s.
        b.on_odometry(&odom(0.2, 0.6, 0.0, 0.0, 5.0)).unwrap();
        let Accepted::PoseJump { speed } = b.on_odometry(&odom(0.3, 0.6, 0.0, 0.0, 5.0)).unwrap() else { panic!() };
        assert_eq!(speed, 0.0);
        // Slowing from 5 to 3 m/s while the pose moves 0.2 m: within the margin.
        let Accepted::Transition(t) = b.on_odometry(&odom(0.4, 0.8, 0.0, 0.0, 3.0)).unwrap() else { panic!() };
        assert!((t.next[0] - 0.2).abs() < 1e-9 && t.next[3] == 3.0);
    }

    #[test]
    fn a_fast_spin_the_odometry_reports_consistently_is_kept() {
        // 4 rad/s while the command asks for none: slip on ice, not a glitch.
        let mut b = builder();
        let spin = |t: f64| Odometry { twist: BodyTwist { vx: 0.0, vy: 0.0, wz: 4.0 }, ..odom(t, 0.0, 0.0, 4.0 * t, 0.0) };
        b.on_odometry(&spin(0.0)).unwrap();
        let Accepted::Transition(t) = b.on_odometry(&spin(0.1)).unwrap() else { panic!() };
        assert!((t.next[2] - 0.4).abs() < 1e-9 && t.control == [1.0, 0.0]);
        // The same yaw with the odometry reporting no turn at either end is a jump.
        let still = |t: f64| odom(t, 0.0, 0.0, 4.0 * t, 0.0);
        assert!(matches!(b.on_odometry(&still(0.2)).unwrap(), Accepted::Transition(_)), "4 rad/s at one end");
        let Accepted::PoseJump { speed } = b.on_odometry(&still(0.3)).unwrap() else { panic!() };
        assert!((speed - 4.0).abs() < 1e-9);
    }

    #[test]
    fn gaps_are_not_bridged() {
        let mut b = builder();
        b.on_odometry(&odom(0.0, 0.0, 0.0, 0.0, 1.0)).unwrap();
        b.on_command(&cmd(2.0, 1.0)).unwrap();
        assert_eq!(b.on_odometry(&odom(2.0, 2.0, 0.0, 0.0, 1.0)).unwrap(), Accepted::AfterGap);
        let Accepted::Transition(t) = b.on_odometry(&odom(2.1, 2.1, 0.0, 0.0, 1.0)).unwrap() else { panic!() };
        assert!((t.stamp - 2.0).abs() < 1e-12);
    }

    #[test]
    fn no_transition_without_a_command() {
        let mut b = TransitionBuilder::new("r", BuilderConfig::default());
        b.on_odometry(&odom(0.0, 0.0, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!(b.on_odometry(&odom(0.1, 0.0, 0.0, 0.0, 0.0)).unwrap(), Accepted::NoCommand);
    }
}
