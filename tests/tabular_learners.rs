//! One update of each learner on hand-set tables, checked against the value computed
//! by hand from its definition; the step-size schedules; the proof's gap identity; the
//! behaviour policy; parameter errors.

use approx::assert_abs_diff_eq;
use ndarray::{Array2, Array3};
use opac::tabular::learner::{DoubleQ, MaxminQ, QLearning, RuleAtGreedy};
use opac::tabular::{
    make_learner, rng_for, FiniteMdp, Learner, LearnerKind, LearnerParams, RewardNoise, Schedule,
    StartState, TableInit, Tables, TabularError, Transition,
};

const GAMMA: f64 = 0.9;
const OMEGA: f64 = 0.8;

/// Two states, three actions; the dynamics do not matter for single updates.
fn mdp() -> FiniteMdp {
    FiniteMdp::new(
        Array3::from_elem((2, 3, 2), 0.5),
        Array2::zeros((2, 3)),
        Array2::from_elem((2, 3), RewardNoise::None),
        vec![false, false],
        GAMMA,
        StartState::Uniform,
    )
    .unwrap()
}

fn params() -> LearnerParams {
    LearnerParams {
        epsilon: 0.1,
        schedule: Schedule::robbins_monro(OMEGA).unwrap(),
        init: TableInit::Zeros,
        maxmin_tables: 3,
        tadd_beta: 0.95,
    }
}

/// Tables with `Q^i(1, a) = next[i][a]` and `Q^i(0, 0) = here[i]`.
fn tables(next: &[[f64; 3]], here: &[f64]) -> Tables {
    let mut t = Tables::new(
        &mdp(),
        next.len(),
        &params().check().unwrap(),
        &mut rng_for(0, 0),
    )
    .unwrap();
    for (i, row) in next.iter().enumerate() {
        for (a, &v) in row.iter().enumerate() {
            t.q_mut()[[1, a, i]] = v;
        }
        t.q_mut()[[0, 0, i]] = here[i];
    }
    t
}

const T: Transition = Transition {
    s_tm1: 0,
    a_tm1: 0,
    r_t: 1.0,
    s_t: 1,
    terminal_t: false,
};

/// The first update of an entry uses `alpha = 1 / 2^omega`.
fn alpha1() -> f64 {
    2f64.powf(-OMEGA)
}

// Next-state values of tables A, B, C: argmax of A is action 1; the mean of the tables
// (and B alone) would pick action 2, so a learner using the wrong table for a* is caught.
const NEXT: [[f64; 3]; 3] = [[1.0, 5.0, 2.0], [0.0, 3.0, 100.0], [0.0, 4.0, -1.0]];
const HERE: [f64; 3] = [0.5, -0.5, 2.0];

#[test]
fn clipped_triple_q_moves_all_tables_toward_the_mst_at_argmax_of_a() {
    let mut l = RuleAtGreedy::clipped_triple_q(tables(&NEXT, &HERE)).unwrap();
    let info = l.update(&T, &mut rng_for(1, 1));
    // a* = argmax Q^A(1, .) = 1; mst(5, 3, 4) = (3 + 4) / 2 = 3.5; y = 1 + 0.9 * 3.5.
    let y = 1.0 + GAMMA * 3.5;
    assert_abs_diff_eq!(info.target, y, epsilon = 1e-12);
    assert_eq!(info.table, None);
    for (i, &q0) in HERE.iter().enumerate() {
        assert_abs_diff_eq!(
            l.tables.q()[[0, 0, i]],
            q0 + alpha1() * (y - q0),
            epsilon = 1e-12
        );
        assert_eq!(l.tables.counts()[[0, 0, i]], 1);
    }
}

#[test]
fn clipped_triple_q_one_table_moves_only_the_chosen_table() {
    let mut seen = [false; 3];
    for seed in 0..40 {
        let mut l = RuleAtGreedy::clipped_triple_q_one_table(tables(&NEXT, &HERE)).unwrap();
        let info = l.update(&T, &mut rng_for(seed, 1));
        let i = info.table.expect("one table");
        seen[i] = true;
        // a* = argmax Q^i(1, .): A -> 1, B -> 2, C -> 1.
        let v = match i {
            0 | 2 => 3.5,            // mst(5, 3, 4)
            1 => (-1.0 + 2.0) / 2.0, // mst(2, 100, -1)
            _ => unreachable!(),
        };
        let y = 1.0 + GAMMA * v;
        assert_abs_diff_eq!(info.target, y, epsilon = 1e-12);
        for (j, &q0) in HERE.iter().enumerate() {
            let expected = if j == i { q0 + alpha1() * (y - q0) } else { q0 };
            assert_abs_diff_eq!(l.tables.q()[[0, 0, j]], expected, epsilon = 1e-12);
        }
    }
    assert_eq!(seen, [true; 3], "every table gets picked");
}

#[test]
fn clipped_double_q_uses_the_min_of_both_at_argmax_of_a() {
    let next = [NEXT[0], NEXT[1]];
    let mut l = RuleAtGreedy::clipped_double_q(tables(&next, &HERE[..2])).unwrap();
    let info = l.update(&T, &mut rng_for(1, 1));
    // a* = 1; min(5, 3) = 3.
    let y = 1.0 + GAMMA * 3.0;
    assert_abs_diff_eq!(info.target, y, epsilon = 1e-12);
    for (i, &q0) in HERE[..2].iter().enumerate() {
        assert_abs_diff_eq!(
            l.tables.q()[[0, 0, i]],
            q0 + alpha1() * (y - q0),
            epsilon = 1e-12
        );
    }
}

#[test]
fn tadd_weights_the_min_of_a_b_against_c() {
    let mut l = RuleAtGreedy::tadd(tables(&NEXT, &HERE), 0.95).unwrap();
    let info = l.update(&T, &mut rng_for(1, 1));
    // a* = 1; 0.95 * min(5, 3) + 0.05 * 4.
    let y = 1.0 + GAMMA * (0.95 * 3.0 + 0.05 * 4.0);
    assert_abs_diff_eq!(info.target, y, epsilon = 1e-12);
    assert_abs_diff_eq!(
        l.tables.q()[[0, 0, 2]],
        2.0 + alpha1() * (y - 2.0),
        epsilon = 1e-12
    );
}

#[test]
fn q_learning_uses_the_max() {
    let mut l = QLearning {
        tables: tables(&NEXT[..1], &HERE[..1]),
    };
    let info = l.update(&T, &mut rng_for(1, 1));
    assert_abs_diff_eq!(info.target, 1.0 + GAMMA * 5.0, epsilon = 1e-12);
    // At a terminal next state there is no bootstrap.
    let info = l.update(
        &Transition {
            terminal_t: true,
            ..T
        },
        &mut rng_for(1, 1),
    );
    assert_abs_diff_eq!(info.target, 1.0, epsilon = 1e-12);
    // Second update of (0, 0): alpha = 1 / 3^omega.
    assert_abs_diff_eq!(info.alpha, 3f64.powf(-OMEGA), epsilon = 1e-15);
}

#[test]
fn double_q_evaluates_the_other_tables_argmax() {
    let next = [NEXT[0], NEXT[1]];
    let mut seen = [false; 2];
    for seed in 0..20 {
        let mut l = DoubleQ {
            tables: tables(&next, &HERE[..2]),
        };
        let info = l.update(&T, &mut rng_for(seed, 1));
        let i = info.table.unwrap();
        seen[i] = true;
        // i = A: a* = 1, Q^B(1, 1) = 3; i = B: a* = 2, Q^A(1, 2) = 2.
        let v = if i == 0 { 3.0 } else { 2.0 };
        let y = 1.0 + GAMMA * v;
        assert_abs_diff_eq!(info.target, y, epsilon = 1e-12);
        // The table that chose a* moves toward y; the one that evaluated it stays.
        let q0 = HERE[i];
        assert_abs_diff_eq!(
            l.tables.q()[[0, 0, i]],
            q0 + alpha1() * (y - q0),
            epsilon = 1e-12
        );
        assert_eq!(l.tables.counts()[[0, 0, i]], 1);
        assert_eq!(l.tables.q()[[0, 0, 1 - i]], HERE[1 - i]);
        assert_eq!(l.tables.counts()[[0, 0, 1 - i]], 0);
    }
    assert_eq!(seen, [true, true]);
}

// Next-state values for Maxmin, chosen so that its target differs from every other
// rule's: the min over tables per action is [0, 1, 2], whose max (2, at action 2) is
// neither the clipped rule at argmax Q^A (min(5, 1, 4) = 1, at action 1), nor the mst
// there (mst(5, 1, 4) = 4), nor the max of any one table (5, 100, 4).
const MAXMIN_NEXT: [[f64; 3]; 3] = [[1.0, 5.0, 2.0], [0.0, 1.0, 100.0], [0.0, 4.0, 3.0]];

#[test]
fn maxmin_takes_the_max_over_actions_of_the_min_over_tables() {
    let mut seen = [false; 3];
    for seed in 0..40 {
        let mut l = MaxminQ::new(tables(&MAXMIN_NEXT, &HERE)).unwrap();
        let info = l.update(&T, &mut rng_for(seed, 1));
        // max_a min_k Q^k(1, a) = max(0, 1, 2) = 2.
        let y = 1.0 + GAMMA * 2.0;
        assert_abs_diff_eq!(info.target, y, epsilon = 1e-12);
        // One table, drawn uniformly, moves toward y; the others stay.
        let i = info.table.unwrap();
        seen[i] = true;
        for (j, &q0) in HERE.iter().enumerate() {
            let expected = if j == i { q0 + alpha1() * (y - q0) } else { q0 };
            assert_abs_diff_eq!(l.tables.q()[[0, 0, j]], expected, epsilon = 1e-12);
            assert_eq!(l.tables.counts()[[0, 0, j]], u32::from(j == i));
        }
    }
    assert_eq!(seen, [true; 3], "every table gets picked");
}

// The next state's values come from its own row of the table: large values in another
// state's row, or the max at the row's first action, must not move the target.
#[test]
fn targets_read_only_the_next_states_row() {
    let mut t = tables(&MAXMIN_NEXT, &HERE);
    for a in 1..3 {
        for i in 0..3 {
            t.q_mut()[[0, a, i]] = 100.0;
        }
    }
    let mut l = MaxminQ::new(t).unwrap();
    let info = l.update(&T, &mut rng_for(1, 1));
    assert_abs_diff_eq!(info.target, 1.0 + GAMMA * 2.0, epsilon = 1e-12);
    let mut t = tables(&[[9.0, 5.0, 2.0]], &HERE[..1]);
    for a in 1..3 {
        t.q_mut()[[0, a, 0]] = 100.0;
    }
    let mut l = QLearning { tables: t };
    let info = l.update(&T, &mut rng_for(1, 1));
    assert_abs_diff_eq!(info.target, 1.0 + GAMMA * 9.0, epsilon = 1e-12);
}

/// Draws and seed of the tie-breaking check below.
const TIE_DRAWS: usize = 6000;
const TIE_SEED: u64 = 77;

// argmax breaks ties uniformly at random among the tied actions only: each of three
// tied actions within 5 standard errors (0.0061) of 1/3 over 6,000 seeded draws, two
// tied ones of 1/2, and the strictly largest always.
#[test]
fn greedy_breaks_ties_uniformly() {
    let next = [[2.0, 2.0, 2.0], [3.0, 3.0, 1.0], [0.0, 4.0, 1.0]];
    let t = tables(&next, &HERE);
    let mut rng = rng_for(TIE_SEED, 0);
    for (i, tied) in [(0, vec![0, 1, 2]), (1, vec![0, 1]), (2, vec![1])] {
        let mut seen = [0usize; 3];
        for _ in 0..TIE_DRAWS {
            seen[t.greedy(i, 1, &mut rng)] += 1;
        }
        let p = 1.0 / tied.len() as f64;
        let se = (p * (1.0 - p) / TIE_DRAWS as f64).sqrt();
        for (a, &count) in seen.iter().enumerate() {
            let want = if tied.contains(&a) { p } else { 0.0 };
            let share = count as f64 / TIE_DRAWS as f64;
            assert!((share - want).abs() <= 5.0 * se, "table {i}: {seen:?}");
        }
    }
}

#[test]
fn schedules_follow_their_formulas_and_validate() {
    let rm = Schedule::robbins_monro(0.75).unwrap();
    for n in [1u32, 2, 10, 65_535, 65_536, 1_000_000] {
        assert_abs_diff_eq!(rm.alpha(n), (n as f64 + 1.0).powf(-0.75), epsilon = 1e-15);
    }
    assert_eq!(Schedule::robbins_monro(1.0).unwrap().alpha(3), 0.25);
    assert_eq!(Schedule::constant(0.1).unwrap().alpha(1_000), 0.1);
}

#[test]
fn omega_outside_half_open_interval_is_refused() {
    for omega in [0.5, 0.3, 1.01, 0.0, -1.0, f64::NAN] {
        assert!(
            matches!(
                Schedule::robbins_monro(omega),
                Err(TabularError::OmegaOutOfRange(_))
            ),
            "omega {omega}"
        );
    }
    assert!(Schedule::robbins_monro(0.500001).is_ok());
}

#[test]
fn negative_or_too_large_alpha_is_refused() {
    for alpha in [-0.1, 0.0, 1.5, f64::NAN] {
        assert!(
            matches!(
                Schedule::constant(alpha),
                Err(TabularError::AlphaOutOfRange(_))
            ),
            "alpha {alpha}"
        );
    }
    let err = Schedule::constant(-0.1).unwrap_err();
    assert!(err.to_string().contains("alpha"));
}

#[test]
fn unknown_learner_names_are_refused() {
    assert_eq!(
        LearnerKind::parse_list("q_learning,clipped_triple_q").unwrap(),
        vec![LearnerKind::QLearning, LearnerKind::ClippedTripleQ]
    );
    let err = LearnerKind::parse_list("q_learning,triple_q").unwrap_err();
    assert_eq!(err, TabularError::UnknownLearner("triple_q".into()));
    assert!(err.to_string().contains("clipped_triple_q"));
    assert_eq!(
        LearnerKind::parse_list(" , "),
        Err(TabularError::NoLearners)
    );
    for k in LearnerKind::ALL {
        assert_eq!(k.name().parse::<LearnerKind>().unwrap(), k);
        assert_eq!(k.to_string(), k.name());
    }
}

// Each bound of the initial values on its own: finite, and at most MAX_INIT in size.
#[test]
fn initial_values_are_checked_at_their_bounds() {
    use opac::tabular::learner::MAX_INIT;
    for ok in [0.0, -3.5, MAX_INIT, -MAX_INIT] {
        assert!(TableInit::Constant(ok).check().is_ok(), "{ok}");
        assert!(
            TableInit::Uniform {
                half_width: ok.abs()
            }
            .check()
            .is_ok(),
            "{ok}"
        );
    }
    for bad in [
        f64::NAN,
        f64::INFINITY,
        -f64::INFINITY,
        2.0 * MAX_INIT,
        -2.0 * MAX_INIT,
    ] {
        assert!(
            matches!(
                TableInit::Constant(bad).check(),
                Err(TabularError::BadInit(_))
            ),
            "{bad}"
        );
    }
    assert!(TableInit::Zeros.check().is_ok());
}

// The schedules' descriptions, as the tabular report prints them.
#[test]
fn schedules_describe_their_formula() {
    assert_eq!(
        Schedule::robbins_monro(0.8).unwrap().describe(),
        "1/(n+1)^0.8"
    );
    assert_eq!(Schedule::constant(0.1).unwrap().describe(), "constant 0.1");
}

#[test]
fn bad_learner_parameters_are_refused() {
    let mdp = mdp();
    let mut rng = rng_for(0, 1);
    let with = |f: &dyn Fn(&mut LearnerParams)| {
        let mut p = params();
        f(&mut p);
        p.check().err()
    };
    assert!(matches!(
        with(&|p| p.epsilon = 1.5),
        Some(TabularError::EpsilonOutOfRange(_))
    ));
    assert!(matches!(
        with(&|p| p.init = TableInit::Uniform { half_width: -1.0 }),
        Some(TabularError::BadInit(_))
    ));
    assert!(matches!(
        with(&|p| p.maxmin_tables = 0),
        Some(TabularError::MaxminTables(0))
    ));
    assert!(matches!(
        with(&|p| p.tadd_beta = 2.0),
        Some(TabularError::Target(_))
    ));
    assert!(make_learner(
        LearnerKind::MaxminQ,
        &mdp,
        &params().check().unwrap(),
        &mut rng
    )
    .is_ok());
}

/// The proof's key step (A.1): all three tables move toward the same `y` with the same
/// step size, so at every `(s, a)` the gap obeys
/// `Delta^BC_{n} = (1 - alpha_n) Delta^BC_{n-1}`, i.e.
/// `Delta^BC_n = Delta^BC_0 prod_{k=1..n} (1 - alpha_k)`, and the same for `Delta^BA`.
/// Checked exactly after 5 000 steps on a random MDP, for both schedules.
#[test]
fn gaps_of_clipped_triple_q_contract_by_one_minus_alpha_per_visit() {
    let mdp = FiniteMdp::random(5, 3, 0.9, 1.0, 1.0, 3).unwrap();
    for schedule in [
        Schedule::robbins_monro(0.7).unwrap(),
        Schedule::constant(0.05).unwrap(),
    ] {
        let p = LearnerParams {
            init: TableInit::Uniform { half_width: 1.0 },
            schedule: schedule.clone(),
            ..params()
        };
        let mut rng = rng_for(8, 1);
        let mut l = RuleAtGreedy::clipped_triple_q(
            Tables::new(&mdp, 3, &p.check().unwrap(), &mut rng).unwrap(),
        )
        .unwrap();
        let q0 = l.tables.q().clone();
        let mut s = mdp.sample_start(&mut rng);
        for _ in 0..5_000 {
            let a = l.act(s, &mut rng);
            let s_t = mdp.sample_next(s, a, &mut rng);
            let r_t = mdp.sample_reward(s, a, &mut rng);
            l.update(
                &Transition {
                    s_tm1: s,
                    a_tm1: a,
                    r_t,
                    s_t,
                    terminal_t: false,
                },
                &mut rng,
            );
            s = s_t;
        }
        let q = l.tables.q();
        for s in 0..5 {
            for a in 0..3 {
                let n = l.tables.counts()[[s, a, 0]];
                assert!(n > 0, "every pair visited");
                let shrink: f64 = (1..=n).map(|k| 1.0 - schedule.alpha(k)).product();
                for (i, j) in [(1, 0), (1, 2)] {
                    let gap0 = q0[[s, a, i]] - q0[[s, a, j]];
                    let gap = q[[s, a, i]] - q[[s, a, j]];
                    assert_abs_diff_eq!(gap, gap0 * shrink, epsilon = 1e-12);
                }
            }
        }
    }
}

/// The behaviour policy is epsilon-greedy on the *mean* of the tables: with epsilon = 0
/// it picks the action whose mean is largest even when no single table ranks it first.
#[test]
fn behaviour_policy_is_greedy_on_the_mean_of_the_tables() {
    // Action 0: values (3, 3, -10), mean -4/3; action 1: (2, 2, 2), mean 2; action 2: (0, 0, 0).
    let mut t = tables(
        &[[3.0, 2.0, 0.0], [3.0, 2.0, 0.0], [-10.0, 2.0, 0.0]],
        &[0.0; 3],
    );
    let mut p = params();
    p.epsilon = 0.0;
    let mut t0 = Tables::new(&mdp(), 3, &p.check().unwrap(), &mut rng_for(0, 0)).unwrap();
    t0.q_mut().assign(t.q());
    let mut rng = rng_for(2, 1);
    for _ in 0..100 {
        assert_eq!(t0.act(1, &mut rng), 1);
    }
    // With epsilon = 1 every action shows up.
    let mut p = params();
    p.epsilon = 1.0;
    let mut t1 = Tables::new(&mdp(), 3, &p.check().unwrap(), &mut rng_for(0, 0)).unwrap();
    t1.q_mut().assign(t.q_mut());
    let mut seen = [0usize; 3];
    for _ in 0..300 {
        seen[t1.act(1, &mut rng)] += 1;
    }
    assert!(seen.iter().all(|&c| c > 50), "{seen:?}");
    // With epsilon = 0.3 the greedy action's share is 1 - 0.3 + 0.3 / 3 = 0.8: within
    // 5 standard errors (0.0028 each) of 20,000 seeded draws; exploring always, or never,
    // is 0.47 or 0.2 away.
    const DRAWS: usize = 20_000;
    let mut p = params();
    p.epsilon = 0.3;
    let mut t3 = Tables::new(&mdp(), 3, &p.check().unwrap(), &mut rng_for(0, 0)).unwrap();
    t3.q_mut().assign(t.q());
    let greedy = (0..DRAWS).filter(|_| t3.act(1, &mut rng) == 1).count() as f64 / DRAWS as f64;
    let se = (0.8f64 * 0.2 / DRAWS as f64).sqrt();
    assert!((greedy - 0.8).abs() < 5.0 * se, "greedy share {greedy}");
}
