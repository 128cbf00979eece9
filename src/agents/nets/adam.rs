//! Adam (Kingma & Ba 2015) over run-time shaped parameters, with the bias-corrected
//! moments of PyTorch's `torch.optim.Adam` (no weight decay, no amsgrad):
//!
//! ```text
//! m <- b1 m + (1 - b1) g;  v <- b2 v + (1 - b2) g^2
//! p <- p - lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)
//! ```
//!
//! in PyTorch's arithmetic (its single-tensor step): the scalars `1 - b1`, `1 - b2`,
//! `lr / (1 - b1^t)` and `sqrt(1 - b2^t)` in f64 from the f64 hyper-parameters, each
//! rounded once to f32, and per entry, in f32, `m <- m + (1 - b1) (g - m)`,
//! `v <- b2 v + (1 - b2) g g`, `p <- p - (lr / (1 - b1^t)) m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.
//! (In f32, `1 - 0.999f32` is 1.3e-5 below 0.001: the second moments would all sit that
//! far below PyTorch's.)
//!
//! Its state is plain `Vec<f32>`s so that checkpoints can store it exactly.

use crate::agents::kernels::parallel::{elementwise_chunks, run_blocks, split_rows};
use crate::agents::kernels::simd::elementwise_simd;
use crate::agents::tensor::Mat;
use dfdx::shapes::HasShape;
use serde::{Deserialize, Serialize};

/// Adam (Kingma and Ba 2015) over a list of parameters:
/// `m <- b1 m + (1 - b1) g`, `v <- b2 v + (1 - b2) g^2`,
/// `p <- p - lr (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)`.
/// The moments are tensors of the checkpoint; the rest is its JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    /// The learning rate.
    pub lr: f64,
    /// The first moment's decay (0.9).
    pub beta1: f64,
    /// The second moment's decay (0.999).
    pub beta2: f64,
    /// Added to the root of the second moment (1e-8).
    pub eps: f64,
    /// Steps taken (t).
    pub t: u64,
    /// First moments, one buffer per parameter.
    #[serde(skip)]
    pub m: Vec<Vec<f32>>,
    #[serde(skip)]
    /// Second moments, one buffer per parameter.
    pub v: Vec<Vec<f32>>,
}

impl Adam {
    /// Adam for parameters of the given sizes, PyTorch's defaults but `lr`.
    pub fn new(lr: f64, sizes: &[usize]) -> Adam {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: sizes.iter().map(|&n| vec![0.0; n]).collect(),
            v: sizes.iter().map(|&n| vec![0.0; n]).collect(),
        }
    }

    /// Adam for these parameters.
    pub fn for_params(lr: f64, params: &[Mat]) -> Adam {
        let sizes: Vec<usize> = params.iter().map(|p| p.shape().0 * p.shape().1).collect();
        Adam::new(lr, &sizes)
    }

    /// Starts a step: `t <- t + 1`; returns its scalars for [`Adam::step_slice`].
    pub fn begin_step(&mut self) -> AdamStep {
        self.t += 1;
        let t = self.t as i32;
        AdamStep {
            one_minus_b1: (1.0 - self.beta1) as f32,
            b2: self.beta2 as f32,
            one_minus_b2: (1.0 - self.beta2) as f32,
            step_size: (self.lr / (1.0 - self.beta1.powi(t))) as f32,
            bc2_sqrt: (1.0 - self.beta2.powi(t)).sqrt() as f32,
            eps: self.eps as f32,
        }
    }

    /// The update of parameter `j` (values `p`, gradient `g`) within the step that
    /// [`Adam::begin_step`] started.
    pub fn step_slice(&mut self, j: usize, step: AdamStep, p: &mut [f32], g: &[f32]) {
        let (m, v) = (&mut self.m[j], &mut self.v[j]);
        assert!(p.len() == g.len() && m.len() == g.len() && v.len() == g.len());
        // At the widest vector width the CPU has, in chunks on the pool's threads: each
        // entry's update is its own, so neither changes a bit.
        let chunks = elementwise_chunks(g.len());
        let (ps, ms, vs) = (
            split_rows(p, 1, &chunks),
            split_rows(m, 1, &chunks),
            split_rows(v, 1, &chunks),
        );
        let units: Vec<_> = chunks.iter().zip(ps).zip(ms).zip(vs).collect();
        run_blocks(units, |(((r, p), m), v)| {
            adam_elementwise(step, p, &g[r.clone()], m, v)
        });
    }

    /// One step on raw slices: `params[i] -= update(grads[i])`.
    pub fn step_slices(&mut self, params: &mut [&mut [f32]], grads: &[&[f32]]) {
        assert_eq!(params.len(), self.m.len());
        assert_eq!(grads.len(), self.m.len());
        let bc = self.begin_step();
        for (j, (p, g)) in params.iter_mut().zip(grads).enumerate() {
            self.step_slice(j, bc, p, g);
        }
    }
}

/// The scalars of one Adam step, each computed in f64 and rounded once to f32, as
/// PyTorch rounds them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamStep {
    /// `1 - b1`.
    pub one_minus_b1: f32,
    /// `b2`.
    pub b2: f32,
    /// `1 - b2`.
    pub one_minus_b2: f32,
    /// `lr / (1 - b1^t)`.
    pub step_size: f32,
    /// `sqrt(1 - b2^t)`.
    pub bc2_sqrt: f32,
    /// `eps`.
    pub eps: f32,
}

impl AdamStep {
    /// One entry's update, in PyTorch's order (module doc).
    #[inline(always)]
    pub fn apply(&self, p: &mut f32, g: f32, m: &mut f32, v: &mut f32) {
        *m += self.one_minus_b1 * (g - *m);
        *v = *v * self.b2 + self.one_minus_b2 * g * g;
        let denom = v.sqrt() / self.bc2_sqrt + self.eps;
        *p -= self.step_size * (*m / denom);
    }
}

elementwise_simd! {
    // Adam's element-wise update, zipped so that the compiler can vectorise it.
    fn adam_elementwise(
        step: AdamStep,
        p: &mut [f32],
        g: &[f32],
        m: &mut [f32],
        v: &mut [f32]
    ) {
        for (((p, &gi), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            step.apply(p, gi, m, v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_lr_against_the_gradient_sign() {
        // With bias correction, the first step is lr * g / (|g| + eps) = lr * sign(g).
        let mut adam = Adam::new(0.1, &[2]);
        let mut p = vec![1.0f32, -1.0];
        adam.step_slices(&mut [&mut p], &[&[4.0, -0.5]]);
        assert!(
            (p[0] - 0.9).abs() < 1e-6 && (p[1] + 0.9).abs() < 1e-6,
            "{p:?}"
        );
    }

    #[test]
    fn minimises_a_quadratic() {
        let mut adam = Adam::new(0.05, &[1]);
        let mut p = vec![3.0f32];
        for _ in 0..2000 {
            let g = [2.0 * (p[0] - 1.0)];
            adam.step_slices(&mut [&mut p], &[&g]);
        }
        assert!((p[0] - 1.0).abs() < 1e-2, "{p:?}");
    }
}
