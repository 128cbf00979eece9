//! The metric window: the sums over the updates of one `log_every` window that become a
//! `train.csv` row (and a checkpoint keeps, so a resumed run's rows are the same).

use crate::agents::engine::Metrics;
use crate::run_folder::TrainRow;
use serde::{Deserialize, Serialize};

/// Sums over the updates of one `log_every` window.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct Window {
    pub(super) updates: u64,
    critic_loss: f64,
    actor_updates: u64,
    actor_loss: f64,
    entropy_updates: u64,
    entropy: f64,
    alpha: f64,
    mean_q: f64,
}

impl Window {
    pub(super) fn add(&mut self, m: &Metrics) {
        self.updates += 1;
        self.critic_loss += m.critic_loss as f64;
        self.mean_q += m.mean_q as f64;
        self.alpha = m.alpha as f64;
        if let Some(a) = m.actor_loss {
            self.actor_updates += 1;
            self.actor_loss += a as f64;
        }
        if let Some(e) = m.entropy {
            self.entropy_updates += 1;
            self.entropy += e as f64;
        }
    }

    pub(super) fn row(&self, step: usize, soft: bool) -> TrainRow {
        let mean = |s: f64, n: u64| if n == 0 { f64::NAN } else { s / n as f64 };
        TrainRow {
            step: step as u64,
            critic_loss: mean(self.critic_loss, self.updates),
            actor_loss: mean(self.actor_loss, self.actor_updates),
            alpha: if soft { self.alpha } else { f64::NAN },
            mean_q: mean(self.mean_q, self.updates),
            entropy: mean(self.entropy, self.entropy_updates),
        }
    }
}
