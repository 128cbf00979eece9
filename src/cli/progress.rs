//! The progress bars of the command line, drawn with indicatif on stderr when it is a
//! terminal, and nothing at all when it is not, so that logs and pipes get no escape
//! codes: [`Bar`], the library's [`Progress`] hook of the long commands (`opac theory`,
//! `opac tabular`, `opac report`, `opac eval`), and [`TrainBar`], an [`Observer`] of
//! `opac train`'s runs.

use crate::agents::run::observe::{ObserveError, Observer};
use crate::config::EvalStats;
use crate::progress::Progress;
use indicatif::{HumanCount, ProgressBar, ProgressState, ProgressStyle};
use std::io::IsTerminal;
use std::time::Duration;

/// A bar counting `unit`s, or nothing where stderr is not a terminal.
#[derive(Debug)]
pub struct Bar {
    bar: Option<ProgressBar>,
}

impl Bar {
    /// A bar of `unit`s (`"samples"`, `"updates"`, ...) on stderr if it is a terminal.
    pub fn stderr(unit: &'static str) -> Bar {
        if !std::io::stderr().is_terminal() {
            return Bar { bar: None };
        }
        let style = ProgressStyle::with_template(&format!(
            "{{spinner}} {{bar:30}} {{human_pos}}/{{human_len}} {unit}  {{rate}}  ETA {{eta}}  {{msg}}"
        ))
        .expect("valid template")
        .with_key(
            "rate",
            move |state: &ProgressState, w: &mut dyn std::fmt::Write| {
                // One decimal as `opac train` prints it; thousands separators for the
                // millions of samples a second of `opac theory`.
                let r = state.per_sec();
                let _ = if r >= 1000.0 {
                    write!(w, "{} {unit}/s", HumanCount(r as u64))
                } else {
                    write!(w, "{r:.1} {unit}/s")
                };
            },
        );
        let bar = ProgressBar::no_length().with_style(style);
        // Redraws while a stage without a count (value iteration) runs, so the line moves.
        bar.enable_steady_tick(Duration::from_millis(200));
        Bar { bar: Some(bar) }
    }

    /// Removes the bar (for a stage that the next bar follows).
    pub fn clear(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }

    /// Leaves the bar at its last state (as `opac train` does).
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

impl Progress for Bar {
    fn set_total(&self, total: u64) {
        if let Some(b) = &self.bar {
            b.set_length(total);
            b.set_position(0);
            b.reset_eta();
        }
    }

    fn advance(&self, n: u64) {
        if let Some(b) = &self.bar {
            b.inc(n);
        }
    }

    fn stage(&self, what: &str) {
        if let Some(b) = &self.bar {
            b.set_message(what.to_string());
        }
    }
}

/// `opac train`'s bar: the run's steps with their rate, the time left, and the last
/// evaluation's mean and std; left at its last state when the run finishes.
#[derive(Debug)]
pub struct TrainBar {
    bar: ProgressBar,
}

impl TrainBar {
    /// A bar on stderr (indicatif draws nothing where stderr is not a terminal).
    pub fn stderr() -> TrainBar {
        let style =
            ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {rate}  ETA {eta}  {msg}")
                .expect("valid template")
                // indicatif's own {per_sec} prints four decimals (149.6841/s).
                .with_key(
                    "rate",
                    |state: &ProgressState, w: &mut dyn std::fmt::Write| {
                        let _ = write!(w, "{:.1} steps/s", state.per_sec());
                    },
                );
        TrainBar {
            bar: ProgressBar::new(0).with_style(style),
        }
    }
}

impl Observer for TrainBar {
    fn start(&mut self, step: usize, total: usize) -> Result<(), ObserveError> {
        self.bar.set_length(total as u64);
        self.bar.set_position(step as u64);
        self.bar.reset_eta();
        Ok(())
    }

    fn eval(&mut self, _step: usize, e: &EvalStats) -> Result<(), ObserveError> {
        self.bar
            .set_message(format!("eval {:.1} ± {:.1}", e.mean, e.std));
        Ok(())
    }

    fn step(&mut self, step: usize) -> Result<(), ObserveError> {
        self.bar.set_position(step as u64);
        Ok(())
    }

    fn finish(&mut self, _step: usize) -> Result<(), ObserveError> {
        self.bar.finish();
        Ok(())
    }
}
