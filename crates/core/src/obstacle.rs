//! Static obstacles (ours; the thesis's field is empty): circles and convex polygons,
//! `[[world.obstacles]]`.
//!
//! Every question is asked of one function, the signed distance sd(p) from a point to the
//! obstacle: the distance to its boundary outside, minus the distance to its boundary
//! inside. For a convex set sd is a convex function, so along a straight segment it has one
//! minimum, and it is 1-Lipschitz, so moving a segment's two ends by at most m moves that
//! minimum by at most m. The world measures a UAV's clearance over each tick's straight
//! segment ([`Obstacle::segment_clearance`]), NBO adds a penalty on sd at the plan's knots
//! ([`Obstacle::distance_derivatives`]), and the safety layer keeps each braking fallback's
//! polyline clear ([`Obstacle::polyline_clearance`]).

use serde::{Deserialize, Serialize};

use crate::error::FieldError;

/// The largest coordinate or radius an obstacle may have (m).
pub const MAX_COORD: f64 = 1e7;

/// The most vertices a polygon may have: every check of every UAV walks them.
pub const MAX_VERTICES: usize = 1000;

/// One `[[world.obstacles]]` table as the file gives it: a circle (`center`, `radius`) or a
/// convex polygon (`polygon`, its vertices in either order around it).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSection {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polygon: Option<Vec<[f64; 2]>>,
}

/// An obstacle, checked: a disc, or a strictly convex polygon with its vertices
/// counter-clockwise.
#[derive(Clone, Debug, PartialEq)]
pub enum Obstacle {
    Circle { center: [f64; 2], radius: f64 },
    Polygon(Polygon),
}

/// A strictly convex polygon, counter-clockwise, with each edge's outward unit normal.
#[derive(Clone, Debug, PartialEq)]
pub struct Polygon {
    pts: Vec<[f64; 2]>,
    normals: Vec<[f64; 2]>,
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
fn norm(a: [f64; 2]) -> f64 {
    dot(a, a).sqrt()
}
fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}
fn lerp(a: [f64; 2], b: [f64; 2], t: f64) -> [f64; 2] {
    [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
}

/// The point of the segment [a, b] nearest `p`, as its parameter t ∈ [0, 1].
fn nearest_on(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = sub(b, a);
    let l2 = dot(d, d);
    if l2 > 0.0 {
        (dot(sub(p, a), d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

impl ObstacleSection {
    /// The obstacle this table describes; a wrong one names its key under
    /// `world.obstacles[i]`.
    pub fn obstacle(&self, i: usize) -> Result<Obstacle, FieldError> {
        let key = |k: &str| format!("world.obstacles[{i}]{k}");
        let finite = |k: &str, v: f64| {
            if v.is_finite() && v.abs() <= MAX_COORD {
                Ok(())
            } else {
                Err(FieldError::new(
                    key(k),
                    format!("is {}; expected a finite number of metres within ±{MAX_COORD}", crate::error::short(v)),
                ))
            }
        };
        match (self.center, self.radius, &self.polygon) {
            (Some(c), Some(r), None) => {
                finite(".center[0]", c[0])?;
                finite(".center[1]", c[1])?;
                finite(".radius", r)?;
                if r <= 0.0 {
                    return Err(FieldError::new(key(".radius"), format!("is {}; expected metres > 0", crate::error::short(r))));
                }
                Ok(Obstacle::Circle { center: c, radius: r })
            }
            (None, None, Some(pts)) => {
                if pts.len() > MAX_VERTICES {
                    return Err(FieldError::new(
                        key(".polygon"),
                        format!("has {} vertices; at most {MAX_VERTICES}", pts.len()),
                    ));
                }
                for (j, p) in pts.iter().enumerate() {
                    finite(&format!(".polygon[{j}][0]"), p[0])?;
                    finite(&format!(".polygon[{j}][1]"), p[1])?;
                }
                Polygon::new(pts.clone()).map(Obstacle::Polygon).map_err(|why| FieldError::new(key(".polygon"), why))
            }
            _ => Err(FieldError::new(
                key(""),
                "must be a circle (`center = [x, y]` and `radius`) or a convex polygon (`polygon = [[x, y], …]`), not both or neither",
            )),
        }
    }
}

impl Polygon {
    /// A strictly convex polygon from its vertices in either order around it.
    pub fn new(mut pts: Vec<[f64; 2]>) -> Result<Polygon, String> {
        let n = pts.len();
        if n < 3 {
            return Err(format!("has {n} vertices; a polygon needs at least 3"));
        }
        let area2: f64 = (0..n).map(|i| cross(pts[i], pts[(i + 1) % n])).sum();
        if area2 < 0.0 {
            pts.reverse();
        }
        let scale = pts.iter().map(|p| p[0].abs().max(p[1].abs())).fold(1.0, f64::max);
        for i in 0..n {
            let (a, b, c) = (pts[i], pts[(i + 1) % n], pts[(i + 2) % n]);
            if cross(sub(b, a), sub(c, b)) <= 1e-12 * scale * scale {
                return Err(format!(
                    "is not strictly convex at vertex {} (every turn must go the same way, with no repeated or collinear vertex)",
                    (i + 1) % n
                ));
            }
        }
        let normals = (0..n)
            .map(|i| {
                let e = sub(pts[(i + 1) % n], pts[i]);
                let l = norm(e);
                [e[1] / l, -e[0] / l]
            })
            .collect();
        Ok(Polygon { pts, normals })
    }

    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> &[[f64; 2]] {
        &self.pts
    }

    fn edge(&self, i: usize) -> ([f64; 2], [f64; 2]) {
        (self.pts[i], self.pts[(i + 1) % self.pts.len()])
    }

    /// The largest of the edges' signed distances n_i·(p − a_i): sd inside (≤ 0), and its edge.
    fn deepest(&self, p: [f64; 2]) -> (f64, usize) {
        (0..self.pts.len()).map(|i| (dot(self.normals[i], sub(p, self.pts[i])), i)).fold(
            (f64::NEG_INFINITY, 0),
            |a, b| {
                if b.0 > a.0 {
                    b
                } else {
                    a
                }
            },
        )
    }

    /// The nearest boundary point to an outside `p`: its edge and parameter on it.
    fn nearest_edge(&self, p: [f64; 2]) -> (f64, usize, f64) {
        let mut best = (f64::INFINITY, 0, 0.0);
        for i in 0..self.pts.len() {
            let (a, b) = self.edge(i);
            let t = nearest_on(p, a, b);
            let d = norm(sub(p, lerp(a, b, t)));
            if d < best.0 {
                best = (d, i, t);
            }
        }
        best
    }

    /// The parameters t ∈ [0, 1] of the segment a→b inside the polygon (Cyrus–Beck), if any.
    fn clip(&self, a: [f64; 2], b: [f64; 2]) -> Option<(f64, f64)> {
        let d = sub(b, a);
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for i in 0..self.pts.len() {
            let (num, den) = (dot(self.normals[i], sub(a, self.pts[i])), dot(self.normals[i], d));
            // inside this edge's half-plane where num + t·den ≤ 0
            if den == 0.0 {
                if num > 0.0 {
                    return None;
                }
            } else if den > 0.0 {
                hi = hi.min(-num / den);
            } else {
                lo = lo.max(-num / den);
            }
            if lo > hi {
                return None;
            }
        }
        Some((lo, hi))
    }
}

impl Obstacle {
    /// The signed distance from `p` (m): positive outside, negative inside.
    pub fn signed_distance(&self, p: [f64; 2]) -> f64 {
        match self {
            Obstacle::Circle { center, radius } => norm(sub(p, *center)) - radius,
            Obstacle::Polygon(poly) => {
                let (deep, _) = poly.deepest(p);
                if deep <= 0.0 {
                    deep
                } else {
                    poly.nearest_edge(p).0
                }
            }
        }
    }

    /// sd(p), its gradient and its Hessian (row-major), where sd is twice differentiable:
    /// everywhere but on the medial axis inside a polygon, the centre of a circle and the
    /// normals' lines through a polygon's vertices outside it (sets of measure zero, where
    /// this returns one side's values).
    pub fn distance_derivatives(&self, p: [f64; 2]) -> (f64, [f64; 2], [[f64; 2]; 2]) {
        // Around a point q at distance d: ∇ = (p − q)/d, ∇² = (I − ∇∇ᵀ)/d.
        let round = |q: [f64; 2]| {
            let r = sub(p, q);
            let d = norm(r);
            if d < 1e-12 {
                return (d, [0.0, 0.0], [[0.0; 2]; 2]);
            }
            let g = [r[0] / d, r[1] / d];
            let h = [[(1.0 - g[0] * g[0]) / d, -g[0] * g[1] / d], [-g[0] * g[1] / d, (1.0 - g[1] * g[1]) / d]];
            (d, g, h)
        };
        match self {
            Obstacle::Circle { center, radius } => {
                let (d, g, h) = round(*center);
                (d - radius, g, h)
            }
            Obstacle::Polygon(poly) => {
                let (deep, i) = poly.deepest(p);
                if deep <= 0.0 {
                    return (deep, poly.normals[i], [[0.0; 2]; 2]);
                }
                let (d, i, t) = poly.nearest_edge(p);
                if t > 0.0 && t < 1.0 {
                    (d, poly.normals[i], [[0.0; 2]; 2])
                } else {
                    let (a, b) = poly.edge(i);
                    round(if t <= 0.0 { a } else { b })
                }
            }
        }
    }

    /// The least signed distance over the straight segment a→b: how close a point moving
    /// along it comes, in continuous time (negative: how deep it goes inside).
    pub fn segment_clearance(&self, a: [f64; 2], b: [f64; 2]) -> f64 {
        match self {
            Obstacle::Circle { center, radius } => norm(sub(*center, lerp(a, b, nearest_on(*center, a, b)))) - radius,
            Obstacle::Polygon(poly) => match poly.clip(a, b) {
                // Outside all along: the nearest pair is a segment end against the polygon
                // or a vertex against the segment.
                None => {
                    let ends = self.signed_distance(a).min(self.signed_distance(b));
                    poly.pts.iter().map(|&v| norm(sub(v, lerp(a, b, nearest_on(v, a, b))))).fold(ends, f64::min)
                }
                // It goes in: sd is convex along the segment, so a golden-section search finds
                // its least value (to 1e-12 of the segment's length, sd being 1-Lipschitz).
                Some(_) => golden_min(|t| self.signed_distance(lerp(a, b, t))),
            },
        }
    }

    /// The least signed distance over the polyline through `pts`.
    pub fn polyline_clearance(&self, pts: &[[f64; 2]]) -> f64 {
        match pts {
            [] => f64::INFINITY,
            [p] => self.signed_distance(*p),
            _ => pts.windows(2).map(|w| self.segment_clearance(w[0], w[1])).fold(f64::INFINITY, f64::min),
        }
    }

    /// The vertices of the outline, for drawing: a polygon's own, or `n` points around a circle.
    pub fn outline(&self, n: usize) -> Vec<[f64; 2]> {
        match self {
            Obstacle::Circle { center, radius } => (0..n)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / n as f64;
                    [center[0] + radius * a.cos(), center[1] + radius * a.sin()]
                })
                .collect(),
            Obstacle::Polygon(poly) => poly.pts.clone(),
        }
    }
}

/// The least value of a convex function on [0, 1], by golden-section search.
fn golden_min(f: impl Fn(f64) -> f64) -> f64 {
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut a, mut b) = (0.0f64, 1.0f64);
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    let mut best = f(0.0).min(f(1.0)).min(fc).min(fd);
    while b - a > 1e-12 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = f(c);
            best = best.min(fc);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = f(d);
            best = best.min(fd);
        }
    }
    best
}

/// The obstacles of `[[world.obstacles]]`, checked, each error naming its key.
pub fn obstacles(sections: &[ObstacleSection]) -> Result<Vec<Obstacle>, FieldError> {
    sections.iter().enumerate().map(|(i, s)| s.obstacle(i)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn square() -> Obstacle {
        // clockwise on purpose: it is turned round
        Obstacle::Polygon(Polygon::new(vec![[0.0, 0.0], [0.0, 10.0], [10.0, 10.0], [10.0, 0.0]]).unwrap())
    }

    fn pentagon() -> Obstacle {
        let pts = (0..5)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / 5.0 + 0.3;
                [40.0 + 12.0 * a.cos(), -5.0 + 12.0 * a.sin()]
            })
            .collect();
        Obstacle::Polygon(Polygon::new(pts).unwrap())
    }

    #[test]
    fn the_signed_distance_is_the_distance_to_the_boundary_with_its_sign() {
        let s = square();
        assert_eq!(s.signed_distance([5.0, 5.0]), -5.0);
        assert_eq!(s.signed_distance([1.0, 5.0]), -1.0);
        assert_eq!(s.signed_distance([13.0, 5.0]), 3.0);
        assert_eq!(s.signed_distance([13.0, 14.0]), 5.0, "nearest the corner (10, 10)");
        let c = Obstacle::Circle { center: [1.0, 2.0], radius: 3.0 };
        assert_eq!(c.signed_distance([1.0, 2.0]), -3.0);
        assert_eq!(c.signed_distance([5.0, 5.0]), 2.0);
    }

    #[test]
    fn bad_obstacles_are_refused_naming_the_key() {
        let err = |s: ObstacleSection| s.obstacle(2).unwrap_err().to_string();
        let both = ObstacleSection { center: Some([0.0; 2]), radius: Some(1.0), polygon: Some(vec![[0.0; 2]; 3]) };
        assert!(err(both).contains("world.obstacles[2]"));
        let r = ObstacleSection { center: Some([0.0; 2]), radius: Some(-1.0), polygon: None };
        assert!(err(r).contains("world.obstacles[2].radius"));
        let no_r = ObstacleSection { center: Some([0.0; 2]), radius: None, polygon: None };
        assert!(err(no_r).contains("world.obstacles[2]"));
        let concave = [[0.0, 0.0], [10.0, 0.0], [5.0, 2.0], [10.0, 10.0], [0.0, 10.0]];
        let e = err(ObstacleSection { polygon: Some(concave.to_vec()), ..Default::default() });
        assert!(e.contains("world.obstacles[2].polygon") && e.contains("convex"), "{e}");
        let two = ObstacleSection { polygon: Some(vec![[0.0, 0.0], [1.0, 1.0]]), ..Default::default() };
        assert!(err(two).contains("at least 3"));
        let many = ObstacleSection { polygon: Some(vec![[0.0, 0.0]; MAX_VERTICES + 1]), ..Default::default() };
        assert!(err(many).contains("at most 1000"));
        let nan =
            ObstacleSection { polygon: Some(vec![[0.0, 0.0], [1.0, f64::NAN], [0.0, 1.0]]), ..Default::default() };
        assert!(err(nan).contains("world.obstacles[2].polygon[1][1]"));
    }

    /// The segment's clearance against a dense sampling of it: never above the samples'
    /// least, and below it by no more than the spacing allows.
    #[test]
    fn a_segment_clearance_is_its_least_signed_distance() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let obstacles = [square(), pentagon(), Obstacle::Circle { center: [20.0, 20.0], radius: 6.0 }];
        let mut inside = 0;
        for _ in 0..3000 {
            let a = [rng.random_range(-20.0..60.0), rng.random_range(-30.0..40.0)];
            let b = [a[0] + rng.random_range(-30.0..30.0), a[1] + rng.random_range(-30.0..30.0)];
            for o in &obstacles {
                let c = o.segment_clearance(a, b);
                let n = 4000;
                let least =
                    (0..=n).map(|i| o.signed_distance(lerp(a, b, i as f64 / n as f64))).fold(f64::INFINITY, f64::min);
                let step = norm(sub(b, a)) / n as f64;
                assert!(c <= least + 1e-9, "{o:?} {a:?}→{b:?}: {c} above the samples' {least}");
                assert!(c >= least - step, "{o:?} {a:?}→{b:?}: {c} below the samples' {least} by more than {step}");
                inside += (c < 0.0) as usize;
            }
        }
        assert!(inside > 300, "only {inside} segments went inside");
    }

    #[test]
    fn the_derivatives_equal_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let obstacles = [square(), pentagon(), Obstacle::Circle { center: [20.0, 20.0], radius: 6.0 }];
        for _ in 0..2000 {
            let p = [rng.random_range(-20.0..60.0), rng.random_range(-30.0..40.0)];
            for o in &obstacles {
                let (d, g, h) = o.distance_derivatives(p);
                assert!((d - o.signed_distance(p)).abs() < 1e-12);
                let e = 1e-5;
                for k in 0..2 {
                    let (mut up, mut dn) = (p, p);
                    up[k] += e;
                    dn[k] -= e;
                    let fd = (o.signed_distance(up) - o.signed_distance(dn)) / (2.0 * e);
                    let (_, gu, _) = o.distance_derivatives(up);
                    let (_, gd, _) = o.distance_derivatives(dn);
                    // skip the measure-zero kinks (where the two sides differ)
                    if (gu[0] - gd[0]).abs() + (gu[1] - gd[1]).abs() > 1e-2 {
                        continue;
                    }
                    assert!((g[k] - fd).abs() < 1e-6, "{o:?} at {p:?}: ∂{k} {} vs {fd}", g[k]);
                    for j in 0..2 {
                        let fd2 = (gu[j] - gd[j]) / (2.0 * e);
                        assert!((h[j][k] - fd2).abs() < 1e-4, "{o:?} at {p:?}: H[{j}][{k}] {} vs {fd2}", h[j][k]);
                    }
                }
            }
        }
    }

    #[test]
    fn a_polyline_is_as_clear_as_its_nearest_segment() {
        let s = square();
        assert_eq!(s.polyline_clearance(&[[-5.0, -5.0], [-5.0, 20.0], [20.0, 20.0]]), 5.0);
        assert!(s.polyline_clearance(&[[-5.0, 5.0], [15.0, 5.0]]) <= -5.0 + 1e-9, "through the middle");
        assert_eq!(s.polyline_clearance(&[[12.0, 5.0]]), 2.0);
    }
}
