//! Every closed form of the paper, checked against its Monte-Carlo estimate: the rows
//! that `opac theory` prints.
//!
//! A row holds the paper's number (its printed formula evaluated at the parameters, or
//! `None` where the paper prints nothing), our closed form, and a Monte-Carlo estimate of
//! the quantity itself. Its [`Verdict`] comes in two steps:
//! 1. the Monte-Carlo estimate must confirm our closed form (agree with it at the per-row
//!    level of [`row_level`], or, for a claim without a closed form, satisfy its
//!    inequality at that level); if not, the row is `check_failed`: our closed form is
//!    wrong or the sample was unlucky, and nothing is said about the paper;
//! 2. then the row `holds` if the paper's number equals our closed form (to
//!    [`PAPER_TOL`]) or the paper gives none, and is `refuted` otherwise.
//!
//! The per-row level controls the family-wise error: the chance that any row of a table
//! fails step 1 by sampling noise alone is at most [`FAMILY_ALPHA`]. A refutation rests on
//! the algebra (paper vs closed form, the closed form confirmed by sampling);
//! `paper_in_mc_interval` says whether the sample alone would also exclude the paper's
//! number, which it cannot when the discrepancy is below the sampling noise.

use super::entropy::{
    log_one_minus_tanh_sq, log_pi_opac_a3, log_pi_policy_at_clipped_noisy_action,
    log_pi_policy_at_noisy_action, log_pi_sac_a4, log_pi_tanh_squashed,
};
use super::errors::{
    error_opac, error_opac_in_practice, error_sac, error_tadd, error_td3, paper_error_opac,
    paper_error_sac, paper_error_tadd, paper_error_td3,
};
use super::fig1::{
    population_violation_probability, sample_violation_probability, violates_sample_bound,
};
use super::order_stats::{eq15, uniform_order_stat_mean, ErrorLaw};
use super::rule_bias::{
    min_bias, min_bias_for_law, mst_bias_for_law, mst_bias_from_order_stats, thm2_mst,
};
use super::{ErrorModel, ParamError, PolicyModel, TaddModel};
use crate::montecarlo::{block_bytes, estimate, estimate_rows, fill_uniform, Estimate};
use crate::progress::Progress;
use crate::targets::{min_unchecked, mst_unchecked, tadd_unchecked};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;
use serde_json::{json, Map, Value};
use std::f64::consts::PI;

/// Family-wise error rate of a table: the chance that any correct closed form is shown
/// as failing its Monte-Carlo check by sampling noise alone (Bonferroni).
pub const FAMILY_ALPHA: f64 = 1e-3;
/// The fewest Monte-Carlo samples per row: fewer cannot estimate a standard error.
pub const MIN_SAMPLES: usize = 100;
/// Tolerance for "the paper's number equals our closed form": `1e-9 max(1, |closed|)`
/// (absolute below 1, relative above).
pub const PAPER_TOL: f64 = 1e-9;
/// Absolute slack for the closed forms' own rounding (quadrature), added to the interval.
pub const CLOSED_FORM_ABS_TOL: f64 = 1e-10;

/// The confidence level of each row's interval in a table of `rows` rows:
/// `1 - FAMILY_ALPHA / rows`.
pub fn row_level(rows: usize) -> f64 {
    1.0 - FAMILY_ALPHA / rows.max(1) as f64
}

/// The parameters of `opac theory`, unchecked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TheoryConfig {
    /// The critics' error half-width: errors are `U[-eps, eps]` (Sec. 6.2).
    pub eps: f64,
    /// The discount.
    pub gamma: f64,
    /// The entropy temperature of OPAC's and SAC's targets (Eq. 11, A.4).
    pub alpha: f64,
    /// The target policy's standard deviation.
    pub sigma: f64,
    /// The target-policy noise standard deviation (Table 4: 0.2).
    pub delta: f64,
    /// The noise clip (Table 4: 0.5).
    pub clip: f64,
    /// TADD's weight of the clipped pair (Table 4: 0.95).
    pub beta: f64,
    /// TADD's third-critic bias (A.5).
    pub lambda: f64,
    /// The policy mean (enters only the tanh-squashed entropy).
    pub mu: f64,
    /// The action bound `s` of a tanh-squashed policy `a = s tanh(u)`.
    pub action_scale: f64,
    /// The largest ensemble of the M-indexed rows (rows run over `M = 2..=m_max`).
    pub m_max: usize,
    /// Monte-Carlo samples per row (at least [`MIN_SAMPLES`]).
    pub samples: usize,
    /// The base seed every row's stream derives from.
    pub seed: u64,
}

impl Default for TheoryConfig {
    /// Figure 1a's `eps = 0.5`, `gamma = 0.99`; Table 4's noise (0.2, clipped at 0.5) and
    /// `beta = 0.95`; M up to 10.
    fn default() -> Self {
        TheoryConfig {
            eps: 0.5,
            gamma: 0.99,
            alpha: 0.2,
            sigma: 0.3,
            delta: 0.2,
            clip: 0.5,
            beta: 0.95,
            lambda: 1.0,
            mu: 0.0,
            action_scale: 1.0,
            m_max: 10,
            samples: 200_000,
            seed: 0,
        }
    }
}

/// [`TheoryConfig`] after validation ([`TheoryConfig::check`], the only way to make one).
#[derive(Debug, Clone, Copy)]
pub struct CheckedConfig {
    model: ErrorModel,
    policy: PolicyModel,
    tadd: TaddModel,
    action_scale: f64,
    m_max: usize,
    samples: usize,
    seed: u64,
}

impl CheckedConfig {
    /// `eps` and `gamma`, with `M = m_max`.
    pub fn model(&self) -> &ErrorModel {
        &self.model
    }

    /// `mu`, `sigma`, `alpha`, `delta` and `clip`.
    pub fn policy(&self) -> &PolicyModel {
        &self.policy
    }

    /// `beta` and `lambda`.
    pub fn tadd(&self) -> &TaddModel {
        &self.tadd
    }

    /// The tanh squashing bound, positive and finite.
    pub fn action_scale(&self) -> f64 {
        self.action_scale
    }

    /// The largest M, at least 2.
    pub fn m_max(&self) -> usize {
        self.m_max
    }

    /// Monte-Carlo samples per row, at least [`MIN_SAMPLES`].
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The base seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

impl TheoryConfig {
    /// Validates every parameter: `m_max >= 2`, the [`ErrorModel`], [`PolicyModel`] and
    /// [`TaddModel`] bounds, a positive `action_scale` (at most
    /// [`MAX_MAGNITUDE`](super::MAX_MAGNITUDE), as every other parameter) and at least
    /// [`MIN_SAMPLES`] samples.
    pub fn check(&self) -> Result<CheckedConfig, ParamError> {
        if self.m_max < 2 {
            return Err(ParamError::TooFewEstimates {
                what: "mst (--m-max)",
                needed: 2,
                got: self.m_max,
            });
        }
        let model = ErrorModel::new(self.m_max, self.eps, self.gamma)?;
        let policy = PolicyModel::new(self.mu, self.sigma, self.alpha, self.delta, self.clip)?;
        let tadd = TaddModel::new(self.beta, self.lambda)?;
        if !(self.action_scale.is_finite() && self.action_scale > 0.0) {
            return Err(ParamError::Scale(self.action_scale));
        }
        if self.action_scale > super::MAX_MAGNITUDE {
            return Err(ParamError::TooLarge {
                what: "the action scale",
                got: self.action_scale,
            });
        }
        if self.samples < MIN_SAMPLES {
            return Err(ParamError::Samples {
                got: self.samples,
                min: MIN_SAMPLES,
            });
        }
        Ok(CheckedConfig {
            model,
            policy,
            tadd,
            action_scale: self.action_scale,
            m_max: self.m_max,
            samples: self.samples,
            seed: self.seed,
        })
    }
}

/// A row's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Sampling confirms our closed form, and the paper's number equals it (or the paper
    /// gives none).
    Holds,
    /// Sampling confirms our closed form, and the paper's number differs from it.
    Refuted,
    /// Sampling does not confirm our closed form (a bug of ours, a numerical failure, or
    /// an unlucky sample): nothing is said about the paper.
    CheckFailed,
}

impl Verdict {
    /// How `opac theory` prints the verdict (refutations and failures in capitals).
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::Refuted => "REFUTED",
            Verdict::CheckFailed => "CHECK FAILED",
        }
    }
}

/// How the Monte-Carlo estimate confirms a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Check {
    /// The estimate agrees with the closed form.
    Agree,
    /// A probability that is exactly zero: every draw must give zero.
    ExactlyZero,
    /// A probability without a closed form that must be positive: the interval excludes 0.
    Positive,
}

/// One checked claim.
#[derive(Debug, Clone, Serialize)]
pub struct ClaimRow {
    /// The claim's short id, e.g. `thm2_mst`.
    pub claim: &'static str,
    /// The parameters of this row (`M`, `eps`, `gamma`, ...), as JSON.
    pub params: Map<String, Value>,
    /// The paper's printed formula evaluated here, or `None` where the paper prints none.
    pub paper: Option<f64>,
    /// Our closed form, or `None` for a claim checked by sampling only.
    pub closed_form: Option<f64>,
    /// The Monte-Carlo estimate of the quantity.
    pub mc_mean: f64,
    /// The estimate's 95% interval (the verdict uses the wider [`row_level`] one).
    pub mc_ci95: [f64; 2],
    /// Monte-Carlo samples drawn.
    pub samples: usize,
    /// `verdict == holds`.
    pub holds: bool,
    /// The row's [`Verdict`].
    pub verdict: Verdict,
    /// Whether the paper's number lies inside the row's interval (at [`row_level`]):
    /// `false` means sampling alone excludes it.
    pub paper_in_mc_interval: Option<bool>,
    /// What the claim says, in a few words.
    pub statement: &'static str,
}

/// A row before the table's size, and so its level, is known.
struct Pending {
    claim: &'static str,
    statement: &'static str,
    params: Value,
    paper: Option<f64>,
    closed: Option<f64>,
    mc: Estimate,
    check: Check,
    /// The claim is an inequality `closed > 0` (an ordering), refuted if it fails.
    closed_must_be_positive: bool,
}

impl Pending {
    fn agree(
        claim: &'static str,
        statement: &'static str,
        params: Value,
        paper: Option<f64>,
        closed: f64,
        mc: Estimate,
    ) -> Self {
        Pending {
            claim,
            statement,
            params,
            paper,
            closed: Some(closed),
            mc,
            check: Check::Agree,
            closed_must_be_positive: false,
        }
    }

    fn positive(mut self) -> Self {
        self.closed_must_be_positive = true;
        self
    }

    fn finish(self, level: f64) -> ClaimRow {
        let mc = self.mc;
        let confirmed = match (self.check, self.closed) {
            _ if !mc.mean.is_finite() => false,
            (Check::Agree, Some(c)) => {
                c.is_finite() && mc.agrees_with(c, level, CLOSED_FORM_ABS_TOL)
            }
            (Check::ExactlyZero, _) => mc.mean == 0.0 && mc.std_err == 0.0,
            (Check::Positive, _) => mc.interval(level).0 > 0.0,
            (Check::Agree, None) => false,
        };
        let paper_matches = match (self.paper, self.closed) {
            (Some(p), Some(c)) => (p - c).abs() <= PAPER_TOL * c.abs().max(1.0),
            _ => true,
        };
        let ordering_holds = !self.closed_must_be_positive || self.closed.is_some_and(|c| c > 0.0);
        let verdict = if !confirmed {
            Verdict::CheckFailed
        } else if paper_matches && ordering_holds {
            Verdict::Holds
        } else {
            Verdict::Refuted
        };
        let Value::Object(params) = self.params else {
            unreachable!("params are built with json!({{...}})")
        };
        ClaimRow {
            claim: self.claim,
            params,
            paper: self.paper,
            closed_form: self.closed,
            mc_mean: mc.mean,
            mc_ci95: [mc.ci95.0, mc.ci95.1],
            samples: mc.samples,
            holds: verdict == Verdict::Holds,
            verdict,
            paper_in_mc_interval: self
                .paper
                .map(|p| mc.agrees_with(p, level, CLOSED_FORM_ABS_TOL)),
            statement: self.statement,
        }
    }
}

/// A reproducible stream for a row, from the base seed and the row's identity (its claim
/// and parameters), so that a row's numbers do not depend on which other rows run.
fn row_seed(base: u64, claim: &str, params: &Value) -> u64 {
    // FNV-1a over the claim and the parameters' JSON.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in claim.bytes().chain(params.to_string().into_bytes()) {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h ^ base.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// `log N(x; mu, sd^2)`, through `ln sd` so that tiny deviations do not underflow.
fn log_normal_density(x: f64, mu: f64, sd: f64) -> f64 {
    let z = (x - mu) / sd;
    -0.5 * (2.0 * PI).ln() - sd.ln() - 0.5 * z * z
}

/// The k-th smallest of a row (1-based), without allocating (M <= 64).
fn kth_smallest(row: &[f64], k: usize) -> f64 {
    let mut buf = [0.0f64; 64];
    let b = &mut buf[..row.len()];
    b.copy_from_slice(row);
    b.sort_unstable_by(|a, b| a.total_cmp(b));
    b[k - 1]
}

/// The context every section draws from.
struct Ctx<'a> {
    cfg: &'a CheckedConfig,
    out: Vec<Pending>,
    progress: &'a dyn Progress,
}

impl Ctx<'_> {
    fn seed(&self, claim: &str, params: &Value) -> u64 {
        row_seed(self.cfg.seed, claim, params)
    }

    /// `E[g(row)]` for rows of `m` iid draws from `law`.
    fn rows_of(
        &self,
        claim: &str,
        params: &Value,
        law: ErrorLaw,
        m: usize,
        g: impl FnMut(&[f64]) -> f64,
    ) -> Estimate {
        let fill = move |rng: &mut ChaCha8Rng, mut r: ndarray::ArrayViewMut1<f64>| match law {
            ErrorLaw::Uniform { eps } => {
                fill_uniform(rng, r.as_slice_mut().expect("contiguous row"), eps)
            }
            _ => r.iter_mut().for_each(|v| *v = law.sample(rng)),
        };
        self.progress.stage(claim);
        let seed = self.seed(claim, params);
        estimate_rows(self.cfg.samples, seed, m, fill, g, self.progress)
    }

    fn draws(
        &self,
        claim: &str,
        params: &Value,
        g: impl FnMut(&mut ChaCha8Rng) -> f64,
    ) -> Estimate {
        self.progress.stage(claim);
        let seed = self.seed(claim, params);
        estimate(self.cfg.samples, seed, g, self.progress)
    }
}

/// Every claim for the given parameters, with verdicts at the per-row level of
/// [`row_level`] for the table's size.
///
/// Progress goes to `progress` ([`Silent`](crate::progress::Silent) ignores it), reporting
/// a total of [`estimate_count`]`(m_max) * samples` draws and advancing it every few
/// thousand.
pub fn all_claims(cfg: &CheckedConfig, progress: &dyn Progress) -> Vec<ClaimRow> {
    let draws = crate::resources::mul(estimate_count(cfg.m_max) as u64, cfg.samples as u64);
    progress.set_total(draws);
    let mut ctx = Ctx {
        cfg,
        out: Vec::new(),
        progress,
    };
    bias_rows(&mut ctx);
    order_stat_rows(&mut ctx);
    other_law_rows(&mut ctx);
    ordering_rows(&mut ctx);
    entropy_rows(&mut ctx);
    error_rows(&mut ctx);
    fig1b_rows(&mut ctx);
    let level = row_level(ctx.out.len());
    ctx.out.into_iter().map(|p| p.finish(level)).collect()
}

/// How many Monte-Carlo estimates [`all_claims`] makes with rows up to `M = m_max`, each
/// of `samples` draws (two entropy estimates serve two rows each): Theorem 2 and min,
/// the two other laws and Figure 1b's two readings, `2 (M - 1)` each pair or reading;
/// Eq. 15, `M (M + 1) / 2 - 1`; the orderings, entropies and errors, 13.
pub fn estimate_count(m_max: usize) -> usize {
    let pairs = m_max.saturating_sub(1);
    let order_stats = m_max.saturating_mul(m_max.saturating_add(1)) / 2;
    pairs
        .saturating_mul(8)
        .saturating_add(order_stats.saturating_sub(1))
        .saturating_add(13)
}

/// Bytes a row takes, its JSON included (a generous round figure: a row is a few short
/// strings and numbers).
const ROW_BYTES: u64 = 4096;

/// The memory [`all_claims`] needs: one Monte-Carlo block of the widest row (the draws
/// stream through it, so this does not grow with `samples`) and the rows themselves.
pub fn memory_needed(cfg: &CheckedConfig) -> u64 {
    let rows = crate::resources::mul(estimate_count(cfg.m_max) as u64 + 2, ROW_BYTES);
    crate::resources::sum([block_bytes(cfg.samples, cfg.m_max), rows])
}

fn uniform(cfg: &CheckedConfig) -> ErrorLaw {
    ErrorLaw::uniform(cfg.model.eps()).expect("eps validated")
}

/// Theorem 2 and the min rule, M = 2..=m_max.
fn bias_rows(ctx: &mut Ctx) {
    let (eps, gamma) = (ctx.cfg.model.eps(), ctx.cfg.model.gamma());
    for m in 2..=ctx.cfg.m_max {
        let model = ctx.cfg.model.with_m(m).expect("validated");
        let p = json!({"M": m, "eps": eps, "gamma": gamma});
        let mc = ctx.rows_of("thm2_mst", &p, uniform(ctx.cfg), m, |r| {
            gamma * mst_unchecked(r)
        });
        let paper = thm2_mst(&model).expect("M >= 2");
        let ours = mst_bias_from_order_stats(&model).expect("M >= 2");
        ctx.out.push(Pending::agree(
            "thm2_mst",
            "E[Z_mst^M] = (2-M)/(M+1) eps gamma (Theorem 2)",
            p.clone(),
            Some(paper),
            ours,
            mc,
        ));
        let mc = ctx.rows_of("min_bias", &p, uniform(ctx.cfg), m, |r| {
            gamma * min_unchecked(r)
        });
        let ours = gamma * uniform_order_stat_mean(1, m, eps).expect("k = 1");
        ctx.out.push(Pending::agree(
            "min_bias",
            "E[Z_min^M] = -(M-1)/(M+1) eps gamma (Sec. 6.2)",
            p,
            Some(min_bias(&model)),
            ours,
            mc,
        ));
    }
}

/// Eq. 15 for every order statistic.
fn order_stat_rows(ctx: &mut Ctx) {
    let eps = ctx.cfg.model.eps();
    for m in 2..=ctx.cfg.m_max {
        for k in 1..=m {
            let p = json!({"M": m, "k": k, "eps": eps, "law": "uniform"});
            let mc = ctx.rows_of("order_stat", &p, uniform(ctx.cfg), m, |r| {
                kth_smallest(r, k)
            });
            let ours = uniform_order_stat_mean(k, m, eps).expect("1 <= k <= M");
            ctx.out.push(Pending::agree(
                "order_stat",
                "E[Y_(k)] = eps (2k-M-1)/(M+1) (Eq. 15)",
                p,
                Some(eq15(k, m, eps)),
                ours,
                mc,
            ));
        }
    }
}

/// The laws beyond the paper, with the standard deviation of `U[-eps, eps]` so that the
/// numbers compare like with like.
fn other_laws(cfg: &CheckedConfig) -> [ErrorLaw; 2] {
    let sd = cfg.model.eps() / 3f64.sqrt();
    [
        ErrorLaw::normal(sd).expect("sd > 0"),
        ErrorLaw::laplace(sd / 2f64.sqrt()).expect("sd > 0"),
    ]
}

/// Beyond the paper: the mst and min biases for normal and Laplace errors.
fn other_law_rows(ctx: &mut Ctx) {
    let gamma = ctx.cfg.model.gamma();
    for law in other_laws(ctx.cfg) {
        for m in 2..=ctx.cfg.m_max {
            let p = json!({"M": m, "gamma": gamma, "law": law.name(), "scale": law.scale(), "std": law.std_dev()});
            let mc = ctx.rows_of("order_stat_mst", &p, law, m, |r| gamma * mst_unchecked(r));
            let ours = mst_bias_for_law(&law, m, gamma).expect("M >= 2");
            ctx.out.push(Pending::agree(
                "order_stat_mst",
                "E[Z_mst^M] for non-uniform errors (beyond the paper)",
                p.clone(),
                None,
                ours,
                mc,
            ));
            let mc = ctx.rows_of("order_stat_min", &p, law, m, |r| gamma * min_unchecked(r));
            let ours = min_bias_for_law(&law, m, gamma).expect("M >= 1");
            ctx.out.push(Pending::agree(
                "order_stat_min",
                "E[Z_min^M] for non-uniform errors (beyond the paper)",
                p,
                None,
                ours,
                mc,
            ));
        }
    }
}

/// Sec. 6.2's conclusion: mst over three critics underestimates less than min over two,
/// `E[Z_mst^3] - E[Z_min^2] > 0`, estimated on coupled draws.
fn ordering_rows(ctx: &mut Ctx) {
    let (eps, gamma) = (ctx.cfg.model.eps(), ctx.cfg.model.gamma());
    let [normal_law, laplace_law] = other_laws(ctx.cfg);
    for law in [uniform(ctx.cfg), normal_law, laplace_law] {
        let p = json!({"gamma": gamma, "law": law.name(), "scale": law.scale()});
        let mc = ctx.rows_of("mst3_vs_min2", &p, law, 3, |r| {
            gamma * (mst_unchecked(r) - min_unchecked(&r[..2]))
        });
        let ours = mst_bias_for_law(&law, 3, gamma).expect("M = 3")
            - min_bias_for_law(&law, 2, gamma).expect("M = 2");
        let paper =
            matches!(law, ErrorLaw::Uniform { .. }).then_some((-0.25 + 1.0 / 3.0) * eps * gamma);
        ctx.out.push(
            Pending::agree(
                "mst3_vs_min2",
                "E[Z_mst^3] - E[Z_min^2] > 0 (Sec. 6.2)",
                p,
                paper,
                ours,
                mc,
            )
            .positive(),
        );
    }
}

/// The entropy terms, per action dimension.
fn entropy_rows(ctx: &mut Ctx) {
    let pol = ctx.cfg.policy;
    let (mu, sigma, delta, clip) = (pol.mu(), pol.sigma(), pol.delta(), pol.clip());
    let smoothed_sd = sigma.hypot(delta);
    let a3 = log_pi_opac_a3(&pol);
    let pe = json!({"mu": mu, "sigma": sigma, "delta": delta});
    // What A.3 computes: the smoothed law's density at a' = mu + kappa sigma + eta.
    let mc = ctx.draws("entropy_opac", &pe, |r| {
        log_normal_density(mu + sigma * normal(r) + delta * normal(r), mu, smoothed_sd)
    });
    ctx.out.push(Pending::agree("entropy_opac", "E_OPAC[log pi] = -1/2 log(2 pi (sigma^2+delta^2)) - 1/2 (A.3, as derived; delta read as std)", pe.clone(), Some(a3), a3, mc));
    // What Algorithm 1 writes: the policy's own density at the noisy action.
    let mc = ctx.draws("entropy_opac_alg1_noise", &pe, |r| {
        log_normal_density(mu + sigma * normal(r) + delta * normal(r), mu, sigma)
    });
    ctx.out.push(Pending::agree(
        "entropy_opac_alg1_noise",
        "A.3's value as E[log pi(a~+eta)], which Algorithm 1 writes",
        pe.clone(),
        Some(a3),
        log_pi_policy_at_noisy_action(&pol),
        mc,
    ));
    let pc = json!({"mu": mu, "sigma": sigma, "delta": delta, "clip": clip});
    let mc = ctx.draws("entropy_opac_alg1_clipped", &pc, |r| {
        log_normal_density(
            mu + sigma * normal(r) + (delta * normal(r)).clamp(-clip, clip),
            mu,
            sigma,
        )
    });
    ctx.out.push(Pending::agree(
        "entropy_opac_alg1_clipped",
        "A.3's value as E[log pi(a~+clip(eta))], Table 4's clipped noise",
        pc,
        Some(a3),
        log_pi_policy_at_clipped_noisy_action(&pol),
        mc,
    ));
    // log pi(a~) without noise: A.3's closing remark for OPAC, and A.4 for SAC.
    let ps = json!({"mu": mu, "sigma": sigma});
    let plain = ctx.draws("entropy_sac", &ps, |r| {
        log_normal_density(mu + sigma * normal(r), mu, sigma)
    });
    ctx.out.push(Pending::agree(
        "entropy_opac_no_noise",
        "Sec. 7 uses A.3's value for OPAC as run, i.e. E[log pi(a~)] without noise",
        pe,
        Some(a3),
        log_pi_sac_a4(&pol),
        plain,
    ));
    ctx.out.push(Pending::agree(
        "entropy_sac",
        "E_SAC[log pi] = -log(sigma sqrt(2 pi)) - 1/2 (A.4, Eq. 17)",
        ps,
        Some(log_pi_sac_a4(&pol)),
        log_pi_sac_a4(&pol),
        plain,
    ));
    // The tanh-squashed policy that bounded actions need (and that SAC as published uses).
    let scale = ctx.cfg.action_scale;
    let pt = json!({"mu": mu, "sigma": sigma, "delta": delta, "action_scale": scale});
    let mc = ctx.draws("entropy_tanh", &pt, |r| {
        let u = mu + sigma * normal(r);
        log_normal_density(u, mu, sigma) - scale.ln() - log_one_minus_tanh_sq(u)
    });
    let squashed = log_pi_tanh_squashed(&pol, scale);
    ctx.out.push(Pending::agree(
        "entropy_opac_tanh",
        "Sec. 7 uses A.3's value; the tanh-squashed policy's E[log pi(a~)] differs",
        pt.clone(),
        Some(a3),
        squashed,
        mc,
    ));
    ctx.out.push(Pending::agree(
        "entropy_sac_tanh",
        "A.4's value vs the tanh-squashed SAC policy's E[log pi(a~)]",
        pt,
        Some(log_pi_sac_a4(&pol)),
        squashed,
        mc,
    ));
}

/// Expected errors (Eq. 13, A.5): critic errors and the policy sample drawn independently.
fn error_rows(ctx: &mut Ctx) {
    let cfg = ctx.cfg;
    let (eps, gamma) = (cfg.model.eps(), cfg.model.gamma());
    let pol = cfg.policy;
    let (mu, sigma, delta, alpha) = (pol.mu(), pol.sigma(), pol.delta(), pol.alpha());
    let m3 = cfg.model.with_m(3).expect("M = 3");
    let m2 = cfg.model.with_m(2).expect("M = 2");
    let pz = json!({"M": 3, "eps": eps, "gamma": gamma, "alpha": alpha, "mu": mu, "sigma": sigma, "delta": delta});
    let mut y = [0.0f64; 3];
    let mc = ctx.draws("error_opac", &pz, |r| {
        fill_uniform(r, &mut y, eps);
        let a = mu + sigma * normal(r) + delta * normal(r);
        gamma * mst_unchecked(&y) - alpha * gamma * log_normal_density(a, mu, sigma.hypot(delta))
    });
    ctx.out.push(Pending::agree(
        "error_opac",
        "E[Z_OPAC] (Eq. 13), with A.3's entropy term",
        pz.clone(),
        Some(paper_error_opac(&m3, &pol)),
        error_opac(&m3, &pol).expect("M = 3"),
        mc,
    ));
    let mc = ctx.draws("error_opac_practice", &pz, |r| {
        fill_uniform(r, &mut y, eps);
        let a = mu + sigma * normal(r);
        gamma * mst_unchecked(&y) - alpha * gamma * log_normal_density(a, mu, sigma)
    });
    ctx.out.push(Pending::agree(
        "error_opac_practice",
        "Eq. 13 as OPAC's error when run with log pi(a~) (A.3's remark)",
        pz,
        Some(paper_error_opac(&m3, &pol)),
        error_opac_in_practice(&m3, &pol).expect("M = 3"),
        mc,
    ));
    let pz2 = json!({"M": 2, "eps": eps, "gamma": gamma, "alpha": alpha, "mu": mu, "sigma": sigma});
    let mut y2 = [0.0f64; 2];
    let mc = ctx.draws("error_sac", &pz2, |r| {
        fill_uniform(r, &mut y2, eps);
        gamma * min_unchecked(&y2)
            - alpha * gamma * log_normal_density(mu + sigma * normal(r), mu, sigma)
    });
    ctx.out.push(Pending::agree(
        "error_sac",
        "E[Z_SAC] = -eps gamma/3 + alpha gamma log(sigma sqrt(2 pi)) + alpha gamma/2 (A.5)",
        pz2,
        Some(paper_error_sac(&m2, &pol)),
        error_sac(&m2, &pol).expect("M = 2"),
        mc,
    ));
    let p = json!({"M": 2, "eps": eps, "gamma": gamma});
    let mc = ctx.rows_of("error_td3", &p, uniform(cfg), 2, |r| {
        gamma * min_unchecked(r)
    });
    ctx.out.push(Pending::agree(
        "error_td3",
        "E[Z_TD3] = -eps gamma/3 (A.5)",
        p,
        Some(paper_error_td3(&m2)),
        error_td3(&m2).expect("M = 2"),
        mc,
    ));
    let (beta, lambda) = (cfg.tadd.beta(), cfg.tadd.lambda());
    let pt = json!({"M": 3, "eps": eps, "gamma": gamma, "beta": beta, "lambda": lambda});
    // The third critic's estimate is biased by lambda; the rule is crate::targets' TADD.
    let mc = ctx.rows_of("error_tadd", &pt, uniform(cfg), 3, |q| {
        gamma * tadd_unchecked(&[q[0], q[1], q[2] + lambda], beta)
    });
    ctx.out.push(Pending::agree(
        "error_tadd",
        "E[Z_TADD] = -eps gamma beta/3 + (1-beta) lambda (A.5)",
        pt,
        Some(paper_error_tadd(&m2, &cfg.tadd)),
        error_tadd(&m2, &cfg.tadd).expect("M = 2"),
        mc,
    ));
}

/// Figure 1b in both readings of `mu - sigma`.
fn fig1b_rows(ctx: &mut Ctx) {
    let eps = ctx.cfg.model.eps();
    let law = uniform(ctx.cfg);
    for m in 2..=ctx.cfg.m_max {
        let p = json!({"M": m, "eps": eps, "reading": "sample"});
        let mc = ctx.rows_of("fig1b_violation", &p, law, m, |r| {
            f64::from(u8::from(violates_sample_bound(r)))
        });
        let exact = sample_violation_probability(m);
        ctx.out.push(Pending {
            claim: "fig1b_violation",
            statement: "P[mst < mean - std of the M values] = 0 exactly when M <= 4 (Fig. 1b, per-sample reading)",
            params: p,
            paper: exact,
            closed: exact,
            mc,
            check: if exact.is_some() { Check::ExactlyZero } else { Check::Positive },
            closed_must_be_positive: false,
        });
    }
    let bound = -law.std_dev();
    for m in 2..=ctx.cfg.m_max {
        let p = json!({"M": m, "eps": eps, "reading": "population"});
        let mc = ctx.rows_of("fig1b_population", &p, law, m, |r| {
            f64::from(u8::from(mst_unchecked(r) < bound))
        });
        let ours = population_violation_probability(&law, m).expect("M >= 2");
        // The paper's "bounded below only when M <= 4", read with the law's mu and sigma.
        let paper = (m <= 4).then_some(0.0);
        ctx.out.push(Pending::agree(
            "fig1b_population",
            "P[mst < mu - sigma], mu and sigma of U[-eps, eps] (Fig. 1b, population reading)",
            p,
            paper,
            ours,
            mc,
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::testing::{Call, Recorder};

    fn config(m_max: usize, samples: usize) -> CheckedConfig {
        TheoryConfig {
            m_max,
            samples,
            ..TheoryConfig::default()
        }
        .check()
        .unwrap()
    }

    // The total announced is the draws made, so the bar ends at its length; a claim
    // added without updating `estimate_count` fails here.
    #[test]
    fn progress_total_is_the_draws_made() {
        for m_max in [2, 3, 10] {
            let cfg = config(m_max, 150);
            let rec = Recorder::default();
            let rows = all_claims(&cfg, &rec);
            let total = (estimate_count(m_max) * 150) as u64;
            let counts = rec.counts();
            assert_eq!(counts.len(), 1, "M = {m_max}");
            assert_eq!((counts[0].0, counts[0].1), (total, total), "M = {m_max}");
            assert_eq!(counts[0].2, estimate_count(m_max), "one advance a block");
            assert_eq!(rows.len(), estimate_count(m_max) + 2);
            let stages = rec
                .calls()
                .iter()
                .filter(|c| matches!(c, Call::Stage(_)))
                .count();
            assert_eq!(stages, estimate_count(m_max));
            let plain: Vec<f64> = all_claims(&cfg, &crate::progress::Silent)
                .iter()
                .map(|r| r.mc_mean)
                .collect();
            let hooked: Vec<f64> = rows.iter().map(|r| r.mc_mean).collect();
            assert_eq!(plain, hooked);
        }
        assert_eq!(estimate_count(10), 139);
    }

    // The draws stream through one block: more samples need no more memory.
    #[test]
    fn memory_does_not_grow_with_samples() {
        let small = memory_needed(&config(50, 200_000));
        let huge = memory_needed(&config(50, usize::MAX));
        assert_eq!(small, huge);
        assert!(huge < 16 << 20, "{huge} bytes");
        assert!(memory_needed(&config(2, 100)) < small);
    }
}
