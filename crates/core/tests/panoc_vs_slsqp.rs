//! PANOC against a reference NLP solver (SLSQP) on random pair instances.
//!
//! Both minimise the same smoothed surrogate with the same analytic gradient and the
//! same box; the comparison is on the thesis's exact J at each solver's answer. SLSQP
//! gets several starts and keeps its best; decswarm makes its cold solve (`solve_cold`:
//! Newton steps then PANOC, from the half and the full pursuit).

use decswarm_core::nbo::{
    pursuit_guess, CostEval, Env, NboProblem, NboSolver, NboWeights, Objective, SolverOptions, Workspace,
};
use decswarm_core::{UavParams, UavState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn instance(rng: &mut ChaCha8Rng, close: bool) -> NboProblem {
    let spread = if close { 8.0 } else { 50.0 };
    let uavs: Vec<UavState> = (0..2)
        .map(|_| UavState {
            z: 0.0,
            x: rng.random_range(-spread..spread),
            y: rng.random_range(-spread..spread),
            v: rng.random_range(0.0..20.0),
            heading: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        })
        .collect();
    let goals: Vec<[f64; 2]> = (0..2)
        .map(|_| {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let r = rng.random_range(20.0..400.0);
            [r * a.cos(), r * a.sin()]
        })
        .collect();
    NboProblem {
        env: Env::default(),
        kin: UavParams::default(),
        weights: NboWeights::default(),
        uavs,
        objective: Objective::formation_2d(goals),
    }
}

fn slsqp_best(p: &NboProblem, starts: &[Vec<f64>]) -> f64 {
    let n = p.n_vars();
    let bounds: Vec<(f64, f64)> = (0..n)
        .map(|i| if i % 2 == 0 { (-p.kin.f_max, p.kin.f_max) } else { (-p.kin.phi_max, p.kin.phi_max) })
        .collect();
    let mut best = f64::INFINITY;
    for x0 in starts {
        let f = |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| -> f64 {
            let mut ws = Workspace::default();
            ws.evaluate(p, x, CostEval::Smooth, g)
        };
        let none: Vec<&dyn slsqp::Func<()>> = vec![];
        let tols = slsqp::StopTols { ftol_rel: 1e-12, xtol_abs: vec![1e-10; n], ..Default::default() };
        let x = match slsqp::minimize(f, x0, &bounds, &none, (), 3000, Some(tols)) {
            Ok((_, x, _)) => x,
            Err((_, x, _)) => x,
        };
        let j = Workspace::default().evaluate(p, &x, CostEval::Exact, None);
        if j.is_finite() {
            best = best.min(j);
        }
    }
    best
}

#[test]
fn panoc_is_within_one_percent_of_slsqp_on_random_pairs() {
    let mut rng = ChaCha8Rng::seed_from_u64(2020);
    let mut solver = NboSolver::new(SolverOptions::default());
    let mut worst: f64 = 0.0;
    let n_instances = 60;
    for i in 0..n_instances {
        let p = instance(&mut rng, i % 3 == 0);
        let n = p.n_vars();
        let zero = vec![0.0; n];
        let pursuit = pursuit_guess(&p);
        let sol = solver.solve_cold(&p);
        let mut starts = vec![zero.clone(), pursuit.clone()];
        for _ in 0..4 {
            starts.push(
                (0..n)
                    .map(|k| if k % 2 == 0 { rng.random_range(-5.0..5.0) } else { rng.random_range(-0.78..0.78) })
                    .collect(),
            );
        }
        let reference = slsqp_best(&p, &starts);
        let ratio = sol.cost / reference;
        worst = worst.max(ratio);
        assert!(
            sol.cost <= reference * 1.01 + 1e-6,
            "instance {i}: PANOC J = {} ({:?}, {} it), SLSQP best J = {reference}",
            sol.cost,
            sol.status,
            sol.iterations
        );
    }
    eprintln!("worst PANOC/SLSQP cost ratio over {n_instances} instances: {worst:.6}");
}

/// Random pair 17 of the criterion bench (`DECSWARM_BENCH_INSTANCES`): both pursuit starts
/// end with the UAVs passing on one side, 0.07 % above IPOPT's best of five starts
/// (3295.62296, `docs/bench/ipopt_slsqp.py`); the start with the first UAV's banks
/// mirrored reaches IPOPT's level.
#[test]
fn the_mirrored_start_finds_the_other_side_of_a_pass() {
    let p = NboProblem {
        env: Env::default(),
        kin: UavParams::default(),
        weights: NboWeights::default(),
        uavs: vec![
            UavState {
                z: 0.0,
                x: 60.98341328516046,
                y: 78.18676515252969,
                v: 0.7187683625782038,
                heading: -1.227268103800696,
            },
            UavState {
                z: 0.0,
                x: 54.00626818139872,
                y: 76.19404849441727,
                v: 4.909917488023696,
                heading: 1.929545821135335,
            },
        ],
        objective: Objective::formation_2d(vec![
            [254.41445734796667, 208.18793458232307],
            [298.65159012234625, 166.43346430313028],
        ]),
    };
    let ipopt = 3295.622955276557;
    let j = NboSolver::new(SolverOptions::default()).solve_cold(&p).cost;
    assert!(j <= ipopt * (1.0 + 1e-6), "cold solve J = {j}, IPOPT's best {ipopt}");
}

/// Random 9-UAV instance 2 of the criterion bench (seed 15): the half and the full pursuit
/// both end 8.9e-4 above IPOPT's best of five starts (17261.11862,
/// `docs/bench/ipopt_slsqp.py`), with UAV 2 passing its group on one side; re-solving that
/// group from UAV 2's mirrored pursuit (`mirror_groups`) ends below IPOPT's level.
#[test]
fn the_groups_mirrored_starts_find_the_other_side_of_a_pass() {
    let s = |x, y, v, heading| UavState { z: 0.0, x, y, v, heading };
    let p = NboProblem {
        env: Env::default(),
        kin: UavParams::default(),
        weights: NboWeights::default(),
        uavs: vec![
            s(62.91386276614874, 58.871509476326686, 14.539937355513803, 2.715980724162227),
            s(71.93775932618945, 53.359947463251345, 0.6584703335816666, 0.5674810752309787),
            s(86.75659241465348, 60.91418055079107, 11.069870965360664, -2.516066889787764),
            s(87.49425508020063, 54.239039261370195, 19.582364277291727, -2.91531064893794),
            s(39.95398813001118, 37.37037673561392, 19.12247601344168, 2.2692764124883613),
            s(32.35671650073715, 97.02433660241002, 7.164250209104326, 2.3125595425742125),
            s(83.52155273007176, 88.64931734220045, 7.49892885821223, 2.9921581167800007),
            s(49.617114038525, 17.445516116685724, 6.276881798739042, 0.6445073583761913),
            s(24.799041625545783, 46.54698300287734, 7.16723873690702, 2.873706514928231),
        ],
        objective: Objective::formation_2d(vec![
            [359.44885961692455, 246.74622489569697],
            [261.9984044451976, 206.0569340131839],
            [289.40759568964165, 247.7662158966823],
            [286.04025516159004, 235.10140942919145],
            [295.5004329508516, 127.62728550449856],
            [245.63101706844182, 199.5772818865617],
            [298.2088411716136, 190.14145816052624],
            [354.84448595357355, 190.89626005705807],
            [226.48627599622782, 232.1261437187598],
        ]),
    };
    let ipopt = 17261.118615830997;
    let j = NboSolver::new(SolverOptions::default()).solve_cold(&p).cost;
    assert!(j <= ipopt * (1.0 + 1e-6), "cold solve J = {j}, IPOPT's best {ipopt}");
}
