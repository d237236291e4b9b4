//! A spanned YAML tree on top of `serde-saphyr`, shared by the mission and
//! map front ends. The document is first read into a generic [`YNode`] tree
//! (every node with its byte span), under a strict input budget, and only
//! then checked against a schema by hand, so that every unknown key, missing
//! field and wrong type becomes its own diagnostic instead of aborting at
//! the first one.

use crate::diagnostic::{Code, Diagnostic};
use crate::source::Span;
use serde::Deserialize;
use serde::de::{Deserializer, MapAccess, SeqAccess, Visitor};
use std::fmt;

/// A YAML value.
#[derive(Clone, Debug, PartialEq)]
pub enum Node {
    Null,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Seq(Vec<YNode>),
    Map(Vec<(YNode, YNode)>),
}

/// A YAML value with the byte span of its text in the file.
#[derive(Clone, Debug, PartialEq)]
pub struct YNode {
    pub node: Node,
    pub span: Span,
}

impl Node {
    /// The YAML type in words, for messages.
    pub fn kind(&self) -> &'static str {
        match self {
            Node::Null => "null",
            Node::Bool(_) => "a boolean",
            Node::Int(_) => "an integer",
            Node::Float(_) => "a number",
            Node::Str(_) => "text",
            Node::Seq(_) => "a list",
            Node::Map(_) => "a mapping",
        }
    }
}

struct NodeVisitor;

impl<'de> Visitor<'de> for NodeVisitor {
    type Value = Node;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any YAML value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Node, E> {
        Ok(Node::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Node, E> {
        Ok(Node::Int(v))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Node, E> {
        Ok(i64::try_from(v).map(Node::Int).unwrap_or(Node::Float(v as f64)))
    }
    fn visit_i128<E>(self, v: i128) -> Result<Node, E> {
        Ok(i64::try_from(v).map(Node::Int).unwrap_or(Node::Float(v as f64)))
    }
    fn visit_u128<E>(self, v: u128) -> Result<Node, E> {
        Ok(i64::try_from(v).map(Node::Int).unwrap_or(Node::Float(v as f64)))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Node, E> {
        Ok(Node::Float(v))
    }
    fn visit_str<E>(self, v: &str) -> Result<Node, E> {
        Ok(Node::Str(v.to_string()))
    }
    fn visit_string<E>(self, v: String) -> Result<Node, E> {
        Ok(Node::Str(v))
    }
    fn visit_bytes<E>(self, v: &[u8]) -> Result<Node, E> {
        Ok(Node::Str(String::from_utf8_lossy(v).into_owned()))
    }
    fn visit_none<E>(self) -> Result<Node, E> {
        Ok(Node::Null)
    }
    fn visit_unit<E>(self) -> Result<Node, E> {
        Ok(Node::Null)
    }
    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Node, D::Error> {
        d.deserialize_any(NodeVisitor)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Node, A::Error> {
        let mut items = Vec::new();
        while let Some(item) = seq.next_element::<YNode>()? {
            items.push(item);
        }
        Ok(Node::Seq(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Node, A::Error> {
        let mut entries = Vec::new();
        while let Some(k) = map.next_key::<YNode>()? {
            let v = map.next_value::<YNode>()?;
            entries.push((k, v));
        }
        Ok(Node::Map(entries))
    }
}

impl<'de> Deserialize<'de> for Node {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(NodeVisitor)
    }
}

impl<'de> Deserialize<'de> for YNode {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = serde_saphyr::Spanned::<Node>::deserialize(d)?;
        Ok(YNode {
            node: s.value,
            span: span_of(&s.referenced),
        })
    }
}

fn span_of(loc: &serde_saphyr::Location) -> Span {
    let sp = loc.span();
    match (sp.byte_offset(), sp.byte_len()) {
        (Some(o), Some(l)) => Span::new(o as usize, (o + l) as usize),
        (Some(o), None) => Span::point(o as usize),
        _ => Span::default(),
    }
}

/// The parser's safety budget: generous for real missions and maps, tight
/// enough that alias bombs and deep nesting fail fast in bounded memory.
fn options() -> serde_saphyr::Options {
    let mut budget = serde_saphyr::Budget::default();
    budget.max_depth = 32;
    budget.max_events = 200_000;
    budget.max_aliases = 1_000;
    budget.max_anchors = 1_000;
    budget.max_nodes = 100_000;
    budget.max_recorded_anchor_events = 10_000;
    budget.max_recorded_anchor_bytes = 1 << 20;
    budget.max_total_scalar_bytes = 4 << 20;
    budget.max_documents = 1;
    let mut opts = serde_saphyr::Options::default();
    opts.budget = Some(budget);
    opts.alias_limits.max_total_replayed_events = 10_000;
    opts.alias_limits.max_alias_expansions_per_anchor = 100;
    opts
}

/// Parses `text` into a spanned tree. A syntax error becomes a `yaml`
/// diagnostic, a budget breach a `yaml-budget` diagnostic, both at the
/// parser's position; `code` lets the map loader use its own code for
/// syntax errors.
pub fn parse(text: &str, syntax_code: Code) -> Result<YNode, Diagnostic> {
    let result = std::panic::catch_unwind(|| serde_saphyr::from_str_with_options::<Option<YNode>>(text, options()));
    match result {
        Ok(Ok(Some(mut node))) => {
            widen_flow(&mut node, text);
            Ok(node)
        }
        Ok(Ok(None)) => Ok(YNode {
            node: Node::Null,
            span: Span::new(0, text.len()),
        }),
        Ok(Err(e)) => Err(error_diagnostic(&e, text, syntax_code)),
        Err(_) => Err(Diagnostic::new(
            syntax_code,
            Span::point(0),
            "the YAML parser failed on this file",
        )),
    }
}

/// The parser gives a collection the span of its first character only; a
/// flow collection (`[1, 2]`, `{ a: 1 }`) is widened to its closing
/// bracket, so a diagnostic on it underlines all of it. Block collections
/// keep their one-character span: the whole of one can run over many lines.
fn widen_flow(node: &mut YNode, text: &str) {
    let last_end = match &mut node.node {
        Node::Seq(items) => items.iter_mut().fold(None, |end, item| {
            widen_flow(item, text);
            Some(end.map_or(item.span.end, |e: usize| e.max(item.span.end)))
        }),
        Node::Map(entries) => entries.iter_mut().fold(None, |end, (k, v)| {
            widen_flow(k, text);
            widen_flow(v, text);
            Some(end.map_or(v.span.end.max(k.span.end), |e: usize| e.max(k.span.end).max(v.span.end)))
        }),
        _ => return,
    };
    let close = match text.as_bytes().get(node.span.start) {
        Some(b'[') => b']',
        Some(b'{') => b'}',
        _ => return,
    };
    let from = last_end.unwrap_or(node.span.start + 1).max(node.span.end);
    let Some(rest) = text.get(from..) else { return };
    let skipped = rest.len() - rest.trim_start_matches([' ', '\t', '\r', '\n', ',']).len();
    if rest.as_bytes().get(skipped) == Some(&close) {
        node.span = Span::new(node.span.start, from + skipped + 1);
    }
}

fn error_diagnostic(e: &serde_saphyr::Error, text: &str, syntax_code: Code) -> Diagnostic {
    let span = e
        .location()
        .map(|l| {
            let s = span_of(&l);
            if s == Span::default() && (l.line() > 1 || l.column() > 1) {
                offset_of_line_col(text, l.line() as usize, l.column() as usize)
            } else {
                s
            }
        })
        .unwrap_or_default()
        .clamp_to(text);
    let raw = e.without_snippet().to_string();
    let mut first = raw.lines().next().unwrap_or("invalid YAML").trim().to_string();
    // The label shows the position; drop the parser's own "at line …".
    if let Some(i) = first.find(" at line ") {
        first.truncate(i);
    }
    let budget = matches!(e, serde_saphyr::Error::Budget { .. })
        || first.to_lowercase().contains("budget")
        || first.to_lowercase().contains("alias");
    if budget {
        let what = budget_words(&raw).unwrap_or("the document exceeds the parser's limits");
        Diagnostic::new(Code::YamlBudget, span, format!("YAML input limit exceeded: {what}"))
            .label("expansion stops here")
            .help("write the document without alias chains or deep nesting")
    } else {
        Diagnostic::new(syntax_code, span, format!("invalid YAML: {first}"))
            .label("here")
            .help("fix the YAML syntax at this position")
    }
}

/// The budget breach in words (the parser's own text names internal types).
fn budget_words(raw: &str) -> Option<&'static str> {
    let rest = &raw[raw.find("breached: ")? + "breached: ".len()..];
    let variant = rest.split([' ', '{', '(']).next().unwrap_or("");
    Some(match variant {
        "Events" => "too many YAML events",
        "Aliases" => "too many aliases (`*name`)",
        "Anchors" => "too many anchors (`&name`)",
        "Depth" => "nesting is too deep (more than 32 levels)",
        "Documents" => "more than one YAML document",
        "Nodes" => "too many YAML nodes",
        "ScalarBytes" => "too much text in scalars",
        "RecordedAnchorEvents" | "RecordedAnchorBytes" => "anchored content is too large to replay",
        _ if variant.contains("Alias") || variant.contains("Replay") => "aliases expand too far (an alias bomb)",
        _ => "the document exceeds the parser's limits",
    })
}

fn offset_of_line_col(text: &str, line: usize, col: usize) -> Span {
    let mut off = 0;
    for (i, l) in text.split_inclusive('\n').enumerate() {
        if i + 1 == line {
            let c = l
                .char_indices()
                .nth(col.saturating_sub(1))
                .map(|(b, _)| b)
                .unwrap_or(l.len());
            return Span::point(off + c);
        }
        off += l.len();
    }
    Span::point(text.len())
}

/// Helpers for hand-written schema checks.
impl YNode {
    pub fn as_str(&self) -> Option<&str> {
        match &self.node {
            Node::Str(s) => Some(s),
            _ => None,
        }
    }

    /// A number (integer or float).
    pub fn as_f64(&self) -> Option<f64> {
        match self.node {
            Node::Int(i) => Some(i as f64),
            Node::Float(f) => Some(f),
            _ => None,
        }
    }

    pub fn entries(&self) -> Option<&[(YNode, YNode)]> {
        match &self.node {
            Node::Map(m) => Some(m),
            _ => None,
        }
    }

    pub fn items(&self) -> Option<&[YNode]> {
        match &self.node {
            Node::Seq(s) => Some(s),
            _ => None,
        }
    }

    /// The value of key `key` in a mapping.
    pub fn get(&self, key: &str) -> Option<&YNode> {
        self.entries()?
            .iter()
            .find(|(k, _)| k.as_str() == Some(key))
            .map(|(_, v)| v)
    }

    /// A `type-mismatch`-style diagnostic saying what was expected here.
    pub fn expected(&self, code: Code, what: &str, key: &str) -> Diagnostic {
        Diagnostic::new(
            code,
            self.span,
            format!("`{key}` must be {what}, found {}", self.node.kind()),
        )
        .label(format!("expected {what}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_point_at_values() {
        let text = "a: hello\nb: [1, 2.5]\nc: {d: true}\n";
        let n = parse(text, Code::Yaml).unwrap();
        let a = n.get("a").unwrap();
        assert_eq!(&text[a.span.start..a.span.end], "hello");
        let b = n.get("b").unwrap().items().unwrap();
        assert_eq!(&text[b[1].span.start..b[1].span.end], "2.5");
        assert_eq!(n.get("c").unwrap().get("d").unwrap().node, Node::Bool(true));
    }

    #[test]
    fn flow_collections_span_to_their_closing_bracket() {
        let text = "a: [[0, 0], [ 10 , 10 ] ]\nb: { c: [1, 2], d: x }\ne: []\nf:\n  - 1\n  - [2,\n     3]\n";
        let n = parse(text, Code::Yaml).unwrap();
        let at = |s: Span| &text[s.start..s.end];
        let a = n.get("a").unwrap();
        assert_eq!(at(a.span), "[[0, 0], [ 10 , 10 ] ]");
        assert_eq!(at(a.items().unwrap()[1].span), "[ 10 , 10 ]");
        assert_eq!(at(n.get("b").unwrap().span), "{ c: [1, 2], d: x }");
        assert_eq!(at(n.get("b").unwrap().get("c").unwrap().span), "[1, 2]");
        assert_eq!(at(n.get("e").unwrap().span), "[]");
        // a block list keeps the one character the parser gives it; a flow
        // list inside it still reaches its bracket, across lines
        let f = n.get("f").unwrap();
        assert!(f.span.end - f.span.start <= 1, "{:?}", at(f.span));
        assert_eq!(at(f.items().unwrap()[1].span), "[2,\n     3]");
    }

    #[test]
    fn alias_bomb_is_a_budget_error() {
        let mut text = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n");
        for i in 1..12 {
            let p = i - 1;
            text.push_str(&format!(
                "a{i}: &a{i} [*a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}, *a{p}]\n"
            ));
        }
        let d = parse(&text, Code::Yaml).unwrap_err();
        assert_eq!(d.code, Code::YamlBudget, "{d:?}");
    }

    #[test]
    fn deep_nesting_is_refused() {
        let text = format!("{}{}", "[".repeat(10_000), "]".repeat(10_000));
        let d = parse(&text, Code::Yaml).unwrap_err();
        assert!(matches!(d.code, Code::YamlBudget | Code::Yaml));
    }
}
