//! The UAVs' truth, for every UAV mission, as pure steps: the navigation each live UAV gets
//! at a tick (with what the mission has it measure), then the integration of the controls
//! that came, the separation, and the mission's figures of the tick. No zenoh here; the
//! driver moves the bytes.

use std::collections::HashMap;

use decswarm_core::ids::AgentId;
use decswarm_core::kinematics::{step_noisy_cut, Control, ProcessNoise, UavParams, UavState};
use decswarm_core::obstacle::Obstacle;
use decswarm_core::wind::WindField;
use decswarm_mission::scenario::Flight;
use decswarm_mission::scope::{Scope, NOISE_CUT};
use decswarm_mission::uav::{Closing, UavTruth};
use decswarm_net::LinkFilter;
use decswarm_proto::{
    Contact, ControlMsg, LinkCmd, MissionTick, Nav, NavScope, ObstacleTick, Separation, TrackRecord, UavRow, UavTick,
    WireStatus,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The closest two points come while each moves at constant velocity from `a0` to `a1`
/// (and `b0` to `b1`) over the same interval, in the plane (D = 2) or in 3D: the relative
/// position d(s) = d0 + s·(d1 − d0), s ∈ [0, 1], is nearest the origin at
/// s* = −d0·Δ / |Δ|², clamped to [0, 1]. In the plane the length is `hypot`'s.
pub fn closest_pass<const D: usize>(a0: [f64; D], a1: [f64; D], b0: [f64; D], b1: [f64; D]) -> f64 {
    let d0: [f64; D] = std::array::from_fn(|i| a0[i] - b0[i]);
    let dd: [f64; D] = std::array::from_fn(|i| (a1[i] - b1[i]) - d0[i]);
    let dot = |u: &[f64; D], v: &[f64; D]| (1..D).fold(u[0] * v[0], |acc, i| acc + u[i] * v[i]);
    let len2 = dot(&dd, &dd);
    let s = if len2 > 0.0 { (-dot(&d0, &dd) / len2).clamp(0.0, 1.0) } else { 0.0 };
    let d: [f64; D] = std::array::from_fn(|i| d0[i] + s * dd[i]);
    if D == 2 {
        d[0].hypot(d[1])
    } else {
        dot(&d, &d).sqrt()
    }
}

/// What one tick's integration gives.
pub struct Stepped {
    pub mission: MissionTick,
    pub solve_us: Vec<f64>,
    pub cpu_us: Vec<f64>,
    /// How many of the controls stopped at NBO's iteration cap.
    pub capped: u32,
    pub misses: u32,
    /// Every live UAV is within the tolerance of its goal (a mission with goals).
    pub arrived: bool,
}

/// The UAVs' truth, with the mission's own part.
pub struct UavWorld {
    kin: UavParams,
    noise: ProcessNoise,
    stop_on_arrival: bool,
    goals: Vec<[f64; 3]>,
    states: Vec<UavState>,
    held: Vec<Control>,
    rng: ChaCha8Rng,
    /// The mission's part: what the UAVs measure, and its figures of a tick.
    mission: Box<dyn UavTruth>,
    /// The safety layer is on: a UAV whose control did not come brakes (the watchdog the
    /// guarantee assumes).
    safety: bool,
    /// The noise draws are cut at this many σ: the safety layer's bound, the scope's
    /// ([`decswarm_mission::scope::NOISE_CUT`]), the smaller when both hold. Only the tails
    /// are clamped, so a draw within them is the same either way.
    noise_cut: Option<f64>,
    /// The neighbour-scoped exchange: the navigation names each UAV's neighbours in range.
    scope: Option<Scope>,
    /// Scoped: each UAV's receive filter, the same as its own (the link faults it has), so
    /// that its use radius follows the nearest UAV it hears.
    links: Vec<LinkFilter>,
    /// Whether any link fault was ever applied (else every UAV hears every other).
    faulty: bool,
    /// `[world.wind]`, when there is any: every UAV's ground velocity gains it.
    wind: Option<WindField>,
    /// `[[world.obstacles]]`, and whether each UAV was inside each at the last tick
    /// (`inside[i·n_obstacles + o]`).
    obstacles: Vec<Obstacle>,
    inside: Vec<bool>,
}

impl UavWorld {
    /// `goals[i]` and `observes[i]` are UAV i's goal and tracked target, as the run's
    /// configuration gives them.
    pub fn new(sc: &Flight, starts: Vec<UavState>, goals: Vec<[f64; 3]>, observes: Vec<u32>) -> Self {
        let n = starts.len();
        let scope = Scope::of(sc);
        let safety = sc.safety();
        UavWorld {
            kin: sc.kinematics(),
            noise: sc.uav().noise,
            stop_on_arrival: sc.mission.arrival().is_some_and(|a| a.stop),
            goals,
            states: starts,
            held: vec![Control::default(); n],
            rng: ChaCha8Rng::seed_from_u64(sc.seed ^ 0x0077_6f72_6c64),
            mission: sc.mission.truth(sc, &observes),
            safety: safety.on(),
            noise_cut: [safety.on().then_some(safety.noise_sigmas), scope.map(|_| NOISE_CUT)]
                .into_iter()
                .flatten()
                .reduce(f64::min),
            scope,
            links: (0..n).map(|i| LinkFilter::new(AgentId::uav(i), sc.seed)).collect(),
            faulty: false,
            // With the layer on, the gust keeps to the bound the layer assumes.
            wind: sc
                .world()
                .wind
                .on()
                .then(|| sc.world().wind.field(sc.seed, sc.dt, safety.on().then_some(safety.noise_sigmas))),
            inside: vec![false; n * sc.world().obstacles.len()],
            obstacles: sc.world().obstacles(),
        }
    }

    pub fn n(&self) -> usize {
        self.states.len()
    }

    pub fn wants_plan(&self) -> bool {
        self.mission.wants_plan()
    }

    pub fn dt(&self) -> f64 {
        self.kin.dt
    }

    pub fn stop_on_arrival(&self) -> bool {
        self.stop_on_arrival
    }

    /// Takes new goals, one for each UAV, each finite and within `MAX_COORD_M` of the origin; the
    /// orchestrator checked them, and this checks again. False (and nothing changes)
    /// otherwise.
    pub fn set_goals(&mut self, goals: &[[f64; 3]]) -> bool {
        let bound = decswarm_mission::scenario::MAX_COORD_M;
        let ok = goals.len() == self.goals.len() && goals.iter().flatten().all(|v| v.is_finite() && v.abs() <= bound);
        if ok {
            self.goals = goals.to_vec();
        }
        ok
    }

    fn goal(&self, i: usize) -> [f64; 3] {
        self.goals.get(i).copied().unwrap_or([0.0; 3])
    }

    /// The state dimension of the filters' records the controls carry (tracking), 0 without.
    pub fn dim(&self) -> usize {
        self.mission.dim()
    }

    /// A link fault, as every UAV's filter takes it.
    pub fn link(&mut self, cmd: &LinkCmd) {
        for f in self.links.iter_mut() {
            self.faulty |= f.apply(cmd);
        }
    }

    /// Tick k's navigation for every live UAV: its true state, and what the mission has it
    /// measure (tracking: a draw of its measurement of each target it measures).
    pub fn navs(&mut self, k: u64, dead: &[bool]) -> Vec<(usize, Nav)> {
        let mut out = Vec::with_capacity(self.n());
        let mut lists = self.scope.map(|s| {
            let live: Vec<Option<UavState>> = self.states.iter().zip(dead).map(|(s, &d)| (!d).then_some(*s)).collect();
            let links = &self.links;
            let hears = |i: usize, j: usize, t: u64| links[i].allow(AgentId::uav(j), t);
            if self.faulty {
                s.lists(k, &live, &hears)
            } else {
                s.lists(k, &live, &|_, _, _| true)
            }
        });
        for i in (0..self.n()).filter(|&i| !dead[i]) {
            let s = self.states[i];
            let meas = self.mission.measure(i, &s, &mut self.rng);
            let scope = lists.as_mut().map(|l| {
                let l = std::mem::take(&mut l[i]);
                NavScope { near: l.near, watch: l.watch }
            });
            out.push((i, Nav { tick: k, state: decswarm_proto::wire_state(&s), meas, scope, goal: self.goal(i) }));
        }
        out
    }

    /// Integrates tick k: each live UAV flies the control it sent (clamped to the bounds),
    /// or holds its last one when none came; then the mission closes the tick with every
    /// filter's record of it: the UAVs' own (per-UAV fusion) and the fusion centre's, which
    /// `central` holds when its plan came.
    pub fn step(
        &mut self,
        got: &HashMap<usize, ControlMsg>,
        central: Option<Vec<TrackRecord>>,
        dead: &[bool],
    ) -> Stepped {
        let (mut misses, mut capped) = (0u32, 0u32);
        let (mut solve_us, mut cpu_us) = (vec![], vec![]);
        let mut rows = Vec::with_capacity(self.n());
        let mut records: Vec<(AgentId, TrackRecord)> = vec![];
        let mut overridden = vec![];
        // The states at the start of the tick: each UAV flies a straight segment from here.
        let before = self.states.clone();
        for i in (0..self.n()).filter(|&i| !dead[i]) {
            let mut neighbours = vec![];
            let c = match got.get(&i) {
                Some(m) => {
                    neighbours = m.neighbours.clone();
                    solve_us.push(m.solve_us);
                    capped += (m.status == WireStatus::MaxIterations) as u32;
                    cpu_us.push(m.cpu_us);
                    records.extend(m.tracks.iter().map(|r| (AgentId::uav(i), r.clone())));
                    if m.safety {
                        overridden.push(i as u32);
                    }
                    self.kin.clamp_control(Control { climb: m.climb, f: m.f, phi: m.phi })
                }
                None => {
                    misses += 1;
                    if self.safety {
                        decswarm_core::safety::brake(&self.kin)
                    } else {
                        self.held[i]
                    }
                }
            };
            self.held[i] = c;
            let s = self.states[i];
            rows.push(UavRow {
                id: i as u32,
                state: decswarm_proto::wire_state(&s),
                control: [c.f, c.phi, c.climb],
                goal: self.goal(i),
                neighbours,
            });
            let mut next = step_noisy_cut(&s, &c, &self.kin, &self.noise, &mut self.rng, self.noise_cut);
            if let Some(w) = &self.wind {
                let [wx, wy] = w.now();
                next.x += wx * self.kin.dt;
                next.y += wy * self.kin.dt;
            }
            self.states[i] = next;
        }
        let wind = self.wind.as_mut().map(|w| {
            let now = w.now();
            w.advance();
            now
        });
        let separation = self.separation(&before, dead);
        let obstacles = self.clearance(&before, dead);
        records.extend(central.into_iter().flatten().map(|r| (AgentId::CENTRAL, r)));
        let mut tick = UavTick { uavs: rows, separation, overridden, wind, obstacles, ..UavTick::default() };
        let at = Closing { states: &self.states, goals: &self.goals, dead };
        self.mission.close(&mut tick, &at, records);
        let arrived = tick.arrived;
        let mission = MissionTick::Uavs(tick);
        Stepped { mission, solve_us, cpu_us, capped, misses, arrived }
    }

    /// The live UAVs against the obstacles over the tick, each on its straight segment from
    /// its state before the tick to its state after it: the least signed distance, and the
    /// UAVs that went into an obstacle they were not in at the tick before.
    fn clearance(&mut self, before: &[UavState], dead: &[bool]) -> Option<ObstacleTick> {
        if self.obstacles.is_empty() {
            return None;
        }
        let no = self.obstacles.len();
        let (mut min_m, mut contacts) = (f64::INFINITY, vec![]);
        for i in (0..self.n()).filter(|&i| !dead[i]) {
            for (o, obstacle) in self.obstacles.iter().enumerate() {
                let c = obstacle.segment_clearance(before[i].pos(), self.states[i].pos());
                min_m = min_m.min(c);
                let was = std::mem::replace(&mut self.inside[i * no + o], c < 0.0);
                if c < 0.0 && !was {
                    contacts.push(Contact { uav: i as u32, obstacle: o as u32, clearance_m: c });
                }
            }
        }
        Some(ObstacleTick { min_m, contacts })
    }

    /// The live UAVs' pairwise distances: sampled at the end of the tick, and the closest
    /// pass over the tick, in which each UAV flies the straight segment from its state
    /// before the tick to its state after it (the explicit-Euler motion, noise included).
    fn separation(&self, before: &[UavState], dead: &[bool]) -> Option<Separation> {
        let alive: Vec<usize> = (0..self.n()).filter(|&i| !dead[i]).collect();
        let (mut min_m, mut min_segment_m, mut sum, mut pairs) = (f64::INFINITY, f64::INFINITY, 0.0, 0usize);
        for (a, &i) in alive.iter().enumerate() {
            for &j in &alive[a + 1..] {
                let d = self.states[i].dist(&self.states[j]);
                min_m = min_m.min(d);
                sum += d;
                pairs += 1;
                let seg = if self.kin.three_d() {
                    closest_pass(before[i].pos3(), self.states[i].pos3(), before[j].pos3(), self.states[j].pos3())
                } else {
                    closest_pass(before[i].pos(), self.states[i].pos(), before[j].pos(), self.states[j].pos())
                };
                min_segment_m = min_segment_m.min(seg);
            }
        }
        (pairs > 0).then(|| Separation { min_m, mean_m: sum / pairs as f64, min_segment_m })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn control(i: u32, f: f64) -> ControlMsg {
        ControlMsg {
            tick: 0,
            id: i,
            f,
            phi: 0.0,
            climb: 0.0,
            solve_us: 10.0,
            cpu_us: 9.0,
            status: WireStatus::Converged,
            neighbours: vec![1 - i],
            tracks: vec![TrackRecord {
                target: 0,
                x_prior: vec![0.0; 6],
                p_prior: vec![0.0; 36],
                z: vec![],
                r: vec![],
                x: vec![0.0; 6],
                p: vec![0.0; 36],
            }],
            safety: false,
        }
    }

    /// Two UAVs without noise, of a formation (arrival within 1 m) or tracking scenario.
    fn two_uavs(mission: &str) -> UavWorld {
        let text = format!(
            "mission = \"{mission}\"\n[uav]\ncount = 2\nnoise = {{ speed = 0.0, heading = 0.0, x = 0.0, y = 0.0 }}\n{}",
            if mission == "formation" { "[formation]\narrive_tolerance = 1.0\n" } else { "" }
        );
        let sc = decswarm_mission::scenario::Scenario::from_toml_str(&text).unwrap();
        let starts = vec![
            UavState { z: 0.0, x: 0.0, y: 0.0, v: 10.0, heading: 0.0 },
            UavState { z: 0.0, x: 0.0, y: 30.0, v: 0.0, heading: 0.0 },
        ];
        UavWorld::new(&sc.flight().unwrap(), starts, vec![[100.0, 0.0, 0.0], [0.0, 30.0, 0.0]], vec![0, 0])
    }

    #[test]
    fn a_formation_tick_flies_the_controls_holds_a_miss_and_scores() {
        let mut w = two_uavs("formation");
        let navs = w.navs(0, &[false, false]);
        assert_eq!(navs.len(), 2);
        assert!(navs[0].1.meas.is_empty(), "no targets in a formation");
        // uav 0 asks for more than f_max: clamped; uav 1 sent nothing: it holds (0, 0)
        let got = HashMap::from([(0, control(0, 99.0))]);
        let s = w.step(&got, None, &[false, false]);
        assert_eq!((s.misses, s.solve_us.clone(), s.capped), (1, vec![10.0], 0));
        let MissionTick::Uavs(UavTick { uavs, separation, arrived, .. }) = s.mission else { panic!("UAVs") };
        assert_eq!(uavs[0].control[0], w.kin.f_max, "clamped");
        assert_eq!(uavs[0].neighbours, vec![1]);
        assert!(uavs[1].neighbours.is_empty(), "a held control has no neighbours");
        // V⁺ = min(10 + 5·0.5, 20) = 12.5, p⁺ = 0 + 12.5·0.5 (the kinematics take V⁺)
        let d = separation.unwrap().min_m;
        assert!((d - (30f64.powi(2) + w.states[0].x.powi(2)).sqrt()).abs() < 1e-9, "{d}");
        assert!(!arrived);
        // a solve that stopped at the iteration cap is counted
        let capped = ControlMsg { status: WireStatus::MaxIterations, ..control(0, 1.0) };
        let s = w.step(&HashMap::from([(0, capped), (1, control(1, 1.0))]), None, &[false, false]);
        assert_eq!(s.capped, 1);
        // with uav 0 dead and uav 1 on its goal, the formation has arrived
        let s = w.step(&HashMap::new(), None, &[true, false]);
        assert!(s.arrived);
        assert!(matches!(s.mission, MissionTick::Uavs(UavTick { separation: None, .. })), "one UAV: no pairs");
    }

    #[test]
    fn the_closest_pass_in_3d_is_found_between_the_ticks_and_is_the_planes_at_one_height() {
        // crossing at different heights: 4 m apart at the crossing
        let d = closest_pass([-20.0, 0.0, 0.0], [20.0, 0.0, 0.0], [0.0, -20.0, 4.0], [0.0, 20.0, 4.0]);
        assert!((d - 4.0).abs() < 1e-12, "{d}");
        // at one height it is the 2D pass
        let (a0, a1, b0, b1) = ([-20.0, 0.0], [20.0, 0.0], [20.0, 3.0], [-20.0, 3.0]);
        let up = |p: [f64; 2]| [p[0], p[1], 7.0];
        let d3 = closest_pass(up(a0), up(a1), up(b0), up(b1));
        assert!((d3 - closest_pass(a0, a1, b0, b1)).abs() < 1e-12);
    }

    #[test]
    fn the_closest_pass_is_found_between_the_ticks() {
        // head-on along x, 40 m apart, passing through each other in the middle
        assert!(closest_pass([-20.0, 0.0], [20.0, 0.0], [20.0, 0.0], [-20.0, 0.0]) < 1e-12);
        // the same with a 3 m lateral offset: 3 m, though both ends are 40 m apart
        let d = closest_pass([-20.0, 0.0], [20.0, 0.0], [20.0, 3.0], [-20.0, 3.0]);
        assert!((d - 3.0).abs() < 1e-12, "{d}");
        // moving apart: the start is the closest
        assert_eq!(closest_pass([0.0, 0.0], [-1.0, 0.0], [5.0, 0.0], [6.0, 0.0]), 5.0);
        // parallel, same velocity: constant
        assert_eq!(closest_pass([0.0, 0.0], [1.0, 0.0], [0.0, 4.0], [1.0, 4.0]), 4.0);
    }

    #[test]
    fn a_tracking_tick_measures_scores_and_moves_the_targets() {
        let mut w = two_uavs("tracking");
        let navs = w.navs(0, &[false, true]);
        assert_eq!(navs.len(), 1, "the dead UAV gets nothing");
        let m = navs[0].1.meas.first().expect("a measurement");
        assert_eq!(m.r[1], m.r[2], "R is symmetric");
        let s = w.step(&HashMap::from([(0, control(0, 0.0))]), None, &[false, true]);
        let MissionTick::Uavs(UavTick { targets, figures, tracks, .. }) = s.mission else { panic!("UAVs") };
        // The default target starts at (20, 20) and flies at 5 m/s along 45°.
        let a = 45f64.to_radians();
        let before = [20.0, 20.0, 5.0 * a.cos(), 5.0 * a.sin(), 0.0, 0.0];
        assert_eq!(targets[0].pos, [before[0], before[1]], "the rows hold the tick's start");
        assert!((figures[0].unwrap() - before[0].hypot(before[1])).abs() < 1e-9, "the mean tracking error");
        // The live UAV, 5 m along x after the tick (10 m/s, no thrust, no noise), from its
        // target half a tick along its 45° path.
        let (tx, ty) = (before[0] + 0.5 * before[2], before[1] + 0.5 * before[3]);
        assert!((figures[1].unwrap() - (tx - w.states[0].x).hypot(ty - w.states[0].y)).abs() < 1e-9);
        assert!((w.states[0].x - 5.0).abs() < 1e-9, "{:?}", w.states[0]);
        assert_eq!((tracks.len(), tracks[0].tracker), (1, AgentId::uav(0)));
        assert_eq!(tracks[0].truth, before.as_slice(), "scored against the tick's start");
        assert!(!s.arrived, "tracking never arrives");
        let s = w.step(&HashMap::from([(0, control(0, 0.0))]), None, &[false, true]);
        let MissionTick::Uavs(UavTick { targets, .. }) = s.mission else { panic!("UAVs") };
        assert!((targets[0].pos[0] - before[0] - 0.5 * before[2]).abs() < 1e-9, "constant velocity");
    }
}
