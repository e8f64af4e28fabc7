//! The MLP's inference forward on the CPU, fused and allocation-free: the leaves of a wave are cut
//! into chunks of at most [`CHUNK`] rows, spread over the rayon pool, and each chunk runs
//!
//! ```text
//! h1 = act(x W1^T + b1)              x [R, O], h1 [R, h]
//! h2 = act(h1 W2^T + b2)             h2 [R, h]
//! out = h2 [Wp; Wv]^T + [bp; bv]     out [R, A + 1]: A policy logits, then the value
//! priors = softmax(out[:, ..A])
//! ```
//!
//! with each product one `gemm` (the crate candle's own matmul calls) into a buffer prefilled with
//! the bias, and the activation applied in place with a branch-free exp that vectorizes. candle's
//! [`Mlp::forward`] computes the same function op by op and is this kernel's oracle
//! (`tests/train.rs`); the two differ only in summation order and the exp (within 1e-5).
//!
//! Why: candle's forward allocates a tensor per op, adds the bias in a second pass and applies ELU
//! with a scalar `expf` on one thread; at h = 256 that was most of a wave's time.

use super::chains::{Init, chain_matmul};
pub(super) use super::matrix::MatRef;
use super::mlp::{Activation, Mlp, MlpShape};
use crate::error::{Result, check_len};
use rayon::prelude::*;

/// Rows per chunk: two `[CHUNK, h]` activations at h = 256 take 256 KiB, inside a core's L2.
pub const CHUNK: usize = 128;

/// The weights in the layout the kernel reads, copied from the candle parameters.
#[derive(Clone, Debug, Default)]
struct Packed {
    /// `[O, h]` = W1^T, `[h]`
    w1t: Vec<f32>,
    b1: Vec<f32>,
    /// `[h, h]` = W2^T, `[h]`
    w2t: Vec<f32>,
    b2: Vec<f32>,
    /// `[h, A + 1]` = [Wp; Wv]^T, `[A + 1]`
    wht: Vec<f32>,
    bh: Vec<f32>,
}

/// Per-chunk activations, kept between calls so a wave allocates nothing.
#[derive(Clone, Debug, Default)]
struct Scratch {
    h1: Vec<f32>,
    h2: Vec<f32>,
    out: Vec<f32>,
}

/// The fused forward of one [`Mlp`], with the weights of one generation of it.
#[derive(Clone, Debug)]
pub struct FusedForward {
    shape: MlpShape,
    generation: u64,
    packed: Packed,
    scratch: Vec<Scratch>,
}

impl FusedForward {
    /// Packs the current weights of `net`.
    pub fn new(net: &Mlp) -> Result<Self> {
        let mut f = FusedForward {
            shape: net.shape(),
            generation: u64::MAX,
            packed: Packed::default(),
            scratch: Vec::new(),
        };
        f.refresh(net)?;
        Ok(f)
    }

    /// Re-packs the weights if `net` changed since the last call (training steps, `load`).
    pub fn refresh(&mut self, net: &Mlp) -> Result<()> {
        let generation = net.generation();
        if generation == self.generation && self.shape == net.shape() {
            return Ok(());
        }
        let MlpShape {
            obs: o,
            hidden: h,
            actions: a,
            ..
        } = net.shape();
        let p = net.flat_params()?;
        // p: [h, O] [h] [h, h] [h] [A, h] [A] [1, h] [1]
        let mut wht = vec![0.0; h * (a + 1)];
        for k in 0..h {
            for j in 0..a {
                wht[k * (a + 1) + j] = p[4][j * h + k];
            }
            wht[k * (a + 1) + a] = p[6][k];
        }
        let mut bh = p[5].clone();
        bh.push(p[7][0]);
        self.packed = Packed {
            w1t: transposed(&p[0], h, o),
            b1: p[1].clone(),
            w2t: transposed(&p[2], h, h),
            b2: p[3].clone(),
            wht,
            bh,
        };
        self.shape = net.shape();
        self.generation = generation;
        Ok(())
    }

    /// Priors `[L, A]` and values `[L]` for observations `[L, O]`, on the current rayon pool.
    pub fn forward(&mut self, obs: &[f32], priors: &mut [f32], values: &mut [f32]) -> Result<()> {
        self.run(obs, priors, values, true)
    }

    /// [`FusedForward::forward`] without the softmax: the A head outputs `[L, A]` as they are
    /// (a network whose first head is not a policy, e.g. MuZero's dynamics).
    pub fn forward_raw(&mut self, x: &[f32], heads: &mut [f32], last: &mut [f32]) -> Result<()> {
        self.run(x, heads, last, false)
    }

    fn run(
        &mut self,
        obs: &[f32],
        priors: &mut [f32],
        values: &mut [f32],
        policy: bool,
    ) -> Result<()> {
        let MlpShape {
            obs: o, actions: a, ..
        } = self.shape;
        let l = values.len();
        check_len(
            "MLP observations",
            || format!("[{l}, {o}]"),
            l * o,
            obs.len(),
        )?;
        check_len("MLP priors", || format!("[{l}, {a}]"), l * a, priors.len())?;
        if l == 0 {
            return Ok(());
        }
        let threads = rayon::current_num_threads().max(1);
        let rows = l.div_ceil(threads).clamp(16, CHUNK);
        let chunks = l.div_ceil(rows);
        if self.scratch.len() < chunks {
            self.scratch.resize(chunks, Scratch::default());
        }
        let (shape, packed) = (self.shape, &self.packed);
        let scratch = &mut self.scratch[..chunks];
        if chunks == 1 {
            chunk_forward(shape, packed, &mut scratch[0], obs, priors, values, policy);
            return Ok(());
        }
        obs.par_chunks(rows * o)
            .zip(priors.par_chunks_mut(rows * a))
            .zip(values.par_chunks_mut(rows))
            .zip(scratch.par_iter_mut())
            .for_each(|(((x, p), v), s)| chunk_forward(shape, packed, s, x, p, v, policy));
        Ok(())
    }
}

/// `t [cols, rows] = w [rows, cols]^T`: 8 x 8 tiles transposed in AVX registers where the CPU
/// has AVX, the edges (and other CPUs) element by element.
/// `[rows, cols]` -> a new `[cols, rows]`.
fn transposed(m: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = Vec::new();
    transpose_into(m, rows, cols, &mut t);
    t
}

pub(super) fn transpose_into(w: &[f32], rows: usize, cols: usize, t: &mut Vec<f32>) {
    t.resize(rows * cols, 0.0);
    assert!(w.len() == rows * cols);
    let (mut rt, mut ct) = (0, 0);
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        (rt, ct) = (rows / 8 * 8, cols / 8 * 8);
        // SAFETY: AVX is present; the tiles cover rows < rt <= rows, cols < ct <= cols of slices
        // of exactly rows * cols values (asserted above, resized).
        unsafe { transpose_tiles_avx(w, rows, cols, rt, ct, t) };
    }
    for r in 0..rows {
        let c_from = if r < rt { ct } else { 0 };
        for c in c_from..cols {
            t[c * rows + r] = w[r * cols + c];
        }
    }
}

/// The 8 x 8 tiles of rows `0..rt` and columns `0..ct` (multiples of 8) of [`transpose_into`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn transpose_tiles_avx(
    w: &[f32],
    rows: usize,
    cols: usize,
    rt: usize,
    ct: usize,
    t: &mut [f32],
) {
    use std::arch::x86_64::*;
    // Column tiles outside: the 8 rows of t being written fill up line by line.
    for c0 in (0..ct).step_by(8) {
        for r0 in (0..rt).step_by(8) {
            // SAFETY: r0 + 8 <= rows and c0 + 8 <= cols, so every row slice read and every
            // column slice written lies inside its matrix.
            unsafe {
                let ld = |k: usize| _mm256_loadu_ps(w.as_ptr().add((r0 + k) * cols + c0));
                let (r0v, r1, r2, r3, r4, r5, r6, r7) =
                    (ld(0), ld(1), ld(2), ld(3), ld(4), ld(5), ld(6), ld(7));
                let (t0, t1) = (_mm256_unpacklo_ps(r0v, r1), _mm256_unpackhi_ps(r0v, r1));
                let (t2, t3) = (_mm256_unpacklo_ps(r2, r3), _mm256_unpackhi_ps(r2, r3));
                let (t4, t5) = (_mm256_unpacklo_ps(r4, r5), _mm256_unpackhi_ps(r4, r5));
                let (t6, t7) = (_mm256_unpacklo_ps(r6, r7), _mm256_unpackhi_ps(r6, r7));
                let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                let out = [
                    _mm256_permute2f128_ps::<0x20>(s0, s4),
                    _mm256_permute2f128_ps::<0x20>(s1, s5),
                    _mm256_permute2f128_ps::<0x20>(s2, s6),
                    _mm256_permute2f128_ps::<0x20>(s3, s7),
                    _mm256_permute2f128_ps::<0x31>(s0, s4),
                    _mm256_permute2f128_ps::<0x31>(s1, s5),
                    _mm256_permute2f128_ps::<0x31>(s2, s6),
                    _mm256_permute2f128_ps::<0x31>(s3, s7),
                ];
                for (k, v) in out.into_iter().enumerate() {
                    _mm256_storeu_ps(t.as_mut_ptr().add((c0 + k) * rows + r0), v);
                }
            }
        }
    }
}

/// The forward of one chunk of `R = v.len()` rows.
fn chunk_forward(
    shape: MlpShape,
    w: &Packed,
    s: &mut Scratch,
    x: &[f32],
    priors: &mut [f32],
    values: &mut [f32],
    policy: bool,
) {
    let (o, h, a) = (shape.obs, shape.hidden, shape.actions);
    let r = values.len();
    s.h1.resize(r * h, 0.0);
    s.h2.resize(r * h, 0.0);
    s.out.resize(r * (a + 1), 0.0);
    let par = gemm::Parallelism::None;
    dense(
        &mut s.h1,
        MatRef::row_major(x, r, o),
        MatRef::row_major(&w.w1t, o, h),
        &w.b1,
        par,
    );
    activate(shape.activation, &mut s.h1);
    dense(
        &mut s.h2,
        MatRef::row_major(&s.h1, r, h),
        MatRef::row_major(&w.w2t, h, h),
        &w.b2,
        par,
    );
    activate(shape.activation, &mut s.h2);
    dense(
        &mut s.out,
        MatRef::row_major(&s.h2, r, h),
        MatRef::row_major(&w.wht, h, a + 1),
        &w.bh,
        par,
    );
    #[cfg(target_arch = "x86_64")]
    if fma_cpu() {
        // SAFETY: the CPU has AVX2 and FMA (checked).
        return unsafe { heads_fma(&s.out, a, priors, values, policy) };
    }
    heads(&s.out, a, priors, values, policy)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn heads_fma(out: &[f32], a: usize, priors: &mut [f32], values: &mut [f32], policy: bool) {
    heads(out, a, priors, values, policy)
}

/// The heads' rows `out [R, A + 1]` into priors `[R, A]` (softmax where `policy`, else the
/// logits) and values `[R]`.
#[inline(always)]
fn heads(out: &[f32], a: usize, priors: &mut [f32], values: &mut [f32], policy: bool) {
    for ((row, p), v) in out
        .chunks_exact(a + 1)
        .zip(priors.chunks_exact_mut(a))
        .zip(values.iter_mut())
    {
        if policy {
            softmax(&row[..a], p);
        } else {
            p.copy_from_slice(&row[..a]);
        }
        *v = row[a];
    }
}

/// `y [R, n] = x [R, k] w + b` (b `[n]` broadcast over rows), w a `[k, n]` view (a transposed
/// candle weight or a row-major copy).
pub(super) fn dense(
    y: &mut [f32],
    x: MatRef<'_>,
    w: MatRef<'_>,
    b: &[f32],
    par: gemm::Parallelism,
) {
    let n = b.len();
    if x.rows == 1 && w.cs == 1 && w.rs == n {
        // One row (the search's one leaf): gemm's per-call setup outweighs the product; the
        // chain from the bias is gemm's own order for one row, so the bits are the same.
        return chain_matmul(y, x, w.data, n, Init::Chain(b));
    }
    for row in y[..x.rows * n].chunks_exact_mut(n) {
        row.copy_from_slice(b);
    }
    matmul(y, x, w, true, par);
}

/// `dst [m, n] (+)= lhs [m, k] rhs [k, n]`, dst row-major: `+=` with `accumulate`, `=` without.
/// One `gemm` call (the crate candle's own matmul calls); the only `unsafe` of the fused kernels.
pub(super) fn matmul(
    dst: &mut [f32],
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    accumulate: bool,
    parallelism: gemm::Parallelism,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    assert!(
        rhs.rows == k && dst.len() >= m * n && lhs.in_bounds() && rhs.in_bounds(),
        "matmul operands out of shape"
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    // SAFETY: the assert above keeps every element (r, c) of the three operands, at
    // `r * rs + c * cs`, inside its slice (dst: row stride n, column stride 1).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// The CPU fuses multiply-adds (x86-64 AVX2 with FMA; every aarch64): the kernels written with
/// `mul_add` then run compiled for it, whatever the build's target (the portable wheel's is the
/// x86-64 baseline, where `mul_add` is a libm call). Results are the same bits either way.
#[inline(always)]
pub(super) fn fma_cpu() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma");
    #[cfg(not(target_arch = "x86_64"))]
    return false;
}

/// `v = act(v)` in place, vectorized (with FMA where the CPU has it, [`fma_cpu`]).
pub(crate) fn activate(act: Activation, v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if fma_cpu() {
        // SAFETY: the CPU has AVX2 and FMA (checked).
        return unsafe { activate_fma(act, v) };
    }
    activate_body(act, v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn activate_fma(act: Activation, v: &mut [f32]) {
    use std::arch::x86_64::{_mm256_loadu_ps, _mm256_max_ps, _mm256_setzero_ps, _mm256_storeu_ps};
    if act == Activation::Relu {
        // LLVM compiles the scalar select of `activate_body` into masked stores (`vmaskmovps`),
        // slow on AMD's cores (9% of a MuZero search at h = 256 on an EPYC): one max and one
        // store per 8 lanes instead. `max(0, x)` returns x where x is NaN (maxps returns its
        // second operand then), so a NaN stays NaN for the executor's check, as in the scalar form.
        let mut lanes = v.chunks_exact_mut(8);
        for c in &mut lanes {
            // SAFETY: `c` is 8 f32s; unaligned loads and stores.
            unsafe {
                let x = _mm256_loadu_ps(c.as_ptr());
                _mm256_storeu_ps(c.as_mut_ptr(), _mm256_max_ps(_mm256_setzero_ps(), x));
            }
        }
        return activate_body(act, lanes.into_remainder());
    }
    activate_body(act, v)
}

#[inline(always)]
fn activate_body(act: Activation, v: &mut [f32]) {
    match act {
        Activation::Elu => v.iter_mut().for_each(|x| {
            // ELU(x) = x for x > 0, exp(x) - 1 otherwise (alpha = 1).
            // Written so a NaN stays NaN (the executor's check must see it).
            let e = exp_nonpositive(if *x < 0.0 { *x } else { 0.0 }) - 1.0;
            *x = if *x <= 0.0 { e } else { *x };
        }),
        Activation::Relu => v
            .iter_mut()
            .for_each(|x| *x = if *x < 0.0 { 0.0 } else { *x }),
        Activation::Tanh => v.iter_mut().for_each(|x| {
            // tanh(x) = sign(x) (1 - e) / (1 + e), e = exp(-2|x|)
            let e = exp_nonpositive(-2.0 * x.abs());
            *x = ((1.0 - e) / (1.0 + e)).copysign(*x);
        }),
    }
}

/// softmax over one row, shifted by its max so every exp argument is <= 0.
#[inline(always)]
fn softmax(logits: &[f32], p: &mut [f32]) {
    let m = logits.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x));
    let mut sum = 0.0;
    for (p, &x) in p.iter_mut().zip(logits) {
        *p = exp_nonpositive(x - m);
        sum += *p;
    }
    let inv = 1.0 / sum;
    p.iter_mut().for_each(|p| *p *= inv);
}

/// exp(x) for x <= 0, branch-free so loops over it vectorize; relative error about 2e-7 (Cephes
/// `expf`: x = n ln2 + r with |r| <= ln2 / 2, a degree-7 polynomial for e^r, times 2^n).
/// Below -87 it returns about 1.6e-38 (0 to f32 precision in every use here). NaN gives NaN.
#[inline(always)]
pub fn exp_nonpositive(x: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer in the low bits
    let x = if x < -87.0 { -87.0 } else { x }; // not `max`, which would turn NaN into -87
    let shifted = x.mul_add(std::f32::consts::LOG2_E, ROUND);
    let n = shifted - ROUND;
    let ni = (shifted.to_bits() as i32).wrapping_sub(0x4B40_0000);
    // ln 2 split in two (C1 = 0.693359375 exactly) so n * C1 is exact.
    let r = n.mul_add(2.121_944_4e-4, n.mul_add(-0.693_359_4, x));
    let mut p = 1.987_569_1e-4_f32;
    p = p.mul_add(r, 1.398_199_9e-3);
    p = p.mul_add(r, 8.333_452e-3);
    p = p.mul_add(r, 4.166_579_6e-2);
    p = p.mul_add(r, 1.666_666_5e-1);
    p = p.mul_add(r, 0.5);
    let e = (p * r).mul_add(r, r) + 1.0;
    e * f32::from_bits(((ni + 127) << 23) as u32)
}

#[cfg(test)]
mod tests {
    use super::{Activation, activate, exp_nonpositive};

    /// The vectorized ReLU (one `max(0, x)` per 8 lanes where the CPU has AVX2) is the scalar
    /// form bit for bit: NaN kept, the sign of a zero kept, every lane and the remainder.
    #[test]
    fn relu_is_the_scalar_select_bit_for_bit() {
        let v: Vec<f32> = (0..37)
            .map(|i| match i % 7 {
                0 => f32::NAN,
                1 => -0.0,
                2 => 0.0,
                3 => f32::NEG_INFINITY,
                _ => (i as f32 - 18.0) * 0.37,
            })
            .collect();
        let mut got = v.clone();
        activate(Activation::Relu, &mut got);
        let want: Vec<f32> = v.iter().map(|&x| if x < 0.0 { 0.0 } else { x }).collect();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got), bits(&want));
    }

    #[test]
    fn exp_matches_std_over_its_range() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -87.0 * i as f32 / 200_000.0;
            let want = (x as f64).exp();
            let got = exp_nonpositive(x) as f64;
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst < 5e-7, "largest relative error {worst}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert!(exp_nonpositive(-1e4) < 1e-37);
        assert!(exp_nonpositive(f32::NAN).is_nan());
    }
}
