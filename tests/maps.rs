//! Maps: the shipped lake, generated lakes, the loader's diagnostics
//! (snapshots), GeoJSON features, bathymetry and the geodetic frame.

use guidec::diagnostic::render::{self, FileReport};
use guidec::map::geo::LatLon;
use guidec::map::geometry::Vec2;
use guidec::map::{FeatureKind, Lookup, Map, MapError, generate};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("guidec-maps-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn the_paper_lake_has_its_landmarks() {
    let m = Map::load(Path::new("maps/lake")).unwrap();
    assert_eq!((m.size_px, m.resolution), ((224, 224), 0.5));
    assert_eq!(m.extent(), Vec2::new(112.0, 112.0));
    for n in [
        "dock",
        "central fountain",
        "left fountain",
        "right fountain",
        "middle fountain",
        "pier",
    ] {
        assert!(matches!(m.lookup(n), Lookup::Feature(_)), "{n}");
    }
    assert!(matches!(m.lookup("the fountains"), Lookup::Group { members, .. } if members.len() == 3));
    assert!(matches!(m.lookup("the fountain"), Lookup::Ambiguous(v) if v.len() == 3));
    let berth = m.features[0].berth.unwrap();
    assert!(m.is_navigable(berth));
    assert!(m.depth.is_some());
    let img = image::open("maps/lake/overhead.png").unwrap();
    assert_eq!((img.width(), img.height()), (224, 224));
}

#[test]
fn generated_lakes_are_valid_and_deterministic() {
    for seed in 0..12u64 {
        let a = generate::lake(seed);
        let b = generate::lake(seed);
        assert_eq!(
            generate::map_yaml(&a),
            generate::map_yaml(&b),
            "seed {seed} not deterministic"
        );
        let dir = tmp(&format!("gen{seed}"));
        generate::write_folder(&a, &dir, seed).unwrap();
        let loaded = Map::load(&dir).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_eq!(loaded.features.len(), a.features.len());
        let fountains = loaded
            .features
            .iter()
            .filter(|f| f.kind == FeatureKind::Fountain)
            .count();
        assert!((1..=4).contains(&fountains), "seed {seed}: {fountains} fountains");
        assert_eq!(
            loaded.features.iter().filter(|f| f.kind == FeatureKind::Dock).count(),
            1
        );
        let dock = &loaded.features[0];
        assert!(
            loaded.is_navigable(dock.berth.unwrap()),
            "seed {seed}: berth not in open water"
        );
        for f in loaded.features.iter().filter(|f| f.kind.is_obstacle()) {
            assert!(
                loaded.water.contains(f.shape.center()),
                "seed {seed}: {} not in the lake",
                f.name
            );
            assert!(
                matches!(loaded.lookup(&f.name), Lookup::Feature(_)),
                "seed {seed}: {}",
                f.name
            );
        }
        // the depth survives the 8-bit image round trip
        let (ga, gb) = (a.depth.as_ref().unwrap(), loaded.depth.as_ref().unwrap());
        let worst = ga
            .values
            .iter()
            .zip(&gb.values)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-3, "seed {seed}: depth changed by {worst}");
        let png_a = std::fs::read(dir.join("overhead.png")).unwrap();
        generate::write_folder(&b, &dir, seed).unwrap();
        assert_eq!(
            png_a,
            std::fs::read(dir.join("overhead.png")).unwrap(),
            "seed {seed}: image not deterministic"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn depth_is_zero_on_land_and_bounded_in_water() {
    let m = Map::load(Path::new("maps/lake")).unwrap();
    assert_eq!(m.depth_at(Vec2::new(1.0, 1.0)), 0.0);
    let mid = m.depth_at(Vec2::new(56.0, 80.0));
    assert!(mid > 1.0 && mid <= m.max_depth() + 1e-9, "{mid}");
    assert!(m.depth_at(Vec2::new(56.0, 12.0)) < mid, "shallower near the shore");
}

#[test]
fn enu_round_trip_under_a_centimetre_anywhere_on_the_map() {
    let m = Map::load(Path::new("maps/lake")).unwrap();
    let f = m.frame();
    let mut worst: f64 = 0.0;
    for i in 0..=28 {
        for j in 0..=28 {
            let p = Vec2::new(i as f64 * 4.0, j as f64 * 4.0);
            worst = worst.max(f.to_local(f.to_geodetic(p)).dist(p));
        }
    }
    assert!(worst < 0.01, "worst round-trip error {worst} m");
    let sw = f.to_geodetic(Vec2::default());
    assert!((sw.lat - m.origin.lat).abs() < 1e-12 && (sw.lon - m.origin.lon).abs() < 1e-12);
}

fn invalid(name: &str, text: &str) -> FileReport {
    match Map::from_text(
        format!("{name}/map.yaml"),
        text.to_string(),
        PathBuf::from("/nonexistent"),
    ) {
        Ok(_) => panic!("{name} should be invalid"),
        Err(MapError::Invalid {
            source,
            diagnostics,
            related,
        }) => {
            assert!(related.is_empty(), "{related:?}");
            FileReport {
                path: source.path,
                text: source.text,
                diagnostics,
            }
        }
        Err(e) => panic!("{e}"),
    }
}

const HEADER: &str = "name: t\nsize_px: [224, 224]\nresolution: 0.5\norigin: { lat: 25.7, lon: -80.3 }\n";
const WATER: &str = "water: [[10, 10], [100, 10], [100, 100], [10, 100]]\n";

#[test]
fn map_validation_errors_are_snapshot_tested() {
    let cases = [
        ("syntax", "name: t\nwater: [[1, 2]\n".to_string()),
        ("missing-keys", "name: t\n".to_string()),
        (
            "bad-resolution",
            format!("name: t\nsize_px: [224, 224]\nresolution: -1\norigin: {{ lat: 25.7, lon: -80.3 }}\n{WATER}"),
        ),
        (
            "bowtie-water",
            format!("{HEADER}water: [[0, 0], [10, 10], [10, 0], [0, 10]]\n"),
        ),
        (
            "unknown-kind",
            format!(
                "{HEADER}{WATER}features:\n  - name: f\n    kind: fontain\n    circle: {{ center: [50, 50], radius: 2 }}\n"
            ),
        ),
        (
            "no-radius",
            format!("{HEADER}{WATER}features:\n  - name: f\n    kind: fountain\n    circle: {{ center: [50, 50] }}\n"),
        ),
        (
            "duplicate-name",
            format!(
                "{HEADER}{WATER}features:\n  - name: dock\n    kind: dock\n    point: [20, 20]\n  - name: pier\n    kind: buoy\n    aliases: [dock]\n    point: [30, 30]\n"
            ),
        ),
        ("unknown-key", format!("{HEADER}{WATER}featurs: []\n")),
        (
            "bad-origin",
            format!("name: t\nsize_px: [224, 224]\nresolution: 0.5\norigin: {{ lat: 125.7, lon: -80.3 }}\n{WATER}"),
        ),
        (
            "missing-depth-image",
            format!("{HEADER}depth: {{ image: nope.png, max_m: 5 }}\n{WATER}"),
        ),
        (
            "too-large",
            format!("name: t\nsize_px: [16384, 300]\nresolution: 100\norigin: {{ lat: 25.7, lon: -80.3 }}\n{WATER}"),
        ),
        (
            "fractional-size",
            format!("name: t\nsize_px: [224.5, 224]\nresolution: 0.5\norigin: {{ lat: 25.7, lon: -80.3 }}\n{WATER}"),
        ),
        (
            "water-off-map",
            format!("{HEADER}water: [[10, 10], [100, 10], [130, 100], [10, 100]]\n"),
        ),
        (
            "feature-off-map",
            format!(
                "{HEADER}{WATER}features:\n  - name: far buoy\n    kind: buoy\n    point: [400, 50]\n  - name: far island\n    kind: island\n    circle: {{ center: [120, 50], radius: 5 }}\n"
            ),
        ),
        (
            "berth-off-map",
            format!(
                "{HEADER}{WATER}features:\n  - name: dock\n    kind: dock\n    rect: {{ center: [50, 8], size: [4, 10] }}\n    berth: [50, -2]\n"
            ),
        ),
        (
            "bad-numbers",
            format!(
                "{HEADER}{WATER}features:\n  - name: dock\n    kind: dock\n    rect: {{ center: [50, 20], size: [4, 10], heading_deg: north }}\n  - name: fountain\n    kind: fountain\n    circle: {{ center: [50, 50], radius: 2 }}\n    outflow: strong\n"
            ),
        ),
        (
            "non-text-names",
            format!(
                "{HEADER}{WATER}features:\n  - name: 7\n    kind: buoy\n    point: [30, 30]\n  - name: buoy 8\n    kind: buoy\n    aliases: [eight, 8, [b8]]\n    point: [40, 40]\n"
            ),
        ),
    ];
    for (name, text) in cases {
        let r = invalid(name, &text);
        assert!(!r.diagnostics.is_empty());
        assert!(
            r.diagnostics.iter().all(|d| d.code.as_str() == "invalid-map"),
            "{name}: {:?}",
            r.diagnostics
        );
        let out: Vec<String> = r.diagnostics.iter().map(|d| render::human(&r, d, false)).collect();
        insta::assert_snapshot!(format!("map_{name}"), out.join("\n"));
    }
}

/// A feature cut by the map's edge loads (a dock's outer end past it, as on
/// a few procedural lakes); one wholly off it does not.
#[test]
fn features_may_reach_past_the_edge_but_not_lie_off_the_map() {
    let text = format!(
        "{HEADER}{WATER}features:\n  - name: dock\n    kind: dock\n    rect: {{ center: [50, 4], size: [4, 10] }}\n    berth: [50, 12]\n  - name: rock\n    kind: island\n    circle: {{ center: [113, 60], radius: 2 }}\n"
    );
    let m =
        Map::from_text("edge/map.yaml".into(), text, PathBuf::from("/nonexistent")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(m.features.len(), 2);
    let r = invalid(
        "off",
        &format!(
            "{HEADER}{WATER}features:\n  - name: rock\n    kind: island\n    circle: {{ center: [115, 60], radius: 2 }}\n"
        ),
    );
    assert_eq!(r.diagnostics.len(), 1);
    assert!(
        r.diagnostics[0].message.contains("`rock` is off the map"),
        "{:?}",
        r.diagnostics
    );
}

/// A mission naming a place on a map with no named features is told to
/// use coordinates, not handed an empty list of landmarks.
#[test]
fn a_map_without_landmarks_asks_for_coordinates() {
    use guidec::mission::{self, CheckOptions, MapCache};
    let map = Map::from_text(
        "bare/map.yaml".into(),
        format!("{HEADER}{WATER}"),
        PathBuf::from("/nonexistent"),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let opts = CheckOptions {
        map: Some(std::sync::Arc::new(map)),
        ..CheckOptions::default()
    };
    let c = mission::check_source(
        "bare.mission",
        b"Go to the dock.",
        None,
        &opts,
        &mut MapCache::default(),
    );
    assert!(c.mission.is_none());
    let out: Vec<String> = c
        .report
        .diagnostics
        .iter()
        .map(|d| render::human(&c.report, d, false))
        .collect();
    insta::assert_snapshot!(out.join("\n"));
}

#[test]
fn geojson_features_are_converted_to_local_metres() {
    let dir = tmp("geojson");
    let origin = LatLon { lat: 25.7, lon: -80.3 };
    let frame = guidec::map::geo::EnuFrame::new(origin);
    let c = frame.to_geodetic(Vec2::new(50.0, 60.0));
    let sq: Vec<LatLon> = [(20.0, 20.0), (30.0, 20.0), (30.0, 30.0), (20.0, 30.0), (20.0, 20.0)]
        .iter()
        .map(|&(x, y)| frame.to_geodetic(Vec2::new(x, y)))
        .collect();
    let ring: Vec<String> = sq.iter().map(|g| format!("[{}, {}]", g.lon, g.lat)).collect();
    let gj = format!(
        r#"{{"type": "FeatureCollection", "features": [
            {{"type": "Feature", "properties": {{"name": "spout", "kind": "fountain", "radius_m": 2.5, "outflow": 0.4, "aliases": ["qgis fountain"]}},
              "geometry": {{"type": "Point", "coordinates": [{}, {}]}}}},
            {{"type": "Feature", "properties": {{"name": "reeds", "kind": "island"}},
              "geometry": {{"type": "Polygon", "coordinates": [[{}]]}}}}
        ]}}"#,
        c.lon,
        c.lat,
        ring.join(", ")
    );
    std::fs::write(dir.join("features.geojson"), gj).unwrap();
    std::fs::write(
        dir.join("map.yaml"),
        format!("{HEADER}{WATER}geojson: features.geojson\n"),
    )
    .unwrap();
    let m = Map::load(&dir).unwrap();
    let spout = m.features.iter().find(|f| f.name == "spout").unwrap();
    assert!(spout.shape.center().dist(Vec2::new(50.0, 60.0)) < 0.01);
    assert_eq!(spout.kind, FeatureKind::Fountain);
    assert!(matches!(m.lookup("qgis fountain"), Lookup::Feature(_)));
    let reeds = m.features.iter().find(|f| f.name == "reeds").unwrap();
    assert!(reeds.shape.contains(Vec2::new(25.0, 25.0)));
    assert!(!m.is_navigable(Vec2::new(25.0, 25.0)));
    std::fs::write(dir.join("features.geojson"), "{ not json").unwrap();
    assert!(Map::load(&dir).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

/// A GeoJSON position `[lon, lat]` for local metres `(x, y)` on the test
/// header's frame.
fn lonlat(x: f64, y: f64) -> String {
    let g = guidec::map::geo::EnuFrame::new(LatLon { lat: 25.7, lon: -80.3 }).to_geodetic(Vec2::new(x, y));
    format!("[{:.9}, {:.9}]", g.lon, g.lat)
}

fn square(x: f64, y: f64, side: f64) -> String {
    let c = [(x, y), (x + side, y), (x + side, y + side), (x, y + side), (x, y)];
    let ring: Vec<String> = c.iter().map(|&(a, b)| lonlat(a, b)).collect();
    format!("[{}]", ring.join(", "))
}

/// A map folder whose `map.yaml` has `yaml_features` and names a GeoJSON
/// file holding `geojson`; the map's and the GeoJSON's diagnostics,
/// rendered with the folder's path as `t`.
fn load_with_geojson(name: &str, yaml_features: &str, geojson: &str) -> Result<Map, String> {
    let dir = tmp(&format!("gj-{name}"));
    std::fs::write(dir.join("f.geojson"), geojson).unwrap();
    std::fs::write(
        dir.join("map.yaml"),
        format!("{HEADER}{WATER}{yaml_features}geojson: f.geojson\n"),
    )
    .unwrap();
    let r = Map::load(&dir);
    let root = dir.display().to_string();
    let out = match r {
        Ok(m) => Ok(m),
        Err(MapError::Invalid {
            source,
            diagnostics,
            related,
        }) => {
            let main = FileReport {
                path: "t/map.yaml".into(),
                text: source.text,
                diagnostics,
            };
            let mut out = Vec::new();
            for r in std::iter::once(main).chain(related.into_iter().map(|mut r| {
                r.path = r.path.replace(&root, "t");
                r
            })) {
                for d in &r.diagnostics {
                    out.push(render::human(&r, d, false));
                }
            }
            Err(out.join("\n").replace(&root, "t"))
        }
        Err(e) => Err(e.to_string().replace(&root, "t")),
    };
    std::fs::remove_dir_all(&dir).ok();
    out
}

fn collection(features: &[String]) -> String {
    format!(
        "{{\"type\": \"FeatureCollection\", \"features\": [\n{}\n]}}\n",
        features.join(",\n")
    )
}

fn point(props: &str, x: f64, y: f64) -> String {
    format!(
        "{{\"type\": \"Feature\", \"properties\": {{{props}}}, \"geometry\": {{\"type\": \"Point\", \"coordinates\": {}}}}}",
        lonlat(x, y)
    )
}

fn with_geometry(props: &str, geometry: &str) -> String {
    format!("{{\"type\": \"Feature\", \"properties\": {{{props}}}, \"geometry\": {geometry}}}")
}

/// Every GeoJSON problem is a diagnostic on the GeoJSON file's own text,
/// and the map file's `geojson:` value says how many there are: nothing in
/// the file is dropped or changed without a word.
#[test]
fn geojson_problems_are_reported_in_the_geojson_file() {
    let spout = "features:\n  - name: spout\n    kind: fountain\n    circle: { center: [30, 70], radius: 2 }\n";
    let poly = |props: &str, coords: &str| {
        with_geometry(props, &format!("{{\"type\": \"Polygon\", \"coordinates\": {coords}}}"))
    };
    let cases: Vec<(&str, &str, String)> = vec![
        (
            "properties",
            "",
            collection(&[
                format!(
                    "{{\"type\": \"Feature\", \"geometry\": {{\"type\": \"Point\", \"coordinates\": {}}}}}",
                    lonlat(50.0, 50.0)
                ),
                point("\"kind\": \"buoy\"", 50.0, 50.0),
                point("\"name\": \"q\", \"kind\": \"fontain\"", 50.0, 50.0),
                point("\"name\": 42, \"kind\": \"buoy\"", 50.0, 50.0),
                point("\"name\": \"  \", \"kind\": \"buoy\"", 50.0, 50.0),
                point("\"name\": \"n\"", 50.0, 50.0),
            ]),
        ),
        (
            "values",
            "",
            collection(&[
                point("\"name\": \"a\", \"kind\": \"buoy\", \"radius_m\": \"big\"", 50.0, 50.0),
                point("\"name\": \"b\", \"kind\": \"buoy\", \"radius_m\": -1", 50.0, 50.0),
                point("\"name\": \"c\", \"kind\": \"fountain\", \"outflow\": 12", 50.0, 50.0),
                point(
                    "\"name\": \"d\", \"kind\": \"fountain\", \"outflow\": \"strong\"",
                    50.0,
                    50.0,
                ),
                point("\"name\": \"e\", \"kind\": \"buoy\", \"aliases\": \"x\"", 50.0, 50.0),
                point(
                    "\"name\": \"f\", \"kind\": \"buoy\", \"aliases\": [\"y\", 3]",
                    50.0,
                    50.0,
                ),
            ]),
        ),
        (
            "geometry",
            "",
            collection(&[
                "{\"type\": \"Feature\", \"properties\": {\"name\": \"a\", \"kind\": \"buoy\"}}".to_string(),
                with_geometry(
                    "\"name\": \"b\", \"kind\": \"obstacle\"",
                    &format!(
                        "{{\"type\": \"LineString\", \"coordinates\": [{}, {}]}}",
                        lonlat(50.0, 50.0),
                        lonlat(60.0, 60.0)
                    ),
                ),
                with_geometry(
                    "\"name\": \"c\", \"kind\": \"buoy\"",
                    "{\"type\": \"Point\", \"coordinates\": [-80.3]}",
                ),
                with_geometry(
                    "\"name\": \"d\", \"kind\": \"buoy\"",
                    "{\"type\": \"Point\", \"coordinates\": [200.0, 25.7]}",
                ),
                poly(
                    "\"name\": \"e\", \"kind\": \"island\"",
                    &format!("[{}, {}]", square(20.0, 20.0, 10.0), square(22.0, 22.0, 2.0)),
                ),
                poly(
                    "\"name\": \"f\", \"kind\": \"island\"",
                    &format!(
                        "[[{}, {}, {}]]",
                        lonlat(20.0, 20.0),
                        lonlat(30.0, 20.0),
                        lonlat(20.0, 20.0)
                    ),
                ),
                poly(
                    "\"name\": \"g\", \"kind\": \"island\"",
                    &format!(
                        "[[{}, {}, {}, {}]]",
                        lonlat(60.0, 20.0),
                        lonlat(80.0, 40.0),
                        lonlat(80.0, 20.0),
                        lonlat(60.0, 40.0)
                    ),
                ),
                poly(
                    "\"name\": \"h\", \"kind\": \"island\", \"radius_m\": 3",
                    &format!("[{}]", square(40.0, 40.0, 5.0)),
                ),
            ]),
        ),
        (
            "duplicates",
            spout,
            collection(&[
                point("\"name\": \"Spout\", \"kind\": \"fountain\"", 50.0, 50.0),
                point("\"name\": \"marker\", \"kind\": \"buoy\"", 60.0, 50.0),
                point(
                    "\"name\": \"north buoy\", \"kind\": \"buoy\", \"aliases\": [\"the marker\"]",
                    70.0,
                    50.0,
                ),
            ]),
        ),
        (
            "off-map",
            "",
            collection(&[
                point("\"name\": \"far\", \"kind\": \"buoy\"", 700.0, 50.0),
                poly(
                    "\"name\": \"away\", \"kind\": \"island\"",
                    &format!("[{}]", square(-40.0, 10.0, 5.0)),
                ),
            ]),
        ),
        (
            "not-a-collection",
            "",
            point("\"name\": \"a\", \"kind\": \"buoy\"", 50.0, 50.0),
        ),
        (
            "features-not-an-array",
            "",
            "{\"type\": \"FeatureCollection\", \"features\": {}}\n".to_string(),
        ),
        (
            "json-syntax",
            "",
            "{\"type\": \"FeatureCollection\",\n \"features\": [\n  {\"type\": \"Feature\",}\n ]}\n".to_string(),
        ),
        (
            "duplicate-key",
            "",
            collection(&[point(
                "\"name\": \"a\", \"kind\": \"buoy\", \"name\": \"b\"",
                50.0,
                50.0,
            )]),
        ),
    ];
    let mut out = Vec::new();
    for (name, yaml, gj) in &cases {
        let text = match load_with_geojson(name, yaml, gj) {
            Ok(_) => panic!("{name} should be invalid"),
            Err(t) => t,
        };
        out.push(format!("===== {name}\n{text}"));
    }
    insta::assert_snapshot!(out.join("\n"));
}

/// What GIS tools write loads: `null` for empty attribute cells, an
/// altitude after longitude and latitude, a byte-order mark, members the
/// map does not use (`id`, `bbox`, `crs`), and a ring left open.
#[test]
fn geojson_as_gis_tools_write_it_loads() {
    let open_ring = format!(
        "[[{}, {}, {}]]",
        lonlat(20.0, 20.0),
        lonlat(30.0, 20.0),
        lonlat(25.0, 30.0)
    );
    let gj = format!(
        "\u{feff}{{\"type\": \"FeatureCollection\", \"name\": \"features\", \"crs\": {{\"type\": \"name\", \"properties\": {{\"name\": \"urn:ogc:def:crs:OGC:1.3:CRS84\"}}}},\n\"features\": [\n{},\n{},\n{}\n]}}",
        point(
            "\"name\": \"spout\", \"kind\": \"fountain\", \"radius_m\": 2.5, \"outflow\": null, \"aliases\": null",
            50.0,
            60.0
        ),
        with_geometry(
            "\"name\": \"buoy 1\", \"kind\": \"buoy\", \"radius_m\": null, \"outflow\": null, \"aliases\": [\"red buoy\"], \"fid\": 7",
            &format!(
                "{{\"type\": \"Point\", \"coordinates\": [{}, 0.0]}}",
                lonlat(70.0, 70.0).trim_matches(['[', ']'])
            )
        ),
        with_geometry(
            "\"name\": \"reeds\", \"kind\": \"island\", \"radius_m\": null",
            &format!("{{\"type\": \"Polygon\", \"bbox\": [0, 0, 1, 1], \"coordinates\": {open_ring}}}")
        ),
    );
    let m = load_with_geojson("gis", "", &gj).unwrap_or_else(|e| panic!("{e}"));
    let spout = m.features.iter().find(|f| f.name == "spout").unwrap();
    assert!(spout.shape.center().dist(Vec2::new(50.0, 60.0)) < 0.01);
    assert_eq!(spout.outflow, 0.0);
    let buoy = m.features.iter().find(|f| f.name == "buoy 1").unwrap();
    assert!(buoy.shape.center().dist(Vec2::new(70.0, 70.0)) < 0.01);
    assert!(matches!(m.lookup("red buoy"), Lookup::Feature(f) if f.name == "buoy 1"));
    let reeds = m.features.iter().find(|f| f.name == "reeds").unwrap();
    assert!(matches!(&reeds.shape, guidec::map::geometry::Shape::Polygon { points } if points.len() == 3));
    assert!(!m.is_navigable(Vec2::new(25.0, 24.0)));
}

/// JSON the spanned reader refuses (here nesting deeper than its budget,
/// in a property the map ignores) is still read, by `serde_json`; its
/// problems are then reported at the start of the file.
#[test]
fn geojson_beyond_the_spanned_reader_is_read_without_spans() {
    let deep = format!("{}1{}", "[".repeat(40), "]".repeat(40));
    let good = collection(&[point(
        &format!("\"name\": \"a\", \"kind\": \"buoy\", \"x\": {deep}"),
        50.0,
        50.0,
    )]);
    let m = load_with_geojson("deep-ok", "", &good).unwrap_or_else(|e| panic!("{e}"));
    assert!(matches!(m.lookup("a"), Lookup::Feature(_)));
    let bad = collection(&[point(
        &format!("\"name\": \"a\", \"kind\": \"bouy\", \"x\": {deep}"),
        50.0,
        50.0,
    )]);
    let err = load_with_geojson("deep-bad", "", &bad).unwrap_err();
    assert!(err.contains("unknown feature kind `bouy`"), "{err}");
    assert!(err.contains("t/f.geojson:1:1"), "{err}");
}

#[test]
fn a_missing_geojson_file_is_a_diagnostic_on_the_map_file() {
    let dir = tmp("gj-missing");
    std::fs::write(dir.join("map.yaml"), format!("{HEADER}{WATER}geojson: gone.geojson\n")).unwrap();
    match Map::load(&dir) {
        Err(MapError::Invalid {
            diagnostics, related, ..
        }) => {
            assert!(related.is_empty());
            assert_eq!(diagnostics.len(), 1);
            assert!(
                diagnostics[0].message.starts_with("cannot read "),
                "{:?}",
                diagnostics[0]
            );
            assert!(diagnostics[0].message.contains("gone.geojson"), "{:?}", diagnostics[0]);
        }
        other => panic!("{other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();
}
