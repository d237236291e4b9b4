//! A plan body (the JSON inside a plan file) of arbitrary text, with
//! consistent digests, as a hand-edited or foreign plan would have: loading
//! must refuse it with a reason or give a plan, and a plan that loads and
//! matches the lake runs up to 60 s in the simulator with the tracker, none
//! of which may panic. The digests only catch corruption; they are no
//! guarantee the body was written by `guidec compile`.
#![no_main]

use guidec::exec::sim::SimTarget;
use guidec::exec::{self, RunOptions};
use guidec::map::Map;
use guidec::plan::Plan;
use guidec::policy::tracker::{Tracker, TrackerConfig};
use guidec::world::WorldConfig;
use libfuzzer_sys::fuzz_target;
use std::path::Path;
use std::sync::OnceLock;

fn lake() -> &'static Map {
    static MAP: OnceLock<Map> = OnceLock::new();
    MAP.get_or_init(|| Map::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps/lake")).expect("the lake"))
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(mut plan) = serde_json::from_str::<Plan>(text) else { return };
    let (w, h) = (plan.tsum.width as usize, plan.tsum.height as usize);
    if w.saturating_mul(h) > 256 * 256 {
        return;
    }
    // the TSUM's values travel as a tensor beside the body
    plan.tsum.values = (0..w * h).map(|i| 0.5 + (i % 7) as f32).collect();
    let Ok(bytes) = plan.to_bytes() else { return };
    let plan = match Plan::from_bytes("fuzz.guide", &bytes) {
        Ok(p) => p,
        Err(e) => {
            assert!(!e.to_string().is_empty());
            return;
        }
    };
    let map = lake();
    if plan.check_map("fuzz.guide", map).is_err() {
        return;
    }
    let start = plan.start_pose(map);
    let Ok(mut target) = SimTarget::new(map, start, 1, WorldConfig::calm(), false) else { return };
    let mut policy = Tracker::new(TrackerConfig::default());
    let opts = RunOptions {
        seed: 1,
        max_time_s: Some(60.0),
        ..RunOptions::default()
    };
    let _ = exec::execute(&plan, map, &mut target, &mut policy, &opts, &mut |_| Ok(()));
});
