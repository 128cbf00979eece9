//! Measurements of a trained or training engine: Figure 2's Q-bias against Monte-Carlo
//! returns ([`q_bias`]), and where the time of a training step goes ([`mod@bench`]).

pub mod bench;
pub mod q_bias;
