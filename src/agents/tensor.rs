//! The tensor types every layer of the engine shares: run-time shaped `f32` matrices on
//! dfdx's CPU device, with or without a tape.

use dfdx::prelude::*;

/// A run-time shaped matrix without a tape.
pub type Mat<T = NoneTape> = Tensor<(usize, usize), f32, Cpu, T>;
/// A traced matrix.
pub type Traced = Mat<OwnedTape<f32, Cpu>>;

/// The device all networks live on (one per process is enough: `Cpu` is cheap to clone).
/// dfdx's allocation cache stays off: it keeps every freed buffer for reuse by an
/// allocation of the same length, including buffers of tensors made from our own
/// vectors (batches, layer outputs) that no later allocation asks for; with it on, the
/// fused layers' outputs grew the process by 8 MB a step (`tests/steady_state_memory.rs`
/// fails then), and before them it grew by about 65 KB a step.
pub fn device() -> Cpu {
    Cpu::default()
}

/// A matrix from row-major data.
pub fn mat(dev: &Cpu, data: Vec<f32>, rows: usize, cols: usize) -> Mat {
    debug_assert_eq!(data.len(), rows * cols);
    dev.tensor_from_vec(data, (rows, cols))
}

/// A copy of `m` with a fresh id.
pub fn fresh(m: &Mat) -> Mat {
    let (r, c) = *m.shape();
    mat(m.device(), m.as_vec(), r, c)
}
