//! `opac`: the paper "Opportunistic Actor-Critic (OPAC) with Clipped Triple Q-learning",
//! made real and checkable.
//!
//! - [`targets`]: the target rules (`min`, `mst`, `mean`, TADD), written once.
//! - [`theory`]: the paper's closed forms; [`montecarlo`]: the estimators that check them.
//! - [`envs`]: Gymnasium-shaped environments.
//! - [`plot`]: the figures.
//! - [`cli`]: the `opac` command line; [`alloc_count`]: the counting allocator it runs on.

pub mod agents;
pub mod alloc_count;
pub mod cli;
pub mod envs;
pub mod experiments;
pub mod montecarlo;
pub mod plot;
pub mod tabular;
pub mod targets;
pub mod theory;
