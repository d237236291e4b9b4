//! A differentiable CLIP forward for training, over the same variables as
//! the candle-transformers model.
//!
//! Why: candle-nn 0.11's `LayerNorm::forward` takes a fused kernel
//! (`ops::layer_norm`, built with `apply_op3_no_bwd`) whenever its input
//! is contiguous, and that kernel has no backward pass. In
//! candle-transformers' CLIP every LayerNorm but the vision tower's
//! `post_layernorm` sees a contiguous input, so gradients neither reach the
//! LayerNorm parameters nor flow through them: the text tower behind its
//! final LayerNorm gets no gradient at all, and each encoder layer only
//! the residual path's. This module repeats the clip module's forward op
//! for op (same names, same attention and pooling) with LayerNorm written
//! from differentiable tensor ops. Inference stays on candle-transformers'
//! `ClipModel`; a test checks that both give the same embeddings.

use super::{ClipError, HfClipConfig};
use candle_core::{D, DType, IndexOp, Module, Tensor};
use candle_nn::VarMap;
use std::collections::HashMap;

/// Live views of a `VarMap`'s variables (same storage, same ids, so the
/// gradients land on the variables).
pub struct DiffClip {
    t: HashMap<String, Tensor>,
    config: HfClipConfig,
}

fn layer_norm(x: &Tensor, w: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let h = x.dim(D::Minus1)? as f64;
    let mean = (x.sum_keepdim(D::Minus1)? / h)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = (xc.sqr()?.sum_keepdim(D::Minus1)? / h)?;
    let xn = xc.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
    xn.broadcast_mul(w)?.broadcast_add(b)
}

fn quick_gelu(x: &Tensor) -> candle_core::Result<Tensor> {
    x * candle_nn::ops::sigmoid(&(x * 1.702f64)?)?
}

impl DiffClip {
    pub fn new(config: &HfClipConfig, varmap: &VarMap) -> Result<DiffClip, ClipError> {
        let data = varmap
            .data()
            .lock()
            .map_err(|_| ClipError::Other("poisoned VarMap".into()))?;
        let t = data.iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
        Ok(DiffClip {
            t,
            config: config.clone(),
        })
    }

    fn get(&self, name: &str) -> candle_core::Result<&Tensor> {
        self.t
            .get(name)
            .ok_or_else(|| candle_core::Error::Msg(format!("no variable {name}")))
    }

    fn linear(&self, p: &str, x: &Tensor, bias: bool) -> candle_core::Result<Tensor> {
        let w = self.get(&format!("{p}.weight"))?.clone();
        let b = if bias {
            Some(self.get(&format!("{p}.bias"))?.clone())
        } else {
            None
        };
        candle_nn::Linear::new(w, b).forward(x)
    }

    fn ln(&self, p: &str, x: &Tensor) -> candle_core::Result<Tensor> {
        layer_norm(x, self.get(&format!("{p}.weight"))?, self.get(&format!("{p}.bias"))?)
    }

    fn attention(&self, p: &str, x: &Tensor, heads: usize, mask: Option<&Tensor>) -> candle_core::Result<Tensor> {
        let (bsz, seq, dim) = x.dims3()?;
        let hd = dim / heads;
        let scale = (hd as f64).powf(-0.5);
        let shape = |t: Tensor| -> candle_core::Result<Tensor> {
            t.reshape((bsz, seq, heads, hd))?
                .transpose(1, 2)?
                .contiguous()?
                .reshape((bsz * heads, seq, hd))
        };
        let q = shape((self.linear(&format!("{p}.q_proj"), x, true)? * scale)?)?;
        let k = shape(self.linear(&format!("{p}.k_proj"), x, true)?)?;
        let v = shape(self.linear(&format!("{p}.v_proj"), x, true)?)?;
        let w = q.matmul(&k.transpose(1, 2)?)?;
        let w = match mask {
            Some(m) => w
                .reshape((bsz, heads, seq, seq))?
                .broadcast_add(m)?
                .reshape((bsz * heads, seq, seq))?,
            None => w,
        };
        let w = candle_nn::ops::softmax(&w, D::Minus1)?;
        let o = w
            .matmul(&v)?
            .reshape((bsz, heads, seq, hd))?
            .transpose(1, 2)?
            .reshape((bsz, seq, dim))?;
        self.linear(&format!("{p}.out_proj"), &o, true)
    }

    fn encoder(
        &self,
        tower: &str,
        mut x: Tensor,
        layers: usize,
        heads: usize,
        mask: Option<&Tensor>,
    ) -> candle_core::Result<Tensor> {
        for l in 0..layers {
            let p = format!("{tower}.encoder.layers.{l}");
            let h = self.ln(&format!("{p}.layer_norm1"), &x)?;
            let h = self.attention(&format!("{p}.self_attn"), &h, heads, mask)?;
            x = (h + &x)?;
            let h = self.ln(&format!("{p}.layer_norm2"), &x)?;
            let h = self.linear(&format!("{p}.mlp.fc1"), &h, true)?;
            let h = self.linear(&format!("{p}.mlp.fc2"), &quick_gelu(&h)?, true)?;
            x = (h + &x)?;
        }
        Ok(x)
    }

    /// Image features (not normalised) of pixels [B, 3, S, S].
    pub fn image_features(&self, pixels: &Tensor) -> Result<Tensor, ClipError> {
        let v = &self.config.vision_config;
        let conv = candle_nn::Conv2d::new(
            self.get("vision_model.embeddings.patch_embedding.weight")?.clone(),
            None,
            candle_nn::Conv2dConfig {
                stride: v.patch_size,
                ..Default::default()
            },
        );
        let b = pixels.dim(0)?;
        let patches = conv.forward(pixels)?.flatten_from(2)?.transpose(1, 2)?;
        let cls = self
            .get("vision_model.embeddings.class_embedding")?
            .reshape((1, 1, v.hidden_size))?
            .broadcast_as((b, 1, v.hidden_size))?;
        let x = Tensor::cat(&[cls, patches], 1)?;
        let x = x.broadcast_add(self.get("vision_model.embeddings.position_embedding.weight")?)?;
        let x = self.ln("vision_model.pre_layrnorm", &x)?;
        let x = self.encoder("vision_model", x, v.num_hidden_layers, v.num_attention_heads, None)?;
        let pooled = self.ln("vision_model.post_layernorm", &x.i((.., 0, ..))?)?;
        Ok(self.linear("visual_projection", &pooled, false)?)
    }

    /// Text features (not normalised) of token ids [B, L] (pooled at the
    /// argmax id, as candle and CLIP do).
    pub fn text_features(&self, ids: &Tensor) -> Result<Tensor, ClipError> {
        let t = &self.config.text_config;
        let (b, l) = ids.dims2()?;
        let tok = candle_nn::Embedding::new(
            self.get("text_model.embeddings.token_embedding.weight")?.clone(),
            t.hidden_size,
        );
        let pos = self
            .get("text_model.embeddings.position_embedding.weight")?
            .narrow(0, 0, l)?;
        let x = tok.forward(ids)?.broadcast_add(&pos)?;
        let mask: Vec<f32> = (0..l)
            .flat_map(|i| (0..l).map(move |j| if j > i { f32::MIN } else { 0.0 }))
            .collect();
        let mask = Tensor::from_vec(mask, (l, l), ids.device())?.broadcast_as((b, 1, l, l))?;
        let x = self.encoder("text_model", x, t.num_hidden_layers, t.num_attention_heads, Some(&mask))?;
        let x = self.ln("text_model.final_layer_norm", &x)?;
        let at = ids.argmax(D::Minus1)?.to_dtype(DType::I64)?.to_vec1::<i64>()?;
        let rows: Vec<Tensor> = at
            .iter()
            .enumerate()
            .map(|(bi, &si)| x.i((bi, si as usize))?.unsqueeze(0))
            .collect::<candle_core::Result<_>>()?;
        let pooled = Tensor::cat(&rows, 0)?;
        Ok(self.linear("text_projection", &pooled, false)?)
    }
}
