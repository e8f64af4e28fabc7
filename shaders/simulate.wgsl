// simulate.wgsl: every simulation of a search in one dispatch, one thread per tree. Compiled after
// select.wgsl, expand.wgsl, evaluate.wgsl and backup.wgsl, whose per-tree functions it loops over:
//
//   repeat: select_tree(t); stop once the tree is done (running = 0); expand_tree(t);
//           evaluate_uniform_tree(t); backup_tree(t)
//
// The trees are independent and the uniform evaluator needs no batch across trees, so this computes
// exactly what one dispatch per phase and simulation computes (4 n_MCTS dispatches), with one
// dispatch, and each tree's nodes stay in cache across its simulations. The adaptive n_MCTS target
// can grow during backup (4-1); the loop follows it, as the host's dispatch count does. A dispatch
// runs at most P.sim_chunk simulations (layout.rs SIM_CHUNK): the host records enough dispatches
// for the largest target, so no dispatch outlasts a display GPU's watchdog.
//
// (The same loop over the body of `evaluate_mlp_rows` gave wrong values on llvmpipe, cause not
// found, so the MLP keeps one dispatch per phase.)

@compute @workgroup_size(WORKGROUP)
fn simulate_uniform(@builtin(global_invocation_id) gid: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b {
        return;
    }
    for (var i = 0u; i < P.sim_chunk; i++) {
        select_tree(t);
        if trees[t].running == 0u {
            break;
        }
        expand_tree(t);
        evaluate_uniform_tree(t);
        backup_tree(t);
    }
}
