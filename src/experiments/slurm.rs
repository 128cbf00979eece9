//! A sweep as a Slurm job array: one array task per unfinished run, each running
//! `opac sweep ... --array-task $SLURM_ARRAY_TASK_ID`, which skips, resumes or starts
//! that one run. Tasks are requeueable, so a preempted task continues from the run's last
//! checkpoint when Slurm starts it again. We write the script and call `sbatch`; Slurm
//! does the scheduling.

use super::plan::Plan;
use super::sweep::decide::{self, Action, SweepError, LOGS};
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The folder, below the sweep folder, of the submitted scripts and [`JOBS`].
pub const SLURM_DIR: &str = "slurm";

/// Why a Slurm submission failed.
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    /// The sweep itself was refused.
    #[error(transparent)]
    Sweep(#[from] SweepError),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// An option value with a line break, which would end its `#SBATCH` line early.
    #[error("the Slurm option {name} = {value:?} may not hold a newline")]
    BadOption {
        /// The option, by its field name in [`SlurmOptions`] (`job_name`, `extra`).
        name: String,
        /// The value refused.
        value: String,
    },
    /// A sweep folder path that an `#SBATCH` line cannot carry.
    #[error(
        "the sweep folder {0} holds whitespace or '%', which #SBATCH lines cannot carry; \
         use another --out"
    )]
    BadPath(PathBuf),
    /// `sbatch` could not be run.
    #[error("cannot run `sbatch` ({0}): is Slurm installed here and is this a submit host?")]
    NoSbatch(std::io::Error),
    /// `squeue` could not be run.
    #[error("cannot run `squeue` ({0}) to see whether earlier jobs of this sweep still run")]
    NoSqueue(std::io::Error),
    /// `squeue` ran and failed, with its stderr.
    #[error("squeue failed: {0}")]
    Squeue(String),
    /// `sbatch` ran and refused the script.
    #[error("sbatch refused the job (status {status}): {stderr}")]
    Refused {
        /// Its exit status.
        status: String,
        /// Its stderr.
        stderr: String,
    },
    /// `sbatch` succeeded but its output held no job id (the output is kept).
    #[error("sbatch printed no job id: {0:?}")]
    NoJobId(String),
}

impl SlurmError {
    /// The setting the error is about, by its field name, where it names one at the
    /// start of its message (the command line puts its flag there).
    pub fn field(&self) -> Option<&'static str> {
        match self {
            SlurmError::Sweep(e) => e.field(),
            _ => None,
        }
    }
}

/// Resources and placement of each array task; `None` leaves Slurm's default.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SlurmOptions {
    /// The job name (sbatch `--job-name`).
    pub job_name: String,
    /// The partition (sbatch `--partition`).
    pub partition: Option<String>,
    /// Wall-clock limit per task, in Slurm's notation (`HH:MM:SS`, `D-HH`).
    pub time: Option<String>,
    /// CPUs per task (sbatch `--cpus-per-task`).
    pub cpus_per_task: Option<u32>,
    /// Memory per task (`4G`).
    pub mem: Option<String>,
    /// Generic resources per task (`gpu:1`).
    pub gres: Option<String>,
    /// At most this many array tasks at once (`%K`).
    pub max_parallel: Option<usize>,
    /// Further sbatch options, each written as its own `#SBATCH` line (`--account=x`).
    pub extra: Vec<String>,
}

/// Slurm's array notation for `indices` (sorted): runs of consecutive indices as `a-b`.
pub fn array_spec(indices: &[usize], max_parallel: Option<usize>) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let start = indices[i];
        let mut end = start;
        while i + 1 < indices.len() && indices[i + 1] == end + 1 {
            i += 1;
            end = indices[i];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    let mut spec = parts.join(",");
    if let Some(k) = max_parallel {
        spec.push_str(&format!("%{k}"));
    }
    spec
}

/// Quotes a word for a POSIX shell.
pub fn shell_quote(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

fn check_options(opts: &SlurmOptions) -> Result<(), SlurmError> {
    let named = [
        ("job_name", Some(&opts.job_name)),
        ("partition", opts.partition.as_ref()),
        ("time", opts.time.as_ref()),
        ("mem", opts.mem.as_ref()),
        ("gres", opts.gres.as_ref()),
    ];
    let extra = opts.extra.iter().map(|e| ("extra", Some(e)));
    for (name, value) in named.into_iter().chain(extra) {
        if let Some(v) = value {
            if v.contains('\n') || v.contains('\r') {
                return Err(SlurmError::BadOption {
                    name: name.to_string(),
                    value: v.clone(),
                });
            }
        }
    }
    Ok(())
}

/// The job-array script for the runs `indices` of `plan`, whose folder is `out`, run by
/// the `opac` binary at `exe` (both absolute, and visible from the compute nodes);
/// `trainer` replaces `opac train` in tests of the scheduling.
pub fn script(
    plan: &Plan,
    out: &Path,
    exe: &Path,
    trainer: Option<&Path>,
    indices: &[usize],
    opts: &SlurmOptions,
) -> Result<String, SlurmError> {
    check_options(opts)?;
    let out_text = out.display().to_string();
    if out_text.chars().any(|c| c.is_whitespace() || c == '%') {
        return Err(SlurmError::BadPath(out.to_path_buf()));
    }
    let mut s = String::new();
    let mut line = |text: String| {
        s.push_str(&text);
        s.push('\n');
    };
    line("#!/bin/bash".into());
    line(format!("#SBATCH --job-name={}", opts.job_name));
    line(format!(
        "#SBATCH --array={}",
        array_spec(indices, opts.max_parallel)
    ));
    line(format!(
        "#SBATCH --output={out_text}/{LOGS}/slurm-%A_%a.out"
    ));
    line("#SBATCH --open-mode=append".into());
    line("#SBATCH --requeue".into());
    line("#SBATCH --ntasks=1".into());
    if let Some(c) = opts.cpus_per_task {
        line(format!("#SBATCH --cpus-per-task={c}"));
    }
    if let Some(m) = &opts.mem {
        line(format!("#SBATCH --mem={m}"));
    }
    if let Some(t) = &opts.time {
        line(format!("#SBATCH --time={t}"));
    }
    if let Some(p) = &opts.partition {
        line(format!("#SBATCH --partition={p}"));
    }
    if let Some(g) = &opts.gres {
        line(format!("#SBATCH --gres={g}"));
    }
    for e in &opts.extra {
        line(format!("#SBATCH {e}"));
    }
    line(String::new());
    line(format!(
        "# {} runs of the sweep {out_text}: one array task per run, index = position in",
        plan.len()
    ));
    line("# (algorithm, task, seed) order. Each task skips its run if finished, resumes".into());
    line(
        "# it from its last checkpoint if interrupted (also after a requeue), or starts it.".into(),
    );
    line("set -euo pipefail".into());
    line(": \"${SLURM_ARRAY_TASK_ID:?submit this script with sbatch}\"".into());
    line(
        "echo \"opac sweep: array task ${SLURM_ARRAY_TASK_ID} of job \
         ${SLURM_ARRAY_JOB_ID:-?} on $(hostname) (restart ${SLURM_RESTART_COUNT:-0})\""
            .into(),
    );
    let mut words: Vec<String> = vec![
        exe.display().to_string(),
        "sweep".into(),
        "--algos".into(),
        plan.variants
            .iter()
            .map(|v| v.label())
            .collect::<Vec<_>>()
            .join(","),
        "--envs".into(),
        plan.tasks.join(","),
        "--seeds".into(),
        plan.seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(","),
        "--steps".into(),
        plan.steps.to_string(),
        "--out".into(),
        out_text.clone(),
    ];
    let mut cmd = words.drain(..).map(|w| shell_quote(&w)).collect::<Vec<_>>();
    if let Some(t) = trainer {
        cmd.push("--trainer".into());
        cmd.push(shell_quote(&t.display().to_string()));
    }
    cmd.push("--array-task".into());
    cmd.push("\"$SLURM_ARRAY_TASK_ID\"".into());
    if !plan.train_args.is_empty() {
        cmd.push("--".into());
        cmd.extend(plan.train_args.iter().map(|w| shell_quote(w)));
    }
    let mut command = String::from("exec");
    for word in cmd {
        let _ = write!(command, " {word}");
    }
    line(command);
    Ok(s)
}

/// The file, in [`SLURM_DIR`], with one line `JOBID TASKS SCRIPT` per submission.
pub const JOBS: &str = "jobs.txt";

/// The jobs this sweep submitted (`out/slurm/jobs.txt`) that Slurm still has queued or
/// running, as `squeue` reports them.
pub fn active_jobs(out: &Path) -> Result<Vec<String>, SlurmError> {
    let path = out.join(SLURM_DIR).join(JOBS);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => return Err(SlurmError::Io { path, source }),
    };
    let ids: Vec<&str> = text
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    if ids.is_empty() {
        return Ok(Vec::new());
    }
    let output = Command::new("squeue")
        .args(["--noheader", "--format=%F", "--jobs"])
        .arg(ids.join(","))
        .output()
        .map_err(SlurmError::NoSqueue)?;
    let stderr = String::from_utf8_lossy(&output.stderr);
    if !output.status.success() {
        // Slurm forgets finished jobs after a while and then calls their ids invalid.
        if stderr.contains("Invalid job id") {
            return Ok(Vec::new());
        }
        return Err(SlurmError::Squeue(stderr.trim().to_string()));
    }
    let mut active: Vec<String> = String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect();
    active.sort();
    active.dedup();
    Ok(active)
}

/// What a submission did.
#[derive(Debug, Clone, PartialEq)]
pub enum Submitted {
    /// Every run is finished: nothing was submitted.
    NothingToDo,
    /// The script's path, the job id and the number of array tasks.
    Job {
        /// The script submitted, under [`SLURM_DIR`].
        script: PathBuf,
        /// Slurm's job id.
        job_id: String,
        /// The number of array tasks.
        tasks: usize,
    },
    /// `--dry-run`: the script that would have been submitted.
    DryRun {
        /// The script's text.
        script: String,
    },
}

/// The array indices of the runs that are not finished (refusing the sweep if any folder
/// is unusable, as a local sweep does).
pub fn pending_indices(plan: &Plan, out: &Path) -> Result<Vec<usize>, SweepError> {
    let decided = decide::decide_all(plan, out)?;
    Ok(decided
        .iter()
        .enumerate()
        .filter(|(_, (_, a))| !matches!(a, Action::Skip { .. }))
        .map(|(i, _)| i)
        .collect())
}

/// Writes the script under `out/slurm/` and submits it with `sbatch`, or (`dry_run`)
/// only returns it, writing nothing.
pub fn submit(
    plan: &Plan,
    out: &Path,
    exe: &Path,
    trainer: Option<&Path>,
    opts: &SlurmOptions,
    dry_run: bool,
    progress: &mut dyn Write,
) -> Result<Submitted, SlurmError> {
    let out = absolute(out)?;
    let indices = if dry_run {
        if out.exists() {
            decide::check_manifest(plan, &out)?;
            pending_indices(plan, &out)?
        } else {
            (0..plan.len()).collect()
        }
    } else {
        decide::record_plan(plan, &out)?;
        pending_indices(plan, &out)?
    };
    if indices.is_empty() {
        let _ = writeln!(
            progress,
            "every run of {} is finished; nothing to submit",
            out.display()
        );
        return Ok(Submitted::NothingToDo);
    }
    let text = script(plan, &out, exe, trainer, &indices, opts)?;
    if dry_run {
        return Ok(Submitted::DryRun { script: text });
    }
    let active = active_jobs(&out)?;
    if !active.is_empty() {
        return Err(SweepError::SlurmJobsActive(active).into());
    }
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| SlurmError::Io { path, source }
    };
    let logs = out.join(LOGS);
    std::fs::create_dir_all(&logs).map_err(io(&logs))?;
    let dir = out.join(SLURM_DIR);
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let mut n = 1;
    let path = loop {
        let p = dir.join(format!("array-{n}.sbatch"));
        if !p.exists() {
            break p;
        }
        n += 1;
    };
    std::fs::write(&path, &text).map_err(io(&path))?;
    let output = Command::new("sbatch")
        .arg("--parsable")
        .arg(&path)
        .output()
        .map_err(SlurmError::NoSbatch)?;
    if !output.status.success() {
        return Err(SlurmError::Refused {
            status: output.status.to_string(),
            stderr: String::from_utf8_lossy(&output.stderr).trim().to_string(),
        });
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    // `--parsable` prints `jobid` or `jobid;cluster`.
    let job_id = stdout
        .lines()
        .last()
        .and_then(|l| l.split(';').next())
        .map(str::trim)
        .filter(|id| !id.is_empty() && id.chars().all(|c| c.is_ascii_digit()))
        .ok_or_else(|| SlurmError::NoJobId(stdout.to_string()))?
        .to_string();
    let jobs = dir.join(JOBS);
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&jobs)
        .map_err(io(&jobs))?;
    writeln!(file, "{job_id} {} {}", indices.len(), path.display()).map_err(io(&jobs))?;
    let _ = writeln!(
        progress,
        "submitted job {job_id}: {} array task(s), script {}, logs {}/slurm-{job_id}_*.out",
        indices.len(),
        path.display(),
        logs.display()
    );
    Ok(Submitted::Job {
        script: path,
        job_id,
        tasks: indices.len(),
    })
}

fn absolute(path: &Path) -> Result<PathBuf, SlurmError> {
    if path.is_absolute() {
        return Ok(path.to_path_buf());
    }
    let cwd = std::env::current_dir().map_err(|source| SlurmError::Io {
        path: PathBuf::from("."),
        source,
    })?;
    Ok(cwd.join(path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::plan::{parse_tasks, parse_variants};

    #[test]
    fn array_spec_compresses_runs() {
        assert_eq!(array_spec(&[0, 1, 2, 3], None), "0-3");
        assert_eq!(array_spec(&[0, 2, 3, 4, 7], Some(2)), "0,2-4,7%2");
        assert_eq!(array_spec(&[5], None), "5");
    }

    #[test]
    fn shell_quote_survives_odd_words() {
        assert_eq!(shell_quote("--lr=3e-4"), "--lr=3e-4");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn script_holds_resources_and_the_task_command() {
        let plan = Plan::new(
            parse_variants("opac,td3-3-mst").unwrap(),
            parse_tasks("Hopper-v5").unwrap(),
            vec![0, 1],
            1000,
            vec!["--eval-every".into(), "100".into()],
            Ok,
        )
        .unwrap();
        let opts = SlurmOptions {
            job_name: "opac".into(),
            time: Some("02:00:00".into()),
            cpus_per_task: Some(2),
            mem: Some("4G".into()),
            max_parallel: Some(3),
            extra: vec!["--account=rl".into()],
            ..Default::default()
        };
        let s = script(
            &plan,
            Path::new("/scratch/sw"),
            Path::new("/opt/opac"),
            None,
            &[0, 1, 3],
            &opts,
        )
        .unwrap();
        for want in [
            "#SBATCH --array=0-1,3%3\n",
            "#SBATCH --requeue\n",
            "#SBATCH --cpus-per-task=2\n",
            "#SBATCH --mem=4G\n",
            "#SBATCH --time=02:00:00\n",
            "#SBATCH --account=rl\n",
            "#SBATCH --output=/scratch/sw/logs/slurm-%A_%a.out\n",
            "exec /opt/opac sweep --algos opac,td3-3-mst --envs Hopper-v5 --seeds 0,1 \
             --steps 1000 --out /scratch/sw --array-task \"$SLURM_ARRAY_TASK_ID\" \
             -- --eval-every 100\n",
        ] {
            assert!(s.contains(want), "missing {want:?} in\n{s}");
        }
        assert!(!s.contains("--partition"));
        let bad = SlurmOptions {
            partition: Some("a\n#SBATCH --x".into()),
            ..opts.clone()
        };
        assert!(matches!(
            script(&plan, Path::new("/s"), Path::new("/o"), None, &[0], &bad),
            Err(SlurmError::BadOption { name, .. }) if name == "partition"
        ));
        assert!(matches!(
            script(&plan, Path::new("/s p"), Path::new("/o"), None, &[0], &opts),
            Err(SlurmError::BadPath(_))
        ));
    }
}
