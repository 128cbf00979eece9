//! A run: the one environment step that collects a transition ([`collect`]), the loop
//! around it that trains, evaluates, logs and checkpoints ([`trainer`]), what is checked
//! before it starts ([`validate`]), the metric window of its logs (`window`), the seam
//! that watches it ([`observe`]) and the run folder's logs that watch it through it
//! ([`logs`]), exact save and restore ([`checkpoint`]), and a saved
//! run's policy ([`policy`]).

pub mod checkpoint;
pub mod collect;
pub mod error;
pub mod logs;
pub mod observe;
pub mod policy;
pub mod trainer;
pub mod validate;
mod window;
