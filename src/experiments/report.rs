//! `opac report`: the paper's figures and tables from sweep folders, plus the few-seed
//! statistics of Agarwal et al. (2021).
//!
//! - **Learning curves** (Figures 3-7): per task, every algorithm's evaluation return
//!   against the training step, the mean across seeds with one standard deviation shaded.
//!   With `smooth = w > 1` each seed's curve is first smoothed by a trailing moving average
//!   over `w` evaluations (the paper smooths "using simple moving average as needed").
//!   Every run with evaluations is drawn, finished or not.
//! - **Maximum return** (Tables 1-3, A.6 and A.8): per algorithm and task, over the
//!   finished seeds, `m(t) = mean_s R_s(t)` at each evaluation step `t` that all of them
//!   reached; the table gives `max_t m(t)` and the across-seed standard deviation of
//!   `R_s(t*)` at the maximising step `t*`. The paper calls this "the maximum return
//!   averaged over five trials"; this is our reading of it, computed on unsmoothed values.
//! - **Final returns**: per run, the last evaluation of a finished run. Per algorithm and
//!   task the IQM with a stratified-bootstrap interval; per pair of algorithms the
//!   probability of improvement, per task and averaged over the tasks both ran.
//!
//! Missing runs (planned in `sweep.json` but absent), unfinished runs and unreadable
//! folders are listed in the report and left out of the tables, never fatal.

use super::plan::RunSpec;
use super::run_dir::{self, EvalRow, State};
use super::stats::{self, Bootstrap, Interval, StatsError};
use super::sweep::{Manifest, SweepError};
use crate::plot::{self, Chart, PlotError, Series};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("no sweep folder given")]
    NoInput,
    #[error("{0} does not exist or is not a folder")]
    NotADir(PathBuf),
    #[error(
        "{0} holds no run folders (expected <algorithm>/<task>/seed-<s>/ below it) and no \
         sweep.json"
    )]
    NoRuns(PathBuf),
    #[error(transparent)]
    Sweep(#[from] SweepError),
    #[error(transparent)]
    Stats(#[from] StatsError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// How a report is made.
#[derive(Debug, Clone, Copy)]
pub struct ReportOptions {
    /// Moving-average window over evaluations for the curves; 1 draws them raw.
    pub smooth: usize,
    pub bootstrap: Bootstrap,
}

/// One run folder found, and what could be read from it.
#[derive(Debug, Clone)]
pub struct Run {
    pub label: String,
    pub task: String,
    pub seed: u64,
    pub dir: PathBuf,
    pub progress: Progress,
    pub eval: Vec<EvalRow>,
}

/// Where a run stands, as far as the report is concerned.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    Finished,
    /// Running or interrupted at `step` of `total` (unknown without `status.json`).
    Unfinished {
        step: Option<u64>,
        total: Option<u64>,
    },
    /// Its files could not be read.
    Unreadable(String),
}

impl Run {
    fn finished_with_evals(&self) -> bool {
        self.progress == Progress::Finished && !self.eval.is_empty()
    }
}

/// Everything found in the sweep folders.
#[derive(Debug, Clone, Default)]
pub struct Inventory {
    pub runs: Vec<Run>,
    /// Planned in a `sweep.json` but without a folder: `label/task/seed-s`.
    pub missing: Vec<String>,
    /// Found in two sweep folders; the first is used.
    pub duplicates: Vec<String>,
    /// Algorithm labels in the order they were first planned or found.
    pub label_order: Vec<String>,
}

impl Inventory {
    /// Keeps only the runs of the given algorithm labels and tasks (`None`: all), so that
    /// one sweep can give several tables (e.g. Table 3's ablations and Figure 3's four).
    pub fn retain(&mut self, labels: Option<&[String]>, tasks: Option<&[String]>) {
        let keep = |label: &str, task: &str| {
            labels.is_none_or(|l| l.iter().any(|x| x == label))
                && tasks.is_none_or(|t| t.iter().any(|x| x == task))
        };
        self.runs.retain(|r| keep(&r.label, &r.task));
        self.missing.retain(|name| {
            let mut parts = name.splitn(3, '/');
            keep(
                parts.next().unwrap_or_default(),
                parts.next().unwrap_or_default(),
            )
        });
        self.duplicates.retain(|name| {
            let mut parts = name.splitn(3, '/');
            keep(
                parts.next().unwrap_or_default(),
                parts.next().unwrap_or_default(),
            )
        });
        match labels {
            // The order asked for is the order of the rows.
            Some(l) => self.label_order = l.to_vec(),
            None => {
                let runs = &self.runs;
                let missing = &self.missing;
                self.label_order.retain(|label| {
                    runs.iter().any(|r| &r.label == label)
                        || missing.iter().any(|m| m.starts_with(&format!("{label}/")))
                });
            }
        }
    }
}

fn seed_of(name: &str) -> Option<u64> {
    name.strip_prefix("seed-")?.parse().ok()
}

fn subdirs(dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let entry = entry.map_err(io_err(dir))?;
        let path = entry.path();
        if path.is_dir() {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn read_run(label: String, task: String, seed: u64, dir: PathBuf) -> Run {
    let status = run_dir::read_status(&dir);
    let eval = if dir.join(run_dir::EVAL).exists() {
        run_dir::read_eval(&dir)
    } else {
        Ok(Vec::new())
    };
    let (progress, eval) = match (status, eval) {
        (Err(e), _) => (Progress::Unreadable(e.to_string()), Vec::new()),
        (_, Err(e)) => (Progress::Unreadable(e.to_string()), Vec::new()),
        (Ok(Some(s)), Ok(eval)) if s.state == State::Finished => (Progress::Finished, eval),
        (Ok(s), Ok(eval)) => (
            Progress::Unfinished {
                step: s.map(|s| s.step),
                total: s.map(|s| s.total_steps),
            },
            eval,
        ),
    };
    Run {
        label,
        task,
        seed,
        dir,
        progress,
        eval,
    }
}

/// Finds the runs `<label>/<task>/seed-<s>/` below each sweep folder, and the runs that
/// their `sweep.json` planned but that have no folder.
pub fn inventory(dirs: &[PathBuf]) -> Result<Inventory, ReportError> {
    if dirs.is_empty() {
        return Err(ReportError::NoInput);
    }
    let mut inv = Inventory::default();
    let mut seen = BTreeSet::new();
    let note_label = |inv: &mut Inventory, label: &str| {
        if !inv.label_order.iter().any(|l| l == label) {
            inv.label_order.push(label.to_string());
        }
    };
    for dir in dirs {
        if !dir.is_dir() {
            return Err(ReportError::NotADir(dir.clone()));
        }
        let manifest = Manifest::read(dir)?;
        let planned: Vec<RunSpec> = manifest.map(|m| m.runs).unwrap_or_default();
        for spec in &planned {
            note_label(&mut inv, &spec.variant.label());
        }
        let mut found = 0;
        for label_dir in subdirs(dir)? {
            let label = file_name(&label_dir);
            if label == super::sweep::LOGS || label == super::slurm::SLURM_DIR {
                continue;
            }
            for task_dir in subdirs(&label_dir)? {
                let task = file_name(&task_dir);
                for run_dir in subdirs(&task_dir)? {
                    let Some(seed) = seed_of(&file_name(&run_dir)) else {
                        continue;
                    };
                    found += 1;
                    let key = (label.clone(), task.clone(), seed);
                    let name = format!("{label}/{task}/seed-{seed}");
                    if !seen.insert(key) {
                        inv.duplicates.push(format!("{name} in {}", dir.display()));
                        continue;
                    }
                    note_label(&mut inv, &label);
                    inv.runs
                        .push(read_run(label.clone(), task.clone(), seed, run_dir));
                }
            }
        }
        if found == 0 && planned.is_empty() {
            return Err(ReportError::NoRuns(dir.clone()));
        }
        for spec in planned {
            let key = (spec.variant.label(), spec.task.clone(), spec.seed);
            if !seen.contains(&key) && !dir.join(spec.rel_dir()).exists() {
                inv.missing.push(spec.name());
            }
        }
    }
    // A run planned in one folder and found in another is not missing.
    inv.missing.retain(|name| {
        !inv.runs
            .iter()
            .any(|r| format!("{}/{}/seed-{}", r.label, r.task, r.seed) == *name)
    });
    inv.missing.dedup();
    Ok(inv)
}

/// An across-seed curve: at each evaluation step, the mean and standard deviation of the
/// seeds that reached it, and how many did.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub step: Vec<u64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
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
    pub label: String,
    pub task: String,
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
    pub label: String,
    pub task: String,
    pub seeds: usize,
    pub iqm: Interval,
}

/// The probability that X improves on Y; `task` is `None` for the average over `tasks`.
#[derive(Debug, Clone, PartialEq)]
pub struct Improvement {
    pub x: String,
    pub y: String,
    pub task: Option<String>,
    pub tasks: Vec<String>,
    pub p: Interval,
}

/// What `opac report` computed; also written to files by [`write`].
#[derive(Debug, Clone)]
pub struct Report {
    pub inventory: Inventory,
    pub tasks: Vec<String>,
    pub curves: BTreeMap<(String, String), Curve>,
    pub max_returns: Vec<MaxReturn>,
    pub final_iqm: Vec<FinalIqm>,
    pub improvements: Vec<Improvement>,
    pub options: ReportOptions,
}

fn eval_curve(run: &Run, smooth: usize) -> Result<Vec<(u64, f64)>, StatsError> {
    let values: Vec<f64> = run.eval.iter().map(|r| r.mean).collect();
    let values = stats::moving_average(&values, smooth)?;
    Ok(run.eval.iter().map(|r| r.step).zip(values).collect())
}

/// Computes the curves, tables and statistics of the runs found.
pub fn analyse(inventory: Inventory, options: ReportOptions) -> Result<Report, ReportError> {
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
            final_iqm.push(FinalIqm {
                label: label.clone(),
                task: task.clone(),
                seeds: last.len(),
                iqm: options.bootstrap.iqm(std::slice::from_ref(&last))?,
            });
            finals.insert((label.clone(), task.clone()), last);
        }
    }
    let mut improvements = Vec::new();
    // One order per pair, the earlier label first: P(Y > X) = 1 - P(X > Y).
    for (i, x) in labels.iter().enumerate() {
        for y in &labels[i + 1..] {
            let common: Vec<String> = tasks
                .iter()
                .filter(|t| {
                    finals.contains_key(&(x.clone(), (*t).clone()))
                        && finals.contains_key(&(y.clone(), (*t).clone()))
                })
                .cloned()
                .collect();
            if common.is_empty() {
                continue;
            }
            let scores = |label: &String, tasks: &[String]| -> Vec<Vec<f64>> {
                tasks
                    .iter()
                    .map(|t| finals[&(label.clone(), t.clone())].clone())
                    .collect()
            };
            for t in &common {
                let one = std::slice::from_ref(t);
                improvements.push(Improvement {
                    x: x.clone(),
                    y: y.clone(),
                    task: Some(t.clone()),
                    tasks: one.to_vec(),
                    p: options
                        .bootstrap
                        .prob_improvement(&scores(x, one), &scores(y, one))?,
                });
            }
            if common.len() > 1 {
                improvements.push(Improvement {
                    x: x.clone(),
                    y: y.clone(),
                    task: None,
                    tasks: common.clone(),
                    p: options
                        .bootstrap
                        .prob_improvement(&scores(x, &common), &scores(y, &common))?,
                });
            }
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

/// The files a report writes into its output folder.
pub const MAX_RETURN_MD: &str = "max-return.md";
pub const MAX_RETURN_CSV: &str = "max-return.csv";
pub const FINAL_IQM_CSV: &str = "final-iqm.csv";
pub const IMPROVEMENT_CSV: &str = "improvement.csv";
pub const RUNS_CSV: &str = "runs.csv";
pub const REPORT_MD: &str = "report.md";

/// The learning-curve figure of a task, without extension.
pub fn curve_stem(task: &str) -> String {
    format!("curves-{task}")
}

fn fmt2(x: f64) -> String {
    format!("{x:.2}")
}

/// Tables 1-3 as Markdown: one row per algorithm, one column per task, `mean ± std`, the
/// best mean of each column in bold, `n/a` where an algorithm has no finished run.
pub fn max_return_markdown(report: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "| Algorithm | {} |", report.tasks.join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(report.tasks.len()));
    let best: BTreeMap<&str, f64> = report
        .tasks
        .iter()
        .filter_map(|t| {
            report
                .max_returns
                .iter()
                .filter(|m| &m.task == t)
                .map(|m| m.mean)
                .max_by(f64::total_cmp)
                .map(|b| (t.as_str(), b))
        })
        .collect();
    for label in &report.inventory.label_order {
        let mut row = format!("| {label} |");
        for task in &report.tasks {
            let cell = match report
                .max_returns
                .iter()
                .find(|m| &m.label == label && &m.task == task)
            {
                Some(m) => {
                    let text = format!("{} ± {} (n={})", fmt2(m.mean), fmt2(m.std), m.seeds);
                    if best.get(task.as_str()) == Some(&m.mean) {
                        format!(" **{text}** |")
                    } else {
                        format!(" {text} |")
                    }
                }
                None => " n/a |".to_string(),
            };
            row.push_str(&cell);
        }
        let _ = writeln!(s, "{row}");
    }
    s
}

fn csv_writer(path: &Path) -> Result<csv::Writer<std::fs::File>, ReportError> {
    csv::Writer::from_path(path).map_err(|e| ReportError::Io {
        path: path.to_path_buf(),
        source: e.into(),
    })
}

fn csv_row<I, S>(w: &mut csv::Writer<std::fs::File>, path: &Path, row: I) -> Result<(), ReportError>
where
    I: IntoIterator<Item = S>,
    S: AsRef<[u8]>,
{
    w.write_record(row).map_err(|e| ReportError::Io {
        path: path.to_path_buf(),
        source: e.into(),
    })
}

fn progress_text(p: &Progress) -> (String, String, String) {
    let opt = |v: &Option<u64>| v.map(|x| x.to_string()).unwrap_or_default();
    match p {
        Progress::Finished => ("finished".into(), String::new(), String::new()),
        Progress::Unfinished { step, total } => ("unfinished".into(), opt(step), opt(total)),
        Progress::Unreadable(why) => ("unreadable".into(), String::new(), why.clone()),
    }
}

/// Writes the figures (PNG and SVG per task), the tables (Markdown and CSV) and
/// `report.md` into `out`; returns the paths written.
pub fn write(report: &Report, out: &Path) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let mut written = Vec::new();
    let o = &report.options;
    for task in &report.tasks {
        let series: Vec<Series> = report
            .inventory
            .label_order
            .iter()
            .filter_map(|label| {
                let c = report.curves.get(&(task.clone(), label.clone()))?;
                let x: Vec<f64> = c.step.iter().map(|&s| s as f64).collect();
                let lo = c.mean.iter().zip(&c.std).map(|(m, s)| m - s).collect();
                let hi = c.mean.iter().zip(&c.std).map(|(m, s)| m + s).collect();
                let n = c.seeds.iter().max().copied().unwrap_or(0);
                Some(
                    Series::new(format!("{label} ({n} seeds)"), x, c.mean.clone())
                        .with_band(lo, hi),
                )
            })
            .collect();
        if series.is_empty() {
            continue;
        }
        let title = if o.smooth > 1 {
            format!(
                "{task}: mean ± 1 std over seeds, moving average of {}",
                o.smooth
            )
        } else {
            format!("{task}: mean ± 1 std over seeds")
        };
        let chart = Chart {
            title: &title,
            x_label: "environment steps",
            y_label: "average evaluation return",
            log_y: false,
        };
        for ext in ["png", "svg"] {
            let path = out.join(format!("{}.{ext}", curve_stem(task)));
            plot::line_chart(&path, &chart, &series)?;
            written.push(path);
        }
    }

    let path = out.join(MAX_RETURN_CSV);
    let mut w = csv_writer(&path)?;
    csv_row(
        &mut w,
        &path,
        [
            "task",
            "algorithm",
            "seeds",
            "step",
            "max_mean_return",
            "std",
        ],
    )?;
    for m in &report.max_returns {
        csv_row(
            &mut w,
            &path,
            [
                m.task.clone(),
                m.label.clone(),
                m.seeds.to_string(),
                m.step.to_string(),
                m.mean.to_string(),
                m.std.to_string(),
            ],
        )?;
    }
    w.flush().map_err(io_err(&path))?;
    written.push(path);

    let path = out.join(MAX_RETURN_MD);
    std::fs::write(&path, max_return_markdown(report)).map_err(io_err(&path))?;
    written.push(path);

    let path = out.join(FINAL_IQM_CSV);
    let mut w = csv_writer(&path)?;
    csv_row(
        &mut w,
        &path,
        ["task", "algorithm", "seeds", "iqm", "ci_low", "ci_high"],
    )?;
    for f in &report.final_iqm {
        csv_row(
            &mut w,
            &path,
            [
                f.task.clone(),
                f.label.clone(),
                f.seeds.to_string(),
                f.iqm.estimate.to_string(),
                f.iqm.low.to_string(),
                f.iqm.high.to_string(),
            ],
        )?;
    }
    w.flush().map_err(io_err(&path))?;
    written.push(path);

    let path = out.join(IMPROVEMENT_CSV);
    let mut w = csv_writer(&path)?;
    csv_row(
        &mut w,
        &path,
        ["x", "y", "task", "p_x_better", "ci_low", "ci_high"],
    )?;
    for i in &report.improvements {
        csv_row(
            &mut w,
            &path,
            [
                i.x.clone(),
                i.y.clone(),
                i.task.clone().unwrap_or_else(|| "all".into()),
                i.p.estimate.to_string(),
                i.p.low.to_string(),
                i.p.high.to_string(),
            ],
        )?;
    }
    w.flush().map_err(io_err(&path))?;
    written.push(path);

    let path = out.join(RUNS_CSV);
    let mut w = csv_writer(&path)?;
    csv_row(
        &mut w,
        &path,
        [
            "algorithm",
            "task",
            "seed",
            "state",
            "step",
            "total_steps_or_error",
            "evaluations",
            "dir",
        ],
    )?;
    for r in &report.inventory.runs {
        let (state, step, total) = progress_text(&r.progress);
        csv_row(
            &mut w,
            &path,
            [
                r.label.clone(),
                r.task.clone(),
                r.seed.to_string(),
                state,
                step,
                total,
                r.eval.len().to_string(),
                r.dir.display().to_string(),
            ],
        )?;
    }
    for name in &report.inventory.missing {
        let mut parts = name.splitn(3, '/');
        let label = parts.next().unwrap_or_default().to_string();
        let task = parts.next().unwrap_or_default().to_string();
        let seed = parts
            .next()
            .and_then(seed_of)
            .map(|s| s.to_string())
            .unwrap_or_default();
        csv_row(
            &mut w,
            &path,
            [
                label,
                task,
                seed,
                "missing".into(),
                String::new(),
                String::new(),
                "0".into(),
                String::new(),
            ],
        )?;
    }
    w.flush().map_err(io_err(&path))?;
    written.push(path);

    // Figure 2, from the runs' bias.csv files (none: nothing drawn, no section).
    let (bias_files, bias_md) = super::bias::write(&report.inventory, out)?;
    written.extend(bias_files);
    let path = out.join(REPORT_MD);
    std::fs::write(&path, report_markdown(report) + &bias_md).map_err(io_err(&path))?;
    written.push(path);
    Ok(written)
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

fn report_markdown(report: &Report) -> String {
    let o = &report.options;
    let inv = &report.inventory;
    let finished = inv.runs.iter().filter(|r| r.finished_with_evals()).count();
    let mut s = String::new();
    let _ = writeln!(s, "# Sweep report\n");
    let _ = writeln!(
        s,
        "{} run folders found, {finished} finished with evaluations; {} planned runs missing.\n",
        inv.runs.len(),
        inv.missing.len()
    );
    let _ = writeln!(s, "## Learning curves\n");
    let smooth = if o.smooth > 1 {
        format!(
            "each seed's curve smoothed by a trailing moving average over {} evaluations",
            o.smooth
        )
    } else {
        "unsmoothed".to_string()
    };
    let _ = writeln!(
        s,
        "Mean across seeds of the average evaluation return, one (population) standard \
         deviation shaded, {smooth}; every run with evaluations is drawn, finished or not.\n"
    );
    for task in &report.tasks {
        let stem = curve_stem(task);
        if report.curves.keys().any(|(t, _)| t == task) {
            let _ = writeln!(s, "![{task}]({stem}.png) ([SVG]({stem}.svg))\n");
        }
    }
    let _ = writeln!(s, "## Maximum return (as Tables 1-3 of the paper)\n");
    let _ = writeln!(
        s,
        "Over the finished seeds: the maximum over the evaluation steps all of them reached \
         of the across-seed mean return, ± the across-seed standard deviation at that step \
         (unsmoothed); n = seeds. Bold: the best of each column. CSV: [{MAX_RETURN_CSV}]({MAX_RETURN_CSV}) \
         (with the maximising step).\n"
    );
    s.push_str(&max_return_markdown(report));
    if let Some(paper) =
        super::paper::max_return_markdown(&report.inventory.label_order, &report.tasks)
    {
        let _ = writeln!(
            s,
            "\nThe paper's numbers for the same rows and columns (Tables 1-3: Gym v2 tasks, \
             {} seeds, at Sec. 8.1's budgets, which are far larger than a reduced run's; `-` \
             where it reports none):\n",
            super::paper::PAPER_SEEDS
        );
        s.push_str(&paper);
    }
    let pct = o.bootstrap.confidence() * 100.0;
    let _ = writeln!(s, "\n## Final return: interquartile mean\n");
    let _ = writeln!(
        s,
        "Per algorithm and task, the IQM (scipy's trim_mean(x, 0.25)) of the last evaluation \
         of each finished run, with a {pct:.0}% percentile interval from {} bootstrap resamples \
         of the runs (seed {}); Agarwal et al. (2021).\n",
        o.bootstrap.reps(),
        o.bootstrap.seed()
    );
    let _ = writeln!(
        s,
        "| Task | Algorithm | n | IQM | {pct:.0}% CI |\n|---|---|---|---|---|"
    );
    for f in &report.final_iqm {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | [{}, {}] |",
            f.task,
            f.label,
            f.seeds,
            fmt2(f.iqm.estimate),
            fmt2(f.iqm.low),
            fmt2(f.iqm.high)
        );
    }
    let _ = writeln!(s, "\n## Probability of improvement\n");
    let _ = writeln!(
        s,
        "P(X > Y): the probability that a run of X ends above a run of Y (ties count one \
         half), per task and averaged over the tasks both ran (`all`), with a {pct:.0}% \
         interval from {} resamples of each algorithm's runs per task, independently. \
         One row per pair: P(Y > X) = 1 - P(X > Y).\n",
        o.bootstrap.reps()
    );
    let _ = writeln!(
        s,
        "| X | Y | Task | P(X > Y) | {pct:.0}% CI |\n|---|---|---|---|---|"
    );
    for i in &report.improvements {
        let task = match &i.task {
            Some(t) => t.clone(),
            None => format!("all ({})", i.tasks.join(", ")),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {task} | {:.3} | [{:.3}, {:.3}] |",
            i.x, i.y, i.p.estimate, i.p.low, i.p.high
        );
    }
    let _ = writeln!(s, "\n## Runs left out\n");
    let gaps = gaps(report);
    if gaps.is_empty() {
        let _ = writeln!(s, "None: every planned run is finished.");
    } else {
        for g in gaps {
            let _ = writeln!(s, "- {g}");
        }
    }
    let _ = writeln!(s, "\nEvery run: [{RUNS_CSV}]({RUNS_CSV}).");
    s
}
