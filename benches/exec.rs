//! Executor benchmarks (issue #7): the executor's overhead per decision
//! without the policy — estimator, observation builder, shield, monitor
//! and logging around the simulator step — and the wall time of a full
//! simulated run of each paper mission with the shipped policy.
//!
//! `cargo bench --bench exec`. `decision/sim_step_only` is the simulator's
//! share of `decision/executor_with_null_policy`; their difference is the
//! executor's overhead.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use guidec::exec::sim::SimTarget;
use guidec::exec::target::{Command, Target};
use guidec::exec::{self, RunOptions};
use guidec::mission::{self, CheckOptions, MapCache};
use guidec::plan::{Plan, TsumSource};
use guidec::policy::{Observation, Policy};
use guidec::report::log::LogLine;
use guidec::world::{Action, WorldConfig};
use std::hint::black_box;
use std::path::Path;

// the binary's allocator (src/main.rs), so the figures are the binary's
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn plan_of(path: &Path) -> (Plan, std::sync::Arc<guidec::map::Map>) {
    let mut maps = MapCache::default();
    let c = mission::check_file(path, &CheckOptions::default(), &mut maps).expect("mission reads");
    let map = c.map.expect("map");
    (
        Plan::compile(c.mission.expect("mission resolves"), &map, TsumSource::Reference),
        map,
    )
}

/// Circles in open water: costs nothing to decide.
struct Null(u64);

impl Policy for Null {
    fn name(&self) -> &str {
        "null"
    }
    fn reset(&mut self, _: &Plan, _: &guidec::map::Map, _: u64) {
        self.0 = 0;
    }
    fn act(&mut self, _: &Observation) -> Action {
        self.0 += 1;
        Action::new(60.0, (self.0 as f64 * 0.3) % std::f64::consts::TAU, self.0 % 30 == 29)
    }
}

const DECISIONS: u64 = 60;

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (plan, map) = plan_of(&root.join("missions/paper/waypoint.yaml"));
    let start = plan.start_pose(&map);
    let mut g = c.benchmark_group("decision");
    g.throughput(Throughput::Elements(DECISIONS));
    g.bench_function("executor_with_null_policy", |b| {
        b.iter(|| {
            let mut target = SimTarget::new(&map, start, 1, WorldConfig::default(), false).expect("start");
            let opts = RunOptions {
                max_time_s: Some(DECISIONS as f64),
                ..RunOptions::default()
            };
            let mut sink = |l: &LogLine| black_box(serde_json::to_vec(l).map(|_| ()).map_err(std::io::Error::other));
            black_box(exec::execute(&plan, &map, &mut target, &mut Null(0), &opts, &mut sink).expect("runs"))
        })
    });
    g.bench_function("sim_step_only", |b| {
        b.iter(|| {
            let mut target = SimTarget::new(&map, start, 1, WorldConfig::default(), false).expect("start");
            let mut p = Null(0);
            for _ in 0..DECISIONS {
                let a = p.act_blind();
                black_box(target.step(&Command { action: a, hold: false }).expect("steps"));
            }
        })
    });
    g.finish();

    let mut g = c.benchmark_group("paper_run");
    g.sample_size(10);
    for f in mission::collect_files(&root.join("missions/paper")).expect("missions") {
        let (plan, map) = plan_of(&f);
        let name = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let start = plan.start_pose(&map);
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut target = SimTarget::new(&map, start, 1, WorldConfig::default(), false).expect("start");
                let mut policy = guidec::policy::by_name("tracker").expect("shipped");
                let mut sink =
                    |l: &LogLine| black_box(serde_json::to_vec(l).map(|_| ()).map_err(std::io::Error::other));
                black_box(
                    exec::execute(
                        &plan,
                        &map,
                        &mut target,
                        policy.as_mut(),
                        &RunOptions::default(),
                        &mut sink,
                    )
                    .expect("runs"),
                )
            })
        });
    }
    g.finish();
}

impl Null {
    /// The same actions without an observation (for the simulator-only loop).
    fn act_blind(&mut self) -> Action {
        self.0 += 1;
        Action::new(60.0, (self.0 as f64 * 0.3) % std::f64::consts::TAU, self.0 % 30 == 29)
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
