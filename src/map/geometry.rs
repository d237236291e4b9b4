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
        inside ^= crosses_ray(a, b, p);
    }
    inside
}

/// Whether the edge `a`–`b` crosses the ray east from `p` (the even-odd
/// test's step): it spans `p.y`, one end above, the other not, and meets
/// that row east of `p`.
fn crosses_ray(a: Vec2, b: Vec2, p: Vec2) -> bool {
    (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x)
}

/// [`Polygon::boundary_closest`] on the polygon through `points` (no copy).
fn boundary_closest_of(points: &[Vec2], p: Vec2) -> (f64, Vec2) {
    let n = points.len();
    let found = nearest_index(p, n, |i| segment_closest_point(p, points[i], points[(i + 1) % n]));
    closest_on_edge(points, p, found)
}

/// The distance and the point of the nearest edge `found` (by
/// [`nearest_index`] or [`EdgeGrid::nearest`]); `p` itself when none was.
fn closest_on_edge(points: &[Vec2], p: Vec2, (d, edge): (f64, Option<usize>)) -> (f64, Vec2) {
    match edge {
        Some(i) => (d, segment_closest_point(p, points[i], points[(i + 1) % points.len()])),
        None => (d, p),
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
    /// Euclidean distance from `p` to the box: 0 inside or on it, infinite
    /// for a point that is not finite (so no bound ever admits one).
    pub fn distance_to(&self, p: Vec2) -> f64 {
        if !p.is_finite() {
            return f64::INFINITY;
        }
        let dx = (self.min.x - p.x).max(p.x - self.max.x).max(0.0);
        let dy = (self.min.y - p.y).max(p.y - self.max.y).max(0.0);
        dx.hypot(dy)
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

/// A simple polygon (vertices in order, implicitly closed). Its points
/// are not changed once its boundary distance has been asked: a long
/// outline's edge grid is built on that first call and kept.
#[derive(Clone, Serialize, Deserialize)]
pub struct Polygon {
    pub points: Vec<Vec2>,
    #[serde(skip)]
    edge_grid: std::sync::OnceLock<Option<EdgeGrid>>,
}

impl PartialEq for Polygon {
    fn eq(&self, other: &Polygon) -> bool {
        self.points == other.points
    }
}

impl std::fmt::Debug for Polygon {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Polygon").field("points", &self.points).finish()
    }
}

/// A long outline's edges in buckets on a uniform grid of about one cell
/// per edge, so a nearest-edge query tests the edges near the point
/// instead of all of them. The answer is [`nearest_index`]'s over every
/// edge, bit for bit: the least `hypot` distance of
/// [`segment_closest_point`], the lowest edge index among equal ones.
#[derive(Clone, Debug)]
struct EdgeGrid {
    min: Vec2,
    cell: f64,
    w: usize,
    h: usize,
    /// `starts[c]..starts[c + 1]` are cell `c`'s entries in `edges`.
    starts: Vec<u32>,
    edges: Vec<u32>,
    /// `row_starts[j]..row_starts[j + 1]` are the edges, each once, whose
    /// height (with the margin) reaches into row `j`: the even-odd test's
    /// candidates for a point in that row.
    row_starts: Vec<u32>,
    row_edges: Vec<u32>,
}

impl EdgeGrid {
    /// Outlines with fewer edges are searched edge by edge (every shipped
    /// and generated lake is).
    const MIN_EDGES: usize = 256;
    /// Bucket entries allowed per edge: an outline of long edges across
    /// the grid (a star) would fill many cells each, and is searched edge
    /// by edge instead.
    const MAX_ENTRIES_PER_EDGE: usize = 32;

    fn new(points: &[Vec2]) -> Option<EdgeGrid> {
        let n = points.len();
        if n < Self::MIN_EDGES || n > u32::MAX as usize {
            return None;
        }
        let b = Aabb::of_points(points);
        let size = b.max - b.min;
        let side = size.x.max(size.y);
        if !(b.min.x.is_finite() && b.min.y.is_finite() && side.is_finite() && side > 0.0) {
            return None;
        }
        let cell = side / (n as f64).sqrt().ceil();
        let w = (size.x / cell).floor() as usize + 1;
        let h = (size.y / cell).floor() as usize + 1;
        let grid = EdgeGrid {
            min: b.min,
            cell,
            w,
            h,
            starts: Vec::new(),
            edges: Vec::new(),
            row_starts: Vec::new(),
            row_edges: Vec::new(),
        };
        // each edge is filed under every cell its box, widened by far more
        // than rounding, touches: nearest-edge queries need the cells it
        // passes through, the crossing test two edges within rounding of
        // each other in one cell
        let pad = side * 1e-9;
        let range = |i: usize| {
            let (a, q) = (points[i], points[(i + 1) % n]);
            let (x0, y0) = grid.cell_of(Vec2::new(a.x.min(q.x) - pad, a.y.min(q.y) - pad));
            let (x1, y1) = grid.cell_of(Vec2::new(a.x.max(q.x) + pad, a.y.max(q.y) + pad));
            (x0, x1, y0, y1)
        };
        let mut counts = vec![0u32; w * h + 1];
        let mut total = 0usize;
        for i in 0..n {
            let (x0, x1, y0, y1) = range(i);
            total += (x1 - x0 + 1) * (y1 - y0 + 1);
            if total > Self::MAX_ENTRIES_PER_EDGE * n {
                return None;
            }
            for y in y0..=y1 {
                for x in x0..=x1 {
                    counts[y * w + x + 1] += 1;
                }
            }
        }
        for c in 1..counts.len() {
            counts[c] += counts[c - 1];
        }
        let mut fill = counts.clone();
        let mut edges = vec![0u32; total];
        for i in 0..n {
            let (x0, x1, y0, y1) = range(i);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let at = &mut fill[y * w + x];
                    edges[*at as usize] = i as u32;
                    *at += 1;
                }
            }
        }
        let mut rows = vec![0u32; h + 1];
        for i in 0..n {
            let (_, _, y0, y1) = range(i);
            for y in y0..=y1 {
                rows[y + 1] += 1;
            }
        }
        for j in 1..rows.len() {
            rows[j] += rows[j - 1];
        }
        let mut fill = rows.clone();
        let mut row_edges = vec![0u32; rows[h] as usize];
        for i in 0..n {
            let (_, _, y0, y1) = range(i);
            for y in y0..=y1 {
                row_edges[fill[y] as usize] = i as u32;
                fill[y] += 1;
            }
        }
        Some(EdgeGrid {
            starts: counts,
            edges,
            row_starts: rows,
            row_edges,
            ..grid
        })
    }

    /// [`contains_of`] of `p` over the outline `points`, from the edges
    /// of `p`'s row: an edge the ray crosses spans `p.y`, so it is filed
    /// under that row, once; the others cannot toggle. `None` for a `p.y`
    /// that is not finite.
    fn contains(&self, points: &[Vec2], p: Vec2) -> Option<bool> {
        if !p.y.is_finite() {
            return None;
        }
        let n = points.len();
        let (_, j) = self.cell_of(Vec2::new(self.min.x, p.y));
        let mut inside = false;
        for &e in &self.row_edges[self.row_starts[j] as usize..self.row_starts[j + 1] as usize] {
            let i = e as usize;
            inside ^= crosses_ray(points[i], points[(i + 1) % n], p);
        }
        Some(inside)
    }

    /// The cell holding `p`, or the nearest one to it.
    fn cell_of(&self, p: Vec2) -> (usize, usize) {
        let at = |v: f64, lo: f64, m: usize| (((v - lo) / self.cell).floor().max(0.0) as usize).min(m - 1);
        (at(p.x, self.min.x, self.w), at(p.y, self.min.y, self.h))
    }

    /// [`nearest_index`] of `p` over the edges of `points` (the outline
    /// the grid was built from); `None` for a point that is not finite.
    fn nearest(&self, points: &[Vec2], p: Vec2) -> Option<(f64, Option<usize>)> {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return None;
        }
        let n = points.len();
        let (ci, cj) = self.cell_of(p);
        let last = (ci.max(self.w - 1 - ci)).max(cj.max(self.h - 1 - cj));
        let mut best: (f64, Option<usize>) = (f64::INFINITY, None);
        for r in 0..=last {
            // a cell r rings out lies (r - 1) cells or more from p, wherever
            // p is in its cell or beside the grid; stop once that is
            // farther than the best, with a margin for rounding
            if r >= 1 && best.0 < (r - 1) as f64 * self.cell * (1.0 - 1e-9) {
                break;
            }
            let (x0, x1) = (ci.saturating_sub(r), (ci + r).min(self.w - 1));
            let (y0, y1) = (cj.saturating_sub(r), (cj + r).min(self.h - 1));
            for y in y0..=y1 {
                let on_ring_row = y + r == cj || y == cj + r;
                for x in x0..=x1 {
                    if !on_ring_row && x + r != ci && x != ci + r {
                        continue;
                    }
                    // a cell wholly farther than the best holds no nearer
                    // edge (the margin is far above the rounding)
                    let lo = self.min + Vec2::new(x as f64, y as f64) * self.cell;
                    let gap = Vec2::new(
                        (lo.x - p.x).max(p.x - (lo.x + self.cell)).max(0.0),
                        (lo.y - p.y).max(p.y - (lo.y + self.cell)).max(0.0),
                    );
                    let best_sq = best.0 * best.0;
                    if gap.dot(gap) > best_sq * (1.0 + 1e-6) {
                        continue;
                    }
                    let c = y * self.w + x;
                    for &e in &self.edges[self.starts[c] as usize..self.starts[c + 1] as usize] {
                        let i = e as usize;
                        let d = p - segment_closest_point(p, points[i], points[(i + 1) % n]);
                        // as in `nearest_with`: a square this far above the
                        // best's cannot be a hypot at or below it
                        if d.dot(d) > best_sq * (1.0 + 1e-9) {
                            continue;
                        }
                        let dist = d.norm();
                        let nearer = match best.1 {
                            None => dist < best.0,
                            Some(j) => dist < best.0 || (dist == best.0 && i < j),
                        };
                        if nearer {
                            best = (dist, Some(i));
                        }
                    }
                }
            }
        }
        Some(best)
    }
}

impl Polygon {
    pub fn new(points: Vec<Vec2>) -> Self {
        Polygon {
            points,
            edge_grid: std::sync::OnceLock::new(),
        }
    }

    pub fn edges(&self) -> impl Iterator<Item = (Vec2, Vec2)> + '_ {
        edges_of(&self.points)
    }

    /// Even-odd point-in-polygon test (a long outline's from its edge
    /// grid's row, the same answer).
    pub fn contains(&self, p: Vec2) -> bool {
        self.grid()
            .and_then(|g| g.contains(&self.points, p))
            .unwrap_or_else(|| contains_of(&self.points, p))
    }

    /// The outline's edge grid, built on first use; `None` for a short
    /// outline or one [`EdgeGrid::new`] declines.
    fn grid(&self) -> Option<&EdgeGrid> {
        self.edge_grid.get_or_init(|| EdgeGrid::new(&self.points)).as_ref()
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
        match self.grid().and_then(|g| g.nearest(&self.points, p)) {
            Some(found) => closest_on_edge(&self.points, p, found),
            None => boundary_closest_of(&self.points, p),
        }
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
    ///
    /// A long outline tests only the pairs of edges that share a cell of
    /// its edge grid: two edges that cross meet at a point in a cell both
    /// are filed under (each is filed with a margin far above the cross
    /// products' rounding), so the answer is the every-pair test's.
    pub fn self_intersects(&self) -> bool {
        let n = self.points.len();
        let Some(grid) = self.grid() else {
            return self.self_intersects_every_pair();
        };
        let edge = |i: usize| (self.points[i], self.points[(i + 1) % n]);
        for c in 0..grid.w * grid.h {
            let filed = &grid.edges[grid.starts[c] as usize..grid.starts[c + 1] as usize];
            for (k, &e) in filed.iter().enumerate() {
                for &f in &filed[k + 1..] {
                    let (i, j) = (e.min(f) as usize, e.max(f) as usize);
                    if j == i + 1 || (i == 0 && j == n - 1) {
                        continue;
                    }
                    let ((a, b), (c, d)) = (edge(i), edge(j));
                    if segments_cross(a, b, c, d) {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// [`Polygon::self_intersects`] over every pair of edges.
    fn self_intersects_every_pair(&self) -> bool {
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

    #[test]
    fn distance_to_a_box_is_zero_inside_and_euclidean_outside() {
        let b = Aabb {
            min: Vec2::new(0.0, 0.0),
            max: Vec2::new(10.0, 20.0),
        };
        assert_eq!(b.distance_to(Vec2::new(5.0, 5.0)), 0.0);
        assert_eq!(b.distance_to(Vec2::new(10.0, 0.0)), 0.0);
        assert_eq!(b.distance_to(Vec2::new(-3.0, 5.0)), 3.0);
        assert_eq!(b.distance_to(Vec2::new(5.0, 24.0)), 4.0);
        assert_eq!(b.distance_to(Vec2::new(13.0, -4.0)), 5.0);
        assert_eq!(b.distance_to(Vec2::new(f64::NAN, 5.0)), f64::INFINITY);
        assert_eq!(b.distance_to(Vec2::new(5.0, f64::NEG_INFINITY)), f64::INFINITY);
    }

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

    /// A long outline's edge grid answers bit for bit what the search over
    /// every edge answers: random outlines of 256–3000 vertices (a lake's
    /// detailed shore), probed at random near and far, at the vertices and
    /// edge midpoints (ties between neighbouring edges), at a regular
    /// polygon's centre (every edge tied), on the grid's own cell lines and
    /// at non-finite points; and it is built for those outlines and not for
    /// a star of long spikes, which is searched edge by edge.
    #[test]
    fn the_edge_grid_equals_the_search_over_every_edge() {
        use rand::{Rng, SeedableRng};
        let key = |r: (f64, Vec2)| (r.0.to_bits(), r.1.x.to_bits(), r.1.y.to_bits());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        for round in 0..24 {
            let n = rng.random_range(256..3000);
            let (cx, cy) = (rng.random_range(0.0..500.0), rng.random_range(0.0..500.0));
            let regular = round % 4 == 0;
            let points: Vec<Vec2> = (0..n)
                .map(|i| {
                    let a = i as f64 / n as f64 * std::f64::consts::TAU;
                    let r = if regular {
                        100.0
                    } else {
                        150.0 + 40.0 * (5.0 * a).sin() + rng.random_range(-2.0..2.0)
                    };
                    Vec2::new(cx + r * a.cos(), cy + r * a.sin())
                })
                .collect();
            let poly = Polygon::new(points.clone());
            let mut probes: Vec<Vec2> = (0..400)
                .map(|_| {
                    Vec2::new(
                        cx + rng.random_range(-400.0..400.0),
                        cy + rng.random_range(-400.0..400.0),
                    )
                })
                .collect();
            probes.extend((0..20).map(|_| Vec2::new(rng.random_range(-1e5..1e5), rng.random_range(-1e5..1e5))));
            for (a, b) in poly.edges().step_by(7) {
                probes.push(a);
                probes.push((a + b) * 0.5);
            }
            probes.push(Vec2::new(cx, cy));
            probes.push(Vec2::new(f64::NAN, cy));
            probes.push(Vec2::new(f64::INFINITY, cy));
            let grid = EdgeGrid::new(&points).expect("an outline of short edges gets a grid");
            for k in 0..grid.w.min(grid.h) {
                probes.push(grid.min + Vec2::new(k as f64, k as f64) * grid.cell);
            }
            // on the rows of vertices themselves, where the ray meets a
            // vertex and the even-odd test's half-open rule decides
            probes.extend(points.iter().step_by(5).map(|v| Vec2::new(v.x - 3.0, v.y)));
            for p in probes {
                assert_eq!(
                    key(poly.boundary_closest(p)),
                    key(boundary_closest_of(&points, p)),
                    "n {n}, {p:?}"
                );
                assert_eq!(poly.contains(p), contains_of(&points, p), "n {n}, {p:?}");
            }
            assert!(poly.edge_grid.get().is_some_and(Option::is_some));
        }
        // a star: every other vertex far out, so each edge crosses many cells
        let star: Vec<Vec2> = (0..600)
            .map(|i| {
                let a = i as f64 / 600.0 * std::f64::consts::TAU;
                let r = if i % 2 == 0 { 500.0 } else { 1.0 };
                Vec2::new(r * a.cos(), r * a.sin())
            })
            .collect();
        assert!(EdgeGrid::new(&star).is_none());
        let poly = Polygon::new(star.clone());
        for p in [Vec2::new(3.0, 4.0), Vec2::new(400.0, -20.0)] {
            assert_eq!(key(poly.boundary_closest(p)), key(boundary_closest_of(&star, p)));
        }
        // no extent: every vertex the same point
        assert!(EdgeGrid::new(&vec![Vec2::new(1.0, 1.0); 300]).is_none());
    }

    /// The crossing test on a long outline's edge grid answers what the
    /// every-pair test answers: simple outlines of 256–2000 vertices, the
    /// same with two vertices swapped (a crossing nearby), with one vertex
    /// pulled across the outline (a crossing far away), and with a vertex
    /// set onto another edge (touching, which is not crossing).
    #[test]
    fn the_crossing_test_on_the_edge_grid_equals_every_pair() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
        let mut crossed = 0;
        for round in 0..40 {
            let n = rng.random_range(256..2000);
            let mut points: Vec<Vec2> = (0..n)
                .map(|i| {
                    let a = i as f64 / n as f64 * std::f64::consts::TAU;
                    let r = 150.0 + 40.0 * (5.0 * a).sin() + rng.random_range(-0.3..0.3);
                    Vec2::new(r * a.cos(), r * a.sin())
                })
                .collect();
            let k = rng.random_range(2..n - 2);
            match round % 4 {
                0 => {}
                1 => points.swap(k, k + 1),
                2 => points[k] = points[(k + n / 2) % n] * 1.02,
                _ => points[k] = (points[k - 1] + points[k + 1]) * 0.5,
            }
            let poly = Polygon::new(points);
            let every = poly.self_intersects_every_pair();
            assert_eq!(poly.self_intersects(), every, "round {round}, n {n}");
            assert!(poly.edge_grid.get().is_some_and(Option::is_some));
            crossed += every as usize;
        }
        assert!((10..=30).contains(&crossed), "{crossed} of 40 crossed");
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
