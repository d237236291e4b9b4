//! The safety shield: the last word between any policy and any target
//! (DESIGN §7). A policy's action only reaches the vehicle through
//! [`Shield::filter`], which the executor calls unconditionally:
//!
//! - **Actuator limits:** throttle clamped to [0, 85] N·m, heading wrapped
//!   to [0, 2π), non-finite values replaced (hold the last heading, stop).
//! - **Geofence:** the map's open water (shore and obstacles) shrunk by the
//!   uncertainty: the point the vessel could reach within the horizon must
//!   keep a clearance of u + hull radius + margin. If the proposed heading
//!   breaks it, the nearest heading that keeps it is taken; if none does,
//!   the vessel holds (throttle 0). Because the hull keeps going along its
//!   present heading while the autopilot turns, the present heading is
//!   checked too: the throttle drops to steerage, or to 0, until the turn
//!   is made.
//! - **Forced fix:** when the r95 disc around the estimate reaches the fence
//!   (u ≥ clearance − hull) and u is large enough for a fix to help, an
//!   exact fix is taken whatever the policy chose.
//! - **Link loss:** while the link is lost the vessel holds.

use crate::estimate::Estimate;
use crate::map::Map;
use crate::map::geometry::Vec2;
use crate::report::log::{Event, EventKind};
use crate::world::{Action, THROTTLE_MAX, VesselParams, wrap_2pi};

/// The shield's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShieldConfig {
    /// The hull's radius (m).
    pub hull_radius: f64,
    /// Extra clearance kept beyond u + hull (m).
    pub margin_m: f64,
    /// How far ahead the fence is checked (s).
    pub horizon_s: f64,
    /// A fix is forced only when u is at least this (m): below it a fix
    /// would not shrink the disc much.
    pub force_fix_min_u: f64,
    /// Throttle that keeps steerage while turning away from the fence (N·m).
    pub steerage_throttle: f64,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        ShieldConfig {
            hull_radius: VesselParams::SURVEYOR.hull_radius,
            margin_m: 0.5,
            horizon_s: 3.0,
            force_fix_min_u: 2.0,
            steerage_throttle: 15.0,
        }
    }
}

/// What the shield let through.
#[derive(Clone, Debug, PartialEq)]
pub struct Shielded {
    /// The action to send.
    pub action: Action,
    /// Hold position instead of moving.
    pub hold: bool,
    /// What it changed, for the log.
    pub events: Vec<Event>,
}

/// The shield for one map.
#[derive(Clone, Debug)]
pub struct Shield<'m> {
    map: &'m Map,
    config: ShieldConfig,
    last_heading: f64,
}

impl<'m> Shield<'m> {
    pub fn new(map: &'m Map, config: ShieldConfig, initial_heading: f64) -> Shield<'m> {
        Shield {
            map,
            config,
            last_heading: wrap_2pi(if initial_heading.is_finite() {
                initial_heading
            } else {
                0.0
            }),
        }
    }

    /// The clearance the fence requires at uncertainty `u`.
    pub fn required_clearance(&self, u: f64) -> f64 {
        u.max(0.0) + self.config.hull_radius + self.config.margin_m
    }

    fn reach(&self, est: &Estimate, heading: f64, throttle: f64) -> Vec2 {
        let v = est.speed.max(VesselParams::SURVEYOR.steady_speed(throttle)).max(0.0);
        est.pose.position + Vec2::new(heading.cos(), heading.sin()) * (v * self.config.horizon_s)
    }

    /// Whether moving along `heading` keeps the fence: every point of the
    /// reach segment keeps the clearance, or (when already inside the band)
    /// the clearance does not shrink.
    fn keeps_fence(&self, est: &Estimate, heading: f64, throttle: f64, need: f64) -> bool {
        let from = est.pose.position;
        let to = self.reach(est, heading, throttle);
        let here = self.map.clearance(from);
        (1..=4).all(|k| {
            let p = from + (to - from) * (k as f64 / 4.0);
            let c = self.map.clearance(p);
            c >= need || (here < need && c > here + 1e-6 * k as f64)
        })
    }

    /// Filters a proposed action. `link_lost` holds the vessel.
    pub fn filter(&mut self, est: &Estimate, proposed: Action, link_lost: bool) -> Shielded {
        let mut events = Vec::new();
        let mut a = proposed.sanitized(self.last_heading);
        if a != proposed && (proposed.throttle.is_finite() || proposed.heading.is_finite()) {
            let clamped = (proposed.throttle - a.throttle).abs() > 1e-9 || !proposed.heading.is_finite();
            if clamped {
                events.push(event(
                    EventKind::Shield,
                    format!(
                        "actuator limits: throttle {:.1} → {:.1} N·m",
                        proposed.throttle, a.throttle
                    ),
                    est.pose.position,
                ));
            }
        }
        let mut hold = false;
        if link_lost {
            hold = true;
            events.push(event(EventKind::Shield, "link lost: holding".into(), est.pose.position));
        }
        let u = est.r95;
        let need = self.required_clearance(u);
        if !hold && a.throttle > 0.0 && !self.keeps_fence(est, a.heading, a.throttle, need) {
            // nearest heading, alternating sides in 15° steps, that keeps it
            let step = std::f64::consts::PI / 12.0;
            let found = (1..=12)
                .flat_map(|k| [k as f64 * step, -(k as f64) * step])
                .map(|d| wrap_2pi(a.heading + d))
                .find(|h| self.keeps_fence(est, *h, a.throttle, need));
            match found {
                Some(h) => {
                    events.push(event(
                        EventKind::Shield,
                        format!(
                            "geofence: heading {:.0}° → {:.0}° to keep {:.1} m clearance (u = {:.1} m)",
                            a.heading.to_degrees(),
                            h.to_degrees(),
                            need,
                            u
                        ),
                        est.pose.position,
                    ));
                    a.heading = h;
                }
                None => {
                    hold = true;
                    events.push(event(
                        EventKind::Shield,
                        format!("geofence: no heading keeps {need:.1} m clearance (u = {u:.1} m); holding"),
                        est.pose.position,
                    ));
                }
            }
        }
        // the hull keeps moving along its present heading while the
        // autopilot turns: if that way breaks the fence, slow to steerage
        if !hold && a.throttle > self.config.steerage_throttle {
            let slow = self.config.steerage_throttle;
            if !self.keeps_fence(est, est.pose.heading, a.throttle, need)
                && self.keeps_fence(est, est.pose.heading, slow, need)
            {
                events.push(event(
                    EventKind::Shield,
                    format!("geofence: slowing to {slow:.0} N·m while turning away (u = {u:.1} m)"),
                    est.pose.position,
                ));
                a.throttle = slow;
            } else if !self.keeps_fence(est, est.pose.heading, slow, need) {
                events.push(event(
                    EventKind::Shield,
                    format!("geofence: present heading reaches the fence (u = {u:.1} m); stopping to turn"),
                    est.pose.position,
                ));
                a.throttle = 0.0;
            }
        }
        let clearance = self.map.clearance(est.pose.position);
        if !a.exact_fix && u >= self.config.force_fix_min_u && u >= clearance - self.config.hull_radius {
            a.exact_fix = true;
            events.push(event(
                EventKind::ForcedFix,
                format!("fence uncertain: u = {u:.1} m against {clearance:.1} m clearance; exact fix forced"),
                est.pose.position,
            ));
        }
        if hold {
            a.throttle = 0.0;
        }
        a.throttle = a.throttle.clamp(0.0, THROTTLE_MAX);
        self.last_heading = a.heading;
        Shielded {
            action: a,
            hold,
            events,
        }
    }
}

fn event(kind: EventKind, message: String, at: Vec2) -> Event {
    Event {
        kind,
        message,
        span: None,
        at: Some([at.x, at.y]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Pose;

    fn lake() -> Map {
        Map::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/maps/lake")))
            .expect("the shipped lake map loads")
    }

    /// The northernmost y on x = 56 with at least `clearance` to the shore.
    fn below_north_shore(map: &Map, clearance: f64) -> f64 {
        (0..400)
            .map(|k| 111.0 - k as f64 * 0.25)
            .find(|y| map.clearance(Vec2::new(56.0, *y)) >= clearance)
            .expect("open water south of the north shore")
    }

    fn est(x: f64, y: f64, heading: f64, r95: f64) -> Estimate {
        Estimate {
            pose: Pose::new(x, y, heading),
            speed: 1.5,
            yaw_rate: 0.0,
            r95,
        }
    }

    #[test]
    fn open_water_passes_unchanged() {
        let map = lake();
        let mut s = Shield::new(&map, ShieldConfig::default(), 0.0);
        let a = Action::new(60.0, 0.3, false);
        let out = s.filter(&est(56.0, 80.0, 0.3, 1.0), a, false);
        assert_eq!(out.action, a);
        assert!(!out.hold);
        assert!(out.events.is_empty());
    }

    #[test]
    fn heading_into_the_shore_is_turned_away_and_never_reaches_it() {
        let map = lake();
        let mut s = Shield::new(&map, ShieldConfig::default(), 0.0);
        // the point 5 m from the north shore on x = 56, heading straight at it
        let y = below_north_shore(&map, 5.0);
        let e = est(56.0, y, std::f64::consts::FRAC_PI_2, 2.0);
        let out = s.filter(&e, Action::new(85.0, std::f64::consts::FRAC_PI_2, false), false);
        assert!(out.hold || (out.action.heading - std::f64::consts::FRAC_PI_2).abs() > 0.1);
        assert!(out.events.iter().any(|ev| ev.kind == EventKind::Shield));
    }

    #[test]
    fn large_uncertainty_near_the_fence_forces_a_fix() {
        let map = lake();
        let mut s = Shield::new(&map, ShieldConfig::default(), 0.0);
        let y = below_north_shore(&map, 4.0);
        let e = est(56.0, y, 0.0, 8.0);
        let out = s.filter(&e, Action::new(30.0, 0.0, false), false);
        assert!(out.action.exact_fix);
        assert!(out.events.iter().any(|ev| ev.kind == EventKind::ForcedFix));
        // far from everything, the same u forces nothing
        let out = s.filter(&est(56.0, 80.0, 0.0, 8.0), Action::new(30.0, 0.0, false), false);
        assert!(!out.action.exact_fix);
    }

    #[test]
    fn limits_and_link_loss() {
        let map = lake();
        let mut s = Shield::new(&map, ShieldConfig::default(), 1.0);
        let out = s.filter(&est(56.0, 80.0, 0.0, 1.0), Action::new(500.0, f64::NAN, false), false);
        assert!(out.action.throttle <= THROTTLE_MAX);
        assert!(out.action.heading.is_finite());
        let out = s.filter(&est(56.0, 80.0, 0.0, 1.0), Action::new(60.0, 0.0, false), true);
        assert!(out.hold);
        assert_eq!(out.action.throttle, 0.0);
    }
}
