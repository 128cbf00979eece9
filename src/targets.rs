//! Target rules: how an ensemble of M value estimates becomes the one value a
//! bootstrapped target uses.
//!
//! These are the only implementations in the crate: the tabular learners, the deep
//! engine's target computation and the theory checks all call them. Each rule is a pure
//! function of a slice `q_t` of the M estimates at the next state (no state, no RNG),
//! generic over the float type, so the tabular and theory code use `f64` and the deep
//! engine `f32`.
//!
//! | rule | value | paper |
//! |---|---|---|
//! | [`min`]  | `min_i q_i` (Clipped Double Q-learning when M = 2) | Sec. 6.2, Wu et al. (2020) |
//! | [`mst`]  | `(q_(1) + q_(2)) / 2`, the mean of the smallest two | Sec. 6, Eq. 8 (Clipped Triple Q when M = 3) |
//! | [`mean`] | `(1/M) sum_i q_i` | ablation |
//! | [`tadd`] | `beta min(q_1, q_2) + (1 - beta) mean(q_3, ..., q_M)` | A.5, Wu et al. (2020) |
//!
//! Each rule comes twice: a checked form that validates its input and returns a
//! [`TargetError`], and an `_unchecked` kernel for hot loops whose input was validated
//! once (for example by [`TargetRule::new`]), which only `debug_assert!`s.

use num_traits::Float;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Why a target rule refused its input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TargetError {
    /// No values at all (`M = 0`).
    #[error("a target rule needs at least one value, got none")]
    Empty,
    /// Fewer values than the rule is defined for ([`RuleKind::min_values`]).
    #[error("the {rule} rule needs at least {needed} values, got {got}")]
    TooFewValues {
        /// The rule that refused.
        rule: RuleKind,
        /// The fewest values it takes.
        needed: usize,
        /// The number it was given.
        got: usize,
    },
    /// TADD's weight `beta` outside `[0, 1]` (or NaN).
    #[error("TADD's beta must lie in [0, 1], got {0}")]
    BetaOutOfRange(f64),
    /// An input value that is NaN or infinite.
    #[error("value {index} of the target input is not finite ({value})")]
    NonFinite {
        /// Its position in the input.
        index: usize,
        /// The value itself.
        value: f64,
    },
    /// A rule name that parsing a [`RuleKind`] does not know.
    #[error("unknown target rule '{0}' (known: min, mst, mean, tadd)")]
    UnknownRule(String),
    /// A batch buffer whose length is not `rows * m`, or whose row count differs from
    /// the output's length.
    #[error("a batch of {len} values does not split into rows of {m}")]
    RaggedBatch {
        /// The buffer's length.
        len: usize,
        /// The row width (the rule's number of values).
        m: usize,
    },
}

/// The kind of a target rule, without its parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum RuleKind {
    /// [`min`]: Clipped Double Q-learning's rule for M = 2 (Sec. 6.2).
    Min,
    /// [`mst`]: the mean of the smallest two, Clipped Triple Q-learning (Sec. 6, Eq. 8).
    Mst,
    /// [`mean`]: the ensemble mean, an ablation.
    Mean,
    /// [`tadd`]: TADD's convex combination (A.5).
    Tadd,
}

impl RuleKind {
    /// Every kind, in the order the CLI and reports list them.
    pub const ALL: [RuleKind; 4] = [RuleKind::Min, RuleKind::Mst, RuleKind::Mean, RuleKind::Tadd];

    /// The fewest values the rule is defined for.
    pub fn min_values(self) -> usize {
        match self {
            RuleKind::Min | RuleKind::Mean => 1,
            RuleKind::Mst => 2,
            RuleKind::Tadd => 3,
        }
    }

    /// The lowercase name used in JSON, on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            RuleKind::Min => "min",
            RuleKind::Mst => "mst",
            RuleKind::Mean => "mean",
            RuleKind::Tadd => "tadd",
        }
    }
}

impl fmt::Display for RuleKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for RuleKind {
    type Err = TargetError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        RuleKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| TargetError::UnknownRule(s.to_string()))
    }
}

fn check_input<F: Float>(q_t: &[F], rule: RuleKind) -> Result<(), TargetError> {
    if q_t.is_empty() {
        return Err(TargetError::Empty);
    }
    if q_t.len() < rule.min_values() {
        return Err(TargetError::TooFewValues {
            rule,
            needed: rule.min_values(),
            got: q_t.len(),
        });
    }
    if let Some((index, v)) = q_t.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(TargetError::NonFinite {
            index,
            value: v.to_f64().unwrap_or(f64::NAN),
        });
    }
    Ok(())
}

fn check_beta(beta: f64) -> Result<(), TargetError> {
    if (0.0..=1.0).contains(&beta) {
        Ok(())
    } else {
        Err(TargetError::BetaOutOfRange(beta))
    }
}

/// `min_i q_i` over M >= 1 finite values.
///
/// ```
/// use opac::targets::{min, TargetError};
///
/// assert_eq!(min(&[3.0, -1.0, 2.0]), Ok(-1.0));
/// assert_eq!(min::<f64>(&[]), Err(TargetError::Empty));
/// ```
pub fn min<F: Float>(q_t: &[F]) -> Result<F, TargetError> {
    check_input(q_t, RuleKind::Min)?;
    Ok(min_unchecked(q_t))
}

/// `(q_(1) + q_(2)) / 2`, the mean of the smallest two of M >= 2 finite values
/// (Clipped Triple Q-learning's rule for M = 3, paper Sec. 6, Eq. 8).
///
/// ```
/// use opac::targets::{mst, RuleKind, TargetError};
///
/// // The smallest two of (3, -1, 2) are -1 and 2: (-1 + 2) / 2.
/// assert_eq!(mst(&[3.0, -1.0, 2.0]), Ok(0.5));
/// // With M = 2 it is the plain mean; ties keep both copies.
/// assert_eq!(mst(&[4.0, 2.0]), Ok(3.0));
/// assert_eq!(mst(&[1.0, 1.0, 5.0]), Ok(1.0));
/// // Works on f32 as the deep engine uses it.
/// assert_eq!(mst(&[1.0f32, 3.0, 2.0]), Ok(1.5f32));
/// // One value is too few, and non-finite values are refused.
/// assert_eq!(
///     mst(&[1.0]),
///     Err(TargetError::TooFewValues { rule: RuleKind::Mst, needed: 2, got: 1 })
/// );
/// assert!(matches!(
///     mst(&[1.0, f64::NAN, 0.0]),
///     Err(TargetError::NonFinite { index: 1, .. })
/// ));
/// ```
pub fn mst<F: Float>(q_t: &[F]) -> Result<F, TargetError> {
    check_input(q_t, RuleKind::Mst)?;
    Ok(mst_unchecked(q_t))
}

/// `(1/M) sum_i q_i` over M >= 1 finite values (the ablation's rule).
///
/// ```
/// use opac::targets::mean;
///
/// assert_eq!(mean(&[3.0, -1.0, 2.0, 0.0]), Ok(1.0));
/// assert!(mean(&[0.0, f64::INFINITY]).is_err());
/// ```
pub fn mean<F: Float>(q_t: &[F]) -> Result<F, TargetError> {
    check_input(q_t, RuleKind::Mean)?;
    Ok(mean_unchecked(q_t))
}

/// TADD's rule (Wu et al. 2020; paper A.5):
/// `beta * min(q_1, q_2) + (1 - beta) * mean(q_3, ..., q_M)`, for M >= 3 and beta in [0, 1].
///
/// `q_t[2..]` holds the estimates of the third critic that TADD averages: either the
/// third critic's value under its last K target networks (TADD's own form, where the
/// caller keeps that history), or, with more than three critics, critics 3..M.
///
/// ```
/// use opac::targets::{tadd, TargetError};
///
/// // beta = 0.5: 0.5 * min(1, 2) + 0.5 * mean(4, 6) = 0.5 + 2.5.
/// assert_eq!(tadd(&[1.0, 2.0, 4.0, 6.0], 0.5), Ok(3.0));
/// // beta = 1 keeps only the clipped pair, beta = 0 only the average.
/// assert_eq!(tadd(&[3.0, -1.0, 2.0], 1.0), Ok(-1.0));
/// assert_eq!(tadd(&[3.0, -1.0, 2.0], 0.0), Ok(2.0));
/// assert_eq!(tadd(&[3.0, -1.0, 2.0], 1.5), Err(TargetError::BetaOutOfRange(1.5)));
/// ```
pub fn tadd<F: Float>(q_t: &[F], beta: f64) -> Result<F, TargetError> {
    check_beta(beta)?;
    check_input(q_t, RuleKind::Tadd)?;
    Ok(tadd_unchecked(
        q_t,
        F::from(beta).expect("beta fits any float"),
    ))
}

/// [`min`] without validation.
#[inline]
pub fn min_unchecked<F: Float>(q_t: &[F]) -> F {
    debug_assert!(!q_t.is_empty());
    q_t.iter().copied().fold(F::infinity(), F::min)
}

/// [`mst`] without validation: one pass that keeps the smallest two, branch-free
/// (`lo' = min(lo, q)`, `hi' = min(hi, max(lo, q))`), so random inputs cost no
/// mispredicted branches.
#[inline]
pub fn mst_unchecked<F: Float>(q_t: &[F]) -> F {
    debug_assert!(q_t.len() >= 2);
    let mut lo = q_t[0].min(q_t[1]);
    let mut hi = q_t[0].max(q_t[1]);
    for &q in &q_t[2..] {
        hi = hi.min(lo.max(q));
        lo = lo.min(q);
    }
    (lo + hi) * F::from(0.5).expect("0.5 fits any float")
}

/// [`mean`] without validation.
#[inline]
pub fn mean_unchecked<F: Float>(q_t: &[F]) -> F {
    debug_assert!(!q_t.is_empty());
    let sum = q_t.iter().copied().fold(F::zero(), |a, b| a + b);
    sum / F::from(q_t.len()).expect("a length fits any float")
}

/// [`tadd`] without validation.
#[inline]
pub fn tadd_unchecked<F: Float>(q_t: &[F], beta: F) -> F {
    debug_assert!(q_t.len() >= 3);
    beta * q_t[0].min(q_t[1]) + (F::one() - beta) * mean_unchecked(&q_t[2..])
}

/// A target rule with its parameters, validated once against the number of values it
/// will receive, so that [`TargetRule::apply`] can run the unchecked kernel.
///
/// Deserialising goes through [`TargetRule::new`], so a JSON file cannot make a rule
/// that `new` would refuse; the JSON form is `{"kind": "mst", "n_values": 3, "beta": 0.5}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawTargetRule")]
pub struct TargetRule {
    kind: RuleKind,
    n_values: usize,
    beta: f64,
}

/// [`TargetRule`]'s fields as they are written, before validation.
#[derive(Deserialize)]
struct RawTargetRule {
    kind: RuleKind,
    n_values: usize,
    beta: f64,
}

impl TryFrom<RawTargetRule> for TargetRule {
    type Error = TargetError;

    fn try_from(raw: RawTargetRule) -> Result<Self, Self::Error> {
        TargetRule::new(raw.kind, raw.n_values, raw.beta)
    }
}

impl TargetRule {
    /// A rule of `kind` over `n_values` estimates; `beta` is used by TADD only (pass
    /// any value in [0, 1] otherwise).
    ///
    /// ```
    /// use opac::targets::{RuleKind, TargetError, TargetRule};
    ///
    /// // OPAC's Clipped Triple Q: mst over three critics.
    /// let rule = TargetRule::new(RuleKind::Mst, 3, 0.5)?;
    /// assert_eq!(rule.apply(&[3.0, -1.0, 2.0]), 0.5);
    /// assert_eq!(rule.to_string(), "mst(M=3)");
    ///
    /// // TADD with Table 4's beta = 0.95: 0.95 * min(3, -1) + 0.05 * 2.
    /// let tadd = TargetRule::new(RuleKind::Tadd, 3, 0.95)?;
    /// assert!((tadd.apply(&[3.0f64, -1.0, 2.0]) - (-0.85)).abs() < 1e-12);
    ///
    /// // A batch of two rows of three.
    /// let mut out = [0.0; 2];
    /// rule.apply_rows(&[1.0, 2.0, 3.0, 9.0, -9.0, 0.0], &mut out)?;
    /// assert_eq!(out, [1.5, -4.5]);
    ///
    /// // Refused: mst of one value, TADD of two, beta outside [0, 1].
    /// assert!(matches!(
    ///     TargetRule::new(RuleKind::Mst, 1, 0.5),
    ///     Err(TargetError::TooFewValues { needed: 2, got: 1, .. })
    /// ));
    /// assert!(TargetRule::new(RuleKind::Tadd, 2, 0.5).is_err());
    /// assert_eq!(
    ///     TargetRule::new(RuleKind::Tadd, 3, 1.5),
    ///     Err(TargetError::BetaOutOfRange(1.5))
    /// );
    /// # Ok::<(), TargetError>(())
    /// ```
    pub fn new(kind: RuleKind, n_values: usize, beta: f64) -> Result<Self, TargetError> {
        if n_values == 0 {
            return Err(TargetError::Empty);
        }
        if n_values < kind.min_values() {
            return Err(TargetError::TooFewValues {
                rule: kind,
                needed: kind.min_values(),
                got: n_values,
            });
        }
        check_beta(beta)?;
        Ok(TargetRule {
            kind,
            n_values,
            beta,
        })
    }

    /// The rule's kind.
    pub fn kind(&self) -> RuleKind {
        self.kind
    }

    /// The number M of estimates each row passed to [`TargetRule::apply`] holds.
    pub fn n_values(&self) -> usize {
        self.n_values
    }

    /// TADD's weight of the clipped pair (stored, but unused, for the other kinds).
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// The rule's value on one row of `n_values` estimates. Non-finite inputs are not
    /// rejected here (a hot path); the deep engine's divergence guard checks its
    /// targets.
    ///
    /// ```
    /// use opac::targets::{RuleKind, TargetRule};
    ///
    /// let q = [3.0, -1.0, 2.0];
    /// let value = |kind| TargetRule::new(kind, 3, 0.5).unwrap().apply(&q);
    /// assert_eq!(value(RuleKind::Min), -1.0);
    /// assert_eq!(value(RuleKind::Mst), 0.5);
    /// assert_eq!(value(RuleKind::Mean), 4.0 / 3.0);
    /// assert_eq!(value(RuleKind::Tadd), 0.5 * -1.0 + 0.5 * 2.0);
    /// ```
    #[inline]
    pub fn apply<F: Float>(&self, q_t: &[F]) -> F {
        debug_assert_eq!(q_t.len(), self.n_values);
        match self.kind {
            RuleKind::Min => min_unchecked(q_t),
            RuleKind::Mst => mst_unchecked(q_t),
            RuleKind::Mean => mean_unchecked(q_t),
            RuleKind::Tadd => tadd_unchecked(q_t, F::from(self.beta).expect("beta fits")),
        }
    }

    /// Applies the rule to each row of a row-major `[batch, n_values]` buffer.
    pub fn apply_rows<F: Float>(&self, q_t: &[F], out: &mut [F]) -> Result<(), TargetError> {
        let m = self.n_values;
        if !q_t.len().is_multiple_of(m) || q_t.len() / m != out.len() {
            return Err(TargetError::RaggedBatch { len: q_t.len(), m });
        }
        for (row, o) in q_t.chunks_exact(m).zip(out.iter_mut()) {
            *o = self.apply(row);
        }
        Ok(())
    }
}

impl fmt::Display for TargetRule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            RuleKind::Tadd => write!(f, "tadd(M={}, beta={})", self.n_values, self.beta),
            k => write!(f, "{}(M={})", k, self.n_values),
        }
    }
}

/// The one-step bootstrapped target `y = r_t + discount_t * v_t`, where `v_t` is the
/// rule's value at the next state (minus any entropy term the caller folds in) and
/// `discount_t = gamma * (1 - terminated_t)`: truncation still bootstraps.
#[inline]
pub fn td_target<F: Float>(r_t: F, discount_t: F, v_t: F) -> F {
    r_t + discount_t * v_t
}

#[cfg(test)]
mod tests {
    use super::*;

    // Hand-computed fixtures.
    #[test]
    fn fixtures() {
        let q = [3.0, -1.0, 2.0];
        assert_eq!(min(&q).unwrap(), -1.0);
        assert_eq!(mst(&q).unwrap(), 0.5); // (-1 + 2) / 2
        assert_eq!(mean(&q).unwrap(), 4.0 / 3.0);
        // 0.95 * min(3, -1) + 0.05 * 2 = -0.95 + 0.1
        assert!((tadd(&q, 0.95).unwrap() - (-0.85)).abs() < 1e-15);
        // mst of two values is their mean; ties keep both copies.
        assert_eq!(mst(&[4.0, 2.0]).unwrap(), 3.0);
        assert_eq!(mst(&[1.0, 1.0, 5.0, 1.0]).unwrap(), 1.0);
        // M = 5: smallest two are -4 and -3.
        assert_eq!(mst(&[0.0, -3.0, 7.0, -4.0, 2.0]).unwrap(), -3.5);
        // tadd over more than three values averages q_3..q_M.
        assert_eq!(
            tadd(&[1.0, 2.0, 4.0, 6.0], 0.5).unwrap(),
            0.5 * 1.0 + 0.5 * 5.0
        );
        // f32 path, as the deep engine uses it.
        assert_eq!(mst(&[1.0f32, 3.0, 2.0]).unwrap(), 1.5f32);
    }

    #[test]
    fn errors() {
        assert_eq!(mst::<f64>(&[]), Err(TargetError::Empty));
        assert_eq!(min::<f64>(&[]), Err(TargetError::Empty));
        assert_eq!(mean::<f64>(&[]), Err(TargetError::Empty));
        assert_eq!(
            mst(&[1.0]),
            Err(TargetError::TooFewValues {
                rule: RuleKind::Mst,
                needed: 2,
                got: 1
            })
        );
        assert!(matches!(
            tadd(&[1.0, 2.0], 0.5),
            Err(TargetError::TooFewValues { needed: 3, .. })
        ));
        assert_eq!(
            tadd(&[1.0, 2.0, 3.0], 1.5),
            Err(TargetError::BetaOutOfRange(1.5))
        );
        assert_eq!(
            tadd(&[1.0, 2.0, 3.0], -0.1),
            Err(TargetError::BetaOutOfRange(-0.1))
        );
        assert!(matches!(
            tadd(&[1.0, 2.0, 3.0], f64::NAN),
            Err(TargetError::BetaOutOfRange(_))
        ));
        assert!(matches!(
            mst(&[1.0, f64::NAN, 0.0]),
            Err(TargetError::NonFinite { index: 1, .. })
        ));
        assert!(matches!(
            min(&[f64::INFINITY]),
            Err(TargetError::NonFinite { index: 0, .. })
        ));
        assert!(matches!(
            mean(&[0.0, f64::NEG_INFINITY]),
            Err(TargetError::NonFinite { index: 1, .. })
        ));
        assert!(TargetRule::new(RuleKind::Mst, 1, 0.5).is_err());
        assert!(TargetRule::new(RuleKind::Tadd, 2, 0.5).is_err());
        assert!(TargetRule::new(RuleKind::Min, 0, 0.5).is_err());
        assert!("median".parse::<RuleKind>().is_err());
        let rule = TargetRule::new(RuleKind::Mst, 3, 0.5).unwrap();
        let mut out = [0.0; 2];
        assert!(rule.apply_rows(&[1.0; 5], &mut out).is_err());
    }

    // The names are a contract: CLI flags, JSON (serde's lowercase) and report labels.
    #[test]
    fn names_parse_print_and_serialise_alike() {
        let names = ["min", "mst", "mean", "tadd"];
        for (kind, name) in RuleKind::ALL.into_iter().zip(names) {
            assert_eq!(kind.name(), name);
            assert_eq!(kind.to_string(), name);
            assert_eq!(name.parse::<RuleKind>().unwrap(), kind);
            assert_eq!(serde_json::to_string(&kind).unwrap(), format!("\"{name}\""));
        }
        let rule = TargetRule::new(RuleKind::Mst, 3, 0.5).unwrap();
        assert_eq!(rule.to_string(), "mst(M=3)");
        let rule = TargetRule::new(RuleKind::Tadd, 4, 0.95).unwrap();
        assert_eq!(rule.to_string(), "tadd(M=4, beta=0.95)");
        assert_eq!(
            (rule.kind(), rule.n_values(), rule.beta()),
            (RuleKind::Tadd, 4, 0.95)
        );
    }

    #[test]
    fn rows() {
        let rule = TargetRule::new(RuleKind::Mst, 3, 0.0).unwrap();
        let mut out = [0.0; 2];
        rule.apply_rows(&[1.0, 2.0, 3.0, 9.0, -9.0, 0.0], &mut out)
            .unwrap();
        assert_eq!(out, [1.5, -4.5]);
        // A batch is refused when it is not whole rows, or when its rows do not match
        // the output, each on its own.
        let ragged = |len: usize, rows: usize| {
            let mut out = vec![0.0; rows];
            rule.apply_rows(&vec![1.0; len], &mut out)
        };
        let refusal = |len| Err(TargetError::RaggedBatch { len, m: 3 });
        assert_eq!(ragged(7, 2), refusal(7)); // 7 / 3 = 2 rows, but not whole
        assert_eq!(ragged(9, 2), refusal(9)); // whole rows, but 3 of them
        assert_eq!(ragged(6, 2), Ok(()));
        assert_eq!(td_target(1.0, 0.99 * (1.0 - 1.0), 5.0), 1.0);
        assert_eq!(td_target(1.0, 0.5, 4.0), 3.0);
    }

    #[test]
    fn deserialises_through_validation() {
        // A valid rule round-trips, and its JSON is exactly the fields as written.
        let rule = TargetRule::new(RuleKind::Tadd, 3, 0.95).unwrap();
        let json = serde_json::to_string(&rule).unwrap();
        assert_eq!(json, r#"{"kind":"tadd","n_values":3,"beta":0.95}"#);
        assert_eq!(serde_json::from_str::<TargetRule>(&json).unwrap(), rule);
        for kind in RuleKind::ALL {
            let rule = TargetRule::new(kind, 4, 0.5).unwrap();
            let back: TargetRule =
                serde_json::from_str(&serde_json::to_string(&rule).unwrap()).unwrap();
            assert_eq!(back, rule);
        }
        // Invalid rules are refused with the validation's message.
        let cases = [
            (
                r#"{"kind":"mst","n_values":1,"beta":0.5}"#,
                TargetError::TooFewValues {
                    rule: RuleKind::Mst,
                    needed: 2,
                    got: 1,
                },
            ),
            (
                r#"{"kind":"min","n_values":0,"beta":0.5}"#,
                TargetError::Empty,
            ),
            (
                r#"{"kind":"tadd","n_values":3,"beta":1.5}"#,
                TargetError::BetaOutOfRange(1.5),
            ),
        ];
        for (json, want) in cases {
            let err = serde_json::from_str::<TargetRule>(json).unwrap_err();
            assert!(
                err.to_string().starts_with(&want.to_string()),
                "{json}: got '{err}', want '{want}'"
            );
        }
        // Malformed input still fails as before.
        assert!(serde_json::from_str::<TargetRule>(r#"{"kind":"mst","n_values":3}"#).is_err());
        assert!(
            serde_json::from_str::<TargetRule>(r#"{"kind":"median","n_values":3,"beta":0.5}"#)
                .is_err()
        );
    }
}
