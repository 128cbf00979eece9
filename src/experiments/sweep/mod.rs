//! Running a sweep: deciding per run whether to skip, start or resume it, and running the
//! `opac train` processes, `jobs` at a time on this machine or one per Slurm array task.
//!
//! The sweep folder holds `sweep.json` (the manifest: steps, the flags passed through to
//! `opac train`, and every run any call has planned), one run folder per run, and
//! `logs/` with each run's output, and `configs/` with the configuration each run was
//! started with (`opac train --config`), resolved once from the pass-through flags. A
//! sweep never overwrites a run: a finished run is skipped, an interrupted one resumed
//! from its last checkpoint, and a folder that is not a run of this sweep's settings
//! stops the sweep before anything starts.

pub mod decide;
pub mod pool;

pub use decide::{
    check_manifest, decide, decide_all, record_plan, write_config, Action, Manifest, SweepError,
    LOGS, MANIFEST,
};
pub use pool::{run_array_task, run_local, LocalOptions, Outcome, SweepLock, Trainer, LOCK};
