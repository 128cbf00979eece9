//! Acting in an environment: the one training step that collects a transition
//! ([`Collector::step`]: act, step, store, reset at the episode's end), the
//! deterministic evaluation ([`evaluate`]), and the episode seeds both use.
//!
//! The trainer, `opac bench` and `examples/train_opac.rs` all collect through
//! [`Collector::step`], so what the benchmark times is the trainer's own step.

use crate::agents::engine::Engine;
use crate::agents::replay::ReplayBuffer;
use crate::config::EvalStats;
use crate::envs::{Env, EnvError, PhysState};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// SplitMix64's finaliser: a well-mixed 64-bit value from any input (Steele et al.
/// 2014), for deriving independent seeds from one.
pub fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of training episode `episode` (episodes are reset with `Some(seed)`, so no
/// environment generator needs checkpointing).
pub fn episode_seed(seed: u64, episode: u64) -> u64 {
    splitmix(seed ^ splitmix(episode.wrapping_add(0x7261_696e)))
}

/// The seed of evaluation episode `i`; the same at every evaluation.
pub fn eval_seed(seed: u64, i: u64) -> u64 {
    splitmix(seed ^ splitmix(i.wrapping_add(0x6576_616c_0000)))
}

/// How the behaviour action of a step is chosen.
pub enum Behaviour<'a> {
    /// Uniform in the action box (the random phase of Table 4).
    Uniform,
    /// The engine's exploring action, `pi(.|s)` plus its exploration noise.
    Policy(&'a Engine),
}

/// What one collected step gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collected {
    /// The reward of the step.
    pub reward: f64,
    /// The task ended (bootstrapping stops there).
    pub terminated: bool,
    /// The time limit cut the episode (bootstrapping goes on).
    pub truncated: bool,
    /// When the behaviour action was ready (the rest of the step is the environment's),
    /// for timing the step's parts.
    pub acted: Instant,
    /// The episode this step ended, if it ended one.
    pub episode: Option<EpisodeEnd>,
}

/// A finished training episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeEnd {
    /// Its undiscounted return.
    pub ret: f64,
    /// Its steps.
    pub length: usize,
    /// The task ended it (rather than the time limit).
    pub terminated: bool,
}

/// Wall time of collecting steps, summed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CollectTimes {
    /// Choosing the behaviour action.
    pub act: Duration,
    /// The environment step, the replay insertion and any reset.
    pub env_step: Duration,
}

/// The training environment with its current observation and episode count.
pub struct Collector {
    env: Box<dyn Env>,
    seed: u64,
    episode: u64,
    obs: Vec<f64>,
    next_obs: Vec<f64>,
    episode_return: f64,
    episode_length: usize,
}

/// The collector's state, as checkpoints store it (the observation and the physics
/// state mid-episode, so that a resumed run goes on exactly).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CollectorState {
    /// Episodes finished so far.
    pub episode: u64,
    /// The current observation.
    pub obs: Vec<f64>,
    /// The environment's physics state; `None` for a task that saves none, whose
    /// interrupted episode a resume starts again from its reset.
    pub env_state: Option<PhysState>,
    /// Steps into the current episode (for the time limit).
    pub env_elapsed: usize,
    /// The current episode's return so far (absent in checkpoints written before it was
    /// kept: 0).
    #[serde(default)]
    pub episode_return: f64,
}

impl Collector {
    /// Takes `env` and resets it for the first episode of a run seeded `seed`.
    pub fn new(mut env: Box<dyn Env>, seed: u64) -> Collector {
        let dim = env.spec().obs_dim;
        let mut obs = vec![0.0; dim];
        env.reset(Some(episode_seed(seed, 0)), &mut obs);
        Collector {
            env,
            seed,
            episode: 0,
            obs,
            next_obs: vec![0.0; dim],
            episode_return: 0.0,
            episode_length: 0,
        }
    }

    /// One environment step of training:
    ///
    /// 1. act: `a ~ U(low, high)` or `a = clip(pi(s) + eta)` ([`Behaviour`]), drawing
    ///    from `rng`;
    /// 2. step: `r, s', terminated, truncated = env.step(a)`;
    /// 3. store `(s, a, r, s', terminated, truncated)` in `replay`, with the physics
    ///    state of `s` where the buffer keeps states;
    /// 4. at the episode's end, reset with the next episode's seed; `s <- s'` (the
    ///    reset's observation where the episode ended).
    pub fn step(
        &mut self,
        behaviour: Behaviour<'_>,
        rng: &mut ChaCha8Rng,
        replay: &mut ReplayBuffer,
    ) -> Result<Collected, EnvError> {
        let action: Vec<f64> = match behaviour {
            Behaviour::Uniform => {
                let spec = self.env.spec();
                (0..spec.act_dim)
                    .map(|j| rng.gen_range(spec.act_low[j]..=spec.act_high[j]))
                    .collect()
            }
            Behaviour::Policy(engine) => engine.act(&self.obs, rng),
        };
        let acted = Instant::now();
        // A task that saves no state is refused for stored states before training.
        let phys = replay.stores_states().then(|| self.env.state()).flatten();
        let s = self.env.step(&action, &mut self.next_obs)?;
        replay.push(
            &self.obs,
            &action,
            s.reward,
            &self.next_obs,
            s.terminated,
            s.truncated,
            phys.as_ref()
                .map(|p| (p.qpos.as_slice(), p.qvel.as_slice())),
        );
        self.episode_return += s.reward;
        self.episode_length += 1;
        let mut episode = None;
        if s.terminated || s.truncated {
            episode = Some(EpisodeEnd {
                ret: self.episode_return,
                length: self.episode_length,
                terminated: s.terminated,
            });
            self.episode_return = 0.0;
            self.episode_length = 0;
            self.episode += 1;
            self.env.reset(
                Some(episode_seed(self.seed, self.episode)),
                &mut self.next_obs,
            );
        }
        std::mem::swap(&mut self.obs, &mut self.next_obs);
        Ok(Collected {
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
            acted,
            episode,
        })
    }

    /// The state a checkpoint keeps.
    pub fn state(&self) -> CollectorState {
        CollectorState {
            episode: self.episode,
            obs: self.obs.clone(),
            env_state: self.env.state(),
            env_elapsed: self.env.elapsed_steps(),
            episode_return: self.episode_return,
        }
    }

    /// Goes back to a checkpointed state. Where the checkpoint has no physics state (the
    /// task saves none), the interrupted episode starts again from its own reset, with
    /// the seed it first had; returns whether it did.
    pub fn restore(&mut self, state: CollectorState) -> Result<bool, EnvError> {
        self.episode = state.episode;
        let Some(env_state) = &state.env_state else {
            self.env
                .reset(Some(episode_seed(self.seed, self.episode)), &mut self.obs);
            self.episode_length = 0;
            self.episode_return = 0.0;
            return Ok(true);
        };
        self.env.set_state(env_state, &mut self.next_obs)?;
        self.env.set_elapsed_steps(state.env_elapsed);
        self.episode_length = state.env_elapsed;
        self.episode_return = state.episode_return;
        self.obs = state.obs;
        Ok(false)
    }
}

/// Bytes [`evaluate`] holds for `episodes` episodes: their returns.
pub fn evaluate_memory(episodes: usize) -> u64 {
    crate::resources::mul(episodes as u64, 8)
}

/// Undiscounted returns of the deterministic policy over `episodes` episodes seeded by
/// [`eval_seed`] (Sec. 8.1: the mean action, no noise).
///
/// Progress goes to `progress` ([`Silent`](crate::progress::Silent) ignores it): a total
/// of `episodes`, advanced by one as each ends.
pub fn evaluate(
    engine: &Engine,
    env: &mut dyn Env,
    episodes: usize,
    seed: u64,
    progress: &dyn crate::progress::Progress,
) -> Result<EvalStats, EnvError> {
    progress.set_total(episodes as u64);

    let mut obs = vec![0.0; env.spec().obs_dim];
    let mut returns = Vec::with_capacity(episodes);
    for i in 0..episodes {
        env.reset(Some(eval_seed(seed, i as u64)), &mut obs);
        let mut ret = 0.0;
        loop {
            let a = engine.act_deterministic(&obs);
            let s = env.step(&a, &mut obs)?;
            ret += s.reward;
            if s.terminated || s.truncated {
                break;
            }
        }
        returns.push(ret);
        progress.advance(1);
    }
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Ok(EvalStats {
        mean,
        std: var.sqrt(),
        min: returns.iter().copied().fold(f64::INFINITY, f64::min),
        max: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}
