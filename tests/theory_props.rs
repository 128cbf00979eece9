//! Property tests of the target rules and the paper's closed forms.
//!
//! Structural properties are exact identities and inequalities. Statistical properties
//! compare a closed form with a seeded Monte-Carlo estimate of `SAMPLES` draws and
//! accept when it lies within the `LEVEL` interval. A property with `CASES` cases of
//! `k` checks each fails a correct closed form by sampling noise alone with probability
//! at most `CASES * k * (1 - LEVEL)`; over the whole file that is `SUITE_FALSE_POSITIVE_RATE`
//! (the `CHECKS` constant counts the checks). Cases come from a fixed proptest seed, and
//! each case's Monte-Carlo seed is one of its drawn parameters, so a run repeats exactly.

mod common;

use common::*;
use opac::montecarlo::{estimate, estimate_rows, fill_uniform, Estimate};
use opac::progress::Silent;
use opac::targets::{self, RuleKind, TargetRule};
use opac::theory::entropy::*;
use opac::theory::errors::*;
use opac::theory::fig1::{lcb_constant, population_violation_probability, violates_sample_bound};
use opac::theory::order_stats::{order_stat_mean, uniform_order_stat_mean, ErrorLaw};
use opac::theory::rule_bias::{
    min_bias, min_bias_for_law, mst_bias_for_law, mst_next_minus_min, thm2_mst,
};
use opac::theory::{ErrorModel, PolicyModel, TaddModel};
use proptest::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::f64::consts::PI;

/// Monte-Carlo draws per case: 64,000, so that the intervals at `LEVEL` are as narrow as
/// 40,000 draws gave at a 0.9999 level (z 4.89 against 3.89: 1.58 times the draws), and a
/// closed form wrong by as much as before is still caught.
const SAMPLES: usize = 64_000;
/// Confidence level of each case's acceptance interval: 1 - 1e-6.
const LEVEL: f64 = 1.0 - 1e-6;
/// Cases per statistical property.
const CASES: u32 = 32;
/// Monte-Carlo checks per case, summed over the statistical properties below:
/// theorem2_mst 1, min_rule_bias 1, uniform_order_statistic 1, non_uniform_mst_and_min 2,
/// entropy_terms 5, expected_errors 5, fig1b_population_probability 1.
const CHECKS: u32 = 1 + 1 + 1 + 2 + 5 + 5 + 1;
/// Upper bound on the chance that any statistical check of this file fails a correct
/// closed form by sampling noise alone (Bonferroni): 32 * 16 * 1e-6 = 0.05%. The seeds
/// are fixed, so a run repeats its draws; what this rate bounds is the chance that a
/// change to a random stream (a new seed, another order of draws) turns the suite red
/// with no bug, which at 0.9999 was 5.1%.
const SUITE_FALSE_POSITIVE_RATE: f64 = (CASES * CHECKS) as f64 * (1.0 - LEVEL);
// Raising CASES or CHECKS, or lowering LEVEL, past a 0.1% suite rate does not compile.
const _: () = assert!(SUITE_FALSE_POSITIVE_RATE < 1e-3);

/// Slack for the closed forms' quadrature rounding.
const QUADRATURE_TOL: f64 = 1e-9;

fn check(est: Estimate, closed: f64) -> Result<(), TestCaseError> {
    prop_assert!(
        est.agrees_with(closed, LEVEL, QUADRATURE_TOL),
        "closed form {closed} outside the {LEVEL} interval {:?} of the estimate {} (n = {})",
        est.interval(LEVEL),
        est.mean,
        est.samples
    );
    Ok(())
}

fn uniform_row(eps: f64) -> impl Fn(&mut ChaCha8Rng, ndarray::ArrayViewMut1<f64>) + Copy {
    move |rng, mut row| fill_uniform(rng, row.as_slice_mut().unwrap(), eps)
}

fn n(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

fn log_n(x: f64, mu: f64, var: f64) -> f64 {
    -0.5 * (2.0 * PI * var).ln() - (x - mu).powi(2) / (2.0 * var)
}

// ---------- structural properties of the rules ----------

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn rules_are_ordered(q in ensemble_values()) {
        let (lo, mst, mean) = (targets::min(&q).unwrap(), targets::mst(&q).unwrap(), targets::mean(&q).unwrap());
        let hi = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        prop_assert!(lo <= mst && mst <= mean + 1e-9 * mean.abs().max(1.0), "min {lo} mst {mst} mean {mean}");
        prop_assert!(mean <= hi);
        // mst is the mean of the two smallest: sort and compare.
        let mut s = q.clone();
        s.sort_by(f64::total_cmp);
        prop_assert_eq!(mst, (s[0] + s[1]) / 2.0);
    }

    #[test]
    fn rules_are_shift_and_scale_equivariant(q in ensemble_values(), c in -100.0f64..100.0, k in 0.01f64..100.0) {
        for kind in [RuleKind::Min, RuleKind::Mst, RuleKind::Mean] {
            let rule = TargetRule::new(kind, q.len(), 0.5).unwrap();
            let base = rule.apply(&q);
            let shifted: Vec<f64> = q.iter().map(|x| x + c).collect();
            let scaled: Vec<f64> = q.iter().map(|x| x * k).collect();
            let tol = 1e-9 * (base.abs() + c.abs() + 1.0);
            prop_assert!((rule.apply(&shifted) - (base + c)).abs() <= tol);
            prop_assert!((rule.apply(&scaled) - base * k).abs() <= 1e-9 * (base.abs() * k + 1.0));
            // Permutation invariance.
            let mut rev = q.clone();
            rev.reverse();
            prop_assert!((rule.apply(&rev) - base).abs() <= 1e-9 * (base.abs() + 1.0));
        }
    }

    #[test]
    fn tadd_interpolates_min_pair_and_third_average(q in tadd_values(), b in beta()) {
        let t = targets::tadd(&q, b).unwrap();
        let pair = q[0].min(q[1]);
        let third = targets::mean(&q[2..]).unwrap();
        prop_assert!(t >= pair.min(third) - 1e-9 && t <= pair.max(third) + 1e-9);
        prop_assert_eq!(targets::tadd(&q, 1.0).unwrap(), pair);
    }

    // Figure 1b, per-sample reading: mst >= mean - sqrt((M-2)/2) std always, so
    // mst >= mean - std whenever M <= 4.
    #[test]
    fn mst_lower_confidence_bound(q in ensemble_values()) {
        let m = q.len() as f64;
        let mu = q.iter().sum::<f64>() / m;
        let sd = (q.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / m).sqrt();
        let mst = targets::mst(&q).unwrap();
        prop_assert!(mst >= mu - lcb_constant(q.len()) * sd - 1e-9 * (mu.abs() + sd + 1.0));
        if q.len() <= 4 {
            prop_assert!(!violates_sample_bound(&q));
        }
    }
}

// ---------- structural properties of the closed forms ----------

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn mst_underestimates_less_than_min_and_both_fall_with_m(m in ensemble_size(), e in eps(), g in 0.01f64..0.999) {
        let model = ErrorModel::new(m, e, g).unwrap();
        let next = ErrorModel::new(m + 1, e, g).unwrap();
        prop_assert!(thm2_mst(&model).unwrap() > min_bias(&model));
        prop_assert!(thm2_mst(&next).unwrap() < thm2_mst(&model).unwrap());
        prop_assert!(min_bias(&next) < min_bias(&model));
        // Sec. 6.2: three-critic mst beats two-critic min.
        let (m3, m2) = (model.with_m(3).unwrap(), model.with_m(2).unwrap());
        prop_assert!(thm2_mst(&m3).unwrap() > min_bias(&m2));
    }

    #[test]
    fn order_statistics_sum_to_zero_and_are_symmetric(m in ensemble_size(), scale in 0.1f64..3.0) {
        for law in [ErrorLaw::uniform(scale).unwrap(), ErrorLaw::normal(scale).unwrap(), ErrorLaw::laplace(scale).unwrap()] {
            let means: Vec<f64> = (1..=m).map(|k| order_stat_mean(&law, k, m).unwrap()).collect();
            // sum_k Y_(k) = sum_i Y_i, whose mean is 0.
            prop_assert!(means.iter().sum::<f64>().abs() < 1e-8 * scale * m as f64);
            for k in 0..m {
                prop_assert!((means[k] + means[m - 1 - k]).abs() < 1e-8 * scale);
                if k > 0 { prop_assert!(means[k] > means[k - 1]); }
            }
            prop_assert!(mst_bias_for_law(&law, m, 0.9).unwrap() > min_bias_for_law(&law, m, 0.9).unwrap());
            // mst over M+1 minus min over M: the recurrence identity, and it is positive.
            let gap = mst_bias_for_law(&law, m + 1, 0.9).unwrap() - min_bias_for_law(&law, m, 0.9).unwrap();
            let identity = mst_next_minus_min(&law, m, 0.9).unwrap();
            prop_assert!((gap - identity).abs() < 1e-9 * scale, "{gap} vs {identity}");
            prop_assert!(identity > 0.0);
        }
    }
}

// ---------- closed forms against Monte-Carlo ----------

proptest! {
    #![proptest_config(config(CASES))]

    #[test]
    fn theorem2_mst(m in ensemble_size(), e in eps(), g in gamma(), seed in mc_seed()) {
        let model = ErrorModel::new(m, e, g).unwrap();
        let est = estimate_rows(SAMPLES, seed, m, uniform_row(e), |r| g * targets::mst_unchecked(r), &Silent);
        check(est, thm2_mst(&model).unwrap())?;
    }

    #[test]
    fn min_rule_bias(m in ensemble_size(), e in eps(), g in gamma(), seed in mc_seed()) {
        let model = ErrorModel::new(m, e, g).unwrap();
        let est = estimate_rows(SAMPLES, seed, m, uniform_row(e), |r| g * targets::min_unchecked(r), &Silent);
        check(est, min_bias(&model))?;
    }

    #[test]
    fn uniform_order_statistic(m in ensemble_size(), k_frac in 0.0f64..1.0, e in eps(), seed in mc_seed()) {
        let k = 1 + ((k_frac * m as f64) as usize).min(m - 1);
        let est = estimate_rows(SAMPLES, seed, m, uniform_row(e), |r| {
            let mut s = r.to_vec();
            s.sort_by(f64::total_cmp);
            s[k - 1]
        }, &Silent);
        check(est, uniform_order_stat_mean(k, m, e).unwrap())?;
    }

    #[test]
    fn non_uniform_mst_and_min(m in ensemble_size(), scale in 0.05f64..3.0, which in 0usize..2, g in gamma(), seed in mc_seed()) {
        let law = [ErrorLaw::normal(scale).unwrap(), ErrorLaw::laplace(scale).unwrap()][which];
        let fill = move |rng: &mut ChaCha8Rng, mut row: ndarray::ArrayViewMut1<f64>| row.iter_mut().for_each(|v| *v = law.sample(rng));
        let est = estimate_rows(SAMPLES, seed, m, fill, |r| g * targets::mst_unchecked(r), &Silent);
        check(est, mst_bias_for_law(&law, m, g).unwrap())?;
        let est = estimate_rows(SAMPLES, seed ^ 1, m, fill, |r| g * targets::min_unchecked(r), &Silent);
        check(est, min_bias_for_law(&law, m, g).unwrap())?;
    }

    #[test]
    fn entropy_terms(mu in -2.0f64..2.0, s in sigma(), d in delta(), clip in 0.05f64..1.0, scale in 0.2f64..3.0, seed in mc_seed()) {
        let p = PolicyModel::new(mu, s, 0.2, d, clip).unwrap();
        // A.3 as derived: the smoothed law's own density.
        check(estimate(SAMPLES, seed, |r| { let a = mu + s * n(r) + d * n(r); log_n(a, mu, s * s + d * d) }, &Silent), log_pi_opac_a3(&p))?;
        // A.4 (and OPAC's log pi at a~).
        check(estimate(SAMPLES, seed ^ 1, |r| log_n(mu + s * n(r), mu, s * s), &Silent), log_pi_sac_a4(&p))?;
        // Algorithm 1: policy density at the noisy action, unclipped and clipped.
        check(estimate(SAMPLES, seed ^ 2, |r| log_n(mu + s * n(r) + d * n(r), mu, s * s), &Silent), log_pi_policy_at_noisy_action(&p))?;
        check(estimate(SAMPLES, seed ^ 3, |r| log_n(mu + s * n(r) + (d * n(r)).clamp(-clip, clip), mu, s * s), &Silent), log_pi_policy_at_clipped_noisy_action(&p))?;
        // The tanh-squashed policy: change of variables checked against sampled log-densities.
        check(estimate(SAMPLES, seed ^ 4, |r| {
            let u = mu + s * n(r);
            log_n(u, mu, s * s) - (scale * (1.0 - u.tanh().powi(2))).ln()
        }, &Silent), log_pi_tanh_squashed(&p, scale))?;
    }

    #[test]
    fn expected_errors(e in eps(), g in gamma(), a in alpha(), s in sigma(), d in delta(), b in beta(), l in lambda(), seed in mc_seed()) {
        let model = ErrorModel::new(3, e, g).unwrap();
        let p = PolicyModel::new(0.0, s, a, d, 0.5).unwrap();
        let t = TaddModel::new(b, l).unwrap();
        let mut y = [0.0; 3];
        let opac = estimate(SAMPLES, seed, |r| {
            fill_uniform(r, &mut y, e);
            g * targets::mst_unchecked(&y) - a * g * log_n(s * n(r) + d * n(r), 0.0, s * s + d * d)
        }, &Silent);
        check(opac, error_opac(&model, &p).unwrap())?;
        let practice = estimate(SAMPLES, seed ^ 1, |r| {
            fill_uniform(r, &mut y, e);
            g * targets::mst_unchecked(&y) - a * g * log_n(s * n(r), 0.0, s * s)
        }, &Silent);
        check(practice, error_opac_in_practice(&model, &p).unwrap())?;
        let sac = estimate(SAMPLES, seed ^ 2, |r| {
            fill_uniform(r, &mut y[..2], e);
            g * targets::min_unchecked(&y[..2]) - a * g * log_n(s * n(r), 0.0, s * s)
        }, &Silent);
        check(sac, error_sac(&model, &p).unwrap())?;
        let td3 = estimate(SAMPLES, seed ^ 3, |r| { fill_uniform(r, &mut y[..2], e); g * targets::min_unchecked(&y[..2]) }, &Silent);
        check(td3, error_td3(&model).unwrap())?;
        let tadd = estimate(SAMPLES, seed ^ 4, |r| {
            fill_uniform(r, &mut y, e);
            y[2] += l;
            g * targets::tadd_unchecked(&y, b)
        }, &Silent);
        check(tadd, error_tadd(&model, &t).unwrap())?;
    }

    #[test]
    fn fig1b_population_probability(m in ensemble_size(), e in eps(), seed in mc_seed()) {
        let law = ErrorLaw::uniform(e).unwrap();
        let bound = -law.std_dev();
        let est = estimate_rows(SAMPLES, seed, m, uniform_row(e), |r| f64::from(u8::from(targets::mst_unchecked(r) < bound)), &Silent);
        check(est, population_violation_probability(&law, m).unwrap())?;
    }
}

// ---------- where the paper is wrong: the Monte-Carlo evidence ----------

/// Sample size of the refutation tests; each refutation must clear the interval at
/// `LEVEL` with this many draws (seed fixed).
const REFUTE_SAMPLES: usize = 400_000;
const REFUTE_SEED: u64 = 20_231;

// A.5's TADD error omits gamma on the third critic's bias: with gamma = 0.5 the printed
// value sits far outside the estimate's interval, ours inside.
#[test]
fn tadd_error_as_printed_misses_gamma() {
    let model = ErrorModel::new(3, 0.5, 0.5).unwrap();
    let t = TaddModel::new(0.5, 2.0).unwrap();
    let mut y = [0.0; 3];
    let est = estimate(
        REFUTE_SAMPLES,
        REFUTE_SEED,
        |r| {
            fill_uniform(r, &mut y, 0.5);
            y[2] += 2.0;
            0.5 * targets::tadd_unchecked(&y, 0.5)
        },
        &Silent,
    );
    assert!(est.agrees_with(error_tadd(&model, &t).unwrap(), LEVEL, 0.0));
    assert!(
        !est.agrees_with(paper_error_tadd(&model, &t), LEVEL, 0.0),
        "{est:?}"
    );
}

// A.3's entropy term is the smoothed law's density; Algorithm 1 evaluates the policy's
// density, with or without the noise, and both differ from A.3's value.
#[test]
fn opac_entropy_in_practice_differs_from_a3() {
    let p = PolicyModel::new(0.0, 0.3, 0.2, 0.2, 0.5).unwrap();
    let a3 = log_pi_opac_a3(&p);
    let noisy = estimate(
        REFUTE_SAMPLES,
        REFUTE_SEED,
        |r| log_n(0.3 * n(r) + (0.2 * n(r)).clamp(-0.5, 0.5), 0.0, 0.09),
        &Silent,
    );
    let plain = estimate(
        REFUTE_SAMPLES,
        REFUTE_SEED + 1,
        |r| log_n(0.3 * n(r), 0.0, 0.09),
        &Silent,
    );
    assert!(!noisy.agrees_with(a3, LEVEL, 0.0), "{noisy:?} vs {a3}");
    assert!(!plain.agrees_with(a3, LEVEL, 0.0), "{plain:?} vs {a3}");
    assert!(plain.agrees_with(log_pi_sac_a4(&p), LEVEL, 0.0));
}
