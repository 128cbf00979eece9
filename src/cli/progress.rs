//! The progress bar of the long commands (`opac theory`, `opac tabular`, `opac report`):
//! the library's [`Progress`] hook drawn with indicatif on stderr, in the look of
//! `opac train`'s bar, when stderr is a terminal; nothing at all when it is not, so
//! that logs and pipes get no escape codes.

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
