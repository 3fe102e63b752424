use decswarm_core::formation::Shape;
use decswarm_core::nbo::*;
use decswarm_core::{UavParams, UavState};
use std::time::Instant;
fn main() {
    let uavs: Vec<UavState> = (0..9)
        .map(|i| UavState { x: -30.0 + 30.0 * (i % 3) as f64, y: -30.0 + 30.0 * (i / 3) as f64, v: 5.0, heading: 0.3 })
        .collect();
    let goals = Shape::Circle { center: [300.0, 300.0], radius: 50.0 }.goals(9);
    let pair = NboProblem {
        kin: UavParams::default(),
        weights: NboWeights::default(),
        uavs: vec![uavs[4], uavs[5]],
        objective: Objective::Formation { goals: vec![goals[4], goals[5]] },
    };
    let mut ws = Workspace::default();
    let u = pursuit_guess(&pair);
    let mut g = vec![0.0; u.len()];
    let t = Instant::now();
    let mut acc = 0.0;
    for _ in 0..100000 {
        acc += ws.evaluate(&pair, &u, CostEval::Smooth, Some(&mut g));
    }
    println!("cost+grad {:.3} us ({acc})", t.elapsed().as_secs_f64() * 1e6 / 1e5);
    let mut s = NboSolver::new(SolverOptions::default());
    for guess in [vec![0.0; 28], u.clone()] {
        let sol = s.solve(&pair, &guess);
        println!("{:?} it {} us {:.1} cost {}", sol.status, sol.iterations, sol.solve_us, sol.cost);
    }
    for tol in [1e-3, 1e-4, 1e-5] {
        let mut s = NboSolver::new(SolverOptions { tolerance: tol, ..Default::default() });
        let sol = s.solve(&pair, &vec![0.0; 28]);
        println!("tol {tol}: {:?} it {} us {:.1} cost {}", sol.status, sol.iterations, sol.solve_us, sol.cost);
    }
}
