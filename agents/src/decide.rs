//! The UAVs' decisions as pure functions of what a UAV (or the command centre) knows: its
//! own state, the states it received for the tick, and its previous plan. No zenoh here.

use std::collections::{BTreeSet, HashMap};
use std::time::Instant;

use decswarm_core::ids::AgentId;
use decswarm_core::kalman::Estimate;
use decswarm_core::nbo::{
    pursuit_guess, shifted_guess, NboProblem, NboSolution, NboSolver, Objective, SolveStatus, SolverOptions, Track,
    TrackingObjective,
};
use decswarm_core::safety::{checks_fully, Filter, Other, Seen};
use decswarm_core::target::TargetModel;
use decswarm_core::UavState;
use decswarm_mission::scenario::{Clock, Neighbourhood, Scenario, TrackFusion, UavMission};
use decswarm_proto::{ControlMsg, Plan, TrackRecord, UavStateMsg, WireStatus};

use crate::track::Trackers;

pub fn state_of(w: &[f64; 4]) -> UavState {
    UavState { x: w[0], y: w[1], v: w[2], heading: w[3] }
}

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
pub fn solver_options(sc: &Scenario) -> SolverOptions {
    SolverOptions {
        max_iterations: sc.nbo.max_iterations,
        tolerance: sc.nbo.tolerance,
        deadline_ms: match sc.clock {
            Clock::Lockstep => 0.0,
            Clock::Realtime => 500.0 * sc.dt / sc.speed,
        },
        ..SolverOptions::default()
    }
}

/// The tracking prior of a target: truth-free, from the scenario's P₀ around a position.
pub fn tracking_prior(sc: &Scenario, model: &TargetModel, at: [f64; 2]) -> Estimate {
    let t = &sc.tracking;
    Estimate::new(model.state(at, [0.0, 0.0]), model.p0(t.p0_pos, t.p0_vel, t.p0_acc))
}

/// What one UAV knows when it decides tick `tick`.
pub struct Known<'a> {
    pub me: usize,
    pub tick: u64,
    pub state: UavState,
    pub goal: [f64; 2],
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
    sc: Scenario,
    mission: UavMission,
    safety: Option<Filter>,
    starts: Vec<UavState>,
    model: TargetModel,
    /// observes[i] is the target UAV i is assigned to (tracking).
    observes: Vec<u32>,
    solver: NboSolver,
    prev: Option<(Vec<usize>, Vec<f64>)>,
}

/// The prior a planner assumes for UAV `i`'s filter of `target`: the estimate the UAV
/// shared, or the scenario's prior around the UAV when it has none yet.
fn shared_prior(sc: &Scenario, model: &TargetModel, m: &UavStateMsg, target: u32) -> Estimate {
    m.estimates
        .iter()
        .find(|e| e.target == target)
        .and_then(|e| Estimate::from_row_major(&e.x, &e.p))
        .unwrap_or_else(|| tracking_prior(sc, model, [m.state[0], m.state[1]]))
}

impl Decider {
    pub fn new(sc: &Scenario, mission: UavMission, observes: Vec<u32>) -> Self {
        let model = TargetModel::new(sc.tracking.target_model, sc.dt, sc.tracking.q);
        let (safety, starts) = (sc.safety_filter(), starts(sc));
        let solver = NboSolver::new(solver_options(sc));
        Decider { sc: sc.clone(), mission, safety, starts, model, observes, solver, prev: None }
    }

    fn assigned(&self, i: usize) -> u32 {
        self.observes.get(i).copied().unwrap_or(0)
    }

    /// The decentralized decision: pick the neighbours among the states received for the
    /// tick, solve NBO over them jointly, apply only the own first control.
    pub fn decide(&mut self, k: &Known) -> ControlMsg {
        let started = Instant::now();
        let cpu = decswarm_net::thread_cpu_us();
        let nbrs = self.neighbours(k);
        let mut uavs = vec![k.state];
        uavs.extend(nbrs.iter().map(|i| state_of(&k.heard[i].state)));
        let objective = match self.mission {
            UavMission::Formation => self.formation(k, &nbrs),
            UavMission::Tracking => self.tracking(k, &nbrs),
        };
        let problem = NboProblem { kin: self.sc.kinematics(), weights: self.sc.nbo.weights(), uavs, objective };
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
            solve_us: started.elapsed().as_secs_f64() * 1e6,
            cpu_us: decswarm_net::thread_cpu_us() - cpu,
            status: wire_status(sol.status),
            neighbours: nbrs.iter().map(|&i| i as u32).collect(),
            tracks: vec![],
            safety: overrode,
        }
    }

    /// The live UAVs heard for this tick that the neighbourhood takes, nearest first
    /// (ties by id).
    fn neighbours(&self, k: &Known) -> Vec<usize> {
        let mut heard: Vec<(f64, usize)> = k
            .heard
            .iter()
            .filter(|(i, m)| m.tick == k.tick && !k.dead.contains(*i) && k.in_scope(**i))
            .map(|(&i, m)| (k.state.dist(&state_of(&m.state)), i))
            .collect();
        heard.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        match self.sc.nbo.neighbourhood_radius {
            Neighbourhood::Nearest => heard.iter().take(1).map(|h| h.1).collect(),
            Neighbourhood::Radius(r) => heard.iter().filter(|h| h.0 <= r).map(|h| h.1).collect(),
            Neighbourhood::All => heard.iter().map(|h| h.1).collect(),
        }
    }

    fn formation(&self, k: &Known, nbrs: &[usize]) -> Objective {
        let mut goals = vec![k.goal];
        goals.extend(nbrs.iter().map(|i| k.heard[i].goal));
        Objective::Formation { goals }
    }

    /// Tracking (per-UAV fusion, the only kind a decentralized run has): the thesis's
    /// cost at UAV i (eq. 3.1) is w1·tr P of its own filter of its assigned target, fed by
    /// its own measurements only, plus the collision term with its neighbour. The
    /// neighbour's controls are optimised jointly, but its filter is not UAV i's cost (its
    /// own planner scores it). A UAV's filters of other targets (`measure = "all"`) are
    /// scored but not planned for.
    pub fn tracking(&self, k: &Known, _nbrs: &[usize]) -> Objective {
        let sc = &self.sc;
        let mine = self.assigned(k.me);
        let own = k.trackers.and_then(|t| t.get(mine)).cloned();
        let prior = own.unwrap_or_else(|| tracking_prior(sc, &self.model, [k.state.x, k.state.y]));
        let tracks = vec![Track { tracker: AgentId::uav(k.me), target: mine, prior, observers: vec![0] }];
        Objective::Tracking(TrackingObjective { model: self.model.clone(), noise: sc.tracking.sensor, tracks })
    }

    /// Warm-starts from the previous plan: shifted when the neighbours are the same; the
    /// own plan shifted and the others from pursuit when they changed; cold the first time.
    fn solve(&mut self, problem: &NboProblem, nbrs: &[usize]) -> NboSolution {
        let h = self.sc.nbo.horizon;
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

/// Every UAV's start state, as the scenario fixes it (the safety layer's knowledge of a
/// UAV not heard from yet).
pub fn starts(sc: &Scenario) -> Vec<UavState> {
    match sc.mission.uav() {
        Some(_) => sc.setup().map(|s| s.uav_starts).unwrap_or_default(),
        None => vec![],
    }
}

/// The command centre's planner: one NBO over every UAV whose state came.
pub struct CentralPlanner {
    sc: Scenario,
    mission: UavMission,
    safety: Option<Filter>,
    starts: Vec<UavState>,
    model: TargetModel,
    observes: Vec<u32>,
    solver: NboSolver,
    prev: Option<(Vec<usize>, Vec<f64>)>,
}

impl CentralPlanner {
    pub fn new(sc: &Scenario, mission: UavMission, observes: Vec<u32>) -> Self {
        let model = TargetModel::new(sc.tracking.target_model, sc.dt, sc.tracking.q);
        let safety = sc.safety_filter();
        CentralPlanner {
            sc: sc.clone(),
            mission,
            safety,
            starts: starts(sc),
            model,
            observes,
            solver: NboSolver::new(solver_options(sc)),
            prev: None,
        }
    }

    /// The tracking objective over the UAVs `ids`. Per-UAV fusion: each UAV's filter of
    /// its assigned target, fed by its own measurements, from the estimates the UAVs
    /// shared. Central fusion: the centre's filter of every target, fed by every UAV that
    /// measures it (`tracking.measure`), from the centre's own filters.
    pub fn tracking(
        &self,
        ids: &[usize],
        latest: &HashMap<usize, UavStateMsg>,
        centre: Option<&Trackers>,
    ) -> Objective {
        let sc = &self.sc;
        let assigned = |i: usize| self.observes.get(i).copied().unwrap_or(0);
        let tracks = match sc.track_fusion() {
            TrackFusion::PerUav => ids
                .iter()
                .enumerate()
                .map(|(m, &i)| Track {
                    tracker: AgentId::uav(i),
                    target: assigned(i),
                    prior: shared_prior(sc, &self.model, &latest[&i], assigned(i)),
                    observers: vec![m],
                })
                .collect(),
            TrackFusion::Central => (0..sc.tracking.targets as u32)
                .map(|t| {
                    let first = &latest[&ids[0]].state;
                    let prior = centre
                        .and_then(|c| c.get(t))
                        .cloned()
                        .unwrap_or_else(|| tracking_prior(sc, &self.model, [first[0], first[1]]));
                    let observers =
                        (0..ids.len()).filter(|&m| sc.measured_targets(assigned(ids[m])).contains(&t)).collect();
                    Track { tracker: AgentId::CENTRAL, target: t, prior, observers }
                })
                .collect(),
        };
        Objective::Tracking(TrackingObjective { model: self.model.clone(), noise: sc.tracking.sensor, tracks })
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
        let sc = &self.sc;
        let objective = match self.mission {
            UavMission::Formation => Objective::Formation { goals: ids.iter().map(|i| latest[i].goal).collect() },
            UavMission::Tracking => self.tracking(ids, latest, centre),
        };
        let problem = NboProblem { kin: sc.kinematics(), weights: sc.nbo.weights(), uavs, objective };
        let sol = match self.prev.as_ref() {
            Some((p, u)) if p == ids => self.solver.solve_warm(&problem, &shifted_guess(u, ids.len(), sc.nbo.horizon)),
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
        UavStateMsg { tick, id, state: [x, y, 10.0, 0.0], goal: [300.0, 300.0], estimates: vec![], meas: vec![] }
    }

    #[test]
    fn a_uav_optimises_with_its_nearest_live_neighbour_of_this_tick() {
        let sc = Scenario::default();
        let mut d = Decider::new(&sc, UavMission::Formation, vec![]);
        let heard = HashMap::from([
            (1, msg(1, 4, 20.0, 0.0)),
            (2, msg(2, 4, 5.0, 0.0)),
            (3, msg(3, 3, 1.0, 0.0)), // last tick's: not used
            (4, msg(4, 4, 2.0, 0.0)), // dead
        ]);
        let dead = BTreeSet::from([4]);
        let state = UavState { x: 0.0, y: 0.0, v: 10.0, heading: 0.0 };
        let k =
            Known { me: 0, tick: 4, state, goal: [300.0, 0.0], trackers: None, heard: &heard, dead: &dead, near: None };
        let c = d.decide(&k);
        assert_eq!((c.tick, c.id, c.neighbours.clone()), (4, 0, vec![2]));
        let kin = sc.kinematics();
        assert!(c.f.abs() <= kin.f_max + 1e-9 && c.phi.abs() <= kin.phi_max + 1e-9, "within the bounds");
        assert!(c.f > 0.0, "the goal is 300 m ahead: speed up");
        // the same inputs again warm-start from the shifted plan, and decide the same way
        let again = d.decide(&Known { tick: 4, ..k });
        assert_eq!(again.neighbours, vec![2]);
    }

    #[test]
    fn the_centre_plans_every_uav_it_heard() {
        let sc = Scenario::default();
        let mut p = CentralPlanner::new(&sc, UavMission::Formation, vec![]);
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
        use decswarm_mission::scenario::{ControlMode, Mission, TrackMeasure};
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
            let mut sc = Scenario { mission: Mission::Tracking, control, ..Scenario::default() };
            sc.uav.count = 4;
            sc.tracking.targets = 2;
            sc.tracking.fusion = Some(fusion);
            sc.tracking.measure = measure;
            sc.validate().unwrap();
            let observes = vec![0, 1, 0, 1];
            let states = [
                UavState { x: 0.0, y: 0.0, v: 10.0, heading: 0.3 },
                UavState { x: 25.0, y: -10.0, v: 5.0, heading: 2.0 },
                UavState { x: -40.0, y: 30.0, v: 15.0, heading: -1.0 },
                UavState { x: 60.0, y: 60.0, v: 0.0, heading: 0.0 },
            ];
            let truth = [[80.0, 40.0], [-60.0, 90.0]];
            let noise = sc.tracking.sensor;
            let measure_at = |i: usize, pos: [f64; 2], at: &dyn Fn(u32) -> [f64; 2]| -> Vec<Measurement> {
                sc.measured_targets(observes[i])
                    .into_iter()
                    .map(|t| Measurement { target: t, z: at(t), r: row_major(&noise.r(pos, at(t))) })
                    .collect()
            };
            // tick 0: every filter takes its measurements, as the agents run them
            let mut own: Vec<Trackers> = (0..4).map(|_| Trackers::new(&sc)).collect();
            let mut centre = Trackers::new(&sc);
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
                            state: [s.x, s.y, s.v, s.heading],
                            goal: [0.0; 2],
                            estimates,
                            meas: vec![],
                        },
                    )
                })
                .collect();
            // the planner's objective, from the agents' own code
            let (ids, objective) = match control {
                ControlMode::Decentralized => {
                    let d = Decider::new(&sc, UavMission::Tracking, observes.clone());
                    let dead = BTreeSet::new();
                    let k = Known {
                        me: 0,
                        tick: 0,
                        state: states[0],
                        goal: [0.0; 2],
                        trackers: Some(&own[0]),
                        heard: &msgs,
                        dead: &dead,
                        near: None,
                    };
                    (vec![0, 1], d.tracking(&k, &[1]))
                }
                ControlMode::Centralized => {
                    let p = CentralPlanner::new(&sc, UavMission::Tracking, observes.clone());
                    let ids = vec![0, 1, 2, 3];
                    let obj = p.tracking(&ids, &msgs, (fusion == TrackFusion::Central).then_some(&centre));
                    (ids, obj)
                }
            };
            let Objective::Tracking(tr) = &objective else { panic!("tracking") };
            let h = sc.nbo.horizon;
            let problem = NboProblem {
                kin: sc.kinematics(),
                weights: sc.nbo.weights(),
                uavs: ids.iter().map(|&i| states[i]).collect(),
                objective: objective.clone(),
            };
            let mut ws = Workspace::default();
            let u: Vec<f64> = (0..problem.n_vars()).map(|v| if v % 2 == 0 { 1.5 } else { -0.2 }).collect();
            ws.evaluate(&problem, &u, Eval { keep_covariances: true, ..CostEval::Exact.into() }, None);
            assert_eq!(ws.covariances.len(), tr.tracks.len() * h, "{label}");
            // tick 1: the filters run with each UAV where the plan put it
            let planned = |i: usize| ws.nominal(ids.iter().position(|&x| x == i).unwrap(), 1, h).pos();
            let model = TargetModel::new(sc.tracking.target_model, sc.dt, sc.tracking.q);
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
