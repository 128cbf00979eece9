//! The paper's closed forms, in `f64`, each with the equation it comes from.
//!
//! - [`order_stats`]: `E[Y_(k)]` for iid uniform errors (Eq. 14-15) and, beyond the
//!   paper, for any continuous error law by numerical integration.
//! - [`rule_bias`]: Theorem 2 (`E[Z_mst^M]`) and the min rule's bias (Sec. 6.2).
//! - [`entropy`]: the `E[log pi]` terms of A.3 (OPAC) and A.4 (SAC), and what Algorithm 1
//!   computes in practice.
//! - [`errors`]: the expected target errors of OPAC (Eq. 13), SAC, TD3 and TADD (A.5).
//! - [`fig1`]: the Figure 1a series and the Figure 1b violation probability.
//! - [`claims`]: every claim checked against its Monte-Carlo estimate, as `opac theory`
//!   prints it.
//!
//! Parameters are validated once into [`ErrorModel`] and friends; every function here
//! takes validated parameters and cannot fail.

pub mod claims;
pub mod entropy;
pub mod errors;
pub mod fig1;
pub mod order_stats;
pub mod quadrature;
pub mod rule_bias;

use serde::Serialize;

/// Why a theory parameter was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// An ensemble smaller than the rule or formula needs (mst needs M >= 2).
    #[error("M must be at least {needed} for {what}, got {got}")]
    TooFewEstimates {
        /// What needed them (a rule or an algorithm).
        what: &'static str,
        /// The smallest M it takes.
        needed: usize,
        /// The M given.
        got: usize,
    },
    /// An order-statistic index outside `1..=M`.
    #[error("order statistic index k must lie in 1..=M ({m}), got {k}")]
    OrderIndex {
        /// The index asked for.
        k: usize,
        /// The number of draws.
        m: usize,
    },
    /// The error half-width `eps` of Sec. 6.2 is not positive and finite.
    #[error(
        "eps (the half-width of the error interval) must be a positive finite number, got {0}"
    )]
    Eps(f64),
    /// The discount `gamma` is outside `[0, 1)`.
    #[error("gamma must lie in [0, 1), got {0}")]
    Gamma(f64),
    /// The entropy temperature `alpha` is negative or not finite.
    #[error("alpha (the entropy temperature) must be a non-negative finite number, got {0}")]
    Alpha(f64),
    /// The policy's standard deviation `sigma` is not positive and finite.
    #[error("sigma (the policy standard deviation) must be a positive finite number, got {0}")]
    Sigma(f64),
    /// The smoothing noise's standard deviation `delta` is negative or not finite.
    #[error("delta (the target-policy noise standard deviation) must be a non-negative finite number, got {0}")]
    Delta(f64),
    /// The noise clip `c` is not positive and finite.
    #[error("the noise clip must be a positive finite number, got {0}")]
    Clip(f64),
    /// TADD's `beta` is outside `[0, 1]`.
    #[error("beta must lie in [0, 1], got {0}")]
    Beta(f64),
    /// TADD's third-critic bias `lambda` is not finite.
    #[error("lambda (the third critic's bias) must be a finite number, got {0}")]
    Lambda(f64),
    /// The tanh squashing scale `s` is not positive and finite.
    #[error("the action scale must be a positive finite number, got {0}")]
    Scale(f64),
    /// The policy mean `mu` is not finite.
    #[error("mu (the policy mean) must be a finite number, got {0}")]
    Mu(f64),
    /// Too few Monte-Carlo samples to estimate a standard error.
    #[error("the number of Monte-Carlo samples must be at least {min} (got {got}): fewer cannot estimate a standard error")]
    Samples {
        /// The number asked for.
        got: usize,
        /// The fewest accepted.
        min: usize,
    },
    /// An ensemble larger than [`MAX_M`].
    #[error("M may be at most {max} here, got {got}")]
    TooManyEstimates {
        /// The M given.
        got: usize,
        /// The largest M accepted.
        max: usize,
    },
    /// An [`ErrorLaw`](order_stats::ErrorLaw)'s scale is not positive and finite, or
    /// exceeds [`MAX_MAGNITUDE`].
    #[error("the law's scale parameter must be a positive finite number, at most 1e300, got {0}")]
    LawScale(f64),
    /// A parameter larger in magnitude than [`MAX_MAGNITUDE`].
    #[error("{what} must be at most 1e300 in magnitude, so that the closed forms' sums and integration ranges stay finite; got {got:e}")]
    TooLarge {
        /// Which parameter.
        what: &'static str,
        /// The value given.
        got: f64,
    },
}

/// The largest magnitude of a parameter: the closed forms integrate over up to about
/// 100 scales and add the mean, which must not overflow `f64` (`1.8e308`).
pub const MAX_MAGNITUDE: f64 = 1e300;

/// Refuses `v` beyond [`MAX_MAGNITUDE`] (NaN passes, for the caller's own check).
fn not_huge(v: f64, what: &'static str) -> Result<(), ParamError> {
    if v.abs() > MAX_MAGNITUDE {
        return Err(ParamError::TooLarge { what, got: v });
    }
    Ok(())
}

/// The largest ensemble the theory functions accept (the paper's figures stop at 10;
/// Monte-Carlo cost grows as M^2 for the order-statistic rows).
pub const MAX_M: usize = 50;

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

/// The error model of Sec. 6.2: M critics whose errors are iid `U[-eps, eps]`, and the
/// discount `gamma` that multiplies them in the target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorModel {
    m: usize,
    eps: f64,
    gamma: f64,
}

impl ErrorModel {
    /// Validates `1 <= m <= MAX_M`, `0 < eps <= MAX_MAGNITUDE`, `gamma in [0, 1)`.
    pub fn new(m: usize, eps: f64, gamma: f64) -> Result<Self, ParamError> {
        if m < 1 {
            return Err(ParamError::TooFewEstimates {
                what: "an ensemble",
                needed: 1,
                got: m,
            });
        }
        if m > MAX_M {
            return Err(ParamError::TooManyEstimates { got: m, max: MAX_M });
        }
        if !positive(eps) {
            return Err(ParamError::Eps(eps));
        }
        not_huge(eps, "eps")?;
        if !(gamma.is_finite() && (0.0..1.0).contains(&gamma)) {
            return Err(ParamError::Gamma(gamma));
        }
        Ok(ErrorModel { m, eps, gamma })
    }

    /// Requires at least `needed` estimates (2 for mst).
    pub fn require(self, needed: usize, what: &'static str) -> Result<Self, ParamError> {
        if self.m < needed {
            Err(ParamError::TooFewEstimates {
                what,
                needed,
                got: self.m,
            })
        } else {
            Ok(self)
        }
    }

    /// The number M of critics.
    pub fn m(&self) -> usize {
        self.m
    }
    /// The half-width `eps` of the error interval `[-eps, eps]`.
    pub fn eps(&self) -> f64 {
        self.eps
    }
    /// The discount `gamma`.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The same model with another ensemble size.
    pub fn with_m(self, m: usize) -> Result<Self, ParamError> {
        ErrorModel::new(m, self.eps, self.gamma)
    }
}

/// The Gaussian target policy of A.3/A.4 in one action dimension: mean `mu`, standard
/// deviation `sigma`, temperature `alpha`, and the target-policy smoothing noise of
/// Algorithm 1 with standard deviation `delta`, clipped at `+-clip` (Table 4: 0.2, 0.5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PolicyModel {
    mu: f64,
    sigma: f64,
    alpha: f64,
    delta: f64,
    clip: f64,
}

impl PolicyModel {
    /// Validates a finite `mu`, `sigma > 0`, `alpha >= 0`, `delta >= 0` and `clip > 0`, each
    /// at most [`MAX_MAGNITUDE`] in magnitude.
    pub fn new(mu: f64, sigma: f64, alpha: f64, delta: f64, clip: f64) -> Result<Self, ParamError> {
        if !mu.is_finite() {
            return Err(ParamError::Mu(mu));
        }
        if !positive(sigma) {
            return Err(ParamError::Sigma(sigma));
        }
        if !(alpha.is_finite() && alpha >= 0.0) {
            return Err(ParamError::Alpha(alpha));
        }
        if !(delta.is_finite() && delta >= 0.0) {
            return Err(ParamError::Delta(delta));
        }
        if !positive(clip) {
            return Err(ParamError::Clip(clip));
        }
        not_huge(mu, "mu")?;
        not_huge(sigma, "sigma")?;
        not_huge(alpha, "alpha")?;
        not_huge(delta, "delta")?;
        not_huge(clip, "the noise clip")?;
        Ok(PolicyModel {
            mu,
            sigma,
            alpha,
            delta,
            clip,
        })
    }

    /// The policy mean `mu`.
    pub fn mu(&self) -> f64 {
        self.mu
    }
    /// The policy standard deviation `sigma`.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }
    /// The entropy temperature `alpha`.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    /// The smoothing noise's standard deviation `delta` (see [`entropy`] on the paper's
    /// reading of it as a variance).
    pub fn delta(&self) -> f64 {
        self.delta
    }
    /// The noise clip `c`: the noise is clipped to `[-c, c]`.
    pub fn clip(&self) -> f64 {
        self.clip
    }
}

/// TADD's parameters (A.5): the weight `beta` of the clipped pair and the bias `lambda`
/// of the third critic.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TaddModel {
    beta: f64,
    lambda: f64,
}

impl TaddModel {
    /// Validates `beta in [0, 1]` and a finite `lambda` of magnitude at most [`MAX_MAGNITUDE`].
    pub fn new(beta: f64, lambda: f64) -> Result<Self, ParamError> {
        if !(beta.is_finite() && (0.0..=1.0).contains(&beta)) {
            return Err(ParamError::Beta(beta));
        }
        if !lambda.is_finite() {
            return Err(ParamError::Lambda(lambda));
        }
        not_huge(lambda, "lambda")?;
        Ok(TaddModel { beta, lambda })
    }
    /// The weight `beta` of `min(Q_1, Q_2)` in TADD's target.
    pub fn beta(&self) -> f64 {
        self.beta
    }
    /// The bias `lambda` of the third critic (A.5 takes `lambda > 0`, an overestimate).
    pub fn lambda(&self) -> f64 {
        self.lambda
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_bad_parameters() {
        assert!(matches!(
            ErrorModel::new(0, 0.5, 0.9),
            Err(ParamError::TooFewEstimates { .. })
        ));
        assert_eq!(ErrorModel::new(3, 0.0, 0.9), Err(ParamError::Eps(0.0)));
        assert_eq!(ErrorModel::new(3, -1.0, 0.9), Err(ParamError::Eps(-1.0)));
        assert!(matches!(
            ErrorModel::new(3, f64::NAN, 0.9),
            Err(ParamError::Eps(_))
        ));
        assert_eq!(ErrorModel::new(3, 0.5, 1.0), Err(ParamError::Gamma(1.0)));
        assert_eq!(ErrorModel::new(3, 0.5, -0.1), Err(ParamError::Gamma(-0.1)));
        assert!(ErrorModel::new(3, 0.5, 0.0).is_ok());
        let one = ErrorModel::new(1, 0.5, 0.9).unwrap();
        assert!(matches!(
            one.require(2, "mst"),
            Err(ParamError::TooFewEstimates {
                needed: 2,
                got: 1,
                ..
            })
        ));
        assert_eq!(
            PolicyModel::new(0.0, 0.0, 0.2, 0.2, 0.5),
            Err(ParamError::Sigma(0.0))
        );
        assert_eq!(
            PolicyModel::new(0.0, -1.0, 0.2, 0.2, 0.5),
            Err(ParamError::Sigma(-1.0))
        );
        assert_eq!(
            PolicyModel::new(0.0, 1.0, -0.2, 0.2, 0.5),
            Err(ParamError::Alpha(-0.2))
        );
        assert_eq!(
            PolicyModel::new(0.0, 1.0, 0.2, -0.2, 0.5),
            Err(ParamError::Delta(-0.2))
        );
        assert_eq!(
            PolicyModel::new(0.0, 1.0, 0.2, 0.2, 0.0),
            Err(ParamError::Clip(0.0))
        );
        assert!(matches!(
            PolicyModel::new(f64::INFINITY, 1.0, 0.2, 0.2, 0.5),
            Err(ParamError::Mu(_))
        ));
        assert_eq!(TaddModel::new(1.1, 1.0), Err(ParamError::Beta(1.1)));
        // Finite but so large that an integration range would overflow.
        assert!(matches!(
            ErrorModel::new(3, 1e301, 0.9),
            Err(ParamError::TooLarge { what: "eps", .. })
        ));
        assert!(ErrorModel::new(3, 1e300, 0.9).is_ok());
        assert!(matches!(
            PolicyModel::new(0.0, 1e308, 0.2, 0.2, 0.5),
            Err(ParamError::TooLarge { what: "sigma", .. })
        ));
        assert!(matches!(
            PolicyModel::new(-1e301, 1.0, 0.2, 0.2, 0.5),
            Err(ParamError::TooLarge { what: "mu", .. })
        ));
        assert!(matches!(
            TaddModel::new(0.5, -1e308),
            Err(ParamError::TooLarge { what: "lambda", .. })
        ));
        assert!(matches!(
            TaddModel::new(0.5, f64::NAN),
            Err(ParamError::Lambda(_))
        ));
    }
}
