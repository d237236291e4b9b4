//! Language-server benchmark: the latency of diagnostics after a change,
//! for each paper mission (target: under 20 ms). This measures what the
//! server runs per change, in process: document text → the front end →
//! `publishDiagnostics` parameters ([`Analyzer::analyze`] then
//! [`Analysis::publish`]), with the map cache warm as it is after the first
//! change. `edit/…` first applies an incremental one-character change at
//! the end of the document, as a keystroke would.

use criterion::{Criterion, criterion_group, criterion_main};
use guidec::lsp::{Analyzer, DocKind, Settings, apply_change, uri};
use lsp_types::{Position, Range, TextDocumentContentChangeEvent};
use std::hint::black_box;
use std::path::Path;

// the binary's allocator (src/main.rs), so the figures are the binary's
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn bench(c: &mut Criterion) {
    let mut files: Vec<_> = std::fs::read_dir("missions/paper")
        .expect("missions/paper")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
    files.sort();
    let mut analyzer = Analyzer::new(Settings::default());
    let mut group = c.benchmark_group("lsp-diagnostics");
    for f in &files {
        let text = std::fs::read_to_string(f).expect("mission");
        let abs = Path::new(env!("CARGO_MANIFEST_DIR")).join(f);
        let doc = uri::from_path(&abs).expect("uri");
        let name = f.file_stem().unwrap_or_default().to_string_lossy().into_owned();
        // Warm the map cache and check the mission is clean.
        let first = analyzer.analyze(&doc, &text, DocKind::YamlMission);
        assert!(
            first.lsp_diagnostics().is_empty(),
            "{name}: {:?}",
            first.lsp_diagnostics()
        );
        group.bench_function(format!("change/{name}"), |b| {
            b.iter(|| {
                analyzer
                    .analyze(&doc, black_box(&text), DocKind::YamlMission)
                    .publish(Some(1))
            })
        });
        let lines = text.lines().count() as u32;
        group.bench_function(format!("edit/{name}"), |b| {
            b.iter(|| {
                let mut t = text.clone();
                let at = Position {
                    line: lines,
                    character: 0,
                };
                apply_change(
                    &mut t,
                    TextDocumentContentChangeEvent {
                        range: Some(Range { start: at, end: at }),
                        range_length: None,
                        text: "#".into(),
                    },
                );
                analyzer
                    .analyze(&doc, black_box(&t), DocKind::YamlMission)
                    .publish(Some(2))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
