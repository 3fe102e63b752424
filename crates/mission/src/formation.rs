//! The formation mission (thesis ch. 2): the UAVs fly from the start box to the slots of a
//! shape, each optimising its own and its nearest neighbour's controls toward their slots.
//! Its section `[formation]`, the slots and their assignment, the arrival that ends the run
//! and gives T_f, and the goal objective.

use decswarm_core::error::FieldError;
use decswarm_core::formation::{assign, Assignment, Shape, Shape3, ShapeKind};
use decswarm_core::ids::AgentId;
use decswarm_core::kinematics::UavState;
use decswarm_core::nbo::Objective;
use decswarm_proto::{ConfigReply, Measurement, TrackRecord, UavTick};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scenario::{MissionFile, Scenario, MAX_COORD_M};
use crate::summary::Figure;
use crate::tracking::TrackingSection;
use crate::uav::{Arrival, Closing, Planned, UavMission, UavSections, UavTruth};
use crate::validate::{pos, within};

/// A formation scenario's own sections.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Formation {
    #[serde(skip)]
    pub uavs: UavSections,
    pub formation: FormationSection,
}

impl MissionFile for Formation {
    const SECTIONS: &'static [&'static str] = &["uav", "formation", "nbo", "safety", "net", "world"];
    const PLOT_COLUMNS: &'static [&'static str] = &["t_c_ms_mean", "mean_pair_m"];
    /// T_f and the separation are every UAV mission's.
    const FIGURES: &'static [Figure] = &[];

    fn read(text: &str) -> Result<Self, toml::de::Error> {
        Ok(Formation { uavs: toml::from_str(text)?, ..toml::from_str(text)? })
    }
    fn write(&self) -> Vec<toml::Table> {
        vec![crate::scenario::table(&self.uavs), crate::scenario::table(self)]
    }
    fn validate(&self, sc: &Scenario) -> Result<(), FieldError> {
        self.uavs.validate(sc)?;
        self.formation.validate()?;
        if self.formation.shape.three_d() {
            if self.uavs.safety.on() {
                return Err(FieldError::new(
                    "safety.min_separation",
                    "must be 0 with a 3D formation: the safety layer's argument is made in the plane",
                ));
            }
            if sc.control == crate::scenario::ControlMode::Centralized {
                return Err(FieldError::new("control", "a 3D formation is flown decentralized only"));
            }
            if self.uavs.uav.climb_max <= 0.0 {
                return Err(FieldError::new("uav.climb_max", "must be above 0 for a 3D formation to climb"));
            }
        }
        Ok(())
    }
    fn resolve(&mut self, _sc: &Scenario) {}
    fn check_config(&self, _c: &ConfigReply) -> Result<(), FieldError> {
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FormationSection {
    pub shape: ShapeKind,
    /// [x, y], or [x, y, z] for a 3D shape (sphere, grid).
    pub center: Vec<f64>,
    pub radius: f64,
    /// [w, h] for rectangle and square (a square uses w for both); [w, d, h] for a grid.
    pub size: Vec<f64>,
    pub assignment: Assignment,
    pub arrive_tolerance: f64,
    /// End the run once every live UAV has arrived.
    pub stop_on_arrival: bool,
}

impl Default for FormationSection {
    fn default() -> Self {
        FormationSection {
            shape: ShapeKind::Circle,
            center: vec![300.0, 300.0],
            radius: 50.0,
            size: vec![160.0, 80.0],
            assignment: Assignment::Random,
            arrive_tolerance: 2.0,
            stop_on_arrival: true,
        }
    }
}

impl FormationSection {
    fn at(v: &[f64], i: usize) -> f64 {
        v.get(i).copied().unwrap_or(0.0)
    }

    /// The plane shape (a 3D shape's is its outline's: the sphere's equator, the grid's
    /// footprint).
    pub fn shape(&self) -> Shape {
        let (c, s) = (
            [Self::at(&self.center, 0), Self::at(&self.center, 1)],
            [Self::at(&self.size, 0), Self::at(&self.size, 1)],
        );
        match self.shape {
            ShapeKind::Circle | ShapeKind::Sphere => Shape::Circle { center: c, radius: self.radius },
            ShapeKind::Rectangle | ShapeKind::Grid => Shape::Rectangle { center: c, size: s },
            ShapeKind::Square => Shape::Rectangle { center: c, size: [s[0], s[0]] },
        }
    }

    /// The 3D shape, for a sphere or a grid.
    pub fn shape3(&self) -> Option<Shape3> {
        let c = [Self::at(&self.center, 0), Self::at(&self.center, 1), Self::at(&self.center, 2)];
        match self.shape {
            ShapeKind::Sphere => Some(Shape3::Sphere { center: c, radius: self.radius }),
            ShapeKind::Grid => Some(Shape3::Grid {
                center: c,
                size: [Self::at(&self.size, 0), Self::at(&self.size, 1), Self::at(&self.size, 2)],
            }),
            _ => None,
        }
    }
}

impl FormationSection {
    pub fn validate(&self) -> Result<(), FieldError> {
        let dims = if self.shape.three_d() { 3 } else { 2 };
        for (key, v) in [("formation.center", &self.center), ("formation.size", &self.size)] {
            // a grid's size has three lengths, every other shape's two
            let want = if key == "formation.size" && self.shape != ShapeKind::Grid { 2 } else { dims };
            if v.len() != want {
                return Err(FieldError::new(
                    key,
                    format!("has {} values; a {:?} formation takes {want}", v.len(), self.shape).to_lowercase(),
                ));
            }
            for (i, x) in v.iter().enumerate() {
                within(&format!("{key}[{i}]"), *x, -MAX_COORD_M, MAX_COORD_M)?;
            }
        }
        within("formation.radius", self.radius, 0.0, MAX_COORD_M)?;
        match self.shape {
            ShapeKind::Circle | ShapeKind::Sphere => pos("formation.radius", self.radius)?,
            ShapeKind::Rectangle | ShapeKind::Square | ShapeKind::Grid => {
                for (i, x) in self.size.iter().enumerate() {
                    pos(&format!("formation.size[{i}]"), *x)?;
                }
            }
        }
        pos("formation.arrive_tolerance", self.arrive_tolerance)
    }
}

impl UavMission for Formation {
    fn uavs(&self) -> &UavSections {
        &self.uavs
    }
    fn goals(&self, starts: &[UavState], rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
        if let Some(shape) = self.formation.shape3() {
            let points = shape.goals(starts.len());
            let pos: Vec<[f64; 3]> = starts.iter().map(|s| s.pos3()).collect();
            let a = assign(self.formation.assignment, &pos, &points, rng);
            return a.iter().map(|&g| points[g]).collect();
        }
        let points = self.formation.shape().goals(starts.len());
        let pos: Vec<[f64; 2]> = starts.iter().map(|s| s.pos()).collect();
        let a = assign(self.formation.assignment, &pos, &points, rng);
        a.iter().map(|&g| [points[g][0], points[g][1], 0.0]).collect()
    }
    fn three_d(&self) -> bool {
        self.formation.shape.three_d()
    }
    fn observes(&self, _n: usize) -> Vec<u32> {
        vec![]
    }
    fn arrival(&self) -> Option<Arrival> {
        Some(Arrival { tolerance: self.formation.arrive_tolerance, stop: self.formation.stop_on_arrival })
    }
    fn tracking(&self) -> Option<&TrackingSection> {
        None
    }
    fn truth(&self, _sc: &Scenario, _observes: &[u32]) -> Box<dyn UavTruth> {
        Box::new(Slots { tolerance: self.formation.arrive_tolerance })
    }
    /// Each planned UAV toward its own slot.
    fn objective(&self, _sc: &Scenario, p: &dyn Planned) -> Objective {
        Objective::Formation { goals: (0..p.count()).map(|m| p.goal(m)).collect() }
    }
    fn boxed(&self) -> Box<dyn UavMission> {
        Box::new(self.clone())
    }
    /// The shape the slots lie on.
    fn outlines(&self) -> Vec<Vec<[f64; 2]>> {
        vec![self.formation.shape().outline()]
    }
}

/// The formation's truth: only whether the UAVs have arrived.
struct Slots {
    tolerance: f64,
}

impl UavTruth for Slots {
    fn measure(&mut self, _i: usize, _s: &UavState, _rng: &mut ChaCha8Rng) -> Vec<Measurement> {
        vec![]
    }
    fn dim(&self) -> usize {
        0
    }
    fn wants_plan(&self) -> bool {
        false
    }
    /// Arrived: there is a live UAV, and every live one is within the tolerance of its goal.
    fn close(&mut self, tick: &mut UavTick, at: &Closing, _records: Vec<(AgentId, TrackRecord)>) {
        let goal = |i: usize| at.goals.get(i).copied().unwrap_or([0.0; 3]);
        let mut alive = (0..at.states.len()).filter(|&i| !at.dead[i]).peekable();
        // within the tolerance in 3D (in the plane for a 2D formation, where z = 0 for both)
        tick.arrived = alive.peek().is_some()
            && alive.all(|i| {
                let (g, s) = (goal(i), &at.states[i]);
                s.dist(&UavState { x: g[0], y: g[1], z: g[2], ..*s }) <= self.tolerance
            });
    }
}
