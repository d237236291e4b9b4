//! The language features on an analysed document: hover (what a landmark
//! or region resolved to), go-to-definition (a landmark's entry in the map
//! file), completion (verbs, the map's names and aliases, region phrases,
//! YAML keys, map and policy names) and quick fixes ("did you mean").
//!
//! Every function takes an [`Analysis`] of the document's current text and
//! byte offsets; positions are converted by the caller through
//! [`Analysis::offset`] and back through [`Analysis::range`].

use super::analysis::{Analysis, DocKind, span_range};
use super::uri;
use crate::map::{Feature, FeatureKind, Map};
use crate::mission::POLICIES;
use crate::mission::resolve::Reference;
use crate::mission::syntax::VERBS;
use crate::source::{LineIndex, Span};
use lsp_types::{
    CodeAction, CodeActionKind, CodeActionOrCommand, CompletionItem, CompletionItemKind, CompletionTextEdit, Hover,
    HoverContents, Location, MarkupContent, MarkupKind, TextEdit, WorkspaceEdit,
};
use std::collections::HashMap;

/// The keys of a YAML mission (the schema of `mission::document`).
const KEYS: &[(&str, &str)] = &[
    ("mission", "the mission's name"),
    ("map", "a map folder under maps/, or a path"),
    ("task", "what the boat should do, in the mission language"),
    ("constraints", "a list of constraints in the mission language"),
    ("localization", "gps_cost, max_fixes, no_gps_in"),
    ("policy", "a method of Table I or a model folder"),
];
const LOCALIZATION_KEYS: &[(&str, &str)] = &[
    ("gps_cost", "reward units per exact fix"),
    ("max_fixes", "the most exact fixes the run may take"),
    ("no_gps_in", "regions where no fix may be taken"),
];

/// Region phrases every map has (the resolver derives them from the water).
const REGIONS: &[&str] = &[
    "north half",
    "south half",
    "east half",
    "west half",
    "top-left quadrant",
    "top-right quadrant",
    "bottom-left quadrant",
    "bottom-right quadrant",
    "perimeter",
    "shoreline",
    "area around ",
];

/// The innermost reference whose span contains `offset`.
pub fn reference_at(a: &Analysis, offset: usize) -> Option<&Reference> {
    a.references
        .iter()
        .filter(|r| r.span.contains(offset))
        .min_by_key(|r| r.span.len())
}

fn feature<'m>(map: &'m Map, name: &str) -> Option<&'m Feature> {
    map.features.iter().find(|f| f.name == name)
}

/// 1-based line of a byte offset in the map file, for display.
/// The 1-based line of `f`'s name in the file that defines it.
fn map_line(source: &crate::source::SourceFile, span: Span) -> u32 {
    let index = LineIndex::new(&source.text);
    index.position(&source.text, span.start).line + 1
}

/// Hover: what the landmark or region under the cursor resolved to, its
/// features, and the map file that defines them.
pub fn hover(a: &Analysis, offset: usize) -> Option<Hover> {
    let r = reference_at(a, offset)?;
    let written = a.text.get(r.span.start..r.span.end).unwrap_or("").trim();
    let mut md = format!("`{}` → {}", written.replace('`', "'"), r.description);
    if let Some(map) = &a.map {
        for name in &r.features {
            if let Some(f) = feature(map, name) {
                md.push_str(&format!("\n\n- **{}** ({})", f.name, f.kind.as_str()));
                if !f.aliases.is_empty() {
                    md.push_str(&format!(", also: {}", f.aliases.join(", ")));
                }
                let source = map.source_of(f);
                md.push_str(&format!(" — `{}` line {}", source.path, map_line(source, f.span)));
            }
        }
        md.push_str(&format!("\n\nmap `{}`: `{}`", map.name, map.source.path));
    }
    Some(Hover {
        contents: HoverContents::Markup(MarkupContent {
            kind: MarkupKind::Markdown,
            value: md,
        }),
        range: Some(a.range(r.span)),
    })
}

/// Go-to-definition: the entries of the features the reference under the
/// cursor names (several for a group like "the fountains"), in the map
/// file or in the GeoJSON file that defines them.
pub fn definition(a: &Analysis, offset: usize) -> Vec<Location> {
    let (Some(r), Some(map)) = (reference_at(a, offset), &a.map) else {
        return Vec::new();
    };
    r.features
        .iter()
        .filter_map(|n| feature(map, n))
        .filter_map(|f| {
            let source = map.source_of(f);
            let uri = uri::from_path(std::path::Path::new(&source.path)).map(|u| super::analysis::canonical_uri(&u))?;
            let index = LineIndex::new(&source.text);
            Some(Location {
                uri,
                range: span_range(&source.text, &index, f.span),
            })
        })
        .collect()
}

/// Where the completion is asked for, as far as it matters for what to
/// offer.
#[derive(Debug, PartialEq)]
enum Context {
    TopKey,
    LocalizationKey,
    MapName,
    Policy,
    Language { verbs_first: bool },
}

/// `before` is the text before the cursor's line, `line_prefix` the line up
/// to the cursor.
fn context(kind: DocKind, before: &str, line_prefix: &str) -> Context {
    let trimmed = line_prefix.trim_start();
    let value_of = |key: &str| trimmed.strip_prefix(key).and_then(|r| r.strip_prefix(':')).is_some();
    if kind == DocKind::PlainMission && before.is_empty() && value_of("map") {
        return Context::MapName;
    }
    if kind == DocKind::YamlMission {
        if value_of("map") {
            return Context::MapName;
        }
        if value_of("policy") {
            return Context::Policy;
        }
        let is_key = !trimmed.contains(':') && !trimmed.starts_with('-') && !trimmed.starts_with('#');
        if is_key && trimmed.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            let indent = line_prefix.len() - trimmed.len();
            if indent == 0 {
                return Context::TopKey;
            }
            // An indented line is a key of `localization:` when that is the
            // line it is nested under; otherwise it continues a value (the
            // lines of a `task: >` block).
            let parent = before
                .lines()
                .rev()
                .filter(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
                .find(|l| l.len() - l.trim_start().len() < indent);
            if parent.is_some_and(|l| l.trim_end() == "localization:") {
                return Context::LocalizationKey;
            }
        }
    }
    // At the start of a clause, verbs; after a verb, places.
    let before = line_prefix.trim_end_matches(|c: char| c.is_alphanumeric() || c == '-' || c == '_' || c == '\'');
    let t = before.trim_end().to_lowercase();
    let verbs_first = t.is_empty()
        || t.ends_with(['.', ',', ':', '-', '>', '|', '[', '"', '\''])
        || ["then", "and", "finally", "next", "lastly", "first"]
            .iter()
            .any(|w| t.ends_with(w));
    Context::Language { verbs_first }
}

/// Byte index in `prefix` where an item replacing the typed text starts:
/// the longest tail of `prefix`, starting at a word boundary, that the
/// label extends (case-insensitively); else the start of the current word.
fn replace_start(prefix: &str, label: &str) -> usize {
    let label = label.to_lowercase();
    let is_word = |c: char| c.is_alphanumeric() || matches!(c, '-' | '_' | '\'');
    let word_start = prefix
        .char_indices()
        .rev()
        .take_while(|&(_, c)| is_word(c))
        .last()
        .map_or(prefix.len(), |(i, _)| i);
    // Earliest boundary first: the longest typed tail wins.
    for (i, _) in prefix.char_indices() {
        if i > word_start {
            break;
        }
        if prefix.len() - i > label.len() + 8 {
            continue;
        }
        let boundary = !prefix[..i].chars().next_back().is_some_and(is_word);
        if boundary && label.starts_with(&prefix[i..].to_lowercase()) {
            return i;
        }
    }
    word_start
}

/// Where a completion item goes: the document, the start of the cursor's
/// line and the cursor.
struct Cursor<'a> {
    a: &'a Analysis,
    line_start: usize,
    offset: usize,
}

impl Cursor<'_> {
    /// An item whose text edit replaces what was typed of `label`.
    fn item(&self, label: &str, kind: CompletionItemKind, detail: String, sort: u8, insert: &str) -> CompletionItem {
        let prefix = self.a.text.get(self.line_start..self.offset).unwrap_or("");
        let start = self.line_start + replace_start(prefix, label);
        CompletionItem {
            label: label.to_string(),
            kind: Some(kind),
            detail: Some(detail),
            sort_text: Some(format!("{sort}{label}")),
            filter_text: Some(label.to_string()),
            text_edit: Some(CompletionTextEdit::Edit(TextEdit {
                range: self.a.range(Span::new(start, self.offset)),
                new_text: insert.to_string(),
            })),
            ..CompletionItem::default()
        }
    }
}

/// Completion at `offset`. `maps` are the map names for `map:`.
pub fn completion(a: &Analysis, offset: usize, maps: &[String]) -> Vec<CompletionItem> {
    if !a.kind.is_mission() {
        return Vec::new();
    }
    let offset = Span::point(offset).clamp_to(&a.text).start;
    let pos = a.index.position(&a.text, offset);
    let line_start = a.index.offset_utf16(&a.text, pos.line, 0);
    let prefix = a.text.get(line_start..offset).unwrap_or("");
    let mut out = Vec::new();
    let cursor = Cursor { a, line_start, offset };
    let mk = |label: &str, kind, detail: String, sort, insert: &str| cursor.item(label, kind, detail, sort, insert);
    match context(a.kind, a.text.get(..line_start).unwrap_or(""), prefix) {
        Context::TopKey => {
            for (k, d) in KEYS {
                out.push(mk(k, CompletionItemKind::PROPERTY, d.to_string(), 0, &format!("{k}: ")));
            }
        }
        Context::LocalizationKey => {
            for (k, d) in LOCALIZATION_KEYS {
                out.push(mk(k, CompletionItemKind::PROPERTY, d.to_string(), 0, &format!("{k}: ")));
            }
        }
        Context::MapName => {
            for m in maps {
                out.push(mk(m, CompletionItemKind::MODULE, "map".to_string(), 0, m));
            }
        }
        Context::Policy => {
            for p in POLICIES {
                out.push(mk(p, CompletionItemKind::ENUM_MEMBER, "policy".to_string(), 0, p));
            }
        }
        Context::Language { verbs_first } => {
            let (verb_rank, place_rank) = if verbs_first { (0, 1) } else { (1, 0) };
            for v in VERBS {
                out.push(mk(
                    v,
                    CompletionItemKind::KEYWORD,
                    "mission language".to_string(),
                    verb_rank,
                    v,
                ));
            }
            if let Some(map) = &a.map {
                let mut seen: Vec<String> = Vec::new();
                for f in &map.features {
                    let detail = format!("{} on map `{}`", f.kind.as_str(), map.name);
                    if !seen.contains(&f.name) {
                        out.push(mk(&f.name, CompletionItemKind::CONSTANT, detail, place_rank, &f.name));
                        seen.push(f.name.clone());
                    }
                    for al in &f.aliases {
                        if !seen.contains(al) {
                            out.push(mk(
                                al,
                                CompletionItemKind::CONSTANT,
                                format!("{} (alias of {})", f.kind.as_str(), f.name),
                                place_rank,
                                al,
                            ));
                            seen.push(al.clone());
                        }
                    }
                }
                for kind in FeatureKind::ALL {
                    let n = map.features.iter().filter(|f| f.kind == kind).count();
                    if n > 1 {
                        let plural = format!("{}s", kind.as_str());
                        out.push(mk(
                            &plural,
                            CompletionItemKind::CONSTANT,
                            format!("all {n} {plural}"),
                            place_rank,
                            &plural,
                        ));
                    }
                }
            }
            for r in REGIONS {
                let label = r.trim_end();
                out.push(mk(
                    label,
                    CompletionItemKind::ENUM_MEMBER,
                    "region".to_string(),
                    place_rank,
                    r,
                ));
            }
        }
    }
    out
}

/// Quick fixes: replace the span of a diagnostic that has "did you mean"
/// candidates with each candidate (keeping a leading `the ` and quotes).
pub fn code_actions(a: &Analysis, start: usize, end: usize) -> Vec<CodeActionOrCommand> {
    let mut out = Vec::new();
    for d in &a.diagnostics {
        let span = d.primary_span().clamp_to(&a.text);
        if d.suggestions.is_empty() || span.start > end || start > span.end {
            continue;
        }
        let written = a.text.get(span.start..span.end).unwrap_or("");
        let lsp_diag = super::analysis::to_lsp(&a.uri, &a.text, &a.index, d);
        for (i, s) in d.suggestions.iter().enumerate() {
            let new_text = replacement(written, s);
            let edit = TextEdit {
                range: a.range(span),
                new_text: new_text.clone(),
            };
            out.push(CodeActionOrCommand::CodeAction(CodeAction {
                title: format!("Replace with `{new_text}`"),
                kind: Some(CodeActionKind::QUICKFIX),
                diagnostics: Some(vec![lsp_diag.clone()]),
                edit: Some(WorkspaceEdit {
                    changes: Some(HashMap::from([(a.uri.clone(), vec![edit])])),
                    ..WorkspaceEdit::default()
                }),
                is_preferred: Some(i == 0),
                ..CodeAction::default()
            }));
        }
    }
    out
}

fn replacement(written: &str, suggestion: &str) -> String {
    for q in ['"', '\''] {
        if written.len() >= 2 && written.starts_with(q) && written.ends_with(q) {
            return format!("{q}{}{q}", replacement(&written[1..written.len() - 1], suggestion));
        }
    }
    let lower = written.to_lowercase();
    if lower.starts_with("the ")
        && !suggestion.to_lowercase().starts_with("the ")
        && let Some(article) = written.get(..4)
    {
        return format!("{article}{suggestion}");
    }
    suggestion.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replacement_starts_where_the_typed_label_starts() {
        assert_eq!(replace_start("go to the central fo", "central fountain"), 10);
        assert_eq!(replace_start("go to the cen", "central fountain"), 10);
        assert_eq!(replace_start("go to the ", "central fountain"), 10);
        assert_eq!(replace_start("go ar", "go around"), 0);
        assert_eq!(replace_start("task: Go ar", "go around"), 6);
        assert_eq!(replace_start("visit xyz", "dock"), 6);
        assert_eq!(replace_start("", "dock"), 0);
        assert_eq!(replace_start("Gö tö 🚤 do", "dock"), "Gö tö 🚤 ".len());
    }

    #[test]
    fn contexts_follow_the_yaml_structure() {
        let yaml = |before, prefix| context(DocKind::YamlMission, before, prefix);
        let lang = |verbs_first| Context::Language { verbs_first };
        assert_eq!(yaml("", "ta"), Context::TopKey);
        assert_eq!(
            yaml("task: x\nlocalization:\n  gps_cost: 2\n", "  max"),
            Context::LocalizationKey
        );
        assert_eq!(yaml("task: >\n  Start at the dock\n", "  then"), lang(true));
        assert_eq!(yaml("task: >\n", "  Start"), lang(true));
        assert_eq!(yaml("mission: m\n", "map: la"), Context::MapName);
        assert_eq!(yaml("", "policy: "), Context::Policy);
        assert_eq!(yaml("", "task: "), lang(true));
        assert_eq!(yaml("", "task: go to the "), lang(false));
        assert_eq!(yaml("constraints:\n", "  - avoid the "), lang(false));
        assert_eq!(context(DocKind::PlainMission, "", "map: "), Context::MapName);
        assert_eq!(
            context(DocKind::PlainMission, "map: lake\n", "Visit the dock, then ci"),
            lang(true)
        );
    }

    #[test]
    fn replacements_keep_the_article_and_quotes() {
        assert_eq!(
            replacement("the centrl fountain", "central fountain"),
            "the central fountain"
        );
        assert_eq!(replacement("The fountain", "left fountain"), "The left fountain");
        assert_eq!(replacement("\"lakee\"", "lake"), "\"lake\"");
        assert_eq!(replacement("constriants", "constraints"), "constraints");
    }
}
