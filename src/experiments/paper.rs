//! The paper's published maximum returns, to print beside ours: Table 1 (SAC, TD3, TADD)
//! and Table 2 (OPAC) of App. A.6, and Table 3 (the critic-count ablations) of App. A.8.
//!
//! Each value is "the maximum return averaged over five trials", ± one standard deviation,
//! on the Gym v2 tasks at Sec. 8.1's budgets: 1M steps on Hopper and InvertedPendulum, 3M
//! on Ant, HalfCheetah and Walker2d, 5M on Humanoid. Our tasks are Gymnasium's v5, so a
//! task is matched by its name without the version.

use std::fmt::Write as _;

/// Seeds behind every number of Tables 1-3 (Sec. 8.1: "five instances of each algorithm").
pub const PAPER_SEEDS: usize = 5;

/// `(algorithm label, task without version, mean, std)`, labels as `opac sweep` names
/// them (`sac-3` = SAC with three critics). SAC, TD3 and OPAC on Ant, Hopper and Walker2d
/// appear in both Table 1/2 and Table 3 with the same numbers; they are listed once.
const MAX_RETURNS: &[(&str, &str, f64, f64)] = &[
    // Table 1.
    ("sac", "Ant", 5580.93, 307.76),
    ("td3", "Ant", 5817.13, 138.28),
    ("tadd", "Ant", 6129.01, 218.52),
    ("sac", "HalfCheetah", 14656.11, 138.25),
    ("td3", "HalfCheetah", 12029.47, 182.26),
    ("tadd", "HalfCheetah", 12416.0, 138.06),
    ("sac", "Hopper", 3354.10, 17.84),
    ("td3", "Hopper", 2858.70, 18.65),
    ("tadd", "Hopper", 2954.54, 57.33),
    ("sac", "Humanoid", 6835.31, 17.66),
    ("td3", "Humanoid", 193.09, 7.79),
    ("tadd", "Humanoid", 167.09, 7.14),
    ("sac", "InvertedPendulum", 1000.00, 0.00),
    ("td3", "InvertedPendulum", 1000.00, 0.00),
    ("tadd", "InvertedPendulum", 1000.00, 0.00),
    ("sac", "Walker2d", 5733.03, 49.22),
    ("td3", "Walker2d", 5647.76, 52.52),
    ("tadd", "Walker2d", 5391.95, 50.91),
    // Table 2.
    ("opac", "Ant", 7097.45, 90.80),
    ("opac", "HalfCheetah", 15356.27, 149.61),
    ("opac", "Hopper", 3610.51, 26.80),
    ("opac", "Humanoid", 7710.47, 32.70),
    ("opac", "InvertedPendulum", 1000.00, 0.00),
    ("opac", "Walker2d", 7008.71, 50.41),
    // Table 3, the variants.
    ("sac-3", "Ant", 4751.11, 112.25),
    ("sac-3", "Hopper", 3317.38, 248.84),
    ("sac-3", "Walker2d", 6035.48, 35.59),
    ("sac-4", "Ant", 5091.44, 54.87),
    ("sac-4", "Hopper", 3316.90, 11.93),
    ("sac-4", "Walker2d", 5423.74, 23.80),
    ("td3-3", "Ant", 4309.67, 76.56),
    ("td3-3", "Hopper", 2908.60, 14.84),
    ("td3-3", "Walker2d", 3585.04, 11.02),
    ("td3-4", "Ant", 3894.86, 33.49),
    ("td3-4", "Hopper", 2091.47, 3.52),
    ("td3-4", "Walker2d", 1103.03, 341.61),
    ("opac-4", "Ant", 6166.51, 58.75),
    ("opac-4", "Hopper", 3466.41, 5.08),
    ("opac-4", "Walker2d", 6081.18, 22.64),
    ("opac-5", "Ant", 5241.13, 47.31),
    ("opac-5", "Hopper", 3525.72, 4.28),
    ("opac-5", "Walker2d", 4984.11, 14.74),
    ("opac-6", "Ant", 4713.99, 38.40),
    ("opac-6", "Hopper", 3369.56, 5.55),
    ("opac-6", "Walker2d", 4273.17, 20.48),
];

/// `Hopper-v5` -> `Hopper`: the task's name without its `-vN` suffix.
fn base_name(task: &str) -> &str {
    match task.rsplit_once("-v") {
        Some((base, v)) if !v.is_empty() && v.bytes().all(|b| b.is_ascii_digit()) => base,
        _ => task,
    }
}

/// The paper's `(mean, std)` maximum return of `label` on `task` (any version), if it
/// reports one.
pub fn max_return(label: &str, task: &str) -> Option<(f64, f64)> {
    let base = base_name(task);
    MAX_RETURNS
        .iter()
        .find(|(l, t, _, _)| *l == label && *t == base)
        .map(|&(_, _, mean, std)| (mean, std))
}

/// Sec. 8.1's training budget on `task` (any version), in environment steps.
pub fn budget_steps(task: &str) -> Option<u64> {
    match base_name(task) {
        "Hopper" | "InvertedPendulum" => Some(1_000_000),
        "Ant" | "HalfCheetah" | "Walker2d" => Some(3_000_000),
        "Humanoid" => Some(5_000_000),
        _ => None,
    }
}

/// The paper's numbers for the rows `labels` and columns `tasks` of our table, as a
/// Markdown table (`-` where the paper reports none), or `None` if it reports none of them.
pub fn max_return_markdown(labels: &[String], tasks: &[String]) -> Option<String> {
    let any = labels
        .iter()
        .any(|l| tasks.iter().any(|t| max_return(l, t).is_some()));
    if !any {
        return None;
    }
    let header: Vec<String> = tasks
        .iter()
        .map(|t| match budget_steps(t) {
            Some(steps) => format!("{}-v2 ({}M steps)", base_name(t), steps / 1_000_000),
            None => t.clone(),
        })
        .collect();
    let mut s = String::new();
    let _ = writeln!(s, "| Algorithm | {} |", header.join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(tasks.len()));
    for label in labels {
        let mut row = format!("| {label} |");
        for task in tasks {
            match max_return(label, task) {
                Some((m, sd)) => {
                    let _ = write!(row, " {m:.2} ± {sd:.2} (n={PAPER_SEEDS}) |");
                }
                None => row.push_str(" - |"),
            }
        }
        let _ = writeln!(s, "{row}");
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_are_ignored_and_labels_must_match_exactly() {
        assert_eq!(max_return("opac", "Hopper-v5"), Some((3610.51, 26.80)));
        assert_eq!(max_return("opac", "Hopper-v2"), Some((3610.51, 26.80)));
        assert_eq!(max_return("td3-4", "Walker2d-v5"), Some((1103.03, 341.61)));
        assert_eq!(max_return("tadd", "Hopper-v5"), Some((2954.54, 57.33)));
        // The paper ran no TADD ablation and no toy task.
        assert_eq!(max_return("tadd-4", "Hopper-v5"), None);
        assert_eq!(max_return("opac", "PointReach-v0"), None);
        assert_eq!(max_return("opac", "Hopperish-v5"), None);
        assert_eq!(base_name("T1"), "T1");
        assert_eq!(base_name("a-vx"), "a-vx");
        assert_eq!(budget_steps("Humanoid-v5"), Some(5_000_000));
        assert_eq!(budget_steps("PointReach-v0"), None);
    }

    #[test]
    fn every_entry_is_unique_and_every_table_row_is_complete() {
        for (i, a) in MAX_RETURNS.iter().enumerate() {
            for b in &MAX_RETURNS[i + 1..] {
                assert!((a.0, a.1) != (b.0, b.1), "{a:?} twice");
            }
            assert!(a.2 > 0.0 && a.3 >= 0.0, "{a:?}");
        }
        // Tables 1 and 2: four algorithms on six tasks; Table 3 adds seven variants on three.
        assert_eq!(MAX_RETURNS.len(), 4 * 6 + 7 * 3);
    }

    #[test]
    fn the_markdown_table_fills_what_the_paper_reports() {
        let labels = ["opac", "tadd-4"].map(String::from);
        let tasks = ["InvertedPendulum-v5", "PointReach-v0"].map(String::from);
        assert_eq!(
            max_return_markdown(&labels, &tasks).unwrap(),
            "| Algorithm | InvertedPendulum-v2 (1M steps) | PointReach-v0 |\n|---|---|---|\n\
             | opac | 1000.00 ± 0.00 (n=5) | - |\n| tadd-4 | - | - |\n"
        );
        assert_eq!(max_return_markdown(&labels[1..], &tasks), None);
    }
}
