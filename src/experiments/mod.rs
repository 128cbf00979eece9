//! Experiments as the paper runs them (Sec. 8, A.6-A.9): multi-seed sweeps of
//! `opac train` on this machine or a Slurm cluster, and the report that turns their run
//! folders into the paper's learning curves and tables plus few-seed statistics.
//!
//! - [`plan`]: algorithm variants and their ablation labels, seeds, the runs of a sweep.
//! - [`sweep`]: skip / resume / start decisions, and the local process pool.
//! - [`slurm`]: the job-array script and its submission.
//! - [`stats`]: mean, std, moving average, IQM, stratified bootstrap, probability of
//!   improvement.
//! - [`report`]: curves, Tables 1-3, final-return statistics.
//! - [`paper`]: the paper's own Tables 1-3, printed beside ours.

pub mod paper;
pub mod plan;
pub mod report;
pub mod slurm;
pub mod stats;
pub mod sweep;
