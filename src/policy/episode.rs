//! Episodes for training and evaluation (DESIGN §6): a random mission of a
//! Table I task type from the mission generator, over the lake or a
//! generated lake, compiled into a plan with its TSUM exactly as `guidec
//! compile` does (same resolver, same legs, same TSUM), plus a start pose
//! and a world seed. Deterministic for its seed.

use crate::map::Map;
use crate::mission::generate::{TaskType, generate_task};
use crate::mission::ir::{ConstraintKind, Mission};
use crate::mission::{CheckOptions, MapCache, check_source};
use crate::plan::{Plan, TsumSource};
use crate::world::Pose;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// One episode.
#[derive(Clone, Debug)]
pub struct Episode {
    pub task: TaskType,
    pub plan: Plan,
    pub map: Arc<Map>,
    /// Where the vessel starts (the mission's start, else random open
    /// water at least 8 m from anything and clear of the mission's avoided
    /// areas, random heading).
    pub start: Pose,
    /// Seed of the world (disturbances, sensor noise).
    pub world_seed: u64,
}

/// Makes an episode of `task` on `map` from `seed`; `None` when the
/// generator finds no valid mission of that type on this map.
pub fn episode(map: &Arc<Map>, task: TaskType, seed: u64) -> Option<Episode> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let g = generate_task(map, &mut rng, task)?;
    let opts = CheckOptions {
        map: Some(map.clone()),
        ..CheckOptions::default()
    };
    let checked = check_source(
        &format!("{}-{seed}.mission", task.as_str()),
        g.text.as_bytes(),
        None,
        &opts,
        &mut MapCache::default(),
    );
    let mission = checked.mission?;
    let plan = Plan::compile(mission, map, TsumSource::Reference);
    let has_start = plan
        .mission
        .objectives
        .iter()
        .any(|o| matches!(o.kind, crate::mission::ir::ObjectiveKind::Start { .. }));
    let start = if has_start {
        plan.start_pose(map)
    } else {
        random_open_water(map, &plan.mission, &mut rng).unwrap_or_else(|| plan.start_pose(map))
    };
    Some(Episode {
        task,
        plan,
        map: map.clone(),
        start,
        world_seed: rng.random(),
    })
}

/// Open water at least 8 m from anything, where the mission allows the
/// vessel to be: outside every avoided area by its distance plus 2 m, and
/// inside every `stay within` region (a start that already breaks a
/// constraint would score the method for the generator's choice).
fn random_open_water(map: &Map, mission: &Mission, rng: &mut ChaCha8Rng) -> Option<Pose> {
    let e = map.extent();
    let allowed = |p: crate::map::geometry::Vec2| {
        mission.constraints.iter().all(|c| match &c.kind {
            ConstraintKind::Avoid { area, distance_m } | ConstraintKind::KeepDistance { from: area, distance_m } => {
                area.signed_distance(p) > distance_m + 2.0
            }
            ConstraintKind::StayWithin { region } => region.shape.contains(p),
            _ => true,
        })
    };
    for _ in 0..500 {
        let p = crate::map::geometry::Vec2::new(rng.random_range(0.0..e.x), rng.random_range(0.0..e.y));
        if map.clearance(p) >= 8.0 && allowed(p) {
            return Some(Pose::new(p.x, p.y, rng.random_range(0.0..std::f64::consts::TAU)));
        }
    }
    None
}
