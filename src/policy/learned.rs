//! Trained policies behind the [`Policy`] interface: a shipped model
//! folder (`models/NAME/`: `actor.safetensors` + `card.json`) read into a
//! [`FastMlp`], acting greedily (a_c = tanh μ, η = the likelier value).
//!
//! Every learned method gets the same two masks on η, in training and in
//! execution alike ([`FixMask`]): no fix once the mission's GPS budget is
//! spent, none inside a no-GPS zone. The network cannot see the budget or
//! the zones, and a policy must never break a stated constraint by choice.
//!
//! HEU (DESIGN §6) is SAC's navigation with η from fixed distance rules
//! ([`HeuRules`]) instead of the network's head.

use super::nn::{FastMlp, Mlp};
use super::observation::ObsVariant;
use super::sac::{Algo, action_of, greedy};
use super::{Observation, Policy, PolicyError};
use crate::map::Map;
use crate::map::geometry::{Shape, Vec2};
use crate::mission::ir::ConstraintKind;
use crate::plan::Plan;
use crate::world::Action;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The budget and no-GPS masks on η.
#[derive(Clone, Debug, Default)]
pub struct FixMask {
    budget: Option<u32>,
    used: u32,
    no_gps: Vec<Shape>,
}

impl FixMask {
    pub fn new(plan: &Plan) -> FixMask {
        FixMask {
            budget: plan.mission.max_fixes(),
            used: 0,
            no_gps: plan
                .mission
                .constraints
                .iter()
                .filter_map(|c| match &c.kind {
                    ConstraintKind::NoGpsIn { region } => Some(region.shape.clone()),
                    _ => None,
                })
                .collect(),
        }
    }

    /// Whether a fix may be asked for at the estimate `p`.
    pub fn allowed(&self, p: Vec2) -> bool {
        self.budget.is_none_or(|b| self.used < b) && !self.no_gps.iter().any(|s| s.contains(p))
    }

    /// `want` masked; counts the fix when it goes through.
    pub fn apply(&mut self, want: bool, p: Vec2) -> bool {
        let ok = want && self.allowed(p);
        if ok {
            self.used += 1;
        }
        ok
    }
}

/// HEU's fixed distance rules: an exact fix when u exceeds `near_u_m`
/// within `near_m` of an obstacle or the shore or of the current goal,
/// and when it exceeds `far_u_m` anywhere.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeuRules {
    pub near_m: f64,
    pub near_u_m: f64,
    pub far_u_m: f64,
}

impl Default for HeuRules {
    fn default() -> Self {
        HeuRules {
            near_m: 8.0,
            near_u_m: 1.0,
            far_u_m: 4.0,
        }
    }
}

impl HeuRules {
    pub fn wants_fix(&self, obs: &Observation, clearance: f64) -> bool {
        let near = clearance <= self.near_m || (obs.goal_leg && obs.d_goal <= self.near_m);
        obs.u > if near { self.near_u_m } else { self.far_u_m }
    }
}

/// A model folder's `card.json` (the fields a loader needs; the card
/// carries more, see `guidec train`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ModelCard {
    pub name: String,
    pub algorithm: String,
    pub observation: ObservationCard,
    #[serde(flatten)]
    pub rest: HashMap<String, serde_json::Value>,
}

/// The observation a model was trained on.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ObservationCard {
    pub variant: ObsVariant,
    pub length: usize,
    #[serde(default)]
    pub features: Vec<String>,
    #[serde(default)]
    pub normalisation: String,
}

/// A trained actor acting greedily.
#[derive(Clone, Debug)]
pub struct LearnedPolicy {
    name: String,
    variant: ObsVariant,
    net: FastMlp,
    heu: Option<HeuRules>,
    mask: FixMask,
    map: Option<std::sync::Arc<Map>>,
}

impl LearnedPolicy {
    /// A policy from an actor network (`name` is what logs show).
    pub fn from_actor(name: &str, variant: ObsVariant, actor: &Mlp) -> Result<LearnedPolicy, PolicyError> {
        let net = actor.to_fast().map_err(|e| PolicyError::Load {
            path: PathBuf::from(name),
            why: e.to_string(),
        })?;
        Ok(LearnedPolicy::from_fast(name, variant, net))
    }

    pub fn from_fast(name: &str, variant: ObsVariant, net: FastMlp) -> LearnedPolicy {
        LearnedPolicy {
            name: name.to_string(),
            variant,
            net,
            heu: None,
            mask: FixMask::default(),
            map: None,
        }
    }

    /// Loads `dir/card.json` and `dir/actor.safetensors`, checking that
    /// the network's input width is the card's observation length.
    pub fn load(dir: &Path) -> Result<LearnedPolicy, PolicyError> {
        let err = |why: String| PolicyError::Load {
            path: dir.to_path_buf(),
            why,
        };
        let card_path = dir.join("card.json");
        let text = std::fs::read_to_string(&card_path).map_err(|e| err(format!("{}: {e}", card_path.display())))?;
        let card: ModelCard =
            serde_json::from_str(&text).map_err(|e| err(format!("{}: not a model card: {e}", card_path.display())))?;
        if card.observation.length != card.observation.variant.len() {
            return Err(err(format!(
                "the card's observation length {} is not the {:?} layout's {} (trained with another build?)",
                card.observation.length,
                card.observation.variant,
                card.observation.variant.len()
            )));
        }
        let weights = dir.join("actor.safetensors");
        let tensors = candle_core::safetensors::load(&weights, &candle_core::Device::Cpu)
            .map_err(|e| err(format!("{}: {e}", weights.display())))?;
        let actor = Mlp::from_named("actor", &tensors).map_err(|e| err(format!("{}: {e}", weights.display())))?;
        if actor.inputs() != card.observation.length || actor.outputs() != super::sac::ACTOR_OUT {
            return Err(err(format!(
                "{}: the actor maps {} inputs to {} outputs; the card says {} → {}",
                weights.display(),
                actor.inputs(),
                actor.outputs(),
                card.observation.length,
                super::sac::ACTOR_OUT
            )));
        }
        let mut p = LearnedPolicy::from_actor(&card.name, card.observation.variant, &actor)?;
        if Algo::parse(&card.algorithm).is_none() {
            return Err(err(format!("unknown algorithm `{}` in the card", card.algorithm)));
        }
        p.name = card.name;
        Ok(p)
    }

    /// HEU: this policy's navigation, η from `rules`.
    pub fn with_heu(mut self, name: &str, rules: HeuRules) -> LearnedPolicy {
        self.name = name.to_string();
        self.heu = Some(rules);
        self
    }
}

impl Policy for LearnedPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, plan: &Plan, map: &Map) {
        self.mask = FixMask::new(plan);
        self.map = self.heu.map(|_| std::sync::Arc::new(map.clone()));
    }

    fn act(&mut self, obs: &Observation) -> Action {
        let f = obs.features(self.variant);
        let out = self.net.forward(&f);
        let (a, mut exact) = greedy(&out);
        if let (Some(rules), Some(map)) = (&self.heu, &self.map) {
            exact = rules.wants_fix(obs, map.clearance(obs.estimate.pose.position));
        }
        let p = obs.estimate.pose.position;
        let exact = self.mask.apply(exact, p);
        action_of(a, exact, obs.estimate.pose.heading, obs.theta_goal)
    }
}
