//! Maps: the overhead scene a mission is resolved against (DESIGN §3).
//!
//! A map is a folder `maps/NAME/` with `map.yaml` (resolution, geographic
//! origin of the south-west corner, the water polygon, named features with
//! aliases) and `overhead.png`. Coordinates are local ENU metres with the
//! origin at the south-west corner of the image. This module loads and
//! validates the file (a broken map is a diagnostic with a span, like a
//! broken mission), finds features by name, and derives the quadrants and
//! halves of the water area.

pub mod generate;
pub mod geo;
mod geojson;
pub use geojson::check_alone as check_geojson_alone;
pub mod geometry;
pub mod nav;
pub mod render;

use crate::diagnostic::render::FileReport;
use crate::diagnostic::{Code, Diagnostic, did_you_mean};
use crate::source::{SourceFile, Span};
use crate::yaml::{self, YNode};
use geo::{EnuFrame, LatLon};
use geometry::{Aabb, Polygon, Shape, Vec2};
use serde::Serialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Texts that stand in for files on disk: what an editor holds for the map
/// files and GeoJSON files it has open, unsaved edits included. A map read
/// through an overlay sees those texts; every other file (and every file,
/// through the empty overlay the command line uses) is read from disk.
/// Keyed by canonical path.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Overlay {
    files: HashMap<PathBuf, String>,
}

/// `path` in canonical form where it exists, else as given: the one key
/// for a file however it was named (the overlay's, the map cache's).
pub fn canonical_or_same(path: &Path) -> PathBuf {
    path.canonicalize().unwrap_or_else(|_| path.to_path_buf())
}

impl Overlay {
    fn key(path: &Path) -> PathBuf {
        canonical_or_same(path)
    }

    /// Stands `text` in for the file at `path`.
    pub fn insert(&mut self, path: &Path, text: String) {
        self.files.insert(Self::key(path), text);
    }

    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }

    /// The bytes of the file at `path`: its overlay text, or the disk's.
    pub fn read(&self, path: &Path) -> std::io::Result<Vec<u8>> {
        if !self.files.is_empty()
            && let Some(t) = self.files.get(&Self::key(path))
        {
            return Ok(t.as_bytes().to_vec());
        }
        std::fs::read(path)
    }
}

/// What a feature is; decides how the resolver and the simulator treat it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureKind {
    Dock,
    Fountain,
    Island,
    Obstacle,
    Buoy,
    /// A named area of water (no obstacle), e.g. a swimming zone.
    Region,
}

impl FeatureKind {
    pub fn parse(s: &str) -> Option<FeatureKind> {
        Some(match s {
            "dock" => FeatureKind::Dock,
            "fountain" => FeatureKind::Fountain,
            "island" => FeatureKind::Island,
            "obstacle" => FeatureKind::Obstacle,
            "buoy" => FeatureKind::Buoy,
            "region" => FeatureKind::Region,
            _ => return None,
        })
    }

    pub fn as_str(self) -> &'static str {
        match self {
            FeatureKind::Dock => "dock",
            FeatureKind::Fountain => "fountain",
            FeatureKind::Island => "island",
            FeatureKind::Obstacle => "obstacle",
            FeatureKind::Buoy => "buoy",
            FeatureKind::Region => "region",
        }
    }

    /// Whether the vehicle collides with it. A dock is solid: boats lie
    /// alongside it at its berth, they do not pass through it.
    pub fn is_obstacle(self) -> bool {
        matches!(
            self,
            FeatureKind::Dock | FeatureKind::Fountain | FeatureKind::Island | FeatureKind::Obstacle | FeatureKind::Buoy
        )
    }

    /// Every kind, in declaration order.
    pub const ALL: [FeatureKind; 6] = [
        FeatureKind::Dock,
        FeatureKind::Fountain,
        FeatureKind::Island,
        FeatureKind::Obstacle,
        FeatureKind::Buoy,
        FeatureKind::Region,
    ];
}

/// A named feature of the map.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Feature {
    pub name: String,
    pub kind: FeatureKind,
    pub aliases: Vec<String>,
    pub shape: Shape,
    /// Out-flow strength of a fountain (m/s at its rim), 0 for other kinds.
    pub outflow: f64,
    /// For a dock: where a boat lies alongside (in water, next to the dock).
    pub berth: Option<Vec2>,
    /// Span of the feature's `name` value in the map file, or in the map's
    /// GeoJSON file when `in_geojson` (go-to-definition, hover).
    #[serde(skip)]
    pub span: Span,
    /// Whether the feature comes from the map's GeoJSON file
    /// ([`Map::geojson`]) rather than the map file.
    #[serde(skip)]
    pub in_geojson: bool,
}

/// A loaded, validated map.
#[derive(Clone, Debug)]
pub struct Map {
    pub name: String,
    /// Folder of the map (images are relative to it).
    pub dir: PathBuf,
    /// The map file as read, for diagnostics and go-to-definition.
    pub source: SourceFile,
    /// The GeoJSON file `geojson:` names, as read, when there is one.
    pub geojson: Option<SourceFile>,
    pub image: Option<PathBuf>,
    pub size_px: (u32, u32),
    /// Metres per pixel.
    pub resolution: f64,
    pub origin: LatLon,
    pub water: Polygon,
    pub features: Vec<Feature>,
    /// Bathymetry, when the map ships a depth image.
    pub depth: Option<DepthGrid>,
    /// The navigable-water grid, built on first use.
    pub nav: std::sync::OnceLock<nav::NavGrid>,
    /// Clearances on the map's fixed grids, built on first use
    /// ([`Map::cell_clearance`], [`Map::pixel_clearance`]).
    pub grids: Grids,
}

/// [`Map::clearance`] sampled where the planner and the reference TSUM
/// sample it, on every plan, the same for every mission on the map. A map
/// is not changed once loaded or generated (as for [`Map::nav`]).
#[derive(Clone, Debug, Default)]
pub struct Grids {
    cells: std::sync::OnceLock<Vec<f64>>,
    pixels: std::sync::OnceLock<Vec<(bool, f64)>>,
}

/// The centre of pixel (`col`, `row`) of a `height`-row grid of `cell_m`
/// cells over a map: row 0 north, x east, metres from the south-west
/// corner. The reference TSUM's cells are these.
pub fn pixel_centre(col: u32, row: u32, height: u32, cell_m: f64) -> Vec2 {
    Vec2::new((col as f64 + 0.5) * cell_m, (height as f64 - row as f64 - 0.5) * cell_m)
}

/// A depth grid in metres, one value per overhead pixel (row 0 = north).
#[derive(Clone, Debug, PartialEq)]
pub struct DepthGrid {
    pub width: u32,
    pub height: u32,
    /// Depth of pixel value 255.
    pub max_m: f64,
    pub values: Vec<f32>,
}

/// Deepest water of the default bathymetry model (no depth image).
pub const DEFAULT_MAX_DEPTH_M: f64 = 6.0;
/// e-folding distance from the shore of the default bathymetry model.
pub const DEPTH_SHELF_M: f64 = 12.0;

/// The result of looking a name up in the map.
#[derive(Clone, Debug, PartialEq)]
pub enum Lookup<'m> {
    Feature(&'m Feature),
    /// A plural that names every feature of a kind ("the fountains").
    Group {
        name: String,
        members: Vec<&'m Feature>,
    },
    /// A singular that fits several features ("the fountain").
    Ambiguous(Vec<&'m Feature>),
    NotFound {
        suggestions: Vec<String>,
    },
}

/// Normalises a name for lookup: lower case, single spaces, no leading
/// article, `-`/`_` as spaces, British and American spellings folded.
pub fn normalize_name(s: &str) -> String {
    let lowered = s.to_lowercase().replace(['-', '_'], " ");
    let mut words: Vec<&str> = lowered.split_whitespace().collect();
    while matches!(words.first(), Some(&"the") | Some(&"a") | Some(&"an")) {
        words.remove(0);
    }
    words.join(" ").replace("centre", "center")
}

impl Map {
    /// The bytes a plan's map digest is taken over: the map file's text,
    /// followed, when the map has a GeoJSON file, by a separator and that
    /// file's text (its features are part of the map). A map without one
    /// digests as its map file alone, as before GeoJSON counted.
    pub fn digest_bytes(&self) -> Vec<u8> {
        let mut b = self.source.text.as_bytes().to_vec();
        if let Some(g) = &self.geojson {
            b.extend_from_slice(b"\0geojson\0");
            b.extend_from_slice(g.text.as_bytes());
        }
        b
    }

    /// The file `f.span` points into: the map file, or its GeoJSON.
    pub fn source_of(&self, f: &Feature) -> &SourceFile {
        match (&self.geojson, f.in_geojson) {
            (Some(g), true) => g,
            _ => &self.source,
        }
    }

    /// Width and height in metres.
    pub fn extent(&self) -> Vec2 {
        Vec2::new(
            self.size_px.0 as f64 * self.resolution,
            self.size_px.1 as f64 * self.resolution,
        )
    }

    pub fn bounds(&self) -> Aabb {
        Aabb {
            min: Vec2::default(),
            max: self.extent(),
        }
    }

    pub fn frame(&self) -> EnuFrame {
        EnuFrame::new(self.origin)
    }

    /// Whether `p` is in open water: inside the water polygon and outside
    /// every obstacle.
    pub fn is_navigable(&self, p: Vec2) -> bool {
        self.water.contains(p)
            && !self
                .features
                .iter()
                .any(|f| f.kind.is_obstacle() && f.shape.contains(p))
    }

    /// Distance from `p` to the nearest obstacle or shore (0 when not in water).
    pub fn clearance(&self, p: Vec2) -> f64 {
        if !self.is_navigable(p) {
            return 0.0;
        }
        let shore = self.water.boundary_closest(p).0;
        self.features
            .iter()
            .filter(|f| f.kind.is_obstacle())
            .map(|f| f.shape.signed_distance(p).max(0.0))
            .fold(shore, f64::min)
    }

    /// [`Map::clearance`] at the centre of every 1 m cell, (i + 0.5,
    /// j + 0.5), row j from the south, ⌈extent.x⌉ cells a row and
    /// ⌈extent.y⌉ rows; built once.
    pub fn cell_clearance(&self) -> &[f64] {
        self.grids.cells.get_or_init(|| {
            let e = self.extent();
            let (w, h) = (e.x.ceil() as usize, e.y.ceil() as usize);
            let mut v = Vec::with_capacity(w * h);
            for j in 0..h {
                for i in 0..w {
                    v.push(self.clearance(Vec2::new(i as f64 + 0.5, j as f64 + 0.5)));
                }
            }
            v
        })
    }

    /// At the centre of every overhead pixel ([`pixel_centre`], row-major,
    /// row 0 north): whether it lies in the water polygon, and
    /// [`Map::clearance`] there; built once.
    pub fn pixel_clearance(&self) -> &[(bool, f64)] {
        self.grids.pixels.get_or_init(|| {
            let (w, h) = self.size_px;
            let mut v = Vec::with_capacity(w as usize * h as usize);
            for row in 0..h {
                for col in 0..w {
                    let p = pixel_centre(col, row, h, self.resolution);
                    v.push((self.water.contains(p), self.clearance(p)));
                }
            }
            v
        })
    }

    /// The navigable-water grid (1 m cells), built once.
    pub fn nav_grid(&self) -> &nav::NavGrid {
        self.nav.get_or_init(|| nav::NavGrid::new(self))
    }

    /// Distance from `p` to the shore or an island/obstacle edge (what
    /// shapes the bottom), 0 outside the water.
    pub fn shore_distance(&self, p: Vec2) -> f64 {
        if !self.water.contains(p) {
            return 0.0;
        }
        let shore = self.water.boundary_closest(p).0;
        self.features
            .iter()
            .filter(|f| matches!(f.kind, FeatureKind::Island | FeatureKind::Obstacle))
            .map(|f| f.shape.signed_distance(p).max(0.0))
            .fold(shore, f64::min)
    }

    /// Water depth at `p` in metres: the depth image when the map has one
    /// (bilinear), else a shelf model deepening away from the shore.
    pub fn depth_at(&self, p: Vec2) -> f64 {
        if !self.water.contains(p) {
            return 0.0;
        }
        match &self.depth {
            Some(g) => {
                let (fx, fy) = (
                    p.x / self.resolution - 0.5,
                    (self.size_px.1 as f64 - p.y / self.resolution) - 0.5,
                );
                let gx = fx * g.width as f64 / self.size_px.0 as f64;
                let gy = fy * g.height as f64 / self.size_px.1 as f64;
                let (x0, y0) = (
                    gx.floor().clamp(0.0, (g.width - 1) as f64),
                    gy.floor().clamp(0.0, (g.height - 1) as f64),
                );
                let (x1, y1) = (
                    (x0 + 1.0).min((g.width - 1) as f64),
                    (y0 + 1.0).min((g.height - 1) as f64),
                );
                let (tx, ty) = ((gx - x0).clamp(0.0, 1.0), (gy - y0).clamp(0.0, 1.0));
                let at = |x: f64, y: f64| g.values[y as usize * g.width as usize + x as usize] as f64;
                let a = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
                let b = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
                a * (1.0 - ty) + b * ty
            }
            None => DEFAULT_MAX_DEPTH_M * (1.0 - (-self.shore_distance(p) / DEPTH_SHELF_M).exp()),
        }
    }

    /// The deepest value the map's bathymetry can take.
    pub fn max_depth(&self) -> f64 {
        self.depth.as_ref().map(|g| g.max_m).unwrap_or(DEFAULT_MAX_DEPTH_M)
    }

    /// Every name and alias, for completion and "did you mean".
    pub fn names(&self) -> Vec<&str> {
        let mut v: Vec<&str> = Vec::new();
        for f in &self.features {
            v.push(&f.name);
            v.extend(f.aliases.iter().map(String::as_str));
        }
        v
    }

    /// Looks a landmark or named region up by name or alias.
    pub fn lookup(&self, name: &str) -> Lookup<'_> {
        let n = normalize_name(name);
        if let Some(f) = self
            .features
            .iter()
            .find(|f| normalize_name(&f.name) == n || f.aliases.iter().any(|a| normalize_name(a) == n))
        {
            return Lookup::Feature(f);
        }
        for kind in FeatureKind::ALL {
            let singular = kind.as_str();
            let plural = format!("{singular}s");
            let members: Vec<&Feature> = self.features.iter().filter(|f| f.kind == kind).collect();
            if members.is_empty() {
                continue;
            }
            if n == plural {
                return Lookup::Group { name: plural, members };
            }
            if n == singular {
                return if members.len() == 1 {
                    Lookup::Feature(members[0])
                } else {
                    Lookup::Ambiguous(members)
                };
            }
        }
        if n == "obstacles" {
            let members: Vec<&Feature> = self.features.iter().filter(|f| f.kind.is_obstacle()).collect();
            if !members.is_empty() {
                return Lookup::Group { name: n, members };
            }
        }
        // Candidates by name or alias, reported by canonical name, once each.
        let mut pool: Vec<(String, String)> = Vec::new();
        for f in &self.features {
            pool.push((f.name.clone(), f.name.clone()));
            pool.extend(f.aliases.iter().map(|a| (a.clone(), f.name.clone())));
        }
        for kind in FeatureKind::ALL {
            if self.features.iter().any(|f| f.kind == kind) {
                let plural = format!("{}s", kind.as_str());
                pool.push((plural.clone(), plural));
            }
        }
        let mut suggestions: Vec<String> = Vec::new();
        for hit in did_you_mean(&n, pool.iter().map(|(k, _)| k.as_str())) {
            if let Some((_, canonical)) = pool.iter().find(|(k, _)| *k == hit)
                && !suggestions.contains(canonical)
            {
                suggestions.push(canonical.clone());
            }
        }
        Lookup::NotFound { suggestions }
    }

    /// The bounding box of the water, which quadrants and halves divide.
    pub fn water_box(&self) -> Aabb {
        self.water.bbox()
    }
}

/// Where to look for a map named `name`: a path (absolute, or relative to
/// `base` — the mission's folder — or to the working directory), else a
/// folder `NAME` under each of `search` (in order).
pub fn locate(name: &str, base: Option<&Path>, search: &[PathBuf]) -> Option<PathBuf> {
    let as_path = Path::new(name);
    let mut candidates: Vec<PathBuf> = Vec::new();
    if as_path.is_absolute() {
        candidates.push(as_path.to_path_buf());
    } else {
        if let Some(b) = base {
            candidates.push(b.join(as_path));
        }
        candidates.push(as_path.to_path_buf());
        for dir in search {
            candidates.push(dir.join(as_path));
        }
    }
    for c in candidates {
        if c.is_file() && c.extension().is_some_and(|e| e == "yaml" || e == "yml") {
            return Some(c);
        }
        let f = c.join("map.yaml");
        if f.is_file() {
            return Some(f);
        }
    }
    None
}

/// Names of the maps found in `search` (folders with a `map.yaml`), sorted.
pub fn available(search: &[PathBuf]) -> Vec<String> {
    let mut names = Vec::new();
    for dir in search {
        if let Ok(rd) = std::fs::read_dir(dir) {
            for e in rd.flatten() {
                if e.path().join("map.yaml").is_file() {
                    names.push(e.file_name().to_string_lossy().into_owned());
                }
            }
        }
    }
    names.sort();
    names.dedup();
    names
}

/// The default folders searched for maps by name: `$GUIDEC_MAPS`, `./maps`,
/// then the `maps/` of this source checkout.
pub fn default_search_path() -> Vec<PathBuf> {
    let mut v = Vec::new();
    if let Some(p) = std::env::var_os("GUIDEC_MAPS") {
        v.extend(std::env::split_paths(&p));
    }
    v.push(PathBuf::from("maps"));
    v.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("maps"));
    v
}

/// Why a map could not be loaded: an I/O error, or diagnostics on its file.
#[derive(Debug)]
pub enum MapError {
    Io {
        path: PathBuf,
        error: String,
    },
    Invalid {
        source: SourceFile,
        diagnostics: Vec<Diagnostic>,
        /// Problems in other files the map names (its GeoJSON), each on its
        /// own text; the map file has a diagnostic pointing at each.
        related: Vec<FileReport>,
    },
}

impl std::fmt::Display for MapError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MapError::Io { path, error } => write!(f, "cannot read map {}: {error}", path.display()),
            MapError::Invalid {
                source, diagnostics, ..
            } => {
                write!(f, "map {} is invalid", source.path)?;
                if let Some(d) = diagnostics.first() {
                    write!(f, ": {}", d.message)?;
                }
                Ok(())
            }
        }
    }
}

impl std::error::Error for MapError {}

/// Largest map file accepted.
pub const MAX_MAP_BYTES: usize = 4 << 20;

/// Longest side of a map, in metres (`size_px` × `resolution`): the
/// resolver's water grid and the planner's clearance grid have a cell a
/// metre over the whole map, so a 4096 m square is 16.8 million cells.
pub const MAX_EXTENT_M: f64 = 4096.0;

impl Map {
    /// Loads `map.yaml` (or a folder containing it).
    pub fn load(path: &Path) -> Result<Map, MapError> {
        Map::load_with(path, &Overlay::default())
    }

    /// Loads `map.yaml` (or a folder containing it), reading it and its
    /// GeoJSON file through `files`.
    pub fn load_with(path: &Path, files: &Overlay) -> Result<Map, MapError> {
        let file = if path.is_dir() {
            path.join("map.yaml")
        } else {
            path.to_path_buf()
        };
        let bytes = files.read(&file).map_err(|e| MapError::Io {
            path: file.clone(),
            error: e.to_string(),
        })?;
        let display = file.display().to_string();
        if bytes.len() > MAX_MAP_BYTES {
            return Err(MapError::Invalid {
                source: SourceFile {
                    path: display,
                    text: String::new(),
                },
                diagnostics: vec![Diagnostic::new(
                    Code::InputTooLarge,
                    Span::point(0),
                    format!("map file is {} bytes; the limit is {MAX_MAP_BYTES}", bytes.len()),
                )],
                related: Vec::new(),
            });
        }
        let text = match String::from_utf8(bytes) {
            Ok(t) => t,
            Err(e) => {
                let at = e.utf8_error().valid_up_to();
                return Err(MapError::Invalid {
                    source: SourceFile {
                        path: display,
                        text: String::from_utf8_lossy(e.as_bytes()).into_owned(),
                    },
                    diagnostics: vec![Diagnostic::new(
                        Code::InvalidUtf8,
                        Span::new(at, at + 1),
                        "map file is not valid UTF-8",
                    )],
                    related: Vec::new(),
                });
            }
        };
        let dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
        Map::from_text_with(display, text, dir, files)
    }

    /// Parses and validates map text. `dir` is where relative image paths
    /// point.
    pub fn from_text(path: String, text: String, dir: PathBuf) -> Result<Map, MapError> {
        Map::from_text_with(path, text, dir, &Overlay::default())
    }

    /// [`Map::from_text`], reading the map's GeoJSON file through `files`.
    pub fn from_text_with(path: String, text: String, dir: PathBuf, files: &Overlay) -> Result<Map, MapError> {
        let mut diags = Vec::new();
        let mut related = Vec::new();
        let map = match yaml::parse(&text, Code::InvalidMap) {
            Ok(root) => build(&root, &dir, files, &mut diags, &mut related),
            Err(d) => {
                diags.push(d);
                None
            }
        };
        let source = SourceFile { path, text };
        match map {
            Some(mut m) if diags.is_empty() => {
                m.source = source;
                Ok(m)
            }
            _ => Err(MapError::Invalid {
                source,
                diagnostics: diags,
                related,
            }),
        }
    }
}

fn bad(node: &YNode, msg: impl Into<String>) -> Diagnostic {
    Diagnostic::new(Code::InvalidMap, node.span, msg).label("here")
}

fn num(node: Option<&YNode>, key: &str, parent: &YNode, diags: &mut Vec<Diagnostic>) -> Option<f64> {
    match node {
        None => {
            diags.push(bad(parent, format!("missing `{key}`")).label(format!("`{key}` is required here")));
            None
        }
        Some(n) => match n.as_f64() {
            Some(v) if v.is_finite() => Some(v),
            _ => {
                diags.push(n.expected(Code::InvalidMap, "a finite number", key));
                None
            }
        },
    }
}

fn point(node: &YNode, key: &str, diags: &mut Vec<Diagnostic>) -> Option<Vec2> {
    match node.items() {
        Some([x, y]) => match (x.as_f64(), y.as_f64()) {
            (Some(a), Some(b)) if a.is_finite() && b.is_finite() => Some(Vec2::new(a, b)),
            _ => {
                diags.push(bad(node, format!("`{key}` must be a point [x, y] of two numbers")));
                None
            }
        },
        _ => {
            diags.push(node.expected(Code::InvalidMap, "a point [x, y]", key));
            None
        }
    }
}

fn polygon(node: &YNode, key: &str, diags: &mut Vec<Diagnostic>) -> Option<Polygon> {
    let Some(items) = node.items() else {
        diags.push(node.expected(Code::InvalidMap, "a list of points", key));
        return None;
    };
    let pts: Vec<Vec2> = items.iter().filter_map(|p| point(p, key, diags)).collect();
    if pts.len() != items.len() {
        return None;
    }
    if pts.len() < 3 {
        diags.push(bad(
            node,
            format!("`{key}` needs at least 3 points, found {}", pts.len()),
        ));
        return None;
    }
    let poly = Polygon::new(pts);
    if poly.self_intersects() {
        diags.push(bad(node, format!("`{key}` crosses itself")).help("list the vertices in order around the outline"));
        return None;
    }
    Some(poly)
}

fn check_keys(node: &YNode, allowed: &[&str], diags: &mut Vec<Diagnostic>) {
    for (k, _) in node.entries().unwrap_or(&[]) {
        let name = k.as_str().unwrap_or("");
        if !allowed.contains(&name) {
            let d = Diagnostic::new(Code::InvalidMap, k.span, format!("unknown map key `{name}`"))
                .label("not part of the map schema")
                .suggest(did_you_mean(name, allowed.iter().copied()));
            diags.push(d);
        }
    }
}

const TOP_KEYS: &[&str] = &[
    "name",
    "title",
    "image",
    "size_px",
    "resolution",
    "origin",
    "water",
    "depth",
    "features",
    "geojson",
];
const FEATURE_KEYS: &[&str] = &[
    "name", "kind", "aliases", "circle", "rect", "polygon", "point", "outflow", "berth", "depth",
];

fn build(
    root: &YNode,
    dir: &Path,
    files: &Overlay,
    diags: &mut Vec<Diagnostic>,
    related: &mut Vec<FileReport>,
) -> Option<Map> {
    if root.entries().is_none() {
        diags.push(root.expected(Code::InvalidMap, "a mapping", "map"));
        return None;
    }
    check_keys(root, TOP_KEYS, diags);
    let name = root
        .get("name")
        .and_then(YNode::as_str)
        .unwrap_or("unnamed")
        .to_string();
    let resolution = num(root.get("resolution"), "resolution", root, diags);
    if let (Some(r), Some(n)) = (resolution, root.get("resolution"))
        && (r <= 0.0 || r > 100.0)
    {
        diags.push(bad(n, format!("resolution must be in (0, 100] m/px, found {r}")));
    }
    let size_px = match root.get("size_px") {
        Some(n) => match point(n, "size_px", diags) {
            Some(v) if v.x.fract() != 0.0 || v.y.fract() != 0.0 => {
                diags.push(bad(
                    n,
                    format!("size_px must be whole pixels, found [{}, {}]", v.x, v.y),
                ));
                None
            }
            Some(v) if v.x >= 1.0 && v.y >= 1.0 && v.x <= 16384.0 && v.y <= 16384.0 => Some((v.x as u32, v.y as u32)),
            Some(_) => {
                diags.push(bad(n, "size_px must be between 1 and 16384 pixels"));
                None
            }
            None => None,
        },
        None => {
            diags.push(bad(root, "missing `size_px`"));
            None
        }
    };
    let origin = match root.get("origin") {
        Some(o) => {
            let lat = num(o.get("lat"), "lat", o, diags);
            let lon = num(o.get("lon"), "lon", o, diags);
            match (lat, lon) {
                (Some(lat), Some(lon)) if lat.abs() <= 90.0 && lon.abs() <= 180.0 => Some(LatLon { lat, lon }),
                (Some(_), Some(_)) => {
                    diags.push(bad(
                        o,
                        "origin latitude must be in [-90, 90] and longitude in [-180, 180]",
                    ));
                    None
                }
                _ => None,
            }
        }
        None => {
            diags.push(bad(root, "missing `origin` (lat/lon of the south-west corner)"));
            None
        }
    };
    let water = match root.get("water") {
        Some(w) => polygon(w, "water", diags),
        None => {
            diags.push(bad(root, "missing `water` polygon"));
            None
        }
    };
    let mut features = Vec::new();
    if let Some(fs) = root.get("features") {
        match fs.items() {
            Some(items) => {
                for item in items {
                    if let Some(f) = feature(item, diags) {
                        features.push(f);
                    }
                }
            }
            None => diags.push(fs.expected(Code::InvalidMap, "a list of features", "features")),
        }
    }
    // Names and aliases must be unique.
    let mut seen: Vec<(String, Span)> = Vec::new();
    for f in &features {
        for n in std::iter::once(&f.name).chain(&f.aliases) {
            let key = normalize_name(n);
            if let Some((_, first)) = seen.iter().find(|(k, _)| *k == key) {
                diags.push(
                    Diagnostic::new(Code::InvalidMap, f.span, format!("the name `{n}` is used twice"))
                        .label(if *n == f.name {
                            "second use".to_string()
                        } else {
                            format!("second use, as an alias of `{}`", f.name)
                        })
                        .secondary(*first, "first use"),
                );
            } else {
                seen.push((key, f.span));
            }
        }
    }
    let image = root.get("image").and_then(YNode::as_str).map(|s| dir.join(s));
    let extent = match (size_px, resolution) {
        (Some(size), Some(r)) if r > 0.0 && r <= 100.0 => Some(Vec2::new(size.0 as f64 * r, size.1 as f64 * r)),
        _ => None,
    };
    let bounded = extent.filter(|e| e.x <= MAX_EXTENT_M && e.y <= MAX_EXTENT_M);
    if let (Some(extent), Some(n)) = (extent, root.get("size_px")) {
        if bounded.is_none() {
            let (size, r) = (size_px?, resolution?);
            diags.push(
                bad(
                    n,
                    format!(
                        "the map covers {} x {} m; at most {MAX_EXTENT_M} m a side is supported",
                        extent.x, extent.y
                    ),
                )
                .label(format!("{} x {} px at {r} m/px", size.0, size.1))
                .help("the planner and the resolver work on a 1 m grid over the whole map: crop the map to the water the missions use"),
            );
        } else {
            within_extent(root, extent, water.as_ref(), &features, diags);
        }
    }
    // The GeoJSON's features are checked in their own file, against the
    // names above and the map's extent.
    let mut geojson_source = None;
    if let Some(g) = root.get("geojson") {
        match (g.as_str(), origin) {
            (Some(file), Some(origin)) => {
                let path = dir.join(file);
                let taken: Vec<String> = features
                    .iter()
                    .flat_map(|f| std::iter::once(&f.name).chain(&f.aliases))
                    .map(|n| normalize_name(n))
                    .collect();
                let cx = geojson::Context {
                    frame: EnuFrame::new(origin),
                    taken: &taken,
                    extent: bounded,
                    files,
                };
                match geojson::load(&path, &cx) {
                    Ok((more, source)) => {
                        features.extend(more);
                        geojson_source = Some(source);
                    }
                    Err(geojson::GeoJsonError::Unreadable(why)) => {
                        diags.push(bad(g, format!("cannot read {}: {why}", path.display())).label("this GeoJSON file"))
                    }
                    Err(geojson::GeoJsonError::Invalid(report)) => {
                        let n = report.diagnostics.len();
                        diags.push(
                            bad(g, format!("{file} has {n} problem{}", if n == 1 { "" } else { "s" }))
                                .label("this GeoJSON file")
                                .help(format!("each problem is reported on {file} itself")),
                        );
                        related.push(report);
                    }
                }
            }
            (None, _) => diags.push(g.expected(Code::InvalidMap, "the path of a GeoJSON file", "geojson")),
            // No valid origin: already an error, and no frame to read it in.
            (Some(_), None) => {}
        }
    }
    let depth = match (root.get("depth"), size_px) {
        (Some(d), Some(size)) => depth_grid(d, dir, size, diags),
        _ => None,
    };
    Some(Map {
        name,
        dir: dir.to_path_buf(),
        source: SourceFile {
            path: String::new(),
            text: String::new(),
        },
        geojson: geojson_source,
        image,
        size_px: size_px?,
        resolution: resolution?,
        origin: origin?,
        water: water?,
        features,
        depth,
        nav: Default::default(),
        grids: Default::default(),
    })
}

/// The water polygon must lie on the map, `[0, extent.x] × [0, extent.y]`:
/// the map's grids, its image and the TSUM cover that and nothing else. A
/// feature must reach onto the map, and its berth lie on it; a dock or an
/// island cut by the map's edge is kept (the procedural lakes put a few
/// docks' outer ends up to 0.6 m past it), as its part off the map is off
/// the water too.
fn within_extent(
    root: &YNode,
    extent: Vec2,
    water: Option<&Polygon>,
    features: &[Feature],
    diags: &mut Vec<Diagnostic>,
) {
    let map_box = Aabb {
        min: Vec2::default(),
        max: extent,
    };
    let on_map = |p: Vec2| map_box.contains(p);
    let spans = format!("the map spans x 0–{} m and y 0–{} m", extent.x, extent.y);
    if let (Some(w), Some(node)) = (water, root.get("water"))
        && let Some(i) = w.points.iter().position(|&p| !on_map(p))
    {
        let at = node.items().and_then(|items| items.get(i)).unwrap_or(node);
        let p = w.points[i];
        diags.push(
            bad(
                at,
                format!("the water polygon's vertex ({}, {}) is off the map", p.x, p.y),
            )
            .label(spans.clone())
            .help("coordinates are metres east and north of the map's south-west corner"),
        );
    }
    for f in features {
        let b = f.shape.bbox();
        let reaches = reaches_map(&b, extent);
        let (message, help) = match (&f.shape, f.berth) {
            (Shape::Point { at }, _) if !reaches => (
                format!("feature `{}` at ({}, {}) is off the map", f.name, at.x, at.y),
                "move the feature onto the map, or leave it out",
            ),
            _ if !reaches => (
                format!(
                    "feature `{}` is off the map: it spans x {}–{} m and y {}–{} m",
                    f.name, b.min.x, b.max.x, b.min.y, b.max.y
                ),
                "move the feature onto the map, or leave it out",
            ),
            (_, Some(p)) if !on_map(p) => (
                format!("feature `{}` has its berth at ({}, {}), off the map", f.name, p.x, p.y),
                "move the berth onto the map's water",
            ),
            _ => continue,
        };
        diags.push(
            Diagnostic::new(Code::InvalidMap, f.span, message)
                .label(spans.clone())
                .help(help),
        );
    }
}

/// Whether a feature with bounding box `b` reaches onto a map of `extent`
/// (one cut by the edge does; the map file's features and the GeoJSON's
/// alike).
fn reaches_map(b: &Aabb, extent: Vec2) -> bool {
    b.max.x >= 0.0 && b.max.y >= 0.0 && b.min.x <= extent.x && b.min.y <= extent.y
}

fn depth_grid(node: &YNode, dir: &Path, size: (u32, u32), diags: &mut Vec<Diagnostic>) -> Option<DepthGrid> {
    let Some(file) = node.get("image").and_then(YNode::as_str) else {
        diags.push(bad(node, "`depth` needs `image` (a grayscale PNG) and `max_m`"));
        return None;
    };
    let max_m = num(node.get("max_m"), "max_m", node, diags)?;
    if !(0.0..=12_000.0).contains(&max_m) || max_m == 0.0 {
        diags.push(bad(node, format!("`max_m` must be in (0, 12000] m, found {max_m}")));
        return None;
    }
    let path = dir.join(file);
    let img = match image::open(&path) {
        Ok(i) => i.to_luma8(),
        Err(e) => {
            let span = node.get("image").map(|n| n.span).unwrap_or(node.span);
            diags.push(
                Diagnostic::new(
                    Code::InvalidMap,
                    span,
                    format!("cannot read depth image {}: {e}", path.display()),
                )
                .label("this file"),
            );
            return None;
        }
    };
    if img.width() == 0 || img.height() == 0 || img.width() > size.0 * 4 || img.height() > size.1 * 4 {
        diags.push(bad(
            node,
            format!(
                "depth image is {}x{}, the map is {}x{} px",
                img.width(),
                img.height(),
                size.0,
                size.1
            ),
        ));
        return None;
    }
    let values = img.pixels().map(|p| (p.0[0] as f64 / 255.0 * max_m) as f32).collect();
    Some(DepthGrid {
        width: img.width(),
        height: img.height(),
        max_m,
        values,
    })
}

/// A `kind` that is none of [`FeatureKind::ALL`], with the kinds and the
/// nearest of them (the map file's features and the GeoJSON's alike).
fn unknown_kind(k: &YNode) -> Diagnostic {
    let given = k.as_str().unwrap_or("");
    let names: Vec<&str> = FeatureKind::ALL.iter().map(|k| k.as_str()).collect();
    bad(k, format!("unknown feature kind `{given}`"))
        .help(format!("kinds are {}", names.join(", ")))
        .suggest(did_you_mean(given, names.iter().copied()))
}

/// A name that YAML read as something other than text (`7`, `true`, a
/// list): the help says how to write it as text where quoting would do.
fn not_text(n: &YNode, what: &str) -> Diagnostic {
    let d = Diagnostic::new(
        Code::InvalidMap,
        n.span,
        format!("{what} must be text, found {}", n.node.kind()),
    )
    .label("not text");
    let written = match &n.node {
        yaml::Node::Int(i) => Some(i.to_string()),
        yaml::Node::Float(f) => Some(f.to_string()),
        yaml::Node::Bool(b) => Some(b.to_string()),
        _ => None,
    };
    match written {
        Some(w) => d.help(format!("quote it to make it a name: \"{w}\"")),
        None => d.help("a name is one piece of text"),
    }
}

fn feature(item: &YNode, diags: &mut Vec<Diagnostic>) -> Option<Feature> {
    if item.entries().is_none() {
        diags.push(item.expected(Code::InvalidMap, "a mapping", "feature"));
        return None;
    }
    check_keys(item, FEATURE_KEYS, diags);
    let name_node = item.get("name");
    let Some(name) = name_node.and_then(YNode::as_str) else {
        diags.push(match name_node {
            Some(n) => not_text(n, "a feature's `name`"),
            None => bad(item, "a feature needs a `name`"),
        });
        return None;
    };
    let span = name_node.map(|n| n.span).unwrap_or(item.span);
    let kind = match item.get("kind") {
        Some(k) => match k.as_str().and_then(FeatureKind::parse) {
            Some(kind) => kind,
            None => {
                diags.push(unknown_kind(k));
                return None;
            }
        },
        None => {
            diags.push(bad(item, format!("feature `{name}` needs a `kind`")));
            return None;
        }
    };
    let aliases = match item.get("aliases") {
        None => Vec::new(),
        Some(a) => match a.items() {
            Some(list) => list
                .iter()
                .filter_map(|x| match x.as_str() {
                    Some(s) => Some(s.to_string()),
                    None => {
                        diags.push(not_text(x, "an alias"));
                        None
                    }
                })
                .collect(),
            None => {
                diags.push(a.expected(Code::InvalidMap, "a list of names", "aliases"));
                Vec::new()
            }
        },
    };
    let shape = if let Some(c) = item.get("circle") {
        let center = c.get("center").and_then(|n| point(n, "center", diags));
        let radius = num(c.get("radius"), "radius", c, diags);
        match (center, radius) {
            (Some(center), Some(radius)) if radius > 0.0 => Shape::Circle { center, radius },
            (Some(_), Some(_)) => {
                diags.push(bad(c, "a circle's radius must be positive"));
                return None;
            }
            _ => return None,
        }
    } else if let Some(r) = item.get("rect") {
        let center = r.get("center").and_then(|n| point(n, "center", diags));
        let size = r.get("size").and_then(|n| point(n, "size", diags));
        let heading = match r.get("heading_deg") {
            None => 0.0,
            Some(n) => num(Some(n), "heading_deg", r, diags)?,
        };
        match (center, size) {
            (Some(c), Some(s)) if s.x > 0.0 && s.y > 0.0 => {
                let h = heading.to_radians();
                let corners = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)];
                let points = corners
                    .iter()
                    .map(|&(u, v)| c + Vec2::new(u * s.x, v * s.y).rotate(h))
                    .collect();
                Shape::Polygon { points }
            }
            (Some(_), Some(_)) => {
                diags.push(bad(r, "a rectangle's size must be positive"));
                return None;
            }
            _ => {
                if r.get("center").is_none() || r.get("size").is_none() {
                    diags.push(bad(r, "a rect needs `center` and `size`"));
                }
                return None;
            }
        }
    } else if let Some(p) = item.get("polygon") {
        Shape::Polygon {
            points: polygon(p, "polygon", diags)?.points,
        }
    } else if let Some(p) = item.get("point") {
        Shape::Point {
            at: point(p, "point", diags)?,
        }
    } else {
        diags.push(bad(
            item,
            format!("feature `{name}` needs a shape: `circle`, `rect`, `polygon` or `point`"),
        ));
        return None;
    };
    let outflow = match item.get("outflow") {
        None => 0.0,
        Some(n) => {
            let v = num(Some(n), "outflow", item, diags)?;
            if !(0.0..=10.0).contains(&v) {
                diags.push(bad(n, "outflow must be between 0 and 10 m/s"));
            }
            v
        }
    };
    let berth = item.get("berth").and_then(|n| point(n, "berth", diags));
    Some(Feature {
        name: name.to_string(),
        kind,
        aliases,
        shape,
        outflow,
        berth,
        span,
        in_geojson: false,
    })
}
