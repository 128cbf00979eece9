//! `opac report` on synthetic run folders whose numbers are known, checked by hand:
//! the Tables 1-3 definition, the curves, the smoothing, the IQM and the probability of
//! improvement, and the listing of missing, unfinished and unreadable runs.

mod cli_support;

use approx::assert_abs_diff_eq;
use cli_support::*;
use opac::experiments::report::scan::Progress;
use opac::experiments::report::{analysis, scan, ReportOptions};
use opac::experiments::stats::Bootstrap;
use opac::progress::Silent;
use std::path::Path;

/// Writes a run folder with evaluation returns `returns` at steps 10, 20, ...
fn run(root: &Path, label: &str, task: &str, seed: u64, returns: &[f64], finished: bool) {
    let dir = root.join(label).join(task).join(format!("seed-{seed}"));
    std::fs::create_dir_all(&dir).unwrap();
    let mut csv = String::from("step,mean,std,min,max\n");
    for (i, r) in returns.iter().enumerate() {
        csv.push_str(&format!("{},{r},0,{r},{r}\n", 10 * (i + 1)));
    }
    std::fs::write(dir.join("eval.csv"), csv).unwrap();
    let step = 10 * returns.len();
    let state = if finished { "finished" } else { "running" };
    std::fs::write(
        dir.join("status.json"),
        format!(r#"{{"state": "{state}", "step": {step}, "total_steps": 30}}"#),
    )
    .unwrap();
    std::fs::write(dir.join("config.json"), "{}").unwrap();
}

/// Sweep A: algorithms `a` and `b` on task T1 (three seeds each, finished), `a` on T2
/// (two finished seeds, one unfinished), and a sweep.json that also plans `b` on T2 seed 0
/// (missing). Sweep B: `b` on T2 seed 1 with an unreadable eval.csv.
fn synthetic(root: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let a = root.join("sweep-a");
    // a/T1: means over seeds at steps 10, 20, 30 are 2, 5, 4.
    run(&a, "a", "T1", 0, &[1.0, 5.0, 3.0], true);
    run(&a, "a", "T1", 1, &[3.0, 5.0, 7.0], true);
    run(&a, "a", "T1", 2, &[2.0, 5.0, 2.0], true);
    // b/T1: means 0, 2, 6.
    run(&a, "b", "T1", 0, &[0.0, 2.0, 10.0], true);
    run(&a, "b", "T1", 1, &[0.0, 4.0, 2.0], true);
    run(&a, "b", "T1", 2, &[0.0, 0.0, 6.0], true);
    run(&a, "a", "T2", 0, &[10.0, 20.0, 30.0], true);
    run(&a, "a", "T2", 1, &[20.0, 40.0, 10.0], true);
    run(&a, "a", "T2", 2, &[99.0], false);
    let spec = |label: &str, algo: &str, task: &str, seed: u64| {
        serde_json::json!({"variant": {"algo": algo, "critics": if label == "a" {3} else {2},
            "rule": if label == "a" {"mst"} else {"min"}}, "task": task, "seed": seed})
    };
    // Labels of the manifest are derived from the variants: opac (3, mst) is "opac".
    let manifest = serde_json::json!({
        "steps": 30, "train_args": [],
        "runs": [spec("a", "opac", "T9", 0)]
    });
    std::fs::write(a.join("sweep.json"), manifest.to_string()).unwrap();
    let b = root.join("sweep-b");
    run(&b, "b", "T2", 1, &[1.0], true);
    std::fs::write(b.join("b/T2/seed-1/eval.csv"), "step,mean\n1,2\n").unwrap();
    (a, b)
}

fn options(smooth: usize) -> ReportOptions {
    ReportOptions {
        smooth,
        bootstrap: Bootstrap::new(BOOTSTRAP_REPS, 0.95, BOOTSTRAP_SEED).unwrap(),
    }
}

/// Resamples and seed of the bootstrap in these tests.
const BOOTSTRAP_REPS: usize = 1000;
const BOOTSTRAP_SEED: u64 = 3;

#[test]
fn tables_curves_and_statistics_match_hand_computation() {
    let s = Scratch::new("report-numbers");
    let (a, b) = synthetic(s.path());
    let inv = scan::inventory(&[a, b]).unwrap();
    assert_eq!(inv.runs.len(), 10);
    assert_eq!(inv.missing, vec!["opac/T9/seed-0"]);
    let r = analysis::analyse(inv, options(1), &Silent).unwrap();
    assert_eq!(r.tasks, vec!["T1", "T2"]);

    // Tables 1-3: the maximum of the across-seed mean, and the std at that step.
    let cell = |label: &str, task: &str| {
        r.max_returns
            .iter()
            .find(|m| m.label == label && m.task == task)
            .unwrap()
            .clone()
    };
    let a1 = cell("a", "T1");
    // Means 2, 5, 4: max 5 at step 20, where every seed scored 5 (std 0). The mean of the
    // per-seed maxima would be (5 + 7 + 5) / 3 instead: this is not that.
    assert_eq!((a1.step, a1.mean, a1.std, a1.seeds), (20, 5.0, 0.0, 3));
    let b1 = cell("b", "T1");
    // Means 0, 2, 6: max 6 at step 30; values 10, 2, 6, deviations 4, -4, 0.
    assert_eq!((b1.step, b1.mean), (30, 6.0));
    assert_abs_diff_eq!(b1.std, (32.0f64 / 3.0).sqrt(), epsilon = 1e-12);
    // a/T2 uses the two finished seeds only: means 15, 30, 20.
    let a2 = cell("a", "T2");
    assert_eq!((a2.step, a2.mean, a2.std, a2.seeds), (20, 30.0, 10.0, 2));
    assert!(!r
        .max_returns
        .iter()
        .any(|m| m.label == "b" && m.task == "T2"));

    // The curve of a/T2 includes the unfinished seed where it has data.
    let c = &r.curves[&("T2".to_string(), "a".to_string())];
    assert_eq!(c.step, vec![10, 20, 30]);
    assert_eq!(c.seeds, vec![3, 2, 2]);
    assert_abs_diff_eq!(c.mean[0], (10.0 + 20.0 + 99.0) / 3.0, epsilon = 1e-12);

    // IQM of final returns: a/T1 finals 3, 7, 2 (n = 3 drops nothing); a/T2 finals 30, 10.
    let iqm = |label: &str, task: &str| {
        r.final_iqm
            .iter()
            .find(|f| f.label == label && f.task == task)
            .unwrap()
            .iqm
    };
    assert_eq!(iqm("a", "T1").estimate, 4.0);
    assert!(iqm("a", "T1").low >= 2.0 && iqm("a", "T1").high <= 7.0);
    assert_eq!(iqm("a", "T2").estimate, 20.0);

    // P(a > b) on T1: finals a = 3, 7, 2 and b = 10, 2, 6. Wins: 3 beats 2; 7 beats 2
    // and 6; 2 ties 2: 3.5 of 9.
    let p = |x: &str, y: &str| {
        r.improvements
            .iter()
            .find(|i| i.x == x && i.y == y && i.task.as_deref() == Some("T1"))
            .unwrap()
            .p
    };
    assert_abs_diff_eq!(p("a", "b").estimate, 3.5 / 9.0, epsilon = 1e-12);
    // One row per pair, in label order.
    assert!(!r.improvements.iter().any(|i| i.x == "b" && i.y == "a"));
    assert!(p("a", "b").low <= p("a", "b").estimate && p("a", "b").estimate <= p("a", "b").high);
    // No task besides T1 has finished runs of both, so there is no average over tasks.
    assert!(r.improvements.iter().all(|i| i.task.is_some()));

    // What was left out is said.
    let gaps = analysis::gaps(&r);
    assert!(
        gaps.contains(&"missing: opac/T9/seed-0".to_string()),
        "{gaps:?}"
    );
    assert!(gaps
        .iter()
        .any(|g| g.starts_with("unfinished: a/T2/seed-2 (at step 10 of 30)")));
    assert!(gaps
        .iter()
        .any(|g| g.starts_with("unreadable: b/T2/seed-1") && g.contains("header")));
    let unreadable = r
        .inventory
        .runs
        .iter()
        .find(|r| r.label == "b" && r.task == "T2")
        .unwrap();
    assert!(matches!(unreadable.progress, Progress::Unreadable(_)));
}

/// Counts what a progress hook is told.
#[derive(Default)]
struct Count {
    totals: std::sync::Mutex<Vec<u64>>,
    done: std::sync::atomic::AtomicU64,
}

impl opac::progress::Progress for Count {
    fn set_total(&self, total: u64) {
        self.totals.lock().unwrap().push(total);
    }
    fn advance(&self, n: u64) {
        self.done.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    }
}

// The report's bar counts every resample of every bootstrap: a final IQM per algorithm
// and task, and per pair one probability of improvement per common task plus their
// average; the numbers are those without a hook.
#[test]
fn progress_counts_every_bootstrap_resample() {
    let s = Scratch::new("report-progress");
    let (a, b) = synthetic(s.path());
    // b on T2 finished too, so the pair (a, b) has two common tasks and an average.
    run(&a, "b", "T2", 5, &[4.0, 8.0, 16.0], true);
    let count = Count::default();
    let inv = || scan::inventory(&[a.clone(), b.clone()]).unwrap();
    let r = analysis::analyse(inv(), options(1), &count).unwrap();
    assert_eq!(r.final_iqm.len(), 4);
    assert_eq!(r.improvements.len(), 3);
    let total = (4 + 3) * BOOTSTRAP_REPS as u64;
    assert_eq!(*count.totals.lock().unwrap(), vec![total]);
    assert_eq!(count.done.load(std::sync::atomic::Ordering::Relaxed), total);
    let plain = analysis::analyse(inv(), options(1), &Silent).unwrap();
    assert_eq!(plain.final_iqm, r.final_iqm);
    assert_eq!(plain.improvements, r.improvements);
}

#[test]
fn smoothing_changes_the_curves_not_the_tables() {
    let s = Scratch::new("report-smooth");
    let (a, b) = synthetic(s.path());
    let r = analysis::analyse(scan::inventory(&[a, b]).unwrap(), options(2), &Silent).unwrap();
    // Seed curves of b/T1 smoothed over 2: (0, 1, 6), (0, 2, 3), (0, 0, 3).
    let c = &r.curves[&("T1".to_string(), "b".to_string())];
    assert_abs_diff_eq!(c.mean[1], 1.0, epsilon = 1e-12);
    assert_abs_diff_eq!(c.mean[2], 4.0, epsilon = 1e-12);
    let b1 = r
        .max_returns
        .iter()
        .find(|m| m.label == "b" && m.task == "T1")
        .unwrap();
    assert_eq!(b1.mean, 6.0);
}

#[test]
fn the_command_writes_figures_tables_and_notes() {
    let s = Scratch::new("report-cli");
    let (a, b) = synthetic(s.path());
    let out = s.path().join("report");
    let o = opac(
        &[
            "report",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--smooth",
            "2",
            "--bootstrap-reps",
            "200",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // stderr is a pipe here: the notes, and no progress bar or escape code.
    let err = stderr(&o);
    assert!(
        !err.contains('\x1b') && !err.contains('\r') && !err.contains("resamples/s"),
        "{err:?}"
    );
    assert!(
        stderr(&o).contains("note: missing: opac/T9/seed-0"),
        "{}",
        stderr(&o)
    );
    for f in [
        "curves-T1.png",
        "curves-T1.svg",
        "curves-T2.png",
        "curves-T2.svg",
        "max-return.md",
        "max-return.csv",
        "final-iqm.csv",
        "improvement.csv",
        "runs.csv",
        "report.md",
    ] {
        let len = std::fs::metadata(out.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 0, "{f} missing or empty");
    }
    let md = std::fs::read_to_string(out.join("max-return.md")).unwrap();
    assert!(
        md.starts_with("| Algorithm | T1 | T2 |\n|---|---|---|\n"),
        "{md}"
    );
    // Best of each column in bold.
    assert!(
        md.contains("| a | 5.00 ± 0.00 (n=3) | **30.00 ± 10.00 (n=2)** |"),
        "{md}"
    );
    assert!(md.contains("| b | **6.00 ± 3.27 (n=3)** | n/a |"), "{md}");
    let csv = std::fs::read_to_string(out.join("max-return.csv")).unwrap();
    assert!(csv.starts_with("task,algorithm,seeds,step,max_mean_return,std\n"));
    assert!(csv.contains("T1,a,3,20,5,0\n"), "{csv}");
    let runs = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    assert!(runs.contains("opac,T9,0,missing"), "{runs}");
    assert!(runs.contains("a,T2,2,unfinished,10,30,1,"), "{runs}");
    let rep = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(rep.contains("![T1](curves-T1.png)"));
    assert!(rep.contains("moving average over 2 evaluations"));
    assert!(rep.contains("- unfinished: a/T2/seed-2"));
    // The paper reports nothing on tasks T1 and T2, so no table of its numbers.
    assert!(!rep.contains("The paper's numbers"), "{rep}");
    // Folders that do not record their builds get no provenance file or section.
    assert!(!out.join("provenance.csv").exists());
    assert!(!rep.contains("## Provenance"), "{rep}");
}

/// Writes `status.json` of a finished run of 30 steps trained by `stretches`
/// (commit, host, from step).
fn trained_by(dir: &Path, stretches: &[(&str, &str, u64)]) {
    let list: Vec<String> = stretches
        .iter()
        .map(|(c, h, f)| format!(r#"{{"commit":"{c}","host":"{h}","from_step":{f}}}"#))
        .collect();
    std::fs::write(
        dir.join("status.json"),
        format!(
            r#"{{"state":"finished","step":30,"total_steps":30,"trained_by":[{}]}}"#,
            list.join(",")
        ),
    )
    .unwrap();
}

#[test]
fn runs_from_other_builds_and_machines_are_told_apart() {
    let s = Scratch::new("report-provenance");
    // Two sweep folders of one campaign, written on two machines at different times:
    // one run resumed on the second machine by a newer build, one that records nothing.
    let here = s.path().join("here");
    let there = s.path().join("there");
    for seed in 0..2 {
        run(&here, "a", "T1", seed, &[1.0, 2.0, 3.0], true);
        trained_by(
            &here.join(format!("a/T1/seed-{seed}")),
            &[("c1", "node-1", 0)],
        );
    }
    run(&there, "a", "T1", 2, &[1.0, 2.0, 3.0], true);
    trained_by(
        &there.join("a/T1/seed-2"),
        &[("c1", "node-1", 0), ("c2", "node-2", 20)],
    );
    run(&there, "b", "T1", 0, &[1.0, 2.0, 3.0], true);
    let out = s.path().join("report");
    let o = opac(
        &[
            "report",
            here.to_str().unwrap(),
            there.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--bootstrap-reps",
            "100",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("provenance.csv")).unwrap();
    assert_eq!(
        csv,
        "algorithm,task,seed,commit,host,from_step\n\
         a,T1,0,c1,node-1,0\n\
         a,T1,1,c1,node-1,0\n\
         a,T1,2,c1,node-1,0\n\
         a,T1,2,c2,node-2,20\n"
    );
    let rep = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(rep.contains("## Provenance"), "{rep}");
    assert!(rep.contains("2 build(s)"), "{rep}");
    assert!(
        rep.contains(
            "| `c1` | node-1 | 3: a/T1/seed-0, a/T1/seed-1, a/T1/seed-2 (steps 0 to 20) |"
        ),
        "{rep}"
    );
    assert!(
        rep.contains("| `c2` | node-2 | 1: a/T1/seed-2 (steps 20 to end) |"),
        "{rep}"
    );
    assert!(rep.contains("| not recorded | | 1: b/T1/seed-0 |"), "{rep}");
}

#[test]
fn algos_and_envs_select_rows_and_columns() {
    let s = Scratch::new("report-filter");
    let (a, b) = synthetic(s.path());
    let out = s.path().join("report");
    let o = opac(
        &[
            "report",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--algos",
            "b,a",
            "--envs",
            "T1",
        ],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("max-return.md")).unwrap();
    // Rows in the order asked for, only T1, and the runs outside the selection are not
    // reported missing or unfinished.
    assert_eq!(
        md,
        "| Algorithm | T1 |\n|---|---|\n| b | **6.00 ± 3.27 (n=3)** |\n| a | 5.00 ± 0.00 (n=3) |\n"
    );
    assert!(!stderr(&o).contains("note:"), "{}", stderr(&o));
    assert!(!out.join("curves-T2.png").exists());
    let p = std::fs::read_to_string(out.join("improvement.csv")).unwrap();
    assert!(p.lines().nth(1).unwrap().starts_with("b,a,T1,"), "{p}");

    let o = opac(
        &[
            "report",
            a.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--algos",
            "sac",
        ],
        &[],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("no runs of the algorithms and tasks asked for"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bad_input_is_refused_with_a_message() {
    let s = Scratch::new("report-bad");
    let empty = s.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = s.path().join("out");
    let out_s = out.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["report", "/nonexistent/sweep", "--out", out_s],
            "does not exist",
        ),
        (
            vec!["report", empty.to_str().unwrap(), "--out", out_s],
            "holds no run folders",
        ),
        (vec!["report", "--out", out_s], "DIR"),
        (
            vec![
                "report",
                empty.to_str().unwrap(),
                "--out",
                out_s,
                "--smooth",
                "0",
            ],
            "--smooth must be at least 1",
        ),
        (
            vec![
                "report",
                empty.to_str().unwrap(),
                "--out",
                out_s,
                "--confidence",
                "1.5",
            ],
            "confidence must lie strictly between 0 and 1",
        ),
        (
            vec![
                "report",
                empty.to_str().unwrap(),
                "--out",
                out_s,
                "--bootstrap-reps",
                "0",
            ],
            "at least one resample",
        ),
        (
            vec![
                "report",
                empty.to_str().unwrap(),
                "--out",
                out_s,
                "--bootstrap-reps",
                "18446744073709551615",
            ],
            "needs about 1.6e4 PiB of memory, but this machine has ",
        ),
    ];
    for (args, want) in cases {
        let o = opac(&args, &[]);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
    }
    assert!(!out.exists());
}
