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
//! read without copying and that Adam, Polyak and TADD's snapshots update in place
//! ([`Mlp::step_params`], [`Mlp::polyak_from`], [`Mlp::copy_values_from`]). The training
//! step needs of the tensors only their ids (the keys of their gradients), so those
//! updates leave the tensors' data behind the values, and whatever reads the tensors
//! ([`Mlp::params`], [`Mlp::layers`], a pass on dfdx's own ops) first writes them, under
//! a lock, so that a reader through `&self` sees them current: one copy per checkpoint
//! instead of one per parameter and update (the step's largest serial pass, about
//! 5 MB). Every other write goes through `&mut` access ([`Mlp::params_mut`],
//! [`Mlp::layers_mut`]), which brings the tensors up to date and drops the values; they
//! are rebuilt from the tensors on the next in-place update.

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
use std::sync::{Arc, Mutex, MutexGuard};

/// Layers `sizes[0] -> sizes[1] -> ... -> sizes[L]`, ReLU between layers and, when
/// `relu_last`, after the last.
#[derive(Debug)]
pub struct Mlp {
    /// The parameters' tensors, behind a lock so that a reader through `&self` can bring
    /// their data up to date (see the module doc).
    tensors: Mutex<Tensors>,
    /// How many layers.
    depth: usize,
    /// A ReLU after the last layer too (an actor's trunk), not only between layers.
    pub relu_last: bool,
    /// The parameters' values in the order of [`Mlp::params`], where present the
    /// parameters' current values (see the module doc); shared with the ensemble's
    /// backward pass until it has run, so that updating them in place copies nothing.
    values: Option<Vec<Arc<Vec<f32>>>>,
}

/// An [`Mlp`]'s tensors.
#[derive(Debug, Clone)]
struct Tensors {
    /// `(W, b)` per layer, `W: in x out`, `b: 1 x out`.
    layers: Vec<(Mat, Mat)>,
    /// Their data lag the values, to be written before they are read.
    behind: bool,
}

/// A clone shares the tensors' ids (dfdx keys gradients by id; see
/// [`Mlp::fresh_copy`]) and, until either is updated, the values.
impl Clone for Mlp {
    fn clone(&self) -> Mlp {
        Mlp {
            tensors: Mutex::new(self.lock().clone()),
            depth: self.depth,
            relu_last: self.relu_last,
            values: self.values.clone(),
        }
    }
}

impl Mlp {
    /// Layers of `sizes`, initialised as PyTorch's `nn.Linear` from `rng`.
    pub fn new(dev: &Cpu, sizes: &[usize], relu_last: bool, rng: &mut ChaCha8Rng) -> Mlp {
        assert!(sizes.len() >= 2, "an MLP needs an input and an output size");
        let mut values = Vec::with_capacity(2 * (sizes.len() - 1));
        let layers: Vec<(Mat, Mat)> = sizes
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
            depth: layers.len(),
            tensors: Mutex::new(Tensors {
                layers,
                behind: false,
            }),
            relu_last,
            values: Some(values),
        }
    }

    /// The tensors, whatever their data (for their ids and shapes).
    fn lock(&self) -> MutexGuard<'_, Tensors> {
        // Whole after a reader's panic, as in `unlocked`.
        self.tensors
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The tensors, their data written first where they lag the values.
    fn current(&self) -> MutexGuard<'_, Tensors> {
        let mut t = self.lock();
        t.catch_up(&self.values);
        t
    }

    /// [`Mlp::current`] through `&mut`, without locking.
    fn current_mut(&mut self) -> &mut Tensors {
        let t = unlocked(&mut self.tensors);
        t.catch_up(&self.values);
        t
    }

    /// The layers `(W, b)`, `W: in x out`, `b: 1 x out`: the tensors themselves (same
    /// ids), their data current.
    pub fn layers(&self) -> Vec<(Mat, Mat)> {
        self.current().layers.clone()
    }

    /// The layers, mutable (drops the copy of their values).
    pub fn layers_mut(&mut self) -> &mut [(Mat, Mat)] {
        self.current_mut();
        self.values = None;
        &mut unlocked(&mut self.tensors).layers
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
    /// the gradients read from `grads` (allocated as zeros where absent); the tensors
    /// are written when next read.
    pub fn step_params(
        &mut self,
        grads: &mut Gradients<f32, Cpu>,
        mut f: impl FnMut(usize, &mut [f32], &[f32]),
    ) -> Result<(), CpuError> {
        self.values_mut();
        let values = self.values.as_mut().expect("just built");
        let tensors = unlocked(&mut self.tensors);
        tensors.behind = true;
        let keys = tensors.layers.iter().flat_map(|(w, b)| [w, b]);
        for (j, (t, v)) in keys.zip(values.iter_mut()).enumerate() {
            let g = grads.get_or_alloc_mut(t)?;
            f(j, &mut Arc::make_mut(v)[..], g);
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
        self.leave_tensors_behind();
    }

    /// Takes `other`'s values (same sizes), keeping its own tensors (and their ids).
    pub fn copy_values_from(&mut self, other: &Mlp) {
        let source = other.param_values();
        let values = self.values_mut();
        for (v, o) in values.iter_mut().zip(&source) {
            Arc::make_mut(v).copy_from_slice(o);
        }
        self.leave_tensors_behind();
    }

    /// The values were updated in place: the tensors are written when next read.
    fn leave_tensors_behind(&mut self) {
        unlocked(&mut self.tensors).behind = true;
    }

    fn relu_after(&self, i: usize) -> bool {
        i + 1 < self.depth || self.relu_last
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
        for (i, (w, b)) in self.layers().into_iter().enumerate() {
            let params = (w, b);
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
        for (i, (w, b)) in self.layers().iter().enumerate() {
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
        let layers = self
            .layers()
            .iter()
            .map(|(w, b)| (fresh(w), fresh(b)))
            .collect();
        Mlp {
            tensors: Mutex::new(Tensors {
                layers,
                behind: false,
            }),
            depth: self.depth,
            relu_last: self.relu_last,
            values: Some(
                self.param_values()
                    .iter()
                    .map(|v| Arc::new(v.to_vec()))
                    .collect(),
            ),
        }
    }

    /// The parameters in a fixed order, `W_0, b_0, W_1, b_1, ...`: the tensors
    /// themselves (same ids), their data current.
    pub fn params(&self) -> Vec<Mat> {
        let t = self.current();
        t.layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect()
    }

    /// The width of the last layer's output.
    pub fn output_width(&self) -> usize {
        let last = self.lock().layers.last().map(|(w, _)| w.shape().1);
        last.expect("an MLP has a layer")
    }

    /// How many parameters [`Mlp::params`] has.
    pub fn param_count(&self) -> usize {
        2 * self.depth
    }

    /// The parameters, mutable, in the order of [`Mlp::params`] (drops the copy of
    /// their values).
    pub fn params_mut(&mut self) -> Vec<&mut Mat> {
        self.layers_mut()
            .iter_mut()
            .flat_map(|(w, b)| [w, b])
            .collect()
    }

    /// Names matching [`Mlp::params`], under `prefix`.
    pub fn param_names(&self, prefix: &str) -> Vec<String> {
        (0..self.depth)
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
            // The tensors as the gradients' keys: their data are not read.
            net.lock()
                .layers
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

/// Networks of the same sizes on one input `x` that carries a tape (the actor's heads on
/// its trunk), side by side, as one op: their parameters frozen, `x` getting the
/// gradient of both.
pub fn side_by_side<T: Tape<f32, Cpu> + Merge<NoneTape>>(nets: &[&Mlp], x: Mat<T>) -> Mat<T> {
    ensemble(nets, x, Mat::clone, true)
}

/// [`side_by_side`] with every network's parameters traced (the actor's step).
pub fn side_by_side_traced(nets: &[&Mlp], x: Traced) -> Traced {
    ensemble(nets, x, |p| p.trace(Gradients::leaky()), true)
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

impl Tensors {
    /// Where the data lag `values` (in the order of [`Mlp::params`]), the tensors take
    /// them.
    fn catch_up(&mut self, values: &Option<Vec<Arc<Vec<f32>>>>) {
        if !self.behind {
            return;
        }
        let values = values.as_ref().expect("values ahead of the tensors");
        let tensors = self.layers.iter_mut().flat_map(|(w, b)| [w, b]);
        for (t, v) in tensors.zip(values) {
            t.copy_from(v);
        }
        self.behind = false;
    }
}

/// The tensors behind `lock`, through `&mut` (no locking). A reader that panicked left
/// them whole: each tensor is written in one call, and `behind` cleared after the last.
fn unlocked(lock: &mut Mutex<Tensors>) -> &mut Tensors {
    lock.get_mut()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Whether every entry of every parameter is finite.
pub fn all_finite(params: &[&Mat]) -> bool {
    params
        .iter()
        .all(|p| p.as_vec().iter().all(|v| v.is_finite()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::tensor::device;
    use rand::SeedableRng;

    fn data(params: &[Mat]) -> Vec<Vec<f32>> {
        params.iter().map(|p| p.as_vec()).collect()
    }

    fn values(net: &Mlp) -> Vec<Vec<f32>> {
        net.param_values().iter().map(|v| v.to_vec()).collect()
    }

    /// In-place updates leave the tensors' data behind the values, and every way of
    /// reading the tensors (`params`, `layers`, a clone, `params_mut`) sees the updated
    /// values, with the tensors' ids kept.
    #[test]
    fn updated_values_reach_the_tensors_wherever_they_are_read() {
        let dev = device();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut online = Mlp::new(&dev, &[3, 4, 2], false, &mut rng);
        let mut target = online.fresh_copy();
        let mut grads = Gradients::leaky();
        // p <- p + g, with g = 1 for W_0 through a tensor `params` returned, 0 elsewhere.
        grads
            .get_or_alloc_mut(&online.params()[0])
            .unwrap()
            .fill(1.0);
        let add_grad = |_: usize, p: &mut [f32], g: &[f32]| {
            p.iter_mut().zip(g).for_each(|(v, g)| *v += g);
        };
        let before = values(&online);
        online.step_params(&mut grads, add_grad).unwrap();
        assert!(online.lock().behind, "Adam's step writes no tensor");
        let stepped = values(&online);
        assert!(stepped[0]
            .iter()
            .zip(&before[0])
            .all(|(a, b)| *a == b + 1.0));
        assert_eq!(
            stepped[1..],
            before[1..],
            "the gradients' keys are the same tensors"
        );
        let clone = online.clone();
        assert_eq!(data(&online.params()), stepped);
        assert!(!online.lock().behind);
        assert_eq!(data(&clone.params()), stepped, "a clone taken before");

        let before = values(&target);
        target.polyak_from(&online, 0.25);
        assert!(target.lock().behind, "Polyak writes no tensor");
        let want: Vec<Vec<f32>> = before
            .iter()
            .zip(values(&online))
            .map(|(t, o)| t.iter().zip(&o).map(|(t, o)| t * 0.75 + o * 0.25).collect())
            .collect();
        let layers: Vec<Mat> = target
            .layers()
            .into_iter()
            .flat_map(|(w, b)| [w, b])
            .collect();
        assert_eq!(data(&layers), want);

        target.copy_values_from(&online);
        let mutable: Vec<Vec<f32>> = target.params_mut().iter().map(|p| p.as_vec()).collect();
        assert_eq!(
            mutable,
            values(&online),
            "params_mut sees the copied values"
        );
    }
}
