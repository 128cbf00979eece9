//! The custom-task example's Pendulum-v1 (examples/custom_task/pendulum.rs) against
//! Gymnasium's own: tests/fixtures/pendulum/gymnasium.json holds four episodes of
//! gymnasium 1.4.0's `Pendulum-v1` (scripts/record-pendulum.sh), each from its
//! `reset(seed)` state with recorded torques, some beyond the bound. Started from the same
//! state, ours gives the same float32 observations, flags and states bit for bit (the same
//! operations in the same order, and the same libm), and the same rewards to one unit in
//! the last place: Gymnasium squares with C's `pow`, which rounds `x ** 2` one unit away
//! from the exact `x * x` now and then (1 of the 800 rewards here). The crate's checker
//! passes it.

#[path = "../examples/custom_task/pendulum.rs"]
mod pendulum;

use opac::envs::{self, Env, PhysState};
use pendulum::Pendulum;
use serde::Deserialize;

#[derive(Deserialize)]
struct Fixture {
    gymnasium: String,
    max_episode_steps: usize,
    episodes: Vec<Episode>,
}

#[derive(Deserialize)]
struct Episode {
    seed: u64,
    state: [f64; 2],
    steps: Vec<Transition>,
}

#[derive(Deserialize)]
struct Transition {
    action: f64,
    obs: [f64; 3],
    reward: f64,
    terminated: bool,
    truncated: bool,
    state: [f64; 2],
}

fn fixture() -> Fixture {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/pendulum/gymnasium.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn start(state: [f64; 2]) -> PhysState {
    PhysState {
        qpos: vec![state[0]],
        qvel: vec![state[1]],
    }
}

#[test]
fn gymnasiums_recorded_episodes_replay_to_the_last_bit() {
    let f = fixture();
    assert_eq!(f.gymnasium, "1.4.0");
    assert_eq!(f.episodes.len(), 4);
    let mut env = Pendulum::new();
    assert_eq!(env.spec().max_episode_steps, f.max_episode_steps);
    let mut obs = [0.0; 3];
    let (mut clipped_torques, mut top_speed, mut wrapped) = (0, 0.0f64, false);
    let mut rounded_apart = 0;
    for e in &f.episodes {
        env.set_state(&start(e.state), &mut obs).unwrap();
        env.set_elapsed_steps(0);
        assert_eq!(e.steps.len(), f.max_episode_steps, "seed {}", e.seed);
        for (t, want) in e.steps.iter().enumerate() {
            let step = env.step(&[want.action], &mut obs).unwrap();
            let at = format!("seed {} step {}", e.seed, t + 1);
            assert_eq!(obs, want.obs, "{at}: observation");
            let ulp = f64::EPSILON * want.reward.abs();
            assert!(
                (step.reward - want.reward).abs() <= ulp,
                "{at}: reward {} against {}",
                step.reward,
                want.reward
            );
            rounded_apart += usize::from(step.reward != want.reward);
            assert_eq!(
                (step.terminated, step.truncated),
                (want.terminated, want.truncated),
                "{at}"
            );
            let s = env.state().unwrap();
            assert_eq!([s.qpos[0], s.qvel[0]], want.state, "{at}: state");
            clipped_torques += usize::from(want.action.abs() > 2.0);
            top_speed = top_speed.max(want.state[1].abs());
            wrapped |= want.state[0].abs() > std::f64::consts::PI;
        }
    }
    // The recording reaches both clips and the angle's wrap, so each is checked.
    assert!(clipped_torques > 0 && top_speed == 8.0 && wrapped);
    assert!(
        rounded_apart <= 1,
        "{rounded_apart} rewards differ in the last place"
    );
}

#[test]
fn the_checker_passes_it_and_a_seed_repeats_its_start() {
    envs::check(&mut Pendulum::new()).unwrap();
    let (mut a, mut b) = (Pendulum::new(), Pendulum::new());
    let (mut oa, mut ob) = ([0.0; 3], [0.0; 3]);
    a.reset(Some(5), &mut oa);
    b.reset(Some(5), &mut ob);
    assert_eq!((oa, a.state()), (ob, b.state()));
    let s = a.state().unwrap();
    assert!(s.qpos[0].abs() <= std::f64::consts::PI && s.qvel[0].abs() <= 1.0);
}
