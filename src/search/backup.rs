//! Phase 4 (backup): the leaf's value travels to the root, discounted and rewarded along each edge.
//!
//! `G = value`; for each edge (p, a) on the way up, into node s: `G = r(p, a) + d(s) * G`,
//! `n(p, a) += 1`, `W(p, a) += G`, `n(p) += 1`, where d(s) is the transition's discount (`forest`
//! `discount`: gamma, 0 at a terminal, -gamma in a two-player game, so that every W(p, a) is from
//! the view of the player to move at p). The final G is the root return R_i of this simulation
//! (3-4, 4-1), from the view of the player to move at the root.
//!
//! Chance nodes under [`ChanceBackup::Expectimax`] (docs/design.md, "Chance nodes"): at a chance
//! node c the walk's G becomes `V(c) = sum_o p(o) Q(c, o) / sum_o p(o)` over c's visited outcomes,
//! and the decision edge (s, a) into c is set to `Q(s, a) = r(s, a) + d(c) V(c)` (W(s, a) =
//! n(s, a) Q(s, a)) rather than averaged, so every chance node's value is the probability-weighted
//! mean of its children's. Under [`ChanceBackup::Mean`] chance nodes average as any node does.

use super::config::ChanceBackup;
use super::policy::{Leaf, LeafKind, is_chance};
use super::stats::TreeStat;
use crate::forest::{NONE, Trees};

/// Backs up one simulation. `value` is the evaluator's V of the new state for `Expand` leaves (0
/// where that state is terminal), ignored otherwise: terminal leaves are worth 0 and depth-limit
/// leaves their stored V(s). `child` is the node `expand` created, if any, and `discount` the
/// expanded transition's d (also where the tree was full and no child was stored). `uniform`:
/// every transition of the search is gamma or ends the episode (one player, an environment), so
/// the walk multiplies by gamma without reading `discount` (the same bits: a terminal is only
/// ever the leaf, whose return is 0). `chance`: the problem has chance nodes (every odd depth),
/// backed up so. Returns R_i.
#[allow(clippy::too_many_arguments)]
pub fn backup(
    tree: &mut Trees,
    stat: &mut TreeStat,
    leaf: &Leaf,
    child: Option<usize>,
    value: f32,
    discount: f32,
    uniform: Option<f32>,
    track_min_max: bool,
    chance: Option<ChanceBackup>,
) -> f32 {
    let a = tree.actions;
    let node = leaf.node as usize;
    let expectimax = chance == Some(ChanceBackup::Expectimax);
    let leaf_return = match leaf.kind {
        LeafKind::Expand => {
            if let Some(c) = child {
                tree.node_visits[c] = 1;
            }
            let e = node * a + leaf.action as usize;
            let g = tree.reward[e] + discount * value;
            // A decision edge into a new chance node: Q(s, a) = r + d V(c) with V(c) its value.
            if expectimax && !is_chance(true, leaf.depth) {
                set_edge(tree, stat, e, g, track_min_max);
            } else {
                update_edge(tree, stat, e, g, track_min_max);
            }
            g
        }
        LeafKind::Terminal => 0.0,
        LeafKind::DepthLimit => tree.raw_value[node],
    };
    let root_return = match (uniform, chance) {
        (_, Some(_)) => walk_up_chance(
            tree,
            stat,
            node,
            leaf.depth,
            leaf_return,
            track_min_max,
            expectimax,
        ),
        (Some(gamma), None) => walk_up(tree, stat, node, leaf_return, track_min_max, |_, _| gamma),
        (None, None) => walk_up(tree, stat, node, leaf_return, track_min_max, |t, n| {
            t.discount[n]
        }),
    };
    stat.record_return(root_return);
    root_return
}

/// Counts a visit at `node` (whose return is `g`) and every ancestor; returns the root's return.
#[inline(always)]
fn walk_up(
    tree: &mut Trees,
    stat: &mut TreeStat,
    mut node: usize,
    mut g: f32,
    track: bool,
    discount: impl Fn(&Trees, usize) -> f32,
) -> f32 {
    let a = tree.actions;
    tree.node_visits[node] += 1;
    while tree.parent[node] != NONE {
        let p = tree.parent[node] as usize;
        let e = p * a + tree.action_from_parent[node] as usize;
        g = tree.reward[e] + discount(tree, node) * g;
        update_edge(tree, stat, e, g, track);
        tree.node_visits[p] += 1;
        node = p;
    }
    g
}

/// [`walk_up`] in a tree with chance nodes (every odd depth; `node` at `depth`): under
/// `expectimax` a chance node's return is [`chance_value`] and the decision edge into it is set
/// to `r + d V(c)`.
fn walk_up_chance(
    tree: &mut Trees,
    stat: &mut TreeStat,
    mut node: usize,
    mut depth: u32,
    mut g: f32,
    track: bool,
    expectimax: bool,
) -> f32 {
    let a = tree.actions;
    loop {
        let chance = expectimax && is_chance(true, depth);
        if chance {
            g = chance_value(tree, node, g);
        }
        tree.node_visits[node] += 1;
        if tree.parent[node] == NONE {
            return g;
        }
        let p = tree.parent[node] as usize;
        let e = p * a + tree.action_from_parent[node] as usize;
        g = tree.reward[e] + tree.discount[node] * g;
        if chance {
            set_edge(tree, stat, e, g, track);
        } else {
            update_edge(tree, stat, e, g, track);
        }
        node = p;
        depth = depth.saturating_sub(1);
    }
}

/// V(c) of chance node `c`: `sum_o p(o) Q(c, o) / sum_o p(o)` over its visited outcomes; `g`
/// (the walk's return) where none is visited yet (a leaf chance node, valued by its V).
#[inline]
fn chance_value(tree: &Trees, c: usize, g: f32) -> f32 {
    let a = tree.actions;
    let (mut mass, mut sum) = (0.0f32, 0.0f32);
    for e in c * a..(c + 1) * a {
        let n = tree.edge_visits[e];
        if n > 0 {
            let p = tree.prior[e];
            mass += p;
            sum += p * tree.edge_value_sum[e] / n as f32;
        }
    }
    if mass > 0.0 { sum / mass } else { g }
}

#[inline]
fn update_edge(tree: &mut Trees, stat: &mut TreeStat, e: usize, g: f32, track: bool) {
    tree.edge_visits[e] += 1;
    tree.edge_value_sum[e] += g;
    if track {
        track_q(tree, stat, e);
    }
}

/// One more visit of decision edge `e` into a chance node under expectimax: W = n g, so Q = g.
#[inline]
fn set_edge(tree: &mut Trees, stat: &mut TreeStat, e: usize, g: f32, track: bool) {
    tree.edge_visits[e] += 1;
    tree.edge_value_sum[e] = g * tree.edge_visits[e] as f32;
    if track {
        track_q(tree, stat, e);
    }
}

#[inline]
fn track_q(tree: &Trees, stat: &mut TreeStat, e: usize) {
    let q = tree.edge_value_sum[e] / tree.edge_visits[e] as f32;
    stat.q_min = stat.q_min.min(q);
    stat.q_max = stat.q_max.max(q);
}
