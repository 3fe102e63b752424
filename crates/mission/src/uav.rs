//! What every mission whose agents are UAVs shares: the `[uav]`, `[nbo]`, `[safety]` and
//! `[net]` sections, and the traits through which a UAV mission adds its own part to the
//! UAVs' machinery: [`UavMission`] (its set-up and its agents' objective) and [`UavTruth`]
//! (its part of the world's truth). [`Flight`] is a scenario seen as a UAV mission.

use std::ops::Deref;

use decswarm_core::error::FieldError;
use decswarm_core::ids::AgentId;
use decswarm_core::kalman::Estimate;
use decswarm_core::kinematics::{ProcessNoise, UavParams, UavState};
use decswarm_core::nbo::Env;
use decswarm_core::nbo::{NboWeights, Objective};
use decswarm_core::obstacle::{Obstacle, ObstacleSection};
use decswarm_core::safety::{SafetyMethod, SafetySection};
use decswarm_core::wind::WindSection;
use decswarm_proto::{Measurement, TrackRecord, UavTick};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scenario::{ControlMode, Scenario};
use crate::tracking::TrackingSection;
use crate::validate::{nonneg, point, pos, within};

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
    /// The largest climb or sink rate (m/s) of a 3D formation's UAVs (ours); 2D runs do
    /// not climb.
    pub climb_max: f64,
}

impl Default for UavSection {
    fn default() -> Self {
        UavSection {
            count: 9,
            start: StartBox::default(),
            kinematics: UavParams::default(),
            noise: ProcessNoise::default(),
            climb_max: 5.0,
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
    /// Whether the UAVs plan with the mean wind of `[world.wind]` (ours; the gusts they
    /// never know).
    pub knows_wind: bool,
    /// The obstacle term's weight and reach (m), ours: see `decswarm_core::nbo::NboWeights`.
    pub w_obs: f64,
    pub d_obs: f64,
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
            knows_wind: true,
            w_obs: w.w_obs,
            d_obs: w.d_obs,
        }
    }
}

impl NboSection {
    pub fn weights(&self) -> NboWeights {
        NboWeights {
            horizon: self.horizon,
            w1: self.w1,
            w2: self.w2,
            d_coll: self.d_coll,
            w_obs: self.w_obs,
            d_obs: self.d_obs,
            ..NboWeights::default()
        }
    }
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
    /// The communication range (m, ours; unlimited when absent): a UAV hears the state of
    /// tick k only from UAVs within this distance of it at tick k, and its neighbourhood
    /// picks among those. Decentralized runs only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub range_m: Option<f64>,
}

impl Default for NetSection {
    fn default() -> Self {
        NetSection { state_scope: StateScope::default(), uavs_per_process: 1, range_m: None }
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

/// `[world]`: what the world adds to the thesis's calm, empty field (ours).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldSection {
    pub wind: WindSection,
    /// `[[world.obstacles]]`: circles and convex polygons no UAV should enter.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<ObstacleSection>,
}

impl WorldSection {
    /// The obstacles, checked ([`WorldSection::validate`] has refused a wrong one).
    pub fn obstacles(&self) -> Vec<Obstacle> {
        decswarm_core::obstacle::obstacles(&self.obstacles).unwrap_or_default()
    }

    pub fn validate(&self) -> Result<(), FieldError> {
        self.wind.validate()?;
        decswarm_core::obstacle::obstacles(&self.obstacles)?;
        if self.obstacles.len() > 1000 {
            return Err(FieldError::new("world.obstacles", "must hold at most 1000 obstacles"));
        }
        Ok(())
    }
}

/// The sections every UAV mission has. Each keeps its own unknown keys out; the top level
/// is checked by the scenario's reader.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UavSections {
    pub uav: UavSection,
    pub nbo: NboSection,
    /// The safety layer (off unless `min_separation` > 0).
    pub safety: SafetySection,
    /// How the UAVs exchange their states.
    pub net: NetSection,
    /// Wind, beyond the thesis.
    pub world: WorldSection,
}

impl UavSections {
    /// Their names as the file writes them.
    pub const NAMES: [&'static str; 5] = ["uav", "nbo", "safety", "net", "world"];

    /// The kinematics with the scenario's dt.
    pub fn kinematics(&self, dt: f64) -> UavParams {
        UavParams { dt, ..self.uav.kinematics }
    }

    /// Every value of the four sections in range, and the range against the control mode
    /// and the safety layer.
    pub fn validate(&self, sc: &Scenario) -> Result<(), FieldError> {
        let dt = sc.dt;
        self.kinematics(dt).validate().map_err(|e| e.under("uav.kinematics"))?;
        let n = &self.uav.noise;
        for (k, v) in [("speed", n.speed), ("heading", n.heading), ("x", n.x), ("y", n.y)] {
            nonneg(&format!("uav.noise.{k}"), v)?;
        }
        within("uav.climb_max", self.uav.climb_max, 0.0, 100.0)?;
        if self.uav.count == 0 {
            return Err(FieldError::new("uav.count", "must be at least 1"));
        }
        if self.uav.count > 1000 {
            return Err(FieldError::new("uav.count", "must be at most 1000"));
        }
        if !(1..=1000).contains(&self.net.uavs_per_process) {
            return Err(FieldError::new(
                "net.uavs_per_process",
                format!("must lie in [1, 1000], found {}", self.net.uavs_per_process),
            ));
        }
        let st = &self.uav.start;
        point("uav.start.center", st.center)?;
        pos("uav.start.size[0]", st.size[0])?;
        pos("uav.start.size[1]", st.size[1])?;
        point("uav.start.size", st.size)?;
        within("uav.start.min_separation", st.min_separation, 0.0, 1e4)?;
        nonneg("uav.start.speed", st.speed)?;
        within("uav.start.heading", st.heading, -1e3, 1e3)?;
        self.validate_nbo()?;
        self.safety.validate()?;
        self.world.validate()?;
        if self.safety.on() && !self.world.obstacles.is_empty() && self.world.wind.on() {
            return Err(FieldError::new(
                "world.obstacles",
                "cannot be kept clear by the safety layer in wind: a braking UAV drifts with the wind, so its fallback never stops short of a fixed obstacle (remove [world.wind] or set safety.min_separation = 0)",
            ));
        }
        if self.safety.on() && !self.world.obstacles.is_empty() && self.safety.method == SafetyMethod::Cbf {
            return Err(FieldError::new(
                "safety.method",
                "cbf keeps UAVs apart only, not out of obstacles: use \"fallback\" with [[world.obstacles]]",
            ));
        }
        self.validate_range(sc)
    }

    /// The world the UAVs plan in: the mean wind they know, and the obstacles.
    pub fn planned_env(&self) -> Env {
        Env { wind: self.planned_wind(), obstacles: self.world.obstacles().into() }
    }

    /// The mean wind the UAVs plan with: `[world.wind]`'s mean when `[nbo] knows_wind`.
    pub fn planned_wind(&self) -> [f64; 2] {
        if self.nbo.knows_wind {
            self.world.wind.mean
        } else {
            [0.0, 0.0]
        }
    }

    fn validate_range(&self, sc: &Scenario) -> Result<(), FieldError> {
        let Some(r) = self.net.range_m else { return Ok(()) };
        within("net.range_m", r, 0.0, 1e7)?;
        pos("net.range_m", r)?;
        if sc.control == ControlMode::Centralized {
            return Err(FieldError::new(
                "net.range_m",
                "applies to decentralized runs only: the command centre hears every UAV",
            ));
        }
        let s = &self.safety;
        if s.on() {
            let f = decswarm_core::safety::Filter::new(
                &self.kinematics(sc.dt),
                s.min_separation,
                &self.uav.noise,
                s.noise_sigmas,
            );
            let need = f.interaction_radius();
            if r < need {
                return Err(FieldError::new(
                    "net.range_m",
                    format!(
                        "is {r} m, below the safety layer's interaction radius of {need:.1} m: the layer cannot \
                         keep clear of UAVs it does not hear"
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_nbo(&self) -> Result<(), FieldError> {
        let w = self.nbo.weights();
        w.validate().map_err(|e| e.under("nbo"))?;
        if let Neighbourhood::Radius(r) = self.nbo.neighbourhood_radius {
            pos("nbo.neighbourhood_radius", r)?;
        }
        if self.nbo.max_iterations == 0 || self.nbo.max_iterations > 1_000_000 {
            return Err(FieldError::new(
                "nbo.max_iterations",
                format!("must lie in [1, 1000000], found {}", self.nbo.max_iterations),
            ));
        }
        if self.nbo.horizon > 100 {
            return Err(FieldError::new("nbo.horizon", format!("must be at most 100, found {}", self.nbo.horizon)));
        }
        pos("nbo.tolerance", self.nbo.tolerance)
    }
}

/// A formation's arrival: every live UAV within `tolerance` of its goal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arrival {
    pub tolerance: f64,
    /// The run ends once they are.
    pub stop: bool,
}

/// A mission whose agents are UAVs: what it adds to the UAVs' machinery. Every method is
/// required, so a new mission cannot leave one out.
pub trait UavMission: Send + Sync {
    /// Its `[uav]`, `[nbo]`, `[safety]` and `[net]`.
    fn uavs(&self) -> &UavSections;
    /// Each UAV's goal, drawn after the start states from the same generator (a
    /// formation's slots); `[0, 0]` each when the UAVs have none.
    fn goals(&self, starts: &[UavState], rng: &mut ChaCha8Rng) -> Vec<[f64; 3]>;
    /// Whether the UAVs fly in 3D (a 3D formation): the model gains altitude and climb.
    fn three_d(&self) -> bool {
        false
    }
    /// The target each UAV is assigned to (tracking); empty without targets.
    fn observes(&self, n: usize) -> Vec<u32>;
    /// When the UAVs have goals to reach: the arrival that T_f measures.
    fn arrival(&self) -> Option<Arrival>;
    /// When the UAVs track targets: the targets, their model and the filters' place.
    fn tracking(&self) -> Option<&TrackingSection>;
    /// The mission's part of the world's truth.
    fn truth(&self, sc: &Scenario, observes: &[u32]) -> Box<dyn UavTruth>;
    /// The objective a planner optimises over the UAVs it plans for.
    fn objective(&self, sc: &Scenario, p: &dyn Planned) -> Objective;
    /// Itself, owned (an agent keeps its mission for the whole run).
    fn boxed(&self) -> Box<dyn UavMission>;
    /// What a plot of the UAVs' tracks draws under them (a formation's outline), as
    /// polylines; none to draw.
    fn outlines(&self) -> Vec<Vec<[f64; 2]>>;
}

/// A UAV mission's part of the world's truth: what the UAVs measure, and the mission's
/// figures of a tick.
pub trait UavTruth: Send {
    /// What UAV `i` at `s` measures this tick, drawn from the world's generator (in UAV
    /// order, so that the noise is reproducible).
    fn measure(&mut self, i: usize, s: &UavState, rng: &mut ChaCha8Rng) -> Vec<Measurement>;
    /// The state dimension of the filters' records the controls carry; 0 without.
    fn dim(&self) -> usize;
    /// Whether a tick also waits for the command centre's plan, whose records are scored.
    fn wants_plan(&self) -> bool;
    /// Closes the tick: the mission's figures into `tick` from the UAVs' states at its end,
    /// their goals and the filters' records of the tick; then its own truth moves on.
    fn close(&mut self, tick: &mut UavTick, at: &Closing, records: Vec<(AgentId, TrackRecord)>);
}

/// The UAVs at the end of a tick, as a mission's truth scores them.
pub struct Closing<'a> {
    pub states: &'a [UavState],
    pub goals: &'a [[f64; 3]],
    pub dead: &'a [bool],
}

/// What a planner knows of the UAVs it plans for, `m` = 0, 1, …: the deciding UAV first
/// and its neighbours when decentralized, every UAV whose state came at the centre.
pub trait Planned {
    /// How many UAVs it plans for (at least one).
    fn count(&self) -> usize;
    /// The UAV's index in the run.
    fn id(&self, m: usize) -> usize;
    fn state(&self, m: usize) -> UavState;
    fn goal(&self, m: usize) -> [f64; 3];
    /// The target UAV `m` is assigned to.
    fn assigned(&self, m: usize) -> u32;
    /// Whether the command centre plans (else a UAV, for itself and its neighbours).
    fn centre(&self) -> bool;
    /// UAV `m`'s filter of `target` as the planner knows it: its own when decentralized,
    /// the one the UAV shared at the centre; None before there is one.
    fn estimate(&self, m: usize, target: u32) -> Option<Estimate>;
    /// The centre's own filter of `target` (central tracking fusion).
    fn centre_estimate(&self, target: u32) -> Option<Estimate>;
}

/// A scenario whose agents are UAVs, with its mission's part: the scenario's common keys
/// through `Deref`, the UAV sections by name.
#[derive(Clone, Copy)]
pub struct Flight<'a> {
    pub sc: &'a Scenario,
    pub mission: &'a dyn UavMission,
}

impl Deref for Flight<'_> {
    type Target = Scenario;
    fn deref(&self) -> &Scenario {
        self.sc
    }
}

impl<'a> Flight<'a> {
    pub fn uav(&self) -> &'a UavSection {
        &self.mission.uavs().uav
    }
    pub fn nbo(&self) -> &'a NboSection {
        &self.mission.uavs().nbo
    }
    pub fn safety(&self) -> &'a SafetySection {
        &self.mission.uavs().safety
    }
    pub fn net(&self) -> &'a NetSection {
        &self.mission.uavs().net
    }
    pub fn world(&self) -> &'a WorldSection {
        &self.mission.uavs().world
    }
    /// When the UAVs track targets.
    pub fn tracking(&self) -> Option<&'a TrackingSection> {
        self.mission.tracking()
    }
    /// The kinematics with the scenario's dt; in 3D (a 3D formation) with the climb rate's
    /// bound, `[uav] climb_max`.
    pub fn kinematics(&self) -> UavParams {
        let k = self.mission.uavs().kinematics(self.sc.dt);
        if self.mission.three_d() {
            UavParams { climb_max: self.uav().climb_max, ..k }
        } else {
            k
        }
    }
    /// How many targets the UAVs track, and the state dimension of their filters (of the
    /// estimates they share); 0 and 0 without targets.
    pub fn targets(&self) -> (u32, usize) {
        self.tracking().map_or((0, 0), |t| (t.targets as u32, t.model(self.sc.dt).dim()))
    }
    /// The run's safety filter, when the layer is on.
    pub fn safety_filter(&self) -> Option<decswarm_core::safety::Filter> {
        let s = self.safety();
        s.on().then(|| {
            let f = decswarm_core::safety::Filter::new(
                &self.kinematics(),
                s.min_separation,
                &self.uav().noise,
                s.noise_sigmas,
            )
            .with_method(s.method)
            .with_obstacles(self.world().obstacles());
            // The wind the layer assumes: the mean when the UAVs know it, within the gust's
            // cut (the world keeps to it) and any mean they do not know.
            let w = &self.world().wind;
            if !w.on() {
                return f;
            }
            let known = self.mission.uavs().planned_wind();
            let unknown = (w.mean[0] - known[0]).abs().max((w.mean[1] - known[1]).abs());
            f.with_wind(known, s.noise_sigmas * w.gust_sigma + unknown)
        })
    }
}
