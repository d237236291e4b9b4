//! CLIP benchmarks (DESIGN §5, §9): patches/s of the shipped CLIP
//! (`models/clip-lake`), and compiling a paper mission with `--tsum clip`
//! warm (patch embeddings from the cache) and cold (model load, no cache).
//! Targets on 2 cores: warm ≤ 100 ms, cold ≤ 3 s.
//!
//! `cargo bench --bench clip`. Candle on the CPU runs its matmuls on rayon;
//! set RAYON_NUM_THREADS to pin the thread count.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use guidec::clip::data::{GRID, STRIDE, WINDOW};
use guidec::clip::tsum::ClipTsum;
use guidec::mission::{self, CheckOptions, MapCache};
use guidec::plan::{Plan, TsumBy};
use std::hint::black_box;
use std::path::{Path, PathBuf};

// the binary's allocator (src/main.rs), so the figures are the binary's
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn compile(clip: &ClipTsum, mission_file: &Path) -> Plan {
    let mut maps = MapCache::default();
    let c = mission::check_file(mission_file, &CheckOptions::default(), &mut maps).expect("mission");
    let (m, map) = (c.mission.expect("valid mission"), c.map.expect("map"));
    let img = image::open(map.image.as_ref().expect("overhead image"))
        .expect("image")
        .to_rgb8();
    Plan::compile_by(m, &map, TsumBy::Clip(clip, &img)).expect("compiles")
}

fn bench(c: &mut Criterion) {
    let model = root().join("models/clip-lake");
    let mission_file = root().join("missions/paper/fig3-fountains.yaml");
    let overhead = image::open(root().join("maps/lake/overhead.png"))
        .expect("overhead")
        .to_rgb8();
    let uncached = ClipTsum::load(&model, None).expect("the shipped CLIP");
    let crops: Vec<_> = guidec::clip::patches(&overhead, WINDOW, STRIDE)
        .into_iter()
        .map(|(p, _)| p)
        .collect();
    assert_eq!(crops.len(), GRID * GRID);

    let mut g = c.benchmark_group("clip");
    g.sample_size(10);
    g.throughput(Throughput::Elements(crops.len() as u64));
    g.bench_function("patch_embeddings_625", |b| {
        b.iter(|| black_box(uncached.clip.embed_images(&crops, 256).expect("embeds")))
    });
    g.throughput(Throughput::Elements(1));

    let cache = std::env::temp_dir().join(format!("guidec-bench-cache-{}", std::process::id()));
    let cached = ClipTsum::load(&model, Some(cache.clone())).expect("the shipped CLIP");
    compile(&cached, &mission_file); // fills the cache
    g.bench_function("compile_fig3_warm", |b| {
        b.iter(|| black_box(compile(&cached, &mission_file)))
    });
    g.bench_function("compile_fig3_cold", |b| {
        b.iter(|| {
            let clip = ClipTsum::load(&model, None).expect("the shipped CLIP");
            black_box(compile(&clip, &mission_file))
        })
    });
    g.finish();
    std::fs::remove_dir_all(&cache).ok();
}

criterion_group!(benches, bench);
criterion_main!(benches);
