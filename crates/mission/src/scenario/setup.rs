//! The deterministic set-up of a run: start states, goals, target assignment and sensor
//! graph, all from the seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Agents, Scenario, UavSection, MAX_COORD_M};
use decswarm_core::error::FieldError;
use decswarm_core::graph::Graph;
use decswarm_core::kinematics::UavState;
use decswarm_core::obstacle::Obstacle;
use decswarm_proto::ConfigReply;

/// The deterministic set-up of a run, derived from the scenario alone.
#[derive(Clone, Debug, PartialEq)]
pub struct Setup {
    pub uav_starts: Vec<UavState>,
    pub goals: Vec<[f64; 3]>,
    pub observes: Vec<u32>,
    pub graph: Graph,
}

impl Setup {
    /// The configuration reply that carries this set-up to every process of the run.
    pub fn reply(&self, sc: &Scenario) -> ConfigReply {
        ConfigReply {
            scenario_toml: sc.to_toml(),
            goals: self.goals.clone(),
            observes: self.observes.clone(),
            edges: self.graph.edges().iter().map(|&(a, b)| (a as u32, b as u32)).collect(),
            starts: self.uav_starts.iter().map(decswarm_proto::wire_state).collect(),
        }
    }
}

/// The UAVs' start states a configuration reply carries.
pub fn starts_of(c: &ConfigReply) -> Vec<UavState> {
    c.starts.iter().map(decswarm_proto::state_of).collect()
}

impl Scenario {
    /// Start states, goals, target assignment and sensor graph, all from the seed. The
    /// orchestrator computes it once; every other process takes it from the configuration
    /// reply (`Setup::reply`, `starts_of`).
    pub fn setup(&self) -> Result<Setup, FieldError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        match self.mission.agents() {
            Agents::Uavs(m) => {
                let obstacles = m.uavs().world.obstacles();
                let starts = start_states(&m.uavs().uav, &obstacles, &mut rng)?;
                let goals = m.goals(&starts, &mut rng);
                self.check_obstacles(&obstacles, &starts, &goals)?;
                tracing::info!("global set-up computed: {} UAVs", starts.len());
                let observes = m.observes(starts.len());
                Ok(Setup { uav_starts: starts, goals, observes, graph: Graph::empty(0) })
            }
            Agents::Sensors(f) => {
                Ok(Setup { uav_starts: vec![], goals: vec![], observes: vec![], graph: f.graph(self.seed)? })
            }
        }
    }

    /// Whether a configuration reply fits this, its own scenario: one finite goal per UAV
    /// (within the scenario's coordinate bound), the mission's part (a tracked target per
    /// UAV among the targets), and graph edges between distinct sensors of the run. Agents
    /// refuse an incoherent reply rather than index out of range later.
    pub fn check_config(&self, c: &ConfigReply) -> Result<(), FieldError> {
        let n = self.n_uavs();
        if c.goals.len() != n {
            return Err(FieldError::new("goals", format!("holds {} goals for {n} UAVs", c.goals.len())));
        }
        if let Some(g) = c.goals.iter().find(|g| !g.iter().all(|v| v.is_finite() && v.abs() <= MAX_COORD_M)) {
            return Err(FieldError::new("goals", format!("holds a goal out of range: {g:?}")));
        }
        if c.starts.len() != n {
            return Err(FieldError::new("starts", format!("holds {} start states for {n} UAVs", c.starts.len())));
        }
        let fits = |s: &[f64; 5]| {
            s.iter().all(|v| v.is_finite()) && [s[0], s[1], s[4]].iter().all(|c| c.abs() <= MAX_COORD_M) && s[2] >= 0.0
        };
        if let Some(s) = c.starts.iter().find(|s| !fits(s)) {
            return Err(FieldError::new("starts", format!("holds a start state out of range: {s:?}")));
        }
        self.mission.check_config(c)?;
        let m = self.n_sensors();
        if let Some(e) = c.edges.iter().find(|(a, b)| a == b || *a as usize >= m || *b as usize >= m) {
            return Err(FieldError::new("edges", format!("holds edge {e:?} in a graph of {m} sensors")));
        }
        Ok(())
    }
}

impl Scenario {
    /// Among obstacles: no goal inside one, and with the safety layer on, every start's
    /// braking path as clear of them as the layer keeps it (its induction starts there).
    fn check_obstacles(
        &self,
        obstacles: &[Obstacle],
        starts: &[UavState],
        goals: &[[f64; 3]],
    ) -> Result<(), FieldError> {
        for (o, ob) in obstacles.iter().enumerate() {
            if let Some((i, g)) = goals.iter().enumerate().find(|(_, g)| ob.signed_distance([g[0], g[1]]) < 0.0) {
                return Err(FieldError::new(
                    format!("world.obstacles[{o}]"),
                    format!("holds UAV {i}'s goal ({:.2}, {:.2}), which no UAV could reach", g[0], g[1]),
                ));
            }
        }
        let Some(f) = self.flight().and_then(|f| f.safety_filter()) else { return Ok(()) };
        for (i, s) in starts.iter().enumerate() {
            if let Some((o, c)) = f.braking_clearance(s).filter(|&(_, c)| c < f.obstacle_need()) {
                return Err(FieldError::new(
                    "uav.start",
                    format!(
                        "puts UAV {i}'s braking path {c:.2} m from world.obstacles[{o}]; the safety layer needs {:.2} m (move the start box or the obstacle)",
                        f.obstacle_need()
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Uniform draws in the start box, at least `min_separation` apart and from every obstacle
/// (relaxed step by step if the box is too small for it).
fn start_states(u: &UavSection, obstacles: &[Obstacle], rng: &mut ChaCha8Rng) -> Result<Vec<UavState>, FieldError> {
    let s = &u.start;
    let mut sep = s.min_separation;
    let mut out: Vec<UavState> = Vec::with_capacity(u.count);
    let mut tries = 0;
    while out.len() < u.count {
        let x = s.center[0] + (rng.random::<f64>() - 0.5) * s.size[0];
        let y = s.center[1] + (rng.random::<f64>() - 0.5) * s.size[1];
        tries += 1;
        if tries > 10_000 {
            sep *= 0.9;
            tries = 0;
            if sep < 1e-6 {
                return Err(FieldError::new(
                    "uav.start",
                    format!("has no room for {} UAVs outside world.obstacles", u.count),
                ));
            }
        }
        if out.iter().all(|o| (o.x - x).hypot(o.y - y) >= sep)
            && obstacles.iter().all(|o| o.signed_distance([x, y]) >= sep)
        {
            out.push(UavState { z: 0.0, x, y, v: s.speed, heading: s.heading });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reply_carries_the_whole_set_up() {
        let sc = Scenario::default();
        let s = sc.setup().unwrap();
        let r = s.reply(&sc);
        assert_eq!(starts_of(&r), s.uav_starts);
        assert_eq!((&r.goals, &r.observes), (&s.goals, &s.observes));
        assert_eq!(sc.check_config(&r), Ok(()));
    }

    #[test]
    fn an_incoherent_config_reply_is_refused() {
        let sc =
            Scenario::from_toml_str("mission = \"tracking\"\n[uav]\ncount = 2\n[tracking]\ntargets = 1\n").unwrap();
        let good = ConfigReply {
            scenario_toml: String::new(),
            goals: vec![[0.0; 3]; 2],
            observes: vec![0, 0],
            edges: vec![],
            starts: vec![[0.0, 0.0, 5.0, 0.0, 0.0]; 2],
        };
        assert_eq!(sc.check_config(&good), Ok(()));
        let short = ConfigReply { goals: vec![[0.0; 3]], ..good.clone() };
        assert!(sc.check_config(&short).unwrap_err().to_string().contains("1 goals for 2 UAVs"));
        let nan = ConfigReply { goals: vec![[f64::NAN, 0.0, 0.0]; 2], ..good.clone() };
        assert!(sc.check_config(&nan).is_err());
        let target = ConfigReply { observes: vec![0, 7], ..good.clone() };
        assert!(sc.check_config(&target).unwrap_err().to_string().contains("target 7"));
        let few = ConfigReply { starts: vec![[0.0; 5]], ..good.clone() };
        assert!(sc.check_config(&few).unwrap_err().to_string().contains("1 start states for 2 UAVs"));
        let far = ConfigReply { starts: vec![[1e12, 0.0, 5.0, 0.0, 0.0]; 2], ..good.clone() };
        assert!(sc.check_config(&far).unwrap_err().to_string().contains("start state out of range"));
        let high = ConfigReply { starts: vec![[0.0, 0.0, 5.0, 0.0, 1e12]; 2], ..good.clone() };
        assert!(sc.check_config(&high).unwrap_err().to_string().contains("start state out of range"));
        let edge = ConfigReply { edges: vec![(0, 1)], ..good };
        assert!(sc.check_config(&edge).unwrap_err().to_string().contains("0 sensors"), "no sensors in a tracking run");
    }
}
