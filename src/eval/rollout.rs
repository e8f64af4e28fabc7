//! Uniform priors and the discounted return of a seeded uniformly random rollout (classic MCTS).
//! In a game (legal-action masks, two players) the rollout draws among the legal actions and
//! counts each reward from the view of the player to move at the leaf.

use super::{Evaluator, Leaves};
use crate::env::BatchEnv;
use crate::error::Result;
use crate::rng;
use std::sync::Arc;

/// `V(s) = sum_{k < depth} d^k r_k` along random actions from s, stopping at termination, with
/// d = gamma (or -gamma in a zero-sum game, [`BatchEnv::zero_sum`]: r_k is the k-th mover's
/// reward). Where the environment has legal-action masks, each action is drawn uniformly among
/// the legal ones. All leaves step together; each draws its actions from its own stream key.
pub struct RolloutEvaluator {
    env: Arc<dyn BatchEnv>,
    depth: usize,
    gamma: f32,
    seed: u64,
    // Reused buffers: states `[L, S]`, next states `[L, S]`, actions, rewards, done `[L]`.
    cur: Vec<f32>,
    next: Vec<f32>,
    actions: Vec<u32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    alive: Vec<bool>,
    discount: Vec<f32>,
    legal: Vec<bool>,
}

impl RolloutEvaluator {
    /// Rollouts of at most `depth` steps with discount `gamma`, random actions drawn from `seed`.
    pub fn new(env: Arc<dyn BatchEnv>, depth: usize, gamma: f32, seed: u64) -> Self {
        RolloutEvaluator {
            env,
            depth,
            gamma,
            seed,
            cur: Vec::new(),
            next: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminated: Vec::new(),
            alive: Vec::new(),
            discount: Vec::new(),
            legal: Vec::new(),
        }
    }
}

impl Evaluator for RolloutEvaluator {
    fn name(&self) -> &str {
        "rollout"
    }

    fn inputs(&self) -> super::Inputs {
        super::Inputs {
            states: true,
            obs: false,
        }
    }

    fn evaluate(
        &mut self,
        leaves: Leaves<'_>,
        priors: &mut [f32],
        values: &mut [f32],
    ) -> Result<()> {
        let l = leaves.len();
        let a = self.env.num_actions();
        priors.fill(1.0 / a as f32);
        values.fill(0.0);
        self.cur.clear();
        self.cur.extend_from_slice(leaves.states);
        self.next.resize(self.cur.len(), 0.0);
        self.actions.resize(l, 0);
        self.rewards.resize(l, 0.0);
        self.terminated.resize(l, false);
        self.alive.clear();
        self.alive.resize(l, true);
        self.discount.clear();
        self.discount.resize(l, 1.0);
        let masked = self.env.has_legal_actions();
        let factor = if self.env.zero_sum() {
            -self.gamma
        } else {
            self.gamma
        };
        for step in 0..self.depth {
            if masked {
                self.legal.resize(l * a, false);
                self.env.legal_actions(&self.cur, &mut self.legal)?;
                for (i, act) in self.actions.iter_mut().enumerate() {
                    let row = &self.legal[i * a..(i + 1) * a];
                    let count = row.iter().filter(|&&x| x).count() as u32;
                    // A finished rollout (no legal action) keeps stepping a dead lane.
                    let k = rng::below(self.seed, leaves.keys[i], step as u64, count.max(1));
                    *act = row
                        .iter()
                        .enumerate()
                        .filter(|(_, x)| **x)
                        .nth(k as usize)
                        .map_or(0, |(j, _)| j as u32);
                }
            } else {
                for (i, act) in self.actions.iter_mut().enumerate() {
                    *act = rng::below(self.seed, leaves.keys[i], step as u64, a as u32);
                }
            }
            self.env.step(
                &self.cur,
                &self.actions,
                &mut self.next,
                &mut self.rewards,
                &mut self.terminated,
            )?;
            let mut any = false;
            let lanes = values
                .iter_mut()
                .zip(&mut self.alive)
                .zip(&mut self.discount);
            for (((v, alive), discount), (&r, &done)) in
                lanes.zip(self.rewards.iter().zip(&self.terminated))
            {
                if *alive {
                    *v += *discount * r;
                    *discount *= factor;
                    *alive = !done;
                    any |= *alive;
                }
            }
            std::mem::swap(&mut self.cur, &mut self.next);
            if !any {
                break;
            }
        }
        Ok(())
    }
}
