//! Work inside one pass split across rayon's pool, without changing a single bit.
//!
//! A product `Y = A B` is split by the rows of `Y` (the rows of `A`), and a weight
//! gradient `dW = X^T G` by the rows of `dW` (the columns of `X`): either way every
//! element is still summed over the whole reduction dimension, in the order `gemm`
//! picks from that dimension's length alone, so a block's elements are the whole
//! product's bits (tested below at the engine's shapes for 1 to 16 blocks). Element-wise
//! passes (Adam, Polyak, masks, biases) have no order to keep. So the split may follow
//! the thread count, and one thread runs each pass exactly as a single call: a run's
//! bits do not depend on how many threads computed it.
//!
//! Inside a block, products run on the block's own thread ([`super::context::on_one_thread`]),
//! so that the pool's threads are never asked twice.

use super::context::{current_kernels, on_one_thread, product_threads, with_kernels};
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// Fewest elements an element-wise pass hands to one thread: below it, waking a second
/// thread costs more than the pass.
const MIN_ELEMENTWISE_CHUNK: usize = 1 << 15;

/// Fewest rows of a product given to one block: a block of fewer rows than gemm's
/// register tile would leave most of it idle (and gemm sums blocks of one or two rows
/// in another order).
pub(crate) const MIN_BLOCK_ROWS: usize = 8;

/// Fewest columns of a product whose rows may be split: with fewer, gemm takes a
/// matrix-vector path whose order of summation depends on the number of rows.
pub(crate) const MIN_SPLIT_COLS: usize = 2;

/// Fewest multiply-adds worth a block of their own (a few microseconds): below it,
/// waking a second thread costs more than it saves.
pub(crate) const MIN_BLOCK_WORK: usize = 1 << 19;

/// The chunks an element-wise pass over `len` elements is split into here: one per
/// thread of the pool (one inside [`on_one_thread`]), none under
/// [`MIN_ELEMENTWISE_CHUNK`] elements. (Finer chunks claimed in turn measured slower,
/// likely because a stretch of a gradient is then stepped by another thread than the one
/// that wrote it.)
pub(crate) fn elementwise_chunks(len: usize) -> Vec<Range<usize>> {
    ranges(len, elementwise_parts(len))
}

/// How many chunks an element-wise pass over `len` elements is split into (see
/// [`elementwise_chunks`]).
pub(crate) fn elementwise_parts(len: usize) -> usize {
    product_threads().min(len / MIN_ELEMENTWISE_CHUNK).max(1)
}

/// How many row blocks a pass over `rows` rows of `work` multiply-adds in all is split
/// into here: one per thread of the pool (one inside [`on_one_thread`]), none under
/// [`MIN_BLOCK_ROWS`] rows or [`MIN_BLOCK_WORK`] multiply-adds.
pub(crate) fn row_blocks(rows: usize, work: usize) -> usize {
    product_threads()
        .min(rows / MIN_BLOCK_ROWS)
        .min(work / MIN_BLOCK_WORK)
        .max(1)
}

/// `0..rows` in the [`row_blocks`] of a pass of `work` multiply-adds, or whole where
/// it `splits` not (a product of fewer than [`MIN_SPLIT_COLS`] output columns).
pub(crate) fn row_ranges(rows: usize, work: usize, splits: bool) -> Vec<Range<usize>> {
    ranges(rows, if splits { row_blocks(rows, work) } else { 1 })
}

/// `0..len` cut into `parts` contiguous ranges whose lengths differ by at most one,
/// the longer ones first.
pub(crate) fn ranges(len: usize, parts: usize) -> Vec<Range<usize>> {
    let parts = parts.max(1);
    let (base, extra) = (len / parts, len % parts);
    let mut start = 0;
    (0..parts)
        .map(|p| {
            let end = start + base + usize::from(p < extra);
            let r = start..end;
            start = end;
            r
        })
        .collect()
}

/// `data` (row-major, `cols` columns) cut into the row ranges `rows`, each as its own
/// mutable slice.
pub(crate) fn split_rows<'a, T>(
    mut data: &'a mut [T],
    cols: usize,
    rows: &[Range<usize>],
) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(rows.len());
    for r in rows {
        let (block, rest) = std::mem::take(&mut data).split_at_mut(r.len() * cols);
        out.push(block);
        data = rest;
    }
    out
}

/// Spins of a thread waiting for the last items of its pass (a few hundred microseconds)
/// before it yields its core between checks.
const SPINS_BEFORE_YIELDING: u32 = 1 << 14;

/// Runs `f` on every item, on the pool's threads when there is more than one item
/// (each item's products then on its own thread), else here.
///
/// The items are claimed in order, each by whichever thread of the pool comes for one
/// first, so that a thread done early takes the next item instead of waiting on a split
/// made in advance. This thread, out of items, spins until the last one is done: a thread
/// of the pool that waits on a join falls asleep after a few dozen yields, and waking it
/// costs tens of microseconds, a few percent of a step that runs a dozen passes.
pub(crate) fn run_blocks<T: Send>(items: Vec<T>, f: impl Fn(T) + Sync + Send) {
    let len = items.len();
    let helpers = product_threads().min(len).saturating_sub(1);
    if helpers == 0 {
        items.into_iter().for_each(f);
        return;
    }
    /// Counts an item done when dropped, also when `f` panics, so that the wait ends
    /// and the scope passes the panic on.
    struct Finished<'a>(&'a AtomicUsize);
    impl Drop for Finished<'_> {
        fn drop(&mut self) {
            self.0.fetch_add(1, Ordering::Release);
        }
    }
    let slots: Vec<Mutex<Option<T>>> = items.into_iter().map(|t| Mutex::new(Some(t))).collect();
    let (next, done) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let work = || {
        while let Some(slot) = slots.get(next.fetch_add(1, Ordering::Relaxed)) {
            let _finished = Finished(&done);
            let item = slot
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .take()
                .expect("each item is claimed once");
            on_one_thread(|| f(item));
        }
    };
    rayon::in_place_scope(|s| {
        for _ in 0..helpers {
            s.spawn(|_| work());
        }
        work();
        // Spins, then, should the wait last (more threads than cores), lets others run.
        let mut spins = 0u32;
        while done.load(Ordering::Acquire) < len {
            if spins < SPINS_BEFORE_YIELDING {
                spins += 1;
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    });
}

/// Runs `f` on one of the pool's threads (here, if this is one, or if the passes run
/// on one thread), with this thread's choice of kernels, the pool's other threads kept
/// awake for it ([`keeping_awake`]): each pass's blocks then start on threads of the
/// pool that take them at once, instead of on a thread that waits for others to wake.
pub(crate) fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if product_threads() == 1 {
        return f();
    }
    if rayon::current_thread_index().is_some() {
        return keeping_awake(f);
    }
    let kernels = current_kernels();
    rayon::scope(|_| with_kernels(kernels, || keeping_awake(f)))
}

/// Runs `f` here (a thread of the pool) while every other thread of the pool waits for
/// its blocks awake: each takes a job that runs whatever work the pool has (the blocks
/// of `f`'s passes) and spins between them, until `f` is done. A thread that has gone
/// to sleep takes tens of microseconds to wake, and between two passes, over the serial
/// work of a step, the pool's threads would otherwise fall asleep.
fn keeping_awake<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    /// Says `f` is done when dropped, also when it panics, so that the jobs end.
    struct Done<'a>(&'a AtomicBool);
    impl Drop for Done<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }
    let done = AtomicBool::new(false);
    let home = rayon::current_thread_index();
    rayon::scope(|s| {
        for _ in 1..rayon::current_num_threads() {
            s.spawn(|_| {
                // The job may come back to `f`'s own thread, waiting for a block of its
                // own: it must not spin there.
                if rayon::current_thread_index() == home {
                    return;
                }
                while !done.load(Ordering::Acquire) {
                    if rayon::yield_now() != Some(rayon::Yield::Executed) {
                        std::hint::spin_loop();
                    }
                }
            });
        }
        let _done = Done(&done);
        f()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::kernels::linear::{gemm, Kernels, View};
    use crate::agents::kernels::transpose::transposed_stride;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// On a pool of three threads, `on_pool`'s passes run on every thread, its value
    /// comes back, and a panic inside it ends the jobs that keep the other threads
    /// awake and reaches the caller, instead of leaving them spinning.
    #[test]
    fn on_pool_runs_on_every_thread_and_lets_a_panic_through() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let threads = pool.install(|| {
            on_pool(|| {
                let seen = std::sync::Mutex::new(std::collections::BTreeSet::new());
                for _ in 0..50 {
                    run_blocks((0..6).collect(), |_: usize| {
                        std::thread::sleep(std::time::Duration::from_millis(1));
                        seen.lock().unwrap().insert(rayon::current_thread_index());
                    });
                }
                seen.into_inner().unwrap().len()
            })
        });
        assert_eq!(threads, 3, "every thread of the pool ran blocks");
        let caught = pool.install(|| {
            std::panic::catch_unwind(|| on_pool(|| -> usize { panic!("inside the step") }))
        });
        assert!(caught.is_err(), "the panic reaches the caller");
    }

    /// On a pool of three threads, every item is run exactly once, whichever thread
    /// claims it, and an item that panics ends the pass and reaches the caller instead of
    /// leaving this thread spinning for it.
    #[test]
    fn run_blocks_runs_each_item_once_and_lets_a_panic_through() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let runs: Vec<AtomicUsize> = (0..100).map(|_| AtomicUsize::new(0)).collect();
        pool.install(|| {
            run_blocks((0..runs.len()).collect(), |i: usize| {
                runs[i].fetch_add(1, Ordering::Relaxed);
            })
        });
        assert!(runs.iter().all(|r| r.load(Ordering::Relaxed) == 1));
        let caught = pool.install(|| {
            std::panic::catch_unwind(|| {
                run_blocks((0..8).collect(), |i: usize| {
                    std::thread::sleep(std::time::Duration::from_millis(1));
                    assert!(i != 5, "item {i}");
                })
            })
        });
        assert!(caught.is_err(), "the panic reaches the caller");
    }

    #[test]
    fn ranges_cover_the_length_in_order_and_differ_by_at_most_one() {
        for (len, parts) in [(256, 2), (256, 3), (7, 3), (5, 8), (0, 2), (1, 1)] {
            let r = ranges(len, parts);
            assert_eq!(r.len(), parts);
            assert_eq!(r.first().unwrap().start, 0);
            assert_eq!(r.last().unwrap().end, len);
            assert!(r.windows(2).all(|w| w[0].end == w[1].start));
            let (lo, hi) = (
                r.iter().map(|r| r.len()).min().unwrap(),
                r.iter().map(|r| r.len()).max().unwrap(),
            );
            assert!(hi - lo <= 1, "{len} in {parts}: {r:?}");
        }
    }

    /// The products of the paper's networks on Hopper-v5 and Humanoid-v5 (batch 256,
    /// hidden 512 or 256, inputs of 14, 11, 365 and 348 columns, outputs of 1, 3, 6 and
    /// 34), as `(m, k, n)`, with odd sizes besides. With `a_transposed`, `A` is the
    /// transpose of a row-major `k x m` matrix (a weight gradient's `X^T`), and the
    /// blocks are its columns.
    const SHAPES: [(usize, usize, usize); 19] = [
        (512, 256, 1),
        (256, 256, 2),
        (256, 14, 1536),
        (256, 512, 512),
        (256, 512, 1),
        (256, 256, 1),
        (256, 1, 512),
        (256, 512, 14),
        (256, 11, 256),
        (256, 256, 6),
        (256, 256, 34),
        (14, 256, 512),
        (512, 256, 512),
        (512, 256, 6),
        (512, 256, 3),
        (365, 256, 256),
        (256, 256, 256),
        (37, 300, 23),
        (16, 300, 23),
    ];

    /// Whatever the row blocks (of at least [`MIN_BLOCK_ROWS`] rows), a product's bits
    /// are the whole product's, on both kernels, with and without accumulation, `A`
    /// row-major or transposed, `B` row-major with its rows `n` or more apart, when `B`
    /// has at least [`MIN_SPLIT_COLS`] columns. This is what lets the split follow the
    /// thread count.
    #[test]
    fn a_product_split_by_rows_has_the_whole_products_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut failures = Vec::new();
        for kernels in [Kernels::Fast, Kernels::Gemm015] {
            for (m, k, n) in SHAPES {
                let mut draw =
                    |len| -> Vec<f32> { (0..len).map(|_| rng.gen_range(-1.0f32..1.0)).collect() };
                let (a, b, c0) = (draw(m * k), draw(k * n), draw(m * n));
                // `B` row-major, and with rows padded as a transposed copy's are.
                let stride = transposed_stride(n);
                let mut b_padded = vec![0.0f32; k * stride];
                for (row, padded) in b.chunks_exact(n).zip(b_padded.chunks_exact_mut(stride)) {
                    padded[..n].copy_from_slice(row);
                }
                let (rows_b, padded_b) = (View::rows(&b, n), View::block(&b_padded, stride, 0));
                let forms = [
                    (false, false, (rows_b, "rows")),
                    (true, false, (rows_b, "rows")),
                    (false, false, (padded_b, "padded rows")),
                    (true, false, (padded_b, "padded rows")),
                    (true, true, (rows_b, "rows")),
                ];
                for (accumulate, a_transposed, (bv, b_form)) in forms {
                    let a_rows = |r: &Range<usize>| match a_transposed {
                        false => View::rows(&a[r.start * k..r.end * k], k),
                        true => View::block_transposed(&a, m, r.start),
                    };
                    let mut whole = c0.clone();
                    on_one_thread(|| {
                        gemm(
                            kernels,
                            (m, k, n),
                            &mut whole,
                            accumulate,
                            a_rows(&(0..m)),
                            bv,
                        )
                    });
                    for parts in 1..=16.min(m / MIN_BLOCK_ROWS).max(1) {
                        let rows = ranges(m, parts);
                        let mut split = c0.clone();
                        for (r, dst) in rows.iter().zip(split_rows(&mut split, n, &rows)) {
                            let a = a_rows(r);
                            on_one_thread(|| {
                                gemm(kernels, (r.len(), k, n), dst, accumulate, a, bv)
                            });
                        }
                        let same = whole
                            .iter()
                            .zip(&split)
                            .all(|(x, y)| x.to_bits() == y.to_bits());
                        if !same && n >= MIN_SPLIT_COLS {
                            failures.push(format!(
                                "{kernels:?} {m}x{k}x{n} (A transposed: {a_transposed}, accumulate: {accumulate}, B in {b_form}) in {parts}"
                            ));
                        }
                    }
                }
            }
        }
        assert!(failures.is_empty(), "{failures:#?}");
    }
}
