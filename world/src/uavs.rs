//! The UAV missions' truth (formation and tracking), as pure steps: the navigation each
//! live UAV gets at a tick, then the integration of the controls that came and the tick's
//! figures. No zenoh here; the driver moves the bytes.

use std::collections::HashMap;

use decswarm_core::ids::AgentId;
use decswarm_core::kinematics::{step_noisy_cut, Control, ProcessNoise, UavParams, UavState};
use decswarm_core::sensor::{row_major, SensorNoise};
use decswarm_core::target::TargetModel;
use decswarm_mission::scenario::{Scenario, UavMission};
use decswarm_mission::scope::{Scope, NOISE_CUT};
use decswarm_net::LinkFilter;
use decswarm_proto::{
    ControlMsg, LinkCmd, Measurement, MissionTick, Nav, NavScope, Separation, TargetRow, TrackRecord, TrackRow, UavRow,
};
use nalgebra::{DVector, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::sample_gauss2;

/// The truth of the targets (tracking).
struct Targets {
    model: TargetModel,
    x: Vec<DVector<f64>>,
    sensor: SensorNoise,
    /// measures[i]: the targets UAV i measures each tick, in order.
    measures: Vec<Vec<u32>>,
}

impl Targets {
    fn new(sc: &Scenario, observes: &[u32]) -> Self {
        let t = &sc.tracking;
        let model = TargetModel::new(t.target_model, sc.dt, t.q);
        let x = (0..t.targets)
            .map(|j| {
                // one target flies along 45°; three diverge at −spread, 0, +spread around it
                let off = if t.targets == 1 { 0.0 } else { (j as f64 - (t.targets as f64 - 1.0) / 2.0) * t.spread_deg };
                let a = (45.0 + off).to_radians();
                model.state([20.0 + 5.0 * j as f64, 20.0], [t.target_speed * a.cos(), t.target_speed * a.sin()])
            })
            .collect();
        let measures = observes.iter().map(|&o| sc.measured_targets(o)).collect();
        Targets { model, x, sensor: t.sensor, measures }
    }

    fn rows(&self) -> Vec<TargetRow> {
        let row = |(j, x): (usize, &DVector<f64>)| TargetRow {
            id: j as u32,
            pos: [x[0], x[1]],
            speed: x[2].hypot(x[3]),
            heading: x[3].atan2(x[2]),
        };
        self.x.iter().enumerate().map(row).collect()
    }

    /// Constant speed, as the thesis and DESIGN.md have it: the truth moves without
    /// process noise. The trackers' filters still model it as NCA with q (their assumed
    /// noise); with that noise in the truth too, a target's speed random-walks to over
    /// 100 m/s within the 75-s run and no 20-m/s UAV can follow.
    fn advance(&mut self) {
        for x in self.x.iter_mut() {
            *x = self.model.predict(x);
        }
    }
}

/// The closest two points come while each moves at constant velocity from `a0` to `a1`
/// (and `b0` to `b1`) over the same interval: the relative position d(s) = d0 + s·(d1 − d0),
/// s ∈ [0, 1], is nearest the origin at s* = −d0·Δ / |Δ|², clamped to [0, 1].
pub fn closest_pass(a0: [f64; 2], a1: [f64; 2], b0: [f64; 2], b1: [f64; 2]) -> f64 {
    let d0 = [a0[0] - b0[0], a0[1] - b0[1]];
    let dd = [(a1[0] - b1[0]) - d0[0], (a1[1] - b1[1]) - d0[1]];
    let len2 = dd[0] * dd[0] + dd[1] * dd[1];
    let s = if len2 > 0.0 { (-(d0[0] * dd[0] + d0[1] * dd[1]) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (d0[0] + s * dd[0]).hypot(d0[1] + s * dd[1])
}

/// What one tick's integration gives.
pub struct Stepped {
    pub mission: MissionTick,
    pub solve_us: Vec<f64>,
    pub cpu_us: Vec<f64>,
    pub misses: u32,
    /// Formation only: every live UAV is within the tolerance of its goal.
    pub arrived: bool,
}

/// The UAVs' (and targets') truth.
pub struct UavWorld {
    kin: UavParams,
    noise: ProcessNoise,
    arrive_tolerance: f64,
    stop_on_arrival: bool,
    goals: Vec<[f64; 2]>,
    states: Vec<UavState>,
    held: Vec<Control>,
    rng: ChaCha8Rng,
    /// Some for tracking, None for formation.
    targets: Option<Targets>,
    /// The fusion centre's filters are scored (central tracking fusion): the world takes
    /// the command centre's plan, which carries their record.
    wants_plan: bool,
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
}

impl UavWorld {
    /// `goals[i]` and `observes[i]` are UAV i's goal and tracked target, as the run's
    /// configuration gives them.
    pub fn new(
        sc: &Scenario,
        mission: UavMission,
        starts: Vec<UavState>,
        goals: Vec<[f64; 2]>,
        observes: Vec<u32>,
    ) -> Self {
        let n = starts.len();
        let scope = Scope::of(sc);
        let targets = match mission {
            UavMission::Formation => None,
            UavMission::Tracking => Some(Targets::new(sc, &observes)),
        };
        UavWorld {
            kin: sc.kinematics(),
            noise: sc.uav.noise,
            arrive_tolerance: sc.formation.arrive_tolerance,
            stop_on_arrival: sc.formation.stop_on_arrival,
            goals,
            states: starts,
            held: vec![Control::default(); n],
            rng: ChaCha8Rng::seed_from_u64(sc.seed ^ 0x0077_6f72_6c64),
            targets,
            wants_plan: sc.fusion_centre(),
            safety: sc.safety.on(),
            noise_cut: [sc.safety.on().then_some(sc.safety.noise_sigmas), scope.map(|_| NOISE_CUT)]
                .into_iter()
                .flatten()
                .reduce(f64::min),
            scope,
            links: (0..n).map(|i| LinkFilter::new(AgentId::uav(i), sc.seed)).collect(),
            faulty: false,
        }
    }

    pub fn n(&self) -> usize {
        self.states.len()
    }

    pub fn wants_plan(&self) -> bool {
        self.wants_plan
    }

    pub fn dt(&self) -> f64 {
        self.kin.dt
    }

    pub fn stop_on_arrival(&self) -> bool {
        self.stop_on_arrival
    }

    fn goal(&self, i: usize) -> [f64; 2] {
        self.goals.get(i).copied().unwrap_or([0.0, 0.0])
    }

    /// The target model's dimension (tracking), 0 without targets.
    pub fn dim(&self) -> usize {
        self.targets.as_ref().map_or(0, |t| t.model.dim())
    }

    /// A link fault, as every UAV's filter takes it.
    pub fn link(&mut self, cmd: &LinkCmd) {
        for f in self.links.iter_mut() {
            self.faulty |= f.apply(cmd);
        }
    }

    /// Tick k's navigation for every live UAV: its true state, and (tracking) a draw of
    /// its sensor's measurement of each target it measures.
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
            let mut meas = vec![];
            if let Some(tg) = self.targets.as_ref() {
                for &j in tg.measures.get(i).into_iter().flatten() {
                    let tx = &tg.x[j as usize];
                    let r = tg.sensor.r(s.pos(), [tx[0], tx[1]]);
                    let z = sample_gauss2(&mut self.rng, &r) + Vector2::new(tx[0], tx[1]);
                    meas.push(Measurement { target: j, z: [z[0], z[1]], r: row_major(&r) });
                }
            }
            let scope = lists.as_mut().map(|l| {
                let l = std::mem::take(&mut l[i]);
                NavScope { near: l.near, watch: l.watch }
            });
            out.push((i, Nav { tick: k, state: [s.x, s.y, s.v, s.heading], meas, scope }));
        }
        out
    }

    /// Integrates tick k: each live UAV flies the control it sent (clamped to the bounds),
    /// or holds its last one when none came; then the targets move. The tracking error is
    /// scored over every filter's record of the tick: the UAVs' own (per-UAV fusion) and
    /// the fusion centre's, which `central` holds when its plan came.
    pub fn step(
        &mut self,
        got: &HashMap<usize, ControlMsg>,
        central: Option<Vec<TrackRecord>>,
        dead: &[bool],
    ) -> Stepped {
        let mut misses = 0u32;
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
                    cpu_us.push(m.cpu_us);
                    records.extend(m.tracks.iter().map(|r| (AgentId::uav(i), r.clone())));
                    if m.safety {
                        overridden.push(i as u32);
                    }
                    self.kin.clamp_control(Control { f: m.f, phi: m.phi })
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
                state: [s.x, s.y, s.v, s.heading],
                control: [c.f, c.phi],
                goal: self.goal(i),
                neighbours,
            });
            self.states[i] = step_noisy_cut(&s, &c, &self.kin, &self.noise, &mut self.rng, self.noise_cut);
        }
        let separation = self.separation(&before, dead);
        let (mission, arrived) = match self.targets.as_mut() {
            None => {
                let arrived = self.arrived(dead);
                (MissionTick::Formation { uavs: rows, separation, arrived, overridden }, arrived)
            }
            Some(tg) => {
                let targets = tg.rows();
                records.extend(central.into_iter().flatten().map(|r| (AgentId::CENTRAL, r)));
                // A record of a target the run does not have is nobody's: dropped.
                let tracks: Vec<TrackRow> = records
                    .into_iter()
                    .filter_map(|(tracker, record)| {
                        let truth = tg.x.get(record.target as usize)?.as_slice().to_vec();
                        Some(TrackRow { tracker, record, truth })
                    })
                    .collect();
                let err = |t: &TrackRow| (t.record.x[0] - t.truth[0]).hypot(t.record.x[1] - t.truth[1]);
                let tracking_err_m =
                    (!tracks.is_empty()).then(|| tracks.iter().map(err).sum::<f64>() / tracks.len() as f64);
                tg.advance();
                (MissionTick::Tracking { uavs: rows, targets, separation, tracking_err_m, tracks, overridden }, false)
            }
        };
        Stepped { mission, solve_us, cpu_us, misses, arrived }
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
                let seg = closest_pass(before[i].pos(), self.states[i].pos(), before[j].pos(), self.states[j].pos());
                min_segment_m = min_segment_m.min(seg);
            }
        }
        (pairs > 0).then(|| Separation { min_m, mean_m: sum / pairs as f64, min_segment_m })
    }

    fn arrived(&self, dead: &[bool]) -> bool {
        let mut alive = (0..self.n()).filter(|&i| !dead[i]).peekable();
        alive.peek().is_some()
            && alive.all(|i| {
                let g = self.goal(i);
                (self.states[i].x - g[0]).hypot(self.states[i].y - g[1]) <= self.arrive_tolerance
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use decswarm_proto::WireStatus;

    fn control(i: u32, f: f64) -> ControlMsg {
        ControlMsg {
            tick: 0,
            id: i,
            f,
            phi: 0.0,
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

    fn two_uavs(mission: UavMission) -> UavWorld {
        let mission_kind = match mission {
            UavMission::Formation => decswarm_mission::scenario::Mission::Formation,
            UavMission::Tracking => decswarm_mission::scenario::Mission::Tracking,
        };
        let mut sc = Scenario { mission: mission_kind, ..Scenario::default() };
        sc.uav.noise = ProcessNoise { speed: 0.0, heading: 0.0, x: 0.0, y: 0.0 };
        sc.formation.arrive_tolerance = 1.0;
        let starts = vec![
            UavState { x: 0.0, y: 0.0, v: 10.0, heading: 0.0 },
            UavState { x: 0.0, y: 30.0, v: 0.0, heading: 0.0 },
        ];
        UavWorld::new(&sc, mission, starts, vec![[100.0, 0.0], [0.0, 30.0]], vec![0, 0])
    }

    #[test]
    fn a_formation_tick_flies_the_controls_holds_a_miss_and_scores() {
        let mut w = two_uavs(UavMission::Formation);
        let navs = w.navs(0, &[false, false]);
        assert_eq!(navs.len(), 2);
        assert!(navs[0].1.meas.is_empty(), "no targets in a formation");
        // uav 0 asks for more than f_max: clamped; uav 1 sent nothing: it holds (0, 0)
        let got = HashMap::from([(0, control(0, 99.0))]);
        let s = w.step(&got, None, &[false, false]);
        assert_eq!((s.misses, s.solve_us.clone()), (1, vec![10.0]));
        let MissionTick::Formation { uavs, separation, arrived, .. } = s.mission else { panic!("formation") };
        assert_eq!(uavs[0].control[0], w.kin.f_max, "clamped");
        assert_eq!(uavs[0].neighbours, vec![1]);
        assert!(uavs[1].neighbours.is_empty(), "a held control has no neighbours");
        // V⁺ = min(10 + 5·0.5, 20) = 12.5, p⁺ = 0 + 12.5·0.5 (the kinematics take V⁺)
        let d = separation.unwrap().min_m;
        assert!((d - (30f64.powi(2) + w.states[0].x.powi(2)).sqrt()).abs() < 1e-9, "{d}");
        assert!(!arrived);
        // with uav 0 dead and uav 1 on its goal, the formation has arrived
        let s = w.step(&HashMap::new(), None, &[true, false]);
        assert!(s.arrived);
        assert!(matches!(s.mission, MissionTick::Formation { separation: None, .. }), "one UAV: no pairs");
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
        let mut w = two_uavs(UavMission::Tracking);
        let navs = w.navs(0, &[false, true]);
        assert_eq!(navs.len(), 1, "the dead UAV gets nothing");
        let m = navs[0].1.meas.first().expect("a measurement");
        assert_eq!(m.r[1], m.r[2], "R is symmetric");
        let before = w.targets.as_ref().unwrap().x[0].clone();
        let s = w.step(&HashMap::from([(0, control(0, 0.0))]), None, &[false, true]);
        let MissionTick::Tracking { targets, tracking_err_m, tracks, .. } = s.mission else { panic!("tracking") };
        assert_eq!(targets[0].pos, [before[0], before[1]], "the rows hold the tick's start");
        assert!((tracking_err_m.unwrap() - before[0].hypot(before[1])).abs() < 1e-9);
        assert_eq!((tracks.len(), tracks[0].tracker), (1, AgentId::uav(0)));
        assert_eq!(tracks[0].truth, before.as_slice(), "scored against the tick's start");
        assert!(!s.arrived, "tracking never arrives");
        let after = &w.targets.as_ref().unwrap().x[0];
        assert!((after[0] - before[0] - 0.5 * before[2]).abs() < 1e-9, "constant velocity");
    }
}
