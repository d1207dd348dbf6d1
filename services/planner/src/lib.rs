//! # grip-planner: MPPI over the adapted model, one loop per robot
//!
//! For each robot it drives, the planner keeps the latest odometry, the
//! latest coefficient estimate alpha of its function-encoder model, and a
//! goal (waypoints from the bus, or from the scenario after the robot's
//! start delay). At a fixed rate it decides ([`decide()`]) whether to stop
//! (stale or missing odometry, no goal, no usable coefficients), report the
//! goal reached, or plan: one [`grip_mppi::Mppi`] iteration over
//! [`FeDynamics`] (the model rolled out in the world frame with the current
//! alpha) against [`GoalCost`]. It publishes the first command as a `Twist`
//! on `cmd` and a `PlanSummary` on `plan` every tick, a zero command
//! whenever it does not plan.
//!
//! With `--uncertainty` it plans with the estimate's covariance P as well:
//! MPPI over sigma points of N(alpha, P) (expected cost or CVaR), or the
//! speed limit lowered by trace P, and says so in `PlanSummary::uncertainty`.
//!
//! Until the first estimate arrives alpha = 0, which is the model's average
//! function alone: a usable mean model. Without an average function alpha
//! = 0 predicts no motion, so the robot waits ("no coefficients yet").
//! Estimates for another model (id or coefficient count) are refused.
//!
//! A goal equal to the one it has (same waypoints and tolerance; RViz
//! clicked twice, a ROS goal sender repeating itself) changes nothing: the
//! robot keeps its progress and MPPI its warm start.
//!
//! Counters: `odom.received`, `coeffs.received`, `goal.received`,
//! `goal.unchanged`, `iterations`, `stopped.<reason>` (one per stopped tick), `rejected.<reason>`;
//! gauges `iteration_ms.last`, `iteration_ms.max`. Health turns degraded
//! when an iteration takes longer than the period.

#![warn(missing_docs)]

pub mod cost;
pub mod decide;
pub mod options;
mod ros2;
mod service;

pub use cost::{CostWeights, GoalCost};
pub use decide::{decide, Decision, Situation, StopReason};
pub use grip_rollout::FeDynamics;
pub use options::{PlannerOptions, StaleCoeffs, Uncertainty};
pub use service::run;
