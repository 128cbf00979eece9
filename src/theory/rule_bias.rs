//! The expected target error of the `mst` and `min` rules under the error model of
//! Sec. 6.2: critic errors `Y_i` iid `U[-eps, eps]`, target error `Z = gamma * rule(Y)`.

use super::order_stats::{min_mean, mst_mean, uniform_order_stat_mean, ErrorLaw};
use super::{ErrorModel, ParamError};

/// Theorem 2 (Sec. 6.2, proof in A.2): `E[Z_mst^M] = (2 - M) / (M + 1) * eps * gamma`, M >= 2.
///
/// ```
/// use opac::theory::rule_bias::{min_bias, thm2_mst};
/// use opac::theory::{ErrorModel, ParamError};
///
/// // eps * gamma = 1, so the values are the bare fractions (2 - M) / (M + 1).
/// let model = |m| ErrorModel::new(m, 2.0, 0.5).unwrap();
/// // M = 2: mst of two is their mean, unbiased.
/// assert_eq!(thm2_mst(&model(2))?, 0.0);
/// // M = 3 (Clipped Triple Q): -1/4 eps gamma, as Sec. 6.2 states.
/// assert_eq!(thm2_mst(&model(3))?, -0.25);
/// // M = 5: -3/6.
/// assert_eq!(thm2_mst(&model(5))?, -0.5);
/// // Sec. 6.2's comparison: E[Z_mst^3] = -1/4 beats Clipped Double Q's E[Z_min^2] = -1/3.
/// assert!((min_bias(&model(2)) + 1.0 / 3.0).abs() < 1e-15);
/// assert!(thm2_mst(&model(3))? > min_bias(&model(2)));
/// // mst needs two values.
/// assert!(matches!(
///     thm2_mst(&model(1)),
///     Err(ParamError::TooFewEstimates { needed: 2, got: 1, .. })
/// ));
/// # Ok::<(), ParamError>(())
/// ```
pub fn thm2_mst(model: &ErrorModel) -> Result<f64, ParamError> {
    let model = model.require(2, "mst")?;
    let m = model.m() as f64;
    Ok((2.0 - m) / (m + 1.0) * model.eps() * model.gamma())
}

/// The min rule (Sec. 6.2, after Wu et al. 2020): `E[Z_min^M] = -(M - 1) / (M + 1) * eps * gamma`.
///
/// ```
/// use opac::theory::rule_bias::min_bias;
/// use opac::theory::ErrorModel;
///
/// // Figure 1a's eps = 0.5, gamma = 0.99 and M = 2: -1/3 eps gamma = -0.165.
/// let m2 = ErrorModel::new(2, 0.5, 0.99).unwrap();
/// assert!((min_bias(&m2) - (-0.165)).abs() < 1e-15);
/// // A single critic is unbiased; more critics underestimate more.
/// assert_eq!(min_bias(&m2.with_m(1).unwrap()), 0.0);
/// assert!(min_bias(&m2.with_m(3).unwrap()) < min_bias(&m2));
/// ```
pub fn min_bias(model: &ErrorModel) -> f64 {
    let m = model.m() as f64;
    -(m - 1.0) / (m + 1.0) * model.eps() * model.gamma()
}

/// Eq. 10 evaluated from the order statistics (Eq. 14-15) rather than from the
/// simplified form: `gamma / 2 * (E[Y_(1)] + E[Y_(2)])`. Equal to [`thm2_mst`].
pub fn mst_bias_from_order_stats(model: &ErrorModel) -> Result<f64, ParamError> {
    let model = model.require(2, "mst")?;
    let (m, eps) = (model.m(), model.eps());
    let y1 = uniform_order_stat_mean(1, m, eps)?;
    let y2 = uniform_order_stat_mean(2, m, eps)?;
    Ok(model.gamma() * 0.5 * (y1 + y2))
}

/// Beyond the paper: `E[Z_mst^M] = gamma E[mst(Y)]` for errors from any `law`.
pub fn mst_bias_for_law(law: &ErrorLaw, m: usize, gamma: f64) -> Result<f64, ParamError> {
    Ok(gamma * mst_mean(law, m)?)
}

/// Beyond the paper: `E[Z_min^M] = gamma E[Y_(1)]` for errors from any `law`.
pub fn min_bias_for_law(law: &ErrorLaw, m: usize, gamma: f64) -> Result<f64, ParamError> {
    Ok(gamma * min_mean(law, m)?)
}

/// Beyond the paper, for any law with a finite mean: mst over `M + 1` critics
/// underestimates less than min over `M`. The order-statistic recurrence
/// `M E[Y_(1:M+1)] + E[Y_(2:M+1)] = (M + 1) E[Y_(1:M)]` gives
///
/// `E[Z_mst^(M+1)] - E[Z_min^M] = gamma (M - 1)/2 (E[Y_(1:M)] - E[Y_(1:M+1)]) >= 0`,
///
/// since the minimum of more draws is smaller. (For M = 2 this is Sec. 6.2's comparison
/// of Clipped Triple Q with Clipped Double Q, for every law, not just the uniform.)
pub fn mst_next_minus_min(law: &ErrorLaw, m: usize, gamma: f64) -> Result<f64, ParamError> {
    let fewer = min_mean(law, m)?;
    let more = min_mean(law, m + 1)?;
    Ok(gamma * (m as f64 - 1.0) / 2.0 * (fewer - more))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_values() {
        // Sec. 6.2: E[Z_mst^3] = -eps gamma / 4 and E[Z_min^2] = -eps gamma / 3.
        let m3 = ErrorModel::new(3, 0.5, 0.99).unwrap();
        let m2 = ErrorModel::new(2, 0.5, 0.99).unwrap();
        assert!((thm2_mst(&m3).unwrap() + 0.25 * 0.5 * 0.99).abs() < 1e-15);
        assert!((min_bias(&m2) + 0.5 * 0.99 / 3.0).abs() < 1e-15);
        // mst of two is their mean: unbiased.
        assert_eq!(thm2_mst(&m2).unwrap(), 0.0);
        for m in 2..=20 {
            let model = ErrorModel::new(m, 0.8, 0.9).unwrap();
            let a = thm2_mst(&model).unwrap();
            let b = mst_bias_from_order_stats(&model).unwrap();
            assert!((a - b).abs() < 1e-14);
        }
        let one = ErrorModel::new(1, 0.5, 0.9).unwrap();
        assert!(thm2_mst(&one).is_err());
        assert_eq!(min_bias(&one), 0.0);
    }
}
