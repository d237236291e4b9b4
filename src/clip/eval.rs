//! Quality figures of a CLIP and the fit of the TSUM head (training steps
//! ii and iii): patch-relevance AUROC per phrase and per phrase family, and
//! the TSUM's mean absolute error against reference TSUMs of generated
//! missions on validation maps. Everything is measured, from seeds.

use super::ClipError;
use super::data::{self, Family, GRID, N_PHRASES, PHRASES, Sample};
use super::tsum::{self, ClipTsum, Head};
use crate::map::Map;
use crate::mission::ir::Mission;
use crate::mission::{self, CheckOptions, MapCache};
use crate::plan::legs::{self, Leg};
use crate::tsum::{TsumGrid, Weights};
use image::RgbImage;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// AUROC of one phrase.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PhraseAuroc {
    pub phrase: String,
    pub family: String,
    pub auroc: Option<f64>,
    pub positives: usize,
    pub patches: usize,
}

/// AUROC of a family: every phrase's AUROC, their minimum and mean, and
/// the AUROC of the family's pooled (score, label) pairs.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FamilyAuroc {
    pub family: String,
    pub min: f64,
    pub mean: f64,
    pub pooled: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AurocReport {
    pub images: usize,
    pub patch_step: usize,
    pub phrases: Vec<PhraseAuroc>,
    pub families: Vec<FamilyAuroc>,
}

fn family_name(f: Family) -> &'static str {
    match f {
        Family::Subtask => "subtask",
        Family::Constraint => "constraint",
    }
}

/// Patch relevance AUROC over `samples`, on every `step`-th patch of the
/// grid in each direction.
pub fn patch_auroc(ct: &ClipTsum, samples: &[Sample], step: usize) -> Result<AurocReport, ClipError> {
    let step = step.max(1);
    let mut scores: Vec<Vec<f32>> = vec![Vec::new(); N_PHRASES];
    let mut labels: Vec<Vec<u8>> = vec![Vec::new(); N_PHRASES];
    for s in samples {
        let rho = ct.rho(&s.image)?;
        for (k, r) in rho.iter().enumerate() {
            if !(k % GRID).is_multiple_of(step) || !(k / GRID).is_multiple_of(step) {
                continue;
            }
            for p in 0..N_PHRASES {
                scores[p].push(r[p]);
                labels[p].push(s.labels[k][p]);
            }
        }
    }
    let phrases: Vec<PhraseAuroc> = (0..N_PHRASES)
        .map(|p| PhraseAuroc {
            phrase: PHRASES[p].0.to_string(),
            family: family_name(PHRASES[p].1).into(),
            auroc: tsum::auroc(&scores[p], &labels[p]),
            positives: labels[p].iter().filter(|&&l| l == 1).count(),
            patches: labels[p].len(),
        })
        .collect();
    let families = [Family::Subtask, Family::Constraint]
        .iter()
        .map(|&f| {
            let members: Vec<usize> = (0..N_PHRASES).filter(|&p| PHRASES[p].1 == f).collect();
            let vals: Vec<f64> = members.iter().filter_map(|&p| phrases[p].auroc).collect();
            let (mut ps, mut pl) = (Vec::new(), Vec::new());
            for &p in &members {
                ps.extend(&scores[p]);
                pl.extend(&labels[p]);
            }
            FamilyAuroc {
                family: family_name(f).into(),
                min: vals.iter().copied().fold(f64::INFINITY, f64::min),
                mean: vals.iter().sum::<f64>() / vals.len().max(1) as f64,
                pooled: tsum::auroc(&ps, &pl),
            }
        })
        .collect();
    Ok(AurocReport {
        images: samples.len(),
        patch_step: step,
        phrases,
        families,
    })
}

/// A generated mission on a validation map with its reference TSUM.
pub struct Case {
    pub map: std::sync::Arc<Map>,
    pub mission: Mission,
    pub legs: Vec<Leg>,
    pub reference: TsumGrid,
    pub image: RgbImage,
}

/// Generated missions (`per_map` per map, task types in turn) on the lakes
/// of dataset images `indices`, written as map folders under `dir`.
pub fn cases(seed: u64, indices: std::ops::Range<usize>, per_map: usize, dir: &Path) -> Result<Vec<Case>, ClipError> {
    use crate::mission::generate::{TaskType, generate, generate_task};
    let mut out = Vec::new();
    for i in indices {
        let lake_seed = data::image_seed(seed, i);
        let lake = crate::map::generate::lake(lake_seed);
        let folder = dir.join(format!("val-{i:04}"));
        crate::map::generate::write_folder(&lake, &folder, lake_seed).map_err(|e| ClipError::Io {
            path: folder.display().to_string(),
            error: e.to_string(),
        })?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(lake_seed ^ 0x5EED_7A5C);
        let mut maps = MapCache::default();
        for k in 0..per_map {
            let g = if k % 3 == 2 {
                generate(&lake, &mut rng)
            } else {
                generate_task(&lake, &mut rng, TaskType::ALL[(i + k) % TaskType::ALL.len()])
            };
            let Some(g) = g else { continue };
            let text = format!("map: {}\n{}", folder.display(), g.text);
            let c = mission::check_source(
                "generated.mission",
                text.as_bytes(),
                None,
                &CheckOptions::default(),
                &mut maps,
            );
            let (Some(m), Some(map)) = (c.mission, c.map) else {
                continue;
            };
            let image = match map.image.as_ref().and_then(|p| image::open(p).ok()) {
                Some(img) => img.to_rgb8(),
                None => continue,
            };
            let legs = legs::plan(&m, &map);
            let reference = crate::tsum::reference(&m, &map, &legs);
            out.push(Case {
                map,
                mission: m,
                legs,
                reference,
                image,
            });
        }
    }
    Ok(out)
}

/// The per-pixel (Φ, C, E) of each case.
pub fn case_terms(ct: &ClipTsum, cases: &[Case]) -> Result<Vec<Vec<tsum::Terms>>, ClipError> {
    cases
        .iter()
        .map(|c| ct.terms(&c.mission, &c.map, &c.legs, &c.image))
        .collect()
}

/// Step (iii) on `fit` cases.
pub fn fit_weights(ct: &ClipTsum, fit: &[Case]) -> Result<Weights, ClipError> {
    let terms = case_terms(ct, fit)?;
    let pairs: Vec<_> = terms.into_iter().zip(fit.iter().map(|c| &c.reference)).collect();
    tsum::fit_weights(&pairs, 2).ok_or_else(|| ClipError::Other("the TSUM weights fit is degenerate".into()))
}

/// TSUM error against the reference over cases.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MaeReport {
    pub cases: usize,
    pub maps: usize,
    /// Mean over cases of the per-grid mean absolute error (metres).
    pub mae_m: f64,
    /// Same, only over navigable-water pixels.
    pub mae_water_m: f64,
    /// MAE of a constant TSUM (the mean reference value), for scale.
    pub constant_baseline_m: f64,
}

pub fn tsum_mae(ct: &ClipTsum, cases: &[Case]) -> Result<MaeReport, ClipError> {
    let mut sum = 0.0;
    let mut sum_w = 0.0;
    let mut base = 0.0;
    let all: f64 = cases.iter().map(|c| c.reference.stats().1).sum::<f64>() / cases.len().max(1) as f64;
    for c in cases {
        let g = ct.tsum(&c.mission, &c.map, &c.legs, &c.image)?;
        sum += g.mean_abs_error(&c.reference).unwrap_or(f64::NAN);
        let (w, _) = c.map.size_px;
        let (mut e, mut n) = (0.0, 0usize);
        for (i, (a, b)) in g.values.iter().zip(&c.reference.values).enumerate() {
            let p = crate::map::render::pixel_center(&c.map, (i % w as usize) as u32, (i / w as usize) as u32);
            if c.map.water.contains(p) {
                e += (a - b).abs() as f64;
                n += 1;
            }
        }
        sum_w += e / n.max(1) as f64;
        base +=
            c.reference.values.iter().map(|v| (*v as f64 - all).abs()).sum::<f64>() / c.reference.values.len() as f64;
    }
    let n = cases.len().max(1) as f64;
    let maps: std::collections::BTreeSet<String> = cases.iter().map(|c| c.map.name.clone()).collect();
    Ok(MaeReport {
        cases: cases.len(),
        maps: maps.len(),
        mae_m: sum / n,
        mae_water_m: sum_w / n,
        constant_baseline_m: base / n,
    })
}

/// A head with step (ii) fitted and neutral composition weights (E only).
pub fn env_head(train: &[Sample]) -> Result<(Head, f64), ClipError> {
    let (env_w, env_b, rmse) =
        tsum::fit_env(train).ok_or_else(|| ClipError::Other("the environmental fit is degenerate".into()))?;
    Ok((
        Head {
            env_w,
            env_b,
            weights: Weights {
                bias: 0.0,
                w_phi: 0.0,
                w_c: 0.0,
                w_e: 1.0,
            },
            gate_m: tsum::GATE_M,
            window_px: data::WINDOW,
            stride_px: data::STRIDE,
        },
        rmse,
    ))
}
