//! Plane geometry in the local ENU frame (metres, x east, y north): points,
//! circles, polygons and the distances the resolver, the TSUM and the
//! simulator's collision checks share.

use serde::{Deserialize, Serialize};
use std::ops::{Add, Mul, Sub};

/// A point or vector in local ENU metres.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vec2 {
    pub x: f64,
    pub y: f64,
}

impl Vec2 {
    pub const fn new(x: f64, y: f64) -> Self {
        Vec2 { x, y }
    }
    pub fn dot(self, o: Vec2) -> f64 {
        self.x * o.x + self.y * o.y
    }
    pub fn cross(self, o: Vec2) -> f64 {
        self.x * o.y - self.y * o.x
    }
    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }
    pub fn dist(self, o: Vec2) -> f64 {
        (self - o).norm()
    }
    /// `self.dist(o) <= r`, exactly, with `hypot` (the simulator's and
    /// the judge's hottest call) only where the squared distance cannot
    /// decide: it is within a few ulps of the square of `hypot`'s value,
    /// so outside a relative band of 1e-9 around r² the comparison of the
    /// squares gives the same answer.
    pub fn within(self, o: Vec2, r: f64) -> bool {
        let d = self - o;
        let sq = d.dot(d);
        let r2 = r * r;
        // r² far inside the normal range (no underflow), r not negative
        if r >= 0.0 && r2 >= 1e-200 {
            if sq > r2 * (1.0 + 1e-9) {
                return false;
            }
            if sq < r2 * (1.0 - 1e-9) {
                return true;
            }
        }
        d.norm() <= r
    }
    /// Unit vector at angle `a` (radians, counter-clockwise from east).
    pub fn from_angle(a: f64) -> Vec2 {
        Vec2::new(a.cos(), a.sin())
    }
    pub fn rotate(self, a: f64) -> Vec2 {
        let (s, c) = a.sin_cos();
        Vec2::new(c * self.x - s * self.y, s * self.x + c * self.y)
    }
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl Add for Vec2 {
    type Output = Vec2;
    fn add(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
}
impl Sub for Vec2 {
    type Output = Vec2;
    fn sub(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
}
impl Mul<f64> for Vec2 {
    type Output = Vec2;
    fn mul(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
}

/// Distance from `p` to the segment `a`–`b`, and the closest point.
pub fn segment_closest(p: Vec2, a: Vec2, b: Vec2) -> (f64, Vec2) {
    let c = segment_closest_point(p, a, b);
    (p.dist(c), c)
}

/// The first of `n` points (`point(i)`, in index order) strictly nearest
/// to `p`: its distance and index, `(∞, None)` when no distance is below
/// infinity (none, or all NaN). Exactly what comparing `p.dist(point(i))`
/// in order with `<` finds; `hypot` is computed only for a point whose
/// squared distance does not already rule it out (see
/// [`Polygon::boundary_closest`] for the margin).
///
/// A first pass finds the least squared distance, so `hypot` runs only on
/// the points within the margin of it (one or two, where a run of points
/// closing in on `p` in order used to take `hypot` at every step: the
/// judge's and the shore's hottest call). Where the least square is not
/// far inside the normal range (zero, tiny, or no finite point) the
/// margin's argument does not hold and the running search decides.
pub fn nearest_index(p: Vec2, n: usize, point: impl Fn(usize) -> Vec2) -> (f64, Option<usize>) {
    // the squares of the first pass, kept for the second: on the stack for
    // a polygon's few edges, on the heap for a long path
    const LOCAL: usize = 64;
    if n <= LOCAL {
        let mut sq = [0.0f64; LOCAL];
        nearest_with(p, &point, &mut sq[..n])
    } else {
        nearest_with(p, &point, &mut vec![0.0f64; n])
    }
}

/// [`nearest_index`] over `sq.len()` points, `sq` its scratch.
fn nearest_with(p: Vec2, point: &impl Fn(usize) -> Vec2, sq: &mut [f64]) -> (f64, Option<usize>) {
    let mut least = f64::INFINITY;
    for (i, s) in sq.iter_mut().enumerate() {
        let d = p - point(i);
        *s = d.dot(d);
        if *s < least {
            least = *s;
        }
    }
    if !(1e-200..=1e300).contains(&least) {
        return nearest_index_running(p, sq.len(), point);
    }
    let bound = least * (1.0 + 1e-9);
    let mut best = (f64::INFINITY, None);
    for (i, s) in sq.iter().enumerate() {
        if *s > bound {
            continue;
        }
        let dist = (p - point(i)).norm();
        if dist < best.0 {
            best = (dist, Some(i));
        }
    }
    best
}

/// [`nearest_index`] in one pass: `hypot` for every point not ruled out
/// by the best found so far.
fn nearest_index_running(p: Vec2, n: usize, point: &impl Fn(usize) -> Vec2) -> (f64, Option<usize>) {
    let mut best = (f64::INFINITY, None);
    let mut bound = f64::INFINITY;
    for i in 0..n {
        let d = p - point(i);
        if d.dot(d) > bound {
            continue;
        }
        let dist = d.norm();
        if dist < best.0 {
            best = (dist, Some(i));
            bound = dist * dist * (1.0 + 1e-9);
        }
    }
    best
}

/// The point of the segment `a`–`b` closest to `p`.
pub fn segment_closest_point(p: Vec2, a: Vec2, b: Vec2) -> Vec2 {
    let ab = b - a;
    let len2 = ab.dot(ab);
    let t = if len2 > 0.0 {
        ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    a + ab * t
}

/// The edges of the closed polygon through `points`.
fn edges_of(points: &[Vec2]) -> impl Iterator<Item = (Vec2, Vec2)> + '_ {
    let n = points.len();
    (0..n).map(move |i| (points[i], points[(i + 1) % n]))
}

/// [`Polygon::contains`] on the polygon through `points` (no copy).
fn contains_of(points: &[Vec2], p: Vec2) -> bool {
    let mut inside = false;
    for (a, b) in edges_of(points) {
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if p.x < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// [`Polygon::boundary_closest`] on the polygon through `points` (no copy).
fn boundary_closest_of(points: &[Vec2], p: Vec2) -> (f64, Vec2) {
    let n = points.len();
    let edge_point = |i: usize| segment_closest_point(p, points[i], points[(i + 1) % n]);
    match nearest_index(p, n, edge_point) {
        (d, Some(i)) => (d, edge_point(i)),
        (d, None) => (d, p),
    }
}

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    pub min: Vec2,
    pub max: Vec2,
}

impl Aabb {
    /// The least box holding every point (min above max when there are
    /// none).
    pub fn of_points(points: &[Vec2]) -> Aabb {
        let mut min = Vec2::new(f64::INFINITY, f64::INFINITY);
        let mut max = Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points {
            min = Vec2::new(min.x.min(p.x), min.y.min(p.y));
            max = Vec2::new(max.x.max(p.x), max.y.max(p.y));
        }
        Aabb { min, max }
    }

    pub fn center(&self) -> Vec2 {
        (self.min + self.max) * 0.5
    }
    pub fn contains(&self, p: Vec2) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }
    pub fn corners(&self) -> Vec<Vec2> {
        vec![
            self.min,
            Vec2::new(self.max.x, self.min.y),
            self.max,
            Vec2::new(self.min.x, self.max.y),
        ]
    }
}

/// A simple polygon (vertices in order, implicitly closed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Polygon {
    pub points: Vec<Vec2>,
}

impl Polygon {
    pub fn new(points: Vec<Vec2>) -> Self {
        Polygon { points }
    }

    pub fn edges(&self) -> impl Iterator<Item = (Vec2, Vec2)> + '_ {
        edges_of(&self.points)
    }

    /// Even-odd point-in-polygon test.
    pub fn contains(&self, p: Vec2) -> bool {
        contains_of(&self.points, p)
    }

    /// Distance from `p` to the boundary and the closest boundary point.
    ///
    /// The result is exactly that of taking [`segment_closest`] on every
    /// edge in order and keeping the first strictly nearer one; the
    /// distance (`hypot`, the simulator's hottest call) is computed only
    /// for an edge whose squared distance does not already rule it out.
    /// The squared distance is within a few ulps of the square of `hypot`'s
    /// value, so with the margin of 1e-9 a skipped edge could never have
    /// been strictly nearer.
    pub fn boundary_closest(&self, p: Vec2) -> (f64, Vec2) {
        boundary_closest_of(&self.points, p)
    }

    /// Signed area (positive when counter-clockwise).
    pub fn signed_area(&self) -> f64 {
        self.edges().map(|(a, b)| a.cross(b)).sum::<f64>() * 0.5
    }

    pub fn perimeter(&self) -> f64 {
        self.edges().map(|(a, b)| a.dist(b)).sum()
    }

    pub fn centroid(&self) -> Vec2 {
        let a = self.signed_area();
        if a.abs() < 1e-12 {
            let n = self.points.len().max(1) as f64;
            let s = self.points.iter().fold(Vec2::default(), |s, &p| s + p);
            return s * (1.0 / n);
        }
        let mut c = Vec2::default();
        for (p, q) in self.edges() {
            let k = p.cross(q);
            c = c + (p + q) * k;
        }
        c * (1.0 / (6.0 * a))
    }

    pub fn bbox(&self) -> Aabb {
        Aabb::of_points(&self.points)
    }

    /// True when two non-adjacent edges cross (the polygon is not simple).
    pub fn self_intersects(&self) -> bool {
        let n = self.points.len();
        for i in 0..n {
            for j in i + 1..n {
                if j == i + 1 || (i == 0 && j == n - 1) {
                    continue;
                }
                let (a, b) = (self.points[i], self.points[(i + 1) % n]);
                let (c, d) = (self.points[j], self.points[(j + 1) % n]);
                if segments_cross(a, b, c, d) {
                    return true;
                }
            }
        }
        false
    }
}

fn segments_cross(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> bool {
    let d1 = (b - a).cross(c - a);
    let d2 = (b - a).cross(d - a);
    let d3 = (d - c).cross(a - c);
    let d4 = (d - c).cross(b - c);
    (d1 * d2 < 0.0) && (d3 * d4 < 0.0)
}

/// The geometry of a feature or region.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Shape {
    Point { at: Vec2 },
    Circle { center: Vec2, radius: f64 },
    Polygon { points: Vec<Vec2> },
}

impl Shape {
    /// Signed distance from `p` to the shape: negative inside, zero on the
    /// boundary, positive outside.
    pub fn signed_distance(&self, p: Vec2) -> f64 {
        match self {
            Shape::Point { at } => p.dist(*at),
            Shape::Circle { center, radius } => p.dist(*center) - radius,
            Shape::Polygon { points } => {
                let d = boundary_closest_of(points, p).0;
                if contains_of(points, p) { -d } else { d }
            }
        }
    }

    pub fn contains(&self, p: Vec2) -> bool {
        self.signed_distance(p) <= 0.0
    }

    /// A representative point (centre or centroid).
    pub fn center(&self) -> Vec2 {
        match self {
            Shape::Point { at } => *at,
            Shape::Circle { center, .. } => *center,
            Shape::Polygon { points } => Polygon::new(points.clone()).centroid(),
        }
    }

    pub fn bbox(&self) -> Aabb {
        match self {
            Shape::Point { at } => Aabb { min: *at, max: *at },
            Shape::Circle { center, radius } => Aabb {
                min: Vec2::new(center.x - radius, center.y - radius),
                max: Vec2::new(center.x + radius, center.y + radius),
            },
            Shape::Polygon { points } => Aabb::of_points(points),
        }
    }

    /// Radius of the smallest circle around [`Shape::center`] that covers it.
    pub fn bounding_radius(&self) -> f64 {
        match self {
            Shape::Point { .. } => 0.0,
            Shape::Circle { radius, .. } => *radius,
            Shape::Polygon { points } => {
                let c = self.center();
                points.iter().map(|p| p.dist(c)).fold(0.0, f64::max)
            }
        }
    }

    pub fn area(&self) -> f64 {
        match self {
            Shape::Point { .. } => 0.0,
            Shape::Circle { radius, .. } => std::f64::consts::PI * radius * radius,
            Shape::Polygon { points } => Polygon::new(points.clone()).signed_area().abs(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pruned search returns bit for bit what the plain search over
    /// every edge returns: on random polygons with many vertices, at random
    /// points, at the vertices and edge midpoints themselves (ties between
    /// neighbouring edges), and at a NaN.
    #[test]
    fn the_pruned_boundary_search_equals_the_plain_one() {
        use rand::{Rng, SeedableRng};
        let plain = |poly: &Polygon, p: Vec2| {
            let mut best = (f64::INFINITY, p);
            for (a, b) in poly.edges() {
                let c = segment_closest(p, a, b);
                if c.0 < best.0 {
                    best = c;
                }
            }
            best
        };
        let key = |r: (f64, Vec2)| (r.0.to_bits(), r.1.x.to_bits(), r.1.y.to_bits());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..200 {
            let n = rng.random_range(3..80);
            let (cx, cy) = (rng.random_range(0.0..112.0), rng.random_range(0.0..112.0));
            let points: Vec<Vec2> = (0..n)
                .map(|i| {
                    let a = i as f64 / n as f64 * std::f64::consts::TAU;
                    let r = rng.random_range(5.0..50.0);
                    Vec2::new(cx + r * a.cos(), cy + r * a.sin())
                })
                .collect();
            let poly = Polygon::new(points.clone());
            let mut probes: Vec<Vec2> = (0..50)
                .map(|_| Vec2::new(rng.random_range(-20.0..130.0), rng.random_range(-20.0..130.0)))
                .collect();
            for (a, b) in poly.edges() {
                probes.push(a);
                probes.push((a + b) * 0.5);
            }
            probes.push(Vec2::new(f64::NAN, 3.0));
            for p in probes {
                assert_eq!(key(poly.boundary_closest(p)), key(plain(&poly, p)), "{p:?}");
            }
        }
    }

    /// `within` and `nearest_index` answer exactly what `dist` answers:
    /// at random, on the boundary itself (3-4-5), and at zero, negative,
    /// infinite and NaN radii and points.
    #[test]
    fn the_squared_shortcuts_equal_hypot() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let o = Vec2::new(1.0, 2.0);
        let mut cases: Vec<(Vec2, f64)> = vec![
            (Vec2::new(4.0, 6.0), 5.0),
            (Vec2::new(4.0, 6.0), 5.0 - 1e-15),
            (Vec2::new(4.0, 6.0), 5.0 + 1e-15),
            (o, 0.0),
            (o, -1.0),
            (Vec2::new(4.0, 6.0), -5.0),
            (Vec2::new(4.0, 6.0), f64::INFINITY),
            (Vec2::new(4.0, 6.0), f64::NAN),
            (Vec2::new(f64::NAN, 6.0), 5.0),
            (Vec2::new(1e300, 6.0), 1e300),
            (Vec2::new(1.0 + 1e-160, 2.0), 1e-160),
        ];
        for _ in 0..20_000 {
            let p = Vec2::new(rng.random_range(-10.0..10.0), rng.random_range(-10.0..10.0));
            let d = p.dist(o);
            // radii at and about the distance itself, where the squares cannot decide
            let r = match rng.random_range(0..3) {
                0 => d,
                1 => d * (1.0 + rng.random_range(-1e-12..1e-12)),
                _ => rng.random_range(0.0..15.0),
            };
            cases.push((p, r));
        }
        for (p, r) in &cases {
            assert_eq!(p.within(o, *r), p.dist(o) <= *r, "{p:?} {r}");
        }
        let plain = |p: Vec2, pts: &[Vec2]| {
            let mut best = (f64::INFINITY, None);
            for (i, q) in pts.iter().enumerate() {
                let d = p.dist(*q);
                if d < best.0 {
                    best = (d, Some(i));
                }
            }
            best
        };
        for _ in 0..500 {
            let n = rng.random_range(0..40);
            let mut pts: Vec<Vec2> = (0..n)
                .map(|_| Vec2::new(rng.random_range(0.0..20.0), rng.random_range(0.0..20.0)))
                .collect();
            if n > 3 {
                // exact ties, and a NaN
                pts[1] = pts[0];
                pts[2] = Vec2::new(f64::NAN, 1.0);
            }
            let p = Vec2::new(rng.random_range(0.0..20.0), rng.random_range(0.0..20.0));
            let (a, b) = (nearest_index(p, n, |i| pts[i]), plain(p, &pts));
            assert_eq!((a.0.to_bits(), a.1), (b.0.to_bits(), b.1));
            // the same points at scales where the squares underflow or
            // overflow, and around p at distances a few ulps apart
            for scale in [1e-170, 1e-120, 1e150, 1e160] {
                let far: Vec<Vec2> = pts.iter().map(|q| *q * scale).collect();
                let (a, b) = (nearest_index(p * scale, n, |i| far[i]), plain(p * scale, &far));
                assert_eq!((a.0.to_bits(), a.1), (b.0.to_bits(), b.1), "scale {scale}");
            }
            let ring: Vec<Vec2> = (0..n)
                .map(|i| p + Vec2::from_angle(i as f64) * (3.0 * (1.0 + (i % 3) as f64 * f64::EPSILON)))
                .collect();
            let (a, b) = (nearest_index(p, n, |i| ring[i]), plain(p, &ring));
            assert_eq!((a.0.to_bits(), a.1), (b.0.to_bits(), b.1));
        }
    }

    fn square() -> Polygon {
        Polygon::new(vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(10.0, 10.0),
            Vec2::new(0.0, 10.0),
        ])
    }

    #[test]
    fn polygon_basics() {
        let s = square();
        assert!(s.contains(Vec2::new(5.0, 5.0)));
        assert!(!s.contains(Vec2::new(11.0, 5.0)));
        assert_eq!(s.signed_area(), 100.0);
        assert_eq!(s.perimeter(), 40.0);
        assert_eq!(s.centroid(), Vec2::new(5.0, 5.0));
        assert!(!s.self_intersects());
        let bow = Polygon::new(vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(10.0, 10.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(0.0, 10.0),
        ]);
        assert!(bow.self_intersects());
    }

    #[test]
    fn signed_distances() {
        let c = Shape::Circle {
            center: Vec2::new(0.0, 0.0),
            radius: 2.0,
        };
        assert_eq!(c.signed_distance(Vec2::new(5.0, 0.0)), 3.0);
        assert_eq!(c.signed_distance(Vec2::new(1.0, 0.0)), -1.0);
        let p = Shape::Polygon {
            points: square().points,
        };
        assert_eq!(p.signed_distance(Vec2::new(5.0, 4.0)), -4.0);
        assert_eq!(p.signed_distance(Vec2::new(13.0, 5.0)), 3.0);
    }
}
