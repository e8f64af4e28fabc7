// backup.wgsl: phase 4, one thread per running tree (`search::backup::backup`).
//
// First the evaluation of the new child is stored (prior[child, :] = eval_prior[t], raw_value =
// eval_value, unless the step terminated). Then, with value = eval_value[t] for evaluated leaves
// (0 otherwise): the leaf return is G = r(node, a) + d * value for an expanded edge (d the
// transition's discount, `transition_discount`; that edge counted: n += 1, W += G), 0 at a
// terminal node, V(node) at the depth limit; walking up, n(node) += 1 and for each edge (p, a)
// into node s, to the root: G = r(p, a) + discount[s] * G, n(p, a) += 1,
// W(p, a) += G, n(p) += 1. The final G is the root return R_i, folded into the Welford
// accumulators: n = sims_done + 1, d = R - mean, mean += d / n, M2 += d (R - mean).
// With adaptive n_MCTS (4-1), when a tree finishes its n_base simulations: R~_t = M2 / n, the
// baseline update (all-history, window or exponential), ratio = R~_t / R~_roll, and
// n_adt = clamp(round(n_min ratio), n_min, n_max) more simulations where n_min ratio > n_min; a
// Gumbel search then starts its second Sequential Halving phase (root_noise[t, A..2A) = n(root, .)).

fn update_edge(t: u32, e: u32, g: f32) {
    edge_visits[e] += 1u;
    edge_value_sum[e] += g;
    if P.q_norm == Q_NORM_MIN_MAX {
        let q = edge_value_sum[e] / f32(edge_visits[e]);
        trees[t].q_min = min(trees[t].q_min, q);
        trees[t].q_max = max(trees[t].q_max, q);
    }
}

// A decision edge into a chance node under expectimax: one more visit, Q(s, a) = g
// (`search::backup`'s update_edge with `set`).
fn set_edge(t: u32, e: u32, g: f32) {
    edge_visits[e] += 1u;
    edge_value_sum[e] = g * f32(edge_visits[e]);
    if P.q_norm == Q_NORM_MIN_MAX {
        let q = edge_value_sum[e] / f32(edge_visits[e]);
        trees[t].q_min = min(trees[t].q_min, q);
        trees[t].q_max = max(trees[t].q_max, q);
    }
}

// V(c) of chance node gc: sum_o p(o) Q(c, o) / sum_o p(o) over its visited outcomes, g where none
// is (`search::backup::chance_value`).
fn chance_value(gc: u32, g: f32) -> f32 {
    var mass = 0.0;
    var sum = 0.0;
    for (var k = 0u; k < P.a; k++) {
        let e = edge_at(gc, k);
        let n = edge_visits[e];
        if n > 0u {
            let p = prior[e];
            mass += p;
            sum += p * edge_value_sum[e] / f32(n);
        }
    }
    if mass > 0.0 {
        return sum / mass;
    }
    return g;
}

fn end_of_phase(t: u32) {
    if P.adaptive == 0u || trees[t].base_done != 0u {
        return;
    }
    trees[t].base_done = 1u;
    let n = trees[t].sims_done;
    var v = 0.0;
    if n > 0u {
        v = max(trees[t].return_m2 / f32(n), 0.0);
    }
    trees[t].variance = v;
    let count = trees[t].baseline_count + 1u;
    trees[t].baseline_count = count;
    var roll = trees[t].baseline;
    if P.baseline_kind == BASELINE_ALL_HISTORY {
        roll = roll + (v - roll) / f32(count);
    } else if P.baseline_kind == BASELINE_WINDOW {
        // The mean of the last K variances, v in the ring's next slot, summed in slot order
        // (the host updates its ring the same way after the search).
        let k = P.window_k;
        let slot = (count - 1u) % k;
        let filled = min(count, k);
        var sum = 0.0;
        for (var i = 0u; i < filled; i++) {
            sum += select(window[t * k + i], v, i == slot);
        }
        roll = sum / f32(filled);
    } else if count == 1u {
        roll = v;
    } else {
        roll = (1.0 - P.baseline_rate) * roll + P.baseline_rate * v;
    }
    trees[t].baseline = roll;
    var ratio = 1.0;
    if roll > 1.17549435e-38 {
        ratio = v / roll;
    } else if v > 1.17549435e-38 {
        ratio = P.inf;
    }
    trees[t].variance_ratio = ratio;
    let raw = f32(P.n_min) * ratio;
    if raw > f32(P.n_min) {
        // Rust's `round` (half away from zero), not WGSL's (half to even).
        let x = clamp(raw, f32(P.n_min), f32(P.n_max));
        var r = trunc(x);
        if x - r >= 0.5 {
            r += 1.0;
        }
        let extra = u32(r);
        trees[t].n_adt = extra;
        trees[t].sims_wanted += extra;
        // A Gumbel search's second Sequential Halving phase starts from the root's visits now.
        if P.formula == FORMULA_GUMBEL && extra > 0u {
            let g = node_at(t, 0u);
            for (var k = 0u; k < P.a; k++) {
                root_noise[t * 2u * P.a + P.a + k] = f32(edge_visits[edge_at(g, k)]);
            }
        }
    }
}

@compute @workgroup_size(WORKGROUP)
fn backup(@builtin(global_invocation_id) gid: vec3<u32>,
          @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t < P.b {
        backup_tree(t);
    }
}

// Backup in tree t (t < P.b).
fn backup_tree(t: u32) {
    if trees[t].running == 0u {
        return;
    }
    let kind = trees[t].leaf_kind;
    var node = trees[t].leaf_node;
    // Chance nodes (P.stochastic) sit at odd depths; expectimax values them (docs/design.md).
    let expectimax = P.stochastic != 0u && P.chance_expectimax != 0u;
    var depth = trees[t].leaf_depth;
    var value = 0.0;
    if trees[t].leaf_eval != 0u {
        value = eval_value[t];
    }
    var g = 0.0;
    if kind == KIND_EXPAND {
        let c = trees[t].leaf_child;
        if c >= 0 {
            let gc = node_at(t, u32(c));
            if trees[t].leaf_done == 0u {
                for (var k = 0u; k < P.a; k++) {
                    prior[edge_at(gc, k)] = eval_prior[t * P.a + k];
                }
                raw_value[gc] = value;
                if P.masked != 0u {
                    apply_mask(gc, node_legal_bits(t, gc));
                }
            }
            node_visits[gc] = 1u;
        }
        let e = edge_at(node_at(t, node), trees[t].leaf_action);
        g = reward[e] + trees[t].leaf_discount * value;
        if expectimax && depth % 2u == 0u {
            set_edge(t, e, g);
        } else {
            update_edge(t, e, g);
        }
    } else if kind == KIND_DEPTH {
        g = raw_value[node_at(t, node)];
    }
    loop {
        let gn = node_at(t, node);
        let chance = expectimax && depth % 2u == 1u;
        if chance {
            g = chance_value(gn, g);
        }
        node_visits[gn] += 1u;
        let p = parent[gn];
        if p == NONE {
            break;
        }
        let gp = node_at(t, u32(p));
        let e = edge_at(gp, action_from_parent[gn]);
        g = reward[e] + discount[gn] * g;
        if chance {
            set_edge(t, e, g);
        } else {
            update_edge(t, e, g);
        }
        node = u32(p);
        depth = max(depth, 1u) - 1u;
    }
    let n = trees[t].sims_done + 1u;
    trees[t].sims_done = n;
    let d = g - trees[t].return_mean;
    let mean = trees[t].return_mean + d / f32(n);
    trees[t].return_mean = mean;
    trees[t].return_m2 += d * (g - mean);
    if n >= trees[t].sims_wanted {
        end_of_phase(t);
    }
}
