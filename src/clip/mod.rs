//! CLIP through candle (paper §IV-A, DESIGN §5): a model in Hugging Face
//! layout (`config.json`, `model.safetensors`, `tokenizer.json`) loaded into
//! `candle-transformers`' `clip` module, CLIP image preprocessing, and
//! batched, L2-normalised patch and text embeddings.
//!
//! - [`HfClipConfig`]: the HF `config.json` (`text_config` / `vision_config`),
//!   parsed with HF's defaults and checked, then mapped onto candle's
//!   `ClipConfig` by hand (candle has no HF config parser).
//! - [`Clip`]: a loaded model with its tokenizer and its hash (SHA-256 of the
//!   three files), the key of the embedding cache.
//! - [`init_varmap`]: a model's variables in a `VarMap`, every one of them
//!   trainable — including `class_embedding` and `logit_scale`, which
//!   candle's clip module only reads from a VarBuilder when they exist — and
//!   initialised from a seed (candle's CPU RNG cannot be seeded).
//! - [`data`]: the phrase set and the generated, annotated patch dataset;
//!   [`train`]: L_CLIP = L_cont + λ_align · L_align, training from scratch
//!   and selective fine-tuning; [`tokenizer`]: the word-level tokenizer the
//!   shipped model uses; [`tsum`]: the CLIP TSUM.

pub mod data;
pub mod diff;
pub mod eval;
pub mod tokenizer;
pub mod train;
pub mod tsum;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use candle_transformers::models::clip::{ClipConfig, ClipModel, text_model, vision_model};
use image::RgbImage;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// CLIP's image normalisation (mean and standard deviation per RGB channel).
pub const CLIP_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
pub const CLIP_STD: [f32; 3] = [0.268_629_54, 0.261_302_6, 0.275_777_1];

/// The end-of-text token; candle pools the text tower at the argmax of the
/// token ids, so this token must have the highest id of the vocabulary.
pub const EOT: &str = "<|endoftext|>";
pub const SOT: &str = "<|startoftext|>";

/// Why a CLIP could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    #[error("cannot read {path}: {error}")]
    Io { path: String, error: String },
    #[error("{path}: {why}")]
    Config { path: String, why: String },
    #[error("{path}: bad weights: {why}")]
    Weights { path: String, why: String },
    #[error("{path}: bad tokenizer: {why}")]
    Tokenizer { path: String, why: String },
    #[error("{0}")]
    Other(String),
}

impl From<candle_core::Error> for ClipError {
    fn from(e: candle_core::Error) -> Self {
        ClipError::Other(format!("candle: {e}"))
    }
}

/// `text_config` of an HF CLIP `config.json` (missing fields take HF's
/// `CLIPTextConfig` defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HfTextConfig {
    pub vocab_size: usize,
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub max_position_embeddings: usize,
    pub hidden_act: String,
    pub layer_norm_eps: f64,
    pub projection_dim: usize,
    /// Special token ids (HF's text pooling looks for `eos_token_id`; this
    /// crate pools at the argmax id, which is the same token when EOT has
    /// the highest id).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bos_token_id: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eos_token_id: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pad_token_id: Option<u32>,
}

impl Default for HfTextConfig {
    fn default() -> Self {
        HfTextConfig {
            vocab_size: 49408,
            hidden_size: 512,
            intermediate_size: 2048,
            num_hidden_layers: 12,
            num_attention_heads: 8,
            max_position_embeddings: 77,
            hidden_act: "quick_gelu".into(),
            layer_norm_eps: 1e-5,
            projection_dim: 512,
            bos_token_id: None,
            eos_token_id: None,
            pad_token_id: None,
        }
    }
}

/// `vision_config` of an HF CLIP `config.json` (HF's `CLIPVisionConfig`
/// defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HfVisionConfig {
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub num_channels: usize,
    pub image_size: usize,
    pub patch_size: usize,
    pub hidden_act: String,
    pub layer_norm_eps: f64,
    pub projection_dim: usize,
}

impl Default for HfVisionConfig {
    fn default() -> Self {
        HfVisionConfig {
            hidden_size: 768,
            intermediate_size: 3072,
            num_hidden_layers: 12,
            num_attention_heads: 12,
            num_channels: 3,
            image_size: 224,
            patch_size: 32,
            hidden_act: "quick_gelu".into(),
            layer_norm_eps: 1e-5,
            projection_dim: 512,
        }
    }
}

fn default_projection_dim() -> usize {
    512
}
fn default_logit_scale() -> f32 {
    2.6592
}
fn default_model_type() -> String {
    "clip".into()
}
fn default_architectures() -> Vec<String> {
    vec!["CLIPModel".into()]
}

/// An HF CLIP `config.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HfClipConfig {
    #[serde(default = "default_architectures")]
    pub architectures: Vec<String>,
    #[serde(default = "default_model_type")]
    pub model_type: String,
    #[serde(default = "default_projection_dim")]
    pub projection_dim: usize,
    #[serde(default = "default_logit_scale")]
    pub logit_scale_init_value: f32,
    #[serde(default)]
    pub text_config: HfTextConfig,
    #[serde(default)]
    pub vision_config: HfVisionConfig,
}

impl HfClipConfig {
    /// A small model (the shapes the tests and `clip train` use).
    pub fn tiny(vocab_size: usize, hidden: usize, layers: usize, image_size: usize, patch_size: usize) -> Self {
        HfClipConfig {
            architectures: default_architectures(),
            model_type: default_model_type(),
            projection_dim: hidden,
            logit_scale_init_value: (1.0f32 / 0.07).ln(),
            text_config: HfTextConfig {
                vocab_size,
                hidden_size: hidden,
                intermediate_size: 2 * hidden,
                num_hidden_layers: layers,
                num_attention_heads: 4,
                max_position_embeddings: 16,
                projection_dim: hidden,
                // the word-level tokenizer's ids (`tokenizer.rs`)
                pad_token_id: Some(0),
                bos_token_id: Some(2),
                eos_token_id: Some(vocab_size.saturating_sub(1) as u32),
                ..HfTextConfig::default()
            },
            vision_config: HfVisionConfig {
                hidden_size: hidden,
                intermediate_size: 2 * hidden,
                num_hidden_layers: layers,
                num_attention_heads: 4,
                image_size,
                patch_size,
                projection_dim: hidden,
                ..HfVisionConfig::default()
            },
        }
    }

    /// Parses and checks a `config.json`.
    pub fn parse(path: &str, text: &str) -> Result<HfClipConfig, ClipError> {
        let bad = |why: String| ClipError::Config {
            path: path.to_string(),
            why,
        };
        let c: HfClipConfig = serde_json::from_str(text).map_err(|e| bad(format!("not a CLIP config ({e})")))?;
        if c.model_type != "clip" {
            return Err(bad(format!("model_type is `{}`, expected `clip`", c.model_type)));
        }
        let t = &c.text_config;
        let v = &c.vision_config;
        let positive = [
            ("projection_dim", c.projection_dim),
            ("text_config.vocab_size", t.vocab_size),
            ("text_config.hidden_size", t.hidden_size),
            ("text_config.intermediate_size", t.intermediate_size),
            ("text_config.num_hidden_layers", t.num_hidden_layers),
            ("text_config.num_attention_heads", t.num_attention_heads),
            ("text_config.max_position_embeddings", t.max_position_embeddings),
            ("vision_config.hidden_size", v.hidden_size),
            ("vision_config.intermediate_size", v.intermediate_size),
            ("vision_config.num_hidden_layers", v.num_hidden_layers),
            ("vision_config.num_attention_heads", v.num_attention_heads),
            ("vision_config.image_size", v.image_size),
            ("vision_config.patch_size", v.patch_size),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, n)| *n == 0) {
            return Err(bad(format!("{name} must be positive")));
        }
        if !t.hidden_size.is_multiple_of(t.num_attention_heads) {
            return Err(bad(
                "text_config.hidden_size is not a multiple of num_attention_heads".into()
            ));
        }
        if !v.hidden_size.is_multiple_of(v.num_attention_heads) {
            return Err(bad(
                "vision_config.hidden_size is not a multiple of num_attention_heads".into(),
            ));
        }
        if !v.image_size.is_multiple_of(v.patch_size) {
            return Err(bad("vision_config.image_size is not a multiple of patch_size".into()));
        }
        if v.num_channels != 3 {
            return Err(bad(format!(
                "vision_config.num_channels is {}, expected 3 (RGB)",
                v.num_channels
            )));
        }
        for (name, act) in [("text_config", &t.hidden_act), ("vision_config", &v.hidden_act)] {
            if act != "quick_gelu" {
                return Err(bad(format!(
                    "{name}.hidden_act is `{act}`; candle's CLIP implements `quick_gelu` only"
                )));
            }
        }
        for (name, eps) in [("text_config", t.layer_norm_eps), ("vision_config", v.layer_norm_eps)] {
            if (eps - 1e-5).abs() > 1e-12 {
                return Err(bad(format!(
                    "{name}.layer_norm_eps is {eps}; candle's CLIP uses 1e-5 only"
                )));
            }
        }
        Ok(c)
    }

    /// candle's `ClipConfig` for this model.
    pub fn to_candle(&self) -> ClipConfig {
        let t = &self.text_config;
        let v = &self.vision_config;
        ClipConfig {
            text_config: text_model::ClipTextConfig {
                vocab_size: t.vocab_size,
                embed_dim: t.hidden_size,
                activation: text_model::Activation::QuickGelu,
                intermediate_size: t.intermediate_size,
                max_position_embeddings: t.max_position_embeddings,
                pad_with: None,
                num_hidden_layers: t.num_hidden_layers,
                num_attention_heads: t.num_attention_heads,
                projection_dim: self.projection_dim,
            },
            vision_config: vision_model::ClipVisionConfig {
                embed_dim: v.hidden_size,
                activation: text_model::Activation::QuickGelu,
                intermediate_size: v.intermediate_size,
                num_hidden_layers: v.num_hidden_layers,
                num_attention_heads: v.num_attention_heads,
                projection_dim: self.projection_dim,
                num_channels: v.num_channels,
                image_size: v.image_size,
                patch_size: v.patch_size,
            },
            logit_scale_init_value: self.logit_scale_init_value,
            image_size: v.image_size,
        }
    }

    /// Every parameter of the model in HF naming, with its shape.
    pub fn parameters(&self) -> Vec<(String, Vec<usize>)> {
        let t = &self.text_config;
        let v = &self.vision_config;
        let mut out = vec![
            (
                "text_model.embeddings.token_embedding.weight".to_string(),
                vec![t.vocab_size, t.hidden_size],
            ),
            (
                "text_model.embeddings.position_embedding.weight".to_string(),
                vec![t.max_position_embeddings, t.hidden_size],
            ),
            (
                "vision_model.embeddings.class_embedding".to_string(),
                vec![v.hidden_size],
            ),
            (
                "vision_model.embeddings.patch_embedding.weight".to_string(),
                vec![v.hidden_size, v.num_channels, v.patch_size, v.patch_size],
            ),
            (
                "vision_model.embeddings.position_embedding.weight".to_string(),
                vec![(v.image_size / v.patch_size).pow(2) + 1, v.hidden_size],
            ),
            ("vision_model.pre_layrnorm.weight".into(), vec![v.hidden_size]),
            ("vision_model.pre_layrnorm.bias".into(), vec![v.hidden_size]),
            ("vision_model.post_layernorm.weight".into(), vec![v.hidden_size]),
            ("vision_model.post_layernorm.bias".into(), vec![v.hidden_size]),
            ("text_model.final_layer_norm.weight".into(), vec![t.hidden_size]),
            ("text_model.final_layer_norm.bias".into(), vec![t.hidden_size]),
            (
                "visual_projection.weight".into(),
                vec![self.projection_dim, v.hidden_size],
            ),
            (
                "text_projection.weight".into(),
                vec![self.projection_dim, t.hidden_size],
            ),
            ("logit_scale".into(), vec![]),
        ];
        for (tower, h, inter, layers) in [
            ("text_model", t.hidden_size, t.intermediate_size, t.num_hidden_layers),
            ("vision_model", v.hidden_size, v.intermediate_size, v.num_hidden_layers),
        ] {
            for l in 0..layers {
                let p = format!("{tower}.encoder.layers.{l}");
                for proj in ["q_proj", "k_proj", "v_proj", "out_proj"] {
                    out.push((format!("{p}.self_attn.{proj}.weight"), vec![h, h]));
                    out.push((format!("{p}.self_attn.{proj}.bias"), vec![h]));
                }
                out.push((format!("{p}.mlp.fc1.weight"), vec![inter, h]));
                out.push((format!("{p}.mlp.fc1.bias"), vec![inter]));
                out.push((format!("{p}.mlp.fc2.weight"), vec![h, inter]));
                out.push((format!("{p}.mlp.fc2.bias"), vec![h]));
                for ln in ["layer_norm1", "layer_norm2"] {
                    out.push((format!("{p}.{ln}.weight"), vec![h]));
                    out.push((format!("{p}.{ln}.bias"), vec![h]));
                }
            }
        }
        out
    }
}

/// A `VarMap` holding every parameter of `config`, initialised from `seed`
/// the way HF initialises CLIP (normal weights with std 0.02, zero biases,
/// unit LayerNorm gains, `logit_scale` = the config's initial value), so
/// that `class_embedding` and `logit_scale` are trainable variables too.
pub fn init_varmap(config: &HfClipConfig, seed: u64) -> Result<VarMap, ClipError> {
    let varmap = VarMap::new();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0f32, 0.02).map_err(|e| ClipError::Other(e.to_string()))?;
    let dev = Device::Cpu;
    let mut params = config.parameters();
    params.sort();
    for (name, shape) in params {
        let n: usize = shape.iter().product();
        let values: Vec<f32> = if name == "logit_scale" {
            vec![config.logit_scale_init_value]
        } else if name.contains("layer_norm") || name.contains("layrnorm") || name.contains("layernorm") {
            if name.ends_with("weight") {
                vec![1.0; n]
            } else {
                vec![0.0; n]
            }
        } else if name.ends_with("bias") {
            vec![0.0; n]
        } else {
            (0..n).map(|_| normal.sample(&mut rng)).collect()
        };
        let t = Tensor::from_vec(values, shape.as_slice(), &dev)?;
        varmap.get(shape.as_slice(), &name, candle_nn::Init::Const(0.0), DType::F32, &dev)?;
        varmap_set(&varmap, &name, &t)?;
    }
    Ok(varmap)
}

fn varmap_set(varmap: &VarMap, name: &str, t: &Tensor) -> Result<(), ClipError> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| ClipError::Other("poisoned VarMap".into()))?;
    let var = data
        .get(name)
        .ok_or_else(|| ClipError::Other(format!("no variable {name}")))?;
    var.set(t)?;
    Ok(())
}

/// Loads HF weights into every variable of `varmap` (converted to f32);
/// a missing tensor or a wrong shape is an error naming it.
pub fn load_into_varmap(varmap: &VarMap, path: &Path) -> Result<(), ClipError> {
    let p = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| ClipError::Io {
        path: p.clone(),
        error: e.to_string(),
    })?;
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).map_err(|e| ClipError::Weights {
        path: p.clone(),
        why: e.to_string(),
    })?;
    let data = varmap
        .data()
        .lock()
        .map_err(|_| ClipError::Other("poisoned VarMap".into()))?;
    for (name, var) in data.iter() {
        let t = tensors.get(name).ok_or_else(|| ClipError::Weights {
            path: p.clone(),
            why: format!("tensor `{name}` is missing"),
        })?;
        if t.dims() != var.dims() {
            return Err(ClipError::Weights {
                path: p.clone(),
                why: format!(
                    "tensor `{name}` has shape {:?}, the config says {:?}",
                    t.dims(),
                    var.dims()
                ),
            });
        }
        var.set(&t.to_dtype(DType::F32)?)?;
    }
    Ok(())
}

/// Checks that every parameter the config implies is in the weights file
/// with the right shape, before candle sees it (candle's own errors do
/// not name the file).
fn check_weights(config: &HfClipConfig, path: &str, bytes: &[u8]) -> Result<(), ClipError> {
    let bad = |why: String| ClipError::Weights {
        path: path.to_string(),
        why,
    };
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| bad(format!("not a safetensors file ({e})")))?;
    for (name, shape) in config.parameters() {
        if name == "logit_scale" && st.tensor(&name).is_err() {
            continue;
        }
        let t = st
            .tensor(&name)
            .map_err(|_| bad(format!("tensor `{name}` is missing")))?;
        if t.shape() != shape.as_slice() {
            return Err(bad(format!(
                "tensor `{name}` has shape {:?}, the config says {shape:?}",
                t.shape()
            )));
        }
        if !matches!(
            t.dtype(),
            safetensors::Dtype::F32 | safetensors::Dtype::F16 | safetensors::Dtype::BF16
        ) {
            return Err(bad(format!("tensor `{name}` has dtype {:?}", t.dtype())));
        }
    }
    Ok(())
}

/// A loaded CLIP.
pub struct Clip {
    pub model: ClipModel,
    pub config: HfClipConfig,
    pub tokenizer: tokenizers::Tokenizer,
    /// Id of [`EOT`], the highest id of the vocabulary.
    pub eot_id: u32,
    /// SHA-256 over config, weights and tokenizer.
    pub hash: String,
    pub dir: PathBuf,
}

/// The files of a model folder.
pub struct HfFiles {
    pub config: String,
    pub weights: Vec<u8>,
    pub tokenizer: String,
}

impl HfFiles {
    pub fn read(dir: &Path) -> Result<HfFiles, ClipError> {
        let read = |name: &str| {
            let p = dir.join(name);
            std::fs::read(&p).map_err(|e| ClipError::Io {
                path: p.display().to_string(),
                error: e.to_string(),
            })
        };
        let text = |name: &str| {
            let bytes = read(name)?;
            String::from_utf8(bytes).map_err(|_| ClipError::Config {
                path: dir.join(name).display().to_string(),
                why: "not UTF-8".into(),
            })
        };
        Ok(HfFiles {
            config: text("config.json")?,
            weights: read("model.safetensors")?,
            tokenizer: text("tokenizer.json")?,
        })
    }

    pub fn hash(&self) -> String {
        let mut all = Vec::new();
        for part in [self.config.as_bytes(), &self.weights, self.tokenizer.as_bytes()] {
            all.extend_from_slice(&(part.len() as u64).to_le_bytes());
            all.extend_from_slice(part);
        }
        crate::plan::sha256(&all)
    }
}

/// Parses a `tokenizer.json` and finds its end-of-text token, which must
/// have the highest id.
pub fn load_tokenizer(path: &str, text: &str) -> Result<(tokenizers::Tokenizer, u32), ClipError> {
    let bad = |why: String| ClipError::Tokenizer {
        path: path.to_string(),
        why,
    };
    let tok = tokenizers::Tokenizer::from_bytes(text.as_bytes()).map_err(|e| bad(e.to_string()))?;
    let eot = tok.token_to_id(EOT).ok_or_else(|| bad(format!("no `{EOT}` token")))?;
    let max = tok.get_vocab(true).values().copied().max().unwrap_or(0);
    if eot != max {
        return Err(bad(format!(
            "`{EOT}` has id {eot} but the highest id is {max}; candle pools the text tower at the argmax id, so the end-of-text token must have the highest id"
        )));
    }
    Ok((tok, eot))
}

impl Clip {
    /// Loads a model folder in HF layout.
    pub fn load(dir: &Path) -> Result<Clip, ClipError> {
        let files = HfFiles::read(dir)?;
        Clip::from_files(dir, &files)
    }

    pub fn from_files(dir: &Path, files: &HfFiles) -> Result<Clip, ClipError> {
        let cpath = dir.join("config.json").display().to_string();
        let wpath = dir.join("model.safetensors").display().to_string();
        let tpath = dir.join("tokenizer.json").display().to_string();
        let config = HfClipConfig::parse(&cpath, &files.config)?;
        let (tokenizer, eot_id) = load_tokenizer(&tpath, &files.tokenizer)?;
        if eot_id as usize >= config.text_config.vocab_size {
            return Err(ClipError::Config {
                path: cpath,
                why: format!(
                    "the tokenizer's ids reach {eot_id} but text_config.vocab_size is {}",
                    config.text_config.vocab_size
                ),
            });
        }
        check_weights(&config, &wpath, &files.weights)?;
        let vb =
            VarBuilder::from_buffered_safetensors(files.weights.clone(), DType::F32, &Device::Cpu).map_err(|e| {
                ClipError::Weights {
                    path: wpath.clone(),
                    why: e.to_string(),
                }
            })?;
        let model = ClipModel::new(vb, &config.to_candle()).map_err(|e| ClipError::Weights {
            path: wpath,
            why: e.to_string(),
        })?;
        Ok(Clip {
            model,
            config,
            tokenizer,
            eot_id,
            hash: files.hash(),
            dir: dir.to_path_buf(),
        })
    }

    /// A model over live variables (training), with the tokenizer given.
    pub fn from_varmap(
        config: &HfClipConfig,
        varmap: &VarMap,
        tokenizer: tokenizers::Tokenizer,
        eot_id: u32,
    ) -> Result<Clip, ClipError> {
        let vb = VarBuilder::from_varmap(varmap, DType::F32, &Device::Cpu);
        let model = ClipModel::new(vb, &config.to_candle())?;
        Ok(Clip {
            model,
            config: config.clone(),
            tokenizer,
            eot_id,
            hash: String::new(),
            dir: PathBuf::new(),
        })
    }

    pub fn image_size(&self) -> usize {
        self.config.vision_config.image_size
    }

    /// CLIP preprocessing: each image resized to the model's input size
    /// (bilinear; CLIP's own pipeline uses bicubic), scaled to [0, 1] and
    /// normalised with [`CLIP_MEAN`] / [`CLIP_STD`]. Returns [N, 3, S, S].
    pub fn preprocess(&self, images: &[RgbImage]) -> Result<Tensor, ClipError> {
        let s = self.image_size();
        let mut data = Vec::with_capacity(images.len() * 3 * s * s);
        for img in images {
            let resized;
            let img = if img.width() as usize == s && img.height() as usize == s {
                img
            } else {
                resized = image::imageops::resize(img, s as u32, s as u32, image::imageops::FilterType::Triangle);
                &resized
            };
            for c in 0..3 {
                for px in img.pixels() {
                    data.push((px.0[c] as f32 / 255.0 - CLIP_MEAN[c]) / CLIP_STD[c]);
                }
            }
        }
        Ok(Tensor::from_vec(data, (images.len(), 3, s, s), &Device::Cpu)?)
    }

    /// Token ids [N, L]: each text encoded with the tokenizer's special
    /// tokens, cut to the model's context with [`EOT`] last, padded with 0
    /// after it (the causal mask keeps padding out of the pooled token).
    pub fn tokenize(&self, texts: &[&str]) -> Result<Tensor, ClipError> {
        let max = self.config.text_config.max_position_embeddings;
        let mut rows = Vec::with_capacity(texts.len());
        for t in texts {
            let enc = self
                .tokenizer
                .encode(*t, true)
                .map_err(|e| ClipError::Other(format!("cannot tokenize `{t}`: {e}")))?;
            let mut ids: Vec<u32> = enc.get_ids().iter().copied().filter(|&i| i != self.eot_id).collect();
            ids.truncate(max - 1);
            ids.push(self.eot_id);
            rows.push(ids);
        }
        let len = rows.iter().map(Vec::len).max().unwrap_or(1);
        let flat: Vec<u32> = rows
            .iter()
            .flat_map(|r| r.iter().copied().chain(std::iter::repeat_n(0, len - r.len())))
            .collect();
        Ok(Tensor::from_vec(flat, (texts.len(), len), &Device::Cpu)?)
    }

    /// L2-normalised image embeddings of preprocessed pixels.
    pub fn image_features(&self, pixels: &Tensor) -> Result<Tensor, ClipError> {
        let f = self.model.get_image_features(pixels)?;
        Ok(l2_normalize(&f)?)
    }

    /// L2-normalised text embeddings of token ids.
    pub fn text_features(&self, ids: &Tensor) -> Result<Tensor, ClipError> {
        let f = self.model.get_text_features(ids)?;
        Ok(l2_normalize(&f)?)
    }

    /// Embeds images in batches of `batch`; one unit vector per image.
    pub fn embed_images(&self, images: &[RgbImage], batch: usize) -> Result<Vec<Vec<f32>>, ClipError> {
        let mut out = Vec::with_capacity(images.len());
        for chunk in images.chunks(batch.max(1)) {
            let px = self.preprocess(chunk)?;
            out.extend(self.image_features(&px)?.to_vec2::<f32>()?);
        }
        Ok(out)
    }

    /// Embeds texts; one unit vector per text.
    pub fn embed_texts(&self, texts: &[&str]) -> Result<Vec<Vec<f32>>, ClipError> {
        if texts.is_empty() {
            return Ok(Vec::new());
        }
        let ids = self.tokenize(texts)?;
        Ok(self.text_features(&ids)?.to_vec2::<f32>()?)
    }
}

/// Rows divided by their L2 norm.
pub fn l2_normalize(v: &Tensor) -> candle_core::Result<Tensor> {
    let n = (v.sqr()?.sum_keepdim(candle_core::D::Minus1)?.sqrt()? + 1e-12)?;
    v.broadcast_div(&n)
}

/// Square windows of `window` px every `stride` px over an image: the
/// crops and their top-left corners, row-major.
pub fn patches(img: &RgbImage, window: u32, stride: u32) -> Vec<(RgbImage, (u32, u32))> {
    let mut out = Vec::new();
    if img.width() < window || img.height() < window || stride == 0 {
        return out;
    }
    for y in (0..=img.height() - window).step_by(stride as usize) {
        for x in (0..=img.width() - window).step_by(stride as usize) {
            out.push((image::imageops::crop_imm(img, x, y, window, window).to_image(), (x, y)));
        }
    }
    out
}

/// Writes a model folder in HF layout from live variables.
pub fn save_hf(dir: &Path, config: &HfClipConfig, varmap: &VarMap, tokenizer_json: &str) -> Result<(), ClipError> {
    let io = |p: &Path, e: String| ClipError::Io {
        path: p.display().to_string(),
        error: e,
    };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e.to_string()))?;
    let cfg = serde_json::to_string_pretty(config).map_err(|e| ClipError::Other(e.to_string()))?;
    std::fs::write(dir.join("config.json"), cfg + "\n").map_err(|e| io(&dir.join("config.json"), e.to_string()))?;
    varmap
        .save(dir.join("model.safetensors"))
        .map_err(|e| io(&dir.join("model.safetensors"), e.to_string()))?;
    std::fs::write(dir.join("tokenizer.json"), tokenizer_json)
        .map_err(|e| io(&dir.join("tokenizer.json"), e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests;
