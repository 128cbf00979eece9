//! `opac train` and `opac eval`.

use crate::agents::run::observe::TensorBoard;
use crate::agents::run::trainer::{
    check_config, evaluate_run, CheckedRunConfig, RunOptions, TrainError, Trainer, MAX_THREADS,
};
use crate::cli::flags::{flag, with_flag};
use crate::config::spec::{ActorQ, Algo, AlphaLoss, CriticLoss, LogStdBound, Spec, MAX_CRITICS};
use crate::config::{available_threads, BiasConfig, RunConfig};
use crate::targets::RuleKind;
use anyhow::{bail, Context};
use clap::Args;
use std::path::PathBuf;

/// Flags of `opac train`. Hyper-parameters left out take the preset of `--algo`
/// (Table 4 of the paper), or the values of `--config`.
#[derive(Debug, Args, Default)]
pub struct TrainArgs {
    /// Start from this configuration (a run folder's config.json, or one `opac sweep`
    /// wrote) instead of the preset of --algo; the flags given change it.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["algo", "resume"])]
    pub config: Option<PathBuf>,
    /// Task id (see `crate::envs::all_tasks`), e.g. InvertedPendulum-v5 or PointReach-v0.
    #[arg(long)]
    pub env: Option<String>,
    /// The algorithm, whose preset (Table 4) the other flags change [default: opac].
    #[arg(long, value_enum)]
    pub algo: Option<Algo>,
    /// Number of critics M (Sec. 8.2).
    #[arg(long)]
    pub critics: Option<usize>,
    /// The rule that turns the target critics' values into the target.
    #[arg(long, value_enum)]
    pub target_rule: Option<RuleKind>,
    /// Environment steps.
    #[arg(long)]
    pub steps: Option<usize>,
    /// Seed of the networks, the replay and the environment [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// The run folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in this folder from its last checkpoint, with its config.json.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Replace a run already in --out.
    #[arg(long)]
    pub force: bool,
    /// The settings every run of a sweep shares.
    #[command(flatten)]
    pub settings: RunOverrides,
    /// How the run reports.
    #[command(flatten)]
    pub report: ReportFlags,
    /// Stop after this step without a final checkpoint, as if killed (testing aid).
    #[arg(long, hide = true)]
    pub stop_after: Option<usize>,
}

/// The flags, spelt from their field names ([`flag`]), of the `Option` fields of `$args`
/// among `$field`s that are set.
macro_rules! flags_set {
    ($args:expr, $($field:ident),* $(,)?) => {
        [$(($args.$field.is_some(), stringify!($field))),*]
            .into_iter()
            .filter(|(set, _)| *set)
            .map(|(_, field)| flag(field))
    };
}

/// How a run reports, which changes nothing it computes: flags of `opac train` that a
/// sweep gives every start and resume.
#[derive(Debug, Args, Default, Clone)]
pub struct ReportFlags {
    /// Also write TensorBoard event files to the run folder's tb/ (CleanRL's tags). A
    /// resumed run whose folder has tb/ goes on writing it without the flag.
    #[arg(long)]
    pub tensorboard: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl ReportFlags {
    /// The flags, as `opac train` reads them.
    pub fn args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if self.tensorboard {
            args.push("--tensorboard".to_string());
        }
        if self.quiet {
            args.push("--quiet".to_string());
        }
        args
    }
}

/// The settings of a run other than its task, algorithm, critics, rule, seed, budget and
/// folder: each a flag of `opac train` and of the flags `opac sweep` passes through, and
/// each a field of [`RunConfig`] or its [`Spec`], which hold the defaults.
#[derive(Debug, Args, Default, Clone)]
pub struct RunOverrides {
    /// Evaluate every this many steps (and at the end).
    #[arg(long)]
    pub eval_every: Option<usize>,
    /// Episodes per evaluation.
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Checkpoint every this many steps (and at the end).
    #[arg(long)]
    pub checkpoint_every: Option<usize>,
    /// Write a train.csv row every this many steps.
    #[arg(long)]
    pub log_every: Option<usize>,
    /// Threads of the training step. The results do not depend on it, so a run resumed
    /// with another count continues the same run [default: the available cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// Uniformly random actions for the first N steps.
    #[arg(long, value_name = "N")]
    pub random_steps: Option<usize>,
    /// No update before step N; updates also wait for one full batch (Algorithm 1 waits
    /// for none; TD3's code waits for the random phase).
    #[arg(long, value_name = "N")]
    pub learning_starts: Option<usize>,
    /// Transitions per update.
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Hidden units per layer, comma-separated, e.g. 512,512.
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Adam's learning rate for every network and for log alpha.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Polyak rate of the target networks.
    #[arg(long)]
    pub tau: Option<f64>,
    /// Discount factor.
    #[arg(long)]
    pub gamma: Option<f64>,
    /// D: actor, alpha and target updates every D critic updates.
    #[arg(long)]
    pub policy_delay: Option<usize>,
    /// Replay capacity in transitions.
    #[arg(long)]
    pub buffer_size: Option<usize>,
    /// Std of the target smoothing noise, in action half-ranges (0 = none).
    #[arg(long)]
    pub policy_noise: Option<f64>,
    /// Clip of the target smoothing noise, in action half-ranges.
    #[arg(long)]
    pub noise_clip: Option<f64>,
    /// Std of the exploration noise, in action half-ranges (0 = none).
    #[arg(long)]
    pub exploration_noise: Option<f64>,
    /// TADD's beta.
    #[arg(long)]
    pub tadd_beta: Option<f64>,
    /// TADD's K (past target networks of critic 3 averaged).
    #[arg(long)]
    pub tadd_k: Option<usize>,
    /// Initial temperature alpha.
    #[arg(long)]
    pub alpha: Option<f64>,
    /// Keep alpha fixed at --alpha.
    #[arg(long)]
    pub fixed_alpha: bool,
    /// H_0 of the alpha update [default: -|A|].
    #[arg(long, allow_hyphen_values = true)]
    pub target_entropy: Option<f64>,
    /// Which critic the actor ascends.
    #[arg(long, value_enum)]
    pub actor_q: Option<ActorQ>,
    /// Lower bound of the Gaussian actor's log-std.
    #[arg(long, allow_hyphen_values = true)]
    pub log_std_min: Option<f64>,
    /// Upper bound of the Gaussian actor's log-std.
    #[arg(long, allow_hyphen_values = true)]
    pub log_std_max: Option<f64>,
    /// How the log-std is kept within its bounds.
    #[arg(long, value_enum)]
    pub log_std_bound: Option<LogStdBound>,
    /// The variable J(alpha) is differentiated in.
    #[arg(long, value_enum)]
    pub alpha_loss: Option<AlphaLoss>,
    /// The critics' loss: the squared TD error, or half of it.
    #[arg(long, value_enum)]
    pub critic_loss: Option<CriticLoss>,
    /// eps in the squashed Gaussian's log(1 - tanh(u)^2 + eps); 0 computes it exactly
    /// (Stable-Baselines3 adds 1e-6).
    #[arg(long, value_name = "EPS")]
    pub tanh_log_eps: Option<f64>,
    /// Factor on the rewards before they enter the targets.
    #[arg(long)]
    pub reward_scale: Option<f64>,
    /// Store each transition's physics state (qpos, qvel) in the replay buffer.
    #[arg(long)]
    pub store_states: bool,
    /// Figure 2's Q-bias measurement every N steps into bias.csv (implies --store-states).
    #[arg(long, value_name = "N")]
    pub bias_every: Option<usize>,
    /// States drawn from the replay buffer per bias measurement.
    #[arg(long, value_name = "K")]
    pub bias_states: Option<usize>,
    /// Rollouts of the current policy per measured state.
    #[arg(long, value_name = "E")]
    pub bias_episodes: Option<usize>,
    /// Most steps per bias rollout; the task's time limit is ignored.
    #[arg(long, value_name = "H")]
    pub bias_horizon: Option<usize>,
}

impl RunOverrides {
    /// The flags given that shape a run, by name (`--threads` only sizes the pool).
    fn given(&self) -> Vec<String> {
        let mut set: Vec<String> = flags_set!(
            self,
            eval_every,
            eval_episodes,
            checkpoint_every,
            log_every,
            random_steps,
            learning_starts,
            batch_size,
            hidden,
            lr,
            tau,
            gamma,
            policy_delay,
            buffer_size,
            policy_noise,
            noise_clip,
            exploration_noise,
            tadd_beta,
            tadd_k,
            alpha,
            target_entropy,
            actor_q,
            log_std_min,
            log_std_max,
            log_std_bound,
            alpha_loss,
            critic_loss,
            tanh_log_eps,
            reward_scale,
            bias_every,
            bias_states,
            bias_episodes,
            bias_horizon
        )
        .collect();
        if self.fixed_alpha {
            set.push(flag("fixed_alpha"));
        }
        if self.store_states {
            set.push(flag("store_states"));
        }
        set
    }

    /// Changes `cfg` by every flag given; the rest of it stays as it is.
    pub fn apply(&self, cfg: &mut RunConfig) -> anyhow::Result<()> {
        let spec = &mut cfg.spec;
        macro_rules! set {
            ($($field:ident),*) => { $(if let Some(v) = &self.$field { spec.$field = v.clone(); })* };
        }
        set!(
            random_steps,
            learning_starts,
            batch_size,
            hidden,
            lr,
            tau,
            gamma,
            policy_delay,
            buffer_size,
            policy_noise,
            noise_clip,
            exploration_noise,
            tadd_beta,
            tadd_k,
            reward_scale,
            log_std_min,
            log_std_max,
            tanh_log_eps
        );
        if let Some(a) = self.alpha {
            spec.init_alpha = a;
        }
        if self.fixed_alpha {
            spec.auto_alpha = false;
        }
        if let Some(h) = self.target_entropy {
            spec.target_entropy = Some(h);
        }
        if let Some(q) = self.actor_q {
            spec.actor_q = q;
        }
        if let Some(b) = self.log_std_bound {
            spec.log_std_bound = b;
        }
        if let Some(l) = self.alpha_loss {
            spec.alpha_loss = l;
        }
        if let Some(l) = self.critic_loss {
            spec.critic_loss = l;
        }
        macro_rules! set_run {
            ($($field:ident),*) => { $(if let Some(v) = self.$field { cfg.$field = v; })* };
        }
        set_run!(
            eval_every,
            eval_episodes,
            checkpoint_every,
            log_every,
            threads
        );
        if self.store_states {
            cfg.store_states = true;
        }
        if let Some(every) = self.bias_every {
            cfg.bias = Some(BiasConfig::new(every));
        }
        match &mut cfg.bias {
            Some(b) => {
                b.states = self.bias_states.unwrap_or(b.states);
                b.episodes = self.bias_episodes.unwrap_or(b.episodes);
                b.horizon = self.bias_horizon.unwrap_or(b.horizon);
                cfg.store_states = true;
            }
            None if self.bias_states.is_some()
                || self.bias_episodes.is_some()
                || self.bias_horizon.is_some() =>
            {
                bail!("--bias-states, --bias-episodes and --bias-horizon need --bias-every");
            }
            None => {}
        }
        Ok(())
    }
}

impl TrainArgs {
    /// The flags that shape a run, by name, when set (refused with --resume).
    fn run_flags(&self) -> Vec<String> {
        let mut set: Vec<String> = flags_set!(
            self,
            config,
            env,
            algo,
            critics,
            target_rule,
            steps,
            seed,
            out
        )
        .collect();
        if self.force {
            set.push(flag("force"));
        }
        set.extend(self.settings.given());
        set
    }

    /// The resolved configuration: `--config`'s or the preset of `--algo`, then every
    /// flag given.
    pub fn config(&self) -> anyhow::Result<CheckedRunConfig> {
        let mut cfg = match &self.config {
            Some(path) => RunConfig::read_file(path)?,
            None => {
                let Some(env) = &self.env else {
                    bail!(
                        "--env is required (known tasks: {})",
                        crate::envs::all_tasks().join(", ")
                    );
                };
                let Some(steps) = self.steps else {
                    bail!("--steps is required");
                };
                let spec = Spec::preset(self.algo.unwrap_or(Algo::Opac));
                RunConfig::new(env, spec, self.seed.unwrap_or(0), steps)
            }
        };
        // The run is made by this build, whatever the file it started from says.
        cfg.crate_version = env!("CARGO_PKG_VERSION").to_string();
        if let Some(env) = &self.env {
            cfg.env = env.clone();
        }
        if let Some(steps) = self.steps {
            cfg.steps = steps;
        }
        if let Some(seed) = self.seed {
            cfg.seed = seed;
        }
        if let Some(c) = self.critics {
            cfg.spec.critics = c;
        }
        if let Some(r) = self.target_rule {
            cfg.spec.target_rule = r;
        }
        self.settings.apply(&mut cfg)?;
        // The pool is this process's, whatever the file it started from says.
        cfg.threads = self.settings.threads.unwrap_or_else(available_threads);
        check_config(cfg).map_err(flagged)
    }
}

/// `opac train`'s flags with each setting's default in its help, read from where the
/// default is defined: [`Spec::preset`] of each algorithm, [`RunConfig::new`] and
/// [`BiasConfig::new`]. A setting whose presets differ lists them by algorithm.
pub fn document_defaults(train: clap::Command) -> clap::Command {
    use clap::{Args, ValueEnum};
    let algos = Algo::value_variants();
    let runs: Vec<serde_json::Value> = algos
        .iter()
        .map(|&a| serde_json::to_value(RunConfig::new("", Spec::preset(a), 0, 1)))
        .collect::<Result<_, _>>()
        .expect("the defaults serialise");
    let bias = serde_json::to_value(BiasConfig::new(1)).expect("the defaults serialise");
    let show = |v: &serde_json::Value| match v {
        serde_json::Value::String(s) => Some(s.clone()),
        serde_json::Value::Number(n) => Some(n.to_string()),
        serde_json::Value::Array(items) => Some(
            items
                .iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(","),
        ),
        // Flags, and settings whose default depends on the task (the target entropy).
        _ => None,
    };
    let settings = RunOverrides::augment_args(clap::Command::new("settings"));
    let ids = settings
        .get_arguments()
        .map(|a| a.get_id().to_string())
        .chain(["critics".to_string(), "target_rule".to_string()]);
    let mut train = train.mut_arg("critics", |a| {
        let help = a.get_help().map(|h| h.to_string()).unwrap_or_default();
        a.help(format!("{help}, 1 to {MAX_CRITICS}"))
    });
    for id in ids {
        if id == "threads" {
            // The machine's, not a preset's: its own help says so.
            continue;
        }
        let values: Option<Vec<String>> = match id.strip_prefix("bias_") {
            Some("every") => None,
            Some(field) => bias.get(field).and_then(show).map(|v| vec![v]),
            None => {
                let key = if id == "alpha" {
                    "init_alpha"
                } else {
                    id.as_str()
                };
                runs.iter().map(|r| r.get(key).and_then(show)).collect()
            }
        };
        let Some(values) = values else { continue };
        let text = if values.iter().all(|v| *v == values[0]) {
            format!("[default: {}]", values[0])
        } else {
            let each: Vec<String> = algos
                .iter()
                .zip(&values)
                .map(|(a, v)| format!("{a} {v}"))
                .collect();
            format!("[preset: {}]", each.join(", "))
        };
        train = train.mut_arg(id, |a| {
            let help = a.get_help().map(|h| h.to_string()).unwrap_or_default();
            a.help(format!("{help} {text}"))
        });
    }
    train
}

/// A training error with the setting it names shown as its flag.
fn flagged(e: TrainError) -> anyhow::Error {
    if let TrainError::RunExists(dir) = &e {
        return anyhow::anyhow!(
            "{0} already holds a run; pass --resume {0} to continue it or --force to replace it",
            dir.display()
        );
    }
    let field = e.field();
    with_flag(field, e)
}

/// Sizes rayon's global pool, which the training step runs on, before its first use;
/// refuses 0 (which rayon would read as "its own default") and more than [`MAX_THREADS`].
/// The calling thread is one of the pool's `n`: the loop that steps the environment and
/// the engine runs there, so no update waits for another thread to wake and take it.
pub(crate) fn set_threads(n: usize) -> anyhow::Result<()> {
    if n == 0 {
        bail!("--threads must be at least 1");
    }
    if n > MAX_THREADS {
        bail!("--threads must be at most {MAX_THREADS}, got {n}");
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .use_current_thread()
        .build_global()
        .context("setting the thread count")
}

/// Runs `opac train`: a new run into `--out`, or `--resume` of one.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let opts = RunOptions {
        stop_after: args.stop_after,
    };
    let (mut trainer, dir) = if let Some(dir) = &args.resume {
        let set: Vec<_> = args.run_flags();
        if !set.is_empty() {
            bail!(
                "--resume continues the run with its own config.json; drop {}",
                set.join(", ")
            );
        }
        set_threads(args.settings.threads.unwrap_or_else(available_threads))?;
        (Trainer::resume(dir).map_err(flagged)?, dir.clone())
    } else {
        let cfg = args.config()?;
        let Some(out) = &args.out else {
            bail!("--out is required");
        };
        set_threads(cfg.config().threads)?;
        (
            Trainer::create_checked(cfg, out, args.force).map_err(flagged)?,
            out.clone(),
        )
    };
    let tb_dir = dir.join(crate::run_folder::TENSORBOARD);
    if args.report.tensorboard || tb_dir.is_dir() {
        let tb = TensorBoard::open(&dir, trainer.step())
            .with_context(|| format!("opening {}", tb_dir.display()))?;
        trainer.observe(Box::new(tb));
    }
    if !args.report.quiet {
        trainer.observe(Box::new(crate::cli::progress::TrainBar::stderr()));
    }
    let last = trainer.run(&opts)?;
    if let Some(e) = last {
        println!(
            "{} on {}: step {}, evaluation return {:.2} ± {:.2} (min {:.2}, max {:.2}); run in {}",
            trainer.config().spec.algo,
            trainer.config().env,
            trainer.step(),
            e.mean,
            e.std,
            e.min,
            e.max,
            dir.display()
        );
    }
    Ok(())
}

/// Flags of `opac eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A run folder written by `opac train`.
    #[arg(long)]
    pub run: PathBuf,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Seed of the evaluation episodes [default: the run's seed].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Threads of the policy's forward passes [default: the available cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `opac eval`: evaluates the run's saved policy and prints the returns.
pub fn eval(args: EvalArgs) -> anyhow::Result<()> {
    let cfg = RunConfig::read(&args.run)?;
    set_threads(args.threads.unwrap_or_else(available_threads))?;
    let bar = if args.quiet {
        None
    } else {
        Some(crate::cli::progress::Bar::stderr("episodes"))
    };
    let silent = crate::progress::Silent;
    let progress: &dyn crate::progress::Progress = match &bar {
        Some(b) => b,
        None => &silent,
    };
    let (step, e) = evaluate_run(&args.run, args.episodes, args.seed, progress)
        .map_err(flagged)
        .with_context(|| format!("evaluating {}", args.run.display()))?;
    if let Some(b) = &bar {
        b.clear();
    }
    println!(
        "{} on {} at step {step}: mean {:.3} std {:.3} over {} episodes (min {:.3}, max {:.3})",
        cfg.spec.algo, cfg.env, e.mean, e.std, args.episodes, e.min, e.max
    );
    Ok(())
}
