//! Projected Newton steps with the exact Hessian, ahead of PANOC (issue 15).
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
//! nine 14 × 14 factorisations, not one 126 × 126.
//!
//! PANOC then starts from Newton's point and certifies it on its own criterion (the
//! fixed-point residual), normally in one iteration; where Newton stalls, PANOC carries on
//! from the best point found.

use std::time::Instant;

use super::cost::{CostEval, Workspace};
use super::NboProblem;

/// Newton's stop: the largest entry of the projected gradient in the scaled variables.
/// PANOC's own criterion then certifies the point.
pub const TOL: f64 = 1e-6;

/// Above this many variables the dense Hessian costs more than it saves: PANOC alone.
pub const MAX_VARS: usize = 256;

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
            return ws.evaluate(p, &self.u, CostEval::Smooth, None);
        }
        let j = ws.evaluate(p, &self.u, CostEval::Smooth, Some(&mut self.g));
        for i in 0..z.len() {
            self.g[i] *= scale[i];
        }
        j
    }

    /// Newton steps from z (in the box [−1, 1]ⁿ) until the projected gradient's largest
    /// entry is at most [`TOL`], `max_iter` steps, `until`, or a stall. z is left at the
    /// best point. Returns the number of Newton steps taken.
    pub fn run(
        &mut self,
        ws: &mut Workspace,
        p: &NboProblem,
        scale: &[f64],
        z: &mut [f64],
        max_iter: usize,
        until: Option<Instant>,
    ) -> usize {
        let n = z.len();
        let nu = p.uavs.len();
        let nm = n / nu.max(1);
        self.hess.resize(n * n, 0.0);
        self.coupled.resize(nu * nu, false);
        for v in [&mut self.g, &mut self.u, &mut self.d, &mut self.trial] {
            v.resize(n, 0.0);
        }
        self.free.resize(n, false);
        self.group.resize(nu, 0);
        self.mu = 0.0;
        let mut j = self.eval(ws, p, scale, z, true);
        let mut iterations = 0;
        while iterations < max_iter {
            if !j.is_finite() || until.is_some_and(|t| Instant::now() >= t) {
                return iterations;
            }
            let pg = (0..n).map(|i| (z[i] - (z[i] - self.g[i]).clamp(-1.0, 1.0)).abs()).fold(0.0, f64::max);
            if pg <= TOL {
                return iterations;
            }
            if !ws.hessian(p, &self.u, &mut self.hess, &mut self.coupled) {
                return iterations;
            }
            // The Hessian stays in u; entries are scaled into z (H_z = D H D) as they are read.
            iterations += 1;
            // The ε-active set: at (or within ε of) a bound, pushed outwards.
            let eps = pg.min(1e-3);
            for i in 0..n {
                let pushed_out = (z[i] <= -1.0 + eps && self.g[i] > 0.0) || (z[i] >= 1.0 - eps && self.g[i] < 0.0);
                let inert = self.g[i] == 0.0 && self.hess[i * n + i] == 0.0;
                self.free[i] = !pushed_out && !inert;
                self.d[i] = match (pushed_out, self.g[i] > 0.0) {
                    (true, true) => -1.0 - z[i],
                    (true, false) => 1.0 - z[i],
                    (false, _) => 0.0,
                };
            }
            // Coupled groups of UAVs (union by a collision term), each solved on its own.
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
            // A free variable at a bound whose step points out of the box would be clipped
            // by the projection, and the projected step might then not descend: fix it at
            // its bound and take the step again (a few rounds at most).
            for _ in 0..4 {
                if !self.newton_step(n, nu, nm, scale) {
                    return iterations;
                }
                let mut refixed = false;
                for i in 0..n {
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
            // Projected backtracking on the Armijo condition; if the Newton step does not
            // descend, the projected gradient scaled by the Hessian's diagonal does.
            let mut accepted = self.line_search(ws, p, scale, z, j);
            if accepted.is_none() {
                for i in 0..n {
                    self.d[i] = -self.g[i] / (self.hess[i * n + i] * scale[i] * scale[i]).abs().max(1e-3);
                }
                accepted = self.line_search(ws, p, scale, z, j);
            }
            let Some(jt) = accepted else { return iterations };
            let moved = (0..n).map(|i| (self.trial[i] - z[i]).abs()).fold(0.0, f64::max);
            z.copy_from_slice(&self.trial);
            j = self.eval(ws, p, scale, z, true);
            debug_assert!((j - jt).abs() <= 1e-9 * j.abs().max(1.0));
            if moved <= 1e-14 {
                return iterations;
            }
        }
        iterations
    }

    /// The Newton step of every coupled group's free variables.
    fn newton_step(&mut self, n: usize, nu: usize, nm: usize, scale: &[f64]) -> bool {
        for r in 0..nu {
            if root(&mut self.group, r) != r {
                continue;
            }
            self.idx.clear();
            for m in 0..nu {
                if root(&mut self.group, m) == r {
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
            if jt <= j + 1e-4 * dec {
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
