//! The tracking mission (thesis ch. 3): UAVs follow moving targets, each minimising the
//! trace of its filter's covariance of its assigned target over the horizon. Its section
//! `[tracking]`, the targets' truth and the UAVs' measurements of them, the scoring of every
//! filter's estimate, and the tracking objective.

use decswarm_core::error::FieldError;
use decswarm_core::ids::AgentId;
use decswarm_core::kalman::Estimate;
use decswarm_core::kinematics::UavState;
use decswarm_core::nbo::{Objective, Track, TrackingObjective};
use decswarm_core::sensor::{row_major, sample_gauss2, SensorNoise};
use decswarm_core::target::{TargetKind, TargetModel};
use decswarm_proto::{ConfigReply, Measurement, TargetRow, TrackRecord, TrackRow, UavTick};
use nalgebra::{DVector, Vector2};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scenario::{ControlMode, MissionFile, Scenario};
use crate::summary::{Figure, Over};
use crate::uav::{Arrival, Closing, Planned, UavMission, UavSections, UavTruth};
use crate::validate::{nonneg, pos, within};

/// A tracking scenario's own sections.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Tracking {
    #[serde(skip)]
    pub uavs: UavSections,
    pub tracking: TrackingSection,
}

impl MissionFile for Tracking {
    const SECTIONS: &'static [&'static str] = &["uav", "tracking", "nbo", "safety", "net", "world"];
    const PLOT_COLUMNS: &'static [&'static str] = &["tracking_err_m", "t_c_ms_mean"];
    const FIGURES: &'static [Figure] = &[
        Figure {
            column: Some("tracking_err_m"),
            label: "mean tracking error (m)",
            log_y: false,
            summary: &[("tracking_error_m", Over::Mean)],
        },
        Figure {
            column: None,
            label: "mean distance of a live UAV from its assigned target (m)",
            log_y: false,
            summary: &[("uav_target_range_m", Over::Mean), ("uav_target_range_max_m", Over::Max)],
        },
    ];

    fn read(text: &str) -> Result<Self, toml::de::Error> {
        Ok(Tracking { uavs: toml::from_str(text)?, ..toml::from_str(text)? })
    }
    fn write(&self) -> Vec<toml::Table> {
        vec![crate::scenario::table(&self.uavs), crate::scenario::table(self)]
    }
    fn validate(&self, sc: &Scenario) -> Result<(), FieldError> {
        self.uavs.validate(sc)?;
        self.tracking.validate(self.uavs.uav.count)?;
        if self.tracking.fusion == Some(TrackFusion::Central) && sc.control == ControlMode::Decentralized {
            return Err(FieldError::new(
                "tracking.fusion",
                "= \"central\" needs `control` = \"centralized\": decentralized UAVs have no fusion centre",
            ));
        }
        Ok(())
    }
    /// The filters' place, written out.
    fn resolve(&mut self, sc: &Scenario) {
        self.tracking.fusion = Some(self.tracking.fusion_under(sc.control));
    }
    /// A tracked target per UAV, among the scenario's targets.
    fn check_config(&self, c: &ConfigReply) -> Result<(), FieldError> {
        let (n, targets) = (self.uavs.uav.count, self.tracking.targets);
        if c.observes.len() != n {
            return Err(FieldError::new(
                "observes",
                format!("holds {} tracked targets for {n} UAVs", c.observes.len()),
            ));
        }
        if let Some(t) = c.observes.iter().find(|&&t| t as usize >= targets) {
            return Err(FieldError::new("observes", format!("names target {t} of {targets}")));
        }
        Ok(())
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

impl TrackingSection {
    /// The tracking filters' place: as set, or by the control mode.
    pub fn fusion_under(&self, control: ControlMode) -> TrackFusion {
        self.fusion.unwrap_or(match control {
            ControlMode::Centralized => TrackFusion::Central,
            ControlMode::Decentralized => TrackFusion::PerUav,
        })
    }

    /// The targets a UAV assigned to `assigned` measures each tick, in order.
    pub fn measured_targets(&self, assigned: u32) -> Vec<u32> {
        match self.measure {
            TrackMeasure::Assigned => vec![assigned],
            TrackMeasure::All => (0..self.targets as u32).collect(),
        }
    }

    /// The filters' target model at the scenario's dt.
    pub fn model(&self, dt: f64) -> TargetModel {
        TargetModel::new(self.target_model, dt, self.q)
    }

    /// The tracking prior of a target: truth-free, from the scenario's P₀ around a position.
    pub fn prior(&self, model: &TargetModel, at: [f64; 2]) -> Estimate {
        Estimate::new(model.state(at, [0.0, 0.0]), model.p0(self.p0_pos, self.p0_vel, self.p0_acc))
    }
}

impl TrackingSection {
    pub fn validate(&self, uavs: usize) -> Result<(), FieldError> {
        if self.targets == 0 || self.targets > uavs {
            return Err(FieldError::new("tracking.targets", "must be between 1 and `uav.count`"));
        }
        nonneg("tracking.q", self.q)?;
        within("tracking.target_speed", self.target_speed, 0.0, 1e3)?;
        within("tracking.spread_deg", self.spread_deg, -360.0, 360.0)?;
        pos("tracking.p0_pos", self.p0_pos)?;
        pos("tracking.p0_vel", self.p0_vel)?;
        pos("tracking.p0_acc", self.p0_acc)
    }
}

impl UavMission for Tracking {
    fn uavs(&self) -> &UavSections {
        &self.uavs
    }
    fn goals(&self, starts: &[UavState], _rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
        vec![[0.0; 3]; starts.len()]
    }
    /// UAV i follows target i mod targets.
    fn observes(&self, n: usize) -> Vec<u32> {
        (0..n).map(|i| (i % self.tracking.targets) as u32).collect()
    }
    fn arrival(&self) -> Option<Arrival> {
        None
    }
    fn tracking(&self) -> Option<&TrackingSection> {
        Some(&self.tracking)
    }
    fn truth(&self, sc: &Scenario, observes: &[u32]) -> Box<dyn UavTruth> {
        Box::new(Targets::new(sc, &self.tracking, observes))
    }
    /// The thesis's cost (eq. 3.1). Decentralized (per-UAV fusion, the only kind such a
    /// run has): w1·tr P of the deciding UAV's own filter of its assigned target, fed by
    /// its own measurements only, plus the collision term with its neighbours. Their
    /// controls are optimised jointly, but their filters are not its cost (their own
    /// planners score them); its filters of other targets (`measure = "all"`) are scored
    /// but not planned for. At the centre, per-UAV fusion: each UAV's filter of its
    /// assigned target, from the estimates the UAVs shared; central fusion: the centre's
    /// filter of every target, fed by every UAV that measures it.
    fn objective(&self, sc: &Scenario, p: &dyn Planned) -> Objective {
        let t = &self.tracking;
        let model = t.model(sc.dt);
        let own = |m: usize| {
            let target = p.assigned(m);
            let s = p.state(m);
            let prior = p.estimate(m, target).unwrap_or_else(|| t.prior(&model, [s.x, s.y]));
            Track { tracker: AgentId::uav(p.id(m)), target, prior, observers: vec![m] }
        };
        let tracks = match (p.centre(), t.fusion_under(sc.control)) {
            (false, _) => vec![own(0)],
            (true, TrackFusion::PerUav) => (0..p.count()).map(own).collect(),
            (true, TrackFusion::Central) => (0..t.targets as u32)
                .map(|target| {
                    let first = p.state(0);
                    let prior = p.centre_estimate(target).unwrap_or_else(|| t.prior(&model, [first.x, first.y]));
                    let observers =
                        (0..p.count()).filter(|&m| t.measured_targets(p.assigned(m)).contains(&target)).collect();
                    Track { tracker: AgentId::CENTRAL, target, prior, observers }
                })
                .collect(),
        };
        Objective::Tracking(TrackingObjective { model, noise: t.sensor, tracks })
    }
    fn boxed(&self) -> Box<dyn UavMission> {
        Box::new(self.clone())
    }
    /// The targets' tracks are the run's own rows; nothing else to draw.
    fn outlines(&self) -> Vec<Vec<[f64; 2]>> {
        vec![]
    }
}

/// The truth of the targets (tracking).
struct Targets {
    model: TargetModel,
    x: Vec<DVector<f64>>,
    sensor: SensorNoise,
    /// measures[i]: the targets UAV i measures each tick, in order.
    measures: Vec<Vec<u32>>,
    /// assigned[i]: the target UAV i follows.
    assigned: Vec<u32>,
    /// The fusion centre's filters are scored (central tracking fusion): the world takes
    /// the command centre's plan, which carries their record.
    central: bool,
}

impl Targets {
    fn new(sc: &Scenario, t: &TrackingSection, observes: &[u32]) -> Self {
        let model = t.model(sc.dt);
        let x = (0..t.targets)
            .map(|j| {
                // one target flies along 45°; three diverge at −spread, 0, +spread around it
                let off = if t.targets == 1 { 0.0 } else { (j as f64 - (t.targets as f64 - 1.0) / 2.0) * t.spread_deg };
                let a = (45.0 + off).to_radians();
                model.state([20.0 + 5.0 * j as f64, 20.0], [t.target_speed * a.cos(), t.target_speed * a.sin()])
            })
            .collect();
        let measures = observes.iter().map(|&o| t.measured_targets(o)).collect();
        let central = t.fusion_under(sc.control) == TrackFusion::Central;
        Targets { model, x, sensor: t.sensor, measures, assigned: observes.to_vec(), central }
    }

    fn rows(&self) -> Vec<TargetRow> {
        let row = |(j, x): (usize, &DVector<f64>)| TargetRow {
            id: j as u32,
            pos: [x[0], x[1]],
            speed: x[2].hypot(x[3]),
            heading: x[3].atan2(x[2]),
        };
        self.x.iter().enumerate().map(row).collect()
    }

    /// Constant speed, as the thesis and DESIGN.md have it: the truth moves without
    /// process noise. The trackers' filters still model it as NCA with q (their assumed
    /// noise); with that noise in the truth too, a target's speed random-walks to over
    /// 100 m/s within the 75-s run and no 20-m/s UAV can follow.
    fn advance(&mut self) {
        for x in self.x.iter_mut() {
            *x = self.model.predict(x);
        }
    }
}

impl UavTruth for Targets {
    /// A draw of UAV i's measurement of each target it measures.
    fn measure(&mut self, i: usize, s: &UavState, rng: &mut ChaCha8Rng) -> Vec<Measurement> {
        let mut meas = vec![];
        for &j in self.measures.get(i).into_iter().flatten() {
            let tx = &self.x[j as usize];
            let r = self.sensor.r(s.pos(), [tx[0], tx[1]]);
            let z = sample_gauss2(rng, &r) + Vector2::new(tx[0], tx[1]);
            meas.push(Measurement { target: j, z: [z[0], z[1]], r: row_major(&r) });
        }
        meas
    }
    fn dim(&self) -> usize {
        self.model.dim()
    }
    fn wants_plan(&self) -> bool {
        self.central
    }
    /// The targets' rows, every filter's record of the tick against its target's truth and
    /// their mean position error (the figure `tracking_err_m`); then the targets move, and
    /// the live UAVs' mean distance from their assigned targets at the tick's end is the
    /// second figure.
    fn close(&mut self, tick: &mut UavTick, at: &Closing, records: Vec<(AgentId, TrackRecord)>) {
        tick.targets = self.rows();
        // A record of a target the run does not have is nobody's: dropped.
        tick.tracks = records
            .into_iter()
            .filter_map(|(tracker, record)| {
                let truth = self.x.get(record.target as usize)?.as_slice().to_vec();
                Some(TrackRow { tracker, record, truth })
            })
            .collect();
        let err = |t: &TrackRow| (t.record.x[0] - t.truth[0]).hypot(t.record.x[1] - t.truth[1]);
        let n = tick.tracks.len();
        let tracking_err = (n > 0).then(|| tick.tracks.iter().map(err).sum::<f64>() / n as f64);
        self.advance();
        let (sum, n) = (0..at.states.len())
            .filter(|&i| !at.dead[i])
            .filter_map(|i| {
                let x = self.x.get(*self.assigned.get(i)? as usize)?;
                Some((at.states[i].x - x[0]).hypot(at.states[i].y - x[1]))
            })
            .fold((0.0, 0usize), |(s, n), d| (s + d, n + 1));
        let range = (n > 0).then(|| sum / n as f64);
        tick.figures = vec![tracking_err, range];
    }
}
