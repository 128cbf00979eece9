//! The `opac` command line: one subcommand a module, each parsing its own flags and
//! returning a typed error that `main` prints before exiting non-zero.

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

pub mod bench;
pub mod envs;
pub mod flags;
pub mod progress;
pub mod render;
pub mod report;
pub mod status;
pub mod sweep;
pub mod tabular;
pub mod theory;
pub mod train;

/// The `opac` command line: one subcommand.
#[derive(Debug, Parser)]
#[command(
    name = "opac",
    version,
    about = "Opportunistic Actor-Critic with Clipped Triple Q-learning"
)]
pub struct Cli {
    /// The subcommand to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands, each with its own flags.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Check the paper's closed forms against Monte-Carlo estimates.
    Theory(theory::TheoryArgs),
    /// Run every (algorithm, task, seed) of a sweep, here or as a Slurm job array.
    Sweep(Box<sweep::SweepArgs>),
    /// Learning curves, Tables 1-3 and few-seed statistics from sweep folders.
    Report(report::ReportArgs),
    /// List the tasks with their observation and action sizes and bounds.
    Envs(envs::EnvsArgs),
    /// Step a task through the actions of a CSV file, printing one JSON line a step.
    Rollout(envs::RolloutArgs),
    /// Tabular Clipped Triple Q-learning and its relatives on finite MDPs with exact Q*.
    Tabular(Box<tabular::TabularArgs>),
    /// Train OPAC, SAC, TD3, TADD or an ablation on a task.
    Train(Box<train::TrainArgs>),
    /// Evaluate the saved policy of a run folder.
    Eval(train::EvalArgs),
    /// Draw a run's policy as an animated GIF or PNG frames (headless, through EGL).
    Render(Box<render::RenderArgs>),
    /// Time the real training step of a preset on a task's shapes, part by part.
    Bench(bench::BenchArgs),
    /// Say where the run in a folder stands: finished, resumable, unstarted, absent.
    Status(status::StatusArgs),
}

/// Parses the arguments, runs the subcommand and returns the process exit code.
pub fn main() -> i32 {
    let command = Cli::command().mut_subcommand("train", train::document_defaults);
    let cli = Cli::from_arg_matches(&command.get_matches()).unwrap_or_else(|e| e.exit());
    let result = match cli.command {
        Command::Theory(args) => theory::run(args),
        Command::Sweep(args) => sweep::run(*args),
        Command::Report(args) => report::run(args),
        Command::Envs(args) => envs::run_envs(args),
        Command::Rollout(args) => envs::run_rollout(args),
        Command::Tabular(args) => tabular::run(*args),
        Command::Train(args) => train::run(*args),
        Command::Eval(args) => train::eval(args),
        Command::Render(args) => render::run(*args),
        Command::Bench(args) => bench::run(args),
        Command::Status(args) => status::run(args),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {}", message(&e));
            2
        }
    }
}

/// The error and its causes joined by `: `, each cause left out where the text before it
/// already says it (many errors spell their cause in their own message).
fn message(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::message;

    #[test]
    fn a_cause_the_message_spells_is_said_once() {
        let os = std::io::Error::new(std::io::ErrorKind::StorageFull, "No space left on device");
        let e = anyhow::Error::new(crate::run_folder::RunFolderError::Io {
            path: "run/checkpoint/state.safetensors".into(),
            source: os,
        })
        .context("checkpointing");
        let m = message(&e);
        assert_eq!(
            m,
            "checkpointing: run/checkpoint/state.safetensors: No space left on device"
        );
        let plain = anyhow::anyhow!("outer").context("context");
        assert_eq!(message(&plain), "context: outer");
    }
}
