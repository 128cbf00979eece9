//! Figure 2 of the paper from the runs' `bias.csv` files (written by
//! `opac train --bias-every`, see [`crate::agents::measure::q_bias`]).
//!
//! Per run and measurement step, the mean over the measured states of the true and of the
//! predicted Q-value; per (task, algorithm), the mean of those across the seeds that
//! measured that step, one across-seed standard deviation shaded. Drawn as the paper
//! draws it: the true value red and dashed with a dot per measurement, the predicted
//! value blue. `bias-<task>-<algorithm>.png/.svg`, and every number in
//! [`BIAS_SUMMARY_CSV`]. Runs without `bias.csv` are skipped; an unreadable one is named
//! in the report and left out.

use super::analysis::{across_seeds, Curve};
use super::scan::Inventory;
use super::table::write_csv;
use super::ReportError;
use crate::plot::{self, Chart, Series};
use crate::run_folder::{self, BiasRow, LogRow, RunFolderError};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Every number of Figure 2: per (task, algorithm, step), the across-seed means and
/// standard deviations of the true and predicted Q-values.
pub const BIAS_SUMMARY_CSV: &str = "bias-summary.csv";

/// The figure's file stem for one task and algorithm label.
pub fn bias_stem(task: &str, label: &str) -> String {
    format!("bias-{task}-{label}")
}

/// One run's measurements: per step `(step, mean true Q, mean predicted Q, states)`, in
/// step order.
pub fn read_run_bias(dir: &Path) -> Result<Vec<(u64, f64, f64, usize)>, String> {
    let rows: Vec<BiasRow> = run_folder::read_log(dir).map_err(|e| match e {
        RunFolderError::Malformed { message, .. } => message,
        other => other.to_string(),
    })?;
    let mut at: BTreeMap<u64, (f64, f64, usize)> = BTreeMap::new();
    for r in rows {
        let e = at.entry(r.step).or_insert((0.0, 0.0, 0));
        *e = (e.0 + r.true_q, e.1 + r.predicted_q, e.2 + 1);
    }
    Ok(at
        .into_iter()
        .map(|(s, (t, p, n))| (s, t / n as f64, p / n as f64, n))
        .collect())
}

/// Across-seed curves of one (task, algorithm).
#[derive(Debug, Clone, PartialEq)]
pub struct BiasCurves {
    /// The true Q-value: the mean discounted return of rollouts of the current policy
    /// from the measured states and actions.
    pub true_q: Curve,
    /// The predicted Q-value: the target rule over the target critics there.
    pub predicted_q: Curve,
}

/// What [`bias_curves`] found.
#[derive(Debug, Clone, Default)]
pub struct BiasFigures {
    /// By (task, algorithm label).
    pub curves: BTreeMap<(String, String), BiasCurves>,
    /// Runs whose `bias.csv` could not be read, with why.
    pub unreadable: Vec<String>,
}

/// The curves of every (task, algorithm) with at least one run that has a `bias.csv`.
pub fn bias_curves(inv: &Inventory) -> Result<BiasFigures, ReportError> {
    // Per (task, label): each seed's true and predicted curves.
    type SeedCurves = Vec<Vec<(u64, f64)>>;
    let mut per: BTreeMap<(String, String), (SeedCurves, SeedCurves)> = BTreeMap::new();
    let mut out = BiasFigures::default();
    for run in &inv.runs {
        let path = run.dir.join(BiasRow::FILE);
        if !path.exists() {
            continue;
        }
        match read_run_bias(&run.dir) {
            Ok(rows) if rows.is_empty() => {}
            Ok(rows) => {
                let e = per
                    .entry((run.task.clone(), run.label.clone()))
                    .or_default();
                e.0.push(rows.iter().map(|r| (r.0, r.1)).collect());
                e.1.push(rows.iter().map(|r| (r.0, r.2)).collect());
            }
            Err(why) => out.unreadable.push(format!("{}: {why}", path.display())),
        }
    }
    for (key, (t, p)) in per {
        out.curves.insert(
            key,
            BiasCurves {
                true_q: across_seeds(&t)?,
                predicted_q: across_seeds(&p)?,
            },
        );
    }
    Ok(out)
}

fn band(c: &Curve) -> (Vec<f64>, Vec<f64>) {
    (
        c.mean.iter().zip(&c.std).map(|(m, s)| m - s).collect(),
        c.mean.iter().zip(&c.std).map(|(m, s)| m + s).collect(),
    )
}

/// Draws Figure 2 per (task, algorithm) into `out` and writes [`BIAS_SUMMARY_CSV`];
/// returns the paths written and the report's Markdown section (empty when no run
/// measured bias).
pub fn write(inv: &Inventory, out: &Path) -> Result<(Vec<PathBuf>, String), ReportError> {
    let figs = bias_curves(inv)?;
    let mut written = Vec::new();
    let mut md = String::new();
    if figs.curves.is_empty() && figs.unreadable.is_empty() {
        return Ok((written, md));
    }
    let _ = writeln!(md, "\n## Q-value bias (as Figure 2 of the paper)\n");
    let _ = writeln!(
        md,
        "Per run and measurement step, the mean over the measured replay states of the true \
         Q-value (mean discounted return of rollouts of the current policy from the stored \
         state and action, red, dashed) and of the predicted one (the target rule over the \
         target critics at that state and action, blue); here the mean across seeds, one \
         across-seed standard deviation shaded. Every number: \
         [{BIAS_SUMMARY_CSV}]({BIAS_SUMMARY_CSV}).\n"
    );
    // Rows in the inventory's algorithm order within each task.
    let mut keys: Vec<&(String, String)> = figs.curves.keys().collect();
    let rank = |label: &str| {
        inv.label_order
            .iter()
            .position(|l| l == label)
            .unwrap_or(usize::MAX)
    };
    keys.sort_by(|a, b| (&a.0, rank(&a.1), &a.1).cmp(&(&b.0, rank(&b.1), &b.1)));
    let path = out.join(BIAS_SUMMARY_CSV);
    let mut rows: Vec<Vec<String>> = Vec::new();
    for key in keys {
        let (task, label) = key;
        let c = &figs.curves[key];
        for i in 0..c.true_q.step.len() {
            rows.push(vec![
                task.clone(),
                label.clone(),
                c.true_q.step[i].to_string(),
                c.true_q.seeds[i].to_string(),
                c.true_q.mean[i].to_string(),
                c.true_q.std[i].to_string(),
                c.predicted_q.mean[i].to_string(),
                c.predicted_q.std[i].to_string(),
            ]);
        }
        let x: Vec<f64> = c.true_q.step.iter().map(|&s| s as f64).collect();
        let n = c.true_q.seeds.iter().max().copied().unwrap_or(0);
        let (plo, phi) = band(&c.predicted_q);
        let (tlo, thi) = band(&c.true_q);
        // Index 0 is the palette's blue, index 1 its red.
        let series = [
            Series::new("predicted Q", x.clone(), c.predicted_q.mean.clone()).with_band(plo, phi),
            Series::new("true Q (Monte-Carlo)", x, c.true_q.mean.clone())
                .with_band(tlo, thi)
                .dashed()
                .with_markers(),
        ];
        let seeds = if n == 1 { "seed" } else { "seeds" };
        let title = format!("{label} on {task}: Q-value bias, mean over {n} {seeds}");
        let chart = Chart {
            title: &title,
            x_label: "environment steps",
            y_label: "average Q-value of the sampled states",
            log_y: false,
        };
        let stem = bias_stem(task, label);
        for ext in ["png", "svg"] {
            let p = out.join(format!("{stem}.{ext}"));
            plot::line_chart(&p, &chart, &series)?;
            written.push(p);
        }
        let _ = writeln!(md, "![{label} on {task}]({stem}.png) ([SVG]({stem}.svg))\n");
    }
    write_csv(
        &path,
        &[
            "task",
            "algorithm",
            "step",
            "seeds",
            "true_q_mean",
            "true_q_std",
            "predicted_q_mean",
            "predicted_q_std",
        ],
        rows,
    )?;
    written.push(path);
    for u in &figs.unreadable {
        let _ = writeln!(md, "- unreadable, left out: {u}");
    }
    Ok((written, md))
}
