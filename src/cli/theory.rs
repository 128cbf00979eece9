//! `opac theory`: the paper's closed forms against Monte-Carlo, as a table or JSON, and
//! Figures 1a/1b as PNG.

use crate::cli::progress::Bar;
use crate::plot::{line_chart, Chart, Series};
use crate::theory::claims::{
    all_claims, memory_needed, row_level, CheckedConfig, ClaimRow, TheoryConfig, Verdict,
    FAMILY_ALPHA,
};
use crate::theory::fig1::{fig1a_series, population_violation_probability};
use crate::theory::order_stats::ErrorLaw;
use anyhow::Context;
use clap::Args;
use std::path::{Path, PathBuf};

/// Flags of `opac theory`.
#[derive(Debug, Args)]
pub struct TheoryArgs {
    /// Half-width of the critics' error interval U[-eps, eps] (Sec. 6.2).
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    pub eps: f64,
    /// Discount factor, in [0, 1).
    #[arg(long, default_value_t = 0.99, allow_negative_numbers = true)]
    pub gamma: f64,
    /// Entropy temperature alpha (>= 0).
    #[arg(long, default_value_t = 0.2, allow_negative_numbers = true)]
    pub alpha: f64,
    /// Standard deviation of the Gaussian target policy (> 0).
    #[arg(long, default_value_t = 0.3, allow_negative_numbers = true)]
    pub sigma: f64,
    /// Standard deviation of the target-policy smoothing noise (Table 4: 0.2).
    #[arg(long, default_value_t = 0.2, allow_negative_numbers = true)]
    pub delta: f64,
    /// Clip of the smoothing noise (Table 4: 0.5).
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    pub clip: f64,
    /// Mean of the Gaussian target policy (enters the tanh-squashed entropy only).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub mu: f64,
    /// Action bound s of the tanh-squashed policy a = s tanh(u).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub action_scale: f64,
    /// TADD's weight on the clipped pair, in [0, 1].
    #[arg(long, default_value_t = 0.95, allow_negative_numbers = true)]
    pub beta: f64,
    /// The bias of TADD's third critic.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub lambda: f64,
    /// Largest ensemble size M (>= 2).
    #[arg(long, default_value_t = 10)]
    pub m_max: usize,
    /// Monte-Carlo samples per claim.
    #[arg(long, default_value_t = 200_000)]
    pub samples: usize,
    /// Base seed of the Monte-Carlo streams.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write Figure 1a and Figure 1b (PNG) into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON array of claims instead of the table.
    #[arg(long)]
    pub json: bool,
}

impl TheoryArgs {
    fn config(&self) -> TheoryConfig {
        TheoryConfig {
            eps: self.eps,
            gamma: self.gamma,
            alpha: self.alpha,
            sigma: self.sigma,
            delta: self.delta,
            clip: self.clip,
            beta: self.beta,
            lambda: self.lambda,
            mu: self.mu,
            action_scale: self.action_scale,
            m_max: self.m_max,
            samples: self.samples,
            seed: self.seed,
        }
    }
}

/// Runs `opac theory`: checks every claim by Monte Carlo and prints the table or JSON
/// (and Figure 1 with `--out`).
pub fn run(args: TheoryArgs) -> anyhow::Result<()> {
    let cfg = args.config().check().context("invalid theory parameters")?;
    // The draws stream through one block, so this is about the block and the rows, not
    // --samples; checked all the same, before anything is allocated.
    crate::resources::check(
        &format!(
            "the Monte-Carlo block and the table (--m-max {})",
            cfg.m_max()
        ),
        memory_needed(&cfg),
    )?;
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let bar = Bar::stderr("samples");
    let rows = all_claims(&cfg, &bar);
    bar.finish();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print_table(&rows);
    }
    if let Some(dir) = &args.out {
        write_figures(&cfg, &rows, dir)?;
        if !args.json {
            println!(
                "\nwrote {} and {}",
                dir.join("fig1a.png").display(),
                dir.join("fig1b.png").display()
            );
        }
    }
    Ok(())
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.6}"))
}

fn fmt_params(row: &ClaimRow) -> String {
    row.params
        .iter()
        .map(|(k, v)| match v {
            serde_json::Value::String(s) => format!("{k}={s}"),
            v => format!("{k}={v}"),
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn print_table(rows: &[ClaimRow]) {
    println!(
        "{:<26} {:<58} {:>11} {:>11} {:>11} {:>25} {:>9} verdict",
        "claim", "params", "paper", "closed form", "MC mean", "MC 95% CI", "MC excl."
    );
    for r in rows {
        let excludes = match r.paper_in_mc_interval {
            Some(inside) => {
                if inside {
                    "no"
                } else {
                    "yes"
                }
            }
            None => "-",
        };
        println!(
            "{:<26} {:<58} {:>11} {:>11} {:>11.6} {:>25} {:>9} {}",
            r.claim,
            fmt_params(r),
            fmt_opt(r.paper),
            fmt_opt(r.closed_form),
            r.mc_mean,
            format!("[{:.6}, {:.6}]", r.mc_ci95[0], r.mc_ci95[1]),
            excludes,
            r.verdict.label()
        );
    }
    let count = |v: Verdict| rows.iter().filter(|r| r.verdict == v).count();
    println!(
        "\n{} claims: {} hold, {} refuted, {} check failed ({} samples each).\n\
         A row holds when the Monte-Carlo estimate confirms our closed form at the {:.4}% level \
         (family-wise error {} over the table) and the paper's number equals it; REFUTED when the \
         estimate confirms our closed form and the paper's number differs (\"MC excl.\": whether the \
         sample alone also excludes the paper's number); CHECK FAILED when the estimate does not \
         confirm our closed form.",
        rows.len(),
        count(Verdict::Holds),
        count(Verdict::Refuted),
        count(Verdict::CheckFailed),
        rows.first().map_or(0, |r| r.samples),
        row_level(rows.len()) * 100.0,
        FAMILY_ALPHA,
    );
    for r in rows.iter().filter(|r| r.verdict != Verdict::Holds) {
        println!(
            "  {}: {} ({}): {}; see theory/errata.md",
            r.verdict.label(),
            r.claim,
            fmt_params(r),
            r.statement
        );
    }
}

/// The Monte-Carlo means of the rows of `claim`, by M.
fn mc_by_m(rows: &[ClaimRow], claim: &str) -> Vec<f64> {
    rows.iter()
        .filter(|r| r.claim == claim)
        .map(|r| r.mc_mean)
        .collect()
}

fn write_figures(cfg: &CheckedConfig, rows: &[ClaimRow], dir: &Path) -> anyhow::Result<()> {
    let (eps, gamma) = (cfg.model().eps(), cfg.model().gamma());
    let series = fig1a_series(cfg.model(), cfg.m_max())?;
    let ms: Vec<f64> = series.iter().map(|p| p.m as f64).collect();
    let mst3 = series.iter().find(|p| p.m == 3).map_or(f64::NAN, |p| p.mst);
    let min2 = series[0].min;
    let flat = |v: f64| vec![v; ms.len()];
    let fig1a = [
        Series::new(
            "E[Z_min^M] (closed form)",
            ms.clone(),
            series.iter().map(|p| p.min).collect(),
        ),
        Series::new(
            "E[Z_mst^M] (closed form)",
            ms.clone(),
            series.iter().map(|p| p.mst).collect(),
        ),
        Series::new("min, Monte-Carlo", ms.clone(), mc_by_m(rows, "min_bias")).points_only(),
        Series::new("mst, Monte-Carlo", ms.clone(), mc_by_m(rows, "thm2_mst")).points_only(),
        Series::new("min(Q1, Q2)", ms.clone(), flat(min2)).dashed(),
        Series::new("mst(Q1, Q2, Q3)", ms.clone(), flat(mst3)).dashed(),
    ];
    let title = format!("Figure 1a: expected target error, eps = {eps}, gamma = {gamma}");
    let chart = Chart {
        title: &title,
        x_label: "number of critics M",
        y_label: "expected error E[Z]",
        log_y: false,
    };
    line_chart(&dir.join("fig1a.png"), &chart, &fig1a)?;

    let uniform = ErrorLaw::uniform(eps)?;
    let population: Vec<f64> = series
        .iter()
        .map(|p| population_violation_probability(&uniform, p.m))
        .collect::<Result<_, _>>()?;
    let fig1b = [
        Series::new(
            "mu, sigma of the M values (Monte-Carlo)",
            ms.clone(),
            mc_by_m(rows, "fig1b_violation"),
        )
        .with_markers(),
        Series::new(
            "mu, sigma of U[-eps, eps] (closed form)",
            ms.clone(),
            population,
        )
        .with_markers(),
    ];
    let chart = Chart {
        title: "Figure 1b: P[mst(Q_1..Q_M) < mu - sigma], Q_i iid uniform",
        x_label: "number of critics M",
        y_label: "probability",
        log_y: false,
    };
    line_chart(&dir.join("fig1b.png"), &chart, &fig1b)?;
    Ok(())
}
