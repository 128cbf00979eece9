//! Watching a run: the [`Observer`] seam that the trainer reports to, and
//! [`TensorBoard`], which writes what it hears as TensorBoard event files in the run
//! folder's `tb/` under CleanRL's tag names.
//!
//! An observer hears, in order: the run's start (its first step and its length), then
//! at each environment step the training episode that ended there, the update metrics
//! at the logging cadence (`log_every`), the evaluation, the bias measurement, the step
//! itself, and the checkpoint, just before it is written, so that what the observer
//! keeps up to that step can be made durable with it; at the end, the finish. A run
//! resumed from a checkpoint at step `S` starts again at `S` and reports again
//! everything after it. The run folder's CSV logs and curve
//! ([`CsvLogs`](super::logs::CsvLogs)), `opac train`'s progress bar and [`TensorBoard`]
//! are observers; so is a user's own.

use crate::agents::run::collect::EpisodeEnd;
use crate::config::EvalStats;
use crate::run_folder::{BiasRow, TrainRow};
use crate::tensorboard::{EventWriter, TbError};
use std::path::{Path, PathBuf};

/// An observer's failure, which stops the run with the observer's message.
pub type ObserveError = Box<dyn std::error::Error + Send + Sync>;

/// What the trainer reports as a run goes. Every method does nothing by default.
pub trait Observer {
    /// The run starts at environment step `step` (0, or the checkpoint it resumes from)
    /// and trains to `total`.
    fn start(&mut self, step: usize, total: usize) -> Result<(), ObserveError> {
        let _ = (step, total);
        Ok(())
    }

    /// Environment step `step` is done, with what it reported before. Called at every
    /// step: keep it cheap.
    fn step(&mut self, step: usize) -> Result<(), ObserveError> {
        let _ = step;
        Ok(())
    }

    /// A training episode ended at environment step `step`.
    fn episode(&mut self, step: usize, episode: &EpisodeEnd) -> Result<(), ObserveError> {
        let _ = (step, episode);
        Ok(())
    }

    /// The means of the updates of one logging window (the row `train.csv` gets), and
    /// the environment steps per second of this process since it started or resumed.
    fn train(&mut self, row: &TrainRow, steps_per_second: f64) -> Result<(), ObserveError> {
        let _ = (row, steps_per_second);
        Ok(())
    }

    /// The deterministic policy was evaluated at `step` (the row `eval.csv` gets).
    fn eval(&mut self, step: usize, stats: &EvalStats) -> Result<(), ObserveError> {
        let _ = (step, stats);
        Ok(())
    }

    /// Figure 2's bias measurement at `step` (the rows `bias.csv` gets), where the run
    /// measures it.
    fn bias(&mut self, step: usize, rows: &[BiasRow]) -> Result<(), ObserveError> {
        let _ = (step, rows);
        Ok(())
    }

    /// A checkpoint at `step` is about to be written: a resumed run starts after it.
    fn checkpoint(&mut self, step: usize) -> Result<(), ObserveError> {
        let _ = step;
        Ok(())
    }

    /// The run reached its last step, `step`, and wrote its final checkpoint.
    fn finish(&mut self, step: usize) -> Result<(), ObserveError> {
        let _ = step;
        Ok(())
    }
}

/// Scalars of a run as TensorBoard event files in `<run>/tb/`, with CleanRL's tags:
/// `charts/episodic_return`, `charts/episodic_length`, `charts/SPS`, `losses/qf_loss`
/// (the mean over critics of each critic's loss), `losses/qf1_values` (mean `Q_1` on
/// the batches), `losses/actor_loss`, `losses/alpha`; beside them `losses/entropy` and
/// the evaluations under `eval/`: `eval/mean_return`, `eval/std_return`,
/// `eval/min_return`, `eval/max_return`. A quantity that does not apply (alpha without
/// soft targets, say) is not written.
pub struct TensorBoard {
    writer: EventWriter,
}

impl TensorBoard {
    /// Opens `<run>/tb/` for a run that starts at `step` (0, or the checkpoint it resumes
    /// from): events after `step`, which the resumed run reports again, are dropped
    /// first, and new events go on in the folder's last event file.
    pub fn open(run: &Path, step: usize) -> Result<TensorBoard, TbError> {
        let dir: PathBuf = run.join(crate::run_folder::TENSORBOARD);
        crate::tensorboard::truncate_after(&dir, step as i64)?;
        let writer = EventWriter::open(&dir, &crate::run_folder::hostname())?;
        Ok(TensorBoard { writer })
    }

    /// The event file written to.
    pub fn path(&self) -> &Path {
        self.writer.path()
    }

    fn write(&mut self, step: usize, scalars: &[(&str, f64)]) -> Result<(), ObserveError> {
        let finite: Vec<(&str, f64)> = scalars
            .iter()
            .copied()
            .filter(|(_, v)| v.is_finite())
            .collect();
        if !finite.is_empty() {
            self.writer.scalars(step as i64, &finite)?;
        }
        Ok(())
    }
}

impl Observer for TensorBoard {
    fn episode(&mut self, step: usize, episode: &EpisodeEnd) -> Result<(), ObserveError> {
        self.write(
            step,
            &[
                ("charts/episodic_return", episode.ret),
                ("charts/episodic_length", episode.length as f64),
            ],
        )
    }

    fn train(&mut self, row: &TrainRow, steps_per_second: f64) -> Result<(), ObserveError> {
        self.write(
            row.step as usize,
            &[
                ("charts/SPS", steps_per_second),
                ("losses/qf_loss", row.critic_loss),
                ("losses/qf1_values", row.mean_q),
                ("losses/actor_loss", row.actor_loss),
                ("losses/alpha", row.alpha),
                ("losses/entropy", row.entropy),
            ],
        )
    }

    fn eval(&mut self, step: usize, stats: &EvalStats) -> Result<(), ObserveError> {
        self.write(
            step,
            &[
                ("eval/mean_return", stats.mean),
                ("eval/std_return", stats.std),
                ("eval/min_return", stats.min),
                ("eval/max_return", stats.max),
            ],
        )
    }

    fn checkpoint(&mut self, _step: usize) -> Result<(), ObserveError> {
        Ok(self.writer.flush()?)
    }
}
