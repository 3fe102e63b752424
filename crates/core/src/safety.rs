//! The safety layer (`[safety] min_separation`, off by default): a filter on each UAV's
//! NBO control that keeps every pair of live UAVs at least `min_separation` apart in
//! continuous time.
//!
//! **The invariant.** A UAV's *fallback* at tick k is the path it flies if it brakes from
//! now on (f = −f_max, φ = 0, so straight on, 2.5 m/s slower per tick, to a stop). Its
//! segment to k + 1 is already fixed by its state (explicit Euler: the control of tick k
//! first moves it between k + 1 and k + 2). The layer keeps every pair's fallbacks apart:
//!
//! - braking leaves a UAV's fallback as it was, so braking is always allowed;
//! - any other control u is allowed only if the fallback it leads to (the fixed segment,
//!   the segment u sets, then braking) stays clear of *every* fallback the other UAV may
//!   have after this tick, whatever control it picks: from its state of tick k, an
//!   annular sector (its speed after the tick in [v − 2.5, v + 2.5], its heading within
//!   its turn rate); from a state `age` ticks old (lost or late), the same sector widened
//!   by everything the missed ticks could have done (speed, heading and position, with
//!   their noise; see [`Reach`]), and never more than the disc growing at the fastest the
//!   UAV can go until it brakes.
//!
//! Of each pair, only one makes that full check at a tick. The other checks only against
//! the first's *braking* fallback (its state of this tick fixes it), when it has that
//! state. Which is which is a hash of the tick and the two indices ([`checks_fully`]),
//! which both compute alike. If both brake, their fallbacks are last tick's, which were clear; if the full
//! checker moves, its check covered every choice of the other; if only the other moves,
//! its check covered the one fallback the braking one has. So the fallbacks stay apart by
//! induction from the first tick, and a UAV's actual path is its fallback's first tick at
//! every tick. "Apart" is `min_separation` plus both UAVs' noise margin, or, for a pair the
//! noise has already brought closer than that, no closer than the pair's braking fallbacks
//! are now: such a pair may open up again instead of braking for good. The order changes
//! from tick to tick so that neither of a stuck pair waits on the other for ever.
//!
//! **Obstacles.** A static obstacle is a neighbour that always brakes and never moves: a
//! control is allowed only if the fallback it leads to keeps half `min_separation` (the UAV
//! taken as a disc of that radius; ours) plus one UAV's noise margin from every obstacle,
//! measured over the fallback's straight segments ([`Obstacle::polyline_clearance`]).
//! Braking keeps the fallback, so it stays allowed; noise moves the next fallback by at
//! most the margin, and the signed distance is 1-Lipschitz, so every segment the UAV flies
//! keeps at least half `min_separation`. A UAV the noise has brought closer keeps what its
//! braking fallback has, as a pair does. In wind a braking UAV drifts on, so its fallback
//! never stops: the scenario refuses obstacles with the layer in wind.
//!
//! **What it assumes.** Every UAV runs the layer (the centralized planner runs it for
//! all); the nominal kinematics, whose bounds (v ∈ [v_min, v_max] with
//! v_min = 0, |f| ≤ f_max, |φ| ≤ φ_max) every control is clamped to; at tick 0 the
//! fallbacks are clear (UAVs start at rest, or far enough apart); a UAV's state has been
//! received at least once by every UAV that could reach it; a UAV whose control does not
//! come in time brakes (the world applies the brake to a UAV that missed its control
//! when the layer is on, as an autopilot watchdog would); and per-tick process noise
//! bounded by `noise_sigmas` standard deviations (the world cuts its draws there when the
//! layer is on). One tick of that noise moves a fallback by at most [`Filter::noise_margin`],
//! which every check adds, for both UAVs. A pair that stays closer than that for many
//! ticks (braking together, say) has its noise margin eroded once per tick; that case is
//! not covered, and the tests measure it.

use crate::error::FieldError;
use serde::{Deserialize, Serialize};

use crate::kinematics::{step, Control, ProcessNoise, UavParams, UavState};
use crate::obstacle::Obstacle;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetySection {
    /// No two live UAVs come closer than this (m), in continuous time. 0: the layer is off.
    pub min_separation: f64,
    /// With the layer on, every process-noise draw is cut at this many standard deviations:
    /// the noise bound the guarantee assumes.
    pub noise_sigmas: f64,
    /// How the layer filters NBO's control. `fallback` (the default) is the one with the
    /// guarantee; `cbf` is the alternative it was measured against.
    pub method: SafetyMethod,
}

/// The safety layer's method.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafetyMethod {
    /// Keep every pair's braking fallbacks apart against everything the other may do: the
    /// guarantee of this module.
    #[default]
    Fallback,
    /// A discrete control-barrier-function filter, h = d² − D² with D = `min_separation`
    /// plus the noise margin, kept at h(k + 2) ≥ (1 − γ) h(k + 1) (γ = 0.5, ours) with each
    /// neighbour coasting from its last state: the textbook filter, with no guarantee under
    /// the bounded thrust, the control lag or loss. It is here to be measured against.
    Cbf,
}

impl Default for SafetySection {
    fn default() -> Self {
        SafetySection { min_separation: 0.0, noise_sigmas: 3.0, method: SafetyMethod::Fallback }
    }
}

impl SafetySection {
    pub fn on(&self) -> bool {
        self.min_separation > 0.0
    }

    pub fn validate(&self) -> Result<(), FieldError> {
        if !self.min_separation.is_finite() || !(0.0..=1000.0).contains(&self.min_separation) {
            return Err(FieldError::new("safety.min_separation", "must lie in [0, 1000] metres"));
        }
        if !self.noise_sigmas.is_finite() || !(0.5..=10.0).contains(&self.noise_sigmas) {
            return Err(FieldError::new("safety.noise_sigmas", "must lie in [0.5, 10]"));
        }
        Ok(())
    }
}

/// What a UAV knows of another live UAV when it decides tick k.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Seen {
    /// Its state of tick k; its control of tick k is unknown.
    Now(UavState),
    /// Its last state heard, `age` ≥ 1 ticks old.
    Stale(UavState, u64),
}

/// Another live UAV as the filter takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Other {
    pub seen: Seen,
    /// Its own filter checks this tick against every move of this UAV
    /// (`!checks_fully(tick, me, it)`), so this UAV need only keep clear of the fallback it
    /// has if it brakes, when its state is this tick's.
    pub covers: bool,
}

impl Other {
    /// One that this UAV checks against everything it may do.
    pub fn full(seen: Seen) -> Other {
        Other { seen, covers: false }
    }
}

/// Of the pair (`a`, `b`) deciding tick `tick`, whether `a` is the one that checks against
/// everything the other may do; the other checks only against `a`'s braking fallback. Both
/// get the same answer from the tick and the two indices. The order is a hash of the
/// three, so it changes from tick to tick, and neither of a pair that is stuck waits for
/// the other for ever.
pub fn checks_fully(tick: u64, a: usize, b: usize) -> bool {
    let (lo, hi) = (a.min(b) as u64, a.max(b) as u64);
    let mut z = tick.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ lo.wrapping_mul(0xbf58_476d_1ce4_e5b9) ^ hi.rotate_left(32);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    let lo_first = (z ^ (z >> 31)) & 1 == 0;
    (a < b) == lo_first
}

/// Samples per tick when paths are compared; between samples a margin covers the motion.
const SAMPLES: usize = 10;

/// The safety filter of one run.
#[derive(Clone, Debug)]
pub struct Filter {
    kin: UavParams,
    d: f64,
    noise_margin: f64,
    /// One tick of noise, for the ticks a stale state has missed.
    drift: Drift,
    method: SafetyMethod,
    /// Static obstacles: every fallback keeps `obstacle_need` from each.
    obstacles: Vec<Obstacle>,
    /// Half `min_separation` (the UAV taken as a disc of that radius) and one UAV's noise
    /// margin.
    obstacle_need: f64,
}

/// The brake: full deceleration, wings level.
pub fn brake(kin: &UavParams) -> Control {
    Control { climb: 0.0, f: -kin.f_max, phi: 0.0 }
}

/// A fallback's knots and the speed over each tick (see [`fallback`]).
type Knots = (Vec<[f64; 2]>, Vec<f64>);

/// The knots of a fallback: the positions at τ = 0, dt, 2 dt, … from `s` flying `u` for one
/// tick and braking after, to a stop (the last knot repeats); and the speed over each tick.
fn fallback(s: &UavState, u: Control, kin: &UavParams) -> Knots {
    let mut pos = vec![s.pos()];
    let mut speed = vec![s.v];
    let mut cur = step(s, &u, kin);
    let b = brake(kin);
    for _ in 0..64 {
        pos.push(cur.pos());
        if cur.v <= 0.0 {
            break;
        }
        speed.push(cur.v);
        cur = step(&cur, &b, kin);
    }
    speed.push(0.0);
    (pos, speed)
}

/// The distance flown from the start of a tick at speed `v0` and braking from the next
/// tick on, after `t` seconds.
fn braking_distance_at(v0: f64, t: f64, kin: &UavParams) -> f64 {
    let (mut v, mut r, mut left) = (v0, 0.0, t.max(0.0));
    while left > 0.0 && v > 0.0 {
        let h = left.min(kin.dt);
        r += v * h;
        left -= h;
        v = (v - kin.f_max * kin.dt).max(0.0);
    }
    r
}

/// √(x² + y²), without `hypot`'s guard against overflow, which no distance here needs and
/// which made it the check's costliest call.
fn len(x: f64, y: f64) -> f64 {
    (x * x + y * y).sqrt()
}

/// Distance from `q` to the annular sector around `c` with radii [r0, r1] and headings
/// [a0, a1] (a1 − a0 ≥ 2π: the whole annulus). The tests' reference for [`Sector`].
#[cfg(test)]
fn sector_distance(q: [f64; 2], c: [f64; 2], r0: f64, r1: f64, a0: f64, a1: f64) -> f64 {
    let (dx, dy) = (q[0] - c[0], q[1] - c[1]);
    let rho = dx.hypot(dy);
    let radial = (r0 - rho).max(rho - r1).max(0.0);
    if a1 - a0 >= std::f64::consts::TAU || rho == 0.0 {
        return radial;
    }
    let mid = 0.5 * (a0 + a1);
    let off = crate::kinematics::wrap_angle(dy.atan2(dx) - mid).abs();
    if off <= 0.5 * (a1 - a0) {
        return radial;
    }
    // Outside the headings: the nearest point is on one of the two edges.
    let edge = |a: f64| {
        let (u0, u1) = (a.cos(), a.sin());
        let along = (dx * u0 + dy * u1).clamp(r0, r1);
        (dx - along * u0).hypot(dy - along * u1)
    };
    edge(a0).min(edge(a1))
}

/// A sector's headings [a0, a1] as unit vectors, for [`Sector::distance`], which is
/// [`sector_distance`] without a trigonometric call per point: the clearance samples each
/// reach about a hundred times a check.
#[derive(Clone, Copy, Debug)]
struct Sector {
    /// The whole annulus (the headings span a turn or more).
    full: bool,
    mid: [f64; 2],
    cos_half: f64,
    edges: [[f64; 2]; 2],
}

impl Sector {
    fn new(a0: f64, a1: f64) -> Sector {
        let mid = 0.5 * (a0 + a1);
        Sector {
            full: a1 - a0 >= std::f64::consts::TAU,
            mid: [mid.cos(), mid.sin()],
            cos_half: (0.5 * (a1 - a0)).cos(),
            edges: [[a0.cos(), a0.sin()], [a1.cos(), a1.sin()]],
        }
    }

    /// The distance from `q` to the annular sector of centre `c`, radii [r0, r1] and these
    /// headings. Inside the headings when the angle to the middle heading is at most half
    /// the span: cos(angle) ≥ cos(half), as the span is under a turn.
    fn distance(&self, q: [f64; 2], c: [f64; 2], r0: f64, r1: f64) -> f64 {
        let (dx, dy) = (q[0] - c[0], q[1] - c[1]);
        let rho = len(dx, dy);
        let radial = (r0 - rho).max(rho - r1).max(0.0);
        if self.full || rho == 0.0 || dx * self.mid[0] + dy * self.mid[1] >= self.cos_half * rho {
            return radial;
        }
        let edge = |u: [f64; 2]| {
            let along = (dx * u[0] + dy * u[1]).clamp(r0, r1);
            len(dx - along * u[0], dy - along * u[1])
        };
        edge(self.edges[0]).min(edge(self.edges[1]))
    }
}

/// One tick of process noise, cut at the layer's bound: how far it can move a position,
/// a speed and a heading.
#[derive(Clone, Copy, Debug, Default)]
struct Drift {
    pos: f64,
    speed: f64,
    heading: f64,
    /// Wind: the known mean's displacement in a tick (m), and how far the rest of the wind
    /// (the gust, cut at the layer's bound) can move a UAV in a tick (m). The wind is one
    /// field over the swarm, so it moves no distance between UAVs heard this tick; it
    /// moves a stale state, which missed it.
    wind: [f64; 2],
    gust: f64,
}

impl Drift {
    /// A state seen `age` ticks ago, moved on by the mean wind of the ticks it missed.
    fn blown(&self, s: UavState, age: u64) -> UavState {
        let a = age as f64;
        UavState { x: s.x + a * self.wind[0], y: s.y + a * self.wind[1], ..s }
    }
}

/// `|e^{iθ} − 1|` for every |θ| up to `theta`: how far a heading error of at most `theta`
/// moves a unit vector.
fn chord(theta: f64) -> f64 {
    2.0 * (0.5 * theta.min(std::f64::consts::PI)).sin()
}

/// Where another UAV may be, τ seconds after tick k: every fallback it may have after tick k.
///
/// From its state `s` of tick k − a (a = 0: this tick's), the controls of ticks k − a … k
/// are unknown, and so is the noise of the a ticks before k. Each of those ticks widens its
/// speed by ±(2.5 m/s + the speed noise), its heading by its turn rate at the lowest speed
/// it may have (+ the heading noise), and moves its position away from coasting (speed and
/// heading of `s`, held) by at most what those speed and heading errors fly in a tick (+ the
/// position noise). So it is on its segment from k to k + 1 within `e(τ)` of coasting's, and
/// after k + 1 within `e1` of the annular sector around coasting's position at k + 1 that
/// its speed and heading ranges set, braking. For a = 0 that is exactly its fixed segment
/// and the sector. A stale state is also inside the disc around `s` that grows at the
/// fastest it can go until it must have braked; its distance is the larger of the two lower
/// bounds, since both hold.
struct Reach {
    kin: UavParams,
    /// Where it was seen.
    s: [f64; 2],
    /// Coasting's positions at k and k + 1.
    p0: [f64; 2],
    p1: [f64; 2],
    /// How far it may be from coasting's position at k, and at k + 1.
    e0: f64,
    e1: f64,
    /// Its speed range over the tick k → k + 1, and after it.
    v_seg: f64,
    v: (f64, f64),
    /// Its heading range after the tick.
    sector: Sector,
    /// Stale: the disc's radius at k, its top speed over the tick, and after it.
    disc: Option<(f64, f64, f64)>,
    /// The longest time until it has surely stopped, and the farthest from `s` it can get.
    end: f64,
    reach: f64,
}

impl Reach {
    fn new(seen: Seen, kin: &UavParams, drift: &Drift) -> Reach {
        let (s, age) = match seen {
            Seen::Now(s) => (s, 0),
            Seen::Stale(s, a) => (drift.blown(s, a), a),
        };
        // Each missed tick's position error: the noise's, and the gust's.
        let pos_drift = drift.pos + drift.gust;
        let dv = kin.f_max * kin.dt;
        let turn = |lo: f64| kin.g * kin.dt * kin.phi_max.tan() / lo.max(kin.v_turn_min);
        let dir = [s.heading.cos(), s.heading.sin()];
        // The a unknown ticks before k, with their noise.
        let (mut lo, mut hi, mut theta, mut e) = (s.v, s.v, 0.0f64, 0.0f64);
        let (mut r, mut w) = (0.0f64, s.v);
        let mut j = 0u64;
        while j < age {
            let saturated = lo <= kin.v_min && hi >= kin.v_max && theta >= std::f64::consts::PI && w >= kin.v_max;
            if saturated {
                // Every further tick adds the same: the rest in closed form.
                let left = (age - j) as f64;
                e += left * (kin.dt * ((hi - s.v).max(s.v - lo) + hi * chord(theta)) + pos_drift);
                r += left * (w * kin.dt + pos_drift);
                break;
            }
            e += kin.dt * ((hi - s.v).max(s.v - lo) + hi * chord(theta)) + pos_drift;
            theta += turn(lo) + drift.heading;
            lo = (lo - dv - drift.speed).max(kin.v_min);
            hi = (hi + dv + drift.speed).min(kin.v_max);
            r += w * kin.dt + pos_drift;
            w = (w + dv + drift.speed).min(kin.v_max);
            j += 1;
        }
        // The tick k → k + 1 (its noise is the margin's).
        let at = |n: f64| [s.x + n * s.v * kin.dt * dir[0], s.y + n * s.v * kin.dt * dir[1]];
        let e1 = e + kin.dt * ((hi - s.v).max(s.v - lo) + hi * chord(theta));
        let theta1 = theta + turn(lo);
        let v = ((lo - dv).max(kin.v_min), (hi + dv).min(kin.v_max));
        let p1 = at(age as f64 + 1.0);
        let end = 3.0 * kin.dt + v.1 / kin.f_max;
        let cone_reach = (p1[0] - s.x).hypot(p1[1] - s.y) + e1 + braking_distance_at(v.1, f64::INFINITY, kin);
        let (disc, reach) = if age == 0 {
            (None, cone_reach)
        } else {
            let w1 = (w + dv).min(kin.v_max);
            let disc_reach = r + w * kin.dt + braking_distance_at(w1, f64::INFINITY, kin);
            (Some((r, w, w1)), cone_reach.min(disc_reach))
        };
        Reach {
            kin: *kin,
            s: s.pos(),
            p0: at(age as f64),
            p1,
            e0: e,
            e1,
            // Its speed is at most hi; the bound's point coasts at s.v and its margin grows
            // at (e1 − e0) / dt.
            v_seg: hi.max(s.v + (e1 - e) / kin.dt),
            v,
            sector: Sector::new(s.heading - theta1, s.heading + theta1),
            disc,
            end,
            reach,
        }
    }

    /// The one fallback it has if it brakes at tick k, from its state of tick k.
    fn braking(s: UavState, kin: &UavParams) -> Reach {
        let mut r = Reach::new(Seen::Now(s), kin, &Drift::default());
        let v = (s.v - kin.f_max * kin.dt).max(kin.v_min);
        r.v = (v, v);
        r.sector = Sector::new(s.heading, s.heading);
        r
    }

    /// Its distance from `q` at τ ≥ 0 (a lower bound over everything it may do), and how
    /// fast that bound may shrink then for a `q` at rest (at least the UAV's top speed).
    fn distance(&self, q: [f64; 2], tau: f64) -> (f64, f64) {
        let k = &self.kin;
        let (cone, speed) = if tau <= k.dt {
            let f = tau / k.dt;
            let p = [self.p0[0] + f * (self.p1[0] - self.p0[0]), self.p0[1] + f * (self.p1[1] - self.p0[1])];
            (len(q[0] - p[0], q[1] - p[1]) - (self.e0 + f * (self.e1 - self.e0)), self.v_seg)
        } else {
            let t = tau - k.dt;
            let r0 = braking_distance_at(self.v.0, t, k);
            let r1 = braking_distance_at(self.v.1, t, k);
            let d = self.sector.distance(q, self.p1, r0, r1);
            (d - self.e1, self.v.1)
        };
        let (d, rate) = match self.disc {
            None => (cone, speed),
            Some((r, w, w1)) => {
                let radius = r + w * tau.min(k.dt) + braking_distance_at(w1, tau - k.dt, k);
                let rate = speed.max(if tau <= k.dt { w } else { w1 });
                (cone.max(len(q[0] - self.s[0], q[1] - self.s[1]) - radius), rate)
            }
        };
        (d.max(0.0), rate)
    }
}

impl Filter {
    /// `min_separation` apart, with one tick of noise (cut at `sigmas` σ) covered for both.
    pub fn new(kin: &UavParams, min_separation: f64, noise: &ProcessNoise, sigmas: f64) -> Filter {
        let drift = Drift {
            pos: sigmas * noise.x.hypot(noise.y),
            speed: sigmas * noise.speed,
            heading: sigmas * noise.heading,
            wind: [0.0, 0.0],
            gust: 0.0,
        };
        let noise_margin = 2.0 * Self::noise_margin(kin, noise, sigmas);
        let obstacle_need = 0.5 * (min_separation + noise_margin);
        Filter {
            kin: *kin,
            d: min_separation,
            noise_margin,
            drift,
            method: SafetyMethod::Fallback,
            obstacles: vec![],
            obstacle_need,
        }
    }

    /// The same filter among static obstacles: no fallback comes within half
    /// `min_separation`, plus the noise margin, of one. Calm air only: in wind a braking
    /// UAV drifts on and its fallback never stops (the scenario refuses the two together).
    pub fn with_obstacles(self, obstacles: Vec<Obstacle>) -> Filter {
        Filter { obstacles, ..self }
    }

    /// How far a UAV keeps its fallback from every obstacle (m).
    pub fn obstacle_need(&self) -> f64 {
        self.obstacle_need
    }

    /// The least clearance of the fallback that brakes from `s` on (its path if it brakes
    /// from now), over every obstacle, with the one that gives it; None without obstacles.
    pub fn braking_clearance(&self, s: &UavState) -> Option<(usize, f64)> {
        let (pos, _) = fallback(s, brake(&self.kin), &self.kin);
        self.obstacles.iter().map(|o| o.polyline_clearance(&pos)).enumerate().min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// For each obstacle near enough to matter: its index and the clearance a fallback must
    /// keep from it, `obstacle_need`, or what the braking fallback keeps now if that is less
    /// (one the noise has brought closer may not close further, but may open).
    /// `braking` is the knots of `me`'s braking fallback.
    fn walls(&self, me: &UavState, braking: &[[f64; 2]]) -> Vec<(usize, f64)> {
        if self.obstacles.is_empty() {
            return vec![];
        }
        let kin = &self.kin;
        let longest = kin.v_max * kin.dt + braking_distance_at(kin.v_max, f64::INFINITY, kin);
        self.obstacles
            .iter()
            .enumerate()
            .filter(|(_, o)| o.signed_distance(me.pos()) <= longest + self.obstacle_need + 1.0)
            .map(|(i, o)| (i, self.obstacle_need.min(o.polyline_clearance(braking) - 1e-9)))
            .collect()
    }

    /// Two UAVs farther apart than this at the start of a tick cannot bring their fallbacks
    /// within `min_separation` (with the noise margin): each flies at most a tick at v_max
    /// and brakes to a stop. UAVs farther apart need not hear each other for the layer.
    pub fn interaction_radius(&self) -> f64 {
        let longest = self.kin.v_max * self.kin.dt + braking_distance_at(self.kin.v_max, f64::INFINITY, &self.kin);
        2.0 * longest + self.d + self.noise_margin
    }

    /// The same filter with another method.
    pub fn with_method(self, method: SafetyMethod) -> Filter {
        Filter { method, ..self }
    }

    /// The same filter in wind (`decswarm_core::wind`): `known` is the mean wind it
    /// assumes (m/s), and `bound` how far the actual wind may differ from it in each axis
    /// (m/s; the gust, cut at the layer's σ bound, plus any mean it does not know). A state
    /// heard this tick needs neither, the wind being one field over the swarm; a stale one
    /// is carried on by `known` for each tick it missed, within √2 · `bound` · dt more.
    pub fn with_wind(self, known: [f64; 2], bound: f64) -> Filter {
        let dt = self.kin.dt;
        let drift =
            Drift { wind: [known[0] * dt, known[1] * dt], gust: std::f64::consts::SQRT_2 * bound * dt, ..self.drift };
        Filter { drift, ..self }
    }

    /// How far one tick of noise, cut at `sigmas` σ, can move one UAV's fallback: the
    /// position noise, the heading noise over the longest fallback, and the speed noise over
    /// the braking that follows.
    pub fn noise_margin(kin: &UavParams, noise: &ProcessNoise, sigmas: f64) -> f64 {
        let longest = kin.v_max * kin.dt + braking_distance_at(kin.v_max, 1e9, kin);
        let braking_ticks = (kin.v_max / (kin.f_max * kin.dt)).ceil() + 1.0;
        sigmas * (noise.x.hypot(noise.y) + longest * noise.heading + noise.speed * kin.dt * braking_ticks)
    }

    /// Whether UAV `me`, applying `u` this tick, keeps its fallback clear of every
    /// fallback the others may have after it.
    pub fn safe(&self, me: &UavState, u: Control, others: &[Seen]) -> bool {
        let others: Vec<Other> = others.iter().map(|&o| Other::full(o)).collect();
        let braking = fallback(me, brake(&self.kin), &self.kin);
        self.safe_among(me, u, &self.against(me, &braking, &others), &self.walls(me, &braking.0), &mut 0)
    }

    /// What `me` keeps clear of, and by how much, for each other UAV: its reach, or (when
    /// it covers `me` and its state is this tick's) its braking fallback; by `min_separation`
    /// plus the noise margin, or by what the pair has now if that is less (a pair whose
    /// clearance the noise has eroded keeps what it has and may open it, rather than only
    /// brake).
    /// `mine` is `me`'s braking fallback, `fallback(me, brake)`.
    fn against(&self, me: &UavState, mine: &Knots, others: &[Other]) -> Vec<(Reach, f64)> {
        let kin = &self.kin;
        let need = self.d + self.noise_margin;
        let (pos, speed) = mine;
        others
            .iter()
            .map(|o| {
                let full = Reach::new(o.seen, kin, &self.drift);
                match o.seen {
                    Seen::Now(s) => {
                        let braking = Reach::braking(s, kin);
                        let now = self.clearance(me, pos, speed, &braking, need, f64::NEG_INFINITY);
                        let threshold = need.min(now - 1e-9);
                        (if o.covers { braking } else { full }, threshold)
                    }
                    Seen::Stale(..) => (full, need),
                }
            })
            .collect()
    }

    /// The least clearance, over the samples, between the fallback `pos`/`speed` of `me`
    /// and the reach `r`, less what both may close between samples. It is a lower bound
    /// over `enough` + 1 when the two are too far apart to meet, and it stops as soon as it
    /// is below `stop` (returning a value below `stop`).
    fn clearance(&self, me: &UavState, pos: &[[f64; 2]], speed: &[f64], r: &Reach, enough: f64, stop: f64) -> f64 {
        let kin = &self.kin;
        let longest_mine: f64 = speed.iter().map(|v| v * kin.dt).sum();
        // Far apart: nothing either can fly reaches the other.
        let apart = (me.x - r.s[0]).hypot(me.y - r.s[1]) - longest_mine - r.reach;
        if apart > enough + 1.0 {
            return apart;
        }
        let h = kin.dt / SAMPLES as f64;
        let end = ((pos.len() - 1) as f64 * kin.dt).max(r.end);
        let n = (end / h).ceil() as usize;
        let mut least = f64::INFINITY;
        let mut last: Option<(f64, f64, f64)> = None;
        for i in 0..=n {
            let tau = i as f64 * h;
            let tick = ((tau / kin.dt).floor() as usize).min(pos.len() - 1);
            let f = ((tau - tick as f64 * kin.dt) / kin.dt).clamp(0.0, 1.0);
            let (a, b) = (pos[tick], pos[(tick + 1).min(pos.len() - 1)]);
            let q = [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
            let (dist, rate) = r.distance(q, tau);
            // Over the sample before, the clearance shrinks no faster than L (my speed in
            // that tick, the samples never straddle one, plus the reach's rate), so it is at
            // least (d(τ − h) + d(τ) − L h) / 2 there.
            let bound = match last {
                None => dist,
                Some((d0, rate0, v_me)) => 0.5 * (d0 + dist - h * (v_me + rate0.max(rate))),
            };
            least = least.min(bound);
            if least < stop {
                return least;
            }
            let next_tick = (((tau + 0.5 * h) / kin.dt).floor() as usize).min(pos.len());
            last = Some((dist, rate, speed.get(next_tick).copied().unwrap_or(0.0)));
        }
        least
    }

    /// [`Filter::safe`] against what [`Filter::against`] gives, built once for every
    /// candidate.
    /// `first` is the one that blocked the last candidate, checked first (a UAV that
    /// blocks one candidate mostly blocks the next); it becomes the one that blocks this.
    /// `walls` are [`Filter::walls`]: the fallback keeps each obstacle's clearance first.
    fn safe_among(
        &self,
        me: &UavState,
        u: Control,
        against: &[(Reach, f64)],
        walls: &[(usize, f64)],
        first: &mut usize,
    ) -> bool {
        let kin = &self.kin;
        let (pos, speed) = fallback(me, kin.clamp_control(u), kin);
        if walls.iter().any(|&(i, need)| self.obstacles[i].polyline_clearance(&pos) < need) {
            return false;
        }
        let clear = |k: usize| {
            let (r, threshold) = &against[k];
            self.clearance(me, &pos, &speed, r, *threshold, *threshold) >= *threshold
        };
        let head = (*first).min(against.len().saturating_sub(1));
        let order = std::iter::once(head).chain((0..against.len()).filter(|&k| k != head));
        for k in order.take(against.len()) {
            if !clear(k) {
                *first = k;
                return false;
            }
        }
        true
    }

    /// The control to apply: `nominal` if it is safe; else the safe candidate nearest to
    /// it; else the brake. The flag says whether the layer overrode NBO.
    pub fn filter(&self, me: &UavState, nominal: Control, others: &[Other]) -> (Control, bool) {
        let kin = &self.kin;
        let nominal = kin.clamp_control(nominal);
        if self.method == SafetyMethod::Cbf {
            return self.cbf(me, nominal, others);
        }
        let braking = fallback(me, brake(kin), kin);
        let reaches = self.against(me, &braking, others);
        let walls = self.walls(me, &braking.0);
        let mut first = 0;
        if self.safe_among(me, nominal, &reaches, &walls, &mut first) {
            return (nominal, false);
        }
        let b = brake(kin);
        for c in candidates(nominal, kin) {
            if c != b && self.safe_among(me, c, &reaches, &walls, &mut first) {
                return (c, true);
            }
        }
        (b, true)
    }

    /// The CBF alternative ([`SafetyMethod::Cbf`]): the candidate nearest NBO's control
    /// whose position two ticks on keeps h(k + 2) ≥ (1 − γ) h(k + 1) against every other
    /// UAV coasting from its last state; if none does, the one that violates it least.
    fn cbf(&self, me: &UavState, nominal: Control, others: &[Other]) -> (Control, bool) {
        const GAMMA: f64 = 0.5;
        let kin = &self.kin;
        let big_d = self.d + self.noise_margin;
        // Each other's positions at k + 1 and k + 2, coasting from its last state.
        let coast: Vec<([f64; 2], [f64; 2])> = others
            .iter()
            .map(|o| {
                let (s, age) = match o.seen {
                    Seen::Now(s) => (s, 0),
                    Seen::Stale(s, a) => (self.drift.blown(s, a), a),
                };
                let at = |n: f64| [s.x + n * s.v * kin.dt * s.heading.cos(), s.y + n * s.v * kin.dt * s.heading.sin()];
                (at(age as f64 + 1.0), at(age as f64 + 2.0))
            })
            .collect();
        // How far a control is inside the barrier condition (≥ 0: it holds for everyone).
        let slack = |c: Control| {
            let s1 = step(me, &c, kin);
            let p1 = s1.pos();
            let p2 = step(&s1, &Control::default(), kin).pos();
            coast
                .iter()
                .map(|(q1, q2)| {
                    let h1 = (p1[0] - q1[0]).powi(2) + (p1[1] - q1[1]).powi(2) - big_d * big_d;
                    let h2 = (p2[0] - q2[0]).powi(2) + (p2[1] - q2[1]).powi(2) - big_d * big_d;
                    h2 - (1.0 - GAMMA) * h1
                })
                .fold(f64::INFINITY, f64::min)
        };
        if slack(nominal) >= 0.0 {
            return (nominal, false);
        }
        let mut best = (brake(kin), slack(brake(kin)));
        for c in candidates(nominal, kin) {
            let h = slack(c);
            if h >= 0.0 {
                return (c, true);
            }
            if h > best.1 {
                best = (c, h);
            }
        }
        (best.0, true)
    }
}

/// The controls the layer tries instead of NBO's, nearest first: every thrust of
/// {NBO's, 0, −f_max/2, −f_max} with every bank of {NBO's, 0, ±φ_max/2, ±φ_max}, but NBO's.
fn candidates(nominal: Control, kin: &UavParams) -> Vec<Control> {
    let fs = [nominal.f, 0.0, -0.5 * kin.f_max, -kin.f_max];
    let ps = [nominal.phi, 0.0, 0.5 * kin.phi_max, -0.5 * kin.phi_max, kin.phi_max, -kin.phi_max];
    let mut cands: Vec<Control> =
        fs.iter().flat_map(|&f| ps.iter().map(move |&phi| Control { climb: 0.0, f, phi })).skip(1).collect();
    let cost = |c: &Control| (c.f - nominal.f).abs() / kin.f_max + (c.phi - nominal.phi).abs() / kin.phi_max;
    cands.sort_by(|a, b| cost(a).total_cmp(&cost(b)));
    cands
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uav(x: f64, y: f64, v: f64, heading: f64) -> UavState {
        UavState { z: 0.0, x, y, v, heading }
    }

    fn quiet() -> Filter {
        Filter::new(&UavParams::default(), 5.0, &ProcessNoise { z: 0.0, speed: 0.0, heading: 0.0, x: 0.0, y: 0.0 }, 3.0)
    }

    #[test]
    fn a_fallback_brakes_to_a_stop_straight_on() {
        let kin = UavParams::default();
        let (pos, speed) = fallback(&uav(0.0, 0.0, 20.0, 0.0), Control::default(), &kin);
        // 10 m in the fixed tick, 10 m at the 20 m/s the control kept, then 17.5, 15, … 2.5
        let total: f64 = speed.iter().map(|v| v * kin.dt).sum();
        assert!((total - (10.0 + 10.0 + 0.5 * 70.0)).abs() < 1e-9, "{total}");
        assert!((pos.last().unwrap()[0] - total).abs() < 1e-9);
        assert!(pos.iter().all(|p| p[1] == 0.0), "straight on");
    }

    #[test]
    fn the_precomputed_sector_measures_as_the_trigonometric_one() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for case in 0..20_000 {
            let c = [rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0)];
            let q = [rng.random_range(-100.0..100.0), rng.random_range(-100.0..100.0)];
            let r0 = rng.random_range(0.0..30.0);
            let r1 = r0 + rng.random_range(0.0..30.0);
            let a0 = rng.random_range(-7.0..7.0);
            let a1 = a0 + rng.random_range(0.0..7.0);
            let (want, got) = (sector_distance(q, c, r0, r1, a0, a1), Sector::new(a0, a1).distance(q, c, r0, r1));
            assert!((want - got).abs() <= 1e-9 * want.max(1.0), "case {case}: {got} against {want}");
        }
    }

    #[test]
    fn the_sector_distance_is_exact_inside_and_on_the_edges() {
        let c = [0.0, 0.0];
        assert_eq!(sector_distance([5.0, 0.0], c, 4.0, 6.0, -0.5, 0.5), 0.0);
        assert!((sector_distance([10.0, 0.0], c, 4.0, 6.0, -0.5, 0.5) - 4.0).abs() < 1e-12);
        // straight behind: nearest are the edges' inner ends, 4 m out at ±0.5 rad
        let d = sector_distance([-1.0, 0.0], c, 4.0, 6.0, -0.5, 0.5);
        let want = (4.0 * 0.5f64.cos() + 1.0).hypot(4.0 * 0.5f64.sin());
        assert!((d - want).abs() < 1e-12, "{d} vs {want}");
        assert_eq!(sector_distance([-5.0, 0.0], c, 4.0, 6.0, -4.0, 4.0), 0.0, "the whole annulus");
    }

    #[test]
    fn head_on_at_full_speed_it_turns_or_brakes_and_alone_it_leaves_nbo_be() {
        let f = quiet();
        let me = uav(0.0, 0.0, 20.0, 0.0);
        let other = uav(100.0, 0.0, 20.0, std::f64::consts::PI);
        let go = Control { climb: 0.0, f: 5.0, phi: 0.0 };
        assert_eq!(f.filter(&me, go, &[]), (go, false), "nobody near: NBO's control");
        assert!(!f.safe(&me, go, &[Seen::Now(other)]), "flying on meets the other's braking path");
        let (c, overrode) = f.filter(&me, go, &[Other::full(Seen::Now(other))]);
        assert!(overrode && c != go);
        // far apart, the same control is fine
        let far = uav(400.0, 0.0, 20.0, std::f64::consts::PI);
        assert!(f.safe(&me, go, &[Seen::Now(far)]));
    }

    #[test]
    fn a_stale_neighbour_keeps_growing_until_it_must_have_stopped() {
        let f = quiet();
        let me = uav(0.0, 0.0, 0.0, 0.0);
        let other = uav(60.0, 0.0, 0.0, 0.0);
        let go = Control { climb: 0.0, f: 5.0, phi: 0.0 };
        assert!(f.safe(&me, go, &[Seen::Now(other)]), "both at rest 60 m apart: moving off is fine");
        // heard 6 ticks ago, at rest: it may be at 20 m/s by now and anywhere within reach
        assert!(!f.safe(&me, go, &[Seen::Stale(other, 6)]));
        assert!(f.safe(&me, brake(&UavParams::default()), &[Seen::Stale(uav(400.0, 0.0, 0.0, 0.0), 6)]));
    }

    /// The CBF alternative leaves NBO's control be when nobody is near, and steers off a
    /// head-on course; it keeps no fallback, so it is no guarantee (the sweep measures it).
    #[test]
    fn the_cbf_alternative_acts_on_a_head_on_course() {
        let f = quiet().with_method(SafetyMethod::Cbf);
        let me = uav(0.0, 0.0, 20.0, 0.0);
        let go = Control { climb: 0.0, f: 5.0, phi: 0.0 };
        assert_eq!(f.filter(&me, go, &[]), (go, false));
        let far = uav(400.0, 0.0, 20.0, std::f64::consts::PI);
        assert_eq!(f.filter(&me, go, &[Other::full(Seen::Now(far))]), (go, false));
        let near = uav(60.0, 0.0, 20.0, std::f64::consts::PI);
        let (c, overrode) = f.filter(&me, go, &[Other::full(Seen::Now(near))]);
        assert!(overrode && c != go, "{c:?}");
        // Its weakness: at 30 m the pair crosses between k + 1 and k + 2 (10 m apart at both
        // ticks), so the tick-sampled barrier sees nothing; the fallback filter does.
        let closer = uav(30.0, 0.0, 20.0, std::f64::consts::PI);
        assert_eq!(f.filter(&me, go, &[Other::full(Seen::Now(closer))]), (go, false));
        assert!(quiet().filter(&me, go, &[Other::full(Seen::Now(closer))]).1);
    }

    /// Flies 600 random stale UAVs (ages 0 to 40) through the ticks they missed (any
    /// controls, noise up to the cut, and the wind `known` plus a gust of up to `gust` m/s
    /// in each axis), then any control and the brake, and checks each fallback against the
    /// reach `f` gives it at 201 times: the worst distance outside it (0: inside).
    fn worst_escape(f: &Filter, known: [f64; 2], gust: f64) -> f64 {
        use rand::{Rng, SeedableRng};
        let kin = f.kin;
        let noise = ProcessNoise::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut checked, mut worst) = (0, 0.0f64);
        for case in 0..600 {
            let age = [0u64, 1, 2, 3, 5, 8, 40][case % 7];
            let s0 = uav(0.0, 0.0, rng.random_range(0.0..=kin.v_max), rng.random_range(-3.2..3.2));
            let reach = Reach::new(if age == 0 { Seen::Now(s0) } else { Seen::Stale(s0, age) }, &kin, &f.drift);
            // Extreme controls most of the time: the reach's edges are where they lead.
            let pick = |rng: &mut rand_chacha::ChaCha8Rng, m: f64| {
                if rng.random_bool(0.7) {
                    if rng.random_bool(0.5) {
                        m
                    } else {
                        -m
                    }
                } else {
                    rng.random_range(-m..=m)
                }
            };
            let mut s = s0;
            for _ in 0..age {
                let u = Control { climb: 0.0, f: pick(&mut rng, kin.f_max), phi: pick(&mut rng, kin.phi_max) };
                let mut n = step(&s, &u, &kin);
                n.v = (n.v + pick(&mut rng, f.drift.speed)).clamp(kin.v_min, kin.v_max);
                n.heading += pick(&mut rng, f.drift.heading);
                n.x += pick(&mut rng, 3.0 * noise.x) + (known[0] + pick(&mut rng, gust)) * kin.dt;
                n.y += pick(&mut rng, 3.0 * noise.y) + (known[1] + pick(&mut rng, gust)) * kin.dt;
                s = n;
            }
            let u = Control { climb: 0.0, f: pick(&mut rng, kin.f_max), phi: pick(&mut rng, kin.phi_max) };
            let (pos, speed) = fallback(&s, u, &kin);
            let stop = (pos.len() - 1) as f64 * kin.dt;
            assert!(stop <= reach.end + 1e-9, "case {case}: stops at {stop} s, the reach ends at {}", reach.end);
            for i in 0..=200 {
                let tau = i as f64 * reach.end / 200.0;
                let tick = ((tau / kin.dt).floor() as usize).min(pos.len() - 1);
                let fr = ((tau - tick as f64 * kin.dt) / kin.dt).clamp(0.0, 1.0);
                let (a, b) = (pos[tick], pos[(tick + 1).min(pos.len() - 1)]);
                let q = [a[0] + fr * (b[0] - a[0]), a[1] + fr * (b[1] - a[1])];
                let (d, v) = reach.distance(q, tau);
                worst = worst.max(d);
                let here = speed.get(tick).copied().unwrap_or(0.0);
                assert!(here <= v + 1e-9, "case {case}: flies {here} m/s, the reach says at most {v}");
                let out = (q[0] - reach.s[0]).hypot(q[1] - reach.s[1]) - reach.reach;
                worst = worst.max(out);
                checked += 1;
            }
        }
        assert_eq!(checked, 600 * 201);
        worst
    }

    /// Soundness of the reach: whatever a UAV seen `age` ticks ago did since (any controls,
    /// noise up to the cut), and whatever it does at tick k before braking, its fallback's
    /// position at every τ is inside the reach (distance 0), and no faster than it says.
    #[test]
    fn every_path_a_stale_uav_may_fly_is_inside_its_reach() {
        let f = Filter::new(&UavParams::default(), 5.0, &ProcessNoise::default(), 3.0);
        let worst = worst_escape(&f, [0.0, 0.0], 0.0);
        assert!(worst <= 1e-9, "a path is {worst} m outside its reach");
    }

    /// In wind, the same with the stale ticks blown on by a mean the layer knows and a gust
    /// within the bound it is given; and a gust three times that bound, which the world
    /// never lets happen with the layer on, takes paths outside the reach: the bound is the
    /// guarantee's assumption.
    #[test]
    fn in_wind_a_stale_reach_holds_within_the_gust_bound_and_not_beyond() {
        let base = Filter::new(&UavParams::default(), 5.0, &ProcessNoise::default(), 3.0);
        let (known, bound) = ([-6.0, 2.0], 3.0 * 1.5);
        let f = base.clone().with_wind(known, bound);
        let worst = worst_escape(&f, known, bound);
        assert!(worst <= 1e-9, "within the bound a path is {worst} m outside its reach");
        let beyond = worst_escape(&f, known, 3.0 * bound);
        assert!(beyond > 1.0, "three times the bound takes a path {beyond} m outside");
        let unaware = worst_escape(&base, known, bound);
        assert!(unaware > 1.0, "a layer that ignores the wind lets a stale path {unaware} m out");
    }

    /// A neighbour heard two ticks ago flying away ahead is no longer a disc all around it:
    /// following it at 30 m is allowed, meeting it head on is not.
    #[test]
    fn a_stale_neighbour_flying_away_does_not_block_the_one_behind() {
        let f = quiet();
        let me = uav(0.0, 0.0, 10.0, 0.0);
        let ahead = uav(30.0, 0.0, 20.0, 0.0);
        let coast = Control::default();
        assert!(f.safe(&me, coast, &[Seen::Stale(ahead, 2)]));
        let towards = uav(80.0, 0.0, 20.0, std::f64::consts::PI);
        assert!(!f.safe(&me, coast, &[Seen::Stale(towards, 2)]));
    }

    #[test]
    fn of_each_pair_exactly_one_checks_fully_and_the_order_changes() {
        let mut first = [0, 0];
        for tick in 0..1000 {
            assert_ne!(checks_fully(tick, 3, 8), checks_fully(tick, 8, 3));
            first[checks_fully(tick, 3, 8) as usize] += 1;
        }
        assert!(first[0] > 400 && first[1] > 400, "{first:?}");
    }

    /// Two UAVs at rest 7 m apart, closer than the 5 m + noise margin the layer keeps (the
    /// noise wore it down while both braked), each wanting to fly away from the other. They
    /// were stuck for good when only the brake passed; now the pair keeps what it has, the
    /// one that checks only the other's braking fallback moves off, and they part.
    #[test]
    fn a_pair_the_noise_brought_too_close_parts_instead_of_braking_for_ever() {
        let kin = UavParams::default();
        let f = Filter::new(&kin, 5.0, &ProcessNoise::default(), 3.0);
        let (mut a, mut b) = (uav(0.0, 0.0, 0.0, std::f64::consts::PI), uav(7.0, 0.0, 0.0, 0.0));
        let away = Control { climb: 0.0, f: kin.f_max, phi: 0.0 };
        let mut closest = f64::INFINITY;
        for tick in 0..20 {
            let a_covers_b = checks_fully(tick, 0, 1);
            let (ua, _) = f.filter(&a, away, &[Other { seen: Seen::Now(b), covers: !a_covers_b }]);
            let (ub, _) = f.filter(&b, away, &[Other { seen: Seen::Now(a), covers: a_covers_b }]);
            (a, b) = (step(&a, &ua, &kin), step(&b, &ub, &kin));
            closest = closest.min((a.x - b.x).hypot(a.y - b.y));
        }
        assert!(closest >= 7.0 - 1e-9, "they came closer: {closest}");
        assert!((b.x - a.x) > 50.0, "still stuck: {} m apart", b.x - a.x);
        // Without the order (both check everything), only the brake passes.
        let (c, _) = f.filter(
            &uav(0.0, 0.0, 0.0, std::f64::consts::PI),
            away,
            &[Other::full(Seen::Now(uav(7.0, 0.0, 0.0, 0.0)))],
        );
        assert_eq!(c, brake(&kin));
    }

    /// Two UAVs flying at each other, each applying the filter to a control that would
    /// collide, from the states both see, never come within 5 m in continuous time.
    #[test]
    fn two_filtered_uavs_never_close_below_the_separation() {
        let kin = UavParams::default();
        let f = quiet();
        for (y_off, heading_b) in [(0.0, std::f64::consts::PI), (3.0, 3.0), (-20.0, 2.5), (10.0, -2.0)] {
            let mut a = uav(0.0, 0.0, 20.0, 0.0);
            let mut b = uav(150.0, y_off, 20.0, heading_b);
            let mut closest = f64::INFINITY;
            for tick in 0..80 {
                // NBO's stand-in: aim at the other's position, full throttle
                let aim = |s: &UavState, t: &UavState| {
                    let e = crate::kinematics::wrap_angle((t.y - s.y).atan2(t.x - s.x) - s.heading);
                    Control { climb: 0.0, f: kin.f_max, phi: e.clamp(-kin.phi_max, kin.phi_max) }
                };
                // Each tick one of the two checks against everything the other may do and
                // the other only against its braking fallback, as on board.
                let a_covers_b = checks_fully(tick, 0, 1);
                let (ua, _) = f.filter(&a, aim(&a, &b), &[Other { seen: Seen::Now(b), covers: !a_covers_b }]);
                let (ub, _) = f.filter(&b, aim(&b, &a), &[Other { seen: Seen::Now(a), covers: a_covers_b }]);
                let (na, nb) = (step(&a, &ua, &kin), step(&b, &ub, &kin));
                let d0 = [a.x - b.x, a.y - b.y];
                let d1 = [na.x - nb.x, na.y - nb.y];
                for i in 0..=100 {
                    let s = i as f64 / 100.0;
                    closest = closest.min((d0[0] + s * (d1[0] - d0[0])).hypot(d0[1] + s * (d1[1] - d0[1])));
                }
                (a, b) = (na, nb);
            }
            assert!(closest >= 5.0, "offset {y_off}, heading {heading_b}: closest {closest}");
        }
    }

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Obstacle {
        Obstacle::Polygon(crate::obstacle::Polygon::new(vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]).unwrap())
    }

    /// Three UAVs that fly full throttle at goals beyond or beside obstacles, with noise cut
    /// at the layer's bound, the layer filtering each against the obstacles and the other
    /// two: the least clearance over every tick's segment, and whether any arrived.
    fn fly_among(obstacles: &[Obstacle], goals: [[f64; 2]; 3], layer: bool) -> (f64, bool) {
        use rand::SeedableRng;
        let kin = UavParams::default();
        let noise = ProcessNoise::default();
        let f = Filter::new(&kin, 5.0, &noise, 3.0).with_obstacles(obstacles.to_vec());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut uavs = [uav(0.0, -12.0, 0.0, 0.0), uav(0.0, 0.0, 0.0, 0.0), uav(0.0, 12.0, 0.0, 0.0)];
        let (mut least, mut arrived) = (f64::INFINITY, false);
        for tick in 0..200 {
            let next: Vec<UavState> = (0..3)
                .map(|i| {
                    let (s, g) = (uavs[i], goals[i]);
                    let e = crate::kinematics::wrap_angle((g[1] - s.y).atan2(g[0] - s.x) - s.heading);
                    let aim = Control { climb: 0.0, f: kin.f_max, phi: e.clamp(-kin.phi_max, kin.phi_max) };
                    let others: Vec<Other> = (0..3)
                        .filter(|&j| j != i)
                        .map(|j| Other { seen: Seen::Now(uavs[j]), covers: !checks_fully(tick, i, j) })
                        .collect();
                    let u = if layer { f.filter(&s, aim, &others).0 } else { aim };
                    crate::kinematics::step_noisy_cut(&s, &u, &kin, &noise, &mut rng, Some(3.0))
                })
                .collect();
            for (a, b) in uavs.iter().zip(&next) {
                for o in obstacles {
                    least = least.min(o.segment_clearance(a.pos(), b.pos()));
                }
            }
            uavs.copy_from_slice(&next);
            arrived |= uavs.iter().zip(&goals).any(|(s, g)| (s.x - g[0]).hypot(s.y - g[1]) < 5.0);
        }
        (least, arrived)
    }

    #[test]
    fn no_filtered_uav_enters_an_obstacle() {
        type Case = (&'static str, Vec<Obstacle>, [[f64; 2]; 3]);
        let cases: [Case; 4] = [
            // a corridor 14 m wide between two walls, the goals beyond it
            ("corridor", vec![rect(60.0, 7.0, 200.0, 60.0), rect(60.0, -60.0, 200.0, -7.0)], [[260.0, 0.0]; 3]),
            // a gap of 4 m, narrower than the 24 m line abreast and than two UAVs' 5 m
            (
                "narrow gap",
                vec![rect(80.0, 2.0, 90.0, 200.0), rect(80.0, -200.0, 90.0, -2.0)],
                [[200.0, -10.0], [200.0, 0.0], [200.0, 10.0]],
            ),
            // a disc straight ahead of every UAV
            (
                "disc ahead",
                vec![Obstacle::Circle { center: [90.0, 0.0], radius: 25.0 }],
                [[200.0, -12.0], [200.0, 0.0], [200.0, 12.0]],
            ),
            // goals 1 m from a wall, and one inside the disc by its side
            (
                "near the goals",
                vec![rect(150.0, -40.0, 170.0, 40.0), Obstacle::Circle { center: [140.0, 60.0], radius: 8.0 }],
                [[149.0, -10.0], [149.0, 10.0], [140.0, 60.0]],
            ),
        ];
        for (name, obstacles, goals) in cases {
            let (with, arrived) = fly_among(&obstacles, goals, true);
            assert!(with >= 2.5, "{name}: with the layer a UAV came {with:.3} m from an obstacle (need ≥ 2.5)");
            let (without, _) = fly_among(&obstacles, goals, false);
            assert!(
                without < 0.0,
                "{name}: without the layer no UAV entered an obstacle ({without:.3} m): the case tests nothing"
            );
            if name == "corridor" {
                assert!(arrived, "{name}: the corridor is wide enough to fly through");
            }
        }
    }

    #[test]
    fn the_braking_clearance_is_the_fallbacks() {
        let f = quiet().with_obstacles(vec![Obstacle::Circle { center: [30.0, 0.0], radius: 5.0 }]);
        // at rest: its position; at 10 m/s east: 5 m this tick, then 3.75, 2.5, 1.25 braking
        let (i, c) = f.braking_clearance(&uav(0.0, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!((i, c), (0, 25.0));
        let (_, c) = f.braking_clearance(&uav(0.0, 0.0, 10.0, 0.0)).unwrap();
        assert!(c < 25.0 && c > 10.0, "{c}");
        assert!(quiet().braking_clearance(&uav(0.0, 0.0, 0.0, 0.0)).is_none());
    }
}
