//! Scenario files: terrain regions, obstacles and robots. Their JSON
//! Schema is generated from these types ([`schema_json`]); the checked-in
//! copy, `proto/scenario.schema.json`, is what the Python plant validates
//! its scenarios against, so the format is written once.

use grip_proto::check_name;
use grip_proto::names::{MAX_NAME_LEN, NAME_PATTERN};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// Why a scenario could not be loaded.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("reading scenario {path}: {source}")]
    Io {
        /// The file, as given.
        path: String,
        /// Why reading it failed.
        source: std::io::Error,
    },
    /// Not JSON, or not the scenario format (a missing, unknown or mistyped
    /// field).
    #[error("scenario {path}: {source}")]
    Parse {
        /// The file, or whatever name the text was given.
        path: String,
        /// serde's account of what is wrong, with line and column.
        source: serde_json::Error,
    },
    /// Parsed, but a value is out of range or inconsistent; the message names
    /// the field (`robots[1].start`).
    #[error("scenario: {0}")]
    Invalid(String),
}

/// An area of one terrain: an axis-aligned rectangle (`min`, `max`), a
/// simple polygon (`polygon`, any orientation), or, for the ground only,
/// neither (everywhere; a shape given to the ground is checked and
/// ignored). Later regions win where they overlap.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(extend("dependentRequired" = { "min": ["max"], "max": ["min"] }))]
pub struct Region {
    /// Terrain name (key-safe), e.g. `grass` or `ice`: the region's label.
    #[schemars(regex(pattern = NAME_PATTERN), length(min = 1, max = MAX_NAME_LEN))]
    pub terrain: String,
    /// Coulomb friction coefficient of wheel on ground.
    #[schemars(extend("exclusiveMinimum" = 0.0), range(max = 2.0))]
    pub friction: f64,
    /// Lower-left corner (x, y) of the rectangle, world frame (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<[f64; 2]>,
    /// Upper-right corner (x, y) of the rectangle, world frame (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<[f64; 2]>,
    /// Vertices (x, y) of a simple polygon, world frame (m); at least 3.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(length(min = 3))]
    pub polygon: Option<Vec<[f64; 2]>>,
}

impl Region {
    /// An axis-aligned rectangle of `terrain` from corner `min` to corner `max`
    /// (world frame, m).
    pub fn rect(terrain: &str, friction: f64, min: [f64; 2], max: [f64; 2]) -> Self {
        Region { terrain: terrain.into(), friction, min: Some(min), max: Some(max), polygon: None }
    }

    /// A region without a shape, covering everywhere: what the ground is.
    pub fn everywhere(terrain: &str, friction: f64) -> Self {
        Region { terrain: terrain.into(), friction, min: None, max: None, polygon: None }
    }

    /// Whether the point (x, y) (world frame, m) lies in the region: a
    /// rectangle includes its edges, a polygon follows the even-odd rule, a
    /// region without a shape contains every point.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        match (&self.min, &self.max, &self.polygon) {
            (Some(lo), Some(hi), _) => x >= lo[0] && x <= hi[0] && y >= lo[1] && y <= hi[1],
            (_, _, Some(poly)) => inside_polygon(poly, x, y),
            _ => true,
        }
    }

    /// `what` names the region in errors (`regions[2]`).
    fn validate(&self, what: &str, may_be_everywhere: bool) -> Result<(), ScenarioError> {
        let bad = |m: String| Err(ScenarioError::Invalid(format!("{what}.{m} (terrain {})", self.terrain)));
        check_name("terrain", &self.terrain).map_err(|e| ScenarioError::Invalid(format!("{what}.terrain: {e}")))?;
        if !(self.friction > 0.0 && self.friction <= 2.0) {
            return bad(format!("friction: {} is outside (0, 2]", self.friction));
        }
        match (&self.min, &self.max, &self.polygon) {
            (Some(lo), Some(hi), None) => {
                if lo.iter().chain(hi).any(|v| !v.is_finite()) {
                    return bad("min/max: must be finite".into());
                }
                if lo[0] > hi[0] || lo[1] > hi[1] {
                    return bad(format!("min: {lo:?} is not below max {hi:?}"));
                }
            }
            (None, None, Some(poly)) => {
                if poly.len() < 3 {
                    return bad(format!("polygon: has {} vertices, needs at least 3", poly.len()));
                }
                if poly.iter().flatten().any(|v| !v.is_finite()) {
                    return bad("polygon: vertices must be finite".into());
                }
            }
            (None, None, None) if may_be_everywhere => {}
            (None, None, None) => return bad("min: a region needs min and max, or a polygon".into()),
            _ => return bad("polygon: give either min and max, or a polygon".into()),
        }
        Ok(())
    }
}

/// Even-odd rule: a ray towards +x crosses the boundary an odd number of times.
fn inside_polygon(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    if poly.len() < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let ([xi, yi], [xj, yj]) = (poly[i], poly[j]);
        if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// From sim time `at` on, every region of `terrain` has this friction (the
/// paper's simulator changed friction in place mid-run).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FrictionChange {
    /// Sim time (s) from which the change holds.
    #[schemars(range(min = 0.0))]
    pub at: f64,
    /// The terrain whose regions change; it must be the ground's or a region's.
    #[schemars(regex(pattern = NAME_PATTERN), length(min = 1, max = MAX_NAME_LEN))]
    pub terrain: String,
    /// The new friction coefficient, in (0, 2].
    #[schemars(extend("exclusiveMinimum" = 0.0), range(max = 2.0))]
    pub friction: f64,
}

/// A disc the planner must keep out of.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Centre (x, y) of the disc, world frame (m).
    pub center: [f64; 2],
    /// Radius of the disc (m), > 0.
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub radius: f64,
}

/// One robot of a scenario: its name, start pose and route.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Robot name (key-safe), unique in the scenario.
    #[schemars(regex(pattern = NAME_PATTERN), length(min = 1, max = MAX_NAME_LEN))]
    pub name: String,
    /// x, y, yaw.
    pub start: [f64; 3],
    /// Waypoints (x, y) in the world frame (m), driven to in order: the
    /// robot's goal.
    pub waypoints: Vec<[f64; 2]>,
    /// Seconds after start-up before the robot's goal is given.
    #[serde(default)]
    #[schemars(range(min = 0.0))]
    pub start_delay: f64,
    /// Extra mass carried on the chassis, kg (>= 0; a robot unlike the
    /// others). The MuJoCo plant adds it; `grip_world::SkidSteer` is
    /// kinematic and friction-limited, so mass does not enter it.
    #[serde(default)]
    #[schemars(range(min = 0.0, max = MAX_PAYLOAD))]
    pub payload: f64,
}

/// Heaviest payload a scenario may give a robot, kg (a Jackal-sized robot
/// weighs 18 kg; its payload limit is 20 kg).
pub const MAX_PAYLOAD: f64 = 50.0;

/// A scenario file: the ground, terrain regions, obstacles, robots and friction
/// changes over time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Scenario name (key-safe).
    #[schemars(regex(pattern = NAME_PATTERN), length(min = 1, max = MAX_NAME_LEN))]
    pub name: String,
    /// Terrain where no region applies.
    pub ground: Region,
    /// Terrain regions over the ground; later ones win where they overlap.
    #[serde(default)]
    pub regions: Vec<Region>,
    /// Discs to keep out of; a `Collision` names one by its index here.
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// The robots, at least one.
    #[schemars(length(min = 1))]
    pub robots: Vec<RobotSpec>,
    /// Friction changes in place at given sim times ([`Scenario::friction_at`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub friction_changes: Vec<FrictionChange>,
}

impl Scenario {
    /// Parses and validates a scenario; `path` only names the source in errors.
    pub fn from_json(text: &str, path: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = serde_json::from_str(text).map_err(|source| ScenarioError::Parse { path: path.to_owned(), source })?;
        s.validate()?;
        Ok(s)
    }

    /// Reads, parses and validates the scenario file at `path`.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io { path: p.clone(), source })?;
        Self::from_json(&text, &p)
    }

    /// Checks what serde cannot; errors name the field (`robots[1].start`).
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let bad = |m: String| Err(ScenarioError::Invalid(m));
        check_name("scenario", &self.name).map_err(|e| ScenarioError::Invalid(format!("name: {e}")))?;
        self.ground.validate("ground", true)?;
        for (i, r) in self.regions.iter().enumerate() {
            r.validate(&format!("regions[{i}]"), false)?;
        }
        if self.robots.is_empty() {
            return bad("robots: the list is empty".into());
        }
        for (i, r) in self.robots.iter().enumerate() {
            check_name("robot", &r.name).map_err(|e| ScenarioError::Invalid(format!("robots[{i}].name: {e}")))?;
            if self.robots[..i].iter().any(|o| o.name == r.name) {
                return bad(format!("robots[{i}].name: robot {} listed twice", r.name));
            }
            if r.start.iter().any(|v| !v.is_finite()) {
                return bad(format!("robots[{i}].start: must be finite"));
            }
            if r.waypoints.iter().flatten().any(|v| !v.is_finite()) {
                return bad(format!("robots[{i}].waypoints: must be finite"));
            }
            if !(r.start_delay >= 0.0 && r.start_delay.is_finite()) {
                return bad(format!("robots[{i}].start_delay: {} must be >= 0", r.start_delay));
            }
            if !(r.payload >= 0.0 && r.payload <= MAX_PAYLOAD) {
                return bad(format!("robots[{i}].payload: {} kg is outside [0, {MAX_PAYLOAD}]", r.payload));
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            if o.center.iter().any(|v| !v.is_finite()) {
                return bad(format!("obstacles[{i}].center: must be finite"));
            }
            if !(o.radius > 0.0 && o.radius.is_finite()) {
                return bad(format!("obstacles[{i}].radius: {} must be > 0", o.radius));
            }
        }
        for (i, c) in self.friction_changes.iter().enumerate() {
            if !(c.at >= 0.0 && c.at.is_finite()) {
                return bad(format!("friction_changes[{i}].at: {} must be >= 0", c.at));
            }
            if !(c.friction > 0.0 && c.friction <= 2.0) {
                return bad(format!("friction_changes[{i}].friction: {} is outside (0, 2]", c.friction));
            }
            if !std::iter::once(&self.ground).chain(&self.regions).any(|r| r.terrain == c.terrain) {
                return bad(format!("friction_changes[{i}].terrain: no region is {:?}", c.terrain));
            }
        }
        Ok(())
    }

    /// The region under (x, y): the last listed region containing it, else the ground.
    pub fn region_at(&self, x: f64, y: f64) -> &Region {
        self.regions.iter().rev().find(|r| r.contains(x, y)).unwrap_or(&self.ground)
    }

    /// Friction under (x, y) at sim time `t`, after the friction changes due by then.
    pub fn friction_at(&self, x: f64, y: f64, t: f64) -> f64 {
        let region = self.region_at(x, y);
        let changed = self.friction_changes.iter().filter(|c| c.terrain == region.terrain && c.at <= t);
        changed.max_by(|a, b| a.at.total_cmp(&b.at)).map_or(region.friction, |c| c.friction)
    }

    /// The robot named `name`, if the scenario has one.
    pub fn robot(&self, name: &str) -> Option<&RobotSpec> {
        self.robots.iter().find(|r| r.name == name)
    }

    /// The built-in demo: two robots drive east over grass into a strip of
    /// ice; robot-b follows robot-a and reaches the ice ~8 s later.
    pub fn demo() -> Scenario {
        Scenario {
            name: "grass-ice-grass".into(),
            ground: Region::everywhere("grass", 0.9),
            regions: vec![Region::rect("ice", 0.08, [6.0, -20.0], [16.0, 20.0])],
            obstacles: vec![Obstacle { center: [20.0, 2.5], radius: 1.0 }],
            robots: vec![
                RobotSpec { name: "robot-a".into(), start: [0.0, 0.0, 0.0], waypoints: vec![[24.0, 0.0]], start_delay: 0.0, payload: 0.0 },
                RobotSpec { name: "robot-b".into(), start: [0.0, 5.0, 0.0], waypoints: vec![[24.0, 5.0]], start_delay: 8.0, payload: 0.0 },
            ],
            friction_changes: Vec::new(),
        }
    }
}

/// The JSON Schema of a scenario file (draft 2020-12), as checked in at
/// `proto/scenario.schema.json`. It says what a schema can (fields, types,
/// ranges, name pattern); [`Scenario::validate`] and the Python plant check
/// the rest (min below max, simple polygons, known terrains, unique robots).
pub fn schema_json() -> String {
    let mut text = serde_json::to_string_pretty(&schemars::schema_for!(Scenario)).unwrap_or_default();
    text.push('\n');
    text
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::path::Path;

    fn repo() -> &'static Path {
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
    }

    #[test]
    fn the_checked_in_schema_is_fresh() {
        let path = repo().join("proto/scenario.schema.json");
        if std::env::var_os("GRIP_BLESS").is_some() {
            std::fs::write(&path, schema_json()).unwrap();
        }
        let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            checked_in == schema_json(),
            "{} is stale: run GRIP_BLESS=1 cargo nextest run --workspace -E 'package(grip-world)'",
            path.display()
        );
    }

    #[test]
    fn every_shipped_scenario_loads() {
        let dir = repo().join("simulator/scenarios");
        let mut loaded = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "json") {
                Scenario::load(&path).unwrap();
                loaded += 1;
            }
        }
        assert!(loaded >= 4, "{loaded} scenarios in {}", dir.display());
    }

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
        let err = s.validate().unwrap_err().to_string();
        assert!(err.contains("regions[0].friction") && err.contains("ice"), "{err}");
        let mut s = Scenario::demo();
        s.robots[1].name = "robot-a".into();
        assert!(s.validate().unwrap_err().to_string().contains("twice"));
        let err = Scenario::from_json("{\"name\": 1}", "x.json").unwrap_err();
        assert!(err.to_string().contains("x.json"));
        let mut s = Scenario::demo();
        s.regions[0].polygon = Some(vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        assert!(s.validate().unwrap_err().to_string().contains("regions[0].polygon"));
        let mut s = Scenario::demo();
        s.obstacles[0].radius = 0.0;
        assert!(s.validate().unwrap_err().to_string().contains("obstacles[0].radius"));
        let mut s = Scenario::demo();
        s.friction_changes.push(FrictionChange { at: 1.0, terrain: "mud".into(), friction: 0.3 });
        assert!(s.validate().unwrap_err().to_string().contains("friction_changes[0].terrain"));
        let unknown = serde_json::to_string(&Scenario::demo()).unwrap().replacen("\"radius\"", "\"radius\":1,\"radios\"", 1);
        assert!(Scenario::from_json(&unknown, "y.json").unwrap_err().to_string().contains("radios"));
    }

    #[test]
    fn polygons_and_friction_changes_resolve() {
        let mut s = Scenario::demo();
        // A concave L: the notch at (1.5, 1.5) is outside.
        let l = vec![[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]];
        s.regions = vec![Region { terrain: "turf".into(), friction: 0.45, min: None, max: None, polygon: Some(l) }];
        s.friction_changes = vec![FrictionChange { at: 5.0, terrain: "turf".into(), friction: 0.2 }];
        s.validate().unwrap();
        assert_eq!(s.region_at(0.5, 1.5).terrain, "turf");
        assert_eq!(s.region_at(1.5, 0.5).terrain, "turf");
        assert_eq!(s.region_at(1.5, 1.5).terrain, "grass");
        assert_eq!(s.friction_at(0.5, 0.5, 4.9), 0.45);
        assert_eq!(s.friction_at(0.5, 0.5, 5.0), 0.2);
        assert_eq!(s.friction_at(1.5, 1.5, 9.0), 0.9);
    }
}
