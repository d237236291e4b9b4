//! The language server's per-document work on arbitrary text: analysis of
//! a mission, map or GeoJSON document, then hover, definition, completion
//! and code actions at positions all over it (inside lines, past their
//! ends, past the last line, in the middle of multi-byte characters), and
//! incremental `didChange` edits over the same positions. It must never
//! panic; every offset a position maps to lies on a character boundary of
//! the text, and every published range is ordered.
//!
//! The first byte picks the document's kind; the rest is its text.
#![no_main]

use guidec::lsp::analysis::position_offset;
use guidec::lsp::{Analyzer, DocKind, Settings, apply_change, features};
use guidec::source::LineIndex;
use libfuzzer_sys::fuzz_target;
use lsp_types::{Position, Range, TextDocumentContentChangeEvent, Uri};
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::Mutex;

static ANALYZER: Mutex<Option<Analyzer>> = Mutex::new(None);

fn positions(text: &str) -> Vec<Position> {
    let mut out = Vec::new();
    let lines: Vec<&str> = text.split('\n').collect();
    for (i, line) in lines.iter().enumerate().take(64) {
        let len = line.encode_utf16().count() as u32;
        for c in [0, 1, 2, 3, 5, 8, len.saturating_sub(1), len, len + 1, len + 9, u32::MAX] {
            out.push(Position::new(i as u32, c));
        }
    }
    for l in [lines.len() as u32, lines.len() as u32 + 3, u32::MAX] {
        out.push(Position::new(l, 0));
        out.push(Position::new(l, 4));
    }
    out
}

fn ordered(r: &Range) -> bool {
    (r.start.line, r.start.character) <= (r.end.line, r.end.character)
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, rest)) = data.split_first() else { return };
    let (kind, name) = match pick % 4 {
        0 => (DocKind::YamlMission, "fuzz.yaml"),
        1 => (DocKind::PlainMission, "fuzz.mission"),
        2 => (DocKind::Map, "map.yaml"),
        _ => (DocKind::GeoJson, "fuzz.geojson"),
    };
    let text = String::from_utf8_lossy(rest).into_owned();
    let mut guard = ANALYZER.lock().unwrap_or_else(|e| e.into_inner());
    let analyzer = guard.get_or_insert_with(|| {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
        Analyzer::new(Settings {
            roots: vec![root.canonicalize().unwrap_or(root)],
            ..Settings::default()
        })
    });
    let uri = Uri::from_str(&format!("file:///tmp/guidec-fuzz-lsp/{name}")).expect("uri");
    let a = analyzer.analyze(&uri, &text, kind);
    for d in a.lsp_diagnostics() {
        assert!(ordered(&d.range), "{d:?}");
    }
    for p in a.publish(Some(1)) {
        for d in &p.diagnostics {
            assert!(ordered(&d.range), "{d:?}");
        }
    }
    let maps = vec!["lake".to_string()];
    let ps = positions(&a.text);
    let mut offsets = Vec::with_capacity(ps.len());
    for &pos in &ps {
        let off = a.offset(pos);
        assert!(off <= a.text.len() && a.text.is_char_boundary(off), "{pos:?} -> {off}");
        offsets.push(off);
        let _ = features::hover(&a, off);
        for l in features::definition(&a, off) {
            assert!(ordered(&l.range), "{l:?}");
        }
        let _ = features::completion(&a, off, &maps);
    }
    for w in offsets.windows(2).step_by(3) {
        let (s, e) = (w[0].min(w[1]), w[0].max(w[1]));
        let _ = features::code_actions(&a, s, e);
    }
    // Incremental edits at the same positions, on the raw text.
    let mut edited = text.clone();
    for (k, w) in ps.windows(2).step_by(5).take(24).enumerate() {
        let insert = ["", "é", "𝄞", "\n", "go to ", "\r\n"][k % 6];
        apply_change(
            &mut edited,
            TextDocumentContentChangeEvent {
                range: Some(Range::new(w[0], w[1])),
                range_length: None,
                text: insert.to_string(),
            },
        );
        let index = LineIndex::new(&edited);
        let off = position_offset(&edited, &index, w[1]);
        assert!(off <= edited.len() && edited.is_char_boundary(off));
    }
});
