//! Task-Specific Uncertainty Maps (paper §IV-A, DESIGN §5): U^τ(l), the
//! acceptable 95 % position radius (metres) at each location for a task.
//!
//! - [`TsumGrid`]: the map-aligned grid (row 0 = north), bilinear lookup
//!   and local crops for the policy's observation.
//! - [`compose`]: the paper's composition from CLIP similarities — softmax
//!   attention over subtasks (Φ) and constraints (C), the environmental
//!   term E, and U = clamp(b + w_Φ Φ + w_C C + w_E E, u_min, u_max).
//! - [`reference`]: the ground-truth TSUM from resolved geometry, what the
//!   weights are fitted to and what CLIP TSUMs are scored against.
//! - [`heatmap`]: the paper's Fig. 1 view, darker where less uncertainty is
//!   acceptable.

use crate::map::Map;
use crate::map::geometry::{Aabb, Vec2, nearest_index, segment_closest_point};
use crate::mission::ir::{CORRIDOR_HALF_WIDTH_M, Mission};
use crate::plan::legs::{Leg, LegKind};
use serde::{Deserialize, Serialize};

/// Smallest acceptable radius anywhere (a fix gives about 1.2 m).
pub const U_MIN_M: f64 = 1.0;
/// Acceptable radius in open water far from anything the task cares about.
pub const U_MAX_M: f64 = 15.0;
/// How fast the tolerance relaxes with distance from what the task decides
/// (metres of r95 per metre of distance).
pub const RELAX_PER_M: f64 = 1.0;

/// A TSUM on a grid aligned with the map's overhead image.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TsumGrid {
    pub width: u32,
    pub height: u32,
    /// Metres per cell.
    pub cell_m: f64,
    pub u_min: f64,
    pub u_max: f64,
    /// Row-major, row 0 = north, metres.
    #[serde(skip)]
    pub values: Vec<f32>,
}

impl TsumGrid {
    /// A grid filled by `f` at each cell centre.
    pub fn from_fn(width: u32, height: u32, cell_m: f64, mut f: impl FnMut(Vec2) -> f64) -> TsumGrid {
        Self::from_fn_indexed(width, height, cell_m, |_, p| f(p))
    }

    /// [`TsumGrid::from_fn`], `f` also given the cell's row-major index.
    pub fn from_fn_indexed(width: u32, height: u32, cell_m: f64, mut f: impl FnMut(usize, Vec2) -> f64) -> TsumGrid {
        let mut values = Vec::with_capacity((width * height) as usize);
        for row in 0..height {
            for col in 0..width {
                let p = crate::map::pixel_centre(col, row, height, cell_m);
                values.push(f(values.len(), p).clamp(U_MIN_M, U_MAX_M) as f32);
            }
        }
        TsumGrid {
            width,
            height,
            cell_m,
            u_min: U_MIN_M,
            u_max: U_MAX_M,
            values,
        }
    }

    /// U at a point (bilinear; clamped to the grid's edge outside it).
    pub fn at(&self, p: Vec2) -> f64 {
        if self.values.is_empty() {
            return self.u_max;
        }
        let gx = (p.x / self.cell_m - 0.5).clamp(0.0, (self.width - 1) as f64);
        let gy = (self.height as f64 - p.y / self.cell_m - 0.5).clamp(0.0, (self.height - 1) as f64);
        let (x0, y0) = (gx.floor(), gy.floor());
        let (x1, y1) = (
            (x0 + 1.0).min((self.width - 1) as f64),
            (y0 + 1.0).min((self.height - 1) as f64),
        );
        let (tx, ty) = (gx - x0, gy - y0);
        let v = |x: f64, y: f64| self.values[y as usize * self.width as usize + x as usize] as f64;
        let a = v(x0, y0) * (1.0 - tx) + v(x1, y0) * tx;
        let b = v(x0, y1) * (1.0 - tx) + v(x1, y1) * tx;
        a * (1.0 - ty) + b * ty
    }

    /// Resamples to `width` × `height` (bilinear), e.g. a patch grid to the
    /// map grid.
    pub fn resample(&self, width: u32, height: u32) -> TsumGrid {
        let cell_m = self.cell_m * self.width as f64 / width as f64;
        let mut g = TsumGrid::from_fn(width, height, cell_m, |p| self.at(p));
        g.u_min = self.u_min;
        g.u_max = self.u_max;
        g
    }

    /// An `n` × `n` crop of U around `center`, `step` metres apart, row 0 to
    /// the north (the policy's local view).
    pub fn crop(&self, center: Vec2, n: usize, step: f64) -> Vec<f32> {
        let half = (n as f64 - 1.0) / 2.0;
        let mut out = Vec::with_capacity(n * n);
        for r in 0..n {
            for c in 0..n {
                let p = center + Vec2::new((c as f64 - half) * step, (half - r as f64) * step);
                out.push(self.at(p) as f32);
            }
        }
        out
    }

    /// Mean absolute difference from another grid of the same shape.
    pub fn mean_abs_error(&self, other: &TsumGrid) -> Option<f64> {
        (self.values.len() == other.values.len() && !self.values.is_empty()).then(|| {
            self.values
                .iter()
                .zip(&other.values)
                .map(|(a, b)| (a - b).abs() as f64)
                .sum::<f64>()
                / self.values.len() as f64
        })
    }

    /// (min, mean, max) of the grid.
    pub fn stats(&self) -> (f64, f64, f64) {
        let n = self.values.len().max(1) as f64;
        let min = self.values.iter().copied().fold(f32::INFINITY, f32::min) as f64;
        let max = self.values.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        let mean = self.values.iter().map(|&v| v as f64).sum::<f64>() / n;
        (min, mean, max)
    }
}

/// The weights of the composition U = b + w_Φ Φ + w_C C + w_E E (fitted to
/// reference TSUMs; Φ and C are similarities, E is in metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Weights {
    pub bias: f64,
    pub w_phi: f64,
    pub w_c: f64,
    pub w_e: f64,
}

/// Softmax-attention aggregation of similarities (paper: α_i(l) =
/// softmax_i ρ_i(l), Φ(l) = Σ α_i ρ_i). Returns 0 when there is nothing to
/// aggregate.
pub fn attend(rho: &[f64]) -> f64 {
    if rho.is_empty() {
        return 0.0;
    }
    let m = rho.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let exps: Vec<f64> = rho.iter().map(|r| (r - m).exp()).collect();
    let z: f64 = exps.iter().sum();
    rho.iter().zip(&exps).map(|(r, e)| r * e / z).sum()
}

/// One location's U from its subtask similarities `rho_t`, constraint
/// similarities `rho_c` and environmental term `e`, clamped to
/// [`U_MIN_M`, `U_MAX_M`].
pub fn compose(w: &Weights, rho_t: &[f64], rho_c: &[f64], e: f64) -> f64 {
    (w.bias + w.w_phi * attend(rho_t) + w.w_c * attend(rho_c) + w.w_e * e).clamp(U_MIN_M, U_MAX_M)
}

/// Distance from `p` to a polyline.
fn polyline_distance(p: Vec2, path: &[Vec2], closed: bool) -> f64 {
    match path.len() {
        0 => f64::INFINITY,
        1 => p.dist(path[0]),
        n => {
            // the least distance over the segments (NaNs ignored, as
            // `f64::min` ignores them)
            let segs = if closed { n } else { n - 1 };
            nearest_index(p, segs, |i| segment_closest_point(p, path[i], path[(i + 1) % n])).0
        }
    }
}

/// The reference TSUM of a mission over its map: at each cell the smallest
/// of what every part of the task tolerates there —
/// goals: their tolerance, relaxing by [`RELAX_PER_M`] per metre away;
/// paths to follow or cover: what is left of the 3.5 m corridor
/// ([`corridor_margin`]);
/// areas to keep away from: their distance (3 m) at and inside the
/// boundary band, relaxing outside it; obstacles and shore: the clearance
/// itself (an r95 larger than the clearance could be a collision);
/// everything else U_MAX. Computed at the map's pixel resolution.
pub fn reference(mission: &Mission, map: &Map, legs: &[Leg]) -> TsumGrid {
    let keep_away = mission.keep_aways();
    // the shore's term from the map's own pixel grid, which these cells are
    let shore = map.pixel_clearance();
    // each path's bounding box: a cell farther from it than the corridor
    // and what u already is there cannot be lowered by the path's margin
    let boxes: Vec<Option<Aabb>> = legs
        .iter()
        .map(|l| match &l.kind {
            LegKind::Follow { path, .. } | LegKind::Cover { path } if !path.is_empty() => Some(Aabb::of_points(path)),
            _ => None,
        })
        .collect();
    TsumGrid::from_fn_indexed(map.size_px.0, map.size_px.1, map.resolution, |i, p| {
        // U is the least of the terms below (each exact, so in any order),
        // except off the water, where it is U_MIN whatever they are; the
        // cheap terms come first so a far path's can be skipped
        let (wet, clearance) = shore
            .get(i)
            .copied()
            .unwrap_or_else(|| (map.water.contains(p), map.clearance(p)));
        if !wet {
            return U_MIN_M;
        }
        let mut u = U_MAX_M.min(clearance.max(U_MIN_M) + 0.5 * RELAX_PER_M * clearance);
        for (area, d) in &keep_away {
            let s = area.signed_distance(p);
            let band = (s - d).max(0.0);
            u = u.min(d + RELAX_PER_M * band);
        }
        for leg in legs {
            if let LegKind::Goal { point, tolerance_m } = &leg.kind {
                u = u.min(tolerance_m + RELAX_PER_M * p.dist(*point));
            }
        }
        for (leg, bb) in legs.iter().zip(&boxes) {
            let (path, closed) = match &leg.kind {
                LegKind::Follow { path, closed } => (path, *closed),
                LegKind::Cover { path } => (path, false),
                LegKind::Goal { .. } => continue,
            };
            if let Some(bb) = bb
                && corridor_margin_at_least(box_distance(bb, p) - 1e-9) > u
            {
                continue;
            }
            u = u.min(corridor_margin(polyline_distance(p, path, closed)));
        }
        u
    })
}

/// Distance from `p` to the box (0 inside): no point of the box is nearer.
fn box_distance(b: &Aabb, p: Vec2) -> f64 {
    let dx = (b.min.x - p.x).max(p.x - b.max.x).max(0.0);
    let dy = (b.min.y - p.y).max(p.y - b.max.y).max(0.0);
    dx.hypot(dy)
}

/// The least [`corridor_margin`] at any distance of at least `d`: it falls
/// to U_MIN at the corridor's edge and rises beyond it.
fn corridor_margin_at_least(d: f64) -> f64 {
    if d > CORRIDOR_HALF_WIDTH_M {
        corridor_margin(d)
    } else {
        U_MIN_M
    }
}

/// What a path's corridor tolerates at `d` metres from the path: inside
/// it, the margin left to its edge (3.5 m on the path, down to U_MIN at
/// the edge), since a boat whose estimate is `d` off the path leaves the
/// corridor once its error passes 3.5 − d; outside it, relaxing from U_MIN
/// by [`RELAX_PER_M`] per metre. Before session 22 it was 3.5 + d
/// everywhere, which told a policy drifting off the path that it could
/// afford more error there (docs/experiments.md, "Corridor margin").
pub fn corridor_margin(d: f64) -> f64 {
    if d <= CORRIDOR_HALF_WIDTH_M {
        (CORRIDOR_HALF_WIDTH_M - d).max(U_MIN_M)
    } else {
        U_MIN_M + RELAX_PER_M * (d - CORRIDOR_HALF_WIDTH_M)
    }
}

/// The heatmap over the overhead image: a dark blue veil whose opacity
/// grows as U falls (darker = less uncertainty acceptable), with a legend
/// bar from u_min (left) to u_max (right) at the bottom.
pub fn heatmap(grid: &TsumGrid, base: &image::RgbImage) -> image::RgbImage {
    let mut img = image::imageops::resize(base, grid.width, grid.height, image::imageops::FilterType::Triangle);
    let span = (grid.u_max - grid.u_min).max(1e-9);
    for (i, px) in img.pixels_mut().enumerate() {
        let u = grid.values.get(i).copied().unwrap_or(grid.u_max as f32) as f64;
        let t = 1.0 - ((u - grid.u_min) / span).clamp(0.0, 1.0);
        let a = 0.7;
        let veil = [8.0, 24.0, 90.0];
        let light = [255.0, 250.0, 235.0];
        for k in 0..3 {
            let target = veil[k] * t + light[k] * (1.0 - t);
            px.0[k] = (px.0[k] as f64 * (1.0 - a) + target * a) as u8;
        }
    }
    let h = img.height();
    let w = img.width();
    for x in 0..w {
        let t = 1.0 - x as f64 / (w.max(2) - 1) as f64;
        let c = [
            (8.0 * t + 255.0 * (1.0 - t)) as u8,
            (24.0 * t + 250.0 * (1.0 - t)) as u8,
            (90.0 * t + 235.0 * (1.0 - t)) as u8,
        ];
        for y in h.saturating_sub(4)..h {
            img.put_pixel(x, y, image::Rgb(c));
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attention_matches_hand_computed_values() {
        // ρ = (0.2, 0.8): α = softmax = (0.354_344, 0.645_656)
        let phi = attend(&[0.2, 0.8]);
        let a1 = (0.2f64).exp() / ((0.2f64).exp() + (0.8f64).exp());
        let want = a1 * 0.2 + (1.0 - a1) * 0.8;
        assert!((phi - want).abs() < 1e-12);
        assert!((phi - 0.587_393_6).abs() < 1e-6, "{phi}");
        // one subtask: Φ = ρ
        assert_eq!(attend(&[0.3]), 0.3);
        // equal similarities: Φ = ρ
        assert!((attend(&[0.5, 0.5, 0.5]) - 0.5).abs() < 1e-12);
        assert_eq!(attend(&[]), 0.0);
    }

    #[test]
    fn the_corridor_tolerates_the_margin_left_to_its_edge() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(
            close(corridor_margin(0.0), 3.5),
            "on the path: the corridor's half width"
        );
        assert!(close(corridor_margin(1.0), 2.5));
        assert!(close(corridor_margin(2.5), U_MIN_M));
        assert!(close(corridor_margin(3.4), U_MIN_M), "never below U_MIN");
        assert!(close(corridor_margin(3.5), U_MIN_M), "at the edge");
        assert!(close(corridor_margin(5.5), U_MIN_M + 2.0), "relaxing outside");
        // falls across the corridor, rises beyond it
        let inside: Vec<f64> = (0..=35).map(|i| corridor_margin(i as f64 * 0.1)).collect();
        assert!(inside.windows(2).all(|w| w[1] <= w[0]), "{inside:?}");
        assert!(corridor_margin(20.0) > corridor_margin(10.0));
    }

    #[test]
    fn composition_is_weighted_and_clamped() {
        let w = Weights {
            bias: 10.0,
            w_phi: -8.0,
            w_c: -4.0,
            w_e: 0.5,
        };
        let u = compose(&w, &[0.5], &[0.25], 2.0);
        assert!((u - (10.0 - 4.0 - 1.0 + 1.0)).abs() < 1e-12);
        assert_eq!(compose(&w, &[1.0], &[1.0], -20.0), U_MIN_M);
        assert_eq!(compose(&Weights { bias: 99.0, ..w }, &[], &[], 0.0), U_MAX_M);
    }

    /// The reference TSUM as it was written before session 38's reordering
    /// and pruning: every term at every cell, in the legs' order.
    fn reference_plain(mission: &Mission, map: &Map, legs: &[Leg]) -> TsumGrid {
        let keep_away = mission.keep_aways();
        TsumGrid::from_fn(map.size_px.0, map.size_px.1, map.resolution, |p| {
            let mut u = U_MAX_M;
            for leg in legs {
                match &leg.kind {
                    LegKind::Goal { point, tolerance_m } => u = u.min(tolerance_m + RELAX_PER_M * p.dist(*point)),
                    LegKind::Follow { path, closed } => u = u.min(corridor_margin(polyline_distance(p, path, *closed))),
                    LegKind::Cover { path } => u = u.min(corridor_margin(polyline_distance(p, path, false))),
                }
            }
            for (area, d) in &keep_away {
                let band = (area.signed_distance(p) - d).max(0.0);
                u = u.min(d + RELAX_PER_M * band);
            }
            if map.water.contains(p) {
                let clearance = map.clearance(p);
                u = u.min(clearance.max(U_MIN_M) + 0.5 * RELAX_PER_M * clearance);
            } else {
                u = U_MIN_M;
            }
            u
        })
    }

    /// The reference TSUM, with its cheap terms first and far paths
    /// skipped, is the plain one to the bit: generated missions of every
    /// task type on the lake and on a generated lake.
    #[test]
    fn the_pruned_reference_is_the_plain_one() {
        use crate::mission::generate::TaskType;
        use std::sync::Arc;
        let p = crate::map::locate("lake", None, &crate::map::default_search_path()).unwrap();
        let maps = [
            Arc::new(Map::load(&p).unwrap()),
            Arc::new(crate::map::generate::lake(7)),
        ];
        for map in &maps {
            for (k, task) in TaskType::ALL.iter().enumerate() {
                for seed in 0..2u64 {
                    let Some(ep) = crate::policy::episode::episode(map, *task, seed * 31 + k as u64) else {
                        continue;
                    };
                    let (m, legs) = (&ep.plan.mission, &ep.plan.legs);
                    let (a, b) = (reference(m, map, legs), reference_plain(m, map, legs));
                    let bits = |g: &TsumGrid| g.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&a), bits(&b), "{} on {}", task.as_str(), map.name);
                }
            }
        }
    }

    #[test]
    fn grid_lookup_and_crop() {
        let g = TsumGrid::from_fn(10, 10, 1.0, |p| 2.0 + p.x);
        assert!((g.at(Vec2::new(4.5, 3.0)) - 6.5).abs() < 1e-6);
        let c = g.crop(Vec2::new(5.0, 5.0), 3, 1.0);
        assert_eq!(c.len(), 9);
        assert!(c[0] < c[2], "west is smaller in this grid");
        let r = g.resample(20, 20);
        assert!((r.at(Vec2::new(4.5, 3.0)) - 6.5).abs() < 0.3);
    }
}
