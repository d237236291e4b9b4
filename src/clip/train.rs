//! Training (paper §IV-A, "CLIP Fine-tuning"): L_CLIP = L_cont +
//! λ_align · L_align over batches of annotated patches and the predefined
//! phrases, with AdamW and early stopping on the validation loss.
//!
//! - L_cont = mean over the phrases i with a positive patch in the batch of
//!   −log(exp(sim(t_i, l_i⁺)/τ) / Σ_j exp(sim(t_i, l_j)/τ)), l_i⁺ one
//!   positive patch of phrase i drawn at random, τ = 1/exp(logit_scale)
//!   (CLIP's learnt temperature, its scale capped at 100 as in CLIP).
//! - L_align = Σ_j ‖y_j − σ(sim(t, l_j)/ζ)‖² with ζ = 0.07: summed over the
//!   batch's patches j, averaged over the phrases t.
//! - AdamW with decoupled weight decay on every trained variable (candle's
//!   default 0.01, also PyTorch's); no learning-rate schedule.
//! - An epoch is `steps_per_epoch` batches of patches drawn at random (with
//!   a random rotation/flip each) from the training images; after each, the
//!   loss on a fixed set of validation patches decides early stopping
//!   (patience in epochs); the best epoch's weights are kept.

use super::data::{self, N_PHRASES, PHRASES, Sample};
use super::{Clip, ClipError, HfClipConfig};
use candle_core::{DType, Device, Tensor};
use candle_nn::{Optimizer, ParamsAdamW, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;

/// ζ of the alignment loss.
pub const ZETA: f64 = 0.07;

/// Hyper-parameters of a training run.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct TrainParams {
    pub seed: u64,
    pub batch: usize,
    pub steps_per_epoch: usize,
    pub max_epochs: usize,
    pub patience: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub lambda_align: f64,
    /// Stop after this many minutes even without early stopping (0: none).
    pub max_minutes: f64,
    /// Validation patches per validation image.
    pub val_patches_per_image: usize,
}

impl Default for TrainParams {
    fn default() -> Self {
        TrainParams {
            seed: 0,
            batch: 128,
            steps_per_epoch: 100,
            max_epochs: 60,
            patience: 5,
            lr: 1e-3,
            weight_decay: 0.01,
            lambda_align: 0.1,
            max_minutes: 0.0,
            val_patches_per_image: 4,
        }
    }
}

/// What happened in a run.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct TrainReport {
    pub steps: usize,
    pub epochs: usize,
    pub best_epoch: usize,
    pub best_val_loss: f64,
    pub first_val_loss: f64,
    pub val_losses: Vec<f64>,
    pub train_losses: Vec<f64>,
    pub wall_s: f64,
    pub stopped_by: String,
    pub trained_variables: usize,
    pub frozen_variables: usize,
}

/// The loss terms of one batch.
pub struct Loss {
    pub total: Tensor,
    pub cont: f64,
    pub align: f64,
}

/// L_CLIP of image features `img` [B, d] and text features `txt` [P, d]
/// (both unit rows) against labels [B][P].
pub fn clip_loss(
    img: &Tensor,
    txt: &Tensor,
    logit_scale: &Tensor,
    labels: &[[u8; N_PHRASES]],
    lambda_align: f64,
    rng: &mut impl Rng,
) -> Result<Loss, ClipError> {
    let b = labels.len();
    let p = txt.dim(0)?;
    let sim = txt.matmul(&img.t()?)?; // [P, B]
    let scale = logit_scale.exp()?.clamp(0.0f32, 100.0f32)?;
    let logits = sim.broadcast_mul(&scale)?;
    let logsm = candle_nn::ops::log_softmax(&logits, 1)?;
    let mut mask = vec![0f32; p * b];
    let mut n_pos = 0usize;
    for i in 0..p {
        let pos: Vec<usize> = (0..b)
            .filter(|&j| labels[j].get(i).copied().unwrap_or(0) == 1)
            .collect();
        if !pos.is_empty() {
            let j = pos[rng.random_range(0..pos.len())];
            mask[i * b + j] = 1.0;
            n_pos += 1;
        }
    }
    let mask = Tensor::from_vec(mask, (p, b), &Device::Cpu)?;
    let cont = if n_pos > 0 {
        ((logsm * mask)?.sum_all()? * (-1.0 / n_pos as f64))?
    } else {
        Tensor::new(0f32, &Device::Cpu)?
    };
    let y: Vec<f32> = (0..p)
        .flat_map(|i| labels.iter().map(move |l| l.get(i).copied().unwrap_or(0) as f32))
        .collect();
    let y = Tensor::from_vec(y, (p, b), &Device::Cpu)?;
    let sig = candle_nn::ops::sigmoid(&(sim / ZETA)?)?;
    let align = ((y - sig)?.sqr()?.sum_all()? / p as f64)?;
    let total = (&cont + (&align * lambda_align)?)?;
    Ok(Loss {
        cont: cont.to_scalar::<f32>()? as f64,
        align: align.to_scalar::<f32>()? as f64,
        total,
    })
}

/// A batch: patches (image, patch index, augmentation) → pixels and labels.
pub fn batch(
    clip: &Clip,
    samples: &[Sample],
    picks: &[(usize, usize, u8)],
) -> Result<(Tensor, Vec<[u8; N_PHRASES]>), ClipError> {
    let imgs: Vec<_> = picks.iter().map(|&(s, k, a)| data::patch(&samples[s], k, a)).collect();
    let labels = picks.iter().map(|&(s, k, _)| samples[s].labels[k]).collect();
    Ok((clip.preprocess(&imgs)?, labels))
}

/// A model being trained: its variables, which of them train, and the
/// tokenized phrases.
pub struct Trainer {
    pub config: HfClipConfig,
    pub varmap: VarMap,
    pub clip: Clip,
    pub trainable: Vec<String>,
    pub phrase_ids: Tensor,
    /// The differentiable forward over the same variables (see `diff.rs`).
    pub diff: super::diff::DiffClip,
}

impl Trainer {
    /// Wraps live variables; `frozen` decides which names do not train.
    pub fn new(
        config: HfClipConfig,
        varmap: VarMap,
        tokenizer: tokenizers::Tokenizer,
        eot_id: u32,
        frozen: impl Fn(&str) -> bool,
    ) -> Result<Trainer, ClipError> {
        let clip = Clip::from_varmap(&config, &varmap, tokenizer, eot_id)?;
        let texts: Vec<&str> = PHRASES.iter().map(|(t, _)| *t).collect();
        let phrase_ids = clip.tokenize(&texts)?;
        let mut trainable: Vec<String> = varmap
            .data()
            .lock()
            .map_err(|_| ClipError::Other("poisoned VarMap".into()))?
            .keys()
            .filter(|n| !frozen(n))
            .cloned()
            .collect();
        trainable.sort();
        let diff = super::diff::DiffClip::new(&config, &varmap)?;
        Ok(Trainer {
            diff,
            config,
            varmap,
            clip,
            trainable,
            phrase_ids,
        })
    }

    fn logit_scale(&self) -> Result<Tensor, ClipError> {
        let data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| ClipError::Other("poisoned VarMap".into()))?;
        match data.get("logit_scale") {
            Some(v) => Ok(v.as_tensor().clone()),
            None => Ok(Tensor::new(self.config.logit_scale_init_value, &Device::Cpu)?),
        }
    }

    /// L_CLIP of a batch.
    pub fn loss(
        &self,
        pixels: &Tensor,
        labels: &[[u8; N_PHRASES]],
        lambda: f64,
        rng: &mut impl Rng,
    ) -> Result<Loss, ClipError> {
        let img = super::l2_normalize(&self.diff.image_features(pixels)?)?;
        let txt = super::l2_normalize(&self.diff.text_features(&self.phrase_ids)?)?;
        clip_loss(&img, &txt, &self.logit_scale()?, labels, lambda, rng)
    }

    /// Copies of every variable (the best epoch's weights).
    pub fn snapshot(&self) -> Result<HashMap<String, Tensor>, ClipError> {
        let data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| ClipError::Other("poisoned VarMap".into()))?;
        let mut out = HashMap::new();
        for (k, v) in data.iter() {
            out.insert(k.clone(), v.as_tensor().copy()?);
        }
        Ok(out)
    }

    pub fn restore(&self, snap: &HashMap<String, Tensor>) -> Result<(), ClipError> {
        let data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| ClipError::Other("poisoned VarMap".into()))?;
        for (k, v) in data.iter() {
            if let Some(t) = snap.get(k) {
                v.set(t)?;
            }
        }
        Ok(())
    }

    /// Mean L_CLIP over fixed validation patches (batches of `batch`; the
    /// positives of L_cont drawn from a fixed seed).
    pub fn val_loss(&self, val: &[Sample], picks: &[(usize, usize, u8)], p: &TrainParams) -> Result<f64, ClipError> {
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed ^ 0x7A1);
        let mut sum = 0.0;
        let mut n = 0usize;
        for chunk in picks.chunks(p.batch.max(2)) {
            let (px, labels) = batch(&self.clip, val, chunk)?;
            let l = self.loss(&px, &labels, p.lambda_align, &mut rng)?;
            sum += l.total.to_scalar::<f32>()? as f64;
            n += 1;
        }
        Ok(sum / n.max(1) as f64)
    }

    /// Trains on `train`, early-stopping on `val`; `log` gets one line per
    /// epoch. Keeps the best epoch's weights.
    pub fn fit(
        &self,
        train: &[Sample],
        val: &[Sample],
        p: &TrainParams,
        mut log: impl FnMut(&str),
    ) -> Result<TrainReport, ClipError> {
        if train.is_empty() || val.is_empty() {
            return Err(ClipError::Other("training needs training and validation images".into()));
        }
        let start = std::time::Instant::now();
        let vars: Vec<candle_core::Var> = {
            let data = self
                .varmap
                .data()
                .lock()
                .map_err(|_| ClipError::Other("poisoned VarMap".into()))?;
            self.trainable.iter().filter_map(|n| data.get(n).cloned()).collect()
        };
        let total_vars = self.varmap.all_vars().len();
        let mut opt = candle_nn::AdamW::new(
            vars,
            ParamsAdamW {
                lr: p.lr,
                weight_decay: p.weight_decay,
                ..ParamsAdamW::default()
            },
        )?;
        let n_patches = data::GRID * data::GRID;
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed ^ 0x7EA1);
        let mut vrng = ChaCha8Rng::seed_from_u64(p.seed ^ 0x7A11);
        let val_picks: Vec<(usize, usize, u8)> = (0..val.len())
            .flat_map(|s| {
                (0..p.val_patches_per_image)
                    .map(|_| (s, vrng.random_range(0..n_patches), 0u8))
                    .collect::<Vec<_>>()
            })
            .collect();
        let mut report = TrainReport {
            trained_variables: self.trainable.len(),
            frozen_variables: total_vars - self.trainable.len(),
            ..TrainReport::default()
        };
        let first = self.val_loss(val, &val_picks, p)?;
        report.first_val_loss = first;
        report.best_val_loss = first;
        log(&format!("epoch 0: val {first:.4}"));
        let mut best = self.snapshot()?;
        let mut bad = 0usize;
        report.stopped_by = "max_epochs".into();
        for epoch in 1..=p.max_epochs {
            let mut tl = 0.0;
            let (mut tc, mut ta) = (0.0, 0.0);
            for _ in 0..p.steps_per_epoch {
                let picks: Vec<(usize, usize, u8)> = (0..p.batch)
                    .map(|_| {
                        (
                            rng.random_range(0..train.len()),
                            rng.random_range(0..n_patches),
                            rng.random_range(0..8u8),
                        )
                    })
                    .collect();
                let (px, labels) = batch(&self.clip, train, &picks)?;
                let l = self.loss(&px, &labels, p.lambda_align, &mut rng)?;
                opt.backward_step(&l.total)?;
                tl += l.total.to_scalar::<f32>()? as f64;
                tc += l.cont;
                ta += l.align;
                report.steps += 1;
            }
            let n = p.steps_per_epoch.max(1) as f64;
            let v = self.val_loss(val, &val_picks, p)?;
            report.epochs = epoch;
            report.train_losses.push(tl / n);
            report.val_losses.push(v);
            log(&format!(
                "epoch {epoch}: train {:.4} (cont {:.4}, align {:.4}) val {v:.4} [{:.0} s]",
                tl / n,
                tc / n,
                ta / n,
                start.elapsed().as_secs_f64()
            ));
            if v < report.best_val_loss {
                report.best_val_loss = v;
                report.best_epoch = epoch;
                best = self.snapshot()?;
                bad = 0;
            } else {
                bad += 1;
                if bad >= p.patience {
                    report.stopped_by = format!("early stopping (patience {})", p.patience);
                    break;
                }
            }
            if p.max_minutes > 0.0 && start.elapsed().as_secs_f64() > p.max_minutes * 60.0 {
                report.stopped_by = format!("time budget ({} min)", p.max_minutes);
                break;
            }
        }
        self.restore(&best)?;
        report.wall_s = start.elapsed().as_secs_f64();
        Ok(report)
    }
}

/// Whether a parameter is in the frozen part for selective fine-tuning:
/// the embeddings (and the vision tower's pre-LayerNorm, which sits under
/// its first layer) and the first half of each tower's encoder layers.
pub fn frozen_first_half(config: &HfClipConfig) -> impl Fn(&str) -> bool + use<> {
    let text_half = config.text_config.num_hidden_layers / 2;
    let vision_half = config.vision_config.num_hidden_layers / 2;
    move |name: &str| {
        if name.contains(".embeddings.") || name.starts_with("vision_model.pre_layrnorm") {
            return true;
        }
        for (tower, half) in [("text_model", text_half), ("vision_model", vision_half)] {
            if let Some(rest) = name.strip_prefix(&format!("{tower}.encoder.layers."))
                && let Some(idx) = rest.split('.').next().and_then(|s| s.parse::<usize>().ok())
            {
                return idx < half;
            }
        }
        false
    }
}

/// The training/validation split of a dataset seed, generated in memory.
pub fn dataset(seed: u64, n_train: usize, n_val: usize, threads: usize) -> (Vec<Sample>, Vec<Sample>) {
    let train = data::samples(seed, 0..n_train, threads);
    let val = data::samples(seed, data::N_TRAIN..data::N_TRAIN + n_val, threads);
    (train, val)
}

/// Loads an HF-layout model into trainable variables (f32).
pub fn load_trainable(
    dir: &std::path::Path,
) -> Result<(HfClipConfig, VarMap, tokenizers::Tokenizer, u32, String), ClipError> {
    let files = super::HfFiles::read(dir)?;
    // full validation of the folder (config, tokenizer, weights) first
    let loaded = Clip::from_files(dir, &files)?;
    let varmap = super::init_varmap(&loaded.config, 0)?;
    let has_scale = safetensors::SafeTensors::deserialize(&files.weights)
        .map(|st| st.tensor("logit_scale").is_ok())
        .unwrap_or(false);
    if !has_scale {
        // keep the initial value the config gives
        varmap
            .data()
            .lock()
            .map_err(|_| ClipError::Other("poisoned VarMap".into()))?
            .remove("logit_scale");
    }
    super::load_into_varmap(&varmap, &dir.join("model.safetensors"))?;
    if !has_scale {
        let v = varmap.get(
            (),
            "logit_scale",
            candle_nn::Init::Const(loaded.config.logit_scale_init_value as f64),
            DType::F32,
            &Device::Cpu,
        )?;
        drop(v);
    }
    Ok((loaded.config, varmap, loaded.tokenizer, loaded.eot_id, files.tokenizer))
}
