//! The procedural lake generator (`guidec map generate`): from a seed, a
//! lake of the paper's format (224 × 224 px at 0.5 m/px) with an irregular
//! shoreline, one to four fountains, a dock, up to two islands and a depth
//! grid, written as a map folder (`map.yaml`, `overhead.png`, `depth.png`).
//! Used for training, the CLIP dataset and held-out evaluation.

use super::geo::LatLon;
use super::geometry::{Polygon, Shape, Vec2};
use super::render::{self, fbm};
use super::{DepthGrid, Feature, FeatureKind, Map};
use crate::source::{SourceFile, Span};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write as _;
use std::path::Path;

/// Pixels per side and metres per pixel of generated maps (the paper's).
pub const SIZE_PX: u32 = 224;
pub const RESOLUTION: f64 = 0.5;

fn star_polygon(rng: &mut ChaCha8Rng, center: Vec2, radius: f64, roughness: f64, n: usize) -> Vec<Vec2> {
    let harmonics: Vec<(f64, f64)> = (2..7)
        .map(|k| {
            (
                rng.random_range(0.0..roughness) / (k as f64 * 0.6),
                rng.random_range(0.0..std::f64::consts::TAU),
            )
        })
        .collect();
    (0..n)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            let r: f64 = harmonics
                .iter()
                .enumerate()
                .map(|(k, (a, ph))| a * ((k + 2) as f64 * t + ph).sin())
                .sum();
            let r = radius * (1.0 + r).max(0.35);
            center + Vec2::from_angle(t) * r
        })
        .collect()
}

fn round_half(p: Vec2) -> Vec2 {
    Vec2::new((p.x * 2.0).round() / 2.0, (p.y * 2.0).round() / 2.0)
}

fn compass(d: Vec2) -> &'static str {
    let a = d.y.atan2(d.x).to_degrees();
    match a {
        a if (-22.5..22.5).contains(&a) => "east",
        a if (22.5..67.5).contains(&a) => "north-east",
        a if (67.5..112.5).contains(&a) => "north",
        a if (112.5..157.5).contains(&a) => "north-west",
        a if (-67.5..-22.5).contains(&a) => "south-east",
        a if (-112.5..-67.5).contains(&a) => "south",
        a if (-157.5..-112.5).contains(&a) => "south-west",
        _ => "west",
    }
}

/// Generates a lake from `seed`. The map is valid by construction: the
/// shoreline is star-shaped (simple), fountains and islands keep clear of
/// the shore and of each other, and the dock's berth is open water.
pub fn lake(seed: u64) -> Map {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let side = SIZE_PX as f64 * RESOLUTION;
    let center = Vec2::new(
        side / 2.0 + rng.random_range(-4.0..4.0),
        side / 2.0 + rng.random_range(-4.0..4.0),
    );
    let radius = rng.random_range(36.0..47.0);
    let water: Vec<Vec2> = star_polygon(&mut rng, center, radius, 0.35, 48)
        .into_iter()
        .map(|p| round_half(Vec2::new(p.x.clamp(3.0, side - 3.0), p.y.clamp(3.0, side - 3.0))))
        .collect();
    let water = Polygon::new(water);
    let mut features: Vec<Feature> = Vec::new();
    let clear_of = |features: &[Feature], p: Vec2, r: f64| features.iter().all(|f| f.shape.signed_distance(p) > r);

    // Dock: on a random shore vertex, pointing into the water.
    let n = water.points.len();
    let k = rng.random_range(0..n);
    let (a, b) = (water.points[(k + n - 1) % n], water.points[(k + 1) % n]);
    let tangent = b - a;
    let ccw = water.signed_area() > 0.0;
    let mut normal = if ccw {
        Vec2::new(-tangent.y, tangent.x)
    } else {
        Vec2::new(tangent.y, -tangent.x)
    };
    normal = normal * (1.0 / normal.norm().max(1e-9));
    let shore = water.points[k];
    let dock_len = 10.0;
    let dock_center = shore + normal * (dock_len / 2.0 - 3.0);
    let heading = normal.y.atan2(normal.x) - std::f64::consts::FRAC_PI_2;
    let corners = [
        (-2.0, -dock_len / 2.0),
        (2.0, -dock_len / 2.0),
        (2.0, dock_len / 2.0),
        (-2.0, dock_len / 2.0),
    ];
    let dock_pts: Vec<Vec2> = corners
        .iter()
        .map(|&(u, v)| dock_center + Vec2::new(u, v).rotate(heading))
        .collect();
    let berth = shore + normal * (dock_len - 3.0 + 2.0);
    features.push(Feature {
        name: "dock".into(),
        kind: FeatureKind::Dock,
        aliases: vec!["pier".into(), "jetty".into(), "landing".into()],
        shape: Shape::Polygon { points: dock_pts },
        outflow: 0.0,
        berth: Some(round_half(berth)),
        span: Span::default(),
        in_geojson: false,
    });

    let in_water_clear = |p: Vec2, r: f64| water.contains(p) && water.boundary_closest(p).0 > r;
    // Fountains.
    let n_fountains = rng.random_range(1..=4);
    let mut fountains: Vec<(Vec2, f64)> = Vec::new();
    for _ in 0..400 {
        if fountains.len() == n_fountains {
            break;
        }
        let p = round_half(
            center
                + Vec2::from_angle(rng.random_range(0.0..std::f64::consts::TAU)) * rng.random_range(0.0..radius * 0.7),
        );
        let r = (rng.random_range(1.5..3.0_f64) * 2.0).round() / 2.0;
        if in_water_clear(p, 12.0)
            && clear_of(&features, p, 14.0)
            && fountains.iter().all(|(q, _)| q.dist(p) > 20.0)
            && p.dist(berth) > 15.0
        {
            fountains.push((p, r));
            features.push(Feature {
                name: String::new(),
                kind: FeatureKind::Fountain,
                aliases: vec![],
                shape: Shape::Circle { center: p, radius: r },
                outflow: (rng.random_range(0.3..0.8_f64) * 10.0).round() / 10.0,
                berth: None,
                span: Span::default(),
                in_geojson: false,
            });
        }
    }
    // Islands.
    let n_islands = rng.random_range(0..=2);
    let mut islands = 0;
    for _ in 0..400 {
        if islands == n_islands {
            break;
        }
        let p = round_half(
            center
                + Vec2::from_angle(rng.random_range(0.0..std::f64::consts::TAU)) * rng.random_range(0.0..radius * 0.75),
        );
        let r = rng.random_range(3.0..6.5);
        if in_water_clear(p, r + 10.0) && clear_of(&features, p, r + 12.0) && p.dist(berth) > r + 15.0 {
            let pts: Vec<Vec2> = star_polygon(&mut rng, p, r, 0.3, 14)
                .into_iter()
                .map(round_half)
                .collect();
            let poly = Polygon::new(pts);
            if poly.self_intersects() {
                continue;
            }
            features.push(Feature {
                name: String::new(),
                kind: FeatureKind::Island,
                aliases: vec![],
                shape: Shape::Polygon { points: poly.points },
                outflow: 0.0,
                berth: None,
                span: Span::default(),
                in_geojson: false,
            });
            islands += 1;
        }
    }
    name_features(&mut features, water.bbox().center());

    let mut map = Map {
        name: format!("gen-{seed}"),
        dir: Default::default(),
        source: SourceFile {
            path: String::new(),
            text: String::new(),
        },
        geojson: None,
        image: None,
        size_px: (SIZE_PX, SIZE_PX),
        resolution: RESOLUTION,
        origin: LatLon {
            lat: rng.random_range(-60.0..60.0_f64).round_to(6),
            lon: rng.random_range(-179.0..179.0_f64).round_to(6),
        },
        water,
        features,
        depth: None,
        nav: Default::default(),
        grids: Default::default(),
    };
    map.depth = Some(bathymetry(&map, seed));
    map
}

trait RoundTo {
    fn round_to(self, digits: i32) -> f64;
}

impl RoundTo for f64 {
    fn round_to(self, digits: i32) -> f64 {
        let k = 10f64.powi(digits);
        (self * k).round() / k
    }
}

/// Names fountains and islands after where they lie: the one nearest the
/// centre is "central", the others take compass names, with left/right
/// and top/bottom aliases.
fn name_features(features: &mut [Feature], center: Vec2) {
    for kind in [FeatureKind::Fountain, FeatureKind::Island] {
        let word = kind.as_str();
        let idx: Vec<usize> = (0..features.len()).filter(|&i| features[i].kind == kind).collect();
        let central = idx.iter().copied().min_by(|&a, &b| {
            features[a]
                .shape
                .center()
                .dist(center)
                .total_cmp(&features[b].shape.center().dist(center))
        });
        let mut used: Vec<String> = Vec::new();
        for &i in &idx {
            let c = features[i].shape.center();
            let (mut name, mut aliases) = if Some(i) == central && c.dist(center) < 15.0 {
                (
                    format!("central {word}"),
                    vec![format!("middle {word}"), format!("center {word}")],
                )
            } else {
                let dir = compass(c - center);
                let mut al = Vec::new();
                let lr = if dir.contains("west") {
                    Some("left")
                } else if dir.contains("east") {
                    Some("right")
                } else {
                    None
                };
                let tb = if dir.contains("north") {
                    Some("top")
                } else if dir.contains("south") {
                    Some("bottom")
                } else {
                    None
                };
                match (tb, lr) {
                    (Some(t), Some(l)) => al.push(format!("{t}-{l} {word}")),
                    (None, Some(l)) => al.push(format!("{l} {word}")),
                    (Some(t), None) => al.push(format!("{t} {word}")),
                    _ => {}
                }
                (format!("{dir} {word}"), al)
            };
            let mut k = 2;
            while used.contains(&name) {
                name = format!("{word} {k}");
                aliases.clear();
                k += 1;
            }
            aliases.retain(|a| !used.contains(a));
            used.push(name.clone());
            used.extend(aliases.iter().cloned());
            features[i].name = name;
            features[i].aliases = aliases;
        }
    }
}

/// Depth: a shelf deepening away from shore and islands, modulated by
/// low-frequency noise (so the bottom is not a pure function of the
/// outline), up to 3–8 m.
pub fn bathymetry(map: &Map, seed: u64) -> DepthGrid {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xDE_97);
    let max_m: f64 = rng.random_range(3.0..8.0_f64).round_to(1);
    let (w, h) = map.size_px;
    let mut values = Vec::with_capacity((w * h) as usize);
    for row in 0..h {
        for col in 0..w {
            let p = render::pixel_center(map, col, row);
            let d = map.shore_distance(p);
            let shelf = 1.0 - (-d / super::DEPTH_SHELF_M).exp();
            let n = fbm(seed ^ 0xB07, p.x * 0.05, p.y * 0.05);
            let v = if map.water.contains(p) {
                (max_m * shelf * (0.75 + 0.5 * n)).min(max_m)
            } else {
                0.0
            };
            // quantised as the 8-bit image stores it
            values.push(((v / max_m * 255.0).round() / 255.0 * max_m) as f32);
        }
    }
    DepthGrid {
        width: w,
        height: h,
        max_m,
        values,
    }
}

/// The map's `map.yaml` text.
pub fn map_yaml(map: &Map) -> String {
    let mut s = String::new();
    let pt = |p: Vec2| format!("[{}, {}]", p.x, p.y);
    let _ = writeln!(
        s,
        "# Generated by `guidec map generate`. Local ENU metres from the south-west corner."
    );
    let _ = writeln!(s, "name: {}", map.name);
    let _ = writeln!(s, "image: overhead.png");
    let _ = writeln!(s, "size_px: [{}, {}]", map.size_px.0, map.size_px.1);
    let _ = writeln!(s, "resolution: {}", map.resolution);
    let _ = writeln!(s, "origin: {{ lat: {}, lon: {} }}", map.origin.lat, map.origin.lon);
    if let Some(d) = &map.depth {
        let _ = writeln!(s, "depth: {{ image: depth.png, max_m: {} }}", d.max_m);
    }
    let _ = writeln!(s, "water:");
    for p in &map.water.points {
        let _ = writeln!(s, "  - {}", pt(*p));
    }
    let _ = writeln!(s, "features:");
    for f in &map.features {
        let _ = writeln!(s, "  - name: {}", f.name);
        let _ = writeln!(s, "    kind: {}", f.kind.as_str());
        if !f.aliases.is_empty() {
            let _ = writeln!(s, "    aliases: [{}]", f.aliases.join(", "));
        }
        match &f.shape {
            Shape::Circle { center, radius } => {
                let _ = writeln!(s, "    circle: {{ center: {}, radius: {radius} }}", pt(*center));
            }
            Shape::Polygon { points } => {
                let list: Vec<String> = points
                    .iter()
                    .map(|p| pt(Vec2::new(p.x.round_to(3), p.y.round_to(3))))
                    .collect();
                let _ = writeln!(s, "    polygon: [{}]", list.join(", "));
            }
            Shape::Point { at } => {
                let _ = writeln!(s, "    point: {}", pt(*at));
            }
        }
        if f.outflow > 0.0 {
            let _ = writeln!(s, "    outflow: {}", f.outflow);
        }
        if let Some(b) = f.berth {
            let _ = writeln!(s, "    berth: {}", pt(b));
        }
    }
    s
}

/// Writes a map folder: `map.yaml`, `overhead.png` (painted with `seed`)
/// and `depth.png` when the map has a depth grid.
pub fn write_folder(map: &Map, dir: &Path, seed: u64) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join("map.yaml"), map_yaml(map))?;
    let img = render::overhead(map, seed);
    img.save(dir.join("overhead.png")).map_err(std::io::Error::other)?;
    if let Some(d) = &map.depth {
        depth_image(d)
            .save(dir.join("depth.png"))
            .map_err(std::io::Error::other)?;
    }
    Ok(())
}

/// A depth grid as the 8-bit image `map.yaml`'s `depth:` refers to.
pub fn depth_image(d: &DepthGrid) -> image::GrayImage {
    image::GrayImage::from_fn(d.width, d.height, |x, y| {
        let v = d.values[(y * d.width + x) as usize] as f64 / d.max_m * 255.0;
        image::Luma([v.round().clamp(0.0, 255.0) as u8])
    })
}
