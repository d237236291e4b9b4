//! Front-end benchmark: parse + resolve + check of each paper mission
//! (target: median under 5 ms in release). `warm` reuses the loaded map, as
//! `guidec check` does across a folder; `cold` loads the map every time.

use criterion::{Criterion, criterion_group, criterion_main};
use guidec::mission::{self, CheckOptions, MapCache};
use std::hint::black_box;
use std::path::Path;

// the binary's allocator (src/main.rs), so the figures are the binary's
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn bench(c: &mut Criterion) {
    let opts = CheckOptions::default();
    let files = mission::collect_files(Path::new("missions/paper")).expect("missions/paper");
    let mut group = c.benchmark_group("check");
    for f in &files {
        let bytes = std::fs::read(f).expect("mission");
        let name = f.file_stem().unwrap_or_default().to_string_lossy().into_owned();
        let path = f.display().to_string();
        let mut maps = MapCache::default();
        group.bench_function(format!("warm/{name}"), |b| {
            b.iter(|| {
                let checked = mission::check_source(&path, black_box(&bytes), None, &opts, &mut maps);
                assert!(checked.mission.is_some());
                checked
            })
        });
        group.bench_function(format!("cold/{name}"), |b| {
            b.iter(|| {
                let mut maps = MapCache::default();
                mission::check_source(&path, black_box(&bytes), None, &opts, &mut maps)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
