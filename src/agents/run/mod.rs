//! A run: the one environment step that collects a transition ([`collect`]), the loop
//! around it that trains, evaluates, logs and checkpoints ([`trainer`]), and exact save
//! and restore ([`checkpoint`]).

pub mod checkpoint;
pub mod collect;
pub mod trainer;
