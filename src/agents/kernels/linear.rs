//! One fused dfdx tape op per dense layer, its products computed by `gemm` 0.19.
//!
//! dfdx 0.13 records a layer `relu(x W + b)` as four tape nodes (product, broadcast,
//! sum, ReLU), each with its own output tensor and element-wise pass, and computes its
//! products with `gemm` 0.15, whose kernels stop at AVX2. [`linear`] records the layer
//! as one node:
//!
//! ```text
//! forward    Y = act(X W + b)                    act = ReLU or the identity
//! backward   G = dY * 1[Y > 0]                   (dY itself without ReLU)
//!            db += sum_rows G,   dW += X^T G,    dX += G W^T
//! ```
//!
//! and each product goes to `gemm` 0.19 with its `x86-v4` (AVX-512) kernels, picked at
//! run time by CPU detection, or, where the CPU has AVX-512 and the right operand is
//! row-major and at most 512 x 512, to the tile that reads it unpacked (`unpacked`),
//! with `gemm`'s bits. Gradients nobody reads are skipped: `dW` and `db` when the
//! parameters are frozen (the actor's pass through a critic), `dX` when the caller says
//! the input needs none (a network's own input). dfdx 0.13 lends no slice of a tensor's
//! data, so `X` is copied out once per op into a pooled buffer, and so are `W` and `b`
//! unless their owner passes their values ([`linear_with_values`]); the backward pass
//! keeps what it needs of them. The element-wise passes (bias and ReLU, the mask, the
//! bias gradient) run at the widest vector width the CPU has.
//!
//! Each pass is split across rayon's pool without changing a bit (the
//! `parallel` module): the forward pass and the backward pass's first half (the mask,
//! `dX`) by blocks of rows, its second half (`db`, `dW`) by blocks of `dW`'s rows and
//! `db`'s columns, so that every sum over the batch is still one product's.
//!
//! [`with_kernels`] selects what computes the products on this thread: [`Kernels::Fast`]
//! (the default), [`Kernels::Gemm015`] (the fused op on dfdx's own `gemm` with dfdx's
//! order of every sum, so bit-identical to dfdx; its tests rest on that) or
//! [`Kernels::Dfdx`] (dfdx's four ops themselves: the reference step).

use crate::agents::kernels::context::{current_kernels, product_threads};
pub use crate::agents::kernels::context::{on_one_thread, with_kernels, Kernels};
use crate::agents::kernels::parallel::{
    ranges, row_blocks, row_ranges, run_blocks, split_rows, MIN_SPLIT_COLS,
};
use crate::agents::kernels::simd::elementwise_simd;
#[cfg(target_arch = "x86_64")]
use crate::agents::kernels::unpacked::{self, Strided};
use crate::agents::tensor::Mat;
use dfdx::prelude::*;
use std::ops::Range;
use std::sync::{Arc, Mutex};

/// An operand of [`gemm()`]: a row-major matrix or a transposed view of one, as element
/// strides.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    data: &'a [f32],
    /// `(row, column)` strides.
    strides: (usize, usize),
}

impl<'a> View<'a> {
    /// Columns `first..` of the row-major `data` whose rows are `row_stride` apart: a
    /// block of a wider matrix.
    pub fn block(data: &'a [f32], row_stride: usize, first: usize) -> View<'a> {
        View {
            data: &data[first..],
            strides: (row_stride, 1),
        }
    }
    /// The transpose of [`View::block`].
    pub fn block_transposed(data: &'a [f32], row_stride: usize, first: usize) -> View<'a> {
        View {
            data: &data[first..],
            strides: (1, row_stride),
        }
    }
    /// The row-major `data` with `cols` columns.
    pub fn rows(data: &'a [f32], cols: usize) -> View<'a> {
        View {
            data,
            strides: (cols, 1),
        }
    }
    /// The transpose of the row-major `data` with `cols` columns.
    pub fn transposed(data: &'a [f32], cols: usize) -> View<'a> {
        View {
            data,
            strides: (1, cols),
        }
    }
}

/// `dst (m x n) = [dst +] a (m x k) b (k x n)` with the given kernels.
pub fn gemm(
    kernels: Kernels,
    (m, k, n): (usize, usize, usize),
    dst: &mut [f32],
    accumulate: bool,
    a: View,
    b: View,
) {
    assert_eq!(dst.len(), m * n);
    // SAFETY: dst holds m x n initialised elements, borrowed mutably.
    unsafe { gemm_raw(kernels, (m, k, n), dst.as_mut_ptr(), n, accumulate, a, b) }
}

/// [`gemm()`] into columns `first..first + n` of the row-major `dst` whose rows are
/// `row_stride` apart.
pub fn gemm_block(
    kernels: Kernels,
    (m, k, n): (usize, usize, usize),
    (dst, row_stride, first): (&mut [f32], usize, usize),
    accumulate: bool,
    a: View,
    b: View,
) {
    assert!(first + n <= row_stride && m * row_stride <= dst.len());
    // SAFETY: the assert keeps the m x n block inside dst, borrowed mutably.
    unsafe {
        let dst = dst.as_mut_ptr().add(first);
        gemm_raw(kernels, (m, k, n), dst, row_stride, accumulate, a, b)
    }
}

/// # Safety
/// `dst` must be valid for writes of an `m x n` matrix whose rows are `dst_rs` apart
/// (and reads, when `accumulate`), and alias neither operand.
unsafe fn gemm_raw(
    kernels: Kernels,
    (m, k, n): (usize, usize, usize),
    dst: *mut f32,
    dst_rs: usize,
    accumulate: bool,
    a: View,
    b: View,
) {
    let reach = |v: View, r: usize, c: usize| {
        r == 0 || c == 0 || (r - 1) * v.strides.0 + (c - 1) * v.strides.1 < v.data.len()
    };
    assert!(reach(a, m, k) && reach(b, k, n));
    let (a_rs, a_cs) = (a.strides.0 as isize, a.strides.1 as isize);
    let (b_rs, b_cs) = (b.strides.0 as isize, b.strides.1 as isize);
    let beta = if accumulate { 1.0 } else { 0.0 };
    // Both crates take the same arguments; only the parallelism type differs.
    macro_rules! call {
        ($gemm:ident, $parallelism:expr) => {
            $gemm::gemm(
                m,
                n,
                k,
                dst,
                1,
                dst_rs as isize,
                accumulate,
                a.data.as_ptr(),
                a_cs,
                a_rs,
                b.data.as_ptr(),
                b_cs,
                b_rs,
                beta,
                1.0,
                false,
                false,
                false,
                $parallelism,
            )
        };
    }
    #[cfg(target_arch = "x86_64")]
    if kernels == Kernels::Fast && reads_unpacked((m, k, n), b) {
        let a = Strided {
            ptr: a.data.as_ptr(),
            strides: a.strides,
        };
        // SAFETY: the CPU has the tile (checked by reads_unpacked); the assert keeps
        // every index the strides reach inside the operands; the caller vouches for dst.
        unsafe {
            unpacked::product(
                (m, k, n),
                a,
                (b.data.as_ptr(), b.strides.0),
                (dst, dst_rs),
                accumulate,
            )
        };
        return;
    }
    // SAFETY: the assert keeps every index the strides reach inside the operands; the
    // caller vouches for dst.
    unsafe {
        match kernels {
            Kernels::Fast => match product_threads() {
                1 => call!(gemm19, gemm19::Parallelism::None),
                t => call!(gemm19, gemm19::Parallelism::Rayon(t)),
            },
            Kernels::Gemm015 | Kernels::Dfdx => {
                call!(gemm, gemm::Parallelism::Rayon(product_threads()))
            }
        }
    }
}

/// Most elements of a right operand that [`Kernels::Fast`] reads unpacked: 512 x 512,
/// 1 MB, which a core's L2 holds on the CPUs with AVX-512 measured. Larger products go
/// to `gemm`, whose blocking for the caches and own threads pay there (the ceiling's
/// 1024 x 1024 among them).
#[cfg(target_arch = "x86_64")]
const MAX_UNPACKED: usize = 1 << 18;

/// Whether [`Kernels::Fast`] computes `(m x k) (k x n)` with `b` unpacked
/// ([`unpacked`]): where the CPU has its tile, `b` is row-major and at most
/// [`MAX_UNPACKED`] elements, and the product at least [`unpacked::MIN_COLS`] columns
/// wide. It hangs on the shapes alone, never on the threads, so that one thread and
/// many sum every element alike.
#[cfg(target_arch = "x86_64")]
fn reads_unpacked((m, k, n): (usize, usize, usize), b: View) -> bool {
    m > 0
        && k > 0
        && n >= unpacked::MIN_COLS
        && k * n <= MAX_UNPACKED
        && b.strides.1 == 1
        && unpacked::available()
}

/// Most buffers [`POOL`] keeps (a step of the paper's networks holds about 40 at once).
const POOL_MAX: usize = 64;

/// Buffers for [`Pooled`], returned when dropped. One pool for every thread: a step may
/// run on any thread of rayon's pool, and a buffer taken on one is often given back on
/// another.
static POOL: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

/// [`POOL`], whatever a thread that panicked holding it left there (buffers only).
fn pool() -> std::sync::MutexGuard<'static, Vec<Vec<f32>>> {
    POOL.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Frees the buffers that the kernels keep from one step to the next for their copies
/// and scratch space (at most 64, shared by every engine of the process), for a process
/// done with its engines or a measurement of one engine from a fresh start; the next
/// step allocates them again.
pub fn release_buffers() {
    drop(std::mem::take(&mut *pool()));
}

/// A buffer taken from [`POOL`] and given back when dropped, so that copies and scratch
/// space need no fresh allocation or zeroing once the pool has warmed up.
pub(super) struct Pooled {
    buf: Vec<f32>,
    len: usize,
}

impl Pooled {
    /// `len` elements whose values are whatever the buffer held last: for a destination
    /// that is written whole before it is read. Taken outside the blocks of a parallel
    /// pass (and split among them), so that what the pool holds does not depend on how
    /// the threads interleave.
    pub(super) fn scratch(len: usize) -> Pooled {
        // The smallest buffer that is long enough, else the longest (grown): each step
        // asks for the same lengths, so after one step nothing grows any more.
        let mut buf = {
            let mut pool = pool();
            let fits = (0..pool.len())
                .filter(|&i| pool[i].len() >= len)
                .min_by_key(|&i| pool[i].len());
            let pick = fits.or_else(|| (0..pool.len()).max_by_key(|&i| pool[i].len()));
            pick.map(|i| pool.swap_remove(i)).unwrap_or_default()
        };
        // Grown, never shrunk: zeroes are written only past the largest length so far.
        if buf.len() < len {
            buf.resize(len, 0.0);
        }
        Pooled { buf, len }
    }

    /// A copy of a tensor's data (dfdx 0.13 lends no slice of it).
    pub(super) fn copy_of(t: &Mat) -> Pooled {
        let (r, c) = *t.shape();
        let mut p = Pooled::scratch(r * c);
        t.copy_into(p.data_mut());
        p
    }

    pub(super) fn data(&self) -> &[f32] {
        &self.buf[..self.len]
    }

    pub(super) fn data_mut(&mut self) -> &mut [f32] {
        &mut self.buf[..self.len]
    }
}

impl Drop for Pooled {
    fn drop(&mut self) {
        let buf = std::mem::take(&mut self.buf);
        let mut pool = pool();
        if pool.len() < POOL_MAX {
            pool.push(buf);
        }
    }
}

/// The gradient buffers of the distinct tensors `keys` all at once (allocated as zeros
/// where absent), in their order: dfdx 0.13 lends one at a time.
pub(super) fn grad_bufs<'g>(
    grads: &'g mut Gradients<f32, Cpu>,
    keys: &[&Mat],
) -> Result<Vec<&'g mut [f32]>, CpuError> {
    for k in keys {
        grads.try_alloc_for(*k)?;
    }
    // Allocation is over, so the buffers stay where they are while the slices live.
    let mut spans: Vec<(*mut f32, usize)> = Vec::with_capacity(keys.len());
    for k in keys {
        let g = grads.get_or_alloc_mut(*k)?;
        spans.push((g.as_mut_ptr(), g.len()));
    }
    let mut sorted: Vec<(usize, usize)> = spans.iter().map(|&(p, l)| (p as usize, l)).collect();
    sorted.retain(|&(_, l)| l > 0);
    sorted.sort_unstable();
    assert!(
        sorted
            .windows(2)
            .all(|w| w[0].0 + std::mem::size_of::<f32>() * w[0].1 <= w[1].0),
        "gradient buffers of distinct tensors"
    );
    // SAFETY: each span is one live gradient buffer inside `grads`, borrowed mutably for
    // 'g, and no two overlap (asserted above).
    Ok(spans
        .into_iter()
        .map(|(p, l)| unsafe { std::slice::from_raw_parts_mut(p, l) })
        .collect())
}

elementwise_simd! {
    // `g = 0 + dy` where the ReLU was open (all of it without a ReLU), else `0`.
    fn mask_grad(g: &mut [f32], dy: &[f32], open: Option<&[bool]>) {
        match open {
            Some(open) => {
                // Branch-free, so that it vectorises: the bits of `0 + d` under an
                // all-ones mask where open, under zero (+0) where shut.
                for ((g, d), o) in g.iter_mut().zip(dy).zip(open) {
                    let keep = (-(*o as i32)) as u32;
                    *g = f32::from_bits((0.0 + d).to_bits() & keep);
                }
            }
            None => {
                for (g, d) in g.iter_mut().zip(dy) {
                    *g = 0.0 + d;
                }
            }
        }
    }
}

elementwise_simd! {
    // `g[r, j] = 0 + d[r, j]` where the ReLU was open, `h[r, j] > 0` (everywhere without
    // `open`), else `0`, for the `cols` columns of the row-major `g`; `d` and `h` are
    // blocks `(data, row_stride, first column)` of wider matrices.
    pub(super) fn masked_grad(
        g: &mut [f32],
        cols: usize,
        d: (&[f32], usize, usize),
        open: Option<(&[f32], usize, usize)>
    ) {
        let (d, d_rs, d_first) = d;
        for (r, g) in g.chunks_exact_mut(cols).enumerate() {
            let d = &d[r * d_rs + d_first..r * d_rs + d_first + cols];
            match open {
                Some((h, h_rs, h_first)) => {
                    let h = &h[r * h_rs + h_first..r * h_rs + h_first + cols];
                    // Branch-free, as in `mask_grad`.
                    for ((g, d), h) in g.iter_mut().zip(d).zip(h) {
                        let keep = (-((*h > 0.0) as i32)) as u32;
                        *g = f32::from_bits((0.0 + d).to_bits() & keep);
                    }
                }
                None => {
                    for (g, d) in g.iter_mut().zip(d) {
                        *g = 0.0 + d;
                    }
                }
            }
        }
    }
}

elementwise_simd! {
    // `db[j] += g[i, first + j]` for each row `i` in order, the rows of `g` `row_stride`
    // long.
    pub(super) fn add_row_sums(db: &mut [f32], g: &[f32], row_stride: usize, first: usize) {
        let cols = db.len();
        if cols == 0 {
            return;
        }
        for row in g.chunks_exact(row_stride) {
            for (d, gj) in db.iter_mut().zip(&row[first..first + cols]) {
                *d += gj;
            }
        }
    }
}

elementwise_simd! {
    // `y[i, first + j] = act(y[i, first + j] + b[j])` over the rows of `y`, each
    // `row_stride` long, the sum and `max(., 0)` in dfdx's order; where `open` is
    // given, it records `y > 0` at the same places.
    pub(super) fn add_bias_act(
        y: &mut [f32],
        bias: &[f32],
        relu: bool,
        block: (usize, usize),
        open: Option<&mut [bool]>
    ) {
        let (row_stride, first) = block;
        let cols = bias.len();
        let mut open = open;
        for (r, row) in y.chunks_exact_mut(row_stride).enumerate() {
            let row = &mut row[first..first + cols];
            for (v, bj) in row.iter_mut().zip(bias) {
                *v += bj;
                if relu {
                    *v = v.max(0.0);
                }
            }
            if let Some(open) = open.as_deref_mut() {
                let at = r * row_stride + first;
                for (o, v) in open[at..at + cols].iter_mut().zip(row.iter()) {
                    *o = *v > 0.0;
                }
            }
        }
    }
}

/// `Y (n x m) = act(X W + b)` for `X: n x k` into `y`, the sum and `max(., 0)` in dfdx's
/// order; where `open` is given, it records `Y > 0`.
pub(super) fn dense(
    kernels: Kernels,
    (n, k, m): (usize, usize, usize),
    y: &mut [f32],
    (x, w, bias): (View, View, &[f32]),
    relu: bool,
    open: Option<&mut [bool]>,
) {
    gemm(kernels, (n, k, m), y, false, x, w);
    add_bias_act(y, bias, relu, (m, 0), open);
}

/// The backward pass's first half, by row blocks: `G = 0 + dY` where the ReLU was open
/// (dfdx's ReLU then sum backward, `-0` made `+0`; all of `dY` without a ReLU, when
/// `open` is empty), then, given `W`'s values, `dX (n x k) += G (n x m) W^T (m x k)`.
fn input_grad_pass(
    kernels: Kernels,
    (n, k, m): (usize, usize, usize),
    g: &mut [f32],
    dy: &[f32],
    open: &[bool],
    input: Option<(&Values, &mut [f32])>,
) {
    let work = if input.is_some() { n * m * k } else { n * m };
    let rows = row_ranges(n, work, k >= MIN_SPLIT_COLS);
    let (w, dx) = input.unzip();
    let mut dx_blocks = dx.map(|dx| split_rows(dx, k, &rows).into_iter());
    let blocks: Vec<_> = rows
        .iter()
        .zip(split_rows(g, m, &rows))
        .map(|(r, g)| (r, g, dx_blocks.as_mut().and_then(Iterator::next)))
        .collect();
    run_blocks(blocks, |(r, g, dx)| {
        let open = (!open.is_empty()).then(|| &open[r.start * m..r.end * m]);
        mask_grad(g, &dy[r.start * m..r.end * m], open);
        if let (Some(w), Some(dx)) = (w, dx) {
            let (gv, wt) = (View::rows(g, m), View::transposed(w.data(), m));
            gemm(kernels, (r.len(), m, k), dx, true, gv, wt);
        }
    });
}

/// A layer's parameter gradients `dW (k x m)` and `db` cut into the blocks of a pass
/// over `n` rows of `G`: `(dW's rows, db's first column, db's block, dW's block)`, by
/// `dW`'s rows and `db`'s columns, so that each element is still summed over every row
/// of `G` in order.
pub(super) type ParamGradBlock<'a> = (Range<usize>, usize, &'a mut [f32], &'a mut [f32]);

/// See [`ParamGradBlock`].
pub(super) fn param_grad_blocks<'a>(
    (n, k, m): (usize, usize, usize),
    db: &'a mut [f32],
    dw: &'a mut [f32],
) -> Vec<ParamGradBlock<'a>> {
    let parts = if m >= MIN_SPLIT_COLS {
        row_blocks(k, k * n * m)
    } else {
        1
    };
    let (w_rows, b_cols) = (ranges(k, parts), ranges(m, parts));
    let (dbs, dws) = (split_rows(db, 1, &b_cols), split_rows(dw, m, &w_rows));
    let blocks = w_rows.into_iter().zip(b_cols).zip(dbs).zip(dws);
    blocks
        .map(|(((r, c), db), dw)| (r, c.start, db, dw))
        .collect()
}

/// One block of a layer's parameter gradients: `db += sum_rows G[:, first..]` and
/// `dW_block += X^T_block G` (`G: n x m`), where `xt` is `rows` rows of `X^T`.
pub(super) fn add_param_grads(
    kernels: Kernels,
    (n, m): (usize, usize),
    g: &[f32],
    (xt, rows): (View, usize),
    (db, first): (&mut [f32], usize),
    dw: &mut [f32],
) {
    add_row_sums(db, g, m, first);
    gemm(kernels, (rows, n, m), dw, true, xt, View::rows(g, m));
}

/// The backward pass's second half: `db += sum_rows G` and `dW (k x m) += X^T (k x n)
/// G (n x m)`, by [`param_grad_blocks`].
fn param_grad_pass(
    kernels: Kernels,
    (n, k, m): (usize, usize, usize),
    g: &[f32],
    x: &[f32],
    db: &mut [f32],
    dw: &mut [f32],
) {
    run_blocks(param_grad_blocks((n, k, m), db, dw), |(r, c, db, dw)| {
        let xt = View::block_transposed(x, k, r.start);
        add_param_grads(kernels, (n, m), g, (xt, r.len()), (db, c), dw);
    });
}

/// dfdx's four ops: `relu?(x W + broadcast(b))`.
fn linear_dfdx<T, R>(x: Mat<T>, w: Mat<R>, b: Mat<R>, relu: bool) -> Mat<T>
where
    T: Tape<f32, Cpu> + Merge<R>,
    R: Tape<f32, Cpu>,
{
    let n = x.shape().0;
    let out = w.shape().1;
    let b = b
        .reshape_like(&(out,))
        .broadcast_like::<_, Axis<0>>(&(n, out));
    let y = x.matmul(w) + b;
    if relu {
        y.relu()
    } else {
        y
    }
}

/// The dense layer `act(x W + b)` (`x: n x k`, `W: k x m`, `b: 1 x m`) as one tape op;
/// see the module doc. Parameters carrying a tape get `dW` and `db`; `x` gets `dX` when
/// it carries a tape and `input_grad` is set.
pub fn linear<T, R>(x: Mat<T>, w: Mat<R>, b: Mat<R>, relu: bool, input_grad: bool) -> Mat<T>
where
    T: Tape<f32, Cpu> + Merge<R>,
    R: Tape<f32, Cpu>,
{
    linear_with_values(x, (w, b), None, relu, input_grad)
}

/// A layer's `(W, b)` values, shared with their owner (see [`linear_with_values`]).
pub type SharedValues = (Arc<Vec<f32>>, Arc<Vec<f32>>);

/// A parameter's values for [`linear_with_values`]: shared with its owner, or copied
/// out of its tensor.
enum Values {
    Shared(Arc<Vec<f32>>),
    Copied(Pooled),
}

impl Values {
    fn of(t: &Mat, shared: Option<Arc<Vec<f32>>>) -> Values {
        match shared {
            Some(v) => {
                assert_eq!(v.len(), t.shape().0 * t.shape().1, "values' size");
                Values::Shared(v)
            }
            None => Values::Copied(Pooled::copy_of(t)),
        }
    }

    fn data(&self) -> &[f32] {
        match self {
            Values::Shared(v) => v,
            Values::Copied(c) => c.data(),
        }
    }
}

/// [`linear`] given `W`'s and `b`'s values, which it then reads instead of copying
/// them out of the tensors (they must be equal: the owner keeps them so, see
/// [`crate::agents::nets::Mlp`]). [`Kernels::Dfdx`] reads the tensors.
pub fn linear_with_values<T, R>(
    x: Mat<T>,
    (w, b): (Mat<R>, Mat<R>),
    values: Option<SharedValues>,
    relu: bool,
    input_grad: bool,
) -> Mat<T>
where
    T: Tape<f32, Cpu> + Merge<R>,
    R: Tape<f32, Cpu>,
{
    let kernels = current_kernels();
    if kernels == Kernels::Dfdx {
        return linear_dfdx(x, w, b, relu);
    }
    let (n, k) = *x.shape();
    let m = w.shape().1;
    assert_eq!(w.shape().0, k, "layer input size");
    assert_eq!(*b.shape(), (1, m), "bias shape");
    let (x, x_tape) = x.split_tape();
    let (w, w_tape) = w.split_tape();
    let (b, b_tape) = b.split_tape();

    let param_grads = R::OWNS_TAPE;
    let x_grad = T::OWNS_TAPE && input_grad;
    let backward = param_grads || x_grad;

    // Y = act(X W + b), summed as dfdx does: the product, then + b, then max(., 0);
    // by row blocks (see `parallel`), each block's product on its own thread.
    let (w_values, b_values) = values.unzip();
    let bias = Values::of(&b, b_values);
    let (xv, wv) = (Pooled::copy_of(&x), Values::of(&w, w_values));
    let rows = row_ranges(n, n * k * m, m >= MIN_SPLIT_COLS);
    let mut y = vec![0.0f32; n * m];
    // Where the ReLU passes gradient (Y > 0), kept for the backward pass.
    let mut open: Vec<bool> = vec![false; if relu && backward { n * m } else { 0 }];
    {
        let mut open_blocks =
            (!open.is_empty()).then(|| split_rows(&mut open, m, &rows).into_iter());
        let blocks: Vec<_> = rows
            .iter()
            .zip(split_rows(&mut y, m, &rows))
            .map(|(r, y)| (r, y, open_blocks.as_mut().and_then(Iterator::next)))
            .collect();
        let (xd, wd, bd) = (xv.data(), wv.data(), bias.data());
        run_blocks(blocks, |(r, y, open)| {
            let x_rows = View::rows(&xd[r.start * k..r.end * k], k);
            dense(
                kernels,
                (r.len(), k, m),
                y,
                (x_rows, View::rows(wd, m), bd),
                relu,
                open,
            );
        });
    }
    // The backward pass reads X (for dW) and W (for dX): it keeps those copies.
    let xv = (backward && param_grads).then_some(xv);
    let wv = (backward && x_grad).then_some(wv);
    let y = x.device().tensor_from_vec(y, (n, m));

    let mut tape = x_tape.merge(w_tape).merge(b_tape);
    if backward {
        let y_key = y.clone();
        tape.add_backward_op(move |grads| {
            let mut keys = vec![&y_key];
            if xv.is_some() {
                keys.extend([&b, &w]);
            }
            if wv.is_some() {
                keys.push(&x);
            }
            let mut bufs = grad_bufs(grads, &keys)?.into_iter();
            let dy = bufs.next().expect("dY");
            let (db, dw) = match xv {
                Some(_) => (bufs.next(), bufs.next()),
                None => (None, None),
            };
            let dx = bufs.next();
            // G, the masked output gradient.
            let mut g = Pooled::scratch(n * m);
            let g = g.data_mut();
            input_grad_pass(kernels, (n, k, m), g, dy, &open, wv.as_ref().zip(dx));
            if let (Some(xv), Some(db), Some(dw)) = (&xv, db, dw) {
                param_grad_pass(kernels, (n, k, m), g, xv.data(), db, dw);
            }
            Ok(())
        });
    }
    y.put_tape(tape)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::tensor::{device, mat, Traced};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const SEED: u64 = 3;

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|f| f.to_bits()).collect()
    }

    /// A layer's output, `dX`, and `(dW, db)` when its parameters were traced.
    struct LayerGrads {
        y: Vec<f32>,
        dx: Vec<f32>,
        params: Option<(Vec<f32>, Vec<f32>)>,
    }

    /// Output and every gradient of `sum(layer(x) * C)` for a layer of `n x k -> m`
    /// under `kernels`, with parameters traced or frozen.
    fn layer_and_grads(
        kernels: Kernels,
        (n, k, m): (usize, usize, usize),
        relu: bool,
        traced_params: bool,
    ) -> LayerGrads {
        let dev = device();
        let mut rng = ChaCha8Rng::seed_from_u64(SEED);
        let mut draw = |len| (0..len).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
        let (x, w, b, c) = (
            mat(&dev, draw(n * k), n, k),
            mat(&dev, draw(k * m), k, m),
            mat(&dev, draw(m), 1, m),
            mat(&dev, draw(n * m), n, m),
        );
        with_kernels(kernels, || {
            let xt: Traced = x.clone().traced(Gradients::leaky());
            let (y, wb) = if traced_params {
                let (wt, bt) = (
                    w.clone().traced(Gradients::leaky()),
                    b.clone().traced(Gradients::leaky()),
                );
                (linear(xt, wt, bt, relu, true), true)
            } else {
                (linear(xt, w.clone(), b.clone(), relu, true), false)
            };
            let yv = y.retaped::<NoneTape>().as_vec();
            let grads = (y * c.clone()).sum::<(), _>().backward();
            let gx = grads.get(&x).as_vec();
            let gp = wb.then(|| (grads.get(&w).as_vec(), grads.get(&b).as_vec()));
            LayerGrads {
                y: yv,
                dx: gx,
                params: gp,
            }
        })
    }

    #[test]
    fn fused_layer_on_gemm_0_15_is_bit_identical_to_dfdx_ops() {
        for (shape, relu, traced) in [
            ((37, 300, 23), true, true),
            ((37, 300, 23), false, true),
            ((64, 14, 512), true, false),
            ((5, 512, 1), false, true),
        ] {
            let ours = layer_and_grads(Kernels::Gemm015, shape, relu, traced);
            let dfdx = layer_and_grads(Kernels::Dfdx, shape, relu, traced);
            assert_eq!(bits(&ours.y), bits(&dfdx.y), "{shape:?} output");
            assert_eq!(bits(&ours.dx), bits(&dfdx.dx), "{shape:?} dX");
            assert_eq!(ours.params.is_some(), traced);
            if let (Some((w1, b1)), Some((w2, b2))) = (&ours.params, &dfdx.params) {
                assert_eq!(bits(w1), bits(w2), "{shape:?} dW");
                assert_eq!(bits(b1), bits(b2), "{shape:?} db");
            }
            assert!(ours.dx.iter().any(|g| *g != 0.0));
        }
    }

    /// Relative Frobenius distance `|a - b| / |b|`.
    fn rel_dist(a: &[f32], b: &[f32]) -> f64 {
        let num: f64 = a
            .iter()
            .zip(b)
            .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
            .sum();
        let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
        (num / den).sqrt()
    }

    /// The fast kernels sum in another order; with inputs in [-1, 1] and sums of up to
    /// 512 terms, f32 rounding keeps them within 1e-5 of gemm 0.15 relative to the norm.
    const FAST_REL_TOL: f64 = 1e-5;

    #[test]
    fn fused_layer_on_gemm_0_19_agrees_with_dfdx_to_rounding() {
        for shape in [
            (256, 14, 512),
            (256, 512, 512),
            (256, 512, 1),
            (100, 400, 300),
        ] {
            let ours = layer_and_grads(Kernels::Fast, shape, true, true);
            let dfdx = layer_and_grads(Kernels::Dfdx, shape, true, true);
            assert!(
                rel_dist(&ours.y, &dfdx.y) < FAST_REL_TOL,
                "{shape:?} output"
            );
            assert!(rel_dist(&ours.dx, &dfdx.dx) < FAST_REL_TOL, "{shape:?} dX");
            let ((w1, b1), (w2, b2)) = (ours.params.unwrap(), dfdx.params.unwrap());
            assert!(rel_dist(&w1, &w2) < FAST_REL_TOL, "{shape:?} dW");
            assert!(rel_dist(&b1, &b2) < FAST_REL_TOL, "{shape:?} db");
        }
    }

    #[test]
    fn frozen_parameters_get_no_gradient_and_inputs_still_do() {
        let dev = device();
        let x = mat(&dev, vec![1.0, 2.0, 3.0, 4.0], 2, 2);
        let w = mat(&dev, vec![1.0, 0.0, -1.0, 2.0], 2, 2);
        let b = mat(&dev, vec![0.5, -10.0], 1, 2);
        let xt: Traced = x.clone().traced(Gradients::leaky());
        // Y = relu(X W + b) = relu([[-1 + .5, 4 - 10], [-1 + .5, 8 - 10]]) = 0: no gradient
        // passes; without ReLU every entry of dY = 1 reaches dX = 1 W^T.
        let y = linear(xt, w.clone(), b.clone(), false, true);
        let grads = y.sum::<(), _>().backward();
        assert_eq!(grads.get(&x).as_vec(), vec![1.0, 1.0, 1.0, 1.0]);
        assert!(std::panic::catch_unwind(|| grads.get(&w)).is_err());
        let xt: Traced = x.clone().traced(Gradients::leaky());
        let y = linear(xt, w.clone(), b, true, true);
        assert_eq!(y.retaped::<NoneTape>().as_vec(), vec![0.0; 4]);
        let grads = y.sum::<(), _>().backward();
        assert_eq!(grads.get(&x).as_vec(), vec![0.0; 4]);
    }

    #[test]
    fn an_input_marked_gradient_free_gets_none() {
        let dev = device();
        let x = mat(&dev, vec![1.0, 2.0], 1, 2);
        let w = mat(&dev, vec![1.0, 2.0], 2, 1);
        let b = mat(&dev, vec![0.0], 1, 1);
        let xt: Traced = x.clone().traced(Gradients::leaky());
        let wt = w.clone().traced(Gradients::leaky());
        let bt = b.clone().traced(Gradients::leaky());
        let grads = linear(xt, wt, bt, false, false).sum::<(), _>().backward();
        // dW = X^T = (1, 2), db = 1; dX not computed.
        assert_eq!(grads.get(&w).as_vec(), vec![1.0, 2.0]);
        assert_eq!(grads.get(&b).as_vec(), vec![1.0]);
        assert!(std::panic::catch_unwind(|| grads.get(&x)).is_err());
    }
}
