//! Exact checkpoints: every network, every optimiser state, alpha, the generators, the
//! step and the replay buffer.
//!
//! Layout of `checkpoint/`:
//! - `state-<step>.safetensors`: every tensor (f32 parameters and Adam moments, the
//!   replay buffer's f32 arrays, its u8 flags and f64 physics states), named e.g.
//!   `critic0.1.w`, `opt.critic0.m.3`, `replay.obs`, in the safetensors format;
//! - `meta.json`: the step, the name of that tensor file, the engine's scalars and
//!   generators and the loop's own state (a JSON value the caller owns).
//!
//! Writing streams: the tensors go from the engine and the buffer to the file through a
//! 64 KiB staging buffer, so a checkpoint costs little memory beyond what the run already
//! holds. Writing is atomic and durable: each file goes to a temporary name, is fsynced,
//! renamed into place and its folder fsynced ([`run_folder::write_atomic_with`]), the
//! tensor file first and `meta.json` (the commit point) last; older tensor files are
//! removed only after that. A run killed at any moment, or a disk that fills, leaves the
//! previous checkpoint whole, and a failed write leaves no temporary file.
//!
//! Reading streams too: the header is checked against the file's length, and each tensor
//! against the size the engine expects, before anything is allocated for it; then each
//! is read straight into place. [`load_networks`] reads the networks alone (for `opac
//! eval`), without the replay buffer.

use crate::agents::engine::Engine;
use crate::agents::replay::ReplayBuffer;
use crate::agents::tensor::Mat;
use crate::run_folder::{self, RunFolderError};
use dfdx::shapes::HasShape;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// No checkpoint there: the folder or its `meta.json` is missing.
    #[error("no checkpoint in {0} (missing {1})")]
    Missing(PathBuf, &'static str),
    /// A checkpoint file is there but does not read back.
    #[error("checkpoint {path} is corrupt: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The operating system refused a read or a write.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
}

fn corrupt(path: &Path, reason: impl Into<String>) -> CheckpointError {
    CheckpointError::Corrupt {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A run-folder failure reported as the checkpoint's.
fn from_run_folder(e: RunFolderError) -> CheckpointError {
    match e {
        RunFolderError::Io { path, source } => CheckpointError::Io { path, source },
        RunFolderError::Malformed { path, message } => CheckpointError::Corrupt {
            path,
            reason: message,
        },
        RunFolderError::NoRun(path) => CheckpointError::Missing(path, "config.json"),
    }
}

/// The engine's scalars: everything but tensors.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct EngineMeta {
    updates: u64,
    log_alpha: f32,
    rng: rand_chacha::ChaCha8Rng,
    /// Adam hyper-parameters and step counts, by name (moments are tensors).
    optimisers: BTreeMap<String, crate::agents::nets::adam::Adam>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Meta {
    format: u32,
    step: usize,
    tensors: String,
    engine: EngineMeta,
    replay_pos: usize,
    replay_len: usize,
    /// The training loop's own state.
    run: serde_json::Value,
}

const FORMAT: u32 = 1;

/// The element types a checkpoint holds, as safetensors names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dtype {
    F32,
    F64,
    U8,
}

impl Dtype {
    fn name(self) -> &'static str {
        match self {
            Dtype::F32 => "F32",
            Dtype::F64 => "F64",
            Dtype::U8 => "U8",
        }
    }

    fn size(self) -> u64 {
        match self {
            Dtype::F32 => 4,
            Dtype::F64 => 8,
            Dtype::U8 => 1,
        }
    }
}

/// A tensor's data, borrowed from the engine or the buffer where it can be.
enum Data<'a> {
    F32(std::borrow::Cow<'a, [f32]>),
    F64(&'a [f64]),
    U8(&'a [u8]),
}

impl Data<'_> {
    fn dtype(&self) -> Dtype {
        match self {
            Data::F32(_) => Dtype::F32,
            Data::F64(_) => Dtype::F64,
            Data::U8(_) => Dtype::U8,
        }
    }

    fn len(&self) -> usize {
        match self {
            Data::F32(v) => v.len(),
            Data::F64(v) => v.len(),
            Data::U8(v) => v.len(),
        }
    }

    /// Writes the little-endian bytes through `stage`, a chunk at a time.
    fn write(&self, w: &mut dyn Write, stage: &mut Vec<u8>) -> std::io::Result<()> {
        const CHUNK: usize = 1 << 13;
        match self {
            Data::F32(v) => {
                for c in v.chunks(CHUNK) {
                    stage.clear();
                    c.iter()
                        .for_each(|x| stage.extend_from_slice(&x.to_le_bytes()));
                    w.write_all(stage)?;
                }
            }
            Data::F64(v) => {
                for c in v.chunks(CHUNK) {
                    stage.clear();
                    c.iter()
                        .for_each(|x| stage.extend_from_slice(&x.to_le_bytes()));
                    w.write_all(stage)?;
                }
            }
            Data::U8(v) => w.write_all(v)?,
        }
        Ok(())
    }
}

/// One tensor of a safetensors header.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct HeaderEntry {
    dtype: String,
    shape: Vec<u64>,
    data_offsets: [u64; 2],
}

/// The tensors to write, by name, in order.
struct Tensors<'a> {
    entries: Vec<(String, Vec<usize>, Data<'a>)>,
}

impl<'a> Tensors<'a> {
    fn add(&mut self, name: String, shape: Vec<usize>, data: Data<'a>) {
        self.entries.push((name, shape, data));
    }

    /// The safetensors header: the tensors laid end to end in order, the JSON padded
    /// with spaces to a multiple of 8 bytes.
    fn header(&self) -> Vec<u8> {
        let mut map = BTreeMap::new();
        let mut at = 0u64;
        for (name, shape, data) in &self.entries {
            let bytes = data.len() as u64 * data.dtype().size();
            let entry = HeaderEntry {
                dtype: data.dtype().name().to_string(),
                shape: shape.iter().map(|&d| d as u64).collect(),
                data_offsets: [at, at + bytes],
            };
            at += bytes;
            map.insert(name.as_str(), entry);
        }
        let mut json = serde_json::to_vec(&map).expect("a header of strings and integers");
        json.resize(json.len().div_ceil(8) * 8, b' ');
        json
    }

    /// Streams the file: header length, header, then the data.
    fn write(&self, w: &mut dyn Write) -> std::io::Result<()> {
        let header = self.header();
        w.write_all(&(header.len() as u64).to_le_bytes())?;
        w.write_all(&header)?;
        let mut stage = Vec::with_capacity(1 << 16);
        for (_, _, data) in &self.entries {
            data.write(w, &mut stage)?;
        }
        Ok(())
    }
}

/// Saves a checkpoint of `engine`, `replay` and the loop's `run` state at `step` into
/// `dir` (created if needed).
pub fn save(
    dir: &Path,
    step: usize,
    engine: &Engine,
    replay: &ReplayBuffer,
    run: serde_json::Value,
) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut t = Tensors {
        entries: Vec::new(),
    };
    for (name, p) in engine.named_params() {
        let (r, c) = *p.shape();
        t.add(name, vec![r, c], Data::F32(p.as_vec().into()));
    }
    let mut optimisers = BTreeMap::new();
    for (name, opt) in engine.named_optimisers() {
        for (i, (m, v)) in opt.m.iter().zip(&opt.v).enumerate() {
            t.add(
                format!("{name}.m.{i}"),
                vec![m.len()],
                Data::F32(m[..].into()),
            );
            t.add(
                format!("{name}.v.{i}"),
                vec![v.len()],
                Data::F32(v[..].into()),
            );
        }
        optimisers.insert(name, opt.clone());
    }
    let n = replay.len;
    let (o, a) = (replay.obs_dim, replay.act_dim);
    t.add(
        "replay.obs".into(),
        vec![n, o],
        Data::F32(std::borrow::Cow::Borrowed(&replay.obs[..n * o])),
    );
    t.add(
        "replay.next_obs".into(),
        vec![n, o],
        Data::F32(std::borrow::Cow::Borrowed(&replay.next_obs[..n * o])),
    );
    t.add(
        "replay.act".into(),
        vec![n, a],
        Data::F32(std::borrow::Cow::Borrowed(&replay.act[..n * a])),
    );
    t.add(
        "replay.reward".into(),
        vec![n],
        Data::F32(std::borrow::Cow::Borrowed(&replay.reward[..n])),
    );
    let flags = [
        ("replay.terminated", &replay.terminated),
        ("replay.truncated", &replay.truncated),
    ];
    for (name, v) in flags {
        t.add(name.into(), vec![n], Data::U8(&v[..n]));
    }
    if let Some((nq, nv)) = replay.phys_dims {
        t.add(
            "replay.qpos".into(),
            vec![n, nq],
            Data::F64(&replay.qpos[..n * nq]),
        );
        t.add(
            "replay.qvel".into(),
            vec![n, nv],
            Data::F64(&replay.qvel[..n * nv]),
        );
    }
    let tensors = format!("state-{step:09}.safetensors");
    run_folder::write_atomic_with(&dir.join(&tensors), |w| t.write(w)).map_err(from_run_folder)?;
    let meta = Meta {
        format: FORMAT,
        step,
        tensors: tensors.clone(),
        engine: EngineMeta {
            updates: engine.updates,
            log_alpha: engine.log_alpha,
            rng: engine.rng.clone(),
            optimisers,
        },
        replay_pos: replay.pos,
        replay_len: replay.len,
        run,
    };
    let meta_path = dir.join(run_folder::CHECKPOINT_META);
    let json = serde_json::to_vec_pretty(&meta).map_err(|e| corrupt(&meta_path, e.to_string()))?;
    run_folder::write_atomic(&meta_path, &json).map_err(from_run_folder)?;
    // Only now are older tensor files (and any temporary file a kill left) unreferenced.
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with("state-") && name != tensors {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

fn read_meta(dir: &Path) -> Result<Meta, CheckpointError> {
    let meta_path = dir.join(run_folder::CHECKPOINT_META);
    if !meta_path.exists() {
        return Err(CheckpointError::Missing(
            dir.to_path_buf(),
            run_folder::CHECKPOINT_META,
        ));
    }
    let text = std::fs::read(&meta_path).map_err(io(&meta_path))?;
    let meta: Meta =
        serde_json::from_slice(&text).map_err(|e| corrupt(&meta_path, e.to_string()))?;
    if meta.format != FORMAT {
        return Err(corrupt(
            &meta_path,
            format!("format {} (this build reads {FORMAT})", meta.format),
        ));
    }
    Ok(meta)
}

/// The largest header read: safetensors' own limit.
const MAX_HEADER: u64 = 100_000_000;

/// A tensor's place in the file.
#[derive(Debug, Clone, Copy)]
struct Place {
    dtype: Dtype,
    /// From the start of the file.
    offset: u64,
    bytes: u64,
}

/// An open safetensors file whose header has been checked against its length.
struct TensorFile {
    path: PathBuf,
    file: std::fs::File,
    tensors: BTreeMap<String, Place>,
}

impl TensorFile {
    /// Opens `path` and checks its header: its length, its JSON, every dtype, and every
    /// tensor's shape against its byte range, each range inside the file.
    fn open(path: &Path) -> Result<TensorFile, CheckpointError> {
        let mut file = std::fs::File::open(path).map_err(io(path))?;
        let file_len = file.metadata().map_err(io(path))?.len();
        let mut len_bytes = [0u8; 8];
        if file_len < 8 {
            return Err(corrupt(path, "shorter than its 8-byte header length"));
        }
        file.read_exact(&mut len_bytes).map_err(io(path))?;
        let header_len = u64::from_le_bytes(len_bytes);
        if header_len > MAX_HEADER || header_len > file_len - 8 {
            return Err(corrupt(
                path,
                format!("a header of {header_len} bytes in a file of {file_len}"),
            ));
        }
        let mut header = vec![0u8; header_len as usize];
        file.read_exact(&mut header).map_err(io(path))?;
        let entries: BTreeMap<String, serde_json::Value> =
            serde_json::from_slice(&header).map_err(|e| corrupt(path, format!("header: {e}")))?;
        let data_start = 8 + header_len;
        let data_len = file_len - data_start;
        let mut tensors = BTreeMap::new();
        for (name, value) in entries {
            if name == "__metadata__" {
                continue;
            }
            let e: HeaderEntry = serde_json::from_value(value)
                .map_err(|e| corrupt(path, format!("header entry '{name}': {e}")))?;
            let dtype = match e.dtype.as_str() {
                "F32" => Dtype::F32,
                "F64" => Dtype::F64,
                "U8" => Dtype::U8,
                other => return Err(corrupt(path, format!("tensor '{name}' has dtype {other}"))),
            };
            let [begin, end] = e.data_offsets;
            let elements = e.shape.iter().try_fold(1u64, |acc, &d| acc.checked_mul(d));
            let want = elements.and_then(|n| n.checked_mul(dtype.size()));
            if begin > end || end > data_len || want != Some(end - begin) {
                return Err(corrupt(
                    path,
                    format!(
                        "tensor '{name}': shape {:?} of {} does not fit bytes {begin}..{end} \
                         of {data_len}",
                        e.shape,
                        dtype.name()
                    ),
                ));
            }
            tensors.insert(
                name,
                Place {
                    dtype,
                    offset: data_start + begin,
                    bytes: end - begin,
                },
            );
        }
        Ok(TensorFile {
            path: path.to_path_buf(),
            file,
            tensors,
        })
    }

    /// Checks that tensor `name` is there with `dtype` and `len` elements.
    fn check(&self, name: &str, dtype: Dtype, len: usize) -> Result<Place, CheckpointError> {
        let p = self
            .tensors
            .get(name)
            .ok_or_else(|| corrupt(&self.path, format!("tensor '{name}' is missing")))?;
        if p.dtype != dtype {
            return Err(corrupt(
                &self.path,
                format!("tensor '{name}' has dtype {}", p.dtype.name()),
            ));
        }
        let want = len as u64 * dtype.size();
        if p.bytes != want {
            return Err(corrupt(
                &self.path,
                format!("tensor '{name}' has {} bytes, expected {want}", p.bytes),
            ));
        }
        Ok(*p)
    }

    /// Reads tensor `name` (checked by [`TensorFile::check`]) into `out`, a chunk at a
    /// time, decoding each element with `decode`.
    fn read_into<T, const N: usize>(
        &mut self,
        name: &str,
        dtype: Dtype,
        out: &mut [T],
        decode: impl Fn([u8; N]) -> T,
    ) -> Result<(), CheckpointError> {
        let place = self.check(name, dtype, out.len())?;
        let path = self.path.clone();
        self.file
            .seek(SeekFrom::Start(place.offset))
            .map_err(io(&path))?;
        let mut stage = vec![0u8; (1 << 16) / N * N];
        for chunk in out.chunks_mut(stage.len() / N) {
            let bytes = &mut stage[..chunk.len() * N];
            self.file.read_exact(bytes).map_err(io(&path))?;
            for (x, b) in chunk.iter_mut().zip(bytes.chunks_exact(N)) {
                *x = decode(b.try_into().expect("N bytes"));
            }
        }
        Ok(())
    }

    fn read_f32_into(&mut self, name: &str, out: &mut [f32]) -> Result<(), CheckpointError> {
        self.read_into(name, Dtype::F32, out, f32::from_le_bytes)
    }

    fn read_f64_into(&mut self, name: &str, out: &mut [f64]) -> Result<(), CheckpointError> {
        self.read_into(name, Dtype::F64, out, f64::from_le_bytes)
    }

    fn read_u8_into(&mut self, name: &str, out: &mut [u8]) -> Result<(), CheckpointError> {
        self.read_into(name, Dtype::U8, out, |[b]: [u8; 1]| b)
    }

    fn read_f32(&mut self, name: &str, len: usize) -> Result<Vec<f32>, CheckpointError> {
        self.check(name, Dtype::F32, len)?;
        let mut v = vec![0.0; len];
        self.read_f32_into(name, &mut v)?;
        Ok(v)
    }
}

/// Opens the tensor file that `meta` names in `dir`.
fn open_tensors(dir: &Path, meta: &Meta) -> Result<TensorFile, CheckpointError> {
    let name = Path::new(&meta.tensors);
    // A name, not a path: a damaged meta.json must not point outside the folder.
    if name.components().count() != 1 || name.file_name().is_none() {
        return Err(corrupt(
            &dir.join(run_folder::CHECKPOINT_META),
            format!("tensor file '{}' is not a file name", meta.tensors),
        ));
    }
    let tensor_path = dir.join(name);
    if !tensor_path.exists() {
        return Err(CheckpointError::Missing(
            dir.to_path_buf(),
            "the tensor file meta.json names",
        ));
    }
    TensorFile::open(&tensor_path)
}

/// Reads every network parameter of `engine`'s shapes from `file`.
fn read_params(engine: &Engine, file: &mut TensorFile) -> Result<Vec<Vec<f32>>, CheckpointError> {
    let shapes: Vec<(String, usize)> = engine
        .named_params()
        .into_iter()
        .map(|(name, t): (String, Mat)| {
            let (r, c) = *t.shape();
            (name, r * c)
        })
        .collect();
    for (name, len) in &shapes {
        file.check(name, Dtype::F32, *len)?;
    }
    shapes
        .iter()
        .map(|(name, len)| file.read_f32(name, *len))
        .collect()
}

/// Restores the networks alone (actor, critics and their targets) of the checkpoint in
/// `dir` into `engine`, built from the run's configuration: what evaluating a policy
/// needs, without reading the replay buffer or the optimisers. Returns the step.
pub fn load_networks(dir: &Path, engine: &mut Engine) -> Result<usize, CheckpointError> {
    let meta = read_meta(dir)?;
    let mut file = open_tensors(dir, &meta)?;
    let params = read_params(engine, &mut file)?;
    for ((_, t), data) in engine.named_params_mut().into_iter().zip(&params) {
        t.copy_from(data);
    }
    engine.log_alpha = meta.engine.log_alpha;
    Ok(meta.step)
}

/// Restores a checkpoint from `dir` into an `engine` and a `replay` buffer built from
/// the same configuration. Returns the step and the loop's state.
///
/// Every tensor's presence, dtype and size is checked against the engine and the buffer
/// before anything is read, and nothing is modified when a check fails. The replay
/// arrays are then read straight into the buffer, so an I/O error while reading them
/// (a file truncated meanwhile) leaves the buffer partly overwritten; the caller drops
/// it then.
pub fn load(
    dir: &Path,
    engine: &mut Engine,
    replay: &mut ReplayBuffer,
) -> Result<(usize, serde_json::Value), CheckpointError> {
    let meta = read_meta(dir)?;
    let mut file = open_tensors(dir, &meta)?;
    let p = file.path.clone();
    let n = meta.replay_len;
    if n > replay.capacity || meta.replay_pos >= replay.capacity.max(1) {
        return Err(corrupt(
            &p,
            format!("replay holds {n} of capacity {}", replay.capacity),
        ));
    }
    let (o, a) = (replay.obs_dim, replay.act_dim);
    let mut replay_tensors = vec![
        ("replay.obs", Dtype::F32, n * o),
        ("replay.next_obs", Dtype::F32, n * o),
        ("replay.act", Dtype::F32, n * a),
        ("replay.reward", Dtype::F32, n),
        ("replay.terminated", Dtype::U8, n),
        ("replay.truncated", Dtype::U8, n),
    ];
    if let Some((nq, nv)) = replay.phys_dims {
        replay_tensors.push(("replay.qpos", Dtype::F64, n * nq));
        replay_tensors.push(("replay.qvel", Dtype::F64, n * nv));
    }
    for (name, dtype, len) in &replay_tensors {
        file.check(name, *dtype, *len)?;
    }

    // The networks and optimisers are small: read them whole, then assign.
    let params = read_params(engine, &mut file)?;
    let mut opts = Vec::new();
    for (name, opt) in engine.named_optimisers() {
        let saved = meta
            .engine
            .optimisers
            .get(&name)
            .ok_or_else(|| corrupt(&p, format!("optimiser '{name}' is missing")))?;
        // The moments are tensors; meta.json holds the rest.
        let mut restored = saved.clone();
        restored.m = Vec::with_capacity(opt.m.len());
        restored.v = Vec::with_capacity(opt.v.len());
        for (i, mi) in opt.m.iter().enumerate() {
            restored
                .m
                .push(file.read_f32(&format!("{name}.m.{i}"), mi.len())?);
            restored
                .v
                .push(file.read_f32(&format!("{name}.v.{i}"), mi.len())?);
        }
        opts.push(restored);
    }

    for ((_, t), data) in engine.named_params_mut().into_iter().zip(&params) {
        t.copy_from(data);
    }
    for ((_, opt), restored) in engine.named_optimisers_mut().into_iter().zip(opts) {
        *opt = restored;
    }
    engine.updates = meta.engine.updates;
    engine.log_alpha = meta.engine.log_alpha;
    engine.rng = meta.engine.rng.clone();
    file.read_f32_into("replay.obs", &mut replay.obs[..n * o])?;
    file.read_f32_into("replay.next_obs", &mut replay.next_obs[..n * o])?;
    file.read_f32_into("replay.act", &mut replay.act[..n * a])?;
    file.read_f32_into("replay.reward", &mut replay.reward[..n])?;
    file.read_u8_into("replay.terminated", &mut replay.terminated[..n])?;
    file.read_u8_into("replay.truncated", &mut replay.truncated[..n])?;
    if let Some((nq, nv)) = replay.phys_dims {
        file.read_f64_into("replay.qpos", &mut replay.qpos[..n * nq])?;
        file.read_f64_into("replay.qvel", &mut replay.qvel[..n * nv])?;
    }
    replay.len = n;
    replay.pos = meta.replay_pos;
    Ok((meta.step, meta.run))
}
