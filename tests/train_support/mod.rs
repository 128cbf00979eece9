//! Shared by the tests that drive `opac train` on the toy task from the outside.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};

/// Runs the `opac` binary with `args`.
pub fn opac<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_opac"))
        .args(args)
        .output()
        .expect("runs the binary")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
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
