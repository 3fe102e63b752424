//! Validation of the common keys; each mission checks its own sections. Every error names
//! its dotted key.

use super::Scenario;
use crate::validate::{pos, within};
use decswarm_core::error::FieldError;
use decswarm_core::fault::Fault;

impl Scenario {
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.name.is_empty() || self.name.contains(['/', '*', '?', '#', '$']) {
            return Err(FieldError::new("name", "must be non-empty and free of / * ? # $"));
        }
        pos("dt", self.dt)?;
        within("dt", self.dt, 0.0, 60.0)?;
        within("speed", self.speed, 1e-3, 1e3)?;
        pos("step_deadline_ms", self.step_deadline_ms)?;
        within("step_deadline_ms", self.step_deadline_ms, 0.0, 3.6e6)?;
        if self.max_ticks == 0 || self.max_ticks > 100_000_000 {
            return Err(FieldError::new("max_ticks", format!("must lie in [1, 100000000], found {}", self.max_ticks)));
        }
        self.mission.validate(self)?;
        for (i, f) in self.faults.iter().enumerate() {
            self.check_fault(&f.fault).map_err(|e| e.under(&format!("faults[{i}]")))?;
        }
        Ok(())
    }

    /// Checks one fault's values against this run's agents.
    pub fn check_fault(&self, f: &Fault) -> Result<(), FieldError> {
        f.check(&self.agents())
    }

    /// Checks new goals for this run (a goal input): a formation, one goal a UAV, every
    /// coordinate finite and within [`MAX_COORD_M`](super::MAX_COORD_M), and z = 0 when the
    /// formation flies in the plane. The message says what is wrong.
    pub fn check_goals(&self, goals: &[[f64; 3]]) -> Result<(), String> {
        let Some(flight) = self.flight().filter(|_| self.kind() == crate::Mission::Formation) else {
            return Err(format!("a {} run has no goals to change", self.kind().name()));
        };
        if goals.len() != self.n_uavs() {
            return Err(format!("{} goals for {} UAVs: give one goal a UAV", goals.len(), self.n_uavs()));
        }
        let bound = super::MAX_COORD_M;
        for (i, g) in goals.iter().enumerate() {
            if let Some(v) = g.iter().find(|v| !v.is_finite()) {
                return Err(format!("goal {i}: {v} is not a finite number"));
            }
            if let Some(v) = g.iter().find(|v| v.abs() > bound) {
                return Err(format!(
                    "goal {i}: {} lies beyond the coordinate bound of {}",
                    decswarm_core::error::short(*v),
                    decswarm_core::error::short(bound)
                ));
            }
            if !flight.mission.three_d() && g[2] != 0.0 {
                return Err(format!(
                    "goal {i}: z = {} in a formation that flies in the plane (z must be 0)",
                    decswarm_core::error::short(g[2])
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::Scenario;

    #[test]
    fn goals_are_one_a_uav_finite_within_the_bound_and_in_the_plane_of_a_2d_formation() {
        let sc = Scenario::from_toml_str("[uav]\ncount = 2\n").unwrap();
        assert_eq!(sc.check_goals(&[[1.0, 2.0, 0.0], [3.0, 4.0, 0.0]]), Ok(()));
        let err = |g: &[[f64; 3]]| sc.check_goals(g).unwrap_err();
        assert!(err(&[[1.0, 2.0, 0.0]]).contains("1 goals for 2 UAVs"));
        assert!(err(&[[f64::NAN, 2.0, 0.0], [3.0, 4.0, 0.0]]).contains("goal 0: NaN is not a finite number"));
        assert!(err(&[[1.0, 2.0, 0.0], [3.0, f64::INFINITY, 0.0]]).contains("goal 1: inf is not a finite"));
        assert!(err(&[[1.0, 2.0, 0.0], [2e6, 4.0, 0.0]]).contains("beyond the coordinate bound"));
        assert!(err(&[[1.0, 2.0, 5.0], [3.0, 4.0, 0.0]]).contains("z = 5"));
        let fusion = Scenario::from_toml_str("mission = \"fusion\"\n").unwrap();
        assert!(fusion.check_goals(&[]).unwrap_err().contains("a fusion run has no goals"));
    }
}
