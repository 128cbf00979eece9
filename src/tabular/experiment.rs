//! Runs learners on a finite MDP over several seeds and measures, at checkpoints,
//! - the sup-norm error `||Q_t - Q*||_inf` and the mean bias `mean(Q_t - Q*)`, where
//!   `Q_t` is the mean of the learner's tables (the estimate the behaviour policy acts on)
//!   and both run over the available actions of the non-terminal states;
//! - the gaps between tables, `Delta^BA = ||Q^B - Q^A||_inf` and
//!   `Delta^BC = ||Q^B - Q^C||_inf` (the quantities of the proof in A.1, here in the sup
//!   norm over all pairs), and the largest gap over all pairs of tables;
//! - on the maximization-bias MDP, whether each episode's first action (in `A`) was left.

use super::common::{rng_for, TabularError};
use super::learner::{
    make_learner, CheckedLearnerParams, LearnerKind, LearnerParams, Schedule, Tables, Transition,
};
use super::mdp::{FiniteMdp, MdpKind, MAX_BIAS_A, MAX_BIAS_LEFT};
use crate::plot::{line_chart, Chart, PlotError, Series};
use crate::progress::Progress;
use crate::resources::{mul, sum};
use ndarray::{Array2, Zip};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What to run.
#[derive(Debug, Clone)]
pub struct ExperimentConfig {
    /// Environment steps (= updates) per run.
    pub steps: usize,
    /// Runs per learner; run `k` uses stream `1 + k` of `base_seed`.
    pub seeds: usize,
    /// The seed every run's stream derives from (see [`rng_for`]).
    pub base_seed: u64,
    /// Measurements at steps `round(j steps / checkpoints)`, `j = 0..=checkpoints`.
    pub checkpoints: usize,
    /// The learners to compare, each run `seeds` times.
    pub learners: Vec<LearnerKind>,
    /// Step sizes, exploration, initialisation and TADD's `beta`, shared by all learners.
    pub params: LearnerParams,
}

/// An [`ExperimentConfig`] that [`ExperimentConfig::check`] accepted: what runs are
/// made from.
#[derive(Debug, Clone)]
pub struct CheckedExperimentConfig {
    config: ExperimentConfig,
    params: CheckedLearnerParams,
}

impl CheckedExperimentConfig {
    /// The learners' parameters, checked.
    pub fn params(&self) -> &CheckedLearnerParams {
        &self.params
    }
}

impl std::ops::Deref for CheckedExperimentConfig {
    type Target = ExperimentConfig;
    fn deref(&self) -> &ExperimentConfig {
        &self.config
    }
}

impl ExperimentConfig {
    /// Refuses zero steps, seeds or checkpoints, an empty learner list and invalid
    /// [`LearnerParams`].
    pub fn check(&self) -> Result<CheckedExperimentConfig, TabularError> {
        if self.steps == 0 {
            return Err(TabularError::ZeroSteps);
        }
        if self.seeds == 0 {
            return Err(TabularError::ZeroSeeds);
        }
        if self.checkpoints == 0 {
            return Err(TabularError::ZeroCheckpoints);
        }
        if self.learners.is_empty() {
            return Err(TabularError::NoLearners);
        }
        Ok(CheckedExperimentConfig {
            params: self.params.check()?,
            config: self.clone(),
        })
    }

    /// The steps at which runs are measured (strictly increasing, from 0 to `steps`).
    pub fn checkpoint_steps(&self) -> Vec<usize> {
        // More checkpoints than steps measure every step: say so rather than build (and
        // dedup) a list as long as the flag.
        if self.checkpoints >= self.steps {
            return (0..=self.steps).collect();
        }
        let mut out: Vec<usize> = (0..=self.checkpoints)
            .map(|j| ((j as f64) * self.steps as f64 / self.checkpoints as f64).round() as usize)
            .collect();
        out.dedup();
        out
    }

    /// The bytes the runs of [`run_experiment`] keep or use at once, on an MDP of
    /// `states` x `actions` (`episodic`: one with terminal states, whose runs record each
    /// episode's first action), saturating. Every run's trace is kept until the end:
    /// per run, the mean table at each checkpoint and the final tables; the learner
    /// running holds its tables and update counts; the step-size cache is shared. The
    /// MDP itself is [`FiniteMdp::memory_needed`].
    pub fn memory_needed(&self, states: usize, actions: usize, episodic: bool) -> u64 {
        let sa = mul(states as u64, actions as u64);
        let points = (self.checkpoints.min(self.steps) as u64).saturating_add(1);
        // One checkpoint: the mean table and the numbers beside it.
        let point = sum([mul(sa, 8), std::mem::size_of::<TracePoint>() as u64]);
        // An episode is at least one step; the vector may hold twice what it uses.
        let episodes = if episodic {
            mul(self.steps as u64, 16)
        } else {
            0
        };
        let per_learner = self.learners.iter().map(|kind| {
            let tables = kind.n_tables(&self.params) as u64;
            let run = sum([
                mul(points, point),
                // The final tables, values (8 bytes) and update counts (4).
                mul(mul(sa, tables), 12),
                mul(states as u64, 8),
                episodes,
                std::mem::size_of::<RunTrace>() as u64,
            ]);
            // The seeds' traces, the one running (tables, counts, scratch) and the
            // report's rows (a few hundred bytes a checkpoint, JSON text included).
            sum([
                mul(self.seeds as u64, run),
                mul(mul(sa, tables), 12),
                mul(sa, 16),
                mul(points, 512),
                episodes / 2,
            ])
        });
        // Robbins-Monro's cache of step sizes grows with the steps, to 2^22 of them.
        let lut = match self.params.schedule {
            Schedule::RobbinsMonro { .. } => mul((self.steps as u64).clamp(1 << 16, 1 << 22), 8),
            Schedule::Constant { .. } => 0,
        };
        sum(per_learner.chain([lut]))
    }
}

/// One measurement of one run.
#[derive(Debug, Clone)]
pub struct TracePoint {
    /// The number of updates made so far.
    pub step: usize,
    /// `||Qbar_t - Q*||_inf`, `Qbar` the mean of the tables.
    pub inf_error: f64,
    /// `max_i ||Q^i_t - Q*||_inf`.
    pub worst_table_inf_error: f64,
    /// `mean(Qbar_t - Q*)`.
    pub bias: f64,
    /// `||Q^B - Q^A||_inf` (0 with one table).
    pub gap_ba: f64,
    /// `||Q^B - Q^C||_inf` (0 with fewer than three tables).
    pub gap_bc: f64,
    /// `max_{i<j} ||Q^i - Q^j||_inf`.
    pub gap_max: f64,
    /// `Qbar_t`.
    pub q_mean: Array2<f64>,
}

/// Everything one run recorded.
#[derive(Debug, Clone)]
pub struct RunTrace {
    /// The learner that ran.
    pub kind: LearnerKind,
    /// One measurement per checkpoint step.
    pub points: Vec<TracePoint>,
    /// The first action of every completed episode.
    pub episode_first_actions: Vec<usize>,
    /// The tables at the end.
    pub final_tables: Tables,
}

fn measure(tables: &Tables, q_star: &Array2<f64>, valid: &Array2<bool>, step: usize) -> TracePoint {
    let q_mean = tables.mean_table();
    let n_valid = valid.iter().filter(|&&v| v).count().max(1) as f64;
    let mut inf_error = 0.0f64;
    let mut bias = 0.0;
    Zip::from(&q_mean)
        .and(q_star)
        .and(valid)
        .for_each(|&q, &qs, &ok| {
            if ok {
                inf_error = inf_error.max((q - qs).abs());
                bias += q - qs;
            }
        });
    let sup_diff = |x: ndarray::ArrayView2<f64>, y: ndarray::ArrayView2<f64>| {
        let mut m = 0.0f64;
        Zip::from(x).and(y).and(valid).for_each(|&a, &b, &ok| {
            if ok {
                m = m.max((a - b).abs());
            }
        });
        m
    };
    let m = tables.n_tables();
    let worst_table_inf_error = (0..m)
        .map(|i| sup_diff(tables.table(i), q_star.view()))
        .fold(0.0, f64::max);
    let gap_ba = if m >= 2 {
        sup_diff(tables.table(1), tables.table(0))
    } else {
        0.0
    };
    let gap_bc = if m >= 3 {
        sup_diff(tables.table(1), tables.table(2))
    } else {
        0.0
    };
    let mut gap_max = 0.0f64;
    for i in 0..m {
        for j in i + 1..m {
            gap_max = gap_max.max(sup_diff(tables.table(i), tables.table(j)));
        }
    }
    TracePoint {
        step,
        inf_error,
        worst_table_inf_error,
        bias: bias / n_valid,
        gap_ba,
        gap_bc,
        gap_max,
        q_mean,
    }
}

/// Steps between two advances of the progress hook: often enough for a bar to move
/// many times a second, rarely enough to cost nothing.
const PROGRESS_EVERY: usize = 1 << 14;

/// Run `k` of learner `kind`: `steps` environment steps from a start state, an update
/// after each, a new episode (from a start state) after each terminal state.
/// Uses `config`'s steps, checkpoints, parameters and base seed (not its learner list).
///
/// Progress goes to `progress` ([`Silent`](crate::progress::Silent) ignores it), advancing
/// it by the updates made (every 16384 steps and at the end, `config.steps` in all; no
/// `set_total`).
pub fn run_learner(
    mdp: &FiniteMdp,
    q_star: &Array2<f64>,
    kind: LearnerKind,
    config: &CheckedExperimentConfig,
    k: usize,
    progress: &dyn Progress,
) -> Result<RunTrace, TabularError> {
    let steps = config.steps;
    let checkpoint_steps = config.checkpoint_steps();
    let mut rng = rng_for(config.base_seed, 1 + k as u64);
    let mut learner = make_learner(kind, mdp, config.params(), &mut rng)?;
    let valid = mdp.valid_actions();
    let mut points = Vec::with_capacity(checkpoint_steps.len());
    let mut next_checkpoint = checkpoint_steps.iter().copied().peekable();
    let mut episode_first_actions = Vec::new();
    let mut s = mdp.sample_start(&mut rng);
    let mut first_of_episode = true;
    let mut first_action = 0;
    let mut reported = 0;
    for step in 0..=steps {
        while next_checkpoint.peek() == Some(&step) {
            points.push(measure(learner.tables(), q_star, &valid, step));
            next_checkpoint.next();
        }
        if step - reported == PROGRESS_EVERY || step == steps {
            progress.advance((step - reported) as u64);
            reported = step;
        }
        if step == steps {
            break;
        }
        let a = learner.act(s, &mut rng);
        if first_of_episode {
            first_action = a;
            first_of_episode = false;
        }
        let s_next = mdp.sample_next(s, a, &mut rng);
        let r = mdp.sample_reward(s, a, &mut rng);
        let terminal = mdp.is_terminal(s_next);
        learner.update(
            &Transition {
                s_tm1: s,
                a_tm1: a,
                r_t: r,
                s_t: s_next,
                terminal_t: terminal,
            },
            &mut rng,
        );
        if terminal {
            episode_first_actions.push(first_action);
            first_of_episode = true;
            s = mdp.sample_start(&mut rng);
        } else {
            s = s_next;
        }
    }
    Ok(RunTrace {
        kind,
        points,
        episode_first_actions,
        final_tables: learner.tables().clone(),
    })
}

/// Seed-averaged measurements of one learner at one step, as `opac tabular --json`
/// prints them.
#[derive(Debug, Clone, Serialize)]
pub struct Checkpoint {
    /// The number of updates made so far.
    pub step: usize,
    /// Mean over seeds of `||Qbar_t - Q*||_inf`.
    pub inf_error_mean: f64,
    /// Sample standard deviation over seeds (0 with one seed).
    pub inf_error_std: f64,
    /// Mean over seeds of `mean(Qbar_t - Q*)`.
    pub bias_mean: f64,
    /// Largest over seeds of `max_{i<j} ||Q^i_t - Q^j_t||_inf`.
    pub table_gap_max: f64,
    /// Sample standard deviation over seeds of `mean(Qbar_t - Q*)`.
    #[serde(skip)]
    pub bias_std: f64,
    /// Mean over seeds of `Delta^BA = ||Q^B - Q^A||_inf` (A.1).
    #[serde(skip)]
    pub gap_ba_mean: f64,
    /// Mean over seeds of `Delta^BC = ||Q^B - Q^C||_inf` (A.1).
    #[serde(skip)]
    pub gap_bc_mean: f64,
    /// Largest over seeds of `max_i ||Q^i_t - Q*||_inf`.
    #[serde(skip)]
    pub worst_table_inf_error_max: f64,
    /// Maximization-bias MDP only: mean and std over seeds of `Qbar_t(A, left) - Q*(A, left)`,
    /// the estimate the maximization bias inflates (0 elsewhere).
    #[serde(skip)]
    pub a_left_bias_mean: f64,
    /// The standard deviation paired with `a_left_bias_mean`.
    #[serde(skip)]
    pub a_left_bias_std: f64,
}

/// One learner's seed-averaged curves.
#[derive(Debug, Clone, Serialize)]
pub struct LearnerReport {
    /// The learner's name ([`LearnerKind::name`]).
    pub name: &'static str,
    /// One entry per checkpoint step.
    pub checkpoints: Vec<Checkpoint>,
    /// Maximization-bias MDP only: for each episode that every run completed, the fraction
    /// of runs whose first action (in `A`) was left.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub left_fraction: Option<Vec<f64>>,
    /// How many tables the learner keeps.
    #[serde(skip)]
    pub n_tables: usize,
}

/// The whole experiment, the JSON object of `opac tabular --json`.
#[derive(Debug, Clone, Serialize)]
pub struct ExperimentReport {
    /// The MDP, as [`describe_mdp`] writes it.
    pub mdp: serde_json::Value,
    /// `||Q*||_inf` over the measured pairs.
    pub q_star_max_abs: f64,
    /// One report per learner, in the config's order.
    pub learners: Vec<LearnerReport>,
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let std = if xs.len() > 1 {
        (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (mean, std)
}

/// Seed-averages the traces of one learner.
pub fn summarize(
    kind: LearnerKind,
    traces: &[RunTrace],
    mdp: &FiniteMdp,
    q_star: &Array2<f64>,
) -> LearnerReport {
    let n_points = traces[0].points.len();
    let max_bias = matches!(mdp.kind(), MdpKind::MaxBias { .. });
    let checkpoints = (0..n_points)
        .map(|j| {
            let col = |f: &dyn Fn(&TracePoint) -> f64| -> Vec<f64> {
                traces.iter().map(|t| f(&t.points[j])).collect()
            };
            let (inf_error_mean, inf_error_std) = mean_std(&col(&|p| p.inf_error));
            let (bias_mean, bias_std) = mean_std(&col(&|p| p.bias));
            let (a_left_bias_mean, a_left_bias_std) = if max_bias {
                let star = q_star[[MAX_BIAS_A, MAX_BIAS_LEFT]];
                mean_std(&col(&|p| p.q_mean[[MAX_BIAS_A, MAX_BIAS_LEFT]] - star))
            } else {
                (0.0, 0.0)
            };
            Checkpoint {
                step: traces[0].points[j].step,
                inf_error_mean,
                inf_error_std,
                bias_mean,
                table_gap_max: col(&|p| p.gap_max).into_iter().fold(0.0, f64::max),
                bias_std,
                gap_ba_mean: mean_std(&col(&|p| p.gap_ba)).0,
                gap_bc_mean: mean_std(&col(&|p| p.gap_bc)).0,
                worst_table_inf_error_max: col(&|p| p.worst_table_inf_error)
                    .into_iter()
                    .fold(0.0, f64::max),
                a_left_bias_mean,
                a_left_bias_std,
            }
        })
        .collect();
    let left_fraction = max_bias.then(|| {
        // Episodes take one or two steps, so every run completes steps / 2 of them: the
        // same count for every learner (300 for 600 steps, as in the book's figure).
        let steps = traces[0].points.last().map_or(0, |p| p.step);
        let episodes = traces
            .iter()
            .map(|t| t.episode_first_actions.len())
            .min()
            .unwrap_or(0)
            .min(steps / 2);
        (0..episodes)
            .map(|e| {
                let left = traces
                    .iter()
                    .filter(|t| t.episode_first_actions[e] == MAX_BIAS_LEFT)
                    .count();
                left as f64 / traces.len() as f64
            })
            .collect()
    });
    LearnerReport {
        name: kind.name(),
        checkpoints,
        left_fraction,
        n_tables: traces[0].final_tables.n_tables(),
    }
}

/// A JSON description of the MDP.
pub fn describe_mdp(mdp: &FiniteMdp) -> serde_json::Value {
    let mut v = serde_json::to_value(mdp.kind()).expect("plain data");
    if let Some(obj) = v.as_object_mut() {
        obj.insert("states".into(), mdp.n_states().into());
        obj.insert("actions".into(), mdp.n_actions().into());
        obj.insert("gamma".into(), mdp.gamma().into());
        obj.insert(
            "terminal_states".into(),
            mdp.terminal().iter().filter(|&&t| t).count().into(),
        );
    }
    v
}

/// Runs every learner of `config` for `config.seeds` runs on `mdp` against `q_star`.
/// Returns the report and the raw traces (per learner, per seed).
///
/// Progress goes to `progress` ([`Silent`](crate::progress::Silent) ignores it), reporting
/// a total of learners x seeds x steps updates and advancing it as they are made.
pub fn run_experiment(
    mdp: &FiniteMdp,
    q_star: &Array2<f64>,
    config: &CheckedExperimentConfig,
    progress: &dyn Progress,
) -> Result<(ExperimentReport, Vec<Vec<RunTrace>>), TabularError> {
    let runs = mul(config.learners.len() as u64, config.seeds as u64);
    progress.set_total(mul(runs, config.steps as u64));
    let mut all = Vec::with_capacity(config.learners.len());
    let mut learners = Vec::with_capacity(config.learners.len());
    for &kind in &config.learners {
        let traces = (0..config.seeds)
            .map(|k| run_learner(mdp, q_star, kind, config, k, progress))
            .collect::<Result<Vec<_>, _>>()?;
        learners.push(summarize(kind, &traces, mdp, q_star));
        all.push(traces);
    }
    let valid = mdp.valid_actions();
    let q_star_max_abs =
        Zip::from(q_star)
            .and(&valid)
            .fold(0.0f64, |m, &q, &ok| if ok { m.max(q.abs()) } else { m });
    Ok((
        ExperimentReport {
            mdp: describe_mdp(mdp),
            q_star_max_abs,
            learners,
        },
        all,
    ))
}

/// Writes the figures of `report` into `dir` (created if missing): `error.png`,
/// `bias.png`, `table_gaps.png`, and on the maximization-bias MDP `left_action.png`
/// (with the optimal rate `epsilon / 2` dashed) and `a_left_bias.png`. Returns the paths
/// written.
pub fn write_figures(
    report: &ExperimentReport,
    dir: &Path,
    epsilon: f64,
    subtitle: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Draw {
        path: dir.display().to_string(),
        message: e.to_string(),
    })?;
    let mut written = Vec::new();
    // Thousands of steps, so that tick labels stay short.
    let steps = |l: &LearnerReport| -> Vec<f64> {
        l.checkpoints
            .iter()
            .map(|c| c.step as f64 / 1000.0)
            .collect()
    };
    const X_LABEL: &str = "environment steps = updates (thousands)";

    let error: Vec<Series> = report
        .learners
        .iter()
        .map(|l| {
            let y: Vec<f64> = l.checkpoints.iter().map(|c| c.inf_error_mean).collect();
            let lo = l
                .checkpoints
                .iter()
                .map(|c| (c.inf_error_mean - c.inf_error_std).max(c.inf_error_mean * 0.05))
                .collect();
            let hi = l
                .checkpoints
                .iter()
                .map(|c| c.inf_error_mean + c.inf_error_std)
                .collect();
            Series::new(l.name, steps(l), y).with_band(lo, hi)
        })
        .collect();
    let path = dir.join("error.png");
    let title = format!("||Q_t - Q*||_inf, Q_t = mean of tables (band ±1 std), {subtitle}");
    line_chart(
        &path,
        &Chart {
            title: &title,
            x_label: X_LABEL,
            y_label: "sup-norm error (reward units, log scale)",
            log_y: true,
        },
        &error,
    )?;
    written.push(path);

    let bias: Vec<Series> = report
        .learners
        .iter()
        .map(|l| {
            let y: Vec<f64> = l.checkpoints.iter().map(|c| c.bias_mean).collect();
            let lo = l
                .checkpoints
                .iter()
                .map(|c| c.bias_mean - c.bias_std)
                .collect();
            let hi = l
                .checkpoints
                .iter()
                .map(|c| c.bias_mean + c.bias_std)
                .collect();
            Series::new(l.name, steps(l), y).with_band(lo, hi)
        })
        .collect();
    let path = dir.join("bias.png");
    let title = format!("Mean bias mean(Q_t - Q*) (band ±1 std), {subtitle}");
    line_chart(
        &path,
        &Chart {
            title: &title,
            x_label: X_LABEL,
            y_label: "mean bias over (s, a) (reward units)",
            log_y: false,
        },
        &bias,
    )?;
    written.push(path);

    // log10 on a linear axis: the gaps of the all-tables learners fall by many decades.
    let log10 = |v: f64| if v > 0.0 { v.log10() } else { f64::NAN };
    let mut gaps = Vec::new();
    for l in report.learners.iter().filter(|l| l.n_tables >= 2) {
        let ba: Vec<f64> = l.checkpoints.iter().map(|c| log10(c.gap_ba_mean)).collect();
        gaps.push(Series::new(format!("{} ΔBA", l.name), steps(l), ba));
        if l.n_tables >= 3 {
            let bc: Vec<f64> = l.checkpoints.iter().map(|c| log10(c.gap_bc_mean)).collect();
            gaps.push(Series::new(format!("{} ΔBC", l.name), steps(l), bc).dashed());
        }
    }
    if gaps.iter().any(|s| s.y.iter().any(|v| v.is_finite())) {
        let path = dir.join("table_gaps.png");
        let title = format!("Table gaps ΔBA, ΔBC of the proof (A.1), mean over seeds, {subtitle}");
        line_chart(
            &path,
            &Chart {
                title: &title,
                x_label: X_LABEL,
                y_label: "log10 ||Q^B - Q^A||_inf, log10 ||Q^B - Q^C||_inf (reward units)",
                log_y: false,
            },
            &gaps,
        )?;
        written.push(path);
    }

    if report.learners.iter().any(|l| l.left_fraction.is_some()) {
        let a_left: Vec<Series> = report
            .learners
            .iter()
            .map(|l| {
                let y = l.checkpoints.iter().map(|c| c.a_left_bias_mean).collect();
                let lo = l
                    .checkpoints
                    .iter()
                    .map(|c| c.a_left_bias_mean - c.a_left_bias_std)
                    .collect();
                let hi = l
                    .checkpoints
                    .iter()
                    .map(|c| c.a_left_bias_mean + c.a_left_bias_std)
                    .collect();
                let x = l.checkpoints.iter().map(|c| c.step as f64).collect();
                Series::new(l.name, x, y).with_band(lo, hi)
            })
            .collect();
        let path = dir.join("a_left_bias.png");
        let title = format!("Bias of Q_t(A, left) (band ±1 std), {subtitle}");
        line_chart(
            &path,
            &Chart {
                title: &title,
                x_label: "environment steps = updates",
                y_label: "Q_t(A, left) - Q*(A, left) (reward units)",
                log_y: false,
            },
            &a_left,
        )?;
        written.push(path);
    }

    let mut left: Vec<Series> = Vec::new();
    let mut longest = 0;
    for l in &report.learners {
        if let Some(f) = &l.left_fraction {
            longest = longest.max(f.len());
            let x = (1..=f.len()).map(|e| e as f64).collect();
            left.push(Series::new(
                l.name,
                x,
                f.iter().map(|v| 100.0 * v).collect(),
            ));
        }
    }
    if longest > 0 {
        left.push(
            Series::new(
                format!("optimal (epsilon/2 = {}%)", 100.0 * epsilon / 2.0),
                vec![1.0, longest as f64],
                vec![100.0 * epsilon / 2.0; 2],
            )
            .dashed(),
        );
        let path = dir.join("left_action.png");
        let title = format!("Left actions from A (Sutton & Barto Ex. 6.7), {subtitle}");
        line_chart(
            &path,
            &Chart {
                title: &title,
                x_label: "episode",
                y_label: "% of runs taking left in A",
                log_y: false,
            },
            &left,
        )?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::testing::Recorder;
    use crate::progress::Silent;
    use crate::tabular::mdp::SOLVER_TOLERANCE;

    fn config(steps: usize, seeds: usize, checkpoints: usize) -> ExperimentConfig {
        ExperimentConfig {
            steps,
            seeds,
            base_seed: 3,
            checkpoints,
            learners: vec![LearnerKind::QLearning, LearnerKind::ClippedTripleQ],
            params: LearnerParams {
                epsilon: 0.1,
                schedule: Schedule::robbins_monro(0.8).unwrap(),
                init: crate::tabular::TableInit::Zeros,
                maxmin_tables: 3,
                tadd_beta: 0.95,
            },
        }
    }

    // The bar's length is the updates made, in steps a bar can show, whether or not the
    // steps are a multiple of the reporting interval; the results do not change.
    #[test]
    fn progress_counts_every_update_once() {
        let mdp = FiniteMdp::random(4, 2, 0.9, 1.0, 1.0, 1).unwrap();
        let q = mdp.value_iteration(SOLVER_TOLERANCE, &Silent).unwrap().q;
        for steps in [2 * PROGRESS_EVERY, 2 * PROGRESS_EVERY + 3, 5] {
            let cfg = config(steps, 2, 4).check().unwrap();
            let rec = Recorder::default();
            let (hooked, _) = run_experiment(&mdp, &q, &cfg, &rec).unwrap();
            let total = (2 * 2 * steps) as u64;
            let counts = rec.counts();
            assert_eq!(counts.len(), 1, "{steps} steps");
            assert_eq!((counts[0].0, counts[0].1), (total, total), "{steps} steps");
            // Never more than an interval between two advances.
            assert!(counts[0].2 >= 4 * steps.div_ceil(PROGRESS_EVERY));
            let (plain, _) = run_experiment(&mdp, &q, &cfg, &Silent).unwrap();
            assert_eq!(
                serde_json::to_string(&plain).unwrap(),
                serde_json::to_string(&hooked).unwrap()
            );
        }
    }

    // The backup bound holds (value iteration never needs more), so the count ends at
    // its total exactly when the solver converges.
    #[test]
    fn value_iteration_progress_bounds_the_backups() {
        for (seed, gamma) in [(0, 0.0), (1, 0.5), (2, 0.9), (3, 0.99)] {
            let mdp = FiniteMdp::random(6, 3, gamma, 0.5, 1.0, seed).unwrap();
            let rec = Recorder::default();
            let sol = mdp.value_iteration(SOLVER_TOLERANCE, &rec).unwrap();
            let counts = rec.counts();
            assert_eq!(counts.len(), 1);
            let (total, advanced, _) = counts[0];
            assert_eq!(advanced, total, "gamma {gamma}");
            assert!(sol.iterations as u64 <= total, "gamma {gamma}: {sol:?}");
            assert_eq!(
                sol.q,
                mdp.value_iteration(SOLVER_TOLERANCE, &Silent).unwrap().q
            );
        }
    }

    #[test]
    fn more_checkpoints_than_steps_measure_every_step() {
        let cfg = config(10, 1, usize::MAX);
        assert_eq!(cfg.checkpoint_steps(), (0..=10).collect::<Vec<_>>());
        // The same list the rounding gives when it is asked for just as many.
        assert_eq!(config(10, 1, 10).checkpoint_steps(), cfg.checkpoint_steps());
        assert_eq!(config(10, 1, 37).checkpoint_steps(), cfg.checkpoint_steps());
    }

    #[test]
    fn memory_grows_with_what_is_kept() {
        let base = config(1000, 10, 50);
        let m = base.memory_needed(8, 3, false);
        assert!(m > 0);
        assert!(config(1000, 20, 50).memory_needed(8, 3, false) > m);
        assert!(config(1000, 10, 100).memory_needed(8, 3, false) > m);
        assert!(base.memory_needed(80, 3, false) > m);
        assert!(base.memory_needed(8, 3, true) > m);
        // Absurd sizes saturate instead of wrapping round to small numbers.
        let huge = config(usize::MAX, usize::MAX, usize::MAX);
        assert_eq!(huge.memory_needed(usize::MAX, usize::MAX, true), u64::MAX);
        assert_eq!(FiniteMdp::memory_needed(usize::MAX, 2), u64::MAX);
        assert_eq!(
            FiniteMdp::memory_needed(10, 2),
            10 * 2 * 10 * 36 + 20 * 80 + 320
        );
    }
}
