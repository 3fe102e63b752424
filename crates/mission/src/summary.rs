//! `summary.json`: the figures of one run. `decswarm run` writes it, `decswarm sweep` and
//! the tests read it, all through this one struct.

use std::collections::BTreeMap;

use crate::scenario::{Clock, ControlMode, Mission};
use decswarm_core::ids::{AgentId, EndReason};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// One death the orchestrator saw (a liveliness token's Delete).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Death {
    pub id: AgentId,
    /// The tick the run was at.
    pub tick: u64,
    /// From the kill the orchestrator sent to the Delete it saw, when it sent one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detection_latency_s: Option<f64>,
}

/// The figures of one run. Times are in ms (`t_c_*`) or s; None is `null` (nothing to
/// measure: no control computed, no formation reached, no second UAV).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub name: String,
    pub run_id: String,
    pub endpoint: String,
    pub mission: Mission,
    pub control: ControlMode,
    pub clock: Clock,
    pub seed: u64,
    pub n_uavs: usize,
    pub n_sensors: usize,
    pub ticks: u64,
    pub end_reason: EndReason,
    pub interrupted: bool,
    /// Mean wall time of one control computation (the central solve when centralized).
    pub t_c_ms: Option<f64>,
    pub t_c_p50_ms: Option<f64>,
    pub t_c_p99_ms: Option<f64>,
    /// Mean CPU time of the solving thread per control computation: the T_c to compare
    /// when processes share cores.
    #[serde(default)]
    pub t_c_cpu_ms: Option<f64>,
    #[serde(default)]
    pub t_c_cpu_p50_ms: Option<f64>,
    /// Sim seconds until every live UAV is within `arrive_tolerance` of its goal.
    pub t_f_s: Option<f64>,
    /// The closest pass of two live UAVs in continuous time: over each tick's straight
    /// segments (the explicit-Euler motion), not only at the ticks.
    pub min_pairwise_distance_m: Option<f64>,
    /// The closest pair sampled at the ticks only.
    #[serde(default)]
    pub min_pairwise_distance_sampled_m: Option<f64>,
    pub mean_pairwise_distance_m: Option<f64>,
    /// Among obstacles: the least signed distance of a live UAV from one, in continuous
    /// time over each tick's straight segment (negative: inside). Absent without obstacles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_obstacle_clearance_m: Option<f64>,
    /// Formation: the farthest UAV's least time to within the arrival tolerance of its
    /// slot, at full thrust to v_max from its start speed in a straight line
    /// (`decswarm_core::formation::t_f_lower_bound`). No run can arrive sooner.
    #[serde(default)]
    pub t_f_lower_bound_s: Option<f64>,
    /// Every mission's figures over the run (`tracking_error_m`, `fusion_error`, …: each
    /// mission's [`Figure`]s), as top-level keys; another mission's are null (0 for a
    /// count).
    #[serde(flatten)]
    pub figures: BTreeMap<String, serde_json::Value>,
    pub deaths: Vec<Death>,
    pub deadline_misses: u64,
    /// The share of control computations that stopped at NBO's iteration cap
    /// (`nbo.max_iterations`) before converging: their T_c is the cap's, not a solve's.
    #[serde(default)]
    pub nbo_capped_fraction: Option<f64>,
    /// How many times the safety layer overrode a UAV's NBO control (UAV missions with
    /// `[safety]` on; 0 otherwise).
    #[serde(default)]
    pub safety_interventions: u64,
    pub decode_errors: u64,
    /// Per process (`uav-3`, `orchestrator`), only those that dropped any.
    pub decode_errors_by_process: BTreeMap<String, u64>,
    /// Goal inputs from the bridge (`decswarm run --goals-input`): applied, and refused
    /// (not one for each UAV, a number that is not finite, beyond the coordinate bound, off
    /// the plane in a 2D run, or no formation to move).
    #[serde(default)]
    pub goals_applied: u64,
    #[serde(default)]
    pub goals_refused: u64,
    /// Neighbour-scoped exchange: waits that ran out on a neighbour whose subscription had
    /// not delivered yet (`ErrorReport::late`). 0 by design.
    #[serde(default)]
    pub late_subscriptions: u64,
    pub startup_s: f64,
    pub wall_s: f64,
    pub ticks_per_s: f64,
    /// CPU time over the ticks, from the start message to the last tick, by process; with
    /// the ticks and `nbo_cpu_s`, where each tick's time goes. None where it was not
    /// measured (remote agents, an external router, or no `/proc`).
    #[serde(default)]
    pub cpu_s: Option<CpuSplit>,
    /// The NBO solves' CPU time over the run (the sum of every decision's `t_c_cpu`).
    #[serde(default)]
    pub nbo_cpu_s: Option<f64>,
}

/// CPU seconds by process kind (user + system).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CpuSplit {
    /// The orchestrator's process, which hosts the embedded router.
    pub orchestrator: f64,
    pub world: f64,
    /// Every UAV process (the NBO solves among it).
    pub uavs: f64,
    pub sensors: f64,
    pub central: f64,
}

impl CpuSplit {
    /// Each kind's time since `earlier`.
    pub fn minus(&self, earlier: &CpuSplit) -> CpuSplit {
        CpuSplit {
            orchestrator: self.orchestrator - earlier.orchestrator,
            world: self.world - earlier.world,
            uavs: self.uavs - earlier.uavs,
            sensors: self.sensors - earlier.sensors,
            central: self.central - earlier.central,
        }
    }
}

impl Summary {
    /// A mission's figure over the run, by its summary key; None when null or absent.
    pub fn figure(&self, key: &str) -> Option<f64> {
        self.figures.get(key).and_then(Value::as_f64)
    }
}

/// A figure a mission scores every tick: what the world sends in the tick's `figures`, in
/// the order of the mission's list.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Figure {
    /// Its metrics.csv column; None for one that only the summary holds.
    pub column: Option<&'static str>,
    /// Its name with its unit, for plots.
    pub label: &'static str,
    /// Whether plots draw it on a log scale.
    pub log_y: bool,
    /// The summary.json keys it gives, each with how the run's ticks add up to it.
    pub summary: &'static [(&'static str, Over)],
}

/// How a figure's values over the run's ticks add up (a tick without a value counts for
/// none of them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Over {
    Mean,
    /// The square root of the mean (an RMS from squared errors).
    RootMean,
    Max,
    /// How many ticks had a value.
    Count,
}

impl Over {
    /// The summary value of the ticks' values `v`.
    pub fn of(self, v: &[f64]) -> Value {
        let mean = (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        match self {
            Over::Mean => mean.into(),
            Over::RootMean => mean.map(f64::sqrt).into(),
            Over::Max => v.iter().copied().reduce(f64::max).into(),
            Over::Count => v.len().into(),
        }
    }

    /// Its value for a run of another mission.
    pub fn absent(self) -> Value {
        match self {
            Over::Count => 0.into(),
            Over::Mean | Over::RootMean | Over::Max => Value::Null,
        }
    }
}
