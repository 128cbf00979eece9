//! What the tabular layer shares: its error type and the seeding of its generators.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The generator for `stream` under `seed` (stream 0: the MDP; 1 + k: run k).
pub fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Why a tabular MDP, learner or experiment was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TabularError {
    /// No states or no actions.
    #[error(
        "an MDP needs at least one state and one action, got {states} states and {actions} actions"
    )]
    EmptyMdp {
        /// The number of states given.
        states: usize,
        /// The number of actions given.
        actions: usize,
    },
    /// An array whose shape disagrees with the MDP's `[S, A]`.
    #[error("{what} has shape {got:?}, expected {expected:?}")]
    ShapeMismatch {
        /// Which array.
        what: &'static str,
        /// The shape it should have.
        expected: Vec<usize>,
        /// The shape it has.
        got: Vec<usize>,
    },
    /// A negative or non-finite transition (or policy) probability.
    #[error("P[{s}, {a}, {s2}] = {p} is not a probability (must be finite and >= 0)")]
    BadProbability {
        /// The state.
        s: usize,
        /// The action.
        a: usize,
        /// The next state (for a policy, `s` again).
        s2: usize,
        /// The offending value.
        p: f64,
    },
    /// A probability row that does not sum to 1 within
    /// [`PROBABILITY_TOLERANCE`](super::mdp::PROBABILITY_TOLERANCE).
    #[error("probabilities of row ({s}, {a}) sum to {sum}, not 1 (tolerance 1e-9)")]
    RowSum {
        /// The state.
        s: usize,
        /// The action (0 for a policy row).
        a: usize,
        /// What the row sums to.
        sum: f64,
    },
    /// A NaN or infinite reward mean.
    #[error("reward mean r({s}, {a}) = {value} is not finite")]
    NonFiniteReward {
        /// The state.
        s: usize,
        /// The action.
        a: usize,
        /// The offending mean.
        value: f64,
    },
    /// A negative or non-finite reward-noise standard deviation.
    #[error("reward noise std of ({s}, {a}) = {std} must be finite and >= 0")]
    BadRewardNoise {
        /// The state.
        s: usize,
        /// The action.
        a: usize,
        /// The offending standard deviation.
        std: f64,
    },
    /// A discount outside `[0, 1)` (Theorem 1 takes `gamma in [0, 1)`).
    #[error("gamma must lie in [0, 1), got {0}")]
    GammaOutOfRange(f64),
    /// No non-terminal state.
    #[error("every state is terminal: nothing to learn")]
    AllTerminal,
    /// A fixed start state that does not exist or is terminal.
    #[error("start state {state} is out of range (0..{states}) or terminal")]
    BadStartState {
        /// The start state given.
        state: usize,
        /// The number of states.
        states: usize,
    },
    /// A Dirichlet concentration for [`FiniteMdp::random`](super::mdp::FiniteMdp::random) that is not positive and finite.
    #[error("the Dirichlet concentration must be finite and > 0, got {0}")]
    BadConcentration(f64),
    /// [`FiniteMdp::max_bias`](super::mdp::FiniteMdp::max_bias) with fewer than two actions in `B`.
    #[error("the maximization-bias MDP needs at least 2 actions in B, got {0}")]
    TooFewBActions(usize),
    /// A solver tolerance that is not positive and finite.
    #[error("solver tolerance must be finite and > 0, got {0}")]
    BadTolerance(f64),
    /// Value iteration or policy evaluation hit its iteration cap.
    #[error("the solver did not converge in {iterations} iterations")]
    SolverDidNotConverge {
        /// The cap it reached.
        iterations: usize,
    },
    /// A Robbins-Monro exponent outside `(0.5, 1]` (Theorem 1, condition (iv)).
    #[error("omega must lie in (0.5, 1] for the Robbins-Monro schedule 1/(n+1)^omega, got {0}")]
    OmegaOutOfRange(f64),
    /// A constant step size outside `(0, 1]`.
    #[error("constant step size alpha must lie in (0, 1], got {0}")]
    AlphaOutOfRange(f64),
    /// An exploration rate outside `[0, 1]`.
    #[error("epsilon must lie in [0, 1], got {0}")]
    EpsilonOutOfRange(f64),
    /// A non-finite or huge initial value or a negative half-width
    /// ([`TableInit`](super::learner::TableInit)).
    #[error("table initialisation value must be finite and at most 1e300 in magnitude (and a half-width >= 0), got {0}")]
    BadInit(f64),
    /// Maxmin Q-learning with no tables.
    #[error("Maxmin Q-learning needs at least 1 table, got {0}")]
    MaxminTables(usize),
    /// An experiment with no seeds.
    #[error("the number of seeds must be at least 1, got 0")]
    ZeroSeeds,
    /// An experiment with no steps.
    #[error("the number of steps must be at least 1, got 0")]
    ZeroSteps,
    /// An experiment with no checkpoints.
    #[error("the number of checkpoints must be at least 1, got 0")]
    ZeroCheckpoints,
    /// A learner name that [`LearnerKind`](super::learner::LearnerKind) does not know.
    #[error("unknown learner '{0}' (known: q_learning, double_q, clipped_double_q, clipped_triple_q, clipped_triple_q_one_table, maxmin_q, tadd)")]
    UnknownLearner(String),
    /// An empty learner list.
    #[error("no learners given")]
    NoLearners,
    /// A target rule that refused its parameters (TADD's `beta`).
    #[error(transparent)]
    Target(#[from] crate::targets::TargetError),
}
