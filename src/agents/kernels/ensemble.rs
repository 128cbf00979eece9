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
//! gets no gradient (it is a batch of state-action pairs).

use super::linear::{
    add_bias_act, add_row_sums, current_kernels, gemm_block, masked_grad, product, with_grad_buf,
    with_scratch_buf, Copied, Kernels, View,
};
use crate::agents::tensor::Mat;
use dfdx::prelude::*;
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
/// gradients; `x` gets none. [`Kernels::Dfdx`] has no ensemble form of its own: it
/// computes the products as [`Kernels::Gemm015`] does, which are dfdx's.
pub fn ensemble_mlp<T, R>(x: Mat<T>, members: Vec<MemberLayers<R>>, relu_last: bool) -> Mat<T>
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
    let backward = R::OWNS_TAPE;

    let xv = Copied::of(&x);

    // H_0 = act(X [W_0,1 | ... | W_0,M] + [b_0,1 | ... | b_0,M]), one product.
    let (d1, w0) = (sizes[1], count * sizes[1]);
    let mut w_side = Vec::with_capacity(d0 * w0);
    for r in 0..d0 {
        for w in &wv {
            w_side.extend_from_slice(&w[0][r * d1..(r + 1) * d1]);
        }
    }
    let (a, b) = (View::rows(xv.data(), d0), View::rows(&w_side, w0));
    let mut h0 = product(kernels, (n, d0, w0), a, b);
    let b0: Vec<f32> = bv.iter().flat_map(|b| b[0].iter().copied()).collect();
    add_bias_act(&mut h0, &b0, relu_after(0), (w0, 0), None);

    // Member by member: H_l,i = act(H_l-1,i W_l,i + b_l,i), the last layer's output
    // into its block of Y.
    let out = sizes[depth];
    let width = count * out;
    let mut y = if depth == 1 {
        h0.clone()
    } else {
        vec![0.0f32; n * width]
    };
    // hidden[i][l - 1] = H_l,i for l = 1..L-1, kept for the backward pass.
    let mut hidden: Vec<Vec<Vec<f32>>> = Vec::with_capacity(count);
    for i in 0..count {
        let mut chain: Vec<Vec<f32>> = Vec::new();
        for l in 1..depth {
            let (k, m) = (sizes[l], sizes[l + 1]);
            let a = match chain.last() {
                None => View::block(&h0, w0, i * k),
                Some(h) => View::rows(h, k),
            };
            let b = View::rows(&wv[i][l], m);
            if l + 1 < depth {
                let mut h = product(kernels, (n, k, m), a, b);
                add_bias_act(&mut h, &bv[i][l], relu_after(l), (m, 0), None);
                if !backward {
                    chain.clear();
                }
                chain.push(h);
            } else {
                gemm_block(kernels, (n, k, m), (&mut y, width, i * m), false, a, b);
                add_bias_act(&mut y, &bv[i][l], relu_after(l), (width, i * m), None);
            }
        }
        if backward {
            hidden.push(chain);
        }
    }
    // The ReLU masks read the forward values: H_l's for the hidden layers, Y's own for
    // a last ReLU (then kept).
    let y_values = (backward && relu_last).then(|| y.clone());
    let y = x.device().tensor_from_vec(y, (n, width));

    if backward {
        let y_key = y.clone();
        tape.add_backward_op(move |grads| {
            let widest = sizes[1..].iter().max().copied().unwrap_or(1);
            with_grad_buf(n * widest, |g_buf| {
                with_scratch_buf(n * widest, |d_buf| -> Result<(), CpuError> {
                    for i in 0..count {
                        // G_L-1,i = 0 + dY_i (masked by Y_i > 0 with a last ReLU).
                        let top = depth - 1;
                        let g = &mut g_buf[..n * out];
                        let dy = grads.get_or_alloc_mut(&y_key)?;
                        let open = y_values.as_deref().map(|v| (v, width, i * out));
                        masked_grad(g, out, (dy, width, i * out), open);
                        for l in (0..=top).rev() {
                            let (k, m) = (sizes[l], sizes[l + 1]);
                            let g = &g_buf[..n * m];
                            // db_l,i += sum over rows of G_l,i
                            add_row_sums(grads.get_or_alloc_mut(&biases[i][l])?, g);
                            // dW_l,i (k x m) += H_l-1,i^T (k x n) G_l,i (n x m)
                            let at = match l {
                                0 => View::transposed(xv.data(), d0),
                                1 => View::block_transposed(&h0, w0, i * k),
                                _ => View::transposed(&hidden[i][l - 2], k),
                            };
                            let dw = grads.get_or_alloc_mut(&weights[i][l])?;
                            let gv = View::rows(g, m);
                            gemm_block(kernels, (k, n, m), (&mut dw[..], m, 0), true, at, gv);
                            if l == 0 {
                                break;
                            }
                            // G_l-1,i = (G_l,i W_l,i^T) * 1[H_l-1,i > 0]
                            let wt = View::transposed(&wv[i][l], m);
                            let d = &mut d_buf[..n * k];
                            gemm_block(kernels, (n, m, k), (d, k, 0), false, gv, wt);
                            let h = match l {
                                1 => (&h0[..], w0, i * k),
                                _ => (&hidden[i][l - 2][..], k, 0),
                            };
                            masked_grad(&mut g_buf[..n * k], k, (&d_buf[..n * k], k, 0), Some(h));
                        }
                    }
                    Ok(())
                })
            })
        });
    }
    y.put_tape(tape)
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

    /// The outputs side by side and every parameter's gradient of `sum(Y * C)`, either
    /// through [`ensemble_mlp`] or network by network through [`linear`] (itself
    /// bit-identical to dfdx's ops) with the columns concatenated.
    fn outputs_and_grads(kernels: Kernels, fused: bool, case: &Case) -> (Vec<f32>, Vec<Vec<f32>>) {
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
                ensemble_mlp(xt, members, case.relu_last)
            } else {
                let cols = traced.into_iter().map(|layers| {
                    let mut h = xt.retaped();
                    for (l, (w, b)) in layers.into_iter().enumerate() {
                        h = linear(h, w, b, l + 1 < depth || case.relu_last, l > 0);
                    }
                    h
                });
                cols.reduce(|acc, q| (acc, q).concat_along(Axis::<1>))
                    .unwrap()
            };
            let yv = y.retaped::<NoneTape>().as_vec();
            let grads = (y * c.clone()).sum::<(), _>().backward();
            let g = params
                .iter()
                .flatten()
                .flat_map(|(w, b)| [grads.get(w).as_vec(), grads.get(b).as_vec()])
                .collect();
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
            let (y_f, g_f) = outputs_and_grads(Kernels::Gemm015, true, case);
            let (y_s, g_s) = outputs_and_grads(Kernels::Gemm015, false, case);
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
            let (y_f, g_f) = outputs_and_grads(Kernels::Fast, true, case);
            let (y_s, g_s) = outputs_and_grads(Kernels::Gemm015, false, case);
            assert!(rel(&y_f, &y_s) < 1e-5, "{:?}", case.sizes);
            for (a, b) in g_f.iter().zip(&g_s) {
                assert!(rel(a, b) < 1e-5, "{:?}", case.sizes);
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
        let y = ensemble_mlp(x, members, true);
        // Row 1: (1, 2) | relu(1 - 4, 1 + 2) = (0, 3); row 2: relu(3, -1) = (3, 0) |
        // relu(3 - 4, 3 - 1) = (0, 2).
        assert_eq!(y.as_vec(), vec![1.0, 2.0, 0.0, 3.0, 3.0, 0.0, 0.0, 2.0]);
    }
}
