//! The engine's moving parts: Polyak averaging, the alpha update (its direction, and its
//! first step against the formula), the divergence guard, determinism of whole runs, and
//! what a real run stores in its replay buffer.

use opac::agents::nets::Mlp;
use opac::agents::replay::ReplayBuffer;
use opac::agents::run::trainer::{RunOptions, Trainer};
use opac::agents::tensor::{mat, Mat};
use opac::agents::{AlphaLoss, Engine, EngineError};
use opac::config::spec::{Algo, Spec};
use opac::config::RunConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("opac-deep-engine-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small(algo: Algo) -> Spec {
    let mut s = Spec::preset(algo);
    s.hidden = vec![16, 16];
    s.batch_size = 32;
    s.random_steps = 200;
    s.buffer_size = 10_000;
    s
}

/// A replay buffer of random transitions of a 3-D observation, 2-D action task.
fn random_replay(seed: u64) -> ReplayBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut b = ReplayBuffer::new(500, 3, 2, None);
    for _ in 0..500 {
        let o: Vec<f64> = (0..3).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let a: Vec<f64> = (0..2).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let n: Vec<f64> = (0..3).map(|_| rng.gen_range(-1.0..1.0)).collect();
        b.push(
            &o,
            &a,
            rng.gen_range(-1.0..1.0),
            &n,
            rng.gen_bool(0.1),
            false,
            None,
        );
    }
    b
}

fn values(ms: &[Mat]) -> Vec<Vec<f32>> {
    ms.iter().map(|m| m.as_vec()).collect()
}

/// A one-layer 2 -> 2 network with these weights and bias, set through `layers_mut`
/// (so after any copy of its values that `Mlp::new` made).
fn net(w: [f32; 4], b: [f32; 2]) -> Mlp {
    let dev = opac::agents::tensor::device();
    let mut m = Mlp::new(&dev, &[2, 2], false, &mut ChaCha8Rng::seed_from_u64(0));
    m.layers_mut()[0] = (mat(&dev, w.to_vec(), 2, 2), mat(&dev, b.to_vec(), 1, 2));
    m
}

#[test]
fn polyak_with_tau_one_copies_and_with_tau_zero_changes_nothing() {
    let dev = opac::agents::tensor::device();
    let online = net([1.0, 2.0, 3.0, 4.0], [1.0, -1.0]);
    let start = [-1.0, 0.5, 0.0, 10.0];
    let mut target = net(start, [0.0, 0.0]);
    let w = |m: &Mlp| m.layers()[0].0.as_vec();
    target.polyak_from(&online, 0.0);
    assert_eq!(w(&target), start);
    target.polyak_from(&online, 0.25);
    // 0.25 * online + 0.75 * target.
    assert_eq!(w(&target), vec![-0.5, 0.875, 0.75, 8.5]);
    assert_eq!(target.layers()[0].1.as_vec(), vec![0.25, -0.25]);
    // The values the forward pass reads in place of the tensors agree with them:
    // x = (1, 1) gives x W + b = (-0.5 + 0.75 + 0.25, 0.875 + 8.5 - 0.25).
    let x = mat(&dev, vec![1.0, 1.0], 1, 2);
    assert_eq!(target.forward(x).as_vec(), vec![0.5, 9.125]);
    target.polyak_from(&online, 1.0);
    assert_eq!(w(&target), w(&online));
    assert_eq!(target.param_values()[0].as_slice(), &w(&online)[..]);

    // The same through the engine, over every target network (and TADD's history).
    let mut e = Engine::new(small(Algo::Tadd), 3, &[-1.0; 2], &[1.0; 2], 1).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let replay = random_replay(3);
    for _ in 0..4 {
        e.update(&replay.sample(32, &mut rng)).unwrap();
    }
    let before = values(&e.critic_targets()[0].params());
    e.polyak_targets(0.0);
    assert_eq!(values(&e.critic_targets()[0].params()), before);
    e.polyak_targets(1.0);
    for (t, o) in e.critic_targets().iter().zip(e.critics()) {
        assert_eq!(values(&t.params()), values(&o.params()));
    }
    let at = e.actor_target().unwrap();
    assert_eq!(values(&at.params()), values(&e.actor().params()));
    assert_eq!(
        values(&e.history()[0].back().unwrap().params()),
        values(&e.critics()[2].params())
    );
}

fn alpha_after_updates(target_entropy: f64) -> (f32, f32) {
    let mut spec = small(Algo::Sac);
    spec.target_entropy = Some(target_entropy);
    let mut e = Engine::new(spec, 3, &[-1.0; 2], &[1.0; 2], 4).unwrap();
    let replay = random_replay(5);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let before = e.alpha();
    let mut last = None;
    for _ in 0..5 {
        let m = e.update(&replay.sample(32, &mut rng)).unwrap();
        last = m.entropy;
        assert_eq!(m.alpha, e.alpha());
    }
    let entropy = last.expect("SAC updates its actor every step");
    // The premise of each case: entropy is on the intended side of the target.
    assert!(
        (entropy as f64 - target_entropy).abs() > 10.0,
        "entropy {entropy}"
    );
    (before, e.alpha())
}

#[test]
fn alpha_rises_when_entropy_is_below_target_and_falls_when_above() {
    // The squashed policy on [-1, 1]^2 has entropy at most 2 ln 2 < 1.4.
    let (before, after) = alpha_after_updates(20.0);
    assert!(
        after > before,
        "entropy below target: alpha {before} -> {after}"
    );
    let (before, after) = alpha_after_updates(-20.0);
    assert!(
        after < before,
        "entropy above target: alpha {before} -> {after}"
    );
}

/// The temperature's first step, against the formula. Sec. 5's
/// `J(alpha) = E[-alpha log pi(a|s) - alpha H_0]`, optimised in `log alpha` (errata E15),
/// has the gradient `dJ/d log alpha = -alpha (mean log pi + H_0)` at the actor's fresh
/// samples, whose `-mean log pi` the update reports as `entropy`. Adam's first step
/// (`beta1 = 0.9`, `beta2 = 0.999`) leaves the moments `m = (1 - beta1) g`,
/// `v = (1 - beta2) g^2` and
/// moves `log alpha` by `-lr g / (|g| + eps) = -lr sign(g)`. The step comes with the
/// actor's, every D-th update: SAC's first update (D = 1), OPAC's second (D = 2), and
/// OPAC's first leaves alpha and its optimiser untouched. Tolerances: the moments within
/// 1e-6 relative (f32 rounding of a few products; measured 3.2e-8); the step within
/// 1e-3 lr (logs of f32 alphas near 0.5; measured 8.1e-5 lr). Doubling the gradient
/// doubles `m`; Adam's step alone could not tell (it is invariant to the gradient's scale).
///
/// With `AlphaLoss::LogAlpha` (Stable-Baselines3's form) the gradient is
/// `-(mean log pi + H_0)`, without the factor alpha: the moments show it (half of them
/// at alpha = 0.5 would be the other form's).
#[test]
fn alphas_first_step_is_adams_on_the_gradient_of_j() {
    const ALPHA0: f64 = 0.5;
    for (algo, d, loss) in [
        (Algo::Sac, 1, AlphaLoss::Alpha),
        (Algo::Opac, 2, AlphaLoss::Alpha),
        (Algo::Sac, 1, AlphaLoss::LogAlpha),
    ] {
        let mut spec = small(algo);
        spec.init_alpha = ALPHA0;
        spec.alpha_loss = loss;
        let lr = spec.lr;
        let mut e = Engine::new(spec, 3, &[-1.0; 2], &[1.0; 2], 4).unwrap();
        // alpha = exp(log alpha) in f32: 0.5 to rounding.
        let alpha0 = e.alpha();
        assert!((alpha0 as f64 - ALPHA0).abs() < 1e-6);
        // H_0 = -|A| = -2.
        let h0 = -2.0;
        let replay = random_replay(5);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let alpha_opt = |e: &Engine| {
            let (_, o) = e
                .named_optimisers()
                .into_iter()
                .find(|(n, _)| n == "opt.alpha")
                .expect("alpha has an optimiser");
            (o.t, o.m[0][0] as f64, o.v[0][0] as f64)
        };
        // 1 - beta as the optimiser computes it: in f64, rounded once to f32.
        let (b1, b2) = {
            let (_, o) = &e.named_optimisers()[0];
            ((1.0 - o.beta1) as f32 as f64, (1.0 - o.beta2) as f32 as f64)
        };
        assert!((b1 - 0.1).abs() < 1e-6 && (b2 - 1e-3).abs() < 1e-7);
        for _ in 1..d {
            let m = e.update(&replay.sample(32, &mut rng)).unwrap();
            assert_eq!((m.entropy, m.alpha), (None, alpha0));
            assert_eq!(alpha_opt(&e), (0, 0.0, 0.0), "{algo}: alpha moved before D");
        }
        let m = e.update(&replay.sample(32, &mut rng)).unwrap();
        let mean_log_pi = -m.entropy.expect("the actor was updated") as f64;
        // The premise: the gradient is far from 0, so its sign and Adam's step are clear.
        assert!(
            (mean_log_pi + h0).abs() > 0.1,
            "{algo}: mean log pi {mean_log_pi}"
        );
        let g = match loss {
            AlphaLoss::Alpha => -(alpha0 as f64) * (mean_log_pi + h0),
            AlphaLoss::LogAlpha => -(mean_log_pi + h0),
        };
        let (t, m1, v1) = alpha_opt(&e);
        assert_eq!(t, 1, "{algo}: one step of alpha's Adam");
        assert!(
            (m1 - b1 * g).abs() <= 1e-6 * (b1 * g).abs(),
            "{algo}: first moment {m1}, want (1 - beta1) g = {} (g = {g})",
            b1 * g
        );
        assert!(
            (v1 - b2 * g * g).abs() <= 1e-6 * b2 * g * g,
            "{algo}: second moment {v1}, want (1 - beta2) g^2 = {}",
            b2 * g * g
        );
        eprintln!(
            "{algo}: g = {g:.6}, moment errors {:.1e} and {:.1e}, step error {:.1e} lr",
            (m1 / (b1 * g) - 1.0).abs(),
            (v1 / (b2 * g * g) - 1.0).abs(),
            (((m.alpha as f64).ln() - (alpha0 as f64).ln()) + lr * g.signum()).abs() / lr
        );
        let step = (m.alpha as f64).ln() - (alpha0 as f64).ln();
        let want = -lr * g.signum();
        assert!(
            (step - want).abs() <= 1e-3 * lr,
            "{algo}: log alpha moved {step:.4e}, Adam's first step is {want:.4e}"
        );
        assert_eq!(m.alpha, e.alpha());
    }
}

#[test]
fn td3_keeps_alpha_and_has_no_entropy() {
    let mut e = Engine::new(small(Algo::Td3), 3, &[-1.0; 2], &[1.0; 2], 4).unwrap();
    let replay = random_replay(5);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for i in 1..=4 {
        let m = e.update(&replay.sample(32, &mut rng)).unwrap();
        assert_eq!(m.entropy, None);
        // D = 2: the actor moves on even updates only.
        assert_eq!(m.actor_loss.is_some(), i % 2 == 0, "update {i}");
    }
}

#[test]
fn a_huge_learning_rate_is_caught_as_divergence() {
    let mut spec = small(Algo::Opac);
    spec.lr = 1e30;
    let mut e = Engine::new(spec, 3, &[-1.0; 2], &[1.0; 2], 7).unwrap();
    let replay = random_replay(8);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let err = (0..20)
        .find_map(|_| e.update(&replay.sample(32, &mut rng)).err())
        .expect("diverges within 20 updates");
    assert!(matches!(err, EngineError::Diverged { .. }), "{err}");
    assert!(err.to_string().contains("non-finite"), "{err}");
}

fn run(seed: u64, name: &str) -> (String, String) {
    let out = tmp(name);
    let mut spec = small(Algo::Opac);
    spec.random_steps = 300;
    let mut cfg = RunConfig::new("PointReach-v0", spec, seed, 800);
    cfg.eval_every = 400;
    cfg.eval_episodes = 3;
    cfg.log_every = 200;
    let mut t = Trainer::create(cfg, &out, false).unwrap();
    t.run(&RunOptions::default()).unwrap();
    let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap();
    let logs = (read("train.csv"), read("eval.csv"));
    std::fs::remove_dir_all(&out).unwrap();
    logs
}

#[test]
fn same_seed_same_logs_other_seed_other_logs() {
    let a = run(11, "a");
    let b = run(11, "b");
    let c = run(12, "c");
    assert_eq!(a, b);
    assert_ne!(a.0, c.0);
    assert!(a.0.lines().count() >= 3, "{}", a.0);
}

/// The steps of `train.csv`'s rows: a row is written for a log window with updates.
fn logged_steps(learning_starts: usize) -> Vec<usize> {
    let out = tmp(&format!("starts-{learning_starts}"));
    let mut spec = small(Algo::Td3);
    spec.random_steps = 300;
    spec.learning_starts = learning_starts;
    let mut cfg = RunConfig::new("PointReach-v0", spec, 5, 600);
    cfg.eval_episodes = 1;
    cfg.log_every = 100;
    Trainer::create(cfg, &out, false)
        .unwrap()
        .run(&RunOptions::default())
        .unwrap();
    let csv = std::fs::read_to_string(out.join("train.csv")).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

#[test]
fn updates_run_through_the_random_phase_unless_learning_starts_later() {
    // Algorithm 1 (the presets): an update at every step once a batch of 32 fits, so
    // the first window, steps 1-100, already has updates.
    assert_eq!(logged_steps(0), vec![100, 200, 300, 400, 500, 600]);
    // TD3's code: nothing before the 300 random steps end.
    assert_eq!(logged_steps(300), vec![400, 500, 600]);
}

#[test]
fn stored_physics_states_match_their_observations_and_survive_a_checkpoint() {
    // PointReach-v0's physics state is qpos = [p, g], which is also its observation.
    let out = tmp("states");
    let mut cfg = RunConfig::new("PointReach-v0", small(Algo::Sac), 3, 400);
    cfg.store_states = true;
    cfg.eval_episodes = 2;
    cfg.checkpoint_every = 250;
    let mut t = Trainer::create(cfg, &out, false).unwrap();
    t.run(&RunOptions {
        stop_after: Some(300),
    })
    .unwrap();
    let check = |r: &ReplayBuffer, upto: usize| {
        assert_eq!(r.len(), upto);
        for i in 0..upto {
            let (qpos, qvel) = r.phys_state(i).expect("states stored");
            assert!(qvel.is_empty());
            for (q, o) in qpos.iter().zip(r.transition(i).unwrap().obs) {
                assert!((*q as f32 - o).abs() < 1e-6, "slot {i}: {qpos:?}");
            }
        }
    };
    check(t.replay(), 300);
    // The trainer holds its folder; it lets go as a killed one would.
    let before = t.replay().clone();
    drop(t);
    let resumed = Trainer::resume(&out).unwrap();
    assert_eq!(resumed.step(), 250);
    check(resumed.replay(), 250);
    for i in 0..250 {
        assert_eq!(resumed.replay().phys_state(i), before.phys_state(i));
    }
    std::fs::remove_dir_all(&out).unwrap();
}

/// A PointReach-v0 run (the trainer's own loop, 10,000 uniformly random steps, no update)
/// read back from its replay buffer, slot by slot, against the task's definition
/// (`src/envs/toy.rs`): `p' = clip(p + 0.1 clip(a), -1, 1)` and the goal kept, reward
/// `-|p' - g| / 0.1`, `terminated` exactly when `|p' - g| < 0.05` (the goal reached),
/// `truncated` exactly at the 50th step of an episode not ended before (the time limit:
/// not terminated), and within an episode `next_obs[i] == obs[i + 1]`. A stored
/// post-reset observation breaks the dynamics at each episode's end (a new goal), and a
/// time limit stored as terminated breaks the `terminated` check.
#[test]
fn a_point_reach_run_stores_what_the_task_did() {
    const STEPS: usize = 10_000;
    let mut spec = small(Algo::Sac);
    spec.random_steps = STEPS;
    spec.learning_starts = STEPS;
    let mut t = Trainer::in_memory(RunConfig::new("PointReach-v0", spec, 13, STEPS)).unwrap();
    for _ in 0..STEPS {
        t.train_step().unwrap();
    }
    assert_eq!(t.engine().updates(), 0);
    let r = t.replay();
    assert_eq!(r.len(), STEPS);
    let (mut elapsed, mut terminations, mut truncations) = (0, 0, 0);
    for i in 0..STEPS {
        let tr = r.transition(i).unwrap();
        let (o, a, o2) = (to64(tr.obs), to64(tr.act), to64(tr.next_obs));
        elapsed += 1;
        for j in 0..2 {
            let p2 = (o[j] + 0.1 * a[j].clamp(-1.0, 1.0)).clamp(-1.0, 1.0);
            assert!(
                (o2[j] - p2).abs() < 1e-6,
                "slot {i}: p'[{j}] {} vs {p2}",
                o2[j]
            );
            assert_eq!(
                o2[j + 2],
                o[j + 2],
                "slot {i}: the goal changed within a step"
            );
        }
        let dist = ((o2[0] - o2[2]).powi(2) + (o2[1] - o2[3]).powi(2)).sqrt();
        assert!(
            (tr.reward as f64 + dist / 0.1).abs() < 1e-4,
            "slot {i}: reward {} at distance {dist}",
            tr.reward
        );
        // Distances within f32 rounding of the threshold are not judged.
        if (dist - 0.05).abs() > 1e-6 {
            assert_eq!(tr.terminated, dist < 0.05, "slot {i}: distance {dist}");
        }
        assert_eq!(
            tr.truncated,
            !tr.terminated && elapsed == 50,
            "slot {i}: step {elapsed} of its episode"
        );
        if tr.terminated || tr.truncated {
            terminations += tr.terminated as usize;
            truncations += tr.truncated as usize;
            elapsed = 0;
        } else if i + 1 < STEPS {
            assert_eq!(r.transition(i + 1).unwrap().obs, tr.next_obs, "slot {i}");
        }
    }
    // The premise: both ends occur (about 4% of random episodes reach the goal).
    assert!(
        terminations >= 3 && truncations >= 100,
        "{terminations} reached, {truncations} timed out"
    );
}

fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// An InvertedPendulum-v5 run (uniformly random actions, no update; the pole falls within
/// tens of steps) read back from its replay buffer: `terminated` exactly when the stored
/// `next_obs` has the pole past 0.2 rad (Gymnasium's rule), reward `1 - terminated`, never
/// truncated (the limit is 1000 steps), `next_obs[i] == obs[i + 1]` within an episode,
/// and each slot's stored physics state, stepped with its stored action in a fresh
/// simulator, gives its stored `next_obs`. A post-reset observation stored as `next_obs`
/// has the pole upright (|angle| <= 0.01) with `terminated` set, and fails here.
#[cfg(feature = "mujoco")]
#[test]
fn an_inverted_pendulum_run_stores_its_falls() {
    const STEPS: usize = 600;
    let mut spec = small(Algo::Sac);
    spec.random_steps = STEPS;
    spec.learning_starts = STEPS;
    let mut cfg = RunConfig::new("InvertedPendulum-v5", spec, 17, STEPS);
    cfg.store_states = true;
    let mut t = Trainer::in_memory(cfg).unwrap();
    for _ in 0..STEPS {
        t.train_step().unwrap();
    }
    let r = t.replay();
    let mut sim = opac::envs::make("InvertedPendulum-v5").unwrap();
    let mut obs = vec![0.0; 4];
    sim.reset(Some(0), &mut obs);
    let mut falls = 0;
    for i in 0..STEPS {
        let tr = r.transition(i).unwrap();
        let o2 = to64(tr.next_obs);
        let angle = o2[1].abs();
        if (angle - 0.2).abs() > 1e-6 {
            assert_eq!(tr.terminated, angle > 0.2, "slot {i}: pole at {angle} rad");
        }
        assert_eq!(tr.reward, if tr.terminated { 0.0 } else { 1.0 }, "slot {i}");
        assert!(!tr.truncated, "slot {i}: truncated within 1000 steps");
        let (qpos, qvel) = r.phys_state(i).unwrap();
        let state = opac::envs::PhysState {
            qpos: qpos.to_vec(),
            qvel: qvel.to_vec(),
        };
        sim.set_state(&state, &mut obs).unwrap();
        let step = sim.step(&to64(tr.act), &mut obs).unwrap();
        for (j, (s, o)) in obs.iter().zip(&o2).enumerate() {
            assert!(
                (s - o).abs() < 1e-5,
                "slot {i}: next_obs[{j}] {o}, simulated {s}"
            );
        }
        assert_eq!(step.terminated, tr.terminated, "slot {i}");
        if tr.terminated {
            falls += 1;
        } else if i + 1 < STEPS {
            assert_eq!(r.transition(i + 1).unwrap().obs, tr.next_obs, "slot {i}");
        }
    }
    assert!(falls >= 10, "{falls} falls in {STEPS} random steps");
}
