//! `PointReach-v0`: a small pure-Rust continuous-control task for CI.
//!
//! A point `p` in the square `[-1, 1]^2` must reach a goal `g` drawn with it at reset.
//! The action `a` in `[-1, 1]^2` moves it: `p <- clip(p + 0.1 a, -1, 1)`. The reward is
//! `-|p - g| / 0.1` after the move (the distance left, in full-speed steps, so that
//! rewards are of order one to ten and an entropy bonus with alpha near 1 does not
//! drown them); the episode terminates when `|p - g| < 0.05` (reached) and is truncated
//! after 50 steps. Observation `[p_x, p_y, g_x, g_y]`.
//!
//! A uniformly random policy scores about -350 (it rarely reaches the goal); heading
//! straight for the goal scores about -30 on average; so a learner's progress is plain
//! in a few thousand steps with small networks. The physics state is `qpos = [p, g]`,
//! `qvel = []`.

use crate::envs::api::{check_action, Env, EnvError, EnvSpec, Info, PhysState, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The task's id, as [`super::make`] knows it.
pub const NAME: &str = "PointReach-v0";
const STEP_SIZE: f64 = 0.1;
const REACHED: f64 = 0.05;
const MAX_STEPS: usize = 50;

/// The `PointReach-v0` task (see the module docs). Its reset generator starts from
/// seed 0 and is reseeded by `reset(Some(seed))`.
#[derive(Debug, Clone)]
pub struct PointReach {
    spec: EnvSpec,
    p: [f64; 2],
    g: [f64; 2],
    elapsed: usize,
    ready: bool,
    rng: ChaCha8Rng,
}

impl Default for PointReach {
    fn default() -> Self {
        Self::new()
    }
}

impl PointReach {
    /// A new task; call [`Env::reset`] before stepping it.
    pub fn new() -> PointReach {
        PointReach::named(NAME)
    }

    /// The same task under another name (for registering copies of it, as tests and
    /// examples of [`crate::envs::register`] do).
    pub fn named(name: &str) -> PointReach {
        PointReach {
            spec: EnvSpec {
                name: name.into(),
                obs_dim: 4,
                act_dim: 2,
                act_low: vec![-1.0; 2],
                act_high: vec![1.0; 2],
                max_episode_steps: MAX_STEPS,
            },
            p: [0.0; 2],
            g: [0.0; 2],
            elapsed: 0,
            ready: false,
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }

    fn write_obs(&self, obs: &mut [f64]) {
        obs[..2].copy_from_slice(&self.p);
        obs[2..4].copy_from_slice(&self.g);
    }

    fn distance(&self) -> f64 {
        ((self.p[0] - self.g[0]).powi(2) + (self.p[1] - self.g[1]).powi(2)).sqrt()
    }
}

impl Env for PointReach {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        for i in 0..2 {
            self.p[i] = self.rng.gen_range(-1.0..1.0);
            self.g[i] = self.rng.gen_range(-1.0..1.0);
        }
        self.elapsed = 0;
        self.ready = true;
        self.write_obs(obs);
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, EnvError> {
        if !self.ready {
            return Err(EnvError::NotReset);
        }
        check_action(&self.spec, action)?;
        for (i, a) in action.iter().enumerate() {
            let a = a.clamp(-1.0, 1.0);
            self.p[i] = (self.p[i] + STEP_SIZE * a).clamp(-1.0, 1.0);
        }
        self.elapsed += 1;
        let d = self.distance();
        let mut info = Info::default();
        info.push("distance", d);
        let terminated = d < REACHED;
        let truncated = !terminated && self.elapsed >= MAX_STEPS;
        self.write_obs(obs);
        Ok(Step {
            reward: -d / STEP_SIZE,
            terminated,
            truncated,
            info,
        })
    }

    fn state(&self) -> Option<PhysState> {
        Some(PhysState {
            qpos: vec![self.p[0], self.p[1], self.g[0], self.g[1]],
            qvel: vec![],
        })
    }

    fn set_state(&mut self, state: &PhysState, obs: &mut [f64]) -> Result<(), EnvError> {
        if state.qpos.len() != 4 {
            return Err(EnvError::StateLength {
                what: "qpos",
                got: state.qpos.len(),
                want: 4,
            });
        }
        if !state.qvel.is_empty() {
            return Err(EnvError::StateLength {
                what: "qvel",
                got: state.qvel.len(),
                want: 0,
            });
        }
        if let Some(index) = state.qpos.iter().position(|v| !v.is_finite()) {
            return Err(EnvError::NonFiniteState {
                what: "qpos",
                index,
            });
        }
        self.p = [state.qpos[0], state.qpos[1]];
        self.g = [state.qpos[2], state.qpos[3]];
        self.ready = true;
        self.write_obs(obs);
        Ok(())
    }

    fn elapsed_steps(&self) -> usize {
        self.elapsed
    }

    fn set_elapsed_steps(&mut self, steps: usize) {
        self.elapsed = steps;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heading_for_the_goal_reaches_it_and_random_does_not() {
        let mut env = PointReach::new();
        let mut obs = [0.0; 4];
        let (mut greedy, mut random) = (0.0, 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        const EPISODES: u64 = 200;
        for ep in 0..EPISODES {
            env.reset(Some(ep), &mut obs);
            loop {
                let d = [obs[2] - obs[0], obs[3] - obs[1]];
                let a = [
                    (d[0] / STEP_SIZE).clamp(-1.0, 1.0),
                    (d[1] / STEP_SIZE).clamp(-1.0, 1.0),
                ];
                let s = env.step(&a, &mut obs).unwrap();
                greedy += s.reward;
                if s.terminated || s.truncated {
                    assert!(s.terminated, "greedy always reaches within 50 steps");
                    break;
                }
            }
            env.reset(Some(ep), &mut obs);
            loop {
                let a = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
                let s = env.step(&a, &mut obs).unwrap();
                random += s.reward;
                if s.terminated || s.truncated {
                    break;
                }
            }
        }
        let (greedy, random) = (greedy / EPISODES as f64, random / EPISODES as f64);
        assert!(greedy > -60.0, "greedy {greedy}");
        assert!(random < -200.0, "random {random}");
    }

    #[test]
    fn state_round_trips_and_bad_input_is_refused() {
        let mut env = PointReach::new();
        let mut obs = [0.0; 4];
        assert_eq!(env.step(&[0.0, 0.0], &mut obs), Err(EnvError::NotReset));
        env.reset(Some(3), &mut obs);
        let st = env.state().expect("the toy task saves its state");
        let mut o2 = [0.0; 4];
        let mut other = PointReach::new();
        other.set_state(&st, &mut o2).unwrap();
        assert_eq!(obs, o2);
        assert!(matches!(
            env.step(&[0.0], &mut obs),
            Err(EnvError::ActionLength { .. })
        ));
        assert!(matches!(
            env.step(&[f64::NAN, 0.0], &mut obs),
            Err(EnvError::NonFiniteAction { .. })
        ));
        assert!(other
            .set_state(
                &PhysState {
                    qpos: vec![0.0; 3],
                    qvel: vec![]
                },
                &mut o2
            )
            .is_err());
    }
}
