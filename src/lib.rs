//! `opac`: the paper "Opportunistic Actor-Critic (OPAC) with Clipped Triple Q-learning",
//! made real and checkable.
//!
//! The modules, by layer (each uses only those of its own layer or above it):
//!
//! - always (`--no-default-features`):
//!   - [`targets`]: the target rules (`min`, `mst`, `mean`, TADD), written once and used
//!     by the tabular learners, the deep engine and the theory checks;
//!   - [`theory`]: the paper's closed forms; [`montecarlo`]: the estimators that check
//!     them;
//!   - [`tabular`]: finite MDPs with exact `Q*` and the tabular learners (Theorem 1);
//!   - [`plot`]: the figures; [`alloc_count`]: a counting global allocator;
//!     [`atomic_file`]: files written whole or not at all;
//!     [`resources`]: memory estimates checked before allocating; [`progress`]: the
//!     hook long loops report their progress through; [`tensorboard`]: TensorBoard
//!     event files of scalars.
//! - feature `deep` or `experiments`:
//!   - [`config`]: what a run is, the engine's hyper-parameters with the paper's presets
//!     and the run around them;
//!   - [`run_folder`]: the files a run leaves, written by the trainer and read by
//!     everything else.
//! - feature `experiments`: [`experiments`], sweeps (local and Slurm), statistics and
//!   reports, without the deep engine.
//! - feature `deep` or `mujoco`: [`envs`], Gymnasium-shaped environments (the toy task;
//!   with `mujoco`, the six MuJoCo v5 tasks).
//! - feature `deep`: [`agents`], the deep engine (OPAC, SAC, TD3, TADD and the
//!   ablations), its training loop and measurements.
//! - feature `render` (implies `mujoco`): [`render`], headless pictures of the MuJoCo
//!   tasks as Gymnasium draws them, PNG frames and GIFs (with `deep`, of a run's policy).
//! - feature `cli` (default): [`cli`], the `opac` command line, a thin layer over the
//!   library.
//!
//! A theory-only user depends on `opac = { version = "0.1", default-features = false }`.

#![warn(missing_docs)]
// docs.rs (nightly, `--cfg docsrs`) marks each feature-gated item with its feature.
#![cfg_attr(docsrs, feature(doc_cfg))]
// The map above links the feature-gated modules, which a smaller build leaves out.
#![cfg_attr(not(feature = "cli"), allow(rustdoc::broken_intra_doc_links))]

#[cfg(feature = "deep")]
pub mod agents;
pub mod alloc_count;
pub mod atomic_file;
#[cfg(feature = "cli")]
pub mod cli;
#[cfg(any(feature = "deep", feature = "experiments"))]
pub mod config;
#[cfg(any(feature = "deep", feature = "mujoco"))]
pub mod envs;
#[cfg(feature = "experiments")]
pub mod experiments;
pub mod montecarlo;
pub mod plot;
pub mod progress;
#[cfg(feature = "render")]
pub mod render;
pub mod resources;
#[cfg(any(feature = "deep", feature = "experiments"))]
pub mod run_folder;
pub mod tabular;
pub mod targets;
pub mod tensorboard;
pub mod theory;
