//! Small deterministic MDPs with exactly known values, as batched environments.
#![allow(dead_code)]

use grove::{BatchEnv, RewardVariant};

pub mod tictactoe;

/// A finite MDP given by tables: state = `[node id]` (S = O = 1), `next[node][a]`, `reward[node][a]`,
/// and `terminal[node]` (terminal on entering).
#[derive(Clone, Debug)]
pub struct TableEnv {
    pub next: Vec<Vec<usize>>,
    pub reward: Vec<Vec<f32>>,
    pub terminal: Vec<bool>,
    pub actions: usize,
}

impl TableEnv {
    /// Exact optimal Q*(node, a) with discount gamma (the graph is a finite DAG ending in terminals).
    pub fn q_star(&self, node: usize, a: usize, gamma: f64, depth_left: usize) -> f64 {
        let r = self.reward[node][a] as f64;
        let n = self.next[node][a];
        if self.terminal[n] || depth_left == 0 {
            return r;
        }
        let best = (0..self.actions)
            .map(|b| self.q_star(n, b, gamma, depth_left - 1))
            .fold(f64::NEG_INFINITY, f64::max);
        r + gamma * best
    }

    /// Exact optimal V*(node): 0 at terminals.
    pub fn v_star(&self, node: usize, gamma: f64) -> f64 {
        if self.terminal[node] {
            return 0.0;
        }
        (0..self.actions)
            .map(|a| self.q_star(node, a, gamma, 64))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// A full tree of `depth` levels with `actions` branches per node; the reward of each edge
    /// comes from `reward(node, a)`. Nodes at the bottom are terminal.
    pub fn full_tree(actions: usize, depth: usize, reward: impl Fn(usize, usize) -> f32) -> Self {
        let mut env = TableEnv {
            next: vec![],
            reward: vec![],
            terminal: vec![],
            actions,
        };
        // Breadth-first numbering: node 0 is the root.
        let mut level = vec![0usize];
        env.next.push(vec![]);
        env.reward.push(vec![]);
        env.terminal.push(false);
        for d in 0..depth {
            let mut next_level = vec![];
            for &node in &level {
                for a in 0..actions {
                    let id = env.next.len();
                    env.next.push(vec![id; actions]);
                    env.reward.push(vec![0.0; actions]);
                    env.terminal.push(d + 1 == depth);
                    env.next[node].push(id);
                    env.reward[node].push(reward(node, a));
                    next_level.push(id);
                }
            }
            level = next_level;
        }
        // Terminal nodes loop to themselves with zero reward.
        for node in 0..env.next.len() {
            if env.next[node].is_empty() {
                env.next[node] = vec![node; actions];
                env.reward[node] = vec![0.0; actions];
            }
        }
        env
    }

    /// A chain for each root action: root action a leads into a chain of `len[a]` steps, each with
    /// reward `step[a]`, the last step terminal and paying `bonus[a]` more. Actions below the root
    /// all move along the chain.
    pub fn chains(len: &[usize], step: &[f32], bonus: &[f32]) -> Self {
        let actions = len.len();
        let mut env = TableEnv {
            next: vec![vec![0; actions]],
            reward: vec![vec![0.0; actions]],
            terminal: vec![false],
            actions,
        };
        for a in 0..actions {
            let mut prev = 0usize;
            for k in 0..len[a] {
                let id = env.next.len();
                env.next.push(vec![id; actions]);
                env.reward.push(vec![0.0; actions]);
                let last = k + 1 == len[a];
                env.terminal.push(last);
                let r = step[a] + if last { bonus[a] } else { 0.0 };
                if prev == 0 {
                    env.next[0][a] = id;
                    env.reward[0][a] = r;
                } else {
                    env.next[prev] = vec![id; actions];
                    env.reward[prev] = vec![r; actions];
                }
                prev = id;
            }
        }
        env
    }
}

impl BatchEnv for TableEnv {
    fn name(&self) -> &str {
        "table"
    }
    fn state_size(&self) -> usize {
        1
    }
    fn obs_size(&self) -> usize {
        1
    }
    fn num_actions(&self) -> usize {
        self.actions
    }
    fn episode_limit(&self) -> usize {
        1000
    }
    fn reward_variant(&self) -> RewardVariant {
        RewardVariant::Raw
    }
    fn reset_unchecked(&self, _seed: u64, states: &mut [f32]) {
        states.fill(0.0);
    }
    fn step_unchecked(
        &self,
        states: &[f32],
        actions: &[u32],
        next: &mut [f32],
        rewards: &mut [f32],
        terminated: &mut [bool],
    ) {
        for i in 0..actions.len() {
            let node = states[i] as usize;
            let a = actions[i] as usize;
            let n = self.next[node][a];
            next[i] = n as f32;
            rewards[i] = self.reward[node][a];
            terminated[i] = self.terminal[n];
        }
    }
}

/// An evaluator that knows the table: uniform priors and the exact V*(s) of each leaf.
pub struct Oracle {
    pub env: TableEnv,
    pub gamma: f64,
}

impl grove::Evaluator for Oracle {
    fn name(&self) -> &str {
        "oracle"
    }
    fn evaluate(
        &mut self,
        leaves: grove::eval::Leaves<'_>,
        priors: &mut [f32],
        values: &mut [f32],
    ) -> grove::Result<()> {
        priors.fill(1.0 / self.env.actions as f32);
        for (v, &s) in values.iter_mut().zip(leaves.states) {
            *v = self.env.v_star(s as usize, self.gamma) as f32;
        }
        Ok(())
    }
}
