//! Finite MDPs: transition probabilities `P[s, a, s']`, reward means and a reward-noise
//! law per `(s, a)`, terminal states and a discount, validated on construction; two
//! generators (seeded random MDPs, Sutton and Barto's maximization-bias MDP) and the
//! exact solutions (value iteration for `Q*`, policy evaluation for `Q^pi`).

use super::common::TabularError;
use crate::progress::{Progress, Silent};
use crate::resources::{mul, sum};
use ndarray::{Array2, Array3, ArrayView1};
use rand::Rng;
use rand_distr::{Distribution, Gamma, StandardNormal};
use serde::Serialize;

/// Probability rows must sum to 1 within this.
pub const PROBABILITY_TOLERANCE: f64 = 1e-9;

/// The noise added to the mean reward of `(s, a)` each time it is taken.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "law", rename_all = "snake_case")]
pub enum RewardNoise {
    /// `r = r̄(s, a)`.
    None,
    /// `r = r̄(s, a) + std * N(0, 1)`.
    Gaussian {
        /// The standard deviation, finite and `>= 0`.
        std: f64,
    },
}

impl RewardNoise {
    /// Variance of the law (Theorem 1, condition (v), asks it to be finite).
    pub fn variance(&self) -> f64 {
        match *self {
            RewardNoise::None => 0.0,
            RewardNoise::Gaussian { std } => std * std,
        }
    }

    /// One draw of the noise (0 for [`RewardNoise::None`], without touching `rng`).
    #[inline]
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        match *self {
            RewardNoise::None => 0.0,
            RewardNoise::Gaussian { std } => {
                let z: f64 = StandardNormal.sample(rng);
                std * z
            }
        }
    }
}

/// What an MDP is, for reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum MdpKind {
    /// Built by hand with [`FiniteMdp::new`].
    Custom,
    /// [`FiniteMdp::random`].
    Random {
        /// The symmetric Dirichlet concentration of each row of `P`.
        dirichlet_concentration: f64,
        /// The Gaussian reward noise's standard deviation.
        reward_noise_std: f64,
        /// The seed the MDP was drawn from.
        seed: u64,
    },
    /// [`FiniteMdp::max_bias`].
    MaxBias {
        /// The number of actions in `B`.
        b_actions: usize,
        /// The mean reward of `B`'s actions (-0.1).
        b_reward_mean: f64,
        /// Its standard deviation (1).
        b_reward_std: f64,
    },
}

/// Where episodes start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StartState {
    /// Always this state.
    Fixed(usize),
    /// Uniformly among the non-terminal states.
    Uniform,
}

/// A finite MDP. Entries of terminal states are never used: a transition into a terminal
/// state does not bootstrap, and `Q*(terminal, .) = 0`.
#[derive(Debug, Clone)]
pub struct FiniteMdp {
    /// `P[s, a, s']`.
    transitions: Array3<f64>,
    /// `r̄(s, a)`.
    reward_mean: Array2<f64>,
    /// The noise law of `r(s, a)`.
    reward_noise: Array2<RewardNoise>,
    terminal: Vec<bool>,
    /// Actions available in `s` are `0..actions_at[s]` (all of them unless a generator
    /// says otherwise).
    actions_at: Vec<usize>,
    gamma: f64,
    start: StartState,
    kind: MdpKind,
    /// Walker alias tables, one per `(s, a)`: entry `(s * A + a) * S + k` holds the
    /// probability of keeping `k` and the alternative (one flat vector: one load per draw).
    alias: Vec<(f64, u32)>,
}

impl FiniteMdp {
    /// Validates and builds an MDP.
    ///
    /// Errors: shapes that disagree (`P` is `[S, A, S]`, rewards and noise `[S, A]`,
    /// `terminal` has `S` entries), no states or actions, a negative probability, a row
    /// of `P` that does not sum to 1 within [`PROBABILITY_TOLERANCE`], a non-finite
    /// reward mean or noise scale (or a negative one), `gamma` outside `[0, 1)`, a start
    /// state out of range or terminal, or every state terminal.
    ///
    /// ```
    /// use ndarray::{array, Array2};
    /// use opac::tabular::{FiniteMdp, RewardNoise, StartState, TabularError};
    ///
    /// // State 0: action 0 ends the episode with reward 1, action 1 stays with reward 0.
    /// // State 1 is terminal (its row is never used, but must still be a distribution).
    /// let p = array![[[0.0, 1.0], [1.0, 0.0]], [[0.0, 1.0], [0.0, 1.0]]]; // P[s, a, s']
    /// let r = array![[1.0, 0.0], [0.0, 0.0]];
    /// let noise = Array2::from_elem((2, 2), RewardNoise::None);
    /// let terminal = vec![false, true];
    /// let start = StartState::Fixed(0);
    /// let mdp = FiniteMdp::new(p.clone(), r.clone(), noise.clone(), terminal.clone(), 0.9, start)?;
    /// assert_eq!((mdp.n_states(), mdp.n_actions()), (2, 2));
    ///
    /// // Q*(0, end) = 1, Q*(0, stay) = 0.9 * 1, Q*(terminal, .) = 0.
    /// let q = mdp.value_iteration(1e-12, &opac::progress::Silent)?.q;
    /// assert!((q[[0, 0]] - 1.0).abs() < 1e-9);
    /// assert!((q[[0, 1]] - 0.9).abs() < 1e-9);
    /// assert_eq!(q[[1, 0]], 0.0);
    ///
    /// // A row of P that sums to 1.5 is refused, and so are gamma = 1 and a terminal start.
    /// let mut bad = p.clone();
    /// bad[[0, 1, 0]] = 1.5;
    /// let err = FiniteMdp::new(bad, r.clone(), noise.clone(), terminal.clone(), 0.9, start);
    /// assert!(matches!(err, Err(TabularError::RowSum { s: 0, a: 1, .. })));
    /// let err = FiniteMdp::new(p.clone(), r.clone(), noise.clone(), terminal.clone(), 1.0, start);
    /// assert!(matches!(err, Err(TabularError::GammaOutOfRange(g)) if g == 1.0));
    /// let err = FiniteMdp::new(p, r, noise, terminal, 0.9, StartState::Fixed(1));
    /// assert!(matches!(err, Err(TabularError::BadStartState { state: 1, states: 2 })));
    /// # Ok::<(), TabularError>(())
    /// ```
    pub fn new(
        transitions: Array3<f64>,
        reward_mean: Array2<f64>,
        reward_noise: Array2<RewardNoise>,
        terminal: Vec<bool>,
        gamma: f64,
        start: StartState,
    ) -> Result<Self, TabularError> {
        let (n_s, n_a, n_s2) = transitions.dim();
        if n_s == 0 || n_a == 0 {
            return Err(TabularError::EmptyMdp {
                states: n_s,
                actions: n_a,
            });
        }
        let shape = |what: &'static str, expected: Vec<usize>, got: &[usize]| {
            if expected.as_slice() == got {
                Ok(())
            } else {
                Err(TabularError::ShapeMismatch {
                    what,
                    expected,
                    got: got.to_vec(),
                })
            }
        };
        shape(
            "transitions P[s, a, s']",
            vec![n_s, n_a, n_s],
            &[n_s, n_a, n_s2],
        )?;
        shape("reward means", vec![n_s, n_a], reward_mean.shape())?;
        shape("reward noise", vec![n_s, n_a], reward_noise.shape())?;
        shape("terminal flags", vec![n_s], &[terminal.len()])?;
        for s in 0..n_s {
            for a in 0..n_a {
                let mut sum = 0.0;
                for s2 in 0..n_s {
                    let p = transitions[[s, a, s2]];
                    if !(p >= 0.0 && p.is_finite()) {
                        return Err(TabularError::BadProbability { s, a, s2, p });
                    }
                    sum += p;
                }
                if (sum - 1.0).abs() > PROBABILITY_TOLERANCE {
                    return Err(TabularError::RowSum { s, a, sum });
                }
                let r = reward_mean[[s, a]];
                if !r.is_finite() {
                    return Err(TabularError::NonFiniteReward { s, a, value: r });
                }
                if let RewardNoise::Gaussian { std } = reward_noise[[s, a]] {
                    if !(std.is_finite() && std >= 0.0) {
                        return Err(TabularError::BadRewardNoise { s, a, std });
                    }
                }
            }
        }
        if !(0.0..1.0).contains(&gamma) {
            return Err(TabularError::GammaOutOfRange(gamma));
        }
        if terminal.iter().all(|&t| t) {
            return Err(TabularError::AllTerminal);
        }
        if let StartState::Fixed(s) = start {
            if s >= n_s || terminal[s] {
                return Err(TabularError::BadStartState {
                    state: s,
                    states: n_s,
                });
            }
        }
        let (alias_prob, alias_idx) = build_alias_tables(&transitions);
        let alias = alias_prob
            .iter()
            .copied()
            .zip(alias_idx.iter().copied())
            .collect();
        Ok(FiniteMdp {
            transitions,
            reward_mean,
            reward_noise,
            terminal,
            actions_at: vec![n_a; n_s],
            gamma,
            start,
            kind: MdpKind::Custom,
            alias,
        })
    }

    /// A seeded random MDP with no terminal states: each row `P[s, a, .]` is drawn from a
    /// symmetric Dirichlet(`concentration`), each reward mean from N(0, 1), and the reward
    /// noise is Gaussian with standard deviation `noise_std` everywhere. Episodes never
    /// end; the learner starts in a uniformly drawn state.
    pub fn random(
        states: usize,
        actions: usize,
        gamma: f64,
        concentration: f64,
        noise_std: f64,
        seed: u64,
    ) -> Result<Self, TabularError> {
        if states == 0 || actions == 0 {
            return Err(TabularError::EmptyMdp { states, actions });
        }
        if !(concentration.is_finite() && concentration > 0.0) {
            return Err(TabularError::BadConcentration(concentration));
        }
        let mut rng = super::common::rng_for(seed, 0);
        let gamma_law = Gamma::new(concentration, 1.0)
            .map_err(|_| TabularError::BadConcentration(concentration))?;
        let mut p = Array3::zeros((states, actions, states));
        for s in 0..states {
            for a in 0..actions {
                // Dirichlet by normalised Gamma draws; a row that underflows to all zeros
                // (tiny concentrations) falls back to one certain successor.
                let mut sum = 0.0;
                for s2 in 0..states {
                    let g: f64 = gamma_law.sample(&mut rng);
                    p[[s, a, s2]] = g;
                    sum += g;
                }
                if sum > 0.0 {
                    p.slice_mut(ndarray::s![s, a, ..]).mapv_inplace(|g| g / sum);
                } else {
                    p[[s, a, rng.gen_range(0..states)]] = 1.0;
                }
            }
        }
        let r = Array2::from_shape_fn((states, actions), |_| {
            let z: f64 = StandardNormal.sample(&mut rng);
            z
        });
        let noise = Array2::from_elem((states, actions), RewardNoise::Gaussian { std: noise_std });
        let mut mdp = FiniteMdp::new(p, r, noise, vec![false; states], gamma, StartState::Uniform)?;
        mdp.kind = MdpKind::Random {
            dirichlet_concentration: concentration,
            reward_noise_std: noise_std,
            seed,
        };
        Ok(mdp)
    }

    /// The maximization-bias MDP of Sutton and Barto (2018), Example 6.7.
    ///
    /// States: `A` (0, the start), `B` (1) and the terminal state (2). In `A`, action
    /// [`MAX_BIAS_LEFT`] leads to `B` and [`MAX_BIAS_RIGHT`] ends the episode, both with
    /// reward 0. In `B`, every one of `b_actions` actions ends the episode with reward
    /// N(-0.1, 1) (`b_actions >= 2`; the book uses 10). `A` has only two real actions; its
    /// other slots copy "right" so that the table is rectangular, and are left out of
    /// every measurement and of the greedy choice — see [`FiniteMdp::valid_actions`].
    ///
    /// Here `Q*(A, left) = -0.1 gamma < 0 = Q*(A, right)`: right is optimal, and
    /// epsilon-greedy takes left with probability `epsilon / 2` at best.
    pub fn max_bias(b_actions: usize, gamma: f64) -> Result<Self, TabularError> {
        if b_actions < 2 {
            return Err(TabularError::TooFewBActions(b_actions));
        }
        let n_a = b_actions;
        let (sa, sb, term) = (MAX_BIAS_A, 1, 2);
        let mut p = Array3::zeros((3, n_a, 3));
        let mut r = Array2::zeros((3, n_a));
        let mut noise = Array2::from_elem((3, n_a), RewardNoise::None);
        for a in 0..n_a {
            p[[sa, a, if a == MAX_BIAS_LEFT { sb } else { term }]] = 1.0;
            p[[sb, a, term]] = 1.0;
            p[[term, a, term]] = 1.0;
            r[[sb, a]] = MAX_BIAS_B_MEAN;
            noise[[sb, a]] = RewardNoise::Gaussian {
                std: MAX_BIAS_B_STD,
            };
        }
        let mut mdp = FiniteMdp::new(
            p,
            r,
            noise,
            vec![false, false, true],
            gamma,
            StartState::Fixed(sa),
        )?;
        mdp.actions_at[sa] = 2;
        mdp.kind = MdpKind::MaxBias {
            b_actions,
            b_reward_mean: MAX_BIAS_B_MEAN,
            b_reward_std: MAX_BIAS_B_STD,
        };
        Ok(mdp)
    }

    /// The number S of states.
    pub fn n_states(&self) -> usize {
        self.transitions.dim().0
    }

    /// The number A of action slots per state (see [`FiniteMdp::actions_at`]).
    pub fn n_actions(&self) -> usize {
        self.transitions.dim().1
    }

    /// The discount, in `[0, 1)`.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// How the MDP was made.
    pub fn kind(&self) -> &MdpKind {
        &self.kind
    }

    /// Where episodes start.
    pub fn start(&self) -> StartState {
        self.start
    }

    /// `P[s, a, s']`.
    pub fn transitions(&self) -> &Array3<f64> {
        &self.transitions
    }

    /// `r̄[s, a]`.
    pub fn reward_mean(&self) -> &Array2<f64> {
        &self.reward_mean
    }

    /// The reward-noise law of each `(s, a)`.
    pub fn reward_noise(&self) -> &Array2<RewardNoise> {
        &self.reward_noise
    }

    /// Whether `s` is terminal.
    #[inline]
    pub fn is_terminal(&self, s: usize) -> bool {
        self.terminal[s]
    }

    /// The terminal flag of every state.
    pub fn terminal(&self) -> &[bool] {
        &self.terminal
    }

    /// How many actions `s` offers: they are `0..actions_at(s)`.
    #[inline]
    pub fn actions_at(&self, s: usize) -> usize {
        self.actions_at[s]
    }

    /// The `(s, a)` pairs that exist and are measured: the available actions of every
    /// non-terminal state. `valid[s, a]`.
    pub fn valid_actions(&self) -> Array2<bool> {
        Array2::from_shape_fn((self.n_states(), self.n_actions()), |(s, a)| {
            !self.terminal[s] && a < self.actions_at[s]
        })
    }

    /// Draws a start state.
    pub fn sample_start<R: Rng + ?Sized>(&self, rng: &mut R) -> usize {
        match self.start {
            StartState::Fixed(s) => s,
            StartState::Uniform => loop {
                let s = rng.gen_range(0..self.n_states());
                if !self.terminal[s] {
                    return s;
                }
            },
        }
    }

    /// Draws `s' ~ P[s, a, .]` in O(1) with Walker's alias method.
    #[inline]
    pub fn sample_next<R: Rng + ?Sized>(&self, s: usize, a: usize, rng: &mut R) -> usize {
        let n = self.n_states();
        let k = rng.gen_range(0..n);
        let (prob, alias) = self.alias[(s * self.n_actions() + a) * n + k];
        if rng.gen::<f64>() < prob {
            k
        } else {
            alias as usize
        }
    }

    /// Draws `r(s, a) = r̄(s, a) + noise`.
    #[inline]
    pub fn sample_reward<R: Rng + ?Sized>(&self, s: usize, a: usize, rng: &mut R) -> f64 {
        self.reward_mean[[s, a]] + self.reward_noise[[s, a]].sample(rng)
    }

    /// One Bellman backup of `q` under the policy operator `v(s') = sum_a' pi(a'|s') q(s', a')`
    /// (or the optimality operator `max_a' q(s', a')` when `policy` is `None`):
    /// `(T q)(s, a) = r̄(s, a) + gamma sum_s' P(s'|s, a) (1 - terminal(s')) v(s')`.
    fn backup(&self, q: &Array2<f64>, policy: Option<&Array2<f64>>) -> Array2<f64> {
        let (n_s, n_a) = (self.n_states(), self.n_actions());
        let valid = self.valid_actions();
        let v: Vec<f64> = (0..n_s)
            .map(|s| {
                if self.terminal[s] {
                    return 0.0;
                }
                let row = q.row(s);
                match policy {
                    Some(pi) => row.iter().zip(pi.row(s)).map(|(q, p)| q * p).sum(),
                    None => max_over_valid(row, valid.row(s)),
                }
            })
            .collect();
        Array2::from_shape_fn((n_s, n_a), |(s, a)| {
            if self.terminal[s] || a >= self.actions_at[s] {
                return 0.0;
            }
            let mut ev = 0.0;
            for (s2, &v2) in v.iter().enumerate() {
                ev += self.transitions[[s, a, s2]] * v2;
            }
            self.reward_mean[[s, a]] + self.gamma * ev
        })
    }

    /// Iterates `q <- T q` from zero until `||q_{k+1} - q_k||_inf <= tol (1 - gamma) / gamma`,
    /// which bounds `||q_{k+1} - q_fixed||_inf <= tol` (T is a gamma-contraction).
    ///
    /// `progress` gets a total of [`FiniteMdp::backup_bound`] backups and an advance per
    /// backup; at convergence the rest of the total at once.
    fn iterate(
        &self,
        policy: Option<&Array2<f64>>,
        tol: f64,
        progress: &dyn Progress,
    ) -> Result<Solution, TabularError> {
        if !(tol.is_finite() && tol > 0.0) {
            return Err(TabularError::BadTolerance(tol));
        }
        let mut q = Array2::zeros((self.n_states(), self.n_actions()));
        let threshold = if self.gamma > 0.0 {
            tol * (1.0 - self.gamma) / self.gamma
        } else {
            f64::INFINITY
        };
        let total = self.backup_bound(threshold) as u64;
        progress.set_total(total);
        for iterations in 1..=MAX_SOLVER_ITERATIONS {
            let next = self.backup(&q, policy);
            let change = (&next - &q).iter().fold(0.0f64, |m, d| m.max(d.abs()));
            q = next;
            // Rounding may take a backup more than the bound: the count stops at it.
            if iterations as u64 <= total {
                progress.advance(1);
            }
            if change <= threshold {
                progress.advance(total - (iterations as u64).min(total));
                return Ok(Solution {
                    q,
                    iterations,
                    error_bound: tol,
                });
            }
        }
        Err(TabularError::SolverDidNotConverge {
            iterations: MAX_SOLVER_ITERATIONS,
        })
    }

    /// The most backups [`FiniteMdp::value_iteration`] or policy evaluation can take to
    /// reach `||q_{k+1} - q_k||_inf <= threshold` from zero: the first backup changes `q`
    /// by `R = max |r̄|` and the k-th by at most `gamma^(k-1) R`, so
    /// `1 + ceil(ln(threshold / R) / ln gamma)`, capped at the solvers' iteration limit.
    fn backup_bound(&self, threshold: f64) -> usize {
        let r = self.reward_mean.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if r <= threshold || self.gamma == 0.0 {
            return 1;
        }
        let k = 1.0 + ((threshold / r).ln() / self.gamma.ln()).ceil();
        if k.is_finite() {
            (k as usize).clamp(1, MAX_SOLVER_ITERATIONS)
        } else {
            MAX_SOLVER_ITERATIONS
        }
    }

    /// `Q*` by value iteration, to within `tol` in the sup norm.
    ///
    /// Progress goes to `progress` ([`Silent`] ignores it),
    /// reporting its backups: a total bounded from the rewards and `gamma` (at most the
    /// solver's iteration limit), one advance per backup, the rest of the total at
    /// convergence.
    pub fn value_iteration(
        &self,
        tol: f64,
        progress: &dyn Progress,
    ) -> Result<Solution, TabularError> {
        self.iterate(None, tol, progress)
    }

    /// The bytes that drawing (or building) and solving an MDP of `states` x `actions`
    /// need at their peak, saturating: `P[s, a, s']` (8 bytes an entry), its alias
    /// tables (16) and their scratch while they are built (12), so 36 bytes per
    /// `(s, a, s')`; then the reward and noise arrays and value iteration's few
    /// `[S, A]` arrays.
    pub fn memory_needed(states: usize, actions: usize) -> u64 {
        let sa = mul(states as u64, actions as u64);
        sum([
            mul(mul(sa, states as u64), 36),
            mul(sa, 80),
            mul(states as u64, 32),
        ])
    }

    /// `Q^pi` of a stochastic policy `pi[s, a]` (rows of non-terminal states sum to 1),
    /// by iterative policy evaluation to within `tol`.
    pub fn policy_evaluation(&self, pi: &Array2<f64>, tol: f64) -> Result<Solution, TabularError> {
        let (n_s, n_a) = (self.n_states(), self.n_actions());
        if pi.shape() != [n_s, n_a] {
            return Err(TabularError::ShapeMismatch {
                what: "policy pi[s, a]",
                expected: vec![n_s, n_a],
                got: pi.shape().to_vec(),
            });
        }
        for s in (0..n_s).filter(|&s| !self.terminal[s]) {
            let mut sum = 0.0;
            for a in 0..n_a {
                let p = pi[[s, a]];
                if !(p >= 0.0 && p.is_finite()) {
                    return Err(TabularError::BadProbability { s, a, s2: s, p });
                }
                sum += p;
            }
            if (sum - 1.0).abs() > PROBABILITY_TOLERANCE {
                return Err(TabularError::RowSum { s, a: 0, sum });
            }
        }
        self.iterate(Some(pi), tol, &Silent)
    }
}

/// The result of value iteration or policy evaluation.
#[derive(Debug, Clone)]
pub struct Solution {
    /// `Q[s, a]`; zero on terminal states.
    pub q: Array2<f64>,
    /// The backups made.
    pub iterations: usize,
    /// `||q - Q_exact||_inf <= error_bound`.
    pub error_bound: f64,
}

/// The default tolerance of the exact solutions.
pub const SOLVER_TOLERANCE: f64 = 1e-10;
const MAX_SOLVER_ITERATIONS: usize = 1_000_000;

/// The maximization-bias MDP's "left" action in state `A` (to `B`).
pub const MAX_BIAS_LEFT: usize = 0;
/// The maximization-bias MDP's "right" action in state `A` (ends the episode; optimal).
pub const MAX_BIAS_RIGHT: usize = 1;
/// The state `A` of the maximization-bias MDP.
pub const MAX_BIAS_A: usize = 0;
const MAX_BIAS_B_MEAN: f64 = -0.1;
const MAX_BIAS_B_STD: f64 = 1.0;

fn max_over_valid(row: ArrayView1<f64>, valid: ArrayView1<bool>) -> f64 {
    row.iter()
        .zip(valid)
        .filter(|(_, &ok)| ok)
        .map(|(&q, _)| q)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Walker's alias tables (Vose's construction) for every row of `P`.
fn build_alias_tables(p: &Array3<f64>) -> (Array3<f64>, Array3<u32>) {
    let (n_s, n_a, n) = p.dim();
    let mut prob = Array3::zeros((n_s, n_a, n));
    let mut idx = Array3::zeros((n_s, n_a, n));
    let mut small = Vec::with_capacity(n);
    let mut large = Vec::with_capacity(n);
    let mut scaled = vec![0.0; n];
    for s in 0..n_s {
        for a in 0..n_a {
            small.clear();
            large.clear();
            for k in 0..n {
                scaled[k] = p[[s, a, k]] * n as f64;
                if scaled[k] < 1.0 {
                    small.push(k);
                } else {
                    large.push(k);
                }
            }
            while let (Some(&l), Some(&g)) = (small.last(), large.last()) {
                small.pop();
                prob[[s, a, l]] = scaled[l];
                idx[[s, a, l]] = g as u32;
                scaled[g] = (scaled[g] + scaled[l]) - 1.0;
                if scaled[g] < 1.0 {
                    large.pop();
                    small.push(g);
                }
            }
            // Left-overs are 1 up to rounding.
            for &k in large.iter().chain(small.iter()) {
                prob[[s, a, k]] = 1.0;
                idx[[s, a, k]] = k as u32;
            }
        }
    }
    (prob, idx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::testing::Recorder;

    /// One state and one action, reward 1 (mean), looping on itself: backup k gives
    /// `q_k = (1 - gamma^k) / (1 - gamma)` and changes q by `gamma^(k-1)`.
    fn self_loop(gamma: f64) -> FiniteMdp {
        FiniteMdp::new(
            Array3::ones((1, 1, 1)),
            Array2::ones((1, 1)),
            Array2::from_elem((1, 1), RewardNoise::None),
            vec![false],
            gamma,
            StartState::Uniform,
        )
        .unwrap()
    }

    // At gamma 0.9 and tol 1e-3 the rule `change <= tol (1 - gamma) / gamma = 1.11e-4`
    // first holds at backup 88 (0.9^87 = 1.04e-4, 0.9^86 = 1.15e-4), where the error
    // 10 * 0.9^88 = 9.3e-4 is within tol (at backup 87 it would be 1.04e-3). The bound
    // 1 + ceil(ln(1.11e-4) / ln 0.9) is 88 too: one advance per backup, then the rest
    // (none) at once.
    #[test]
    fn value_iteration_stops_at_the_first_backup_its_bound_allows() {
        let progress = Recorder::default();
        let solution = self_loop(0.9).value_iteration(1e-3, &progress).unwrap();
        assert_eq!(solution.iterations, 88);
        let error = (solution.q[[0, 0]] - 10.0).abs();
        assert!((9.3e-4..=1e-3).contains(&error), "{error}");
        assert_eq!(progress.counts(), vec![(88, 88, 89)]);
        // A reward of 3 scales the first change: 3 * 0.9^(k-1) <= 1.11e-4 first at
        // backup 98, and the bound 1 + ceil(ln(1.11e-4 / 3) / ln 0.9) is 98 too.
        let mut three = self_loop(0.9);
        three.reward_mean.fill(3.0);
        let progress = Recorder::default();
        let solution = three.value_iteration(1e-3, &progress).unwrap();
        assert_eq!(solution.iterations, 98);
        assert!((solution.q[[0, 0]] - 30.0).abs() <= 1e-3);
        assert_eq!(progress.counts(), vec![(98, 98, 99)]);
        // Rewards of 0 converge at the first backup, and the bound says so.
        let mut zero = self_loop(0.9);
        zero.reward_mean.fill(0.0);
        let progress = Recorder::default();
        let solution = zero.value_iteration(1e-3, &progress).unwrap();
        assert_eq!(solution.iterations, 1);
        assert_eq!(progress.counts(), vec![(1, 1, 2)]);
    }

    // A terminal state's values are 0 whatever its reward and transitions say.
    #[test]
    fn terminal_states_are_worth_nothing() {
        let mdp = FiniteMdp::new(
            Array3::from_elem((2, 2, 2), 0.5),
            Array2::from_elem((2, 2), 1.0),
            Array2::from_elem((2, 2), RewardNoise::None),
            vec![false, true],
            0.5,
            StartState::Uniform,
        )
        .unwrap();
        let q = mdp.value_iteration(1e-12, &Silent).unwrap().q;
        assert_eq!(q.row(1).to_vec(), vec![0.0, 0.0]);
        // Q(0, a) = 1 + 0.5 (0.5 V(0) + 0.5 * 0) with V(0) = Q(0, a): 4/3.
        assert!((q[[0, 0]] - 4.0 / 3.0).abs() < 1e-11, "{q}");
    }
}
