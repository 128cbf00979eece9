//! The report's numbers: across-seed curves, Tables 1-3's maximum returns, the final
//! returns' IQM and probabilities of improvement, and the runs left out.

use super::scan::{Inventory, Progress, Run};
use super::{ReportError, ReportOptions};
use crate::experiments::stats::{self, Interval, StatsError};
use std::collections::{BTreeMap, BTreeSet};

/// An across-seed curve: at each evaluation step, the mean and standard deviation of the
/// seeds that reached it, and how many did.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// The evaluation steps, increasing.
    pub step: Vec<u64>,
    /// The across-seed mean at each step.
    pub mean: Vec<f64>,
    /// The across-seed population standard deviation at each step ([`stats::std_dev`]).
    pub std: Vec<f64>,
    /// The number of seeds that reached each step.
    pub seeds: Vec<usize>,
}

/// Aggregates per-seed curves (each `(step, value)` with increasing steps).
pub fn across_seeds(curves: &[Vec<(u64, f64)>]) -> Result<Curve, StatsError> {
    let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for curve in curves {
        for &(step, v) in curve {
            at.entry(step).or_default().push(v);
        }
    }
    let mut out = Curve {
        step: Vec::new(),
        mean: Vec::new(),
        std: Vec::new(),
        seeds: Vec::new(),
    };
    for (step, values) in at {
        out.step.push(step);
        out.mean.push(stats::mean(&values)?);
        out.std.push(stats::std_dev(&values)?);
        out.seeds.push(values.len());
    }
    Ok(out)
}

/// One cell of Tables 1-3.
#[derive(Debug, Clone, PartialEq)]
pub struct MaxReturn {
    /// The algorithm label (the row).
    pub label: String,
    /// The task (the column).
    pub task: String,
    /// The number of finished seeds behind the cell.
    pub seeds: usize,
    /// The maximising evaluation step `t*`.
    pub step: u64,
    /// `max_t mean_s R_s(t)`.
    pub mean: f64,
    /// The across-seed standard deviation at `t*`.
    pub std: f64,
}

/// The maximum over evaluation steps reached by every seed of the across-seed mean, with
/// the standard deviation there; `None` if the seeds share no step. Ties go to the
/// earliest step.
pub fn max_return(curves: &[Vec<(u64, f64)>]) -> Result<Option<(u64, f64, f64)>, StatsError> {
    let all = across_seeds(curves)?;
    let mut best: Option<(u64, f64, f64)> = None;
    for i in 0..all.step.len() {
        if all.seeds[i] != curves.len() {
            continue;
        }
        if best.is_none_or(|(_, m, _)| all.mean[i] > m) {
            best = Some((all.step[i], all.mean[i], all.std[i]));
        }
    }
    Ok(best)
}

/// The IQM of an algorithm's final returns on a task.
#[derive(Debug, Clone, PartialEq)]
pub struct FinalIqm {
    /// The algorithm label.
    pub label: String,
    /// The task.
    pub task: String,
    /// The number of finished runs behind it.
    pub seeds: usize,
    /// The IQM of the final returns with its bootstrap interval
    /// ([`Bootstrap::iqm`](stats::Bootstrap::iqm)).
    pub iqm: Interval,
}

/// The probability that X improves on Y; `task` is `None` for the average over `tasks`.
#[derive(Debug, Clone, PartialEq)]
pub struct Improvement {
    /// The label of X.
    pub x: String,
    /// The label of Y.
    pub y: String,
    /// The one task compared, or `None` for the average over `tasks`.
    pub task: Option<String>,
    /// The tasks `p` is over: the one task, or every task both have finished runs on.
    pub tasks: Vec<String>,
    /// `P(X > Y)` with its stratified-bootstrap interval
    /// ([`Bootstrap::prob_improvement`](stats::Bootstrap::prob_improvement)).
    pub p: Interval,
}

/// What `opac report` computed; also written to files by [`write`].
#[derive(Debug, Clone)]
pub struct Report {
    /// The runs found, and those missing.
    pub inventory: Inventory,
    /// The tasks of the runs found, sorted.
    pub tasks: Vec<String>,
    /// The learning curves, by (task, algorithm label).
    pub curves: BTreeMap<(String, String), Curve>,
    /// The cells of Tables 1-3.
    pub max_returns: Vec<MaxReturn>,
    /// The final returns' IQM per algorithm and task.
    pub final_iqm: Vec<FinalIqm>,
    /// The probabilities of improvement per pair of algorithms, per task and averaged.
    pub improvements: Vec<Improvement>,
    /// The options the report was made with.
    pub options: ReportOptions,
}

fn eval_curve(run: &Run, smooth: usize) -> Result<Vec<(u64, f64)>, StatsError> {
    let values: Vec<f64> = run.eval.iter().map(|r| r.mean).collect();
    let values = stats::moving_average(&values, smooth)?;
    Ok(run.eval.iter().map(|r| r.step).zip(values).collect())
}

/// Computes the curves, tables and statistics of the runs found.
///
/// Progress goes to `progress` ([`Silent`](crate::progress::Silent) ignores it), reporting
/// the bootstrap resamples, the work that grows with `--bootstrap-reps`: a total of
/// [`Bootstrap::reps`](stats::Bootstrap::reps) for every final-return IQM and every
/// probability of improvement.
pub fn analyse(
    inventory: Inventory,
    options: ReportOptions,
    progress: &dyn crate::progress::Progress,
) -> Result<Report, ReportError> {
    let tasks: Vec<String> = inventory
        .runs
        .iter()
        .map(|r| r.task.clone())
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let labels = inventory.label_order.clone();
    let group = |label: &str, task: &str| -> Vec<&Run> {
        let mut runs: Vec<&Run> = inventory
            .runs
            .iter()
            .filter(|r| r.label == label && r.task == task)
            .collect();
        runs.sort_by_key(|r| r.seed);
        runs
    };
    let mut curves = BTreeMap::new();
    let mut max_returns = Vec::new();
    let mut finals: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    let mut final_iqm = Vec::new();
    let mut final_order = Vec::new();
    for task in &tasks {
        for label in &labels {
            let runs = group(label, task);
            let drawn: Vec<Vec<(u64, f64)>> = runs
                .iter()
                .filter(|r| !r.eval.is_empty())
                .map(|r| eval_curve(r, options.smooth))
                .collect::<Result<_, _>>()?;
            if !drawn.is_empty() {
                curves.insert((task.clone(), label.clone()), across_seeds(&drawn)?);
            }
            let finished: Vec<&&Run> = runs.iter().filter(|r| r.finished_with_evals()).collect();
            if finished.is_empty() {
                continue;
            }
            let raw: Vec<Vec<(u64, f64)>> = finished
                .iter()
                .map(|r| eval_curve(r, 1))
                .collect::<Result<_, _>>()?;
            if let Some((step, mean, std)) = max_return(&raw)? {
                max_returns.push(MaxReturn {
                    label: label.clone(),
                    task: task.clone(),
                    seeds: finished.len(),
                    step,
                    mean,
                    std,
                });
            }
            let last: Vec<f64> = finished
                .iter()
                .map(|r| r.eval.last().expect("has evaluations").mean)
                .collect();
            final_order.push((label.clone(), task.clone()));
            finals.insert((label.clone(), task.clone()), last);
        }
    }
    // One order per pair, the earlier label first: P(Y > X) = 1 - P(X > Y); each pair
    // over the tasks both finished runs on.
    let pairs: Vec<(&String, &String, Vec<String>)> = labels
        .iter()
        .enumerate()
        .flat_map(|(i, x)| labels[i + 1..].iter().map(move |y| (x, y)))
        .map(|(x, y)| {
            let common: Vec<String> = tasks
                .iter()
                .filter(|t| {
                    finals.contains_key(&(x.clone(), (*t).clone()))
                        && finals.contains_key(&(y.clone(), (*t).clone()))
                })
                .cloned()
                .collect();
            (x, y, common)
        })
        .filter(|(_, _, common)| !common.is_empty())
        .collect();
    // The bootstraps come last, once their number (and so the bar's length) is known:
    // one per final IQM, and per pair one per task and the average over several.
    let bootstraps = final_order.len()
        + pairs
            .iter()
            .map(|(_, _, c)| c.len() + usize::from(c.len() > 1))
            .sum::<usize>();
    progress.set_total(crate::resources::mul(
        bootstraps as u64,
        options.bootstrap.reps() as u64,
    ));
    for (label, task) in final_order {
        let last = &finals[&(label.clone(), task.clone())];
        final_iqm.push(FinalIqm {
            iqm: options
                .bootstrap
                .iqm(std::slice::from_ref(last), progress)?,
            seeds: last.len(),
            label,
            task,
        });
    }
    let scores = |label: &String, tasks: &[String]| -> Vec<Vec<f64>> {
        tasks
            .iter()
            .map(|t| finals[&(label.clone(), t.clone())].clone())
            .collect()
    };
    let mut improvements = Vec::new();
    for (x, y, common) in pairs {
        for t in &common {
            let one = std::slice::from_ref(t);
            improvements.push(Improvement {
                x: x.clone(),
                y: y.clone(),
                task: Some(t.clone()),
                tasks: one.to_vec(),
                p: options.bootstrap.prob_improvement(
                    &scores(x, one),
                    &scores(y, one),
                    progress,
                )?,
            });
        }
        if common.len() > 1 {
            improvements.push(Improvement {
                x: x.clone(),
                y: y.clone(),
                task: None,
                p: options.bootstrap.prob_improvement(
                    &scores(x, &common),
                    &scores(y, &common),
                    progress,
                )?,
                tasks: common,
            });
        }
    }
    Ok(Report {
        inventory,
        tasks,
        curves,
        max_returns,
        final_iqm,
        improvements,
        options,
    })
}

/// Lines naming the runs left out of the tables: missing, unfinished, unreadable,
/// duplicated.
pub fn gaps(report: &Report) -> Vec<String> {
    let inv = &report.inventory;
    let mut out: Vec<String> = inv
        .missing
        .iter()
        .map(|m| format!("missing: {m}"))
        .collect();
    for r in &inv.runs {
        let name = format!("{}/{}/seed-{}", r.label, r.task, r.seed);
        match &r.progress {
            Progress::Finished if r.eval.is_empty() => {
                out.push(format!("finished without evaluations: {name}"))
            }
            Progress::Finished => {}
            Progress::Unfinished { step, total } => out.push(format!(
                "unfinished: {name} (at step {} of {})",
                step.map_or("?".into(), |s| s.to_string()),
                total.map_or("?".into(), |s| s.to_string())
            )),
            Progress::Unreadable(why) => out.push(format!("unreadable: {name}: {why}")),
        }
    }
    out.extend(
        inv.duplicates
            .iter()
            .map(|d| format!("duplicate, ignored: {d}")),
    );
    out
}
