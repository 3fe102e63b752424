//! Projected Newton steps with the exact Hessian, ahead of PANOC.
//!
//! The formation surrogate is small (2·H·|U| variables, 28 for a pair) and smooth, and its
//! exact Hessian costs about as much as a few gradients ([`Workspace::hessian`]). PANOC's
//! L-BFGS needed 30–160 iterations of ~3 µs on random cold pairs; Newton needs a handful.
//! So the solver first takes projected Newton steps (Bertsekas 1982): the variables at a
//! bound that the gradient pushes outwards stay there, the free ones take the Newton step
//! of their block, the step is projected onto the box and backtracked until it decreases
//! the surrogate enough (Armijo). Where the free block is not positive definite, a multiple
//! of the identity is added until its Cholesky factor exists, so every step descends.
//!
//! The Hessian is block-diagonal by UAV except where a collision term joins two UAVs, so
//! each coupled group of UAVs is factored on its own: nine UAVs that never come close cost
//! nine 14 × 14 factorisations, not one 126 × 126. J itself separates the same way (goal
//! terms per UAV, collision terms per pair), so each group also backtracks on its own step
//! length, and a group that has converged stops (see [`Newton::run`]).
//!
//! PANOC then starts from Newton's point and certifies it on its own criterion (the
//! fixed-point residual), normally in one iteration; where Newton stalls, PANOC carries on
//! from the best point found.

use std::time::Instant;

use super::cost::{CostEval, Eval, Workspace};
use super::NboProblem;

/// The Newton steps' evaluation: the surrogate over tan φ with the speed clamp's corners
/// rounded, and J split into its terms for the per-group line search.
const NEWTON: Eval =
    Eval { cost: CostEval::Smooth, bank_as_tan: true, round_speed: true, keep_covariances: false, keep_parts: true };

/// Newton's stop: the largest entry of the projected gradient in the scaled variables.
/// PANOC's own criterion then certifies the point.
pub const TOL: f64 = 1e-6;

/// A group of UAVs whose projected gradient is at most this stays where it is, and costs no
/// Hessian rows. Below [`TOL`], so that a group that reached TOL goes on polishing while the
/// others converge: stopping it at TOL left PANOC more to certify (on the criterion bench's
/// 30 random pairs, 14 gradient evaluations per cold solve instead of 5).
const SETTLED: f64 = TOL * 1e-3;

/// Armijo's sufficient-decrease fraction σ, in every backtracking here.
const ARMIJO: f64 = 1e-4;

/// A group's step length below which its step counts as failed (see `group_search`).
const MIN_STEP: f64 = 1e-3;

/// Above this many variables the dense Hessian costs more than it saves: PANOC alone.
pub const MAX_VARS: usize = 256;

/// Newton's step cap and deadline.
type Stop = (usize, Option<Instant>);

/// Buffers reused across solves of one size.
#[derive(Default)]
pub(super) struct Newton {
    hess: Vec<f64>,
    coupled: Vec<bool>,
    g: Vec<f64>,
    u: Vec<f64>,
    d: Vec<f64>,
    trial: Vec<f64>,
    free: Vec<bool>,
    idx: Vec<usize>,
    /// The free block of a coupled group, scaled into z, and its factor.
    block: Vec<f64>,
    a: Vec<f64>,
    rhs: Vec<f64>,
    group: Vec<usize>,
    /// Per UAV: its group's root, and whether its group takes a step this iteration.
    root_of: Vec<usize>,
    active: Vec<bool>,
    /// Per variable: its UAV's group root.
    var_root: Vec<usize>,
    /// Per group (indexed by its root): the largest projected-gradient entry, the step
    /// length, the step's first-order decrease, J's terms that involve the group at z and
    /// at the trial point, and whether the group steps by its scaled gradient instead.
    gpg: Vec<f64>,
    alpha: Vec<f64>,
    dec: Vec<f64>,
    jg: Vec<f64>,
    jg_trial: Vec<f64>,
    gradient_step: Vec<bool>,
    /// Per UAV: how many times its group's step failed since its last accepted one (see
    /// `group_search`).
    stalls: Vec<u8>,
    /// J's terms at z (`Workspace::parts`).
    parts: Vec<f64>,
    /// The last shift μ that made a block positive definite.
    mu: f64,
}

impl Newton {
    /// The surrogate and its gradient in the scaled variables z (u = z ∘ scale).
    fn eval(&mut self, ws: &mut Workspace, p: &NboProblem, scale: &[f64], z: &[f64], grad: bool) -> f64 {
        for i in 0..z.len() {
            self.u[i] = z[i] * scale[i];
        }
        if !grad {
            return ws.evaluate(p, &self.u, NEWTON, None);
        }
        let j = ws.evaluate(p, &self.u, NEWTON, Some(&mut self.g));
        for i in 0..z.len() {
            self.g[i] *= scale[i];
        }
        j
    }

    /// Newton steps from z (in the box [−1, 1]ⁿ) until the projected gradient's largest
    /// entry is at most [`TOL`], `max_iter` steps, `until`, or a stall. z is left at the
    /// best point. Returns the number of Newton steps taken.
    ///
    /// J is a sum of per-UAV goal terms and per-pair collision terms, so UAVs that no
    /// collision term joins are separate problems: each coupled group takes its own step
    /// length ([`Newton::group_search`]), and a group that has converged stops taking
    /// steps and costs no Hessian rows. One step length for all would hold every UAV to the
    /// slowest: on the criterion bench's ten 9-UAV instances the joint
    /// solve took 12–40 iterations from the half pursuit, each UAV alone (without the
    /// others' collision terms) 4–14.
    pub fn run(
        &mut self,
        ws: &mut Workspace,
        p: &NboProblem,
        scale: &[f64],
        z: &mut [f64],
        max_iter: usize,
        until: Option<Instant>,
    ) -> usize {
        let nu = p.uavs.len();
        let n = z.len();
        self.hess.resize(n * n, 0.0);
        self.coupled.resize(nu * nu, false);
        for v in [&mut self.g, &mut self.u, &mut self.d, &mut self.trial] {
            v.resize(n, 0.0);
        }
        self.free.resize(n, false);
        self.var_root.resize(n, 0);
        for v in [&mut self.group, &mut self.root_of] {
            v.resize(nu, 0);
        }
        self.active.resize(nu, false);
        self.gradient_step.resize(nu, false);
        self.stalls.clear();
        self.stalls.resize(nu, 0);
        for v in [&mut self.gpg, &mut self.alpha, &mut self.dec, &mut self.jg, &mut self.jg_trial] {
            v.resize(nu, 0.0);
        }
        self.mu = 0.0;
        self.iterate(ws, p, scale, z, (max_iter, until))
    }

    /// [`Newton::run`]'s iterations, with its buffers sized and J's terms kept.
    fn iterate(&mut self, ws: &mut Workspace, p: &NboProblem, scale: &[f64], z: &mut [f64], stop: Stop) -> usize {
        let (max_iter, until) = stop;
        let n = z.len();
        let nu = p.uavs.len();
        let nm = n / nu.max(1);
        let mut j = self.eval(ws, p, scale, z, true);
        self.parts.clone_from(&ws.parts);
        let mut iterations = 0;
        while iterations < max_iter {
            if !j.is_finite() || until.is_some_and(|t| Instant::now() >= t) {
                return iterations;
            }
            let pg = (0..n).map(|i| projected(z, &self.g, i)).fold(0.0, f64::max);
            if pg <= TOL {
                return iterations;
            }
            self.find_groups(ws, p, z, nm);
            if !ws.hessian(p, &self.u, &mut self.hess, &self.active, &self.coupled) {
                return iterations;
            }
            // The Hessian stays in u; entries are scaled into z (H_z = D H D) as they are read.
            iterations += 1;
            self.fix_bounds(z);
            if !self.step_within_box(z, nu, nm, scale) {
                return iterations;
            }
            let Some(jt) = self.search(ws, p, scale, z, j) else { return iterations };
            let moved = (0..n).map(|i| (self.trial[i] - z[i]).abs()).fold(0.0, f64::max);
            z.copy_from_slice(&self.trial);
            j = self.eval(ws, p, scale, z, true);
            self.parts.clone_from(&ws.parts);
            debug_assert!((j - jt).abs() <= 1e-9 * j.abs().max(1.0));
            if moved <= 1e-14 {
                return iterations;
            }
        }
        iterations
    }

    /// The coupled groups of UAVs at z (union by a collision term), each solved on its own,
    /// with each group's largest projected-gradient entry; settled groups stay where they
    /// are, and a group all of whose UAVs stalled twice stops too (PANOC goes on).
    fn find_groups(&mut self, ws: &Workspace, p: &NboProblem, z: &[f64], nm: usize) {
        let nu = p.uavs.len();
        ws.coupling(p, &mut self.coupled);
        for m in 0..nu {
            self.group[m] = m;
        }
        for a in 0..nu {
            for b in a + 1..nu {
                if self.coupled[a * nu + b] {
                    let (ra, rb) = (root(&mut self.group, a), root(&mut self.group, b));
                    self.group[ra.max(rb)] = ra.min(rb);
                }
            }
        }
        self.gpg.fill(0.0);
        for m in 0..nu {
            let r = root(&mut self.group, m);
            self.root_of[m] = r;
            let most = (m * nm..(m + 1) * nm).map(|i| projected(z, &self.g, i)).fold(0.0, f64::max);
            self.gpg[r] = self.gpg[r].max(most);
        }
        for m in 0..nu {
            let r = self.root_of[m];
            let going = (0..nu).any(|b| self.root_of[b] == r && self.stalls[b] < 2);
            self.active[m] = self.gpg[r] > SETTLED && going;
            self.var_root[m * nm..(m + 1) * nm].fill(r);
        }
    }

    /// The ε-active set: a variable at (or within ε of) a bound that the gradient pushes
    /// outwards is fixed there, and its step goes to the bound.
    fn fix_bounds(&mut self, z: &[f64]) {
        let n = z.len();
        for i in 0..n {
            let r = self.var_root[i];
            let (eps, active) = (self.gpg[r].min(1e-3), self.active[r]);
            let pushed_out = (z[i] <= -1.0 + eps && self.g[i] > 0.0) || (z[i] >= 1.0 - eps && self.g[i] < 0.0);
            let inert = !active || (self.g[i] == 0.0 && self.hess[i * n + i] == 0.0);
            self.free[i] = !pushed_out && !inert;
            self.d[i] = match (pushed_out && active, self.g[i] > 0.0) {
                (true, true) => -1.0 - z[i],
                (true, false) => 1.0 - z[i],
                (false, _) => 0.0,
            };
        }
    }

    /// The Newton step on the free variables. A free variable at a bound whose step points
    /// out of the box would be clipped by the projection, and the projected step might then
    /// not descend: fix it at its bound and take the step again (a few rounds at most).
    /// False when no step could be taken.
    fn step_within_box(&mut self, z: &[f64], nu: usize, nm: usize, scale: &[f64]) -> bool {
        let n = z.len();
        for _ in 0..4 {
            if !self.newton_step(n, nu, nm, scale) {
                return false;
            }
            let mut refixed = false;
            for i in 0..n {
                let eps = self.gpg[self.var_root[i]].min(1e-3);
                let out = (z[i] <= -1.0 + eps && self.d[i] < 0.0) || (z[i] >= 1.0 - eps && self.d[i] > 0.0);
                if self.free[i] && out {
                    self.free[i] = false;
                    self.d[i] = 0.0;
                    refixed = true;
                }
            }
            if !refixed {
                break;
            }
        }
        true
    }

    /// Each group backtracks on its own; if that fails, all together along the Newton step,
    /// and then along the projected gradient scaled by the Hessian's diagonal. The accepted
    /// point is in `trial`; returns its J.
    fn search(&mut self, ws: &mut Workspace, p: &NboProblem, scale: &[f64], z: &[f64], j: f64) -> Option<f64> {
        let n = z.len();
        let accepted = self.group_search(ws, p, scale, z, j);
        if accepted.is_some() {
            return accepted;
        }
        let accepted = self.line_search(ws, p, scale, z, j);
        if accepted.is_some() {
            return accepted;
        }
        for i in 0..n {
            self.d[i] = if self.active[self.var_root[i]] { self.scaled_gradient(i, n, scale) } else { 0.0 };
        }
        self.line_search(ws, p, scale, z, j)
    }

    /// The descent direction of variable i along the projected gradient, scaled by the
    /// Hessian's diagonal.
    fn scaled_gradient(&self, i: usize, n: usize, scale: &[f64]) -> f64 {
        -self.g[i] / (self.hess[i * n + i] * scale[i] * scale[i]).abs().max(1e-3)
    }

    /// Backtracking per coupled group: each active group r moves along its own arc
    /// z_r(α_r) = P(z_r + α_r·d_r) and halves α_r until its own terms of J (goals of its
    /// UAVs, collisions that involve them) satisfy Armijo, J_r(trial) ≤ J_r(z) + σ·g_rᵀΔz_r.
    /// One evaluation per round serves every group, and the round is accepted as soon as
    /// the whole J satisfies Armijo and no group's terms rose (a group whose terms fell by
    /// less than its own condition asks is carried by the others); else None if every
    /// group passed but J did not (two groups met at the trial point).
    ///
    /// A group whose Newton step does not descend tries its scaled gradient. One that fails
    /// that too, or whose step length falls below [`MIN_STEP`], stays where it is this
    /// iteration and counts a stall: the next iteration it starts from its scaled gradient,
    /// and after two stalls with no step of its own accepted in between it stops
    /// (`iterate`). Without that, on one of the
    /// criterion bench's 9-UAV instances three groups failed their Newton steps every
    /// iteration, 40 halvings each, and held Newton to its step cap from both starts.
    /// Leaves the point in `trial`.
    fn group_search(&mut self, ws: &mut Workspace, p: &NboProblem, scale: &[f64], z: &[f64], j: f64) -> Option<f64> {
        let n = z.len();
        let nu = p.uavs.len();
        group_terms(&self.parts, &self.root_of, &mut self.jg);
        for m in 0..nu {
            self.alpha[m] = if self.active[m] { 1.0 } else { 0.0 };
            self.gradient_step[m] = false;
        }
        // A group whose step failed last time tries its scaled gradient straight away.
        for m in 0..nu {
            let r = self.root_of[m];
            if self.active[r] && self.stalls[m] > 0 && !self.gradient_step[r] {
                self.gradient_direction(r, n, scale);
            }
        }
        for _ in 0..80 {
            self.dec.fill(0.0);
            for i in 0..n {
                let r = self.var_root[i];
                self.trial[i] = (z[i] + self.alpha[r] * self.d[i]).clamp(-1.0, 1.0);
                self.dec[r] += self.g[i] * (self.trial[i] - z[i]);
            }
            // A group whose step does not descend: its scaled gradient, then nothing.
            let mut redo = false;
            for r in 0..nu {
                if self.root_of[r] != r || self.alpha[r] == 0.0 || self.dec[r] < 0.0 {
                    continue;
                }
                redo = true;
                if self.gradient_step[r] {
                    self.stall(r);
                    continue;
                }
                self.gradient_direction(r, n, scale);
                self.alpha[r] = 1.0;
            }
            if redo {
                continue;
            }
            if (0..nu).all(|r| self.alpha[r] == 0.0) {
                return None;
            }
            let trial = std::mem::take(&mut self.trial);
            let jt = self.eval(ws, p, scale, &trial, false);
            self.trial = trial;
            if !jt.is_finite() {
                return None;
            }
            group_terms(&ws.parts, &self.root_of, &mut self.jg_trial);
            // The whole J's Armijo condition first, if no group's terms rose: a group whose
            // terms fell, but by less than its own condition asks, is carried by the others.
            let dec: f64 = self.dec.iter().sum();
            let none_rose = (0..nu).all(|r| self.root_of[r] != r || self.jg_trial[r] <= self.jg[r]);
            if dec < 0.0 && jt <= j + ARMIJO * dec && none_rose {
                for m in 0..nu {
                    if self.alpha[self.root_of[m]] > 0.0 {
                        self.stalls[m] = 0;
                    }
                }
                return Some(jt);
            }
            let mut failed = false;
            for r in 0..nu {
                if self.root_of[r] != r || self.alpha[r] == 0.0 {
                    continue;
                }
                if self.jg_trial[r] > self.jg[r] + ARMIJO * self.dec[r] {
                    failed = true;
                    self.alpha[r] *= 0.5;
                    if self.alpha[r] < MIN_STEP {
                        self.stall(r);
                    }
                }
            }
            if !failed {
                return None; // every group's terms fell enough, J did not: two groups met
            }
        }
        None
    }

    /// Group r steps along its scaled gradient instead of its Newton step.
    fn gradient_direction(&mut self, r: usize, n: usize, scale: &[f64]) {
        self.gradient_step[r] = true;
        for i in 0..n {
            if self.var_root[i] == r {
                self.d[i] = self.scaled_gradient(i, n, scale);
            }
        }
    }

    /// Group r stays where it is this iteration, and its UAVs count a stall.
    fn stall(&mut self, r: usize) {
        self.alpha[r] = 0.0;
        for m in 0..self.stalls.len() {
            if self.root_of[m] == r {
                self.stalls[m] = self.stalls[m].saturating_add(1);
            }
        }
    }

    /// The Newton step of every coupled group's free variables.
    fn newton_step(&mut self, n: usize, nu: usize, nm: usize, scale: &[f64]) -> bool {
        for r in 0..nu {
            if self.root_of[r] != r || !self.active[r] {
                continue;
            }
            self.idx.clear();
            for m in 0..nu {
                if self.root_of[m] == r {
                    self.idx.extend((m * nm..(m + 1) * nm).filter(|&i| self.free[i]));
                }
            }
            if !self.newton_block(n, scale) {
                return false;
            }
        }
        true
    }

    /// Backtracks along the projected arc z(α) = P(z + α·d) until J(z(α)) ≤ J + σ·gᵀ(z(α) − z);
    /// leaves the point in `trial` and returns its J.
    fn line_search(&mut self, ws: &mut Workspace, p: &NboProblem, scale: &[f64], z: &[f64], j: f64) -> Option<f64> {
        let n = z.len();
        let mut alpha = 1.0;
        for _ in 0..40 {
            let mut dec = 0.0;
            for i in 0..n {
                self.trial[i] = (z[i] + alpha * self.d[i]).clamp(-1.0, 1.0);
                dec += self.g[i] * (self.trial[i] - z[i]);
            }
            if dec >= 0.0 {
                return None;
            }
            let trial = std::mem::take(&mut self.trial);
            let jt = self.eval(ws, p, scale, &trial, false);
            self.trial = trial;
            if jt <= j + ARMIJO * dec {
                return Some(jt);
            }
            alpha *= 0.5;
        }
        None
    }

    /// The Newton step of the free variables in `idx`: (H + μI) d = −g, with μ ≥ 0 the
    /// least shift tried for which the Cholesky factor exists. The tries start from a tenth
    /// of the last shift that worked (Levenberg–Marquardt's habit) and grow tenfold.
    fn newton_block(&mut self, n: usize, scale: &[f64]) -> bool {
        let m = self.idx.len();
        if m == 0 {
            return true;
        }
        self.block.clear();
        for &i in &self.idx {
            self.block.extend(self.idx.iter().map(|&k| self.hess[i * n + k] * scale[i] * scale[k]));
        }
        let max_diag = (0..m).map(|r| self.block[r * m + r].abs()).fold(0.0, f64::max).max(1e-12);
        let floor = 1e-6 * max_diag;
        let mut mu = if self.mu < floor { 0.0 } else { self.mu / 10.0 };
        for _ in 0..30 {
            self.a.clear();
            self.a.extend_from_slice(&self.block);
            for r in 0..m {
                self.a[r * m + r] += mu;
            }
            if cholesky(&mut self.a, m, 1e-12 * max_diag) {
                self.mu = mu;
                self.rhs.clear();
                self.rhs.extend(self.idx.iter().map(|&i| -self.g[i]));
                cholesky_solve(&self.a, m, &mut self.rhs);
                for (r, &i) in self.idx.iter().enumerate() {
                    self.d[i] = self.rhs[r];
                }
                return self.rhs.iter().all(|v| v.is_finite());
            }
            mu = if mu < floor { floor } else { mu * 10.0 };
        }
        false
    }
}

/// Per group root r: the terms of J that involve the group's UAVs (`Workspace::parts`), a
/// collision term between two groups counted in both.
fn group_terms(parts: &[f64], root_of: &[usize], out: &mut [f64]) {
    let nu = root_of.len();
    out.fill(0.0);
    if parts.len() != nu * (nu + 1) {
        return;
    }
    for m in 0..nu {
        out[root_of[m]] += parts[m];
    }
    for a in 0..nu {
        for b in a + 1..nu {
            let c = parts[nu + a * nu + b];
            if c != 0.0 {
                out[root_of[a]] += c;
                if root_of[b] != root_of[a] {
                    out[root_of[b]] += c;
                }
            }
        }
    }
}

/// The projected gradient's entry i at z in the box [−1, 1]ⁿ.
fn projected(z: &[f64], g: &[f64], i: usize) -> f64 {
    (z[i] - (z[i] - g[i]).clamp(-1.0, 1.0)).abs()
}

fn root(group: &mut [usize], mut m: usize) -> usize {
    while group[m] != m {
        group[m] = group[group[m]];
        m = group[m];
    }
    m
}

/// In-place Cholesky factor (lower triangle) of the row-major m × m matrix `a`; false if a
/// pivot is at most `floor`.
fn cholesky(a: &mut [f64], m: usize, floor: f64) -> bool {
    // The sums run over k ascending, as indexed loops would; slices spare the bounds checks.
    let dot = |init: f64, x: &[f64], y: &[f64]| x.iter().zip(y).fold(init, |s, (p, q)| s - p * q);
    for j in 0..m {
        let rj = &a[j * m..j * m + j];
        let d = dot(a[j * m + j], rj, rj);
        if d.is_nan() || d <= floor {
            return false;
        }
        let l = d.sqrt();
        a[j * m + j] = l;
        for i in j + 1..m {
            let s = dot(a[i * m + j], &a[i * m..i * m + j], &a[j * m..j * m + j]);
            a[i * m + j] = s / l;
        }
    }
    true
}

/// Solves L Lᵀ x = b in place, L from [`cholesky`].
fn cholesky_solve(l: &[f64], m: usize, b: &mut [f64]) {
    for i in 0..m {
        let s = l[i * m..i * m + i].iter().zip(&b[..i]).fold(b[i], |s, (p, q)| s - p * q);
        b[i] = s / l[i * m + i];
    }
    for i in (0..m).rev() {
        // Column i of L below the diagonal: l[k·m + i] for k > i (none for the last row).
        let col = l.get((i + 1) * m + i..).unwrap_or_default().iter().step_by(m);
        let s = col.zip(&b[i + 1..]).fold(b[i], |s, (p, q)| s - p * q);
        b[i] = s / l[i * m + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::{UavParams, UavState};
    use crate::nbo::{pursuit_guess, Env, NboWeights, Objective};
    use rand::{Rng, SeedableRng};

    /// Newton from the half pursuit, as the solver starts it: (steps, final surrogate J).
    fn newton_from_pursuit(p: &NboProblem) -> (usize, f64) {
        let n = p.n_vars();
        let scale: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { p.kin.f_max } else { p.kin.phi_max.tan() }).collect();
        let guess = pursuit_guess(p);
        let mut z: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { guess[i] } else { guess[i].tan() } / scale[i])
            .map(|v| v.clamp(-1.0, 1.0))
            .collect();
        let mut ws = Workspace::default();
        let steps = Newton::default().run(&mut ws, p, &scale, &mut z, 200, None);
        let u: Vec<f64> = z.iter().zip(&scale).map(|(a, b)| a * b).collect();
        (steps, ws.evaluate(p, &u, Eval::search(true), None))
    }

    #[test]
    fn uavs_that_never_meet_end_where_each_ends_alone() {
        // Four UAVs kilometres apart: four separate problems in one. Each group backtracks
        // on its own terms of J, so together they end at the J each ends at alone, in about
        // the steps of the slowest. One step length for all ended one
        // of these ten (trial 5) in another local minimum, 0.1 % higher.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut together, mut slowest) = (0, 0);
        for trial in 0..10 {
            let mut uavs = vec![];
            let mut goals = vec![];
            for m in 0..4 {
                let (x, y) = (m as f64 * 5000.0 + rng.random_range(0.0..100.0), rng.random_range(0.0..100.0));
                uavs.push(UavState {
                    z: 0.0,
                    x,
                    y,
                    v: rng.random_range(0.0..20.0),
                    heading: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                });
                let a = rng.random_range(0.0..std::f64::consts::TAU);
                goals.push([x + 250.0 + 60.0 * a.cos(), y + 150.0 + 60.0 * a.sin()]);
            }
            let problem = |uavs: Vec<UavState>, goals: Vec<[f64; 2]>| NboProblem {
                env: Env::default(),
                kin: UavParams::default(),
                weights: NboWeights::default(),
                uavs,
                objective: Objective::formation_2d(goals),
            };
            let (steps, j) = newton_from_pursuit(&problem(uavs.clone(), goals.clone()));
            let (mut most, mut sum) = (0, 0.0);
            for m in 0..4 {
                let (s, jm) = newton_from_pursuit(&problem(vec![uavs[m]], vec![goals[m]]));
                (most, sum) = (most.max(s), sum + jm);
            }
            assert!((j - sum).abs() <= 1e-9 * j, "trial {trial}: J {j} together, {sum} alone");
            together += steps;
            slowest += most;
        }
        // 88 against 84 when written (the groups share the Levenberg shift's memory).
        assert!(together as f64 <= 1.25 * slowest as f64, "{together} steps together, {slowest} for the slowest alone");
    }

    #[test]
    fn cholesky_solves_a_positive_definite_system_and_refuses_an_indefinite_one() {
        let mut a = vec![4.0, 2.0, 0.6, 2.0, 5.0, 1.0, 0.6, 1.0, 3.0];
        let orig = a.clone();
        assert!(cholesky(&mut a, 3, 0.0));
        let mut b = vec![1.0, -2.0, 0.5];
        let rhs = b.clone();
        cholesky_solve(&a, 3, &mut b);
        for i in 0..3 {
            let r: f64 = (0..3).map(|k| orig[i * 3 + k] * b[k]).sum();
            assert!((r - rhs[i]).abs() < 1e-12, "row {i}: {r} vs {}", rhs[i]);
        }
        // [[1, 2], [2, 1]] has eigenvalues 3 and −1
        let mut indefinite = vec![1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky(&mut indefinite, 2, 0.0));
    }
}
