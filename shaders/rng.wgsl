// rng.wgsl: `grove::rng`'s counter-based hash in 32-bit WGSL, for random tie-breaks on the device.
// A u64 is vec2<u32>(low, high); every operation wraps as Rust's `wrapping_*` do.
//   bits(seed, stream, c) = mix64(base ^ c * 0x8cb92ba72f3d8dd7), base = rng::stream_base(seed,
//   stream) from the host (Tree.rng_lo/rng_hi); mix64 is SplitMix64's finalizer;
//   below(n) = ((bits >> 32) * n) >> 32 (Lemire), as `rng::below`.

// The full 64-bit product of two u32, from 16-bit halves.
fn rng_mul_wide(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    return vec2<u32>((p00 & 0xffffu) | (mid << 16u), p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u));
}

// a * b mod 2^64.
fn rng_mul64(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let w = rng_mul_wide(a.x, b.x);
    return vec2<u32>(w.x, w.y + a.x * b.y + a.y * b.x);
}

// x >> r for 0 < r < 32.
fn rng_shr64(x: vec2<u32>, r: u32) -> vec2<u32> {
    return vec2<u32>((x.x >> r) | (x.y << (32u - r)), x.y >> r);
}

// x << r for 0 < r < 32.
fn rng_shl64(x: vec2<u32>, r: u32) -> vec2<u32> {
    return vec2<u32>(x.x << r, (x.y << r) | (x.x >> (32u - r)));
}

// x + y mod 2^64.
fn rng_add64(x: vec2<u32>, y: vec2<u32>) -> vec2<u32> {
    let lo = x.x + y.x;
    return vec2<u32>(lo, x.y + y.y + select(0u, 1u, lo < x.x));
}

fn rng_mix64(x: vec2<u32>) -> vec2<u32> {
    var z = x;
    z = rng_mul64(z ^ rng_shr64(z, 30u), vec2<u32>(0x1ce4e5b9u, 0xbf58476du));
    z = rng_mul64(z ^ rng_shr64(z, 27u), vec2<u32>(0x133111ebu, 0x94d049bbu));
    return z ^ rng_shr64(z, 31u);
}

// rng::below(seed, key, counter, n) for tree t, with `base` = rng::stream_base(seed, key).
fn rng_below(base: vec2<u32>, counter: vec2<u32>, n: u32) -> u32 {
    let bits = rng_mix64(base ^ rng_mul64(counter, vec2<u32>(0x2f3d8dd7u, 0x8cb92ba7u)));
    return rng_mul_wide(bits.y, n).y;
}
