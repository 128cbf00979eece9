//! The run folder's own record of a run, as an [`Observer`]: `train.csv` rows at the
//! logging cadence, `eval.csv` rows with `curve.png` redrawn after each evaluation and
//! at the end, and `bias.csv` rows (the formats are [`crate::run_folder`]'s). The
//! trainer makes it the first observer of every run that has a folder; a resumed run's
//! logs were cut back to its checkpoint before it starts again.

use super::observe::{ObserveError, Observer};
use crate::config::EvalStats;
use crate::run_folder::{self, BiasRow, EvalRow, TrainRow};
use std::path::{Path, PathBuf};

/// The CSV logs and the curve of the run in `dir`.
pub struct CsvLogs {
    dir: PathBuf,
    title: String,
}

impl CsvLogs {
    /// The logs of the run in `dir`, its curve titled `title`.
    pub fn new(dir: &Path, title: String) -> CsvLogs {
        CsvLogs {
            dir: dir.to_path_buf(),
            title,
        }
    }
}

impl Observer for CsvLogs {
    fn train(&mut self, row: &TrainRow, _steps_per_second: f64) -> Result<(), ObserveError> {
        Ok(run_folder::append_rows(
            &self.dir,
            std::slice::from_ref(row),
        )?)
    }

    fn eval(&mut self, step: usize, stats: &EvalStats) -> Result<(), ObserveError> {
        run_folder::append_rows(&self.dir, &[EvalRow::new(step as u64, stats)])?;
        plot_curve(&self.dir, &self.title)
    }

    fn bias(&mut self, _step: usize, rows: &[BiasRow]) -> Result<(), ObserveError> {
        Ok(run_folder::append_rows(&self.dir, rows)?)
    }

    fn finish(&mut self, _step: usize) -> Result<(), ObserveError> {
        plot_curve(&self.dir, &self.title)
    }
}

/// `curve.png` of a run folder: the evaluation mean against steps, shaded +- one std.
fn plot_curve(out: &Path, title: &str) -> Result<(), ObserveError> {
    let rows = run_folder::read_eval(out)?;
    if rows.is_empty() {
        return Ok(());
    }
    let x: Vec<f64> = rows.iter().map(|r| r.step as f64).collect();
    let y: Vec<f64> = rows.iter().map(|r| r.mean).collect();
    let lo: Vec<f64> = rows.iter().map(|r| r.mean - r.std).collect();
    let hi: Vec<f64> = rows.iter().map(|r| r.mean + r.std).collect();
    let series = crate::plot::Series::new("evaluation return", x, y)
        .with_band(lo, hi)
        .with_markers();
    crate::plot::line_chart(
        &out.join(run_folder::CURVE),
        &crate::plot::Chart {
            title,
            x_label: "environment steps",
            y_label: "undiscounted return (deterministic policy)",
            log_y: false,
        },
        &[series],
    )?;
    Ok(())
}
