//! The bias ordering on the maximization-bias MDP (Sutton and Barto, Example 6.7).
//!
//! Design, stated once: 10 actions in B, gamma 0.99; `N_RUNS` runs of 600 steps (at least
//! 300 episodes) per learner from base seed `SEED`; epsilon-greedy (0.1) on the mean of
//! the tables; step sizes `1/(n+1)^0.8`; tables uniform in [-0.1, 0.1] per entry.
//! Bias is measured where the maximization bias lives, at `(A, left)`:
//! `b = Qbar(A, left) - Q*(A, left)`, averaged per run over the checkpoints at steps
//! 25, 50, ..., 150 (the early phase, where Q-learning's overestimation peaks), then over
//! runs. Comparisons are one-sided at `Z` standard errors (about 99.9% confidence each).
//!
//! What the evidence says (and what the issue expected otherwise, see the report and
//! `theory/errata.md`): Q-learning overestimates and takes left far more often than the
//! optimal 5%. The clipped learners in the form Theorem 1 analyses — every table moved
//! toward one shared target — do **not** remove that bias: their tables collapse onto
//! one another (the gap shrinks by `1 - alpha` at every visit, see
//! `tests/tabular_learners.rs`), after which `min`/`mst`/`tadd` of equal values is the
//! value itself and the update is Q-learning's. Clipped Double Q, Clipped Triple Q and
//! TADD (all tables) overestimate by more than 80% of Q-learning's bias and cannot be
//! told apart from each other (CTQ is at or above CDQ and below Q-learning, the expected
//! order, but the CTQ-CDQ difference is within the noise). The one-table-a-step Clipped
//! Triple Q, whose tables see independent noise, does remove most of the bias, and sits
//! between Double Q and Q-learning.
//!
//! Measured (this test's design, printed with `--nocapture`): bias(A, left) Q-learning
//! +0.295, Clipped Double Q +0.253, Clipped Triple Q +0.258, TADD +0.254, one-table
//! Clipped Triple Q +0.053, Double Q +0.021 (SE about 0.002); left in episodes 1-100:
//! 79%, 61%, 62%, 61%, 14%, 15% (optimal 5%).

use opac::progress::Silent;
use opac::tabular::mdp::{MAX_BIAS_A, MAX_BIAS_LEFT};
use opac::tabular::{
    run_experiment, ExperimentConfig, FiniteMdp, LearnerKind, LearnerParams, RunTrace, Schedule,
    TableInit,
};

const N_RUNS: usize = 2_000;
const SEED: u64 = 0;
const STEPS: usize = 600;
const Z: f64 = 3.0;
/// Checkpoints every 25 steps; the early window is checkpoints 1..=6 (steps 25..=150).
const CHECKPOINTS: usize = STEPS / 25;
const EARLY: std::ops::RangeInclusive<usize> = 1..=6;
/// Episodes over which the left fraction is averaged.
const EPISODES: std::ops::Range<usize> = 0..100;

struct Summary {
    name: &'static str,
    bias: f64,
    se: f64,
    left: f64,
}

fn summarize(traces: &[RunTrace], q_star_left: f64) -> Summary {
    let per_run: Vec<f64> = traces
        .iter()
        .map(|t| {
            EARLY
                .map(|j| t.points[j].q_mean[[MAX_BIAS_A, MAX_BIAS_LEFT]] - q_star_left)
                .sum::<f64>()
                / EARLY.count() as f64
        })
        .collect();
    let n = per_run.len() as f64;
    let bias = per_run.iter().sum::<f64>() / n;
    let var = per_run.iter().map(|b| (b - bias).powi(2)).sum::<f64>() / (n - 1.0);
    let left = traces
        .iter()
        .map(|t| {
            t.episode_first_actions[EPISODES]
                .iter()
                .filter(|&&a| a == MAX_BIAS_LEFT)
                .count() as f64
                / EPISODES.len() as f64
        })
        .sum::<f64>()
        / n;
    Summary {
        name: traces[0].kind.name(),
        bias,
        se: (var / n).sqrt(),
        left,
    }
}

/// `a` is larger than `b` by more than `Z` standard errors of the difference.
fn clearly_above(a: &Summary, b: &Summary) -> bool {
    a.bias - b.bias > Z * (a.se.powi(2) + b.se.powi(2)).sqrt()
}

#[test]
fn bias_ordering_on_the_maximization_bias_mdp() {
    let mdp = FiniteMdp::max_bias(10, 0.99).unwrap();
    let q_star = mdp.value_iteration(1e-10, &Silent).unwrap().q;
    let learners = vec![
        LearnerKind::QLearning,
        LearnerKind::DoubleQ,
        LearnerKind::ClippedDoubleQ,
        LearnerKind::ClippedTripleQ,
        LearnerKind::ClippedTripleQOneTable,
        LearnerKind::Tadd,
    ];
    let cfg = ExperimentConfig {
        steps: STEPS,
        seeds: N_RUNS,
        base_seed: SEED,
        checkpoints: CHECKPOINTS,
        learners: learners.clone(),
        params: LearnerParams {
            epsilon: 0.1,
            schedule: Schedule::robbins_monro(0.8).unwrap(),
            init: TableInit::Uniform { half_width: 0.1 },
            maxmin_tables: 3,
            tadd_beta: 0.95,
        },
    };
    let (_, traces) = run_experiment(&mdp, &q_star, &cfg.check().unwrap(), &Silent).unwrap();
    let s: Vec<Summary> = traces
        .iter()
        .map(|t| summarize(t, q_star[[MAX_BIAS_A, MAX_BIAS_LEFT]]))
        .collect();
    for x in &s {
        println!(
            "{:<28} bias(A, left) {:+.4} ± {:.4} (SE)   left in episodes 1-100: {:.1}%",
            x.name,
            x.bias,
            x.se,
            100.0 * x.left
        );
    }
    let [ql, dq, cdq, ctq, ctq1, tadd] = &s[..] else {
        unreachable!()
    };
    let optimal_left = 0.1 / 2.0;

    // Q-learning overestimates Q(A, left) and takes left far more than epsilon/2.
    assert!(ql.bias > Z * ql.se, "Q-learning bias {}", ql.bias);
    assert!(ql.left > 6.0 * optimal_left, "Q-learning left {}", ql.left);

    // Finding 1: the all-tables clipped learners (the theorem's form) overestimate too,
    // by at least 80% of Q-learning's bias, and take left far more than optimal.
    for x in [cdq, ctq, tadd] {
        assert!(x.bias > Z * x.se, "{} bias {}", x.name, x.bias);
        assert!(
            x.bias > 0.8 * ql.bias,
            "{} bias {} vs Q {}",
            x.name,
            x.bias,
            ql.bias
        );
        assert!(x.left > 5.0 * optimal_left, "{} left {}", x.name, x.left);
    }
    // Finding 2: they do remove a little of it (the tables start apart): Clipped Triple
    // Q (all tables) sits clearly below Q-learning and not clearly below Clipped Double
    // Q, which is the expected order, but the CTQ-CDQ difference is within the noise
    // and under a tenth of Q-learning's bias.
    assert!(clearly_above(ql, ctq), "Q {} vs CTQ {}", ql.bias, ctq.bias);
    assert!(clearly_above(ql, cdq), "Q {} vs CDQ {}", ql.bias, cdq.bias);
    assert!(
        !clearly_above(cdq, ctq),
        "CDQ {} vs CTQ {}",
        cdq.bias,
        ctq.bias
    );
    assert!(
        (ctq.bias - cdq.bias).abs() < 0.1 * ql.bias,
        "CTQ {} vs CDQ {}",
        ctq.bias,
        cdq.bias
    );

    // Finding 3: one table a step, Clipped Triple Q removes most of the bias and sits
    // strictly between Double Q and Q-learning.
    assert!(
        clearly_above(ql, ctq1),
        "Q {} vs CTQ-1 {}",
        ql.bias,
        ctq1.bias
    );
    assert!(ctq1.bias < 0.5 * ql.bias);
    assert!(
        clearly_above(ctq1, dq),
        "CTQ-1 {} vs DQ {}",
        ctq1.bias,
        dq.bias
    );
    assert!(ctq1.left < 0.5 * ql.left, "CTQ-1 left {}", ctq1.left);
    // ... and it also sits below the all-tables Clipped Triple Q.
    assert!(clearly_above(ctq, ctq1));
}
