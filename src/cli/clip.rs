//! `guidec clip …`: the generated dataset, training from scratch, the
//! quality figures, and selective fine-tuning of any HF-layout CLIP.

use crate::clip::data::{self, N_TRAIN, N_VAL, PHRASES};
use crate::clip::train::{self, TrainParams, TrainReport, Trainer};
use crate::clip::tsum::ClipTsum;
use crate::clip::{self, Clip, ClipError, HfClipConfig, eval, tokenizer};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Subcommand, Debug)]
pub enum ClipCommand {
    /// Write the generated dataset for inspection (images/NNNN.png, labels.jsonl,
    /// dataset.json); `clip train` makes the same data in memory from the seed.
    Dataset {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
        /// How many images (the first 2000 are the training split).
        #[arg(long, default_value_t = N_TRAIN + N_VAL)]
        images: usize,
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
    /// Train a small CLIP from scratch on the generated dataset, fit the TSUM
    /// head, measure it, and write the model folder (HF layout, tsum.json, card.json).
    Train {
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value = "models/clip-lake")]
        out: PathBuf,
        /// Width of both towers and of the joint space.
        #[arg(long, default_value_t = 64)]
        hidden: usize,
        /// Encoder layers per tower.
        #[arg(long, default_value_t = 2)]
        layers: usize,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Selective fine-tuning of an HF-layout CLIP: the embeddings and the first
    /// half of each tower's encoder layers frozen (6 of 12 for ViT-B/32).
    Finetune {
        /// The model folder to start from (config.json, model.safetensors, tokenizer.json).
        #[arg(long)]
        from: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value_t = 10)]
        epochs: usize,
        #[arg(long, default_value_t = 1e-5)]
        lr: f64,
        #[arg(long, default_value_t = 32)]
        batch: usize,
        #[arg(long, default_value_t = 100)]
        steps_per_epoch: usize,
        #[arg(long, default_value_t = N_TRAIN)]
        train_images: usize,
        #[arg(long, default_value_t = N_VAL)]
        val_images: usize,
        /// Skip the TSUM head fit and the quality figures.
        #[arg(long)]
        no_eval: bool,
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
    /// Embed the 625 patches of an overhead image and the phrases with a model
    /// folder and write them as JSON (what bench/clip_hf.py compares against
    /// Hugging Face transformers), with the measured patches/s.
    Embed {
        #[arg(long, default_value = "models/clip-lake")]
        model: PathBuf,
        #[arg(long, default_value = "maps/lake/overhead.png")]
        image: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Timed repetitions of the 625-patch batch.
        #[arg(long, default_value_t = 5)]
        repeat: usize,
    },
    /// Measure a model folder: patch AUROC per phrase and family on validation
    /// images and on unseen lakes, TSUM MAE against reference TSUMs.
    Eval {
        #[arg(long, default_value = "models/clip-lake")]
        model: PathBuf,
        #[command(flatten)]
        eval: EvalArgs,
        /// Dataset seed (default: the card's).
        #[arg(long)]
        seed: Option<u64>,
    },
}

#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    #[arg(long, default_value_t = 128)]
    pub batch: usize,
    #[arg(long, default_value_t = 100)]
    pub steps_per_epoch: usize,
    #[arg(long, default_value_t = 60)]
    pub max_epochs: usize,
    #[arg(long, default_value_t = 5)]
    pub patience: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// AdamW's decoupled weight decay (candle's and PyTorch's default).
    #[arg(long, default_value_t = 0.01)]
    pub weight_decay: f64,
    #[arg(long, default_value_t = 0.1)]
    pub lambda_align: f64,
    /// Stop after this many minutes (0: only early stopping / max epochs).
    #[arg(long, default_value_t = 20.0)]
    pub max_minutes: f64,
    #[arg(long, default_value_t = N_TRAIN)]
    pub train_images: usize,
    #[arg(long, default_value_t = N_VAL)]
    pub val_images: usize,
    #[command(flatten)]
    pub eval: EvalArgs,
}

#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// Validation maps whose generated missions fit the TSUM weights (step iii).
    #[arg(long, default_value_t = 40)]
    pub fit_maps: usize,
    /// Further validation maps on which the TSUM error is measured.
    #[arg(long, default_value_t = 40)]
    pub eval_maps: usize,
    /// Generated missions per map.
    #[arg(long, default_value_t = 3)]
    pub missions_per_map: usize,
    /// Lakes never seen in training for the unseen-map AUROC.
    #[arg(long, default_value_t = 100)]
    pub unseen_images: usize,
    /// AUROC on every N-th patch in each direction (1: all 625 per image).
    #[arg(long, default_value_t = 1)]
    pub auroc_step: usize,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
}

pub fn run(cmd: &ClipCommand) -> ExitCode {
    let r = match cmd {
        ClipCommand::Dataset {
            seed,
            out,
            images,
            threads,
        } => data::write(out, *seed, *images, *threads)
            .map(|_| println!("wrote {images} images to {}", out.display()))
            .map_err(|e| ClipError::Io {
                path: out.display().to_string(),
                error: e.to_string(),
            }),
        ClipCommand::Train {
            seed,
            out,
            hidden,
            layers,
            run,
        } => train_cmd(*seed, out, *hidden, *layers, run),
        ClipCommand::Finetune {
            from,
            out,
            seed,
            epochs,
            lr,
            batch,
            steps_per_epoch,
            train_images,
            val_images,
            no_eval,
            threads,
        } => {
            let p = TrainParams {
                seed: *seed,
                batch: *batch,
                steps_per_epoch: *steps_per_epoch,
                max_epochs: *epochs,
                lr: *lr,
                ..TrainParams::default()
            };
            finetune_cmd(from, out, &p, *train_images, *val_images, *no_eval, *threads)
        }
        ClipCommand::Eval { model, eval, seed } => eval_cmd(model, eval, *seed),
        ClipCommand::Embed {
            model,
            image,
            out,
            repeat,
        } => embed_cmd(model, image, out, *repeat),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn corpus() -> Vec<&'static str> {
    let mut c: Vec<&str> = PHRASES.iter().map(|(t, _)| *t).collect();
    c.extend(data::CORPUS_EXTRA);
    c
}

fn log(line: &str) {
    use std::io::Write;
    println!("{line}");
    let _ = std::io::stdout().flush();
}

fn train_cmd(seed: u64, out: &Path, hidden: usize, layers: usize, run: &RunArgs) -> Result<(), ClipError> {
    if hidden == 0 || !hidden.is_multiple_of(4) || layers == 0 {
        return Err(ClipError::Other(
            "--hidden must be a positive multiple of 4 and --layers positive".into(),
        ));
    }
    let start = std::time::Instant::now();
    log(&format!(
        "generating {} + {} images from seed {seed}",
        run.train_images, run.val_images
    ));
    let (train_set, val_set) = train::dataset(seed, run.train_images, run.val_images, run.eval.threads);
    let rates = data::positive_rates(&train_set);
    log(&format!(
        "dataset ready in {:.0} s; positive rates {rates:.3?}",
        start.elapsed().as_secs_f64()
    ));
    let tok_json = tokenizer::word_level_json(&corpus());
    let (tok, eot) = clip::load_tokenizer("tokenizer.json", &tok_json)?;
    let config = HfClipConfig::tiny(tok.get_vocab_size(true), hidden, layers, data::WINDOW as usize, 8);
    let varmap = clip::init_varmap(&config, seed)?;
    let trainer = Trainer::new(config.clone(), varmap, tok, eot, |_| false)?;
    let p = TrainParams {
        seed,
        batch: run.batch,
        steps_per_epoch: run.steps_per_epoch,
        max_epochs: run.max_epochs,
        patience: run.patience,
        lr: run.lr,
        weight_decay: run.weight_decay,
        lambda_align: run.lambda_align,
        max_minutes: run.max_minutes,
        ..TrainParams::default()
    };
    let report = trainer.fit(&train_set, &val_set, &p, log)?;
    log(&format!(
        "trained {} steps in {:.0} s ({}); best epoch {} val {:.4}",
        report.steps, report.wall_s, report.stopped_by, report.best_epoch, report.best_val_loss
    ));
    clip::save_hf(out, &config, &trainer.varmap, &tok_json)?;
    let card = serde_json::json!({
        "model": "clip-lake",
        "description": "A small CLIP trained from scratch by `guidec clip train` on generated lake overheads (DESIGN §5).",
        "layout": "Hugging Face CLIP (config.json, model.safetensors, tokenizer.json) + tsum.json (the fitted TSUM head)",
        "config": config,
        "parameters": param_count(&config),
        "data": {"seed": seed, "train_images": run.train_images, "validation_images": run.val_images,
                 "window_px": data::WINDOW, "stride_px": data::STRIDE,
                 "phrases": PHRASES.iter().map(|(t, f)| serde_json::json!({"text": t, "family": f})).collect::<Vec<_>>(),
                 "train_positive_rates": rates.to_vec()},
        "training": {"params": p, "report": report, "loss": "L_cont + lambda_align * L_align, zeta = 0.07 (src/clip/train.rs)",
                     "optimizer": "candle-nn AdamW (beta 0.9/0.999, eps 1e-8)", "threads": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)},
        "command": std::env::args().collect::<Vec<_>>().join(" "),
    });
    finish(out, seed, &train_set, &val_set, &run.eval, card, start)
}

fn param_count(c: &HfClipConfig) -> usize {
    c.parameters().iter().map(|(_, s)| s.iter().product::<usize>()).sum()
}

/// Steps (ii) and (iii), the quality figures, `tsum.json` and `card.json`.
fn finish(
    out: &Path,
    seed: u64,
    train_set: &[data::Sample],
    val_set: &[data::Sample],
    e: &EvalArgs,
    mut card: serde_json::Value,
    start: std::time::Instant,
) -> Result<(), ClipError> {
    let (head, env_rmse) = eval::env_head(train_set)?;
    log(&format!(
        "E fitted on {} patches: RMSE {env_rmse:.3} m",
        train_set.len() * data::GRID * data::GRID
    ));
    let clip = Clip::load(out)?;
    let mut ct = ClipTsum::new(clip, head, None)?;
    let metrics = measure(&mut ct, seed, val_set, e, true)?;
    let head_json = serde_json::to_string_pretty(&ct.head).map_err(|e| ClipError::Other(e.to_string()))?;
    write(&out.join("tsum.json"), &(head_json + "\n"))?;
    card["env_fit_rmse_m"] = serde_json::json!(env_rmse);
    card["tsum_head"] = serde_json::to_value(&ct.head).unwrap_or_default();
    card["metrics"] = metrics;
    card["weights_bytes"] = serde_json::json!(
        std::fs::metadata(out.join("model.safetensors"))
            .map(|m| m.len())
            .unwrap_or(0)
    );
    card["model_hash"] = serde_json::json!(ct.hash());
    card["wall_time_s"] = serde_json::json!(start.elapsed().as_secs_f64());
    let text = serde_json::to_string_pretty(&card).map_err(|e| ClipError::Other(e.to_string()))?;
    write(&out.join("card.json"), &(text + "\n"))?;
    log(&format!(
        "wrote {} in {:.0} s",
        out.display(),
        start.elapsed().as_secs_f64()
    ));
    Ok(())
}

fn write(path: &Path, text: &str) -> Result<(), ClipError> {
    std::fs::write(path, text).map_err(|e| ClipError::Io {
        path: path.display().to_string(),
        error: e.to_string(),
    })
}

/// Fits the head's weights when `fit` (else keeps them) and measures.
fn measure(
    ct: &mut ClipTsum,
    seed: u64,
    val_set: &[data::Sample],
    e: &EvalArgs,
    fit: bool,
) -> Result<serde_json::Value, ClipError> {
    let t = std::time::Instant::now();
    let tmp = std::env::temp_dir().join(format!("guidec-clip-cases-{}", std::process::id()));
    let fit_range = N_TRAIN..N_TRAIN + e.fit_maps;
    let eval_range = N_TRAIN + e.fit_maps..N_TRAIN + e.fit_maps + e.eval_maps;
    let fit_cases = eval::cases(seed, fit_range.clone(), e.missions_per_map, &tmp)?;
    let eval_cases = eval::cases(seed, eval_range.clone(), e.missions_per_map, &tmp)?;
    if fit {
        ct.head.weights = eval::fit_weights(ct, &fit_cases)?;
        log(&format!(
            "TSUM weights fitted on {} missions: {:?}",
            fit_cases.len(),
            ct.head.weights
        ));
    }
    let mae_fit = eval::tsum_mae(ct, &fit_cases)?;
    let mae_eval = eval::tsum_mae(ct, &eval_cases)?;
    std::fs::remove_dir_all(&tmp).ok();
    log(&format!(
        "TSUM MAE: {:.3} m on the fitting missions, {:.3} m on held-out validation maps (water only {:.3} m; constant baseline {:.3} m)",
        mae_fit.mae_m, mae_eval.mae_m, mae_eval.mae_water_m, mae_eval.constant_baseline_m
    ));
    let auroc_val = eval::patch_auroc(ct, val_set, e.auroc_step)?;
    print_auroc("validation", &auroc_val);
    let unseen = data::samples(seed ^ 0x0005_EE11_A4E5, 0..e.unseen_images, e.threads);
    let auroc_unseen = eval::patch_auroc(ct, &unseen, e.auroc_step)?;
    print_auroc("unseen lakes", &auroc_unseen);
    Ok(serde_json::json!({
        "tsum_mae_fitting_missions": mae_fit,
        "tsum_mae_heldout_validation_maps": mae_eval,
        "tsum_fit_map_indices": [fit_range.start, fit_range.end],
        "tsum_heldout_map_indices": [eval_range.start, eval_range.end],
        "auroc_validation": auroc_val,
        "auroc_unseen_lakes": auroc_unseen,
        "unseen_lake_seed": seed ^ 0x0005_EE11_A4E5,
        "targets": {"auroc_per_family": 0.9, "tsum_mae_m": 1.5},
        "measure_wall_s": t.elapsed().as_secs_f64(),
    }))
}

fn print_auroc(what: &str, r: &eval::AurocReport) {
    let phrases: Vec<String> = r
        .phrases
        .iter()
        .map(|p| {
            format!(
                "{} {}",
                p.phrase,
                p.auroc.map(|a| format!("{a:.3}")).unwrap_or("n/a".into())
            )
        })
        .collect();
    let fams: Vec<String> = r
        .families
        .iter()
        .map(|f| format!("{} min {:.3} mean {:.3}", f.family, f.min, f.mean))
        .collect();
    log(&format!(
        "AUROC on {} {what} images: {}; {}",
        r.images,
        phrases.join(", "),
        fams.join("; ")
    ));
}

fn finetune_cmd(
    from: &Path,
    out: &Path,
    p: &TrainParams,
    n_train: usize,
    n_val: usize,
    no_eval: bool,
    threads: usize,
) -> Result<(), ClipError> {
    let start = std::time::Instant::now();
    let (config, varmap, tok, eot, tok_json) = train::load_trainable(from)?;
    let frozen = train::frozen_first_half(&config);
    let trainer = Trainer::new(config.clone(), varmap, tok, eot, frozen)?;
    log(&format!(
        "fine-tuning {}: {} variables train, {} frozen",
        from.display(),
        trainer.trainable.len(),
        trainer.varmap.all_vars().len() - trainer.trainable.len()
    ));
    let (train_set, val_set) = train::dataset(p.seed, n_train, n_val, threads);
    let report: TrainReport = trainer.fit(&train_set, &val_set, p, log)?;
    clip::save_hf(out, &config, &trainer.varmap, &tok_json)?;
    let card = serde_json::json!({
        "model": out.file_name().map(|n| n.to_string_lossy().to_string()),
        "fine_tuned_from": from.display().to_string(),
        "config": config,
        "frozen": "embeddings, vision pre-LayerNorm, encoder layers < half of each tower",
        "data": {"seed": p.seed, "train_images": n_train, "validation_images": n_val},
        "training": {"params": p, "report": report},
        "command": std::env::args().collect::<Vec<_>>().join(" "),
    });
    if no_eval {
        let text = serde_json::to_string_pretty(&card).map_err(|e| ClipError::Other(e.to_string()))?;
        return write(&out.join("card.json"), &(text + "\n"));
    }
    let e = EvalArgs {
        fit_maps: 40,
        eval_maps: 40,
        missions_per_map: 3,
        unseen_images: 100,
        auroc_step: 1,
        threads,
    };
    finish(out, p.seed, &train_set, &val_set, &e, card, start)
}

fn eval_cmd(model: &Path, e: &EvalArgs, seed: Option<u64>) -> Result<(), ClipError> {
    let card_path = model.join("card.json");
    let card: serde_json::Value = std::fs::read_to_string(&card_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let seed = seed
        .or_else(|| card["data"]["seed"].as_u64())
        .ok_or_else(|| ClipError::Other(format!("no --seed and no data seed in {}", card_path.display())))?;
    let mut ct = ClipTsum::load(model, None)?;
    let val_set = data::samples(seed, N_TRAIN..N_TRAIN + N_VAL, e.threads);
    let metrics = measure(&mut ct, seed, &val_set, e, false)?;
    println!("{}", serde_json::to_string_pretty(&metrics).unwrap_or_default());
    Ok(())
}

fn embed_cmd(model: &Path, image_path: &Path, out: &Path, repeat: usize) -> Result<(), ClipError> {
    let clip = Clip::load(model)?;
    let img = image::open(image_path)
        .map_err(|e| ClipError::Io {
            path: image_path.display().to_string(),
            error: e.to_string(),
        })?
        .to_rgb8();
    let crops: Vec<_> = clip::patches(&img, data::WINDOW, data::STRIDE)
        .into_iter()
        .map(|(p, _)| p)
        .collect();
    let emb = clip.embed_images(&crops, 256)?;
    let t = std::time::Instant::now();
    for _ in 0..repeat.max(1) {
        std::hint::black_box(clip.embed_images(&crops, 256)?);
    }
    let per_s = (crops.len() * repeat.max(1)) as f64 / t.elapsed().as_secs_f64();
    let texts: Vec<&str> = PHRASES.iter().map(|(t, _)| *t).collect();
    let ids = clip.tokenize(&texts)?.to_vec2::<u32>()?;
    let text_emb = clip.embed_texts(&texts)?;
    let json = serde_json::json!({
        "model": model.display().to_string(),
        "image": image_path.display().to_string(),
        "window_px": data::WINDOW, "stride_px": data::STRIDE,
        "patches_per_s": per_s,
        "threads": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        "patch_embeddings": emb,
        "phrases": texts,
        "phrase_ids": ids,
        "phrase_embeddings": text_emb,
    });
    write(out, &json.to_string())?;
    println!("{} patches/s; wrote {}", per_s.round(), out.display());
    Ok(())
}
