//! Range- and bearing-dependent position-measurement noise (thesis ch. 4, "10 % range
//! uncertainty and 0.01π radian angular uncertainty").
//!
//! With r the range and G the rotation by the bearing β from sensor to target:
//!
//! ```text
//! R = G · diag((a·r)², (b·r)²) · Gᵀ + σ_min² I
//! ```
//!
//! a = 0.1 is the relative range σ, and b·r = 0.01π·r the cross-range σ of a bearing error.
//! Writing (dx, dy) = r(cos β, sin β) gives the polynomial form used for the gradient:
//!
//! ```text
//! R = [[a²dx² + b²dy², (a² − b²)dx·dy], [(a² − b²)dx·dy, a²dy² + b²dx²]] + σ_min² I
//! ```
//!
//! σ_min (default 0.5 m) is ours: without it R → 0 as the range goes to zero, a singular
//! measurement that no real sensor delivers.

use nalgebra::Matrix2;
use serde::{Deserialize, Serialize};

/// A 2×2 matrix as the wire carries it: row-major.
pub fn row_major(m: &Matrix2<f64>) -> [f64; 4] {
    [m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]]
}

/// The inverse of [`row_major`].
pub fn from_row_major(r: &[f64; 4]) -> Matrix2<f64> {
    Matrix2::new(r[0], r[1], r[2], r[3])
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    /// Relative range standard deviation (0.1 = 10 %).
    pub range_frac: f64,
    /// Bearing standard deviation in radians.
    pub bearing_sigma: f64,
    /// Noise floor σ_min in metres.
    pub floor_sigma: f64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        SensorNoise { range_frac: 0.1, bearing_sigma: 0.01 * std::f64::consts::PI, floor_sigma: 0.5 }
    }
}

impl SensorNoise {
    /// R for a target at `target` seen from `sensor`.
    pub fn r(&self, sensor: [f64; 2], target: [f64; 2]) -> Matrix2<f64> {
        self.r_rel(target[0] - sensor[0], target[1] - sensor[1])
    }

    /// R as a function of the relative position (dx, dy) = target − sensor.
    #[inline]
    pub fn r_rel(&self, dx: f64, dy: f64) -> Matrix2<f64> {
        let a2 = self.range_frac * self.range_frac;
        let b2 = self.bearing_sigma * self.bearing_sigma;
        let f2 = self.floor_sigma * self.floor_sigma;
        let off = (a2 - b2) * dx * dy;
        Matrix2::new(a2 * dx * dx + b2 * dy * dy + f2, off, off, a2 * dy * dy + b2 * dx * dx + f2)
    }

    /// ∂R/∂dx and ∂R/∂dy.
    #[inline]
    pub fn r_rel_grad(&self, dx: f64, dy: f64) -> (Matrix2<f64>, Matrix2<f64>) {
        let a2 = self.range_frac * self.range_frac;
        let b2 = self.bearing_sigma * self.bearing_sigma;
        let ddx = Matrix2::new(2.0 * a2 * dx, (a2 - b2) * dy, (a2 - b2) * dy, 2.0 * b2 * dx);
        let ddy = Matrix2::new(2.0 * b2 * dy, (a2 - b2) * dx, (a2 - b2) * dx, 2.0 * a2 * dy);
        (ddx, ddy)
    }
}

/// One draw of N(0, R) for a 2×2 covariance.
pub fn sample_gauss2(rng: &mut rand_chacha::ChaCha8Rng, r: &nalgebra::Matrix2<f64>) -> nalgebra::Vector2<f64> {
    let l = r.cholesky().map(|c| c.l()).unwrap_or_else(nalgebra::Matrix2::zeros);
    l * nalgebra::Vector2::new(crate::kinematics::gauss(rng, 1.0), crate::kinematics::gauss(rng, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn r_matches_rotation_form() {
        let n = SensorNoise::default();
        let (sx, sy, tx, ty) = (3.0, -2.0, 90.0, 40.0);
        let (dx, dy) = (tx - sx, ty - sy);
        let r = f64::hypot(dx, dy);
        let b = dy.atan2(dx);
        let g = Matrix2::new(b.cos(), -b.sin(), b.sin(), b.cos());
        let d = Matrix2::new((0.1 * r).powi(2), 0.0, 0.0, (n.bearing_sigma * r).powi(2));
        let expect = g * d * g.transpose() + Matrix2::identity() * 0.25;
        let got = n.r([sx, sy], [tx, ty]);
        assert!((got - expect).abs().max() < 1e-9, "{got} vs {expect}");
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let n = SensorNoise::default();
        let (dx, dy) = (37.0, -12.0);
        let (gx, gy) = n.r_rel_grad(dx, dy);
        let h = 1e-5;
        let fx = (n.r_rel(dx + h, dy) - n.r_rel(dx - h, dy)) / (2.0 * h);
        let fy = (n.r_rel(dx, dy + h) - n.r_rel(dx, dy - h)) / (2.0 * h);
        assert!((gx - fx).abs().max() < 1e-6);
        assert!((gy - fy).abs().max() < 1e-6);
    }
}
