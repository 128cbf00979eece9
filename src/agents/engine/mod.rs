//! One actor-critic engine for OPAC, SAC, TD3, TADD and their ablations: the state of
//! an agent in one struct, and [`Engine::update`] doing one iteration of Algorithm 1's
//! inner loop on a sampled batch.
//!
//! Per update (Algorithm 1; Sec. 5):
//!
//! 1. target, without any tape (stop-gradient by type): a' from the target actor (OPAC,
//!    TD3, TADD) or the online actor (SAC), smoothed by clipped noise where the spec
//!    says, then [`soft_td_targets`]
//!    `y = r + gamma (1 - terminated) (rule(Q'_1..Q'_M)(s', a') - alpha log pi(a~|s'))`;
//! 2. every critic: one Adam step on `mean((Q_i(s, a) - y)^2)`;
//! 3. every D-th update: the actor (ascending `Q_1`, or `min_i Q_i` for SAC, minus
//!    `alpha log pi`), alpha (`J(alpha)`, Sec. 5), and the Polyak update of every target
//!    network.

use crate::agents::kernels::parallel::on_pool;
use crate::agents::nets::adam::Adam;
use crate::agents::nets::policy::{Actor, Bounds, Frozen, Mode, Scalar, Train};
use crate::agents::nets::{all_finite, ensemble_forward, ensemble_forward_traced, Mlp};
use crate::agents::replay::Batch;
use crate::agents::tensor::{mat, Mat};
use crate::config::spec::{
    ActorQ, AlphaLoss, CheckedSpec, CriticLoss, PolicyKind, Spec, SpecError,
};
use crate::targets::TargetRule;
use dfdx::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

#[cfg(test)]
mod independent;
#[cfg(test)]
mod reference;

/// Why an update or the engine's construction failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// The spec was refused.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// A loss or parameter became NaN or infinite.
    #[error("non-finite {what} at update {update}")]
    Diverged {
        /// What went non-finite.
        what: &'static str,
        /// The update it happened at.
        update: u64,
    },
    /// The batch's arrays disagree with its length or the engine's sizes.
    #[error("batch sizes disagree: {0}")]
    Shape(String),
    /// Replayed noise was missing or of the wrong length at a site.
    #[error("replayed noise at {site:?}: {found}, {wanted} wanted")]
    Noise {
        /// Where the update drew.
        site: NoiseSite,
        /// What the queue held ("none", or a length).
        found: String,
        /// The draws wanted.
        wanted: usize,
    },
}

/// What one update measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    /// Mean over critics of each critic's mean squared TD error.
    pub critic_loss: f32,
    /// The actor's loss, when it was updated.
    pub actor_loss: Option<f32>,
    /// The temperature alpha after the update.
    pub alpha: f32,
    /// Mean of `Q_1(s, a)` over the batch.
    pub mean_q: f32,
    /// `-mean log pi(a|s)` of the actor's fresh samples, when a Gaussian actor was updated.
    pub entropy: Option<f32>,
}

/// Wall time spent in each phase of [`Engine::update_timed`], summed over calls.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseTimes {
    /// Next actions, target-network values and the TD targets.
    pub target: Duration,
    /// Every critic's forward, backward and Adam step.
    pub critic: Duration,
    /// The actor's forward (through a critic), backward and Adam step.
    pub actor: Duration,
    /// The temperature's step (0 for a deterministic actor, which has none).
    pub alpha: Duration,
    /// Polyak averaging of every target network (and TADD's history).
    pub polyak: Duration,
}

/// `y_t = r_t + discount_t (rule(q_t) - alpha log_pi_t)` with
/// `discount_t = gamma (1 - terminated_t)`, over a batch: `q_t` holds `rule.n_values()`
/// target values per row (row-major), `log_pi_t` the log-probabilities of the next
/// actions when the target is soft. Truncated transitions bootstrap (they are not
/// terminated). The ensemble reduction is [`TargetRule::apply_rows`], never re-written.
pub fn soft_td_targets(
    r_t: &[f32],
    terminated_t: &[f32],
    gamma: f32,
    q_t: &[f32],
    rule: &TargetRule,
    alpha: f32,
    log_pi_t: Option<&[f32]>,
) -> Result<Vec<f32>, EngineError> {
    let n = r_t.len();
    if terminated_t.len() != n || log_pi_t.is_some_and(|l| l.len() != n) {
        return Err(EngineError::Shape(format!(
            "{n} rewards, {} terminated flags, {:?} log-probabilities",
            terminated_t.len(),
            log_pi_t.map(|l| l.len())
        )));
    }
    let mut v_t = vec![0.0f32; n];
    rule.apply_rows(q_t, &mut v_t)
        .map_err(|e| EngineError::Shape(e.to_string()))?;
    Ok((0..n)
        .map(|i| {
            let entropy_t = log_pi_t.map_or(0.0, |l| alpha * l[i]);
            let discount_t = gamma * (1.0 - terminated_t[i]);
            crate::targets::td_target(r_t[i], discount_t, v_t[i] - entropy_t)
        })
        .collect())
}

/// Row-wise `[a | b]` of two row-major batches.
fn concat_rows(a: &[f32], da: usize, b: &[f32], db: usize) -> Vec<f32> {
    a.chunks_exact(da)
        .zip(b.chunks_exact(db))
        .flat_map(|(x, y)| x.iter().chain(y).copied())
        .collect()
}

fn randn(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect()
}

/// Where an update draws standard normal noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoiseSite {
    /// The target policy smoothing noise on `a'` (TD3, OPAC, TADD), `[n, act_dim]`.
    TargetSmoothing,
    /// The re-parameterisation draws of the Gaussian sample at `s'`, `[n, act_dim]`.
    TargetSample,
    /// The re-parameterisation draws of the actor's sample at `s`, `[n, act_dim]`.
    ActorSample,
}

/// A deliberate departure from Algorithm 1's update, for showing that a comparison with
/// another implementation catches it (`tests/sb3_lockstep.rs`); never set in training.
#[doc(hidden)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Deviation {
    /// The actor, alpha and the targets step one update early: at `t = D - 1, 2D - 1, ...`.
    ActorEarly,
    /// ... one update late: at `t = D + 1, 2D + 1, ...`.
    ActorLate,
    /// Polyak averaging before the actor's step instead of after it.
    PolyakBeforeActor,
    /// The temperature is not detached in the actor's loss: its gradient also takes the
    /// actor loss's `d/d log alpha = alpha mean log pi`.
    AlphaNotDetached,
    /// The actor ascends the target critics' Q instead of the critics'.
    ActorOnTargetCritics,
}

/// Standard normal draws handed to [`Engine::update`] in place of its own generator's,
/// one array per site and update, taken in order: for lockstep comparisons with another
/// implementation that recorded what it drew. An update that finds no array for a site
/// it draws at, or one of the wrong length, fails with [`EngineError::Noise`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayedNoise {
    queues: [VecDeque<Vec<f32>>; 3],
}

impl ReplayedNoise {
    /// Queues `draws` for the next update that draws at `site`.
    pub fn push(&mut self, site: NoiseSite, draws: Vec<f32>) {
        self.queues[site as usize].push_back(draws);
    }

    /// Arrays still queued at `site`.
    pub fn queued(&self, site: NoiseSite) -> usize {
        self.queues[site as usize].len()
    }
}

/// The whole learning state of one agent.
#[derive(Debug, Clone)]
pub struct Engine {
    pub(crate) spec: CheckedSpec,
    pub(crate) rule: TargetRule,
    pub(crate) bounds: Bounds,
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    pub(crate) actor: Actor,
    pub(crate) actor_target: Option<Actor>,
    pub(crate) critics: Vec<Mlp>,
    pub(crate) critic_targets: Vec<Mlp>,
    /// For each critic past the second, under TADD: its last K target networks, oldest
    /// first (the newest is the current target). Empty otherwise.
    pub(crate) history: Vec<VecDeque<Mlp>>,
    pub(crate) actor_opt: Adam,
    pub(crate) critic_opts: Vec<Adam>,
    pub(crate) log_alpha: f32,
    pub(crate) alpha_opt: Adam,
    pub(crate) target_entropy: f32,
    /// Updates done (Algorithm 1's t, counted over updates).
    pub(crate) updates: u64,
    /// Noise of the targets and of the actor's re-parameterised samples.
    pub(crate) rng: ChaCha8Rng,
    /// Draws taken instead of `rng`'s, where given ([`Engine::replay_noise`]).
    replayed: Option<Box<ReplayedNoise>>,
    /// A deliberate departure from the update ([`Engine::deviate`]); `None` in training.
    deviation: Option<Deviation>,
    dev: Cpu,
}

impl Engine {
    /// A fresh agent; every parameter is drawn from a generator seeded by `seed`.
    pub fn new(
        spec: Spec,
        obs_dim: usize,
        act_low: &[f64],
        act_high: &[f64],
        seed: u64,
    ) -> Result<Engine, EngineError> {
        let spec = spec.check()?;
        let rule = spec.rule()?;
        let act_dim = act_low.len();
        let dev = crate::agents::tensor::device();
        let mut init = ChaCha8Rng::seed_from_u64(seed);
        let gaussian = spec.policy == PolicyKind::Gaussian;
        let mut actor = Actor::new(
            &dev,
            obs_dim,
            act_dim,
            &spec.hidden,
            gaussian,
            (
                spec.log_std_min as f32,
                spec.log_std_max as f32,
                spec.log_std_bound,
            ),
            &mut init,
        );
        actor.tanh_log_eps = spec.tanh_log_eps as f32;
        let actor_target = spec.target_actor.then(|| actor.fresh_copy());
        let mut sizes = vec![obs_dim + act_dim];
        sizes.extend_from_slice(&spec.hidden);
        sizes.push(1);
        let critics: Vec<Mlp> = (0..spec.critics)
            .map(|_| Mlp::new(&dev, &sizes, false, &mut init))
            .collect();
        let critic_targets: Vec<Mlp> = critics.iter().map(Mlp::fresh_copy).collect();
        let history = match spec.target_rule {
            crate::targets::RuleKind::Tadd => critic_targets[2..]
                .iter()
                .map(|t| (0..spec.tadd_k).map(|_| t.fresh_copy()).collect())
                .collect(),
            _ => Vec::new(),
        };
        let lr = spec.lr;
        let actor_opt = Adam::for_params(lr, &actor.params());
        let critic_opts = critics
            .iter()
            .map(|c| Adam::for_params(lr, &c.params()))
            .collect();
        Ok(Engine {
            rule,
            bounds: Bounds::new(act_low, act_high),
            obs_dim,
            act_dim,
            actor,
            actor_target,
            critics,
            critic_targets,
            history,
            actor_opt,
            critic_opts,
            log_alpha: (spec.init_alpha as f32).ln(),
            alpha_opt: Adam::new(lr, &[1]),
            target_entropy: spec.resolved_target_entropy(act_dim) as f32,
            updates: 0,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_0f7a_26e7),
            replayed: None,
            deviation: None,
            spec,
            dev,
        })
    }

    /// Bytes an engine of `spec` on these sizes would hold, estimated before it is
    /// built (saturating, so that no spec overflows it): every network's parameters
    /// with, for the trained ones, their gradients and Adam's two moments; the target
    /// networks and TADD's `K` snapshots of each critic past the second; and the
    /// activations of one batch through each network, forward and backward (four floats
    /// a unit a row: the output, its activation and both gradients).
    pub fn memory_estimate(spec: &Spec, obs_dim: usize, act_dim: usize) -> u64 {
        use crate::resources::{mul, sum};
        let layers = |sizes: &[usize]| {
            sum(sizes
                .windows(2)
                .map(|w| sum([mul(w[0] as u64, w[1] as u64), w[1] as u64])))
        };
        let mut trunk = vec![obs_dim];
        trunk.extend_from_slice(&spec.hidden);
        let last = spec.hidden.last().copied().unwrap_or(0);
        let heads = if spec.policy == PolicyKind::Gaussian {
            2
        } else {
            1
        };
        let actor = sum([layers(&trunk), mul(heads, layers(&[last, act_dim]))]);
        let mut q = vec![obs_dim + act_dim];
        q.extend_from_slice(&spec.hidden);
        q.push(1);
        let critic = layers(&q);
        let m = spec.critics as u64;
        let snapshots = match spec.target_rule {
            crate::targets::RuleKind::Tadd => mul(m.saturating_sub(2), spec.tadd_k as u64),
            _ => 0,
        };
        // Trained: value, gradient, two moments. Targets and snapshots: value.
        let floats = sum([
            mul(actor, 4 + spec.target_actor as u64),
            mul(critic, mul(m, 5)),
            mul(critic, snapshots),
        ]);
        let width = sum(q.iter().map(|&w| w as u64));
        // Through the critics, their targets and the actor: each layer's output, its
        // activation and their gradients (measured in tests/checkpoint_memory.rs).
        let activations = mul(
            mul(spec.batch_size as u64, width),
            mul(sum([mul(2, m), 2]), 4),
        );
        mul(sum([floats, activations]), 4)
    }

    /// The temperature `alpha = exp(log alpha)`.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// `log alpha`, the parameter the temperature's optimiser steps.
    pub fn log_alpha(&self) -> f32 {
        self.log_alpha
    }

    fn gaussian(&self) -> bool {
        self.spec.policy == PolicyKind::Gaussian
    }

    /// Whether targets and the actor loss carry the entropy term.
    fn soft(&self) -> bool {
        self.spec.entropy && self.gaussian()
    }

    /// Adds `N(0, (std * scale)^2)` noise, clipped to `+-clip * scale` when `clip` is
    /// given, to row-major actions, then clips them to the box; draws nothing when `std`
    /// is 0.
    fn add_noise(&self, actions: &mut [f32], std: f64, clip: Option<f64>, rng: &mut ChaCha8Rng) {
        let z = if std > 0.0 {
            randn(rng, actions.len())
        } else {
            Vec::new()
        };
        self.apply_noise(actions, std, clip, &z);
    }

    /// [`Engine::add_noise`] with its standard normal draws `z` given (one per entry;
    /// none when `std` is 0): `eta = z std scale`.
    fn apply_noise(&self, actions: &mut [f32], std: f64, clip: Option<f64>, z: &[f32]) {
        if std > 0.0 {
            let d = self.act_dim;
            for (i, (a, &z)) in actions.iter_mut().zip(z).enumerate() {
                let s = self.bounds.scale[i % d];
                let mut eta = z * std as f32 * s;
                if let Some(c) = clip {
                    let c = c as f32 * s;
                    eta = eta.clamp(-c, c);
                }
                *a += eta;
            }
        }
        self.bounds.clip(actions);
    }

    /// The behaviour action at `obs` (Algorithm 1: `a ~ pi(.|s) + eta`, clipped).
    /// Updates done so far (Algorithm 1's t, counted over updates).
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The checked hyper-parameters.
    pub fn spec(&self) -> &Spec {
        &self.spec
    }

    /// The actor `pi_theta`.
    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    /// The target actor `pi_theta'`, where the algorithm has one (not SAC).
    pub fn actor_target(&self) -> Option<&Actor> {
        self.actor_target.as_ref()
    }

    /// The critics `Q_phi_1..M`.
    pub fn critics(&self) -> &[Mlp] {
        &self.critics
    }

    /// The target critics `Q_phi'_1..M`.
    pub fn critic_targets(&self) -> &[Mlp] {
        &self.critic_targets
    }

    /// Under TADD, for each critic past the second, its last K target networks, oldest
    /// first; empty otherwise.
    pub fn history(&self) -> &[VecDeque<Mlp>] {
        &self.history
    }

    /// The behaviour action at `obs`: a sample of `pi(.|s)` (Gaussian actors) or
    /// `mu(s)` (deterministic ones), plus the exploration noise
    /// `N(0, sigma)` in half-range units, clipped to the action box (Algorithm 1, step 4).
    pub fn act(&self, obs: &[f64], rng: &mut ChaCha8Rng) -> Vec<f64> {
        let s = mat(
            &self.dev,
            obs.iter().map(|&v| v as f32).collect(),
            1,
            self.obs_dim,
        );
        let mut a = if self.gaussian() {
            let kappa = mat(&self.dev, randn(rng, self.act_dim), 1, self.act_dim);
            self.actor
                .sample::<Frozen>(s, &kappa, &self.bounds)
                .0
                .as_vec()
        } else {
            self.actor.deterministic::<Frozen>(s, &self.bounds).as_vec()
        };
        self.add_noise(&mut a, self.spec.exploration_noise, None, rng);
        a.into_iter().map(f64::from).collect()
    }

    /// The deterministic evaluation action (Sec. 8: the mean action, no noise).
    pub fn act_deterministic(&self, obs: &[f64]) -> Vec<f64> {
        let s = mat(
            &self.dev,
            obs.iter().map(|&v| v as f32).collect(),
            1,
            self.obs_dim,
        );
        let mut a = self.actor.deterministic::<Frozen>(s, &self.bounds).as_vec();
        self.bounds.clip(&mut a);
        a.into_iter().map(f64::from).collect()
    }

    /// `a'` and, for soft targets, `log pi(a~|s')` at the un-noised sample a~ (A.3's
    /// closing note: "in practice, we compute the entropy using only a' and without the
    /// noise").
    fn next_actions(
        &mut self,
        next_obs: &Mat,
        n: usize,
    ) -> Result<(Vec<f32>, Option<Vec<f32>>), EngineError> {
        let kappa = if self.gaussian() {
            let draws = self.standard_normal(NoiseSite::TargetSample, n * self.act_dim)?;
            Some(mat(&self.dev, draws, n, self.act_dim))
        } else {
            None
        };
        let actor = self.actor_target.as_ref().unwrap_or(&self.actor);
        let (mut a, log_pi) = match &kappa {
            Some(kappa) => {
                let (a, lp) = actor.sample::<Frozen>(next_obs.clone(), kappa, &self.bounds);
                (a.as_vec(), Some(lp.as_vec()))
            }
            None => {
                let a = actor.deterministic::<Frozen>(next_obs.clone(), &self.bounds);
                (a.as_vec(), None)
            }
        };
        let z = if self.spec.policy_noise > 0.0 {
            self.standard_normal(NoiseSite::TargetSmoothing, a.len())?
        } else {
            Vec::new()
        };
        self.apply_noise(
            &mut a,
            self.spec.policy_noise,
            Some(self.spec.noise_clip),
            &z,
        );
        Ok((a, if self.soft() { log_pi } else { None }))
    }

    /// `n` standard normal draws for `site`: the replayed ones where given, else the
    /// engine's generator's.
    fn standard_normal(&mut self, site: NoiseSite, n: usize) -> Result<Vec<f32>, EngineError> {
        match &mut self.replayed {
            None => Ok(randn(&mut self.rng, n)),
            Some(replayed) => match replayed.queues[site as usize].pop_front() {
                Some(draws) if draws.len() == n => Ok(draws),
                found => Err(EngineError::Noise {
                    site,
                    found: found.map_or("none".to_string(), |d| format!("{} draws", d.len())),
                    wanted: n,
                }),
            },
        }
    }

    /// From now on, every update takes its standard normal draws from `noise` instead of
    /// the engine's generator (which is left where it is); `None` goes back to the
    /// generator. Returns what was still queued.
    pub fn replay_noise(&mut self, noise: Option<ReplayedNoise>) -> Option<ReplayedNoise> {
        std::mem::replace(&mut self.replayed, noise.map(Box::new)).map(|b| *b)
    }

    /// Departs from the update as `deviation` says, for tests that show a comparison
    /// catches the departure.
    #[doc(hidden)]
    pub fn deviate(&mut self, deviation: Option<Deviation>) {
        self.deviation = deviation;
    }

    /// The replayed draws still queued, when replaying.
    pub fn replayed_noise(&self) -> Option<&ReplayedNoise> {
        self.replayed.as_deref()
    }

    /// The target networks the rule reads, in its column order: every target critic,
    /// or under TADD the first two and then each later critic's history, oldest first.
    pub(crate) fn target_networks(&self) -> Vec<&Mlp> {
        if self.history.is_empty() {
            self.critic_targets.iter().collect()
        } else {
            self.critic_targets[..2]
                .iter()
                .chain(self.history.iter().flatten())
                .collect()
        }
    }

    /// The `[n, rule width]` row-major target values at `(s', a')`: the target networks
    /// as one ensemble, whose outputs lie side by side, so row `i` is
    /// `Q'_1..Q'_W(s'_i, a'_i)`.
    pub(crate) fn target_values(&self, sa_next: &Mat, n: usize) -> Vec<f32> {
        let nets = self.target_networks();
        debug_assert_eq!(nets.len(), self.rule.n_values());
        let q = ensemble_forward(&nets, sa_next.clone()).as_vec();
        debug_assert_eq!(q.len(), n * nets.len());
        q
    }

    /// One iteration of Algorithm 1's inner loop on `batch` (steps 7-13): the soft TD
    /// targets `y = c r + gamma (1 - d) (rule(Q'_1..Q'_M)(s', a') - alpha log pi(a~|s'))`
    /// (Eq. 11 with the rule of Sec. 6), one Adam step per critic on
    /// `mean (Q_i(s, a) - y)^2`, and every D-th update the actor, alpha and Polyak.
    ///
    /// ```
    /// use opac::agents::replay::ReplayBuffer;
    /// use opac::agents::{Algo, Engine, Spec};
    /// use rand::SeedableRng;
    ///
    /// // OPAC's preset, small: 2 x 32 units, batches of 8, on a 3-D observation and a
    /// // 1-D action in [-2, 2].
    /// let mut spec = Spec::preset(Algo::Opac);
    /// spec.hidden = vec![32, 32];
    /// spec.batch_size = 8;
    /// let mut engine = Engine::new(spec, 3, &[-2.0], &[2.0], 0)?;
    ///
    /// let mut replay = ReplayBuffer::new(64, 3, 1, None);
    /// for i in 0..64 {
    ///     let s = [i as f64 / 64.0, 0.5, -0.5];
    ///     let terminated = i % 16 == 15;
    ///     replay.push(&s, &[1.0], 1.0, &s, terminated, false, None);
    /// }
    /// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    /// let m = engine.update(&replay.sample(8, &mut rng))?;
    /// assert!(m.critic_loss.is_finite() && m.critic_loss > 0.0);
    /// // D = 2: the actor waits for the second update.
    /// assert!(m.actor_loss.is_none());
    /// let m = engine.update(&replay.sample(8, &mut rng))?;
    /// assert!(m.actor_loss.is_some());
    /// assert_eq!(engine.updates(), 2);
    /// # Ok::<(), opac::agents::EngineError>(())
    /// ```
    pub fn update(&mut self, batch: &Batch) -> Result<Metrics, EngineError> {
        self.update_timed(batch, &mut PhaseTimes::default())
    }

    /// [`Engine::update`], adding the wall time of each phase to `times` (for
    /// `opac bench`; the computation is the same).
    pub fn update_timed(
        &mut self,
        batch: &Batch,
        times: &mut PhaseTimes,
    ) -> Result<Metrics, EngineError> {
        on_pool(|| self.update_here(batch, times))
    }

    /// [`Engine::update_timed`] on this thread.
    fn update_here(
        &mut self,
        batch: &Batch,
        times: &mut PhaseTimes,
    ) -> Result<Metrics, EngineError> {
        let n = batch.len;
        let (od, ad) = (self.obs_dim, self.act_dim);
        if batch.obs.len() != n * od || batch.act.len() != n * ad || batch.reward.len() != n {
            return Err(EngineError::Shape(format!(
                "batch of {n}: {} obs, {} act, {} rewards",
                batch.obs.len(),
                batch.act.len(),
                batch.reward.len()
            )));
        }
        self.updates += 1;
        let update = self.updates;

        // 1. The target, tape-free.
        let clock = Instant::now();
        let y = self.td_targets(batch)?;
        times.target += clock.elapsed();

        // 2. Every critic: one step on mean (Q_i(s, a) - y)^2.
        let clock = Instant::now();
        let (critic_loss, mean_q) = self.critic_step(batch, y)?;
        times.critic += clock.elapsed();
        let mut metrics = Metrics {
            critic_loss,
            actor_loss: None,
            alpha: self.alpha(),
            mean_q,
            entropy: None,
        };

        // 3. Every D-th update: actor, alpha, targets.
        let delay = self.spec.policy_delay as u64;
        let due = match self.deviation {
            Some(Deviation::ActorEarly) => (update + 1).is_multiple_of(delay),
            Some(Deviation::ActorLate) => update > 1 && (update - 1).is_multiple_of(delay),
            _ => update.is_multiple_of(delay),
        };
        if due {
            if self.deviation == Some(Deviation::PolyakBeforeActor) {
                self.polyak_targets(self.spec.tau as f32);
            }
            let clock = Instant::now();
            let (actor_loss, log_pi_values) = self.actor_step(batch)?;
            times.actor += clock.elapsed();
            metrics.actor_loss = Some(actor_loss);

            // Timed only where there is a temperature: a deterministic actor's alpha
            // part stays 0, not the clock's own overhead.
            if let Some(lp) = log_pi_values {
                let clock = Instant::now();
                metrics.entropy = Some(self.alpha_step(&lp));
                times.alpha += clock.elapsed();
            }

            let clock = Instant::now();
            if self.deviation != Some(Deviation::PolyakBeforeActor) {
                self.polyak_targets(self.spec.tau as f32);
            }
            times.polyak += clock.elapsed();
            metrics.alpha = self.alpha();
        }
        Ok(metrics)
    }

    fn diverged(&self, what: &'static str) -> EngineError {
        EngineError::Diverged {
            what,
            update: self.updates,
        }
    }

    /// Phase 1: `y = r + gamma (1 - terminated) (rule(Q'_1..Q'_M)(s', a') - alpha log pi)`.
    fn td_targets(&mut self, batch: &Batch) -> Result<Vec<f32>, EngineError> {
        let n = batch.len;
        let (od, ad) = (self.obs_dim, self.act_dim);
        let next_obs = mat(&self.dev, batch.next_obs.clone(), n, od);
        let (a_next, log_pi_next) = self.next_actions(&next_obs, n)?;
        let sa_next = mat(
            &self.dev,
            concat_rows(&batch.next_obs, od, &a_next, ad),
            n,
            od + ad,
        );
        let q_next = self.target_values(&sa_next, n);
        let reward: Vec<f32> = batch
            .reward
            .iter()
            .map(|r| r * self.spec.reward_scale as f32)
            .collect();
        let y = soft_td_targets(
            &reward,
            &batch.terminated,
            self.spec.gamma as f32,
            &q_next,
            &self.rule,
            self.alpha(),
            log_pi_next.as_deref(),
        )?;
        if !y.iter().all(|v| v.is_finite()) {
            return Err(self.diverged("target"));
        }
        Ok(y)
    }

    /// Phase 2: one Adam step of every critic on `mean((Q_i(s, a) - y)^2)`; returns the
    /// mean loss over critics and the batch mean of `Q_1(s, a)` before the step.
    fn critic_step(&mut self, batch: &Batch, y: Vec<f32>) -> Result<(f32, f32), EngineError> {
        let n = batch.len;
        let (od, ad) = (self.obs_dim, self.act_dim);
        let sa = mat(
            &self.dev,
            concat_rows(&batch.obs, od, &batch.act, ad),
            n,
            od + ad,
        );
        let y_t = mat(&self.dev, y, n, 1);
        // Q_1..Q_M(s, a) side by side (n x M), the critics as one ensemble.
        let nets: Vec<&Mlp> = self.critics.iter().collect();
        let q = ensemble_forward_traced(&nets, sa.retaped());
        let m = self.critics.len();
        let q_1: Vec<f32> = q.as_vec().iter().step_by(m).copied().collect();
        let mean_q = q_1.iter().sum::<f32>() / n as f32;
        // One loss per critic, mean (Q_i(s, a) - y)^2, and one backward through their
        // sum: critic i's parameters get the gradient of its own loss alone.
        let mut critic_loss = 0.0;
        let mut total: Option<Scalar<OwnedTape<f32, Cpu>>> = None;
        let mut q = Some(q);
        for i in 0..m {
            // The last column takes q itself, whose tape holds the ensemble's graph.
            let q_all = if i + 1 < m {
                q.as_ref().expect("taken last").retaped()
            } else {
                q.take().expect("taken last")
            };
            let q_i = q_all.slice((.., i..i + 1));
            let loss = (q_i - y_t.clone()).square().mean();
            let lv: f32 = loss.array();
            if !lv.is_finite() {
                return Err(self.diverged("critic loss"));
            }
            critic_loss += lv / m as f32;
            let loss = match self.spec.critic_loss {
                CriticLoss::Squared => loss,
                CriticLoss::HalfSquared => loss * 0.5,
            };
            total = Some(match total {
                None => loss,
                Some(t) => t + loss,
            });
        }
        let mut grads = total.expect("at least one critic").backward();
        for (critic, opt) in self.critics.iter_mut().zip(&mut self.critic_opts) {
            let bc = opt.begin_step();
            critic
                .step_params(&mut grads, |j, p, g| opt.step_slice(j, bc, p, g))
                .expect("CPU allocation");
        }
        if !mean_q.is_finite() {
            return Err(self.diverged("Q-value"));
        }
        Ok((critic_loss, mean_q))
    }

    /// Phase 3: one Adam step of the actor on [`Engine::actor_loss`]; returns the loss
    /// and, for soft targets, the fresh samples' `log pi`.
    fn actor_step(&mut self, batch: &Batch) -> Result<(f32, Option<Vec<f32>>), EngineError> {
        let n = batch.len;
        let ad = self.act_dim;
        let kappa = if self.gaussian() {
            let draws = self.standard_normal(NoiseSite::ActorSample, n * ad)?;
            Some(mat(&self.dev, draws, n, ad))
        } else {
            None
        };
        let (loss, log_pi_values) = self.actor_loss::<Train>(&batch.obs, n, kappa.as_ref());
        let lv: f32 = loss.array();
        if !lv.is_finite() {
            return Err(self.diverged("actor loss"));
        }
        let mut grads = loss.backward();
        let opt = &mut self.actor_opt;
        let bc = opt.begin_step();
        // Adam's state is one list over the actor's networks in turn.
        let mut first = 0;
        for net in self.actor.nets_mut() {
            net.step_params(&mut grads, |j, p, g| opt.step_slice(first + j, bc, p, g))
                .expect("CPU allocation");
            first += net.param_count();
        }
        Ok((lv, log_pi_values))
    }

    /// Phase 4: when alpha is tuned, one Adam step on `J(alpha)`; returns the entropy
    /// estimate `-mean log pi`.
    fn alpha_step(&mut self, log_pi: &[f32]) -> f32 {
        let mean_lp = log_pi.iter().sum::<f32>() / log_pi.len() as f32;
        if self.spec.auto_alpha {
            // J(alpha) = E[-alpha (log pi + H_0)], optimised in log alpha:
            // dJ/d log alpha = -alpha (mean log pi + H_0); with log alpha in place of
            // alpha in J, -(mean log pi + H_0).
            let mut g = match self.spec.alpha_loss {
                AlphaLoss::Alpha => -self.alpha() * (mean_lp + self.target_entropy),
                AlphaLoss::LogAlpha => -(mean_lp + self.target_entropy),
            };
            if self.deviation == Some(Deviation::AlphaNotDetached) {
                g += self.alpha() * mean_lp;
            }
            let mut la = [self.log_alpha];
            self.alpha_opt.step_slices(&mut [&mut la], &[&[g]]);
            self.log_alpha = la[0];
        }
        -mean_lp
    }

    /// The actor's loss on `obs` (`n` rows) with the standard normal draws `kappa` of a
    /// Gaussian actor: `mean(alpha log pi(a|s) - Q(s, a))` with `a` re-parameterised
    /// (Eq. 5), or `-mean Q(s, mu(s))` for the deterministic actor; `Q` is `Q_1` or
    /// `min_i Q_i` per the spec. Also returns the log-probabilities (detached).
    /// `Train` traces the actor's parameters (gradients flow through the frozen critics
    /// to the action, not into the critics); `Frozen` computes the value only.
    pub fn actor_loss<M: Mode>(
        &self,
        obs: &[f32],
        n: usize,
        kappa: Option<&Mat>,
    ) -> (Scalar<M::T>, Option<Vec<f32>>) {
        let obs = mat(&self.dev, obs.to_vec(), n, self.obs_dim);
        let alpha = self.alpha();
        let (actions, log_pi) = match kappa {
            Some(kappa) if self.gaussian() => {
                let (a, lp) = self.actor.sample::<M>(obs.clone(), kappa, &self.bounds);
                (a, Some(lp))
            }
            _ => (
                self.actor.deterministic::<M>(obs.clone(), &self.bounds),
                None,
            ),
        };
        let sa_pi = (obs.retaped::<M::T>(), actions).concat_along(Axis::<1>);
        let critics = match self.deviation {
            Some(Deviation::ActorOnTargetCritics) => &self.critic_targets,
            _ => &self.critics,
        };
        let q_pi = match self.spec.actor_q {
            ActorQ::First => critics[0].forward(sa_pi),
            ActorQ::Min => {
                // Copies without the actor's tape first; the last forward takes sa_pi
                // itself, whose tape holds the actor's graph.
                let others: Vec<_> = critics[1..]
                    .iter()
                    .map(|c| c.forward(sa_pi.retaped::<M::T>()))
                    .collect();
                let mut q = critics[0].forward(sa_pi);
                for qc in others {
                    q = q.minimum(qc);
                }
                q
            }
        };
        let q_pi = q_pi.reshape_like(&(n,));
        match log_pi {
            Some(lp) if self.soft() => {
                let values = lp.as_vec();
                ((lp * alpha - q_pi).mean(), Some(values))
            }
            _ => (q_pi.negate().mean(), None),
        }
    }

    /// `theta' <- tau theta + (1 - tau) theta'` for every target network, then (TADD)
    /// the newest target of each critic past the second joins its history.
    pub fn polyak_targets(&mut self, tau: f32) {
        for (t, o) in self.critic_targets.iter_mut().zip(&self.critics) {
            t.polyak_from(o, tau);
        }
        if let Some(t) = &mut self.actor_target {
            for (t, o) in t.nets_mut().into_iter().zip(self.actor.nets()) {
                t.polyak_from(o, tau);
            }
        }
        for (hist, t) in self
            .history
            .iter_mut()
            .zip(self.critic_targets.iter().skip(2))
        {
            // The oldest snapshot's tensors take the newest values (same values as a
            // fresh copy, without allocating).
            let mut oldest = hist.pop_front().expect("K >= 1 snapshots");
            oldest.copy_values_from(t);
            hist.push_back(oldest);
        }
    }

    /// Whether every parameter of every network is finite.
    pub fn params_finite(&self) -> bool {
        self.named_params().iter().all(|(_, p)| all_finite(&[p]))
    }

    /// Every network parameter, named, in a fixed order.
    pub fn named_params(&self) -> Vec<(String, Mat)> {
        let mut out: Vec<(String, Mat)> = Vec::new();
        out.extend(
            self.actor
                .param_names("actor")
                .into_iter()
                .zip(self.actor.params()),
        );
        if let Some(t) = &self.actor_target {
            out.extend(t.param_names("actor_target").into_iter().zip(t.params()));
        }
        for (i, c) in self.critics.iter().enumerate() {
            out.extend(
                c.param_names(&format!("critic{i}"))
                    .into_iter()
                    .zip(c.params()),
            );
        }
        for (i, c) in self.critic_targets.iter().enumerate() {
            out.extend(
                c.param_names(&format!("critic_target{i}"))
                    .into_iter()
                    .zip(c.params()),
            );
        }
        for (j, hist) in self.history.iter().enumerate() {
            for (k, c) in hist.iter().enumerate() {
                let prefix = format!("tadd_history{}.{k}", j + 2);
                out.extend(c.param_names(&prefix).into_iter().zip(c.params()));
            }
        }
        out
    }

    /// Mutable access to the same parameters, same order.
    pub fn named_params_mut(&mut self) -> Vec<(String, &mut Mat)> {
        let mut out: Vec<(String, &mut Mat)> = Vec::new();
        let names = self.actor.param_names("actor");
        out.extend(names.into_iter().zip(self.actor.params_mut()));
        if let Some(t) = &mut self.actor_target {
            let names = t.param_names("actor_target");
            out.extend(names.into_iter().zip(t.params_mut()));
        }
        for (i, c) in self.critics.iter_mut().enumerate() {
            let names = c.param_names(&format!("critic{i}"));
            out.extend(names.into_iter().zip(c.params_mut()));
        }
        for (i, c) in self.critic_targets.iter_mut().enumerate() {
            let names = c.param_names(&format!("critic_target{i}"));
            out.extend(names.into_iter().zip(c.params_mut()));
        }
        for (j, hist) in self.history.iter_mut().enumerate() {
            for (k, c) in hist.iter_mut().enumerate() {
                let names = c.param_names(&format!("tadd_history{}.{k}", j + 2));
                out.extend(names.into_iter().zip(c.params_mut()));
            }
        }
        out
    }

    /// The optimisers, named: the actor's, each critic's, alpha's.
    pub fn named_optimisers(&self) -> Vec<(String, &Adam)> {
        let mut out = vec![("opt.actor".to_string(), &self.actor_opt)];
        for (i, o) in self.critic_opts.iter().enumerate() {
            out.push((format!("opt.critic{i}"), o));
        }
        out.push(("opt.alpha".to_string(), &self.alpha_opt));
        out
    }

    /// The optimisers, named as [`Engine::named_optimisers`], for restoring them.
    pub fn named_optimisers_mut(&mut self) -> Vec<(String, &mut Adam)> {
        let mut out = vec![("opt.actor".to_string(), &mut self.actor_opt)];
        for (i, o) in self.critic_opts.iter_mut().enumerate() {
            out.push((format!("opt.critic{i}"), o));
        }
        out.push(("opt.alpha".to_string(), &mut self.alpha_opt));
        out
    }
}
