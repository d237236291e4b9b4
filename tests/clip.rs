//! The shipped CLIP (`models/clip-lake`): every paper mission compiles with
//! the CLIP TSUM, the plan carries the model hash and round-trips, the
//! embedding cache gives the same TSUM, and the CLI refuses bad model
//! folders with a message.

use guidec::clip::tsum::ClipTsum;
use guidec::mission::{self, CheckOptions, MapCache};
use guidec::plan::{Plan, TsumBy, TsumSource};
use std::path::Path;
use std::process::Command;

const MODEL: &str = "models/clip-lake";

/// `guidec ARGS`: the exit code and stderr.
fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_guidec")).args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn compile(clip: &ClipTsum, f: &Path) -> (Plan, Plan) {
    let mut maps = MapCache::default();
    let c = mission::check_file(f, &CheckOptions::default(), &mut maps).unwrap();
    let (m, map) = (c.mission.unwrap(), c.map.unwrap());
    let img = image::open(map.image.as_ref().unwrap()).unwrap().to_rgb8();
    let by_clip = Plan::compile_by(m.clone(), &map, TsumBy::Clip(clip, &img)).unwrap();
    let reference = Plan::compile(m, &map, TsumSource::Reference);
    (by_clip, reference)
}

#[test]
fn paper_missions_compile_with_the_shipped_clip() {
    let clip = ClipTsum::load(Path::new(MODEL), None).unwrap();
    let mut maes = Vec::new();
    for f in mission::collect_files(Path::new("missions/paper")).unwrap() {
        let (plan, reference) = compile(&clip, &f);
        assert_eq!(plan.tsum_source, TsumSource::Clip);
        assert_eq!(plan.hashes.clip.as_deref(), Some(clip.hash().as_str()));
        assert_eq!(reference.hashes.clip, None);
        assert_eq!((plan.tsum.width, plan.tsum.height), (224, 224));
        let (lo, _, hi) = plan.tsum.stats();
        assert!(lo >= 1.0 && hi <= 15.0, "{}: {lo}..{hi}", f.display());
        assert!(hi - lo > 3.0, "{}: a flat TSUM {lo}..{hi}", f.display());
        let back = Plan::from_bytes("p.guide", &plan.to_bytes().unwrap()).unwrap();
        assert!(back == plan, "{} does not round-trip", f.display());
        maes.push(plan.tsum.mean_abs_error(&reference.tsum).unwrap());
    }
    let mean = maes.iter().sum::<f64>() / maes.len() as f64;
    // the paper missions are on the hand-made lake, not a generated one
    assert!(
        mean < 3.0,
        "mean MAE vs the reference over the paper missions: {mean:.2} m ({maes:.2?})"
    );
}

/// A CLIP TSUM is made from the overhead image: the plan records the
/// image's pixels (a reference TSUM, which never reads the image, records
/// none). A plan whose image changed since still runs on its map, since
/// it carries its TSUM, but says so: `image_changed` names the file, and
/// `guidec run` warns; an image that cannot be read is said too.
#[test]
fn a_clip_plan_records_its_overhead_image_and_says_when_it_changed() {
    let dir = std::env::temp_dir().join(format!("guidec-clip-image-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir("maps/lake").unwrap().flatten() {
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    let mission = dir.join("m.yaml");
    // no `map:`, so `--map` picks the copy
    std::fs::write(&mission, "mission: ring\ntask: Go around the left fountain.\n").unwrap();
    let plan_file = dir.join("p.guide");
    let (code, err) = run(&[
        "compile",
        mission.to_str().unwrap(),
        "--map",
        dir.to_str().unwrap(),
        "--tsum",
        "clip",
        "--no-cache",
        "-o",
        plan_file.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let plan = Plan::load(&plan_file).unwrap();
    let mut img = image::open(dir.join("overhead.png")).unwrap().to_rgb8();
    assert_eq!(plan.hashes.image, Some(guidec::plan::image_digest(&img)));
    let map = guidec::map::Map::load(&dir).unwrap();
    plan.check_map("p.guide", &map).unwrap();
    assert_eq!(plan.image_changed(&map), None);
    let reference = Plan::compile(plan.mission.clone(), &map, TsumSource::Reference);
    assert_eq!(reference.hashes.image, None);
    // One pixel of the photo changes: the plan still runs, and says so.
    img.get_pixel_mut(10, 10).0 = [255, 0, 255];
    img.save(dir.join("overhead.png")).unwrap();
    let after = guidec::map::Map::load(&dir).unwrap();
    plan.check_map("p.guide", &after).unwrap();
    let why = plan.image_changed(&after).expect("the image changed");
    assert!(why.contains("overhead.png changed since its CLIP TSUM"), "{why}");
    assert_eq!(reference.image_changed(&after), None);
    let out = dir.join("run");
    let (code, err) = run(&[
        "run",
        plan_file.to_str().unwrap(),
        "--quiet",
        "--max-time",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(code == 0 || code == 1, "{err}");
    assert!(
        err.contains("warning: ") && err.contains("changed since its CLIP TSUM"),
        "{err}"
    );
    assert!(out.join("log.jsonl").is_file());
    // an unreadable image is said, not taken for the same
    std::fs::write(dir.join("overhead.png"), b"not a png").unwrap();
    let why = plan.image_changed(&after).expect("unreadable");
    assert!(why.contains("cannot be read"), "{why}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_embedding_cache_gives_the_same_tsum() {
    let cache = std::env::temp_dir().join(format!("guidec-clip-cache-{}", std::process::id()));
    std::fs::remove_dir_all(&cache).ok();
    let clip = ClipTsum::load(Path::new(MODEL), Some(cache.clone())).unwrap();
    let f = Path::new("missions/paper/fig3-fountains.yaml");
    let (cold, _) = compile(&clip, f);
    let files: Vec<_> = walk(&cache);
    assert_eq!(files.len(), 1, "{files:?}");
    let (warm, _) = compile(&clip, f);
    assert_eq!(cold, warm);
    // a damaged cache entry is recomputed, not trusted
    std::fs::write(&files[0], b"junk").unwrap();
    let (again, _) = compile(&clip, f);
    assert_eq!(cold, again);
    std::fs::remove_dir_all(&cache).ok();
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn compile_refuses_a_missing_or_broken_model_folder() {
    let tmp = std::env::temp_dir().join(format!("guidec-clip-cli-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let out = tmp.join("p.guide");
    let (code, err) = run(&[
        "compile",
        "missions/paper/fig3-fountains.yaml",
        "--tsum",
        "clip",
        "--clip",
        "no/such/model",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("cannot read") && err.contains("config.json"), "{err}");
    // a model folder without its fitted head
    let broken = tmp.join("model");
    std::fs::create_dir_all(&broken).unwrap();
    for f in ["config.json", "model.safetensors", "tokenizer.json"] {
        std::fs::copy(Path::new(MODEL).join(f), broken.join(f)).unwrap();
    }
    let (code, err) = run(&[
        "compile",
        "missions/paper/fig3-fountains.yaml",
        "--tsum",
        "clip",
        "--clip",
        broken.to_str().unwrap(),
        "--no-cache",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("tsum.json"), "{err}");
    // and the shipped one works from the command line
    let (code, err) = run(&[
        "compile",
        "missions/paper/fig3-fountains.yaml",
        "--tsum",
        "clip",
        "--no-cache",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let plan = Plan::load(&out).unwrap();
    assert_eq!(plan.tsum_source, TsumSource::Clip);
    assert!(plan.hashes.clip.is_some());
    std::fs::remove_dir_all(&tmp).ok();
}
