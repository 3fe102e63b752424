//! Target motion models: x_{k+1} = F x_k + w_k, w_k ~ N(0, Q) (thesis eq. 1).
//!
//! State ordering is positions first, so the observation matrix of thesis eq. 2,
//! H = [I₂ 0 …], picks the position in both models:
//! - NCA (6 states): [x, y, vx, vy, ax, ay], driven by white jerk of intensity q;
//! - CV (4 states): [x, y, vx, vy], driven by white acceleration of intensity q.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::kinematics::gauss;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetKind {
    /// Nearly-constant acceleration, 6 states (the thesis's statement).
    Nca,
    /// Constant velocity, 4 states.
    Cv,
}

/// A linear-Gaussian target model with its F, Q and H.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetModel {
    pub kind: TargetKind,
    pub dt: f64,
    /// Process-noise intensity q (m²/s⁵ for NCA, m²/s³ for CV).
    pub q: f64,
    pub f: DMatrix<f64>,
    pub q_mat: DMatrix<f64>,
    pub h: DMatrix<f64>,
}

impl TargetModel {
    pub fn new(kind: TargetKind, dt: f64, q: f64) -> Self {
        // Per-axis blocks, then spread over x and y.
        let (f1, q1): (DMatrix<f64>, DMatrix<f64>) = match kind {
            TargetKind::Nca => (
                DMatrix::from_row_slice(3, 3, &[1.0, dt, dt * dt / 2.0, 0.0, 1.0, dt, 0.0, 0.0, 1.0]),
                DMatrix::from_row_slice(
                    3,
                    3,
                    &[
                        dt.powi(5) / 20.0,
                        dt.powi(4) / 8.0,
                        dt.powi(3) / 6.0,
                        dt.powi(4) / 8.0,
                        dt.powi(3) / 3.0,
                        dt.powi(2) / 2.0,
                        dt.powi(3) / 6.0,
                        dt.powi(2) / 2.0,
                        dt,
                    ],
                ) * q,
            ),
            TargetKind::Cv => (
                DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]),
                DMatrix::from_row_slice(2, 2, &[dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt]) * q,
            ),
        };
        let k = f1.nrows();
        let n = 2 * k;
        let mut f = DMatrix::zeros(n, n);
        let mut q_mat = DMatrix::zeros(n, n);
        for a in 0..k {
            for b in 0..k {
                for axis in 0..2 {
                    f[(2 * a + axis, 2 * b + axis)] = f1[(a, b)];
                    q_mat[(2 * a + axis, 2 * b + axis)] = q1[(a, b)];
                }
            }
        }
        let mut h = DMatrix::zeros(2, n);
        h[(0, 0)] = 1.0;
        h[(1, 1)] = 1.0;
        TargetModel { kind, dt, q, f, q_mat, h }
    }

    pub fn dim(&self) -> usize {
        self.f.nrows()
    }

    /// Nominal propagation x⁺ = F x.
    pub fn predict(&self, x: &DVector<f64>) -> DVector<f64> {
        &self.f * x
    }

    /// Truth propagation x⁺ = F x + w with w ~ N(0, Q), drawn through Q's Cholesky factor.
    pub fn step_noisy<R: Rng + ?Sized>(&self, x: &DVector<f64>, rng: &mut R) -> DVector<f64> {
        let mut next = self.predict(x);
        if self.q > 0.0 {
            if let Some(c) = self.q_mat.clone().cholesky() {
                let e = DVector::from_fn(self.dim(), |_, _| gauss(rng, 1.0));
                next += c.l() * e;
            }
        }
        next
    }

    /// A diagonal prior covariance: `pos` on the positions, `vel` on the velocities and
    /// `acc` on the accelerations (the last only in the 6-state model).
    pub fn p0(&self, pos: f64, vel: f64, acc: f64) -> DMatrix<f64> {
        DMatrix::from_diagonal(&DVector::from_fn(self.dim(), |i, _| match i {
            0 | 1 => pos,
            2 | 3 => vel,
            _ => acc,
        }))
    }

    /// A state with the given position and velocity, zero acceleration.
    pub fn state(&self, pos: [f64; 2], vel: [f64; 2]) -> DVector<f64> {
        let mut x = DVector::zeros(self.dim());
        x[0] = pos[0];
        x[1] = pos[1];
        x[2] = vel[0];
        x[3] = vel[1];
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nca_transition_integrates_acceleration() {
        let m = TargetModel::new(TargetKind::Nca, 0.5, 0.0);
        let x = DVector::from_vec(vec![0.0, 0.0, 1.0, 2.0, 2.0, 0.0]);
        let n = m.predict(&x);
        assert!((n[0] - (0.5 + 0.25)).abs() < 1e-12); // x + vx dt + ax dt²/2
        assert!((n[1] - 1.0).abs() < 1e-12);
        assert!((n[2] - 2.0).abs() < 1e-12); // vx + ax dt
        assert_eq!(m.h.ncols(), 6);
    }

    #[test]
    fn cv_q_is_symmetric_positive_definite() {
        let m = TargetModel::new(TargetKind::Cv, 0.5, 1.0);
        assert_eq!(m.q_mat, m.q_mat.transpose());
        assert!(m.q_mat.clone().cholesky().is_some());
        let m = TargetModel::new(TargetKind::Nca, 0.5, 1.0);
        assert!(m.q_mat.clone().cholesky().is_some());
    }
}
