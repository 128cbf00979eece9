//! [`check()`]: a task against the promises of the [`Env`] interface, as Stable-Baselines3's
//! `check_env` checks a Gymnasium environment, before anything trains on it. The trainer
//! runs it on every task that is not one of the crate's own.
//!
//! It checks, in order: the spec (a name, non-empty observation and action, finite action
//! bounds with `low < high` and one per action entry, a time limit); that `reset` and
//! `step` write every observation entry finitely and give finite rewards, over one
//! episode of seeded uniform actions (at most [`MAX_CHECK_STEPS`] steps); that the clock
//! counts the episode's steps and the episode is `truncated` at the time limit and not
//! before (unless `terminated`); that `reset(Some(seed))` and the same actions repeat
//! the episode exactly; and that `set_state` of a saved state goes back to it: the same
//! observation, and the same step after it.

use super::api::{Env, EnvError, EnvSpec, PhysState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The most steps of the checked episode (a longer time limit is checked up to here).
pub const MAX_CHECK_STEPS: usize = 2_000;

/// The seed of the checked episodes' resets and actions.
const CHECK_SEED: u64 = 0x0c4e_c3ed;

/// A broken promise of the task, with what was seen.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CheckError {
    /// The spec is unusable.
    #[error("task '{task}': the spec {problem}")]
    Spec {
        /// The task's name.
        task: String,
        /// What is wrong with it.
        problem: String,
    },
    /// An observation entry was left unwritten or is not finite.
    #[error("task '{task}': observation entry {index} is {value} after {when} (every entry of obs_dim = {obs_dim} must be written, finite)")]
    Observation {
        /// The task's name.
        task: String,
        /// `reset` or `step N`.
        when: String,
        /// The entry.
        index: usize,
        /// Its value (NaN where the task left it unwritten).
        value: f64,
        /// The spec's observation length.
        obs_dim: usize,
    },
    /// A reward is not finite.
    #[error("task '{task}': the reward of step {step} is {value}")]
    Reward {
        /// The task's name.
        task: String,
        /// The step (1-based).
        step: usize,
        /// The reward.
        value: f64,
    },
    /// A valid action was refused.
    #[error("task '{task}': step {step} refused an action inside the bounds: {source}")]
    Step {
        /// The task's name.
        task: String,
        /// The step (1-based).
        step: usize,
        /// The task's error.
        source: EnvError,
    },
    /// The time limit is not kept as Gymnasium keeps it.
    #[error("task '{task}': {problem} (max_episode_steps = {limit})")]
    TimeLimit {
        /// The task's name.
        task: String,
        /// What happened.
        problem: String,
        /// The spec's time limit.
        limit: usize,
    },
    /// The same seed and actions gave another episode.
    #[error("task '{task}': reset(Some({seed})) and the same actions gave another {what} at step {step}: the task is not deterministic given its seed")]
    NotDeterministic {
        /// The task's name.
        task: String,
        /// The reset seed.
        seed: u64,
        /// `observation`, `reward`, `terminated` or `truncated`.
        what: &'static str,
        /// The step (0 for the reset's observation).
        step: usize,
    },
    /// Restoring a saved state does not go back to it.
    #[error("task '{task}': set_state of a state saved after {step} steps {problem}")]
    StateRoundTrip {
        /// The task's name.
        task: String,
        /// When the state was saved.
        step: usize,
        /// What differed.
        problem: String,
    },
}

/// One seeded episode: the observation after the reset and after each step, and each
/// step's reward and flags.
#[derive(PartialEq)]
struct Episode {
    obs: Vec<Vec<f64>>,
    steps: Vec<(f64, bool, bool)>,
}

fn spec_problem(spec: &EnvSpec) -> Option<String> {
    if spec.name.is_empty() {
        return Some("has an empty name".into());
    }
    if spec.obs_dim == 0 || spec.act_dim == 0 {
        return Some(format!(
            "has obs_dim {} and act_dim {}; both must be at least 1",
            spec.obs_dim, spec.act_dim
        ));
    }
    if spec.act_low.len() != spec.act_dim || spec.act_high.len() != spec.act_dim {
        return Some(format!(
            "has {} lower and {} upper action bounds for act_dim {}",
            spec.act_low.len(),
            spec.act_high.len(),
            spec.act_dim
        ));
    }
    for (j, (lo, hi)) in spec.act_low.iter().zip(&spec.act_high).enumerate() {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Some(format!(
                "bounds action entry {j} by [{lo}, {hi}]; bounds must be finite with low < high"
            ));
        }
    }
    if spec.max_episode_steps == 0 {
        return Some("has max_episode_steps 0".into());
    }
    None
}

/// The seeded uniform action of step `t` (1-based).
fn action(spec: &EnvSpec, t: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(CHECK_SEED ^ (t as u64).wrapping_mul(0x9e37_79b9));
    (0..spec.act_dim)
        .map(|j| rng.gen_range(spec.act_low[j]..=spec.act_high[j]))
        .collect()
}

fn observed(spec: &EnvSpec, obs: &[f64], when: impl Fn() -> String) -> Result<(), CheckError> {
    match obs.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(CheckError::Observation {
            task: spec.name.clone(),
            when: when(),
            index,
            value: obs[index],
            obs_dim: spec.obs_dim,
        }),
        None => Ok(()),
    }
}

/// Runs one seeded episode, checking each observation, reward and the time limit.
fn episode(env: &mut dyn Env, spec: &EnvSpec) -> Result<Episode, CheckError> {
    let task = || spec.name.clone();
    let mut obs = vec![f64::NAN; spec.obs_dim];
    env.reset(Some(CHECK_SEED), &mut obs);
    observed(spec, &obs, || "reset".into())?;
    let limit_problem = |problem: String| CheckError::TimeLimit {
        task: task(),
        problem,
        limit: spec.max_episode_steps,
    };
    if env.elapsed_steps() != 0 {
        return Err(limit_problem(format!(
            "elapsed_steps is {} right after reset",
            env.elapsed_steps()
        )));
    }
    let mut out = Episode {
        obs: vec![obs.clone()],
        steps: Vec::new(),
    };
    for t in 1..=spec.max_episode_steps.min(MAX_CHECK_STEPS) {
        obs.fill(f64::NAN);
        let s = env
            .step(&action(spec, t), &mut obs)
            .map_err(|source| CheckError::Step {
                task: task(),
                step: t,
                source,
            })?;
        observed(spec, &obs, || format!("step {t}"))?;
        if !s.reward.is_finite() {
            return Err(CheckError::Reward {
                task: task(),
                step: t,
                value: s.reward,
            });
        }
        if env.elapsed_steps() != t {
            return Err(limit_problem(format!(
                "elapsed_steps is {} after {t} steps",
                env.elapsed_steps()
            )));
        }
        if s.truncated && t < spec.max_episode_steps {
            return Err(limit_problem(format!(
                "step {t} is truncated before the limit"
            )));
        }
        if t == spec.max_episode_steps && !s.truncated && !s.terminated {
            return Err(limit_problem(format!(
                "step {t} reaches the limit but is neither truncated nor terminated"
            )));
        }
        out.obs.push(obs.clone());
        out.steps.push((s.reward, s.terminated, s.truncated));
        if s.terminated || s.truncated {
            break;
        }
    }
    Ok(out)
}

/// The first difference between two runs of the seeded episode, as (what, step).
fn first_difference(a: &Episode, b: &Episode) -> Option<(&'static str, usize)> {
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (t, (x, y)) in a.obs.iter().zip(&b.obs).enumerate() {
        if bits(x) != bits(y) {
            return Some(("observation", t));
        }
        if t > 0 {
            let (rx, tx, ux) = a.steps[t - 1];
            let (ry, ty, uy) = b.steps[t - 1];
            if rx.to_bits() != ry.to_bits() {
                return Some(("reward", t));
            }
            if tx != ty {
                return Some(("terminated", t));
            }
            if ux != uy {
                return Some(("truncated", t));
            }
        }
    }
    (a.obs.len() != b.obs.len()).then(|| ("episode length", a.obs.len().min(b.obs.len())))
}

/// Saves the state a few steps into the seeded episode, steps on, restores it: the
/// observation and the next step must be those seen after the save.
fn state_round_trip(
    env: &mut dyn Env,
    spec: &EnvSpec,
    reference: &Episode,
) -> Result<(), CheckError> {
    let saved_at = (reference.steps.len() / 2).min(5);
    let mut obs = vec![f64::NAN; spec.obs_dim];
    env.reset(Some(CHECK_SEED), &mut obs);
    for t in 1..=saved_at {
        let _ = env.step(&action(spec, t), &mut obs);
    }
    // A task that saves no state has no round trip to check.
    let Some(saved): Option<PhysState> = env.state() else {
        return Ok(());
    };
    let elapsed = env.elapsed_steps();
    let problem = |problem: String| CheckError::StateRoundTrip {
        task: spec.name.clone(),
        step: saved_at,
        problem,
    };
    if reference.steps.len() > saved_at {
        let _ = env.step(&action(spec, saved_at + 1), &mut obs);
    }
    obs.fill(f64::NAN);
    env.set_state(&saved, &mut obs)
        .map_err(|e| problem(format!("was refused: {e}")))?;
    env.set_elapsed_steps(elapsed);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    if bits(&obs) != bits(&reference.obs[saved_at]) {
        return Err(problem(format!(
            "writes the observation {obs:?}, not the {:?} seen when it was saved",
            reference.obs[saved_at]
        )));
    }
    if env.state().as_ref() != Some(&saved) {
        return Err(problem(
            "does not give the saved state back from state()".into(),
        ));
    }
    if reference.steps.len() > saved_at {
        let s = env
            .step(&action(spec, saved_at + 1), &mut obs)
            .map_err(|e| problem(format!("then refuses the next step: {e}")))?;
        let (reward, terminated, truncated) = reference.steps[saved_at];
        if bits(&obs) != bits(&reference.obs[saved_at + 1])
            || s.reward.to_bits() != reward.to_bits()
            || (s.terminated, s.truncated) != (terminated, truncated)
        {
            return Err(problem(
                "and the same action then give another step than the one after the save".into(),
            ));
        }
    }
    Ok(())
}

/// Checks `env` against the [`Env`] interface's promises (see the module docs); the
/// first broken one is the error. It leaves the task mid-episode: reset it before use.
pub fn check(env: &mut dyn Env) -> Result<(), CheckError> {
    let spec = env.spec().clone();
    if let Some(problem) = spec_problem(&spec) {
        return Err(CheckError::Spec {
            task: spec.name.clone(),
            problem,
        });
    }
    let first = episode(env, &spec)?;
    let again = episode(env, &spec)?;
    if let Some((what, step)) = first_difference(&first, &again) {
        return Err(CheckError::NotDeterministic {
            task: spec.name.clone(),
            seed: CHECK_SEED,
            what,
            step,
        });
    }
    state_round_trip(env, &spec, &first)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crates_own_toy_task_passes() {
        check(&mut crate::envs::toy::PointReach::new()).unwrap();
    }
}
