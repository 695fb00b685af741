//! The uniform replay buffer: preallocated once, no allocation per step.
//!
//! Structure of arrays, f32 observations of a width fixed at construction (26 for the
//! single vessel, 39 for the multi-vessel trainer, whose vessels share one buffer). At the SPEC's capacity of 1e6 transitions it
//! holds `1e6 x (26 + 26 + 3) x 4 B` = 220 MB; the pages are only touched as the buffer
//! fills (the zeroed allocation is lazy).

use std::io::{Read, Write};

use anyhow::{Result, bail};
use eddy_core::N_OBS;

use crate::rng::TrainRng;

/// A ring buffer of transitions `(s, a, r, s', done)`.
pub struct ReplayBuffer {
    capacity: usize,
    width: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    dones: Vec<u8>,
}

/// A sampled minibatch, reused between updates.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// `[B, width]` row-major.
    pub obs: Vec<f32>,
    /// `[B]`.
    pub actions: Vec<u8>,
    /// `[B]`.
    pub rewards: Vec<f32>,
    /// `[B, width]` row-major.
    pub next_obs: Vec<f32>,
    /// `[B]`, 1.0 if terminal.
    pub dones: Vec<f32>,
}

impl Batch {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

impl ReplayBuffer {
    /// `capacity` real transitions of the paper curriculum's first worlds under uniformly
    /// random actions (environment seed 3, actions from stream (3, 1)): the batches the
    /// gradient-step benchmark and the trainer's floor example time.
    pub fn filled_at_random(capacity: usize) -> Result<Self> {
        let mut replay = ReplayBuffer::new(capacity);
        let mut env = crate::env::TrainEnv::new(3, crate::env::Curriculum::Paper)?;
        let mut rng = TrainRng::for_stream(3, 1);
        for step in 0..capacity as u64 {
            let obs = *env.obs();
            let action = rng.below(9) as usize;
            let t = env.step(action);
            replay.push(&obs, action, t.reward, &t.next_obs, t.done);
            if t.done {
                env.reset_next(step + 1)?;
            }
        }
        Ok(replay)
    }

    /// An empty buffer of `capacity` single-vessel transitions, allocated now.
    pub fn new(capacity: usize) -> Self {
        Self::with_width(capacity, N_OBS)
    }

    /// An empty buffer of `capacity` transitions of `width`-float observations.
    pub fn with_width(capacity: usize, width: usize) -> Self {
        let capacity = capacity.max(1);
        let width = width.max(1);
        ReplayBuffer {
            capacity,
            width,
            len: 0,
            next: 0,
            obs: vec![0.0; capacity * width],
            next_obs: vec![0.0; capacity * width],
            actions: vec![0; capacity],
            rewards: vec![0.0; capacity],
            dones: vec![0; capacity],
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Capacity.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Observation width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Stores one transition, overwriting the oldest when full; observations of another
    /// width than the buffer's are cut or zero-padded (the trainers never give one).
    pub fn push(&mut self, obs: &[f32], action: usize, reward: f32, next_obs: &[f32], done: bool) {
        let (i, w) = (self.next, self.width);
        copy_row(&mut self.obs[i * w..(i + 1) * w], obs);
        copy_row(&mut self.next_obs[i * w..(i + 1) * w], next_obs);
        self.actions[i] = action as u8;
        self.rewards[i] = reward;
        self.dones[i] = u8::from(done);
        self.next = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Draws `batch_size` transitions uniformly with replacement into `batch`.
    pub fn sample(&self, batch_size: usize, rng: &mut TrainRng, batch: &mut Batch) {
        batch.obs.clear();
        batch.next_obs.clear();
        batch.actions.clear();
        batch.rewards.clear();
        batch.dones.clear();
        for _ in 0..batch_size {
            let i = rng.below(self.len.max(1) as u64) as usize;
            let w = self.width;
            batch.obs.extend_from_slice(&self.obs[i * w..(i + 1) * w]);
            batch.next_obs.extend_from_slice(&self.next_obs[i * w..(i + 1) * w]);
            batch.actions.push(self.actions[i]);
            batch.rewards.push(self.rewards[i]);
            batch.dones.push(f32::from(self.dones[i]));
        }
    }

    /// Bytes [`ReplayBuffer::write_to`] writes.
    pub fn encoded_len(&self) -> usize {
        24 + self.len * (2 * 4 * self.width + 1 + 4 + 1)
    }

    /// Writes the stored part (`len` transitions, in slot order) and the ring position.
    pub fn write_to(&self, out: &mut impl Write) -> std::io::Result<()> {
        for v in [self.capacity as u64, self.len as u64, self.next as u64] {
            out.write_all(&v.to_le_bytes())?;
        }
        let n = self.len;
        write_f32s(out, &self.obs[..n * self.width])?;
        write_f32s(out, &self.next_obs[..n * self.width])?;
        out.write_all(&self.actions[..n])?;
        write_f32s(out, &self.rewards[..n])?;
        out.write_all(&self.dones[..n])
    }

    /// Reads what [`ReplayBuffer::write_to`] wrote into a buffer of the same capacity and
    /// width (the width is the run's, not in the section).
    pub fn read_from(&mut self, input: &mut impl Read) -> Result<()> {
        let mut word = [0u8; 8];
        let mut header = [0u64; 3];
        for h in header.iter_mut() {
            input.read_exact(&mut word)?;
            *h = u64::from_le_bytes(word);
        }
        let [capacity, len, next] = header.map(|v| v as usize);
        if capacity != self.capacity || len > capacity || next >= capacity.max(1) {
            bail!(
                "replay buffer section: capacity {capacity}, len {len}, next {next} (this run has capacity {})",
                self.capacity
            );
        }
        read_f32s(input, &mut self.obs[..len * self.width])?;
        read_f32s(input, &mut self.next_obs[..len * self.width])?;
        input.read_exact(&mut self.actions[..len])?;
        read_f32s(input, &mut self.rewards[..len])?;
        input.read_exact(&mut self.dones[..len])?;
        if self.actions[..len].iter().any(|&a| usize::from(a) >= eddy_core::N_ACTIONS) {
            bail!("replay buffer section holds an action outside 0..9");
        }
        self.len = len;
        self.next = next;
        Ok(())
    }
}

/// `src` into `dst`, cut or zero-padded to `dst`'s length.
fn copy_row(dst: &mut [f32], src: &[f32]) {
    let n = dst.len().min(src.len());
    dst[..n].copy_from_slice(&src[..n]);
    dst[n..].fill(0.0);
}

fn write_f32s(out: &mut impl Write, values: &[f32]) -> std::io::Result<()> {
    let mut chunk = Vec::with_capacity(4 * 4096);
    for block in values.chunks(4096) {
        chunk.clear();
        for v in block {
            chunk.extend_from_slice(&v.to_le_bytes());
        }
        out.write_all(&chunk)?;
    }
    Ok(())
}

fn read_f32s(input: &mut impl Read, values: &mut [f32]) -> std::io::Result<()> {
    let mut chunk = vec![0u8; 4 * 4096];
    for block in values.chunks_mut(4096) {
        let bytes = &mut chunk[..4 * block.len()];
        input.read_exact(bytes)?;
        for (v, b) in block.iter_mut().zip(bytes.chunks_exact(4)) {
            *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_and_round_trip() {
        let mut buffer = ReplayBuffer::new(3);
        for k in 0..5 {
            let o = [k as f32; N_OBS];
            buffer.push(&o, k % 9, k as f32, &o, k == 4);
        }
        assert_eq!(buffer.len(), 3);
        let mut bytes = Vec::new();
        buffer.write_to(&mut bytes).unwrap();
        let mut copy = ReplayBuffer::new(3);
        copy.read_from(&mut bytes.as_slice()).unwrap();
        assert_eq!(copy.obs, buffer.obs);
        assert_eq!(copy.dones, buffer.dones);
        assert_eq!(copy.next, buffer.next);
        let mut batch = Batch::default();
        copy.sample(8, &mut TrainRng::for_stream(0, 0), &mut batch);
        assert_eq!(batch.len(), 8);
        assert!(batch.rewards.iter().all(|&r| (2.0..=4.0).contains(&r)));
        assert!(ReplayBuffer::new(4).read_from(&mut bytes.as_slice()).is_err());
    }
}
