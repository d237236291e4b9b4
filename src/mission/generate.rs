//! The mission generator: random missions over a map, as clauses and as
//! the text that says them, with random synonyms, connectives, articles
//! and sentence breaks. Training samples missions of the seven task types
//! of Table I; the CLIP dataset uses its phrases; the round-trip property
//! test checks that parsing the text gives back the same IR.
//!
//! Missions are built as AST clauses and resolved by the one resolver, so
//! the generator holds no second copy of name or geometry resolution.
//! Candidates that fail the semantic checks are rejected and redrawn.

use super::ast::*;
use super::ir::{ConstraintKind, ObjectiveKind};
use super::resolve::Resolver;
use crate::map::geometry::Vec2;
use crate::map::{FeatureKind, Map};
use crate::source::{Span, Spanned};
use rand::Rng;
use rand::seq::IndexedRandom;
use serde::Serialize;

/// The task types of Table I.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TaskType {
    Waypoint,
    Context,
    Avoid,
    Perimeter,
    Explore,
    Restricted,
    MultiGoal,
}

impl TaskType {
    pub const ALL: [TaskType; 7] = [
        TaskType::Waypoint,
        TaskType::Context,
        TaskType::Avoid,
        TaskType::Perimeter,
        TaskType::Explore,
        TaskType::Restricted,
        TaskType::MultiGoal,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            TaskType::Waypoint => "waypoint",
            TaskType::Context => "context",
            TaskType::Avoid => "avoid",
            TaskType::Perimeter => "perimeter",
            TaskType::Explore => "explore",
            TaskType::Restricted => "restricted",
            TaskType::MultiGoal => "multi-goal",
        }
    }
}

/// A generated mission: its clauses, its text, and the IR the clauses
/// resolve to.
#[derive(Clone, Debug)]
pub struct Generated {
    pub clauses: Vec<ClauseKind>,
    pub text: String,
    pub objectives: Vec<ObjectiveKind>,
    pub constraints: Vec<ConstraintKind>,
}

fn place(kind: PlaceKind) -> Place {
    Place {
        kind,
        span: Span::default(),
    }
}

fn qty(value: f64, unit: Unit) -> Quantity {
    Quantity {
        value,
        unit: Some(unit),
        span: Span::default(),
    }
}

/// A random open-water point on a 0.5 m grid with at least `clear` m of
/// clearance.
fn open_point<R: Rng>(map: &Map, rng: &mut R, clear: f64) -> Vec2 {
    let e = map.extent();
    for _ in 0..1000 {
        let p = Vec2::new(
            (rng.random_range(0.0..e.x) * 2.0).round() / 2.0,
            (rng.random_range(0.0..e.y) * 2.0).round() / 2.0,
        );
        if map.clearance(p) >= clear {
            return p;
        }
    }
    map.water.centroid()
}

fn landmark<R: Rng>(map: &Map, rng: &mut R, pred: impl Fn(FeatureKind) -> bool) -> Option<Place> {
    let fs: Vec<_> = map.features.iter().filter(|f| pred(f.kind)).collect();
    let f = fs.choose(rng)?;
    Some(place(PlaceKind::Landmark { name: f.name.clone() }))
}

/// Landmarks a boat can go around (a dock stands on the shore).
fn circlable(k: FeatureKind) -> bool {
    k.is_obstacle() && k != FeatureKind::Dock
}

fn region<R: Rng>(map: &Map, rng: &mut R) -> Place {
    match rng.random_range(0..3) {
        0 => place(PlaceKind::Quadrant {
            north: rng.random(),
            east: rng.random(),
        }),
        1 => place(PlaceKind::Half {
            side: *[Side::North, Side::South, Side::East, Side::West]
                .choose(rng)
                .unwrap_or(&Side::North),
        }),
        _ => {
            let center = landmark(map, rng, |_| true).unwrap_or_else(|| place(PlaceKind::Xy { x: 50.0, y: 50.0 }));
            let radius = rng
                .random_bool(0.5)
                .then(|| qty(*[8.0, 10.0, 12.5, 15.0].choose(rng).unwrap_or(&10.0), Unit::Metre));
            place(PlaceKind::AreaAround {
                radius,
                center: Box::new(center),
            })
        }
    }
}

fn point_place<R: Rng>(map: &Map, rng: &mut R) -> Place {
    let p = open_point(map, rng, 4.0);
    place(PlaceKind::Xy { x: p.x, y: p.y })
}

fn goal<R: Rng>(map: &Map, rng: &mut R) -> Place {
    if rng.random_bool(0.5) {
        point_place(map, rng)
    } else {
        landmark(map, rng, |_| true).unwrap_or_else(|| point_place(map, rng))
    }
}

fn objective<R: Rng>(map: &Map, rng: &mut R) -> ClauseKind {
    match rng.random_range(0..4) {
        0 => ClauseKind::Visit {
            place: goal(map, rng),
            tolerance: rng.random_bool(0.2).then(|| qty(2.0, Unit::Metre)),
        },
        1 => match landmark(map, rng, circlable) {
            Some(p) => ClauseKind::Circle {
                place: p,
                direction: [None, Some(Direction::Clockwise), Some(Direction::CounterClockwise)]
                    .choose(rng)
                    .copied()
                    .flatten(),
                clearance: rng.random_bool(0.3).then(|| qty(6.0, Unit::Metre)),
            },
            None => ClauseKind::Perimeter {
                direction: None,
                clearance: None,
            },
        },
        2 => ClauseKind::Explore {
            place: region(map, rng),
        },
        _ => ClauseKind::Perimeter {
            direction: rng.random_bool(0.3).then_some(Direction::Clockwise),
            clearance: None,
        },
    }
}

fn constraint<R: Rng>(map: &Map, rng: &mut R) -> ClauseKind {
    match rng.random_range(0..7) {
        0 => ClauseKind::Avoid {
            place: landmark(map, rng, |k| k.is_obstacle()).unwrap_or_else(|| region(map, rng)),
            margin: None,
        },
        1 => ClauseKind::Avoid {
            place: region(map, rng),
            margin: rng.random_bool(0.3).then(|| qty(4.0, Unit::Metre)),
        },
        2 => ClauseKind::KeepDistance {
            distance: qty(*[2.0, 3.0, 4.0].choose(rng).unwrap_or(&3.0), Unit::Metre),
            place: landmark(map, rng, |k| k.is_obstacle()).unwrap_or_else(|| region(map, rng)),
        },
        3 => ClauseKind::NoGps {
            place: region(map, rng),
        },
        4 => ClauseKind::GpsBudget {
            count: Spanned::new(rng.random_range(10..40) as f64, Span::default()),
        },
        5 => ClauseKind::TimeLimit {
            limit: if rng.random_bool(0.5) {
                qty(rng.random_range(20..40) as f64, Unit::Minute)
            } else {
                qty(rng.random_range(1800..3600) as f64, Unit::Second)
            },
        },
        _ => ClauseKind::SpeedLimit {
            speed: qty(*[0.5, 1.0, 1.5].choose(rng).unwrap_or(&1.0), Unit::MetrePerSecond),
            near: landmark(map, rng, |_| true),
        },
    }
}

fn start_place<R: Rng>(map: &Map, rng: &mut R) -> Place {
    landmark(map, rng, |k| k == FeatureKind::Dock).unwrap_or_else(|| point_place(map, rng))
}

/// Clauses of one mission of the given task type.
fn clauses_of<R: Rng>(map: &Map, rng: &mut R, t: TaskType) -> Vec<ClauseKind> {
    let mut v = match t {
        TaskType::Waypoint => vec![ClauseKind::Visit {
            place: point_place(map, rng),
            tolerance: None,
        }],
        TaskType::Context => {
            let p = landmark(map, rng, |_| true).unwrap_or_else(|| point_place(map, rng));
            vec![ClauseKind::Visit {
                place: p,
                tolerance: None,
            }]
        }
        TaskType::Avoid => {
            let a = landmark(map, rng, |k| k.is_obstacle()).unwrap_or_else(|| region(map, rng));
            let g = point_place(map, rng);
            vec![
                ClauseKind::Visit {
                    place: g,
                    tolerance: None,
                },
                ClauseKind::Avoid { place: a, margin: None },
            ]
        }
        TaskType::Perimeter => match landmark(map, rng, circlable) {
            Some(p) if rng.random_bool(0.7) => vec![ClauseKind::Circle {
                place: p,
                direction: None,
                clearance: None,
            }],
            _ => vec![ClauseKind::Perimeter {
                direction: None,
                clearance: None,
            }],
        },
        TaskType::Explore => vec![ClauseKind::Explore {
            place: region(map, rng),
        }],
        TaskType::Restricted => {
            let g = goal(map, rng);
            let r = region(map, rng);
            vec![
                ClauseKind::Visit {
                    place: g,
                    tolerance: None,
                },
                ClauseKind::Avoid { place: r, margin: None },
            ]
        }
        TaskType::MultiGoal => {
            let mut v = vec![ClauseKind::Start {
                place: start_place(map, rng),
            }];
            for _ in 0..rng.random_range(2..=4) {
                v.push(objective(map, rng));
            }
            if rng.random_bool(0.4) {
                v.push(ClauseKind::End {
                    place: start_place(map, rng),
                });
            }
            return v;
        }
    };
    if rng.random_bool(0.3) {
        v.insert(
            0,
            ClauseKind::Start {
                place: start_place(map, rng),
            },
        );
    }
    v
}

/// Resolves clauses with the project's resolver; `None` when they do not
/// make a valid mission.
pub fn resolve_clauses(map: &Map, clauses: &[ClauseKind]) -> Option<(Vec<ObjectiveKind>, Vec<ConstraintKind>)> {
    let cs: Vec<Clause> = clauses
        .iter()
        .map(|k| Clause {
            kind: k.clone(),
            span: Span::default(),
        })
        .collect();
    let mut r = Resolver::new(map);
    r.clauses(&cs);
    r.check();
    let (out, diags) = r.finish();
    if diags.iter().any(|d| d.is_error()) {
        return None;
    }
    Some((
        out.objectives.into_iter().map(|o| o.kind).collect(),
        out.constraints.into_iter().map(|c| c.kind).collect(),
    ))
}

/// Resolves candidate clauses and, when they make a valid mission, renders
/// them to text.
fn finish<R: Rng>(map: &Map, clauses: Vec<ClauseKind>, rng: &mut R) -> Option<Generated> {
    let (objectives, constraints) = resolve_clauses(map, &clauses)?;
    let text = render(map, &clauses, rng);
    Some(Generated {
        clauses,
        text,
        objectives,
        constraints,
    })
}

/// A random mission of task type `t` (rejection-sampled until valid).
pub fn generate_task<R: Rng>(map: &Map, rng: &mut R, t: TaskType) -> Option<Generated> {
    for _ in 0..200 {
        let clauses = clauses_of(map, rng, t);
        if let Some(g) = finish(map, clauses, rng) {
            return Some(g);
        }
    }
    None
}

/// A random mission mixing objectives and constraints of every kind.
pub fn generate<R: Rng>(map: &Map, rng: &mut R) -> Option<Generated> {
    for _ in 0..200 {
        let mut clauses = Vec::new();
        match rng.random_range(0..3) {
            0 => clauses.push(ClauseKind::Start {
                place: start_place(map, rng),
            }),
            1 => clauses.push(ClauseKind::StartEnd {
                place: start_place(map, rng),
            }),
            _ => {}
        }
        for _ in 0..rng.random_range(1..=3) {
            clauses.push(objective(map, rng));
        }
        for _ in 0..rng.random_range(0..=2) {
            clauses.push(constraint(map, rng));
        }
        if let Some(g) = finish(map, clauses, rng) {
            return Some(g);
        }
    }
    None
}

fn num(v: f64) -> String {
    if v.fract() == 0.0 {
        format!("{}", v as i64)
    } else {
        format!("{v}")
    }
}

fn pick<'a, R: Rng>(rng: &mut R, options: &[&'a str]) -> &'a str {
    options.choose(rng).copied().unwrap_or("")
}

fn render_quantity<R: Rng>(q: &Quantity, rng: &mut R) -> String {
    let v = num(q.value);
    let unit = match q.unit {
        Some(Unit::Metre) => pick(rng, &["m", " m", " metres", " meters"]).to_string(),
        Some(Unit::Minute) => pick(rng, &[" minutes", " min", " mins"]).to_string(),
        Some(Unit::Second) => pick(rng, &[" s", " seconds", " sec"]).to_string(),
        Some(Unit::MetrePerSecond) => pick(rng, &[" m/s", "m/s", " metres per second"]).to_string(),
        Some(u) => format!(" {}", u.as_str()),
        None => String::new(),
    };
    format!("{v}{unit}")
}

fn render_place<R: Rng>(map: &Map, p: &Place, rng: &mut R) -> String {
    match &p.kind {
        PlaceKind::Xy { x, y } => format!("({}, {})", num(*x), num(*y)),
        PlaceKind::LatLon { lat, lon } => format!("({lat}°, {lon}°)"),
        PlaceKind::Quadrant { north, east } => {
            let (v, h) = match (north, east) {
                (true, true) => (pick(rng, &["top", "upper", "north"]), pick(rng, &["right", "east"])),
                (true, false) => (pick(rng, &["top", "upper", "north"]), pick(rng, &["left", "west"])),
                (false, true) => (pick(rng, &["bottom", "lower", "south"]), pick(rng, &["right", "east"])),
                (false, false) => (pick(rng, &["bottom", "lower", "south"]), pick(rng, &["left", "west"])),
            };
            let sep = pick(rng, &["-", " "]);
            format!(
                "{}{v}{sep}{h} {}",
                pick(rng, &["the ", "", "the "]),
                pick(rng, &["quadrant", "quarter"])
            )
        }
        PlaceKind::Half { side } => {
            let w = match side {
                Side::North => pick(rng, &["north", "northern", "top", "upper"]),
                Side::South => pick(rng, &["south", "southern", "bottom", "lower"]),
                Side::East => pick(rng, &["east", "eastern", "right"]),
                Side::West => pick(rng, &["west", "western", "left"]),
            };
            format!("the {w} {}", pick(rng, &["half", "half", "side"]))
        }
        PlaceKind::AreaAround { radius, center } => {
            let c = render_place(map, center, rng);
            match radius {
                Some(r) => format!("within {} of {c}", render_quantity(r, rng)),
                None => format!("the {} around {c}", pick(rng, &["area", "water", "zone"])),
            }
        }
        PlaceKind::Perimeter => pick(rng, &["the perimeter", "the shoreline", "the shore"]).to_string(),
        PlaceKind::Landmark { name } => {
            let f = map.features.iter().find(|f| &f.name == name);
            let mut names = vec![name.as_str()];
            if let Some(f) = f {
                names.extend(f.aliases.iter().map(String::as_str));
            }
            let n = names.choose(rng).copied().unwrap_or(name);
            format!("{}{n}", pick(rng, &["the ", "the ", ""]))
        }
    }
}

fn render_direction<R: Rng>(d: Option<Direction>, rng: &mut R) -> String {
    match d {
        None => String::new(),
        Some(Direction::Clockwise) => format!(" {}", pick(rng, &["clockwise", "cw"])),
        Some(Direction::CounterClockwise) => format!(
            " {}",
            pick(rng, &["counterclockwise", "counter-clockwise", "anticlockwise", "ccw"])
        ),
    }
}

/// One clause in words. `prev` is the previous clause, for elided verbs.
fn render_clause<R: Rng>(map: &Map, c: &ClauseKind, prev: Option<&ClauseKind>, rng: &mut R) -> String {
    let p = |pl: &Place, rng: &mut R| render_place(map, pl, rng);
    match c {
        ClauseKind::StartEnd { place } => format!(
            "{} {}",
            pick(rng, &["start and end at", "begin and finish at", "start and finish at"]),
            p(place, rng)
        ),
        ClauseKind::Start { place } => format!(
            "{} {}",
            pick(rng, &["start at", "begin at", "start from", "depart from"]),
            p(place, rng)
        ),
        ClauseKind::End { place } => format!(
            "{} {}",
            pick(rng, &["end at", "return to", "finish at", "come back to", "go back to"]),
            p(place, rng)
        ),
        ClauseKind::Visit { place, tolerance } => {
            let verb = if matches!(prev, Some(ClauseKind::Visit { .. })) && rng.random_bool(0.3) {
                "to"
            } else {
                pick(
                    rng,
                    &[
                        "visit",
                        "go to",
                        "head to",
                        "navigate to",
                        "proceed to",
                        "travel to",
                        "move to",
                        "reach",
                        "sail to",
                    ],
                )
            };
            let tol = tolerance
                .map(|q| format!(" within {}", render_quantity(&q, rng)))
                .unwrap_or_default();
            format!("{verb} {}{tol}", p(place, rng))
        }
        ClauseKind::Circle {
            place,
            direction,
            clearance,
        } => {
            let verb = if matches!(prev, Some(ClauseKind::Circle { .. })) && rng.random_bool(0.4) {
                "around"
            } else {
                pick(
                    rng,
                    &[
                        "go around",
                        "circle",
                        "circumnavigate",
                        "navigate around",
                        "orbit",
                        "loop around",
                        "head around",
                    ],
                )
            };
            let cl = clearance
                .map(|q| format!(" at {}", render_quantity(&q, rng)))
                .unwrap_or_default();
            format!("{verb} {}{}{cl}", p(place, rng), render_direction(*direction, rng))
        }
        ClauseKind::Perimeter { direction, clearance } => {
            let s = pick(
                rng,
                &[
                    "go around the perimeter",
                    "patrol the shoreline",
                    "follow the shoreline",
                    "circle the perimeter",
                    "go around the shore",
                    "navigate around the perimeter of the lake",
                ],
            );
            let cl = clearance
                .map(|q| format!(" at {}", render_quantity(&q, rng)))
                .unwrap_or_default();
            format!("{s}{}{cl}", render_direction(*direction, rng))
        }
        ClauseKind::Explore { place } => format!(
            "{} {}",
            pick(rng, &["explore", "survey", "cover", "scan"]),
            p(place, rng)
        ),
        ClauseKind::GpsBudget { count } => {
            let n = num(count.value);
            match rng.random_range(0..3) {
                0 => format!("use GPS at most {n} times"),
                1 => format!("use at most {n} GPS fixes"),
                _ => format!("take no more than {n} GPS fixes"),
            }
        }
        ClauseKind::NoGps { place } => format!(
            "{} {}",
            pick(
                rng,
                &[
                    "no GPS in",
                    "do not use GPS in",
                    "never use GPS in",
                    "avoid using GPS in"
                ]
            ),
            p(place, rng)
        ),
        ClauseKind::KeepDistance { distance, place } => {
            let d = render_quantity(distance, rng);
            match rng.random_range(0..3) {
                0 => format!("keep {d} from {}", p(place, rng)),
                1 => format!("stay at least {d} away from {}", p(place, rng)),
                _ => format!("keep {d} clear of {}", p(place, rng)),
            }
        }
        ClauseKind::Avoid { place, margin } => {
            let m = margin
                .map(|q| format!(" by {}", render_quantity(&q, rng)))
                .unwrap_or_default();
            format!(
                "{} {}{m}",
                pick(
                    rng,
                    &[
                        "avoid",
                        "steer clear of",
                        "stay out of",
                        "do not enter",
                        "keep out of",
                        "stay away from"
                    ]
                ),
                p(place, rng)
            )
        }
        ClauseKind::StayWithin { place } => format!(
            "{} {}",
            pick(rng, &["stay within", "remain inside", "stay in"]),
            p(place, rng)
        ),
        ClauseKind::TimeLimit { limit } => format!(
            "{} {}",
            pick(rng, &["finish within", "within", "complete the mission within"]),
            render_quantity(limit, rng)
        ),
        ClauseKind::SpeedLimit { speed, near } => {
            let v = render_quantity(speed, rng);
            let w = near
                .as_ref()
                .map(|pl| format!(" near {}", p(pl, rng)))
                .unwrap_or_default();
            format!(
                "{} {v}{w}",
                pick(
                    rng,
                    &["at most", "limit speed to", "go at most", "keep the speed below"]
                )
            )
        }
    }
}

fn capitalize(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

/// The clauses in words: sentences of one to three clauses, joined by
/// random connectives.
pub fn render<R: Rng>(map: &Map, clauses: &[ClauseKind], rng: &mut R) -> String {
    let mut sentences: Vec<String> = Vec::new();
    let mut i = 0;
    while i < clauses.len() {
        let n = rng.random_range(1..=3).min(clauses.len() - i);
        let mut s = String::new();
        if !sentences.is_empty() && rng.random_bool(0.3) {
            s.push_str(pick(rng, &["Then, ", "Next, ", "After that, ", "Finally, "]));
        }
        for k in 0..n {
            let idx = i + k;
            let prev = if k > 0 { Some(&clauses[idx - 1]) } else { None };
            let text = render_clause(map, &clauses[idx], prev, rng);
            if k > 0 {
                s.push_str(pick(
                    rng,
                    &[
                        ", ",
                        ", then ",
                        " and then ",
                        " then ",
                        ", after that ",
                        " and ",
                        ", and finally ",
                        ", next ",
                    ],
                ));
            }
            s.push_str(&text);
        }
        let s = if rng.random_bool(0.8) { capitalize(&s) } else { s };
        sentences.push(format!("{s}."));
        i += n;
    }
    sentences.join(" ")
}
