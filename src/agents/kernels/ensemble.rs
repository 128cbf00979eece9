//! An ensemble of same-shaped MLPs on one input, the M critics (or the W target
//! networks), as one dfdx tape op.
//!
//! The members' first layers read the same input, so they are one product against the
//! members' weights side by side; each member's later layers run member by member, one
//! member's whole chain before the next, so that its activations are still in cache
//! when the next layer (and, backward, the next gradient) reads them. The outputs lie
//! side by side, `[f_1(X) | ... | f_M(X)]` (`n x M`, for networks of one output): the
//! table of values the target rules read row by row.
//!
//! On several threads (the `parallel` module) the forward pass runs by blocks of rows,
//! each block through every layer of every member with no wait between layers (a last
//! layer of one output, a matrix-vector product, runs whole after them); the backward
//! pass runs its gradient chains (and the input's gradient) by the same row blocks,
//! then every `dW_l,i` by blocks of its rows and `db_l,i` by blocks of its columns. Each
//! element is summed as on one thread, so the bits do not depend on the thread count.
//! On the fast kernels, the backward pass first writes the larger `W_l,i^T` out
//! row-major (`transpose`), once for every row block, for its products `G W^T`.
//!
//! ```text
//! forward    H_0 = act(X [W_0,1 | ... | W_0,M] + [b_0,1 | ... | b_0,M])     one product
//!            H_l,i = act(H_l-1,i W_l,i + b_l,i)        l = 1..L-1, member by member
//! backward   G_L-1,i = dY_i (* 1[Y_i > 0] with a last ReLU)
//!            db_l,i += sum_rows G_l,i,   dW_l,i += H_l-1,i^T G_l,i     (H_-1 = X)
//!            G_l-1,i = (G_l,i W_l,i^T) * 1[H_l-1,i > 0]
//! ```
//!
//! The whole ensemble is one tape node: its hidden activations and their gradients are
//! the op's own buffers, never dfdx tensors, so nothing is copied out of dfdx but the
//! input (once, for every member) and the weights, and no gradient buffer is
//! zero-filled for them. (One node per layer would force the backward pass to run
//! layer by layer across all members; on a CPU with a 512 KB L2 cache that streams
//! every member's activations from L3, and measured slower than the members one by
//! one.) Each member's sums are those of [`super::linear::linear`] on its own network:
//! a product's column depends only on its own operand columns, and the bias, ReLU and
//! mask are element-wise (the mask's `0 + d` turns `-0` into `+0` as dfdx's sum does),
//! so on [`Kernels::Gemm015`] the ensemble is bit-identical to the M networks one by
//! one (tested below, and through the whole update in `engine::reference`). The input
//! gets a gradient only when asked, `dX += sum_i G_0,i W_0,i^T` in member order (one
//! network's pass through frozen parameters, the actor's through a critic); a batch of
//! state-action pairs needs none.

use super::context::current_kernels;
use super::linear::{
    add_bias_act, add_param_grads, dense, gemm, gemm_block, grad_bufs, masked_grad,
    param_grad_blocks, Kernels, Pooled, View,
};
use super::parallel::{
    elementwise_parts, ranges, row_ranges, run_blocks, split_rows, MIN_SPLIT_COLS,
};
use super::transpose::{transpose_columns, transposed_stride, MIN_TRANSPOSED};
use crate::agents::tensor::Mat;
use dfdx::prelude::*;
use std::ops::Range;
use std::sync::Arc;

/// One layer of one member: its parameters `W: d_l x d_l+1` and `b: 1 x d_l+1` (with
/// their tapes, as keys of their gradients) and their values, which the op reads
/// instead of copying them out of the tensors.
pub struct LayerParams<R> {
    /// The weights.
    pub w: Mat<R>,
    /// The bias.
    pub b: Mat<R>,
    /// `W`'s values, row-major.
    pub w_values: Arc<Vec<f32>>,
    /// `b`'s values.
    pub b_values: Arc<Vec<f32>>,
}

/// One member's layers, first to last.
pub type MemberLayers<R> = Vec<LayerParams<R>>;

/// The MLPs `members` (all of the same sizes, ReLU between layers and after the last
/// when `relu_last`) on the shared input `x` (`n x d_0`) as one tape op (see the module
/// doc): returns `[f_1(x) | ... | f_M(x)]`. Parameters carrying a tape get their
/// gradients; `x` gets one when it carries a tape and `input_grad` is set.
/// [`Kernels::Dfdx`] has no ensemble form of its own: it
/// computes the products as [`Kernels::Gemm015`] does, which are dfdx's.
pub fn ensemble_mlp<T, R>(
    x: Mat<T>,
    members: Vec<MemberLayers<R>>,
    relu_last: bool,
    input_grad: bool,
) -> Mat<T>
where
    T: Tape<f32, Cpu> + Merge<R>,
    R: Tape<f32, Cpu>,
{
    let kernels = match current_kernels() {
        Kernels::Dfdx => Kernels::Gemm015,
        k => k,
    };
    let count = members.len();
    assert!(count >= 1, "an ensemble needs a member");
    let depth = members[0].len();
    assert!(depth >= 1, "a network needs a layer");
    // d_0 .. d_L, the same for every member.
    let mut sizes = vec![members[0][0].w.shape().0];
    sizes.extend(members[0].iter().map(|p| p.w.shape().1));
    let (n, d0) = *x.shape();
    assert_eq!(d0, sizes[0], "input width");
    let relu_after = |l: usize| l + 1 < depth || relu_last;

    let (x, mut tape) = x.split_tape();
    let mut weights: Vec<Vec<Mat>> = Vec::with_capacity(count);
    let mut biases: Vec<Vec<Mat>> = Vec::with_capacity(count);
    // wv[i][l], bv[i][l]: member i's values of W_l and b_l.
    let mut wv: Vec<Vec<Arc<Vec<f32>>>> = Vec::with_capacity(count);
    let mut bv: Vec<Vec<Arc<Vec<f32>>>> = Vec::with_capacity(count);
    for layers in members {
        assert_eq!(layers.len(), depth, "every member as deep");
        let (mut ws, mut bs) = (Vec::with_capacity(depth), Vec::with_capacity(depth));
        let (mut wvs, mut bvs) = (Vec::with_capacity(depth), Vec::with_capacity(depth));
        for (l, p) in layers.into_iter().enumerate() {
            let (k, m) = (sizes[l], sizes[l + 1]);
            assert_eq!(*p.w.shape(), (k, m), "every member alike");
            assert_eq!(*p.b.shape(), (1, m), "every member alike");
            assert!(
                p.w_values.len() == k * m && p.b_values.len() == m,
                "values' sizes"
            );
            let (w, w_tape) = p.w.split_tape();
            let (b, b_tape) = p.b.split_tape();
            tape = tape.merge(w_tape).merge(b_tape);
            ws.push(w);
            bs.push(b);
            wvs.push(p.w_values);
            bvs.push(p.b_values);
        }
        weights.push(ws);
        biases.push(bs);
        wv.push(wvs);
        bv.push(bvs);
    }
    let param_grads = R::OWNS_TAPE;
    let x_grad = T::OWNS_TAPE && input_grad;
    let backward = param_grads || x_grad;

    let xv = Pooled::copy_of(&x);

    // The first layers side by side: [W_0,1 | ... | W_0,M] and [b_0,1 | ... | b_0,M].
    let (d1, w0) = (sizes[1], count * sizes[1]);
    let mut w_side = Vec::with_capacity(d0 * w0);
    for r in 0..d0 {
        for w in &wv {
            w_side.extend_from_slice(&w[0][r * d1..(r + 1) * d1]);
        }
    }
    let b0: Vec<f32> = bv.iter().flat_map(|b| b[0].iter().copied()).collect();
    let out = sizes[depth];
    let width = count * out;

    // Rows go through the whole chain block by block (see `parallel`), each block on
    // its own thread; a last layer of one output is a matrix-vector product, which
    // runs whole, member by member, after the blocks (on one block, in its chain).
    let hidden_split = w0 >= MIN_SPLIT_COLS && (2..depth).all(|j| sizes[j] >= MIN_SPLIT_COLS);
    let work = n * (d0 * w0 + count * (1..depth).map(|l| sizes[l] * sizes[l + 1]).sum::<usize>());
    let rows = row_ranges(n, work, hidden_split);
    let last_whole = rows.len() > 1 && depth >= 2 && out < MIN_SPLIT_COLS;
    let mut y = vec![0.0f32; n * width];
    // H_0 (all members), and hidden[i][l - 1] = H_l,i for l = 1..L-2: the backward
    // pass keeps them; without one, the members take turns in one member's buffers
    // (unless a last layer runs whole after them), which stay in cache.
    let mut h0 = Pooled::scratch(if depth == 1 { 0 } else { n * w0 });
    let kept = if backward || last_whole { count } else { 1 };
    let mut hidden: Vec<Vec<Pooled>> = (0..kept)
        .map(|_| (2..depth).map(|j| Pooled::scratch(n * sizes[j])).collect())
        .collect();
    {
        let mut h0_blocks = (depth > 1).then(|| split_rows(h0.data_mut(), w0, &rows).into_iter());
        let mut hidden_blocks: Vec<Vec<_>> = hidden
            .iter_mut()
            .map(|layers| {
                let layers = layers.iter_mut().zip(2..depth);
                layers
                    .map(|(h, j)| split_rows(h.data_mut(), sizes[j], &rows).into_iter())
                    .collect()
            })
            .collect();
        let blocks: Vec<_> = rows
            .iter()
            .zip(split_rows(&mut y, width, &rows))
            .map(|(r, y)| {
                let h0 = h0_blocks.as_mut().and_then(Iterator::next);
                let hidden: Vec<Vec<&mut [f32]>> = hidden_blocks
                    .iter_mut()
                    .map(|layers| {
                        layers
                            .iter_mut()
                            .map(|h| h.next().expect("a block"))
                            .collect()
                    })
                    .collect();
                (r, y, h0, hidden)
            })
            .collect();
        let (xd, wside) = (xv.data(), &w_side[..]);
        run_blocks(blocks, |(r, y, h0, mut hidden)| {
            // H_0 = act(X [W_0,1 | ... | W_0,M] + [b_0,1 | ... | b_0,M]), one product
            // (into Y itself for networks of one layer).
            let first = (
                View::rows(&xd[r.start * d0..r.end * d0], d0),
                View::rows(wside, w0),
                &b0[..],
            );
            let shape = (r.len(), d0, w0);
            let Some(h0) = h0 else {
                dense(kernels, shape, y, first, relu_after(0), None);
                return;
            };
            dense(kernels, shape, h0, first, relu_after(0), None);
            // Member by member: H_l,i = act(H_l-1,i W_l,i + b_l,i), the last layer's
            // output into its block of Y.
            for i in 0..count {
                let chain = &mut hidden[i.min(kept - 1)];
                for l in 1..depth {
                    let (k, m) = (sizes[l], sizes[l + 1]);
                    let (done, rest) = chain.split_at_mut(l - 1);
                    let a = match l {
                        1 => View::block(h0, w0, i * k),
                        _ => View::rows(&done[l - 2][..], k),
                    };
                    let b = View::rows(&wv[i][l], m);
                    if l + 1 < depth {
                        let layer = (a, b, &bv[i][l][..]);
                        dense(
                            kernels,
                            (r.len(), k, m),
                            rest[0],
                            layer,
                            relu_after(l),
                            None,
                        );
                    } else if !last_whole {
                        gemm_block(kernels, (r.len(), k, m), (y, width, i * m), false, a, b);
                        add_bias_act(y, &bv[i][l], relu_after(l), (width, i * m), None);
                    }
                }
            }
        });
    }
    if last_whole {
        let (l, k) = (depth - 1, sizes[depth - 1]);
        let mut columns = vec![vec![0.0f32; n * out]; count];
        let (h0, hidden) = (&h0, &hidden);
        run_blocks(columns.iter_mut().enumerate().collect(), |(i, column)| {
            let a = match l {
                1 => View::block(h0.data(), w0, i * k),
                _ => View::rows(hidden[i][l - 2].data(), k),
            };
            let layer = (a, View::rows(&wv[i][l], out), &bv[i][l][..]);
            dense(kernels, (n, k, out), column, layer, relu_after(l), None);
        });
        for (i, column) in columns.iter().enumerate() {
            for (row, c) in y.chunks_exact_mut(width).zip(column.chunks_exact(out)) {
                row[i * out..(i + 1) * out].copy_from_slice(c);
            }
        }
    }
    // The ReLU masks read the forward values: H_l's for the hidden layers, Y's own for
    // a last ReLU (then kept).
    let y_values = (backward && relu_last).then(|| y.clone());
    let y = x.device().tensor_from_vec(y, (n, width));
    if backward {
        let y_key = y.clone();
        tape.add_backward_op(move |grads| {
            let transposed = TransposedWeights::new(kernels, &wv, &sizes, x_grad);
            let back = BackwardPass {
                kernels,
                n,
                sizes: &sizes,
                x: xv.data(),
                h0: h0.data(),
                hidden: &hidden,
                wv: &wv,
                transposed: &transposed,
                y_open: y_values.as_deref(),
            };
            let input = x_grad.then_some(&x);
            let params = param_grads.then_some((&weights[..], &biases[..]));
            let rows = back.row_blocks(x_grad);
            if rows.len() == 1 {
                back.on_one_block(grads, &y_key, input, params)
            } else {
                back.by_row_blocks(grads, &rows, &y_key, input, params)
            }
        });
    }
    y.put_tape(tape)
}

/// The backward pass of [`ensemble_mlp`]: what each member's layers read in the
/// forward pass, and the members' weights.
struct BackwardPass<'a> {
    kernels: Kernels,
    /// Rows of the batch.
    n: usize,
    /// `d_0 .. d_L`.
    sizes: &'a [usize],
    /// The input, `n x d_0`.
    x: &'a [f32],
    /// `H_0` of every member side by side, `n x M d_1`.
    h0: &'a [f32],
    /// `hidden[i][l - 1] = H_l,i`, `l = 1..L-2`.
    hidden: &'a [Vec<Pooled>],
    /// `wv[i][l]`: member i's `W_l`, row-major.
    wv: &'a [Vec<Arc<Vec<f32>>>],
    /// Those `W_l,i^T` written out for their input-gradient products.
    transposed: &'a TransposedWeights,
    /// The output `Y`, where a last ReLU masks its gradient.
    y_open: Option<&'a [f32]>,
}

/// The members' `W_l^T` written out row-major (see [`super::transpose`]) where the fast
/// kernels compute `G_l W_l^T` and `W_l` has at least [`MIN_TRANSPOSED`] elements: for
/// every layer but the first, and for the first where the input gets a gradient.
/// `at[i][l]` is where member `i`'s `W_l^T` starts in `buf`, its rows
/// `transposed_stride(d_l)` apart. Which are written depends on the networks' sizes,
/// the kernels and whether the input gets a gradient, never on the thread count, and
/// the copy changes no product's bits.
struct TransposedWeights {
    buf: Pooled,
    at: Vec<Vec<Option<usize>>>,
}

impl TransposedWeights {
    /// The copies for the members' weights `wv` (sizes `d_0 .. d_L` in `sizes`), each
    /// written by blocks of its rows on the pool.
    fn new(kernels: Kernels, wv: &[Vec<Arc<Vec<f32>>>], sizes: &[usize], x_grad: bool) -> Self {
        let depth = sizes.len() - 1;
        let mut len = 0;
        let at: Vec<Vec<Option<usize>>> = wv
            .iter()
            .map(|_| {
                (0..depth)
                    .map(|l| {
                        let (k, m) = (sizes[l], sizes[l + 1]);
                        let wanted = kernels == Kernels::Fast
                            && (l > 0 || x_grad)
                            && k * m >= MIN_TRANSPOSED;
                        wanted.then(|| {
                            let start = len;
                            len += m * transposed_stride(k);
                            start
                        })
                    })
                    .collect()
            })
            .collect();
        let mut buf = Pooled::scratch(len);
        let mut rest = buf.data_mut();
        let mut units = Vec::new();
        for (layers, w) in at.iter().zip(wv) {
            for (l, _) in layers.iter().enumerate().filter(|(_, a)| a.is_some()) {
                let (k, m, stride) = (sizes[l], sizes[l + 1], transposed_stride(sizes[l]));
                let (mine, tail) = std::mem::take(&mut rest).split_at_mut(m * stride);
                rest = tail;
                let cols = ranges(m, elementwise_parts(k * m));
                for (c, dst) in cols.iter().zip(split_rows(mine, stride, &cols)) {
                    units.push((&w[l][..], (k, m), c.clone(), dst, stride));
                }
            }
        }
        run_blocks(units, |(w, shape, c, dst, stride)| {
            transpose_columns(w, shape, c, dst, stride)
        });
        TransposedWeights { buf, at }
    }
}

/// Each member's `(W_l, b_l)` tensors, the keys of their gradients.
type ParamKeys<'a> = (&'a [Vec<Mat>], &'a [Vec<Mat>]);

impl BackwardPass<'_> {
    fn count(&self) -> usize {
        self.wv.len()
    }

    fn depth(&self) -> usize {
        self.sizes.len() - 1
    }

    /// `M d_L`, the width of `Y`.
    fn width(&self) -> usize {
        self.count() * self.sizes[self.depth()]
    }

    /// `G_l,i` for one member's every layer, `n x d_l+1` each: the length of their
    /// buffer.
    fn chain_len(&self) -> usize {
        self.sizes[1..].iter().map(|m| self.n * m).sum()
    }

    /// The row blocks of the gradient chains: none where a product of them has one
    /// output column (see `parallel`).
    fn row_blocks(&self, x_grad: bool) -> Vec<Range<usize>> {
        let (s, depth) = (self.sizes, self.depth());
        let splits =
            (1..depth).all(|l| s[l] >= MIN_SPLIT_COLS) && (!x_grad || s[0] >= MIN_SPLIT_COLS);
        let chain: usize = (1..depth).map(|l| s[l] * s[l + 1]).sum();
        let work = self.n * self.count() * (chain + if x_grad { s[0] * s[1] } else { 0 });
        row_ranges(self.n, work, splits)
    }

    /// Rows `r` of `H_l-1,i`, the input of member `i`'s layer `l >= 1`, as `(data, row
    /// stride, first column)`.
    fn input_rows(&self, i: usize, l: usize, r: &Range<usize>) -> (&[f32], usize, usize) {
        let k = self.sizes[l];
        let w0 = self.count() * self.sizes[1];
        match l {
            1 => (&self.h0[r.start * w0..r.end * w0], w0, i * k),
            _ => (&self.hidden[i][l - 2].data()[r.start * k..r.end * k], k, 0),
        }
    }

    /// `W_l,i^T`, the right operand of `G_l,i W_l,i^T`: its copy where written, else a
    /// view of `W_l,i`.
    fn weights_transposed(&self, i: usize, l: usize) -> View<'_> {
        let (k, m) = (self.sizes[l], self.sizes[l + 1]);
        match self.transposed.at[i][l] {
            Some(at) => View::block(&self.transposed.buf.data()[at..], transposed_stride(k), 0),
            None => View::transposed(&self.wv[i][l], m),
        }
    }

    /// `H_l-1,i^T` (`H_-1 = X`) from its row `first` on: the left operand of a block of
    /// `dW_l,i`'s rows.
    fn input_transposed(&self, i: usize, l: usize, first: usize) -> View<'_> {
        let w0 = self.count() * self.sizes[1];
        match l {
            0 => View::block_transposed(self.x, self.sizes[0], first),
            1 => View::block_transposed(self.h0, w0, i * self.sizes[1] + first),
            _ => View::block_transposed(self.hidden[i][l - 2].data(), self.sizes[l], first),
        }
    }

    /// Member `i`'s gradients on rows `r` (`dy`: those rows of `dY`), top layer down
    /// into `gs`, each `G_l,i` handed to `done` once final; then, given `dx` (those rows
    /// of `dX`), `dX += G_0,i W_0,i^T`. `d_buf` holds `r` rows of the widest layer.
    fn member_chain(
        &self,
        (i, r): (usize, &Range<usize>),
        dy: &[f32],
        gs: &mut [&mut [f32]],
        d_buf: &mut [f32],
        dx: Option<&mut [f32]>,
        done: &mut dyn FnMut(usize, &[f32]),
    ) {
        let (s, top, kernels) = (self.sizes, self.depth() - 1, self.kernels);
        let (out, width) = (s[top + 1], self.width());
        // G_L-1,i = 0 + dY_i (masked by Y_i > 0 with a last ReLU).
        let open = self
            .y_open
            .map(|v| (&v[r.start * width..r.end * width], width, i * out));
        masked_grad(&mut *gs[top], out, (dy, width, i * out), open);
        done(top, gs[top]);
        for l in (1..=top).rev() {
            let (k, m) = (s[l], s[l + 1]);
            // G_l-1,i = (G_l,i W_l,i^T) * 1[H_l-1,i > 0]
            let d = &mut d_buf[..r.len() * k];
            let (below, above) = gs.split_at_mut(l);
            let (gv, wt) = (View::rows(above[0], m), self.weights_transposed(i, l));
            gemm(kernels, (r.len(), m, k), d, false, gv, wt);
            masked_grad(
                &mut *below[l - 1],
                k,
                (d, k, 0),
                Some(self.input_rows(i, l, r)),
            );
            done(l - 1, below[l - 1]);
        }
        if let Some(dx) = dx {
            self.add_input_grad(i, gs[0], dx);
        }
    }

    /// `dX += G_0,i W_0,i^T` on the rows of `g0` (`G_0,i`) and `dx` (those of `dX`).
    fn add_input_grad(&self, i: usize, g0: &[f32], dx: &mut [f32]) {
        let (d0, d1) = (self.sizes[0], self.sizes[1]);
        let (gv, wt) = (View::rows(g0, d1), self.weights_transposed(i, 0));
        gemm(self.kernels, (g0.len() / d1, d1, d0), dx, true, gv, wt);
    }

    /// `db_l,i[c..] += sum over rows of G_l,i` and `dW_l,i[r] += H_l-1,i^T[r] G_l,i`
    /// for a block of `dW`'s rows `r` and `db`'s columns from `c`.
    fn param_grads(
        &self,
        (i, l): (usize, usize),
        g: &[f32],
        (r, c): (Range<usize>, usize),
        db: &mut [f32],
        dw: &mut [f32],
    ) {
        let (n, m) = (self.n, self.sizes[l + 1]);
        let xt = self.input_transposed(i, l, r.start);
        add_param_grads(self.kernels, (n, m), g, (xt, r.len()), (db, c), dw);
    }

    /// The whole backward pass on this thread, member by member as on one core: each
    /// layer's parameter gradients right after its `G` (still in cache), each gradient
    /// buffer taken from dfdx just before it is first written, one member's `G` at a
    /// time.
    fn on_one_block(
        &self,
        grads: &mut Gradients<f32, Cpu>,
        y_key: &Mat,
        input: Option<&Mat>,
        params: Option<ParamKeys>,
    ) -> Result<(), CpuError> {
        let (n, depth) = (self.n, self.depth());
        let widest = self.sizes[1..depth].iter().copied().max().unwrap_or(0);
        let (mut g_one, mut d_buf) = (
            Pooled::scratch(self.chain_len()),
            Pooled::scratch(n * widest),
        );
        let mut dy = Pooled::scratch(n * self.width());
        dy.data_mut()
            .copy_from_slice(grads.get_or_alloc_mut(y_key)?);
        let mut failed = None;
        for i in 0..self.count() {
            let mut gs = split_layers(g_one.data_mut(), n, &self.sizes[1..]);
            let mut done = |l: usize, g: &[f32]| {
                let Some((weights, biases)) = params else {
                    return;
                };
                match grad_bufs(grads, &[&biases[i][l], &weights[i][l]]) {
                    Ok(mut bufs) => {
                        let (dw, db) = (bufs.pop().expect("dW"), bufs.pop().expect("db"));
                        self.param_grads((i, l), g, (0..self.sizes[l], 0), db, dw);
                    }
                    Err(e) => {
                        failed.get_or_insert(e);
                    }
                }
            };
            self.member_chain(
                (i, &(0..n)),
                dy.data(),
                &mut gs,
                d_buf.data_mut(),
                None,
                &mut done,
            );
            if let Some(e) = failed.take() {
                return Err(e);
            }
            if let Some(x) = input {
                self.add_input_grad(i, gs[0], grads.get_or_alloc_mut(x)?);
            }
        }
        Ok(())
    }

    /// The backward pass on the pool: the gradient chains by the row blocks `rows`,
    /// each through every member in turn (so that the members' input gradients add up
    /// in member order), then the parameters' gradients by blocks of `dW`'s rows and
    /// `db`'s columns.
    fn by_row_blocks(
        &self,
        grads: &mut Gradients<f32, Cpu>,
        rows: &[Range<usize>],
        y_key: &Mat,
        input: Option<&Mat>,
        params: Option<ParamKeys>,
    ) -> Result<(), CpuError> {
        let (n, depth, width) = (self.n, self.depth(), self.width());
        let mut keys = vec![y_key];
        keys.extend(input);
        if let Some((weights, biases)) = params {
            for (ws, bs) in weights.iter().zip(biases) {
                for (w, b) in ws.iter().zip(bs) {
                    keys.extend([b, w]);
                }
            }
        }
        let mut bufs = grad_bufs(grads, &keys)?.into_iter();
        let dy: &[f32] = bufs.next().expect("dY");
        let dx = input.map(|_| bufs.next().expect("dX"));
        let g_len = self.chain_len();
        let mut g_all = Pooled::scratch(self.count() * g_len);
        {
            let mut per_member: Vec<Vec<_>> =
                split_rows(g_all.data_mut(), g_len, &ranges(self.count(), self.count()))
                    .into_iter()
                    .map(|g| {
                        let layers = split_layers(g, n, &self.sizes[1..]).into_iter();
                        layers
                            .zip(&self.sizes[1..])
                            .map(|(g, &m)| split_rows(g, m, rows).into_iter())
                            .collect()
                    })
                    .collect();
            let mut dx_blocks = dx.map(|dx| split_rows(dx, self.sizes[0], rows).into_iter());
            // Every block's scratch is taken here, before the blocks run, so that the
            // pool lends the same buffers however the threads interleave.
            let widest = self.sizes[1..depth].iter().copied().max().unwrap_or(0);
            let mut d_all = Pooled::scratch(n * widest);
            let mut d_blocks = split_rows(d_all.data_mut(), widest, rows).into_iter();
            let units: Vec<_> = rows
                .iter()
                .map(|r| {
                    let gs: Vec<Vec<&mut [f32]>> = per_member
                        .iter_mut()
                        .map(|layers| {
                            layers
                                .iter_mut()
                                .map(|g| g.next().expect("a block"))
                                .collect()
                        })
                        .collect();
                    let d_buf = d_blocks.next().expect("a block");
                    (r, gs, dx_blocks.as_mut().and_then(Iterator::next), d_buf)
                })
                .collect();
            run_blocks(units, |(r, mut gs, mut dx, d_buf)| {
                let dy = &dy[r.start * width..r.end * width];
                for (i, gs) in gs.iter_mut().enumerate() {
                    let at = (i, r);
                    self.member_chain(at, dy, gs, d_buf, dx.as_deref_mut(), &mut |_, _| {});
                }
            });
        }
        if params.is_none() {
            return Ok(());
        }
        let g_all = g_all.data();
        let mut units = Vec::new();
        for i in 0..self.count() {
            let mut g_layers =
                split_layers_ref(&g_all[i * g_len..(i + 1) * g_len], n, &self.sizes[1..]);
            for l in 0..depth {
                let shape = (n, self.sizes[l], self.sizes[l + 1]);
                let (db, dw) = (bufs.next().expect("db"), bufs.next().expect("dW"));
                let g = g_layers.next().expect("G_l");
                for (r, c, db, dw) in param_grad_blocks(shape, db, dw) {
                    units.push(((i, l), g, (r, c), db, dw));
                }
            }
        }
        run_blocks(units, |(at, g, block, db, dw)| {
            self.param_grads(at, g, block, db, dw)
        });
        Ok(())
    }
}

/// `g` cut into consecutive `n x widths[j]` matrices.
fn split_layers<'a>(g: &'a mut [f32], n: usize, widths: &[usize]) -> Vec<&'a mut [f32]> {
    let rows: Vec<Range<usize>> = widths
        .iter()
        .scan(0, |at, w| {
            let r = *at..*at + n * w;
            *at = r.end;
            Some(r)
        })
        .collect();
    split_rows(g, 1, &rows)
}

/// [`split_layers`], read-only.
fn split_layers_ref<'a>(
    g: &'a [f32],
    n: usize,
    widths: &'a [usize],
) -> impl Iterator<Item = &'a [f32]> + 'a {
    let mut rest = g;
    widths.iter().map(move |w| {
        let (layer, tail) = rest.split_at(n * w);
        rest = tail;
        layer
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::kernels::linear::{linear, with_kernels};
    use crate::agents::tensor::{device, mat, Traced};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const SEED: u64 = 5;

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|f| f.to_bits()).collect()
    }

    /// An ensemble case: `members` networks of `sizes` on `n` rows.
    struct Case {
        members: usize,
        n: usize,
        sizes: &'static [usize],
        relu_last: bool,
    }

    /// The outputs side by side and every parameter's gradient of `sum(Y * C)` (then the
    /// input's, with `input_grad`), either through [`ensemble_mlp`] or network by
    /// network through [`linear`] (itself bit-identical to dfdx's ops) with the columns
    /// concatenated.
    fn outputs_and_grads(
        kernels: Kernels,
        fused: bool,
        case: &Case,
        input_grad: bool,
    ) -> (Vec<f32>, Vec<Vec<f32>>) {
        let dev = device();
        let mut rng = ChaCha8Rng::seed_from_u64(SEED);
        let mut draw = |len| (0..len).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
        let (n, sizes) = (case.n, case.sizes);
        let x = mat(&dev, draw(n * sizes[0]), n, sizes[0]);
        let params: Vec<Vec<(Mat, Mat)>> = (0..case.members)
            .map(|_| {
                sizes
                    .windows(2)
                    .map(|io| {
                        (
                            mat(&dev, draw(io[0] * io[1]), io[0], io[1]),
                            mat(&dev, draw(io[1]), 1, io[1]),
                        )
                    })
                    .collect()
            })
            .collect();
        let width = case.members * sizes[sizes.len() - 1];
        let c = mat(&dev, draw(n * width), n, width);
        with_kernels(kernels, || {
            let traced: Vec<Vec<(Traced, Traced)>> = params
                .iter()
                .map(|layers| {
                    layers
                        .iter()
                        .map(|(w, b)| (w.trace(Gradients::leaky()), b.trace(Gradients::leaky())))
                        .collect()
                })
                .collect();
            let with_values = |layers: Vec<(Traced, Traced)>| -> MemberLayers<_> {
                let layers = layers.into_iter();
                layers
                    .map(|(w, b)| LayerParams {
                        w_values: Arc::new(w.as_vec()),
                        b_values: Arc::new(b.as_vec()),
                        w,
                        b,
                    })
                    .collect()
            };
            let xt: Traced = x.clone().traced(Gradients::leaky());
            let depth = sizes.len() - 1;
            let y = if fused {
                let members = traced.into_iter().map(with_values).collect();
                ensemble_mlp(xt, members, case.relu_last, input_grad)
            } else {
                let cols = traced.into_iter().map(|layers| {
                    let mut h = xt.retaped();
                    for (l, (w, b)) in layers.into_iter().enumerate() {
                        let relu = l + 1 < depth || case.relu_last;
                        h = linear(h, w, b, relu, l > 0 || input_grad);
                    }
                    h
                });
                cols.reduce(|acc, q| (acc, q).concat_along(Axis::<1>))
                    .unwrap()
            };
            let yv = y.retaped::<NoneTape>().as_vec();
            let grads = (y * c.clone()).sum::<(), _>().backward();
            let mut g: Vec<Vec<f32>> = params
                .iter()
                .flatten()
                .flat_map(|(w, b)| [grads.get(w).as_vec(), grads.get(b).as_vec()])
                .collect();
            if input_grad {
                g.push(grads.get(&x).as_vec());
            }
            (yv, g)
        })
    }

    /// The paper's critics on Hopper-v5 (3 x 14 -> 512 -> 512 -> 1 on 256 rows), one
    /// member, one layer, a last ReLU, odd sizes, and ten members (the most a spec
    /// allows).
    const CASES: [Case; 6] = [
        Case {
            members: 3,
            n: 256,
            sizes: &[14, 512, 512, 1],
            relu_last: false,
        },
        Case {
            members: 1,
            n: 8,
            sizes: &[5, 16, 1],
            relu_last: false,
        },
        Case {
            members: 2,
            n: 9,
            sizes: &[6, 3],
            relu_last: false,
        },
        Case {
            members: 4,
            n: 12,
            sizes: &[7, 10, 6],
            relu_last: true,
        },
        Case {
            members: 7,
            n: 37,
            sizes: &[30, 48, 20, 1],
            relu_last: false,
        },
        Case {
            members: 10,
            n: 32,
            sizes: &[17, 64, 64, 1],
            relu_last: false,
        },
    ];

    #[test]
    fn ensemble_on_gemm_0_15_is_bit_identical_to_its_members_one_by_one() {
        for case in &CASES {
            let what = format!("{} x {:?}", case.members, case.sizes);
            let (y_f, g_f) = outputs_and_grads(Kernels::Gemm015, true, case, false);
            let (y_s, g_s) = outputs_and_grads(Kernels::Gemm015, false, case, false);
            assert_eq!(bits(&y_f), bits(&y_s), "{what}: Y");
            assert_eq!(g_f.len(), g_s.len());
            for (j, (a, b)) in g_f.iter().zip(&g_s).enumerate() {
                assert_eq!(bits(a), bits(b), "{what}: gradient {j}");
                assert!(
                    a.iter().any(|v| *v != 0.0),
                    "{what}: gradient {j} is all zero"
                );
            }
        }
    }

    /// The fast kernels may block the side-by-side product differently from the
    /// members' own; they agree to f32 rounding, well inside 1e-5 relative to the norm
    /// (inputs in [-1, 1], sums of at most 512 terms).
    #[test]
    fn ensemble_on_the_fast_kernels_agrees_with_its_members_to_rounding() {
        let rel = |a: &[f32], b: &[f32]| {
            let num: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
            let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
            (num / den).sqrt()
        };
        for case in &CASES {
            let (y_f, g_f) = outputs_and_grads(Kernels::Fast, true, case, false);
            let (y_s, g_s) = outputs_and_grads(Kernels::Gemm015, false, case, false);
            assert!(rel(&y_f, &y_s) < 1e-5, "{:?}", case.sizes);
            for (a, b) in g_f.iter().zip(&g_s) {
                assert!(rel(a, b) < 1e-5, "{:?}", case.sizes);
            }
        }
    }

    /// Single networks as `Mlp`'s passes run them: a critic's through frozen parameters
    /// to its input (the actor's loss), an actor's trunk (a last ReLU), and a small one.
    const ONE_MEMBER_CASES: [Case; 3] = [
        Case {
            members: 1,
            n: 256,
            sizes: &[14, 512, 512, 1],
            relu_last: false,
        },
        Case {
            members: 1,
            n: 256,
            sizes: &[11, 512, 512],
            relu_last: true,
        },
        Case {
            members: 1,
            n: 8,
            sizes: &[5, 16, 1],
            relu_last: false,
        },
    ];

    /// With the input's gradient asked for, one member is bit-identical to its network
    /// through the fused layer, input gradient included, on both kernels; several
    /// members add their input gradients in member order, dfdx's sum of the networks
    /// one by one in the reverse order, so these agree to rounding (1e-5 relative, as
    /// above) and the parameters' gradients bit for bit.
    #[test]
    fn the_input_gradient_matches_the_networks_one_by_one() {
        let rel = |a: &[f32], b: &[f32]| {
            let num: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
            let den: f64 = b.iter().map(|y| (*y as f64).powi(2)).sum();
            (num / den).sqrt()
        };
        for kernels in [Kernels::Gemm015, Kernels::Fast] {
            for case in ONE_MEMBER_CASES.iter().chain(&CASES) {
                let what = format!("{kernels:?} {} x {:?}", case.members, case.sizes);
                let (y_f, g_f) = outputs_and_grads(kernels, true, case, true);
                let (y_s, g_s) = outputs_and_grads(kernels, false, case, true);
                let (dx_f, dx_s) = (g_f.last().unwrap(), g_s.last().unwrap());
                assert!(dx_f.iter().any(|v| *v != 0.0), "{what}: dX is all zero");
                if case.members == 1 {
                    assert_eq!(bits(&y_f), bits(&y_s), "{what}: Y");
                    for (j, (a, b)) in g_f.iter().zip(&g_s).enumerate() {
                        assert_eq!(bits(a), bits(b), "{what}: gradient {j}");
                    }
                } else {
                    assert!(rel(dx_f, dx_s) < 1e-5, "{what}: dX");
                    if kernels == Kernels::Gemm015 {
                        let params = g_f.len() - 1;
                        for (j, (a, b)) in g_f[..params].iter().zip(&g_s).enumerate() {
                            assert_eq!(bits(a), bits(b), "{what}: gradient {j}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn frozen_members_give_the_values_by_hand() {
        let dev = device();
        // Two one-layer members of 2 -> 2 with a ReLU: W_1 = I, b_1 = 0;
        // W_2 = [[1, 1], [0, 1]], b_2 = (-4, 0).
        let x = mat(&dev, vec![1.0, 2.0, 3.0, -1.0], 2, 2);
        let layer = |w: Vec<f32>, b: Vec<f32>| LayerParams {
            w: mat(&dev, w.clone(), 2, 2),
            b: mat(&dev, b.clone(), 1, 2),
            w_values: Arc::new(w),
            b_values: Arc::new(b),
        };
        let members = vec![
            vec![layer(vec![1.0, 0.0, 0.0, 1.0], vec![0.0, 0.0])],
            vec![layer(vec![1.0, 1.0, 0.0, 1.0], vec![-4.0, 0.0])],
        ];
        let y = ensemble_mlp(x, members, true, false);
        // Row 1: (1, 2) | relu(1 - 4, 1 + 2) = (0, 3); row 2: relu(3, -1) = (3, 0) |
        // relu(3 - 4, 3 - 1) = (0, 2).
        assert_eq!(y.as_vec(), vec![1.0, 2.0, 0.0, 3.0, 3.0, 0.0, 0.0, 2.0]);
    }
}
