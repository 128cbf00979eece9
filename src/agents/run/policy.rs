//! A saved run's policy: loaded from its last checkpoint ([`load_policy`]) and evaluated
//! ([`evaluate_run`]), for `opac eval`, `opac render` and the bias measurement's reader.

use super::checkpoint;
use super::collect::evaluate;
use super::error::TrainError;
use super::validate::{build_engine, check_memory};
use crate::agents::engine::Engine;
use crate::config::{EvalStats, RunConfig};
use crate::envs::Env;
use crate::run_folder;
use std::path::Path;

/// The saved policy of the run in `dir`: its configuration, a fresh environment of its
/// task, and an engine holding the checkpoint's networks (no replay buffer, no
/// optimisers), with the checkpoint's step. The memory for the networks and `episodes`
/// evaluation episodes is checked first.
pub fn load_policy(
    dir: &Path,
    episodes: usize,
) -> Result<(RunConfig, Box<dyn Env>, Engine, usize), TrainError> {
    let cfg = RunConfig::read(dir)?;
    let env = crate::envs::make(&cfg.env)?;
    check_memory(&cfg, env.as_ref(), false, episodes)?;
    let mut engine = build_engine(&cfg, env.as_ref())?;
    let step = checkpoint::load_networks(&dir.join(run_folder::CHECKPOINT), &mut engine)?;
    Ok((cfg, env, engine, step))
}

/// Loads the policy of a saved run (its last checkpoint's networks, not its replay
/// buffer) and evaluates it over `episodes` episodes seeded from `seed` (the run's own
/// seed by default), counting the episodes on `progress`.
pub fn evaluate_run(
    dir: &Path,
    episodes: usize,
    seed: Option<u64>,
    progress: &dyn crate::progress::Progress,
) -> Result<(usize, EvalStats), TrainError> {
    if episodes == 0 {
        return Err(TrainError::Zero { what: "episodes" });
    }
    let (cfg, mut env, engine, step) = load_policy(dir, episodes)?;
    let seed = seed.unwrap_or(cfg.seed);
    let stats = evaluate(&engine, env.as_mut(), episodes, seed, progress)?;
    Ok((step, stats))
}
