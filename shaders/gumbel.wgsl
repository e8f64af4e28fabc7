// gumbel.wgsl: the Gumbel tree policy, the device twin of `grove::search::gumbel` operation for
// operation (same constants, same order of additions), so the software adapter computes the same
// bits as the CPU executor.
//
// At node g (global index node_at(t, node)), edges e = edge_at(g, k):
//   completed Q: Q(a) where n(a) > 0, else
//     v_mix = (V(s) + sum n * (sum_{visited} pi Q / sum_{visited} pi)) / (1 + sum n);
//   sigma(a) = (c_visit + max n) * c_scale * (q_hat(a) - min q_hat) / max(max q_hat - min q_hat, 1e-8);
//   pi'(a) = pi(a) exp(sigma(a) - max sigma) / sum_b pi(b) exp(sigma(b) - max sigma), max sigma
//   being sigma of the largest completed value;
//   below the root: argmax_a pi'(a) - n(a) / (1 + sum n) (eq. 14);
//   at the root: Sequential Halving, candidates whose visits in this phase equal
//   considered_visit(m, n, i), ranked by g(a) + ln pi(a) + sigma(a).
// root_noise[t, 0..A) holds g (from the host), root_noise[t, A..2A) the root's visit counts when
// the phase began (as f32; `summary.wgsl` begin and `backup.wgsl` end_of_phase write them).

const F32_MIN_POSITIVE: f32 = 1.17549435e-38f;
const F32_INF_BITS: u32 = 0x7f800000u;

// Cephes expf (`search::gumbel::exp`): 0 below -80, +inf above 88.37626.
fn gumbel_exp(x: f32) -> f32 {
    if x < -80.0f {
        return 0.0;
    }
    if x > 88.37626f {
        return bitcast<f32>(F32_INF_BITS);
    }
    let n = floor(1.442695f * x + 0.5f);
    var r = x - n * 0.693359375f;
    r = r - n * -2.1219444e-4f;
    let z = r * r;
    // h z + (r + 1), as the host writes it (llvmpipe reassociates (h z + r) + 1 into this form).
    let h = ((((1.9875691e-4f * r + 1.3982e-3f) * r + 8.333452e-3f) * r + 4.1665796e-2f) * r
        + 0.16666665f) * r + 0.5f;
    let poly = h * z + (r + 1.0f);
    return poly * bitcast<f32>(u32(i32(n) + 127) << 23u);
}

// Cephes logf (`search::gumbel::ln`) for positive normal x.
fn gumbel_ln(x_in: f32) -> f32 {
    let inf = bitcast<f32>(F32_INF_BITS);
    if x_in <= 0.0 {
        return -inf;
    }
    if x_in >= inf {
        return x_in;
    }
    let bits = bitcast<u32>(max(x_in, F32_MIN_POSITIVE));
    var e = i32((bits >> 23u) & 0xffu) - 126;
    var m = bitcast<f32>((bits & 0x007fffffu) | 0x3f000000u);
    if m < 0.70710677f {
        e -= 1;
        m = m + m - 1.0f;
    } else {
        m -= 1.0f;
    }
    let z = m * m;
    var y = ((((((((7.0376836e-2f * m - 0.1151461f) * m + 0.11676998f) * m - 0.12420141f) * m
        + 0.14249323f) * m - 0.16668057f) * m + 0.20000715f) * m - 0.24999994f) * m
        + 0.3333333f) * m * z;
    let fe = f32(e);
    y = y + -2.1219444e-4f * fe;
    y = y - 0.5f * z;
    return (m + y) + 0.693359375f * fe;
}

// `search::gumbel::logit`.
fn gumbel_logit(p: f32) -> f32 {
    return gumbel_ln(max(p, F32_MIN_POSITIVE));
}

// `search::gumbel::considered_visit` (the loop ends within 64 rounds for any m < 2^32).
fn considered_visit(m: u32, n: u32, i: u32) -> u32 {
    if m <= 1u {
        return i;
    }
    let log2m = 32u - countLeadingZeros(m - 1u);
    var k = m;
    var base = 0u;
    var start = 0u;
    for (var round = 0u; round < 64u; round++) {
        let extra = max(n / (log2m * k), 1u);
        let len = extra * k;
        if i < start + len {
            return base + (i - start) / k;
        }
        start += len;
        base += extra;
        k = max(k / 2u, 2u);
    }
    return base;
}

// `search::gumbel::Completed`.
struct Completed {
    v_mix: f32,
    lo: f32,
    hi: f32,
    top: f32,
    width: f32,
    scale: f32,
    visits: u32,
}

// Q(s, a) of edge e, 0 where unvisited (`search::policy::gumbel_edge`).
fn edge_q(e: u32) -> f32 {
    let n = edge_visits[e];
    if n > 0u {
        return edge_value_sum[e] / f32(n);
    }
    return 0.0;
}

fn completed_of(g: u32) -> Completed {
    var n_sum = 0u;
    var n_max = 0u;
    var p_sum = 0.0f;
    var pq_sum = 0.0f;
    for (var k = 0u; k < P.a; k++) {
        let e = edge_at(g, k);
        let n = edge_visits[e];
        if n > 0u {
            let pk = max(prior[e], F32_MIN_POSITIVE);
            n_sum += n;
            n_max = max(n_max, n);
            p_sum += pk;
            pq_sum += pk * edge_q(e);
        }
    }
    var weighted = 0.0f;
    if n_sum > 0u {
        weighted = pq_sum / p_sum;
    }
    let v_mix = (raw_value[g] + f32(n_sum) * weighted) / (f32(n_sum) + 1.0f);
    var lo = P.inf;
    var hi = -P.inf;
    var top = -P.inf;
    for (var k = 0u; k < P.a; k++) {
        let e = edge_at(g, k);
        var q = v_mix;
        if edge_visits[e] > 0u {
            q = edge_q(e);
        }
        lo = min(lo, q);
        hi = max(hi, q);
        if prior[e] > 0.0 {
            top = max(top, q);
        }
    }
    if top == -P.inf {
        top = hi;
    }
    return Completed(v_mix, lo, hi, top, max(hi - lo, 1e-8f), (P.c_visit + f32(n_max)) * P.c_scale, 1u + n_sum);
}

fn gumbel_rescaled(c: Completed, q: f32) -> f32 {
    return c.scale * ((q - c.lo) / c.width);
}

fn gumbel_sigma(c: Completed, e: u32) -> f32 {
    var q = c.v_mix;
    if edge_visits[e] > 0u {
        q = edge_q(e);
    }
    return gumbel_rescaled(c, q);
}

// pi(a) exp(sigma(a) - max sigma), max sigma = sigma of the largest completed value of an edge
// with a prior (`Completed::weight`); 0 for an edge without prior (illegal), whose exp may
// overflow in a lost position (0 * inf is NaN).
fn gumbel_weight(c: Completed, e: u32) -> f32 {
    if !(prior[e] > 0.0) {
        return 0.0;
    }
    return prior[e] * gumbel_exp(gumbel_sigma(c, e) - gumbel_rescaled(c, c.top));
}

// Eq. 14 below the root (`search::gumbel::interior_choice`).
fn gumbel_interior(g: u32) -> u32 {
    let c = completed_of(g);
    var sum = 0.0f;
    for (var k = 0u; k < P.a; k++) {
        sum = sum + gumbel_weight(c, edge_at(g, k));
    }
    let total = f32(c.visits);
    var best = 0u;
    var best_score = -bitcast<f32>(F32_INF_BITS);
    for (var k = 0u; k < P.a; k++) {
        let e = edge_at(g, k);
        var pi = 0.0f;
        if sum > 0.0 {
            pi = gumbel_weight(c, e) / sum;
        }
        let score = pi - f32(edge_visits[e]) / total;
        if edge_legal(e) && score > best_score {
            best = k;
            best_score = score;
        }
    }
    return best;
}

// Sequential Halving at the root of tree t (`search::gumbel::root_choice`), at simulation `i` of
// a phase of `n`.
fn gumbel_root(t: u32, g: u32, i: u32, n: u32) -> u32 {
    let c = completed_of(g);
    let row = t * 2u * P.a;
    var legal = 0u;
    for (var k = 0u; k < P.a; k++) {
        if edge_legal(edge_at(g, k)) {
            legal += 1u;
        }
    }
    let wanted_first = considered_visit(min(P.gumbel_m, legal), n, i);
    var most = 0u;
    var any = false;
    for (var k = 0u; k < P.a; k++) {
        if !edge_legal(edge_at(g, k)) {
            continue;
        }
        let v = edge_visits[edge_at(g, k)] - min(u32(root_noise[row + P.a + k]), edge_visits[edge_at(g, k)]);
        most = max(most, v);
        any = any || v == wanted_first;
    }
    var wanted = most;
    if any {
        wanted = wanted_first;
    }
    var best = 0u;
    var best_score = 0.0f;
    var found = false;
    for (var k = 0u; k < P.a; k++) {
        let e = edge_at(g, k);
        let v = edge_visits[e] - min(u32(root_noise[row + P.a + k]), edge_visits[e]);
        if v != wanted || !edge_legal(e) {
            continue;
        }
        let score = root_noise[row + k] + gumbel_logit(prior[e]) + gumbel_sigma(c, e);
        if !found || score > best_score {
            best = k;
            best_score = score;
            found = true;
        }
    }
    return best;
}
