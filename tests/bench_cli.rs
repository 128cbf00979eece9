//! `opac bench` from the outside: bad input is refused with a clear message and a
//! non-zero exit; `--json` prints one object whose parts add up and counts allocations.

use std::process::{Command, Output};

fn opac(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_opac"))
        .args(args)
        .output()
        .expect("runs the binary")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A tiny run: two timed steps on the toy task, a small ceiling product.
const TINY: &[&str] = &[
    "--steps",
    "2",
    "--warmup",
    "1",
    "--fill",
    "300",
    "--matmul-size",
    "64",
    "--matmul-reps",
    "2",
];

#[test]
fn unknown_env_algo_and_zero_counts_are_refused() {
    let cases: [(&[&str], &str); 4] = [
        (&["--env", "Nope-v0", "--algo", "opac"], "Nope-v0"),
        (
            &["--env", "PointReach-v0", "--algo", "ppo"],
            "unknown algorithm 'ppo'",
        ),
        (
            &["--env", "PointReach-v0", "--algo", "opac", "--steps", "0"],
            "--steps must be at least 1",
        ),
        (
            &[
                "--env",
                "PointReach-v0",
                "--algo",
                "sac",
                "--matmul-reps",
                "0",
            ],
            "--matmul-reps must be at least 1",
        ),
    ];
    for (args, needle) in cases {
        let mut all = vec!["bench"];
        all.extend_from_slice(args);
        let o = opac(&all);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
        assert!(o.stdout.is_empty(), "{args:?} printed a result");
    }
}

#[test]
fn json_report_is_one_object_whose_parts_add_up() {
    for algo in ["opac", "td3"] {
        let mut args = vec!["bench", "--env", "PointReach-v0", "--algo", algo, "--json"];
        args.extend_from_slice(TINY);
        let o = opac(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let text = String::from_utf8(o.stdout).unwrap();
        assert_eq!(text.trim().lines().count(), 1, "{text}");
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
        let ms = |k: &str| {
            v["ms"][k]
                .as_f64()
                .unwrap_or_else(|| panic!("ms.{k} in {v}"))
        };
        assert_eq!(v["algo"], algo);
        assert_eq!(v["steps"], 2);
        // The parts of a step add up to the step, those of an update to the update.
        let step = ms("act") + ms("env_step") + ms("sampling") + ms("update");
        assert!((step - f("ms_per_step")).abs() < 1e-6 * f("ms_per_step").max(1.0));
        let update = ms("target")
            + ms("critic")
            + ms("actor")
            + ms("alpha")
            + ms("polyak")
            + ms("update_other");
        assert!(
            (update - ms("update")).abs() < 1e-3,
            "{update} vs {}",
            ms("update")
        );
        assert!((f("env_steps_per_s") * f("ms_per_step") / 1e3 - 1.0).abs() < 1e-9);
        assert!((f("ceiling_ratio") - f("achieved_gflops") / f("matmul_gflops")).abs() < 1e-9);
        assert!(f("matmul_gflops") > 0.0 && f("achieved_gflops") > 0.0);
        // The binary runs on the counting allocator, and an update allocates (dfdx's tape).
        assert!(f("allocations_per_step") > 0.0, "{text}");
    }
}
