//! Exact checkpoints: every network, every optimiser state, alpha, the generators, the
//! step and the replay buffer.
//!
//! Layout of `checkpoint/`:
//! - `state-<step>.safetensors`: every tensor (f32 parameters and Adam moments, the
//!   replay buffer's f32 arrays, its u8 flags and f64 physics states), named e.g.
//!   `critic0.1.w`, `opt.critic0.m.3`, `replay.obs`;
//! - `meta.json`: the step, the name of that tensor file, the engine's scalars and
//!   generators and the loop's own state (a JSON value the caller owns).
//!
//! Writing is atomic: each file goes to a temporary name and is renamed into place, the
//! tensor file first and `meta.json` (the commit point) last; older tensor files are
//! removed only after that. A run killed at any moment leaves the previous checkpoint
//! whole.

use crate::agents::engine::Engine;
use crate::agents::replay::ReplayBuffer;
use crate::run_folder::{self, RunFolderError};
use dfdx::shapes::HasShape;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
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
    /// The operating system refused a write.
    #[error("writing checkpoint {path}: {source}")]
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

/// [`run_folder::write_atomic`], its failure reported as the checkpoint's.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    run_folder::write_atomic(path, bytes).map_err(|e| match e {
        RunFolderError::Io { path, source } => CheckpointError::Io { path, source },
        other => CheckpointError::Corrupt {
            path: path.to_path_buf(),
            reason: other.to_string(),
        },
    })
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

/// Raw little-endian tensors by name.
struct Bag {
    entries: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
}

impl Bag {
    fn f32(&mut self, name: String, shape: Vec<usize>, v: &[f32]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.entries.push((name, Dtype::F32, shape, bytes));
    }
    fn f64(&mut self, name: String, shape: Vec<usize>, v: &[f64]) {
        let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.entries.push((name, Dtype::F64, shape, bytes));
    }
    fn u8(&mut self, name: String, shape: Vec<usize>, v: &[u8]) {
        self.entries.push((name, Dtype::U8, shape, v.to_vec()));
    }
    fn serialize(&self) -> Result<Vec<u8>, String> {
        let views: Vec<(String, TensorView<'_>)> = self
            .entries
            .iter()
            .map(|(n, d, s, b)| {
                TensorView::new(*d, s.clone(), b)
                    .map(|v| (n.clone(), v))
                    .map_err(|e| format!("{n}: {e:?}"))
            })
            .collect::<Result<_, _>>()?;
        safetensors::tensor::serialize(views, &None).map_err(|e| format!("{e:?}"))
    }
}

/// Reads tensor `name`, checking its dtype and element count.
fn read_raw<'a>(
    st: &'a SafeTensors<'a>,
    path: &Path,
    name: &str,
    dtype: Dtype,
    len: usize,
) -> Result<&'a [u8], CheckpointError> {
    let t = st
        .tensor(name)
        .map_err(|_| corrupt(path, format!("tensor '{name}' is missing")))?;
    if t.dtype() != dtype {
        return Err(corrupt(
            path,
            format!("tensor '{name}' has dtype {:?}", t.dtype()),
        ));
    }
    let want = len * dtype.size();
    if t.data().len() != want {
        return Err(corrupt(
            path,
            format!(
                "tensor '{name}' has {} bytes, expected {want}",
                t.data().len()
            ),
        ));
    }
    Ok(t.data())
}

fn read_f32(
    st: &SafeTensors,
    path: &Path,
    name: &str,
    len: usize,
) -> Result<Vec<f32>, CheckpointError> {
    let raw = read_raw(st, path, name, Dtype::F32, len)?;
    Ok(raw
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn read_f64(
    st: &SafeTensors,
    path: &Path,
    name: &str,
    len: usize,
) -> Result<Vec<f64>, CheckpointError> {
    let raw = read_raw(st, path, name, Dtype::F64, len)?;
    Ok(raw
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect())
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
    let mut bag = Bag {
        entries: Vec::new(),
    };
    for (name, p) in engine.named_params() {
        let (r, c) = *p.shape();
        bag.f32(name, vec![r, c], &p.as_vec());
    }
    let mut optimisers = BTreeMap::new();
    for (name, opt) in engine.named_optimisers() {
        for (i, (m, v)) in opt.m.iter().zip(&opt.v).enumerate() {
            bag.f32(format!("{name}.m.{i}"), vec![m.len()], m);
            bag.f32(format!("{name}.v.{i}"), vec![v.len()], v);
        }
        optimisers.insert(name, opt.clone());
    }
    let n = replay.len;
    let (o, a) = (replay.obs_dim, replay.act_dim);
    bag.f32("replay.obs".into(), vec![n, o], &replay.obs[..n * o]);
    bag.f32(
        "replay.next_obs".into(),
        vec![n, o],
        &replay.next_obs[..n * o],
    );
    bag.f32("replay.act".into(), vec![n, a], &replay.act[..n * a]);
    bag.f32("replay.reward".into(), vec![n], &replay.reward[..n]);
    bag.u8("replay.terminated".into(), vec![n], &replay.terminated[..n]);
    bag.u8("replay.truncated".into(), vec![n], &replay.truncated[..n]);
    if let Some((nq, nv)) = replay.phys_dims {
        bag.f64("replay.qpos".into(), vec![n, nq], &replay.qpos[..n * nq]);
        bag.f64("replay.qvel".into(), vec![n, nv], &replay.qvel[..n * nv]);
    }
    let tensors = format!("state-{step:09}.safetensors");
    let tensor_path = dir.join(&tensors);
    let bytes = bag.serialize().map_err(|e| corrupt(&tensor_path, e))?;
    write_atomic(&tensor_path, &bytes)?;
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
    write_atomic(&meta_path, &json)?;
    // Only now is the older tensor file unreferenced.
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

/// Restores a checkpoint from `dir` into an `engine` and a `replay` buffer built from
/// the same configuration (their shapes are checked against the file). Returns the step
/// and the loop's state. Nothing is modified unless the whole checkpoint reads.
pub fn load(
    dir: &Path,
    engine: &mut Engine,
    replay: &mut ReplayBuffer,
) -> Result<(usize, serde_json::Value), CheckpointError> {
    let meta = read_meta(dir)?;
    let tensor_path = dir.join(&meta.tensors);
    if !tensor_path.exists() {
        return Err(CheckpointError::Missing(
            dir.to_path_buf(),
            "the tensor file meta.json names",
        ));
    }
    let bytes = std::fs::read(&tensor_path).map_err(io(&tensor_path))?;
    let st =
        SafeTensors::deserialize(&bytes).map_err(|e| corrupt(&tensor_path, format!("{e:?}")))?;
    let p = tensor_path.as_path();

    // Read everything first, then assign.
    let mut params = Vec::new();
    for (name, t) in engine.named_params() {
        let (r, c) = *t.shape();
        params.push(read_f32(&st, p, &name, r * c)?);
    }
    let mut opts = Vec::new();
    for (name, opt) in engine.named_optimisers() {
        let saved = meta
            .engine
            .optimisers
            .get(&name)
            .ok_or_else(|| corrupt(p, format!("optimiser '{name}' is missing")))?;
        let mut m = Vec::new();
        let mut v = Vec::new();
        for (i, mi) in opt.m.iter().enumerate() {
            m.push(read_f32(&st, p, &format!("{name}.m.{i}"), mi.len())?);
            v.push(read_f32(&st, p, &format!("{name}.v.{i}"), mi.len())?);
        }
        let mut restored = saved.clone();
        restored.m = m;
        restored.v = v;
        opts.push(restored);
    }
    let n = meta.replay_len;
    if n > replay.capacity || meta.replay_pos >= replay.capacity.max(1) {
        return Err(corrupt(
            p,
            format!("replay holds {n} of capacity {}", replay.capacity),
        ));
    }
    let (o, a) = (replay.obs_dim, replay.act_dim);
    let r_obs = read_f32(&st, p, "replay.obs", n * o)?;
    let r_next = read_f32(&st, p, "replay.next_obs", n * o)?;
    let r_act = read_f32(&st, p, "replay.act", n * a)?;
    let r_rew = read_f32(&st, p, "replay.reward", n)?;
    let r_term = read_raw(&st, p, "replay.terminated", Dtype::U8, n)?.to_vec();
    let r_trunc = read_raw(&st, p, "replay.truncated", Dtype::U8, n)?.to_vec();
    let phys = match replay.phys_dims {
        Some((nq, nv)) => Some((
            read_f64(&st, p, "replay.qpos", n * nq)?,
            read_f64(&st, p, "replay.qvel", n * nv)?,
        )),
        None => None,
    };

    for ((_, t), data) in engine.named_params_mut().into_iter().zip(&params) {
        t.copy_from(data);
    }
    for ((_, opt), restored) in engine.named_optimisers_mut().into_iter().zip(opts) {
        *opt = restored;
    }
    engine.updates = meta.engine.updates;
    engine.log_alpha = meta.engine.log_alpha;
    engine.rng = meta.engine.rng.clone();
    replay.obs[..n * o].copy_from_slice(&r_obs);
    replay.next_obs[..n * o].copy_from_slice(&r_next);
    replay.act[..n * a].copy_from_slice(&r_act);
    replay.reward[..n].copy_from_slice(&r_rew);
    replay.terminated[..n].copy_from_slice(&r_term);
    replay.truncated[..n].copy_from_slice(&r_trunc);
    if let (Some((nq, nv)), Some((qp, qv))) = (replay.phys_dims, phys) {
        replay.qpos[..n * nq].copy_from_slice(&qp);
        replay.qvel[..n * nv].copy_from_slice(&qv);
    }
    replay.len = n;
    replay.pos = meta.replay_pos;
    Ok((meta.step, meta.run))
}
