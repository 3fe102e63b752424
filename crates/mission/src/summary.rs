//! `summary.json`: the figures of one run. `decswarm run` writes it, `decswarm sweep` and
//! the tests read it, all through this one struct.

use std::collections::BTreeMap;

use crate::scenario::{Clock, ControlMode, Mission};
use decswarm_core::ids::{AgentId, EndReason};
use serde::{Deserialize, Serialize};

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
    /// The closest pair sampled at the ticks only (what `min_pairwise_distance_m` was before).
    #[serde(default)]
    pub min_pairwise_distance_sampled_m: Option<f64>,
    pub mean_pairwise_distance_m: Option<f64>,
    /// Formation: the farthest UAV's least time to within the arrival tolerance of its
    /// slot, at full thrust to v_max from its start speed in a straight line
    /// (`decswarm_core::formation::t_f_lower_bound`). No run can arrive sooner.
    #[serde(default)]
    pub t_f_lower_bound_s: Option<f64>,
    /// Fusion: the target's farthest distance from the sensor field's centre.
    #[serde(default)]
    pub target_max_range_m: Option<f64>,
    pub tracking_error_m: Option<f64>,
    /// The thesis's (1/Z)(1/n) Σ Σ ‖x̂ − x‖².
    pub fusion_error: Option<f64>,
    pub fusion_pos_rmse_m: Option<f64>,
    pub nees: Option<f64>,
    pub fusion_ticks: usize,
    pub deaths: Vec<Death>,
    pub deadline_misses: u64,
    /// How many times the safety layer overrode a UAV's NBO control (UAV missions with
    /// `[safety]` on; 0 otherwise).
    #[serde(default)]
    pub safety_interventions: u64,
    pub decode_errors: u64,
    /// Per process (`uav-3`, `orchestrator`), only those that dropped any.
    pub decode_errors_by_process: BTreeMap<String, u64>,
    /// Neighbour-scoped exchange: waits that ran out on a neighbour whose subscription had
    /// not delivered yet (`ErrorReport::late`). 0 by design.
    #[serde(default)]
    pub late_subscriptions: u64,
    pub startup_s: f64,
    pub wall_s: f64,
    pub ticks_per_s: f64,
}
