//! Environments with Gymnasium's interface: `reset(seed)`, `step(action)` returning
//! reward, `terminated` (the task ended: bootstrapping stops) and `truncated` (the time
//! limit cut it: bootstrapping goes on), and an `info` breakdown of the reward.
//!
//! Observations are written into a caller's buffer so that stepping allocates nothing.
//! Physics states can be saved and restored (`state`/`set_state`), which the bias
//! measurement of Figure 2 needs to roll out from a replayed state.
//!
//! [`api`] is the interface ([`Env`] and its types); [`toy`] and `mujoco` implement it;
//! [`make`] builds a task by name; [`files`] parses the state and actions files of
//! `opac rollout`.

pub mod api;
pub mod files;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod toy;

pub use api::{check_action, Env, EnvError, EnvSpec, Info, PhysState, Step};

/// The tasks [`make`] knows, by Gymnasium id.
pub const TASKS: &[&str] = &[
    "Ant-v5",
    "HalfCheetah-v5",
    "Hopper-v5",
    "Humanoid-v5",
    "InvertedPendulum-v5",
    "Walker2d-v5",
];

/// Small pure-Rust tasks for tests and CI (see [`toy`]), also made by [`make`].
pub const TOY_TASKS: &[&str] = &[toy::NAME];

/// Every task [`make`] knows: [`TASKS`] then [`TOY_TASKS`].
pub fn all_tasks() -> Vec<&'static str> {
    TASKS.iter().chain(TOY_TASKS).copied().collect()
}

/// Makes a task by its Gymnasium id (one of [`TASKS`] or [`TOY_TASKS`]). MuJoCo tasks share
/// one model per process (`mujoco::shared_model`) and need the crate's `mujoco` feature;
/// without it they are refused with [`EnvError::NotBuilt`].
///
/// ```
/// use opac::envs::{self, toy, EnvError};
///
/// let mut env = envs::make(toy::NAME)?;
/// let spec = env.spec().clone();
/// assert_eq!((spec.obs_dim, spec.act_dim, spec.max_episode_steps), (4, 2, 50));
/// let mut obs = vec![0.0; spec.obs_dim];
///
/// // Heading straight for the goal (obs = [p_x, p_y, g_x, g_y]) reaches it: the
/// // episode is `terminated`, and a learner's target stops bootstrapping there.
/// env.reset(Some(0), &mut obs);
/// loop {
///     let toward = |i: usize| ((obs[i + 2] - obs[i]) / 0.1).clamp(-1.0, 1.0);
///     let step = env.step(&[toward(0), toward(1)], &mut obs)?;
///     assert!(!step.truncated);
///     if step.terminated {
///         assert!(step.info.get("distance").unwrap() < 0.05);
///         break;
///     }
/// }
///
/// // Standing still runs into the time limit: the last step is `truncated`, not
/// // `terminated`, so its target still bootstraps.
/// env.reset(Some(1), &mut obs);
/// for t in 1..=spec.max_episode_steps {
///     let step = env.step(&[0.0, 0.0], &mut obs)?;
///     assert!(!step.terminated);
///     assert_eq!(step.truncated, t == spec.max_episode_steps);
///     assert_eq!(env.elapsed_steps(), t);
/// }
///
/// // Bad actions and unknown tasks are refused.
/// assert!(matches!(env.step(&[0.0], &mut obs), Err(EnvError::ActionLength { got: 1, want: 2 })));
/// assert!(matches!(envs::make("CartPole-v1"), Err(EnvError::UnknownTask { .. })));
/// # Ok::<(), EnvError>(())
/// ```
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    let env: Box<dyn Env> = match name {
        toy::NAME => Box::new(toy::PointReach::new()),
        _ if TASKS.contains(&name) => make_mujoco(name)?,
        _ => {
            return Err(EnvError::UnknownTask {
                name: name.to_string(),
                known: all_tasks().join(", "),
            })
        }
    };
    Ok(env)
}

#[cfg(feature = "mujoco")]
fn make_mujoco(name: &str) -> Result<Box<dyn Env>, EnvError> {
    use mujoco::{MujocoEnv, Task};
    let task = Task::from_name(name).ok_or_else(|| EnvError::UnknownTask {
        name: name.to_string(),
        known: all_tasks().join(", "),
    })?;
    Ok(Box::new(MujocoEnv::new(task)?))
}

#[cfg(not(feature = "mujoco"))]
fn make_mujoco(name: &str) -> Result<Box<dyn Env>, EnvError> {
    Err(EnvError::NotBuilt {
        name: name.to_string(),
        feature: "mujoco",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_task_is_made_or_refused_by_name() {
        assert_eq!(make("PointReach-v0").unwrap().spec().act_dim, 2);
        assert!(matches!(
            make("Pong-v0").err(),
            Some(EnvError::UnknownTask { .. })
        ));
    }

    /// Without the `mujoco` feature the MuJoCo tasks are known but not built.
    #[cfg(not(feature = "mujoco"))]
    #[test]
    fn mujoco_tasks_need_their_feature() {
        match make("Hopper-v5").err() {
            Some(EnvError::NotBuilt { name, feature }) => {
                assert_eq!((name.as_str(), feature), ("Hopper-v5", "mujoco"))
            }
            other => panic!("expected NotBuilt, got {other:?}"),
        }
    }
}
