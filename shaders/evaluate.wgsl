// evaluate.wgsl: phase 3 for every tree with leaf_eval = 1 (a new non-terminal leaf, or an
// unevaluated root): priors eval_prior[t, :] ([B, A]) and value eval_value[t] ([B]).
//
// evaluate_uniform: pi(a|s) = 1/A, V(s) = 0 (`eval::UniformEvaluator`).
//
// evaluate_mlp: the two-headed MLP of `eval::Mlp` on leaf_obs[t] (x, O values):
//   h1 = act(W1 x + b1), h2 = act(W2 h1 + b2), logits = Wp h2 + bp, V = wv . h2 + bv,
//   pi = softmax(logits) = exp(l - max l) / sum exp(l - max l);
// act: ELU (x >= 0 ? x : exp(x) - 1), ReLU or tanh. `weights` holds candle's parameters flat in
// `PARAM_NAMES` order: W1 [h, O], b1 [h], W2 [h, h], b2 [h], Wp [A, h], bp [A], wv [1, h], bv [1]
// (row-major, so W[j, i] is at j * cols + i; offsets from `mlp_offsets()`, generated from
// layout.rs). One workgroup of WORKGROUP threads per tree; h <= MLP_HIDDEN_MAX,
// A + 1 <= MLP_OUTPUTS_MAX. Both MLP kernels here run only with GROVE_GPU_MLP=per-tree; by
// default the MLP runs as mlp.wgsl's batched passes over all trees.

@compute @workgroup_size(WORKGROUP)
fn evaluate_uniform(@builtin(global_invocation_id) gid: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t < P.b {
        evaluate_uniform_tree(t);
    }
}

fn evaluate_uniform_tree(t: u32) {
    if trees[t].leaf_eval == 0u {
        return;
    }
    for (var k = 0u; k < P.a; k++) {
        eval_prior[t * P.a + k] = P.uniform_prior;
    }
    eval_value[t] = 0.0;
}

var<workgroup> h1: array<f32, MLP_HIDDEN_MAX>;
var<workgroup> h2: array<f32, MLP_HIDDEN_MAX>;
var<workgroup> partial: array<f32, MLP_OUTPUTS_MAX * WORKGROUP>; // [outputs, WORKGROUP threads]
var<workgroup> wflag: u32;

fn activate(x: f32) -> f32 {
    if P.activation == ACT_ELU {
        return select(exp(x) - 1.0, x, x >= 0.0);
    }
    if P.activation == ACT_RELU {
        return max(x, 0.0);
    }
    return tanh(x);
}

// The end of both MLP kernels for tree t: `raw` holds the A policy logits and then the value, all
// without their biases (weights at bp and bv); adds them and writes eval_prior[t] = softmax(logits)
// and eval_value[t].
fn store_heads(t: u32, raw: array<f32, MLP_OUTPUTS_MAX>, bp: u32, bv: u32) {
    let a = P.a;
    var heads = raw;
    var m = -P.inf;
    for (var k = 0u; k < a; k++) {
        heads[k] += weights[bp + k];
        m = max(m, heads[k]);
    }
    var z = 0.0;
    for (var k = 0u; k < a; k++) {
        heads[k] = exp(heads[k] - m);
        z += heads[k];
    }
    for (var k = 0u; k < a; k++) {
        eval_prior[t * a + k] = heads[k] / z;
    }
    eval_value[t] = heads[a] + weights[bv];
}

@compute @workgroup_size(WORKGROUP)
fn evaluate_mlp(@builtin(workgroup_id) wid: vec3<u32>,
                @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let t = workgroup_index(wid, nwg);
    if lid == 0u {
        wflag = 0u;
        if t < P.b {
            wflag = trees[t].leaf_eval;
        }
    }
    let go = workgroupUniformLoad(&wflag);
    if go == 0u {
        return;
    }
    let o = P.o;
    let h = P.hidden;
    let a = P.a;
    let m = mlp_offsets();
    for (var j = lid; j < h; j += WORKGROUP) {
        var acc = 0.0;
        for (var i = 0u; i < o; i++) {
            acc += weights[m.w1 + j * o + i] * leaf_obs[t * o + i];
        }
        h1[j] = activate(acc + weights[m.b1 + j]);
    }
    workgroupBarrier();
    for (var j = lid; j < h; j += WORKGROUP) {
        var acc = 0.0;
        for (var i = 0u; i < h; i++) {
            acc += weights[m.w2 + j * h + i] * h1[i];
        }
        h2[j] = activate(acc + weights[m.b2 + j]);
    }
    workgroupBarrier();
    // Heads: output k < A is logit k, k = A the value; thread lid sums rows lid, lid + 64, ...
    for (var k = 0u; k <= a; k++) {
        var row = m.wp + k * h;
        if k == a {
            row = m.wv;
        }
        var acc = 0.0;
        for (var j = lid; j < h; j += WORKGROUP) {
            acc += weights[row + j] * h2[j];
        }
        partial[k * WORKGROUP + lid] = acc;
    }
    workgroupBarrier();
    if lid == 0u {
        var heads: array<f32, MLP_OUTPUTS_MAX>;
        for (var k = 0u; k <= a; k++) {
            var s = 0.0;
            for (var i = 0u; i < WORKGROUP; i++) {
                s += partial[k * WORKGROUP + i];
            }
            heads[k] = s;
        }
        store_heads(t, heads, m.bp, m.bv);
    }
}

// evaluate_mlp_rows: the same network, one thread per tree (for h <= MLP_ROWS_HIDDEN_MAX): h1 in registers/private
// memory, then each h2 unit is folded straight into the heads, so no workgroup memory or barriers
// (what a software adapter runs fastest). Same equations as evaluate_mlp.

@compute @workgroup_size(WORKGROUP)
fn evaluate_mlp_rows(@builtin(global_invocation_id) gid: vec3<u32>,
                     @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t >= P.b || trees[t].leaf_eval == 0u {
        return;
    }
    let o = P.o;
    let h = P.hidden;
    let a = P.a;
    let m = mlp_offsets();
    var x: State;
    for (var i = 0u; i < o; i++) {
        x[i] = leaf_obs[t * o + i];
    }
    var z1: array<f32, MLP_ROWS_HIDDEN_MAX>;
    for (var j = 0u; j < h; j++) {
        var acc = 0.0;
        for (var i = 0u; i < o; i++) {
            acc += weights[j * o + i] * x[i];
        }
        z1[j] = activate(acc + weights[m.b1 + j]);
    }
    var heads: array<f32, MLP_OUTPUTS_MAX>;
    for (var j = 0u; j < h; j++) {
        var acc = 0.0;
        for (var i = 0u; i < h; i++) {
            acc += weights[m.w2 + j * h + i] * z1[i];
        }
        let u = activate(acc + weights[m.b2 + j]);
        for (var k = 0u; k < a; k++) {
            heads[k] += weights[m.wp + k * h + j] * u;
        }
        heads[a] += weights[m.wv + j] * u;
    }
    store_heads(t, heads, m.bp, m.bv);
}
