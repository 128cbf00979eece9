//! Independent checks of the engine's choices, compiled for tests only.
//!
//! [`super::reference`] re-computes an update to check the optimised step, and shares
//! the engine's targets, noise and choice of critic. This module re-derives each of those
//! from the paper instead, in f64, with its own forward passes through copies of the
//! networks' parameters, and no call to the engine's loss, target or rule code:
//!
//! - the actor's loss (Eq. 5 and Algorithm 1, read as errata E14 says): OPAC
//!   `mean(alpha log pi(a|s) - Q_1(s, a))`, SAC `mean(alpha log pi(a|s) - min_i Q_i(s, a))`,
//!   TD3 `-mean Q_1(s, mu(s))`, with `a` the re-parameterised sample (Eq. 4); its value,
//!   its gradient (central differences of the hand loss, every actor parameter, log-std
//!   head included) and the actor's first Adam step;
//! - the TD target (Eq. 11 with errata E8 and E16): `y = c r + gamma (1 - d) (rule(Q'(s',
//!   a')) - alpha log pi(a~|s'))`, through the target actor (OPAC, TD3, TADD) or the online
//!   one (SAC) and the target critics;
//! - `add_noise` (Algorithm 1's exploration noise and TD3's target smoothing, Table 4):
//!   mean, spread, clip and box over many draws, and the spec's values reaching it.

use super::*;
use crate::agents::measure::bench::random_replay;
use crate::agents::replay::ReplayBuffer;
use crate::config::spec::Algo;
use statrs::distribution::{Continuous, ContinuousCDF, Normal};

/// A copy of an [`Mlp`]'s parameters in f64, with its own forward pass.
#[derive(Debug, Clone)]
struct Net64 {
    /// `(W, b, in, out)` per layer, `W` row-major `in x out`.
    layers: Vec<(Vec<f64>, Vec<f64>, usize, usize)>,
    relu_last: bool,
}

impl Net64 {
    fn of(m: &Mlp) -> Net64 {
        let f64s = |t: &Mat| t.as_vec().into_iter().map(f64::from).collect::<Vec<_>>();
        Net64 {
            layers: m
                .layers()
                .iter()
                .map(|(w, b)| (f64s(w), f64s(b), w.shape().0, w.shape().1))
                .collect(),
            relu_last: m.relu_last,
        }
    }

    /// `x W_0 + b_0`, ReLU, ..., `W_L + b_L` (ReLU after the last too when `relu_last`),
    /// on one row.
    fn forward(&self, x: &[f64]) -> Vec<f64> {
        let mut h = x.to_vec();
        for (l, (w, b, i, o)) in self.layers.iter().enumerate() {
            assert_eq!(h.len(), *i);
            let mut y = b.clone();
            for (r, hr) in h.iter().enumerate() {
                for (c, yc) in y.iter_mut().enumerate() {
                    *yc += hr * w[r * o + c];
                }
            }
            if l + 1 < self.layers.len() || self.relu_last {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            h = y;
        }
        h
    }

    fn params_mut(&mut self) -> Vec<&mut Vec<f64>> {
        self.layers
            .iter_mut()
            .flat_map(|(w, b, _, _)| [w, b])
            .collect()
    }
}

/// `ln cosh u = |u| + ln(1 + e^{-2|u|}) - ln 2`, without overflow.
fn ln_cosh(u: f64) -> f64 {
    u.abs() + (-2.0 * u.abs()).exp().ln_1p() - std::f64::consts::LN_2
}

/// The action box in f64: `(low, high)`, half-range `(high - low) / 2` and centre.
#[derive(Debug, Clone)]
struct Box64 {
    low: Vec<f64>,
    high: Vec<f64>,
}

impl Box64 {
    fn scale(&self, j: usize) -> f64 {
        (self.high[j] - self.low[j]) / 2.0
    }
    fn centre(&self, j: usize) -> f64 {
        (self.high[j] + self.low[j]) / 2.0
    }
}

/// A copy of an [`Actor`] in f64.
#[derive(Debug, Clone)]
struct Actor64 {
    trunk: Net64,
    mean: Net64,
    log_std: Option<Net64>,
    log_std_min: f64,
    log_std_max: f64,
}

impl Actor64 {
    fn of(a: &Actor) -> Actor64 {
        Actor64 {
            trunk: Net64::of(&a.trunk),
            mean: Net64::of(&a.mean),
            log_std: a.log_std.as_ref().map(Net64::of),
            log_std_min: a.log_std_min as f64,
            log_std_max: a.log_std_max as f64,
        }
    }

    /// The parameters, in the order of [`Actor::params`].
    fn params_mut(&mut self) -> Vec<&mut Vec<f64>> {
        let mut p = self.trunk.params_mut();
        p.extend(self.mean.params_mut());
        if let Some(l) = &mut self.log_std {
            p.extend(l.params_mut());
        }
        p
    }

    /// The action at `s` and, for a Gaussian actor given standard normal draws `kappa`,
    /// its log-probability (Haarnoja et al. 2018, App. C; paper Eq. 4):
    /// `log_std = min + (max - min) (tanh(raw) + 1) / 2`, `u = mu + exp(log_std) kappa`,
    /// `a = centre + scale tanh(u)`, `log pi = sum_j [log N(u_j; mu_j, sigma_j) -
    /// log scale_j - log(1 - tanh(u_j)^2)]` with `log(1 - tanh^2 u) = -2 ln cosh u`.
    /// Without `kappa`: `a = centre + scale tanh(mu)`.
    fn act(&self, s: &[f64], kappa: Option<&[f64]>, b: &Box64) -> (Vec<f64>, Option<f64>) {
        let h = self.trunk.forward(s);
        let mu = self.mean.forward(&h);
        let Some(kappa) = kappa else {
            let a = (0..mu.len())
                .map(|j| b.centre(j) + b.scale(j) * mu[j].tanh())
                .collect();
            return (a, None);
        };
        let raw = self.log_std.as_ref().expect("Gaussian").forward(&h);
        let (mut a, mut log_pi) = (Vec::with_capacity(mu.len()), 0.0);
        for j in 0..mu.len() {
            let ls = self.log_std_min
                + (self.log_std_max - self.log_std_min) * (raw[j].tanh() + 1.0) / 2.0;
            let u = mu[j] + ls.exp() * kappa[j];
            a.push(b.centre(j) + b.scale(j) * u.tanh());
            let log_normal =
                -0.5 * kappa[j] * kappa[j] - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
            log_pi += log_normal - b.scale(j).ln() + 2.0 * ln_cosh(u);
        }
        (a, Some(log_pi))
    }
}

/// The critic value the actor climbs, by algorithm (not by the spec's field).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Objective {
    /// OPAC: `mean(alpha log pi - Q_1)` (Algorithm 1: "through critic 1"; Sec. 5).
    SoftFirst,
    /// SAC: `mean(alpha log pi - min(Q_1, Q_2))` (Haarnoja et al. 2018).
    SoftMin,
    /// TD3: `-mean Q_1(s, mu(s))` (Fujimoto et al. 2018).
    First,
}

fn objective(algo: Algo) -> Objective {
    match algo {
        Algo::Opac => Objective::SoftFirst,
        Algo::Sac => Objective::SoftMin,
        Algo::Td3 | Algo::Tadd => Objective::First,
    }
}

const OBS_DIM: usize = 5;
/// Three action entries of different half-ranges (1, 0.4, 1) and centres (0, 0, 1).
const LOW: [f64; 3] = [-1.0, -0.4, 0.0];
const HIGH: [f64; 3] = [1.0, 0.4, 2.0];
const ACT_DIM: usize = 3;
const BATCH: usize = 32;

fn box64() -> Box64 {
    Box64 {
        low: LOW.to_vec(),
        high: HIGH.to_vec(),
    }
}

fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// The hand loss of `objective` on a batch, from separate passes through the actor and
/// the critics.
fn hand_actor_loss(
    actor: &Actor64,
    critics: &[Net64],
    alpha: f64,
    obs: &[f64],
    kappa: Option<&[f64]>,
    objective: Objective,
) -> f64 {
    let n = obs.len() / OBS_DIM;
    let b = box64();
    let mut total = 0.0;
    for i in 0..n {
        let s = &obs[i * OBS_DIM..(i + 1) * OBS_DIM];
        let k = kappa.map(|k| &k[i * ACT_DIM..(i + 1) * ACT_DIM]);
        let (a, log_pi) = actor.act(s, k, &b);
        let sa: Vec<f64> = s.iter().chain(&a).copied().collect();
        let q = |c: usize| critics[c].forward(&sa)[0];
        total += match objective {
            Objective::SoftFirst => alpha * log_pi.expect("Gaussian") - q(0),
            Objective::SoftMin => alpha * log_pi.expect("Gaussian") - q(0).min(q(1)),
            Objective::First => -q(0),
        };
    }
    total / n as f64
}

/// An engine of `algo`'s preset, small (2 x 16 units, batches of 32), with alpha 0.5 so
/// that the entropy term's weight is not 1, after six updates so that its critics are
/// not at their initialisation; and a batch to check on.
fn trained(algo: Algo, seed: u64) -> (Engine, Batch) {
    let mut spec = Spec::preset(algo);
    spec.hidden = vec![16, 16];
    spec.batch_size = BATCH;
    spec.init_alpha = 0.5;
    let mut e = Engine::new(spec, OBS_DIM, &LOW, &HIGH, seed).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
    let replay = random_replay(500, OBS_DIM, &LOW, &HIGH, &mut rng);
    for _ in 0..6 {
        e.update(&replay.sample(BATCH, &mut rng)).unwrap();
    }
    let batch = replay.sample(BATCH, &mut rng);
    (e, batch)
}

/// Central differences `(L(theta + h) - L(theta - h)) / 2h` of the hand loss for every
/// entry of every actor parameter, in f64.
fn hand_gradient(
    e: &Engine,
    obs: &[f64],
    kappa: Option<&[f64]>,
    objective: Objective,
) -> Vec<Vec<f64>> {
    let critics: Vec<Net64> = e.critics.iter().map(Net64::of).collect();
    let alpha = e.alpha() as f64;
    let mut actor = Actor64::of(&e.actor);
    let sizes: Vec<usize> = actor.params_mut().iter().map(|p| p.len()).collect();
    let mut grads = Vec::with_capacity(sizes.len());
    for (k, len) in sizes.into_iter().enumerate() {
        let mut g = vec![0.0; len];
        for (j, gj) in g.iter_mut().enumerate() {
            let mut at = |delta: f64| {
                actor.params_mut()[k][j] += delta;
                let l = hand_actor_loss(&actor, &critics, alpha, obs, kappa, objective);
                actor.params_mut()[k][j] -= delta;
                l
            };
            *gj = (at(FD_STEP) - at(-FD_STEP)) / (2.0 * FD_STEP);
        }
        grads.push(g);
    }
    grads
}

/// The finite-difference step, in f64. The hand loss is smooth between ReLU kinks; its
/// truncation error is `O(h^2)`, its rounding error about `1e-16 |L| / h`, both far
/// below the f32 tape's rounding at `h = 1e-6`, and a step that small crosses a kink
/// (a pre-activation within `1e-6 |x|` of 0) rarely.
const FD_STEP: f64 = 1e-6;

/// The f32 tape gradient against the f64 hand gradient: every entry within
/// `GRAD_TOL * max(|g|, scale)`, where `scale` is the largest hand-gradient entry of
/// the same tensor (tensors' gradients differ in size by orders of magnitude, and entries
/// near 0 carry the f32 rounding of the whole tensor). Measured: at most 1.8e-7 (OPAC and
/// SAC; TD3 1.3e-7); dropping `alpha log pi` or climbing another critic changes entries
/// by order 1.
const GRAD_TOL: f64 = 1e-5;

/// The loss's value (and each log-probability), f32 engine against f64 hand: within
/// `LOSS_TOL (1 + |L|)`. Measured: at most 9.4e-8 (OPAC's loss).
const LOSS_TOL: f64 = 1e-6;

fn kappa_for(e: &Engine, rng: &mut ChaCha8Rng, n: usize) -> Option<Vec<f32>> {
    e.gaussian().then(|| randn(rng, n * e.act_dim))
}

/// Eq. 5's loss, OPAC `mean(alpha log pi - Q_1)`, SAC `mean(alpha log pi - min Q)`, TD3
/// `-mean Q_1(s, mu(s))`, computed by hand from separate passes through the actor and
/// the critics: [`Engine::actor_loss`]'s value matches it, and its tape gradient matches
/// the hand loss's central differences on every entry of every actor parameter (470
/// scalars for the Gaussian actors, log-std head included; 419 for TD3's).
#[test]
fn actor_loss_and_its_gradient_are_the_papers_computed_by_hand() {
    use crate::agents::nets::policy::{Frozen, Train};
    for algo in [Algo::Opac, Algo::Sac, Algo::Td3] {
        let (e, batch) = trained(algo, 31);
        let obs = to64(&batch.obs);
        let kappa_v = kappa_for(&e, &mut ChaCha8Rng::seed_from_u64(32), BATCH);
        let kappa64 = kappa_v.as_deref().map(to64);
        let kappa = kappa_v.map(|k| mat(&e.dev, k, BATCH, ACT_DIM));
        let critics: Vec<Net64> = e.critics.iter().map(Net64::of).collect();
        let hand = hand_actor_loss(
            &Actor64::of(&e.actor),
            &critics,
            e.alpha() as f64,
            &obs,
            kappa64.as_deref(),
            objective(algo),
        );
        let value = e.actor_loss::<Frozen>(&batch.obs, BATCH, kappa.as_ref()).0;
        let value = value.array() as f64;
        assert!(
            (value - hand).abs() <= LOSS_TOL * (1.0 + hand.abs()),
            "{algo}: engine's actor loss {value}, by hand {hand}"
        );

        let (loss, _) = e.actor_loss::<Train>(&batch.obs, BATCH, kappa.as_ref());
        // A parameter the loss does not reach has no gradient on the tape: 0, as the
        // update's own read (`get_or_alloc_mut`) gives it.
        let mut grads = loss.backward();
        let tape: Vec<Vec<f32>> = e
            .actor
            .params()
            .iter()
            .map(|p| grads.get_or_alloc_mut(p).expect("CPU allocation").to_vec())
            .collect();
        let fd = hand_gradient(&e, &obs, kappa64.as_deref(), objective(algo));
        let names = e.actor.param_names("actor");
        assert_eq!(names.len(), if e.gaussian() { 8 } else { 6 });
        let mut worst = 0.0f64;
        let mut scalars = 0;
        for ((name, t), f) in names.iter().zip(&tape).zip(&fd) {
            let scale = f.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(scale > 0.0, "{algo} {name}: no gradient at all");
            for (j, (tj, fj)) in t.iter().zip(f).enumerate() {
                let err = (*tj as f64 - fj).abs() / fj.abs().max(scale);
                worst = worst.max(err);
                scalars += 1;
                assert!(
                    err <= GRAD_TOL,
                    "{algo} {name}[{j}]: tape {tj}, hand finite difference {fj} \
                     (relative error {err:.2e})"
                );
            }
        }
        eprintln!("{algo}: {scalars} scalars, worst relative error {worst:.2e}");
    }
}

/// One update of the actor ([`Engine::actor_step`], the update's phase 3) with a fresh
/// Adam: its reported loss is the hand loss at the standard normal draws it takes (the
/// next `n |A|` of the engine's generator), its log-probabilities are the hand ones,
/// every actor parameter whose hand gradient `g` is clearly non-zero moves by Adam's
/// first step `-lr g / (|g| + eps)` (about `-lr sign(g)`) to 1% of lr (measured: at most
/// 7e-4 lr, the f32 rounding of the parameters), entries without a gradient (dead
/// ReLU units) stay put, and no critic moves.
#[test]
fn the_actor_update_is_adams_first_step_down_the_hand_computed_loss() {
    for algo in [Algo::Opac, Algo::Sac, Algo::Td3] {
        let (mut e, batch) = trained(algo, 41);
        let lr = e.spec.lr;
        e.actor_opt = Adam::for_params(lr, &e.actor.params());
        let obs = to64(&batch.obs);
        let kappa64 = kappa_for(&e, &mut e.rng.clone(), BATCH).map(|k| to64(&k));
        let actor64 = Actor64::of(&e.actor);
        let critics: Vec<Net64> = e.critics.iter().map(Net64::of).collect();
        let alpha = e.alpha() as f64;
        let hand = hand_actor_loss(
            &actor64,
            &critics,
            alpha,
            &obs,
            kappa64.as_deref(),
            objective(algo),
        );
        let fd = hand_gradient(&e, &obs, kappa64.as_deref(), objective(algo));
        let before: Vec<Vec<f32>> = e.actor.params().iter().map(|p| p.as_vec()).collect();
        let critics_before: Vec<Vec<f32>> = e
            .critics
            .iter()
            .flat_map(|c| c.params().into_iter().map(|p| p.as_vec()))
            .collect();

        let (reported, log_pi) = e.actor_step(&batch).unwrap();

        assert!(
            (reported as f64 - hand).abs() <= LOSS_TOL * (1.0 + hand.abs()),
            "{algo}: the update's actor loss {reported}, by hand {hand}"
        );
        match (&kappa64, log_pi) {
            (Some(k), Some(lp)) => {
                for (i, got) in lp.iter().enumerate() {
                    let s = &obs[i * OBS_DIM..(i + 1) * OBS_DIM];
                    let ki = &k[i * ACT_DIM..(i + 1) * ACT_DIM];
                    let want = actor64.act(s, Some(ki), &box64()).1.unwrap();
                    assert!(
                        (*got as f64 - want).abs() <= LOSS_TOL * (1.0 + want.abs()),
                        "{algo} row {i}: log pi {got}, by hand {want}"
                    );
                }
            }
            (None, None) => {}
            (k, lp) => panic!("{algo}: draws {:?} but log pi {lp:?}", k.is_some()),
        }
        let after: Vec<Vec<f32>> = e.actor.params().iter().map(|p| p.as_vec()).collect();
        let mut worst_step = 0.0f64;
        let names = e.actor.param_names("actor");
        let (mut moved, mut scalars) = (0, 0);
        for (((name, b), a), g) in names.iter().zip(&before).zip(&after).zip(&fd) {
            let scale = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (j, ((bj, aj), gj)) in b.iter().zip(a).zip(g).enumerate() {
                scalars += 1;
                // A dead unit's entries have no gradient, and Adam leaves them.
                if *gj == 0.0 {
                    assert_eq!(aj, bj, "{algo} {name}[{j}]: moved without a gradient");
                    continue;
                }
                // Entries whose hand gradient is within 10 GRAD_TOL of the tensor's
                // largest of 0 may carry the tape's rounding in their sign.
                if gj.abs() <= 10.0 * GRAD_TOL * scale {
                    continue;
                }
                let step = *aj as f64 - *bj as f64;
                let want = -lr * gj / (gj.abs() + e.actor_opt.eps);
                moved += 1;
                worst_step = worst_step.max((step - want).abs() / lr);
                assert!(
                    (step - want).abs() <= 1e-3 * lr,
                    "{algo} {name}[{j}]: moved {step:.3e}, Adam's first step down the \
                     hand gradient {gj:.3e} is {want:.3e}"
                );
            }
        }
        let zero = fd.iter().flatten().filter(|g| **g == 0.0).count();
        eprintln!(
            "{algo}: {moved} entries checked, {zero} with a zero hand gradient, \
             worst step error {worst_step:.2e} lr"
        );
        assert!(
            2 * moved > scalars,
            "{algo}: only {moved} of {scalars} entries checked"
        );
        let critics_after: Vec<Vec<f32>> = e
            .critics
            .iter()
            .flat_map(|c| c.params().into_iter().map(|p| p.as_vec()))
            .collect();
        assert!(critics_after == critics_before, "{algo}: a critic moved");
    }
}

/// Adds `N(0, sd^2)` to every entry of every parameter of `net` (to make a target network
/// clearly different from its online one).
fn perturb(net: &mut Mlp, sd: f32, rng: &mut ChaCha8Rng) {
    for p in net.params_mut() {
        let v: Vec<f32> = p
            .as_vec()
            .into_iter()
            .map(|x| x + sd * rng.sample::<f32, _>(StandardNormal))
            .collect();
        p.copy_from(&v);
    }
}

/// The TD target by hand, Eq. 11 with errata E8 and E16:
/// `y = c r + gamma (1 - d) (rule(Q'_1..Q'_M)(s', a') - alpha log pi(a~|s'))` (the soft
/// term for OPAC and SAC only), `a~` from the target actor (OPAC, TD3, TADD) or the
/// online actor (SAC), `a' = clip(a~ + clip(eta, +-0.5 scale))` to the box with
/// `eta ~ N(0, (0.2 scale)^2)` (Table 4's smoothing; none for SAC), `log pi` at the
/// un-noised `a~` (A.3's closing note), and the rule written out: OPAC the mean of the two
/// smallest of three (Sec. 6, `mst`), SAC and TD3 `min(Q'_1, Q'_2)`, TADD `beta min(Q'_1,
/// Q'_2) + (1 - beta) mean_k Q'_3^(k)` over critic 3's last K target networks (A.5). Every
/// target network is first pushed away from its online one (and TADD's snapshots from
/// each other), so that a target through the wrong network cannot pass. Rewards are
/// scaled by `c = 2`, and every fourth row is terminated. The engine's draws are taken
/// to be, in order, `n |A|` standard normals `kappa` for a Gaussian actor's sample, then
/// `n |A|` for the smoothing noise, row-major; the check runs once without the
/// smoothing noise (so that a wrong order cannot hide a wrong target) and once with it. Tolerance: `1e-5 (1 + |y|)`
/// (f32 against f64; measured at most 3.4e-7 of `1 + |y|`).
#[test]
fn td_targets_are_the_papers_computed_by_hand() {
    const C: f64 = 2.0;
    for (algo, smoothing) in Algo::ALL.into_iter().flat_map(|a| [(a, false), (a, true)]) {
        let mut spec = Spec::preset(algo);
        spec.hidden = vec![16, 16];
        spec.batch_size = BATCH;
        spec.init_alpha = 0.5;
        if !smoothing {
            spec.policy_noise = 0.0;
        }
        spec.reward_scale = C;
        let mut e = Engine::new(spec, OBS_DIM, &LOW, &HIGH, 51).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(52);
        for t in e.critic_targets.iter_mut() {
            perturb(t, 0.05, &mut rng);
        }
        for hist in e.history.iter_mut() {
            for t in hist.iter_mut() {
                perturb(t, 0.05, &mut rng);
            }
        }
        if let Some(t) = &mut e.actor_target {
            perturb(&mut t.trunk, 0.05, &mut rng);
            perturb(&mut t.mean, 0.3, &mut rng);
            if let Some(l) = &mut t.log_std {
                perturb(l, 0.3, &mut rng);
            }
        }
        let mut replay = ReplayBuffer::new(BATCH, OBS_DIM, ACT_DIM, None);
        for i in 0..BATCH {
            let mut row =
                |n: usize| -> Vec<f64> { (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect() };
            let (s, a, s2) = (row(OBS_DIM), row(ACT_DIM), row(OBS_DIM));
            let r = rng.gen_range(-1.0..1.0);
            replay.push(&s, &a, r, &s2, i % 4 == 0, i % 4 == 1, None);
        }
        let batch = replay.sample(BATCH, &mut rng);
        assert!(batch.terminated.contains(&1.0) && batch.terminated.contains(&0.0));

        // The target's draws from the engine's generator: kappa, then the smoothing noise.
        let mut draws = e.rng.clone();
        let kappa = kappa_for(&e, &mut draws, BATCH).map(|k| to64(&k));
        let b = box64();
        let (sd, clip) = (e.spec.policy_noise, e.spec.noise_clip);
        let eta: Vec<f64> = (0..BATCH * ACT_DIM)
            .map(|i| {
                if sd == 0.0 {
                    return 0.0;
                }
                let s = b.scale(i % ACT_DIM);
                let z = draws.sample::<f32, _>(StandardNormal) as f64;
                (z * sd * s).clamp(-clip * s, clip * s)
            })
            .collect();
        assert_eq!(sd > 0.0, smoothing && algo != Algo::Sac);
        let actor = match algo {
            Algo::Sac => Actor64::of(&e.actor),
            _ => Actor64::of(e.actor_target.as_ref().expect("a target actor")),
        };
        let targets: Vec<Net64> = e.critic_targets.iter().map(Net64::of).collect();
        let third: Vec<Net64> = e
            .history
            .first()
            .map(|h| h.iter().map(Net64::of).collect())
            .unwrap_or_default();
        let (gamma, alpha, beta) = (e.spec.gamma, e.alpha() as f64, e.spec.tadd_beta);
        let want: Vec<f64> = (0..BATCH)
            .map(|i| {
                let s2 = to64(&batch.next_obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
                let k = kappa.as_ref().map(|k| &k[i * ACT_DIM..(i + 1) * ACT_DIM]);
                let (a, log_pi) = actor.act(&s2, k, &b);
                let a: Vec<f64> = a
                    .iter()
                    .enumerate()
                    .map(|(j, x)| (x + eta[i * ACT_DIM + j]).clamp(b.low[j], b.high[j]))
                    .collect();
                let sa: Vec<f64> = s2.iter().chain(&a).copied().collect();
                let q: Vec<f64> = targets.iter().map(|t| t.forward(&sa)[0]).collect();
                let v = match algo {
                    Algo::Opac => {
                        let mut q = q.clone();
                        q.sort_by(f64::total_cmp);
                        (q[0] + q[1]) / 2.0
                    }
                    Algo::Sac | Algo::Td3 => q[0].min(q[1]),
                    Algo::Tadd => {
                        let q3: f64 = third.iter().map(|t| t.forward(&sa)[0]).sum::<f64>()
                            / third.len() as f64;
                        beta * q[0].min(q[1]) + (1.0 - beta) * q3
                    }
                };
                let soft = match algo {
                    Algo::Opac | Algo::Sac => alpha * log_pi.expect("Gaussian"),
                    Algo::Td3 | Algo::Tadd => 0.0,
                };
                let d = batch.terminated[i] as f64;
                C * batch.reward[i] as f64 + gamma * (1.0 - d) * (v - soft)
            })
            .collect();
        if algo == Algo::Tadd {
            assert_eq!(third.len(), e.spec.tadd_k);
        }
        let got = e.td_targets(&batch).unwrap();
        let mut worst = 0.0f64;
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            let err = (*g as f64 - w).abs() / (1.0 + w.abs());
            worst = worst.max(err);
            assert!(
                err <= 1e-5,
                "{algo} (smoothing {smoothing}) row {i} (terminated {}): engine's target \
                 {g}, by hand {w}",
                batch.terminated[i]
            );
        }
        eprintln!("{algo} (smoothing {smoothing}): worst target error {worst:.2e}");
    }
}

/// `Var[max(-k, min(k, Z))]` of a standard normal `Z` clamped at `+-k`:
/// `2 Phi(k) - 1 - 2 k phi(k) + 2 k^2 (1 - Phi(k))`.
fn clamped_normal_variance(k: f64) -> f64 {
    let n = Normal::new(0.0, 1.0).unwrap();
    2.0 * n.cdf(k) - 1.0 - 2.0 * k * n.pdf(k) + 2.0 * k * k * (1.0 - n.cdf(k))
}

/// `P(|sd Z| >= c)` for a standard normal `Z`.
fn two_sided_tail(sd: f64, c: f64) -> f64 {
    2.0 * (1.0 - Normal::new(0.0, 1.0).unwrap().cdf(c / sd))
}

/// Sample statistics of the noise in half-range units, `z = (a' - a) / scale`.
struct NoiseStats {
    n: f64,
    mean: f64,
    var: f64,
    /// Standard errors of the mean and of the variance, from the sample's own moments:
    /// `sqrt(var / n)` and `sqrt((m4 - var^2) / n)`.
    se_mean: f64,
    se_var: f64,
    /// Fraction of `|z| >= CLIP - 1e-6`: at the clip (or beyond, unclipped).
    at_clip: f64,
    /// Fraction of `|z| > CLIP + 1e-6`: beyond the clip.
    beyond_clip: f64,
}

/// The clip of the smoothing noise, Table 4 (and the threshold the statistics count at).
const CLIP: f64 = 0.5;

fn noise_stats(z: &[f64]) -> NoiseStats {
    let n = z.len() as f64;
    let mean = z.iter().sum::<f64>() / n;
    let var = z.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    let m4 = z.iter().map(|x| (x - mean).powi(4)).sum::<f64>() / n;
    let frac = |f: &dyn Fn(f64) -> bool| z.iter().filter(|x| f(x.abs())).count() as f64 / n;
    NoiseStats {
        n,
        mean,
        var,
        se_mean: (var / n).sqrt(),
        se_var: ((m4 - var * var) / n).sqrt(),
        at_clip: frac(&|x| x >= CLIP - 1e-6),
        beyond_clip: frac(&|x| x > CLIP + 1e-6),
    }
}

/// Checks noise `z` (half-range units) of std `sd`, clipped at `CLIP` or not, at 5
/// standard errors: the mean 0; the variance `sd^2 Var[clamp(Z, +-CLIP/sd)]` (clipped) or
/// `sd^2`; the fraction at or beyond the clip `P(|sd Z| >= CLIP)` (a clamp, not a
/// re-draw, puts all of that mass at the clip); nothing beyond the clip when clipped.
fn assert_noise(what: &str, z: &[f64], sd: f64, clipped: bool) {
    let s = noise_stats(z);
    let var = if clipped {
        sd * sd * clamped_normal_variance(CLIP / sd)
    } else {
        sd * sd
    };
    let tail = two_sided_tail(sd, CLIP);
    let se_tail = (tail * (1.0 - tail) / s.n).sqrt();
    eprintln!(
        "{what}: mean {:+.2} SE, variance {:+.2} SE, at the clip {:+.2} SE",
        s.mean / s.se_mean,
        (s.var - var) / s.se_var,
        (s.at_clip - tail) / se_tail.max(1.0 / s.n)
    );
    assert!(
        s.mean.abs() <= 5.0 * s.se_mean,
        "{what}: mean {:.3e}, 5 SE = {:.3e}",
        s.mean,
        5.0 * s.se_mean
    );
    assert!(
        (s.var - var).abs() <= 5.0 * s.se_var,
        "{what}: variance {:.5e}, want {var:.5e} (std {:.4} against {:.4}), 5 SE = {:.2e}",
        s.var,
        s.var.sqrt(),
        var.sqrt(),
        5.0 * s.se_var
    );
    assert!(
        (s.at_clip - tail).abs() <= 5.0 * se_tail.max(1.0 / s.n),
        "{what}: {:.5} at or past the clip {CLIP}, want {tail:.5} (5 SE = {:.1e})",
        s.at_clip,
        5.0 * se_tail
    );
    if clipped {
        assert_eq!(s.beyond_clip, 0.0, "{what}: noise past the clip {CLIP}");
    } else {
        assert!(
            (s.beyond_clip - tail).abs() <= 5.0 * se_tail.max(1.0 / s.n),
            "{what}: {:.5} past {CLIP}, want {tail:.5}: unclipped noise was clipped",
            s.beyond_clip
        );
    }
}

/// Draws per action entry in the statistical tests of the noise.
const DRAWS: usize = 200_000;

/// A small TD3 engine whose `add_noise` the noise tests draw from (its networks do not
/// matter: `add_noise` reads only the action box).
fn noise_engine() -> Engine {
    let mut spec = Spec::preset(Algo::Td3);
    spec.hidden = vec![4];
    Engine::new(spec, OBS_DIM, &LOW, &HIGH, 60).unwrap()
}

/// `add_noise` at the centre of the box, where the box cannot bind (the noise is at most
/// the clip, half a half-range, or its tail beyond 5 std has probability < 1e-6): for
/// each of the three entries (half-ranges 1, 0.4, 1), the noise in half-range units has
/// mean 0, the std of `N(0, sd)` clamped at `+-0.5` or unclamped, and its tail mass at
/// the clip (see [`assert_noise`]). Cases: Table 4's smoothing `sd 0.2, clip 0.5`, the
/// same unclipped, and the exploration noise `sd 0.1`, unclipped (Algorithm 1).
///
/// Statistics: `DRAWS = 200,000` draws an entry and case from `ChaCha8Rng` seed 61;
/// each check at 5 standard errors (two-sided, about 6e-7 false alarms a check were
/// the seed free). Power: the variance's SE is about `sqrt(2 / n) = 0.32%` of it, so a
/// 5% error in the std (10.25% in the variance) is 32 SE off and fails; a doubled std
/// fails by hundreds of SE, a removed clip leaves 1.2% of the draws past it.
#[test]
fn add_noise_has_the_stated_mean_spread_and_clip() {
    let e = noise_engine();
    let b = box64();
    let mut rng = ChaCha8Rng::seed_from_u64(61);
    for (sd, clip) in [(0.2, Some(CLIP)), (0.2, None), (0.1, None)] {
        let centre: Vec<f32> = (0..DRAWS * ACT_DIM)
            .map(|i| b.centre(i % ACT_DIM) as f32)
            .collect();
        let mut a = centre.clone();
        e.add_noise(&mut a, sd, clip, &mut rng);
        for j in 0..ACT_DIM {
            let z: Vec<f64> = (0..DRAWS)
                .map(|i| {
                    let k = i * ACT_DIM + j;
                    (a[k] as f64 - centre[k] as f64) / b.scale(j)
                })
                .collect();
            let what = format!("sd {sd}, clip {clip:?}, entry {j}");
            assert_noise(&what, &z, sd, clip.is_some());
        }
    }
    // std 0: nothing is drawn and the actions are only clipped to the box.
    let mut a = vec![3.0, -3.0, 1.5];
    let before = rng.clone();
    e.add_noise(&mut a, 0.0, Some(CLIP), &mut rng);
    assert_eq!(a, vec![1.0, -0.4, 1.5]);
    assert_eq!(rng, before);
}

/// `add_noise` next to the box's faces: actions a tenth of a half-range inside the upper
/// face (first half of the rows) and the lower face (second half), noise `sd 0.2` clipped
/// at 0.5. Every action ends inside the box, and the fraction on the face is
/// `P(0.2 Z >= 0.1) = 1 - Phi(0.5) = 0.3085`, within 5 SE (`DRAWS / 2` rows a face, seed
/// 62; SE 0.15 percentage points).
#[test]
fn add_noise_clips_to_the_box() {
    let e = noise_engine();
    let b = box64();
    let mut rng = ChaCha8Rng::seed_from_u64(62);
    let half = DRAWS / 2;
    let start = |i: usize| -> f32 {
        let j = i % ACT_DIM;
        let inside = 0.1 * b.scale(j);
        (if i / ACT_DIM < half {
            b.high[j] - inside
        } else {
            b.low[j] + inside
        }) as f32
    };
    let mut a: Vec<f32> = (0..DRAWS * ACT_DIM).map(start).collect();
    e.add_noise(&mut a, 0.2, Some(CLIP), &mut rng);
    let p = 1.0 - Normal::new(0.0, 1.0).unwrap().cdf(0.5);
    let se = (p * (1.0 - p) / half as f64).sqrt();
    for j in 0..ACT_DIM {
        let (lo, hi) = (LOW[j] as f32, HIGH[j] as f32);
        let column = |upper: bool| {
            a.iter()
                .enumerate()
                .filter(move |(i, _)| i % ACT_DIM == j && (i / ACT_DIM < half) == upper)
                .map(|(_, v)| *v)
        };
        let outside = a
            .iter()
            .enumerate()
            .filter(|(i, v)| i % ACT_DIM == j && !(lo..=hi).contains(*v))
            .count();
        assert_eq!(outside, 0, "entry {j}: actions outside [{lo}, {hi}]");
        for (upper, face) in [(true, hi), (false, lo)] {
            let on_face = column(upper).filter(|v| *v == face).count() as f64 / half as f64;
            assert!(
                (on_face - p).abs() <= 5.0 * se,
                "entry {j}, {} face: {on_face:.4} on it, want {p:.4} (5 SE = {:.1e})",
                if upper { "upper" } else { "lower" },
                5.0 * se
            );
        }
    }
}

/// The spec's noise reaches the engine's two uses of `add_noise`, for TD3's preset on one
/// observation repeated: the target action `a' = mu'(s') + clip(N(0, 0.2), +-0.5)` in
/// half-range units (Table 4's smoothing, `next_actions`), and the behaviour action
/// `a = mu(s) + N(0, 0.1)`, unclipped (Algorithm 1's exploration, `act`). Premise: the
/// noiseless actions lie within half a half-range of the centre, so the box cannot bind
/// within the clip. Statistics as [`add_noise_has_the_stated_mean_spread_and_clip`]:
/// `DRAWS` target rows and `DRAWS / 10` behaviour actions (one forward pass each; the
/// variance's SE is then 1% of it, and a 5% error in the std is 10 SE off), seeds 71
/// and 72, 5 SE.
#[test]
fn the_specs_noise_reaches_the_target_and_behaviour_actions() {
    use crate::agents::nets::policy::Frozen;
    let mut spec = Spec::preset(Algo::Td3);
    spec.hidden = vec![8];
    let mut e = Engine::new(spec, OBS_DIM, &LOW, &HIGH, 70).unwrap();
    let s = [0.1f32, -0.2, 0.3, 0.0, 0.5];
    let b = box64();
    let noiseless = |actor: &Actor| -> Vec<f64> {
        let one = mat(&e.dev, s.to_vec(), 1, OBS_DIM);
        to64(&actor.deterministic::<Frozen>(one, &e.bounds).as_vec())
    };
    let (mu_target, mu) = (
        noiseless(e.actor_target.as_ref().unwrap()),
        noiseless(&e.actor),
    );
    for (j, (t, m)) in mu_target.iter().zip(&mu).enumerate() {
        let c = b.centre(j);
        assert!(((t - c) / b.scale(j)).abs() < 0.5 && ((m - c) / b.scale(j)).abs() < 0.5);
    }

    e.rng = ChaCha8Rng::seed_from_u64(71);
    let rows: Vec<f32> = (0..DRAWS).flat_map(|_| s).collect();
    let (a, log_pi) = e
        .next_actions(&mat(&e.dev, rows, DRAWS, OBS_DIM), DRAWS)
        .unwrap();
    assert!(log_pi.is_none());
    for (j, (m, sd)) in mu_target.iter().zip([0.2; ACT_DIM]).enumerate() {
        let z: Vec<f64> = (0..DRAWS)
            .map(|i| (a[i * ACT_DIM + j] as f64 - m) / b.scale(j))
            .collect();
        assert_noise(&format!("target action, entry {j}"), &z, sd, true);
    }

    let mut rng = ChaCha8Rng::seed_from_u64(72);
    let s64 = to64(&s);
    let acts: Vec<Vec<f64>> = (0..DRAWS / 10).map(|_| e.act(&s64, &mut rng)).collect();
    for (j, m) in mu.iter().enumerate() {
        let z: Vec<f64> = acts.iter().map(|a| (a[j] - m) / b.scale(j)).collect();
        assert_noise(&format!("behaviour action, entry {j}"), &z, 0.1, false);
    }
}

/// TADD keeps `K` snapshots of each critic past the second (Sec. 6's rule over the last
/// `K` copies), and [`Engine::memory_estimate`] counts them: the estimate for TADD is the
/// same spec's under `mst` plus `4 (M - 2) K` bytes a critic parameter. A critic of
/// `(3 + 2) -> 4 -> 4 -> 1` units has `5*4 + 4 + 4*4 + 4 + 4 + 1 = 49` parameters.
#[test]
fn memory_estimate_counts_tadds_snapshots() {
    const CRITIC_PARAMS: u64 = 49;
    let mut tadd = Spec::preset(Algo::Tadd);
    tadd.hidden = vec![4, 4];
    let mut mst = tadd.clone();
    mst.target_rule = crate::targets::RuleKind::Mst;
    let (m, k) = (tadd.critics as u64, tadd.tadd_k as u64);
    assert_eq!((m, k), (3, 5));
    let extra = Engine::memory_estimate(&tadd, 3, 2) - Engine::memory_estimate(&mst, 3, 2);
    assert_eq!(extra, 4 * CRITIC_PARAMS * (m - 2) * k);
}

/// Without the entropy term (`entropy` off), a tanh-Gaussian actor climbs `Q` alone:
/// Eq. 5 with `alpha log pi` dropped, `mean(-Q_1)` (OPAC) or `mean(-min Q)` (SAC) at the
/// re-parameterised sample, computed by hand; and a deterministic actor ignores standard
/// normal draws handed to it (TD3's loss is the same with and without them).
#[test]
fn the_actor_loss_carries_alpha_log_pi_only_for_soft_gaussian_actors() {
    use crate::agents::nets::policy::Frozen;
    for algo in [Algo::Opac, Algo::Sac] {
        let mut spec = Spec::preset(algo);
        spec.hidden = vec![16, 16];
        spec.entropy = false;
        let e = Engine::new(spec, OBS_DIM, &LOW, &HIGH, 41).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let batch = random_replay(100, OBS_DIM, &LOW, &HIGH, &mut rng).sample(BATCH, &mut rng);
        let kappa_v = randn(&mut rng, BATCH * ACT_DIM);
        let kappa = mat(&e.dev, kappa_v.clone(), BATCH, ACT_DIM);
        let critics: Vec<Net64> = e.critics.iter().map(Net64::of).collect();
        let hand = hand_actor_loss(
            &Actor64::of(&e.actor),
            &critics,
            0.0,
            &to64(&batch.obs),
            Some(&to64(&kappa_v)),
            objective(algo),
        );
        let (value, log_pi) = e.actor_loss::<Frozen>(&batch.obs, BATCH, Some(&kappa));
        let value = value.array() as f64;
        assert!(
            (value - hand).abs() <= LOSS_TOL * (1.0 + hand.abs()),
            "{algo} without entropy: engine's actor loss {value}, -Q by hand {hand}"
        );
        assert!(
            log_pi.is_none(),
            "{algo} without entropy reports log-probabilities"
        );
    }
    let (e, batch) = trained(Algo::Td3, 43);
    let kappa = mat(
        &e.dev,
        randn(&mut ChaCha8Rng::seed_from_u64(44), BATCH * ACT_DIM),
        BATCH,
        ACT_DIM,
    );
    let with = e
        .actor_loss::<Frozen>(&batch.obs, BATCH, Some(&kappa))
        .0
        .array();
    let without = e.actor_loss::<Frozen>(&batch.obs, BATCH, None).0.array();
    assert_eq!(
        with.to_bits(),
        without.to_bits(),
        "TD3's loss {with} with draws, {without} without"
    );
}
