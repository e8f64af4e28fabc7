// common.wgsl: the helpers every grove pass shares. Prepended to every phase shader (after it come
// the environment and the phase itself).
//
// Shapes (B trees, N nodes per tree, A actions, S state values, O observation values). The forest's
// arrays ([B, N], [B, N, A], [B, N, S]) are laid out in blocks of TREE_BLOCK trees with the tree
// innermost (layout.rs `ForestLayout`), and are indexed only through node_at, edge_at and state_at
// below; TREE_BLOCK = 1 is `grove::forest::Forest`'s layout on the CPU. The per-tree arrays
// (leaf_state [B, S], leaf_obs [B, O], eval_prior [B, A], ...) are row-major, [t * S + k]. Node
// indices stored in `parent` and `child` are local to their tree (0..N).

// `Params` (as `P`), `Tree` (as `trees[t]`), every binding, `State`, `WORKGROUP`, `S_MAX` and
// the named codes (FORMULA_*, Q_INIT_*, Q_NORM_*, ACT_*, BASELINE_*, KIND_*) come before this
// file, generated from src/backend/gpu/layout.rs.

const NONE: i32 = -1;
// `forest::ILLEGAL`: the child of an edge whose action is illegal at its node.
const ILLEGAL: i32 = -3;

// The result of one environment step (see shaders/envs/*.wgsl).
struct Step {
    next: State,
    reward: f32,
    done: bool,
}

// The tree index of a one-thread-per-tree dispatch (x: WORKGROUP per workgroup, y: rows of groups).
fn tree_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WORKGROUP;
}

// The workgroup's index in a dispatch folded into two dimensions (`pipelines::dispatch`), for
// kernels whose unit is a workgroup (a tree, a tile).
fn workgroup_index(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

// The global index of node i of tree t in the [B, N] arrays: ((t / TREE_BLOCK) * N + i) *
// TREE_BLOCK + t % TREE_BLOCK, so the threads of neighbouring trees at the same node touch
// neighbouring words (t * N + i where TREE_BLOCK = 1).
fn node_at(t: u32, i: u32) -> u32 {
    return ((t / TREE_BLOCK) * P.n + i) * TREE_BLOCK + t % TREE_BLOCK;
}

// Edge a of global node g (from node_at) in the [B, N, A] arrays:
// (((t / TREE_BLOCK) * N + i) * A + a) * TREE_BLOCK + t % TREE_BLOCK (g * A + a where TREE_BLOCK = 1).
fn edge_at(g: u32, a: u32) -> u32 {
    let lane = g % TREE_BLOCK;
    return (g - lane) * P.a + a * TREE_BLOCK + lane;
}

// Value k of global node g's state in the [B, N, S] array, as edge_at with S for A.
fn state_at(g: u32, k: u32) -> u32 {
    let lane = g % TREE_BLOCK;
    return (g - lane) * P.s + k * TREE_BLOCK + lane;
}

// ln n and sqrt n as the host's f32 `ln` and `sqrt` give them (identical scores on both backends),
// from the table where n < T.
fn ln_u(n: u32) -> f32 {
    if n < P.table_len {
        return tables[n];
    }
    return log(f32(n));
}

fn sqrt_u(n: u32) -> f32 {
    if n < P.table_len {
        return tables[P.table_len + n];
    }
    return sqrt(f32(n));
}

// The node's mean value estimate (V(s) + sum_a W(s, a)) / (1 + sum_a n(s, a)), summed in action
// order as `search::policy::mean_value`. `g` is the global node index node_at(t, node).
fn mean_value(g: u32) -> f32 {
    var w = raw_value[g];
    var n = 1u;
    for (var k = 0u; k < P.a; k++) {
        w += edge_value_sum[edge_at(g, k)];
        n += edge_visits[edge_at(g, k)];
    }
    return w / f32(n);
}

// (shift, inv_scale) of the Q normalization of tree t now: min-max from this search's extremes,
// otherwise the host's values (identity, or the moments' mu and 1 / sigma).
fn normalization(t: u32) -> vec2<f32> {
    if P.q_norm == Q_NORM_MIN_MAX {
        let lo = trees[t].q_min;
        let hi = trees[t].q_max;
        if hi > lo {
            return vec2<f32>(lo, 1.0 / (hi - lo));
        }
        return vec2<f32>(0.0, 1.0);
    }
    return vec2<f32>(trees[t].shift, trees[t].inv_scale);
}

// The discount d of a transition (`search::expand::transition_discount`): 0 where the episode
// ended, else gamma, negated in a two-player zero-sum game.
fn transition_discount(done: bool) -> f32 {
    if done {
        return 0.0;
    }
    if P.zero_sum != 0u {
        return -P.gamma;
    }
    return P.gamma;
}

// The stored state of global node g.
fn node_state(g: u32) -> State {
    var s: State;
    for (var k = 0u; k < P.s; k++) {
        s[k] = state[state_at(g, k)];
    }
    return s;
}

// The edges of global node g that are not ILLEGAL, as bits.
fn child_bits(g: u32) -> u32 {
    var bits = 0u;
    for (var k = 0u; k < P.a; k++) {
        if child[edge_at(g, k)] != ILLEGAL {
            bits |= 1u << k;
        }
    }
    return bits;
}

// `search::expand::apply_mask` at global node g with legal actions `bits` (the environment's
// `legal_bits(s)`, from `envs::env_glue`, or `child_bits(g)`): an illegal edge gets
// ILLEGAL and prior 0, the legal priors are renormalized (uniform where they had no mass), and a
// node with no legal action is terminal. Operation order as in Rust.
fn apply_mask(g: u32, bits: u32) {
    var mass = 0.0f;
    var legal = 0u;
    for (var k = 0u; k < P.a; k++) {
        let e = edge_at(g, k);
        if (bits >> k & 1u) != 0u {
            mass += prior[e];
            legal += 1u;
        } else {
            prior[e] = 0.0;
            child[e] = ILLEGAL;
        }
    }
    if legal == 0u {
        terminal[g] = 1u;
        return;
    }
    if legal == P.a && mass > 0.0 {
        return;
    }
    for (var k = 0u; k < P.a; k++) {
        let e = edge_at(g, k);
        if (bits >> k & 1u) != 0u {
            if mass > 0.0 {
                prior[e] = prior[e] / mass;
            } else {
                prior[e] = 1.0 / f32(legal);
            }
        }
    }
}

// Edge e may be selected: not ILLEGAL (checked only in a masked search).
fn edge_legal(e: u32) -> bool {
    return P.masked == 0u || child[e] != ILLEGAL;
}

// The node's exploration constant (`search::policy::NodeTerms::new`): c, or MuZero's
// c + ln((n(s) + c_base + 1) / c_base) where P.c_base > 0.
fn node_c(c: f32, n_s: u32) -> f32 {
    if P.c_base > 0.0 {
        return c + log((f32(n_s) + P.c_base + 1.0) / P.c_base);
    }
    return c;
}

// The smallest and largest Q = W / n over global node g's visited edges, from (lo, hi)
// (`search::policy::visited_q_range`), as vec2(lo, hi).
fn visited_q_range(g: u32, lo0: f32, hi0: f32) -> vec2<f32> {
    var lo = lo0;
    var hi = hi0;
    for (var k = 0u; k < P.a; k++) {
        let n = edge_visits[edge_at(g, k)];
        if n > 0u {
            let q = edge_value_sum[edge_at(g, k)] / f32(n);
            lo = min(lo, q);
            hi = max(hi, q);
        }
    }
    return vec2<f32>(lo, hi);
}

// (shift, inv_scale, Q of unvisited edges) at global node g of tree t
// (`search::policy::TreePolicy::node_norm`): with Q_NORM_PARENT_SIBLINGS the node's own lo and
// 1 / max(hi - lo, 1e-8) over its mean value and its visited edges' Q, unvisited edges at lo;
// otherwise the tree's normalization and the Q init.
fn node_norm(t: u32, g: u32) -> vec3<f32> {
    if P.q_norm == Q_NORM_PARENT_SIBLINGS {
        let v = mean_value(g);
        let r = visited_q_range(g, v, v);
        return vec3<f32>(r.x, 1.0 / max(r.y - r.x, 1e-8), r.x);
    }
    let norm = normalization(t);
    var q_init = 0.0;
    if P.q_init == Q_INIT_PARENT {
        q_init = mean_value(g);
    }
    return vec3<f32>(norm.x, norm.y, q_init);
}

// An unvisited edge's exploration bonus is infinite under UCT and (3-3).
fn infinite_bonus(n_sa: u32) -> bool {
    return n_sa == 0u && (P.formula == FORMULA_UCT || P.bias == 0u);
}

// The finite exploration term: UCT (2-12) c sqrt(ln n(s) / n(s,a)); (2-15)
// c pi(a|s) sqrt(n(s)) / (n(s,a) + 1); (3-3) c pi(a|s) sqrt(n(s)) / n(s,a). Operation order as in
// `search::policy::TreePolicy::edge_terms`.
fn explore_term(c: f32, ln_ns: f32, sqrt_ns: f32, n_sa: u32, p: f32) -> f32 {
    if P.formula == FORMULA_UCT {
        return c * sqrt(ln_ns / f32(n_sa));
    }
    if P.bias == 1u {
        return c * p * sqrt_ns / (f32(n_sa) + 1.0);
    }
    return c * p * sqrt_ns / f32(n_sa);
}
