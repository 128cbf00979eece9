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
        .chain([(Algo::Opac, 128)]);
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
        let per_update = (allocations() - count_before) as f64 / MEASURED as f64;
        println!("{algo} ({width} wide): {per_update:.1} allocations per update, live heap grew {grown} B");
        assert!(per_update > 0.0, "the counting allocator is not counting");
        assert!(
            grown <= 0,
            "{algo} ({width} wide): live heap grew by {grown} bytes over {MEASURED} updates"
        );
    }
}
