//! The UAVs' decisions as pure functions of what a UAV (or the command centre) knows: its
//! own state, the states it received for the tick, and its previous plan. No zenoh here.

use std::collections::{BTreeSet, HashMap};
use std::time::Instant;

use decswarm_core::kalman::Estimate;
use decswarm_core::nbo::{
    pursuit_guess, shifted_guess, NboProblem, NboSolution, NboSolver, Objective, SolveStatus, SolverOptions,
    TrackingObjective,
};
use decswarm_core::scenario::{Clock, Mission, Neighbourhood, Scenario};
use decswarm_core::target::TargetModel;
use decswarm_core::UavState;
use decswarm_proto::{ControlMsg, Plan, UavStateMsg, WireStatus};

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
    /// The target it tracks, and its filter's estimate of it (tracking).
    pub my_target: u32,
    pub kf: Option<&'a Estimate>,
    /// The latest state received from each other UAV.
    pub heard: &'a HashMap<usize, UavStateMsg>,
    pub dead: &'a BTreeSet<usize>,
}

/// A UAV's decision maker: the solver, and the previous plan it warm-starts from.
pub struct Decider {
    sc: Scenario,
    model: TargetModel,
    solver: NboSolver,
    prev: Option<(Vec<usize>, Vec<f64>)>,
}

impl Decider {
    pub fn new(sc: &Scenario) -> Self {
        let model = TargetModel::new(sc.tracking.target_model, sc.dt, sc.tracking.q);
        Decider { sc: sc.clone(), model, solver: NboSolver::new(solver_options(sc)), prev: None }
    }

    /// The decentralized decision: pick the neighbours among the states received for the
    /// tick, solve NBO over them jointly, apply only the own first control.
    pub fn decide(&mut self, k: &Known) -> ControlMsg {
        let started = Instant::now();
        let cpu = decswarm_net::thread_cpu_us();
        let nbrs = self.neighbours(k);
        let mut uavs = vec![k.state];
        uavs.extend(nbrs.iter().map(|i| state_of(&k.heard[i].state)));
        let objective = match self.sc.mission {
            Mission::Formation => self.formation(k, &nbrs),
            Mission::Tracking => self.tracking(k, &nbrs),
            Mission::Fusion => unreachable!("the fusion mission has no UAVs"),
        };
        let problem = NboProblem { kin: self.sc.kinematics(), weights: self.sc.nbo.weights(), uavs, objective };
        let sol = self.solve(&problem, &nbrs);
        if !sol.cost.is_finite() || sol.status != SolveStatus::Converged {
            tracing::debug!("tick {}: solve {:?}, J = {}, nbrs {:?}", k.tick, sol.status, sol.cost, nbrs);
        }
        self.prev = Some((nbrs.clone(), sol.u.clone()));
        let c = sol.controls[0][0];
        ControlMsg {
            tick: k.tick,
            id: k.me as u32,
            f: c.f,
            phi: c.phi,
            solve_us: started.elapsed().as_secs_f64() * 1e6,
            cpu_us: decswarm_net::thread_cpu_us() - cpu,
            status: wire_status(sol.status),
            neighbours: nbrs.iter().map(|&i| i as u32).collect(),
            estimate: k.kf.map(|e| [e.x[0], e.x[1]]),
        }
    }

    /// The live UAVs heard for this tick that the neighbourhood takes, nearest first
    /// (ties by id).
    fn neighbours(&self, k: &Known) -> Vec<usize> {
        let mut heard: Vec<(f64, usize)> = k
            .heard
            .iter()
            .filter(|(i, m)| m.tick == k.tick && !k.dead.contains(*i))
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

    /// Tracking: the own filter's target, and each neighbour's target as the neighbour
    /// shares it (a target shared by two UAVs is one target of the problem).
    fn tracking(&self, k: &Known, nbrs: &[usize]) -> Objective {
        let sc = &self.sc;
        let mine = k.kf.cloned().unwrap_or_else(|| tracking_prior(sc, &self.model, [k.state.x, k.state.y]));
        let mut targets = vec![mine];
        let mut ids = vec![k.my_target];
        let mut observes = vec![0usize];
        for i in nbrs {
            let (t, est) = match &k.heard[i].estimate {
                Some(e) => (e.target, Estimate::from_row_major(&e.x, &e.p)),
                None => (k.my_target, None),
            };
            match ids.iter().position(|&x| x == t) {
                Some(p) => observes.push(p),
                None => {
                    ids.push(t);
                    targets.push(est.unwrap_or_else(|| targets[0].clone()));
                    observes.push(targets.len() - 1);
                }
            }
        }
        Objective::Tracking(TrackingObjective {
            model: self.model.clone(),
            noise: sc.tracking.sensor,
            targets,
            observes,
        })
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
            None => {
                let zero = vec![0.0; problem.n_vars()];
                self.solver.solve_best(problem, &[&zero, &pursuit_guess(problem)])
            }
        }
    }
}

/// The command centre's planner: one NBO over every UAV whose state came.
pub struct CentralPlanner {
    sc: Scenario,
    model: TargetModel,
    observes: Vec<u32>,
    solver: NboSolver,
    prev: Option<(Vec<usize>, Vec<f64>)>,
}

impl CentralPlanner {
    pub fn new(sc: &Scenario, observes: Vec<u32>) -> Self {
        let model = TargetModel::new(sc.tracking.target_model, sc.dt, sc.tracking.q);
        CentralPlanner { sc: sc.clone(), model, observes, solver: NboSolver::new(solver_options(sc)), prev: None }
    }

    /// Plans tick `tick` for the UAVs `ids` (their states in `latest`).
    pub fn plan(&mut self, tick: u64, ids: &[usize], latest: &HashMap<usize, UavStateMsg>) -> Plan {
        let started = Instant::now();
        let cpu = decswarm_net::thread_cpu_us();
        let uavs: Vec<UavState> = ids.iter().map(|i| state_of(&latest[i].state)).collect();
        let sc = &self.sc;
        let objective = match sc.mission {
            Mission::Formation => Objective::Formation { goals: ids.iter().map(|i| latest[i].goal).collect() },
            Mission::Tracking => {
                let targets = (0..sc.tracking.targets)
                    .map(|t| {
                        ids.iter()
                            .filter_map(|i| latest[i].estimate.as_ref())
                            .find(|e| e.target as usize == t)
                            .and_then(|e| Estimate::from_row_major(&e.x, &e.p))
                            .unwrap_or_else(|| tracking_prior(sc, &self.model, [uavs[0].x, uavs[0].y]))
                    })
                    .collect();
                let observes = ids.iter().map(|&i| self.observes.get(i).copied().unwrap_or(0) as usize).collect();
                Objective::Tracking(TrackingObjective {
                    model: self.model.clone(),
                    noise: sc.tracking.sensor,
                    targets,
                    observes,
                })
            }
            Mission::Fusion => unreachable!("the fusion mission has no UAVs"),
        };
        let problem = NboProblem { kin: sc.kinematics(), weights: sc.nbo.weights(), uavs, objective };
        let sol = match self.prev.as_ref() {
            Some((p, u)) if p == ids => self.solver.solve_warm(&problem, &shifted_guess(u, ids.len(), sc.nbo.horizon)),
            _ => {
                let zero = vec![0.0; problem.n_vars()];
                self.solver.solve_best(&problem, &[&zero, &pursuit_guess(&problem)])
            }
        };
        self.prev = Some((ids.to_vec(), sol.u.clone()));
        let controls =
            ids.iter().enumerate().map(|(m, &i)| (i as u32, [sol.controls[m][0].f, sol.controls[m][0].phi])).collect();
        let (solve_us, cpu_us) = (started.elapsed().as_secs_f64() * 1e6, decswarm_net::thread_cpu_us() - cpu);
        Plan { tick, controls, solve_us, cpu_us, status: wire_status(sol.status) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(id: u32, tick: u64, x: f64, y: f64) -> UavStateMsg {
        UavStateMsg { tick, id, state: [x, y, 10.0, 0.0], goal: [300.0, 300.0], estimate: None }
    }

    #[test]
    fn a_uav_optimises_with_its_nearest_live_neighbour_of_this_tick() {
        let sc = Scenario::default();
        let mut d = Decider::new(&sc);
        let heard = HashMap::from([
            (1, msg(1, 4, 20.0, 0.0)),
            (2, msg(2, 4, 5.0, 0.0)),
            (3, msg(3, 3, 1.0, 0.0)), // last tick's: not used
            (4, msg(4, 4, 2.0, 0.0)), // dead
        ]);
        let dead = BTreeSet::from([4]);
        let state = UavState { x: 0.0, y: 0.0, v: 10.0, heading: 0.0 };
        let k = Known { me: 0, tick: 4, state, goal: [300.0, 0.0], my_target: 0, kf: None, heard: &heard, dead: &dead };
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
        let mut p = CentralPlanner::new(&sc, vec![]);
        let latest = HashMap::from([(0, msg(0, 2, 0.0, 0.0)), (1, msg(1, 2, 30.0, 0.0))]);
        let plan = p.plan(2, &[0, 1], &latest);
        assert_eq!(plan.tick, 2);
        assert_eq!(plan.controls.iter().map(|c| c.0).collect::<Vec<_>>(), vec![0, 1]);
    }
}
