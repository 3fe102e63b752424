//! The fusion mission (thesis ch. 4): n static sensors on a random graph estimate one
//! target, each with its own Kalman filter and a fusion rule over its neighbours (consensus
//! against Bayesian fusion). Its section `[fusion]` and graph, the sensor field, the truth
//! with M sensing ticks then M communication ticks, and the score of every estimate.
//! A sensor's own step is [`crate::fusion_node`].

use std::collections::HashMap;

use decswarm_core::error::FieldError;
use decswarm_core::fusion::FusionRule;
use decswarm_core::graph::{self, Graph};
use decswarm_core::kalman::Estimate;
use decswarm_core::sensor::{row_major, sample_gauss2, SensorNoise};
use decswarm_core::target::{TargetKind, TargetModel};
use decswarm_proto::{ConfigReply, MissionTick, SensorEstimate, SensorMeas, SensorRow, SensorTick};
use nalgebra::{DVector, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scenario::{MissionFile, Scenario, MAX_COORD_M};
use crate::summary::{Figure, Over};
use crate::validate::{nonneg, point, pos, within};

/// A fusion scenario's own section.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Fusion {
    pub fusion: FusionSection,
}

impl MissionFile for Fusion {
    const SECTIONS: &'static [&'static str] = &["fusion"];
    const PLOT_COLUMNS: &'static [&'static str] = &["fusion_sq_err", "nees"];
    const FIGURES: &'static [Figure] = &[
        Figure {
            column: Some("fusion_sq_err"),
            label: "fusion error (1/n)Σ‖x̂ − x‖²",
            log_y: true,
            // The thesis's (1/Z)(1/n) Σ Σ ‖x̂ − x‖², over the Z ticks scored.
            summary: &[("fusion_error", Over::Mean), ("fusion_ticks", Over::Count)],
        },
        Figure {
            column: Some("fusion_pos_sq_err"),
            label: "position error² (m²)",
            log_y: false,
            summary: &[("fusion_pos_rmse_m", Over::RootMean)],
        },
        Figure { column: Some("nees"), label: "NEES", log_y: false, summary: &[("nees", Over::Mean)] },
        Figure {
            column: None,
            label: "the target's distance from the sensor field's centre (m)",
            log_y: false,
            summary: &[("target_max_range_m", Over::Max)],
        },
    ];

    fn read(text: &str) -> Result<Self, toml::de::Error> {
        toml::from_str(text)
    }
    fn write(&self) -> Vec<toml::Table> {
        vec![crate::scenario::table(self)]
    }
    fn validate(&self, sc: &Scenario) -> Result<(), FieldError> {
        self.fusion.validate()?;
        if let Some(k) = self.fusion.switch_every {
            if k == 0 {
                return Err(FieldError::new("fusion.switch_every", "must be at least 1 tick"));
            }
            if sc.max_ticks / k > MAX_EPOCHS {
                return Err(FieldError::new(
                    "fusion.switch_every",
                    format!(
                        "= {k} draws {} graphs over max_ticks = {}; at most {MAX_EPOCHS}",
                        sc.max_ticks / k,
                        sc.max_ticks
                    ),
                ));
            }
        }
        Ok(())
    }
    /// The sensor positions, written out so that another tool can recompute every filter.
    fn resolve(&mut self, _sc: &Scenario) {
        self.fusion.positions = self.fusion.sensor_positions();
    }
    fn check_config(&self, _c: &ConfigReply) -> Result<(), FieldError> {
        Ok(())
    }
}

impl Fusion {
    /// The epoch of tick k: 0 throughout a run that does not switch.
    pub fn epoch(&self, k: u64) -> u64 {
        self.fusion.switch_every.map_or(0, |s| k / s)
    }

    /// Every graph of a run of `max_ticks`, each with its first tick: one without
    /// switching.
    pub fn graphs(&self, seed: u64, max_ticks: u64) -> Result<Vec<(u64, Graph)>, FieldError> {
        let last = self.epoch(max_ticks.saturating_sub(1));
        let every = self.fusion.switch_every.unwrap_or(0);
        (0..=last).map(|e| Ok((e * every, self.graph_of_epoch(seed, e)?))).collect()
    }

    /// The sensor graph, from its own seed (the scenario's unless `graph.seed` is set).
    pub fn graph(&self, seed: u64) -> Result<Graph, FieldError> {
        self.graph_of_epoch(seed, 0)
    }

    /// The graph of switching epoch `e` (ticks e·K to (e + 1)·K − 1 with `switch_every =
    /// K`): a new draw of the same kind, from the same seed's ChaCha stream e, so epoch 0
    /// is the fixed graph of a run that does not switch.
    pub fn graph_of_epoch(&self, seed: u64, e: u64) -> Result<Graph, FieldError> {
        let f = &self.fusion;
        let mut grng = ChaCha8Rng::seed_from_u64(f.graph.seed.unwrap_or(seed) ^ 0x6772_6170_6800);
        grng.set_stream(e);
        match f.graph.kind {
            GraphKind::Regular => graph::regular(f.sensors, f.graph.degree, &mut grng),
            GraphKind::Gnp => graph::gnp(f.sensors, f.graph.pe, &mut grng),
            GraphKind::Gnm => graph::gnm_connected(f.sensors, f.graph.edges, &mut grng),
        }
        .map_err(|e| FieldError::new("fusion.graph", format!("cannot be drawn: {e}")))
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

/// The most graphs a switching run may draw (`max_ticks / switch_every`).
pub const MAX_EPOCHS: u64 = 10_000;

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
    /// Time-varying graphs (the thesis's future work; ours): every K ticks a new graph of
    /// the same kind is drawn, seeded. Absent: one graph for the whole run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub switch_every: Option<u64>,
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
            switch_every: None,
        }
    }
}

impl FusionSection {
    /// Sensor positions: as listed, or evenly on the circle.
    pub fn sensor_positions(&self) -> Vec<[f64; 2]> {
        if !self.positions.is_empty() {
            return self.positions.clone();
        }
        (0..self.sensors)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / self.sensors as f64;
                [self.center[0] + self.sensor_radius * a.cos(), self.center[1] + self.sensor_radius * a.sin()]
            })
            .collect()
    }
}

impl FusionSection {
    pub fn validate(&self) -> Result<(), FieldError> {
        let f = self;
        if f.sensors < 2 || f.sensors > 1000 {
            return Err(FieldError::new("fusion.sensors", "must be between 2 and 1000"));
        }
        if f.m == 0 {
            return Err(FieldError::new("fusion.m", "must be at least 1"));
        }
        if !(0.0..=1.0).contains(&f.alpha) {
            return Err(FieldError::new(
                "fusion.alpha",
                format!("must lie in [0, 1], found {}", decswarm_core::error::short(f.alpha)),
            ));
        }
        nonneg("fusion.q", f.q)?;
        nonneg("fusion.truth_q", f.truth_q)?;
        within("fusion.q", f.q, 0.0, 1e6)?;
        within("fusion.truth_q", f.truth_q, 0.0, 1e6)?;
        pos("fusion.p0_pos", f.p0_pos)?;
        pos("fusion.p0_vel", f.p0_vel)?;
        pos("fusion.p0_acc", f.p0_acc)?;
        pos("fusion.sensor_radius", f.sensor_radius)?;
        within("fusion.sensor_radius", f.sensor_radius, 0.0, MAX_COORD_M)?;
        point("fusion.center", f.center)?;
        point("fusion.target_start", f.target_start)?;
        within("fusion.target_velocity[0]", f.target_velocity[0], -1e3, 1e3)?;
        within("fusion.target_velocity[1]", f.target_velocity[1], -1e3, 1e3)?;
        point("fusion.x0_offset", f.x0_offset)?;
        for (i, p) in f.positions.iter().enumerate() {
            point(&format!("fusion.positions[{i}]"), *p)?;
        }
        if !f.positions.is_empty() && f.positions.len() != f.sensors {
            return Err(FieldError::new(
                "fusion.positions",
                format!("lists {} positions for {} sensors", f.positions.len(), f.sensors),
            ));
        }
        f.graph.validate(f.sensors)
    }
}

impl GraphSection {
    pub fn validate(&self, sensors: usize) -> Result<(), FieldError> {
        match self.kind {
            GraphKind::Regular => {
                if self.degree == 0 || self.degree >= sensors || (self.degree * sensors) % 2 == 1 {
                    return Err(FieldError::new(
                        "fusion.graph.degree",
                        format!("= {} admits no regular graph on {sensors} sensors", self.degree),
                    ));
                }
            }
            GraphKind::Gnp => {
                if !(self.pe > 0.0 && self.pe <= 1.0) {
                    return Err(FieldError::new(
                        "fusion.graph.pe",
                        format!("must lie in (0, 1], found {}", decswarm_core::error::short(self.pe)),
                    ));
                }
            }
            GraphKind::Gnm => {
                let hi = sensors * (sensors - 1) / 2;
                if self.edges + 1 < sensors || self.edges > hi {
                    return Err(FieldError::new(
                        "fusion.graph.edges",
                        format!("must lie in [{}, {hi}] for a connected graph", sensors - 1),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Whether tick k is a sensing tick: ticks [0, M) sense, [M, 2M) communicate, and so on.
pub fn sensing(k: u64, m: usize) -> bool {
    (k / m as u64).is_multiple_of(2)
}

/// What one scored tick gives.
pub struct Scored {
    pub mission: MissionTick,
    pub misses: u32,
}

pub struct FusionWorld {
    dt: f64,
    /// The truth's model: the filters' F, with the truth's own noise (`fusion.truth_q`).
    model: TargetModel,
    noise: SensorNoise,
    m: usize,
    sensors: Vec<[f64; 2]>,
    /// The sensor field's centre.
    center: [f64; 2],
    rng: ChaCha8Rng,
    /// The target's true state.
    x: DVector<f64>,
    /// This tick's measurements (None in a communication tick) and their R, per sensor.
    zs: Vec<Option<[f64; 2]>>,
    rs: Vec<[f64; 4]>,
}

impl FusionWorld {
    pub fn new(sc: &Scenario, f: &FusionSection) -> Self {
        let model = TargetModel::new(f.target_model, sc.dt, f.truth_q);
        let x = model.state(f.target_start, f.target_velocity);
        let sensors = f.sensor_positions();
        let n = sensors.len();
        FusionWorld {
            dt: sc.dt,
            model,
            noise: f.sensor,
            m: f.m,
            sensors,
            center: f.center,
            rng: ChaCha8Rng::seed_from_u64(sc.seed ^ 0x6675_7369_6f6e),
            x,
            zs: vec![None; n],
            rs: vec![[0.0; 4]; n],
        }
    }

    pub fn n(&self) -> usize {
        self.sensors.len()
    }

    /// The target's true position.
    pub fn truth_pos(&self) -> [f64; 2] {
        [self.x[0], self.x[1]]
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The target state's dimension (of the sensors' estimates).
    pub fn dim(&self) -> usize {
        self.model.dim()
    }

    /// Tick k begins: the target moves (from tick 1 on), then every sensor's measurement
    /// is drawn, live or not, so the noise sequence does not depend on who is alive. The
    /// live sensors get theirs (z is None in a communication tick).
    pub fn measurements(&mut self, k: u64, dead: &[bool]) -> Vec<(usize, SensorMeas)> {
        if k > 0 {
            self.x = self.model.step_noisy(&self.x, &mut self.rng);
        }
        let sense = sensing(k, self.m);
        let mut out = Vec::with_capacity(self.n());
        for i in 0..self.n() {
            let r = self.noise.r(self.sensors[i], [self.x[0], self.x[1]]);
            self.rs[i] = row_major(&r);
            let z = sample_gauss2(&mut self.rng, &r) + Vector2::new(self.x[0], self.x[1]);
            self.zs[i] = sense.then_some([z[0], z[1]]);
            if !dead[i] {
                out.push((i, SensorMeas { tick: k, z: self.zs[i], r: self.rs[i] }));
            }
        }
        out
    }

    /// Scores tick k's estimates against the truth: squared error, its position part and
    /// NEES, averaged over the sensors that answered with an estimate of the right size;
    /// and the target's distance from the field's centre (the mission's `FIGURES`).
    pub fn score(&self, got: &HashMap<usize, SensorEstimate>, dead: &[bool]) -> Scored {
        let dim = self.model.dim();
        let (mut sq, mut pos_sq, mut nees, mut cnt) = (0.0, 0.0, 0.0, 0usize);
        let mut sensors = vec![];
        let mut misses = 0;
        for i in 0..self.n() {
            let Some(e) = got.get(&i) else {
                if !dead[i] {
                    misses += 1;
                }
                continue;
            };
            if e.x.len() != dim || e.p.len() != dim * dim {
                continue;
            }
            let Some(est) = Estimate::from_row_major(&e.x, &e.p) else { continue };
            let err = &est.x - &self.x;
            sq += err.norm_squared();
            pos_sq += err[0] * err[0] + err[1] * err[1];
            nees += est.nees(&self.x).unwrap_or(0.0);
            cnt += 1;
            sensors.push(SensorRow { id: i as u32, z: self.zs[i], r: self.rs[i], x_hat: e.x.clone(), p: e.p.clone() });
        }
        let c = cnt.max(1) as f64;
        let mean = |v: f64| (cnt > 0).then_some(v / c);
        let range = (self.x[0] - self.center[0]).hypot(self.x[1] - self.center[1]);
        Scored {
            mission: MissionTick::Sensors(SensorTick {
                truth: self.x.as_slice().to_vec(),
                sensors,
                figures: vec![mean(sq), mean(pos_sq), mean(nees), Some(range)],
            }),
            misses,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> FusionWorld {
        let sc = Scenario::from_toml_str("mission = \"fusion\"\n[fusion]\nsensors = 3\nm = 2\n").unwrap();
        let f = FusionSection { sensors: 3, m: 2, ..FusionSection::default() };
        FusionWorld::new(&sc, &f)
    }

    #[test]
    fn ticks_alternate_sensing_and_communication() {
        let mut w = world();
        let sensed: Vec<bool> = (0..6).map(|k| w.measurements(k, &[false; 3])[0].1.z.is_some()).collect();
        assert_eq!(sensed, [true, true, false, false, true, true]);
        assert_eq!(w.measurements(6, &[false, true, false]).len(), 2, "the dead sensor gets nothing");
    }

    #[test]
    fn scores_are_the_means_over_the_answering_sensors() {
        let mut w = world();
        w.measurements(0, &[false; 3]);
        let dim = w.model.dim();
        let mut x = w.x.as_slice().to_vec();
        x[0] += 3.0;
        x[1] += 4.0;
        let eye: Vec<f64> = (0..dim * dim).map(|i| if i % (dim + 1) == 0 { 1.0 } else { 0.0 }).collect();
        let est = |id: u32, x: Vec<f64>| SensorEstimate { tick: 0, id, degree: 1, info: false, x, p: eye.clone() };
        let got = HashMap::from([(0, est(0, x.clone())), (1, est(1, vec![0.0; 2]))]);
        let s = w.score(&got, &[false, false, false]);
        assert_eq!(s.misses, 1, "sensor 2 did not answer");
        let MissionTick::Sensors(SensorTick { truth, sensors, figures }) = s.mission else { panic!("fusion") };
        assert_eq!(sensors.len(), 1, "the wrongly sized estimate is not scored");
        assert_eq!(figures[..3], [Some(25.0), Some(25.0), Some(25.0)], "P = I: NEES = ‖e‖²");
        let range = (truth[0] - w.center[0]).hypot(truth[1] - w.center[1]);
        assert_eq!(figures[3], Some(range), "the target's distance from the field's centre");
        assert_eq!(truth, w.x.as_slice());
    }
}
