//! Finite MDPs: validation (one test per violation), exact solutions against hand-solved
//! values, the generators, and the O(1) transition sampler against `P`.

use approx::assert_abs_diff_eq;
use ndarray::{array, Array2, Array3};
use opac::progress::Silent;
use opac::tabular::mdp::{MAX_BIAS_A, MAX_BIAS_LEFT, MAX_BIAS_RIGHT, SOLVER_TOLERANCE};
use opac::tabular::{rng_for, FiniteMdp, RewardNoise, StartState, TabularError};

/// The hand-solved two-state MDP (gamma = 1/2).
///
/// - state 0, action 0: stay in 0, reward 1/2; action 1: to 1 w.p. 0.8, stay w.p. 0.2, reward 0;
/// - state 1, action 0: stay in 1, reward 2; action 1: to 0, reward 0.
///
/// By hand: `V*(1) = 2 / (1 - 1/2) = 4`; in state 0, action 1 is optimal:
/// `x = 0.5 (0.8 * 4 + 0.2 x)`, so `x = 16/9`; then `Q*(0, 0) = 1/2 + x/2 = 25/18`,
/// `Q*(1, 1) = x/2 = 8/9`, `Q*(1, 0) = 2 + 4/2 = 4`.
fn two_state() -> FiniteMdp {
    let mut p = Array3::zeros((2, 2, 2));
    p[[0, 0, 0]] = 1.0;
    p[[0, 1, 1]] = 0.8;
    p[[0, 1, 0]] = 0.2;
    p[[1, 0, 1]] = 1.0;
    p[[1, 1, 0]] = 1.0;
    let r = array![[0.5, 0.0], [2.0, 0.0]];
    FiniteMdp::new(
        p,
        r,
        Array2::from_elem((2, 2), RewardNoise::None),
        vec![false, false],
        0.5,
        StartState::Fixed(0),
    )
    .unwrap()
}

#[test]
fn value_iteration_matches_the_hand_solved_two_state_mdp() {
    let sol = two_state().value_iteration(1e-12, &Silent).unwrap();
    let expected = array![[25.0 / 18.0, 16.0 / 9.0], [4.0, 8.0 / 9.0]];
    for (q, e) in sol.q.iter().zip(expected.iter()) {
        assert_abs_diff_eq!(*q, *e, epsilon = 1e-11);
    }
    assert!(
        sol.iterations > 10,
        "gamma = 1/2 needs dozens of sweeps to 1e-12"
    );
}

#[test]
fn policy_evaluation_matches_the_hand_solved_two_state_mdp() {
    // pi = always action 0: V(0) = 1/2 / (1 - 1/2) = 1, V(1) = 4;
    // Q(0, 1) = 0.5 (0.8 * 4 + 0.2 * 1) = 1.7, Q(1, 1) = 0.5 * V(0) = 0.5.
    let pi = array![[1.0, 0.0], [1.0, 0.0]];
    let sol = two_state().policy_evaluation(&pi, 1e-12).unwrap();
    let expected = array![[1.0, 1.7], [4.0, 0.5]];
    for (q, e) in sol.q.iter().zip(expected.iter()) {
        assert_abs_diff_eq!(*q, *e, epsilon = 1e-11);
    }
    // A policy that is not a distribution is refused.
    let bad = array![[0.5, 0.4], [1.0, 0.0]];
    assert!(matches!(
        two_state().policy_evaluation(&bad, 1e-12),
        Err(TabularError::RowSum { s: 0, .. })
    ));
    // Each entry must be a probability on its own: not negative, not infinite, not NaN
    // (an infinite entry fails the sum too, so the entry's check is what names it).
    for p in [-0.5, f64::INFINITY, f64::NAN] {
        let rest = if p.is_finite() { 1.0 - p } else { 0.0 };
        let bad = array![[1.0, 0.0], [rest, p]];
        assert!(
            matches!(
                two_state().policy_evaluation(&bad, 1e-12),
                Err(TabularError::BadProbability { s: 1, a: 1, .. })
            ),
            "{p}"
        );
    }
}

#[test]
fn max_bias_mdp_has_the_books_optimal_values() {
    let gamma = 0.99;
    let mdp = FiniteMdp::max_bias(10, gamma).unwrap();
    let q = mdp.value_iteration(SOLVER_TOLERANCE, &Silent).unwrap().q;
    assert_abs_diff_eq!(q[[MAX_BIAS_A, MAX_BIAS_LEFT]], -0.1 * gamma, epsilon = 1e-9);
    assert_abs_diff_eq!(q[[MAX_BIAS_A, MAX_BIAS_RIGHT]], 0.0, epsilon = 1e-12);
    for b in 0..10 {
        assert_abs_diff_eq!(q[[1, b]], -0.1, epsilon = 1e-12);
    }
    assert_eq!(mdp.actions_at(MAX_BIAS_A), 2);
    assert_eq!(mdp.actions_at(1), 10);
    assert!(mdp.is_terminal(2));
    assert_eq!(
        mdp.valid_actions().iter().filter(|&&v| v).count(),
        12,
        "2 actions in A + 10 in B"
    );
    assert_eq!(mdp.terminal(), &[false, false, true]);
    assert!(matches!(
        FiniteMdp::max_bias(1, gamma),
        Err(TabularError::TooFewBActions(1))
    ));
    // Two actions in B, the fewest, are enough.
    assert_eq!(FiniteMdp::max_bias(2, gamma).unwrap().actions_at(1), 2);
}

#[test]
fn random_mdps_are_valid_and_reproducible() {
    let a = FiniteMdp::random(6, 3, 0.9, 1.0, 0.5, 42).unwrap();
    let b = FiniteMdp::random(6, 3, 0.9, 1.0, 0.5, 42).unwrap();
    let c = FiniteMdp::random(6, 3, 0.9, 1.0, 0.5, 43).unwrap();
    assert_eq!(a.transitions(), b.transitions());
    assert_eq!(a.reward_mean(), b.reward_mean());
    assert_ne!(a.transitions(), c.transitions());
    for s in 0..6 {
        for act in 0..3 {
            let sum: f64 = (0..6).map(|s2| a.transitions()[[s, act, s2]]).sum();
            assert_abs_diff_eq!(sum, 1.0, epsilon = 1e-12);
        }
    }
    assert_eq!(a.reward_noise()[[0, 0]], RewardNoise::Gaussian { std: 0.5 });
    assert!(matches!(
        FiniteMdp::random(6, 3, 0.9, 0.0, 0.5, 1),
        Err(TabularError::BadConcentration(_))
    ));
}

/// The alias sampler draws `s'` with the frequencies of `P`: over `N` draws per row,
/// each frequency is within 5 binomial standard deviations of its probability
/// (`N = 200_000`, seed 5; a false alarm has probability below 1e-5 per cell).
#[test]
fn transition_sampler_matches_p() {
    const N: usize = 200_000;
    const SEED: u64 = 5;
    let mdp = FiniteMdp::random(5, 2, 0.9, 0.7, 1.0, 9).unwrap();
    let mut rng = rng_for(SEED, 1);
    for s in 0..5 {
        for a in 0..2 {
            let mut counts = [0usize; 5];
            for _ in 0..N {
                counts[mdp.sample_next(s, a, &mut rng)] += 1;
            }
            for (s2, &c) in counts.iter().enumerate() {
                let p = mdp.transitions()[[s, a, s2]];
                let sd = (p * (1.0 - p) / N as f64).sqrt();
                let f = c as f64 / N as f64;
                assert!(
                    (f - p).abs() <= 5.0 * sd + 1e-12,
                    "P[{s},{a},{s2}] = {p}, frequency {f}"
                );
            }
        }
    }
}

fn valid_parts() -> (Array3<f64>, Array2<f64>, Array2<RewardNoise>) {
    let mut p = Array3::zeros((2, 2, 2));
    p.slice_mut(ndarray::s![.., .., 0]).fill(0.5);
    p.slice_mut(ndarray::s![.., .., 1]).fill(0.5);
    (
        p,
        Array2::zeros((2, 2)),
        Array2::from_elem((2, 2), RewardNoise::Gaussian { std: 1.0 }),
    )
}

fn build(
    p: Array3<f64>,
    r: Array2<f64>,
    n: Array2<RewardNoise>,
    gamma: f64,
) -> Result<FiniteMdp, TabularError> {
    FiniteMdp::new(p, r, n, vec![false, false], gamma, StartState::Uniform)
}

#[test]
fn a_valid_mdp_is_accepted() {
    let (p, r, n) = valid_parts();
    assert!(build(p, r, n, 0.9).is_ok());
}

#[test]
fn negative_probability_is_refused() {
    let (mut p, r, n) = valid_parts();
    p[[1, 0, 0]] = -0.5;
    p[[1, 0, 1]] = 1.5;
    assert!(matches!(
        build(p, r, n, 0.9),
        Err(TabularError::BadProbability {
            s: 1,
            a: 0,
            s2: 0,
            ..
        })
    ));
}

#[test]
fn probabilities_not_summing_to_one_are_refused() {
    let (mut p, r, n) = valid_parts();
    p[[0, 1, 1]] = 0.5 + 1e-6;
    let err = build(p, r, n, 0.9).unwrap_err();
    assert!(matches!(err, TabularError::RowSum { s: 0, a: 1, .. }));
    assert!(err.to_string().contains("sum to"));
    // Within 1e-9 is accepted.
    let (mut p, r, n) = valid_parts();
    p[[0, 1, 1]] = 0.5 + 1e-10;
    assert!(build(p, r, n, 0.9).is_ok());
}

#[test]
fn nan_probability_is_refused() {
    let (mut p, r, n) = valid_parts();
    p[[0, 0, 0]] = f64::NAN;
    assert!(matches!(
        build(p, r, n, 0.9),
        Err(TabularError::BadProbability { .. })
    ));
}

#[test]
fn gamma_outside_zero_one_is_refused() {
    for gamma in [1.0, -0.1, f64::NAN, 1.5] {
        let (p, r, n) = valid_parts();
        assert!(
            matches!(build(p, r, n, gamma), Err(TabularError::GammaOutOfRange(_))),
            "gamma {gamma}"
        );
    }
    let (p, r, n) = valid_parts();
    assert!(build(p, r, n, 0.0).is_ok());
}

#[test]
fn non_finite_rewards_are_refused() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let (p, mut r, n) = valid_parts();
        r[[1, 1]] = bad;
        assert!(matches!(
            build(p, r, n, 0.9),
            Err(TabularError::NonFiniteReward { s: 1, a: 1, .. })
        ));
    }
    let (p, r, mut n) = valid_parts();
    n[[0, 1]] = RewardNoise::Gaussian { std: f64::INFINITY };
    assert!(matches!(
        build(p, r, n, 0.9),
        Err(TabularError::BadRewardNoise { s: 0, a: 1, .. })
    ));
    let (p, r, mut n) = valid_parts();
    n[[0, 1]] = RewardNoise::Gaussian { std: -1.0 };
    assert!(matches!(
        build(p, r, n, 0.9),
        Err(TabularError::BadRewardNoise { .. })
    ));
}

#[test]
fn inconsistent_shapes_are_refused() {
    // P not [S, A, S].
    let (_, r, n) = valid_parts();
    let p = Array3::from_elem((2, 2, 3), 1.0 / 3.0);
    assert!(matches!(
        build(p, r, n, 0.9),
        Err(TabularError::ShapeMismatch { .. })
    ));
    // Rewards of the wrong shape.
    let (p, _, n) = valid_parts();
    assert!(matches!(
        build(p, Array2::zeros((2, 3)), n, 0.9),
        Err(TabularError::ShapeMismatch { .. })
    ));
    // Noise of the wrong shape.
    let (p, r, _) = valid_parts();
    assert!(matches!(
        build(p, r, Array2::from_elem((1, 2), RewardNoise::None), 0.9),
        Err(TabularError::ShapeMismatch { .. })
    ));
    // Terminal flags of the wrong length.
    let (p, r, n) = valid_parts();
    assert!(matches!(
        FiniteMdp::new(p, r, n, vec![false], 0.9, StartState::Uniform),
        Err(TabularError::ShapeMismatch { .. })
    ));
    // No states.
    assert!(matches!(
        FiniteMdp::new(
            Array3::zeros((0, 0, 0)),
            Array2::zeros((0, 0)),
            Array2::from_elem((0, 0), RewardNoise::None),
            vec![],
            0.9,
            StartState::Uniform
        ),
        Err(TabularError::EmptyMdp { .. })
    ));
}

#[test]
fn bad_terminal_or_start_states_are_refused() {
    let (p, r, n) = valid_parts();
    assert!(matches!(
        FiniteMdp::new(p, r, n, vec![true, true], 0.9, StartState::Uniform),
        Err(TabularError::AllTerminal)
    ));
    let (p, r, n) = valid_parts();
    assert!(matches!(
        FiniteMdp::new(p, r, n, vec![true, false], 0.9, StartState::Fixed(0)),
        Err(TabularError::BadStartState { state: 0, .. })
    ));
    let (p, r, n) = valid_parts();
    assert!(matches!(
        FiniteMdp::new(p, r, n, vec![false, false], 0.9, StartState::Fixed(2)),
        Err(TabularError::BadStartState { state: 2, .. })
    ));
}

#[test]
fn solver_tolerance_must_be_positive() {
    assert!(matches!(
        two_state().value_iteration(0.0, &Silent),
        Err(TabularError::BadTolerance(_))
    ));
}
