//! Fusion rules as pure functions of a sensor's own estimate and its neighbours'.
//!
//! Each call is one exchange over the graph (one communication tick).
//!
//! - [`average_consensus`], thesis eq. 3, on y = (x̂, P):
//!   `y⁺_i = (α y_i + (1 − α) Σ_{j∈N(i)} y_j) / (α + |N(i)|(1 − α))`.
//!   Row-stochastic, not doubly stochastic: on an irregular graph it converges to the
//!   average weighted by α + (1 − α)·deg, not to the mean. Kept as the thesis's rule.
//! - [`bayesian`], thesis eqs. 11–12 with the typos fixed (the neighbour term uses
//!   (P^j)⁻¹ x̂^j and there is no outer inverse):
//!   `P⁺ = (P_i⁻¹ + Σ_j P_j⁻¹)⁻¹`, `x̂⁺ = P⁺ (P_i⁻¹ x̂_i + Σ_j P_j⁻¹ x̂_j)`.
//!   It assumes independent errors, so repeated exchanges double count and P becomes
//!   overconfident; NEES shows it.
//! - [`metropolis`]: consensus with Metropolis–Hastings weights
//!   `w_ij = 1 / (1 + max(d_i, d_j))`, `w_ii = 1 − Σ_j w_ij`: doubly stochastic, so it
//!   converges to the exact mean on any connected graph.
//! - [`covariance_intersection`]: `P⁺⁻¹ = Σ_k ω_k P_k⁻¹`, `x̂⁺ = P⁺ Σ_k ω_k P_k⁻¹ x̂_k`
//!   over own and neighbours, with Niehsen's closed-form weights ω_k ∝ 1/tr(P_k). It is
//!   consistent for any unknown cross-correlation.
//! - [`icf_consensus`] and friends: the information-weighted consensus filter of Kamal,
//!   Farrell and Roy-Chowdhury (2013), adapted to the sense-then-communicate schedule:
//!   each sensor enters consensus with `v = J̄ x̄ / n + (J x̂ − J̄ x̄)`, `V = J̄ / n + (J − J̄)`,
//!   where (x̄, J̄) is its last consensus estimate predicted forward without measurements
//!   (the prior it shares with everyone) and (x̂, J) its local posterior; it averages
//!   (v, V) with Metropolis weights, and reads out `x̂ = V⁻¹ v`, `P = (n V)⁻¹`. Dividing the
//!   shared prior by n is what keeps ICF from double counting it.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::kalman::{spd_inverse, symmetrize, Estimate, InfoEstimate, KalmanError};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Hash)]
#[serde(rename_all = "snake_case")]
pub enum FusionRule {
    /// Thesis eq. 3.
    Consensus,
    /// Thesis eqs. 11–12, fixed.
    Bayesian,
    Metropolis,
    CovarianceIntersection,
    /// Information-weighted consensus filter.
    Icf,
    /// All measurements in one Kalman filter: the bound, not a decentralized rule.
    Centralized,
}

impl FusionRule {
    /// One exchange of the covariance-form rules: the own estimate (its degree `own_degree`)
    /// with the neighbours' that came. ICF keeps a state of its own
    /// ([`crate::fusion_node::FusionNode`] runs it); the centralized bound does not exchange.
    pub fn fuse(self, own: &Estimate, own_degree: usize, nbrs: &[Neighbour<'_, Estimate>], alpha: f64) -> Estimate {
        let refs: Vec<&Estimate> = nbrs.iter().map(|n| n.est).collect();
        match self {
            FusionRule::Consensus => average_consensus(own, &refs, alpha),
            FusionRule::Bayesian => bayesian(own, &refs).unwrap_or_else(|_| own.clone()),
            FusionRule::Metropolis => metropolis(own, own_degree, nbrs),
            FusionRule::CovarianceIntersection => covariance_intersection(own, &refs).unwrap_or_else(|_| own.clone()),
            FusionRule::Icf | FusionRule::Centralized => own.clone(),
        }
    }
}

/// A neighbour's message: its estimate and its degree (Metropolis weights need it).
#[derive(Clone, Copy, Debug)]
pub struct Neighbour<'a, E> {
    pub est: &'a E,
    pub degree: usize,
}

/// Thesis eq. 3 on (x̂, P).
pub fn average_consensus(own: &Estimate, nbrs: &[&Estimate], alpha: f64) -> Estimate {
    let denom = alpha + nbrs.len() as f64 * (1.0 - alpha);
    if denom <= 0.0 {
        // α = 0 and no neighbours: nothing to average with.
        return own.clone();
    }
    let mut x = &own.x * alpha;
    let mut p = &own.p * alpha;
    for n in nbrs {
        x += &n.x * (1.0 - alpha);
        p += &n.p * (1.0 - alpha);
    }
    Estimate { x: x / denom, p: symmetrize(p / denom) }
}

/// Thesis eqs. 11–12 in the information form they mean.
pub fn bayesian(own: &Estimate, nbrs: &[&Estimate]) -> Result<Estimate, KalmanError> {
    let mut info = own.to_info()?;
    for n in nbrs {
        let i = n.to_info()?;
        info.yy += i.yy;
        info.y += i.y;
    }
    info.to_cov()
}

/// Metropolis-weighted consensus on (x̂, P).
pub fn metropolis(own: &Estimate, own_degree: usize, nbrs: &[Neighbour<'_, Estimate>]) -> Estimate {
    let mut x = DVector::zeros(own.x.len());
    let mut p = DMatrix::zeros(own.p.nrows(), own.p.ncols());
    let mut w_self = 1.0;
    for n in nbrs {
        let w = metropolis_weight(own_degree, n.degree);
        w_self -= w;
        x += &n.est.x * w;
        p += &n.est.p * w;
    }
    x += &own.x * w_self;
    p += &own.p * w_self;
    Estimate { x, p: symmetrize(p) }
}

/// w_ij = 1 / (1 + max(d_i, d_j)).
pub fn metropolis_weight(d_i: usize, d_j: usize) -> f64 {
    1.0 / (1.0 + d_i.max(d_j) as f64)
}

/// Covariance intersection over own and neighbours with ω_k ∝ 1/tr(P_k).
pub fn covariance_intersection(own: &Estimate, nbrs: &[&Estimate]) -> Result<Estimate, KalmanError> {
    let all: Vec<&Estimate> = std::iter::once(own).chain(nbrs.iter().copied()).collect();
    let inv_tr: Vec<f64> = all.iter().map(|e| 1.0 / e.p.trace().max(f64::MIN_POSITIVE)).collect();
    let total: f64 = inv_tr.iter().sum();
    let mut yy = DMatrix::zeros(own.p.nrows(), own.p.ncols());
    let mut y = DVector::zeros(own.x.len());
    for (e, w) in all.iter().zip(&inv_tr) {
        let i = e.to_info()?;
        let w = w / total;
        yy += i.yy * w;
        y += i.y * w;
    }
    InfoEstimate { y, yy: symmetrize(yy) }.to_cov()
}

/// ICF: the consensus variable a sensor enters with (see the module docs).
pub fn icf_enter(prior: &Estimate, posterior: &Estimate, n_sensors: usize) -> Result<InfoEstimate, KalmanError> {
    let pr = prior.to_info()?;
    let po = posterior.to_info()?;
    let n = n_sensors.max(1) as f64;
    Ok(InfoEstimate { y: &pr.y / n + (&po.y - &pr.y), yy: symmetrize(&pr.yy / n + (&po.yy - &pr.yy)) })
}

/// ICF: one Metropolis-weighted consensus step on (v, V).
pub fn icf_consensus(own: &InfoEstimate, own_degree: usize, nbrs: &[Neighbour<'_, InfoEstimate>]) -> InfoEstimate {
    let mut y = DVector::zeros(own.y.len());
    let mut yy = DMatrix::zeros(own.yy.nrows(), own.yy.ncols());
    let mut w_self = 1.0;
    for n in nbrs {
        let w = metropolis_weight(own_degree, n.degree);
        w_self -= w;
        y += &n.est.y * w;
        yy += &n.est.yy * w;
    }
    y += &own.y * w_self;
    yy += &own.yy * w_self;
    InfoEstimate { y, yy: symmetrize(yy) }
}

/// ICF: the estimate a consensus variable stands for, x̂ = V⁻¹ v, P = (n V)⁻¹.
pub fn icf_estimate(v: &InfoEstimate, n_sensors: usize) -> Result<Estimate, KalmanError> {
    let inv = spd_inverse(&v.yy)?;
    Ok(Estimate { x: &inv * &v.y, p: inv / n_sensors.max(1) as f64 })
}

/// ICF: the consensus variable of an estimate, v = P⁻¹ x̂ / n, V = P⁻¹ / n.
pub fn icf_from_estimate(e: &Estimate, n_sensors: usize) -> Result<InfoEstimate, KalmanError> {
    let i = e.to_info()?;
    let n = n_sensors.max(1) as f64;
    Ok(InfoEstimate { y: i.y / n, yy: i.yy / n })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::Graph;

    fn scalar(v: f64, p: f64) -> Estimate {
        Estimate { x: DVector::from_element(1, v), p: DMatrix::from_element(1, 1, p) }
    }

    /// A star plus a tail: degrees 4, 1, 1, 2, 2, 1 — irregular.
    fn irregular() -> Graph {
        Graph::from_edges(6, &[(0, 1), (0, 2), (0, 3), (0, 4), (3, 4), (4, 5)])
    }

    fn run(
        g: &Graph,
        init: &[f64],
        iters: usize,
        rule: impl Fn(&Estimate, usize, Vec<(&Estimate, usize)>) -> Estimate,
    ) -> Vec<f64> {
        let mut est: Vec<Estimate> = init.iter().map(|&v| scalar(v, 1.0 + v.abs())).collect();
        for _ in 0..iters {
            let next: Vec<Estimate> = (0..g.n)
                .map(|i| {
                    let nb = g.adj[i].iter().map(|&j| (&est[j], g.degree(j))).collect();
                    rule(&est[i], g.degree(i), nb)
                })
                .collect();
            est = next;
        }
        est.iter().map(|e| e.x[0]).collect()
    }

    #[test]
    fn metropolis_converges_to_the_exact_mean() {
        let g = irregular();
        let init = [10.0, 4.0, 5.0, -3.0, 7.0, 1.0];
        let mean = init.iter().sum::<f64>() / 6.0;
        let out = run(&g, &init, 300, |own, d, nb| {
            let nb: Vec<Neighbour<'_, Estimate>> =
                nb.into_iter().map(|(e, d)| Neighbour { est: e, degree: d }).collect();
            metropolis(own, d, &nb)
        });
        for v in out {
            assert!((v - mean).abs() < 1e-9, "{v} vs {mean}");
        }
    }

    #[test]
    fn thesis_consensus_converges_to_the_degree_weighted_mean() {
        let g = irregular();
        let init = [10.0, 4.0, 5.0, -3.0, 7.0, 1.0];
        let alpha = 0.5;
        let w: Vec<f64> = (0..6).map(|i| alpha + (1.0 - alpha) * g.degree(i) as f64).collect();
        let weighted = init.iter().zip(&w).map(|(a, b)| a * b).sum::<f64>() / w.iter().sum::<f64>();
        let mean = init.iter().sum::<f64>() / 6.0;
        let out = run(&g, &init, 300, |own, _, nb| {
            let nb: Vec<&Estimate> = nb.into_iter().map(|(e, _)| e).collect();
            average_consensus(own, &nb, alpha)
        });
        for v in &out {
            assert!((v - weighted).abs() < 1e-9, "{v} vs {weighted}");
        }
        assert!((weighted - mean).abs() > 0.1, "the graph must make the bias visible");
    }

    #[test]
    fn thesis_consensus_matches_the_worked_example() {
        // Thesis fig. 4.2: a sensor with 10 and neighbours 4 and 5 → (10 + 4 + 5)/3 at α = 1/2.
        let out = average_consensus(&scalar(10.0, 1.0), &[&scalar(4.0, 1.0), &scalar(5.0, 1.0)], 0.5);
        assert!((out.x[0] - 19.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn bayesian_adds_information() {
        let out = bayesian(&scalar(0.0, 4.0), &[&scalar(3.0, 4.0)]).unwrap();
        assert!((out.p[(0, 0)] - 2.0).abs() < 1e-12);
        assert!((out.x[0] - 1.5).abs() < 1e-12);
    }

    #[test]
    fn covariance_intersection_never_claims_more_than_the_best_input() {
        let a = scalar(0.0, 4.0);
        let b = scalar(2.0, 1.0);
        let out = covariance_intersection(&a, &[&b]).unwrap();
        // ω = (1/4, 1)/(5/4) = (0.2, 0.8): P⁻¹ = 0.2/4 + 0.8 = 0.85
        assert!((out.p[(0, 0)] - 1.0 / 0.85).abs() < 1e-12);
        assert!(out.p[(0, 0)] >= 1.0 - 1e-12);
        assert!((out.x[0] - (0.8 * 2.0) / 0.85).abs() < 1e-12);
    }

    #[test]
    fn icf_recovers_the_centralized_estimate_on_a_connected_graph() {
        // Shared prior N(0, 10); each sensor measures once with its own variance.
        let g = irregular();
        let prior = scalar(0.0, 10.0);
        let meas = [(1.0, 2.0), (2.0, 1.0), (0.5, 4.0), (1.5, 1.0), (3.0, 2.0), (2.5, 3.0)];
        let mut yy_c = 1.0 / 10.0;
        let mut y_c = 0.0;
        let posts: Vec<Estimate> = meas
            .iter()
            .map(|&(z, r)| {
                yy_c += 1.0 / r;
                y_c += z / r;
                let yy = 1.0 / 10.0 + 1.0 / r;
                scalar((z / r) / yy, 1.0 / yy)
            })
            .collect();
        let mut v: Vec<InfoEstimate> = posts.iter().map(|p| icf_enter(&prior, p, 6).unwrap()).collect();
        for _ in 0..300 {
            let next: Vec<InfoEstimate> = (0..6)
                .map(|i| {
                    let nb: Vec<Neighbour<'_, InfoEstimate>> =
                        g.adj[i].iter().map(|&j| Neighbour { est: &v[j], degree: g.degree(j) }).collect();
                    icf_consensus(&v[i], g.degree(i), &nb)
                })
                .collect();
            v = next;
        }
        for vi in &v {
            let e = icf_estimate(vi, 6).unwrap();
            assert!((e.p[(0, 0)] - 1.0 / yy_c).abs() < 1e-9);
            assert!((e.x[0] - y_c / yy_c).abs() < 1e-9);
        }
    }
}
