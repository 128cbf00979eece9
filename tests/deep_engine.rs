//! The engine's moving parts: Polyak averaging, the direction of the alpha update, the
//! divergence guard, and determinism of whole runs.

use opac::agents::nets::polyak;
use opac::agents::replay::ReplayBuffer;
use opac::agents::run::trainer::{RunOptions, Trainer};
use opac::agents::spec::{Algo, Spec};
use opac::agents::tensor::{mat, Mat};
use opac::agents::{Engine, EngineError};
use opac::run_folder::RunConfig;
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

fn values(ms: &[&Mat]) -> Vec<Vec<f32>> {
    ms.iter().map(|m| m.as_vec()).collect()
}

#[test]
fn polyak_with_tau_one_copies_and_with_tau_zero_changes_nothing() {
    let dev = opac::agents::tensor::device();
    let online = mat(&dev, vec![1.0, 2.0, 3.0, 4.0], 2, 2);
    let start = vec![-1.0, 0.5, 0.0, 10.0];
    let mut target = mat(&dev, start.clone(), 2, 2);
    polyak(&mut [&mut target], &[&online], 0.0);
    assert_eq!(target.as_vec(), start);
    polyak(&mut [&mut target], &[&online], 0.25);
    // 0.25 * online + 0.75 * target.
    assert_eq!(target.as_vec(), vec![-0.5, 0.875, 0.75, 8.5]);
    polyak(&mut [&mut target], &[&online], 1.0);
    assert_eq!(target.as_vec(), online.as_vec());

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
        progress: false,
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

/// Tape gradient of the actor loss against central finite differences, for the
/// Gaussian actor ascending Q_1 (OPAC), min Q (SAC) and the deterministic actor (TD3).
#[test]
fn actor_gradients_match_finite_differences() {
    use dfdx::prelude::*;
    use opac::agents::nets::policy::{Frozen, Train};
    const H: f32 = 1e-2;
    for algo in [Algo::Opac, Algo::Sac, Algo::Td3] {
        let mut spec = small(algo);
        spec.init_alpha = 0.5;
        let mut e = Engine::new(spec, 3, &[-1.0; 2], &[2.0; 2], 21).unwrap();
        let replay = random_replay(22);
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        // A few updates, so the critics are not at their initialisation.
        for _ in 0..6 {
            e.update(&replay.sample(32, &mut rng)).unwrap();
        }
        let batch = replay.sample(32, &mut rng);
        let kappa_v: Vec<f32> = (0..64)
            .map(|i| ((i * 37 % 17) as f32 - 8.0) / 6.0)
            .collect();
        let kappa = mat(&opac::agents::tensor::device(), kappa_v, 32, 2);
        let (loss, _) = e.actor_loss::<Train>(&batch.obs, 32, Some(&kappa));
        let grads = loss.backward();
        let names = e.actor().param_names("actor");
        let tape: Vec<Vec<f32>> = e
            .actor()
            .params()
            .iter()
            .map(|p| grads.get(*p).as_vec())
            .collect();
        // The mean head's bias, and the first entries of the first trunk weight.
        let checks: Vec<(usize, usize)> = names
            .iter()
            .enumerate()
            .filter(|(_, n)| n.as_str() == "actor.mean.0.b" || n.as_str() == "actor.trunk.0.w")
            .flat_map(|(i, _)| (0..2).map(move |j| (i, j)))
            .collect();
        assert_eq!(checks.len(), 4);
        for (pi, j) in checks {
            // Perturbs the actor's parameter `pi` by `delta` at entry `j`.
            let nudge = |e: &mut Engine, delta: f32| {
                let mut named = e.named_params_mut();
                let (_, p) = named
                    .iter_mut()
                    .find(|(n, _)| n == &names[pi])
                    .expect("the actor's parameter is named");
                let mut v = p.as_vec();
                v[j] += delta;
                p.copy_from(&v);
            };
            let loss_at = |e: &mut Engine, delta: f32| -> f64 {
                nudge(e, delta);
                let l = e
                    .actor_loss::<Frozen>(&batch.obs, 32, Some(&kappa))
                    .0
                    .array() as f64;
                nudge(e, -delta);
                l
            };
            let fd = (loss_at(&mut e, H) - loss_at(&mut e, -H)) / (2.0 * H as f64);
            let g = tape[pi][j] as f64;
            assert!(
                (g - fd).abs() < 0.05 * fd.abs() + 1e-4,
                "{algo} {}[{j}]: tape {g}, finite difference {fd}",
                names[pi]
            );
        }
    }
}
