//! Compute kernels under the networks: the fused dense layer as one dfdx tape op
//! ([`linear`]), the critic ensemble as one ([`ensemble`]), the element-wise passes
//! they and Adam share at the CPU's vector width (`simd`), each thread's choice of
//! kernels and of threads (`context`), the weights written transposed for the
//! input-gradient products (`transpose`), the products that read their right operand
//! unpacked (`unpacked`), and the split of each pass across rayon's pool
//! that leaves every bit as on one thread (`parallel`).

pub(crate) mod context;
pub mod ensemble;
pub mod linear;
pub(crate) mod parallel;
pub(crate) mod simd;
pub(crate) mod transpose;
pub(crate) mod unpacked;
