//! A hook through which long library loops say how far they have got, so that a front
//! end can draw a progress bar without the library depending on one (the command line
//! draws it with indicatif; this layer builds without it).
//!
//! A loop calls [`Progress::set_total`] once with the work ahead, in its own units
//! (samples, updates, resamples), then [`Progress::advance`] as parts of it finish; the
//! advances of one count sum to its total. A computation in several stages starts a new
//! count with another `set_total`, and may name the stage with [`Progress::stage`].
//! Loops call `advance` every few thousand units at most, so the hook costs nothing
//! measurable. Every long loop takes one (`progress: &dyn Progress`); [`Silent`]
//! ignores everything, for callers that draw nothing.

/// Receives the progress of a long computation. Implementations use interior
/// mutability (the loops hold only `&dyn Progress`) and must be `Sync`, so that a
/// parallel loop can share one.
pub trait Progress: Sync {
    /// Starts a count of `total` units of work (replacing any earlier count).
    fn set_total(&self, total: u64);
    /// `n` more units are done.
    fn advance(&self, n: u64);
    /// Names the stage now running (e.g. the claim being estimated); ignored by default.
    fn stage(&self, _what: &str) {}
}

/// The hook that ignores everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Progress for Silent {
    fn set_total(&self, _total: u64) {}
    fn advance(&self, _n: u64) {}
}

#[cfg(test)]
pub(crate) mod testing {
    use super::Progress;
    use std::sync::Mutex;

    /// Records every call, for tests that the totals announced are the work done.
    #[derive(Debug, Default)]
    pub(crate) struct Recorder {
        calls: Mutex<Vec<Call>>,
    }

    #[derive(Debug, Clone, PartialEq)]
    pub(crate) enum Call {
        Total(u64),
        Advance(u64),
        Stage(String),
    }

    impl Recorder {
        pub(crate) fn calls(&self) -> Vec<Call> {
            self.calls.lock().unwrap().clone()
        }

        /// Each count as (total, sum of its advances, number of advances); panics on an
        /// advance before any total.
        pub(crate) fn counts(&self) -> Vec<(u64, u64, usize)> {
            let mut out: Vec<(u64, u64, usize)> = Vec::new();
            for c in self.calls() {
                match c {
                    Call::Total(t) => out.push((t, 0, 0)),
                    Call::Advance(n) => {
                        let last = out.last_mut().expect("advance before set_total");
                        last.1 += n;
                        last.2 += 1;
                    }
                    Call::Stage(_) => {}
                }
            }
            out
        }
    }

    impl Progress for Recorder {
        fn set_total(&self, total: u64) {
            self.calls.lock().unwrap().push(Call::Total(total));
        }
        fn advance(&self, n: u64) {
            self.calls.lock().unwrap().push(Call::Advance(n));
        }
        fn stage(&self, what: &str) {
            self.calls
                .lock()
                .unwrap()
                .push(Call::Stage(what.to_string()));
        }
    }
}
