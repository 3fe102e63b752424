//! The scenario file (TOML): its schema and defaults (DESIGN.md's thesis settings) here;
//! reading it, with errors that name the line and the dotted key, in `parse`; the range of
//! every value in `validate`; the deterministic set-up every process derives from it (start
//! states, goals, assignment, sensor graph) in `setup`; and `--set`'s edits in `edit`.
//!
//! Unknown keys are errors, and so is a section of another mission. Parsing is a pure
//! function of the text, so the orchestrator and every child agree.

mod edit;
mod parse;
mod setup;
mod validate;

pub use edit::{apply_sets, set_key};
pub use setup::Setup;

use serde::{Deserialize, Serialize};

use decswarm_core::error::FieldError;
use decswarm_core::fault::{Fault, ScheduledFault};
use decswarm_core::formation::{Assignment, Shape, ShapeKind};
use decswarm_core::fusion::FusionRule;
use decswarm_core::ids::AgentId;
use decswarm_core::kinematics::{ProcessNoise, UavParams};
use decswarm_core::nbo::NboWeights;
use decswarm_core::safety::SafetySection;
use decswarm_core::sensor::SensorNoise;
use decswarm_core::target::TargetKind;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mission {
    Formation,
    Tracking,
    Fusion,
}

impl Mission {
    pub const ALL: [Mission; 3] = [Mission::Formation, Mission::Tracking, Mission::Fusion];

    /// The name `mission = "…"` gives it.
    pub fn name(self) -> &'static str {
        match self {
            Mission::Formation => "formation",
            Mission::Tracking => "tracking",
            Mission::Fusion => "fusion",
        }
    }

    /// The mission as the code that only UAVs run takes it; None for a mission without
    /// UAVs (fusion), so that code never has to rule one out at run time.
    pub fn uav(self) -> Option<UavMission> {
        match self {
            Mission::Formation => Some(UavMission::Formation),
            Mission::Tracking => Some(UavMission::Tracking),
            Mission::Fusion => None,
        }
    }

    /// Whether its UAVs fly to goals of their own (a formation's slots, T_f).
    pub fn has_goals(self) -> bool {
        self.uav().is_some_and(UavMission::has_goals)
    }

    /// The scenario sections that belong to this mission; any other mission's section in
    /// its file is an error.
    pub fn sections(self) -> &'static [&'static str] {
        match self {
            Mission::Formation => &["uav", "formation", "nbo", "safety", "net"],
            Mission::Tracking => &["uav", "tracking", "nbo", "safety", "net"],
            Mission::Fusion => &["fusion"],
        }
    }
}

/// A mission whose agents are UAVs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UavMission {
    Formation,
    Tracking,
}

impl UavMission {
    /// Whether each UAV flies to a goal of its own.
    pub fn has_goals(self) -> bool {
        match self {
            UavMission::Formation => true,
            UavMission::Tracking => false,
        }
    }

    /// Whether the UAVs track targets.
    pub fn tracks(self) -> bool {
        match self {
            UavMission::Formation => false,
            UavMission::Tracking => true,
        }
    }
}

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

/// `neighbourhood_radius`: "nearest" (the thesis), a radius in metres, or "inf".
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Neighbourhood {
    Nearest,
    Radius(f64),
    All,
}

impl Serialize for Neighbourhood {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Neighbourhood::Nearest => s.serialize_str("nearest"),
            Neighbourhood::All => s.serialize_str("inf"),
            Neighbourhood::Radius(r) => s.serialize_f64(*r),
        }
    }
}

impl<'de> Deserialize<'de> for Neighbourhood {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            S(String),
            F(f64),
            I(i64),
        }
        match Raw::deserialize(d)? {
            Raw::S(s) if s == "nearest" => Ok(Neighbourhood::Nearest),
            Raw::S(s) if s == "inf" => Ok(Neighbourhood::All),
            Raw::S(s) => {
                Err(serde::de::Error::custom(format!("expected \"nearest\", \"inf\" or metres, found \"{s}\"")))
            }
            Raw::F(f) => Ok(Neighbourhood::Radius(f)),
            Raw::I(i) => Ok(Neighbourhood::Radius(i as f64)),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartBox {
    pub center: [f64; 2],
    pub size: [f64; 2],
    pub min_separation: f64,
    /// Initial speed (m/s) and heading (rad) of every UAV.
    pub speed: f64,
    pub heading: f64,
}

impl Default for StartBox {
    fn default() -> Self {
        StartBox { center: [0.0, 0.0], size: [100.0, 100.0], min_separation: 15.0, speed: 5.0, heading: 0.785 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UavSection {
    pub count: usize,
    pub start: StartBox,
    pub kinematics: UavParams,
    pub noise: ProcessNoise,
}

impl Default for UavSection {
    fn default() -> Self {
        UavSection {
            count: 9,
            start: StartBox::default(),
            kinematics: UavParams::default(),
            noise: ProcessNoise::default(),
        }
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

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NboSection {
    pub horizon: usize,
    pub w1: f64,
    pub w2: f64,
    pub d_coll: f64,
    pub neighbourhood_radius: Neighbourhood,
    pub max_iterations: usize,
    pub tolerance: f64,
}

impl Default for NboSection {
    fn default() -> Self {
        let w = NboWeights::default();
        NboSection {
            horizon: w.horizon,
            w1: w.w1,
            w2: w.w2,
            d_coll: w.d_coll,
            neighbourhood_radius: Neighbourhood::Nearest,
            max_iterations: 200,
            tolerance: 1e-4,
        }
    }
}

impl NboSection {
    pub fn weights(&self) -> NboWeights {
        NboWeights { horizon: self.horizon, w1: self.w1, w2: self.w2, d_coll: self.d_coll, ..NboWeights::default() }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingSection {
    pub targets: usize,
    pub target_model: TargetKind,
    /// Process-noise intensity q of the target model.
    pub q: f64,
    /// Target speed (m/s); with 3 targets they diverge at ±spread_deg.
    pub target_speed: f64,
    pub spread_deg: f64,
    /// Initial P₀ diagonal: position and velocity (and acceleration) variances.
    pub p0_pos: f64,
    pub p0_vel: f64,
    pub p0_acc: f64,
    pub sensor: SensorNoise,
    /// Who filters the targets: each UAV its own (`per_uav`), or one fusion centre at the
    /// command centre (`central`). Unset, it is `central` under centralized control and
    /// `per_uav` under decentralized; `resolved()` writes it out.
    pub fusion: Option<TrackFusion>,
    /// Which targets each UAV measures every tick: its assigned one, or all of them.
    pub measure: TrackMeasure,
}

/// Where the tracking filters run (thesis §1 and ch. 3: a centralized system has a fusion
/// centre that takes every UAV's measurements).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackFusion {
    /// Each UAV keeps one Kalman filter per target it measures, fed by its own
    /// measurements only.
    PerUav,
    /// The command centre keeps one Kalman filter per target, fed every tick by every
    /// UAV's measurement of that target.
    Central,
}

/// Which targets a UAV measures each tick.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackMeasure {
    /// Only the target it is assigned to.
    #[default]
    Assigned,
    /// Every target (thesis §3.3: UAVs other than the assigned one measure each target).
    All,
}

impl Default for TrackingSection {
    fn default() -> Self {
        TrackingSection {
            targets: 1,
            target_model: TargetKind::Nca,
            q: 0.05,
            target_speed: 5.0,
            spread_deg: 40.0,
            p0_pos: 100.0,
            p0_vel: 25.0,
            p0_acc: 1.0,
            sensor: SensorNoise::default(),
            fusion: None,
            measure: TrackMeasure::Assigned,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GraphKind {
    /// Configuration I: D-regular.
    Regular,
    /// Configuration II: G(n, P_e), connected.
    Gnp,
    /// Configuration III: N_e edges, connected.
    Gnm,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphSection {
    pub kind: GraphKind,
    pub degree: usize,
    pub pe: f64,
    pub edges: usize,
    /// Seed of the graph draw; defaults to the scenario seed.
    pub seed: Option<u64>,
}

impl Default for GraphSection {
    fn default() -> Self {
        GraphSection { kind: GraphKind::Gnp, degree: 3, pe: 0.3, edges: 15, seed: None }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionSection {
    pub sensors: usize,
    pub graph: GraphSection,
    pub algorithm: FusionRule,
    pub alpha: f64,
    /// M: sensing ticks, then M communication ticks.
    pub m: usize,
    /// Sensors sit evenly on a circle of this radius around `center`.
    pub sensor_radius: f64,
    pub center: [f64; 2],
    /// Explicit sensor positions; empty means evenly on the circle above. The resolved
    /// scenario always lists them, so another tool can recompute every filter.
    pub positions: Vec<[f64; 2]>,
    /// The filters' model and their process-noise intensity q.
    pub target_model: TargetKind,
    pub q: f64,
    /// The truth's own process-noise intensity, in the same model: 0 (the default) moves
    /// the target at exactly constant velocity, the thesis's "constant velocity model",
    /// so that it stays inside the sensor field. With the filters' q = 0.05 instead, the
    /// jerk noise random-walked its speed until it left the field (12.6 km out after 300
    /// ticks, seed 1). Ours: the thesis gives no value.
    pub truth_q: f64,
    pub target_start: [f64; 2],
    pub target_velocity: [f64; 2],
    /// x̂₀ is the true start plus this offset in position; P₀ is diagonal.
    pub x0_offset: [f64; 2],
    pub p0_pos: f64,
    pub p0_vel: f64,
    pub p0_acc: f64,
    pub sensor: SensorNoise,
}

impl Default for FusionSection {
    fn default() -> Self {
        FusionSection {
            sensors: 10,
            graph: GraphSection::default(),
            algorithm: FusionRule::Consensus,
            alpha: 0.5,
            m: 3,
            sensor_radius: 200.0,
            center: [0.0, 0.0],
            positions: vec![],
            target_model: TargetKind::Nca,
            q: 0.05,
            truth_q: 0.0,
            target_start: [-100.0, -50.0],
            target_velocity: [2.0, 1.0],
            x0_offset: [5.0, -5.0],
            p0_pos: 100.0,
            p0_vel: 25.0,
            p0_acc: 1.0,
            sensor: SensorNoise::default(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    pub name: String,
    pub mission: Mission,
    pub control: ControlMode,
    pub clock: Clock,
    /// Realtime only: sim seconds per wall second.
    pub speed: f64,
    pub seed: u64,
    pub dt: f64,
    pub max_ticks: u64,
    /// Lockstep: how long the world waits for a control before holding the last one.
    pub step_deadline_ms: f64,
    pub uav: UavSection,
    pub formation: FormationSection,
    pub nbo: NboSection,
    pub tracking: TrackingSection,
    pub fusion: FusionSection,
    /// The safety layer (off unless `min_separation` > 0).
    pub safety: SafetySection,
    /// How the UAVs exchange their states.
    pub net: NetSection,
    pub faults: Vec<ScheduledFault>,
}

/// `[net]`: the state exchange, and how many UAVs a process flies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetSection {
    pub state_scope: StateScope,
    /// How many UAVs each UAV process of `decswarm run` flies (ours; DESIGN.md has one, the
    /// default). Above 1, consecutive UAVs share one process and one zenoh session, each
    /// still its own agent with its own keys, token and decisions: the same trajectories in
    /// lockstep, for a fraction of the per-process cost (kernel wake-ups and the router's
    /// links; see docs/performance.md, "Scaling"). A kill or pause of one of them takes the
    /// whole process, so its co-hosted UAVs with it. UAVs that join from another host
    /// (`--remote`) are one a process whatever this says.
    pub uavs_per_process: usize,
}

impl Default for NetSection {
    fn default() -> Self {
        NetSection { state_scope: StateScope::default(), uavs_per_process: 1 }
    }
}

/// `net.state_scope`: which other UAVs' states a UAV subscribes to.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateScope {
    /// Only those that can change its control, and those that may within a tick
    /// ([`crate::scope`]): the default.
    #[default]
    Near,
    /// Every other UAV's (N − 1 deliveries per UAV and tick), for comparison.
    All,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "scenario".into(),
            mission: Mission::Formation,
            control: ControlMode::Decentralized,
            clock: Clock::Lockstep,
            speed: 1.0,
            seed: 1,
            dt: 0.5,
            max_ticks: 400,
            step_deadline_ms: 2000.0,
            uav: UavSection::default(),
            formation: FormationSection::default(),
            nbo: NboSection::default(),
            tracking: TrackingSection::default(),
            fusion: FusionSection::default(),
            safety: SafetySection::default(),
            net: NetSection::default(),
            faults: vec![],
        }
    }
}

/// The largest coordinate a position may have, in metres: far beyond any swarm, and small
/// enough that squares and sums of distances stay finite and exact to a millimetre.
pub const MAX_COORD_M: f64 = 1e6;

impl Scenario {
    /// The scenario with everything derived filled in (sensor positions), as written to
    /// `scenario.toml` and served to the children.
    pub fn resolved(&self) -> Scenario {
        let mut s = self.clone();
        match s.mission {
            Mission::Formation => {}
            Mission::Tracking => s.tracking.fusion = Some(self.track_fusion()),
            Mission::Fusion => s.fusion.positions = self.sensor_positions(),
        }
        s
    }

    /// The tracking filters' place: as set, or by the control mode.
    pub fn track_fusion(&self) -> TrackFusion {
        self.tracking.fusion.unwrap_or(match self.control {
            ControlMode::Centralized => TrackFusion::Central,
            ControlMode::Decentralized => TrackFusion::PerUav,
        })
    }

    /// The targets a UAV assigned to `assigned` measures each tick, in order.
    pub fn measured_targets(&self, assigned: u32) -> Vec<u32> {
        match self.tracking.measure {
            TrackMeasure::Assigned => vec![assigned],
            TrackMeasure::All => (0..self.tracking.targets as u32).collect(),
        }
    }

    /// The scenario as TOML, with only its own mission's sections.
    pub fn to_toml(&self) -> String {
        let Ok(toml::Value::Table(mut t)) = toml::Value::try_from(self) else { return String::new() };
        for section in Mission::ALL.iter().flat_map(|m| m.sections()) {
            if !self.mission.sections().contains(section) {
                t.remove(*section);
            }
        }
        toml::to_string(&t).unwrap_or_default()
    }

    /// The kinematics with the scenario's dt.
    pub fn kinematics(&self) -> UavParams {
        UavParams { dt: self.dt, ..self.uav.kinematics }
    }

    pub fn n_uavs(&self) -> usize {
        match self.mission {
            Mission::Formation | Mission::Tracking => self.uav.count,
            Mission::Fusion => 0,
        }
    }

    pub fn n_sensors(&self) -> usize {
        match self.mission {
            Mission::Formation | Mission::Tracking => 0,
            Mission::Fusion => self.fusion.sensors,
        }
    }

    /// The run's safety filter, when the layer is on.
    pub fn safety_filter(&self) -> Option<decswarm_core::safety::Filter> {
        let s = &self.safety;
        s.on().then(|| {
            decswarm_core::safety::Filter::new(&self.kinematics(), s.min_separation, &self.uav.noise, s.noise_sigmas)
                .with_method(s.method)
        })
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

    /// Whether each UAV keeps tracking filters of its own (per-UAV tracking fusion).
    pub fn per_uav_trackers(&self) -> bool {
        self.mission.uav().is_some_and(UavMission::tracks) && self.track_fusion() == TrackFusion::PerUav
    }

    /// Whether the command centre is also the fusion centre (central tracking fusion).
    pub fn fusion_centre(&self) -> bool {
        self.mission.uav().is_some_and(UavMission::tracks) && self.track_fusion() == TrackFusion::Central
    }

    /// Whether every sensor hears every measurement (the centralized fusion bound).
    pub fn sensors_hear_all(&self) -> bool {
        self.mission.uav().is_none() && self.fusion.algorithm == FusionRule::Centralized
    }

    /// Whether the run has a central agent (centralized UAV missions).
    pub fn has_central(&self) -> bool {
        self.control == ControlMode::Centralized && self.mission.uav().is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert_eq!((line, key.as_deref()), (Some(2), Some("count")), "{msg}");
        assert_eq!(err("[uav]\ncount = -3\n").1.as_deref(), Some("count"));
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
        assert_eq!(Scenario::from_toml_str("[net]\nstate_scope = \"all\"\n").unwrap().net.uavs_per_process, 1);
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
            let s = Scenario { mission, ..Scenario::default() }.resolved();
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
