//! Replay memory: a FIFO of (observation, pi_hat, V_hat), the oldest entries overwritten first.

use crate::rng;

/// A ring of at most `capacity` samples: `obs` `[M, O]`, `policy` `[M, A]`, `value` `[M]`.
#[derive(Clone, Debug)]
pub struct Replay {
    capacity: usize,
    obs_size: usize,
    actions: usize,
    obs: Vec<f32>,
    policy: Vec<f32>,
    value: Vec<f32>,
    /// Next slot to write; samples pushed in total.
    head: usize,
    pushed: u64,
}

impl Replay {
    /// An empty memory for at most `capacity` samples of observation size O = `obs_size` and A =
    /// `actions` actions.
    pub fn new(capacity: usize, obs_size: usize, actions: usize) -> Self {
        Replay {
            capacity,
            obs_size,
            actions,
            obs: Vec::with_capacity(capacity * obs_size),
            policy: Vec::with_capacity(capacity * actions),
            value: Vec::with_capacity(capacity),
            head: 0,
            pushed: 0,
        }
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.value.len()
    }

    /// No sample held yet.
    pub fn is_empty(&self) -> bool {
        self.value.is_empty()
    }

    /// Samples ever pushed.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Adds one sample, evicting the oldest when full.
    pub fn push(&mut self, obs: &[f32], policy: &[f32], value: f32) {
        let (o, a) = (self.obs_size, self.actions);
        if self.value.len() < self.capacity {
            self.obs.extend_from_slice(obs);
            self.policy.extend_from_slice(policy);
            self.value.push(value);
        } else {
            let h = self.head;
            self.obs[h * o..(h + 1) * o].copy_from_slice(obs);
            self.policy[h * a..(h + 1) * a].copy_from_slice(policy);
            self.value[h] = value;
        }
        self.head = (self.head + 1) % self.capacity;
        self.pushed += 1;
    }

    /// A seeded permutation of the held samples (Fisher-Yates), for one epoch.
    pub fn shuffled(&self, seed: u64, epoch: u64) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..self.len()).collect();
        let mut s = rng::Stream::new(seed ^ 0x7e91, epoch);
        for i in (1..idx.len()).rev() {
            let j = s.below(i as u32 + 1) as usize;
            idx.swap(i, j);
        }
        idx
    }

    /// Gathers the samples `idx` into minibatch buffers `[M, O]`, `[M, A]`, `[M]`.
    pub fn gather(
        &self,
        idx: &[usize],
        obs: &mut Vec<f32>,
        policy: &mut Vec<f32>,
        value: &mut Vec<f32>,
    ) {
        let (o, a) = (self.obs_size, self.actions);
        obs.clear();
        policy.clear();
        value.clear();
        for &i in idx {
            obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            policy.extend_from_slice(&self.policy[i * a..(i + 1) * a]);
            value.push(self.value[i]);
        }
    }

    /// The raw arrays and ring position, for checkpoints: `(obs, policy, value, head, pushed)`.
    pub fn parts(&self) -> (&[f32], &[f32], &[f32], usize, u64) {
        (&self.obs, &self.policy, &self.value, self.head, self.pushed)
    }

    /// Restores [`Replay::parts`].
    pub fn restore(
        &mut self,
        obs: Vec<f32>,
        policy: Vec<f32>,
        value: Vec<f32>,
        head: usize,
        pushed: u64,
    ) {
        self.obs = obs;
        self.policy = policy;
        self.value = value;
        self.head = head % self.capacity.max(1);
        self.pushed = pushed;
    }
}
