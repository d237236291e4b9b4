//! A GeoJSON file of arbitrary bytes named by a valid map: loading must
//! never panic; its problems must be diagnostics on the GeoJSON file whose
//! spans lie inside its text, with one diagnostic on the map file saying
//! so; and features that load must lie on the map, with finite geometry.
#![no_main]

use guidec::map::geometry::Shape;
use guidec::map::{Map, MapError};
use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::OnceLock;

const MAP: &str = "name: t\nsize_px: [224, 224]\nresolution: 0.5\norigin: { lat: 25.7, lon: -80.3 }\n\
                   water: [[10, 10], [100, 10], [100, 100], [10, 100]]\n\
                   features:\n  - name: spout\n    kind: fountain\n    circle: { center: [30, 70], radius: 2 }\n\
                   geojson: f.geojson\n";

fn dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("guidec-fuzz-geojson-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("temp dir");
        std::fs::write(d.join("map.yaml"), MAP).expect("map.yaml");
        d
    })
}

fuzz_target!(|data: &[u8]| {
    let d = dir();
    std::fs::write(d.join("f.geojson"), data).expect("write the GeoJSON");
    match Map::load(d) {
        Ok(m) => {
            let e = m.extent();
            for f in &m.features {
                let b = f.shape.bbox();
                assert!(b.min.is_finite() && b.max.is_finite(), "{f:?}");
                assert!(b.max.x >= 0.0 && b.max.y >= 0.0 && b.min.x <= e.x && b.min.y <= e.y, "{f:?}");
                if let Shape::Polygon { points } = &f.shape {
                    assert!(points.len() >= 3, "{f:?}");
                }
            }
        }
        Err(MapError::Invalid {
            diagnostics, related, ..
        }) => {
            assert_eq!(diagnostics.len(), 1, "{diagnostics:?}");
            assert!(diagnostics[0].message.starts_with("f.geojson has "), "{diagnostics:?}");
            assert_eq!(related.len(), 1);
            let r = &related[0];
            assert!(!r.diagnostics.is_empty());
            let len = r.text.len();
            for d in &r.diagnostics {
                for l in &d.labels {
                    assert!(l.span.start <= l.span.end && l.span.end <= len.max(1), "{d:?}");
                    assert!(r.text.is_char_boundary(l.span.start.min(len)), "{d:?}");
                }
            }
        }
        Err(e) => panic!("the map failed as {e}"),
    }
});
