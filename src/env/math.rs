//! Math kernels for the batched dynamics: a branch-free `sin_cos` that LLVM can vectorize, and the
//! angle wrapping and clipping rules of Gymnasium.
//!
//! Why not `f32::sin_cos`: std calls libm, one scalar call per value, so a loop that uses it never
//! vectorizes, and libm's last bit differs between platforms. [`sin_cos`] is plain IEEE arithmetic
//! (add, multiply, round-to-nearest, bit operations), so it gives the same bits on every x86 and ARM
//! build, scalar or vectorized, and a WGSL port can follow it operation by operation.
//!
//! Method (Cephes `sinf`/`cosf`, S. L. Moshier):
//! 1. Range reduction: `q = round(x * 2/pi)` (ties to even, by the 1.5 * 2^23 "magic number" add,
//!    which also leaves `q mod 4` in the low bits of the sum), then `r = x - q * pi/2` with pi/2
//!    split into three f32 parts (Cody and Waite). The first part has 8 significant bits, so
//!    `q * PIO2_1` is exact for |q| < 2^16 and the first subtraction loses nothing.
//! 2. On `r` in [-pi/4, pi/4]: degree-7 odd (sin) and degree-8 even (cos) minimax polynomials.
//! 3. The quadrant `q mod 4` swaps the two results and flips their signs, with integer masks and
//!    XORs on the bit patterns, not branches or selects.
//!
//! Accuracy: max abs error below 2e-7 for |x| <= 100 (the unit tests check a dense grid against
//! f64), and below 5e-7 up to |x| = 10^4. The reduction is valid while |x| * 2/pi < 2^22 (|x| below
//! about 6.5e6); beyond that the result is meaningless (it may be large or infinite), never a panic.
//! NaN and +-inf give NaN. The environments only pass angles of a few radians.

// The constants are Cephes' decimal expansions, kept as published (each rounds to the intended f32).
#![allow(clippy::excessive_precision)]

use std::f32::consts::PI;

/// 2/pi, rounded to f32.
const FRAC_2_PI: f32 = std::f32::consts::FRAC_2_PI;
/// 1.5 * 2^23: adding it to a float of magnitude below 2^22 rounds that float to an integer (ties to
/// even), and the integer sits in the low mantissa bits of the sum.
const ROUND_MAGIC: f32 = 12_582_912.0;
/// pi/2 = PIO2_1 + PIO2_2 + PIO2_3 (Cody-Waite). PIO2_1 = 201/128 has 8 significant bits.
const PIO2_1: f32 = 1.570_312_5;
const PIO2_2: f32 = 4.837_512_969_970_703_125e-4;
const PIO2_3: f32 = 7.549_789_954_891_882_16e-8;

/// sin(r) = r + r^3 * (S1 + S2 r^2 + S3 r^4) on [-pi/4, pi/4] (Cephes sinf).
const S1: f32 = -1.666_665_461_1e-1;
const S2: f32 = 8.332_160_873_6e-3;
const S3: f32 = -1.951_529_589_1e-4;
/// cos(r) = 1 - r^2/2 + r^4 * (C1 + C2 r^2 + C3 r^4) on [-pi/4, pi/4] (Cephes cosf).
const C1: f32 = 4.166_664_568_298_827e-2;
const C2: f32 = -1.388_731_625_493_765e-3;
const C3: f32 = 2.443_315_711_809_948e-5;

/// `(sin x, cos x)`, branch-free and vectorizable; max abs error below 2e-7 for |x| <= 100.
#[inline(always)]
pub fn sin_cos(x: f32) -> (f32, f32) {
    sin_cos_with::<true>(x)
}

/// [`sin_cos`] with every multiply-add unfused ([`mad`]): the bits a device that does not fuse
/// (Mesa llvmpipe) computes from `shaders/envs/math.wgsl`.
#[inline(always)]
pub fn sin_cos_unfused(x: f32) -> (f32, f32) {
    sin_cos_with::<false>(x)
}

#[inline(always)]
fn sin_cos_with<const FUSED: bool>(x: f32) -> (f32, f32) {
    let fma = |a: f32, b: f32, c: f32| if FUSED { fma(a, b, c) } else { mad(a, b, c) };
    // Quadrant: t = round(x * 2/pi) + 1.5 * 2^23; its low bits are round(x * 2/pi) mod 2^22.
    let t = fma(x, FRAC_2_PI, ROUND_MAGIC);
    let q = t - ROUND_MAGIC;
    let quadrant = t.to_bits();
    // Cody-Waite reduction to r in [-pi/4, pi/4] (plus rounding).
    let r = fma(-q, PIO2_3, fma(-q, PIO2_2, fma(-q, PIO2_1, x)));
    let z = r * r;
    let sin_r = fma(fma(fma(S3, z, S2), z, S1) * z, r, r);
    let cos_r = fma(fma(fma(C3, z, C2), z, C1) * z, z, fma(-0.5, z, 1.0));
    // Odd quadrants swap sin and cos; quadrants 2, 3 negate sin; quadrants 1, 2 negate cos.
    let swap = 0u32.wrapping_sub(quadrant & 1);
    let (sb, cb) = (sin_r.to_bits(), cos_r.to_bits());
    let sin_bits = ((sb & !swap) | (cb & swap)) ^ ((quadrant & 2) << 30);
    let cos_bits = ((cb & !swap) | (sb & swap)) ^ ((quadrant.wrapping_add(1) & 2) << 30);
    (f32::from_bits(sin_bits), f32::from_bits(cos_bits))
}

/// `a * b + c`: fused (one rounding) where the target has FMA (x86-64 with `fma`, every aarch64),
/// else a multiply and an add. The kernels use it where Gymnasium writes `a * b + c`; the two forms
/// differ by at most an ulp, and a build always gives the same bits, scalar or vectorized.
#[inline(always)]
pub fn fma(a: f32, b: f32, c: f32) -> f32 {
    if cfg!(any(target_feature = "fma", target_arch = "aarch64")) {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `a * b + c` with two roundings, never fused: for kernels whose GPU twin must give the same bits
/// on a device that does not fuse `fma` (llvmpipe computes WGSL `fma` as a multiply and an add).
#[inline(always)]
pub fn mad(a: f32, b: f32, c: f32) -> f32 {
    a * b + c
}

/// sin x, as [`sin_cos`] (the unused half is dropped when inlined).
#[inline(always)]
pub fn sin(x: f32) -> f32 {
    sin_cos(x).0
}

/// cos x, as [`sin_cos`].
#[inline(always)]
pub fn cos(x: f32) -> f32 {
    sin_cos(x).1
}

/// Gymnasium's `wrap(x, -pi, pi)` (acrobot.py): `while x > pi: x -= 2pi; while x < -pi: x += 2pi`.
///
/// In f32, "pi" is `std::f32::consts::PI` (the f32 nearest pi), and exactly that value is not wrapped,
/// as Gymnasium does not wrap exactly +pi. Non-finite input is returned unchanged, and |x| > 2^12 pi is
/// first reduced by a multiple of 2 pi, so that the loops always end (Gymnasium's would spin forever
/// on +-inf).
#[inline]
pub fn wrap_angle(mut x: f32) -> f32 {
    const TAU: f32 = 2.0 * PI;
    if !x.is_finite() {
        return x;
    }
    if x.abs() > 4096.0 * PI {
        x = (x as f64).rem_euclid(std::f64::consts::TAU) as f32;
    }
    while x > PI {
        x -= TAU;
    }
    while x < -PI {
        x += TAU;
    }
    x
}

/// One unrolled iteration of each loop of [`wrap_angle`], as selects that vectorize. Applying it and
/// then [`wrap_angle`] gives exactly [`wrap_angle`]'s result (the same subtractions in the same order);
/// after this step, `wrap_angle` almost never has work left, so its loops stay cheap.
#[inline(always)]
pub fn wrap_angle_step(x: f32) -> f32 {
    const TAU: f32 = 2.0 * PI;
    let x = if x > PI { x - TAU } else { x };
    if x < -PI { x + TAU } else { x }
}

/// `min(max(x, lo), hi)` as Python's `bound` in acrobot.py and `np.clip` for in-range bounds.
#[inline(always)]
pub fn clip(x: f32, lo: f32, hi: f32) -> f32 {
    x.max(lo).min(hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_error_on(xs: impl Iterator<Item = f32>) -> (f64, f32) {
        let mut worst = (0.0f64, 0.0f32);
        for x in xs {
            let (s, c) = sin_cos(x);
            let (es, ec) = (x as f64).sin_cos();
            let e = (s as f64 - es).abs().max((c as f64 - ec).abs());
            if e > worst.0 || e.is_nan() {
                worst = (e, x);
            }
        }
        worst
    }

    #[test]
    fn sin_cos_dense_grid_to_100() {
        // 4 million evenly spaced points in [-100, 100].
        let n = 4_000_000;
        let (err, at) = max_error_on((0..=n).map(|i| -100.0 + 200.0 * (i as f32 / n as f32)));
        eprintln!("max abs error {err:e} at x = {at}");
        assert!(err <= 2e-7, "max abs error {err:e} at x = {at}");
    }

    #[test]
    fn sin_cos_every_f32_near_zero_and_quadrant_edges() {
        // Every f32 in [-2, 2] with step 2^-20, and a few thousand ulps around each k * pi/4.
        let dense = (-(2i32 << 20)..=(2i32 << 20)).map(|i| i as f32 / (1u32 << 20) as f32);
        let (err, at) = max_error_on(dense);
        eprintln!("max abs error {err:e} at x = {at}");
        assert!(err <= 2e-7, "max abs error {err:e} at x = {at}");
        let edges = (-128i32..=128).flat_map(|k| {
            let c = (k as f64 * std::f64::consts::FRAC_PI_4) as f32;
            let bits = c.to_bits() as i64;
            (-2000i64..=2000).map(move |d| f32::from_bits((bits + d).max(0) as u32))
        });
        let (err, at) = max_error_on(edges.filter(|x| x.abs() <= 100.0));
        eprintln!("max abs error {err:e} at x = {at}");
        assert!(err <= 2e-7, "max abs error {err:e} at x = {at}");
    }

    #[test]
    fn sin_cos_small_values_and_signs() {
        for x in [0.0f32, -0.0, 1e-30, -1e-30, 1e-8, -1e-8] {
            let (s, c) = sin_cos(x);
            assert_eq!(s, x, "sin({x})");
            assert_eq!(c, 1.0, "cos({x})");
        }
        assert_eq!(sin(0.5), sin_cos(0.5).0);
        assert_eq!(cos(0.5), sin_cos(0.5).1);
        // Odd and even symmetry hold exactly (round-to-even of q is symmetric).
        for i in 0..10_000 {
            let x = i as f32 * 0.0137;
            let (s, c) = sin_cos(x);
            let (sn, cn) = sin_cos(-x);
            assert_eq!(s, -sn);
            assert_eq!(c, cn);
        }
    }

    #[test]
    fn sin_cos_large_and_non_finite_inputs_do_not_blow_up() {
        for x in [1e4f32, -3.3e4, 1e6, 4.1e6] {
            let (s, c) = sin_cos(x);
            assert!(
                s.abs() <= 1.0 + 1e-6 && c.abs() <= 1.0 + 1e-6,
                "x = {x}: {s} {c}"
            );
        }
        for x in [-1e7f32, 1e20, f32::MAX] {
            let _ = sin_cos(x); // meaningless but no panic
        }
        let (err, at) = max_error_on((0..100_000).map(|i| 100.0 + i as f32 * 0.0999));
        assert!(err <= 5e-7, "max abs error {err:e} at x = {at}");
        for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan());
        }
    }

    #[test]
    fn wrap_angle_matches_gymnasium_loops() {
        assert_eq!(wrap_angle(PI), PI, "exactly +pi is not wrapped");
        assert_eq!(wrap_angle(-PI), -PI);
        assert_eq!(wrap_angle(0.25), 0.25);
        let up = f32::from_bits(PI.to_bits() + 1);
        assert_eq!(wrap_angle(up), up - 2.0 * PI);
        assert_eq!(wrap_angle(7.0), 7.0 - 2.0 * PI);
        assert_eq!(wrap_angle(-10.0), -10.0 + 2.0 * PI + 2.0 * PI);
        for big in [1e9f32, -3e7, f32::MAX, f32::MIN] {
            let w = wrap_angle(big);
            assert!((-PI..=PI).contains(&w), "{big} -> {w}");
            if big.abs() < 1e10 {
                let d = (w as f64).cos() - (big as f64).cos();
                assert!(d.abs() < 1e-6, "{big} -> {w}");
            }
        }
        assert!(wrap_angle(f32::NAN).is_nan());
        assert_eq!(wrap_angle(f32::INFINITY), f32::INFINITY);
        for i in -2000..2000 {
            let x = i as f32 * 0.0173;
            let w = wrap_angle(x);
            assert!((-PI..=PI).contains(&w), "{x} -> {w}");
            assert_eq!(wrap_angle(wrap_angle_step(x)), w);
        }
    }

    #[test]
    fn clip_is_min_of_max() {
        assert_eq!(clip(5.0, -1.0, 1.0), 1.0);
        assert_eq!(clip(-5.0, -1.0, 1.0), -1.0);
        assert_eq!(clip(0.5, -1.0, 1.0), 0.5);
    }
}
