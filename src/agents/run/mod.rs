//! A run: the one environment step that collects a transition ([`collect`]), the loop
//! around it that trains, evaluates, logs and checkpoints ([`trainer`]), the seam that
//! watches it ([`observe`]), and exact save and restore ([`checkpoint`]).

pub mod checkpoint;
pub mod collect;
pub mod observe;
pub mod trainer;
