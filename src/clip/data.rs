//! The generated, annotated dataset of the paper's recipe (§IV-A,
//! "Dataset"): overhead images of procedural lakes, 224 × 224 at 0.5 m/px,
//! cut into 32 px windows every 8 px (25 × 25 = 625 patches of 16 m), each
//! patch with binary relevance labels for the predefined [`PHRASES`] and
//! environmental features (depth, distance to shore, to obstacles,
//! clearance). Everything is a pure function of the seed.
//!
//! The labels describe what a patch's pixels show (a dock, a fountain, an
//! island, shoreline, open water, shallow water): a patch does not show
//! where in the lake it is, so regions ("the north half", "the left
//! fountain") are not phrases; the CLIP TSUM handles them geometrically
//! (see [`super::tsum`]).

use crate::map::geometry::Vec2;
use crate::map::{FeatureKind, Map};
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Window (px) and stride (px) of the patch grid.
pub const WINDOW: u32 = 32;
pub const STRIDE: u32 = 8;
/// Patches per side of a 224 px image.
pub const GRID: usize = ((crate::map::generate::SIZE_PX - WINDOW) / STRIDE + 1) as usize;

/// What a phrase is to a mission.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    Subtask,
    Constraint,
}

/// The predefined phrases (their index is the label column).
pub const PHRASES: [(&str, Family); 8] = [
    ("go to the dock", Family::Subtask),
    ("circle the fountain", Family::Subtask),
    ("circle the island", Family::Subtask),
    ("follow the shoreline", Family::Subtask),
    ("explore open water", Family::Subtask),
    ("avoid the obstacle", Family::Constraint),
    ("stay off the shore", Family::Constraint),
    ("keep out of shallow water", Family::Constraint),
];
pub const DOCK: usize = 0;
pub const FOUNTAIN: usize = 1;
pub const ISLAND: usize = 2;
pub const SHORELINE: usize = 3;
pub const OPEN_WATER: usize = 4;
pub const OBSTACLE: usize = 5;
pub const SHORE: usize = 6;
pub const SHALLOW: usize = 7;
pub const N_PHRASES: usize = PHRASES.len();

/// Extra phrasings in the tokenizer's corpus (so a mission's wording of a
/// phrase is not all `<unk>`).
pub const CORPUS_EXTRA: [&str; 4] = [
    "a dock a fountain an island the shore open water shallow",
    "visit reach start end at near around keep away from distance",
    "perimeter lake boat berth pier obstacle region area",
    "north south east west left right middle",
];

/// Depth below which water counts as shallow, as a fraction of the map's
/// deepest value.
pub const SHALLOW_FRACTION: f64 = 0.3;

/// Environmental features of a location (paper: env_features(l)):
/// in water (0/1), clearance, distance to shore, distance to an obstacle
/// (each capped at [`FEATURE_CAP_M`]), and depth as a fraction of the
/// map's deepest.
pub const N_FEATURES: usize = 5;
pub const FEATURE_CAP_M: f64 = 10.0;

pub fn env_features(map: &Map, p: Vec2) -> [f32; N_FEATURES] {
    let water = map.water.contains(p);
    let shore = if water { map.water.boundary_closest(p).0 } else { 0.0 };
    let obstacle = map
        .features
        .iter()
        .filter(|f| f.kind.is_obstacle())
        .map(|f| f.shape.signed_distance(p).max(0.0))
        .fold(FEATURE_CAP_M, f64::min);
    let clearance = map.clearance(p);
    [
        water as u8 as f32,
        clearance.min(FEATURE_CAP_M) as f32,
        shore.min(FEATURE_CAP_M) as f32,
        obstacle.min(FEATURE_CAP_M) as f32,
        (map.depth_at(p) / map.max_depth().max(1e-6)) as f32,
    ]
}

/// The environmental part of the reference TSUM at a location (the
/// ground-truth annotation ê of paper step ii): what clearance alone
/// tolerates, as in [`crate::tsum::reference`].
pub fn env_target(map: &Map, p: Vec2) -> f32 {
    use crate::tsum::{RELAX_PER_M, U_MAX_M, U_MIN_M};
    if !map.water.contains(p) {
        return U_MIN_M as f32;
    }
    let c = map.clearance(p);
    (c.max(U_MIN_M) + 0.5 * RELAX_PER_M * c).min(U_MAX_M) as f32
}

/// One annotated image.
#[derive(Clone, Debug)]
pub struct Sample {
    pub seed: u64,
    pub image: RgbImage,
    /// [GRID·GRID][N_PHRASES], 0 or 1.
    pub labels: Vec<[u8; N_PHRASES]>,
    /// [GRID·GRID] features at each patch centre.
    pub features: Vec<[f32; N_FEATURES]>,
    /// [GRID·GRID] ê at each patch centre.
    pub env_target: Vec<f32>,
}

/// Pixel classes of an overhead image.
const LAND: u8 = 1;
const DOCK_PX: u8 = 2;
const FOUNTAIN_PX: u8 = 4;
const ISLAND_PX: u8 = 8;
const SHALLOW_PX: u8 = 16;

fn pixel_classes(map: &Map) -> Vec<u8> {
    let (w, h) = map.size_px;
    let max_depth = map.max_depth();
    let mut out = Vec::with_capacity((w * h) as usize);
    for row in 0..h {
        for col in 0..w {
            let p = crate::map::render::pixel_center(map, col, row);
            let mut c = 0u8;
            if !map.water.contains(p) {
                c |= LAND;
            } else if map.depth_at(p) < SHALLOW_FRACTION * max_depth {
                c |= SHALLOW_PX;
            }
            for f in &map.features {
                let d = f.shape.signed_distance(p);
                match f.kind {
                    FeatureKind::Dock if d <= 0.0 => c |= DOCK_PX,
                    // the spray and the inner foam ring are what shows
                    FeatureKind::Fountain if d <= 2.0 => c |= FOUNTAIN_PX,
                    FeatureKind::Island | FeatureKind::Obstacle if d <= 0.0 => c |= ISLAND_PX,
                    _ => {}
                }
            }
            out.push(c);
        }
    }
    out
}

/// Labels of the window with top-left (`x`, `y`) from pixel classes.
fn window_labels(classes: &[u8], width: u32, x: u32, y: u32) -> [u8; N_PHRASES] {
    let mut count = [0u32; 5];
    for r in y..y + WINDOW {
        for c in x..x + WINDOW {
            let v = classes[(r * width + c) as usize];
            for (k, bit) in [LAND, DOCK_PX, FOUNTAIN_PX, ISLAND_PX, SHALLOW_PX].iter().enumerate() {
                if v & bit != 0 {
                    count[k] += 1;
                }
            }
        }
    }
    let n = WINDOW * WINDOW;
    let [land, dock, fountain, island, shallow] = count;
    let min_px = 6;
    let mut l = [0u8; N_PHRASES];
    l[DOCK] = (dock >= min_px) as u8;
    l[FOUNTAIN] = (fountain >= min_px) as u8;
    l[ISLAND] = (island >= min_px) as u8;
    l[SHORELINE] = (land >= n / 10 && land <= n - n / 10) as u8;
    l[OPEN_WATER] = (land == 0 && dock == 0 && fountain == 0 && island == 0) as u8;
    l[OBSTACLE] = (dock + fountain + island >= min_px) as u8;
    l[SHORE] = (land >= min_px) as u8;
    l[SHALLOW] = (shallow >= n / 4) as u8;
    l
}

/// Top-left corner of patch `k` of the grid.
pub fn patch_corner(k: usize) -> (u32, u32) {
    ((k % GRID) as u32 * STRIDE, (k / GRID) as u32 * STRIDE)
}

/// ENU centre of patch `k`.
pub fn patch_center(map: &Map, k: usize) -> Vec2 {
    let (x, y) = patch_corner(k);
    let h = map.size_px.1 as f64;
    let r = map.resolution;
    let half = WINDOW as f64 / 2.0;
    Vec2::new((x as f64 + half) * r, (h - y as f64 - half) * r)
}

/// The lake seed of image `i` of a dataset made from `seed`.
pub fn image_seed(seed: u64, i: usize) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xC11D_DA7A);
    rng.set_stream(i as u64);
    rng.random()
}

/// Annotates one lake.
pub fn sample(lake_seed: u64) -> Sample {
    let map = crate::map::generate::lake(lake_seed);
    let image = crate::map::render::overhead(&map, lake_seed);
    annotate(&map, image, lake_seed)
}

/// Annotates an image of `map`.
pub fn annotate(map: &Map, image: RgbImage, seed: u64) -> Sample {
    let classes = pixel_classes(map);
    let n = GRID * GRID;
    let mut labels = Vec::with_capacity(n);
    let mut features = Vec::with_capacity(n);
    let mut env = Vec::with_capacity(n);
    for k in 0..n {
        let (x, y) = patch_corner(k);
        labels.push(window_labels(&classes, map.size_px.0, x, y));
        let p = patch_center(map, k);
        features.push(env_features(map, p));
        env.push(env_target(map, p));
    }
    Sample {
        seed,
        image,
        labels,
        features,
        env_target: env,
    }
}

/// Images `range` of the dataset made from `seed`, on `threads` threads.
pub fn samples(seed: u64, range: std::ops::Range<usize>, threads: usize) -> Vec<Sample> {
    let idx: Vec<usize> = range.collect();
    let threads = threads.max(1);
    let chunk = idx.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> = idx
            .chunks(chunk)
            .map(|part| s.spawn(move || part.iter().map(|&i| sample(image_seed(seed, i))).collect::<Vec<_>>()))
            .collect();
        handles.into_iter().flat_map(|h| h.join().unwrap_or_default()).collect()
    })
}

/// The split sizes of the paper: 2000 train, 500 validation.
pub const N_TRAIN: usize = 2000;
pub const N_VAL: usize = 500;

/// One of the 8 rotations/flips of a square image (augmentation; the
/// labels describe the window's content and do not change).
pub fn dihedral(img: &RgbImage, k: u8) -> RgbImage {
    use image::imageops::{flip_horizontal, rotate90, rotate180, rotate270};
    let r = match k % 4 {
        0 => img.clone(),
        1 => rotate90(img),
        2 => rotate180(img),
        _ => rotate270(img),
    };
    if k >= 4 { flip_horizontal(&r) } else { r }
}

/// Patch `k` of a sample, transformed by `aug` (0 = none).
pub fn patch(s: &Sample, k: usize, aug: u8) -> RgbImage {
    let (x, y) = patch_corner(k);
    let crop = image::imageops::crop_imm(&s.image, x, y, WINDOW, WINDOW).to_image();
    if aug == 0 { crop } else { dihedral(&crop, aug) }
}

/// Positive rate of each phrase over samples.
pub fn positive_rates(samples: &[Sample]) -> [f64; N_PHRASES] {
    let mut pos = [0usize; N_PHRASES];
    let mut n = 0usize;
    for s in samples {
        for l in &s.labels {
            n += 1;
            for (p, v) in pos.iter_mut().zip(l) {
                *p += *v as usize;
            }
        }
    }
    pos.map(|p| p as f64 / n.max(1) as f64)
}

/// Writes images `range` for inspection: `images/NNNN.png` and one
/// `labels.jsonl` line per image (seed, split, labels and features per
/// patch).
pub fn write(dir: &std::path::Path, seed: u64, count: usize, threads: usize) -> std::io::Result<()> {
    use std::io::Write;
    let img_dir = dir.join("images");
    std::fs::create_dir_all(&img_dir)?;
    let mut out = std::io::BufWriter::new(std::fs::File::create(dir.join("labels.jsonl"))?);
    let step = 100;
    let mut i = 0;
    while i < count {
        let end = (i + step).min(count);
        for (j, s) in samples(seed, i..end, threads).into_iter().enumerate() {
            let idx = i + j;
            s.image
                .save(img_dir.join(format!("{idx:04}.png")))
                .map_err(std::io::Error::other)?;
            let line = serde_json::json!({
                "index": idx,
                "split": if idx < N_TRAIN { "train" } else { "validation" },
                "lake_seed": s.seed,
                "window_px": WINDOW, "stride_px": STRIDE, "grid": GRID,
                "labels": s.labels.iter().map(|l| l.to_vec()).collect::<Vec<_>>(),
                "features": s.features.iter().map(|f| f.to_vec()).collect::<Vec<_>>(),
                "env_target": s.env_target,
            });
            writeln!(out, "{line}")?;
        }
        i = end;
    }
    let phrases: Vec<_> = PHRASES
        .iter()
        .map(|(t, f)| serde_json::json!({"text": t, "family": f}))
        .collect();
    let meta = serde_json::json!({
        "seed": seed, "images": count, "train": N_TRAIN, "validation": N_VAL,
        "image_px": crate::map::generate::SIZE_PX, "resolution_m": crate::map::generate::RESOLUTION,
        "phrases": phrases,
        "features": ["in_water", "clearance_m", "shore_distance_m", "obstacle_distance_m", "depth_fraction"],
        "augmentation": "rotations by 90° and flips of each patch, drawn during training",
    });
    std::fs::write(dir.join("dataset.json"), serde_json::to_string_pretty(&meta)? + "\n")?;
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_deterministic_and_labels_are_consistent() {
        let a = samples(7, 0..2, 2);
        let b = samples(7, 0..2, 1);
        assert_eq!(a.len(), 2);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.image, y.image);
            assert_eq!(x.labels, y.labels);
        }
        assert_eq!(a[0].labels.len(), GRID * GRID);
        for l in &a[0].labels {
            // open water excludes shore and obstacles
            if l[OPEN_WATER] == 1 {
                assert_eq!((l[SHORE], l[OBSTACLE], l[SHORELINE]), (0, 0, 0));
            }
            if l[DOCK] == 1 || l[FOUNTAIN] == 1 || l[ISLAND] == 1 {
                assert_eq!(l[OBSTACLE], 1);
            }
        }
        let rates = positive_rates(&a);
        for k in [FOUNTAIN, SHORELINE, OPEN_WATER, SHORE] {
            assert!(rates[k] > 0.0 && rates[k] < 1.0, "phrase {k}: {rates:?}");
        }
        // the corner patch is land
        assert_eq!(a[0].labels[0][SHORE], 1);
        assert_eq!(a[0].features[0][0], 0.0);
    }

    #[test]
    fn augmentation_is_a_permutation_of_pixels() {
        let s = &samples(3, 0..1, 1)[0];
        let p = patch(s, 300, 0);
        for k in 1..8 {
            let q = patch(s, 300, k);
            let mut a: Vec<_> = p.pixels().map(|x| x.0).collect();
            let mut b: Vec<_> = q.pixels().map(|x| x.0).collect();
            a.sort();
            b.sort();
            assert_eq!(a, b);
        }
        assert_ne!(patch(s, 300, 1), p);
    }
}
