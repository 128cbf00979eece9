//! The deep engine's target `y = r + gamma (1 - terminated) (rule(Q') - alpha log pi)`
//! (Eq. 11 with the termination mask of errata E8) for each rule, against numbers worked
//! out by hand on a tiny batch; and a truncated transition carried from the replay buffer
//! into the target, which must bootstrap.

use opac::agents::engine::soft_td_targets;
use opac::agents::replay::ReplayBuffer;
use opac::targets::{RuleKind, TargetRule};

const GAMMA: f32 = 0.9;
const ALPHA: f32 = 0.2;
/// Three rows of three target values.
const Q_T: [f32; 9] = [3.0, -1.0, 2.0, 0.5, 0.5, 4.0, 10.0, 8.0, 9.0];
/// Row 1's reward is not 0, so that its target `y = r` tells the mask apart from
/// `(1 - d) (r + gamma v)`, which would give 0 there.
const R_T: [f32; 3] = [1.0, 0.5, -2.0];
/// Row 1 terminated (no bootstrap); rows 0 and 2 bootstrap. `soft_td_targets` sees only
/// the terminated flag: truncation reaches it as `terminated = 0`, which
/// `a_truncated_transition_from_the_buffer_bootstraps` checks from the buffer on.
const TERMINATED: [f32; 3] = [0.0, 1.0, 0.0];
const LOG_PI: [f32; 3] = [-1.0, 3.0, 0.5];

fn targets(kind: RuleKind, log_pi: Option<&[f32]>) -> Vec<f32> {
    let rule = TargetRule::new(kind, 3, 0.95).unwrap();
    soft_td_targets(&R_T, &TERMINATED, GAMMA, &Q_T, &rule, ALPHA, log_pi).unwrap()
}

fn assert_close(got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-5, "got {got:?}, want {want:?}");
    }
}

#[test]
fn soft_targets_of_each_rule_match_hand_numbers() {
    // Row 0: 1 + 0.9 (v - 0.2 * -1) = 1 + 0.9 (v + 0.2); row 1: r = 0.5, whatever v and
    // log pi are; row 2: -2 + 0.9 (v - 0.1).
    // min: v0 = -1, v2 = 8.
    assert_close(&targets(RuleKind::Min, Some(&LOG_PI)), &[0.28, 0.5, 5.11]);
    // mst: v0 = (-1 + 2) / 2 = 0.5, v2 = (8 + 9) / 2 = 8.5.
    assert_close(&targets(RuleKind::Mst, Some(&LOG_PI)), &[1.63, 0.5, 5.56]);
    // mean: v0 = 4/3, v2 = 9.
    assert_close(
        &targets(RuleKind::Mean, Some(&LOG_PI)),
        &[1.0 + 0.9 * (4.0 / 3.0 + 0.2), 0.5, 6.01],
    );
    // tadd, beta 0.95: v0 = 0.95 * -1 + 0.05 * 2 = -0.85, v2 = 0.95 * 8 + 0.05 * 9 = 8.05.
    assert_close(
        &targets(RuleKind::Tadd, Some(&LOG_PI)),
        &[0.415, 0.5, 5.155],
    );
}

#[test]
fn hard_targets_have_no_entropy_term() {
    // TD3: y = r + 0.9 (1 - d) min.
    assert_close(&targets(RuleKind::Min, None), &[0.1, 0.5, 5.2]);
    assert_close(&targets(RuleKind::Mst, None), &[1.45, 0.5, 5.65]);
}

#[test]
fn tadd_averages_the_third_critics_history() {
    // Width 2 + K with K = 2: [q1, q2, q3 now, q3 one update ago].
    let rule = TargetRule::new(RuleKind::Tadd, 4, 0.95).unwrap();
    let q_t = [3.0, -1.0, 2.0, 4.0];
    let y = soft_td_targets(&[1.0], &[0.0], GAMMA, &q_t, &rule, ALPHA, None).unwrap();
    // 0.95 * -1 + 0.05 * (2 + 4) / 2 = -0.8; y = 1 + 0.9 * -0.8.
    assert_close(&y, &[0.28]);
}

/// A time-limit truncation is not a termination (errata E8): a transition stored with
/// `truncated = true, terminated = false` reaches the target with `terminated = 0` and
/// bootstraps, `y = r + gamma v`; a terminated one gives `y = r`. The buffer keeps one
/// transition of each kind, so every sampled row is one of them.
#[test]
fn a_truncated_transition_from_the_buffer_bootstraps() {
    use rand::SeedableRng;
    let mut replay = ReplayBuffer::new(2, 1, 1, None);
    // Slot 0: truncated by the time limit; slot 1: terminated.
    replay.push(&[0.0], &[0.0], 1.0, &[1.0], false, true, None);
    replay.push(&[0.0], &[0.0], 2.0, &[1.0], true, false, None);
    let batch = replay.sample(16, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
    // Both kinds are drawn (the premise of the check below).
    assert!(
        batch.index.contains(&0) && batch.index.contains(&1),
        "{:?}",
        batch.index
    );
    let rule = TargetRule::new(RuleKind::Min, 1, 0.95).unwrap();
    // One target value per row, v = 10.
    let q_t = vec![10.0; batch.len];
    let y = soft_td_targets(
        &batch.reward,
        &batch.terminated,
        GAMMA,
        &q_t,
        &rule,
        ALPHA,
        None,
    )
    .unwrap();
    for (row, &slot) in batch.index.iter().enumerate() {
        // Slot 0: 1 + 0.9 * 10 = 10; slot 1: 2.
        let want = [10.0, 2.0][slot];
        assert!(
            (y[row] - want).abs() < 1e-5,
            "row {row} (slot {slot}): y = {}, want {want}",
            y[row]
        );
    }
}

#[test]
fn ragged_inputs_are_refused() {
    let rule = TargetRule::new(RuleKind::Mst, 3, 0.5).unwrap();
    assert!(soft_td_targets(&R_T, &TERMINATED, GAMMA, &Q_T[..8], &rule, ALPHA, None).is_err());
    assert!(soft_td_targets(&R_T, &TERMINATED[..2], GAMMA, &Q_T, &rule, ALPHA, None).is_err());
    assert!(soft_td_targets(&R_T, &TERMINATED, GAMMA, &Q_T, &rule, ALPHA, Some(&[0.0])).is_err());
}
