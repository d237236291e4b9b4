//! The mission language front end (DESIGN §2): a mission file (YAML or a
//! bare `.mission`) → [`document`] parts → [`syntax`] (pest) clauses →
//! [`resolve`]d against a map → the typed [`ir::Mission`], with
//! diagnostics all the way. [`check_source`] is the one entry point the
//! CLI, the language server, the fuzzer and the benchmarks share.

pub mod ast;
pub mod document;
pub mod feasibility;
pub mod generate;
pub mod ir;
pub mod resolve;
pub mod syntax;

use crate::diagnostic::render::FileReport;
use crate::diagnostic::{Code, Diagnostic, Severity, did_you_mean};
use crate::map::{self, Map, MapError};
use crate::source::{SourceFile, Span, Spanned};
use document::{Document, Surface};
use ir::Mission;
use resolve::Reference;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The methods of Table I, the names `policy:` accepts besides a path.
pub const POLICIES: &[&str] = &["g-sac", "sac", "sac-p", "b-sac", "cvar", "raa", "heu", "g-ppo"];

/// Where maps come from and which one to use when the mission names none.
#[derive(Clone, Debug)]
pub struct CheckOptions {
    /// `--map`: used when the file names no map.
    pub map_override: Option<String>,
    /// Folders searched for maps by name.
    pub map_search: Vec<PathBuf>,
    /// A map already in memory (a generated lake for training or
    /// evaluation): used when the file names no map, before the override.
    pub map: Option<Arc<Map>>,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions {
            map_override: None,
            map_search: map::default_search_path(),
            map: None,
        }
    }
}

/// Loaded maps by file path, so checking a folder loads each map once.
///
/// Maps are read through the cache's [`map::Overlay`] (empty, so from
/// disk, except in the language server, which puts its open map and
/// GeoJSON buffers there). The cache also remembers which map files name
/// which GeoJSON file, across [`MapCache::clear`], so an editor can find
/// the map that checks an open GeoJSON file.
#[derive(Default)]
pub struct MapCache {
    maps: HashMap<PathBuf, Result<Arc<Map>, Arc<MapError>>>,
    overlay: map::Overlay,
    /// Canonical GeoJSON path → canonical paths of map files naming it.
    owners: HashMap<PathBuf, Vec<PathBuf>>,
}

impl MapCache {
    pub fn load(&mut self, file: &Path) -> Result<Arc<Map>, Arc<MapError>> {
        let key = map::canonical_or_same(file);
        if let Some(r) = self.maps.get(&key) {
            return r.clone();
        }
        let r = Map::load_with(file, &self.overlay).map(Arc::new).map_err(Arc::new);
        let map_file = if file.is_dir() {
            file.join("map.yaml")
        } else {
            file.to_path_buf()
        };
        self.note(&map_file, r.as_deref().map_err(|e| &**e));
        self.maps.insert(key, r.clone());
        r
    }

    /// The texts maps are read through.
    pub fn overlay(&self) -> &map::Overlay {
        &self.overlay
    }

    /// Reads maps through `overlay` from now on; forgets the loaded maps
    /// when it differs from the one before. Returns whether it did.
    pub fn set_overlay(&mut self, overlay: map::Overlay) -> bool {
        if overlay == self.overlay {
            return false;
        }
        self.overlay = overlay;
        self.clear();
        true
    }

    /// Forgets every loaded map (a file changed on disk).
    pub fn clear(&mut self) {
        self.maps.clear();
    }

    /// Records which GeoJSON file the map file `map_file` names, from the
    /// result of loading it.
    pub fn note(&mut self, map_file: &Path, loaded: Result<&Map, &MapError>) {
        let geojson = match loaded {
            Ok(m) => m.geojson.as_ref().map(|g| PathBuf::from(&g.path)),
            // A map's related reports are its GeoJSON file's.
            Err(MapError::Invalid { related, .. }) => related.first().map(|r| PathBuf::from(&r.path)),
            Err(_) => None,
        };
        if let Some(g) = geojson {
            let owners = self.owners.entry(map::canonical_or_same(&g)).or_default();
            let m = map::canonical_or_same(map_file);
            if !owners.contains(&m) {
                owners.push(m);
            }
        }
    }

    /// Map files seen to name the GeoJSON file at `geojson`.
    pub fn maps_naming(&self, geojson: &Path) -> &[PathBuf] {
        self.owners
            .get(&map::canonical_or_same(geojson))
            .map_or(&[], Vec::as_slice)
    }
}

/// The result of checking one mission file.
pub struct Checked {
    /// The mission file's diagnostics.
    pub report: FileReport,
    /// Diagnostics on other files (a broken map).
    pub related: Vec<FileReport>,
    /// The resolved mission, when there were no errors.
    pub mission: Option<Mission>,
    pub map: Option<Arc<Map>>,
    /// Places in the text and what they resolved to.
    pub references: Vec<Reference>,
}

impl Checked {
    pub fn has_errors(&self) -> bool {
        self.report.has_errors() || self.related.iter().any(FileReport::has_errors)
    }
}

/// Checks one mission given as bytes. `path` is shown in diagnostics and
/// decides the surface (`.mission`/`.txt` plain text, otherwise YAML);
/// `base_dir` is where relative map paths start.
pub fn check_source(
    path: &str,
    bytes: &[u8],
    base_dir: Option<&Path>,
    opts: &CheckOptions,
    maps: &mut MapCache,
) -> Checked {
    let mut diags: Vec<Diagnostic> = Vec::new();
    let empty = |report: FileReport| Checked {
        report,
        related: Vec::new(),
        mission: None,
        map: None,
        references: Vec::new(),
    };
    let text = match document::decode(bytes) {
        Ok(t) => t.to_string(),
        Err(d) => {
            let text = if d.code == Code::InvalidUtf8 {
                String::from_utf8_lossy(bytes).into_owned()
            } else {
                String::new()
            };
            return empty(FileReport {
                path: path.to_string(),
                text,
                diagnostics: vec![d],
            });
        }
    };
    let doc: Document = match Surface::of_path(path) {
        Surface::Yaml => document::read_yaml(&text, &mut diags),
        Surface::Plain => document::read_plain(&text),
    };

    // Language: the task, then the constraints list, then `no_gps_in`.
    let mut clauses = Vec::new();
    if let Some(task) = &doc.task {
        if task.text.trim().is_empty() {
            diags.push(
                Diagnostic::new(Code::EmptyTask, task.span, "the task is empty")
                    .label("nothing to do")
                    .help("write what the boat should do, e.g. `Go around the left fountain.`"),
            );
        } else {
            let (c, d) = syntax::parse_task(&task.text, &task.map);
            clauses.extend(c);
            diags.extend(d);
        }
    }
    let mut constraint_clauses = Vec::new();
    for item in &doc.constraints {
        let (c, d) = syntax::parse_task(&item.text, &item.map);
        diags.extend(d);
        for cl in c {
            if cl.kind.is_objective() {
                diags.push(
                    Diagnostic::new(Code::MisplacedClause, cl.span, "this is an objective, not a constraint")
                        .label("an objective")
                        .help("move it into `task:`; it is pursued after the task's objectives"),
                );
            }
            constraint_clauses.push(cl);
        }
    }
    for item in &doc.no_gps_in {
        match syntax::parse_place(&item.text, &item.map) {
            Ok(place) => constraint_clauses.push(ast::Clause {
                kind: ast::ClauseKind::NoGps { place },
                span: item.span,
            }),
            Err(d) => diags.push(d),
        }
    }

    // Quantities from the YAML schema.
    let mut budget_clause = None;
    if let Some(mf) = &doc.max_fixes {
        budget_clause = Some(ast::Clause {
            kind: ast::ClauseKind::GpsBudget { count: mf.clone() },
            span: mf.span,
        });
    }
    let gps_cost = match &doc.gps_cost {
        Some(c) if !c.value.is_finite() || c.value < 0.0 || c.value > 1e6 => {
            diags.push(
                Diagnostic::new(
                    Code::InvalidQuantity,
                    c.span,
                    format!(
                        "`gps_cost` must be between 0 and 1000000 reward units, found {}",
                        c.value
                    ),
                )
                .label("out of range")
                .help("the cost of one exact fix, in reward units, e.g. `gps_cost: 2.0`"),
            );
            ir::DEFAULT_GPS_COST
        }
        Some(c) => c.value,
        None => ir::DEFAULT_GPS_COST,
    };
    let policy = match &doc.policy {
        Some(p) => {
            let known = POLICIES.contains(&p.value.as_str());
            let as_path =
                base_dir.map(|b| b.join(&p.value)).filter(|q| q.exists()).is_some() || Path::new(&p.value).exists();
            if !known && !as_path {
                diags.push(
                    Diagnostic::new(
                        Code::UnknownPolicy,
                        p.span,
                        format!("`{}` is neither a method nor a model folder", p.value),
                    )
                    .label("unknown policy")
                    .suggest(did_you_mean(&p.value, POLICIES.iter().copied()))
                    .help_or(format!("methods are {}", POLICIES.join(", "))),
                );
            }
            p.clone()
        }
        None => Spanned::new(ir::DEFAULT_POLICY.to_string(), Span::default()),
    };

    // The map.
    let (map_name, map_span) = match (&doc.map, &opts.map_override) {
        (Some(m), _) => (m.value.clone(), Some(m.span)),
        (None, Some(o)) => (o.clone(), None),
        (None, None) => ("lake".to_string(), None),
    };
    let mut related = Vec::new();
    let mut map_arc = None;
    // A map in memory (a generated lake) serves a file that names none.
    let preloaded = opts.map.as_ref().filter(|_| doc.map.is_none());
    if let Some(m) = preloaded {
        map_arc = Some(m.clone());
    } else {
        match map::locate(&map_name, base_dir, &opts.map_search) {
            None => {
                let names = map::available(&opts.map_search);
                let mut d = Diagnostic::new(
                    Code::MissingMap,
                    map_span.unwrap_or_default(),
                    format!("no map `{map_name}` was found"),
                )
                .label("unknown map")
                .suggest(did_you_mean(&map_name, names.iter().map(String::as_str)));
                if d.help.is_none() {
                    d = d.help(if names.is_empty() {
                        "give a map folder with `--map PATH`".to_string()
                    } else {
                        format!("maps found: {}; or give a path", names.join(", "))
                    });
                }
                diags.push(d);
            }
            Some(file) => match maps.load(&file) {
                Ok(m) => map_arc = Some(m),
                Err(e) => {
                    let span = map_span.unwrap_or_default();
                    match &*e {
                        MapError::Io { error, .. } => diags.push(
                            Diagnostic::new(
                                Code::MissingMap,
                                span,
                                format!("map `{map_name}` cannot be read: {error}"),
                            )
                            .label("unreadable map"),
                        ),
                        MapError::Invalid {
                            source,
                            diagnostics,
                            related: more,
                        } => {
                            diags.push(
                                Diagnostic::new(
                                    Code::InvalidMap,
                                    span,
                                    format!(
                                        "map `{map_name}` is invalid ({} problem{} in {})",
                                        diagnostics.len(),
                                        if diagnostics.len() == 1 { "" } else { "s" },
                                        source.path
                                    ),
                                )
                                .label("this map")
                                .help("fix the map file; its diagnostics are listed separately"),
                            );
                            related.push(FileReport {
                                path: source.path.clone(),
                                text: source.text.clone(),
                                diagnostics: diagnostics.clone(),
                            });
                            related.extend(more.iter().cloned());
                        }
                    }
                }
            },
        }
    }

    let mut references = Vec::new();
    let mut mission = None;
    if let Some(map) = &map_arc {
        let mut r = resolve::Resolver::new(map);
        r.clauses(&clauses);
        let mut all_constraints = constraint_clauses.clone();
        if let Some(b) = budget_clause {
            all_constraints.push(b);
        }
        r.clauses(&all_constraints);
        r.check();
        let (resolved, d) = r.finish();
        // Without a task, "no objective" only repeats `missing-field`.
        diags.extend(
            d.into_iter()
                .filter(|x| doc.task.is_some() || x.code != Code::NoObjective),
        );
        references = resolved.references;
        if !diags.iter().any(Diagnostic::is_error) {
            let name = doc.name.as_ref().map(|n| n.value.clone()).unwrap_or_else(|| {
                Path::new(path)
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "mission".into())
            });
            let task = doc
                .task
                .as_ref()
                .map(|t| Spanned::new(t.text.clone(), t.span))
                .unwrap_or(Spanned::new(String::new(), Span::default()));
            mission = Some(Mission {
                ir_version: ir::IR_VERSION,
                name,
                source: SourceFile {
                    path: path.to_string(),
                    text: text.clone(),
                },
                map: ir::MapBinding {
                    name: map.name.clone(),
                    path: map.source.path.clone(),
                    span: map_span,
                },
                task,
                objectives: resolved.objectives,
                constraints: resolved.constraints,
                localization: ir::Localization {
                    gps_cost,
                    gps_cost_span: doc.gps_cost.as_ref().map(|c| c.span),
                },
                policy,
            });
        }
    }
    // Every span points into the text, whatever the offset mapping did
    // (fuzzing found a folded scalar whose mapping ran past the file's end).
    for d in &mut diags {
        for l in &mut d.labels {
            l.span = l.span.clamp_to(&text);
        }
    }
    for r in &mut references {
        r.span = r.span.clamp_to(&text);
    }
    diags.sort_by_key(|d| (d.primary_span().start, d.severity != Severity::Error));
    Checked {
        report: FileReport {
            path: path.to_string(),
            text,
            diagnostics: diags,
        },
        related,
        mission,
        map: map_arc,
        references,
    }
}

/// Reads and checks a mission file. An unreadable file is an `Err` (exit
/// code 2), not a diagnostic.
pub fn check_file(path: &Path, opts: &CheckOptions, maps: &mut MapCache) -> std::io::Result<Checked> {
    let meta = std::fs::metadata(path)?;
    let display = path.display().to_string();
    if meta.len() > document::MAX_MISSION_BYTES as u64 {
        // Do not read a huge file into memory just to refuse it.
        let d = Diagnostic::new(
            Code::InputTooLarge,
            Span::point(0),
            format!(
                "the file is {} bytes; a mission may be at most {} bytes",
                meta.len(),
                document::MAX_MISSION_BYTES
            ),
        )
        .label("file starts here")
        .help("check that this is the mission file you meant");
        return Ok(Checked {
            report: FileReport {
                path: display,
                text: String::new(),
                diagnostics: vec![d],
            },
            related: Vec::new(),
            mission: None,
            map: None,
            references: Vec::new(),
        });
    }
    let bytes = std::fs::read(path)?;
    Ok(check_source(&display, &bytes, path.parent(), opts, maps))
}

/// Mission files under `path` (itself if it is not a folder: a file, or
/// a stream such as `/dev/stdin` or a shell's `<(…)`, whatever its name):
/// `.yaml`, `.yml`, `.mission`, sorted. A path that does not exist is
/// returned as it is, so reading it reports that.
pub fn collect_files(path: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    if !path.is_dir() {
        out.push(path.to_path_buf());
        return Ok(out);
    }
    let mut stack = vec![path.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir)? {
            let p = e?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p
                .extension()
                .is_some_and(|x| x == "yaml" || x == "yml" || x == "mission")
            {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}
