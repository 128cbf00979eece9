//! The training step holds no more heap after many updates than after a few: nothing
//! accumulates per step (dfdx's allocation cache did, before it was turned off). This
//! binary runs on the counting allocator and holds one test, so no other test's
//! allocations mix into the count.
//!
//! What it does not claim: zero allocations per step. dfdx 0.13's tape boxes one
//! closure per recorded op and allocates every tensor it creates; the test prints the
//! count per update, and `opac bench` reports it for the paper's shapes.

use opac::agents::measure::bench::random_replay;
use opac::agents::replay::Batch;
use opac::agents::Engine;
use opac::alloc_count::{allocations, live_bytes, Counting};
use opac::config::spec::{Algo, Spec};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const SEED: u64 = 5;
/// Updates before the first reading, on each thread of the pool: every buffer reused
/// across steps reaches its size.
const WARMUP: usize = 20;
/// Updates between the two readings (an even number, so the delayed actor ran as often
/// before each reading's step).
const MEASURED: usize = 200;
/// Width from which the passes split into row blocks on the pool's threads.
const SPLIT_WIDTH: usize = 128;
/// Bytes a step would have to keep, on average, to be told from the pooled buffers'
/// occasional rises where the passes split: one 64-float buffer.
const SPLIT_LEAK_BYTES: usize = 256;

#[test]
fn live_heap_does_not_grow_over_training_steps() {
    let (low, high) = ([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]);
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let replay = random_replay(2_000, 11, &low, &high, &mut rng);
    // Every preset at small sizes, and OPAC at sizes whose passes split into row blocks
    // on the pool's threads (when the machine has more than one core).
    let cases = Algo::ALL
        .iter()
        .map(|&algo| (algo, 64))
        .chain([(Algo::Opac, SPLIT_WIDTH)]);
    for (algo, width) in cases {
        let mut spec = Spec::preset(algo);
        spec.hidden = vec![width, width];
        spec.batch_size = width;
        let mut engine = Engine::new(spec, 11, &low, &high, SEED).unwrap();
        let mut batch = Batch::default();
        // gemm gives each thread that runs a product a packing buffer the size of the L2
        // cache, once; an update may run on any thread of the pool, so every thread runs
        // warm-up updates of its own (one at a time), not only those the pool picks.
        let warm = Mutex::new((&mut engine, &mut rng, &mut batch));
        rayon::broadcast(|_| {
            let mut warm = warm.lock().unwrap();
            let (engine, rng, batch) = &mut *warm;
            for _ in 0..WARMUP {
                replay.sample_into(width, rng, batch);
                engine.update(batch).unwrap();
            }
        });
        let mut step = |engine: &mut Engine| {
            replay.sample_into(width, &mut rng, &mut batch);
            engine.update(&batch).unwrap();
        };
        let (live_before, count_before) = (live_bytes(), allocations());
        for _ in 0..MEASURED {
            step(&mut engine);
        }
        let grown = live_bytes() - live_before;
        // Where the passes split, the two threads' interleaving decides how many pooled
        // buffers are in use at once, so the pool's high-water mark may still rise by a
        // buffer now and then after warm-up (one of 16 KB at 128 wide, in most windows
        // of 200 updates with another process on the cores), within its bound of 64
        // buffers. A leak grows every step instead: below SPLIT_LEAK_BYTES a step is too
        // little to tell from those rises.
        let allowed = if width >= SPLIT_WIDTH {
            (MEASURED * SPLIT_LEAK_BYTES) as i64
        } else {
            0
        };
        let per_update = (allocations() - count_before) as f64 / MEASURED as f64;
        println!("{algo} ({width} wide): {per_update:.1} allocations per update, live heap grew {grown} B");
        assert!(per_update > 0.0, "the counting allocator is not counting");
        assert!(
            grown <= allowed,
            "{algo} ({width} wide): live heap grew by {grown} bytes over {MEASURED} updates \
             (allowed {allowed})"
        );
    }
}
