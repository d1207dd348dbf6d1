//! What the planner minimises for one robot: get to the current waypoint,
//! stay clear of the scenario's obstacles, spend little control, and keep
//! the speed under a limit (a model that has not yet learned ice may
//! predict braking it cannot do; the limit keeps the margin).

use grip_mppi::Cost;
use grip_world::Obstacle;

/// Weights of [`GoalCost`]'s terms, with the obstacle margin and speed
/// limit they start at. With the default `goal`, one cost unit is about one
/// metre from the waypoint for one step.
#[derive(Clone, Debug, PartialEq)]
pub struct CostWeights {
    /// Per metre of distance to the waypoint, every step.
    pub goal: f32,
    /// Per metre of distance to the waypoint at the end of the horizon.
    pub terminal: f32,
    /// Per step spent inside an obstacle's radius plus `obstacle_margin`.
    pub collision: f32,
    /// Metres added to every obstacle's radius for `collision` (default 0.3).
    pub obstacle_margin: f32,
    /// Per (m/s)^2 + (rad/s)^2 of command, every step.
    pub control: f32,
    /// Planar speed (m/s) above which `speed` applies per (m/s)^2 of excess.
    pub speed_limit: f32,
    /// Per (m/s)^2 of planar speed above `speed_limit`, every step.
    pub speed: f32,
}

impl Default for CostWeights {
    fn default() -> Self {
        CostWeights { goal: 1.0, terminal: 10.0, collision: 1000.0, obstacle_margin: 0.3, control: 0.01, speed_limit: 1.5, speed: 10.0 }
    }
}

/// Cost over world-frame states `[x, y, yaw, vx, vy, wz]`.
#[derive(Clone, Debug, PartialEq)]
pub struct GoalCost {
    /// The waypoint driven to, world frame (m).
    pub waypoint: [f32; 2],
    /// (centre, radius + margin).
    discs: Vec<([f32; 2], f32)>,
    /// The weights, as given to [`GoalCost::new`].
    pub weights: CostWeights,
}

impl GoalCost {
    /// The cost of driving to `waypoint` (world frame, m) past `obstacles`,
    /// each widened by `weights.obstacle_margin`.
    pub fn new(waypoint: [f64; 2], obstacles: &[Obstacle], weights: CostWeights) -> Self {
        let discs =
            obstacles.iter().map(|o| ([o.center[0] as f32, o.center[1] as f32], o.radius as f32 + weights.obstacle_margin)).collect();
        GoalCost { waypoint: [waypoint[0] as f32, waypoint[1] as f32], discs, weights }
    }

    // sqrt of squares, not hypot: libm's hypotf is slow and overflow is no concern here.
    fn distance(&self, s: &[f32]) -> f32 {
        ((s[0] - self.waypoint[0]).powi(2) + (s[1] - self.waypoint[1]).powi(2)).sqrt()
    }
}

impl Cost for GoalCost {
    fn stage(&self, s: &[f32], u: &[f32], _t: usize) -> f32 {
        let w = &self.weights;
        let hit = self.discs.iter().any(|(c, r)| (s[0] - c[0]).powi(2) + (s[1] - c[1]).powi(2) < r * r);
        let excess = ((s[3] * s[3] + s[4] * s[4]).sqrt() - w.speed_limit).max(0.0);
        w.goal * self.distance(s)
            + if hit { w.collision } else { 0.0 }
            + w.control * (u[0] * u[0] + u[1] * u[1])
            + w.speed * excess * excess
    }

    fn terminal(&self, s: &[f32]) -> f32 {
        self.weights.terminal * self.distance(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_term_counts() {
        let obstacles = [Obstacle { center: [5.0, 0.0], radius: 1.0 }];
        let cost = GoalCost::new([3.0, 4.0], &obstacles, CostWeights::default());
        let at_origin = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert!((cost.stage(&at_origin, &[0.0, 0.0], 0) - 5.0).abs() < 1e-5);
        assert!((cost.terminal(&at_origin) - 50.0).abs() < 1e-4);
        assert!((cost.stage(&at_origin, &[1.0, 2.0], 0) - 5.05).abs() < 1e-5);
        // 1.2 m from the centre: outside the radius, inside the margin.
        let near = [3.8, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert!(cost.stage(&near, &[0.0, 0.0], 0) > 1000.0);
        let fast = [0.0, 0.0, 0.0, 2.0, 0.0, 0.0];
        assert!((cost.stage(&fast, &[0.0, 0.0], 0) - (5.0 + 10.0 * 0.25)).abs() < 1e-4);
    }
}
