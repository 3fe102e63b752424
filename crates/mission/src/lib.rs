//! The missions, and the scenario file that names one.
//!
//! A mission is one module: [`formation`], [`tracking`], [`fusion`]. Each owns its scenario
//! section, its set-up, its part of the world's truth, its agents' objective and its plot
//! columns, behind the traits the layers call: [`scenario::MissionFile`] (every mission),
//! [`uav::UavMission`] and [`uav::UavTruth`] (missions whose agents are UAVs). This file is
//! the registry, the only place that names every mission: adding one is a module and a
//! line in each list below.
//!
//! - [`scenario`]: the file's common keys, reading with errors that name the line,
//!   validation, the deterministic set-up, and `--set`'s edits.
//! - [`uav`]: what every UAV mission shares (`[uav]`, `[nbo]`, `[safety]`, `[net]`).
//! - [`scope`]: which other UAVs a UAV hears, derived from the scenario.
//! - [`fusion_node`]: one sensor's filter and exchange, as a pure state machine.
//! - [`summary`]: `summary.json`, the figures of one run.

pub mod formation;
pub mod fusion;
pub mod fusion_node;
pub mod scenario;
pub mod scope;
pub mod summary;
pub mod tracking;
pub mod uav;
mod validate;

pub use summary::{CpuSplit, Death, Figure, Over, Summary};

use std::collections::BTreeMap;

use decswarm_core::error::FieldError;
use decswarm_proto::ConfigReply;
use serde::{Deserialize, Serialize};

use scenario::{MissionFile, Scenario};
use uav::UavMission;

/// The missions by name (`mission = "…"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mission {
    Formation,
    Tracking,
    Fusion,
}

/// A scenario's mission with its own sections, and only those.
#[derive(Clone, Debug, PartialEq)]
pub enum MissionScenario {
    Formation(formation::Formation),
    Tracking(tracking::Tracking),
    Fusion(fusion::Fusion),
}

/// Who a mission's agents are, with the mission's part for their machinery: UAVs, or the
/// fusion mission's sensors.
#[derive(Clone, Copy)]
pub enum Agents<'a> {
    Uavs(&'a dyn UavMission),
    Sensors(&'a fusion::Fusion),
}

/// Calls the same [`MissionFile`] method on whichever mission it is.
macro_rules! each {
    ($m:expr, $x:ident => $e:expr) => {
        match $m {
            MissionScenario::Formation($x) => $e,
            MissionScenario::Tracking($x) => $e,
            MissionScenario::Fusion($x) => $e,
        }
    };
}

impl Mission {
    pub const ALL: [Mission; 3] = [Mission::Formation, Mission::Tracking, Mission::Fusion];

    /// The name `mission = "…"` gives it.
    pub fn name(self) -> &'static str {
        match self {
            Mission::Formation => "formation",
            Mission::Tracking => "tracking",
            Mission::Fusion => "fusion",
        }
    }

    /// The scenario sections that belong to this mission; any other mission's section in
    /// its file is an error.
    pub fn sections(self) -> &'static [&'static str] {
        match self {
            Mission::Formation => formation::Formation::SECTIONS,
            Mission::Tracking => tracking::Tracking::SECTIONS,
            Mission::Fusion => fusion::Fusion::SECTIONS,
        }
    }

    /// The metrics.csv columns `decswarm plot` draws for a run of it.
    pub fn plot_columns(self) -> &'static [&'static str] {
        match self {
            Mission::Formation => formation::Formation::PLOT_COLUMNS,
            Mission::Tracking => tracking::Tracking::PLOT_COLUMNS,
            Mission::Fusion => fusion::Fusion::PLOT_COLUMNS,
        }
    }

    /// The figures it scores every tick, in the order the world sends them.
    pub fn figures(self) -> &'static [Figure] {
        match self {
            Mission::Formation => formation::Formation::FIGURES,
            Mission::Tracking => tracking::Tracking::FIGURES,
            Mission::Fusion => fusion::Fusion::FIGURES,
        }
    }

    /// Its sections at their defaults.
    pub fn defaults(self) -> MissionScenario {
        match self {
            Mission::Formation => MissionScenario::Formation(Default::default()),
            Mission::Tracking => MissionScenario::Tracking(Default::default()),
            Mission::Fusion => MissionScenario::Fusion(Default::default()),
        }
    }

    /// Its sections, read from a scenario's text (whose top-level keys are checked).
    pub(crate) fn read(self, text: &str) -> Result<MissionScenario, toml::de::Error> {
        Ok(match self {
            Mission::Formation => MissionScenario::Formation(MissionFile::read(text)?),
            Mission::Tracking => MissionScenario::Tracking(MissionFile::read(text)?),
            Mission::Fusion => MissionScenario::Fusion(MissionFile::read(text)?),
        })
    }
}

impl MissionScenario {
    pub fn kind(&self) -> Mission {
        match self {
            MissionScenario::Formation(_) => Mission::Formation,
            MissionScenario::Tracking(_) => Mission::Tracking,
            MissionScenario::Fusion(_) => Mission::Fusion,
        }
    }

    pub fn agents(&self) -> Agents<'_> {
        match self {
            MissionScenario::Formation(m) => Agents::Uavs(m),
            MissionScenario::Tracking(m) => Agents::Uavs(m),
            MissionScenario::Fusion(m) => Agents::Sensors(m),
        }
    }

    pub(crate) fn write(&self) -> Vec<toml::Table> {
        each!(self, m => m.write())
    }

    pub(crate) fn validate(&self, sc: &Scenario) -> Result<(), FieldError> {
        each!(self, m => m.validate(sc))
    }

    pub(crate) fn resolve(&mut self, sc: &Scenario) {
        each!(self, m => m.resolve(sc))
    }

    pub(crate) fn check_config(&self, c: &ConfigReply) -> Result<(), FieldError> {
        each!(self, m => m.check_config(c))
    }
}

/// The metrics.csv columns of the missions' figures: every mission's, in the registry's
/// order, so that every run's file has the same columns (a run leaves the other missions'
/// empty). Each with the index of its value among `own`'s figures.
pub fn figure_columns(own: Mission) -> Vec<(&'static str, Option<usize>)> {
    let of = |m: Mission| {
        let own = (m == own).then_some(());
        m.figures().iter().enumerate().filter_map(move |(i, f)| f.column.map(|c| (c, own.map(|()| i))))
    };
    Mission::ALL.into_iter().flat_map(of).collect()
}

/// Every mission's figure columns of metrics.csv, in the registry's order.
pub fn metric_columns() -> Vec<&'static str> {
    Mission::ALL.into_iter().flat_map(|m| m.figures()).filter_map(|f| f.column).collect()
}

/// A run's figures for summary.json: `values[i]` holds the ticks' values of `own`'s figure
/// i; every other mission's keys are there too, absent (null, or 0 for a count).
pub fn summary_figures(own: Mission, values: &[Vec<f64>]) -> BTreeMap<String, serde_json::Value> {
    let mut out = BTreeMap::new();
    for m in Mission::ALL {
        for (i, f) in m.figures().iter().enumerate() {
            for &(key, over) in f.summary {
                let v = match values.get(i).filter(|_| m == own) {
                    Some(v) => over.of(v),
                    None => over.absent(),
                };
                out.insert(key.to_string(), v);
            }
        }
    }
    out
}

/// Every mission's summary keys that are figures (not counts), in the registry's order.
pub fn summary_keys_of(m: Mission) -> Vec<&'static str> {
    let keys = m.figures().iter().flat_map(|f| f.summary);
    keys.filter(|(_, over)| *over != Over::Count).map(|(k, _)| *k).collect()
}

/// Every mission's summary keys that are not counts, in order.
pub fn summary_keys() -> Vec<&'static str> {
    let keys = Mission::ALL.into_iter().flat_map(|m| m.figures()).flat_map(|f| f.summary);
    keys.filter(|(_, over)| *over != Over::Count).map(|(k, _)| *k).collect()
}

/// The figure a metrics.csv column holds, when it is a mission's.
pub fn figure_of_column(column: &str) -> Option<&'static Figure> {
    Mission::ALL.into_iter().flat_map(|m| m.figures()).find(|f| f.column == Some(column))
}
