//! The formation mission (thesis ch. 2): the UAVs fly from the start box to the slots of a
//! shape, each optimising its own and its nearest neighbour's controls toward their slots.
//! Its section `[formation]`, the slots and their assignment, the arrival that ends the run
//! and gives T_f, and the goal objective.

use decswarm_core::error::FieldError;
use decswarm_core::formation::{assign, Assignment, Shape, ShapeKind};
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
use crate::validate::{point, pos, within};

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
        self.formation.validate()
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
    pub center: [f64; 2],
    pub radius: f64,
    /// [w, h] for rectangle and square; a square uses w for both.
    pub size: [f64; 2],
    pub assignment: Assignment,
    pub arrive_tolerance: f64,
    /// End the run once every live UAV has arrived.
    pub stop_on_arrival: bool,
}

impl Default for FormationSection {
    fn default() -> Self {
        FormationSection {
            shape: ShapeKind::Circle,
            center: [300.0, 300.0],
            radius: 50.0,
            size: [160.0, 80.0],
            assignment: Assignment::Random,
            arrive_tolerance: 2.0,
            stop_on_arrival: true,
        }
    }
}

impl FormationSection {
    pub fn shape(&self) -> Shape {
        match self.shape {
            ShapeKind::Circle => Shape::Circle { center: self.center, radius: self.radius },
            ShapeKind::Rectangle => Shape::Rectangle { center: self.center, size: self.size },
            ShapeKind::Square => Shape::Rectangle { center: self.center, size: [self.size[0], self.size[0]] },
        }
    }
}

impl FormationSection {
    pub fn validate(&self) -> Result<(), FieldError> {
        point("formation.center", self.center)?;
        within("formation.radius", self.radius, 0.0, MAX_COORD_M)?;
        point("formation.size", self.size)?;
        match self.shape {
            ShapeKind::Circle => pos("formation.radius", self.radius)?,
            ShapeKind::Rectangle | ShapeKind::Square => {
                pos("formation.size[0]", self.size[0])?;
                pos("formation.size[1]", self.size[1])?;
            }
        }
        pos("formation.arrive_tolerance", self.arrive_tolerance)
    }
}

impl UavMission for Formation {
    fn uavs(&self) -> &UavSections {
        &self.uavs
    }
    fn goals(&self, starts: &[UavState], rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
        let points = self.formation.shape().goals(starts.len());
        let pos: Vec<[f64; 2]> = starts.iter().map(|s| s.pos()).collect();
        let a = assign(self.formation.assignment, &pos, &points, rng);
        a.iter().map(|&g| points[g]).collect()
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
        Objective::formation_2d((0..p.count()).map(|m| p.goal(m)))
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
        let goal = |i: usize| at.goals.get(i).copied().unwrap_or([0.0, 0.0]);
        let mut alive = (0..at.states.len()).filter(|&i| !at.dead[i]).peekable();
        tick.arrived = alive.peek().is_some()
            && alive.all(|i| {
                let g = goal(i);
                (at.states[i].x - g[0]).hypot(at.states[i].y - g[1]) <= self.tolerance
            });
    }
}
