//! One training update (`Engine::update`, everything Algorithm 1's inner loop does) of
//! Table 4's presets on Hopper-v5's shapes (11-D observation, 3-D action in [-1, 1]),
//! next to the 1024 x 1024 f32 product through the layers' kernels (the ceiling) and
//! through dfdx's own `matmul`.
//! `opac bench` splits the same step into its parts.
//!
//!     RAYON_NUM_THREADS=1 cargo bench --bench train_step

use criterion::{criterion_group, criterion_main, Criterion};
use dfdx::prelude::*;
use opac::agents::kernels::linear::{gemm, Kernels, View};
use opac::agents::measure::bench::random_replay;
use opac::agents::tensor::{device, mat};
use opac::agents::Engine;
use opac::config::spec::{Algo, Spec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OBS: usize = 11;
const LOW: [f64; 3] = [-1.0; 3];
const HIGH: [f64; 3] = [1.0; 3];

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let replay = random_replay(20_000, OBS, &LOW, &HIGH, &mut rng);
    for algo in [Algo::Opac, Algo::Sac, Algo::Td3] {
        let spec = Spec::preset(algo);
        let mut engine = Engine::new(spec.clone(), OBS, &LOW, &HIGH, 1).unwrap();
        let batch = replay.sample(spec.batch_size, &mut rng);
        // Two updates per iteration: one with and one without the delayed actor (D = 2).
        c.bench_function(&format!("Hopper-v5/{algo}/two updates"), |b| {
            b.iter(|| {
                engine.update(&batch).unwrap();
                engine.update(&batch).unwrap()
            })
        });
    }
    let dev = device();
    let n = 1024;
    let mut draw = || (0..n * n).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let (a, b): (Vec<f32>, Vec<f32>) = (draw(), draw());
    let mut out = vec![0.0f32; n * n];
    c.bench_function(
        "matmul 1024x1024 f32 (gemm 0.19, the layers' kernels), 2.147 GFLOP",
        |bch| {
            bch.iter(|| {
                let (x, w) = (View::rows(&a, n), View::rows(&b, n));
                gemm(Kernels::Fast, (n, n, n), &mut out, false, x, w)
            })
        },
    );
    let (a, b) = (mat(&dev, a, n, n), mat(&dev, b, n, n));
    c.bench_function("matmul 1024x1024 f32 (dfdx), 2.147 GFLOP", |bch| {
        bch.iter(|| a.clone().matmul(b.clone()))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
