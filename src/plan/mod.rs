//! The plan artifact (`guidec compile` → `PLAN.guide`): everything a target
//! needs to run a mission — the IR with its spans and source text, the
//! legs, the TSUM grid and the hashes of what it was compiled from.
//!
//! Format: a safetensors file. Tensor `tsum` (F32, [height, width], row 0
//! north) holds the grid; the metadata holds `format` (`guidec-plan`),
//! `version`, `plan` (the rest, as JSON) and SHA-256 digests of the JSON
//! and of the tensor bytes. Loading checks all of them, so a truncated or
//! edited plan is refused with a message saying what is wrong.

pub mod legs;
mod validate;

use crate::map::Map;
use crate::map::geometry::Vec2;
use crate::mission::ir::Mission;
use crate::mission::ir::ObjectiveKind;
use crate::tsum::TsumGrid;
use crate::world::Pose;
use legs::Leg;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::Path;

/// Version of the plan format.
pub const PLAN_VERSION: u32 = 1;
const FORMAT: &str = "guidec-plan";

/// How the TSUM was made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum TsumSource {
    /// From the resolved geometry (the ground truth of DESIGN §5).
    Reference,
    /// From a CLIP over the overhead image (`src/clip`, DESIGN §5).
    Clip,
}

/// What makes the TSUM at compile time.
pub enum TsumBy<'a> {
    Reference,
    /// A CLIP with its fitted head, and the overhead image it looks at.
    Clip(&'a crate::clip::tsum::ClipTsum, &'a image::RgbImage),
}

/// Digests of the inputs, to tell when a plan is stale.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hashes {
    /// SHA-256 of the mission file's bytes.
    pub mission: String,
    /// SHA-256 of the map file's bytes.
    pub map: String,
    /// The policy the plan binds (a method name or a model path).
    pub policy: String,
    /// The CLIP model (and fitted head) that made the TSUM, when one did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip: Option<String>,
    /// SHA-256 of the overhead image's pixels the CLIP looked at
    /// ([`image_digest`]), when a CLIP made the TSUM (format version 1
    /// plans from before session 43 have none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
}

/// A compiled plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub version: u32,
    pub mission: Mission,
    pub legs: Vec<Leg>,
    pub tsum_source: TsumSource,
    pub tsum: TsumGrid,
    pub hashes: Hashes,
}

/// Why a plan could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("cannot read plan {path}: {error}")]
    Io { path: String, error: String },
    #[error("{path} is not a guidec plan: {why}")]
    NotAPlan { path: String, why: String },
    #[error("{path} was written by plan format version {found}; this guidec reads version {PLAN_VERSION}")]
    Version { path: String, found: String },
    #[error("{path} is corrupt: {why}")]
    Corrupt { path: String, why: String },
    #[error("{path} is stale: {why}; compile the mission again")]
    Stale { path: String, why: String },
}

/// Hex SHA-256 of bytes.
pub fn sha256(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Hex SHA-256 of an overhead image's decoded pixels with its size: what a
/// CLIP TSUM was made from. Decoded, so a PNG written again with other
/// compression but the same pixels is the same image.
pub fn image_digest(img: &image::RgbImage) -> String {
    let mut h = Sha256::new();
    h.update(b"rgb8\0");
    h.update(img.width().to_le_bytes());
    h.update(img.height().to_le_bytes());
    h.update(img.as_raw());
    hex(&h.finalize())
}

impl Plan {
    /// Compiles a resolved mission with the reference TSUM. `_source` is
    /// kept for existing callers and must be `Reference`: a CLIP TSUM needs
    /// its model and image, see [`Plan::compile_by`].
    pub fn compile(mission: Mission, map: &Map, _source: TsumSource) -> Plan {
        let legs = legs::plan(&mission, map);
        let tsum = crate::tsum::reference(&mission, map, &legs);
        Plan::assemble(mission, map, legs, tsum, TsumSource::Reference, None)
    }

    /// Compiles a resolved mission: legs, the TSUM made `by` and the hashes.
    pub fn compile_by(mission: Mission, map: &Map, by: TsumBy) -> Result<Plan, crate::clip::ClipError> {
        let legs = legs::plan(&mission, map);
        Ok(match by {
            TsumBy::Reference => {
                let tsum = crate::tsum::reference(&mission, map, &legs);
                Plan::assemble(mission, map, legs, tsum, TsumSource::Reference, None)
            }
            TsumBy::Clip(clip, image) => {
                let tsum = clip.tsum(&mission, map, &legs, image)?;
                let by = Some((clip.hash(), image_digest(image)));
                Plan::assemble(mission, map, legs, tsum, TsumSource::Clip, by)
            }
        })
    }

    fn assemble(
        mission: Mission,
        map: &Map,
        legs: Vec<Leg>,
        tsum: TsumGrid,
        source: TsumSource,
        clip: Option<(String, String)>,
    ) -> Plan {
        let (clip, image) = clip.unzip();
        let hashes = Hashes {
            mission: sha256(mission.source.text.as_bytes()),
            map: sha256(&map.digest_bytes()),
            policy: mission.policy.value.clone(),
            clip,
            image,
        };
        Plan {
            version: PLAN_VERSION,
            mission,
            legs,
            tsum_source: source,
            tsum,
            hashes,
        }
    }

    /// Whether the overhead image a CLIP TSUM was made from differs from
    /// `map`'s now (other pixels, unreadable, or no longer named), in
    /// words; `None` for a reference TSUM, a plan that recorded no image,
    /// or the same pixels. Not a reason to refuse the plan, which carries
    /// its TSUM, but a reason to compile it again to see the new image.
    pub fn image_changed(&self, map: &Map) -> Option<String> {
        let want = self.hashes.image.as_ref()?;
        let Some(file) = &map.image else {
            return Some(format!(
                "its CLIP TSUM was made from an overhead image that map `{}` no longer names",
                map.name
            ));
        };
        match image::open(file) {
            Err(e) => Some(format!(
                "the overhead image {} its CLIP TSUM was made from cannot be read to compare ({e})",
                file.display()
            )),
            Ok(img) if image_digest(&img.to_rgb8()) != *want => Some(format!(
                "the overhead image {} changed since its CLIP TSUM was made from it",
                file.display()
            )),
            Ok(_) => None,
        }
    }

    /// Where a plan's vessel starts in the simulator: the mission's start
    /// point, else the most open water of the map (largest clearance, on a
    /// 2 m grid) — so "navigate to the dock" does not start at the dock;
    /// heading toward the first point of the route more than 3 m away.
    pub fn start_pose(&self, map: &Map) -> Pose {
        let plan = self;
        let start = plan
            .mission
            .objectives
            .iter()
            .find_map(|o| match &o.kind {
                ObjectiveKind::Start { at } => Some(at.point),
                _ => None,
            })
            .or_else(|| open_water(map))
            .unwrap_or_else(|| map.extent() * 0.5);
        let ahead = plan
            .legs
            .iter()
            .flat_map(|l| l.route_points())
            .find(|p| p.dist(start) > 3.0)
            .unwrap_or_else(|| map.extent() * 0.5);
        let d = ahead - start;
        Pose::new(start.x, start.y, d.y.atan2(d.x))
    }

    /// The plan as bytes (safetensors).
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let json = serde_json::to_string(self).map_err(|e| e.to_string())?;
        let data: Vec<u8> = self.tsum.values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let mut meta = HashMap::new();
        meta.insert("format".to_string(), FORMAT.to_string());
        meta.insert("version".to_string(), PLAN_VERSION.to_string());
        meta.insert("plan_sha256".to_string(), sha256(json.as_bytes()));
        meta.insert("tsum_sha256".to_string(), sha256(&data));
        meta.insert("plan".to_string(), json);
        let view = safetensors::tensor::TensorView::new(
            safetensors::Dtype::F32,
            vec![self.tsum.height as usize, self.tsum.width as usize],
            &data,
        )
        .map_err(|e| e.to_string())?;
        let bytes = safetensors::serialize([("tsum", view)], Some(meta)).map_err(|e| e.to_string())?;
        canonical_header(bytes)
    }

    pub fn save(&self, path: &Path) -> Result<(), PlanError> {
        let io = |e: String| PlanError::Io {
            path: path.display().to_string(),
            error: e,
        };
        let bytes = self.to_bytes().map_err(io)?;
        std::fs::write(path, bytes).map_err(|e| io(e.to_string()))
    }

    /// Reads and verifies a plan.
    pub fn from_bytes(path: &str, bytes: &[u8]) -> Result<Plan, PlanError> {
        let not = |why: String| PlanError::NotAPlan {
            path: path.to_string(),
            why,
        };
        let corrupt = |why: String| PlanError::Corrupt {
            path: path.to_string(),
            why,
        };
        let (_, header) =
            safetensors::SafeTensors::read_metadata(bytes).map_err(|e| not(format!("unreadable header ({e})")))?;
        let meta = header.metadata().clone().unwrap_or_default();
        if meta.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(not("no `guidec-plan` format tag".into()));
        }
        let version = meta.get("version").cloned().unwrap_or_default();
        if version != PLAN_VERSION.to_string() {
            return Err(PlanError::Version {
                path: path.to_string(),
                found: version,
            });
        }
        let tensors = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| corrupt(format!("tensor data unreadable ({e})")))?;
        let json = meta
            .get("plan")
            .ok_or_else(|| corrupt("the plan body is missing".into()))?;
        if meta.get("plan_sha256") != Some(&sha256(json.as_bytes())) {
            return Err(corrupt("the plan body does not match its digest (edited?)".into()));
        }
        let t = tensors
            .tensor("tsum")
            .map_err(|_| corrupt("the TSUM tensor is missing".into()))?;
        if meta.get("tsum_sha256") != Some(&sha256(t.data())) {
            return Err(corrupt("the TSUM does not match its digest (edited?)".into()));
        }
        let mut plan: Plan =
            serde_json::from_str(json).map_err(|e| corrupt(format!("the plan body is invalid ({e})")))?;
        let g = &plan.tsum;
        if g.width == 0 || g.height == 0 || !(g.cell_m.is_finite() && g.cell_m > 0.0) {
            return Err(corrupt(format!(
                "the TSUM grid is {}x{} cells of {} m",
                g.width, g.height, g.cell_m
            )));
        }
        if !(g.u_min.is_finite() && g.u_max.is_finite() && g.u_min <= g.u_max) {
            return Err(corrupt(format!(
                "the TSUM's range {}–{} m is not a range",
                g.u_min, g.u_max
            )));
        }
        let shape = t.shape();
        if t.dtype() != safetensors::Dtype::F32 || shape != [plan.tsum.height as usize, plan.tsum.width as usize] {
            return Err(corrupt(format!(
                "the TSUM has shape {shape:?}, the plan says {}x{}",
                plan.tsum.height, plan.tsum.width
            )));
        }
        plan.tsum.values = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if plan.tsum.values.iter().any(|v| !v.is_finite()) {
            return Err(corrupt("the TSUM holds non-finite values".into()));
        }
        validate::body(&plan).map_err(|why| corrupt(format!("the plan body is inconsistent: {why}")))?;
        Ok(plan)
    }

    pub fn load(path: &Path) -> Result<Plan, PlanError> {
        let bytes = std::fs::read(path).map_err(|e| PlanError::Io {
            path: path.display().to_string(),
            error: e.to_string(),
        })?;
        Plan::from_bytes(&path.display().to_string(), &bytes)
    }

    /// Checks the plan against the map it will run on: refuses a plan whose
    /// map changed since it was compiled (its file or its GeoJSON: what the
    /// legs were planned on and the run simulates). The images are not
    /// checked here: neither the planner nor the run reads them, and a CLIP
    /// TSUM travels in the plan ([`Plan::image_changed`] says when its
    /// image has changed since).
    pub fn check_map(&self, path: &str, map: &Map) -> Result<(), PlanError> {
        let now = sha256(&map.digest_bytes());
        if now != self.hashes.map {
            return Err(PlanError::Stale {
                path: path.to_string(),
                why: format!("map `{}` changed since the plan was compiled", map.name),
            });
        }
        // the TSUM is made on the map's pixel grid, whichever way it is made
        let g = &self.tsum;
        if (g.width, g.height) != map.size_px || g.cell_m != map.resolution {
            return Err(PlanError::Corrupt {
                path: path.to_string(),
                why: format!(
                    "its TSUM is {}x{} cells of {} m, the map `{}` {}x{} px of {} m",
                    g.width, g.height, g.cell_m, map.name, map.size_px.0, map.size_px.1, map.resolution
                ),
            });
        }
        validate::on_map(self, map).map_err(|why| PlanError::Corrupt {
            path: path.to_string(),
            why,
        })?;
        Ok(())
    }
}

/// The open-water point farthest from any obstacle or shore (2 m grid).
pub fn open_water(map: &Map) -> Option<Vec2> {
    let e = map.extent();
    let (nx, ny) = ((e.x / 2.0) as usize, (e.y / 2.0) as usize);
    (0..nx)
        .flat_map(|i| (0..ny).map(move |j| Vec2::new(1.0 + 2.0 * i as f64, 1.0 + 2.0 * j as f64)))
        .map(|p| (map.clearance(p), p))
        .filter(|(c, _)| *c > 0.0)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, p)| p)
}
/// A safetensors file with its JSON header's keys in sorted order, so the
/// same plan is the same bytes on every run: safetensors writes the
/// metadata from a `HashMap`, whose order changes from process to process,
/// which made two compiles of one mission differ (session 35). The header
/// is re-padded with spaces to a multiple of 8 bytes, as safetensors pads
/// it; the tensor data, whose offsets count from the header's end, is
/// untouched.
fn canonical_header(bytes: Vec<u8>) -> Result<Vec<u8>, String> {
    let bad = || "safetensors wrote an unreadable header".to_string();
    let len: [u8; 8] = bytes.get(..8).and_then(|b| b.try_into().ok()).ok_or_else(bad)?;
    let n = usize::try_from(u64::from_le_bytes(len)).map_err(|_| bad())?;
    let header = bytes.get(8..8usize.saturating_add(n)).ok_or_else(bad)?;
    // serde_json's map is a BTreeMap (no `preserve_order`): keys sorted
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|e| e.to_string())?;
    let mut text = serde_json::to_string(&value).map_err(|e| e.to_string())?.into_bytes();
    text.resize(text.len().div_ceil(8) * 8, b' ');
    let data = bytes.get(8 + n..).ok_or_else(bad)?;
    let mut out = Vec::with_capacity(8 + text.len() + data.len());
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(data);
    Ok(out)
}
