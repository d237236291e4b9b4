//! The typed, resolved mission: what later stages (TSUM, legs, policies,
//! executor, monitor) consume. Names are resolved to map geometry, units to
//! SI, defaults filled in, and every element keeps the span of the mission
//! text it came from, so runtime events can cite it.

use crate::map::FeatureKind;
use crate::map::geometry::{Shape, Vec2};
use crate::source::{SourceFile, Span, Spanned};
use serde::{Deserialize, Serialize};

pub use super::ast::Direction;

/// Version of the IR layout (bumped on incompatible changes).
pub const IR_VERSION: u32 = 1;

/// Paper defaults (Table I caption): goal tolerance, avoid distance and the
/// corridor half-width for paths to follow.
pub const GOAL_TOLERANCE_M: f64 = 1.5;
pub const AVOID_DISTANCE_M: f64 = 3.0;
pub const CORRIDOR_HALF_WIDTH_M: f64 = 3.5;
/// Defaults the paper leaves open, chosen here (ARCHITECTURE.md).
pub const CIRCLE_CLEARANCE_M: f64 = 5.0;
pub const PERIMETER_OFFSET_M: f64 = 5.0;
pub const AREA_AROUND_RADIUS_M: f64 = 10.0;
pub const NEAR_RADIUS_M: f64 = 10.0;
pub const DEFAULT_GPS_COST: f64 = 2.0;
pub const DEFAULT_POLICY: &str = "g-sac";

/// A resolved mission.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mission {
    pub ir_version: u32,
    pub name: String,
    /// The mission file as read (path and full text): diagnostics and reports
    /// cite spans into it.
    pub source: SourceFile,
    pub map: MapBinding,
    /// The task text and its span.
    pub task: Spanned<String>,
    pub objectives: Vec<Objective>,
    pub constraints: Vec<Constraint>,
    pub localization: Localization,
    pub policy: Spanned<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapBinding {
    pub name: String,
    /// Path of the map file it was resolved against.
    pub path: String,
    /// Where the mission names the map (`None` when it came from `--map` or
    /// the default).
    pub span: Option<Span>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Localization {
    /// Reward units charged per exact fix.
    pub gps_cost: f64,
    pub gps_cost_span: Option<Span>,
}

/// Something to go to: a map point or a landmark.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// The landmark's canonical name, `None` for a bare coordinate.
    pub name: Option<String>,
    pub kind: Option<FeatureKind>,
    /// The goal point (a dock's berth, a coordinate, a landmark's centre).
    pub point: Vec2,
    /// The landmark's geometry (a point for coordinates).
    pub shape: Shape,
}

/// An area of the map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// What the text called it, canonicalised ("north-east quadrant").
    pub name: String,
    pub shape: Shape,
}

/// One or more shapes something must keep away from (a group such as "the
/// fountains" has several).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Area {
    pub name: String,
    pub shapes: Vec<Shape>,
}

impl Area {
    /// Distance from `p` to the area (negative inside).
    pub fn signed_distance(&self, p: Vec2) -> f64 {
        self.shapes
            .iter()
            .map(|s| s.signed_distance(p))
            .fold(f64::INFINITY, f64::min)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ObjectiveKind {
    Start {
        at: Target,
    },
    Visit {
        target: Target,
        tolerance_m: f64,
    },
    Circumnavigate {
        around: Target,
        /// The way round; `None` when the mission leaves it open, and the
        /// plan runs the loop whichever way it joins best.
        direction: Option<Direction>,
        clearance_m: f64,
    },
    Perimeter {
        /// As for `Circumnavigate`.
        direction: Option<Direction>,
        offset_m: f64,
    },
    Explore {
        region: Region,
    },
    End {
        at: Target,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Objective {
    #[serde(flatten)]
    pub kind: ObjectiveKind,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ConstraintKind {
    /// Keep at least `distance_m` away from the area (paper: 3 m).
    Avoid {
        area: Area,
        distance_m: f64,
    },
    /// An explicit clearance: "keep 5 m from the dock".
    KeepDistance {
        from: Area,
        distance_m: f64,
    },
    StayWithin {
        region: Region,
    },
    NoGpsIn {
        region: Region,
    },
    GpsBudget {
        max_fixes: u32,
    },
    /// Speed limit, everywhere (`near: None`) or within `within_m` of an area.
    SpeedLimit {
        max_mps: f64,
        near: Option<Area>,
        within_m: f64,
    },
    TimeLimit {
        seconds: f64,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Constraint {
    #[serde(flatten)]
    pub kind: ConstraintKind,
    pub span: Span,
}

impl Constraint {
    /// The area this constraint keeps away from and its distance (m), if
    /// it is one (`avoid`, `keep N m from`).
    pub fn keep_away(&self) -> Option<(&Area, f64)> {
        match &self.kind {
            ConstraintKind::Avoid { area, distance_m } | ConstraintKind::KeepDistance { from: area, distance_m } => {
                Some((area, *distance_m))
            }
            _ => None,
        }
    }

    /// Whether this constraint forbids an exact fix asked for at the
    /// estimate `p` once `used` fixes have been taken: a GPS budget they
    /// have spent, or a no-GPS zone within `reach` of `p` (how far from
    /// `p` the vehicle may be when the fix lands,
    /// [`crate::estimate::Estimate::fix_reach`]; 0 asks about `p` itself).
    /// The judge counts a fix where the vehicle truly is, so a zone is kept
    /// with the estimate's confidence, not only at the estimate. No other
    /// kind bears on fixes. The one statement of the mission's GPS rules,
    /// for a policy's own mask and the executor alike.
    pub fn forbids_fix(&self, p: Vec2, reach: f64, used: u64) -> bool {
        match &self.kind {
            ConstraintKind::GpsBudget { max_fixes } => used >= u64::from(*max_fixes),
            ConstraintKind::NoGpsIn { region } => region.shape.signed_distance(p) <= reach.max(0.0),
            _ => false,
        }
    }
}

impl Mission {
    /// The text a span of this mission covers.
    pub fn text_of(&self, span: Span) -> &str {
        let s = span.clamp_to(&self.source.text);
        &self.source.text[s.start..s.end]
    }

    /// Every area to keep away from (`avoid`, `keep N m from`) with its
    /// distance, in the mission's order.
    pub fn keep_aways(&self) -> Vec<(&Area, f64)> {
        self.constraints.iter().filter_map(Constraint::keep_away).collect()
    }

    /// The tightest GPS budget, if any.
    pub fn max_fixes(&self) -> Option<u32> {
        self.constraints
            .iter()
            .filter_map(|c| match c.kind {
                ConstraintKind::GpsBudget { max_fixes } => Some(max_fixes),
                _ => None,
            })
            .min()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(kind: ConstraintKind) -> Constraint {
        Constraint {
            kind,
            span: Span::default(),
        }
    }

    /// A no-GPS zone is kept within the estimate's reach, a budget by the
    /// fixes used; hand-checked on a 10 m disc at the origin.
    #[test]
    fn a_fix_is_forbidden_where_the_vehicle_may_be_inside_a_zone_or_past_the_budget() {
        let zone = rule(ConstraintKind::NoGpsIn {
            region: Region {
                name: "the disc".into(),
                shape: Shape::Circle {
                    center: Vec2::new(0.0, 0.0),
                    radius: 10.0,
                },
            },
        });
        let p = Vec2::new(12.0, 0.0); // 2 m outside
        assert!(!zone.forbids_fix(p, 0.0, 0), "outside, no reach");
        assert!(!zone.forbids_fix(p, 1.9, 0), "the zone beyond the reach");
        assert!(zone.forbids_fix(p, 2.0, 0), "the zone at the reach's edge");
        assert!(zone.forbids_fix(p, 2.5, 0), "the zone within reach");
        assert!(zone.forbids_fix(Vec2::new(9.0, 0.0), 0.0, 0), "inside");
        assert!(!zone.forbids_fix(p, -5.0, 0), "a negative reach is none");
        assert!(!zone.forbids_fix(p, 0.0, 1_000), "a zone counts no fixes");

        let budget = rule(ConstraintKind::GpsBudget { max_fixes: 3 });
        assert!(!budget.forbids_fix(p, 0.0, 2));
        assert!(budget.forbids_fix(p, 0.0, 3));
        assert!(budget.forbids_fix(p, 100.0, 4));
    }
}
