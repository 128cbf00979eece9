//! Weights written transposed, for the input-gradient products `G W^T`.
//!
//! `gemm` packs a transposed right operand (`W^T` as a view of row-major `W`) element by
//! element; for a 512 x 512 `W` on 256 rows that packing is about a quarter of the
//! product, and over a third of a 128-row block's, since each block packs the whole
//! `W^T` again. Against `W^T` written out row-major, `gemm` packs the same panels from
//! contiguous rows and runs the same microkernels over them: the same sums in the same
//! order (the bits are tested below), in about 0.75 of the time whole and 0.63 in
//! 128-row blocks (gemm 0.19's AVX-512 kernels, Zen 5). Where the CPU has AVX-512, the
//! copy is what the unpacked tile reads (`unpacked`), again with the same bits. The
//! copy's rows are [`PAD`] elements longer than `W`'s row count, because rows a power of
//! two apart (2 KB for 512 floats) fall in the same few cache sets, which makes writing
//! them several times slower.

use std::ops::Range;

/// Extra elements at the end of each row of a transposed copy (see the module doc).
pub(crate) const PAD: usize = 16;

/// Fewest elements of a `W` worth transposing before its `G W^T`: below it the
/// product's packing is too small a part of it to repay the copy (a 256 x 256 `W` gains
/// about a tenth of its product, a 512 x 512 one a quarter).
pub(crate) const MIN_TRANSPOSED: usize = 1 << 15;

/// The row stride of the transposed copy of a `W` of `rows` rows.
pub(crate) fn transposed_stride(rows: usize) -> usize {
    rows + PAD
}

/// Rows `cols` of `W^T` (columns `cols` of the row-major `k x m` matrix `w`) into `dst`,
/// whose rows are `stride` apart: `dst[(c - cols.start) stride + r] = w[r m + c]`.
pub(crate) fn transpose_columns(
    w: &[f32],
    (k, m): (usize, usize),
    cols: Range<usize>,
    dst: &mut [f32],
    stride: usize,
) {
    assert_eq!(w.len(), k * m, "W's size");
    assert!(cols.start <= cols.end && cols.end <= m, "columns of W");
    assert!(stride >= k, "a row of W^T holds W's column");
    assert!(
        cols.is_empty() || dst.len() >= (cols.len() - 1) * stride + k,
        "rows of W^T"
    );
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx") {
        let (k8, c8) = (k / 8 * 8, cols.start + cols.len() / 8 * 8);
        // SAFETY: the CPU has AVX (checked just above); the asserts keep every 8 x 8
        // block of rows 0..k8 and columns cols.start..c8 inside `w` and `dst`.
        unsafe { blocks_avx(w, m, (k8, cols.start..c8), cols.start, dst, stride) };
        let first = cols.start;
        scalar(w, m, (k8..k, cols.clone()), first, dst, stride);
        scalar(w, m, (0..k8, c8..cols.end), first, dst, stride);
        return;
    }
    let first = cols.start;
    scalar(w, m, (0..k, cols), first, dst, stride);
}

/// The rows `rows` and columns `cols` of `w` (`m` columns), written transposed into
/// `dst` (rows `stride` apart, the first for column `first`).
fn scalar(
    w: &[f32],
    m: usize,
    (rows, cols): (Range<usize>, Range<usize>),
    first: usize,
    dst: &mut [f32],
    stride: usize,
) {
    for r in rows {
        for c in cols.clone() {
            dst[(c - first) * stride + r] = w[r * m + c];
        }
    }
}

/// Side of the tiles that [`blocks_avx`] works through, in 8 x 8 blocks: a tile's
/// 64-float rows, read and written, stay in the L1 cache.
#[cfg(target_arch = "x86_64")]
const TILE: usize = 64;

/// Rows `0..k8` and columns `cols` of `w` (`m` columns; `k8` and the columns' count
/// multiples of 8), written transposed into `dst` as [`scalar`] does, in 8 x 8 blocks.
///
/// # Safety
/// The CPU must support AVX, and every block must lie inside `w` and `dst`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn blocks_avx(
    w: &[f32],
    m: usize,
    (k8, cols): (usize, Range<usize>),
    first: usize,
    dst: &mut [f32],
    stride: usize,
) {
    for r0 in (0..k8).step_by(TILE) {
        for c0 in cols.clone().step_by(TILE) {
            for r in (r0..(r0 + TILE).min(k8)).step_by(8) {
                for c in (c0..(c0 + TILE).min(cols.end)).step_by(8) {
                    // SAFETY: the caller keeps the block inside both.
                    unsafe {
                        let src = w.as_ptr().add(r * m + c);
                        let out = dst.as_mut_ptr().add((c - first) * stride + r);
                        block_8x8(src, m, out, stride);
                    }
                }
            }
        }
    }
}

/// The 8 x 8 block at `src` (rows `src_stride` apart), transposed to `dst` (rows
/// `dst_stride` apart), in registers: pairs of rows interleaved, then pairs of pairs,
/// then the 128-bit halves swapped.
///
/// # Safety
/// The CPU must support AVX; both blocks must be valid, and not overlap.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn block_8x8(src: *const f32, src_stride: usize, dst: *mut f32, dst_stride: usize) {
    use std::arch::x86_64::*;
    // SAFETY: the caller vouches for eight rows of eight at both.
    unsafe {
        let row = |i: usize| _mm256_loadu_ps(src.add(i * src_stride));
        let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
        let (r4, r5, r6, r7) = (row(4), row(5), row(6), row(7));
        let (t0, t1) = (_mm256_unpacklo_ps(r0, r1), _mm256_unpackhi_ps(r0, r1));
        let (t2, t3) = (_mm256_unpacklo_ps(r2, r3), _mm256_unpackhi_ps(r2, r3));
        let (t4, t5) = (_mm256_unpacklo_ps(r4, r5), _mm256_unpackhi_ps(r4, r5));
        let (t6, t7) = (_mm256_unpacklo_ps(r6, r7), _mm256_unpackhi_ps(r6, r7));
        let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        let out = |i: usize, v: __m256| _mm256_storeu_ps(dst.add(i * dst_stride), v);
        out(0, _mm256_permute2f128_ps::<0x20>(s0, s4));
        out(1, _mm256_permute2f128_ps::<0x20>(s1, s5));
        out(2, _mm256_permute2f128_ps::<0x20>(s2, s6));
        out(3, _mm256_permute2f128_ps::<0x20>(s3, s7));
        out(4, _mm256_permute2f128_ps::<0x31>(s0, s4));
        out(5, _mm256_permute2f128_ps::<0x31>(s1, s5));
        out(6, _mm256_permute2f128_ps::<0x31>(s2, s6));
        out(7, _mm256_permute2f128_ps::<0x31>(s3, s7));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::kernels::context::on_one_thread;
    use crate::agents::kernels::linear::{gemm, Kernels, View};
    use crate::agents::kernels::parallel::ranges;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every element lands in its place, whatever the sizes (multiples of 8 or not, one
    /// row or column) and however the columns are cut, and the padding is left alone.
    #[test]
    fn every_element_lands_transposed_and_the_padding_is_untouched() {
        for (k, m) in [
            (512, 512),
            (14, 512),
            (512, 6),
            (37, 23),
            (1, 9),
            (8, 8),
            (65, 130),
        ] {
            let w: Vec<f32> = (0..k * m).map(|i| i as f32).collect();
            let stride = transposed_stride(k);
            for parts in [1, 2, 3] {
                let mut dst = vec![-1.0f32; m * stride];
                for cols in ranges(m, parts) {
                    let at = cols.start * stride;
                    transpose_columns(&w, (k, m), cols, &mut dst[at..], stride);
                }
                for c in 0..m {
                    for r in 0..k {
                        assert_eq!(dst[c * stride + r], w[r * m + c], "{k}x{m} ({r}, {c})");
                    }
                    let pad = &dst[c * stride + k..(c + 1) * stride];
                    assert!(pad.iter().all(|&p| p == -1.0), "{k}x{m}: padding");
                }
            }
        }
    }

    /// `G W^T` against the transposed copy has the bits of `G W^T` against the
    /// transposed view of `W`, at the engine's sizes of `W` that are transposed (512 and
    /// 256 units; one, three and ten members' widths beside), on 256 and 128 rows and odd
    /// ones, with and without accumulation. So transposing changes no result.
    #[test]
    fn the_product_against_the_copy_has_the_views_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (k, m) in [(512, 512), (256, 256), (512, 256), (256, 512), (300, 230)] {
            assert!(k * m >= MIN_TRANSPOSED);
            for rows in [256, 128, 37] {
                let mut draw =
                    |len| -> Vec<f32> { (0..len).map(|_| rng.gen_range(-1.0f32..1.0)).collect() };
                let (g, w, d0) = (draw(rows * m), draw(k * m), draw(rows * k));
                let stride = transposed_stride(k);
                let mut wt = vec![0.0f32; m * stride];
                transpose_columns(&w, (k, m), 0..m, &mut wt, stride);
                for accumulate in [false, true] {
                    let product = |b: View| {
                        let mut d = d0.clone();
                        let a = View::rows(&g, m);
                        on_one_thread(|| {
                            gemm(Kernels::Fast, (rows, m, k), &mut d, accumulate, a, b)
                        });
                        d
                    };
                    let (view, copy) = (
                        product(View::transposed(&w, m)),
                        product(View::block(&wt, stride, 0)),
                    );
                    let same = view
                        .iter()
                        .zip(&copy)
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "{rows}x{m}x{k}, accumulate: {accumulate}");
                }
            }
        }
    }
}
