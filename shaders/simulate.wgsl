// simulate.wgsl: the phases of simulations fused into fewer dispatches, one thread per tree.
// Compiled after select.wgsl, expand.wgsl, evaluate.wgsl, mlp.wgsl and backup.wgsl, whose
// per-tree functions it calls.
//
// simulate_uniform: up to P.sim_chunk whole simulations per dispatch, with the uniform evaluator:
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
// On a software adapter the host makes P.sim_chunk smaller where a chunk could pass llvmpipe's
// 65535 loop iterations per invocation (src/backend/gpu/limits.rs); past them llvmpipe ends the
// loops silently, which is why the same loop over `evaluate_mlp_rows` (h^2 iterations per
// evaluation) once gave wrong values there. The MLP keeps its evaluation in passes of its own.
//
// wave_step and wave_step_heads: where the evaluation needs a batch across trees (the MLP's
// passes), the dispatches between two evaluations fuse into one, as the CPU executor fuses them
// (backup of wave k, then selection and expansion of wave k + 1, per tree):
//
//   wave_step:        backup_tree(t); select_tree(t); expand_tree(t)
//   wave_step_heads:  mlp_heads_tree(t); then wave_step's three (the heads of mlp.wgsl are one
//                     thread per tree, so they end wave k's evaluation in the same thread)
//
// A search of n waves is then select, expand, and n times [evaluation passes, wave step]: 3
// dispatches per simulation with the batched MLP instead of 6. The step after the last wave
// selects in trees that are all done (running = 0), so its select and expand change nothing.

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

@compute @workgroup_size(WORKGROUP)
fn wave_step(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t < P.b {
        step_tree(t);
    }
}

@compute @workgroup_size(WORKGROUP)
fn wave_step_heads(@builtin(global_invocation_id) gid: vec3<u32>,
                   @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t < P.b {
        mlp_heads_tree(t);
        step_tree(t);
    }
}

// Backup of this wave, selection and expansion of the next, in tree t (t < P.b).
fn step_tree(t: u32) {
    backup_tree(t);
    select_tree(t);
    expand_tree(t);
}
