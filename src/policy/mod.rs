//! Policies: what decides the action from an observation. Every policy —
//! trained networks and rule-based controllers alike — sits behind one
//! trait, [`Policy`], fed by the one observation builder
//! ([`observation::ObservationBuilder`]) and scored by the one reward
//! ([`reward`]), so training, evaluation and execution cannot drift apart.
//!
//! The learned methods: [`sac`] (G-SAC, SAC, SAC-P: twin critics, target
//! networks, automatic temperatures, the hybrid action), its networks
//! ([`nn`]) and replay buffer ([`replay`]), the trainer ([`train`]), and
//! [`learned`], which serves a trained actor (and HEU) behind [`Policy`].
//! Without weights: [`tracker`], a TSUM-guided route tracker, and [`raa`],
//! the risk-aware A* baseline. [`episode`] and [`eval`] make and score the
//! episodes of Table I.

pub mod episode;
pub mod eval;
pub mod learned;
pub mod nn;
pub mod observation;
pub mod ppo;
pub mod raa;
pub mod replay;
pub mod reward;
pub mod sac;
pub mod tracker;
pub mod train;
mod wide;

use crate::map::Map;
use crate::plan::Plan;
use crate::world::Action;
pub use observation::{LegTracker, ObsVariant, Observation, ObservationBuilder};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

/// A decision maker.
pub trait Policy {
    /// Its name as the CLI and the logs spell it.
    fn name(&self) -> &str;
    /// Prepares for a run of `plan` on `map` (budgets, zones, planning,
    /// recurrent state); `seed` is the run's, for a policy that draws
    /// (G-PPO's sampled η), so a run stays deterministic per seed.
    fn reset(&mut self, plan: &Plan, map: &Map, seed: u64);
    /// The action for this decision.
    fn act(&mut self, obs: &Observation) -> Action;
    /// The model folder and weights it acts from; `None` for a policy
    /// without weights (the tracker, RAA) or with weights made in memory.
    fn model(&self) -> Option<learned::ModelIdentity> {
        None
    }
}

/// The policies `guidec run` and `guidec eval` know by name: the shipped
/// models (`models/NAME/`), HEU (the SAC model's navigation with distance
/// rules for fixes), and the planners and controllers that need no weights.
pub const POLICY_NAMES: &[&str] = &[
    "g-sac", "sac", "sac-p", "b-sac", "cvar", "g-ppo", "heu", "raa", "tracker",
];

/// Why a policy could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("unknown policy `{name}`{hint}; known policies: {known}, or a model folder")]
    Unknown { name: String, hint: String, known: String },
    #[error("cannot load the model in {path}: {why}")]
    Load { path: std::path::PathBuf, why: String },
}

/// Where shipped models are looked for: `$GUIDEC_MODELS` (a path list),
/// `./models`, then the source tree's `models/`.
pub fn model_search_path() -> Vec<PathBuf> {
    let mut v = Vec::new();
    if let Some(p) = std::env::var_os("GUIDEC_MODELS") {
        v.extend(std::env::split_paths(&p));
    }
    v.push(PathBuf::from("models"));
    v.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("models"));
    v
}

/// The folder of the shipped model `name`, if one is installed.
pub fn locate_model(name: &str) -> Option<PathBuf> {
    model_search_path()
        .into_iter()
        .map(|d| d.join(name))
        .find(|d| d.join("card.json").is_file())
}

fn load_cached(dir: &Path) -> Result<learned::LearnedPolicy, PolicyError> {
    static CACHE: OnceLock<Mutex<HashMap<PathBuf, learned::LearnedPolicy>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    if let Ok(c) = cache.lock()
        && let Some(p) = c.get(dir)
    {
        return Ok(p.clone());
    }
    let p = learned::LearnedPolicy::load(dir)?;
    if let Ok(mut c) = cache.lock() {
        c.insert(dir.to_path_buf(), p.clone());
    }
    Ok(p)
}

fn shipped(name: &str) -> Result<learned::LearnedPolicy, PolicyError> {
    let dir = locate_model(name).ok_or_else(|| PolicyError::Load {
        path: PathBuf::from("models").join(name),
        why: format!(
            "no `{name}` model is installed (looked in {}); train one with `guidec train --algo {name} --out models/{name}`",
            model_search_path()
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    })?;
    load_cached(&dir)
}

/// A policy by name, or a model folder by path (one holding `card.json`).
pub fn by_name(name: &str) -> Result<Box<dyn Policy>, PolicyError> {
    match name {
        "tracker" => Ok(Box::new(tracker::Tracker::new(tracker::TrackerConfig::default()))),
        "raa" => Ok(Box::new(raa::Raa::new(raa::RaaConfig::default()))),
        "g-sac" | "sac" | "sac-p" | "b-sac" | "cvar" | "g-ppo" => Ok(Box::new(shipped(name)?)),
        "heu" => Ok(Box::new(shipped("sac")?.with_heu("heu", learned::HeuRules::default()))),
        _ if Path::new(name).join("card.json").is_file() => Ok(Box::new(load_cached(Path::new(name))?)),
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
