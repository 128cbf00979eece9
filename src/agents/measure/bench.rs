//! Where the time of a training step goes (`opac bench`).
//!
//! [`run`] builds the trainer of a preset on a task in memory, fills its replay buffer
//! with random transitions (so that updates run from the first step), then times the
//! trainer's own step, [`Trainer::train_step`], past its random phase: act, step the
//! environment, store the transition, sample a batch, and one update. It reports the
//! wall time of each part, the floating-point
//! work of the step ([`StepFlops`]) and the rate that gives, next to the rate of a large
//! single-precision matrix product measured in the same process with the same kernels
//! as the layers' products (`gemm` 0.19, [`crate::agents::kernels::linear`]), so the ratio stays
//! meaningful on a busy machine. On several threads it also reports the speed-up over
//! one thread, next to the speed-up the machine gives the step's widest product when
//! each thread computes one of its own ([`independent_product_speedups`]): what the
//! cores deliver with nothing shared, against which the split of one update is read.

use crate::agents::engine::{EngineError, PhaseTimes};
use crate::agents::kernels::linear::{gemm, on_one_thread, Kernels, View};
use crate::agents::replay::ReplayBuffer;
use crate::agents::run::collect::CollectTimes;
use crate::agents::run::trainer::{StepTimes, TrainError, Trainer};
use crate::config::spec::{ActorQ, Algo, PolicyKind, Spec, SpecError};
use crate::config::RunConfig;
use crate::envs::EnvError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The task was refused or failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The preset with its overrides was refused.
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// The engine refused an update.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The trainer could not be built or failed a step.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// A count that must be at least 1 is 0.
    #[error("{what} must be at least 1, got 0")]
    Zero {
        /// The field.
        what: &'static str,
    },
}

/// What to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchConfig {
    /// The task, by Gymnasium id.
    pub env: String,
    /// The preset and its overrides.
    pub spec: Spec,
    /// Timed steps.
    pub steps: usize,
    /// Untimed steps first (caches, allocator, branch predictors).
    pub warmup: usize,
    /// Random transitions in the replay buffer before the first step.
    pub fill: usize,
    /// The seed of the engine, the environment and the random replay.
    pub seed: u64,
    /// Side of the square matrices of the ceiling measurement.
    pub matmul_size: usize,
    /// Products timed for the ceiling, half before and half after the steps.
    pub matmul_reps: usize,
    /// The thread count in force (the caller sizes rayon's pool); above 1, the steps are
    /// also timed on one thread.
    pub threads: usize,
}

impl BenchError {
    /// The setting the error is about, by field name, where its message starts with one.
    pub fn field(&self) -> Option<&'static str> {
        match self {
            BenchError::Zero { what } => Some(what),
            BenchError::Spec(s) => s.field(),
            _ => None,
        }
    }
}

impl BenchConfig {
    /// The preset of `algo` on `env`, 200 timed steps after 10, a replay of 20,000
    /// random transitions, a 1024 x 1024 ceiling over 10 products.
    pub fn new(env: &str, algo: Algo) -> BenchConfig {
        BenchConfig {
            env: env.to_string(),
            spec: Spec::preset(algo),
            steps: 200,
            warmup: 10,
            fill: 20_000,
            seed: 0,
            matmul_size: 1024,
            matmul_reps: 10,
            threads: 1,
        }
    }

    /// Checks the spec and that every count is at least 1.
    pub fn check(&self) -> Result<(), BenchError> {
        self.spec.check()?;
        for (what, v) in [
            ("steps", self.steps),
            ("fill", self.fill),
            ("matmul_size", self.matmul_size),
            ("matmul_reps", self.matmul_reps),
            ("threads", self.threads),
        ] {
            if v == 0 {
                return Err(BenchError::Zero { what });
            }
        }
        Ok(())
    }
}

/// Matrix-product FLOPs of one step, by part (each in FLOP).
///
/// A dense layer `d_in -> d_out` on a batch of `n` rows costs `2 n d_in d_out` in its
/// forward product, as much again for its weight gradient `X^T dY`, and as much again
/// for its input gradient `dY W^T`. For a network with `P = sum_l d_{l-1} d_l` weights
/// and first layer `P_1 = d_0 d_1`:
///
/// ```text
/// forward                      F(n)  = 2 n P
/// trained (weights + hidden)   B(n)  = 2 n P + 2 n (P - P_1)
/// passed through (inputs only) B'(n) = 2 n P
/// target = F_actor(n) + W F_critic(n)          W = rule width (TADD: 2 + (M - 2) K)
/// critic = M (F_critic(n) + B_critic(n))
/// actor  = F_actor(n) + B_actor(n) + C (F_critic(n) + B'_critic(n))
///                                              C = 1 (Q_1) or M (min_i Q_i)
/// act    = F_actor(1)
/// step   = target + critic + actor / D + act
/// ```
///
/// Bias additions, activations, the squashed Gaussian and Adam are `O(n d)` and left
/// out; so is work a minimal implementation would skip (the critic's weight gradients
/// in the actor's update, the gradient of the network inputs), which dfdx 0.13 does
/// compute: this counts the work the algorithm needs, not the work done.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepFlops {
    /// The target: the target actor and `W` target-critic forwards.
    pub target: f64,
    /// Every critic's forward and backward.
    pub critic: f64,
    /// Per actor update (which happens every D-th update).
    pub actor: f64,
    /// The behaviour action: one actor forward on one row.
    pub act: f64,
    /// D.
    pub policy_delay: usize,
    /// `target + critic + actor / D + act`.
    pub per_step: f64,
}

/// `(P, P_1)` of layer sizes `d_0, ..., d_L`.
fn weights(sizes: &[usize]) -> (f64, f64) {
    let p = sizes.windows(2).map(|w| (w[0] * w[1]) as f64).sum();
    (p, (sizes[0] * sizes[1]) as f64)
}

impl StepFlops {
    /// The count for `spec` on a task of these sizes (the formulas above).
    pub fn new(spec: &Spec, obs_dim: usize, act_dim: usize) -> StepFlops {
        let n = spec.batch_size as f64;
        let mut critic_sizes = vec![obs_dim + act_dim];
        critic_sizes.extend_from_slice(&spec.hidden);
        critic_sizes.push(1);
        let (pc, pc1) = weights(&critic_sizes);
        let mut trunk = vec![obs_dim];
        trunk.extend_from_slice(&spec.hidden);
        let (pt, pa1) = weights(&trunk);
        let heads = match spec.policy {
            PolicyKind::Gaussian => 2.0,
            PolicyKind::Deterministic => 1.0,
        };
        let last = *spec
            .hidden
            .last()
            .expect("a checked spec has hidden layers") as f64;
        let pa = pt + heads * last * act_dim as f64;
        let fwd = |p: f64, rows: f64| 2.0 * rows * p;
        let trained = |p: f64, p1: f64| 2.0 * n * p + 2.0 * n * (p - p1);
        let m = spec.critics as f64;
        let target = fwd(pa, n) + spec.rule_width() as f64 * fwd(pc, n);
        let critic = m * (fwd(pc, n) + trained(pc, pc1));
        let through = match spec.actor_q {
            ActorQ::First => 1.0,
            ActorQ::Min => m,
        };
        let actor = fwd(pa, n) + trained(pa, pa1) + through * (fwd(pc, n) + fwd(pc, n));
        let act = fwd(pa, 1.0);
        let d = spec.policy_delay;
        StepFlops {
            target,
            critic,
            actor,
            act,
            policy_delay: d,
            per_step: target + critic + actor / d as f64 + act,
        }
    }
}

/// Milliseconds per step (or per update), by part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PartsMs {
    /// The behaviour action (one actor forward).
    pub act: f64,
    /// The environment step, the replay insertion and any reset.
    pub env_step: f64,
    /// Sampling the batch.
    pub sampling: f64,
    /// The whole update, its parts below.
    pub update: f64,
    /// Next actions, target values and TD targets.
    pub target: f64,
    /// Every critic's forward, backward and Adam step.
    pub critic: f64,
    /// Averaged over all updates (the actor runs every D-th).
    pub actor: f64,
    /// The temperature's step.
    pub alpha: f64,
    /// Polyak averaging of the target networks.
    pub polyak: f64,
    /// The update's remainder: checks and bookkeeping.
    pub update_other: f64,
}

/// What [`run`] measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    /// The task.
    pub env: String,
    /// The algorithm.
    pub algo: Algo,
    /// The observation's size.
    pub obs_dim: usize,
    /// The action's size.
    pub act_dim: usize,
    /// Hidden units per layer.
    pub hidden: Vec<usize>,
    /// Transitions per update.
    pub batch_size: usize,
    /// M.
    pub critics: usize,
    /// D.
    pub policy_delay: usize,
    /// Threads of the products.
    pub threads: usize,
    /// Timed steps.
    pub steps: usize,
    /// Untimed steps before them.
    pub warmup: usize,
    /// Timed steps over their wall time.
    pub env_steps_per_s: f64,
    /// Wall time per timed step.
    pub ms_per_step: f64,
    /// Wall time per step, by part.
    pub ms: PartsMs,
    /// The matrix-product work per step.
    pub flops: StepFlops,
    /// `flops.per_step` times steps over the wall time of the steps.
    pub achieved_gflops: f64,
    /// Side of the ceiling's square matrices.
    pub matmul_size: usize,
    /// Median over all timed products.
    pub matmul_gflops: f64,
    /// Median of the products timed before the steps.
    pub matmul_gflops_before: f64,
    /// Median of the products timed after the steps.
    pub matmul_gflops_after: f64,
    /// `achieved_gflops / matmul_gflops`.
    pub ceiling_ratio: f64,
    /// Heap allocations per timed step, when the counting allocator is installed
    /// ([`crate::alloc_count`]; the `opac` binary installs it).
    pub allocations_per_step: Option<f64>,
    /// With more than one thread: the same steps of a second trainer on one thread,
    /// timed in rounds interleaved with the pool's.
    pub one_thread: Option<OneThread>,
}

/// The one-thread side of a benchmark on several threads.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OneThread {
    /// Timed steps over their wall time, on one thread.
    pub env_steps_per_s: f64,
    /// The pool's rate over this one.
    pub speedup: f64,
    /// `(m, k, n)` of the product behind `independent_speedup`: the batch through the
    /// widest hidden layer, `batch x h x h`.
    pub product: (usize, usize, usize),
    /// Median over [`PRODUCT_ROUNDS`] rounds each side of the steps of
    /// [`independent_product_speedups`]: the speed-up of that product when every thread
    /// computes its own at once, over one thread.
    pub independent_speedup: f64,
    /// `speedup / independent_speedup`: the step's speed-up against what the cores give
    /// independent products.
    pub of_independent: f64,
}

/// Rounds of [`independent_product_speedups`] before the steps, and again after them.
pub const PRODUCT_ROUNDS: usize = 4;

/// Products each thread computes in one round of [`independent_product_speedups`].
const PRODUCTS_PER_ROUND: usize = 32;

/// Rounds in which the pool's steps and the one-thread steps alternate, so that a drift
/// of the machine's speed falls on both.
const ROUNDS: usize = 4;

fn median(xs: &mut [f64]) -> f64 {
    xs.sort_by(|a, b| a.total_cmp(b));
    let k = xs.len();
    if k % 2 == 1 {
        xs[k / 2]
    } else {
        0.5 * (xs[k / 2 - 1] + xs[k / 2])
    }
}

/// GFLOP/s of each of `reps` products of two `size x size` f32 matrices, by the
/// kernels of the layers' products ([`Kernels::Fast`]).
pub fn matmul_rates(size: usize, reps: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(0x6e44);
    let mut draw = || -> Vec<f32> { (0..size * size).map(|_| rng.gen_range(-1.0..1.0)).collect() };
    let (a, b) = (draw(), draw());
    let mut c = vec![0.0f32; size * size];
    let product = |c: &mut [f32]| {
        let (a, b) = (View::rows(&a, size), View::rows(&b, size));
        gemm(Kernels::Fast, (size, size, size), c, false, a, b);
    };
    let flop = 2.0 * (size as f64).powi(3);
    // One untimed product: page faults, thread start-up.
    product(&mut c);
    (0..reps)
        .map(|_| {
            let clock = Instant::now();
            product(&mut c);
            let t = clock.elapsed().as_secs_f64();
            std::hint::black_box(&c);
            flop / t / 1e9
        })
        .collect()
}

/// The speed-up of `rounds` rounds of the product `m x k x n` computed by every thread of
/// rayon's pool at once, each its own operands and each product on its own thread, over
/// the same product on one thread alone: per round, `p` threads' `reps` products each
/// in time `t_p` against `reps` on this thread in `t_1` give `p t_1 / t_p`. Nothing is
/// shared and nothing waits, so this is what the cores themselves give the product when
/// all of them compute (their shared caches and memory, and the host's scheduling of
/// them, included). A split of one update is read against it: near 1 of it, the split
/// costs little beyond what computing on every core costs any work. It is a reference,
/// not a strict bound: the blocks of a split product share their operands in cache.
pub fn independent_product_speedups(
    (m, k, n): (usize, usize, usize),
    rounds: usize,
    reps: usize,
) -> Vec<f64> {
    let threads = rayon::current_num_threads();
    let mut rng = ChaCha8Rng::seed_from_u64(0x1d5e);
    let mut draw =
        |len: usize| -> Vec<f32> { (0..len).map(|_| rng.gen_range(-1.0..1.0)).collect() };
    let operands: Vec<Mutex<[Vec<f32>; 3]>> = (0..threads)
        .map(|_| Mutex::new([draw(m * k), draw(k * n), vec![0.0; m * n]]))
        .collect();
    let products = |operands: &Mutex<[Vec<f32>; 3]>, count: usize| {
        let mut guard = operands.lock().expect("one thread each");
        let [a, b, c] = &mut *guard;
        on_one_thread(|| {
            for _ in 0..count {
                let (a, b) = (View::rows(a, k), View::rows(b, n));
                gemm(Kernels::Fast, (m, k, n), c, false, a, b);
            }
        });
        std::hint::black_box(&c);
    };
    // Untimed: each thread's first product (page faults, gemm's per-thread buffer).
    rayon::broadcast(|ctx| products(&operands[ctx.index()], 1));
    products(&operands[0], 1);
    (0..rounds)
        .map(|_| {
            let clock = Instant::now();
            products(&operands[0], reps);
            let alone = clock.elapsed().as_secs_f64();
            let clock = Instant::now();
            rayon::broadcast(|ctx| products(&operands[ctx.index()], reps));
            let together = clock.elapsed().as_secs_f64();
            threads as f64 * alone / together
        })
        .collect()
}

/// The product behind [`OneThread::independent_speedup`]: the batch through the widest
/// hidden layer of `spec`, `batch x h x h`.
pub fn widest_product(spec: &Spec) -> (usize, usize, usize) {
    let h = spec.hidden.iter().copied().max().unwrap_or(1);
    (spec.batch_size, h, h)
}

/// A replay buffer of `fill` random transitions: observations uniform in [-1, 1],
/// actions uniform in the box, rewards uniform in [-1, 1], 1% terminal.
pub fn random_replay(
    fill: usize,
    obs_dim: usize,
    low: &[f64],
    high: &[f64],
    rng: &mut ChaCha8Rng,
) -> ReplayBuffer {
    let mut replay = ReplayBuffer::new(fill, obs_dim, low.len(), None);
    let mut obs = vec![0.0; obs_dim];
    let mut next = vec![0.0; obs_dim];
    let mut act = vec![0.0; low.len()];
    for _ in 0..fill {
        obs.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
        next.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
        for (j, a) in act.iter_mut().enumerate() {
            *a = rng.gen_range(low[j]..=high[j]);
        }
        let reward = rng.gen_range(-1.0..1.0);
        let terminated = rng.gen_bool(0.01);
        replay.push(&obs, &act, reward, &next, terminated, false, None);
    }
    replay
}

fn ms(d: Duration, per: usize) -> f64 {
    d.as_secs_f64() * 1e3 / per as f64
}

/// `later - earlier`, part by part.
fn since(later: &StepTimes, earlier: &StepTimes) -> StepTimes {
    let p = |l: &PhaseTimes, e: &PhaseTimes| PhaseTimes {
        target: l.target - e.target,
        critic: l.critic - e.critic,
        actor: l.actor - e.actor,
        alpha: l.alpha - e.alpha,
        polyak: l.polyak - e.polyak,
    };
    StepTimes {
        total: later.total - earlier.total,
        collect: CollectTimes {
            act: later.collect.act - earlier.collect.act,
            env_step: later.collect.env_step - earlier.collect.env_step,
        },
        sampling: later.sampling - earlier.sampling,
        update: later.update - earlier.update,
        phases: p(&later.phases, &earlier.phases),
    }
}

/// A trainer of `spec` (past its random phase) on a replay of random transitions.
fn bench_trainer(
    cfg: &BenchConfig,
    spec: &Spec,
    od: usize,
    act: (&[f64], &[f64]),
) -> Result<Trainer, BenchError> {
    let mut run = RunConfig::new(&cfg.env, spec.clone(), cfg.seed, cfg.warmup + cfg.steps);
    run.threads = cfg.threads;
    let mut trainer = Trainer::in_memory(run)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xbe7c);
    trainer.set_replay(random_replay(
        cfg.fill.max(spec.batch_size),
        od,
        act.0,
        act.1,
        &mut rng,
    ));
    Ok(trainer)
}

/// `n` steps of `trainer`, on one thread when `alone`.
fn steps(trainer: &mut Trainer, n: usize, alone: bool) -> Result<(), BenchError> {
    let mut go = || (0..n).try_for_each(|_| trainer.train_step().map(|_| ()));
    if alone {
        on_one_thread(go)?;
    } else {
        go()?;
    }
    Ok(())
}

/// Runs the benchmark of `cfg`: the trainer's own [`Trainer::train_step`], past its
/// random phase, on a replay buffer prefilled with [`random_replay`]. With more than one
/// thread, a second trainer takes the same steps on one thread, in four rounds that
/// alternate with the pool's.
pub fn run(cfg: &BenchConfig) -> Result<BenchReport, BenchError> {
    cfg.check()?;
    let mut spec = cfg.spec.clone();
    // Past the random phase, updating from the first step.
    spec.random_steps = 0;
    spec.learning_starts = 0;
    let es = crate::envs::make(&cfg.env)?.spec().clone();
    let (od, ad) = (es.obs_dim, es.act_dim);
    let act = (es.act_low.as_slice(), es.act_high.as_slice());
    let mut trainer = bench_trainer(cfg, &spec, od, act)?;
    let mut alone = match cfg.threads {
        1 => None,
        _ => Some(bench_trainer(cfg, &spec, od, act)?),
    };

    let half = cfg.matmul_reps.div_ceil(2);
    let mut before = matmul_rates(cfg.matmul_size, half);
    let product = widest_product(&spec);
    let several = alone.is_some();
    let independent_rounds = || {
        several.then(|| independent_product_speedups(product, PRODUCT_ROUNDS, PRODUCTS_PER_ROUND))
    };
    let independent_before = independent_rounds();

    steps(&mut trainer, cfg.warmup, false)?;
    let at_warmup = trainer.times();
    let mut alone_at_warmup = None;
    if let Some(a) = &mut alone {
        steps(a, cfg.warmup, true)?;
        alone_at_warmup = Some(a.times());
    }
    let mut allocations = 0;
    for round in 0..ROUNDS {
        let n = cfg.steps * (round + 1) / ROUNDS - cfg.steps * round / ROUNDS;
        let at = crate::alloc_count::allocations();
        steps(&mut trainer, n, false)?;
        allocations += crate::alloc_count::allocations() - at;
        if let Some(a) = &mut alone {
            steps(a, n, true)?;
        }
    }
    let t = since(&trainer.times(), &at_warmup);
    let t_total = t.total;
    let alone_secs = alone
        .as_ref()
        .zip(alone_at_warmup.as_ref())
        .map(|(a, w)| since(&a.times(), w).total.as_secs_f64());

    let independent_after = independent_rounds();
    let mut after = matmul_rates(cfg.matmul_size, cfg.matmul_reps - half);
    let independent_speedup = independent_before
        .zip(independent_after)
        .map(|(b, a)| median(&mut [b, a].concat()));
    let matmul_gflops_before = median(&mut before);
    let matmul_gflops_after = if after.is_empty() {
        matmul_gflops_before
    } else {
        median(&mut after)
    };
    let mut all: Vec<f64> = before.iter().chain(&after).copied().collect();
    let matmul_gflops = median(&mut all);

    let n = cfg.steps;
    let flops = StepFlops::new(&spec, od, ad);
    let phases = t.phases;
    let parts_sum = phases.target + phases.critic + phases.actor + phases.alpha + phases.polyak;
    let secs = t_total.as_secs_f64();
    let achieved_gflops = flops.per_step * n as f64 / secs / 1e9;
    Ok(BenchReport {
        env: cfg.env.clone(),
        algo: spec.algo,
        obs_dim: od,
        act_dim: ad,
        hidden: spec.hidden.clone(),
        batch_size: spec.batch_size,
        critics: spec.critics,
        policy_delay: spec.policy_delay,
        threads: cfg.threads,
        steps: n,
        warmup: cfg.warmup,
        env_steps_per_s: n as f64 / secs,
        ms_per_step: ms(t_total, n),
        ms: PartsMs {
            act: ms(t.collect.act, n),
            env_step: ms(t.collect.env_step, n),
            sampling: ms(t.sampling, n),
            update: ms(t.update, n),
            target: ms(phases.target, n),
            critic: ms(phases.critic, n),
            actor: ms(phases.actor, n),
            alpha: ms(phases.alpha, n),
            polyak: ms(phases.polyak, n),
            update_other: ms(t.update.saturating_sub(parts_sum), n),
        },
        flops,
        achieved_gflops,
        matmul_size: cfg.matmul_size,
        matmul_gflops,
        matmul_gflops_before,
        matmul_gflops_after,
        ceiling_ratio: achieved_gflops / matmul_gflops,
        allocations_per_step: crate::alloc_count::installed()
            .then(|| allocations as f64 / n.max(1) as f64),
        one_thread: alone_secs
            .zip(independent_speedup)
            .map(|(a, independent)| OneThread {
                env_steps_per_s: n as f64 / a,
                speedup: a / secs,
                product,
                independent_speedup: independent,
                of_independent: a / secs / independent,
            }),
    })
}

impl BenchReport {
    /// The human-readable table `opac bench` prints.
    pub fn table(&self) -> String {
        let g = |f: f64| f / 1e9;
        let m = &self.ms;
        let table = format!(
            "{algo} on {env} (obs {od}, act {ad}): hidden {hidden:?}, batch {batch}, {critics} critics, \
             policy delay {d}, {threads} thread(s), {steps} steps after {warmup} warm-up\n\
             env steps/s       {sps:.2}\n\
             ms per step       {step:.2} = act {act:.3} + env step {envs:.3} + sampling {samp:.3} + update {upd:.2}\n\
             ms per update     critic {critic:.2}, target {target:.2}, actor {actor:.2} (every {d}), \
             alpha {alpha:.4}, Polyak {polyak:.3}, other {other:.3}\n\
             GFLOP per step    {per:.3} = target {gt:.3} + critic {gc:.3} + actor {ga:.3} / {d} + act {gact:.5}\n\
             achieved          {ach:.1} GFLOP/s\n\
             matmul {size}^3    {mm:.1} GFLOP/s (median; before {mb:.1}, after {ma:.1})\n\
             ratio             {ratio:.3} of the matmul ceiling",
            algo = self.algo,
            env = self.env,
            od = self.obs_dim,
            ad = self.act_dim,
            hidden = self.hidden,
            batch = self.batch_size,
            critics = self.critics,
            d = self.policy_delay,
            threads = self.threads,
            steps = self.steps,
            warmup = self.warmup,
            sps = self.env_steps_per_s,
            step = self.ms_per_step,
            act = m.act,
            envs = m.env_step,
            samp = m.sampling,
            upd = m.update,
            critic = m.critic,
            target = m.target,
            actor = m.actor,
            alpha = m.alpha,
            polyak = m.polyak,
            other = m.update_other,
            per = g(self.flops.per_step),
            gt = g(self.flops.target),
            gc = g(self.flops.critic),
            ga = g(self.flops.actor),
            gact = g(self.flops.act),
            ach = self.achieved_gflops,
            size = self.matmul_size,
            mm = self.matmul_gflops,
            mb = self.matmul_gflops_before,
            ma = self.matmul_gflops_after,
            ratio = self.ceiling_ratio,
        );
        let allocs = match self.allocations_per_step {
            Some(a) => format!("{a:.1}"),
            None => "not counted (the counting allocator is not installed)".to_string(),
        };
        let alone = match &self.one_thread {
            Some(o) => format!(
                "\none thread        {:.2} env steps/s (rounds interleaved): speed-up {:.2}x\n\
                 independent       {}x{}x{} products, one per thread at once: speed-up {:.2}x \
                 (median of {} rounds); the step's is {:.2} of it",
                o.env_steps_per_s,
                o.speedup,
                o.product.0,
                o.product.1,
                o.product.2,
                o.independent_speedup,
                2 * PRODUCT_ROUNDS,
                o.of_independent
            ),
            None => String::new(),
        };
        format!("{table}{alone}\nheap allocations  {allocs} per step")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opac_hopper_flops_match_a_count_by_hand() {
        // Hopper-v5: obs 11, act 3; critics 14-512-512-1, actor 11-512-512 + 2 heads 512-3.
        let f = StepFlops::new(&Spec::preset(Algo::Opac), 11, 3);
        let pc = (14 * 512 + 512 * 512 + 512) as f64;
        let pa = (11 * 512 + 512 * 512 + 2 * 512 * 3) as f64;
        let n = 256.0;
        assert_eq!(f.target, 2.0 * n * pa + 3.0 * 2.0 * n * pc);
        assert_eq!(f.critic, 3.0 * (6.0 * n * pc - 2.0 * n * 14.0 * 512.0));
        assert_eq!(
            f.actor,
            6.0 * n * pa - 2.0 * n * 11.0 * 512.0 + 4.0 * n * pc
        );
        // The issue's estimate: about 2.2 GFLOP per OPAC step on Hopper.
        assert!((2.0e9..2.3e9).contains(&f.per_step), "{}", f.per_step);
    }

    #[test]
    fn tadd_targets_count_every_history_network() {
        let spec = Spec::preset(Algo::Tadd);
        let f = StepFlops::new(&spec, 11, 3);
        let pc = (14 * 400 + 400 * 300 + 300) as f64;
        let pa = (11 * 400 + 400 * 300 + 300 * 3) as f64;
        let n = spec.batch_size as f64;
        let width = (2 + spec.tadd_k) as f64;
        assert_eq!(f.target, 2.0 * n * pa + width * 2.0 * n * pc);
    }

    #[test]
    fn the_independent_product_is_the_batch_through_the_widest_hidden_layer() {
        assert_eq!(widest_product(&Spec::preset(Algo::Opac)), (256, 512, 512));
        let mut spec = Spec::preset(Algo::Tadd);
        spec.hidden = vec![64, 300, 128];
        assert_eq!(widest_product(&spec), (spec.batch_size, 300, 300));
    }

    /// One figure per round, each a ratio of two positive times; their size is the
    /// machine's, for `opac bench` to report, not for a test to judge.
    #[test]
    fn independent_products_give_one_speed_up_per_round() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let speedups = pool.install(|| independent_product_speedups((16, 24, 8), 3, 2));
        assert_eq!(speedups.len(), 3);
        assert!(
            speedups.iter().all(|s| s.is_finite() && *s > 0.0),
            "{speedups:?}"
        );
    }

    #[test]
    fn median_of_odd_and_even() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
