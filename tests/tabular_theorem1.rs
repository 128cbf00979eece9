//! Theorem 1 (paper Sec. 6.1, proof in A.1), watched on small random MDPs: Clipped
//! Triple Q-learning with Robbins-Monro step sizes drives every table to `Q*`, and the
//! gaps between its tables to zero; a constant step size (which breaks condition (iv))
//! does not converge.
//!
//! Fixed design, stated once: random MDPs with 4 states, 2 actions, gamma 0.9,
//! Dirichlet(1) transitions, N(0, 1) reward means and N(0, 1) reward noise (MDP seeds
//! 1, 2, 3); three runs each (run streams 1..=3 of the MDP seed); epsilon-greedy (0.1)
//! on the mean of the tables; tables drawn uniformly in [-1, 1]; `omega = 0.8`.
//! Tolerances were set from a pilot run of these same runs, at about twice the largest
//! error it showed (pilot, after 10^6 steps: all-tables Clipped Triple Q at most 0.102;
//! one-table variant at most 0.384 against its 0.5; constant alpha at least 0.348 after
//! 2.5 x 10^5 steps).

use opac::progress::Silent;
use opac::tabular::{
    run_learner, ExperimentConfig, FiniteMdp, LearnerKind, LearnerParams, Schedule, TableInit,
};

const MDP_SEEDS: [u64; 3] = [1, 2, 3];
const RUNS_PER_MDP: usize = 3;
const STEPS: usize = 1_000_000;
/// `max_i ||Q^i_T - Q*||_inf` must end below this, on every run.
const TOLERANCE: f64 = 0.2;
/// `max_{i<j} ||Q^i_T - Q^j_T||_inf` must end below this, on every run.
const GAP_TOLERANCE: f64 = 1e-6;

fn config(kind: LearnerKind, schedule: Schedule, seed: u64) -> ExperimentConfig {
    ExperimentConfig {
        steps: STEPS,
        seeds: RUNS_PER_MDP,
        base_seed: seed,
        checkpoints: 10,
        learners: vec![kind],
        params: LearnerParams {
            epsilon: 0.1,
            schedule,
            init: TableInit::Uniform { half_width: 1.0 },
            maxmin_tables: 3,
            tadd_beta: 0.95,
        },
    }
}

fn mdp(seed: u64) -> FiniteMdp {
    FiniteMdp::random(4, 2, 0.9, 1.0, 1.0, seed).unwrap()
}

#[test]
fn clipped_triple_q_converges_to_q_star_and_its_tables_merge() {
    let rm = Schedule::robbins_monro(0.8).unwrap();
    for seed in MDP_SEEDS {
        let mdp = mdp(seed);
        let q_star = mdp.value_iteration(1e-10, &Silent).unwrap().q;
        let cfg = config(LearnerKind::ClippedTripleQ, rm.clone(), seed)
            .check()
            .unwrap();
        for k in 0..RUNS_PER_MDP {
            let trace =
                run_learner(&mdp, &q_star, LearnerKind::ClippedTripleQ, &cfg, k, &Silent).unwrap();
            let first = trace.points.first().unwrap();
            let last = trace.points.last().unwrap();
            assert_eq!(last.step, STEPS);
            assert!(
                last.worst_table_inf_error < TOLERANCE,
                "MDP {seed} run {k}: max_i ||Q^i - Q*|| = {} after {STEPS} steps",
                last.worst_table_inf_error
            );
            // The tables started apart (uniform in [-1, 1]) ...
            assert!(first.gap_ba > 0.1 && first.gap_bc > 0.1);
            // ... and end equal to within 1e-6: Delta^BA and Delta^BC of the proof -> 0.
            assert!(
                last.gap_max < GAP_TOLERANCE,
                "MDP {seed} run {k}: gap {}",
                last.gap_max
            );
            // The error shrinks along the way (checkpoints every 10^5 steps).
            let mid = &trace.points[trace.points.len() / 2];
            assert!(last.inf_error < mid.inf_error && mid.inf_error < first.inf_error);
        }
    }
}

/// The one-table-a-step variant also converges (each table gets a third of the
/// updates, so more slowly), and its gaps shrink, but not geometrically: after 10^6
/// steps they are still of the order of the noise.
#[test]
fn clipped_triple_q_one_table_converges_more_slowly() {
    let rm = Schedule::robbins_monro(0.8).unwrap();
    let seed = MDP_SEEDS[0];
    let mdp = mdp(seed);
    let q_star = mdp.value_iteration(1e-10, &Silent).unwrap().q;
    let cfg = config(LearnerKind::ClippedTripleQOneTable, rm, seed)
        .check()
        .unwrap();
    for k in 0..RUNS_PER_MDP {
        let trace = run_learner(
            &mdp,
            &q_star,
            LearnerKind::ClippedTripleQOneTable,
            &cfg,
            k,
            &Silent,
        )
        .unwrap();
        let first = trace.points.first().unwrap();
        let last = trace.points.last().unwrap();
        assert!(
            last.worst_table_inf_error < 2.5 * TOLERANCE,
            "run {k}: {}",
            last.worst_table_inf_error
        );
        assert!(last.inf_error < first.inf_error / 5.0);
        assert!(last.gap_max < first.gap_max / 3.0);
        assert!(
            last.gap_max > GAP_TOLERANCE,
            "one-table gaps do not collapse geometrically"
        );
    }
}

/// Condition (iv) matters: with a constant alpha = 0.1 the estimates keep fluctuating,
/// and on every run the final error stays above the tolerance the Robbins-Monro runs
/// meet.
#[test]
fn constant_step_size_does_not_converge() {
    let constant = Schedule::constant(0.1).unwrap();
    for seed in MDP_SEEDS {
        let mdp = mdp(seed);
        let q_star = mdp.value_iteration(1e-10, &Silent).unwrap().q;
        let cfg = ExperimentConfig {
            steps: STEPS / 4,
            ..config(LearnerKind::ClippedTripleQ, constant.clone(), seed)
        }
        .check()
        .unwrap();
        for k in 0..RUNS_PER_MDP {
            let trace =
                run_learner(&mdp, &q_star, LearnerKind::ClippedTripleQ, &cfg, k, &Silent).unwrap();
            let last = trace.points.last().unwrap();
            assert!(
                last.inf_error > TOLERANCE,
                "MDP {seed} run {k}: constant alpha reached {}",
                last.inf_error
            );
        }
    }
}
