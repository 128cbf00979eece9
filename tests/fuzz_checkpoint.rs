//! The checkpoint's readers fed damaged files: the tensor file (safetensors) and
//! `meta.json`. Every case must end in a typed error or a correct read, never a panic,
//! and never allocate out of proportion to the files' size.
//!
//! Cases, from a valid checkpoint of a small engine and a 40-transition replay:
//! - truncation of each file at every length (every one must be refused: a truncated
//!   file is never a checkpoint);
//! - [`FLIPS`] single bit flips of each file, positions drawn from ChaCha8 seeded
//!   [`SEED`];
//! - structured damage to the header and to `meta.json`: huge, negative and non-finite
//!   numbers, wrong shapes and dtypes, ranges past the end, deep nesting, duplicate
//!   keys, a tensor file named outside the folder.
//!
//! Allocation bound: the peak live bytes of one load, beyond what was live before it,
//! stay under [`ALLOC_FACTOR`] times the two files' size plus [`ALLOC_SLACK`] (the
//! largest measured is printed).

use opac::agents::replay::ReplayBuffer;
use opac::agents::run::checkpoint::{self, CheckpointError};
use opac::agents::Engine;
use opac::alloc_count::{peak_live_bytes, reset_peak, Counting};
use opac::config::spec::{Algo, Spec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The tests run one at a time, so that one's allocations never count in another's peak.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

const SEED: u64 = 0x00c4_ec70;
/// Bit flips per file.
const FLIPS: usize = 1000;
const ALLOC_FACTOR: i64 = 8;
const ALLOC_SLACK: i64 = 256 << 10;
const OBS: usize = 3;
const ACT: usize = 2;

fn engine() -> Engine {
    let mut spec = Spec::preset(Algo::Opac);
    spec.hidden = vec![4];
    Engine::new(spec, OBS, &[-1.0; ACT], &[1.0; ACT], 1).unwrap()
}

fn replay() -> ReplayBuffer {
    let mut r = ReplayBuffer::new(64, OBS, ACT, Some((2, 2)));
    for i in 0..40 {
        let x = i as f64;
        r.push(
            &[x; OBS],
            &[0.5; ACT],
            x,
            &[x + 1.0; OBS],
            i % 7 == 0,
            false,
            Some((&[x; 2], &[-x; 2])),
        );
    }
    r
}

struct Fixture {
    dir: PathBuf,
    tensor_name: String,
    tensors: Vec<u8>,
    meta: Vec<u8>,
    saved: Engine,
    replay: ReplayBuffer,
    /// Loaded into by every case (building an engine per case would dominate the time).
    scratch: std::cell::RefCell<(Engine, ReplayBuffer)>,
}

impl Fixture {
    fn new(tag: &str) -> Fixture {
        // Memory-backed where there is one: the cases write ~14,000 files.
        let base = Path::new("/dev/shm");
        let base = if base.is_dir() {
            base.to_path_buf()
        } else {
            std::env::temp_dir()
        };
        let dir = base.join(format!("opac-fuzzck-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let saved = engine();
        let replay = replay();
        checkpoint::save(&dir, 40, &saved, &replay, serde_json::json!({"k": 1})).unwrap();
        let tensor_name = "state-000000040.safetensors".to_string();
        let tensors = std::fs::read(dir.join(&tensor_name)).unwrap();
        let meta = std::fs::read(dir.join("meta.json")).unwrap();
        let scratch = (engine(), ReplayBuffer::new(64, OBS, ACT, Some((2, 2))));
        Fixture {
            dir,
            tensor_name,
            tensors,
            meta,
            saved,
            replay,
            scratch: std::cell::RefCell::new(scratch),
        }
    }

    fn write(&self, tensors: &[u8], meta: &[u8]) {
        std::fs::write(self.dir.join(&self.tensor_name), tensors).unwrap();
        std::fs::write(self.dir.join("meta.json"), meta).unwrap();
    }

    /// Loads both ways (resume and networks only), checking the allocation bound;
    /// `Ok` only where both read.
    fn load(&self, tensors: &[u8], meta: &[u8], worst: &mut i64) -> Result<(), CheckpointError> {
        self.write(tensors, meta);
        let bound = ALLOC_FACTOR * (tensors.len() + meta.len()) as i64 + ALLOC_SLACK;
        let mut scratch = self.scratch.borrow_mut();
        let (e, r) = &mut *scratch;
        let before = reset_peak();
        let full = checkpoint::load(&self.dir, e, r);
        let nets = checkpoint::load_networks(&self.dir, e);
        let extra = peak_live_bytes() - before;
        *worst = (*worst).max(extra);
        assert!(
            extra <= bound,
            "a load held {extra} bytes for files of {}",
            tensors.len() + meta.len()
        );
        full.map(|_| ()).and(nets.map(|_| ()))
    }

    /// A load that must read back what was saved.
    fn assert_reads_back(&self) {
        let mut e = engine();
        let mut r = ReplayBuffer::new(64, OBS, ACT, Some((2, 2)));
        let (step, run) = checkpoint::load(&self.dir, &mut e, &mut r).unwrap();
        assert_eq!((step, run), (40, serde_json::json!({"k": 1})));
        assert_eq!(r, self.replay);
        for ((n, a), (_, b)) in self.saved.named_params().into_iter().zip(e.named_params()) {
            assert_eq!(a.as_vec(), b.as_vec(), "{n}");
        }
    }
}

impl Drop for Fixture {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn corrupt(r: Result<(), CheckpointError>, what: &str) {
    match r {
        Err(CheckpointError::Corrupt { .. }) | Err(CheckpointError::Io { .. }) => {}
        other => panic!("{what}: expected a refusal, got {other:?}"),
    }
}

/// The header's JSON and where the data starts.
fn split(tensors: &[u8]) -> (serde_json::Map<String, serde_json::Value>, &[u8]) {
    let n = u64::from_le_bytes(tensors[..8].try_into().unwrap()) as usize;
    let header = serde_json::from_slice(&tensors[8..8 + n]).unwrap();
    (header, &tensors[8 + n..])
}

fn join(header_text: &[u8], data: &[u8]) -> Vec<u8> {
    let mut out = (header_text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header_text);
    out.extend_from_slice(data);
    out
}

#[test]
fn the_writer_is_safetensors_and_reads_what_safetensors_writes() {
    let _serial = SERIAL.lock().unwrap();
    let f = Fixture::new("compat");
    let st = safetensors::SafeTensors::deserialize(&f.tensors).expect("a valid safetensors file");
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = st.tensors();
    // What the previous writer (the reference crate) produced reads back too.
    let reference = safetensors::tensor::serialize(views, &None).unwrap();
    f.write(&reference, &f.meta);
    f.assert_reads_back();
}

#[test]
fn damaged_files_are_refused_or_read_correctly() {
    let _serial = SERIAL.lock().unwrap();
    let f = Fixture::new("damage");
    let mut worst = 0;
    let (t, m) = (f.tensors.clone(), f.meta.clone());
    f.load(&t, &m, &mut worst).unwrap();
    f.assert_reads_back();

    for len in 0..t.len() {
        corrupt(
            f.load(&t[..len], &m, &mut worst),
            &format!("tensors cut at {len}"),
        );
    }
    for len in 0..m.len() {
        corrupt(
            f.load(&t, &m[..len], &mut worst),
            &format!("meta.json cut at {len}"),
        );
    }

    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let (mut read, mut refused) = (0, 0);
    for _ in 0..FLIPS {
        for which in [0, 1] {
            let (mut tt, mut mm) = (t.clone(), m.clone());
            let target = if which == 0 { &mut tt } else { &mut mm };
            let at = rng.gen_range(0..target.len());
            target[at] ^= 1 << rng.gen_range(0..8);
            match f.load(&tt, &mm, &mut worst) {
                Ok(()) => read += 1,
                // A flip in the tensor file's name leaves it missing.
                Err(
                    CheckpointError::Corrupt { .. }
                    | CheckpointError::Io { .. }
                    | CheckpointError::Missing(..),
                ) => refused += 1,
            }
        }
    }
    println!("{} flips: {read} read, {refused} refused", 2 * FLIPS);

    let (header, data) = split(&t);
    let name = header
        .keys()
        .find(|k| k.as_str() != "__metadata__")
        .unwrap()
        .clone();
    let mut damaged_headers: Vec<(String, Vec<u8>)> = Vec::new();
    for (what, field, value) in [
        (
            "a huge shape",
            "shape",
            serde_json::json!([u64::MAX / 2, 4]),
        ),
        (
            "an overflowing shape",
            "shape",
            serde_json::json!([u64::MAX, u64::MAX]),
        ),
        ("a negative dimension", "shape", serde_json::json!([-1])),
        ("a shape of the wrong size", "shape", serde_json::json!([1])),
        ("a string shape", "shape", serde_json::json!("4")),
        ("an unknown dtype", "dtype", serde_json::json!("BF16")),
        ("another dtype", "dtype", serde_json::json!("F64")),
        (
            "a range past the end",
            "data_offsets",
            serde_json::json!([0, u64::MAX]),
        ),
        (
            "a reversed range",
            "data_offsets",
            serde_json::json!([8, 0]),
        ),
        ("a short range", "data_offsets", serde_json::json!([0])),
    ] {
        let mut h = header.clone();
        h[&name][field] = value;
        damaged_headers.push((what.into(), join(&serde_json::to_vec(&h).unwrap(), data)));
    }
    let deep = "[".repeat(100_000);
    for (what, text) in [
        ("deep nesting", deep.clone()),
        (
            "a non-finite number",
            format!(
                "{{\"{name}\":{{\"dtype\":\"F32\",\"shape\":[1e400],\"data_offsets\":[0,4]}}}}"
            ),
        ),
        ("an array header", "[]".to_string()),
        ("not JSON", "\u{feff}{}".to_string()),
    ] {
        damaged_headers.push((what.into(), join(text.as_bytes(), data)));
    }
    // The same tensor twice: the last wins, and its range is checked like any other.
    let header_text = String::from_utf8(t[8..8 + (t.len() - data.len() - 8)].to_vec()).unwrap();
    let dup = header_text.trim_end().trim_end_matches('}').to_string()
        + &format!(",\"{name}\":{{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[0,4]}}}}");
    damaged_headers.push(("a duplicate key".into(), join(dup.as_bytes(), data)));
    let mut huge_len = t.clone();
    huge_len[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    damaged_headers.push(("a header length past the file".into(), huge_len));
    for (what, tensors) in &damaged_headers {
        corrupt(f.load(tensors, &m, &mut worst), what);
    }

    let meta: serde_json::Value = serde_json::from_slice(&m).unwrap();
    for (what, pointer, value) in [
        (
            "a huge replay length",
            "/replay_len",
            serde_json::json!(u64::MAX),
        ),
        (
            "a replay longer than the buffer",
            "/replay_len",
            serde_json::json!(65),
        ),
        (
            "a position past the buffer",
            "/replay_pos",
            serde_json::json!(64),
        ),
        ("a negative step", "/step", serde_json::json!(-1)),
        (
            "a tensor file outside the folder",
            "/tensors",
            serde_json::json!("../meta.json"),
        ),
        (
            "an absolute tensor file",
            "/tensors",
            serde_json::json!("/etc/hostname"),
        ),
        (
            "a missing tensor file",
            "/tensors",
            serde_json::json!("state-1.safetensors"),
        ),
        ("a later format", "/format", serde_json::json!(2)),
        (
            "a string alpha",
            "/engine/log_alpha",
            serde_json::json!("0.1"),
        ),
        ("no optimisers", "/engine/optimisers", serde_json::json!({})),
    ] {
        let mut v = meta.clone();
        *v.pointer_mut(pointer).unwrap() = value;
        let r = f.load(&t, &serde_json::to_vec(&v).unwrap(), &mut worst);
        match r {
            Err(CheckpointError::Corrupt { .. } | CheckpointError::Missing(..)) => {}
            other => panic!("{what}: expected a refusal, got {other:?}"),
        }
    }
    for (what, text) in [
        ("deep nesting", format!("{{\"run\":{deep}")),
        (
            "a non-finite alpha",
            String::from_utf8(m.clone()).unwrap().replacen(
                "\"log_alpha\":",
                "\"log_alpha\": 1e400, \"x\":",
                1,
            ),
        ),
        (
            "a duplicate key",
            String::from_utf8(m.clone())
                .unwrap()
                .replacen("{", "{\"step\": 3,", 1),
        ),
        ("an empty file", String::new()),
    ] {
        corrupt(f.load(&t, text.as_bytes(), &mut worst), what);
    }
    println!(
        "largest extra allocation of one load: {worst} bytes; files {} + {}",
        t.len(),
        m.len()
    );
}

#[test]
fn a_missing_checkpoint_is_missing() {
    let _serial = SERIAL.lock().unwrap();
    let dir = Path::new("/nonexistent/opac-checkpoint");
    let r = checkpoint::load_networks(dir, &mut engine());
    assert!(matches!(r, Err(CheckpointError::Missing(..))), "{r:?}");
}
