// select.wgsl: phase 1, one thread per tree. Walks from the root by the tree policy
//   score(s, a) = (Q(s, a) - shift) * inv_scale + explore(s, a),
//   Q(s, a) = W(s, a) / n(s, a), or the initial value where n(s, a) = 0 (0, or the parent's mean
//   value, 3-2-1),
// until an unexpanded edge (kind expand), a terminal node, or max_depth. Edges with an infinite
// bonus (unvisited under UCT and 3-3) rank above every finite score, the highest prior first; ties
// go to the lowest action (TieBreak::Lowest) or, with P.tie_random, to a seeded reservoir draw, as
// `search::policy::TreePolicy::choose` (the same counter, rng.wgsl the same hash).
// Writes trees[t].running and the leaf (node, action, kind, depth). With chance nodes
// (P.stochastic), a node at odd depth is one, and its outcome is choose_outcome's.
// FORMULA_GUMBEL replaces the score: Sequential Halving at the root and eq. 14 below it
// (gumbel.wgsl).

// The first simulation of the tree's Sequential Halving phase (`search::policy::phase_begin`).
fn phase_begin(t: u32) -> u32 {
    if P.adaptive == 1u && trees[t].base_done != 0u {
        return min(P.n_base, trees[t].sims_done);
    }
    return 0u;
}

// The action the policy takes at global node g of tree t, at `depth` below the root.
fn choose(t: u32, g: u32, depth: u32) -> u32 {
    if P.formula == FORMULA_GUMBEL {
        if depth == 0u {
            let begin = phase_begin(t);
            return gumbel_root(t, g, trees[t].sims_done - begin, trees[t].sims_wanted - begin);
        }
        return gumbel_interior(g);
    }
    let n_s = node_visits[g];
    let ln_ns = ln_u(n_s);
    let sqrt_ns = sqrt_u(n_s);
    let nn = node_norm(t, g);
    let norm = nn.xy;
    let q_init = nn.z;
    let c = node_c(trees[t].c, n_s);
    var best = 0u;
    var best_tier = 0u;
    var best_val = 0.0;
    var ties = 0u;
    var first = true;
    // counter = (((decisions << 32 | sims_done) * 1024 + depth) * 64 + k) mod 2^64.
    let sim = rng_shl64(vec2<u32>(trees[t].sims_done, trees[t].decisions), 16u);
    let rng_base = vec2<u32>(trees[t].rng_lo, trees[t].rng_hi);
    for (var k = 0u; k < P.a; k++) {
        let e = edge_at(g, k);
        if !edge_legal(e) {
            continue;
        }
        let n_sa = edge_visits[e];
        let p = prior[e];
        var tier = 0u;
        var val = p;
        if infinite_bonus(n_sa) {
            tier = 1u;
        } else {
            var q = q_init;
            if n_sa > 0u {
                q = edge_value_sum[e] / f32(n_sa);
            }
            let qn = (q - norm.x) * norm.y;
            val = qn + explore_term(c, ln_ns, sqrt_ns, n_sa, p);
        }
        if first || tier > best_tier || (tier == best_tier && val > best_val) {
            first = false;
            best = k;
            best_tier = tier;
            best_val = val;
            ties = 1u;
        } else if tier == best_tier && val == best_val {
            ties += 1u;
            // Reservoir sampling: the k-th tied action replaces the choice with probability 1/k.
            if P.tie_random != 0u {
                let counter = rng_add64(sim, vec2<u32>(depth * 64u + k, 0u));
                if rng_below(rng_base, counter, ties) == 0u {
                    best = k;
                }
            }
        }
    }
    return best;
}

@compute @workgroup_size(WORKGROUP)
fn select_leaf(@builtin(global_invocation_id) gid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t < P.b {
        select_tree(t);
    }
}

// Selection in tree t (t < P.b); also the first step of `simulate.wgsl`'s loop.
fn select_tree(t: u32) {
    if trees[t].sims_done >= trees[t].sims_wanted {
        trees[t].running = 0u;
        return;
    }
    trees[t].running = 1u;
    var node = 0u;
    var depth = 0u;
    loop {
        let g = node_at(t, node);
        if terminal[g] != 0u {
            trees[t].leaf_kind = KIND_TERMINAL;
            break;
        }
        if depth >= P.max_depth {
            trees[t].leaf_kind = KIND_DEPTH;
            break;
        }
        var a = 0u;
        if P.stochastic != 0u && depth % 2u == 1u {
            a = choose_outcome(g);
        } else {
            a = choose(t, g, depth);
        }
        let next = child[edge_at(g, a)];
        if next == NONE {
            trees[t].leaf_kind = KIND_EXPAND;
            trees[t].leaf_action = a;
            break;
        }
        node = u32(next);
        depth += 1u;
    }
    trees[t].leaf_node = node;
    trees[t].leaf_depth = depth;
}

// The outcome a walk takes at chance node g (`search::policy::TreePolicy::choose_outcome`,
// ChanceSelect::Lagging): argmax_o p(o) / (n(g, o) + 1), the lowest index on ties; an outcome of
// probability 0 never.
fn choose_outcome(g: u32) -> u32 {
    var best = 0u;
    var best_score = -P.inf;
    for (var k = 0u; k < P.a; k++) {
        let e = edge_at(g, k);
        let p = prior[e];
        if p > 0.0 {
            let score = p / (f32(edge_visits[e]) + 1.0);
            if score > best_score {
                best = k;
                best_score = score;
            }
        }
    }
    return best;
}
