//! Targets: where the executor's commands go and where its sensing comes
//! from. `sim` is the world of `crate::world` in-process; `asv` is a boat
//! (or `guidec vehicle`) over MAVLink 2. A target knows nothing of the
//! mission language: it takes shielded actions and returns what the
//! vehicle's sensors said over one decision step.

use crate::world::collision::Collision;
use crate::world::sensors::{GpsFix, ImuSample};
use crate::world::{Action, Pose, VesselState};
use serde::Serialize;

/// What the executor asks of the vehicle for the next decision step. The
/// action has already passed the safety shield.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Command {
    /// Throttle, heading setpoint and whether to take an exact fix.
    pub action: Action,
    /// Stop and hold position (throttle 0) instead of executing `action`'s
    /// motion; a requested fix is still taken.
    pub hold: bool,
}

/// The autopilot mode the vehicle reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleMode {
    /// Accepting setpoints (ArduPilot GUIDED).
    Guided,
    /// Stopped by the vehicle itself (ArduPilot HOLD, e.g. its failsafe).
    Hold,
    /// Anything else (MANUAL, AUTO, ...): the executor does not command it.
    Other,
}

/// The state of the link to the vehicle over the last step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum LinkState {
    /// Everything expected arrived.
    Ok,
    /// Some samples were lost; the estimator dead-reckoned over the gap.
    Degraded { lost_samples: u32 },
    /// Nothing heard from the vehicle for `silence_s` seconds (wall time).
    Lost { silence_s: f64 },
}

/// What one decision step sensed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Sensed {
    /// Vehicle time at the end of the step (s since the run started).
    pub t: f64,
    /// IMU / heading / water-speed samples that arrived, oldest first.
    /// Each sample's `dt` covers the time since the previous one, so a
    /// lost sample widens the next one's window.
    pub samples: Vec<ImuSample>,
    /// The exact fix, when one was requested and arrived.
    pub gps: Option<GpsFix>,
    /// Collisions that began in the step (known to the simulator only).
    pub collisions: Vec<Collision>,
    /// The true state at the end of the step (simulator only).
    pub truth: Option<VesselState>,
    /// The vehicle's mode.
    pub mode: VehicleMode,
    /// Link health.
    pub link: LinkState,
    /// Answers to the step's fix requests that could not be used as an
    /// exact fix (none when none came or all were good).
    pub fix_refused: Refusals,
}

/// The answers one step refused: how many, and the last
/// [`Refusals::KEPT`] of them, oldest first. Bounded, so a vehicle that
/// floods bad answers costs no memory.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Refusals {
    recent: Vec<FixRefused>,
    total: usize,
}

impl Refusals {
    /// How many refusals are kept.
    pub const KEPT: usize = 32;

    pub fn push(&mut self, why: FixRefused) {
        if self.recent.len() >= Self::KEPT {
            self.recent.remove(0);
        }
        self.recent.push(why);
        self.total += 1;
    }

    /// The last [`Refusals::KEPT`] refusals, oldest first.
    pub fn recent(&self) -> &[FixRefused] {
        &self.recent
    }

    pub fn last(&self) -> Option<&FixRefused> {
        self.recent.last()
    }

    /// How many answers were refused, kept or not.
    pub fn total(&self) -> usize {
        self.total
    }

    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    pub fn clear(&mut self) {
        self.recent.clear();
        self.total = 0;
    }
}

/// A GPS answer the target would not hand the estimator as an exact fix.
/// Receivers send these for real: no lock yet after a cold start, a lost
/// lock under a bridge, a glitch that reports (0, 0) or garbage.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "why", rename_all = "snake_case")]
pub enum FixRefused {
    /// The receiver has no position (GPS_RAW_INT fix type below 2-D).
    NoPosition {
        /// The fix type it reported, as MAVLink names it.
        fix_type: String,
    },
    /// A latitude or longitude that is not on the Earth.
    NotOnEarth {
        /// Latitude as sent (degrees).
        lat_deg: f64,
        /// Longitude as sent (degrees).
        lon_deg: f64,
    },
    /// The vehicle answered the request with a COMMAND_ACK other than
    /// accepted (no GPS fitted, the message not supported, …).
    Denied {
        /// The MAV_RESULT, as MAVLink names it.
        result: String,
    },
    /// A position far outside the mission's map.
    OffMap {
        /// Distance from the map's edge (m).
        distance_m: f64,
        /// How far off the map a fix may lie (m).
        margin_m: f64,
    },
}

impl std::fmt::Display for FixRefused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FixRefused::NoPosition { fix_type } => write!(f, "the receiver has no position ({fix_type})"),
            FixRefused::Denied { result } => write!(f, "the vehicle refused the request ({result})"),
            FixRefused::NotOnEarth { lat_deg, lon_deg } => {
                write!(
                    f,
                    "latitude {lat_deg:.7}°, longitude {lon_deg:.7}° is not a place on Earth"
                )
            }
            FixRefused::OffMap { distance_m, margin_m } => write!(
                f,
                "the position is {distance_m:.0} m off the map (a fix may lie at most {margin_m:.0} m off it)"
            ),
        }
    }
}

/// Why a target failed.
#[derive(Debug, thiserror::Error)]
pub enum TargetError {
    /// It could not start: bad address, no vehicle, refused mode change.
    #[error("cannot start: {0}")]
    Start(String),
    /// The link is gone for longer than the abort timeout.
    #[error("link lost: {0}")]
    LinkLost(String),
    /// Someone else has the vehicle (a pilot switched its mode, it
    /// disarmed): the target let go of it and will not take it back.
    #[error("taken over: {0}")]
    Override(String),
    /// Anything else on the way.
    #[error("{0}")]
    Io(String),
}

/// A vehicle the executor can drive.
pub trait Target {
    /// `sim` or `asv`.
    fn name(&self) -> &'static str;
    /// Connects and makes the vehicle ready to take setpoints (GUIDED).
    /// Returns the vehicle's own idea of its start pose when it has one
    /// (e.g. from a first fix); the executor otherwise starts from the
    /// plan's start pose.
    fn start(&mut self) -> Result<Option<Pose>, TargetError>;
    /// Sends `cmd` and returns what was sensed over the next decision step
    /// (1 s of vehicle time).
    fn step(&mut self, cmd: &Command) -> Result<Sensed, TargetError>;
    /// Stops the vehicle (throttle 0, hold) at the end of a run or on abort.
    fn stop(&mut self) -> Result<(), TargetError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_count_all_and_keep_the_last_few() {
        let mut r = Refusals::default();
        assert!(r.is_empty() && r.last().is_none());
        for i in 0..100 {
            r.push(FixRefused::NoPosition {
                fix_type: format!("T{i}"),
            });
        }
        assert_eq!(r.total(), 100);
        assert_eq!(r.recent().len(), Refusals::KEPT);
        let first = 100 - Refusals::KEPT;
        assert_eq!(
            r.recent()[0],
            FixRefused::NoPosition {
                fix_type: format!("T{first}")
            }
        );
        assert_eq!(r.last(), Some(&FixRefused::NoPosition { fix_type: "T99".into() }));
        r.clear();
        assert!(r.is_empty() && r.recent().is_empty() && r.total() == 0);
    }
}
