//! Faults a long unattended run meets, from the outside: SIGKILL at random moments
//! (checkpoint writes included) of `opac train` and of a local `opac sweep`, a second
//! trainer on a live run folder, a disk that fills during a checkpoint, and a
//! configuration larger than the machine. Each ends in an exact resume or a clean
//! refusal.
//!
//! Seeds and counts: [`KILL_SEED`] draws the trainer's [`TRAIN_KILLS`] kill moments
//! ([`WRITE_KILLS`] of them inside a checkpoint write) and the sweep's [`SWEEP_KILLS`].

mod cli_support;
mod skips;

use cli_support::{opac, stderr, Scratch, OPAC};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

const KILL_SEED: u64 = 0x6b11_1ed5;
/// Kills of one `opac train` run, resumed after each.
const TRAIN_KILLS: usize = 20;
/// Of those, kills made as soon as a checkpoint's temporary file is seen (the test
/// prints how many found it still there).
const WRITE_KILLS: usize = 5;
/// Kills of one local sweep (as a process group), run again after each.
const SWEEP_KILLS: usize = 5;
const STEPS: u64 = 2000;
const CHECKPOINT_EVERY: u64 = 50;
/// Long enough for any step of these runs; a hang fails the test instead of stalling it.
const PATIENCE: Duration = Duration::from_secs(300);

/// The toy run's training flags (no `--out`): every part of training runs, with a
/// checkpoint every 50 steps.
fn train_flags() -> Vec<String> {
    let steps = STEPS.to_string();
    let every = CHECKPOINT_EVERY.to_string();
    [
        "--env",
        "PointReach-v0",
        "--algo",
        "opac",
        "--steps",
        &steps,
        "--random-steps",
        "200",
        "--hidden",
        "64,64",
        "--batch-size",
        "32",
        "--eval-every",
        "200",
        "--eval-episodes",
        "2",
        "--checkpoint-every",
        &every,
        "--log-every",
        "50",
        "--quiet",
    ]
    .map(String::from)
    .to_vec()
}

fn spawn(args: &[String]) -> Child {
    Command::new(OPAC)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap()
}

/// `opac train` on `dir` as a user would restart it: resume where there is a
/// checkpoint, start again (replacing the logs) where there is none.
fn train_or_resume(dir: &Path) -> Child {
    let d = dir.to_str().unwrap().to_string();
    if dir.join("checkpoint/meta.json").exists() {
        spawn(&["train".into(), "--resume".into(), d, "--quiet".into()])
    } else {
        let mut args = vec!["train".to_string()];
        args.extend(train_flags());
        args.extend(["--out".into(), d, "--force".into()]);
        spawn(&args)
    }
}

fn status_step(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join("status.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["step"].as_u64())
        .unwrap_or(0)
}

/// Whether a checkpoint write begun since `since` is under way: a temporary file in
/// `checkpoint/` that it created (an older one is what an earlier kill left).
fn writing(dir: &Path, since: SystemTime) -> bool {
    std::fs::read_dir(dir.join("checkpoint")).is_ok_and(|entries| {
        entries.flatten().any(|e| {
            e.file_name().to_string_lossy().ends_with(".tmp")
                && e.metadata()
                    .and_then(|m| m.modified())
                    .is_ok_and(|t| t >= since)
        })
    })
}

/// SIGKILLs the sweep's process group, then waits until no live process is left in it:
/// the sweep's trainers are its children, and one that has not yet died when the sweep
/// is restarted still holds its run folder's lock, so the restarted sweep would find the
/// run taken (seen once under load as "the sweep ended before its kill").
fn kill_group(child: &mut Child) {
    let pgid = child.id();
    let _ = Command::new("kill")
        .args(["-KILL", "--", &format!("-{pgid}")])
        .status();
    child.wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while live_in_group(pgid) {
        assert!(
            Instant::now() < deadline,
            "group {pgid} still alive after 30 s"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Whether a process other than a zombie (which holds no files, so no lock) is in the
/// process group `pgid`, read from /proc/PID/stat (state is field 3, pgrp field 5).
fn live_in_group(pgid: u32) -> bool {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return false;
    };
    entries.flatten().any(|e| {
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
            return false;
        };
        // The command name in parentheses may hold spaces; the fields follow its ')'.
        let Some((_, rest)) = stat.rsplit_once(')') else {
            return false;
        };
        let fields: Vec<&str> = rest.split_whitespace().collect();
        fields.len() > 2 && fields[0] != "Z" && fields[2] == pgid.to_string()
    })
}

fn wait_ok(mut child: Child, what: &str) {
    let status = child.wait().unwrap();
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut err);
    }
    assert!(status.success(), "{what}: {err}");
}

fn logs(dir: &Path) -> (Vec<u8>, Vec<u8>) {
    let read = |f: &str| std::fs::read(dir.join(f)).unwrap();
    (read("eval.csv"), read("train.csv"))
}

/// Sorted kill targets: environment steps drawn uniformly across the run.
fn targets(rng: &mut ChaCha8Rng, n: usize, total: u64) -> Vec<u64> {
    let mut t: Vec<u64> = (0..n).map(|_| rng.gen_range(0..total)).collect();
    t.sort_unstable();
    t
}

#[test]
fn a_run_killed_at_random_moments_ends_byte_identical() {
    let s = Scratch::new("faults-kill");
    let clean = s.path().join("clean");
    let mut args = vec!["train".to_string()];
    args.extend(train_flags());
    args.extend(["--out".into(), clean.to_str().unwrap().into()]);
    let started = Instant::now();
    wait_ok(spawn(&args), "the untouched run");
    let untouched = started.elapsed();

    let dir = s.path().join("killed");
    let mut rng = ChaCha8Rng::seed_from_u64(KILL_SEED);
    let mut in_write = 0;
    // Each kill waits until the run has passed its target step, then a random part of
    // one checkpoint interval (the interval's share of the untouched run's time), so
    // that it can land anywhere in the interval; the last WRITE_KILLS wait for a write.
    let interval = untouched.mul_f64(CHECKPOINT_EVERY as f64 / STEPS as f64);
    for (k, target) in targets(&mut rng, TRAIN_KILLS, STEPS - 2 * CHECKPOINT_EVERY)
        .into_iter()
        .enumerate()
    {
        let spawned = SystemTime::now();
        let mut child = train_or_resume(&dir);
        let deadline = Instant::now() + PATIENCE;
        let during_write = k >= TRAIN_KILLS - WRITE_KILLS;
        while status_step(&dir) < target || (during_write && !writing(&dir, spawned)) {
            assert!(Instant::now() < deadline, "kill {k}: stalled");
            if let Some(status) = child.try_wait().unwrap() {
                panic!("kill {k}: the trainer ended before its kill ({status})");
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        if !during_write {
            std::thread::sleep(interval.mul_f64(rng.gen_range(0.0..1.0)));
        }
        // SIGKILL straight from here (the trainer has no children): no time passes
        // between seeing a write and killing it.
        child.kill().unwrap();
        child.wait().unwrap();
        in_write += writing(&dir, spawned) as usize;
    }
    wait_ok(train_or_resume(&dir), "the last resume");
    println!(
        "{TRAIN_KILLS} kills, {in_write} inside a checkpoint write; untouched run {untouched:.1?}"
    );
    // A write can still end between being seen and the kill; one hit is the least.
    assert!(in_write >= 1, "no kill hit a checkpoint write");
    assert_eq!(
        std::fs::read_to_string(dir.join("status.json")).unwrap(),
        std::fs::read_to_string(clean.join("status.json")).unwrap()
    );
    assert!(logs(&dir) == logs(&clean), "eval.csv or train.csv differ");
}

fn sweep_args(out: &Path) -> Vec<String> {
    let mut args: Vec<String> = [
        "sweep",
        "--algos",
        "opac,td3",
        "--envs",
        "PointReach-v0",
        "--seeds",
        "0",
        "--steps",
    ]
    .map(String::from)
    .to_vec();
    args.extend([
        STEPS.to_string(),
        "--out".into(),
        out.to_str().unwrap().into(),
    ]);
    args.extend(["--jobs".into(), "2".into(), "--".into()]);
    // The sweep sets --env, --algo, --steps, --seed and --out itself.
    let flags = train_flags();
    let mut i = 0;
    while i < flags.len() {
        if ["--env", "--algo", "--steps"].contains(&flags[i].as_str()) {
            i += 2;
        } else {
            args.push(flags[i].clone());
            i += 1;
        }
    }
    args
}

fn sweep_runs(out: &Path) -> Vec<PathBuf> {
    ["opac", "td3"]
        .iter()
        .map(|a| out.join(a).join("PointReach-v0").join("seed-0"))
        .collect()
}

#[test]
fn a_sweep_killed_at_random_moments_ends_byte_identical() {
    let s = Scratch::new("faults-sweep");
    let clean = s.path().join("clean");
    let started = Instant::now();
    wait_ok(spawn(&sweep_args(&clean)), "the untouched sweep");
    let untouched = started.elapsed();

    let out = s.path().join("killed");
    let mut rng = ChaCha8Rng::seed_from_u64(KILL_SEED ^ 1);
    let interval = untouched.mul_f64(CHECKPOINT_EVERY as f64 / STEPS as f64);
    for (k, target) in targets(&mut rng, SWEEP_KILLS, STEPS - 2 * CHECKPOINT_EVERY)
        .into_iter()
        .enumerate()
    {
        let mut child = spawn(&sweep_args(&out));
        let deadline = Instant::now() + PATIENCE;
        let slowest = || {
            sweep_runs(&out)
                .iter()
                .map(|d| status_step(d))
                .min()
                .unwrap()
        };
        while slowest() < target {
            assert!(Instant::now() < deadline, "sweep kill {k}: stalled");
            if let Some(status) = child.try_wait().unwrap() {
                panic!("sweep kill {k}: the sweep ended before its kill ({status})");
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        std::thread::sleep(interval.mul_f64(rng.gen_range(0.0..1.0)));
        kill_group(&mut child);
    }
    wait_ok(spawn(&sweep_args(&out)), "the last sweep");
    for (killed, untouched) in sweep_runs(&out).iter().zip(sweep_runs(&clean)) {
        assert!(
            logs(killed) == logs(&untouched),
            "{}: eval.csv or train.csv differ",
            killed.display()
        );
    }
}

#[test]
fn one_trainer_per_run_folder_and_a_killed_ones_lock_is_taken_over() {
    let s = Scratch::new("faults-lock");
    let dir = s.path().join("run");
    let d = dir.to_str().unwrap().to_string();
    let mut live = train_or_resume(&dir);
    let deadline = Instant::now() + PATIENCE;
    while status_step(&dir) < 2 * CHECKPOINT_EVERY {
        assert!(Instant::now() < deadline && live.try_wait().unwrap().is_none());
        std::thread::sleep(Duration::from_millis(2));
    }
    let holder = format!("pid {}", live.id());
    let second = opac(&["train", "--resume", &d, "--quiet"], &[]);
    assert_eq!(second.status.code(), Some(2), "{}", stderr(&second));
    let msg = stderr(&second);
    assert!(
        msg.contains("another trainer") && msg.contains(&holder),
        "{msg}"
    );
    // Replacing a live run is refused too, and leaves it alone.
    let mut args = vec!["train".to_string()];
    args.extend(train_flags());
    args.extend(["--out".into(), d.clone(), "--force".into()]);
    let replace = opac(&args, &[]);
    assert_eq!(replace.status.code(), Some(2), "{}", stderr(&replace));
    assert!(stderr(&replace).contains(&holder), "{}", stderr(&replace));
    assert!(dir.join("checkpoint/meta.json").exists());

    kill_group(&mut live);
    assert!(
        dir.join("train.lock").exists(),
        "the killed trainer's lock file stays"
    );
    wait_ok(train_or_resume(&dir), "the resume after the kill");
    assert!(
        !dir.join("train.lock").exists(),
        "a finished trainer removes its lock"
    );
}

/// Sets `flag` to `value` in `args`, in place where it is there already.
fn set(args: &mut Vec<String>, flag: &str, value: &str) {
    match args.iter().position(|a| a == flag) {
        Some(i) => args[i + 1] = value.to_string(),
        None => args.extend([flag.to_string(), value.to_string()]),
    }
}

#[test]
fn a_configuration_larger_than_the_machine_is_refused_up_front() {
    let s = Scratch::new("faults-memory");
    let dir = s.path().join("run");
    for (what, flags) in [
        ("networks", &["--hidden", "100000000,100000000"][..]),
        ("replay", &["--buffer-size", "100000000000"]),
        ("evaluation", &["--eval-episodes", "100000000000000"]),
        (
            "bias",
            &["--bias-every", "100", "--bias-states", "1000000000000"],
        ),
    ] {
        let mut args = vec!["train".to_string()];
        args.extend(train_flags());
        for pair in flags.chunks(2) {
            set(&mut args, pair[0], pair[1]);
        }
        if what == "replay" {
            set(&mut args, "--steps", "100000000000");
        }
        args.extend(["--out".into(), dir.to_str().unwrap().into()]);
        let o = opac(&args, &[]);
        let msg = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{what}: {msg}");
        assert!(
            msg.contains("needs about") && msg.contains("but this machine has"),
            "{what}: {msg}"
        );
        assert!(
            !msg.contains("panicked") && !msg.contains("backtrace"),
            "{msg}"
        );
        assert!(!dir.exists(), "{what}: wrote {}", dir.display());
    }
    let mut args = vec!["train".to_string()];
    args.extend(train_flags());
    set(&mut args, "--threads", "100000");
    args.extend(["--out".into(), dir.to_str().unwrap().into()]);
    let o = opac(&args, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--threads must be at most 1024"),
        "{}",
        stderr(&o)
    );
}

/// Mounts a tmpfs of `kib` KiB at `at`; `Err` says why it could not.
fn mount_tmpfs(at: &Path, kib: u64) -> Result<(), String> {
    std::fs::create_dir_all(at).map_err(|e| e.to_string())?;
    let o = Command::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs"])
        .arg(at)
        .output()
        .map_err(|e| format!("mount: {e}"))?;
    if !o.status.success() {
        return Err(String::from_utf8_lossy(&o.stderr).trim().to_string());
    }
    Ok(())
}

struct Mounted(PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), &target).unwrap();
        }
    }
}

#[test]
fn a_disk_that_fills_during_a_checkpoint_keeps_the_previous_one() {
    let s = Scratch::new("faults-disk");
    // The networks dominate the checkpoint: a disk of 1.5 checkpoints holds the first
    // one and the logs, not the second beside it.
    let mut flags = train_flags();
    set(&mut flags, "--checkpoint-every", "400");

    let clean = s.path().join("clean");
    let mut args = vec!["train".to_string()];
    args.extend(flags.clone());
    args.extend(["--out".into(), clean.to_str().unwrap().into()]);
    wait_ok(spawn(&args), "the untouched run");
    let ck = std::fs::read_dir(clean.join("checkpoint"))
        .unwrap()
        .flatten()
        .find(|e| e.file_name().to_string_lossy().starts_with("state-"))
        .unwrap();
    let ck_bytes = ck.metadata().unwrap().len();

    let mnt = s.path().join("small-disk");
    if let Err(why) = mount_tmpfs(&mnt, ck_bytes * 3 / 2 / 1024) {
        skips::skipped(
            "faults::a_disk_that_fills_during_a_checkpoint",
            &format!("cannot mount a tmpfs ({why})"),
        );
        return;
    }
    let _mounted = Mounted(mnt.clone());
    let dir = mnt.join("run");
    let mut args = vec!["train".to_string()];
    args.extend(flags);
    args.extend(["--out".into(), dir.to_str().unwrap().into()]);
    let o = opac(&args, &[]);
    let msg = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{msg}");
    assert_eq!(msg.matches("No space left on device").count(), 1, "{msg}");
    assert!(msg.contains("checkpoint/state-"), "{msg}");
    let left: Vec<String> = std::fs::read_dir(dir.join("checkpoint"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect();
    assert!(
        !left.iter().any(|n| n.ends_with(".tmp")),
        "a partial file was left: {left:?}"
    );

    // The previous checkpoint resumes, on a disk with room, to the untouched result.
    let moved = s.path().join("moved");
    copy_dir(&dir, &moved);
    wait_ok(train_or_resume(&moved), "the resume");
    assert!(logs(&moved) == logs(&clean), "eval.csv or train.csv differ");
}
