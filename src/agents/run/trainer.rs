//! The training loop: collect, train, evaluate, log, checkpoint (Algorithm 1's outer
//! loop, Sec. 8.1's protocol). Each step is [`Trainer::train_step`]: one
//! [`Collector::step`] and, once due, one [`Engine::update`]. The files it leaves are
//! those of the run-folder contract ([`crate::run_folder`]), written through it.
//!
//! Every source of randomness is a seeded ChaCha8 generator that the checkpoint holds,
//! episodes are reset with seeds derived from (seed, episode index), and the
//! environment's physics state is checkpointed mid-episode, so a run stopped and resumed
//! writes the same files as one left alone (same machine and thread count).

use crate::agents::engine::{Engine, EngineError, PhaseTimes};
use crate::agents::replay::{Batch, ReplayBuffer};
use crate::agents::run::checkpoint::{self, CheckpointError};
use crate::agents::run::collect::{
    evaluate, splitmix, Behaviour, CollectTimes, Collector, CollectorState, EpisodeEnd,
};
pub use crate::agents::run::error::TrainError;
use crate::agents::run::logs::CsvLogs;
use crate::agents::run::observe::{ObserveError, Observer};
pub use crate::agents::run::policy::{evaluate_run, load_policy};
use crate::agents::run::validate::{build_engine, phys_dims, replay_capacity};
pub use crate::agents::run::validate::{check_config, CheckedRunConfig, MAX_THREADS};
use crate::agents::run::window::Window;
use crate::config::{EvalStats, PolicyKind, RunConfig};
use crate::envs::Env;
use crate::run_folder::{
    self, BiasRow, EvalRow, LogRow, RunFolderError, State, Status, Stretch, TrainRow,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Takes the run folder's [`run_folder::LOCK`], or says which trainer holds it.
fn lock(out: &Path) -> Result<run_folder::FolderLock, TrainError> {
    match run_folder::FolderLock::acquire(&out.join(run_folder::LOCK)) {
        Ok(lock) => Ok(lock),
        Err(run_folder::LockError::Held { path, holder }) => {
            Err(TrainError::Locked { path, holder })
        }
        Err(run_folder::LockError::Io(e)) => Err(e.into()),
    }
}

/// The loop's state besides engine and replay, as checkpoints store it.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct LoopState {
    collect_rng: ChaCha8Rng,
    replay_rng: ChaCha8Rng,
    #[serde(flatten)]
    collector: CollectorState,
    window: Window,
}

/// What [`Trainer::run`] should do besides training (its observers, [`Trainer::observe`],
/// watch it).
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop after this step without the final checkpoint, as if killed (for tests of
    /// resumption).
    pub stop_after: Option<usize>,
}

/// Wall time of the training steps, by part, summed over [`Trainer::train_step`]s. The
/// parts are consecutive intervals of each step, so they add up to `total`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepTimes {
    /// The steps, whole.
    pub total: Duration,
    /// Acting and stepping the environment.
    pub collect: CollectTimes,
    /// Sampling the batches.
    pub sampling: Duration,
    /// The updates, whole.
    pub update: Duration,
    /// The updates, by phase.
    pub phases: PhaseTimes,
}

/// One run: engine, replay buffer, environments and bookkeeping.
pub struct Trainer {
    cfg: RunConfig,
    /// Held while the trainer writes its folder (none in memory).
    _lock: Option<run_folder::FolderLock>,
    /// The run folder; `None` in memory.
    out: Option<PathBuf>,
    engine: Engine,
    replay: ReplayBuffer,
    collector: Collector,
    eval_env: Box<dyn Env>,
    collect_rng: ChaCha8Rng,
    replay_rng: ChaCha8Rng,
    step: usize,
    window: Window,
    batch: Batch,
    last_eval: Option<EvalStats>,
    times: StepTimes,
    /// `status.json`'s record of the binaries and machines that trained the run.
    trained_by: Vec<Stretch>,
    /// The steps at which a resume restarted the interrupted episode (`status.json`).
    episode_restarts: Vec<u64>,
    /// The episode the last step ended, until the loop has reported it.
    ended: Option<EpisodeEnd>,
    observers: Vec<Box<dyn Observer>>,
    /// When this process started or resumed the run, and at which step.
    started: (Instant, usize),
}

impl Trainer {
    /// The run's engine, replay buffer and environments, in memory: no file is read or
    /// written, and [`Trainer::run`] trains, evaluates and tells its observers only.
    /// [`Trainer::create`] and [`Trainer::resume`] give it a folder; `opac bench` times
    /// its [`Trainer::train_step`] as it is.
    pub fn in_memory(cfg: RunConfig) -> Result<Trainer, TrainError> {
        Trainer::build(check_config(cfg)?, None, None)
    }

    fn build(
        checked: CheckedRunConfig,
        out: Option<&Path>,
        lock: Option<run_folder::FolderLock>,
    ) -> Result<Trainer, TrainError> {
        let cfg = checked.into_config();
        let env = crate::envs::make(&cfg.env)?;
        let eval_env = crate::envs::make(&cfg.env)?;
        let engine = build_engine(&cfg, env.as_ref())?;
        let phys = cfg.store_states.then(|| phys_dims(env.as_ref()));
        let spec = env.spec();
        let replay = ReplayBuffer::new(replay_capacity(&cfg), spec.obs_dim, spec.act_dim, phys);
        Ok(Trainer {
            _lock: lock,
            out: out.map(Path::to_path_buf),
            engine,
            replay,
            collector: Collector::new(env, cfg.seed),
            eval_env,
            collect_rng: ChaCha8Rng::seed_from_u64(splitmix(cfg.seed ^ 0x0c01_1ec7)),
            replay_rng: ChaCha8Rng::seed_from_u64(splitmix(cfg.seed ^ 0x004e_91a7)),
            step: 0,
            window: Window::default(),
            batch: Batch::default(),
            last_eval: None,
            times: StepTimes::default(),
            trained_by: vec![Stretch::this_process(0)],
            episode_restarts: Vec::new(),
            ended: None,
            // A run folder's CSV logs and curve are its first observer, so that what the
            // others hear is on disk first.
            observers: out
                .map(|dir| {
                    let title = format!("{} on {} (seed {})", cfg.spec.algo, cfg.env, cfg.seed);
                    vec![Box::new(CsvLogs::new(dir, title)) as Box<dyn Observer>]
                })
                .unwrap_or_default(),
            started: (Instant::now(), 0),
            cfg,
        })
    }

    /// Starts a new run in `out`. An existing run there is refused unless `force`, which
    /// removes the run's files (only those) first. The folder's lock is taken first and
    /// held for the trainer's life, so a live run is never replaced or joined.
    pub fn create(cfg: RunConfig, out: &Path, force: bool) -> Result<Trainer, TrainError> {
        Trainer::create_checked(check_config(cfg)?, out, force)
    }

    /// [`Trainer::create`] of a configuration checked already.
    pub fn create_checked(
        cfg: CheckedRunConfig,
        out: &Path,
        force: bool,
    ) -> Result<Trainer, TrainError> {
        std::fs::create_dir_all(out).map_err(|source| RunFolderError::Io {
            path: out.to_path_buf(),
            source,
        })?;
        let lock = lock(out)?;
        if run_folder::holds_run(out) {
            if !force {
                return Err(TrainError::RunExists(out.to_path_buf()));
            }
            run_folder::remove_run(out)?;
        }
        let t = Trainer::build(cfg, Some(out), Some(lock))?;
        t.cfg.write(out)?;
        run_folder::start_log::<EvalRow>(out)?;
        run_folder::start_log::<TrainRow>(out)?;
        if t.cfg.bias.is_some() {
            run_folder::start_log::<BiasRow>(out)?;
        }
        t.write_status(State::Running)?;
        Ok(t)
    }

    /// Re-opens the run in `out` at its last checkpoint, dropping log rows written after
    /// it, so that going on reproduces an uninterrupted run.
    pub fn resume(out: &Path) -> Result<Trainer, TrainError> {
        let cfg = check_config(RunConfig::read(out)?)?;
        let lock = lock(out)?;
        let mut t = Trainer::build(cfg, Some(out), Some(lock))?;
        let ck = out.join(run_folder::CHECKPOINT);
        let (step, run) = checkpoint::load(&ck, &mut t.engine, &mut t.replay)?;
        let state: LoopState =
            serde_json::from_value(run).map_err(|e| CheckpointError::Corrupt {
                path: ck.join(run_folder::CHECKPOINT_META),
                reason: e.to_string(),
            })?;
        t.step = step;
        t.started = (Instant::now(), step);
        let recorded = Status::read(out)?.map(|s| s.trained_by);
        t.trained_by = Stretch::resumed(recorded.unwrap_or_default(), step as u64);
        t.collect_rng = state.collect_rng;
        t.replay_rng = state.replay_rng;
        t.window = state.window;
        let restarted = t.collector.restore(state.collector)?;
        let recorded_restarts = Status::read(out)?.map(|s| s.episode_restarts);
        t.episode_restarts = recorded_restarts.unwrap_or_default();
        t.episode_restarts.retain(|&s| s <= step as u64);
        if restarted {
            t.episode_restarts.push(step as u64);
        }
        run_folder::truncate_log(out, EvalRow::FILE, step as u64)?;
        run_folder::truncate_log(out, TrainRow::FILE, step as u64)?;
        if t.cfg.bias.is_some() {
            run_folder::truncate_log(out, BiasRow::FILE, step as u64)?;
        }
        t.last_eval = run_folder::read_eval(out)?.last().map(EvalRow::stats);
        Ok(t)
    }

    /// Adds an observer: from the next step on it hears the run's episodes, update
    /// metrics, evaluations and checkpoints.
    pub fn observe(&mut self, observer: Box<dyn Observer>) {
        self.observers.push(observer);
    }

    fn notify(
        &mut self,
        mut event: impl FnMut(&mut dyn Observer) -> Result<(), ObserveError>,
    ) -> Result<(), TrainError> {
        let step = self.step;
        for o in &mut self.observers {
            event(o.as_mut()).map_err(|source| TrainError::Observer { step, source })?;
        }
        Ok(())
    }

    /// The run's configuration.
    pub fn config(&self) -> &RunConfig {
        &self.cfg
    }

    /// The engine being trained.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// Replaces the replay buffer (`opac bench` fills one with random transitions so
    /// that updates run from the first step).
    pub fn set_replay(&mut self, replay: ReplayBuffer) {
        self.replay = replay;
    }

    /// Environment steps done.
    pub fn step(&self) -> usize {
        self.step
    }

    /// The wall time of the steps so far, by part.
    pub fn times(&self) -> StepTimes {
        self.times
    }

    fn write_status(&self, state: State) -> Result<(), TrainError> {
        let Some(out) = &self.out else {
            return Ok(());
        };
        Status {
            state,
            step: self.step as u64,
            total_steps: self.cfg.steps as u64,
            trained_by: self.trained_by.clone(),
            episode_restarts: self.episode_restarts.clone(),
        }
        .write(out)?;
        Ok(())
    }

    fn checkpoint(&mut self) -> Result<(), TrainError> {
        let step = self.step;
        self.notify(|o| o.checkpoint(step))?;
        if !self.engine.params_finite() {
            return Err(TrainError::Diverged {
                step: self.step,
                source: EngineError::Diverged {
                    what: "parameter",
                    update: self.engine.updates(),
                },
            });
        }
        let state = LoopState {
            collect_rng: self.collect_rng.clone(),
            replay_rng: self.replay_rng.clone(),
            collector: self.collector.state(),
            window: self.window.clone(),
        };
        let run = serde_json::to_value(&state).expect("loop state serialises");
        if let Some(out) = &self.out {
            checkpoint::save(
                &out.join(run_folder::CHECKPOINT),
                self.step,
                &self.engine,
                &self.replay,
                run,
            )?;
        }
        self.write_status(State::Running)
    }

    /// One training step: one [`Collector::step`] (uniform actions for the first
    /// `random_steps`, then the engine's exploring policy) and, after `learning_starts`
    /// and once the buffer holds a batch, one [`Engine::update`] on a uniform batch.
    pub fn train_step(&mut self) -> Result<(), TrainError> {
        let start = Instant::now();
        let step = self.step + 1;
        let behaviour = if step <= self.cfg.spec.random_steps {
            Behaviour::Uniform
        } else {
            Behaviour::Policy(&self.engine)
        };
        let collected = self
            .collector
            .step(behaviour, &mut self.collect_rng, &mut self.replay)?;
        self.step = step;
        self.ended = collected.episode;
        let mut end = Instant::now();
        self.times.collect.act += collected.acted - start;
        self.times.collect.env_step += end - collected.acted;

        if step > self.cfg.spec.learning_starts && self.replay.len() >= self.cfg.spec.batch_size {
            let collected_end = end;
            self.replay.sample_into(
                self.cfg.spec.batch_size,
                &mut self.replay_rng,
                &mut self.batch,
            );
            let sampled = Instant::now();
            let m = self
                .engine
                .update_timed(&self.batch, &mut self.times.phases)
                .map_err(|e| match e {
                    EngineError::Diverged { .. } => TrainError::Diverged { step, source: e },
                    other => TrainError::Engine {
                        step,
                        source: other,
                    },
                })?;
            end = Instant::now();
            self.times.sampling += sampled - collected_end;
            self.times.update += end - sampled;
            self.window.add(&m);
        }
        self.times.total += end - start;
        Ok(())
    }

    /// Trains to `cfg.steps`, evaluating, logging and checkpointing on the way; returns
    /// the last evaluation.
    pub fn run(&mut self, opts: &RunOptions) -> Result<Option<EvalStats>, TrainError> {
        let total = self.cfg.steps;
        let first = self.step;
        self.notify(|o| o.start(first, total))?;
        let soft = self.cfg.spec.entropy && self.cfg.spec.policy == PolicyKind::Gaussian;
        while self.step < total {
            self.train_step()?;
            let step = self.step;
            if let Some(episode) = self.ended.take() {
                self.notify(|o| o.episode(step, &episode))?;
            }
            if step.is_multiple_of(self.cfg.log_every) {
                if self.window.updates > 0 {
                    let row = self.window.row(step, soft);
                    let (since, from) = self.started;
                    let sps = (step - from) as f64 / since.elapsed().as_secs_f64();
                    self.notify(|o| o.train(&row, sps))?;
                }
                self.window = Window::default();
            }
            if step.is_multiple_of(self.cfg.eval_every) || step == total {
                let e = evaluate(
                    &self.engine,
                    self.eval_env.as_mut(),
                    self.cfg.eval_episodes,
                    self.cfg.seed,
                    &crate::progress::Silent,
                )?;
                self.notify(|o| o.eval(step, &e))?;
                self.last_eval = Some(e);
            }
            self.measure_bias()?;
            self.notify(|o| o.step(step))?;
            if opts.stop_after == Some(step) {
                return Ok(self.last_eval);
            }
            if step.is_multiple_of(self.cfg.checkpoint_every) && step != total {
                self.checkpoint()?;
            }
        }
        self.checkpoint()?;
        self.write_status(State::Finished)?;
        self.notify(|o| o.finish(total))?;
        Ok(self.last_eval)
    }

    /// Figure 2's measurement at this step, when due, told to the observers (the run
    /// folder's logs append it to `bias.csv`).
    fn measure_bias(&mut self) -> Result<(), TrainError> {
        let Some(b) = &self.cfg.bias else {
            return Ok(());
        };
        if !self.step.is_multiple_of(b.every) {
            return Ok(());
        }
        let rows = crate::agents::measure::q_bias::measure(
            &self.engine,
            &self.replay,
            &self.cfg.env,
            b,
            self.cfg.seed,
            self.step,
        )?;
        let step = self.step;
        self.notify(|o| o.bias(step, &rows))
    }
}
