//! `guidec compile`: mission → plan artifact (+ TSUM heatmap).

use crate::diagnostic::render::{self, FileReport};
use crate::mission::{self, CheckOptions, MapCache};
use crate::plan::{Plan, TsumBy, TsumSource};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct CompileArgs {
    /// The mission file (.yaml or .mission).
    pub mission: PathBuf,
    /// Output plan (default: MISSION-NAME.guide in the current folder).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Map to use when the mission names none.
    #[arg(long)]
    pub map: Option<String>,
    /// How to make the TSUM. `reference` derives it from the resolved geometry;
    /// `clip` from the CLIP given by `--clip` over the map's overhead image.
    #[arg(long, value_enum, default_value = "reference")]
    pub tsum: TsumSource,
    /// The CLIP model folder (HF layout plus `tsum.json`) for `--tsum clip`.
    #[arg(long, default_value = "models/clip-lake")]
    pub clip: PathBuf,
    /// Patch-embedding cache folder (default: $GUIDEC_CACHE/clip, else
    /// $XDG_CACHE_HOME/guidec/clip, else ~/.cache/guidec/clip).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    /// Do not read or write the patch-embedding cache.
    #[arg(long)]
    pub no_cache: bool,
}

pub fn run(args: &CompileArgs) -> ExitCode {
    let opts = CheckOptions {
        map_override: args.map.clone(),
        ..CheckOptions::default()
    };
    let mut maps = MapCache::default();
    let checked = match mission::check_file(&args.mission, &opts, &mut maps) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: cannot read {}: {e}", args.mission.display());
            return ExitCode::from(2);
        }
    };
    let print = |r: &FileReport| {
        for d in &r.diagnostics {
            eprintln!("{}", render::human(r, d, false));
        }
    };
    print(&checked.report);
    checked.related.iter().for_each(print);
    let (Some(m), Some(map)) = (checked.mission, checked.map) else {
        return ExitCode::from(1);
    };
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("{}.guide", m.name)));
    let image = match map.image.as_ref().map(|p| (p, image::open(p))) {
        Some((_, Ok(i))) => Some(i.to_rgb8()),
        Some((p, Err(e))) if args.tsum == TsumSource::Clip => {
            eprintln!("error: cannot read the overhead image {}: {e}", p.display());
            return ExitCode::from(2);
        }
        _ => None,
    };
    let plan = match args.tsum {
        TsumSource::Reference => Plan::compile_by(m, &map, TsumBy::Reference),
        TsumSource::Clip => {
            let Some(img) = image.as_ref() else {
                eprintln!("error: map `{}` has no overhead image for the CLIP TSUM", map.name);
                return ExitCode::from(2);
            };
            let cache = if args.no_cache {
                None
            } else {
                args.cache.clone().or_else(crate::clip::tsum::default_cache_dir)
            };
            let clip = match crate::clip::tsum::ClipTsum::load(&args.clip, cache) {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            Plan::compile_by(m, &map, TsumBy::Clip(&clip, img))
        }
    };
    let plan = match plan {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = plan.save(&out) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let heat = out.with_extension("tsum.png");
    let base = image.unwrap_or_else(|| crate::map::render::overhead(&map, 0));
    if let Err(e) = crate::tsum::heatmap(&plan.tsum, &base).save(&heat) {
        eprintln!("error: cannot write {}: {e}", heat.display());
        return ExitCode::from(2);
    }
    let (lo, mean, hi) = plan.tsum.stats();
    println!(
        "wrote {} ({} legs, TSUM {}x{} from {:?}: {lo:.1}–{hi:.1} m, mean {mean:.1} m) and {}",
        out.display(),
        plan.legs.len(),
        plan.tsum.width,
        plan.tsum.height,
        plan.tsum_source,
        heat.display()
    );
    ExitCode::SUCCESS
}
