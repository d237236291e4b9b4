//! The task-completion evaluator: judges a true trajectory against every
//! objective and constraint of a mission by the paper's criteria (Table I
//! caption): goals within their tolerance (1.5 m by default); paths to
//! follow (circles around landmarks, the shoreline) kept within a 3.5 m
//! corridor and covered; areas to explore covered to 3.5 m; things to avoid
//! kept at their distance (3 m by default). A path is judged against the
//! reference the plan follows (its leg path, which detours around a dock or
//! a keep-out area the geometric path crosses), so a boat that follows its
//! plan exactly meets the criterion. Each verdict carries the IR
//! span, so the monitor and the evaluation can cite the mission text, and,
//! when missed, where and when it failed. TCR is the fraction of criteria
//! met.

use crate::map::Map;
use crate::map::geometry::{Vec2, nearest_index, segment_closest_point};
use crate::mission::ir::{CORRIDOR_HALF_WIDTH_M, ConstraintKind, GOAL_TOLERANCE_M, Mission, ObjectiveKind};
use crate::source::Span;
use serde::Serialize;

/// Fraction of a path or area that must be covered.
pub const COVERAGE_REQUIRED: f64 = 0.9;
/// Tolerance on speed limits (measurement noise of a 1 s finite difference).
pub const SPEED_TOLERANCE: f64 = 1.05;
/// Grid step for area coverage (m).
const COVER_CELL_M: f64 = 2.0;

/// One sample of the true trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Sample {
    /// Seconds since the start of the run.
    pub t: f64,
    /// True position (ENU metres).
    pub pos: Vec2,
    /// Speed over ground (m/s).
    pub speed: f64,
    /// Whether an exact fix was taken at this step.
    pub fix: bool,
    /// The objective the executor was carrying out during this step (the
    /// objective of its current leg), when known: a path objective is
    /// judged from the first sample of its own leg, see [`evaluate`].
    /// `None` for a trajectory without that record (and after the last
    /// leg).
    pub objective: Option<usize>,
}

/// The verdict on one objective or constraint.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Verdict {
    /// "objective" or "constraint", and its index in the mission.
    pub role: &'static str,
    /// Index of the objective or constraint in the mission.
    pub index: usize,
    /// The IR element's kind ("visit", "avoid", ...).
    pub kind: String,
    /// Span of the mission text it came from.
    pub span: Span,
    /// Whether the criterion was met.
    pub met: bool,
    /// What was measured, in words.
    pub detail: String,
    /// Where it was decided: the completion point, or the first violation /
    /// the closest miss.
    pub at: Option<(f64, Vec2)>,
}

/// All verdicts of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Completion {
    /// Objectives first (in order), then constraints.
    pub verdicts: Vec<Verdict>,
    /// Task completion rate: the fraction of criteria met.
    pub tcr: f64,
    /// Every criterion met.
    pub success: bool,
}

fn kind_name<T: Serialize>(k: &T) -> String {
    serde_json::to_value(k)
        .ok()
        .and_then(|v| v.get("type").and_then(|t| t.as_str()).map(str::to_string))
        .unwrap_or_default()
}

fn fmt(v: f64) -> String {
    format!("{v:.1}")
}

/// How far (rad) the track's direction may be from the path's for the run
/// to have joined the path (see [`follow`]).
pub const JOIN_HEADING_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// The least displacement (m) between two samples that gives the track a
/// direction: below it the boat is holding or turning on the spot.
const JOIN_MIN_STEP_M: f64 = 0.1;

/// Whether a track that moved by `step` goes along a path whose direction
/// there is `dir`: within [`JOIN_HEADING_RAD`] of it, or of its reverse
/// when `either_way`. The one test of joining a path, for the judge
/// ([`follow`]) and the reward's corridor charge (`exec`).
pub fn moving_along(step: Vec2, dir: Vec2, either_way: bool) -> bool {
    let (ls, ld) = (step.norm(), dir.norm());
    if ls < JOIN_MIN_STEP_M || ld < 1e-9 {
        return false;
    }
    let c = step.dot(dir) / (ls * ld);
    let cos_min = JOIN_HEADING_RAD.cos();
    if either_way { c.abs() >= cos_min } else { c >= cos_min }
}

/// What [`follow`] measures of each sample against one path, kept so
/// that judging a trajectory again after it grew measures only the new
/// samples: the nearest segment of the closed polyline (finer than the
/// samples: distance and direction), and the path's samples the sample
/// covers (those within the corridor's half-width, in order, then the
/// nearest one). Each is what the plain computation gives; the memo only
/// saves computing it twice.
#[derive(Clone, Debug, Default)]
struct PathMemo {
    near: Vec<Option<(f64, Vec2)>>,
    reach: Vec<Option<Vec<u32>>>,
}

impl PathMemo {
    fn grow(&mut self, n: usize) {
        if self.near.len() < n {
            self.near.resize(n, None);
            self.reach.resize(n, None);
        }
    }

    fn near(&mut self, i: usize, p: Vec2, path: &[Vec2]) -> (f64, Vec2) {
        let nearest = || {
            let n = path.len();
            let (d, k) = nearest_index(p, n, |k| segment_closest_point(p, path[k], path[(k + 1) % n]));
            (d, k.map_or(Vec2::default(), |k| path[(k + 1) % n] - path[k]))
        };
        match self.near.get_mut(i) {
            Some(Some(v)) => *v,
            Some(slot) => *slot.insert(nearest()),
            None => nearest(),
        }
    }

    fn reach(&mut self, i: usize, p: Vec2, path: &[Vec2]) -> &[u32] {
        if self.reach.len() <= i {
            self.grow(i + 1);
        }
        let slot = &mut self.reach[i];
        slot.get_or_insert_with(|| {
            let mut v: Vec<u32> = (0..path.len())
                .filter(|&k| path[k].within(p, CORRIDOR_HALF_WIDTH_M))
                .map(|k| k as u32)
                .collect();
            v.push(nearest_index(p, path.len(), |k| path[k]).1.unwrap_or(0) as u32);
            v
        })
    }
}

/// Follows a closed path given by `path` samples from time index `from`:
/// the run reaches the path, then must stay inside the corridor until it
/// has covered the path. Returns (met, index where it ended, detail, at).
///
/// A run that begins the leg outside the corridor reaches the path where it
/// enters the corridor. One that begins it inside (a loop run again the
/// other way round the same path, a goal or a sweep that ends inside the
/// next loop's corridor) reaches it where it moves along it: inside the
/// corridor, within [`JOIN_HEADING_RAD`] of the path's direction (of either
/// direction when `either_way`: the mission left the way round open).
///
/// Why (session 30): judged from its first sample, a leg begun inside the
/// corridor heading against the path ("circle the right fountain
/// clockwise, then counterclockwise"; "go around the perimeter, then go
/// around the shore clockwise"; "navigate to the east fountain and orbit
/// it") asked for a U-turn inside the corridor's 7 m, which the hull
/// cannot make at speed: five to seven of the nine methods failed every
/// such trial within seconds of the switch. The turn onto the path is part
/// of reaching it, as the approach from open water is. Legs begun outside
/// keep the entry rule: judging their joins by direction too (tried) also
/// forgave an overshoot on a steep join from open water and a crossing of
/// a loop's corridor against its way before the loop began.
fn follow(
    samples: &[Sample],
    from: usize,
    path: &[Vec2],
    either_way: bool,
    label: &str,
    memo: &mut PathMemo,
) -> (bool, usize, String, Option<(f64, Vec2)>) {
    if path.is_empty() {
        return (false, from, format!("{label}: no reference path"), None);
    }
    memo.grow(samples.len());
    let begun_inside = samples
        .get(from)
        .is_some_and(|s| memo.near(from, s.pos, path).0 <= CORRIDOR_HALF_WIDTH_M);
    let mut joins = |i: usize| -> bool {
        let p = samples[i].pos;
        let (d, dir) = memo.near(i, p, path);
        d <= CORRIDOR_HALF_WIDTH_M
            && (!begun_inside || (i > 0 && moving_along(p - samples[i - 1].pos, dir, either_way)))
    };
    let Some(entry) = (from..samples.len()).find(|&i| joins(i)) else {
        let first = from.min(samples.len().saturating_sub(1));
        let closest = samples
            .iter()
            .enumerate()
            .skip(first)
            .map(|(i, s)| (memo.near(i, s.pos, path).0, s))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        return match closest {
            Some((d, s)) if d <= CORRIDOR_HALF_WIDTH_M => (
                false,
                from,
                format!(
                    "{label}: never joined the path within the {} m corridor going {}",
                    CORRIDOR_HALF_WIDTH_M,
                    if either_way { "along it" } else { "its way round" }
                ),
                Some((s.t, s.pos)),
            ),
            Some((d, s)) => (
                false,
                from,
                format!(
                    "{label}: never came within the {} m corridor (closest {} m)",
                    CORRIDOR_HALF_WIDTH_M,
                    fmt(d)
                ),
                Some((s.t, s.pos)),
            ),
            None => (false, from, format!("{label}: no trajectory"), None),
        };
    };
    // `covered` and how many of it are true (kept as it changes: counting
    // it at every sample made the judge quadratic in the path's length)
    let mut covered = vec![false; path.len()];
    let mut count = 0usize;
    let mut worst = (0.0f64, samples[entry]);
    for (i, s) in samples.iter().enumerate().skip(entry) {
        let d = memo.near(i, s.pos, path).0;
        if d > worst.0 {
            worst = (d, *s);
        }
        if d > CORRIDOR_HALF_WIDTH_M {
            let frac = count as f64 / path.len() as f64;
            return (
                false,
                i,
                format!(
                    "{label}: left the {} m corridor ({} m off) after covering {:.0} %",
                    CORRIDOR_HALF_WIDTH_M,
                    fmt(d),
                    frac * 100.0
                ),
                Some((s.t, s.pos)),
            );
        }
        // the reference samples within the corridor's half-width, and the
        // nearest one, so sparse trajectories still count
        for &k in memo.reach(i, s.pos, path) {
            if let Some(c) = covered.get_mut(k as usize)
                && !*c
            {
                *c = true;
                count += 1;
            }
        }
        let frac = count as f64 / path.len() as f64;
        if frac >= COVERAGE_REQUIRED {
            return (
                true,
                i,
                format!(
                    "{label}: covered {:.0} % within {} m (worst {} m off)",
                    frac * 100.0,
                    CORRIDOR_HALF_WIDTH_M,
                    fmt(worst.0)
                ),
                Some((s.t, s.pos)),
            );
        }
    }
    let frac = count as f64 / path.len() as f64;
    let last = samples[samples.len() - 1];
    (
        false,
        samples.len() - 1,
        format!("{label}: covered only {:.0} % of the path", frac * 100.0),
        Some((last.t, last.pos)),
    )
}

/// Where the judging of path objective `index` begins: the first sample
/// (at or after `cursor`, else any) on which the executor was carrying it
/// out. A path's corridor binds while the path is being followed, not while
/// an earlier objective's sweep or the approach of another passes through
/// it: judged from `cursor` alone, a boat still sweeping the area around
/// the dock after that area counted as covered crossed the shoreline's
/// corridor there and was failed for leaving it "after covering 1 %", and
/// a second perimeter was failed at the first one's exit. Where the
/// executor never had this objective's leg (a trajectory without that
/// record; a policy that plans its own way through the goals, like RAA,
/// while the leg tracker stayed behind) it is judged from `cursor`, as
/// the truth alone allows.
fn leg_start(samples: &[Sample], cursor: usize, index: usize) -> usize {
    let on = |s: &Sample| s.objective == Some(index);
    samples
        .iter()
        .skip(cursor)
        .position(on)
        .map(|i| i + cursor)
        .or_else(|| samples.iter().position(on))
        .unwrap_or(cursor)
}

/// The cells of an area to explore: the centres of a [`COVER_CELL_M`] grid
/// over the region's box that lie in the region and more than 1 m from
/// anything, in row order, and where each sits on the grid, so a sample
/// looks only at the cells within reach of it.
#[derive(Debug)]
struct CoverGrid {
    cells: Vec<Vec2>,
    /// The grid's column x and row y coordinates (every row has the same
    /// columns), increasing.
    xs: Vec<f64>,
    ys: Vec<f64>,
    /// `cell[row * xs.len() + col]`: the cell's index in `cells`.
    cell: Vec<Option<usize>>,
}

impl CoverGrid {
    fn new(region: &crate::mission::ir::Region, map: &Map) -> CoverGrid {
        let b = region.shape.bbox();
        // the coordinates by the running sums the cells have always had
        let steps = |from: f64, to: f64| {
            let mut v = Vec::new();
            let mut c = from + COVER_CELL_M / 2.0;
            while c < to {
                v.push(c);
                c += COVER_CELL_M;
            }
            v
        };
        let (xs, ys) = (steps(b.min.x, b.max.x), steps(b.min.y, b.max.y));
        let mut cells = Vec::new();
        let mut cell = Vec::with_capacity(xs.len() * ys.len());
        for &y in &ys {
            for &x in &xs {
                let p = Vec2::new(x, y);
                if region.shape.contains(p) && map.clearance(p) > 1.0 {
                    cell.push(Some(cells.len()));
                    cells.push(p);
                } else {
                    cell.push(None);
                }
            }
        }
        CoverGrid { cells, xs, ys, cell }
    }

    /// Marks every cell within [`CORRIDOR_HALF_WIDTH_M`] of `p` covered,
    /// counting the newly covered: what testing every cell would mark,
    /// since a cell outside the columns and rows within the half-width
    /// (and a hair) of `p` is farther than it.
    fn mark(&self, p: Vec2, covered: &mut [bool], count: &mut usize) {
        if !p.is_finite() {
            // a distance to it is never within reach
            return;
        }
        let r = CORRIDOR_HALF_WIDTH_M;
        let span = |v: &[f64], c: f64| {
            let lo = v.partition_point(|&x| x < c - r - 1e-6);
            let hi = v.partition_point(|&x| x <= c + r + 1e-6);
            lo..hi
        };
        let cols = span(&self.xs, p.x);
        for row in span(&self.ys, p.y) {
            for col in cols.clone() {
                let Some(Some(k)) = self.cell.get(row * self.xs.len() + col) else {
                    continue;
                };
                if let (Some(seen), Some(c)) = (covered.get_mut(*k), self.cells.get(*k))
                    && !*seen
                    && c.within(p, r)
                {
                    *seen = true;
                    *count += 1;
                }
            }
        }
    }
}

/// Judges `samples` (the true trajectory, in time order) against `mission`.
/// `references[i]` is the reference path of objective `i` when it is a path
/// to follow (circumnavigate, perimeter): the plan's leg path, see
/// [`crate::plan::legs::references`]. A path objective without one is
/// missed ("no reference path").
pub fn evaluate(mission: &Mission, map: &Map, references: &[Option<Vec<Vec2>>], samples: &[Sample]) -> Completion {
    Judge::new(mission, map, std::borrow::Cow::Borrowed(references)).judge(samples)
}

/// The judge of one mission on one map, for a trajectory judged again as
/// it grows (the monitor judges the run so far every few decisions): it
/// keeps the areas' cover grids and what each sample measured against each
/// path and each area to keep away from, so each call measures only the
/// new samples. Its verdicts are those of [`evaluate`] exactly. It tells
/// a grown trajectory by the last one's length and last sample, and
/// measures again when those do not match (a shorter or another
/// trajectory); a caller that changes earlier samples in place needs a new
/// judge.
#[derive(Debug)]
pub struct Judge<'a> {
    mission: &'a Mission,
    map: &'a Map,
    references: std::borrow::Cow<'a, [Option<Vec<Vec2>>]>,
    memo: Memo,
}

/// What a [`Judge`] measured, by objective or constraint index.
#[derive(Debug, Default)]
struct Memo {
    /// The last trajectory's length and last sample.
    seen: Option<(usize, Sample)>,
    grids: std::collections::HashMap<usize, CoverGrid>,
    paths: std::collections::HashMap<usize, PathMemo>,
    distances: std::collections::HashMap<usize, Vec<f64>>,
}

impl<'a> Judge<'a> {
    /// The judge of `mission` on `map`, with the reference paths of
    /// [`evaluate`].
    pub fn new(mission: &'a Mission, map: &'a Map, references: std::borrow::Cow<'a, [Option<Vec<Vec2>>]>) -> Self {
        Judge {
            mission,
            map,
            references,
            memo: Memo::default(),
        }
    }

    /// The mission judged.
    pub fn mission(&self) -> &'a Mission {
        self.mission
    }

    /// [`evaluate`] of `samples`.
    pub fn judge(&mut self, samples: &[Sample]) -> Completion {
        let memo = &mut self.memo;
        let grown = memo
            .seen
            .is_none_or(|(n, last)| n == 0 || samples.get(n - 1).is_some_and(|s| *s == last));
        if !grown {
            memo.paths.clear();
            memo.distances.clear();
        }
        memo.seen = samples.last().map(|s| (samples.len(), *s));
        judge_with(self.mission, self.map, &self.references, samples, memo)
    }
}

fn judge_with(
    mission: &Mission,
    map: &Map,
    references: &[Option<Vec<Vec2>>],
    samples: &[Sample],
    cache: &mut Memo,
) -> Completion {
    let mut verdicts = Vec::new();
    let mut cursor = 0usize;
    for (index, o) in mission.objectives.iter().enumerate() {
        let kind = kind_name(&o.kind);
        let (met, detail, at) = if samples.is_empty() {
            (false, "no trajectory".to_string(), None)
        } else {
            match &o.kind {
                ObjectiveKind::Start { at } => {
                    let s = samples[0];
                    let d = s.pos.dist(at.point);
                    (
                        d <= GOAL_TOLERANCE_M,
                        format!("started {} m from the start", fmt(d)),
                        Some((s.t, s.pos)),
                    )
                }
                ObjectiveKind::Visit { target, tolerance_m } => {
                    match (cursor..samples.len()).find(|&i| samples[i].pos.within(target.point, *tolerance_m)) {
                        Some(i) => {
                            cursor = i;
                            let s = samples[i];
                            (
                                true,
                                format!("reached within {} m at t = {:.0} s", fmt(s.pos.dist(target.point)), s.t),
                                Some((s.t, s.pos)),
                            )
                        }
                        None => {
                            let best = samples[cursor..]
                                .iter()
                                .min_by(|a, b| a.pos.dist(target.point).total_cmp(&b.pos.dist(target.point)))
                                .copied()
                                .unwrap_or(samples[0]);
                            (
                                false,
                                format!(
                                    "closest approach {} m (tolerance {} m)",
                                    fmt(best.pos.dist(target.point)),
                                    fmt(*tolerance_m)
                                ),
                                Some((best.t, best.pos)),
                            )
                        }
                    }
                }
                ObjectiveKind::End { at } => {
                    let s = samples[samples.len() - 1];
                    let d = s.pos.dist(at.point);
                    (
                        d <= GOAL_TOLERANCE_M,
                        format!("ended {} m from the end point", fmt(d)),
                        Some((s.t, s.pos)),
                    )
                }
                ObjectiveKind::Circumnavigate { .. } | ObjectiveKind::Perimeter { .. } => {
                    let label = match &o.kind {
                        ObjectiveKind::Circumnavigate { around, .. } => {
                            format!("around {}", around.name.as_deref().unwrap_or("the point"))
                        }
                        _ => "perimeter".to_string(),
                    };
                    let either_way = matches!(
                        &o.kind,
                        ObjectiveKind::Circumnavigate { direction: None, .. }
                            | ObjectiveKind::Perimeter { direction: None, .. }
                    );
                    let path = references.get(index).and_then(|r| r.as_deref()).unwrap_or(&[]);
                    let memo = cache.paths.entry(index).or_default();
                    let (met, end, detail, at) = follow(
                        samples,
                        leg_start(samples, cursor, index),
                        path,
                        either_way,
                        &label,
                        memo,
                    );
                    if met {
                        cursor = end;
                    }
                    (met, detail, at)
                }
                ObjectiveKind::Explore { region } => {
                    // the region's open water on a grid, each cell covered when the
                    // trajectory passed within the corridor half-width
                    let grid = cache.grids.entry(index).or_insert_with(|| CoverGrid::new(region, map));
                    let n_cells = grid.cells.len();
                    let mut covered = vec![false; n_cells];
                    let mut count = 0usize;
                    let mut done_at = None;
                    for (i, s) in samples.iter().enumerate().skip(cursor) {
                        grid.mark(s.pos, &mut covered, &mut count);
                        let frac = count as f64 / n_cells.max(1) as f64;
                        if frac >= COVERAGE_REQUIRED {
                            done_at = Some(i);
                            break;
                        }
                    }
                    let frac = count as f64 / n_cells.max(1) as f64;
                    match done_at {
                        Some(i) => {
                            cursor = i;
                            (
                                true,
                                format!("covered {:.0} % of {}", frac * 100.0, region.name),
                                Some((samples[i].t, samples[i].pos)),
                            )
                        }
                        None => (
                            false,
                            format!(
                                "covered {:.0} % of {} (needs {:.0} %)",
                                frac * 100.0,
                                region.name,
                                COVERAGE_REQUIRED * 100.0
                            ),
                            None,
                        ),
                    }
                }
            }
        };
        verdicts.push(Verdict {
            role: "objective",
            index,
            kind,
            span: o.span,
            met,
            detail,
            at,
        });
    }
    let end_t = samples.last().map(|s| s.t).unwrap_or(0.0);
    let fixes = samples.iter().filter(|s| s.fix).count();
    for (index, c) in mission.constraints.iter().enumerate() {
        let kind = kind_name(&c.kind);
        let first_bad = |bad: &dyn Fn(&Sample) -> bool| samples.iter().find(|s| bad(s)).copied();
        let (met, detail, at) = match &c.kind {
            ConstraintKind::Avoid { area, distance_m } | ConstraintKind::KeepDistance { from: area, distance_m } => {
                // each sample's distance once: the closest (the first of
                // equals, as `min_by` keeps) and the first too close
                let mut closest: Option<(f64, Sample)> = None;
                let mut bad = None;
                let known = cache.distances.entry(index).or_default();
                known.truncate(samples.len());
                for (i, s) in samples.iter().enumerate() {
                    let d = match known.get(i) {
                        Some(d) => *d,
                        None => {
                            let d = area.signed_distance(s.pos);
                            known.push(d);
                            d
                        }
                    };
                    if bad.is_none() && d < *distance_m {
                        bad = Some(*s);
                    }
                    if closest.is_none_or(|(c, _)| d.total_cmp(&c).is_lt()) {
                        closest = Some((d, *s));
                    }
                }
                match (bad, closest) {
                    (Some(s), Some((d, _))) => (
                        false,
                        format!(
                            "came within {} m of {} (must keep {} m) at t = {:.0} s",
                            fmt(d.max(0.0)),
                            area.name,
                            fmt(*distance_m),
                            s.t
                        ),
                        Some((s.t, s.pos)),
                    ),
                    (None, Some((d, s))) => (
                        true,
                        format!("closest {} m from {}", fmt(d), area.name),
                        Some((s.t, s.pos)),
                    ),
                    _ => (true, "no trajectory".to_string(), None),
                }
            }
            ConstraintKind::StayWithin { region } => match first_bad(&|s: &Sample| !region.shape.contains(s.pos)) {
                Some(s) => (
                    false,
                    format!("left {} at t = {:.0} s", region.name, s.t),
                    Some((s.t, s.pos)),
                ),
                None => (true, format!("stayed within {}", region.name), None),
            },
            ConstraintKind::NoGpsIn { region } => {
                match first_bad(&|s: &Sample| s.fix && region.shape.contains(s.pos)) {
                    Some(s) => (
                        false,
                        format!("took a fix inside {} at t = {:.0} s", region.name, s.t),
                        Some((s.t, s.pos)),
                    ),
                    None => (true, format!("no fix inside {}", region.name), None),
                }
            }
            ConstraintKind::GpsBudget { max_fixes } => {
                let over = samples.iter().filter(|s| s.fix).nth(*max_fixes as usize).copied();
                (
                    fixes <= *max_fixes as usize,
                    format!("{fixes} fixes of at most {max_fixes}"),
                    over.map(|s| (s.t, s.pos)),
                )
            }
            ConstraintKind::SpeedLimit {
                max_mps,
                near,
                within_m,
            } => {
                let applies = |s: &Sample| near.as_ref().is_none_or(|a| a.signed_distance(s.pos) <= *within_m);
                match first_bad(&|s: &Sample| applies(s) && s.speed > max_mps * SPEED_TOLERANCE) {
                    Some(s) => (
                        false,
                        format!(
                            "{} m/s where the limit is {} m/s, at t = {:.0} s",
                            fmt(s.speed),
                            fmt(*max_mps),
                            s.t
                        ),
                        Some((s.t, s.pos)),
                    ),
                    None => (true, format!("kept to {} m/s", fmt(*max_mps)), None),
                }
            }
            ConstraintKind::TimeLimit { seconds } => {
                let last = samples.last().map(|s| (s.t, s.pos));
                (
                    end_t <= *seconds,
                    format!("finished at t = {:.0} s (limit {:.0} s)", end_t, seconds),
                    last,
                )
            }
        };
        verdicts.push(Verdict {
            role: "constraint",
            index,
            kind,
            span: c.span,
            met,
            detail,
            at,
        });
    }
    let total = verdicts.len();
    let met = verdicts.iter().filter(|v| v.met).count();
    let tcr = if total == 0 { 1.0 } else { met as f64 / total as f64 };
    Completion {
        success: met == total,
        tcr,
        verdicts,
    }
}
