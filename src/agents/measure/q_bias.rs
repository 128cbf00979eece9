//! The Q-bias measurement of Figure 2 (Sec. 7; errata E10): every `every` training steps,
//! `states` transitions `(s, a)` drawn from the replay buffer; for each, the critics'
//! estimate against a Monte-Carlo estimate of the true value `Q^pi(s, a)` from
//! `episodes` rollouts of the current policy started at the stored physics state of `s`.
//!
//! What exactly is compared (choices the paper leaves open, see E10):
//!
//! - **Predicted**: the run's target rule over its target critics at `(s, a)` (with
//!   TADD's history of critic 3), `rule(Q'_1..Q'_M)(s, a)`: the value every TD target
//!   bootstraps from, so its bias is the one that propagates. `s` is the stored
//!   observation the critics were trained on, `a` the stored action.
//! - **True**: the mean over rollouts of the discounted return in the critics' units,
//!   `G = sum_t gamma^t (c r_t - [soft] alpha log pi(a_t|s_t) [t >= 1])` with `c` the
//!   run's reward scale and `alpha` its current temperature. Each rollout starts from the
//!   exact stored physics state (`set_state`), takes the stored action `a` first (so `G`
//!   estimates `Q(s, a)`, not `V(s)`), then follows the current online actor:
//!   - Gaussian actors (OPAC, SAC): samples of `pi(.|s)`, no exploration noise; where the
//!     targets are soft (entropy on), the entropy bonus `-alpha log pi(a_t|s_t)` of every
//!     step after the first is added, because the soft critics estimate the soft value
//!     (Eq. 11, A.5), and leaving it out would read as a bias of size `alpha H / (1 - gamma)`
//!     that is no error of the critics;
//!   - deterministic actors (TD3, TADD): the actor's action, no noise (target smoothing
//!     noise regularises the critics; it is not part of the policy evaluated).
//! - **Horizon**: a rollout stops when the task terminates or after `horizon` steps
//!   (default 1000; with gamma = 0.99 the rest weighs gamma^1000 < 5e-5 of a per-step
//!   reward bound over 1 - gamma). The task's time limit is ignored, on purpose: the
//!   critics bootstrap through truncation and see no clock, so they estimate the return
//!   of the process continued past the limit; cutting rollouts at the episode's time
//!   limit would show as overestimation near the end of every episode.
//!
//! Nothing here touches training: the rollouts run in their own environment instances,
//! draw states and policy noise from their own generator seeded by `(seed, step)`
//! ([`bias_seed`]), and read the engine without changing it. A run with the measurement
//! trains exactly as one without, and a resumed run writes the same `bias.csv`.
//!
//! `bias.csv` has one row per measured state ([`BiasRow`]):
//! `step,state,slot,true_q,true_q_std,predicted_q,mean_length` (`state` counts 0..K-1 at
//! each step, `slot` is the replay index, `true_q_std` the population standard deviation
//! of the E returns, `mean_length` the mean rollout length in steps).

use crate::agents::engine::Engine;
use crate::agents::nets::policy::Frozen;
use crate::agents::replay::ReplayBuffer;
use crate::agents::run::collect::splitmix;
use crate::agents::tensor::mat;
use crate::config::spec::PolicyKind;
use crate::config::BiasConfig;
use crate::envs::{Env, EnvError, PhysState};
use crate::run_folder::BiasRow;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// The generator of the measurement at `step`: independent of every training stream and
/// of earlier measurements, so resuming anywhere reproduces it.
pub fn bias_seed(seed: u64, step: usize) -> u64 {
    splitmix(seed ^ splitmix((step as u64).wrapping_add(0x6269_6173_0000)))
}

/// The Monte-Carlo estimate of `Q(s, a)` from one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueQ {
    /// Mean discounted return over the rollouts.
    pub mean: f64,
    /// Population standard deviation of the returns.
    pub std: f64,
    /// Mean rollout length in steps.
    pub mean_length: f64,
}

/// Rolls out `envs.len()` episodes in lockstep from `state`: the first step takes
/// `action`, then the current actor (sampled for a Gaussian actor, with the entropy
/// bonus where the engine's targets are soft; deterministic otherwise), until the task
/// terminates or `horizon` steps were taken. Policy noise comes from `rng`, one
/// `n x act_dim` standard-normal draw per step over the `n` rollouts still running, in
/// their order. The time limit is ignored (see the module notes).
pub fn true_q(
    engine: &Engine,
    envs: &mut [Box<dyn Env>],
    state: &PhysState,
    action: &[f64],
    horizon: usize,
    rng: &mut ChaCha8Rng,
) -> Result<TrueQ, EnvError> {
    assert!(
        !envs.is_empty() && horizon > 0,
        "at least one rollout of one step"
    );
    let spec = &engine.spec;
    let gaussian = spec.policy == PolicyKind::Gaussian;
    let soft = gaussian && spec.entropy;
    let (gamma, scale, alpha) = (spec.gamma, spec.reward_scale, engine.alpha() as f64);
    let (od, ad) = (engine.obs_dim, engine.act_dim);
    let e = envs.len();
    let mut obs = vec![vec![0.0; od]; e];
    for (env, o) in envs.iter_mut().zip(&mut obs) {
        env.set_state(state, o)?;
        env.set_elapsed_steps(0);
    }
    let mut ret = vec![0.0f64; e];
    let mut length = vec![0usize; e];
    let mut running: Vec<usize> = (0..e).collect();
    // t = 0: the stored action, no entropy term (it is Q(s, a), not V(s)).
    let mut next = vec![0.0; od];
    let mut still = Vec::with_capacity(e);
    for &i in &running {
        let s = envs[i].step(action, &mut next)?;
        ret[i] += scale * s.reward;
        length[i] = 1;
        obs[i].copy_from_slice(&next);
        if !s.terminated {
            still.push(i);
        }
    }
    running = still;
    let mut discount = gamma;
    for _ in 1..horizon {
        if running.is_empty() {
            break;
        }
        let n = running.len();
        let batch: Vec<f32> = running
            .iter()
            .flat_map(|&i| obs[i].iter().map(|&v| v as f32))
            .collect();
        let s_t = mat(&dev(), batch, n, od);
        let (actions, log_pi) = if gaussian {
            let kappa: Vec<f32> = (0..n * ad)
                .map(|_| rng.sample::<f32, _>(StandardNormal))
                .collect();
            let kappa = mat(&dev(), kappa, n, ad);
            let (a, lp) = engine.actor.sample::<Frozen>(s_t, &kappa, &engine.bounds);
            (a.as_vec(), Some(lp.as_vec()))
        } else {
            let mut a = engine
                .actor
                .deterministic::<Frozen>(s_t, &engine.bounds)
                .as_vec();
            engine.bounds.clip(&mut a);
            (a, None)
        };
        let mut still = Vec::with_capacity(n);
        for (j, &i) in running.iter().enumerate() {
            let a: Vec<f64> = actions[j * ad..(j + 1) * ad]
                .iter()
                .map(|&v| v as f64)
                .collect();
            let s = envs[i].step(&a, &mut next)?;
            // gamma^t (c r_t - alpha log pi(a_t|s_t)) for soft targets, gamma^t c r_t else.
            let bonus = match &log_pi {
                Some(lp) if soft => -alpha * lp[j] as f64,
                _ => 0.0,
            };
            ret[i] += discount * (scale * s.reward + bonus);
            length[i] += 1;
            obs[i].copy_from_slice(&next);
            if !s.terminated {
                still.push(i);
            }
        }
        running = still;
        discount *= gamma;
    }
    let n = e as f64;
    let mean = ret.iter().sum::<f64>() / n;
    let var = ret.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Ok(TrueQ {
        mean,
        std: var.sqrt(),
        mean_length: length.iter().sum::<usize>() as f64 / n,
    })
}

fn dev() -> dfdx::tensor::Cpu {
    crate::agents::tensor::device()
}

impl Engine {
    /// The run's target rule over its target critics at `(s, a)`, one value per row of
    /// the row-major `obs` (`n x obs_dim`) and `act` (`n x act_dim`): the value TD
    /// targets bootstrap from (Figure 2's "predicted Q-value").
    pub fn predicted_q(&self, obs: &[f32], act: &[f32]) -> Vec<f32> {
        let (od, ad) = (self.obs_dim, self.act_dim);
        let n = obs.len() / od;
        assert_eq!(obs.len(), n * od, "obs is n x obs_dim");
        assert_eq!(act.len(), n * ad, "act is n x act_dim");
        let sa: Vec<f32> = obs
            .chunks_exact(od)
            .zip(act.chunks_exact(ad))
            .flat_map(|(o, a)| o.iter().chain(a).copied())
            .collect();
        let q = self.target_values(&mat(&dev(), sa, n, od + ad), n);
        let mut v = vec![0.0f32; n];
        self.rule
            .apply_rows(&q, &mut v)
            .expect("target_values has the rule's width");
        v
    }
}

/// Memory one environment instance is taken to hold in [`memory_estimate`]: a MuJoCo
/// model and its data (Humanoid-v5's are under 2 MiB).
const ENV_BYTES: u64 = 2 << 20;

/// Bytes one measurement of `cfg` would hold, estimated before it runs (saturating):
/// the drawn states with their actions, the critics' forward pass over all of them at
/// once, the rows, and `episodes` environment instances.
pub fn memory_estimate(
    cfg: &BiasConfig,
    spec: &crate::config::spec::Spec,
    obs_dim: usize,
    act_dim: usize,
) -> u64 {
    use crate::resources::{mul, sum};
    let hidden = sum(spec.hidden.iter().map(|&h| h as u64));
    let per_state = sum([
        (obs_dim + act_dim) as u64,
        mul(spec.critics as u64, mul(hidden, 2)),
        64,
    ]);
    sum([
        mul(mul(cfg.states as u64, per_state), 4),
        mul(cfg.episodes as u64, ENV_BYTES),
    ])
}

/// One measurement at `step`: `cfg.states` transitions drawn from `replay` (which must
/// store physics states), each rolled out `cfg.episodes` times in fresh instances of
/// task `env_name`.
pub fn measure(
    engine: &Engine,
    replay: &ReplayBuffer,
    env_name: &str,
    cfg: &BiasConfig,
    seed: u64,
    step: usize,
) -> Result<Vec<BiasRow>, EnvError> {
    assert!(
        replay.stores_states(),
        "the bias measurement needs physics states in the replay buffer"
    );
    if replay.is_empty() {
        return Ok(Vec::new());
    }
    let mut envs: Vec<Box<dyn Env>> = (0..cfg.episodes)
        .map(|_| crate::envs::make(env_name))
        .collect::<Result<_, _>>()?;
    let mut rng = ChaCha8Rng::seed_from_u64(bias_seed(seed, step));
    let slots: Vec<usize> = (0..cfg.states)
        .map(|_| rng.gen_range(0..replay.len()))
        .collect();
    let (od, ad) = (replay.obs_dim, replay.act_dim);
    let obs: Vec<f32> = slots
        .iter()
        .flat_map(|&i| replay.obs[i * od..(i + 1) * od].iter().copied())
        .collect();
    let act: Vec<f32> = slots
        .iter()
        .flat_map(|&i| replay.act[i * ad..(i + 1) * ad].iter().copied())
        .collect();
    let predicted = engine.predicted_q(&obs, &act);
    let mut rows = Vec::with_capacity(cfg.states);
    for (k, &slot) in slots.iter().enumerate() {
        let (qpos, qvel) = replay.phys_state(slot).expect("slot is filled");
        let state = PhysState {
            qpos: qpos.to_vec(),
            qvel: qvel.to_vec(),
        };
        let a: Vec<f64> = act[k * ad..(k + 1) * ad]
            .iter()
            .map(|&v| v as f64)
            .collect();
        let t = true_q(engine, &mut envs, &state, &a, cfg.horizon, &mut rng)?;
        rows.push(BiasRow {
            step: step as u64,
            state: k,
            slot,
            true_q: t.mean,
            true_q_std: t.std,
            predicted_q: predicted[k] as f64,
            mean_length: t.mean_length,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::spec::{Algo, Spec};
    use crate::envs::toy::PointReach;
    use approx::assert_abs_diff_eq;

    const TOY_STEP: f64 = 0.1;

    fn small(algo: Algo) -> Spec {
        let mut s = Spec::preset(algo);
        s.hidden = vec![16, 16];
        s
    }

    fn engine(spec: Spec, seed: u64) -> Engine {
        Engine::new(spec, 4, &[-1.0; 2], &[1.0; 2], seed).unwrap()
    }

    fn toys(n: usize) -> Vec<Box<dyn Env>> {
        (0..n)
            .map(|_| Box::new(PointReach::new()) as Box<dyn Env>)
            .collect()
    }

    /// The toy's state `p`, goal `g`.
    fn toy_state(p: [f64; 2], g: [f64; 2]) -> PhysState {
        PhysState {
            qpos: vec![p[0], p[1], g[0], g[1]],
            qvel: vec![],
        }
    }

    #[test]
    fn reaching_the_goal_in_the_first_step_is_its_reward_alone() {
        // p = (0, 0), g = (0.12, 0), a = (1, 0): p' = (0.1, 0), |p' - g| = 0.02 < 0.05,
        // so the episode terminates with reward -0.02 / 0.1 = -0.2 (times the scale),
        // whatever the policy, the horizon and the entropy bonus (none at t = 0).
        for algo in Algo::ALL {
            let mut spec = small(algo);
            spec.reward_scale = 2.0;
            let e = engine(spec, 3);
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mut envs = toys(3);
            let s = toy_state([0.0, 0.0], [0.12, 0.0]);
            let t = true_q(&e, &mut envs, &s, &[1.0, 0.0], 1000, &mut rng).unwrap();
            assert_abs_diff_eq!(t.mean, 2.0 * -0.2, epsilon = 1e-12);
            assert_abs_diff_eq!(t.std, 0.0, epsilon = 1e-12);
            assert_eq!(t.mean_length, 1.0, "{algo}");
        }
    }

    #[test]
    fn a_one_step_horizon_is_the_first_reward() {
        // p = (0.5, 0.5), g = (-0.5, -0.5), a = (1, -1): p' = (0.6, 0.4), and the reward
        // is -|p' - g| / 0.1 = -sqrt(1.1^2 + 0.9^2) / 0.1.
        let e = engine(small(Algo::Opac), 3);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let s = toy_state([0.5, 0.5], [-0.5, -0.5]);
        let t = true_q(&e, &mut toys(2), &s, &[1.0, -1.0], 1, &mut rng).unwrap();
        let want = -(1.1f64.powi(2) + 0.9f64.powi(2)).sqrt() / TOY_STEP;
        assert_abs_diff_eq!(t.mean, want, epsilon = 1e-9);
        assert_abs_diff_eq!(t.std, 0.0, epsilon = 1e-9);
        assert_eq!(t.mean_length, 1.0);
    }

    /// `sum_t gamma^t (c r_t + bonus_t)` stepping one environment by hand: the stored
    /// action first, then `policy(obs)` returning the action and the step's bonus.
    fn direct(
        e: &Engine,
        s: &PhysState,
        a0: &[f64],
        horizon: usize,
        mut policy: impl FnMut(&[f64]) -> (Vec<f64>, f64),
    ) -> (f64, usize) {
        let mut env = PointReach::new();
        let mut obs = vec![0.0; 4];
        env.set_state(s, &mut obs).unwrap();
        let st = env.step(a0, &mut obs).unwrap();
        let mut ret = e.spec.reward_scale * st.reward;
        let mut done = st.terminated;
        let mut t = 1;
        while !done && t < horizon {
            let (a, bonus) = policy(&obs);
            let st = env.step(&a, &mut obs).unwrap();
            ret += e.spec.gamma.powi(t as i32) * (e.spec.reward_scale * st.reward + bonus);
            done = st.terminated;
            t += 1;
        }
        (ret, t)
    }

    #[test]
    fn a_deterministic_rollout_matches_a_direct_computation() {
        // Horizon 120 runs past the toy's 50-step time limit, which must be ignored.
        let e = engine(small(Algo::Td3), 7);
        let s = toy_state([0.3, -0.2], [-0.7, 0.8]);
        let a0 = [0.25, -0.5];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let t = true_q(&e, &mut toys(3), &s, &a0, 120, &mut rng).unwrap();
        let (want, len) = direct(&e, &s, &a0, 120, |o| (e.act_deterministic(o), 0.0));
        assert_abs_diff_eq!(t.mean, want, epsilon = 1e-9 * want.abs().max(1.0));
        assert_abs_diff_eq!(t.std, 0.0, epsilon = 1e-9 * want.abs().max(1.0));
        assert_eq!(t.mean_length, len as f64);
        assert!(
            len > 50,
            "the untrained actor does not reach the goal: {len}"
        );
    }

    /// The Gaussian actor's sample and log-probability at `obs` for noise from `rng`.
    fn sample(e: &Engine, obs: &[f64], rng: &mut ChaCha8Rng) -> (Vec<f64>, f64) {
        let kappa: Vec<f32> = (0..2).map(|_| rng.sample(StandardNormal)).collect();
        let o = mat(&dev(), obs.iter().map(|&v| v as f32).collect(), 1, 4);
        let (a, lp) = e
            .actor
            .sample::<Frozen>(o, &mat(&dev(), kappa, 1, 2), &e.bounds);
        (
            a.as_vec().into_iter().map(f64::from).collect(),
            lp.as_vec()[0] as f64,
        )
    }

    #[test]
    fn a_soft_rollout_adds_the_entropy_bonus_after_the_first_step() {
        let mut spec = small(Algo::Sac);
        spec.init_alpha = 0.5;
        let e = engine(spec, 11);
        let s = toy_state([0.3, -0.2], [-0.7, 0.8]);
        let a0 = [0.25, -0.5];
        let t = true_q(
            &e,
            &mut toys(1),
            &s,
            &a0,
            40,
            &mut ChaCha8Rng::seed_from_u64(5),
        )
        .unwrap();
        let alpha = e.alpha() as f64;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (soft, _) = direct(&e, &s, &a0, 40, |o| {
            let (a, lp) = sample(&e, o, &mut rng);
            (a, -alpha * lp)
        });
        assert_abs_diff_eq!(t.mean, soft, epsilon = 1e-6 * soft.abs().max(1.0));
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (plain, _) = direct(&e, &s, &a0, 40, |o| (sample(&e, o, &mut rng).0, 0.0));
        assert!((soft - plain).abs() > 0.1, "bonus {}", soft - plain);
        // Without entropy in the targets, the same samples and no bonus.
        let mut spec = small(Algo::Sac);
        spec.init_alpha = 0.5;
        spec.entropy = false;
        let e2 = engine(spec, 11);
        let t2 = true_q(
            &e2,
            &mut toys(1),
            &s,
            &a0,
            40,
            &mut ChaCha8Rng::seed_from_u64(5),
        )
        .unwrap();
        assert_abs_diff_eq!(t2.mean, plain, epsilon = 1e-6 * plain.abs().max(1.0));
    }

    #[test]
    fn predicted_q_is_the_rule_over_the_target_critics() {
        let obs = [0.1f32, -0.2, 0.3, 0.4, -0.5, 0.6, 0.7, -0.8];
        let act = [0.5f32, -0.5, -0.9, 0.2];
        let sa = mat(
            &dev(),
            vec![
                0.1, -0.2, 0.3, 0.4, 0.5, -0.5, -0.5, 0.6, 0.7, -0.8, -0.9, 0.2,
            ],
            2,
            6,
        );
        for algo in Algo::ALL {
            let e = engine(small(algo), 5);
            let q: Vec<Vec<f32>> = e
                .critic_targets
                .iter()
                .map(|c| c.forward(sa.clone()).as_vec())
                .collect();
            let got = e.predicted_q(&obs, &act);
            for i in 0..2 {
                let mut v: Vec<f32> = q.iter().map(|c| c[i]).collect();
                let want = match algo {
                    // mst over 3: the mean of the two smallest.
                    Algo::Opac => {
                        v.sort_by(f32::total_cmp);
                        0.5 * (v[0] + v[1])
                    }
                    Algo::Sac | Algo::Td3 => v[0].min(v[1]),
                    // Fresh: TADD's history of critic 3 is K copies of its target.
                    Algo::Tadd => {
                        let b = e.spec.tadd_beta as f32;
                        b * v[0].min(v[1]) + (1.0 - b) * v[2]
                    }
                };
                assert_abs_diff_eq!(got[i], want, epsilon = 1e-6);
            }
        }
    }

    #[test]
    fn a_measurement_repeats_and_draws_its_own_states() {
        let e = engine(small(Algo::Opac), 2);
        let mut replay = ReplayBuffer::new(200, 4, 2, Some((4, 0)));
        let mut env = PointReach::new();
        let mut obs = vec![0.0; 4];
        let mut next = vec![0.0; 4];
        env.reset(Some(1), &mut obs);
        for _ in 0..200 {
            let st = env.state().expect("the toy task saves its state");
            let a = [0.3, -0.6];
            let s = env.step(&a, &mut next).unwrap();
            replay.push(
                &obs,
                &a,
                s.reward,
                &next,
                s.terminated,
                s.truncated,
                Some((&st.qpos, &st.qvel)),
            );
            obs.copy_from_slice(&next);
            if s.terminated || s.truncated {
                env.reset(None, &mut obs);
            }
        }
        let cfg = BiasConfig {
            every: 10,
            states: 5,
            episodes: 2,
            horizon: 30,
        };
        let a = measure(&e, &replay, crate::envs::toy::NAME, &cfg, 9, 100).unwrap();
        let b = measure(&e, &replay, crate::envs::toy::NAME, &cfg, 9, 100).unwrap();
        let c = measure(&e, &replay, crate::envs::toy::NAME, &cfg, 9, 110).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.len(), 5);
        assert_ne!(
            a.iter().map(|r| r.slot).collect::<Vec<_>>(),
            c.iter().map(|r| r.slot).collect::<Vec<_>>()
        );
        for (k, r) in a.iter().enumerate() {
            assert_eq!((r.step, r.state), (100, k));
            // Each row's truth is a rollout from its own slot's stored state and action.
            let (qpos, qvel) = replay.phys_state(r.slot).unwrap();
            let s = PhysState {
                qpos: qpos.to_vec(),
                qvel: qvel.to_vec(),
            };
            let act = [
                replay.act[2 * r.slot] as f64,
                replay.act[2 * r.slot + 1] as f64,
            ];
            let (want, _) = direct(&e, &s, &act, 1, |_| unreachable!());
            let one = BiasConfig { horizon: 1, ..cfg };
            let h1 = measure(&e, &replay, crate::envs::toy::NAME, &one, 9, 100).unwrap();
            assert_eq!(h1[k].slot, r.slot);
            assert_abs_diff_eq!(h1[k].true_q, want, epsilon = 1e-9);
        }
    }
}
