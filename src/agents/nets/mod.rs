//! Multi-layer perceptrons of run-time size on dfdx 0.13 tensors.
//!
//! Every parameter is a `Tensor<(usize, usize), f32, Cpu>` (a bias is a `1 x out`
//! matrix), held without a tape. A forward pass either traces the parameters (a fresh
//! leaky tape each, merged by the ops) so that `backward()` yields their gradients, or
//! uses them frozen, for target values and for the actor's pass through a critic.
//! Initialisation is PyTorch's default for `nn.Linear`: `U(-1/sqrt(in), 1/sqrt(in))` for
//! weights and biases, drawn from our own seeded generator.
//!
//! dfdx 0.13 lends no slice of a tensor's data, so every read of a parameter tensor is
//! a copy. An [`Mlp`] therefore keeps its parameters' values a second time, as shared
//! vectors ([`Mlp::param_values`]) that the critic ensemble and the fused dense layer
//! read without copying and that Adam, Polyak and TADD's snapshots update in place before writing the tensors
//! ([`Mlp::step_params`], [`Mlp::polyak_from`], [`Mlp::copy_values_from`]). The copy is
//! known to equal the tensors because every other write goes through `&mut` access
//! ([`Mlp::params_mut`], [`Mlp::layers_mut`]), which drops it; it is rebuilt from the
//! tensors on the next in-place update.

pub mod adam;
pub mod policy;

use crate::agents::kernels::context::current_kernels;
use crate::agents::kernels::ensemble::{ensemble_mlp, LayerParams};
use crate::agents::kernels::linear::{linear_with_values, Kernels, SharedValues};
use crate::agents::kernels::parallel::{elementwise_chunks, run_blocks, split_rows};
use crate::agents::kernels::simd::elementwise_simd;
use crate::agents::tensor::{fresh, mat, Mat, Traced};
use dfdx::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// Layers `sizes[0] -> sizes[1] -> ... -> sizes[L]`, ReLU between layers and, when
/// `relu_last`, after the last.
#[derive(Debug, Clone)]
pub struct Mlp {
    /// `(W, b)` per layer, `W: in x out`, `b: 1 x out`.
    layers: Vec<(Mat, Mat)>,
    /// A ReLU after the last layer too (an actor's trunk), not only between layers.
    pub relu_last: bool,
    /// The parameters' values in the order of [`Mlp::params`], equal to the tensors'
    /// where present (see the module doc); shared with the ensemble's backward pass
    /// until it has run, so that updating them in place copies nothing.
    values: Option<Vec<Arc<Vec<f32>>>>,
}

impl Mlp {
    /// Layers of `sizes`, initialised as PyTorch's `nn.Linear` from `rng`.
    pub fn new(dev: &Cpu, sizes: &[usize], relu_last: bool, rng: &mut ChaCha8Rng) -> Mlp {
        assert!(sizes.len() >= 2, "an MLP needs an input and an output size");
        let mut values = Vec::with_capacity(2 * (sizes.len() - 1));
        let layers = sizes
            .windows(2)
            .map(|io| {
                let (i, o) = (io[0], io[1]);
                let bound = 1.0 / (i as f32).sqrt();
                let mut draw = |n: usize| -> Vec<f32> {
                    (0..n).map(|_| rng.gen_range(-bound..bound)).collect()
                };
                let (w, b) = (draw(i * o), draw(o));
                values.push(Arc::new(w.clone()));
                values.push(Arc::new(b.clone()));
                (mat(dev, w, i, o), mat(dev, b, 1, o))
            })
            .collect();
        Mlp {
            layers,
            relu_last,
            values: Some(values),
        }
    }

    /// The layers `(W, b)`, `W: in x out`, `b: 1 x out`.
    pub fn layers(&self) -> &[(Mat, Mat)] {
        &self.layers
    }

    /// The layers, mutable (drops the copy of their values).
    pub fn layers_mut(&mut self) -> &mut [(Mat, Mat)] {
        self.values = None;
        &mut self.layers
    }

    /// Every parameter's values in the order of [`Mlp::params`]: shared, without a
    /// copy, where the copy is current; else copied out of the tensors.
    pub fn param_values(&self) -> Vec<Arc<Vec<f32>>> {
        match &self.values {
            Some(v) => v.clone(),
            None => self.params().iter().map(|p| Arc::new(p.as_vec())).collect(),
        }
    }

    /// The copy of the values, rebuilt from the tensors where it was dropped.
    fn values_mut(&mut self) -> &mut Vec<Arc<Vec<f32>>> {
        if self.values.is_none() {
            self.values = Some(self.param_values());
        }
        self.values.as_mut().expect("just built")
    }

    /// Updates every parameter in place, `f(j, values of parameter j, its gradient)`,
    /// the gradients read from `grads` (allocated as zeros where absent), then writes
    /// the tensors: one copy per parameter instead of two.
    pub fn step_params(
        &mut self,
        grads: &mut Gradients<f32, Cpu>,
        mut f: impl FnMut(usize, &mut [f32], &[f32]),
    ) -> Result<(), CpuError> {
        self.values_mut();
        let values = self.values.as_mut().expect("just built");
        let tensors = self.layers.iter_mut().flat_map(|(w, b)| [w, b]);
        for (j, (t, v)) in tensors.zip(values.iter_mut()).enumerate() {
            let g = grads.get_or_alloc_mut(&*t)?;
            let v = Arc::make_mut(v);
            f(j, v, g);
            t.copy_from(v);
        }
        Ok(())
    }

    /// Polyak averaging from `online` (same sizes), `self <- tau online + (1 - tau)
    /// self` (Algorithm 1 prints the weights the other way round; see the module doc of
    /// [`crate::agents`]), computed as dfdx's `axpy` computes it, `self (1 - tau) +
    /// online tau`.
    pub fn polyak_from(&mut self, online: &Mlp, tau: f32) {
        let source = online.param_values();
        let values = self.values_mut();
        for (v, o) in values.iter_mut().zip(&source) {
            let v = Arc::make_mut(v);
            assert_eq!(v.len(), o.len());
            // In chunks on the pool's threads; each entry's average is its own.
            let chunks = elementwise_chunks(v.len());
            let units: Vec<_> = chunks.iter().zip(split_rows(v, 1, &chunks)).collect();
            run_blocks(units, |(r, v)| polyak_slice(v, &o[r.clone()], tau));
        }
        self.write_tensors();
    }

    /// Takes `other`'s values (same sizes), keeping its own tensors (and their ids).
    pub fn copy_values_from(&mut self, other: &Mlp) {
        let source = other.param_values();
        let values = self.values_mut();
        for (v, o) in values.iter_mut().zip(&source) {
            Arc::make_mut(v).copy_from_slice(o);
        }
        self.write_tensors();
    }

    /// The tensors take the values of the copy.
    fn write_tensors(&mut self) {
        let values = self.values.as_ref().expect("values to write");
        let tensors = self.layers.iter_mut().flat_map(|(w, b)| [w, b]);
        for (t, v) in tensors.zip(values) {
            t.copy_from(v);
        }
    }

    fn relu_after(&self, i: usize) -> bool {
        i + 1 < self.layers.len() || self.relu_last
    }

    /// Forward with frozen parameters; `x` may carry a tape (gradients then flow to
    /// `x`, not to the parameters). One [`ensemble_mlp`] op of one member, which keeps
    /// the hidden activations and their gradients to itself; dfdx's own ops (one fused
    /// layer each) under [`Kernels::Dfdx`], the reference.
    pub fn forward<T: Tape<f32, Cpu> + Merge<NoneTape>>(&self, x: Mat<T>) -> Mat<T> {
        if current_kernels() != Kernels::Dfdx {
            return ensemble(&[self], x, Mat::clone, true);
        }
        let mut h = x;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            let params = (w.clone(), b.clone());
            h = linear_with_values(h, params, self.layer_values(i), self.relu_after(i), true);
        }
        h
    }

    /// Layer `i`'s `(W, b)` values, where the copy is current.
    fn layer_values(&self, i: usize) -> Option<SharedValues> {
        let v = self.values.as_ref()?;
        Some((v[2 * i].clone(), v[2 * i + 1].clone()))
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
        if current_kernels() != Kernels::Dfdx {
            return ensemble(&[self], x, |p| p.trace(Gradients::leaky()), input_grad);
        }
        let mut h = x;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            h = linear_with_values(
                h,
                (w.trace(Gradients::leaky()), b.trace(Gradients::leaky())),
                self.layer_values(i),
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
            values: Some(
                self.param_values()
                    .iter()
                    .map(|v| Arc::new(v.to_vec()))
                    .collect(),
            ),
        }
    }

    /// The parameters in a fixed order: `W_0, b_0, W_1, b_1, ...`.
    pub fn params(&self) -> Vec<&Mat> {
        self.layers.iter().flat_map(|(w, b)| [w, b]).collect()
    }

    /// The parameters, mutable, in the order of [`Mlp::params`] (drops the copy of
    /// their values).
    pub fn params_mut(&mut self) -> Vec<&mut Mat> {
        self.values = None;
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
/// f_M(x)]`; `x` gets a gradient when it carries a tape and `input_grad` is set.
fn ensemble<T, R>(
    nets: &[&Mlp],
    x: Mat<T>,
    param: impl Fn(&Mat) -> Mat<R>,
    input_grad: bool,
) -> Mat<T>
where
    T: Tape<f32, Cpu> + Merge<R>,
    R: Tape<f32, Cpu>,
{
    let first = nets.first().expect("an ensemble needs a network");
    assert!(nets.iter().all(|n| n.relu_last == first.relu_last));
    let members = nets
        .iter()
        .map(|net| {
            let values = net.param_values();
            net.layers
                .iter()
                .zip(values.chunks_exact(2))
                .map(|((w, b), v)| LayerParams {
                    w: param(w),
                    b: param(b),
                    w_values: v[0].clone(),
                    b_values: v[1].clone(),
                })
                .collect()
        })
        .collect();
    ensemble_mlp(x, members, first.relu_last, input_grad)
}

/// The frozen networks `nets` on one input: `[f_1(x) | ... | f_M(x)]`, `n x M` for
/// networks of one output (the target critics' values at `(s', a')`).
pub fn ensemble_forward(nets: &[&Mlp], x: Mat) -> Mat {
    ensemble(nets, x, Mat::clone, false)
}

/// [`ensemble_forward`] with every network's parameters traced (the critics' step):
/// `backward()` of anything computed from the output yields gradients for each
/// network's [`Mlp::params`]; the input, a batch of state-action pairs, gets none.
pub fn ensemble_forward_traced(nets: &[&Mlp], x: Traced) -> Traced {
    ensemble(nets, x, |p| p.trace(Gradients::leaky()), false)
}

elementwise_simd! {
    // `t <- t (1 - tau) + o tau`, element by element as dfdx's `axpy` computes it.
    fn polyak_slice(t: &mut [f32], o: &[f32], tau: f32) {
        for (t, o) in t.iter_mut().zip(o) {
            *t = *t * (1.0 - tau) + *o * tau;
        }
    }
}

/// Whether every entry of every parameter is finite.
pub fn all_finite(params: &[&Mat]) -> bool {
    params
        .iter()
        .all(|p| p.as_vec().iter().all(|v| v.is_finite()))
}
