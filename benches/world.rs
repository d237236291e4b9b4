//! Simulator and estimator benchmarks (DESIGN §9). Targets on one core:
//! at least 1,000,000 physics substeps/s and 100,000 decision steps/s
//! (world step with its 20 substeps and 10 IMU samples, plus the EKF's 10
//! predict/update cycles and the occasional GPS update).
//!
//! `cargo bench --bench world`; criterion reports time per iteration and the
//! throughput in elements (substeps or decision steps) per second.
//!
//! Each timed batch starts from a fresh world (built outside the timing) at
//! the same open-water start, so what is measured is open water. Until
//! session 17 one world ran for the whole benchmark: the current carried the
//! circling boat onto the shore within minutes of simulated time, and most
//! of the measured substeps were of a boat in contact with the shore.

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use guidec::estimate::{Ekf, EkfConfig};
use guidec::map::Map;
use guidec::map::geometry::Vec2;
use guidec::world::{Action, AutopilotParams, Pose, SUBSTEPS_PER_STEP, Vessel, VesselParams, World};
use std::hint::black_box;
use std::path::Path;

// the binary's allocator (src/main.rs), so the figures are the binary's
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn lake() -> Map {
    Map::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/lake")).expect("maps/lake")
}

/// A circling setpoint: the boat turns on the spot while the current and
/// turbulence carry it (a batch is 50–100 s, a few metres of drift).
fn circling(k: u64) -> Action {
    Action::new(70.0, (k as f64 * 0.3) % std::f64::consts::TAU, k % 30 == 29)
}

fn bench(c: &mut Criterion) {
    let map = lake();
    let start = Pose::new(40.0, 40.0, 0.0);

    let mut g = c.benchmark_group("world");
    const BATCH: usize = 1000;
    g.throughput(Throughput::Elements(BATCH as u64));
    g.bench_function("vessel_substeps", |b| {
        let mut v = Vessel::new(VesselParams::SURVEYOR, AutopilotParams::DEFAULT, start);
        let water = Vec2::new(0.05, -0.02);
        let mut k = 0u64;
        b.iter(|| {
            for _ in 0..BATCH {
                k += 1;
                v.substep(
                    70.0,
                    (k / 20) as f64 * 0.3 % std::f64::consts::TAU,
                    black_box(water),
                    0.0,
                    0.05,
                );
            }
            black_box(v.state().pose)
        })
    });
    let fresh = |seed: u64| World::new(&map, start, seed).expect("start in open water");
    g.bench_function("physics_substeps", |b| {
        b.iter_batched(
            || fresh(1),
            |mut w| {
                for k in 0..(BATCH / SUBSTEPS_PER_STEP) as u64 {
                    w.advance_physics(circling(k), SUBSTEPS_PER_STEP);
                }
                black_box(w.true_pose())
            },
            BatchSize::SmallInput,
        )
    });

    const STEPS: usize = 100;
    g.throughput(Throughput::Elements(STEPS as u64));
    g.bench_function("world_steps", |b| {
        b.iter_batched(
            || fresh(2),
            |mut w| {
                for k in 0..STEPS as u64 {
                    black_box(w.step(circling(k)));
                }
                black_box(w.true_pose())
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("decision_steps_with_ekf", |b| {
        b.iter_batched(
            || (fresh(3), Ekf::new(start, EkfConfig::DEFAULT)),
            |(mut w, mut ekf)| {
                for k in 0..STEPS as u64 {
                    let out = w.step(circling(k));
                    ekf.process(&out.readings);
                }
                black_box(ekf.r95())
            },
            BatchSize::SmallInput,
        )
    });
    g.bench_function("ekf_only_steps", |b| {
        let mut w = World::new(&map, start, 4).expect("start in open water");
        let readings: Vec<_> = (0..STEPS as u64).map(|k| w.step(circling(k)).readings).collect();
        let mut ekf = Ekf::new(start, EkfConfig::DEFAULT);
        b.iter(|| {
            for r in &readings {
                ekf.process(black_box(r));
            }
            black_box(ekf.r95())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
