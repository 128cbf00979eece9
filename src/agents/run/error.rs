//! Why a run could not start or go on: [`TrainError`], with the setting it is about.

use super::checkpoint::CheckpointError;
use super::observe::ObserveError;
use crate::agents::engine::EngineError;
use crate::envs::EnvError;
use crate::run_folder::RunFolderError;
use std::path::PathBuf;

/// Why a run could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The hyper-parameters were refused.
    #[error(transparent)]
    Spec(#[from] crate::config::spec::SpecError),
    /// The task was refused or failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A run-level count is 0.
    #[error("{what} must be at least 1, got 0")]
    Zero {
        /// The setting, by its `config.json` name.
        what: &'static str,
    },
    /// The folder already holds a run.
    #[error("{0} already holds a run; resume it or replace it")]
    RunExists(PathBuf),
    /// A run-folder file could not be read or written.
    #[error(transparent)]
    RunFolder(#[from] RunFolderError),
    /// The checkpoint could not be written or read.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// A loss or parameter became non-finite.
    #[error("training diverged at step {step}: {source}; the last good checkpoint is kept")]
    Diverged {
        /// The environment step.
        step: usize,
        /// The engine's report.
        source: EngineError,
    },
    /// The engine refused an update for another reason.
    #[error("training failed at step {step}: {source}")]
    Engine {
        /// The environment step.
        step: usize,
        /// The engine's report.
        source: EngineError,
    },
    /// The curve could not be drawn.
    #[error("plotting {0}")]
    Plot(#[from] crate::plot::PlotError),
    /// More threads than [`MAX_THREADS`](super::validate::MAX_THREADS).
    #[error("threads must be at most {max}, got {got}")]
    TooManyThreads {
        /// The count asked for.
        got: usize,
        /// The most allowed.
        max: usize,
    },
    /// The configuration needs more memory than the machine has.
    #[error(transparent)]
    TooLarge(#[from] crate::resources::TooLarge),
    /// Another live trainer writes the run folder.
    #[error(
        "another trainer ({holder}) is writing this run ({path}); wait for it to end or stop it"
    )]
    Locked {
        /// The lock file.
        path: PathBuf,
        /// Who holds it: `pid P on HOST`.
        holder: String,
    },
    /// A task that is not one of the crate's own failed [`crate::envs::check()`].
    #[error(transparent)]
    TaskCheck(#[from] crate::envs::CheckError),
    /// The bias measurement was asked for without stored physics states.
    #[error("the bias measurement rolls out from stored physics states: it needs store_states")]
    BiasNeedsStates,
    /// Stored physics states (or the bias measurement) were asked for on a task that
    /// saves none ([`Env::state`](crate::envs::Env::state) gives `None`).
    #[error("task '{task}' saves no physics state, so store_states and the bias measurement (which restarts rollouts from stored states) cannot be used with it")]
    TaskSavesNoState {
        /// The task's name.
        task: String,
    },
    /// An observer of the run failed.
    #[error("recording the run failed at step {step}: {source}")]
    Observer {
        /// The environment step.
        step: usize,
        /// The observer's report.
        source: ObserveError,
    },
}

impl TrainError {
    /// The setting the error is about, by its `config.json` name, where its message
    /// starts with one.
    pub fn field(&self) -> Option<&'static str> {
        match self {
            TrainError::Zero { what } => Some(what),
            TrainError::TooManyThreads { .. } => Some("threads"),
            TrainError::Spec(s) => s.field(),
            _ => None,
        }
    }
}
