//! The deterministic set-up of a run: start states, goals, target assignment and sensor
//! graph, all from the seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{GraphKind, Mission, Scenario};
use crate::error::FieldError;
use crate::formation::assign;
use crate::graph::{self, Graph};
use crate::kinematics::UavState;

/// The deterministic set-up of a run, derived from the scenario alone.
#[derive(Clone, Debug, PartialEq)]
pub struct Setup {
    pub uav_starts: Vec<UavState>,
    pub goals: Vec<[f64; 2]>,
    pub observes: Vec<u32>,
    pub graph: Graph,
}

impl Scenario {
    /// Start states, goals, target assignment and sensor graph, all from the seed.
    pub fn setup(&self) -> Result<Setup, FieldError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let n = self.n_uavs();
        let starts = self.start_states(&mut rng);
        let goals = match self.mission {
            Mission::Formation => {
                let points = self.formation.shape().goals(n);
                let pos: Vec<[f64; 2]> = starts.iter().map(|s| s.pos()).collect();
                let a = assign(self.formation.assignment, &pos, &points, &mut rng);
                a.iter().map(|&g| points[g]).collect()
            }
            Mission::Tracking | Mission::Fusion => vec![[0.0, 0.0]; n],
        };
        let observes = match self.mission {
            Mission::Tracking => (0..n).map(|i| (i % self.tracking.targets) as u32).collect(),
            Mission::Formation | Mission::Fusion => vec![],
        };
        let graph = match self.mission {
            Mission::Fusion => {
                let f = &self.fusion;
                let mut grng = ChaCha8Rng::seed_from_u64(f.graph.seed.unwrap_or(self.seed) ^ 0x6772_6170_6800);
                match f.graph.kind {
                    GraphKind::Regular => graph::regular(f.sensors, f.graph.degree, &mut grng),
                    GraphKind::Gnp => graph::gnp(f.sensors, f.graph.pe, &mut grng),
                    GraphKind::Gnm => graph::gnm_connected(f.sensors, f.graph.edges, &mut grng),
                }
                .map_err(|e| FieldError::new("fusion.graph", format!("cannot be drawn: {e}")))?
            }
            Mission::Formation | Mission::Tracking => Graph::empty(0),
        };
        Ok(Setup { uav_starts: starts, goals, observes, graph })
    }

    /// Uniform draws in the start box, at least `min_separation` apart (relaxed step by
    /// step if the box is too small for it).
    fn start_states(&self, rng: &mut ChaCha8Rng) -> Vec<UavState> {
        let s = &self.uav.start;
        let mut sep = s.min_separation;
        let mut out: Vec<UavState> = Vec::with_capacity(self.n_uavs());
        let mut tries = 0;
        while out.len() < self.n_uavs() {
            let x = s.center[0] + (rng.random::<f64>() - 0.5) * s.size[0];
            let y = s.center[1] + (rng.random::<f64>() - 0.5) * s.size[1];
            tries += 1;
            if tries > 10_000 {
                sep *= 0.9;
                tries = 0;
            }
            if out.iter().all(|o| (o.x - x).hypot(o.y - y) >= sep) {
                out.push(UavState { x, y, v: s.speed, heading: s.heading });
            }
        }
        out
    }

    /// Sensor positions, evenly on a circle.
    pub fn sensor_positions(&self) -> Vec<[f64; 2]> {
        let f = &self.fusion;
        if !f.positions.is_empty() {
            return f.positions.clone();
        }
        (0..f.sensors)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / f.sensors as f64;
                [f.center[0] + f.sensor_radius * a.cos(), f.center[1] + f.sensor_radius * a.sin()]
            })
            .collect()
    }
}
