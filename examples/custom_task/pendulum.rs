//! Gymnasium's classic `Pendulum-v1` (gymnasium 1.4.0, `classic_control/pendulum.py`)
//! as an [`Env`]: swing a pendulum up and hold it, with a torque of at most 2.
//!
//! State `(theta, theta_dot)`, `theta = 0` upright. One step of `dt = 0.05` with torque
//! `u = clip(a, -2, 2)`, `g = 10`, `m = l = 1`:
//!
//! ```text
//! r              = -(normalize(theta)^2 + 0.1 theta_dot^2 + 0.001 u^2)
//! theta_dot'     = clip(theta_dot + (3 g / (2 l) sin(theta) + 3 / (m l^2) u) dt, -8, 8)
//! theta'         = theta + theta_dot' dt
//! observation    = (cos theta, sin theta, theta_dot), in float32
//! ```
//!
//! It never terminates; the time limit truncates it at 200 steps. `reset` draws `theta`
//! uniformly from `[-pi, pi]` and `theta_dot` from `[-1, 1]`, as Gymnasium does, but from
//! our generator: the same seed gives another start than numpy's, and the dynamics from
//! any start are Gymnasium's (tests/custom_task.rs replays recorded episodes).

use opac::envs::{check_action, Env, EnvError, EnvSpec, Info, PhysState, Step};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// Gymnasium's id.
pub const NAME: &str = "Pendulum-v1";

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;
const MAX_EPISODE_STEPS: usize = 200;

/// An angle in `[-pi, pi)`, as Python's float modulo gives it.
fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

/// The pendulum, its reset generator and its episode clock.
pub struct Pendulum {
    spec: EnvSpec,
    theta: f64,
    theta_dot: f64,
    rng: ChaCha8Rng,
    elapsed: usize,
    started: bool,
}

impl Default for Pendulum {
    fn default() -> Self {
        Pendulum::new()
    }
}

impl Pendulum {
    /// A pendulum at rest, upright, before its first reset.
    pub fn new() -> Pendulum {
        Pendulum {
            spec: EnvSpec {
                name: NAME.to_string(),
                obs_dim: 3,
                act_dim: 1,
                act_low: vec![-MAX_TORQUE],
                act_high: vec![MAX_TORQUE],
                max_episode_steps: MAX_EPISODE_STEPS,
            },
            theta: 0.0,
            theta_dot: 0.0,
            rng: ChaCha8Rng::seed_from_u64(0),
            elapsed: 0,
            started: false,
        }
    }

    fn observe(&self, obs: &mut [f64]) {
        // Gymnasium hands out float32 observations.
        obs[0] = self.theta.cos() as f32 as f64;
        obs[1] = self.theta.sin() as f32 as f64;
        obs[2] = self.theta_dot as f32 as f64;
    }
}

impl Env for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        self.theta = self.rng.gen_range(-PI..=PI);
        self.theta_dot = self.rng.gen_range(-1.0..=1.0);
        self.elapsed = 0;
        self.started = true;
        self.observe(obs);
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, EnvError> {
        check_action(&self.spec, action)?;
        if !self.started {
            return Err(EnvError::NotReset);
        }
        let (theta, theta_dot) = (self.theta, self.theta_dot);
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let cost = angle_normalize(theta).powi(2) + 0.1 * theta_dot.powi(2) + 0.001 * u.powi(2);
        // Gymnasium's order of operations, for the same rounding.
        let accel = 3.0 * G / (2.0 * L) * theta.sin() + 3.0 / (M * L.powi(2)) * u;
        self.theta_dot = (theta_dot + accel * DT).clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = theta + self.theta_dot * DT;
        self.elapsed += 1;
        self.observe(obs);
        let mut info = Info::default();
        info.push("torque", u);
        Ok(Step {
            reward: -cost,
            terminated: false,
            truncated: self.elapsed >= MAX_EPISODE_STEPS,
            info,
        })
    }

    fn state(&self) -> Option<PhysState> {
        Some(PhysState {
            qpos: vec![self.theta],
            qvel: vec![self.theta_dot],
        })
    }

    fn set_state(&mut self, state: &PhysState, obs: &mut [f64]) -> Result<(), EnvError> {
        for (what, part) in [("qpos", &state.qpos), ("qvel", &state.qvel)] {
            if part.len() != 1 {
                return Err(EnvError::StateLength {
                    what,
                    got: part.len(),
                    want: 1,
                });
            }
            if !part[0].is_finite() {
                return Err(EnvError::NonFiniteState { what, index: 0 });
            }
        }
        self.theta = state.qpos[0];
        self.theta_dot = state.qvel[0];
        self.started = true;
        self.observe(obs);
        Ok(())
    }

    fn elapsed_steps(&self) -> usize {
        self.elapsed
    }

    fn set_elapsed_steps(&mut self, steps: usize) {
        self.elapsed = steps;
    }
}
