//! Environments with Gymnasium's interface: `reset(seed)`, `step(action)` returning
//! reward, `terminated` (the task ended: bootstrapping stops) and `truncated` (the time
//! limit cut it: bootstrapping goes on), and an `info` breakdown of the reward.
//!
//! Observations are written into a caller's buffer so that stepping allocates nothing.
//! Physics states can be saved and restored (`state`/`set_state`), which the bias
//! measurement of Figure 2 needs to roll out from a replayed state.
//!
//! [`api`] is the interface ([`Env`] and its types); [`toy`] and `mujoco` implement it;
//! [`make`] builds a task by name, the crate's own or one a user added with
//! [`register`] ([`registry`]); [`check()`] checks a task against the interface's
//! promises; [`files`] parses the state and actions files of `opac rollout`.

pub mod api;
pub mod check;
pub mod files;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod registry;
pub mod toy;

pub use api::{check_action, Env, EnvError, EnvSpec, Info, PhysState, Step};
pub use check::{check, CheckError};
pub use registry::{all_tasks, is_builtin, make, register, Factory, TASKS, TOY_TASKS};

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
