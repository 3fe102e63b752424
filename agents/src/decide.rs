//! The UAVs' decisions as pure functions of what a UAV (or the command centre) knows: its
//! own state, the states it received for the tick, and its previous plan. No zenoh here.

use std::collections::{BTreeSet, HashMap};
use std::time::Instant;

use decswarm_core::kalman::Estimate;
use decswarm_core::nbo::{
    pursuit_guess, shifted_guess, Env, NboProblem, NboSolution, NboSolver, Objective, SolveStatus, SolverOptions,
};
use decswarm_core::safety::{checks_fully, Filter, Other, Seen};
use decswarm_core::{UavParams, UavState};
use decswarm_mission::scenario::{Clock, Flight, NboSection, Neighbourhood, Scenario};
use decswarm_mission::uav::{Planned, UavMission};
use decswarm_proto::{ControlMsg, Plan, TrackRecord, UavStateMsg, WireStatus};

use crate::track::Trackers;

pub use decswarm_proto::state_of;

pub fn wire_status(s: SolveStatus) -> WireStatus {
    match s {
        SolveStatus::Converged => WireStatus::Converged,
        SolveStatus::MaxIterations => WireStatus::MaxIterations,
        SolveStatus::Deadline => WireStatus::Deadline,
        SolveStatus::Failed => WireStatus::Failed,
    }
}

/// The solver options an agent uses: no wall-clock deadline in lockstep, so that the
/// same seed gives the same trajectory; half a tick's wall time in realtime.
pub fn solver_options(sc: &Flight) -> SolverOptions {
    SolverOptions {
        max_iterations: sc.nbo().max_iterations,
        tolerance: sc.nbo().tolerance,
        deadline_ms: match sc.clock {
            Clock::Lockstep => 0.0,
            Clock::Realtime => 500.0 * sc.dt / sc.speed,
        },
        ..SolverOptions::default()
    }
}

/// What one UAV knows when it decides tick `tick`.
pub struct Known<'a> {
    pub me: usize,
    pub tick: u64,
    pub state: UavState,
    pub goal: [f64; 3],
    /// Its own filters (per-UAV tracking fusion).
    pub trackers: Option<&'a Trackers>,
    /// The latest state received from each other UAV.
    pub heard: &'a HashMap<usize, UavStateMsg>,
    pub dead: &'a BTreeSet<usize>,
    /// The neighbour-scoped exchange's near list (ascending): the only UAVs it may take;
    /// None: every UAV.
    pub near: Option<&'a [usize]>,
}

impl Known<'_> {
    fn in_scope(&self, i: usize) -> bool {
        self.near.is_none_or(|n| n.binary_search(&i).is_ok())
    }
}

/// A UAV's decision maker: the solver, and the previous plan it warm-starts from.
pub struct Decider {
    /// The scenario's common keys, for the mission's objective.
    sc: Scenario,
    mission: Box<dyn UavMission>,
    kin: UavParams,
    nbo: NboSection,
    safety: Option<Filter>,
    starts: Vec<UavState>,
    /// observes[i] is the target UAV i is assigned to (tracking).
    observes: Vec<u32>,
    solver: NboSolver,
    prev: Option<(Vec<usize>, Vec<f64>)>,
    /// `[net] range_m`, or infinity.
    range: f64,
    /// The world it plans in ([`decswarm_mission::uav::UavSections::planned_env`]).
    env: Env,
}

/// What a deciding UAV knows of itself (m = 0) and of the neighbours it plans with.
struct Around<'a> {
    k: &'a Known<'a>,
    nbrs: &'a [usize],
    observes: &'a [u32],
}

impl Planned for Around<'_> {
    fn count(&self) -> usize {
        1 + self.nbrs.len()
    }
    fn id(&self, m: usize) -> usize {
        if m == 0 {
            self.k.me
        } else {
            self.nbrs[m - 1]
        }
    }
    fn state(&self, m: usize) -> UavState {
        if m == 0 {
            self.k.state
        } else {
            state_of(&self.k.heard[&self.nbrs[m - 1]].state)
        }
    }
    fn goal(&self, m: usize) -> [f64; 3] {
        if m == 0 {
            self.k.goal
        } else {
            self.k.heard[&self.nbrs[m - 1]].goal
        }
    }
    fn assigned(&self, m: usize) -> u32 {
        self.observes.get(self.id(m)).copied().unwrap_or(0)
    }
    fn centre(&self) -> bool {
        false
    }
    /// Its own filters only: a neighbour's are its neighbour's to plan for.
    fn estimate(&self, m: usize, target: u32) -> Option<Estimate> {
        (m == 0).then(|| self.k.trackers.and_then(|t| t.get(target)).cloned()).flatten()
    }
    fn centre_estimate(&self, _target: u32) -> Option<Estimate> {
        None
    }
}

impl Decider {
    /// `starts` are the UAVs' start states, from the configuration reply.
    pub fn new(sc: &Flight, observes: Vec<u32>, starts: Vec<UavState>) -> Self {
        let safety = sc.safety_filter();
        let solver = NboSolver::new(solver_options(sc));
        Decider {
            sc: sc.sc.clone(),
            mission: sc.mission.boxed(),
            kin: sc.kinematics(),
            nbo: sc.nbo().clone(),
            safety,
            starts,
            observes,
            solver,
            prev: None,
            range: sc.net().range_m.unwrap_or(f64::INFINITY),
            env: sc.mission.uavs().planned_env(),
        }
    }

    /// Whether the safety layer filters the decisions.
    pub fn safety_on(&self) -> bool {
        self.safety.is_some()
    }

    /// The decentralized decision: pick the neighbours among the states received for the
    /// tick, solve NBO over them jointly, apply only the own first control.
    pub fn decide(&mut self, k: &Known) -> ControlMsg {
        let started = Instant::now();
        let cpu = decswarm_net::thread_cpu_us();
        let nbrs = self.neighbours(k);
        let mut uavs = vec![k.state];
        uavs.extend(nbrs.iter().map(|i| state_of(&k.heard[i].state)));
        let objective = self.objective(k, &nbrs);
        let problem = NboProblem { env: self.env.clone(), kin: self.kin, weights: self.nbo.weights(), uavs, objective };
        let sol = self.solve(&problem, &nbrs);
        if !sol.cost.is_finite() || sol.status != SolveStatus::Converged {
            tracing::debug!("tick {}: solve {:?}, J = {}, nbrs {:?}", k.tick, sol.status, sol.cost, nbrs);
        }
        self.prev = Some((nbrs.clone(), sol.u.clone()));
        let (c, overrode) = match &self.safety {
            Some(f) => {
                f.filter(&k.state, sol.controls[0][0], &seen(k.me, k.tick, k.heard, k.dead, &self.starts, k.near))
            }
            None => (sol.controls[0][0], false),
        };
        ControlMsg {
            tick: k.tick,
            id: k.me as u32,
            f: c.f,
            phi: c.phi,
            climb: c.climb,
            solve_us: started.elapsed().as_secs_f64() * 1e6,
            cpu_us: decswarm_net::thread_cpu_us() - cpu,
            status: wire_status(sol.status),
            neighbours: nbrs.iter().map(|&i| i as u32).collect(),
            tracks: vec![],
            safety: overrode,
        }
    }

    /// The mission's objective over the deciding UAV and the neighbours `nbrs`.
    pub fn objective(&self, k: &Known, nbrs: &[usize]) -> Objective {
        self.mission.objective(&self.sc, &Around { k, nbrs, observes: &self.observes })
    }

    /// The live UAVs whose state of this tick was delivered, in scope and within `[net]
    /// range_m`: (distance, id), nearest first (ties by id). What a decision may use.
    pub fn heard(&self, k: &Known) -> Vec<(f64, usize)> {
        let mut heard: Vec<(f64, usize)> = k
            .heard
            .iter()
            .filter(|(i, m)| **i != k.me && m.tick == k.tick && !k.dead.contains(*i) && k.in_scope(**i))
            .map(|(&i, m)| (k.state.dist(&state_of(&m.state)), i))
            .filter(|&(d, _)| d <= self.range)
            .collect();
        heard.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        heard
    }

    /// The live UAVs heard for this tick that the neighbourhood takes, nearest first
    /// (ties by id). With `[net] range_m`, a UAV farther than that at the tick is not heard.
    fn neighbours(&self, k: &Known) -> Vec<usize> {
        let heard = self.heard(k);
        match self.nbo.neighbourhood_radius {
            Neighbourhood::Nearest => heard.iter().take(1).map(|h| h.1).collect(),
            Neighbourhood::Radius(r) => heard.iter().filter(|h| h.0 <= r).map(|h| h.1).collect(),
            Neighbourhood::All => heard.iter().map(|h| h.1).collect(),
        }
    }

    /// Warm-starts from the previous plan: shifted when the neighbours are the same; the
    /// own plan shifted and the others from pursuit when they changed; cold the first time.
    fn solve(&mut self, problem: &NboProblem, nbrs: &[usize]) -> NboSolution {
        let h = self.nbo.horizon;
        match self.prev.as_ref() {
            Some((ids, u)) if ids == nbrs => self.solver.solve_warm(problem, &shifted_guess(u, nbrs.len() + 1, h)),
            Some((_, u)) => {
                let mut guess = pursuit_guess(problem);
                let own = shifted_guess(&u[..2 * h], 1, h);
                guess[..2 * h].copy_from_slice(&own);
                self.solver.solve_warm(problem, &guess)
            }
            None => self.solver.solve_cold(problem),
        }
    }
}

/// What UAV `me` knows of every other live UAV at tick `tick`, for the safety layer: its
/// state of the tick, or its last one and how old it is; a UAV never heard from (its
/// first messages lost) is its start state, which the scenario fixes, as old as the run.
/// And whether the other checks against `me` fully this tick ([`checks_fully`]). With the
/// scoped exchange, only the UAVs of the near list, which holds every UAV within the layer's
/// interaction radius.
pub fn seen(
    me: usize,
    tick: u64,
    heard: &HashMap<usize, UavStateMsg>,
    dead: &BTreeSet<usize>,
    starts: &[UavState],
    near: Option<&[usize]>,
) -> Vec<Other> {
    let ids: Box<dyn Iterator<Item = usize>> = match near {
        Some(n) => Box::new(n.iter().copied()),
        None => Box::new(0..starts.len()),
    };
    ids.filter(|&i| i != me && i < starts.len() && !dead.contains(&i))
        .map(|i| {
            let (state, at) = match heard.get(&i) {
                Some(m) => (state_of(&m.state), m.tick),
                None => (starts[i], 0),
            };
            let seen = match tick.saturating_sub(at) {
                0 => Seen::Now(state),
                age => Seen::Stale(state, age),
            };
            Other { seen, covers: !checks_fully(tick, me, i) }
        })
        .collect()
}

/// The command centre's planner: one NBO over every UAV whose state came.
pub struct CentralPlanner {
    sc: Scenario,
    mission: Box<dyn UavMission>,
    kin: UavParams,
    nbo: NboSection,
    safety: Option<Filter>,
    starts: Vec<UavState>,
    observes: Vec<u32>,
    solver: NboSolver,
    prev: Option<(Vec<usize>, Vec<f64>)>,
    env: Env,
}

/// What the centre knows of the UAVs `ids`: the states (and estimates) they shared, and
/// its own filters (central tracking fusion).
struct AtCentre<'a> {
    ids: &'a [usize],
    latest: &'a HashMap<usize, UavStateMsg>,
    centre: Option<&'a Trackers>,
    observes: &'a [u32],
}

impl Planned for AtCentre<'_> {
    fn count(&self) -> usize {
        self.ids.len()
    }
    fn id(&self, m: usize) -> usize {
        self.ids[m]
    }
    fn state(&self, m: usize) -> UavState {
        state_of(&self.latest[&self.ids[m]].state)
    }
    fn goal(&self, m: usize) -> [f64; 3] {
        self.latest[&self.ids[m]].goal
    }
    fn assigned(&self, m: usize) -> u32 {
        self.observes.get(self.ids[m]).copied().unwrap_or(0)
    }
    fn centre(&self) -> bool {
        true
    }
    /// The estimate the UAV shared.
    fn estimate(&self, m: usize, target: u32) -> Option<Estimate> {
        let shared = self.latest[&self.ids[m]].estimates.iter().find(|e| e.target == target)?;
        Estimate::from_row_major(&shared.x, &shared.p)
    }
    fn centre_estimate(&self, target: u32) -> Option<Estimate> {
        self.centre.and_then(|c| c.get(target)).cloned()
    }
}

impl CentralPlanner {
    /// `starts` are the UAVs' start states, from the configuration reply.
    pub fn new(sc: &Flight, observes: Vec<u32>, starts: Vec<UavState>) -> Self {
        CentralPlanner {
            sc: sc.sc.clone(),
            mission: sc.mission.boxed(),
            kin: sc.kinematics(),
            nbo: sc.nbo().clone(),
            safety: sc.safety_filter(),
            starts,
            observes,
            solver: NboSolver::new(solver_options(sc)),
            prev: None,
            env: sc.mission.uavs().planned_env(),
        }
    }

    /// The mission's objective over the UAVs `ids`, whose states are in `latest`; `centre`
    /// holds the fusion centre's filters (central tracking fusion).
    pub fn objective(
        &self,
        ids: &[usize],
        latest: &HashMap<usize, UavStateMsg>,
        centre: Option<&Trackers>,
    ) -> Objective {
        self.mission.objective(&self.sc, &AtCentre { ids, latest, centre, observes: &self.observes })
    }

    /// Plans tick `tick` for the UAVs `ids` (their states in `latest`). `centre` holds the
    /// fusion centre's filters (central fusion), already updated with this tick's
    /// measurements; `tracks` is their record of the tick, which the plan carries.
    pub fn plan(
        &mut self,
        tick: u64,
        ids: &[usize],
        latest: &HashMap<usize, UavStateMsg>,
        centre: Option<&Trackers>,
        tracks: Vec<TrackRecord>,
        dead: &BTreeSet<usize>,
    ) -> Plan {
        let started = Instant::now();
        let cpu = decswarm_net::thread_cpu_us();
        let uavs: Vec<UavState> = ids.iter().map(|i| state_of(&latest[i].state)).collect();
        let objective = self.objective(ids, latest, centre);
        let problem = NboProblem { env: self.env.clone(), kin: self.kin, weights: self.nbo.weights(), uavs, objective };
        let sol = match self.prev.as_ref() {
            Some((p, u)) if p == ids => {
                self.solver.solve_warm(&problem, &shifted_guess(u, ids.len(), self.nbo.horizon))
            }
            _ => self.solver.solve_cold(&problem),
        };
        self.prev = Some((ids.to_vec(), sol.u.clone()));
        let mut overridden = vec![];
        let mut controls = Vec::with_capacity(ids.len());
        for (m, &i) in ids.iter().enumerate() {
            let mut c = sol.controls[m][0];
            // The same layer as on board, UAV by UAV, from every state the centre holds.
            if let Some(f) = &self.safety {
                let others = seen(i, tick, latest, dead, &self.starts, None);
                let (safe, overrode) = f.filter(&state_of(&latest[&i].state), c, &others);
                c = safe;
                if overrode {
                    overridden.push(i as u32);
                }
            }
            controls.push((i as u32, [c.f, c.phi]));
        }
        let (solve_us, cpu_us) = (started.elapsed().as_secs_f64() * 1e6, decswarm_net::thread_cpu_us() - cpu);
        Plan { tick, controls, solve_us, cpu_us, status: wire_status(sol.status), tracks, overridden }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(id: u32, tick: u64, x: f64, y: f64) -> UavStateMsg {
        UavStateMsg {
            tick,
            id,
            state: [x, y, 10.0, 0.0, 0.0],
            goal: [300.0, 300.0, 0.0],
            estimates: vec![],
            meas: vec![],
        }
    }

    #[test]
    fn a_uav_optimises_with_its_nearest_live_neighbour_of_this_tick() {
        let sc = Scenario::default();
        let mut d = Decider::new(&sc.flight().unwrap(), vec![], sc.setup().unwrap().uav_starts);
        let heard = HashMap::from([
            (1, msg(1, 4, 20.0, 0.0)),
            (2, msg(2, 4, 5.0, 0.0)),
            (3, msg(3, 3, 1.0, 0.0)), // last tick's: not used
            (4, msg(4, 4, 2.0, 0.0)), // dead
        ]);
        let dead = BTreeSet::from([4]);
        let state = UavState { z: 0.0, x: 0.0, y: 0.0, v: 10.0, heading: 0.0 };
        let k = Known {
            me: 0,
            tick: 4,
            state,
            goal: [300.0, 0.0, 0.0],
            trackers: None,
            heard: &heard,
            dead: &dead,
            near: None,
        };
        let c = d.decide(&k);
        assert_eq!((c.tick, c.id, c.neighbours.clone()), (4, 0, vec![2]));
        let kin = sc.flight().unwrap().kinematics();
        assert!(c.f.abs() <= kin.f_max + 1e-9 && c.phi.abs() <= kin.phi_max + 1e-9, "within the bounds");
        assert!(c.f > 0.0, "the goal is 300 m ahead: speed up");
        // the same inputs again warm-start from the shifted plan, and decide the same way
        let again = d.decide(&Known { tick: 4, ..k });
        assert_eq!(again.neighbours, vec![2]);
    }

    #[test]
    fn the_centre_plans_every_uav_it_heard() {
        let sc = Scenario::default();
        let mut p = CentralPlanner::new(&sc.flight().unwrap(), vec![], sc.setup().unwrap().uav_starts);
        let latest = HashMap::from([(0, msg(0, 2, 0.0, 0.0)), (1, msg(1, 2, 30.0, 0.0))]);
        let plan = p.plan(2, &[0, 1], &latest, None, vec![], &BTreeSet::new());
        assert_eq!(plan.tick, 2);
        assert_eq!(plan.controls.iter().map(|c| c.0).collect::<Vec<_>>(), vec![0, 1]);
    }

    /// The planner's one-step covariance of every track it plans for equals the covariance
    /// of the filter that runs, one tick later, when each UAV is where the plan puts it and
    /// each target where its estimate predicts: the planner assumes exactly the
    /// measurements the executing filter gets. Every fusion and measurement mode.
    #[test]
    fn the_planner_predicts_the_filters_that_run() {
        use decswarm_core::nbo::{CostEval, Eval, Workspace};
        use decswarm_core::sensor::row_major;
        use decswarm_mission::scenario::{ControlMode, TrackFusion, TrackMeasure};
        use decswarm_proto::Measurement;

        let modes = [
            (ControlMode::Decentralized, TrackFusion::PerUav, TrackMeasure::Assigned),
            (ControlMode::Decentralized, TrackFusion::PerUav, TrackMeasure::All),
            (ControlMode::Centralized, TrackFusion::PerUav, TrackMeasure::Assigned),
            (ControlMode::Centralized, TrackFusion::PerUav, TrackMeasure::All),
            (ControlMode::Centralized, TrackFusion::Central, TrackMeasure::Assigned),
            (ControlMode::Centralized, TrackFusion::Central, TrackMeasure::All),
        ];
        for (control, fusion, measure) in modes {
            let label = format!("{control:?}/{fusion:?}/{measure:?}");
            let name = |v: &dyn std::fmt::Debug| {
                let d = format!("{v:?}");
                if d == "PerUav" {
                    "per_uav".to_string()
                } else {
                    d.to_lowercase()
                }
            };
            let text = format!(
                "mission = \"tracking\"\ncontrol = \"{}\"\n[uav]\ncount = 4\n[tracking]\ntargets = 2\nfusion = \"{}\"\nmeasure = \"{}\"\n",
                name(&control),
                name(&fusion),
                name(&measure)
            );
            let sc = Scenario::from_toml_str(&text).unwrap();
            let flight = sc.flight().unwrap();
            let tracking = flight.tracking().unwrap();
            let observes = vec![0, 1, 0, 1];
            let states = [
                UavState { z: 0.0, x: 0.0, y: 0.0, v: 10.0, heading: 0.3 },
                UavState { z: 0.0, x: 25.0, y: -10.0, v: 5.0, heading: 2.0 },
                UavState { z: 0.0, x: -40.0, y: 30.0, v: 15.0, heading: -1.0 },
                UavState { z: 0.0, x: 60.0, y: 60.0, v: 0.0, heading: 0.0 },
            ];
            let truth = [[80.0, 40.0], [-60.0, 90.0]];
            let noise = tracking.sensor;
            let measure_at = |i: usize, pos: [f64; 2], at: &dyn Fn(u32) -> [f64; 2]| -> Vec<Measurement> {
                tracking
                    .measured_targets(observes[i])
                    .into_iter()
                    .map(|t| Measurement { target: t, z: at(t), r: row_major(&noise.r(pos, at(t))) })
                    .collect()
            };
            // tick 0: every filter takes its measurements, as the agents run them
            let mut own: Vec<Trackers> = (0..4).map(|_| Trackers::new(tracking, sc.dt)).collect();
            let mut centre = Trackers::new(tracking, sc.dt);
            let meas0: Vec<Vec<Measurement>> =
                (0..4).map(|i| measure_at(i, states[i].pos(), &|t| truth[t as usize])).collect();
            match fusion {
                TrackFusion::PerUav => (0..4).for_each(|i| drop(own[i].step(0, &meas0[i]))),
                TrackFusion::Central => drop(centre.step(0, &meas0.concat())),
            }
            let msgs: HashMap<usize, UavStateMsg> = (0..4)
                .map(|i| {
                    let s = &states[i];
                    let estimates = own[i].estimates();
                    (
                        i,
                        UavStateMsg {
                            tick: 0,
                            id: i as u32,
                            state: decswarm_proto::wire_state(s),
                            goal: [0.0; 3],
                            estimates,
                            meas: vec![],
                        },
                    )
                })
                .collect();
            // the planner's objective, from the agents' own code
            let (ids, objective) = match control {
                ControlMode::Decentralized => {
                    let d = Decider::new(&flight, observes.clone(), sc.setup().unwrap().uav_starts);
                    let dead = BTreeSet::new();
                    let k = Known {
                        me: 0,
                        tick: 0,
                        state: states[0],
                        goal: [0.0; 3],
                        trackers: Some(&own[0]),
                        heard: &msgs,
                        dead: &dead,
                        near: None,
                    };
                    (vec![0, 1], d.objective(&k, &[1]))
                }
                ControlMode::Centralized => {
                    let p = CentralPlanner::new(&flight, observes.clone(), sc.setup().unwrap().uav_starts);
                    let ids = vec![0, 1, 2, 3];
                    let obj = p.objective(&ids, &msgs, (fusion == TrackFusion::Central).then_some(&centre));
                    (ids, obj)
                }
            };
            let Objective::Tracking(tr) = &objective else { panic!("tracking") };
            let h = flight.nbo().horizon;
            let problem = NboProblem {
                env: Env::default(),
                kin: flight.kinematics(),
                weights: flight.nbo().weights(),
                uavs: ids.iter().map(|&i| states[i]).collect(),
                objective: objective.clone(),
            };
            let mut ws = Workspace::default();
            let u: Vec<f64> = (0..problem.n_vars()).map(|v| if v % 2 == 0 { 1.5 } else { -0.2 }).collect();
            ws.evaluate(&problem, &u, Eval { keep_covariances: true, ..CostEval::Exact.into() }, None);
            assert_eq!(ws.covariances.len(), tr.tracks.len() * h, "{label}");
            // tick 1: the filters run with each UAV where the plan put it
            let planned = |i: usize| ws.nominal(ids.iter().position(|&x| x == i).unwrap(), 1, h).pos();
            let model = tracking.model(sc.dt);
            let predicted = |tk: &Trackers, t: u32| {
                let x = &model.f * &tk.get(t).unwrap().x;
                [x[0], x[1]]
            };
            match fusion {
                TrackFusion::PerUav => {
                    for &i in &ids {
                        let m = measure_at(i, planned(i), &|t| predicted(&own[i], t));
                        own[i].step(1, &m);
                    }
                }
                TrackFusion::Central => {
                    let m: Vec<Measurement> =
                        ids.iter().flat_map(|&i| measure_at(i, planned(i), &|t| predicted(&centre, t))).collect();
                    centre.step(1, &m);
                }
            }
            for (ti, track) in tr.tracks.iter().enumerate() {
                let filter = match fusion {
                    TrackFusion::PerUav => own[track.tracker.index].get(track.target),
                    TrackFusion::Central => centre.get(track.target),
                };
                let p = &filter.unwrap().p;
                let planner = &ws.covariances[ti * h];
                let scale = p.amax().max(1.0);
                for (a, b) in p.as_slice().iter().zip(planner) {
                    assert!((a - b).abs() <= 1e-9 * scale, "{label}, track {ti}: filter {a} vs planner {b}");
                }
            }
            let want = match (fusion, control) {
                (TrackFusion::Central, _) => 2,
                (TrackFusion::PerUav, ControlMode::Decentralized) => 1,
                (TrackFusion::PerUav, ControlMode::Centralized) => 4,
            };
            assert_eq!(tr.tracks.len(), want, "{label}");
        }
    }
}
