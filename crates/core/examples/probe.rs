//! Iterations and time of a cold pair solve from each start (a quick look, not a benchmark).
use decswarm_core::formation::Shape;
use decswarm_core::nbo::*;
use decswarm_core::{UavParams, UavState};
fn main() {
    let uavs: Vec<UavState> = (0..9)
        .map(|i| UavState {
            z: 0.0,
            x: -30.0 + 30.0 * (i % 3) as f64,
            y: -30.0 + 30.0 * (i / 3) as f64,
            v: 5.0,
            heading: 0.3,
        })
        .collect();
    let goals = Shape::Circle { center: [300.0, 300.0], radius: 50.0 }.goals(9);
    let pair = NboProblem {
        env: Env::default(),
        kin: UavParams::default(),
        weights: NboWeights::default(),
        uavs: vec![uavs[4], uavs[5]],
        objective: Objective::formation_2d([goals[4], goals[5]]),
    };
    for tol in [1e-3, 1e-4] {
        for mem in [5, 10, 20] {
            let mut s = NboSolver::new(SolverOptions { tolerance: tol, lbfgs_memory: mem, ..Default::default() });
            for (name, guess) in [("zero", vec![0.0; 28]), ("pursuit", pursuit_guess(&pair))] {
                let mut best = f64::INFINITY;
                let mut sol = s.solve(&pair, &guess);
                for _ in 0..200 {
                    sol = s.solve(&pair, &guess);
                    best = best.min(sol.solve_us);
                }
                println!(
                    "tol {tol} mem {mem} {name}: {:?} it {} best {best:.1} us J {:.3}",
                    sol.status, sol.iterations, sol.cost
                );
            }
        }
    }
}
