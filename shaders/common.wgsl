// common.wgsl: the bindings every grove pass shares, the per-search parameters and the per-tree
// record. Prepended to every phase shader (after it come the environment and the phase itself).
//
// Shapes (B trees, N nodes per tree, A actions, S state values, O observation values); node arrays
// are indexed [t * N + node], edge arrays [(t * N + node) * A + a], states [(t * N + node) * S + k],
// exactly as `grove::forest::Forest` on the CPU. Node indices stored in `parent` and `child` are
// local to their tree (0..N).

// Uniform: the search configuration (see `buffers::Params`, field for field).
struct Params {
    b: u32,              // B
    n: u32,              // N
    a: u32,              // A
    s: u32,              // S
    o: u32,              // O
    formula: u32,        // 0: UCT (2-12), 1: UCT-alpha0 (2-15 / 3-3)
    bias: u32,           // 1: the "+ 1" of (2-15); 0: (3-3)
    q_init: u32,         // 0: zero, 1: parent's mean value (3-2-1)
    q_norm: u32,         // 0: none, 1: moments (3-8; shift and scale per tree), 2: min-max
    max_depth: u32,      // deepest edge count walked below the root
    gamma: f32,          // discount
    uniform_prior: f32,  // 1 / A, rounded on the host
    inf: f32,            // +infinity (WGSL has no literal for it)
    hidden: u32,         // MLP h
    activation: u32,     // MLP: 0 ELU, 1 ReLU, 2 tanh
    table_len: u32,      // T: entries of each table in `tables`
    adaptive: u32,       // 1: adaptive n_MCTS (4-1) decided on the device
    n_min: u32,
    n_max: u32,
    baseline_kind: u32,  // 0: all-history, 1: exponential
    baseline_rate: f32,
    reward_norm: u32,    // 1: the environment's normalized reward variant
    _pad0: u32,
    _pad1: u32,
}

// Per tree: this search's constants (written by the host), accumulators and the current leaf.
struct Tree {
    c: f32,              // exploration constant of this search
    shift: f32,          // Q normalization (Q - shift) * inv_scale; min-max recomputes it
    inv_scale: f32,
    sims_wanted: u32,    // simulations to run in this search (n_MCTS, or n_base then + n_adt)
    sims_done: u32,
    return_mean: f32,    // Welford mean and M2 of this search's root returns R_i
    return_m2: f32,
    q_min: f32,          // min-max normalization: extremes of Q backed up this search
    q_max: f32,
    overflow: u32,       // simulations that found the tree full
    running: u32,         // 1 while this simulation runs in this tree
    leaf_node: u32,      // the walk's end (select -> expand -> backup)
    leaf_action: u32,
    leaf_kind: u32,      // 0: expand, 1: terminal, 2: depth limit
    leaf_child: i32,     // the node expand created, -1 when none
    leaf_done: u32,      // the expanded step terminated
    leaf_eval: u32,      // 1: evaluate leaf_obs (new non-terminal leaf, or an unevaluated root)
    leaf_reward: f32,    // reward of the expanded (or advanced) step
    base_done: u32,      // adaptive: the n_base phase is over, n_adt decided
    n_adt: u32,
    variance: f32,       // R~_t (4-1)
    variance_ratio: f32, // R~_t / R~_roll
    baseline: f32,       // R~_roll and how many variances it has seen
    baseline_count: u32,
}

const KIND_EXPAND: u32 = 0u;
const KIND_TERMINAL: u32 = 1u;
const KIND_DEPTH: u32 = 2u;
const NONE: i32 = -1;
const S_MAX: u32 = 8u;
alias State = array<f32, 8>;

// The result of one environment step (see shaders/envs/*.wgsl).
struct Step {
    next: State,
    reward: f32,
    done: bool,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read_write> state: array<f32>;            // [B, N, S]
@group(0) @binding(2) var<storage, read_write> parent: array<i32>;           // [B, N]
@group(0) @binding(3) var<storage, read_write> action_from_parent: array<u32>; // [B, N]
@group(0) @binding(4) var<storage, read_write> node_visits: array<u32>;      // [B, N]
@group(0) @binding(5) var<storage, read_write> raw_value: array<f32>;        // [B, N]
@group(0) @binding(6) var<storage, read_write> terminal: array<u32>;         // [B, N]
@group(0) @binding(7) var<storage, read_write> child: array<i32>;            // [B, N, A]
@group(0) @binding(8) var<storage, read_write> prior: array<f32>;            // [B, N, A]
@group(0) @binding(9) var<storage, read_write> reward: array<f32>;           // [B, N, A]
@group(0) @binding(10) var<storage, read_write> edge_visits: array<u32>;     // [B, N, A]
@group(0) @binding(11) var<storage, read_write> edge_value_sum: array<f32>;  // [B, N, A]
@group(0) @binding(12) var<storage, read_write> next_free: array<u32>;       // [B]
@group(0) @binding(13) var<storage, read_write> trees: array<Tree>;          // [B]
@group(0) @binding(14) var<storage, read_write> leaf_state: array<f32>;      // [B, S]
@group(0) @binding(15) var<storage, read_write> leaf_obs: array<f32>;        // [B, O]
@group(0) @binding(16) var<storage, read_write> eval_prior: array<f32>;      // [B, A]
@group(0) @binding(17) var<storage, read_write> eval_value: array<f32>;      // [B]
@group(0) @binding(18) var<storage, read_write> tables: array<f32>;          // [2, T]: ln n, sqrt n
@group(0) @binding(19) var<storage, read_write> out: array<f32>;             // [B, 5A + 1]
@group(0) @binding(20) var<storage, read_write> weights: array<f32>;         // [W] MLP parameters
@group(0) @binding(21) var<storage, read_write> remap: array<i32>;           // [B, N] reroot scratch

// The tree index of a one-thread-per-tree dispatch (x: 64 per workgroup, y: rows of 65535 groups).
fn tree_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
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
// order as `search::policy::mean_value`. `g` is the global node index t * N + node.
fn mean_value(g: u32) -> f32 {
    var w = raw_value[g];
    var n = 1u;
    for (var k = 0u; k < P.a; k++) {
        w += edge_value_sum[g * P.a + k];
        n += edge_visits[g * P.a + k];
    }
    return w / f32(n);
}

// (shift, inv_scale) of the Q normalization of tree t now: min-max from this search's extremes,
// otherwise the host's values (identity, or the moments' mu and 1 / sigma).
fn normalization(t: u32) -> vec2<f32> {
    if P.q_norm == 2u {
        let lo = trees[t].q_min;
        let hi = trees[t].q_max;
        if hi > lo {
            return vec2<f32>(lo, 1.0 / (hi - lo));
        }
        return vec2<f32>(0.0, 1.0);
    }
    return vec2<f32>(trees[t].shift, trees[t].inv_scale);
}

// An unvisited edge's exploration bonus is infinite under UCT and (3-3).
fn infinite_bonus(n_sa: u32) -> bool {
    return n_sa == 0u && (P.formula == 0u || P.bias == 0u);
}

// The finite exploration term: UCT (2-12) c sqrt(ln n(s) / n(s,a)); (2-15)
// c pi(a|s) sqrt(n(s)) / (n(s,a) + 1); (3-3) c pi(a|s) sqrt(n(s)) / n(s,a). Operation order as in
// `search::policy::TreePolicy::edge_terms`.
fn explore_term(c: f32, ln_ns: f32, sqrt_ns: f32, n_sa: u32, p: f32) -> f32 {
    if P.formula == 0u {
        return c * sqrt(ln_ns / f32(n_sa));
    }
    if P.bias == 1u {
        return c * p * sqrt_ns / (f32(n_sa) + 1.0);
    }
    return c * p * sqrt_ns / f32(n_sa);
}
