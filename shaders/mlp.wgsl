// mlp.wgsl: phase 3 with the two-headed MLP of `eval::Mlp` as three batched passes over all B
// trees' leaves (leaf_obs [B, O]), instead of one matrix-vector product per tree
// (evaluate.wgsl's evaluate_mlp, which streams every weight once per tree). The hidden layers
// are stored unit-major, mlp_h1 and mlp_h2 [h, B] (unit j of tree t at j * B + t), so that
// neighbouring threads, which serve neighbouring trees, read and write neighbouring floats.
//
//   mlp_input:  h1[j, t] = act(W1[j, :] . x[t, :] + b1[j])              one thread per (j, t)
//   mlp_hidden: h2 = act(W2 h1 + b2)                                    a GEMM, two kernels:
//     mlp_hidden_tiled: 64 x 64 output tiles per workgroup of GEMM_THREADS = 64 threads, 8 x 8
//       outputs per thread in registers, each step of GEMM_K = 32 along h staging a [32, 64]
//       block of h1 and of W2 in workgroup memory (16 KiB, as vec4, WebGPU's guaranteed
//       minimum) with neighbouring threads on neighbouring addresses, read back four vec4 per
//       64 multiply-adds;
//     mlp_hidden_rows: one thread per tree and LANE_COLS = 16 units, no workgroup memory: every
//       thread of a workgroup reads the same weight (a broadcast) and its own tree's h1 (adjacent
//       to its neighbours'), which is what a software adapter (SIMD lanes over trees) runs fastest;
//   mlp_heads:  logits = Wp h2 + bp, V = wv . h2 + bv, pi = softmax(logits), one thread per
//               tree, written as evaluate.wgsl's store_heads does (eval_prior [B, A],
//               eval_value [B]).
//
// Every sum runs over its inputs in index order starting from 0 and adds the bias last, as the
// per-tree kernels do, so on an adapter that does not fuse a*b+c the values are theirs bit for
// bit. Rows of trees with leaf_eval = 0 are computed (a branch per row costs more than the work)
// but never stored in eval_prior / eval_value.

const GEMM_TILE: u32 = 64u;
const GEMM_K: u32 = 32u;
const GEMM_THREADS: u32 = 64u;

@compute @workgroup_size(WORKGROUP)
fn mlp_input(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = tree_index(gid, nwg); // over [h, B]
    let h = P.hidden;
    if i >= P.b * h {
        return;
    }
    let j = i / P.b;
    let t = i % P.b;
    let o = P.o;
    let m = mlp_offsets();
    var acc = 0.0;
    for (var k = 0u; k < o; k++) {
        acc += weights[m.w1 + j * o + k] * leaf_obs[t * o + k];
    }
    mlp_h1[i] = activate(acc + weights[m.b1 + j]);
}

// [GEMM_K, GEMM_TILE / 4] vec4: h1[k0 + k, row0 + r] at [k * 16 + r / 4][r % 4] (16 = GEMM_TILE / 4)
var<workgroup> gemm_a: array<vec4<f32>, 512>;
// [GEMM_K, GEMM_TILE / 4] vec4: W2[col0 + c, k0 + k] at [k * 16 + c / 4][c % 4]
var<workgroup> gemm_b: array<vec4<f32>, 512>;

@compute @workgroup_size(GEMM_THREADS)
fn mlp_hidden_tiled(@builtin(workgroup_id) wid: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let h = P.hidden;
    let b = P.b;
    let row_tiles = (b + GEMM_TILE - 1u) / GEMM_TILE;
    let tile = workgroup_index(wid, nwg);
    let row0 = (tile % row_tiles) * GEMM_TILE;
    let col0 = (tile / row_tiles) * GEMM_TILE;
    if col0 >= h {
        return; // the whole workgroup (col0 is uniform)
    }
    let m = mlp_offsets();
    let tr = lid % 8u; // this thread's trees: row0 + 8 tr + 0..7
    let tc = lid / 8u; // this thread's units: col0 + 8 tc + 0..7
    // acc[2 j + q]: unit 8 tc + j, trees 8 tr + 4 q + 0..3
    var acc: array<vec4<f32>, 16>;
    for (var k0 = 0u; k0 < h; k0 += GEMM_K) {
        for (var e = 0u; e < GEMM_K * GEMM_TILE / GEMM_THREADS; e++) {
            let idx = lid + e * GEMM_THREADS;
            // h1's block [GEMM_K units, 64 trees], trees fastest (adjacent in h1)
            let ka = idx / GEMM_TILE;
            let r = idx % GEMM_TILE;
            var va = 0.0;
            if k0 + ka < h && row0 + r < b {
                va = mlp_h1[(k0 + ka) * b + row0 + r];
            }
            gemm_a[ka * 16u + r / 4u][r % 4u] = va;
            // W2's block [64 units, GEMM_K inputs], inputs fastest (adjacent in W2)
            let kb = idx % GEMM_K;
            let c = idx / GEMM_K;
            var vb = 0.0;
            if k0 + kb < h && col0 + c < h {
                vb = weights[m.w2 + (col0 + c) * h + k0 + kb];
            }
            gemm_b[kb * 16u + c / 4u][c % 4u] = vb;
        }
        workgroupBarrier();
        // Four vec4 reads of workgroup memory per step (8 trees' h1, 8 units' W2) for 64
        // multiply-adds.
        for (var k = 0u; k < GEMM_K; k++) {
            let x0 = gemm_a[k * 16u + 2u * tr];
            let x1 = gemm_a[k * 16u + 2u * tr + 1u];
            let w0 = gemm_b[k * 16u + 2u * tc];
            let w1 = gemm_b[k * 16u + 2u * tc + 1u];
            for (var j = 0u; j < 4u; j++) {
                acc[2u * j] += w0[j] * x0;
                acc[2u * j + 1u] += w0[j] * x1;
                acc[8u + 2u * j] += w1[j] * x0;
                acc[9u + 2u * j] += w1[j] * x1;
            }
        }
        workgroupBarrier();
    }
    for (var j = 0u; j < 8u; j++) {
        let c = col0 + 8u * tc + j;
        if c >= h {
            break;
        }
        for (var i = 0u; i < 8u; i++) {
            let r = row0 + 8u * tr + i;
            if r < b {
                mlp_h2[c * b + r] = activate(acc[2u * j + i / 4u][i % 4u] + weights[m.b2 + c]);
            }
        }
    }
}

const LANE_COLS: u32 = 16u;

@compute @workgroup_size(WORKGROUP)
fn mlp_hidden_rows(@builtin(workgroup_id) wid: vec3<u32>,
                   @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let h = P.hidden;
    let b = P.b;
    let row_tiles = (b + WORKGROUP - 1u) / WORKGROUP;
    let tile = workgroup_index(wid, nwg);
    let t = (tile % row_tiles) * WORKGROUP + lid;
    let col0 = (tile / row_tiles) * LANE_COLS;
    if col0 >= h || t >= b {
        return;
    }
    let m = mlp_offsets();
    let cols = min(LANE_COLS, h - col0);
    var acc: array<f32, LANE_COLS>;
    for (var k = 0u; k < h; k++) {
        let x = mlp_h1[k * b + t];
        for (var c = 0u; c < LANE_COLS; c++) {
            acc[c] += weights[m.w2 + min(col0 + c, h - 1u) * h + k] * x;
        }
    }
    for (var c = 0u; c < cols; c++) {
        mlp_h2[(col0 + c) * b + t] = activate(acc[c] + weights[m.b2 + col0 + c]);
    }
}

@compute @workgroup_size(WORKGROUP)
fn mlp_heads(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    if t < P.b {
        mlp_heads_tree(t);
    }
}

// The heads of tree t (t < P.b) from mlp_h2; also the first step of simulate.wgsl's
// wave_step_heads.
fn mlp_heads_tree(t: u32) {
    if trees[t].leaf_eval == 0u {
        return;
    }
    let h = P.hidden;
    let a = P.a;
    let m = mlp_offsets();
    var heads: array<f32, MLP_OUTPUTS_MAX>; // A logits, then the value; biases added by store_heads
    for (var j = 0u; j < h; j++) {
        let u = mlp_h2[j * P.b + t];
        for (var q = 0u; q < a; q++) {
            heads[q] += weights[m.wp + q * h + j] * u;
        }
        heads[a] += weights[m.wv + j] * u;
    }
    store_heads(t, heads, m.bp, m.bv);
}
