//! Policies: what decides the action from an observation. Every policy —
//! trained networks and rule-based controllers alike — sits behind one
//! trait, [`Policy`], fed by the one observation builder
//! ([`observation::ObservationBuilder`]) and scored by the one reward
//! ([`reward`]), so training, evaluation and execution cannot drift apart.
//!
//! Until trained G-SAC weights ship, the default policy is [`tracker`]: a
//! TSUM-guided route tracker (pure pursuit along the plan's legs, an exact
//! fix whenever u(s) exceeds a fraction of the TSUM's U^τ(x̂), within the
//! mission's GPS budget and outside its no-GPS zones). [`raa`] is the
//! risk-aware A* baseline; [`episode`] and [`eval`] make and score the
//! episodes of Table I.

pub mod episode;
pub mod eval;
pub mod observation;
pub mod raa;
pub mod reward;
pub mod tracker;

use crate::map::Map;
use crate::plan::Plan;
use crate::world::Action;
pub use observation::{LegTracker, ObsVariant, Observation, ObservationBuilder};

/// A decision maker.
pub trait Policy {
    /// Its name as the CLI and the logs spell it.
    fn name(&self) -> &str;
    /// Prepares for a run of `plan` on `map` (budgets, zones, planning,
    /// recurrent state).
    fn reset(&mut self, plan: &Plan, map: &Map);
    /// The action for this decision.
    fn act(&mut self, obs: &Observation) -> Action;
}

/// The policies `guidec run` knows by name.
pub const POLICY_NAMES: &[&str] = &["tracker", "raa"];

/// Why a policy could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("unknown policy `{name}`{hint}; known policies: {known}")]
    Unknown { name: String, hint: String, known: String },
}

/// A policy by name. `g-sac` (the mission language's default) resolves to
/// the tracker until trained weights ship, and says so on stderr-facing
/// callers through [`resolve_name`].
pub fn by_name(name: &str) -> Result<Box<dyn Policy>, PolicyError> {
    match resolve_name(name) {
        Some("tracker") => Ok(Box::new(tracker::Tracker::new(tracker::TrackerConfig::default()))),
        Some("raa") => Ok(Box::new(raa::Raa::new(raa::RaaConfig::default()))),
        _ => {
            let hint = crate::diagnostic::did_you_mean(name, POLICY_NAMES.iter().copied())
                .first()
                .map(|s| format!(" (did you mean `{s}`?)"))
                .unwrap_or_default();
            Err(PolicyError::Unknown {
                name: name.to_string(),
                hint,
                known: POLICY_NAMES.join(", "),
            })
        }
    }
}

/// The shipped policy a name stands for: `g-sac` (the mission default) is
/// served by the tracker until G-SAC weights are in `models/`.
pub fn resolve_name(name: &str) -> Option<&'static str> {
    match name {
        "tracker" | "g-sac" => Some("tracker"),
        "raa" => Some("raa"),
        _ => None,
    }
}
