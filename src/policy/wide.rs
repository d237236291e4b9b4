//! The large `f32` products of training on AVX-512, with the bits gemm's
//! AVX2 kernels give.
//!
//! gemm (0.19) picks its AVX2 + FMA kernels at run time unless it is built
//! with its `x86-v4` feature (our opt-in `avx512`), and we keep them
//! because its AVX-512 kernels change trained weights. They change them
//! through gemm's small-product paths only: the horizontal kernel
//! (`m · n ≤ 256`, dot products reduced across lanes), `gevv` (`k ≤ 2`) and
//! the matrix-vector paths (`m` or `n` of 1) sum across vector lanes, so
//! their order depends on the lanes' width. Its main path, which every
//! other product takes, gives each element of the result the same chain
//! whatever the width: an accumulator from +0, one fused multiply-add per
//! step of the inner dimension in ascending order, the one block that a
//! `k` of at most 512 makes (gemm-common's `kernel_params`), and the
//! result stored times `beta` = 1 (gemm-common's `microkernel!`).
//!
//! [`product`] computes that chain sixteen lanes at a time, for the
//! products that are sure to take gemm's main path and large enough to
//! gain ([`applies`]), on CPUs with AVX-512F. A fused multiply-add is
//! rounded once whatever the register's width, so each element is
//! gemm's, bit for bit, on any machine: trained weights do not depend on
//! whether this runs. A test holds it to gemm's result, bit for bit, over
//! shapes, strides and values of every sign and size; the short training
//! runs of session 35's check are sha256-equal with it.

use std::cell::RefCell;

/// The rows of the result one micro-block computes.
const MR: usize = 12;
/// The columns of the result one micro-block computes: two registers of
/// sixteen lanes.
const NR: usize = 32;

/// The most `k` for which gemm sums in one block (its `kernel_params`
/// takes `kc = k` up to 512), so that an element's chain is unbroken.
const MAX_K: usize = 512;

/// Below this many multiply-adds a product stays with gemm: packing costs
/// more than the wider registers gain.
const MIN_WORK: usize = 16 * 1024;

/// Whether [`product`] computes `[m, k] · [k, n]`: the CPU has AVX-512F,
/// and the shape takes gemm's main path (`m, n ≥ 2`, `m · n > 256`,
/// `3 ≤ k ≤ 512`), with enough work to gain.
pub(crate) fn applies(m: usize, n: usize, k: usize) -> bool {
    m >= 2 && n >= 2 && m * n > 256 && (3..=MAX_K).contains(&k) && m * n * k >= MIN_WORK && has_avx512f()
}

#[cfg(target_arch = "x86_64")]
fn has_avx512f() -> bool {
    use std::sync::OnceLock;
    static HAS: OnceLock<bool> = OnceLock::new();
    *HAS.get_or_init(|| std::is_x86_feature_detected!("avx512f"))
}

#[cfg(not(target_arch = "x86_64"))]
fn has_avx512f() -> bool {
    false
}

thread_local! {
    /// The packed operands of the thread's last product, kept so that a
    /// training run does not allocate them for every product.
    static PACKS: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// `lhs · rhs` (`[m, k]` · `[k, n]`, each read at its `(row, column)`
/// strides) into `dst`, row-major `[m, n]`, every element the chain gemm's
/// main path computes; `dst`'s old values are dropped without being read
/// or zeroed. Only where [`applies`] holds.
pub(crate) fn product(
    (m, n, k): (usize, usize, usize),
    lhs: &[f32],
    lhs_strides: (usize, usize),
    rhs: &[f32],
    rhs_strides: (usize, usize),
    dst: &mut Vec<f32>,
) {
    assert!(applies(m, n, k), "wide::product for a product it does not take");
    assert!((m - 1) * lhs_strides.0 + (k - 1) * lhs_strides.1 < lhs.len());
    assert!((k - 1) * rhs_strides.0 + (n - 1) * rhs_strides.1 < rhs.len());
    #[cfg(target_arch = "x86_64")]
    PACKS.with(|packs| {
        let (pa, pb) = &mut *packs.borrow_mut();
        dst.clear();
        dst.reserve(m * n);
        // SAFETY: `applies` found AVX-512F on this CPU; the asserts above
        // keep every read inside lhs and rhs; dst has room for the m × n
        // values, and the blocks write each of them once (their rows and
        // columns tile the result), so all are initialised for `set_len`.
        unsafe {
            x86::product((m, n, k), lhs, lhs_strides, rhs, rhs_strides, dst.as_mut_ptr(), pa, pb);
            dst.set_len(m * n);
        }
    });
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{MR, NR};
    use core::arch::x86_64::*;

    /// See [`super::product`]. `pa` and `pb` are scratch.
    ///
    /// Where rhs's rows are contiguous (`b_cs` = 1) the blocks read it in
    /// place, a panel's last columns by masked loads; otherwise it is
    /// packed into panels of NR columns, `[k][NR]`. Where lhs's columns are
    /// contiguous (`a_rs` = 1), or its rows (`a_cs` = 1), the whole
    /// blocks of MR rows read it in place; the last block, if shorter, is
    /// packed, `[k][MR]`. A packed panel's lanes past
    /// column n, and a packed block's rows past m, keep what an earlier
    /// product left there: initialised values whose results are never
    /// stored.
    ///
    /// # Safety
    /// The CPU has AVX-512F; `lhs` and `rhs` are as [`super::product`]
    /// asserts; `dst` has room for `m × n` values, row stride `n`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn product(
        (m, n, k): (usize, usize, usize),
        lhs: &[f32],
        (a_rs, a_cs): (usize, usize),
        rhs: &[f32],
        (b_rs, b_cs): (usize, usize),
        dst: *mut f32,
        pa: &mut Vec<f32>,
        pb: &mut Vec<f32>,
    ) {
        let m_blocks = m.div_ceil(MR);
        let n_panels = n.div_ceil(NR);
        let b_in_place = b_cs == 1;
        if !b_in_place {
            if pb.len() < n_panels * k * NR {
                pb.resize(n_panels * k * NR, 0.0);
            }
            for panel in 0..n_panels {
                let j0 = panel * NR;
                let cols = NR.min(n - j0);
                let out = &mut pb[panel * k * NR..(panel + 1) * k * NR];
                // a row of the panel at a time, sixteen columns a gather
                assert!(
                    NR * b_cs <= i32::MAX as usize,
                    "rhs's column stride is too wide to gather"
                );
                let lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
                let idx0 = _mm512_mullo_epi32(lane, _mm512_set1_epi32(b_cs as i32));
                let idx1 = _mm512_add_epi32(idx0, _mm512_set1_epi32(16 * b_cs as i32));
                let (m0, m1) = (lanes(cols), lanes(cols.saturating_sub(16)));
                let from = rhs[j0 * b_cs..].as_ptr();
                for (p, out) in out.chunks_exact_mut(NR).enumerate() {
                    // SAFETY: lane jj < cols reads rhs[p · b_rs + (j0 +
                    // jj) · b_cs], in bounds (the caller's contract); the
                    // masked-off lanes read nothing; out holds NR values.
                    unsafe {
                        let at = from.add(p * b_rs);
                        let lo = _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), m0, idx0, at);
                        let hi = _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), m1, idx1, at);
                        _mm512_storeu_ps(out.as_mut_ptr(), lo);
                        _mm512_storeu_ps(out.as_mut_ptr().add(16), hi);
                    }
                }
            }
        }
        let a_in_place = |rows: usize| (a_rs == 1 || a_cs == 1) && rows == MR;
        if pa.len() < m_blocks * k * MR {
            pa.resize(m_blocks * k * MR, 0.0);
        }
        for block in 0..m_blocks {
            let i0 = block * MR;
            let rows = MR.min(m - i0);
            if a_in_place(rows) {
                continue;
            }
            let out = &mut pa[block * k * MR..(block + 1) * k * MR];
            if a_rs == 1 {
                for (p, out) in out.chunks_exact_mut(MR).enumerate() {
                    out[..rows].copy_from_slice(&lhs[p * a_cs + i0..p * a_cs + i0 + rows]);
                }
            } else {
                for (p, out) in out.chunks_exact_mut(MR).enumerate() {
                    for (r, out) in out[..rows].iter_mut().enumerate() {
                        *out = lhs[(i0 + r) * a_rs + p * a_cs];
                    }
                }
            }
        }
        for panel in 0..n_panels {
            let j0 = panel * NR;
            let cols = NR.min(n - j0);
            let b = if b_in_place {
                Operand {
                    at: rhs[j0..].as_ptr(),
                    step: b_rs,
                }
            } else {
                Operand {
                    at: pb[panel * k * NR..].as_ptr(),
                    step: NR,
                }
            };
            for block in 0..m_blocks {
                let i0 = block * MR;
                let rows = MR.min(m - i0);
                let a = if !a_in_place(rows) {
                    Operand {
                        at: pa[block * k * MR..].as_ptr(),
                        step: MR,
                    }
                } else if a_rs == 1 {
                    Operand {
                        at: lhs[i0..].as_ptr(),
                        step: a_cs,
                    }
                } else {
                    Operand {
                        at: lhs[i0 * a_rs..].as_ptr(),
                        step: a_rs,
                    }
                };
                let by_rows = a_in_place(rows) && a_rs != 1;
                // SAFETY: AVX-512F is enabled here. a's MR values at each
                // of the k steps are inside lhs (a whole block of MR rows,
                // read by rows or by columns) or inside the block's pack; b's first cols
                // values at each step are inside rhs (row i0's columns
                // j0..j0 + cols) or inside the panel's pack, whose NR
                // values are all there. The block's rows i0..i0 + rows and
                // columns j0..j0 + cols are inside dst's m × n.
                unsafe {
                    let c = dst.add(i0 * n + j0);
                    if by_rows {
                        block_kernel::<true>(k, a, b, cols, c, n, rows)
                    } else {
                        block_kernel::<false>(k, a, b, cols, c, n, rows)
                    }
                };
            }
        }
    }

    /// The mask of the first `count` of sixteen lanes.
    fn lanes(count: usize) -> __mmask16 {
        if count >= 16 {
            0xffff
        } else {
            ((1u32 << count) - 1) as __mmask16
        }
    }

    /// Where a block reads an operand: `at` for step 0, `step` values on
    /// for each step of the inner dimension (for lhs read by rows, `step`
    /// values on for each row, and one on for each step).
    #[derive(Clone, Copy)]
    struct Operand {
        at: *const f32,
        step: usize,
    }

    /// One `MR × NR` block of the result, `rows` rows and `cols` columns of
    /// it stored at `c` (row stride `c_rs`), from `a` (MR values a step,
    /// or with `BY_ROWS` MR rows of `k`) and `b` (`cols` values a step,
    /// read by masked loads). Each lane's
    /// accumulator starts at +0 and takes one fused multiply-add per step
    /// `p`, in order, as gemm's do.
    ///
    /// # Safety
    /// AVX-512F; for each `p < k`, `a.at + p · a.step` starts MR readable
    /// values (with `BY_ROWS`, `a.at + r · a.step + p` is readable for
    /// each `r < MR`) and `b.at + p · b.step` starts `cols` (at most NR) readable
    /// values; `c` has room for `rows` (at most MR) rows of `cols` values
    /// at stride `c_rs`.
    #[target_feature(enable = "avx512f")]
    unsafe fn block_kernel<const BY_ROWS: bool>(
        k: usize,
        a: Operand,
        b: Operand,
        cols: usize,
        c: *mut f32,
        c_rs: usize,
        rows: usize,
    ) {
        let (m0, m1) = (lanes(cols), lanes(cols.saturating_sub(16)));
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        // By rows, row 4g + i of step p is at `groups[g] + p + offsets[i]`:
        // three moving pointers and three strides, which x86's addressing
        // takes without recomputing twelve row addresses each step.
        const _: () = assert!(MR == 12);
        let s = a.step;
        let offsets = [0, s, 2 * s, 3 * s];
        let mut groups = [a.at, a.at.wrapping_add(4 * s), a.at.wrapping_add(8 * s)];
        let mut ap = a.at;
        let mut bp = b.at;
        for _ in 0..k {
            // SAFETY: the caller's contract; masked-off lanes are not read
            unsafe {
                let b0 = _mm512_maskz_loadu_ps(m0, bp);
                // wrapping: past a panel of 16 columns or fewer this
                // points past rhs, and m1 reads nothing there
                let b1 = _mm512_maskz_loadu_ps(m1, bp.wrapping_add(16));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let at = if BY_ROWS {
                        groups[r / 4].add(offsets[r % 4])
                    } else {
                        ap.add(r)
                    };
                    let av = _mm512_set1_ps(*at);
                    acc[0] = _mm512_fmadd_ps(av, b0, acc[0]);
                    acc[1] = _mm512_fmadd_ps(av, b1, acc[1]);
                }
            }
            bp = bp.wrapping_add(b.step);
            if BY_ROWS {
                groups = groups.map(|g| g.wrapping_add(1));
            } else {
                ap = ap.wrapping_add(a.step);
            }
        }
        for (r, acc) in acc.iter().enumerate().take(rows) {
            // SAFETY: row r < rows and the masked lanes < cols are inside
            // the caller's block
            unsafe {
                let row = c.add(r * c_rs);
                _mm512_mask_storeu_ps(row, m0, acc[0]);
                if m1 != 0 {
                    _mm512_mask_storeu_ps(row.add(16), m1, acc[1]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// gemm's own result for the call `nn::gemm_into` makes, written over
    /// NaNs.
    fn gemm_result(
        dims: (usize, usize, usize),
        lhs: &[f32],
        lhs_strides: (usize, usize),
        rhs: &[f32],
        rhs_strides: (usize, usize),
    ) -> Vec<f32> {
        let mut dst = vec![f32::NAN; dims.0 * dims.1];
        super::super::nn::product_into(dims, lhs, lhs_strides, rhs, rhs_strides, &mut dst, false).expect("in bounds");
        dst
    }

    /// Values of every sign and of sizes spread over many binades, zeros of
    /// both signs among them, so that roundings and signed zeros show.
    fn values(rng: &mut rand::rngs::StdRng, len: usize) -> Vec<f32> {
        (0..len)
            .map(|_| match rng.random_range(0..20) {
                0 => 0.0,
                1 => -0.0,
                _ => {
                    let mag = 2f32.powi(rng.random_range(-20..8)) * rng.random_range(0.5f32..1.0);
                    if rng.random_bool(0.5) { mag } else { -mag }
                }
            })
            .collect()
    }

    /// Bit for bit gemm's result over the layouts training uses (plain,
    /// either operand transposed, both), block and panel tails, `k` from
    /// 3 to 512 and a row stride wider than the row. Where the CPU has no
    /// AVX-512F the products stay with gemm, and [`applies`] must say so.
    #[test]
    fn each_element_is_gemms_bit_for_bit() {
        if !has_avx512f() {
            assert!(!applies(256, 256, 256));
            eprintln!("no AVX-512F on this CPU: the products stay with gemm");
            return;
        }
        // leave NaNs in the thread's packs, where the lanes and rows past
        // a later product's edge read them
        let nan = vec![f32::NAN; 512 * 512];
        let mut out = Vec::new();
        product((512, 512, 512), &nan, (512, 1), &nan, (512, 1), &mut out);
        assert!(out.len() == 512 * 512 && out.iter().all(|v| v.is_nan()));
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let shapes = [
            (256, 256, 256),
            (256, 128, 64),
            (13, 33, 3),
            (256, 6, 128),
            (6, 256, 256),
            (100, 47, 512),
            (37, 250, 77),
            (17, 17, 100),
        ];
        let mut checked = 0;
        for &(m, n, k) in &shapes {
            for layout in 0..5 {
                // (lhs row stride, column stride, length), likewise rhs
                let (a, b) = match layout {
                    0 => ((k, 1, m * k), (n, 1, k * n)),
                    1 => ((1, m, m * k), (n, 1, k * n)),
                    2 => ((k, 1, m * k), (1, k, k * n)),
                    3 => ((1, m, m * k), (1, k, k * n)),
                    _ => ((k + 5, 1, m * (k + 5)), (n + 3, 1, k * (n + 3))),
                };
                let lhs = values(&mut rng, a.2);
                let rhs = values(&mut rng, b.2);
                if !applies(m, n, k) {
                    continue;
                }
                let want = gemm_result((m, n, k), &lhs, (a.0, a.1), &rhs, (b.0, b.1));
                let mut got = vec![f32::NAN; 7];
                product((m, n, k), &lhs, (a.0, a.1), &rhs, (b.0, b.1), &mut got);
                for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                    assert_eq!(
                        g.to_bits(),
                        w.to_bits(),
                        "[{m}, {k}] · [{k}, {n}], layout {layout}: element {i} is {g}, gemm's {w}"
                    );
                }
                checked += 1;
            }
        }
        assert!(checked >= 30, "only {checked} products were taken");
    }

    /// The shapes left to gemm: its lane-summing paths, and `k` past one
    /// block.
    #[test]
    fn the_products_gemm_sums_across_lanes_stay_with_gemm() {
        for (m, n, k) in [
            (1, 256, 256),
            (256, 1, 256),
            (256, 256, 2),
            (16, 16, 512),
            (256, 256, 513),
        ] {
            assert!(!applies(m, n, k), "{m} {n} {k}");
        }
    }
}
