//! What the passes on this thread run with: which kernels compute the dense layers'
//! products, and whether those products may use rayon's pool or this thread alone.
//! Both are thread-local settings, set for the length of a closure.

use std::cell::Cell;
use std::thread::LocalKey;

/// What computes a dense layer (see [`super::linear`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernels {
    /// The fused op, products by `gemm` 0.19 (AVX-512 where the CPU has it).
    Fast,
    /// The fused op, products by `gemm` 0.15 exactly as dfdx calls it.
    Gemm015,
    /// dfdx's own `matmul`, broadcast sum and `relu`.
    Dfdx,
}

thread_local! {
    static KERNELS: Cell<Kernels> = const { Cell::new(Kernels::Fast) };
    /// Threads of the products on this thread, when [`on_one_thread`] says so.
    static ONE_THREAD: Cell<bool> = const { Cell::new(false) };
}

/// The kernels in force on this thread (see [`with_kernels`]).
pub(crate) fn current_kernels() -> Kernels {
    KERNELS.with(Cell::get)
}

/// Runs `f` with this thread's `cell` set to `value`, and puts the old value back after
/// it, also when `f` panics.
fn with_cell_set<T: Copy + 'static, R>(
    cell: &'static LocalKey<Cell<T>>,
    value: T,
    f: impl FnOnce() -> R,
) -> R {
    struct Restore<T: Copy + 'static>(&'static LocalKey<Cell<T>>, T);
    impl<T: Copy + 'static> Drop for Restore<T> {
        fn drop(&mut self) {
            self.0.with(|c| c.set(self.1));
        }
    }
    let _restore = Restore(cell, cell.with(|c| c.replace(value)));
    f()
}

/// Runs `f` with dense layers computed by `kernels` on this thread.
pub fn with_kernels<R>(kernels: Kernels, f: impl FnOnce() -> R) -> R {
    with_cell_set(&KERNELS, kernels, f)
}

/// Runs `f` with the products of the fused layers ([`Kernels::Fast`] and
/// [`Kernels::Gemm015`]) on this thread computed on this thread alone, whatever rayon's
/// pool holds: the one-thread side of `opac bench`'s speed-up, timed in the same
/// process as the pool's side.
pub fn on_one_thread<R>(f: impl FnOnce() -> R) -> R {
    with_cell_set(&ONE_THREAD, true, f)
}

/// The threads a product may use here: rayon's pool's, or 1 inside [`on_one_thread`].
pub(crate) fn product_threads() -> usize {
    if ONE_THREAD.with(Cell::get) {
        1
    } else {
        rayon::current_num_threads()
    }
}
