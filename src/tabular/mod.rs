//! Tabular Clipped Triple Q-learning and its relatives on finite MDPs with exact `Q*`:
//! the setting of the paper's Theorem 1 (Sec. 6.1, proof in A.1).
//!
//! - [`mdp`]: [`FiniteMdp`] (validated), random and maximization-bias generators, value
//!   iteration and policy evaluation.
//! - [`learner`]: the [`Learner`] trait and seven learners sharing one behaviour policy
//!   and one step-size [`Schedule`].
//! - [`experiment`]: runs learners over seeds and measures `||Q_t - Q*||_inf`, the bias,
//!   the gaps between tables and the left-action fraction; JSON report and figures.
//!
//! Reproducibility: every random stream is a `rand_chacha::ChaCha8Rng` seeded with the
//! base seed and put on its own stream number ([`rng_for`]): stream 0 draws the random
//! MDP, stream `1 + k` drives run `k` (table initialisation, behaviour, transitions,
//! rewards, table choice). All learners see the same stream for the same `k`.

pub mod common;
pub mod experiment;
pub mod learner;
pub mod mdp;

pub use common::{rng_for, TabularError};

pub use experiment::{
    run_experiment, run_learner, CheckedExperimentConfig, Checkpoint, ExperimentConfig,
    ExperimentReport, LearnerReport, RunTrace,
};
pub use learner::{
    make_learner, CheckedLearnerParams, Learner, LearnerKind, LearnerParams, Schedule, TableInit,
    Tables, Transition,
};
pub use mdp::{FiniteMdp, MdpKind, RewardNoise, Solution, StartState};
