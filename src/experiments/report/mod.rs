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

//! The parts, each depending only on those before it: [`scan`] finds the run folders
//! and reads them through the run-folder contract; [`analysis`] computes curves, tables
//! and statistics; [`figure2`] draws the bias figure; [`table`] is the one CSV writer;
//! [`mod@write`] writes every figure and table.

pub mod analysis;
pub mod figure2;
pub mod scan;
pub mod table;
pub mod write;

use crate::experiments::stats::{Bootstrap, StatsError};
use crate::experiments::sweep::SweepError;
use crate::plot::PlotError;
use std::path::{Path, PathBuf};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// No sweep folder was given.
    #[error("no sweep folder given")]
    NoInput,
    /// A sweep folder that is not a folder.
    #[error("{0} does not exist or is not a folder")]
    NotADir(PathBuf),
    /// A sweep folder with neither run folders nor a manifest.
    #[error(
        "{0} holds no run folders (expected <algorithm>/<task>/seed-<s>/ below it) and no \
         sweep.json"
    )]
    NoRuns(PathBuf),
    /// A sweep manifest could not be read.
    #[error(transparent)]
    Sweep(#[from] SweepError),
    /// A statistic could not be computed.
    #[error(transparent)]
    Stats(#[from] StatsError),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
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
    /// The bootstrap of the final-return intervals.
    pub bootstrap: Bootstrap,
}
