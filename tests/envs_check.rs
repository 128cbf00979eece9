//! A user's own task and observer: `envs::check` names each broken promise of the `Env`
//! interface, one faulty task per promise, and the trainer refuses such a task before
//! writing anything; a sound registered task trains, stops, resumes exactly and evaluates
//! through the library like a built-in one; a run in memory writes nothing and tells a
//! user's own observer of every episode, log window, evaluation and checkpoint.

use opac::agents::run::collect::EpisodeEnd;
use opac::agents::run::observe::{ObserveError, Observer};
use opac::agents::run::trainer::{evaluate_run, RunOptions, TrainError, Trainer};
use opac::config::{Algo, RunConfig, Spec};
use opac::envs::toy::PointReach;
use opac::envs::{self, CheckError, Env, EnvError, EnvSpec, PhysState, Step};
use opac::progress::Silent;
use opac::run_folder::TrainRow;
use std::path::PathBuf;

/// One broken promise.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    EmptyName,
    NoObservation,
    BoundsPerEntry,
    BoundsOrder,
    NoTimeLimit,
    UnwrittenEntry,
    NanObservation,
    NanReward,
    RefusesActions,
    ClockStopped,
    TruncatedEarly,
    RunsPastLimit,
    Unseeded,
    StateObservation,
    StateIgnored,
}

/// PointReach with one fault.
struct Faulty {
    inner: PointReach,
    spec: EnvSpec,
    fault: Fault,
    resets: u64,
    elapsed: usize,
}

impl Faulty {
    fn new(fault: Fault) -> Faulty {
        let inner = PointReach::named("Faulty-v0");
        let mut spec = inner.spec().clone();
        match fault {
            Fault::EmptyName => spec.name.clear(),
            Fault::NoObservation => spec.obs_dim = 0,
            Fault::BoundsPerEntry => {
                let _ = spec.act_low.pop();
            }
            Fault::BoundsOrder => spec.act_low[1] = spec.act_high[1],
            Fault::NoTimeLimit => spec.max_episode_steps = 0,
            _ => {}
        }
        Faulty {
            inner,
            spec,
            fault,
            resets: 0,
            elapsed: 0,
        }
    }
}

impl Env for Faulty {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) {
        self.resets += 1;
        self.elapsed = 0;
        let seed = match self.fault {
            Fault::Unseeded => seed.map(|s| s + self.resets),
            _ => seed,
        };
        let mut full = [0.0; 4];
        self.inner.reset(seed, &mut full);
        let n = if self.fault == Fault::UnwrittenEntry {
            3
        } else {
            4
        };
        obs[..n].copy_from_slice(&full[..n]);
    }

    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, EnvError> {
        if self.fault == Fault::RefusesActions && self.elapsed == 2 {
            return Err(EnvError::Backend("out of fuel".into()));
        }
        let mut s = self.inner.step(action, obs)?;
        self.elapsed += 1;
        match self.fault {
            Fault::NanObservation if self.elapsed == 3 => obs[1] = f64::NAN,
            Fault::NanReward if self.elapsed == 4 => s.reward = f64::INFINITY,
            Fault::TruncatedEarly if self.elapsed == 5 => s.truncated = true,
            Fault::RunsPastLimit => {
                s.truncated = false;
                s.terminated = false;
            }
            _ => {}
        }
        Ok(s)
    }

    fn state(&self) -> Option<PhysState> {
        self.inner.state()
    }

    fn set_state(&mut self, state: &PhysState, obs: &mut [f64]) -> Result<(), EnvError> {
        match self.fault {
            Fault::StateIgnored => {
                obs.copy_from_slice(&[0.0; 4]);
                Ok(())
            }
            _ => {
                self.inner.set_state(state, obs)?;
                if self.fault == Fault::StateObservation {
                    obs[0] += 1e-9;
                }
                Ok(())
            }
        }
    }

    fn elapsed_steps(&self) -> usize {
        match self.fault {
            Fault::ClockStopped => 0,
            _ => self.inner.elapsed_steps(),
        }
    }

    fn set_elapsed_steps(&mut self, steps: usize) {
        self.elapsed = steps;
        self.inner.set_elapsed_steps(steps);
    }
}

#[test]
fn each_broken_promise_is_named() {
    let cases: [(Fault, &str); 15] = [
        (Fault::EmptyName, "has an empty name"),
        (Fault::NoObservation, "obs_dim 0"),
        (Fault::BoundsPerEntry, "1 lower and 2 upper action bounds"),
        (Fault::BoundsOrder, "bounds action entry 1 by [1, 1]"),
        (Fault::NoTimeLimit, "max_episode_steps 0"),
        (
            Fault::UnwrittenEntry,
            "observation entry 3 is NaN after reset",
        ),
        (
            Fault::NanObservation,
            "observation entry 1 is NaN after step 3",
        ),
        (Fault::NanReward, "the reward of step 4 is inf"),
        (
            Fault::RefusesActions,
            "step 3 refused an action inside the bounds: out of fuel",
        ),
        (Fault::ClockStopped, "elapsed_steps is 0 after 1 steps"),
        (
            Fault::TruncatedEarly,
            "step 5 is truncated before the limit",
        ),
        (
            Fault::RunsPastLimit,
            "step 50 reaches the limit but is neither truncated nor terminated",
        ),
        (Fault::Unseeded, "gave another observation at step 0"),
        (Fault::StateObservation, "writes the observation"),
        (Fault::StateIgnored, "set_state of a state saved after"),
    ];
    for (fault, needle) in cases {
        let err = envs::check(&mut Faulty::new(fault)).expect_err(&format!("{fault:?} passed"));
        let text = err.to_string();
        assert!(text.contains(needle), "{fault:?}: {text}");
        let variant_fits = match fault {
            Fault::EmptyName
            | Fault::NoObservation
            | Fault::BoundsPerEntry
            | Fault::BoundsOrder
            | Fault::NoTimeLimit => matches!(err, CheckError::Spec { .. }),
            Fault::UnwrittenEntry | Fault::NanObservation => {
                matches!(err, CheckError::Observation { .. })
            }
            Fault::NanReward => matches!(err, CheckError::Reward { .. }),
            Fault::RefusesActions => matches!(err, CheckError::Step { .. }),
            Fault::ClockStopped | Fault::TruncatedEarly | Fault::RunsPastLimit => {
                matches!(err, CheckError::TimeLimit { .. })
            }
            Fault::Unseeded => matches!(err, CheckError::NotDeterministic { .. }),
            Fault::StateObservation | Fault::StateIgnored => {
                matches!(err, CheckError::StateRoundTrip { .. })
            }
        };
        assert!(variant_fits, "{fault:?}: {err:?}");
    }
    envs::check(&mut PointReach::named("Sound-v0")).unwrap();
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("opac-envs-check-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small(env: &str, steps: usize) -> RunConfig {
    let mut spec = Spec::preset(Algo::Opac);
    spec.hidden = vec![16, 16];
    spec.batch_size = 32;
    spec.random_steps = 200;
    let mut cfg = RunConfig::new(env, spec, 5, steps);
    cfg.eval_every = 200;
    cfg.eval_episodes = 3;
    cfg.checkpoint_every = 300;
    cfg.log_every = 100;
    cfg
}

#[test]
fn the_trainer_refuses_a_task_that_fails_the_check_before_writing_anything() {
    envs::register("FaultyReach-v0", || {
        Ok(Box::new(Faulty::new(Fault::NanReward)) as Box<dyn Env>)
    })
    .unwrap();
    let out = tmp("refused");
    match Trainer::create(small("FaultyReach-v0", 400), &out, false) {
        Err(TrainError::TaskCheck(CheckError::Reward { step: 4, .. })) => {}
        Err(e) => panic!("another error: {e}"),
        Ok(_) => panic!("a faulty task was trained"),
    }
    assert!(!out.exists(), "wrote {}", out.display());
}

#[test]
fn a_registered_task_trains_stops_resumes_exactly_and_evaluates() {
    envs::register("MyReach-v0", || {
        Ok(Box::new(PointReach::named("MyReach-v0")) as Box<dyn Env>)
    })
    .unwrap();
    let (full, cut) = (tmp("full"), tmp("cut"));
    let quiet = RunOptions::default();
    Trainer::create(small("MyReach-v0", 900), &full, false)
        .unwrap()
        .run(&quiet)
        .unwrap();
    let stop = RunOptions {
        stop_after: Some(550),
    };
    Trainer::create(small("MyReach-v0", 900), &cut, false)
        .unwrap()
        .run(&stop)
        .unwrap();
    let last = Trainer::resume(&cut).unwrap().run(&quiet).unwrap().unwrap();
    for f in ["eval.csv", "train.csv"] {
        let a = std::fs::read_to_string(full.join(f)).unwrap();
        assert_eq!(a, std::fs::read_to_string(cut.join(f)).unwrap(), "{f}");
    }
    let (step, again) = evaluate_run(&cut, 3, None, &Silent).unwrap();
    assert_eq!(step, 900);
    assert_eq!(
        again, last,
        "the saved policy evaluates as the run's last evaluation"
    );
    std::fs::remove_dir_all(&full).unwrap();
    std::fs::remove_dir_all(&cut).unwrap();
}

/// What a user's observer heard, in order.
#[derive(Default)]
struct Heard {
    episodes: Vec<(usize, usize)>,
    train: Vec<u64>,
    evals: Vec<usize>,
    checkpoints: Vec<usize>,
}

struct Recorder(std::rc::Rc<std::cell::RefCell<Heard>>);

impl Observer for Recorder {
    fn episode(&mut self, step: usize, e: &EpisodeEnd) -> Result<(), ObserveError> {
        assert!(e.ret.is_finite() && e.length >= 1 && e.length <= 50);
        self.0.borrow_mut().episodes.push((step, e.length));
        Ok(())
    }
    fn train(&mut self, row: &TrainRow, steps_per_second: f64) -> Result<(), ObserveError> {
        assert!(row.critic_loss.is_finite() && steps_per_second > 0.0);
        self.0.borrow_mut().train.push(row.step);
        Ok(())
    }
    fn eval(&mut self, step: usize, _: &opac::config::EvalStats) -> Result<(), ObserveError> {
        self.0.borrow_mut().evals.push(step);
        Ok(())
    }
    fn checkpoint(&mut self, step: usize) -> Result<(), ObserveError> {
        self.0.borrow_mut().checkpoints.push(step);
        Ok(())
    }
}

#[test]
fn a_run_in_memory_writes_nothing_and_tells_a_users_observer_everything() {
    let heard = std::rc::Rc::new(std::cell::RefCell::new(Heard::default()));
    let mut t = Trainer::in_memory(small("PointReach-v0", 600)).unwrap();
    t.observe(Box::new(Recorder(heard.clone())));
    let before: Vec<_> = std::fs::read_dir(".")
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    t.run(&RunOptions::default()).unwrap();
    let after: Vec<_> = std::fs::read_dir(".")
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(before.len(), after.len(), "a run in memory wrote {after:?}");
    let h = heard.borrow();
    assert_eq!(h.evals, [200, 400, 600]);
    assert_eq!(h.checkpoints, [300, 600]);
    // Updates start with the first full batch (32 transitions), so every window from
    // step 100 on has some.
    assert_eq!(h.train, [100, 200, 300, 400, 500, 600]);
    // Each episode ends after its length in steps: the ends are the running sums.
    let mut end = 0;
    for &(step, length) in &h.episodes {
        end += length;
        assert_eq!(step, end);
    }
    assert!(
        h.episodes.len() >= 12,
        "{} episodes of at most 50 steps",
        h.episodes.len()
    );
}

/// The toy task with `state`/`set_state` left to the trait's defaults: it saves nothing.
struct Stateless(PointReach);

impl Env for Stateless {
    fn spec(&self) -> &EnvSpec {
        self.0.spec()
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f64]) {
        self.0.reset(seed, obs)
    }
    fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, EnvError> {
        self.0.step(action, obs)
    }
    fn elapsed_steps(&self) -> usize {
        self.0.elapsed_steps()
    }
    fn set_elapsed_steps(&mut self, steps: usize) {
        self.0.set_elapsed_steps(steps)
    }
}

fn register_stateless() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        envs::register("StatelessReach-v0", || {
            Ok(Box::new(Stateless(PointReach::named("StatelessReach-v0"))) as Box<dyn Env>)
        })
        .unwrap()
    });
}

#[test]
fn a_task_without_state_refuses_stored_states_and_the_bias_measurement() {
    register_stateless();
    let mut env = Stateless(PointReach::named("StatelessReach-v0"));
    envs::check(&mut env).unwrap();
    let refused = env.set_state(
        &PhysState {
            qpos: vec![0.0; 4],
            qvel: vec![],
        },
        &mut [0.0; 4],
    );
    assert!(
        matches!(refused, Err(EnvError::NoState { .. })),
        "{refused:?}"
    );
    let mut stored = small("StatelessReach-v0", 400);
    stored.store_states = true;
    let mut bias = stored.clone();
    bias.bias = Some(opac::config::BiasConfig::new(200));
    for (what, cfg) in [("store_states", stored), ("bias", bias)] {
        let out = tmp(&format!("stateless-{what}"));
        match Trainer::create(cfg, &out, false) {
            Err(e @ TrainError::TaskSavesNoState { .. }) => {
                assert!(e.to_string().contains("saves no physics state"), "{e}")
            }
            Err(e) => panic!("{what}: another error: {e}"),
            Ok(_) => panic!("{what}: a task without state was given stored states"),
        }
        assert!(!out.exists(), "{what}: wrote {}", out.display());
    }
}

#[test]
fn a_task_without_state_resumes_by_restarting_the_interrupted_episode_and_says_so() {
    register_stateless();
    let out = tmp("stateless-resume");
    // Stopped at 450, it resumes from the checkpoint of step 300, which holds no physics
    // state: the episode under way there starts again from its reset.
    Trainer::create(small("StatelessReach-v0", 900), &out, false)
        .unwrap()
        .run(&RunOptions {
            stop_after: Some(450),
        })
        .unwrap();
    let mut resumed = Trainer::resume(&out).unwrap();
    assert_eq!(resumed.step(), 300);
    resumed.run(&RunOptions::default()).unwrap();
    let status = opac::run_folder::Status::read(&out).unwrap().unwrap();
    assert_eq!(status.step, 900);
    assert_eq!(status.episode_restarts, vec![300]);
    let text = std::fs::read_to_string(out.join(opac::run_folder::STATUS)).unwrap();
    assert!(text.contains(r#""episode_restarts":[300]"#), "{text}");
    // A task that saves its state continues its episode: nothing is recorded.
    let kept = tmp("stateful-resume");
    Trainer::create(small(opac::envs::toy::NAME, 900), &kept, false)
        .unwrap()
        .run(&RunOptions {
            stop_after: Some(450),
        })
        .unwrap();
    Trainer::resume(&kept)
        .unwrap()
        .run(&RunOptions::default())
        .unwrap();
    let kept_status = opac::run_folder::Status::read(&kept).unwrap().unwrap();
    assert!(kept_status.episode_restarts.is_empty());
    std::fs::remove_dir_all(&out).unwrap();
    std::fs::remove_dir_all(&kept).unwrap();
}

#[test]
fn creating_a_run_checks_its_task_once() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static MADE: AtomicUsize = AtomicUsize::new(0);
    envs::register("CountedReach-v0", || {
        MADE.fetch_add(1, Ordering::SeqCst);
        Ok(Box::new(PointReach::named("CountedReach-v0")) as Box<dyn Env>)
    })
    .unwrap();
    let out = tmp("counted");
    let trainer = Trainer::create(small("CountedReach-v0", 300), &out, false).unwrap();
    // One copy for the check (and its memory estimate), one to train on, one to
    // evaluate on.
    assert_eq!(MADE.load(Ordering::SeqCst), 3);
    drop(trainer);
    std::fs::remove_dir_all(&out).unwrap();
}
