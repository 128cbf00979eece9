//! Actors: the tanh-squashed Gaussian of SAC/OPAC and the deterministic actor of TD3.
//!
//! Gaussian (Haarnoja et al. 2018, App. C; paper Sec. 5, Eq. 4): a trunk `h(s)` with two
//! heads, the mean `mu(s)` and a raw log-std squashed smoothly into
//! `[log_std_min, log_std_max]` by `log_std = min + (max - min) (tanh(raw) + 1) / 2`
//! (a clamp that keeps its gradient), or, as Stable-Baselines3 does, clamped
//! ([`LogStdBound`]). A sample is
//!
//! ```text
//! u = mu + sigma * kappa,  kappa ~ N(0, I)      (re-parameterisation, Eq. 4)
//! a = bias + scale * tanh(u)                     (scaled to the action bounds)
//! log pi(a|s) = sum_j [ log N(u_j; mu_j, sigma_j) - log scale_j - log(1 - tanh(u_j)^2) ]
//! ```
//!
//! with `log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))`, exact and stable for large
//! |u|. The deterministic actor outputs `a = bias + scale * tanh(mu(s))`; the Gaussian's
//! deterministic (evaluation) action is the same expression of its mean.

use crate::agents::kernels::context::current_kernels;
use crate::agents::kernels::linear::Kernels;
use crate::agents::kernels::parallel::MIN_SPLIT_COLS;
use crate::agents::nets::{side_by_side, side_by_side_traced, Mlp};
use crate::agents::tensor::{mat, Mat};
use crate::config::spec::LogStdBound;
use dfdx::prelude::*;
use rand_chacha::ChaCha8Rng;

/// A batch of per-row values (one per sample) carrying tape `T`.
pub type Col<T = NoneTape> = Tensor<(usize,), f32, Cpu, T>;
/// A scalar (a loss) carrying tape `T`.
pub type Scalar<T = NoneTape> = Tensor<(), f32, Cpu, T>;

/// How parameters enter a forward pass: frozen (no tape) or traced.
pub trait Mode {
    /// The tape outputs carry: `NoneTape` when frozen, an owned tape when traced.
    type T: Tape<f32, Cpu> + Merge<Self::T> + Merge<NoneTape>;
    /// `mlp` on the network input `x`, whose own gradient nobody reads.
    fn run_leaf(mlp: &Mlp, x: Mat) -> Mat<Self::T>;
    /// `mlp` on `x`, which may carry a tape from earlier ops.
    fn run(mlp: &Mlp, x: Mat<Self::T>) -> Mat<Self::T>;
    /// Networks of the same sizes on `x`, their outputs side by side, as one op.
    fn run_side_by_side(mlps: &[&Mlp], x: Mat<Self::T>) -> Mat<Self::T>;
}

/// Parameters frozen, no tape: target values, acting, evaluation.
pub struct Frozen;
/// Parameters traced: the actor's own update.
pub struct Train;

impl Mode for Frozen {
    type T = NoneTape;
    fn run_leaf(mlp: &Mlp, x: Mat) -> Mat {
        mlp.forward(x)
    }
    fn run(mlp: &Mlp, x: Mat) -> Mat {
        mlp.forward(x)
    }
    fn run_side_by_side(mlps: &[&Mlp], x: Mat) -> Mat {
        side_by_side(mlps, x)
    }
}

impl Mode for Train {
    type T = OwnedTape<f32, Cpu>;
    fn run_leaf(mlp: &Mlp, x: Mat) -> Mat<Self::T> {
        mlp.forward_traced_leaf(x.traced(Gradients::leaky()))
    }
    fn run(mlp: &Mlp, x: Mat<Self::T>) -> Mat<Self::T> {
        mlp.forward_traced(x)
    }
    fn run_side_by_side(mlps: &[&Mlp], x: Mat<Self::T>) -> Mat<Self::T> {
        side_by_side_traced(mlps, x)
    }
}

/// The affine map from `[-1, 1]` to the action box: `a = bias + scale * y`.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    /// Lower bounds of the action box.
    pub low: Vec<f32>,
    /// Upper bounds of the action box.
    pub high: Vec<f32>,
    /// The half-range `(high - low) / 2`.
    pub scale: Vec<f32>,
    /// The centre `(high + low) / 2`.
    pub bias: Vec<f32>,
}

impl Bounds {
    /// The map onto the box `[low, high]`.
    pub fn new(low: &[f64], high: &[f64]) -> Bounds {
        let scale = low
            .iter()
            .zip(high)
            .map(|(l, h)| ((h - l) / 2.0) as f32)
            .collect();
        let bias = low
            .iter()
            .zip(high)
            .map(|(l, h)| ((h + l) / 2.0) as f32)
            .collect();
        Bounds {
            low: low.iter().map(|&v| v as f32).collect(),
            high: high.iter().map(|&v| v as f32).collect(),
            scale,
            bias,
        }
    }

    /// The action's size.
    pub fn dim(&self) -> usize {
        self.scale.len()
    }

    /// `scale` or `bias` repeated over `n` rows, as a matrix.
    fn rows(dev: &Cpu, v: &[f32], n: usize) -> Mat {
        let data: Vec<f32> = (0..n).flat_map(|_| v.iter().copied()).collect();
        mat(dev, data, n, v.len())
    }

    /// Clips a row-major batch of actions to the box.
    pub fn clip(&self, actions: &mut [f32]) {
        let d = self.dim();
        for (i, a) in actions.iter_mut().enumerate() {
            *a = a.clamp(self.low[i % d], self.high[i % d]);
        }
    }
}

/// `log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))`, softplus(z) = relu(z) + log(1 + e^-|z|).
fn log_one_minus_tanh_sq<T: Tape<f32, Cpu> + Merge<T>>(u: Mat<T>) -> Mat<T> {
    let z = u.retaped::<T>() * -2.0f32;
    let softplus = z.retaped::<T>().relu() + ((z.abs().negate().exp() + 1.0f32).ln());
    ((u.negate() - softplus) + std::f32::consts::LN_2) * 2.0f32
}

/// The squashed Gaussian from its mean and log-std and the standard normal draws
/// `kappa` (all `n x d`): the actions and `log pi(a|s)` per row. With `tanh_log_eps` > 0
/// the density's term is `log(1 - tanh(u)^2 + eps)` (Stable-Baselines3's), else the
/// exact, stable form.
pub fn squashed_gaussian<T: Tape<f32, Cpu> + Merge<T> + Merge<NoneTape>>(
    mu: Mat<T>,
    log_std: Mat<T>,
    kappa: &Mat,
    bounds: &Bounds,
    tanh_log_eps: f32,
) -> (Mat<T>, Col<T>) {
    let dev = kappa.device().clone();
    let (n, d) = *kappa.shape();
    let u = mu + log_std.retaped::<T>().exp() * kappa.clone();
    let y = u.retaped::<T>().tanh();
    let action = y * Bounds::rows(&dev, &bounds.scale, n) + Bounds::rows(&dev, &bounds.bias, n);
    // log N(u; mu, sigma) = -kappa^2 / 2 - log sigma - log(2 pi) / 2, per entry.
    let half_kappa_sq: Vec<f32> = kappa.as_vec().iter().map(|k| -0.5 * k * k).collect();
    let const_per_row = -(d as f32) * 0.5 * (2.0 * std::f32::consts::PI).ln()
        - bounds.scale.iter().map(|s| s.ln()).sum::<f32>();
    let log_jacobian = if tanh_log_eps > 0.0 {
        ((u.tanh().square().negate() + 1.0f32) + tanh_log_eps).ln()
    } else {
        log_one_minus_tanh_sq(u)
    };
    let per_entry = log_std.negate() + mat(&dev, half_kappa_sq, n, d) - log_jacobian;
    let log_pi = per_entry.sum::<(usize,), Axis<1>>() + const_per_row;
    (action, log_pi)
}

/// The actor network.
#[derive(Debug, Clone)]
pub struct Actor {
    /// Hidden layers, ReLU after each.
    pub trunk: Mlp,
    /// Mean head (the action itself, before tanh, for the deterministic actor).
    pub mean: Mlp,
    /// Raw log-std head (Gaussian only).
    pub log_std: Option<Mlp>,
    /// Lower clamp of the log-std.
    pub log_std_min: f32,
    /// Upper clamp of the log-std.
    pub log_std_max: f32,
    /// How the raw head is kept within the clamps.
    pub log_std_bound: LogStdBound,
    /// `eps` of the log-density's `log(1 - tanh(u)^2 + eps)` (0: exact).
    pub tanh_log_eps: f32,
}

impl Actor {
    /// An actor for `obs_dim -> act_dim` with the trunk `hidden`, a Gaussian one
    /// (mean and log-std heads) or a deterministic one (mean head only).
    pub fn new(
        dev: &Cpu,
        obs_dim: usize,
        act_dim: usize,
        hidden: &[usize],
        gaussian: bool,
        log_std_bounds: (f32, f32, LogStdBound),
        rng: &mut ChaCha8Rng,
    ) -> Actor {
        let mut sizes = vec![obs_dim];
        sizes.extend_from_slice(hidden);
        let last = *hidden.last().expect("at least one hidden layer");
        let trunk = Mlp::new(dev, &sizes, true, rng);
        let mean = Mlp::new(dev, &[last, act_dim], false, rng);
        let log_std = gaussian.then(|| Mlp::new(dev, &[last, act_dim], false, rng));
        Actor {
            trunk,
            mean,
            log_std,
            log_std_min: log_std_bounds.0,
            log_std_max: log_std_bounds.1,
            log_std_bound: log_std_bounds.2,
            tanh_log_eps: 0.0,
        }
    }

    /// A copy with fresh tensor ids (for a target actor).
    pub fn fresh_copy(&self) -> Actor {
        Actor {
            trunk: self.trunk.fresh_copy(),
            mean: self.mean.fresh_copy(),
            log_std: self.log_std.as_ref().map(Mlp::fresh_copy),
            log_std_min: self.log_std_min,
            log_std_max: self.log_std_max,
            log_std_bound: self.log_std_bound,
            tanh_log_eps: self.tanh_log_eps,
        }
    }

    /// The parameters: trunk, mean head, log-std head.
    pub fn params(&self) -> Vec<Mat> {
        let mut p = self.trunk.params();
        p.extend(self.mean.params());
        if let Some(l) = &self.log_std {
            p.extend(l.params());
        }
        p
    }

    /// Its networks, in the order their parameters take in [`Actor::params`].
    pub fn nets(&self) -> Vec<&Mlp> {
        let mut n = vec![&self.trunk, &self.mean];
        n.extend(&self.log_std);
        n
    }

    /// [`Actor::nets`], mutable.
    pub fn nets_mut(&mut self) -> Vec<&mut Mlp> {
        let mut n = vec![&mut self.trunk, &mut self.mean];
        n.extend(&mut self.log_std);
        n
    }

    /// The parameters, mutable, in the order of [`Actor::params`].
    pub fn params_mut(&mut self) -> Vec<&mut Mat> {
        let mut p = self.trunk.params_mut();
        p.extend(self.mean.params_mut());
        if let Some(l) = &mut self.log_std {
            p.extend(l.params_mut());
        }
        p
    }

    /// The parameters' names, `prefix.trunk.0.w` and so on, in the order of
    /// [`Actor::params`].
    pub fn param_names(&self, prefix: &str) -> Vec<String> {
        let mut n = self.trunk.param_names(&format!("{prefix}.trunk"));
        n.extend(self.mean.param_names(&format!("{prefix}.mean")));
        if let Some(l) = &self.log_std {
            n.extend(l.param_names(&format!("{prefix}.log_std")));
        }
        n
    }

    /// `(mu, log_std)` of the Gaussian, log-std squashed or clamped into its bounds.
    fn heads<M: Mode>(&self, obs: Mat) -> (Mat<M::T>, Mat<M::T>) {
        let head = self.log_std.as_ref().expect("a Gaussian actor");
        let h = M::run_leaf(&self.trunk, obs);
        // The reference step runs dfdx's own ops head by head. The fused kernels run both
        // heads as one op, `[mu | raw]` in one pass over `h`: each output column sums as
        // its head's would, and `h`'s gradient is the same two terms added (the reference
        // tests hold the two bit for bit). Heads of one column stay apart: each is a
        // matrix-vector product, which `gemm` sums in another order than two columns.
        let apart = self.mean.output_width() < MIN_SPLIT_COLS;
        let (mu, raw) = if current_kernels() == Kernels::Dfdx || apart {
            (M::run(&self.mean, h.retaped::<M::T>()), M::run(head, h))
        } else {
            let both = M::run_side_by_side(&[&self.mean, head], h);
            let d = both.shape().1 / 2;
            (
                both.retaped::<M::T>().slice((.., 0..d)),
                both.slice((.., d..2 * d)),
            )
        };
        let log_std = match self.log_std_bound {
            LogStdBound::Squash => {
                let half_range = 0.5 * (self.log_std_max - self.log_std_min);
                (raw.tanh() + 1.0f32) * half_range + self.log_std_min
            }
            LogStdBound::Clamp => raw.clamp(self.log_std_min, self.log_std_max),
        };
        (mu, log_std)
    }

    /// A re-parameterised sample of the Gaussian actor and its log-probability.
    pub fn sample<M: Mode>(
        &self,
        obs: Mat,
        kappa: &Mat,
        bounds: &Bounds,
    ) -> (Mat<M::T>, Col<M::T>) {
        let (mu, log_std) = self.heads::<M>(obs);
        squashed_gaussian(mu, log_std, kappa, bounds, self.tanh_log_eps)
    }

    /// The deterministic action `bias + scale * tanh(mu(s))` (the Gaussian's mean action,
    /// or the deterministic actor's output).
    pub fn deterministic<M: Mode>(&self, obs: Mat, bounds: &Bounds) -> Mat<M::T> {
        let n = obs.shape().0;
        let dev = obs.device().clone();
        let h = M::run_leaf(&self.trunk, obs);
        let mu = M::run(&self.mean, h);
        mu.tanh() * Bounds::rows(&dev, &bounds.scale, n) + Bounds::rows(&dev, &bounds.bias, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// With a zero mean head and `kappa = 0`, `u = 0` and
    /// `log pi = -log_std - log(2 pi) / 2`: the log-std is read back from `log pi`. The
    /// log-std head is set to weights 0 and bias `b`: clamped, `log_std = clamp(b, -20, 2)`;
    /// squashed, `-20 + 11 (tanh(b) + 1)`.
    #[test]
    fn the_log_std_is_clamped_or_squashed_into_its_bounds() {
        let dev = crate::agents::tensor::device();
        let bounds = Bounds::new(&[-1.0], &[1.0]);
        let half_log_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        for (mode, b, want) in [
            (LogStdBound::Clamp, 5.0f32, 2.0f32),
            (LogStdBound::Clamp, -1.0, -1.0),
            (LogStdBound::Clamp, -30.0, -20.0),
            (LogStdBound::Squash, 0.0, -9.0),
            (
                LogStdBound::Squash,
                1.0,
                -20.0 + 11.0 * (1.0f32.tanh() + 1.0),
            ),
        ] {
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            let mut actor = Actor::new(&dev, 2, 1, &[4], true, (-20.0, 2.0, mode), &mut rng);
            let zero = |(w, b): &mut (Mat, Mat), bias: f32| {
                let (i, o) = *w.shape();
                *w = mat(&dev, vec![0.0; i * o], i, o);
                *b = mat(&dev, vec![bias; o], 1, o);
            };
            zero(&mut actor.mean.layers_mut()[0], 0.0);
            zero(&mut actor.log_std.as_mut().unwrap().layers_mut()[0], b);
            let obs = mat(&dev, vec![0.3, -0.7], 1, 2);
            let kappa = mat(&dev, vec![0.0], 1, 1);
            let (_, log_pi) = actor.sample::<Frozen>(obs, &kappa, &bounds);
            let log_std = -log_pi.as_vec()[0] - half_log_2pi;
            assert!(
                (log_std - want).abs() < 1e-5,
                "{mode:?} b = {b}: log-std {log_std}, want {want}"
            );
        }
    }
}
