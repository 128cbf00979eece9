//! A uniform replay buffer in f32 (Algorithm 1's R).
//!
//! Transitions `(s, a, r, s', terminated, truncated)` live in flat ring buffers sized
//! once at construction, so memory is the payload (plus a few dozen bytes of header):
//! `capacity * (2 obs + act + 1) * 4 + 2 capacity` bytes. `terminated` and `truncated`
//! are kept apart: only `terminated` stops bootstrapping. Optionally the physics state
//! `(qpos, qvel)` of each `s` is stored too (f64, as the simulator holds it), for rolling
//! out from replayed states (Figure 2's bias measurement).
//!
//! Sampling is uniform with replacement over the filled part, from the caller's seeded
//! generator.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One sampled batch, row-major.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// Rows in the batch.
    pub len: usize,
    /// `s`, `len x obs_dim`.
    pub obs: Vec<f32>,
    /// `a`, `len x act_dim`.
    pub act: Vec<f32>,
    /// `r`, one per row.
    pub reward: Vec<f32>,
    /// `s'`, `len x obs_dim`.
    pub next_obs: Vec<f32>,
    /// 1.0 where the episode terminated at `s'` (no bootstrap), else 0.0.
    pub terminated: Vec<f32>,
    /// The buffer indices sampled (to look up stored physics states).
    pub index: Vec<usize>,
}

/// One stored transition, as the buffer keeps it (in f32).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition<'a> {
    /// `s`.
    pub obs: &'a [f32],
    /// `a`.
    pub act: &'a [f32],
    /// `r`.
    pub reward: f32,
    /// `s'`.
    pub next_obs: &'a [f32],
    /// The task ended at `s'`.
    pub terminated: bool,
    /// The time limit cut the episode at `s'`.
    pub truncated: bool,
}

/// The buffer: flat ring buffers of one capacity, filled in order and then
/// overwritten oldest first.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayBuffer {
    pub(crate) capacity: usize,
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    /// `(nq, nv)` when physics states are stored.
    pub(crate) phys_dims: Option<(usize, usize)>,
    pub(crate) obs: Vec<f32>,
    pub(crate) act: Vec<f32>,
    pub(crate) reward: Vec<f32>,
    pub(crate) next_obs: Vec<f32>,
    pub(crate) terminated: Vec<u8>,
    pub(crate) truncated: Vec<u8>,
    pub(crate) qpos: Vec<f64>,
    pub(crate) qvel: Vec<f64>,
    /// Next slot to write.
    pub(crate) pos: usize,
    /// Filled slots.
    pub(crate) len: usize,
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions, with room for physics states of
    /// sizes `phys_dims = (nq, nv)` when given. Panics on a zero capacity.
    pub fn new(
        capacity: usize,
        obs_dim: usize,
        act_dim: usize,
        phys_dims: Option<(usize, usize)>,
    ) -> ReplayBuffer {
        assert!(capacity > 0, "a replay buffer needs capacity");
        let (nq, nv) = phys_dims.unwrap_or((0, 0));
        ReplayBuffer {
            capacity,
            obs_dim,
            act_dim,
            phys_dims,
            obs: vec![0.0; capacity * obs_dim],
            act: vec![0.0; capacity * act_dim],
            reward: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            terminated: vec![0; capacity],
            truncated: vec![0; capacity],
            qpos: vec![0.0; capacity * nq],
            qvel: vec![0.0; capacity * nv],
            pos: 0,
            len: 0,
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether each transition's physics state is stored too.
    pub fn stores_states(&self) -> bool {
        self.phys_dims.is_some()
    }

    /// Bytes the stored transitions need at full capacity.
    pub fn payload_bytes(&self) -> usize {
        let bytes = Self::payload_for(self.capacity, self.obs_dim, self.act_dim, self.phys_dims);
        usize::try_from(bytes).expect("an allocated buffer's size fits in usize")
    }

    /// Bytes a buffer of these sizes would need at full capacity, saturating (so that
    /// it can be checked before it is allocated):
    /// `capacity * ((2 obs + act + 1) * 4 + 2 + (nq + nv) * 8)`.
    pub fn payload_for(
        capacity: usize,
        obs_dim: usize,
        act_dim: usize,
        phys_dims: Option<(usize, usize)>,
    ) -> u64 {
        use crate::resources::{mul, sum};
        let (nq, nv) = phys_dims.unwrap_or((0, 0));
        let per = sum([
            mul(sum([mul(2, obs_dim as u64), act_dim as u64, 1]), 4),
            2,
            mul(sum([nq as u64, nv as u64]), 8),
        ]);
        mul(capacity as u64, per)
    }

    /// Bytes held, headers included.
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + (self.obs.capacity()
                + self.act.capacity()
                + self.reward.capacity()
                + self.next_obs.capacity())
                * 4
            + self.terminated.capacity()
            + self.truncated.capacity()
            + (self.qpos.capacity() + self.qvel.capacity()) * 8
    }

    /// Stores one transition, overwriting the oldest when full. `phys` is the physics
    /// state of `obs`, required exactly when the buffer stores states.
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        obs: &[f64],
        act: &[f64],
        reward: f64,
        next_obs: &[f64],
        terminated: bool,
        truncated: bool,
        phys: Option<(&[f64], &[f64])>,
    ) {
        assert_eq!(obs.len(), self.obs_dim);
        assert_eq!(next_obs.len(), self.obs_dim);
        assert_eq!(act.len(), self.act_dim);
        let i = self.pos;
        let (o, a) = (self.obs_dim, self.act_dim);
        for (d, s) in self.obs[i * o..(i + 1) * o].iter_mut().zip(obs) {
            *d = *s as f32;
        }
        for (d, s) in self.next_obs[i * o..(i + 1) * o].iter_mut().zip(next_obs) {
            *d = *s as f32;
        }
        for (d, s) in self.act[i * a..(i + 1) * a].iter_mut().zip(act) {
            *d = *s as f32;
        }
        self.reward[i] = reward as f32;
        self.terminated[i] = terminated as u8;
        self.truncated[i] = truncated as u8;
        match (self.phys_dims, phys) {
            (Some((nq, nv)), Some((qpos, qvel))) => {
                assert_eq!((qpos.len(), qvel.len()), (nq, nv));
                self.qpos[i * nq..(i + 1) * nq].copy_from_slice(qpos);
                self.qvel[i * nv..(i + 1) * nv].copy_from_slice(qvel);
            }
            (None, None) => {}
            _ => panic!("physics states must be given exactly when the buffer stores them"),
        }
        self.pos = (self.pos + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// `n` transitions uniformly with replacement into `out`.
    pub fn sample_into(&self, n: usize, rng: &mut ChaCha8Rng, out: &mut Batch) {
        assert!(self.len > 0, "sampling an empty replay buffer");
        let (o, a) = (self.obs_dim, self.act_dim);
        out.len = n;
        out.obs.clear();
        out.act.clear();
        out.reward.clear();
        out.next_obs.clear();
        out.terminated.clear();
        out.index.clear();
        for _ in 0..n {
            let i = rng.gen_range(0..self.len);
            out.index.push(i);
            out.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            out.act.extend_from_slice(&self.act[i * a..(i + 1) * a]);
            out.reward.push(self.reward[i]);
            out.terminated.push(self.terminated[i] as f32);
        }
    }

    /// `n` transitions drawn uniformly with replacement, as a fresh batch
    /// ([`ReplayBuffer::sample_into`] reuses one).
    pub fn sample(&self, n: usize, rng: &mut ChaCha8Rng) -> Batch {
        let mut b = Batch::default();
        self.sample_into(n, rng, &mut b);
        b
    }

    /// Transitions the buffer holds when full.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The observation's size.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The action's size.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The transition in slot `i`, `None` past the filled part.
    pub fn transition(&self, i: usize) -> Option<Transition<'_>> {
        let (o, a) = (self.obs_dim, self.act_dim);
        (i < self.len).then(|| Transition {
            obs: &self.obs[i * o..(i + 1) * o],
            act: &self.act[i * a..(i + 1) * a],
            reward: self.reward[i],
            next_obs: &self.next_obs[i * o..(i + 1) * o],
            terminated: self.terminated[i] != 0,
            truncated: self.truncated[i] != 0,
        })
    }

    /// The stored physics state of slot `i`, when states are stored.
    pub fn phys_state(&self, i: usize) -> Option<(&[f64], &[f64])> {
        let (nq, nv) = self.phys_dims?;
        (i < self.len).then(|| {
            (
                &self.qpos[i * nq..(i + 1) * nq],
                &self.qvel[i * nv..(i + 1) * nv],
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn memory_is_within_five_percent_of_payload() {
        for phys in [None, Some((2, 2))] {
            let b = ReplayBuffer::new(10_000, 11, 3, phys);
            let ratio = b.memory_bytes() as f64 / b.payload_bytes() as f64;
            assert!((1.0..=1.05).contains(&ratio), "ratio {ratio}");
        }
    }

    #[test]
    fn ring_overwrites_oldest_and_keeps_flags_apart() {
        let mut b = ReplayBuffer::new(3, 1, 1, None);
        for k in 0..5 {
            let x = k as f64;
            b.push(&[x], &[x], x, &[x + 1.0], k == 3, k == 4, None);
        }
        assert_eq!(b.len(), 3);
        // Slots hold transitions 3, 4, 2.
        assert_eq!(b.reward, vec![3.0, 4.0, 2.0]);
        assert_eq!(b.terminated, vec![1, 0, 0]);
        assert_eq!(b.truncated, vec![0, 1, 0]);
    }

    #[test]
    fn seeded_sampling_repeats() {
        let mut b = ReplayBuffer::new(100, 2, 1, Some((1, 1)));
        for k in 0..50 {
            let x = k as f64;
            b.push(
                &[x, -x],
                &[x],
                x,
                &[x, x],
                false,
                false,
                Some((&[x], &[-x])),
            );
        }
        let s1 = b.sample(16, &mut ChaCha8Rng::seed_from_u64(7));
        let s2 = b.sample(16, &mut ChaCha8Rng::seed_from_u64(7));
        assert_eq!(s1, s2);
        for (j, &i) in s1.index.iter().enumerate() {
            assert_eq!(s1.reward[j], i as f32);
            assert_eq!(b.phys_state(i).unwrap().0, &[i as f64]);
        }
    }
}
