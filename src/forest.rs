//! The forest: B trees of capacity N nodes and A actions, stored as flat struct-of-arrays.
//!
//! Node arrays are indexed `[tree * N + node]`, edge arrays `[(tree * N + node) * A + action]`,
//! states `[(tree * N + node) * S + k]`: the same layout on the CPU and in GPU storage buffers. The
//! root of every tree is node 0 (tree reuse compacts the kept subtree to the front), and nodes are
//! allocated in creation order, so a parent's index is always below its children's.
//!
//! Storage knows no policy: it allocates, links, resets and compacts; `search` decides what to store.

use crate::error::{Error, Result, check_len};

/// No child behind this edge yet (`child`), or no parent (`parent` of a root).
pub const NONE: i32 = -1;

/// The sizes of a forest.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// B: number of trees.
    pub trees: usize,
    /// N: nodes per tree.
    pub capacity: usize,
    /// A: actions per node.
    pub actions: usize,
    /// S: f32 values per environment state.
    pub state_size: usize,
}

impl Shape {
    /// Checks root states for every tree: `[B, S]`.
    pub fn check_roots(&self, states: &[f32]) -> Result<()> {
        let (b, s) = (self.trees, self.state_size);
        check_len(
            "root states",
            || format!("[B, S] = [{b}, {s}]"),
            b * s,
            states.len(),
        )
    }

    /// Checks a tree index and one root state `[S]` for it.
    pub fn check_tree_root(&self, t: usize, state: &[f32]) -> Result<()> {
        let (b, s) = (self.trees, self.state_size);
        if t >= b {
            return Err(Error::config(format!(
                "tree index {t} out of range: there are {b} trees (0..{b})"
            )));
        }
        check_len("root state", || format!("[S] = [{s}]"), s, state.len())
    }
}

/// A contiguous range of trees of a [`Forest`] (or the whole forest), borrowed mutably. The slices
/// start at the range's first tree; the shapes below are for `len` trees.
#[derive(Debug)]
pub struct Trees<'a> {
    /// N: nodes per tree.
    pub capacity: usize,
    /// A: actions per node.
    pub actions: usize,
    /// S: f32 values per environment state.
    pub state_size: usize,
    /// Index of the first tree of this range in the forest.
    pub first: usize,
    /// `[len, N, S]` environment state of each node.
    pub state: &'a mut [f32],
    /// `[len, N]` parent node index, [`NONE`] at the root.
    pub parent: &'a mut [i32],
    /// `[len, N]` the action on the edge from the parent.
    pub action_from_parent: &'a mut [u32],
    /// `[len, N]` simulations that passed through the node, its creation included.
    pub node_visits: &'a mut [u32],
    /// `[len, N]` V(s) from the evaluator when the node was created (0 at terminals).
    pub raw_value: &'a mut [f32],
    /// `[len, N]` 1 where the environment terminated on entering the node.
    pub terminal: &'a mut [u32],
    /// `[len, N, A]` child node index, [`NONE`] while the edge is unexpanded.
    pub child: &'a mut [i32],
    /// `[len, N, A]` pi(a|s), the evaluator's prior.
    pub prior: &'a mut [f32],
    /// `[len, N, A]` r(s, a) from the environment step along the edge.
    pub reward: &'a mut [f32],
    /// `[len, N, A]` n(s, a).
    pub edge_visits: &'a mut [u32],
    /// `[len, N, A]` W(s, a): the sum of the returns backed up through the edge.
    pub edge_value_sum: &'a mut [f32],
    /// `[len]` the next free node index (= nodes in use).
    pub next_free: &'a mut [u32],
    /// `[len, N]` scratch for compaction (old index -> new index).
    pub remap: &'a mut [i32],
}

/// The whole forest, owning its arrays. See the module docs for the layout.
#[derive(Clone, Debug)]
pub struct Forest {
    shape: Shape,
    state: Vec<f32>,
    parent: Vec<i32>,
    action_from_parent: Vec<u32>,
    node_visits: Vec<u32>,
    raw_value: Vec<f32>,
    terminal: Vec<u32>,
    child: Vec<i32>,
    prior: Vec<f32>,
    reward: Vec<f32>,
    edge_visits: Vec<u32>,
    edge_value_sum: Vec<f32>,
    next_free: Vec<u32>,
    remap: Vec<i32>,
}

impl Forest {
    /// An empty forest: every tree holds one root node with zero state, unevaluated (0 visits).
    pub fn new(shape: Shape) -> Self {
        let Shape {
            trees: b,
            capacity: n,
            actions: a,
            state_size: s,
        } = shape;
        let mut f = Forest {
            shape,
            state: vec![0.0; b * n * s],
            parent: vec![NONE; b * n],
            action_from_parent: vec![0; b * n],
            node_visits: vec![0; b * n],
            raw_value: vec![0.0; b * n],
            terminal: vec![0; b * n],
            child: vec![NONE; b * n * a],
            prior: vec![0.0; b * n * a],
            reward: vec![0.0; b * n * a],
            edge_visits: vec![0; b * n * a],
            edge_value_sum: vec![0.0; b * n * a],
            next_free: vec![1; b],
            remap: vec![NONE; b * n],
        };
        f.next_free.fill(1);
        f
    }

    /// B, N, A and S of this forest.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// Bytes held by the forest's arrays.
    pub fn bytes(&self) -> usize {
        let Shape {
            trees: b,
            capacity: n,
            actions: a,
            state_size: s,
        } = self.shape;
        4 * (b * n * s + b * n * 6 + b * n * a * 5 + b)
    }

    /// All trees, mutably.
    pub fn trees_mut(&mut self) -> Trees<'_> {
        let Shape {
            capacity,
            actions,
            state_size,
            ..
        } = self.shape;
        Trees {
            capacity,
            actions,
            state_size,
            first: 0,
            state: &mut self.state,
            parent: &mut self.parent,
            action_from_parent: &mut self.action_from_parent,
            node_visits: &mut self.node_visits,
            raw_value: &mut self.raw_value,
            terminal: &mut self.terminal,
            child: &mut self.child,
            prior: &mut self.prior,
            reward: &mut self.reward,
            edge_visits: &mut self.edge_visits,
            edge_value_sum: &mut self.edge_value_sum,
            next_free: &mut self.next_free,
            remap: &mut self.remap,
        }
    }

    /// Replaces every tree by a single unevaluated root with the given state (`[B, S]`).
    pub fn reset_roots(&mut self, states: &[f32]) -> Result<()> {
        self.shape.check_roots(states)?;
        let (b, s) = (self.shape.trees, self.shape.state_size);
        let mut all = self.trees_mut();
        for t in 0..b {
            all.tree(t).reset(&states[t * s..(t + 1) * s]);
        }
        Ok(())
    }

    // Read-only views of the arrays (shapes as in [`Trees`]), for results, tests and upload.
    /// `[B, N, S]` environment state of each node.
    pub fn state(&self) -> &[f32] {
        &self.state
    }
    /// `[B, N]` parent node index, [`NONE`] at a root.
    pub fn parent(&self) -> &[i32] {
        &self.parent
    }
    /// `[B, N]` the action on the edge from the parent.
    pub fn action_from_parent(&self) -> &[u32] {
        &self.action_from_parent
    }
    /// `[B, N]` simulations that passed through the node, its creation included.
    pub fn node_visits(&self) -> &[u32] {
        &self.node_visits
    }
    /// `[B, N]` V(s) from the evaluator when the node was created (0 at terminals).
    pub fn raw_value(&self) -> &[f32] {
        &self.raw_value
    }
    /// `[B, N]` 1 where the environment terminated on entering the node.
    pub fn terminal(&self) -> &[u32] {
        &self.terminal
    }
    /// `[B, N, A]` child node index, [`NONE`] while the edge is unexpanded.
    pub fn child(&self) -> &[i32] {
        &self.child
    }
    /// `[B, N, A]` pi(a|s), the evaluator's prior.
    pub fn prior(&self) -> &[f32] {
        &self.prior
    }
    /// `[B, N, A]` r(s, a) from the environment step along the edge.
    pub fn reward(&self) -> &[f32] {
        &self.reward
    }
    /// `[B, N, A]` n(s, a): visits of the edge.
    pub fn edge_visits(&self) -> &[u32] {
        &self.edge_visits
    }
    /// `[B, N, A]` W(s, a): the sum of the returns backed up through the edge.
    pub fn edge_value_sum(&self) -> &[f32] {
        &self.edge_value_sum
    }
    /// `[B]` the next free node index of each tree (= nodes in use).
    pub fn next_free(&self) -> &[u32] {
        &self.next_free
    }
}

impl<'a> Trees<'a> {
    /// Number of trees in this range.
    pub fn len(&self) -> usize {
        self.next_free.len()
    }

    /// No trees in this range.
    pub fn is_empty(&self) -> bool {
        self.next_free.is_empty()
    }

    /// A shorter-lived borrow of the same range.
    pub fn reborrow(&mut self) -> Trees<'_> {
        Trees {
            capacity: self.capacity,
            actions: self.actions,
            state_size: self.state_size,
            first: self.first,
            state: self.state,
            parent: self.parent,
            action_from_parent: self.action_from_parent,
            node_visits: self.node_visits,
            raw_value: self.raw_value,
            terminal: self.terminal,
            child: self.child,
            prior: self.prior,
            reward: self.reward,
            edge_visits: self.edge_visits,
            edge_value_sum: self.edge_value_sum,
            next_free: self.next_free,
            remap: self.remap,
        }
    }

    /// Splits into trees `[0, k)` and `[k, len)` (k <= len).
    pub fn split_at(self, k: usize) -> (Trees<'a>, Trees<'a>) {
        let (n, a, s) = (self.capacity, self.actions, self.state_size);
        let (state, state_r) = self.state.split_at_mut(k * n * s);
        let (parent, parent_r) = self.parent.split_at_mut(k * n);
        let (action_from_parent, action_from_parent_r) =
            self.action_from_parent.split_at_mut(k * n);
        let (node_visits, node_visits_r) = self.node_visits.split_at_mut(k * n);
        let (raw_value, raw_value_r) = self.raw_value.split_at_mut(k * n);
        let (terminal, terminal_r) = self.terminal.split_at_mut(k * n);
        let (child, child_r) = self.child.split_at_mut(k * n * a);
        let (prior, prior_r) = self.prior.split_at_mut(k * n * a);
        let (reward, reward_r) = self.reward.split_at_mut(k * n * a);
        let (edge_visits, edge_visits_r) = self.edge_visits.split_at_mut(k * n * a);
        let (edge_value_sum, edge_value_sum_r) = self.edge_value_sum.split_at_mut(k * n * a);
        let (next_free, next_free_r) = self.next_free.split_at_mut(k);
        let (remap, remap_r) = self.remap.split_at_mut(k * n);
        let left = Trees {
            capacity: n,
            actions: a,
            state_size: s,
            first: self.first,
            state,
            parent,
            action_from_parent,
            node_visits,
            raw_value,
            terminal,
            child,
            prior,
            reward,
            edge_visits,
            edge_value_sum,
            next_free,
            remap,
        };
        let right = Trees {
            capacity: n,
            actions: a,
            state_size: s,
            first: self.first + k,
            state: state_r,
            parent: parent_r,
            action_from_parent: action_from_parent_r,
            node_visits: node_visits_r,
            raw_value: raw_value_r,
            terminal: terminal_r,
            child: child_r,
            prior: prior_r,
            reward: reward_r,
            edge_visits: edge_visits_r,
            edge_value_sum: edge_value_sum_r,
            next_free: next_free_r,
            remap: remap_r,
        };
        (left, right)
    }

    /// Splits into consecutive ranges of at most `per` trees (the last may be shorter).
    pub fn chunks(self, per: usize) -> Vec<Trees<'a>> {
        let per = per.max(1);
        let mut out = Vec::with_capacity(self.len().div_ceil(per));
        let mut rest = self;
        while rest.len() > per {
            let (head, tail) = rest.split_at(per);
            out.push(head);
            rest = tail;
        }
        if !rest.is_empty() {
            out.push(rest);
        }
        out
    }

    /// Tree `t` of this range alone (a range of length 1). One bounds check per array: this sits on
    /// the hot path of every phase.
    #[inline]
    pub fn tree(&mut self, t: usize) -> Trees<'_> {
        let (n, a, s) = (self.capacity, self.actions, self.state_size);
        let (node, edge) = (t * n..(t + 1) * n, t * n * a..(t + 1) * n * a);
        Trees {
            capacity: n,
            actions: a,
            state_size: s,
            first: self.first + t,
            state: &mut self.state[t * n * s..(t + 1) * n * s],
            parent: &mut self.parent[node.clone()],
            action_from_parent: &mut self.action_from_parent[node.clone()],
            node_visits: &mut self.node_visits[node.clone()],
            raw_value: &mut self.raw_value[node.clone()],
            terminal: &mut self.terminal[node.clone()],
            child: &mut self.child[edge.clone()],
            prior: &mut self.prior[edge.clone()],
            reward: &mut self.reward[edge.clone()],
            edge_visits: &mut self.edge_visits[edge.clone()],
            edge_value_sum: &mut self.edge_value_sum[edge],
            next_free: &mut self.next_free[t..t + 1],
            remap: &mut self.remap[node],
        }
    }

    // ----- single-tree operations: `self` must be a range of one tree (see [`Trees::tree`]) -----

    /// Makes this tree one unevaluated root with `state` (S values).
    pub fn reset(&mut self, state: &[f32]) {
        let used = self.next_free[0] as usize;
        let a = self.actions;
        self.parent[..used].fill(NONE);
        self.node_visits[..used].fill(0);
        self.raw_value[..used].fill(0.0);
        self.terminal[..used].fill(0);
        self.child[..used * a].fill(NONE);
        self.prior[..used * a].fill(0.0);
        self.reward[..used * a].fill(0.0);
        self.edge_visits[..used * a].fill(0);
        self.edge_value_sum[..used * a].fill(0.0);
        self.state[..self.state_size].copy_from_slice(state);
        self.next_free[0] = 1;
    }

    /// Allocates a child of `node` along `action` and returns its index, or `None` when the tree is
    /// full (the caller then searches on without storing the node).
    pub fn alloc_child(&mut self, node: usize, action: usize) -> Option<usize> {
        let new = self.next_free[0] as usize;
        if new >= self.capacity {
            return None;
        }
        self.next_free[0] += 1;
        self.parent[new] = node as i32;
        self.action_from_parent[new] = action as u32;
        self.child[node * self.actions + action] = new as i32;
        Some(new)
    }

    /// The S values of `node`'s state.
    pub fn node_state(&self, node: usize) -> &[f32] {
        &self.state[node * self.state_size..(node + 1) * self.state_size]
    }

    /// Tree reuse: the subtree under the root's edge `action` becomes the whole tree, root at node 0,
    /// every statistic kept; the rest of the capacity is freed. Returns `false` (and changes nothing)
    /// when that edge has no child.
    ///
    /// Kept nodes keep their creation order, so each moves to an index at or below its old one and
    /// one forward pass can copy in place.
    pub fn reroot(&mut self, action: usize) -> bool {
        let a = self.actions;
        let s = self.state_size;
        let new_root = self.child[action];
        if new_root == NONE {
            return false;
        }
        let used = self.next_free[0] as usize;
        let remap = &mut self.remap[..used];
        remap.fill(NONE);
        // Mark the subtree: parents precede children, so one forward pass suffices.
        remap[new_root as usize] = 0;
        for node in new_root as usize + 1..used {
            let p = self.parent[node];
            if p >= 0 && remap[p as usize] != NONE {
                remap[node] = 0;
            }
        }
        let mut kept = 0usize;
        for slot in remap.iter_mut() {
            if *slot != NONE {
                *slot = kept as i32;
                kept += 1;
            }
        }
        for old in new_root as usize..used {
            let new = remap[old];
            if new == NONE {
                continue;
            }
            let new = new as usize;
            let p = self.parent[old];
            self.parent[new] = if new == 0 { NONE } else { remap[p as usize] };
            self.action_from_parent[new] = if new == 0 {
                0
            } else {
                self.action_from_parent[old]
            };
            self.node_visits[new] = self.node_visits[old];
            self.raw_value[new] = self.raw_value[old];
            self.terminal[new] = self.terminal[old];
            self.state.copy_within(old * s..(old + 1) * s, new * s);
            for k in 0..a {
                let (eo, en) = (old * a + k, new * a + k);
                let c = self.child[eo];
                self.child[en] = if c == NONE { NONE } else { remap[c as usize] };
                self.prior[en] = self.prior[eo];
                self.reward[en] = self.reward[eo];
                self.edge_visits[en] = self.edge_visits[eo];
                self.edge_value_sum[en] = self.edge_value_sum[eo];
            }
        }
        // Clear the freed tail so unexpanded-edge invariants hold for the next allocations.
        self.parent[kept..used].fill(NONE);
        self.node_visits[kept..used].fill(0);
        self.raw_value[kept..used].fill(0.0);
        self.terminal[kept..used].fill(0);
        self.child[kept * a..used * a].fill(NONE);
        self.prior[kept * a..used * a].fill(0.0);
        self.reward[kept * a..used * a].fill(0.0);
        self.edge_visits[kept * a..used * a].fill(0);
        self.edge_value_sum[kept * a..used * a].fill(0.0);
        self.next_free[0] = kept as u32;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape() -> Shape {
        Shape {
            trees: 3,
            capacity: 8,
            actions: 2,
            state_size: 1,
        }
    }

    #[test]
    fn chunks_cover_every_tree_once() {
        let mut f = Forest::new(shape());
        let chunks = f.trees_mut().chunks(2);
        assert_eq!(
            chunks.iter().map(|c| c.len()).collect::<Vec<_>>(),
            vec![2, 1]
        );
        assert_eq!(chunks[1].first, 2);
        assert_eq!(chunks[1].parent.len(), 8);
    }

    #[test]
    fn reroot_keeps_subtree_in_creation_order() {
        let mut f = Forest::new(shape());
        f.reset_roots(&[0.0, 10.0, 20.0]).unwrap();
        let mut all = f.trees_mut();
        let mut t = all.tree(1);
        // root 0 -> (a0) 1, (a1) 2; 1 -> (a0) 3; 2 -> (a1) 4; 3 -> (a1) 5
        for (parent, action, state) in [
            (0, 0, 11.0),
            (0, 1, 12.0),
            (1, 0, 13.0),
            (2, 1, 14.0),
            (3, 1, 15.0),
        ] {
            let n = t.alloc_child(parent, action).unwrap();
            t.state[n] = state;
            t.node_visits[n] = n as u32;
            t.edge_visits[parent * 2 + action] = n as u32;
        }
        assert!(t.reroot(0));
        assert_eq!(t.next_free[0], 3);
        assert_eq!(&t.state[..3], &[11.0, 13.0, 15.0]);
        assert_eq!(&t.parent[..3], &[NONE, 0, 1]);
        assert_eq!(&t.child[..6], &[1, NONE, NONE, 2, NONE, NONE]);
        assert_eq!(&t.node_visits[..3], &[1, 3, 5]);
        assert_eq!(t.edge_visits[0], 3);
        assert_eq!(t.parent[3], NONE);
        assert_eq!(t.child[6..16], [NONE; 10]);
        // the other trees are untouched
        assert_eq!(f.next_free(), &[1, 3, 1]);
        assert_eq!(f.state()[16], 20.0);
    }

    #[test]
    fn full_tree_refuses_allocation() {
        let mut f = Forest::new(Shape {
            trees: 1,
            capacity: 2,
            actions: 2,
            state_size: 1,
        });
        let mut all = f.trees_mut();
        let mut t = all.tree(0);
        assert_eq!(t.alloc_child(0, 0), Some(1));
        assert_eq!(t.alloc_child(0, 1), None);
        assert_eq!(t.child[1], NONE);
    }
}
