//! Throughput of the target rules over a buffer of a million triples (the Monte-Carlo
//! kernel), and of a whole seeded estimate (drawing included).
//!
//! `cargo bench --bench montecarlo`; criterion prints elements/s, where an element is one
//! value (three per triple). The goal is >= 1e8 values/s for mst on one core.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use opac::montecarlo::{estimate_rows, fill_uniform, mean_over_rows};
use opac::progress::Silent;
use opac::targets::{mean_unchecked, min_unchecked, mst_unchecked, RuleKind, TargetRule};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const TRIPLES: usize = 1_000_000;

fn rules(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut values = vec![0.0f64; 3 * TRIPLES];
    fill_uniform(&mut rng, &mut values, 0.5);
    let mut g = c.benchmark_group("rule_over_1M_triples");
    g.throughput(Throughput::Elements(values.len() as u64));
    g.bench_function("mst", |b| {
        b.iter(|| mean_over_rows(black_box(&values), 3, mst_unchecked))
    });
    g.bench_function("min", |b| {
        b.iter(|| mean_over_rows(black_box(&values), 3, min_unchecked))
    });
    g.bench_function("mean", |b| {
        b.iter(|| mean_over_rows(black_box(&values), 3, mean_unchecked))
    });
    let rule = TargetRule::new(RuleKind::Mst, 3, 0.5).unwrap();
    let mut out = vec![0.0f64; TRIPLES];
    g.bench_function("TargetRule::apply_rows(mst)", |b| {
        b.iter(|| rule.apply_rows(black_box(&values), &mut out).unwrap())
    });
    g.finish();

    let mut g = c.benchmark_group("estimate_with_draws");
    g.throughput(Throughput::Elements(3 * TRIPLES as u64));
    g.sample_size(20);
    g.bench_function("mst_1M_triples_uniform", |b| {
        b.iter(|| {
            estimate_rows(
                TRIPLES,
                7,
                3,
                |r, mut row| fill_uniform(r, row.as_slice_mut().unwrap(), 0.5),
                mst_unchecked,
                &Silent,
            )
        })
    });
    g.finish();
}

criterion_group!(benches, rules);
criterion_main!(benches);
