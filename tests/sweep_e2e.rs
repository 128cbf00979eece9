//! `opac sweep` and `opac report` end to end with the real `opac train`, on the toy task
//! PointReach-v0 with small networks: a sweep killed mid-way and run again resumes the
//! interrupted runs from their checkpoints, skips the finished ones, and ends with the
//! same evaluations as a sweep that was never interrupted; the report reads it.

mod cli_support;

use cli_support::*;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TASK: &str = "PointReach-v0";
const STEPS: &str = "2000";
/// Small and quick, but every part of training runs: random steps, updates, evaluation,
/// checkpoints every 200 steps.
const TRAIN: [&str; 13] = [
    "--eval-every",
    "200",
    "--eval-episodes",
    "2",
    "--random-steps",
    "200",
    "--batch-size",
    "32",
    "--hidden",
    "32,32",
    "--checkpoint-every",
    "200",
    "--quiet",
];

fn sweep_args(out: &str) -> Vec<&str> {
    let mut v = vec![
        "sweep", "--algos", "opac,td3", "--envs", TASK, "--seeds", "0..2", "--steps", STEPS,
        "--out", out, "--jobs", "2", "--",
    ];
    v.extend_from_slice(&TRAIN);
    v
}

fn checkpoint_step(dir: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(dir.join("checkpoint/meta.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    v["step"].as_u64()
}

#[test]
fn killed_sweep_resumes_to_the_uninterrupted_result_and_reports() {
    let s = Scratch::new("sweep-e2e");
    let out = s.path().join("killed");
    let out_s = out.to_str().unwrap();
    let mut child = Command::new(OPAC)
        .args(sweep_args(out_s))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .unwrap();
    // Kill once the first run has a checkpoint but has not finished.
    let first = out.join("opac").join(TASK).join("seed-0");
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        assert!(Instant::now() < deadline, "no checkpoint appeared");
        if checkpoint_step(&first).is_some_and(|s| s >= 400) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let killed = Command::new("kill")
        .args(["-KILL", "--", &format!("-{}", child.id())])
        .status()
        .unwrap();
    assert!(killed.success());
    child.wait().unwrap();
    let interrupted_at = checkpoint_step(&first).unwrap();
    assert_eq!(
        state(&first).as_deref(),
        Some("running"),
        "killed too late: the first run had already finished"
    );

    let o = opac(&sweep_args(out_s), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains(&format!("opac/{TASK}/seed-0: resume (from step")),
        "{err}"
    );
    let want: Vec<u64> = (1..=10).map(|i| i * 200).collect();
    for label in ["opac", "td3"] {
        for seed in 0..2 {
            let dir = out.join(label).join(TASK).join(format!("seed-{seed}"));
            assert_eq!(
                state(&dir).as_deref(),
                Some("finished"),
                "{}",
                dir.display()
            );
            assert_eq!(eval_steps(&dir), want, "{}", dir.display());
        }
    }

    // Again: all four are skipped.
    let o = opac(&sweep_args(out_s), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        stderr(&o).matches("skip (finished at step 2000)").count(),
        4
    );

    // The interrupted run ends where an uninterrupted one does: the same evaluations.
    let clean = s.path().join("clean");
    let mut args = sweep_args(clean.to_str().unwrap());
    args[2] = "opac";
    args[6] = "0";
    let o = opac(&args, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let eval = |dir: &Path| std::fs::read_to_string(dir.join("eval.csv")).unwrap();
    assert_eq!(
        eval(&first),
        eval(&clean.join("opac").join(TASK).join("seed-0")),
        "resumed from step {interrupted_at}"
    );

    let report = s.path().join("report");
    let o = opac(
        &[
            "report",
            out_s,
            "--out",
            report.to_str().unwrap(),
            "--bootstrap-reps",
            "200",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(report.join("max-return.md")).unwrap();
    assert!(md.contains(&format!("| Algorithm | {TASK} |")), "{md}");
    for label in ["opac", "td3"] {
        assert!(
            md.contains(&format!("| {label} | ")) && md.contains("(n=2)"),
            "{md}"
        );
    }
    assert!(report.join(format!("curves-{TASK}.png")).exists());
    let rep = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(
        rep.contains("None: every planned run is finished."),
        "{rep}"
    );
}
