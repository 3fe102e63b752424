//! Kalman filter in covariance form and in information form.
//!
//! Covariance form (x̂, P):
//! ```text
//! predict:  x̂⁻ = F x̂,            P⁻ = F P Fᵀ + Q
//! update:   S = H P⁻ Hᵀ + R,      K = P⁻ Hᵀ S⁻¹
//!           x̂ = x̂⁻ + K (z − H x̂⁻), P = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ   (Joseph form)
//! ```
//! Information form (y = P⁻¹ x̂, Y = P⁻¹):
//! ```text
//! update:   Y = Y⁻ + Hᵀ R⁻¹ H,    y = y⁻ + Hᵀ R⁻¹ z
//! predict:  through the covariance form (Y⁻¹ is small here: 4 or 6 states)
//! ```

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use thiserror::Error;

use crate::target::TargetModel;

#[derive(Debug, Error, PartialEq)]
pub enum KalmanError {
    #[error("matrix is singular or not positive definite")]
    Singular,
}

/// A Gaussian estimate in covariance form.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    pub x: DVector<f64>,
    pub p: DMatrix<f64>,
}

/// A Gaussian estimate in information form.
#[derive(Clone, Debug, PartialEq)]
pub struct InfoEstimate {
    pub y: DVector<f64>,
    pub yy: DMatrix<f64>,
}

/// Inverse of a symmetric positive-definite matrix by Cholesky, symmetrised.
pub fn spd_inverse(m: &DMatrix<f64>) -> Result<DMatrix<f64>, KalmanError> {
    let inv = m.clone().cholesky().ok_or(KalmanError::Singular)?.inverse();
    Ok(symmetrize(inv))
}

pub fn symmetrize(m: DMatrix<f64>) -> DMatrix<f64> {
    (&m + m.transpose()) * 0.5
}

fn r_dyn(r: &Matrix2<f64>) -> DMatrix<f64> {
    DMatrix::from_row_slice(2, 2, &[r[(0, 0)], r[(0, 1)], r[(1, 0)], r[(1, 1)]])
}

/// A matrix's entries row by row, as the wire carries them.
pub fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    m.transpose().as_slice().to_vec()
}

impl Estimate {
    pub fn new(x: DVector<f64>, p: DMatrix<f64>) -> Self {
        Estimate { x, p }
    }

    /// From x̂ and a row-major P as they travel: None unless the sizes fit and every
    /// number is finite.
    pub fn from_row_major(x: &[f64], p: &[f64]) -> Option<Estimate> {
        let n = x.len();
        if n == 0 || p.len() != n * n || x.iter().chain(p).any(|v| !v.is_finite()) {
            return None;
        }
        Some(Estimate::new(DVector::from_column_slice(x), DMatrix::from_row_slice(n, n, p)))
    }

    /// (x̂, row-major P), as they travel.
    pub fn to_row_major(&self) -> (Vec<f64>, Vec<f64>) {
        (self.x.as_slice().to_vec(), row_major(&self.p))
    }

    pub fn predict(&mut self, m: &TargetModel) {
        self.x = &m.f * &self.x;
        self.p = symmetrize(&m.f * &self.p * m.f.transpose() + &m.q_mat);
    }

    /// Measurement update with a position measurement z and its covariance R.
    pub fn update(&mut self, m: &TargetModel, z: &Vector2<f64>, r: &Matrix2<f64>) -> Result<(), KalmanError> {
        let h = &m.h;
        let r = r_dyn(r);
        let s = h * &self.p * h.transpose() + &r;
        let s_inv = spd_inverse(&s)?;
        let k = &self.p * h.transpose() * s_inv;
        let z = DVector::from_column_slice(z.as_slice());
        let innov = z - h * &self.x;
        self.x += &k * innov;
        let n = self.x.len();
        let ikh = DMatrix::identity(n, n) - &k * h;
        self.p = symmetrize(&ikh * &self.p * ikh.transpose() + &k * r * k.transpose());
        Ok(())
    }

    pub fn to_info(&self) -> Result<InfoEstimate, KalmanError> {
        let yy = spd_inverse(&self.p)?;
        Ok(InfoEstimate { y: &yy * &self.x, yy })
    }

    /// Position error ‖H x̂ − H x‖.
    pub fn pos_error(&self, truth: &DVector<f64>) -> f64 {
        (self.x[0] - truth[0]).hypot(self.x[1] - truth[1])
    }

    /// Normalised estimation error squared, (x̂ − x)ᵀ P⁻¹ (x̂ − x).
    pub fn nees(&self, truth: &DVector<f64>) -> Option<f64> {
        let e = &self.x - truth;
        let inv = spd_inverse(&self.p).ok()?;
        Some((e.transpose() * inv * &e)[(0, 0)])
    }
}

impl InfoEstimate {
    pub fn update(&mut self, m: &TargetModel, z: &Vector2<f64>, r: &Matrix2<f64>) -> Result<(), KalmanError> {
        let r_inv = spd_inverse(&r_dyn(r))?;
        let ht = m.h.transpose();
        self.yy = symmetrize(&self.yy + &ht * &r_inv * &m.h);
        self.y += &ht * r_inv * DVector::from_column_slice(z.as_slice());
        Ok(())
    }

    pub fn predict(&mut self, m: &TargetModel) -> Result<(), KalmanError> {
        let mut e = self.to_cov()?;
        e.predict(m);
        *self = e.to_info()?;
        Ok(())
    }

    pub fn to_cov(&self) -> Result<Estimate, KalmanError> {
        let p = spd_inverse(&self.yy)?;
        Ok(Estimate { x: &p * &self.y, p })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::target::TargetKind;

    /// One CV step by hand, dt = 1, q = 0, 1-D picture per axis:
    /// P = diag(4, 4, 1, 1), F = [[1,1],[0,1]] per axis → P⁻ per axis = [[5,1],[1,1]].
    /// R = diag(1, 1): S = 6, K = [5/6, 1/6]. With x̂ = (0, 0, 1, 1) and z = (3, 0):
    /// x̂⁻ = (1, 1, 1, 1); innovation (2, −1);
    /// x = 1 + 5/6·2 = 8/3, y = 1 − 5/6 = 1/6, vx = 1 + 2/6 = 4/3, vy = 1 − 1/6 = 5/6.
    /// P⁺ per axis = P⁻ − K S Kᵀ = [[5 − 25/6, 1 − 5/6], [1 − 5/6, 1 − 1/6]] = [[5/6, 1/6], [1/6, 5/6]].
    #[test]
    fn one_step_equals_hand_computation() {
        let m = TargetModel::new(TargetKind::Cv, 1.0, 0.0);
        let mut e = Estimate::new(
            DVector::from_vec(vec![0.0, 0.0, 1.0, 1.0]),
            DMatrix::from_diagonal(&DVector::from_vec(vec![4.0, 4.0, 1.0, 1.0])),
        );
        e.predict(&m);
        e.update(&m, &Vector2::new(3.0, 0.0), &Matrix2::identity()).unwrap();
        let ex = [8.0 / 3.0, 1.0 / 6.0, 4.0 / 3.0, 5.0 / 6.0];
        for i in 0..4 {
            assert!((e.x[i] - ex[i]).abs() < 1e-12, "x[{i}] = {}", e.x[i]);
        }
        for axis in 0..2 {
            assert!((e.p[(axis, axis)] - 5.0 / 6.0).abs() < 1e-12);
            assert!((e.p[(axis, 2 + axis)] - 1.0 / 6.0).abs() < 1e-12);
            assert!((e.p[(2 + axis, 2 + axis)] - 5.0 / 6.0).abs() < 1e-12);
        }
        assert!(e.p[(0, 1)].abs() < 1e-12);
    }

    #[test]
    fn information_form_agrees_with_covariance_form() {
        let m = TargetModel::new(TargetKind::Nca, 0.5, 0.3);
        let x0 = DVector::from_vec(vec![1.0, 2.0, 0.5, -0.5, 0.1, 0.0]);
        let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![25.0, 25.0, 4.0, 4.0, 1.0, 1.0]));
        let mut c = Estimate::new(x0, p0);
        let mut i = c.to_info().unwrap();
        let r = Matrix2::new(4.0, 0.5, 0.5, 2.0);
        for k in 0..10 {
            let z = Vector2::new(1.0 + k as f64, 2.0 - 0.3 * k as f64);
            c.predict(&m);
            i.predict(&m).unwrap();
            c.update(&m, &z, &r).unwrap();
            i.update(&m, &z, &r).unwrap();
        }
        let back = i.to_cov().unwrap();
        assert!((back.x - &c.x).abs().max() < 1e-8);
        assert!((back.p - &c.p).abs().max() < 1e-8);
    }
}
