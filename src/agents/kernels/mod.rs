//! Compute kernels under the networks: the fused dense layer as one dfdx tape op
//! ([`linear`]), the critic ensemble as one ([`ensemble`]), and the
//! element-wise passes they and Adam share at the CPU's vector width (`simd`).

pub mod ensemble;
pub mod linear;
pub(crate) mod parallel;
pub(crate) mod simd;
