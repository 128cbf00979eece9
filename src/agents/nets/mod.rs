//! Multi-layer perceptrons of run-time size on dfdx 0.13 tensors.
//!
//! Every parameter is a `Tensor<(usize, usize), f32, Cpu>` (a bias is a `1 x out`
//! matrix), held without a tape. A forward pass either traces the parameters (a fresh
//! leaky tape each, merged by the ops) so that `backward()` yields their gradients, or
//! uses them frozen, for target values and for the actor's pass through a critic.
//! Initialisation is PyTorch's default for `nn.Linear`: `U(-1/sqrt(in), 1/sqrt(in))` for
//! weights and biases, drawn from our own seeded generator.

pub mod adam;
pub mod policy;

use crate::agents::kernels::ensemble::ensemble_mlp;
use crate::agents::kernels::linear::linear;
use crate::agents::tensor::{fresh, mat, Mat, Traced};
use dfdx::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Layers `sizes[0] -> sizes[1] -> ... -> sizes[L]`, ReLU between layers and, when
/// `relu_last`, after the last.
#[derive(Debug, Clone)]
pub struct Mlp {
    /// `(W, b)` per layer, `W: in x out`, `b: 1 x out`.
    pub layers: Vec<(Mat, Mat)>,
    /// A ReLU after the last layer too (an actor's trunk), not only between layers.
    pub relu_last: bool,
}

impl Mlp {
    /// Layers of `sizes`, initialised as PyTorch's `nn.Linear` from `rng`.
    pub fn new(dev: &Cpu, sizes: &[usize], relu_last: bool, rng: &mut ChaCha8Rng) -> Mlp {
        assert!(sizes.len() >= 2, "an MLP needs an input and an output size");
        let layers = sizes
            .windows(2)
            .map(|io| {
                let (i, o) = (io[0], io[1]);
                let bound = 1.0 / (i as f32).sqrt();
                let mut draw = |n: usize| -> Vec<f32> {
                    (0..n).map(|_| rng.gen_range(-bound..bound)).collect()
                };
                let w = mat(dev, draw(i * o), i, o);
                let b = mat(dev, draw(o), 1, o);
                (w, b)
            })
            .collect();
        Mlp { layers, relu_last }
    }

    fn relu_after(&self, i: usize) -> bool {
        i + 1 < self.layers.len() || self.relu_last
    }

    /// Forward with frozen parameters; `x` may carry a tape (gradients then flow to
    /// `x`, not to the parameters).
    pub fn forward<T: Tape<f32, Cpu> + Merge<NoneTape>>(&self, x: Mat<T>) -> Mat<T> {
        let mut h = x;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = linear(h, w.clone(), b.clone(), self.relu_after(i), true);
        }
        h
    }

    /// Forward with traced parameters: `backward()` of anything computed from the
    /// output yields gradients for [`Mlp::params`], and for `x`.
    pub fn forward_traced(&self, x: Traced) -> Traced {
        self.traced(x, true)
    }

    /// [`Mlp::forward_traced`] on a leaf input whose gradient nobody reads (a batch of
    /// observations, or of state-action pairs): `x` gets none.
    pub fn forward_traced_leaf(&self, x: Traced) -> Traced {
        self.traced(x, false)
    }

    fn traced(&self, x: Traced, input_grad: bool) -> Traced {
        let mut h = x;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = linear(
                h,
                w.trace(Gradients::leaky()),
                b.trace(Gradients::leaky()),
                self.relu_after(i),
                input_grad || i > 0,
            );
        }
        h
    }

    /// A copy with fresh tensor ids (a plain `clone` shares ids, and dfdx keys
    /// gradients by id).
    pub fn fresh_copy(&self) -> Mlp {
        Mlp {
            layers: self
                .layers
                .iter()
                .map(|(w, b)| (fresh(w), fresh(b)))
                .collect(),
            relu_last: self.relu_last,
        }
    }

    /// The parameters in a fixed order: `W_0, b_0, W_1, b_1, ...`.
    pub fn params(&self) -> Vec<&Mat> {
        self.layers.iter().flat_map(|(w, b)| [w, b]).collect()
    }

    /// The parameters, mutable, in the order of [`Mlp::params`].
    pub fn params_mut(&mut self) -> Vec<&mut Mat> {
        self.layers.iter_mut().flat_map(|(w, b)| [w, b]).collect()
    }

    /// Names matching [`Mlp::params`], under `prefix`.
    pub fn param_names(&self, prefix: &str) -> Vec<String> {
        (0..self.layers.len())
            .flat_map(|i| [format!("{prefix}.{i}.w"), format!("{prefix}.{i}.b")])
            .collect()
    }
}

/// The networks `nets` (all of the same sizes) on one input `x` as one
/// [`ensemble_mlp`] op, `param` giving each parameter its tape (a fresh leaky one to
/// train, none when frozen). Returns the outputs side by side, `[f_1(x) | ... |
/// f_M(x)]`; `x` itself gets no gradient.
fn ensemble<T, R>(nets: &[&Mlp], x: Mat<T>, param: impl Fn(&Mat) -> Mat<R>) -> Mat<T>
where
    T: Tape<f32, Cpu> + Merge<R>,
    R: Tape<f32, Cpu>,
{
    let first = nets.first().expect("an ensemble needs a network");
    assert!(nets.iter().all(|n| n.relu_last == first.relu_last));
    let members = nets
        .iter()
        .map(|net| {
            net.layers
                .iter()
                .map(|(w, b)| (param(w), param(b)))
                .collect()
        })
        .collect();
    ensemble_mlp(x, members, first.relu_last)
}

/// The frozen networks `nets` on one input: `[f_1(x) | ... | f_M(x)]`, `n x M` for
/// networks of one output (the target critics' values at `(s', a')`).
pub fn ensemble_forward(nets: &[&Mlp], x: Mat) -> Mat {
    ensemble(nets, x, Mat::clone)
}

/// [`ensemble_forward`] with every network's parameters traced (the critics' step):
/// `backward()` of anything computed from the output yields gradients for each
/// network's [`Mlp::params`]; the input, a batch of state-action pairs, gets none.
pub fn ensemble_forward_traced(nets: &[&Mlp], x: Traced) -> Traced {
    ensemble(nets, x, |p| p.trace(Gradients::leaky()))
}

/// Polyak averaging `target <- tau * online + (1 - tau) * target`, parameter by
/// parameter (Algorithm 1 prints the weights the other way round; see the module doc
/// of [`crate::agents`]).
pub fn polyak(target: &mut [&mut Mat], online: &[&Mat], tau: f32) {
    assert_eq!(target.len(), online.len());
    for (t, o) in target.iter_mut().zip(online) {
        // In place: t <- t (1 - tau) + o tau, the same products and sum as
        // tau o + (1 - tau) t (f32 addition commutes).
        t.axpy(1.0 - tau, *o, tau);
    }
}

/// `dst`'s data becomes `src`'s (same shape), through a buffer reused across calls.
pub fn copy_values(dst: &mut Mat, src: &Mat) {
    assert_eq!(dst.shape(), src.shape());
    thread_local! {
        static BUF: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    BUF.with(|b| {
        let mut b = b.borrow_mut();
        b.resize(src.shape().0 * src.shape().1, 0.0);
        src.copy_into(&mut b);
        dst.copy_from(&b);
    });
}

/// Whether every entry of every parameter is finite.
pub fn all_finite(params: &[&Mat]) -> bool {
    params
        .iter()
        .all(|p| p.as_vec().iter().all(|v| v.is_finite()))
}
