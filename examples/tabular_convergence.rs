//! Theorem 1, watched: tabular Clipped Triple Q-learning converges to Q*.
//!
//! Run: `cargo run --release --example tabular_convergence` (a few seconds).
//!
//! 1. Build a small random MDP and solve it exactly (value iteration) for Q*.
//! 2. Start three tables Q^A, Q^B, Q^C apart (uniform in [-1, 1], independently).
//! 3. Each step: act epsilon-greedily on the mean of the tables, observe (r, s'), and move
//!    all three tables toward one target, y = r + gamma * mst(Q^A, Q^B, Q^C)(s', a*) with
//!    a* = argmax_a Q^A(s', a), using alpha = 1 / (n(s, a) + 1)^omega.
//! 4. Watch ||Q^i - Q*||_inf and the gaps ||Q^B - Q^A||_inf, ||Q^B - Q^C||_inf shrink.
//! 5. For contrast, the same with a constant alpha (condition (iv) broken).

use opac::progress::Silent;
use opac::tabular::learner::RuleAtGreedy;
use opac::tabular::{
    rng_for, FiniteMdp, Learner, LearnerParams, Schedule, TableInit, Tables, Transition,
};

const STATES: usize = 5;
const ACTIONS: usize = 2;
const GAMMA: f64 = 0.9;
const SEED: u64 = 1;
const STEPS: usize = 1_000_000;
const REPORT_EVERY: usize = 100_000;

fn sup_norm_gap(a: ndarray::ArrayView2<f64>, b: ndarray::ArrayView2<f64>) -> f64 {
    (&a - &b).iter().fold(0.0f64, |m, d| m.max(d.abs()))
}

fn run(schedule: Schedule) -> Result<(), Box<dyn std::error::Error>> {
    println!("step sizes: {}", schedule.describe());
    // 1. P[s, a, s'] ~ Dirichlet(1), r̄(s, a) ~ N(0, 1), reward noise N(0, 1).
    let mdp = FiniteMdp::random(STATES, ACTIONS, GAMMA, 1.0, 1.0, SEED)?;
    // Q* = T Q*, by value iteration to 1e-10 in the sup norm.
    let q_star = mdp.value_iteration(1e-10, &Silent)?.q;

    // 2. Three tables, every entry drawn independently from U[-1, 1].
    let params = LearnerParams {
        epsilon: 0.1,
        schedule,
        init: TableInit::Uniform { half_width: 1.0 },
        maxmin_tables: 3,
        tadd_beta: 0.95,
    };
    let mut rng = rng_for(SEED, 1);
    let mut ctq =
        RuleAtGreedy::clipped_triple_q(Tables::new(&mdp, 3, &params.check()?, &mut rng)?)?;

    println!(
        "{:>9} {:>16} {:>14} {:>14}",
        "step", "max_i |Q^i-Q*|", "|Q^B-Q^A|", "|Q^B-Q^C|"
    );
    let mut s = mdp.sample_start(&mut rng);
    for step in 0..=STEPS {
        if step % REPORT_EVERY == 0 {
            // 4. The theorem: each table -> Q*; the proof: the gaps -> 0.
            let t = &ctq.tables;
            let err = (0..3)
                .map(|i| sup_norm_gap(t.table(i), q_star.view()))
                .fold(0.0, f64::max);
            let gap_ba = sup_norm_gap(t.table(1), t.table(0));
            let gap_bc = sup_norm_gap(t.table(1), t.table(2));
            println!("{step:>9} {err:>16.4} {gap_ba:>14.3e} {gap_bc:>14.3e}");
        }
        if step == STEPS {
            break;
        }
        // 3. a ~ epsilon-greedy(mean_i Q^i(s, .)).
        let a = ctq.act(s, &mut rng);
        // s' ~ P(. | s, a), r ~ r̄(s, a) + N(0, 1).
        let s_next = mdp.sample_next(s, a, &mut rng);
        let r = mdp.sample_reward(s, a, &mut rng);
        // y = r + gamma mst(Q^A, Q^B, Q^C)(s', argmax Q^A(s', .));
        // Q^i(s, a) += alpha_n(s, a) (y - Q^i(s, a)) for i = A, B, C.
        ctq.update(
            &Transition {
                s_tm1: s,
                a_tm1: a,
                r_t: r,
                s_t: s_next,
                terminal_t: false,
            },
            &mut rng,
        );
        s = s_next;
    }
    println!();
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Robbins-Monro: sum alpha = inf, sum alpha^2 < inf. Errors fall toward 0.
    run(Schedule::robbins_monro(0.8)?)?;
    // 5. Constant alpha: sum alpha^2 = inf. The gaps still vanish (all tables share one
    // target), but the error stalls at a noise floor of order sqrt(alpha).
    run(Schedule::constant(0.1)?)?;
    Ok(())
}
