//! Shared by the tests that run the `opac` binary: scratch folders, the flags of a short
//! toy-task training run, a fake `opac train` for testing the sweep's scheduling (skip /
//! resume / start, process limits) without training anything, and helpers to run the
//! binary and read run folders.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub const OPAC: &str = env!("CARGO_BIN_EXE_opac");

/// A fresh folder under the system temp folder, removed when dropped.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("opac-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A stand-in for `opac train` that honours the run-folder contract: it refuses an
/// existing folder without `--resume`/`--force`, writes `config.json` (a copy of
/// `--config FILE` where given, as the sweep hands a run its configuration), and every
/// 100 steps (after sleeping `$FAKE_SLEEP` seconds) appends an evaluation, a checkpoint
/// and `status.json`; `--resume DIR` continues from the checkpoint. It fails on the seed
/// `$FAKE_FAIL_SEED`, and logs each call with start and end times (ns) to `$FAKE_LOG`.
/// The evaluation return at step t of seed s is t/100 + s.
pub const FAKE_TRAINER: &str = r#"#!/bin/bash
set -eu
[ "$1" = train ] || { echo "fake trainer: expected 'train', got '$1'" >&2; exit 64; }
shift
all="$*"
resume=""; force=""; out=""; extra=""; config=""
while [ $# -gt 0 ]; do
  case "$1" in
    --config) config=$2; shift 2;;
    --env) env=$2; shift 2;;
    --algo) algo=$2; shift 2;;
    --critics) critics=$2; shift 2;;
    --target-rule) rule=$2; shift 2;;
    --steps) steps=$2; shift 2;;
    --seed) seed=$2; shift 2;;
    --out) out=$2; shift 2;;
    --resume) resume=$2; shift 2;;
    --force) force=1; shift;;
    *) extra="$extra $1"; shift;;
  esac
done
start=$(date +%s%N)
if [ -n "$resume" ]; then
  out=$resume
  [ -f "$out/config.json" ] || { echo "fake trainer: no config in $out" >&2; exit 65; }
  steps=$(sed -n 's/.*"steps": *\([0-9]*\).*/\1/p' "$out/config.json")
  seed=$(sed -n 's/.*"seed": *\([0-9]*\).*/\1/p' "$out/config.json")
else
  if [ -e "$out" ] && [ -z "$force" ]; then
    echo "fake trainer: $out exists; use --resume or --force" >&2; exit 66
  fi
  rm -rf "$out"
  mkdir -p "$out"
  # Every file is written to a temporary and renamed, as the real trainer does, so a
  # kill never leaves a half-written one.
  if [ -n "$config" ]; then
    steps=$(sed -n 's/.*"steps": *\([0-9]*\).*/\1/p' "$config")
    seed=$(sed -n 's/.*"seed": *\([0-9]*\).*/\1/p' "$config")
    cp "$config" "$out/config.tmp"
  else
    printf '{"env": "%s", "algo": "%s", "seed": %s, "steps": %s, "extra": "%s"}\n' \
      "$env" "$algo" "$seed" "$steps" "${extra# }" > "$out/config.tmp"
  fi
  mv "$out/config.tmp" "$out/config.json"
  echo "step,mean,std,min,max" > "$out/eval.csv"
fi
if [ "${FAKE_FAIL_SEED:-none}" = "$seed" ]; then
  echo "fake trainer: failing seed $seed on purpose" >&2; exit 1
fi
step=$(sed -n 's/.*"step": *\([0-9]*\).*/\1/p' "$out/checkpoint/meta.json" 2>/dev/null || true)
step=${step:-0}
# Evaluations after the checkpoint are redone, as the real trainer does.
awk -F, -v s="$step" 'NR == 1 || $1 <= s' "$out/eval.csv" > "$out/eval.tmp"
mv "$out/eval.tmp" "$out/eval.csv"
while [ "$step" -lt "$steps" ]; do
  sleep "${FAKE_SLEEP:-0}"
  step=$((step + 100))
  echo "$step,$((step / 100 + seed)),0,0,0" >> "$out/eval.csv"
  mkdir -p "$out/checkpoint"
  echo "{\"step\": $step}" > "$out/checkpoint/meta.tmp" && mv "$out/checkpoint/meta.tmp" "$out/checkpoint/meta.json"
  printf '{"state": "running", "step": %s, "total_steps": %s}\n' "$step" "$steps" > "$out/status.tmp" && mv "$out/status.tmp" "$out/status.json"
done
printf '{"state": "finished", "step": %s, "total_steps": %s}\n' "$step" "$steps" > "$out/status.tmp" && mv "$out/status.tmp" "$out/status.json"
if [ -n "${FAKE_LOG:-}" ]; then
  echo "$start $(date +%s%N) $out $all" >> "$FAKE_LOG"
fi
"#;

/// Writes the fake trainer into `dir` and returns its path.
pub fn fake_trainer(dir: &Path) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join("fake-train.sh");
    std::fs::write(&path, FAKE_TRAINER).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

/// Runs `opac` with `args` and the environment `env`.
pub fn opac<S: AsRef<OsStr>>(args: &[S], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(OPAC);
    cmd.args(args);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().unwrap()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The flags of a short OPAC run on `PointReach-v0` with tiny networks, `steps` steps,
/// a checkpoint every `checkpoint_every` steps, writing to `out`.
pub fn toy_flags(out: &Path, steps: &str, checkpoint_every: &str) -> Vec<String> {
    [
        "train",
        "--env",
        "PointReach-v0",
        "--algo",
        "opac",
        "--steps",
        steps,
        "--random-steps",
        "200",
        "--hidden",
        "16,16",
        "--batch-size",
        "32",
        "--eval-every",
        "200",
        "--eval-episodes",
        "3",
        "--checkpoint-every",
        checkpoint_every,
        "--log-every",
        "100",
        "--quiet",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The `state` of a run's `status.json`, if any.
pub fn state(dir: &Path) -> Option<String> {
    let text = std::fs::read_to_string(dir.join("status.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["state"].as_str().map(str::to_string)
}

/// The steps of a run's `eval.csv`.
pub fn eval_steps(dir: &Path) -> Vec<u64> {
    std::fs::read_to_string(dir.join("eval.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

/// Lines of the fake trainer's call log: (start ns, end ns, run folder, arguments).
pub fn calls(log: &Path) -> Vec<(u128, u128, String, String)> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .map(|l| {
            let mut w = l.splitn(4, ' ');
            (
                w.next().unwrap().parse().unwrap(),
                w.next().unwrap().parse().unwrap(),
                w.next().unwrap().to_string(),
                w.next().unwrap_or("").to_string(),
            )
        })
        .collect()
}

/// The most calls whose [start, end] intervals overlap at one instant.
pub fn max_overlap(calls: &[(u128, u128, String, String)]) -> usize {
    let mut events: Vec<(u128, i32)> = Vec::new();
    for (s, e, _, _) in calls {
        events.push((*s, 1));
        events.push((*e, -1));
    }
    // Ends before starts at the same instant.
    events.sort();
    let (mut now, mut most) = (0i32, 0i32);
    for (_, d) in events {
        now += d;
        most = most.max(now);
    }
    most as usize
}

/// The exit code of a refusal: `opac` prints `error: ...` and exits 2 on bad input, as
/// clap does for bad flags. A panic exits 101, so a crash is never taken for a refusal.
pub const REFUSED: i32 = 2;

/// Asserts that `o` is a refusal and not a crash: exit code [`REFUSED`], `needle` on
/// stderr, no panic message or backtrace hint there, and nothing on stdout.
#[track_caller]
pub fn assert_refused(o: &Output, needle: &str) {
    let err = stderr(o);
    assert_eq!(
        o.status.code(),
        Some(REFUSED),
        "expected a refusal (exit {REFUSED}), got {}: {err}",
        o.status
    );
    assert!(
        !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
        "a panic, not a refusal: {err}"
    );
    assert!(err.contains(needle), "stderr lacks {needle:?}: {err}");
    assert!(
        o.stdout.is_empty(),
        "printed {:?} on stdout before refusing",
        stdout(o)
    );
}

/// Every file and folder under a folder: relative path to a file's bytes, or `None` for a
/// folder.
pub type Tree = std::collections::BTreeMap<PathBuf, Option<Vec<u8>>>;

/// The [`Tree`] under `dir`, to compare a folder before and after a command that must
/// leave it alone; empty where `dir` does not exist.
pub fn tree(dir: &Path) -> Tree {
    fn walk(root: &Path, dir: &Path, out: &mut Tree) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path();
            let rel = path.strip_prefix(root).unwrap().to_path_buf();
            if path.is_dir() {
                out.insert(rel, None);
                walk(root, &path, out);
            } else {
                out.insert(rel, Some(std::fs::read(&path).unwrap()));
            }
        }
    }
    let mut out = Tree::new();
    walk(dir, dir, &mut out);
    out
}

/// Asserts that `dir` holds exactly `before`, naming each path added, removed or changed.
#[track_caller]
pub fn assert_unchanged(dir: &Path, before: &Tree) {
    let now = tree(dir);
    let mut diffs = Vec::new();
    for (path, was) in before {
        match now.get(path) {
            None => diffs.push(format!("removed {}", path.display())),
            Some(is) if is != was => diffs.push(format!("changed {}", path.display())),
            Some(_) => {}
        }
    }
    for path in now.keys().filter(|p| !before.contains_key(*p)) {
        diffs.push(format!("added {}", path.display()));
    }
    assert!(diffs.is_empty(), "{}: {}", dir.display(), diffs.join(", "));
}
