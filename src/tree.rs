//! A forest as arrays in mctx's `Tree` layout ([`TreeArrays`]), so that a user can look inside a
//! search: from Rust, from Python (`grove.Planner.tree()`, mctx's `search_tree`) and as JSON.
//!
//! Shapes: B trees, N nodes (the most any tree uses, so every tree is padded to it), A actions,
//! S state values. Node 0 of every tree is its root. Sentinels as in mctx: -1 for "no node"
//! (`parents` at the root and past a tree's last node, `children_index` of an unexpanded or
//! illegal edge, `action_from_parent` at the root); numbers of nodes and edges that do not exist
//! are 0.

use crate::forest::{self, Forest};
use serde::Serialize;

/// mctx's "no node" (`Tree.NO_PARENT`, `Tree.UNVISITED`).
pub const NO_NODE: i32 = -1;

/// The forest's trees in mctx's layout, row-major (`[b][n][a]` is `(b * N + n) * A + a`).
#[derive(Clone, Debug, Serialize)]
pub struct TreeArrays {
    /// B.
    pub trees: usize,
    /// N: nodes per tree here (the most any tree uses).
    pub nodes: usize,
    /// A.
    pub actions: usize,
    /// S.
    pub state_size: usize,
    /// `[B, N]` visits of each node (its first evaluation counts 1).
    pub node_visits: Vec<i32>,
    /// `[B, N]` the evaluator's or model's value of each node, V(s).
    pub raw_values: Vec<f32>,
    /// `[B, N]` the mean of every return backed up through the node (its raw value included):
    /// (raw + sum_a W(s, a)) / n(s), mctx's `node_values`.
    pub node_values: Vec<f32>,
    /// `[B, N]` each node's parent, -1 at the root.
    pub parents: Vec<i32>,
    /// `[B, N]` the action that led to each node, -1 at the root.
    pub action_from_parent: Vec<i32>,
    /// `[B, N, A]` the child along each edge, -1 where none (unexpanded or illegal).
    pub children_index: Vec<i32>,
    /// `[B, N, A]` the prior pi(a | s) (a probability; 0 on illegal actions).
    pub children_prior: Vec<f32>,
    /// `[B, N, A]` ln of the prior (-inf where it is 0): softmax gives the prior back.
    pub children_prior_logits: Vec<f32>,
    /// `[B, N, A]` visits of each edge.
    pub children_visits: Vec<i32>,
    /// `[B, N, A]` r(s, a) of each expanded edge.
    pub children_rewards: Vec<f32>,
    /// `[B, N, A]` the discount d of each expanded edge (gamma x the model's; 0 at a terminal).
    pub children_discounts: Vec<f32>,
    /// `[B, N, A]` the child's `node_values` (0 where none).
    pub children_values: Vec<f32>,
    /// `[B, N, A]` Q(s, a) = W(s, a) / n(s, a), grove's mean return of the edge (0 where
    /// unvisited); mctx's `qvalues` are r + d x `children_values`, the same number.
    pub children_q: Vec<f32>,
    /// `[B, N, A]` whether each action is legal at the node.
    pub children_legal: Vec<bool>,
    /// `[B, N, S]` each node's state (or embedding), mctx's `embeddings`.
    pub embeddings: Vec<f32>,
    /// `[B, A]` the roots' illegal actions, mctx's `root_invalid_actions`.
    pub root_invalid_actions: Vec<bool>,
}

impl TreeArrays {
    /// The arrays of every tree of `forest`.
    pub fn of(forest: &Forest) -> TreeArrays {
        let shape = forest.shape();
        let (b, cap, a, s) = (shape.trees, shape.capacity, shape.actions, shape.state_size);
        let n = forest::nodes_in_use(forest.next_free()).clamp(1, cap.max(1));
        let mut t = TreeArrays {
            trees: b,
            nodes: n,
            actions: a,
            state_size: s,
            node_visits: vec![0; b * n],
            raw_values: vec![0.0; b * n],
            node_values: vec![0.0; b * n],
            parents: vec![NO_NODE; b * n],
            action_from_parent: vec![NO_NODE; b * n],
            children_index: vec![NO_NODE; b * n * a],
            children_prior: vec![0.0; b * n * a],
            children_prior_logits: vec![f32::NEG_INFINITY; b * n * a],
            children_visits: vec![0; b * n * a],
            children_rewards: vec![0.0; b * n * a],
            children_discounts: vec![0.0; b * n * a],
            children_values: vec![0.0; b * n * a],
            children_q: vec![0.0; b * n * a],
            children_legal: vec![false; b * n * a],
            embeddings: vec![0.0; b * n * s],
            root_invalid_actions: vec![false; b * a],
        };
        for tree in 0..b {
            let used = (forest.next_free()[tree] as usize).min(n);
            // Node values first: an edge's `children_values` reads its child's.
            for node in 0..used {
                let (src, dst) = (tree * cap + node, tree * n + node);
                let visits = forest.node_visits()[src];
                let w: f32 = forest.edge_value_sum()[src * a..(src + 1) * a].iter().sum();
                t.node_visits[dst] = visits as i32;
                t.raw_values[dst] = forest.raw_value()[src];
                t.node_values[dst] = if visits > 0 {
                    (forest.raw_value()[src] + w) / visits as f32
                } else {
                    0.0
                };
                t.parents[dst] = forest.parent()[src].max(NO_NODE);
                if node > 0 {
                    t.action_from_parent[dst] = forest.action_from_parent()[src] as i32;
                }
                t.embeddings[dst * s..(dst + 1) * s]
                    .copy_from_slice(&forest.state()[src * s..(src + 1) * s]);
            }
            for node in 0..used {
                let (src, dst) = (tree * cap + node, tree * n + node);
                for k in 0..a {
                    let (e, f) = (src * a + k, dst * a + k);
                    let child = forest.child()[e];
                    let p = forest.prior()[e];
                    let visits = forest.edge_visits()[e];
                    t.children_prior[f] = p;
                    t.children_prior_logits[f] = p.ln();
                    t.children_visits[f] = visits as i32;
                    t.children_rewards[f] = forest.reward()[e];
                    t.children_legal[f] = child != forest::ILLEGAL;
                    if visits > 0 {
                        t.children_q[f] = forest.edge_value_sum()[e] / visits as f32;
                    }
                    if child >= 0 && (child as usize) < n {
                        let c = child as usize;
                        t.children_index[f] = child;
                        t.children_discounts[f] = forest.discount()[tree * cap + c];
                        t.children_values[f] = t.node_values[tree * n + c];
                    }
                }
            }
            for k in 0..a {
                t.root_invalid_actions[tree * a + k] = !t.children_legal[tree * n * a + k];
            }
        }
        t
    }

    /// The arrays as one JSON object (every array flat, row-major, with the sizes beside them;
    /// -inf logits as null).
    pub fn to_json(&self) -> crate::error::Result<String> {
        serde_json::to_string(self)
            .map_err(|e| crate::error::Error::config(format!("tree JSON: {e}")))
    }
}
