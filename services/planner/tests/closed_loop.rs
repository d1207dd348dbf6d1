//! The planner's pieces in a loop without the bus: the default options'
//! MPPI over `FeDynamics` (a linear-vehicle model) with `GoalCost`, driving
//! the analytic skid-steer plant on grass around the demo's obstacle.
#![allow(clippy::unwrap_used)]

mod common;

use grip_mppi::Mppi;
use grip_planner::{decide, Decision, FeDynamics, GoalCost, PlannerOptions, Situation};
use grip_proto::msg::Goal;
use grip_world::{Obstacle, SkidParams, SkidSteer, VehicleState};
use std::sync::Arc;
use std::time::Duration;

#[test]
fn drives_around_the_obstacle_to_the_goal() {
    let opts = PlannerOptions::new("unused");
    let mut mppi = Mppi::new(opts.mppi_config(0).unwrap(), 2).unwrap();
    let mut dynamics = FeDynamics::new(Arc::new(common::linear_vehicle(true)), opts.samples).unwrap();
    let obstacle = Obstacle { center: [5.0, 0.2], radius: 1.0 };
    let goal = Goal { schema_version: 1, robot: "a".into(), waypoints: vec![[10.0, 0.0]], tolerance: 0.5 };
    let plant = SkidSteer::new(SkidParams::default());
    let mut s = VehicleState::default();
    let (mut clearance, mut reached_at, mut waypoint) = (f64::INFINITY, None, 0);
    for step in 0..200 {
        let situation = Situation {
            odom_age: Some(Duration::ZERO),
            stale_after: opts.stale_after(),
            position: [s.x, s.y],
            goal: Some(&goal),
            waypoint,
            coefficients_ready: true,
            coefficients_stale: false,
        };
        let command = match decide(&situation) {
            Decision::Drive { waypoint: w } => {
                waypoint = w;
                let cost = GoalCost::new(goal.waypoints[w], std::slice::from_ref(&obstacle), opts.cost_weights());
                let x0 = [s.x, s.y, s.yaw, s.vx, s.vy, s.wz].map(|v| v as f32);
                let plan = mppi.plan(&x0, &mut dynamics, &cost).unwrap();
                assert!(plan.cost.is_finite());
                [f64::from(plan.command[0]), f64::from(plan.command[1])]
            }
            Decision::Reached { .. } => {
                reached_at = Some(step);
                break;
            }
            Decision::Stop(reason) => panic!("stopped: {reason:?}"),
        };
        s = plant.step(&s, command[0], command[1], 0.9, 0.1);
        clearance = clearance.min((s.x - obstacle.center[0]).hypot(s.y - obstacle.center[1]));
    }
    assert!(clearance > obstacle.radius, "hit the obstacle: clearance {clearance:.2}");
    let steps = reached_at.unwrap_or_else(|| panic!("never reached the goal; ended at ({:.2}, {:.2})", s.x, s.y));
    // 10 m at the 1.5 m/s speed limit is ~7 s; allow the detour and start-up.
    assert!(steps < 150, "took {steps} steps");
}
