// expand.wgsl: phase 2, one thread per tree, and the observation of unevaluated roots.
//
// expand: for a tree whose walk ended at an unexpanded edge (node, a): (s', r, done) =
// env_step(s(node), a); reward[node, a] = r; a child is allocated at next_free when the tree has room
// (else overflow += 1 and no node is stored); leaf_state = s', leaf_obs = observe(s'), and
// leaf_eval = !done (the evaluator values s' even when the tree is full, as on the CPU).
//
// root_prepare: leaf_obs = observe(s(root)) and leaf_eval = 1 where the root was never evaluated
// (node_visits[root] = 0).
//
// step_batch: the parity-test kernel: (leaf_state[t], leaf_reward, leaf_done) =
// env_step(state[t, 0], action_from_parent[t, 0]) for N = 1 forests.
//
// With a model on the host (P.host_model, `backend::gpu::host_model`) a wave's expansion is two
// kernels around the host's model call: model_prepare copies s(node) of each expanding tree into
// leaf_state and flags it (leaf_eval); the host overwrites leaf_state with s', and fills
// host_reward, host_discount (gamma times the model's d), host_legal, eval_prior and eval_value;
// expand_model then stores the step as expand does, done where d = 0.

fn store_obs(t: u32, s: State) {
    let o = env_observe(s);
    for (var k = 0u; k < P.o; k++) {
        leaf_obs[t * P.o + k] = o[k];
    }
}

@compute @workgroup_size(WORKGROUP)
fn expand(@builtin(global_invocation_id) gid: vec3<u32>,
          @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t < P.b {
        expand_tree(t);
    }
}

// Expansion in tree t (t < P.b).
fn expand_tree(t: u32) {
    trees[t].leaf_eval = 0u;
    trees[t].leaf_child = NONE;
    trees[t].leaf_done = 0u;
    if trees[t].running == 0u || trees[t].leaf_kind != KIND_EXPAND {
        return;
    }
    let g = node_at(t, trees[t].leaf_node);
    let step = env_step(node_state(g), trees[t].leaf_action);
    let c = store_step(t, step.reward, step.done, transition_discount(step.done));
    if c >= 0 {
        let gc = node_at(t, u32(c));
        for (var k = 0u; k < P.s; k++) {
            state[state_at(gc, k)] = step.next[k];
        }
    }
    for (var k = 0u; k < P.s; k++) {
        leaf_state[t * P.s + k] = step.next[k];
    }
    store_obs(t, step.next);
}

// Stores tree t's expanded step but its state (its leaf edge (node, a) with reward r, done,
// discount d): reward[node, a] = r; a child at next_free when the tree has room (else
// overflow += 1 and no node is stored); the leaf's reward, done, discount and leaf_eval = !done.
// Returns the child's index in the tree, -1 when none; the caller stores its state.
fn store_step(t: u32, r: f32, done: bool, d: f32) -> i32 {
    let node = trees[t].leaf_node;
    let a = trees[t].leaf_action;
    let g = node_at(t, node);
    reward[edge_at(g, a)] = r;
    let fresh = next_free[t];
    if fresh < P.n {
        next_free[t] = fresh + 1u;
        let c = node_at(t, fresh);
        parent[c] = i32(node);
        action_from_parent[c] = a;
        child[edge_at(g, a)] = i32(fresh);
        terminal[c] = u32(done);
        discount[c] = d;
        trees[t].leaf_child = i32(fresh);
    } else {
        trees[t].overflow += 1u;
    }
    trees[t].leaf_done = u32(done);
    trees[t].leaf_reward = r;
    trees[t].leaf_discount = d;
    trees[t].leaf_eval = u32(!done);
    return trees[t].leaf_child;
}

@compute @workgroup_size(WORKGROUP)
fn model_prepare(@builtin(global_invocation_id) gid: vec3<u32>,
                 @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b {
        return;
    }
    trees[t].leaf_child = NONE;
    trees[t].leaf_done = 0u;
    let expanding = trees[t].running != 0u && trees[t].leaf_kind == KIND_EXPAND;
    trees[t].leaf_eval = u32(expanding);
    if expanding {
        // Element by element (not through `State`): a model's state may pass S_MAX.
        let g = node_at(t, trees[t].leaf_node);
        for (var k = 0u; k < P.s; k++) {
            leaf_state[t * P.s + k] = state[state_at(g, k)];
        }
    }
}

@compute @workgroup_size(WORKGROUP)
fn expand_model(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b || trees[t].leaf_eval == 0u {
        return;
    }
    let d = host_discount[t];
    let c = store_step(t, host_reward[t], d == 0.0, d);
    if c >= 0 {
        let gc = node_at(t, u32(c));
        for (var k = 0u; k < P.s; k++) {
            state[state_at(gc, k)] = leaf_state[t * P.s + k];
        }
    }
}

@compute @workgroup_size(WORKGROUP)
fn root_prepare(@builtin(global_invocation_id) gid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b {
        return;
    }
    let g = node_at(t, 0u);
    if node_visits[g] == 0u {
        if P.host_model == 0u {
            store_obs(t, node_state(g));
        }
        // The root state too, for a host evaluator that reads states (a rollout) and a model on
        // the host (element by element: a model's state may pass S_MAX).
        for (var k = 0u; k < P.s; k++) {
            leaf_state[t * P.s + k] = state[state_at(g, k)];
        }
        trees[t].leaf_eval = 1u;
    } else {
        trees[t].leaf_eval = 0u;
    }
}

@compute @workgroup_size(WORKGROUP)
fn step_batch(@builtin(global_invocation_id) gid: vec3<u32>,
              @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b {
        return;
    }
    let g = node_at(t, 0u);
    let step = env_step(node_state(g), action_from_parent[g]);
    for (var k = 0u; k < P.s; k++) {
        leaf_state[t * P.s + k] = step.next[k];
    }
    store_obs(t, step.next);
    trees[t].leaf_reward = step.reward;
    trees[t].leaf_done = u32(step.done);
}
