//! `opac bench` from the outside: bad input is refused with a clear message and exit 2;
//! `--json` prints one object in which each part of the step was timed once, inside the
//! interval it belongs to, and the rates agree with the process's own wall time.

use std::process::{Command, Output};
use std::time::Instant;

mod cli_support;
use cli_support::assert_refused;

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
    let cases: [(&[&str], &str); 5] = [
        (
            &["--env", "Nope-v0", "--algo", "opac"],
            "unknown task 'Nope-v0'",
        ),
        (
            &["--env", "PointReach-v0", "--algo", "ppo"],
            "invalid value 'ppo' for '--algo <ALGO>'",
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
        (
            &["--env", "PointReach-v0", "--algo", "td3", "--threads", "0"],
            "--threads must be at least 1",
        ),
    ];
    for (args, needle) in cases {
        let mut all = vec!["bench"];
        all.extend_from_slice(args);
        eprintln!("case {args:?}");
        assert_refused(&opac(&all), needle);
    }
}

// Bounds that hold however fast or busy the machine is: each part of the step is timed
// once, inside the interval it belongs to, and the rates are of the timed steps alone.
// None asserts a speed.
#[test]
fn json_report_times_each_part_once_inside_its_interval() {
    for algo in ["opac", "td3"] {
        let mut args = vec![
            "bench",
            "--env",
            "PointReach-v0",
            "--algo",
            algo,
            "--json",
            "--threads",
            "1",
        ];
        args.extend_from_slice(TINY);
        let clock = Instant::now();
        let o = opac(&args);
        let process_ms = clock.elapsed().as_secs_f64() * 1e3;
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
        let steps = f("steps");

        // Every part ran in each step and was timed: a part whose time is never added
        // reads 0.
        for k in [
            "act", "env_step", "sampling", "update", "target", "critic", "actor", "polyak",
        ] {
            assert!(ms(k) > 0.0 && ms(k).is_finite(), "{algo}: ms.{k} in {v}");
        }
        // OPAC steps its temperature; TD3 has none, so nothing may be timed as one.
        if algo == "opac" {
            assert!(ms("alpha") > 0.0, "opac: ms.alpha in {v}");
        } else {
            assert_eq!(ms("alpha"), 0.0, "td3 has no temperature: {v}");
        }
        // The phases are disjoint intervals of the update: together they fit in it (a
        // phase counted twice, or a clock left running over the next phase, would not),
        // and what they leave, the update's shape check and bookkeeping (microseconds
        // against milliseconds), is at most a hundredth of it: a phase left untimed, or
        // timed over only part of its work, would land there.
        let phases = ms("target") + ms("critic") + ms("actor") + ms("alpha") + ms("polyak");
        assert!(phases <= ms("update"), "{algo}: phases {phases} > {v}");
        assert!(ms("update_other") >= 0.0, "{algo}: {v}");
        assert!(
            ms("update_other") <= 0.01 * ms("update"),
            "{algo}: update_other is more than a hundredth of the update: {v}"
        );
        // The update is inside the step, the timed steps inside the process: the step's
        // time and rate (two computations) each bound the update from above and fit in
        // the process's wall time measured here.
        let rate_ms = 1e3 / f("env_steps_per_s");
        for (what, per_step) in [("ms_per_step", f("ms_per_step")), ("rate", rate_ms)] {
            assert!(ms("update") < per_step, "{algo}: {what} {per_step}: {v}");
            assert!(
                steps * per_step <= process_ms,
                "{algo}: {what}: {steps} steps of {per_step} ms in a process of \
                 {process_ms} ms: {v}"
            );
        }
        // The ceiling is the median of the products timed before and after the steps.
        let (before, after) = (f("matmul_gflops_before"), f("matmul_gflops_after"));
        let ceiling = f("matmul_gflops");
        assert!(
            before.min(after) <= ceiling && ceiling <= before.max(after),
            "{algo}: {v}"
        );
        // Rates of one thread: positive, and short of a teraflop, which no CPU core
        // reaches; a rate a thousand times too high (a slip of units) is not.
        assert_eq!(v["threads"], 1);
        assert!(
            v["one_thread"].is_null(),
            "one thread is its own baseline: {v}"
        );
        for k in ["achieved_gflops", "matmul_gflops"] {
            assert!(f(k) > 0.0 && f(k) < 1e3, "{algo}: {k} in {v}");
        }
        // The binary runs on the counting allocator, and an update allocates (dfdx's
        // tape, hundreds of times). The count is of calls over the timed steps only: a
        // whole number over the steps, and far from the millions of bytes of a step's
        // buffers, were bytes counted instead.
        let allocations = f("allocations_per_step") * steps;
        assert!(allocations > 0.0, "{text}");
        assert_eq!(allocations, allocations.round(), "{text}");
        assert!(f("allocations_per_step") < 1e5, "{text}");
    }
}

/// Without `--threads` the bench runs on the available cores; on more than one thread
/// it also times the same steps on one, and reports the speed-up as the ratio of the
/// two rates, next to the speed-up of independent products on every thread.
#[test]
fn threads_default_to_the_cores_and_several_report_the_speed_up_over_one() {
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    for threads in [None, Some("2")] {
        let mut args = vec!["bench", "--env", "PointReach-v0", "--algo", "sac", "--json"];
        args.extend_from_slice(TINY);
        if let Some(t) = threads {
            args.extend(["--threads", t]);
        }
        let o = opac(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let want = threads.map_or(cores, |t| t.parse().unwrap());
        assert_eq!(v["threads"], want, "{v}");
        if want == 1 {
            assert!(v["one_thread"].is_null(), "{v}");
            continue;
        }
        let rate = v["env_steps_per_s"].as_f64().unwrap();
        let alone = v["one_thread"]["env_steps_per_s"].as_f64().unwrap();
        let speedup = v["one_thread"]["speedup"].as_f64().unwrap();
        assert!(alone > 0.0 && alone.is_finite(), "{v}");
        assert!(((rate / alone) / speedup - 1.0).abs() < 1e-9, "{v}");
        // Beside it, the speed-up of SAC's widest product (batch 256 through 256 hidden
        // units) computed independently on every thread, and the step's share of it.
        let one = &v["one_thread"];
        assert_eq!(one["product"], serde_json::json!([256, 256, 256]), "{v}");
        let independent = one["independent_speedup"].as_f64().unwrap();
        assert!(independent > 0.0 && independent.is_finite(), "{v}");
        let share = one["of_independent"].as_f64().unwrap();
        assert!((share * independent / speedup - 1.0).abs() < 1e-9, "{v}");
    }
}
