//! The networks of the learned policies: plain ReLU multilayer perceptrons
//! in candle, seeded from our own random generator (candle's CPU device
//! cannot be seeded), saved and loaded as safetensors with PyTorch's
//! `l{i}.weight` / `l{i}.bias` layout, trained by a small Adam whose
//! moments can be checkpointed (candle-nn's optimisers keep theirs
//! private, so a resumed run could not continue exactly).
//!
//! [`FastMlp`] is the same network copied into plain `f32` rows for the
//! one-observation-at-a-time decisions of `guidec run`: at batch 1 the
//! per-operation overhead of a tensor library dominates the arithmetic.
//! A test holds it equal to the candle forward pass.

use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, CustomOp3, DType, Device, InplaceOp2, Layout, Result, Shape, Tensor, Var,
};
use rand::Rng;
use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard};

/// One layer's `x · wᵀ + b` (`x` `[batch, in]`, `w` `[out, in]`, `b`
/// `[out]`) as one node of candle's graph instead of three (a transpose, a
/// product, a bias add), with candle's arithmetic bit for bit: the product
/// is the `gemm` call candle's CPU `matmul` makes for these layouts, the
/// bias added as [`add_bias`] adds it, and the backward pass computes the
/// gradients candle's rules compute, in the same products, for the
/// operands that track a gradient only. Each node of candle's graph costs
/// a tensor of zeros and an addition per operand in the backward pass
/// (how it accumulates gradients), and a detached weight still got its
/// product (what `FrozenMatmul` saved in session 34); a test holds value
/// and all three gradients equal to the three-node form.
///
/// With the `mkl` feature the layer stays three nodes, so its product is
/// MKL's as candle's `matmul` makes it there.
fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor> {
    let fits = !cfg!(feature = "mkl")
        && x.rank() == 2
        && w.rank() == 2
        && b.rank() == 1
        && x.dim(1)? == w.dim(1)?
        && w.dim(0)? == b.dim(0)?
        && x.elem_count() > 0
        && w.elem_count() > 0
        && [x, w, b].iter().all(|t| t.is_contiguous() && t.dtype() == DType::F32);
    if fits {
        x.apply_op3(w, b, Linear)
    } else {
        add_bias(&x.matmul(&w.t()?)?, b)
    }
}

/// `x · wᵀ` by the `gemm` call candle's CPU `matmul` makes for a
/// contiguous `x` `[m, k]` and the transposed view of a contiguous `w`
/// `[n, k]` (the same strides, thread count and flags, so the same bits).
fn product_wt(x: &[f32], w: &[f32], m: usize, n: usize, k: usize) -> Result<Vec<f32>> {
    // x read at row stride k, w as its transpose (row stride 1, column
    // stride k)
    gemm_fresh((m, n, k), x, (k, 1), w, (1, k))
}

/// `lhs · rhs` (`[m, k]` · `[k, n]`, each read from its slice at the given
/// `(row, column)` strides) into a new row-major `[m, n]` buffer, by the
/// `gemm` call candle's CPU `matmul` makes for operands of those strides:
/// the same arguments, thread count and flags, so the same bits.
///
/// Unlike candle it does not zero the buffer first (3 % of a 256-256
/// training run went to those zeros, `perf`, session 39): with `read_dst`
/// false gemm sets its `alpha` to zero, and every one of its paths then
/// stores `beta · (lhs · rhs)` into each element, or 0 when `k` is 0,
/// without reading it (gemm-common 0.19's kernels, `gemv` and `gevv`). A
/// test holds the result equal to candle's `matmul` for plain, transposed
/// and offset operands.
fn gemm_fresh(
    dims: (usize, usize, usize),
    lhs: &[f32],
    lhs_strides: (usize, usize),
    rhs: &[f32],
    rhs_strides: (usize, usize),
) -> Result<Vec<f32>> {
    let mut dst = Vec::new();
    gemm_into(dims, lhs, lhs_strides, rhs, rhs_strides, &mut dst)?;
    Ok(dst)
}

/// [`gemm_fresh`] into `dst`, whose old values are dropped, not read: on
/// return it holds the `m × n` products. A test hands it a buffer of NaNs
/// so an element gemm did not write would show. Where [`super::wide`]
/// takes the product it computes it, with gemm's bits.
fn gemm_into(
    dims: (usize, usize, usize),
    lhs: &[f32],
    lhs_strides: (usize, usize),
    rhs: &[f32],
    rhs_strides: (usize, usize),
    dst: &mut Vec<f32>,
) -> Result<()> {
    product_into(dims, lhs, lhs_strides, rhs, rhs_strides, dst, true)
}

/// What [`gemm_into`] does; `wide` false keeps every product with gemm
/// (what `wide`'s test holds [`super::wide`] to).
pub(super) fn product_into(
    (m, n, k): (usize, usize, usize),
    lhs: &[f32],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[f32],
    (rhs_rs, rhs_cs): (usize, usize),
    dst: &mut Vec<f32>,
    wide: bool,
) -> Result<()> {
    let len = m * n;
    dst.clear();
    if len == 0 || k == 0 {
        dst.resize(len, 0f32);
        return Ok(());
    }
    // the last element each operand is read at
    let lhs_end = (m - 1) * lhs_rs + (k - 1) * lhs_cs;
    let rhs_end = (k - 1) * rhs_rs + (n - 1) * rhs_cs;
    if lhs_end >= lhs.len() || rhs_end >= rhs.len() {
        candle_core::bail!(
            "gemm: [{m}, {k}] · [{k}, {n}] reads past operands of {} and {} values",
            lhs.len(),
            rhs.len()
        );
    }
    let threads = candle_core::utils::get_num_threads();
    if wide && threads == 1 && super::wide::applies(m, n, k) {
        // gemm's main-path sums, sixteen lanes at a time (see `wide`)
        super::wide::product((m, n, k), lhs, (lhs_rs, lhs_cs), rhs, (rhs_rs, rhs_cs), dst);
        return Ok(());
    }
    let parallelism = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    dst.reserve(len);
    // SAFETY: dst has room for m × n elements written at row stride n and
    // column stride 1; lhs and rhs are read only at offsets up to lhs_end
    // and rhs_end, checked in bounds above; all three outlive the call.
    // With `read_dst` false gemm writes every element of dst and reads
    // none (see [`gemm_fresh`]), so all `len` elements are initialised
    // when `set_len` makes them visible.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            0f32,
            1f32,
            false,
            false,
            false,
            parallelism,
        );
        dst.set_len(len);
    }
    Ok(())
}

/// `a · b` for 2-D `f32` tensors on the CPU: candle's `matmul`, value for
/// value ([`gemm_fresh`] makes its call, from the same storage offsets and
/// strides), without the zeroing of the result; other tensors go to
/// candle's own. The result tracks no gradient: it is for products inside
/// a backward pass, which candle does not differentiate again.
fn matmul(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    match product_values(a, b)? {
        Some((out, m, n)) => Tensor::from_vec(out, (m, n), &Device::Cpu),
        None => a.matmul(b),
    }
}

/// [`matmul`]'s values `[m, n]` row-major with `m` and `n`, for a caller
/// that goes on to change them in place; `None` where the operands are not
/// 2-D `f32` CPU tensors of matching widths (candle's `matmul` then).
fn product_values(a: &Tensor, b: &Tensor) -> Result<Option<(Vec<f32>, usize, usize)>> {
    let fits = a.rank() == 2 && b.rank() == 2 && a.dtype() == DType::F32 && b.dtype() == DType::F32;
    if !fits || a.dim(1)? != b.dim(0)? {
        return Ok(None);
    }
    let ((m, k), n) = (a.dims2()?, b.dim(1)?);
    let (sa, la) = a.storage_and_layout();
    let (sb, lb) = b.storage_and_layout();
    match (&*sa, &*sb) {
        (candle_core::Storage::Cpu(CpuStorage::F32(va)), candle_core::Storage::Cpu(CpuStorage::F32(vb))) => {
            let (Some(va), Some(vb)) = (va.get(la.start_offset()..), vb.get(lb.start_offset()..)) else {
                candle_core::bail!("matmul: an operand's offset is past its storage");
            };
            let (ta, tb) = (la.stride(), lb.stride());
            Ok(Some((
                gemm_fresh((m, n, k), va, (ta[0], ta[1]), vb, (tb[0], tb[1]))?,
                m,
                n,
            )))
        }
        _ => Ok(None),
    }
}

struct Linear;

impl CustomOp3 for Linear {
    fn name(&self) -> &'static str {
        "linear"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (Some(x), Some(w), Some(b)) = (f32_slice(s1, l1), f32_slice(s2, l2), f32_slice(s3, l3)) else {
            candle_core::bail!("linear takes contiguous f32 tensors");
        };
        let ((m, k), (n, kw)) = (l1.shape().dims2()?, l2.shape().dims2()?);
        if k != kw || b.len() != n || x.len() != m * k || w.len() != n * k {
            candle_core::bail!("linear: shapes {:?}, {:?}, {:?}", l1.dims(), l2.dims(), l3.dims());
        }
        let mut y = product_wt(x, w, m, n, k)?;
        // as `add_bias`: each row plus the bias
        for row in y.chunks_exact_mut(n) {
            for (v, c) in row.iter_mut().zip(b) {
                *v += c;
            }
        }
        Ok((CpuStorage::F32(y), Shape::from((m, n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _y: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        // candle's rules: the product's `grad · (wᵀ)ᵀ` and `xᵀ · grad`
        // (then transposed back to w's shape), the bias's row sums
        let gx = if x.track_op() { Some(grad.matmul(w)?) } else { None };
        let gw = if w.track_op() {
            Some(x.t()?.matmul(grad)?.t()?)
        } else {
            None
        };
        let gb = if b.track_op() { Some(row_sums(grad)?) } else { None };
        Ok((gx, gw, gb))
    }
}

/// The sum of a `[rows, cols]` gradient's rows, added row by row (every
/// column in the same order), as [`BiasAdd`]'s backward pass sums them.
fn row_sums(grad: &Tensor) -> Result<Tensor> {
    let cols = grad.dim(1)?;
    let add_rows = |g: &[f32]| {
        let mut sum = vec![0f32; cols];
        for row in g.chunks_exact(cols.max(1)) {
            for (acc, v) in sum.iter_mut().zip(row) {
                *acc += v;
            }
        }
        sum
    };
    // a contiguous gradient is read where it lies, not copied out first
    let sum = if grad.is_contiguous() && grad.dtype() == DType::F32 && grad.device().is_cpu() {
        with_f32(grad, add_rows)?
    } else {
        add_rows(&grad.flatten_all()?.to_vec1::<f32>()?)
    };
    Tensor::from_vec(sum, cols, grad.device())
}

/// `h + b` for `h` `[batch, out]` and a bias `b` `[out]`: candle's
/// `broadcast_add`, value and gradients bit for bit, with the bias's
/// gradient summed row by row. candle sums a gradient over the batch
/// dimension one element at a time with a division per element to find its
/// column, which took about 7 % of a 256-256 update (`perf`, session 34);
/// this adds each row in turn, every column's sum in the same order, so
/// the result is the same. A detached bias gets no gradient at all.
fn add_bias(h: &Tensor, b: &Tensor) -> Result<Tensor> {
    let fits = h.rank() == 2
        && b.rank() == 1
        && h.dim(1)? == b.dim(0)?
        && b.dim(0)? > 0
        && h.is_contiguous()
        && b.is_contiguous()
        && h.dtype() == DType::F32
        && b.dtype() == DType::F32;
    if fits {
        h.apply_op2(b, BiasAdd)
    } else {
        h.broadcast_add(b)
    }
}

struct BiasAdd;

impl CustomOp2 for BiasAdd {
    fn name(&self) -> &'static str {
        "bias-add"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let (CpuStorage::F32(h), CpuStorage::F32(b), Some((h0, h1)), Some((b0, b1))) =
            (s1, s2, l1.contiguous_offsets(), l2.contiguous_offsets())
        else {
            candle_core::bail!("bias-add takes contiguous f32 inputs");
        };
        let (h, b) = (&h[h0..h1], &b[b0..b1]);
        let mut out = Vec::with_capacity(h.len());
        for row in h.chunks_exact(b.len()) {
            out.extend(row.iter().zip(b).map(|(x, c)| x + c));
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(&self, _h: &Tensor, b: &Tensor, _y: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        if !b.track_op() {
            return Ok((Some(grad.clone()), None));
        }
        Ok((Some(grad.clone()), Some(row_sums(grad)?)))
    }
}

/// `max(x, 0)`: candle's `relu`, value and gradient bit for bit, in one
/// pass each way. candle's backward rule builds the mask `x >= 0` from a
/// tensor of zeros, a comparison (its slow strided path), a conversion
/// and a product, four passes and three allocations per layer; this
/// multiplies each gradient by the same 1 or 0 directly.
fn relu(h: &Tensor) -> Result<Tensor> {
    if h.is_contiguous() && h.dtype() == DType::F32 && h.elem_count() > 0 {
        h.apply_op1(Relu)
    } else {
        h.relu()
    }
}

struct Relu;

/// The contiguous `f32` elements of a tensor's storage, or `None`.
fn f32_slice<'a>(storage: &'a CpuStorage, layout: &Layout) -> Option<&'a [f32]> {
    match (storage, layout.contiguous_offsets()) {
        (CpuStorage::F32(data), Some((start, end))) => data.get(start..end),
        _ => None,
    }
}

/// [`f32_slice`], writable (for the in-place steps).
fn f32_slice_mut<'a>(storage: &'a mut CpuStorage, layout: &Layout) -> Option<&'a mut [f32]> {
    match (storage, layout.contiguous_offsets()) {
        (CpuStorage::F32(data), Some((start, end))) => data.get_mut(start..end),
        _ => None,
    }
}

impl CustomOp1 for Relu {
    fn name(&self) -> &'static str {
        "relu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let Some(x) = f32_slice(storage, layout) else {
            candle_core::bail!("relu takes a contiguous f32 input");
        };
        // candle's own rule, `v.max(0)` (a NaN gives 0)
        let y: Vec<f32> = x.iter().map(|v| v.max(0f32)).collect();
        Ok((CpuStorage::F32(y), layout.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let grad = grad.contiguous()?;
        let (xs, xl) = x.storage_and_layout();
        let (gs, gl) = grad.storage_and_layout();
        let (candle_core::Storage::Cpu(xs), candle_core::Storage::Cpu(gs)) = (&*xs, &*gs) else {
            candle_core::bail!("relu runs on the CPU");
        };
        let (Some(xv), Some(gv)) = (f32_slice(xs, xl), f32_slice(gs, gl)) else {
            candle_core::bail!("relu's gradient takes contiguous f32 tensors");
        };
        // candle: grad · (x >= 0 as 0/1), a NaN input masked to 0
        let out: Vec<f32> = gv
            .iter()
            .zip(xv)
            .map(|(g, v)| g * if *v >= 0.0 { 1.0 } else { 0.0 })
            .collect();
        Ok(Some(Tensor::from_vec(out, grad.shape(), grad.device())?))
    }
}

/// Where a tracked pass of an [`Mlp`] ([`MlpPass`]) leaves its weights'
/// gradients during `backward`, in [`Mlp::vars`] order, for the network's
/// [`Adam`] to take. A second tracked pass through the same network in one
/// loss adds its gradients to the first's.
#[derive(Clone, Debug, Default)]
struct GradSink(Arc<Mutex<Vec<Option<Tensor>>>>);

impl GradSink {
    fn held(&self) -> MutexGuard<'_, Vec<Option<Tensor>>> {
        // a panic elsewhere cannot leave the gradients half-written: each
        // deposit replaces whole entries
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn clear(&self) {
        self.held().clear();
    }

    fn deposit(&self, grads: Vec<Option<Tensor>>) -> Result<()> {
        let mut held = self.held();
        if held.is_empty() {
            *held = grads;
            return Ok(());
        }
        for (h, g) in held.iter_mut().zip(grads) {
            *h = match (h.take(), g) {
                (Some(a), Some(b)) => Some(a.add(&b)?),
                (a, b) => a.or(b),
            };
        }
        Ok(())
    }

    fn take(&self, i: usize) -> Option<Tensor> {
        self.held().get_mut(i)?.take()
    }
}

/// A whole [`Mlp`] pass, `x` `[batch, inputs]` → `[batch, outputs]`, as
/// one node of candle's graph instead of two per layer ([`linear`],
/// [`relu`]), with their arithmetic bit for bit: each layer's product is
/// the same `gemm` call, the bias added row by row, `max(z, 0)` between
/// layers; backward, the same gradient products (candle's `matmul`, the
/// same [`row_sums`]) and the ReLU mask `z >= 0`. What it saves is candle's
/// accumulation: for every operand of every node, backward made a tensor
/// of zeros and added the operand's gradient to it, 14 % of a 256-256
/// training run (`perf`, session 36). Here the `0 + g` is done in the mask's
/// pass, and the weights' gradients, which Adam reads once, go to the
/// network's [`GradSink`] as computed (Adam's arithmetic cannot tell the
/// `−0` that `0 + g` turns into `+0` from `+0`). A test holds value and
/// every gradient equal to the per-layer form.
///
/// The node's operands are `x` and layer 0's weight: the weight is there
/// so that candle's backward visits the node when only the weights track
/// a gradient (the critics' loss, whose input is data), and gets its
/// gradient through the sink like the others. A frozen pass has the
/// detached weight, and computes the input's gradient only.
struct MlpPass(NetPass);

/// One network's pass inside a graph node ([`MlpPass`], [`PairPass`]).
struct NetPass {
    /// Every layer's `(w, b)`, detached handles on the variables' storage.
    layers: Vec<(Tensor, Tensor)>,
    /// A tracked pass's sink; `None` for a frozen one.
    sink: Option<GradSink>,
    /// Whether the backward pass computes each layer's weight gradient on
    /// a second thread beside the gradient it passes down (they read the
    /// same operands and write nothing shared).
    split: bool,
    saved: Mutex<Saved>,
}

/// What the forward pass keeps for the backward pass.
#[derive(Default)]
struct Saved {
    /// Whether anything will backpropagate through the pass.
    keep: bool,
    /// Layer k's input for k ≥ 1 (the ReLU of layer k − 1's output).
    hidden: Vec<Tensor>,
    /// Layer k's output before the ReLU, for k below the last.
    pre: Vec<Vec<f32>>,
}

/// A tensor's contiguous `f32` elements, read inside `f`.
fn with_f32<T>(t: &Tensor, f: impl FnOnce(&[f32]) -> T) -> Result<T> {
    let (storage, layout) = t.storage_and_layout();
    let candle_core::Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("mlp-pass runs on the CPU");
    };
    let Some(v) = f32_slice(cpu, layout) else {
        candle_core::bail!("mlp-pass takes contiguous f32 weights");
    };
    Ok(f(v))
}

impl NetPass {
    /// `sink` for a tracked pass; `keep` when anything will backpropagate.
    fn new(mlp: &Mlp, sink: Option<GradSink>, keep: bool, split: bool) -> NetPass {
        NetPass {
            layers: mlp
                .layers
                .iter()
                .map(|l| (l.w.as_tensor().detach(), l.b.as_tensor().detach()))
                .collect(),
            sink,
            split,
            saved: Mutex::new(Saved {
                keep,
                ..Saved::default()
            }),
        }
    }

    fn outputs(&self) -> usize {
        self.layers
            .last()
            .map_or(0, |(w, _)| w.dims().first().copied().unwrap_or(0))
    }

    /// The outputs `[m, outputs]` for the `m` rows of `x`; `w0` is layer
    /// 0's weight when the caller holds its storage locked (the node's
    /// operand), so it is not locked twice.
    fn forward(&self, x: &[f32], m: usize, w0: Option<&[f32]>) -> Result<Vec<f32>> {
        let mut saved = self.saved.lock().unwrap_or_else(|e| e.into_inner());
        let mut h: Vec<f32> = Vec::new();
        let last = self.layers.len().saturating_sub(1);
        for (i, (w, b)) in self.layers.iter().enumerate() {
            let (n, k) = w.dims2()?;
            let input: &[f32] = if i == 0 { x } else { &h };
            if input.len() != m * k {
                candle_core::bail!(
                    "mlp-pass: layer {i} is {:?}, its input {} values",
                    w.dims(),
                    input.len()
                );
            }
            let mut z = match w0.filter(|_| i == 0) {
                Some(w0) if w0.len() == n * k => product_wt(input, w0, m, n, k)?,
                Some(w0) => candle_core::bail!("mlp-pass: {} weights for layer 0's {:?}", w0.len(), w.dims()),
                None => with_f32(w, |wv| product_wt(input, wv, m, n, k))??,
            };
            // as [`linear`]: each row plus the bias; below the last layer
            // the next layer's input, candle's relu `v.max(0)` (a NaN
            // gives 0), taken from each row while it is in cache
            let relu_too = i != last;
            let next = with_f32(b, |bv| -> Result<Vec<f32>> {
                if bv.len() != n {
                    candle_core::bail!("mlp-pass: layer {i} has {} biases for {n} outputs", bv.len());
                }
                let mut next = Vec::with_capacity(if relu_too { z.len() } else { 0 });
                for row in z.chunks_exact_mut(n) {
                    for (v, c) in row.iter_mut().zip(bv) {
                        *v += c;
                    }
                    if relu_too {
                        next.extend(row.iter().map(|v| v.max(0f32)));
                    }
                }
                Ok(next)
            })??;
            let input_done = std::mem::replace(&mut h, next);
            if i > 0 && saved.keep {
                saved.hidden.push(Tensor::from_vec(input_done, (m, k), &Device::Cpu)?);
            }
            if i == last {
                return Ok(z);
            }
            if saved.keep {
                saved.pre.push(z);
            }
        }
        candle_core::bail!("mlp-pass: a network without layers")
    }

    /// Backward from the output's gradient `grad`: the weights' gradients
    /// into the sink of a tracked pass, and the input `x`'s gradient when
    /// `input_grad`.
    fn backward(&self, x: &Tensor, grad: &Tensor, input_grad: bool) -> Result<Option<Tensor>> {
        let saved = self.saved.lock().unwrap_or_else(|e| e.into_inner());
        let count = self.layers.len();
        if !saved.keep || saved.hidden.len() + 1 != count || saved.pre.len() + 1 != count {
            candle_core::bail!("mlp-pass: backward without the forward pass's activations");
        }
        let tracked = self.sink.is_some();
        let mut weight_grads: Vec<Option<Tensor>> = vec![None; 2 * count];
        let mut g = grad.clone();
        let mut gx = None;
        for i in (0..count).rev() {
            let (w, _) = &self.layers[i];
            let input = if i == 0 { x } else { &saved.hidden[i - 1] };
            let g_now = &g;
            // the weight's gradient `gradᵀ · x`, in w's layout: gemm sums
            // each element over the rows in the order it sums [`Linear`]'s
            // `(xᵀ · grad)ᵀ` (the test holds them equal), and Adam makes
            // no copy of a transposed view; the bias's, the rows' sums
            let weights = || -> Result<Option<(Tensor, Tensor)>> {
                if !tracked {
                    return Ok(None);
                }
                Ok(Some((matmul(&g_now.t()?, input)?, row_sums(g_now)?)))
            };
            let down = || -> Result<Option<Tensor>> {
                if i == 0 {
                    return if input_grad {
                        Ok(Some(matmul(g_now, w)?))
                    } else {
                        Ok(None)
                    };
                }
                Ok(Some(relu_back(g_now, w, &saved.pre[i - 1])?))
            };
            let wants_down = i > 0 || input_grad;
            let (wg, next) = both(self.split && tracked && wants_down, weights, down)?;
            if let Some((gw, gb)) = wg? {
                weight_grads[2 * i] = Some(gw);
                weight_grads[2 * i + 1] = Some(gb);
            }
            match (i, next?) {
                (0, next) => gx = next,
                (_, Some(next)) => g = next,
                (_, None) => candle_core::bail!("mlp-pass: no gradient below layer {i}"),
            }
        }
        if let Some(sink) = &self.sink {
            sink.deposit(weight_grads)?;
        }
        Ok(gx)
    }
}

impl CustomOp2 for MlpPass {
    fn name(&self) -> &'static str {
        "mlp-pass"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        // layer 0's weight is read through the operand candle holds locked
        let (Some(x), Some(w0)) = (f32_slice(s1, l1), f32_slice(s2, l2)) else {
            candle_core::bail!("mlp-pass takes contiguous f32 tensors");
        };
        let (m, _) = l1.shape().dims2()?;
        let y = self.0.forward(x, m, Some(w0))?;
        Ok((CpuStorage::F32(y), Shape::from((m, self.0.outputs()))))
    }

    fn bwd(&self, x: &Tensor, _w0: &Tensor, _y: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        Ok((self.0.backward(x, grad, x.track_op())?, None))
    }
}

/// Two networks' frozen passes on one input (the twin critics in the
/// actor's loss) as one node, output `[2, batch, outputs]`, so that the
/// backward pass runs the two networks' gradients on two threads when
/// `split` (candle's backward visits its nodes one at a time). Each
/// network's arithmetic is [`MlpPass`]'s. The input's gradient is the two
/// networks' sum, the value candle's accumulation of the two separate
/// nodes' gradients gives (`(0 + a) + b`, the same as `0 + (a + b)`); a
/// test holds it equal.
struct PairPass {
    nets: [NetPass; 2],
    split: bool,
}

impl CustomOp1 for PairPass {
    fn name(&self) -> &'static str {
        "mlp-pair-pass"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let Some(x) = f32_slice(storage, layout) else {
            candle_core::bail!("mlp-pair-pass takes a contiguous f32 input");
        };
        let (m, _) = layout.shape().dims2()?;
        let [a, b] = &self.nets;
        let (ya, yb) = both(self.split, || a.forward(x, m, None), || b.forward(x, m, None))?;
        let (mut y, yb) = (ya?, yb?);
        if a.outputs() != b.outputs() || y.len() != yb.len() {
            candle_core::bail!("mlp-pair-pass: networks of {} and {} outputs", a.outputs(), b.outputs());
        }
        y.extend(yb);
        Ok((CpuStorage::F32(y), Shape::from((2, m, a.outputs()))))
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let [a, b] = &self.nets;
        let (ga, gb) = (grad.get(0)?, grad.get(1)?);
        let (da, db) = both(self.split, || a.backward(x, &ga, true), || b.backward(x, &gb, true))?;
        match (da?, db?) {
            (Some(da), Some(db)) => Ok(Some(da.add(&db)?)),
            _ => candle_core::bail!("mlp-pair-pass: a network gave no input gradient"),
        }
    }
}

/// `a()` and `b()`, which share nothing either writes: `b` on a second
/// thread while `a` runs here when `split`, else `a` and then `b`. Each
/// computes what it computes alone, so the results are the same either way.
///
/// The second thread is [`worker`]'s, started once and kept: an update
/// splits about ten times, and spawning a thread for each cost 50 µs here
/// against 8 µs to hand a job to a waiting one (session 38). Where candle's
/// products run on more than one thread (`--threads N`), a scoped thread is
/// spawned as before: rayon would run the products of a job on the worker
/// in the worker's pool of one, not in candle's pool. So it is too where
/// the worker cannot be started.
pub(crate) fn both<A: Send, B: Send>(
    split: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> Result<(A, B)> {
    if !split {
        let ra = a();
        return Ok((ra, b()));
    }
    let pool = if rayon::current_num_threads() == 1 {
        worker()
    } else {
        None
    };
    let Some(pool) = pool else {
        return std::thread::scope(|scope| {
            let other = scope.spawn(b);
            let ra = a();
            let rb = other
                .join()
                .map_err(|_| candle_core::Error::Msg("an update thread panicked".into()))?;
            Ok((ra, rb))
        });
    };
    let mut rb = None;
    let ra = pool.in_place_scope(|scope| {
        scope.spawn(|_| rb = std::panic::catch_unwind(std::panic::AssertUnwindSafe(b)).ok());
        a()
    });
    match rb {
        Some(rb) => Ok((ra, rb)),
        None => candle_core::bail!("an update thread panicked"),
    }
}

/// The one worker thread [`both`] hands its second half to (a rayon pool of
/// one, apart from the pool candle's products use); `None` if the system
/// refused the thread. A job handed to it while it is busy (a `both`
/// inside a `both`) waits for it, and one it hands itself runs on it, so
/// nesting cannot deadlock.
fn worker() -> Option<&'static rayon::ThreadPool> {
    static POOL: std::sync::OnceLock<Option<rayon::ThreadPool>> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(|_| "guidec-update".into())
            .build()
            .ok()
    })
    .as_ref()
}

/// The gradient at a ReLU's input from the one at its output, `h = g · w`
/// (the gradient `g` at the next layer's output through its weight `w`),
/// and the ReLU's input `z`, as candle's backward makes it between two
/// layers: the
/// output's gradient accumulated onto zeros, times the mask `z >= 0` (a
/// NaN masked to 0), accumulated onto zeros again.
fn relu_back(g: &Tensor, w: &Tensor, z: &[f32]) -> Result<Tensor> {
    // the product's values, masked where they lie
    let (mut h, m, n) = match product_values(g, w)? {
        Some(p) => p,
        None => {
            let p = g.matmul(w)?;
            let (m, n) = p.dims2()?;
            (p.flatten_all()?.to_vec1::<f32>()?, m, n)
        }
    };
    if h.len() != z.len() {
        candle_core::bail!("mlp-pass: {} gradients for {} activations", h.len(), z.len());
    }
    for (g, v) in h.iter_mut().zip(z) {
        *g = 0.0 + (0.0 + *g) * if *v >= 0.0 { 1.0 } else { 0.0 };
    }
    Tensor::from_vec(h, (m, n), &Device::Cpu)
}

/// One fully connected layer; `w` is `[out, in]` as in PyTorch.
#[derive(Clone, Debug)]
pub struct Dense {
    pub w: Var,
    pub b: Var,
}

/// A ReLU MLP: `sizes[0]` inputs, `sizes.last()` linear outputs.
///
/// A clone shares the variables and the gradient sink; [`Mlp::deep_clone`]
/// makes new ones.
#[derive(Clone, Debug)]
pub struct Mlp {
    pub layers: Vec<Dense>,
    sink: GradSink,
}

impl Mlp {
    /// PyTorch's default initialisation: weights and biases uniform in
    /// ±1/√fan_in, from `rng`.
    pub fn new(sizes: &[usize], rng: &mut impl Rng) -> Result<Mlp> {
        let mut layers = Vec::new();
        for w in sizes.windows(2) {
            let (i, o) = (w[0], w[1]);
            let k = 1.0 / (i as f32).sqrt();
            let wv: Vec<f32> = (0..i * o).map(|_| rng.random_range(-k..k)).collect();
            let bv: Vec<f32> = (0..o).map(|_| rng.random_range(-k..k)).collect();
            layers.push(Dense {
                w: Var::from_tensor(&Tensor::from_vec(wv, (o, i), &Device::Cpu)?)?,
                b: Var::from_tensor(&Tensor::from_vec(bv, o, &Device::Cpu)?)?,
            });
        }
        Ok(Mlp {
            layers,
            sink: GradSink::default(),
        })
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.layers
            .first()
            .map_or(0, |l| l.w.dims().get(1).copied().unwrap_or(0))
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.layers
            .last()
            .map_or(0, |l| l.w.dims().first().copied().unwrap_or(0))
    }

    /// The pass, its weights constants when `detached`; with `split` the
    /// backward pass of a tracked pass computes each layer's two gradient
    /// products on two threads.
    fn run(&self, x: &Tensor, detached: bool, split: bool) -> Result<Tensor> {
        if let Some(w0) = self.fused_operand(x)? {
            let keep = !detached || x.track_op();
            let op = MlpPass(NetPass::new(self, (!detached).then(|| self.sink.clone()), keep, split));
            let marker = if detached { w0.detach() } else { w0.clone() };
            return x.apply_op2(&marker, op);
        }
        self.run_layers(x, detached)
    }

    /// Layer 0's weight when `x` can take the one-node pass ([`MlpPass`]):
    /// a contiguous `f32` `[batch, inputs]` input, contiguous `f32`
    /// weights, and no `mkl` feature (with it each layer stays candle's
    /// three nodes, its products MKL's).
    fn fused_operand(&self, x: &Tensor) -> Result<Option<&Tensor>> {
        let Some(first) = self.layers.first() else {
            return Ok(None);
        };
        let fits = !cfg!(feature = "mkl")
            && x.rank() == 2
            && x.dim(1)? == self.inputs()
            && x.elem_count() > 0
            && x.is_contiguous()
            && x.dtype() == DType::F32
            && self.layers.iter().all(|l| {
                let (w, b) = (l.w.as_tensor(), l.b.as_tensor());
                w.is_contiguous() && b.is_contiguous() && w.dtype() == DType::F32 && b.dtype() == DType::F32
            });
        Ok(fits.then(|| first.w.as_tensor()))
    }

    /// The pass as one graph node per layer operation ([`linear`],
    /// [`relu`]): the form [`MlpPass`] replaces, kept for the inputs it
    /// does not take and as the reference its test holds it to.
    fn run_layers(&self, x: &Tensor, detached: bool) -> Result<Tensor> {
        let mut h = x.clone();
        let n = self.layers.len();
        for (k, l) in self.layers.iter().enumerate() {
            let (w, b) = if detached {
                (l.w.as_tensor().detach(), l.b.as_tensor().detach())
            } else {
                (l.w.as_tensor().clone(), l.b.as_tensor().clone())
            };
            h = linear(&h, &w, &b)?;
            if k + 1 < n {
                h = relu(&h)?;
            }
        }
        Ok(h)
    }

    /// `x`: `[batch, inputs]` → `[batch, outputs]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, false, false)
    }

    /// [`Mlp::forward`], whose backward pass computes each layer's weight
    /// gradient on a second thread beside the gradient it passes down when
    /// `split` (for a backward pass nothing else runs beside: the actor's
    /// loss). The arithmetic is the same either way.
    pub fn forward_split(&self, x: &Tensor, split: bool) -> Result<Tensor> {
        self.run(x, false, split)
    }

    /// The frozen passes ([`Mlp::forward_frozen`]) of two networks of one
    /// shape on one input, as one graph node whose backward pass runs the
    /// two networks on two threads when `split` ([`PairPass`]); the same
    /// values and input gradient as the two passes.
    pub fn frozen_pair(a: &Mlp, b: &Mlp, x: &Tensor, split: bool) -> Result<(Tensor, Tensor)> {
        let same = a
            .vars()
            .iter()
            .map(|v| v.dims().to_vec())
            .eq(b.vars().iter().map(|v| v.dims().to_vec()));
        if same && a.fused_operand(x)?.is_some() && b.fused_operand(x)?.is_some() {
            let keep = x.track_op();
            let op = PairPass {
                nets: [NetPass::new(a, None, keep, false), NetPass::new(b, None, keep, false)],
                split,
            };
            let out = x.apply_op1(op)?;
            return Ok((out.get(0)?, out.get(1)?));
        }
        Ok((a.forward_frozen(x)?, b.forward_frozen(x)?))
    }

    /// The forward pass with the weights treated as constants: gradients
    /// flow to `x` only (the actor's loss through the critics).
    pub fn forward_detached(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, true, false)
    }

    /// The forward pass with the weights as constants, for a loss whose
    /// gradient flows to `x` only (the actor's loss through the critics,
    /// eq. (9)): [`Mlp::forward_detached`], whose layers ([`linear`])
    /// compute no gradient for a detached weight. candle's own product
    /// computed both operands' gradients even for a detached weight; for
    /// the actor's loss those were a third of the products through the
    /// critics (session 34).
    pub fn forward_frozen(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, true, false)
    }

    /// Every trainable variable.
    pub fn vars(&self) -> Vec<Var> {
        self.layers.iter().flat_map(|l| [l.w.clone(), l.b.clone()]).collect()
    }

    /// Named tensors under `prefix` (`prefix.l0.weight`, …).
    pub fn named(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut v = Vec::new();
        for (i, l) in self.layers.iter().enumerate() {
            v.push((format!("{prefix}.l{i}.weight"), l.w.as_tensor().clone()));
            v.push((format!("{prefix}.l{i}.bias"), l.b.as_tensor().clone()));
        }
        v
    }

    /// Reads the network under `prefix` from `tensors`, checking every
    /// shape: layer `i`'s input must be layer `i-1`'s output.
    pub fn from_named(prefix: &str, tensors: &HashMap<String, Tensor>) -> Result<Mlp> {
        let mut layers = Vec::new();
        let mut prev: Option<usize> = None;
        for i in 0.. {
            let (Some(w), Some(b)) = (
                tensors.get(&format!("{prefix}.l{i}.weight")),
                tensors.get(&format!("{prefix}.l{i}.bias")),
            ) else {
                break;
            };
            let (o, inp) = w.dims2()?;
            if b.dims1()? != o || prev.is_some_and(|p| p != inp) || !(1..=8192).contains(&o) {
                candle_core::bail!("`{prefix}.l{i}`: inconsistent shapes {:?} and {:?}", w.dims(), b.dims());
            }
            prev = Some(o);
            layers.push(Dense {
                w: Var::from_tensor(&w.to_dtype(DType::F32)?)?,
                b: Var::from_tensor(&b.to_dtype(DType::F32)?)?,
            });
        }
        if layers.is_empty() {
            candle_core::bail!("no `{prefix}.l0.weight` / `{prefix}.l0.bias` tensors");
        }
        Ok(Mlp {
            layers,
            sink: GradSink::default(),
        })
    }

    /// An independent copy (new variables with the same values).
    pub fn deep_clone(&self) -> Result<Mlp> {
        let mut layers = Vec::new();
        for l in &self.layers {
            layers.push(Dense {
                w: Var::from_tensor(&l.w.as_tensor().copy()?)?,
                b: Var::from_tensor(&l.b.as_tensor().copy()?)?,
            });
        }
        Ok(Mlp {
            layers,
            sink: GradSink::default(),
        })
    }

    /// Sets every weight to `other`'s (same architecture).
    pub fn copy_from(&self, other: &Mlp) -> Result<()> {
        for (a, b) in self.vars().iter().zip(other.vars()) {
            a.set(&b.as_tensor().copy()?)?;
        }
        Ok(())
    }

    /// Polyak averaging (paper Algorithm 1): θ̄ ← τ θ + (1 − τ) θ̄ for every
    /// weight of `self` (the target) from `source`, in place, with the
    /// arithmetic of candle's `t * (1 − τ) + s * τ` (see [`Polyak`]).
    pub fn polyak_from(&self, source: &Mlp, tau: f64) -> Result<()> {
        let op = Polyak {
            keep: (1.0 - tau) as f32,
            take: tau as f32,
        };
        for (t, s) in self.vars().iter().zip(source.vars()) {
            if t.dims() != s.dims() {
                candle_core::bail!("polyak: shapes {:?} and {:?} differ", t.dims(), s.dims());
            }
            t.as_tensor().inplace_op2(&s.as_tensor().contiguous()?, &op)?;
        }
        Ok(())
    }

    /// A plain-`f32` copy for batch-1 decisions.
    pub fn to_fast(&self) -> Result<FastMlp> {
        let mut layers = Vec::new();
        for l in &self.layers {
            let (o, i) = l.w.dims2()?;
            layers.push(FastLayer {
                w: l.w.as_tensor().flatten_all()?.to_vec1::<f32>()?,
                b: l.b.as_tensor().to_vec1::<f32>()?,
                inputs: i,
                outputs: o,
            });
        }
        Ok(FastMlp { layers })
    }
}

#[derive(Clone, Debug)]
struct FastLayer {
    w: Vec<f32>,
    b: Vec<f32>,
    inputs: usize,
    outputs: usize,
}

/// The MLP in plain rows, for one input at a time.
#[derive(Clone, Debug)]
pub struct FastMlp {
    layers: Vec<FastLayer>,
}

impl FastMlp {
    /// Input width.
    pub fn inputs(&self) -> usize {
        self.layers.first().map_or(0, |l| l.inputs)
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    /// The outputs for one input (`x.len()` must be [`FastMlp::inputs`];
    /// missing inputs read as 0, extra ones are ignored).
    ///
    /// Each output is its bias plus [`dot`] of its weight row with the
    /// layer's input ([`layer_rows`]: on AVX2 four rows at a time, with
    /// the one-row form's bits; a test holds them equal).
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        let mut h: Vec<f32> = x.to_vec();
        let n = self.layers.len();
        for (k, l) in self.layers.iter().enumerate() {
            h.resize(l.inputs, 0.0);
            let mut out = l.b.clone();
            layer_rows(&l.w, &h, &mut out);
            if k + 1 < n {
                for v in out.iter_mut() {
                    *v = v.max(0.0);
                }
            }
            h = out;
        }
        h
    }
}

/// `out[o] += dot(w row o, h)` for every row of `w` (`out.len()` rows of
/// `h.len()` weights): on a CPU with AVX2, four rows at a time in 8-lane
/// registers, each lane the same multiply and add, in the same order, as
/// [`dot`]'s (Rust never fuses a multiply and an add); elsewhere row by
/// row.
fn layer_rows(w: &[f32], h: &[f32], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            unsafe { layer_rows_avx2(w, h, out) };
            return;
        }
    }
    layer_rows_portable(w, h, out);
}

fn layer_rows_portable(w: &[f32], h: &[f32], out: &mut [f32]) {
    let inputs = h.len();
    for (o, acc) in out.iter_mut().enumerate() {
        *acc += dot(&w[o * inputs..(o + 1) * inputs], h);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn layer_rows_avx2(w: &[f32], h: &[f32], out: &mut [f32]) {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_setzero_ps, _mm256_storeu_ps,
    };
    let inputs = h.len();
    let chunks = inputs / 8;
    let lanes = |v: __m256| -> [f32; 8] {
        let mut a = [0f32; 8];
        // SAFETY: `a` holds 8 floats.
        unsafe { _mm256_storeu_ps(a.as_mut_ptr(), v) };
        a
    };
    let mut o = 0;
    while o + 4 <= out.len() {
        let r: [&[f32]; 4] = std::array::from_fn(|j| &w[(o + j) * inputs..(o + j + 1) * inputs]);
        let mut acc = [_mm256_setzero_ps(); 4];
        for c in 0..chunks {
            // SAFETY: c * 8 + 8 <= inputs, the length of h and of each row.
            unsafe {
                let y = _mm256_loadu_ps(h.as_ptr().add(c * 8));
                for j in 0..4 {
                    let x = _mm256_loadu_ps(r[j].as_ptr().add(c * 8));
                    acc[j] = _mm256_add_ps(acc[j], _mm256_mul_ps(x, y));
                }
            }
        }
        for j in 0..4 {
            out[o + j] += dot_finish(&lanes(acc[j]), r[j], h, chunks * 8);
        }
        o += 4;
    }
    for (k, acc) in out.iter_mut().enumerate().skip(o) {
        *acc += dot(&w[k * inputs..(k + 1) * inputs], h);
    }
}

/// A dot product in eight lanes, so the compiler vectorises it.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let chunks = a.len() / 8;
    for c in 0..chunks {
        let (x, y) = (&a[c * 8..c * 8 + 8], &b[c * 8..c * 8 + 8]);
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    dot_finish(&acc, a, b, chunks * 8)
}

/// [`dot`]'s end: the eight lanes summed in order, then the products past
/// the last whole chunk (from `from`) one by one.
#[inline(always)]
fn dot_finish(acc: &[f32; 8], a: &[f32], b: &[f32], from: usize) -> f32 {
    let mut s: f32 = acc.iter().sum();
    for k in from..a.len().min(b.len()) {
        s += a[k] * b[k];
    }
    s
}

/// Adam (Kingma & Ba) without weight decay — SAC's optimiser — over a
/// fixed list of variables, with its moments and step count exposed for
/// checkpoints.
///
/// Each variable's step is one pass over its weights, gradient and moments
/// in place ([`AdamStep`]), with the arithmetic, operation for operation,
/// of the candle tensor expression it replaced (scalars rounded to `f32`
/// as candle's `affine` rounds them, `x · c + 0` where candle adds 0), so
/// the weights are bit for bit those of that expression; a test holds the
/// two equal. The expression made eleven tensors per variable and step.
pub struct Adam {
    vars: Vec<Var>,
    /// The network's sink, when the variables are an [`Mlp`]'s.
    sink: Option<GradSink>,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    pub step: u64,
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Adam {
    /// An optimiser over `vars`, which reads their gradients from candle's
    /// gradient store. For an [`Mlp`]'s weights use [`Adam::for_mlp`]: its
    /// passes leave their gradients in the network's sink instead.
    pub fn new(vars: Vec<Var>, lr: f64) -> Result<Adam> {
        for v in &vars {
            if v.dtype() != DType::F32 {
                candle_core::bail!("adam: a {:?} variable (f32 only)", v.dtype());
            }
        }
        let m = vars.iter().map(|v| vec![0f32; v.elem_count()]).collect();
        let v = vars.iter().map(|v| vec![0f32; v.elem_count()]).collect();
        Ok(Adam {
            vars,
            sink: None,
            m,
            v,
            step: 0,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        })
    }

    /// An optimiser for every weight of `mlp`, which takes the gradients
    /// its passes leave in its sink ([`MlpPass`]).
    pub fn for_mlp(mlp: &Mlp, lr: f64) -> Result<Adam> {
        let mut opt = Adam::new(mlp.vars(), lr)?;
        opt.sink = Some(mlp.sink.clone());
        Ok(opt)
    }

    /// One step down the gradient of `loss`.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        // only this backward pass's gradients count
        if let Some(sink) = &self.sink {
            sink.clear();
        }
        let grads = loss.backward()?;
        self.step += 1;
        let t = self.step as i32;
        let c1 = 1.0 - self.beta1.powi(t);
        let c2 = 1.0 - self.beta2.powi(t);
        let k = AdamConsts {
            beta1: self.beta1 as f32,
            one_minus_beta1: (1.0 - self.beta1) as f32,
            beta2: self.beta2 as f32,
            one_minus_beta2: (1.0 - self.beta2) as f32,
            inv_c1: (1.0 / c1) as f32,
            inv_c2: (1.0 / c2) as f32,
            eps: self.eps as f32,
            lr: self.lr as f32,
        };
        for (i, var) in self.vars.iter().enumerate() {
            let sunk = self.sink.as_ref().and_then(|s| s.take(i));
            let Some(g) = grads.get(var.as_tensor()).or(sunk.as_ref()) else {
                continue;
            };
            let (Some(m), Some(v)) = (self.m.get_mut(i), self.v.get_mut(i)) else {
                continue;
            };
            let op = AdamStep {
                m: RefCell::new(m),
                v: RefCell::new(v),
                k,
            };
            var.as_tensor().inplace_op2(&g.contiguous()?, &op)?;
        }
        Ok(())
    }

    /// The moments under `prefix` (for a checkpoint).
    pub fn named(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for (i, var) in self.vars.iter().enumerate() {
            for (tag, moment) in [("m", &self.m[i]), ("v", &self.v[i])] {
                if let Ok(t) = Tensor::from_slice(moment, var.shape(), &Device::Cpu) {
                    out.push((format!("{prefix}.{tag}{i}"), t));
                }
            }
        }
        out
    }

    /// Restores the moments written by [`Adam::named`].
    pub fn load_named(&mut self, prefix: &str, tensors: &HashMap<String, Tensor>, step: u64) -> Result<()> {
        let mut loaded = Vec::with_capacity(self.vars.len());
        for (i, var) in self.vars.iter().enumerate() {
            let (Some(m), Some(v)) = (
                tensors.get(&format!("{prefix}.m{i}")),
                tensors.get(&format!("{prefix}.v{i}")),
            ) else {
                candle_core::bail!("checkpoint lacks the moments `{prefix}.m{i}`/`{prefix}.v{i}`");
            };
            if m.dims() != var.dims() || v.dims() != var.dims() {
                candle_core::bail!("checkpoint moments `{prefix}.{i}` have the wrong shape");
            }
            let flat = |t: &Tensor| t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>();
            loaded.push((flat(m)?, flat(v)?));
        }
        // nothing changes unless every moment was read
        for (i, (m, v)) in loaded.into_iter().enumerate() {
            self.m[i] = m;
            self.v[i] = v;
        }
        self.step = step;
        Ok(())
    }
}

/// Adam's scalars for one step, each rounded to `f32` as candle rounds a
/// scalar operand.
#[derive(Clone, Copy)]
struct AdamConsts {
    beta1: f32,
    one_minus_beta1: f32,
    beta2: f32,
    one_minus_beta2: f32,
    inv_c1: f32,
    inv_c2: f32,
    eps: f32,
    lr: f32,
}

/// One variable's Adam step, in place on its weights: with g the gradient,
///
/// m ← β₁ m + (1 − β₁) g,  v ← β₂ v + (1 − β₂) g²,
/// w ← w − lr · (m / c₁) / (√(v / c₂) + ε),  c_i = 1 − β_iᵗ,
///
/// each product by a scalar followed by `+ 0` as in candle's `affine`
/// (it turns a −0 into +0), so the result is the tensor expression's.
struct AdamStep<'a> {
    m: RefCell<&'a mut Vec<f32>>,
    v: RefCell<&'a mut Vec<f32>>,
    k: AdamConsts,
}

impl InplaceOp2 for AdamStep<'_> {
    fn name(&self) -> &'static str {
        "adam-step"
    }

    fn cpu_fwd(&self, s1: &mut CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<()> {
        let (Some(w), Some(g)) = (f32_slice_mut(s1, l1), f32_slice(s2, l2)) else {
            candle_core::bail!("adam-step takes contiguous f32 weights and gradient");
        };
        let (mut m, mut v) = (self.m.borrow_mut(), self.v.borrow_mut());
        if g.len() != w.len() || m.len() != w.len() || v.len() != w.len() {
            candle_core::bail!(
                "adam-step: {} weights, {} gradients, {} moments",
                w.len(),
                g.len(),
                m.len()
            );
        }
        let k = self.k;
        for (((w, g), m), v) in w.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            *m = (*m * k.beta1 + 0.0) + (g * k.one_minus_beta1 + 0.0);
            *v = (*v * k.beta2 + 0.0) + ((g * g) * k.one_minus_beta2 + 0.0);
            let denom = (*v * k.inv_c2 + 0.0).sqrt() * 1.0 + k.eps;
            let update = (*m * k.inv_c1 + 0.0) / denom;
            *w -= update * k.lr + 0.0;
        }
        Ok(())
    }
}

/// A target's Polyak step in place: θ̄ ← (θ̄ (1 − τ) + 0) + (θ τ + 0), the
/// arithmetic of candle's `t * (1 − τ) + s * τ`.
struct Polyak {
    keep: f32,
    take: f32,
}

impl InplaceOp2 for Polyak {
    fn name(&self) -> &'static str {
        "polyak"
    }

    fn cpu_fwd(&self, s1: &mut CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<()> {
        let (Some(t), Some(s)) = (f32_slice_mut(s1, l1), f32_slice(s2, l2)) else {
            candle_core::bail!("polyak takes contiguous f32 targets and source");
        };
        if t.len() != s.len() {
            candle_core::bail!("polyak: {} targets, {} sources", t.len(), s.len());
        }
        for (t, s) in t.iter_mut().zip(s) {
            *t = (*t * self.keep + 0.0) + (s * self.take + 0.0);
        }
        Ok(())
    }
}

/// Every element's bit pattern, for tests that hold two computations
/// equal bit for bit.
#[cfg(test)]
pub(crate) fn bits(t: &Tensor) -> Vec<u32> {
    t.flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
        .into_iter()
        .map(f32::to_bits)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The unzeroed product is candle's `matmul` bit for bit: plain and
    /// transposed operands (the backward pass's `g · w` and `gᵀ · x`), a
    /// row of a larger tensor (an offset into its storage), the shapes
    /// that take gemm's matrix-vector and vector paths, k = 0 and an
    /// empty result; written into a buffer of NaNs, an element gemm did
    /// not write or read before writing would show. Operands that read
    /// past their storage are refused, not read.
    #[test]
    fn the_unzeroed_product_is_candles_matmul() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut draw = |len: usize| -> Vec<f32> { (0..len).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect() };
        let dev = Device::Cpu;
        for (m, k, n) in [
            (256, 256, 256),
            (256, 41, 256),
            (7, 5, 3),
            (1, 13, 32),
            (33, 1, 17),
            (9, 16, 1),
            (1, 1, 1),
        ] {
            let a = Tensor::from_vec(draw(m * k), (m, k), &dev).unwrap();
            let b = Tensor::from_vec(draw(k * n), (k, n), &dev).unwrap();
            let theirs = bits(&a.matmul(&b).unwrap());
            assert_eq!(bits(&matmul(&a, &b).unwrap()), theirs, "{m}x{k}x{n}");
            // into a buffer of NaNs: every element is written, none read
            let (av, bv) = (
                a.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                b.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            );
            let mut dst = vec![f32::NAN; m * n];
            gemm_into((m, n, k), &av, (k, 1), &bv, (n, 1), &mut dst).unwrap();
            assert_eq!(
                dst.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                theirs,
                "{m}x{k}x{n}"
            );
            // transposed views, as the backward pass takes them
            let at = Tensor::from_vec(draw(k * m), (k, m), &dev).unwrap().t().unwrap();
            let bt = Tensor::from_vec(draw(n * k), (n, k), &dev).unwrap().t().unwrap();
            for (x, y) in [(&at, &b), (&a, &bt), (&at, &bt)] {
                assert_eq!(bits(&matmul(x, y).unwrap()), bits(&x.matmul(y).unwrap()), "{m}x{k}x{n}");
            }
            // one slice of a stacked tensor starts at an offset
            let stacked = Tensor::from_vec(draw(2 * m * k), (2, m, k), &dev).unwrap();
            let second = stacked.get(1).unwrap();
            assert_eq!(bits(&matmul(&second, &b).unwrap()), bits(&second.matmul(&b).unwrap()));
        }
        // k = 0 and an empty result: zeros, as candle gives
        let (e0, e1) = (
            Tensor::zeros((4, 0), DType::F32, &dev).unwrap(),
            Tensor::zeros((0, 3), DType::F32, &dev).unwrap(),
        );
        assert_eq!(bits(&matmul(&e0, &e1).unwrap()), bits(&e0.matmul(&e1).unwrap()));
        assert_eq!(matmul(&e0, &e1).unwrap().dims(), &[4, 3]);
        let mut dst = vec![f32::NAN; 5];
        gemm_into((4, 3, 0), &[], (0, 1), &[], (3, 1), &mut dst).unwrap();
        assert_eq!(dst, vec![0f32; 12]);
        let (f0, f1) = (
            Tensor::zeros((0, 2), DType::F32, &dev).unwrap(),
            Tensor::zeros((2, 5), DType::F32, &dev).unwrap(),
        );
        assert_eq!(matmul(&f0, &f1).unwrap().dims(), &[0, 5]);
        // other dtypes and ranks go to candle's matmul
        let d = Tensor::from_vec(draw(6), (2, 3), &dev)
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap();
        let e = Tensor::from_vec(draw(6), (3, 2), &dev)
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap();
        assert_eq!(
            matmul(&d, &e).unwrap().to_vec2::<f64>().unwrap(),
            d.matmul(&e).unwrap().to_vec2::<f64>().unwrap()
        );
        // mismatched shapes are candle's error, operands too short refused
        let bad = Tensor::from_vec(draw(6), (2, 3), &dev).unwrap();
        assert!(matmul(&bad, &bad).is_err());
        assert!(gemm_fresh((2, 2, 3), &[0.0; 5], (3, 1), &[0.0; 6], (2, 1)).is_err());
        assert!(gemm_fresh((2, 2, 3), &[0.0; 6], (3, 1), &[0.0; 5], (2, 1)).is_err());
    }

    /// The bias op is candle's broadcast_add bit for bit, value and both
    /// gradients, and gives a detached bias none.
    #[test]
    fn the_bias_add_is_broadcast_add_with_the_same_gradients() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect() };
        let h = Var::from_vec(draw(7 * 5), (7, 5), &Device::Cpu).unwrap();
        let b = Var::from_vec(draw(5), 5, &Device::Cpu).unwrap();
        let w = Tensor::from_vec(draw(7 * 5), (7, 5), &Device::Cpu).unwrap();
        let ours = add_bias(h.as_tensor(), b.as_tensor()).unwrap();
        let theirs = h.as_tensor().broadcast_add(b.as_tensor()).unwrap();
        assert_eq!(bits(&ours), bits(&theirs));
        // a weighted sum, so each element's gradient differs
        let loss = |y: &Tensor| (y * &w).unwrap().sqr().unwrap().sum_all().unwrap();
        let go = loss(&ours).backward().unwrap();
        let gt = loss(&theirs).backward().unwrap();
        assert_eq!(bits(go.get(&h).unwrap()), bits(gt.get(&h).unwrap()));
        assert_eq!(bits(go.get(&b).unwrap()), bits(gt.get(&b).unwrap()));
        // detached: the input still gets its gradient, the bias none
        let bd = b.as_tensor().detach();
        let gd = loss(&add_bias(h.as_tensor(), &bd).unwrap()).backward().unwrap();
        assert_eq!(bits(gd.get(&h).unwrap()), bits(gt.get(&h).unwrap()));
        assert!(gd.get(&bd).is_none() && gd.get(&b).is_none());
        // shapes it does not take go to broadcast_add
        let col = Tensor::from_vec(draw(7), (7, 1), &Device::Cpu).unwrap();
        let y = add_bias(h.as_tensor(), &col).unwrap();
        assert_eq!(bits(&y), bits(&h.as_tensor().broadcast_add(&col).unwrap()));
    }

    /// The one-node layer is candle's three-node `x · wᵀ + b` bit for bit:
    /// value and the gradients of x, w and b, at the shapes the learners
    /// use and at odd ones; with detached weights only x gets a gradient.
    #[test]
    fn the_linear_op_is_the_three_node_layer_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for (m, k, n) in [(7, 5, 3), (256, 41, 256), (256, 256, 6), (1, 13, 32), (33, 256, 17)] {
            let mut draw = |len: usize| -> Vec<f32> { (0..len).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect() };
            let x = Var::from_vec(draw(m * k), (m, k), &Device::Cpu).unwrap();
            let w = Var::from_vec(draw(n * k), (n, k), &Device::Cpu).unwrap();
            let b = Var::from_vec(draw(n), n, &Device::Cpu).unwrap();
            let c = Tensor::from_vec(draw(m * n), (m, n), &Device::Cpu).unwrap();
            let three = |x: &Tensor, w: &Tensor, b: &Tensor| add_bias(&x.matmul(&w.t().unwrap()).unwrap(), b).unwrap();
            let ours = linear(x.as_tensor(), w.as_tensor(), b.as_tensor()).unwrap();
            let theirs = three(x.as_tensor(), w.as_tensor(), b.as_tensor());
            assert_eq!(bits(&ours), bits(&theirs), "{m}x{k}x{n}");
            let loss = |y: &Tensor| (relu(y).unwrap() * &c).unwrap().sqr().unwrap().sum_all().unwrap();
            let go = loss(&ours).backward().unwrap();
            let gt = loss(&theirs).backward().unwrap();
            for v in [&x, &w, &b] {
                assert_eq!(bits(go.get(v).unwrap()), bits(gt.get(v).unwrap()), "{m}x{k}x{n}");
            }
            // detached weights: the input's gradient only
            let (wd, bd) = (w.as_tensor().detach(), b.as_tensor().detach());
            let gd = loss(&linear(x.as_tensor(), &wd, &bd).unwrap()).backward().unwrap();
            assert_eq!(bits(gd.get(&x).unwrap()), bits(gt.get(&x).unwrap()));
            assert!(gd.get(&wd).is_none() && gd.get(&bd).is_none() && gd.get(&w).is_none());
        }
        // a non-contiguous input takes the three-node form (gemm's result
        // depends on the operands' strides, so it is compared with that
        // form on the same view, and with the contiguous input's values)
        let x = Tensor::from_vec((0..12).map(|i| i as f32 * 0.1).collect(), (4, 3), &Device::Cpu).unwrap();
        let w = Tensor::from_vec((0..12).map(|i| i as f32 * -0.2).collect(), (4, 3), &Device::Cpu).unwrap();
        let b = Tensor::from_vec(vec![0.5f32, -1.0, 2.0, 0.0], 4, &Device::Cpu).unwrap();
        let xt = x.t().unwrap().contiguous().unwrap().t().unwrap();
        assert!(!xt.is_contiguous());
        let strided = linear(&xt, &w, &b).unwrap();
        assert_eq!(
            bits(&strided),
            bits(&add_bias(&xt.matmul(&w.t().unwrap()).unwrap(), &b).unwrap())
        );
        let dense = linear(&x, &w, &b)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for (a, b) in strided
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
            .iter()
            .zip(&dense)
        {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    /// The one-node pass is the per-layer graph bit for bit: output, the
    /// input's gradient and every weight's (from the sink against candle's
    /// gradient store), tracked and frozen, at the learners' shapes and at
    /// odd ones, with exact zeros (both signs) before a ReLU.
    #[test]
    fn the_one_node_pass_is_the_layer_graph_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (batch, sizes) in [
            (7usize, vec![5usize, 9, 4]),
            (256, vec![41, 256, 256, 2]),
            (256, vec![39, 128, 128, 6]),
            (1, vec![13, 32, 32, 6]),
            (33, vec![3, 17, 1]),
            // more rows than gemm's depth block: the weight products'
            // sums run over several blocks
            (1500, vec![7, 40, 3]),
        ] {
            let net = Mlp::new(&sizes, &mut rng).unwrap();
            // a unit whose pre-activation is exactly 0 (+0 and −0) on
            // every row: zero weights, then a bias of ±0
            let (o, i) = net.layers[0].w.dims2().unwrap();
            let mut w0 = net.layers[0]
                .w
                .as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let mut b0 = net.layers[0].b.as_tensor().to_vec1::<f32>().unwrap();
            w0[..2 * i].iter_mut().for_each(|v| *v = 0.0);
            (b0[0], b0[1.min(o - 1)]) = (0.0, -0.0);
            net.layers[0]
                .w
                .set(&Tensor::from_vec(w0, (o, i), &Device::Cpu).unwrap())
                .unwrap();
            net.layers[0]
                .b
                .set(&Tensor::from_vec(b0, o, &Device::Cpu).unwrap())
                .unwrap();
            let n_out = *sizes.last().unwrap();
            let mut draw = |len: usize| -> Vec<f32> { (0..len).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect() };
            let x = Var::from_vec(draw(batch * sizes[0]), (batch, sizes[0]), &Device::Cpu).unwrap();
            let c = Tensor::from_vec(draw(batch * n_out), (batch, n_out), &Device::Cpu).unwrap();
            let loss = |y: &Tensor| (y * &c).unwrap().sqr().unwrap().sum_all().unwrap();
            let tag = format!("{batch} x {sizes:?}");
            // tracked, the input data (the critics' loss) and tracked
            for input in [x.as_tensor().detach(), x.as_tensor().clone()] {
                let ours = net.forward(&input).unwrap();
                let theirs = net.run_layers(&input, false).unwrap();
                assert_eq!(bits(&ours), bits(&theirs), "{tag}");
                net.sink.clear();
                let go = loss(&ours).backward().unwrap();
                let gt = loss(&theirs).backward().unwrap();
                for (k, v) in net.vars().iter().enumerate() {
                    assert!(go.get(v).is_none(), "{tag}: a weight gradient in the store");
                    // candle's store holds `0 + g`, which turns a −0 of
                    // a one-row product into +0; Adam cannot tell them
                    // apart (see the next test), so compare `g + 0`
                    let sunk = (net.sink.take(k).unwrap() + 0.0).unwrap();
                    assert_eq!(bits(&sunk), bits(gt.get(v).unwrap()), "{tag} var {k}");
                }
                match (go.get(&x), gt.get(&x)) {
                    (Some(a), Some(b)) => assert_eq!(bits(a), bits(b), "{tag}"),
                    (None, None) => assert!(!input.track_op()),
                    _ => panic!("{tag}: one form has an input gradient"),
                }
            }
            // frozen: the input's gradient, nothing for the weights
            net.sink.clear();
            let ours = net.forward_frozen(x.as_tensor()).unwrap();
            let theirs = net.run_layers(x.as_tensor(), true).unwrap();
            assert_eq!(bits(&ours), bits(&theirs), "{tag}");
            let go = loss(&ours).backward().unwrap();
            let gt = loss(&theirs).backward().unwrap();
            assert_eq!(bits(go.get(&x).unwrap()), bits(gt.get(&x).unwrap()), "{tag}");
            assert!(net.vars().iter().all(|v| go.get(v).is_none()));
            assert!((0..net.vars().len()).all(|k| net.sink.take(k).is_none()));
            // nothing tracks: no node, nothing kept
            let y = net.forward_detached(&x.as_tensor().detach()).unwrap();
            assert!(!y.track_op());
            assert_eq!(bits(&y), bits(&theirs));
        }
    }

    /// The split backward pass and the frozen pair are the one-thread
    /// passes bit for bit: weight gradients, the input's gradient through
    /// the twin minimum of the actor's loss, and the pair's values.
    #[test]
    fn split_and_paired_passes_equal_the_one_thread_passes() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        for (batch, sizes) in [(256usize, vec![41usize, 256, 256, 2]), (9, vec![5, 12, 12, 3])] {
            let actor = Mlp::new(&sizes, &mut rng).unwrap();
            let (q1, q2) = (Mlp::new(&sizes, &mut rng).unwrap(), Mlp::new(&sizes, &mut rng).unwrap());
            let mut draw = |len: usize| -> Vec<f32> { (0..len).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect() };
            let x = Var::from_vec(draw(batch * sizes[0]), (batch, sizes[0]), &Device::Cpu).unwrap();
            let c = Tensor::from_vec(draw(batch * sizes[3]), (batch, sizes[3]), &Device::Cpu).unwrap();
            // tracked: the sink's gradients are the same, split or not
            let mut want = Vec::new();
            for split in [false, true] {
                actor.sink.clear();
                let y = actor.forward_split(x.as_tensor(), split).unwrap();
                let g = (&y * &c).unwrap().sqr().unwrap().sum_all().unwrap().backward().unwrap();
                let got: Vec<Vec<u32>> = (0..actor.vars().len())
                    .map(|k| bits(&actor.sink.take(k).unwrap()))
                    .chain([bits(g.get(&x).unwrap())])
                    .collect();
                if split {
                    assert_eq!(got, want, "{batch} x {sizes:?}");
                }
                want = got;
            }
            // the pair: values, and the gradient at x through their minimum
            let loss = |v1: &Tensor, v2: &Tensor| (v1.minimum(v2).unwrap() * &c).unwrap().sum_all().unwrap();
            let (a1, a2) = (
                q1.forward_frozen(x.as_tensor()).unwrap(),
                q2.forward_frozen(x.as_tensor()).unwrap(),
            );
            let ga = loss(&a1, &a2).backward().unwrap();
            for split in [false, true] {
                let (p1, p2) = Mlp::frozen_pair(&q1, &q2, x.as_tensor(), split).unwrap();
                assert_eq!((bits(&p1), bits(&p2)), (bits(&a1), bits(&a2)), "{batch} x {sizes:?}");
                let gp = loss(&p1, &p2).backward().unwrap();
                assert_eq!(
                    bits(gp.get(&x).unwrap()),
                    bits(ga.get(&x).unwrap()),
                    "{batch} x {sizes:?}"
                );
                assert!(q1.vars().iter().chain(&q2.vars()).all(|v| gp.get(v).is_none()));
            }
        }
        // networks of different shapes take the two separate passes
        let (a, b) = (
            Mlp::new(&[4, 8, 2], &mut rng).unwrap(),
            Mlp::new(&[4, 6, 2], &mut rng).unwrap(),
        );
        let x = Tensor::ones((3, 4), DType::F32, &Device::Cpu).unwrap();
        let (p1, p2) = Mlp::frozen_pair(&a, &b, &x, true).unwrap();
        assert_eq!(bits(&p1), bits(&a.forward_frozen(&x).unwrap()));
        assert_eq!(bits(&p2), bits(&b.forward_frozen(&x).unwrap()));
    }

    /// Adam on a network takes its gradients from the sink: a step is the
    /// per-layer graph's step, two passes in one loss add up, and only the
    /// last backward pass's gradients count.
    #[test]
    fn adam_on_a_network_steps_as_on_the_layer_graph() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let ours = Mlp::new(&[6, 16, 16, 3], &mut rng).unwrap();
        let theirs = ours.deep_clone().unwrap();
        let mut opt_ours = Adam::for_mlp(&ours, 1e-2).unwrap();
        let mut opt_theirs = Adam::new(theirs.vars(), 1e-2).unwrap();
        let x0: Vec<f32> = (0..8 * 6).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        let x = Tensor::from_vec(x0, (8, 6), &Device::Cpu).unwrap();
        for step in 0..6 {
            // one row every other step: its weight gradients hold −0s
            let x = if step % 2 == 0 {
                x.clone()
            } else {
                x.narrow(0, step, 1).unwrap()
            };
            // an unused pass's backward must not leak into the step
            ours.forward(&x).unwrap().sum_all().unwrap().backward().unwrap();
            opt_ours
                .backward_step(&ours.forward(&x).unwrap().sqr().unwrap().mean_all().unwrap())
                .unwrap();
            opt_theirs
                .backward_step(&theirs.run_layers(&x, false).unwrap().sqr().unwrap().mean_all().unwrap())
                .unwrap();
            for (a, b) in ours.vars().iter().zip(theirs.vars()) {
                assert_eq!(bits(a.as_tensor()), bits(b.as_tensor()), "step {step}");
            }
        }
        // two tracked passes in one loss: the gradients of both
        let x2 = (&x * 0.5).unwrap();
        let two = |net: &Mlp, one: bool| {
            let pass = |x: &Tensor| if one { net.forward(x) } else { net.run_layers(x, false) };
            (pass(&x).unwrap().sum_all().unwrap() + pass(&x2).unwrap().sqr().unwrap().sum_all().unwrap()).unwrap()
        };
        ours.sink.clear();
        two(&ours, true).backward().unwrap();
        let gt = two(&theirs, false).backward().unwrap();
        for (k, v) in theirs.vars().iter().enumerate() {
            let a = ours
                .sink
                .take(k)
                .unwrap()
                .contiguous()
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let b = gt.get(v).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            for (p, q) in a.iter().zip(&b) {
                assert!((p - q).abs() <= 1e-5 * (1.0 + q.abs()), "var {k}: {p} vs {q}");
            }
        }
    }

    /// The relu op is candle's relu bit for bit, value and gradient, at
    /// exact zeros of both signs and at a NaN too.
    #[test]
    fn the_relu_op_is_candles_relu_with_the_same_gradient() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut x0: Vec<f32> = (0..6 * 9).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        x0[3] = 0.0;
        x0[7] = -0.0;
        x0[11] = f32::NAN;
        let x = Var::from_vec(x0, (6, 9), &Device::Cpu).unwrap();
        let w0: Vec<f32> = (0..6 * 9).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        let w = Tensor::from_vec(w0, (6, 9), &Device::Cpu).unwrap();
        let ours = relu(x.as_tensor()).unwrap();
        let theirs = x.as_tensor().relu().unwrap();
        assert_eq!(bits(&ours), bits(&theirs));
        // a weighted loss, with negative gradients (−0 products) and the
        // NaN kept out of the loss so the gradient stays finite elsewhere
        let loss = |y: &Tensor| (y.minimum(1e6).unwrap() * &w).unwrap().sum_all().unwrap();
        let go = loss(&ours).backward().unwrap();
        let gt = loss(&theirs).backward().unwrap();
        assert_eq!(bits(go.get(&x).unwrap()), bits(gt.get(&x).unwrap()));
        // a non-contiguous input takes candle's own relu
        let xt = x.as_tensor().t().unwrap();
        assert_eq!(bits(&relu(&xt).unwrap()), bits(&xt.relu().unwrap()));
    }

    /// The in-place Adam step leaves the weights and moments bit for bit
    /// where the tensor expression it replaced leaves them, over many
    /// steps, and the moments survive a checkpoint round trip.
    #[test]
    fn the_in_place_adam_is_the_tensor_expression_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let init: Vec<f32> = (0..40).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        let target: Vec<f32> = (0..40).map(|_| rng.random::<f32>() * 4.0 - 2.0).collect();
        let target = Tensor::from_vec(target, (8, 5), &Device::Cpu).unwrap();
        let ours = Var::from_vec(init.clone(), (8, 5), &Device::Cpu).unwrap();
        let theirs = Var::from_vec(init, (8, 5), &Device::Cpu).unwrap();
        let mut opt = Adam::new(vec![ours.clone()], 3e-3).unwrap();
        let (b1, b2, eps, lr) = (opt.beta1, opt.beta2, opt.eps, opt.lr);
        let mut m = theirs.zeros_like().unwrap();
        let mut v = theirs.zeros_like().unwrap();
        let loss = |x: &Tensor| (x - &target).unwrap().sqr().unwrap().sqr().unwrap().mean_all().unwrap();
        for t in 1..=60 {
            opt.backward_step(&loss(ours.as_tensor())).unwrap();
            // the expression of sessions 1–34
            let grads = loss(theirs.as_tensor()).backward().unwrap();
            let g = grads.get(theirs.as_tensor()).unwrap();
            let (c1, c2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
            m = ((&m * b1).unwrap() + (g * (1.0 - b1)).unwrap()).unwrap();
            v = ((&v * b2).unwrap() + (g.sqr().unwrap() * (1.0 - b2)).unwrap()).unwrap();
            let denom = ((&v / c2).unwrap().sqrt().unwrap() + eps).unwrap();
            let update = ((&m / c1).unwrap() / denom).unwrap();
            theirs
                .set(&(theirs.as_tensor() - (update * lr).unwrap()).unwrap())
                .unwrap();
            assert_eq!(bits(ours.as_tensor()), bits(theirs.as_tensor()), "step {t}");
        }
        let named: HashMap<String, Tensor> = opt.named("a").into_iter().collect();
        assert_eq!(bits(&named["a.m0"]), bits(&m));
        assert_eq!(bits(&named["a.v0"]), bits(&v));
        // a restored optimiser takes the next step exactly as this one
        let copy = Var::from_tensor(&ours.as_tensor().copy().unwrap()).unwrap();
        let mut resumed = Adam::new(vec![copy.clone()], 3e-3).unwrap();
        resumed.load_named("a", &named, opt.step).unwrap();
        opt.backward_step(&loss(ours.as_tensor())).unwrap();
        resumed.backward_step(&loss(copy.as_tensor())).unwrap();
        assert_eq!(bits(ours.as_tensor()), bits(copy.as_tensor()));
        // a checkpoint of the wrong shape is refused and changes nothing
        let mut wrong = named.clone();
        wrong.insert("a.v0".into(), Tensor::zeros((5, 8), DType::F32, &Device::Cpu).unwrap());
        let before = resumed.named("a");
        assert!(resumed.load_named("a", &wrong, 99).is_err());
        assert_eq!(resumed.step, opt.step);
        for ((_, a), (_, b)) in before.iter().zip(resumed.named("a")) {
            assert_eq!(bits(a), bits(&b));
        }
    }

    /// The in-place Polyak step is candle's `t (1 − τ) + s τ` bit for bit.
    #[test]
    fn the_in_place_polyak_is_the_tensor_expression_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let a = Mlp::new(&[5, 16, 3], &mut rng).unwrap();
        let b = Mlp::new(&[5, 16, 3], &mut rng).unwrap();
        let tau = 0.005;
        let want: Vec<Vec<u32>> = b
            .vars()
            .iter()
            .zip(a.vars())
            .map(|(t, s)| bits(&((t.as_tensor() * (1.0 - tau)).unwrap() + (s.as_tensor() * tau).unwrap()).unwrap()))
            .collect();
        b.polyak_from(&a, tau).unwrap();
        let got: Vec<Vec<u32>> = b.vars().iter().map(|t| bits(t.as_tensor())).collect();
        assert_eq!(got, want);
        // different architectures are refused
        let c = Mlp::new(&[5, 8, 3], &mut rng).unwrap();
        assert!(b.polyak_from(&c, tau).is_err());
    }

    /// The frozen pass is the detached pass bit for bit, value and
    /// gradient to the input, and gives the weights no gradient.
    #[test]
    fn the_frozen_forward_is_the_detached_one_without_weight_gradients() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let net = Mlp::new(&[6, 32, 32, 3], &mut rng).unwrap();
        let x0: Vec<f32> = (0..60).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        let x = Var::from_vec(x0, (10, 6), &Device::Cpu).unwrap();
        let d = net.forward_detached(x.as_tensor()).unwrap();
        let f = net.forward_frozen(x.as_tensor()).unwrap();
        assert_eq!(bits(&d), bits(&f));
        // a loss through both: the same gradient at x
        let loss = |y: &Tensor| (y.sqr().unwrap().sum_all().unwrap() * 0.5).unwrap();
        let gd = loss(&d).backward().unwrap();
        let gf = loss(&f).backward().unwrap();
        assert_eq!(bits(gd.get(&x).unwrap()), bits(gf.get(&x).unwrap()));
        // the frozen pass reaches no weight; the detached one computes
        // gradients for the detached copies, which nothing reads
        for v in net.vars() {
            assert!(gf.get(&v).is_none());
        }
        // a non-contiguous input takes candle's own product, same values
        let xt = x.as_tensor().t().unwrap().contiguous().unwrap().t().unwrap();
        assert!(!xt.is_contiguous());
        assert_eq!(bits(&net.forward_frozen(&xt).unwrap()), bits(&f));
    }

    #[test]
    fn fast_forward_equals_candle_forward() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mlp = Mlp::new(&[13, 32, 32, 6], &mut rng).unwrap();
        let x: Vec<f32> = (0..13).map(|i| (i as f32 * 0.37).sin()).collect();
        let t = Tensor::from_vec(x.clone(), (1, 13), &Device::Cpu).unwrap();
        let want = mlp
            .forward(&t)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let got = mlp.to_fast().unwrap().forward(&x);
        assert_eq!(want.len(), got.len());
        for (a, b) in want.iter().zip(&got) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    /// The four-row AVX2 layer loop gives every output the bits of the
    /// one-row form it replaced (bias plus [`dot`] of the row), on widths
    /// with and without a whole chunk of 8 inputs or a whole quad of rows;
    /// so `guidec run` and `guidec eval` decide exactly as before.
    #[test]
    fn the_four_row_layer_loop_is_the_one_row_loop_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (inputs, outputs) in [
            (39, 128),
            (42, 256),
            (256, 6),
            (7, 3),
            (8, 4),
            (17, 9),
            (1, 1),
            (256, 258),
        ] {
            let w: Vec<f32> = (0..inputs * outputs).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
            let h: Vec<f32> = (0..inputs).map(|_| rng.random::<f32>() * 4.0 - 2.0).collect();
            let b: Vec<f32> = (0..outputs).map(|_| rng.random::<f32>() - 0.5).collect();
            let mut want = b.clone();
            for (o, acc) in want.iter_mut().enumerate() {
                *acc += dot(&w[o * inputs..(o + 1) * inputs], &h);
            }
            let mut got = b.clone();
            layer_rows(&w, &h, &mut got);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got), bits(&want), "{inputs} → {outputs}");
        }
    }

    #[test]
    fn polyak_moves_the_target_by_tau() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let a = Mlp::new(&[2, 3, 1], &mut rng).unwrap();
        let b = Mlp::new(&[2, 3, 1], &mut rng).unwrap();
        let before_t = b.layers[0]
            .w
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let src = a.layers[0]
            .w
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        b.polyak_from(&a, 0.25).unwrap();
        let after = b.layers[0]
            .w
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for ((t, s), n) in before_t.iter().zip(&src).zip(&after) {
            assert!((n - (0.75 * t + 0.25 * s)).abs() < 1e-6);
        }
        // τ = 1 copies, τ = 0 keeps
        b.polyak_from(&a, 1.0).unwrap();
        assert_eq!(
            b.layers[1].b.as_tensor().to_vec1::<f32>().unwrap(),
            a.layers[1].b.as_tensor().to_vec1::<f32>().unwrap()
        );
    }

    #[test]
    fn save_load_round_trip_and_bad_shapes() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = Mlp::new(&[4, 8, 2], &mut rng).unwrap();
        let named: HashMap<String, Tensor> = a.named("actor").into_iter().collect();
        let b = Mlp::from_named("actor", &named).unwrap();
        assert_eq!((b.inputs(), b.outputs()), (4, 2));
        let mut broken = named.clone();
        broken.insert(
            "actor.l1.weight".into(),
            Tensor::zeros((2, 7), DType::F32, &Device::Cpu).unwrap(),
        );
        assert!(Mlp::from_named("actor", &broken).is_err());
        assert!(Mlp::from_named("critic", &named).is_err());
    }

    #[test]
    fn adam_descends_a_quadratic() {
        let x = Var::from_tensor(&Tensor::new(&[3.0f32, -2.0], &Device::Cpu).unwrap()).unwrap();
        let mut opt = Adam::new(vec![x.clone()], 0.1).unwrap();
        for _ in 0..200 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            opt.backward_step(&loss).unwrap();
        }
        for v in x.as_tensor().to_vec1::<f32>().unwrap() {
            assert!(v.abs() < 0.05, "{v}");
        }
    }
}
