//! Wind (ours; the thesis's world is calm): a mean wind plus gusts, added to every UAV's
//! ground velocity.
//!
//! ```text
//! p⁺ = p + (V·cos θ + w_x(k))·T        q⁺ = q + (V·sin θ + w_y(k))·T
//! w(k) = mean + g(k)
//! ```
//!
//! The gust g is an Ornstein–Uhlenbeck process in each axis, with stationary standard
//! deviation `gust_sigma` and correlation time `gust_tau_s`, sampled exactly at the ticks:
//! g(k + 1) = a·g(k) + σ·√(1 − a²)·n(k), a = exp(−T / τ), n ~ N(0, 1), starting from its
//! stationary law. It is one field over the whole swarm at a tick: the swarm is taken to
//! be small against a gust's extent (ours, and an assumption: turbulence that differs
//! between UAVs is not modelled).
//!
//! A uniform wind moves every UAV by the same vector, so it changes no distance between
//! two UAVs: the NBO collision term and the neighbour-scoped exchange's lists hold under
//! any mean and gust, and so does the safety layer for a state heard this tick. A stale
//! state missed the wind of the ticks since; the layer carries it on by the mean wind it
//! knows and widens it by the gust's bound, which the world keeps to (the gust is cut at
//! `[safety] noise_sigmas` σ when the layer is on, as the noise is). What the wind changes
//! besides is where the UAVs are against the ground: their goals, and anything fixed.
//!
//! The draws come from their own generator, seeded from the run's seed, so the process
//! noise draws the same with or without wind, and a run with it is reproducible.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::FieldError;
use crate::kinematics::gauss;

/// `[world.wind]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindSection {
    /// The mean wind (m/s), east and north.
    pub mean: [f64; 2],
    /// The gust's stationary standard deviation in each axis (m/s).
    pub gust_sigma: f64,
    /// The gust's correlation time (s).
    pub gust_tau_s: f64,
}

impl Default for WindSection {
    fn default() -> Self {
        WindSection { mean: [0.0, 0.0], gust_sigma: 0.0, gust_tau_s: 5.0 }
    }
}

/// The strongest wind or gust σ a scenario may ask for (m/s).
pub const MAX_WIND: f64 = 100.0;

impl WindSection {
    /// Whether there is any wind.
    pub fn on(&self) -> bool {
        self.mean != [0.0, 0.0] || self.gust_sigma > 0.0
    }

    /// The range checks, each naming its key under `world.wind`.
    pub fn validate(&self) -> Result<(), FieldError> {
        for (i, w) in self.mean.iter().enumerate() {
            if !(-MAX_WIND..=MAX_WIND).contains(w) {
                return Err(FieldError::new(
                    format!("world.wind.mean[{i}]"),
                    format!("is {}; expected m/s within ±{MAX_WIND}", crate::error::short(*w)),
                ));
            }
        }
        if !(0.0..=MAX_WIND).contains(&self.gust_sigma) {
            return Err(FieldError::new(
                "world.wind.gust_sigma",
                format!("is {}; expected m/s from 0 to {MAX_WIND}", crate::error::short(self.gust_sigma)),
            ));
        }
        if !(self.gust_tau_s > 0.0 && self.gust_tau_s <= 1e5) {
            return Err(FieldError::new(
                "world.wind.gust_tau_s",
                format!("is {}; expected seconds in (0, 100000]", crate::error::short(self.gust_tau_s)),
            ));
        }
        Ok(())
    }

    /// The wind over a run with step `dt`, seeded from the run's seed. With `cut`, the
    /// gust is held within ±cut·σ in each axis (the safety layer's bound, as the noise's
    /// draws are cut); the draws are the same, only the process's tails are clamped.
    pub fn field(&self, seed: u64, dt: f64, cut: Option<f64>) -> WindField {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7769_6e64); // "wind"
        let a = (-dt / self.gust_tau_s).exp();
        let gust = [gauss(&mut rng, self.gust_sigma), gauss(&mut rng, self.gust_sigma)];
        let limit = cut.map_or(f64::INFINITY, |c| c * self.gust_sigma);
        let mut f = WindField { w: *self, a, gust, rng, limit };
        f.clamp();
        f
    }
}

/// The wind of each tick, in tick order: [`WindSection::field`] starts it at tick 0.
#[derive(Clone, Debug)]
pub struct WindField {
    w: WindSection,
    a: f64,
    gust: [f64; 2],
    rng: ChaCha8Rng,
    /// The gust's bound in each axis (infinite: none).
    limit: f64,
}

impl WindField {
    /// The wind at the present tick (m/s).
    pub fn now(&self) -> [f64; 2] {
        [self.w.mean[0] + self.gust[0], self.w.mean[1] + self.gust[1]]
    }

    /// Moves the field on to the next tick.
    pub fn advance(&mut self) {
        let s = self.w.gust_sigma * (1.0 - self.a * self.a).sqrt();
        for x in self.gust.iter_mut() {
            *x = self.a * *x + gauss(&mut self.rng, s);
        }
        self.clamp();
    }

    fn clamp(&mut self) {
        for x in self.gust.iter_mut() {
            *x = x.clamp(-self.limit, self.limit);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(xs: &[f64]) -> (f64, f64) {
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        (m, (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt())
    }

    /// The gust has its σ, its lag-one correlation exp(−T/τ), the mean on top, and the
    /// same draws from the same seed.
    #[test]
    fn gusts_have_their_sigma_and_correlation_and_reproduce() {
        let w = WindSection { mean: [3.0, -1.0], gust_sigma: 2.0, gust_tau_s: 4.0 };
        let mut f = w.field(9, 0.5, None);
        let xs: Vec<f64> = (0..200_000)
            .map(|_| {
                let x = f.now()[0];
                f.advance();
                x
            })
            .collect();
        let (m, s) = stats(&xs);
        assert!((m - 3.0).abs() < 0.1 && (s - 2.0).abs() < 0.05, "mean {m}, sd {s}");
        let c: f64 = xs.windows(2).map(|p| (p[0] - m) * (p[1] - m)).sum::<f64>() / ((xs.len() - 1) as f64 * s * s);
        assert!((c - (-0.5f64 / 4.0).exp()).abs() < 0.01, "lag-one correlation {c}");
        let mut g = w.field(9, 0.5, None);
        let again: Vec<f64> = (0..100)
            .map(|_| {
                let x = g.now()[0];
                g.advance();
                x
            })
            .collect();
        assert_eq!(again, xs[..100]);
    }

    #[test]
    fn calm_is_calm_and_bad_values_name_their_key() {
        let w = WindSection { gust_sigma: 1.0, ..WindSection::default() };
        assert!(!WindSection::default().on() && w.on());
        let mut calm = WindSection::default().field(1, 0.5, None);
        calm.advance();
        assert_eq!(calm.now(), [0.0, 0.0]);
        let mut cut = w.field(3, 0.5, Some(2.0));
        for _ in 0..10_000 {
            assert!(cut.now().iter().all(|g| g.abs() <= 2.0), "the gust stays within 2 σ");
            cut.advance();
        }
        assert_eq!(WindSection { gust_tau_s: 0.0, ..w }.validate().unwrap_err().key, "world.wind.gust_tau_s");
        assert_eq!(WindSection { mean: [0.0, 1e3], ..w }.validate().unwrap_err().key, "world.wind.mean[1]");
    }
}
