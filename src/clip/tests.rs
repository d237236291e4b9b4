//! The random-weight HF-layout fixture, determinism, training and
//! selective fine-tuning on tiny models.

use super::train::{TrainParams, Trainer, frozen_first_half};
use super::*;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("guidec-clip-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn corpus_json() -> String {
    let mut corpus: Vec<&str> = data::PHRASES.iter().map(|(t, _)| *t).collect();
    corpus.extend(data::CORPUS_EXTRA);
    tokenizer::word_level_json(&corpus)
}

/// A random-weight CLIP in HF layout (config.json + model.safetensors +
/// tokenizer.json), 2 layers per tower, 32 px input.
fn fixture(dir: &Path, seed: u64) -> HfClipConfig {
    let tok = corpus_json();
    let (t, _) = load_tokenizer("t", &tok).unwrap();
    let config = HfClipConfig::tiny(t.get_vocab_size(true), 32, 2, 32, 8);
    let vm = init_varmap(&config, seed).unwrap();
    save_hf(dir, &config, &vm, &tok).unwrap();
    config
}

#[test]
fn a_random_weight_hf_fixture_loads_and_embeds_deterministically() {
    let dir = tmp("fixture");
    let config = fixture(&dir, 1);
    for f in ["config.json", "model.safetensors", "tokenizer.json"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let a = Clip::load(&dir).unwrap();
    let b = Clip::load(&dir).unwrap();
    assert_eq!(a.config, config);
    assert_eq!(a.hash, b.hash);
    let s = data::samples(5, 0..1, 1).remove(0);
    let imgs: Vec<RgbImage> = (0..5).map(|k| data::patch(&s, k * 100, 0)).collect();
    let e1 = a.embed_images(&imgs, 2).unwrap();
    let e2 = b.embed_images(&imgs, 5).unwrap();
    assert_eq!(e1.len(), 5);
    assert_eq!(e1[0].len(), config.projection_dim);
    for (x, y) in e1.iter().zip(&e2) {
        for (p, q) in x.iter().zip(y) {
            assert!((p - q).abs() < 1e-5, "batching changed an embedding: {p} vs {q}");
        }
        let n: f32 = x.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-4, "norm {n}");
    }
    assert_ne!(e1[0], e1[1], "different patches, different embeddings");
    let t1 = a.embed_texts(&["circle the fountain", "go to the dock"]).unwrap();
    let t2 = b.embed_texts(&["circle the fountain", "go to the dock"]).unwrap();
    assert_eq!(t1, t2);
    assert_eq!(t1.len(), 2);
    assert_ne!(t1[0], t1[1]);
    // text padding does not change an embedding (causal mask, EOT pooling)
    let alone = a.embed_texts(&["circle the fountain"]).unwrap();
    for (p, q) in alone[0].iter().zip(&t1[0]) {
        assert!((p - q).abs() < 1e-5);
    }
    // a different seed is a different model
    let dir2 = tmp("fixture2");
    fixture(&dir2, 2);
    let c = Clip::load(&dir2).unwrap();
    assert_ne!(c.hash, a.hash);
    assert_ne!(c.embed_images(&imgs[..1], 1).unwrap()[0], e1[0]);
    std::fs::remove_dir_all(&dir).ok();
    std::fs::remove_dir_all(&dir2).ok();
}

#[test]
fn bad_model_folders_are_refused_with_a_reason() {
    let dir = tmp("bad");
    fixture(&dir, 3);
    let err = |d: &Path| Clip::load(d).err().map(|e| e.to_string()).unwrap_or_default();
    // missing folder
    assert!(err(&dir.join("nope")).contains("cannot read"));
    // bad config
    let cfg = std::fs::read_to_string(dir.join("config.json")).unwrap();
    std::fs::write(dir.join("config.json"), "{ nope").unwrap();
    assert!(err(&dir).contains("not a CLIP config"), "{}", err(&dir));
    std::fs::write(dir.join("config.json"), cfg.replace("quick_gelu", "gelu")).unwrap();
    assert!(err(&dir).contains("quick_gelu"), "{}", err(&dir));
    // a config that does not match the weights
    std::fs::write(
        dir.join("config.json"),
        cfg.replace("\"intermediate_size\": 64", "\"intermediate_size\": 65"),
    )
    .unwrap();
    let e = err(&dir);
    assert!(e.contains("shape") && e.contains("fc1"), "{e}");
    std::fs::write(dir.join("config.json"), &cfg).unwrap();
    // truncated weights
    let w = std::fs::read(dir.join("model.safetensors")).unwrap();
    std::fs::write(dir.join("model.safetensors"), &w[..w.len() / 2]).unwrap();
    assert!(err(&dir).contains("bad weights"), "{}", err(&dir));
    std::fs::write(dir.join("model.safetensors"), &w).unwrap();
    // a tokenizer that is not one
    std::fs::write(dir.join("tokenizer.json"), "[]").unwrap();
    assert!(err(&dir).contains("bad tokenizer"), "{}", err(&dir));
    std::fs::remove_dir_all(&dir).ok();
}

fn tiny_trainer(seed: u64, frozen: bool) -> (Trainer, Path2) {
    let dir = tmp(&format!("trainer-{seed}-{frozen}"));
    fixture(&dir, seed);
    let (config, vm, tok, eot, _) = train::load_trainable(&dir).unwrap();
    let f = frozen_first_half(&config);
    let t = Trainer::new(config, vm, tok, eot, move |n| frozen && f(n)).unwrap();
    (t, Path2(dir))
}

struct Path2(PathBuf);
impl Drop for Path2 {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

/// (Its speed is a benchmark's business, not a test's: a wall-clock bound
/// here failed on a loaded machine, session 20.)
#[test]
fn a_tiny_model_trained_from_scratch_reduces_the_loss() {
    let (train, val) = train::dataset(11, 3, 1, 2);
    let (t, _d) = tiny_trainer(4, false);
    assert!(t.trainable.iter().any(|n| n == "logit_scale"));
    assert!(
        t.trainable
            .iter()
            .any(|n| n == "vision_model.embeddings.class_embedding")
    );
    let p = TrainParams {
        batch: 48,
        steps_per_epoch: 12,
        max_epochs: 3,
        patience: 5,
        lr: 3e-3,
        val_patches_per_image: 48,
        ..TrainParams::default()
    };
    let before_scale = t.snapshot().unwrap()["logit_scale"].to_scalar::<f32>().unwrap();
    let r = t.fit(&train, &val, &p, |_| {}).unwrap();
    assert_eq!(r.steps, 36);
    assert!(
        r.best_val_loss < 0.9 * r.first_val_loss,
        "validation loss {} → {}: {:?}",
        r.first_val_loss,
        r.best_val_loss,
        r.val_losses
    );
    assert!(r.train_losses.last().unwrap() < &r.train_losses[0] || r.best_epoch > 0);
    // logit_scale is a real variable: training moved it
    let after_scale = t.snapshot().unwrap()["logit_scale"].to_scalar::<f32>().unwrap();
    assert_ne!(before_scale, after_scale);
}

#[test]
fn selective_fine_tuning_freezes_the_first_half_of_each_tower() {
    let (train, val) = train::dataset(12, 2, 1, 2);
    let (t, _d) = tiny_trainer(5, true);
    assert!(
        t.trainable
            .iter()
            .any(|n| n.starts_with("vision_model.encoder.layers.1."))
    );
    assert!(
        t.trainable
            .iter()
            .any(|n| n.starts_with("text_model.encoder.layers.1."))
    );
    assert!(
        !t.trainable
            .iter()
            .any(|n| n.contains("encoder.layers.0.") || n.contains(".embeddings."))
    );
    let before = t.snapshot().unwrap();
    let p = TrainParams {
        batch: 16,
        steps_per_epoch: 2,
        max_epochs: 1,
        lr: 1e-2,
        val_patches_per_image: 16,
        // keep the trained weights even if validation did not improve
        patience: 1,
        ..TrainParams::default()
    };
    // fit() restores the best epoch; run the steps directly to see them move
    let mut opt = candle_nn::AdamW::new(
        t.trainable
            .iter()
            .map(|n| t.varmap.data().lock().unwrap()[n].clone())
            .collect(),
        candle_nn::ParamsAdamW {
            lr: p.lr,
            ..Default::default()
        },
    )
    .unwrap();
    use candle_nn::Optimizer;
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    for step in 0..2 {
        let picks: Vec<_> = (0..16)
            .map(|k| (0usize, (k * 37 + step) % 625, (k % 8) as u8))
            .collect();
        let (px, labels) = train::batch(&t.clip, &train, &picks).unwrap();
        let l = t.loss(&px, &labels, p.lambda_align, &mut rng).unwrap();
        opt.backward_step(&l.total).unwrap();
    }
    let after = t.snapshot().unwrap();
    let frozen = frozen_first_half(&t.config);
    let mut changed = 0;
    for (name, b) in &before {
        let a = &after[name];
        let diff = (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        if frozen(name) {
            assert_eq!(diff, 0.0, "{name} is frozen but moved");
        } else if diff > 0.0 {
            changed += 1;
        }
    }
    // every trained variable gets a gradient (LayerNorms and the text tower
    // included: see diff.rs)
    assert_eq!(changed, t.trainable.len(), "{changed} of {} moved", t.trainable.len());
    // and the whole fit path runs on the frozen model
    let r = t.fit(&train, &val, &p, |_| {}).unwrap();
    assert_eq!(r.frozen_variables + r.trained_variables, before.len());
    assert!(r.frozen_variables > 0);
}

#[test]
fn the_differentiable_forward_equals_candle_transformers_clip() {
    let (t, _d) = tiny_trainer(6, false);
    let s = data::samples(8, 0..1, 1).remove(0);
    let imgs: Vec<RgbImage> = (0..4).map(|k| data::patch(&s, k * 150 + 7, 0)).collect();
    let px = t.clip.preprocess(&imgs).unwrap();
    let a = l2_normalize(&t.diff.image_features(&px).unwrap()).unwrap();
    let b = t.clip.image_features(&px).unwrap();
    let d = (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(d < 1e-5, "image embeddings differ by {d}");
    let a = l2_normalize(&t.diff.text_features(&t.phrase_ids).unwrap()).unwrap();
    let b = t.clip.text_features(&t.phrase_ids).unwrap();
    let d = (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(d < 1e-5, "text embeddings differ by {d}");
}
