//! Phase 2 (expand) and the storing half of phase 3 (evaluate): what a new leaf writes into its tree.
//! The environment step and the evaluator call themselves are batched by the executor.

use super::policy::Leaf;
use super::stats::TreeStat;
use crate::forest::{ILLEGAL, Trees};

/// Stores the transition along the leaf's edge: the edge reward, and a new child node with
/// `next_state` (S values) and the transition's `discount` d (0: the episode ended there, so the
/// child is terminal). Returns the child's index, or `None` when the tree is full: the simulation
/// then goes on without storing a node (counted in `stat.overflow`).
pub fn expand(
    tree: &mut Trees,
    stat: &mut TreeStat,
    leaf: &Leaf,
    next_state: &[f32],
    reward: f32,
    discount: f32,
) -> Option<usize> {
    let (node, action) = (leaf.node as usize, leaf.action as usize);
    tree.reward[node * tree.actions + action] = reward;
    match tree.alloc_child(node, action) {
        Some(child) => {
            let s = tree.state_size;
            tree.state[child * s..(child + 1) * s].copy_from_slice(next_state);
            tree.terminal[child] = (discount == 0.0) as u32;
            tree.discount[child] = discount;
            Some(child)
        }
        None => {
            stat.overflow += 1;
            None
        }
    }
}

/// The discount d of a transition (`forest` `discount`): `gamma * d_model`, where the model's own
/// is 0 at the end of an episode, -1 in a two-player zero-sum game (the player to move changes)
/// and 1 otherwise; an environment gives the last two by [`crate::env::BatchEnv::zero_sum`].
#[inline]
pub fn transition_discount(gamma: f32, terminated: bool, zero_sum: bool) -> f32 {
    if terminated {
        0.0
    } else if zero_sum {
        -gamma
    } else {
        gamma
    }
}

/// Stores an evaluation at `node`: priors pi(.|s) (`[A]`) and V(s), and where a legal-action
/// mask `legal` (`[A]`) is given, [`apply_mask`].
pub fn store_evaluation(
    tree: &mut Trees,
    node: usize,
    priors: &[f32],
    value: f32,
    legal: Option<&[bool]>,
) {
    let a = tree.actions;
    tree.prior[node * a..(node + 1) * a].copy_from_slice(priors);
    tree.raw_value[node] = value;
    if let Some(mask) = legal {
        apply_mask(tree, node, mask);
    }
}

/// Applies a legal-action mask (`[A]`, `true` = legal) to `node`: an illegal edge gets
/// [`ILLEGAL`] as its child and prior 0, and the priors are renormalized over the legal actions
/// (uniform over them where the evaluator gave them no mass), so a prior on an illegal action is
/// never selected, noised or learned from. A node with no legal action is terminal (value 0).
pub fn apply_mask(tree: &mut Trees, node: usize, mask: &[bool]) {
    let a = tree.actions;
    let row = node * a..(node + 1) * a;
    let (mut mass, mut legal) = (0.0f32, 0u32);
    for (k, e) in row.clone().enumerate() {
        if mask[k] {
            mass += tree.prior[e];
            legal += 1;
        } else {
            tree.prior[e] = 0.0;
            tree.child[e] = ILLEGAL;
        }
    }
    if legal == 0 {
        tree.terminal[node] = 1;
        return;
    }
    if legal as usize == a && mass > 0.0 {
        return;
    }
    for (k, e) in row.enumerate() {
        if mask[k] {
            tree.prior[e] = if mass > 0.0 {
                tree.prior[e] / mass
            } else {
                1.0 / legal as f32
            };
        }
    }
}
