//! The bar chart of an evaluation table: TCR per task type, one bar per
//! method, with the paper's Table I figure for the same method as a black
//! tick where the paper has one.

use crate::map::render::text;
use crate::mission::generate::TaskType;
use crate::policy::eval::{PAPER_TCR, Table};
use image::{Rgb, RgbImage};

const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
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
