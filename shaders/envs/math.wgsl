// envs/math.wgsl: the WGSL twin of `grove::env::math`: Cephes sin/cos on [-pi/4, pi/4] after a
// Cody-Waite reduction by q = round(x 2/pi), the quadrant q mod 4 swapping and negating the two
// results. The polynomials and the three-part pi/2 are the Rust constants, bit for bit; the
// quadrant comes from WGSL `round` (ties to even) instead of the magic-number add, which a shader
// compiler may fold away. Max abs error about 2e-7 for |x| <= 100.

const FRAC_2_PI: f32 = 0.63661975;
const PIO2_1: f32 = 1.5703125;
const PIO2_2: f32 = 4.837513e-4;
const PIO2_3: f32 = 7.54979e-8;
const SC_S1: f32 = -0.16666655;
const SC_S2: f32 = 0.008332161;
const SC_S3: f32 = -0.00019515296;
const SC_C1: f32 = 0.041666646;
const SC_C2: f32 = -0.0013887316;
const SC_C3: f32 = 0.000024433157;
const F32_PI: f32 = 3.1415927;

// (sin x, cos x)
fn sin_cos(x: f32) -> vec2<f32> {
    let q = round(x * FRAC_2_PI);
    let quadrant = u32(i32(q)) & 3u;
    let r = fma(-q, PIO2_3, fma(-q, PIO2_2, fma(-q, PIO2_1, x)));
    let z = r * r;
    let sin_r = fma(fma(fma(SC_S3, z, SC_S2), z, SC_S1) * z, r, r);
    let cos_r = fma(fma(fma(SC_C3, z, SC_C2), z, SC_C1) * z, z, fma(-0.5, z, 1.0));
    let odd = (quadrant & 1u) == 1u;
    var s = select(sin_r, cos_r, odd);
    var c = select(cos_r, sin_r, odd);
    if (quadrant & 2u) != 0u {
        s = -s;
    }
    if ((quadrant + 1u) & 2u) != 0u {
        c = -c;
    }
    return vec2<f32>(s, c);
}

// Gymnasium's wrap(x, -pi, pi) for the few-radian angles the environments produce.
fn wrap_angle(x_in: f32) -> f32 {
    var x = x_in;
    for (var i = 0; i < 64 && x > F32_PI; i++) {
        x -= 2.0 * F32_PI;
    }
    for (var i = 0; i < 64 && x < -F32_PI; i++) {
        x += 2.0 * F32_PI;
    }
    return x;
}

fn clip(x: f32, lo: f32, hi: f32) -> f32 {
    return min(max(x, lo), hi);
}
