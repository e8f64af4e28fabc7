// mlp_lanes.wgsl: the MLP's hidden layer (mlp.wgsl's second pass) for a software adapter:
//
//   mlp_hidden_lanes: h2[c, t] = act(sum_k W2[c, k] h1[k, t] + b2[c])   c in col0 .. col0 + 15
//
// one thread per tree t, LANE_UNITS = 16 units per dispatch, col0 in the immediates (h / 16
// dispatches); h1 and h2 are [h, B] as in mlp.wgsl, whose input and heads passes run around it.
// The sum along k is written out for the network's width: LANES_H and the offsets of W2 and b2
// in `weights` are constants injected from Rust (`layout::lanes_constants`), and the k steps are
// nested function calls (lanes_k256 .. lanes_k1) that the driver inlines, so the compiled kernel
// has no loop and no branch before its stores.
//
// Why (docs/performance.md, "The GPU backend on the software adapter"): llvmpipe runs 8
// invocations as the lanes of one SIMD vector, and loads an address that is the same in every
// lane as one scalar only when the address is built from constants and immediates and the load
// is outside all control flow; every other load is a loop over the 8 lanes. Here every weight's
// address is such a constant (a broadcast, once per 8 trees), and the only lane-by-lane load is
// the tree's own h1[k, t], once per 16 multiply-adds. On a hardware GPU the tiled GEMM of
// mlp.wgsl is the kernel to use.
//
// The sum runs over k in index order from 0 and adds the bias last, as every other MLP kernel
// does, so on an adapter that does not fuse a*b+c the values are theirs bit for bit.

const LANE_UNITS: u32 = 16u;

struct LanesBlock {
    col0: u32,
}
var<immediate> L: LanesBlock;

// Outputs col0 + 4 i + 0..3 in a_i.
struct LanesAcc {
    a0: vec4<f32>,
    a1: vec4<f32>,
    a2: vec4<f32>,
    a3: vec4<f32>,
}

// W2[c, k] for unit c = col0 + q (clamped to the last unit; those past it are never stored).
fn lanes_w(q: u32, k: u32) -> f32 {
    return weights[LANES_W2 + min(L.col0 + q, LANES_H - 1u) * LANES_H + k];
}

// One step along k: acc[q] += W2[col0 + q, k] h1[k, t] for the 16 units.
fn lanes_k1(acc: LanesAcc, t: u32, k: u32) -> LanesAcc {
    let x = mlp_h1[k * P.b + t];
    var r = acc;
    r.a0 += vec4(lanes_w(0u, k), lanes_w(1u, k), lanes_w(2u, k), lanes_w(3u, k)) * x;
    r.a1 += vec4(lanes_w(4u, k), lanes_w(5u, k), lanes_w(6u, k), lanes_w(7u, k)) * x;
    r.a2 += vec4(lanes_w(8u, k), lanes_w(9u, k), lanes_w(10u, k), lanes_w(11u, k)) * x;
    r.a3 += vec4(lanes_w(12u, k), lanes_w(13u, k), lanes_w(14u, k), lanes_w(15u, k)) * x;
    return r;
}

// lanes_kN: N steps from k, in order.
fn lanes_k2(acc: LanesAcc, t: u32, k: u32) -> LanesAcc {
    return lanes_k1(lanes_k1(acc, t, k), t, k + 1u);
}
fn lanes_k4(acc: LanesAcc, t: u32, k: u32) -> LanesAcc {
    return lanes_k2(lanes_k2(acc, t, k), t, k + 2u);
}
fn lanes_k8(acc: LanesAcc, t: u32, k: u32) -> LanesAcc {
    return lanes_k4(lanes_k4(acc, t, k), t, k + 4u);
}
fn lanes_k16(acc: LanesAcc, t: u32, k: u32) -> LanesAcc {
    return lanes_k8(lanes_k8(acc, t, k), t, k + 8u);
}
fn lanes_k32(acc: LanesAcc, t: u32, k: u32) -> LanesAcc {
    return lanes_k16(lanes_k16(acc, t, k), t, k + 16u);
}
fn lanes_k64(acc: LanesAcc, t: u32, k: u32) -> LanesAcc {
    return lanes_k32(lanes_k32(acc, t, k), t, k + 32u);
}
fn lanes_k128(acc: LanesAcc, t: u32, k: u32) -> LanesAcc {
    return lanes_k64(lanes_k64(acc, t, k), t, k + 64u);
}
fn lanes_k256(acc: LanesAcc, t: u32, k: u32) -> LanesAcc {
    return lanes_k128(lanes_k128(acc, t, k), t, k + 128u);
}

// The whole sum along k < n (n = LANES_H <= 511, a constant) for tree t: n as a sum of powers of
// two, the largest first; each `if` is on a constant, so the compiler keeps the calls it needs and
// drops the rest. (It inlines every call before it drops any, so each step written here costs
// compile time at every h: a lanes_k512 made every compile about 2 s longer.)
fn lanes_sum(t: u32, n: u32) -> LanesAcc {
    var acc: LanesAcc;
    var k = 0u;
    if (n & 256u) != 0u { acc = lanes_k256(acc, t, k); k += 256u; }
    if (n & 128u) != 0u { acc = lanes_k128(acc, t, k); k += 128u; }
    if (n & 64u) != 0u { acc = lanes_k64(acc, t, k); k += 64u; }
    if (n & 32u) != 0u { acc = lanes_k32(acc, t, k); k += 32u; }
    if (n & 16u) != 0u { acc = lanes_k16(acc, t, k); k += 16u; }
    if (n & 8u) != 0u { acc = lanes_k8(acc, t, k); k += 8u; }
    if (n & 4u) != 0u { acc = lanes_k4(acc, t, k); k += 4u; }
    if (n & 2u) != 0u { acc = lanes_k2(acc, t, k); k += 2u; }
    if (n & 1u) != 0u { acc = lanes_k1(acc, t, k); }
    return acc;
}

@compute @workgroup_size(WORKGROUP)
fn mlp_hidden_lanes(@builtin(global_invocation_id) gid: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = tree_index(gid, nwg);
    // Threads past the last tree read its row (an early return would be a branch before the
    // loads) and store nothing.
    let acc = lanes_sum(min(t, P.b - 1u), LANES_H);
    if t >= P.b {
        return;
    }
    let out = array<vec4<f32>, 4>(acc.a0, acc.a1, acc.a2, acc.a3);
    for (var q = 0u; q < LANE_UNITS; q++) {
        let c = L.col0 + q;
        if c < LANES_H {
            mlp_h2[c * P.b + t] = activate(out[q / 4u][q % 4u] + weights[LANES_B2 + c]);
        }
    }
}
