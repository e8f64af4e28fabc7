// summary.wgsl: the search's first and last passes, one thread per tree.
//
// begin (`search::begin_search`, the device half): stores the evaluation of a root that
// root_prepare flagged (prior[root, :] = eval_prior[t], raw_value = eval_value, n(root) = 1), and
// starts the min-max extremes from the root's visited edges (reuse carries Q values over):
// q_min = min_a Q(root, a), q_max = max_a Q(root, a) over n(root, a) > 0. The host has written c,
// shift, inv_scale, sims_wanted and zeroed accumulators. A Gumbel search keeps the root's visit
// counts, where Sequential Halving's phase begins, in root_noise[t, A..2A). With P.root_masked
// the roots also take plan_legal's mask, host_legal[t], on top of their own.
//
// summary (`search::results::Results::summarize`, the device half): row t of `out` ([B, 6A + 2],
// laid out by the SUM_* codes of the prelude, `layout::SummaryRow` on the host): n(root, a) (as
// f32, exact below 2^24), Q (the initial value where unvisited), normalized Q, the exploration
// term (+inf where infinite) and the root prior, A each from SUM_<column> * A; then at SUM_TAIL * A
// the root's mean value V_hat, its network value V(root), and (Gumbel) the root's visits at the
// phase start. The host derives the action, pi_hat (2-13) or Gumbel's improved policy, and the
// entropy.

@compute @workgroup_size(WORKGROUP)
fn begin(@builtin(global_invocation_id) gid: vec3<u32>,
         @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b {
        return;
    }
    let g = node_at(t, 0u);
    if trees[t].leaf_eval != 0u {
        for (var k = 0u; k < P.a; k++) {
            prior[edge_at(g, k)] = eval_prior[t * P.a + k];
        }
        raw_value[g] = eval_value[t];
        if P.masked != 0u {
            var bits = node_legal_bits(t, g);
            if P.root_masked != 0u {
                bits &= host_legal[t];
            }
            apply_mask(g, bits);
        }
        node_visits[g] = 1u;
        trees[t].leaf_eval = 0u;
    } else if P.root_masked != 0u {
        // A root searched again keeps its mask and takes plan_legal's on top, as on the CPU
        // (`backend::cpu::evaluate_roots`).
        apply_mask(g, host_legal[t]);
    }
    // Dirichlet root noise (the host drew eta into root_noise[t, 0..A)): prior = (1 - f) prior +
    // f eta, the original kept in root_noise[t, A..2A) for `summary` (search::begin_search).
    if P.noise != 0u {
        let row = t * 2u * P.a;
        for (var k = 0u; k < P.a; k++) {
            let p = prior[edge_at(g, k)];
            root_noise[row + P.a + k] = p;
            prior[edge_at(g, k)] = (1.0 - P.noise_fraction) * p + P.noise_fraction * root_noise[row + k];
        }
        // Zero on illegal actions, renormalized over the legal ones.
        if P.masked != 0u && child_bits(g) != (1u << P.a) - 1u {
            apply_mask(g, child_bits(g));
        }
    }
    if P.formula == FORMULA_GUMBEL {
        for (var k = 0u; k < P.a; k++) {
            root_noise[t * 2u * P.a + P.a + k] = f32(edge_visits[edge_at(g, k)]);
        }
    }
    let range = visited_q_range(g, P.inf, -P.inf);
    trees[t].q_min = range.x;
    trees[t].q_max = range.y;
}

@compute @workgroup_size(WORKGROUP)
fn summary(@builtin(global_invocation_id) gid: vec3<u32>,
           @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b {
        return;
    }
    let a = P.a;
    let row = t * ((SUM_TAIL + 1u) * a + 2u);
    let g = node_at(t, 0u);
    // The root priors without this search's noise (search::finish_search restores them too).
    if P.noise != 0u {
        for (var k = 0u; k < a; k++) {
            prior[edge_at(g, k)] = root_noise[t * 2u * a + a + k];
        }
    }
    let nn = node_norm(t, g);
    let norm = nn.xy;
    let q_init = nn.z;
    let n_s = node_visits[g];
    let ln_ns = ln_u(n_s);
    let sqrt_ns = sqrt_u(n_s);
    let v = mean_value(g);
    let c = node_c(trees[t].c, n_s);
    for (var k = 0u; k < a; k++) {
        let e = edge_at(g, k);
        let n_sa = edge_visits[e];
        let p = prior[e];
        var q = q_init;
        if n_sa > 0u {
            q = edge_value_sum[e] / f32(n_sa);
        }
        var u = P.inf;
        if !infinite_bonus(n_sa) {
            u = explore_term(c, ln_ns, sqrt_ns, n_sa, p);
        }
        out[row + SUM_VISITS * a + k] = f32(n_sa);
        out[row + SUM_Q * a + k] = q;
        out[row + SUM_Q_NORM * a + k] = (q - norm.x) * norm.y;
        out[row + SUM_EXPLORE * a + k] = u;
        out[row + SUM_PRIOR * a + k] = p;
    }
    out[row + SUM_TAIL * a] = v;
    out[row + SUM_TAIL * a + 1u] = raw_value[g];
    for (var k = 0u; k < a; k++) {
        out[row + SUM_TAIL * a + 2u + k] = root_noise[t * 2u * a + a + k];
    }
}
