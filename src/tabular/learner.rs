//! The tabular learners behind one [`Learner`] trait.
//!
//! All of them share
//! - the **behaviour policy**: epsilon-greedy on the *mean* of the learner's tables
//!   (`argmax_a (1/M) sum_i Q^i(s, a)`, ties broken uniformly at random; with probability
//!   epsilon a uniformly random available action instead), see [`Tables::act`];
//! - the **step sizes** of a [`Schedule`]: `alpha = 1 / (n + 1)^omega` where `n` is the
//!   number of updates the table entry has received *including this one* (so the first
//!   update uses `2^-omega`, not 1, and tables started apart stay apart for a while), or a
//!   constant alpha;
//! - the **initialisation** of a [`TableInit`], drawn independently per table entry.
//!
//! Every target value goes through [`crate::targets`]: `td_target` for
//! `y = r + gamma (1 - terminal) v`, and `TargetRule` (`min`, `mst`, `tadd`) for the
//! value `v` that combines several tables' estimates at the next state.
//!
//! | learner | tables | `v(s')` | tables updated per step |
//! |---|---|---|---|
//! | `q_learning` | 1 | `max_a Q(s', a)` | the one |
//! | `double_q` (van Hasselt 2010) | 2 | `Q^j(s', argmax_a Q^i(s', a))`, `i` random, `j` the other | `i` |
//! | `clipped_double_q` (Fujimoto et al. 2018, App. A) | 2 | `min(Q^A, Q^B)(s', a*)`, `a* = argmax Q^A(s', .)` | both |
//! | `clipped_triple_q` (paper Thm. 1, A.1) | 3 | `mst(Q^A, Q^B, Q^C)(s', a*)`, `a* = argmax Q^A(s', .)` | all three |
//! | `clipped_triple_q_one_table` | 3 | `mst(Q^A, Q^B, Q^C)(s', a*)`, `a* = argmax Q^i(s', .)`, `i` random | `i` |
//! | `maxmin_q` (Lan et al. 2020) | N | `max_a min_k Q^k(s', a)` | one, at random |
//! | `tadd` (Wu et al. 2020, tabular) | 3 | `beta min(Q^A, Q^B)(s', a*) + (1 - beta) Q^C(s', a*)` | all three |
//!
//! Tabular TADD has no target networks, so its average of the third critic over the last
//! K target networks is the current third table (K = 1); beta defaults to 0.95 (paper
//! Table 4).

use super::common::TabularError;
use super::mdp::FiniteMdp;
use crate::targets::{td_target, RuleKind, TargetRule};
use ndarray::{Array2, Array3, ArrayView2, Axis};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

/// One observed step `(s_tm1, a_tm1, r_t, s_t)`, with whether `s_t` is terminal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// The state the action was taken in.
    pub s_tm1: usize,
    /// The action taken.
    pub a_tm1: usize,
    /// The reward received.
    pub r_t: f64,
    /// The next state.
    pub s_t: usize,
    /// Whether `s_t` is terminal, so that the target does not bootstrap.
    pub terminal_t: bool,
}

/// What one update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateInfo {
    /// The target `y` the updated table(s) moved toward.
    pub target: f64,
    /// The step size used.
    pub alpha: f64,
    /// The table updated, or `None` when every table was.
    pub table: Option<usize>,
}

/// Step sizes `alpha_t(s, a)`, chosen per run.
#[derive(Debug, Clone)]
pub enum Schedule {
    /// `alpha = 1 / (n + 1)^omega`, `omega in (0.5, 1]`: `sum alpha = inf`, `sum alpha^2 < inf`
    /// (Theorem 1, condition (iv)). `lut[n]` caches the first values.
    RobbinsMonro {
        /// The decay exponent.
        omega: f64,
        /// `lut[n] = (n + 1)^-omega` for the first `n`.
        lut: Arc<[f64]>,
    },
    /// A constant `alpha in (0, 1]`: `sum alpha^2 = inf`, so condition (iv) fails and the
    /// estimates keep fluctuating with variance of order alpha.
    Constant {
        /// The step size.
        alpha: f64,
    },
}

const ALPHA_LUT_LEN: usize = 1 << 16;
const MAX_ALPHA_LUT_LEN: usize = 1 << 22;

impl Schedule {
    /// `alpha = 1 / (n + 1)^omega`; refuses `omega` outside `(0.5, 1]`, where the
    /// Robbins-Monro conditions fail.
    pub fn robbins_monro(omega: f64) -> Result<Self, TabularError> {
        if !(omega > 0.5 && omega <= 1.0) {
            return Err(TabularError::OmegaOutOfRange(omega));
        }
        Ok(Schedule::RobbinsMonro {
            omega,
            lut: Self::table(omega, ALPHA_LUT_LEN),
        })
    }

    fn table(omega: f64, len: usize) -> Arc<[f64]> {
        (0..len).map(|n| ((n + 1) as f64).powf(-omega)).collect()
    }

    /// The same schedule with its cached values extended to cover `max_updates` updates
    /// of one entry (at most 2^22 of them: 32 MiB), so that long runs never compute a
    /// power in the hot loop. Each entry's count grows slowly, so the few cache lines in
    /// use stay warm even when the table is large.
    pub fn reserve(self, max_updates: usize) -> Self {
        match self {
            Schedule::RobbinsMonro { omega, lut } => {
                let len = max_updates.saturating_add(2).min(MAX_ALPHA_LUT_LEN);
                if len <= lut.len() {
                    Schedule::RobbinsMonro { omega, lut }
                } else {
                    Schedule::RobbinsMonro {
                        omega,
                        lut: Self::table(omega, len),
                    }
                }
            }
            constant => constant,
        }
    }

    /// A constant step size; refuses `alpha` outside `(0, 1]`.
    pub fn constant(alpha: f64) -> Result<Self, TabularError> {
        if !(alpha > 0.0 && alpha <= 1.0) {
            return Err(TabularError::AlphaOutOfRange(alpha));
        }
        Ok(Schedule::Constant { alpha })
    }

    /// The step size of the `n`-th update (`n >= 1`) of a table entry.
    #[inline]
    pub fn alpha(&self, n: u32) -> f64 {
        match self {
            Schedule::RobbinsMonro { omega, lut } => match lut.get(n as usize) {
                Some(&a) => a,
                None => (n as f64 + 1.0).powf(-omega),
            },
            Schedule::Constant { alpha } => *alpha,
        }
    }

    /// A short description for reports.
    pub fn describe(&self) -> String {
        match self {
            Schedule::RobbinsMonro { omega, .. } => format!("1/(n+1)^{omega}"),
            Schedule::Constant { alpha } => format!("constant {alpha}"),
        }
    }
}

/// The largest magnitude of an initial table value: the uniform draw's range, twice the
/// half-width, must stay finite (rand panics on one that overflows).
pub const MAX_INIT: f64 = 1e300;

/// How tables start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TableInit {
    /// Every entry 0.
    Zeros,
    /// Every entry this value.
    Constant(f64),
    /// Each entry of each table independently uniform in `[-half_width, half_width]`.
    Uniform {
        /// Half the width of the interval, `>= 0`.
        half_width: f64,
    },
}

impl TableInit {
    /// Refuses a non-finite value, one above [`MAX_INIT`] in magnitude, or a negative
    /// half-width; returns the initialisation it accepted (a part of
    /// [`CheckedLearnerParams`], which is what tables are built from).
    pub fn check(self) -> Result<TableInit, TabularError> {
        match self {
            TableInit::Zeros => Ok(self),
            TableInit::Constant(c) if c.is_finite() && c.abs() <= MAX_INIT => Ok(self),
            TableInit::Uniform { half_width } if (0.0..=MAX_INIT).contains(&half_width) => Ok(self),
            TableInit::Constant(v) | TableInit::Uniform { half_width: v } => {
                Err(TabularError::BadInit(v))
            }
        }
    }
}

/// The parameters every learner shares, plus the two that only some use.
#[derive(Debug, Clone)]
pub struct LearnerParams {
    /// Exploration rate of the epsilon-greedy behaviour policy.
    pub epsilon: f64,
    /// The step sizes.
    pub schedule: Schedule,
    /// How the tables start.
    pub init: TableInit,
    /// Number of tables of Maxmin Q-learning.
    pub maxmin_tables: usize,
    /// TADD's weight on `min(Q^A, Q^B)`.
    pub tadd_beta: f64,
}

impl LearnerParams {
    /// Refuses `epsilon` outside `[0, 1]`, a bad [`TableInit`], zero Maxmin tables and a
    /// TADD `beta` outside `[0, 1]`.
    pub fn check(&self) -> Result<CheckedLearnerParams, TabularError> {
        if !(0.0..=1.0).contains(&self.epsilon) {
            return Err(TabularError::EpsilonOutOfRange(self.epsilon));
        }
        self.init.check()?;
        if self.maxmin_tables == 0 {
            return Err(TabularError::MaxminTables(0));
        }
        TargetRule::new(RuleKind::Tadd, 3, self.tadd_beta)?;
        Ok(CheckedLearnerParams(self.clone()))
    }
}

/// [`LearnerParams`] that [`LearnerParams::check`] accepted: what tables and learners
/// are built from.
#[derive(Debug, Clone)]
pub struct CheckedLearnerParams(LearnerParams);

impl std::ops::Deref for CheckedLearnerParams {
    type Target = LearnerParams;
    fn deref(&self) -> &LearnerParams {
        &self.0
    }
}

/// The learners, by their report names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LearnerKind {
    /// [`QLearning`].
    QLearning,
    /// [`DoubleQ`].
    DoubleQ,
    /// [`RuleAtGreedy::clipped_double_q`].
    ClippedDoubleQ,
    /// [`RuleAtGreedy::clipped_triple_q`], the learner of Theorem 1.
    ClippedTripleQ,
    /// [`RuleAtGreedy::clipped_triple_q_one_table`].
    ClippedTripleQOneTable,
    /// [`MaxminQ`].
    MaxminQ,
    /// [`RuleAtGreedy::tadd`].
    Tadd,
}

impl LearnerKind {
    /// Every learner, in report order.
    pub const ALL: [LearnerKind; 7] = [
        LearnerKind::QLearning,
        LearnerKind::DoubleQ,
        LearnerKind::ClippedDoubleQ,
        LearnerKind::ClippedTripleQ,
        LearnerKind::ClippedTripleQOneTable,
        LearnerKind::MaxminQ,
        LearnerKind::Tadd,
    ];

    /// The snake_case name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            LearnerKind::QLearning => "q_learning",
            LearnerKind::DoubleQ => "double_q",
            LearnerKind::ClippedDoubleQ => "clipped_double_q",
            LearnerKind::ClippedTripleQ => "clipped_triple_q",
            LearnerKind::ClippedTripleQOneTable => "clipped_triple_q_one_table",
            LearnerKind::MaxminQ => "maxmin_q",
            LearnerKind::Tadd => "tadd",
        }
    }

    /// How many tables the learner keeps (Maxmin's from `params`).
    pub fn n_tables(self, params: &LearnerParams) -> usize {
        match self {
            LearnerKind::QLearning => 1,
            LearnerKind::DoubleQ | LearnerKind::ClippedDoubleQ => 2,
            LearnerKind::ClippedTripleQ | LearnerKind::ClippedTripleQOneTable => 3,
            LearnerKind::MaxminQ => params.maxmin_tables,
            LearnerKind::Tadd => 3,
        }
    }

    /// Parses a comma-separated list such as `q_learning,clipped_triple_q`.
    pub fn parse_list(list: &str) -> Result<Vec<LearnerKind>, TabularError> {
        let kinds = list
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(str::parse)
            .collect::<Result<Vec<_>, _>>()?;
        if kinds.is_empty() {
            return Err(TabularError::NoLearners);
        }
        Ok(kinds)
    }
}

impl fmt::Display for LearnerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LearnerKind {
    type Err = TabularError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        LearnerKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| TabularError::UnknownLearner(s.to_string()))
    }
}

/// `M` tables over `[S, A]`, stored as one `[S, A, M]` array so that the `M` estimates of
/// one `(s, a)` are contiguous (the slice a target rule reads), with per-entry update
/// counts, the behaviour policy and the step-size schedule.
#[derive(Debug, Clone)]
pub struct Tables {
    q: Array3<f64>,
    counts: Array3<u32>,
    actions_at: Vec<usize>,
    gamma: f64,
    epsilon: f64,
    schedule: Schedule,
}

impl Tables {
    /// `m` tables for `mdp`, initialised by `init` (terminal states and unavailable
    /// actions stay 0).
    pub fn new(
        mdp: &FiniteMdp,
        m: usize,
        params: &CheckedLearnerParams,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, TabularError> {
        let (n_s, n_a) = (mdp.n_states(), mdp.n_actions());
        let valid = mdp.valid_actions();
        let mut q = Array3::zeros((n_s, n_a, m));
        for ((s, a, _), v) in q.indexed_iter_mut() {
            if !valid[[s, a]] {
                continue;
            }
            *v = match params.init {
                TableInit::Zeros => 0.0,
                TableInit::Constant(c) => c,
                TableInit::Uniform { half_width } => {
                    if half_width > 0.0 {
                        rng.gen_range(-half_width..=half_width)
                    } else {
                        0.0
                    }
                }
            };
        }
        Ok(Tables {
            q,
            counts: Array3::zeros((n_s, n_a, m)),
            actions_at: (0..n_s).map(|s| mdp.actions_at(s)).collect(),
            gamma: mdp.gamma(),
            epsilon: params.epsilon,
            schedule: params.schedule.clone(),
        })
    }

    /// The number M of tables.
    pub fn n_tables(&self) -> usize {
        self.q.dim().2
    }

    /// All tables, `q[s, a, i]`.
    pub fn q(&self) -> &Array3<f64> {
        &self.q
    }

    /// All tables, mutably (to set up a test or a demo by hand).
    pub fn q_mut(&mut self) -> &mut Array3<f64> {
        &mut self.q
    }

    /// Table `i` as `[S, A]`.
    pub fn table(&self, i: usize) -> ArrayView2<'_, f64> {
        self.q.index_axis(Axis(2), i)
    }

    /// `(1/M) sum_i Q^i`, the estimate the behaviour policy acts on.
    pub fn mean_table(&self) -> Array2<f64> {
        self.q.mean_axis(Axis(2)).expect("at least one table")
    }

    /// Update counts `n[s, a, i]`.
    pub fn counts(&self) -> &Array3<u32> {
        &self.counts
    }

    /// The `M` estimates of `(s, a)`.
    #[inline]
    pub fn values_at(&self, s: usize, a: usize) -> &[f64] {
        let m = self.n_tables();
        let n_a = self.q.dim().1;
        let base = (s * n_a + a) * m;
        &self.q.as_slice().expect("standard layout")[base..base + m]
    }

    /// The behaviour policy: epsilon-greedy on the mean of the tables.
    #[inline]
    pub fn act(&self, s: usize, rng: &mut ChaCha8Rng) -> usize {
        let k = self.actions_at[s];
        if self.epsilon > 0.0 && rng.gen::<f64>() < self.epsilon {
            return rng.gen_range(0..k);
        }
        let m = self.n_tables();
        let n_a = self.q.dim().1;
        let row = &self.q.as_slice().expect("standard layout")[s * n_a * m..(s * n_a + k) * m];
        // The sum orders actions as the mean does.
        argmax_random_ties(k, |a| row[a * m..a * m + m].iter().sum::<f64>(), rng)
    }

    /// `argmax_a Q^i(s, a)` over the available actions, ties broken at random.
    #[inline]
    pub fn greedy(&self, i: usize, s: usize, rng: &mut ChaCha8Rng) -> usize {
        let k = self.actions_at[s];
        let m = self.n_tables();
        let n_a = self.q.dim().1;
        let row = &self.q.as_slice().expect("standard layout")[s * n_a * m..(s * n_a + k) * m];
        argmax_random_ties(k, |a| row[a * m + i], rng)
    }

    /// `max_a f(Q(s, a, .))` over the available actions.
    #[inline]
    fn max_over_actions(&self, s: usize, f: impl Fn(&[f64]) -> f64) -> f64 {
        let k = self.actions_at[s];
        let m = self.n_tables();
        let n_a = self.q.dim().1;
        let row = &self.q.as_slice().expect("standard layout")[s * n_a * m..(s * n_a + k) * m];
        row.chunks_exact(m).map(f).fold(f64::NEG_INFINITY, f64::max)
    }

    /// `discount_t = gamma (1 - terminal_t)`.
    #[inline]
    fn discount(&self, t: &Transition) -> f64 {
        if t.terminal_t {
            0.0
        } else {
            self.gamma
        }
    }

    /// `Q^i(s, a) += alpha_n (y - Q^i(s, a))` for `i` in `tables`, `n` the entry's update
    /// count (including this update); returns the last alpha used.
    #[inline]
    fn step_toward_tables(
        &mut self,
        s: usize,
        a: usize,
        tables: std::ops::Range<usize>,
        y: f64,
    ) -> f64 {
        let m = self.n_tables();
        let base = (s * self.q.dim().1 + a) * m;
        let counts = &mut self.counts.as_slice_mut().expect("standard layout")[base..base + m];
        let q = &mut self.q.as_slice_mut().expect("standard layout")[base..base + m];
        let mut alpha = 0.0;
        for i in tables {
            counts[i] = counts[i].saturating_add(1);
            alpha = self.schedule.alpha(counts[i]);
            q[i] += alpha * (y - q[i]);
        }
        alpha
    }

    /// Moves table `i`'s `(s, a)` toward `y`.
    #[inline]
    fn step_toward(&mut self, s: usize, a: usize, i: usize, y: f64) -> f64 {
        self.step_toward_tables(s, a, i..i + 1, y)
    }

    /// Moves every table's `(s, a)` toward `y`.
    #[inline]
    fn step_all_toward(&mut self, s: usize, a: usize, y: f64) -> f64 {
        self.step_toward_tables(s, a, 0..self.n_tables(), y)
    }
}

/// `argmax_{a < k} value(a)`, ties broken uniformly at random. One branch-free pass keeps
/// the maximum, its first index and how many values equal it; the generator is only
/// touched when a tie occurs.
#[inline]
fn argmax_random_ties(k: usize, value: impl Fn(usize) -> f64, rng: &mut ChaCha8Rng) -> usize {
    let mut best = f64::NEG_INFINITY;
    let mut first = 0;
    let mut ties = 0u32;
    for a in 0..k {
        let v = value(a);
        let above = v > best;
        first = if above { a } else { first };
        ties = if above {
            1
        } else {
            ties + u32::from(v == best)
        };
        best = if above { v } else { best };
    }
    if ties <= 1 {
        return first;
    }
    let pick = rng.gen_range(0..ties) as usize;
    (0..k)
        .filter(|&a| value(a) == best)
        .nth(pick)
        .unwrap_or(first)
}

/// A tabular learner: it owns its tables and updates them from one transition at a time;
/// the loop that generates transitions lives in [`super::experiment`].
pub trait Learner {
    /// Which learner this is.
    fn kind(&self) -> LearnerKind;

    /// The learner's tables.
    fn tables(&self) -> &Tables;

    /// The shared behaviour policy (epsilon-greedy on the mean of the tables).
    #[inline]
    fn act(&self, s: usize, rng: &mut ChaCha8Rng) -> usize {
        self.tables().act(s, rng)
    }

    /// One update from `t`; `rng` picks the table (where one is picked) and breaks ties.
    fn update(&mut self, t: &Transition, rng: &mut ChaCha8Rng) -> UpdateInfo;
}

/// Q-learning (Watkins 1989): `y = r + gamma max_a Q(s', a)`.
#[derive(Debug, Clone)]
pub struct QLearning {
    /// One table.
    pub tables: Tables,
}

impl Learner for QLearning {
    fn kind(&self) -> LearnerKind {
        LearnerKind::QLearning
    }
    fn tables(&self) -> &Tables {
        &self.tables
    }
    #[inline]
    fn update(&mut self, t: &Transition, _rng: &mut ChaCha8Rng) -> UpdateInfo {
        let tb = &mut self.tables;
        let discount_t = tb.discount(t);
        // v_t = max_a Q(s_t, a)
        let v_t = if t.terminal_t {
            0.0
        } else {
            tb.max_over_actions(t.s_t, |q| q[0])
        };
        let y = td_target(t.r_t, discount_t, v_t);
        let alpha = tb.step_toward(t.s_tm1, t.a_tm1, 0, y);
        UpdateInfo {
            target: y,
            alpha,
            table: None,
        }
    }
}

/// Double Q-learning (van Hasselt 2010): pick `i` at random, `a* = argmax_a Q^i(s', a)`,
/// `y = r + gamma Q^j(s', a*)` with `j` the other table, update `Q^i` only.
#[derive(Debug, Clone)]
pub struct DoubleQ {
    /// Two tables.
    pub tables: Tables,
}

impl Learner for DoubleQ {
    fn kind(&self) -> LearnerKind {
        LearnerKind::DoubleQ
    }
    fn tables(&self) -> &Tables {
        &self.tables
    }
    #[inline]
    fn update(&mut self, t: &Transition, rng: &mut ChaCha8Rng) -> UpdateInfo {
        let tb = &mut self.tables;
        let i = usize::from(rng.gen::<bool>());
        let j = 1 - i;
        let discount_t = tb.discount(t);
        let v_t = if t.terminal_t {
            0.0
        } else {
            // a* = argmax_a Q^i(s_t, a); v_t = Q^j(s_t, a*)
            let a_star = tb.greedy(i, t.s_t, rng);
            tb.values_at(t.s_t, a_star)[j]
        };
        let y = td_target(t.r_t, discount_t, v_t);
        let alpha = tb.step_toward(t.s_tm1, t.a_tm1, i, y);
        UpdateInfo {
            target: y,
            alpha,
            table: Some(i),
        }
    }
}

/// The learners whose value `v(s')` is a target rule applied to every table's estimate
/// at one greedy next action: Clipped Double Q (`min`, M = 2), Clipped Triple Q (`mst`,
/// M = 3, all tables or one table a step) and tabular TADD (`tadd`, M = 3).
#[derive(Debug, Clone)]
pub struct RuleAtGreedy {
    /// The rule's M tables (2 or 3).
    pub tables: Tables,
    kind: LearnerKind,
    rule: TargetRule,
    one_table: bool,
}

impl RuleAtGreedy {
    /// Clipped Double Q-learning (Fujimoto et al. 2018, App. A):
    /// `a* = argmax Q^A(s', .)`, `y = r + gamma min(Q^A(s', a*), Q^B(s', a*))`, both updated.
    pub fn clipped_double_q(tables: Tables) -> Result<Self, TabularError> {
        Self::build(
            tables,
            LearnerKind::ClippedDoubleQ,
            RuleKind::Min,
            0.0,
            false,
        )
    }

    /// Clipped Triple Q-learning as Theorem 1 and its proof (A.1) assume:
    /// `a* = argmax Q^A(s', .)`, `y = r + gamma mst(Q^A, Q^B, Q^C)(s', a*)` (Eq. 8), all
    /// three tables updated toward `y` with the same step size.
    pub fn clipped_triple_q(tables: Tables) -> Result<Self, TabularError> {
        Self::build(
            tables,
            LearnerKind::ClippedTripleQ,
            RuleKind::Mst,
            0.0,
            false,
        )
    }

    /// Clipped Triple Q-learning updating one table a step: `i` uniform in {A, B, C},
    /// `a* = argmax Q^i(s', .)`, `y = r + gamma mst(Q^A, Q^B, Q^C)(s', a*)`, only `Q^i` moves.
    pub fn clipped_triple_q_one_table(tables: Tables) -> Result<Self, TabularError> {
        Self::build(
            tables,
            LearnerKind::ClippedTripleQOneTable,
            RuleKind::Mst,
            0.0,
            true,
        )
    }

    /// Tabular TADD: `a* = argmax Q^A(s', .)`,
    /// `y = r + gamma (beta min(Q^A, Q^B) + (1 - beta) Q^C)(s', a*)`, all three updated.
    pub fn tadd(tables: Tables, beta: f64) -> Result<Self, TabularError> {
        Self::build(tables, LearnerKind::Tadd, RuleKind::Tadd, beta, false)
    }

    fn build(
        tables: Tables,
        kind: LearnerKind,
        rule: RuleKind,
        beta: f64,
        one_table: bool,
    ) -> Result<Self, TabularError> {
        let rule = TargetRule::new(rule, tables.n_tables(), beta)?;
        Ok(RuleAtGreedy {
            tables,
            kind,
            rule,
            one_table,
        })
    }
}

impl Learner for RuleAtGreedy {
    fn kind(&self) -> LearnerKind {
        self.kind
    }
    fn tables(&self) -> &Tables {
        &self.tables
    }
    #[inline]
    fn update(&mut self, t: &Transition, rng: &mut ChaCha8Rng) -> UpdateInfo {
        let tb = &mut self.tables;
        let i = if self.one_table {
            rng.gen_range(0..tb.n_tables())
        } else {
            0
        };
        let discount_t = tb.discount(t);
        let v_t = if t.terminal_t {
            0.0
        } else {
            // a* = argmax_a Q^i(s_t, a); v_t = rule(Q^1(s_t, a*), ..., Q^M(s_t, a*))
            let a_star = tb.greedy(i, t.s_t, rng);
            self.rule.apply(tb.values_at(t.s_t, a_star))
        };
        let y = td_target(t.r_t, discount_t, v_t);
        let (alpha, table) = if self.one_table {
            (tb.step_toward(t.s_tm1, t.a_tm1, i, y), Some(i))
        } else {
            (tb.step_all_toward(t.s_tm1, t.a_tm1, y), None)
        };
        UpdateInfo {
            target: y,
            alpha,
            table,
        }
    }
}

/// Maxmin Q-learning (Lan et al. 2020) with N tables:
/// `y = r + gamma max_a min_k Q^k(s', a)`, one table chosen at random is updated.
#[derive(Debug, Clone)]
pub struct MaxminQ {
    /// The N tables.
    pub tables: Tables,
    rule: TargetRule,
}

impl MaxminQ {
    /// Maxmin Q-learning over every table of `tables` (N >= 1).
    pub fn new(tables: Tables) -> Result<Self, TabularError> {
        let rule = TargetRule::new(RuleKind::Min, tables.n_tables(), 0.0)?;
        Ok(MaxminQ { tables, rule })
    }
}

impl Learner for MaxminQ {
    fn kind(&self) -> LearnerKind {
        LearnerKind::MaxminQ
    }
    fn tables(&self) -> &Tables {
        &self.tables
    }
    #[inline]
    fn update(&mut self, t: &Transition, rng: &mut ChaCha8Rng) -> UpdateInfo {
        let tb = &mut self.tables;
        let i = rng.gen_range(0..tb.n_tables());
        let discount_t = tb.discount(t);
        let rule = self.rule;
        // v_t = max_a min_k Q^k(s_t, a)
        let v_t = if t.terminal_t {
            0.0
        } else {
            tb.max_over_actions(t.s_t, |q| rule.apply(q))
        };
        let y = td_target(t.r_t, discount_t, v_t);
        let alpha = tb.step_toward(t.s_tm1, t.a_tm1, i, y);
        UpdateInfo {
            target: y,
            alpha,
            table: Some(i),
        }
    }
}

/// Builds a learner of `kind` for `mdp`, drawing its initial tables from `rng`.
pub fn make_learner(
    kind: LearnerKind,
    mdp: &FiniteMdp,
    params: &CheckedLearnerParams,
    rng: &mut ChaCha8Rng,
) -> Result<Box<dyn Learner>, TabularError> {
    // One count of tables, shared with the memory estimate.
    let tables = Tables::new(mdp, kind.n_tables(params), params, rng)?;
    Ok(match kind {
        LearnerKind::QLearning => Box::new(QLearning { tables }),
        LearnerKind::DoubleQ => Box::new(DoubleQ { tables }),
        LearnerKind::ClippedDoubleQ => Box::new(RuleAtGreedy::clipped_double_q(tables)?),
        LearnerKind::ClippedTripleQ => Box::new(RuleAtGreedy::clipped_triple_q(tables)?),
        LearnerKind::ClippedTripleQOneTable => {
            Box::new(RuleAtGreedy::clipped_triple_q_one_table(tables)?)
        }
        LearnerKind::MaxminQ => Box::new(MaxminQ::new(tables)?),
        LearnerKind::Tadd => Box::new(RuleAtGreedy::tadd(tables, params.tadd_beta)?),
    })
}
