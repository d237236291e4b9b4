//! `guidec map …`: generate procedural lakes and draw maps.

use crate::diagnostic::render::{self as drender, FileReport};
use crate::map::{self, Map, MapError, generate, render};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Subcommand, Debug)]
pub enum MapCommand {
    /// Generate a procedural lake (map.yaml, overhead.png, depth.png).
    Generate {
        /// Seed of the lake (same seed, same lake).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder (default maps/gen-SEED).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Draw a map with its features outlined and labelled.
    Render {
        /// A map name under maps/ or a path to a map folder or map.yaml.
        map: String,
        /// Output PNG.
        #[arg(short, long)]
        output: PathBuf,
        /// Upscaling factor of the labelled image.
        #[arg(long, default_value_t = 3)]
        scale: u32,
        /// Write the unlabelled aerial image instead (what `overhead.png` holds).
        #[arg(long)]
        overhead: bool,
        /// Write a bathymetry image (8-bit, 255 = the deepest metres) modelled
        /// from the shoreline, for a map that has none.
        #[arg(long, conflicts_with = "overhead")]
        depth: bool,
        /// Seed of the aerial texture (with --overhead, or when the map has no image).
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

/// Loads a map by name or path, printing what is wrong (exit 2 or 1).
pub(crate) fn load(name: &str) -> Result<Map, ExitCode> {
    let Some(file) = map::locate(name, None, &map::default_search_path()) else {
        eprintln!("error: no map `{name}` (a folder under maps/ or a path)");
        return Err(ExitCode::from(2));
    };
    match Map::load(&file) {
        Ok(m) => Ok(m),
        Err(MapError::Io { path, error }) => {
            eprintln!("error: cannot read {}: {error}", path.display());
            Err(ExitCode::from(2))
        }
        Err(MapError::Invalid {
            source,
            diagnostics,
            related,
        }) => {
            let report = FileReport {
                path: source.path,
                text: source.text,
                diagnostics,
            };
            for r in std::iter::once(&report).chain(&related) {
                for d in &r.diagnostics {
                    eprintln!("{}", drender::human(r, d, false));
                }
            }
            Err(ExitCode::from(1))
        }
    }
}

pub fn run(cmd: &MapCommand) -> ExitCode {
    match cmd {
        MapCommand::Generate { seed, out } => {
            let m = generate::lake(*seed);
            let dir = out.clone().unwrap_or_else(|| PathBuf::from(format!("maps/gen-{seed}")));
            if let Err(e) = generate::write_folder(&m, &dir, *seed) {
                eprintln!("error: cannot write {}: {e}", dir.display());
                return ExitCode::from(2);
            }
            // Read it back through the loader: what we ship must validate.
            match Map::load(&dir) {
                Ok(m) => {
                    let names: Vec<&str> = m.features.iter().map(|f| f.name.as_str()).collect();
                    println!(
                        "wrote {} ({} features: {})",
                        dir.display(),
                        m.features.len(),
                        names.join(", ")
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: generated map does not validate: {e}");
                    ExitCode::from(1)
                }
            }
        }
        MapCommand::Render {
            map: name,
            output,
            scale,
            overhead,
            depth,
            seed,
        } => {
            let m = match load(name) {
                Ok(m) => m,
                Err(code) => return code,
            };
            if *depth {
                let d = generate::bathymetry(&m, *seed);
                return match generate::depth_image(&d).save(output) {
                    Ok(()) => {
                        println!("wrote {} (max depth {} m)", output.display(), d.max_m);
                        ExitCode::SUCCESS
                    }
                    Err(e) => {
                        eprintln!("error: cannot write {}: {e}", output.display());
                        ExitCode::from(2)
                    }
                };
            }
            let base = if *overhead {
                render::overhead(&m, *seed)
            } else {
                m.image
                    .as_ref()
                    .and_then(|p| image::open(p).ok())
                    .map(|i| i.to_rgb8())
                    .unwrap_or_else(|| render::overhead(&m, *seed))
            };
            let img = if *overhead {
                base
            } else {
                render::labelled(&m, &base, *scale)
            };
            match img.save(output) {
                Ok(()) => {
                    println!("wrote {} ({}x{})", output.display(), img.width(), img.height());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: cannot write {}: {e}", output.display());
                    ExitCode::from(2)
                }
            }
        }
    }
}
