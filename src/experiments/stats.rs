//! Statistics over a few seeds: across-seed mean and standard deviation, the moving
//! average the paper smooths its curves with (Sec. 8.1), and the interval estimates of
//! Agarwal et al. (2021), "Deep Reinforcement Learning at the Edge of the Statistical
//! Precipice" (NeurIPS): the interquartile mean (IQM), stratified-bootstrap confidence
//! intervals and the probability of improvement.
//!
//! Definitions follow the paper's `rliable` library so numbers can be compared:
//! IQM is `scipy.stats.trim_mean(x, 0.25)`, intervals are percentile intervals with
//! linear interpolation between order statistics, and the bootstrap resamples the runs of
//! each task (stratum) with replacement, independently per task and per algorithm.

use crate::progress::Progress;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Why a statistic could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StatsError {
    /// No values (or no strata) at all.
    #[error("a statistic of no values")]
    Empty,
    /// The stratum (task) at this index holds no values.
    #[error("stratum {0} holds no values")]
    EmptyStratum(usize),
    /// Two score sets over different numbers of tasks.
    #[error("the two score sets have {0} and {1} tasks; they must match")]
    StrataMismatch(usize, usize),
    /// A confidence level outside `(0, 1)`.
    #[error("confidence must lie strictly between 0 and 1, got {0}")]
    Confidence(f64),
    /// A bootstrap of zero resamples.
    #[error("the bootstrap needs at least one resample")]
    ZeroReps,
    /// A moving average over zero points.
    #[error("the moving-average window must be at least 1")]
    ZeroWindow,
    /// A test that needs at least two values per sample got fewer.
    #[error("a sample of {0} value(s); the test needs at least 2")]
    TooFew(usize),
    /// A NaN or infinite value.
    #[error("value {0} is not finite")]
    NonFinite(f64),
}

fn check(xs: &[f64]) -> Result<(), StatsError> {
    if xs.is_empty() {
        return Err(StatsError::Empty);
    }
    match xs.iter().find(|x| !x.is_finite()) {
        Some(&x) => Err(StatsError::NonFinite(x)),
        None => Ok(()),
    }
}

/// `(1/n) sum_i x_i`.
pub fn mean(xs: &[f64]) -> Result<f64, StatsError> {
    check(xs)?;
    Ok(xs.iter().sum::<f64>() / xs.len() as f64)
}

/// The population standard deviation `sqrt((1/n) sum_i (x_i - mean)^2)` (NumPy's
/// `np.std` default, which the shaded bands of RL papers are usually drawn with); zero
/// for one value.
pub fn std_dev(xs: &[f64]) -> Result<f64, StatsError> {
    let m = mean(xs)?;
    Ok((xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64).sqrt())
}

/// Welch's two-sample t-test of equal means without assuming equal variances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WelchTest {
    /// `t = (mean x - mean y) / sqrt(s_x^2 / n_x + s_y^2 / n_y)`, sample variances (n - 1).
    pub t: f64,
    /// The Welch-Satterthwaite degrees of freedom
    /// `(s_x^2/n_x + s_y^2/n_y)^2 / ((s_x^2/n_x)^2/(n_x - 1) + (s_y^2/n_y)^2/(n_y - 1))`.
    pub df: f64,
    /// The two-sided p-value `2 P(T_df > |t|)`.
    pub p: f64,
}

/// Welch's t-test (Welch 1947) of `x` against `y`, each of at least two values; `scipy.stats.
/// ttest_ind(x, y, equal_var=False)` gives the same `t` and `p`. Two samples without any
/// spread give `p = 1` when their means agree and `p = 0` when they differ.
pub fn welch_t_test(x: &[f64], y: &[f64]) -> Result<WelchTest, StatsError> {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    check(x)?;
    check(y)?;
    if x.len() < 2 || y.len() < 2 {
        return Err(StatsError::TooFew(x.len().min(y.len())));
    }
    let moments = |v: &[f64]| {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / (n - 1.0);
        (n, m, var / n)
    };
    let ((nx, mx, vx), (ny, my, vy)) = (moments(x), moments(y));
    let se2 = vx + vy;
    if se2 == 0.0 {
        let p = if mx == my { 1.0 } else { 0.0 };
        return Ok(WelchTest {
            t: if mx == my {
                0.0
            } else {
                f64::INFINITY.copysign(mx - my)
            },
            df: nx + ny - 2.0,
            p,
        });
    }
    let t = (mx - my) / se2.sqrt();
    let df = se2 * se2 / (vx * vx / (nx - 1.0) + vy * vy / (ny - 1.0));
    let dist = StudentsT::new(0.0, 1.0, df).expect("df > 0");
    Ok(WelchTest {
        t,
        df,
        p: (2.0 * dist.sf(t.abs())).min(1.0),
    })
}

/// Holm's (1979) step-down correction: which of the hypotheses with p-values `p` are
/// rejected at family-wise level `level`. Sorted ascending, the k-th smallest (k from 0)
/// is rejected while `p_(k) <= level / (m - k)`; the first that is not stops the
/// rejections. Controls the family-wise error at `level` under any dependence.
pub fn holm_rejections(p: &[f64], level: f64) -> Vec<bool> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut rejected = vec![false; m];
    for (k, &i) in order.iter().enumerate() {
        if p[i] > level / (m - k) as f64 {
            break;
        }
        rejected[i] = true;
    }
    rejected
}

/// The trailing simple moving average over `window` points: `y_i` is the mean of
/// `x_{max(0, i-w+1)} .. x_i`, so the first points average what exists so far and the
/// output is as long as the input. `window = 1` returns the input.
pub fn moving_average(xs: &[f64], window: usize) -> Result<Vec<f64>, StatsError> {
    if window == 0 {
        return Err(StatsError::ZeroWindow);
    }
    let mut out = Vec::with_capacity(xs.len());
    let mut sum = 0.0;
    for i in 0..xs.len() {
        sum += xs[i];
        if i >= window {
            sum -= xs[i - window];
        }
        out.push(sum / (i + 1).min(window) as f64);
    }
    Ok(out)
}

/// The interquartile mean: sort, drop `floor(n/4)` values at each end, average the rest
/// (`scipy.stats.trim_mean(x, 0.25)`, as `rliable.metrics.aggregate_iqm`). With fewer
/// than four values nothing is dropped.
pub fn iqm(xs: &[f64]) -> Result<f64, StatsError> {
    check(xs)?;
    let mut sorted = xs.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = sorted.len() / 4;
    mean(&sorted[cut..sorted.len() - cut])
}

/// The probability that a run of X scores above a run of Y, ties counting one half:
/// `P(X > Y) = (1/(n m)) sum_i sum_j ([x_i > y_j] + [x_i = y_j] / 2)`, the Mann-Whitney
/// U statistic over `n m` (Agarwal et al., 2021, Sec. 5; `rliable`'s per-task term).
pub fn prob_improvement(x: &[f64], y: &[f64]) -> Result<f64, StatsError> {
    check(x)?;
    check(y)?;
    let mut wins = 0.0;
    for &a in x {
        for &b in y {
            if a > b {
                wins += 1.0;
            } else if a == b {
                wins += 0.5;
            }
        }
    }
    Ok(wins / (x.len() * y.len()) as f64)
}

/// The probability of improvement averaged over tasks: `(1/M) sum_m P(X_m > Y_m)`, where
/// `x[m]` and `y[m]` are the runs of X and Y on task `m`.
pub fn prob_improvement_over_tasks(x: &[Vec<f64>], y: &[Vec<f64>]) -> Result<f64, StatsError> {
    if x.len() != y.len() {
        return Err(StatsError::StrataMismatch(x.len(), y.len()));
    }
    if x.is_empty() {
        return Err(StatsError::Empty);
    }
    let mut sum = 0.0;
    for (xm, ym) in x.iter().zip(y) {
        sum += prob_improvement(xm, ym)?;
    }
    Ok(sum / x.len() as f64)
}

/// The `q`-quantile of sorted values, interpolating linearly between order statistics
/// (NumPy's default `np.percentile` method).
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    debug_assert!(!sorted.is_empty() && (0.0..=1.0).contains(&q));
    let h = (sorted.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = h.ceil() as usize;
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// A point estimate with its confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// The statistic on the data itself.
    pub estimate: f64,
    /// The lower end: the `(1 - confidence) / 2` quantile of the bootstrap statistics.
    pub low: f64,
    /// The upper end: the `(1 + confidence) / 2` quantile of the bootstrap statistics.
    pub high: f64,
}

/// The stratified bootstrap: `reps` resamples, a two-sided `confidence` interval, a fixed
/// `seed` so that reports are reproducible.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bootstrap {
    reps: usize,
    confidence: f64,
    seed: u64,
}

impl Bootstrap {
    /// A bootstrap of `reps >= 1` resamples giving `confidence` intervals,
    /// `0 < confidence < 1` (e.g. 0.95), drawn from a ChaCha8 generator seeded by `seed`.
    pub fn new(reps: usize, confidence: f64, seed: u64) -> Result<Self, StatsError> {
        if reps == 0 {
            return Err(StatsError::ZeroReps);
        }
        if !(confidence > 0.0 && confidence < 1.0) {
            return Err(StatsError::Confidence(confidence));
        }
        Ok(Bootstrap {
            reps,
            confidence,
            seed,
        })
    }

    /// The number of resamples.
    pub fn reps(&self) -> usize {
        self.reps
    }

    /// The two-sided confidence level of the intervals.
    pub fn confidence(&self) -> f64 {
        self.confidence
    }

    /// The seed of the resampling.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    fn interval(&self, estimate: f64, mut samples: Vec<f64>) -> Interval {
        samples.sort_by(f64::total_cmp);
        let tail = (1.0 - self.confidence) / 2.0;
        Interval {
            estimate,
            low: quantile_sorted(&samples, tail),
            high: quantile_sorted(&samples, 1.0 - tail),
        }
    }

    /// The IQM of all runs of all tasks, with an interval from resampling each task's
    /// runs with replacement (`rliable`'s `StratifiedBootstrap`). One task is a plain
    /// bootstrap of its runs.
    ///
    /// Progress goes to `progress` ([`Silent`](crate::progress::Silent) ignores it),
    /// advancing it by the resamples drawn ([`Bootstrap::reps`] in all, every
    /// [`PROGRESS_EVERY`]; no `set_total`).
    pub fn iqm(
        &self,
        strata: &[Vec<f64>],
        progress: &dyn Progress,
    ) -> Result<Interval, StatsError> {
        check_strata(strata)?;
        let flat: Vec<f64> = strata.iter().flatten().copied().collect();
        let estimate = iqm(&flat)?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut resample = Vec::with_capacity(flat.len());
        let mut samples = Vec::with_capacity(self.reps);
        for r in 0..self.reps {
            resample.clear();
            for stratum in strata {
                for _ in 0..stratum.len() {
                    resample.push(stratum[rng.gen_range(0..stratum.len())]);
                }
            }
            samples.push(iqm(&resample)?);
            self.report(r, progress);
        }
        Ok(self.interval(estimate, samples))
    }

    /// The probability of improvement of X over Y averaged over tasks, with an interval
    /// from resampling the runs of X and of Y on each task independently (`rliable`'s
    /// `StratifiedIndependentBootstrap`).
    ///
    /// Progress goes to `progress` ([`Silent`](crate::progress::Silent) ignores it),
    /// advancing it by the resamples drawn ([`Bootstrap::reps`] in all, every
    /// [`PROGRESS_EVERY`]; no `set_total`).
    pub fn prob_improvement(
        &self,
        x: &[Vec<f64>],
        y: &[Vec<f64>],
        progress: &dyn Progress,
    ) -> Result<Interval, StatsError> {
        check_strata(x)?;
        check_strata(y)?;
        let estimate = prob_improvement_over_tasks(x, y)?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let draw = |rng: &mut ChaCha8Rng, strata: &[Vec<f64>]| -> Vec<Vec<f64>> {
            strata
                .iter()
                .map(|s| (0..s.len()).map(|_| s[rng.gen_range(0..s.len())]).collect())
                .collect()
        };
        let mut samples = Vec::with_capacity(self.reps);
        for r in 0..self.reps {
            let xs = draw(&mut rng, x);
            let ys = draw(&mut rng, y);
            samples.push(prob_improvement_over_tasks(&xs, &ys)?);
            self.report(r, progress);
        }
        Ok(self.interval(estimate, samples))
    }

    /// After resample `r` (0-based): advances `progress` every [`PROGRESS_EVERY`]
    /// resamples and at the last.
    fn report(&self, r: usize, progress: &dyn Progress) {
        let done = r + 1;
        if done.is_multiple_of(PROGRESS_EVERY) {
            progress.advance(PROGRESS_EVERY as u64);
        } else if done == self.reps {
            progress.advance((done % PROGRESS_EVERY) as u64);
        }
    }
}

/// Resamples between two advances of a progress hook (a resample of a few runs takes
/// well under a microsecond).
pub const PROGRESS_EVERY: usize = 256;

fn check_strata(strata: &[Vec<f64>]) -> Result<(), StatsError> {
    if strata.is_empty() {
        return Err(StatsError::Empty);
    }
    for (i, s) in strata.iter().enumerate() {
        if s.is_empty() {
            return Err(StatsError::EmptyStratum(i));
        }
        check(s)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::Silent;

    /// Against `scipy.stats.ttest_ind(x, y, equal_var=False)` (scipy 1.x), values printed
    /// by it: a clear difference and a null one.
    #[test]
    fn welch_matches_scipy() {
        let x = [1.2, 3.4, 2.2, 5.1, 0.7, 2.9];
        let y = [4.1, 6.3, 5.5, 7.9, 5.0, 6.6, 4.4, 8.2];
        let w = welch_t_test(&x, &y).unwrap();
        assert!((w.t - -4.040522582867286).abs() < 1e-12, "{w:?}");
        assert!((w.df - 10.646774661456988).abs() < 1e-10, "{w:?}");
        assert!((w.p - 0.002078495467936313).abs() < 1e-9, "{w:?}");
        let x = [10.0, 10.5, 9.8, 10.2];
        let y = [10.1, 9.9, 10.4, 10.3, 10.0];
        let w = welch_t_test(&x, &y).unwrap();
        assert!((w.t - -0.08534352740117382).abs() < 1e-12, "{w:?}");
        assert!((w.df - 5.182739525190679).abs() < 1e-10, "{w:?}");
        assert!((w.p - 0.9351876142429527).abs() < 1e-9, "{w:?}");
        // Swapping the samples flips t only.
        let v = welch_t_test(&y, &x).unwrap();
        assert_eq!((v.t, v.df, v.p), (-w.t, w.df, w.p));
    }

    #[test]
    fn welch_refuses_what_it_cannot_test_and_handles_no_spread() {
        assert_eq!(
            welch_t_test(&[1.0], &[1.0, 2.0]),
            Err(StatsError::TooFew(1))
        );
        assert_eq!(welch_t_test(&[], &[1.0, 2.0]), Err(StatsError::Empty));
        assert!(matches!(
            welch_t_test(&[1.0, f64::NAN], &[1.0, 2.0]),
            Err(StatsError::NonFinite(_))
        ));
        assert_eq!(welch_t_test(&[2.0, 2.0], &[2.0, 2.0]).unwrap().p, 1.0);
        assert_eq!(welch_t_test(&[2.0, 2.0], &[3.0, 3.0]).unwrap().p, 0.0);
    }

    /// Holm at 0.05 over four p-values: thresholds 0.0125, 0.0167, 0.025, 0.05 in sorted
    /// order; the step-down stops at the first p above its threshold, even where a later
    /// one would pass its own.
    #[test]
    fn holm_steps_down_and_stops() {
        assert_eq!(
            holm_rejections(&[0.04, 0.001, 0.016, 0.03], 0.05),
            [false, true, true, false]
        );
        assert_eq!(
            holm_rejections(&[0.012, 0.013, 0.02, 0.049], 0.05),
            [true, true, true, true]
        );
        assert_eq!(holm_rejections(&[0.02, 0.001], 0.01), [false, true]);
        assert_eq!(holm_rejections(&[], 0.01), Vec::<bool>::new());
    }
    use approx::assert_abs_diff_eq;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn mean_std_and_moving_average_by_hand() {
        assert_eq!(mean(&[1.0, 2.0, 6.0]).unwrap(), 3.0);
        // Deviations -2, -1, 3: (4 + 1 + 9) / 3.
        assert_abs_diff_eq!(std_dev(&[1.0, 2.0, 6.0]).unwrap(), (14.0f64 / 3.0).sqrt());
        assert_eq!(std_dev(&[5.0]).unwrap(), 0.0);
        assert_eq!(
            moving_average(&[1.0, 2.0, 3.0, 4.0], 2).unwrap(),
            vec![1.0, 1.5, 2.5, 3.5]
        );
        assert_eq!(
            moving_average(&[3.0, 0.0, 3.0, 6.0], 3).unwrap(),
            vec![3.0, 1.5, 2.0, 3.0]
        );
        assert_eq!(moving_average(&[1.0, 7.0], 1).unwrap(), vec![1.0, 7.0]);
        assert_eq!(moving_average(&[1.0], 0), Err(StatsError::ZeroWindow));
        assert_eq!(mean(&[]), Err(StatsError::Empty));
        assert!(matches!(mean(&[f64::NAN]), Err(StatsError::NonFinite(_))));
    }

    #[test]
    fn iqm_matches_scipy_trim_mean() {
        // n = 8: drop 2 at each end, mean(3, 4, 5, 6).
        let xs: Vec<f64> = (1..=8).rev().map(f64::from).collect();
        assert_eq!(iqm(&xs).unwrap(), 4.5);
        // n = 5: drop 1 at each end, so the outlier is gone: mean(2, 3, 4).
        assert_eq!(iqm(&[100.0, 1.0, 3.0, 2.0, 4.0]).unwrap(), 3.0);
        // n = 3: nothing dropped.
        assert_eq!(iqm(&[1.0, 2.0, 9.0]).unwrap(), 4.0);
    }

    #[test]
    fn probability_of_improvement_by_hand() {
        let a = [1.0, 2.0, 3.0];
        assert_eq!(prob_improvement(&a, &a).unwrap(), 0.5);
        assert_eq!(prob_improvement(&[2.0, 3.0], &[1.0, 1.0]).unwrap(), 1.0);
        assert_eq!(prob_improvement(&[1.0, 1.0], &[2.0, 3.0]).unwrap(), 0.0);
        // Pairs: (1,2) loses, (3,2) wins twice: 2 of 4.
        assert_eq!(prob_improvement(&[1.0, 3.0], &[2.0, 2.0]).unwrap(), 0.5);
        // (2,1) wins, (2,2) ties, (2,3) loses: 1.5 of 3.
        assert_eq!(prob_improvement(&[2.0], &[1.0, 2.0, 3.0]).unwrap(), 0.5);
        // Over tasks: mean of 1 and 0.
        let x = vec![vec![2.0], vec![0.0]];
        let y = vec![vec![1.0], vec![1.0]];
        assert_eq!(prob_improvement_over_tasks(&x, &y).unwrap(), 0.5);
        assert_eq!(
            prob_improvement_over_tasks(&x, &y[..1]),
            Err(StatsError::StrataMismatch(2, 1))
        );
    }

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let s = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile_sorted(&s, 0.5), 2.5);
        assert_eq!(quantile_sorted(&s, 0.0), 1.0);
        assert_eq!(quantile_sorted(&s, 1.0), 4.0);
        // np.percentile([1,2,3,4], 2.5) = 1 + 0.075.
        assert_abs_diff_eq!(quantile_sorted(&s, 0.025), 1.075, epsilon = 1e-12);
    }

    #[test]
    fn bootstrap_is_reproducible_and_degenerate_samples_give_points() {
        let b = Bootstrap::new(500, 0.95, 7).unwrap();
        let strata = vec![vec![1.0, 5.0, 2.0, 8.0, 3.0]];
        assert_eq!(
            b.iqm(&strata, &Silent).unwrap(),
            b.iqm(&strata, &Silent).unwrap()
        );
        let flat = vec![vec![4.0; 5]];
        let i = b.iqm(&flat, &Silent).unwrap();
        assert_eq!((i.estimate, i.low, i.high), (4.0, 4.0, 4.0));
        let same = b.prob_improvement(&flat, &flat, &Silent).unwrap();
        assert_eq!((same.estimate, same.low, same.high), (0.5, 0.5, 0.5));
        assert_eq!(Bootstrap::new(0, 0.95, 0), Err(StatsError::ZeroReps));
        assert_eq!(Bootstrap::new(10, 1.0, 0), Err(StatsError::Confidence(1.0)));
        assert_eq!(b.iqm(&[vec![]], &Silent), Err(StatsError::EmptyStratum(0)));
    }

    // Every resample is counted once, whether or not the resamples fill the last
    // reporting interval, and the intervals are those without progress.
    #[test]
    fn bootstrap_progress_counts_the_resamples() {
        use crate::progress::testing::Recorder;
        let strata = vec![vec![1.0, 5.0, 2.0, 8.0, 3.0], vec![2.0, 4.0]];
        let other = vec![vec![0.0, 6.0, 2.5], vec![1.0, 3.0, 3.5]];
        for reps in [1, PROGRESS_EVERY, 3 * PROGRESS_EVERY + 7] {
            let b = Bootstrap::new(reps, 0.95, 7).unwrap();
            let rec = Recorder::default();
            rec.set_total(2 * reps as u64);
            let i = b.iqm(&strata, &rec).unwrap();
            let p = b.prob_improvement(&strata, &other, &rec).unwrap();
            assert_eq!(i, b.iqm(&strata, &Silent).unwrap());
            assert_eq!(p, b.prob_improvement(&strata, &other, &Silent).unwrap());
            let counts = rec.counts();
            assert_eq!(counts.len(), 1);
            assert_eq!(counts[0].0, counts[0].1, "{reps} resamples");
            assert_eq!(counts[0].2, 2 * reps.div_ceil(PROGRESS_EVERY));
        }
    }

    // The ends of an interval are the (1 - c) / 2 and (1 + c) / 2 quantiles of the
    // resample statistics: of the statistics 0, 1, ..., 1000 (given unsorted), a 95%
    // interval is [25, 975]. The slip `tail = 1 - c` would give [50, 950], a 90% one.
    #[test]
    fn interval_ends_are_the_two_tail_quantiles() {
        let statistics: Vec<f64> = (0..=1000).rev().map(f64::from).collect();
        for (confidence, low, high) in
            [(0.95, 25.0, 975.0), (0.9, 50.0, 950.0), (0.5, 250.0, 750.0)]
        {
            let b = Bootstrap::new(statistics.len(), confidence, 0).unwrap();
            let i = b.interval(500.0, statistics.clone());
            assert_eq!(i.estimate, 500.0);
            assert_abs_diff_eq!(i.low, low, epsilon = 1e-9);
            assert_abs_diff_eq!(i.high, high, epsilon = 1e-9);
        }
    }

    /// Replications of the coverage experiment, samples per replication, bootstrap
    /// resamples, confidence level and seed of the experiment below.
    const COVERAGE_REPLICATIONS: usize = 2000;
    const COVERAGE_N: usize = 30;
    const COVERAGE_REPS: usize = 400;
    const COVERAGE_CONFIDENCE: f64 = 0.95;
    const COVERAGE_SEED: u64 = 2021;
    /// The accepted coverage. Measured over 10 seeds of 1,000 replications of this design:
    /// 0.926 to 0.949 (mean 0.942; the percentile bootstrap covers a little less than
    /// nominal at n = 30), and 0.874 to 0.906 (mean 0.896) with the slip `tail = 1 - c`,
    /// which makes a 90% interval. At 2,000 replications the binomial standard error is
    /// 0.0053, so the band's ends lie 4.4 of them from each mean: a correct interval fails,
    /// or the slip passes, with probability about 1e-5; a 99% interval (coverage about
    /// 0.98) fails too.
    const COVERAGE_BAND: std::ops::RangeInclusive<f64> = 0.918..=0.965;

    /// The IQM of a symmetric distribution is its centre, so a 95% interval from samples
    /// of N(10, 2^2) should contain 10 in about 95% of replications.
    #[test]
    fn bootstrap_interval_covers_the_true_iqm() {
        let normal = Normal::new(10.0, 2.0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(COVERAGE_SEED);
        let mut covered = 0;
        for r in 0..COVERAGE_REPLICATIONS {
            let sample: Vec<f64> = (0..COVERAGE_N).map(|_| normal.sample(&mut rng)).collect();
            let b = Bootstrap::new(COVERAGE_REPS, COVERAGE_CONFIDENCE, r as u64).unwrap();
            let i = b.iqm(&[sample], &Silent).unwrap();
            assert!(i.low <= i.estimate && i.estimate <= i.high);
            if i.low <= 10.0 && 10.0 <= i.high {
                covered += 1;
            }
        }
        let coverage = covered as f64 / COVERAGE_REPLICATIONS as f64;
        assert!(
            COVERAGE_BAND.contains(&coverage),
            "coverage {coverage} of the 95% interval, outside {COVERAGE_BAND:?}"
        );
    }

    /// Two samples of one distribution: the probability-of-improvement interval should
    /// contain the truth, 0.5; one distribution shifted by four standard deviations
    /// should give an interval near 1, excluding 0.5.
    #[test]
    fn improvement_interval_contains_the_truth() {
        const N: usize = 10;
        const SEED: u64 = 11;
        let normal = Normal::new(0.0, 1.0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(SEED);
        let mut draw =
            |shift: f64| -> Vec<f64> { (0..N).map(|_| normal.sample(&mut rng) + shift).collect() };
        let b = Bootstrap::new(2000, 0.95, SEED).unwrap();
        let x = vec![draw(0.0), draw(0.0)];
        let y = vec![draw(0.0), draw(0.0)];
        let same = b.prob_improvement(&x, &y, &Silent).unwrap();
        assert!(same.low < 0.5 && 0.5 < same.high, "{same:?}");
        let better = vec![draw(4.0), draw(4.0)];
        let far = b.prob_improvement(&better, &y, &Silent).unwrap();
        assert!(far.low > 0.9, "{far:?}");
    }
}
