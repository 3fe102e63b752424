//! Typed errors of the scenario and the parameters in it.
//!
//! A check of one value gives a [`FieldError`]: the dotted key it is at (`nbo.horizon`,
//! `uav.start.size[0]`, `faults[2].p`) and why it is wrong. Reading a scenario file gives a
//! [`ScenarioError`], which adds the file and the line that key stands on.

use std::fmt;
use std::path::{Path, PathBuf};

/// A number as an error message prints it: as Rust prints it where that is short, in
/// exponent form where it is not (`1e308`, not 309 digits; `1e-300`).
pub fn short(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && a.is_finite() && !(1e-6..1e16).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A value that is wrong: where, as a dotted key, and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("`{key}` {reason}")]
pub struct FieldError {
    pub key: String,
    pub reason: String,
}

impl FieldError {
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> FieldError {
        FieldError { key: key.into(), reason: reason.into() }
    }

    /// The same error one table further out: `v_max` under `uav.kinematics`.
    pub fn under(self, table: &str) -> FieldError {
        FieldError { key: format!("{table}.{}", self.key), reason: self.reason }
    }
}

/// A scenario that cannot run: the file, the line, the dotted key and the reason, each
/// where known. Displayed as one sentence: `FILE: line N: `KEY` REASON`.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioError {
    pub file: Option<PathBuf>,
    pub line: Option<usize>,
    pub key: Option<String>,
    pub reason: String,
}

impl ScenarioError {
    pub fn new(reason: impl Into<String>) -> ScenarioError {
        ScenarioError { file: None, line: None, key: None, reason: reason.into() }
    }

    /// The error as read from `file`.
    pub fn in_file(self, file: &Path) -> ScenarioError {
        ScenarioError { file: Some(file.to_path_buf()), ..self }
    }

    /// Without its line: for text that was edited before it was read (`--set`), where a
    /// line number would point nowhere in the file.
    pub fn without_line(self) -> ScenarioError {
        ScenarioError { line: None, ..self }
    }
}

impl From<FieldError> for ScenarioError {
    fn from(e: FieldError) -> ScenarioError {
        ScenarioError { file: None, line: None, key: Some(e.key), reason: e.reason }
    }
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{}: ", file.display())?;
        }
        if let Some(line) = self.line {
            write!(f, "line {line}: ")?;
        }
        match &self.key {
            Some(key) => write!(f, "`{key}` {}", self.reason),
            None => f.write_str(&self.reason),
        }
    }
}

impl std::error::Error for ScenarioError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_number_in_an_error_is_short() {
        assert_eq!(short(1e308), "1e308");
        assert_eq!(short(-2.5e-300), "-2.5e-300");
        assert_eq!(short(0.25), "0.25");
        assert_eq!(short(30.0), "30");
        assert_eq!(short(f64::NAN), "NaN");
        assert_eq!(short(f64::INFINITY), "inf");
    }

    #[test]
    fn a_scenario_error_is_one_sentence_of_its_parts() {
        let e = ScenarioError::from(FieldError::new("v_max", "must be at least `v_min` (0)").under("uav.kinematics"));
        assert_eq!(e.to_string(), "`uav.kinematics.v_max` must be at least `v_min` (0)");
        let e = ScenarioError { line: Some(4), ..e }.in_file(Path::new("a.toml"));
        assert_eq!(e.to_string(), "a.toml: line 4: `uav.kinematics.v_max` must be at least `v_min` (0)");
        assert_eq!(e.without_line().to_string(), "a.toml: `uav.kinematics.v_max` must be at least `v_min` (0)");
        assert_eq!(ScenarioError::new("no scenario").to_string(), "no scenario");
    }
}
