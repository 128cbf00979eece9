//! What a sweep runs: algorithm variants (with their ablation labels), tasks and seeds,
//! expanded into one [`RunSpec`] per (variant, task, seed), each with its own run folder
//! `OUT/<label>/<task>/seed-<s>`.
//!
//! Labels follow the paper's names (Sec. 8.2): `sac-3` is SAC with three critics and its
//! preset rule `min`, `td3-3-mst` is TD3 with three critics and the `mst` rule, `opac-4`
//! is OPAC with four critics. A label names the critic count and the rule only where they
//! differ from the algorithm's preset, so `sac-2` and `opac-3-mst` are just `sac` and
//! `opac`.

use crate::targets::{RuleKind, TargetRule};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};

/// Why a sweep's description was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// An algorithm name that is none of `opac`, `sac`, `td3`, `tadd`.
    #[error("unknown algorithm '{0}' (known: opac, sac, td3, tadd)")]
    UnknownAlgo(String),
    /// A label that is not `ALGO[-CRITICS][-RULE]`.
    #[error(
        "cannot read algorithm label '{0}': use ALGO, ALGO-CRITICS, ALGO-RULE or \
         ALGO-CRITICS-RULE, e.g. opac, sac-3, td3-3-mst"
    )]
    BadLabel(String),
    /// A label that reads but asks for a critic count or rule that cannot be used.
    #[error("'{label}': {reason}")]
    BadVariant {
        /// The label as given.
        label: String,
        /// Why the variant is refused.
        reason: String,
    },
    /// A list with no items.
    #[error("the {what} list is empty")]
    EmptyList {
        /// What the list holds: `algorithm`, `task` or `seed`.
        what: &'static str,
    },
    /// An item given twice (two spellings of one variant count as one).
    #[error("{what} '{item}' appears twice")]
    Duplicate {
        /// What the item is: `algorithm`, `task` or `seed`.
        what: &'static str,
        /// The item, in canonical spelling for labels.
        item: String,
    },
    /// Seeds that are neither a range `START..END` nor a list of integers.
    #[error(
        "cannot read seeds '{0}': use a half-open range START..END (e.g. 0..5) or a \
         comma-separated list (e.g. 0,3,7) of non-negative integers"
    )]
    BadSeeds(String),
    /// A seed range `START..END` with `END <= START`.
    #[error("the seed range '{0}' is empty (END must exceed START)")]
    EmptySeedRange(String),
    /// A task name that is not safe as a folder name.
    #[error("task name '{0}' may only hold letters, digits, '-', '_' and '.'")]
    BadTaskName(String),
    /// A step budget of zero.
    #[error("steps must be positive")]
    ZeroSteps,
    /// A pass-through flag of `opac train` that the sweep sets per run itself.
    #[error("{flag} cannot be passed through to `opac train`: {reason}")]
    ReservedFlag {
        /// The `opac train` flag, without any `=value`.
        flag: String,
        /// Why the sweep keeps it to itself.
        reason: &'static str,
    },
}

impl PlanError {
    /// The setting the error is about, by its field name in [`Plan`], where it names one
    /// at the start of its message (the command line puts its flag there).
    pub fn field(&self) -> Option<&'static str> {
        match self {
            PlanError::ZeroSteps => Some("steps"),
            _ => None,
        }
    }
}

pub use crate::config::spec::Algo;
use crate::config::spec::MAX_CRITICS;

/// The critic count and target rule the algorithm uses unless told otherwise, read from
/// the engine's own preset (Table 4): OPAC three critics with `mst`, SAC and TD3 two with
/// `min`, TADD three with its convex combination (A.5).
fn preset_of(algo: Algo) -> (usize, RuleKind) {
    let spec = crate::config::spec::Spec::preset(algo);
    (spec.critics, spec.target_rule)
}

/// Parses an algorithm name for a label, with the sweep's error.
fn parse_algo(s: &str) -> Result<Algo, PlanError> {
    s.parse().map_err(|_| PlanError::UnknownAlgo(s.to_string()))
}

/// An algorithm with a critic count and a target rule: the paper's ablations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Variant {
    /// The algorithm.
    pub algo: Algo,
    /// The number of critics `N` in the ensemble.
    pub critics: usize,
    /// The rule that turns the critics' values into the target.
    pub rule: RuleKind,
}

impl Variant {
    /// The algorithm with its preset critic count and rule (Table 4), e.g. `opac` is
    /// OPAC with three critics and `mst`.
    pub fn preset(algo: Algo) -> Self {
        let (critics, rule) = preset_of(algo);
        Variant {
            algo,
            critics,
            rule,
        }
    }

    /// Reads a label `ALGO[-CRITICS][-RULE]`, case-insensitively, and checks that the
    /// rule is defined for that many critics.
    pub fn parse(label: &str) -> Result<Self, PlanError> {
        let lower = label.trim().to_ascii_lowercase();
        let mut parts = lower.split('-');
        let algo = parse_algo(parts.next().unwrap_or_default())?;
        let mut variant = Variant::preset(algo);
        let rest: Vec<&str> = parts.collect();
        let bad = || PlanError::BadLabel(label.to_string());
        match rest.as_slice() {
            [] => {}
            [one] => match one.parse::<usize>() {
                Ok(n) => variant.critics = n,
                Err(_) => variant.rule = one.parse().map_err(|_| bad())?,
            },
            [n, rule] => {
                variant.critics = n.parse().map_err(|_| bad())?;
                variant.rule = rule.parse().map_err(|_| bad())?;
            }
            _ => return Err(bad()),
        }
        variant.check().map_err(|reason| PlanError::BadVariant {
            label: label.to_string(),
            reason,
        })?;
        Ok(variant)
    }

    fn check(&self) -> Result<(), String> {
        if self.critics == 0 || self.critics > MAX_CRITICS {
            return Err(format!(
                "the critic count must lie in 1..={MAX_CRITICS}, got {}",
                self.critics
            ));
        }
        // The rule's own constructor says whether it is defined for this many critics;
        // beta is irrelevant to that question, so any valid one does.
        TargetRule::new(self.rule, self.critics, 0.5)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    /// The canonical label: the algorithm, then the critic count and the rule where they
    /// differ from its preset.
    pub fn label(&self) -> String {
        let (critics, rule) = preset_of(self.algo);
        let mut label = self.algo.name().to_string();
        if self.critics != critics {
            label.push_str(&format!("-{}", self.critics));
        }
        if self.rule != rule {
            label.push_str(&format!("-{}", self.rule));
        }
        label
    }

    /// The `opac train` flags that select this variant.
    pub fn train_flags(&self) -> Vec<String> {
        let (critics, rule) = preset_of(self.algo);
        let mut flags = vec!["--algo".to_string(), self.algo.name().to_string()];
        if self.critics != critics {
            flags.extend(["--critics".to_string(), self.critics.to_string()]);
        }
        if self.rule != rule {
            flags.extend(["--target-rule".to_string(), self.rule.to_string()]);
        }
        flags
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.label())
    }
}

/// Reads a comma-separated list of labels; two spellings of one variant are a duplicate.
pub fn parse_variants(list: &str) -> Result<Vec<Variant>, PlanError> {
    let items = split_list(list, "algorithm")?;
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for item in items {
        let v = Variant::parse(item)?;
        if !seen.insert(v.label()) {
            return Err(PlanError::Duplicate {
                what: "algorithm",
                item: v.label(),
            });
        }
        out.push(v);
    }
    Ok(out)
}

/// Reads a comma-separated list of task names (Gymnasium ids such as `Hopper-v5`).
/// Whether `opac train` knows a task is for it to say; here a name only has to be safe
/// as a folder name.
pub fn parse_tasks(list: &str) -> Result<Vec<String>, PlanError> {
    let items = split_list(list, "task")?;
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for item in items {
        let ok = !item.starts_with('.')
            && item
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
        if !ok {
            return Err(PlanError::BadTaskName(item.to_string()));
        }
        if !seen.insert(item) {
            return Err(PlanError::Duplicate {
                what: "task",
                item: item.to_string(),
            });
        }
        out.push(item.to_string());
    }
    Ok(out)
}

/// Reads seeds as a half-open range `START..END` or a list `A,B,C` (a single seed is a
/// list of one).
pub fn parse_seeds(text: &str) -> Result<Vec<u64>, PlanError> {
    let text = text.trim();
    let bad = || PlanError::BadSeeds(text.to_string());
    if let Some((start, end)) = text.split_once("..") {
        let start: u64 = start.trim().parse().map_err(|_| bad())?;
        let end: u64 = end.trim().parse().map_err(|_| bad())?;
        if end <= start {
            return Err(PlanError::EmptySeedRange(text.to_string()));
        }
        return Ok((start..end).collect());
    }
    let items = split_list(text, "seed")?;
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for item in items {
        let seed: u64 = item.parse().map_err(|_| bad())?;
        if !seen.insert(seed) {
            return Err(PlanError::Duplicate {
                what: "seed",
                item: item.to_string(),
            });
        }
        out.push(seed);
    }
    Ok(out)
}

fn split_list<'a>(list: &'a str, what: &'static str) -> Result<Vec<&'a str>, PlanError> {
    let items: Vec<&str> = list
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    if items.is_empty() {
        return Err(PlanError::EmptyList { what });
    }
    Ok(items)
}

/// Flags of `opac train` the sweep sets per run, so a pass-through copy would contradict
/// it.
const RESERVED: [(&str, &str); 10] = [
    ("--env", "the sweep sets it from --envs"),
    ("--algo", "the sweep sets it from --algos"),
    (
        "--critics",
        "name the critic count in the label, e.g. sac-3",
    ),
    (
        "--target-rule",
        "name the rule in the label, e.g. td3-3-mst",
    ),
    ("--seed", "the sweep sets it from --seeds"),
    ("--steps", "the sweep sets it from its own --steps"),
    ("--out", "the sweep sets it from its own --out"),
    ("--resume", "the sweep resumes interrupted runs itself"),
    ("--force", "the sweep never overwrites a run"),
    ("--help", "see `opac train --help`"),
];

/// Refuses pass-through flags that the sweep sets itself, in either `--flag value` or
/// `--flag=value` form.
pub fn check_train_args(args: &[String]) -> Result<(), PlanError> {
    for arg in args {
        let flag = arg.split_once('=').map_or(arg.as_str(), |(f, _)| f);
        if let Some((flag, reason)) = RESERVED.iter().find(|(r, _)| *r == flag) {
            return Err(PlanError::ReservedFlag {
                flag: flag.to_string(),
                reason,
            });
        }
    }
    Ok(())
}

/// One run of a sweep.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RunSpec {
    /// The algorithm variant.
    pub variant: Variant,
    /// The task, a Gymnasium id such as `Hopper-v5`.
    pub task: String,
    /// The seed of `opac train --seed`.
    pub seed: u64,
}

impl RunSpec {
    /// The run folder's path below the sweep folder: `<label>/<task>/seed-<s>`.
    pub fn rel_dir(&self) -> PathBuf {
        Path::new(&self.variant.label())
            .join(&self.task)
            .join(format!("seed-{}", self.seed))
    }

    /// A short name for messages, `label/task/seed-s`.
    pub fn name(&self) -> String {
        format!("{}/{}/seed-{}", self.variant.label(), self.task, self.seed)
    }
}

/// A sweep: every (variant, task, seed), in that nesting order, which is also the order
/// of the Slurm array indices.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The algorithm variants, outermost in the run order.
    pub variants: Vec<Variant>,
    /// The tasks.
    pub tasks: Vec<String>,
    /// The seeds, innermost in the run order.
    pub seeds: Vec<u64>,
    /// Environment steps per run.
    pub steps: u64,
    /// Flags passed to every `opac train` unchanged.
    pub train_args: Vec<String>,
}

impl Plan {
    /// A sweep of every (variant, task, seed); refuses empty lists, zero steps and
    /// pass-through flags the sweep sets itself ([`check_train_args`]).
    pub fn new(
        variants: Vec<Variant>,
        tasks: Vec<String>,
        seeds: Vec<u64>,
        steps: u64,
        train_args: Vec<String>,
    ) -> Result<Self, PlanError> {
        if variants.is_empty() {
            return Err(PlanError::EmptyList { what: "algorithm" });
        }
        if tasks.is_empty() {
            return Err(PlanError::EmptyList { what: "task" });
        }
        if seeds.is_empty() {
            return Err(PlanError::EmptyList { what: "seed" });
        }
        if steps == 0 {
            return Err(PlanError::ZeroSteps);
        }
        check_train_args(&train_args)?;
        Ok(Plan {
            variants,
            tasks,
            seeds,
            steps,
            train_args,
        })
    }

    /// Every run, variants outermost and seeds innermost: the Slurm array order.
    pub fn runs(&self) -> Vec<RunSpec> {
        let mut runs = Vec::with_capacity(self.len());
        for variant in &self.variants {
            for task in &self.tasks {
                for &seed in &self.seeds {
                    runs.push(RunSpec {
                        variant: *variant,
                        task: task.clone(),
                        seed,
                    });
                }
            }
        }
        runs
    }

    /// The number of runs: variants x tasks x seeds.
    pub fn len(&self) -> usize {
        self.variants.len() * self.tasks.len() * self.seeds.len()
    }

    /// Whether the sweep has no runs (never, for a plan made by [`Plan::new`]).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The arguments (after the program name) of the `opac train` that starts `run` in
    /// `dir` from scratch.
    pub fn fresh_args(&self, run: &RunSpec, dir: &Path) -> Vec<String> {
        let mut args = vec!["train".to_string(), "--env".to_string(), run.task.clone()];
        args.extend(run.variant.train_flags());
        args.extend([
            "--steps".to_string(),
            self.steps.to_string(),
            "--seed".to_string(),
            run.seed.to_string(),
            "--out".to_string(),
            dir.display().to_string(),
        ]);
        args.extend(self.train_args.iter().cloned());
        args
    }
}

/// The arguments of the `opac train` that continues the run in `dir` from its last
/// checkpoint, with the settings in its `config.json`.
pub fn resume_args(dir: &Path) -> Vec<String> {
    vec![
        "train".to_string(),
        "--resume".to_string(),
        dir.display().to_string(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_round_trip_and_name_only_what_differs() {
        for (text, label, critics, rule) in [
            ("opac", "opac", 3, RuleKind::Mst),
            ("OPAC-3-mst", "opac", 3, RuleKind::Mst),
            ("opac-4", "opac-4", 4, RuleKind::Mst),
            ("sac-2", "sac", 2, RuleKind::Min),
            ("sac-3", "sac-3", 3, RuleKind::Min),
            ("td3-3-mst", "td3-3-mst", 3, RuleKind::Mst),
            ("td3-mean", "td3-mean", 2, RuleKind::Mean),
            ("tadd", "tadd", 3, RuleKind::Tadd),
        ] {
            let v = Variant::parse(text).unwrap();
            assert_eq!(v.label(), label, "{text}");
            assert_eq!((v.critics, v.rule), (critics, rule), "{text}");
            assert_eq!(Variant::parse(&v.label()).unwrap(), v);
        }
    }

    #[test]
    fn variant_flags_name_only_what_differs() {
        let flags = |s: &str| Variant::parse(s).unwrap().train_flags().join(" ");
        assert_eq!(flags("sac"), "--algo sac");
        assert_eq!(flags("sac-3"), "--algo sac --critics 3");
        assert_eq!(
            flags("td3-3-mst"),
            "--algo td3 --critics 3 --target-rule mst"
        );
    }

    #[test]
    fn bad_labels_are_refused() {
        assert!(matches!(
            Variant::parse("ddpg"),
            Err(PlanError::UnknownAlgo(_))
        ));
        assert!(matches!(
            Variant::parse("sac-x"),
            Err(PlanError::BadLabel(_))
        ));
        assert!(matches!(
            Variant::parse("sac-3-mst-1"),
            Err(PlanError::BadLabel(_))
        ));
        // mst needs two values, TADD three.
        assert!(matches!(
            Variant::parse("td3-1-mst"),
            Err(PlanError::BadVariant { .. })
        ));
        assert!(matches!(
            Variant::parse("tadd-2"),
            Err(PlanError::BadVariant { .. })
        ));
        assert!(matches!(
            Variant::parse("sac-0"),
            Err(PlanError::BadVariant { .. })
        ));
        // The engine's own bound, so that no planned run fails at its start.
        let largest = format!("opac-{MAX_CRITICS}");
        assert_eq!(Variant::parse(&largest).unwrap().critics, MAX_CRITICS);
        let spec = crate::config::spec::Spec {
            critics: MAX_CRITICS,
            ..crate::config::spec::Spec::preset(Algo::Opac)
        };
        assert!(spec.check().is_ok());
        for label in [format!("opac-{}", MAX_CRITICS + 1), "opac-12".to_string()] {
            match Variant::parse(&label) {
                Err(PlanError::BadVariant { reason, .. }) => {
                    assert!(reason.contains("1..=10"), "{reason}")
                }
                other => panic!("{label}: {other:?}"),
            }
        }
        assert!(matches!(
            parse_variants("sac,sac-2"),
            Err(PlanError::Duplicate { .. })
        ));
    }

    #[test]
    fn seeds_read_as_range_or_list() {
        assert_eq!(parse_seeds("0..5").unwrap(), vec![0, 1, 2, 3, 4]);
        assert_eq!(parse_seeds("0,3,7").unwrap(), vec![0, 3, 7]);
        assert_eq!(parse_seeds("9").unwrap(), vec![9]);
        assert!(matches!(
            parse_seeds("5..5"),
            Err(PlanError::EmptySeedRange(_))
        ));
        assert!(matches!(parse_seeds("a..3"), Err(PlanError::BadSeeds(_))));
        assert!(matches!(parse_seeds("-1"), Err(PlanError::BadSeeds(_))));
        assert!(matches!(
            parse_seeds("1,1"),
            Err(PlanError::Duplicate { .. })
        ));
        assert!(matches!(parse_seeds(","), Err(PlanError::EmptyList { .. })));
    }

    #[test]
    fn tasks_must_be_safe_folder_names() {
        assert_eq!(
            parse_tasks("Hopper-v5, InvertedPendulum-v5").unwrap(),
            vec!["Hopper-v5", "InvertedPendulum-v5"]
        );
        for bad in ["../etc", "a/b", "..", "x y"] {
            assert!(
                matches!(parse_tasks(bad), Err(PlanError::BadTaskName(_))),
                "{bad}"
            );
        }
    }

    #[test]
    fn plan_expands_in_order_and_refuses_reserved_flags() {
        let plan = Plan::new(
            parse_variants("opac,sac-3").unwrap(),
            parse_tasks("A-v5,B-v5").unwrap(),
            vec![0, 1],
            100,
            vec!["--eval-every".into(), "50".into()],
        )
        .unwrap();
        let names: Vec<String> = plan.runs().iter().map(RunSpec::name).collect();
        assert_eq!(names.len(), 8);
        assert_eq!(names[0], "opac/A-v5/seed-0");
        assert_eq!(names[3], "opac/B-v5/seed-1");
        assert_eq!(names[7], "sac-3/B-v5/seed-1");
        let run = &plan.runs()[4];
        assert_eq!(
            plan.fresh_args(run, Path::new("/o/sac-3/A-v5/seed-0"))
                .join(" "),
            "train --env A-v5 --algo sac --critics 3 --steps 100 --seed 0 \
             --out /o/sac-3/A-v5/seed-0 --eval-every 50"
        );
        for flag in ["--seed", "--out=/x", "--critics", "--resume"] {
            let err = Plan::new(
                plan.variants.clone(),
                plan.tasks.clone(),
                vec![0],
                100,
                vec![flag.to_string()],
            )
            .unwrap_err();
            assert!(matches!(err, PlanError::ReservedFlag { .. }), "{flag}");
        }
        assert!(matches!(
            Plan::new(
                plan.variants.clone(),
                plan.tasks.clone(),
                vec![0],
                0,
                vec![]
            ),
            Err(PlanError::ZeroSteps)
        ));
        // The library names the setting; the command line shows its flag there.
        assert_eq!(PlanError::ZeroSteps.to_string(), "steps must be positive");
        assert_eq!(PlanError::ZeroSteps.field(), Some("steps"));
    }
}
