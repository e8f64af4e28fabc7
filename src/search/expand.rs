//! Phase 2 (expand) and the storing half of phase 3 (evaluate): what a new leaf writes into its tree.
//! The environment step and the evaluator call themselves are batched by the executor.

use super::policy::Leaf;
use super::stats::TreeStat;
use crate::forest::Trees;

/// Stores the environment step along the leaf's edge: the edge reward, and a new child node with
/// `next_state` (S values) and its terminal flag. Returns the child's index, or `None` when the tree
/// is full: the simulation then goes on without storing a node (counted in `stat.overflow`).
pub fn expand(
    tree: &mut Trees,
    stat: &mut TreeStat,
    leaf: &Leaf,
    next_state: &[f32],
    reward: f32,
    terminated: bool,
) -> Option<usize> {
    let (node, action) = (leaf.node as usize, leaf.action as usize);
    tree.reward[node * tree.actions + action] = reward;
    match tree.alloc_child(node, action) {
        Some(child) => {
            let s = tree.state_size;
            tree.state[child * s..(child + 1) * s].copy_from_slice(next_state);
            tree.terminal[child] = terminated as u32;
            Some(child)
        }
        None => {
            stat.overflow += 1;
            None
        }
    }
}

/// Stores an evaluation at `node`: priors pi(.|s) (`[A]`) and V(s).
pub fn store_evaluation(tree: &mut Trees, node: usize, priors: &[f32], value: f32) {
    let a = tree.actions;
    tree.prior[node * a..(node + 1) * a].copy_from_slice(priors);
    tree.raw_value[node] = value;
}
