//! The deterministic set-up of a run: start states, goals, target assignment and sensor
//! graph, all from the seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{GraphKind, Mission, Scenario, MAX_COORD_M};
use decswarm_core::error::FieldError;
use decswarm_core::formation::assign;
use decswarm_core::graph::{self, Graph};
use decswarm_core::kinematics::UavState;
use decswarm_proto::ConfigReply;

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

    /// Whether a configuration reply fits this, its own scenario: one finite goal per UAV (within the
    /// scenario's coordinate bound), a tracked target per UAV among the scenario's targets
    /// (tracking), and graph edges between distinct sensors of the run (fusion). Agents
    /// refuse an incoherent reply rather than index out of range later.
    pub fn check_config(&self, c: &ConfigReply) -> Result<(), FieldError> {
        let sc = self;
        let n = sc.n_uavs();
        if c.goals.len() != n {
            return Err(FieldError::new("goals", format!("holds {} goals for {n} UAVs", c.goals.len())));
        }
        if let Some(g) = c.goals.iter().find(|g| !g.iter().all(|v| v.is_finite() && v.abs() <= MAX_COORD_M)) {
            return Err(FieldError::new("goals", format!("holds a goal out of range: {g:?}")));
        }
        match sc.mission {
            Mission::Tracking => {
                if c.observes.len() != n {
                    return Err(FieldError::new(
                        "observes",
                        format!("holds {} tracked targets for {n} UAVs", c.observes.len()),
                    ));
                }
                if let Some(t) = c.observes.iter().find(|&&t| t as usize >= sc.tracking.targets) {
                    return Err(FieldError::new("observes", format!("names target {t} of {}", sc.tracking.targets)));
                }
            }
            Mission::Formation | Mission::Fusion => {}
        }
        let m = sc.n_sensors();
        if let Some(e) = c.edges.iter().find(|(a, b)| a == b || *a as usize >= m || *b as usize >= m) {
            return Err(FieldError::new("edges", format!("holds edge {e:?} in a graph of {m} sensors")));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_incoherent_config_reply_is_refused() {
        let mut sc = Scenario { mission: Mission::Tracking, ..Scenario::default() };
        sc.uav.count = 2;
        sc.tracking.targets = 1;
        let good =
            ConfigReply { scenario_toml: String::new(), goals: vec![[0.0; 2]; 2], observes: vec![0, 0], edges: vec![] };
        assert_eq!(sc.check_config(&good), Ok(()));
        let short = ConfigReply { goals: vec![[0.0; 2]], ..good.clone() };
        assert!(sc.check_config(&short).unwrap_err().to_string().contains("1 goals for 2 UAVs"));
        let nan = ConfigReply { goals: vec![[f64::NAN, 0.0]; 2], ..good.clone() };
        assert!(sc.check_config(&nan).is_err());
        let target = ConfigReply { observes: vec![0, 7], ..good.clone() };
        assert!(sc.check_config(&target).unwrap_err().to_string().contains("target 7"));
        let edge = ConfigReply { edges: vec![(0, 1)], ..good };
        assert!(sc.check_config(&edge).unwrap_err().to_string().contains("0 sensors"), "no sensors in a tracking run");
    }
}
