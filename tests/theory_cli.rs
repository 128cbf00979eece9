//! `opac theory` end to end: the JSON contract, verdicts that stay right as parameters
//! change, and refusal of bad parameters.

mod skips;

use serde_json::Value;
use std::collections::BTreeSet;
use std::process::Command;

mod cli_support;
use cli_support::assert_refused;

/// What a progress bar leaves on a stream: its escape codes, carriage returns, bar
/// glyphs or its rate.
fn has_bar(stderr: &str) -> bool {
    stderr.contains('\x1b')
        || stderr.contains('\r')
        || stderr.contains(['█', '░'])
        || stderr.contains("samples/s")
}

/// `command` run under a pseudo-terminal by util-linux's `script`, stdout and stderr
/// together; `None` where `script` is not installed.
fn on_a_terminal(command: &str) -> Option<String> {
    let out = Command::new("script")
        .args(["-q", "-e", "-c", command, "/dev/null"])
        .stdin(std::process::Stdio::null())
        .output()
        .ok()?;
    Some(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Samples per claim in these runs: enough for the verdicts at the 99.99% level.
const SAMPLES: &str = "20000";

fn opac(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_opac"))
        .args(args)
        .output()
        .expect("run opac")
}

fn claims(extra: &[&str]) -> Vec<Value> {
    let mut args = vec!["theory", "--json", "--samples", SAMPLES];
    args.extend_from_slice(extra);
    let out = opac(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice::<Value>(&out.stdout)
        .unwrap()
        .as_array()
        .unwrap()
        .clone()
}

/// The claims the evidence refutes wherever they differ from the truth (see
/// theory/errata.md): at the defaults, and at the other parameters tried below.
const REFUTED: [&str; 8] = [
    "entropy_opac_alg1_noise",
    "entropy_opac_alg1_clipped",
    "entropy_opac_no_noise",
    "entropy_opac_tanh",
    "entropy_sac_tanh",
    "error_opac_practice",
    "error_tadd",
    "fig1b_population",
];

/// Seeds tried besides the default 0. Each run's table has family-wise error 1e-3
/// (`FAMILY_ALPHA`), so these tests fail a correct implementation by chance with
/// probability at most about 1e-3 per run made.
const OTHER_SEED: &str = "42";

fn refuted(rows: &[Value]) -> BTreeSet<String> {
    for r in rows {
        assert_ne!(r["verdict"], "check_failed", "{r}");
        assert_eq!(r["holds"].as_bool().unwrap(), r["verdict"] == "holds");
    }
    rows.iter()
        .filter(|r| r["verdict"] == "refuted")
        .map(|r| r["claim"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn json_has_the_contract_keys_and_every_claim() {
    let rows = claims(&[]);
    let names: BTreeSet<&str> = rows.iter().map(|r| r["claim"].as_str().unwrap()).collect();
    for c in [
        "thm2_mst",
        "min_bias",
        "order_stat",
        "entropy_opac",
        "entropy_sac",
        "error_opac",
        "error_sac",
        "error_td3",
        "error_tadd",
        "fig1b_violation",
    ] {
        assert!(names.contains(c), "missing claim {c}");
    }
    for r in &rows {
        for key in [
            "claim",
            "params",
            "paper",
            "closed_form",
            "mc_mean",
            "mc_ci95",
            "samples",
            "holds",
        ] {
            assert!(r.get(key).is_some(), "row lacks {key}: {r}");
        }
        let ci = r["mc_ci95"].as_array().unwrap();
        assert_eq!(ci.len(), 2);
        assert!(ci[0].as_f64().unwrap() <= ci[1].as_f64().unwrap());
        assert_eq!(r["samples"].as_u64().unwrap(), 20000);
        assert!(r["params"].is_object());
    }
    // Theorem 2 rows for M = 2..=10 (the default --m-max).
    let thm2: Vec<_> = rows.iter().filter(|r| r["claim"] == "thm2_mst").collect();
    assert_eq!(thm2.len(), 9);
    let m3 = thm2.iter().find(|r| r["params"]["M"] == 3).unwrap();
    assert!((m3["paper"].as_f64().unwrap() + 0.25 * 0.5 * 0.99).abs() < 1e-12);
    let expected: BTreeSet<String> = REFUTED.iter().map(|s| s.to_string()).collect();
    assert_eq!(refuted(&rows), expected);
}

#[test]
fn changing_eps_gamma_or_seed_changes_numbers_not_verdicts() {
    let base = claims(&["--m-max", "5"]);
    let expected: BTreeSet<String> = REFUTED.iter().map(|s| s.to_string()).collect();
    for extra in [["--eps", "1.7"], ["--gamma", "0.5"], ["--seed", OTHER_SEED]] {
        let mut args = vec!["--m-max", "5"];
        args.extend_from_slice(&extra);
        let rows = claims(&args);
        assert_eq!(rows.len(), base.len());
        assert_eq!(refuted(&rows), expected, "with {extra:?}");
        let changed = rows
            .iter()
            .zip(&base)
            .filter(|(a, b)| a["mc_mean"] != b["mc_mean"])
            .count();
        assert!(
            changed > rows.len() / 2,
            "{extra:?} changed only {changed} estimates"
        );
    }
    // Same seed, same numbers.
    assert_eq!(claims(&["--m-max", "5"]), base);
}

// The verdicts are computed, not listed: without smoothing noise the Algorithm-1 entropy
// variants coincide with A.3, with lambda = 0 the missing gamma does not matter, and
// with beta = 1 TADD is TD3.
#[test]
fn verdicts_follow_the_parameters() {
    let set = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<BTreeSet<_>>();
    let rows = claims(&["--m-max", "5", "--delta", "0", "--lambda", "0"]);
    assert_eq!(
        refuted(&rows),
        set(&["entropy_opac_tanh", "entropy_sac_tanh", "fig1b_population"])
    );
    let rows = claims(&["--m-max", "5", "--beta", "1"]);
    assert!(!refuted(&rows).contains("error_tadd"));
    // gamma = 0 kills every critic term: only lambda's missing gamma remains in TADD.
    let rows = claims(&["--m-max", "5", "--gamma", "0"]);
    assert!(refuted(&rows).contains("error_tadd"));
}

#[test]
fn writes_figures() {
    let dir = std::env::temp_dir().join(format!("opac-theory-fig-{}", std::process::id()));
    let out = opac(&[
        "theory",
        "--samples",
        "2000",
        "--m-max",
        "6",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    for f in ["fig1a.png", "fig1b.png"] {
        assert!(
            std::fs::metadata(dir.join(f)).unwrap().len() > 10_000,
            "{f}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn refuses_bad_parameters() {
    let cases: [(&[&str], &str); 26] = [
        (&["--m-max", "1"], "M must be at least 2"),
        (&["--m-max", "0"], "M must be at least 2"),
        (&["--m-max", "51"], "at most 50"),
        (&["--eps", "NaN"], "eps (the half-width of the error interval) must be a positive finite number, got NaN"),
        (&["--eps", "inf"], "eps (the half-width of the error interval) must be a positive finite number, got inf"),
        (&["--gamma", "NaN"], "gamma must lie in [0, 1), got NaN"),
        (&["--samples", "99"], "at least 100"),
        (&["--alpha", "-0.1"], "alpha (the entropy temperature) must be a non-negative finite number, got -0.1"),
        (&["--delta", "-0.1"], "delta (the target-policy noise standard deviation) must be a non-negative finite number, got -0.1"),
        (&["--clip", "0"], "the noise clip must be a positive finite number, got 0"),
        (&["--action-scale", "0"], "the action scale must be a positive finite number, got 0"),
        (&["--lambda", "inf"], "lambda (the third critic's bias) must be a finite number, got inf"),
        (&["--eps", "0"], "eps (the half-width of the error interval) must be a positive finite number, got 0"),
        (&["--eps", "-0.5"], "eps (the half-width of the error interval) must be a positive finite number, got -0.5"),
        (&["--gamma", "1"], "gamma must lie in [0, 1)"),
        (&["--gamma", "-0.1"], "gamma must lie in [0, 1)"),
        (&["--samples", "0"], "at least 100"),
        (&["--sigma", "0"], "sigma (the policy standard deviation) must be a positive finite number, got 0"),
        (&["--sigma", "-1"], "sigma (the policy standard deviation) must be a positive finite number, got -1"),
        (&["--beta", "1.5"], "beta must lie in [0, 1], got 1.5"),
        // Finite but so large that an integration range overflowed (a panic before).
        (&["--eps", "1e308"], "eps must be at most 1e300"),
        (&["--sigma", "1e308"], "sigma must be at most 1e300"),
        (&["--mu", "-1e301"], "mu must be at most 1e300"),
        (&["--delta", "1e308"], "delta must be at most 1e300"),
        (
            &["--action-scale", "1e308"],
            "action scale must be at most 1e300",
        ),
        (&["--lambda", "1e308"], "lambda must be at most 1e300"),
    ];
    for (args, needle) in cases {
        let mut all = vec!["theory"];
        all.extend_from_slice(args);
        eprintln!("case {args:?}");
        assert_refused(&opac(&all), needle);
    }
    // An --out that is a file: refused before any work, the file untouched.
    let file = std::env::temp_dir().join(format!("opac-theory-file-{}", std::process::id()));
    std::fs::write(&file, b"keep me").unwrap();
    let out = opac(&[
        "theory",
        "--samples",
        "1000",
        "--out",
        file.to_str().unwrap(),
    ]);
    assert_refused(&out, &format!("creating {}", file.display()));
    assert_eq!(std::fs::read(&file).unwrap(), b"keep me");
    std::fs::remove_file(&file).unwrap();
}

// Under `cargo test` stderr is a pipe: the bar must stay away, escape codes and all.
#[test]
fn no_progress_bar_when_stderr_is_not_a_terminal() {
    let out = opac(&["theory", "--samples", "20000", "--m-max", "3"]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!has_bar(&err), "{err:?}");
    assert!(err.is_empty(), "{err:?}");
    assert!(!has_bar(&String::from_utf8_lossy(&out.stdout)));
}

// On a terminal, a run of 1e11 samples a claim shows samples counted within its first
// seconds (it printed nothing for minutes before), against the whole table's draws.
#[test]
fn progress_bar_moves_on_a_terminal() {
    let cmd = format!(
        "timeout -s INT 3 {} theory --samples 100000000000",
        env!("CARGO_BIN_EXE_opac")
    );
    let Some(screen) = on_a_terminal(&cmd) else {
        skips::skipped(
            "theory_cli::progress_bar_moves_on_a_terminal",
            "util-linux's script is not installed",
        );
        return;
    };
    // 139 estimates of 1e11 draws at the default --m-max.
    let total = "/13,900,000,000,000 samples";
    assert!(screen.contains(total), "{screen:?}");
    let moved = screen.split(total).any(|before| {
        let pos = before.rsplit(' ').next().unwrap_or("");
        !pos.is_empty() && pos.chars().all(|c| c.is_ascii_digit() || c == ',') && pos != "0"
    });
    assert!(moved, "no samples counted: {screen:?}");
    assert!(screen.contains("thm2_mst"), "the claim running is named");
}
