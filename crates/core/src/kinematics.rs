//! UAV kinematics (thesis §2.4), with the V = 0 trap guarded.
//!
//! State s = (p, q, V, θ), control a = (f, φ):
//!
//! ```text
//! V⁺ = clamp(V + f·T, V_min, V_max)            + w_speed
//! θ⁺ = θ + g·T·tan φ / max(V, v_turn_min)      + w_heading
//! p⁺ = p + V·T·cos θ                           + w_x
//! q⁺ = q + V·T·sin θ                           + w_y
//! ```
//!
//! The thesis divides by V; hovering (V = 0) is allowed, so the turn rate uses
//! `max(V, v_turn_min)`. Position uses the speed and heading *before* the update
//! (explicit Euler, as the thesis writes it).
//!
//! **3D (ours).** A 3D formation adds the altitude z and a climb-rate control c, with
//! |c| ≤ `climb_max`, decoupled from the thesis's horizontal model:
//!
//! ```text
//! z⁺ = z + c·T                                 + w_z
//! ```
//!
//! The climb rate is commanded directly (a multirotor's or an autopilot's altitude-rate
//! loop, taken as ideal); it does not change the airspeed V or the turn rate. With
//! `climb_max` = 0 (every 2D run) z and c stay 0 and no z noise is drawn, so a 2D run is
//! the thesis's model bit for bit.

use crate::error::FieldError;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Navigation state of one UAV.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct UavState {
    pub x: f64,
    pub y: f64,
    pub v: f64,
    pub heading: f64,
    /// Altitude (m; 3D models only, else 0, and then not written).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub z: f64,
}

impl UavState {
    /// The horizontal position.
    pub fn pos(&self) -> [f64; 2] {
        [self.x, self.y]
    }
    /// The position in 3D (z = 0 in a 2D run).
    pub fn pos3(&self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }
    /// The distance to another UAV: in 3D, which is the horizontal one in a 2D run (z = 0
    /// for both adds exactly nothing).
    pub fn dist(&self, other: &UavState) -> f64 {
        let dz = self.z - other.z;
        if dz == 0.0 {
            (self.x - other.x).hypot(self.y - other.y)
        } else {
            ((self.x - other.x).powi(2) + (self.y - other.y).powi(2) + dz * dz).sqrt()
        }
    }
}

/// Kinematic control: forward acceleration f (m/s²), bank angle φ (rad) and, in 3D, the
/// climb rate (m/s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct Control {
    pub f: f64,
    pub phi: f64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub climb: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Model parameters shared by the world and by NBO. Defaults are DESIGN.md's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UavParams {
    pub dt: f64,
    pub g: f64,
    pub v_min: f64,
    pub v_max: f64,
    pub v_turn_min: f64,
    pub f_max: f64,
    pub phi_max: f64,
    /// The largest climb or sink rate (m/s; ours). 0: a 2D model, z stays 0. Not a key of
    /// `[uav.kinematics]`: a scenario's model is 2D.
    #[serde(skip)]
    pub climb_max: f64,
}

impl Default for UavParams {
    fn default() -> Self {
        UavParams {
            dt: 0.5,
            g: 9.81,
            v_min: 0.0,
            v_max: 20.0,
            v_turn_min: 1.0,
            f_max: 5.0,
            phi_max: std::f64::consts::FRAC_PI_4,
            climb_max: 0.0,
        }
    }
}

impl UavParams {
    /// Checks the values a model needs to be well defined; names the offending field.
    pub fn validate(&self) -> Result<(), FieldError> {
        let fields = [
            ("dt", self.dt),
            ("g", self.g),
            ("v_min", self.v_min),
            ("v_max", self.v_max),
            ("v_turn_min", self.v_turn_min),
            ("f_max", self.f_max),
            ("phi_max", self.phi_max),
            ("climb_max", self.climb_max),
        ];
        for (k, v) in fields {
            if !v.is_finite() {
                return Err(FieldError::new(k, "must be a finite number"));
            }
        }
        if self.dt <= 0.0 {
            return Err(FieldError::new("dt", "must be positive"));
        }
        if self.v_min < 0.0 {
            return Err(FieldError::new("v_min", "must be at least 0"));
        }
        if self.v_max < self.v_min {
            return Err(FieldError::new(
                "v_max",
                format!("({}) must be at least `v_min` ({})", self.v_max, self.v_min),
            ));
        }
        if self.v_turn_min <= 0.0 {
            return Err(FieldError::new("v_turn_min", "must be positive (it guards the division by V)"));
        }
        if self.f_max < 0.0 {
            return Err(FieldError::new("f_max", "must be at least 0"));
        }
        if !(0.0..std::f64::consts::FRAC_PI_2).contains(&self.phi_max) {
            return Err(FieldError::new("phi_max", "must lie in [0, π/2)"));
        }
        if !(0.0..=100.0).contains(&self.climb_max) {
            return Err(FieldError::new("climb_max", "must lie in [0, 100] m/s"));
        }
        Ok(())
    }

    /// Whether the model has altitude (`climb_max` > 0).
    pub fn three_d(&self) -> bool {
        self.climb_max > 0.0
    }

    /// Clamps a control into the box |f| ≤ f_max, |φ| ≤ φ_max, |c| ≤ climb_max.
    pub fn clamp_control(&self, c: Control) -> Control {
        Control {
            f: c.f.clamp(-self.f_max, self.f_max),
            phi: c.phi.clamp(-self.phi_max, self.phi_max),
            climb: c.climb.clamp(-self.climb_max, self.climb_max),
        }
    }
}

/// Process-noise standard deviations per tick: speed, heading, x, y, and z (drawn in 3D
/// only, after the others, so a 2D run draws what it always drew).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessNoise {
    pub speed: f64,
    pub heading: f64,
    pub x: f64,
    pub y: f64,
    /// Not a key of `[uav.noise]`: a scenario's model is 2D.
    #[serde(skip)]
    pub z: f64,
}

impl Default for ProcessNoise {
    fn default() -> Self {
        ProcessNoise { speed: 0.05, heading: 0.005, x: 0.05, y: 0.05, z: 0.05 }
    }
}

/// The nominal (noise-free) step ψ(s, a).
#[inline]
pub fn step(s: &UavState, a: &Control, p: &UavParams) -> UavState {
    let v_next = (s.v + a.f * p.dt).clamp(p.v_min, p.v_max);
    let v_turn = s.v.max(p.v_turn_min);
    UavState {
        x: s.x + s.v * p.dt * s.heading.cos(),
        y: s.y + s.v * p.dt * s.heading.sin(),
        v: v_next,
        heading: s.heading + p.g * p.dt * a.phi.tan() / v_turn,
        z: if p.climb_max > 0.0 { s.z + a.climb.clamp(-p.climb_max, p.climb_max) * p.dt } else { s.z },
    }
}

/// The noisy step ψ(s, a) + w with w ~ N(0, diag(σ²)). The speed stays within
/// [v_min, v_max] after the noise too, since a real airframe cannot exceed it.
pub fn step_noisy<R: Rng + ?Sized>(
    s: &UavState,
    a: &Control,
    p: &UavParams,
    noise: &ProcessNoise,
    rng: &mut R,
) -> UavState {
    step_noisy_cut(s, a, p, noise, rng, None)
}

/// [`step_noisy`] with every draw cut at `cut` standard deviations (the safety layer's
/// noise bound). The draws are the same; only their tails are clamped.
pub fn step_noisy_cut<R: Rng + ?Sized>(
    s: &UavState,
    a: &Control,
    p: &UavParams,
    noise: &ProcessNoise,
    rng: &mut R,
    cut: Option<f64>,
) -> UavState {
    let draw = |rng: &mut R, sigma: f64| {
        let g = gauss(rng, sigma);
        cut.map_or(g, |c| g.clamp(-c * sigma, c * sigma))
    };
    let mut n = step(s, a, p);
    n.v = (n.v + draw(rng, noise.speed)).clamp(p.v_min, p.v_max);
    n.heading += draw(rng, noise.heading);
    n.x += draw(rng, noise.x);
    n.y += draw(rng, noise.y);
    if p.three_d() {
        n.z += draw(rng, noise.z);
    }
    n
}

/// One draw of N(0, σ²); σ = 0 draws nothing, so noise-free runs consume no randomness.
pub fn gauss<R: Rng + ?Sized>(rng: &mut R, sigma: f64) -> f64 {
    if sigma <= 0.0 {
        return 0.0;
    }
    Normal::new(0.0, sigma).map(|d| d.sample(rng)).unwrap_or(0.0)
}

/// Wraps an angle into (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn straight_flight_advances_by_v_dt() {
        let p = UavParams::default();
        let s = UavState { z: 0.0, x: 1.0, y: 2.0, v: 10.0, heading: 0.0 };
        let n = step(&s, &Control::default(), &p);
        assert!((n.x - 6.0).abs() < 1e-12);
        assert!((n.y - 2.0).abs() < 1e-12);
        assert_eq!(n.v, 10.0);
        assert_eq!(n.heading, 0.0);
    }

    #[test]
    fn hover_turn_is_guarded() {
        let p = UavParams::default();
        let s = UavState { z: 0.0, x: 0.0, y: 0.0, v: 0.0, heading: 0.0 };
        let n = step(&s, &Control { climb: 0.0, f: 0.0, phi: 0.5 }, &p);
        let expect = p.g * p.dt * 0.5f64.tan() / p.v_turn_min;
        assert!((n.heading - expect).abs() < 1e-12);
        assert!(n.heading.is_finite());
    }

    #[test]
    fn speed_is_clamped() {
        let p = UavParams::default();
        let s = UavState { v: 19.0, ..Default::default() };
        assert_eq!(step(&s, &Control { climb: 0.0, f: 5.0, phi: 0.0 }, &p).v, 20.0);
        let s = UavState { v: 1.0, ..Default::default() };
        assert_eq!(step(&s, &Control { climb: 0.0, f: -5.0, phi: 0.0 }, &p).v, 0.0);
    }

    #[test]
    fn noise_has_the_asked_spread() {
        let p = UavParams::default();
        let noise = ProcessNoise::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let s = UavState { v: 10.0, ..Default::default() };
        let nominal = step(&s, &Control::default(), &p);
        let n = 20_000;
        let mut sum2 = 0.0;
        for _ in 0..n {
            let m = step_noisy(&s, &Control::default(), &p, &noise, &mut rng);
            sum2 += (m.x - nominal.x).powi(2);
        }
        let sd = (sum2 / n as f64).sqrt();
        assert!((sd - 0.05).abs() < 0.002, "sd = {sd}");
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0, -3.2, 0.0, 3.2, 7.0, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -std::f64::consts::PI && w <= std::f64::consts::PI);
            assert!(
                ((a - w) / std::f64::consts::TAU).fract().abs() < 1e-9
                    || (1.0 - ((a - w) / std::f64::consts::TAU).fract().abs()) < 1e-9
            );
        }
    }
}
