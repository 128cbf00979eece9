//! The expected target errors of OPAC (Sec. 7, Eq. 12-13) and of SAC, TD3 and TADD
//! (A.5), under the error model of Sec. 6.2 and the Gaussian policy of A.3/A.4.
//!
//! Each algorithm's error is the critic term plus, for the entropy-regularised ones,
//! `-alpha gamma E[log pi]`. The `paper_*` functions are the printed final formulas,
//! kept literally; the others compose our checked pieces, so that a disagreement
//! between the two shows where the paper's algebra (or reading) differs.

use super::entropy::{log_pi_opac_a3, log_pi_sac_a4};
use super::rule_bias::{min_bias, thm2_mst};
use super::{ErrorModel, ParamError, PolicyModel, TaddModel};
use std::f64::consts::PI;

fn with_m(model: &ErrorModel, m: usize) -> Result<ErrorModel, ParamError> {
    model.with_m(m)
}

/// Eq. 12 with A.3's entropy term: `E[Z_OPAC] = E[Z_mst^3] - alpha gamma E_OPAC[log pi]`.
pub fn error_opac(model: &ErrorModel, p: &PolicyModel) -> Result<f64, ParamError> {
    let m3 = with_m(model, 3)?;
    Ok(thm2_mst(&m3)? - p.alpha() * m3.gamma() * log_pi_opac_a3(p))
}

/// Eq. 13 as printed: `-1/4 eps gamma + alpha gamma / 2 log(2 pi (sigma^2 + delta)) + alpha gamma / 2`
/// (with `delta` the noise variance, here `delta^2`).
pub fn paper_error_opac(model: &ErrorModel, p: &PolicyModel) -> f64 {
    let (eps, gamma, alpha) = (model.eps(), model.gamma(), p.alpha());
    let var = p.sigma().powi(2) + p.delta().powi(2);
    -0.25 * eps * gamma + alpha * gamma / 2.0 * (2.0 * PI * var).ln() + alpha * gamma / 2.0
}

/// OPAC as A.3's last remark says it is run: the log-probability at the sampled action
/// `a~` before the noise, so `E[Z] = E[Z_mst^3] - alpha gamma E_SAC[log pi]`.
pub fn error_opac_in_practice(model: &ErrorModel, p: &PolicyModel) -> Result<f64, ParamError> {
    let m3 = with_m(model, 3)?;
    Ok(thm2_mst(&m3)? - p.alpha() * m3.gamma() * log_pi_sac_a4(p))
}

/// A.5: `E[Z_SAC] = E[Z_min^2] - alpha gamma E_SAC[log pi]`.
pub fn error_sac(model: &ErrorModel, p: &PolicyModel) -> Result<f64, ParamError> {
    let m2 = with_m(model, 2)?;
    Ok(min_bias(&m2) - p.alpha() * m2.gamma() * log_pi_sac_a4(p))
}

/// A.5 as printed: `-1/3 eps gamma + alpha gamma log(sigma sqrt(2 pi)) + alpha gamma / 2`.
pub fn paper_error_sac(model: &ErrorModel, p: &PolicyModel) -> f64 {
    let (eps, gamma, alpha) = (model.eps(), model.gamma(), p.alpha());
    -eps * gamma / 3.0 + alpha * gamma * (p.sigma() * (2.0 * PI).sqrt()).ln() + alpha * gamma / 2.0
}

/// A.5: `E[Z_TD3] = E[Z_min^2]`.
pub fn error_td3(model: &ErrorModel) -> Result<f64, ParamError> {
    Ok(min_bias(&with_m(model, 2)?))
}

/// A.5 as printed: `-1/3 eps gamma`.
pub fn paper_error_td3(model: &ErrorModel) -> f64 {
    -model.eps() * model.gamma() / 3.0
}

/// TADD's error when the third critic's estimate is biased by `lambda`: the target is
/// `r + gamma (beta min(Q'_1, Q'_2) + (1 - beta) Q'_3-average)`, so
/// `E[Z_TADD] = beta E[Z_min^2] + gamma (1 - beta) lambda`.
pub fn error_tadd(model: &ErrorModel, t: &TaddModel) -> Result<f64, ParamError> {
    let m2 = with_m(model, 2)?;
    Ok(t.beta() * min_bias(&m2) + m2.gamma() * (1.0 - t.beta()) * t.lambda())
}

/// A.5 as printed: `-1/3 eps gamma beta + (1 - beta) lambda` (no `gamma` on the
/// `lambda` term).
pub fn paper_error_tadd(model: &ErrorModel, t: &TaddModel) -> f64 {
    -model.eps() * model.gamma() * t.beta() / 3.0 + (1.0 - t.beta()) * t.lambda()
}

#[cfg(test)]
mod tests {
    use super::*;

    // A.5 as printed, by hand: eps 0.3, gamma 0.9, beta 0.75, lambda 0.4 give
    // -0.3 * 0.9 * 0.75 / 3 + 0.25 * 0.4 = -0.0675 + 0.1.
    #[test]
    fn tadd_error_as_printed_by_hand() {
        let model = ErrorModel::new(3, 0.3, 0.9).unwrap();
        let tadd = TaddModel::new(0.75, 0.4).unwrap();
        assert!((paper_error_tadd(&model, &tadd) - 0.0325).abs() < 1e-15);
    }

    #[test]
    fn paper_formulas_versus_composition() {
        let model = ErrorModel::new(3, 0.5, 0.99).unwrap();
        let p = PolicyModel::new(0.0, 0.3, 0.2, 0.2, 0.5).unwrap();
        let t = TaddModel::new(0.95, 1.0).unwrap();
        assert!((error_opac(&model, &p).unwrap() - paper_error_opac(&model, &p)).abs() < 1e-14);
        assert!((error_sac(&model, &p).unwrap() - paper_error_sac(&model, &p)).abs() < 1e-14);
        assert!((error_td3(&model).unwrap() - paper_error_td3(&model)).abs() < 1e-15);
        // The printed TADD formula misses gamma on lambda: off by (1 - gamma)(1 - beta) lambda.
        let gap = paper_error_tadd(&model, &t) - error_tadd(&model, &t).unwrap();
        assert!((gap - 0.01 * 0.05 * 1.0).abs() < 1e-14);
        // In practice (log pi at a~, no noise) the entropy bonus is smaller than A.3's, so
        // OPAC underestimates more than Eq. 13 says, unless delta = 0.
        assert!(error_opac_in_practice(&model, &p).unwrap() < error_opac(&model, &p).unwrap());
        let p0 = PolicyModel::new(0.0, 0.3, 0.2, 0.0, 0.5).unwrap();
        assert!(
            (error_opac_in_practice(&model, &p0).unwrap() - error_opac(&model, &p0).unwrap()).abs()
                < 1e-15
        );
    }
}
