//! Tests of the simulator: determinism, the calibrated dynamics, the
//! autopilot, collisions and robustness to bad actions.

use super::*;
use crate::map::Map;
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::{Path, PathBuf};

pub(crate) fn lake() -> Map {
    Map::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/lake")).expect("the lake map loads")
}

/// A square of open water `size` metres across, with extra feature YAML.
pub(crate) fn square_map(size: f64, features: &str) -> Map {
    let px = (size / 0.5).round() as u32;
    let text = format!(
        "name: test\nsize_px: [{px}, {px}]\nresolution: 0.5\norigin: {{ lat: 25.0, lon: -80.0 }}\n\
         water: [[0, 0], [{size}, 0], [{size}, {size}], [0, {size}]]\nfeatures:\n{features}"
    );
    match Map::from_text("test.yaml".into(), text, PathBuf::from(".")) {
        Ok(m) => m,
        Err(e) => panic!("test map is invalid: {e}"),
    }
}

fn calm(map: &Map, start: Pose) -> World {
    World::with_config(map, start, 7, WorldConfig::calm()).expect("start is in open water")
}

#[test]
fn same_seed_gives_a_bit_identical_trajectory() {
    let map = lake();
    let start = Pose::new(40.0, 22.0, FRAC_PI_2);
    let actions: Vec<Action> = (0..120)
        .map(|k| Action::new((k * 7 % 86) as f64, (k as f64 * 0.37) % 6.3, k % 17 == 0))
        .collect();
    let run = |seed: u64| {
        let mut w = World::new(&map, start, seed).expect("start is in open water");
        actions.iter().map(|a| w.step(*a)).collect::<Vec<_>>()
    };
    let (a, b) = (run(11), run(11));
    for (x, y) in a.iter().zip(&b) {
        let bits = |s: &VesselState| {
            [
                s.pose.position.x,
                s.pose.position.y,
                s.pose.heading,
                s.surge,
                s.sway,
                s.yaw_rate,
                s.thrust,
            ]
            .map(f64::to_bits)
        };
        assert_eq!(bits(&x.truth), bits(&y.truth));
        assert_eq!(x, y);
    }
    let c = run(12);
    assert_ne!(
        a.last().map(|o| o.truth),
        c.last().map(|o| o.truth),
        "another seed, another episode"
    );
}

#[test]
fn asking_for_fixes_does_not_change_the_true_trajectory() {
    let map = lake();
    let start = Pose::new(40.0, 22.0, FRAC_PI_2);
    let mut w1 = World::new(&map, start, 5).expect("start is in open water");
    let mut w2 = World::new(&map, start, 5).expect("start is in open water");
    for k in 0..60 {
        let a = Action::new(60.0, 1.2 + 0.02 * k as f64, false);
        let o1 = w1.step(a);
        let o2 = w2.step(Action {
            exact_fix: k % 3 == 0,
            ..a
        });
        assert_eq!(o1.truth, o2.truth);
        assert_eq!(o1.readings.samples, o2.readings.samples);
        assert_eq!(o2.readings.gps.is_some(), k % 3 == 0);
    }
    assert_eq!(w1.gps_fixes(), 0);
    assert_eq!(w2.gps_fixes(), 20);
}

#[test]
fn top_speed_is_about_two_metres_per_second() {
    let map = square_map(400.0, "  []\n");
    let mut w = calm(&map, Pose::new(20.0, 200.0, 0.0));
    let mut last = None;
    for _ in 0..40 {
        last = Some(w.step(Action::new(THROTTLE_MAX, 0.0, false)));
    }
    let o = last.expect("stepped");
    let speed = o.truth.ground_velocity.norm();
    assert!((1.8..=2.2).contains(&speed), "top speed {speed}");
    assert!(
        (o.truth.surge - 2.0).abs() < 0.01,
        "calibrated to 2 m/s, got {}",
        o.truth.surge
    );
    // Half throttle is slower, zero throttle coasts to a stop.
    for _ in 0..40 {
        w.step(Action::new(THROTTLE_MAX / 2.0, 0.0, false));
    }
    let half = w.truth().surge;
    assert!(half > 1.0 && half < 1.6, "half throttle {half}");
    for _ in 0..60 {
        w.step(Action::new(0.0, 0.0, false));
    }
    assert!(w.truth().surge < 0.05, "coasting {}", w.truth().surge);
}

#[test]
fn turns_respect_the_rate_limit() {
    let map = square_map(400.0, "  []\n");
    let limit = AutopilotParams::DEFAULT.max_yaw_rate;
    for throttle in [0.0, 30.0, THROTTLE_MAX] {
        let mut w = calm(&map, Pose::new(200.0, 200.0, 0.0));
        for _ in 0..10 {
            w.step(Action::new(throttle, 0.0, false));
        }
        let mut max_rate: f64 = 0.0;
        for k in 0..40 {
            // Reverse the setpoint every 10 s: full-rate turns both ways.
            let alpha = if (k / 10) % 2 == 0 { PI - 0.01 } else { 0.0 };
            let a = w.sanitize(Action::new(throttle, alpha, false));
            for _ in 0..SUBSTEPS_PER_STEP {
                w.substep(a.throttle, a.heading, &mut Vec::new());
                max_rate = max_rate.max(w.truth().yaw_rate.abs());
            }
        }
        assert!(
            max_rate > 0.9 * limit,
            "turns use the rate ({max_rate} at throttle {throttle})"
        );
        assert!(
            max_rate <= limit * 1.02,
            "yaw rate {max_rate} exceeds the limit {limit} at throttle {throttle}"
        );
    }
}

#[test]
fn autopilot_settles_after_a_step_without_big_overshoot() {
    let map = square_map(400.0, "  []\n");
    for (throttle, step) in [
        (0.0, FRAC_PI_2),
        (40.0, 2.5),
        (THROTTLE_MAX, -FRAC_PI_2),
        (THROTTLE_MAX, PI - 0.05),
    ] {
        let mut w = calm(&map, Pose::new(200.0, 200.0, 0.0));
        for _ in 0..10 {
            w.step(Action::new(throttle, 0.0, false));
        }
        let target = wrap_pi(step);
        let mut overshoot: f64 = 0.0;
        let mut settled_at = None;
        for k in 1..=30 {
            let a = w.sanitize(Action::new(throttle, target, false));
            for _ in 0..SUBSTEPS_PER_STEP {
                w.substep(a.throttle, a.heading, &mut Vec::new());
                // Error measured in the direction of the step: negative is past the target.
                let e = wrap_pi(target - w.truth().pose.heading) * step.signum();
                overshoot = overshoot.max(-e);
            }
            let e = wrap_pi(target - w.truth().pose.heading).abs();
            if e < 3f64.to_radians() && settled_at.is_none() {
                settled_at = Some(k);
            }
            if e >= 3f64.to_radians() {
                settled_at = None;
            }
        }
        let t = settled_at.unwrap_or(usize::MAX);
        assert!(t <= 15, "step {step} at throttle {throttle}: settled at {t} s");
        assert!(
            overshoot < 5f64.to_radians(),
            "overshoot {} deg",
            overshoot.to_degrees()
        );
    }
}

#[test]
fn driving_into_a_fountain_records_contact_on_its_rim() {
    let map = lake();
    // The central fountain: centre (56, 56), radius 2.5. Approach from the west.
    let mut w = World::new(&map, Pose::new(36.0, 56.0, 0.0), 3).expect("start is in open water");
    let mut hits = Vec::new();
    for _ in 0..30 {
        hits.extend(w.step(Action::new(THROTTLE_MAX, 0.0, false)).collisions);
        if !hits.is_empty() {
            break;
        }
    }
    let c = hits.first().expect("the run hits the fountain");
    assert_eq!(c.what, "central fountain");
    let rim = c.point.dist(Vec2::new(56.0, 56.0));
    assert!(
        (rim - 2.5).abs() <= 0.2,
        "contact point {:?} is {rim} m from the centre",
        c.point
    );
    assert!(c.point.x < 56.0, "contact on the western side");
    // The vessel was stopped and kept out of the disc.
    let p = w.true_pose().position;
    assert!(p.dist(Vec2::new(56.0, 56.0)) >= 2.5 + VesselParams::SURVEYOR.hull_radius - 0.2);
    assert_eq!(w.collisions(), &hits[..]);
}

#[test]
fn leaving_the_water_records_the_shore_once() {
    let map = lake();
    let mut w = World::new(&map, Pose::new(56.0, 40.0, -FRAC_PI_2), 4).expect("start is in open water");
    for _ in 0..60 {
        w.step(Action::new(THROTTLE_MAX, 3.0 * FRAC_PI_2, false));
    }
    let shore: Vec<&Collision> = w.collisions().iter().filter(|c| c.what == SHORE).collect();
    assert_eq!(
        shore.len(),
        1,
        "pinned against the shore is one collision: {:?}",
        w.collisions()
    );
    let c = shore[0];
    assert!(
        map.water.boundary_closest(c.point).0 < 1e-6,
        "contact point on the shoreline"
    );
    assert!(c.point.y < 12.0, "south shore");
    let p = w.true_pose().position;
    assert!(map.water.contains(p), "pushed back into the water");
}

/// Regression (session 17): contact stopped the hull dead on every
/// substep it touched, so where the current set onto a shore the boat
/// never got the speed to beat it and stayed pinned there for the rest of
/// the run, at full throttle pointed away (an evaluation run of `Survey
/// the upper-right quadrant.` sat on the north-east shore for 400 s). Now
/// contact takes away only the motion into the shore.
#[test]
fn a_boat_set_onto_the_shore_by_the_current_can_drive_off_it() {
    let map = square_map(40.0, "  []\n");
    let config = WorldConfig {
        disturbance: DisturbanceConfig {
            current_max: 0.15,
            ..DisturbanceConfig::CALM
        },
        ..WorldConfig::calm()
    };
    let start = Pose::new(34.0, 20.0, 0.0);
    // a seed whose current sets east, onto the east shore, nearly at the
    // largest speed
    let mut w = (0..500u64)
        .map(|seed| World::with_config(&map, start, seed, config).expect("open water"))
        .find(|w| w.disturbance.current().x > 0.13)
        .expect("some seed draws an easterly current");
    for _ in 0..15 {
        w.step(Action::new(THROTTLE_MAX, 0.0, false));
    }
    assert_eq!(
        w.collisions().len(),
        1,
        "it reached the east shore: {:?}",
        w.collisions()
    );
    assert!(w.true_pose().position.x > 38.0);
    for _ in 0..40 {
        w.step(Action::new(THROTTLE_MAX, PI, false));
    }
    let p = w.true_pose().position;
    assert!(p.x < 20.0, "still at the shore: {p:?}");
}

/// A contact records the hull's speed into what it hit: driven at the
/// shore at full throttle the boat makes an impact at about its top speed;
/// set onto it by the current with the throttle at zero, a touch at the
/// current's speed (most collisions of the evaluation, session 32).
#[test]
fn a_contact_records_the_speed_into_what_was_hit() {
    let map = square_map(40.0, "  []\n");
    let mut w = calm(&map, Pose::new(20.0, 20.0, 0.0));
    for _ in 0..30 {
        w.step(Action::new(THROTTLE_MAX, 0.0, false));
    }
    let hit = w.collisions().first().expect("it reached the east shore");
    assert!(
        (1.5..=2.3).contains(&hit.speed) && hit.speed >= collision::TOUCH_SPEED_M_S,
        "head-on at full throttle: {hit:?}"
    );
    let config = WorldConfig {
        disturbance: DisturbanceConfig {
            current_max: 0.15,
            ..DisturbanceConfig::CALM
        },
        ..WorldConfig::calm()
    };
    let start = Pose::new(37.0, 20.0, PI);
    let mut w = (0..500u64)
        .map(|seed| World::with_config(&map, start, seed, config).expect("open water"))
        .find(|w| w.disturbance.current().x > 0.13)
        .expect("some seed draws an easterly current");
    let set = w.disturbance.current().x;
    for _ in 0..60 {
        w.step(Action::new(0.0, PI, false));
    }
    let touch = w.collisions().first().expect("the current set it onto the east shore");
    assert!(
        touch.speed < collision::TOUCH_SPEED_M_S && (touch.speed - set).abs() < 0.05,
        "set on at {set:.3} m/s: {touch:?}"
    );
}

#[test]
fn obstacle_polygons_and_point_buoys_collide() {
    let map = square_map(
        200.0,
        "  - name: rock\n    kind: island\n    polygon: [[100, 90], [110, 90], [110, 110], [100, 110]]\n\
         \x20 - name: marker\n    kind: buoy\n    point: [100, 30]\n\
         \x20 - name: swim zone\n    kind: region\n    polygon: [[40, 90], [60, 90], [60, 110], [40, 110]]\n",
    );
    let mut w = calm(&map, Pose::new(20.0, 100.0, 0.0));
    let mut hits = Vec::new();
    for _ in 0..60 {
        hits.extend(w.step(Action::new(THROTTLE_MAX, 0.0, false)).collisions);
    }
    assert_eq!(hits.len(), 1, "{hits:?}");
    assert_eq!(hits[0].what, "rock", "a region is not an obstacle");
    assert!((hits[0].point.x - 100.0).abs() < 1e-9);
    let mut w = calm(&map, Pose::new(20.0, 30.0, 0.0));
    let mut hits = Vec::new();
    for _ in 0..60 {
        hits.extend(w.step(Action::new(THROTTLE_MAX, 0.0, false)).collisions);
    }
    assert_eq!(hits.iter().map(|c| c.what.as_str()).collect::<Vec<_>>(), ["marker"]);
}

#[test]
fn bad_starts_are_errors() {
    let map = lake();
    assert!(matches!(
        World::new(&map, Pose::new(f64::NAN, 1.0, 0.0), 1),
        Err(WorldError::StartNotFinite(_))
    ));
    assert!(matches!(
        World::new(&map, Pose::new(1.0, 1.0, 0.0), 1),
        Err(WorldError::StartOnShore { .. })
    ));
    match World::new(&map, Pose::new(56.0, 56.0, 0.0), 1) {
        Err(WorldError::StartInObstacle { name, .. }) => assert_eq!(name, "central fountain"),
        other => panic!("expected StartInObstacle, got {other:?}"),
    }
    let msg = World::new(&map, Pose::new(1.0, 1.0, 0.0), 1)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("not in open water"), "{msg}");
}

#[test]
fn absurd_actions_never_panic_and_keep_the_state_finite() {
    let map = lake();
    let mut w = World::new(&map, Pose::new(56.0, 30.0, 0.0), 9).expect("start is in open water");
    let bad = [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        -1e308,
        1e308,
        -0.0,
        5e-324,
        1e9,
        -7.0,
    ];
    for (k, &x) in bad.iter().cycle().take(300).enumerate() {
        let y = bad[(k * 5 + 3) % bad.len()];
        let o = w.step(Action::new(x, y, k % 2 == 0));
        assert!((0.0..=THROTTLE_MAX).contains(&o.action.throttle));
        assert!((0.0..std::f64::consts::TAU).contains(&o.action.heading));
        assert!(o.truth.pose.is_finite() && o.truth.surge.is_finite() && o.truth.yaw_rate.is_finite());
        for s in &o.readings.samples {
            assert!(s.heading.is_finite() && s.yaw_rate.is_finite() && s.water_speed.is_finite());
        }
        assert!(map.water.contains(o.truth.pose.position), "stays in the lake");
    }
}

#[test]
fn readings_cover_the_step() {
    let map = lake();
    let mut w = World::new(&map, Pose::new(56.0, 30.0, 0.0), 2).expect("start is in open water");
    w.step(Action::new(40.0, 0.0, false));
    let o = w.step(Action::new(40.0, 0.0, true));
    assert_eq!(o.t, 2.0);
    let ts: Vec<f64> = o.readings.samples.iter().map(|s| s.t).collect();
    assert!((ts[0] - 1.1).abs() < 1e-9 && (ts[9] - 2.0).abs() < 1e-9, "{ts:?}");
    assert!(o.readings.samples.iter().all(|s| (s.dt - 0.1).abs() < 1e-9));
    let fix = o.readings.gps.expect("a fix was asked for");
    assert!(fix.position.dist(o.truth.pose.position) < 3.0);
    assert_eq!(w.gps_fixes(), 1);
}

#[test]
fn gps_noise_has_the_stated_sigma() {
    let map = lake();
    let mut w = World::new(&map, Pose::new(56.0, 30.0, 0.0), 21).expect("start is in open water");
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
    for _ in 0..2000 {
        let o = w.step(Action::new(0.0, 0.0, true));
        let fix = o.readings.gps.expect("a fix was asked for");
        let e = fix.position - o.truth.pose.position;
        sx += e.x * e.x;
        sy += e.y * e.y;
        n += 1.0;
    }
    let (sx, sy) = ((sx / n).sqrt(), (sy / n).sqrt());
    assert!((sx - 0.5).abs() < 0.04 && (sy - 0.5).abs() < 0.04, "{sx} {sy}");
}

#[test]
fn outflow_pushes_away_from_fountains_and_fades() {
    let map = lake();
    let cfg = DisturbanceConfig {
        current_max: 0.0,
        turbulence_sigma: 0.0,
        turbulence_outflow_gain: 0.0,
        ..DisturbanceConfig::DEFAULT
    };
    let w = World::with_config(
        &map,
        Pose::new(56.0, 30.0, 0.0),
        1,
        WorldConfig {
            disturbance: cfg,
            ..WorldConfig::default()
        },
    )
    .expect("start is in open water");
    let d = w.disturbance();
    let at_rim = d.outflow_at(Vec2::new(58.5, 56.0));
    assert!((at_rim.x - 0.6).abs() < 1e-3 && at_rim.y.abs() < 1e-3, "{at_rim:?}");
    let near = d.outflow_at(Vec2::new(56.0, 61.0)).norm();
    let far = d.outflow_at(Vec2::new(56.0, 80.0)).norm();
    assert!(near > 0.1 && near < 0.6 && far < 0.01, "{near} {far}");
    assert!(d.outflow_at(Vec2::new(56.0, 61.0)).y > 0.0, "radially outward");
}

#[test]
fn ten_sample_windows_are_one_decision_step() {
    let map = lake();
    let start = Pose::new(40.0, 22.0, FRAC_PI_2);
    let mut a = World::new(&map, start, 11).expect("start is in open water");
    let mut b = World::new(&map, start, 11).expect("start is in open water");
    for k in 0..30 {
        let act = Action::new(60.0, 1.0 + 0.1 * k as f64, k % 5 == 0);
        let out = a.step(act);
        let samples: Vec<ImuSample> = (0..SAMPLES_PER_STEP).map(|_| b.sense(act)).collect();
        assert_eq!(out.readings.samples.to_vec(), samples, "step {k}");
        if act.exact_fix {
            assert_eq!(out.readings.gps, Some(b.gps_fix()), "step {k}");
        }
        assert_eq!(a.truth(), b.truth(), "step {k}");
    }
    assert_eq!(a.gps_fixes(), b.gps_fixes());
}
