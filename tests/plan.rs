//! Plans: compilation of every paper mission, the artifact's integrity
//! checks, legs and the reference TSUM's defining properties.

use guidec::map::geometry::{Vec2, segment_closest};
use guidec::mission::ir::Mission;
use guidec::mission::{self, CheckOptions, MapCache};
use guidec::plan::legs::LegKind;
use guidec::plan::{Plan, PlanError, TsumSource};
use std::path::Path;

fn compile_text(text: &str) -> Plan {
    let mut maps = MapCache::default();
    let c = mission::check_source("t.mission", text.as_bytes(), None, &CheckOptions::default(), &mut maps);
    let m: Mission = c.mission.unwrap_or_else(|| panic!("{:#?}", c.report.diagnostics));
    Plan::compile(m, &c.map.unwrap(), TsumSource::Reference)
}

fn compile_file(path: &Path) -> Plan {
    let mut maps = MapCache::default();
    let c = mission::check_file(path, &CheckOptions::default(), &mut maps).unwrap();
    Plan::compile(c.mission.unwrap(), &c.map.unwrap(), TsumSource::Reference)
}

#[test]
fn paper_missions_compile_and_round_trip() {
    let mut stats = Vec::new();
    for f in mission::collect_files(Path::new("missions/paper")).unwrap() {
        let plan = compile_file(&f);
        assert_eq!(plan.legs.len(), plan.mission.objectives.len());
        assert_eq!((plan.tsum.width, plan.tsum.height), (224, 224));
        let bytes = plan.to_bytes().unwrap();
        let back = Plan::from_bytes("p.guide", &bytes).unwrap();
        assert!(back == plan, "{} does not round-trip", f.display());
        let (lo, mean, hi) = plan.tsum.stats();
        stats.push(format!(
            "{}: min {lo:.2} mean {mean:.2} max {hi:.2}",
            f.file_stem().unwrap().to_string_lossy()
        ));
    }
    insta::assert_snapshot!("tsum_stats", stats.join("\n"));
}

/// Regression (session 35): the plan's metadata came out of a `HashMap`,
/// so two compiles of one mission wrote the same plan in different bytes.
#[test]
fn one_plan_is_the_same_bytes_every_time() {
    let plan = compile_text("Start at the dock and go around the left fountain.");
    let first = plan.to_bytes().unwrap();
    for _ in 0..8 {
        assert!(plan.to_bytes().unwrap() == first);
    }
    // a safetensors file still: the header's length is a multiple of 8
    // and the plan reads back
    let n = u64::from_le_bytes(first[..8].try_into().unwrap());
    assert_eq!(n % 8, 0);
    assert!(Plan::from_bytes("p.guide", &first).unwrap() == plan);
}

#[test]
fn damaged_plans_are_refused_with_a_reason() {
    let plan = compile_text("Start at the dock and go around the left fountain.");
    let bytes = plan.to_bytes().unwrap();
    let err = |b: &[u8]| Plan::from_bytes("p.guide", b).unwrap_err();
    assert!(matches!(
        err(&bytes[..bytes.len() / 2]),
        PlanError::NotAPlan { .. } | PlanError::Corrupt { .. }
    ));
    assert!(matches!(err(&bytes[..4]), PlanError::NotAPlan { .. }));
    assert!(matches!(err(b""), PlanError::NotAPlan { .. }));
    // an edited character in the JSON body
    let mut edited = bytes.clone();
    let at = edited.windows(6).position(|w| w == b"circum").unwrap();
    edited[at] = b'C';
    let e = err(&edited);
    assert!(
        matches!(e, PlanError::Corrupt { .. }) && e.to_string().contains("digest"),
        "{e}"
    );
    // an edited TSUM value (the tensor bytes are at the end)
    let mut edited = bytes.clone();
    let n = edited.len();
    edited[n - 3] ^= 0x40;
    let e = err(&edited);
    assert!(e.to_string().contains("TSUM does not match"), "{e}");
    // not a plan at all
    assert!(matches!(
        err(&std::fs::read("maps/lake/overhead.png").unwrap()),
        PlanError::NotAPlan { .. }
    ));
}

/// A plan whose digests were recomputed over a body no compiler writes (by
/// hand, or by another tool) is refused on what the body says.
#[test]
fn plans_with_consistent_digests_but_impossible_grids_are_refused() {
    let good = compile_text("go to (70, 80)");
    let reload = |p: &Plan| Plan::from_bytes("p.guide", &p.to_bytes().unwrap());
    assert_eq!(reload(&good).unwrap(), good);
    let mut empty = good.clone();
    (empty.tsum.width, empty.tsum.height, empty.tsum.values) = (0, 0, Vec::new());
    let e = reload(&empty).unwrap_err();
    assert!(e.to_string().contains("TSUM grid is 0x0"), "{e}");
    for cell_m in [0.0, -0.5] {
        let mut bad = good.clone();
        bad.tsum.cell_m = cell_m;
        let e = reload(&bad).unwrap_err();
        assert!(matches!(e, PlanError::Corrupt { .. }), "{e}");
    }
    let mut upside = good.clone();
    (upside.tsum.u_min, upside.tsum.u_max) = (5.0, 1.0);
    assert!(reload(&upside).unwrap_err().to_string().contains("not a range"));
    // a grid that loads but is not the map's pixel grid
    let map = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    let mut small = good.clone();
    small.tsum = good.tsum.resample(112, 112);
    let small = reload(&small).unwrap();
    let e = small.check_map("p.guide", &map).unwrap_err();
    assert!(e.to_string().contains("112x112 cells of 1 m"), "{e}");
    good.check_map("p.guide", &map).unwrap();
}

/// The same for bodies that break the planner's own rules: each is refused
/// with its reason instead of running. Before, a goal at 1e308 m gave a
/// run without end and a negative GPS cost a reward of +inf.
#[test]
fn plans_with_consistent_digests_but_impossible_bodies_are_refused() {
    use guidec::map::geometry::Shape;
    use guidec::mission::ir::ObjectiveKind;
    use guidec::plan::legs::LegKind;
    let good = compile_text("Start at the dock, go around the left fountain, then go to (70, 80).");
    let map = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    let reload = |p: &Plan| Plan::from_bytes("p.guide", &p.to_bytes().unwrap());
    assert_eq!(reload(&good).unwrap(), good);
    type Edit = Box<dyn Fn(&mut Plan)>;
    let edits: Vec<(&str, Edit)> = vec![
        (
            "leg 0 has the point (1e308, 5)",
            Box::new(|p| {
                if let LegKind::Goal { point, .. } = &mut p.legs[0].kind {
                    point.x = 1e308;
                    point.y = 5.0;
                }
            }),
        ),
        (
            "leg 0's tolerance -1 is not in (0, 16384]",
            Box::new(|p| {
                if let LegKind::Goal { tolerance_m, .. } = &mut p.legs[0].kind {
                    *tolerance_m = -1.0;
                }
            }),
        ),
        (
            "it has 2 leg(s) for 3 objective(s)",
            Box::new(|p| {
                p.legs.pop();
            }),
        ),
        ("leg 1 is not objective 1's", Box::new(|p| p.legs.swap(1, 2))),
        (
            "objective 1's span 900..950 is not in the mission text",
            Box::new(|p| {
                p.mission.objectives[1].span = guidec::source::Span::new(900, 950);
                p.legs[1].span = p.mission.objectives[1].span;
            }),
        ),
        (
            "constraint 0's time limit 1e9 s is not in (0, 86400]",
            Box::new(|p| {
                p.mission.constraints.push(guidec::mission::ir::Constraint {
                    kind: guidec::mission::ir::ConstraintKind::TimeLimit { seconds: 1e9 },
                    span: p.mission.task.span,
                })
            }),
        ),
        (
            "its GPS cost -5 is not in 0–1000000",
            Box::new(|p| p.mission.localization.gps_cost = -5.0),
        ),
        (
            "objective 1 has a polygon of 2 point(s)",
            Box::new(|p| {
                if let ObjectiveKind::Circumnavigate { around, .. } = &mut p.mission.objectives[1].kind {
                    around.shape = Shape::Polygon {
                        points: vec![Vec2::new(1.0, 1.0), Vec2::new(2.0, 2.0)],
                    };
                }
            }),
        ),
        (
            "objective 1's radius 0 is not in (0, 16384]",
            Box::new(|p| {
                if let ObjectiveKind::Circumnavigate { around, .. } = &mut p.mission.objectives[1].kind {
                    around.shape = Shape::Circle {
                        center: Vec2::new(28.0, 62.0),
                        radius: 0.0,
                    };
                }
            }),
        ),
    ];
    for (says, edit) in &edits {
        let mut bad = good.clone();
        edit(&mut bad);
        assert_ne!(bad, good, "{says}: the edit changed nothing");
        let e = reload(&bad).unwrap_err();
        assert!(matches!(e, PlanError::Corrupt { .. }), "{says}: {e}");
        assert!(e.to_string().contains(says), "{says}: {e}");
    }
    // A leg off the map loads (the body alone cannot tell) but does not run
    // on the lake.
    let mut off = good.clone();
    off.legs[2].approach.push(Vec2::new(300.0, 50.0));
    let off = reload(&off).unwrap();
    let e = off.check_map("p.guide", &map).unwrap_err();
    assert!(
        e.to_string()
            .contains("leg 2 runs through (300.0, 50.0), off map `lake` (112 x 112 m)"),
        "{e}"
    );
}

#[test]
fn a_plan_is_stale_when_its_map_changed() {
    let plan = compile_text("go to (70, 80)");
    let mut map = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    plan.check_map("p.guide", &map).unwrap();
    map.source.text.push_str("\n# edited\n");
    let e = plan.check_map("p.guide", &map).unwrap_err();
    assert!(matches!(e, PlanError::Stale { .. }), "{e}");
}

/// A map's GeoJSON is part of it: a plan compiled before a GeoJSON feature
/// moved is stale, though the map file did not change.
#[test]
fn a_plan_is_stale_when_its_maps_geojson_changed() {
    let dir = lake_copy("geojson");
    let lake = std::fs::read_to_string("maps/lake/map.yaml").unwrap();
    let map_yaml = lake.replace("name: lake", "name: lake-gj") + "geojson: extra.geojson\n";
    assert_ne!(map_yaml, lake);
    std::fs::write(dir.join("map.yaml"), &map_yaml).unwrap();
    let origin = guidec::map::Map::load(Path::new("maps/lake")).unwrap().frame();
    let buoy = |x: f64| {
        let g = origin.to_geodetic(Vec2::new(x, 60.0));
        format!(
            "{{\"type\": \"FeatureCollection\", \"features\": [{{\"type\": \"Feature\", \"properties\": {{\"name\": \"marker\", \"kind\": \"buoy\"}}, \"geometry\": {{\"type\": \"Point\", \"coordinates\": [{}, {}]}}}}]}}",
            g.lon, g.lat
        )
    };
    std::fs::write(dir.join("extra.geojson"), buoy(40.0)).unwrap();
    let before = guidec::map::Map::load(&dir).unwrap();
    let mut maps = MapCache::default();
    let opts = CheckOptions {
        map: Some(std::sync::Arc::new(before.clone())),
        ..CheckOptions::default()
    };
    let c = mission::check_source("t.mission", b"Go to the marker.", None, &opts, &mut maps);
    let plan = Plan::compile(c.mission.expect("the marker resolves"), &before, TsumSource::Reference);
    plan.check_map("p.guide", &before).unwrap();
    std::fs::write(dir.join("extra.geojson"), buoy(45.0)).unwrap();
    let after = guidec::map::Map::load(&dir).unwrap();
    assert_eq!(after.source.text, before.source.text);
    let e = plan.check_map("p.guide", &after).unwrap_err();
    assert!(matches!(e, PlanError::Stale { .. }), "{e}");
    // A map without a GeoJSON digests as its map file alone.
    let lake = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    assert_eq!(lake.digest_bytes(), lake.source.text.as_bytes());
    std::fs::remove_dir_all(&dir).ok();
}

/// A copy of `maps/lake` in a fresh temporary folder named for `tag`.
fn lake_copy(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("guidec-plan-{tag}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir("maps/lake").unwrap().flatten() {
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    dir
}

#[test]
fn reference_tsum_equals_the_tolerance_where_the_task_is_decided() {
    let plan = compile_text("go to (70, 80). go around the left fountain. avoid the central fountain");
    let u = |x: f64, y: f64| plan.tsum.at(Vec2::new(x, y));
    // at the goal: the 1.5 m tolerance (bilinear resampling of 1 m cells)
    assert!((u(70.0, 80.0) - 1.5).abs() < 0.4, "{}", u(70.0, 80.0));
    // on the circle around the left fountain (2 m + 5 m clearance): the corridor
    let on_path = u(28.0 + 7.0, 62.0);
    assert!((on_path - 3.5).abs() < 0.6, "{on_path}");
    // at the avoid boundary (2.5 m fountain + 3 m): 3 m
    let boundary = u(56.0, 56.0 + 5.5);
    assert!((boundary - 3.0).abs() < 0.6, "{boundary}");
    // far from everything the task cares about: relaxed
    assert!(u(85.0, 35.0) > 8.0, "{}", u(85.0, 35.0));
}

#[test]
fn reference_tsum_shrinks_with_clearance() {
    // No objective near the east shore: there U follows the clearance.
    let plan = compile_text("go to (30, 40)");
    let xs = [60.0, 70.0, 80.0, 90.0, 98.0, 102.0];
    let us: Vec<f64> = xs.iter().map(|&x| plan.tsum.at(Vec2::new(x, 40.0))).collect();
    for w in us.windows(2) {
        assert!(w[1] <= w[0] + 1e-6, "U must not grow towards the shore: {us:?}");
    }
    assert!(us[5] < us[0], "{us:?}");
}

/// The least distance (m) of `route`, sampled 20 times per segment, from
/// the central fountain's edge (centre (56, 56), radius 2.5 m).
fn least_from_central_fountain(route: &[Vec2]) -> f64 {
    let c = Vec2::new(56.0, 56.0);
    route
        .windows(2)
        .flat_map(|w| (0..=20).map(move |k| w[0] + (w[1] - w[0]) * (k as f64 / 20.0)))
        .map(|p| p.dist(c) - 2.5)
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn legs_route_around_keep_out_areas() {
    let plan = compile_text("Start at the dock, go to (56, 95) and keep 10 m from the central fountain.");
    let leg = &plan.legs[1];
    assert!(matches!(leg.kind, LegKind::Goal { .. }));
    let route = &leg.approach;
    assert!(route.len() > 2, "a straight line would cross the keep-out: {route:?}");
    let d = least_from_central_fountain(route);
    assert!(d >= 10.0 - 0.8, "route passes {d} m from the fountain");
}

/// Regression (session 27): line-of-sight shortening laid routes along a
/// keep-out's inflated edge, at the required distance exactly, so any
/// drift toward it broke the constraint (G-SAC's restricted misses came
/// within 1.4–2.9 m of 3 m keep-outs). Routes keep `KEEP_OUT_MARGIN_M`
/// more where the water allows, and still reach a goal inside that band.
#[test]
fn a_route_past_a_keep_out_keeps_a_margin_beyond_its_distance() {
    use guidec::plan::legs::KEEP_OUT_MARGIN_M;
    let least = least_from_central_fountain;
    let plan = compile_text("Start at the dock, go to (56, 95) and keep 10 m from the central fountain.");
    let route = &plan.legs[1].approach;
    // 1 m cells: within a cell's diagonal of the margin
    let d = least(route);
    assert!(
        d >= 10.0 + KEEP_OUT_MARGIN_M - 0.75,
        "{d:.2} m from the fountain: {route:?}"
    );
    // a goal 10.5 m from the fountain's edge lies inside the margin's band:
    // the route still ends there, and keeps the required distance
    let plan = compile_text("Start at the dock, go to (56, 69) and keep 10 m from the central fountain.");
    let route = &plan.legs[1].approach;
    assert_eq!(route.last().copied(), Some(Vec2::new(56.0, 69.0)), "{route:?}");
    let d = least(route);
    assert!(d >= 10.0 - 0.8, "{d:.2} m from the fountain: {route:?}");
}

#[test]
fn sweeps_and_circles_have_the_right_shape() {
    let plan = compile_text("explore the north-east quadrant. circle the right fountain clockwise");
    let LegKind::Cover { path } = &plan.legs[0].kind else {
        panic!()
    };
    assert!(path.len() >= 6, "{path:?}");
    // the lanes: horizontal runs longer than 5 m (bridges around the
    // fountain are short and not horizontal)
    let mut ys: Vec<f64> = path
        .windows(2)
        .filter(|w| (w[0].y - w[1].y).abs() < 1e-9 && (w[0].x - w[1].x).abs() > 5.0)
        .map(|w| w[0].y)
        .collect();
    ys.sort_by(f64::total_cmp);
    ys.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    assert!(ys.len() >= 3, "{ys:?}");
    // lanes are spread evenly, at most LANE_SPACING_M apart; a lane broken
    // by the fountain's bridge has no long run: gaps are whole multiples of
    // the spacing, most of them exactly one
    let spacing = ys.windows(2).map(|w| w[1] - w[0]).fold(f64::INFINITY, f64::min);
    assert!(spacing <= guidec::plan::legs::LANE_SPACING_M + 1e-9, "{ys:?}");
    let gaps: Vec<f64> = ys.windows(2).map(|w| (w[1] - w[0]) / spacing).collect();
    for g in &gaps {
        assert!(
            (g - g.round()).abs() < 1e-6 && *g >= 1.0 - 1e-9,
            "lanes {spacing} m apart: {gaps:?}"
        );
    }
    assert!(
        gaps.iter().filter(|g| (**g - 1.0).abs() < 1e-6).count() * 2 > gaps.len(),
        "{gaps:?}"
    );
    // no step of the sweep passes through the fountain
    let map = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    for w in path.windows(2) {
        for k in 0..=10 {
            let p = w[0] + (w[1] - w[0]) * (k as f64 / 10.0);
            assert!(
                map.is_navigable(p),
                "sweep step {:?} → {:?} leaves open water",
                w[0],
                w[1]
            );
        }
    }
    let LegKind::Follow { path, closed } = &plan.legs[1].kind else {
        panic!()
    };
    assert!(*closed);
    let area: f64 = (0..path.len()).map(|i| path[i].cross(path[(i + 1) % path.len()])).sum();
    assert!(area < 0.0, "clockwise");
}

/// Regression: the perimeter's samples inside the dock were dropped and the
/// path jumped 6 m straight through it; gaps are now bridged by routes.
#[test]
fn a_perimeter_past_the_dock_never_passes_through_it() {
    let plan = compile_file(Path::new("missions/paper/fig4-perimeter-visit.yaml"));
    let map = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    let follow = plan
        .legs
        .iter()
        .find_map(|l| match &l.kind {
            LegKind::Follow { path, .. } => Some(path.clone()),
            _ => None,
        })
        .unwrap();
    let n = follow.len();
    for i in 0..n {
        let (a, b) = (follow[i], follow[(i + 1) % n]);
        for k in 0..=10 {
            let p = a + (b - a) * (k as f64 / 10.0);
            assert!(
                map.is_navigable(p),
                "segment {i} {a:?} → {b:?} leaves open water at {p:?}"
            );
        }
    }
}

/// Every path to follow on generated lakes (circles and perimeters of the
/// training and evaluation episodes) is a real path in open water: the
/// 3 m clearance filter falls back to all free water where most of a path
/// runs closer than that, so no path is left empty or a few points long.
#[test]
fn paths_on_generated_lakes_are_long_and_in_open_water() {
    use guidec::mission::generate::TaskType;
    use guidec::policy::episode::episode;
    let mut paths = 0;
    for seed in 0..8u64 {
        let map = std::sync::Arc::new(guidec::map::generate::lake(seed));
        for (k, task) in [TaskType::Perimeter, TaskType::MultiGoal].into_iter().enumerate() {
            let Some(ep) = episode(&map, task, seed * 10 + k as u64) else {
                continue;
            };
            for l in &ep.plan.legs {
                if let LegKind::Follow { path, .. } = &l.kind {
                    paths += 1;
                    assert!(path.len() >= 8, "lake {seed}: {path:?}");
                    for p in path {
                        assert!(map.clearance(*p) > 1.0, "lake {seed}: {p:?} is not open water");
                    }
                }
            }
        }
    }
    assert!(paths >= 8, "only {paths} paths were made");
}

/// The turn (degrees) from the straight line `from` → `path[0]` onto a
/// closed path at its first point.
fn entry_turn_deg(from: Vec2, path: &[Vec2]) -> f64 {
    let n = path.len();
    let (v, t) = (path[0] - from, path[1] - path[n - 1]);
    (v.dot(t) / (v.norm() * t.norm())).clamp(-1.0, 1.0).acos().to_degrees()
}

/// A first leg whose start the plan cannot know begins where the run does:
/// a loop where it is cheapest to join from the vehicle (same loop, the
/// direction the mission asks for), on a turn of less than 45° from the straight approach
/// instead of the square turn at its nearest point; from inside the
/// corridor, at its nearest point. A sweep keeps its order, and a leg with
/// an approach is left as planned.
#[test]
fn a_first_leg_begins_where_the_run_starts() {
    use guidec::plan::legs::begin_near;
    let plan = compile_text("map: lake\norbit the central fountain counterclockwise.");
    let map = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    let first = &plan.legs[0];
    assert!(first.approach.is_empty(), "no start: the plan cannot route to the loop");
    let LegKind::Follow { path, closed: true } = &first.kind else {
        panic!("{:?}", first.kind)
    };
    let n = path.len();
    let nearest = |from: Vec2| {
        (0..n)
            .map(|i| segment_closest(from, path[i], path[(i + 1) % n]))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap()
    };
    let same_cycle = |p: &[Vec2]| {
        // the same points in the same cyclic order, the new first point
        // inserted on its segment when it is not a sample
        let old: Vec<Vec2> = if path.contains(&p[0]) {
            p.to_vec()
        } else {
            p[1..].to_vec()
        };
        assert_eq!(old.len(), n);
        let k = path.iter().position(|q| *q == old[0]).unwrap();
        assert!((0..n).all(|i| old[i] == path[(k + i) % n]));
    };
    let centre = path.iter().fold(Vec2::new(0.0, 0.0), |a, p| a + *p) * (1.0 / n as f64);
    for from in [Vec2::new(56.0, 85.0), Vec2::new(20.0, 56.0), Vec2::new(84.0, 32.0)] {
        // heading for the fountain
        let towards = (centre - from).y.atan2((centre - from).x);
        let near = begin_near(&map, &plan.mission, first, from, towards);
        let LegKind::Follow { path: p, closed: true } = &near.kind else {
            panic!("{:?}", near.kind)
        };
        same_cycle(p);
        let turn = entry_turn_deg(from, p);
        assert!(turn < 45.0, "{from:?}: joins at {:?} on a {turn:.0}° turn", p[0]);
        // the old rule's square turn, for contrast
        let mut at_nearest = path.clone();
        let k = (0..n)
            .min_by(|&a, &b| path[a].dist(from).total_cmp(&path[b].dist(from)))
            .unwrap();
        at_nearest.rotate_left(k);
        assert!(
            entry_turn_deg(from, &at_nearest) > 60.0,
            "{from:?}: the nearest sample is not square on"
        );
    }
    // already within the corridor: the loop begins at its nearest point
    let (_, on) = nearest(Vec2::new(56.0, 85.0));
    let inside = on + (Vec2::new(56.0, 85.0) - on) * (2.0 / on.dist(Vec2::new(56.0, 85.0)));
    let near = begin_near(&map, &plan.mission, first, inside, 0.0);
    let LegKind::Follow { path: p, closed: true } = &near.kind else {
        panic!("{:?}", near.kind)
    };
    same_cycle(p);
    assert!((p[0].dist(inside) - nearest(inside).0).abs() < 1e-9, "{:?}", p[0]);
    // the heading counts: a boat 9 m off the shoreline heading north-east,
    // away from where a square-on entry's cost would send it (west, as in
    // a validation trial where it swung into the corridor turning round
    // and left it crossing back), joins where it need not turn round
    let shore = compile_text("map: lake\nnavigate around the perimeter of the lake.");
    let (from, heading) = (Vec2::new(34.9, 84.4), 0.75);
    let joined = begin_near(&map, &shore.mission, &shore.legs[0], from, heading);
    let LegKind::Follow { path: p, closed: true } = &joined.kind else {
        panic!("{:?}", joined.kind)
    };
    let v = p[0] - from;
    let start_turn = (v.y.atan2(v.x) - heading)
        .sin()
        .atan2((v.y.atan2(v.x) - heading).cos())
        .abs();
    assert!(
        start_turn.to_degrees() < 90.0,
        "joins at {:?}, a {:.0}° turn from the heading",
        p[0],
        start_turn.to_degrees()
    );
    let sweep = compile_text("map: lake\nexplore the north half.");
    let LegKind::Cover { path } = &sweep.legs[0].kind else {
        panic!("{:?}", sweep.legs[0].kind)
    };
    let far_end = *path.last().unwrap();
    assert_eq!(
        begin_near(&map, &sweep.mission, &sweep.legs[0], far_end, 0.0),
        sweep.legs[0],
        "a sweep keeps its order"
    );
    // a leg the plan routed to is never changed
    let routed = compile_text("map: lake\nstart at the dock, then orbit the central fountain.");
    assert!(!routed.legs[1].approach.is_empty());
    assert_eq!(
        begin_near(&map, &routed.mission, &routed.legs[1], Vec2::new(56.0, 85.0), 0.0),
        routed.legs[1]
    );
}

/// Regression (session 17): a perimeter begun at the dock started at the
/// last shoreline sample west of the dock, 5.4 m from the berth, because
/// the loop was turned to its nearest sample before the bridge round the
/// dock's end was added, and the bridge passes 1 m north of the berth. The
/// boat went west to that sample and turned back east along the bridge, a
/// hairpin that left the criterion's corridor. Now the loop begins at its
/// nearest point, and heads on round the lake from there.
#[test]
fn a_perimeter_from_the_dock_begins_beside_the_berth() {
    let plan = compile_text("map: lake\nstart at the dock, then go around the perimeter.");
    let berth = Vec2::new(40.0, 20.5);
    let LegKind::Follow { path, closed: true } = &plan.legs[1].kind else {
        panic!("{:?}", plan.legs[1].kind)
    };
    assert!(path[0].dist(berth) < 1.5, "begins at {:?}", path[0]);
    // nowhere on the loop is nearer the berth than where it begins
    let n = path.len();
    let nearest = (0..n)
        .map(|i| segment_closest(berth, path[i], path[(i + 1) % n]).0)
        .fold(f64::INFINITY, f64::min);
    assert!((path[0].dist(berth) - nearest).abs() < 1e-9);
    // the approach is the short hop to it (by a free cell: the berth lies
    // inside the route clearance of the dock), not a run along the shore
    let approach: f64 = plan.legs[1].approach.windows(2).map(|w| w[0].dist(w[1])).sum();
    assert!(approach < 2.0, "approach {approach} m: {:?}", plan.legs[1].approach);
}

/// Regression (session 17): the route to a goal took the straight line
/// whenever it kept 1 m from obstacles, so from (37.6, 53.8) the route to
/// the central fountain's visit point passed 0.6 m from the fountain's
/// edge, inside the shield's fence (1 m plus u). The shield turned the
/// boat off its own route on every decision and it stalled on the
/// fountain's north side (`Head to the big fountain.`, seed 0, context
/// trial 49: closest approach 8.5 m). Routes keep the 3 m a path to follow
/// keeps, where the water allows, and still end at their goal.
#[test]
fn a_route_past_a_fountain_keeps_clear_of_the_shields_fence() {
    use guidec::plan::legs::{ROUTE_CLEARANCE_M, approach_from};
    let plan = compile_text("map: lake\nhead to the big fountain.");
    let map = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    let (from, to) = (Vec2::new(37.6, 53.8), plan.legs[0].entry());
    let clearance = |a: Vec2, b: Vec2| {
        (0..=40)
            .map(|k| map.clearance(a + (b - a) * (k as f64 / 40.0)))
            .fold(f64::INFINITY, f64::min)
    };
    assert!(clearance(from, to) < 1.0, "the straight line grazes the fountain");
    let route = approach_from(&map, &plan.mission, from, to);
    assert_eq!((route[0], *route.last().unwrap()), (from, to));
    // cells are 1 m: a route on cells ROUTE_CLEARANCE_M clear passes
    // within a cell's diagonal of that
    let least = route
        .windows(2)
        .map(|w| clearance(w[0], w[1]))
        .fold(f64::INFINITY, f64::min);
    assert!(least >= ROUTE_CLEARANCE_M - 0.75, "{least:.2} m clear: {route:?}");
}

/// Regression (session 18): the perimeter, the shoreline offset edge by
/// edge, ran past every corner on the inside of the shore's turn and came
/// back (13 reversals of 0.3–0.6 m on the lake, e.g. (20.8, 87.3) →
/// (20.7, 87.9) → (19.7, 86.3)), so the reference path a boat follows and
/// is judged against doubled back on itself. Now every sample lies the
/// offset from the shore and the path never turns back, on the lake and
/// on generated lakes.
#[test]
fn the_shoreline_offset_never_doubles_back() {
    use guidec::mission::ir::{ObjectiveKind, PERIMETER_OFFSET_M};
    use guidec::mission::resolve::path_samples;
    let lake = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    let mut maps = vec![lake];
    maps.extend((0..6).map(|s| guidec::map::generate::lake(1_000_000 + s)));
    let perimeter = ObjectiveKind::Perimeter {
        direction: None,
        offset_m: PERIMETER_OFFSET_M,
    };
    for map in &maps {
        let path = path_samples(map, &perimeter);
        assert!(path.len() > 20, "{}: {} samples", map.name, path.len());
        for (i, p) in path.iter().enumerate() {
            let d = map.water.boundary_closest(*p).0;
            assert!(
                d >= PERIMETER_OFFSET_M - 0.05,
                "{}: sample {i} {p:?} is {d:.2} m from the shore",
                map.name
            );
        }
        let n = path.len();
        for i in 0..n {
            let (a, b, c) = (path[i], path[(i + 1) % n], path[(i + 2) % n]);
            let (u, v) = (b - a, c - b);
            if u.norm() < 1e-6 || v.norm() < 1e-6 {
                continue;
            }
            let cos = u.dot(v) / (u.norm() * v.norm());
            assert!(cos > 0.0, "{}: turns back at {b:?} (cos {cos:.2})", map.name);
        }
    }
}

/// Regression (session 19): a loop after another leg began at its point
/// nearest the previous leg's exit, so the approach met it square on
/// (90° for "visit (85, 40), then go around the right fountain") and the
/// boat swung out of the corridor while it turned onto it. Every loop of
/// the paper's missions joined by a straight approach is now joined on a
/// turn of less than 45° (one whose right side lies behind a fountain is
/// begun at its nearest point and reached by its route, as before).
#[test]
fn a_loop_is_joined_along_it_not_square_on() {
    let mut plans: Vec<(String, Plan)> = mission::collect_files(Path::new("missions/paper"))
        .unwrap()
        .into_iter()
        .map(|f| (f.display().to_string(), compile_file(&f)))
        .collect();
    for text in [
        "start at the dock, visit (85, 40), then go around the right fountain.",
        "start at the dock, visit (20, 40), then go around the left fountain.",
        "start at the dock, visit (56, 85), then orbit the central fountain clockwise.",
        "start at the dock, visit (80, 85), then go around the central fountain, \
         then go around the left fountain counterclockwise.",
    ] {
        plans.push((text.to_string(), compile_text(&format!("map: lake\n{text}"))));
    }
    let mut loops = 0;
    for (f, plan) in &plans {
        for leg in &plan.legs {
            let LegKind::Follow { path, closed: true } = &leg.kind else {
                continue;
            };
            let [from, entry] = leg.approach[..] else {
                continue;
            };
            assert_eq!(entry, path[0]);
            if from.dist(entry) <= guidec::mission::ir::CORRIDOR_HALF_WIDTH_M {
                continue;
            }
            loops += 1;
            let turn = entry_turn_deg(from, path);
            assert!(turn < 45.0, "{f}: joins {:?} on a {turn:.0}° turn", path[0]);
        }
    }
    assert!(loops >= 6, "only {loops} loops with a straight approach");
}

/// The way from the last leg's exit onto the loop: the joined loop's first
/// step against the arrival direction (degrees).
fn join_angle_deg(plan: &Plan, leg: usize) -> f64 {
    let arriving = plan.legs[leg - 1].exit_direction().unwrap();
    let LegKind::Follow { path, closed: true } = &plan.legs[leg].kind else {
        panic!("{:?}", plan.legs[leg].kind)
    };
    let at = plan.legs[leg].approach.last().copied().unwrap();
    // the loop's direction where it is joined
    let k = (0..path.len())
        .min_by(|&a, &b| path[a].dist(at).total_cmp(&path[b].dist(at)))
        .unwrap();
    let along = path[(k + 1) % path.len()] - path[k];
    (arriving.dot(along) / (arriving.norm() * along.norm()))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// Regression (session 19): a loop whose direction the mission leaves open
/// ran counter-clockwise whatever came before it. "Visit (19.5, 54), then
/// go around the shore" reached the goal 1.6 m from the shoreline heading
/// east and the shoreline loop ran south from there, a turn on the spot
/// inside the corridor that swung most methods out of it; a second
/// shoreline loop after a clockwise one was a U-turn. Now the plan runs an
/// open loop the way it joins best, and a loop whose direction is written
/// the way it is written.
#[test]
fn a_loop_whose_direction_is_open_runs_the_way_it_is_joined() {
    let open = compile_text("map: lake\nstart at the dock, visit (19.5, 54), then go around the shore.");
    let angle = join_angle_deg(&open, 2);
    assert!(angle < 90.0, "joined {angle:.0}° against the arrival");
    let written = compile_text("map: lake\nstart at the dock, visit (19.5, 54), then go around the shore clockwise.");
    let ccw =
        compile_text("map: lake\nstart at the dock, visit (19.5, 54), then go around the shore counterclockwise.");
    let area = |plan: &Plan| {
        let LegKind::Follow { path, .. } = &plan.legs[2].kind else {
            panic!()
        };
        (0..path.len())
            .map(|i| path[i].cross(path[(i + 1) % path.len()]))
            .sum::<f64>()
    };
    assert!(area(&written) < 0.0, "clockwise as written");
    assert!(area(&ccw) > 0.0, "counter-clockwise as written");
    // after a clockwise loop, an open one keeps going the same way
    let twice = compile_text("map: lake\nstart at the dock, go around the shore clockwise, then patrol the shoreline.");
    assert!(area(&twice) < 0.0, "the second loop reverses the first");
}

/// The loop's own turn (degrees) between its points `w` metres of arc
/// before and after its first point.
fn bend_at_start_deg(path: &[Vec2], w: f64) -> f64 {
    let n = path.len();
    let walk = |step: usize| {
        let (mut j, mut run) = (0, 0.0);
        while run < w {
            let next = (j + step) % n;
            run += path[j].dist(path[next]);
            j = next;
        }
        path[j]
    };
    let (a, b) = (path[0] - walk(n - 1), walk(1) - path[0]);
    (a.dot(b) / (a.norm() * b.norm())).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Regression (session 24, `perimeter/44` of the evaluation, seed 0): the
/// shoreline loop joined from (74.2, 35.6) heading 220° began where the
/// bridge round the dock bends, so a boat that turned onto the path there
/// swung on round the bend and out of the corridor; seven of the nine
/// methods failed that trial (four since). An entry now costs the loop's own turn about
/// it too, and the loop begins on a straighter stretch: at (46.5, 18.5) on
/// a 37° bend over ±6 m, where it began at (46.4, 15.3) on a 46° one.
#[test]
fn a_loop_is_not_entered_on_a_bend() {
    use guidec::plan::legs::begin_near;
    let plan = compile_text("map: lake\nFollow the shoreline.");
    let map = guidec::map::Map::load(Path::new("maps/lake")).unwrap();
    let from = Vec2::new(74.2, 35.6);
    let near = begin_near(&map, &plan.mission, &plan.legs[0], from, 220f64.to_radians());
    let LegKind::Follow { path, closed: true } = &near.kind else {
        panic!("{:?}", near.kind)
    };
    let bend = bend_at_start_deg(path, 6.0);
    assert!(bend < 40.0, "enters at {:?} on a {bend:.0}° bend", path[0]);
}
