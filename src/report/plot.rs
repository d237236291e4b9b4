//! The trajectory plot of a run, in the paper's figure conventions: the
//! path over the map's overhead image (upscaled for legibility), red dots
//! where an exact fix arrived, pink diamonds at collisions, the dock marked,
//! the legs' reference paths faint, optionally the TSUM veil, a legend and
//! a scale bar. [`trajectory_png`] rasterises it, [`trajectory_svg`] draws
//! the same figure as a self-contained SVG (the overhead image embedded as
//! a base64 PNG) in the same pixel frame, so a point is at the same
//! coordinates in both.
//!
//! The log is the executor's and may hold anything: non-finite values
//! break the line, points off the map are clipped, and an empty log draws
//! the map alone. Nothing here panics on a log's contents.

use super::html::escape;
use super::log::{EventKind, LogLine};
use crate::map::geometry::{Shape, Vec2};
use crate::map::render::{overhead, text, to_pixel};
use crate::map::{FeatureKind, Map};
use crate::plan::Plan;
use crate::plan::legs::LegKind;
use base64::Engine as _;
use image::{Rgb, RgbImage};
use std::fmt::Write as _;
use std::io;

/// The true path (or the estimate when there is no truth).
pub const PATH_RGB: [u8; 3] = [255, 196, 36];
/// The estimate drawn alongside the truth (sim), dashed.
pub const ESTIMATE_RGB: [u8; 3] = [110, 215, 255];
/// An exact fix arrived here.
pub const FIX_RGB: [u8; 3] = [228, 26, 28];
/// A collision began here.
pub const COLLISION_RGB: [u8; 3] = [255, 105, 180];
/// The dock.
pub const DOCK_RGB: [u8; 3] = [60, 220, 90];
/// The legs' reference paths.
pub const LEG_RGB: [u8; 3] = [255, 255, 255];
const OUTLINE_RGB: [u8; 3] = [25, 25, 25];

/// How to draw the figure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlotOptions {
    /// Output pixels per overhead-image pixel (1..=8).
    pub scale: u32,
    /// Draw the plan's TSUM veil under the paths.
    pub tsum: bool,
}

impl Default for PlotOptions {
    fn default() -> Self {
        PlotOptions { scale: 3, tsum: false }
    }
}

/// Largest side of the figure (pixels): the scale is lowered for big maps.
pub const MAX_SIDE_PX: u32 = 4096;

impl PlotOptions {
    /// The scale used for a map: `scale` clamped to 1..=8 and lowered (not
    /// below 1) until the figure fits [`MAX_SIDE_PX`].
    fn k(&self, map: &Map) -> f64 {
        let side = map.size_px.0.max(map.size_px.1).max(1);
        let fit = (MAX_SIDE_PX / side).max(1);
        self.scale.clamp(1, 8).min(fit) as f64
    }
}

/// The map's overhead image: its `image` file when it loads, else painted
/// by the renderer; always `size_px` large.
pub fn base_image(map: &Map) -> RgbImage {
    let (w, h) = map.size_px;
    let loaded = map
        .image
        .as_ref()
        .and_then(|p| image::open(p).ok())
        .map(|i| i.to_rgb8());
    match loaded {
        Some(img) if img.dimensions() == (w, h) => img,
        Some(img) if w > 0 && h > 0 => image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle),
        _ => overhead(map, 0),
    }
}

/// PNG bytes of an image.
pub fn png_bytes(img: &RgbImage) -> io::Result<Vec<u8>> {
    let mut out = io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(io::Error::other)?;
    Ok(out.into_inner())
}

type P = (f64, f64);

/// Everything the figure shows, already in output pixels. Both renderers
/// draw from this, so the PNG and the SVG cannot disagree.
struct Figure {
    width: u32,
    height: u32,
    k: f64,
    /// Polylines of the legs' reference paths and approaches.
    legs: Vec<Vec<P>>,
    /// Goal circles: centre and radius.
    goals: Vec<(P, f64)>,
    /// Dock outlines, berths and labels.
    docks: Vec<(Vec<P>, Option<P>, String, P)>,
    /// The main path, split where the log has non-finite values or leaves
    /// the frame.
    path: Vec<Vec<P>>,
    /// The estimate alongside the truth (sim only).
    estimate: Vec<Vec<P>>,
    start: Option<P>,
    fixes: Vec<P>,
    collisions: Vec<P>,
    has_truth: bool,
    /// Scale bar: length in metres and in output pixels.
    bar: (f64, f64),
}

impl Figure {
    fn new(plan: &Plan, map: &Map, lines: &[LogLine], opts: &PlotOptions) -> Figure {
        let k = opts.k(map);
        let width = map.size_px.0.saturating_mul(k as u32);
        let height = map.size_px.1.saturating_mul(k as u32);
        let px = |p: Vec2| -> Option<P> {
            if !p.is_finite() {
                return None;
            }
            let (x, y) = to_pixel(map, p);
            let (x, y) = (x * k, y * k);
            // far beyond the frame is as good as missing, and keeps the
            // clipping arithmetic finite
            (x.is_finite() && y.is_finite() && x.abs() < 1e9 && y.abs() < 1e9).then_some((x, y))
        };
        let margin = 4.0 * k;
        let rect = (-margin, -margin, width as f64 + margin, height as f64 + margin);
        let inside = |p: &P| p.0 >= rect.0 && p.1 >= rect.1 && p.0 <= rect.2 && p.1 <= rect.3;

        let mut legs = Vec::new();
        let mut goals = Vec::new();
        for leg in &plan.legs {
            let approach: Vec<Option<P>> = leg.approach.iter().map(|&p| px(p)).collect();
            legs.extend(runs(&approach, rect));
            match &leg.kind {
                LegKind::Goal { point, tolerance_m } => {
                    let r = tolerance_m / map.resolution * k;
                    if let Some(c) = px(*point).filter(inside)
                        && r.is_finite()
                    {
                        goals.push((c, r.clamp(1.0, 4.0 * width.max(height) as f64)));
                    }
                }
                LegKind::Follow { path, closed } => {
                    let mut pts: Vec<Option<P>> = path.iter().map(|&p| px(p)).collect();
                    if *closed && let Some(first) = pts.first().copied() {
                        pts.push(first);
                    }
                    legs.extend(runs(&pts, rect));
                }
                LegKind::Cover { path } => {
                    let pts: Vec<Option<P>> = path.iter().map(|&p| px(p)).collect();
                    legs.extend(runs(&pts, rect));
                }
            }
        }

        let mut docks = Vec::new();
        for f in map.features.iter().filter(|f| f.kind == FeatureKind::Dock) {
            let outline: Vec<Vec2> = match &f.shape {
                Shape::Polygon { points } => points.clone(),
                Shape::Circle { center, radius } => (0..32)
                    .map(|i| *center + Vec2::from_angle(i as f64 * std::f64::consts::TAU / 32.0) * *radius)
                    .collect(),
                Shape::Point { at } => vec![*at],
            };
            let mut pts: Vec<Option<P>> = outline.iter().map(|&p| px(p)).collect();
            if let Some(first) = pts.first().copied() {
                pts.push(first);
            }
            let berth = f.berth.and_then(px).filter(inside);
            let label_at = px(f.shape.center() + Vec2::new(0.0, -(f.shape.bounding_radius() + 1.0)));
            let outline: Vec<P> = runs(&pts, rect).into_iter().flatten().collect();
            if let Some(at) = label_at {
                docks.push((outline, berth, f.name.clone(), at));
            }
        }

        let has_truth = lines.iter().any(|l| l.truth.is_some());
        let pos = |l: &LogLine| match l.truth {
            Some(t) => Vec2::new(t.x, t.y),
            None => Vec2::new(l.estimate.x, l.estimate.y),
        };
        let main: Vec<Option<P>> = lines.iter().map(|l| px(pos(l))).collect();
        let path = runs(&main, rect);
        let estimate = if has_truth {
            let est: Vec<Option<P>> = lines
                .iter()
                .map(|l| px(Vec2::new(l.estimate.x, l.estimate.y)))
                .collect();
            runs(&est, rect)
        } else {
            Vec::new()
        };
        let start = main.iter().flatten().next().copied().filter(inside);
        let fixes = lines
            .iter()
            .filter(|l| l.fix)
            .filter_map(|l| px(pos(l)))
            .filter(inside)
            .collect();
        let collisions = lines
            .iter()
            .flat_map(|l| {
                l.events
                    .iter()
                    .filter(|e| e.kind == EventKind::Collision)
                    .map(move |e| e.at.map(|[x, y]| Vec2::new(x, y)).unwrap_or_else(|| pos(l)))
            })
            .filter_map(px)
            .filter(inside)
            .collect();

        let metres = map.size_px.0 as f64 * map.resolution;
        let bar_m = nice_length(metres / 5.0);
        let bar = (bar_m, bar_m / map.resolution * k);
        Figure {
            width,
            height,
            k,
            legs,
            goals,
            docks,
            path,
            estimate,
            start,
            fixes,
            collisions,
            has_truth,
            bar,
        }
    }

    /// Sizes in output pixels.
    fn path_width(&self) -> f64 {
        0.9 * self.k
    }
    fn dot_radius(&self) -> f64 {
        1.3 * self.k + 0.5
    }
    fn diamond_radius(&self) -> f64 {
        2.0 * self.k + 0.5
    }
    fn text_scale(&self) -> i64 {
        if self.k >= 3.0 { 2 } else { 1 }
    }

    /// Legend rows: a swatch and its words.
    fn legend(&self) -> Vec<(Swatch, &'static str)> {
        let mut rows = Vec::new();
        if self.has_truth {
            rows.push((Swatch::Line(PATH_RGB, false), "true path"));
            rows.push((Swatch::Line(ESTIMATE_RGB, true), "estimate"));
        } else {
            rows.push((Swatch::Line(PATH_RGB, false), "path (estimate)"));
        }
        rows.push((Swatch::Dot, "exact fix"));
        rows.push((Swatch::Diamond, "collision"));
        rows.push((Swatch::Line(LEG_RGB, false), "reference"));
        rows.push((Swatch::Line(DOCK_RGB, false), "dock"));
        rows
    }
}

#[derive(Clone, Copy)]
enum Swatch {
    Line([u8; 3], bool),
    Dot,
    Diamond,
}

/// A round length near `x` (1, 2 or 5 times a power of ten).
fn nice_length(x: f64) -> f64 {
    if !x.is_finite() || x <= 0.0 {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .rfind(|&v| v <= x)
        .unwrap_or(p)
}

/// Clips a segment to a rectangle (Liang–Barsky).
fn clip(a: P, b: P, r: (f64, f64, f64, f64)) -> Option<(P, P)> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-dx, a.0 - r.0), (dx, r.2 - a.0), (-dy, a.1 - r.1), (dy, r.3 - a.1)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                if t > t1 {
                    return None;
                }
                t0 = t0.max(t);
            } else {
                if t < t0 {
                    return None;
                }
                t1 = t1.min(t);
            }
        }
    }
    Some(((a.0 + t0 * dx, a.1 + t0 * dy), (a.0 + t1 * dx, a.1 + t1 * dy)))
}

/// Splits a sequence of points (`None` where a value was not finite) into
/// polylines clipped to `rect`. A lone point inside the frame is a run of
/// one.
fn runs(pts: &[Option<P>], rect: (f64, f64, f64, f64)) -> Vec<Vec<P>> {
    let mut out = Vec::new();
    let mut cur: Vec<P> = Vec::new();
    let mut prev: Option<P> = None;
    let inside = |p: P| p.0 >= rect.0 && p.1 >= rect.1 && p.0 <= rect.2 && p.1 <= rect.3;
    for p in pts {
        match (prev, *p) {
            (_, None) => {
                out.extend((!cur.is_empty()).then(|| std::mem::take(&mut cur)));
            }
            (None, Some(q)) => {
                out.extend((!cur.is_empty()).then(|| std::mem::take(&mut cur)));
                if inside(q) {
                    cur.push(q);
                }
            }
            (Some(a), Some(b)) => match clip(a, b, rect) {
                None => out.extend((!cur.is_empty()).then(|| std::mem::take(&mut cur))),
                Some((ca, cb)) => {
                    if cur.last() != Some(&ca) {
                        out.extend((!cur.is_empty()).then(|| std::mem::take(&mut cur)));
                        cur.push(ca);
                    }
                    if cb != ca {
                        cur.push(cb);
                    }
                }
            },
        }
        prev = *p;
    }
    out.extend((!cur.is_empty()).then_some(cur));
    out
}

/// Cuts polylines into dashes of `on` pixels every `on + off`.
fn dashes(lines: &[Vec<P>], on: f64, off: f64) -> Vec<Vec<P>> {
    let mut out = Vec::new();
    let period = on + off;
    for line in lines {
        let mut s = 0.0;
        let mut cur: Vec<P> = Vec::new();
        for w in line.windows(2) {
            let (a, b) = (w[0], w[1]);
            let len = (b.0 - a.0).hypot(b.1 - a.1);
            let mut t = 0.0;
            while t < len {
                let phase = s % period;
                let (drawing, left) = if phase < on {
                    (true, on - phase)
                } else {
                    (false, period - phase)
                };
                let step = left.min(len - t).max(1e-9);
                let at = |u: f64| (a.0 + (b.0 - a.0) * u / len, a.1 + (b.1 - a.1) * u / len);
                if drawing {
                    if cur.is_empty() {
                        cur.push(at(t));
                    }
                    cur.push(at(t + step));
                } else if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
                t += step;
                s += step;
            }
        }
        if cur.len() > 1 {
            out.push(cur);
        }
    }
    out
}

/// A coverage mask the size of the image: shapes are added with `max`, then
/// blended once, so a translucent polyline does not darken at its joints.
struct Mask {
    w: usize,
    h: usize,
    a: Vec<f32>,
    /// The box touched so far (min x, min y, max x, max y), painted alone.
    touched: Option<(usize, usize, usize, usize)>,
}

impl Mask {
    fn new(img: &RgbImage) -> Mask {
        let (w, h) = (img.width() as usize, img.height() as usize);
        Mask {
            w,
            h,
            a: vec![0.0; w * h],
            touched: None,
        }
    }

    /// Visits the pixels of a box (clamped to the image) with their centres.
    fn each(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, mut f: impl FnMut(f64, f64) -> f64) {
        if self.w == 0 || self.h == 0 || !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
            return;
        }
        let cx = |v: f64| v.floor().clamp(0.0, (self.w - 1) as f64) as usize;
        let cy = |v: f64| v.floor().clamp(0.0, (self.h - 1) as f64) as usize;
        if x1 < 0.0 || y1 < 0.0 || x0 >= self.w as f64 || y0 >= self.h as f64 {
            return;
        }
        let (i0, j0, i1, j1) = (cx(x0), cy(y0), cx(x1), cy(y1));
        self.touched = Some(match self.touched {
            None => (i0, j0, i1, j1),
            Some(t) => (t.0.min(i0), t.1.min(j0), t.2.max(i1), t.3.max(j1)),
        });
        for j in j0..=j1 {
            for i in i0..=i1 {
                let c = f(i as f64 + 0.5, j as f64 + 0.5).clamp(0.0, 1.0) as f32;
                let v = &mut self.a[j * self.w + i];
                *v = v.max(c);
            }
        }
    }

    fn segment(&mut self, a: P, b: P, width: f64) {
        let r = width / 2.0;
        let rect = (-r - 1.0, -r - 1.0, self.w as f64 + r + 1.0, self.h as f64 + r + 1.0);
        let Some((a, b)) = clip(a, b, rect) else { return };
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len2 = dx * dx + dy * dy;
        self.each(
            a.0.min(b.0) - r - 1.0,
            a.1.min(b.1) - r - 1.0,
            a.0.max(b.0) + r + 1.0,
            a.1.max(b.1) + r + 1.0,
            |x, y| {
                let t = if len2 > 0.0 {
                    (((x - a.0) * dx + (y - a.1) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = (x - a.0 - t * dx).hypot(y - a.1 - t * dy);
                r + 0.5 - d
            },
        );
    }

    fn polyline(&mut self, pts: &[P], width: f64) {
        for w in pts.windows(2) {
            self.segment(w[0], w[1], width);
        }
    }

    fn disc(&mut self, c: P, r: f64) {
        self.each(c.0 - r - 1.0, c.1 - r - 1.0, c.0 + r + 1.0, c.1 + r + 1.0, |x, y| {
            r + 0.5 - (x - c.0).hypot(y - c.1)
        });
    }

    fn ring(&mut self, c: P, r: f64, width: f64) {
        let h = width / 2.0;
        self.each(
            c.0 - r - h - 1.0,
            c.1 - r - h - 1.0,
            c.0 + r + h + 1.0,
            c.1 + r + h + 1.0,
            |x, y| h + 0.5 - ((x - c.0).hypot(y - c.1) - r).abs(),
        );
    }

    fn diamond(&mut self, c: P, r: f64) {
        // |dx| + |dy| <= r; the distance to that edge is (r - |dx| - |dy|) / √2
        self.each(c.0 - r - 1.0, c.1 - r - 1.0, c.0 + r + 1.0, c.1 + r + 1.0, |x, y| {
            (r - (x - c.0).abs() - (y - c.1).abs()) / std::f64::consts::SQRT_2 + 0.5
        });
    }

    fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64) {
        self.each(x0, y0, x1 - 1.0, y1 - 1.0, |_, _| 1.0);
    }

    /// Paints `c` with opacity `alpha` through the mask.
    fn paint(&self, img: &mut RgbImage, c: [u8; 3], alpha: f64) {
        let Some((i0, j0, i1, j1)) = self.touched else { return };
        for j in j0..=j1 {
            for i in i0..=i1 {
                let a = self.a.get(j * self.w + i).copied().unwrap_or(0.0) as f64 * alpha;
                if a > 0.0
                    && let Some(px) = img.get_pixel_mut_checked(i as u32, j as u32)
                {
                    blend(px, c, a);
                }
            }
        }
    }
}

fn blend(px: &mut Rgb<u8>, c: [u8; 3], a: f64) {
    let a = a.clamp(0.0, 1.0);
    for (v, &t) in px.0.iter_mut().zip(&c) {
        *v = (*v as f64 * (1.0 - a) + t as f64 * a).round().clamp(0.0, 255.0) as u8;
    }
}

/// Draws one shape into a fresh mask and paints it.
fn draw(img: &mut RgbImage, c: [u8; 3], alpha: f64, f: impl FnOnce(&mut Mask)) {
    let mut m = Mask::new(img);
    f(&mut m);
    m.paint(img, c, alpha);
}

/// The figure as an image `size_px × scale` large.
pub fn trajectory_png(plan: &Plan, map: &Map, lines: &[LogLine], opts: &PlotOptions) -> RgbImage {
    let fig = Figure::new(plan, map, lines, opts);
    let base = background(plan, map, opts);
    let mut img = if fig.width == 0 || fig.height == 0 {
        RgbImage::new(fig.width, fig.height)
    } else {
        image::imageops::resize(&base, fig.width, fig.height, image::imageops::FilterType::Triangle)
    };
    let k = fig.k;

    // reference paths, faint
    draw(&mut img, LEG_RGB, 0.45, |m| {
        for l in &fig.legs {
            m.polyline(l, 0.5 * k);
        }
        for (c, r) in &fig.goals {
            m.ring(*c, *r, 0.5 * k);
        }
    });
    // the dock
    for (outline, berth, name, at) in &fig.docks {
        draw(&mut img, DOCK_RGB, 0.9, |m| {
            m.polyline(outline, 0.7 * k);
            if let Some(b) = berth {
                m.segment((b.0 - k, b.1 - k), (b.0 + k, b.1 + k), 0.5 * k);
                m.segment((b.0 - k, b.1 + k), (b.0 + k, b.1 - k), 0.5 * k);
            }
        });
        let ts = fig.text_scale();
        let w = name.chars().count() as f64 * 8.0 * ts as f64;
        text(&mut img, (at.0 - w / 2.0) as i64, at.1 as i64 + 2, name, DOCK_RGB, ts);
    }
    // the estimate, dashed, then the path with a dark edge so it reads on
    // bright water
    draw(&mut img, ESTIMATE_RGB, 0.85, |m| {
        for l in dashes(&fig.estimate, 2.5 * k, 1.5 * k) {
            m.polyline(&l, 0.6 * k);
        }
    });
    draw(&mut img, OUTLINE_RGB, 0.55, |m| {
        for l in &fig.path {
            m.polyline(l, fig.path_width() + 2.0);
        }
    });
    draw(&mut img, PATH_RGB, 1.0, |m| {
        for l in &fig.path {
            m.polyline(l, fig.path_width());
        }
    });
    if let Some(s) = fig.start {
        draw(&mut img, [255, 255, 255], 1.0, |m| {
            m.ring(s, fig.dot_radius() + 0.5, 0.35 * k)
        });
    }
    // markers on top: fixes, then collisions
    // (one mask per layer, however many markers: a long run stays cheap)
    draw(&mut img, OUTLINE_RGB, 0.8, |m| {
        fig.fixes.iter().for_each(|&c| m.disc(c, fig.dot_radius() + 1.0))
    });
    draw(&mut img, FIX_RGB, 1.0, |m| {
        fig.fixes.iter().for_each(|&c| m.disc(c, fig.dot_radius()))
    });
    draw(&mut img, OUTLINE_RGB, 0.8, |m| {
        fig.collisions
            .iter()
            .for_each(|&c| m.diamond(c, fig.diamond_radius() + 1.5))
    });
    draw(&mut img, COLLISION_RGB, 1.0, |m| {
        fig.collisions.iter().for_each(|&c| m.diamond(c, fig.diamond_radius()))
    });
    legend_png(&mut img, &fig);
    scale_bar_png(&mut img, &fig);
    img
}

/// The overhead image, under the TSUM veil when asked (native size).
fn background(plan: &Plan, map: &Map, opts: &PlotOptions) -> RgbImage {
    let base = base_image(map);
    if opts.tsum && plan.tsum.width > 0 && plan.tsum.height > 0 {
        let veiled = crate::tsum::heatmap(&plan.tsum, &base);
        if veiled.dimensions() == base.dimensions() || base.width() == 0 || base.height() == 0 {
            veiled
        } else {
            image::imageops::resize(
                &veiled,
                base.width(),
                base.height(),
                image::imageops::FilterType::Triangle,
            )
        }
    } else {
        base
    }
}

/// Legend geometry: top-left panel, one row per entry.
struct LegendLayout {
    x: f64,
    y: f64,
    w: f64,
    row: f64,
    pad: f64,
    swatch: f64,
}

fn legend_layout(fig: &Figure) -> LegendLayout {
    let ts = fig.text_scale() as f64;
    let row = 11.0 * ts;
    let pad = 4.0 * ts;
    let swatch = 14.0 * ts;
    let longest = fig.legend().iter().map(|(_, s)| s.len()).max().unwrap_or(0) as f64;
    let w = pad * 3.0 + swatch + longest * 8.0 * ts;
    LegendLayout {
        x: 6.0,
        y: 6.0,
        w,
        row,
        pad,
        swatch,
    }
}

fn legend_png(img: &mut RgbImage, fig: &Figure) {
    let rows = fig.legend();
    let l = legend_layout(fig);
    let h = l.pad * 2.0 + l.row * rows.len() as f64;
    draw(img, [10, 14, 20], 0.6, |m| m.rect(l.x, l.y, l.x + l.w, l.y + h));
    let ts = fig.text_scale();
    for (i, (sw, words)) in rows.iter().enumerate() {
        let cy = l.y + l.pad + l.row * (i as f64 + 0.5);
        let (x0, x1) = (l.x + l.pad, l.x + l.pad + l.swatch);
        match *sw {
            Swatch::Line(c, dashed) => draw(img, c, 1.0, |m| {
                let line = vec![(x0, cy), (x1, cy)];
                if dashed {
                    for d in dashes(&[line], 2.5 * ts as f64 * 1.5, 1.5 * ts as f64 * 1.5) {
                        m.polyline(&d, 1.5 * ts as f64);
                    }
                } else {
                    m.polyline(&line, 2.0 * ts as f64);
                }
            }),
            Swatch::Dot => draw(img, FIX_RGB, 1.0, |m| m.disc(((x0 + x1) / 2.0, cy), 2.5 * ts as f64)),
            Swatch::Diamond => draw(img, COLLISION_RGB, 1.0, |m| {
                m.diamond(((x0 + x1) / 2.0, cy), 3.5 * ts as f64)
            }),
        }
        text(
            img,
            (x1 + l.pad) as i64,
            (cy - 4.0 * ts as f64) as i64,
            words,
            [240, 240, 240],
            ts,
        );
    }
}

fn scale_bar_png(img: &mut RgbImage, fig: &Figure) {
    let ts = fig.text_scale();
    let (metres, len) = fig.bar;
    let x0 = 10.0;
    let y = fig.height as f64 - 10.0 * ts as f64;
    draw(img, OUTLINE_RGB, 0.7, |m| {
        m.rect(x0 - 3.0, y - 4.0 * ts as f64, x0 + len + 3.0, y + 3.0)
    });
    draw(img, [255, 255, 255], 1.0, |m| {
        m.segment((x0, y), (x0 + len, y), 2.0);
        m.segment((x0, y - 3.0 * ts as f64), (x0, y), 2.0);
        m.segment((x0 + len, y - 3.0 * ts as f64), (x0 + len, y), 2.0);
    });
    text(
        img,
        (x0 + len + 6.0) as i64,
        (y - 8.0 * ts as f64) as i64,
        &format!("{metres} m"),
        [255, 255, 255],
        ts,
    );
}

fn rgb(c: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

fn points(pts: &[P]) -> String {
    let mut s = String::new();
    for (i, p) in pts.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        let _ = write!(s, "{:.2},{:.2}", p.0, p.1);
    }
    s
}

/// The figure as a self-contained SVG document in the PNG's pixel frame.
pub fn trajectory_svg(plan: &Plan, map: &Map, lines: &[LogLine], opts: &PlotOptions) -> String {
    let fig = Figure::new(plan, map, lines, opts);
    let k = fig.k;
    let (w, h) = (fig.width, fig.height);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="monospace">"#
    );
    let _ = writeln!(
        s,
        "<title>{}</title>",
        escape(&format!("{} on {}", plan.mission.name, map.name))
    );
    match png_bytes(&background(plan, map, opts)) {
        Ok(bytes) => {
            let b64 = base64::engine::general_purpose::STANDARD.encode(bytes);
            let _ = writeln!(
                s,
                r#"<image class="overhead" x="0" y="0" width="{w}" height="{h}" preserveAspectRatio="none" href="data:image/png;base64,{b64}" xlink:href="data:image/png;base64,{b64}"/>"#
            );
        }
        Err(_) => {
            let _ = writeln!(
                s,
                r##"<rect class="overhead" width="{w}" height="{h}" fill="#23404e"/>"##
            );
        }
    }
    let _ = writeln!(
        s,
        r#"<g class="legs" fill="none" stroke="{}" stroke-opacity="0.45" stroke-width="{:.2}" stroke-linejoin="round">"#,
        rgb(LEG_RGB),
        0.5 * k
    );
    for l in fig.legs.iter().filter(|l| l.len() > 1) {
        let _ = writeln!(s, r#"<polyline points="{}"/>"#, points(l));
    }
    for ((x, y), r) in &fig.goals {
        let _ = writeln!(s, r#"<circle cx="{x:.2}" cy="{y:.2}" r="{r:.2}"/>"#);
    }
    s.push_str("</g>\n");
    for (outline, berth, name, at) in &fig.docks {
        let _ = writeln!(
            s,
            r#"<g class="dock" stroke="{c}" fill="none" stroke-width="{sw:.2}">"#,
            c = rgb(DOCK_RGB),
            sw = 0.7 * k
        );
        if outline.len() > 1 {
            let _ = writeln!(s, r#"<polyline points="{}"/>"#, points(outline));
        }
        if let Some((bx, by)) = berth {
            let _ = writeln!(
                s,
                r#"<path d="M{:.2} {:.2}L{:.2} {:.2}M{:.2} {:.2}L{:.2} {:.2}" stroke-width="{:.2}"/>"#,
                bx - k,
                by - k,
                bx + k,
                by + k,
                bx - k,
                by + k,
                bx + k,
                by - k,
                0.5 * k
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{:.2}" y="{:.2}" text-anchor="middle" fill="{}" stroke="none" font-size="{}">{}</text>"#,
            at.0,
            at.1 + 10.0 * fig.text_scale() as f64,
            rgb(DOCK_RGB),
            8 * fig.text_scale(),
            escape(name)
        );
        s.push_str("</g>\n");
    }
    for l in fig.estimate.iter().filter(|l| l.len() > 1) {
        let _ = writeln!(
            s,
            r#"<polyline class="estimate" points="{}" fill="none" stroke="{}" stroke-opacity="0.85" stroke-width="{:.2}" stroke-dasharray="{:.2} {:.2}"/>"#,
            points(l),
            rgb(ESTIMATE_RGB),
            0.6 * k,
            2.5 * k,
            1.5 * k
        );
    }
    for l in fig.path.iter().filter(|l| l.len() > 1) {
        let _ = writeln!(
            s,
            r#"<polyline class="path-edge" points="{p}" fill="none" stroke="{e}" stroke-opacity="0.55" stroke-width="{ew:.2}" stroke-linejoin="round"/>"#,
            p = points(l),
            e = rgb(OUTLINE_RGB),
            ew = fig.path_width() + 2.0
        );
        let _ = writeln!(
            s,
            r#"<polyline class="path" points="{p}" fill="none" stroke="{c}" stroke-width="{w:.2}" stroke-linejoin="round" stroke-linecap="round"/>"#,
            p = points(l),
            c = rgb(PATH_RGB),
            w = fig.path_width()
        );
    }
    if let Some((x, y)) = fig.start {
        let _ = writeln!(
            s,
            r#"<circle class="start" cx="{x:.2}" cy="{y:.2}" r="{:.2}" fill="none" stroke="white" stroke-width="{:.2}"/>"#,
            fig.dot_radius() + 0.5,
            0.35 * k
        );
    }
    for (x, y) in &fig.fixes {
        let _ = writeln!(
            s,
            r#"<circle class="fix" cx="{x:.2}" cy="{y:.2}" r="{:.2}" fill="{}" stroke="{}" stroke-opacity="0.8"/>"#,
            fig.dot_radius(),
            rgb(FIX_RGB),
            rgb(OUTLINE_RGB)
        );
    }
    for (x, y) in &fig.collisions {
        let r = fig.diamond_radius();
        let _ = writeln!(
            s,
            r#"<path class="collision" d="M{x:.2} {:.2}L{:.2} {y:.2}L{x:.2} {:.2}L{:.2} {y:.2}Z" fill="{}" stroke="{}" stroke-opacity="0.8" stroke-width="1.5"/>"#,
            y - r,
            x + r,
            y + r,
            x - r,
            rgb(COLLISION_RGB),
            rgb(OUTLINE_RGB)
        );
    }
    legend_svg(&mut s, &fig);
    let ts = fig.text_scale() as f64;
    let (metres, len) = fig.bar;
    let (x0, y) = (10.0, h as f64 - 10.0 * ts);
    let _ = writeln!(
        s,
        r#"<g class="scale-bar" stroke="white" stroke-width="2"><path d="M{x0} {:.2}V{y:.2}H{:.2}V{:.2}" fill="none"/><text x="{:.2}" y="{y:.2}" fill="white" stroke="none" font-size="{}">{metres} m</text></g>"#,
        y - 3.0 * ts,
        x0 + len,
        y - 3.0 * ts,
        x0 + len + 6.0,
        8.0 * ts
    );
    s.push_str("</svg>\n");
    s
}

fn legend_svg(s: &mut String, fig: &Figure) {
    let rows = fig.legend();
    let l = legend_layout(fig);
    let ts = fig.text_scale() as f64;
    let h = l.pad * 2.0 + l.row * rows.len() as f64;
    let _ = writeln!(
        s,
        r##"<g class="legend"><rect x="{}" y="{}" width="{:.2}" height="{:.2}" fill="#0a0e14" fill-opacity="0.6"/>"##,
        l.x, l.y, l.w, h
    );
    for (i, (sw, words)) in rows.iter().enumerate() {
        let cy = l.y + l.pad + l.row * (i as f64 + 0.5);
        let (x0, x1) = (l.x + l.pad, l.x + l.pad + l.swatch);
        let mid = (x0 + x1) / 2.0;
        match *sw {
            Swatch::Line(c, dashed) => {
                let dash = if dashed {
                    format!(r#" stroke-dasharray="{:.1} {:.1}""#, 3.75 * ts, 2.25 * ts)
                } else {
                    String::new()
                };
                let _ = writeln!(
                    s,
                    r#"<line x1="{x0:.2}" y1="{cy:.2}" x2="{x1:.2}" y2="{cy:.2}" stroke="{}" stroke-width="{:.1}"{dash}/>"#,
                    rgb(c),
                    2.0 * ts
                );
            }
            Swatch::Dot => {
                let _ = writeln!(
                    s,
                    r#"<circle cx="{mid:.2}" cy="{cy:.2}" r="{:.1}" fill="{}"/>"#,
                    2.5 * ts,
                    rgb(FIX_RGB)
                );
            }
            Swatch::Diamond => {
                let r = 3.5 * ts;
                let _ = writeln!(
                    s,
                    r#"<path d="M{mid:.2} {:.2}L{:.2} {cy:.2}L{mid:.2} {:.2}L{:.2} {cy:.2}Z" fill="{}"/>"#,
                    cy - r,
                    mid + r,
                    cy + r,
                    mid - r,
                    rgb(COLLISION_RGB)
                );
            }
        }
        let _ = writeln!(
            s,
            r##"<text x="{:.2}" y="{:.2}" fill="#f0f0f0" font-size="{:.0}">{}</text>"##,
            x1 + l.pad,
            cy + 3.0 * ts,
            9.0 * ts,
            escape(words)
        );
    }
    s.push_str("</g>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: (f64, f64, f64, f64) = (0.0, 0.0, 100.0, 100.0);

    #[test]
    fn runs_break_at_missing_points_and_clip_at_the_frame() {
        let pts = [
            Some((10.0, 10.0)),
            Some((20.0, 10.0)),
            None,
            Some((30.0, 30.0)),
            Some((40.0, 30.0)),
        ];
        assert_eq!(
            runs(&pts, R),
            vec![vec![(10.0, 10.0), (20.0, 10.0)], vec![(30.0, 30.0), (40.0, 30.0)]]
        );
        // leaving and re-entering the frame makes two runs, cut at the edge
        let pts = [Some((50.0, 50.0)), Some((150.0, 50.0)), Some((50.0, 60.0))];
        let r = runs(&pts, R);
        assert_eq!(r.len(), 2, "{r:?}");
        assert_eq!(r[0], vec![(50.0, 50.0), (100.0, 50.0)]);
        assert_eq!(r[1].last(), Some(&(50.0, 60.0)));
        assert!((r[1][0].0 - 100.0).abs() < 1e-9);
        // a segment wholly outside draws nothing; a lone point is a run of one
        assert!(runs(&[Some((-5.0, -5.0)), Some((-9.0, 200.0))], R).is_empty());
        assert_eq!(runs(&[Some((5.0, 5.0))], R), vec![vec![(5.0, 5.0)]]);
        assert!(runs(&[], R).is_empty());
    }

    #[test]
    fn dashes_alternate_along_the_length() {
        let d = dashes(&[vec![(0.0, 0.0), (10.0, 0.0)]], 2.0, 2.0);
        let starts: Vec<f64> = d.iter().map(|l| l[0].0).collect();
        assert_eq!(starts, vec![0.0, 4.0, 8.0]);
        assert!(d.iter().all(|l| (l[l.len() - 1].0 - l[0].0 - 2.0).abs() < 1e-9));
    }

    #[test]
    fn big_maps_get_a_smaller_scale() {
        let mut map = Map::load(std::path::Path::new("maps/lake")).unwrap();
        let opts = PlotOptions { scale: 6, tsum: false };
        assert_eq!(opts.k(&map), 6.0);
        map.size_px = (1000, 800);
        assert_eq!(opts.k(&map), 4.0);
        map.size_px = (9000, 10);
        assert_eq!(opts.k(&map), 1.0);
        map.size_px = (0, 0);
        assert_eq!(PlotOptions { scale: 0, tsum: false }.k(&map), 1.0);
    }

    #[test]
    fn nice_lengths_are_round() {
        assert_eq!(nice_length(22.4), 20.0);
        assert_eq!(nice_length(7.0), 5.0);
        assert_eq!(nice_length(0.3), 0.2);
        assert_eq!(nice_length(f64::NAN), 1.0);
    }
}
