//! What a robot's loop does this tick, as a pure function of what it knows.

use grip_proto::msg::Goal;
use std::time::Duration;

/// Why the planner holds a robot still. [`StopReason::label`] names the
/// `stopped.<label>` counter; [`StopReason::message`] goes in the plan summary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    NoOdometry,
    StaleOdometry,
    NoGoal,
    /// The model has no average function and no estimate has arrived:
    /// alpha = 0 would predict no motion at all.
    NoCoefficients,
    /// The last estimate (or adapted weights) is older than
    /// `--coeffs-max-age`, and the planner is not to fall back on the
    /// model's average function (`--stale-coeffs stop`, or it has none).
    StaleCoefficients,
    /// MPPI failed or its nominal left the finite numbers.
    PlanFailed,
}

impl StopReason {
    pub fn label(self) -> &'static str {
        match self {
            StopReason::NoOdometry => "no_odometry",
            StopReason::StaleOdometry => "stale_odometry",
            StopReason::NoGoal => "no_goal",
            StopReason::NoCoefficients => "no_coefficients",
            StopReason::StaleCoefficients => "stale_coefficients",
            StopReason::PlanFailed => "plan_failed",
        }
    }

    pub fn message(self) -> &'static str {
        match self {
            StopReason::NoOdometry => "no odometry yet",
            StopReason::StaleOdometry => "stale odometry",
            StopReason::NoGoal => "no goal",
            StopReason::NoCoefficients => "no coefficients yet",
            StopReason::StaleCoefficients => "stale coefficients",
            StopReason::PlanFailed => "planning failed",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    Stop(StopReason),
    /// Within tolerance of the last waypoint.
    Reached {
        waypoint: usize,
    },
    /// Plan towards `waypoint` (earlier ones are reached).
    Drive {
        waypoint: usize,
    },
}

/// What the loop knows at a tick.
#[derive(Clone, Copy, Debug)]
pub struct Situation<'a> {
    /// Time since the last odometry arrived (local clock), if any did.
    pub odom_age: Option<Duration>,
    pub stale_after: Duration,
    /// World position from that odometry.
    pub position: [f64; 2],
    pub goal: Option<&'a Goal>,
    /// Index of the waypoint driven to last tick.
    pub waypoint: usize,
    /// An estimate arrived, or the model's average function makes alpha = 0 usable.
    pub coefficients_ready: bool,
    /// The last estimate is too old and there is nothing to fall back on.
    pub coefficients_stale: bool,
}

/// Waypoints are taken in order: every one within tolerance is passed, the
/// last one ends the goal. Reaching is checked before the coefficients, so a
/// robot at its goal reports that rather than what it lacks to drive.
pub fn decide(s: &Situation<'_>) -> Decision {
    let Some(age) = s.odom_age else { return Decision::Stop(StopReason::NoOdometry) };
    if age > s.stale_after {
        return Decision::Stop(StopReason::StaleOdometry);
    }
    let Some(goal) = s.goal else { return Decision::Stop(StopReason::NoGoal) };
    let Some(last) = goal.waypoints.len().checked_sub(1) else { return Decision::Stop(StopReason::NoGoal) };
    let within = |i: usize| {
        let [x, y] = goal.waypoints[i];
        (s.position[0] - x).hypot(s.position[1] - y) <= goal.tolerance
    };
    let mut waypoint = s.waypoint.min(last);
    while waypoint < last && within(waypoint) {
        waypoint += 1;
    }
    if waypoint == last && within(last) {
        return Decision::Reached { waypoint };
    }
    if !s.coefficients_ready {
        return Decision::Stop(StopReason::NoCoefficients);
    }
    if s.coefficients_stale {
        return Decision::Stop(StopReason::StaleCoefficients);
    }
    Decision::Drive { waypoint }
}

#[cfg(test)]
mod tests {
    use super::*;
    use grip_proto::SCHEMA_VERSION;

    fn goal() -> Goal {
        Goal { schema_version: SCHEMA_VERSION, robot: "a".into(), waypoints: vec![[5.0, 0.0], [5.0, 5.0]], tolerance: 0.5 }
    }

    fn situation(goal: Option<&Goal>) -> Situation<'_> {
        Situation {
            odom_age: Some(Duration::from_millis(50)),
            stale_after: Duration::from_millis(500),
            position: [0.0, 0.0],
            goal,
            waypoint: 0,
            coefficients_ready: true,
            coefficients_stale: false,
        }
    }

    #[test]
    fn missing_or_stale_inputs_stop_the_robot() {
        let g = goal();
        assert_eq!(decide(&Situation { odom_age: None, ..situation(Some(&g)) }), Decision::Stop(StopReason::NoOdometry));
        let stale = Situation { odom_age: Some(Duration::from_millis(501)), ..situation(Some(&g)) };
        assert_eq!(decide(&stale), Decision::Stop(StopReason::StaleOdometry));
        assert_eq!(decide(&situation(None)), Decision::Stop(StopReason::NoGoal));
        let no_alpha = Situation { coefficients_ready: false, ..situation(Some(&g)) };
        assert_eq!(decide(&no_alpha), Decision::Stop(StopReason::NoCoefficients));
        let old_alpha = Situation { coefficients_stale: true, ..situation(Some(&g)) };
        assert_eq!(decide(&old_alpha), Decision::Stop(StopReason::StaleCoefficients));
        assert_eq!(decide(&situation(Some(&g))), Decision::Drive { waypoint: 0 });
    }

    #[test]
    fn waypoints_are_passed_in_order_and_the_last_one_ends_it() {
        let g = goal();
        let at_first = Situation { position: [5.2, 0.3], ..situation(Some(&g)) };
        assert_eq!(decide(&at_first), Decision::Drive { waypoint: 1 });
        // Once passed, a waypoint stays passed even when the robot drifts back.
        let back = Situation { position: [0.0, 0.0], waypoint: 1, ..situation(Some(&g)) };
        assert_eq!(decide(&back), Decision::Drive { waypoint: 1 });
        let at_last = Situation { position: [5.0, 4.6], waypoint: 1, coefficients_ready: false, ..situation(Some(&g)) };
        assert_eq!(decide(&at_last), Decision::Reached { waypoint: 1 });
        // The last waypoint without the first still ends the goal only in order.
        let skipped = Situation { position: [5.0, 4.6], ..situation(Some(&g)) };
        assert_eq!(decide(&skipped), Decision::Drive { waypoint: 0 });
        // An index from a longer, older goal is clamped.
        let old = Situation { waypoint: 7, ..situation(Some(&g)) };
        assert_eq!(decide(&old), Decision::Drive { waypoint: 1 });
    }
}
