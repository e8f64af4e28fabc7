// forest.wgsl: storage operations of `grove::forest`, one thread per tree.
//
// reset_roots: where trees[t].reset = 1 (the host's mask), the tree becomes one unevaluated root
// with state leaf_state[t] (`Trees::reset`: nodes [0, next_free) cleared, next_free = 1).
//
// advance: s' = env_step(s(root), trees[t].leaf_action) into leaf_state, leaf_reward and
// leaf_done; then, where trees[t].reuse = 1 (tree reuse on), the subtree under
// that action becomes the tree (`Trees::reroot`: kept nodes keep their creation order, so one
// forward pass copies in place; remap [B, N] maps old to new indices), else, or where that edge
// has no child, a fresh root with s'. trees[t].reused says which it was, trees[t].trimmed how many
// kept nodes did not fit (P.kept_max).

fn clear_nodes(t: u32, lo: u32, hi: u32) {
    for (var i = lo; i < hi; i++) {
        let g = node_at(t, i);
        parent[g] = NONE;
        node_visits[g] = 0u;
        raw_value[g] = 0.0;
        terminal[g] = 0u;
        discount[g] = 1.0;
        for (var k = 0u; k < P.a; k++) {
            child[edge_at(g, k)] = NONE;
            prior[edge_at(g, k)] = 0.0;
            reward[edge_at(g, k)] = 0.0;
            edge_visits[edge_at(g, k)] = 0u;
            edge_value_sum[edge_at(g, k)] = 0.0;
        }
    }
}

fn reset_tree(t: u32) {
    clear_nodes(t, 0u, next_free[t]);
    let g = node_at(t, 0u);
    for (var k = 0u; k < P.s; k++) {
        state[state_at(g, k)] = leaf_state[t * P.s + k];
    }
    next_free[t] = 1u;
}

@compute @workgroup_size(WORKGROUP)
fn reset_roots(@builtin(global_invocation_id) gid: vec3<u32>,
               @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b || trees[t].reset == 0u {
        return;
    }
    reset_tree(t);
}

const DROPPED: i32 = -2;

// Trees::reroot (at most P.kept_max nodes kept, the first in creation order; trees[t].trimmed
// counts the rest); false where the root's edge `a` has no child.
fn reroot(t: u32, a: u32) -> bool {
    let nr = child[edge_at(node_at(t, 0u), a)];
    if nr == NONE {
        return false;
    }
    let new_root = u32(nr);
    let used = next_free[t];
    let keep = max(P.kept_max, 1u);
    for (var i = 0u; i < used; i++) {
        remap[node_at(t, i)] = NONE;
    }
    remap[node_at(t, new_root)] = 0;
    var kept = 1u;
    var dropped = 0u;
    for (var i = new_root + 1u; i < used; i++) {
        let p = parent[node_at(t, i)];
        if p >= 0 && remap[node_at(t, u32(p))] != NONE {
            if kept < keep {
                remap[node_at(t, i)] = i32(kept);
                kept += 1u;
            } else {
                remap[node_at(t, i)] = DROPPED;
                dropped += 1u;
            }
        }
    }
    trees[t].trimmed = dropped;
    for (var old = new_root; old < used; old++) {
        let m = remap[node_at(t, old)];
        if m < 0 {
            continue;
        }
        let nw = u32(m);
        let go = node_at(t, old);
        let gn = node_at(t, nw);
        if nw == 0u {
            parent[gn] = NONE;
            action_from_parent[gn] = 0u;
        } else {
            parent[gn] = remap[node_at(t, u32(parent[go]))];
            action_from_parent[gn] = action_from_parent[go];
        }
        node_visits[gn] = node_visits[go];
        raw_value[gn] = raw_value[go];
        terminal[gn] = terminal[go];
        discount[gn] = select(discount[go], 1.0, nw == 0u);
        for (var k = 0u; k < P.s; k++) {
            state[state_at(gn, k)] = state[state_at(go, k)];
        }
        for (var k = 0u; k < P.a; k++) {
            let eo = edge_at(go, k);
            let en = edge_at(gn, k);
            let c = child[eo];
            if c < 0 {
                child[en] = c; // NONE, or ILLEGAL
            } else {
                child[en] = max(remap[node_at(t, u32(c))], NONE); // a DROPPED child: unexpanded
            }
            prior[en] = prior[eo];
            reward[en] = reward[eo];
            edge_visits[en] = edge_visits[eo];
            edge_value_sum[en] = edge_value_sum[eo];
        }
    }
    clear_nodes(t, kept, used);
    next_free[t] = kept;
    return true;
}

@compute @workgroup_size(WORKGROUP)
fn advance(@builtin(global_invocation_id) gid: vec3<u32>,
           @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b {
        return;
    }
    let g = node_at(t, 0u);
    var s: State;
    for (var k = 0u; k < P.s; k++) {
        s[k] = state[state_at(g, k)];
    }
    let a = trees[t].leaf_action;
    let step = env_step(s, a);
    for (var k = 0u; k < P.s; k++) {
        leaf_state[t * P.s + k] = step.next[k];
    }
    trees[t].leaf_reward = step.reward;
    trees[t].leaf_done = u32(step.done);
    var reused = false;
    if trees[t].reuse != 0u {
        reused = reroot(t, a);
    }
    if !reused {
        reset_tree(t);
    }
    trees[t].reused = u32(reused);
}
