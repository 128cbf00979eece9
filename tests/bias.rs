//! Figure 2's bias measurement from the outside: `opac train --bias-every` writes
//! `bias.csv` with the right columns and counts, refuses bad flags before writing
//! anything, leaves training exactly as it is without it, and a stopped and resumed run
//! writes the same `bias.csv`; `opac report` draws Figure 2 from synthetic `bias.csv`
//! files whose means are computed by hand.

use approx::assert_abs_diff_eq;
use opac::experiments::report::figure2::{bias_curves, read_run_bias, BIAS_SUMMARY_CSV};
use opac::experiments::report::{analysis, scan, write, ReportOptions};
use opac::experiments::stats::Bootstrap;
use opac::progress::Silent;
use opac::run_folder::{BiasRow, LogRow};
use std::path::{Path, PathBuf};

mod cli_support;
use cli_support::{assert_refused, assert_unchanged, opac, stderr, toy_flags, tree};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("opac-bias-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// A short toy run writing to `out`, plus `extra` flags.
fn toy(out: &Path, steps: &str, extra: &[&str]) -> Vec<String> {
    let mut a = toy_flags(out, steps, "300");
    a.extend(strings(extra));
    a
}

const BIAS: &[&str] = &[
    "--bias-every",
    "200",
    "--bias-states",
    "4",
    "--bias-episodes",
    "3",
    "--bias-horizon",
    "200",
];

fn run_ok(args: &[String]) {
    let o = opac(args, &[]);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

fn read(dir: &Path, f: &str) -> String {
    std::fs::read_to_string(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"))
}

#[test]
fn bias_csv_has_one_row_per_state_and_measurement() {
    let out = tmp("rows");
    run_ok(&toy(&out, "600", BIAS));
    let text = read(&out, "bias.csv");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(BiasRow::HEADER));
    assert_eq!(
        BiasRow::HEADER,
        "step,state,slot,true_q,true_q_std,predicted_q,mean_length"
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    // Measurements at 200, 400 and 600, four states each.
    assert_eq!(rows.len(), 3 * 4);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), 7);
        let step = 200.0 * (i / 4 + 1) as f64;
        assert_eq!((r[0], r[1]), (step, (i % 4) as f64), "row {i}");
        assert!(r[2] < step, "slot {} filled by step {step}", r[2]);
        assert!(r[3..6].iter().all(|v| v.is_finite()), "row {i}: {r:?}");
        assert!(
            r[4] >= 0.0 && (1.0..=200.0).contains(&r[6]),
            "row {i}: {r:?}"
        );
    }
    let cfg: serde_json::Value = serde_json::from_str(&read(&out, "config.json")).unwrap();
    assert_eq!(cfg["store_states"], true);
    assert_eq!(
        cfg["bias"],
        serde_json::json!({"every": 200, "states": 4, "episodes": 3, "horizon": 200})
    );
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn bad_bias_flags_are_refused_before_anything_is_written() {
    let cases: &[(&[&str], &str)] = &[
        (&["--bias-every", "0"], "--bias-every must be at least 1"),
        (
            &["--bias-every", "100", "--bias-states", "0"],
            "--bias-states must be at least 1",
        ),
        (
            &["--bias-every", "100", "--bias-episodes", "0"],
            "--bias-episodes must be at least 1",
        ),
        (
            &["--bias-every", "100", "--bias-horizon", "0"],
            "--bias-horizon must be at least 1",
        ),
        (&["--bias-states", "10"], "need --bias-every"),
        (
            &["--bias-every", "often"],
            "invalid value 'often' for '--bias-every",
        ),
    ];
    for (i, (extra, needle)) in cases.iter().enumerate() {
        let out = tmp(&format!("bad{i}"));
        eprintln!("case {extra:?}");
        assert_refused(&opac(&toy(&out, "400", extra), &[]), needle);
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
    }
    // A resumed run keeps its own measurement settings.
    let out = tmp("resume-flags");
    run_ok(&toy(&out, "300", BIAS));
    let before = tree(&out);
    let o = opac(
        &strings(&[
            "train",
            "--resume",
            out.to_str().unwrap(),
            "--bias-every",
            "100",
            "--quiet",
        ]),
        &[],
    );
    assert_refused(&o, "drop --bias-every");
    assert_unchanged(&out, &before);
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn measuring_leaves_training_alone_and_resumes_exactly() {
    let plain = tmp("plain");
    let full = tmp("full");
    let cut = tmp("cut");
    run_ok(&toy(&plain, "900", &[]));
    run_ok(&toy(&full, "900", BIAS));
    // Stopped at 550, between the checkpoints at 300 and 600 and after the measurement
    // at 400, which the resume must drop and measure again.
    let mut b = toy(&cut, "900", BIAS);
    b.extend(strings(&["--stop-after", "550"]));
    run_ok(&b);
    let rows = |d: &Path| read(d, "bias.csv").lines().count() - 1;
    assert_eq!(rows(&cut), 2 * 4);
    run_ok(&strings(&[
        "train",
        "--resume",
        cut.to_str().unwrap(),
        "--quiet",
    ]));
    for f in ["eval.csv", "train.csv"] {
        assert_eq!(
            read(&plain, f),
            read(&full, f),
            "{f}: measuring changed training"
        );
        assert_eq!(read(&full, f), read(&cut, f), "{f} differs after resume");
    }
    assert_eq!(read(&full, "bias.csv"), read(&cut, "bias.csv"));
    assert_eq!(rows(&full), 4 * 4);
    assert!(!plain.join("bias.csv").exists());
    for d in [plain, full, cut] {
        std::fs::remove_dir_all(&d).unwrap();
    }
}

/// A finished run folder `<label>/<task>/seed-<s>/` with one evaluation and `bias`
/// (`bias.csv` rows after the header), when given.
fn synthetic_run(root: &Path, label: &str, task: &str, seed: u64, bias: Option<&str>) {
    let dir = root.join(label).join(task).join(format!("seed-{seed}"));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("eval.csv"), "step,mean,std,min,max\n20,1,0,1,1\n").unwrap();
    std::fs::write(
        dir.join("status.json"),
        r#"{"state": "finished", "step": 20, "total_steps": 20}"#,
    )
    .unwrap();
    std::fs::write(dir.join("config.json"), "{}").unwrap();
    if let Some(rows) = bias {
        std::fs::write(dir.join("bias.csv"), format!("{}\n{rows}", BiasRow::HEADER)).unwrap();
    }
}

#[test]
fn report_draws_figure_2_from_bias_csv_with_hand_computed_means() {
    let root = tmp("report");
    let sweep = root.join("sweep");
    // Seed 0: step 10 true (1 + 3) / 2 = 2, predicted (2 + 6) / 2 = 4; step 20 true 5,
    // predicted 0 (one state).
    synthetic_run(
        &sweep,
        "opac",
        "T1",
        0,
        Some("10,0,3,1,0,2,5\n10,1,4,3,0,6,5\n20,0,7,5,0.5,0,9\n"),
    );
    // Seed 1: step 10 true 4, predicted 8; no measurement at 20.
    synthetic_run(&sweep, "opac", "T1", 1, Some("10,0,1,4,0,8,2\n"));
    // td3 on T1 measured nothing (no bias.csv), sac's file is corrupt.
    synthetic_run(&sweep, "td3", "T1", 0, None);
    synthetic_run(&sweep, "sac", "T1", 0, Some("10,0,1\n"));

    assert_eq!(
        read_run_bias(&sweep.join("opac/T1/seed-0")).unwrap(),
        vec![(10, 2.0, 4.0, 2), (20, 5.0, 0.0, 1)]
    );
    let inv = scan::inventory(std::slice::from_ref(&sweep)).unwrap();
    let figs = bias_curves(&inv).unwrap();
    assert_eq!(figs.curves.len(), 1);
    assert_eq!(figs.unreadable.len(), 1);
    assert!(figs.unreadable[0].contains("row 2 is malformed"));
    let c = &figs.curves[&("T1".to_string(), "opac".to_string())];
    // Across seeds at 10: true (2 + 4) / 2 = 3, population std 1; predicted (4 + 8) / 2
    // = 6, std 2. At 20 only seed 0.
    assert_eq!(c.true_q.step, vec![10, 20]);
    assert_eq!(c.true_q.seeds, vec![2, 1]);
    assert_abs_diff_eq!(c.true_q.mean[0], 3.0);
    assert_abs_diff_eq!(c.true_q.std[0], 1.0);
    assert_abs_diff_eq!(c.predicted_q.mean[0], 6.0);
    assert_abs_diff_eq!(c.predicted_q.std[0], 2.0);
    assert_abs_diff_eq!(c.true_q.mean[1], 5.0);
    assert_abs_diff_eq!(c.predicted_q.mean[1], 0.0);

    let options = ReportOptions {
        smooth: 1,
        bootstrap: Bootstrap::new(200, 0.95, 0).unwrap(),
    };
    let rep = analysis::analyse(inv, options, &Silent).unwrap();
    let out = root.join("out");
    let written = write::write(&rep, &out).unwrap();
    for f in ["bias-T1-opac.png", "bias-T1-opac.svg", BIAS_SUMMARY_CSV] {
        assert!(written.contains(&out.join(f)), "{f} not written");
        assert!(std::fs::metadata(out.join(f)).unwrap().len() > 0);
    }
    assert!(!out.join("bias-T1-td3.png").exists());
    let svg = read(&out, "bias-T1-opac.svg");
    assert!(svg.contains("predicted Q") && svg.contains("true Q"));
    assert_eq!(
        read(&out, BIAS_SUMMARY_CSV),
        "task,algorithm,step,seeds,true_q_mean,true_q_std,predicted_q_mean,predicted_q_std\n\
         T1,opac,10,2,3,1,6,2\n\
         T1,opac,20,1,5,0,0,0\n"
    );
    let md = read(&out, "report.md");
    assert!(md.contains("## Q-value bias"), "{md}");
    assert!(md.contains("bias-T1-opac.png"));
    assert!(md.contains("unreadable, left out") && md.contains("sac/T1/seed-0"));
    // From the command line too.
    let o = opac(
        &strings(&[
            "report",
            sweep.to_str().unwrap(),
            "--out",
            root.join("cli").to_str().unwrap(),
        ]),
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(root.join("cli/bias-T1-opac.png").exists());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_report_without_bias_measurements_has_no_figure_2() {
    let root = tmp("report-none");
    let sweep = root.join("sweep");
    synthetic_run(&sweep, "td3", "T1", 0, None);
    let inv = scan::inventory(std::slice::from_ref(&sweep)).unwrap();
    let options = ReportOptions {
        smooth: 1,
        bootstrap: Bootstrap::new(200, 0.95, 0).unwrap(),
    };
    let out = root.join("out");
    write::write(&analysis::analyse(inv, options, &Silent).unwrap(), &out).unwrap();
    assert!(!out.join(BIAS_SUMMARY_CSV).exists());
    assert!(!read(&out, "report.md").contains("Q-value bias"));
    std::fs::remove_dir_all(&root).unwrap();
}

/// The first step of every rollout replays the stored transition: from the stored physics
/// state, the stored action earns the stored reward (here on MuJoCo, where `set_state`
/// must restore everything the step depends on).
#[test]
fn a_rollout_from_a_stored_state_replays_its_transition() {
    use opac::agents::measure::q_bias::true_q;
    use opac::agents::run::trainer::{RunOptions, Trainer};
    use opac::config::spec::{Algo, Spec};
    use opac::config::RunConfig;
    use opac::envs::PhysState;
    use rand::SeedableRng;
    for task in ["PointReach-v0", "Hopper-v5"] {
        let out = tmp(&format!("replay-{task}"));
        let mut spec = Spec::preset(Algo::Td3);
        spec.hidden = vec![16, 16];
        spec.random_steps = 300;
        let mut cfg = RunConfig::new(task, spec, 4, 300);
        cfg.store_states = true;
        cfg.eval_episodes = 1;
        let mut t = Trainer::create(cfg, &out, false).unwrap();
        t.run(&RunOptions::default()).unwrap();
        let r = t.replay();
        let mut envs: Vec<_> = (0..2).map(|_| opac::envs::make(task).unwrap()).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for slot in (0..r.len()).step_by(7) {
            let (qpos, qvel) = r.phys_state(slot).unwrap();
            let state = PhysState {
                qpos: qpos.to_vec(),
                qvel: qvel.to_vec(),
            };
            let stored = r.transition(slot).unwrap();
            let a: Vec<f64> = stored.act.iter().map(|&v| v as f64).collect();
            let q = true_q(t.engine(), &mut envs, &state, &a, 1, &mut rng).unwrap();
            // The buffer keeps rewards (and actions) in f32.
            let reward = stored.reward as f64;
            assert_abs_diff_eq!(q.mean, reward, epsilon = 1e-5 * reward.abs().max(1.0));
        }
        std::fs::remove_dir_all(&out).unwrap();
    }
}
