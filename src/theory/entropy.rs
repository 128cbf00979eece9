//! The `E[log pi]` terms that enter the targets of OPAC (A.3) and SAC (A.4), per action
//! dimension, and what Algorithm 1 computes in practice.
//!
//! Notation: the target policy is `N(mu, sigma^2)` (before any squashing); the smoothing
//! noise of Algorithm 1 is `eta ~ N(0, delta^2)`, clipped to `[-c, c]` in Table 4. The
//! paper writes `eta ~ N(0, delta)` and its A.3 derivation adds `delta` to `sigma^2`, so
//! there `delta` is a variance; Table 4's `N(0, 0.2)` is TD3's noise, whose 0.2 is a
//! standard deviation. We take `delta` as the standard deviation throughout, so the
//! paper's `sigma^2 + delta` reads `sigma^2 + delta^2` (see `theory/errata.md`).
//!
//! All values are `E[log pi]` (the negative entropy where the sample comes from the same
//! law as the density).

use super::quadrature::integrate;
use super::PolicyModel;
use statrs::distribution::{ContinuousCDF, Normal};
use std::f64::consts::{LN_2, PI};

/// A.3's boxed result: `E_OPAC[log pi(a'|s')] = -1/2 log(2 pi (sigma^2 + delta^2)) - 1/2`.
///
/// This is what A.3 really computes: the log-density of the *smoothed* law
/// `N(mu, sigma^2 + delta^2)` of `a' = mu + kappa sigma + eta`, at `a'`.
pub fn log_pi_opac_a3(p: &PolicyModel) -> f64 {
    // log sqrt(sigma^2 + delta^2) via hypot, so that tiny scales do not underflow.
    -0.5 * (2.0 * PI).ln() - p.sigma().hypot(p.delta()).ln() - 0.5
}

/// A.4, Eq. 17: `E_SAC[log pi(a'|s')] = -log(sigma sqrt(2 pi)) - 1/2`, the policy's own
/// log-density at its own sample.
///
/// This is also what OPAC computes in practice when, as A.3's last remark says, the log
/// probability is taken at the sampled action `a~` before the noise is added.
pub fn log_pi_sac_a4(p: &PolicyModel) -> f64 {
    -(p.sigma() * (2.0 * PI).sqrt()).ln() - 0.5
}

/// Algorithm 1 as printed: the policy density `N(mu, sigma^2)` evaluated at the noisy
/// action `a' = a~ + eta` with `eta ~ N(0, delta^2)` (no clipping):
/// `E = -1/2 log(2 pi sigma^2) - (sigma^2 + delta^2) / (2 sigma^2)`.
pub fn log_pi_policy_at_noisy_action(p: &PolicyModel) -> f64 {
    log_pi_sac_a4(p) - 0.5 * (p.delta() / p.sigma()).powi(2)
}

/// `E[clip(eta, -c, c)^2]` for `eta ~ N(0, delta^2)`: with `t = c / delta`,
/// `delta^2 (2 Phi(t) - 1 - 2 t phi(t)) + c^2 * 2 (1 - Phi(t))`.
pub fn clipped_normal_second_moment(delta: f64, clip: f64) -> f64 {
    if delta == 0.0 {
        return 0.0;
    }
    let n = Normal::new(0.0, 1.0).expect("standard normal");
    let t = clip / delta;
    let phi = (-0.5 * t * t).exp() / (2.0 * PI).sqrt();
    let tail = 1.0 - n.cdf(t);
    delta * delta * (1.0 - 2.0 * tail - 2.0 * t * phi) + clip * clip * 2.0 * tail
}

/// Algorithm 1 with Table 4's clipped smoothing noise: the policy density at
/// `a' = a~ + clip(eta, -c, c)`:
/// `E = -1/2 log(2 pi sigma^2) - (sigma^2 + E[clip(eta)^2]) / (2 sigma^2)`.
pub fn log_pi_policy_at_clipped_noisy_action(p: &PolicyModel) -> f64 {
    let m2 = clipped_normal_second_moment(p.delta(), p.clip());
    log_pi_sac_a4(p) - 0.5 * m2 / p.sigma().powi(2)
}

/// `log(1 - tanh(u)^2) = 2 (log 2 - |u| - log(1 + exp(-2|u|)))`, stable for large `|u|`.
pub fn log_one_minus_tanh_sq(u: f64) -> f64 {
    let a = u.abs();
    2.0 * (LN_2 - a - (-2.0 * a).exp().ln_1p())
}

/// The tanh-squashed policy that bounded action spaces need: `a = s tanh(u)` with
/// `u ~ N(mu, sigma^2)`, log-density `log N(u; mu, sigma^2) - log(s (1 - tanh(u)^2))`
/// (change of variables), so
/// `E[log pi(a)] = -1/2 log(2 pi sigma^2) - 1/2 - log s - E[log(1 - tanh(u)^2)]`,
/// the last expectation by quadrature.
pub fn log_pi_tanh_squashed(p: &PolicyModel, scale: f64) -> f64 {
    let (mu, sigma) = (p.mu(), p.sigma());
    let density = |u: f64| {
        let z = (u - mu) / sigma;
        (-0.5 * z * z).exp() / (sigma * (2.0 * PI).sqrt())
    };
    let correction = integrate(
        |u| log_one_minus_tanh_sq(u) * density(u),
        mu - 14.0 * sigma,
        mu + 14.0 * sigma,
        280,
    );
    log_pi_sac_a4(p) - scale.ln() - correction
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(sigma: f64, delta: f64) -> PolicyModel {
        PolicyModel::new(0.0, sigma, 0.2, delta, 0.5).unwrap()
    }

    #[test]
    fn special_cases() {
        // Without noise, A.3 reduces to A.4 and Algorithm 1 to both.
        let p = policy(0.7, 0.0);
        assert!((log_pi_opac_a3(&p) - log_pi_sac_a4(&p)).abs() < 1e-15);
        assert!((log_pi_policy_at_noisy_action(&p) - log_pi_sac_a4(&p)).abs() < 1e-15);
        // A huge clip leaves the noise unclipped; a tiny one removes it.
        assert!((clipped_normal_second_moment(0.2, 50.0) - 0.04).abs() < 1e-15);
        // ... and a tiny clip c leaves |eta| = c almost surely: E = c^2 (1 - O(c / delta)).
        // (The delta^2 term cancels to ~1e-16 delta^2 absolute, 4e-6 relative to c^2 here.)
        let m = clipped_normal_second_moment(0.2, 1e-6);
        assert!((m / 1e-12 - 1.0).abs() < 1e-5, "{m}");
        // E[clip(Z, -1, 1)^2] = (2 Phi(1) - 1 - 2 phi(1)) + 2 (1 - Phi(1)) = 1 - 2 phi(1).
        let phi1 = (-0.5f64).exp() / (2.0 * PI).sqrt();
        assert!((clipped_normal_second_moment(1.0, 1.0) - (1.0 - 2.0 * phi1)).abs() < 1e-15);
        // The tanh correction is finite and positive: squashing concentrates mass.
        let q = policy(1.0, 0.2);
        assert!(log_pi_tanh_squashed(&q, 1.0) > log_pi_sac_a4(&q));
        assert!((log_one_minus_tanh_sq(0.3) - (1.0 - 0.3f64.tanh().powi(2)).ln()).abs() < 1e-14);
        assert!(log_one_minus_tanh_sq(400.0).is_finite());
    }

    // The correction's quadrature spans +-14 sigma around mu whatever sigma is: checked
    // against the same expectation in the standard variable z = (u - mu) / sigma, from
    // a narrow policy (sigma = 0.001, whose mass a range off by a constant would put in
    // one panel) to a wide one.
    #[test]
    fn tanh_correction_follows_the_policys_scale() {
        for (mu, sigma, s) in [(0.3, 0.001, 1.0f64), (0.0, 0.05, 3.0), (-1.0, 1.5, 1.0)] {
            let p = PolicyModel::new(mu, sigma, 0.2, 0.0, 0.5).unwrap();
            let phi = |z: f64| (-0.5 * z * z).exp() / (2.0 * PI).sqrt();
            let correction = integrate(
                |z| log_one_minus_tanh_sq(mu + sigma * z) * phi(z),
                -14.0,
                14.0,
                2800,
            );
            let want = log_pi_sac_a4(&p) - s.ln() - correction;
            let got = log_pi_tanh_squashed(&p, s);
            assert!(
                (got - want).abs() < 1e-12 * want.abs().max(1.0),
                "sigma {sigma}: {got} vs {want}"
            );
        }
    }

    // The squashed density integrates to one over (-s, s): a wrong Jacobian would not.
    #[test]
    fn tanh_squashed_density_is_normalised() {
        let (mu, sigma, s) = (0.4f64, 0.8f64, 2.0f64);
        let density = |a: f64| {
            let u = (a / s).atanh();
            let z = (u - mu) / sigma;
            (-0.5 * z * z).exp() / (sigma * (2.0 * PI).sqrt()) / (s * (1.0 - (a / s).powi(2)))
        };
        let total = integrate(density, -s * (1.0 - 1e-12), s * (1.0 - 1e-12), 4000);
        assert!((total - 1.0).abs() < 1e-6, "{total}");
    }
}
