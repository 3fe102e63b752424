//! Neighbour-scoped state exchange: which other UAVs a UAV must hear at a tick, and which
//! it must already be subscribed to so that it never misses one.
//!
//! A UAV's decision depends on another UAV only through the NBO collision term (zero beyond
//! `d_coll + smoothing`) and the safety layer. Over the horizon's H steps two UAVs close by
//! at most 2·v_max·H·dt, so a UAV farther than the *reach*
//! `R = 2·v_max·H·dt + d_coll + smoothing` cannot change the other's control: the joint
//! problem separates. The *use* radius of UAV i is what its neighbourhood takes, capped at
//! the reach:
//!
//! - `nearest` (the thesis): every UAV within the nearest one's distance plus
//!   `d_coll + smoothing` (ours), so that a nearest one lost on a faulty link leaves the
//!   next ones;
//! - a radius r: r;
//! - `inf`: the reach;
//!
//! and, with the safety layer on, at least the distance within which two fallbacks can meet.
//!
//! The *watch* list of i holds every UAV that can be within its use at the next L ticks
//! (the *lead*). The kinematics move a UAV by its present speed and heading (explicit
//! Euler: a control first moves it a tick later), so where a UAV will be at tick k + 1 is
//! fixed at tick k but for the position noise ([`next_position`]). From there, over the rest
//! of the lead, it moves at most b = L times the noise's cut (6 σ, which the world's draws
//! are cut at in a scoped run) plus the flight of every tick after the first at the most
//! speed it can reach (growing by f_max·dt + δv a tick, capped at v_max; δv the speed
//! noise's cut): in lockstep (L = 1) b = 0.42 m whatever the speed, in realtime (L = 2)
//! 0.85 m plus one tick of flight. So the pair's distance at any tick of the lead differs
//! from the distance e_ij between the two next positions by at most b_i + b_j. The nearest
//! neighbourhood's use radius follows the nearest UAV that i *hears* at tick t (a link
//! fault may hide the nearest of all; the faults are deterministic, so known for
//! t = k … k + L): it is no farther than min over those heard of e_ij + b_i + b_j. A UAV
//! within use at any tick up to k + L was within watch at tick k, which also holds the
//! near list of tick k: the UAV subscribes to it on tick k's navigation, L ticks before it
//! must wait for it. That is the design's guarantee against a subscription declared late.
//!
//! The lead L is 1 tick in lockstep and 2 in realtime (ours). In lockstep one is enough, by
//! causality: UAV i declares the subscription on tick k's navigation before it puts its own
//! state and control, on the same link, and zenoh sends declarations at a higher priority
//! than data and handles them where they arrive (the router's tables change before the
//! next message of that link is routed). The world starts tick k + 1 only once i's control
//! of tick k is in (or i is dead), so UAV j's state of tick k + 1, put after j's navigation
//! of tick k + 1, reaches a router that already routes it to i. With routers on several
//! hosts the same chain holds while the routers form a tree (each logged in to one other,
//! as the user guide's star of host routers is): the declaration travels the one path from i's
//! router to j's, and on each link of it ahead of i's control or of the world's navigation
//! for j, whichever comes that way behind it. A lockstep deadline miss (i's control
//! not in within `step_deadline_ms`) breaks the chain for that UAV, as does the realtime
//! clock, which starts a tick whatever came: realtime takes two ticks of margin instead, a
//! whole tick for the declaration to travel.
//!
//! Why from the next positions: at the peak of a 100-UAV flight the watch list holds 3.1
//! UAVs (the near list 2.4), against 32 with two ticks of flight in any direction (20.8 m
//! at full speed) and 14 with one, and the router pays for every state it delivers and for
//! every subscription declared.
//!
//! What the scope cannot foresee is a link fault injected while the run goes; a UAV then
//! leaves out, for that one tick, a near neighbour it had not subscribed to before the tick
//! (the same in every repetition), and `ErrorReport::late` counts it. A UAV that waited out
//! its neighbour wait on one whose subscription never delivered counts it there too.

use crate::scenario::{Clock, ControlMode, Neighbourhood, StateScope};
use crate::uav::Flight;
use decswarm_core::kinematics::{ProcessNoise, UavParams, UavState};
use decswarm_core::nbo::NboWeights;

/// The scope of one run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scope {
    /// Beyond this, no UAV can change another's control (m).
    pub reach: f64,
    /// The nearest neighbourhood's slack beyond the nearest one (m).
    pub slack: f64,
    pub neighbourhood: Neighbourhood,
    /// The safety layer's interaction distance (0 when it is off).
    pub safety: f64,
    kin: UavParams,
    /// How many ticks ahead of needing a UAV's state a UAV subscribes to it: 1 in
    /// lockstep, 2 in realtime (see the module's doc).
    pub lead: u64,
    /// Position noise over the lead, cut at 6 σ (m).
    noise2: f64,
    /// Speed noise of one tick, cut at 6 σ (m/s).
    speed_noise: f64,
}

/// One UAV's lists at a tick: the UAVs it must hear (`near`) and those it must be
/// subscribed to (`watch`, a superset), both ascending.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Lists {
    pub near: Vec<u32>,
    pub watch: Vec<u32>,
}

/// The world cuts the noise draws at this many σ in a scoped run, so that the watch
/// radius's noise margin is a bound, not a likelihood.
pub const NOISE_CUT: f64 = 6.0;

/// The lead of a clock (see the module's doc).
pub fn lead(clock: Clock) -> u64 {
    match clock {
        Clock::Lockstep => 1,
        Clock::Realtime => 2,
    }
}

impl Scope {
    /// The scope of a run, or None when its UAVs exchange states all to all (`[net]
    /// state_scope = "all"`) or none (centralized: the centre hears every UAV, and the UAVs
    /// take its plan).
    pub fn of(sc: &Flight) -> Option<Scope> {
        // A 3D formation hears every UAV: the scope's reach is the plane model's.
        if sc.net().state_scope == StateScope::All || sc.control == ControlMode::Centralized || sc.mission.three_d() {
            return None;
        }
        let kin = sc.kinematics();
        let w = sc.nbo().weights();
        let n: &ProcessNoise = &sc.uav().noise;
        let lead = lead(sc.clock);
        Some(Scope {
            reach: reach(&kin, &w),
            slack: w.d_coll + w.smoothing,
            neighbourhood: sc.nbo().neighbourhood_radius,
            safety: sc.safety_filter().map_or(0.0, |f| f.interaction_radius()),
            kin,
            lead,
            noise2: lead as f64 * NOISE_CUT * n.x.hypot(n.y),
            speed_noise: NOISE_CUT * n.speed,
        })
    }

    /// The use radius of a UAV whose nearest neighbour it hears is `nearest` metres away.
    pub fn use_radius(&self, nearest: f64) -> f64 {
        let wanted = match self.neighbourhood {
            Neighbourhood::Nearest => nearest + self.slack,
            Neighbourhood::Radius(r) => r,
            Neighbourhood::All => f64::INFINITY,
        };
        wanted.min(self.reach).max(self.safety)
    }

    /// How far a UAV at speed `v` can get over the lead from where it will be next tick
    /// with no noise ([`next_position`], which its state at this tick fixes): the noise of
    /// every tick of the lead, and the flight of every tick after the first at the most
    /// speed it can reach by then.
    pub fn ahead(&self, v: f64) -> f64 {
        let k = &self.kin;
        let mut v = v.clamp(0.0, k.v_max);
        let mut r = self.noise2;
        for _ in 1..self.lead {
            v = (v + k.f_max * k.dt + self.speed_noise).min(k.v_max);
            r += v * k.dt;
        }
        r
    }

    /// Every UAV's lists at tick `tick`, from the live UAVs' states (`None`: dead, in no
    /// list and given none). `hears(i, j, t)`: whether UAV i receives UAV j's state of tick
    /// t (the link faults; deterministic, so known ahead). The nearest neighbourhood's use
    /// radius is the nearest one i *hears*, so that a UAV whose nearest is cut off takes
    /// the next, as with the all-to-all exchange.
    ///
    /// The near list is by the distances at `tick`; the watch list by those between the
    /// positions of the next tick without noise, each grown by its UAV's [`Scope::ahead`],
    /// and holds the near list too.
    pub fn lists(
        &self,
        tick: u64,
        states: &[Option<UavState>],
        hears: &dyn Fn(usize, usize, u64) -> bool,
    ) -> Vec<Lists> {
        self.lists_where(tick, states, hears, &|_| true)
    }

    /// UAV `i`'s lists alone, equal to `lists(…)[i]`: what a UAV needs at start, for the
    /// cost of one UAV's searches instead of N.
    pub fn lists_of(
        &self,
        i: usize,
        tick: u64,
        states: &[Option<UavState>],
        hears: &dyn Fn(usize, usize, u64) -> bool,
    ) -> Lists {
        self.lists_where(tick, states, hears, &|j| j == i).swap_remove(i)
    }

    /// The lists of the UAVs `wanted` picks (the others' are empty).
    fn lists_where(
        &self,
        tick: u64,
        states: &[Option<UavState>],
        hears: &dyn Fn(usize, usize, u64) -> bool,
        wanted: &dyn Fn(usize) -> bool,
    ) -> Vec<Lists> {
        let n = states.len();
        let b: Vec<f64> = states.iter().map(|s| s.map_or(0.0, |s| self.ahead(s.v))).collect();
        let next: Vec<Option<[f64; 2]>> = states.iter().map(|s| s.map(|s| next_position(&s, &self.kin))).collect();
        let nearest = matches!(self.neighbourhood, Neighbourhood::Nearest);
        let mut out = vec![Lists::default(); n];
        let now = Sweep::new(states.iter().map(|s| s.map(|s| [s.x, s.y])).collect());
        let later = Sweep::new(next);
        let (b_min, b_max) = now.alive().map(|j| b[j]).fold((f64::INFINITY, 0.0f64), |(l, h), x| (l.min(x), h.max(x)));
        for i in now.alive().filter(|&i| wanted(i)) {
            let (u, grow) = if !nearest {
                let u = self.use_radius(f64::INFINITY);
                (u, u)
            } else {
                // The nearest one heard at tick t is no farther than the least dist_j + extra_j
                // over those heard then: now by the distances, later by those between the next
                // positions grown by b_i + b_j. The least over all first: it is the least heard
                // when its UAV is heard at t.
                let dist = |j: usize| now.dist(i, j);
                let least_now = |ok: &dyn Fn(usize) -> bool| now.least(i, 0.0, &dist, ok);
                let u = self.use_radius(heard(least_now(&|_| true), least_now, &|j| hears(i, j, tick)));
                let grown = |j: usize| later.dist(i, j) + (b[i] + b[j]);
                let least_later = |ok: &dyn Fn(usize) -> bool| later.least(i, b[i] + b_min, &grown, ok);
                let all = least_later(&|_| true);
                let grow = (tick + 1..=tick + self.lead)
                    .map(|t| self.use_radius(heard(all, least_later, &|j| hears(i, j, t))))
                    .fold(0.0f64, f64::max);
                (u, grow)
            };
            let l = &mut out[i];
            now.within(i, u, |j| {
                if now.dist(i, j) <= u {
                    l.near.push(j as u32);
                }
            });
            l.near.sort_unstable();
            let mut watch = l.near.clone();
            later.within(i, grow + b[i] + b_max, |j| {
                if later.dist(i, j) <= grow + b[i] + b[j] {
                    watch.push(j as u32);
                }
            });
            watch.sort_unstable();
            watch.dedup();
            l.watch = watch;
        }
        out
    }
}

/// The least value over those heard: `all` (the least over every UAV, and which) when its
/// UAV is heard, else the least over the UAVs heard, by `among`.
fn heard(
    all: Option<(f64, usize)>,
    among: impl Fn(&dyn Fn(usize) -> bool) -> Option<(f64, usize)>,
    hears: &dyn Fn(usize) -> bool,
) -> f64 {
    match all {
        Some((v, j)) if hears(j) => v,
        Some(_) => among(hears).map_or(f64::INFINITY, |x| x.0),
        None => f64::INFINITY,
    }
}

/// Points (UAV positions; None: dead) in order of x, for the lists' searches: a UAV
/// farther than r along x is farther than r, so a search walks out from the UAV along x
/// and stops where the x gap passes its bound. The lists are those of comparing every
/// pair (the same distances, computed alike, compared alike), at a fraction of the pairs:
/// a 300-UAV swarm's lists took 3.8–4.3 ms by every pair and take 0.74–0.86 ms so
/// (`cargo bench -p decswarm-mission --bench mission`), on the tick's critical
/// path.
struct Sweep {
    pos: Vec<Option<[f64; 2]>>,
    /// The live points' indices, by x (then index).
    order: Vec<usize>,
    /// Each live point's place in `order`.
    rank: Vec<usize>,
}

/// How much a pruning bound is loosened for the rounding of the sums it compares: pruning
/// less never changes a list.
const SLACK_M: f64 = 1e-6;

impl Sweep {
    fn new(pos: Vec<Option<[f64; 2]>>) -> Sweep {
        let mut order: Vec<usize> = (0..pos.len()).filter(|&i| pos[i].is_some()).collect();
        let x = |i: usize| pos[i].map_or(0.0, |p| p[0]);
        order.sort_by(|&a, &c| x(a).total_cmp(&x(c)).then(a.cmp(&c)));
        let mut rank = vec![usize::MAX; pos.len()];
        for (r, &i) in order.iter().enumerate() {
            rank[i] = r;
        }
        Sweep { pos, order, rank }
    }

    fn alive(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.pos.len()).filter(|&i| self.pos[i].is_some())
    }

    /// The distance between two live points, as every pair's comparison computes it
    /// (`UavState::dist`'s formula); infinite when either is dead.
    fn dist(&self, i: usize, j: usize) -> f64 {
        match (self.pos[i], self.pos[j]) {
            (Some(q), Some(s)) => (q[0] - s[0]).hypot(q[1] - s[1]),
            _ => f64::INFINITY,
        }
    }

    /// Visits the live points other than `i` outward along x on each side while
    /// `go(j, x gap)` says so.
    fn walk(&self, i: usize, mut go: impl FnMut(usize, f64) -> bool) {
        let (r, x) = (self.rank[i], self.pos[i].map_or(0.0, |p| p[0]));
        for &j in self.order[..r].iter().rev() {
            if !go(j, (x - self.pos[j].map_or(0.0, |p| p[0])).abs()) {
                break;
            }
        }
        for &j in &self.order[r + 1..] {
            if !go(j, (x - self.pos[j].map_or(0.0, |p| p[0])).abs()) {
                break;
            }
        }
    }

    /// The least `value(j)` over the live points j ≠ i that `ok` takes, and which (the least
    /// index of equals, as a scan in index order finds), given value(j) ≥ x gap + `floor`.
    fn least(
        &self,
        i: usize,
        floor: f64,
        value: &dyn Fn(usize) -> f64,
        ok: &dyn Fn(usize) -> bool,
    ) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        self.walk(i, |j, gap| {
            if best.is_some_and(|(v, _)| gap + floor > v + SLACK_M) {
                return false;
            }
            if ok(j) {
                let v = value(j);
                if v.is_finite() && best.is_none_or(|(w, k)| v < w || (v == w && j < k)) {
                    best = Some((v, j));
                }
            }
            true
        });
        best
    }

    /// Calls `f` for every live point j ≠ i whose x gap is within `r` (a superset of those
    /// within r).
    fn within(&self, i: usize, r: f64, mut f: impl FnMut(usize)) {
        self.walk(i, |j, gap| {
            if gap > r + SLACK_M {
                return false;
            }
            f(j);
            true
        });
    }
}

/// Where a UAV will be at the next tick, noise aside: its state at this tick fixes it, since
/// the kinematics move a UAV by its present speed and heading (explicit Euler; a control
/// first moves it a tick later). `the_next_position_does_not_depend_on_the_control` holds
/// the kinematics to that.
pub fn next_position(s: &UavState, kin: &UavParams) -> [f64; 2] {
    decswarm_core::kinematics::step(s, &decswarm_core::kinematics::Control::default(), kin).pos()
}

/// The horizon's reach: two UAVs farther apart than this cannot meet within the collision
/// term's support over H steps.
pub fn reach(kin: &UavParams, w: &NboWeights) -> f64 {
    2.0 * kin.v_max * w.horizon as f64 * kin.dt + w.d_coll + w.smoothing
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use decswarm_core::kinematics::{step, Control};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A formation scenario from its TOML text.
    fn sc(text: &str) -> Scenario {
        Scenario::from_toml_str(text).unwrap()
    }

    fn scope(sc: &Scenario) -> Option<Scope> {
        Scope::of(&sc.flight().unwrap())
    }

    fn at(x: f64, y: f64, v: f64) -> Option<UavState> {
        Some(UavState { z: 0.0, x, y, v, heading: 0.0 })
    }

    #[test]
    fn the_default_reach_is_151_m() {
        let s = scope(&Scenario::default()).unwrap();
        assert!((s.reach - 151.0).abs() < 1e-9, "{}", s.reach);
        assert_eq!(s.lead, 1, "lockstep");
        assert!((s.noise2 - 6.0 * 0.05f64.hypot(0.05)).abs() < 1e-12);
        assert_eq!(s.ahead(20.0), s.noise2, "one tick: the next position is known but for the noise");
        assert_eq!(s.ahead(0.0), s.noise2);
        let s = scope(&sc("clock = \"realtime\"\n")).unwrap();
        assert_eq!(s.lead, 2);
        assert!((s.ahead(20.0) - 10.0 - s.noise2).abs() < 1e-9, "the second tick at full speed");
        assert!((s.ahead(0.0) - 1.4 - s.noise2).abs() < 1e-9, "from rest: 2.5 + 0.3 m/s for the second tick");
        assert_eq!(scope(&sc("[net]\nstate_scope = \"all\"\n")), None);
    }

    /// Each neighbourhood, in both clocks (lead 1 and 2), with and without the safety
    /// layer: a label, the scenario and its scope.
    fn every_kind() -> Vec<(String, Scenario, Scope)> {
        let mut out = vec![];
        for neighbourhood in [Neighbourhood::Nearest, Neighbourhood::Radius(60.0), Neighbourhood::All] {
            for clock in [Clock::Lockstep, Clock::Realtime] {
                for safety in [0.0, 5.0] {
                    let radius = match neighbourhood {
                        Neighbourhood::Nearest => "\"nearest\"".to_string(),
                        Neighbourhood::Radius(r) => format!("{r:?}"),
                        Neighbourhood::All => "\"inf\"".to_string(),
                    };
                    let clock_name = format!("{clock:?}").to_lowercase();
                    let sc = sc(&format!(
                        "clock = \"{clock_name}\"\n[nbo]\nneighbourhood_radius = {radius}\n[safety]\nmin_separation = {safety:?}\n"
                    ));
                    let s = scope(&sc).unwrap();
                    out.push((format!("{neighbourhood:?}, {clock:?}, safety {safety}"), sc, s));
                }
            }
        }
        out
    }

    /// Whatever the UAVs do within their kinematics, a UAV within use at any tick up to
    /// k + lead was within watch at tick k: random swarms with random headings, every UAV
    /// flying the kinematics' own step under a random control (full thrust half the time),
    /// its speed noise and its position noise at their cuts in a random direction; each
    /// neighbourhood, with and without the safety layer, in both clocks (lead 1 and 2).
    #[test]
    fn a_uav_in_use_within_the_lead_is_watched_now() {
        let mut rng = ChaCha8Rng::seed_from_u64(15);
        for (kind, sc, s) in every_kind() {
            let f = sc.flight().unwrap();
            let (kin, noise) = (f.kinematics(), f.uav().noise);
            let cut = 6.0 * noise.x.hypot(noise.y);
            let dv_noise = 6.0 * noise.speed;
            let fly = |rng: &mut ChaCha8Rng, st: &[Option<UavState>]| -> Vec<Option<UavState>> {
                st.iter()
                    .map(|p| {
                        let f = if rng.random_bool(0.5) { kin.f_max } else { rng.random_range(-1.0..1.0) * kin.f_max };
                        let a = Control { climb: 0.0, f, phi: rng.random_range(-1.0..1.0) * kin.phi_max };
                        let mut q = step(&p.unwrap(), &a, &kin);
                        let e = rng.random_range(0.0..std::f64::consts::TAU);
                        q.x += cut * e.cos();
                        q.y += cut * e.sin();
                        let dv = if rng.random_bool(0.5) { dv_noise } else { rng.random_range(-1.0..1.0) * dv_noise };
                        q.v = (q.v + dv).clamp(kin.v_min, kin.v_max);
                        Some(q)
                    })
                    .collect()
            };
            for _ in 0..150 {
                let n = rng.random_range(2..40);
                let side = rng.random_range(50.0..600.0);
                let now: Vec<Option<UavState>> = (0..n)
                    .map(|_| {
                        let v = if rng.random_bool(0.3) { kin.v_max } else { rng.random_range(0.0..kin.v_max) };
                        let h = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                        Some(UavState {
                            z: 0.0,
                            x: rng.random_range(0.0..side),
                            y: rng.random_range(0.0..side),
                            v,
                            heading: h,
                        })
                    })
                    .collect();
                let next = fly(&mut rng, &now);
                let after = fly(&mut rng, &next);
                let all = |_: usize, _: usize, _: u64| true;
                let a = s.lists(0, &now, &all);
                let later = [("k + 1", s.lists(1, &next, &all)), ("k + 2", s.lists(2, &after, &all))];
                for (label, later) in later.into_iter().take(s.lead as usize) {
                    for i in 0..n {
                        for j in &later[i].near {
                            assert!(a[i].watch.contains(j), "{kind}: {j} near {i} at {label}, not watched at k");
                        }
                        assert!(later[i].near.iter().all(|j| later[i].watch.contains(j)));
                        assert!(!later[i].near.contains(&(i as u32)));
                    }
                }
            }
        }
    }

    /// One UAV's lists alone are its lists among all: random swarms with dead UAVs and
    /// links cut by a hash, each neighbourhood, with and without the layer, both clocks.
    #[test]
    fn one_uavs_lists_are_its_lists_among_all() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        for (kind, _, s) in every_kind() {
            for round in 0..40u64 {
                let n = rng.random_range(1..60);
                let side = rng.random_range(20.0..800.0);
                let st: Vec<Option<UavState>> = (0..n)
                    .map(|_| {
                        let h = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                        let p = UavState {
                            z: 0.0,
                            x: rng.random_range(0.0..side),
                            y: rng.random_range(0.0..side),
                            v: 10.0,
                            heading: h,
                        };
                        rng.random_bool(0.9).then_some(p)
                    })
                    .collect();
                let hears =
                    |i: usize, j: usize, t: u64| !(i * 31 + j * 17 + t as usize + round as usize).is_multiple_of(5);
                let all = s.lists(round, &st, &hears);
                for (i, l) in all.iter().enumerate() {
                    assert_eq!(&s.lists_of(i, round, &st, &hears), l, "{kind}: UAV {i} of {n}");
                }
            }
        }
    }

    /// The watch list's lead-1 bound rests on this: the next position is the present state's,
    /// whatever the control (explicit Euler). An integrator whose position step took the
    /// control would fail here before it could hide a neighbour.
    #[test]
    fn the_next_position_does_not_depend_on_the_control() {
        let mut rng = ChaCha8Rng::seed_from_u64(16);
        let kin = UavParams::default();
        for _ in 0..1000 {
            let s = UavState {
                z: 0.0,
                x: rng.random_range(-500.0..500.0),
                y: rng.random_range(-500.0..500.0),
                v: rng.random_range(kin.v_min..kin.v_max),
                heading: rng.random_range(-4.0..4.0),
            };
            let a = Control {
                climb: 0.0,
                f: rng.random_range(-1.0..1.0) * kin.f_max,
                phi: rng.random_range(-1.0..1.0) * kin.phi_max,
            };
            assert_eq!(step(&s, &a, &kin).pos(), next_position(&s, &kin), "{s:?} {a:?}");
        }
    }

    #[test]
    fn the_nearest_is_always_near_within_the_reach_and_a_dead_uav_in_no_list() {
        let s = scope(&Scenario::default()).unwrap();
        let st = vec![at(0.0, 0.0, 0.0), at(100.0, 0.0, 0.0), None, at(400.0, 0.0, 0.0), at(105.0, 0.0, 0.0)];
        let l = s.lists(0, &st, &|_, _, _| true);
        assert_eq!(l[0].near, vec![1, 4], "the nearest at 100 m, and 4 at 105 m within 11 m of it");
        assert_eq!(l[3].near, Vec::<u32>::new(), "the nearest is 295 m away, beyond the 151-m reach: alone");
        assert!(l[2].watch.is_empty() && l.iter().all(|x| !x.watch.contains(&2)));
        // At rest a UAV watches little beyond what it uses.
        assert_eq!(l[0].watch, vec![1, 4]);
    }

    /// A link fault known ahead (its loss draws, or a link down) hides the nearest: the use
    /// radius follows the nearest one heard at that tick, and the watch list holds it the
    /// lead before (one tick in lockstep, two in realtime), not sooner.
    #[test]
    fn the_use_radius_follows_the_nearest_one_heard() {
        for clock in [Clock::Lockstep, Clock::Realtime] {
            let s = scope(&sc(&format!("clock = \"{}\"\n", format!("{clock:?}").to_lowercase()))).unwrap();
            let st = vec![at(0.0, 0.0, 0.0), at(20.0, 0.0, 0.0), at(70.0, 0.0, 0.0), at(140.0, 0.0, 0.0)];
            // 0 stops hearing 1 from tick `lead` on.
            let lead = s.lead;
            let cut = |i: usize, j: usize, t: u64| !(i == 0 && j == 1 && t >= lead);
            let l = s.lists(0, &st, &cut);
            assert_eq!(l[0].near, vec![1], "{clock:?}, tick 0: the nearest heard is 1");
            assert!(
                l[0].watch.contains(&2) && !l[0].watch.contains(&3),
                "{clock:?}: 2 is the nearest heard at tick {lead}: {:?}",
                l[0].watch
            );
            let l = s.lists(lead, &st, &cut);
            assert_eq!(l[0].near, vec![1, 2], "tick {lead}: 1 is not heard; 2 at 70 m is, and 1 is within its 81 m");
            assert_eq!(s.lists(0, &st, &|_, _, _| true)[0].watch, vec![1], "without the fault 2 is too far to watch");
            // A cut one tick beyond the lead is not foreseen at tick 0.
            let later = |i: usize, j: usize, t: u64| !(i == 0 && j == 1 && t > lead);
            assert_eq!(s.lists(0, &st, &later)[0].watch, vec![1], "{clock:?}");
        }
    }

    /// The lists by comparing every pair: the oracle of the sweep's.
    fn lists_by_pairs(
        scope: &Scope,
        tick: u64,
        states: &[Option<UavState>],
        hears: &dyn Fn(usize, usize, u64) -> bool,
    ) -> Vec<Lists> {
        let n = states.len();
        let b: Vec<f64> = states.iter().map(|s| s.map_or(0.0, |s| scope.ahead(s.v))).collect();
        let next: Vec<Option<[f64; 2]>> = states.iter().map(|s| s.map(|s| next_position(&s, &scope.kin))).collect();
        let nearest = matches!(scope.neighbourhood, Neighbourhood::Nearest);
        let mut out = vec![Lists::default(); n];
        // Distances now, and between the next positions.
        let (mut d, mut e, zero) = (vec![f64::INFINITY; n], vec![f64::INFINITY; n], vec![0.0; n]);
        for i in 0..n {
            let (Some(p), Some(q)) = (states[i], next[i]) else { continue };
            for j in 0..n {
                (d[j], e[j]) = match (states[j], next[j]) {
                    (Some(r), Some(s)) if j != i => (p.dist(&r), (q[0] - s[0]).hypot(q[1] - s[1])),
                    _ => (f64::INFINITY, f64::INFINITY),
                };
            }
            // The nearest one heard at tick t is no farther than the least dist_j + extra_j
            // over those heard then (the unfaulted least first): now by `d`, later by `e`
            // grown by b_i + b_j.
            let heard_min = |t: u64, dist: &[f64], extra: &[f64]| -> f64 {
                let best = |ok: &dyn Fn(usize) -> bool| {
                    (0..n)
                        .filter(|&j| dist[j].is_finite() && ok(j))
                        .map(|j| (dist[j] + extra[j], j))
                        .min_by(|a, c| a.0.total_cmp(&c.0))
                };
                match best(&|_| true) {
                    Some((v, j)) if hears(i, j, t) => v,
                    Some(_) => best(&|j| hears(i, j, t)).map_or(f64::INFINITY, |x| x.0),
                    None => f64::INFINITY,
                }
            };
            let (u, grow) = if !nearest {
                let u = scope.use_radius(f64::INFINITY);
                (u, u)
            } else {
                let u = scope.use_radius(heard_min(tick, &d, &zero));
                let bij: Vec<f64> = b.iter().map(|bj| b[i] + bj).collect();
                let grow = (tick + 1..=tick + scope.lead)
                    .map(|t| scope.use_radius(heard_min(t, &e, &bij)))
                    .fold(0.0f64, f64::max);
                (u, grow)
            };
            let l = &mut out[i];
            for j in 0..n {
                let near = d[j] <= u;
                if near || e[j] <= grow + b[i] + b[j] {
                    l.watch.push(j as u32);
                    if near {
                        l.near.push(j as u32);
                    }
                }
            }
        }
        out
    }

    /// The sweep's lists are every pair's, exactly: random swarms (dense, sparse, with dead
    /// UAVs and coincident x), each neighbourhood, with and without the safety layer, both
    /// clocks, with link faults hiding random pairs at random ticks.
    #[test]
    fn the_lists_are_those_of_comparing_every_pair() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        for (label, _, s) in every_kind() {
            for round in 0..60 {
                let n = rng.random_range(1..120);
                let side = rng.random_range(20.0..2000.0);
                let states: Vec<Option<UavState>> = (0..n)
                    .map(|_| {
                        let x = if rng.random_bool(0.1) { 0.5 * side } else { rng.random_range(0.0..side) };
                        let st = UavState {
                            z: 0.0,
                            x,
                            y: rng.random_range(0.0..side),
                            v: rng.random_range(0.0..20.0),
                            heading: rng.random_range(-4.0..4.0),
                        };
                        (!rng.random_bool(0.1)).then_some(st)
                    })
                    .collect();
                let salt: u64 = rng.random();
                let faulty = round % 2 == 1;
                let hears = move |i: usize, j: usize, t: u64| {
                    !faulty || !(salt ^ (i as u64 * 7919) ^ (j as u64 * 104_729) ^ (t * 31)).is_multiple_of(5)
                };
                let tick = rng.random_range(0..5);
                assert_eq!(
                    s.lists(tick, &states, &hears),
                    lists_by_pairs(&s, tick, &states, &hears),
                    "{label} round {round}"
                );
            }
        }
    }
}
