//! Compute kernels under the networks: the fused dense layer as one dfdx tape op
//! ([`linear`]) and the AVX-512 element-wise passes it and Adam share (`simd`).

pub mod linear;
pub(crate) mod simd;
