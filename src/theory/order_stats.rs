//! Expected order statistics of M iid errors.
//!
//! For `Y_1..Y_M` iid `U[-eps, eps]`, `X_i = Y_i / (2 eps) + 1/2` are iid `U[0, 1]`, whose
//! k-th order statistic is `Beta(k, M - k + 1)` with mean `k / (M + 1)` (Eq. 14), so
//!
//! `E[Y_(k)] = 2 eps (k / (M + 1) - 1/2) = eps (2k - M - 1) / (M + 1)`   (Eq. 15).
//!
//! Beyond the paper, for any continuous law with density `f` and CDF `F`, the k-th order
//! statistic has density `M! / ((k-1)! (M-k)!) F^(k-1) (1-F)^(M-k) f`, and its mean is
//! integrated numerically ([`order_stat_mean`]).

use super::quadrature::integrate;
use super::ParamError;
use rand::Rng;
use serde::Serialize;
use statrs::distribution::{Beta, Continuous, ContinuousCDF, Normal};
use statrs::function::gamma::ln_gamma;
use statrs::statistics::Distribution;

/// A zero-mean error law for the critics' estimates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "law", rename_all = "lowercase")]
pub enum ErrorLaw {
    /// `U[-eps, eps]`, the paper's assumption (Sec. 6.2).
    Uniform {
        /// The half-width.
        eps: f64,
    },
    /// `N(0, sigma^2)`.
    Normal {
        /// The standard deviation.
        sigma: f64,
    },
    /// Laplace with scale `b` (density `exp(-|x|/b) / (2b)`), heavier tails than normal.
    Laplace {
        /// The scale.
        b: f64,
    },
}

impl ErrorLaw {
    /// `U[-eps, eps]`; refuses an `eps` that is not positive and finite, or above
    /// [`MAX_MAGNITUDE`](super::MAX_MAGNITUDE) (as the other laws do their scale).
    pub fn uniform(eps: f64) -> Result<Self, ParamError> {
        check_scale(eps).map(|eps| ErrorLaw::Uniform { eps })
    }
    /// `N(0, sigma^2)`; refuses a `sigma` that is not positive and finite.
    pub fn normal(sigma: f64) -> Result<Self, ParamError> {
        check_scale(sigma).map(|sigma| ErrorLaw::Normal { sigma })
    }
    /// Laplace(0, `b`); refuses a `b` that is not positive and finite.
    pub fn laplace(b: f64) -> Result<Self, ParamError> {
        check_scale(b).map(|b| ErrorLaw::Laplace { b })
    }

    /// The law's lowercase name, as in the JSON tag and reports.
    pub fn name(&self) -> &'static str {
        match self {
            ErrorLaw::Uniform { .. } => "uniform",
            ErrorLaw::Normal { .. } => "normal",
            ErrorLaw::Laplace { .. } => "laplace",
        }
    }

    /// The law's scale parameter (eps, sigma or b).
    pub fn scale(&self) -> f64 {
        match *self {
            ErrorLaw::Uniform { eps } => eps,
            ErrorLaw::Normal { sigma } => sigma,
            ErrorLaw::Laplace { b } => b,
        }
    }

    /// The standard deviation of the law.
    pub fn std_dev(&self) -> f64 {
        match *self {
            ErrorLaw::Uniform { eps } => eps / 3f64.sqrt(),
            ErrorLaw::Normal { sigma } => sigma,
            ErrorLaw::Laplace { b } => b * 2f64.sqrt(),
        }
    }

    /// The density `f(x)`.
    pub fn pdf(&self, x: f64) -> f64 {
        match *self {
            ErrorLaw::Uniform { eps } => {
                if x.abs() <= eps {
                    0.5 / eps
                } else {
                    0.0
                }
            }
            ErrorLaw::Normal { sigma } => std_normal().pdf(x / sigma) / sigma,
            ErrorLaw::Laplace { b } => (-x.abs() / b).exp() / (2.0 * b),
        }
    }

    /// The distribution function `F(x) = P(Y <= x)`.
    pub fn cdf(&self, x: f64) -> f64 {
        match *self {
            ErrorLaw::Uniform { eps } => ((x + eps) / (2.0 * eps)).clamp(0.0, 1.0),
            ErrorLaw::Normal { sigma } => std_normal().cdf(x / sigma),
            ErrorLaw::Laplace { b } => {
                if x < 0.0 {
                    0.5 * (x / b).exp()
                } else {
                    1.0 - 0.5 * (-x / b).exp()
                }
            }
        }
    }

    /// A finite interval holding all but a negligible (< 1e-40) part of the mass, with
    /// an even number of panels so that 0 (where the Laplace density kinks) is a panel
    /// edge.
    fn quadrature_range(&self) -> (f64, f64, usize) {
        match *self {
            ErrorLaw::Uniform { eps } => (-eps, eps, 64),
            ErrorLaw::Normal { sigma } => (-14.0 * sigma, 14.0 * sigma, 280),
            ErrorLaw::Laplace { b } => (-95.0 * b, 95.0 * b, 760),
        }
    }

    /// One draw.
    pub fn sample(&self, rng: &mut impl Rng) -> f64 {
        match *self {
            ErrorLaw::Uniform { eps } => eps * (2.0 * rng.gen::<f64>() - 1.0),
            ErrorLaw::Normal { sigma } => sigma * rng.sample::<f64, _>(rand_distr::StandardNormal),
            ErrorLaw::Laplace { b } => {
                // Inverse CDF on u in (-1/2, 1/2).
                let u: f64 = rng.gen::<f64>() - 0.5;
                -b * u.signum() * (1.0 - 2.0 * u.abs()).max(f64::MIN_POSITIVE).ln()
            }
        }
    }

    /// `int x f(x) dx`-style expectations under the law: `E[h(Y)]`.
    pub fn expect(&self, h: impl Fn(f64) -> f64) -> f64 {
        let (a, b, panels) = self.quadrature_range();
        integrate(|x| h(x) * self.pdf(x), a, b, panels)
    }

    /// `int g(x) dx` over the law's quadrature range (for integrands that carry the
    /// density themselves).
    pub fn integrate_over_support(&self, g: impl Fn(f64) -> f64) -> f64 {
        let (a, b, panels) = self.quadrature_range();
        integrate(g, a, b, panels)
    }
}

fn check_scale(v: f64) -> Result<f64, ParamError> {
    // The quadrature spans up to 95 scales: beyond MAX_MAGNITUDE its range overflows.
    if v.is_finite() && v > 0.0 && v <= super::MAX_MAGNITUDE {
        Ok(v)
    } else {
        Err(ParamError::LawScale(v))
    }
}

fn std_normal() -> Normal {
    Normal::new(0.0, 1.0).expect("standard normal")
}

fn check_k(k: usize, m: usize) -> Result<(), ParamError> {
    if m == 0 || k == 0 || k > m {
        Err(ParamError::OrderIndex { k, m })
    } else {
        Ok(())
    }
}

/// `E[Y_(k)]` for M iid `U[-eps, eps]`, through the `Beta(k, M - k + 1)` law of
/// `X_(k) = Y_(k) / (2 eps) + 1/2` (Eq. 14): `2 eps (E[X_(k)] - 1/2)`.
pub fn uniform_order_stat_mean(k: usize, m: usize, eps: f64) -> Result<f64, ParamError> {
    check_k(k, m)?;
    check_scale(eps).map_err(|_| ParamError::Eps(eps))?;
    let beta = Beta::new(k as f64, (m - k + 1) as f64).expect("k >= 1 and M - k + 1 >= 1");
    Ok(2.0 * eps * (beta.mean().expect("a Beta law has a mean") - 0.5))
}

/// The paper's Eq. 15: `E[Y_(k)] = eps (2k - M - 1) / (M + 1)`.
pub fn eq15(k: usize, m: usize, eps: f64) -> f64 {
    eps * (2.0 * k as f64 - m as f64 - 1.0) / (m as f64 + 1.0)
}

/// `E[Y_(k)]` for M iid draws from `law`, by integrating `x` against the order
/// statistic's density `M! / ((k-1)! (M-k)!) F^(k-1) (1-F)^(M-k) f`.
pub fn order_stat_mean(law: &ErrorLaw, k: usize, m: usize) -> Result<f64, ParamError> {
    check_k(k, m)?;
    let log_c = ln_gamma(m as f64 + 1.0) - ln_gamma(k as f64) - ln_gamma((m - k + 1) as f64);
    let c = log_c.exp();
    let (km1, mmk) = ((k - 1) as i32, (m - k) as i32);
    Ok(law.integrate_over_support(|x| {
        let f = law.cdf(x);
        x * c * f.powi(km1) * (1.0 - f).powi(mmk) * law.pdf(x)
    }))
}

/// `E[mst(Y_1..Y_M)] = (E[Y_(1)] + E[Y_(2)]) / 2` for any law (M >= 2).
pub fn mst_mean(law: &ErrorLaw, m: usize) -> Result<f64, ParamError> {
    if m < 2 {
        return Err(ParamError::TooFewEstimates {
            what: "mst",
            needed: 2,
            got: m,
        });
    }
    Ok(0.5 * (order_stat_mean(law, 1, m)? + order_stat_mean(law, 2, m)?))
}

/// `E[min(Y_1..Y_M)] = E[Y_(1)]` for any law.
pub fn min_mean(law: &ErrorLaw, m: usize) -> Result<f64, ParamError> {
    order_stat_mean(law, 1, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beta_route_equals_eq15_and_integration() {
        for m in 1..=12 {
            for k in 1..=m {
                let a = uniform_order_stat_mean(k, m, 0.7).unwrap();
                let b = eq15(k, m, 0.7);
                let c = order_stat_mean(&ErrorLaw::uniform(0.7).unwrap(), k, m).unwrap();
                assert!((a - b).abs() < 1e-14, "M={m} k={k}: {a} vs {b}");
                assert!((a - c).abs() < 1e-12, "M={m} k={k}: {a} vs {c}");
            }
        }
    }

    /// Draws, seed and width (in standard errors) of the sampling check below.
    const DRAWS: usize = 100_000;
    const DRAW_SEED: u64 = 0x0b5e_ed01;
    const DRAW_SIGMAS: f64 = 5.0;

    // Each law's accessors, its standard deviation against quadrature, and its sampler
    // against the law: mean, variance (standard error from the fourth moment) and the
    // distribution function at three points, each within 5 standard errors of 100,000
    // seeded draws (a false alarm below 1e-5 over the 15 checks).
    #[test]
    fn each_law_samples_what_it_describes() {
        use rand::SeedableRng;
        let s = 0.7;
        let laws = [
            (
                ErrorLaw::uniform(s).unwrap(),
                "uniform",
                s / 3f64.sqrt(),
                1.8,
            ),
            (ErrorLaw::normal(s).unwrap(), "normal", s, 3.0),
            (
                ErrorLaw::laplace(s).unwrap(),
                "laplace",
                s * 2f64.sqrt(),
                6.0,
            ),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(DRAW_SEED);
        for (law, name, sd, kurtosis) in laws {
            assert_eq!((law.name(), law.scale()), (name, s));
            assert!((law.std_dev() - sd).abs() < 1e-15, "{name}");
            assert!((law.expect(|x| x * x).sqrt() - sd).abs() < 1e-12, "{name}");
            let x: Vec<f64> = (0..DRAWS).map(|_| law.sample(&mut rng)).collect();
            let n = DRAWS as f64;
            let mean = x.iter().sum::<f64>() / n;
            let var = x.iter().map(|v| v * v).sum::<f64>() / n;
            assert!(
                mean.abs() < DRAW_SIGMAS * sd / n.sqrt(),
                "{name}: mean {mean}"
            );
            let var_se = sd * sd * ((kurtosis - 1.0) / n).sqrt();
            assert!(
                (var - sd * sd).abs() < DRAW_SIGMAS * var_se,
                "{name}: variance {var}"
            );
            for at in [-0.8 * s, -s / 3.0, s / 2.0] {
                let p = law.cdf(at);
                let below = x.iter().filter(|&&v| v <= at).count() as f64 / n;
                let se = (p * (1.0 - p) / n).sqrt();
                assert!(
                    (below - p).abs() < DRAW_SIGMAS * se,
                    "{name}: P(Y <= {at}) {below} vs {p}"
                );
            }
            if name == "uniform" {
                assert!(
                    x.iter().all(|v| v.abs() <= s),
                    "{name}: a draw outside [-eps, eps]"
                );
            }
        }
    }

    // Known values: E[min of 2 N(0,1)] = -1/sqrt(pi); E[min of 3] = -3/(2 sqrt(pi));
    // for Laplace(b), E[min of 2] = -3b/4. The normal tolerance is set by statrs' erf,
    // whose CDF carries errors of order 1e-12 that the quadrature accumulates.
    #[test]
    fn known_normal_and_laplace_values() {
        const NORMAL_CDF_TOL: f64 = 1e-10;
        let n = ErrorLaw::normal(1.0).unwrap();
        let pi = std::f64::consts::PI;
        assert!((min_mean(&n, 2).unwrap() + 1.0 / pi.sqrt()).abs() < NORMAL_CDF_TOL);
        assert!((min_mean(&n, 3).unwrap() + 1.5 / pi.sqrt()).abs() < NORMAL_CDF_TOL);
        assert!(order_stat_mean(&n, 2, 3).unwrap().abs() < NORMAL_CDF_TOL);
        let l = ErrorLaw::laplace(2.0).unwrap();
        assert!((min_mean(&l, 2).unwrap() + 0.75 * 2.0).abs() < 1e-10);
    }

    #[test]
    fn refuses_bad_indices() {
        assert!(matches!(
            uniform_order_stat_mean(0, 3, 1.0),
            Err(ParamError::OrderIndex { .. })
        ));
        assert!(matches!(
            uniform_order_stat_mean(4, 3, 1.0),
            Err(ParamError::OrderIndex { .. })
        ));
        assert!(matches!(
            uniform_order_stat_mean(1, 3, 0.0),
            Err(ParamError::Eps(_))
        ));
        assert!(matches!(
            mst_mean(&ErrorLaw::Normal { sigma: 1.0 }, 1),
            Err(ParamError::TooFewEstimates { .. })
        ));
        assert!(ErrorLaw::normal(0.0).is_err());
        assert!(ErrorLaw::laplace(-1.0).is_err());
    }
}
