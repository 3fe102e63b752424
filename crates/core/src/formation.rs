//! Formation shapes with evenly spaced goal points, and goal assignment.
//!
//! Goals are spaced evenly by arc length along the perimeter: on a circle at angles
//! 2πk/N; on a rectangle (or square) starting at the lower-left corner and walking
//! counter-clockwise in steps of perimeter/N.
//!
//! Assignment:
//! - `random` (the thesis: "each UAV randomly picks a location"): a seeded permutation.
//! - `optimal`: the bottleneck assignment, which minimises the largest UAV-to-goal
//!   distance (so the last UAV arrives as early as a straight-line bound allows); among
//!   the bottleneck-optimal assignments it takes the one with the least total squared
//!   distance (Hungarian algorithm), which also avoids crossing paths.

use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShapeKind {
    Circle,
    Rectangle,
    Square,
    /// 3D (ours): goals on a sphere's surface ([`Shape3::Sphere`]).
    Sphere,
    /// 3D (ours): goals on a 3D lattice ([`Shape3::Grid`]).
    Grid,
}

impl ShapeKind {
    /// Whether the formation is 3D.
    pub fn three_d(self) -> bool {
        matches!(self, ShapeKind::Sphere | ShapeKind::Grid)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Circle { center: [f64; 2], radius: f64 },
    Rectangle { center: [f64; 2], size: [f64; 2] },
}

impl Shape {
    /// The outline, as a closed polyline (a circle as 72 segments).
    pub fn outline(&self) -> Vec<[f64; 2]> {
        match *self {
            Shape::Circle { center, radius } => (0..=72)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / 72.0;
                    [center[0] + radius * a.cos(), center[1] + radius * a.sin()]
                })
                .collect(),
            Shape::Rectangle { center, size } => {
                let (hw, hh) = (size[0] / 2.0, size[1] / 2.0);
                let c = |sx: f64, sy: f64| [center[0] + sx * hw, center[1] + sy * hh];
                vec![c(-1.0, -1.0), c(1.0, -1.0), c(1.0, 1.0), c(-1.0, 1.0), c(-1.0, -1.0)]
            }
        }
    }

    /// N goal points evenly spaced along the perimeter.
    pub fn goals(&self, n: usize) -> Vec<[f64; 2]> {
        match *self {
            Shape::Circle { center, radius } => (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    [center[0] + radius * a.cos(), center[1] + radius * a.sin()]
                })
                .collect(),
            Shape::Rectangle { center, size } => {
                let [w, h] = size;
                let per = 2.0 * (w + h);
                let x0 = center[0] - w / 2.0;
                let y0 = center[1] - h / 2.0;
                (0..n)
                    .map(|k| {
                        let mut s = per * k as f64 / n as f64;
                        if s < w {
                            return [x0 + s, y0];
                        }
                        s -= w;
                        if s < h {
                            return [x0 + w, y0 + s];
                        }
                        s -= h;
                        if s < w {
                            return [x0 + w - s, y0 + h];
                        }
                        s -= w;
                        [x0, y0 + h - s]
                    })
                    .collect()
            }
        }
    }

    /// Distance from a point to the shape's perimeter.
    pub fn distance_to_perimeter(&self, p: [f64; 2]) -> f64 {
        match *self {
            Shape::Circle { center, radius } => ((p[0] - center[0]).hypot(p[1] - center[1]) - radius).abs(),
            Shape::Rectangle { center, size } => {
                let dx = (p[0] - center[0]).abs() - size[0] / 2.0;
                let dy = (p[1] - center[1]).abs() - size[1] / 2.0;
                if dx > 0.0 || dy > 0.0 {
                    dx.max(0.0).hypot(dy.max(0.0))
                } else {
                    -(dx.max(dy))
                }
            }
        }
    }
}

/// A 3D formation (ours; the thesis names 3D formations as future work): goals on a
/// sphere's surface, or on a 3D grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape3 {
    /// N goals spread evenly over the surface by the Fibonacci lattice: the i-th at height
    /// ζ = 1 − (2i + 1)/N and azimuth i·π(3 − √5), so each holds about the same area.
    Sphere { center: [f64; 3], radius: f64 },
    /// N goals on the k × k × k lattice of the box `size` around `center` (k the least with
    /// k³ ≥ N), layer by layer from the bottom; k = 1 puts the one goal at the centre.
    Grid { center: [f64; 3], size: [f64; 3] },
}

impl Shape3 {
    /// N goal points.
    pub fn goals(&self, n: usize) -> Vec<[f64; 3]> {
        match *self {
            Shape3::Sphere { center, radius } => {
                let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
                (0..n)
                    .map(|i| {
                        let zeta = 1.0 - (2 * i + 1) as f64 / n as f64;
                        let r = (1.0 - zeta * zeta).max(0.0).sqrt();
                        let a = golden * i as f64;
                        [center[0] + radius * r * a.cos(), center[1] + radius * r * a.sin(), center[2] + radius * zeta]
                    })
                    .collect()
            }
            Shape3::Grid { center, size } => {
                let k = (1..).find(|k: &usize| k.pow(3) >= n).unwrap_or(1);
                let at = |axis: usize, j: usize| {
                    if k == 1 {
                        center[axis]
                    } else {
                        center[axis] - size[axis] / 2.0 + size[axis] * j as f64 / (k - 1) as f64
                    }
                };
                (0..n).map(|i| [at(0, i % k), at(1, (i / k) % k), at(2, i / (k * k))]).collect()
            }
        }
    }

    /// The horizontal outlines to draw under the tracks: the sphere's equator, or the grid's
    /// footprint, as closed polylines.
    pub fn outline(&self) -> Vec<[f64; 2]> {
        match *self {
            Shape3::Sphere { center, radius } => Shape::Circle { center: [center[0], center[1]], radius }.outline(),
            Shape3::Grid { center, size } => {
                Shape::Rectangle { center: [center[0], center[1]], size: [size[0], size[1]] }.outline()
            }
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Assignment {
    Random,
    Optimal,
}

/// Returns `a` with `a[i]` the goal index of UAV i.
/// In the plane (D = 2) or in 3D (D = 3).
pub fn assign<R: Rng + ?Sized, const D: usize>(
    kind: Assignment,
    uavs: &[[f64; D]],
    goals: &[[f64; D]],
    rng: &mut R,
) -> Vec<usize> {
    match kind {
        Assignment::Random => {
            let mut a: Vec<usize> = (0..uavs.len()).collect();
            a.shuffle(rng);
            a
        }
        Assignment::Optimal => bottleneck_assignment(uavs, goals),
    }
}

/// The distance in the plane (by `hypot`, as it always was) or in 3D.
fn dist<const D: usize>(a: [f64; D], b: [f64; D]) -> f64 {
    if D == 2 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    } else {
        (0..D).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
    }
}

/// The largest UAV-to-goal distance of an assignment.
pub fn bottleneck_cost<const D: usize>(uavs: &[[f64; D]], goals: &[[f64; D]], a: &[usize]) -> f64 {
    a.iter().enumerate().map(|(i, &g)| dist(uavs[i], goals[g])).fold(0.0, f64::max)
}

/// Bottleneck assignment: the least threshold that admits a perfect matching, then the
/// min-sum-of-squares assignment among edges within that threshold.
///
/// The threshold is a binary search over the distances at or above a lower bound (every
/// UAV needs some goal and every goal some UAV), each step a Hopcroft–Karp matching
/// warm-started from the largest matching of the last threshold that failed (its edges
/// stay within every larger threshold). The min-sum step is the Hungarian algorithm in
/// LAPJV's form with the edges beyond the threshold priced out, or from [`SPARSE_FROM`]
/// UAVs the same optimum by a sparse solve ([`min_sum_within`]).
pub fn bottleneck_assignment<const D: usize>(uavs: &[[f64; D]], goals: &[[f64; D]]) -> Vec<usize> {
    let n = uavs.len();
    assert_eq!(n, goals.len(), "one goal per UAV");
    if n == 0 {
        return vec![];
    }
    let d: Vec<f64> = uavs.iter().flat_map(|&u| goals.iter().map(move |&g| dist(u, g))).collect();
    let row_min = (0..n).map(|i| d[i * n..(i + 1) * n].iter().copied().fold(f64::INFINITY, f64::min));
    let col_min = (0..n).map(|j| (0..n).map(|i| d[i * n + j]).fold(f64::INFINITY, f64::min));
    let lb = row_min.chain(col_min).fold(0.0, f64::max);
    let mut cand: Vec<f64> = d.iter().copied().filter(|&x| x >= lb).collect();
    let largest = cand.iter().copied().fold(0.0, f64::max);
    // The least candidate that admits a perfect matching, by halving the candidates around
    // their median (a selection, not a sort): at the largest distance every edge is allowed.
    let (mut t, mut rest) = (largest, &mut cand[..]);
    let mut warm = Matching::empty(n);
    while !rest.is_empty() {
        let mid = rest.len() / 2;
        let (below, &mut p, above) = rest.select_nth_unstable_by(mid, f64::total_cmp);
        let mut m = warm.clone();
        if m.maximise(&d, p) == n {
            t = p;
            rest = below;
        } else {
            warm = m;
            rest = above;
        }
    }
    if n < SPARSE_FROM {
        // Forbidden edges cost more than any full assignment of allowed ones.
        let big = 1.0 + n as f64 * largest.powi(2) * 2.0;
        let cost: Vec<f64> = d.iter().map(|&x| if x <= t { x * x } else { big }).collect();
        return hungarian_flat(&cost, n);
    }
    // A perfect matching at t: the sparse solve starts from its edges.
    let mut m = warm;
    m.maximise(&d, t);
    min_sum_within(&d, n, t, &m.goal_of)
}

/// From this many UAVs the min-sum step is the sparse solve, below it the dense one (ours:
/// between the two sizes measured, `assignment/optimal_N`: at 300 the dense one took 34.4 ms
/// against 40.7, at 1000 the sparse one 1.18 s against 2.04).
const SPARSE_FROM: usize = 600;

/// The least sum of squared distances over the assignments whose every edge is within `t`,
/// given one (`within`, row → column). Solved on a sparse set of edges and checked against
/// all of them: each row starts with its `SPARSE` cheapest edges by reduced cost (and its
/// edge of `within`, so a perfect assignment exists); rows are assigned by shortest
/// augmenting paths over those edges (Dijkstra with a heap, the potentials kept as in
/// LAPJV); then every allowed edge's reduced cost is checked, a row with a negative one
/// takes its most negative edges and is freed, and the freed rows are assigned again, until
/// none is negative, which makes the assignment optimal over every allowed edge.
fn min_sum_within(d: &[f64], n: usize, t: f64, within: &[usize]) -> Vec<usize> {
    const SPARSE: usize = 16;
    let cost = |i: usize, j: usize| {
        let x = d[i * n + j];
        (x <= t).then_some(x * x)
    };
    // Column potentials: each column's least allowed cost.
    let mut v: Vec<f64> = (0..n).map(|j| (0..n).filter_map(|i| cost(i, j)).fold(f64::INFINITY, f64::min)).collect();
    let mut has = vec![false; n * n];
    let mut adj: Vec<Vec<usize>> = vec![vec![]; n];
    for i in 0..n {
        let mut r: Vec<(f64, usize)> = (0..n).filter_map(|j| cost(i, j).map(|c| (c - v[j], j))).collect();
        let k = SPARSE.min(r.len());
        if k < r.len() {
            r.select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0));
        }
        for &(_, j) in r[..k].iter().chain(std::iter::once(&(0.0, within[i]))) {
            if !has[i * n + j] {
                has[i * n + j] = true;
                adj[i].push(j);
            }
        }
    }
    let mut x = vec![FREE; n];
    let mut y = vec![FREE; n];
    let mut free: Vec<usize> = (0..n).collect();
    let mut search = SparsePath::new(n);
    loop {
        for &f in &free {
            search.augment(f, &adj, &cost, &mut x, &mut y, &mut v);
        }
        // The check over every allowed edge: c_ij − v_j ≥ u_i = c_i,x(i) − v_x(i).
        free.clear();
        for i in 0..n {
            let u = cost(i, x[i]).expect("an assigned edge is allowed") - v[x[i]];
            let tol = 1e-9 * u.abs().max(1.0);
            let mut neg: Vec<(f64, usize)> = (0..n)
                .filter(|&j| !has[i * n + j])
                .filter_map(|j| cost(i, j).map(|c| (c - v[j] - u, j)))
                .filter(|&(r, _)| r < -tol)
                .collect();
            if neg.is_empty() {
                continue;
            }
            let k = SPARSE.min(neg.len());
            if k < neg.len() {
                neg.select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0));
            }
            for &(_, j) in &neg[..k] {
                has[i * n + j] = true;
                adj[i].push(j);
            }
            y[x[i]] = FREE;
            x[i] = FREE;
            free.push(i);
        }
        if free.is_empty() {
            return x;
        }
    }
}

/// Shortest augmenting paths over a sparse edge set, with the buffers kept between rows.
struct SparsePath {
    dist: Vec<f64>,
    pred: Vec<usize>,
    done: Vec<bool>,
    touched: Vec<usize>,
    settled: Vec<usize>,
    heap: std::collections::BinaryHeap<std::cmp::Reverse<(Ord64, usize)>>,
}

/// An f64 ordered by `total_cmp`, for the heap.
#[derive(Clone, Copy, PartialEq)]
struct Ord64(f64);
impl Eq for Ord64 {}
impl PartialOrd for Ord64 {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Ord64 {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0)
    }
}

impl SparsePath {
    fn new(n: usize) -> Self {
        SparsePath {
            dist: vec![f64::INFINITY; n],
            pred: vec![FREE; n],
            done: vec![false; n],
            touched: vec![],
            settled: vec![],
            heap: Default::default(),
        }
    }

    /// Assigns the free row `f` by one shortest augmenting path over `adj` (reduced costs
    /// c_ij − v_j, non-negative along assigned rows), then lowers the potentials of the
    /// columns it settled before the free one it reached.
    fn augment(&mut self, f: usize, adj: &[Vec<usize>], cost: &Cost, x: &mut [usize], y: &mut [usize], v: &mut [f64]) {
        use std::cmp::Reverse;
        self.relax(f, 0.0, adj, cost, v);
        let (end, mu) = loop {
            let Reverse((Ord64(dj), j)) = self.heap.pop().expect("a free column is reachable");
            if self.done[j] || dj > self.dist[j] {
                continue;
            }
            if y[j] == FREE {
                break (j, dj);
            }
            self.done[j] = true;
            self.settled.push(j);
            let i = y[j];
            self.relax(i, dj - (cost(i, j).expect("an assigned edge is allowed") - v[j]), adj, cost, v);
        };
        for &j in &self.settled {
            v[j] += self.dist[j] - mu;
        }
        // Flip the path back to the free row.
        let mut j = end;
        loop {
            let i = self.pred[j];
            y[j] = i;
            let next = std::mem::replace(&mut x[i], j);
            if i == f {
                break;
            }
            j = next;
        }
        for &j in &self.touched {
            self.dist[j] = f64::INFINITY;
            self.done[j] = false;
        }
        self.touched.clear();
        self.settled.clear();
        self.heap.clear();
    }

    /// Row i's edges from a settled column at h + (its reduced cost).
    fn relax(&mut self, i: usize, h: f64, adj: &[Vec<usize>], cost: &Cost, v: &[f64]) {
        for &j in &adj[i] {
            if self.done[j] {
                continue;
            }
            let r = h + cost(i, j).expect("a sparse edge is allowed") - v[j];
            if r < self.dist[j] {
                if self.dist[j] == f64::INFINITY {
                    self.touched.push(j);
                }
                self.dist[j] = r;
                self.pred[j] = i;
                self.heap.push(std::cmp::Reverse((Ord64(r), j)));
            }
        }
    }
}

/// An allowed edge's cost (None beyond the threshold).
type Cost<'a> = dyn Fn(usize, usize) -> Option<f64> + 'a;

/// A bipartite matching of UAVs (left) to goals (right), grown by Hopcroft–Karp over the
/// edges within a threshold of a dense n × n distance matrix.
#[derive(Clone)]
struct Matching {
    n: usize,
    goal_of: Vec<usize>,
    uav_of: Vec<usize>,
}

const FREE: usize = usize::MAX;

impl Matching {
    fn empty(n: usize) -> Self {
        Matching { n, goal_of: vec![FREE; n], uav_of: vec![FREE; n] }
    }

    /// Augments to a maximum matching among the edges with d ≤ t; returns its size.
    fn maximise(&mut self, d: &[f64], t: f64) -> usize {
        let n = self.n;
        let mut layer = vec![usize::MAX; n];
        let mut queue = Vec::with_capacity(n);
        let mut next = vec![0usize; n];
        loop {
            // BFS from the free UAVs, layering UAVs by alternating-path length.
            queue.clear();
            for u in 0..n {
                if self.goal_of[u] == FREE {
                    layer[u] = 0;
                    queue.push(u);
                } else {
                    layer[u] = usize::MAX;
                }
            }
            let mut found = false;
            let mut head = 0;
            while head < queue.len() {
                let u = queue[head];
                head += 1;
                for g in 0..n {
                    if d[u * n + g] > t {
                        continue;
                    }
                    match self.uav_of[g] {
                        FREE => found = true,
                        w if layer[w] == usize::MAX => {
                            layer[w] = layer[u] + 1;
                            queue.push(w);
                        }
                        _ => {}
                    }
                }
            }
            if !found {
                break;
            }
            // Vertex-disjoint shortest augmenting paths, along the layers.
            next.iter_mut().for_each(|x| *x = 0);
            for u in 0..n {
                if self.goal_of[u] == FREE {
                    self.augment(u, d, t, &mut layer, &mut next);
                }
            }
        }
        self.goal_of.iter().filter(|&&g| g != FREE).count()
    }

    /// One augmenting path from `root` along the BFS layers (an iterative DFS).
    fn augment(&mut self, root: usize, d: &[f64], t: f64, layer: &mut [usize], next: &mut [usize]) -> bool {
        let n = self.n;
        // The path's UAVs, and the goal each one reaches: via[k] leads from path[k] on.
        let mut path = vec![root];
        let mut via: Vec<usize> = vec![];
        while let Some(&u) = path.last() {
            let mut advanced = false;
            while next[u] < n {
                let g = next[u];
                next[u] += 1;
                if d[u * n + g] > t {
                    continue;
                }
                let w = self.uav_of[g];
                if w == FREE {
                    // Flip the path: every UAV on it takes the goal it reaches.
                    via.push(g);
                    for (&pu, &pg) in path.iter().zip(&via) {
                        self.goal_of[pu] = pg;
                        self.uav_of[pg] = pu;
                    }
                    return true;
                }
                if layer[w] == layer[u] + 1 {
                    via.push(g);
                    path.push(w);
                    advanced = true;
                    break;
                }
            }
            if !advanced {
                // A dead end: no shortest path goes through u again in this phase.
                layer[u] = usize::MAX;
                path.pop();
                via.pop();
            }
        }
        false
    }
}

/// Hungarian algorithm (Jonker–Volgenant potentials form), O(n³). Returns row → column.
pub fn hungarian(c: &[Vec<f64>]) -> Vec<usize> {
    let n = c.len();
    let flat: Vec<f64> = c.iter().flat_map(|r| r.iter().copied()).collect();
    hungarian_flat(&flat, n)
}

/// `hungarian` on a row-major n × n matrix, in Jonker and Volgenant's form (LAPJV, 1987):
/// a column reduction with reduction transfer assigns the rows it can, then each row left
/// takes one shortest augmenting path (Dijkstra over the reduced costs, with lazy
/// potentials). LAPJV's augmenting row reduction is left out: on the formation scenarios'
/// geometry (a box of UAVs far from its goals, so every UAV prefers the same near goals)
/// it cycled, and took twice as long as the paths alone (`assignment/optimal_N`).
fn hungarian_flat(c: &[f64], n: usize) -> Vec<usize> {
    if n == 0 {
        return vec![];
    }
    let mut x = vec![FREE; n]; // row → column
    let mut y = vec![FREE; n]; // column → row
    let mut v = vec![0.0; n];
    let free = reduce_columns(c, n, &mut x, &mut y, &mut v);
    let mut shortest = ShortestPath::new(n);
    for &f in &free {
        let mut j = shortest.run(c, n, f, &y, &mut v);
        // Flip the path back to the free row.
        loop {
            let i = shortest.pred[j];
            y[j] = i;
            let next = std::mem::replace(&mut x[i], j);
            if i == f {
                break;
            }
            j = next;
        }
    }
    x
}

/// Column reduction and reduction transfer: each column's potential is its least cost, the
/// column goes to that row if the row has none yet, and a row that got exactly one column
/// passes on the slack to its second best. Returns the rows left free.
fn reduce_columns(c: &[f64], n: usize, x: &mut [usize], y: &mut [usize], v: &mut [f64]) -> Vec<usize> {
    for j in 0..n {
        let (mut best, mut at) = (f64::INFINITY, 0);
        for i in 0..n {
            if c[i * n + j] < best {
                best = c[i * n + j];
                at = i;
            }
        }
        v[j] = best;
        y[j] = at;
    }
    let mut unique = vec![true; n];
    for j in (0..n).rev() {
        let i = y[j];
        if x[i] == FREE {
            x[i] = j;
        } else {
            unique[i] = false;
            y[j] = FREE;
        }
    }
    let mut free = vec![];
    for i in 0..n {
        if x[i] == FREE {
            free.push(i);
        } else if unique[i] {
            let j = x[i];
            let row = &c[i * n..(i + 1) * n];
            let m = (0..n).filter(|&k| k != j).map(|k| row[k] - v[k]).fold(f64::INFINITY, f64::min);
            if m.is_finite() {
                v[j] -= m;
            }
        }
    }
    free
}

/// One shortest augmenting path from a free row over the reduced costs (Dijkstra with the
/// columns kept in three parts: done, at the current least distance, and the rest).
struct ShortestPath {
    d: Vec<f64>,
    cols: Vec<usize>,
    pred: Vec<usize>,
}

impl ShortestPath {
    fn new(n: usize) -> Self {
        ShortestPath { d: vec![0.0; n], cols: (0..n).collect(), pred: vec![0; n] }
    }

    /// The free column the path from row `start` ends at; updates the potentials of the
    /// columns it settled. Its loops over `hi..n` move `hi` on purpose: a column found at
    /// the least distance is swapped to `hi` and joins that part, while the loop goes on
    /// over the columns it had (the range is fixed when the loop starts).
    #[allow(clippy::mut_range_bound)]
    fn run(&mut self, c: &[f64], n: usize, start: usize, y: &[usize], v: &mut [f64]) -> usize {
        let ShortestPath { d, cols, pred } = self;
        for j in 0..n {
            cols[j] = j;
            d[j] = c[start * n + j] - v[j];
            pred[j] = start;
        }
        let (mut lo, mut hi, mut ready) = (0usize, 0usize, 0usize);
        // The least distance of the columns not yet settled.
        let mut least = 0.0;
        let end = 'search: loop {
            if lo == hi {
                // The next columns at the least distance.
                ready = lo;
                hi = lo + 1;
                least = d[cols[lo]];
                for k in hi..n {
                    let j = cols[k];
                    if d[j] <= least {
                        if d[j] < least {
                            hi = lo;
                            least = d[j];
                        }
                        cols[k] = cols[hi];
                        cols[hi] = j;
                        hi += 1;
                    }
                }
                for &j in &cols[lo..hi] {
                    if y[j] == FREE {
                        break 'search j;
                    }
                }
            }
            // Scan the rows of the columns at the least distance.
            while lo != hi {
                let j = cols[lo];
                lo += 1;
                let i = y[j];
                let h = c[i * n + j] - v[j] - least;
                for k in hi..n {
                    let j = cols[k];
                    let r = c[i * n + j] - v[j] - h;
                    if r < d[j] {
                        d[j] = r;
                        pred[j] = i;
                        if r == least {
                            if y[j] == FREE {
                                break 'search j;
                            }
                            cols[k] = cols[hi];
                            cols[hi] = j;
                            hi += 1;
                        }
                    }
                }
            }
        };
        for &j in &cols[..ready] {
            v[j] += d[j] - least;
        }
        end
    }
}

/// The least time to cover `d` metres from speed `v0`, with acceleration at most `f_max`
/// and speed at most `v_max`: full thrust to `v_max`, then cruise. Turning only adds time,
/// so for a UAV `d` metres from its slot this is a lower bound on its arrival time:
///
/// t = (√(v0² + 2·f_max·d) − v0) / f_max            when d ≤ d_acc,
/// t = t_acc + (d − d_acc) / v_max                   otherwise,
///
/// with t_acc = (v_max − v0) / f_max and d_acc = (v0 + v_max)·t_acc / 2.
pub fn min_travel_time(d: f64, v0: f64, v_max: f64, f_max: f64) -> f64 {
    let v0 = v0.clamp(0.0, v_max);
    let d = d.max(0.0);
    let t_acc = (v_max - v0) / f_max;
    let d_acc = (v0 + v_max) * t_acc / 2.0;
    if d <= d_acc {
        ((v0 * v0 + 2.0 * f_max * d).sqrt() - v0) / f_max
    } else {
        t_acc + (d - d_acc) / v_max
    }
}

/// A lower bound on T_f: the largest of every UAV's [`min_travel_time`] to within
/// `tolerance` of its goal, from its start speed.
pub fn t_f_lower_bound(starts: &[([f64; 2], f64)], goals: &[[f64; 2]], tolerance: f64, v_max: f64, f_max: f64) -> f64 {
    starts
        .iter()
        .zip(goals)
        .map(|(&(p, v0), g)| {
            let d = (p[0] - g[0]).hypot(p[1] - g[1]) - tolerance;
            min_travel_time(d, v0, v_max, f_max)
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {

    #[test]
    fn sphere_goals_lie_on_the_surface_and_spread_evenly() {
        let (c, r) = ([300.0, 300.0, 100.0], 60.0);
        for n in [1, 2, 9, 30, 100, 300] {
            let g = Shape3::Sphere { center: c, radius: r }.goals(n);
            assert_eq!(g.len(), n);
            for p in &g {
                let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
                assert!((d - r).abs() < 1e-9, "n {n}: {p:?} is {d} from the centre");
            }
            if n < 2 {
                continue;
            }
            // the least spacing is at least half of the spacing of N equal caps, √(4π/N)·r
            let least = (0..n)
                .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
                .map(|(a, b)| {
                    ((g[a][0] - g[b][0]).powi(2) + (g[a][1] - g[b][1]).powi(2) + (g[a][2] - g[b][2]).powi(2)).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            let ideal = (4.0 * std::f64::consts::PI / n as f64).sqrt() * r;
            assert!(least >= 0.5 * ideal.min(2.0 * r), "n {n}: least spacing {least}, ideal {ideal}");
            // and the centroid is the centre, within a spacing
            let mean_z = g.iter().map(|p| p[2]).sum::<f64>() / n as f64;
            assert!((mean_z - c[2]).abs() < 1e-9, "n {n}: mean height {mean_z}");
        }
    }

    #[test]
    fn grid_goals_fill_the_box_layer_by_layer() {
        let (c, size) = ([0.0, 0.0, 50.0], [40.0, 40.0, 20.0]);
        let g = Shape3::Grid { center: c, size }.goals(27);
        assert_eq!(g.len(), 27);
        assert_eq!(g[0], [-20.0, -20.0, 40.0]);
        assert_eq!(g[26], [20.0, 20.0, 60.0]);
        let mut sorted: Vec<String> = g.iter().map(|p| format!("{p:?}")).collect();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), 27, "distinct");
        // 9 goals: a 3 × 3 × 3 lattice's bottom layer
        assert!(Shape3::Grid { center: c, size }.goals(9).iter().all(|p| p[2] == 40.0));
        assert_eq!(Shape3::Grid { center: c, size }.goals(1), vec![c]);
    }
    #[test]
    fn an_outline_is_closed_and_on_the_shape() {
        use super::Shape;
        let c = Shape::Circle { center: [300.0, 300.0], radius: 50.0 }.outline();
        assert_eq!(c.first().map(|p| p.map(f64::round)), c.last().map(|p| p.map(f64::round)));
        assert!(c.iter().all(|p| ((p[0] - 300.0).hypot(p[1] - 300.0) - 50.0).abs() < 1e-9));
        let r = Shape::Rectangle { center: [0.0, 0.0], size: [160.0, 80.0] }.outline();
        assert_eq!(r, vec![[-80.0, -40.0], [80.0, -40.0], [80.0, 40.0], [-80.0, 40.0], [-80.0, -40.0]]);
    }

    #[test]
    fn the_travel_time_bound_ramps_then_cruises() {
        use super::min_travel_time;
        // 5 → 20 m/s at 5 m/s² takes 3 s and 37.5 m; then 462.5 m at 20 m/s: 26.125 s.
        assert!((min_travel_time(500.0, 5.0, 20.0, 5.0) - 26.125).abs() < 1e-12);
        // Inside the ramp: 5 t + 2.5 t² = 10 at t = (√125 − 5)/5.
        assert!((min_travel_time(10.0, 5.0, 20.0, 5.0) - (125f64.sqrt() - 5.0) / 5.0).abs() < 1e-12);
        assert_eq!(min_travel_time(-3.0, 5.0, 20.0, 5.0), 0.0, "already there");
        assert!((min_travel_time(40.0, 20.0, 20.0, 5.0) - 2.0).abs() < 1e-12, "at v_max from the start");
    }

    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn permutations(n: usize) -> Vec<Vec<usize>> {
        if n == 0 {
            return vec![vec![]];
        }
        let mut out = vec![];
        for p in permutations(n - 1) {
            for i in 0..=p.len() {
                let mut q = p.clone();
                q.insert(i, n - 1);
                out.push(q);
            }
        }
        out
    }

    #[test]
    fn bottleneck_is_optimal_against_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..200 {
            let n = 1 + trial % 7;
            let pts = |rng: &mut ChaCha8Rng| -> Vec<[f64; 2]> {
                (0..n).map(|_| [rng.random_range(0.0..100.0), rng.random_range(0.0..100.0)]).collect()
            };
            let u = pts(&mut rng);
            let g = pts(&mut rng);
            let a = bottleneck_assignment(&u, &g);
            let mut sorted = a.clone();
            sorted.sort();
            assert_eq!(sorted, (0..n).collect::<Vec<_>>(), "a permutation");
            let best = permutations(n).iter().map(|p| bottleneck_cost(&u, &g, p)).fold(f64::INFINITY, f64::min);
            assert!((bottleneck_cost(&u, &g, &a) - best).abs() < 1e-9, "trial {trial}");
        }
    }

    /// The assignment's threshold as it was first written: a binary search over every
    /// distinct distance with Kuhn's matching from scratch; then the Hungarian (whose own
    /// test is against brute force).
    fn reference(uavs: &[[f64; 2]], goals: &[[f64; 2]]) -> Vec<usize> {
        let n = uavs.len();
        let d: Vec<Vec<f64>> = uavs.iter().map(|&u| goals.iter().map(|&g| dist(u, g)).collect()).collect();
        let mut all: Vec<f64> = d.iter().flatten().copied().collect();
        all.sort_by(f64::total_cmp);
        all.dedup();
        fn augment(u: usize, d: &[Vec<f64>], t: f64, seen: &mut [bool], goal_of: &mut [Option<usize>]) -> bool {
            for g in 0..d.len() {
                if d[u][g] <= t && !seen[g] {
                    seen[g] = true;
                    if goal_of[g].is_none_or(|w| augment(w, d, t, seen, goal_of)) {
                        goal_of[g] = Some(u);
                        return true;
                    }
                }
            }
            false
        }
        let perfect = |t: f64| {
            let mut goal_of = vec![None; n];
            (0..n).all(|u| augment(u, &d, t, &mut vec![false; n], &mut goal_of))
        };
        let (mut lo, mut hi) = (0, all.len() - 1);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if perfect(all[mid]) {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        let big = 1.0 + n as f64 * all[all.len() - 1].powi(2) * 2.0;
        let c: Vec<Vec<f64>> =
            d.iter().map(|r| r.iter().map(|&x| if x <= all[lo] { x * x } else { big }).collect()).collect();
        hungarian(&c)
    }

    fn points(n: usize, side: f64, rng: &mut ChaCha8Rng) -> Vec<[f64; 2]> {
        (0..n).map(|_| [rng.random_range(0.0..side), rng.random_range(0.0..side)]).collect()
    }

    #[test]
    fn the_least_sum_of_squares_within_the_bottleneck_against_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for trial in 0..200 {
            let n = 1 + trial % 7;
            let (u, g) = (points(n, 100.0, &mut rng), points(n, 100.0, &mut rng));
            let a = bottleneck_assignment(&u, &g);
            let sq = |p: &[usize]| p.iter().enumerate().map(|(i, &j)| dist(u[i], g[j]).powi(2)).sum::<f64>();
            let best_b = permutations(n).iter().map(|p| bottleneck_cost(&u, &g, p)).fold(f64::INFINITY, f64::min);
            let best = permutations(n)
                .iter()
                .filter(|p| bottleneck_cost(&u, &g, p) <= best_b)
                .map(|p| sq(p))
                .fold(f64::INFINITY, f64::min);
            assert!((sq(&a) - best).abs() < 1e-9 * best.max(1.0), "trial {trial}");
        }
    }

    #[test]
    fn the_assignment_equals_the_first_written_one() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        for (trial, n) in [2, 9, 30, 60, 100, 150].into_iter().cycle().take(24).enumerate() {
            // Starts in a box and goals on a circle far off, as the scenarios place them,
            // or both scattered over one field.
            let u = points(n, 100.0, &mut rng);
            let g: Vec<[f64; 2]> = if trial % 2 == 0 {
                Shape::Circle { center: [300.0, 300.0], radius: 100.0 }.goals(n)
            } else {
                points(n, 100.0, &mut rng)
            };
            assert_eq!(bottleneck_assignment(&u, &g), reference(&u, &g), "trial {trial}, {n} UAVs");
        }
    }

    /// The O(n³) Hungarian algorithm with a column reduction, the one LAPJV replaced.
    fn hungarian_reference(c: &[f64], n: usize) -> Vec<usize> {
        let inf = f64::INFINITY;
        let mut u = vec![0.0; n + 1];
        let mut v = vec![0.0; n + 1];
        for j in 1..=n {
            v[j] = (0..n).map(|i| c[i * n + j - 1]).fold(inf, f64::min);
        }
        let mut p = vec![0usize; n + 1];
        let mut way = vec![0usize; n + 1];
        let mut minv = vec![inf; n + 1];
        let mut used = vec![false; n + 1];
        for i in 1..=n {
            p[0] = i;
            let mut j0 = 0;
            minv.iter_mut().for_each(|x| *x = inf);
            used.iter_mut().for_each(|x| *x = false);
            loop {
                used[j0] = true;
                let i0 = p[j0];
                let row = &c[(i0 - 1) * n..i0 * n];
                let mut delta = inf;
                let mut j1 = 0;
                for j in 1..=n {
                    if !used[j] {
                        let cur = row[j - 1] - u[i0] - v[j];
                        if cur < minv[j] {
                            minv[j] = cur;
                            way[j] = j0;
                        }
                        if minv[j] < delta {
                            delta = minv[j];
                            j1 = j;
                        }
                    }
                }
                for j in 0..=n {
                    if used[j] {
                        u[p[j]] += delta;
                        v[j] -= delta;
                    } else {
                        minv[j] -= delta;
                    }
                }
                j0 = j1;
                if p[j0] == 0 {
                    break;
                }
            }
            loop {
                let j1 = way[j0];
                p[j0] = p[j1];
                j0 = j1;
                if j0 == 0 {
                    break;
                }
            }
        }
        let mut a = vec![0usize; n];
        for j in 1..=n {
            if p[j] > 0 {
                a[p[j] - 1] = j - 1;
            }
        }
        a
    }

    /// LAPJV's sum equals the Hungarian algorithm's on random matrices: real costs,
    /// small integer costs (many ties), and costs with forbidden entries priced out.
    #[test]
    fn lapjv_matches_the_hungarian_algorithm() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for trial in 0..60 {
            let n = [1, 2, 3, 5, 8, 13, 40, 90, 150][trial % 9];
            let c: Vec<f64> = (0..n * n)
                .map(|_| match trial % 3 {
                    0 => rng.random_range(0.0..1000.0),
                    1 => rng.random_range(0..4) as f64,
                    _ if rng.random_bool(0.6) => 1e9,
                    _ => rng.random_range(0.0..10.0),
                })
                .collect();
            let sum = |a: &[usize]| a.iter().enumerate().map(|(i, &j)| c[i * n + j]).sum::<f64>();
            let (a, r) = (hungarian_flat(&c, n), hungarian_reference(&c, n));
            let mut seen = a.clone();
            seen.sort();
            assert_eq!(seen, (0..n).collect::<Vec<_>>(), "trial {trial}: not a permutation");
            assert!(
                (sum(&a) - sum(&r)).abs() <= 1e-9 * sum(&r).max(1.0),
                "trial {trial}: {} against {}",
                sum(&a),
                sum(&r)
            );
        }
    }

    /// The sparse solve within a threshold equals the dense Hungarian algorithm with the
    /// edges beyond it priced out, on the scenarios' geometry (a box far from a circle) and
    /// on scattered points, at thresholds from the bottleneck up.
    #[test]
    fn the_sparse_min_sum_equals_the_dense_one() {
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        for trial in 0..25 {
            // the last at the size from which bottleneck_assignment takes the sparse solve
            let n = if trial == 24 { SPARSE_FROM } else { [3, 10, 40, 120][trial % 4] };
            let u = points(n, 100.0, &mut rng);
            let g: Vec<[f64; 2]> = if trial % 2 == 0 {
                Shape::Circle { center: [300.0, 300.0], radius: 100.0 }.goals(n)
            } else {
                points(n, 100.0, &mut rng)
            };
            let d: Vec<f64> = u.iter().flat_map(|&a| g.iter().map(move |&b| dist(a, b))).collect();
            let b = bottleneck_cost(&u, &g, &bottleneck_assignment(&u, &g));
            let t = b * [1.0, 1.05, 1.5, 10.0][(trial / 4) % 4];
            let mut m = Matching::empty(n);
            assert_eq!(m.maximise(&d, t), n);
            let sparse = min_sum_within(&d, n, t, &m.goal_of);
            let big = 1e12;
            let dense = hungarian_flat(&d.iter().map(|&x| if x <= t { x * x } else { big }).collect::<Vec<_>>(), n);
            let sq = |a: &[usize]| a.iter().enumerate().map(|(i, &j)| d[i * n + j].powi(2)).sum::<f64>();
            assert!(sparse.iter().enumerate().all(|(i, &j)| d[i * n + j] <= t), "trial {trial}: beyond t");
            assert!(
                (sq(&sparse) - sq(&dense)).abs() <= 1e-9 * sq(&dense),
                "trial {trial}: {} against {}",
                sq(&sparse),
                sq(&dense)
            );
        }
    }

    #[test]
    fn hungarian_is_min_sum() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for n in 1..7 {
            let c: Vec<Vec<f64>> = (0..n).map(|_| (0..n).map(|_| rng.random_range(0.0..10.0)).collect()).collect();
            let a = hungarian(&c);
            let sum = |p: &[usize]| p.iter().enumerate().map(|(i, &j)| c[i][j]).sum::<f64>();
            let best = permutations(n).iter().map(|p| sum(p)).fold(f64::INFINITY, f64::min);
            assert!((sum(&a) - best).abs() < 1e-9);
        }
    }

    #[test]
    fn goals_are_evenly_spaced_on_the_perimeter() {
        let c = Shape::Circle { center: [300.0, 300.0], radius: 50.0 };
        let g = c.goals(9);
        for p in &g {
            assert!(c.distance_to_perimeter(*p) < 1e-9);
        }
        let side = 2.0 * 50.0 * (std::f64::consts::PI / 9.0).sin();
        for k in 0..9 {
            assert!((dist(g[k], g[(k + 1) % 9]) - side).abs() < 1e-9);
        }
        let r = Shape::Rectangle { center: [300.0, 300.0], size: [160.0, 80.0] };
        let g = r.goals(8);
        // perimeter 480, step 60: corners at arc 0, 160, 240, 400
        assert_eq!(g[0], [220.0, 260.0]);
        assert_eq!(g[1], [280.0, 260.0]);
        for p in &g {
            assert!(r.distance_to_perimeter(*p) < 1e-9, "{p:?}");
        }
    }

    #[test]
    fn random_assignment_is_a_seeded_permutation() {
        let u = vec![[0.0, 0.0]; 9];
        let a1 = assign(Assignment::Random, &u, &u, &mut ChaCha8Rng::seed_from_u64(1));
        let a2 = assign(Assignment::Random, &u, &u, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(a1, a2);
        let mut s = a1.clone();
        s.sort();
        assert_eq!(s, (0..9).collect::<Vec<_>>());
    }
}
