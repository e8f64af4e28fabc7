//! The forest: B trees of capacity N nodes and A actions, stored as flat struct-of-arrays.
//!
//! Node arrays are indexed `[tree * N + node]`, edge arrays `[(tree * N + node) * A + action]`,
//! states `[(tree * N + node) * S + k]`: the same layout on the CPU and in GPU storage buffers. The
//! root of every tree is node 0 (tree reuse compacts the kept subtree to the front), and nodes are
//! allocated in creation order, so a parent's index is always below its children's.
//!
//! Storage knows no policy: it allocates, links, resets and compacts; `search` decides what to store.
//!
//! The arrays are declared once, in `forest_arrays!` below; [`Forest`] and [`Trees`] are built
//! from that list, and so are the GPU executor's buffers (`backend/gpu/layout.rs`).

use crate::error::{Error, Result, check_len};

/// No child behind this edge yet (`child`), or no parent (`parent` of a root).
pub const NONE: i32 = -1;

/// `child` of an edge whose action is illegal at its node (a legal-action mask said so): no tree
/// policy selects it, and it is never expanded. Only a node's evaluation writes it.
pub const ILLEGAL: i32 = -3;

/// `remap` of a subtree node that [`Trees::reroot`] drops because the kept part is full.
const DROPPED: i32 = -2;

/// The most nodes any tree of `next_free` (`[B]`, a forest's or a device's copy) uses.
pub fn nodes_in_use(next_free: &[u32]) -> usize {
    next_free.iter().copied().max().unwrap_or(1) as usize
}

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

/// The forest's arrays, declared once: `name: element [shape] = initial value`, each with its doc.
/// Shapes start with B; the rest (N, A, S) is one tree's part. `forest_arrays!(m { more })` calls
/// `m! { <these arrays>, more }`: [`Forest`] and [`Trees`] are built from it here, and the GPU
/// executor's buffers from it and its own arrays (`backend/gpu/layout.rs`), so a new search array
/// is one line here.
macro_rules! forest_arrays {
    ($callback:ident { $($more:tt)* }) => {
        $callback! {
            /// `[B, N, S]` environment state of each node.
            state: f32 [B, N, S] = 0.0,
            /// `[B, N]` parent node index, [`NONE`](crate::forest::NONE) at the root.
            parent: i32 [B, N] = $crate::forest::NONE,
            /// `[B, N]` the action on the edge from the parent.
            action_from_parent: u32 [B, N] = 0,
            /// `[B, N]` n(s): simulations that passed through the node, its creation included.
            node_visits: u32 [B, N] = 0,
            /// `[B, N]` V(s) from the evaluator when the node was created (0 at terminals).
            raw_value: f32 [B, N] = 0.0,
            /// `[B, N]` 1 where the environment terminated on entering the node (a transition
            /// with discount 0), or where no action is legal.
            terminal: u32 [B, N] = 0,
            /// `[B, N]` d: the discount of the transition into the node, applied in backup as
            /// `G = r(p, a) + d * G` (docs/design.md, "Backup"): gamma, 0 where the episode ended,
            /// `-gamma` in a two-player zero-sum game (values from the view of the player to
            /// move, mctx's convention). 1 at a root.
            discount: f32 [B, N] = 1.0,
            /// `[B, N, A]` child node index, [`NONE`](crate::forest::NONE) while the edge is
            /// unexpanded, [`ILLEGAL`](crate::forest::ILLEGAL) where the action is illegal.
            child: i32 [B, N, A] = $crate::forest::NONE,
            /// `[B, N, A]` pi(a|s), the evaluator's prior.
            prior: f32 [B, N, A] = 0.0,
            /// `[B, N, A]` r(s, a) from the environment step along the edge.
            reward: f32 [B, N, A] = 0.0,
            /// `[B, N, A]` n(s, a): visits of the edge.
            edge_visits: u32 [B, N, A] = 0,
            /// `[B, N, A]` W(s, a): the sum of the returns backed up through the edge.
            edge_value_sum: f32 [B, N, A] = 0.0,
            /// `[B]` the next free node index of each tree (= nodes in use).
            next_free: u32 [B] = 1,
            /// `[B, N]` scratch for compaction (old index -> new index).
            remap: i32 [B, N] = $crate::forest::NONE,
            $($more)*
        }
    };
}
pub(crate) use forest_arrays;

/// One axis of a tree's part of an array.
#[derive(Clone, Copy, Debug)]
enum Axis {
    N,
    A,
    S,
}

/// Elements of one tree's part of an array of per-tree shape `axes`.
#[inline(always)]
fn per_tree(n: usize, a: usize, s: usize, axes: &[Axis]) -> usize {
    axes.iter()
        .map(|x| match x {
            Axis::N => n,
            Axis::A => a,
            Axis::S => s,
        })
        .product()
}

/// [`Forest`] (owning), [`Trees`] (a borrowed range) and their array plumbing, from
/// [`forest_arrays`].
macro_rules! define_forest {
    ($( $(#[doc = $doc:literal])* $name:ident : $ty:ty [B $(, $axis:ident)*] = $init:expr ),+ $(,)?) => {
        /// A contiguous range of trees of a [`Forest`] (or the whole forest), borrowed mutably. The
        /// slices start at the range's first tree; their shapes are the forest's with `len` trees
        /// in place of B.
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
            $( $(#[doc = $doc])* pub $name: &'a mut [$ty], )+
        }

        /// The whole forest, owning its arrays. See the module docs for the layout.
        #[derive(Clone, Debug)]
        pub struct Forest {
            shape: Shape,
            $( $name: Vec<$ty>, )+
        }

        impl Forest {
            /// The names of the forest's arrays, in declaration order.
            pub const ARRAYS: &'static [&'static str] = &[$(stringify!($name)),+];

            /// An empty forest: every tree holds one root node with zero state, unevaluated (0
            /// visits).
            pub fn new(shape: Shape) -> Self {
                let (b, n, a, s) = (shape.trees, shape.capacity, shape.actions, shape.state_size);
                Forest {
                    shape,
                    $( $name: vec![$init; b * per_tree(n, a, s, &[$(Axis::$axis),*])], )+
                }
            }

            /// This forest's trees in a forest of `capacity` nodes per tree: every tree's nodes
            /// in use kept where they are, the others empty (how a forest grows). Errors when
            /// `capacity` is below the nodes some tree uses.
            pub fn with_capacity(&self, capacity: usize) -> Result<Forest> {
                let used = nodes_in_use(&self.next_free);
                if capacity < used {
                    return Err(Error::config(format!(
                        "a forest of {capacity} nodes per tree cannot hold these trees: one uses {used} nodes"
                    )));
                }
                let (b, n, a, s) = (self.shape.trees, self.shape.capacity, self.shape.actions, self.shape.state_size);
                let mut out = Forest::new(Shape { capacity, ..self.shape });
                $( {
                    let axes = &[$(Axis::$axis),*];
                    let (old, new) = (per_tree(n, a, s, axes), per_tree(capacity, a, s, axes));
                    let keep = old.min(new);
                    for t in 0..b {
                        out.$name[t * new..t * new + keep]
                            .copy_from_slice(&self.$name[t * old..t * old + keep]);
                    }
                } )+
                Ok(out)
            }

            /// Bytes held by the forest's arrays.
            pub fn bytes(&self) -> usize {
                Self::bytes_for(self.shape)
            }

            /// Bytes a forest of `shape` holds, computed without allocating it (so a size can be
            /// refused before it is tried).
            pub fn bytes_for(shape: Shape) -> usize {
                let (b, n, a, s) = (shape.trees, shape.capacity, shape.actions, shape.state_size);
                0 $( + b
                    .saturating_mul(per_tree(n, a, s, &[$(Axis::$axis),*]))
                    .saturating_mul(std::mem::size_of::<$ty>()) )+
            }

            /// All trees, mutably.
            pub fn trees_mut(&mut self) -> Trees<'_> {
                Trees {
                    capacity: self.shape.capacity,
                    actions: self.shape.actions,
                    state_size: self.shape.state_size,
                    first: 0,
                    $( $name: &mut self.$name, )+
                }
            }

            $( $(#[doc = $doc])* pub fn $name(&self) -> &[$ty] { &self.$name } )+

            /// The bytes of array `name` (one of [`Forest::ARRAYS`]), e.g. to upload it or save it.
            pub fn array_bytes(&self, name: &str) -> Option<&[u8]> {
                match name {
                    $( stringify!($name) => Some(bytemuck::cast_slice(&self.$name)), )+
                    _ => None,
                }
            }

            /// The bytes of array `name` (one of [`Forest::ARRAYS`]), e.g. to fill it from a
            /// device buffer.
            pub fn array_bytes_mut(&mut self, name: &str) -> Option<&mut [u8]> {
                match name {
                    $( stringify!($name) => Some(bytemuck::cast_slice_mut(&mut self.$name)), )+
                    _ => None,
                }
            }
        }

        impl<'a> Trees<'a> {
            /// A shorter-lived borrow of the same range.
            pub fn reborrow(&mut self) -> Trees<'_> {
                Trees {
                    capacity: self.capacity,
                    actions: self.actions,
                    state_size: self.state_size,
                    first: self.first,
                    $( $name: self.$name, )+
                }
            }

            /// Splits into trees `[0, k)` and `[k, len)` (k <= len).
            pub fn split_at(self, k: usize) -> (Trees<'a>, Trees<'a>) {
                let (n, a, s) = (self.capacity, self.actions, self.state_size);
                $( let $name = self.$name.split_at_mut(k * per_tree(n, a, s, &[$(Axis::$axis),*])); )+
                let left = Trees {
                    capacity: n,
                    actions: a,
                    state_size: s,
                    first: self.first,
                    $( $name: $name.0, )+
                };
                let right = Trees {
                    capacity: n,
                    actions: a,
                    state_size: s,
                    first: self.first + k,
                    $( $name: $name.1, )+
                };
                (left, right)
            }

            /// Tree `t` of this range alone (a range of length 1). One bounds check per array:
            /// this sits on the hot path of every phase.
            #[inline(always)]
            pub fn tree(&mut self, t: usize) -> Trees<'_> {
                let (n, a, s) = (self.capacity, self.actions, self.state_size);
                Trees {
                    capacity: n,
                    actions: a,
                    state_size: s,
                    first: self.first + t,
                    $( $name: {
                        let len = per_tree(n, a, s, &[$(Axis::$axis),*]);
                        &mut self.$name[t * len..(t + 1) * len]
                    }, )+
                }
            }
        }
    };
}

forest_arrays!(define_forest {});

impl Forest {
    /// B, N, A and S of this forest.
    pub fn shape(&self) -> Shape {
        self.shape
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

    // ----- single-tree operations: `self` must be a range of one tree (see [`Trees::tree`]) -----

    /// Makes this tree one unevaluated root with `state` (S values).
    pub fn reset(&mut self, state: &[f32]) {
        let used = self.next_free[0] as usize;
        let a = self.actions;
        self.parent[..used].fill(NONE);
        self.node_visits[..used].fill(0);
        self.raw_value[..used].fill(0.0);
        self.terminal[..used].fill(0);
        self.discount[..used].fill(1.0);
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
    /// every statistic kept; the rest of the capacity is freed. At most `keep` nodes (at least the
    /// root) are kept: the first in creation order, so the kept part is itself a subtree, and an
    /// edge whose child is dropped keeps its statistics but no child (the next visit there expands
    /// it anew). Returns the number of subtree nodes dropped that way, or `None` (and changes
    /// nothing) when that edge has no child (unexpanded or illegal).
    ///
    /// Kept nodes keep their creation order, so each moves to an index at or below its old one and
    /// one forward pass can copy in place.
    pub fn reroot(&mut self, action: usize, keep: usize) -> Option<usize> {
        let a = self.actions;
        let s = self.state_size;
        let new_root = self.child[action];
        // NONE (never expanded) or ILLEGAL (an impossible outcome, an illegal action).
        if new_root < 0 {
            return None;
        }
        let used = self.next_free[0] as usize;
        let keep = keep.max(1);
        let remap = &mut self.remap[..used];
        remap.fill(NONE);
        // Number the subtree in creation order (parents precede children, so one forward pass
        // finds it); past `keep` nodes, mark the rest DROPPED.
        remap[new_root as usize] = 0;
        let (mut kept, mut dropped) = (1usize, 0usize);
        for node in new_root as usize + 1..used {
            let p = self.parent[node];
            if p >= 0 && remap[p as usize] != NONE {
                if kept < keep {
                    remap[node] = kept as i32;
                    kept += 1;
                } else {
                    remap[node] = DROPPED;
                    dropped += 1;
                }
            }
        }
        for old in new_root as usize..used {
            let new = remap[old];
            if new < 0 {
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
            self.discount[new] = if new == 0 { 1.0 } else { self.discount[old] };
            self.state.copy_within(old * s..(old + 1) * s, new * s);
            for k in 0..a {
                let (eo, en) = (old * a + k, new * a + k);
                let c = self.child[eo];
                // A dropped child (DROPPED) leaves the edge unexpanded; NONE and ILLEGAL stay.
                self.child[en] = if c < 0 {
                    c
                } else {
                    remap[c as usize].max(NONE)
                };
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
        self.discount[kept..used].fill(1.0);
        self.child[kept * a..used * a].fill(NONE);
        self.prior[kept * a..used * a].fill(0.0);
        self.reward[kept * a..used * a].fill(0.0);
        self.edge_visits[kept * a..used * a].fill(0);
        self.edge_value_sum[kept * a..used * a].fill(0.0);
        self.next_free[0] = kept as u32;
        Some(dropped)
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
        assert_eq!(t.reroot(0, 8), Some(0));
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
    fn reroot_past_keep_drops_the_newest_nodes_and_unlinks_their_edges() {
        let mut f = Forest::new(shape());
        f.reset_roots(&[0.0, 10.0, 20.0]).unwrap();
        let mut all = f.trees_mut();
        let mut t = all.tree(0);
        // root 0 -> (a0) 1, (a1) 2; 1 -> (a0) 3, (a1) 4; 3 -> (a1) 5
        for (parent, action) in [(0, 0), (0, 1), (1, 0), (1, 1), (3, 1)] {
            let n = t.alloc_child(parent, action).unwrap();
            t.state[n] = n as f32;
            t.edge_visits[parent * 2 + action] = 10 + n as u32;
        }
        // the subtree under a0 is {1, 3, 4, 5}; two fit: 1 and 3
        assert_eq!(t.reroot(0, 2), Some(2));
        assert_eq!(t.next_free[0], 2);
        assert_eq!(&t.state[..2], &[1.0, 3.0]);
        assert_eq!(&t.parent[..3], &[NONE, 0, NONE]);
        // node 1's edge a1 (to old 4) and node 3's edge a1 (to old 5) lost their children, not
        // their visits
        assert_eq!(&t.child[..4], &[1, NONE, NONE, NONE]);
        assert_eq!(&t.edge_visits[..4], &[13, 14, 0, 15]);
        assert_eq!(t.child[4..16], [NONE; 12]);
        // keep = 0 still keeps the root
        let mut t = all.tree(2);
        t.alloc_child(0, 1).unwrap();
        t.alloc_child(1, 0).unwrap();
        assert_eq!(t.reroot(1, 0), Some(1));
        assert_eq!(t.next_free[0], 1);
        assert_eq!(t.reroot(0, 8), None);
    }

    #[test]
    fn a_forest_grown_or_shrunk_keeps_every_node_in_use() {
        let mut f = Forest::new(shape());
        f.reset_roots(&[0.0, 10.0, 20.0]).unwrap();
        {
            let mut all = f.trees_mut();
            let mut t = all.tree(1);
            for (parent, action) in [(0, 0), (0, 1), (1, 1)] {
                let n = t.alloc_child(parent, action).unwrap();
                t.state[n] = 10.0 + n as f32;
                t.edge_visits[parent * 2 + action] = 5;
            }
        }
        let g = f.with_capacity(20).unwrap();
        assert_eq!(g.shape().capacity, 20);
        assert_eq!(g.next_free(), f.next_free());
        for t in 0..3 {
            let (old, new) = (t * 8, t * 20);
            assert_eq!(&g.state()[new..new + 8], &f.state()[old..old + 8]);
            assert_eq!(
                &g.child()[new * 2..new * 2 + 16],
                &f.child()[old * 2..old * 2 + 16]
            );
            assert_eq!(
                &g.edge_visits()[new * 2..new * 2 + 16],
                &f.edge_visits()[old * 2..old * 2 + 16]
            );
            assert!(
                g.child()[new * 2 + 16..(new + 20) * 2]
                    .iter()
                    .all(|&c| c == NONE)
            );
            assert!(g.parent()[new + 8..new + 20].iter().all(|&p| p == NONE));
        }
        // back to 4 nodes: tree 1 uses 4
        let h = g.with_capacity(4).unwrap();
        assert_eq!(&h.state()[4..8], &[10.0, 11.0, 12.0, 13.0]);
        assert!(
            g.with_capacity(3)
                .unwrap_err()
                .to_string()
                .contains("uses 4 nodes")
        );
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
