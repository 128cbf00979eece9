//! Learning checks: OPAC, SAC and TD3 each learn the toy task `PointReach-v0` with small
//! networks in a small budget (CI), and, `#[ignore]`d for time, OPAC in the `make run`
//! configuration reaches 950 on InvertedPendulum-v5 within 30,000 steps on 3 seeds.
//!
//! Run the long one in release: `cargo test --release --test deep_learning -- --ignored`
//! (about 4 minutes a seed on an idle two-vCPU machine). Its budget was measured on 5 seeds
//! by `scripts/learning-budget.sh` (`results/learning-budget/`): Table 4's OPAC with
//! 256-unit layers and 5,000 random steps, evaluated every 2,500 steps with 10 episodes,
//! first reached 950 at steps 20,000, 27,500, 25,000, 20,000 and 17,500 (seeds 0-4; every
//! time straight to 1000). 30,000 steps is the first evaluation after the slowest seed's.
//! Table 4's own OPAC preset (512-unit layers, 10,000 random steps) reached 1000 by 30,000
//! steps on 2 of 3 seeds (seed 2: 178), which is why it is not the test: at that budget it
//! tests luck (`results/learning-budget/README.md`).

use opac::agents::run::trainer::{RunOptions, Trainer};
use opac::config::spec::{Algo, Spec};
use opac::config::RunConfig;
use opac::run_folder::read_eval;
use std::path::PathBuf;

/// Seeds of the toy-task runs: each algorithm must learn on each.
const TOY_SEEDS: [u64; 2] = [1, 2];
const TOY_STEPS: usize = 5_000;
/// A uniformly random policy scores about -350 on PointReach-v0, the untrained
/// deterministic policies about -400 to -550, heading straight for the goal about -30;
/// the learnt deterministic policy must beat this on the last evaluation. (Measured at
/// this budget, seeds 1-3: OPAC -64, -52, -47; SAC -63, -46, -43; TD3 -88, -104, -59.)
const TOY_THRESHOLD: f64 = -150.0;
/// Episodes per evaluation on the toy task.
const TOY_EVAL_EPISODES: usize = 20;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("opac-deep-learning-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn toy_run(algo: Algo, seed: u64) -> f64 {
    let mut spec = Spec::preset(algo);
    spec.hidden = vec![64, 64];
    spec.batch_size = 64;
    spec.random_steps = 500;
    let mut cfg = RunConfig::new("PointReach-v0", spec, seed, TOY_STEPS);
    cfg.eval_every = TOY_STEPS;
    cfg.eval_episodes = TOY_EVAL_EPISODES;
    let out = tmp(&format!("{algo}-{seed}"));
    let mut t = Trainer::create(cfg, &out, false).unwrap();
    let e = t
        .run(&RunOptions::default())
        .unwrap()
        .expect("evaluated at the end");
    std::fs::remove_dir_all(&out).unwrap();
    e.mean
}

fn check_learns(algo: Algo) {
    for seed in TOY_SEEDS {
        let ret = toy_run(algo, seed);
        assert!(
            ret > TOY_THRESHOLD,
            "{algo} seed {seed}: return {ret} after {TOY_STEPS} steps"
        );
    }
}

#[test]
fn opac_learns_the_toy_task() {
    check_learns(Algo::Opac);
}

#[test]
fn sac_learns_the_toy_task() {
    check_learns(Algo::Sac);
}

#[test]
fn td3_learns_the_toy_task() {
    check_learns(Algo::Td3);
}

/// Seeds of the InvertedPendulum check: three of the five measured.
const PENDULUM_SEEDS: [u64; 3] = [0, 1, 2];
const PENDULUM_STEPS: usize = 30_000;
const PENDULUM_TARGET: f64 = 950.0;

/// The `make run` configuration: Table 4's OPAC but for 256-unit layers and 5,000 random
/// steps, evaluated every 2,500 steps with 10 episodes.
fn make_run_config(seed: u64) -> RunConfig {
    let mut spec = Spec::preset(Algo::Opac);
    spec.hidden = vec![256, 256];
    spec.random_steps = 5_000;
    let mut cfg = RunConfig::new("InvertedPendulum-v5", spec, seed, PENDULUM_STEPS);
    cfg.eval_every = 2_500;
    cfg.eval_episodes = 10;
    cfg
}

#[test]
#[ignore = "30,000 InvertedPendulum steps a seed, 3 seeds: about 12 min in release"]
fn opac_reaches_950_on_inverted_pendulum_within_30k_steps() {
    for seed in PENDULUM_SEEDS {
        let out = tmp(&format!("pendulum-{seed}"));
        let mut t = Trainer::create(make_run_config(seed), &out, false).unwrap();
        t.run(&RunOptions::default()).unwrap();
        let evals = read_eval(&out).unwrap();
        let best = evals
            .iter()
            .map(|e| e.mean)
            .fold(f64::NEG_INFINITY, f64::max);
        eprintln!(
            "seed {seed}: {:?}",
            evals.iter().map(|e| (e.step, e.mean)).collect::<Vec<_>>()
        );
        assert!(
            best >= PENDULUM_TARGET,
            "seed {seed}: best evaluation {best}"
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
}
