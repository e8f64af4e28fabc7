//! The tree policy: the score of every edge and the walk from the root to a leaf (phase 1, select).
//!
//! score(s, a) = norm(Q(s, a)) + explore(s, a), with
//! - `Q(s, a) = W(s, a) / n(s, a)`, or the initial value where `n(s, a) = 0` (zero or the parent's
//!   mean value, 3-2-1);
//! - `norm(Q) = (Q - shift) * inv_scale`: the identity, (Q - mu) / sigma (3-8), or min-max;
//! - explore: UCT (2-12) `c sqrt(ln n(s) / n(s, a))`; UCT-alpha0 (2-15)
//!   `c pi(a|s) sqrt(n(s)) / (n(s, a) + 1)`; without the bias (3-3) `c pi(a|s) sqrt(n(s)) / n(s, a)`.
//!   UCT and (3-3) give unvisited edges an infinite bonus: they are taken first, the highest prior
//!   first.
//!
//! n(s) is the node's visit count, its creation included: `1 + sum_a n(s, a)` at any node that is
//! selected from (as in mctx), so the first choice at a fresh node already sees its priors.
//!
//! With `c_base` (MuZero, mctx's `pb_c_base`) c varies by node: `c(s) = c + ln((n(s) + c_base + 1)
//! / c_base)`. With [`QNorm::ParentAndSiblings`] the shift and scale are the node's own: lo, hi =
//! min, max of the node's mean value and its visited edges' Q; unvisited edges take Q = lo (so
//! norm(Q) = 0), mctx's `qtransform_by_parent_and_siblings`.
//!
//! Legal actions: where the forest holds masks, an edge whose child is [`ILLEGAL`] is never
//! chosen, by any formula (mctx masks only the root; grove masks every node that has a mask).
//!
//! `Formula::Gumbel` replaces the score: Sequential Halving at the root and eq. 14 below it
//! (`search::gumbel`).
//!
//! Chance nodes (a stochastic problem, [`TreePolicy::chance`]): decision and chance nodes
//! alternate, so a node at odd depth is a chance node, whose edges are outcomes with their
//! probabilities p(o) in `prior`. The walk picks an outcome there by [`ChanceSelect`]: Stochastic
//! MuZero's `argmax_o p(o) / (n(c, o) + 1)` or a draw from p.

use super::config::{
    ChanceSelect, Formula, GumbelParams, QInit, QNorm, SearchConfig, Simulations, TieBreak,
};
use super::gumbel::{self, Edge, RootPlan};
use super::stats::TreeStat;
use crate::forest::{ILLEGAL, NONE, Trees};
use crate::rng;

/// What a simulation's walk ended at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum LeafKind {
    /// An unexpanded edge `(node, action)`: step the environment and evaluate the new state.
    Expand = 0,
    /// A terminal node: its value is 0.
    Terminal = 1,
    /// A node at `max_depth`: valued by its stored V(s).
    DepthLimit = 2,
}

/// The end of one simulation's walk, consumed by expand and backup.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Leaf {
    /// The node the walk ended at (index within its tree).
    pub node: u32,
    /// The edge to expand (meaningful for `LeafKind::Expand`).
    pub action: u32,
    /// Why the walk ended there.
    pub kind: LeafKind,
    /// Edges between the root and `node`.
    pub depth: u32,
}

/// The policy's parameters for one tree at one moment of its search.
#[derive(Clone, Copy, Debug)]
pub struct TreePolicy {
    /// The exploration formula.
    pub formula: Formula,
    /// The `+ 1` of (2-15); `false` is (3-3).
    pub exploration_bias: bool,
    /// The Q of unvisited edges (3-2-1).
    pub q_init: QInit,
    /// Exploration constant c of this search.
    pub c: f32,
    /// Q normalization `(Q - shift) * inv_scale`: the shift.
    pub shift: f32,
    /// Q normalization: the factor after the shift.
    pub inv_scale: f32,
    /// Depth (edges below the root) at which a walk stops and the node is valued by its V(s).
    pub max_depth: u32,
    /// How tied scores are broken.
    pub tie_break: TieBreak,
    /// Random stream for ties: the seed.
    pub seed: u64,
    /// Random stream for ties: the tree's key.
    pub key: u64,
    /// The Gumbel policy's constants (`Formula::Gumbel`).
    pub gumbel: GumbelParams,
    /// Gumbel: this simulation's index within the Sequential Halving phase.
    pub phase_sim: u32,
    /// Gumbel: the phase's simulations (n_MCTS, or n_base and then n_adt when adaptive).
    pub phase_len: u32,
    /// MuZero's visit-dependent c: `c(s) = c + ln((n(s) + c_base + 1) / c_base)`; 0 for none.
    pub c_base: f32,
    /// Q is normalized per node by its parent value and siblings ([`QNorm::ParentAndSiblings`]).
    pub per_node_norm: bool,
    /// The forest may hold [`ILLEGAL`] edges: check every edge's child before scoring it.
    pub masked: bool,
    /// The problem has chance nodes (every node at odd depth) and this picks their outcomes;
    /// `None`: a deterministic problem.
    pub chance: Option<ChanceSelect>,
}

impl TreePolicy {
    /// The policy of `stat`'s tree now: c of this search and the current normalization.
    pub fn new(cfg: &SearchConfig, stat: &TreeStat) -> Self {
        let phase_begin = phase_begin(cfg, stat);
        let (shift, inv_scale) = match cfg.q_norm {
            QNorm::None | QNorm::ParentAndSiblings => (0.0, 1.0),
            QNorm::Moments => (stat.norm_mu, 1.0 / stat.norm_sigma),
            QNorm::MinMax => {
                if stat.q_max > stat.q_min {
                    (stat.q_min, 1.0 / (stat.q_max - stat.q_min))
                } else {
                    (0.0, 1.0)
                }
            }
        };
        TreePolicy {
            formula: cfg.formula,
            exploration_bias: cfg.exploration_bias,
            q_init: cfg.q_init,
            c: stat.c,
            shift,
            inv_scale,
            max_depth: cfg.max_depth,
            tie_break: cfg.tie_break,
            seed: cfg.seed,
            key: stat.key,
            gumbel: cfg.gumbel,
            phase_sim: stat.sims_done - phase_begin,
            phase_len: stat.sims_wanted.saturating_sub(phase_begin),
            c_base: cfg.c_base.unwrap_or(0.0),
            per_node_norm: cfg.q_norm == QNorm::ParentAndSiblings,
            masked: false,
            chance: None,
        }
    }

    /// This policy over a forest with chance nodes (`stochastic`, with `cfg.chance.select`), or not.
    pub fn with_chance(self, stochastic: bool, cfg: &SearchConfig) -> Self {
        TreePolicy {
            chance: stochastic.then_some(cfg.chance.select),
            ..self
        }
    }

    /// The outcome a walk takes at chance `node`, whose `prior` row holds p(o) (0 and
    /// [`ILLEGAL`] where an outcome cannot happen): [`ChanceSelect::Lagging`]'s `argmax_o p(o) /
    /// (n(c, o) + 1)` (the lowest index on ties, as mctx's argmax), or a draw from p at `counter`
    /// of the tree's stream.
    pub fn choose_outcome(&self, tree: &Trees, node: usize, counter: u64) -> usize {
        let base = node * tree.actions;
        let row = base..base + tree.actions;
        if self.chance == Some(ChanceSelect::Sample) {
            let u = rng::uniform(self.seed ^ CHANCE_STREAM, self.key, counter);
            return draw_index(&tree.prior[row], u) as usize;
        }
        let (mut best, mut best_score) = (0usize, f32::NEG_INFINITY);
        for (o, e) in row.enumerate() {
            let p = tree.prior[e];
            if p > 0.0 {
                let score = p / (tree.edge_visits[e] as f32 + 1.0);
                if score > best_score {
                    best = o;
                    best_score = score;
                }
            }
        }
        best
    }

    /// This policy over a forest that holds legal-action masks (`masked`), or not.
    pub fn with_masks(self, masked: bool) -> Self {
        TreePolicy { masked, ..self }
    }

    /// The policy as it scores the edges of `node`: with [`QNorm::ParentAndSiblings`], the node's
    /// own shift and scale (lo and `1 / max(hi - lo, 1e-8)`), and then an unvisited edge's Q is
    /// lo; otherwise `self`. Returns the policy and the Q of unvisited edges.
    #[inline]
    pub fn at_node(&self, tree: &Trees, node: usize) -> (Self, f32) {
        let (shift, inv_scale, q_init) = self.node_norm(tree, node);
        let policy = TreePolicy {
            shift,
            inv_scale,
            ..*self
        };
        (policy, q_init)
    }

    /// `(shift, inv_scale, Q of unvisited edges)` at `node` (see [`TreePolicy::at_node`]).
    #[inline(always)]
    fn node_norm(&self, tree: &Trees, node: usize) -> (f32, f32, f32) {
        if self.per_node_norm {
            self.node_norm_with::<true>(tree, node)
        } else {
            self.node_norm_with::<false>(tree, node)
        }
    }

    /// [`TreePolicy::node_norm`] with `per_node_norm` known at compile time (`PER_NODE`).
    #[inline(always)]
    fn node_norm_with<const PER_NODE: bool>(&self, tree: &Trees, node: usize) -> (f32, f32, f32) {
        if !PER_NODE {
            return (self.shift, self.inv_scale, self.initial_q(tree, node));
        }
        // mean_value and visited_q_range(v, v) in one pass over the node's edges (min and max
        // are exact, so starting the range from v afterwards gives the same lo and hi).
        let a = tree.actions;
        let (mut w, mut n) = (tree.raw_value[node], 1u32);
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        let row = node * a..(node + 1) * a;
        for (&n_sa, &w_sa) in tree.edge_visits[row.clone()]
            .iter()
            .zip(&tree.edge_value_sum[row])
        {
            w += w_sa;
            n += n_sa;
            if n_sa > 0 {
                let q = w_sa / n_sa as f32;
                lo = lo.min(q);
                hi = hi.max(q);
            }
        }
        let v = w / n as f32;
        let (lo, hi) = (v.min(lo), v.max(hi));
        (lo, 1.0 / (hi - lo).max(1e-8), lo)
    }

    /// The initial Q of `node`'s unvisited edges (raw, before normalization).
    #[inline]
    pub fn initial_q(&self, tree: &Trees, node: usize) -> f32 {
        match self.q_init {
            QInit::Zero => 0.0,
            QInit::ParentValue => mean_value(tree, node),
        }
    }

    /// `(Q, norm(Q), explore)` of one edge; explore is `+inf` for an unvisited edge under UCT or (3-3).
    #[inline]
    pub fn edge_terms(
        &self,
        n_s: u32,
        n_sa: u32,
        w_sa: f32,
        prior: f32,
        q_init: f32,
    ) -> (f32, f32, f32) {
        let terms = NodeTerms::new(n_s, self, self.shift, self.inv_scale);
        self.edge_terms_with(terms, n_sa, w_sa, prior, q_init)
    }

    /// [`TreePolicy::edge_terms`] with the node's `sqrt n(s)` and `ln n(s)` computed once.
    #[inline]
    fn edge_terms_with(
        &self,
        node: NodeTerms,
        n_sa: u32,
        w_sa: f32,
        prior: f32,
        q_init: f32,
    ) -> (f32, f32, f32) {
        let q = if n_sa > 0 { w_sa / n_sa as f32 } else { q_init };
        let qn = (q - node.shift) * node.inv_scale;
        let explore = match self.formula {
            Formula::Uct => {
                if n_sa == 0 {
                    f32::INFINITY
                } else {
                    node.c * (node.ln_ns / n_sa as f32).sqrt()
                }
            }
            // Gumbel's scores are not Q + bonus; `Results` reports its own terms.
            Formula::Gumbel => 0.0,
            Formula::AlphaZero => {
                if self.exploration_bias {
                    node.c * prior * node.sqrt_ns / (n_sa as f32 + 1.0)
                } else if n_sa == 0 {
                    f32::INFINITY
                } else {
                    node.c * prior * node.sqrt_ns / n_sa as f32
                }
            }
        };
        (q, qn, explore)
    }

    /// The action the policy takes at expanded, non-terminal `node`. `counter` picks the random
    /// stream position for ties; `plan` is the root's Gumbel state (unused by other formulas).
    pub fn choose(&self, tree: &Trees, node: usize, counter: u64, plan: RootPlan) -> usize {
        match (self.masked, self.per_node_norm) {
            (false, false) => self.choose_with::<false, false>(tree, node, counter, plan),
            (false, true) => self.choose_with::<false, true>(tree, node, counter, plan),
            (true, false) => self.choose_with::<true, false>(tree, node, counter, plan),
            (true, true) => self.choose_with::<true, true>(tree, node, counter, plan),
        }
    }

    /// [`TreePolicy::choose`] with `masked` (`MASKED`) and `per_node_norm` (`PER_NODE`) known at
    /// compile time: the walk dispatches once per simulation, so the thesis's unmasked search
    /// scores its edges without either check.
    #[inline(always)]
    fn choose_with<const MASKED: bool, const PER_NODE: bool>(
        &self,
        tree: &Trees,
        node: usize,
        counter: u64,
        plan: RootPlan,
    ) -> usize {
        if self.formula == Formula::Gumbel {
            let v_hat = tree.raw_value[node];
            return gumbel::with_edges(
                tree.actions,
                |k| gumbel_edge(tree, node, k, MASKED),
                |edges| {
                    if node == 0 {
                        gumbel::root_choice(
                            edges,
                            v_hat,
                            &self.gumbel,
                            plan,
                            self.phase_sim,
                            self.phase_len,
                        )
                    } else {
                        gumbel::interior_choice(edges, v_hat, &self.gumbel)
                    }
                },
            );
        }
        let a_count = tree.actions;
        let base = node * a_count;
        let (shift, inv_scale, q_init) = self.node_norm_with::<PER_NODE>(tree, node);
        let terms = NodeTerms::new(tree.node_visits[node], self, shift, inv_scale);
        // Rank by (tier, value): tier 2 = unvisited with an infinite bonus, ranked by prior, tier
        // 1 the rest; the first legal edge beats the start's tier 0 (with masks, illegal edges
        // are skipped, so the choice is always legal).
        let mut best = 0usize;
        let mut best_key = (0u8, f32::NEG_INFINITY);
        let mut ties = 0u32;
        for a in 0..a_count {
            let e = base + a;
            if MASKED && tree.child[e] == ILLEGAL {
                continue;
            }
            let (n_sa, prior) = (tree.edge_visits[e], tree.prior[e]);
            let (_, qn, u) =
                self.edge_terms_with(terms, n_sa, tree.edge_value_sum[e], prior, q_init);
            let key = if u == f32::INFINITY {
                (2u8, prior)
            } else {
                (1u8, qn + u)
            };
            if key.0 > best_key.0 || (key.0 == best_key.0 && key.1 > best_key.1) {
                best = a;
                best_key = key;
                ties = 1;
            } else if key == best_key {
                ties += 1;
                // Reservoir sampling: the k-th tied action replaces the choice with probability 1/k.
                if self.tie_break == TieBreak::Random
                    && rng::below(
                        self.seed,
                        self.key,
                        counter.wrapping_mul(64).wrapping_add(a as u64),
                        ties,
                    ) == 0
                {
                    best = a;
                }
            }
        }
        best
    }

    /// Phase 1 for one tree: walk from the root by the tree policy to an unexpanded edge, a terminal
    /// node, or the depth limit. `counter` is unique per simulation of this tree; `plan` is the
    /// root's Gumbel state ([`RootPlan::NONE`] for other formulas).
    pub fn select(&self, tree: &Trees, counter: u64, plan: RootPlan) -> Leaf {
        // One walk per kind of problem, each compiled without the checks it does not need.
        match (self.chance.is_some(), self.masked, self.per_node_norm) {
            (false, false, false) => self.walk::<false, false, false>(tree, counter, plan),
            (false, false, true) => self.walk::<false, false, true>(tree, counter, plan),
            (false, true, false) => self.walk::<false, true, false>(tree, counter, plan),
            (false, true, true) => self.walk::<false, true, true>(tree, counter, plan),
            (true, false, false) => self.walk::<true, false, false>(tree, counter, plan),
            (true, false, true) => self.walk::<true, false, true>(tree, counter, plan),
            (true, true, false) => self.walk::<true, true, false>(tree, counter, plan),
            (true, true, true) => self.walk::<true, true, true>(tree, counter, plan),
        }
    }

    /// [`TreePolicy::select`]'s walk; `CHANCE`: odd depths are chance nodes; `MASKED` and
    /// `PER_NODE`: `masked` and `per_node_norm`.
    #[inline(always)]
    fn walk<const CHANCE: bool, const MASKED: bool, const PER_NODE: bool>(
        &self,
        tree: &Trees,
        counter: u64,
        plan: RootPlan,
    ) -> Leaf {
        let mut node = 0usize;
        let mut depth = 0u32;
        loop {
            if tree.terminal[node] != 0 {
                return Leaf {
                    node: node as u32,
                    action: 0,
                    kind: LeafKind::Terminal,
                    depth,
                };
            }
            if depth >= self.max_depth {
                return Leaf {
                    node: node as u32,
                    action: 0,
                    kind: LeafKind::DepthLimit,
                    depth,
                };
            }
            let at = counter.wrapping_mul(1024).wrapping_add(depth as u64);
            let a = if is_chance(CHANCE, depth) {
                self.choose_outcome(tree, node, at)
            } else {
                self.choose_with::<MASKED, PER_NODE>(tree, node, at, plan)
            };
            let child = tree.child[node * tree.actions + a];
            if child == NONE {
                return Leaf {
                    node: node as u32,
                    action: a as u32,
                    kind: LeafKind::Expand,
                    depth,
                };
            }
            node = child as usize;
            depth += 1;
        }
    }
}

/// The index that `u`, uniform in [0, sum of `weights`), draws from `weights` (`[C]`, >= 0; an
/// outcome distribution, a policy target): the first whose cumulative weight exceeds u (the last
/// with weight where rounding leaves u above them all; 0 where no weight is positive).
pub fn draw_index(weights: &[f32], u: f32) -> u32 {
    let mut cum = 0.0f32;
    let mut last = 0;
    for (o, &p) in weights.iter().enumerate() {
        if p > 0.0 {
            cum += p;
            last = o;
            if u < cum {
                return o as u32;
            }
        }
    }
    last as u32
}

/// Salt of the chance draws' random stream (apart from the tie-breaks' draws).
const CHANCE_STREAM: u64 = 0x4348_414e_4345;

/// Whether the node at `depth` of a tree is a chance node: decision and chance nodes alternate
/// from a decision root, in a problem with chance nodes (`stochastic`).
#[inline]
pub fn is_chance(stochastic: bool, depth: u32) -> bool {
    stochastic && depth % 2 == 1
}

/// The first simulation of the current Sequential Halving phase: n_base once adaptive n_MCTS (4-1)
/// has decided n_adt, else 0.
pub fn phase_begin(cfg: &SearchConfig, stat: &TreeStat) -> u32 {
    match cfg.simulations {
        Simulations::Adaptive { n_base, .. } if stat.base_done => n_base.min(stat.sims_done),
        _ => 0,
    }
}

/// Edge `k` of `node` as the Gumbel formulas read it (`masked`: the forest may hold
/// [`ILLEGAL`] edges).
#[inline]
pub fn gumbel_edge(tree: &Trees, node: usize, k: usize, masked: bool) -> Edge {
    let e = node * tree.actions + k;
    let visits = tree.edge_visits[e];
    Edge {
        visits,
        q: if visits > 0 {
            tree.edge_value_sum[e] / visits as f32
        } else {
            0.0
        },
        prior: tree.prior[e],
        legal: !masked || tree.child[e] != ILLEGAL,
    }
}

/// Per-node parts of an edge's score: `sqrt n(s)` (2-15, 3-3), `ln n(s)` (2-12), the node's c
/// (MuZero's `c + ln((n(s) + c_base + 1) / c_base)` where `c_base` is set) and the Q
/// normalization's shift and scale there.
#[derive(Clone, Copy, Debug)]
struct NodeTerms {
    sqrt_ns: f32,
    ln_ns: f32,
    c: f32,
    shift: f32,
    inv_scale: f32,
}

impl NodeTerms {
    /// `ln` is a libm call, so only UCT and MuZero's c pay for it.
    #[inline]
    fn new(n_s: u32, policy: &TreePolicy, shift: f32, inv_scale: f32) -> Self {
        let n = n_s as f32;
        let c = if policy.c_base > 0.0 {
            policy.c + ((n + policy.c_base + 1.0) / policy.c_base).ln()
        } else {
            policy.c
        };
        NodeTerms {
            sqrt_ns: n.sqrt(),
            ln_ns: if policy.formula == Formula::Uct {
                n.ln()
            } else {
                0.0
            },
            c,
            shift,
            inv_scale,
        }
    }
}

/// The smallest and largest Q(s, a) = W(s, a) / n(s, a) over `node`'s visited edges, starting
/// from `(lo, hi)`: the parent-and-siblings normalizer (from the node's mean value) and min-max's
/// start at the root (from an empty range).
#[inline]
pub fn visited_q_range(tree: &Trees, node: usize, lo: f32, hi: f32) -> (f32, f32) {
    let a = tree.actions;
    let (mut lo, mut hi) = (lo, hi);
    for e in node * a..(node + 1) * a {
        let n = tree.edge_visits[e];
        if n > 0 {
            let q = tree.edge_value_sum[e] / n as f32;
            lo = lo.min(q);
            hi = hi.max(q);
        }
    }
    (lo, hi)
}

/// The node's mean value estimate: `(V(s) + sum_a W(s, a)) / (1 + sum_a n(s, a))`, its own
/// evaluation counted as one return.
#[inline]
pub fn mean_value(tree: &Trees, node: usize) -> f32 {
    let a = tree.actions;
    let (mut w, mut n) = (tree.raw_value[node], 1u32);
    for e in node * a..(node + 1) * a {
        w += tree.edge_value_sum[e];
        n += tree.edge_visits[e];
    }
    w / n as f32
}
