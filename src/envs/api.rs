//! The environment interface every task implements: Gymnasium's `reset(seed)` and
//! `step(action)`, with `terminated` (the task ended) apart from `truncated` (the time
//! limit cut it), and saved physics states.

use serde::{Deserialize, Serialize};

/// Static facts about a task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EnvSpec {
    /// Gymnasium's id, e.g. `Hopper-v5`.
    pub name: String,
    /// The observation's length.
    pub obs_dim: usize,
    /// The action's length.
    pub act_dim: usize,
    /// The lower bound of each action entry.
    pub act_low: Vec<f64>,
    /// The upper bound of each action entry.
    pub act_high: Vec<f64>,
    /// The time limit, reported as truncation.
    pub max_episode_steps: usize,
}

/// Up to [`Info::CAPACITY`] named terms of a step, as Gymnasium's `info` dict, without
/// allocating.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Info {
    len: usize,
    keys: [&'static str; Info::CAPACITY],
    values: [f64; Info::CAPACITY],
}

impl Default for Info {
    fn default() -> Self {
        Info {
            len: 0,
            keys: [""; Info::CAPACITY],
            values: [0.0; Info::CAPACITY],
        }
    }
}

impl Info {
    /// The most terms an `Info` holds, enough for every task's breakdown.
    pub const CAPACITY: usize = 16;

    /// Adds a term. Panics past [`Info::CAPACITY`], a programming error.
    pub fn push(&mut self, key: &'static str, value: f64) {
        assert!(
            self.len < Self::CAPACITY,
            "Info holds at most {} terms",
            Self::CAPACITY
        );
        self.keys[self.len] = key;
        self.values[self.len] = value;
        self.len += 1;
    }

    /// The value of `key`, if present (the first, if pushed twice).
    pub fn get(&self, key: &str) -> Option<f64> {
        self.iter().find(|(k, _)| *k == key).map(|(_, v)| v)
    }

    /// The terms in the order they were pushed.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        self.keys[..self.len]
            .iter()
            .copied()
            .zip(self.values[..self.len].iter().copied())
    }

    /// The number of terms.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no terms.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// What one step returns besides the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The step's reward.
    pub reward: f64,
    /// The task ended (goal reached, robot fell): the target does not bootstrap.
    pub terminated: bool,
    /// The time limit cut the episode, not the task: the target still bootstraps.
    pub truncated: bool,
    /// The reward's named terms, as Gymnasium's `info`.
    pub info: Info,
}

/// A saved physics state: generalised positions and velocities (MuJoCo's `qpos`,
/// `qvel`). The episode clock is saved apart ([`Env::elapsed_steps`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysState {
    /// Generalised positions.
    pub qpos: Vec<f64>,
    /// Generalised velocities.
    pub qvel: Vec<f64>,
}

/// Why an environment refused a call. The simulation is left as it was.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// A name [`crate::envs::make`] does not know.
    #[error("unknown task '{name}'; known tasks: {known}")]
    UnknownTask {
        /// The name asked for.
        name: String,
        /// Every known name, comma-separated.
        known: String,
    },
    /// An action of the wrong length.
    #[error("action has {got} entries, the task takes {want}")]
    ActionLength {
        /// The action's length.
        got: usize,
        /// The task's [`EnvSpec::act_dim`].
        want: usize,
    },
    /// An action with a NaN or infinite entry.
    #[error("action entry {index} is not finite ({value})")]
    NonFiniteAction {
        /// The entry's position.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A [`PhysState`] part of the wrong length.
    #[error("{what} has {got} entries, the task has {want}")]
    StateLength {
        /// `qpos` or `qvel`.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The length the task needs.
        want: usize,
    },
    /// A [`PhysState`] with a NaN or infinite entry.
    #[error("state entry {what}[{index}] is not finite")]
    NonFiniteState {
        /// `qpos` or `qvel`.
        what: &'static str,
        /// The entry's position.
        index: usize,
    },
    /// [`Env::step`] before the first [`Env::reset`].
    #[error("step called before reset")]
    NotReset,
    /// The task's MuJoCo model file is not on disk.
    #[error("task model {path} is missing: run `make setup` (scripts/setup-vendor.sh fetches the Gymnasium models into vendor/), or point OPAC_ASSETS_DIR at a folder that has them")]
    ModelMissing {
        /// Where it was looked for.
        path: String,
    },
    /// MuJoCo failed to load a model, or a model does not match its task (the message
    /// says which).
    #[error("{0}")]
    Backend(String),
    /// A known task whose layer this build of the crate left out.
    #[error("task '{name}' needs the crate's `{feature}` feature, which this build leaves out")]
    NotBuilt {
        /// The task asked for.
        name: String,
        /// The Cargo feature that adds it.
        feature: &'static str,
    },
    /// [`Env::set_state`] of a task that saves no state.
    #[error("task '{task}' cannot save or restore its physics state")]
    NoState {
        /// The task's name.
        task: String,
    },
    /// [`crate::envs::register`] refused a name.
    #[error("cannot register task '{name}': {reason}")]
    Registration {
        /// The name given.
        name: String,
        /// Why it was refused.
        reason: String,
    },
}

/// A Gymnasium-shaped environment.
pub trait Env: Send {
    /// The task's static facts.
    fn spec(&self) -> &EnvSpec;

    /// Starts an episode and writes the first observation. `Some(seed)` reseeds the
    /// reset-noise generator (as Gymnasium's `reset(seed=...)`); `None` continues it.
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]);

    /// Applies `action` for one environment step and writes the next observation.
    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, EnvError>;

    /// The current physics state, where the task can save one; `None` by default. A task
    /// without one trains, checkpoints and evaluates like any other, but a run resumed
    /// from a checkpoint starts the interrupted episode again from its reset (and says so
    /// in `status.json`), and the bias measurement, which restarts rollouts from stored
    /// states, refuses it.
    fn state(&self) -> Option<PhysState> {
        None
    }

    /// Restores a physics state (as Gymnasium's `set_state`) and writes its observation;
    /// refused with [`EnvError::NoState`] by default.
    fn set_state(&mut self, state: &PhysState, obs: &mut [f64]) -> Result<(), EnvError> {
        let _ = (state, obs);
        Err(EnvError::NoState {
            task: self.spec().name.clone(),
        })
    }

    /// Steps taken in the current episode.
    fn elapsed_steps(&self) -> usize;

    /// Sets the episode clock, so that an episode restored from a saved state keeps its
    /// place before the time limit.
    fn set_elapsed_steps(&mut self, steps: usize);
}

/// Checks an action's length and finiteness against a spec.
pub fn check_action(spec: &EnvSpec, action: &[f64]) -> Result<(), EnvError> {
    if action.len() != spec.act_dim {
        return Err(EnvError::ActionLength {
            got: action.len(),
            want: spec.act_dim,
        });
    }
    if let Some((index, &value)) = action.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(EnvError::NonFiniteAction { index, value });
    }
    Ok(())
}
