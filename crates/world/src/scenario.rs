//! Scenario files: terrain regions, obstacles and robots.

use grip_proto::check_name;
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ScenarioError {
    #[error("reading scenario {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("scenario {path}: {source}")]
    Parse { path: String, source: serde_json::Error },
    #[error("scenario: {0}")]
    Invalid(String),
}

/// An axis-aligned rectangle of terrain; later regions win where they overlap.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    pub terrain: String,
    /// Coulomb friction coefficient of wheel on ground.
    pub friction: f64,
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Region {
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.min[0] && x <= self.max[0] && y >= self.min[1] && y <= self.max[1]
    }
}

/// A disc the planner must keep out of.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    pub center: [f64; 2],
    pub radius: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    pub name: String,
    /// x, y, yaw.
    pub start: [f64; 3],
    pub waypoints: Vec<[f64; 2]>,
    /// Seconds after start-up before the robot's goal is given.
    #[serde(default)]
    pub start_delay: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// Terrain where no region applies.
    pub ground: Region,
    #[serde(default)]
    pub regions: Vec<Region>,
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    pub robots: Vec<RobotSpec>,
}

impl Scenario {
    pub fn from_json(text: &str, path: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = serde_json::from_str(text).map_err(|source| ScenarioError::Parse { path: path.to_owned(), source })?;
        s.validate()?;
        Ok(s)
    }

    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io { path: p.clone(), source })?;
        Self::from_json(&text, &p)
    }

    pub fn validate(&self) -> Result<(), ScenarioError> {
        let bad = |m: String| Err(ScenarioError::Invalid(m));
        for r in std::iter::once(&self.ground).chain(&self.regions) {
            check_name("terrain", &r.terrain).map_err(|e| ScenarioError::Invalid(e.to_string()))?;
            if !(r.friction > 0.0 && r.friction <= 2.0) {
                return bad(format!("terrain {}: friction {} outside (0, 2]", r.terrain, r.friction));
            }
        }
        if self.robots.is_empty() {
            return bad("no robots".into());
        }
        for (i, r) in self.robots.iter().enumerate() {
            check_name("robot", &r.name).map_err(|e| ScenarioError::Invalid(e.to_string()))?;
            if self.robots[..i].iter().any(|o| o.name == r.name) {
                return bad(format!("robot {} listed twice", r.name));
            }
            if r.start.iter().chain(r.waypoints.iter().flatten()).any(|v| !v.is_finite()) {
                return bad(format!("robot {}: non-finite start or waypoint", r.name));
            }
        }
        for o in &self.obstacles {
            if o.radius.is_nan() || o.radius <= 0.0 {
                return bad(format!("obstacle at {:?}: radius must be > 0", o.center));
            }
        }
        Ok(())
    }

    /// The region under (x, y): the last listed region containing it, else the ground.
    pub fn region_at(&self, x: f64, y: f64) -> &Region {
        self.regions.iter().rev().find(|r| r.contains(x, y)).unwrap_or(&self.ground)
    }

    pub fn robot(&self, name: &str) -> Option<&RobotSpec> {
        self.robots.iter().find(|r| r.name == name)
    }

    /// The built-in demo: two robots drive east over grass into a strip of
    /// ice; robot-b follows robot-a and reaches the ice ~8 s later.
    pub fn demo() -> Scenario {
        Scenario {
            name: "grass-ice-grass".into(),
            ground: Region { terrain: "grass".into(), friction: 0.9, min: [f64::MIN, f64::MIN], max: [f64::MAX, f64::MAX] },
            regions: vec![Region { terrain: "ice".into(), friction: 0.08, min: [6.0, -20.0], max: [16.0, 20.0] }],
            obstacles: vec![Obstacle { center: [20.0, 2.5], radius: 1.0 }],
            robots: vec![
                RobotSpec { name: "robot-a".into(), start: [0.0, 0.0, 0.0], waypoints: vec![[24.0, 0.0]], start_delay: 0.0 },
                RobotSpec { name: "robot-b".into(), start: [0.0, 5.0, 0.0], waypoints: vec![[24.0, 5.0]], start_delay: 8.0 },
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn demo_round_trips_and_regions_resolve() {
        let s = Scenario::demo();
        let text = serde_json::to_string(&s).unwrap();
        let back = Scenario::from_json(&text, "demo").unwrap();
        assert_eq!(back, s);
        assert_eq!(s.region_at(0.0, 0.0).terrain, "grass");
        assert_eq!(s.region_at(10.0, 0.0).terrain, "ice");
    }

    #[test]
    fn bad_scenarios_name_the_problem() {
        let mut s = Scenario::demo();
        s.regions[0].friction = -1.0;
        assert!(s.validate().unwrap_err().to_string().contains("ice"));
        let mut s = Scenario::demo();
        s.robots[1].name = "robot-a".into();
        assert!(s.validate().unwrap_err().to_string().contains("twice"));
        let err = Scenario::from_json("{\"name\": 1}", "x.json").unwrap_err();
        assert!(err.to_string().contains("x.json"));
    }
}
