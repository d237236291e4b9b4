//! Contact between the hull and the fixed world: fountain discs, obstacle
//! polygons (docks, islands, buoys, anything whose kind
//! [`is_obstacle`](crate::map::FeatureKind::is_obstacle)) and the shore
//! (the boundary of the map's water polygon). Regions are not obstacles; a
//! boat lies alongside a dock at its berth, clear of it.
//!
//! The hull is a disc of radius `hull_radius` around the vessel's position.
//! It touches an object when its centre comes closer than that radius to the
//! object's boundary or gets inside it. The response is an inelastic stop:
//! the centre is put back at `hull_radius` from the contact point along the
//! contact normal and the through-water velocity is zeroed. A contact is
//! recorded as a [`Collision`] when it begins; the hull must draw
//! [`RELEASE_MARGIN`] clear of an object before touching it again counts as a
//! new collision, so a boat pinned against the shore by its thrust yields one
//! record, not one per substep.
//!
//! Everything is precomputed when the world is made, and a cached clearance
//! lets the per-substep check skip all geometry while the vessel is far from
//! everything: having been `c` metres clear of everything at `p₀`, it cannot
//! touch anything before it has moved `c − hull_radius` from `p₀`.

use crate::map::Map;
use crate::map::geometry::{Aabb, Polygon, Shape, Vec2};
use serde::Serialize;

/// How far the hull must get clear of an object (beyond touching) before a
/// new contact with it counts as a new collision (m).
pub const RELEASE_MARGIN: f64 = 0.25;

/// A recorded collision.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Collision {
    /// When contact began (s since the episode start).
    pub t: f64,
    /// The contact point on the object's boundary (local ENU metres).
    pub point: Vec2,
    /// The feature's name, or `"shore"`.
    pub what: String,
    /// The hull's speed over ground into the object as contact began
    /// (m/s, the part of the velocity along the contact normal): a drift
    /// or a glide against a dock comes at a tenth or two of a metre a
    /// second, a crash at up to the top speed, about 2 m/s.
    pub speed: f64,
}

/// A contact slower than this (m/s) is a touch, a drift or a glide against
/// the object; faster, an impact. The evaluation counts the two apart. Why
/// (session 32): 130 of the 192 collisions on the pooled validation came at
/// under 0.3 m/s (median 0.22 m/s, none at 1 m/s or more), the hull slowed
/// or stopped by the shield and set onto a dock or the shore by the current
/// or gliding on through a turn.
pub const TOUCH_SPEED_M_S: f64 = 0.3;

/// The name used for contact with the edge of the water.
pub const SHORE: &str = "shore";

#[derive(Clone, Debug)]
enum Solid {
    Disc { center: Vec2, radius: f64 },
    Poly { poly: Polygon, bbox: Aabb, centroid: Vec2 },
}

/// Where a point stands relative to one object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proximity {
    /// Signed clearance: distance from the point to the object's boundary,
    /// negative when the point is on the wrong side (inside an obstacle, or
    /// outside the water).
    pub clearance: f64,
    /// The closest point of the object's boundary.
    pub point: Vec2,
    /// Unit normal at `point`, pointing into the water.
    pub normal: Vec2,
}

/// The fixed geometry the hull can hit, with the per-episode contact state.
#[derive(Clone, Debug)]
pub struct CollisionModel {
    hull_radius: f64,
    shore: Polygon,
    shore_centroid: Vec2,
    solids: Vec<Solid>,
    names: Vec<String>,
    /// Contact state per object; index 0 is the shore, `i + 1` solid `i`.
    touching: Vec<bool>,
    any_touching: bool,
    cache_at: Vec2,
    cache_clear: f64,
}

fn unit_or(v: Vec2, fallback: Vec2) -> Vec2 {
    let n = v.norm();
    if n > 1e-12 && n.is_finite() {
        v * (1.0 / n)
    } else {
        fallback
    }
}

impl CollisionModel {
    /// Precomputes the geometry of `map` for a hull of radius `hull_radius`.
    pub fn new(map: &Map, hull_radius: f64) -> CollisionModel {
        let hull_radius = if hull_radius.is_finite() {
            hull_radius.max(0.0)
        } else {
            0.0
        };
        let mut solids = Vec::new();
        let mut names = vec![SHORE.to_string()];
        for f in map.features.iter().filter(|f| f.kind.is_obstacle()) {
            let solid = match &f.shape {
                Shape::Circle { center, radius } => Solid::Disc {
                    center: *center,
                    radius: radius.max(0.0),
                },
                Shape::Point { at } => Solid::Disc {
                    center: *at,
                    radius: 0.0,
                },
                Shape::Polygon { points } if points.len() >= 3 => {
                    let poly = Polygon::new(points.clone());
                    let bbox = poly.bbox();
                    let centroid = poly.centroid();
                    Solid::Poly { poly, bbox, centroid }
                }
                Shape::Polygon { points } => match points.first() {
                    Some(p) => Solid::Disc {
                        center: *p,
                        radius: 0.0,
                    },
                    None => continue,
                },
            };
            solids.push(solid);
            names.push(f.name.clone());
        }
        let touching = vec![false; names.len()];
        CollisionModel {
            hull_radius,
            shore: map.water.clone(),
            shore_centroid: map.water.centroid(),
            solids,
            names,
            touching,
            any_touching: false,
            cache_at: Vec2::new(f64::NAN, f64::NAN),
            cache_clear: f64::NEG_INFINITY,
        }
    }

    /// The hull radius contacts are measured with.
    pub fn hull_radius(&self) -> f64 {
        self.hull_radius
    }

    /// Number of objects (the shore is object 0).
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there is nothing to collide with at all (never: the shore
    /// always counts).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Name of object `i` (`"shore"` for 0), or `""` when out of range.
    pub fn name(&self, i: usize) -> &str {
        self.names.get(i).map(String::as_str).unwrap_or("")
    }

    /// Where `p` stands relative to object `i` (`None` when out of range).
    pub fn proximity(&self, i: usize, p: Vec2) -> Option<Proximity> {
        if i == 0 {
            if self.shore.points.len() < 3 {
                // A degenerate water polygon holds no water at all.
                return Some(Proximity {
                    clearance: f64::NEG_INFINITY,
                    point: p,
                    normal: Vec2::new(1.0, 0.0),
                });
            }
            let inside = self.shore.contains(p);
            let (d, q) = self.shore.boundary_closest(p);
            let centroid = self.shore_centroid;
            return Some(if inside {
                Proximity {
                    clearance: d,
                    point: q,
                    normal: unit_or(p - q, unit_or(centroid - q, Vec2::new(1.0, 0.0))),
                }
            } else {
                Proximity {
                    clearance: -d,
                    point: q,
                    normal: unit_or(q - p, unit_or(centroid - q, Vec2::new(1.0, 0.0))),
                }
            });
        }
        let solid = self.solids.get(i - 1)?;
        Some(match solid {
            Solid::Disc { center, radius } => {
                let out = unit_or(p - *center, Vec2::new(1.0, 0.0));
                let d = p.dist(*center);
                Proximity {
                    clearance: d - radius,
                    point: *center + out * *radius,
                    normal: out,
                }
            }
            Solid::Poly { poly, centroid, .. } => {
                let inside = poly.contains(p);
                let (d, q) = poly.boundary_closest(p);
                let away = unit_or(q - *centroid, Vec2::new(1.0, 0.0));
                if inside {
                    Proximity {
                        clearance: -d,
                        point: q,
                        normal: unit_or(q - p, away),
                    }
                } else {
                    Proximity {
                        clearance: d,
                        point: q,
                        normal: unit_or(p - q, away),
                    }
                }
            }
        })
    }

    /// A lower bound on the clearance of `p` from object `i`, cheap for
    /// polygons far away (their bounding box).
    fn clearance_bound(&self, i: usize, p: Vec2) -> f64 {
        if i > 0
            && let Some(Solid::Poly { bbox, .. }) = self.solids.get(i - 1)
        {
            let dx = (bbox.min.x - p.x).max(p.x - bbox.max.x).max(0.0);
            let dy = (bbox.min.y - p.y).max(p.y - bbox.max.y).max(0.0);
            let box_d = dx.hypot(dy);
            if box_d > 0.0 {
                return box_d;
            }
        }
        self.proximity(i, p).map(|x| x.clearance).unwrap_or(f64::INFINITY)
    }

    /// The smallest signed clearance of `p` from anything (shore included).
    pub fn clearance(&self, p: Vec2) -> f64 {
        (0..self.len())
            .map(|i| self.proximity(i, p).map(|x| x.clearance).unwrap_or(f64::INFINITY))
            .fold(f64::INFINITY, f64::min)
    }

    /// Forgets the contact state (a new episode).
    pub fn reset(&mut self) {
        self.touching.iter_mut().for_each(|t| *t = false);
        self.any_touching = false;
        self.cache_at = Vec2::new(f64::NAN, f64::NAN);
        self.cache_clear = f64::NEG_INFINITY;
    }

    /// Checks the hull at `*position` against everything, pushes it out of
    /// whatever it touches and appends a [`Collision`] at time `t` for each
    /// contact that begins, its speed the part of the hull's ground
    /// velocity `velocity` into the object. Returns the unit normals (into
    /// the water) of what was touched, empty when nothing was (the caller
    /// then takes the vessel's motion into those surfaces away).
    #[inline]
    pub fn resolve(&mut self, t: f64, position: &mut Vec2, velocity: Vec2, out: &mut Vec<Collision>) -> Vec<Vec2> {
        if !self.any_touching && self.cache_clear.is_finite() {
            let moved = position.dist(self.cache_at);
            if moved < self.cache_clear - self.hull_radius {
                return Vec::new();
            }
        }
        self.resolve_slow(t, position, velocity, out)
    }

    #[cold]
    fn resolve_slow(&mut self, t: f64, position: &mut Vec2, velocity: Vec2, out: &mut Vec<Collision>) -> Vec<Vec2> {
        let mut touched = Vec::new();
        let mut min_clear = f64::INFINITY;
        for i in 0..self.len() {
            let p = *position;
            if !self.touching[i] {
                let bound = self.clearance_bound(i, p);
                if bound >= self.hull_radius + RELEASE_MARGIN {
                    min_clear = min_clear.min(bound);
                    continue;
                }
            }
            let Some(prox) = self.proximity(i, p) else {
                continue;
            };
            if prox.clearance < self.hull_radius {
                touched.push(prox.normal);
                if !self.touching[i] {
                    self.touching[i] = true;
                    out.push(Collision {
                        t,
                        point: prox.point,
                        what: self.names[i].clone(),
                        speed: (-velocity.dot(prox.normal)).max(0.0),
                    });
                }
                // Push back to just touching, along the normal into the water.
                let back = prox.point + prox.normal * (self.hull_radius + 1e-6);
                if back.is_finite() {
                    *position = back;
                }
                min_clear = min_clear.min(self.hull_radius);
            } else {
                if prox.clearance > self.hull_radius + RELEASE_MARGIN {
                    self.touching[i] = false;
                }
                min_clear = min_clear.min(prox.clearance);
            }
        }
        self.any_touching = self.touching.iter().any(|&b| b);
        self.cache_at = *position;
        self.cache_clear = if min_clear.is_finite() {
            min_clear
        } else {
            f64::NEG_INFINITY
        };
        touched
    }
}
