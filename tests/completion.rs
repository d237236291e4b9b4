//! The completion evaluator on hand-built trajectories: each criterion met,
//! and missed by a small margin; and a property test on arbitrary tracks.

use guidec::map::Map;
use guidec::map::geometry::Vec2;
use guidec::mission::generate::{self, TaskType};
use guidec::mission::ir::Mission;
use guidec::mission::{self, CheckOptions, MapCache};
use guidec::plan::legs::{LegKind, plan, references};
use guidec::world::completion::{Completion, Judge, Sample, evaluate};
use proptest::prelude::*;
use rand::SeedableRng;
use std::path::Path;

fn mission(text: &str) -> (Mission, Map) {
    let mut maps = MapCache::default();
    let c = mission::check_source("t.mission", text.as_bytes(), None, &CheckOptions::default(), &mut maps);
    let m = c.mission.unwrap_or_else(|| panic!("{:#?}", c.report.diagnostics));
    (m, Map::load(Path::new("maps/lake")).unwrap())
}

/// Judges against the plan's reference paths, as a run does.
fn judge(m: &Mission, map: &Map, samples: &[Sample]) -> Completion {
    evaluate(m, map, &references(&plan(m, map), m.objectives.len()), samples)
}

/// A trajectory through `points`, one sample per metre at 1 m/s.
fn through(points: &[Vec2]) -> Vec<Sample> {
    let mut out = vec![Sample {
        t: 0.0,
        pos: points[0],
        speed: 1.0,
        fix: false,
        objective: None,
    }];
    let mut t = 0.0;
    for w in points.windows(2) {
        let d = w[0].dist(w[1]);
        let n = d.ceil().max(1.0) as usize;
        for k in 1..=n {
            t += d / n as f64;
            out.push(Sample {
                t,
                pos: w[0] + (w[1] - w[0]) * (k as f64 / n as f64),
                speed: 1.0,
                fix: false,
                objective: None,
            });
        }
    }
    out
}

/// The closed path of leg `k` of `m`'s plan, back to its start.
fn closed_loop(m: &Mission, map: &Map, k: usize) -> Vec<Vec2> {
    let legs = plan(m, map);
    let LegKind::Follow { path, .. } = &legs[k].kind else {
        panic!("{legs:?}")
    };
    let mut out = path.clone();
    out.push(path[0]);
    out
}

fn circle(c: Vec2, r: f64, turns: f64) -> Vec<Vec2> {
    let n = (360.0 * turns) as usize;
    (0..=n)
        .map(|k| c + Vec2::from_angle(k as f64 * std::f64::consts::TAU / 360.0) * r)
        .collect()
}

#[test]
fn a_goal_is_met_within_1_5_m_and_missed_at_1_6() {
    let (m, map) = mission("visit (70, 80)");
    let hit = judge(&m, &map, &through(&[Vec2::new(40.0, 20.5), Vec2::new(70.0, 78.6)]));
    assert!(hit.success, "{:#?}", hit.verdicts);
    let miss = judge(&m, &map, &through(&[Vec2::new(40.0, 20.5), Vec2::new(70.0, 78.4)]));
    assert!(!miss.success);
    assert!(miss.verdicts[0].detail.contains("1.6"), "{}", miss.verdicts[0].detail);
    assert_eq!(miss.tcr, 0.0);
}

#[test]
fn avoid_keeps_3_m_and_reports_the_violation_point() {
    let (m, map) = mission("go to (56, 80), avoid the central fountain");
    // the fountain is a 2.5 m disc at (56, 56): pass 3.1 m and 2.9 m from its rim
    let pass = |off: f64| {
        through(&[
            Vec2::new(56.0 - 2.5 - off, 30.0),
            Vec2::new(56.0 - 2.5 - off, 80.0),
            Vec2::new(56.0, 80.0),
        ])
    };
    let ok = judge(&m, &map, &pass(3.1));
    assert!(ok.verdicts[1].met, "{:#?}", ok.verdicts[1]);
    let bad = judge(&m, &map, &pass(2.9));
    let v = &bad.verdicts[1];
    assert!(!v.met);
    let (_, at) = v.at.unwrap();
    assert!(((at.x - 56.0).hypot(at.y - 56.0) - 5.4).abs() < 0.2, "{at:?}");
    assert_eq!(bad.tcr, 0.5);
    assert_eq!(m.text_of(v.span), "avoid the central fountain");
}

#[test]
fn circling_stays_in_the_corridor_and_covers_the_circle() {
    let (m, map) = mission("go around the left fountain");
    // the reference circle: 2 m fountain + 5 m clearance around (28, 62)
    let c = Vec2::new(28.0, 62.0);
    assert!(judge(&m, &map, &through(&circle(c, 7.0 + 3.4, 1.0))).success);
    assert!(
        !judge(&m, &map, &through(&circle(c, 7.0 + 3.6, 1.0))).success,
        "outside the corridor"
    );
    assert!(
        !judge(&m, &map, &through(&circle(c, 7.0, 0.5))).success,
        "half a circle is not enough"
    );
}

#[test]
fn the_perimeter_is_followed_and_covered() {
    let (m, map) = mission("go around the perimeter");
    let path = closed_loop(&m, &map, 0);
    assert!(judge(&m, &map, &through(&path)).success);
    let half = &path[..path.len() / 2];
    let r = judge(&m, &map, &through(half));
    assert!(
        !r.success && r.verdicts[0].detail.contains("covered only"),
        "{:#?}",
        r.verdicts
    );
}

#[test]
fn exploring_covers_the_region() {
    let (m, map) = mission("explore the top-right quadrant");
    // lawnmower over the north-east quadrant of the water box with 6 m lanes
    let b = map.water_box();
    let c = b.center();
    let mut pts = Vec::new();
    let mut y = c.y + 2.0;
    let mut east = true;
    while y < b.max.y {
        let (x0, x1) = (c.x + 1.0, b.max.x - 1.0);
        if east {
            pts.extend([Vec2::new(x0, y), Vec2::new(x1, y)]);
        } else {
            pts.extend([Vec2::new(x1, y), Vec2::new(x0, y)]);
        }
        east = !east;
        y += 6.0;
    }
    assert!(judge(&m, &map, &through(&pts)).success);
    assert!(!judge(&m, &map, &through(&pts[..4])).success);
}

#[test]
fn gps_and_speed_and_time_constraints() {
    let (m, map) = mission(
        "go to (70, 80). use GPS at most 1 times. no GPS in the north half. at most 1 m/s near the dock. finish within 2 minutes",
    );
    let mut traj = through(&[Vec2::new(40.0, 20.5), Vec2::new(70.0, 80.0)]);
    let ok = judge(&m, &map, &traj);
    assert!(ok.success, "{:#?}", ok.verdicts);
    traj[5].fix = true; // south: allowed
    assert!(judge(&m, &map, &traj).success);
    let last = traj.len() - 2;
    traj[last].fix = true; // a second fix, and in the north half
    let r = judge(&m, &map, &traj);
    let failed: Vec<&str> = r.verdicts.iter().filter(|v| !v.met).map(|v| v.kind.as_str()).collect();
    assert_eq!(failed, ["gps_budget", "no_gps_in"]);
    traj[2].speed = 1.2; // near the dock, above 1 m/s
    let r = judge(&m, &map, &traj);
    assert!(r.verdicts.iter().any(|v| v.kind == "speed_limit" && !v.met));
    let slow: Vec<Sample> = traj.iter().map(|s| Sample { t: s.t * 2.0, ..*s }).collect();
    let r = judge(&m, &map, &slow);
    assert!(r.verdicts.iter().any(|v| v.kind == "time_limit" && !v.met));
}

#[test]
fn objectives_are_judged_in_order() {
    let (m, map) = mission("start at the dock, visit (70, 30), then visit (30, 80)");
    // reaches (30, 80) first and (70, 30) last: the second visit is missed
    let r = judge(
        &m,
        &map,
        &through(&[Vec2::new(40.0, 20.5), Vec2::new(30.0, 80.0), Vec2::new(70.0, 30.0)]),
    );
    let met: Vec<bool> = r.verdicts.iter().map(|v| v.met).collect();
    assert_eq!(met, [true, true, false]);
}

/// The plan's legs of `m` as one polyline (closed paths back to their start).
fn plan_polyline(m: &Mission, map: &Map) -> Vec<Vec2> {
    plan(m, map).iter().flat_map(|l| l.route_points()).collect()
}

/// Regression: a perimeter crossing the dock and sweep lanes cut by a
/// fountain used to be judged against a path no boat could follow (the
/// shoreline offset runs through the dock; a cut lane was bridged across
/// the region), so following the plan exactly missed the criterion or met
/// it with no slack. Now a boat that follows its plan 1 m off to either
/// side still meets every path and area criterion of the lake.
#[test]
fn following_the_plan_with_1_m_of_tracking_error_meets_every_path_and_area() {
    let tasks = [
        "go around the perimeter",
        "start at the dock. follow the shoreline clockwise",
        "go around the left fountain",
        "circle the right fountain clockwise",
        "go around the central fountain",
        "explore the north half",
        "explore the south half",
        "explore the west half",
        "explore the east half",
        "explore the north-east quadrant",
        "explore the north-west quadrant",
        "explore the south-east quadrant",
        "explore the south-west quadrant",
        "explore the area around the dock",
        "explore the area around the left fountain",
        "explore the area around the right fountain",
        "explore the area around the central fountain",
    ];
    for text in tasks {
        let (m, map) = mission(text);
        let pts = plan_polyline(&m, &map);
        for off in [Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(0.0, -1.0)] {
            let moved: Vec<Vec2> = pts.iter().map(|p| *p + off).collect();
            let r = judge(&m, &map, &through(&moved));
            assert!(r.success, "{text} (offset {off:?}): {:#?}", r.verdicts);
        }
    }
}

/// `samples` tagged with the objective the executor was carrying out.
fn tagged(samples: Vec<Sample>, objective: usize) -> Vec<Sample> {
    samples
        .into_iter()
        .map(|s| Sample {
            objective: Some(objective),
            ..s
        })
        .collect()
}

/// `b` after `a` in time.
fn then(mut a: Vec<Sample>, b: Vec<Sample>) -> Vec<Sample> {
    let t0 = a.last().map(|s| s.t).unwrap_or(0.0);
    a.extend(b.into_iter().map(|s| Sample { t: s.t + t0 + 1.0, ..s }));
    a
}

/// Regression (session 18): a path objective was judged from the end of
/// the objective before it, so a boat whose earlier leg merely passed
/// through the path's corridor — still sweeping an area already counted
/// as covered, or on its way to a goal — "entered" the path there and was
/// failed for leaving it "after covering 1 %", before it had begun to
/// follow it. Every method failed `Begin at home ... explore within 8 m of
/// pier. patrol the shoreline ...` (seed 0, multi-goal trial 17) so. Now
/// the path is judged from the first sample of its own leg.
#[test]
fn a_path_is_judged_from_its_own_leg_not_from_an_earlier_pass_through_its_corridor() {
    let (m, map) = mission("visit (60, 50), then go around the perimeter");
    let loop_ = closed_loop(&m, &map, 1);
    // on the way to the visit the boat reaches the loop's start, runs 6 m
    // along it and back, turns back without reaching (60, 50), then
    // follows the whole loop
    let start = loop_[0];
    let along = *loop_.iter().find(|p| p.dist(start) >= 6.0).unwrap();
    let mid = Vec2::new(50.0, 50.0);
    let before = through(&[mid, start, along, start, mid]);
    let following = through(&loop_);
    let untagged = then(before.clone(), following.clone());
    let r = judge(&m, &map, &untagged);
    assert!(
        !r.verdicts[1].met && r.verdicts[1].detail.contains("left the 3.5 m corridor"),
        "a trajectory without the executor's record is judged as before: {:#?}",
        r.verdicts
    );
    let r = judge(&m, &map, &then(tagged(before, 0), tagged(following, 1)));
    assert!(!r.verdicts[0].met, "{:#?}", r.verdicts);
    assert!(r.verdicts[1].met, "{:#?}", r.verdicts);
}

/// Regression (session 18): of two perimeters in a row, a miss on the
/// first was the second's too (both were judged from the same sample), so
/// one excursion cost two criteria and the second loop was never looked
/// at. Each is now judged on its own leg.
#[test]
fn the_second_of_two_perimeters_is_judged_on_its_own_loop() {
    let (m, map) = mission("go around the perimeter, then go around the perimeter");
    let loop_ = closed_loop(&m, &map, 1);
    // a fifth of the first loop, out into the lake and back, then a whole loop
    let k = loop_.len() / 5;
    let mut first: Vec<Vec2> = loop_[..k].to_vec();
    first.push(Vec2::new(56.0, 56.0));
    first.push(loop_[0]);
    let r = judge(&m, &map, &then(tagged(through(&first), 0), tagged(through(&loop_), 1)));
    let met: Vec<bool> = r.verdicts.iter().map(|v| v.met).collect();
    assert_eq!(met, [false, true], "{:#?}", r.verdicts);
    let r = judge(&m, &map, &then(through(&first), through(&loop_)));
    let met: Vec<bool> = r.verdicts.iter().map(|v| v.met).collect();
    assert_eq!(met, [false, false], "without the record: {:#?}", r.verdicts);
}

/// Regression (session 30): a loop run again the other way round the same
/// path was judged from the first sample of its leg, which lies inside
/// the corridor where the first loop ended, heading against the new way
/// round; the U-turn there swung out of the 7 m band, and five to seven
/// of the nine methods failed every such trial ("loop around the right
/// fountain clockwise. After that, loop around the right fountain
/// counterclockwise", seed 0 multi-goal 34). A leg begun inside its
/// corridor is now judged from where the track joins the path: inside the
/// corridor, moving its way round.
#[test]
fn a_loop_run_back_the_other_way_is_judged_from_where_the_track_joins_it() {
    let (m, map) = mission("go around the left fountain clockwise, then go around the left fountain counterclockwise");
    let c = Vec2::new(28.0, 62.0);
    let mut cw = circle(c, 7.0, 1.0);
    cw.reverse();
    // from the circle's east point out 5 m into the lake and back (the
    // turn), then once round counterclockwise from the same point
    let turn = through(&[
        c + Vec2::new(7.0, 0.0),
        c + Vec2::new(12.0, 0.0),
        c + Vec2::new(7.0, 0.0),
    ]);
    let ccw = through(&circle(c, 7.0, 1.0));
    let second = then(turn, ccw);
    let r = judge(&m, &map, &then(tagged(through(&cw), 0), tagged(second, 1)));
    let met: Vec<bool> = r.verdicts.iter().map(|v| v.met).collect();
    assert_eq!(met, [true, true], "{:#?}", r.verdicts);
    // once joined, the corridor binds: the same 5 m swing (north, from the
    // circle's top) after a quarter of the second loop fails it
    let quarter = circle(c, 7.0, 0.25);
    let swing = [
        *quarter.last().unwrap(),
        c + Vec2::new(0.0, 12.0),
        *quarter.last().unwrap(),
    ];
    let late = then(then(through(&quarter), through(&swing)), through(&circle(c, 7.0, 1.0)));
    let r = judge(&m, &map, &then(tagged(through(&cw), 0), tagged(late, 1)));
    assert!(
        !r.verdicts[1].met && r.verdicts[1].detail.contains("left the 3.5 m corridor"),
        "{:#?}",
        r.verdicts
    );
}

/// A directed loop begun inside its corridor and run the wrong way round
/// never joins its path; one whose way the mission leaves open is met
/// either way.
#[test]
fn a_directed_loop_begun_inside_its_corridor_and_run_the_wrong_way_round_is_missed() {
    let c = Vec2::new(28.0, 62.0);
    let ccw = through(&circle(c, 7.0, 1.0));
    let mut cw_pts = circle(c, 7.0, 1.0);
    cw_pts.reverse();
    let cw = through(&cw_pts);
    let (m, map) = mission("go around the left fountain clockwise");
    assert!(judge(&m, &map, &cw).success);
    let r = judge(&m, &map, &ccw);
    assert!(
        !r.success && r.verdicts[0].detail.contains("never joined the path"),
        "{:#?}",
        r.verdicts
    );
    let (m, map) = mission("go around the left fountain");
    assert!(judge(&m, &map, &cw).success);
    assert!(judge(&m, &map, &ccw).success);
}

/// A leg begun outside its corridor is judged from where the track enters
/// it, whatever its heading there (session 30: judging those joins by
/// direction too forgave an overshoot across the path on a steep join from
/// open water): a boat that comes straight in from 11 m out, runs 3.7 m
/// past the circle toward the fountain before turning onto it, misses.
#[test]
fn a_leg_begun_outside_its_corridor_is_judged_from_where_the_track_enters_it() {
    let (m, map) = mission("go around the left fountain");
    let c = Vec2::new(28.0, 62.0);
    let top = c + Vec2::new(0.0, 7.0);
    let mut ccw_from_top: Vec<Vec2> = circle(c, 7.0, 1.25)[90..].to_vec();
    ccw_from_top.insert(0, top);
    let straight_in = through(&[c + Vec2::new(0.0, 18.0), top, c + Vec2::new(0.0, 3.3), top]);
    let r = judge(&m, &map, &then(straight_in, through(&ccw_from_top)));
    assert!(
        !r.success && r.verdicts[0].detail.contains("left the 3.5 m corridor"),
        "{:#?}",
        r.verdicts
    );
    // the same join without the overshoot is met
    let clean = through(&[c + Vec2::new(0.0, 18.0), top]);
    assert!(judge(&m, &map, &then(clean, through(&ccw_from_top))).success);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// The judge never panics on any track against any generated mission
    /// (points anywhere, NaN and infinite ones, repeats, any objective
    /// record), gives one verdict per criterion, and its TCR is a fraction.
    #[test]
    fn judging_any_track_never_panics(
        seed in any::<u64>(),
        t in 0usize..7,
        track in proptest::collection::vec(
            (
                prop_oneof![8 => -20.0f64..130.0, 1 => Just(f64::NAN), 1 => Just(f64::INFINITY)],
                -20.0f64..130.0,
                proptest::option::of(0usize..8),
            ),
            0..150,
        ),
    ) {
        let lake = Map::load(Path::new("maps/lake")).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let g = generate::generate_task(&lake, &mut rng, TaskType::ALL[t]).expect("a valid mission");
        let (m, map) = mission(&g.text);
        let samples: Vec<Sample> = track
            .iter()
            .enumerate()
            .map(|(i, &(x, y, objective))| Sample {
                t: i as f64,
                pos: Vec2::new(x, y),
                speed: 1.0,
                fix: i % 7 == 0,
                objective,
            })
            .collect();
        let r = judge(&m, &map, &samples);
        prop_assert!((0.0..=1.0).contains(&r.tcr), "{}", r.tcr);
        prop_assert_eq!(r.verdicts.len(), m.objectives.len() + m.constraints.len());
    }

    /// Judging a growing track again and again with one cache, as the
    /// monitor does, gives what judging each prefix afresh gives, to the
    /// bit; so does a judge handed a track that is not the last one grown
    /// (shorter, or another).
    #[test]
    fn a_cached_judge_of_a_growing_track_is_the_fresh_judge(
        seed in any::<u64>(),
        t in 0usize..7,
        start in (10.0f64..100.0, 10.0f64..100.0),
        steps in proptest::collection::vec(
            (
                prop_oneof![20 => (-1.5f64..1.5).prop_map(Some), 1 => Just(None)],
                -1.5f64..1.5,
                proptest::option::of(0usize..6),
            ),
            1..160,
        ),
        cut in 1usize..12,
    ) {
        let lake = Map::load(Path::new("maps/lake")).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let g = generate::generate_task(&lake, &mut rng, TaskType::ALL[t]).expect("a valid mission");
        let (m, map) = mission(&g.text);
        let refs = references(&plan(&m, &map), m.objectives.len());
        // a random walk, now and then a NaN position
        let mut pos = Vec2::new(start.0, start.1);
        let samples: Vec<Sample> = steps
            .iter()
            .enumerate()
            .map(|(i, &(dx, dy, objective))| {
                let at = match dx {
                    Some(dx) => {
                        pos = pos + Vec2::new(dx, dy);
                        pos
                    }
                    None => Vec2::new(f64::NAN, pos.y),
                };
                Sample { t: i as f64, pos: at, speed: 1.0, fix: i % 5 == 0, objective }
            })
            .collect();
        let bits = |c: &Completion| format!("{c:?}");
        let mut judge = Judge::new(&m, &map, std::borrow::Cow::Borrowed(&refs));
        let mut n = 0;
        while n < samples.len() {
            n = (n + cut).min(samples.len());
            let fresh = evaluate(&m, &map, &refs, &samples[..n]);
            let cached = judge.judge(&samples[..n]);
            prop_assert_eq!(bits(&fresh), bits(&cached), "prefix {}", n);
        }
        // shorter again, then another track
        let half = &samples[..samples.len() / 2];
        prop_assert_eq!(bits(&evaluate(&m, &map, &refs, half)), bits(&judge.judge(half)));
        let moved: Vec<Sample> = samples.iter().map(|s| Sample { pos: s.pos + Vec2::new(0.7, -0.4), ..*s }).collect();
        prop_assert_eq!(bits(&evaluate(&m, &map, &refs, &moved)), bits(&judge.judge(&moved)));
        // and the first track again, whole
        prop_assert_eq!(bits(&evaluate(&m, &map, &refs, &samples)), bits(&judge.judge(&samples)));
    }
}
