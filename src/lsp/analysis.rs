//! Analysis of one open document: the front end's [`check_source`] (or the
//! map loader, for a map file or a map's GeoJSON file) run on the editor's
//! text, and the conversion
//! of its diagnostics to LSP diagnostics. This is what the server runs after
//! every change, and what `benches/lsp.rs` measures.
//!
//! LSP diagnostics carry the same code (`code`), severity and message as
//! `guidec check`; the help line is the message's last line (`help: …`),
//! and every label with a text becomes `relatedInformation` pointing into
//! the same document. Byte spans become UTF-16 ranges through
//! [`LineIndex`] only ([`span_range`]).
//!
//! Maps are read through the [`Overlay`] of the open map and GeoJSON
//! buffers, so a mission is checked against the map as the editor shows
//! it, unsaved edits included.

use super::uri;
use crate::diagnostic::render::FileReport;
use crate::diagnostic::{Diagnostic, Severity};
use crate::map::{Map, MapError, Overlay};
use crate::mission::resolve::Reference;
use crate::mission::{self, CheckOptions, MapCache};
use crate::source::{LineIndex, Span};
use lsp_types::{
    DiagnosticRelatedInformation, DiagnosticSeverity, Location, NumberOrString, Position, PublishDiagnosticsParams,
    Range, Uri,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What an open document is to the server.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DocKind {
    /// A YAML mission (`.yaml`, `.yml`).
    YamlMission,
    /// A bare `.mission` file.
    PlainMission,
    /// A map file (`map.yaml`, or a file some open mission uses as its map).
    Map,
    /// A map's GeoJSON file (`.geojson`, or a `.json` file a map names):
    /// checked through the map that names it.
    GeoJson,
    /// Anything else: no diagnostics, no features.
    Other,
}

impl DocKind {
    /// Decides from the URI's file name, the client's language id, and the
    /// map files the open missions use.
    pub fn of(uri: &Uri, language_id: &str, known_maps: &[PathBuf]) -> DocKind {
        let name = uri::file_name(uri).to_ascii_lowercase();
        if let Some(p) = uri::to_path(uri) {
            let canon = p.canonicalize().unwrap_or(p);
            if known_maps.contains(&canon) {
                return DocKind::Map;
            }
        }
        if name == "map.yaml" || name == "map.yml" {
            DocKind::Map
        } else if name.ends_with(".geojson") {
            DocKind::GeoJson
        } else if name.ends_with(".yaml") || name.ends_with(".yml") {
            DocKind::YamlMission
        } else if name.ends_with(".mission") || language_id == "mission" || language_id == "guidec-mission" {
            DocKind::PlainMission
        } else {
            DocKind::Other
        }
    }

    pub fn is_mission(self) -> bool {
        matches!(self, DocKind::YamlMission | DocKind::PlainMission)
    }

    /// Whether the document's text is part of a map (maps are read through
    /// the overlay of these documents).
    pub fn is_map_part(self) -> bool {
        matches!(self, DocKind::Map | DocKind::GeoJson)
    }
}

/// Diagnostics the analysis of a document found on another file (a broken
/// map).
#[derive(Clone, Debug)]
pub struct Related {
    pub uri: Uri,
    pub report: FileReport,
    pub index: LineIndex,
}

/// The result of analysing one version of a document.
#[derive(Clone, Debug)]
pub struct Analysis {
    pub uri: Uri,
    pub kind: DocKind,
    /// The text that was analysed (spans point into it).
    pub text: String,
    pub index: LineIndex,
    pub diagnostics: Vec<Diagnostic>,
    pub related: Vec<Related>,
    /// Places in the text and what they resolved to.
    pub references: Vec<Reference>,
    /// The mission's map (or the map itself, for a valid map file).
    pub map: Option<Arc<Map>>,
}

impl Analysis {
    /// The LSP diagnostics of the document itself.
    pub fn lsp_diagnostics(&self) -> Vec<lsp_types::Diagnostic> {
        self.diagnostics
            .iter()
            .map(|d| to_lsp(&self.uri, &self.text, &self.index, d))
            .collect()
    }

    /// `textDocument/publishDiagnostics` parameters: the document's own,
    /// then those of related files (each once).
    pub fn publish(&self, version: Option<i32>) -> Vec<PublishDiagnosticsParams> {
        let mut out = vec![PublishDiagnosticsParams {
            uri: self.uri.clone(),
            diagnostics: self.lsp_diagnostics(),
            version,
        }];
        for r in &self.related {
            if out.iter().any(|p| p.uri == r.uri) {
                continue;
            }
            let diagnostics = r
                .report
                .diagnostics
                .iter()
                .map(|d| to_lsp(&r.uri, &r.report.text, &r.index, d))
                .collect();
            out.push(PublishDiagnosticsParams {
                uri: r.uri.clone(),
                diagnostics,
                version: None,
            });
        }
        out
    }

    /// The byte offset of an LSP position in the analysed text.
    pub fn offset(&self, pos: Position) -> usize {
        position_offset(&self.text, &self.index, pos)
    }

    /// The LSP range of a byte span of the analysed text.
    pub fn range(&self, span: Span) -> Range {
        span_range(&self.text, &self.index, span)
    }
}

/// Settings that decide where maps are found, from `initialize`.
#[derive(Clone, Debug, Default)]
pub struct Settings {
    /// Workspace folders (their `maps/` folders are searched).
    pub roots: Vec<PathBuf>,
    /// `initializationOptions.maps`: more folders to search, first.
    pub map_search: Vec<PathBuf>,
    /// `initializationOptions.map`: the map of missions that name none
    /// (like `guidec check --map`).
    pub map_override: Option<String>,
}

/// Runs the front end on documents; owns the map cache shared by all of
/// them.
#[derive(Default)]
pub struct Analyzer {
    pub settings: Settings,
    maps: MapCache,
}

impl Analyzer {
    pub fn new(settings: Settings) -> Self {
        Analyzer {
            settings,
            maps: MapCache::default(),
        }
    }

    /// Forgets every loaded map (after a map file changed on disk).
    pub fn reload_maps(&mut self) {
        self.maps.clear();
    }

    /// Reads maps through `overlay` (the open map and GeoJSON buffers)
    /// from now on. Returns whether it changed, and with it every map.
    pub fn set_overlay(&mut self, overlay: Overlay) -> bool {
        self.maps.set_overlay(overlay)
    }

    /// Whether some map seen so far names the file at `path` as its
    /// GeoJSON.
    pub fn is_named_geojson(&self, path: &Path) -> bool {
        !self.maps.maps_naming(path).is_empty()
    }

    /// The check options for a document in `dir`: the `maps/` folder of the
    /// nearest ancestor that has one, then the configured folders, the
    /// workspace folders' `maps/`, and `guidec check`'s default search path.
    pub fn options_for(&self, dir: Option<&Path>) -> CheckOptions {
        let mut search: Vec<PathBuf> = self.settings.map_search.clone();
        if let Some(a) = dir.and_then(|d| d.ancestors().map(|a| a.join("maps")).find(|m| m.is_dir())) {
            search.push(a);
        }
        search.extend(self.settings.roots.iter().map(|r| r.join("maps")));
        let defaults = CheckOptions::default();
        for p in defaults.map_search {
            if !search.contains(&p) {
                search.push(p);
            }
        }
        CheckOptions {
            map_override: self.settings.map_override.clone(),
            map_search: search,
            map: None,
        }
    }

    /// Analyses `text` as the document `uri` of the given kind.
    pub fn analyze(&mut self, uri: &Uri, text: &str, kind: DocKind) -> Analysis {
        let fs_path = uri::to_path(uri);
        let display = fs_path
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| uri.as_str().to_string());
        let dir = fs_path.as_deref().and_then(Path::parent);
        let mut a = Analysis {
            uri: uri.clone(),
            kind,
            text: String::new(),
            index: LineIndex::new(""),
            diagnostics: Vec::new(),
            related: Vec::new(),
            references: Vec::new(),
            map: None,
        };
        match kind {
            DocKind::Other => {
                a.text = text.to_string();
            }
            DocKind::Map => {
                a.text = text.to_string();
                let dir = dir.map(Path::to_path_buf).unwrap_or_default();
                let loaded = Map::from_text_with(display, text.to_string(), dir, self.maps.overlay());
                if let Some(p) = &fs_path {
                    self.maps.note(p, loaded.as_ref());
                }
                match loaded {
                    Ok(m) => a.map = Some(Arc::new(m)),
                    Err(crate::map::MapError::Invalid {
                        diagnostics, related, ..
                    }) => {
                        a.diagnostics = diagnostics;
                        a.push_related(related);
                    }
                    Err(e) => a.diagnostics.push(Diagnostic::new(
                        crate::diagnostic::Code::InvalidMap,
                        Span::point(0),
                        e.to_string(),
                    )),
                }
            }
            DocKind::GeoJson => {
                a.text = text.to_string();
                if let Some(p) = &fs_path {
                    a.diagnostics = self.geojson_diagnostics(p, text);
                }
            }
            DocKind::YamlMission | DocKind::PlainMission => {
                // The surface follows the path's extension; an untitled
                // buffer gets a name with the right one.
                let check_path = match (kind, mission::document::Surface::of_path(&display)) {
                    (DocKind::PlainMission, mission::document::Surface::Yaml) => format!("{display}.mission"),
                    (DocKind::YamlMission, mission::document::Surface::Plain) => format!("{display}.yaml"),
                    _ => display.clone(),
                };
                let opts = self.options_for(dir);
                let checked = mission::check_source(&check_path, text.as_bytes(), dir, &opts, &mut self.maps);
                a.text = checked.report.text;
                a.diagnostics = checked.report.diagnostics;
                a.references = checked.references;
                a.map = checked.map;
                a.push_related(checked.related);
            }
        }
        a.index = LineIndex::new(&a.text);
        a
    }
}

impl Analyzer {
    /// The problems of the GeoJSON file at `path`, whose text is `text`:
    /// those the map that names it finds, where one is found (the map file
    /// in its folder, then any map seen to name it). A GeoJSON file no map
    /// is known to name is checked on its own
    /// ([`crate::map::check_geojson_alone`]: all but the checks that need
    /// the map's names and extent).
    fn geojson_diagnostics(&mut self, path: &Path, text: &str) -> Vec<Diagnostic> {
        let canon = crate::map::canonical_or_same;
        let me = canon(path);
        let mut candidates: Vec<PathBuf> = ["map.yaml", "map.yml"]
            .iter()
            .filter_map(|n| path.parent().map(|d| d.join(n)))
            .filter(|m| m.is_file())
            .collect();
        candidates.extend(self.maps.maps_naming(path).iter().cloned());
        for m in candidates {
            match self.maps.load(&m) {
                Ok(map) if map.geojson.as_ref().is_some_and(|g| canon(Path::new(&g.path)) == me) => {
                    return Vec::new();
                }
                Err(e) => {
                    if let MapError::Invalid { related, .. } = &*e
                        && let Some(r) = related.iter().find(|r| canon(Path::new(&r.path)) == me)
                    {
                        // Read through the overlay, so the same text; a
                        // report on other text would put its spans wrong.
                        return if r.text == text {
                            r.diagnostics.clone()
                        } else {
                            Vec::new()
                        };
                    }
                }
                Ok(_) => {}
            }
        }
        crate::map::check_geojson_alone(path, text)
    }
}

impl Analysis {
    /// Files other than the document with diagnostics of their own (a map
    /// a mission names, a GeoJSON file a map names).
    fn push_related(&mut self, reports: Vec<FileReport>) {
        for report in reports {
            if let Some(u) = uri::from_path(Path::new(&report.path)).map(|u| canonical_uri(&u)) {
                let index = LineIndex::new(&report.text);
                self.related.push(Related { uri: u, report, index });
            }
        }
    }
}

/// The URI of the canonical path of a `file:` URI (so `maps/lake/map.yaml`
/// found relative to the working directory and the same file opened by
/// the editor get one URI).
pub fn canonical_uri(u: &Uri) -> Uri {
    uri::to_path(u)
        .and_then(|p| p.canonicalize().ok())
        .and_then(|p| uri::from_path(&p))
        .unwrap_or_else(|| u.clone())
}

/// The LSP range of a byte span (clamped into the text).
pub fn span_range(text: &str, index: &LineIndex, span: Span) -> Range {
    let s = span.clamp_to(text);
    let a = index.position(text, s.start);
    let b = index.position(text, s.end);
    Range {
        start: Position {
            line: a.line,
            character: a.col_utf16,
        },
        end: Position {
            line: b.line,
            character: b.col_utf16,
        },
    }
}

/// The byte offset of an LSP (UTF-16) position; out-of-range positions clamp
/// (see [`LineIndex::offset_utf16`]).
pub fn position_offset(text: &str, index: &LineIndex, pos: Position) -> usize {
    index.offset_utf16(text, pos.line, pos.character)
}

/// One front-end diagnostic as an LSP diagnostic on `uri`.
pub fn to_lsp(uri: &Uri, text: &str, index: &LineIndex, d: &Diagnostic) -> lsp_types::Diagnostic {
    let mut message = d.message.clone();
    if let Some(help) = &d.help {
        message.push_str("\nhelp: ");
        message.push_str(help);
    }
    let related: Vec<DiagnosticRelatedInformation> = d
        .labels
        .iter()
        .filter(|l| !l.message.is_empty())
        .map(|l| DiagnosticRelatedInformation {
            location: Location {
                uri: uri.clone(),
                range: span_range(text, index, l.span),
            },
            message: l.message.clone(),
        })
        .collect();
    lsp_types::Diagnostic {
        range: span_range(text, index, d.primary_span()),
        severity: Some(match d.severity {
            Severity::Error => DiagnosticSeverity::ERROR,
            Severity::Warning => DiagnosticSeverity::WARNING,
        }),
        code: Some(NumberOrString::String(d.code.as_str().to_string())),
        code_description: None,
        source: Some("guidec".to_string()),
        message,
        related_information: (!related.is_empty()).then_some(related),
        tags: None,
        data: (!d.suggestions.is_empty()).then(|| serde_json::json!({ "suggestions": d.suggestions })),
    }
}
