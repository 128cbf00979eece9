//! Updates per second of the tabular learners on a 50-state, 5-action random MDP
//! (the goal: at least 10 million Clipped Triple Q updates a second on one core).
//!
//! Two measurements per learner:
//! - `step`: the whole loop of one environment step (behaviour action, `s'` and `r` drawn
//!   from the MDP, one update), as `opac tabular` runs it;
//! - `update`: the update alone, on transitions drawn beforehand.
//!
//! Run: `cargo bench --bench tabular`. Each iteration does `STEPS` steps, so the
//! reported throughput (elements/s) is updates per second.

use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use opac::tabular::learner::{DoubleQ, MaxminQ, QLearning, RuleAtGreedy};
use opac::tabular::{
    rng_for, FiniteMdp, Learner, LearnerParams, Schedule, TableInit, Tables, Transition,
};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;

const STATES: usize = 50;
const ACTIONS: usize = 5;
const STEPS: usize = 100_000;

fn mdp() -> FiniteMdp {
    FiniteMdp::random(STATES, ACTIONS, 0.9, 1.0, 1.0, 7).expect("valid MDP")
}

fn params() -> LearnerParams {
    LearnerParams {
        epsilon: 0.1,
        schedule: Schedule::robbins_monro(0.8).expect("valid omega"),
        init: TableInit::Uniform { half_width: 1.0 },
        maxmin_tables: 3,
        tadd_beta: 0.95,
    }
}

fn tables(mdp: &FiniteMdp, m: usize, rng: &mut ChaCha8Rng) -> Tables {
    let params = params().check().expect("valid parameters");
    Tables::new(mdp, m, &params, rng).expect("valid parameters")
}

/// `STEPS` environment steps with `learner`, returning the last state (so nothing is
/// optimised away).
fn run_steps<L: Learner>(learner: &mut L, mdp: &FiniteMdp, rng: &mut ChaCha8Rng) -> usize {
    let mut s = mdp.sample_start(rng);
    for _ in 0..STEPS {
        let a = learner.act(s, rng);
        let s_t = mdp.sample_next(s, a, rng);
        let r_t = mdp.sample_reward(s, a, rng);
        learner.update(
            &Transition {
                s_tm1: s,
                a_tm1: a,
                r_t,
                s_t,
                terminal_t: false,
            },
            rng,
        );
        s = s_t;
    }
    s
}

fn transitions(mdp: &FiniteMdp) -> Vec<Transition> {
    let mut rng = rng_for(11, 0);
    let mut s = mdp.sample_start(&mut rng);
    (0..STEPS)
        .map(|_| {
            let a = rand::Rng::gen_range(&mut rng, 0..ACTIONS);
            let s_t = mdp.sample_next(s, a, &mut rng);
            let t = Transition {
                s_tm1: s,
                a_tm1: a,
                r_t: mdp.sample_reward(s, a, &mut rng),
                s_t,
                terminal_t: false,
            };
            s = s_t;
            t
        })
        .collect()
}

macro_rules! bench_learner {
    ($group:expr, $mdp:expr, $trans:expr, $name:expr, $make:expr) => {{
        let mdp = $mdp;
        $group.bench_function(concat!($name, "/step"), |b| {
            b.iter_batched_ref(
                || {
                    let mut rng = rng_for(3, 1);
                    let l = $make(&mut rng);
                    (l, rng)
                },
                |(l, rng)| black_box(run_steps(l, mdp, rng)),
                BatchSize::LargeInput,
            )
        });
        $group.bench_function(concat!($name, "/update"), |b| {
            b.iter_batched_ref(
                || {
                    let mut rng = rng_for(3, 1);
                    let l = $make(&mut rng);
                    (l, rng)
                },
                |(l, rng)| {
                    for t in $trans.iter() {
                        black_box(l.update(t, rng));
                    }
                },
                BatchSize::LargeInput,
            )
        });
    }};
}

fn bench(c: &mut Criterion) {
    let mdp = mdp();
    let trans = transitions(&mdp);
    let mut group = c.benchmark_group("tabular_50x5");
    group.throughput(Throughput::Elements(STEPS as u64));
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(3));
    group.warm_up_time(Duration::from_secs(1));
    bench_learner!(
        group,
        &mdp,
        trans,
        "clipped_triple_q",
        |rng: &mut ChaCha8Rng| {
            RuleAtGreedy::clipped_triple_q(tables(&mdp, 3, rng)).expect("valid")
        }
    );
    bench_learner!(
        group,
        &mdp,
        trans,
        "clipped_triple_q_one_table",
        |rng: &mut ChaCha8Rng| {
            RuleAtGreedy::clipped_triple_q_one_table(tables(&mdp, 3, rng)).expect("valid")
        }
    );
    bench_learner!(group, &mdp, trans, "q_learning", |rng: &mut ChaCha8Rng| {
        QLearning {
            tables: tables(&mdp, 1, rng),
        }
    });
    bench_learner!(group, &mdp, trans, "double_q", |rng: &mut ChaCha8Rng| {
        DoubleQ {
            tables: tables(&mdp, 2, rng),
        }
    });
    bench_learner!(group, &mdp, trans, "maxmin_q", |rng: &mut ChaCha8Rng| {
        MaxminQ::new(tables(&mdp, 3, rng)).expect("valid")
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
