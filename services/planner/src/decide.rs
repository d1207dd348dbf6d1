//! What a robot's loop does this tick, as a pure function of what it knows.

use grip_proto::msg::Goal;
use std::time::Duration;

/// Why the planner holds a robot still. [`StopReason::label`] names the
/// `stopped.<label>` counter; [`StopReason::message`] goes in the plan summary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// No odometry has arrived for the robot.
    NoOdometry,
    /// The last odometry arrived longer ago than `--stale-after`.
    StaleOdometry,
    /// No goal, or one without waypoints.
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
    /// The reason's short name, as in the `stopped.<label>` counter.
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

    /// The reason in words, for the plan summary's `Stopped` status.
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

/// What [`decide`] tells the loop to do this tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Hold the robot still (a zero command) for this reason.
    Stop(StopReason),
    /// Within tolerance of the last waypoint.
    Reached {
        /// Index of the last waypoint in the goal.
        waypoint: usize,
    },
    /// Plan towards `waypoint` (earlier ones are reached).
    Drive {
        /// Index of the waypoint to plan towards.
        waypoint: usize,
    },
}

/// What the loop knows at a tick.
#[derive(Clone, Copy, Debug)]
pub struct Situation<'a> {
    /// Time since the last odometry arrived (local clock), if any did.
    pub odom_age: Option<Duration>,
    /// Odometry older than this stops the robot (`--stale-after`).
    pub stale_after: Duration,
    /// World position from that odometry.
    pub position: [f64; 2],
    /// The robot's current goal, if it has one.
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

/// Where the plant's run began on its own clock: the stamp its first
/// odometry sample (seq 1) had, from any two samples (their spacing gives
/// the period). A scenario's start delay counts from there, so a planner
/// that starts, or restarts, in the middle of a run does not hold its robot
/// for the delay again; a plant that restarts (its seq goes back) begins a
/// new run.
#[derive(Clone, Debug, Default)]
pub struct PlantClock {
    last: Option<(u64, f64)>,
    origin: Option<f64>,
}

impl PlantClock {
    /// Takes an odometry sample's `seq` and `stamp` (plant clock, s); a
    /// `seq` lower than the last starts a new run.
    pub fn observe(&mut self, seq: u64, stamp: f64) {
        if let Some((seq0, stamp0)) = self.last {
            if seq < seq0 {
                self.origin = None;
            } else if seq > seq0 && stamp > stamp0 && self.origin.is_none() {
                let period = (stamp - stamp0) / (seq - seq0) as f64;
                self.origin = Some(stamp - seq.saturating_sub(1) as f64 * period);
            }
        }
        self.last = Some((seq, stamp));
    }

    /// Seconds of the plant's run at `stamp`, once two samples have told.
    pub fn elapsed(&self, stamp: f64) -> Option<f64> {
        self.origin.map(|o| stamp - o)
    }

    /// Whether a goal delayed by `delay` is due at `stamp` (a zero delay
    /// is due at once).
    pub fn due(&self, delay: Duration, stamp: f64) -> bool {
        delay.is_zero() || self.elapsed(stamp).is_some_and(|t| t >= delay.as_secs_f64())
    }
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

    #[test]
    fn the_start_delay_counts_from_the_plants_first_sample() {
        let delay = Duration::from_secs(5);
        // From the start of the run: samples 1, 2, ... every 0.1 s from t = 100.
        let mut clock = PlantClock::default();
        clock.observe(1, 100.0);
        assert!(!clock.due(delay, 100.0), "one sample says nothing of the period");
        assert!(clock.due(Duration::ZERO, 100.0));
        clock.observe(2, 100.1);
        assert!(!clock.due(delay, 100.1));
        assert!(clock.due(delay, 105.0 + 1e-9));
        // Joining mid-run (a restarted planner): sample 201 is 20 s in.
        let mut late = PlantClock::default();
        late.observe(201, 120.0);
        late.observe(202, 120.1);
        assert!((late.elapsed(120.1).unwrap_or(f64::NAN) - 20.1).abs() < 1e-9);
        assert!(late.due(delay, 120.1), "the delay is long over");
        // The plant restarted (seq back to 1): a new run, a new delay.
        late.observe(1, 500.0);
        assert!(!late.due(delay, 500.0));
        late.observe(2, 500.1);
        assert!(!late.due(delay, 500.1) && late.due(delay, 505.0));
        // Resent or frozen samples give no period.
        let mut frozen = PlantClock::default();
        frozen.observe(7, 1.0);
        frozen.observe(7, 1.0);
        assert_eq!(frozen.elapsed(1.0), None);
    }
}
