//! Run reports: the JSONL log and summary (`log`), the trajectory plot over
//! the map in PNG and SVG (`plot`), and the self-contained HTML report
//! (`html`), and the bar chart of an evaluation table (`chart`). The
//! executor fills the log types; everything here only reads them.

pub mod chart;
pub mod html;
pub mod log;
pub mod plot;

use crate::map::Map;
use crate::plan::Plan;
use log::{LogLine, Summary};
use plot::PlotOptions;
use std::io;
use std::path::Path;

/// Writes `trajectory.png`, `trajectory.svg` and `report.html` into `dir`
/// (created if missing), with the default plot options. The executor writes
/// `log.jsonl` and `summary.json` itself.
pub fn write_outputs(dir: &Path, plan: &Plan, map: &Map, summary: &Summary, lines: &[LogLine]) -> io::Result<()> {
    write_outputs_with(dir, plan, map, summary, lines, &PlotOptions::default())
}

/// [`write_outputs`] with chosen plot options (scale, TSUM overlay).
pub fn write_outputs_with(
    dir: &Path,
    plan: &Plan,
    map: &Map,
    summary: &Summary,
    lines: &[LogLine],
    opts: &PlotOptions,
) -> io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let png = plot::png_bytes(&plot::trajectory_png(plan, map, lines, opts))?;
    std::fs::write(dir.join("trajectory.png"), &png)?;
    std::fs::write(dir.join("trajectory.svg"), plot::trajectory_svg(plan, map, lines, opts))?;
    std::fs::write(dir.join("report.html"), html::report(plan, map, summary, lines, &png))
}
