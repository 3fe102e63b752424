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
}
