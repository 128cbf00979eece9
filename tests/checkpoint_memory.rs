//! What a checkpoint costs in memory beyond what the run holds: writing streams the
//! replay buffer to the file, resuming reads it straight into the buffer, and loading the
//! networks for `opac eval` reads no replay at all. Measured with the counting allocator
//! (its tests one at a time, so no other test's allocations mix into a peak); and
//! the engine's memory estimate, which runs are refused by, against the peak it covers.

use opac::agents::kernels::linear::release_buffers;
use opac::agents::replay::ReplayBuffer;
use opac::agents::run::checkpoint;
use opac::agents::Engine;
use opac::alloc_count::{peak_live_bytes, reset_peak, Counting};
use opac::config::spec::{Algo, Spec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The tests run one at a time, so that one's allocations never count in another's peak.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

const SEED: u64 = 13;
/// Hopper-v5's sizes, with its physics state stored: 202 bytes a transition.
const OBS: usize = 11;
const ACT: usize = 3;
const PHYS: (usize, usize) = (6, 6);
/// About 40 MB of replay, large against the networks below.
const TRANSITIONS: usize = 200_000;
/// Allowed beyond the networks' own size: the staging buffers, the header, meta.json.
const SLACK: i64 = 1 << 20;

fn engine(seed: u64) -> Engine {
    let mut spec = Spec::preset(Algo::Opac);
    spec.hidden = vec![64, 64];
    let (low, high) = ([-1.0; ACT], [1.0; ACT]);
    Engine::new(spec, OBS, &low, &high, seed).unwrap()
}

fn params_bytes(e: &Engine) -> i64 {
    let floats: usize = e.named_params().iter().map(|(_, p)| p.as_vec().len()).sum();
    floats as i64 * 4
}

fn filled_replay() -> ReplayBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let mut r = ReplayBuffer::new(TRANSITIONS, OBS, ACT, Some(PHYS));
    let mut v = |n: usize| {
        (0..n)
            .map(|_| rng.gen_range(-1.0..1.0))
            .collect::<Vec<f64>>()
    };
    for i in 0..TRANSITIONS {
        let (o, a, n, q, qv) = (v(OBS), v(ACT), v(OBS), v(PHYS.0), v(PHYS.1));
        r.push(&o, &a, o[0], &n, i % 97 == 0, i % 89 == 0, Some((&q, &qv)));
    }
    r
}

#[test]
fn checkpoints_stream_and_eval_reads_no_replay() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::temp_dir().join(format!("opac-ckmem-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let saved_engine = engine(SEED);
    let replay = filled_replay();
    let params = params_bytes(&saved_engine);

    let before = reset_peak();
    checkpoint::save(&dir, 7, &saved_engine, &replay, serde_json::json!({})).unwrap();
    let write_extra = peak_live_bytes() - before;
    let file = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .find(|e| e.file_name().to_string_lossy().starts_with("state-"))
        .unwrap()
        .path();
    let file_bytes = std::fs::metadata(&file).unwrap().len() as i64;
    println!(
        "checkpoint {file_bytes} bytes (networks {params}); extra while writing {write_extra}"
    );
    // Writing copies each network once (dfdx's tensors hand out copies), never the replay.
    assert!(
        write_extra <= params + SLACK,
        "writing held {write_extra} extra bytes; networks are {params}"
    );
    assert!(file_bytes > 20 * params, "the replay dominates the file");

    let mut resumed = engine(SEED + 1);
    let mut into = ReplayBuffer::new(TRANSITIONS, OBS, ACT, Some(PHYS));
    let before = reset_peak();
    let (step, _) = checkpoint::load(&dir, &mut resumed, &mut into).unwrap();
    let read_extra = peak_live_bytes() - before;
    println!("extra while resuming {read_extra}");
    assert_eq!(step, 7);
    assert_eq!(into, replay, "the replay reads back exactly");
    // The networks and three sets of Adam moments are read whole, then assigned.
    assert!(
        read_extra <= 4 * params + SLACK,
        "resuming held {read_extra} extra bytes; networks are {params}"
    );

    let mut evaluated = engine(SEED + 2);
    let before = reset_peak();
    let step = checkpoint::load_networks(&dir, &mut evaluated).unwrap();
    let eval_extra = peak_live_bytes() - before;
    println!("extra while loading the networks {eval_extra}");
    assert_eq!(step, 7);
    assert!(
        eval_extra <= 2 * params + SLACK,
        "loading the networks held {eval_extra} extra bytes of a {file_bytes}-byte file"
    );
    for ((name, a), (_, b)) in saved_engine
        .named_params()
        .into_iter()
        .zip(evaluated.named_params())
    {
        assert_eq!(a.as_vec(), b.as_vec(), "{name}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// [`Engine::memory_estimate`] against the heap an engine holds through its first
/// updates (the actor's included, policy delay 2): the estimate covers the peak and is
/// not far above it.
#[test]
fn the_engines_memory_estimate_covers_its_peak() {
    use opac::agents::measure::bench::random_replay;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (low, high) = ([-1.0; ACT], [1.0; ACT]);
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let replay = random_replay(2_000, OBS, &low, &high, &mut rng);
    for algo in Algo::ALL {
        let mut spec = Spec::preset(algo);
        spec.hidden = vec![128, 128];
        let batch = replay.sample(spec.batch_size, &mut rng);
        let estimate = Engine::memory_estimate(&spec, OBS, ACT) as i64;
        // The kernels' buffers, kept across engines, would otherwise carry the last
        // algorithm's scratch space over into this one's.
        release_buffers();
        let before = reset_peak();
        let mut e = Engine::new(spec, OBS, &low, &high, SEED).unwrap();
        for _ in 0..4 {
            e.update(&batch).unwrap();
        }
        let peak = peak_live_bytes() - before;
        println!("{algo}: peak {peak} bytes, estimate {estimate}");
        assert!(
            peak <= estimate,
            "{algo}: peak {peak} above the estimate {estimate}"
        );
        assert!(
            estimate <= 3 * peak,
            "{algo}: estimate {estimate} over 3 x the peak {peak}"
        );
    }
}
