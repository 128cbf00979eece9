//! Figure 1 of the paper.
//!
//! (a) `E[Z_min^M]` and `E[Z_mst^M]` against M (Sec. 6.2).
//!
//! (b) How often `mst(Q_1..Q_M)` falls below `mu - sigma`. Read with `mu` and `sigma`
//! the mean and (population) standard deviation of the M values themselves, the bound
//! is deterministic: with deviations `d_i = Q_i - mu`, `sum d_i = 0`, the gap
//! `s = mu - mst = -(d_(1) + d_(2)) / 2` is largest for a given spread when the two
//! smallest equal `-s` and the other `M - 2` equal `2s / (M - 2)`; then
//! `sigma^2 = 2 s^2 / (M - 2)`, so always
//!
//! `mst >= mu - sqrt((M - 2) / 2) sigma`,
//!
//! tight. Hence `mst >= mu - sigma` for every sample exactly when `M <= 4`, as the paper
//! says, and for `M >= 5` violations have positive probability.
//! Read instead with `mu`, `sigma` of the error law (here `0` and `eps / sqrt 3`), every
//! M violates with positive probability; that probability has a one-dimensional
//! integral ([`population_violation_probability`]).

use super::order_stats::ErrorLaw;
use super::quadrature::integrate;
use super::rule_bias::{min_bias, thm2_mst};
use super::{ErrorModel, ParamError};
use statrs::function::gamma::ln_gamma;

/// One point of Figure 1a.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Fig1aPoint {
    /// The ensemble size M.
    pub m: usize,
    /// `E[Z_min^M] = -(M - 1) / (M + 1) eps gamma` (Sec. 6.2).
    pub min: f64,
    /// `E[Z_mst^M] = (2 - M) / (M + 1) eps gamma` (Theorem 2).
    pub mst: f64,
}

/// Figure 1a for `M = 2..=m_max`.
pub fn fig1a_series(model: &ErrorModel, m_max: usize) -> Result<Vec<Fig1aPoint>, ParamError> {
    (2..=m_max)
        .map(|m| {
            let mm = model.with_m(m)?;
            Ok(Fig1aPoint {
                m,
                min: min_bias(&mm),
                mst: thm2_mst(&mm)?,
            })
        })
        .collect()
}

/// The tight constant `c_M = sqrt((M - 2) / 2)` of `mst >= mu - c_M sigma` (population
/// `sigma`), M >= 2.
pub fn lcb_constant(m: usize) -> f64 {
    (((m as f64) - 2.0) / 2.0).max(0.0).sqrt()
}

/// Whether `mst(Q) < mean(Q) - std(Q)` (population standard deviation) for one sample
/// of up to 64 values. The test is scale-invariant, so the values are first divided by
/// the largest magnitude, which keeps tiny values from underflowing.
pub fn violates_sample_bound(values: &[f64]) -> bool {
    let scale = values.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if scale == 0.0 {
        return false;
    }
    let mut buf = [0.0f64; 64];
    let q = &mut buf[..values.len()];
    for (dst, src) in q.iter_mut().zip(values) {
        *dst = src / scale;
    }
    let n = q.len() as f64;
    let mu = q.iter().sum::<f64>() / n;
    let var = q.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / n;
    crate::targets::mst_unchecked(q) < mu - var.sqrt()
}

/// The paper's Figure 1b claim under the per-sample reading: `P[mst < mu - sigma]` is
/// exactly 0 for `2 <= M <= 4`; for `M >= 5` it is positive and has no closed form
/// (`None`).
pub fn sample_violation_probability(m: usize) -> Option<f64> {
    if m <= 4 {
        Some(0.0)
    } else {
        None
    }
}

/// `P[mst(Y_1..Y_M) < c]` for iid draws from `law`, with `(Y_(1), Y_(2))` of joint density
/// `M (M-1) f(x) f(y) (1 - F(y))^(M-2)` on `x < y`:
/// `P = int M (M-1) f(y) (1 - F(y))^(M-2) F(min(y, 2c - y)) dy`.
pub fn mst_below_probability(law: &ErrorLaw, m: usize, c: f64) -> Result<f64, ParamError> {
    if m < 2 {
        return Err(ParamError::TooFewEstimates {
            what: "mst",
            needed: 2,
            got: m,
        });
    }
    let coef = (ln_gamma(m as f64 + 1.0) - ln_gamma(m as f64 - 1.0)).exp();
    let g = |y: f64| {
        coef * law.pdf(y) * (1.0 - law.cdf(y)).powi(m as i32 - 2) * law.cdf(y.min(2.0 * c - y))
    };
    // Split where the integrand kinks: at y = c, and where 2c - y crosses the support's
    // edges (the uniform CDF's corners).
    let (lo, hi) = match *law {
        ErrorLaw::Uniform { eps } => (-eps, eps),
        _ => (-60.0 * law.std_dev(), 60.0 * law.std_dev()),
    };
    let mut cuts = vec![lo, hi];
    cuts.extend(
        [c, 2.0 * c - lo, 2.0 * c - hi]
            .into_iter()
            .filter(|x| *x > lo && *x < hi),
    );
    cuts.sort_by(f64::total_cmp);
    Ok(cuts.windows(2).map(|w| integrate(g, w[0], w[1], 200)).sum())
}

/// Figure 1b under the population reading: `P[mst < -std(law)]` for a zero-mean law.
pub fn population_violation_probability(law: &ErrorLaw, m: usize) -> Result<f64, ParamError> {
    mst_below_probability(law, m, -law.std_dev())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bound_is_tight_at_the_extremal_configuration() {
        for m in 3..=10 {
            // Two at -s, the rest at 2s/(M-2): mu = 0, mst = -s.
            let s = 1.0;
            let mut q = vec![2.0 * s / (m as f64 - 2.0); m];
            q[0] = -s;
            q[1] = -s;
            let mu = q.iter().sum::<f64>() / m as f64;
            let sd = (q.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / m as f64).sqrt();
            assert!(mu.abs() < 1e-12);
            assert!((s / sd - lcb_constant(m)).abs() < 1e-12);
            assert_eq!(violates_sample_bound(&q), m >= 5, "M = {m}");
        }
        assert_eq!(sample_violation_probability(4), Some(0.0));
        assert_eq!(sample_violation_probability(5), None);
    }

    #[test]
    fn population_probability_limits() {
        let u = ErrorLaw::uniform(1.0).unwrap();
        // M = 2: mst is the mean of two uniforms (triangular on [-1, 1]):
        // P[mean < -c] = (1 - c)^2 / 2 for c in [0, 1].
        let c = 1.0 / 3f64.sqrt();
        let p = population_violation_probability(&u, 2).unwrap();
        assert!((p - (1.0 - c).powi(2) / 2.0).abs() < 1e-12, "{p}");
        // Below the support's edge nothing is left; above it everything.
        assert!(mst_below_probability(&u, 3, -1.0).unwrap().abs() < 1e-15);
        assert!((mst_below_probability(&u, 3, 1.0).unwrap() - 1.0).abs() < 1e-12);
    }
}
