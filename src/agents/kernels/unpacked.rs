//! Products whose right operand is read where it lies, row by row, instead of packed.
//!
//! `gemm` copies its right operand into panels before every product. In a pass split by
//! row blocks each block does that copy again for the same operand: for a 512 x 512 `W`
//! about 0.02 ms of a 128-row block's 0.29 (gemm 0.19, Zen 5). Here the
//! register tile is `ROWS` rows of the output by up to [`COLS`] columns: for each `k` it
//! loads the tile's columns of row `k` of `B` (contiguous, row-major) and multiplies
//! them by `A[i, k]`, broadcast. No copy is made, so blocks share `B` in the cache. A
//! product of a short block (two threads' halves of a batch) prefetches the next panel of
//! `B` while it computes this one ([`PREFETCH_BUDGET`]).
//!
//! Each output element is summed the way a sequential loop sums it:
//!
//! ```text
//! acc = 0;  for k in 0..K { acc = fma(A[i, k], B[k, j], acc) };  C[i, j] = [C[i, j] +] acc
//! ```
//!
//! whatever the tile, the block or the thread, so its bits are those of
//! `f32::mul_add` in a plain loop (tested below). They are also `gemm` 0.19's for a
//! reduction of at most 512 (the engine's hidden widths and batches): `gemm` cuts the
//! reduction into stretches of at least 512 and sums each stretch as above (tested
//! below at the engine's shapes), except that into a single row it adds each product
//! to `C` in turn. Only AVX-512F has the tile; [`available`] says whether this CPU has
//! it.

// Off x86-64 nothing calls the tile; only its sizes and `available` remain.
#![cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Lanes of one vector of the tile.
const LANES: usize = 16;

/// Vectors across a tile: the tile's [`COLS`] columns.
const VECTORS: usize = 4;

/// Most columns of one register tile.
pub(crate) const COLS: usize = LANES * VECTORS;

/// Most rows of one register tile: `ROWS x VECTORS` accumulators, `VECTORS` loads of
/// `B` and one broadcast fit AVX-512's 32 registers.
const ROWS: usize = 6;

/// Most bytes of a block's `A` and two panels of `B` (this one and the next) for which a
/// product prefetches the next panel while it computes this one: half a core's L2 on the
/// CPUs with AVX-512 measured. A block of few rows spends too little time on a panel to
/// hide the misses of the next; for taller ones the prefetched lines would evict rows of
/// `A` still to be read, and their own time hides the misses.
const PREFETCH_BUDGET: usize = 512 * 1024;

/// Fewest strips of `ROWS` rows in a product that prefetches: each strip then has at
/// most one line to fetch per step of the reduction (a panel's rows have at most
/// `VECTORS` lines), and a product of one or two strips (the policy acting on one
/// observation) keeps its loads for its own operands.
const MIN_PREFETCH_STRIPS: usize = VECTORS;

/// Fewest output columns worth the tile: a narrower product would leave most of its
/// vector lanes idle, and `gemm` has kernels for it.
pub(crate) const MIN_COLS: usize = LANES;

/// Whether this CPU runs [`product`] (AVX-512F).
pub(crate) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// A matrix operand as a pointer and `(row, column)` element strides.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy)]
pub(crate) struct Strided {
    pub(crate) ptr: *const f32,
    pub(crate) strides: (usize, usize),
}

/// `C (m x n) = [C +] A (m x k) B (k x n)`, `B` row-major with rows `b_rs` apart, `C`'s
/// rows `c_rs` apart, every element summed as in the module doc.
///
/// # Safety
/// [`available`] must hold; `a` and `b` must be readable at every element their strides
/// reach for these sizes, and `c` writable (readable too, when `accumulate`) at every
/// element of an `m x n` matrix whose rows are `c_rs` apart, aliasing neither.
#[cfg(target_arch = "x86_64")]
pub(crate) unsafe fn product(
    (m, k, n): (usize, usize, usize),
    a: Strided,
    (b, b_rs): (*const f32, usize),
    (c, c_rs): (*mut f32, usize),
    accumulate: bool,
) {
    debug_assert!(available());
    let strips = m.div_ceil(ROWS);
    let prefetch = strips >= MIN_PREFETCH_STRIPS
        && (m * k + 2 * k * COLS) * std::mem::size_of::<f32>() <= PREFETCH_BUDGET;
    let mut j = 0;
    while j < n {
        let cols = COLS.min(n - j);
        // The next panel's lines, a line per vector per row of `B`, shared out among
        // this panel's strips of rows.
        let next_vectors = if prefetch {
            COLS.min(n - j - cols).div_ceil(LANES)
        } else {
            0
        };
        let lines = k * next_vectors;
        let mut i = 0;
        while i < m {
            let rows = ROWS.min(m - i);
            let strip = i / ROWS;
            let t = Tile {
                next: NextPanel {
                    b: b.wrapping_add(j + cols),
                    vectors: next_vectors,
                    lines: lines * strip / strips..lines * (strip + 1) / strips,
                },
                a: a.ptr.add(i * a.strides.0),
                a_strides: a.strides,
                b: b.add(j),
                b_rs,
                k,
                c: c.add(i * c_rs + j),
                c_rs,
                accumulate,
            };
            // SAFETY (each arm): the tile's rows i..i + rows and columns j..j + cols lie
            // inside the m x n product, so every element it touches is one the caller
            // vouches for; the CPU has AVX-512F.
            match rows {
                6 => t.rows::<6>(cols, prefetch),
                5 => t.rows::<5>(cols, prefetch),
                4 => t.rows::<4>(cols, prefetch),
                3 => t.rows::<3>(cols, prefetch),
                2 => t.rows::<2>(cols, prefetch),
                _ => t.rows::<1>(cols, prefetch),
            }
            i += rows;
        }
        j += cols;
    }
}

/// The lines of the next panel of `B` that one tile prefetches: `lines` counts them row
/// by row, `vectors` to a row, from the panel's first column `b`.
#[cfg(target_arch = "x86_64")]
struct NextPanel {
    b: *const f32,
    vectors: usize,
    lines: std::ops::Range<usize>,
}

/// One register tile of [`product`]: its corner of `A`, `B` and `C`, and its share of
/// the next panel to prefetch.
#[cfg(target_arch = "x86_64")]
struct Tile {
    next: NextPanel,
    a: *const f32,
    a_strides: (usize, usize),
    b: *const f32,
    b_rs: usize,
    k: usize,
    c: *mut f32,
    c_rs: usize,
    accumulate: bool,
}

#[cfg(target_arch = "x86_64")]
impl Tile {
    /// The tile's `R` rows and `cols` columns, in as many vectors as `cols` needs,
    /// prefetching its share of the next panel where `prefetch`.
    ///
    /// # Safety
    /// As [`product`]'s, for this tile's rows and columns.
    unsafe fn rows<const R: usize>(&self, cols: usize, prefetch: bool) {
        // SAFETY: as the caller's.
        unsafe {
            match (cols.div_ceil(LANES), prefetch) {
                (4, false) => self.run::<R, 4, false>(cols),
                (3, false) => self.run::<R, 3, false>(cols),
                (2, false) => self.run::<R, 2, false>(cols),
                (_, false) => self.run::<R, 1, false>(cols),
                (4, true) => self.run::<R, 4, true>(cols),
                (3, true) => self.run::<R, 3, true>(cols),
                (2, true) => self.run::<R, 2, true>(cols),
                (_, true) => self.run::<R, 1, true>(cols),
            }
        }
    }

    /// The tile's `R` rows and `cols` columns (`V` vectors, the last masked to what is
    /// left of `cols`), with its share of the next panel prefetched where `P`.
    ///
    /// # Safety
    /// As [`product`]'s, for this tile's rows and columns.
    #[target_feature(enable = "avx512f")]
    unsafe fn run<const R: usize, const V: usize, const P: bool>(&self, cols: usize) {
        debug_assert!(cols > (V - 1) * LANES && cols <= V * LANES);
        // Lanes of the last vector inside the tile; masked lanes are neither read nor
        // written (AVX-512 masked loads and stores suppress their faults).
        let tail = cols - (V - 1) * LANES;
        let last: __mmask16 = if tail == LANES { !0 } else { (1 << tail) - 1 };
        let mask = |v: usize| if v + 1 == V { last } else { !0 };
        let (a_rs, a_cs) = self.a_strides;
        let mut acc = [[_mm512_setzero_ps(); V]; R];
        // The share spread evenly over the reduction, `count <= k` lines in `k` steps,
        // from the line of row `r`, vector `v` on.
        let (next, count) = (&self.next, self.next.lines.len());
        let vectors = next.vectors.max(1);
        let (mut r, mut v) = (next.lines.start / vectors, next.lines.start % vectors);
        let mut owed = 0;
        for kk in 0..self.k {
            if P {
                owed += count;
                if owed >= self.k {
                    let at = next.b.wrapping_add(r * self.b_rs + v * LANES);
                    // A hint only: it reads nothing and cannot fault.
                    _mm_prefetch::<_MM_HINT_T1>(at.cast());
                    owed -= self.k;
                    v += 1;
                    if v == vectors {
                        (r, v) = (r + 1, 0);
                    }
                }
            }
            let row = self.b.add(kk * self.b_rs);
            let b: [__m512; V] =
                std::array::from_fn(|v| _mm512_maskz_loadu_ps(mask(v), row.add(v * LANES)));
            for (r, acc) in acc.iter_mut().enumerate() {
                let a = _mm512_set1_ps(*self.a.add(r * a_rs + kk * a_cs));
                for (acc, b) in acc.iter_mut().zip(&b) {
                    *acc = _mm512_fmadd_ps(a, *b, *acc);
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            let c = self.c.add(r * self.c_rs);
            for (v, acc) in acc.iter().enumerate() {
                let (at, m) = (c.add(v * LANES), mask(v));
                let sum = if self.accumulate {
                    _mm512_add_ps(_mm512_maskz_loadu_ps(m, at), *acc)
                } else {
                    *acc
                };
                _mm512_mask_storeu_ps(at, m, sum);
            }
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// One product to compute three ways: `C (m x n) = [start +] A B`, `A` row-major or
    /// transposed, `B` row-major with rows `b_rs` apart.
    struct Case {
        shape: (usize, usize, usize),
        a: Vec<f32>,
        a_strides: (usize, usize),
        b: Vec<f32>,
        b_rs: usize,
        start: Vec<f32>,
        accumulate: bool,
    }

    impl Case {
        fn new(
            (m, k, n): (usize, usize, usize),
            (a_transposed, pad): (bool, usize),
            accumulate: bool,
            seed: u32,
        ) -> Case {
            // Small integers over powers of two: products and sums round in every place.
            let values = |len: usize, seed: u32| -> Vec<f32> {
                (0..len as u32)
                    .map(|i| ((i.wrapping_mul(2_654_435_761) ^ seed) % 2001) as f32 / 1024.0 - 0.97)
                    .collect()
            };
            let b_rs = n + pad;
            Case {
                shape: (m, k, n),
                a: values(m * k, seed),
                a_strides: if a_transposed { (1, m) } else { (k, 1) },
                b: values(k * b_rs, seed ^ 0x5555),
                b_rs,
                start: values(m * n, seed ^ 0xAAAA),
                accumulate,
            }
        }

        /// The module doc's loop, element by element.
        fn plain_loop(&self) -> Vec<u32> {
            let ((m, k, n), (a_rs, a_cs)) = (self.shape, self.a_strides);
            let mut c = self.start.clone();
            for i in 0..m {
                for j in 0..n {
                    let mut acc = 0.0f32;
                    for kk in 0..k {
                        acc = self.a[i * a_rs + kk * a_cs].mul_add(self.b[kk * self.b_rs + j], acc);
                    }
                    let at = &mut c[i * n + j];
                    *at = if self.accumulate { *at + acc } else { acc };
                }
            }
            bits(&c)
        }

        /// `gemm` 0.19 on one thread.
        fn gemm_0_19(&self) -> Vec<u32> {
            let ((m, k, n), (a_rs, a_cs)) = (self.shape, self.a_strides);
            let mut c = self.start.clone();
            let beta = if self.accumulate { 1.0 } else { 0.0 };
            // SAFETY: the operands hold what the sizes and strides reach.
            unsafe {
                gemm19::gemm(
                    m,
                    n,
                    k,
                    c.as_mut_ptr(),
                    1,
                    n as isize,
                    self.accumulate,
                    self.a.as_ptr(),
                    a_cs as isize,
                    a_rs as isize,
                    self.b.as_ptr(),
                    1,
                    self.b_rs as isize,
                    beta,
                    1.0,
                    false,
                    false,
                    false,
                    gemm19::Parallelism::None,
                )
            }
            bits(&c)
        }

        /// [`product`]; the CPU must have AVX-512F.
        fn tile(&self) -> Vec<u32> {
            let mut c = self.start.clone();
            let a = Strided {
                ptr: self.a.as_ptr(),
                strides: self.a_strides,
            };
            let b = (self.b.as_ptr(), self.b_rs);
            let dst = (c.as_mut_ptr(), self.shape.2);
            assert!(available());
            // SAFETY: the CPU has AVX-512F (asserted); the operands hold m x k, k x b_rs
            // and m x n elements, as the strides reach.
            unsafe { product(self.shape, a, b, dst, self.accumulate) };
            bits(&c)
        }
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Every tile shape, ragged edges, both layouts of `A`, a padded `B` and
        /// accumulation: the same bits as the plain loop.
        #[test]
        fn every_element_has_the_plain_loops_bits(
            m in 1usize..40,
            k in 1usize..80,
            n in 1usize..150,
            pad in 0usize..20,
            a_transposed: bool,
            accumulate: bool,
            seed: u32,
        ) {
            if !available() {
                // The engine runs `gemm` on this CPU instead; nothing here to check.
                return Ok(());
            }
            let case = Case::new((m, k, n), (a_transposed, pad), accumulate, seed);
            prop_assert_eq!(case.tile(), case.plain_loop());
        }
    }

    /// The engine's products (Hopper's and Humanoid's inputs, hidden widths 256 and
    /// 512, batches 256 and 512, row blocks, the acting row, `dW = X^T G`'s transposed
    /// left operand), and ragged rows: `gemm` 0.19's bits.
    #[test]
    fn the_engines_products_have_gemm_0_19s_bits() {
        if !available() {
            // The engine runs `gemm` on this CPU instead; nothing here to check.
            return;
        }
        let shapes = [
            (256, 14, 512, false),
            (128, 14, 512, false),
            (1, 11, 256, false),
            (2, 11, 256, false),
            (3, 64, 256, false),
            (5, 64, 256, false),
            (7, 64, 256, true),
            (256, 512, 512, false),
            (128, 512, 512, false),
            (256, 256, 256, false),
            (100, 376, 256, false),
            (512, 256, 512, true),
            (256, 512, 512, true),
            (14, 256, 512, true),
            (512, 512, 256, true),
        ];
        for (seed, (m, k, n, a_transposed)) in shapes.into_iter().enumerate() {
            for accumulate in [false, true] {
                if m == 1 && accumulate {
                    // Into one row `gemm` adds product by product, the tile the sum
                    // once (the module doc): only a network of one input accumulates
                    // into one row, and it does so alike on any thread count.
                    continue;
                }
                let case = Case::new((m, k, n), (a_transposed, 0), accumulate, seed as u32);
                let what =
                    format!("{m}x{k}x{n}, A transposed {a_transposed}, accumulate {accumulate}");
                assert!(case.tile() == case.gemm_0_19(), "{what}");
            }
        }
    }
}
