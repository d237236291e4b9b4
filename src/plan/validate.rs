//! What a plan body must be, beyond matching its digests. The digests catch
//! a damaged file; they do not prove `guidec compile` wrote the body (a
//! hand edit can recompute them, and another build can write what this one
//! does not expect). A body that breaks any of these rules is refused as
//! corrupt with its reason, instead of running: a goal at 1e308 m used to
//! give a time budget without end, a negative GPS cost a reward of +∞.
//!
//! The rules are the ones `plan::legs::plan` and the resolver establish:
//! one leg per objective, in order, on the objective's span; every span on
//! the mission text; every number finite and within the map-sized bounds
//! below; every shape a shape (a circle with a radius, a polygon with three
//! vertices); tolerances, clearances and limits in the ranges the mission
//! language accepts. [`on_map`] adds, once the map is known, that the legs
//! lie on it.

use super::Plan;
use super::legs::LegKind;
use crate::map::geometry::{Aabb, Shape, Vec2};
use crate::map::{MAX_EXTENT_M, Map};
use crate::mission::ir::{Area, ConstraintKind, Mission, ObjectiveKind, Region, Target};
use crate::source::Span;

/// How far from the origin any coordinate of a plan may be (m): a map is at
/// most `MAX_EXTENT_M` a side, so this leaves room for shapes that reach
/// past its edge.
const MAX_COORD_M: f64 = 4.0 * MAX_EXTENT_M;
/// The most a distance, tolerance or clearance may be (m).
const MAX_DISTANCE_M: f64 = 4.0 * MAX_EXTENT_M;
/// The GPS cost's range, as the mission language accepts it.
const MAX_GPS_COST: f64 = 1e6;
/// The longest time limit the mission language accepts (s): a day.
const MAX_TIME_LIMIT_S: f64 = 86_400.0;
/// How far a leg's point may lie outside the map's box (m): the planner's
/// points lie on it, up to rounding.
const ON_MAP_SLACK_M: f64 = 1.0;

/// Checks the body; `Err` says what is wrong, in words.
pub(super) fn body(plan: &Plan) -> Result<(), String> {
    let m = &plan.mission;
    mission(m)?;
    if plan.legs.len() != m.objectives.len() {
        return Err(format!(
            "it has {} leg(s) for {} objective(s)",
            plan.legs.len(),
            m.objectives.len()
        ));
    }
    for (i, (leg, o)) in plan.legs.iter().zip(&m.objectives).enumerate() {
        if leg.objective != i || leg.span != o.span {
            return Err(format!("leg {i} is not objective {i}'s"));
        }
        let what = format!("leg {i}");
        match &leg.kind {
            LegKind::Goal { point, tolerance_m } => {
                coord(*point, &what)?;
                positive(*tolerance_m, &format!("{what}'s tolerance"))?;
            }
            LegKind::Follow { path, .. } | LegKind::Cover { path } => {
                for p in path {
                    coord(*p, &what)?;
                }
            }
        }
        for p in &leg.approach {
            coord(*p, &format!("{what}'s approach"))?;
        }
    }
    Ok(())
}

/// The legs lie on `map` (within [`ON_MAP_SLACK_M`]).
pub(super) fn on_map(plan: &Plan, map: &Map) -> Result<(), String> {
    let b = map.bounds();
    let grown = Aabb {
        min: b.min - Vec2::new(ON_MAP_SLACK_M, ON_MAP_SLACK_M),
        max: b.max + Vec2::new(ON_MAP_SLACK_M, ON_MAP_SLACK_M),
    };
    for (i, leg) in plan.legs.iter().enumerate() {
        if let Some(p) = leg.route_points().into_iter().find(|p| !grown.contains(*p)) {
            return Err(format!(
                "leg {i} runs through ({:.1}, {:.1}), off map `{}` ({} x {} m)",
                p.x, p.y, map.name, b.max.x, b.max.y
            ));
        }
    }
    Ok(())
}

fn mission(m: &Mission) -> Result<(), String> {
    let text = &m.source.text;
    let span = |s: Span, what: &str| -> Result<(), String> {
        if s.start <= s.end && s.end <= text.len() && text.is_char_boundary(s.start) && text.is_char_boundary(s.end) {
            Ok(())
        } else {
            Err(format!(
                "{what}'s span {}..{} is not in the mission text ({} bytes)",
                s.start,
                s.end,
                text.len()
            ))
        }
    };
    span(m.task.span, "the task")?;
    span(m.policy.span, "the policy")?;
    if let Some(s) = m.map.span {
        span(s, "the map name")?;
    }
    if let Some(s) = m.localization.gps_cost_span {
        span(s, "the GPS cost")?;
    }
    let cost = m.localization.gps_cost;
    if !(cost.is_finite() && (0.0..=MAX_GPS_COST).contains(&cost)) {
        return Err(format!("its GPS cost {} is not in 0–{}", n(cost), n(MAX_GPS_COST)));
    }
    for (i, o) in m.objectives.iter().enumerate() {
        let what = format!("objective {i}");
        span(o.span, &what)?;
        match &o.kind {
            ObjectiveKind::Start { at } | ObjectiveKind::End { at } => target(at, &what)?,
            ObjectiveKind::Visit { target: t, tolerance_m } => {
                target(t, &what)?;
                positive(*tolerance_m, &format!("{what}'s tolerance"))?;
            }
            ObjectiveKind::Circumnavigate {
                around, clearance_m, ..
            } => {
                target(around, &what)?;
                positive(*clearance_m, &format!("{what}'s clearance"))?;
            }
            ObjectiveKind::Perimeter { offset_m, .. } => positive(*offset_m, &format!("{what}'s offset"))?,
            ObjectiveKind::Explore { region: r } => region(r, &what)?,
        }
    }
    for (i, c) in m.constraints.iter().enumerate() {
        let what = format!("constraint {i}");
        span(c.span, &what)?;
        match &c.kind {
            ConstraintKind::Avoid { area: a, distance_m } | ConstraintKind::KeepDistance { from: a, distance_m } => {
                area(a, &what)?;
                non_negative(*distance_m, &format!("{what}'s distance"))?;
            }
            ConstraintKind::StayWithin { region: r } | ConstraintKind::NoGpsIn { region: r } => region(r, &what)?,
            ConstraintKind::GpsBudget { .. } => {}
            ConstraintKind::SpeedLimit {
                max_mps,
                near,
                within_m,
            } => {
                positive(*max_mps, &format!("{what}'s speed"))?;
                non_negative(*within_m, &format!("{what}'s distance"))?;
                if let Some(a) = near {
                    area(a, &what)?;
                }
            }
            ConstraintKind::TimeLimit { seconds } => {
                if !(seconds.is_finite() && *seconds > 0.0 && *seconds <= MAX_TIME_LIMIT_S) {
                    return Err(format!(
                        "{what}'s time limit {} s is not in (0, {MAX_TIME_LIMIT_S}]",
                        n(*seconds)
                    ));
                }
            }
        }
    }
    Ok(())
}

/// A number for a message: plain, or in exponent form when it is huge.
fn n(v: f64) -> String {
    if v.is_finite() && v.abs() >= 1e7 {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn coord(p: Vec2, what: &str) -> Result<(), String> {
    if p.is_finite() && p.x.abs() <= MAX_COORD_M && p.y.abs() <= MAX_COORD_M {
        Ok(())
    } else {
        Err(format!("{what} has the point ({}, {})", n(p.x), n(p.y)))
    }
}

fn positive(v: f64, what: &str) -> Result<(), String> {
    if v.is_finite() && v > 0.0 && v <= MAX_DISTANCE_M {
        Ok(())
    } else {
        Err(format!("{what} {} is not in (0, {MAX_DISTANCE_M}]", n(v)))
    }
}

fn non_negative(v: f64, what: &str) -> Result<(), String> {
    if v.is_finite() && (0.0..=MAX_DISTANCE_M).contains(&v) {
        Ok(())
    } else {
        Err(format!("{what} {} is not in [0, {MAX_DISTANCE_M}]", n(v)))
    }
}

fn shape(s: &Shape, what: &str) -> Result<(), String> {
    match s {
        Shape::Point { at } => coord(*at, what),
        Shape::Circle { center, radius } => {
            coord(*center, what)?;
            positive(*radius, &format!("{what}'s radius"))
        }
        Shape::Polygon { points } => {
            if points.len() < 3 {
                return Err(format!("{what} has a polygon of {} point(s)", points.len()));
            }
            points.iter().try_for_each(|p| coord(*p, what))
        }
    }
}

fn target(t: &Target, what: &str) -> Result<(), String> {
    coord(t.point, what)?;
    shape(&t.shape, what)
}

fn region(r: &Region, what: &str) -> Result<(), String> {
    shape(&r.shape, what)
}

fn area(a: &Area, what: &str) -> Result<(), String> {
    if a.shapes.is_empty() {
        return Err(format!("{what} keeps away from no shape"));
    }
    a.shapes.iter().try_for_each(|s| shape(s, what))
}

#[cfg(test)]
mod tests {
    use crate::mission::generate::TaskType;
    use crate::policy::episode::episode;
    use std::sync::Arc;

    /// Every plan the compiler writes keeps the rules: the episodes of all
    /// seven task types on the lake and on generated lakes, as training and
    /// evaluation make them, pass both checks.
    #[test]
    fn every_compiled_plan_keeps_the_rules() {
        let lake = Arc::new(
            crate::map::Map::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/lake"))
                .expect("the lake"),
        );
        let mut maps = vec![lake];
        maps.extend((0..6).map(|s| Arc::new(crate::map::generate::lake(s))));
        let mut n = 0;
        for map in &maps {
            for task in TaskType::ALL {
                for seed in 0..3 {
                    let Some(e) = episode(map, task, seed) else { continue };
                    super::body(&e.plan).unwrap_or_else(|w| panic!("{} {task:?} {seed}: {w}", map.name));
                    super::on_map(&e.plan, map).unwrap_or_else(|w| panic!("{} {task:?} {seed}: {w}", map.name));
                    n += 1;
                }
            }
        }
        assert!(n >= 100, "only {n} plans");
    }
}
