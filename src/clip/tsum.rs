//! The CLIP TSUM (paper §IV-A, DESIGN §5) and the fits of training steps
//! (ii) and (iii).
//!
//! For a mission over a map's overhead image:
//! 1. every 32 px window (8 px stride, 25 × 25 patches) is embedded by the
//!    image tower; each predefined phrase by the text tower; ρ = cosine.
//! 2. Subtasks: each objective (one leg) names a phrase by what it concerns
//!    (a dock, a fountain, an island → that phrase; a perimeter → the
//!    shoreline; an explore sweep or a point in open water → open water).
//!    A patch cannot show *which* fountain or *which* half of the lake the
//!    task means, so the resolved geometry gates the similarity: within
//!    [`Head::gate_m`] of the leg's geometry ρ is CLIP's cosine, elsewhere
//!    −1 (least similar). Φ = Σ α_i ρ_i with α = softmax(ρ) ([`attend`]).
//! 3. Constraints: every mission carries the implicit "avoid the obstacle"
//!    and "stay off the shore" (ungated: CLIP alone says where); each
//!    `avoid` / `keep distance` adds "avoid the obstacle" gated to within
//!    its distance + `gate_m` of its area. C = Σ β_k ρ_k.
//! 4. E(l) = w_envᵀ f(l) + b_env at every map pixel from the environmental
//!    features ([`data::env_features`]), fitted (step ii) to the
//!    environmental annotation ê ([`data::env_target`]).
//! 5. U = clamp(b + w_Φ Φ + w_C C + w_E E) ([`compose`]), Φ and C
//!    bilinearly upsampled from the patch centres to the map grid; the
//!    weights fitted (step iii) to reference TSUMs of generated missions on
//!    validation maps.
//!
//! Patch embeddings are cached on disk keyed by (image hash, model hash):
//! `<cache>/<model hash[..16]>/<image hash>.safetensors`.

use super::data::{self, GRID, N_FEATURES, N_PHRASES, PHRASES, STRIDE, WINDOW};
use super::{Clip, ClipError};
use crate::map::geometry::{Vec2, segment_closest};
use crate::map::{FeatureKind, Map};
use crate::mission::ir::{Area, ConstraintKind, Mission, ObjectiveKind};
use crate::plan::legs::{Leg, LegKind};
use crate::tsum::{TsumGrid, U_MAX_M, U_MIN_M, Weights, attend, compose};
use image::RgbImage;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What is fitted on top of the CLIP (stored as `tsum.json` next to the
/// model).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Head {
    /// w_env (one per [`data::env_features`] entry) and b_env.
    pub env_w: Vec<f64>,
    pub env_b: f64,
    pub weights: Weights,
    /// Gate radius (metres) around a subtask's geometry.
    pub gate_m: f64,
    pub window_px: u32,
    pub stride_px: u32,
}

impl Head {
    pub fn env(&self, f: &[f32; N_FEATURES]) -> f64 {
        self.env_b + self.env_w.iter().zip(f).map(|(w, x)| w * *x as f64).sum::<f64>()
    }
}

/// Default gate radius: half a window (8 m).
pub const GATE_M: f64 = WINDOW as f64 * 0.5 * 0.5;

/// Least squares x = argmin ‖A x − y‖² (rows of A), with a tiny ridge for
/// stability; None when degenerate.
pub fn least_squares(rows: &[Vec<f64>], y: &[f64]) -> Option<Vec<f64>> {
    let n = rows.first()?.len();
    let mut ata = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut aty = nalgebra::DVector::<f64>::zeros(n);
    for (r, &t) in rows.iter().zip(y) {
        for i in 0..n {
            aty[i] += r[i] * t;
            for j in 0..n {
                ata[(i, j)] += r[i] * r[j];
            }
        }
    }
    for i in 0..n {
        ata[(i, i)] += 1e-6 * rows.len() as f64;
    }
    let x = ata.cholesky()?.solve(&aty);
    x.iter().all(|v| v.is_finite()).then(|| x.iter().copied().collect())
}

/// Step (ii): w_env, b_env by least squares over every patch centre of
/// `samples`; returns them and the RMSE (metres).
pub fn fit_env(samples: &[data::Sample]) -> Option<(Vec<f64>, f64, f64)> {
    let mut rows = Vec::new();
    let mut y = Vec::new();
    for s in samples {
        for (f, e) in s.features.iter().zip(&s.env_target) {
            let mut r: Vec<f64> = f.iter().map(|v| *v as f64).collect();
            r.push(1.0);
            rows.push(r);
            y.push(*e as f64);
        }
    }
    let x = least_squares(&rows, &y)?;
    let rmse = (rows
        .iter()
        .zip(&y)
        .map(|(r, t)| (r.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>() - t).powi(2))
        .sum::<f64>()
        / y.len().max(1) as f64)
        .sqrt();
    let b = x[N_FEATURES];
    Some((x[..N_FEATURES].to_vec(), b, rmse))
}

/// Where a term applies.
#[derive(Clone, Debug)]
pub enum Gate {
    Everywhere,
    Point(Vec2),
    Path(Vec<Vec2>, bool),
    Area(Area, f64),
}

impl Gate {
    /// Distance from `p` to what the gate surrounds (0 everywhere for
    /// [`Gate::Everywhere`]).
    pub fn distance(&self, p: Vec2) -> f64 {
        match self {
            Gate::Everywhere => 0.0,
            Gate::Point(q) => p.dist(*q),
            Gate::Path(path, closed) => match path.len() {
                0 => f64::INFINITY,
                1 => p.dist(path[0]),
                n => {
                    let segs = if *closed { n } else { n - 1 };
                    (0..segs)
                        .map(|i| segment_closest(p, path[i], path[(i + 1) % n]).0)
                        .fold(f64::INFINITY, f64::min)
                }
            },
            Gate::Area(a, d) => (a.signed_distance(p) - d).max(0.0),
        }
    }
}

/// A subtask or constraint of the mission as a phrase and a gate.
#[derive(Clone, Debug)]
pub struct Term {
    pub phrase: usize,
    pub gate: Gate,
}

fn phrase_of_kind(kind: Option<FeatureKind>) -> usize {
    match kind {
        Some(FeatureKind::Dock) => data::DOCK,
        Some(FeatureKind::Fountain) => data::FOUNTAIN,
        Some(FeatureKind::Island | FeatureKind::Obstacle) => data::ISLAND,
        _ => data::OPEN_WATER,
    }
}

/// The mission's subtask and constraint terms.
pub fn terms(mission: &Mission, legs: &[Leg]) -> (Vec<Term>, Vec<Term>) {
    let mut subtasks = Vec::new();
    for leg in legs {
        let Some(obj) = mission.objectives.get(leg.objective) else {
            continue;
        };
        let phrase = match &obj.kind {
            ObjectiveKind::Start { at } | ObjectiveKind::End { at } => phrase_of_kind(at.kind),
            ObjectiveKind::Visit { target, .. } => phrase_of_kind(target.kind),
            ObjectiveKind::Circumnavigate { around, .. } => phrase_of_kind(around.kind),
            ObjectiveKind::Perimeter { .. } => data::SHORELINE,
            ObjectiveKind::Explore { .. } => data::OPEN_WATER,
        };
        let gate = match &leg.kind {
            LegKind::Goal { point, .. } => Gate::Point(*point),
            LegKind::Follow { path, closed } => Gate::Path(path.clone(), *closed),
            LegKind::Cover { path } => Gate::Path(path.clone(), false),
        };
        subtasks.push(Term { phrase, gate });
    }
    let mut constraints = vec![
        Term {
            phrase: data::OBSTACLE,
            gate: Gate::Everywhere,
        },
        Term {
            phrase: data::SHORE,
            gate: Gate::Everywhere,
        },
    ];
    for c in &mission.constraints {
        if let ConstraintKind::Avoid { area, distance_m } | ConstraintKind::KeepDistance { from: area, distance_m } =
            &c.kind
        {
            constraints.push(Term {
                phrase: data::OBSTACLE,
                gate: Gate::Area(area.clone(), *distance_m),
            });
        }
    }
    (subtasks, constraints)
}

/// Φ and C at each patch from the similarities `rho` [patch][phrase].
pub fn phi_c(
    subtasks: &[Term],
    constraints: &[Term],
    rho: &[[f32; N_PHRASES]],
    map: &Map,
    gate_m: f64,
) -> (Vec<f64>, Vec<f64>) {
    let agg = |terms: &[Term], k: usize, p: Vec2| {
        let r: Vec<f64> = terms
            .iter()
            .map(|t| {
                if t.gate.distance(p) <= gate_m {
                    rho[k][t.phrase] as f64
                } else {
                    -1.0
                }
            })
            .collect();
        attend(&r)
    };
    let mut phi = Vec::with_capacity(rho.len());
    let mut c = Vec::with_capacity(rho.len());
    for k in 0..rho.len() {
        let p = data::patch_center(map, k);
        phi.push(agg(subtasks, k, p));
        c.push(agg(constraints, k, p));
    }
    (phi, c)
}

/// Bilinear value of a GRID × GRID patch-centre field at pixel (`col`, `row`).
pub fn upsample(field: &[f64], col: u32, row: u32) -> f64 {
    let g = |v: u32| ((v as f64 + 0.5 - WINDOW as f64 / 2.0) / STRIDE as f64).clamp(0.0, (GRID - 1) as f64);
    let (gx, gy) = (g(col), g(row));
    let (x0, y0) = (gx.floor() as usize, gy.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(GRID - 1), (y0 + 1).min(GRID - 1));
    let (tx, ty) = (gx - x0 as f64, gy - y0 as f64);
    let at = |x: usize, y: usize| field[y * GRID + x];
    let a = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
    let b = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
    a * (1.0 - ty) + b * ty
}

/// Φ, C and E at one location.
pub type Terms = (f64, f64, f64);

/// Per-pixel inputs of the composition: (Φ, C, E) at every map pixel,
/// row-major from the north.
pub fn pixel_terms(head: &Head, phi: &[f64], c: &[f64], map: &Map) -> Vec<Terms> {
    let (w, h) = map.size_px;
    let mut out = Vec::with_capacity((w * h) as usize);
    for row in 0..h {
        for col in 0..w {
            let p = crate::map::render::pixel_center(map, col, row);
            let e = head.env(&data::env_features(map, p));
            out.push((upsample(phi, col, row), upsample(c, col, row), e));
        }
    }
    out
}

/// The TSUM grid from per-pixel terms.
pub fn grid_from_terms(w: &Weights, terms: &[Terms], map: &Map) -> TsumGrid {
    let values = terms
        .iter()
        .map(|&(phi, c, e)| (w.bias + w.w_phi * phi + w.w_c * c + w.w_e * e).clamp(U_MIN_M, U_MAX_M) as f32)
        .collect();
    // same as `compose` on one location (kept in step by a test)
    TsumGrid {
        width: map.size_px.0,
        height: map.size_px.1,
        cell_m: map.resolution,
        u_min: U_MIN_M,
        u_max: U_MAX_M,
        values,
    }
}

/// Step (iii): w_Φ, w_C, w_E and the bias by least squares on pixels
/// (every `step`-th in each direction) of reference TSUMs.
pub fn fit_weights(cases: &[(Vec<Terms>, &TsumGrid)], step: usize) -> Option<Weights> {
    let mut rows = Vec::new();
    let mut y = Vec::new();
    for (terms, reference) in cases {
        let w = reference.width as usize;
        for (i, (t, u)) in terms.iter().zip(&reference.values).enumerate() {
            if (i % w).is_multiple_of(step) && (i / w).is_multiple_of(step) {
                rows.push(vec![1.0, t.0, t.1, t.2]);
                y.push(*u as f64);
            }
        }
    }
    let x = least_squares(&rows, &y)?;
    Some(Weights {
        bias: x[0],
        w_phi: x[1],
        w_c: x[2],
        w_e: x[3],
    })
}

/// Where patch embeddings are cached unless told otherwise:
/// `$GUIDEC_CACHE/clip`, else `$XDG_CACHE_HOME/guidec/clip`, else
/// `$HOME/.cache/guidec/clip`.
pub fn default_cache_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("GUIDEC_CACHE") {
        return Some(PathBuf::from(d).join("clip"));
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return Some(PathBuf::from(d).join("guidec").join("clip"));
    }
    std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache").join("guidec").join("clip"))
}

/// SHA-256 of an image's size and pixels.
pub fn image_hash(img: &RgbImage) -> String {
    let mut bytes = Vec::with_capacity(img.as_raw().len() + 8);
    bytes.extend_from_slice(&img.width().to_le_bytes());
    bytes.extend_from_slice(&img.height().to_le_bytes());
    bytes.extend_from_slice(img.as_raw());
    crate::plan::sha256(&bytes)
}

/// A CLIP with its fitted head and phrase embeddings: everything the CLIP
/// TSUM needs.
pub struct ClipTsum {
    pub clip: Clip,
    pub head: Head,
    /// Unit embeddings of [`PHRASES`].
    pub phrases: Vec<Vec<f32>>,
    pub cache: Option<PathBuf>,
}

impl ClipTsum {
    /// Loads a model folder with its `tsum.json`.
    pub fn load(dir: &Path, cache: Option<PathBuf>) -> Result<ClipTsum, ClipError> {
        let clip = Clip::load(dir)?;
        let hp = dir.join("tsum.json");
        let text = std::fs::read_to_string(&hp).map_err(|e| ClipError::Io {
            path: hp.display().to_string(),
            error: format!("{e} (the fitted TSUM head; made by `guidec clip train`)"),
        })?;
        let head: Head = serde_json::from_str(&text).map_err(|e| ClipError::Config {
            path: hp.display().to_string(),
            why: format!("not a TSUM head ({e})"),
        })?;
        if head.env_w.len() != N_FEATURES || head.window_px != WINDOW || head.stride_px != STRIDE {
            return Err(ClipError::Config {
                path: hp.display().to_string(),
                why: format!(
                    "the head is for {} features, {} px windows every {} px; this guidec uses {N_FEATURES}, {WINDOW}, {STRIDE}",
                    head.env_w.len(),
                    head.window_px,
                    head.stride_px
                ),
            });
        }
        ClipTsum::new(clip, head, cache)
    }

    pub fn new(clip: Clip, head: Head, cache: Option<PathBuf>) -> Result<ClipTsum, ClipError> {
        let texts: Vec<&str> = PHRASES.iter().map(|(t, _)| *t).collect();
        let phrases = clip.embed_texts(&texts)?;
        Ok(ClipTsum {
            clip,
            head,
            phrases,
            cache,
        })
    }

    /// The model hash recorded in plans (covers the head too).
    pub fn hash(&self) -> String {
        let head = serde_json::to_string(&self.head).unwrap_or_default();
        crate::plan::sha256(format!("{}{head}", self.clip.hash).as_bytes())
    }

    fn cache_file(&self, img: &RgbImage) -> Option<PathBuf> {
        let dir = self.cache.as_ref()?;
        let model = self.clip.hash.get(..16).unwrap_or("unhashed");
        Some(dir.join(model).join(format!("{}.safetensors", image_hash(img))))
    }

    /// Unit patch embeddings [GRID·GRID][d] of a 224 px image (from the
    /// cache when present).
    pub fn patch_embeddings(&self, img: &RgbImage) -> Result<Vec<Vec<f32>>, ClipError> {
        let file = self.cache_file(img);
        let d = self.clip.config.projection_dim;
        if let Some(f) = &file
            && let Ok(bytes) = std::fs::read(f)
            && let Ok(st) = safetensors::SafeTensors::deserialize(&bytes)
            && let Ok(t) = st.tensor("patches")
            && t.shape() == [GRID * GRID, d]
        {
            let v: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            return Ok(v.chunks(d).map(|c| c.to_vec()).collect());
        }
        let crops: Vec<RgbImage> = super::patches(img, WINDOW, STRIDE)
            .into_iter()
            .map(|(p, _)| p)
            .collect();
        if crops.len() != GRID * GRID {
            return Err(ClipError::Other(format!(
                "the overhead image is {}x{}; the CLIP TSUM needs 224x224",
                img.width(),
                img.height()
            )));
        }
        let emb = self.clip.embed_images(&crops, 256)?;
        if let Some(f) = &file {
            let bytes: Vec<u8> = emb.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
            if let Ok(view) =
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![GRID * GRID, d], &bytes)
                && let Ok(out) = safetensors::serialize([("patches", view)], None)
                && let Some(parent) = f.parent()
                && std::fs::create_dir_all(parent).is_ok()
            {
                // a cache that cannot be written is only slower
                let tmp = f.with_extension("tmp");
                if std::fs::write(&tmp, out).is_ok() {
                    let _ = std::fs::rename(&tmp, f);
                }
            }
        }
        Ok(emb)
    }

    /// ρ [patch][phrase] of an image.
    pub fn rho(&self, img: &RgbImage) -> Result<Vec<[f32; N_PHRASES]>, ClipError> {
        let emb = self.patch_embeddings(img)?;
        Ok(emb.iter().map(|e| rho_of(e, &self.phrases)).collect())
    }

    /// The per-pixel (Φ, C, E) of a mission.
    pub fn terms(&self, mission: &Mission, map: &Map, legs: &[Leg], img: &RgbImage) -> Result<Vec<Terms>, ClipError> {
        let rho = self.rho(img)?;
        let (subtasks, constraints) = terms(mission, legs);
        let (phi, c) = phi_c(&subtasks, &constraints, &rho, map, self.head.gate_m);
        Ok(pixel_terms(&self.head, &phi, &c, map))
    }

    /// The CLIP TSUM of a mission on the map grid.
    pub fn tsum(&self, mission: &Mission, map: &Map, legs: &[Leg], img: &RgbImage) -> Result<TsumGrid, ClipError> {
        if (img.width(), img.height()) != map.size_px {
            return Err(ClipError::Other(format!(
                "the overhead image is {}x{} but the map is {}x{} px",
                img.width(),
                img.height(),
                map.size_px.0,
                map.size_px.1
            )));
        }
        Ok(grid_from_terms(
            &self.head.weights,
            &self.terms(mission, map, legs, img)?,
            map,
        ))
    }
}

/// Cosines of a unit patch embedding with unit phrase embeddings.
pub fn rho_of(e: &[f32], phrases: &[Vec<f32>]) -> [f32; N_PHRASES] {
    let mut r = [0f32; N_PHRASES];
    for (k, t) in phrases.iter().enumerate().take(N_PHRASES) {
        r[k] = e.iter().zip(t).map(|(a, b)| a * b).sum();
    }
    r
}

/// Area under the ROC curve of `scores` for binary `labels` (ties count
/// half); None when one class is absent.
pub fn auroc(scores: &[f32], labels: &[u8]) -> Option<f64> {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let n_pos = labels.iter().filter(|&&l| l == 1).count();
    let n_neg = labels.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return None;
    }
    // average ranks over ties
    let mut rank_sum = 0.0;
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && scores[idx[j + 1]] == scores[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            if labels[k] == 1 {
                rank_sum += avg;
            }
        }
        i = j + 1;
    }
    Some((rank_sum - n_pos as f64 * (n_pos as f64 + 1.0) / 2.0) / (n_pos as f64 * n_neg as f64))
}

/// Compose agrees with the grid path (what `grid_from_terms` computes per
/// location).
pub fn compose_one(w: &Weights, phi: f64, c: f64, e: f64) -> f64 {
    compose(w, &[phi], &[c], e)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auroc_matches_hand_computed_values() {
        assert_eq!(auroc(&[0.1, 0.2, 0.3, 0.4], &[0, 0, 1, 1]), Some(1.0));
        assert_eq!(auroc(&[0.4, 0.3, 0.2, 0.1], &[0, 0, 1, 1]), Some(0.0));
        // one tie between a positive and a negative: 0.5 credit
        assert_eq!(auroc(&[0.1, 0.5, 0.5, 0.9], &[0, 0, 1, 1]), Some(0.875));
        assert_eq!(auroc(&[0.1, 0.2], &[1, 1]), None);
    }

    #[test]
    fn least_squares_recovers_a_linear_map() {
        let rows: Vec<Vec<f64>> = (0..50).map(|i| vec![1.0, i as f64, (i * i % 7) as f64]).collect();
        let y: Vec<f64> = rows.iter().map(|r| 2.0 - 0.5 * r[1] + 3.0 * r[2]).collect();
        let x = least_squares(&rows, &y).unwrap();
        for (a, b) in x.iter().zip([2.0, -0.5, 3.0]) {
            assert!((a - b).abs() < 1e-3, "{x:?}");
        }
    }

    #[test]
    fn upsampling_is_exact_at_patch_centres_and_clamped_outside() {
        let field: Vec<f64> = (0..GRID * GRID).map(|k| (k % GRID) as f64).collect();
        // the centre of patch column 3 is pixel 16 + 24 = 40 (its left half-pixel 39.5)
        assert!((upsample(&field, 40, 100) - 3.0 - 0.5 / 8.0).abs() < 1e-9);
        assert_eq!(upsample(&field, 0, 0), 0.0);
        assert_eq!(upsample(&field, 223, 0), (GRID - 1) as f64);
    }

    #[test]
    fn the_grid_composition_is_compose() {
        let w = Weights {
            bias: 9.0,
            w_phi: -6.0,
            w_c: -3.0,
            w_e: 0.4,
        };
        for (phi, c, e) in [(0.5, 0.2, 3.0), (1.0, 1.0, -10.0), (-1.0, -1.0, 40.0)] {
            let map = crate::map::generate::lake(1);
            let g = grid_from_terms(&w, &vec![(phi, c, e); 224 * 224], &map);
            assert!((g.values[7] as f64 - compose_one(&w, phi, c, e)).abs() < 1e-5);
        }
    }

    #[test]
    fn gates_measure_distance_to_the_task_geometry() {
        let g = Gate::Path(vec![Vec2::new(0.0, 0.0), Vec2::new(10.0, 0.0)], false);
        assert!((g.distance(Vec2::new(5.0, 3.0)) - 3.0).abs() < 1e-9);
        assert!((Gate::Point(Vec2::new(1.0, 1.0)).distance(Vec2::new(4.0, 5.0)) - 5.0).abs() < 1e-9);
        assert_eq!(Gate::Everywhere.distance(Vec2::new(99.0, 0.0)), 0.0);
    }
}
