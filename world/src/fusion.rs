//! The fusion mission's truth, as pure steps: one target, n static sensors, M sensing ticks
//! then M communication ticks; each tick's measurements, then the score of every sensor's
//! estimate against the truth. No zenoh here; the driver moves the bytes.

use std::collections::HashMap;

use decswarm_core::kalman::Estimate;
use decswarm_core::sensor::{row_major, SensorNoise};
use decswarm_core::target::TargetModel;
use decswarm_mission::scenario::Scenario;
use decswarm_proto::{MissionTick, SensorEstimate, SensorMeas, SensorRow};
use nalgebra::{DVector, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::sample_gauss2;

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
    rng: ChaCha8Rng,
    /// The target's true state.
    x: DVector<f64>,
    /// This tick's measurements (None in a communication tick) and their R, per sensor.
    zs: Vec<Option<[f64; 2]>>,
    rs: Vec<[f64; 4]>,
}

impl FusionWorld {
    pub fn new(sc: &Scenario) -> Self {
        let f = &sc.fusion;
        let model = TargetModel::new(f.target_model, sc.dt, f.truth_q);
        let x = model.state(f.target_start, f.target_velocity);
        let sensors = sc.sensor_positions();
        let n = sensors.len();
        FusionWorld {
            dt: sc.dt,
            model,
            noise: f.sensor,
            m: f.m,
            sensors,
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
    /// NEES, averaged over the sensors that answered with an estimate of the right size.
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
        Scored {
            mission: MissionTick::Fusion {
                truth: self.x.as_slice().to_vec(),
                sensors,
                sq_err: mean(sq),
                pos_sq_err: mean(pos_sq),
                nees: mean(nees),
            },
            misses,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use decswarm_mission::scenario::Mission;

    fn world() -> FusionWorld {
        let mut sc = Scenario { mission: Mission::Fusion, ..Scenario::default() };
        sc.fusion.sensors = 3;
        sc.fusion.m = 2;
        FusionWorld::new(&sc)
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
        let MissionTick::Fusion { truth, sensors, sq_err, pos_sq_err, nees } = s.mission else { panic!("fusion") };
        assert_eq!(sensors.len(), 1, "the wrongly sized estimate is not scored");
        assert_eq!((sq_err, pos_sq_err, nees), (Some(25.0), Some(25.0), Some(25.0)), "P = I: NEES = ‖e‖²");
        assert_eq!(truth, w.x.as_slice());
    }
}
