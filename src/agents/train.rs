//! The training loop: collect, train, evaluate, log, checkpoint (Algorithm 1's outer
//! loop, Sec. 8.1's protocol).
//!
//! A run folder holds:
//! - `config.json`: the [`RunConfig`] (every resolved hyper-parameter, the task, the
//!   seed, the step budget, the crate version);
//! - `eval.csv`: `step,mean,std,min,max` of the undiscounted returns of the
//!   deterministic policy over `eval_episodes` episodes (the same episode seeds at
//!   every evaluation);
//! - `train.csv`: `step,critic_loss,actor_loss,alpha,mean_q,entropy`, means over the
//!   updates of each `log_every` steps (`NaN` where a quantity does not apply);
//! - `bias.csv` with `--bias-every` (see [`super::bias`]), one row per measured state;
//! - `checkpoint/` (see [`super::checkpoint`]), `status.json`, `curve.png`.
//!
//! Every source of randomness is a seeded ChaCha8 generator that the checkpoint holds,
//! episodes are reset with seeds derived from (seed, episode index), and the
//! environment's physics state is checkpointed mid-episode, so a run stopped and resumed
//! writes the same files as one left alone (same machine and thread count).

use super::checkpoint::{self, CheckpointError};
use super::engine::{Engine, EngineError, Metrics};
use super::replay::{Batch, ReplayBuffer};
use super::spec::Spec;
use crate::envs::{Env, EnvError, PhysState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

pub const EVAL_HEADER: &str = "step,mean,std,min,max";
pub const TRAIN_HEADER: &str = "step,critic_loss,actor_loss,alpha,mean_q,entropy";

/// Why a run could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Spec(#[from] super::spec::SpecError),
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("{what} must be at least 1, got 0")]
    Zero { what: &'static str },
    #[error("{0} already holds a run; pass --resume {0} to continue it or --force to replace it")]
    RunExists(PathBuf),
    #[error("{0} holds no run (no config.json)")]
    NoRun(PathBuf),
    #[error("config {path} is unreadable: {reason}")]
    BadConfig { path: PathBuf, reason: String },
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("training diverged at step {step}: {source}; the last good checkpoint is kept")]
    Diverged { step: usize, source: EngineError },
    #[error("training failed at step {step}: {source}")]
    Engine { step: usize, source: EngineError },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("plotting {0}")]
    Plot(#[from] crate::plot::PlotError),
    #[error("the bias measurement rolls out from stored physics states: it needs store_states (--store-states)")]
    BiasNeedsStates,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Everything a run needs, as `config.json` stores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub env: String,
    pub seed: u64,
    pub steps: usize,
    pub eval_every: usize,
    pub eval_episodes: usize,
    pub checkpoint_every: usize,
    pub log_every: usize,
    pub threads: usize,
    /// Keep each transition's physics state in the replay buffer.
    pub store_states: bool,
    #[serde(flatten)]
    pub spec: Spec,
    pub crate_version: String,
    /// Figure 2's bias measurement (`bias.csv`), when asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bias: Option<super::bias::BiasConfig>,
}

impl RunConfig {
    pub fn new(env: &str, spec: Spec, seed: u64, steps: usize) -> RunConfig {
        RunConfig {
            env: env.to_string(),
            seed,
            steps,
            eval_every: 5_000,
            eval_episodes: 50,
            checkpoint_every: 10_000,
            log_every: 1_000,
            threads: 1,
            store_states: false,
            spec,
            crate_version: env!("CARGO_PKG_VERSION").to_string(),
            bias: None,
        }
    }

    pub fn check(&self) -> Result<(), TrainError> {
        self.spec.check()?;
        for (what, v) in [
            ("--steps", self.steps),
            ("--eval-every", self.eval_every),
            ("--eval-episodes", self.eval_episodes),
            ("--checkpoint-every", self.checkpoint_every),
            ("--log-every", self.log_every),
            ("--threads", self.threads),
        ] {
            if v == 0 {
                return Err(TrainError::Zero { what });
            }
        }
        if let Some(b) = &self.bias {
            if let Some(what) = b.zero_flag() {
                return Err(TrainError::Zero { what });
            }
            if !self.store_states {
                return Err(TrainError::BiasNeedsStates);
            }
        }
        crate::envs::make(&self.env)?;
        Ok(())
    }

    pub fn read(dir: &Path) -> Result<RunConfig, TrainError> {
        let path = dir.join("config.json");
        if !path.exists() {
            return Err(TrainError::NoRun(dir.to_path_buf()));
        }
        let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
        serde_json::from_str(&text).map_err(|e| TrainError::BadConfig {
            path,
            reason: e.to_string(),
        })
    }
}

/// The seed of training episode `episode` (episodes are reset with `Some(seed)`, so no
/// environment generator needs checkpointing).
pub fn episode_seed(seed: u64, episode: u64) -> u64 {
    splitmix(seed ^ splitmix(episode.wrapping_add(0x7261_696e)))
}

/// The seed of evaluation episode `i`; the same at every evaluation.
pub fn eval_seed(seed: u64, i: u64) -> u64 {
    splitmix(seed ^ splitmix(i.wrapping_add(0x6576_616c_0000)))
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Summary of one evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalStats {
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
}

/// Undiscounted returns of the deterministic policy over `episodes` episodes seeded by
/// [`eval_seed`] (Sec. 8.1: the mean action, no noise).
pub fn evaluate(
    engine: &Engine,
    env: &mut dyn Env,
    episodes: usize,
    seed: u64,
) -> Result<EvalStats, EnvError> {
    let mut obs = vec![0.0; env.spec().obs_dim];
    let mut returns = Vec::with_capacity(episodes);
    for i in 0..episodes {
        env.reset(Some(eval_seed(seed, i as u64)), &mut obs);
        let mut ret = 0.0;
        loop {
            let a = engine.act_deterministic(&obs);
            let s = env.step(&a, &mut obs)?;
            ret += s.reward;
            if s.terminated || s.truncated {
                break;
            }
        }
        returns.push(ret);
    }
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Ok(EvalStats {
        mean,
        std: var.sqrt(),
        min: returns.iter().copied().fold(f64::INFINITY, f64::min),
        max: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}

/// Sums over the updates of one `log_every` window.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Window {
    updates: u64,
    critic_loss: f64,
    actor_updates: u64,
    actor_loss: f64,
    entropy_updates: u64,
    entropy: f64,
    alpha: f64,
    mean_q: f64,
}

impl Window {
    fn add(&mut self, m: &Metrics) {
        self.updates += 1;
        self.critic_loss += m.critic_loss as f64;
        self.mean_q += m.mean_q as f64;
        self.alpha = m.alpha as f64;
        if let Some(a) = m.actor_loss {
            self.actor_updates += 1;
            self.actor_loss += a as f64;
        }
        if let Some(e) = m.entropy {
            self.entropy_updates += 1;
            self.entropy += e as f64;
        }
    }

    fn row(&self, step: usize, soft: bool) -> String {
        let mean = |s: f64, n: u64| if n == 0 { f64::NAN } else { s / n as f64 };
        let alpha = if soft { self.alpha } else { f64::NAN };
        format!(
            "{step},{},{},{},{},{}",
            mean(self.critic_loss, self.updates),
            mean(self.actor_loss, self.actor_updates),
            alpha,
            mean(self.mean_q, self.updates),
            mean(self.entropy, self.entropy_updates)
        )
    }
}

/// The loop's state besides engine and replay, as checkpoints store it.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct LoopState {
    collect_rng: ChaCha8Rng,
    replay_rng: ChaCha8Rng,
    episode: u64,
    obs: Vec<f64>,
    env_state: PhysState,
    env_elapsed: usize,
    window: Window,
}

/// What [`Trainer::run`] should do besides training.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Stop after this step without the final checkpoint, as if killed (for tests of
    /// resumption).
    pub stop_after: Option<usize>,
}

/// One run: engine, replay buffer, environments and bookkeeping.
pub struct Trainer {
    pub cfg: RunConfig,
    pub out: PathBuf,
    pub engine: Engine,
    pub replay: ReplayBuffer,
    env: Box<dyn Env>,
    eval_env: Box<dyn Env>,
    collect_rng: ChaCha8Rng,
    replay_rng: ChaCha8Rng,
    /// Environment steps done.
    pub step: usize,
    episode: u64,
    obs: Vec<f64>,
    window: Window,
    batch: Batch,
    last_eval: Option<EvalStats>,
}

impl Trainer {
    fn build(cfg: RunConfig, out: &Path) -> Result<Trainer, TrainError> {
        cfg.check()?;
        let env = crate::envs::make(&cfg.env)?;
        let eval_env = crate::envs::make(&cfg.env)?;
        let spec = env.spec().clone();
        let engine = Engine::new(
            cfg.spec.clone(),
            spec.obs_dim,
            &spec.act_low,
            &spec.act_high,
            cfg.seed,
        )
        .map_err(|e| TrainError::Engine { step: 0, source: e })?;
        let phys = cfg.store_states.then(|| {
            let s = env.state();
            (s.qpos.len(), s.qvel.len())
        });
        let capacity = cfg.spec.buffer_size.min(cfg.steps.max(1));
        let replay = ReplayBuffer::new(capacity, spec.obs_dim, spec.act_dim, phys);
        let mut t = Trainer {
            out: out.to_path_buf(),
            engine,
            replay,
            env,
            eval_env,
            collect_rng: ChaCha8Rng::seed_from_u64(splitmix(cfg.seed ^ 0x0c01_1ec7)),
            replay_rng: ChaCha8Rng::seed_from_u64(splitmix(cfg.seed ^ 0x004e_91a7)),
            step: 0,
            episode: 0,
            obs: vec![0.0; spec.obs_dim],
            window: Window::default(),
            batch: Batch::default(),
            last_eval: None,
            cfg,
        };
        t.env.reset(Some(episode_seed(t.cfg.seed, 0)), &mut t.obs);
        Ok(t)
    }

    /// Starts a new run in `out`. An existing run there is refused unless `force`, which
    /// removes the run's files (only those) first.
    pub fn create(cfg: RunConfig, out: &Path, force: bool) -> Result<Trainer, TrainError> {
        cfg.check()?;
        if out.join("config.json").exists() || out.join("checkpoint").exists() {
            if !force {
                return Err(TrainError::RunExists(out.to_path_buf()));
            }
            for f in [
                "config.json",
                "eval.csv",
                "train.csv",
                "status.json",
                "curve.png",
                super::bias::BIAS_FILE,
            ] {
                let p = out.join(f);
                if p.exists() {
                    std::fs::remove_file(&p).map_err(io_err(&p))?;
                }
            }
            let ck = out.join("checkpoint");
            if ck.exists() {
                std::fs::remove_dir_all(&ck).map_err(io_err(&ck))?;
            }
        }
        let t = Trainer::build(cfg, out)?;
        std::fs::create_dir_all(out).map_err(io_err(out))?;
        let json = serde_json::to_string_pretty(&t.cfg).expect("config serialises");
        checkpoint::write_atomic(&out.join("config.json"), json.as_bytes())?;
        for (f, header) in [("eval.csv", EVAL_HEADER), ("train.csv", TRAIN_HEADER)] {
            let p = out.join(f);
            std::fs::write(&p, format!("{header}\n")).map_err(io_err(&p))?;
        }
        if t.cfg.bias.is_some() {
            let p = out.join(super::bias::BIAS_FILE);
            let header = super::bias::BIAS_HEADER;
            std::fs::write(&p, format!("{header}\n")).map_err(io_err(&p))?;
        }
        t.write_status("running")?;
        Ok(t)
    }

    /// Re-opens the run in `out` at its last checkpoint, dropping log rows written after
    /// it, so that going on reproduces an uninterrupted run.
    pub fn resume(out: &Path) -> Result<Trainer, TrainError> {
        let cfg = RunConfig::read(out)?;
        let mut t = Trainer::build(cfg, out)?;
        let (step, run) = checkpoint::load(&out.join("checkpoint"), &mut t.engine, &mut t.replay)?;
        let ck = out.join("checkpoint");
        let state: LoopState =
            serde_json::from_value(run).map_err(|e| CheckpointError::Corrupt {
                path: ck.join("meta.json"),
                reason: e.to_string(),
            })?;
        t.step = step;
        t.collect_rng = state.collect_rng;
        t.replay_rng = state.replay_rng;
        t.episode = state.episode;
        t.window = state.window;
        let mut scratch = vec![0.0; t.obs.len()];
        t.env.set_state(&state.env_state, &mut scratch)?;
        t.env.set_elapsed_steps(state.env_elapsed);
        t.obs = state.obs;
        for f in ["eval.csv", "train.csv"] {
            truncate_log(&out.join(f), step)?;
        }
        if t.cfg.bias.is_some() {
            truncate_log(&out.join(super::bias::BIAS_FILE), step)?;
        }
        t.last_eval = last_eval(&out.join("eval.csv"));
        Ok(t)
    }

    fn write_status(&self, state: &str) -> Result<(), TrainError> {
        let json = serde_json::json!({
            "state": state,
            "step": self.step,
            "total_steps": self.cfg.steps,
        });
        checkpoint::write_atomic(&self.out.join("status.json"), json.to_string().as_bytes())?;
        Ok(())
    }

    fn checkpoint(&self) -> Result<(), TrainError> {
        if !self.engine.params_finite() {
            return Err(TrainError::Diverged {
                step: self.step,
                source: EngineError::Diverged {
                    what: "parameter",
                    update: self.engine.updates,
                },
            });
        }
        let state = LoopState {
            collect_rng: self.collect_rng.clone(),
            replay_rng: self.replay_rng.clone(),
            episode: self.episode,
            obs: self.obs.clone(),
            env_state: self.env.state(),
            env_elapsed: self.env.elapsed_steps(),
            window: self.window.clone(),
        };
        let run = serde_json::to_value(&state).expect("loop state serialises");
        checkpoint::save(
            &self.out.join("checkpoint"),
            self.step,
            &self.engine,
            &self.replay,
            run,
        )?;
        self.write_status("running")
    }

    fn append(&self, file: &str, row: &str) -> Result<(), TrainError> {
        let p = self.out.join(file);
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&p)
            .map_err(io_err(&p))?;
        writeln!(f, "{row}").map_err(io_err(&p))
    }

    /// One environment step and, from `learning_starts` on and once a batch fits, one
    /// update.
    fn step_once(&mut self) -> Result<(), TrainError> {
        let step = self.step + 1;
        let spec = self.env.spec().clone();
        let action: Vec<f64> = if step <= self.cfg.spec.random_steps {
            (0..spec.act_dim)
                .map(|j| {
                    self.collect_rng
                        .gen_range(spec.act_low[j]..=spec.act_high[j])
                })
                .collect()
        } else {
            self.engine.act(&self.obs, &mut self.collect_rng)
        };
        let phys = self.cfg.store_states.then(|| self.env.state());
        let mut next = vec![0.0; spec.obs_dim];
        let s = self.env.step(&action, &mut next)?;
        self.replay.push(
            &self.obs,
            &action,
            s.reward,
            &next,
            s.terminated,
            s.truncated,
            phys.as_ref()
                .map(|p| (p.qpos.as_slice(), p.qvel.as_slice())),
        );
        if s.terminated || s.truncated {
            self.episode += 1;
            self.env
                .reset(Some(episode_seed(self.cfg.seed, self.episode)), &mut next);
        }
        self.obs = next;
        self.step = step;

        if step > self.cfg.spec.learning_starts && self.replay.len() >= self.cfg.spec.batch_size {
            self.replay.sample_into(
                self.cfg.spec.batch_size,
                &mut self.replay_rng,
                &mut self.batch,
            );
            let m = self.engine.update(&self.batch).map_err(|e| match e {
                EngineError::Diverged { .. } => TrainError::Diverged { step, source: e },
                other => TrainError::Engine {
                    step,
                    source: other,
                },
            })?;
            self.window.add(&m);
        }
        Ok(())
    }

    /// Trains to `cfg.steps`, evaluating, logging and checkpointing on the way; returns
    /// the last evaluation.
    pub fn run(&mut self, opts: &RunOptions) -> Result<Option<EvalStats>, TrainError> {
        let total = self.cfg.steps;
        let bar = opts.progress.then(|| {
            let b = indicatif::ProgressBar::new(total as u64);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30} {pos}/{len} steps  {per_sec}  ETA {eta}  {msg}",
                )
                .expect("valid template"),
            );
            b.set_position(self.step as u64);
            b.reset_eta();
            b
        });
        let soft =
            self.cfg.spec.entropy && self.cfg.spec.policy == super::spec::PolicyKind::Gaussian;
        while self.step < total {
            self.step_once()?;
            let step = self.step;
            if step % self.cfg.log_every == 0 && self.window.updates > 0 {
                self.append("train.csv", &self.window.row(step, soft))?;
                self.window = Window::default();
            } else if step % self.cfg.log_every == 0 {
                self.window = Window::default();
            }
            if step % self.cfg.eval_every == 0 || step == total {
                let e = evaluate(
                    &self.engine,
                    self.eval_env.as_mut(),
                    self.cfg.eval_episodes,
                    self.cfg.seed,
                )?;
                self.append(
                    "eval.csv",
                    &format!("{step},{},{},{},{}", e.mean, e.std, e.min, e.max),
                )?;
                self.last_eval = Some(e);
                self.plot()?;
            }
            self.measure_bias()?;
            if let Some(b) = &bar {
                b.set_position(step as u64);
                if let Some(e) = &self.last_eval {
                    b.set_message(format!("eval {:.1} ± {:.1}", e.mean, e.std));
                }
            }
            if opts.stop_after == Some(step) {
                return Ok(self.last_eval);
            }
            if step % self.cfg.checkpoint_every == 0 && step != total {
                self.checkpoint()?;
            }
        }
        if let Some(b) = bar {
            b.finish();
        }
        self.checkpoint()?;
        self.write_status("finished")?;
        self.plot()?;
        Ok(self.last_eval)
    }

    /// Draws `curve.png` from `eval.csv` (mean with a one-std band).
    pub fn plot(&self) -> Result<(), TrainError> {
        plot_curve(
            &self.out,
            &format!(
                "{} on {} (seed {})",
                self.cfg.spec.algo, self.cfg.env, self.cfg.seed
            ),
        )
    }
}

/// Reads `eval.csv` rows as `(step, stats)`.
pub fn read_eval(path: &Path) -> Vec<(usize, EvalStats)> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Vec::new();
    };
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            if v.len() != 5 {
                return None;
            }
            let f = |i: usize| v[i].parse::<f64>().ok();
            Some((
                v[0].parse().ok()?,
                EvalStats {
                    mean: f(1)?,
                    std: f(2)?,
                    min: f(3)?,
                    max: f(4)?,
                },
            ))
        })
        .collect()
}

fn last_eval(path: &Path) -> Option<EvalStats> {
    read_eval(path).last().map(|(_, e)| *e)
}

/// Keeps the header and rows with step <= `step`.
fn truncate_log(path: &Path, step: usize) -> Result<(), TrainError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let keep = i == 0
            || line
                .split(',')
                .next()
                .and_then(|s| s.parse::<usize>().ok())
                .is_some_and(|s| s <= step);
        if keep {
            out.push_str(line);
            out.push('\n');
        }
    }
    checkpoint::write_atomic(path, out.as_bytes())?;
    Ok(())
}

/// `curve.png` of a run folder: the evaluation mean against steps, shaded +- one std.
pub fn plot_curve(out: &Path, title: &str) -> Result<(), TrainError> {
    let rows = read_eval(&out.join("eval.csv"));
    if rows.is_empty() {
        return Ok(());
    }
    let x: Vec<f64> = rows.iter().map(|(s, _)| *s as f64).collect();
    let y: Vec<f64> = rows.iter().map(|(_, e)| e.mean).collect();
    let lo: Vec<f64> = rows.iter().map(|(_, e)| e.mean - e.std).collect();
    let hi: Vec<f64> = rows.iter().map(|(_, e)| e.mean + e.std).collect();
    let series = crate::plot::Series::new("evaluation return", x, y)
        .with_band(lo, hi)
        .with_markers();
    crate::plot::line_chart(
        &out.join("curve.png"),
        &crate::plot::Chart {
            title,
            x_label: "environment steps",
            y_label: "undiscounted return (deterministic policy)",
            log_y: false,
        },
        &[series],
    )?;
    Ok(())
}

/// Loads the policy of a saved run (its last checkpoint) and evaluates it.
pub fn evaluate_run(
    dir: &Path,
    episodes: usize,
    seed: Option<u64>,
) -> Result<(usize, EvalStats), TrainError> {
    if episodes == 0 {
        return Err(TrainError::Zero { what: "--episodes" });
    }
    let cfg = RunConfig::read(dir)?;
    let seed = seed.unwrap_or(cfg.seed);
    let mut t = Trainer::build(cfg, dir)?;
    let (step, _) = checkpoint::load(&dir.join("checkpoint"), &mut t.engine, &mut t.replay)?;
    let stats = evaluate(&t.engine, t.eval_env.as_mut(), episodes, seed)?;
    Ok((step, stats))
}

impl Trainer {
    /// Figure 2's measurement at this step, when due: rows appended to `bias.csv`.
    fn measure_bias(&self) -> Result<(), TrainError> {
        let Some(b) = &self.cfg.bias else {
            return Ok(());
        };
        if self.step % b.every != 0 {
            return Ok(());
        }
        let rows = super::bias::measure(
            &self.engine,
            &self.replay,
            &self.cfg.env,
            b,
            self.cfg.seed,
            self.step,
        )?;
        for r in rows {
            self.append(super::bias::BIAS_FILE, &r.csv())?;
        }
        Ok(())
    }
}
