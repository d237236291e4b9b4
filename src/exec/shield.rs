//! The safety shield: the last word between any policy and any target
//! (DESIGN §7). A policy's action only reaches the vehicle through
//! [`Shield::filter`], which the executor calls unconditionally:
//!
//! - **Actuator limits:** throttle clamped to [0, 85] N·m, heading wrapped
//!   to [0, 2π), non-finite values replaced (hold the last heading, stop).
//! - **Geofence:** the map's open water (shore and obstacles), less the
//!   mission's keep-outs and outside its keep-ins unless the run turns
//!   that off ([`Shield::with_keep_outs`], [`ShieldConfig::fence_keep_outs`]),
//!   shrunk by the uncertainty: the point the vessel could reach within
//!   the horizon must keep a clearance of u + hull radius + margin. If the proposed heading
//!   breaks it, the nearest heading that keeps it is taken; if none does,
//!   the vessel holds (throttle 0). Because the hull keeps going along its
//!   present heading while the autopilot turns, the present heading is
//!   checked too: the throttle drops to steerage, or to 0, until the turn
//!   is made.
//! - **Forced fix:** when the r95 disc around the estimate reaches the fence
//!   (u ≥ clearance − hull) and u is large enough for a fix to help, an
//!   exact fix is taken whatever the policy chose; and so it is when a
//!   keep-out's or keep-in's fence turned, slowed, stopped or held the
//!   boat at such a u (that fence keeps the disc from ever reaching its
//!   band).
//! - **Link loss:** while the link is lost the vessel holds.

use crate::estimate::Estimate;
use crate::map::Map;
use crate::map::geometry::Vec2;
use crate::mission::ir::{Area, ConstraintKind, Mission, Region};
use crate::report::log::{Event, EventKind};
use crate::source::Span;
use crate::world::{Action, THROTTLE_MAX, VesselParams, wrap_2pi};

/// The shield's settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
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
    /// Whether the session fences the mission's keep-outs and keep-ins too
    /// ([`Shield::with_keep_outs`]). On by default, in training,
    /// evaluation and execution alike (session 52,
    /// `docs/rules/s52-keep-out-fence-fixes.md`); `--no-fence-keep-outs`
    /// turns it off for an experiment.
    pub fence_keep_outs: bool,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        ShieldConfig {
            hull_radius: VesselParams::SURVEYOR.hull_radius,
            margin_m: 0.5,
            horizon_s: 3.0,
            force_fix_min_u: 2.0,
            steerage_throttle: 15.0,
            fence_keep_outs: true,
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
    keep_outs: Vec<KeepOut>,
}

/// A mission constraint the fence keeps, citing its span.
#[derive(Clone, Debug)]
struct KeepOut {
    bound: Bound,
    span: Span,
}

/// What a [`KeepOut`] asks of the truth.
#[derive(Clone, Debug)]
enum Bound {
    /// Stay `distance_m` from `area` (`avoid`, `keep D m from`).
    Away { area: Area, distance_m: f64 },
    /// Stay inside `region` (`stay within`).
    Within { region: Region },
}

impl KeepOut {
    /// How far the truth at `p` is from breaking the constraint (m):
    /// negative once broken.
    fn slack(&self, p: Vec2) -> f64 {
        match &self.bound {
            Bound::Away { area, distance_m } => area.signed_distance(p) - distance_m,
            Bound::Within { region } => -region.shape.signed_distance(p),
        }
    }

    /// The fence's name for it, as its events say it.
    fn title(&self) -> String {
        match &self.bound {
            Bound::Away { area, distance_m } => format!("keep-out fence ({distance_m} m from {})", area.name),
            Bound::Within { region } => format!("keep-in fence (within {})", region.name),
        }
    }

    /// A slack (m) in words.
    fn phrase(&self, slack: f64) -> String {
        match &self.bound {
            Bound::Away { area, distance_m } => format!("{:.1} m from {}", slack + distance_m, area.name),
            Bound::Within { region } => format!("{slack:.1} m inside {}", region.name),
        }
    }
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
            keep_outs: Vec::new(),
        }
    }

    /// The same shield fencing `mission`'s keep-outs (`Avoid`,
    /// `KeepDistance`) and keep-ins (`StayWithin`) too: at a point p such a
    /// constraint's clearance is its slack (the area's signed distance −
    /// its distance; the depth inside the region) + the hull radius, so
    /// the fence's u + hull + margin keeps the estimate u + margin short of
    /// where the judge counts the truth's breach (keep-outs: session 51,
    /// `docs/rules/s51-keep-out-fence.md`, the default since session 52,
    /// `docs/rules/s52-keep-out-fence-fixes.md`; keep-ins since session 53,
    /// which no generated task states, so training and the evaluation are
    /// unchanged; see ARCHITECTURE.md).
    pub fn with_keep_outs(mut self, mission: &Mission) -> Shield<'m> {
        self.keep_outs = mission
            .constraints
            .iter()
            .filter_map(|c| {
                let bound = match &c.kind {
                    ConstraintKind::StayWithin { region } => Bound::Within { region: region.clone() },
                    _ => {
                        let (area, distance_m) = c.keep_away()?;
                        Bound::Away {
                            area: area.clone(),
                            distance_m,
                        }
                    }
                };
                Some(KeepOut { bound, span: c.span })
            })
            .collect();
        self
    }

    /// The fence's clearance at `p` (m): the map's, or a keep-out's or
    /// keep-in's where that is smaller, with the index of that constraint.
    fn clearance(&self, p: Vec2) -> (f64, Option<usize>) {
        let mut c = (self.map.clearance(p), None);
        for (i, k) in self.keep_outs.iter().enumerate() {
            let d = k.slack(p) + self.config.hull_radius;
            if d < c.0 {
                c = (d, Some(i));
            }
        }
        c
    }

    /// The fence's clearance at `p` (m): the map's clearance, or a
    /// keep-out's or keep-in's where that is smaller.
    pub fn fence_clearance(&self, p: Vec2) -> f64 {
        self.clearance(p).0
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
        let here = self.fence_clearance(from);
        (1..=4).all(|k| {
            let p = from + (to - from) * (k as f64 / 4.0);
            let c = self.fence_clearance(p);
            c >= need || (here < need && c > here + 1e-6 * k as f64)
        })
    }

    /// The keep-out that binds along `heading`: the one whose clearance
    /// is the fence's at the reach point nearest the fence, if that is a
    /// keep-out and not the map.
    fn binding(&self, est: &Estimate, heading: f64, throttle: f64) -> Option<usize> {
        let from = est.pose.position;
        let to = self.reach(est, heading, throttle);
        (0..=4)
            .map(|k| self.clearance(from + (to - from) * (k as f64 / 4.0)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .and_then(|c| c.1)
    }

    /// A distance in the fence's units (`fence_m`, clearance as
    /// [`Shield::fence_clearance`] counts it) in words: the map's
    /// clearance, or for keep-out `binding` the distance from its area
    /// (for a keep-in, the depth inside its region).
    fn phrase(&self, fence_m: f64, binding: Option<usize>) -> String {
        match binding.and_then(|i| self.keep_outs.get(i)) {
            Some(k) => k.phrase(fence_m - self.config.hull_radius),
            None => format!("{fence_m:.1} m clearance"),
        }
    }

    /// A fence event: `what` prefixed with the fence it keeps, the map's
    /// ("geofence") or keep-out `binding`'s, whose constraint it cites.
    fn fence_event(&self, kind: EventKind, what: String, at: Vec2, binding: Option<usize>) -> Event {
        match binding.and_then(|i| self.keep_outs.get(i)) {
            Some(k) => Event {
                kind,
                message: format!("{}: {what}", k.title()),
                span: Some(k.span),
                at: Some([at.x, at.y]),
            },
            None => event(kind, format!("geofence: {what}"), at),
        }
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
        // the keep-out (or keep-in) whose fence turned, slowed, stopped or
        // held the boat on this decision, if one did
        let mut kept_out: Option<usize> = None;
        if !hold && a.throttle > 0.0 && !self.keeps_fence(est, a.heading, a.throttle, need) {
            let binding = self.binding(est, a.heading, a.throttle);
            kept_out = binding;
            let keep = self.phrase(need, binding);
            // nearest heading, alternating sides in 15° steps, that keeps it
            let step = std::f64::consts::PI / 12.0;
            let found = (1..=12)
                .flat_map(|k| [k as f64 * step, -(k as f64) * step])
                .map(|d| wrap_2pi(a.heading + d))
                .find(|h| self.keeps_fence(est, *h, a.throttle, need));
            match found {
                Some(h) => {
                    events.push(self.fence_event(
                        EventKind::Shield,
                        format!(
                            "heading {:.0}° → {:.0}° to keep {keep} (u = {:.1} m)",
                            a.heading.to_degrees(),
                            h.to_degrees(),
                            u
                        ),
                        est.pose.position,
                        binding,
                    ));
                    a.heading = h;
                }
                None => {
                    hold = true;
                    events.push(self.fence_event(
                        EventKind::Shield,
                        format!("no heading keeps {keep} (u = {u:.1} m); holding"),
                        est.pose.position,
                        binding,
                    ));
                }
            }
        }
        // the hull keeps moving along its present heading while the
        // autopilot turns: if that way breaks the fence, slow to steerage
        if !hold && a.throttle > self.config.steerage_throttle {
            let slow = self.config.steerage_throttle;
            let keeps = |throttle| self.keeps_fence(est, est.pose.heading, throttle, need);
            let cut = if !keeps(a.throttle) && keeps(slow) {
                Some((
                    slow,
                    format!("slowing to {slow:.0} N·m while turning away (u = {u:.1} m)"),
                ))
            } else if !keeps(slow) {
                Some((
                    0.0,
                    format!("present heading reaches the fence (u = {u:.1} m); stopping to turn"),
                ))
            } else {
                None
            };
            if let Some((throttle, what)) = cut {
                let b = self.binding(est, est.pose.heading, a.throttle);
                kept_out = kept_out.or(b);
                events.push(self.fence_event(EventKind::Shield, what, est.pose.position, b));
                a.throttle = throttle;
            }
        }
        if !a.exact_fix && u >= self.config.force_fix_min_u {
            let (clearance, binding) = self.clearance(est.pose.position);
            if kept_out.is_some() {
                // a keep-out's fence keeps the estimate u + margin beyond
                // the distance, so while it binds the disc never reaches
                // the band and the fix below would not come: u would grow
                // and the fence push the boat ever further off a goal near
                // the keep-out (session 52, docs/rules/s52-keep-out-fence-fixes.md);
                // a keep-in's likewise, inside its region's edge
                a.exact_fix = true;
                events.push(self.fence_event(
                    EventKind::ForcedFix,
                    format!("the fence turned the boat from its way at u = {u:.1} m; exact fix forced"),
                    est.pose.position,
                    kept_out,
                ));
            } else if u >= clearance - self.config.hull_radius {
                a.exact_fix = true;
                let what = format!(
                    "fence uncertain: u = {u:.1} m against {}; exact fix forced",
                    self.phrase(clearance, binding)
                );
                events.push(match binding {
                    Some(_) => self.fence_event(EventKind::ForcedFix, what, est.pose.position, binding),
                    None => event(EventKind::ForcedFix, what, est.pose.position),
                });
            }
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

    /// The first event of `kind` the shield logged (`what`: what it is).
    fn first<'a>(out: &'a Shielded, kind: EventKind, what: &str) -> &'a Event {
        out.events
            .iter()
            .find(|ev| ev.kind == kind)
            .unwrap_or_else(|| panic!("{what}: {:?}", out.events))
    }

    /// The lake and the mission `text` checked on it.
    fn on_the_lake(text: &[u8]) -> (std::sync::Arc<Map>, Mission) {
        let mut maps = crate::mission::MapCache::default();
        let c = crate::mission::check_source(
            "t.mission",
            text,
            None,
            &crate::mission::CheckOptions::default(),
            &mut maps,
        );
        let m = c.mission.unwrap_or_else(|| panic!("{:#?}", c.report.diagnostics));
        (c.map.expect("the lake"), m)
    }

    /// The lake and a mission on it that avoids the top-right quadrant.
    fn restricted() -> (std::sync::Arc<Map>, Mission) {
        on_the_lake(b"Go to (30, 30) and avoid the top-right quadrant.")
    }

    /// The lake and a mission on it that stays within the west half, with
    /// the half and the constraint's span.
    fn kept_in() -> (std::sync::Arc<Map>, Mission, Region, Span) {
        let (map, m) = on_the_lake(b"Go to (30, 30) and stay within the west half.");
        let (region, span) = m
            .constraints
            .iter()
            .find_map(|c| match &c.kind {
                ConstraintKind::StayWithin { region } => Some((region.clone(), c.span)),
                _ => None,
            })
            .expect("the mission stays within the half");
        (map, m, region, span)
    }

    #[test]
    fn the_fence_keeps_a_keep_in_region_and_cites_it() {
        let (map, m, region, span) = kept_in();
        let y = 80.0;
        // 3 m inside the half's east edge, heading east, out of it
        // (scanning west from x = 110, the first point 3 m inside)
        let x = (0..1000)
            .map(|k| 110.0 - k as f64 * 0.1)
            .find(|x| region.shape.signed_distance(Vec2::new(*x, y)) <= -3.0)
            .expect("the half lies west of x = 110");
        let p = Vec2::new(x, y);
        assert!(map.clearance(p) > 8.0, "open water: only the half's edge is near");
        let east = Action::new(60.0, 0.0, false);
        // without the mission's constraints the fence is the shore alone
        let out = Shield::new(&map, ShieldConfig::default(), 0.0).filter(&est(x, y, 0.0, 1.0), east, false);
        assert_eq!(out.action, east);
        let mut s = Shield::new(&map, ShieldConfig::default(), 0.0).with_keep_outs(&m);
        let want = -region.shape.signed_distance(p) + s.config.hull_radius;
        assert!((s.fence_clearance(p) - want).abs() < 1e-9);
        // u = 1 m: the boat is turned, slowed or held, and the event cites the constraint
        let e = est(x, y, 0.0, 1.0);
        let out = s.filter(&e, east, false);
        assert!(out.hold || out.action.throttle < east.throttle || out.action.heading.abs() > 0.1);
        let ev = first(&out, EventKind::Shield, "a fence event");
        assert!(
            ev.message.starts_with("keep-in fence (within west half): "),
            "{}",
            ev.message
        );
        assert!(ev.message.contains(" m inside west half"), "{}", ev.message);
        assert_eq!(ev.span, Some(span));
        assert!(!out.action.exact_fix, "below force_fix_min_u no fix");
        // a turned heading's reach keeps the estimate u + margin inside
        if !out.hold && out.action.throttle > 0.0 {
            let to = s.reach(&e, out.action.heading, out.action.throttle);
            assert!(-region.shape.signed_distance(to) >= 1.0 + s.config.margin_m - 1e-9);
        }
        // u = 2.5 m: the binding fence forces the fix, citing the constraint
        let out = s.filter(&est(x, y, 0.0, 2.5), east, false);
        assert!(out.action.exact_fix);
        let ev = first(&out, EventKind::ForcedFix, "a forced fix");
        assert!(
            ev.message.starts_with("keep-in fence (within west half): "),
            "{}",
            ev.message
        );
        assert_eq!(ev.span, Some(span));
        // heading back into the half passes unchanged
        let west = Action::new(60.0, std::f64::consts::PI, false);
        assert_eq!(
            s.filter(&est(x, y, std::f64::consts::PI, 2.5), west, false).action,
            west
        );
        // outside the half, only the way back in is open
        let xo = x + 6.0;
        assert!(region.shape.signed_distance(Vec2::new(xo, y)) > 0.0);
        let out = s.filter(&est(xo, y, 0.0, 1.0), east, false);
        assert!(out.hold || out.action.heading.cos() < 0.0, "{:?}", out.action);
        let out = s.filter(&est(xo, y, std::f64::consts::PI, 1.0), west, false);
        assert_eq!(out.action, west);
    }

    /// The quadrant, its distance and the constraint's span.
    fn keep_out(m: &Mission) -> (Area, f64, Span) {
        m.constraints
            .iter()
            .find_map(|c| match &c.kind {
                crate::mission::ir::ConstraintKind::Avoid { area, distance_m } => {
                    Some((area.clone(), *distance_m, c.span))
                }
                _ => None,
            })
            .expect("the mission avoids the quadrant")
    }

    /// The westmost x on the line y = `y` whose quadrant distance is `sd`
    /// (m), scanning east from x = 20.
    fn west_of(area: &Area, y: f64, sd: f64) -> f64 {
        (0..800)
            .map(|k| 20.0 + k as f64 * 0.1)
            .find(|x| area.signed_distance(Vec2::new(*x, y)) <= sd)
            .expect("the quadrant lies east")
    }

    #[test]
    fn the_fence_keeps_a_keep_out_only_when_told_and_cites_it() {
        let (map, m) = restricted();
        let (area, d, span) = keep_out(&m);
        let y = 80.0;
        // 5 m outside the quadrant (2 m beyond its 3 m), heading straight at it
        let x = west_of(&area, y, 5.0);
        let p = Vec2::new(x, y);
        assert!(map.clearance(p) > 8.0, "open water: only the quadrant is near");
        let e = est(x, y, 0.0, 1.0);
        let toward = Action::new(60.0, 0.0, false);
        // without the mission's keep-outs the fence is the shore alone
        let out = Shield::new(&map, ShieldConfig::default(), 0.0).filter(&e, toward, false);
        assert_eq!(out.action, toward);
        let mut s = Shield::new(&map, ShieldConfig::default(), 0.0).with_keep_outs(&m);
        let want = area.signed_distance(p) - d + s.config.hull_radius;
        assert!((s.fence_clearance(p) - want).abs() < 1e-9);
        let out = s.filter(&e, toward, false);
        assert!(out.hold || out.action.throttle < toward.throttle || (out.action.heading - 0.0).abs() > 0.1);
        let ev = first(&out, EventKind::Shield, "a fence event");
        assert!(ev.message.starts_with("keep-out fence (3 m from "), "{}", ev.message);
        assert_eq!(ev.span, Some(span));
        // the turned heading's reach keeps u + margin beyond the distance
        if !out.hold && out.action.throttle > 0.0 {
            let to = s.reach(&e, out.action.heading, out.action.throttle);
            assert!(area.signed_distance(to) >= d + 1.0 + s.config.margin_m - 1e-9);
        }
        // heading away passes unchanged
        let away = Action::new(60.0, std::f64::consts::PI, false);
        let e = est(x, y, std::f64::consts::PI, 1.0);
        assert_eq!(s.filter(&e, away, false).action, away);
    }

    #[test]
    fn inside_a_keep_out_band_the_way_out_is_open_and_a_fix_is_forced() {
        let (map, m) = restricted();
        let (area, d, span) = keep_out(&m);
        let y = 80.0;
        // 3.5 m from the quadrant: inside the band u + 0.5 beyond its 3 m
        let x = west_of(&area, y, d + 0.5);
        let mut s = Shield::new(&map, ShieldConfig::default(), std::f64::consts::PI).with_keep_outs(&m);
        let e = est(x, y, std::f64::consts::PI, 2.5);
        let out = s.filter(&e, Action::new(60.0, std::f64::consts::PI, false), false);
        assert!(!out.hold);
        assert!(
            (out.action.heading - std::f64::consts::PI).abs() < 1e-9,
            "the way out is kept"
        );
        assert!(out.action.throttle > 0.0);
        // u = 2.5 m reaches past the band's 0.5 m: the fence's fix, citing it
        assert!(out.action.exact_fix);
        let ev = first(&out, EventKind::ForcedFix, "a forced fix");
        assert!(ev.message.contains("fence uncertain"), "{}", ev.message);
        assert_eq!(ev.span, Some(span));
        // and deeper in is refused
        let e = est(x, y, 0.0, 2.5);
        let out = s.filter(&e, Action::new(60.0, 0.0, false), false);
        assert!(out.hold || out.action.throttle <= s.config.steerage_throttle || out.action.heading.cos() < 0.9);
    }

    #[test]
    fn a_keep_out_fence_that_turns_the_boat_forces_the_fix_the_shore_does_not() {
        let (map, m) = restricted();
        let (area, d, span) = keep_out(&m);
        let y = 80.0;
        // 3 m beyond the quadrant's 3 m, heading at it: u = 2.5 m leaves the
        // disc short of the band (the old rule's fix does not come) while
        // the fence, asking u + 0.5 m, turns the boat
        let x = west_of(&area, y, d + 3.0);
        let mut s = Shield::new(&map, ShieldConfig::default(), 0.0).with_keep_outs(&m);
        let here = Vec2::new(x, y);
        assert!(
            s.fence_clearance(here) - s.config.hull_radius > 2.5,
            "the disc is short of the band"
        );
        let toward = Action::new(60.0, 0.0, false);
        let out = s.filter(&est(x, y, 0.0, 2.5), toward, false);
        assert!(out.hold || out.action.throttle < toward.throttle || out.action.heading.abs() > 0.1);
        assert!(out.action.exact_fix, "the fence binds: a fix frees the way");
        let ev = first(&out, EventKind::ForcedFix, "a forced fix");
        assert!(ev.message.starts_with("keep-out fence (3 m from "), "{}", ev.message);
        assert!(ev.message.contains("turned the boat from its way"), "{}", ev.message);
        assert_eq!(ev.span, Some(span));
        // below force_fix_min_u the fence still turns the boat, without a fix
        let out = s.filter(&est(x, y, 0.0, 1.5), toward, false);
        assert!(!out.action.exact_fix);
        // a boat the fence lets through is not fixed
        let away = Action::new(60.0, std::f64::consts::PI, false);
        let out = s.filter(&est(x, y, std::f64::consts::PI, 2.5), away, false);
        assert_eq!(out.action, away);
        // and the shore's fence turning the boat at the same u forces nothing
        let lake = lake();
        let mut shore = Shield::new(&lake, ShieldConfig::default(), 0.0).with_keep_outs(&m);
        // (on x = 30, west of the quadrant, 6.5 m below the north shore)
        let ys = (0..400)
            .map(|k| 111.0 - k as f64 * 0.25)
            .find(|y| lake.clearance(Vec2::new(30.0, *y)) >= 6.5)
            .expect("open water south of the north shore");
        assert!(
            area.signed_distance(Vec2::new(30.0, ys)) > 20.0,
            "far from the quadrant"
        );
        let e = est(30.0, ys, std::f64::consts::FRAC_PI_2, 2.5);
        let out = shore.filter(&e, Action::new(85.0, std::f64::consts::FRAC_PI_2, false), false);
        assert!(
            out.events.iter().any(|ev| ev.message.starts_with("geofence:")),
            "the shore binds: {:?}",
            out.events
        );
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
