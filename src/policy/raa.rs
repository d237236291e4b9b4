//! RAA, the risk-aware A* baseline of Table I (paper §V-B, DESIGN §6):
//! plans between its goals on a 1 m grid minimising
//! `length + risk_weight × Σ P(collision)`, where the collision probability
//! of a cell comes from the position uncertainty predicted to have grown
//! along the path (obstacles inflated by the predicted r95); a pure-pursuit
//! follower tracks the path; an exact fix whenever u passes one global
//! threshold. It knows no task semantics beyond its goals: no TSUM, no
//! keep-out areas — goal points, and the reference paths' vertices as
//! waypoints.

use super::{Observation, Policy};
use crate::map::Map;
use crate::map::geometry::Vec2;
use crate::plan::Plan;
use crate::plan::legs::LegKind;
use crate::world::{Action, THROTTLE_MAX, VesselParams, wrap_2pi, wrap_pi};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Every tunable of RAA.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RaaConfig {
    /// Weight of the summed collision probability against metres.
    pub risk_weight: f64,
    /// r95 right after a fix (m): GPS σ 0.5 m → 1.22 m.
    pub u_after_fix: f64,
    /// Growth of r95 per metre travelled without a fix.
    pub u_growth_per_m: f64,
    /// The one global threshold: an exact fix whenever u exceeds it (m).
    pub fix_threshold: f64,
    /// Spacing of waypoints taken from reference paths (m).
    pub waypoint_spacing: f64,
    /// A path waypoint counts as passed within this distance (m).
    pub waypoint_radius: f64,
    pub lookahead: f64,
    pub cruise_throttle: f64,
    pub min_throttle: f64,
}

impl Default for RaaConfig {
    fn default() -> Self {
        RaaConfig {
            risk_weight: 50.0,
            u_after_fix: 1.22,
            u_growth_per_m: 0.08,
            fix_threshold: 3.0,
            waypoint_spacing: 8.0,
            waypoint_radius: 2.5,
            lookahead: 4.0,
            cruise_throttle: THROTTLE_MAX,
            min_throttle: 20.0,
        }
    }
}

/// P(a position error of radius ≥ `margin`) for an isotropic 2-D Gaussian
/// whose 95 % radius is `r95`: exp(−margin² / 2σ²), σ = r95 / √5.991.
/// 1 when there is no margin left.
pub fn collision_probability(margin: f64, r95: f64) -> f64 {
    if margin <= 0.0 {
        return 1.0;
    }
    if r95 <= 0.0 {
        return 0.0;
    }
    let sigma2 = r95 * r95 / crate::estimate::CHI2_2_95;
    (-(margin * margin) / (2.0 * sigma2)).exp()
}

/// The planning grid: free cells and their clearance.
#[derive(Clone, Debug)]
pub struct RiskGrid {
    pub w: usize,
    pub h: usize,
    /// Cell size (m).
    pub cell: f64,
    /// Clearance at each cell centre minus the hull (m); ≤ 0 is blocked.
    pub margin: Vec<f64>,
}

impl RiskGrid {
    /// The grid of a map at 1 m.
    pub fn of_map(map: &Map) -> RiskGrid {
        let e = map.extent();
        let (w, h) = (e.x.ceil().max(1.0) as usize, e.y.ceil().max(1.0) as usize);
        let hull = VesselParams::SURVEYOR.hull_radius;
        let mut margin = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                margin.push(map.clearance(Vec2::new(i as f64 + 0.5, j as f64 + 0.5)) - hull);
            }
        }
        RiskGrid {
            w,
            h,
            cell: 1.0,
            margin,
        }
    }

    fn cell_of(&self, p: Vec2) -> Option<(usize, usize)> {
        let (i, j) = ((p.x / self.cell).floor(), (p.y / self.cell).floor());
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.w && (j as usize) < self.h).then_some((i as usize, j as usize))
    }

    fn center(&self, k: usize) -> Vec2 {
        Vec2::new(
            ((k % self.w) as f64 + 0.5) * self.cell,
            ((k / self.w) as f64 + 0.5) * self.cell,
        )
    }

    /// The nearest free cell to `p` within 5 cells.
    fn snap(&self, p: Vec2) -> Option<usize> {
        let (ci, cj) = self.cell_of(p)?;
        let mut best: Option<(f64, usize)> = None;
        for dj in -5i64..=5 {
            for di in -5i64..=5 {
                let (i, j) = (ci as i64 + di, cj as i64 + dj);
                if i < 0 || j < 0 || i as usize >= self.w || j as usize >= self.h {
                    continue;
                }
                let k = j as usize * self.w + i as usize;
                if self.margin[k] > 0.0 {
                    let d = self.center(k).dist(p);
                    if best.is_none_or(|b| d < b.0) {
                        best = Some((d, k));
                    }
                }
            }
        }
        best.map(|b| b.1)
    }

    /// Risk-aware A* from `a` to `b`: minimises length + w × Σ P·step,
    /// with P from the r95 predicted at each cell (`u0` at the start,
    /// growing `growth` per metre of path, capped at `cap` — where the
    /// fix threshold puts it back). Returns cell centres, `a` first and
    /// `b` last; `None` when `b` cannot be reached.
    pub fn plan(&self, a: Vec2, b: Vec2, cfg: &RaaConfig, u0: f64) -> Option<Vec<Vec2>> {
        let (s, t) = (self.snap(a)?, self.snap(b)?);
        let n = self.w * self.h;
        let mut g = vec![f64::INFINITY; n];
        let mut len = vec![0.0f64; n];
        let mut prev = vec![usize::MAX; n];
        let mut heap = BinaryHeap::new();
        g[s] = 0.0;
        let goal = self.center(t);
        heap.push(Node {
            f: self.center(s).dist(goal),
            k: s,
        });
        const STEPS: [(i64, i64, f64); 8] = [
            (1, 0, 1.0),
            (-1, 0, 1.0),
            (0, 1, 1.0),
            (0, -1, 1.0),
            (1, 1, std::f64::consts::SQRT_2),
            (1, -1, std::f64::consts::SQRT_2),
            (-1, 1, std::f64::consts::SQRT_2),
            (-1, -1, std::f64::consts::SQRT_2),
        ];
        while let Some(Node { k, .. }) = heap.pop() {
            if k == t {
                break;
            }
            let (i, j) = ((k % self.w) as i64, (k / self.w) as i64);
            for (di, dj, step) in STEPS {
                let (ni, nj) = (i + di, j + dj);
                if ni < 0 || nj < 0 || ni as usize >= self.w || nj as usize >= self.h {
                    continue;
                }
                let q = nj as usize * self.w + ni as usize;
                if self.margin[q] <= 0.0 {
                    continue;
                }
                let d = step * self.cell;
                let l = len[k] + d;
                let u = (u0 + cfg.u_growth_per_m * l).min(cfg.fix_threshold.max(u0));
                let cost = g[k] + d + cfg.risk_weight * collision_probability(self.margin[q], u) * d;
                if cost < g[q] {
                    g[q] = cost;
                    len[q] = l;
                    prev[q] = k;
                    heap.push(Node {
                        f: cost + self.center(q).dist(goal),
                        k: q,
                    });
                }
            }
        }
        if !g[t].is_finite() {
            return None;
        }
        let mut cells = vec![t];
        while let Some(&k) = cells.last() {
            if k == s {
                break;
            }
            let p = prev[k];
            if p == usize::MAX {
                return None;
            }
            cells.push(p);
        }
        cells.reverse();
        let mut path = vec![a];
        path.extend(cells.iter().map(|&k| self.center(k)));
        path.push(b);
        Some(path)
    }

    /// The cost the planner assigns to a path (for tests and reports).
    pub fn path_cost(&self, path: &[Vec2], cfg: &RaaConfig, u0: f64) -> f64 {
        let mut l = 0.0;
        let mut cost = 0.0;
        for w in path.windows(2) {
            let d = w[0].dist(w[1]);
            l += d;
            let u = (u0 + cfg.u_growth_per_m * l).min(cfg.fix_threshold.max(u0));
            let m = self
                .cell_of(w[1])
                .map(|(i, j)| self.margin[j * self.w + i])
                .unwrap_or(0.0);
            cost += d + cfg.risk_weight * collision_probability(m, u) * d;
        }
        cost
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Node {
    f: f64,
    k: usize,
}

impl Eq for Node {}

impl Ord for Node {
    fn cmp(&self, other: &Self) -> Ordering {
        other.f.total_cmp(&self.f).then(other.k.cmp(&self.k))
    }
}

impl PartialOrd for Node {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The RAA policy.
#[derive(Clone, Debug)]
pub struct Raa {
    config: RaaConfig,
    grid: Option<RiskGrid>,
    /// Goals in order, each with the radius that counts as reached.
    waypoints: Vec<(Vec2, f64)>,
    next: usize,
    path: Vec<Vec2>,
    along: usize,
}

impl Raa {
    pub fn new(config: RaaConfig) -> Raa {
        Raa {
            config,
            grid: None,
            waypoints: Vec::new(),
            next: 0,
            path: Vec::new(),
            along: 0,
        }
    }
}

/// RAA's waypoints along `path`: its first vertex, a point every `spacing`
/// metres of arc length (interpolated), every vertex where the path turns
/// by more than 45° (a sweep's lane ends; the spacing counts again from
/// there) and its last vertex — so where they fall does not depend on how
/// densely a straight stretch happens to be sampled.
fn subsample(path: &[Vec2], spacing: f64) -> Vec<Vec2> {
    let Some(&first) = path.first() else {
        return Vec::new();
    };
    let spacing = spacing.max(0.5);
    let mut out = vec![first];
    let mut since = 0.0;
    for (i, w) in path.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let len = a.dist(b);
        let mut at = 0.0;
        while len - at >= spacing - since {
            at += spacing - since;
            since = 0.0;
            out.push(a + (b - a) * (at / len));
        }
        since += len - at;
        let turns = path.get(i + 2).is_some_and(|&c| {
            let (u, v) = (b - a, c - b);
            u.norm() > 1e-9 && v.norm() > 1e-9 && u.dot(v) < 0.7 * u.norm() * v.norm()
        });
        let is_last = i + 2 == path.len();
        if (turns || is_last) && out.last().is_some_and(|p| p.dist(b) > 1e-6) {
            out.push(b);
            since = 0.0;
        }
    }
    out
}

impl Policy for Raa {
    fn name(&self) -> &str {
        "raa"
    }

    fn reset(&mut self, plan: &Plan, map: &Map, _seed: u64) {
        self.grid = Some(RiskGrid::of_map(map));
        self.waypoints.clear();
        for leg in &plan.legs {
            match &leg.kind {
                LegKind::Goal { point, tolerance_m } => self.waypoints.push((*point, tolerance_m * 0.5)),
                LegKind::Follow { path, closed } => {
                    let mut p = path.clone();
                    if *closed && let Some(f) = path.first() {
                        p.push(*f);
                    }
                    for w in subsample(&p, self.config.waypoint_spacing) {
                        self.waypoints.push((w, self.config.waypoint_radius));
                    }
                }
                LegKind::Cover { path } => {
                    for w in subsample(path, self.config.waypoint_spacing) {
                        self.waypoints.push((w, self.config.waypoint_radius));
                    }
                }
            }
        }
        self.next = 0;
        self.path.clear();
        self.along = 0;
    }

    fn act(&mut self, obs: &Observation) -> Action {
        let c = self.config;
        let p = obs.estimate.pose.position;
        // the last waypoint is never passed: RAA closes on it and holds
        // there until the executor ends the leg. Why (session 31): once
        // past it RAA cut the throttle, short of where the executor ends a
        // goal leg, and drifted with the current until the run's time
        // limit, into the shore or the dock.
        while let Some(&(w, r)) = self.waypoints.get(self.next) {
            if self.next + 1 >= self.waypoints.len() || p.dist(w) > r {
                break;
            }
            self.next += 1;
            self.path.clear();
        }
        let Some(&(goal, _)) = self.waypoints.get(self.next) else {
            return Action::new(0.0, obs.estimate.pose.heading, false);
        };
        if self.path.is_empty() {
            let u0 = obs.u.max(c.u_after_fix);
            self.path = self
                .grid
                .as_ref()
                .and_then(|g| g.plan(p, goal, &c, u0))
                .unwrap_or_else(|| vec![p, goal]);
            self.along = 0;
        }
        // pure pursuit: the first path point `lookahead` beyond the nearest
        let near = (self.along..self.path.len())
            .min_by(|&a, &b| self.path[a].dist(p).total_cmp(&self.path[b].dist(p)))
            .unwrap_or(self.along);
        self.along = near;
        let target = self.path[near..]
            .iter()
            .find(|q| q.dist(p) >= c.lookahead)
            .copied()
            .unwrap_or(goal);
        let d = target - p;
        let heading = wrap_2pi(d.y.atan2(d.x));
        let err = wrap_pi(heading - obs.estimate.pose.heading).abs();
        let mut throttle = c.cruise_throttle - (c.cruise_throttle - c.min_throttle) * (err / 1.2).min(1.0);
        let dg = p.dist(goal);
        if self.next + 1 == self.waypoints.len() && dg < 6.0 {
            throttle = throttle.min(c.min_throttle + (c.cruise_throttle - c.min_throttle) * dg / 6.0);
        }
        Action::new(throttle, heading, obs.u > c.fix_threshold)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open_grid(w: usize, h: usize) -> RiskGrid {
        RiskGrid {
            w,
            h,
            cell: 1.0,
            margin: vec![100.0; w * h],
        }
    }

    /// Regression (session 18): waypoints were the path's vertices once 8 m
    /// had accumulated, so a straight stretch sampled sparsely (the
    /// shoreline along the dock, after the offset stopped doubling back)
    /// left RAA a 9.5 m gap that its A* bowed out of the corridor on.
    #[test]
    fn waypoints_fall_every_spacing_along_the_path_and_at_its_turns() {
        let v = |x: f64, y: f64| Vec2::new(x, y);
        let dense: Vec<Vec2> = (0..=20).map(|i| v(i as f64, 0.0)).collect();
        let sparse = vec![v(0.0, 0.0), v(20.0, 0.0)];
        let want = vec![v(0.0, 0.0), v(8.0, 0.0), v(16.0, 0.0), v(20.0, 0.0)];
        for path in [&dense, &sparse] {
            let got = subsample(path, 8.0);
            assert_eq!(got.len(), want.len(), "{got:?}");
            for (g, w) in got.iter().zip(&want) {
                assert!(g.dist(*w) < 1e-9, "{got:?}");
            }
        }
        // a lane end is a waypoint, and the spacing counts again from it
        let l = subsample(&[v(0.0, 0.0), v(10.0, 0.0), v(10.0, 10.0)], 8.0);
        let want = [v(0.0, 0.0), v(8.0, 0.0), v(10.0, 0.0), v(10.0, 8.0), v(10.0, 10.0)];
        assert_eq!(l.len(), want.len(), "{l:?}");
        for (g, w) in l.iter().zip(&want) {
            assert!(g.dist(*w) < 1e-9, "{l:?}");
        }
        assert!(subsample(&[], 8.0).is_empty());
        assert_eq!(subsample(&[v(1.0, 2.0)], 8.0), vec![v(1.0, 2.0)]);
    }

    /// Regression (session 31): past its last waypoint RAA cut the
    /// throttle, short of where the executor ends a goal leg, and drifted
    /// with the current into the shore until the run's time limit.
    #[test]
    fn raa_closes_on_its_last_waypoint_instead_of_stopping_within_its_radius() {
        // the estimate at (50, 50) heading east; the last goal 0.6 m east,
        // inside its 0.75 m radius; an earlier one at 0.5 m is passed
        let goal = Vec2::new(50.6, 50.0);
        let mut raa = Raa::new(RaaConfig::default());
        raa.grid = Some(open_grid(112, 112));
        raa.waypoints = vec![(Vec2::new(50.0, 50.5), 0.75), (goal, 0.75)];
        let a = raa.act(&Observation::test_at_50_50(goal, 1.0, 15.0, 15.0));
        assert_eq!(raa.next, 1, "the earlier waypoint is passed, the last is not");
        assert!(a.throttle > 0.0, "it keeps closing on the goal: {a:?}");
        assert!(wrap_pi(a.heading).abs() < 0.2, "steering for the goal, east: {a:?}");
        // still so on the next decision: it holds the point
        let again = raa.act(&Observation::test_at_50_50(goal, 1.0, 15.0, 15.0));
        assert_eq!(raa.next, 1);
        assert!(again.throttle > 0.0);
    }

    #[test]
    fn collision_probability_is_monotone_in_uncertainty_and_margin() {
        let mut last = 0.0;
        for k in 1..40 {
            let p = collision_probability(2.0, k as f64 * 0.25);
            assert!(p >= last, "P must grow with r95");
            last = p;
        }
        assert!(collision_probability(2.0, 1.0) > collision_probability(3.0, 1.0));
        assert_eq!(collision_probability(0.0, 1.0), 1.0);
        // at margin = r95 the probability is 5 % by definition of r95
        assert!((collision_probability(1.7, 1.7) - 0.05).abs() < 1e-3);
    }

    #[test]
    fn without_risk_the_path_is_the_shortest_8_connected_one() {
        let g = open_grid(10, 10);
        let cfg = RaaConfig {
            risk_weight: 0.0,
            ..RaaConfig::default()
        };
        let path = g.plan(Vec2::new(0.5, 0.5), Vec2::new(7.5, 3.5), &cfg, 1.0).unwrap();
        // octile distance: 3 diagonals + 4 straight = 3√2 + 4
        let len: f64 = path.windows(2).map(|w| w[0].dist(w[1])).sum();
        assert!((len - (3.0 * std::f64::consts::SQRT_2 + 4.0)).abs() < 1e-9, "{len}");
    }

    #[test]
    fn a_wall_is_passed_through_its_gap_and_risk_pushes_the_path_off_the_obstacle() {
        // a wall at x = 5 with a gap at y = 8, on a 12 x 12 grid
        let mut g = open_grid(12, 12);
        for j in 0..12 {
            if j != 8 {
                g.margin[j * 12 + 5] = -1.0;
            }
        }
        let cfg = RaaConfig {
            risk_weight: 0.0,
            ..RaaConfig::default()
        };
        let path = g.plan(Vec2::new(1.5, 1.5), Vec2::new(10.5, 1.5), &cfg, 1.0).unwrap();
        assert!(
            path.iter()
                .any(|p| (p.x - 5.5).abs() < 1e-9 && (p.y - 8.5).abs() < 1e-9)
        );
        // clearance falls off near a second obstacle at y = 0; with risk the
        // planner keeps further from it than without
        let mut g2 = open_grid(20, 10);
        for i in 0..20 {
            for j in 0..10 {
                g2.margin[j * 20 + i] = j as f64 * 1.0 - 0.5;
            }
        }
        let risky = RaaConfig {
            risk_weight: 50.0,
            ..RaaConfig::default()
        };
        let a = Vec2::new(0.5, 1.5);
        let b = Vec2::new(19.5, 1.5);
        let safe = g2.plan(a, b, &risky, 2.5).unwrap();
        let direct = g2.plan(a, b, &cfg, 2.5).unwrap();
        let max_y = |p: &[Vec2]| p.iter().map(|q| q.y).fold(0.0, f64::max);
        assert!(max_y(&safe) > max_y(&direct), "risk moves the path away from the edge");
        assert!(g2.path_cost(&safe, &risky, 2.5) <= g2.path_cost(&direct, &risky, 2.5) + 1e-6);
        // higher uncertainty: higher cost of the same path
        assert!(g2.path_cost(&direct, &risky, 3.0) > g2.path_cost(&direct, &risky, 1.0));
    }
}
