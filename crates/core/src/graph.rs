//! Seeded sensor-graph generators for the thesis's configurations (ch. 4).
//!
//! - **I**, `regular(n, D)`: a uniformly random D-regular graph, by the pairing model with
//!   rejection of loops and multi-edges. For D ≥ 2 it is also resampled until connected
//!   (a 1-regular graph on more than two nodes can never be connected, and is returned as is).
//! - **II**, `gnp(n, P_e)`: every pair gets an edge with probability P_e; resampled until
//!   connected, as the thesis does.
//! - **III**, `gnm_connected(n, N_e)`: N_e distinct edges drawn uniformly, resampled until
//!   connected; for large n where that rarely succeeds, a random spanning tree plus random
//!   extra edges.

use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// An undirected simple graph as sorted adjacency lists.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Graph {
    pub n: usize,
    pub adj: Vec<Vec<usize>>,
}

#[derive(Debug, Error, PartialEq)]
pub enum GraphError {
    #[error("a {d}-regular graph on {n} nodes does not exist (need d < n and n·d even)")]
    NoRegular { n: usize, d: usize },
    #[error("{m} edges cannot make a connected simple graph on {n} nodes (need {lo} ≤ edges ≤ {hi})")]
    BadEdgeCount { n: usize, m: usize, lo: usize, hi: usize },
    #[error("edge probability {0} must lie in (0, 1]")]
    BadProbability(f64),
    #[error("gave up after {0} attempts without a connected graph")]
    GaveUp(usize),
}

impl Graph {
    pub fn empty(n: usize) -> Self {
        Graph { n, adj: vec![vec![]; n] }
    }

    pub fn from_edges(n: usize, edges: &[(usize, usize)]) -> Self {
        let mut g = Graph::empty(n);
        for &(a, b) in edges {
            g.add_edge(a, b);
        }
        g
    }

    fn add_edge(&mut self, a: usize, b: usize) {
        if a != b && !self.adj[a].contains(&b) {
            self.adj[a].push(b);
            self.adj[b].push(a);
            self.adj[a].sort_unstable();
            self.adj[b].sort_unstable();
        }
    }

    pub fn complement(&self) -> Graph {
        let mut g = Graph::empty(self.n);
        for a in 0..self.n {
            for b in a + 1..self.n {
                if !self.adj[a].contains(&b) {
                    g.add_edge(a, b);
                }
            }
        }
        g
    }

    pub fn degree(&self, i: usize) -> usize {
        self.adj[i].len()
    }

    pub fn edge_count(&self) -> usize {
        self.adj.iter().map(Vec::len).sum::<usize>() / 2
    }

    /// Edges (a, b) with a < b, sorted.
    pub fn edges(&self) -> Vec<(usize, usize)> {
        let mut e = vec![];
        for (a, nb) in self.adj.iter().enumerate() {
            for &b in nb {
                if a < b {
                    e.push((a, b));
                }
            }
        }
        e
    }

    pub fn is_connected(&self) -> bool {
        if self.n == 0 {
            return true;
        }
        let mut seen = vec![false; self.n];
        let mut stack = vec![0];
        seen[0] = true;
        let mut count = 1;
        while let Some(a) = stack.pop() {
            for &b in &self.adj[a] {
                if !seen[b] {
                    seen[b] = true;
                    count += 1;
                    stack.push(b);
                }
            }
        }
        count == self.n
    }
}

const MAX_ATTEMPTS: usize = 1_000_000;

/// Random draws a generator may spend before it gives up (about a second here): a graph the
/// parameters make too unlikely is an error, not a hang.
const MAX_DRAWS: usize = 100_000_000;

/// Attempts within the draw budget, for attempts of `per` draws each, at most `cap`.
fn attempts(per: usize, cap: usize) -> usize {
    (MAX_DRAWS / per.max(1)).clamp(1, cap)
}

/// Configuration I: random D-regular graph.
///
/// The pairing model with rejection succeeds with probability ≈ exp(−(D² − 1)/4), so for
/// D > (n − 1)/2 the generator draws the complement, a uniformly random (n − 1 − D)-regular
/// graph, and complements it, which is again uniform.
pub fn regular<R: Rng + ?Sized>(n: usize, d: usize, rng: &mut R) -> Result<Graph, GraphError> {
    if d >= n.max(1) || (n * d) % 2 == 1 {
        return Err(GraphError::NoRegular { n, d });
    }
    let want_connected = d >= 2;
    let complement = 2 * d > n - 1;
    let k = if complement { n - 1 - d } else { d };
    let budget = attempts(n * d, MAX_ATTEMPTS);
    for _ in 0..budget {
        let Some(mut g) = pairing(n, k, rng) else { continue };
        if complement {
            g = g.complement();
        }
        if !want_connected || g.is_connected() {
            return Ok(g);
        }
    }
    Err(GraphError::GaveUp(budget))
}

/// One draw of the pairing model; None if it made a loop or a multi-edge.
fn pairing<R: Rng + ?Sized>(n: usize, d: usize, rng: &mut R) -> Option<Graph> {
    let mut stubs: Vec<usize> = (0..n).flat_map(|i| std::iter::repeat_n(i, d)).collect();
    stubs.shuffle(rng);
    let mut g = Graph::empty(n);
    for pair in stubs.chunks(2) {
        let (a, b) = (pair[0], pair[1]);
        if a == b || g.adj[a].contains(&b) {
            return None;
        }
        g.add_edge(a, b);
    }
    Some(g)
}

/// Configuration II: G(n, P_e), resampled until connected.
pub fn gnp<R: Rng + ?Sized>(n: usize, pe: f64, rng: &mut R) -> Result<Graph, GraphError> {
    if !(pe > 0.0 && pe <= 1.0) {
        return Err(GraphError::BadProbability(pe));
    }
    let budget = attempts(n * n.saturating_sub(1) / 2, MAX_ATTEMPTS * 10);
    for _ in 0..budget {
        let mut g = Graph::empty(n);
        for a in 0..n {
            for b in a + 1..n {
                if rng.random::<f64>() < pe {
                    g.add_edge(a, b);
                }
            }
        }
        if g.is_connected() {
            return Ok(g);
        }
    }
    Err(GraphError::GaveUp(budget))
}

/// Configuration III: a connected graph with exactly `m` edges.
pub fn gnm_connected<R: Rng + ?Sized>(n: usize, m: usize, rng: &mut R) -> Result<Graph, GraphError> {
    let lo = n.saturating_sub(1);
    let hi = n * n.saturating_sub(1) / 2;
    if m < lo || m > hi {
        return Err(GraphError::BadEdgeCount { n, m, lo, hi });
    }
    let mut all: Vec<(usize, usize)> = (0..n).flat_map(|a| (a + 1..n).map(move |b| (a, b))).collect();
    // Uniform by rejection while that is cheap; sparse large graphs are rarely connected.
    let attempts = if n <= 20 { 100_000 } else { 200 };
    for _ in 0..attempts {
        all.shuffle(rng);
        let g = Graph::from_edges(n, &all[..m]);
        if g.is_connected() {
            return Ok(g);
        }
    }
    // Random spanning tree (random attachment order) plus random extra edges.
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    let mut g = Graph::empty(n);
    for k in 1..n {
        let parent = order[rng.random_range(0..k)];
        g.add_edge(order[k], parent);
    }
    all.shuffle(rng);
    for &(a, b) in &all {
        if g.edge_count() >= m {
            break;
        }
        g.add_edge(a, b);
    }
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn regular_graphs_have_the_asked_degree_and_are_connected() {
        for d in 1..10 {
            for seed in 0..40 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                match regular(10, d, &mut rng) {
                    Ok(g) => {
                        assert!((0..10).all(|i| g.degree(i) == d), "d={d} seed={seed}");
                        assert_eq!(g.edge_count(), 10 * d / 2);
                        if d >= 2 {
                            assert!(g.is_connected(), "d={d} seed={seed}");
                        }
                    }
                    Err(e) => panic!("d={d}: {e}"),
                }
            }
        }
        assert_eq!(regular(9, 3, &mut ChaCha8Rng::seed_from_u64(0)), Err(GraphError::NoRegular { n: 9, d: 3 }));
    }

    #[test]
    fn gnp_graphs_are_connected_and_denser_with_pe() {
        let mut mean_edges = vec![];
        for pe in [0.1, 0.3, 0.5, 0.8, 1.0] {
            let mut total = 0;
            for seed in 0..30 {
                let g = gnp(10, pe, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
                assert!(g.is_connected());
                total += g.edge_count();
            }
            mean_edges.push(total as f64 / 30.0);
        }
        assert!(mean_edges.windows(2).all(|w| w[0] <= w[1]), "{mean_edges:?}");
        assert_eq!(mean_edges[4], 45.0);
    }

    #[test]
    fn gnm_graphs_have_the_asked_edge_count_and_are_connected() {
        for m in 9..=45 {
            for seed in 0..20 {
                let g = gnm_connected(10, m, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
                assert_eq!(g.edge_count(), m);
                assert!(g.is_connected());
            }
        }
        assert!(gnm_connected(10, 8, &mut ChaCha8Rng::seed_from_u64(0)).is_err());
        // the tree fallback path, for a large sparse graph
        let g = gnm_connected(200, 210, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
        assert_eq!(g.edge_count(), 210);
        assert!(g.is_connected());
    }

    #[test]
    fn generators_are_seeded() {
        let a = gnp(10, 0.4, &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
        let b = gnp(10, 0.4, &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
        assert_eq!(a, b);
    }
}
