//! `opac tabular`: tabular Q-learning and its clipped relatives on a finite MDP with
//! exact `Q*` (paper Theorem 1, A.1).
//!
//! Defaults (chosen so that each command runs in seconds in the dev and release profiles):
//! - `--mdp random`: 8 states, 3 actions, gamma 0.9, Dirichlet(1) transitions, N(0, 1)
//!   reward means, reward noise std 1; 300 000 steps x 10 seeds.
//! - `--mdp max-bias`: Sutton and Barto's Example 6.7 with 10 actions in B and gamma 0.99;
//!   600 steps (at least 300 episodes) x 2 000 seeds.
//! - Both: epsilon-greedy on the mean of the tables with epsilon 0.1; step sizes
//!   `1/(n+1)^0.8`; tables drawn uniformly in `[-w, w]` per entry (w = 1 on random MDPs,
//!   0.1 on max-bias) so that the tables start apart; `Q*` by value iteration to 1e-10.

use crate::cli::progress::Bar;
use crate::progress::Progress;
use crate::tabular::experiment::run_experiment;
use crate::tabular::experiment::{describe_mdp, write_figures};
use crate::tabular::mdp::SOLVER_TOLERANCE;
use crate::tabular::{
    CheckedExperimentConfig, ExperimentConfig, FiniteMdp, LearnerKind, LearnerParams, Schedule,
    TableInit, TabularError,
};
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// The MDP of `--mdp`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MdpChoice {
    /// A seeded random MDP (Dirichlet transitions, Gaussian rewards).
    Random,
    /// The maximization-bias MDP of Sutton and Barto, Example 6.7.
    MaxBias,
}

/// The step-size schedule of `--schedule`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScheduleChoice {
    /// Robbins-Monro: alpha = 1/(n+1)^omega.
    Rm,
    /// Constant alpha (breaks condition (iv) of Theorem 1).
    Constant,
}

/// The table initialisation of `--init`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InitChoice {
    /// Every entry zero.
    Zeros,
    /// Every entry equal to --init-value.
    Constant,
    /// Every entry of every table uniform in [-w, w], w = --init-value.
    Uniform,
}

/// Flags of `opac tabular`.
#[derive(Debug, Args)]
pub struct TabularArgs {
    /// Which MDP.
    #[arg(long, value_enum, default_value_t = MdpChoice::Random)]
    pub mdp: MdpChoice,
    /// Random MDP: number of states.
    #[arg(long, default_value_t = 8)]
    pub states: usize,
    /// Number of actions [default: 3 random; max-bias: actions in B, 10].
    #[arg(long)]
    pub actions: Option<usize>,
    /// Discount [default: 0.9 random, 0.99 max-bias].
    #[arg(long, allow_negative_numbers = true)]
    pub gamma: Option<f64>,
    /// Random MDP: standard deviation of the Gaussian reward noise.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub noise_std: f64,
    /// Random MDP: Dirichlet concentration of the transition rows.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub concentration: f64,
    /// Steps (= updates) per run [default: 300000 random, 600 max-bias].
    #[arg(long)]
    pub steps: Option<usize>,
    /// Runs per learner [default: 10 random, 2000 max-bias].
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Base seed: the MDP uses stream 0, run k stream 1 + k (ChaCha8).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Step-size schedule.
    #[arg(long, value_enum, default_value_t = ScheduleChoice::Rm)]
    pub schedule: ScheduleChoice,
    /// Robbins-Monro exponent, in (0.5, 1].
    #[arg(long, default_value_t = 0.8, allow_negative_numbers = true)]
    pub omega: f64,
    /// Constant step size, in (0, 1].
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    pub alpha: f64,
    /// Exploration rate of the epsilon-greedy behaviour policy (on the mean of the tables).
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    pub epsilon: f64,
    /// Comma-separated learners [default: all seven].
    #[arg(long)]
    pub learners: Option<String>,
    /// Table initialisation.
    #[arg(long, value_enum, default_value_t = InitChoice::Uniform)]
    pub init: InitChoice,
    /// Constant or half-width of the initialisation [default: 1 random, 0.1 max-bias].
    #[arg(long, allow_negative_numbers = true)]
    pub init_value: Option<f64>,
    /// Number of tables of Maxmin Q-learning.
    #[arg(long, default_value_t = 3)]
    pub maxmin_tables: usize,
    /// TADD's beta (paper Table 4: 0.95).
    #[arg(long, default_value_t = 0.95, allow_negative_numbers = true)]
    pub tadd_beta: f64,
    /// Number of measurement intervals.
    #[arg(long, default_value_t = 50)]
    pub checkpoints: usize,
    /// Write PNG figures and report.json here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Builds the MDP and the experiment from the flags, validating everything.
pub fn build(args: &TabularArgs) -> Result<(FiniteMdp, CheckedExperimentConfig), TabularError> {
    let config = experiment(args)?;
    Ok((mdp(args)?, config))
}

/// The experiment of the flags, validated; allocates nothing that grows with them.
fn experiment(args: &TabularArgs) -> Result<CheckedExperimentConfig, TabularError> {
    let random = args.mdp == MdpChoice::Random;
    // Validate both step-size flags, whichever schedule is used, so a bad value is never
    // silently ignored.
    let rm = Schedule::robbins_monro(args.omega)?;
    let constant = Schedule::constant(args.alpha)?;
    let steps = args.steps.unwrap_or(if random { 300_000 } else { 600 });
    let schedule = match args.schedule {
        // No entry is updated more often than once a step.
        ScheduleChoice::Rm => rm.reserve(steps),
        ScheduleChoice::Constant => constant,
    };
    let init_value = args.init_value.unwrap_or(if random { 1.0 } else { 0.1 });
    let init = match args.init {
        InitChoice::Zeros => TableInit::Zeros,
        InitChoice::Constant => TableInit::Constant(init_value),
        InitChoice::Uniform => TableInit::Uniform {
            half_width: init_value,
        },
    };
    let learners = match &args.learners {
        Some(list) => LearnerKind::parse_list(list)?,
        None => LearnerKind::ALL.to_vec(),
    };
    let config = ExperimentConfig {
        steps,
        seeds: args.seeds.unwrap_or(if random { 10 } else { 2_000 }),
        base_seed: args.seed,
        checkpoints: args.checkpoints,
        learners,
        params: LearnerParams {
            epsilon: args.epsilon,
            schedule,
            init,
            maxmin_tables: args.maxmin_tables,
            tadd_beta: args.tadd_beta,
        },
    };
    config.check()
}

/// The MDP's states and actions, and whether it has terminal states, from the flags.
fn mdp_shape(args: &TabularArgs) -> (usize, usize, bool) {
    match args.mdp {
        MdpChoice::Random => (args.states, args.actions.unwrap_or(3), false),
        MdpChoice::MaxBias => (3, args.actions.unwrap_or(10), true),
    }
}

/// The MDP of the flags (drawn for `--mdp random`).
fn mdp(args: &TabularArgs) -> Result<FiniteMdp, TabularError> {
    match args.mdp {
        MdpChoice::Random => FiniteMdp::random(
            args.states,
            args.actions.unwrap_or(3),
            args.gamma.unwrap_or(0.9),
            args.concentration,
            args.noise_std,
            args.seed,
        ),
        MdpChoice::MaxBias => {
            FiniteMdp::max_bias(args.actions.unwrap_or(10), args.gamma.unwrap_or(0.99))
        }
    }
}

/// Refuses flags whose MDP and runs would not fit in the machine's memory, before any of
/// it is allocated.
fn check_memory(args: &TabularArgs, config: &ExperimentConfig) -> anyhow::Result<()> {
    let (states, actions, episodic) = mdp_shape(args);
    let need = crate::resources::sum([
        FiniteMdp::memory_needed(states, actions),
        config.memory_needed(states, actions, episodic),
    ]);
    let what = format!(
        "opac tabular with {states} states x {actions} actions, {} learners x {} seeds, \
         {} steps and {} checkpoints a run",
        config.learners.len(),
        config.seeds,
        config.steps,
        config.checkpoints.min(config.steps).saturating_add(1)
    );
    crate::resources::check(&what, need)?;
    Ok(())
}

/// Runs `opac tabular`: every learner on the MDP, then the table, JSON or figures.
pub fn run(args: TabularArgs) -> anyhow::Result<()> {
    let config = experiment(&args)?;
    check_memory(&args, &config)?;
    // Drawing a large MDP and value iteration take a while too: one bar for the
    // backups (cleared when done), one for the updates.
    let solving = Bar::stderr("backups");
    solving.stage("drawing the MDP");
    let mdp = mdp(&args)?;
    solving.stage("value iteration for Q*");
    let q_star = mdp.value_iteration(SOLVER_TOLERANCE, &solving)?;
    solving.clear();
    let bar = Bar::stderr("updates");
    let (report, _) = run_experiment(&mdp, &q_star.q, &config, &bar)?;
    bar.finish();
    let subtitle = format!(
        "{} MDP, {} seeds",
        match args.mdp {
            MdpChoice::Random => "random",
            MdpChoice::MaxBias => "max-bias",
        },
        config.seeds
    );
    if let Some(dir) = &args.out {
        let written = write_figures(&report, dir, config.params.epsilon, &subtitle)?;
        let json_path = dir.join("report.json");
        std::fs::write(&json_path, serde_json::to_string_pretty(&report)?)?;
        if !args.json {
            for p in written.iter().chain(std::iter::once(&json_path)) {
                eprintln!("wrote {}", p.display());
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "{}  |Q*|_inf = {:.4}  schedule {}  epsilon {}  steps {}  seeds {}",
        describe_mdp(&mdp),
        report.q_star_max_abs,
        config.params.schedule.describe(),
        config.params.epsilon,
        config.steps,
        config.seeds
    );
    let max_bias = args.mdp == MdpChoice::MaxBias;
    println!(
        "{:<28} {:>23} {:>12} {:>12} {}",
        "learner (at the last step)",
        "|Q_T - Q*|_inf (±std)",
        "mean bias",
        "table gap",
        if max_bias {
            "  bias Q(A,left) | left in A: episodes 1-10 / last 10"
        } else {
            ""
        }
    );
    for l in &report.learners {
        let c = l.checkpoints.last().expect("at least one checkpoint");
        let left = l.left_fraction.as_ref().map_or(String::new(), |f| {
            let avg = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len().max(1) as f64;
            let k = f.len().min(10);
            format!(
                "{:>+16.4} | {:.1}% / {:.1}%",
                c.a_left_bias_mean,
                100.0 * avg(&f[..k]),
                100.0 * avg(&f[f.len() - k..])
            )
        });
        println!(
            "{:<28} {:>12.4} ± {:<8.4} {:>12.4} {:>12.2e} {}",
            l.name, c.inf_error_mean, c.inf_error_std, c.bias_mean, c.table_gap_max, left
        );
    }
    Ok(())
}
