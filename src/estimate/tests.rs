//! Tests of the filter: the closed-form r95, robustness, and consistency
//! against the simulator.

use super::consistency::{ConsistencySetup, check};
use super::*;
use crate::map::Map;
use crate::world::{Action, World, WorldConfig};
use std::path::Path;

fn lake() -> Map {
    Map::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/lake")).expect("the lake map loads")
}

#[test]
fn r95_is_the_closed_form_of_the_largest_eigenvalue() {
    let mut ekf = Ekf::new(Pose::new(10.0, 10.0, 0.3), EkfConfig::DEFAULT);
    for k in 0..50 {
        ekf.predict(0.1);
        ekf.update_heading(0.3 + 0.01 * k as f64);
        ekf.update_water_speed(1.5);
        let p = ekf.covariance().fixed_view::<2, 2>(0, 0).into_owned();
        let eig = p.symmetric_eigenvalues().max();
        assert!(
            (ekf.lambda_max_xy() - eig).abs() <= 1e-12 * eig.max(1.0),
            "{} vs {eig}",
            ekf.lambda_max_xy()
        );
        assert!((ekf.r95() - (CHI2_2_95 * eig).sqrt()).abs() < 1e-9);
    }
    assert_eq!(lambda_max_2x2(4.0, 0.0, 1.0), 4.0);
    assert_eq!(lambda_max_2x2(1.0, 0.0, 9.0), 9.0);
    assert!((lambda_max_2x2(2.0, 1.0, 2.0) - 3.0).abs() < 1e-12);
}

#[test]
fn sparse_propagation_equals_the_dense_product() {
    let mut ekf = Ekf::new(Pose::new(10.0, 10.0, 0.3), EkfConfig::DEFAULT);
    for k in 0..30 {
        ekf.predict(0.1);
        ekf.update_heading(0.3 + 0.02 * k as f64);
        ekf.update_water_speed(1.0 + 0.03 * k as f64);
        ekf.update_yaw_rate(0.1);
    }
    let p = *ekf.covariance();
    let g = [-0.3, 0.09, -0.015, 0.2, 0.04, 0.01, 0.1];
    let mut f = Covariance::identity();
    for (&(i, j), &v) in [(0, 2), (0, 3), (0, 4), (1, 2), (1, 3), (1, 4), (2, 4)].iter().zip(&g) {
        f[(i, j)] = v;
    }
    let dense = f * p * f.transpose();
    let sparse = propagate(&p, g);
    assert!(
        (dense - sparse).abs().max() < 1e-12 * dense.abs().max(),
        "{dense} {sparse}"
    );
}

#[test]
fn prediction_grows_uncertainty_and_a_fix_contracts_it() {
    let mut ekf = Ekf::new(Pose::new(50.0, 50.0, 0.0), EkfConfig::DEFAULT);
    let r0 = ekf.r95();
    let mut last = r0;
    for _ in 0..100 {
        ekf.predict(0.1);
        ekf.update_water_speed(2.0);
        assert!(ekf.r95() >= last);
        last = ekf.r95();
    }
    assert!(last > r0 + 0.5, "{r0} -> {last}");
    assert!(ekf.drift() > 0.0);
    ekf.update_gps(Vec2::new(70.0, 50.0));
    assert!(ekf.r95() < 1.5 && ekf.r95() < last);
    assert!(ekf.drift() < 0.1 * (EkfConfig::DEFAULT.drift_velocity * 10.0));
    assert!((ekf.position().x - 70.0).abs() < 1.0);
}

#[test]
fn bad_measurements_and_steps_are_ignored() {
    let mut ekf = Ekf::new(Pose::new(5.0, 5.0, 1.0), EkfConfig::DEFAULT);
    ekf.predict(0.1);
    let (x, p) = (*ekf.mean(), *ekf.covariance());
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        ekf.predict(bad);
        ekf.predict(-1.0);
        assert!(!ekf.update_heading(bad));
        assert!(!ekf.update_yaw_rate(bad));
        assert!(!ekf.update_water_speed(bad));
        assert!(!ekf.update_gps(Vec2::new(bad, 1.0)));
    }
    ekf.predict(0.0);
    assert_eq!((*ekf.mean(), *ekf.covariance()), (x, p));
    // An absurd but finite measurement is applied without breaking anything.
    ekf.update_gps(Vec2::new(1e150, -1e150));
    ekf.predict(1e6);
    assert!(ekf.mean().iter().all(|v| v.is_finite()) && ekf.covariance().iter().all(|v| v.is_finite()));
    let odd = Ekf::with_prior(
        State::repeat(f64::NAN),
        Covariance::repeat(f64::INFINITY),
        EkfConfig::DEFAULT,
    );
    assert!(odd.r95().is_finite() && odd.mean().iter().all(|v| v.is_finite()));
}

#[test]
fn heading_innovation_is_wrapped() {
    let mut ekf = Ekf::new(Pose::new(5.0, 5.0, 3.1), EkfConfig::DEFAULT);
    for _ in 0..20 {
        ekf.update_heading(-3.1);
    }
    // From 3.1 to −3.1 is 0.083 rad through ±π, not 6.2 rad the long way.
    let psi = ekf.pose().heading;
    assert!(psi.abs() > 3.0, "{psi}");
}

/// DESIGN §4: over seeded noisy-mode runs (at least 200; 500 here, because
/// the per-episode current makes the fraction of a 200-run sample vary by
/// about ±1.5 points) the true position lies inside r95 in 90–98 % of
/// decision steps.
#[test]
fn consistent_over_500_noisy_runs() {
    let map = lake();
    let setup = ConsistencySetup {
        runs: 500,
        steps: 300,
        ..ConsistencySetup::default()
    };
    let rep = check(&map, WorldConfig::default(), EkfConfig::DEFAULT, setup).expect("starts are in open water");
    eprintln!("{rep:?}");
    assert_eq!(rep.runs, 500);
    assert_eq!(rep.steps, 150_000);
    assert_eq!(rep.collisions, 0, "the driver keeps clear, so this measures the filter");
    let f = rep.fraction_inside();
    assert!((0.90..=0.98).contains(&f), "fraction inside r95: {f}");
    assert!((1.0..=3.5).contains(&rep.mean_nees), "mean NEES {}", rep.mean_nees);
    for (i, d) in rep.inside_by_decile.iter().enumerate() {
        assert!(*d >= 0.85, "decile {i}: {d}");
    }
}

#[test]
fn consistent_with_periodic_fixes() {
    let map = lake();
    let setup = ConsistencySetup {
        runs: 60,
        steps: 200,
        seed: 777,
        fix_every: 25,
        ..ConsistencySetup::default()
    };
    let rep = check(&map, WorldConfig::default(), EkfConfig::DEFAULT, setup).expect("starts are in open water");
    eprintln!("{rep:?}");
    let f = rep.fraction_inside();
    assert!((0.90..=0.99).contains(&f), "fraction inside r95: {f}");
    assert!(rep.mean_r95 < 5.0, "fixes keep r95 small: {}", rep.mean_r95);
}

#[test]
fn one_fix_brings_r95_below_one_and_a_half_metres() {
    let map = lake();
    for seed in 0..20 {
        let start = Pose::new(40.0, 22.0, 1.4);
        let mut w = World::new(&map, start, seed).expect("start is in open water");
        let mut ekf = Ekf::new(start, EkfConfig::DEFAULT);
        for k in 0..90 {
            let o = w.step(Action::new(40.0, 1.4 + 0.6 * ((k / 15) % 2) as f64, false));
            ekf.process(&o.readings);
        }
        let before = ekf.r95();
        assert!(before > 5.0, "dead reckoning grows r95 ({before})");
        let o = w.step(Action::new(40.0, 1.4, true));
        ekf.process(&o.readings);
        assert!(ekf.r95() < 1.5, "seed {seed}: r95 {before} -> {}", ekf.r95());
        let e = ekf.position().dist(o.truth.pose.position);
        assert!(e < 2.0, "seed {seed}: error after the fix {e}");
    }
}

/// A larger report for tuning the process noise: `cargo test --release --lib
/// consistency_report -- --ignored --nocapture`.
#[test]
#[ignore]
fn consistency_report() {
    let map = lake();
    for (seed, fix_every) in [(10_000, 0), (20_000, 0), (30_000, 30), (40_000, 120)] {
        let setup = ConsistencySetup {
            runs: 1000,
            steps: 300,
            seed,
            fix_every,
            ..ConsistencySetup::default()
        };
        let rep = check(&map, WorldConfig::default(), EkfConfig::DEFAULT, setup).expect("starts are in open water");
        eprintln!(
            "seed {seed} fix_every {fix_every}: inside {:.4} {rep:?}",
            rep.fraction_inside()
        );
    }
}

#[test]
fn the_innovation_nis_on_hand_checked_values() {
    let nis = |nu: (f64, f64), s: [f64; 3]| {
        Innovation {
            nu: Vec2::new(nu.0, nu.1),
            s,
        }
        .nis()
    };
    // Uncorrelated: 3²/4 + 4²/4.
    assert!((nis((3.0, 4.0), [4.0, 0.0, 4.0]) - 6.25).abs() < 1e-12);
    // S = [[2, 1], [1, 2]], S⁻¹ = [[2, -1], [-1, 2]] / 3: νᵀS⁻¹ν for ν = (1, 0)
    // is 2/3 and for (1, 1) is 2/3 too.
    assert!((nis((1.0, 0.0), [2.0, 1.0, 2.0]) - 2.0 / 3.0).abs() < 1e-12);
    assert!((nis((1.0, 1.0), [2.0, 1.0, 2.0]) - 2.0 / 3.0).abs() < 1e-12);
    // Degenerate or not positive definite: infinite, never "within".
    assert_eq!(nis((1.0, 0.0), [1.0, 1.0, 1.0]), f64::INFINITY);
    assert_eq!(nis((1.0, 0.0), [-1.0, 0.0, -1.0]), f64::INFINITY);
    assert_eq!(nis((f64::NAN, 0.0), [1.0, 0.0, 1.0]), f64::INFINITY);
    // The difference of two: the ν's subtract, the S's add.
    let a = Innovation {
        nu: Vec2::new(40.0, 1.0),
        s: [1.0, 0.1, 2.0],
    };
    let b = Innovation {
        nu: Vec2::new(39.0, 0.0),
        s: [0.5, 0.0, 0.5],
    };
    let d = a.minus(&b);
    assert_eq!(d.nu, Vec2::new(1.0, 1.0));
    assert_eq!(d.s, [1.5, 0.1, 2.5]);
}

#[test]
fn a_gps_innovation_uses_the_larger_noise_and_changes_nothing() {
    let mut ekf = Ekf::new(Pose::new(10.0, 20.0, 0.0), EkfConfig::DEFAULT);
    for _ in 0..30 {
        ekf.predict(0.1);
    }
    let before = ekf.clone();
    let p = *ekf.covariance();
    let r = EkfConfig::DEFAULT.r_gps.powi(2);
    let inn = ekf.gps_innovation(Vec2::new(13.0, 16.0), 0.1);
    assert_eq!(inn.nu, Vec2::new(3.0, -4.0));
    assert_eq!(inn.s, [p[(IX, IX)] + r, p[(IX, IY)], p[(IY, IY)] + r]);
    // A receiver that states 2 m: its noise, 4 m², is the larger.
    let inn = ekf.gps_innovation(Vec2::new(13.0, 16.0), 2.0);
    assert_eq!(inn.s, [p[(IX, IX)] + 4.0, p[(IX, IY)], p[(IY, IY)] + 4.0]);
    assert_eq!(ekf.mean(), before.mean());
    assert_eq!(ekf.covariance(), before.covariance());
}

#[test]
fn a_position_reset_puts_the_estimate_on_the_fix_and_forgets_its_correlations() {
    let mut ekf = Ekf::new(Pose::new(10.0, 20.0, 0.5), EkfConfig::DEFAULT);
    for k in 0..100 {
        ekf.predict(0.1);
        ekf.update_heading(0.5 + 0.001 * k as f64);
        ekf.update_water_speed(1.0);
    }
    assert!(ekf.drift() > 0.0 && ekf.covariance()[(IX, IPSI)] != 0.0);
    let heading = ekf.mean()[IPSI];
    assert!(
        !ekf.reset_position(Vec2::new(f64::NAN, 0.0), 1.0),
        "a non-finite fix is refused"
    );
    assert!(ekf.reset_position(Vec2::new(50.0, 60.0), 1.5));
    assert_eq!((ekf.mean()[IX], ekf.mean()[IY]), (50.0, 60.0));
    assert_eq!(ekf.mean()[IPSI], heading, "the rest of the state is kept");
    let p = ekf.covariance();
    for i in [IX, IY] {
        for j in 0..5 {
            let want = if i == j { 2.25 } else { 0.0 };
            assert_eq!((p[(i, j)], p[(j, i)]), (want, want), "({i}, {j})");
        }
    }
    assert_eq!(ekf.drift(), 0.0);
    // The next fix there is well within any gate.
    assert!(ekf.gps_innovation(Vec2::new(50.5, 60.0), 1.5).nis() < 1.0);
}

#[test]
fn a_fix_stating_its_accuracy_is_weighed_by_it_and_the_simulators_is_the_plain_update() {
    let mut ekf = Ekf::new(Pose::new(10.0, 20.0, 0.4), EkfConfig::DEFAULT);
    for k in 0..60 {
        ekf.predict(0.1);
        ekf.update_heading(0.4 + 0.001 * k as f64);
        ekf.update_water_speed(1.0);
    }
    let z = Vec2::new(12.0, 21.0);
    let mut plain = ekf.clone();
    plain.update_gps(z);
    // The simulator states 0.5 m, the filter's own r_gps; a receiver that
    // claims better (RTK's 2 cm) is held to it: both are the plain update,
    // to the bit.
    for sigma in [0.5, 0.02, 0.0, f64::NAN] {
        let mut e = ekf.clone();
        e.update_gps_fix(z, sigma);
        assert_eq!(e.mean(), plain.mean(), "σ = {sigma}");
        assert_eq!(e.covariance(), plain.covariance(), "σ = {sigma}");
        assert_eq!(e.drift(), plain.drift(), "σ = {sigma}");
    }
    // One that states 2 m moves the estimate less and leaves it less sure.
    let mut coarse = ekf.clone();
    coarse.update_gps_fix(z, 2.0);
    let moved = |e: &Ekf| (e.mean()[IX] - ekf.mean()[IX]).hypot(e.mean()[IY] - ekf.mean()[IY]);
    assert!(
        moved(&coarse) < 0.8 * moved(&plain),
        "{} vs {}",
        moved(&coarse),
        moved(&plain)
    );
    assert!(coarse.r95() > 1.3 * plain.r95(), "{} vs {}", coarse.r95(), plain.r95());
    assert!(coarse.drift() > plain.drift());
}

/// How far off the vehicle may be when a fix asked for now lands: r95 plus
/// a decision's travel, never less than r95 (a reversing estimate) or 0.
#[test]
fn a_fix_reaches_r95_plus_a_decisions_travel() {
    let at = |speed: f64, r95: f64| Estimate {
        pose: Pose::new(10.0, 10.0, 0.0),
        speed,
        yaw_rate: 0.0,
        r95,
    };
    assert!((at(1.5, 1.2).fix_reach() - 2.7).abs() < 1e-12);
    assert!((at(-0.4, 1.2).fix_reach() - 1.2).abs() < 1e-12);
    assert_eq!(at(0.0, -1.0).fix_reach(), 0.0);
}
