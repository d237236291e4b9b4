//! The charts of an evaluation table: the bar chart of TCR per task type,
//! one bar per method, with the paper's Table I figure for the same method
//! as a black tick where the paper has one; and each method's mean TCR
//! against the GPS fixes it takes (`fixes_chart`).

use crate::map::render::text;
use crate::mission::generate::TaskType;
use crate::policy::eval::{PAPER_TCR, Table};
use image::{Rgb, RgbImage};

/// One colour per method (matplotlib's tab10): at least as many as
/// `guidec eval` has methods, so no two bars of a default table share one.
const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

fn fill(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    for y in y0.max(0)..y1.min(h) {
        for x in x0.max(0)..x1.min(w) {
            img.put_pixel(x as u32, y as u32, Rgb(c));
        }
    }
}

/// Draws the chart.
pub fn tcr_chart(table: &Table) -> RgbImage {
    let mut methods: Vec<&str> = Vec::new();
    for r in &table.rows {
        if !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    let (w, h) = (1200u32, 560u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let (left, right, top, bottom) = (60i64, 20i64, 50i64, 90i64);
    let plot_h = h as i64 - top - bottom;
    let y_of = |tcr: f64| top + plot_h - (tcr.clamp(0.0, 1.0) * plot_h as f64).round() as i64;
    for k in 0..=10 {
        let y = y_of(k as f64 / 10.0);
        fill(&mut img, left, y, w as i64 - right, y + 1, [225, 225, 225]);
        text(&mut img, 8, y - 4, &format!("{:>3}", k * 10), [80, 80, 80], 1);
    }
    text(
        &mut img,
        left,
        16,
        "TCR % per task type (ticks: the paper's Table I)",
        [30, 30, 30],
        2,
    );
    let groups = TaskType::ALL.len() as i64;
    let group_w = (w as i64 - left - right) / groups;
    let bar_w = ((group_w - 16) / methods.len().max(1) as i64).max(2);
    for (t, task) in TaskType::ALL.iter().enumerate() {
        let gx = left + t as i64 * group_w + 8;
        for (m, method) in methods.iter().enumerate() {
            let Some(r) = table
                .rows
                .iter()
                .find(|r| r.method == *method && r.task_type == task.as_str())
            else {
                continue;
            };
            let x = gx + m as i64 * bar_w;
            let c = PALETTE[m % PALETTE.len()];
            fill(&mut img, x, y_of(r.tcr), x + bar_w - 2, y_of(0.0), c);
            if let Some((_, paper)) = PAPER_TCR.iter().find(|(name, _)| name == method) {
                let y = y_of(paper[t] / 100.0);
                fill(&mut img, x - 1, y - 1, x + bar_w - 1, y + 2, [0, 0, 0]);
            }
        }
        text(&mut img, gx, h as i64 - bottom + 8, task.as_str(), [30, 30, 30], 1);
    }
    for (m, method) in methods.iter().enumerate() {
        let x = left + (m as i64 % 6) * 180;
        let y = h as i64 - 50 + (m as i64 / 6) * 20;
        fill(&mut img, x, y, x + 14, y + 10, PALETTE[m % PALETTE.len()]);
        text(&mut img, x + 20, y + 1, method, [30, 30, 30], 1);
    }
    img
}

/// Each method's mean over the task types of its table rows: (TCR as a
/// fraction, GPS fixes per episode), in first-seen order.
pub fn method_means(table: &Table) -> Vec<(String, f64, f64)> {
    let mut out: Vec<(String, f64, f64, usize)> = Vec::new();
    for r in &table.rows {
        match out.iter_mut().find(|m| m.0 == r.method) {
            Some(m) => {
                m.1 += r.tcr;
                m.2 += r.gps_fixes;
                m.3 += 1;
            }
            None => out.push((r.method.clone(), r.tcr, r.gps_fixes, 1)),
        }
    }
    out.into_iter()
        .map(|(m, t, f, n)| (m, t / n as f64, f / n as f64))
        .collect()
}

/// Where `fixes_chart` puts a method's point: pixel (x, y) of (fixes per
/// episode, TCR fraction) on a chart whose axes end at `max_fixes` and
/// start at `min_tcr`.
fn fixes_point(fixes: f64, tcr: f64, max_fixes: f64, min_tcr: f64) -> (i64, i64) {
    let (w, h) = (FIXES_W as i64, FIXES_H as i64);
    let (left, right, top, bottom) = FIXES_MARGINS;
    let x = left + ((fixes / max_fixes).clamp(0.0, 1.0) * (w - left - right) as f64).round() as i64;
    let y_frac = ((tcr - min_tcr) / (1.0 - min_tcr)).clamp(0.0, 1.0);
    let y = top + (h - top - bottom) - (y_frac * (h - top - bottom) as f64).round() as i64;
    (x, y)
}

const FIXES_W: u32 = 900;
const FIXES_H: u32 = 560;
/// Left, right, top, bottom.
const FIXES_MARGINS: (i64, i64, i64, i64) = (70, 40, 50, 60);
const FIXES_TITLE: &str = "mean TCR % against GPS fixes per episode";

/// The trade the paper is about: each method's mean TCR against the GPS
/// fixes it takes per episode, both averaged over the task types of the
/// table, one labelled point per method. Up and to the left is better;
/// a method above and left of another completes more with fewer fixes.
pub fn fixes_chart(table: &Table) -> RgbImage {
    let means = method_means(table);
    let mut img = RgbImage::from_pixel(FIXES_W, FIXES_H, Rgb([255, 255, 255]));
    let (left, right, top, bottom) = FIXES_MARGINS;
    let (w, h) = (FIXES_W as i64, FIXES_H as i64);
    // axes: fixes from 0 to the next multiple of 10 above the largest;
    // TCR from the decade below the smallest to 100 %
    let max_fixes = (means.iter().map(|m| m.2).fold(0.0, f64::max) / 10.0).floor() * 10.0 + 10.0;
    let min_tcr = (means.iter().map(|m| m.1).fold(1.0, f64::min) * 10.0 - 1e-9)
        .floor()
        .clamp(0.0, 9.0)
        / 10.0;
    let decades = ((1.0 - min_tcr) * 10.0).round() as i64;
    for k in 0..=decades * 2 {
        let tcr = min_tcr + k as f64 * 0.05;
        let (_, y) = fixes_point(0.0, tcr, max_fixes, min_tcr);
        fill(&mut img, left, y, w - right, y + 1, [225, 225, 225]);
        text(&mut img, 8, y - 4, &format!("{:>5.1}", tcr * 100.0), [80, 80, 80], 1);
    }
    let x_ticks = (max_fixes / 10.0).round() as i64;
    let step = if x_ticks > 10 { (x_ticks + 9) / 10 } else { 1 };
    for k in (0..=x_ticks).step_by(step as usize) {
        let (x, _) = fixes_point(k as f64 * 10.0, min_tcr, max_fixes, min_tcr);
        fill(&mut img, x, top, x + 1, h - bottom, [235, 235, 235]);
        text(&mut img, x - 8, h - bottom + 8, &format!("{}", k * 10), [80, 80, 80], 1);
    }
    text(&mut img, left, 16, FIXES_TITLE, [30, 30, 30], 2);
    text(
        &mut img,
        left,
        h - 24,
        "GPS fixes per episode (mean over task types); up and left is better",
        [60, 60, 60],
        1,
    );
    let points: Vec<(i64, i64)> = means
        .iter()
        .map(|(_, tcr, fixes)| fixes_point(*fixes, *tcr, max_fixes, min_tcr))
        .collect();
    // every square is an obstacle for the labels, and each placed label too
    let mut taken: Vec<[i64; 4]> = points.iter().map(|&(x, y)| [x - 5, y - 5, x + 6, y + 6]).collect();
    // and the title (scale 2: 16 px a character)
    taken.push([left - 2, 14, left + 16 * FIXES_TITLE.len() as i64 + 2, 34]);
    for (m, ((method, tcr, fixes), &(x, y))) in means.iter().zip(&points).enumerate() {
        let c = PALETTE[m % PALETTE.len()];
        fill(&mut img, x - 4, y - 4, x + 5, y + 5, c);
        let label = format!("{method} {:.1} % / {fixes:.1}", tcr * 100.0);
        let (lx, ly) = label_place(&taken, x, y, 8 * label.len() as i64, (w, h));
        taken.push([lx - 2, ly - 2, lx + 8 * label.len() as i64 + 2, ly + 10]);
        text(&mut img, lx, ly, &label, c, 1);
    }
    img
}

/// Where a label `width` pixels wide goes beside the point (x, y): right
/// of it, else left, on its line or up to three lines above or below, at
/// the first place that overlaps no rectangle in `taken` and stays inside
/// the image (`size`); on its line to the right (or left near the edge)
/// when every place is taken. Points of methods with close means (the
/// ones at 100 % TCR, say) would otherwise print their labels over each
/// other.
fn label_place(taken: &[[i64; 4]], x: i64, y: i64, width: i64, size: (i64, i64)) -> (i64, i64) {
    let (w, h) = size;
    let right = x + 10;
    let left = x - 10 - width;
    let fits = |lx: i64, ly: i64| {
        let b = [lx - 2, ly - 2, lx + width + 2, ly + 10];
        b[0] >= 0
            && b[2] <= w
            && b[1] >= 0
            && b[3] <= h
            && !taken
                .iter()
                .any(|t| b[0] < t[2] && t[0] < b[2] && b[1] < t[3] && t[1] < b[3])
    };
    for dy in [0, -12, 12, -24, 24, -36, 36] {
        for lx in [right, left] {
            if fits(lx, y - 4 + dy) {
                return (lx, y - 4 + dy);
            }
        }
    }
    (if right + width > w - 4 { left } else { right }, y - 4)
}

/// The training curve of `guidec train`: the mean return of recent
/// training episodes (top) and the greedy actor's evaluation TCR (bottom)
/// against environment steps.
pub fn curve_chart(title: &str, curve: &[crate::policy::train::CurvePoint]) -> RgbImage {
    let (w, h) = (900u32, 620u32);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let (left, right) = (80i64, 30i64);
    text(
        &mut img,
        left,
        12,
        &format!("{title}: training curve (environment steps)"),
        [30, 30, 30],
        2,
    );
    let max_step = curve.iter().map(|p| p.step).max().unwrap_or(1).max(1) as f64;
    let x_of = |s: u64| left + ((s as f64 / max_step) * (w as i64 - left - right) as f64).round() as i64;
    // (label, top, bottom, points)
    type Panel<'a> = (&'a str, i64, i64, Vec<(u64, f64)>);
    let panels: [Panel; 2] = [
        (
            "mean return, last 20 training episodes",
            50,
            300,
            curve.iter().map(|p| (p.step, p.train_return)).collect(),
        ),
        (
            "evaluation TCR %",
            350,
            590,
            curve
                .iter()
                .filter_map(|p| p.eval_tcr.map(|t| (p.step, t * 100.0)))
                .collect(),
        ),
    ];
    for (label, top, bottom, pts) in panels {
        let finite: Vec<f64> = pts.iter().map(|p| p.1).filter(|v| v.is_finite()).collect();
        let (mut lo, mut hi) = finite
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
        if label.starts_with("evaluation") {
            (lo, hi) = (0.0, 100.0);
        }
        if !lo.is_finite() || !hi.is_finite() {
            (lo, hi) = (0.0, 1.0);
        } else if hi - lo < 1e-9 {
            (lo, hi) = (lo - 1.0, hi + 1.0);
        }
        let y_of =
            |v: f64| bottom - (((v - lo) / (hi - lo)).clamp(0.0, 1.0) * (bottom - top - 20) as f64).round() as i64;
        for k in 0..=4 {
            let v = lo + (hi - lo) * k as f64 / 4.0;
            let y = y_of(v);
            fill(&mut img, left, y, w as i64 - right, y + 1, [225, 225, 225]);
            text(&mut img, 4, y - 4, &format!("{v:>8.0}"), [80, 80, 80], 1);
        }
        text(&mut img, left, top, label, [30, 30, 30], 1);
        fill(&mut img, left, bottom, w as i64 - right, bottom + 1, [120, 120, 120]);
        let mut prev: Option<(i64, i64)> = None;
        for (s, v) in pts {
            if !v.is_finite() {
                continue;
            }
            let (x, y) = (x_of(s), y_of(v));
            if let Some((px, py)) = prev {
                let n = (x - px).abs().max((y - py).abs()).max(1);
                for k in 0..=n {
                    let xi = px + (x - px) * k / n;
                    let yi = py + (y - py) * k / n;
                    fill(&mut img, xi - 1, yi - 1, xi + 1, yi + 1, PALETTE[0]);
                }
            }
            fill(&mut img, x - 2, y - 2, x + 3, y + 3, PALETTE[3]);
            prev = Some((x, y));
        }
    }
    text(
        &mut img,
        left,
        h as i64 - 18,
        &format!("0 .. {max_step:.0} steps"),
        [80, 80, 80],
        1,
    );
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: &str, task: &str, tcr: f64, fixes: f64) -> crate::policy::eval::Row {
        crate::policy::eval::Row {
            method: method.into(),
            task_type: task.into(),
            tcr,
            reward: 0.0,
            gps_fixes: fixes,
            collisions: 0.0,
            trials: 1,
        }
    }

    #[test]
    fn the_fixes_chart_puts_each_method_at_its_means() {
        let table = Table {
            rows: vec![
                row("g-sac", "waypoint", 1.0, 4.0),
                row("g-sac", "explore", 0.9, 30.0),
                row("heu", "waypoint", 1.0, 60.0),
                row("heu", "explore", 1.0, 40.0),
            ],
        };
        let means = method_means(&table);
        assert_eq!(means.len(), 2);
        assert_eq!(means[0].0, "g-sac");
        assert!((means[0].1 - 0.95).abs() < 1e-12 && (means[0].2 - 17.0).abs() < 1e-12);
        assert!((means[1].1 - 1.0).abs() < 1e-12 && (means[1].2 - 50.0).abs() < 1e-12);
        let img = fixes_chart(&table);
        // axes: fixes 0..60, TCR 90..100 %; g-sac's square in its colour
        // at (17, 95 %), HEU's at (50, 100 %)
        for (m, &(_, tcr, fixes)) in means.iter().enumerate() {
            let (x, y) = fixes_point(fixes, tcr, 60.0, 0.9);
            assert_eq!(img.get_pixel(x as u32, y as u32).0, PALETTE[m], "{m}");
        }
        let (x0, _) = fixes_point(0.0, 0.9, 60.0, 0.9);
        let (x1, _) = fixes_point(60.0, 0.9, 60.0, 0.9);
        let (xg, yg) = fixes_point(17.0, 0.95, 60.0, 0.9);
        let (_, y_top) = fixes_point(0.0, 1.0, 60.0, 0.9);
        let (_, y_bottom) = fixes_point(0.0, 0.9, 60.0, 0.9);
        assert_eq!(xg - x0, ((17.0 / 60.0) * (x1 - x0) as f64).round() as i64);
        assert_eq!(yg, (y_top + y_bottom) / 2);
    }

    /// Regression: the labels of methods with the same means (three at
    /// 100 % TCR) were printed over each other.
    #[test]
    fn labels_of_close_points_do_not_overlap() {
        let size = (FIXES_W as i64, FIXES_H as i64);
        let overlap = |a: &[i64; 4], b: &[i64; 4]| a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
        // alone, a label goes right of its point, on its line
        assert_eq!(label_place(&[[95, 95, 106, 106]], 100, 100, 120, size), (110, 96));
        // three points a few pixels apart, as fixes_chart places them:
        // every square first, then each label in turn
        let points = [(300, 100), (306, 100), (300, 104)];
        let mut taken: Vec<[i64; 4]> = points.iter().map(|&(x, y)| [x - 5, y - 5, x + 6, y + 6]).collect();
        for &(x, y) in &points {
            let (lx, ly) = label_place(&taken, x, y, 120, size);
            let bx = [lx - 2, ly - 2, lx + 122, ly + 10];
            assert!(
                taken.iter().all(|t| !overlap(&bx, t)),
                "{bx:?} overlaps one of {taken:?}"
            );
            assert!((ly - (y - 4)).abs() <= 36, "it stays near its point: {ly} for {y}");
            taken.push(bx);
        }
        // at the right edge the label goes to the left
        let c = label_place(&[], size.0 - 20, 300, 120, size);
        assert!(c.0 + 120 < size.0 - 20, "{c:?}");
    }

    /// Regression: with eight colours the ninth default method (`tracker`)
    /// was drawn in G-SAC's blue.
    #[test]
    fn every_default_method_gets_its_own_colour() {
        assert!(PALETTE.len() >= crate::policy::POLICY_NAMES.len());
        for (i, a) in PALETTE.iter().enumerate() {
            assert!(PALETTE[..i].iter().all(|b| b != a), "colour {i} repeats");
        }
    }
}
