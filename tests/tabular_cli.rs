//! `opac tabular` end to end: the JSON shape, the figures, the default commands of the
//! issue's "done when", and a clear message with exit 2 (not a crash) for each bad input.

use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Output};

mod cli_support;
use cli_support::assert_refused;

fn opac(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_opac"))
        .arg("tabular")
        .args(args)
        .output()
        .expect("the binary runs")
}

fn json(args: &[&str]) -> Value {
    let out = opac(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

const NAMES: [&str; 7] = [
    "q_learning",
    "double_q",
    "clipped_double_q",
    "clipped_triple_q",
    "clipped_triple_q_one_table",
    "maxmin_q",
    "tadd",
];

fn check_shape(v: &Value, max_bias: bool) {
    let top: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(top, ["learners", "mdp", "q_star_max_abs"]);
    assert!(v["mdp"].is_object());
    assert!(v["q_star_max_abs"].as_f64().unwrap() > 0.0);
    let learners = v["learners"].as_array().unwrap();
    let names: Vec<&str> = learners
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, NAMES);
    for l in learners {
        let keys: Vec<&str> = l.as_object().unwrap().keys().map(String::as_str).collect();
        if max_bias {
            assert_eq!(keys, ["checkpoints", "left_fraction", "name"]);
            let lf = l["left_fraction"].as_array().unwrap();
            assert!(!lf.is_empty());
            assert!(lf
                .iter()
                .all(|f| (0.0..=1.0).contains(&f.as_f64().unwrap())));
        } else {
            assert_eq!(keys, ["checkpoints", "name"]);
        }
        let cps = l["checkpoints"].as_array().unwrap();
        assert_eq!(cps[0]["step"], 0);
        for c in cps {
            let keys: Vec<&str> = c.as_object().unwrap().keys().map(String::as_str).collect();
            assert_eq!(
                keys,
                [
                    "bias_mean",
                    "inf_error_mean",
                    "inf_error_std",
                    "step",
                    "table_gap_max"
                ]
            );
            for k in [
                "bias_mean",
                "inf_error_mean",
                "inf_error_std",
                "table_gap_max",
            ] {
                assert!(c[k].as_f64().unwrap().is_finite());
            }
        }
    }
}

#[test]
fn json_has_the_issues_shape() {
    let v = json(&[
        "--mdp", "random", "--json", "--steps", "3000", "--seeds", "2",
    ]);
    check_shape(&v, false);
    assert_eq!(v["mdp"]["kind"], "random");
    assert_eq!(v["mdp"]["states"], 8);
    // Reproducible: the same seed gives the same report.
    let again = json(&[
        "--mdp", "random", "--json", "--steps", "3000", "--seeds", "2",
    ]);
    assert_eq!(v, again);
    let m = json(&[
        "--mdp", "max-bias", "--json", "--steps", "200", "--seeds", "30",
    ]);
    check_shape(&m, true);
    assert_eq!(m["mdp"]["kind"], "max_bias");
}

/// The two commands of the issue's "done when", with default arguments.
#[test]
fn default_commands_run_and_write_figures() {
    let v = json(&["--mdp", "random", "--json"]);
    check_shape(&v, false);
    // With the defaults, Clipped Triple Q ends well below where it started.
    let ctq = &v["learners"][3]["checkpoints"];
    let cps = ctq.as_array().unwrap();
    let first = cps[0]["inf_error_mean"].as_f64().unwrap();
    let last = cps.last().unwrap()["inf_error_mean"].as_f64().unwrap();
    assert!(last < first / 5.0, "{first} -> {last}");

    let dir: PathBuf = std::env::temp_dir().join(format!("opac-tabular-{}", std::process::id()));
    let out = opac(&["--mdp", "max-bias", "--out", dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("clipped_triple_q_one_table"));
    for f in [
        "error.png",
        "bias.png",
        "table_gaps.png",
        "left_action.png",
        "a_left_bias.png",
        "report.json",
    ] {
        let len = std::fs::metadata(dir.join(f))
            .unwrap_or_else(|e| panic!("{f}: {e}"))
            .len();
        assert!(len > 1000, "{f} has {len} bytes");
    }
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    check_shape(&report, true);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[track_caller]
fn fails_with(args: &[&str], needle: &str) {
    eprintln!("case {args:?}");
    assert_refused(&opac(args), needle);
}

#[test]
fn omega_outside_range_exits_non_zero() {
    fails_with(&["--omega", "0.5"], "omega must lie in (0.5, 1]");
    fails_with(&["--omega", "1.2"], "omega must lie in (0.5, 1]");
}

#[test]
fn negative_alpha_exits_non_zero() {
    fails_with(
        &["--schedule", "constant", "--alpha", "-0.1"],
        "alpha must lie in (0, 1]",
    );
    // Refused even when the schedule would not use it.
    fails_with(&["--alpha", "-0.1"], "alpha must lie in (0, 1]");
}

#[test]
fn zero_seeds_exits_non_zero() {
    fails_with(&["--seeds", "0"], "number of seeds must be at least 1");
}

#[test]
fn zero_steps_exits_non_zero() {
    fails_with(&["--steps", "0"], "number of steps must be at least 1");
}

#[test]
fn unknown_learner_exits_non_zero() {
    fails_with(
        &["--learners", "q_learning,triple_q"],
        "unknown learner 'triple_q'",
    );
}

#[test]
fn invalid_mdp_exits_non_zero() {
    fails_with(&["--gamma", "1.0"], "gamma must lie in [0, 1)");
    fails_with(&["--noise-std", "-1"], "reward noise std");
    fails_with(&["--states", "0"], "at least one state");
    fails_with(
        &["--mdp", "max-bias", "--actions", "1"],
        "at least 2 actions in B",
    );
}

#[test]
fn other_bad_parameters_exit_non_zero() {
    fails_with(&["--epsilon", "1.5"], "epsilon must lie in [0, 1]");
    fails_with(&["--tadd-beta", "2"], "beta must lie in [0, 1]");
    fails_with(&["--mdp", "sideways"], "invalid value 'sideways'");
}

/// What a progress bar leaves on a stream: its escape codes, carriage returns, bar
/// glyphs or its rate.
fn has_bar(stderr: &str) -> bool {
    stderr.contains('\x1b')
        || stderr.contains('\r')
        || stderr.contains(['█', '░'])
        || stderr.contains("updates/s")
        || stderr.contains("backups/s")
}

// Under `cargo test` stderr is a pipe: no bar, no escape codes, nothing at all.
#[test]
fn no_progress_bar_when_stderr_is_not_a_terminal() {
    for args in [
        &["--json", "--steps", "40000", "--seeds", "2"][..],
        &["--mdp", "max-bias", "--steps", "200", "--seeds", "20"][..],
    ] {
        let out = opac(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {err}");
        assert!(!has_bar(&err), "{args:?}: {err:?}");
        assert!(err.is_empty(), "{args:?}: {err:?}");
    }
}

/// Refused before anything is allocated: exit 2, both numbers, nothing on stdout, no
/// panic. (Each of these aborted in the allocator, overflowed or built a list as long
/// as the flag before; refused up front, they return at once.)
#[track_caller]
fn refused_for_memory(args: &[&str]) {
    eprintln!("case {args:?}");
    let out = opac(args);
    assert_refused(&out, "needs about ");
    let err = String::from_utf8_lossy(&out.stderr);
    for needle in ["needs about ", "this machine has "] {
        let at = err
            .find(needle)
            .unwrap_or_else(|| panic!("{args:?}: no '{needle}' in {err}"));
        let number = &err[at + needle.len()..];
        assert!(
            number.starts_with(|c: char| c.is_ascii_digit()),
            "{args:?}: '{needle}' is not followed by a number: {err}"
        );
        assert!(
            number.contains("B"),
            "{args:?}: no unit after '{needle}': {err}"
        );
    }
}

// Each of these needs far more than any machine: petabytes or the saturated 1.6e4 PiB.
#[test]
fn configurations_too_large_for_memory_are_refused_up_front() {
    const HUGE: &str = "18446744073709551615";
    // The MDP's transition and alias tables grow as states^2 x actions.
    refused_for_memory(&["--states", "1000000000"]);
    refused_for_memory(&["--states", HUGE]);
    refused_for_memory(&["--mdp", "max-bias", "--actions", "10000000000"]);
    refused_for_memory(&["--actions", HUGE]);
    // Every run's trace is kept: seeds x learners x checkpoints x states x actions.
    refused_for_memory(&["--seeds", "100000000000", "--steps", "10"]);
    refused_for_memory(&["--seeds", HUGE]);
    refused_for_memory(&["--checkpoints", HUGE, "--steps", HUGE]);
    refused_for_memory(&["--maxmin-tables", "1000000000000", "--steps", "10"]);
    // Episodic runs record each episode's first action (this overflowed before).
    refused_for_memory(&["--mdp", "max-bias", "--steps", HUGE]);
    refused_for_memory(&["--mdp", "max-bias", "--steps", "100000000000000"]);
}

#[test]
fn extreme_flags_end_in_a_result_or_a_message_never_a_panic() {
    // More checkpoints than steps measure every step (built a list of 2^64 before).
    let v = json(&[
        "--json",
        "--checkpoints",
        "18446744073709551615",
        "--steps",
        "100",
        "--seeds",
        "1",
        "--learners",
        "q_learning",
    ]);
    let cps = v["learners"][0]["checkpoints"].as_array().unwrap();
    assert_eq!(cps.len(), 101);
    // A uniform initialisation this wide overflowed rand's range.
    fails_with(&["--init-value", "1.7e308"], "at most 1e300 in magnitude");
    fails_with(
        &["--init", "constant", "--init-value", "-1e301"],
        "at most 1e300 in magnitude",
    );
    for (args, needle) in [
        (&["--seeds", "0"][..], "number of seeds must be at least 1"),
        (&["--steps", "0"][..], "number of steps must be at least 1"),
        (
            &["--checkpoints", "0"][..],
            "number of checkpoints must be at least 1",
        ),
        (
            &["--maxmin-tables", "0"][..],
            "Maxmin Q-learning needs at least 1 table, got 0",
        ),
        (&["--states", "0"][..], "at least one state"),
        (&["--actions", "0"][..], "at least one state and one action"),
        (&["--concentration", "1e308", "--steps", "10"][..], "sum to"),
    ] {
        fails_with(args, needle);
    }
}
