//! Run reports: the JSONL log and summary (`log`), the trajectory plot over
//! the map in PNG and SVG (`plot`), and the self-contained HTML report
//! (`html`). The executor fills the log types; everything here only reads
//! them.

pub mod chart;
pub mod log;
