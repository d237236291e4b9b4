//! The one observation builder, shared by training, evaluation and
//! execution (DESIGN §6, paper §V). It sees only what the vehicle knows —
//! the estimator's belief and the plan — never the true state.
//!
//! Leg tracking: each leg of the plan becomes one route (its A* approach,
//! then its goal point or reference path). Progress is the arc length of
//! the estimate's projection on the route, searched only a little behind
//! and ahead of the last progress so a looping path is followed in order.
//! The goal the policy steers for is the point [`LOOKAHEAD_M`] ahead of the
//! projection (the goal point itself on a goal leg's last stretch).
//!
//! The numeric state (paper: s_num = [x̂, ŷ, ψ̂, v̂, ω̂, d_goal, θ_goal, u,
//! U^τ]) is normalised for the networks: positions by the map's extent
//! (0..1), the heading as (cos ψ̂, sin ψ̂), the speed by 2 m/s, the yaw rate
//! by 0.5 rad/s, distances by 20 m (capped at 5), the goal bearing relative
//! to ψ̂ as (cos, sin), u and U^τ by U_MAX (15 m, capped at 2), and for the
//! guided variant also the margin u/U^τ (capped at 4). The TSUM
//! crop is [`CROP_N`]² samples every [`CROP_STEP_M`] around (x̂, ŷ), in the
//! world frame (row 0 to the north), normalised like U^τ.

use crate::estimate::Estimate;
use crate::map::geometry::{Vec2, segment_closest};
use crate::plan::Plan;
use crate::plan::legs::{Leg, LegKind};
use crate::tsum::{TsumGrid, U_MAX_M};
use crate::world::wrap_pi;
use serde::Serialize;

/// How far ahead of the projection the steering goal lies (m).
pub const LOOKAHEAD_M: f64 = 3.0;
/// Width of the local TSUM crop (samples per side).
pub const CROP_N: usize = 5;
/// Spacing of the crop's samples (m).
pub const CROP_STEP_M: f64 = 4.0;
/// How far behind / ahead of the last progress the projection may land (m).
/// Ahead: what one decision can cover (2 m/s for 1 s, and an estimate that
/// a fix moves by a few metres), so progress follows the route in order.
/// It was 20 m until session 16: on a sweep, whose lanes lie 5 m apart
/// (inside [`ADVANCE_RADIUS_M`]), the projection then jumped to a later
/// lane or across a dock to a later run whenever that lane came closer
/// than the current one, so a sweep leg ended with part of its area never
/// visited and the skipped route length paid as progress. "Start at the
/// dock, then explore the area around the dock" ended after 36 s with
/// 54 % covered for every policy, calm water included (89 s and 100 %
/// with 6 m).
const SEARCH_BACK_M: f64 = 5.0;
const SEARCH_AHEAD_M: f64 = 6.0;
/// A goal leg is done when the estimate is within this fraction of the
/// goal's tolerance (0.45 m of a 1.5 m goal). The estimate is off by up to
/// u, and even just after a fix (σ 0.5 m, r95 ≈ 1.2 m) the truth lies more
/// than 0.75 m from the estimate about a third of the time, so an estimate
/// that has only just crossed the middle of the tolerance (0.5, the value
/// until session 10) leaves a near miss: G-SAC's misses were estimates
/// within 0.75 m with the truth 1.6 m away. Chosen on the validation
/// episodes (`guidec eval --seed 1000 --trials 30`, aims 0.5 / 0.4 / 0.3 /
/// 0.2): 0.3 raised every method's TCR, most G-SAC's (91.5 → 94.7 %), for a
/// few reward units of extra time; 0.2 cost more reward (circling for the
/// smaller disc) for less gain. docs/experiments.md has the figures.
pub const GOAL_AIM: f64 = 0.3;
/// A closed path's route runs this far past its start again (m).
pub const CLOSED_OVERLAP_M: f64 = 4.0;
/// A path leg is done when its progress is this close to its end (m).
pub const PATH_END_SLACK_M: f64 = 2.0;
/// Progress advances only while the position is this close to the route
/// (m): the 3.5 m corridor plus slack. Farther away (pushed off by the
/// shield, or starting away from the route) the vehicle is steered back to
/// where it left, so no stretch of a path or sweep is skipped.
pub const ADVANCE_RADIUS_M: f64 = 5.0;

/// What each method may see (DESIGN §6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObsVariant {
    /// G-SAC, G-PPO: s̃ = [s, u, U^τ, u/U^τ] and the TSUM crop.
    Guided,
    /// SAC-P: s and u, no TSUM.
    WithUncertainty,
    /// SAC and the other baselines: the original state s only.
    StateOnly,
}

impl ObsVariant {
    /// Length of the feature vector.
    pub fn len(self) -> usize {
        match self {
            ObsVariant::Guided => STATE_LEN + 3 + CROP_N * CROP_N,
            ObsVariant::WithUncertainty => STATE_LEN + 1,
            ObsVariant::StateOnly => STATE_LEN,
        }
    }

    /// Never empty (kept for clippy's len-without-is-empty).
    pub fn is_empty(self) -> bool {
        false
    }
}

/// Features of the original state s: x, y, cos ψ, sin ψ, v, ω, d_goal,
/// cos θ_goal, sin θ_goal, leg progress fraction, goal-leg flag.
pub const STATE_LEN: usize = 11;

/// One leg as a route to follow.
#[derive(Clone, Debug)]
struct Route {
    points: Vec<Vec2>,
    /// Cumulative arc length at each point.
    cum: Vec<f64>,
    /// Goal legs end at a point with a tolerance; path legs at the end.
    goal: Option<(Vec2, f64)>,
}

impl Route {
    fn new(points: Vec<Vec2>, goal: Option<(Vec2, f64)>) -> Route {
        let mut pts: Vec<Vec2> = Vec::with_capacity(points.len());
        for p in points {
            if p.is_finite() && pts.last().is_none_or(|q: &Vec2| q.dist(p) > 1e-6) {
                pts.push(p);
            }
        }
        let mut cum = Vec::with_capacity(pts.len());
        let mut s = 0.0;
        for (i, p) in pts.iter().enumerate() {
            if i > 0 {
                s += pts[i - 1].dist(*p);
            }
            cum.push(s);
        }
        Route { points: pts, cum, goal }
    }

    /// The route of one leg: its approach, then the goal or the path (a
    /// closed path run a little past its start again, so the whole path is
    /// covered before the leg ends).
    fn of_leg(leg: &Leg) -> Route {
        let mut pts = leg.route_points();
        match &leg.kind {
            LegKind::Goal { point, tolerance_m } => Route::new(pts, Some((*point, *tolerance_m))),
            LegKind::Follow { path, closed: true } => {
                let mut overlap = 0.0;
                let mut last = path.first().copied();
                for q in path.iter().skip(1) {
                    pts.push(*q);
                    overlap += last.map_or(0.0, |l| l.dist(*q));
                    last = Some(*q);
                    if overlap >= CLOSED_OVERLAP_M {
                        break;
                    }
                }
                Route::new(pts, None)
            }
            LegKind::Follow { .. } | LegKind::Cover { .. } => Route::new(pts, None),
        }
    }

    fn length(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    /// The segment (its end point's index) holding arc length `s`, and `s`
    /// clamped to the route; `None` on a route of fewer than two points.
    fn segment_at(&self, s: f64) -> Option<(usize, f64)> {
        let n = self.points.len();
        (n >= 2).then(|| {
            let s = s.clamp(0.0, self.length());
            (self.cum.partition_point(|c| *c <= s).clamp(1, n - 1), s)
        })
    }

    /// The point at arc length `s` (clamped).
    fn at(&self, s: f64) -> Vec2 {
        let Some((i, s)) = self.segment_at(s) else {
            return self.points.first().copied().unwrap_or_default();
        };
        let (a, b) = (self.points[i - 1], self.points[i]);
        let seg = self.cum[i] - self.cum[i - 1];
        let f = if seg > 0.0 { (s - self.cum[i - 1]) / seg } else { 0.0 };
        a + (b - a) * f
    }

    /// The direction of the segment at arc length `s` (clamped); zero on a
    /// route of fewer than two points.
    fn direction_at(&self, s: f64) -> Vec2 {
        self.segment_at(s)
            .map_or_else(Vec2::default, |(i, _)| self.points[i] - self.points[i - 1])
    }

    /// Arc length of the closest point to `p` with arc length in [lo, hi],
    /// and the distance from `p` to that point.
    fn project_dist(&self, p: Vec2, lo: f64, hi: f64) -> (f64, f64) {
        let n = self.points.len();
        if n < 2 {
            return (0.0, self.points.first().map_or(f64::INFINITY, |q| q.dist(p)));
        }
        let mut best = (f64::INFINITY, lo.clamp(0.0, self.length()));
        for i in 1..n {
            if self.cum[i] < lo || self.cum[i - 1] > hi {
                continue;
            }
            let (a, b) = (self.points[i - 1], self.points[i]);
            let (d, q) = segment_closest(p, a, b);
            if d < best.0 {
                let s = (self.cum[i - 1] + a.dist(q)).clamp(lo, hi);
                best = (d, s);
            }
        }
        (best.1, best.0)
    }
}

/// Where the vehicle is in the plan.
#[derive(Clone, Debug)]
pub struct LegTracker {
    routes: Vec<Route>,
    current: usize,
    progress: f64,
    /// A goal leg is done within `aim` × its tolerance.
    aim: f64,
}

impl LegTracker {
    /// Routes for every leg of `plan`; the first leg's approach (empty in
    /// plans) starts wherever the vehicle is.
    pub fn new(plan: &Plan) -> LegTracker {
        let routes = plan.legs.iter().map(Route::of_leg).collect();
        LegTracker {
            routes,
            current: 0,
            progress: 0.0,
            aim: GOAL_AIM,
        }
    }

    /// A tracker whose goal legs are done within `aim` × their tolerance:
    /// the reward follows the true position with `aim` = 1, the task
    /// criterion itself, while the policy's tracker aims for the middle.
    pub fn with_aim(plan: &Plan, aim: f64) -> LegTracker {
        LegTracker {
            aim: aim.clamp(0.05, 1.0),
            ..LegTracker::new(plan)
        }
    }

    /// Replaces the first leg's route by `leg`'s (the same objective begun
    /// where the run starts, [`crate::plan::legs::begin_near`]).
    pub fn replace_first(&mut self, leg: &Leg) {
        if let Some(r) = self.routes.first_mut() {
            *r = Route::of_leg(leg);
        }
        self.progress = 0.0;
    }

    /// Puts `points` (a route from where the run starts) before the first
    /// leg's route, when the plan's first leg has no approach of its own.
    pub fn prepend_approach(&mut self, points: &[Vec2]) {
        if let Some(r) = self.routes.first_mut() {
            let mut pts = points.to_vec();
            pts.extend(r.points.iter().copied());
            *r = Route::new(pts, r.goal);
        }
        self.progress = 0.0;
    }

    /// Index of the leg being worked on (= number of legs when done).
    pub fn current(&self) -> usize {
        self.current
    }

    /// Number of legs.
    pub fn len(&self) -> usize {
        self.routes.len()
    }

    /// Whether the plan has no legs.
    pub fn is_empty(&self) -> bool {
        self.routes.is_empty()
    }

    /// Every leg done.
    pub fn done(&self) -> bool {
        self.current >= self.routes.len()
    }

    /// Fraction of the current leg's route covered.
    pub fn fraction(&self) -> f64 {
        match self.routes.get(self.current) {
            Some(r) if r.length() > 0.0 => (self.progress / r.length()).clamp(0.0, 1.0),
            _ => 0.0,
        }
    }

    /// Whether the current leg ends at a goal point.
    pub fn on_goal_leg(&self) -> bool {
        self.current_goal().is_some()
    }

    /// The current leg's goal point and tolerance (m); `None` off a goal
    /// leg and when done.
    pub fn current_goal(&self) -> Option<(Vec2, f64)> {
        self.routes.get(self.current).and_then(|r| r.goal)
    }

    /// A goal leg is done within this fraction of its tolerance.
    pub fn aim(&self) -> f64 {
        self.aim
    }

    /// Advances progress to the estimate `p`; returns the legs completed by
    /// this update (in order). A goal leg completes when `p` is within its
    /// tolerance of the goal, a path leg when its progress reaches the end.
    pub fn update(&mut self, p: Vec2) -> Vec<usize> {
        let mut done = Vec::new();
        while !self.done() && self.advance(p) {
            done.push(self.current);
            self.enter(self.current + 1, p);
        }
        done
    }

    /// Advances progress on the current leg to `p` and says whether `p`
    /// completes it (within `aim` × the tolerance of a goal, at the end of
    /// a path); never moves on to the next leg. `false` when done.
    pub fn advance(&mut self, p: Vec2) -> bool {
        let Some(r) = self.routes.get(self.current) else {
            return false;
        };
        let (s, d) = r.project_dist(p, self.progress - SEARCH_BACK_M, self.progress + SEARCH_AHEAD_M);
        if d <= ADVANCE_RADIUS_M {
            self.progress = self.progress.max(s);
        }
        match r.goal {
            Some((g, tol)) => p.dist(g) <= tol * self.aim,
            None => r.points.len() < 2 || self.progress >= r.length() - PATH_END_SLACK_M,
        }
    }

    /// Moves on to leg `leg` (every leg done when `leg` ≥ the number of
    /// legs), its progress starting from where `p` lies near its start.
    pub fn enter(&mut self, leg: usize, p: Vec2) {
        self.current = leg.min(self.routes.len());
        self.progress = 0.0;
        if let Some(next) = self.routes.get(self.current) {
            let (s, d) = next.project_dist(p, 0.0, SEARCH_AHEAD_M);
            self.progress = if d <= ADVANCE_RADIUS_M { s } else { 0.0 };
        }
    }

    /// Route length covered on the current leg (m): the reward's progress
    /// measure.
    pub fn progress(&self) -> f64 {
        if self.done() { 0.0 } else { self.progress }
    }

    /// The point to steer for: [`LOOKAHEAD_M`] ahead on the current route,
    /// the goal itself near a goal leg's end; the last leg's end when done.
    pub fn goal(&self) -> Option<Vec2> {
        let r = self.routes.get(self.current).or_else(|| self.routes.last())?;
        if self.done() {
            return Some(r.at(r.length()));
        }
        Some(r.at(self.progress + LOOKAHEAD_M))
    }

    /// How far `p` is from the current leg's route where it is being
    /// followed (m), and the route's direction there, on a path or sweep
    /// leg; `None` on a goal leg or when done. The reward's corridor terms.
    pub fn cross_track(&self, p: Vec2) -> Option<(f64, Vec2)> {
        let r = self.routes.get(self.current)?;
        if r.goal.is_some() || r.points.len() < 2 {
            return None;
        }
        let (s, d) = r.project_dist(p, self.progress - SEARCH_BACK_M, self.progress + SEARCH_AHEAD_M);
        Some((d, r.direction_at(s)))
    }

    /// Remaining route length of the current leg (m).
    pub fn remaining(&self) -> f64 {
        self.routes
            .get(self.current)
            .map(|r| (r.length() - self.progress).max(0.0))
            .unwrap_or(0.0)
    }
}

/// What the policy sees at one decision.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Observation {
    /// The estimator's belief.
    pub estimate: Estimate,
    /// u(s_t): the estimate's r95 (m).
    pub u: f64,
    /// U^τ(x̂): the TSUM at the estimate (m).
    pub u_tau: f64,
    /// The point to steer for.
    pub goal: Vec2,
    /// Distance to it (m).
    pub d_goal: f64,
    /// Its bearing relative to the estimated heading (rad, (−π, π]).
    pub theta_goal: f64,
    /// Current leg and how far along it (0..1).
    pub leg: usize,
    pub leg_fraction: f64,
    /// Whether the current leg ends at a goal point.
    pub goal_leg: bool,
    /// The TSUM crop around the estimate (m), row-major, row 0 to the
    /// north, in the world frame.
    pub crop: Vec<f32>,
    /// Map extent (m), for normalisation.
    pub extent: Vec2,
}

impl Observation {
    /// The smallest U^τ (m) at x̂ and ahead of it: the TSUM crop sampled
    /// (bilinearly) every crop step along the bearing to the steering goal, for
    /// `steps` steps. What the tracker's fix rule and the GUIDEd methods'
    /// fix floor compare u with.
    pub fn nearby_tolerance(&self, steps: usize) -> f64 {
        let mut m = self.u_tau;
        if self.crop.len() != CROP_N * CROP_N {
            return m;
        }
        let here = self.estimate.pose.position;
        let (dx, dy) = (self.goal.x - here.x, self.goal.y - here.y);
        let len = (dx * dx + dy * dy).sqrt();
        if !len.is_finite() || len <= 1e-6 {
            return m;
        }
        let c = (CROP_N / 2) as f64;
        let at = |r: usize, k: usize| self.crop[r * CROP_N + k] as f64;
        for s in 1..=steps {
            let d = s as f64 * CROP_STEP_M;
            // crop coordinates: column east, row south of the centre
            let col = (c + d * dx / len / CROP_STEP_M).clamp(0.0, (CROP_N - 1) as f64);
            let row = (c - d * dy / len / CROP_STEP_M).clamp(0.0, (CROP_N - 1) as f64);
            let (r0, k0) = (row.floor() as usize, col.floor() as usize);
            let (r1, k1) = ((r0 + 1).min(CROP_N - 1), (k0 + 1).min(CROP_N - 1));
            let (fr, fk) = (row - r0 as f64, col - k0 as f64);
            let v = (1.0 - fr) * ((1.0 - fk) * at(r0, k0) + fk * at(r0, k1))
                + fr * ((1.0 - fk) * at(r1, k0) + fk * at(r1, k1));
            if v.is_finite() && v > 0.0 {
                m = m.min(v);
            }
        }
        m
    }

    /// The feature vector a network of `variant` consumes.
    pub fn features(&self, variant: ObsVariant) -> Vec<f32> {
        let e = &self.estimate;
        let norm_u = |v: f64| (v / U_MAX_M).clamp(0.0, 2.0) as f32;
        let mut f = Vec::with_capacity(variant.len());
        f.extend([
            (e.pose.position.x / self.extent.x.max(1.0)) as f32,
            (e.pose.position.y / self.extent.y.max(1.0)) as f32,
            e.pose.heading.cos() as f32,
            e.pose.heading.sin() as f32,
            (e.speed / 2.0) as f32,
            (e.yaw_rate / 0.5) as f32,
            (self.d_goal / 20.0).min(5.0) as f32,
            self.theta_goal.cos() as f32,
            self.theta_goal.sin() as f32,
            self.leg_fraction as f32,
            if self.goal_leg { 1.0 } else { 0.0 },
        ]);
        match variant {
            ObsVariant::Guided => {
                f.push(norm_u(self.u));
                f.push(norm_u(self.u_tau));
                // the margin u / U^τ: how much of the tolerated uncertainty
                // is used (≥ 1: more than the task tolerates here)
                f.push((self.u / self.u_tau.max(0.1)).clamp(0.0, 4.0) as f32);
                f.extend(self.crop.iter().map(|v| (*v as f64 / U_MAX_M).clamp(0.0, 2.0) as f32));
            }
            ObsVariant::WithUncertainty => f.push(norm_u(self.u)),
            ObsVariant::StateOnly => {}
        }
        for v in f.iter_mut() {
            if !v.is_finite() {
                *v = 0.0;
            }
        }
        f
    }
}

#[cfg(test)]
impl Observation {
    /// A test observation: the estimate at (50, 50) heading east with r95
    /// `u`, steering for `goal`, U^τ `base` m at the estimate and across the
    /// 5 × 5 crop but for the sample one crop step (4 m) east, `ahead` m.
    pub(crate) fn test_at_50_50(goal: Vec2, u: f64, base: f32, ahead: f32) -> Observation {
        let mut crop = vec![base; CROP_N * CROP_N];
        crop[(CROP_N / 2) * CROP_N + CROP_N / 2 + 1] = ahead; // the centre row, one column east
        let here = Vec2::new(50.0, 50.0);
        Observation {
            estimate: Estimate {
                pose: crate::world::Pose {
                    position: here,
                    heading: 0.0,
                },
                speed: 1.0,
                yaw_rate: 0.0,
                r95: u,
            },
            u,
            u_tau: base as f64,
            goal,
            d_goal: goal.dist(here),
            theta_goal: 0.0,
            leg: 0,
            leg_fraction: 0.0,
            goal_leg: false,
            crop,
            extent: Vec2::new(112.0, 112.0),
        }
    }
}

/// Builds observations for one run of a plan.
#[derive(Clone, Debug)]
pub struct ObservationBuilder {
    tracker: LegTracker,
    tsum: TsumGrid,
    extent: Vec2,
}

impl ObservationBuilder {
    /// A builder for `plan`, whose map has extent `extent` (m).
    pub fn new(plan: &Plan, extent: Vec2) -> ObservationBuilder {
        ObservationBuilder::with_aim(plan, extent, GOAL_AIM)
    }

    /// A builder whose goal legs end within `aim` × their tolerance (see
    /// [`GOAL_AIM`]).
    pub fn with_aim(plan: &Plan, extent: Vec2, aim: f64) -> ObservationBuilder {
        ObservationBuilder {
            tracker: LegTracker::with_aim(plan, aim),
            tsum: plan.tsum.clone(),
            extent,
        }
    }

    /// See [`LegTracker::replace_first`].
    pub fn replace_first(&mut self, leg: &Leg) {
        self.tracker.replace_first(leg);
    }

    /// See [`LegTracker::prepend_approach`].
    pub fn prepend_approach(&mut self, points: &[Vec2]) {
        self.tracker.prepend_approach(points);
    }

    /// The leg tracker.
    pub fn tracker(&self) -> &LegTracker {
        &self.tracker
    }

    /// Updates leg progress from `estimate` and returns the legs it
    /// completed, with the observation.
    pub fn observe(&mut self, estimate: &Estimate) -> (Vec<usize>, Observation) {
        let p = estimate.pose.position;
        let completed = self.tracker.update(p);
        let goal = self.tracker.goal().unwrap_or(p);
        let d = goal - p;
        let theta = if d.norm() > 1e-9 {
            wrap_pi(d.y.atan2(d.x) - estimate.pose.heading)
        } else {
            0.0
        };
        let obs = Observation {
            estimate: *estimate,
            u: estimate.r95,
            u_tau: self.tsum.at(p),
            goal,
            d_goal: d.norm(),
            theta_goal: theta,
            leg: self.tracker.current(),
            leg_fraction: self.tracker.fraction(),
            goal_leg: self.tracker.on_goal_leg(),
            crop: self.tsum.crop(p, CROP_N, CROP_STEP_M),
            extent: self.extent,
        };
        (completed, obs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tracker on one path leg through `points`.
    fn on(points: &[(f64, f64)]) -> LegTracker {
        LegTracker {
            routes: vec![Route::new(points.iter().map(|&(x, y)| Vec2::new(x, y)).collect(), None)],
            current: 0,
            progress: 0.0,
            aim: GOAL_AIM,
        }
    }

    /// Regression (session 16): a sweep's progress jumped to the next lane,
    /// 5 m away, as soon as the vehicle came closer to it than to its own,
    /// so lanes were skipped and the leg ended with its area not covered.
    #[test]
    fn a_sweep_is_followed_lane_by_lane_not_across() {
        // lanes 8 m long, 3 m apart: the next lane's start is 19 m of
        // route ahead of this lane's start
        let lanes = [(0.0, 0.0), (8.0, 0.0), (8.0, 3.0), (0.0, 3.0), (0.0, 6.0), (8.0, 6.0)];
        let mut t = on(&lanes);
        // 2 m off the first lane toward the second, inside the corridor
        assert!(!t.advance(Vec2::new(0.5, 2.0)));
        assert!(t.progress() < 1.0, "still at the first lane's start: {}", t.progress());
        // along the first lane: progress follows it
        for x in 1..=7 {
            t.advance(Vec2::new(x as f64, 1.0));
        }
        assert!((t.progress() - 7.0).abs() < 0.5, "{}", t.progress());
        // the turn and the second lane in order, never the third
        for p in [(8.5, 1.5), (7.5, 3.0), (5.0, 3.5), (2.0, 3.5), (0.5, 4.5)] {
            let before = t.progress();
            t.advance(Vec2::new(p.0, p.1));
            assert!(
                t.progress() - before <= SEARCH_AHEAD_M,
                "jumped from {before} to {}",
                t.progress()
            );
            assert!(t.progress() <= 21.0, "{p:?}: onto the third lane at {}", t.progress());
        }
        assert!(!t.advance(Vec2::new(1.0, 5.5)), "the third lane is still to do");
    }

    /// Progress keeps up with a vehicle at full speed whose estimate a fix
    /// moves 3 m ahead, and the leg ends at the route's end.
    #[test]
    fn progress_keeps_up_with_full_speed_and_a_fix_jump() {
        let mut t = on(&[(0.0, 0.0), (40.0, 0.0)]);
        let mut x = 0.0;
        let mut ended = false;
        for k in 0..20 {
            x += 2.5;
            let jump = if k == 5 { 3.0 } else { 0.0 };
            ended = t.advance(Vec2::new(x + jump, 1.0));
            assert!(
                (t.progress() - (x + jump).min(40.0)).abs() <= 1.0,
                "at {x}: {}",
                t.progress()
            );
            if ended {
                break;
            }
        }
        assert!(ended && x >= 38.0 - 2.5, "ended at x = {x}");
    }
}
