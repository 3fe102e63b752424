//! The scenario file (TOML): its common keys and defaults (DESIGN.md's thesis settings)
//! here, the mission's own sections in the mission's module; reading it, with errors that
//! name the line and the dotted key, in `parse`; the range of every value in `validate`;
//! the deterministic set-up every process derives from it (start states, goals,
//! assignment, sensor graph) in `setup`; and `--set`'s edits in `edit`.
//!
//! A [`Scenario`] holds its own mission's sections only ([`MissionScenario`]). Unknown keys
//! are errors, and so is a section of another mission. Parsing is a pure function of the
//! text, so the orchestrator and every child agree.

mod edit;
mod parse;
mod setup;
mod validate;

pub use edit::{apply_sets, set_key};
pub use setup::{starts_of, Setup};

pub use crate::formation::FormationSection;
pub use crate::fusion::{FusionSection, GraphKind, GraphSection};
pub use crate::tracking::{TrackFusion, TrackMeasure, TrackingSection};
pub use crate::uav::{Flight, NboSection, Neighbourhood, NetSection, StartBox, StateScope, UavSection, UavSections};
pub use crate::{Agents, Mission, MissionScenario};

use decswarm_core::error::FieldError;
use decswarm_core::fault::ScheduledFault;
use decswarm_core::fusion::FusionRule;
use decswarm_core::ids::AgentId;
use decswarm_proto::ConfigReply;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControlMode {
    Decentralized,
    Centralized,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    Lockstep,
    Realtime,
}

/// A scenario: the keys every mission has, and its mission with that mission's sections.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub control: ControlMode,
    pub clock: Clock,
    /// Realtime only: sim seconds per wall second.
    pub speed: f64,
    pub seed: u64,
    pub dt: f64,
    pub max_ticks: u64,
    /// Lockstep: how long the world waits for a control before holding the last one.
    pub step_deadline_ms: f64,
    pub faults: Vec<ScheduledFault>,
    pub mission: MissionScenario,
}

/// The keys every mission has, as the file writes them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub(crate) struct Common {
    pub name: String,
    pub mission: Mission,
    pub control: ControlMode,
    pub clock: Clock,
    pub speed: f64,
    pub seed: u64,
    pub dt: f64,
    pub max_ticks: u64,
    pub step_deadline_ms: f64,
    pub faults: Vec<ScheduledFault>,
}

impl Common {
    /// Their names: with the mission's sections, every key a file's top level may hold.
    pub const KEYS: [&'static str; 10] =
        ["name", "mission", "control", "clock", "speed", "seed", "dt", "max_ticks", "step_deadline_ms", "faults"];
}

impl Default for Common {
    fn default() -> Self {
        Common {
            name: "scenario".into(),
            mission: Mission::Formation,
            control: ControlMode::Decentralized,
            clock: Clock::Lockstep,
            speed: 1.0,
            seed: 1,
            dt: 0.5,
            max_ticks: 400,
            step_deadline_ms: 2000.0,
            faults: vec![],
        }
    }
}

/// What a mission's module gives the scenario: its sections, read and written, checked and
/// resolved. Every method is required.
pub trait MissionFile: Sized {
    /// The top-level sections it owns.
    const SECTIONS: &'static [&'static str];
    /// The metrics.csv columns `decswarm plot` draws for it.
    const PLOT_COLUMNS: &'static [&'static str];
    /// The figures it scores every tick, in the order the world sends them.
    const FIGURES: &'static [crate::summary::Figure];
    /// Its sections from the scenario's text (whose top-level keys are already checked).
    fn read(text: &str) -> Result<Self, toml::de::Error>;
    /// Its sections as TOML tables, merged into the file's top level.
    fn write(&self) -> Vec<toml::Table>;
    /// Every value of its sections in range, against the common keys.
    fn validate(&self, sc: &Scenario) -> Result<(), FieldError>;
    /// Fills in what the scenario derives (sensor positions, the filters' place).
    fn resolve(&mut self, sc: &Scenario);
    /// Whether a configuration reply fits its part (the tracked targets).
    fn check_config(&self, c: &ConfigReply) -> Result<(), FieldError>;
}

/// A value as a TOML table (a struct of sections).
pub(crate) fn table<T: Serialize>(v: &T) -> toml::Table {
    match toml::Value::try_from(v) {
        Ok(toml::Value::Table(t)) => t,
        _ => toml::Table::new(),
    }
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario::of(Mission::Formation)
    }
}

/// The largest coordinate a position may have, in metres: far beyond any swarm, and small
/// enough that squares and sums of distances stay finite and exact to a millimetre.
pub const MAX_COORD_M: f64 = 1e6;

impl Scenario {
    /// The default scenario of a mission.
    pub fn of(mission: Mission) -> Scenario {
        Scenario::from_parts(Common { mission, ..Common::default() }, mission.defaults())
    }

    pub(crate) fn from_parts(c: Common, mission: MissionScenario) -> Scenario {
        Scenario {
            name: c.name,
            control: c.control,
            clock: c.clock,
            speed: c.speed,
            seed: c.seed,
            dt: c.dt,
            max_ticks: c.max_ticks,
            step_deadline_ms: c.step_deadline_ms,
            faults: c.faults,
            mission,
        }
    }

    fn common(&self) -> Common {
        Common {
            name: self.name.clone(),
            mission: self.mission.kind(),
            control: self.control,
            clock: self.clock,
            speed: self.speed,
            seed: self.seed,
            dt: self.dt,
            max_ticks: self.max_ticks,
            step_deadline_ms: self.step_deadline_ms,
            faults: self.faults.clone(),
        }
    }

    /// The mission's kind.
    pub fn kind(&self) -> Mission {
        self.mission.kind()
    }

    /// Who the agents are, with the mission's part for them.
    pub fn agents_kind(&self) -> Agents<'_> {
        self.mission.agents()
    }

    /// The scenario as a UAV mission; None when its agents are sensors.
    pub fn flight(&self) -> Option<Flight<'_>> {
        match self.mission.agents() {
            Agents::Uavs(mission) => Some(Flight { sc: self, mission }),
            Agents::Sensors(_) => None,
        }
    }

    /// The scenario with everything derived filled in (sensor positions, the filters'
    /// place), as written to `scenario.toml` and served to the children.
    pub fn resolved(&self) -> Scenario {
        let mut s = self.clone();
        s.mission.resolve(self);
        s
    }

    /// The scenario as TOML: the common keys and its own mission's sections.
    pub fn to_toml(&self) -> String {
        let mut t = table(&self.common());
        for part in self.mission.write() {
            t.extend(part);
        }
        toml::to_string(&t).unwrap_or_default()
    }

    pub fn n_uavs(&self) -> usize {
        match self.mission.agents() {
            Agents::Uavs(m) => m.uavs().uav.count,
            Agents::Sensors(_) => 0,
        }
    }

    pub fn n_sensors(&self) -> usize {
        match self.mission.agents() {
            Agents::Uavs(_) => 0,
            Agents::Sensors(f) => f.fusion.sensors,
        }
    }

    /// The sensors' positions; none when the agents are UAVs.
    pub fn sensor_positions(&self) -> Vec<[f64; 2]> {
        match self.mission.agents() {
            Agents::Uavs(_) => vec![],
            Agents::Sensors(f) => f.fusion.sensor_positions(),
        }
    }

    /// The agents of this run: every UAV, every sensor, and the central agent when centralized.
    pub fn agents(&self) -> Vec<AgentId> {
        let mut v: Vec<AgentId> = (0..self.n_uavs()).map(AgentId::uav).collect();
        v.extend((0..self.n_sensors()).map(AgentId::sensor));
        if self.has_central() {
            v.push(AgentId::CENTRAL);
        }
        v
    }

    /// The place of the UAVs' tracking filters, when they track targets.
    fn track_fusion(&self) -> Option<TrackFusion> {
        self.flight().and_then(|f| f.tracking()).map(|t| t.fusion_under(self.control))
    }

    /// Whether each UAV keeps tracking filters of its own (per-UAV tracking fusion).
    pub fn per_uav_trackers(&self) -> bool {
        self.track_fusion() == Some(TrackFusion::PerUav)
    }

    /// Whether the command centre is also the fusion centre (central tracking fusion).
    pub fn fusion_centre(&self) -> bool {
        self.track_fusion() == Some(TrackFusion::Central)
    }

    /// Whether every sensor hears every measurement (the centralized fusion bound).
    pub fn sensors_hear_all(&self) -> bool {
        match self.mission.agents() {
            Agents::Uavs(_) => false,
            Agents::Sensors(f) => f.fusion.algorithm == FusionRule::Centralized,
        }
    }

    /// Whether the run has a central agent (centralized UAV missions).
    pub fn has_central(&self) -> bool {
        self.control == ControlMode::Centralized && self.flight().is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_common_keys_are_the_common_fields() {
        let written: Vec<String> = table(&Common::default()).keys().cloned().collect();
        let mut keys: Vec<String> = Common::KEYS.iter().map(|k| k.to_string()).collect();
        keys.sort();
        assert_eq!(written, keys, "Common::KEYS names every field the file form writes");
    }

    #[test]
    fn defaults_are_valid_and_round_trip() {
        let s = Scenario::default();
        s.validate().unwrap();
        let back = Scenario::from_toml_str(&s.to_toml()).unwrap();
        assert_eq!(back, s);
    }

    /// The error of a scenario text: its line and its dotted key.
    fn err(text: &str) -> (Option<usize>, Option<String>, String) {
        let e = Scenario::from_toml_str(text).unwrap_err();
        (e.line, e.key.clone(), e.to_string())
    }

    #[test]
    fn errors_name_the_key_and_its_line() {
        assert_eq!(err("name = \"x\"\ncolour = 3\n").1.as_deref(), Some("colour"));
        assert_eq!(err("name = \"x\"\ncolour = 3\n").0, Some(2));
        let (line, key, msg) = err("[uav]\ncount = \"nine\"\n");
        assert_eq!((line, key.as_deref()), (Some(2), Some("uav.count")), "{msg}");
        assert_eq!(err("[uav]\ncount = -3\n").1.as_deref(), Some("uav.count"));
        // Semantic checks name the dotted key and find its line.
        let (line, key, msg) = err("name = \"x\"\n\ndt = -1.0\n");
        assert_eq!((line, key.as_deref()), (Some(3), Some("dt")), "{msg}");
        assert!(msg.starts_with("line 3: `dt` must be a positive number"), "{msg}");
        let (line, key, _) = err("seed = 2\n[nbo]\nw1 = 1.0\nhorizon = 0\n");
        assert_eq!((line, key.as_deref()), (Some(4), Some("nbo.horizon")));
        let (line, key, _) = err("[uav.kinematics]\nv_max = -2.0\n");
        assert_eq!((line, key.as_deref()), (Some(2), Some("uav.kinematics.v_max")));
        let (line, key, _) = err("[uav]\nstart = { center = [0.0, 0.0], size = [-5.0, 10.0] }\n");
        assert_eq!((line, key.as_deref()), (Some(2), Some("uav.start.size[0]")));
        let (line, key, _) = err("[net]\nuavs_per_process = 0\n");
        assert_eq!((line, key.as_deref()), (Some(2), Some("net.uavs_per_process")));
        let text = "[[faults]]\nat_tick = 1\nkind = \"kill\"\ntarget = \"uav-1\"\n\n[[faults]]\nat_tick = 2\nkind = \"loss\"\np = 3.0\n";
        let (line, key, _) = err(text);
        assert_eq!((line, key.as_deref()), (Some(9), Some("faults[1].p")));
        // A key left to its default has no line of its own.
        assert_eq!(err("[uav]\ncount = 1001\n").0, Some(2));
        let sc = Scenario::from_toml_str("[net]\nstate_scope = \"all\"\n").unwrap();
        assert_eq!(sc.flight().unwrap().net().uavs_per_process, 1);
        // A key that is nobody's is named with its line.
        let (line, key, msg) = err("seed = 2\n[wind]\nspeed = 3.0\n");
        assert_eq!((line, key.as_deref()), (Some(2), Some("wind")), "{msg}");
        assert!(msg.contains("not a key of a formation scenario"), "{msg}");
    }

    #[test]
    fn an_array_of_the_wrong_length_is_refused_with_its_full_key() {
        for (text, line, key, says) in [
            ("[world.wind]\nmean = [1.0, 0.0, 5.0]\n", 2, "world.wind.mean", "takes 2 values, not 3"),
            ("[uav]\nstart = { center = [0.0, 0.0, 9.0], size = [5.0, 10.0] }\n", 2, "uav.start.center", "not 3"),
            (
                "[[world.obstacles]]\ncenter = [1.0, 2.0]\nradius = 1.0\n\n[[world.obstacles]]\ncenter = [300.0, 300.0, 4.0]\nradius = 2.0\n",
                6,
                "world.obstacles[1].center",
                "takes 2 values, not 3",
            ),
            (
                "[[world.obstacles]]\npolygon = [[0.0, 0.0], [9.0, 0.0, 1.0], [0.0, 9.0]]\n",
                2,
                "world.obstacles[0].polygon[1]",
                "not 3",
            ),
            ("[[world.obstacles]]\ncenter = [300.0]\nradius = 2.0\n", 2, "world.obstacles[0].center", "length 1"),
        ] {
            let (l, k, msg) = err(text);
            assert_eq!((l, k.as_deref()), (Some(line), Some(key)), "{text}: {msg}");
            assert!(msg.contains(says), "{text}: {msg}");
        }
    }

    #[test]
    fn a_number_is_printed_short() {
        let (_, key, msg) = err("dt = 1e308\n");
        assert_eq!(key.as_deref(), Some("dt"));
        assert!(msg.ends_with("found 1e308"), "{msg}");
        assert!(msg.len() < 80, "{msg}");
    }

    #[test]
    fn a_fault_takes_only_its_own_fields() {
        let text = "[[faults]]\nat_tick = 1\nkind = \"kill\"\ntarget = \"uav-1\"\np = 0.5\n";
        let (line, _, msg) = err(text);
        assert!(msg.contains("`p`") && line.is_some(), "{msg}");
        assert!(err("[[faults]]\nat_tick = 1\nkind = \"explode\"\n").2.contains("link_down"));
    }

    #[test]
    fn a_section_of_another_mission_is_refused_with_its_line() {
        let (line, key, msg) = err("mission = \"formation\"\n\n[fusion]\nsensors = 4\n");
        assert_eq!((line, key.as_deref()), (Some(3), Some("fusion")), "{msg}");
        assert!(msg.contains("fusion scenarios") && msg.contains("formation scenario"), "{msg}");
        let (line, key, msg) = err("mission = \"fusion\"\n[fusion]\nsensors = 4\n[formation]\nradius = 3.0\n");
        assert_eq!((line, key.as_deref()), (Some(4), Some("formation")), "{msg}");
        let (_, key, msg) = err("mission = \"fusion\"\n[uav]\ncount = 3\n");
        assert_eq!(key.as_deref(), Some("uav"));
        assert!(msg.contains("formation and tracking scenarios"), "{msg}");
        // The default mission is formation; a tracking section there is foreign too.
        assert_eq!(err("[tracking]\ntargets = 1\n").1.as_deref(), Some("tracking"));
    }

    #[test]
    fn the_written_scenario_holds_only_its_missions_sections() {
        for mission in Mission::ALL {
            let s = Scenario::of(mission).resolved();
            let text = s.to_toml();
            let t: toml::Table = toml::from_str(&text).unwrap();
            for m in Mission::ALL {
                for section in m.sections() {
                    assert_eq!(
                        t.contains_key(*section),
                        mission.sections().contains(section),
                        "{mission:?}: {section}"
                    );
                }
            }
            assert_eq!(Scenario::from_toml_str(&text).unwrap(), s, "{mission:?} reads back as itself");
        }
    }

    #[test]
    fn setup_is_deterministic_and_separated() {
        let s = Scenario::default();
        let a = s.setup().unwrap();
        assert_eq!(a, s.setup().unwrap());
        for i in 0..9 {
            for j in i + 1..9 {
                assert!(a.uav_starts[i].dist(&a.uav_starts[j]) >= 15.0);
            }
        }
        assert_eq!(a.goals.len(), 9);
    }
}
