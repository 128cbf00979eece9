//! Bad input to the environments: each case gives its typed error and
//! leaves the simulation as it was. "As it was" is checked twice: the saved state and the
//! clock are unchanged, and the next good step agrees bit for bit with a twin
//! environment that never saw the bad call (which also covers state that `state()` does
//! not show, such as MuJoCo's solver warm start).

use opac::envs::{make, Env, EnvError, PhysState, Step, TASKS};

/// A twin pair on the same task, both reset with the same seed and stepped a few times.
fn twins(task: &str) -> (Box<dyn Env>, Box<dyn Env>, Vec<f64>) {
    let mut a = make(task).unwrap();
    let mut b = make(task).unwrap();
    let mut obs = vec![0.0; a.spec().obs_dim];
    a.reset(Some(7), &mut obs);
    b.reset(Some(7), &mut obs);
    let action = good_action(a.as_ref());
    for _ in 0..3 {
        a.step(&action, &mut obs).unwrap();
        b.step(&action, &mut obs).unwrap();
    }
    (a, b, action)
}

fn good_action(env: &dyn Env) -> Vec<f64> {
    let spec = env.spec();
    (0..spec.act_dim)
        .map(|i| 0.3 * spec.act_high[i] * if i % 2 == 0 { 1.0 } else { -1.0 })
        .collect()
}

/// Asserts that a refused call left `a` where its twin `b` is.
fn assert_untouched(task: &str, case: &str, a: &mut dyn Env, b: &mut dyn Env, action: &[f64]) {
    assert_eq!(a.state(), b.state(), "{task} {case}: state changed");
    assert_eq!(a.elapsed_steps(), b.elapsed_steps(), "{task} {case}: clock");
    let mut obs_a = vec![0.0; a.spec().obs_dim];
    let mut obs_b = obs_a.clone();
    let step_a: Step = a.step(action, &mut obs_a).unwrap();
    let step_b: Step = b.step(action, &mut obs_b).unwrap();
    assert_eq!(obs_a, obs_b, "{task} {case}: next observation differs");
    assert_eq!(step_a, step_b, "{task} {case}: next step differs");
}

#[test]
fn unknown_task_lists_the_known_ones() {
    let err = make("Hopper-v2").err().expect("v2 is not ours");
    let message = err.to_string();
    assert!(matches!(err, EnvError::UnknownTask { .. }));
    assert!(message.contains("Hopper-v2"), "{message}");
    for task in TASKS {
        assert!(message.contains(task), "{message} lacks {task}");
    }
}

#[test]
fn wrong_action_length_is_refused_and_changes_nothing() {
    for task in TASKS {
        let (mut a, mut b, action) = twins(task);
        let want_len = action.len();
        for len in [0, want_len - 1, want_len + 1] {
            let bad = vec![0.1; len];
            let mut obs = vec![0.0; a.spec().obs_dim];
            let got = a.step(&bad, &mut obs).unwrap_err();
            let want = EnvError::ActionLength {
                got: len,
                want: want_len,
            };
            assert_eq!(got, want, "{task}");
            assert_untouched(task, "action length", a.as_mut(), b.as_mut(), &action);
        }
    }
}

#[test]
fn non_finite_actions_are_refused_and_change_nothing() {
    for task in TASKS {
        let (mut a, mut b, action) = twins(task);
        for value in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut bad = action.clone();
            let index = bad.len() - 1;
            bad[index] = value;
            let mut obs = vec![0.0; a.spec().obs_dim];
            let got = a.step(&bad, &mut obs).unwrap_err();
            // NaN != NaN, so the error is compared by its parts.
            assert!(got.to_string().contains("not finite"), "{got}");
            match got {
                EnvError::NonFiniteAction { index: i, value: v } => {
                    assert_eq!(i, index);
                    assert!(v.is_nan() == value.is_nan() && (v.is_nan() || v == value));
                }
                other => panic!("{task}: {other:?}"),
            }
            assert_untouched(task, "non-finite action", a.as_mut(), b.as_mut(), &action);
        }
    }
}

#[test]
fn wrong_state_lengths_are_refused_and_change_nothing() {
    for task in TASKS {
        let (mut a, mut b, action) = twins(task);
        let good = a.state().unwrap();
        let (nq, nv) = (good.qpos.len(), good.qvel.len());
        let cases = [
            (
                "qpos",
                good.qpos[..nq - 1].to_vec(),
                good.qvel.clone(),
                nq - 1,
                nq,
            ),
            (
                "qpos",
                [good.qpos.clone(), vec![0.0]].concat(),
                good.qvel.clone(),
                nq + 1,
                nq,
            ),
            (
                "qvel",
                good.qpos.clone(),
                good.qvel[..nv - 1].to_vec(),
                nv - 1,
                nv,
            ),
            ("qvel", good.qpos.clone(), Vec::new(), 0, nv),
        ];
        for (what, qpos, qvel, got_len, want_len) in cases {
            let mut obs = vec![0.0; a.spec().obs_dim];
            let obs_before = obs.clone();
            let got = a
                .set_state(&PhysState { qpos, qvel }, &mut obs)
                .unwrap_err();
            assert_eq!(obs, obs_before, "{task}: observation buffer written");
            let want = EnvError::StateLength {
                what,
                got: got_len,
                want: want_len,
            };
            assert_eq!(got, want, "{task}");
            assert_untouched(task, "state length", a.as_mut(), b.as_mut(), &action);
        }
    }
}

#[test]
fn non_finite_states_are_refused_and_change_nothing() {
    for task in TASKS {
        let (mut a, mut b, action) = twins(task);
        let good = a.state().unwrap();
        let mut bad_pos = good.clone();
        bad_pos.qpos[1] = f64::NAN;
        let mut bad_vel = good.clone();
        bad_vel.qvel[0] = f64::INFINITY;
        for (state, what, index) in [(bad_pos, "qpos", 1), (bad_vel, "qvel", 0)] {
            let mut obs = vec![0.0; a.spec().obs_dim];
            let got = a.set_state(&state, &mut obs).unwrap_err();
            let want = EnvError::NonFiniteState { what, index };
            assert_eq!(got, want, "{task}");
            assert_untouched(task, "non-finite state", a.as_mut(), b.as_mut(), &action);
        }
    }
}

#[test]
fn step_before_reset_is_refused() {
    for task in TASKS {
        let mut env = make(task).unwrap();
        let action = good_action(env.as_ref());
        let before = env.state().unwrap();
        let mut obs = vec![0.0; env.spec().obs_dim];
        assert_eq!(env.step(&action, &mut obs).unwrap_err(), EnvError::NotReset);
        assert_eq!(env.state().unwrap(), before);
        assert_eq!(env.elapsed_steps(), 0);
    }
}
