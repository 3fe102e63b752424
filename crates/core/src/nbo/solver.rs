//! PANOC (optimization_engine) on the NBO surrogate, with box bounds on (f, φ).
//!
//! The cache is allocated once per problem size and reused; the caller passes a start
//! point, normally [`shifted_guess`] of the previous tick's solution (a warm start). A
//! per-solve deadline and an iteration cap end the search with a status, never an error.

use std::cell::RefCell;
use std::time::{Duration, Instant};

use optimization_engine::constraints::Rectangle;
use optimization_engine::core::panoc::{PANOCCache, PANOCOptimizer};
use optimization_engine::core::{ExitStatus, Problem};
use serde::{Deserialize, Serialize};

use super::cost::{CostEval, Workspace};
use super::NboProblem;
use crate::kinematics::Control;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverOptions {
    pub max_iterations: usize,
    /// Tolerance on the fixed-point residual ‖γ·FPR‖.
    pub tolerance: f64,
    pub lbfgs_memory: usize,
    /// Per-solve wall-clock budget in ms; 0 means none.
    pub deadline_ms: f64,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions { max_iterations: 500, tolerance: 1e-5, lbfgs_memory: 10, deadline_ms: 0.0 }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveStatus {
    Converged,
    MaxIterations,
    Deadline,
    /// The iterate became non-finite; the start point is returned instead.
    Failed,
}

impl SolveStatus {
    pub fn as_str(&self) -> &'static str {
        match self {
            SolveStatus::Converged => "converged",
            SolveStatus::MaxIterations => "max_iterations",
            SolveStatus::Deadline => "deadline",
            SolveStatus::Failed => "failed",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct NboSolution {
    /// The decision vector, u[(m·H + k)·2 + {0, 1}].
    pub u: Vec<f64>,
    /// controls[m][k] for every UAV in U; controls[0][0] is what the deciding UAV applies.
    pub controls: Vec<Vec<Control>>,
    /// The thesis's exact J at the solution.
    pub cost: f64,
    pub solve_us: f64,
    pub iterations: usize,
    pub status: SolveStatus,
}

/// A reusable PANOC solver: one cache and workspace, reallocated only when the size changes.
pub struct NboSolver {
    opts: SolverOptions,
    n: usize,
    cache: PANOCCache<f64>,
    ws: RefCell<Workspace>,
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl NboSolver {
    pub fn new(opts: SolverOptions) -> Self {
        NboSolver {
            opts,
            n: 0,
            cache: PANOCCache::new(1, opts.tolerance, opts.lbfgs_memory),
            ws: RefCell::new(Workspace::default()),
            lo: vec![],
            hi: vec![],
        }
    }

    pub fn options(&self) -> &SolverOptions {
        &self.opts
    }

    /// Solves from `guess` (length 2·H·|U|, clamped into the box; zeros if the length is wrong).
    pub fn solve(&mut self, p: &NboProblem, guess: &[f64]) -> NboSolution {
        let start = Instant::now();
        let n = p.n_vars();
        if n != self.n {
            self.n = n;
            self.cache = PANOCCache::new(n, self.opts.tolerance, self.opts.lbfgs_memory);
            self.lo = (0..n).map(|i| if i % 2 == 0 { -p.kin.f_max } else { -p.kin.phi_max }).collect();
            self.hi = self.lo.iter().map(|v| -v).collect();
        } else {
            for i in 0..n {
                let b = if i % 2 == 0 { p.kin.f_max } else { p.kin.phi_max };
                self.lo[i] = -b;
                self.hi[i] = b;
            }
        }
        let mut u: Vec<f64> = if guess.len() == n { guess.to_vec() } else { vec![0.0; n] };
        for i in 0..n {
            u[i] = if u[i].is_finite() { u[i].clamp(self.lo[i], self.hi[i]) } else { 0.0 };
        }
        let start_u = u.clone();

        let ws = &self.ws;
        let cost = |x: &[f64], c: &mut f64| {
            *c = ws.borrow_mut().evaluate(p, x, CostEval::Smooth, None);
            Ok(())
        };
        let grad = |x: &[f64], g: &mut [f64]| {
            ws.borrow_mut().evaluate(p, x, CostEval::Smooth, Some(g));
            Ok(())
        };
        let bounds = Rectangle::new(Some(&self.lo), Some(&self.hi));
        let problem = Problem::new(&bounds, grad, cost);
        let mut opt = PANOCOptimizer::new(problem, &mut self.cache).with_max_iter(self.opts.max_iterations.max(1));
        if self.opts.deadline_ms > 0.0 {
            let left = Duration::from_secs_f64(self.opts.deadline_ms / 1e3).saturating_sub(start.elapsed());
            opt = opt.with_max_duration(left);
        }
        let (status, iterations) = match opt.solve(&mut u) {
            Ok(s) => (
                match s.exit_status() {
                    ExitStatus::Converged => SolveStatus::Converged,
                    ExitStatus::NotConvergedIterations => SolveStatus::MaxIterations,
                    ExitStatus::NotConvergedOutOfTime => SolveStatus::Deadline,
                },
                s.iterations(),
            ),
            Err(_) => {
                u = start_u;
                (SolveStatus::Failed, 0)
            }
        };
        let j = self.ws.borrow_mut().evaluate(p, &u, CostEval::Exact, None);
        let h = p.weights.horizon;
        let controls = (0..p.uavs.len())
            .map(|m| (0..h).map(|k| Control { f: u[(m * h + k) * 2], phi: u[(m * h + k) * 2 + 1] }).collect())
            .collect();
        NboSolution { u, controls, cost: j, solve_us: start.elapsed().as_secs_f64() * 1e6, iterations, status }
    }
}

/// The warm start for the next tick: each UAV's controls shifted one step forward, with
/// the last step repeated.
pub fn shifted_guess(u: &[f64], n_uavs: usize, horizon: usize) -> Vec<f64> {
    let mut out = vec![0.0; 2 * n_uavs * horizon];
    if u.len() != out.len() {
        return out;
    }
    for m in 0..n_uavs {
        for k in 0..horizon {
            let src = (m * horizon + (k + 1).min(horizon - 1)) * 2;
            let dst = (m * horizon + k) * 2;
            out[dst] = u[src];
            out[dst + 1] = u[src + 1];
        }
    }
    out
}
