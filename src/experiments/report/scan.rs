//! Finding the run folders below sweep folders and reading each through the run-folder
//! contract ([`crate::run_folder`]).

use super::{io_err, ReportError};
use crate::experiments::plan::RunSpec;
use crate::experiments::sweep::Manifest;
use crate::run_folder::{self, EvalRow, State, Status, Stretch};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// One run folder found, and what could be read from it.
#[derive(Debug, Clone)]
pub struct Run {
    /// The algorithm label: the folder name below the sweep folder.
    pub label: String,
    /// The task: the folder name below the label's.
    pub task: String,
    /// The seed, from the folder name `seed-<s>`.
    pub seed: u64,
    /// The run folder.
    pub dir: PathBuf,
    /// Whether it finished.
    pub progress: Progress,
    /// Its evaluations (`eval.csv`), empty where it has none or is unreadable.
    pub eval: Vec<EvalRow>,
    /// The builds and machines that trained it (`status.json`), oldest first; empty
    /// where the folder does not record them.
    pub trained_by: Vec<Stretch>,
}

/// Where a run stands, as far as the report is concerned.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    /// `status.json` says it finished.
    Finished,
    /// Running or interrupted at `step` of `total` (unknown without `status.json`).
    Unfinished {
        /// The last step `status.json` recorded.
        step: Option<u64>,
        /// The run's step budget.
        total: Option<u64>,
    },
    /// Its files could not be read.
    Unreadable(String),
}

impl Run {
    pub(crate) fn finished_with_evals(&self) -> bool {
        self.progress == Progress::Finished && !self.eval.is_empty()
    }
}

/// Everything found in the sweep folders.
#[derive(Debug, Clone, Default)]
pub struct Inventory {
    /// The run folders found, one per (label, task, seed).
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

pub(crate) fn seed_of(name: &str) -> Option<u64> {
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
    let status = Status::read(&dir);
    let eval = if dir.join(run_folder::EVAL).exists() {
        run_folder::read_eval(&dir)
    } else {
        Ok(Vec::new())
    };
    let trained_by = match &status {
        Ok(Some(s)) => s.trained_by.clone(),
        _ => Vec::new(),
    };
    let (progress, eval) = match (status, eval) {
        (Err(e), _) => (Progress::Unreadable(e.to_string()), Vec::new()),
        (_, Err(e)) => (Progress::Unreadable(e.to_string()), Vec::new()),
        (Ok(Some(s)), Ok(eval)) if s.state == State::Finished => (Progress::Finished, eval),
        (Ok(s), Ok(eval)) => (
            Progress::Unfinished {
                step: s.as_ref().map(|s| s.step),
                total: s.as_ref().map(|s| s.total_steps),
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
        trained_by,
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
            if label == crate::experiments::sweep::LOGS
                || label == crate::experiments::plan::CONFIGS
                || label == crate::experiments::slurm::SLURM_DIR
            {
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
