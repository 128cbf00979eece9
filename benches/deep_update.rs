//! One engine update (Algorithm 1's inner loop: targets, every critic, and the actor,
//! alpha and Polyak half the time) at Table 4's sizes, on InvertedPendulum-v5's shapes
//! (4-D observation, 1-D action).
//!
//!     RAYON_NUM_THREADS=1 cargo bench --bench deep_update

use criterion::{criterion_group, criterion_main, Criterion};
use opac::agents::replay::ReplayBuffer;
use opac::agents::Engine;
use opac::config::spec::{Algo, Spec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn replay() -> ReplayBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut b = ReplayBuffer::new(5_000, 4, 1, None);
    for _ in 0..5_000 {
        let o: Vec<f64> = (0..4).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let n: Vec<f64> = (0..4).map(|_| rng.gen_range(-1.0..1.0)).collect();
        b.push(&o, &[rng.gen_range(-3.0..3.0)], 1.0, &n, false, false, None);
    }
    b
}

fn bench(c: &mut Criterion) {
    let buffer = replay();
    for algo in [Algo::Opac, Algo::Sac, Algo::Td3, Algo::Tadd] {
        let spec = Spec::preset(algo);
        let mut engine = Engine::new(spec.clone(), 4, &[-3.0], &[3.0], 1).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let batch = buffer.sample(spec.batch_size, &mut rng);
        c.bench_function(
            &format!("update/{algo} {:?} batch {}", spec.hidden, spec.batch_size),
            |b| b.iter(|| engine.update(&batch).unwrap()),
        );
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
