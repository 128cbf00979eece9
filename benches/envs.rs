//! The cost of `Env::step` against the bare physics it wraps.
//!
//! For each task, `bare/<task>` is `ctrl <- action`, `frame_skip` calls of `mj_step` and
//! `mj_rnePostConstraint` on the same model; `env/<task>` is `MujocoEnv::step` (checks,
//! observation, reward terms, info, clock). Both replay the same fixed actions from the
//! same state, restored every `EPISODE` steps, so they integrate identical trajectories.
//! After the criterion runs, the wrapper's overhead `env / bare - 1` is measured in
//! interleaved pairs and printed (the goal is under 5%).
//!
//!     cargo bench --bench envs

use criterion::{black_box, criterion_group, Criterion};
use opac::envs::mujoco::{BarePhysics, MujocoEnv, Task};
use opac::envs::{Env, PhysState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Steps between restores of the start state.
const EPISODE: usize = 200;
const ACTION_SEED: u64 = 5;

fn actions(env: &MujocoEnv) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(ACTION_SEED);
    let spec = env.spec();
    (0..EPISODE)
        .map(|_| {
            (0..spec.act_dim)
                .map(|i| rng.gen_range(spec.act_low[i]..spec.act_high[i]))
                .collect()
        })
        .collect()
}

fn bench_tasks(c: &mut Criterion) {
    let mut group = c.benchmark_group("step");
    for task in Task::ALL {
        let mut env = MujocoEnv::new(task).unwrap();
        let mut obs = vec![0.0; task.obs_dim()];
        env.reset(Some(0), &mut obs);
        let start: PhysState = env.state().unwrap();
        let actions = actions(&env);

        let mut bare = BarePhysics::new(task).unwrap();
        bare.restore(&start);
        let mut t = 0;
        group.bench_function(format!("bare/{}", task.name()), |b| {
            b.iter(|| {
                if t == EPISODE {
                    bare.restore(&start);
                    t = 0;
                }
                bare.step(black_box(&actions[t]));
                t += 1;
            })
        });

        env.set_state(&start, &mut obs).unwrap();
        let mut t = 0;
        group.bench_function(format!("env/{}", task.name()), |b| {
            b.iter(|| {
                if t == EPISODE {
                    env.set_state(&start, &mut obs).unwrap();
                    env.set_elapsed_steps(0);
                    t = 0;
                }
                let step = env.step(black_box(&actions[t]), &mut obs).unwrap();
                t += 1;
                black_box(step.reward)
            })
        });
    }
    group.finish();
}

/// Rounds of the paired comparison, each one episode of `EPISODE` steps.
const PAIRED_ROUNDS: usize = 20;

/// The overhead, measured in pairs: the bare loop and `MujocoEnv::step` run the same
/// episode in lockstep (which goes first alternates), every step timed on both, for
/// `PAIRED_ROUNDS` episodes. Step `t` integrates the same state in every round, so the
/// minimum over rounds of its time is its cost undisturbed by the other load of a shared
/// machine (which moves criterion's separate runs by more than the overhead itself); the
/// overhead is the ratio of the summed minima. Returns (bare, env) in ns a step and the
/// overhead.
fn paired_overhead(task: Task) -> (f64, f64, f64) {
    use std::time::Instant;
    let mut env = MujocoEnv::new(task).unwrap();
    let mut obs = vec![0.0; task.obs_dim()];
    env.reset(Some(0), &mut obs);
    let start = env.state().unwrap();
    let actions = actions(&env);
    let mut bare = BarePhysics::new(task).unwrap();
    let mut bare_min = vec![f64::INFINITY; EPISODE];
    let mut env_min = vec![f64::INFINITY; EPISODE];
    for _ in 0..PAIRED_ROUNDS {
        bare.restore(&start);
        env.set_state(&start, &mut obs).unwrap();
        env.set_elapsed_steps(0);
        for (t, a) in actions.iter().enumerate() {
            let time_bare = |bare: &mut BarePhysics| {
                let t0 = Instant::now();
                bare.step(black_box(a));
                t0.elapsed().as_secs_f64()
            };
            let time_env = |env: &mut MujocoEnv, obs: &mut [f64]| {
                let t0 = Instant::now();
                black_box(env.step(black_box(a), obs).unwrap().reward);
                t0.elapsed().as_secs_f64()
            };
            let (b, e) = if t % 2 == 0 {
                let b = time_bare(&mut bare);
                (b, time_env(&mut env, &mut obs))
            } else {
                let e = time_env(&mut env, &mut obs);
                (time_bare(&mut bare), e)
            };
            bare_min[t] = bare_min[t].min(b);
            env_min[t] = env_min[t].min(e);
        }
        // Both integrated the same trajectory, bit for bit.
        assert_eq!(
            Some(bare.state()),
            env.state(),
            "{}: trajectories differ",
            task.name()
        );
    }
    let (b, e): (f64, f64) = (bare_min.iter().sum(), env_min.iter().sum());
    (
        1e9 * b / EPISODE as f64,
        1e9 * e / EPISODE as f64,
        e / b - 1.0,
    )
}

fn report_overhead() {
    println!(
        "\nwrapper overhead, lockstep pairs (sum over {EPISODE} steps of the fastest of {PAIRED_ROUNDS} rounds; env / bare - 1):"
    );
    for task in Task::ALL {
        let (bare, env, overhead) = paired_overhead(task);
        println!(
            "  {:<20} bare {:>8.1} us/step  env {:>8.1} us/step  overhead {:>+6.2}%",
            task.name(),
            bare / 1e3,
            env / 1e3,
            100.0 * overhead
        );
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(30)
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(3));
    targets = bench_tasks
}

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    report_overhead();
}
