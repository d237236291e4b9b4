//! Trained policies behind the [`Policy`] interface: a shipped model
//! folder (`models/NAME/`: `actor.safetensors` + `card.json`) read into a
//! [`FastMlp`], acting greedily on the continuous part (a_c = tanh μ) and
//! on η as its card says ([`EtaMode`]): the likelier value (the SAC
//! family), or drawn from the head's probabilities by a generator seeded
//! with the run's seed (G-PPO, whose Bernoulli stays soft: see
//! [`EtaMode::Sampled`]).
//!
//! Every learned method gets the same two masks on η, in training and in
//! execution alike ([`FixMask`]): no fix once the mission's GPS budget is
//! spent, none inside a no-GPS zone. The network cannot see the budget or
//! the zones, and a policy must never break a stated constraint by choice.
//! A model whose card names a `fix_floor` (G-SAC and G-PPO, which see U^τ)
//! has a third at run time: no fix while u is below that fraction of the
//! smallest U^τ at the estimate and one crop step ahead
//! ([`FixMask::with_floor`]), where a fix buys nothing the task counts;
//! one whose card names a `fix_min_u` has a fourth: no fix while u is
//! below that many metres ([`FixMask::with_min_u`]), where a fix barely
//! shrinks the disc.
//!
//! HEU (DESIGN §6) is SAC's navigation with η from fixed distance rules
//! ([`HeuRules`]) instead of the network's head.

use super::nn::{FastMlp, Mlp};
use super::observation::ObsVariant;
use super::sac::{Algo, action_of, greedy, p_exact};
use super::{Observation, Policy, PolicyError};
use crate::map::Map;
use crate::mission::ir::{Constraint, ConstraintKind};
use crate::plan::Plan;
use crate::world::Action;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The masks on η: the mission's GPS budget and no-GPS zones, and, for the
/// GUIDEd methods' shipped actors, the TSUM floor.
#[derive(Clone, Debug, Default)]
pub struct FixMask {
    /// The mission's constraints on fixes (budgets, no-GPS zones).
    gps: Vec<Constraint>,
    used: u32,
    floor: Option<f64>,
    min_u: Option<f64>,
}

impl FixMask {
    pub fn new(plan: &Plan) -> FixMask {
        FixMask {
            gps: plan
                .mission
                .constraints
                .iter()
                .filter(|c| {
                    matches!(
                        c.kind,
                        ConstraintKind::GpsBudget { .. } | ConstraintKind::NoGpsIn { .. }
                    )
                })
                .cloned()
                .collect(),
            used: 0,
            floor: None,
            min_u: None,
        }
    }

    /// The same mask refusing a fix while u < `floor` × the smallest U^τ
    /// at the estimate and one crop step ahead
    /// ([`Observation::nearby_tolerance`]): the estimate is then well
    /// inside what the task tolerates there, and a fix buys nothing the
    /// task counts. `None` (every method but G-SAC and G-PPO) leaves η
    /// alone.
    pub fn with_floor(mut self, floor: Option<f64>) -> FixMask {
        self.floor = floor;
        self
    }

    /// The same mask refusing a fix while u < `min_u` metres: a fix alone
    /// leaves r95 ≈ 1.2 m, so an estimate already about that precise gains
    /// little from another. `None` (every method but G-SAC and G-PPO)
    /// leaves η alone.
    pub fn with_min_u(mut self, min_u: Option<f64>) -> FixMask {
        self.min_u = min_u;
        self
    }

    /// Whether a fix may be asked for at the estimate `est`.
    pub fn allowed(&self, est: &crate::estimate::Estimate) -> bool {
        let (p, reach) = (est.pose.position, est.fix_reach());
        !self.gps.iter().any(|c| c.forbids_fix(p, reach, u64::from(self.used)))
    }

    /// `want` masked at the observation `obs`; counts the fix when it
    /// goes through.
    pub fn apply(&mut self, want: bool, obs: &Observation) -> bool {
        let ok = want
            && self.allowed(&obs.estimate)
            && self.floor.is_none_or(|f| obs.u >= f * obs.nearby_tolerance(1))
            && self.min_u.is_none_or(|m| obs.u >= m);
        if ok {
            self.used += 1;
        }
        ok
    }
}

/// How a learned policy turns its η logits into a decision.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EtaMode {
    /// The likelier value (logit_exact > logit_noisy). The SAC family
    /// tunes η's entropy down to a small target, so its head is sharp.
    #[default]
    Greedy,
    /// Drawn with the head's probability, from a generator seeded with the
    /// run's seed (deterministic per run). PPO optimises the stochastic
    /// policy and its Bernoulli stays soft: the shipped G-PPO fixes with
    /// a probability that depends on the state but rarely passes 0.5, so
    /// its greedy form hardly ever fixes.
    Sampled,
}

impl EtaMode {
    /// η from actor outputs `out`; `rng` is drawn only when sampling.
    pub fn decide(self, out: &[f32], rng: &mut impl Rng) -> bool {
        match self {
            EtaMode::Greedy => greedy(out).1,
            EtaMode::Sampled => rng.random::<f64>() < p_exact(out),
        }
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
    /// How η is decided; cards without it are greedy.
    #[serde(default)]
    pub eta: EtaMode,
    /// The TSUM floor of its η mask in runs ([`FixMask::with_floor`]);
    /// cards without it have none. The training's own floor, if any, is in
    /// `training.config.fix_floor`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fix_floor: Option<f64>,
    /// The least r95 of its η mask in runs, metres
    /// ([`FixMask::with_min_u`]); cards without it have none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fix_min_u: Option<f64>,
    #[serde(flatten)]
    pub rest: HashMap<String, serde_json::Value>,
}

/// Which weights a loaded model is: its folder, the SHA-256 of the two
/// files it was loaded from, and the card's training facts and run-time
/// masks, so a run folder's `summary.json` says what drove it (two runs
/// with one policy name but other weights differ here).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelIdentity {
    /// The model folder, made absolute where it exists.
    pub folder: String,
    /// The card's algorithm (`g-sac`, `sac`, …).
    pub algorithm: String,
    /// Hex SHA-256 of `card.json` as read.
    pub card_sha256: String,
    /// Hex SHA-256 of `actor.safetensors` as read.
    pub actor_sha256: String,
    /// `training.seed`, `training.steps` and `training.kept_actor_step`
    /// from the card, where it has them.
    pub training_seed: Option<u64>,
    pub training_steps: Option<u64>,
    pub kept_actor_step: Option<u64>,
    /// `training.source`: the commit the model was trained on.
    pub source: Option<String>,
    /// The η mode and masks: the card's as loaded
    /// ([`LearnedPolicy::identity`]), the ones it acts with
    /// ([`Policy::model`], after [`LearnedPolicy::with_eta`] and
    /// [`LearnedPolicy::with_fix_floor`]).
    pub eta: EtaMode,
    pub fix_floor: Option<f64>,
    pub fix_min_u: Option<f64>,
}

impl ModelIdentity {
    fn of(dir: &Path, card_text: &str, actor_bytes: &[u8], card: &ModelCard) -> ModelIdentity {
        let training = card.rest.get("training");
        let num = |k: &str| training.and_then(|t| t.get(k)).and_then(|v| v.as_u64());
        ModelIdentity {
            folder: std::fs::canonicalize(dir)
                .unwrap_or_else(|_| dir.to_path_buf())
                .display()
                .to_string(),
            algorithm: card.algorithm.clone(),
            card_sha256: crate::plan::sha256(card_text.as_bytes()),
            actor_sha256: crate::plan::sha256(actor_bytes),
            training_seed: num("seed"),
            training_steps: num("steps"),
            kept_actor_step: num("kept_actor_step"),
            source: training
                .and_then(|t| t.get("source"))
                .and_then(|v| v.as_str())
                .map(str::to_string),
            eta: card.eta,
            fix_floor: card.fix_floor,
            fix_min_u: card.fix_min_u,
        }
    }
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
    eta: EtaMode,
    fix_floor: Option<f64>,
    fix_min_u: Option<f64>,
    rng: ChaCha8Rng,
    heu: Option<HeuRules>,
    mask: FixMask,
    map: Option<std::sync::Arc<Map>>,
    /// Set by [`LearnedPolicy::load`]; `None` for an actor built in memory.
    identity: Option<ModelIdentity>,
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
            eta: EtaMode::Greedy,
            fix_floor: None,
            fix_min_u: None,
            rng: ChaCha8Rng::seed_from_u64(0),
            heu: None,
            mask: FixMask::default(),
            map: None,
            identity: None,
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
        // read once: the bytes hashed are the bytes loaded
        let bytes = std::fs::read(&weights).map_err(|e| err(format!("{}: {e}", weights.display())))?;
        let tensors = candle_core::safetensors::load_buffer(&bytes, &candle_core::Device::Cpu)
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
        p.name = card.name.clone();
        p.eta = card.eta;
        if let Some(f) = card.fix_floor
            && !(0.0..=1.0).contains(&f)
        {
            return Err(err(format!(
                "the card's fix_floor {f} is not a fraction between 0 and 1"
            )));
        }
        p.fix_floor = card.fix_floor;
        if let Some(m) = card.fix_min_u
            && !(m.is_finite() && (0.0..=crate::tsum::U_MAX_M).contains(&m))
        {
            return Err(err(format!(
                "the card's fix_min_u {m} is not an r95 between 0 and {} m",
                crate::tsum::U_MAX_M
            )));
        }
        p.fix_min_u = card.fix_min_u;
        p.identity = Some(ModelIdentity::of(dir, &text, &bytes, &card));
        Ok(p)
    }

    /// Which model folder and weights this policy was loaded from, as
    /// loaded.
    pub fn identity(&self) -> Option<&ModelIdentity> {
        self.identity.as_ref()
    }

    /// The same policy deciding η by `mode`.
    pub fn with_eta(mut self, mode: EtaMode) -> LearnedPolicy {
        self.eta = mode;
        self
    }

    /// How this policy decides η.
    pub fn eta(&self) -> EtaMode {
        self.eta
    }

    /// The same policy with the TSUM floor `floor` on its fixes
    /// ([`FixMask::with_floor`]).
    pub fn with_fix_floor(mut self, floor: Option<f64>) -> LearnedPolicy {
        self.fix_floor = floor;
        self
    }

    /// The TSUM floor on this policy's fixes.
    pub fn fix_floor(&self) -> Option<f64> {
        self.fix_floor
    }

    /// The least r95 at which this policy may take a fix.
    pub fn fix_min_u(&self) -> Option<f64> {
        self.fix_min_u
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

    fn model(&self) -> Option<ModelIdentity> {
        self.identity.as_ref().map(|id| ModelIdentity {
            eta: self.eta,
            fix_floor: self.fix_floor,
            fix_min_u: self.fix_min_u,
            ..id.clone()
        })
    }

    fn reset(&mut self, plan: &Plan, map: &Map, seed: u64) {
        // HEU's rules decide its fixes; the floors are a learned η's masks
        let learned = self.heu.is_none();
        self.mask = FixMask::new(plan)
            .with_floor(self.fix_floor.filter(|_| learned))
            .with_min_u(self.fix_min_u.filter(|_| learned));
        // its own stream: not the world's, which is seeded from the same seed
        self.rng = ChaCha8Rng::seed_from_u64(super::eval::mix(seed, 0x6574_612d_6472_6177));
        self.map = self.heu.map(|_| std::sync::Arc::new(map.clone()));
    }

    fn act(&mut self, obs: &Observation) -> Action {
        let f = obs.features(self.variant);
        let out = self.net.forward(&f);
        let (a, _) = greedy(&out);
        let mut exact = self.eta.decide(&out, &mut self.rng);
        if let (Some(rules), Some(map)) = (&self.heu, &self.map) {
            exact = rules.wants_fix(obs, map.clearance(obs.estimate.pose.position));
        }
        let exact = self.mask.apply(exact, obs);
        action_of(a, exact, obs.estimate.pose.heading, obs.theta_goal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::geometry::Vec2;

    /// An observation at (50, 50), steering east, with r95 `u`, U^τ 4 m
    /// at the estimate and 2 m one crop step (4 m) ahead.
    fn obs_with_u(u: f64) -> Observation {
        Observation::test_at_50_50(Vec2::new(60.0, 50.0), u, 4.0, 2.0)
    }

    #[test]
    fn the_fix_floor_refuses_a_fix_well_inside_the_tolerance_ahead_and_does_not_count_it() {
        // floor 0.5 of the smallest U^τ nearby: 0.5 × 2 m (ahead) = 1 m
        let mut m = FixMask::default().with_floor(Some(0.5));
        assert!(!m.apply(true, &obs_with_u(0.9)), "u 0.9 m < 1 m: refused");
        assert!(m.apply(true, &obs_with_u(1.0)), "u at the floor: allowed");
        assert!(!m.apply(false, &obs_with_u(3.0)), "the mask never adds a fix");
        assert_eq!(m.used, 1, "only the fix that went through is counted");
        // without a floor any wanted fix goes through
        let mut none = FixMask::default();
        assert!(none.apply(true, &obs_with_u(0.1)));
        // the floor and the budget together: a refused fix spends nothing
        let mut b = FixMask {
            gps: vec![Constraint {
                kind: ConstraintKind::GpsBudget { max_fixes: 1 },
                span: crate::source::Span::default(),
            }],
            ..FixMask::default()
        }
        .with_floor(Some(0.5));
        assert!(!b.apply(true, &obs_with_u(0.2)));
        assert!(b.apply(true, &obs_with_u(1.5)));
        assert!(!b.apply(true, &obs_with_u(1.5)), "the budget is spent");
    }

    #[test]
    fn the_least_r95_refuses_a_fix_on_an_estimate_about_as_precise_as_a_fix_leaves_it() {
        // U^τ is 2 m ahead, so the floor of 0.5 alone would allow u ≥ 1 m
        let mut m = FixMask::default().with_floor(Some(0.5)).with_min_u(Some(1.6));
        assert!(!m.apply(true, &obs_with_u(1.2)), "u 1.2 m < 1.6 m: refused");
        assert!(!m.apply(true, &obs_with_u(1.59)));
        assert!(m.apply(true, &obs_with_u(1.6)), "u at the least r95: allowed");
        assert!(!m.apply(false, &obs_with_u(4.0)), "the mask never adds a fix");
        assert_eq!(m.used, 1);
        // each mask refuses on its own: the floor where U^τ is large
        let mut floor_only = FixMask::default().with_floor(Some(0.5)).with_min_u(Some(0.5));
        assert!(!floor_only.apply(true, &obs_with_u(0.9)), "the floor's 1 m still holds");
        let mut none = FixMask::default().with_min_u(None);
        assert!(none.apply(true, &obs_with_u(0.1)));
    }

    #[test]
    fn a_card_gives_its_policy_its_fix_floor_and_a_bad_one_is_refused() {
        let card: ModelCard = serde_json::from_str(
            r#"{"name": "x", "algorithm": "g-sac", "fix_floor": 0.5, "observation": {"variant": "guided", "length": 39}}"#,
        )
        .unwrap();
        assert_eq!(card.fix_floor, Some(0.5));
        let none: ModelCard = serde_json::from_str(
            r#"{"name": "x", "algorithm": "sac", "fix_floor": null, "observation": {"variant": "state_only", "length": 9}}"#,
        )
        .unwrap();
        assert_eq!(none.fix_floor, None);
        // a model folder whose card's floor is not a fraction
        let dir = std::env::temp_dir().join(format!("guidec-floor-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/g-sac");
        std::fs::copy(shipped.join("actor.safetensors"), dir.join("actor.safetensors")).unwrap();
        let mut card: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(shipped.join("card.json")).unwrap()).unwrap();
        card["fix_floor"] = serde_json::json!(0.5);
        std::fs::write(dir.join("card.json"), card.to_string()).unwrap();
        assert_eq!(LearnedPolicy::load(&dir).unwrap().fix_floor(), Some(0.5));
        card["fix_floor"] = serde_json::json!(1.5);
        std::fs::write(dir.join("card.json"), card.to_string()).unwrap();
        let e = LearnedPolicy::load(&dir).unwrap_err().to_string();
        assert!(e.contains("fix_floor 1.5"), "{e}");
        // the least r95: metres within the TSUM's range, or absent
        card["fix_floor"] = serde_json::json!(0.5);
        card["fix_min_u"] = serde_json::json!(1.6);
        std::fs::write(dir.join("card.json"), card.to_string()).unwrap();
        assert_eq!(LearnedPolicy::load(&dir).unwrap().fix_min_u(), Some(1.6));
        for bad in [serde_json::json!(-1.0), serde_json::json!(40.0)] {
            card["fix_min_u"] = bad;
            std::fs::write(dir.join("card.json"), card.to_string()).unwrap();
            let e = LearnedPolicy::load(&dir).unwrap_err().to_string();
            assert!(e.contains("fix_min_u"), "{e}");
        }
        card.as_object_mut().unwrap().remove("fix_min_u");
        std::fs::write(dir.join("card.json"), card.to_string()).unwrap();
        let p = LearnedPolicy::load(&dir).unwrap();
        assert_eq!(p.fix_min_u(), None);
        // its identity names the masks it acts with, also once changed
        let id = p.identity().unwrap();
        assert_eq!((id.fix_floor, id.fix_min_u, id.eta), (Some(0.5), None, EtaMode::Greedy));
        assert_eq!(id.card_sha256, crate::plan::sha256(card.to_string().as_bytes()));
        let p = p.with_fix_floor(Some(0.25)).with_eta(EtaMode::Sampled);
        let id = p.model().unwrap();
        assert_eq!((id.fix_floor, id.eta), (Some(0.25), EtaMode::Sampled));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn eta_greedy_takes_the_likelier_value_and_sampled_draws_its_probability() {
        // logits (noisy, exact) = (0, ln 0.3/0.7): p(exact) = 0.3
        let out = [0.0, 0.0, 0.0, 0.0, 0.0, (0.3f32 / 0.7).ln()];
        assert!((p_exact(&out) - 0.3).abs() < 1e-6);
        assert_eq!(p_exact(&[0.0, 0.0, 0.0, 0.0, 0.0, f32::INFINITY]), 1.0);
        assert_eq!(p_exact(&[0.0, 0.0, 0.0, 0.0, f32::INFINITY, 0.0]), 0.0);
        assert_eq!(p_exact(&[0.0, 0.0, 0.0, 0.0, f32::NAN, 0.0]), 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        assert!(!EtaMode::Greedy.decide(&out, &mut rng));
        let flipped = [0.0, 0.0, 0.0, 0.0, -1.0, 0.0];
        assert!(EtaMode::Greedy.decide(&flipped, &mut rng));
        let draws = |seed: u64| {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            (0..4000)
                .map(|_| EtaMode::Sampled.decide(&out, &mut r))
                .collect::<Vec<_>>()
        };
        let a = draws(1);
        let share = a.iter().filter(|x| **x).count() as f64 / a.len() as f64;
        assert!((share - 0.3).abs() < 0.03, "{share}");
        assert_eq!(a, draws(1), "the same seed draws the same decisions");
        assert_ne!(a, draws(2));
        // a card without the field is greedy
        let card: ModelCard = serde_json::from_str(
            r#"{"name": "x", "algorithm": "g-sac", "observation": {"variant": "guided", "length": 39}}"#,
        )
        .unwrap();
        assert_eq!(card.eta, EtaMode::Greedy);
        let card: ModelCard = serde_json::from_str(
            r#"{"name": "x", "algorithm": "g-ppo", "eta": "sampled", "observation": {"variant": "guided", "length": 39}}"#,
        )
        .unwrap();
        assert_eq!(card.eta, EtaMode::Sampled);
    }
}
