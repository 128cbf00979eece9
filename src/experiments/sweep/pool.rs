//! The local process pool: `opac train` processes, `jobs` at a time on this machine (or
//! one per Slurm array task), under a lock on the sweep folder.

use crate::experiments::plan::{Plan, RunSpec};
use crate::experiments::slurm::{self, SlurmError};
use crate::experiments::sweep::decide::{
    check_manifest, decide, decide_all, io_err, record_plan, write_config, Action, SweepError, LOGS,
};
use crate::run_folder::{self, State, Status};
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// `sweep.lock`: held while a local sweep runs.
pub const LOCK: &str = "sweep.lock";

/// The process that trains: `opac` itself unless a test names another program.
#[derive(Debug, Clone)]
pub struct Trainer {
    /// The program, run as `PROGRAM train ...`.
    pub program: PathBuf,
}

impl Trainer {
    /// This process's own executable.
    pub fn current_exe() -> Result<Self, SweepError> {
        let program = std::env::current_exe().map_err(|e| SweepError::Io {
            path: PathBuf::from("(current executable)"),
            source: e,
        })?;
        Ok(Trainer { program })
    }

    fn command(&self, args: &[String]) -> Command {
        let mut cmd = Command::new(&self.program);
        cmd.args(args);
        cmd
    }
}

/// Holds `out/sweep.lock` while a local sweep runs, so that two sweeps never drive one
/// run folder at once: a [`run_folder::FolderLock`], which a killed sweep releases.
#[derive(Debug)]
pub struct SweepLock {
    _lock: run_folder::FolderLock,
}

impl SweepLock {
    /// Takes `out/sweep.lock`, or says who holds it; released when dropped.
    pub fn acquire(out: &Path) -> Result<SweepLock, SweepError> {
        match run_folder::FolderLock::acquire(&out.join(LOCK)) {
            Ok(lock) => Ok(SweepLock { _lock: lock }),
            Err(run_folder::LockError::Held { path, holder }) => {
                Err(SweepError::Locked { path, holder })
            }
            Err(run_folder::LockError::Io(e)) => Err(e.into()),
        }
    }
}

/// How a local sweep runs.
#[derive(Debug, Clone)]
pub struct LocalOptions {
    /// Runs at a time, each its own process.
    pub jobs: usize,
    /// The program each run is trained with.
    pub trainer: Trainer,
    /// How often running processes are checked.
    pub poll: Duration,
}

/// What a local sweep did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outcome {
    /// Runs already finished, by name (`label/task/seed-s`).
    pub skipped: Vec<String>,
    /// Runs that finished in this call, by name.
    pub completed: Vec<String>,
    /// Runs that failed, by name, with why and their log.
    pub failed: Vec<String>,
}

fn log_path(out: &Path, run: &RunSpec) -> PathBuf {
    out.join(LOGS).join(run.rel_dir().with_extension("log"))
}

fn unix_time() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

fn spawn_logged(
    trainer: &Trainer,
    args: &[String],
    log: &Path,
    what: &str,
) -> Result<Child, SweepError> {
    if let Some(parent) = log.parent() {
        std::fs::create_dir_all(parent).map_err(io_err(parent))?;
    }
    let mut file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .map_err(io_err(log))?;
    writeln!(
        file,
        "== opac sweep: {what} at unix time {}: {} {}",
        unix_time(),
        trainer.program.display(),
        args.join(" ")
    )
    .map_err(io_err(log))?;
    let err_file = file.try_clone().map_err(io_err(log))?;
    trainer
        .command(args)
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(err_file)
        .spawn()
        .map_err(|source| SweepError::Spawn {
            program: trainer.program.clone(),
            source,
        })
}

/// A run that exited: did it succeed, and if not, why.
fn judge(dir: &Path, status: ExitStatus) -> Result<(), String> {
    if !status.success() {
        return Err(match status.code() {
            Some(code) => format!("exited with status {code}"),
            None => "was killed by a signal".to_string(),
        });
    }
    match Status::read(dir) {
        Ok(Some(s)) if s.state == State::Finished => Ok(()),
        Ok(Some(s)) => Err(format!(
            "exited cleanly but {} says it is at step {} of {}",
            run_folder::STATUS,
            s.step,
            s.total_steps
        )),
        Ok(None) => Err(format!(
            "exited cleanly but wrote no {}",
            run_folder::STATUS
        )),
        Err(e) => Err(e.to_string()),
    }
}

/// Runs the sweep on this machine: skips finished runs, resumes interrupted ones, starts
/// the rest, `jobs` processes at a time, and reports progress to `progress`. A failed
/// run does not stop the others; the sweep returns [`SweepError::RunsFailed`] at the end.
pub fn run_local(
    plan: &Plan,
    out: &Path,
    opts: &LocalOptions,
    progress: &mut dyn Write,
) -> Result<Outcome, SweepError> {
    if opts.jobs == 0 {
        return Err(SweepError::ZeroJobs);
    }
    record_plan(plan, out)?;
    let _lock = SweepLock::acquire(out)?;
    match slurm::active_jobs(out) {
        Ok(active) if !active.is_empty() => return Err(SweepError::SlurmJobsActive(active)),
        Ok(_) => {}
        // No Slurm here (a folder copied from a cluster, say): nothing to check against.
        Err(SlurmError::NoSqueue(_)) => {}
        Err(e) => {
            let _ = writeln!(
                progress,
                "warning: cannot check for Slurm jobs of this sweep: {e}"
            );
        }
    }
    let decided = decide_all(plan, out)?;
    let total = decided.len();
    let mut outcome = Outcome::default();
    let mut queue = std::collections::VecDeque::new();
    for (i, (run, action)) in decided.into_iter().enumerate() {
        let tag = format!("[{}/{total}] {}", i + 1, run.name());
        if let Action::Skip { .. } = action {
            let _ = writeln!(progress, "{tag}: {}", action.describe());
            outcome.skipped.push(run.name());
        } else {
            queue.push_back((tag, run, action));
        }
    }
    let mut running: Vec<(String, RunSpec, Child, Instant)> = Vec::new();
    let mut spawn_error = None;
    while !queue.is_empty() || !running.is_empty() {
        while running.len() < opts.jobs && spawn_error.is_none() {
            let Some((tag, run, action)) = queue.pop_front() else {
                break;
            };
            let args = action.args().expect("skips were not queued");
            let log = log_path(out, &run);
            if action.starts_fresh() {
                if let Err(e) = write_config(plan, &run, out) {
                    spawn_error = Some(e);
                    break;
                }
            }
            match spawn_logged(&opts.trainer, args, &log, &action.describe()) {
                Ok(child) => {
                    let _ = writeln!(
                        progress,
                        "{tag}: {} (log {})",
                        action.describe(),
                        log.display()
                    );
                    running.push((tag, run, child, Instant::now()));
                }
                Err(e) => spawn_error = Some(e),
            }
        }
        let mut i = 0;
        while i < running.len() {
            let exited = running[i]
                .2
                .try_wait()
                .map_err(|source| SweepError::Spawn {
                    program: opts.trainer.program.clone(),
                    source,
                })?;
            let Some(status) = exited else {
                i += 1;
                continue;
            };
            let (tag, run, _, started) = running.swap_remove(i);
            let secs = started.elapsed().as_secs_f64();
            match judge(&out.join(run.rel_dir()), status) {
                Ok(()) => {
                    let _ = writeln!(progress, "{tag}: finished in {secs:.1} s");
                    outcome.completed.push(run.name());
                }
                Err(why) => {
                    let log = log_path(out, &run);
                    let _ = writeln!(progress, "{tag}: FAILED: {why} (log {})", log.display());
                    outcome
                        .failed
                        .push(format!("{}: {why} (log {})", run.name(), log.display()));
                }
            }
        }
        if spawn_error.is_some() && running.is_empty() {
            break;
        }
        if !running.is_empty() {
            std::thread::sleep(opts.poll);
        }
    }
    if let Some(e) = spawn_error {
        return Err(e);
    }
    let _ = writeln!(
        progress,
        "sweep {}: {} finished now, {} already finished, {} failed",
        out.display(),
        outcome.completed.len(),
        outcome.skipped.len(),
        outcome.failed.len()
    );
    if !outcome.failed.is_empty() {
        return Err(SweepError::RunsFailed {
            failed: outcome.failed.clone(),
            total,
        });
    }
    Ok(outcome)
}

/// Runs the sweep's run number `index` (a Slurm array task): skips it if finished,
/// resumes it if interrupted, starts it otherwise, with the trainer's output on this
/// process's. Returns once the run has finished.
pub fn run_array_task(
    plan: &Plan,
    out: &Path,
    index: usize,
    trainer: &Trainer,
    progress: &mut dyn Write,
) -> Result<(), SweepError> {
    let runs = plan.runs();
    let run = runs.get(index).ok_or(SweepError::TaskIndex {
        index,
        len: runs.len(),
    })?;
    check_manifest(plan, out)?;
    let dir = out.join(run.rel_dir());
    let action = decide(plan, run, out).map_err(|why| SweepError::Unusable(vec![why]))?;
    let _ = writeln!(
        progress,
        "array task {index}: {}: {}",
        run.name(),
        action.describe()
    );
    let Some(args) = action.args() else {
        return Ok(());
    };
    if action.starts_fresh() {
        write_config(plan, run, out)?;
    }
    let status = trainer
        .command(args)
        .stdin(Stdio::null())
        .status()
        .map_err(|source| SweepError::Spawn {
            program: trainer.program.clone(),
            source,
        })?;
    judge(&dir, status).map_err(|why| SweepError::RunsFailed {
        failed: vec![format!("{}: {why}", run.name())],
        total: 1,
    })
}
