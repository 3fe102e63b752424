//! The NBO cost J, its smoothed search surrogate and the surrogate's analytic gradient.
//!
//! The gradient is reverse mode by hand: a forward pass stores the nominal trajectory,
//! the position terms give ∂J/∂pos_m(k), and one adjoint sweep per UAV through the
//! kinematics turns those into ∂J/∂(f, φ). For tracking, a reverse sweep through the
//! Kalman covariance recursion first adds the tr(P) terms to ∂J/∂pos.
//!
//! Surrogate (search only): ‖·‖ becomes √(‖·‖² + ε²) with ε = 1 mm, and the collision
//! indicator fades out with a smoothstep over [d_coll, d_coll + smoothing] instead of
//! jumping, so the surrogate equals J wherever d < d_coll and errs on the safe side.

use nalgebra::{Matrix2, SMatrix, SVector};

use super::{NboProblem, Objective, TrackingObjective};
use crate::kinematics::{Control, UavState};

const GOAL_EPS: f64 = 1e-3;
const MIN_DIST: f64 = 1e-3;
/// Half-width (m/s) over which the surrogate rounds the speed clamp's corners (ours).
const SPEED_EPS: f64 = 0.05;

/// The speed after a step, v_raw clamped into [v_min, v_max], and its first and second
/// derivatives in v_raw. With `round`, each corner becomes a parabola over ±SPEED_EPS, so
/// that the gradient is continuous: the hard clamp's kink stalled Newton (and PANOC) on
/// plans that brake to v_min or climb to v_max.
#[inline]
fn speed(v_raw: f64, lo: f64, hi: f64, round: bool) -> (f64, f64, f64) {
    if !round || hi - lo < 4.0 * SPEED_EPS {
        let inside = v_raw >= lo && v_raw <= hi;
        return (v_raw.clamp(lo, hi), if inside { 1.0 } else { 0.0 }, 0.0);
    }
    let e = SPEED_EPS;
    if v_raw <= lo - e {
        (lo, 0.0, 0.0)
    } else if v_raw < lo + e {
        let t = v_raw - lo + e;
        (lo + t * t / (4.0 * e), t / (2.0 * e), 1.0 / (2.0 * e))
    } else if v_raw <= hi - e {
        (v_raw, 1.0, 0.0)
    } else if v_raw < hi + e {
        let t = v_raw - hi + e;
        (v_raw - t * t / (4.0 * e), 1.0 - t / (2.0 * e), -1.0 / (2.0 * e))
    } else {
        (hi, 0.0, 0.0)
    }
}

/// Buffers for one problem size, allocated once and reused across evaluations.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    states: Vec<UavState>,
    /// Per UAV and step: (sin θ, cos θ, tan φ), reused by the adjoint sweep.
    trig: Vec<[f64; 3]>,
    /// Per UAV and step: the speed clamp's first and second derivatives.
    dspeed: Vec<[f64; 2]>,
    dpos: Vec<[f64; 2]>,
    /// ∂J/∂z of UAV m at step k (3D).
    dposz: Vec<f64>,
    /// λ = ∂J/∂(x, y, v, θ) of UAV m at step k, from the last gradient (for the Hessian).
    lam: Vec<[f64; 4]>,
    /// ∂s_m(k)/∂u_m: per UAV and step, 4 rows (x, y, v, θ) of 2H columns (UAV m's controls).
    sens: Vec<f64>,
    /// The decision vector the stored trajectory belongs to: PANOC asks for the cost and
    /// then the gradient at the same point, and the second call reuses the forward pass.
    last_u: Vec<f64>,
    last_kin: Option<crate::kinematics::UavParams>,
    last_wind: [f64; 2],
    /// The stored trajectory's [`Eval::bank_as_tan`] and whether it rounded the speed clamp.
    last_bank_as_tan: bool,
    last_round: bool,
    /// With [`Eval::keep_covariances`], a tracking evaluation's nominal P(k), column-major,
    /// track by track and k = 1..H within a track.
    pub covariances: Vec<Vec<f64>>,
    /// With [`Eval::keep_parts`], J split into its terms: UAV m's goal distances at
    /// `parts[m]`, and the collision terms of the pair a < b at `parts[|U| + a·|U| + b]`.
    pub parts: Vec<f64>,
    /// Per UAV: whether the last forward pass kept its trajectory.
    kept: Vec<bool>,
}

/// Which cost to evaluate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CostEval {
    /// The thesis's J, exactly: what is reported and compared.
    Exact,
    /// The smoothed surrogate the solver descends.
    Smooth,
}

/// How to evaluate: the cost, and the options of this one call. A bare [`CostEval`] is
/// the options' defaults (the bank as φ, the hard speed clamp, nothing kept).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Eval {
    pub cost: CostEval,
    /// The odd entries of u are tan φ rather than φ. The solver searches over tan φ (the
    /// box |φ| ≤ φ_max is |tan φ| ≤ tan φ_max, since tan is monotonic there), which
    /// spares one tan() per UAV and step in every evaluation.
    pub bank_as_tan: bool,
    /// The surrogate (not the exact J) rounds the speed clamp's corners (see `speed`): the
    /// Newton steps' surrogate, which needs a continuous gradient.
    pub round_speed: bool,
    /// Keep a tracking evaluation's nominal covariances in [`Workspace::covariances`].
    pub keep_covariances: bool,
    /// Keep J's terms in [`Workspace::parts`] (the Newton steps' per-group line search).
    pub keep_parts: bool,
}

impl From<CostEval> for Eval {
    fn from(cost: CostEval) -> Eval {
        Eval { cost, bank_as_tan: false, round_speed: false, keep_covariances: false, keep_parts: false }
    }
}

impl Eval {
    /// The surrogate over tan φ, as the solver searches it; `round` rounds the speed clamp.
    pub fn search(round: bool) -> Eval {
        Eval { bank_as_tan: true, round_speed: round, ..CostEval::Smooth.into() }
    }
}

/// What one evaluation pass computes beside J.
#[derive(Clone, Copy)]
struct Pass {
    cost: CostEval,
    /// Split J into `Workspace::parts`.
    parts: bool,
    /// Accumulate ∂J/∂pos for the gradient.
    want_grad: bool,
}

#[inline]
fn control(u: &[f64], m: usize, k: usize, h: usize) -> Control {
    let i = (m * h + k) * 2;
    Control { climb: 0.0, f: u[i], phi: u[i + 1] }
}

/// The inverse of a symmetric positive-definite matrix by its Cholesky factor,
/// symmetrised; None when it is not positive definite.
fn sym_inverse<const D: usize>(m: &SMatrix<f64, D, D>) -> Option<SMatrix<f64, D, D>> {
    let i = m.cholesky()?.inverse();
    Some((i + i.transpose()) * 0.5)
}

/// Collision term c(d) and its derivative.
#[inline]
fn collision(d: f64, d_coll: f64, width: f64, eval: CostEval) -> (f64, f64) {
    let de = d.max(MIN_DIST);
    let dinv_grad = if d > MIN_DIST { -1.0 / (de * de) } else { 0.0 };
    match eval {
        CostEval::Exact => {
            if d < d_coll {
                (1.0 / de, dinv_grad)
            } else {
                (0.0, 0.0)
            }
        }
        CostEval::Smooth => {
            if d <= d_coll {
                (1.0 / de, dinv_grad)
            } else if width > 0.0 && d < d_coll + width {
                let t = (d - d_coll) / width;
                let s = 1.0 - t * t * (3.0 - 2.0 * t);
                let ds = -6.0 * t * (1.0 - t) / width;
                (s / de, s * dinv_grad + ds / de)
            } else {
                (0.0, 0.0)
            }
        }
    }
}

impl Workspace {
    fn forward(&mut self, p: &NboProblem, u: &[f64], eval: Eval) {
        let round = eval.cost == CostEval::Smooth && eval.round_speed;
        let h = p.weights.horizon;
        let nu = p.uavs.len();
        let same_start = self.states.len() == nu * (h + 1)
            && self.last_kin == Some(p.kin)
            && self.last_wind == p.env.wind
            && p.uavs.iter().enumerate().all(|(m, s)| self.states[m * (h + 1)] == *s);
        // A UAV whose controls did not change keeps its stored trajectory (the Newton steps
        // move one group of UAVs at a time).
        let same = same_start
            && self.last_u.len() == u.len()
            && self.last_bank_as_tan == eval.bank_as_tan
            && self.last_round == round;
        if same && self.last_u == u {
            return;
        }
        let three_d = p.kin.three_d();
        let climbs = |m: usize| if three_d { p.climb_index(m, 0)..p.climb_index(m, 0) + h } else { 0..0 };
        let keep = |m: usize| {
            same && u[m * 2 * h..(m + 1) * 2 * h] == self.last_u[m * 2 * h..(m + 1) * 2 * h]
                && u[climbs(m)] == self.last_u[climbs(m)]
        };
        let mut kept = std::mem::take(&mut self.kept);
        kept.clear();
        kept.extend((0..nu).map(keep));
        self.last_bank_as_tan = eval.bank_as_tan;
        self.last_round = round;
        self.last_kin = Some(p.kin);
        self.last_wind = p.env.wind;
        self.last_u.clear();
        self.last_u.extend_from_slice(u);
        self.states.resize(nu * (h + 1), UavState::default());
        self.trig.resize(nu * h, [0.0; 3]);
        self.dspeed.resize(nu * h, [0.0; 2]);
        let kin = &p.kin;
        for (m, s0) in p.uavs.iter().enumerate().filter(|&(m, _)| !kept[m]) {
            let base = m * (h + 1);
            self.states[base] = *s0;
            for k in 0..h {
                // step() written out, keeping the trigonometry for the adjoint.
                let s = self.states[base + k];
                let c = control(u, m, k, h);
                let (sin, cos) = s.heading.sin_cos();
                let tan = if eval.bank_as_tan { c.phi } else { c.phi.tan() };
                self.trig[m * h + k] = [sin, cos, tan];
                let (v, dv, ddv) = speed(s.v + c.f * kin.dt, kin.v_min, kin.v_max, round);
                self.dspeed[m * h + k] = [dv, ddv];
                self.states[base + k + 1] = UavState {
                    z: if three_d { s.z + u[p.climb_index(m, k)] * kin.dt } else { s.z },
                    x: s.x + s.v * kin.dt * cos + p.env.wind[0] * kin.dt,
                    y: s.y + s.v * kin.dt * sin + p.env.wind[1] * kin.dt,
                    v,
                    heading: s.heading + kin.g * kin.dt * tan / s.v.max(kin.v_turn_min),
                };
            }
        }
        self.kept = kept;
    }

    #[inline]
    fn state(&self, m: usize, k: usize, h: usize) -> &UavState {
        &self.states[m * (h + 1) + k]
    }

    /// UAV m's nominal state after k controls, from the last evaluation.
    pub fn nominal(&self, m: usize, k: usize, h: usize) -> UavState {
        *self.state(m, k, h)
    }

    /// J (or the surrogate) at u. With `grad`, also its gradient (surrogate only).
    pub fn evaluate(&mut self, p: &NboProblem, u: &[f64], eval: impl Into<Eval>, grad: Option<&mut [f64]>) -> f64 {
        let opts: Eval = eval.into();
        let eval = opts.cost;
        let h = p.weights.horizon;
        let nu = p.uavs.len();
        let w = &p.weights;
        self.forward(p, u, opts);
        let want_grad = grad.is_some();
        if want_grad {
            self.dpos.clear();
            self.dpos.resize(nu * (h + 1), [0.0; 2]);
            self.dposz.clear();
            self.dposz.resize(nu * (h + 1), 0.0);
        }
        let parts = opts.keep_parts;
        if parts {
            self.parts.clear();
            self.parts.resize(nu * (nu + 1), 0.0);
        }
        // Beyond this distance the collision term and its slope are exactly zero.
        let reach = w.d_coll + if eval == CostEval::Smooth { w.smoothing.max(0.0) } else { 0.0 };
        let mut j = 0.0;
        let pass = Pass { cost: eval, parts, want_grad };
        for k in 1..=h {
            match &p.objective {
                Objective::Formation { goals } => self.goal_terms(goals, k, h, w.w1, pass, &mut j),
                // Its term is the covariance recursion over every step at once (below).
                Objective::Tracking(_) => {}
            }
            if w.w2 != 0.0 {
                self.collision_terms(p, k, reach, pass, &mut j);
            }
            if obstacle_term(p) {
                self.obstacle_terms(p, k, pass, &mut j);
            }
        }
        match &p.objective {
            Objective::Tracking(t) => j += self.tracking(p, t, want_grad, opts.keep_covariances),
            Objective::Formation { .. } => {}
        }
        if let Some(g) = grad {
            self.backward(p, g);
        }
        j
    }

    /// The goal terms of step k: w1·‖pos_m(k) − goal_m‖ of every UAV, added to `j` one by
    /// one (the order of the sum is the bits of J).
    fn goal_terms(&mut self, goals: &[[f64; 3]], k: usize, h: usize, w1: f64, pass: Pass, j: &mut f64) {
        let Pass { cost: eval, parts, want_grad } = pass;
        for (m, g) in goals.iter().enumerate() {
            let s = self.state(m, k, h);
            let (dx, dy, dz) = (s.x - g[0], s.y - g[1], s.z - g[2]);
            // dz is 0 in 2D, and adding its square then changes no bit
            let d2 = dx * dx + dy * dy + dz * dz;
            match eval {
                CostEval::Exact => {
                    let term = w1 * d2.sqrt();
                    *j += term;
                    if parts {
                        self.parts[m] += term;
                    }
                }
                CostEval::Smooth => {
                    let r = (d2 + GOAL_EPS * GOAL_EPS).sqrt();
                    *j += w1 * r;
                    if parts {
                        self.parts[m] += w1 * r;
                    }
                    if want_grad {
                        let dp = &mut self.dpos[m * (h + 1) + k];
                        dp[0] += w1 * dx / r;
                        dp[1] += w1 * dy / r;
                        self.dposz[m * (h + 1) + k] += w1 * dz / r;
                    }
                }
            }
        }
    }

    /// The collision terms of step k: w2·c(d_ab) of every pair within `reach`, added to `j`.
    fn collision_terms(&mut self, p: &NboProblem, k: usize, reach: f64, pass: Pass, j: &mut f64) {
        let Pass { cost: eval, parts, want_grad } = pass;
        let (h, nu, w) = (p.weights.horizon, p.uavs.len(), &p.weights);
        for a in 0..nu {
            for b in a + 1..nu {
                let sa = *self.state(a, k, h);
                let sb = *self.state(b, k, h);
                let (dx, dy, dz) = (sa.x - sb.x, sa.y - sb.y, sa.z - sb.z);
                let d2 = dx * dx + dy * dy + dz * dz;
                if beyond(d2, reach) {
                    continue; // c = c' = 0
                }
                let d = d2.sqrt();
                let (c, dc) = collision(d, w.d_coll, w.smoothing, eval);
                *j += w.w2 * c;
                if parts && c != 0.0 {
                    self.parts[nu + a * nu + b] += w.w2 * c;
                }
                if want_grad && dc != 0.0 && d > MIN_DIST {
                    let gx = w.w2 * dc * dx / d;
                    let gy = w.w2 * dc * dy / d;
                    self.dpos[a * (h + 1) + k][0] += gx;
                    self.dpos[a * (h + 1) + k][1] += gy;
                    self.dpos[b * (h + 1) + k][0] -= gx;
                    self.dpos[b * (h + 1) + k][1] -= gy;
                    if dz != 0.0 {
                        let gz = w.w2 * dc * dz / d;
                        self.dposz[a * (h + 1) + k] += gz;
                        self.dposz[b * (h + 1) + k] -= gz;
                    }
                }
            }
        }
    }

    /// The obstacle terms of step k: w_obs·ρ(sd_o(pos_m(k))) of every UAV m and obstacle o,
    /// ρ(s) = (d_obs − s)²/d_obs for s < d_obs (ours; once differentiable, so the exact J
    /// and the surrogate share it), added to `j` and to UAV m's part.
    fn obstacle_terms(&mut self, p: &NboProblem, k: usize, pass: Pass, j: &mut f64) {
        let (h, w) = (p.weights.horizon, &p.weights);
        for m in 0..p.uavs.len() {
            let pos = self.state(m, k, h).pos();
            for o in p.env.obstacles.iter() {
                let (sd, g, _) = o.distance_derivatives(pos);
                if sd >= w.d_obs {
                    continue;
                }
                let gap = w.d_obs - sd;
                let term = w.w_obs * gap * gap / w.d_obs;
                *j += term;
                if pass.parts {
                    self.parts[m] += term;
                }
                if pass.want_grad {
                    let c = -2.0 * w.w_obs * gap / w.d_obs;
                    let dp = &mut self.dpos[m * (h + 1) + k];
                    dp[0] += c * g[0];
                    dp[1] += c * g[1];
                }
            }
        }
    }

    /// Σ_k w1·Σ_t tr P_t(k), and with `want_grad` its ∂/∂pos added to dpos.
    fn tracking(&mut self, p: &NboProblem, t: &TrackingObjective, want_grad: bool, keep: bool) -> f64 {
        // Fixed-size matrices: the recursion runs hundreds of times per solve, and heap
        // matrices made it allocation-bound.
        match t.model.dim() {
            4 => self.tracking_fixed::<4>(p, t, want_grad, keep),
            6 => self.tracking_fixed::<6>(p, t, want_grad, keep),
            d => unreachable!("target models have 4 or 6 states, not {d}"),
        }
    }

    fn tracking_fixed<const D: usize>(
        &mut self,
        p: &NboProblem,
        t: &TrackingObjective,
        want_grad: bool,
        keep: bool,
    ) -> f64 {
        type M<const D: usize> = SMatrix<f64, D, D>;
        let inv = sym_inverse::<D>;
        let h = p.weights.horizon;
        let w1 = p.weights.w1;
        let f = M::<D>::from_column_slice(t.model.f.as_slice());
        let ft = f.transpose();
        let q = M::<D>::from_column_slice(t.model.q_mat.as_slice());
        let mut j = 0.0;
        self.covariances.clear();
        for track in &t.tracks {
            let (prior, observers) = (&track.prior, &track.observers);
            if prior.x.len() != D || prior.p.nrows() != D || observers.iter().any(|&m| m >= p.uavs.len()) {
                return f64::INFINITY;
            }
            // Forward: nominal target mean, and per step Pp⁻¹, P and each observer's R⁻¹.
            let mut xt = SVector::<f64, D>::from_column_slice(prior.x.as_slice());
            let mut pk = M::<D>::from_column_slice(prior.p.as_slice());
            let mut tape: Vec<(M<D>, M<D>)> = Vec::with_capacity(h);
            let mut obs: Vec<(usize, [f64; 2], Matrix2<f64>)> = Vec::with_capacity(h * observers.len());
            for k in 1..=h {
                xt = f * xt;
                let pp = f * pk * ft + q;
                let Some(pp_inv) = inv(&pp) else { return f64::INFINITY };
                let mut yy = pp_inv;
                for &m in observers {
                    let s = self.state(m, k, h);
                    let rel = [xt[0] - s.x, xt[1] - s.y];
                    let r = t.noise.r_rel(rel[0], rel[1]);
                    let s_inv = r.try_inverse().unwrap_or_else(Matrix2::zeros);
                    for a in 0..2 {
                        for b in 0..2 {
                            yy[(a, b)] += s_inv[(a, b)];
                        }
                    }
                    obs.push((m, rel, s_inv));
                }
                let Some(pn) = inv(&yy) else { return f64::INFINITY };
                pk = pn;
                if keep {
                    self.covariances.push(pk.as_slice().to_vec());
                }
                j += w1 * pk.trace();
                tape.push((pp_inv, pk));
            }
            if !want_grad {
                continue;
            }
            // Reverse: Ḡ_k = ∂J/∂P_k; Ȳ = −P Ḡ P; R̄ = −R⁻¹ (H Ȳ Hᵀ) R⁻¹; P̄p = −Pp⁻¹ Ȳ Pp⁻¹;
            // Ḡ_{k−1} = w1 I + Fᵀ P̄p F.
            let mut gbar = M::<D>::identity() * w1;
            let no = observers.len();
            for k in (1..=h).rev() {
                let (pp_inv, pk) = &tape[k - 1];
                let ybar = -(pk * gbar * pk);
                for (m, rel, s_inv) in &obs[(k - 1) * no..k * no] {
                    let sbar = Matrix2::new(ybar[(0, 0)], ybar[(0, 1)], ybar[(1, 0)], ybar[(1, 1)]);
                    let rbar = -(s_inv * sbar * s_inv);
                    let (ddx, ddy) = t.noise.r_rel_grad(rel[0], rel[1]);
                    // rel = target − uav, so ∂/∂uav = −∂/∂rel.
                    let dp = &mut self.dpos[m * (h + 1) + k];
                    dp[0] -= rbar.component_mul(&ddx).sum();
                    dp[1] -= rbar.component_mul(&ddy).sum();
                }
                let ppbar = -(pp_inv * ybar * pp_inv);
                gbar = ft * ppbar * f;
                if k > 1 {
                    gbar += M::<D>::identity() * w1;
                }
            }
        }
        j
    }

    /// Adjoint sweep through the kinematics: dpos → ∂J/∂u.
    fn backward(&mut self, p: &NboProblem, g: &mut [f64]) {
        let h = p.weights.horizon;
        let kin = &p.kin;
        let dt = kin.dt;
        self.lam.resize(p.uavs.len() * (h + 1), [0.0; 4]);
        for m in 0..p.uavs.len() {
            // λ = ∂J/∂(x, y, v, θ) at step k.
            let (mut lx, mut ly, mut lv, mut lth) = (0.0, 0.0, 0.0, 0.0);
            for k in (1..=h).rev() {
                let dp = self.dpos[m * (h + 1) + k];
                lx += dp[0];
                ly += dp[1];
                self.lam[m * (h + 1) + k] = [lx, ly, lv, lth];
                let s = self.state(m, k - 1, h);
                let [sin, cos, tan] = self.trig[m * h + k - 1];
                let [dv, _] = self.dspeed[m * h + k - 1];
                let turning = s.v > kin.v_turn_min;
                let vt = s.v.max(kin.v_turn_min);
                let gi = (m * h + k - 1) * 2;
                g[gi] = lv * dv * dt;
                let dtan = if self.last_bank_as_tan { 1.0 } else { 1.0 + tan * tan };
                g[gi + 1] = lth * kin.g * dt * dtan / vt;
                let nlv = lx * dt * cos
                    + ly * dt * sin
                    + lv * dv
                    + if turning { -lth * kin.g * dt * tan / (s.v * s.v) } else { 0.0 };
                let nlth = -lx * s.v * dt * sin + ly * s.v * dt * cos + lth;
                lv = nlv;
                lth = nlth;
            }
            // z(k) = z(0) + dt·Σ_{i<k} c_i: ∂J/∂c_{k−1} = dt·Σ_{j≥k} ∂J/∂z(j).
            if p.kin.three_d() {
                let mut lz = 0.0;
                for k in (1..=h).rev() {
                    lz += self.dposz[m * (h + 1) + k];
                    g[p.climb_index(m, k - 1)] = lz * dt;
                }
            }
        }
    }
}

/// The smoothed formation cost's Hessian, for the Newton steps (see [`Workspace::hessian`]).
impl Workspace {
    /// The surrogate's exact Hessian at the u of the last `evaluate(.., Smooth, Some(grad))`,
    /// for a formation objective with the bank searched as tan φ: dense, row-major, n × n
    /// with n = 2·H·|U|, written into `hess` in the rows of the UAVs m with `active[m]` (the
    /// other rows are left as they were). `coupled` is [`Workspace::coupling`]'s answer at
    /// the same point: only those pairs have collision terms, so the others are skipped.
    ///
    /// Forward sensitivities S_k = ∂s(k)/∂u of each UAV's state give the position terms
    /// Σ_k S_kᵀ ∇²φ_k S_k; the kinematics' own curvature enters through the adjoint λ of the
    /// gradient's sweep: Σ_k λ_{k+1}ᵀ ∇²Φ(s_k, u_k)[S, S]. Returns false (and leaves `hess`
    /// undefined) for a tracking objective or with the bank as φ.
    pub fn hessian(&mut self, p: &NboProblem, u: &[f64], hess: &mut [f64], active: &[bool], coupled: &[bool]) -> bool {
        let goals = match &p.objective {
            // Not written in 3D: PANOC solves it alone.
            _ if p.kin.three_d() => return false,
            Objective::Formation { goals } => goals,
            // Through the Kalman recursion: not written; PANOC solves tracking alone.
            Objective::Tracking(_) => return false,
        };
        let h = p.weights.horizon;
        let nu = p.uavs.len();
        let n = 2 * h * nu;
        let nm = 2 * h;
        if !self.last_bank_as_tan
            || self.last_u != u
            || self.lam.len() != nu * (h + 1)
            || hess.len() != n * n
            || active.len() != nu
            || coupled.len() != nu * nu
        {
            return false;
        }
        for m in (0..nu).filter(|&m| active[m]) {
            hess[m * nm * n..(m + 1) * nm * n].fill(0.0);
        }
        self.sensitivities(p, hess, active);
        self.position_terms(p, goals, hess, active, coupled);
        true
    }

    /// The Hessian's first stage: every UAV's forward sensitivities S_k = ∂s(k)/∂u into
    /// `sens` (an active UAV's collision blocks read its partner's), and in the active rows
    /// the kinematics' own curvature Σ_k λ_{k+1}ᵀ ∇²Φ(s_k, u_k)[S, S].
    fn sensitivities(&mut self, p: &NboProblem, hess: &mut [f64], active: &[bool]) {
        let (h, nu) = (p.weights.horizon, p.uavs.len());
        let (n, nm) = (2 * h * nu, 2 * h);
        let kin = &p.kin;
        let dt = kin.dt;
        // Forward sensitivities, and the kinematics' curvature at each transition.
        let row = 4 * nm;
        self.sens.clear();
        self.sens.resize(nu * (h + 1) * row, 0.0);
        // Every UAV's sensitivities (an active UAV's collision blocks read its partner's);
        // the curvature only in active rows.
        for m in 0..nu {
            let off = m * nm;
            for k in 0..h {
                let s = self.states[m * (h + 1) + k];
                let [sin, cos, tan] = self.trig[m * h + k];
                let [dv, ddv] = self.dspeed[m * h + k];
                let turning = s.v > kin.v_turn_min;
                let vt = s.v.max(kin.v_turn_min);
                let cols = 2 * k; // s_k depends on u_0 .. u_{k−1}
                let base = (m * (h + 1) + k) * row;
                let (cur, next) = self.sens[base..base + 2 * row].split_at_mut(row);
                let (sx, rest) = cur.split_at(nm);
                let (sy, rest) = rest.split_at(nm);
                let (sv, sth) = rest.split_at(nm);
                let dth_dv = if turning { -kin.g * dt * tan / (s.v * s.v) } else { 0.0 };
                for j in 0..cols {
                    next[j] = sx[j] + dt * cos * sv[j] - dt * s.v * sin * sth[j];
                    next[nm + j] = sy[j] + dt * sin * sv[j] + dt * s.v * cos * sth[j];
                    next[2 * nm + j] = dv * sv[j];
                    next[3 * nm + j] = sth[j] + dth_dv * sv[j];
                }
                next[2 * nm + cols] = dv * dt;
                next[3 * nm + cols + 1] = kin.g * dt / vt;
                if !active[m] {
                    continue;
                }
                // λ_{k+1}ᵀ ∇²Φ: x⁺ and y⁺ curve in (v, θ); θ⁺ in (v, v) and (v, tan φ);
                // v⁺ in (v_raw, v_raw) at the clamp's rounded corners.
                let [lx, ly, lv, lth] = self.lam[m * (h + 1) + k + 1];
                let cvr = lv * ddv;
                if cvr != 0.0 {
                    // ∂v_raw/∂u = Sv + dt·e_f(k)
                    let wv = |i: usize| if i < cols { sv[i] } else { dt };
                    for i in 0..=cols {
                        let r = (off + i) * n + off;
                        for j in 0..=cols {
                            hess[r + j] += cvr * wv(i) * wv(j);
                        }
                    }
                }
                let a = dt * (ly * cos - lx * sin);
                let b = -dt * s.v * (lx * cos + ly * sin);
                let (cvv, cvt) = if turning {
                    (lth * 2.0 * kin.g * dt * tan / (s.v * s.v * s.v), -lth * kin.g * dt / (s.v * s.v))
                } else {
                    (0.0, 0.0)
                };
                for i in 0..cols {
                    let (svi, sthi) = (sv[i], sth[i]);
                    let r = (off + i) * n + off;
                    for ((hj, &tj), &vj) in hess[r..r + cols].iter_mut().zip(&sth[..cols]).zip(&sv[..cols]) {
                        *hj += a * (svi * tj + sthi * vj) + b * sthi * tj + cvv * svi * vj;
                    }
                }
                if cvt != 0.0 {
                    let t = off + cols + 1;
                    for i in 0..cols {
                        hess[(off + i) * n + t] += cvt * sv[i];
                        hess[t * n + off + i] += cvt * sv[i];
                    }
                }
            }
        }
    }

    /// The Hessian's second stage: the position terms Σ_k S_kᵀ ∇²φ_k S_k, the goal distance
    /// per active UAV and the collision term per coupled pair.
    fn position_terms(&self, p: &NboProblem, goals: &[[f64; 3]], hess: &mut [f64], active: &[bool], coupled: &[bool]) {
        let (h, nu) = (p.weights.horizon, p.uavs.len());
        let (n, nm) = (2 * h * nu, 2 * h);
        let w = &p.weights;
        let row = 4 * nm;
        // Position terms: the goal distance per UAV, the collision term per pair.
        let pos = |m: usize, k: usize| {
            let base = (m * (h + 1) + k) * row;
            (base, base + nm)
        };
        for k in 1..=h {
            let cols = 2 * k;
            for (m, g) in goals.iter().enumerate().filter(|&(m, _)| active[m]) {
                let st = self.states[m * (h + 1) + k];
                let (dx, dy) = (st.x - g[0], st.y - g[1]);
                let r2 = dx * dx + dy * dy + GOAL_EPS * GOAL_EPS;
                let r = r2.sqrt();
                let q = [
                    [(r2 - dx * dx) / (r2 * r), -dx * dy / (r2 * r)],
                    [-dx * dy / (r2 * r), (r2 - dy * dy) / (r2 * r)],
                ];
                let q = q.map(|row| row.map(|v| v * w.w1));
                let (bx, by) = pos(m, k);
                let off = m * nm;
                add_block(
                    hess,
                    n,
                    off,
                    off,
                    &self.sens[bx..bx + cols],
                    &self.sens[by..by + cols],
                    &self.sens[bx..bx + cols],
                    &self.sens[by..by + cols],
                    q,
                );
            }
            if obstacle_term(p) {
                for m in (0..nu).filter(|&m| active[m]) {
                    let at = self.states[m * (h + 1) + k].pos();
                    for o in p.env.obstacles.iter() {
                        let (sd, g, hs) = o.distance_derivatives(at);
                        if sd >= w.d_obs {
                            continue;
                        }
                        // ρ''·∇sd∇sdᵀ + ρ'·∇²sd
                        let (d1, d2) = (-2.0 * w.w_obs * (w.d_obs - sd) / w.d_obs, 2.0 * w.w_obs / w.d_obs);
                        let q = [
                            [d2 * g[0] * g[0] + d1 * hs[0][0], d2 * g[0] * g[1] + d1 * hs[0][1]],
                            [d2 * g[1] * g[0] + d1 * hs[1][0], d2 * g[1] * g[1] + d1 * hs[1][1]],
                        ];
                        let (bx, by) = pos(m, k);
                        let off = m * nm;
                        let (sx, sy) = (&self.sens[bx..bx + cols], &self.sens[by..by + cols]);
                        add_block(hess, n, off, off, sx, sy, sx, sy, q);
                    }
                }
            }
            if w.w2 == 0.0 {
                continue;
            }
            for a in 0..nu {
                for b in (a + 1..nu).filter(|&b| coupled[a * nu + b] && (active[a] || active[b])) {
                    let (sa, sb) = (self.states[a * (h + 1) + k], self.states[b * (h + 1) + k]);
                    let Some(d) = curving(&sa, &sb, w) else { continue };
                    let (dx, dy) = (sa.x - sb.x, sa.y - sb.y);
                    let (_, c1) = collision(d, w.d_coll, w.smoothing, CostEval::Smooth);
                    let c2 = collision_second(d, w.d_coll, w.smoothing);
                    let (ex, ey) = (dx / d, dy / d);
                    let (t1, t2) = (w.w2 * c2, w.w2 * c1 / d);
                    let q = [
                        [t1 * ex * ex + t2 * (1.0 - ex * ex), (t1 - t2) * ex * ey],
                        [(t1 - t2) * ex * ey, t1 * ey * ey + t2 * (1.0 - ey * ey)],
                    ];
                    let neg = q.map(|row| row.map(|v| -v));
                    let ((ax, ay), (bx, by)) = (pos(a, k), pos(b, k));
                    let (pax, pay) = (&self.sens[ax..ax + cols], &self.sens[ay..ay + cols]);
                    let (pbx, pby) = (&self.sens[bx..bx + cols], &self.sens[by..by + cols]);
                    let (oa, ob) = (a * nm, b * nm);
                    if active[a] {
                        add_block(hess, n, oa, oa, pax, pay, pax, pay, q);
                        add_block(hess, n, oa, ob, pax, pay, pbx, pby, neg);
                    }
                    if active[b] {
                        add_block(hess, n, ob, ob, pbx, pby, pbx, pby, q);
                        add_block(hess, n, ob, oa, pbx, pby, pax, pay, neg);
                    }
                }
            }
        }
    }

    /// Sets `coupled[a·|U| + b]` (and `[b·|U| + a]`) where the last evaluation's plan brings
    /// UAVs a and b within the collision term's curvature at some step: where their block of
    /// the Hessian is not zero. Clears the rest.
    pub fn coupling(&self, p: &NboProblem, coupled: &mut [bool]) {
        let (h, nu) = (p.weights.horizon, p.uavs.len());
        coupled.fill(false);
        if p.weights.w2 == 0.0 || self.states.len() != nu * (h + 1) || coupled.len() != nu * nu {
            return;
        }
        for a in 0..nu {
            for b in a + 1..nu {
                let near = (1..=h).any(|k| {
                    curving(&self.states[a * (h + 1) + k], &self.states[b * (h + 1) + k], &p.weights).is_some()
                });
                coupled[a * nu + b] = near;
                coupled[b * nu + a] = near;
            }
        }
    }
}

/// Whether the problem has obstacle terms: obstacles, and a weight and reach above 0.
#[inline]
fn obstacle_term(p: &NboProblem) -> bool {
    !p.env.obstacles.is_empty() && p.weights.w_obs != 0.0 && p.weights.d_obs > 0.0
}

/// The distance of two UAVs where the smoothed collision term curves (between MIN_DIST and
/// d_coll + smoothing), else None: the one test of [`Workspace::hessian`] and
/// [`Workspace::coupling`], and of the solver's coupled groups.
#[inline]
pub(super) fn curving(sa: &UavState, sb: &UavState, w: &super::NboWeights) -> Option<f64> {
    let (dx, dy, dz) = (sa.x - sb.x, sa.y - sb.y, sa.z - sb.z);
    let (d2, reach) = (dx * dx + dy * dy + dz * dz, w.d_coll + w.smoothing.max(0.0));
    if beyond(d2, reach) {
        return None;
    }
    let d = d2.sqrt();
    (d > MIN_DIST && d < reach).then_some(d)
}

/// Whether a squared distance d² is certainly beyond `reach` (with a margin over the
/// rounding of the square), so that the root need not be taken.
#[inline]
fn beyond(d2: f64, reach: f64) -> bool {
    d2 > reach * reach * (1.0 + 1e-9)
}

/// hess[ri + i][ci + j] += Σ_{r,c} P_r[i] q[r][c] Q_c[j], with P = (px, py) and Q = (qx, qy).
#[allow(clippy::too_many_arguments)]
#[inline]
fn add_block(
    hess: &mut [f64],
    n: usize,
    ri: usize,
    ci: usize,
    px: &[f64],
    py: &[f64],
    qx: &[f64],
    qy: &[f64],
    q: [[f64; 2]; 2],
) {
    for i in 0..px.len() {
        let (a, b) = (px[i] * q[0][0] + py[i] * q[1][0], px[i] * q[0][1] + py[i] * q[1][1]);
        if a == 0.0 && b == 0.0 {
            continue;
        }
        let r = (ri + i) * n + ci;
        for ((hj, &x), &y) in hess[r..r + qx.len()].iter_mut().zip(qx).zip(qy) {
            *hj += a * x + b * y;
        }
    }
}

/// The smoothed collision term's second derivative c''(d), for d > MIN_DIST.
#[inline]
fn collision_second(d: f64, d_coll: f64, width: f64) -> f64 {
    if d <= d_coll {
        2.0 / (d * d * d)
    } else if width > 0.0 && d < d_coll + width {
        let t = (d - d_coll) / width;
        let s = 1.0 - t * t * (3.0 - 2.0 * t);
        let ds = -6.0 * t * (1.0 - t) / width;
        let dds = -6.0 * (1.0 - 2.0 * t) / (width * width);
        dds / d - 2.0 * ds / (d * d) + 2.0 * s / (d * d * d)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ids::AgentId;
    use crate::kalman::Estimate;
    use crate::kinematics::UavParams;
    use crate::nbo::{Env, NboWeights, Track, TrackingObjective};
    use crate::obstacle::{Obstacle, Polygon};
    use crate::sensor::SensorNoise;
    use crate::target::{TargetKind, TargetModel};
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A formation problem in calm air with the default weights.
    fn calm(kin: UavParams, uavs: Vec<UavState>, goals: Vec<[f64; 2]>) -> NboProblem {
        NboProblem {
            env: Env::default(),
            kin,
            weights: NboWeights::default(),
            uavs,
            objective: Objective::formation_2d(goals),
        }
    }

    fn random_uav(rng: &mut ChaCha8Rng, spread: f64) -> UavState {
        UavState {
            z: 0.0,
            x: rng.random_range(-spread..spread),
            y: rng.random_range(-spread..spread),
            v: rng.random_range(3.0..17.0),
            heading: rng.random_range(-3.0..3.0),
        }
    }

    /// A circle and a pentagon within the reach of UAVs that start near the origin.
    fn obstacles_near(rng: &mut ChaCha8Rng) -> Vec<Obstacle> {
        let c = [rng.random_range(-25.0..25.0), rng.random_range(-25.0..25.0)];
        let (pc, pr) = ([rng.random_range(-25.0..25.0), rng.random_range(-25.0..25.0)], rng.random_range(5.0..12.0));
        let pts = (0..5)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / 5.0 + 0.4;
                [pc[0] + pr * a.cos(), pc[1] + pr * a.sin()]
            })
            .collect();
        vec![
            Obstacle::Circle { center: c, radius: rng.random_range(3.0..10.0) },
            Obstacle::Polygon(Polygon::new(pts).unwrap()),
        ]
    }

    fn random_u(rng: &mut ChaCha8Rng, n: usize, kin: &UavParams) -> Vec<f64> {
        (0..n)
            .map(|i| {
                if i % 2 == 0 {
                    rng.random_range(-0.5..0.5) * kin.f_max
                } else {
                    rng.random_range(-0.8..0.8) * kin.phi_max
                }
            })
            .collect()
    }

    fn check_gradient(p: &NboProblem, u: &[f64], label: &str) {
        let mut ws = Workspace::default();
        let mut g = vec![0.0; u.len()];
        ws.evaluate(p, u, CostEval::Smooth, Some(&mut g));
        let scale = g.iter().fold(0.0f64, |a, b| a.max(b.abs())).max(1e-6);
        for i in 0..u.len() {
            let hstep = 1e-6;
            let mut up = u.to_vec();
            let mut dn = u.to_vec();
            up[i] += hstep;
            dn[i] -= hstep;
            let fd = (ws.evaluate(p, &up, CostEval::Smooth, None) - ws.evaluate(p, &dn, CostEval::Smooth, None))
                / (2.0 * hstep);
            let err = (g[i] - fd).abs() / scale;
            assert!(err <= 1e-5, "{label}: var {i}: analytic {} vs fd {fd} (rel err {err:e})", g[i]);
        }
    }

    /// 1 when the obstacles add to the cost at u, else 0.
    fn obstacle_terms_count(p: &NboProblem, u: &[f64]) -> usize {
        let mut empty = p.clone();
        empty.env.obstacles = Default::default();
        let mut ws = Workspace::default();
        (ws.evaluate(p, u, CostEval::Exact, None) != ws.evaluate(&empty, u, CostEval::Exact, None)) as usize
    }

    #[test]
    fn formation_gradient_equals_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let mut obstacles_seen = 0;
        let kin = UavParams::default();
        for trial in 0..60 {
            let nu = [2, 3, 5][trial % 3];
            // close together, so that the collision term is active in many instances
            let uavs: Vec<UavState> = (0..nu).map(|_| random_uav(&mut rng, 12.0)).collect();
            let goals: Vec<[f64; 2]> =
                (0..nu).map(|_| [rng.random_range(50.0..300.0), rng.random_range(50.0..300.0)]).collect();
            // every other trial in a wind the planner knows: a constant drift, no new derivative
            let wind =
                if trial % 2 == 1 { [rng.random_range(-8.0..8.0), rng.random_range(-8.0..8.0)] } else { [0.0; 2] };
            // and every third among obstacles
            let obstacles = if trial % 3 == 2 { obstacles_near(&mut rng) } else { vec![] };
            let p = NboProblem {
                env: Env { wind, obstacles: obstacles.into() },
                kin,
                weights: NboWeights::default(),
                uavs,
                objective: Objective::formation_2d(goals),
            };
            let u = random_u(&mut rng, p.n_vars(), &kin);
            obstacles_seen += obstacle_terms_count(&p, &u);
            check_gradient(&p, &u, &format!("formation trial {trial}, wind {wind:?}"));
        }
        assert!(obstacles_seen > 5, "obstacle terms were active in {obstacles_seen} trials only");
    }

    /// In 3D (`climb_max` > 0) the decision vector gains the climb rates, and the goal and
    /// collision terms measure in 3D: the gradient still equals central differences.
    #[test]
    fn three_d_gradient_equals_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(45);
        let kin = UavParams { climb_max: 5.0, ..UavParams::default() };
        for trial in 0..30 {
            let nu = [1, 2, 4][trial % 3];
            let uavs: Vec<UavState> =
                (0..nu).map(|_| UavState { z: rng.random_range(-8.0..8.0), ..random_uav(&mut rng, 10.0) }).collect();
            let goals = (0..nu)
                .map(|_| [rng.random_range(50.0..300.0), rng.random_range(50.0..300.0), rng.random_range(-80.0..80.0)])
                .collect();
            let p = NboProblem {
                env: Env::default(),
                kin,
                weights: NboWeights::default(),
                uavs,
                objective: Objective::Formation { goals },
            };
            assert_eq!(p.n_vars(), 3 * 7 * nu);
            let u = random_u(&mut rng, p.n_vars(), &kin);
            check_gradient(&p, &u, &format!("3D trial {trial}"));
        }
    }

    /// The forward pass climbs by c·dt a step, and a 2D problem's z stays where it was.
    #[test]
    fn the_plan_climbs_by_its_climb_rates() {
        let kin = UavParams { climb_max: 4.0, ..UavParams::default() };
        let p = NboProblem {
            env: Env::default(),
            kin,
            weights: NboWeights::default(),
            uavs: vec![UavState { z: 10.0, ..UavState::default() }],
            objective: Objective::Formation { goals: vec![[100.0, 0.0, 50.0]] },
        };
        let mut u = vec![0.0; p.n_vars()];
        for k in 0..7 {
            u[p.climb_index(0, k)] = 2.0;
        }
        let mut ws = Workspace::default();
        ws.evaluate(&p, &u, CostEval::Exact, None);
        assert_eq!(ws.nominal(0, 7, 7).z, 10.0 + 7.0 * 2.0 * 0.5);
        let flat = NboProblem { kin: UavParams::default(), ..p };
        let u2 = vec![0.0; flat.n_vars()];
        ws.evaluate(&flat, &u2, CostEval::Exact, None);
        assert_eq!(ws.nominal(0, 7, 7).z, 10.0, "no climb in 2D");
    }

    #[test]
    fn gradient_over_tan_bank_equals_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(43);
        let kin = UavParams::default();
        for trial in 0..20 {
            let uavs: Vec<UavState> = (0..2).map(|_| random_uav(&mut rng, 12.0)).collect();
            let goals = (0..2).map(|_| [rng.random_range(50.0..300.0), rng.random_range(50.0..300.0)]).collect();
            let p = calm(kin, uavs, goals);
            let u = random_u(&mut rng, p.n_vars(), &kin);
            // the Newton steps' surrogate: tan φ, and the speed clamp rounded
            let (mut ws, opts) = (Workspace::default(), Eval::search(trial % 2 == 0));
            let mut g = vec![0.0; u.len()];
            ws.evaluate(&p, &u, opts, Some(&mut g));
            let scale = g.iter().fold(0.0f64, |a, b| a.max(b.abs())).max(1e-6);
            for i in 0..u.len() {
                let (mut up, mut dn) = (u.clone(), u.clone());
                up[i] += 1e-6;
                dn[i] -= 1e-6;
                let fd = (ws.evaluate(&p, &up, opts, None) - ws.evaluate(&p, &dn, opts, None)) / 2e-6;
                assert!((g[i] - fd).abs() / scale <= 1e-5, "trial {trial} var {i}: {} vs {fd}", g[i]);
            }
        }
    }

    #[test]
    fn tracking_gradient_equals_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let kin = UavParams::default();
        for trial in 0..30 {
            let kind = if trial % 2 == 0 { TargetKind::Nca } else { TargetKind::Cv };
            let model = TargetModel::new(kind, kin.dt, 0.5);
            let nt = 1 + trial % 3;
            let targets: Vec<Estimate> = (0..nt)
                .map(|_| {
                    let x = model.state([rng.random_range(-80.0..80.0), rng.random_range(-80.0..80.0)], [3.0, 1.0]);
                    let p =
                        DMatrix::from_diagonal(&DVector::from_fn(model.dim(), |i, _| if i < 2 { 30.0 } else { 4.0 }));
                    Estimate::new(x, p)
                })
                .collect();
            let nu = 2 + trial % 2;
            let uavs: Vec<UavState> = (0..nu).map(|_| random_uav(&mut rng, 15.0)).collect();
            // per-UAV tracks of the assigned targets, and on odd trials a fusion centre's
            // tracks fed by several UAVs (and one by none)
            let tracks = if trial % 2 == 0 {
                (0..nu)
                    .map(|m| Track {
                        tracker: AgentId::uav(m),
                        target: (m % nt) as u32,
                        prior: targets[m % nt].clone(),
                        observers: vec![m],
                    })
                    .collect()
            } else {
                targets
                    .iter()
                    .enumerate()
                    .map(|(ti, prior)| Track {
                        tracker: AgentId::CENTRAL,
                        target: ti as u32,
                        prior: prior.clone(),
                        observers: (0..nu).filter(|m| (m + ti) % 3 != 2).collect(),
                    })
                    .collect()
            };
            let p = NboProblem {
                env: Env::with_wind(if trial % 3 == 1 { [4.0, -6.0] } else { [0.0; 2] }),
                kin,
                weights: NboWeights::default(),
                uavs,
                objective: Objective::Tracking(TrackingObjective { model, noise: SensorNoise::default(), tracks }),
            };
            let u = random_u(&mut rng, p.n_vars(), &kin);
            check_gradient(&p, &u, &format!("tracking trial {trial}"));
        }
    }

    #[test]
    fn formation_hessian_equals_central_differences_of_the_gradient() {
        let mut rng = ChaCha8Rng::seed_from_u64(44);
        let kin = UavParams::default();
        let (mut coupled_seen, mut obstacles_seen) = (0, 0);
        for trial in 0..60 {
            let nu = [2, 3, 4][trial % 3];
            // close, so that collision terms (and their fade) are active in many trials;
            // some slow, so that the turn-rate floor v_turn_min is crossed
            let mut uavs: Vec<UavState> = (0..nu).map(|_| random_uav(&mut rng, 8.0)).collect();
            // and some at the speed clamp's corners, where the surrogate rounds them
            match trial % 4 {
                1 => uavs[0].v = rng.random_range(0.5..2.5),
                2 => uavs[1].v = rng.random_range(19.0..20.0),
                _ => {}
            }
            let goals = (0..nu).map(|_| [rng.random_range(-300.0..300.0), rng.random_range(-300.0..300.0)]).collect();
            let mut p = calm(kin, uavs, goals);
            if trial % 3 == 0 {
                p.env.obstacles = obstacles_near(&mut rng).into();
            }
            let n = p.n_vars();
            let u: Vec<f64> = random_u(&mut rng, n, &kin)
                .iter()
                .enumerate()
                .map(|(i, v)| if i % 2 == 1 { v.tan() } else { *v })
                .collect();
            let (mut ws, opts) = (Workspace::default(), Eval::search(true));
            obstacles_seen += obstacle_terms_count(&p, &u);
            let mut g = vec![0.0; n];
            ws.evaluate(&p, &u, opts, Some(&mut g));
            let (mut hess, mut coupled) = (vec![0.0; n * n], vec![false; nu * nu]);
            ws.coupling(&p, &mut coupled);
            assert!(ws.hessian(&p, &u, &mut hess, &vec![true; nu], &coupled));
            // Passing every pair as coupled gives the same matrix: the skipped pairs have none.
            let mut all = vec![0.0; n * n];
            assert!(ws.hessian(&p, &u, &mut all, &vec![true; nu], &vec![true; nu * nu]));
            assert!(all == hess, "trial {trial}: the pairs coupling() leaves out have collision terms");
            coupled_seen += coupled.iter().any(|c| *c) as usize;
            // Blocks of UAVs that coupling() does not join are zero.
            let nm = n / nu;
            for (a, b) in (0..nu).flat_map(|a| (0..nu).map(move |b| (a, b))).filter(|&(a, b)| a != b) {
                if !coupled[a * nu + b] {
                    let block = (0..nm).flat_map(|i| (0..nm).map(move |j| (a * nm + i) * n + b * nm + j));
                    assert!(block.map(|e| hess[e]).all(|v| v == 0.0), "trial {trial}: block ({a}, {b}) is not zero");
                }
            }
            // With some UAVs inactive, the active UAVs' rows are the same and the others untouched.
            let active: Vec<bool> = (0..nu).map(|m| m % 2 == trial % 2).collect();
            let mut part = vec![7.0; n * n];
            assert!(ws.hessian(&p, &u, &mut part, &active, &coupled));
            for (i, (x, y)) in part.iter().zip(&hess).enumerate() {
                let expect = if active[i / n / nm] { *y } else { 7.0 };
                assert!(*x == expect, "trial {trial}: entry {i} of the partial Hessian is {x}, not {expect}");
            }
            let scale = hess.iter().fold(0.0f64, |a, b| a.max(b.abs())).max(1e-6);
            for j in 0..n {
                let step = 1e-5;
                let (mut up, mut dn) = (u.clone(), u.clone());
                up[j] += step;
                dn[j] -= step;
                let (mut gu, mut gd) = (vec![0.0; n], vec![0.0; n]);
                ws.evaluate(&p, &up, opts, Some(&mut gu));
                ws.evaluate(&p, &dn, opts, Some(&mut gd));
                for i in 0..n {
                    let fd = (gu[i] - gd[i]) / (2.0 * step);
                    let err = (hess[i * n + j] - fd).abs() / scale;
                    assert!(err <= 1e-4, "trial {trial}: H[{i}][{j}] = {} vs fd {fd} (rel {err:e})", hess[i * n + j]);
                }
            }
        }
        assert!(coupled_seen > 10, "collision terms were active in {coupled_seen} trials only");
        assert!(obstacles_seen > 5, "obstacle terms were active in {obstacles_seen} trials only");
    }

    #[test]
    fn a_uav_whose_controls_did_not_change_keeps_its_trajectory_and_the_result_is_the_same() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let kin = UavParams::default();
        let uavs: Vec<UavState> = (0..3).map(|_| random_uav(&mut rng, 6.0)).collect();
        let goals = vec![[200.0, 100.0]; 3];
        let p = calm(kin, uavs, goals);
        let mut ws = Workspace::default();
        let mut u = random_u(&mut rng, p.n_vars(), &kin);
        for trial in 0..20 {
            // change one UAV's controls (or none), and compare with a fresh workspace
            let m = trial % 4;
            if m < 3 {
                for i in m * 14..(m + 1) * 14 {
                    u[i] += rng.random_range(-0.3..0.3);
                }
            }
            let (mut g, mut g_fresh) = (vec![0.0; u.len()], vec![0.0; u.len()]);
            let j = ws.evaluate(&p, &u, CostEval::Smooth, Some(&mut g));
            let j_fresh = Workspace::default().evaluate(&p, &u, CostEval::Smooth, Some(&mut g_fresh));
            assert_eq!(j.to_bits(), j_fresh.to_bits(), "trial {trial}");
            assert_eq!(g, g_fresh, "trial {trial}");
        }
    }

    #[test]
    fn forward_pass_equals_the_kinematics_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let kin = UavParams::default();
        let uavs: Vec<UavState> = (0..3).map(|_| random_uav(&mut rng, 50.0)).collect();
        let goals = vec![[0.0, 0.0]; 3];
        let p = calm(kin, uavs, goals);
        let u = random_u(&mut rng, p.n_vars(), &kin);
        let mut ws = Workspace::default();
        ws.forward(&p, &u, CostEval::Exact.into());
        for m in 0..3 {
            let mut s = p.uavs[m];
            for k in 0..7 {
                s = crate::kinematics::step(&s, &control(&u, m, k, 7), &kin);
                assert_eq!(*ws.state(m, k + 1, 7), s);
            }
        }
    }

    #[test]
    fn surrogate_equals_exact_cost_away_from_the_fade() {
        let kin = UavParams::default();
        let uavs = vec![
            UavState { z: 0.0, x: 0.0, y: 0.0, v: 5.0, heading: 0.0 },
            UavState { z: 0.0, x: 0.0, y: 4.0, v: 5.0, heading: 0.0 },
        ];
        let p = NboProblem {
            env: Env::default(),
            kin,
            weights: NboWeights::default(),
            uavs,
            objective: Objective::formation_2d([[100.0, 0.0], [100.0, 4.0]]),
        };
        let u = vec![0.0; p.n_vars()];
        let mut ws = Workspace::default();
        let exact = ws.evaluate(&p, &u, CostEval::Exact, None);
        let smooth = ws.evaluate(&p, &u, CostEval::Smooth, None);
        // 7 steps at 4 m apart: the collision term is 7 · 100/4 = 175 in both
        assert!((exact - smooth).abs() < 1e-2, "{exact} vs {smooth}");
        let goal_part: f64 = (1..=7).map(|k| 2.0 * (100.0 - 2.5 * k as f64)).sum();
        assert!((exact - goal_part - 175.0).abs() < 1e-9);
    }
}
