//! `opac report`: learning curves, Tables 1-3 and few-seed statistics from sweep folders.

use crate::cli::progress::Bar;
use crate::experiments::plan::{parse_tasks, Variant};
use crate::experiments::report::{analysis, scan, write, ReportOptions};
use crate::experiments::stats::Bootstrap;
use crate::progress::Progress;
use clap::Args;
use std::path::PathBuf;

/// Flags of `opac report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Sweep folders (as written by `opac sweep --out`).
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// Where the figures and tables go.
    #[arg(long, value_name = "OUT")]
    pub out: PathBuf,
    /// Smooth each seed's curve by a moving average over W evaluations (1: raw). Tables
    /// always use raw values.
    #[arg(long, default_value_t = 1, value_name = "W")]
    pub smooth: usize,
    /// Bootstrap resamples for the confidence intervals.
    #[arg(long, default_value_t = 2000, value_name = "N")]
    pub bootstrap_reps: usize,
    /// Confidence level of the intervals.
    #[arg(long, default_value_t = 0.95)]
    pub confidence: f64,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 0)]
    pub bootstrap_seed: u64,
    /// Report only these algorithm labels (the folder names below each DIR),
    /// comma-separated, in this order (e.g. the ablations of Table 3 from a larger sweep).
    #[arg(long, value_name = "LIST")]
    pub algos: Option<String>,
    /// Report only these tasks, comma-separated.
    #[arg(long, value_name = "LIST")]
    pub envs: Option<String>,
}

/// Runs `opac report`: reads the sweep folders and writes the report into `--out`.
pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    if args.smooth == 0 {
        anyhow::bail!("--smooth must be at least 1 (1 draws the curves unsmoothed)");
    }
    // Each interval sorts its resamples' statistics, 8 bytes each: refused before
    // allocating (a huge --bootstrap-reps overflowed the vector's capacity).
    crate::resources::check(
        &format!("--bootstrap-reps {}", args.bootstrap_reps),
        crate::resources::mul(args.bootstrap_reps as u64, 8),
    )?;
    let options = ReportOptions {
        smooth: args.smooth,
        bootstrap: Bootstrap::new(args.bootstrap_reps, args.confidence, args.bootstrap_seed)?,
    };
    // Folder names are the labels; a label that parses is compared in its canonical
    // spelling (`sac-2` is `sac`).
    let labels: Option<Vec<String>> = args.algos.as_deref().map(|list| {
        list.split(',')
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .map(|l| Variant::parse(l).map_or_else(|_| l.to_string(), |v| v.label()))
            .collect()
    });
    let tasks = args.envs.as_deref().map(parse_tasks).transpose()?;
    let mut inventory = scan::inventory(&args.dirs)?;
    inventory.retain(labels.as_deref(), tasks.as_deref());
    if inventory.runs.is_empty() && inventory.missing.is_empty() {
        anyhow::bail!(
            "no runs of the algorithms and tasks asked for in {:?}",
            args.dirs
        );
    }
    let bar = Bar::stderr("resamples");
    bar.stage("bootstrap intervals");
    let report = analysis::analyse(inventory, options, &bar)?;
    bar.finish();
    let written = write::write(&report, &args.out)?;
    for gap in analysis::gaps(&report) {
        eprintln!("note: {gap}");
    }
    eprintln!(
        "report: {} runs, {} tasks; wrote {} files to {} (start with {})",
        report.inventory.runs.len(),
        report.tasks.len(),
        written.len(),
        args.out.display(),
        args.out.join(write::REPORT_MD).display()
    );
    Ok(())
}
