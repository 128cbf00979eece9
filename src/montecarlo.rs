//! Seeded, reproducible Monte-Carlo estimators of expectations and probabilities.
//!
//! An estimator draws `samples` independent values of a statistic and reports their
//! mean with its standard error `s / sqrt(n)` and a normal-approximation confidence
//! interval `mean +- z s / sqrt(n)`. Draws are made in blocks into an ndarray buffer of
//! `[rows, M]` values, the statistic is evaluated row by row, and the sums are kept in
//! compensated (Kahan-Babuska) form so that a million samples lose no precision.
//! Memory is one block ([`block_bytes`]), however many samples are drawn; the draws
//! are reported to a [`Progress`] hook.
//!
//! The same `seed` gives the same numbers on every machine: the generator is ChaCha8
//! (`rand_chacha`), whose stream is specified, and the block size is fixed.

use crate::progress::Progress;
use ndarray::{Array2, ArrayViewMut1};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, Normal};

/// Rows drawn per block: large enough to amortise the loop, small enough for cache.
pub const BLOCK_ROWS: usize = 8192;

/// The two-sided normal quantile `z` with `P(|Z| <= z) = level`.
pub fn z_for_level(level: f64) -> f64 {
    assert!(
        level > 0.0 && level < 1.0,
        "a confidence level lies in (0, 1)"
    );
    Normal::new(0.0, 1.0)
        .expect("standard normal")
        .inverse_cdf(0.5 + level / 2.0)
}

/// A Monte-Carlo estimate of a mean.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// The sample mean of the statistic.
    pub mean: f64,
    /// Standard error of the mean, `s / sqrt(n)` with the unbiased sample deviation `s`.
    pub std_err: f64,
    /// The 95% interval `mean +- 1.96 std_err`.
    pub ci95: (f64, f64),
    /// The number of draws `n`.
    pub samples: usize,
}

impl Estimate {
    fn from_sums(n: usize, sum: f64, sum_sq_dev: f64) -> Estimate {
        let mean = sum / n as f64;
        let var = if n > 1 {
            (sum_sq_dev / (n as f64 - 1.0)).max(0.0)
        } else {
            0.0
        };
        let std_err = (var / n as f64).sqrt();
        let z = z_for_level(0.95);
        Estimate {
            mean,
            std_err,
            ci95: (mean - z * std_err, mean + z * std_err),
            samples: n,
        }
    }

    /// The interval `mean +- z(level) std_err` at another confidence level.
    pub fn interval(&self, level: f64) -> (f64, f64) {
        let z = z_for_level(level);
        (self.mean - z * self.std_err, self.mean + z * self.std_err)
    }

    /// Whether `value` lies within `mean +- z(level) std_err`, widened by `abs_tol` for
    /// the closed form's own rounding (numerical integration, float sums).
    pub fn agrees_with(&self, value: f64, level: f64, abs_tol: f64) -> bool {
        let (lo, hi) = self.interval(level);
        value >= lo - abs_tol && value <= hi + abs_tol
    }
}

/// Compensated running sums of `x` and of `(x - shift)^2`, where `shift` is the first
/// value seen (shifting keeps the variance sum well conditioned).
#[derive(Debug, Clone, Copy, Default)]
struct Accumulator {
    n: usize,
    shift: f64,
    sum: f64,
    comp: f64,
    sum_d: f64,
    sum_d2: f64,
}

impl Accumulator {
    #[inline]
    fn push(&mut self, x: f64) {
        if self.n == 0 {
            self.shift = x;
        }
        self.n += 1;
        // Neumaier's compensated sum.
        let t = self.sum + x;
        if self.sum.abs() >= x.abs() {
            self.comp += (self.sum - t) + x;
        } else {
            self.comp += (x - t) + self.sum;
        }
        self.sum = t;
        let d = x - self.shift;
        self.sum_d += d;
        self.sum_d2 += d * d;
    }

    fn finish(&self) -> Estimate {
        let n = self.n as f64;
        let sum = self.sum + self.comp;
        // sum of squared deviations from the mean, from shifted sums.
        let ss = self.sum_d2 - self.sum_d * self.sum_d / n;
        Estimate::from_sums(self.n, sum, ss)
    }
}

/// Estimates `E[g(X_1, ..., X_M)]` where each row `X` of `m` values is filled by
/// `fill_row` (which draws from the generator) and `g` maps a row to one number.
///
/// `samples` rows are drawn, in blocks of [`BLOCK_ROWS`], from `ChaCha8Rng::seed_from_u64(seed)`.
///
/// Progress goes to `progress` ([`Silent`](crate::progress::Silent) ignores it), advancing
/// it by the rows of each block as it is done (it does not call `set_total`: the caller
/// knows the whole computation's size). Memory is one block, `min(samples, BLOCK_ROWS) x m`
/// values, whatever `samples` is.
pub fn estimate_rows<Fill, G>(
    samples: usize,
    seed: u64,
    m: usize,
    mut fill_row: Fill,
    mut g: G,
    progress: &dyn Progress,
) -> Estimate
where
    Fill: FnMut(&mut ChaCha8Rng, ArrayViewMut1<f64>),
    G: FnMut(&[f64]) -> f64,
{
    assert!(
        samples > 0 && m > 0,
        "estimate_rows needs samples > 0 and m > 0"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut acc = Accumulator::default();
    let mut buf = Array2::<f64>::zeros((BLOCK_ROWS.min(samples), m));
    let mut left = samples;
    while left > 0 {
        let rows = left.min(BLOCK_ROWS);
        for r in 0..rows {
            fill_row(&mut rng, buf.row_mut(r));
        }
        let flat = buf.as_slice().expect("standard layout");
        for row in flat.chunks_exact(m).take(rows) {
            acc.push(g(row));
        }
        left -= rows;
        progress.advance(rows as u64);
    }
    acc.finish()
}

/// The bytes [`estimate_rows`] allocates: one block of `min(samples, BLOCK_ROWS)` rows
/// of `m` values (saturating).
pub fn block_bytes(samples: usize, m: usize) -> u64 {
    let rows = BLOCK_ROWS.min(samples) as u64;
    crate::resources::mul(crate::resources::mul(rows, m as u64), 8)
}

/// Estimates `E[g(X)]` for a statistic of one draw from the generator (for quantities
/// that are not a function of a fixed-width row, such as a policy sample and its noise).
///
/// Progress goes to `progress` ([`Silent`](crate::progress::Silent) ignores it), advancing
/// it every [`BLOCK_ROWS`] draws (without `set_total`, as [`estimate_rows`]).
/// It allocates nothing.
pub fn estimate<G>(samples: usize, seed: u64, mut g: G, progress: &dyn Progress) -> Estimate
where
    G: FnMut(&mut ChaCha8Rng) -> f64,
{
    assert!(samples > 0, "estimate needs samples > 0");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut acc = Accumulator::default();
    let mut left = samples;
    while left > 0 {
        let n = left.min(BLOCK_ROWS);
        for _ in 0..n {
            acc.push(g(&mut rng));
        }
        left -= n;
        progress.advance(n as u64);
    }
    acc.finish()
}

/// Fills a buffer with iid `U[-eps, eps]` values, the paper's error model (Sec. 6.2).
pub fn fill_uniform(rng: &mut impl Rng, out: &mut [f64], eps: f64) {
    for v in out.iter_mut() {
        // gen::<f64>() is uniform on [0, 1).
        *v = eps * (2.0 * rng.gen::<f64>() - 1.0);
    }
}

/// Applies `rule` to every row of a row-major `[n, m]` buffer and returns the mean of
/// the results: the vectorised kernel that the criterion bench times.
pub fn mean_over_rows(values: &[f64], m: usize, rule: impl Fn(&[f64]) -> f64) -> f64 {
    let rows = values.len() / m;
    let sum: f64 = values.chunks_exact(m).map(rule).sum();
    sum / rows as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::Silent;

    // Seeded: the same seed gives the same estimate, another seed another one.
    #[test]
    fn reproducible() {
        let f = |rng: &mut ChaCha8Rng, mut row: ArrayViewMut1<f64>| {
            fill_uniform(rng, row.as_slice_mut().unwrap(), 1.0)
        };
        let a = estimate_rows(10_000, 7, 3, f, |r| r[0], &Silent);
        let b = estimate_rows(10_000, 7, 3, f, |r| r[0], &Silent);
        let c = estimate_rows(10_000, 8, 3, f, |r| r[0], &Silent);
        assert_eq!(a, b);
        assert_ne!(a.mean, c.mean);
    }

    // A known law: the mean of U[0,1) draws has variance 1/(12 n).
    #[test]
    fn standard_error_matches_theory() {
        const N: usize = 100_000;
        let e = estimate(N, 1, |rng| rng.gen::<f64>(), &Silent);
        let se = (1.0 / 12.0 / N as f64).sqrt();
        assert!(
            (e.std_err / se - 1.0).abs() < 0.01,
            "{} vs {}",
            e.std_err,
            se
        );
        assert!(e.ci95.0 < e.mean && e.mean < e.ci95.1);
        assert!((z_for_level(0.95) - 1.959964).abs() < 1e-6);
    }

    // The advances sum to the draws, in steps of at most a block, and the numbers are
    // those of the functions without progress.
    #[test]
    fn progress_advances_by_the_draws() {
        use crate::progress::testing::Recorder;
        let n = 2 * BLOCK_ROWS + 5;
        let rec = Recorder::default();
        rec.set_total(2 * n as u64);
        let f = |rng: &mut ChaCha8Rng, mut row: ArrayViewMut1<f64>| {
            fill_uniform(rng, row.as_slice_mut().unwrap(), 1.0)
        };
        let a = estimate_rows(n, 7, 3, f, |r| r[0], &rec);
        let b = estimate(n, 7, |rng| rng.gen::<f64>(), &rec);
        assert_eq!(a, estimate_rows(n, 7, 3, f, |r| r[0], &Silent));
        assert_eq!(b, estimate(n, 7, |rng| rng.gen::<f64>(), &Silent));
        assert_eq!(rec.counts(), vec![(2 * n as u64, 2 * n as u64, 6)]);
        assert_eq!(block_bytes(n, 3), (BLOCK_ROWS * 3 * 8) as u64);
        assert_eq!(block_bytes(10, 3), 240);
    }

    // A constant statistic has zero standard error and an interval of width zero.
    #[test]
    fn constant_statistic() {
        let e = estimate(1000, 3, |_| 2.5, &Silent);
        assert_eq!(e.mean, 2.5);
        assert_eq!(e.std_err, 0.0);
        assert!(e.agrees_with(2.5, 0.99, 0.0));
        assert!(!e.agrees_with(2.5001, 0.99, 0.0));
    }
}
