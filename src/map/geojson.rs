//! Features from the GeoJSON file a map names with `geojson:` (RFC 7946:
//! WGS-84 longitude, latitude), as QGIS and other GIS tools export them.
//!
//! The file is checked as strictly as the map file's own `features:` and
//! every problem is a diagnostic with a span in the GeoJSON file itself:
//! a feature needs `properties.name` and `properties.kind`; a Point becomes
//! a point, or a circle with `properties.radius_m`; a Polygon's outer ring
//! becomes a polygon. Nothing is dropped without a word: a position off the
//! Earth, a ring with holes, a radius or outflow that is not a number, an
//! alias that is not text, a name used twice (here or in the map file), a
//! ring that crosses itself or a feature off the map are each an error.
//! `null` properties count as absent, as GIS tools write a column's empty
//! cells. Other properties and members (`id`, `bbox`, `crs`, …) are ignored.
//!
//! JSON is read twice: by `serde_json`, which decides what is JSON and
//! where a syntax error is, and by the spanned YAML reader (JSON is YAML
//! 1.2), which gives every value its place in the file. If the YAML reader
//! refuses a file that is valid JSON, the checks run on `serde_json`'s
//! values and point at the start of the file.

use super::geo::{EnuFrame, LatLon};
use super::geometry::{Polygon, Shape, Vec2};
use super::{Feature, FeatureKind, MAX_MAP_BYTES, Overlay, normalize_name, reaches_map, unknown_kind};
use crate::diagnostic::render::FileReport;
use crate::diagnostic::{Code, Diagnostic};
use crate::source::{SourceFile, Span};
use crate::yaml::{self, Node, YNode};
use std::path::Path;

/// Why the GeoJSON file gave no features.
#[derive(Debug)]
pub(super) enum GeoJsonError {
    /// It could not be read (the OS's reason).
    Unreadable(String),
    /// Its problems, on its own text.
    Invalid(FileReport),
}

/// What the features are checked against.
pub(super) struct Context<'a> {
    /// The map's frame, for WGS-84 → local metres.
    pub frame: EnuFrame,
    /// Names and aliases of the map file's own features (normalised).
    pub taken: &'a [String],
    /// The map's extent (m), when the map's size is valid.
    pub extent: Option<Vec2>,
    /// Where the file is read from (an editor's buffer, or the disk).
    pub files: &'a Overlay,
}

/// Reads and checks the GeoJSON file at `path`: its features, and the
/// file as read (their spans point into it).
pub(super) fn load(path: &Path, cx: &Context) -> Result<(Vec<Feature>, SourceFile), GeoJsonError> {
    let bytes = cx
        .files
        .read(path)
        .map_err(|e| GeoJsonError::Unreadable(e.to_string()))?;
    let display = path.display().to_string();
    let report = |text: String, diagnostics: Vec<Diagnostic>| {
        GeoJsonError::Invalid(FileReport {
            path: display.clone(),
            text,
            diagnostics,
        })
    };
    if bytes.len() > MAX_MAP_BYTES {
        let d = Diagnostic::new(
            Code::InputTooLarge,
            Span::point(0),
            format!("GeoJSON file is {} bytes; the limit is {MAX_MAP_BYTES}", bytes.len()),
        );
        return Err(report(String::new(), vec![d]));
    }
    let text = match String::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let at = e.utf8_error().valid_up_to();
            let d = Diagnostic::new(
                Code::InvalidUtf8,
                Span::new(at, at + 1),
                "GeoJSON file is not valid UTF-8",
            );
            return Err(report(String::from_utf8_lossy(e.as_bytes()).into_owned(), vec![d]));
        }
    };
    let mut diags = Vec::new();
    let features = match parse(&text) {
        Ok(root) => features(&root, cx, &mut diags),
        Err(d) => {
            diags.push(d);
            Vec::new()
        }
    };
    if diags.is_empty() {
        Ok((features, SourceFile { path: display, text }))
    } else {
        Err(report(text, diags))
    }
}

/// The problems of GeoJSON `text` (the file at `path`) that need no map:
/// its JSON, its structure, every feature's name, kind and geometry, a name
/// used twice within it, a ring that crosses itself. What needs the map
/// that names the file (a clash with the map file's own names, a feature
/// off the map) is not checked. Positions are taken to metres in the
/// tangent frame at one of the file's own positions (the first
/// [`first_position`] finds), where the self-crossing test sees the rings
/// as a map of that place would.
pub fn check_alone(path: &Path, text: &str) -> Vec<Diagnostic> {
    let origin = serde_json::from_str::<serde_json::Value>(text)
        .ok()
        .and_then(|v| first_position(&v))
        .unwrap_or(LatLon { lat: 0.0, lon: 0.0 });
    let mut files = Overlay::default();
    files.insert(path, text.to_string());
    let cx = Context {
        frame: EnuFrame::new(origin),
        taken: &[],
        extent: None,
        files: &files,
    };
    match load(path, &cx) {
        Ok(_) => Vec::new(),
        Err(GeoJsonError::Invalid(r)) if r.text == text => r.diagnostics,
        // the overlay holds the text, so nothing is read from the disk
        Err(_) => Vec::new(),
    }
}

/// The first `[longitude, latitude, …]` on the Earth in a JSON value,
/// arrays in order and objects by key (`serde_json`'s map is sorted).
fn first_position(v: &serde_json::Value) -> Option<LatLon> {
    match v {
        serde_json::Value::Array(a) => {
            if let [serde_json::Value::Number(lon), serde_json::Value::Number(lat), ..] = a.as_slice()
                && let (Some(lon), Some(lat)) = (lon.as_f64(), lat.as_f64())
                && lat.abs() <= 90.0
                && lon.abs() <= 180.0
            {
                return Some(LatLon { lat, lon });
            }
            a.iter().find_map(first_position)
        }
        serde_json::Value::Object(o) => o.values().find_map(first_position),
        _ => None,
    }
}

/// The file's spanned tree: JSON syntax decided by `serde_json`, spans by
/// the YAML reader where it takes the file.
fn parse(text: &str) -> Result<YNode, Diagnostic> {
    // A byte-order mark is allowed before JSON text (RFC 8259 §8.1).
    let bom = if text.starts_with('\u{feff}') {
        '\u{feff}'.len_utf8()
    } else {
        0
    };
    let value: serde_json::Value = serde_json::from_str(&text[bom..]).map_err(|e| {
        let at = bom + offset_of(&text[bom..], e.line(), e.column());
        let msg = e.to_string();
        let msg = msg.split(" at line ").next().unwrap_or(&msg);
        Diagnostic::new(Code::InvalidMap, Span::point(at), format!("invalid JSON: {msg}"))
            .label("here")
            .help("a GeoJSON file is JSON: fix the syntax at this position")
    })?;
    match yaml::parse(text, Code::InvalidMap) {
        Ok(node) if same(&node, &value) => Ok(node),
        // JSON lets the last of two equal keys win; here that would drop
        // the first value without a word.
        Err(d) if d.message.contains("duplicate mapping key") => {
            let key = d
                .message
                .split("duplicate mapping key: ")
                .nth(1)
                .and_then(|r| r.split(", set ").next())
                .unwrap_or("")
                .to_string();
            Err(Diagnostic::new(
                Code::InvalidMap,
                d.labels.first().map(|l| l.span).unwrap_or_default(),
                format!("the key `{key}` appears twice in one object"),
            )
            .label("here")
            .help("JSON would keep the last value and drop the other: keep one"))
        }
        _ => Ok(unspanned(&value)),
    }
}

/// The byte offset of 1-based `line`, `column` (serde_json counts columns
/// in bytes, 0 at the start of a line).
fn offset_of(text: &str, line: usize, column: usize) -> usize {
    let start: usize = text
        .split_inclusive('\n')
        .take(line.saturating_sub(1))
        .map(str::len)
        .sum();
    let mut at = (start + column.saturating_sub(1)).min(text.len());
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    at
}

/// Whether the YAML reading of the file means what the JSON one does (it
/// does for every JSON text the YAML reader takes; this guards the rest).
fn same(node: &YNode, v: &serde_json::Value) -> bool {
    use serde_json::Value as J;
    match (&node.node, v) {
        (Node::Null, J::Null) => true,
        (Node::Bool(a), J::Bool(b)) => a == b,
        (Node::Int(_) | Node::Float(_), J::Number(n)) => n.as_f64() == node.as_f64(),
        (Node::Str(a), J::String(b)) => a == b,
        (Node::Seq(a), J::Array(b)) => a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same(x, y)),
        (Node::Map(a), J::Object(b)) => {
            a.len() == b.len()
                && a.iter()
                    .all(|(k, x)| k.as_str().and_then(|k| b.get(k)).is_some_and(|y| same(x, y)))
        }
        _ => false,
    }
}

/// `v` as a tree whose every span is the start of the file.
fn unspanned(v: &serde_json::Value) -> YNode {
    use serde_json::Value as J;
    let node = match v {
        J::Null => Node::Null,
        J::Bool(b) => Node::Bool(*b),
        J::Number(n) => match n.as_i64() {
            Some(i) => Node::Int(i),
            None => Node::Float(n.as_f64().unwrap_or(f64::NAN)),
        },
        J::String(s) => Node::Str(s.clone()),
        J::Array(a) => Node::Seq(a.iter().map(unspanned).collect()),
        J::Object(o) => Node::Map(
            o.iter()
                .map(|(k, x)| {
                    (
                        YNode {
                            node: Node::Str(k.clone()),
                            span: Span::point(0),
                        },
                        unspanned(x),
                    )
                })
                .collect(),
        ),
    };
    YNode {
        node,
        span: Span::point(0),
    }
}

/// The JSON type in words.
fn kind(n: &YNode) -> &'static str {
    match n.node {
        Node::Null => "null",
        Node::Bool(_) => "a boolean",
        Node::Int(_) | Node::Float(_) => "a number",
        Node::Str(_) => "a string",
        Node::Seq(_) => "an array",
        Node::Map(_) => "an object",
    }
}

fn bad(n: &YNode, msg: impl Into<String>) -> Diagnostic {
    Diagnostic::new(Code::InvalidMap, n.span, msg).label("here")
}

fn expected(n: &YNode, what: &str, whose: &str) -> Diagnostic {
    Diagnostic::new(
        Code::InvalidMap,
        n.span,
        format!("{whose} must be {what}, found {}", kind(n)),
    )
    .label(format!("expected {what}"))
}

/// A member of an object, `null` counting as absent.
fn member<'a>(obj: Option<&'a YNode>, key: &str) -> Option<&'a YNode> {
    obj?.get(key).filter(|n| n.node != Node::Null)
}

fn features(root: &YNode, cx: &Context, diags: &mut Vec<Diagnostic>) -> Vec<Feature> {
    let mut out = Vec::new();
    if root.entries().is_none() {
        diags.push(expected(root, "a GeoJSON FeatureCollection object", "the file"));
        return out;
    }
    if let Some(t) = root.get("type")
        && t.as_str() != Some("FeatureCollection")
    {
        diags.push(
            bad(t, format!("the file is {}, not a FeatureCollection", describe(t)))
                .help("the map takes a FeatureCollection: {\"type\": \"FeatureCollection\", \"features\": [...]}"),
        );
        return out;
    }
    let items = match root.get("features") {
        Some(f) => match f.items() {
            Some(items) => items,
            None => {
                diags.push(expected(f, "an array of features", "`features`"));
                return out;
            }
        },
        None => {
            diags.push(bad(root, "a FeatureCollection needs `features`").label("no `features` in this object"));
            return out;
        }
    };
    // Names and aliases: the map file's, then each feature's here in turn.
    let mut seen: Vec<(String, Option<Span>)> = cx.taken.iter().map(|k| (k.clone(), None)).collect();
    for (i, item) in items.iter().enumerate() {
        let Some(f) = feature(i, item, cx, diags) else { continue };
        let name_node = member(item.get("properties"), "name");
        let alias_nodes = member(item.get("properties"), "aliases").and_then(YNode::items);
        for (k, n) in std::iter::once(&f.name).chain(&f.aliases).enumerate() {
            let key = normalize_name(n);
            let at = if k == 0 {
                name_node
            } else {
                alias_nodes.and_then(|a| a.get(k - 1))
            }
            .map(|n| n.span)
            .unwrap_or(item.span);
            match seen.iter().find(|(s, _)| *s == key) {
                Some((_, first)) => {
                    let d = Diagnostic::new(Code::InvalidMap, at, format!("the name `{n}` is used twice")).label(
                        if k == 0 {
                            "second use".to_string()
                        } else {
                            format!("second use, as an alias of `{}`", f.name)
                        },
                    );
                    diags.push(match first {
                        Some(s) => d.secondary(*s, "first use"),
                        None => d.help("the map file's `features` already name it"),
                    });
                }
                None => seen.push((key, Some(at))),
            }
        }
        out.push(f);
    }
    out
}

/// A value in words for "the file is …, not …".
fn describe(n: &YNode) -> String {
    match n.as_str() {
        Some(s) => format!("a `{s}`"),
        None => kind(n).to_string(),
    }
}

/// Feature #`i`, checked; `None` after its diagnostics.
fn feature(i: usize, item: &YNode, cx: &Context, diags: &mut Vec<Diagnostic>) -> Option<Feature> {
    if item.entries().is_none() {
        diags.push(expected(item, "a Feature object", &format!("feature #{i}")));
        return None;
    }
    let before = diags.len();
    let props = match item.get("properties") {
        Some(p) if p.entries().is_some() => Some(p),
        Some(p) => {
            diags.push(expected(
                p,
                "an object with `name` and `kind`",
                &format!("feature #{i}'s `properties`"),
            ));
            None
        }
        None => {
            diags.push(bad(
                item,
                format!("feature #{i} needs `properties` with `name` and `kind`"),
            ));
            None
        }
    };
    let name_span = member(props, "name").map_or(item.span, |n| n.span);
    let name = match member(props, "name") {
        Some(n) => match n.as_str().map(str::trim) {
            Some(s) if !s.is_empty() => Some(s.to_string()),
            Some(_) => {
                diags.push(bad(n, format!("feature #{i}'s `name` is empty")));
                None
            }
            None => {
                diags.push(expected(n, "a string", &format!("feature #{i}'s `name`")));
                None
            }
        },
        None if props.is_some() => {
            diags.push(bad(props?, format!("feature #{i} needs a `name`")).label("no `name` here"));
            None
        }
        None => None,
    };
    let who = name
        .as_ref()
        .map_or(format!("feature #{i}"), |n| format!("feature `{n}`"));
    let kind = match member(props, "kind") {
        Some(k) => match k.as_str().and_then(FeatureKind::parse) {
            Some(kind) => Some(kind),
            None => {
                diags.push(unknown_kind(k));
                None
            }
        },
        None if props.is_some() => {
            diags.push(bad(props?, format!("{who} needs a `kind`")).label("no `kind` here"));
            None
        }
        None => None,
    };
    let aliases = match member(props, "aliases") {
        None => Vec::new(),
        Some(a) => match a.items() {
            Some(list) => list
                .iter()
                .filter_map(|x| match x.as_str() {
                    Some(s) => Some(s.to_string()),
                    None => {
                        diags.push(expected(x, "a string", &format!("an alias of {who}")));
                        None
                    }
                })
                .collect(),
            None => {
                diags.push(expected(a, "an array of strings", &format!("{who}'s `aliases`")));
                Vec::new()
            }
        },
    };
    let outflow = match member(props, "outflow") {
        None => 0.0,
        Some(o) => match o.as_f64() {
            Some(v) if (0.0..=10.0).contains(&v) => v,
            Some(_) => {
                diags.push(bad(o, format!("{who}'s `outflow` must be between 0 and 10 m/s")));
                0.0
            }
            None => {
                diags.push(expected(o, "a number (m/s)", &format!("{who}'s `outflow`")));
                0.0
            }
        },
    };
    let radius = member(props, "radius_m");
    let shape = shape(item, &who, radius, cx, diags);
    if diags.len() > before {
        return None;
    }
    let (name, kind, shape) = (name?, kind?, shape?);
    Some(Feature {
        name,
        kind,
        aliases,
        shape,
        outflow,
        berth: None,
        span: name_span,
        in_geojson: true,
    })
}

/// The feature's geometry as a shape, checked; `None` after its diagnostics.
fn shape(item: &YNode, who: &str, radius: Option<&YNode>, cx: &Context, diags: &mut Vec<Diagnostic>) -> Option<Shape> {
    let Some(geom) = member(Some(item), "geometry") else {
        diags.push(bad(item, format!("{who} has no geometry")).help("give a Point or a Polygon"));
        return None;
    };
    let Some(gtype) = geom.get("type") else {
        diags.push(bad(geom, format!("{who}'s geometry has no `type`")));
        return None;
    };
    let Some(coords) = geom.get("coordinates") else {
        diags.push(bad(geom, format!("{who}'s geometry has no `coordinates`")));
        return None;
    };
    let shape = match gtype.as_str() {
        Some("Point") => {
            let at = position(coords, who, cx, diags)?;
            match radius {
                None => Shape::Point { at },
                Some(r) => match r.as_f64() {
                    Some(v) if v > 0.0 && v.is_finite() => Shape::Circle { center: at, radius: v },
                    Some(_) => {
                        diags.push(bad(
                            r,
                            format!("{who}'s `radius_m` must be a positive number of metres"),
                        ));
                        return None;
                    }
                    None => {
                        diags.push(expected(r, "a number (m)", &format!("{who}'s `radius_m`")));
                        return None;
                    }
                },
            }
        }
        Some("Polygon") => {
            if let Some(r) = radius {
                diags.push(bad(r, format!("`radius_m` is for a Point; {who} is a Polygon")));
                return None;
            }
            let Some(rings) = coords.items() else {
                diags.push(expected(coords, "an array of rings", &format!("{who}'s coordinates")));
                return None;
            };
            let Some(outer) = rings.first() else {
                diags.push(bad(coords, format!("{who}'s Polygon has no ring")));
                return None;
            };
            if let Some(hole) = rings.get(1) {
                diags.push(
                    bad(hole, format!("{who}'s Polygon has {} hole(s)", rings.len() - 1))
                        .label("a hole")
                        .help("a feature is one outline: give the outer ring only, and any water inside it as a feature of its own"),
                );
                return None;
            }
            let Some(ring) = outer.items() else {
                diags.push(expected(outer, "an array of positions", &format!("{who}'s ring")));
                return None;
            };
            let mut points = Vec::with_capacity(ring.len());
            for p in ring {
                points.push(position(p, who, cx, diags)?);
            }
            if points.len() > 1 && points.first() == points.last() {
                points.pop();
            }
            if points.len() < 3 {
                diags.push(bad(
                    outer,
                    format!(
                        "{who}'s ring needs at least 3 distinct positions, found {}",
                        points.len()
                    ),
                ));
                return None;
            }
            let poly = Polygon::new(points);
            if poly.self_intersects() {
                diags.push(
                    bad(outer, format!("{who}'s ring crosses itself"))
                        .help("list the positions in order around the outline"),
                );
                return None;
            }
            Shape::Polygon { points: poly.points }
        }
        Some(other) => {
            diags.push(
                bad(
                    gtype,
                    format!("{who} is a {other}; a map feature is a Point or a Polygon"),
                )
                .help("split a Multi… geometry into one feature per part; lines are not features"),
            );
            return None;
        }
        None => {
            diags.push(expected(gtype, "a geometry type", &format!("{who}'s geometry `type`")));
            return None;
        }
    };
    if let Some(extent) = cx.extent {
        let b = shape.bbox();
        if !reaches_map(&b, extent) {
            let message = match shape {
                Shape::Point { at } => format!("{who} at ({:.1}, {:.1}) m is off the map", at.x, at.y),
                _ => format!(
                    "{who} is off the map: it spans x {:.1}–{:.1} m and y {:.1}–{:.1} m",
                    b.min.x, b.max.x, b.min.y, b.max.y
                ),
            };
            diags.push(
                bad(geom, message)
                    .label(format!("the map spans x 0–{} m and y 0–{} m", extent.x, extent.y))
                    .help("check the map's `origin` and the file's coordinate order (longitude first)"),
            );
            return None;
        }
    }
    Some(shape)
}

/// A GeoJSON position `[longitude, latitude]` (an altitude after them is
/// ignored) in local metres.
fn position(p: &YNode, who: &str, cx: &Context, diags: &mut Vec<Diagnostic>) -> Option<Vec2> {
    let nums: Option<Vec<f64>> = p.items().and_then(|a| a.iter().map(YNode::as_f64).collect());
    match nums.as_deref() {
        Some([lon, lat]) | Some([lon, lat, _]) => {
            if lat.abs() <= 90.0 && lon.abs() <= 180.0 {
                Some(cx.frame.to_local(LatLon { lat: *lat, lon: *lon }))
            } else {
                diags.push(
                    bad(
                        p,
                        format!("{who} has a position off the Earth: longitude {lon}, latitude {lat}"),
                    )
                    .help("GeoJSON positions are [longitude, latitude] in degrees (WGS-84)"),
                );
                None
            }
        }
        _ if p.items().is_some() => {
            diags.push(
                bad(p, format!("{who} has a position that is not 2 or 3 numbers"))
                    .help("GeoJSON positions are [longitude, latitude] or [longitude, latitude, altitude]"),
            );
            None
        }
        _ => {
            diags.push(expected(
                p,
                "a position [longitude, latitude]",
                &format!("a position of {who}"),
            ));
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn collection(features: &str) -> String {
        format!("{{\"type\": \"FeatureCollection\", \"features\": [{features}]}}")
    }

    fn polygon(name: &str, ring: &[(f64, f64)]) -> String {
        let coords: Vec<String> = ring.iter().map(|(lon, lat)| format!("[{lon}, {lat}]")).collect();
        format!(
            "{{\"type\": \"Feature\", \"properties\": {{\"name\": \"{name}\", \"kind\": \"island\"}}, \"geometry\": {{\"type\": \"Polygon\", \"coordinates\": [[{}]]}}}}",
            coords.join(", ")
        )
    }

    /// Far from (0, 0), as a real file is: a square checks clean and a bow
    /// tie of the same corners is found crossing itself, in the frame at
    /// the file's own position; what needs a map is not asked.
    #[test]
    fn a_geojson_alone_is_checked_in_the_frame_at_its_first_position() {
        let (lon, lat, d) = (10.75, 59.91, 0.0005);
        let square = [
            (lon, lat),
            (lon + d, lat),
            (lon + d, lat + d),
            (lon, lat + d),
            (lon, lat),
        ];
        let bow = [
            (lon, lat),
            (lon + d, lat + d),
            (lon + d, lat),
            (lon, lat + d),
            (lon, lat),
        ];
        let path = Path::new("alone.geojson");
        assert_eq!(check_alone(path, &collection(&polygon("isle", &square))), Vec::new());
        let crossed = check_alone(path, &collection(&polygon("isle", &bow)));
        assert_eq!(crossed.len(), 1, "{crossed:?}");
        assert!(crossed[0].message.contains("crosses itself"), "{crossed:?}");
        assert_eq!(
            first_position(&serde_json::from_str(&collection(&polygon("isle", &square))).unwrap()),
            Some(LatLon { lat, lon })
        );
        // a position off the Earth is its own error; the frame is at the
        // first position on it
        let off = check_alone(
            path,
            &collection(&polygon("isle", &[(200.0, 95.0), (1.0, 1.0), (2.0, 2.0)])),
        );
        assert!(off.iter().any(|d| d.message.contains("off the Earth")), "{off:?}");
    }
}
