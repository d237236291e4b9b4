//! Resolution: AST clauses + a map → the typed IR. Names become geometry,
//! quantities become SI values with defaults filled in, and the semantic
//! checks run here: unknown and ambiguous landmarks, coordinates off the
//! map, unreachable goals, objectives that contradict constraints, budgets
//! no run can meet. Every diagnostic points at the clause or phrase that
//! caused it.

use super::ast::{self, Clause, ClauseKind, Place, PlaceKind, Quantity, Side, Unit};
use super::feasibility;
use super::ir::*;
use crate::diagnostic::{Code, Diagnostic, Severity};
use crate::map::geometry::{Shape, Vec2};
use crate::map::{Feature, FeatureKind, Lookup, Map};
use crate::source::Span;
use serde::Serialize;

/// A place in the mission text and what it resolved to (hover and
/// go-to-definition in the language server).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reference {
    pub span: Span,
    /// What it resolved to, in words with its geometry.
    pub description: String,
    /// The map features it names (canonical names).
    pub features: Vec<String>,
}

/// The resolver's output before assembly into a [`Mission`].
#[derive(Debug, Default)]
pub struct Resolved {
    pub objectives: Vec<Objective>,
    pub constraints: Vec<Constraint>,
    pub references: Vec<Reference>,
}

pub struct Resolver<'a> {
    map: &'a Map,
    pub diags: Vec<Diagnostic>,
    out: Resolved,
}

enum QuantityKind {
    Distance,
    Time,
    Speed,
}

fn fmt_m(v: f64) -> String {
    let s = format!("{v:.1}");
    s.strip_suffix(".0").map(str::to_string).unwrap_or(s)
}

fn describe_shape(s: &Shape) -> String {
    match s {
        Shape::Point { at } => format!("point ({}, {})", fmt_m(at.x), fmt_m(at.y)),
        Shape::Circle { center, radius } => {
            format!(
                "circle at ({}, {}), radius {} m",
                fmt_m(center.x),
                fmt_m(center.y),
                fmt_m(*radius)
            )
        }
        Shape::Polygon { points } => {
            let b = crate::map::geometry::Aabb::of_points(points);
            format!(
                "area x {}–{} m, y {}–{} m",
                fmt_m(b.min.x),
                fmt_m(b.max.x),
                fmt_m(b.min.y),
                fmt_m(b.max.y)
            )
        }
    }
}

impl<'a> Resolver<'a> {
    pub fn new(map: &'a Map) -> Self {
        Resolver {
            map,
            diags: Vec::new(),
            out: Resolved::default(),
        }
    }

    fn error(&mut self, d: Diagnostic) {
        self.diags.push(d);
    }

    // ------------------------------------------------------------ quantities

    fn quantity(&mut self, q: &Quantity, kind: QuantityKind, what: &str, max: f64) -> Option<f64> {
        let (unit_ok, factor, default_unit, expected) = match (kind, q.unit) {
            (QuantityKind::Distance, Some(Unit::Metre)) => (true, 1.0, "", "a distance (m, km)"),
            (QuantityKind::Distance, Some(Unit::Kilometre)) => (true, 1000.0, "", "a distance (m, km)"),
            (QuantityKind::Distance, None) => (true, 1.0, "m", "a distance (m, km)"),
            (QuantityKind::Distance, Some(_)) => (false, 1.0, "", "a distance (m, km)"),
            (QuantityKind::Time, Some(Unit::Second)) => (true, 1.0, "", "a duration (s, min, h)"),
            (QuantityKind::Time, Some(Unit::Minute)) => (true, 60.0, "", "a duration (s, min, h)"),
            (QuantityKind::Time, Some(Unit::Hour)) => (true, 3600.0, "", "a duration (s, min, h)"),
            (QuantityKind::Time, None) => (true, 1.0, "s", "a duration (s, min, h)"),
            (QuantityKind::Time, Some(_)) => (false, 1.0, "", "a duration (s, min, h)"),
            (QuantityKind::Speed, Some(Unit::MetrePerSecond)) => (true, 1.0, "", "a speed (m/s, kn)"),
            (QuantityKind::Speed, Some(Unit::Knot)) => (true, 0.514_444, "", "a speed (m/s, kn)"),
            (QuantityKind::Speed, None) => (true, 1.0, "m/s", "a speed (m/s, kn)"),
            (QuantityKind::Speed, Some(_)) => (false, 1.0, "", "a speed (m/s, kn)"),
        };
        if !unit_ok {
            let u = q.unit.map(Unit::as_str).unwrap_or("");
            self.error(
                Diagnostic::new(
                    Code::WrongUnit,
                    q.span,
                    format!("{what} must be {expected}, but `{u}` is not"),
                )
                .label(format!("`{u}` does not measure {what}"))
                .help(format!("write {what} as {expected}")),
            );
            return None;
        }
        if !default_unit.is_empty() {
            self.diags.push(
                Diagnostic::new(
                    Code::MissingUnit,
                    q.span,
                    format!("{what} has no unit; assuming {default_unit}"),
                )
                .label(format!("read as {} {default_unit}", fmt_m(q.value)))
                .help(format!("write the unit, e.g. `{} {default_unit}`", fmt_m(q.value))),
            );
        }
        let v = q.value * factor;
        if !v.is_finite() || v <= 0.0 || v > max {
            self.error(
                Diagnostic::new(
                    Code::InvalidQuantity,
                    q.span,
                    format!("{what} must be positive and at most {}, found {}", fmt_m(max), fmt_m(v)),
                )
                .label("out of range")
                .help(format!("write {what} greater than 0 and at most {}", fmt_m(max))),
            );
            return None;
        }
        Some(v)
    }

    // ---------------------------------------------------------------- places

    fn check_in_map(&mut self, p: Vec2, span: Span, written: &str) -> Option<Vec2> {
        let e = self.map.extent();
        if !p.is_finite() || p.x < 0.0 || p.y < 0.0 || p.x > e.x || p.y > e.y {
            self.error(
                Diagnostic::new(Code::OutOfMap, span, format!("{written} is outside the map `{}`", self.map.name))
                    .label(format!("the map spans x 0–{} m and y 0–{} m", fmt_m(e.x), fmt_m(e.y)))
                    .help("coordinates are metres east and north of the map's south-west corner; latitude/longitude need a `°` or N/E/S/W"),
            );
            return None;
        }
        Some(p)
    }

    fn point_of(&mut self, place: &Place) -> Option<Vec2> {
        match place.kind {
            PlaceKind::Xy { x, y } => {
                self.check_in_map(Vec2::new(x, y), place.span, &format!("({}, {})", fmt_m(x), fmt_m(y)))
            }
            PlaceKind::LatLon { lat, lon } => {
                if !(lat.is_finite() && lon.is_finite() && lat.abs() <= 90.0 && lon.abs() <= 180.0) {
                    self.error(
                        Diagnostic::new(
                            Code::InvalidQuantity,
                            place.span,
                            format!("({lat}, {lon}) is not a latitude/longitude"),
                        )
                        .label("latitude must be within ±90°, longitude within ±180°")
                        .help("write `(lat, lon)` in decimal degrees, e.g. `(25.7563°, -80.3739°)`"),
                    );
                    return None;
                }
                let p = self.map.frame().to_local(crate::map::geo::LatLon { lat, lon });
                self.check_in_map(p, place.span, &format!("({lat}°, {lon}°)"))
            }
            _ => None,
        }
    }

    /// A named feature, or a diagnostic.
    fn feature(&mut self, name: &str, span: Span, need_one: bool) -> Option<Vec<&'a Feature>> {
        match self.map.lookup(name) {
            Lookup::Feature(f) => Some(vec![f]),
            Lookup::Group { name: g, members } => {
                if need_one {
                    let (names, list) = candidate_names(&members);
                    self.error(
                        Diagnostic::new(
                            Code::AmbiguousLandmark,
                            span,
                            format!("`{name}` names {} {g}; this instruction needs one", members.len()),
                        )
                        .label(format!("{} candidates", members.len()))
                        .help(format!("name one of them: {list}"))
                        .candidates(names),
                    );
                    None
                } else {
                    Some(members)
                }
            }
            Lookup::Ambiguous(members) => {
                let (names, list) = candidate_names(&members);
                self.error(
                    Diagnostic::new(
                        Code::AmbiguousLandmark,
                        span,
                        format!(
                            "`{name}` could be any of {} features of map `{}`",
                            members.len(),
                            self.map.name
                        ),
                    )
                    .label(format!("matches {}", names.join(", ")))
                    .help(format!("say which one: {list}"))
                    .candidates(names),
                );
                None
            }
            Lookup::NotFound { suggestions } => {
                let mut d = Diagnostic::new(
                    Code::UnknownLandmark,
                    span,
                    format!("map `{}` has no landmark or region called `{name}`", self.map.name),
                )
                .label("unknown name")
                .suggest(suggestions.clone());
                if suggestions.is_empty() {
                    let mut names: Vec<String> = self.map.features.iter().map(|f| format!("`{}`", f.name)).collect();
                    names.sort();
                    d = d.help(if names.is_empty() {
                        format!(
                            "map `{}` names no landmarks: give a place as coordinates, (x, y) in metres",
                            self.map.name
                        )
                    } else {
                        format!("the map's landmarks are {}", names.join(", "))
                    });
                }
                self.error(d);
                None
            }
        }
    }

    /// "the start" (and its paraphrases, where the map names no place so):
    /// where the mission starts, as its `Start at …` clause put it, when an
    /// earlier clause did.
    fn mission_start(&mut self, span: Span) -> Option<Target> {
        let start = self.out.objectives.iter().rev().find_map(|o| match &o.kind {
            ObjectiveKind::Start { at } => Some(at.clone()),
            _ => None,
        });
        match start {
            Some(t) => {
                let what = match &t.name {
                    Some(n) => format!("`{n}`"),
                    None => format!("({}, {})", fmt_m(t.point.x), fmt_m(t.point.y)),
                };
                self.record(
                    span,
                    format!("the mission's start: {what}"),
                    t.name.iter().cloned().collect(),
                );
                Some(t)
            }
            None => {
                self.error(
                    Diagnostic::new(
                        Code::UnknownLandmark,
                        span,
                        "the mission does not say where it starts".to_string(),
                    )
                    .label("no `Start at …` before this")
                    .help("begin the task with where it starts, e.g. `Start at the dock, …, then return to the start.`, or name the place itself"),
                );
                None
            }
        }
    }

    fn record(&mut self, span: Span, description: String, features: Vec<String>) {
        self.out.references.push(Reference {
            span,
            description,
            features,
        });
    }

    fn approach_point(&self, f: &Feature) -> Vec2 {
        if let Some(b) = f.berth {
            return b;
        }
        let c = f.shape.center();
        match f.kind {
            FeatureKind::Region => nearest_navigable(self.map, c),
            k if k.is_obstacle() => {
                let r = f.shape.bounding_radius() + AVOID_DISTANCE_M;
                let toward = self.map.water_box().center() - c;
                let a0 = if toward.norm() > 1e-6 {
                    toward.y.atan2(toward.x)
                } else {
                    0.0
                };
                for i in 0..16 {
                    // 0, +1, -1, +2, -2 ... eighths of a half turn away from the lake centre
                    let k = if i % 2 == 0 {
                        (i / 2) as f64
                    } else {
                        -(((i + 1) / 2) as f64)
                    };
                    let p = c + Vec2::from_angle(a0 + k * std::f64::consts::PI / 8.0) * r;
                    if self.map.is_navigable(p) {
                        return p;
                    }
                }
                nearest_navigable(self.map, c)
            }
            _ => nearest_navigable(self.map, c),
        }
    }

    /// A place to go to.
    fn target(&mut self, place: &Place) -> Option<Target> {
        match &place.kind {
            PlaceKind::Xy { .. } | PlaceKind::LatLon { .. } => {
                let p = self.point_of(place)?;
                self.record(
                    place.span,
                    format!("map point ({}, {})", fmt_m(p.x), fmt_m(p.y)),
                    vec![],
                );
                Some(Target {
                    name: None,
                    kind: None,
                    point: p,
                    shape: Shape::Point { at: p },
                })
            }
            PlaceKind::Landmark { name }
                if names_the_start(name) && matches!(self.map.lookup(name), Lookup::NotFound { .. }) =>
            {
                self.mission_start(place.span)
            }
            PlaceKind::Landmark { name } => {
                let f = self.feature(name, place.span, true)?[0];
                let point = self.approach_point(f);
                self.record(
                    place.span,
                    format!("{} `{}`: {}", f.kind.as_str(), f.name, describe_shape(&f.shape)),
                    vec![f.name.clone()],
                );
                Some(Target {
                    name: Some(f.name.clone()),
                    kind: Some(f.kind),
                    point,
                    shape: f.shape.clone(),
                })
            }
            _ => {
                let region = self.region(place)?;
                let point = nearest_navigable(self.map, region.shape.center());
                Some(Target {
                    name: Some(region.name.clone()),
                    kind: Some(FeatureKind::Region),
                    point,
                    shape: region.shape,
                })
            }
        }
    }

    fn water_rect(&self, north: Option<bool>, east: Option<bool>) -> Shape {
        let b = self.map.water_box();
        let c = b.center();
        let (y0, y1) = match north {
            Some(true) => (c.y, b.max.y),
            Some(false) => (b.min.y, c.y),
            None => (b.min.y, b.max.y),
        };
        let (x0, x1) = match east {
            Some(true) => (c.x, b.max.x),
            Some(false) => (b.min.x, c.x),
            None => (b.min.x, b.max.x),
        };
        Shape::Polygon {
            points: vec![
                Vec2::new(x0, y0),
                Vec2::new(x1, y0),
                Vec2::new(x1, y1),
                Vec2::new(x0, y1),
            ],
        }
    }

    /// An area (explore, stay within, no GPS in, near).
    fn region(&mut self, place: &Place) -> Option<Region> {
        let region = match &place.kind {
            PlaceKind::Quadrant { north, east } => {
                let name = format!(
                    "{}-{} quadrant",
                    if *north { "north" } else { "south" },
                    if *east { "east" } else { "west" }
                );
                Region {
                    name,
                    shape: self.water_rect(Some(*north), Some(*east)),
                }
            }
            PlaceKind::Half { side } => {
                let shape = match side {
                    Side::North => self.water_rect(Some(true), None),
                    Side::South => self.water_rect(Some(false), None),
                    Side::East => self.water_rect(None, Some(true)),
                    Side::West => self.water_rect(None, Some(false)),
                };
                Region {
                    name: format!("{} half", side.as_str()),
                    shape,
                }
            }
            PlaceKind::AreaAround { radius, center } => {
                let r = match radius {
                    Some(q) => self.quantity(q, QuantityKind::Distance, "the radius", 10_000.0)?,
                    None => AREA_AROUND_RADIUS_M,
                };
                let (c, extra, name) = match &center.kind {
                    PlaceKind::Landmark { name } => {
                        let fs = self.feature(name, center.span, true)?;
                        let f = fs[0];
                        self.record(
                            center.span,
                            format!("{} `{}`: {}", f.kind.as_str(), f.name, describe_shape(&f.shape)),
                            vec![f.name.clone()],
                        );
                        (f.shape.center(), f.shape.bounding_radius(), f.name.clone())
                    }
                    PlaceKind::Xy { .. } | PlaceKind::LatLon { .. } => {
                        let p = self.point_of(center)?;
                        (p, 0.0, format!("({}, {})", fmt_m(p.x), fmt_m(p.y)))
                    }
                    _ => {
                        self.error(
                            Diagnostic::new(
                                Code::ExpectedRegion,
                                center.span,
                                "the area around a region is not defined",
                            )
                            .label("expected a landmark or a coordinate")
                            .help("write `the area around the dock` or `within 15 m of (40, 25)`"),
                        );
                        return None;
                    }
                };
                let name = if radius.is_some() {
                    format!("within {} m of {name}", fmt_m(r))
                } else {
                    format!("area around {name}")
                };
                Region {
                    name,
                    shape: Shape::Circle {
                        center: c,
                        radius: r + extra,
                    },
                }
            }
            PlaceKind::Landmark { name } => {
                let f = self.feature(name, place.span, true)?[0];
                if f.kind != FeatureKind::Region {
                    self.error(
                        Diagnostic::new(
                            Code::ExpectedRegion,
                            place.span,
                            format!("`{}` is a {}, not an area", f.name, f.kind.as_str()),
                        )
                        .label("expected an area")
                        .help(format!("write `the area around the {}`, a quadrant or a half", f.name)),
                    );
                    return None;
                }
                Region {
                    name: f.name.clone(),
                    shape: f.shape.clone(),
                }
            }
            PlaceKind::Xy { .. } | PlaceKind::LatLon { .. } => {
                self.point_of(place)?;
                self.error(
                    Diagnostic::new(Code::ExpectedRegion, place.span, "a coordinate is a point, not an area")
                        .label("expected an area")
                        .help("write `the area around (x, y)` or `within 10 m of (x, y)`"),
                );
                return None;
            }
            PlaceKind::Perimeter => {
                self.error(
                    Diagnostic::new(Code::ExpectedRegion, place.span, "the perimeter is a path, not an area")
                        .label("expected an area")
                        .help("follow it with `go around the perimeter`, or name a quadrant or half"),
                );
                return None;
            }
        };
        self.record(
            place.span,
            format!("{}: {}", region.name, describe_shape(&region.shape)),
            vec![],
        );
        Some(region)
    }

    /// Something to keep away from.
    fn area(&mut self, place: &Place) -> Option<Area> {
        match &place.kind {
            PlaceKind::Landmark { name } => {
                let fs = self.feature(name, place.span, false)?;
                let names: Vec<String> = fs.iter().map(|f| f.name.clone()).collect();
                let desc = if fs.len() == 1 {
                    format!(
                        "{} `{}`: {}",
                        fs[0].kind.as_str(),
                        fs[0].name,
                        describe_shape(&fs[0].shape)
                    )
                } else {
                    format!("{} features: {}", fs.len(), names.join(", "))
                };
                self.record(place.span, desc, names.clone());
                let canonical = if fs.len() == 1 {
                    fs[0].name.clone()
                } else {
                    crate::map::normalize_name(name)
                };
                Some(Area {
                    name: canonical,
                    shapes: fs.iter().map(|f| f.shape.clone()).collect(),
                })
            }
            PlaceKind::Xy { .. } | PlaceKind::LatLon { .. } => {
                let p = self.point_of(place)?;
                Some(Area {
                    name: format!("({}, {})", fmt_m(p.x), fmt_m(p.y)),
                    shapes: vec![Shape::Point { at: p }],
                })
            }
            _ => {
                let r = self.region(place)?;
                Some(Area {
                    name: r.name,
                    shapes: vec![r.shape],
                })
            }
        }
    }

    // --------------------------------------------------------------- clauses

    fn objective(&mut self, kind: ObjectiveKind, span: Span) {
        self.out.objectives.push(Objective { kind, span });
    }

    fn constraint(&mut self, kind: ConstraintKind, span: Span) {
        self.out.constraints.push(Constraint { kind, span });
    }

    /// "go around the perimeter" (also reached as a circle around `the
    /// perimeter`).
    fn perimeter(&mut self, direction: Option<ast::Direction>, clearance: Option<&Quantity>, span: Span) {
        let off = match clearance {
            Some(q) => self.quantity(q, QuantityKind::Distance, "the offset from the shore", 1_000.0),
            None => Some(PERIMETER_OFFSET_M),
        };
        if let Some(offset_m) = off {
            self.objective(ObjectiveKind::Perimeter { direction, offset_m }, span);
        }
    }

    /// Resolves clauses in order. Objectives written as constraints keep
    /// their place after the task's objectives.
    pub fn clauses(&mut self, clauses: &[Clause]) {
        let mut deferred_end: Vec<Objective> = Vec::new();
        for c in clauses {
            self.clause(c, &mut deferred_end);
        }
        self.out.objectives.extend(deferred_end);
    }

    fn clause(&mut self, c: &Clause, deferred_end: &mut Vec<Objective>) {
        let span = c.span;
        match &c.kind {
            ClauseKind::StartEnd { place } => {
                if let Some(t) = self.target(place) {
                    self.objective(ObjectiveKind::Start { at: t.clone() }, span);
                    deferred_end.push(Objective {
                        kind: ObjectiveKind::End { at: t },
                        span,
                    });
                }
            }
            ClauseKind::Start { place } => {
                if let Some(t) = self.target(place) {
                    self.objective(ObjectiveKind::Start { at: t }, span);
                }
            }
            ClauseKind::End { place } => {
                if let Some(t) = self.target(place) {
                    self.objective(ObjectiveKind::End { at: t }, span);
                }
            }
            ClauseKind::Visit { place, tolerance } => {
                let tol = match tolerance {
                    Some(q) => self.quantity(q, QuantityKind::Distance, "the tolerance", 100.0),
                    None => Some(GOAL_TOLERANCE_M),
                };
                if let (Some(t), Some(tolerance_m)) = (self.target(place), tol) {
                    self.objective(ObjectiveKind::Visit { target: t, tolerance_m }, span);
                }
            }
            ClauseKind::Circle {
                place,
                direction,
                clearance,
            } => {
                if place.kind == PlaceKind::Perimeter {
                    self.perimeter(*direction, clearance.as_ref(), span);
                    return;
                }
                let cl = match clearance {
                    Some(q) => self.quantity(q, QuantityKind::Distance, "the clearance", 1_000.0),
                    None => Some(CIRCLE_CLEARANCE_M),
                };
                if let (Some(t), Some(clearance_m)) = (self.target(place), cl) {
                    self.objective(
                        ObjectiveKind::Circumnavigate {
                            around: t,
                            direction: *direction,
                            clearance_m,
                        },
                        span,
                    );
                }
            }
            ClauseKind::Perimeter { direction, clearance } => self.perimeter(*direction, clearance.as_ref(), span),
            ClauseKind::Explore { place } => {
                if let Some(region) = self.region(place) {
                    self.objective(ObjectiveKind::Explore { region }, span);
                }
            }
            ClauseKind::GpsBudget { count } => {
                let v = count.value;
                if !v.is_finite() || v < 0.0 || v.fract() != 0.0 || v > 100_000.0 {
                    self.error(
                        Diagnostic::new(
                            Code::InvalidQuantity,
                            count.span,
                            format!(
                                "the number of GPS fixes must be a whole number from 0 to 100000, found {}",
                                fmt_m(v)
                            ),
                        )
                        .label("not a count")
                        .help("write a whole number, e.g. `use GPS at most 5 times`"),
                    );
                } else {
                    self.constraint(ConstraintKind::GpsBudget { max_fixes: v as u32 }, span);
                }
            }
            ClauseKind::NoGps { place } => {
                if let Some(region) = self.region(place) {
                    self.constraint(ConstraintKind::NoGpsIn { region }, span);
                }
            }
            ClauseKind::KeepDistance { distance, place } => {
                let d = self.quantity(distance, QuantityKind::Distance, "the distance", 10_000.0);
                if let (Some(from), Some(distance_m)) = (self.area(place), d) {
                    self.constraint(ConstraintKind::KeepDistance { from, distance_m }, span);
                }
            }
            ClauseKind::Avoid { place, margin } => {
                let d = match margin {
                    Some(q) => self.quantity(q, QuantityKind::Distance, "the margin", 10_000.0),
                    None => Some(AVOID_DISTANCE_M),
                };
                if let (Some(area), Some(distance_m)) = (self.area(place), d) {
                    self.constraint(ConstraintKind::Avoid { area, distance_m }, span);
                }
            }
            ClauseKind::StayWithin { place } => {
                if let Some(region) = self.region(place) {
                    self.constraint(ConstraintKind::StayWithin { region }, span);
                }
            }
            ClauseKind::TimeLimit { limit } => {
                if let Some(seconds) = self.quantity(limit, QuantityKind::Time, "the time limit", 86_400.0) {
                    self.constraint(ConstraintKind::TimeLimit { seconds }, span);
                }
            }
            ClauseKind::SpeedLimit { speed, near } => {
                let v = self.quantity(speed, QuantityKind::Speed, "the speed limit", 20.0);
                let area = match near {
                    Some(p) => match self.area(p) {
                        Some(a) => Some((
                            a,
                            if matches!(
                                p.kind,
                                PlaceKind::Landmark { .. } | PlaceKind::Xy { .. } | PlaceKind::LatLon { .. }
                            ) {
                                NEAR_RADIUS_M
                            } else {
                                0.0
                            },
                        )),
                        None => return,
                    },
                    None => None,
                };
                if let Some(max_mps) = v {
                    let (near, within_m) = match area {
                        Some((a, r)) => (Some(a), r),
                        None => (None, 0.0),
                    };
                    self.constraint(
                        ConstraintKind::SpeedLimit {
                            max_mps,
                            near,
                            within_m,
                        },
                        span,
                    );
                }
            }
        }
    }

    /// Cross-checks objectives against the map and the constraints.
    pub fn check(&mut self) {
        let grid = self.map.nav_grid();
        let start = self.out.objectives.iter().find_map(|o| match &o.kind {
            ObjectiveKind::Start { at } => Some(at.point),
            _ => None,
        });
        let origin = start.or_else(|| self.out.objectives.iter().find_map(|o| goal_point(&o.kind)));
        let reach = origin.map(|o| grid.reachable_from(o));
        let objectives = self.out.objectives.clone();
        for o in &objectives {
            let Some(p) = goal_point(&o.kind) else { continue };
            if !self.map.is_navigable(p) {
                let what = self
                    .map
                    .features
                    .iter()
                    .find(|f| f.kind.is_obstacle() && f.shape.contains(p))
                    .map(|f| format!("inside the {}", f.name))
                    .unwrap_or_else(|| "on land".to_string());
                self.error(
                    Diagnostic::new(
                        Code::Unreachable,
                        o.span,
                        format!("the goal ({}, {}) lies {what}", fmt_m(p.x), fmt_m(p.y)),
                    )
                    .label("no boat can reach this goal")
                    .help("move the goal into open water"),
                );
            } else if let Some(reach) = &reach
                && !grid.is_reachable(reach, p)
            {
                self.error(
                    Diagnostic::new(
                        Code::Unreachable,
                        o.span,
                        format!(
                            "the goal ({}, {}) is in water not connected to where the mission starts",
                            fmt_m(p.x),
                            fmt_m(p.y)
                        ),
                    )
                    .label("enclosed")
                    .help("choose a goal in the same body of water as the start"),
                );
            }
        }
        let constraints = self.out.constraints.clone();
        for c in &constraints {
            for o in &objectives {
                if let Some(d) = conflict(self.map, &o.kind, &c.kind) {
                    self.error(
                        Diagnostic::new(Code::Conflict, o.span, d)
                            .label("this objective")
                            .secondary(c.span, "contradicts this constraint")
                            .help("drop or narrow one of the two"),
                    );
                }
            }
        }
        for d in feasibility::check(self.map, &objectives, &constraints) {
            self.error(d);
        }
        if objectives.is_empty() && !constraints.is_empty() {
            let span = constraints[0].span;
            self.diags.push(
                Diagnostic::new(
                    Code::NoObjective,
                    span,
                    "the mission constrains the boat but gives it no objective",
                )
                .label("only constraints")
                .help("add an objective such as `go to (90, 90)`; evaluation pairs such tasks with a transit goal")
                .severity(Severity::Warning),
            );
        }
    }

    pub fn finish(self) -> (Resolved, Vec<Diagnostic>) {
        (self.out, self.diags)
    }
}

/// The canonical names of candidate features, and them as "`the a`, `the b`
/// or `the c`" for a help line.
fn candidate_names(members: &[&Feature]) -> (Vec<String>, String) {
    let names: Vec<String> = members.iter().map(|f| f.name.clone()).collect();
    let quoted: Vec<String> = names.iter().map(|n| format!("`the {n}`")).collect();
    (names, crate::diagnostic::join_or(&quoted))
}

/// The point an objective must reach, if it has one.
pub fn goal_point(k: &ObjectiveKind) -> Option<Vec2> {
    match k {
        ObjectiveKind::Start { at } | ObjectiveKind::End { at } => Some(at.point),
        ObjectiveKind::Visit { target, .. } => Some(target.point),
        _ => None,
    }
}

fn conflict(map: &Map, o: &ObjectiveKind, c: &ConstraintKind) -> Option<String> {
    let goal = goal_point(o);
    match c {
        ConstraintKind::Avoid { area, distance_m } | ConstraintKind::KeepDistance { from: area, distance_m } => {
            if let Some(p) = goal {
                let d = area.signed_distance(p);
                if d < *distance_m {
                    return Some(format!(
                        "the goal ({}, {}) is {} m from `{}`, but the mission keeps {} m away from it",
                        fmt_m(p.x),
                        fmt_m(p.y),
                        fmt_m(d.max(0.0)),
                        area.name,
                        fmt_m(*distance_m)
                    ));
                }
            }
            let path = path_samples(map, o);
            if let Some((p, d)) = path
                .iter()
                .map(|&p| (p, area.signed_distance(p)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|(_, d)| *d < *distance_m)
            {
                return Some(format!(
                    "the path of this objective passes {} m from `{}` near ({}, {}), but the mission keeps {} m away from it",
                    fmt_m(d.max(0.0)),
                    area.name,
                    fmt_m(p.x),
                    fmt_m(p.y),
                    fmt_m(*distance_m)
                ));
            }
            if let ObjectiveKind::Explore { region } = o
                && area.signed_distance(region.shape.center()) < 0.0
                && region.shape.area() <= area.shapes.iter().map(Shape::area).sum::<f64>()
            {
                return Some(format!(
                    "`{}` lies inside `{}`, which the mission avoids",
                    region.name, area.name
                ));
            }
            None
        }
        ConstraintKind::StayWithin { region } => {
            let outside = goal
                .into_iter()
                .chain(path_samples(map, o))
                .find(|p| !region.shape.contains(*p))?;
            Some(format!(
                "this objective goes to ({}, {}), outside `{}`, where the mission must stay",
                fmt_m(outside.x),
                fmt_m(outside.y),
                region.name
            ))
        }
        _ => None,
    }
}

/// Points along the path an objective follows (a circle around a
/// landmark, the shoreline offset inward), for conflict checks.
pub fn path_samples(map: &Map, o: &ObjectiveKind) -> Vec<Vec2> {
    match o {
        ObjectiveKind::Circumnavigate {
            around, clearance_m, ..
        } => {
            let c = around.shape.center();
            let r = around.shape.bounding_radius() + clearance_m;
            (0..64)
                .map(|k| c + Vec2::from_angle(k as f64 * std::f64::consts::TAU / 64.0) * r)
                .collect()
        }
        ObjectiveKind::Perimeter { offset_m, .. } => {
            let ccw = map.water.signed_area() > 0.0;
            let mut out = Vec::new();
            for (a, b) in map.water.edges() {
                let e = b - a;
                let len = e.norm();
                if len < 1e-9 {
                    continue;
                }
                // inward normal: left of the edge for a counter-clockwise outline
                let n = if ccw {
                    Vec2::new(-e.y, e.x)
                } else {
                    Vec2::new(e.y, -e.x)
                } * (1.0 / len);
                let steps = (len / 2.0).ceil() as usize;
                for k in 0..steps {
                    out.push(a + e * (k as f64 / steps as f64) + n * *offset_m);
                }
            }
            // Each edge's offset runs past the corner where it meets the
            // next edge's on the inside of every turn of the shore (a
            // convex lake turns that way at every vertex), and the samples
            // there lie closer than the offset to the next edge: the path
            // went past the corner and back (0.3–0.6 m on the lake, 13
            // reversals). The inner offset curve is where the shore is the
            // offset away, so those samples go; a lake too narrow for the
            // offset keeps them all.
            let kept: Vec<Vec2> = out
                .iter()
                .copied()
                .filter(|p| map.water.boundary_closest(*p).0 >= offset_m - 0.05)
                .collect();
            if kept.len() * 2 >= out.len() { kept } else { out }
        }
        _ => Vec::new(),
    }
}

/// The navigable point nearest to `p` (searching rings out to 30 m).
pub fn nearest_navigable(map: &Map, p: Vec2) -> Vec2 {
    if map.is_navigable(p) {
        return p;
    }
    for ring in 1..=60 {
        let r = ring as f64 * 0.5;
        for k in 0..32 {
            let q = p + Vec2::from_angle(k as f64 * std::f64::consts::TAU / 32.0) * r;
            if map.is_navigable(q) {
                return q;
            }
        }
    }
    p
}

/// Whether a written place name means the mission's own start ("the
/// start", "the starting point", "where it started"); the names are
/// written as `normalize_name` gives them.
fn names_the_start(name: &str) -> bool {
    const STARTS: [&str; 9] = [
        "start",
        "start point",
        "starting point",
        "start position",
        "starting position",
        "beginning",
        "where it started",
        "where it began",
        "where we started",
    ];
    STARTS.contains(&crate::map::normalize_name(name).as_str())
}
