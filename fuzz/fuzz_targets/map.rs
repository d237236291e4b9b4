//! A map file of arbitrary bytes: loading must never panic and must return
//! a map or diagnostics whose spans lie inside the text. A map that loads
//! must hold the format's bounds, and small ones are used the way a
//! mission uses them: named, checked against, planned over and given a
//! reference TSUM, none of which may panic either.
#![no_main]

use guidec::map::geometry::Vec2;
use guidec::map::{MAX_EXTENT_M, Map, MapError};
use guidec::mission::{self, CheckOptions, MapCache};
use guidec::plan::{Plan, TsumSource};
use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::Arc;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let len = text.len();
    let map = match Map::from_text("fuzz/map.yaml".into(), text.to_string(), PathBuf::from("/nonexistent")) {
        Ok(m) => m,
        Err(MapError::Invalid { diagnostics, .. }) => {
            assert!(!diagnostics.is_empty());
            for d in &diagnostics {
                for l in &d.labels {
                    assert!(l.span.start <= l.span.end && l.span.end <= len.max(1), "{d:?}");
                }
            }
            return;
        }
        Err(e) => panic!("a map from text failed as {e}"),
    };
    let e = map.extent();
    assert!(e.x > 0.0 && e.y > 0.0 && e.x <= MAX_EXTENT_M && e.y <= MAX_EXTENT_M);
    for p in [Vec2::new(0.0, 0.0), e * 0.5, e, Vec2::new(-1.0, e.y + 1.0)] {
        let c = map.clearance(p);
        assert!(c.is_finite() && c >= 0.0);
        assert!(map.depth_at(p).is_finite());
    }
    // the grids and the planner on maps small enough to run each input fast
    let (w, h) = map.size_px;
    if e.x * e.y > 200.0 * 200.0 || (w as usize) * (h as usize) > 256 * 256 {
        return;
    }
    let map = Arc::new(map);
    let names: Vec<String> = map.features.iter().map(|f| f.name.clone()).take(2).collect();
    let mut tasks = vec!["Explore the top-right quadrant.".to_string(), "Circle the perimeter.".to_string()];
    for n in &names {
        tasks.push(format!("Start at the {n}, go around the {n}, then return to the start."));
    }
    let mut maps = MapCache::default();
    for task in tasks {
        let opts = CheckOptions {
            map: Some(map.clone()),
            ..CheckOptions::default()
        };
        let c = mission::check_source("fuzz.mission", task.as_bytes(), None, &opts, &mut maps);
        if let Some(m) = c.mission {
            let plan = Plan::compile(m, &map, TsumSource::Reference);
            assert!(plan.tsum.values.iter().all(|v| v.is_finite()));
        }
    }
});
