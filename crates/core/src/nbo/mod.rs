//! Nominal belief-state optimisation (thesis §2.3, §3.2).
//!
//! One cost definition serves every case: a set U of UAVs with given initial states,
//! each with H controls, optimised jointly. U is a UAV and its nearest neighbour (the
//! thesis), a UAV and every neighbour within a radius, or every UAV at once (the
//! centralized benchmark). The objective is either formation or tracking:
//!
//! ```text
//! J = Σ_{k=1..H} [ w1·Σ_{i∈U} ‖pos_i(k) − goal_i‖ + w2·Σ_{i<j∈U} (1/d_ij(k))·𝟙(d_ij(k) < d_coll) ]   (formation)
//! J = Σ_{k=1..H} [ w1·Σ_t tr P_t(k)             + w2·Σ_{i<j∈U} (1/d_ij(k))·𝟙(d_ij(k) < d_coll) ]   (tracking)
//! ```
//!
//! pos_i(k) is the nominal (noise-free) position after the k-th control. For tracking, t
//! runs over the *tracks*: the Kalman filters that will execute (one per UAV and target,
//! or one per target at a fusion centre). P_t(k) follows track t's nominal covariance
//! recursion over the horizon, fed by exactly the UAVs whose measurements that filter will
//! get, with the measurement noise R predicted from the nominal UAV–target geometry:
//! `P_t(k) = ((F P_t(k−1) Fᵀ + Q)⁻¹ + Σ_{i ∈ observers(t)} Hᵀ R_i(k)⁻¹ H)⁻¹`.
//!
//! Summing from k = 1 rather than the thesis's k = 0..H−1 makes one more control count:
//! with the explicit-Euler kinematics, control k first moves the position at k + 2, so
//! the last control of the horizon never enters J (and PANOC leaves it at its start value;
//! only the first control is ever applied).

mod cost;
mod newton;
mod solver;

pub use cost::{CostEval, Eval, Workspace};
pub use solver::{
    pursuit_guess, pursuit_guess_scaled, shifted_guess, NboSolution, NboSolver, SolveStatus, SolverOptions,
};

use crate::error::FieldError;
use crate::ids::AgentId;
use crate::kalman::Estimate;
use crate::kinematics::{UavParams, UavState};
use crate::obstacle::Obstacle;
use crate::sensor::SensorNoise;
use crate::target::TargetModel;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// NBO weights and horizon. Defaults are DESIGN.md's (H = 7, w1 = 1, w2 = 100, d_coll = 10 m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NboWeights {
    pub horizon: usize,
    pub w1: f64,
    pub w2: f64,
    pub d_coll: f64,
    /// Width (m) over which the solver's internal collision term fades out past d_coll.
    /// It only shapes the search; reported costs are always the thesis's exact J.
    pub smoothing: f64,
    /// The obstacle term's weight and reach (ours): w_obs·(d_obs − sd)²/d_obs at each knot
    /// closer than d_obs to an obstacle (sd its signed distance, negative inside).
    pub w_obs: f64,
    pub d_obs: f64,
}

impl Default for NboWeights {
    fn default() -> Self {
        NboWeights { horizon: 7, w1: 1.0, w2: 100.0, d_coll: 10.0, smoothing: 1.0, w_obs: 100.0, d_obs: 10.0 }
    }
}

impl NboWeights {
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.horizon == 0 {
            return Err(FieldError::new("horizon", "must be at least 1"));
        }
        for (k, v) in [
            ("w1", self.w1),
            ("w2", self.w2),
            ("d_coll", self.d_coll),
            ("smoothing", self.smoothing),
            ("w_obs", self.w_obs),
            ("d_obs", self.d_obs),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(FieldError::new(k, "must be a finite number ≥ 0"));
            }
        }
        Ok(())
    }
}

/// What the UAVs in U are optimised for.
#[derive(Clone, Debug, PartialEq)]
pub enum Objective {
    /// goals[m] is UAV m's goal point, with its altitude (0 in a 2D formation).
    Formation {
        goals: Vec<[f64; 3]>,
    },
    Tracking(TrackingObjective),
}

#[derive(Clone, Debug, PartialEq)]
pub struct TrackingObjective {
    pub model: TargetModel,
    pub noise: SensorNoise,
    /// The filters whose tr P is the cost.
    pub tracks: Vec<Track>,
}

/// One Kalman filter of one target, as the planner predicts it.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Whose filter it is (a UAV, or the fusion centre) and of which target: labels only,
    /// the cost does not read them.
    pub tracker: AgentId,
    pub target: u32,
    /// The filter's current belief (the NBO initial belief state).
    pub prior: Estimate,
    /// The members of U whose measurement the filter takes at every step.
    pub observers: Vec<usize>,
}

impl Objective {
    /// A formation in the plane: each goal at altitude 0.
    pub fn formation_2d(goals: impl IntoIterator<Item = [f64; 2]>) -> Objective {
        Objective::Formation { goals: goals.into_iter().map(|g| [g[0], g[1], 0.0]).collect() }
    }
}

impl TrackingObjective {
    /// The track UAV m is drawn to first (for pursuit starts): the first it observes.
    pub fn aim_of(&self, m: usize) -> Option<&Track> {
        self.tracks.iter().find(|t| t.observers.contains(&m))
    }
}

/// One NBO instance: U's initial states, the models and the objective.
#[derive(Clone, Debug, PartialEq)]
pub struct NboProblem {
    pub kin: UavParams,
    pub weights: NboWeights,
    /// uavs[0] is the deciding UAV; the rest are optimised jointly with it.
    pub uavs: Vec<UavState>,
    pub objective: Objective,
    /// The world around the UAVs as the planner knows it.
    pub env: Env,
}

/// What the planner knows of the world besides the UAVs (ours; the thesis's field is calm
/// and empty). A feature of the world adds a field here, with its default the thesis's.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Env {
    /// The wind the planner expects (m/s, east and north): each step's motion gains
    /// wind · dt. It is the same for every UAV, so it moves no pair's distance; a constant
    /// added to the positions, it changes no derivative.
    pub wind: [f64; 2],
    /// Static obstacles: each knot of the plan closer than `d_obs` to one pays the
    /// obstacle term ([`NboWeights::w_obs`]). Shared, so that a problem built every tick
    /// copies no obstacle.
    pub obstacles: Arc<[Obstacle]>,
}

impl Env {
    /// Calm air and no obstacle with `wind` = 0: the thesis's field, with a wind.
    pub fn with_wind(wind: [f64; 2]) -> Env {
        Env { wind, ..Env::default() }
    }
}

impl NboProblem {
    /// Number of decision variables: 2·H·|U| laid out as u[(m·H + k)·2 + {0: f, 1: φ}],
    /// and in 3D ([`UavParams::three_d`]) H·|U| climb rates after them, at
    /// [`NboProblem::climb_index`].
    pub fn n_vars(&self) -> usize {
        let n = 2 * self.weights.horizon * self.uavs.len();
        if self.kin.three_d() {
            n + self.weights.horizon * self.uavs.len()
        } else {
            n
        }
    }

    /// Where UAV m's climb rate of step k is in the decision vector (3D).
    pub fn climb_index(&self, m: usize, k: usize) -> usize {
        let h = self.weights.horizon;
        2 * h * self.uavs.len() + m * h + k
    }

    pub fn validate(&self) -> Result<(), FieldError> {
        self.kin.validate()?;
        self.weights.validate()?;
        if self.uavs.is_empty() {
            return Err(FieldError::new("uavs", "must not be empty"));
        }
        if !self.env.wind.iter().all(|w| w.is_finite()) {
            return Err(FieldError::new("wind", "must be finite"));
        }
        for (i, s) in self.uavs.iter().enumerate() {
            for (k, v) in [("x", s.x), ("y", s.y), ("v", s.v), ("heading", s.heading), ("z", s.z)] {
                if !v.is_finite() {
                    return Err(FieldError::new(format!("uavs[{i}].{k}"), "must be a finite number"));
                }
            }
        }
        match &self.objective {
            Objective::Formation { goals } => {
                if goals.len() != self.uavs.len() {
                    return Err(FieldError::new("goals", "must hold one goal per UAV"));
                }
                if goals.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(FieldError::new("goals", "must be finite"));
                }
            }
            Objective::Tracking(_) if self.kin.three_d() => {
                return Err(FieldError::new("objective", "tracking is planned in 2D only"));
            }
            Objective::Tracking(t) => {
                if t.tracks.iter().flat_map(|tr| &tr.observers).any(|&o| o >= self.uavs.len()) {
                    return Err(FieldError::new("tracks", "name an observer that is not one of the UAVs"));
                }
                if t.tracks.iter().any(|tr| tr.prior.x.len() != t.model.dim()) {
                    return Err(FieldError::new("tracks", "hold a belief of the wrong dimension"));
                }
            }
        }
        Ok(())
    }
}
