//! Criterion benchmarks of the hot paths: the pair NBO solve (2 UAVs, H = 7, 28 variables),
//! the centralized solve (9 UAVs, 126 variables), one Kalman step and one fusion step.
//!
//! Run: `cargo bench -p decswarm-core --bench core`

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use decswarm_core::formation::Shape;
use decswarm_core::fusion::{self, Neighbour};
use decswarm_core::kalman::Estimate;
use decswarm_core::nbo::{pursuit_guess, shifted_guess, NboProblem, NboSolver, NboWeights, Objective, SolverOptions};
use decswarm_core::sensor::SensorNoise;
use decswarm_core::target::{TargetKind, TargetModel};
use decswarm_core::{UavParams, UavState};
use nalgebra::{DMatrix, DVector, Vector2};

/// 9 UAVs on a 3×3 grid 30 m apart in the 100×100 m start box, heading for a circle of
/// r = 50 m at (300, 300), as in the formation scenario.
fn swarm() -> (Vec<UavState>, Vec<[f64; 2]>) {
    let uavs = (0..9)
        .map(|i| UavState { x: -30.0 + 30.0 * (i % 3) as f64, y: -30.0 + 30.0 * (i / 3) as f64, v: 5.0, heading: 0.3 })
        .collect();
    let goals = Shape::Circle { center: [300.0, 300.0], radius: 50.0 }.goals(9);
    (uavs, goals)
}

fn bench_nbo(c: &mut Criterion) {
    let (uavs, goals) = swarm();
    let pair = NboProblem {
        kin: UavParams::default(),
        weights: NboWeights::default(),
        uavs: vec![uavs[4], uavs[5]],
        objective: Objective::Formation { goals: vec![goals[4], goals[5]] },
    };
    let central = NboProblem {
        kin: UavParams::default(),
        weights: NboWeights::default(),
        uavs: uavs.clone(),
        objective: Objective::Formation { goals: goals.clone() },
    };
    let mut solver = NboSolver::new(SolverOptions::default());
    let pair_start = pursuit_guess(&pair);
    let zero = vec![0.0; pair.n_vars()];
    c.bench_function("nbo_pair_solve_h7_cold", |b| {
        b.iter(|| black_box(solver.solve_best(&pair, &[&zero, &pair_start])))
    });
    // What an agent does every tick after the first: one solve from the previous tick's
    // solution shifted by a step, after the swarm moved by that step.
    let first = solver.solve_best(&pair, &[&zero, &pair_start]);
    let mut next = pair.clone();
    for (m, s) in next.uavs.iter_mut().enumerate() {
        *s = decswarm_core::kinematics::step(s, &first.controls[m][0], &next.kin);
    }
    let warm = shifted_guess(&first.u, 2, 7);
    c.bench_function("nbo_pair_solve_h7_warm", |b| b.iter(|| black_box(solver.solve(&next, &warm))));
    let central_start = pursuit_guess(&central);
    let zero9 = vec![0.0; central.n_vars()];
    c.bench_function("nbo_central_solve_9uav_h7", |b| {
        b.iter(|| black_box(solver.solve_best(&central, &[&zero9, &central_start])))
    });
    let first = solver.solve_best(&central, &[&zero9, &central_start]);
    let mut next = central.clone();
    for (m, s) in next.uavs.iter_mut().enumerate() {
        *s = decswarm_core::kinematics::step(s, &first.controls[m][0], &next.kin);
    }
    let warm = shifted_guess(&first.u, 9, 7);
    c.bench_function("nbo_central_solve_9uav_h7_warm", |b| b.iter(|| black_box(solver.solve(&next, &warm))));
}

fn estimate(model: &TargetModel, shift: f64) -> Estimate {
    let x = model.state([100.0 + shift, 50.0], [5.0, 1.0]);
    let p = DMatrix::from_diagonal(&DVector::from_fn(model.dim(), |i, _| if i < 2 { 25.0 + shift } else { 4.0 }));
    Estimate::new(x, p)
}

fn bench_filters(c: &mut Criterion) {
    let model = TargetModel::new(TargetKind::Nca, 0.5, 0.1);
    let noise = SensorNoise::default();
    let r = noise.r([0.0, 0.0], [100.0, 50.0]);
    let z = Vector2::new(101.0, 49.0);
    c.bench_function("kalman_step_nca6", |b| {
        b.iter(|| {
            let mut e = estimate(&model, 0.0);
            e.predict(&model);
            e.update(&model, &z, &r).ok();
            black_box(e)
        })
    });
    let own = estimate(&model, 0.0);
    let nbrs: Vec<Estimate> = (1..4).map(|k| estimate(&model, k as f64)).collect();
    let refs: Vec<&Estimate> = nbrs.iter().collect();
    c.bench_function("fusion_step_consensus_3nbrs", |b| {
        b.iter(|| black_box(fusion::average_consensus(&own, &refs, 0.5)))
    });
    c.bench_function("fusion_step_bayesian_3nbrs", |b| b.iter(|| black_box(fusion::bayesian(&own, &refs))));
    let nb: Vec<Neighbour<'_, Estimate>> = nbrs.iter().map(|e| Neighbour { est: e, degree: 3 }).collect();
    c.bench_function("fusion_step_metropolis_3nbrs", |b| b.iter(|| black_box(fusion::metropolis(&own, 3, &nb))));
    c.bench_function("fusion_step_ci_3nbrs", |b| b.iter(|| black_box(fusion::covariance_intersection(&own, &refs))));
}

criterion_group!(benches, bench_nbo, bench_filters);
criterion_main!(benches);
