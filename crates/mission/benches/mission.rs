//! The mission crate's hot path: the world's per-tick scope lists.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use decswarm_core::UavState;

/// The world's per-tick scope lists (`Scope::lists`) for the scale runs' 100- and 300-UAV
/// swarms at their start: a box of side 30·√N m, UAVs at least 15 m apart, random speeds
/// and headings, seed 15.
fn bench_scope(c: &mut Criterion) {
    use decswarm_mission::scenario::Scenario;
    use decswarm_mission::scope::Scope;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::PI;
    let sc = Scenario::default();
    let scope = Scope::of(&sc.flight().expect("a formation flies UAVs")).expect("the default scenario is scoped");
    for n in [100usize, 300] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(15);
        let side = 30.0 * (n as f64).sqrt();
        let mut states: Vec<Option<UavState>> = vec![];
        while states.len() < n {
            let (x, y) = (rng.random_range(0.0..side), rng.random_range(0.0..side));
            if states.iter().flatten().all(|s| (s.x - x).hypot(s.y - y) >= 15.0) {
                let (v, heading) = (rng.random_range(0.0..20.0), rng.random_range(-PI..PI));
                states.push(Some(UavState { z: 0.0, x, y, v, heading }));
            }
        }
        c.bench_function(&format!("scope_lists_{n}uav"), |b| {
            b.iter(|| black_box(scope.lists(3, &states, &|_, _, _| true)))
        });
    }
}

criterion_group!(benches, bench_scope);
criterion_main!(benches);
