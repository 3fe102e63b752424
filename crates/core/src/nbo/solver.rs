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

use super::cost::{curving, CostEval, Eval, Workspace};
use super::newton::{self, Newton};
use super::{NboProblem, Objective};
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
    /// Projected Newton steps ahead of PANOC (formation objectives up to
    /// [`newton::MAX_VARS`] variables; 0: PANOC alone). See [`super::newton`].
    pub newton_steps: usize,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions { max_iterations: 500, tolerance: 1e-4, lbfgs_memory: 10, deadline_ms: 0.0, newton_steps: 50 }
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
    scale: Vec<f64>,
    ubuf: RefCell<Vec<f64>>,
    newton: Newton,
    /// The solver of the coupled groups' sub-problems (see [`Self::solve_cold`]), made on
    /// first use.
    sub: Option<Box<NboSolver>>,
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
            scale: vec![],
            ubuf: RefCell::new(vec![]),
            newton: Newton::default(),
            sub: None,
        }
    }

    /// Sizes the workspace for the problem and maps the guess into the solver's box
    /// [−1, 1]: f / f_max, and tan φ / tan φ_max.
    fn scaled_start(&mut self, p: &NboProblem, guess: &[f64]) -> Vec<f64> {
        let n = p.n_vars();
        if n != self.n {
            self.n = n;
            self.cache = PANOCCache::new(n, self.opts.tolerance, self.opts.lbfgs_memory);
            self.lo = vec![-1.0; n];
            self.hi = vec![1.0; n];
            self.scale = vec![0.0; n];
            self.ubuf.borrow_mut().resize(n, 0.0);
        }
        // Even entries are f; odd ones are searched as tan φ (see Eval::bank_as_tan); in 3D
        // the climb rates after the first 2·H·|U| are searched as they are.
        let flat = 2 * p.weights.horizon * p.uavs.len();
        for i in 0..n {
            self.scale[i] = match i {
                _ if i >= flat => p.kin.climb_max,
                _ if i % 2 == 0 => p.kin.f_max,
                _ => p.kin.phi_max.tan(),
            }
            .max(1e-12);
        }
        (0..n)
            .map(|i| {
                let g = guess.get(i).copied().filter(|v| v.is_finite() && guess.len() == n).unwrap_or(0.0);
                let g = if i % 2 == 0 || i >= flat { g } else { g.clamp(-p.kin.phi_max, p.kin.phi_max).tan() };
                (g / self.scale[i]).clamp(-1.0, 1.0)
            })
            .collect()
    }

    /// The solver's point back in controls, and the thesis's exact cost of it.
    fn unscaled(&self, p: &NboProblem, z: &[f64]) -> (Vec<f64>, Vec<Vec<Control>>, f64) {
        let h = p.weights.horizon;
        let flat = 2 * h * p.uavs.len();
        let u: Vec<f64> = z
            .iter()
            .zip(&self.scale)
            .enumerate()
            .map(|(i, (a, b))| if i % 2 == 0 || i >= flat { a * b } else { (a * b).atan() })
            .collect();
        let j = self.ws.borrow_mut().evaluate(p, &u, CostEval::Exact, None);
        let climb = |m: usize, k: usize| if p.kin.three_d() { u[p.climb_index(m, k)] } else { 0.0 };
        let controls = (0..p.uavs.len())
            .map(|m| {
                (0..h)
                    .map(|k| Control { climb: climb(m, k), f: u[(m * h + k) * 2], phi: u[(m * h + k) * 2 + 1] })
                    .collect()
            })
            .collect();
        (u, controls, j)
    }

    /// Solves from `guess` (length 2·H·|U|, clamped into the box; zeros if the length is wrong).
    ///
    /// PANOC works on scaled variables z = u / bound ∈ [−1, 1]²ᴴᵁ: f spans ±5 m/s² and φ
    /// ±0.79 rad, and equalising them conditions the problem much better for L-BFGS.
    pub fn solve(&mut self, p: &NboProblem, guess: &[f64]) -> NboSolution {
        self.solve_with(p, guess, false)
    }

    /// [`NboSolver::solve`], with Newton steps first where `newton` and [`Self::uses_newton`].
    /// Newton's surrogate rounds the speed clamp's corners (`Eval::round_speed`), and
    /// PANOC then certifies the point on that same surrogate.
    fn solve_with(&mut self, p: &NboProblem, guess: &[f64], newton: bool) -> NboSolution {
        let start = Instant::now();
        let mut z = self.scaled_start(p, guess);
        let newton = newton && self.uses_newton(p);
        let search = Eval::search(newton);
        let start_z = z.clone();
        let until = (self.opts.deadline_ms > 0.0).then(|| start + Duration::from_secs_f64(self.opts.deadline_ms / 1e3));
        let mut newton_iterations = 0;
        if newton {
            let ws = &mut self.ws.borrow_mut();
            newton_iterations = self.newton.run(ws, p, &self.scale, &mut z, self.opts.newton_steps, until);
        }

        let ws = &self.ws;
        let ubuf = &self.ubuf;
        let scale = &self.scale;
        let cost = |x: &[f64], c: &mut f64| {
            let mut u = ubuf.borrow_mut();
            for i in 0..x.len() {
                u[i] = x[i] * scale[i];
            }
            *c = ws.borrow_mut().evaluate(p, &u, search, None);
            Ok(())
        };
        let grad = |x: &[f64], g: &mut [f64]| {
            let mut u = ubuf.borrow_mut();
            for i in 0..x.len() {
                u[i] = x[i] * scale[i];
            }
            ws.borrow_mut().evaluate(p, &u, search, Some(g));
            for i in 0..g.len() {
                g[i] *= scale[i];
            }
            Ok(())
        };
        let bounds = Rectangle::new(Some(&self.lo), Some(&self.hi));
        let problem = Problem::new(&bounds, grad, cost);
        let mut opt = PANOCOptimizer::new(problem, &mut self.cache).with_max_iter(self.opts.max_iterations.max(1));
        if let Some(until) = until {
            opt = opt.with_max_duration(until.saturating_duration_since(Instant::now()));
        }
        let (status, iterations) = match opt.solve(&mut z) {
            Ok(s) => (
                match s.exit_status() {
                    ExitStatus::Converged => SolveStatus::Converged,
                    ExitStatus::NotConvergedIterations => SolveStatus::MaxIterations,
                    ExitStatus::NotConvergedOutOfTime => SolveStatus::Deadline,
                },
                newton_iterations + s.iterations(),
            ),
            Err(_) => {
                z = start_z;
                (SolveStatus::Failed, 0)
            }
        };
        let (u, controls, j) = self.unscaled(p, &z);
        NboSolution { u, controls, cost: j, solve_us: start.elapsed().as_secs_f64() * 1e6, iterations, status }
    }
}

/// The most UAVs for which a cold solve tries the mirrored starts on the whole problem (one
/// more solve per UAV that comes near another): the pair and small radius neighbourhoods.
/// Above it, each coupled group is re-solved on its own (`NboSolver::mirror_groups`).
pub const MIRROR_UAVS: usize = 3;

/// The warm start for the next tick: each UAV's controls shifted one step forward, with
/// the last step repeated.
/// A 3D plan (`u` of 3·H·|U|) shifts its climb rates alike.
pub fn shifted_guess(u: &[f64], n_uavs: usize, horizon: usize) -> Vec<f64> {
    let flat = 2 * n_uavs * horizon;
    let three_d = u.len() == flat + n_uavs * horizon;
    let mut out = vec![0.0; if three_d { u.len() } else { flat }];
    if u.len() != out.len() {
        return out;
    }
    for m in 0..n_uavs {
        for k in 0..horizon {
            let src = (m * horizon + (k + 1).min(horizon - 1)) * 2;
            let dst = (m * horizon + k) * 2;
            out[dst] = u[src];
            out[dst + 1] = u[src + 1];
            if three_d {
                out[flat + m * horizon + k] = u[flat + m * horizon + (k + 1).min(horizon - 1)];
            }
        }
    }
    out
}

/// A cold start that flies each UAV towards its goal (formation) or its target's nominal
/// position (tracking): bank to close the heading error within one step, and accelerate
/// towards a speed that arrives in about two seconds. NBO's cost is non-convex in the turn
/// direction; starting from the pursuit picks the shorter turn. The pursuit controls are
/// halved: a full pursuit sits on the box's corners, often a KKT point already, while a
/// start inside the box leaves the projected gradient room to move either way (on the
/// random pair instances of the SLSQP test, full pursuit ends >1 % worse than SLSQP in a
/// third of them, halved pursuit in none). [`NboSolver::solve_warm`] also weighs the full
/// pursuit, which is the better start for a hovering UAV that must turn right round.
pub fn pursuit_guess(p: &NboProblem) -> Vec<f64> {
    pursuit_guess_scaled(p, 0.5)
}

/// The pursuit controls scaled by `strength` (1 = the full pursuit, on the box's corners).
pub fn pursuit_guess_scaled(p: &NboProblem, strength: f64) -> Vec<f64> {
    use super::Objective;
    use crate::kinematics::{step, wrap_angle};
    let h = p.weights.horizon;
    let kin = &p.kin;
    let mut u = vec![0.0; p.n_vars()];
    for (m, s0) in p.uavs.iter().enumerate() {
        let mut s = *s0;
        for k in 0..h {
            let aim = match &p.objective {
                Objective::Formation { goals } => [goals[m][0], goals[m][1]],
                Objective::Tracking(t) => match t.aim_of(m) {
                    Some(tr) => {
                        let mut x = tr.prior.x.clone();
                        for _ in 0..=k {
                            x = &t.model.f * x;
                        }
                        [x[0], x[1]]
                    }
                    None => [s.x, s.y],
                },
            };
            let (dx, dy) = (aim[0] - s.x, aim[1] - s.y);
            let dist = dx.hypot(dy);
            let err = wrap_angle(dy.atan2(dx) - s.heading);
            let vt = s.v.max(kin.v_turn_min);
            let phi = (err * vt / (kin.g * kin.dt)).atan().clamp(-kin.phi_max, kin.phi_max);
            let v_des = (dist / 2.0).min(kin.v_max);
            let f = ((v_des - s.v) / kin.dt).clamp(-kin.f_max, kin.f_max);
            let c = Control { climb: 0.0, f, phi };
            u[(m * h + k) * 2] = strength * f;
            u[(m * h + k) * 2 + 1] = strength * phi;
            // In 3D, climb towards the goal's altitude to reach it in about two seconds.
            let c = match &p.objective {
                Objective::Formation { goals } if kin.three_d() => {
                    let climb = ((goals[m][2] - s.z) / 2.0).clamp(-kin.climb_max, kin.climb_max);
                    u[p.climb_index(m, k)] = strength * climb;
                    Control { climb, ..c }
                }
                _ => c,
            };
            s = step(&s, &c, kin);
        }
    }
    u
}

impl NboSolver {
    /// The exact J of a decision vector.
    pub fn cost_of(&self, p: &NboProblem, u: &[f64]) -> f64 {
        self.ws.borrow_mut().evaluate(p, u, CostEval::Exact, None)
    }

    /// The per-tick solve of an agent: from the warm start, and again from the pursuit
    /// start only when that start is already better than the warm solution. This catches
    /// the plateau where a hovering UAV faces away from its goal: turning alone does not
    /// move it and accelerating alone moves it the wrong way, so the gradient at the
    /// shifted plan is zero, while the pursuit start (turn and accelerate) is far better.
    /// It costs one cost evaluation per tick when it does not fire.
    pub fn solve_warm(&mut self, p: &NboProblem, warm: &[f64]) -> NboSolution {
        let sol = self.solve(p, warm);
        let (half, full) = (pursuit_guess(p), pursuit_guess_scaled(p, 1.0));
        let (jh, jf) = (self.cost_of(p, &half), self.cost_of(p, &full));
        let pursuit = if jf < jh { full } else { half };
        if jh.min(jf) < sol.cost {
            let other = self.solve(p, &pursuit);
            if other.cost < sol.cost {
                return NboSolution {
                    solve_us: sol.solve_us + other.solve_us,
                    iterations: sol.iterations + other.iterations,
                    ..other
                };
            }
        }
        sol
    }

    /// A cold solve, as an agent makes it on its first tick: the better of two starts. With
    /// the Newton steps (formation), the half and the full pursuit: on the 30 random pairs
    /// of the criterion bench, the zero start ended in a worse local minimum than both in
    /// one instance (0.3 % above) and took longer. Without them (tracking), zero controls
    /// and the half pursuit, as before. Then, with Newton and at most [`MIRROR_UAVS`] UAVs
    /// (the agents' neighbourhoods, not the centralized benchmark), once more from the half
    /// pursuit with the banks of one UAV mirrored, for each UAV that the best plan brings
    /// within the collision term's reach of another: the side on which two UAVs pass is a
    /// choice between local minima that neither pursuit start makes (on the 30 random
    /// pairs, instance 17 ended 0.07 % above IPOPT's best without it and level with it
    /// with it). Above [`MIRROR_UAVS`], the mirrored starts are tried group by group (see
    /// `mirror_groups`). Warm solves ([`Self::solve`], [`Self::solve_warm`])
    /// stay PANOC alone: from the shifted plan it converges in a few iterations, and
    /// Newton's Hessian made the per-tick T_c of the formation runs twice as long.
    pub fn solve_cold(&mut self, p: &NboProblem) -> NboSolution {
        let newton = self.uses_newton(p);
        let [a, b] = match newton {
            true => [pursuit_guess(p), pursuit_guess_scaled(p, 1.0)],
            false => [vec![0.0; p.n_vars()], pursuit_guess(p)],
        };
        let best = self.best_of(p, &[&a, &b], newton);
        if !newton {
            return best;
        }
        if p.uavs.len() > MIRROR_UAVS {
            return self.mirror_groups(p, best);
        }
        // Who passes whom on which side: a UAV that the plan brings within the collision
        // term's reach of another may have a better plan turning the other way round it.
        let h = p.weights.horizon;
        let mirrored: Vec<Vec<f64>> = self
            .interacting(p, &best.u)
            .into_iter()
            .map(|m| {
                let mut g = a.clone();
                for k in 0..h {
                    g[(m * h + k) * 2 + 1] *= -1.0;
                }
                g
            })
            .collect();
        if mirrored.is_empty() {
            return best;
        }
        let starts: Vec<&[f64]> = mirrored.iter().map(Vec::as_slice).collect();
        let other = self.best_of(p, &starts, newton);
        let (us, it) = (best.solve_us + other.solve_us, best.iterations + other.iterations);
        NboSolution { solve_us: us, iterations: it, ..if other.cost < best.cost { other } else { best } }
    }

    /// The UAVs that come within the collision term's reach (d_coll + smoothing) of
    /// another at some step of the plan `u`, ascending.
    fn interacting(&self, p: &NboProblem, u: &[f64]) -> Vec<usize> {
        let mut all: Vec<usize> = self.groups(p, u).into_iter().flatten().collect();
        all.sort_unstable();
        all
    }

    /// The plan `u`'s coupled groups: the connected sets of two or more UAVs in which each
    /// comes within the collision term's reach (d_coll + smoothing) of another of the set at
    /// some step. Each set ascending, the sets by their first UAV. J is the sum of the
    /// groups' own terms and the lone UAVs' goal terms at u and near it.
    fn groups(&self, p: &NboProblem, u: &[f64]) -> Vec<Vec<usize>> {
        let mut ws = self.ws.borrow_mut();
        ws.evaluate(p, u, CostEval::Exact, None);
        let (h, nu) = (p.weights.horizon, p.uavs.len());
        // Union-find over the pairs that meet, each set labelled by its least UAV.
        let mut root: Vec<usize> = (0..nu).collect();
        fn find(root: &mut [usize], mut a: usize) -> usize {
            while root[a] != a {
                root[a] = root[root[a]];
                a = root[a];
            }
            a
        }
        for a in 0..nu {
            for b in a + 1..nu {
                let meet = (1..=h).any(|k| curving(&ws.nominal(a, k, h), &ws.nominal(b, k, h), &p.weights).is_some());
                if meet {
                    let (ra, rb) = (find(&mut root, a), find(&mut root, b));
                    root[ra.max(rb)] = ra.min(rb);
                }
            }
        }
        let mut sets: Vec<Vec<usize>> = vec![vec![]; nu];
        for m in 0..nu {
            let r = find(&mut root, m);
            sets[r].push(m);
        }
        sets.retain(|s| s.len() > 1);
        sets
    }

    /// The mirrored starts of a neighbourhood above [`MIRROR_UAVS`] (the centralized
    /// benchmark), group by group. Each coupled group of the best plan is re-solved as a
    /// problem of its own UAVs, once per UAV m of the group, from the best plan with m's
    /// controls replaced by its half pursuit with the banks mirrored. A group whose own J
    /// falls takes its new plan; the plans spliced together start one more solve of the
    /// whole problem (which also settles any groups that the new plans bring together),
    /// kept if its J is the lower. On the criterion bench's 9-UAV instances (seeds 15 and
    /// 16), mirroring one UAV of the whole problem at a time, as the pair does, took
    /// 2.0–3.3× the two starts' time; the groups' sub-problems 1.2–1.6× (`decswarm solve`,
    /// one run each). Starting the groups from their half pursuit with m mirrored as well
    /// (the pair's way) left no instance of either draw above IPOPT's and SLSQP's best,
    /// against one, but cost 1.7–2.3× (ours: one kind of start).
    fn mirror_groups(&mut self, p: &NboProblem, best: NboSolution) -> NboSolution {
        let goals = match &p.objective {
            Objective::Formation { goals } => goals,
            // Its starts aim at the targets, which the mirror does not move.
            Objective::Tracking(_) => return best,
        };
        let groups = self.groups(p, &best.u);
        if groups.is_empty() {
            return best;
        }
        let h = p.weights.horizon;
        fn block(u: &[f64], m: usize, h: usize) -> &[f64] {
            &u[m * 2 * h..(m + 1) * 2 * h]
        }
        let half = pursuit_guess(p);
        let opts = self.opts;
        let sub = self.sub.get_or_insert_with(|| Box::new(NboSolver::new(opts)));
        let (mut us, mut it) = (best.solve_us, best.iterations);
        let mut spliced = best.u.clone();
        let mut changed = false;
        for g in &groups {
            let q = NboProblem {
                env: p.env.clone(),
                kin: p.kin,
                weights: p.weights,
                uavs: g.iter().map(|&m| p.uavs[m]).collect(),
                objective: Objective::Formation { goals: g.iter().map(|&m| goals[m]).collect() },
            };
            let from_best: Vec<f64> = g.iter().flat_map(|&m| block(&best.u, m, h)).copied().collect();
            let starts: Vec<Vec<f64>> = g
                .iter()
                .enumerate()
                .map(|(i, &m)| {
                    let mut s = from_best.clone();
                    let mirrored = block(&half, m, h).chunks(2).flat_map(|c| [c[0], -c[1]]);
                    s[i * 2 * h..(i + 1) * 2 * h].iter_mut().zip(mirrored).for_each(|(a, b)| *a = b);
                    s
                })
                .collect();
            let starts: Vec<&[f64]> = starts.iter().map(Vec::as_slice).collect();
            let own = sub.cost_of(&q, &from_best);
            let sol = sub.best_of(&q, &starts, true);
            us += sol.solve_us;
            it += sol.iterations;
            // A fall within rounding is not another plan.
            if sol.cost < own * (1.0 - 1e-9) {
                for (i, &m) in g.iter().enumerate() {
                    spliced[m * 2 * h..(m + 1) * 2 * h].copy_from_slice(block(&sol.u, i, h));
                }
                changed = true;
            }
        }
        if !changed {
            return NboSolution { solve_us: us, iterations: it, ..best };
        }
        let joined = self.solve_with(p, &spliced, true);
        let (us, it) = (us + joined.solve_us, it + joined.iterations);
        NboSolution { solve_us: us, iterations: it, ..if joined.cost < best.cost { joined } else { best } }
    }

    /// Whether a solve of `p` takes Newton steps before PANOC.
    pub fn uses_newton(&self, p: &NboProblem) -> bool {
        let exact_hessian = match p.objective {
            Objective::Formation { .. } => true,
            // No exact Hessian: PANOC alone.
            Objective::Tracking(_) => false,
        };
        // No Hessian in 3D either: PANOC alone.
        self.opts.newton_steps > 0 && p.n_vars() <= newton::MAX_VARS && exact_hessian && !p.kin.three_d()
    }

    /// Solves from each start and keeps the lowest exact J. The time and iteration
    /// count reported are the totals.
    pub fn solve_best(&mut self, p: &NboProblem, starts: &[&[f64]]) -> NboSolution {
        self.best_of(p, starts, false)
    }

    fn best_of(&mut self, p: &NboProblem, starts: &[&[f64]], newton: bool) -> NboSolution {
        let mut best: Option<NboSolution> = None;
        let (mut us, mut it) = (0.0, 0);
        for s in starts {
            let sol = self.solve_with(p, s, newton);
            us += sol.solve_us;
            it += sol.iterations;
            if best.as_ref().is_none_or(|b| sol.cost < b.cost) {
                best = Some(sol);
            }
        }
        let mut b = best.unwrap_or_else(|| self.solve(p, &[]));
        if !starts.is_empty() {
            b.solve_us = us;
            b.iterations = it;
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::{UavParams, UavState};
    use crate::nbo::{Env, NboWeights, Objective};

    /// A 3D solve climbs towards a goal above, and its controls carry the climb rates.
    #[test]
    fn a_three_d_solve_climbs_to_a_goal_above() {
        let kin = UavParams { climb_max: 5.0, ..Default::default() };
        let p = NboProblem {
            env: Env::default(),
            kin,
            weights: NboWeights::default(),
            uavs: vec![UavState { v: 5.0, ..UavState::default() }],
            objective: Objective::Formation { goals: vec![[200.0, 0.0, 60.0]] },
        };
        let sol = NboSolver::new(SolverOptions::default()).solve_cold(&p);
        assert!(sol.cost.is_finite());
        let c = sol.controls[0][0];
        assert!(c.climb > 0.5 * kin.climb_max && c.climb <= kin.climb_max + 1e-12, "{c:?}");
        // the shifted warm start keeps the climb rates
        let warm = shifted_guess(&sol.u, 1, 7);
        assert_eq!(warm.len(), p.n_vars());
        assert_eq!(warm[p.climb_index(0, 0)], sol.u[p.climb_index(0, 1)]);
    }
}
