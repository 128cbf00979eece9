//! `opac sweep --slurm` without a cluster: the dry-run script, submission through a fake
//! `sbatch` on PATH, the generated script run as Slurm would run each array task, and the
//! refusals. `scripts/slurm-test.sh` runs the same against a real Slurm.

mod cli_support;

use cli_support::*;
use std::os::unix::fs::PermissionsExt;
use std::process::Command;

fn slurm_args<'a>(out: &'a str, trainer: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "sweep",
        "--algos",
        "opac,sac",
        "--envs",
        "Toy-v0",
        "--seeds",
        "0..2",
        "--steps",
        "200",
        "--out",
        out,
        "--trainer",
        trainer,
        "--slurm",
        "--time",
        "00:10:00",
        "--mem",
        "1G",
        "--cpus-per-task",
        "1",
    ];
    v.extend_from_slice(extra);
    v.extend_from_slice(&["--", "--eval-every", "100"]);
    v
}

/// A fake `sbatch` that records its arguments and prints job id 4242, or fails, and a
/// fake `squeue` that prints the file `squeue.out` (the jobs it calls active).
fn fake_sbatch(dir: &std::path::Path, fail: bool) -> String {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let body = if fail {
        "#!/bin/sh\necho 'sbatch: error: invalid partition' >&2\nexit 1\n".to_string()
    } else {
        format!(
            "#!/bin/sh\necho \"$@\" >> {}/sbatch.calls\necho 4242\n",
            dir.display()
        )
    };
    let squeue = format!(
        "#!/bin/sh\necho \"$@\" >> {0}/squeue.calls\ncat {0}/squeue.out 2>/dev/null || true\n",
        dir.display()
    );
    for (name, text) in [("sbatch", body), ("squeue", squeue)] {
        let path = bin.join(name);
        std::fs::write(&path, text).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    format!("{}:{}", bin.display(), std::env::var("PATH").unwrap())
}

#[test]
fn dry_run_prints_the_array_script_and_writes_nothing() {
    let s = Scratch::new("slurm-dry");
    let trainer = fake_trainer(s.path());
    let out = s.path().join("out");
    let o = opac(
        &slurm_args(
            out.to_str().unwrap(),
            trainer.to_str().unwrap(),
            &["--dry-run", "--max-parallel", "2"],
        ),
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let script = stdout(&o);
    for want in [
        "#!/bin/bash\n",
        "#SBATCH --array=0-3%2\n",
        "#SBATCH --time=00:10:00\n",
        "#SBATCH --mem=1G\n",
        "#SBATCH --requeue\n",
        &format!("#SBATCH --output={}/logs/slurm-%A_%a.out\n", out.display()),
        " sweep --algos opac,sac --envs Toy-v0 --seeds 0,1 --steps 200 ",
        "--array-task \"$SLURM_ARRAY_TASK_ID\" -- --eval-every 100\n",
    ] {
        assert!(script.contains(want), "missing {want:?} in\n{script}");
    }
    assert!(!out.exists(), "--dry-run must write nothing");
}

#[test]
fn submits_with_sbatch_and_each_array_task_runs_its_run() {
    let s = Scratch::new("slurm-submit");
    let trainer = fake_trainer(s.path());
    let out = s.path().join("out");
    let path = fake_sbatch(s.path(), false);
    let (out_s, tr_s) = (out.to_str().unwrap(), trainer.to_str().unwrap());
    let o = opac(&slurm_args(out_s, tr_s, &[]), &[("PATH", &path)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stdout(&o).trim(), "4242");
    let script = out.join("slurm/array-1.sbatch");
    let calls = std::fs::read_to_string(s.path().join("sbatch.calls")).unwrap();
    assert_eq!(calls.trim(), format!("--parsable {}", script.display()));
    assert!(std::fs::read_to_string(out.join("slurm/jobs.txt"))
        .unwrap()
        .starts_with("4242 4 "));
    assert!(
        out.join("logs").is_dir(),
        "Slurm needs the log folder to exist"
    );

    // Run the script as Slurm would, once per array task; a requeued task (run twice)
    // finds its run finished and skips it.
    for task in ["0", "1", "2", "3", "3"] {
        let o = Command::new("bash")
            .arg(&script)
            .env("SLURM_ARRAY_TASK_ID", task)
            .output()
            .unwrap();
        assert!(o.status.success(), "task {task}: {}", stderr(&o));
    }
    for label in ["opac", "sac"] {
        for seed in 0..2 {
            let dir = out.join(label).join("Toy-v0").join(format!("seed-{seed}"));
            assert_eq!(state(&dir).as_deref(), Some("finished"));
            assert_eq!(eval_steps(&dir), vec![100, 200]);
        }
    }

    // Everything finished: nothing is submitted.
    let o = opac(&slurm_args(out_s, tr_s, &[]), &[("PATH", &path)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("nothing to submit"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(s.path().join("sbatch.calls"))
            .unwrap()
            .lines()
            .count(),
        1
    );
}

#[test]
fn a_sweep_with_queued_slurm_jobs_is_not_driven_twice() {
    let s = Scratch::new("slurm-active");
    let trainer = fake_trainer(s.path());
    let out = s.path().join("out");
    let path = fake_sbatch(s.path(), false);
    let (out_s, tr_s) = (out.to_str().unwrap(), trainer.to_str().unwrap());
    let o = opac(&slurm_args(out_s, tr_s, &[]), &[("PATH", &path)]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Slurm says job 4242 is still there: neither a second submission nor a local sweep
    // may start the same runs.
    std::fs::write(s.path().join("squeue.out"), "4242\n").unwrap();
    let before = tree(&out);
    let o = opac(&slurm_args(out_s, tr_s, &[]), &[("PATH", &path)]);
    assert_refused(&o, "job(s) 4242 of this sweep are still queued or running");
    assert_unchanged(&out, &before);
    let mut local = slurm_args(out_s, tr_s, &[]);
    let at = local.iter().position(|a| *a == "--slurm").unwrap();
    local.drain(at..at + 7);
    let o = opac(&local, &[("PATH", &path)]);
    assert_refused(&o, "job(s) 4242 of this sweep are still queued or running");
    assert_unchanged(&out, &before);
    let calls = std::fs::read_to_string(s.path().join("squeue.calls")).unwrap();
    assert!(
        calls
            .lines()
            .all(|l| l == "--noheader --format=%F --jobs 4242"),
        "{calls}"
    );
    // Once it has left the queue, the local sweep runs.
    std::fs::write(s.path().join("squeue.out"), "").unwrap();
    let o = opac(&local, &[("PATH", &path)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        state(&out.join("sac/Toy-v0/seed-1")).as_deref(),
        Some("finished")
    );
}

#[test]
fn only_unfinished_runs_get_array_tasks() {
    let s = Scratch::new("slurm-partial");
    let trainer = fake_trainer(s.path());
    let out = s.path().join("out");
    let (out_s, tr_s) = (out.to_str().unwrap(), trainer.to_str().unwrap());
    // Run task 1 (opac seed 1) and task 2 (sac seed 0) directly.
    for task in ["1", "2"] {
        let mut args = slurm_args(out_s, tr_s, &[]);
        let at = args.iter().position(|a| *a == "--slurm").unwrap();
        args.drain(at..at + 7);
        args.insert(at, task);
        args.insert(at, "--array-task");
        let o = opac(&args, &[]);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    }
    assert_eq!(
        state(&out.join("opac/Toy-v0/seed-1")).as_deref(),
        Some("finished")
    );
    assert_eq!(
        state(&out.join("sac/Toy-v0/seed-0")).as_deref(),
        Some("finished")
    );
    let o = opac(&slurm_args(out_s, tr_s, &["--dry-run"]), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("#SBATCH --array=0,3\n"),
        "{}",
        stdout(&o)
    );
}

#[test]
fn slurm_refusals_say_why() {
    let s = Scratch::new("slurm-bad");
    let trainer = fake_trainer(s.path());
    let out = s.path().join("out");
    let (out_s, tr_s) = (out.to_str().unwrap(), trainer.to_str().unwrap());

    // What a refused submission leaves: the plan in sweep.json (recorded first, as a
    // local sweep records it), the log folder and each script handed to sbatch, but no
    // job in slurm/jobs.txt and no run folder: nothing may take the sweep for submitted.
    let left = || -> Vec<String> { tree(&out).keys().map(|p| p.display().to_string()).collect() };

    // No sbatch on PATH.
    let o = opac(&slurm_args(out_s, tr_s, &[]), &[("PATH", "/nonexistent")]);
    assert_refused(&o, "cannot run `sbatch`");
    assert_eq!(
        left(),
        ["logs", "slurm", "slurm/array-1.sbatch", "sweep.json"]
    );

    // sbatch refuses.
    let path = fake_sbatch(s.path(), true);
    let o = opac(&slurm_args(out_s, tr_s, &[]), &[("PATH", &path)]);
    assert_refused(
        &o,
        "sbatch refused the job (status exit status: 1): sbatch: error: invalid partition",
    );
    assert_eq!(
        left(),
        [
            "logs",
            "slurm",
            "slurm/array-1.sbatch",
            "slurm/array-2.sbatch",
            "sweep.json"
        ]
    );
    let before = tree(&out);

    // An option that would inject a line into the script.
    let o = opac(
        &slurm_args(out_s, tr_s, &["--dry-run", "--partition", "a\nrm -rf /"]),
        &[],
    );
    assert_refused(
        &o,
        "the Slurm option --partition = \"a\\nrm -rf /\" may not hold a newline",
    );

    // --jobs is for local sweeps.
    let o = opac(&slurm_args(out_s, tr_s, &["--dry-run", "--jobs", "2"]), &[]);
    assert_refused(
        &o,
        "the argument '--slurm' cannot be used with '--jobs <J>'",
    );

    // A dry run into a folder swept with other settings says so too.
    let mut other = slurm_args(out_s, tr_s, &["--dry-run"]);
    let steps = other.iter().position(|a| *a == "200").unwrap();
    other[steps] = "400";
    let o = opac(&other, &[]);
    assert_refused(&o, "was swept with --steps 200");

    // Slurm flags without --slurm, an array index out of range.
    let o = opac(
        &[
            "sweep",
            "--algos",
            "opac",
            "--envs",
            "T",
            "--seeds",
            "0",
            "--steps",
            "1",
            "--out",
            out_s,
            "--dry-run",
        ],
        &[],
    );
    assert_refused(
        &o,
        "the following required arguments were not provided:\n  --slurm",
    );
    let o = opac(
        &[
            "sweep",
            "--algos",
            "opac",
            "--envs",
            "T",
            "--seeds",
            "0",
            "--steps",
            "1",
            "--out",
            out_s,
            "--trainer",
            tr_s,
            "--array-task",
            "1",
        ],
        &[],
    );
    assert_refused(&o, "array task 1 is out of range: the sweep has 1 runs");
    // The refusals after the submissions left the folder as they found it.
    assert_unchanged(&out, &before);

    // Once sbatch takes it, the sweep is submitted once, its job naming the script it
    // was handed; the scripts of the refused submissions are not taken for jobs.
    let path = fake_sbatch(s.path(), false);
    let o = opac(&slurm_args(out_s, tr_s, &[]), &[("PATH", &path)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stdout(&o).trim(), "4242");
    let script = out.join("slurm/array-3.sbatch");
    let jobs = std::fs::read_to_string(out.join("slurm/jobs.txt")).unwrap();
    assert_eq!(jobs, format!("4242 4 {}\n", script.display()));
    let calls = std::fs::read_to_string(s.path().join("sbatch.calls")).unwrap();
    assert_eq!(calls, format!("--parsable {}\n", script.display()));
}
