//! Checking a run before it starts: its configuration ([`check_config`], which gives the
//! [`CheckedRunConfig`] a trainer is built from), its task (a user's own must pass
//! [`crate::envs::check()`]), and the memory its networks, replay buffer and bias
//! measurement need.

use super::error::TrainError;
use crate::agents::engine::Engine;
use crate::agents::replay::ReplayBuffer;
use crate::config::RunConfig;
use crate::envs::Env;

/// The most threads a run may ask for: far more than the products can use, few enough
/// that starting them cannot exhaust the machine.
pub const MAX_THREADS: usize = 1024;

/// A run configuration that passed [`check_config`]; a trainer is built from nothing else.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedRunConfig {
    cfg: RunConfig,
}

impl CheckedRunConfig {
    /// The configuration.
    pub fn config(&self) -> &RunConfig {
        &self.cfg
    }

    /// The configuration, to build a trainer from.
    pub(super) fn into_config(self) -> RunConfig {
        self.cfg
    }
}

/// Checks a run's configuration: the spec, every count, the bias measurement's settings,
/// the task's name (a task that is not one of the crate's own must pass
/// [`crate::envs::check()`]), stored states only for a task that saves them, and the
/// memory its engine and full replay buffer need.
pub fn check_config(cfg: RunConfig) -> Result<CheckedRunConfig, TrainError> {
    check_run(&cfg)?;
    Ok(CheckedRunConfig { cfg })
}

fn check_run(cfg: &RunConfig) -> Result<(), TrainError> {
    cfg.spec.check()?;
    if let Some((what, _)) = cfg.counts().into_iter().find(|(_, v)| *v == 0) {
        return Err(TrainError::Zero { what });
    }
    if cfg.threads > MAX_THREADS {
        return Err(TrainError::TooManyThreads {
            got: cfg.threads,
            max: MAX_THREADS,
        });
    }
    if let Some(b) = &cfg.bias {
        if let Some(field) = b.zero_field() {
            return Err(TrainError::Zero {
                what: bias_field(field),
            });
        }
        if !cfg.store_states {
            return Err(TrainError::BiasNeedsStates);
        }
    }
    let mut env = crate::envs::make(&cfg.env)?;
    if !crate::envs::is_builtin(&cfg.env) {
        crate::envs::check(env.as_mut())?;
    }
    if cfg.store_states && env.state().is_none() {
        return Err(TrainError::TaskSavesNoState {
            task: cfg.env.clone(),
        });
    }
    check_memory(cfg, env.as_ref(), true, cfg.eval_episodes)
}

/// Refuses a configuration whose engine and replay buffer at capacity need more memory
/// than the machine has ([`Engine::memory_estimate`], [`ReplayBuffer::payload_for`]).
/// Without `with_replay`, the engine and `eval_episodes` evaluation episodes alone.
pub(super) fn check_memory(
    cfg: &RunConfig,
    env: &dyn Env,
    with_replay: bool,
    eval_episodes: usize,
) -> Result<(), TrainError> {
    use crate::resources::human_bytes;
    let spec = env.spec();
    let engine = crate::resources::sum([
        Engine::memory_estimate(&cfg.spec, spec.obs_dim, spec.act_dim),
        crate::agents::run::collect::evaluate_memory(eval_episodes),
    ]);
    if !with_replay {
        let what = format!(
            "evaluating {eval_episodes} episodes with the networks of {}",
            cfg.env
        );
        return Ok(crate::resources::check(&what, engine)?);
    }
    let capacity = replay_capacity(cfg);
    let phys = cfg.store_states.then(|| phys_dims(env));
    let replay = ReplayBuffer::payload_for(capacity, spec.obs_dim, spec.act_dim, phys);
    let bias = cfg.bias.as_ref().map_or(0, |b| {
        crate::agents::measure::q_bias::memory_estimate(b, &cfg.spec, spec.obs_dim, spec.act_dim)
    });
    let mut what = format!(
        "this run (networks and optimisers {}, a replay buffer of {capacity} transitions {}",
        human_bytes(engine),
        human_bytes(replay)
    );
    if bias > 0 {
        what += &format!(", the bias measurement {}", human_bytes(bias));
    }
    what += ")";
    crate::resources::check(&what, crate::resources::sum([engine, replay, bias]))?;
    Ok(())
}

/// Transitions the run's buffer holds: the spec's size, or the run's length if smaller.
pub(super) fn replay_capacity(cfg: &RunConfig) -> usize {
    cfg.spec.buffer_size.min(cfg.steps.max(1))
}

/// `(nq, nv)` of the task's physics state (none where it saves none).
pub(super) fn phys_dims(env: &dyn Env) -> (usize, usize) {
    env.state().map_or((0, 0), |s| (s.qpos.len(), s.qvel.len()))
}

/// The `config.json` path of a [`crate::config::BiasConfig`] field.
fn bias_field(field: &'static str) -> &'static str {
    match field {
        "every" => "bias.every",
        "states" => "bias.states",
        "episodes" => "bias.episodes",
        _ => "bias.horizon",
    }
}

/// The engine of `cfg` on its task (whose memory [`check_memory`] has checked).
pub(super) fn build_engine(cfg: &RunConfig, env: &dyn Env) -> Result<Engine, TrainError> {
    let spec = env.spec();
    Engine::new(
        cfg.spec.clone(),
        spec.obs_dim,
        &spec.act_low,
        &spec.act_high,
        cfg.seed,
    )
    .map_err(|e| TrainError::Engine { step: 0, source: e })
}
