//! Criterion benchmarks of the hot paths: the pair NBO solve (2 UAVs, H = 7, 28 variables),
//! the centralized solve (9 UAVs, 126 variables), one Kalman step and one fusion step
//! (the world's scope lists are `decswarm-mission`'s bench).
//!
//! Cold solves on random instances too, from a fixed seed, so that the figures
//! are not those of one favourable instance: 30 pairs (positions in a 100 m box, the
//! second UAV within 25 m of the first, speeds 0–20 m/s, any heading, goals about 300 m
//! away) and 10 nine-UAV centralized instances. Before timing them, the bench prints each
//! set's median, 90th percentile and iterations over its instances (the best of 5 solves
//! each), and its cost against SLSQP's best of five starts.
//!
//! And the optimal assignment at 100, 300 and 1000 UAVs (`assignment/optimal_N`).
//!
//! Run: `cargo bench -p decswarm-core --bench core`. `DECSWARM_BENCH_SEED=N` draws the
//! random sets from seed N instead of 15 (another draw of the same recipe, to check that a
//! figure is not the one set's).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use decswarm_core::formation::Shape;
use decswarm_core::fusion::{self, Neighbour};
use decswarm_core::kalman::Estimate;
use decswarm_core::nbo::{
    pursuit_guess, shifted_guess, Env, NboProblem, NboSolver, NboWeights, Objective, SolverOptions,
};
use decswarm_core::sensor::SensorNoise;
use decswarm_core::target::{TargetKind, TargetModel};
use decswarm_core::{UavParams, UavState};
use nalgebra::{DMatrix, DVector, Vector2};

/// 9 UAVs on a 3×3 grid 30 m apart in the 100×100 m start box, heading for a circle of
/// r = 50 m at (300, 300), as in the formation scenario.
fn swarm() -> (Vec<UavState>, Vec<[f64; 2]>) {
    let uavs = (0..9)
        .map(|i| UavState {
            z: 0.0,
            x: -30.0 + 30.0 * (i % 3) as f64,
            y: -30.0 + 30.0 * (i / 3) as f64,
            v: 5.0,
            heading: 0.3,
        })
        .collect();
    let goals = Shape::Circle { center: [300.0, 300.0], radius: 50.0 }.goals(9);
    (uavs, goals)
}

fn bench_nbo(c: &mut Criterion) {
    let (uavs, goals) = swarm();
    let pair = NboProblem {
        env: Env::default(),
        kin: UavParams::default(),
        weights: NboWeights::default(),
        uavs: vec![uavs[4], uavs[5]],
        objective: Objective::formation_2d([goals[4], goals[5]]),
    };
    let central = NboProblem {
        env: Env::default(),
        kin: UavParams::default(),
        weights: NboWeights::default(),
        uavs: uavs.clone(),
        objective: Objective::formation_2d(goals.clone()),
    };
    let mut solver = NboSolver::new(SolverOptions::default());
    c.bench_function("nbo_pair_solve_h7_cold", |b| b.iter(|| black_box(solver.solve_cold(&pair))));
    // What an agent does every tick after the first: one solve from the previous tick's
    // solution shifted by a step, after the swarm moved by that step.
    let first = solver.solve_cold(&pair);
    let mut next = pair.clone();
    for (m, s) in next.uavs.iter_mut().enumerate() {
        *s = decswarm_core::kinematics::step(s, &first.controls[m][0], &next.kin);
    }
    let warm = shifted_guess(&first.u, 2, 7);
    c.bench_function("nbo_pair_solve_h7_warm", |b| b.iter(|| black_box(solver.solve(&next, &warm))));
    c.bench_function("nbo_central_solve_9uav_h7", |b| b.iter(|| black_box(solver.solve_cold(&central))));
    let first = solver.solve_cold(&central);
    let mut next = central.clone();
    for (m, s) in next.uavs.iter_mut().enumerate() {
        *s = decswarm_core::kinematics::step(s, &first.controls[m][0], &next.kin);
    }
    let warm = shifted_guess(&first.u, 9, 7);
    c.bench_function("nbo_central_solve_9uav_h7_warm", |b| b.iter(|| black_box(solver.solve(&next, &warm))));
}

/// `count` random cold-solve instances of `n` UAVs (see the module's comment).
fn random_instances(n: usize, count: usize, seed: u64) -> Vec<NboProblem> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let mut uavs: Vec<UavState> = vec![];
            let mut goals = vec![];
            for m in 0..n {
                let (x, y) = if m == 1 && n == 2 {
                    let (a, r) = (rng.random_range(0.0..std::f64::consts::TAU), rng.random_range(5.0..25.0));
                    (uavs[0].x + r * a.cos(), uavs[0].y + r * a.sin())
                } else {
                    (rng.random_range(0.0..100.0), rng.random_range(0.0..100.0))
                };
                let heading = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                uavs.push(UavState { z: 0.0, x, y, v: rng.random_range(0.0..20.0), heading });
                let a = rng.random_range(0.0..std::f64::consts::TAU);
                goals.push([x + 250.0 + 60.0 * a.cos(), y + 150.0 + 60.0 * a.sin()]);
            }
            NboProblem {
                env: Env::default(),
                kin: UavParams::default(),
                weights: NboWeights::default(),
                uavs,
                objective: Objective::formation_2d(goals),
            }
        })
        .collect()
}

/// A cold solve as an agent makes it (`NboSolver::solve_cold`).
fn cold(solver: &mut NboSolver, p: &NboProblem) -> decswarm_core::nbo::NboSolution {
    solver.solve_cold(p)
}

/// SLSQP's best exact J over five starts (zero, the half and the full pursuit, two random),
/// on the same surrogate, gradient and box: the reference decswarm's cost is held to.
fn slsqp_best(p: &NboProblem, seed: u64) -> f64 {
    use decswarm_core::nbo::{pursuit_guess_scaled, CostEval, Workspace};
    use rand::{Rng, SeedableRng};
    let n = p.n_vars();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let bounds: Vec<(f64, f64)> = (0..n)
        .map(|i| if i % 2 == 0 { (-p.kin.f_max, p.kin.f_max) } else { (-p.kin.phi_max, p.kin.phi_max) })
        .collect();
    let mut starts = vec![vec![0.0; n], pursuit_guess(p), pursuit_guess_scaled(p, 1.0)];
    for _ in 0..2 {
        starts.push(bounds.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect());
    }
    let mut best = f64::INFINITY;
    for x0 in &starts {
        let f = |x: &[f64], g: Option<&mut [f64]>, _: &mut ()| -> f64 {
            Workspace::default().evaluate(p, x, CostEval::Smooth, g)
        };
        let none: Vec<&dyn slsqp::Func<()>> = vec![];
        let tols = slsqp::StopTols { ftol_rel: 1e-12, xtol_abs: vec![1e-10; n], ..Default::default() };
        let x = match slsqp::minimize(f, x0, &bounds, &none, (), 3000, Some(tols)) {
            Ok((_, x, _)) | Err((_, x, _)) => x,
        };
        let j = Workspace::default().evaluate(p, &x, CostEval::Exact, None);
        if j.is_finite() {
            best = best.min(j);
        }
    }
    best
}

/// The median over `set` of one smooth cost-and-gradient evaluation at the half pursuit, in
/// µs (each the best of 5 batches of 200).
fn eval_us(set: &[NboProblem]) -> f64 {
    use decswarm_core::nbo::{CostEval, Workspace};
    let mut ws = Workspace::default();
    let mut per: Vec<f64> = set
        .iter()
        .map(|p| {
            let u = pursuit_guess(p);
            let mut g = vec![0.0; u.len()];
            let mut best = f64::INFINITY;
            for _ in 0..5 {
                let t0 = std::time::Instant::now();
                for _ in 0..200 {
                    black_box(ws.evaluate(p, black_box(&u), CostEval::Smooth, Some(&mut g)));
                }
                best = best.min(t0.elapsed().as_secs_f64() * 1e6 / 200.0);
            }
            best
        })
        .collect();
    per.sort_by(f64::total_cmp);
    per[per.len() / 2]
}

/// Writes a set as `decswarm solve` input, for docs/bench/ipopt_slsqp.py.
fn dump(dir: &std::path::Path, file: &str, set: &[NboProblem]) {
    let items: Vec<serde_json::Value> = set
        .iter()
        .map(|p| {
            let Objective::Formation { goals } = &p.objective else { unreachable!("formation instances") };
            let uavs: Vec<serde_json::Value> = p
                .uavs
                .iter()
                .zip(goals)
                .map(|(s, g)| serde_json::json!({"x": s.x, "y": s.y, "v": s.v, "heading": s.heading, "goal": g}))
                .collect();
            serde_json::json!({"problem": "formation", "uavs": uavs})
        })
        .collect();
    std::fs::create_dir_all(dir).expect("the instance directory");
    std::fs::write(dir.join(file), serde_json::to_string_pretty(&items).unwrap()).expect("the instance file");
}

fn bench_random(c: &mut Criterion) {
    let mut solver = NboSolver::new(SolverOptions::default());
    let seed = match std::env::var("DECSWARM_BENCH_SEED") {
        Ok(s) => s.parse().expect("DECSWARM_BENCH_SEED must be a whole number"),
        Err(_) => 15,
    };
    if seed != 15 {
        println!("random instances from seed {seed}");
    }
    for (name, set) in [("pair", random_instances(2, 30, seed)), ("9-UAV centralized", random_instances(9, 10, seed))] {
        // DECSWARM_BENCH_INSTANCES=DIR: the instances as `decswarm solve` input, in
        // DIR/pair.json and DIR/nine.json (for docs/bench/ipopt_slsqp.py).
        if let Some(dir) = std::env::var_os("DECSWARM_BENCH_INSTANCES") {
            dump(std::path::Path::new(&dir), if name == "pair" { "pair.json" } else { "nine.json" }, &set);
        }
        let mut us: Vec<f64> = vec![];
        let mut its: Vec<usize> = vec![];
        let mut capped = 0;
        let (mut worse, mut worst, mut sum, mut sum_ref) = (0, f64::NEG_INFINITY, 0.0, 0.0);
        for (k, p) in set.iter().enumerate() {
            // The solve is deterministic: its iterations once, its time the best of 5.
            let s = cold(&mut solver, p);
            its.push(s.iterations);
            let reference = slsqp_best(p, k as u64);
            let rel = (s.cost - reference) / reference;
            worse += (rel > 1e-6) as usize;
            worst = worst.max(rel);
            (sum, sum_ref) = (sum + s.cost, sum_ref + reference);
            capped += (s.status != decswarm_core::nbo::SolveStatus::Converged) as usize;
            let mut best = f64::INFINITY;
            for _ in 0..5 {
                let t0 = std::time::Instant::now();
                black_box(cold(&mut solver, p));
                best = best.min(t0.elapsed().as_secs_f64() * 1e6);
            }
            us.push(best);
        }
        us.sort_by(f64::total_cmp);
        its.sort();
        println!(
            "random {name} instances ({}): median {:.0} us, p90 {:.0} us, median {} iterations, {} not converged",
            set.len(),
            us[us.len() / 2],
            us[us.len() * 9 / 10],
            its[its.len() / 2],
            capped
        );
        // The median again in units of one cost-and-gradient evaluation of the same
        // instances (the unit the solver's targets are stated in), timed
        // right after. Not a correction for this shared machine's drift: it drifts too.
        let eval = eval_us(&set);
        println!(
            "  = {:.0} cost-and-gradient evaluations of {eval:.2} us (their median over the instances, timed after)",
            us[us.len() / 2] / eval
        );
        println!(
            "  cost against SLSQP's best of 5 starts: {worse} of {} above it by more than 1e-6, worst {worst:+.2e}, summed {:+.2e}",
            set.len(),
            (sum - sum_ref) / sum_ref
        );
        let mut i = 0;
        let id = if name == "pair" { "nbo_pair_cold_random30" } else { "nbo_central_9uav_cold_random10" };
        c.bench_function(id, |b| {
            b.iter(|| {
                i = (i + 1) % set.len();
                black_box(cold(&mut solver, &set[i]))
            })
        });
    }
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

/// The optimal assignment (`formation.assignment = "optimal"`: the bottleneck, then the least
/// sum of squares within it) of N UAVs drawn uniformly in a box of 15·√N m a side onto a
/// circle of r = 200 m centred 300√2 m away, as the formation scenarios place them.
fn bench_assignment(c: &mut Criterion) {
    use rand::{Rng, SeedableRng};
    let mut g = c.benchmark_group("assignment");
    g.sample_size(10);
    for n in [100usize, 300, 1000] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(n as u64);
        let side = 15.0 * (n as f64).sqrt();
        let uavs: Vec<[f64; 2]> = (0..n)
            .map(|_| [rng.random_range(-side / 2.0..side / 2.0), rng.random_range(-side / 2.0..side / 2.0)])
            .collect();
        let goals = Shape::Circle { center: [300.0, 300.0], radius: 200.0 }.goals(n);
        g.bench_function(format!("optimal_{n}"), |b| {
            b.iter(|| black_box(decswarm_core::formation::bottleneck_assignment(&uavs, &goals)))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_nbo, bench_random, bench_filters, bench_assignment);
criterion_main!(benches);
